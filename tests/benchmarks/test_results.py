"""docs/results.md is built from the benchmark records alone, each number under its command."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.benchmarks import record, results

CMD_A = "python -m tests.benchmarks.bench_beats --json tests/benchmarks/results/bench_beats.json"


def _write(folder: Path, name: str, rec: dict) -> Path:
    p = folder / name
    p.write_text(json.dumps(rec))
    return p


def _rec(bench: str, command: str, figures: list[dict]) -> dict:
    return {
        "benchmark": bench,
        "title": f"title of {bench}",
        "command": command,
        "machine": {"cpus": 2, "load_average": [1.0, 0.5, 0.25], "processor": "x86_64"},
        "figures": figures,
        "details": None,
    }


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    d = tmp_path / "results"
    d.mkdir()
    _write(
        d,
        "bench_beats.json",
        _rec(
            "bench_beats",
            CMD_A,
            [
                record.figure("real-time factor", 0.0086123, readme=True),
                record.figure("p99 cost per block", 0.29, "ms"),
            ],
        ),
    )
    _write(
        d,
        "bench_choreo.json",
        _rec(
            "bench_choreo",
            "python -m tests.benchmarks.bench_choreo --json x.json",
            [record.figure("APS, Single Best Path", 0.515, readme=True)],
        ),
    )
    return d


def _section_of(md: str, command: str) -> str:
    """The text of the section whose command line is ``command``."""
    start = md.index(f"\n`{command}`\n")  # the section's command line, not the summary
    head = md.rfind("\n## ", 0, start)
    nxt = md.find("\n## ", start)
    return md[head : nxt if nxt > 0 else len(md)]


def test_every_number_appears_in_the_section_of_its_command(folder: Path, tmp_path: Path):
    out = tmp_path / "docs" / "results.md"
    assert results.build(folder, out) == [out]
    md = out.read_text()
    a = _section_of(md, CMD_A)
    assert "| real-time factor | 0.008612 |" in a  # rounded to 4 significant digits
    assert "| p99 cost per block | 0.29 ms |" in a
    assert "0.515" not in a
    b = _section_of(md, "python -m tests.benchmarks.bench_choreo --json x.json")
    assert "| APS, Single Best Path | 0.515 |" in b
    assert "2 CPUs, load average 1.00 / 0.50 / 0.25" in a
    # section order follows the pipeline (choreography first), not the file names
    assert md.index("title of bench_choreo") < md.index("title of bench_beats")
    # a second build changes nothing
    assert results.build(folder, out, check=True) == []


def test_readme_block_lists_the_marked_figures_with_their_commands(folder: Path, tmp_path: Path):
    readme = tmp_path / "README.md"
    readme.write_text(f"# x\n\nbefore\n{results.BEGIN}\nold\n{results.END}\nafter\n")
    results.build(folder, tmp_path / "r.md", readme)
    text = readme.read_text()
    assert "old" not in text and text.startswith("# x\n\nbefore\n") and text.endswith("after\n")
    row = next(line for line in text.splitlines() if "real-time factor" in line)
    assert "0.008612" in row and f"`{CMD_A}`" in row
    assert "p99 cost per block" not in text  # not marked for the README


def test_a_malformed_record_is_named(folder: Path, tmp_path: Path):
    bad = folder / "broken.json"
    bad.write_text('{"benchmark": "x",')
    with pytest.raises(results.ResultsError, match="broken.json: not valid JSON"):
        results.build(folder, tmp_path / "r.md")


def test_a_record_without_its_command_is_named(folder: Path, tmp_path: Path):
    rec = _rec("bench_live", "", [record.figure("x", 1.0)])
    del rec["command"]
    _write(folder, "bench_live.json", rec)
    with pytest.raises(results.ResultsError, match=r"bench_live.json: .*missing command"):
        results.build(folder, tmp_path / "r.md")


def test_a_figure_without_value_and_a_foreign_command_are_named(folder: Path, tmp_path: Path):
    _write(folder, "z.json", _rec("z", "python -m tests.benchmarks.z", [{"name": "n"}]))
    with pytest.raises(results.ResultsError, match="z.json: figure 0 needs"):
        results.build(folder, tmp_path / "r.md")
    _write(folder, "z.json", _rec("z", "python /somewhere/else.py", [record.figure("n", 1)]))
    with pytest.raises(results.ResultsError, match="z.json: command"):
        results.build(folder, tmp_path / "r.md")


def test_missing_folder_and_cli_error(tmp_path: Path, capsys):
    missing = tmp_path / "nope"
    with pytest.raises(results.ResultsError, match="nope: no results folder"):
        results.build(missing, tmp_path / "r.md")
    rc = results.main(["--results", str(missing), "--out", str(tmp_path / "r.md"), "--no-readme"])
    assert rc == 2 and "nope: no results folder" in capsys.readouterr().err


def test_record_write_carries_command_and_machine(tmp_path: Path):
    p = record.write(
        tmp_path / "o.json",
        "tests.benchmarks.bench_beats",
        "t",
        [record.figure("f", 1.23456789)],
        {"k": 1},
        argv=["--seconds", "5"],
    )
    rec = results.load_record(p)
    assert rec["command"] == "python -m tests.benchmarks.bench_beats --seconds 5"
    assert rec["machine"]["cpus"] >= 1 and len(rec["machine"]["load_average"]) == 3
    assert rec["figures"] == [{"name": "f", "value": 1.235}]


def test_committed_records_are_valid():
    """The records in tests/benchmarks/results/ load and render (docs/results.md's input)."""
    folder = results.REPO / results.RESULTS
    if not any(folder.glob("*.json")):
        pytest.skip("no committed records yet")
    assert "## Summary" in results.render(results.load_records(folder))


def test_readme_is_a_product_page():
    """README at most 200 lines, with the generated results block (issue: product README)."""
    text = (results.REPO / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    assert results.BEGIN in text and results.END in text
