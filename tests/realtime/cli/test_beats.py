"""`l2d beats` end to end on a synthetic wav written here."""

from __future__ import annotations

import json

import numpy as np
import pytest
import soundfile as sf

from learn2dance.realtime.beats.synthetic import synth_track
from learn2dance.realtime.cli.main import main


@pytest.fixture(scope="module")
def wav(tmp_path_factory):
    tr = synth_track(22050, meter=3, bpm=90, bars=8, stereo=True, seed=21)
    p = tmp_path_factory.mktemp("beats") / "waltz.wav"
    sf.write(p, tr.y, tr.sr)
    return p, tr


@pytest.mark.parametrize("mode", ["--online", "--offline"])
def test_cli_writes_json(wav, tmp_path, mode):
    p, tr = wav
    out = tmp_path / "b.json"
    assert (
        main(["beats", str(p), mode, "--meter", "auto", "--block", "300", "--json", str(out)]) == 0
    )
    d = json.loads(out.read_text())
    assert set(d) >= {"tempo_bpm", "meter", "beats", "downbeats", "latency_ms"}
    assert d["meter"] == 3
    assert abs(d["tempo_bpm"] - 90) < 2
    b = np.array(d["beats"])
    late = b[b > tr.beats[0] + 4 * 2.0]
    late = late[late < tr.beats[-1] + 0.2]
    err = np.abs(late[:, None] - tr.beats[None, :]).min(axis=1)
    # 100 frames/s: 20 ms; the network tracker's 50 frames/s: 30 ms
    from learn2dance.realtime.beats.factory import DEFAULT_ACTIVATION

    tol = 0.03 if mode == "--online" and DEFAULT_ACTIVATION == "network" else 0.02
    assert late.size > 8 and np.all(err <= tol)
    if mode == "--online":
        assert d["latency_ms"]["declared"] > 0
        assert d["latency_ms"]["max"] <= 1e3 * 300 / 22050 + 50


def test_cli_rejects_bad_options(wav, tmp_path, capsys):
    p, _ = wav
    with pytest.raises(SystemExit):
        main(["beats", str(p), "--meter", "5", "--json", str(tmp_path / "x.json")])
    with pytest.raises(SystemExit):
        main(["beats", str(p), "--block", "10", "--json", str(tmp_path / "x.json")])
    assert main(["beats", str(tmp_path / "missing.wav"), "--json", str(tmp_path / "x.json")]) == 1
    assert "missing.wav" in capsys.readouterr().err


@pytest.mark.parametrize("mode", ["--online", "--offline"])
def test_cli_tempo_prior(tmp_path, mode):
    """--tempo centres the prior: a slow 3/4 track with accented off-beat hats is reported
    at its own tempo; the prior used is written to the JSON."""
    tr = synth_track(22050, meter=3, bpm=72, bars=16, seed=1, syncopation=True)
    p = tmp_path / "slow.wav"
    sf.write(p, tr.y, tr.sr)
    out = tmp_path / "b.json"
    args = ["beats", str(p), mode, "--meter", "3", "--tempo", "75:0.3", "--json", str(out)]
    assert main(args) == 0
    d = json.loads(out.read_text())
    assert abs(d["tempo_bpm"] / 72 - 1) < 0.03
    assert d["tempo_prior"] == {"tempo_prior_bpm": 75.0, "tempo_prior_octaves": 0.3}
    with pytest.raises(SystemExit):
        main(["beats", str(p), "--tempo", "fast", "--json", str(out)])


def test_online_meter_is_what_the_beats_were_reported_in(wav, tmp_path):
    """--online: "meter" is the meter most beats were reported in, "meter_changes" when
    it changed (first entry at the first beat), and every position fits the meter in
    force; "tempo_bpm" is the median beat interval's, "tempo_bpm_final" the tracker's."""
    p, _ = wav
    out = tmp_path / "b.json"
    assert main(["beats", str(p), "--online", "--block", "300", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    ch = d["meter_changes"]
    assert ch and ch[0][0] == d["beats"][0]
    assert all(a[1] != b[1] and a[0] < b[0] for a, b in zip(ch, ch[1:], strict=False))
    per_beat = [[m for t0, m in ch if t0 <= t][-1] for t in d["beats"]]
    assert all(pos <= m for pos, m in zip(d["positions"], per_beat, strict=True))
    counts = {m: per_beat.count(m) for m in set(per_beat)}
    assert d["meter"] == max(counts, key=counts.get) == 3
    ibi = float(np.median(np.diff(d["beats"])))
    assert d["tempo_bpm"] == pytest.approx(60.0 / ibi, rel=1e-3)
    assert abs(d["tempo_bpm_final"] - 90) < 3
    off = tmp_path / "off.json"
    assert main(["beats", str(p), "--offline", "--json", str(off)]) == 0
    d = json.loads(off.read_text())
    assert d["meter_changes"] == [[d["beats"][0], d["meter"]]]


def test_reported_meter_and_changes():
    from learn2dance.realtime.cli.beats import meter_changes, reported_meter

    meters = [4, 4, 3, 3, 3, 3, 2]
    assert reported_meter(meters, default=2) == 3  # not the final estimate
    assert reported_meter([], default=4) == 4
    assert reported_meter([4, 4, 3, 3], default=4) == 3  # a tie: the later one
    times = [0.5 * i for i in range(len(meters))]
    assert meter_changes(times, meters) == [[0.0, 4], [1.0, 3], [3.0, 2]]
    assert meter_changes([], []) == []


@pytest.mark.parametrize("mode", ["--online", "--offline"])
def test_cli_activation_option(wav, tmp_path, capsys, mode):
    from learn2dance.realtime.beats.factory import DEFAULT_ACTIVATION

    p, tr = wav
    out = tmp_path / "a.json"
    assert main(["beats", str(p), mode, "--activation", "flux", "--json", str(out)]) == 0
    d = json.loads(out.read_text())
    assert d["activation"] == "flux" and abs(d["tempo_bpm"] - 90) < 2
    assert main(["beats", str(p), mode, "--json", str(out)]) == 0
    assert json.loads(out.read_text())["activation"] == (
        DEFAULT_ACTIVATION if mode == "--online" else "flux"
    )
    bad = tmp_path / "none.npz"
    assert main(["beats", str(p), mode, "--activation", str(bad), "--json", str(out)]) == 1
    assert "none.npz" in capsys.readouterr().err
    # the network and hybrid trackers are online only
    for act in ("hybrid", "network"):
        rc = main(["beats", str(p), mode, "--activation", act, "--json", str(out)])
        if mode == "--online":
            d = json.loads(out.read_text())
            assert rc == 0 and d["activation"] == act and abs(d["tempo_bpm"] - 90) < 2
        else:
            assert rc == 1 and "online only" in capsys.readouterr().err
