"""The bar sequence (:class:`BarSequence`): what happens when the bar clock reaches a
bar's end. Live, the bar is observed and, while beats are tracked, the next figure is
committed and its bar begins (ending at the tracker's predicted downbeat, or one bar at
the current tempo); without beats for ``max(lost_lock_s, 1.25 bars)`` a *hold bar*
begins instead. In look-ahead replay the next analysed bar begins. Every new bar is
announced to the sinks (``on_bar``) with the next figure."""

from __future__ import annotations

import logging
import time
from typing import Any

from learn2dance.realtime.choreography.model import DanceModel
from learn2dance.realtime.engine.bar_clock import Bar, BarClock
from learn2dance.realtime.engine.config import EngineConfig
from learn2dance.realtime.engine.decisions import FigureDecisions
from learn2dance.realtime.engine.ops import PENDING_LABEL, BarOp, BeginBarOp
from learn2dance.realtime.engine.pose_path import PosePath
from learn2dance.realtime.engine.regrid import LockRegrid
from learn2dance.realtime.engine.sinks import BarInfo
from learn2dance.realtime.engine.stats import EngineStats, EngineTimings


class BarSequence:
    """Begins the show's bars, one after the other.

    show_bar : index of the current show bar (hold bars included; -1 before the first);
    next_label : the figure announced for the next bar; hold_label : the hold figure."""

    def __init__(
        self,
        model: DanceModel,
        config: EngineConfig,
        clock: BarClock,
        decisions: FigureDecisions,
        poses: PosePath,
        stats: EngineStats,
        timings: EngineTimings,
    ) -> None:
        self.model = model
        self.cfg = config
        self.clock = clock
        self.dec = decisions
        self.poses = poses
        self.st = stats
        self.timings = timings
        self.labels = decisions.labels
        self.hold_label = decisions.states.hold_label()
        self.show_bar = -1
        self.next_label = ""
        self._cpu0 = 0.0  # CPU clock at the start of the current bar decision
        #: broadcast mode: the bars of the lock-up window revised in the delay line
        self.regrid = LockRegrid(self, decisions, poses, clock)

    def end_bar(self, bar: Bar) -> None:
        """Bar ``bar`` ends at ``bar.end``: observe it, commit the next one, begin it."""
        end = bar.end
        t0 = time.perf_counter()
        self._cpu0 = time.thread_time()
        if self.dec.analysis is not None:
            self._next_replay_bar(end, t0)
            return
        if not bar.hold:
            self.dec.observe_live(bar)
        if not self.clock.locked_at(end, self.cfg.lost_lock_s):
            if not bar.hold:
                self.st.lost_lock_events += 1
                self.st.log(f"beat lock lost at {end:.2f} s: holding", logging.WARNING)
            self.dec.commit_heard()  # broadcast: the bars heard before the hold
            self.dec.restart_pending = True
            self.begin_hold(end)
            return
        self.dec.restart_if_pending()
        bar_s = self.clock.nominal_bar_s
        predicted = self.clock.predicted_end
        if predicted is not None and predicted > end + 0.3 * bar_s:
            new_end = predicted
        else:
            new_end = end + bar_s
        self.clock.predicted_end = None
        self.regrid.before_bar(bar, end)
        self.begin_decoded(end, new_end, t0)

    def begin_decoded(
        self, start: float, end: float, t0: float, pre: tuple[int, Any] | None = None
    ) -> None:
        dec = self.dec
        if dec.delay_bars and pre is None:
            self._begin_pending(start, end, t0)
            return
        state, c = pre if pre is not None else dec.commit()
        label = self.labels[state]
        self.show_bar += 1
        bar = Bar(self.show_bar, c.bar, start, end, label, meter=dec.commit_meter)
        dec.begin_bar(start)
        self.clock.begin(bar)
        nxt = None
        if dec.analysis is not None:
            # look-ahead replay: the next bar's figure is decided now (same calls, same
            # order as committing it at its start), so the HUD / OSC get the real next one
            # (after the last analysed bar the engine holds: the hold figure is next)
            nxt = dec.precommit(c.bar + 1) or self.hold_label
        self.timings.bar_ms.add((time.perf_counter() - t0) * 1e3)
        self.timings.bar_cpu_ms.add((time.thread_time() - self._cpu0) * 1e3)
        self.poses.emit(BeginBarOp(label, max(end - start, 1e-3), bar.meter))
        self.st.bars += 1
        self.st.log_figure((self.show_bar, round(start, 4), state, c.how), self.cfg.max_log)
        self._announce(bar, nxt)

    def _begin_pending(self, start: float, end: float, t0: float) -> None:
        """Broadcast mode: begin a decoded bar whose figure is committed ``delay_bars``
        bars later (:meth:`FigureDecisions.begin_heard`); its operations carry
        :data:`PENDING_LABEL` and its decoder bar, resolved in the delay line."""
        dec = self.dec
        d = dec.begin_heard()
        meter = dec.current_meter()
        self.show_bar += 1
        bar = Bar(self.show_bar, d, start, end, PENDING_LABEL, meter=meter)
        dec.begin_bar(start)
        self.clock.begin(bar)
        self.timings.bar_ms.add((time.perf_counter() - t0) * 1e3)
        self.timings.bar_cpu_ms.add((time.thread_time() - self._cpu0) * 1e3)
        self.poses.emit(BeginBarOp(PENDING_LABEL, max(end - start, 1e-3), meter, d))
        self.st.bars += 1
        self._announce(bar)

    def begin_hold(self, start: float) -> None:
        dur = self.clock.nominal_bar_s if self.clock.nominal_bar_s > 0 else self.cfg.default_bar_s
        self.show_bar += 1
        bar = Bar(self.show_bar, -1, start, start + dur, self.hold_label, hold=True)
        self.clock.begin(bar)
        self.regrid.on_hold(start)
        self.poses.emit(BeginBarOp(self.hold_label, dur))
        if start > 0:
            self.st.hold_bars += 1
        self._announce(bar)

    def _announce(self, bar: Bar, decided: str | None = None) -> None:
        """Send ``on_bar``. ``next_label``: with look-ahead the figure already committed
        for the next bar (``decided``); live, the next figure is committed only when its
        bar starts, so it is a *prediction*: the transition model's most likely allowed
        successor of this bar's figure (``extra["next_is_prediction"]``)."""
        predicted = decided is None
        nxt = self.dec.predicted_next(bar) if predicted else decided
        self.next_label = nxt
        info = BarInfo(
            bar.index,
            bar.start,
            bar.end - bar.start,
            bar.label,
            next_label=nxt,
            tempo_bpm=self.clock.tempo_bpm,
            meter=bar.meter or self.model.meter,
            extra={
                "hold": bar.hold,
                "decoder_bar": bar.decoder_bar,
                "next_is_prediction": predicted,
            },
        )
        self.poses.emit(BarOp(info))

    def _next_replay_bar(self, end: float, t0: float) -> None:
        dec = self.dec
        a = dec.analysis
        T = a.log_b.shape[0]
        pre = dec.precommitted
        t = pre[1].bar if pre is not None else dec.next_bar
        # the bar starting at `end` is analysed bar t when end == bars[t]
        if t < T and end >= a.bars[t] - 1e-6:
            if pre is None:
                dec.observe_upto(min(T, t + self.cfg.lookahead))
            dec.precommitted = None
            start, stop = float(a.bars[t]), float(a.bars[t + 1])
            self.begin_decoded(start, stop, t0, pre)
            bar = self.clock.bar
            self.st.log_bar(bar.index, start, stop, bar.label, self.cfg.max_log)
            return
        # before the first bar: hold until it; after the last: hold at the last tempo
        if t < T:
            self.clock.nominal_bar_s = max(1e-3, float(a.bars[t]) - end)
        elif T > 0:
            self.clock.nominal_bar_s = float(a.bars[T] - a.bars[T - 1])
        self.begin_hold(end)
