"""Broadcast mode (``EngineConfig.delay_bars``, ``l2d live --delay-bars L``): each figure is
committed having heard its bar and L - 1 more, every pose output leaves the delay line
``delay_s`` after its audio time, with the committed figure filled in."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.audio.sources import ArraySource
from learn2dance.realtime.beats.synthetic import synth_track
from learn2dance.realtime.engine.delay_line import DelayLine
from learn2dance.realtime.engine.engine import Engine, EngineConfig
from learn2dance.realtime.engine.ops import PENDING_LABEL, BeginBarOp, FrameOp
from learn2dance.realtime.errors import ParameterError
from tests.support.fakes import FakeGenerator, RecordingSink, fake_model

SR = 22050


@pytest.fixture(scope="module")
def track() -> np.ndarray:
    tr = synth_track(SR, meter=3, bpm=126.0, bars=20, lead_in_s=0.5, seed=2)
    return np.asarray(tr.y, np.float32)


class ClockSink(RecordingSink):
    """Records, with every frame and bar, the engine's audio clock when it arrived."""

    def __init__(self, eng_box: list) -> None:
        super().__init__()
        self.box = eng_box
        self.frame_now: list[float] = []
        self.bar_now: list[float] = []

    def on_frame(self, f):
        super().on_frame(f)
        self.frame_now.append(self.box[0].poses.now)

    def on_bar(self, b):
        super().on_bar(b)
        self.bar_now.append(self.box[0].poses.now)


def _run(y: np.ndarray, delay_bars: int, **kw):
    box: list = []
    sink = ClockSink(box)
    gen = FakeGenerator()
    eng = Engine(
        fake_model(meter=3), [sink], EngineConfig(delay_bars=delay_bars, **kw), generator=gen
    )
    box.append(eng)
    commits = []
    real_commit = eng.decoder.commit

    def spy(t, *a, **k):
        c = real_commit(t, *a, **k)
        commits.append((t, eng.decoder.K))
        return c

    eng.decoder.commit = spy
    st = eng.run(ArraySource(y, SR, block_size=512, speed=0))
    return eng, sink, gen, st, commits


@pytest.mark.parametrize("L", [1, 2])
def test_each_figure_is_committed_having_heard_its_bar_and_l_minus_1_more(track, L):
    eng, sink, gen, st, commits = _run(track, L, broadcast_commit="lag")
    assert len(commits) >= 15
    # every bar but the last L (committed at the end, on what was heard) saw bars <= t+L-1
    # (the lock-up bars a re-grid put in the line may have seen more: regrid.py)
    body = commits[:-L]
    assert all(k >= t + L - 1 for t, k in body), body
    n_regrid = st["broadcast"]["regrid_bars"]
    assert all(k == t + L - 1 for t, k in body[n_regrid + 1 :]), body
    assert st["decoder"]["anticipated"] <= L
    assert st["broadcast"]["late_commits"] == 0


@pytest.mark.parametrize("L", [1, 2])
def test_by_default_each_figure_is_committed_as_it_leaves_the_line(track, L):
    eng, sink, gen, st, commits = _run(track, L)
    assert len(commits) >= 15
    # 1.5 L bars of delay at the model's tempo (the fake model's 2 s bars: 3 L s; the
    # track's bars are 1.43 s, so L + 1 of them end 0.14 s or more before the delay, not
    # on it): every bar but the last heard its bar and more than L - 1 after it
    body = commits[: -2 * L]
    assert all(k >= t + L - 1 for t, k in body), body
    assert sum(k > t + L - 1 for t, k in body) > 0.5 * len(body)
    assert st["broadcast"]["late_commits"] == 0
    # committed before its first frame left the line: no frame shows a pending figure
    assert PENDING_LABEL not in {f[4] for f in sink.frames}


def test_without_delay_each_bar_is_committed_unheard(track):
    eng, sink, gen, st, commits = _run(track, 0)
    assert all(k == t - 1 for t, k in commits)
    assert st["broadcast"] == {"delay_bars": 0, "delay_s": 0.0, "late_commits": 0}


@pytest.mark.parametrize("L", [1, 2])
def test_outputs_leave_delay_s_after_their_audio_time(track, L):
    eng, sink, gen, st, commits = _run(track, L)
    d = eng.delay_s
    assert d == pytest.approx(L * 2.0 * 1.5 + eng.pose_delay_s)  # fake model: no tempo
    assert st["broadcast"]["delay_s"] == pytest.approx(d, abs=1e-4)
    block = 512 / SR
    t = np.array([f[1] for f in sink.frames])
    now = np.array(sink.frame_now)
    late = now - t
    inside = now < st["audio_seconds"] - 1e-6  # frames drained at the end leave at once
    assert inside.sum() > 0.5 * t.size
    # released in the block whose middle is nearest t + delay: within half a block
    assert np.all(np.abs(late[inside] - d) <= 0.5 * block + 1e-6), late[inside].min()
    # the frame stamps are the audio time (the delayed audio's time for receivers)
    assert np.allclose(np.diff(t), 1.0 / 60.0)
    assert st["pose_frames"] == len(sink.frames)


@pytest.mark.parametrize("L", [1, 2])
def test_no_pending_figure_reaches_the_outputs(track, L):
    eng, sink, gen, st, commits = _run(track, L)
    labels = set(eng.labels) | {eng.hold_label}
    assert {f[4] for f in sink.frames} <= labels
    assert {b.label for b in sink.bars} <= labels
    assert {lab for lab, _ in gen.bars} <= labels
    # what the generator dances is what was committed, bar by bar (the figure log)
    decoded = [lab for lab, _ in gen.bars]
    while decoded and decoded[0] == eng.hold_label:  # the hold bars before the lock
        decoded.pop(0)  # (none when the re-grid replaced them)
    logged = [f["label"] for f in st["figures"]]
    assert decoded[: len(logged)] == logged
    # the bar log has the committed figure of every heard bar, with its times
    assert [b["label"] for b in st["bar_log"]] == logged[: len(st["bar_log"])]
    # on_bar: the next figure is the committed one when it is known by then
    for a, b in zip(sink.bars[1:-1], sink.bars[2:], strict=False):
        if not a.extra["next_is_prediction"]:
            assert a.next_label == b.label


def test_frames_and_late_bars_equal_to_the_undelayed_run(track):
    _, s0, g0, st0, _ = _run(track, 0)
    _, s2, g2, st2, _ = _run(track, 2)
    assert [f[1] for f in s0.frames] == [f[1] for f in s2.frames]
    # after the lock-up (whose bars the delayed run re-grids: regrid.py) the same bars
    late0 = [round(b.t, 6) for b in s0.bars if b.t > 10.0]
    assert late0 == [round(b.t, 6) for b in s2.bars if b.t > 10.0]
    assert len(late0) > 5


def test_a_delay_too_short_commits_late_and_still_resolves(track):
    eng, sink, gen, st, commits = _run(track, 2, delay_s=0.5)
    assert st["broadcast"]["late_commits"] > 0
    assert PENDING_LABEL not in {f[4] for f in sink.frames}


def test_delay_line_releases_frames_in_order_and_resolves():
    out = []
    dl = DelayLine(1.0, lambda op: out.append(op) or op, capacity=8)
    ops = [BeginBarOp(PENDING_LABEL, 1.0, None, 3)] + [
        FrameOp(k, k / 10, 0, 0.0, PENDING_LABEL, False, 3) for k in range(5)
    ]
    assert dl.push(ops) == []
    assert dl.due(1.05) == ops[:2]  # the bar's begin leaves with its first frame
    assert dl.due(1.25) == ops[2:4]
    assert len(dl) == 2
    assert dl.drain() == ops[4:]
    assert out == ops
    # full: the oldest leave early, counted
    early = dl.push([FrameOp(k, k, 0, 0.0, "A", False) for k in range(10)])
    assert len(early) == 2 and dl.overflows == 2


def test_delay_bars_validation():
    with pytest.raises(ParameterError, match="--delay-bars"):
        EngineConfig(delay_bars=-1)
    with pytest.raises(ParameterError, match="cannot be combined"):
        EngineConfig(delay_bars=1, lookahead=2)


class _PlayedSource(ArraySource):
    """A replay that says when each audio time is heard (as ``--play`` /
    ``--pass-through`` do from the device's DAC times): 1000 s + t + 0.25 s."""

    plays_output = True

    def output_time(self, t: float) -> float | None:
        return 1000.0 + t + 0.25


class DueSink(ClockSink):
    paces = True  # as the output process

    def __init__(self, eng_box: list) -> None:
        super().__init__(eng_box)
        self.due: list[float] = []

    def on_frame(self, f):
        super().on_frame(f)
        self.due.append(f.due)


@pytest.mark.parametrize("L", [1, 2])
def test_played_sound_dates_every_frame_and_frames_leave_ahead_of_it(track, L):
    from learn2dance.realtime.engine.engine import PACE_AHEAD_S

    box: list = []
    sink = DueSink(box)
    eng = Engine(fake_model(meter=3), [sink], EngineConfig(delay_bars=L), generator=FakeGenerator())
    box.append(eng)
    st = eng.run(_PlayedSource(track, SR, block_size=512, speed=0))
    t = np.array([f[1] for f in sink.frames])
    due, now = np.array(sink.due), np.array(sink.frame_now)
    # they leave the line PACE_AHEAD_S before their delayed time (in whole blocks), but
    # for the frames drained at the end of the show
    d = eng.delay_s - PACE_AHEAD_S
    inside = now - t >= d - 1e-6
    assert inside.sum() > 0.5 * t.size and np.all(now[~inside] == st["audio_seconds"])
    assert np.all(now[inside] - t[inside] < d + 512 / SR + 1e-6)
    # every frame is dated by when its sound is heard; the drained ones go at once
    np.testing.assert_allclose(due[inside], 1000.0 + t[inside] + 0.25)
    assert np.all(due[~inside] == 0.0)
    # without a played sound: no due time (and the half-block rule of the test above)
    eng2, sink2, *_ = _run(track, L)
    assert eng2.poses.present is None
    # a sink that does not pace (a window) beside it: dated, but let out at their time
    eng3 = Engine(
        fake_model(meter=3),
        [DueSink([]), RecordingSink()],
        EngineConfig(delay_bars=L),
        generator=FakeGenerator(),
    )
    eng3.start(_PlayedSource(track, SR, block_size=512, speed=0))
    assert eng3.poses.present is not None
    assert eng3.poses.delay.delay_s == pytest.approx(eng3.delay_s - 0.5 * 512 / SR)
    eng3.finish()
