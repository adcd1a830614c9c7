"""The pose path: the generator and sink calls of the engine, as typed operations
(:mod:`.ops`), queued during a block and executed in order (:class:`PosePath`).

Executed by the pose thread (``EngineConfig.pose_thread``), inline at the block end, or,
inline with ``defer_bar_poses``, at the start of the next block when the block decided a
bar: the same calls in the same order either way, so the frames are identical.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from learn2dance.realtime.engine.config import EngineConfig
from learn2dance.realtime.engine.delay_line import DelayLine
from learn2dance.realtime.engine.ops import (
    BarOp,
    BeatOp,
    BeginBarOp,
    FrameOp,
    PoseOp,
    PrepareOp,
    SetDurationOp,
)
from learn2dance.realtime.engine.pose_thread import PoseThread
from learn2dance.realtime.engine.sinks import PoseFrame, ShowInfo, Sink
from learn2dance.realtime.engine.stats import EngineStats, Timings
from learn2dance.realtime.errors import L2DError


class PosePath:
    """Runs the pose generator and the sinks for the engine.

    generator : the pose generator; sinks : the outputs (a sink that fails to start is an
    error unless ``optional``; one that fails later is counted in ``stats.sink_errors``);
    gen_ms : ring of ``begin_bar`` durations."""

    def __init__(
        self,
        generator: Any,
        sinks: list[Sink],
        config: EngineConfig,
        stats: EngineStats,
        gen_ms: Timings,
    ) -> None:
        self.generator = generator
        self.sinks = sinks
        self.cfg = config
        self.st = stats
        self.gen_ms = gen_ms
        self.thread: PoseThread | None = None
        self.in_block = False
        self._queued: list[PoseOp] = []  # operations of the current block
        self._deferred: list[PoseOp] = []  # ... deferred to the next block (inline mode)
        self._held_pose: Any = None  # the pose held while paused
        self._blend: tuple[Any, int] | None = None  # (held pose, frames blended) on resume
        self._closing: PoseThread | None = None  # the pose thread, while finishing
        #: broadcast mode: every operation passes this delay line (None: no delay)
        self.delay: DelayLine | None = None
        self.now = 0.0  #: audio time of the end of the current block (the delay line's clock)
        #: broadcast mode with a source that plays the sound: audio time -> when it is
        #: heard on the monotonic clock (``AudioSource.output_time``), each frame's ``due``
        self.present: Callable[[float], float | None] | None = None

    # ------------------------------------------------------------------ queueing
    def emit(self, op: PoseOp) -> None:
        """A generator / sink call: queued during a block, executed in order (by the pose
        thread, or inline at the block end / the next block's start); else at once."""
        if self.in_block or self.delay is not None:
            self._queued.append(op)
        else:
            self.run_deferred()
            self.execute(op)

    def take_queued(self) -> list[PoseOp]:
        """Remove and return the current block's operations (broadcast re-grid)."""
        ops, self._queued = self._queued, []
        return ops

    def flush(self) -> None:
        """End of a block: hand its calls over. Inline with ``defer_bar_poses``, the calls
        of a block that begins a bar's poses (:class:`BeginBarOp`) are run at the start
        of the next block instead, so the bar decision and the pose generation of the new
        bar never land in the same block (same calls, same order: identical frames)."""
        ops, self._queued = self._queued, []
        if self.delay is not None:
            ops = self.delay.push(ops) + self.delay.due(self.now)
        if not ops:
            return
        if self.thread is not None:
            self.thread.put(ops)
        elif (
            self.cfg.defer_bar_poses
            and self.delay is None  # delayed, the bar was decided blocks ago
            and any(isinstance(o, BeginBarOp) for o in ops)
        ):
            self._deferred.extend(ops)
        else:
            for o in ops:
                self.execute(o)

    @property
    def deferred(self) -> bool:
        """Whether calls of the previous block wait to run at the start of this one."""
        return bool(self._deferred)

    def run_deferred(self) -> None:
        """Run the previous block's deferred calls (inline mode)."""
        if self._deferred:
            ops, self._deferred = self._deferred, []
            for o in ops:
                self.execute(o)

    def check(self) -> None:
        """Re-raise, on the engine thread, an error of the pose thread."""
        if self.thread is not None and self.thread.error is not None:
            e = self.thread.error
            raise L2DError(f"pose thread failed: {e!r}") from e

    # ------------------------------------------------------------------ executing
    def execute(self, op: PoseOp) -> None:
        """Execute one operation (pose thread, or the engine thread when inline)."""
        if isinstance(op, FrameOp):
            self._frame(op)
        elif isinstance(op, BeginBarOp):
            t1 = time.perf_counter()
            if op.meter is not None:  # multi-meter model: the bar's meter
                self.generator.begin_bar(op.label, duration_s=op.duration_s, meter=op.meter)
            else:
                self.generator.begin_bar(op.label, duration_s=op.duration_s)
            self.gen_ms.add((time.perf_counter() - t1) * 1e3)
        elif isinstance(op, SetDurationOp):
            self.generator.set_duration(op.duration_s)
        elif isinstance(op, PrepareOp):
            self.generator.prepare(op.duration_s)
        elif isinstance(op, BeatOp):
            self._to_sinks("on_beat", op.info)
        elif isinstance(op, BarOp):
            self._to_sinks("on_bar", op.info)
        else:
            raise TypeError(f"not a pose operation: {op!r}")

    def _frame(self, op: FrameOp) -> None:
        paused = op.paused
        if paused and self._held_pose is not None:
            p = self._held_pose
            root, ang = np.asarray(p.root_pos), np.asarray(p.angles)
        else:
            p = self.generator.pose(op.phase)
            root, ang = np.asarray(p.root_pos), np.asarray(p.angles)
            if not paused and self._held_pose is not None and self.cfg.resume_blend_s > 0:
                # resumed: blend from the held pose into the dance over resume_blend_s
                self._blend = (self._held_pose, 0)
            self._held_pose = p if paused else None
            if self._blend is not None:
                root, ang = self._blended(root, ang)
        due = self.present(op.t) if self.present is not None else None
        frame = PoseFrame(
            index=op.index,
            t=op.t,
            root_pos=root,
            angles=ang,
            bar=op.bar,
            bar_phase=op.phase,
            label=op.label,
            due=due or 0.0,
        )
        self._to_sinks("on_frame", frame)

    def _blended(self, root: np.ndarray, ang: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """After ``/l2d/resume``: the live pose mixed with the held one, the held one's
        weight easing from 1 to 0 over ``resume_blend_s`` (both poses come from the same
        generator, clipped to the training range, so their angles share a branch)."""
        held, k = self._blend
        n = max(1, round(self.cfg.resume_blend_s * self.cfg.fps))
        if k >= n:
            self._blend = None
            return root, ang
        self._blend = (held, k + 1)
        s = (k + 1) / (n + 1)
        w = 1.0 - s * s * (3.0 - 2.0 * s)  # held pose's weight, smoothstep from 1 to 0
        h_ang = np.asarray(held.angles)
        return root + w * (np.asarray(held.root_pos) - root), ang + w * (h_ang - ang)

    # ------------------------------------------------------------------ sinks
    def start(self, info: ShowInfo) -> None:
        """Start the sinks: on the pose thread (started here) with ``pose_thread``, so
        sinks that own a thread-bound resource (a GL context) see one thread only."""
        if not self.cfg.pose_thread:
            self._start_sinks(info)
            return
        pt = PoseThread(self.execute, self.cfg.pose_queue)
        try:
            pt.call(self._start_sinks, info)
        except BaseException:
            pt.close()
            raise
        self.thread = pt

    def _start_sinks(self, info: ShowInfo) -> None:
        """Start every sink. A sink that fails is an error (L2DError naming the sink and
        the cause; the sinks already started are closed) unless it has ``optional = True``,
        in which case it is logged, counted in ``sink_errors`` and dropped from the show."""
        started: list[Sink] = []
        for s in list(self.sinks):
            try:
                s.start(info)
                started.append(s)
            except Exception as e:  # noqa: BLE001 - reported below, by name
                name = getattr(s, "name", type(s).__name__)
                if getattr(s, "optional", False):
                    self.st.sink_errors += 1
                    self.st.log(
                        f"optional sink {name} failed to start, dropped: {e!r}", logging.WARNING
                    )
                    self.sinks.remove(s)
                    continue
                for o in started:
                    self._close(o)
                raise L2DError(f"sink {name!r} failed to start: {e}") from e

    def _to_sinks(self, hook: str, arg: Any) -> None:
        for sink in self.sinks:
            try:
                getattr(sink, hook)(arg)
            except Exception as e:  # noqa: BLE001 - a broken sink must not stop the show
                self.st.sink_errors += 1
                if self.st.sink_errors <= 5:
                    self.st.log(
                        f"sink {getattr(sink, 'name', sink)}.{hook} failed: {e!r}", logging.WARNING
                    )

    def _close_sinks(self) -> None:
        for s in self.sinks:
            self._close(s)

    def _close(self, s: Sink) -> None:
        try:
            s.close()
        except Exception as e:  # noqa: BLE001
            self.st.sink_errors += 1
            self.st.log(f"sink {getattr(s, 'name', s)}.close failed: {e!r}", logging.WARNING)

    # ------------------------------------------------------------------ end
    def drain(self) -> float:
        """End of the show: run every call still queued and wait until the pose thread
        has made them. Returns the pose thread's CPU seconds (0 inline)."""
        pt, self.thread = self.thread, None
        self._closing = pt
        self.in_block = False
        self.flush()
        if self.delay is not None:
            self._queued = self.delay.drain()
            delay, self.delay = self.delay, None
            present, self.present = self.present, None  # the show is over: at once
            self.flush()
            self.run_deferred()
            self.delay, self.present = delay, present
        self.run_deferred()
        if pt is None:
            return 0.0
        box: list[float] = []
        pt.call(lambda: box.append(time.thread_time()))
        return box[0] - pt.c0

    def close(self) -> None:
        """Close the sinks (on the thread that made all the sink calls) after
        :meth:`drain`; stop the pose thread and re-raise its error."""
        pt, self._closing = self._closing, None
        if pt is None:
            self._close_sinks()
            return
        try:
            pt.call(self._close_sinks)
        finally:
            pt.close()
        if pt.error is not None:
            raise L2DError(f"pose thread failed: {pt.error!r}") from pt.error
