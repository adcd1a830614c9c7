"""Broadcast mode's hindsight re-grid (:mod:`learn2dance.realtime.engine.regrid`): once the
tracker locks, the bars of the lock-up window still in the delay line are put on the
locked grid; nothing emitted depends on audio after its stamp + the delay; at
``--delay-bars 0`` nothing changes."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.audio.sources import ArraySource
from learn2dance.realtime.beats.synthetic import synth_track
from learn2dance.realtime.engine import regrid as R
from learn2dance.realtime.engine.bar_clock import Bar
from learn2dance.realtime.engine.delay_line import DelayLine
from learn2dance.realtime.engine.engine import Engine, EngineConfig
from learn2dance.realtime.engine.ops import PENDING_LABEL, BarOp, BeatOp, BeginBarOp, FrameOp
from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo
from tests.support.fakes import FakeGenerator, RecordingSink, fake_model

SR = 22050


@pytest.fixture(scope="module")
def track():
    # music from 0.3 s: the tracker needs a few beats, so the show starts on hold bars
    return synth_track(SR, meter=3, bpm=120.0, bars=16, lead_in_s=0.3, seed=4)


class ClockSink(RecordingSink):
    """Records every frame and bar with the engine's audio clock when it arrived."""

    def __init__(self, box: list) -> None:
        super().__init__()
        self.box = box
        self.log: list[tuple] = []  # (audio clock, kind, payload)

    def on_frame(self, f):
        super().on_frame(f)
        self.log.append((self.box[0].poses.now, "frame", (f.index, f.t, f.bar, f.label)))

    def on_bar(self, b):
        super().on_bar(b)
        self.log.append((self.box[0].poses.now, "bar", (b.index, round(b.t, 6), b.label)))


def _run(y: np.ndarray, delay_bars: int):
    box: list = []
    sink = ClockSink(box)
    eng = Engine(
        fake_model(meter=3), [sink], EngineConfig(delay_bars=delay_bars), generator=FakeGenerator()
    )
    box.append(eng)
    st = eng.run(ArraySource(np.asarray(y, np.float32), SR, block_size=512, speed=0))
    return eng, sink, st


def test_the_lock_up_hold_bars_are_replaced_by_bars_on_the_grid(track):
    _, s0, st0 = _run(track.y, 0)
    eng, s2, st2 = _run(track.y, 2)
    assert st0["hold_bars"] > 0 or s0.bars[0].extra["hold"]  # live: the show starts on hold
    assert st2["broadcast"]["regrids"] >= 1
    assert st2["broadcast"]["regrid_bars"] >= 1
    down = np.asarray(track.beats)[np.asarray(track.positions) == 1]
    # with the delay, no hold bar is shown once the music has begun, and every bar shown
    # inside the music starts within 60 ms of a downbeat
    bars2 = [b for b in s2.bars if down[0] - 0.5 <= b.t < down[-1]]
    assert not any(b.extra["hold"] for b in bars2 if b.t >= down[0] - 0.05)
    err = [np.min(np.abs(down - b.t)) for b in bars2 if b.t >= down[0] - 0.05]
    assert max(err) < 0.06, err
    # live (delay 0) the first bars are hold bars or off the grid
    bars0 = [b for b in s0.bars if b.t < down[2]]
    assert any(b.extra["hold"] or np.min(np.abs(down - b.t)) > 0.06 for b in bars0)
    # show bar indices keep increasing; no pending figure reaches the outputs
    idx = [b.index for b in s2.bars]
    assert idx == sorted(set(idx))
    assert PENDING_LABEL not in {f[4] for f in s2.frames} | {b.label for b in s2.bars}
    assert [f[0] for f in s2.frames] == list(range(len(s2.frames)))


@pytest.mark.parametrize("cut_s", [6.5, 7.5, 9.0, 12.0])
def test_nothing_emitted_depends_on_audio_after_its_stamp_plus_the_delay(track, cut_s):
    y = np.asarray(track.y, np.float32)
    y2 = y.copy()
    i = int(cut_s * SR)
    y2[i:] = np.random.default_rng(0).uniform(-0.5, 0.5, y.size - i).astype(np.float32)
    eng, a, st = _run(y, 2)
    _, b, _ = _run(y2, 2)
    assert st["broadcast"]["regrids"] >= 1
    block = 512 / SR
    # everything that left the line while the clock was at most cut_s heard the same audio
    before_a = [x for x in a.log if x[0] <= cut_s + 1e-9]
    before_b = [x for x in b.log if x[0] <= cut_s + 1e-9]
    assert before_a == before_b
    # ... and frames leave when the clock passes their stamp + delay (within half a block)
    frames = [
        (now, p[1]) for now, kind, p in a.log if kind == "frame" and now < st["audio_seconds"]
    ]
    late = np.array([now - t for now, t in frames])
    assert np.all(late <= eng.delay_s + 0.5 * block + 1e-6)
    # so a frame stamped t depends on no audio after t + delay + half a block
    assert sum(x[1] == "frame" for x in before_a) > 0.4 * (cut_s - eng.delay_s) * 60


def test_delay_zero_is_unchanged(track, monkeypatch):
    _, s0, st0 = _run(track.y, 0)
    monkeypatch.setattr(R.LockRegrid, "before_bar", lambda self, ended, anchor: None)
    monkeypatch.setattr(R.LockRegrid, "on_hold", lambda self, start: None)
    _, s1, st1 = _run(track.y, 0)
    assert [x[1:] for x in s0.log] == [x[1:] for x in s1.log]
    assert st0["figures"] == st1["figures"]
    assert "regrids" not in st0["broadcast"]


def test_grid_starts_cover_the_line_back_to_half_a_bar_before_the_cut():
    assert R.grid_starts(10.0, 2.0, 4.5) == pytest.approx([4.0, 6.0, 8.0])
    assert R.grid_starts(10.0, 2.0, 5.2) == pytest.approx([6.0, 8.0])
    assert R.grid_starts(10.0, 2.0, 9.5) == []


def _frames(t0, t1, bar, d, label=PENDING_LABEL):
    ts = np.arange(round(t0 * 10), round(t1 * 10)) / 10
    return [FrameOp(int(k * 10), float(k), bar, 0.0, label, False, d) for k in ts]


def test_agrees_and_rephased():
    starts = [4.0, 6.0, 8.0]
    on = [BarOp(BarInfo(1, 4.0, 2.0, PENDING_LABEL)), *_frames(4.0, 6.0, 1, 0)]
    on += [BarOp(BarInfo(2, 6.02, 2.0, PENDING_LABEL)), *_frames(6.1, 8.0, 2, 1)]
    on += [BarOp(BarInfo(3, 8.0, 2.0, PENDING_LABEL)), *_frames(8.0, 10.0, 3, 2)]
    assert R.agrees(on, starts, 0.2)
    hold = _frames(4.0, 6.0, 0, -1, "HOLD") + on[21:]
    assert not R.agrees(hold, starts, 0.2)
    off = [BarOp(BarInfo(1, 5.0, 3.0, PENDING_LABEL)), *_frames(5.0, 10.0, 1, 0)]
    assert not R.agrees(off, starts, 0.2)
    beat = BeatOp(BeatInfo(0, 5.0, 1, 120.0))
    bars = [Bar(7 + i, 20 + i, s, s + 2.0, PENDING_LABEL, meter=3) for i, s in enumerate(starts)]
    out = R.rephased([*off[:6], beat, *off[6:]], bars, 120.0, 3, shown=4.5)
    frames = [o for o in out if isinstance(o, FrameOp)]
    assert [f.index for f in frames] == [f.index for f in off if isinstance(f, FrameOp)]
    assert sum(isinstance(o, BeatOp) for o in out) == 1
    begins = [o for o in out if isinstance(o, BeginBarOp)]
    assert [b.decoder_bar for b in begins] == [20, 21, 22]
    infos = [o.info for o in out if isinstance(o, BarOp)]
    # the first bar began at 4.0 but frames up to 4.5 were shown: announced from 5.0
    assert [round(i.t, 6) for i in infos] == [5.0, 6.0, 8.0]
    for f in frames:
        b = bars[int((f.t - 4.0) // 2.0)]
        assert f.bar == b.index and f.decoder_bar == b.decoder_bar
        assert f.phase == pytest.approx((f.t - b.start) / 2.0)


def test_delay_line_take_from_and_push_back():
    dl = DelayLine(1.0, lambda op: op)
    ops = _frames(0.0, 1.0, 0, 0)
    dl.push(ops)
    tail = dl.take_from(0.55)
    assert [f.t for f in tail] == pytest.approx([0.6, 0.7, 0.8, 0.9])
    assert dl.first_frame_t() == 0.0 and len(dl) == 6
    dl.push(tail)
    assert dl.drain() == ops
    assert dl.last_out_t == pytest.approx(0.9)


def test_a_lost_lock_mid_show_is_re_gridded_at_the_relock():
    tr = synth_track(SR, meter=3, bpm=120.0, bars=24, silence_bar=10, silence_s=4.0, seed=5)
    eng, sink, st = _run(tr.y, 2)
    assert st["lost_lock_events"] >= 1 and st["relocks"] >= 1
    assert st["broadcast"]["regrids"] >= 2  # the start and the relock
    assert PENDING_LABEL not in {f[4] for f in sink.frames} | {b.label for b in sink.bars}
    assert [f[0] for f in sink.frames] == list(range(len(sink.frames)))
    # after the relock the bars shown lie on the music's downbeats again
    down = np.asarray(tr.beats)[np.asarray(tr.positions) == 1]
    gap_end = down[10]
    after = [b for b in sink.bars if gap_end - 0.05 <= b.t < down[-1]]
    assert after and not any(b.extra["hold"] for b in after)
    assert max(np.min(np.abs(down - b.t)) for b in after) < 0.06
