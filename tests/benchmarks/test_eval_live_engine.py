"""eval_live_engine pools folds: offline APS weighted by bars, live levels concatenated."""

from __future__ import annotations

from tests.benchmarks.eval_live_engine import pooled


def _part(aps: float, n: int, levels: list[int], extra: int) -> dict:
    sc = {k: {"aps": aps, "n_bars": n} for k in ("single_best", "likely", "exchangeable")}
    ct = {k: {"aps": 2.0, "n_bars": n} for k in ("transitions_only", "shuffled_music")}
    row = {
        "piece": "p",
        "levels": levels,
        "start_errors_s": [0.01] * (len(levels) - extra),
        "missed": 0,
        "extra": extra,
        "hold": 1,
        "audio_s": 10.0,
        "wall_s": 0.5,
        "delay_s": 3.0,
    }
    return {"scenarios": sc, "controls": ct, "live_rows": {"0": [row]}}


def test_pooled_weights_offline_by_bars_and_concatenates_live_levels():
    r = pooled([_part(0.0, 3, [0, 0, 0], 0), _part(1.0, 1, [1, 3], 1)], [0])
    assert r["offline"]["single_best"]["aps"] == 0.25
    live = r["live"]["0"]
    assert live["aps"] == 4 / 5 and live["level_counts"] == [3, 1, 0, 1]
    assert live["n_bars"] == 4 and live["extra_bars"] == 1 and live["hold_bars"] == 2
    assert live["bar_start_error_ms"]["median"] == 10.0 and live["delay_s"] == 3.0
