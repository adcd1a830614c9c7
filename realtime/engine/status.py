"""The engine's public, read-only status (:meth:`Engine.status`): what the commands'
progress lines, the HUD and OSC show, without reaching into the engine."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EngineStatus:
    """A snapshot of the live engine, taken on the engine thread between blocks.

    time_s : audio processed so far (s of audio, from the sample counter)
    tempo_bpm : the last tracked tempo (0 before the first beat with one)
    bar : show bar index (hold bars included; -1 before the first bar)
    figure : the figure danced in the current bar ("" before the first bar)
    next_figure : the figure announced for the next bar (with look-ahead the one committed,
        live the transition model's prediction; "" before the first bar)
    meter : beats per bar of the current bar
    locked : a beat was reported within ``max(lost_lock_s, 1.25 bars)`` of ``time_s``
    hold : the current bar is a hold bar (beat lock lost, or before the first downbeat)
    bar_phase : phase of the current bar, in [0, 1)
    beats, bars : beats reported and figures committed so far
    paused, stopped : ``/l2d/pause`` and ``/l2d/stop`` state
    mode : the decoder mode (best | likely | exchangeable)
    clock : the clock the beats come from now: audio (the beat tracker), link or midi
    """

    time_s: float
    tempo_bpm: float
    bar: int
    figure: str
    next_figure: str
    meter: int
    locked: bool
    hold: bool
    bar_phase: float
    beats: int
    bars: int
    paused: bool
    stopped: bool
    mode: str
    clock: str = "audio"
