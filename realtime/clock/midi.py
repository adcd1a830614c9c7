"""MIDI clock as the bar clock (``l2d live --clock midi[:PORT]``), through mido +
python-rtmidi.

MIDI beat clock: 24 ``clock`` messages per quarter note, ``start`` (from the top: the
next clock is beat 1 of bar 1), ``stop``, ``continue`` (from where it stopped) and
``songpos`` (Song Position Pointer: the position in sixteenth notes, 6 clocks each).
:class:`MidiClockLogic` turns timed messages into beats (every 24 clocks; position in the
bar by the meter; tempo from the median clock interval of the last beat); it leads while
the clock runs and ticks. :class:`MidiClock` feeds it from an input port: the port's
callback (rtmidi's thread) only puts ``(message, host time)`` into a queue; the engine
drains it once per block and maps host time to audio time
(:class:`~.base.HostToAudio`).
"""

from __future__ import annotations

import queue
import time
from collections import deque
from pathlib import Path
from typing import Any

from learn2dance.realtime.clock.base import ClockBeat, HostToAudio
from learn2dance.realtime.errors import L2DError

CLOCKS_PER_BEAT = 24
#: the clock leads while a tick came within this long (s)
TICK_TIMEOUT_S = 0.5


class MidiClockLogic:
    """MIDI clock messages (``mido.Message`` or anything with ``.type`` / ``.pos``) with
    their host times -> beats ``(beat number, host time, position, tempo BPM)``."""

    def __init__(self) -> None:
        self.running = False
        self.tick = 0  #: clocks since the song's start
        self.last_tick_s = -1e9
        self._intervals: deque[float] = deque(maxlen=CLOCKS_PER_BEAT)
        self.tempo_bpm = 0.0
        self.starts = 0

    def feed(self, msg: Any, host_s: float, meter: int) -> list[tuple[int, float, int, float]]:
        """One message at host time ``host_s``: the beat it makes, if any."""
        kind = getattr(msg, "type", "")
        if kind == "start":
            self.running, self.tick = True, 0
            self.starts += 1
            self._intervals.clear()
        elif kind == "continue":
            self.running = True
        elif kind == "stop":
            self.running = False
        elif kind == "songpos":
            self.tick = int(msg.pos) * 6
        elif kind == "clock":
            return self._clock(host_s, meter)
        return []

    def _clock(self, host_s: float, meter: int) -> list[tuple[int, float, int, float]]:
        if self.last_tick_s > -1e9 and 0 < host_s - self.last_tick_s < TICK_TIMEOUT_S:
            self._intervals.append(host_s - self.last_tick_s)
        self.last_tick_s = host_s
        if not self.running:
            return []
        out = []
        if self.tick % CLOCKS_PER_BEAT == 0:
            if len(self._intervals) >= 6:
                iv = sorted(self._intervals)[len(self._intervals) // 2]
                self.tempo_bpm = 60.0 / (iv * CLOCKS_PER_BEAT)
            k = self.tick // CLOCKS_PER_BEAT
            out.append((k, host_s, k % max(1, meter) + 1, self.tempo_bpm))
        self.tick += 1
        return out

    def leads(self, host_now_s: float) -> bool:
        """Running, ticking, and a tempo known."""
        return (
            self.running and host_now_s - self.last_tick_s < TICK_TIMEOUT_S and self.tempo_bpm > 0
        )


def alsa_sequencer_present() -> bool:
    """rtmidi's ALSA back end needs the kernel's sequencer device."""
    return Path("/dev/snd/seq").exists()


class MidiClock:
    """MIDI clock from an input port as the bar clock (module docstring).

    port : a port name (or part of one), None: the first input port
    inbox : a ready queue of ``(message, host time)`` (tests); default: open ``port``
    """

    name = "midi"

    def __init__(self, port: str | None = None, *, inbox: queue.SimpleQueue | None = None):
        self.logic = MidiClockLogic()
        self.map = HostToAudio()
        self.inbox: queue.SimpleQueue = inbox if inbox is not None else queue.SimpleQueue()
        self._port = None
        self.port_name = "(injected)"
        if inbox is None:
            self._port, self.port_name = self._open(port)
        self.beats = 0

    def _open(self, port: str | None) -> tuple[Any, str]:
        if not alsa_sequencer_present():
            raise L2DError(
                "--clock midi: no MIDI here (no ALSA sequencer: /dev/snd/seq is missing; "
                "load the snd-seq kernel module)"
            )
        import mido

        names = mido.get_input_names()
        match = [n for n in names if port is None or port.lower() in n.lower()]
        if not match:
            raise L2DError(
                f"--clock midi: no MIDI input port {port!r} (inputs: {', '.join(names) or 'none'})"
            )
        inbox = self.inbox

        def on_message(msg: Any) -> None:  # rtmidi's thread: only a queue put
            inbox.put((msg, time.monotonic()))

        return mido.open_input(match[0], callback=on_message), match[0]

    def poll(self, audio_now_s: float, meter: int) -> list[ClockBeat] | None:
        host_now = time.monotonic()
        self.map.update(host_now, audio_now_s)
        raw = []
        while True:
            try:
                msg, h = self.inbox.get_nowait()
            except queue.Empty:
                break
            raw += self.logic.feed(msg, h, meter)
        if not self.logic.leads(host_now):
            return None
        out = []
        for k, h, pos, bpm in raw:
            t = self.map.audio(h)
            if bpm > 0:  # the tempo is known after the first quarter of clocks
                spb = 60.0 / bpm
                out.append(ClockBeat(k, t, pos, bpm, t + spb, t + (meter - pos + 1) * spb))
            else:
                out.append(ClockBeat(k, t, pos, 0.0))
        self.beats += len(out)
        return out

    def tempo_hint(self, bpm: float) -> None:
        """MIDI clock is received only: nothing is published."""

    def stats(self) -> dict:
        return {
            "clock": self.name,
            "midi_port": self.port_name,
            "midi_tempo_bpm": self.logic.tempo_bpm,
            "midi_beats": self.beats,
            "midi_starts": self.logic.starts,
        }

    def close(self) -> None:
        if self._port is not None:
            self._port.close()
            self._port = None
