"""The engine's counters and timings, and the ``--stats`` pieces made from them
(see ``docs/live.md``): :class:`Timings` (a bounded ring of durations with percentiles),
:class:`EngineTimings` (the engine's rings), :class:`EngineStats` (counters and the
capped figure / bar / message logs)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: messages kept: past this many, the oldest half is dropped
MAX_MESSAGES = 200


class Timings:
    """Preallocated ring of durations (ms) with percentile summaries (bounded memory)."""

    def __init__(self, cap: int = 200_000) -> None:
        self._ring = np.zeros(cap, dtype=np.float32)
        self.n = 0

    def add(self, ms: float) -> None:
        self._ring[self.n % self._ring.size] = ms
        self.n += 1

    def summary(self) -> dict[str, float]:
        k = min(self.n, self._ring.size)
        if k == 0:
            return {"p50": 0.0, "p99": 0.0, "max": 0.0, "mean": 0.0, "n": 0}
        a = self._ring[:k].astype(np.float64)
        return {
            "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)),
            "max": float(a.max()),
            "mean": float(a.mean()),
            "n": int(self.n),
        }


@dataclass
class EngineTimings:
    """The engine's duration rings (ms)."""

    block_ms: Timings = field(default_factory=Timings)  #: wall time per block
    block_cpu_ms: Timings = field(default_factory=Timings)  #: engine-thread CPU per block
    #: ... of blocks without a bar boundary / with one
    block_cpu_ms_steady: Timings = field(default_factory=Timings)
    block_cpu_ms_bar: Timings = field(default_factory=lambda: Timings(20_000))
    #: a bar decision: features tail + scores + decode + commit (wall, CPU)
    bar_ms: Timings = field(default_factory=lambda: Timings(20_000))
    bar_cpu_ms: Timings = field(default_factory=lambda: Timings(20_000))
    #: pose generation of a new bar (``begin_bar``)
    gen_ms: Timings = field(default_factory=lambda: Timings(20_000))

    def summaries(self) -> dict[str, dict[str, float]]:
        """The ``--stats`` timing entries."""
        return {
            "block_ms": self.block_ms.summary(),
            "block_cpu_ms": self.block_cpu_ms.summary(),
            "block_cpu_ms_steady": self.block_cpu_ms_steady.summary(),
            "block_cpu_ms_bar_boundary": self.block_cpu_ms_bar.summary(),
            "bar_decision_ms": self.bar_ms.summary(),
            "bar_decision_cpu_ms": self.bar_cpu_ms.summary(),
            "pose_generation_ms": self.gen_ms.summary(),
        }


@dataclass
class EngineStats:
    """Counters and logs of a run. The logs are capped by the caller's ``max_log``."""

    blocks: int = 0
    audio_samples: int = 0
    beats: int = 0
    bars: int = 0
    hold_bars: int = 0
    pose_frames: int = 0
    nonfinite_blocks: int = 0
    clipped_blocks: int = 0
    silent_blocks: int = 0
    lost_lock_events: int = 0
    relocks: int = 0
    control_accepted: int = 0
    control_rejected: int = 0
    control_refused: int = 0
    control_queue_full: int = 0
    sink_errors: int = 0
    figures: list = field(default_factory=list)  #: (show bar, start s, state, how)
    smoothed: list = field(default_factory=list)  #: (decoder bar, state)
    bar_log: list = field(default_factory=list)  #: (show bar, start s, end s, label)
    messages: list = field(default_factory=list)

    def log(self, msg: str) -> None:
        self.messages.append(msg)
        if len(self.messages) > MAX_MESSAGES:
            del self.messages[: MAX_MESSAGES // 2]

    def log_figure(self, entry: tuple[int, float, int, str], max_log: int) -> None:
        if len(self.figures) < max_log:
            self.figures.append(entry)

    def log_smoothed(self, sm: tuple[int, int], max_log: int) -> None:
        if len(self.smoothed) < max_log:
            self.smoothed.append((int(sm[0]), int(sm[1])))

    def log_bar(self, index: int, start: float, end: float, label: str, max_log: int) -> None:
        if len(self.bar_log) < max_log:
            self.bar_log.append((index, round(start, 4), round(end, 4), label))

    def logs(self, labels: list[str]) -> dict[str, list[dict[str, Any]]]:
        """The ``--stats`` figure, smoothed-label and bar logs (state -> label)."""
        return {
            "figures": [
                {"bar": b, "t": t, "label": labels[i], "how": h} for b, t, i, h in self.figures
            ],
            "smoothed": [{"bar": b, "label": labels[i]} for b, i in self.smoothed],
            "bar_log": [
                {"bar": b, "start": a, "end": e, "label": lab} for b, a, e, lab in self.bar_log
            ],
        }

    def counts(self) -> dict[str, Any]:
        """The ``--stats`` counters of beats, bars, faults and control messages."""
        return {
            "beats": self.beats,
            "bars": self.bars,
            "hold_bars": self.hold_bars,
            "pose_frames": self.pose_frames,
            "nonfinite_blocks": self.nonfinite_blocks,
            "clipped_blocks": self.clipped_blocks,
            "silent_blocks": self.silent_blocks,
            "lost_lock_events": self.lost_lock_events,
            "relocks": self.relocks,
            "control_messages": {
                "accepted": self.control_accepted,
                "rejected": self.control_rejected,
                "refused_figures": self.control_refused,
                "queue_full": self.control_queue_full,
            },
            "sink_errors": self.sink_errors,
        }


def osc_datagrams(sink_stats: dict[str, Any]) -> int:
    """OSC + VMC datagrams sent: the sum of the sinks' ``<name>_packets`` counters."""
    return sum(
        int(n or 0)
        for v in sink_stats.values()
        if isinstance(v, dict)
        for k, n in v.items()
        if k.endswith("_packets") and isinstance(n, (int, float))
    )


def load_average() -> float | None:
    """The 1-minute load average (None where the system has none)."""
    try:
        return float(os.getloadavg()[0])
    except (OSError, AttributeError):
        return None
