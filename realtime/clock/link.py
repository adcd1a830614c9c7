"""Ableton Link as the bar clock (``l2d live --clock link|auto``), through ``aalink``.

Link shares a tempo and a beat timeline between the applications of a session (Live,
Traktor, Rekordbox, Serato, Resolume, TouchDesigner ... on the local network; on one
machine over the loopback). Its *quantum* is the number of beats a phase cycle spans:
we set it to the meter the engine dances in, so Link's phase 0 (its bar starts) are our
downbeats, aligned with every peer that uses the same quantum.

Per engine block :meth:`LinkClock.poll` reads the session state (host time, tempo, beat,
phase, peers: a few microseconds), maps Link's host time to audio time
(:class:`~.base.HostToAudio`) and returns the beats crossed since the last block, each
with its next beat and next downbeat. It leads while the session has peers (a session of
one is just our own clock); otherwise it returns ``None`` and the engine follows its
audio beat tracker. ``publish``: while the tracker leads, our tempo is set as the
session's tempo (at most once a second), so that peers that follow Link follow the music.

``aalink`` needs an asyncio event loop for its callbacks: the Link object lives in a
small thread that runs one (:class:`_LinkThread`); the engine only reads properties.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from learn2dance.realtime.clock.base import ClockBeat, HostToAudio, beats_between
from learn2dance.realtime.errors import L2DError


class _LinkThread:
    """An ``aalink.Link`` created in (and kept alive by) its own asyncio loop thread."""

    def __init__(self, tempo_bpm: float, timeout_s: float = 5.0) -> None:
        try:
            import aalink  # noqa: F401
        except ImportError as e:  # pragma: no cover - a base dependency
            raise L2DError(f"--clock link needs the aalink package ({e})") from e
        self.link: Any = None
        self._loop: Any = None
        self._error: BaseException | None = None
        ready = threading.Event()
        self.thread = threading.Thread(
            target=self._run, args=(tempo_bpm, ready), name="l2d-link", daemon=True
        )
        self.thread.start()
        if not ready.wait(timeout_s) or self.link is None:
            raise L2DError(f"Ableton Link did not start ({self._error or 'timeout'})")

    def _run(self, tempo_bpm: float, ready: threading.Event) -> None:
        import asyncio

        import aalink

        loop = asyncio.new_event_loop()

        async def make() -> Any:
            return aalink.Link(float(tempo_bpm))

        try:
            self.link = loop.run_until_complete(make())
        except BaseException as e:  # noqa: BLE001 - reported by __init__
            self._error = e
            ready.set()
            return
        self._loop = loop
        ready.set()
        loop.run_forever()
        loop.close()

    def close(self) -> None:
        if self.link is not None:
            self.link.enabled = False
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._loop.stop)
        self.thread.join(2.0)


def aligned_beat(beat: float, phase: float, quantum: int) -> float:
    """The beat position nearest ``beat`` whose value modulo ``quantum`` is Link's
    ``phase``: an integer multiple of the quantum is a bar start of the session."""
    q = float(quantum)
    return beat + ((phase - beat) + q / 2) % q - q / 2


class LinkClock:
    """Ableton Link as the bar clock (module docstring).

    meter : the quantum at start (each poll sets the engine's current meter)
    publish : while the audio tracker leads, publish its tempo to the session
    lead : follow the session while it has peers (False: only publish)
    link : an object with Link's properties (tests); default a real ``aalink.Link``
    """

    name = "link"

    def __init__(
        self, meter: int, *, publish: bool = False, lead: bool = True, link: Any = None
    ) -> None:
        self._thread = None
        if link is None:
            self._thread = _LinkThread(120.0)
            link = self._thread.link
        self.link = link
        self.link.quantum = int(meter)
        self.link.enabled = True
        self.publish = bool(publish)
        self.lead = bool(lead)
        self.map = HostToAudio()
        self._a_prev: float | None = None
        self._leading = False
        self._last_publish = -1e9
        self.max_peers = 0
        self.beats = 0
        self.tempo_bpm = float(self.link.tempo)
        self.peers = 0

    def poll(self, audio_now_s: float, meter: int) -> list[ClockBeat] | None:
        """The session's beats since the last block (audio time), or None when the
        session has no peers (the audio tracker leads)."""
        lk = self.link
        if int(lk.quantum) != int(meter):
            lk.quantum = int(meter)
        host = lk.time.total_seconds()
        self.map.update(host, audio_now_s)
        self.peers = int(lk.num_peers)
        self.max_peers = max(self.max_peers, self.peers)
        tempo = float(lk.tempo)
        self.tempo_bpm = tempo
        a = aligned_beat(float(lk.beat), float(lk.phase), int(meter))
        leading = self.lead and self.peers > 0
        prev, self._a_prev = self._a_prev, a
        if not leading or prev is None or not self._leading:
            self._leading = leading
            return [] if leading else None  # (re)joined: no backlog of beats
        if a < prev or a - prev > 2 * meter:  # the timeline jumped: start from here
            return []
        spb = 60.0 / tempo
        out = []
        for k, h, pos in beats_between(prev, a, host, tempo, int(meter)):
            t = self.map.audio(h)
            to_down = int(meter) - (pos - 1)
            out.append(ClockBeat(k, t, pos, tempo, t + spb, t + to_down * spb))
        self.beats += len(out)
        return out

    def tempo_hint(self, bpm: float) -> None:
        """The audio tracker's tempo: published to the session with ``publish`` while
        the tracker leads (at most once a second, changes above 0.05 BPM)."""
        if not self.publish or self._leading or not 20.0 <= bpm <= 999.0:
            return
        now = time.monotonic()
        if now - self._last_publish >= 1.0 and abs(float(self.link.tempo) - bpm) > 0.05:
            self.link.tempo = float(bpm)
            self._last_publish = now

    def stats(self) -> dict:
        return {
            "clock": self.name,
            "link_peers_max": self.max_peers,
            "link_tempo_bpm": self.tempo_bpm,
            "link_beats": self.beats,
            "link_offset_s": self.map.offset_s,
            "link_publish": self.publish,
        }

    def close(self) -> None:
        if self._thread is not None:
            self._thread.close()
            self._thread = None
