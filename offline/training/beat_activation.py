"""Train the learned beat activation of the live tracker (``realtime.beat_activation``).

Training material, each frame labelled beat (within one frame of a beat) or not:

- **ballroom** (``DATA/ballroom``): the labels' beat grid is uniform and about 1 % off
  in tempo, so it is not used frame by frame. Where our offline tracker
  (``track_offline``, hand-made activation, meter and tempo free) finds the grid's tempo
  (median beat period within 6 %), its beats are the labels; elsewhere the grid, moved
  and stretched to fit the tracked beats best, labels the stretches where the two agree
  within 70 ms, and the rest of the piece is not used;
- **music_cc** (``DATA/music_cc``, unlabelled): the offline tracker's beats;
- **synthetic tracks** (``realtime.beats_synth``, exact beats): meters 2-4, 70-170 BPM,
  half of them syncopated (loud off-beat hi-hats and off-beat kicks), seeds 100 + i,
  never the evaluation tracks' seed 0.

``--hold-out-fold K`` leaves out ballroom fold K (pieces alternate between folds in name
order within each dance) so ``tests/benchmarks/eval_beats.py --activation-folds DIR``
scores every ballroom piece with a model that never saw it.

Model: one tanh hidden layer (scikit-learn ``MLPClassifier``, adam, early stopping, seeded);
the weights are written as ``.npz`` (no pickles) with the calibration
``calib_k`` / ``calib_b`` (see ``realtime.beat_activation``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

from learn2dance.realtime.beats.activation import SCHEMA_VERSION, LearnedActivation, features

#: calibration of the output logit (chosen with the first, 16-unit model; see docs/beats.md)
CALIB_K, CALIB_B = 0.8, -1.0
DANCES = ("W", "C", "R")
REPO = Path(__file__).resolve().parents[2]


def frame_stream(y: np.ndarray, sr: int):
    """Per-frame (48-band flux, peak level, frame has sound) of a file, as the live
    tracker computes them; returns (diff (T, 48), level (T,), sound (T,) bool, fps)."""
    from learn2dance.realtime.beats.offline import file_frames

    ff = file_frames(y, sr, bands=True)
    return ff.bands, ff.level, ff.sound, ff.frontend.fps


def beat_frames(times: np.ndarray, fps: float) -> np.ndarray:
    """Frame index of each beat time (inverse of ``OnsetFrontend.frame_time``)."""
    from learn2dance.realtime.beats.frontend import ONSET_DELAY_FRAMES

    return np.rint(np.asarray(times) * fps - 1.0 + ONSET_DELAY_FRAMES).astype(int)


def labels_from_beats(times: np.ndarray, fps: float, T: int) -> np.ndarray:
    """1 within one frame of a beat, 0 elsewhere between the first and last beat
    (0.5 s margin), -1 (unused) outside."""
    lab = np.full(T, -1, np.int8)
    bf = beat_frames(times, fps)
    bf = bf[(bf >= 0) & (bf < T)]
    if bf.size < 2:
        return lab
    m = int(round(0.5 * fps))
    lab[max(0, bf[0] - m) : min(T, bf[-1] + m + 1)] = 0
    for d in (-1, 0, 1):
        i = bf + d
        lab[i[(i >= 0) & (i < T)]] = 1
    return lab


def _nearest(beats: np.ndarray, g: np.ndarray) -> np.ndarray:
    j = np.clip(np.searchsorted(beats, g), 1, beats.size - 1)
    return np.where(np.abs(beats[j - 1] - g) < np.abs(beats[j] - g), beats[j - 1], beats[j])


def fit_grid(grid: np.ndarray, beats: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Move and stretch an approximate uniform beat grid onto tracked beats: returns the
    fitted grid, per grid beat the tracked beat within 70 ms of it (NaN where none) and
    the offset (s) the search moved the grid by."""
    r0 = grid - grid[0]
    best = (-1, 0.0, 1.0)
    for sc in np.linspace(0.97, 1.03, 61):
        for o in np.arange(-0.8, 0.8, 0.01):
            g = grid[0] + o + sc * r0
            n = int((np.abs(_nearest(beats, g) - g) < 0.05).sum())
            if n > best[0]:
                best = (n, o, sc)
    g = grid[0] + best[1] + best[2] * r0
    for tol in (0.07, 0.05):
        k = _nearest(beats, g)
        ok = np.abs(k - g) < tol
        if ok.sum() < 10:
            break
        A = np.vstack([np.ones(ok.sum()), grid[ok]]).T
        co = np.linalg.lstsq(A, k[ok], rcond=None)[0]
        g = co[0] + co[1] * grid
    k = _nearest(beats, g)
    return g, np.where(np.abs(k - g) < 0.07, k, np.nan), float(best[1])


def grid_labels(grid: np.ndarray, beats: np.ndarray, fps: float, T: int) -> np.ndarray:
    """Labels from an approximate uniform beat grid and tracked beats (see module doc)."""
    lab = np.full(T, -1, np.int8)
    if beats.size < 3 or grid.size < 3:
        return lab
    if abs(np.median(np.diff(grid)) / np.median(np.diff(beats)) - 1.0) < 0.06:
        return labels_from_beats(beats, fps, T)
    _, kept, _ = fit_grid(grid, beats)
    for a, b in zip(kept[:-1], kept[1:], strict=True):
        if np.isnan(a) or np.isnan(b):
            continue
        fa, fb = beat_frames(np.array([a, b]), fps)
        lab[max(fa - 1, 0) : min(fb + 2, T)] = 0
        for f in (fa, fb):
            lab[max(f - 1, 0) : min(f + 2, T)] = 1
    return lab


def ballroom_grid(entry: dict) -> np.ndarray:
    """The labels' uniform beat grid (s): sum(durations) beats from start_pos to end_pos."""
    s, e = entry["start_pos"] / 25.0, entry["end_pos"] / 25.0
    n = int(sum(entry["durations"]))
    return s + (e - s) / n * np.arange(n)


def ballroom_items(data: Path) -> list[tuple[str, Path, dict]]:
    """(name "W_4", mp3 path, choreography entry) of every ballroom piece with music."""
    import json

    out = []
    for dt in DANCES:
        p = data / "ballroom" / "choreography" / f"{dt}.json"
        if not p.is_file():
            continue
        for entry in json.loads(p.read_text()):
            mp3 = data / "ballroom" / "music" / dt / f"{entry['dance_id']}.mp3"
            if mp3.is_file():
                out.append((f"{dt}_{entry['dance_id']}", mp3, entry))
    return out


def fold_of(names: list[str]) -> dict[str, int]:
    """Two folds: pieces alternate in name order within each dance (W_4, W_6, ... -> 0, 1, ...)."""
    out: dict[str, int] = {}
    for dt in DANCES:
        ns = sorted((n for n in names if n.split("_")[0] == dt), key=lambda n: int(n.split("_")[1]))
        for i, n in enumerate(ns):
            out[n] = i % 2
    return out


def synth_items(n: int, seed: int = 12345):
    """``n`` synthetic tracks for training (seeds 100 + i; never the evaluation seed 0)."""
    from learn2dance.realtime.beats.synthetic import synth_track

    rng = np.random.default_rng(seed)
    for i in range(n):
        m = int(rng.choice([2, 3, 4]))
        bpm = float(rng.uniform(70, 170))
        yield (
            f"synth_{i}",
            synth_track(44100, meter=m, bpm=bpm, bars=24, syncopation=bool(i % 2), seed=100 + i),
        )


def _xy(d, lev, sound, lab, ctx):
    X = features(d[sound], lev[sound], ctx)
    y = lab[sound]
    keep = y >= 0
    return X[keep].astype(np.float32), y[keep]


def collect(
    data: Path | None,
    *,
    ctx: int = 9,
    synth: int = 24,
    hold_out_fold: int | None = None,
    hold_out_dance: str | None = None,
    ballroom: bool = True,
    music_cc: bool = True,
    progress: bool = True,
    sample_rate: int | None = None,
) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """Training matrix X (N, 16 ctx), labels y (N,) and the names of the files used.

    ``sample_rate``: the features are computed at this rate (the files are resampled; the
    labels come from the file at its own rate). The front end's mel bands and window
    depend on the rate (fmax = min(16 kHz, sr / 2); 1024-sample window below 32 kHz), so
    a model is trained for the rates it will run at (see ``realtime.beat_activation``)."""
    from learn2dance.realtime.audio.files import load_audio
    from learn2dance.realtime.beats.offline import track_offline

    jobs: list[tuple[str, object]] = []
    if data is not None and ballroom:
        items = ballroom_items(data)
        folds = fold_of([n for n, _, _ in items])
        jobs += [
            ("ballroom", it)
            for it in items
            if folds[it[0]] != hold_out_fold and it[0].split("_")[0] != hold_out_dance
        ]
    if data is not None and music_cc:
        jobs += [("cc", p) for p in sorted((data / "music_cc").glob("*.ogg"))]
    jobs += [("synth", it) for it in synth_items(synth)]
    try:
        from tqdm import tqdm

        it = tqdm(jobs, desc="beat activation data", unit="file", disable=not progress)
    except ImportError:
        it = jobs
    Xs, ys, names = [], [], []
    for kind, job in it:
        if kind == "synth":
            name, tr = job
            y_, sr, beats = tr.y, tr.sr, tr.beats
        else:
            path = job[1] if kind == "ballroom" else job
            name = job[0] if kind == "ballroom" else Path(path).stem
            y_, sr = load_audio(path, mono=True)
            beats = track_offline(y_, sr).beats
        if sample_rate is not None and sr != sample_rate:
            import librosa

            y_ = librosa.resample(np.asarray(y_, np.float32), orig_sr=sr, target_sr=sample_rate)
            sr = sample_rate
        d, lev, sound, fps = frame_stream(y_, sr)
        if kind == "ballroom":
            lab = grid_labels(ballroom_grid(job[2]), beats, fps, lev.size)
        else:
            lab = labels_from_beats(beats, fps, lev.size)
        X, y = _xy(d, lev, sound, lab, ctx)
        Xs.append(X)
        ys.append(y)
        names.append(name)
    return np.vstack(Xs), np.concatenate(ys), names


def train(
    X: np.ndarray, y: np.ndarray, *, ctx: int, hidden: int = 32, seed: int = 0
) -> LearnedActivation:
    """Fit the MLP (single-threaded BLAS) and return it as a :class:`LearnedActivation`."""
    import warnings

    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPClassifier
    from threadpoolctl import threadpool_limits

    clf = MLPClassifier(
        hidden_layer_sizes=(hidden,),
        activation="tanh",
        alpha=1e-3,
        batch_size=512,
        max_iter=30,
        early_stopping=True,
        n_iter_no_change=4,
        random_state=seed,
    )
    with threadpool_limits(1), warnings.catch_warnings():
        # 30 epochs is the budget, not a failure: early stopping usually ends it sooner
        warnings.simplefilter("ignore", ConvergenceWarning)
        clf.fit(X, y)
    return LearnedActivation(
        {
            "schema_version": SCHEMA_VERSION,
            "W1": clf.coefs_[0],
            "b1": clf.intercepts_[0],
            "W2": clf.coefs_[1][:, 0],
            "b2": clf.intercepts_[1],
            "ctx": ctx,
            "calib_k": CALIB_K,
            "calib_b": CALIB_B,
        }
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m learn2dance.offline.training.beat_activation",
        description=__doc__.split("\n\n")[0]
        + " Reads the corpora from DATA, writes the weights .npz (about 40 KB).",
        epilog="Example (the shipped file, about 4 min on 2 cores): python -m "
        "learn2dance.offline.training.beat_activation --data ../shared/data --out "
        "realtime/beats/beat_activation.npz. CV models: add --hold-out-fold 0 / 1.",
    )
    ap.add_argument(
        "--data",
        type=Path,
        default=REPO.parent / "shared" / "data",
        help="folder with ballroom/ and music_cc/ (default ../shared/data)",
    )
    ap.add_argument("--out", type=Path, required=True, help="weights file to write (.npz)")
    ap.add_argument(
        "--hold-out-fold",
        type=int,
        choices=(0, 1),
        default=None,
        help="leave out this ballroom fold (for cross-validated evaluation)",
    )
    ap.add_argument(
        "--hold-out-dance",
        choices=DANCES,
        default=None,
        help="leave out every ballroom piece of this dance (W, C or R): a test of "
        "how the activation carries over to a rhythm it has not seen",
    )
    ap.add_argument(
        "--sample-rate",
        type=int,
        default=44100,
        help="compute the features at this rate (default 44100: the weights "
        "for 32 kHz and up; 22050 for the weights used below 32 kHz)",
    )
    ap.add_argument("--synth", type=int, default=24, help="synthetic tracks (default 24)")
    ap.add_argument("--no-ballroom", action="store_true", help="do not use the ballroom corpus")
    ap.add_argument("--no-music-cc", action="store_true", help="do not use music_cc")
    ap.add_argument("--ctx", type=int, default=9, help="frames of context (default 9 = 90 ms)")
    ap.add_argument("--hidden", type=int, default=32, help="hidden units (default 32)")
    ap.add_argument("--seed", type=int, default=0, help="training seed (default 0)")
    a = ap.parse_args(argv)
    data = a.data if a.data.is_dir() else None
    if data is None and not (a.no_ballroom and a.no_music_cc):
        print(
            f"error: no data folder {a.data} (give --data, or --no-ballroom --no-music-cc)",
            file=sys.stderr,
        )
        return 2
    t0 = time.time()
    X, y, names = collect(
        data,
        ctx=a.ctx,
        synth=a.synth,
        hold_out_fold=a.hold_out_fold,
        hold_out_dance=a.hold_out_dance,
        sample_rate=a.sample_rate,
        ballroom=not a.no_ballroom,
        music_cc=not a.no_music_cc,
    )
    model = train(X, y, ctx=a.ctx, hidden=a.hidden, seed=a.seed)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(a.out, **model.weights())
    print(
        f"{a.out}: {len(names)} files, {X.shape[0]} frames ({y.mean():.1%} beat), "
        f"{time.time() - t0:.0f} s"
    )
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    raise SystemExit(main())
