"""`l2d corpus ballroom` when no piece can be imported: the error sums up why (it used to
send the user to a report that is never written)."""

from __future__ import annotations

import json

from learn2dance.realtime.cli.main import main


def test_ballroom_nothing_imported_says_why_and_points_to_no_missing_report(tmp_path, capsys):
    src = tmp_path / "ballroom"
    (src / "choreography").mkdir(parents=True)
    dances = [
        {
            "name": f"DANCE_T_{i}",
            "dance_id": i,
            "start_pos": 25,
            "end_pos": 500,
            "movements": ["T-0-1", "T-1-1"],
            "durations": [4, 4],
        }
        for i in (1, 2)
    ]
    (src / "choreography" / "T.json").write_text(json.dumps(dances))
    out = tmp_path / "out"
    assert main(["corpus", "ballroom", str(src), str(out), "--dance", "T"]) == 1
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert "see the report" not in err
    assert "no T piece could be imported" in last
    assert "2 left out: 2 x no music and no skeleton (labels only)" in last
    assert "T_1: left out" in err and "T_2: left out" in err
    assert not (out / "import_report.json").exists()
