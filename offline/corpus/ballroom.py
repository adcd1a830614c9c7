"""Import the ballroom data set (ChoreoNet labels + music + Tang 2018 skeletons) as a corpus.

Source layout (``../shared/data/ballroom``, described in ``DATA.md`` and ``docs/ballroom.md``)::

    choreography/{W,C,R,T}.json   dances: start_pos / end_pos (25 fps music frames),
                                  movements (figure labels), durations (beats)
    music/<D>/<dance_id>.mp3      the music (W, C, R only)
    skeletons/DANCE_<D>_<id>.skeletons.json.gz   {"length", "center" (T,3),
                                  "skeletons" (T,23,3)}, beat-normalised frames

What the importer does per dance (``l2d corpus ballroom``):

1. **Beats from the audio.** Beats are tracked offline in the music with the tempo
   search limited to [0.75, 1.33] x the label-implied tempo (so the tracker cannot
   jump an octave; DATA.md warns librosa's unconstrained tempo doubles on waltzes), by
   :func:`learn2dance.realtime.beats.offline.track_offline` and by librosa's DP; the track that
   fits a steady tempo best is kept (:func:`track_beats`). The tracked tempo is the
   slope of a robust line fitted to the tracked beats inside the labelled span
   (:func:`fit_beat_line`), not a histogram peak.
2. **Misalignment check** (:func:`check_alignment`): label-implied tempo =
   ``sum(durations) / (end - start)``. A piece whose tracked tempo differs from it by more
   than ``tol`` (default 3 %) is *misaligned*: its labelled beats drift off the music by
   ``n_beats * |ratio - 1|`` beats over the piece. No octave relation is accepted, because
   the tempo search is already limited to around the label tempo: a ratio outside the
   tolerance means the labels do not count the beats of this audio.
3. **Bar grid** (:func:`layout_bars`): the first figure is anchored at ``start_pos / 25``
   s, snapped to the nearest tracked beat; labelled beat k is tracked beat ``b0 + k``
   (extrapolated with the fitted period past the last tracked beat). A figure of d beats
   becomes ``d // meter`` bars of ``meter`` beats; a remainder ``r`` becomes its own short
   bar if ``r >= meter / 2``, else it is added to the figure's last bar (flag
   ``irregular_bars``). All Waltz durations are multiples of 3; C and R have 2-beat
   figures (one short bar each).
4. **Motion** (:func:`warp_motion`): skeleton frame k is labelled beat ``k / fpb`` with
   ``fpb = n_frames / sum(durations)``; the output frame at audio time t takes the source
   frame ``beat(t) * fpb``, where beat(t) interpolates the bar grid's beat times. Joint
   rotations are derived per source frame (:mod:`.ballroom_skeleton`) and slerped;
   positions and the root are interpolated linearly.

All times are seconds of the piece's audio.
"""

from __future__ import annotations

import gzip
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from learn2dance.realtime.errors import CorpusError, ParameterError

#: beats per bar per dance type
METERS: dict[str, int] = {"W": 3, "C": 4, "R": 4, "T": 4}
DANCE_NAMES = {"W": "waltz", "C": "cha-cha", "R": "rumba", "T": "tango"}
#: frame rate of ``start_pos`` / ``end_pos`` in the choreography files
LABEL_FPS = 25.0
#: default relative tempo tolerance for the misalignment check
DEFAULT_TEMPO_TOL = 0.03
#: the tracker's tempo search range, relative to the label-implied tempo
TEMPO_SEARCH = (0.75, 1.33)
#: analysis sample rate and hop for onset envelopes (Hz, samples)
ANALYSIS_SR = 22050
ANALYSIS_HOP = 256


# ----------------------------------------------------------------------------- labels


@dataclass
class Dance:
    """One labelled dance of ``choreography/<D>.json``. Times in seconds."""

    name: str
    dance_type: str
    dance_id: int
    start_s: float
    end_s: float
    movements: list[str]
    durations: list[int]  # beats per figure

    @property
    def piece_id(self) -> str:
        return f"{self.dance_type}_{self.dance_id}"

    @property
    def n_beats(self) -> int:
        return int(sum(self.durations))

    @property
    def label_bpm(self) -> float:
        """Label-implied tempo: labelled beats / labelled span (BPM)."""
        return 60.0 * self.n_beats / (self.end_s - self.start_s)


def read_choreography(src: str | Path, dance: str) -> list[Dance]:
    """Read ``SRC/choreography/<dance>.json``; raises :class:`CorpusError` naming the field."""
    if dance not in METERS:
        raise ParameterError(f"dance must be one of {sorted(METERS)}, got {dance!r}")
    path = Path(src) / "choreography" / f"{dance}.json"
    if not path.is_file():
        raise CorpusError(path, None, "choreography file not found")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise CorpusError(path, None, f"not valid JSON ({e})") from e
    if not isinstance(data, list):
        raise CorpusError(path, None, "must be a list of dances")
    out = []
    for i, d in enumerate(data):
        for k in ("name", "dance_id", "start_pos", "end_pos", "movements", "durations"):
            if not isinstance(d, dict) or k not in d:
                raise CorpusError(path, f"[{i}].{k}", "missing")
        mv, du = d["movements"], d["durations"]
        if not isinstance(mv, list) or not isinstance(du, list) or len(mv) != len(du) or not mv:
            raise CorpusError(
                path, f"[{i}].durations", "movements and durations must be equal-length lists"
            )
        if not all(isinstance(x, int) and x > 0 for x in du):
            raise CorpusError(path, f"[{i}].durations", "must be positive integers (beats)")
        s, e = float(d["start_pos"]) / LABEL_FPS, float(d["end_pos"]) / LABEL_FPS
        if not e > s >= 0:
            raise CorpusError(path, f"[{i}].end_pos", f"must exceed start_pos ({d['start_pos']})")
        out.append(Dance(str(d["name"]), dance, int(d["dance_id"]), s, e, [str(x) for x in mv], du))
    return out


# ----------------------------------------------------------------------------- beats


@dataclass
class BeatTrack:
    """Tracked beats of one piece. ``times`` (N,) s; ``period_s`` / ``tempo_bpm`` from the
    line fitted to the beats inside the labelled span; ``method`` names the tracker."""

    times: np.ndarray
    period_s: float
    tempo_bpm: float
    method: str
    onset_env: np.ndarray | None = None  # (M,) onset strength at ANALYSIS_HOP
    onset_fps: float = ANALYSIS_SR / ANALYSIS_HOP
    residual_s: float = 0.0  # rms residual of the beats around the fitted line
    tempo_by_tracker: dict[str, float] = field(default_factory=dict)  # BPM per tried tracker


def fit_beat_line(times: np.ndarray) -> tuple[float, float, float]:
    """Robust line ``t = t0 + k * period`` through beat times (N,) s.

    Beat indices are counted along the inter-beat intervals relative to the median
    interval p: an interval of about 2p adds 2 (a skipped beat), a beat closer than 0.6p
    to the previous kept one is dropped (a doubled beat). A plain fit against 0..N-1
    would bend the slope at every such tracking slip. Returns
    ``(period_s, t0_s, rms_residual_s)``.
    """
    t = np.sort(np.asarray(times, float))
    if t.size < 2:
        raise ParameterError("fit_beat_line needs at least 2 beats")
    p = float(np.median(np.diff(t)))
    kept, idx = [t[0]], [0]
    for x in t[1:]:
        gap = x - kept[-1]
        if gap < 0.6 * p:
            continue
        kept.append(x)
        idx.append(idx[-1] + max(1, int(round(gap / p))))
    kt, ki = np.asarray(kept), np.asarray(idx, float)
    if ki.size < 2:
        return p, float(t[0]), 0.0
    period, t0 = (float(v) for v in np.polyfit(ki, kt, 1))
    res = kt - (t0 + period * ki)
    return period, t0, float(np.sqrt(np.mean(res**2)))


def _track_l2d(y: np.ndarray, sr: int, meter: int, lo: float, hi: float) -> np.ndarray | None:
    try:
        from learn2dance.realtime.beats.offline import track_offline
    except ImportError:
        return None
    try:
        res = track_offline(y, sr, meter=meter, min_bpm=lo, max_bpm=hi)
    except Exception as e:  # a tracker bug must not stop an import: fall back, but say so
        warnings.warn(f"learn2dance beat tracker failed ({type(e).__name__}: {e})", stacklevel=2)
        return None
    t = np.asarray(getattr(res, "beats", res), float).reshape(-1)
    return t if t.size >= 8 and np.all(np.diff(t) > 0) else None


def onset_envelope(y: np.ndarray, sr: int) -> np.ndarray:
    """librosa onset strength (M,) at hop :data:`ANALYSIS_HOP` of mono audio resampled to
    :data:`ANALYSIS_SR` (frame m is at ``m * hop / sr`` s)."""
    import librosa

    if sr != ANALYSIS_SR:
        y = librosa.resample(np.asarray(y, np.float32), orig_sr=sr, target_sr=ANALYSIS_SR)
    return librosa.onset.onset_strength(y=y, sr=ANALYSIS_SR, hop_length=ANALYSIS_HOP)


def track_beats(
    y: np.ndarray,
    sr: int,
    *,
    meter: int,
    prior_bpm: float,
    span_s: tuple[float, float] | None = None,
    tracker: str = "auto",
) -> BeatTrack:
    """Track beats in mono audio ``y`` (n,) at ``sr`` Hz, tempo near ``prior_bpm``.

    The tempo search is limited to ``TEMPO_SEARCH x prior_bpm``. ``tracker`` is
    ``"l2d"`` (:func:`learn2dance.realtime.beats.offline.track_offline`), ``"librosa"``
    (``librosa.beat.beat_track``, dynamic programming, tempo prior ``prior_bpm``) or
    ``"auto"`` (both; the one whose beats fit a steady tempo best, i.e. the smallest rms
    residual / period around :func:`fit_beat_line`, wins: the online-style l2d tracker
    can drift for a phrase, librosa's fixed-period DP can jitter). The period is fitted
    on the beats inside ``span_s`` (s).
    """
    import librosa

    if tracker not in ("auto", "l2d", "librosa"):
        raise ParameterError(f"tracker must be auto, l2d or librosa, got {tracker!r}")
    lo, hi = TEMPO_SEARCH[0] * prior_bpm, TEMPO_SEARCH[1] * prior_bpm
    env = onset_envelope(y, sr)
    fps = ANALYSIS_SR / ANALYSIS_HOP
    cands: dict[str, np.ndarray] = {}
    if tracker in ("auto", "l2d"):
        t_l2d = _track_l2d(y, sr, meter, lo, hi)
        if t_l2d is None and tracker == "l2d":
            raise ParameterError("the learn2dance offline beat tracker is unavailable or failed")
        if t_l2d is not None:
            cands["l2d"] = t_l2d
    if tracker in ("auto", "librosa"):
        # tempo restricted to the search window on the onset autocorrelation, then the DP
        # follows the beats with that period
        tempo = librosa.feature.tempo(
            onset_envelope=env,
            sr=ANALYSIS_SR,
            hop_length=ANALYSIS_HOP,
            start_bpm=prior_bpm,
            max_tempo=hi,
            aggregate=np.median,
        )
        bpm = float(np.clip(np.atleast_1d(tempo)[0], lo, hi))
        _, t_lr = librosa.beat.beat_track(
            onset_envelope=env,
            sr=ANALYSIS_SR,
            hop_length=ANALYSIS_HOP,
            bpm=bpm,
            units="time",
            trim=False,
        )
        cands["librosa"] = np.asarray(t_lr, float)
    fits = {}
    for name, times in cands.items():
        sel = times
        if span_s is not None:
            sel = times[(times >= span_s[0] - 0.5) & (times <= span_s[1] + 0.5)]
        if sel.size < 4:
            sel = times
        if sel.size < 2:
            continue
        period, _, res = fit_beat_line(sel)
        fits[name] = (res / period, period, res)
    if not fits:
        raise CorpusError("<audio>", "beats", "fewer than 2 beats tracked")
    # with several trackers, keep the one whose beats best fit a steady tempo
    method = min(fits, key=lambda k: fits[k][0])
    _, period, res = fits[method]
    times = cands[method]
    alt = {k: round(60.0 / v[1], 3) for k, v in fits.items()}
    return BeatTrack(times, period, 60.0 / period, method, env, fps, res, alt)


# ----------------------------------------------------------------------------- alignment


@dataclass
class AlignmentCheck:
    """Label tempo vs tracked tempo of one piece."""

    label_bpm: float
    tracked_bpm: float
    ratio: float  # tracked / label
    drift_beats: float  # labelled beats * |ratio - 1|: how far the labels drift by the end
    tol: float
    misaligned: bool
    reason: str


def check_alignment(
    label_bpm: float, tracked_bpm: float, n_beats: int, *, tol: float = DEFAULT_TEMPO_TOL
) -> AlignmentCheck:
    """Misaligned when ``|tracked / label - 1| > tol``.

    The tracker's tempo search is limited to around the label tempo
    (:data:`TEMPO_SEARCH`), so octave relations (x2, x1/2) cannot come out of it and are
    not accepted here: a waltz labelled at 82 BPM on music at 87 BPM drifts by 4 beats
    over 72 labelled beats, more than a bar.
    """
    if not (label_bpm > 0 and tracked_bpm > 0):
        raise ParameterError("tempos must be > 0 BPM")
    r = tracked_bpm / label_bpm
    drift = n_beats * abs(r - 1)
    bad = abs(r - 1) > tol
    reason = (
        f"labels imply {label_bpm:.1f} BPM, audio {tracked_bpm:.1f} BPM "
        f"(x{r:.3f}, tolerance {tol:.0%}; labels drift {drift:.1f} beats)"
    )
    return AlignmentCheck(label_bpm, tracked_bpm, r, drift, tol, bad, reason)


# ----------------------------------------------------------------------------- bar grid


def split_figure_bars(n_beats: int, meter: int) -> list[int]:
    """Beats per bar of one figure of ``n_beats`` beats in a ``meter``-beat bar.

    ``n_beats // meter`` full bars; a remainder ``r`` is its own bar if ``r >= meter / 2``,
    else it lengthens the last bar. ``split_figure_bars(6, 4) == [4, 2]``,
    ``split_figure_bars(5, 4) == [5]``, ``split_figure_bars(2, 4) == [2]``.
    """
    if n_beats < 1 or meter < 1:
        raise ParameterError(f"n_beats and meter must be >= 1, got {n_beats}, {meter}")
    full, r = divmod(n_beats, meter)
    bars = [meter] * full
    if r:
        if r * 2 >= meter or not bars:
            bars.append(r)
        else:
            bars[-1] += r
    return bars


def beat_grid(
    tracked: np.ndarray, period_s: float, start_s: float, n_beats: int
) -> tuple[np.ndarray, float]:
    """Times (n_beats + 1,) s of labelled beats 0..n_beats on the tracked beats.

    Beat 0 is the tracked beat nearest ``start_s`` (if none lies within half a period,
    ``start_s`` itself); beat k is the k-th tracked beat after it; past the last tracked
    beat the grid continues with ``period_s``. Returns the grid and the anchor shift
    (grid[0] - start_s).
    """
    t = np.asarray(tracked, float)
    if t.size and np.min(np.abs(t - start_s)) <= 0.5 * period_s:
        b0 = int(np.argmin(np.abs(t - start_s)))
        seq = t[b0 : b0 + n_beats + 1]
    else:
        after = t[t > start_s + 0.5 * period_s]
        seq = np.concatenate([[start_s], after[:n_beats]])
    if seq.size < n_beats + 1:
        extra = seq[-1] + period_s * np.arange(1, n_beats + 2 - seq.size)
        seq = np.concatenate([seq, extra])
    return seq, float(seq[0] - start_s)


def uniform_grid(start_s: float, end_s: float, n_beats: int) -> np.ndarray:
    """Evenly spaced labelled beats (n_beats + 1,) s from the labels alone (no audio)."""
    return np.linspace(start_s, end_s, n_beats + 1)


@dataclass
class BarLayout:
    """Bars of one piece on a beat grid."""

    bar_times: np.ndarray  # (T+1,) s
    figures: list[tuple[str, int]]  # (label, n_bars)
    beats: np.ndarray  # (B, 2): time s, position in bar (1 = downbeat)
    figure_beats: list[int]  # labelled start beat of each figure (cumulative durations)
    irregular: list[int] = field(default_factory=list)  # figure indices not a multiple of meter


def layout_bars(
    grid: np.ndarray, movements: list[str], durations: list[int], meter: int
) -> BarLayout:
    """Lay labelled figures (durations in beats) on a beat grid (sum(durations) + 1,) s."""
    nb = int(sum(durations))
    g = np.asarray(grid, float)
    if g.shape != (nb + 1,):
        raise ParameterError(f"grid must have sum(durations) + 1 = {nb + 1} times, got {g.shape}")
    bar_beats = [0]
    figures, starts, irregular = [], [], []
    beat = 0
    for i, (lab, d) in enumerate(zip(movements, durations, strict=True)):
        starts.append(beat)
        parts = split_figure_bars(int(d), meter)
        if d % meter:
            irregular.append(i)
        for p in parts:
            beat += p
            bar_beats.append(beat)
        figures.append((lab, len(parts)))
    bar_idx = np.asarray(bar_beats)
    pos = np.empty(nb, int)
    for b in range(len(bar_beats) - 1):
        pos[bar_idx[b] : bar_idx[b + 1]] = np.arange(1, bar_idx[b + 1] - bar_idx[b] + 1)
    beats = np.stack([g[:nb], pos], axis=1)
    return BarLayout(g[bar_idx], figures, beats, starts, irregular)


def bass_envelope(y: np.ndarray, sr: int) -> np.ndarray:
    """Onset strength (M,) of the bass (mel bands below 200 Hz) at hop :data:`ANALYSIS_HOP`
    of mono audio resampled to :data:`ANALYSIS_SR`."""
    import librosa

    if sr != ANALYSIS_SR:
        y = librosa.resample(np.asarray(y, np.float32), orig_sr=sr, target_sr=ANALYSIS_SR)
    return librosa.onset.onset_strength(
        y=y, sr=ANALYSIS_SR, hop_length=ANALYSIS_HOP, fmax=200, n_mels=24
    )


def downbeat_phase(
    beats: np.ndarray, env: np.ndarray, fps: float, meter: int, *, min_contrast: float = 1.25
) -> int:
    """Shift (beats, in ``-meter//2 .. meter//2``) that puts bar starts on the accented beat.

    Parameters
    ----------
    beats : (B, 2) beat time (s) and position in bar (1 = bar start), as from
        :func:`layout_bars`
    env : (M,) onset strength (e.g. :func:`bass_envelope`) at ``fps`` frames per second
    meter : beats per bar
    min_contrast : the best position must be this many times stronger than position 1

    The strength of a position is the mean over its beats of the envelope maximum within
    +-35 ms. Returns 0 when position 1 is already the strongest or the contrast is
    below ``min_contrast``; else ``best - 1`` wrapped to the nearest shift (a bar grid
    whose bass downbeat falls on its beat 2 gets +1: the bars start one beat later).
    """
    b = np.asarray(beats, float)
    fr = np.round(b[:, 0] * fps).astype(int)
    w = max(1, int(round(0.035 * fps)))
    v = np.array([env[max(f - w, 0) : f + w + 1].max() if 0 <= f < env.size else 0.0 for f in fr])
    pos = b[:, 1].astype(int)
    strength = np.array(
        [v[pos == k].mean() if np.any(pos == k) else 0.0 for k in range(1, meter + 1)]
    )
    best = int(np.argmax(strength)) + 1
    if best == 1 or strength[best - 1] < min_contrast * strength[0]:
        return 0
    shift = best - 1
    return shift - meter if shift > meter // 2 else shift


# ----------------------------------------------------------------------------- motion


def read_skeleton_file(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(points (T, 23, 3) relative to center, center (T, 3))`` of a ``.skeletons.json.gz``."""
    p = Path(path)
    try:
        with gzip.open(p, "rt", encoding="utf-8") as f:
            d = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        raise CorpusError(p, None, f"unreadable skeleton file ({e})") from e
    for k in ("skeletons", "center"):
        if k not in d:
            raise CorpusError(p, k, "missing")
    pts = np.asarray(d["skeletons"], float)
    ctr = np.asarray(d["center"], float)
    if pts.ndim != 3 or pts.shape[1:] != (23, 3):
        raise CorpusError(p, "skeletons", f"must be (T, 23, 3), got {pts.shape}")
    if ctr.shape != (pts.shape[0], 3):
        raise CorpusError(p, "center", f"must be ({pts.shape[0]}, 3), got {ctr.shape}")
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(ctr))):
        raise CorpusError(p, "skeletons", "contains NaN or inf")
    return pts, ctr


def warp_times(grid: np.ndarray, fps: float, n_source: int) -> tuple[np.ndarray, np.ndarray]:
    """Output frame times and the source frame index of each.

    Parameters
    ----------
    grid : (B + 1,) audio times (s) of labelled beats 0..B
    fps : output frame rate (frames per second)
    n_source : number of beat-normalised source frames (``fpb = n_source / B``)

    Returns
    -------
    times : (F,) s, ``grid[0] + m / fps`` for all m with time < grid[-1]
    src : (F,) fractional source frame indices, ``beat(t) * fpb`` clipped to
          [0, n_source - 1]; ``beat(t)`` interpolates the grid linearly
    """
    g = np.asarray(grid, float)
    nb = g.size - 1
    fpb = n_source / nb
    n_out = int(math.ceil((g[-1] - g[0]) * fps - 1e-9))
    times = g[0] + np.arange(n_out) / fps
    beat = np.interp(times, g, np.arange(nb + 1, dtype=float))
    return times, np.clip(beat * fpb, 0, n_source - 1)


def warp_motion(
    points: np.ndarray, center: np.ndarray, grid: np.ndarray, fps: float, skeleton: Any
) -> dict[str, np.ndarray]:
    """Time-warp beat-normalised motion onto a beat grid at ``fps``.

    Parameters
    ----------
    points : (N, 23, 3) cm, relative to ``center``; center : (N, 3) cm, world
    grid : (B + 1,) s, times of labelled beats; fps : output frames per second
    skeleton : the :class:`~learn2dance.realtime.motion.kinematics.Skeleton` from
        :func:`~learn2dance.offline.corpus.ballroom_skeleton.build_skeleton`

    Returns a dict with ``times`` (F,), ``src`` (F,), ``positions`` (F, 28, 3) world cm,
    ``root_pos`` (F, 3), ``angles`` (F, 28, 3) degrees, and ``source_angles`` /
    ``source_root`` / ``source_positions`` at the N source frames.
    """
    from learn2dance.offline.corpus import ballroom_skeleton as bsk

    pos_src = bsk.expand_points(np.asarray(points) + np.asarray(center)[:, None, :])
    glob = bsk.global_rotations(skeleton, pos_src)
    loc = bsk.local_rotations(skeleton, glob)
    root_src = pos_src[:, 0] - skeleton.offsets[0]
    times, src = warp_times(grid, fps, pos_src.shape[0])
    i0 = np.minimum(np.floor(src).astype(int), pos_src.shape[0] - 1)
    i1 = np.minimum(i0 + 1, pos_src.shape[0] - 1)
    f = (src - i0)[:, None, None]
    positions = (1 - f) * pos_src[i0] + f * pos_src[i1]
    root = (1 - f[:, 0]) * root_src[i0] + f[:, 0] * root_src[i1]
    angles = bsk.matrices_to_angles(skeleton, bsk.slerp_rotations(loc, src))
    return {
        "times": times,
        "src": src,
        "positions": positions,
        "root_pos": root,
        "angles": angles,
        "source_positions": pos_src,
        "source_root": root_src,
        "source_angles": bsk.matrices_to_angles(skeleton, loc),
    }


# ----------------------------------------------------------------------------- diagnostics


def onset_peaks(env: np.ndarray, fps: float) -> np.ndarray:
    """Times (s) of onset-strength peaks (``librosa.onset.onset_detect`` peak picking)."""
    import librosa

    fr = librosa.onset.onset_detect(onset_envelope=env, sr=ANALYSIS_SR, hop_length=ANALYSIS_HOP)
    return np.asarray(fr, float) / fps


def median_distance(times: np.ndarray, ref: np.ndarray) -> float:
    """Median over ``times`` of the distance (s) to the nearest time in ``ref``."""
    ref = np.sort(np.asarray(ref, float))
    t = np.asarray(times, float)
    if ref.size == 0 or t.size == 0:
        return float("nan")
    j = np.clip(np.searchsorted(ref, t), 1, max(ref.size - 1, 1))
    d = np.minimum(np.abs(t - ref[j - 1]), np.abs(t - ref[np.minimum(j, ref.size - 1)]))
    return float(np.median(d))


# ----------------------------------------------------------------------------- import


@dataclass
class PieceReport:
    """What happened to one dance during an import."""

    piece_id: str
    imported: bool
    reason: str = ""
    flags: list[str] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)


def _skeleton_path(src: Path, d: Dance) -> Path:
    return src / "skeletons" / f"{d.name}.skeletons.json.gz"


def _music_path(src: Path, d: Dance) -> Path:
    return src / "music" / d.dance_type / f"{d.dance_id}.mp3"


@dataclass
class _ImportSettings:
    """The options of :func:`import_ballroom` that act on every piece."""

    keep_misaligned: bool
    require_audio: bool
    fps: float
    tol: float
    tracker: str
    skeleton: str
    downbeat: str


@dataclass
class _StagedPiece:
    """A piece that pass 1 of :func:`import_ballroom` accepted: its music (None without),
    duration and native sample rate, tracked (or label) beat grid, bar layout, the
    figures and bars kept, flags, and the skeleton points (None without motion)."""

    dance: Dance
    rep: PieceReport
    mp: Path | None
    duration: float | None
    sr: int | None
    grid: np.ndarray
    lay: BarLayout
    figures: list[tuple[str, int]]
    n_bars: int
    flags: list[str]
    pts: np.ndarray | None
    ctr: np.ndarray | None
    skel_name: str | None = None


@dataclass
class _MusicBeats:
    """What pass 1 takes from a piece's music: its duration (s) and native sample rate,
    the beat grid of the labelled beats and the onset peaks (s)."""

    duration: float
    sr_native: int
    grid: np.ndarray
    peaks: np.ndarray


def _check_import_options(fps: float, downbeat: str, skeleton: str) -> None:
    """The options of :func:`import_ballroom` that have a fixed range."""
    if fps <= 0:
        raise ParameterError(f"fps must be > 0, got {fps}")
    if downbeat not in ("label", "bass"):
        raise ParameterError(f"downbeat must be 'label' or 'bass', got {downbeat!r}")
    if skeleton not in ("piece", "shared"):
        raise ParameterError(f"skeleton must be 'piece' or 'shared', got {skeleton!r}")


def import_ballroom(
    src: str | Path,
    out: str | Path,
    dance: str,
    *,
    ids: list[int] | None = None,
    keep_misaligned: bool = False,
    require_audio: bool = False,
    fps: float = 30.0,
    tol: float = DEFAULT_TEMPO_TOL,
    tracker: str = "auto",
    skeleton: str = "piece",
    downbeat: str = "label",
    ground: bool = True,
    progress: Any = None,
) -> dict[str, Any]:
    """Import the dances of type ``dance`` from ``src`` into the corpus directory ``out``.

    Parameters
    ----------
    src : the ballroom directory (``choreography/``, ``music/``, ``skeletons/``)
    out : output corpus directory (created; existing pieces of the same ids overwritten)
    dance : ``"W"``, ``"C"``, ``"R"`` or ``"T"``
    ids : dance ids to import (default: all in the choreography file)
    keep_misaligned : import misaligned pieces too (flag ``misaligned``)
    require_audio : leave out pieces without music (default: import them, flag ``no_audio``)
    fps : output motion frame rate (frames per second)
    tol : relative tempo tolerance of the misalignment check
    tracker : beat tracker, see :func:`track_beats`
    skeleton : ``"piece"``: one skeleton per piece (``ballroom_<id>``, bone lengths =
        that piece's medians; the dancers differ in size, so FK is closer), ``"shared"``:
        one skeleton ``ballroom_<dance>`` for the corpus. Both have the same joints and
        the joint angles are the same either way (rotations depend on bone directions only).
    downbeat : ``"label"``: the first figure starts at the tracked beat nearest
        ``start_pos`` (the labels' own phase); ``"bass"``: then shift the whole labelled
        sequence by -1..+1 beats (W) / -2..+2 (4/4) so that bar starts fall on the beat
        position with the strongest bass onsets (:func:`downbeat_phase`; flag
        ``downbeat_shifted``). DATA.md found pieces with ``start_pos = 0`` whose labelled
        bar starts are one beat off the bass downbeat.
    ground : the skeletons are pinned at the pelvis (no root height): ground the dancer on
        the floor and lock planted feet (:func:`~learn2dance.realtime.motion.grounding.ground_motion`,
        at the output fps); ``positions`` move with the root. False keeps the data's root.
    progress : optional callable ``progress(str)`` for one line per piece

    Returns the import report (also written to ``out/import_report.json``): per dance
    whether it was imported, why not, its flags, tempos, bar-to-onset distances and FK
    error. Raises :class:`CorpusError` if nothing could be imported.
    """
    say = progress or (lambda _s: None)
    _check_import_options(fps, downbeat, skeleton)
    src, out = Path(src), Path(out)
    opts = _ImportSettings(keep_misaligned, require_audio, fps, tol, tracker, skeleton, downbeat)
    meter = METERS[dance]
    dances = _select_dances(src, dance, ids)
    reports, staged = _stage_pieces(src, dances, meter, opts, say)
    if not staged:
        raise CorpusError(
            src,
            "pieces",
            f"no {dance} piece could be imported (nothing was written; each piece's reason "
            "is in the progress lines)",
        )
    skeletons = _build_skeletons(staged, dance, skeleton)
    _write_pieces(out, staged, skeletons, dance, fps, ground)
    report = {
        "dance": dance,
        "meter": meter,
        "source": str(src),
        "fps": fps,
        "tempo_tolerance": tol,
        "skeleton": skeleton,
        "grounded": bool(ground),
        **_piece_summary(reports),
    }
    (out / "import_report.json").write_text(json.dumps(report, indent=1) + "\n", encoding="utf-8")
    return report


def _write_pieces(
    out: Path,
    staged: list[_StagedPiece],
    skeletons: dict[str, Any],
    dance: str,
    fps: float,
    ground: bool,
) -> None:
    """Pass 2: the motion of every staged piece, its files and ``corpus.json``."""
    from learn2dance.offline.corpus.format import write_corpus_json

    out.mkdir(parents=True, exist_ok=True)
    ids_out = []
    for s in staged:
        _write_staged_piece(out, s, skeletons, fps, METERS[dance], ground)
        s.rep.imported = True
        s.rep.flags = s.flags
        ids_out.append(s.dance.piece_id)
    write_corpus_json(out, f"ballroom-{DANCE_NAMES[dance]}", ids_out, skeletons)


def _stage_pieces(
    src: Path, dances: list[Dance], meter: int, opts: _ImportSettings, say: Any
) -> tuple[list[PieceReport], list[_StagedPiece]]:
    """Pass 1 of the import: audio, beats, alignment, bars and skeleton of each dance; a
    report for every dance, a staged piece for each one that can be imported."""
    reports: list[PieceReport] = []
    staged: list[_StagedPiece] = []
    for k, d in enumerate(dances):
        rep = PieceReport(d.piece_id, False)
        reports.append(rep)
        head = f"[{k + 1}/{len(dances)}] {d.piece_id}:"
        s = _stage_piece(src, d, rep, meter, opts)
        if s is None:
            say(f"{head} left out: {rep.reason}")
            continue
        staged.append(s)
        say(_staged_line(head, s))
    return reports, staged


def _piece_summary(reports: list[PieceReport]) -> dict[str, Any]:
    """The import report's ``imported``, ``left_out`` and ``pieces`` entries."""
    return {
        "imported": [r.piece_id for r in reports if r.imported],
        "left_out": {r.piece_id: r.reason for r in reports if not r.imported},
        "pieces": {
            r.piece_id: {"imported": r.imported, "reason": r.reason, "flags": r.flags, **r.info}
            for r in reports
        },
    }


def _select_dances(src: Path, dance: str, ids: list[int] | None) -> list[Dance]:
    """The dances of type ``dance`` (only ``ids`` if given; unknown ids raise), by id."""
    dances = read_choreography(src, dance)
    if ids is not None:
        known = {d.dance_id for d in dances}
        missing = sorted(set(ids) - known)
        if missing:
            raise CorpusError(
                src / "choreography" / f"{dance}.json",
                "dance_id",
                f"ids {missing} not found; known: {sorted(known)}",
            )
        dances = [d for d in dances if d.dance_id in set(ids)]
    dances.sort(key=lambda d: d.dance_id)
    return dances


def _stage_piece(
    src: Path, d: Dance, rep: PieceReport, meter: int, opts: _ImportSettings
) -> _StagedPiece | None:
    """Pass 1 for one dance: lay its labelled figures on the beats tracked in its music
    (or, without music, on its labels' start..end) and read its skeleton; None (with
    ``rep.reason``) if it is left out. Fills ``rep.info``."""
    from learn2dance.realtime.audio.files import load_audio

    mp, sp = _music_path(src, d), _skeleton_path(src, d)
    has_a, has_m = mp.is_file(), sp.is_file()
    info: dict[str, Any] = {
        "label_bpm": round(d.label_bpm, 3),
        "labelled_beats": d.n_beats,
        "figures": len(d.movements),
        "has_music": has_a,
        "has_skeleton": has_m,
    }
    rep.info = info
    if not has_a and not has_m:
        rep.reason = "no music and no skeleton (labels only)"
        return None
    if not has_a and opts.require_audio:
        rep.reason = "no music (--require-audio)"
        return None
    flags: list[str] = []
    duration = sr_native = None
    if has_a:
        y, sr = load_audio(mp, sr=ANALYSIS_SR)
        music = _music_beats(d, y, sr, mp, meter, opts, rep, flags)
        if music is None:
            return None
        duration, sr_native, grid, peaks = music.duration, music.sr_native, music.grid, music.peaks
    else:
        flags += ["no_audio", "bars_from_labels"]
        grid = uniform_grid(d.start_s, d.end_s, d.n_beats)
        peaks = None
    lay = layout_bars(grid, d.movements, d.durations, meter)
    figures = lay.figures
    if duration is not None and lay.bar_times[-1] > duration + 0.05:
        figures = _figures_within(figures, lay.bar_times, duration)
        flags.append("truncated_at_audio_end")
    n_bars = sum(nb for _, nb in figures)
    if lay.irregular:
        flags.append("irregular_bars")
    if peaks is not None:
        info.update(_bar_onset_distances(lay.bar_times, n_bars, grid, peaks))
    pts = ctr = None
    if has_m:
        pts, ctr = read_skeleton_file(sp)
        info["source_frames"] = int(pts.shape[0])
        info["frames_per_beat"] = round(pts.shape[0] / d.n_beats, 4)
    else:
        flags.append("no_motion")
    mp_kept = mp if has_a else None
    return _StagedPiece(
        d, rep, mp_kept, duration, sr_native, grid, lay, figures, n_bars, flags, pts, ctr
    )


def _music_beats(
    d: Dance,
    y: np.ndarray,
    sr: int,
    mp: Path,
    meter: int,
    opts: _ImportSettings,
    rep: PieceReport,
    flags: list[str],
) -> _MusicBeats | None:
    """Track the beats in a dance's music ``y`` (decoded from ``mp`` at ``sr``), check
    them against the labels' tempo and anchor the labelled beats on them (shifted to the
    bass downbeat with ``opts.downbeat == "bass"``); None (with ``rep.reason``) if the
    piece is misaligned and misaligned pieces are left out. Adds to ``rep.info`` and
    ``flags``."""
    info = rep.info
    duration = y.size / sr
    sr_native = _probe_music(mp, sr, duration, flags, info)
    info["audio_decoded_s"] = round(duration, 3)
    bt = track_beats(
        y,
        sr,
        meter=meter,
        prior_bpm=d.label_bpm,
        span_s=(d.start_s, d.end_s),
        tracker=opts.tracker,
    )
    chk = check_alignment(d.label_bpm, bt.tempo_bpm, d.n_beats, tol=opts.tol)
    info.update(
        tracker=bt.method,
        tracker_residual_ms=round(1000 * bt.residual_s, 1),
        tempo_by_tracker=bt.tempo_by_tracker,
        tracked_bpm=round(bt.tempo_bpm, 3),
        tempo_ratio=round(chk.ratio, 4),
        drift_beats=round(chk.drift_beats, 2),
    )
    tempos = list(bt.tempo_by_tracker.values())
    if bt.residual_s > 0.1 * bt.period_s or max(tempos) > 1.03 * min(tempos):
        # the beats do not fit one steady tempo, or the trackers disagree
        flags.append("beat_tracking_uncertain")
    if chk.misaligned:
        if not opts.keep_misaligned:
            rep.reason = f"misaligned: {chk.reason}"
            return None
        flags.append("misaligned")
    grid, shift = beat_grid(bt.times, bt.period_s, d.start_s, d.n_beats)
    if opts.downbeat == "bass":
        grid, shift = _bass_downbeat_grid(d, y, sr, bt, grid, shift, meter, flags, info)
    info["anchor_shift_s"] = round(shift, 4)
    info["end_error_s"] = round(float(grid[-1] - d.end_s), 4)
    # how far the tracked beats are from evenly spaced labelled beats (start..end)
    dev = grid - uniform_grid(d.start_s, d.end_s, d.n_beats)
    info["label_grid_median_dev_ms"] = round(1000 * float(np.median(np.abs(dev))), 1)
    peaks = onset_peaks(bt.onset_env, bt.onset_fps)
    return _MusicBeats(duration, sr_native, grid, peaks)


def _probe_music(mp: Path, sr: int, duration: float, flags: list[str], info: dict[str, Any]) -> int:
    """The music file's native sample rate (``sr`` if its header cannot be read); flags
    ``audio_transcoded_flac`` when the header's length is not the decoded ``duration``."""
    try:
        import soundfile as sf

        hdr = sf.info(str(mp))
        sr_native = int(hdr.samplerate)
        header_s = hdr.frames / hdr.samplerate
    except Exception:
        sr_native, header_s = sr, duration
    if abs(header_s - duration) > 0.25:
        # VBR mp3 whose header length is not the decoded length: the corpus
        # gets a FLAC of the decoded audio so that every reader agrees
        flags.append("audio_transcoded_flac")
        info["mp3_header_s"] = round(header_s, 3)
    return sr_native


def _bass_downbeat_grid(
    d: Dance,
    y: np.ndarray,
    sr: int,
    bt: BeatTrack,
    grid: np.ndarray,
    shift: float,
    meter: int,
    flags: list[str],
    info: dict[str, Any],
) -> tuple[np.ndarray, float]:
    """The beat grid (and anchor shift, s) with the labelled sequence shifted by whole
    beats so that bar starts fall on the strongest bass onsets (:func:`downbeat_phase`)."""
    lay0 = layout_bars(grid, d.movements, d.durations, meter)
    ph = downbeat_phase(lay0.beats, bass_envelope(y, sr), bt.onset_fps, meter)
    if ph and d.start_s + ph * bt.period_s < 0:
        ph += meter
    if ph:
        start = d.start_s + ph * bt.period_s
        grid, shift = beat_grid(bt.times, bt.period_s, start, d.n_beats)
        shift += ph * bt.period_s
        flags.append("downbeat_shifted")
    info["downbeat_shift_beats"] = int(ph)
    return grid, shift


def _figures_within(
    figures: list[tuple[str, int]], bar_times: np.ndarray, duration: float
) -> list[tuple[str, int]]:
    """The leading figures that end within the audio (``duration`` s, 0.05 s slack)."""
    keep_bars = int(np.searchsorted(bar_times, duration + 0.05, side="right")) - 1
    cum, figs = 0, []
    for lab, nb in figures:
        if cum + nb > keep_bars:
            break
        figs.append((lab, nb))
        cum += nb
    return figs


def _bar_onset_distances(
    bar_times: np.ndarray, n_bars: int, grid: np.ndarray, peaks: np.ndarray
) -> dict[str, float]:
    """Median distance (ms) from the bar starts to the onset peaks, and the same for
    points half a beat after them (the control)."""
    half_beat = 0.5 * float(np.median(np.diff(grid)))
    return {
        "bar_onset_median_ms": round(1000 * median_distance(bar_times[: n_bars + 1], peaks), 2),
        "bar_onset_median_ms_halfbeat_control": round(
            1000 * median_distance(bar_times[:n_bars] + half_beat, peaks), 2
        ),
    }


def _staged_line(head: str, s: _StagedPiece) -> str:
    """The progress line of a piece pass 1 accepted."""
    d, info, has_a = s.dance, s.rep.info, s.mp is not None
    return (
        f"{head} "
        + (
            f"labels {d.label_bpm:.1f} BPM, audio {info['tracked_bpm']:.1f} BPM "
            f"(x{info['tempo_ratio']:.3f}), "
            if has_a
            else "no music, bars from the labels, "
        )
        + f"{s.n_bars} bars, {len(s.figures)} figures"
        + (f", bar-onset median {info['bar_onset_median_ms']:.0f} ms" if has_a else "")
        + (f" [{', '.join(s.flags)}]" if s.flags else "")
    )


def _build_skeletons(staged: list[_StagedPiece], dance: str, skeleton: str) -> dict[str, Any]:
    """The corpus skeletons: one per piece with motion, or one shared by all imported
    motion (``skeleton == "shared"``); sets each staged piece's ``skel_name``."""
    from learn2dance.offline.corpus import ballroom_skeleton as bsk

    with_motion = [s for s in staged if s.pts is not None]
    skeletons: dict[str, Any] = {}
    if with_motion and skeleton == "shared":
        skeletons[f"ballroom_{dance}"] = bsk.build_skeleton(
            [bsk.expand_points(s.pts + s.ctr[:, None]) for s in with_motion]
        )
    for s in with_motion:
        if skeleton == "shared":
            s.skel_name = f"ballroom_{dance}"
        else:
            s.skel_name = f"ballroom_{s.dance.piece_id}"
            skeletons[s.skel_name] = bsk.build_skeleton([bsk.expand_points(s.pts + s.ctr[:, None])])
    return skeletons


def _staged_motion(s: _StagedPiece, sk: Any, fps: float, ground: bool = True) -> Any:
    """The piece's skeleton points time-warped onto its beat grid at ``fps`` (frames up
    to its last kept bar), as corpus motion, grounded (``ground``); adds the FK errors to
    ``s.rep.info``."""
    from learn2dance.offline.corpus import ballroom_skeleton as bsk
    from learn2dance.offline.corpus.format import Motion

    w = warp_motion(s.pts, s.ctr, s.grid, fps, sk)
    err_src = bsk.fk_error(sk, w["source_root"], w["source_angles"], w["source_positions"])
    err_out = bsk.fk_error(sk, w["root_pos"], w["angles"], w["positions"])
    s.rep.info["fk_error_cm_source"] = {k: round(v, 3) for k, v in err_src.items()}
    s.rep.info["fk_error_cm_output"] = {k: round(v, 3) for k, v in err_out.items()}
    t_end = s.lay.bar_times[s.n_bars]
    keep = w["times"] < t_end
    if ground:
        from learn2dance.realtime.motion.grounding import ground_motion

        root, ang = ground_motion(sk, w["root_pos"], w["angles"], fps)
        w["positions"] = w["positions"] + (root - w["root_pos"])[:, None, :]
        w["root_pos"], w["angles"] = root, ang
    return Motion(
        skeleton=sk,
        fps=float(fps),
        start_s=float(w["times"][0]),
        root_pos=w["root_pos"][keep],
        angles=w["angles"][keep],
        positions=w["positions"][keep],
    )


def _copy_music(s: _StagedPiece, pdir: Path) -> str | None:
    """Copy the piece's music into ``pdir`` (as FLAC of the decoded audio when flagged
    ``audio_transcoded_flac``); returns its file name (None without music)."""
    if s.mp is None:
        return None
    import shutil

    if "audio_transcoded_flac" in s.flags:
        import soundfile as sf

        from learn2dance.realtime.audio.files import load_audio

        y_full, sr_full = load_audio(s.mp, sr=None, mono=False)
        audio_name = "audio.flac"
        sf.write(str(pdir / audio_name), y_full, sr_full, format="FLAC")
    else:
        audio_name = "audio.mp3"
        shutil.copyfile(s.mp, pdir / audio_name)
    return audio_name


def _write_staged_piece(
    out: Path, s: _StagedPiece, skeletons: dict[str, Any], fps: float, meter: int, ground: bool
) -> None:
    """Pass 2 for one piece: its motion, music and ``piece.json`` under ``out``."""
    from learn2dance.offline.corpus.format import write_piece

    d, rep, lay = s.dance, s.rep, s.lay
    motion = None
    if s.pts is not None:
        motion = _staged_motion(s, skeletons[s.skel_name], fps, ground)
    pdir = out / "pieces" / d.piece_id
    pdir.mkdir(parents=True, exist_ok=True)
    audio_name = _copy_music(s, pdir)
    nb = s.n_bars
    beats = lay.beats[lay.beats[:, 0] < lay.bar_times[nb] - 1e-9]
    write_piece(
        out,
        d.piece_id,
        meter=meter,
        bar_times=lay.bar_times[: nb + 1],
        figures=s.figures,
        audio_file=audio_name,
        sample_rate=s.sr,
        duration_s=s.duration,
        beats=beats,
        motion=motion,
        skeleton_name=s.skel_name if motion is not None else None,
        flags=s.flags,
        source={
            "dataset": "ballroom (ChoreoNet labels, Tang et al. 2018 skeletons)",
            "name": d.name,
            "dance_type": d.dance_type,
            "dance_id": d.dance_id,
            "start_s": d.start_s,
            "end_s": d.end_s,
            "durations_beats": d.durations,
            "figure_start_beats": lay.figure_beats,
            **rep.info,
        },
    )
