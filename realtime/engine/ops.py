"""The typed operations of the pose path: the generator and sink calls the engine thread
decides on during a block, executed in order afterwards (by the pose thread, or inline
at the block end / the next block's start; see :mod:`.pose_path`).

Each operation is a small frozen dataclass; :data:`PoseOp` is their union.
"""

from __future__ import annotations

from dataclasses import dataclass

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo

#: the label of a bar whose figure is not committed yet (broadcast mode: it is decided
#: ``delay_bars`` bars later and filled in before the operation leaves the delay line)
PENDING_LABEL = "<pending>"


@dataclass(frozen=True)
class FrameOp:
    """Make pose frame ``index`` (stamped ``t`` s of audio) at ``phase`` of show bar
    ``bar`` (figure ``label``); ``paused``: hold the last pose instead."""

    index: int
    t: float
    bar: int
    phase: float
    label: str
    paused: bool
    decoder_bar: int = -1  #: broadcast mode: the decoder bar of a :data:`PENDING_LABEL`


@dataclass(frozen=True)
class BeginBarOp:
    """``generator.begin_bar(label, duration_s=..., [meter=...])``: a new bar's figure.
    ``meter`` is given for multi-meter models only (None: not passed)."""

    label: str
    duration_s: float
    meter: int | None = None
    decoder_bar: int = -1  #: broadcast mode: the decoder bar of a :data:`PENDING_LABEL`


@dataclass(frozen=True)
class SetDurationOp:
    """``generator.set_duration(duration_s)``: the current bar's expected length changed."""

    duration_s: float


@dataclass(frozen=True)
class PrepareOp:
    """``generator.prepare(duration_s)``: draw the next bar's random numbers ahead."""

    duration_s: float


@dataclass(frozen=True)
class BeatOp:
    """``sink.on_beat(info)`` for every sink."""

    info: BeatInfo


@dataclass(frozen=True)
class BarOp:
    """``sink.on_bar(info)`` for every sink."""

    info: BarInfo


PoseOp = FrameOp | BeginBarOp | SetDurationOp | PrepareOp | BeatOp | BarOp
