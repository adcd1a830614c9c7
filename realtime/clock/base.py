"""External bar clocks: what the engine needs from one, and the time mapping they share.

An external clock (Ableton Link, MIDI clock) knows the beat and the bar; the audio still
gives the features for the figure choice. The engine asks its clock once per block,
``poll(audio_now_s)``: the beats since the last block as :class:`ClockBeat` (stamped in
**audio time**, with the next beat and the next downbeat, as the audio tracker's beat
events are), or ``None`` when the clock does not lead now (no Link session with peers,
MIDI clock stopped). Then the engine falls back to its audio beat tracker, which runs
all along, so the pose stream never has a gap, and follows the clock again as soon as it
leads.

**Time mapping.** A clock has its own time base (Link's host clock, the MIDI messages'
arrival times); the engine's is the audio sample counter. At a real-time input both run
at the same rate, so ``audio = host - offset``. :class:`HostToAudio` estimates the
offset at every block from the host time the block was processed and the audio time of
its end, keeping the smallest over the last few seconds (a block that was processed late
only makes the offset larger); ``host_latency_s`` is what the audio path adds before the
engine sees a sample (the input device's latency), so a beat at host time h is in the
audio at ``h - offset``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Protocol


@dataclass(frozen=True)
class ClockBeat:
    """A beat of an external clock, as the engine's beat handling takes it."""

    index: int  #: the clock's beat number
    time_s: float  #: audio time (s)
    position: int  #: 1 = downbeat, up to the meter
    tempo_bpm: float
    next_beat_s: float | None = None  #: audio time of the next beat
    next_downbeat_s: float | None = None  #: audio time of the next downbeat
    confidence: float = 1.0


class BarClockSource(Protocol):
    """What the engine needs from an external clock."""

    name: str  #: "link", "midi" (for the stats and the show log)

    def poll(self, audio_now_s: float, meter: int) -> list[ClockBeat] | None: ...

    def tempo_hint(self, bpm: float) -> None: ...  # the audio tracker's tempo (publish)

    def stats(self) -> dict: ...

    def close(self) -> None: ...


class HostToAudio:
    """``audio = host - offset``, the offset the smallest of the last ``window`` blocks."""

    def __init__(self, window: int = 256, host_latency_s: float = 0.0) -> None:
        self.host_latency_s = float(host_latency_s)
        self._recent: deque[float] = deque(maxlen=int(window))
        self.offset_s: float | None = None

    def update(self, host_now_s: float, audio_now_s: float) -> float:
        """One block: the host time now and the audio time of the block's end."""
        self._recent.append(host_now_s - audio_now_s)
        self.offset_s = min(self._recent) - self.host_latency_s
        return self.offset_s

    def audio(self, host_s: float) -> float:
        return host_s - (self.offset_s or 0.0)


def beats_between(
    a_prev: float, a_now: float, host_now_s: float, tempo_bpm: float, meter: int, index0: int = 0
) -> list[tuple[int, float, int]]:
    """The beats of a bar-aligned beat timeline crossed in ``(a_prev, a_now]``: (beat
    number, host time, position in the bar). ``a`` is the beat position at host time
    ``host_now_s`` (an integer = a beat, a multiple of ``meter`` = a downbeat)."""
    if not tempo_bpm > 0 or a_now <= a_prev:
        return []
    spb = 60.0 / tempo_bpm
    out = []
    k = int(a_prev // 1) + 1
    while k <= a_now:
        out.append((k + index0, host_now_s - (a_now - k) * spb, k % meter + 1))
        k += 1
    return out
