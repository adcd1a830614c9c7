"""What the engine needs from its beat tracker and its pose generator (structural types:
``BeatTracker`` and ``FigureStream`` satisfy them, and so do the tests' fakes)."""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np


class Tracker(Protocol):
    latency_s: float
    locked: bool

    def process(self, block: np.ndarray) -> list: ...
    def reset(self) -> None: ...
    def set_meter(self, meter: int | None) -> None: ...
    def tempo_hint(self, bpm: float) -> None: ...


class Generator(Protocol):
    """The pose generator. Optional: ``prepare(duration_s)``, called once mid-bar in a
    block without a bar decision, to do the next bar's random draws ahead of time."""

    def begin_bar(self, label: str, *, duration_s: float) -> None: ...
    def set_duration(self, duration_s: float) -> None: ...
    def pose(self, phase: float) -> Any: ...  # .root_pos (3,), .angles (J, 3)
