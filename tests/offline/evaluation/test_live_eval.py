"""End-to-end live evaluation (``l2d eval --live``): bar matching, missed / extra bars at
L3, and the real engine on a synthetic track scored against labels made from its own
stream (exact) and from that stream shifted (bad)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import soundfile as sf

from learn2dance.offline.corpus.format import Piece
from learn2dance.offline.evaluation.live import (
    EmittedBar,
    live_levels,
    live_rows,
    match_bars,
    summarise_live,
)

BARS = np.arange(9, dtype=float)  # 8 labelled bars of 1 s
LABELS = ["A", "B", "C", "D", "A", "B", "C", "D"]
GROUPS = {"A": {"A", "B"}, "B": {"A", "B"}, "C": {"C"}, "D": {"D"}}


def _piece(labels=LABELS, bars=BARS, audio: Path | None = None, sr: int | None = None) -> Piece:
    return Piece(
        id="p",
        dir=Path("."),
        meter=3,
        bar_times=np.asarray(bars, float),
        figures=[(lab, 1) for lab in labels],
        audio_file=audio,
        sample_rate=sr,
    )


def _stream(labels, starts) -> list[EmittedBar]:
    ends = list(starts[1:]) + [starts[-1] + 1.0]
    return [
        EmittedBar(float(a), float(b), lab) for lab, a, b in zip(labels, starts, ends, strict=True)
    ]


def test_exact_stream_scores_zero_and_every_bar_matches():
    r = live_levels(_stream(LABELS, BARS[:-1]), _piece(), GROUPS)
    assert r["levels"].tolist() == [0] * 8
    assert r["missed"] == 0 and r["extra"] == 0
    assert np.allclose(r["start_errors_s"], 0)


def test_levels_follow_the_assessment_of_each_matched_bar():
    pred = ["B", "B", "A", "D", "X", "B", "C", "D"]  # L1, L0, L2, L0, L3, L0, L0, L0
    r = live_levels(_stream(pred, BARS[:-1] + 0.1), _piece(), GROUPS)
    assert r["levels"].tolist() == [1, 0, 2, 0, 3, 0, 0, 0]
    assert np.allclose(r["start_errors_s"], 0.1)


def test_shifted_and_random_streams_score_badly():
    good = np.mean(live_levels(_stream(LABELS, BARS[:-1]), _piece(), GROUPS)["levels"])
    # the right figures, one bar late: every bar is wrong (C/D have no exchangeable mate)
    late = LABELS[-1:] + LABELS[:-1]
    shifted = np.mean(live_levels(_stream(late, BARS[:-1]), _piece(), GROUPS)["levels"])
    rng = np.random.default_rng(0)
    rand = [f"Z{k}" for k in rng.integers(0, 9, size=8)]
    random_ = np.mean(live_levels(_stream(rand, BARS[:-1]), _piece(), GROUPS)["levels"])
    assert good == 0.0
    assert shifted >= 1.5
    assert random_ == 3.0


def test_half_tempo_stream_misses_bars_and_double_tempo_adds_extra_bars():
    half = live_levels(_stream(LABELS[::2], BARS[:-1:2]), _piece(), GROUPS)
    assert half["missed"] == 4 and half["extra"] == 0
    assert half["levels"].tolist().count(3) >= 4
    starts = np.arange(16) * 0.5
    double = live_levels(_stream([lab for lab in LABELS for _ in (0, 1)], starts), _piece(), GROUPS)
    assert double["missed"] == 0 and double["extra"] == 8
    assert double["levels"].size == 16 and double["levels"].tolist().count(3) == 8


def test_bars_outside_the_labelled_span_are_not_scored():
    out = [EmittedBar(-3.0, -1.0, "A"), *_stream(LABELS, BARS[:-1]), EmittedBar(8.0, 9.5, "A")]
    r = live_levels(out, _piece(), GROUPS)
    assert r["outside"] == 2 and r["extra"] == 0 and r["missed"] == 0
    assert r["levels"].tolist() == [0] * 8
    # a bar reaching into the span is scored (here: an extra bar at L3)
    r = live_levels([EmittedBar(-1.0, 0.5, "A"), *_stream(LABELS, BARS[:-1])], _piece(), GROUPS)
    assert r["outside"] == 0 and r["extra"] == 1 and r["levels"].tolist() == [0] * 8 + [3]
    # a bar with less than a tenth of it inside the span (it ends a few ms after the first
    # labelled bar starts) is outside; with min_inside=0 any overlap is scored
    edge = [EmittedBar(-1.0, 0.004, "A"), *_stream(LABELS, BARS[:-1] + 0.004)]
    r = live_levels(edge, _piece(), GROUPS)
    assert r["outside"] == 1 and r["extra"] == 0 and r["levels"].tolist() == [0] * 8
    r = live_levels(edge, _piece(), GROUPS, min_inside=0.0)
    assert r["outside"] == 0 and r["extra"] == 1
    m, extra = match_bars([EmittedBar(20.0, 21.0, "A")], BARS)
    assert m == {} and extra == [0]
    nothing = live_levels([EmittedBar(20.0, 21.0, "A")], _piece(), GROUPS)
    assert (
        nothing["missed"] == 8 and nothing["outside"] == 1 and nothing["levels"].tolist() == [3] * 8
    )


def test_summary_pools_pieces_and_reports_the_bar_start_error():
    rows = []
    for off in (0.0, 0.2):
        r = live_levels(_stream(LABELS, BARS[:-1] + off), _piece(), GROUPS)
        r.update(piece=f"p{off}", audio_s=8.0, wall_s=0.1, delay_s=0.0)
        rows.append(r)
    s = summarise_live(rows, 0)
    assert s["aps"] == 0.0 and s["n_bars"] == 16
    assert s["level_counts"] == [16, 0, 0, 0]
    assert s["bar_start_error_ms"]["median"] == 100.0
    assert s["bar_start_error_ms"]["p90"] == 200.0
    assert s["missed_bars"] == 0 and s["extra_bars"] == 0 and s["delay_bars"] == 0


def test_real_engine_stream_scored_against_its_own_and_shifted_labels(tmp_path):
    """The engine on a synthetic 3/4 track: bars are found near the true downbeats; the
    labels it emitted score L0 where they match the true bars; other labels, and bars half
    a bar off, score badly."""
    from learn2dance.realtime.beats.synthetic import synth_track
    from learn2dance.realtime.engine.engine import Engine, EngineConfig
    from tests.support.fakes import FakeGenerator, RecordingSink, fake_model

    sr = 22050
    tr = synth_track(sr, meter=3, bpm=120.0, bars=24, lead_in_s=0.5, seed=2)
    bars = tr.beats[tr.positions == 1]
    bars = np.append(bars, bars[-1] + 1.5)
    wav = tmp_path / "t.wav"
    sf.write(wav, np.asarray(tr.y, np.float32), sr)
    model = fake_model(meter=3)
    # what the engine emits, to make labels from (same engine, same seed: same stream)
    sink = RecordingSink()
    from learn2dance.realtime.audio.sources import ArraySource

    eng = Engine(model, [sink], EngineConfig(mode="best"), generator=FakeGenerator())
    eng.run(ArraySource(np.asarray(tr.y, np.float32), sr, speed=0))
    emitted = [(b.t, b.label) for b in sink.bars]
    # label each true bar with the emitted bar starting nearest to it
    own = [min(emitted, key=lambda e, s=s: abs(e[0] - s))[1] for s in bars[:-1]]
    good = _piece(own, bars, wav, sr)
    rows = live_rows(model, [good])
    r = rows[0]
    assert r["missed"] + r["extra"] <= 3
    assert np.median(r["start_errors_s"]) < 0.1  # a tenth of a 1.5 s bar
    assert np.mean(r["levels"]) < 0.5
    # known-bad: every true bar relabelled with another figure (F_i -> F_i+1)
    other = [f"F{(int(lab[1:]) + 1) % len(model.labels)}" for lab in own]
    bad = live_rows(model, [_piece(other, bars, wav, sr)])[0]
    assert np.mean(bad["levels"]) >= 1.0 + np.mean(r["levels"])
    # known-bad timing: labelled bars half a bar off the music
    half = live_rows(model, [_piece(own, bars + 0.75, wav, sr)])[0]
    assert np.median(half["start_errors_s"]) > 0.6


def test_eval_live_cli_writes_the_live_object(tmp_path, capsys):
    import json

    from learn2dance.realtime.cli.main import main
    from tests.support.corpora import FAST, chord_corpus

    train_c = chord_corpus(tmp_path / "train", [3, 3], n_bars=12)
    model = tmp_path / "m"
    assert main(["train", str(train_c), "-o", str(model), "--no-figure-models", *FAST]) == 0
    test_c = chord_corpus(tmp_path / "test", [3], n_bars=12, seed=1)
    out = tmp_path / "e.json"
    assert main(["eval", str(test_c), "--model", str(model), "--live", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    live = r["live"]
    assert set(live) >= {"aps", "levels", "bar_start_error_ms", "missed_bars", "extra_bars"}
    assert live["delay_bars"] == 0 and live["n_bars"] == 12
    assert set(live["bar_start_error_ms"]) == {"median", "p90"}
    assert sum(live["level_counts"]) == 12 + live["extra_bars"]
    assert "single_best" in r["scenarios"]
    assert "Live engine, delay 0 bars" in capsys.readouterr().out
    out1 = tmp_path / "e1.json"
    args = ["eval", str(test_c), "--model", str(model), "--live", "--delay-bars", "1"]
    assert main([*args, "--json", str(out1)]) == 0
    live1 = json.loads(out1.read_text())["live"]
    assert live1["delay_bars"] == 1 and live1["n_bars"] == 12 and live1["delay_s"][0] > 0
    # --live needs a model: one line, exit 1
    assert main(["eval", str(test_c), "--live", "--json", str(out)]) == 1
    assert "--live needs --model" in capsys.readouterr().err
