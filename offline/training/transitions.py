"""Figure transition model F (Section III-A-3): an n-gram over bar units plus a start
distribution.

- ``P(d_t = l_j | d_{t-1..t-n+1})`` by relative frequency over the training pieces' bar
  unit sequences (each piece is one sentence; n-grams never cross pieces). Default n = 2,
  the paper's bigram; the decoders use the bigram (``log_A``), and for n > 2
  :meth:`NGramModel.expanded` provides an equivalent first-order state space of histories.
- **Unseen transitions are impossible** by default (log probability -inf): a figure that
  never follows a history in training never follows it in synthesis (the paper's rule).
  ``smoothing = alpha > 0`` adds alpha pseudo-counts to every (history, next) pair instead.
- **No dead ends.** A unit with no observed successor (it only ever ends a piece) gets the
  start distribution as its successor distribution ("the dance starts over"); so every
  row of A has at least one allowed successor and a path of any length exists.
- **Start distribution.** Counts of the first unit of each piece, plus ``start_alpha``
  (default 1) pseudo-counts for every unit that *begins* a figure (a one-bar figure or
  part 1 of a multi-bar one): a test piece may begin with any figure, never in the middle
  of a multi-bar figure, and common openings are preferred. ``start_alpha = 0`` gives the
  pure relative frequencies.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from learn2dance.offline.corpus.format import split_unit_label
from learn2dance.realtime.errors import ParameterError


def _log(x: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.log(x)


@dataclass
class NGramModel:
    """A fitted n-gram over ``labels``.

    Attributes (after :meth:`fit`): ``counts_`` {history tuple: Counter(next)},
    ``bigram_counts_`` (N, N), ``start_counts_`` (N,), ``log_A_`` (N, N),
    ``log_start_`` (N,), ``dead_ends_`` (labels that got the start distribution).
    """

    labels: list[str]
    n: int = 2
    smoothing: float = 0.0
    start_alpha: float = 1.0
    counts_: dict[tuple[int, ...], Counter] = field(default_factory=dict)
    bigram_counts_: np.ndarray | None = None
    start_counts_: np.ndarray | None = None
    log_A_: np.ndarray | None = None
    log_start_: np.ndarray | None = None
    dead_ends_: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not isinstance(self.n, int) or self.n < 2:
            raise ParameterError(f"n-gram order must be an int >= 2, got {self.n!r}")
        if self.smoothing < 0 or self.start_alpha < 0:
            raise ParameterError("smoothing and start_alpha must be >= 0")
        if len(set(self.labels)) != len(self.labels) or not self.labels:
            raise ParameterError("labels must be a non-empty list of distinct strings")
        self._index = {lab: i for i, lab in enumerate(self.labels)}

    def fit(self, sequences: list[list[str]]) -> NGramModel:
        """Count n-grams in ``sequences`` (one list of bar unit labels per piece)."""
        n_lab = len(self.labels)
        big = np.zeros((n_lab, n_lab))
        start = np.zeros(n_lab)
        counts: dict[tuple[int, ...], Counter] = {}
        for seq in sequences:
            try:
                ids = [self._index[s] for s in seq]
            except KeyError as e:
                raise ParameterError(f"label {e.args[0]!r} is not in the model's labels") from e
            if not ids:
                continue
            start[ids[0]] += 1
            for a, b in zip(ids[:-1], ids[1:], strict=False):
                big[a, b] += 1
            for k in range(self.n - 1, len(ids)):
                hist = tuple(ids[k - self.n + 1 : k])
                counts.setdefault(hist, Counter())[ids[k]] += 1
        self.counts_ = counts
        self.bigram_counts_ = big
        self.start_counts_ = start
        begins = np.array([split_unit_label(lab)[1] == 0 for lab in self.labels], float)
        sc = start + self.start_alpha * begins
        if sc.sum() == 0:
            sc = np.ones(n_lab)
        p_start = sc / sc.sum()
        a = big + self.smoothing
        dead = a.sum(1) == 0
        a[dead] = p_start[None, :] if dead.any() else a[dead]
        a = a / a.sum(1, keepdims=True)
        self.dead_ends_ = [self.labels[i] for i in np.nonzero(dead)[0]]
        self.log_A_ = _log(a)
        self.log_start_ = _log(p_start)
        return self

    # ------------------------------------------------------------------ queries
    def _fitted(self) -> None:
        if self.log_A_ is None:
            raise ParameterError("NGramModel is not fitted; call fit() first")

    def allowed(self, prev: str, nxt: str) -> bool:
        """Whether the bigram allows ``prev -> nxt``."""
        self._fitted()
        return bool(np.isfinite(self.log_A_[self._index[prev], self._index[nxt]]))

    def expanded(self) -> dict[str, Any]:
        """First-order expansion of the n-gram for the decoders (n >= 2).

        States are the (n-1)-label histories seen in training plus, for each label, the
        short history ``(label,)`` used at the start of a piece. Returns ``{"states":
        list of tuples of label indices, "state_label": (N',) int (last label of each
        state), "log_A": (N', N'), "log_start": (N',)}``. Unseen continuations are -inf;
        a history with no observed continuation backs off to the bigram of its last label
        (so no state dead-ends). For n = 2 this is the bigram itself.
        """
        self._fitted()
        n_lab = len(self.labels)
        if self.n == 2:
            return {
                "states": [(i,) for i in range(n_lab)],
                "state_label": np.arange(n_lab),
                "log_A": self.log_A_.copy(),
                "log_start": self.log_start_.copy(),
            }
        hists = sorted(self.counts_)
        states: list[tuple[int, ...]] = [(i,) for i in range(n_lab)] + hists
        index = {s: k for k, s in enumerate(states)}
        m = len(states)
        la = np.full((m, m), -np.inf)
        for k, s in enumerate(states):
            c = self.counts_.get(s) if len(s) == self.n - 1 else None
            if c and self.smoothing == 0:
                tot = sum(c.values())
                nxt = {j: v / tot for j, v in c.items()}
            else:  # short history or no continuation: back off to the bigram of s[-1]
                nxt = {j: float(np.exp(self.log_A_[s[-1], j])) for j in range(n_lab)}
                nxt = {j: p for j, p in nxt.items() if p > 0}
            for j, p in nxt.items():
                ns = (s + (j,))[-(self.n - 1) :]
                while ns not in index:  # history never seen: shorten
                    ns = ns[1:]
                la[k, index[ns]] = np.logaddexp(la[k, index[ns]], np.log(p))
        ls = np.full(m, -np.inf)
        ls[:n_lab] = self.log_start_
        return {
            "states": states,
            "state_label": np.array([s[-1] for s in states]),
            "log_A": la,
            "log_start": ls,
        }

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Arrays for the model directory. For n > 2 also the expanded first-order form
        the decoders use (:meth:`expanded`): ``state_label`` (S,), ``state_log_A`` (S, S),
        ``state_log_start`` (S,)."""
        self._fitted()
        out = {
            "log_A": self.log_A_,
            "log_start": self.log_start_,
            "bigram_counts": self.bigram_counts_,
            "start_counts": self.start_counts_,
        }
        if self.n > 2:
            ex = self.expanded()
            out["state_label"] = np.asarray(ex["state_label"], np.int64)
            out["state_log_A"] = ex["log_A"]
            out["state_log_start"] = ex["log_start"]
        return out

    def summary(self) -> dict[str, Any]:
        self._fitted()
        return {
            "order": self.n,
            "smoothing": self.smoothing,
            "start_alpha": self.start_alpha,
            "n_histories": len(self.counts_),
            # decoding state space: the labels for n = 2, the expanded histories for n > 2
            "n_states": len(self.labels) if self.n == 2 else len(self.expanded()["states"]),
            "allowed_transitions": int(np.isfinite(self.log_A_).sum()),
            "dead_ends": list(self.dead_ends_),
        }
