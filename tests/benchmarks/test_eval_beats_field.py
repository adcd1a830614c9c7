"""The field-metric beat benchmark scores known-bad trackers badly (a test of the
benchmark itself): tapping the off-beat, and a bar grid one beat off the bar line."""

from __future__ import annotations

import numpy as np

from tests.benchmarks.eval_beats_field import field_scores, summarise

IBI = 0.5
REF = np.arange(0.3, 40.0, IBI)  # 120 BPM, 4/4
REF_DB = REF[::4]


def test_perfect_tracker_scores_one():
    s = field_scores(REF, REF, REF_DB, REF_DB)
    assert s["F"] == 1.0 and s["CMLt"] == 1.0 and s["AMLt"] == 1.0 and s["downbeat_F"] == 1.0


def test_off_beat_tracker_scores_low_on_the_headline_metrics():
    s = field_scores(REF, REF + IBI / 2, REF_DB, REF_DB + IBI / 2)
    assert s["F"] == 0.0 and s["CMLt"] == 0.0 and s["downbeat_F"] == 0.0
    # AMLt accepts the off-beat by its definition: it is not a headline on its own
    assert s["AMLt"] > 0.9


def test_one_beat_off_the_bar_line_scores_zero_downbeat_f():
    s = field_scores(REF, REF, REF_DB, REF_DB + IBI)
    assert s["F"] == 1.0 and s["downbeat_F"] == 0.0


def test_double_tempo_halves_f_and_fails_cmlt():
    est = np.sort(np.concatenate([REF, REF + IBI / 2]))
    s = field_scores(REF, est)
    assert 0.6 < s["F"] < 0.7 and s["CMLt"] == 0.0


def test_five_second_trim_and_short_references():
    # an estimate wrong only in the first 5 s scores perfectly, as mir_eval.beat.evaluate
    est = np.concatenate([REF[REF < 5.0] - 0.2, REF[REF >= 5.0]])
    assert field_scores(REF, est)["F"] == 1.0
    # a clip shorter than the trim is not scored (None), and the mean skips it
    s = field_scores(np.array([0.5, 1.0, 1.5]), np.array([0.5, 1.0]))
    assert s["F"] is None
    rows = [{"m": s}, {"m": field_scores(REF, REF)}]
    summ = summarise(rows, ["m"])["m"]
    assert summ["F"] == 1.0 and summ["n_F"] == 1
