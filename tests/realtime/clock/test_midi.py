"""MIDI clock as the bar clock: the clock logic on mido messages (24 ppqn, Start / Stop /
Continue, Song Position Pointer, tempo), its beats in audio time, and the device path
(skipped where there is no ALSA sequencer)."""

from __future__ import annotations

import queue

import mido
import pytest

from learn2dance.realtime.clock.midi import (
    CLOCKS_PER_BEAT,
    MidiClock,
    MidiClockLogic,
    alsa_sequencer_present,
)
from learn2dance.realtime.errors import L2DError

BPM = 123.0
TICK = 60.0 / BPM / CLOCKS_PER_BEAT


def _ticks(logic: MidiClockLogic, n: int, t0: float, meter: int = 4) -> list:
    out = []
    for i in range(n):
        out += logic.feed(mido.Message("clock"), t0 + i * TICK, meter)
    return out


def test_start_then_24_clocks_per_beat_with_bar_positions_and_tempo():
    lg = MidiClockLogic()
    assert _ticks(lg, 30, 0.0) == []  # not started: no beats (the tempo is still heard)
    lg.feed(mido.Message("start"), 1.0, 4)
    beats = _ticks(lg, 24 * 5, 1.0)
    assert [(k, p) for k, _, p, _ in beats] == [(0, 1), (1, 2), (2, 3), (3, 4), (4, 1)]
    assert [h for _, h, _, _ in beats] == pytest.approx([1.0 + 24 * k * TICK for k in range(5)])
    assert beats[-1][3] == pytest.approx(BPM, rel=1e-6)
    assert lg.leads(1.0 + 24 * 5 * TICK)
    assert not lg.leads(1.0 + 24 * 5 * TICK + 1.0)  # no tick for a second: not leading


def test_stop_continue_and_song_position():
    lg = MidiClockLogic()
    lg.feed(mido.Message("start"), 0.0, 3)
    _ticks(lg, 24 * 2 + 5, 0.0, 3)  # two beats and a bit
    lg.feed(mido.Message("stop"), 1.0, 3)
    assert not lg.leads(1.0) and _ticks(lg, 30, 1.0, 3) == []  # stopped: clocks ignored
    lg.feed(mido.Message("continue"), 2.0, 3)
    beats = _ticks(lg, 24, 2.0, 3)
    assert [(k, p) for k, _, p, _ in beats] == [(3, 1)]  # 53 ticks + 19 more: beat 3
    # Song Position Pointer: 16ths from the start (6 clocks each); 24 16ths = bar 3 of 3/4 ... beat 6
    lg.feed(mido.Message("songpos", pos=24), 3.0, 3)
    beats = _ticks(lg, 1, 3.0, 3)
    assert [(k, p) for k, _, p, _ in beats] == [(6, 1)]


def test_midi_clock_beats_in_audio_time_and_fallback():
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    clock = MidiClock(inbox=inbox)
    import time

    now = time.monotonic()
    assert clock.poll(10.0, 4) is None  # nothing yet: the audio leads
    inbox.put((mido.Message("start"), now - 0.9))
    for i in range(int(0.9 / TICK)):
        inbox.put((mido.Message("clock"), now - 0.9 + i * TICK))
    beats = clock.poll(10.0, 4)
    assert beats is not None and [b.position for b in beats] == [1, 2]
    # host time -> audio time: the beat 0.9 s ago is 0.9 s before the block's end
    assert beats[0].time_s == pytest.approx(10.0 - 0.9, abs=0.01)
    assert beats[0].tempo_bpm == 0.0 and beats[0].next_beat_s is None  # no tempo yet
    assert beats[1].tempo_bpm == pytest.approx(BPM, rel=1e-6)
    assert beats[1].next_downbeat_s == pytest.approx(beats[1].time_s + 3 * 60 / BPM, rel=1e-6)
    assert clock.stats()["midi_beats"] == 2


def test_midi_device_path():
    if not alsa_sequencer_present():
        with pytest.raises(L2DError, match="no ALSA sequencer"):
            MidiClock("any")
        pytest.skip("no ALSA sequencer (/dev/snd/seq) on this machine: no MIDI device to open")
    with pytest.raises(L2DError, match="no MIDI input port"):
        MidiClock("no such port 12345")
