"""The sink interface: where the live engine (and offline replay) sends what it makes.

Every output (avatar window, video recorder, OSC, VMC, BVH recorder) implements
:class:`Sink`. The engine calls ``start`` once, then ``on_beat`` / ``on_bar`` /
``on_frame`` as events happen (all stamped with **audio time** in seconds from the
sample counter), then ``close``. Sinks must never block the engine: a sink that does
I/O does it without waiting (non-blocking sockets, bounded queues that drop and count).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from learn2dance.realtime.motion.kinematics import Skeleton


@dataclass
class ShowInfo:
    """What sinks learn at start: the skeleton, the pose rate and the figure labels."""

    skeleton: Skeleton
    fps: float
    labels: list[str]
    meter: int = 4
    title: str = "learn2dance"


@dataclass
class PoseFrame:
    """One pose: ``angles`` (J, 3) degrees in the skeleton's Euler orders (kinematics
    glossary), ``root_pos`` (3,) in skeleton units, at audio time ``t`` seconds."""

    index: int
    t: float
    root_pos: np.ndarray
    angles: np.ndarray
    bar: int = -1
    bar_phase: float = 0.0  # 0..1 position inside the current bar
    label: str = ""
    #: broadcast mode with a source that plays the sound (``--play``, ``--pass-through``):
    #: when the sound of ``t`` leaves the output device, on ``time.monotonic()``, so a
    #: sink that presents the frame then is in sync with it (0: at once)
    due: float = 0.0


@dataclass
class BeatInfo:
    """A tracked beat, as sinks see it."""

    index: int
    t: float
    position: int  # 1 = downbeat
    tempo_bpm: float
    confidence: float = 1.0


@dataclass
class BarInfo:
    """A bar whose figure has been committed."""

    index: int
    t: float
    duration_s: float
    label: str
    next_label: str = ""
    tempo_bpm: float = 0.0
    meter: int = 4
    extra: dict = field(default_factory=dict)


class Sink:
    """Base class: every hook is a no-op, so a sink overrides only what it uses."""

    name = "sink"
    #: the sink presents each frame at its ``PoseFrame.due`` time (the output process):
    #: the engine then lets the frames out of its delay line ahead of it
    paces = False

    def start(self, info: ShowInfo) -> None:  # noqa: B027 - intentionally empty
        pass

    def on_beat(self, beat: BeatInfo) -> None:  # noqa: B027
        pass

    def on_bar(self, bar: BarInfo) -> None:  # noqa: B027
        pass

    def on_frame(self, frame: PoseFrame) -> None:  # noqa: B027
        pass

    def close(self) -> None:  # noqa: B027
        pass

    def stats(self) -> dict:
        """Counters for the ``--stats`` JSON (messages sent, frames dropped, ...)."""
        return {}
