"""Online fixed-lag decoding of the Learn2Dance figure lattice (paper Sec. III-B, made causal).

The live engine needs the figure of bar ``t`` *when bar t starts*. :class:`OnlineDecoder`
keeps the Viterbi lattice of the discrete HMM C = (A, B, pi) up to the last observed bar
``K`` and offers three things:

``observe(t, log_b, descriptor)``
    evidence of bar ``t`` (bars arrive in order 0, 1, 2, ...): ``log_b`` (N,) the musical
    measure models' log-likelihoods ``log P(F^{m_t} | h_j^m)``, and an optional bar
    ``descriptor`` (D,) used for anticipation. One recursion step of the lattice runs
    (eq. 13-14 for ``best`` / ``exchangeable``, eq. 17-19 for ``likely``), so a bar costs
    O(N^2).

``commit(t, force=None)``
    the figure of bar ``t``, decided once and never changed. It uses all evidence observed
    so far: in live use that is bars ``< t`` (K = t-1), in replay with ``--lookahead N`` it
    is bars ``< t + N``. The rule:

    1. If bar ``t`` itself has no evidence yet (K < t), its emission is **anticipated**
       (see below) and appended as a provisional lattice step.
    2. Backtrack the (provisional) lattice from its best end state to bar ``t``. If that
       path passes through the figure committed for bar ``t-1`` (and the transition is
       allowed), commit its bar-``t`` figure. This is exactly offline decoding when the
       evidence covers the whole piece.
    3. Otherwise the committed history wins, and only figures reachable from it are
       candidates: **no transition the model forbids is ever performed**: every
       committed figure has ``A[c_{t-1}, c_t] > -inf``. Among them (``recover`` rule):

       - ``filter`` (default for best / likely): the figure j with the best path score
         through (t, j) over all histories, ``phi_t(j) + beta_t(j)`` (forward score at t
         times the best continuation over the evidence after t). It re-joins the best
         global path as soon as the grammar allows, instead of continuing a path the
         evidence has already abandoned (CV on the demo corpus: live APS 0.95 vs 1.08);
       - ``history`` (exchangeable, the paper's step 3): the first figure of the best
         path over bars ``t..K'`` that starts from ``c_{t-1}`` (a Viterbi pass
         initialised with that single state).

       (If the committed figure has no allowed successor at all, the decoder restarts
       from the start distribution and counts a ``dead_end``.)
    4. ``exchangeable``: the bar-``t`` figure of step 2/3 (the single best path given the
       committed history, i.e. step 3 of the paper's procedure) is replaced by a figure
       drawn from its exchangeable group G, with probabilities proportional to the
       acoustic scores ``P(F^{m_t} | h_i^m)`` of bar ``t`` (eq. 20), restricted to the
       figures reachable from ``c_{t-1}``. With anticipated evidence the anticipated
       scores are used.
    5. ``force=j`` (the ``/l2d/figure`` control): committed if ``A[c_{t-1}, j] > -inf``,
       otherwise refused (``commit`` reports it in :attr:`last_refusal`) and the normal
       rule applies.

``smoothed``
    the fixed-lag stream: after each ``observe(K)`` the lattice is backtracked from its
    best state at ``K`` and the figure of bar ``K - lag`` is published (it has seen ``lag``
    bars of evidence after it). :meth:`flush` publishes the last ``lag`` bars at the end
    of the stream. It is for logging and for receivers that can wait; it is not
    constrained by the committed figures.

**Anticipation of bar t's emission (live, K = t-1).** Music repeats: bars recur, and
phrases of 4 and 8 bars repeat. The decoder keeps the descriptors (mean and standard
deviation of the CSCC frames) of the recent bars. For the just-finished bar ``t-1`` it
finds the most similar earlier bars ``k`` (Euclidean distance of z-normalised descriptors;
optionally the bars one phrase earlier, ``t-1-4`` and ``t-1-8``, get their distance scaled
by ``phrase_bonus`` < 1; default 1 = off, it did not help in CV) and predicts that bar
``t`` sounds like bar ``k+1``, the successor of a match. For the lattice (rule 2-3, and
``commit_rule="path"``) the anticipated log-emission is that of the best match,
``w * (log_b[k+1] - max log_b[k+1])``, with a confidence ``w = exp(-d_k / median_d)`` in
(0, 1] that shrinks as the match gets worse. Before two bars have been heard, or when no
descriptor is given, the anticipated emission is flat (zeros): the transition model and
the history alone decide.

**Committing an anticipated bar (``commit_rule="risk"``, default for best /
exchangeable; ``likely`` keeps the lattice rule, whose U(i1, i2) randomisation is its
point: the risk rule with a uniform pick among the two least-penalty figures was measured
better on the demo corpus, +0.61 vs +0.64, and worse on the Waltz, +0.05-0.10 vs 0.00).** An anticipated emission is a guess, and a wrong confident guess commits a
figure that fits neither the music nor its exchangeable group (level L2 of the paper's
assessment). So when bar ``t`` has not been heard, the decoder minimises the *expected*
assessment penalty instead of following the guessed lattice: with ``p`` =
:meth:`predictive` (a tempered forward filter of the bars heard, one transition ahead,
times a mixture of the successors of *all* matches weighted by their distances, plus a
flat part ``risk_floor``), it commits the allowed figure ``c`` minimising
``sum_i p_i * pen(c, i)``, ``pen`` = 0 for ``c = i``, 1 for ``c`` in ``G_i``, 2 otherwise.
So under doubt it prefers a figure that is exchangeable with most of the likely ones.
The temperature that turns the measure models' log-likelihoods (which differ by hundreds
of nats between figures) into probabilities is the median best-minus-second gap of the
recent bars, so it adapts to the bar length and the feature scale. CV on the demo corpus:
live gap +0.49 APS vs +0.56 for ``"path"``; on the real Waltz both stay within +0.05.
With bar ``t``'s own evidence (look-ahead >= 1) the lattice rules 2-3 apply, so full
look-ahead still equals offline decoding.

Randomness (``likely``'s U(i1, i2), ``exchangeable``'s U') comes from one
``np.random.default_rng(seed)``, consumed in the same order as the offline decoders, so
with evidence covering the whole piece the committed sequence equals the offline one.
Memory is bounded: lattice columns older than the oldest bar still needed are dropped.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from learn2dance.realtime.choreography.decoding import METER_PENALTY, likely_step, viterbi_step
from learn2dance.realtime.errors import ParameterError

__all__ = [
    "DEFAULT_MODE",
    "Commit",
    "OnlineDecoder",
    "constrained_best",
    "exchange_draw",
    "likely_step",
    "viterbi_step",
]

MODES = ("best", "likely", "exchangeable")
#: the decoder path of ``l2d synth``, ``l2d live`` and ``l2d demo`` when none is named: the
#: likely path (paper eq. 17-19; its listeners preferred it to the single best, Table II),
#: whose figures move like the dancers' on the Waltz dev songs where the single best
#: path repeats a few far-travelling figures (docs/motion-quality.md, "the likely path by default")
DEFAULT_MODE = "likely"
_MODE_ALIASES = {"single_best": "best", "single": "best", "exch": "exchangeable"}
NEG_INF = -np.inf
#: the largest fixed lag of the smoothed stream (bars; ``--lag``, ``/l2d/lag``)
MAX_LAG_BARS = 64


def check_lag(lag: object) -> int:
    """``lag`` as an int in 0..MAX_LAG_BARS, else ParameterError."""
    if isinstance(lag, bool) or not isinstance(lag, int | np.integer):
        raise ParameterError(f"lag must be a whole number of bars, got {lag!r}")
    if not 0 <= int(lag) <= MAX_LAG_BARS:
        raise ParameterError(f"lag must be 0..{MAX_LAG_BARS} bars, got {lag}")
    return int(lag)


def normalise_mode(mode: str) -> str:
    m = _MODE_ALIASES.get(mode, mode)
    if m not in MODES:
        raise ParameterError(f"decoder mode must be one of {MODES}, got {mode!r}")
    return m


def constrained_best(
    start_state: int | None,
    log_start: np.ndarray,
    log_trans: np.ndarray,
    log_bs: list[np.ndarray],
) -> np.ndarray:
    """Best path over the bars of ``log_bs`` (len M) that follows ``start_state`` (the
    committed figure of the bar before) or, if None, starts from ``log_start``.
    Returns (M,) state indices."""
    if start_state is None:
        phi = log_start + log_bs[0]
    else:
        phi = log_trans[start_state] + log_bs[0]
    psis = []
    for lb in log_bs[1:]:
        phi, psi = viterbi_step(phi, log_trans, lb)
        psis.append(psi)
    path = np.empty(len(log_bs), dtype=int)
    path[-1] = int(np.argmax(phi))
    for k in range(len(psis) - 1, -1, -1):
        path[k] = psis[k][path[k + 1]]
    return path


def _median(values: Iterable[float]) -> float:
    """``np.median`` of a few finite numbers (the same value: the middle one, or the mean
    of the two middle ones), without its per-call overhead (tens of microseconds)."""
    v = sorted(values)
    n = len(v)
    h = n // 2
    return float(v[h]) if n % 2 else (v[h - 1] + v[h]) / 2.0


def exchange_draw(
    base: int,
    log_b: np.ndarray,
    groups: np.ndarray,
    allowed: np.ndarray,
    rng: np.random.Generator,
) -> int:
    """Eq. 20: replace figure ``base`` by one of its group G (``groups[base]`` (N,) bool;
    base itself stays eligible) restricted to ``allowed`` (N,) bool, drawn with
    probabilities proportional to the acoustic scores exp(log_b) (a softmax of log_b over
    the candidates). Exactly :func:`learn2dance.realtime.choreography.decoding.exchangeable`'s step 2:
    no draw when only one candidate is eligible, else one ``rng.choice`` call."""
    cand = groups[base].copy()
    cand[base] = True
    cand &= allowed
    idx = np.flatnonzero(cand)
    if idx.size <= 1:
        return int(base) if idx.size == 0 else int(idx[0])
    sc = np.asarray(log_b, float)[idx]
    sc = np.where(np.isfinite(sc), sc, -1e300)
    p = np.exp(sc - sc.max())
    p /= p.sum()
    return int(idx[int(rng.choice(idx.size, p=p))])


@dataclass
class Commit:
    """One committed bar: its figure index and how it was decided."""

    bar: int
    state: int
    how: str  # "path" | "constrained" | "risk" | "forced" | "restart"
    evidence_until: int  # last bar whose evidence was used (K)
    anticipated: bool
    weight: float = 0.0  # anticipation confidence (0 = flat / none)


class OnlineDecoder:
    """Online fixed-lag decoder over N figures (see the module docstring).

    Parameters
    ----------
    log_trans : (N, N) log a_ij (-inf = forbidden)
    log_start : (N,) log pi_j
    mode : "best" | "likely" | "exchangeable"
    lag : L >= 0, bars of delay of the smoothed stream
    seed : seeds the likely / exchangeable randomisation
    groups : (N, N) bool, groups[i, j] = l_j in G_i (exchangeable mode; i in G_i is implied)
    anticipate : "structure" (default, see above) or "flat"
    phrase_bonus : distance factor for the bars one phrase (4, 8 bars) earlier
    history_bars : bars of descriptors kept for anticipation (bounded memory)
    recover : "auto" | "filter" | "history" (rule 3 above, used by ``commit_rule="path"``
        and whenever bar t's own evidence is in)
    commit_rule : "risk" (default) or "path": how a bar whose evidence is anticipated is
        committed (module docstring, "Committing an anticipated bar")
    risk_tau : width of the anticipation mixture, relative to the median match distance
    risk_floor : weight of a flat emission mixed into the anticipated one (0..1)
    state_label : (N,) the figure each state dances, when the states are an n-gram's
        histories (several states per figure); default: state i is figure i
    """

    def __init__(
        self,
        log_trans: np.ndarray,
        log_start: np.ndarray,
        *,
        mode: str = "best",
        lag: int = 0,
        seed: int = 0,
        groups: np.ndarray | None = None,
        anticipate: str = "structure",
        phrase_bonus: float = 1.0,
        history_bars: int = 64,
        recover: str = "auto",
        commit_rule: str = "risk",
        risk_tau: float = 0.02,
        risk_floor: float = 0.1,
        state_label: np.ndarray | None = None,
    ) -> None:
        A = np.asarray(log_trans, dtype=float)
        pi = np.asarray(log_start, dtype=float)
        if A.ndim != 2 or A.shape[0] != A.shape[1]:
            raise ParameterError(f"log_trans must be (N, N), got {A.shape}")
        if pi.shape != (A.shape[0],):
            raise ParameterError(f"log_start must be ({A.shape[0]},), got {pi.shape}")
        lag = check_lag(lag)
        if anticipate not in ("structure", "flat"):
            raise ParameterError(f"anticipate must be 'structure' or 'flat', got {anticipate!r}")
        self.log_trans = A
        self.log_start = pi
        self.n = A.shape[0]
        g = np.eye(self.n, dtype=bool) if groups is None else np.asarray(groups, dtype=bool)
        if g.shape != (self.n, self.n):
            raise ParameterError(f"groups must be ({self.n}, {self.n}) bool, got {g.shape}")
        self.groups = g | np.eye(self.n, dtype=bool)
        self.allowed = np.isfinite(A)
        self.mode = normalise_mode(mode)
        self.lag = lag  #: the smoothed stream's lag now (moves towards ``lag_target``)
        self.lag_target = lag  #: the lag asked for (``set_lag``)
        self.anticipate = anticipate
        if recover not in ("auto", "history", "filter"):
            raise ParameterError(f"recover must be 'auto', 'history' or 'filter', got {recover!r}")
        self._recover = recover
        if commit_rule not in ("risk", "path"):
            raise ParameterError(f"commit_rule must be 'risk' or 'path', got {commit_rule!r}")
        if not (risk_tau > 0 and 0 <= risk_floor < 1):
            raise ParameterError(
                f"need risk_tau > 0 and 0 <= risk_floor < 1, got {risk_tau}, {risk_floor}"
            )
        self.commit_rule = commit_rule
        self.risk_tau = float(risk_tau)
        self.risk_floor = float(risk_floor)
        # expected-penalty matrix of the paper's assessment levels, as the model sees them:
        # pen[c, i] = 0 if c and i dance the same figure, 1 if c is in G_i (exchangeable),
        # 2 otherwise. States are figures, or an n-gram's histories (``state_label``: the
        # figure each state dances; groups then relate the states' figures)
        sl = np.arange(self.n) if state_label is None else np.asarray(state_label)
        if sl.shape != (self.n,):
            raise ParameterError(f"state_label must be ({self.n},), got {sl.shape}")
        same = sl[:, None] == sl[None, :]
        self._pen = np.where(same, 0.0, 2.0 - self.groups.T.astype(float))
        self._expA = np.exp(A)
        self.phrase_bonus = float(phrase_bonus)
        self.history_bars = int(history_bars)
        self.seed = int(seed)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self, seed: int | None = None) -> None:
        """Forget everything (new piece / after lost lock). ``seed`` re-seeds."""
        if seed is not None:
            self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)
        self._base = 0  # bar index of the lattice's first bar (after a restart)
        self.K = -1  # last observed bar
        self._phi: np.ndarray | None = None
        self._psi: dict[int, np.ndarray] = {}
        self._logb: dict[int, np.ndarray] = {}
        self._phis: dict[int, np.ndarray] = {}
        # tempered forward filter (sum-product) over the true figure of bar K, and the
        # recent best-minus-second log-emission gaps that set its temperature
        self._alpha: np.ndarray | None = None
        self._gaps: deque[float] = deque(maxlen=self.history_bars)
        self._match_cache: tuple | None = None
        # (bar, descriptor, log_b) of recent bars, for anticipation
        self._desc: deque[tuple[int, np.ndarray, np.ndarray]] = deque(maxlen=self.history_bars)
        self.committed: dict[int, int] = {}
        self.last_commit: Commit | None = None
        self.smoothed: list[tuple[int, int]] = []
        self.published: list[tuple[int, int]] = []  #: what the last observe published
        self._published_to = -1  # last bar of the smoothed stream published
        self.last_refusal: str | None = None
        self.counts = {
            "path": 0,
            "constrained": 0,
            "forced": 0,
            "restart": 0,
            "refused": 0,
            "dead_end": 0,
            "meter_restart": 0,
            "anticipated": 0,
            "risk": 0,
        }

    def restart(self, at_bar: int) -> None:
        """Start a new lattice at bar ``at_bar`` (after a hold / lost beat lock): the next
        commit uses the start distribution; committed history is kept but not followed."""
        self._base = int(at_bar)
        self.K = at_bar - 1
        self._phi = None
        self._alpha = None
        self._psi.clear()
        self._logb.clear()
        self._phis.clear()

    def set_mode(self, mode: str) -> None:
        """Switch the mode (``/l2d/mode``); the lattice is rebuilt from the kept evidence."""
        m = normalise_mode(mode)
        if m == self.mode:
            return
        self.mode = m
        self._rebuild()

    @property
    def recover_rule(self) -> str:
        """How a commit that cannot follow the best path is decided (module docstring):
        ``auto`` = ``history`` for exchangeable (the paper's step 3), else ``filter``."""
        if self._recover != "auto":
            return self._recover
        return "history" if self.mode == "exchangeable" else "filter"

    def set_lag(self, lag: int) -> None:
        """Ask for another lag of the smoothed stream (0..MAX_LAG_BARS). It is taken at
        the next bar boundary the lattice allows: a smaller lag at once (the bars it
        skips are published together), a larger one one bar at a time (the stream
        waits a bar per extra bar of lag, so the lattice columns it needs are kept)."""
        self.lag_target = check_lag(lag)

    def set_seed(self, seed: int) -> None:
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)

    def _rebuild(self) -> None:
        bars = sorted(b for b in self._logb if b >= self._base)
        logbs = [self._logb[b] for b in bars]
        self.K = self._base - 1
        self._phi = None
        self._alpha = None
        self._psi.clear()
        self._logb.clear()
        self._phis.clear()
        for b, lb in zip(bars, logbs, strict=True):
            self._step(b, lb)

    # ------------------------------------------------------------------ evidence
    def _step(self, t: int, lb: np.ndarray) -> None:
        if self._phi is None:
            self._phi = self.log_start + lb
            self._psi[t] = np.zeros(self.n, dtype=int)
        elif self.mode == "likely":
            self._phi, self._psi[t] = likely_step(self._phi, self.log_trans, lb, self.rng)
        else:
            self._phi, self._psi[t] = viterbi_step(self._phi, self.log_trans, lb)
        # keep the scores bounded over very long runs (a constant shift changes no
        # decision; done rarely so float rounding matches the offline decoders)
        top = float(np.max(self._phi))
        if np.isfinite(top) and abs(top) > 1e9:
            self._phi = self._phi - top
        self._logb[t] = lb
        self._phis[t] = self._phi.copy()
        self.K = t
        self._filter_update(lb)

    def _temperature(self) -> float:
        """Scale (nats) that turns log-emissions into calibrated-ish posteriors: the median
        gap between the best and second-best figure of the recent bars (the measure models'
        bar log-likelihoods differ by hundreds of nats, so the raw posterior is one-hot)."""
        return max(_median(self._gaps), 1e-6) if self._gaps else 1.0

    def _soft(self, lb: np.ndarray) -> np.ndarray:
        z = lb / self._temperature()
        e = np.exp(z - np.max(z))
        return e / e.sum()

    def _filter_update(self, lb: np.ndarray) -> None:
        if self.n > 1:
            top2 = np.partition(lb, self.n - 2)[-2:]
            gap = float(top2[1] - top2[0])
            if np.isfinite(gap) and gap > 0:
                self._gaps.append(gap)
        prior = np.exp(self.log_start) if self._alpha is None else self._alpha @ self._expA
        post = prior * self._soft(lb)
        tot = post.sum()
        self._alpha = post / tot if tot > 0 and np.isfinite(tot) else prior / prior.sum()

    def observe(
        self, t: int, log_b: np.ndarray, descriptor: np.ndarray | None = None
    ) -> tuple[int, int] | None:
        """Add the evidence of bar ``t`` (must be ``K + 1``). Returns the smoothed
        ``(bar, state)`` published for bar ``t - lag`` (or None while t < lag)."""
        if t != self.K + 1:
            raise ParameterError(f"bars must be observed in order: expected {self.K + 1}, got {t}")
        lb = np.asarray(log_b, dtype=float)
        if lb.shape != (self.n,):
            raise ParameterError(f"log_b must be ({self.n},), got {lb.shape}")
        # a non-finite score (NaN audio slipped through, or a degenerate bar) is no evidence
        if not np.all(np.isfinite(lb)):
            lb = np.where(np.isfinite(lb), lb, np.nan)
            lb = np.nan_to_num(
                lb - np.nanmax(lb) if np.isfinite(lb).any() else np.zeros(self.n), nan=-1e6
            )
        self._step(t, lb)
        if descriptor is not None:
            d = np.asarray(descriptor, dtype=float).ravel()
            if np.all(np.isfinite(d)):
                self._desc.append((t, d, lb))
        if self.lag_target < self.lag:
            self.lag = self.lag_target
        elif self.lag_target > self.lag:
            self.lag += 1
        self._prune()
        return self._publish(t - self.lag)

    def _publish(self, last: int) -> tuple[int, int] | None:
        """Publish the smoothed figures of the bars not yet published up to ``last``
        (from one backtrack at K); the last one published, or None."""
        first = max(self._published_to + 1, self._base)
        self.published = []
        if last < first:
            return None
        path = self._backtrack(self.K, first)
        self.published = [(first + i, int(path[i])) for i in range(last - first + 1)]
        self._published_to = last
        self.smoothed.extend(self.published)
        if len(self.smoothed) > 4 * self.history_bars:
            del self.smoothed[: len(self.smoothed) - 2 * self.history_bars]
        return self.published[-1]

    def flush(self) -> list[tuple[int, int]]:
        """At the end of the stream: publish the smoothed figures of the last ``lag`` bars
        (from the final backtrack)."""
        if self.K < self._base:
            return []
        self._publish(self.K)
        return list(self.published)

    def _backtrack(
        self,
        end: int,
        first: int,
        phi: np.ndarray | None = None,
        extra_psi: dict[int, np.ndarray] | None = None,
    ) -> np.ndarray:
        """States of bars first..end of the best path ending at ``end``."""
        phi = self._phi if phi is None else phi
        path = np.empty(end - first + 1, dtype=int)
        path[-1] = int(np.argmax(phi))
        for b in range(end, first, -1):
            psi = extra_psi[b] if extra_psi and b in extra_psi else self._psi[b]
            path[b - first - 1] = psi[path[b - first]]
        return path

    def _prune(self) -> None:
        # keep lattice columns from the oldest bar still needed: the next bar to commit - 1,
        # and the bar K - lag of the smoothed stream
        nxt = max(self.committed) + 1 if self.committed else self._base
        keep_from = min(nxt - 1, self._published_to, self.K - self.lag, self.K - 1)
        keep_from = max(keep_from, self._base)
        for d in (self._psi, self._logb, self._phis):
            for b in [b for b in d if b < keep_from]:
                del d[b]
        for b in [b for b in self.committed if b < nxt - 2 * self.history_bars]:
            del self.committed[b]

    # ------------------------------------------------------------------ anticipation
    def _matches(self, t: int) -> tuple[list[int], np.ndarray] | None:
        """Candidate earlier bars for anticipating bar ``t``: indices ``i`` into the
        descriptor history whose successor ``i + 1`` is also in it, and their distances to
        the just-finished bar ``t - 1`` (z-normalised descriptors; the bars one phrase
        earlier scaled by ``phrase_bonus``). None when nothing can be matched."""
        key = (t, self.K, len(self._desc))
        if self._match_cache is not None and self._match_cache[0] == key:
            return self._match_cache[1]
        m = self._compute_matches(t)
        self._match_cache = (key, m)
        return m

    def _compute_matches(self, t: int) -> tuple[list[int], np.ndarray] | None:
        if self.anticipate == "flat" or len(self._desc) < 3:
            return None
        hist = list(self._desc)
        bars = [h[0] for h in hist]
        last_bar = bars[-1]
        if last_bar != t - 1:
            return None
        cand = [i for i in range(len(bars) - 1) if bars[i + 1] == bars[i] + 1]
        if not cand:
            return None
        D = np.array([h[1] for h in hist])  # (bars, 2 D): np.stack's values, less overhead
        mu = D.mean(axis=0)
        sd = D.std(axis=0) + 1e-9
        Z = (D - mu) / sd
        dist = np.linalg.norm(Z[cand] - Z[-1], axis=1)
        for k, i in enumerate(cand):
            if bars[i] in (last_bar - 4, last_bar - 8):
                dist[k] *= self.phrase_bonus
        return cand, dist

    def anticipated_emission(self, t: int) -> tuple[np.ndarray, float]:
        """The anticipated log-emission (N,) of bar ``t`` (its evidence not yet observed)
        and its confidence weight in [0, 1]: the log-emission of the successor of the
        single best match, scaled by its confidence. See the module docstring."""
        m = self._matches(t)
        if m is None:
            return np.zeros(self.n), 0.0
        cand, dist = m
        best = int(np.argmin(dist))
        med = _median(dist.tolist()) if dist.size > 1 else float(dist[0]) + 1.0
        w = float(np.exp(-dist[best] / max(med, 1e-9)))
        lb = self._desc[cand[best] + 1][2]
        return w * (lb - np.max(lb)), w

    def predictive(self, t: int) -> np.ndarray:
        """P(figure of bar ``t`` | the evidence of bars < t), (N,): the tempered forward
        filter of the bars heard so far, one transition ahead, times the anticipated
        emission as a mixture over all matches (weights ``exp(-(d - d_min) / (risk_tau *
        median d))``, each match contributing the tempered posterior of its successor bar)
        with a flat part of weight ``risk_floor``. Before any match it is the transition
        model's prediction alone."""
        if self._alpha is None or t != self.K + 1:
            prior = np.exp(self.log_start)
        else:
            prior = self._alpha @ self._expA
        emit = np.full(self.n, 1.0 / self.n)
        m = self._matches(t)
        if m is not None:
            cand, dist = m
            med = _median(dist.tolist()) if dist.size > 1 else 1.0
            w = np.exp(-(dist - dist.min()) / (self.risk_tau * max(med, 1e-9)))
            keep = w > 1e-6 * w.max()
            w = w[keep] / w[keep].sum()
            z = np.array([self._desc[i + 1][2] for i, k in zip(cand, keep, strict=True) if k])
            z = z / self._temperature()
            e = np.exp(z - z.max(axis=1, keepdims=True))
            e /= e.sum(axis=1, keepdims=True)
            emit = (1.0 - self.risk_floor) * (w @ e) + self.risk_floor * emit
        p = prior * emit
        tot = p.sum()
        return p / tot if tot > 0 and np.isfinite(tot) else np.full(self.n, 1.0 / self.n)

    def _risk_choice(self, t: int, allowed: np.ndarray) -> int:
        """The allowed figure with the least expected assessment penalty under
        :meth:`predictive` (ties go to the more probable figure)."""
        p = self.predictive(t)
        r = self._pen @ p - 1e-9 * p
        return int(np.argmin(np.where(allowed, r, np.inf)))

    # ------------------------------------------------------------------ commit
    def commit(
        self, t: int, force: int | None = None, meter_mask: np.ndarray | None = None
    ) -> Commit:
        """Decide the figure of bar ``t`` (once; a second call returns the same commit).

        ``meter_mask`` (N,) bool, optional: the figures danced in bar ``t``'s meter
        (multi-meter models). When bar ``t`` is unheard its anticipated emission and the
        least-expected-penalty choice keep to them (if the transition model allows any);
        a heard bar's emission already carries the meter (the engine penalises it). When
        no successor of bar ``t - 1``'s figure is danced in that meter (the music changed
        meter, or the last figure was chosen before the meter was known), bar ``t``
        starts afresh from the start distribution, as after a dead end. A forced figure
        is not restricted."""
        if t in self.committed and self.last_commit is not None and self.last_commit.bar == t:
            return self.last_commit
        if t in self.committed:
            raise ParameterError(f"bar {t} is already committed")
        self.last_refusal = None
        if meter_mask is not None:
            meter_mask = np.asarray(meter_mask, bool)
        prev, fresh, allowed = self._successors(t, meter_mask)
        pref = allowed
        if meter_mask is not None and (allowed & meter_mask).any():
            pref = allowed & meter_mask

        if force is not None:
            if 0 <= force < self.n and allowed[force]:
                return self._record(Commit(t, int(force), "forced", self.K, False))
            self.counts["refused"] += 1
            self.last_refusal = (
                f"figure {force} after {prev}: transition not allowed by the model"
                if 0 <= force < self.n
                else f"figure index {force} out of range"
            )

        if self.K < t and self.commit_rule == "risk" and self.mode != "likely":
            # an unheard bar: least expected penalty (no provisional lattice needed)
            self.counts["anticipated"] += 1
            lb, w = self.anticipated_emission(t)
            state = self._risk_choice(t, pref)
            if self.mode == "exchangeable":
                state = exchange_draw(state, lb, self.groups, pref, self.rng)
            return self._record(Commit(t, state, "risk", self.K, True, w))

        # evidence through K', with an anticipated step for bar t if unobserved
        anticipated = False
        w = 0.0
        phi = self._phi
        extra_psi: dict[int, np.ndarray] = {}
        extra_phi: dict[int, np.ndarray] = {}
        logbs: dict[int, np.ndarray] = {}
        end = self.K
        if self.K < t:
            phi, w = self._provisional_steps(t, meter_mask, logbs, extra_psi, extra_phi)
            end = t
            anticipated = True
            self.counts["anticipated"] += 1
        state, how = self._lattice_choice(
            t, end, (prev, fresh, pref), phi, extra_psi, extra_phi, logbs
        )
        if self.mode == "exchangeable":
            state = exchange_draw(state, self._lb_of(t, logbs), self.groups, pref, self.rng)
        if fresh and t > 0 and prev is None and self.committed:
            how = "restart"
        return self._record(Commit(t, state, how, self.K, anticipated, w))

    def _successors(
        self, t: int, meter_mask: np.ndarray | None = None
    ) -> tuple[int | None, bool, np.ndarray]:
        """(the figure of bar t - 1 or None, whether bar ``t`` starts afresh (start of a
        lattice, no predecessor, a dead end: no allowed successor, or no allowed successor
        in the bar's meter ``meter_mask``: restart from pi, bar t - 1 not followed), the
        figures allowed in bar ``t`` (N,) bool)."""
        prev = self.committed.get(t - 1)
        fresh = t <= self._base or prev is None  # start of a lattice: no predecessor to follow
        if not fresh and not self.allowed[prev].any():
            self.counts["dead_end"] += 1  # no allowed successor: restart from pi
            fresh = True
        elif not fresh and meter_mask is not None and meter_mask.any():
            if not (self.allowed[prev] & meter_mask).any():
                self.counts["meter_restart"] += 1  # stuck in another meter: restart from pi
                prev, fresh = None, True
        allowed = self.allowed[prev] if not fresh else np.isfinite(self.log_start)
        return prev, fresh, allowed

    def _provisional_steps(
        self,
        t: int,
        meter_mask: np.ndarray | None,
        logbs: dict[int, np.ndarray],
        extra_psi: dict[int, np.ndarray],
        extra_phi: dict[int, np.ndarray],
    ) -> tuple[np.ndarray | None, float]:
        """Provisional lattice steps for the unobserved bars K+1 .. t (filling ``logbs``,
        ``extra_psi``, ``extra_phi``): bars before t (normally none: engines observe every
        bar) get flat evidence, bar t the anticipated emission. Returns (phi at bar t, the
        anticipated emission's confidence weight). The random state is restored."""
        w = 0.0
        phi = self._phi
        rng_state = self.rng.bit_generator.state
        for b in range(max(self.K + 1, self._base), t + 1):
            if b == t:
                lb, w = self.anticipated_emission(t)
                if meter_mask is not None:
                    lb = np.where(meter_mask, lb, lb - METER_PENALTY)
            else:
                lb = np.zeros(self.n)
            logbs[b] = lb
            if phi is None:
                phi = self.log_start + lb
                extra_psi[b] = np.zeros(self.n, dtype=int)
            elif self.mode == "likely":
                phi, extra_psi[b] = likely_step(phi, self.log_trans, lb, self.rng)
            else:
                phi, extra_psi[b] = viterbi_step(phi, self.log_trans, lb)
            extra_phi[b] = phi
        # provisional steps must not consume the randomness of the real lattice
        self.rng.bit_generator.state = rng_state
        return phi, w

    def _lb_of(self, b: int, logbs: dict[int, np.ndarray]) -> np.ndarray:
        return logbs[b] if b in logbs else self._logb[b]

    def _lattice_choice(
        self,
        t: int,
        end: int,
        successors: tuple[int | None, bool, np.ndarray],
        phi: np.ndarray | None,
        extra_psi: dict[int, np.ndarray],
        extra_phi: dict[int, np.ndarray],
        logbs: dict[int, np.ndarray],
    ) -> tuple[int, str]:
        """(figure, how) of bar ``t`` from the lattice through bar ``end``: the best path's,
        or, when that path does not follow the committed figure of bar t - 1 (or is not
        allowed, or not in the preferred set: the allowed figures of the bar's meter), the
        best allowed one ("constrained"). ``successors``: (figure of bar t - 1, fresh,
        the preferred figures)."""
        prev, fresh, allowed = successors
        first = t if fresh else t - 1
        first = max(first, self._base)
        path = self._backtrack(end, first, phi=phi, extra_psi=extra_psi)
        state = int(path[t - first])
        if not fresh and (path[0] != prev or not allowed[state]):
            seq = [self._lb_of(b, logbs) for b in range(t, end + 1)]
            if self.recover_rule == "filter":
                phi_t = extra_phi[t] if t in extra_phi else self._phis[t]
                beta = np.zeros(self.n)
                for b in range(end, t, -1):
                    beta = np.max(self.log_trans + (self._lb_of(b, logbs) + beta)[None, :], axis=1)
                sc = np.where(allowed, phi_t + beta, -np.inf)
                return int(np.argmax(sc)), "constrained"
            return int(
                constrained_best(prev, self.log_start, self.log_trans, seq)[0]
            ), "constrained"
        if fresh and not allowed[state]:
            seq = [self._lb_of(b, logbs) for b in range(t, end + 1)]
            return int(
                constrained_best(None, self.log_start, self.log_trans, seq)[0]
            ), "constrained"
        return state, "path"

    def _record(self, c: Commit) -> Commit:
        self.committed[c.bar] = c.state
        self.last_commit = c
        self.counts[c.how] += 1
        return c
