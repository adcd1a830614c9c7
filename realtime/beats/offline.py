"""Offline (look-ahead) beat and bar tracking of a whole file.

:func:`track_offline` runs the live front end (:func:`file_frames`: the file framed
exactly as live input would be, short quiet stretches bridged as live), then Viterbi
decoding of the live tracker's beat state space (same prior, the autocorrelation comb on
a centred window) over the whole file, and Viterbi over bar positions per meter on the
live tracker's downbeat evidence (bass and loudness accents, harmonic change). Its default
activation is the hand-made one (the corpus importer and ``l2d synth`` were measured with
it); ``activation="learned"`` is available. Times are seconds of audio.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from learn2dance.realtime.beats.activation import LearnedActivation, features
from learn2dance.realtime.beats.frontend import BeatStateSpace, OnsetFrontend
from learn2dance.realtime.beats.tracker import (
    _METER_BIAS,
    _METERS,
    _W_BASS,
    _W_HARM,
    _W_LOUD,
    _activation,
    _candidate_meters,
    _PeakLevel,
    comb_loglik,
    make_activation,
)
from learn2dance.realtime.errors import ParameterError

__all__ = ["FileFrames", "OfflineBeats", "bridged_silence", "file_frames", "track_offline"]


@dataclass
class OfflineBeats:
    """Offline result: ``beats`` (B,) s, ``positions`` (B,) int (1 = downbeat),
    ``downbeats`` (D,) s, ``tempo_bpm`` (median inter-beat interval), ``meter``."""

    beats: np.ndarray
    positions: np.ndarray
    downbeats: np.ndarray
    tempo_bpm: float
    meter: int


def _sanitize(y: np.ndarray) -> np.ndarray:
    x = np.asarray(y, dtype=np.float64)
    if x.ndim == 2:
        x = x.mean(axis=1)
    elif x.ndim != 1:
        raise ParameterError(f"track_offline: y must be (n,) or (n, channels), got {x.shape}")
    x = np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)
    return np.clip(x, -1.0, 1.0).astype(np.float32)


def _zs(x: np.ndarray) -> np.ndarray:
    if x.size < 2:
        return np.zeros_like(x)
    return np.clip((x - x.mean()) / (x.std() + 1e-9), -3.0, 3.0)


def bridged_silence(quiet: np.ndarray, bridge_frames: int) -> np.ndarray:
    """Per frame: silent for the tracker, i.e. before the first sound, or below the
    silence level for more than ``bridge_frames`` consecutive frames up to and including
    this one (causal, as live)."""
    q = np.asarray(quiet, dtype=bool)
    run = np.zeros(q.size, dtype=np.int64)
    n = 0
    for t, v in enumerate(q):
        n = n + 1 if v else 0
        run[t] = n
    out = run > bridge_frames
    heard = np.flatnonzero(~q)
    out[: heard[0] if heard.size else q.size] = True
    return out


@dataclass
class FileFrames:
    """Per-frame front-end output of a whole file, as the live tracker sees it:
    ``odf``, ``bass`` (T,), ``quiet`` (T,) bool (window below the silence level),
    ``sound`` (T,) bool (not silence once short quiet stretches are bridged), ``chroma``
    (T, 12), ``level`` (T,) the peak level each sound frame is divided by (0 elsewhere),
    ``bands`` (T, 48) flux per mel band (None unless asked for), ``frontend``."""

    odf: np.ndarray
    bass: np.ndarray
    quiet: np.ndarray
    sound: np.ndarray
    chroma: np.ndarray
    level: np.ndarray
    bands: np.ndarray | None
    frontend: OnsetFrontend


def file_frames(
    y: np.ndarray, sr: int, *, gap_bridge_s: float = 1.2, bands: bool = False
) -> FileFrames:
    """Run the live front end over a whole file (non-finite samples become 0)."""
    x = _sanitize(y)
    fe = OnsetFrontend(int(sr))
    odf, bass, silent, chroma, diffs = [], [], [], [], []

    def grab(_t: int) -> None:
        if bands:
            diffs.append(fe.bands.copy())
        odf.append(fe.odf)
        bass.append(fe.bass)
        silent.append(fe.silent)
        chroma.append(fe.chroma.copy())

    for i in range(0, x.shape[0], 65536):
        fe.push(x[i : i + 65536], grab)
    odf_a = np.asarray(odf, dtype=float)
    quiet = np.asarray(silent, dtype=bool)
    sound = ~bridged_silence(quiet, int(round(gap_bridge_s * fe.fps)))
    level = np.zeros(odf_a.size)
    pl = _PeakLevel(fe.fps)
    for t in np.flatnonzero(sound):
        pl.update(float(odf_a[t]))
        level[t] = pl.current
    return FileFrames(
        odf=odf_a,
        bass=np.asarray(bass, dtype=float),
        quiet=quiet,
        sound=sound,
        chroma=np.asarray(chroma).reshape(-1, 12),
        level=level,
        bands=np.asarray(diffs, np.float32).reshape(-1, fe.fb.shape[0]) if bands else None,
        frontend=fe,
    )


def track_offline(
    y: np.ndarray,
    sr: int,
    *,
    meter: int | None = None,
    min_bpm: float = 55.0,
    max_bpm: float = 215.0,
    comb_strength: float = 2.0,
    tempo_prior_bpm: float = 110.0,
    tempo_prior_octaves: float = 0.8,
    gap_bridge_s: float = 1.2,
    meters: tuple[int, ...] | None = None,
    activation: str | Path = "flux",
) -> OfflineBeats:
    """Beats and bars of a whole file, with look-ahead (Viterbi decoding).

    Parameters
    ----------
    y : (n,) or (n, channels) float samples; non-finite values become 0
    sr : sample rate (Hz)
    meter : 2, 3, 4, or None to choose among them by the best Viterbi score
    min_bpm, max_bpm : tempo range (BPM)
    comb_strength : weight of the autocorrelation comb tempo evidence (as live, but on a
        6 s window centred on each frame); 0 disables it
    tempo_prior_bpm, tempo_prior_octaves : the log-normal tempo prior (as live)
    gap_bridge_s : quiet stretches up to this long count as sound (as live)
    meters : with ``meter=None``, the meters to choose among (default 2, 3, 4; e.g. the
        meters a dance model was trained in)
    activation : the beat activation, as for :class:`BeatTracker`; default ``"flux"``
        (the hand-made one: the offline mode, the corpus importer and ``l2d synth`` were
        measured with it; the learned activation was evaluated for the online tracker)
    """
    if meter is not None and meter not in _METERS:
        raise ParameterError(f"track_offline: meter must be None, 2, 3 or 4, got {meter}")
    cand_meters = _candidate_meters(meters, "track_offline")
    la = make_activation(activation, int(sr))
    ff = file_frames(y, sr, gap_bridge_s=gap_bridge_s, bands=la is not None)
    inf, T = ff.sound, ff.odf.size
    fe = ff.frontend
    ss = BeatStateSpace(
        fe.fps,
        min_bpm=min_bpm,
        max_bpm=max_bpm,
        tempo_prior_bpm=tempo_prior_bpm,
        tempo_prior_octaves=tempo_prior_octaves,
    )
    act = _file_activation(ff, la)
    if T == 0 or not inf.any():
        return OfflineBeats(np.zeros(0), np.zeros(0, int), np.zeros(0), 0.0, meter or 4)
    tll = _comb_tempo_loglik(act, inf, ss, comb_strength) if comb_strength > 0 else None
    # quiet frames carry no beat evidence (as live: bridged ones count as sound for the
    # activation level and the comb, but argue neither for nor against a beat)
    path = ss.viterbi(act, inf & ~ff.quiet, tempo_loglik=tll, every=25)
    bf = _kept_beat_frames(ss, path, ff.quiet)
    # a beat in the first frame can date a few ms before the file's start: clip to 0
    times = np.maximum(np.array([fe.frame_time(f) for f in bf]), 0.0)
    if bf.size < 2:
        return OfflineBeats(times, np.ones(bf.size, int), times, 0.0, meter or 4)
    tempo = 60.0 / float(np.median(np.diff(times)))
    down = _downbeat_evidence(ff, bf)
    best = None
    for m in cand_meters if meter is None else (meter,):
        score, st = _bar_viterbi(down, m, _METER_BIAS[m] if meter is None else None)
        if best is None or score > best[0]:
            best = (score, m, st)
    _, m_best, st = best
    pos = st + 1
    return OfflineBeats(times, pos.astype(int), times[pos == 1], tempo, int(m_best))


def _file_activation(ff: FileFrames, la: LearnedActivation | None) -> np.ndarray:
    """Beat activation (T,) of the sound frames (0.5 elsewhere): the hand-made one of the
    flux relative to the peak level when ``la`` is None, else the learned one."""
    inf, T = ff.sound, ff.odf.size
    act = np.full(T, 0.5)
    if la is None:
        act[inf] = [_activation(r) for r in ff.odf[inf] / np.maximum(ff.level[inf], 1e-6)]
    elif inf.any():
        # as live: the model's context holds the frames with sound only
        act[inf] = la.batch(features(ff.bands[inf], ff.level[inf], la.ctx))
    return act


def _comb_tempo_loglik(
    act: np.ndarray, inf: np.ndarray, ss: BeatStateSpace, comb_strength: float
) -> np.ndarray:
    """The live comb evidence (every 25 frames) on a centred 6 s window (offline may look
    ahead); silent frames carry no activation. (K, n_tempi)."""
    T = act.size
    every, half = 25, int(round(3.0 * ss.fps))
    xa = np.where(inf, act, 0.0)
    return np.stack(
        [
            comb_loglik(xa[max(0, c - half) : c + half], ss, comb_strength)
            for c in range(every // 2, T + every, every)
        ]
    )


def _kept_beat_frames(ss: BeatStateSpace, path: np.ndarray, quiet: np.ndarray) -> np.ndarray:
    """Phase-0 frames of the Viterbi ``path`` kept as beats. As live: a beat is kept when a
    frame with sound comes within 0.2 of its period (live emits it there, dated back to
    its phase-0 frame); so a beat dated one frame before a click is kept, and none falls
    in a quiet stretch longer than that."""
    T = quiet.size
    b0 = np.flatnonzero(ss.phase_of[path] == 0)
    tau0 = ss.tau_of[path[b0]]
    loud = np.concatenate([[0], np.cumsum(~quiet)])  # loud frames before index
    hi = np.minimum(b0 + np.maximum(1, np.ceil(0.2 * tau0).astype(int)), T)
    return b0[loud[hi] - loud[b0] > 0]


def _downbeat_evidence(ff: FileFrames, bf: np.ndarray) -> np.ndarray:
    """Per beat (B,): "this beat is a downbeat" evidence, as live: z-scored bass and
    loudness accents at the beat and the harmonic change from the previous beat segment."""
    odf_a, bass_a, ch, T = ff.odf, ff.bass, ff.chroma, ff.odf.size
    B = bf.size
    fb = np.clip(bf[:, None] + np.arange(-2, 3)[None, :], 0, T - 1)
    zb = _zs(bass_a[fb].max(axis=1))
    zl = _zs(odf_a[fb].max(axis=1))
    edges = np.concatenate([bf, [T]])
    segs = np.stack([ch[edges[b] : max(edges[b + 1], edges[b] + 1)].sum(axis=0) for b in range(B)])
    segs /= np.maximum(np.linalg.norm(segs, axis=1, keepdims=True), 1e-9)
    hc = np.zeros(B)
    hc[1:] = 1.0 - np.sum(segs[1:] * segs[:-1], axis=1)
    zh = _zs(hc)
    return _W_BASS * zb + _W_LOUD * zl + _W_HARM * zh


def _bar_viterbi(down: np.ndarray, m: int, bias: float | None) -> tuple[float, np.ndarray]:
    """Viterbi over the bar positions 0..m-1 (one step per beat, the next position with
    probability 0.98) with ``down`` added at position 0 and ``bias`` (meter estimation)
    added per beat: (best score, positions (B,))."""
    B = down.size
    eps = 0.02
    ltr = np.full((m, m), np.log(eps / max(m - 1, 1)))
    for p in range(m):
        ltr[p, (p + 1) % m] = np.log(1 - eps)
    delta = np.zeros(m)
    bp = np.zeros((B, m), dtype=np.intp)
    for b in range(B):
        if b > 0:
            cand = delta[:, None] + ltr
            bp[b] = np.argmax(cand, axis=0)
            delta = cand[bp[b], np.arange(m)]
        delta = delta.copy()
        delta[0] += down[b]
        if bias is not None:
            delta += bias
    st = np.empty(B, dtype=np.intp)
    s = int(np.argmax(delta))
    for b in range(B - 1, -1, -1):
        st[b] = s
        s = int(bp[b, s])
    return float(delta.max()), st
