"""Synthetic music with exact beat and bar ground truth, for tests and the evaluation.

A track is a drum kit (kick on the downbeat, softer kick mid-bar in even meters, snare on
the other beats, hi-hat on eighths), a bass note on each downbeat and a sustained triad
that changes every bar. Options add gradual tempo ramps, a sudden tempo jump, a silence
gap, syncopated off-beat accents and a start in the middle of the song.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from learn2dance.realtime.errors import ParameterError


@dataclass
class SynthTrack:
    """``y`` (n,) or (n, 2) float32 in [-1, 1]; ``beats`` (B,) s; ``positions`` (B,) 1 = downbeat;
    ``meter``; ``sr`` Hz; ``events`` dict of special times (s): ``jump_s``, ``silence``
    ``(start_s, end_s)``."""

    y: np.ndarray
    sr: int
    beats: np.ndarray
    positions: np.ndarray
    meter: int
    events: dict


def _env(n: int, sr: int, decay_s: float) -> np.ndarray:
    t = np.arange(n) / sr
    return np.exp(-t / decay_s)


def _instruments(sr: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    n = int(0.25 * sr)
    t = np.arange(n) / sr
    f = 50.0 + 100.0 * np.exp(-t / 0.03)
    kick = np.sin(2 * np.pi * np.cumsum(f) / sr) * _env(n, sr, 0.08)
    ns = int(0.15 * sr)
    noise = rng.standard_normal(ns)
    snare = np.diff(noise, prepend=0.0) * 0.5 + 0.3 * np.sin(2 * np.pi * 190 * np.arange(ns) / sr)
    snare *= _env(ns, sr, 0.04)
    nh = int(0.05 * sr)
    hh = np.diff(np.diff(rng.standard_normal(nh), prepend=0.0), prepend=0.0) * _env(nh, sr, 0.01)
    return {"kick": kick * 0.9, "snare": snare * 0.35, "hat": hh * 0.08}


def _add(y: np.ndarray, x: np.ndarray, at: float, sr: int, gain: float = 1.0) -> None:
    i = int(round(at * sr))
    if i >= y.shape[0] or i + x.shape[0] <= 0:
        return
    j0 = max(0, -i)
    j1 = min(x.shape[0], y.shape[0] - i)
    y[i + j0 : i + j1] += gain * x[j0:j1]


def synth_track(
    sr: int = 44100,
    *,
    meter: int = 4,
    bpm: float = 120.0,
    bars: int = 16,
    bpm_end: float | None = None,
    jump_bar: int | None = None,
    jump_factor: float = 1.15,
    silence_bar: int | None = None,
    silence_s: float = 4.0,
    syncopation: bool = False,
    start_s: float = 0.0,
    lead_in_s: float = 0.0,
    stereo: bool = False,
    seed: int = 0,
) -> SynthTrack:
    """Render a synthetic track; returns :class:`SynthTrack` with exact beat times.

    Parameters
    ----------
    meter : beats per bar (2, 3 or 4; any >= 2 works)
    bpm : starting tempo (beats per minute); ``bpm_end`` ramps linearly per beat to it
    bars : number of bars
    jump_bar, jump_factor : from bar ``jump_bar`` on, the tempo is multiplied by the factor
    silence_bar, silence_s : a gap of ``silence_s`` seconds of digital silence before bar
        ``silence_bar``; the music then resumes on a downbeat (ground truth has no beats
        in the gap)
    syncopation : add off-beat kicks/snares and accent the off-beat hi-hats
    start_s : cut the first ``start_s`` seconds (start mid-song; ground truth shifted)
    lead_in_s : leading silence before the first beat
    """
    if meter < 2 or bars < 1 or bpm <= 0:
        raise ParameterError(
            f"synth_track: need meter >= 2, bars >= 1, bpm > 0 (got {meter}, {bars}, {bpm})"
        )
    rng = np.random.default_rng(seed)
    inst = _instruments(sr, rng)
    n_beats = meter * bars
    bpms = np.full(n_beats, float(bpm))
    if bpm_end is not None:
        bpms = np.linspace(bpm, bpm_end, n_beats)
    if jump_bar is not None:
        bpms[jump_bar * meter :] *= jump_factor
    beats, events, end = _beat_times(bpms, meter, lead_in_s, silence_bar, silence_s, jump_bar)
    y = np.zeros(int(end * sr) + 1)
    # chords: triads from a random progression, one per bar
    roots = rng.choice([0, 2, 4, 5, 7, 9], size=bars)
    positions = (np.arange(n_beats) % meter) + 1
    for k in range(n_beats):
        bt = beats[k]
        ibi = 60.0 / bpms[k]
        p = positions[k]
        if p == 1:
            _add(y, inst["kick"], bt, sr, 1.0)
            _add_bar_chord(y, int(roots[k // meter]), bt, meter * ibi, sr)
        elif meter % 2 == 0 and p == meter // 2 + 1:
            _add(y, inst["kick"], bt, sr, 0.6)
            _add(y, inst["snare"], bt, sr, 0.7)
        else:
            _add(y, inst["snare"], bt, sr, 1.0)
        _add(y, inst["hat"], bt, sr, 1.0)
        _add(y, inst["hat"], bt + ibi / 2, sr, 1.6 if syncopation else 0.8)
        if syncopation and rng.random() < 0.5:
            _add(y, inst["kick"], bt + ibi / 2, sr, 0.5)
    if "silence" in events:
        a, b = events["silence"]
        y[int(a * sr) : int(b * sr)] = 0.0
    y = np.clip(y / max(1.0, np.max(np.abs(y)) / 0.9), -1.0, 1.0)
    if start_s > 0:
        y, beats, positions, events = _cut_start(y, sr, beats, positions, events, start_s)
    y = y.astype(np.float32)
    if stereo:
        y = np.stack([y, 0.8 * y], axis=1)
    return SynthTrack(y=y, sr=sr, beats=beats, positions=positions, meter=meter, events=events)


def _beat_times(
    bpms: np.ndarray,
    meter: int,
    lead_in_s: float,
    silence_bar: int | None,
    silence_s: float,
    jump_bar: int | None,
) -> tuple[np.ndarray, dict, float]:
    """(beat times (s), events: ``silence`` (start, end) and ``jump_s``, end of the track
    (s)) for per-beat tempi ``bpms``."""
    t = lead_in_s + 0.1
    beats = np.empty(bpms.size)
    events: dict = {}
    for k in range(bpms.size):
        if silence_bar is not None and k == silence_bar * meter:
            events["silence"] = (t, t + silence_s)
            t += silence_s
        if jump_bar is not None and k == jump_bar * meter:
            events["jump_s"] = t
        beats[k] = t
        t += 60.0 / bpms[k]
    return beats, events, t + 0.5


def _add_bar_chord(y: np.ndarray, r: int, bt: float, dur: float, sr: int) -> None:
    """A triad on root ``r`` (semitones above C4) and its bass note, for one bar of
    ``dur`` s from ``bt`` s."""
    nb = int(dur * sr)
    tt = np.arange(nb) / sr
    env = np.minimum(1.0, tt / 0.01) * np.exp(-tt / (dur * 0.8))
    chord = np.zeros(nb)
    for semi in (0, 4 if r in (0, 5, 7) else 3, 7):
        f0 = 261.63 * 2 ** ((r + semi) / 12.0)
        chord += np.sin(2 * np.pi * f0 * tt) + 0.3 * np.sin(4 * np.pi * f0 * tt)
    _add(y, 0.06 * chord * env, bt, sr)
    fb = 65.41 * 2 ** (r / 12.0)
    _add(y, 0.35 * np.sin(2 * np.pi * fb * tt) * np.exp(-tt / 0.4), bt, sr)


def _cut_start(
    y: np.ndarray, sr: int, beats: np.ndarray, positions: np.ndarray, events: dict, start_s: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Cut the first ``start_s`` seconds; the ground truth shifted with them."""
    y = y[int(round(start_s * sr)) :]
    keep = beats >= start_s
    beats, positions = beats[keep] - start_s, positions[keep]
    events = {
        k: (tuple(x - start_s for x in v) if isinstance(v, tuple) else v - start_s)
        for k, v in events.items()
    }
    return y, beats, positions, events
