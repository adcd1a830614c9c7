"""The ballroom bar reference: one rule (``split.ballroom_bar_shift``) for every part, the
documented whole-beat shifts, and training positions taken from the reference."""

from __future__ import annotations

import numpy as np

from learn2dance.offline.beatdata import build, split


def test_bar_shift_rule():
    assert split.ballroom_bar_shift("W_4", 132) == 0  # start_pos > 0: the labels' phase
    assert split.ballroom_bar_shift("W_21", 0) == 1  # documented: one beat early
    assert split.ballroom_bar_shift("W_6", 0) == -1  # documented: one beat late
    assert split.ballroom_bar_shift("W_12", 0) is None  # the two checks disagree
    assert split.ballroom_bar_shift("W_25", 0) is None  # not documented: unknown
    # no piece is in two parts, and every shifted piece is in some part
    for name in split.BALLROOM_BAR_SHIFT:
        assert split.ballroom_part(name) in ("train", "dev", "test")


def test_positions_shifted_by_whole_beats():
    entry = {"durations": [3, 6, 3]}
    assert build.ballroom_positions(entry, 3).tolist() == [1, 2, 3] * 4
    assert build.ballroom_positions(entry, 3, 1).tolist() == [3, 1, 2] * 4
    assert build.ballroom_positions(entry, 3, -1).tolist() == [2, 3, 1] * 4
    # a figure start is a bar start even after a figure of another length
    assert build.ballroom_positions({"durations": [2, 4]}, 4).tolist() == [1, 2, 1, 2, 3, 4]


def _entry(n: int, ibi: float) -> dict:
    return {"start_pos": 25, "end_pos": 25 + round(n * ibi * 25), "durations": [3] * (n // 3)}


def test_labels_take_positions_from_the_reference():
    e = _entry(30, 0.6)
    grid = 1.0 + 0.6 * np.arange(30)
    tracked = grid + 0.01
    ref_pos = build.ballroom_positions(e, 3, 1)
    beats, pos, gaps = build.ballroom_labels(e, tracked, 3, (grid, ref_pos))
    assert beats.size == 30 and not gaps
    assert pos.tolist() == ref_pos.tolist()
    # no reference, or a reference without bar phase: beats of unknown position
    assert not build.ballroom_labels(e, tracked, 3)[1].any()
    assert not build.ballroom_labels(e, tracked, 3, (grid, None))[1].any()
    # a reference beat farther than 70 ms from the labelled beat gives no position
    far = grid.copy()
    far[4] += 0.1
    pos = build.ballroom_labels(e, tracked, 3, (far, ref_pos))[1]
    assert pos[4] == 0 and pos[5] == ref_pos[5]
