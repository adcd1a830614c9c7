"""Ballroom importer on the real data (``../shared/data/ballroom``; skipped when absent).

Imports W_2 (skeleton, no music), W_4 (music + skeleton) and W_16 (labels at 81.8 BPM on
87 BPM music: misaligned) through the CLI, once per test session."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from learn2dance.offline.corpus import ballroom as br
from learn2dance.offline.corpus import ballroom_skeleton as bsk
from learn2dance.offline.corpus.format import load_corpus
from learn2dance.realtime.cli.main import main

pytestmark = [pytest.mark.shared_data, pytest.mark.slow]


@pytest.fixture(scope="module")
def waltz(shared_data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("waltz")
    src = shared_data / "ballroom"
    if not (src / "choreography" / "W.json").is_file():
        pytest.skip(f"no ballroom data at {src}")
    # --no-ground: the FK test checks the angle derivation against the data's own points
    rc = main(
        ["corpus", "ballroom", str(src), str(out), "--dance", "W", "--ids", "2,4,16", "--no-ground"]
    )
    assert rc == 0
    assert main(["corpus", "check", str(out)]) == 0
    return out


def test_report_lists_left_out_and_flags(waltz: Path) -> None:
    rep = json.loads((waltz / "import_report.json").read_text())
    assert rep["imported"] == ["W_2", "W_4"]
    assert list(rep["left_out"]) == ["W_16"]
    assert rep["left_out"]["W_16"].startswith("misaligned")
    assert rep["pieces"]["W_16"]["tempo_ratio"] == pytest.approx(87.0 / 81.76, rel=0.01)
    c = load_corpus(waltz)
    w2 = next(p for p in c.pieces if p.id == "W_2")
    assert not w2.has_audio and w2.has_motion and "no_audio" in w2.flags


def test_bars_equal_labelled_beats_over_3(waltz: Path, shared_data: Path) -> None:
    dances = {d.piece_id: d for d in br.read_choreography(shared_data / "ballroom", "W")}
    for p in load_corpus(waltz).pieces:
        d = dances[p.id]
        assert p.n_bars == d.n_beats // 3 == sum(n for _, n in p.figures)
        assert [lab for lab, _ in p.figures] == d.movements
        assert [n for _, n in p.figures] == [x // 3 for x in d.durations]
        assert any(n > 1 for _, n in p.figures)  # the intro W-0-x spans 4 bars
        assert p.meter == 3


def test_bar_times_fall_on_audio_onsets(waltz: Path) -> None:
    p = next(p for p in load_corpus(waltz).pieces if p.id == "W_4")
    y, sr = p.load_audio(sr=br.ANALYSIS_SR)
    peaks = br.onset_peaks(br.onset_envelope(y, sr), br.ANALYSIS_SR / br.ANALYSIS_HOP)
    on = br.median_distance(p.bar_times, peaks)
    period = float(np.median(np.diff(p.beats[:, 0])))
    off = br.median_distance(p.bar_times + period / 2, peaks)
    assert on < 0.05, f"bar starts are {on * 1000:.0f} ms from onset peaks"
    assert off > 3 * on
    # the bar grid starts within half a beat of the labelled start_pos
    assert abs(p.bar_times[0] - p.source["start_s"]) < period / 2


def test_figure_boundaries_of_motion_are_bar_starts(waltz: Path, shared_data: Path) -> None:
    """The written motion at each figure's bar start equals the beat-normalised source
    motion at that figure's labelled first beat (read independently from the source file)."""
    p = next(p for p in load_corpus(waltz).pieces if p.id == "W_4")
    m = p.load_motion()
    pts, ctr = br.read_skeleton_file(
        shared_data / "ballroom" / "skeletons" / "DANCE_W_4.skeletons.json.gz"
    )
    src_pelvis = bsk.expand_points(pts + ctr[:, None])[:, 0]
    fpb = pts.shape[0] / sum(p.source["durations_beats"])
    assert m.start_s == pytest.approx(p.bar_times[0])
    times = m.frame_times()
    assert times[-1] < p.bar_times[-1] <= times[-1] + 1 / m.fps + 1e-6
    # typical pelvis travel per output frame (cm): the tolerance is a few frames, a beat is ~21
    speed = float(np.median(np.linalg.norm(np.diff(m.positions[:, 0], axis=0), axis=1)))
    for (_lab, bar, _n), beat in zip(p.figure_spans(), p.source["figure_start_beats"], strict=True):
        t_bar = p.bar_times[bar]
        k = int(round((t_bar - m.start_s) * m.fps))
        assert abs(times[k] - t_bar) <= 0.5 / m.fps + 1e-9
        s = min(beat * fpb, pts.shape[0] - 1)
        i0 = int(np.floor(s))
        i1 = min(i0 + 1, pts.shape[0] - 1)
        ref = src_pelvis[i0] + (s - i0) * (src_pelvis[i1] - src_pelvis[i0])
        # within about one output frame of motion
        assert np.linalg.norm(m.positions[k, 0] - ref) < 3 * speed + 0.5


def test_fk_reproduces_positions_and_body_geometry(waltz: Path) -> None:
    p = next(p for p in load_corpus(waltz).pieces if p.id == "W_4")
    m = p.load_motion()
    err = bsk.fk_error(m.skeleton, m.root_pos, m.angles, m.positions)
    assert err["median"] < 3.0 and err["mean"] < 5.0  # cm; bone lengths jitter 1-5 cm in the data
    pos = m.positions
    n = bsk.NAMES.index
    assert np.all(pos[:, n("head"), 1] > pos[:, n("pelvis"), 1])
    # left = up x forward with forward = heel -> toe: points 12-20 are the left side
    fwd = pos[:, n("l_toe")] - pos[:, n("l_heel")] + pos[:, n("r_toe")] - pos[:, n("r_heel")]
    left = np.cross([0.0, 1, 0], fwd)
    assert np.mean(np.sum(left * (pos[:, n("l_hip")] - pos[:, n("r_hip")]), axis=1) > 0) > 0.95
    # toes are farther from the ankle than heels
    for s in "lr":
        toe = np.linalg.norm(pos[:, n(f"{s}_toe")] - pos[:, n(f"{s}_ankle")], axis=1)
        heel = np.linalg.norm(pos[:, n(f"{s}_heel")] - pos[:, n(f"{s}_ankle")], axis=1)
        assert np.median(toe) > np.median(heel)
