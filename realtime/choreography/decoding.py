"""Choreography decoders (Section III-B), all in the log domain, all seeded.

Common inputs:

- ``log_b`` : (T, N) log emissions ``log b_t(j) = log P(F^{m_t} | h_j^m)`` (eq. 10);
- ``log_A`` : (N, N) log bigram transitions ``log a_ij`` (eq. 9), -inf where forbidden;
- ``log_start`` : (N,) log initial distribution (eq. 11); pass zeros for the paper's
  uniform pi.

Every decoder returns a path (T,) of figure indices that uses only allowed transitions
(``log_A[r_{t-1}, r_t] > -inf`` and ``log_start[r_0] > -inf``), provided such a path
exists; the figure transition model guarantees that (no row of A is all -inf).
Ties are broken toward the lower index (numpy argmax), so results are deterministic;
randomised decoders take a seed (int or ``np.random.Generator``) and the same seed gives
the same path.

Higher-order n-grams: the decoders work on any state space. The paper decodes with the
bigram; for n > 2, :meth:`learn2dance.offline.training.transitions.NGramModel.expanded` gives a
state space of label histories whose (N', N') transitions and ``state_label`` map can be
fed to these same functions with ``log_b[:, state_label]``.

Online use: :func:`viterbi_step` / :func:`likely_step` are the recursion steps (13)-(14)
and (17)-(19); a fixed-lag decoder keeps ``phi`` and a ring of ``psi`` rows and
backtracks with :func:`backtrack`.
"""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.errors import ParameterError

NEG_INF = -np.inf
#: log-emission offset (nats) of a figure not danced in the bar's meter (multi-meter models)
METER_PENALTY = 1e6

DECODERS = ("single_best", "likely", "exchangeable", "acoustic_only", "figure_only")


def _rng(seed: int | np.random.Generator | None) -> np.random.Generator:
    return seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)


def _check(log_b: np.ndarray, log_A: np.ndarray, log_start: np.ndarray) -> tuple[int, int]:
    if log_b.ndim != 2:
        raise ParameterError(f"log_b must be (T, N), got {log_b.shape}")
    t, n = log_b.shape
    if log_A.shape != (n, n):
        raise ParameterError(f"log_A must be ({n}, {n}), got {log_A.shape}")
    if log_start.shape != (n,):
        raise ParameterError(f"log_start must be ({n},), got {log_start.shape}")
    if t == 0:
        raise ParameterError("log_b has no bars (T = 0)")
    if np.any(np.isnan(log_b)):
        raise ParameterError("log_b contains NaN")
    return t, n


def viterbi_init(log_start: np.ndarray, log_b0: np.ndarray) -> np.ndarray:
    """Eq. (12) in the log domain: ``phi_j(1) = log pi_j + log b_1(j)``; (N,)."""
    return np.asarray(log_start, float) + np.asarray(log_b0, float)


def viterbi_step(
    prev_phi: np.ndarray, log_A: np.ndarray, log_b: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One Viterbi recursion step, eqs. (13)-(14) in the log domain.

    prev_phi : (N,) partial path scores at t-1; log_A : (N, N); log_b : (N,) emissions at t.
    Returns ``(phi, psi)``: (N,) new scores and (N,) int best predecessors.
    """
    cand = prev_phi[:, None] + log_A  # (i, j)
    psi = np.argmax(cand, axis=0)
    phi = cand[psi, np.arange(cand.shape[1])] + log_b
    return phi, psi


def likely_step(
    prev_phi: np.ndarray,
    log_A: np.ndarray,
    log_b: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Likely-path recursion, eqs. (17)-(19): for each j, choose uniformly between the top
    two predecessors i1, i2. If only one predecessor is allowed (i2's score is -inf) i1 is
    used, so forbidden transitions are never taken; nor is i2 taken when it trails i1 by
    half the :data:`METER_PENALTY` or more (its partial path danced a bar in the wrong
    meter: not a likely one, and through it a figure of the right meter would score like
    one of the wrong meter). Returns ``(phi, psi)`` like :func:`viterbi_step`."""
    cand = prev_phi[:, None] + log_A
    n = cand.shape[1]
    cols = np.arange(n)
    if cand.shape[0] < 2:
        psi = np.zeros(n, dtype=int)
        return cand[0] + log_b, psi
    top2 = np.argpartition(-cand, 1, axis=0)[:2]  # (2, N) unordered top two
    s0, s1 = cand[top2[0], cols], cand[top2[1], cols]
    swap = (s1 > s0) | ((s1 == s0) & (top2[1] < top2[0]))
    i1 = np.where(swap, top2[1], top2[0])
    i2 = np.where(swap, top2[0], top2[1])
    pick2 = rng.random(n) < 0.5
    ok2 = cand[i2, cols] > cand[i1, cols] - 0.5 * METER_PENALTY  # False for -inf
    psi = np.where(pick2 & ok2, i2, i1)
    phi = cand[psi, cols] + log_b
    return phi, psi


def backtrack(psi: np.ndarray, last: int) -> np.ndarray:
    """Eq. (16): path from back-pointers psi (T, N) (row 0 unused) ending in ``last``."""
    t = psi.shape[0]
    path = np.empty(t, dtype=int)
    path[-1] = last
    for k in range(t - 1, 0, -1):
        path[k - 1] = psi[k, path[k]]
    return path


def viterbi(
    log_b: np.ndarray, log_A: np.ndarray, log_start: np.ndarray
) -> tuple[np.ndarray, float]:
    """Single best path, eqs. (12)-(16). Returns ``(path (T,), log score)``."""
    log_b = np.asarray(log_b, float)
    t, n = _check(log_b, log_A, log_start)
    psi = np.zeros((t, n), dtype=int)
    phi = viterbi_init(log_start, log_b[0])
    for k in range(1, t):
        phi, psi[k] = viterbi_step(phi, log_A, log_b[k])
    last = int(np.argmax(phi))
    return backtrack(psi, last), float(phi[last])


def single_best(log_b: np.ndarray, log_A: np.ndarray, log_start: np.ndarray) -> np.ndarray:
    """The single best path (T,) (eq. 12-16)."""
    return viterbi(log_b, log_A, log_start)[0]


def likely(
    log_b: np.ndarray,
    log_A: np.ndarray,
    log_start: np.ndarray,
    seed: int | np.random.Generator | None = 0,
) -> np.ndarray:
    """Likely path (eq. 17-19): Viterbi whose back-pointer at each (t, j) is drawn
    uniformly from the two best predecessors; termination by eq. (15). (T,) path."""
    rng = _rng(seed)
    log_b = np.asarray(log_b, float)
    t, n = _check(log_b, log_A, log_start)
    psi = np.zeros((t, n), dtype=int)
    phi = viterbi_init(log_start, log_b[0])
    for k in range(1, t):
        phi, psi[k] = likely_step(phi, log_A, log_b[k], rng)
    return backtrack(psi, int(np.argmax(phi)))


def _softmax_choice(scores: np.ndarray, rng: np.random.Generator) -> int:
    s = scores - scores.max()
    p = np.exp(s)
    p /= p.sum()
    return int(rng.choice(scores.size, p=p))


def exchangeable(
    log_b: np.ndarray,
    log_A: np.ndarray,
    log_start: np.ndarray,
    groups: np.ndarray,
    seed: int | np.random.Generator | None = 0,
) -> np.ndarray:
    """Exchangeable path, the paper's four-step procedure (Section III-B-3).

    groups : (N, N) bool, ``groups[j, i]`` true when l_i is in G_j (the diagonal is
        ignored).

    1. r = single best path; t = 1.
    2. The figure i1 = r_t is replaced by i* drawn by U' (eq. 20): among the candidates
       ``{i1} | G_{i1}``, with probability proportional to the acoustic score
       ``P(F^{m_t} | h_i) = exp(log_b[t, i])`` (a softmax of log_b within the group).
       Only candidates the transition model allows after r_{t-1} (or as a start for t = 1)
       are eligible. i1 itself stays eligible: reading "another figure" as "a different
       figure" would force a change at every bar whose group is non-empty.
    3. r_{t+1..T} is re-decoded as the single best path given r_t = i* (skipped when
       i* = i1: by Bellman optimality the old suffix is still the best one).
    4. Repeat 2-3 for t = 2..T.

    Returns the (T,) path.
    """
    rng = _rng(seed)
    log_b = np.asarray(log_b, float)
    t, n = _check(log_b, log_A, log_start)
    g = np.asarray(groups, bool)
    if g.shape != (n, n):
        raise ParameterError(f"groups must be ({n}, {n}) bool, got {g.shape}")
    path, _ = viterbi(log_b, log_A, log_start)
    for k in range(t):
        i1 = int(path[k])
        cand = g[i1].copy()
        cand[i1] = True
        allowed = np.isfinite(log_start) if k == 0 else np.isfinite(log_A[path[k - 1]])
        cand &= allowed
        idx = np.nonzero(cand)[0]
        if idx.size <= 1:
            continue
        i_star = int(idx[_softmax_choice(log_b[k, idx], rng)])
        if i_star == i1:
            continue
        path[k] = i_star
        if k + 1 < t:
            start = log_A[i_star]
            path[k + 1 :] = viterbi(log_b[k + 1 :], log_A, start)[0]
    return path


def acoustic_only(log_b: np.ndarray) -> np.ndarray:
    """Acoustic-only reference: ``argmax_j b_t(j)`` per bar (ignores transitions). (T,)"""
    log_b = np.asarray(log_b, float)
    if log_b.ndim != 2 or log_b.shape[0] == 0:
        raise ParameterError(f"log_b must be (T, N) with T > 0, got {log_b.shape}")
    return np.argmax(log_b, axis=1)


def figure_only(
    n_bars: int,
    log_A: np.ndarray,
    log_start: np.ndarray,
    seed: int | np.random.Generator | None = 0,
) -> np.ndarray:
    """Figure-only reference: a random walk of ``n_bars`` steps on the bigram
    (r_1 ~ pi, r_t ~ a_{r_{t-1}, .}); ignores the music. (T,)"""
    rng = _rng(seed)
    if n_bars < 1:
        raise ParameterError(f"n_bars must be >= 1, got {n_bars}")
    a = np.exp(np.asarray(log_A, float))
    p0 = np.exp(np.asarray(log_start, float))
    path = np.empty(n_bars, dtype=int)
    path[0] = rng.choice(p0.size, p=p0 / p0.sum())
    for k in range(1, n_bars):
        row = a[path[k - 1]]
        path[k] = rng.choice(row.size, p=row / row.sum())
    return path


def restrict(
    log_b: np.ndarray, log_A: np.ndarray, log_start: np.ndarray, allowed: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Restrict decoding to the figures ``allowed`` (N,) bool, e.g. those danced in the
    music's meter. Emissions of the others become -inf; the rows of A and the start
    distribution are renormalised over the allowed figures (a row with no allowed
    successor is left unchanged, so nothing dead-ends). If no allowed path exists at all
    (checked with Viterbi), the inputs are returned unchanged."""
    ok = np.asarray(allowed, bool)
    if ok.all() or not ok.any():
        return log_b, log_A, log_start
    lb = np.where(ok[None, :], log_b, -np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(ok[None, :], log_A, -np.inf)
        norm = np.logaddexp.reduce(a, axis=1, keepdims=True)
        la = np.where(np.isfinite(norm), a - norm, log_A)
        st = np.where(ok, log_start, -np.inf)
        sn = np.logaddexp.reduce(st)
        ls = st - sn if np.isfinite(sn) else log_start
    if not np.isfinite(viterbi(lb, la, ls)[1]):
        return log_b, log_A, log_start
    return lb, la, ls


def decode(
    mode: str,
    log_b: np.ndarray,
    log_A: np.ndarray,
    log_start: np.ndarray,
    *,
    groups: np.ndarray | None = None,
    seed: int | np.random.Generator | None = 0,
) -> np.ndarray:
    """Dispatch by name: one of :data:`DECODERS` (also accepts ``best``, ``acoustic``,
    ``figure``)."""
    alias = {"best": "single_best", "acoustic": "acoustic_only", "figure": "figure_only"}
    mode = alias.get(mode, mode)
    if mode == "single_best":
        return single_best(log_b, log_A, log_start)
    if mode == "likely":
        return likely(log_b, log_A, log_start, seed)
    if mode == "exchangeable":
        if groups is None:
            raise ParameterError("the exchangeable decoder needs the groups matrix")
        return exchangeable(log_b, log_A, log_start, groups, seed)
    if mode == "acoustic_only":
        return acoustic_only(log_b)
    if mode == "figure_only":
        return figure_only(np.asarray(log_b).shape[0], log_A, log_start, seed)
    raise ParameterError(f"unknown decoder {mode!r}; choose one of {', '.join(DECODERS)}")
