"""The live engine: audio blocks in, beat-locked pose frames out.

Pipeline (one thread, driven by the audio source; see ``docs/live.md``)::

    source.read() -> sanitise (NaN/inf -> 0, clip to [-1, 1]) -> audio history ring
        -> BeatTracker.process(block) -> beats -> bar clock
        -> at each bar end: bar_cscc (the training feature code) -> MeasureScorer
           -> OnlineDecoder.observe -> OnlineDecoder.commit(next bar)
        -> FigureStream.begin_bar(label, duration) ; FigureStream.pose(phase)
        -> PoseFrame at fixed rate (default 60 Hz), stamped k / fps seconds of audio
        -> sinks (avatar, OSC, VMC, BVH recorder ...)

**Time** is the audio sample counter: a block starting at sample ``s`` covers audio time
``[s / sr, (s + n) / sr)``. Pose frame ``k`` is stamped ``k / fps`` and is produced once
the audio clock has passed ``k / fps + pose_delay_s``; the delay (default: the tracker's
declared latency plus one block) lets the beat that starts a bar be reported before the
frame that needs it. It is stated in the stats (``pose_delay_ms``).

**Bar clock (phase lock)**: the bar phase reaches 1 exactly at the bar's expected end,
never jumps, never runs backwards, and is beat-locked within the bar (see
:mod:`.bar_clock`). At the bar end the bar's CSCC is computed over ``[S, E)`` with
:func:`~learn2dance.realtime.choreography.cscc.bar_cscc` (context samples on both sides, as in
training), scored, observed by the decoder, and the next bar's figure is committed
(:mod:`.decisions`, :mod:`.bars`).

**Lost beat lock.** When no beat has been reported for ``max(lost_lock_s, 1.25 bars)`` of audio
(silence, dropout, chaos), the next bars are *hold bars*: the avatar dances the model's
hold figure (a label containing ``HOLD`` if the model has one, else its most likely
start figure) at the last tempo, nothing is decoded, and the decoder restarts from its
start distribution when beats return. Pose frames never stop.

**Replay with look-ahead** (``lookahead >= 1``, file sources only): the file is analysed
before playback exactly as ``l2d synth`` does (offline beat/bar tracking of the whole
file, CSCC of the whole file cut into bars, all bars scored), and the decoder sees, when
it commits bar ``t``, the evidence of bars ``< t + lookahead``. The bar clock then follows
the analysed bar boundaries exactly. With a look-ahead of at least the whole piece the
committed figures equal ``l2d synth``'s (tested).

The parts, one job each: :mod:`.config` (settings), :mod:`.bar_clock` (bar clock, phase
lock, beat aiming), :mod:`.decisions` (bar scores, online decoding, commits),
:mod:`.streaming_features` (per-block bar features), :mod:`.lookahead` (replay
analysis), :mod:`.pose_path` / :mod:`.ops` / :mod:`.pose_thread` (generator and sink
calls as typed operations), :mod:`.controls` (OSC control commands), :mod:`.stats` and
:mod:`.status` (what the engine reports). This module is the loop that drives them.
"""

from __future__ import annotations

import logging
import math
import queue
import time
from typing import Any

import numpy as np

from learn2dance.realtime.audio.sources import AudioSource
from learn2dance.realtime.choreography.model import DanceModel
from learn2dance.realtime.clock.base import BarClockSource
from learn2dance.realtime.engine.audio_history import AudioHistory
from learn2dance.realtime.engine.bar_clock import BarClock
from learn2dance.realtime.engine.bars import BarSequence
from learn2dance.realtime.engine.config import EngineConfig
from learn2dance.realtime.engine.controls import apply_control
from learn2dance.realtime.engine.decisions import FigureDecisions
from learn2dance.realtime.engine.defaults import default_generator, default_tracker
from learn2dance.realtime.engine.delay_line import DelayLine
from learn2dance.realtime.engine.lookahead import analyse_file
from learn2dance.realtime.engine.ops import (
    PENDING_LABEL,
    BeatOp,
    FrameOp,
    PrepareOp,
    SetDurationOp,
)
from learn2dance.realtime.engine.pose_path import PosePath
from learn2dance.realtime.engine.protocols import Generator, Tracker
from learn2dance.realtime.engine.sinks import BeatInfo, ShowInfo, Sink
from learn2dance.realtime.engine.stats import (
    EngineStats,
    EngineTimings,
    LogLimiter,
    load_average,
    osc_datagrams,
)
from learn2dance.realtime.engine.stats import log as stats_log
from learn2dance.realtime.engine.status import EngineStatus
from learn2dance.realtime.errors import L2DError, ParameterError

#: broadcast mode: the delay is this many times ``delay_bars`` bars at the model's tempo
BROADCAST_MARGIN = 1.5
#: broadcast mode, paced by the output's DAC times: the delay line lets a frame out this
#: long before its sound is due (more than a block, the input backlog beyond a block and
#: a slow block: it waits in the output process for its time)
PACE_AHEAD_S = 0.1
#: control commands applied per audio block at most (a flood waits in the bounded queue)
CONTROL_PER_BLOCK = 8

__all__ = ["Engine", "EngineConfig", "EngineStatus", "default_generator", "default_tracker"]


class Engine:
    """The live pipeline. ``run(source)`` drives it to the end; ``process_block`` is one
    step (tests drive it directly). ``submit(cmd, *args)`` is thread-safe (OSC control);
    :meth:`status` is the public, read-only view of where the show is.

    Parameters
    ----------
    model : DanceModel (``DanceModel.load(model_dir)``)
    sinks : outputs (each optional); called from the engine thread, must not block
    config : EngineConfig
    tracker : a BeatTracker-like stage (default: :func:`default_tracker`)
    generator : a FigureStream-like pose generator (default: :func:`default_generator`)
    clock : an external bar clock (Ableton Link, MIDI clock: :mod:`learn2dance.realtime.clock`)
        that leads while it has beats; the audio tracker leads otherwise (default: none)
    """

    def __init__(
        self,
        model: DanceModel,
        sinks: list[Sink] | None = None,
        config: EngineConfig | None = None,
        *,
        tracker: Tracker | None = None,
        generator: Generator | None = None,
        block_size: int = 512,
        clock: BarClockSource | None = None,
    ) -> None:
        self.model = model
        self.cfg = cfg = config or EngineConfig()
        self.sr = int(model.sample_rate)
        self.block_size = int(block_size)
        self.tracker = tracker if tracker is not None else default_tracker(model, cfg)
        self.gen = generator if generator is not None else default_generator(model, cfg)
        self.st = EngineStats()
        self.timings = EngineTimings()
        self.history = AudioHistory(int(cfg.history_s * self.sr))
        self.decisions = FigureDecisions(model, cfg, self.tracker, self.st, self.history)
        self.decoder = self.decisions.decoder
        self.labels = self.decisions.labels  #: the decoding states' labels
        self.poses = PosePath(self.gen, list(sinks or []), cfg, self.st, self.timings.gen_ms)
        self.clock = BarClock(cfg.default_bar_s, cfg.max_phase_rate)
        self.bars = BarSequence(
            model, cfg, self.clock, self.decisions, self.poses, self.st, self.timings
        )
        self.hold_label = self.bars.hold_label
        self.control: queue.Queue = queue.Queue(maxsize=cfg.control_queue)
        self._control_log = LogLimiter(per_s=5)
        if cfg.pose_delay_s is None:
            lat = float(getattr(self.tracker, "latency_s", 0.0))
            self.pose_delay_s = lat + self.block_size / self.sr
        else:
            self.pose_delay_s = float(cfg.pose_delay_s)
        self.delay_s = self._broadcast_delay_s()  #: broadcast mode: output delay (s)
        if cfg.delay_bars:
            # a frame leaves in the block whose middle is nearest its delayed time
            half_block = 0.5 * self.block_size / self.sr
            self.poses.delay = DelayLine(self.delay_s - half_block, self.decisions.resolve)
        self.paused = False  #: ``/l2d/pause``: the avatar holds its pose
        self.stopped = False  #: ``/l2d/stop``: the run ends after this block
        self.extra_stats: dict[str, Any] = {}
        self.ext_clock = clock
        self.clock_source = "audio"  #: the clock the beats come from now
        self.clock_switches: list[tuple[float, str]] = []  #: (audio time, clock)
        self._gen_prepares = hasattr(self.gen, "prepare")  # optional Generator method
        self._next_frame = 0  # index of the next pose frame
        self._prepared_bar = -2  # show bar whose successor's random draws are done
        self._next_replay_beat = 0  # next analysed beat to report (look-ahead replay)
        self._bars_at_block = 0  # bars begun before this block (bar-boundary blocks)
        self._started = False
        self._finished = False
        self._wall0 = self._wall_s = self._cpu0 = self._cpu_s = 0.0

    def _broadcast_delay_s(self) -> float:
        """Broadcast mode: how long every output is held back: ``EngineConfig.delay_s``,
        else ``delay_bars`` bars at the model's training tempo (2 s bars without one)
        times 1.5 (a bar is committed once the next L - 1 bars are heard: music down to
        2/3 of the model's tempo keeps its full look-ahead), plus the pose delay. 0 off."""
        cfg = self.cfg
        if not cfg.delay_bars:
            return 0.0
        if cfg.delay_s is not None:
            return float(cfg.delay_s)
        bpm = self.model.tracker_kwargs(True).get("tempo_prior_bpm")
        bar_s = self.model.meter * 60.0 / bpm if bpm else cfg.default_bar_s
        return cfg.delay_bars * bar_s * BROADCAST_MARGIN + self.pose_delay_s

    @property
    def sinks(self) -> list[Sink]:
        """The outputs (a sink that fails to start with ``optional = True`` is dropped)."""
        return self.poses.sinks

    @sinks.setter
    def sinks(self, sinks: list[Sink]) -> None:
        self.poses.sinks = list(sinks)

    # ------------------------------------------------------------------ status
    def status(self) -> EngineStatus:
        """Where the show is now (a frozen snapshot; see :class:`EngineStatus`)."""
        bar = self.clock.bar
        t = self.st.audio_samples / self.sr
        tempo = self.clock.tempo_bpm
        analysis = self.decisions.analysis
        if tempo <= 0 and analysis is not None:
            tempo = float(analysis.tempo_bpm)
        return EngineStatus(
            time_s=t,
            tempo_bpm=tempo,
            bar=bar.index if bar is not None else -1,
            # broadcast: the heard bar's figure is decided delay_bars bars later ("")
            figure=bar.label if bar is not None and bar.label != PENDING_LABEL else "",
            next_figure=self.bars.next_label,
            meter=int((bar.meter if bar is not None else None) or self.model.meter),
            locked=self.clock.locked_at(t, self.cfg.lost_lock_s),
            hold=bar is None or bar.hold,
            bar_phase=float(self.clock.phase),
            beats=self.st.beats,
            bars=self.st.bars,
            paused=self.paused,
            stopped=self.stopped,
            mode=str(self.decoder.mode),
            clock=self.clock_source,
        )

    # ------------------------------------------------------------------ control
    def submit(self, cmd: str, *args: Any) -> bool:
        """Queue a control command (any thread). False if full (counted in
        ``control_messages.queue_full``; the OSC server counts it as its rejection)."""
        try:
            self.control.put_nowait((cmd, args))
            return True
        except queue.Full:
            self.st.control_queue_full += 1
            return False

    def _apply_controls(self) -> None:
        """Apply at most CONTROL_PER_BLOCK queued commands (the rest wait a block)."""
        if self.control.empty():  # the usual block: no exception raised and caught
            return
        for _ in range(CONTROL_PER_BLOCK):
            try:
                cmd, args = self.control.get_nowait()
            except queue.Empty:
                return
            try:
                apply_control(self, cmd, args)
                self.st.control_accepted += 1
                self._log_control(f"control {cmd} {str(args)[:80]}: accepted", logging.INFO)
            except (L2DError, ValueError, TypeError, IndexError) as e:
                self.st.control_rejected += 1
                msg = f"control {cmd} {str(args)[:80]}: rejected ({str(e)[:120]})"
                self.st.keep(msg)
                self._log_control(msg, logging.WARNING)

    def _log_control(self, msg: str, level: int) -> None:
        """A control command to the show log, at most a few a second (the rest counted)."""
        ok, held = self._control_log.allow()
        if ok:
            more = f" (+{held} control messages not logged)" if held else ""
            stats_log.log(level, msg + more)

    # ------------------------------------------------------------------ lifecycle
    def start(self, source: AudioSource | None = None) -> None:
        """Start the sinks (and the pose thread), analyse the file for look-ahead replay,
        and begin the first (hold) bar. ``run`` calls it."""
        if self._started:
            return
        self._started = True
        if self.cfg.lookahead > 0:
            if source is None or not hasattr(source, "samples"):
                raise ParameterError("--lookahead needs a file --input (replay)")
            if source.sample_rate != self.sr:
                raise ParameterError(
                    f"source rate {source.sample_rate} Hz != model rate {self.sr} Hz"
                )
            self.decisions.analysis = analyse_file(
                source.samples, source.sample_rate, self.model, model_tempo=self.cfg.model_tempo
            )
        fm = self.model.figure_models
        skel = fm.skeleton if fm is not None else None
        info = ShowInfo(skeleton=skel, fps=self.cfg.fps, labels=self.labels, meter=self.model.meter)
        self._pace_by(source)
        self.poses.start(info)
        self.bars.begin_hold(0.0)
        self.poses.flush()
        self.decisions.warm_up()
        self._wall0 = time.perf_counter()
        self._cpu0 = time.thread_time()

    def _pace_by(self, source: AudioSource | None) -> None:
        """Broadcast mode with a source that plays the sound (``--play``,
        ``--pass-through``): every pose frame is dated by when its sound leaves the
        output device (``PoseFrame.due``, from the DAC times the device reports), and,
        when every sink presents frames at that time (``Sink.paces``: the output
        process), the delay line lets them out :data:`PACE_AHEAD_S` earlier, so that
        they are there before it (a window shows a frame when it leaves the line)."""
        d = self.poses.delay
        if d is None or source is None or not getattr(source, "plays_output", False):
            return
        self.poses.present = source.output_time
        if self.sinks and all(getattr(s, "paces", False) for s in self.sinks):
            d.delay_s = max(0.0, self.delay_s - PACE_AHEAD_S)

    def run(self, source: AudioSource, *, progress: Any = None) -> dict:
        """Drive the pipeline until the source ends or ``/l2d/stop``; returns the stats.
        The sinks start (an output process, a window) before the source: a source that
        plays its sound (``--play``) starts the show's clock, and no start-up may delay
        the first frames behind it."""
        self.start(source)
        try:
            source.start()
        except BaseException:
            self.finish()  # the sinks that started are closed (a recording is written)
            raise
        self._wall0 = time.perf_counter()
        self._cpu0 = time.thread_time()
        try:
            while not self.stopped:
                blk = source.read(timeout_s=1.0)
                if blk is None:
                    break
                self.process_block(*blk)
                if progress is not None:
                    progress(self)
        finally:
            source.stop()
        self.finish()
        st = self.stats()
        st["source"] = source.stats()
        st["dropped_blocks"] = int(st["source"].get("dropped_blocks", 0))
        return st

    # ------------------------------------------------------------------ one block
    def process_block(self, start_sample: int, block: np.ndarray) -> None:
        """Feed one block (mono float32, stamped by its first sample's index)."""
        t0 = time.perf_counter()
        c0 = time.thread_time()
        self.poses.check()
        self._bars_at_block = self.st.bars + self.st.hold_bars
        poses_begun = self.poses.deferred  # the previous block decided a bar
        self.poses.run_deferred()  # the previous block's deferred pose calls, first
        self.poses.in_block = True
        x = self._sanitised(block)
        end_sample = start_sample + x.shape[0]
        self.history.write(start_sample, x)
        now = end_sample / self.sr
        self._push_features(now, poses_begun)
        self.st.blocks += 1
        self.st.audio_samples = max(self.st.audio_samples, end_sample)
        self._apply_controls()
        self.poses.now = now
        if self.decisions.analysis is None:
            tracked = self.tracker.process(x)  # runs always: the fallback of a clock
            external = self._external_beats(now)
            for ev in tracked if external is None else external:
                self._on_beat(ev)
        else:
            self._replay_beats(now)
        # pose frames due: frame k at k / fps once the audio clock passed it + delay
        horizon = now - self.pose_delay_s
        while not self.stopped:
            tk = self._next_frame / self.cfg.fps
            if tk > horizon:
                break
            self._advance_to(tk)
            self._emit_frame(tk)
        self._maybe_prepare()
        self.poses.in_block = False
        self.poses.flush()
        self.timings.block_ms.add((time.perf_counter() - t0) * 1e3)
        cpu = (time.thread_time() - c0) * 1e3
        self.timings.block_cpu_ms.add(cpu)
        if self._bars_at_block == self.st.bars + self.st.hold_bars:
            self.timings.block_cpu_ms_steady.add(cpu)  # blocks without a bar boundary
        else:
            self.timings.block_cpu_ms_bar.add(cpu)

    def _push_features(self, now: float, poses_begun: bool) -> None:
        """The bar features of the audio so far (:meth:`FigureDecisions.push_audio`),
        spread so that they never add to a bar's busy blocks: none in the block that
        decides a bar (its bar end computes what is missing) or the one that begins its
        poses (``poses_begun``; the next batch catches up), all that are due in the block
        before a decision
        (so the decision only computes the bar's last frames), else in batches."""
        bar = self.clock.bar
        horizon = now - self.pose_delay_s  # the pose clock at the end of this block
        if bar is not None and not bar.hold:
            if bar.end <= horizon or poses_begun:
                return
            if bar.end <= horizon + self.block_size / self.sr:
                self.decisions.push_audio(flush=True)
                return
        self.decisions.push_audio()

    def _sanitised(self, block: np.ndarray) -> np.ndarray:
        """Mono float32, NaN/inf -> 0, clipped to [-1, 1] (each fault counted)."""
        x = np.asarray(block, dtype=np.float32)
        if x.ndim == 2:
            x = x.mean(axis=1)
        if not x.size:
            self.st.silent_blocks += 1
            return x
        # two reductions, no temporary: a NaN or inf makes the extremes non-finite
        hi, lo = float(x.max()), float(x.min())
        if not (math.isfinite(hi) and math.isfinite(lo)):
            self.st.nonfinite_blocks += 1
            x = np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)
            hi, lo = float(x.max()), float(x.min())
        peak = max(hi, -lo)
        if peak > 1.0:
            self.st.clipped_blocks += 1
            x = np.clip(x, -1.0, 1.0)
        elif peak < 1e-5:
            self.st.silent_blocks += 1
        return x

    def _maybe_prepare(self) -> None:
        """Once per bar, past its middle and in a block without a bar boundary, let the
        generator draw the next bar's random numbers (``prepare``), so the block that
        begins the next bar only does arithmetic. Same calls in the same order whatever
        runs them (inline, deferred or the pose thread): identical frames."""
        bar = self.clock.bar
        if (
            bar is None
            or self.clock.phase < 0.5
            or self._prepared_bar == bar.index
            or self._bars_at_block != self.st.bars + self.st.hold_bars
            or not self._gen_prepares
        ):
            return
        self._prepared_bar = bar.index
        self.poses.emit(PrepareOp(max(bar.end - bar.start, 1e-3)))

    # ------------------------------------------------------------------ beats
    def _on_beat(self, ev: Any) -> None:
        self.st.beats += 1
        t = float(ev.time_s)
        tempo = float(getattr(ev, "tempo_bpm", 0.0) or 0.0)
        if tempo > 0:
            self.clock.tempo_bpm = tempo
        self.clock.last_beat_s = t
        pos = int(ev.position)
        confidence = float(getattr(ev, "confidence", 1.0))
        self.poses.emit(BeatOp(BeatInfo(int(ev.index), t, pos, tempo, confidence)))
        meter = max(1, int(getattr(self.tracker, "meter", self.model.meter) or self.model.meter))
        if tempo > 0:
            self.clock.nominal_bar_s = meter * 60.0 / tempo
        bar = self.clock.bar
        if bar is None:
            return
        bar.clock, bar.clock_tempo_bpm = self.clock_source, tempo
        if self.clock.on_beat(t, pos, getattr(ev, "next_downbeat_s", None), meter):
            self.decisions.begin_bar(t)  # the bar's start re-dated: its features too
        if bar.hold:
            return
        self.clock.aim_beats(t, getattr(ev, "next_beat_s", None), meter)
        if hasattr(self.gen, "set_duration"):
            self.poses.emit(SetDurationOp(max(bar.end - bar.start, 1e-3)))

    def _external_beats(self, now: float) -> list | None:
        """The external clock's beats of this block, or None when it does not lead (then
        the tracker's beats are used: no gap in the bars or the pose stream)."""
        if self.ext_clock is None:
            return None
        meter = max(1, int(getattr(self.tracker, "meter", self.model.meter) or self.model.meter))
        beats = self.ext_clock.poll(now, meter)
        src = "audio" if beats is None else self.ext_clock.name
        if src != self.clock_source:
            self.clock_source = src
            self.clock_switches.append((round(now, 4), src))
            how = "the audio beat tracker" if beats is None else f"{src} ({self._clock_text()})"
            self.st.log(f"clock source at {now:.2f} s: {how}")
        if beats is None and self.clock.tempo_bpm > 0:
            self.ext_clock.tempo_hint(self.clock.tempo_bpm)
        return beats

    def _clock_text(self) -> str:
        st = self.ext_clock.stats()
        tempo = next((v for k, v in st.items() if k.endswith("tempo_bpm")), 0.0) or 0.0
        return f"{tempo:.2f} BPM"

    def _replay_beats(self, now: float) -> None:
        a = self.decisions.analysis
        while self._next_replay_beat < a.beats.size and a.beats[self._next_replay_beat] <= now:
            i = self._next_replay_beat
            self.st.beats += 1
            beat_s = float(a.beats[i])
            self.poses.emit(BeatOp(BeatInfo(i, beat_s, int(a.positions[i]), a.tempo_bpm)))
            self.clock.last_beat_s = beat_s
            nxt = float(a.beats[i + 1]) if i + 1 < a.beats.size else None
            self.clock.aim_beats(beat_s, nxt, max(1, int(self.model.meter)))
            self._next_replay_beat += 1

    # ------------------------------------------------------------------ bars
    def _advance_to(self, t: float) -> None:
        """Move the bar clock to audio time t, rolling bars over at their ends."""
        bar = self.clock.bar
        guard = 0
        while bar is not None and t >= bar.end - 1e-9 and guard < 64:
            self.bars.end_bar(bar)
            bar = self.clock.bar
            guard += 1
        self.clock.advance(t)

    # ------------------------------------------------------------------ frames
    def _emit_frame(self, tk: float) -> None:
        bar = self.clock.bar
        self.poses.emit(
            FrameOp(
                self._next_frame,
                tk,
                bar.index if bar else -1,
                float(self.clock.phase),
                bar.label if bar else "",
                self.paused,
                bar.decoder_bar if bar else -1,
            )
        )
        self._next_frame += 1
        self.st.pose_frames += 1

    # ------------------------------------------------------------------ end
    def finish(self) -> None:
        """Flush the smoothed stream and close the sinks (once)."""
        if self._finished:
            return
        self._finished = True
        if self._control_log.suppressed:
            n, self._control_log.suppressed = self._control_log.suppressed, 0
            stats_log.info("%d more control messages not logged (at most 5 a second)", n)
        self.decisions.commit_heard()  # broadcast: the bars still pending
        pose_cpu = self.poses.drain()
        self._wall_s = time.perf_counter() - self._wall0
        self._cpu_s = time.thread_time() - self._cpu0 + pose_cpu
        for sm in self.decoder.flush():
            self.st.log_smoothed(sm, self.cfg.max_log)
        try:
            self.poses.close()
        finally:
            if self.ext_clock is not None:
                self.ext_clock.close()

    def _clock_stats(self) -> dict:
        """Which clock led, when it changed, and the external clock's counters."""
        ext = {} if self.ext_clock is None else self.ext_clock.stats()
        return {
            "source": self.clock_source,
            "external": None if self.ext_clock is None else self.ext_clock.name,
            "switches": [{"t": t, "clock": c} for t, c in self.clock_switches],
            **ext,
        }

    def _broadcast_stats(self) -> dict:
        """``--stats`` ``broadcast``: the delay (bars, s of audio) and how it went."""
        d = self.poses.delay
        return {
            "delay_bars": self.cfg.delay_bars,
            "delay_s": round(self.delay_s, 4),
            "late_commits": self.decisions.late_commits,
            **(d.stats() if d is not None else {}),
            **(self.bars.regrid.stats() if d is not None else {}),
        }

    def stats(self) -> dict:
        """The ``--stats`` dictionary (see ``docs/live.md``)."""
        audio_s = self.st.audio_samples / self.sr
        wall = self._wall_s if self._wall_s > 0 else time.perf_counter() - self._wall0
        sink_stats = {getattr(s, "name", type(s).__name__): s.stats() for s in self.sinks}
        return {
            "audio_seconds": audio_s,
            "wall_seconds": wall,
            "realtime_factor": wall / audio_s if audio_s > 0 else None,
            "blocks": self.st.blocks,
            "block_size": self.block_size,
            "sample_rate": self.sr,
            **self.timings.summaries(),
            "cpu_seconds": self._cpu_s,
            "cpu_realtime_factor": self._cpu_s / audio_s if audio_s > 0 else None,
            "load_average_1min": load_average(),
            **self.st.counts(),
            **self.st.logs(self.labels),
            "fps": self.cfg.fps,
            "pose_delay_ms": self.pose_delay_s * 1e3,
            "osc_messages": osc_datagrams(sink_stats),
            "dropped_blocks": 0,
            "decoder": {
                "mode": self.decoder.mode,
                "lag": self.decoder.lag,
                "lag_target": self.decoder.lag_target,  # a larger lag grows a bar at a time
                "lookahead": self.cfg.lookahead,
                "seed": self.decoder.seed,
                **self.decoder.counts,
            },
            "broadcast": self._broadcast_stats(),
            "sinks": sink_stats,
            "messages": self.st.messages[-50:],
            "clock": self._clock_stats(),
            **self.extra_stats,
        }
