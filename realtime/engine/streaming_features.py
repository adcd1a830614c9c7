"""Bar features and measure-model scores computed per block (:class:`StreamingBarScorer`),
so a bar's emission scores cost only a few frames of work when the bar ends; and the bar
descriptor the decoder's anticipation uses (:func:`bar_descriptor`)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from learn2dance.realtime.beats.frontend import rfft_rows
from learn2dance.realtime.beats.kernels import row_ranges
from learn2dance.realtime.choreography.feature_kernels import (
    dct_basis,
    deltas,
    static_from_spectrum,
    window_frames,
)


@njit(cache=True)
def forward_frames(
    a: np.ndarray,
    ll: np.ndarray,
    fresh: bool,
    log_start: np.ndarray,
    trans: np.ndarray,
    emis: np.ndarray,
    lo: int,
    hi: int,
) -> None:
    """Fold the emission rows ``emis[n % len(emis)]`` (each (N, S)), n = lo..hi-1, into the
    rescaled forward state of N measure models, in place: ``a`` (N, S) the scaled forward
    variables, ``ll`` (N,) their log scale (``fresh``: the first row starts them from
    ``log_start`` (N, S)); ``trans`` (N, S, S) the transition matrices. The forward
    recursion of :meth:`~learn2dance.realtime.choreography.scoring.MeasureScorer.score_bars`
    (-inf stays -inf; a model that cannot explain a frame ends as NaN, scored -inf)."""
    cap = emis.shape[0]
    n_mod, n_st = a.shape
    p = np.empty(n_st)
    for n in range(lo, hi):
        e = emis[n % cap]
        for m in range(n_mod):
            for k in range(n_st):
                if fresh:
                    p[k] = log_start[m, k] + e[m, k]
                else:
                    acc = 0.0
                    for j in range(n_st):
                        acc += a[m, j] * trans[m, j, k]
                    p[k] = np.log(acc) + e[m, k]
            mx = p[0]  # the maximum, NaN if any is (as numpy's max)
            for k in range(1, n_st):
                if np.isnan(mx):
                    break
                if np.isnan(p[k]) or p[k] > mx:
                    mx = p[k]
            for k in range(n_st):
                a[m, k] = np.exp(p[k] - mx)
            ll[m] = mx if fresh else ll[m] + mx
        fresh = False


def bar_descriptor(F: np.ndarray) -> np.ndarray:
    """Bar descriptor for anticipation: mean and std of the CSCC frames (2 D,)."""
    if F.shape[0] == 0:
        return np.zeros(2 * F.shape[1])
    return np.concatenate([F.mean(axis=0), F.std(axis=0)])


def streams(scorer: Any) -> bool:
    """Whether ``scorer`` can be streamed: it has ``normalise``, ``frame_log_emissions``
    and ``log_transmat`` (the model's :class:`MeasureScorer`); other scorers are scored
    at the bar end."""
    return scorer is not None and all(
        hasattr(scorer, a) for a in ("normalise", "frame_log_emissions", "log_transmat")
    )


class StaticFrames:
    """CSCC static frames (:func:`~learn2dance.realtime.choreography.cscc._static`, the
    same formula) through preallocated buffers: the windowed frames in a zero-padded
    buffer, pocketfft's real FFT into a given array, then one compiled call for the
    filterbank, log and DCT (:mod:`~learn2dance.realtime.choreography.feature_kernels`),
    ``batch`` frames at a time."""

    def __init__(self, settings: Any, batch: int = 32) -> None:
        from learn2dance.realtime.choreography import cscc as fx

        self.batch = int(batch)
        self.n_ceps = int(settings.n_ceps)
        self.half = settings.win_length // 2
        self.window = np.ascontiguousarray(fx._hann(settings.win_length), dtype=np.float64)
        self.b0, b1, wt = fx._filterbank_band(settings.sample_rate, settings.n_fft)
        self.weights = np.ascontiguousarray(np.asarray(wt, dtype=np.float64).T)  # (60, bins)
        self.lo, self.hi = row_ranges(self.weights)
        self.basis = dct_basis(self.weights.shape[0], self.n_ceps)
        self.eps = float(fx._EPS)
        self._buf = np.zeros((self.batch, settings.n_fft))  # columns >= win stay zero
        self._spec = np.zeros((self.batch, settings.n_fft // 2 + 1), np.complex128)
        self._power = np.zeros(self.weights.shape[1])

    def static(self, seg: np.ndarray, centres: np.ndarray) -> np.ndarray:
        """Static frames (len(centres), n_ceps) centred on the sample indices ``centres``
        of ``seg`` (samples outside it are zero)."""
        y = np.ascontiguousarray(seg, dtype=np.float64)
        starts = np.ascontiguousarray(centres, dtype=np.int64) - self.half
        out = np.empty((starts.size, self.n_ceps))
        for i in range(0, starts.size, self.batch):
            k = min(self.batch, starts.size - i)
            window_frames(y, starts[i : i + k], self.window, self._buf)
            spec = rfft_rows(self._buf[:k], self._spec[:k])
            static_from_spectrum(
                spec,
                self.b0,
                self.lo,
                self.hi,
                self.weights,
                self.eps,
                self.basis,
                out[i : i + k],
                self._power,
            )
        return out


class StreamingBarScorer:
    """CSCC frames and measure-model forward variables computed **per block**, so that a
    bar's emission scores cost only a few frames of work when the bar ends.

    Same maths as training: static CSCC frames come from ``features._static`` on the
    absolute frame grid (frame n centred on sample ``n * hop``), Δ/Δ² from
    ``features._with_deltas``, exactly as :func:`~learn2dance.realtime.choreography.cscc.bar_cscc`
    does; the forward recursion is the rescaled one of
    :meth:`~learn2dance.realtime.choreography.scoring.MeasureScorer.score_bars`. A frame's 36 features are
    final once its window and the 2 x 2 regression frames after it have arrived; the
    (at most ~6) frames at the end of a bar that are not final yet are computed from the
    audio available, as ``bar_cscc`` does with a short segment.

    Works with a scorer that has ``normalise``, ``frame_log_emissions``,
    ``log_startprob`` and ``log_transmat`` (the model's :class:`MeasureScorer`); for any
    other ``score`` callable the engine falls back to ``bar_cscc`` + ``score`` at bar end.
    """

    def __init__(self, scorer: Any, settings: Any, ring_frames: int = 4096, batch: int = 8) -> None:
        from learn2dance.realtime.choreography import cscc as fx

        self.batch = max(1, int(batch))
        self.fx = fx
        self.sc = scorer
        self.st = settings
        self.hop = settings.hop_length
        self.half = settings.win_length // 2
        self.k = 2 * fx.DELTA_WIDTH
        self.cap = int(ring_frames)
        nc = settings.n_ceps
        self._static = np.zeros((self.cap, nc))
        self._feat = np.zeros((self.cap, 3 * nc))
        self._emis: np.ndarray | None = None
        self._trans = np.ascontiguousarray(np.exp(np.asarray(scorer.log_transmat, float)))
        self._log_start = np.ascontiguousarray(scorer.log_startprob, dtype=float)
        self._frames = StaticFrames(settings)
        #: per-frame log-emissions of raw features: compiled where the scorer has it
        self._emissions = getattr(scorer, "raw_frame_log_emissions", self._numpy_emissions)
        self.n_static = 0  # static frames computed: 0..n_static-1
        self.n_final = 0  # frames whose full features (and emissions) are final
        self._bar_lo: int | None = None
        self._fw: tuple[np.ndarray, np.ndarray] | None = None  # (a (N,S), ll (N,))
        self._fw_next = 0  # next frame to fold into the forward state

    def frame_of(self, t_s: float) -> int:
        """First frame whose centre is at or after time t_s."""
        return int(np.ceil(t_s * self.st.sample_rate / self.hop - 1e-9))

    def push(
        self, hist: Callable[[int, int], tuple[np.ndarray, int]], written: int, flush: bool = False
    ) -> None:
        """Compute the frames completed by the audio written so far (absolute samples):
        in batches of ``batch`` frames (per-call overhead dominates); all of them with
        ``flush`` (the block before a bar end: the bar-end block then only computes the
        bar's last frames)."""
        last = (written - self.half) // self.hop  # newest frame whose window is complete
        if last + 1 - self.n_static >= (1 if flush else self.batch):
            self._compute_static(hist, self.n_static, last + 1)
            self.n_static = last + 1
        fin = self.n_static - self.k  # frames < fin have all their regression context
        if fin > self.n_final:
            lo = self.n_final
            self._finalise(lo, fin)
            self.n_final = fin
            self._advance_forward()

    def _compute_static(self, hist: Any, a: int, b: int) -> None:
        s0 = a * self.hop - self.half
        seg, s_at = hist(s0, b * self.hop + self.half)
        centres = np.arange(a, b) * self.hop - s_at
        st = self._frames.static(seg, centres)
        idx = np.arange(a, b) % self.cap
        self._static[idx] = st

    def _deltas(self, a: int, b: int, n_avail: int) -> np.ndarray:
        """Full features of frames a..b-1 from statics [a-k, min(b+k, n_avail))."""
        lo = max(0, a - self.k)
        hi = min(b + self.k, n_avail)
        ext = np.arange(lo, hi)
        c = self._static[ext % self.cap]
        full = np.empty((c.shape[0], 3 * c.shape[1]))
        deltas(c, self.fx.DELTA_WIDTH, np.empty_like(c), full)
        return full[a - lo : b - lo]

    def _numpy_emissions(self, feats: np.ndarray) -> np.ndarray:
        """Per-frame log-emissions (n, N, S) of raw features by the scorer's numpy
        formulas (a scorer without the compiled ``raw_frame_log_emissions``)."""
        return self.sc.frame_log_emissions(self.sc.normalise(feats))

    def _finalise(self, a: int, b: int) -> None:
        feats = self._deltas(a, b, self.n_static)
        idx = np.arange(a, b) % self.cap
        self._feat[idx] = feats
        e = self._emissions(feats)  # (n, N, S)
        if self._emis is None:
            self._emis = np.zeros((self.cap,) + e.shape[1:])
        self._emis[idx] = e

    def _forward(self, fw: Any, emis: np.ndarray, lo: int, hi: int) -> Any:
        """The forward state ``fw`` ((a, ll) or None: none yet) after the emission rows
        ``emis[n % len(emis)]``, n = lo..hi-1 (:func:`forward_frames`; a new state)."""
        if hi <= lo:
            return fw
        if fw is None:
            a, ll = np.empty(emis.shape[1:]), np.empty(emis.shape[1])
        else:
            a, ll = fw[0].copy(), fw[1].copy()
        emis = np.ascontiguousarray(emis, dtype=float)  # one compiled signature
        forward_frames(a, ll, fw is None, self._log_start, self._trans, emis, int(lo), int(hi))
        return a, ll

    def begin_bar(self, t_s: float) -> None:
        """A bar starts at time t_s: restart its forward state (replaying final frames)."""
        lo = self.frame_of(t_s)
        if lo == self._bar_lo:
            return
        self._bar_lo = lo
        self._fw = None
        self._fw_next = lo
        self._advance_forward()

    def _advance_forward(self) -> None:
        if self._bar_lo is None or self._emis is None:
            return
        lo0 = max(self._fw_next, self.n_final - self.cap + 1)
        if lo0 < self.n_final:
            self._fw = self._forward(self._fw, self._emis, lo0, self.n_final)
            self._fw_next = self.n_final

    def score_span(self, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray] | None:
        """Scores (N,) and features of a past span ``[t0, t1)`` from the frames kept in
        the ring (broadcast mode's re-grid, :mod:`.regrid`): the forward recursion over
        its final frames, and over the ones not final yet (at most the regression
        context) from the statics there are. The current bar's state is not touched.
        None when the span has no frame in the ring."""
        lo = max(self.frame_of(max(t0, 0.0)), self.n_final - self.cap + 1, 0)
        hi = min(max(self.frame_of(t1), lo + 1), self.n_static)
        if self._emis is None or hi <= lo:
            return None
        fin = min(hi, self.n_final)
        feats = self._feat[np.arange(lo, fin) % self.cap]
        emis = self._emis[np.arange(lo, fin) % self.cap]
        if hi > fin:
            tail = self._deltas(max(fin, lo), hi, self.n_static)
            feats = np.vstack([feats, tail])
            emis = np.concatenate([emis, self._emissions(tail)])
        a, ll = self._forward(None, emis, 0, emis.shape[0])
        with np.errstate(divide="ignore"):
            score = ll + np.log(a.sum(axis=1))
        score[~np.isfinite(score)] = -np.inf
        return score, feats

    def end_bar(
        self, t_end: float, hist: Any, written: int
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Scores (N,) and the bar's features (frames, 36) for the bar [start, t_end).
        None when the bar has no frame yet."""
        lo = self._bar_lo
        if lo is None:
            return None
        hi = max(self.frame_of(t_end), lo + 1)
        if hi - lo > self.cap // 2:
            return None
        # one static pass over the frames completed since the last push *and* the bar's
        # frames not final yet (statics from the audio there is, zero beyond); only the
        # completed ones count as final (push recomputes the others later)
        last = (written - self.half) // self.hop
        need = hi + self.k
        top = max(last + 1, need)
        if top > self.n_static:
            self._compute_static(hist, self.n_static, top)
        self.n_static = max(self.n_static, last + 1)
        fin = self.n_static - self.k
        n_avail = max(top, self.n_static)
        pre: tuple[int, np.ndarray, np.ndarray] | None = None  # (first frame, feats, emis)
        if fin > self.n_final:
            # the newly final frames and the bar's tail in one Δ/Δ² + emission pass: the
            # final ones' regression context lies below n_static either way, so they are
            # exactly what _finalise gives; rows from fin on are the provisional tail
            f0 = self.n_final
            b = max(fin, hi)
            feats = self._deltas(f0, b, n_avail)
            e_all = self._emissions(feats)
            nf = fin - f0
            idx = np.arange(f0, fin) % self.cap
            self._feat[idx] = feats[:nf]
            if self._emis is None:
                self._emis = np.zeros((self.cap,) + e_all.shape[1:])
            self._emis[idx] = e_all[:nf]
            pre = (fin, feats[nf:], e_all[nf:])
            self.n_final = fin
            self._advance_forward()
        fw = self._fw
        nxt = self._fw_next
        if nxt > hi:  # the forward ran past the bar end (audio ahead of the clock): replay
            fw = self._forward(None, self._emis, lo, hi)
            nxt = hi
        tail0 = max(nxt, lo)
        tail_f = None
        if tail0 < hi:
            if pre is not None and pre[0] <= tail0 and hi <= pre[0] + pre[1].shape[0]:
                tail_f = pre[1][tail0 - pre[0] : hi - pre[0]]
                e_tail = pre[2][tail0 - pre[0] : hi - pre[0]]
            else:
                tail_f = self._deltas(tail0, hi, n_avail)
                e_tail = self._emissions(tail_f)
            fw = self._forward(fw, e_tail, 0, e_tail.shape[0])
        if fw is None:
            return None
        a, ll = fw
        with np.errstate(divide="ignore"):
            score = ll + np.log(a.sum(axis=1))
        score[~np.isfinite(score)] = -np.inf
        n_fin = max(0, min(hi, nxt) - lo)
        feats = self._feat[np.arange(lo, lo + n_fin) % self.cap]
        if tail_f is not None:
            feats = np.vstack([feats, tail_f])
        return score, feats


def warm_up(scorer: Any, settings: Any, sample_rate: int) -> None:
    """Run the bar-end code once on a throwaway scorer (first-call costs: FFT plans,
    lazy imports) so the first real bar is not the slowest block of the show."""
    try:
        z = np.zeros(int(1.5 * sample_rate), np.float32)
        tmp = StreamingBarScorer(scorer, settings, ring_frames=256)

        def seg(a: int, b: int) -> tuple[np.ndarray, int]:
            a = max(a, 0)
            return z[a : max(a, min(b, z.size))], a

        tmp.push(seg, z.size)
        tmp.begin_bar(0.1)
        tmp.end_bar(1.2, seg, z.size)
    except Exception:  # noqa: BLE001 - a warm-up must never stop the show
        pass
