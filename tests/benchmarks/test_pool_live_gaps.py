"""pool_live_gaps: the pooled gap is the bar-weighted gap over all pieces of all runs."""

from __future__ import annotations

import pytest

import tests.benchmarks.pool_live_gaps as pool_live_gaps  # noqa: E402


def _run(name, base, live):
    return {"corpus": name, "per_piece": {"offline_single_best": base, "live": live}}


def test_pooled_gap_weights_bars_and_interval_brackets_it():
    a = _run("a", [[10, 10], [20, 10]], [[12, 10], [20, 10]])  # +2 over 20 bars
    b = _run("b", [[5, 5]], [[10, 5]])  # +5 over 5 bars
    out = pool_live_gaps.pool([a, b], n_boot=500)
    r = out["results"]["live"]
    assert r["gap"] == pytest.approx(7 / 25)
    assert out["pieces"] == 3 and out["bars"] == 25
    lo, hi = r["ci95"]
    assert lo <= r["gap"] <= hi
    # every resample keeps corpus b's single piece (+1 per bar), so the gap is never 0
    assert lo > 0


def test_run_without_per_piece_is_refused():
    with pytest.raises(SystemExit, match="per_piece"):
        pool_live_gaps.pool([{"corpus": "x"}])
