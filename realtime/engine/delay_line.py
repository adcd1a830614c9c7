"""The broadcast delay line (:class:`DelayLine`): the pose path's operations held back by
a fixed time of audio (``l2d live --delay-bars L``).

Every generator and sink call the engine decides on (:mod:`.ops`) enters the line in
order; a pose frame stamped ``t`` leaves it once the audio clock has passed
``t + delay_s``, and the operations before a frame leave with it (so a bar's figure is
begun just before its first frame, as without delay). On the way out each operation is
*resolved*: a bar whose figure was still :data:`~.ops.PENDING_LABEL` when it began gets
the figure the decoder committed since (:meth:`FigureDecisions.resolve`). Frames keep
their stamps: receivers get the time of the delayed audio.

The line is bounded (``capacity`` operations): when full, the oldest leave early and are
counted (``overflows``); with the engine's delay (a few bars at 60 frames/s) it holds a
few hundred operations.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

from learn2dance.realtime.engine.ops import PENDING_LABEL, FrameOp, PoseOp


class DelayLine:
    """Operations held back by ``delay_s`` of audio, resolved on the way out."""

    def __init__(
        self, delay_s: float, resolve: Callable[[PoseOp], PoseOp], capacity: int = 65536
    ) -> None:
        self.delay_s = float(delay_s)
        self.resolve = resolve
        self.capacity = int(capacity)
        self._ops: deque[PoseOp] = deque()
        self._frames = 0  # frames in the line
        self.overflows = 0
        self.max_len = 0
        #: stamp of the newest frame that has left the line (-inf: none yet)
        self.last_out_t = float("-inf")

    def __len__(self) -> int:
        return len(self._ops)

    def push(self, ops: list[PoseOp]) -> list[PoseOp]:
        """Queue ``ops``; returns the ones pushed out early by a full line (resolved)."""
        out: list[PoseOp] = []
        for op in ops:
            if len(self._ops) >= self.capacity:
                self.overflows += 1
                out.append(self._pop())
            self._ops.append(op)
            if isinstance(op, FrameOp):
                self._frames += 1
        self.max_len = max(self.max_len, len(self._ops))
        return out

    def due(self, now: float) -> list[PoseOp]:
        """The operations up to the last frame due at audio time ``now`` (resolved)."""
        out: list[PoseOp] = []
        if not self._frames:
            return out
        last = -1
        for i, op in enumerate(self._ops):
            if isinstance(op, FrameOp):
                if op.t + self.delay_s > now + 1e-9:
                    break
                last = i
        for _ in range(last + 1):
            out.append(self._pop())
        return out

    def first_frame_t(self) -> float | None:
        """The stamp of the oldest frame still in the line (None: no frame)."""
        return next((op.t for op in self._ops if isinstance(op, FrameOp)), None)

    def last_pending_bar(self) -> int:
        """The newest decoder bar a pending frame in the line names (-1: none)."""
        return max(
            (
                o.decoder_bar
                for o in self._ops
                if isinstance(o, FrameOp) and o.label == PENDING_LABEL
            ),
            default=-1,
        )

    def take_from(self, t: float) -> list[PoseOp]:
        """Remove and return (unresolved) the operations after the last frame stamped
        before ``t``: what may still be revised from ``t`` on (:mod:`.regrid`); they go
        back with :meth:`push`. Bounded by the line's capacity."""
        cut = 0
        for i, op in enumerate(self._ops):
            if isinstance(op, FrameOp) and op.t < t - 1e-9:
                cut = i + 1
        out: list[PoseOp] = []
        while len(self._ops) > cut:
            op = self._ops.pop()
            if isinstance(op, FrameOp):
                self._frames -= 1
            out.append(op)
        out.reverse()
        return out

    def drain(self) -> list[PoseOp]:
        """Everything still in the line (end of the show), resolved."""
        return [self._pop() for _ in range(len(self._ops))]

    def _pop(self) -> PoseOp:
        op = self._ops.popleft()
        if isinstance(op, FrameOp):
            self._frames -= 1
            self.last_out_t = op.t
        return self.resolve(op)

    def stats(self) -> dict:
        return {"max_ops": self.max_len, "overflows": self.overflows}
