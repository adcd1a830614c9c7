"""Broadcast mode's hindsight re-grid (:class:`LockRegrid`): the bars still in the delay
line are revised once the beat tracker has locked.

While the tracker locks (at the start of the show, and after a lost beat lock) the bar
clock dances hold bars and then a few bars whose starts follow the tracker's first,
unsteady downbeats (a bar half a bar off, one cut short, one that spans two). Live, those
bars are shown as they happen. With ``--delay-bars L`` they are not shown yet: every
operation waits ``delay_s`` in the :mod:`.delay_line`. So at every decoded bar start of
the lock-up window the grid the tracker has now (the new bar's start, the bar length at
the current tempo) is extrapolated backward over the part of the window still in the
line; where the bars there disagree with it (a hold bar, or a bar start more than 10 % of
a bar off a grid point), those operations are rewritten: the past bars on the grid, each
scored from the streaming feature ring (:meth:`StreamingBarScorer.score_span`) and
observed by the decoder on a new lattice, their frames re-phased onto them, the figures
pending, committed ``L`` bars later as any other (:meth:`FigureDecisions.regrid`).

- **Causal with respect to what is emitted**: only operations still in the line are
  rewritten, and a frame stamped ``t`` leaves it in the block where the audio clock
  passes ``t + delay_s`` (within half a block): nothing emitted depends on later audio.
- **Bounded**: at most ``delay_s`` of frames (``delay_s / bar`` + 2 bars) are rewritten
  and scored, once per bar of the window; the window closes once the two bars that just
  ended lie on the grid and the line agrees with it (or nothing of it is left to revise).
- Off at ``--delay-bars 0`` (there is no line to revise).
- The first re-gridded bar may begin up to half a bar before the oldest frame still in
  the line (its frames from there on are re-phased); show bar indices stay increasing
  (a re-grid takes new ones: the indices of the bars it replaced are skipped).
"""

from __future__ import annotations

from learn2dance.realtime.engine.bar_clock import Bar
from learn2dance.realtime.engine.ops import (
    PENDING_LABEL,
    BarOp,
    BeatOp,
    BeginBarOp,
    FrameOp,
    PoseOp,
)
from learn2dance.realtime.engine.sinks import BarInfo

#: a bar start within this fraction of a bar of a grid point agrees with the grid
GRID_TOLERANCE = 0.1


class LockRegrid:
    """The lock-up window of broadcast mode and its re-grids (module docstring).

    window_start : audio time the current lock-up window began (a hold bar began), None
    when closed; regrids : re-grids done; stable : bars ended on the grid in a row."""

    def __init__(self, bars: object, decisions: object, poses: object, clock: object) -> None:
        self.bars = bars
        self.dec = decisions
        self.poses = poses
        self.clock = clock
        self.window_start: float | None = None
        self.regrids = 0
        self.stable = 0
        self._last_end: float | None = None

    def stats(self) -> dict:
        """``--stats`` ``broadcast``: ``regrids``, ``regrid_bars`` (past bars put on the
        locked grid), ``regrid_replaced`` (heard bars they replaced)."""
        return {
            "regrids": self.regrids,
            "regrid_bars": self.dec.regrid_bars,
            "regrid_replaced": self.dec.regrid_dropped,
        }

    @property
    def active(self) -> bool:
        return self.poses.delay is not None and self.window_start is not None

    def on_hold(self, start: float) -> None:
        """A hold bar begins: a lock-up window opens (if none is open)."""
        if self.poses.delay is not None and self.window_start is None:
            self.window_start = float(start)
            self.stable = 0
            self._last_end = None

    def before_bar(self, ended: Bar, anchor: float) -> None:
        """A decoded bar is about to begin at ``anchor`` (the beats are locked), after
        ``ended``: re-grid the window's part still in the line if it disagrees."""
        if not self.active:
            return
        bar_s = float(self.clock.nominal_bar_s)
        if not bar_s > 0:
            return
        tol = GRID_TOLERANCE * bar_s
        on_grid = not ended.hold and abs((ended.end - ended.start) - bar_s) < tol
        self.stable = self.stable + 1 if on_grid else 0
        delay = self.poses.delay
        delay.push(self.poses.take_queued())  # this block's operations, in order
        first = delay.first_frame_t()
        cut = max(self.window_start, first if first is not None else anchor)
        starts = grid_starts(anchor, bar_s, cut)
        if not starts:
            self.window_start = None  # nothing of the window is left to revise
            return
        ops = delay.take_from(max(cut, starts[0]))
        if agrees(ops, starts, tol):
            delay.push(ops)
            if self.stable >= 2:
                self.window_start = None
            return
        delay.push(self._rewritten(ops, starts, anchor, bar_s))
        self.regrids += 1

    def _rewritten(
        self, ops: list[PoseOp], starts: list[float], anchor: float, bar_s: float
    ) -> list[PoseOp]:
        """``ops`` with the bars on the grid ``starts`` (ending at ``anchor``)."""
        meter = self.dec.current_meter()
        bars = []
        for i, s in enumerate(starts):
            e = starts[i + 1] if i + 1 < len(starts) else anchor
            self.bars.show_bar += 1
            bar = Bar(self.bars.show_bar, -1, s, e, PENDING_LABEL, meter=meter)
            bar.clock, bar.clock_tempo_bpm = "audio", float(self.clock.tempo_bpm)
            bars.append(bar)
        # the kept operations before the cut name their bars' figures: committed now
        self.dec.commit_through(self.poses.delay.last_pending_bar(), count_late=False)
        self.dec.regrid(bars)
        shown = self.poses.delay.last_out_t  # frames up to here were shown: not revised
        return rephased(ops, bars, self.clock.tempo_bpm, meter or self.bars.model.meter, shown)


def grid_starts(anchor: float, bar_s: float, cut: float) -> list[float]:
    """Bar starts ``anchor - j * bar_s`` (j >= 1, oldest first) of the bars that end
    after ``cut`` and begin at most half a bar before it."""
    out = []
    j = 1
    while anchor - j * bar_s >= cut - 0.5 * bar_s and j <= 64:
        out.append(anchor - j * bar_s)
        j += 1
    return out[::-1]


def agrees(ops: list[PoseOp], starts: list[float], tol: float) -> bool:
    """Whether the bars of ``ops`` already lie on the grid: no hold frame, every bar
    announced there within ``tol`` of a grid start and every grid start after the first
    frame announced."""
    if any(isinstance(o, FrameOp) and o.decoder_bar < 0 for o in ops):
        return False
    announced = [o.info.t for o in ops if isinstance(o, BarOp)]
    if any(min(abs(t - s) for s in starts) > tol for t in announced):
        return False
    first = next((o.t for o in ops if isinstance(o, FrameOp)), None)
    if first is None:
        return True
    need = [s for s in starts if s > first + tol]
    return all(any(abs(t - s) <= tol for t in announced) for s in need)


def rephased(
    ops: list[PoseOp], bars: list[Bar], tempo_bpm: float, meter: int, shown: float
) -> list[PoseOp]:
    """``ops`` rewritten onto ``bars``: beats kept, the old bars' operations dropped, each
    frame moved to the bar that contains it at its linear phase, a new bar begun and
    announced before its first frame. A bar that begins before ``shown`` (the stamp of
    the last frame already shown) is announced from its first frame not shown: the
    receivers' bar stream says what was danced."""
    out: list[PoseOp] = []
    k = -1
    for op in ops:
        if isinstance(op, BeatOp):
            out.append(op)
            continue
        if not isinstance(op, FrameOp):
            continue  # BeginBarOp, BarOp, SetDurationOp, PrepareOp of the old bars
        j = max(k, 0)
        while j + 1 < len(bars) and op.t >= bars[j + 1].start - 1e-9:
            j += 1
        b = bars[j]
        if j != k:
            k = j
            dur = max(b.end - b.start, 1e-3)
            out.append(BeginBarOp(PENDING_LABEL, dur, b.meter, b.decoder_bar))
            t0 = b.start if b.start > shown else op.t
            info = BarInfo(
                b.index,
                t0,
                max(b.end - t0, 1e-3),
                PENDING_LABEL,
                tempo_bpm=tempo_bpm,
                meter=b.meter or meter,
                extra={"hold": False, "decoder_bar": b.decoder_bar, "next_is_prediction": True},
            )
            out.append(BarOp(info))
        ph = min(max((op.t - b.start) / max(b.end - b.start, 1e-3), 0.0), 1.0 - 1e-9)
        out.append(FrameOp(op.index, op.t, b.index, ph, PENDING_LABEL, op.paused, b.decoder_bar))
    return out
