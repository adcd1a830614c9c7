"""Perform a :class:`~learn2dance.offline.beatdata.scores.Work` and render it with FluidSynth.

Performance (every choice from the caller's seeded generator): a tempo in beats per
minute with a slow random-walk tempo curve (and sometimes a ritardando / accelerando),
swing of the off-beat eighths (works whose beat is a quarter note), humanised onsets
(+-jitter, the beat annotations stay on the performed grid) and velocities, General MIDI
programs per part. The resulting note events (also writable as a MIDI file at 1 ms per
tick, :func:`midi_bytes`) are rendered by the
FluidSynth library (pyfluidsynth; Debian package ``libfluidsynth3``) through a GM soundfont.
"""

from __future__ import annotations

import struct

import numpy as np

from learn2dance.offline.beatdata.scores import Work

#: GM programs drawn for melody / harmony parts (piano, organ, guitar, strings, brass,
#: reeds, pipes, accordion, harp, mallets)
MELODY_PROGRAMS = (0, 1, 4, 6, 11, 16, 19, 21, 22, 24, 25, 26, 40, 41, 42, 46, 48, 56, 60,
                   64, 65, 68, 71, 73, 74, 105)  # fmt: skip
BASS_PROGRAMS = (32, 33, 34, 35, 42, 43, 58, 0)
CHORD_PROGRAMS = (0, 4, 16, 24, 25, 48, 49, 21, 46)


def tempo_curve(n_beats: int, bpm: float, rng: np.random.Generator) -> np.ndarray:
    """Seconds per beat for each beat: a smoothed random walk (about 2 %) around ``bpm``,
    with a ritardando or accelerando of up to 12 % over a stretch in a third of the works."""
    walk = np.cumsum(rng.normal(0.0, 0.006, n_beats))
    walk -= np.linspace(walk[0], walk[-1], n_beats) * 0.7
    f = np.exp(np.clip(walk, -0.06, 0.06))
    if rng.random() < 0.33 and n_beats > 16:
        a = int(rng.integers(0, n_beats - 8))
        z = int(min(n_beats, a + rng.integers(8, 32)))
        r = rng.uniform(-0.12, 0.12)
        f[a:z] *= np.exp(np.linspace(0.0, r, z - a))
        f[z:] *= np.exp(r)
    return 60.0 / (bpm * f)


def beat_times(spb: np.ndarray, lead_in_s: float) -> np.ndarray:
    """Beat onsets (s), (n_beats + 1,) with the end of the last beat."""
    return lead_in_s + np.concatenate([[0.0], np.cumsum(spb)])


def ql_to_seconds(ql: np.ndarray, beat_ql: float, bt: np.ndarray, swing: float) -> np.ndarray:
    """Quarter-note offsets -> seconds on the performed beat grid ``bt``; ``swing`` (0.5 =
    straight) moves the off-beat eighth to that fraction of the beat."""
    pos = np.asarray(ql, float) / beat_ql
    k = np.clip(np.floor(pos).astype(int), 0, bt.size - 2)
    f = pos - k
    if swing != 0.5:
        f = np.where(f < 0.5, f * 2 * swing, swing + (f - 0.5) * 2 * (1 - swing))
    return bt[k] + f * (bt[k + 1] - bt[k])


def _vlq(n: int) -> bytes:
    out = [n & 0x7F]
    n >>= 7
    while n:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    return bytes(reversed(out))


def midi_bytes(events: list[tuple[int, bytes]]) -> bytes:
    """A format-0 MIDI file of (time in ms, message) events, 1 ms per tick."""
    events = sorted(events, key=lambda e: (e[0], e[1][0] & 0xF0 != 0x80))
    track = bytearray(b"\x00\xff\x51\x03\x0f\x42\x40")  # 1,000,000 us per quarter
    now = 0
    for t, msg in events:
        track += _vlq(max(0, t - now)) + msg
        now = max(now, t)
    track += b"\x00\xff\x2f\x00"
    head = b"MThd" + struct.pack(">IHHH", 6, 0, 1, 1000)
    return head + b"MTrk" + struct.pack(">I", len(track)) + bytes(track)


def perform(
    work: Work, notes: np.ndarray, bpm: float, rng: np.random.Generator, *, swing: float = 0.5
) -> tuple[list[tuple[int, bytes]], np.ndarray, float]:
    """MIDI events (time in ms, message), beat times (s, one per body beat) and the end
    time (s) of a performance (``midi_bytes`` makes a MIDI file of the events)."""
    spb = tempo_curve(work.n_beats, bpm, rng)
    bt = beat_times(spb, lead_in_s=float(rng.uniform(0.2, 1.5)))
    jitter = float(rng.uniform(0.0, 0.012))
    parts = sorted({int(p) for p in notes[:, 3]})
    chan, progs = {}, {}
    free = [c for c in range(16) if c != 9]
    for p in parts:
        if p == 9:
            chan[p] = 9
            continue
        chan[p] = free.pop(0)
        pool = BASS_PROGRAMS if p == 10 else CHORD_PROGRAMS if p == 11 else MELODY_PROGRAMS
        progs[chan[p]] = int(rng.choice(pool))
    ev: list[tuple[int, bytes]] = [(0, bytes([0xC0 | c, pr])) for c, pr in progs.items()]
    on = ql_to_seconds(notes[:, 0], work.beat_ql, bt, swing)
    off = ql_to_seconds(notes[:, 0] + notes[:, 1], work.beat_ql, bt, swing)
    on = on + rng.normal(0.0, jitter, on.size)
    off = np.maximum(off - 0.01, on + 0.03)
    vel = np.clip(notes[:, 4] * rng.uniform(0.8, 1.15, on.size), 20, 127).astype(int)
    for i in range(notes.shape[0]):
        c = chan[int(notes[i, 3])]
        pitch = int(np.clip(notes[i, 2], 0, 127))
        t0, t1 = int(round(1e3 * max(on[i], 0.0))), int(round(1e3 * off[i]))
        ev.append((t0, bytes([0x90 | c, pitch, int(vel[i])])))
        ev.append((t1, bytes([0x80 | c, pitch, 0])))
    return ev, bt[:-1], float(bt[-1])


_SYNTHS: dict = {}


def _synth(soundfont: str, sr: int):
    """A FluidSynth instance with ``soundfont`` loaded, kept per (soundfont, rate): loading
    a compressed .sf3 takes many seconds, rendering a piece well under one."""
    key = (soundfont, int(sr))
    if key not in _SYNTHS:
        import fluidsynth

        syn = fluidsynth.Synth(samplerate=float(sr), gain=0.5)
        _SYNTHS[key] = (syn, syn.sfload(soundfont))
    return _SYNTHS[key]


def render_events(
    events: list[tuple[int, bytes]], soundfont: str, sr: int, *, reverb: bool = False
) -> np.ndarray:
    """Render (ms, message) note-on / note-off / program-change events through
    ``soundfont`` (pyfluidsynth), with a 2 s tail: mono float32 at ``sr``."""
    syn, sfid = _synth(soundfont, sr)
    syn.system_reset()
    syn.set_reverb(roomsize=0.5, damping=0.3, width=0.8, level=0.6 if reverb else 0.0)
    for ch in range(16):
        syn.program_select(ch, sfid, 128 if ch == 9 else 0, 0)
    chunks, now = [], 0
    for t_ms, msg in sorted(events, key=lambda e: (e[0], e[1][0] & 0xF0 != 0x80)):
        n = int(round(t_ms * sr / 1000.0)) - now
        if n > 0:
            chunks.append(syn.get_samples(n))
            now += n
        kind, ch = msg[0] & 0xF0, msg[0] & 0x0F
        if kind == 0x90:
            syn.noteon(ch, msg[1], msg[2])
        elif kind == 0x80:
            syn.noteoff(ch, msg[1])
        elif kind == 0xC0:
            syn.program_select(ch, sfid, 128 if ch == 9 else 0, msg[1])
    chunks.append(syn.get_samples(int(2.0 * sr)))
    y = np.concatenate(chunks).astype(np.float32).reshape(-1, 2).mean(axis=1)
    return y / 32768.0
