"""The live engine with fakes: frame rate and stamping, phase lock, transitions, faults,
controls, bounded state."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.audio.sources import ArraySource
from learn2dance.realtime.choreography.online_decoder import DEFAULT_MODE
from learn2dance.realtime.engine.engine import Engine, EngineConfig
from learn2dance.realtime.errors import ParameterError
from tests.support.fakes import (
    FakeBeat,
    FakeGenerator,
    FakeTracker,
    RecordingSink,
    fake_model,
    music,
)

SR = 22050


def make(seconds=12.0, bpm=120.0, cfg=None, tracker=None, y=None, **kw):
    model = fake_model(**kw)
    sink = RecordingSink()
    gen = FakeGenerator()
    tr = tracker or FakeTracker(SR, bpm=bpm, meter=model.meter)
    eng = Engine(model, [sink], cfg or EngineConfig(), tracker=tr, generator=gen, block_size=512)
    y = music(SR, seconds, bpm) if y is None else y
    return eng, sink, gen, model, ArraySource(y, SR, block_size=512)


def test_frames_fixed_rate_and_stamped_by_audio_clock():
    eng, sink, gen, model, src = make(seconds=10.0)
    st = eng.run(src)
    idx = np.array([f[0] for f in sink.frames])
    t = np.array([f[1] for f in sink.frames])
    assert np.array_equal(idx, np.arange(idx.size))
    np.testing.assert_allclose(np.diff(t), 1 / 60, atol=1e-9)
    # all frames whose time (plus the declared delay) is inside the audio were produced
    expect = int(np.floor((src.duration_s - st["pose_delay_ms"] / 1e3) * 60)) + 1
    assert abs(idx.size - expect) <= 1
    assert st["pose_frames"] == idx.size and sink.closed
    assert st["beats"] > 15 and st["bars"] >= 5


def test_bars_phase_locked_to_tracked_downbeats():
    eng, sink, gen, model, src = make(seconds=12.0, bpm=120.0)
    st = eng.run(src)
    per = 0.5
    downs = 0.25 + np.arange(0, 30) * 3 * per
    starts = np.array([f["t"] for f in st["figures"]])
    # each decoded bar starts on a downbeat of the fake tracker (within one frame)
    d = np.min(np.abs(starts[:, None] - downs[None, :]), axis=1)
    assert np.all(d < 1 / 60 + 1e-6), d
    # phase rises monotonically within a bar and wraps only at bar changes
    fr = sink.frames
    for a, b in zip(fr[:-1], fr[1:], strict=True):
        if a[2] == b[2]:
            assert b[3] >= a[3] - 1e-12
        else:
            assert b[3] < 0.2
    # the phase reaches ~1 at each bar end: bars span exactly their bar
    last_phase = {}
    for f in fr:
        last_phase[f[2]] = f[3]
    full = [last_phase[b] for b in sorted(last_phase)[1:-1]]
    assert min(full) > 0.95


class _SwingTracker(FakeTracker):
    """Bars of 1.5 s from 0.25 s whose beats are uneven: at 0, 0.35 and 1.0 s of the bar
    (evenly they would be at 0, 0.5 and 1.0), each predicting the next one exactly."""

    inner = (0.0, 0.35, 1.0)

    def process(self, block):
        x = np.asarray(block)
        self.n += x.shape[0]
        end = self.n / self.sr
        out = []
        while True:
            bar, k = divmod(self.k, 3)
            t = self.offset + 1.5 * bar + self.inner[k]
            if t + self.latency_s > end:
                break
            nb_bar, nb_k = divmod(self.k + 1, 3)
            nxt = self.offset + 1.5 * nb_bar + self.inner[nb_k]
            out.append(
                FakeBeat(self.k, t, k + 1, 1.0, 120.0, end, nxt, self.offset + 1.5 * (bar + 1))
            )
            self.k += 1
        return out


def test_bar_phase_is_beat_locked_to_uneven_beats():
    """Beat k of a bar is at bar phase k / meter when it is played, even when the beats are
    unevenly spaced (the bar clock aims at each reported beat, then at the predicted next
    one), and the phase still never runs backwards."""
    eng, sink, gen, model, src = make(seconds=12.0, tracker=_SwingTracker(SR, meter=3))
    st = eng.run(src)
    assert st["bars"] >= 5
    t = np.array([f[1] for f in sink.frames])
    bar = np.array([f[2] for f in sink.frames])
    ph = np.array([f[3] for f in sink.frames])
    checked = 0
    for b0 in 0.25 + 1.5 * np.arange(2, 7):
        for k, off in ((1, 0.35), (2, 1.0)):
            i = int(np.argmin(np.abs(t - (b0 + off))))
            assert abs(ph[i] - k / 3) < 0.02, (b0, k, ph[i])
            checked += 1
    assert checked == 10
    same = bar[1:] == bar[:-1]
    assert np.all(np.diff(ph)[same] >= -1e-12)


def test_committed_transitions_always_allowed():
    eng, sink, gen, model, src = make(seconds=20.0, p_forbid=0.7, n=8)
    st = eng.run(src)
    labs = [f["label"] for f in st["figures"]]
    idx = [model.labels.index(x) for x in labs]
    assert len(idx) > 8
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        assert np.isfinite(model.log_A[a, b])
    assert [b[0] for b in gen.bars[1:]] == [x.label for x in sink.bars[1:]]


def test_faults_nan_clipping_silence_dropout_tempo_jump():
    """NaN bursts, clipping, a 3 s dropout and a +15% tempo jump: frames never stop, lock
    is lost during the dropout (hold bars) and the figure stream resumes."""
    y = music(SR, 30.0, 120.0)
    y[int(4 * SR) : int(4.5 * SR)] = np.nan
    y[int(6 * SR) : int(7 * SR)] *= 8.0
    y[int(10 * SR) : int(13 * SR)] = 0.0
    y[int(5 * SR) : int(5 * SR) + 100] = np.inf

    def tempo(t):
        return 120.0 if t < 18 else 138.0

    tr = FakeTracker(SR, meter=3, tempo_fn=tempo)
    cfg = EngineConfig(lost_lock_s=1.8)
    eng, sink, gen, model, src = make(y=y, tracker=tr, cfg=cfg)
    st = eng.run(src)
    t = np.array([f[1] for f in sink.frames])
    np.testing.assert_allclose(np.diff(t), 1 / 60, atol=1e-9)
    assert t[-1] > 29.5
    assert st["nonfinite_blocks"] >= 2 and st["clipped_blocks"] >= 10
    assert st["lost_lock_events"] >= 1 and st["hold_bars"] >= 1 and st["relocks"] >= 1
    after = [f for f in st["figures"] if f["t"] > 14.0]
    assert len(after) >= 5
    # after the tempo jump the bars follow the new tempo (3 beats at 138 BPM)
    late = np.array([f["t"] for f in st["figures"] if f["t"] > 20.0])
    np.testing.assert_allclose(np.diff(late), 3 * 60 / 138, atol=0.02)
    # a hold figure is danced while unlocked
    assert any(b.extra["hold"] for b in sink.bars[1:])


def test_controls_mode_lag_figure_pause_stop():
    eng, sink, gen, model, src = make(seconds=14.0, p_forbid=0.0)
    eng.submit("mode", "likely")
    eng.submit("lag", 2)
    eng.submit("seed", 3)
    eng.submit("mode", "nonsense")  # rejected
    eng.submit("figure", "F4")
    eng.submit("figure", "NOPE")  # rejected
    eng.submit("tempo", 128.0)
    eng.submit("meter", 3)
    eng.submit("accent", 0.35)
    eng.submit("accent", 1.5)  # rejected: out of range
    src.start()
    eng.start(src)
    while (blk := src.read()) is not None:
        eng.process_block(*blk)
        if blk[0] > 8 * SR and not eng.status().paused:
            eng.submit("pause")
        if blk[0] > 10 * SR and eng.status().paused:
            eng.submit("stop")
        if eng.status().stopped:
            break
    eng.finish()
    st = eng.stats()
    assert st["decoder"]["mode"] == "likely" and st["decoder"]["lag"] == 2
    assert st["control_messages"]["accepted"] >= 8
    assert st["control_messages"]["rejected"] == 3
    assert eng.tracker.hints == [128.0]
    assert gen.accent == 0.35
    assert st["figures"][0]["label"] == "F4" and st["figures"][0]["how"] == "forced"
    # paused: frames keep coming with a frozen pose; stop ends the run early
    assert st["audio_seconds"] < 11.0
    assert len(st["smoothed"]) >= st["bars"] - 1


def test_forced_figure_refused_if_forbidden():
    eng, sink, gen, model, src = make(seconds=10.0, p_forbid=0.9, n=6)
    src.start()
    eng.start(src)
    forced = False
    while (blk := src.read()) is not None:
        eng.process_block(*blk)
        if eng.st.bars == 2 and not forced:
            cur = model.labels.index(eng.status().figure)
            bad = np.flatnonzero(~np.isfinite(model.log_A[cur]))
            eng.submit("figure", model.labels[int(bad[0])])
            forced = True
    eng.finish()
    st = eng.stats()
    assert st["control_messages"]["refused_figures"] == 1
    assert any("refused" in m for m in st["messages"])


def test_control_queue_bounded():
    eng, *_ = make(seconds=1.0)
    ok = [eng.submit("lag", 1) for _ in range(200)]
    assert sum(ok) == eng.cfg.control_queue
    # counted once, as queue_full (the OSC server counts it as its rejection)
    assert eng.st.control_queue_full == 200 - eng.cfg.control_queue
    assert eng.st.control_rejected == 0


def test_control_work_per_block_bounded():
    from learn2dance.realtime.engine.engine import CONTROL_PER_BLOCK

    eng, sink, gen, model, src = make(seconds=2.0)
    for i in range(40):
        eng.submit("seed", i)
    src.start()
    eng.start(src)
    eng.process_block(*src.read())
    assert eng.st.control_accepted == CONTROL_PER_BLOCK
    assert eng.control.qsize() == 40 - CONTROL_PER_BLOCK  # the rest wait
    eng.process_block(*src.read())
    assert eng.st.control_accepted == 2 * CONTROL_PER_BLOCK


def test_lag_changes_mid_show_keep_the_show_running():
    """Issue 23: /l2d/lag 5 at t = 15 s ended the show at the next bar (KeyError in the
    decoder's backtrack); a huge lag then /l2d/stop crashed in flush."""
    eng, sink, gen, model, src = make(seconds=30.0, p_forbid=0.0)
    src.start()
    eng.start(src)
    sent = set()
    while (blk := src.read()) is not None:
        t = blk[0] / SR
        for at, lag in ((5.0, 2), (15.0, 5), (20.0, 64), (25.0, 0)):
            if t > at and at not in sent:
                eng.submit("lag", lag)
                sent.add(at)
        if t > 29.0:
            eng.submit("lag", 10**9)  # refused, counted
            eng.submit("stop")
        eng.process_block(*blk)
        if eng.status().stopped:
            break
    eng.finish()
    st = eng.stats()
    assert st["decoder"]["lag"] == 0
    assert st["control_messages"]["rejected"] >= 1
    bars = [s["bar"] for s in st["smoothed"]]
    assert bars == sorted(set(bars)) and len(bars) >= st["bars"] - 2


def test_config_validation():
    from learn2dance.realtime.errors import ParameterError

    with pytest.raises(ParameterError):
        EngineConfig(mode="foo")
    with pytest.raises(ParameterError):
        EngineConfig(lag=-1)
    with pytest.raises(ParameterError):
        EngineConfig(fps=0)


class _OrderedGenerator:
    """A generator whose poses depend on every earlier call (like FigureStream's rng and
    continuity): frames from the pose thread must equal the inline ones exactly."""

    def __init__(self):
        self.calls = []
        self.acc = 0.0

    def begin_bar(self, label, *, duration_s):
        self.calls.append(("begin", label, round(duration_s, 9)))
        self.acc = self.acc * 0.5 + len(self.calls) + duration_s

    def set_duration(self, d):
        self.calls.append(("dur", round(d, 9)))
        self.acc += d

    def pose(self, phase):
        self.calls.append(("pose", round(phase, 12)))
        self.acc = self.acc * 0.999 + phase

        class P:
            pass

        p = P()
        p.root_pos = np.array([self.acc, 0.0, 0.0])
        p.angles = np.full((2, 3), self.acc)
        return p


class _PoseSink(RecordingSink):
    def on_frame(self, f):
        self.frames.append((f.index, f.t, f.bar, f.bar_phase, f.label, float(f.root_pos[0])))


def test_pose_thread_and_deferred_frames_equal_inline():
    out = []
    for threaded, defer in ((True, False), (False, True), (False, False)):
        model = fake_model()
        sink, gen = _PoseSink(), _OrderedGenerator()
        cfg = EngineConfig(pose_thread=threaded, defer_bar_poses=defer)
        tr = FakeTracker(SR, bpm=126.0, meter=model.meter)
        eng = Engine(model, [sink], cfg, tracker=tr, generator=gen, block_size=512)
        eng.run(ArraySource(music(SR, 8.0, 126.0), SR, block_size=512))
        out.append((gen.calls, sink.frames, [(b.index, b.label) for b in sink.bars]))
    for o in out[1:]:  # pose thread, deferred inline, plain inline
        assert o[0] == out[0][0]  # same generator calls in the same order
        assert o[1] == out[0][1] and len(o[1]) > 400  # identical frames
        assert o[2] == out[0][2]


class _BrokenSink(RecordingSink):
    name = "broken"

    def start(self, info):
        raise RuntimeError("no display")


def test_sink_that_fails_to_start_is_an_error_unless_optional():
    from learn2dance.realtime.errors import L2DError

    ok = RecordingSink()
    eng, *_, src = make(seconds=2.0)
    eng.sinks = [ok, _BrokenSink()]
    with pytest.raises(L2DError, match="broken.*no display"):
        eng.run(src)
    assert ok.closed  # the sinks already started are closed
    eng, sink, *_, src = make(seconds=2.0)
    bad = _BrokenSink()
    bad.optional = True
    eng.sinks = [sink, bad]
    st = eng.run(src)
    assert st["sink_errors"] == 1 and st["pose_frames"] > 0
    assert any("optional sink broken" in m for m in st["messages"])


def test_next_label_live_is_an_allowed_prediction():
    eng, sink, gen, model, src = make(seconds=10.0)
    eng.run(src)
    dec = [b for b in sink.bars if not b.extra["hold"]]
    assert dec and all(b.extra["next_is_prediction"] for b in dec)
    for b in dec:
        i, j = model.labels.index(b.label), model.labels.index(b.next_label)
        assert np.isfinite(model.log_A[i, j])


def test_engine_tracker_uses_the_model_tempo_prior():
    """The default tracker's tempo prior is centred on the model's training tempo (unless
    ``model_tempo=False``); a model without one gets the tracker's generic prior."""

    def prior_peak(eng):
        # the network tracker's bar pointer (_bp) or the classic tracker's beat states (_ss)
        ss = getattr(eng.tracker, "_bp", None) or eng.tracker._ss
        return float(ss.bpm_of_tempo[int(np.argmax(ss.tempo_prior))])

    from learn2dance.realtime.beats.factory import DEFAULT_ACTIVATION

    generic = 120.0 if DEFAULT_ACTIVATION == "network" else 110.0
    base = fake_model()
    m = fake_model(tempo_prior=(87.0, 0.3))
    eng = Engine(m, [RecordingSink()], EngineConfig(), generator=FakeGenerator())
    assert abs(prior_peak(eng) / 87.0 - 1) < 0.03
    eng = Engine(m, [RecordingSink()], EngineConfig(model_tempo=False), generator=FakeGenerator())
    assert abs(prior_peak(eng) / generic - 1) < 0.03
    eng = Engine(base, [RecordingSink()], EngineConfig(), generator=FakeGenerator())
    assert abs(prior_peak(eng) / generic - 1) < 0.03
    assert m.tracker_kwargs() == {"tempo_prior_bpm": 87.0, "tempo_prior_octaves": 0.3}
    assert m.tracker_kwargs(False) == {} and base.tracker_kwargs() == {}


def test_forced_figure_with_ngram_states_picks_the_reachable_state():
    """n-gram models: several decoding states dance the same figure. States 0..5 dance
    F0 F1 F2 F0 F1 F2 and each state may only go to the next one, so after state 0 (F0)
    only state 1 dances F1: /l2d/figure F1 must commit state 1, not be refused because
    another state of F1 (state 4) is not reachable from there."""
    import dataclasses

    base = fake_model(n=6, p_forbid=0.0)
    with np.errstate(divide="ignore"):
        A = np.log(np.roll(np.eye(6), 1, axis=1))  # s -> s + 1 only
    model = dataclasses.replace(
        base,
        groups=np.zeros((6, 6), bool),
        state_label=np.array([0, 1, 2, 0, 1, 2]),
        state_log_A=A,
        state_log_start=np.log(np.full(6, 1 / 6)),
    )
    sink = RecordingSink()
    eng = Engine(
        model,
        [sink],
        EngineConfig(),
        tracker=FakeTracker(SR, bpm=120.0, meter=3),
        generator=FakeGenerator(),
        block_size=512,
    )
    src = ArraySource(music(SR, 14.0, 120.0), SR, block_size=512)
    src.start()
    eng.start(src)
    forced_at = None
    while (blk := src.read()) is not None:
        eng.process_block(*blk)
        if forced_at is None and eng.st.bars >= 2 and eng.decoder.committed:
            last = max(eng.decoder.committed)
            if eng.decoder.committed[last] == 0:  # F0 in state 0: only state 1 (F1) next
                eng.submit("figure", "F1")
                forced_at = last + 1
    eng.finish()
    st = eng.stats()
    assert forced_at is not None
    assert st["control_messages"]["refused_figures"] == 0
    forced = [f for f in st["figures"] if f["how"] == "forced"]
    assert forced and forced[0]["label"] == "F1"
    # every committed state followed the only allowed transition
    states = [eng.decoder.committed[b] for b in sorted(eng.decoder.committed)]
    assert all(b == (a + 1) % 6 for a, b in zip(states[:-1], states[1:], strict=True))


def test_bar_cut_short_does_not_rush_the_figure():
    """Beats that return 50 ms into a hold bar cut it short. The bar clock must not rush
    the rest of the figure into a frame or two (on a real model that was a whole bar of
    root travel, ~70 cm, in one frame): the phase never advances faster than
    ``max_phase_rate`` (default 1.5) times the rate of a bar at the current tempo, and the
    next bar continues from there."""
    tr = FakeTracker(SR, bpm=120.0, meter=3, offset_s=2.05)
    eng, sink, gen, model, src = make(seconds=8.0, tracker=tr)
    st = eng.run(src)
    assert st["bars"] >= 2 and st["hold_bars"] >= 1
    fr = sink.frames
    steps = [b[3] - a[3] for a, b in zip(fr[:-1], fr[1:], strict=True) if a[2] == b[2]]
    cap = EngineConfig().max_phase_rate * (1 / 60) / min(EngineConfig().default_bar_s, 1.5)
    assert EngineConfig().max_phase_rate <= 1.5
    assert max(steps) <= cap + 1e-9, max(steps)


def test_max_phase_rate_bounds_a_shortened_bar():
    """A downbeat far earlier than predicted shortens the bar: the clock speeds up to at
    most max_phase_rate x the tempo's bar rate (a figure played at 2x made a heel move
    20+ cm in one frame on real songs), and the setting is validated."""
    from learn2dance.realtime.engine.bar_clock import Bar

    for rate in (1.5, 1.2):
        eng, *_ = make(seconds=2.0, cfg=EngineConfig(max_phase_rate=rate))
        eng.clock.nominal_bar_s = 2.0
        eng.clock.begin(Bar(0, 0, 0.0, 2.0, "F0"))
        for k in range(1, 31):
            eng._advance_to(k / 60)
        eng.clock.bar.end = 1.0  # the next downbeat comes at 1.0 s instead of 2.0 s
        ph0 = eng.clock.phase
        steps = []
        for k in range(31, 60):
            eng._advance_to(k / 60)
            steps.append(eng.clock.phase - ph0)
            ph0 = eng.clock.phase
        assert max(steps) <= rate / 60 / 2.0 + 1e-9, (rate, max(steps))
        assert max(steps) >= 0.99 * rate / 60 / 2.0, (rate, max(steps))  # it does hurry
    with pytest.raises(ParameterError):
        EngineConfig(max_phase_rate=0.5)


def test_rate_cap_lets_an_exact_short_bar_complete():
    """The rate cap uses the shorter of the tempo's bar and the bar's planned length, so a
    short bar planned exactly (look-ahead replay, where the tempo estimate is not updated
    per beat) still plays its whole figure."""
    from learn2dance.realtime.engine.bar_clock import Bar

    eng, *_ = make(seconds=2.0)
    eng.clock.nominal_bar_s = 2.0  # a stale tempo-based bar length
    eng.clock.begin(Bar(0, 0, 0.0, 0.8, "F0"))
    for k in range(1, 48):  # up to 0.783 s, before the bar's end
        eng._advance_to(k / 60)
    assert eng.clock.phase > 0.95, eng.clock.phase


def test_resume_blends_from_the_held_pose():
    """/l2d/resume eases from the held pose into the live dance over resume_blend_s
    instead of snapping; the blend ends exactly on the live pose."""

    class AngleSink(RecordingSink):
        def on_frame(self, f):
            self.frames.append((f.index, f.t, f.bar, f.bar_phase, float(f.angles[0, 0])))

    for blend_s in (0.3, 0.0):
        model = fake_model()
        sink = AngleSink()
        eng = Engine(
            model,
            [sink],
            EngineConfig(resume_blend_s=blend_s),
            tracker=FakeTracker(SR, meter=model.meter),
            generator=FakeGenerator(),  # pose angles = the bar phase
            block_size=512,
        )
        src = ArraySource(music(SR, 10.0), SR, block_size=512)
        src.start()
        eng.start(src)
        while (blk := src.read()) is not None:
            # bars of 1.5 s from 0.25 s: paused at phase ~0.7, resumed at phase ~0.2 of
            # the next bar, so the held and the live pose differ by half a bar
            if 4.3 * SR < blk[0] < 4.5 * SR and not eng.status().paused:
                eng.submit("pause")
            if blk[0] > 5.05 * SR and eng.status().paused:
                eng.submit("resume")
            eng.process_block(*blk)
        eng.finish()
        fr = sink.frames
        held = [f for f in fr if 4.45 < f[1] < 5.0]
        assert len(held) > 20 and len({f[4] for f in held}) == 1  # frozen while paused
        i0 = next(i for i, f in enumerate(fr) if f[1] > 5.0 and f[4] != held[0][4])
        n = round(blend_s * 60)
        for k in range(i0 + n + 1, i0 + n + 10):  # after the blend: the live pose
            assert fr[k][4] == pytest.approx(fr[k][3], abs=1e-12)
        if blend_s > 0:
            jumps = [abs(fr[k][4] - fr[k - 1][4]) for k in range(i0, i0 + n)]
            gap = abs(fr[i0 + n][3] - held[0][4])
            assert gap > 0.2 and max(jumps) < 0.25 * gap  # no single-frame snap
        else:
            assert fr[i0][4] == pytest.approx(fr[i0][3], abs=1e-12)  # snaps back at once


def test_multi_meter_model_dances_each_bar_with_its_meters_figures():
    """A model trained in 3/4 and 4/4 (the demo corpus): the tracker estimates the meter
    among the model's meters, and every bar is danced with figures of the tracked meter
    (and told the meter), also after the meter changes. Before, the tracker was fixed to
    the model's most common meter and any figure could land on any bar."""

    masks = {3: np.array([1, 1, 1, 0, 0, 0], bool), 4: np.array([0, 0, 0, 1, 1, 1], bool)}
    unit_meters = {f"F{i}": [3] if i < 3 else [4] for i in range(6)}
    model = fake_model(n=6, p_forbid=0.0, meter=4, meters=(3, 4), unit_meters=unit_meters)
    assert all(np.array_equal(model.decoding_states().meter_masks[m], masks[m]) for m in (3, 4))
    assert model.multi_meter and model.tracked_meters == (3, 4)
    # the default tracker estimates the meter among the model's meters
    eng0 = Engine(model, [], EngineConfig(), generator=FakeGenerator(), block_size=512)
    assert eng0.tracker.meters == (3, 4)
    tr = FakeTracker(SR, bpm=120.0, meter=3)
    gen = FakeGenerator()
    eng = Engine(model, [], EngineConfig(), tracker=tr, generator=gen, block_size=512)
    src = ArraySource(music(SR, 24.0, 120.0), SR, block_size=512)
    src.start()
    eng.start(src)
    switched = False
    while (blk := src.read(timeout_s=1.0)) is not None:
        if not switched and blk[0] >= 12 * SR:
            eng.submit("meter", 4)  # the music turns 4/4
            switched = True
        eng.process_block(*blk)
    eng.finish()
    st = eng.stats()
    figs = [(f["t"], f["label"]) for f in st["figures"]]
    assert len(figs) >= 8
    for t, lab in figs:
        want = masks[3] if t < 12.0 else masks[4]
        if t > 12.0 + 1.6:  # the bar running at the switch may end under either meter
            assert want[int(lab[1:])], (t, lab)
        elif t < 12.0:
            assert want[int(lab[1:])], (t, lab)
    got = [m for m in gen.meters if m is not None]
    assert 3 in got and 4 in got and got[0] == 3
    # single-meter models: nothing changes (no meter passed to the generator)
    eng2, _, gen2, _, src2 = make(seconds=6.0)
    eng2.run(src2)
    assert gen2.meters and all(m is None for m in gen2.meters)


def test_model_meter_the_tracker_cannot_follow_is_estimated():
    """A model trained in 5/4 (the corpus format allows 1-16 beats per bar) runs live: the
    default tracker estimates the meter among 2, 3, 4 (as l2d synth does) instead of the
    engine refusing to start."""
    eng = Engine(fake_model(meter=5), [], EngineConfig(), generator=FakeGenerator())
    assert eng.tracker.meters == (2, 3, 4)


def test_status_is_a_read_only_view_of_the_show():
    """``Engine.status()``: audio time, tempo, bar, figure, next figure, meter, beat lock,
    taken between blocks, agree with what the sinks were told and with the stats."""
    import dataclasses

    from learn2dance.realtime.engine.status import EngineStatus

    y = music(SR, 12.0, 120.0)
    y[int(7.0 * SR) :] = 0.0  # silence from 7 s: the fake tracker stops reporting beats
    # inline, not deferred: the sinks hear of a bar in the block that begins it
    eng, sink, gen, model, src = make(y=y, cfg=EngineConfig(defer_bar_poses=False))
    s0 = eng.status()
    assert isinstance(s0, EngineStatus) and s0.bar == -1 and s0.figure == ""
    assert s0.time_s == 0.0 and not s0.locked and s0.hold
    src.start()
    eng.start(src)
    seen = []
    while (blk := src.read()) is not None:
        eng.process_block(*blk)
        now = eng.status()
        assert now.time_s == pytest.approx((blk[0] + len(blk[1])) / SR)
        assert now.bar == sink.bars[-1].index and now.figure == sink.bars[-1].label
        assert now.next_figure == sink.bars[-1].next_label
        assert now.beats == eng.st.beats and now.bars == eng.st.bars
        seen.append(now)
    eng.finish()
    with pytest.raises(dataclasses.FrozenInstanceError):
        seen[-1].bar = 0
    mid = [s for s in seen if 3.0 < s.time_s < 6.5]
    assert mid and all(s.locked and not s.hold for s in mid)
    assert all(s.tempo_bpm == pytest.approx(120.0) and s.meter == 3 for s in mid)
    assert all(0.0 <= s.bar_phase < 1.0 for s in seen)
    assert [s.bar for s in seen] == sorted(s.bar for s in seen)
    assert all(s.mode == DEFAULT_MODE and not s.paused and not s.stopped for s in seen)
    late = [s for s in seen if s.time_s > 10.0]
    assert late and all(not s.locked and s.hold for s in late)  # lock lost: hold bars
    assert late[-1].figure == eng.hold_label


def test_pose_path_takes_typed_operations_only():
    """The pose path's operations are frozen dataclasses; the old string-dispatched tuples
    are refused instead of being silently ignored."""
    import dataclasses

    from learn2dance.realtime.engine.ops import BeginBarOp, FrameOp, SetDurationOp

    eng, sink, gen, model, src = make(seconds=1.0)
    eng.start(src)
    eng.poses.execute(BeginBarOp("F1", 1.5))
    eng.poses.execute(SetDurationOp(1.25))
    eng.poses.execute(FrameOp(7, 0.5, 3, 0.25, "F1", False))
    assert gen.bars[-1] == ("F1", 1.5) and gen.meters[-1] is None
    assert gen.durations[-1] == 1.25
    assert sink.frames[-1] == (7, 0.5, 3, 0.25, "F1")
    with pytest.raises(TypeError):
        eng.poses.execute(("begin", "F1", 1.5))
    with pytest.raises(dataclasses.FrozenInstanceError):
        BeginBarOp("F1", 1.5).label = "F2"
    eng.finish()


def test_sinks_start_before_the_source_and_close_when_it_fails():
    """A source that plays its sound starts the show's clock: the sinks (an output
    process, a window) start before it, so no start-up delays the first frames; a source
    that fails to start still closes the sinks that started."""
    from learn2dance.realtime.errors import AudioError

    order: list[str] = []
    eng, sink, gen, model, src = make(seconds=2.0)
    sink_start, src_start = sink.start, src.start
    sink.start = lambda info: (order.append("sink"), sink_start(info))[1]
    src.start = lambda: (order.append("source"), src_start())[1]
    eng.run(src)
    assert order == ["sink", "source"]

    eng, sink, gen, model, src = make(seconds=2.0)

    def broken() -> None:
        raise AudioError("no such device")

    src.start = broken
    with pytest.raises(AudioError, match="no such device"):
        eng.run(src)
    assert sink.closed
