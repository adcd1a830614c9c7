"""Exchangeable figures model X (Section III-A-2).

Per piece S_k:

1. **DTW match score** s_ij between the bar feature matrices F^{m_i}, F^{m_j}: local cost
   = Euclidean distance between frames; steps (1,0), (0,1), (1,1) with equal weight; the
   accumulated cost of the optimal alignment is **divided by the number of steps of that
   optimal path** (between max(n_i, n_j) and n_i + n_j - 1). So s_ij is the mean frame
   distance along the best alignment: independent of bar length and symmetric.
   Features are z-normalised per piece (per dimension), so that s_ij is in units of
   within-piece standard deviations and loudness offsets between recordings do not matter.
2. **Affinity** ``y_ij = exp(-s_ij / scale)``, ``y_ii = 0`` (the paper: scale = 1).
3. **Spectral clustering** of Ng, Jordan and Weiss (2002): ``L = D^-1/2 Y D^-1/2``, the k
   largest eigenvectors as columns, rows normalised to unit length, k-means (sklearn,
   seeded). k runs over ``k_range`` (default 2 .. min(12, T - 1)); the k with the highest
   mean silhouette (sklearn ``silhouette_score``, precomputed distances s_ij) wins.

Then ``G_j`` = the bar units that co-appear with l_j in any cluster of any piece
(l_j itself excluded). Stored as an (N, N) bool matrix ``groups[j, i] = l_i in G_j``.

Per-piece clusterings depend only on that piece's audio and labels, so the evaluation
computes them once and reuses them in every fold (:func:`cluster_piece` +
:func:`groups_from_clusterings`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from sklearn.cluster import KMeans
from sklearn.metrics import silhouette_score
from threadpoolctl import threadpool_limits

from learn2dance.realtime.errors import ParameterError


@numba.njit(cache=True)
def _dtw_pair(a: np.ndarray, b: np.ndarray) -> float:  # pragma: no cover - jitted
    n, m = a.shape[0], b.shape[0]
    d = a.shape[1]
    acc = np.empty((n, m))
    ln = np.empty((n, m))
    for i in range(n):
        for j in range(m):
            s = 0.0
            for k in range(d):
                x = a[i, k] - b[j, k]
                s += x * x
            c = np.sqrt(s)
            if i == 0 and j == 0:
                acc[i, j] = c
                ln[i, j] = 1.0
                continue
            best = np.inf
            bl = 0.0
            if i > 0 and j > 0:
                best = acc[i - 1, j - 1]
                bl = ln[i - 1, j - 1]
            if i > 0:
                v = acc[i - 1, j]
                if v < best or (v == best and ln[i - 1, j] < bl):
                    best = v
                    bl = ln[i - 1, j]
            if j > 0:
                v = acc[i, j - 1]
                if v < best or (v == best and ln[i, j - 1] < bl):
                    best = v
                    bl = ln[i, j - 1]
            acc[i, j] = best + c
            ln[i, j] = bl + 1.0
    return acc[n - 1, m - 1] / ln[n - 1, m - 1]


@numba.njit(cache=True)
def _dtw_all(x: np.ndarray, offs: np.ndarray) -> np.ndarray:  # pragma: no cover - jitted
    t = offs.shape[0] - 1
    out = np.zeros((t, t))
    for i in range(t):
        for j in range(i + 1, t):
            v = _dtw_pair(x[offs[i] : offs[i + 1]], x[offs[j] : offs[j + 1]])
            out[i, j] = v
            out[j, i] = v
    return out


def dtw_score(a: np.ndarray, b: np.ndarray) -> float:
    """DTW match score of two feature matrices (n, D), (m, D): the optimal alignment's
    accumulated Euclidean cost divided by its number of steps (see module doc)."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1] or not a.size or not b.size:
        raise ParameterError(
            f"dtw_score needs two non-empty (frames, D) matrices, got {a.shape}, {b.shape}"
        )
    return float(_dtw_pair(a, b))


def dtw_matrix(bars: list[np.ndarray]) -> np.ndarray:
    """(T, T) symmetric matrix of DTW match scores s_ij, zero diagonal."""
    if not bars:
        return np.zeros((0, 0))
    x = np.ascontiguousarray(np.concatenate(bars), dtype=np.float64)
    offs = np.concatenate([[0], np.cumsum([b.shape[0] for b in bars])]).astype(np.int64)
    return _dtw_all(x, offs)


def affinity(s: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """``y_ij = exp(-s_ij / scale)``, ``y_ii = 0``."""
    if scale <= 0:
        raise ParameterError(f"affinity scale must be > 0, got {scale}")
    y = np.exp(-np.asarray(s, float) / scale)
    np.fill_diagonal(y, 0.0)
    return y


def njw_embedding(y: np.ndarray, k: int) -> np.ndarray:
    """Ng-Jordan-Weiss: rows of the top-k eigenvectors of D^-1/2 Y D^-1/2, unit length."""
    deg = y.sum(1)
    dinv = 1.0 / np.sqrt(np.maximum(deg, 1e-300))
    lap = dinv[:, None] * y * dinv[None, :]
    w, v = np.linalg.eigh(lap)
    x = v[:, np.argsort(w)[::-1][:k]]
    nrm = np.linalg.norm(x, axis=1, keepdims=True)
    return x / np.maximum(nrm, 1e-12)


def spectral_clustering(y: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """NJW spectral clustering of affinity ``y`` (T, T) into k clusters -> labels (T,)."""
    x = njw_embedding(y, k)
    km = KMeans(n_clusters=k, n_init=10, random_state=seed)
    return km.fit_predict(x)


@dataclass
class Clustering:
    """One piece's best partition: ``labels`` (T,) cluster ids, ``k``, ``silhouette``,
    and the silhouette of every k tried."""

    labels: np.ndarray
    k: int
    silhouette: float
    scores: dict[int, float]


def cluster_bars(
    bars: list[np.ndarray],
    *,
    k_range: tuple[int, int] | None = None,
    scale: float = 1.0,
    seed: int = 0,
) -> Clustering:
    """Cluster the bars of one piece (z-normalised within the piece) by DTW affinity;
    choose k by the mean silhouette. Pieces with < 3 bars give one cluster."""
    t = len(bars)
    if t < 3:
        return Clustering(np.zeros(t, dtype=int), 1, float("nan"), {})
    allx = np.concatenate(bars)
    mu, sd = allx.mean(0), np.maximum(allx.std(0), 1e-9)
    s = dtw_matrix([(b - mu) / sd for b in bars])
    y = affinity(s, scale)
    k_lo, k_hi = k_range if k_range is not None else (2, 12)
    k_hi = min(k_hi, t - 1)
    k_lo = max(2, k_lo)
    scores: dict[int, float] = {}
    best: tuple[float, int, np.ndarray] | None = None
    with threadpool_limits(1):
        for k in range(k_lo, k_hi + 1):
            lab = spectral_clustering(y, k, seed)
            if len(np.unique(lab)) < 2:
                continue
            sc = float(silhouette_score(s, lab, metric="precomputed"))
            scores[k] = sc
            if best is None or sc > best[0]:
                best = (sc, k, lab)
    if best is None:
        return Clustering(np.zeros(t, dtype=int), 1, float("nan"), scores)
    return Clustering(best[2], best[1], best[0], scores)


def groups_from_clusterings(
    clusterings: list[tuple[list[str], np.ndarray]], labels: list[str]
) -> np.ndarray:
    """G from per-piece clusterings: ``[(bar unit labels of the piece, cluster ids)]``.

    Returns (N, N) bool, ``g[j, i]`` true when l_i co-appears with l_j in a cluster
    (i != j). Units not in ``labels`` are ignored.
    """
    idx = {lab: i for i, lab in enumerate(labels)}
    n = len(labels)
    g = np.zeros((n, n), dtype=bool)
    for units, cl in clusterings:
        for c in np.unique(cl):
            members = sorted(
                {idx[u] for u, k in zip(units, cl, strict=False) if k == c and u in idx}
            )
            for a in members:
                for b in members:
                    if a != b:
                        g[a, b] = True
    return g


def group_lists(g: np.ndarray, labels: list[str]) -> dict[str, list[str]]:
    """{label: sorted G_j} for JSON."""
    return {labels[j]: [labels[i] for i in np.nonzero(g[j])[0]] for j in range(len(labels))}


def pair_precision_recall(
    g: np.ndarray, labels: list[str], true_groups: list[list[str]]
) -> dict[str, Any]:
    """Precision / recall of the learned exchangeable pairs against designed groups.

    A pair {a, b} (a != b, both in ``labels``) is *true* when some designed group holds
    both; *predicted* when b is in G_a or a in G_b. Returns counts and the two rates
    (None when undefined)."""
    idx = {lab: i for i, lab in enumerate(labels)}
    truth = set()
    for grp in true_groups:
        mem = sorted({idx[x] for x in grp if x in idx})
        truth |= {(a, b) for a in mem for b in mem if a < b}
    n = len(labels)
    sym = g | g.T
    pred = {(a, b) for a in range(n) for b in range(a + 1, n) if sym[a, b]}
    tp = len(pred & truth)
    return {
        "true_pairs": len(truth),
        "predicted_pairs": len(pred),
        "correct_pairs": tp,
        "precision": tp / len(pred) if pred else None,
        "recall": tp / len(truth) if truth else None,
    }
