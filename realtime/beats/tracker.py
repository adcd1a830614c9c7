"""Causal beat and bar tracking for live audio.

Method (live, :class:`BeatTracker`)
-----------------------------------
1. **Front end** (:class:`~learn2dance.realtime.beats.frontend.OnsetFrontend`): any block size
   is re-blocked to a fixed hop of ``round(sr / 100)`` samples (about 10 ms); per hop a
   Hann window of 2048 samples (1024 below 32 kHz) gives a 48-band log-mel spectrum, its
   half-wave-rectified flux (onset strength), a bass (30-180 Hz) energy flux, a 12-bin
   chroma vector and a silence flag (window RMS below -60 dBFS).
2. **Beat activation**, from the flux divided by the typical peak level (median of the
   per-second maxima of the last 6 s). Default (``activation="learned"``): a small MLP on
   the last 9 frames of 16-band flux (:mod:`~learn2dance.realtime.beats.activation`,
   trained by ``learn2dance.offline.training.beat_activation``) gives how likely the frame is a
   beat, so a kick or snare on the beat counts for more than an off-beat hi-hat. The
   hand-made one (``activation="flux"``) squashes the broadband flux to
   ``a = x^3 / (x^3 + 0.86^3)``.
3. **Beat filter**: a madmom-style bar-pointer state space over (beat period, phase)
   (Krebs, Böck, Widmer 2015), tempo change allowed at beat boundaries, run *forward
   only* (a normalised forward filter). Two tempo terms, as log-densities per second of
   audio: a log-normal prior around 110 BPM and an autocorrelation comb over the last
   6 s of activation (:func:`comb_loglik`, refreshed every 25 frames). A beat is
   emitted when the most probable state has just passed phase 0, or has hopped across
   it to another phase hypothesis (then the beat is reported up to half a period late);
   its time is the frame of phase 0. A tiny uniform mixing (1e-9 per frame) lets the
   filter re-lock after tempo jumps; it is kept tiny because the floor it leaves under
   every dead hypothesis (``mix / n_states``, -29 nats) is the log-odds a competing tempo
   or metrical level must make up before the tracker switches to it.
4. **Bar filter**: a forward filter over (meter, position) states, one step per beat.
   Evidence per beat: bass-onset accent and overall onset accent at the beat (for "this
   beat is a downbeat"), harmonic change (chroma cosine distance between the beat segment
   that ends and the previous one, for "the previous beat was a downbeat"); features are
   z-scored over recent beats. **Meter estimation** (``meter=None``): the filter runs
   the meters 2, 3 and 4 side by side and reports the one with the largest posterior
   mass (switching only when another meter holds twice the mass); meter 2 carries a small
   per-beat penalty because 4/4 music with accents on beats 1 and 3 looks like 2/4.
5. **Silence** (window RMS below -60 dBFS before the first sound, or for longer than
   ``gap_bridge_s`` = 1.2 s; a shorter quiet stretch after sound, such as the digital
   silence between the clicks of a click track or a pause, counts as sound but carries
   no beat evidence: the filter predicts through it): no observation update
   (the filter only predicts, tempo is held); after ``hold_s`` of quiet the phase is
   progressively forgotten (tempo kept), no beat is emitted in a quiet frame and tracking
   resumes when sound returns.

Latency: a beat is emitted on the analysis frame that completes at the beat's audio time
plus :attr:`BeatTracker.latency_s` (the front end's analysis delay), plus the wait until
the end of the block in which that frame completes; a phase correction can date a beat
back by up to 0.2 of a period (0.5 for a beat emitted after a hop across phase 0).
``reported_s`` is the audio time at the end of that block (when
:meth:`BeatTracker.process` returns it).
Predictions (``next_beat_s``, ``next_downbeat_s``, :meth:`BeatTracker.predict`) look
one beat and up to one bar ahead.

The offline (look-ahead) mode over a whole file is :mod:`~learn2dance.realtime.beats.offline`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from learn2dance.realtime.beats.activation import LearnedActivation, default_path
from learn2dance.realtime.beats.frontend import (
    ONSET_DELAY_FRAMES,
    BeatStateSpace,
    OnsetFrontend,
    feed_block,
)
from learn2dance.realtime.beats.kernels import (
    MODE_EVIDENCE,
    MODE_FORGET,
    MODE_PREDICT,
    beat_confidence,
    beat_filter_step,
    comb_loglik_into,
    comb_weights,
)
from learn2dance.realtime.errors import ParameterError

__all__ = [
    "BeatEvent",
    "BeatTracker",
    "downbeats_to_bars",
    "irregular_interval",
    "make_activation",
    "tempo_prior_from_bars",
    "tempo_prior_kwargs",
]

_METERS = (2, 3, 4)
#: per-beat log bias per meter in auto mode (see module docstring)
_METER_BIAS = {2: -0.15, 3: 0.0, 4: 0.0}
#: the reported meter changes when another holds this many times its posterior mass
_METER_SWITCH = 2.0


def _probability(x: float, name: str) -> float:
    """``x`` as a float in [0, 1] (else ``ParameterError``)."""
    if not 0.0 <= x <= 1.0:
        raise ParameterError(f"BeatTracker: {name} must be in [0, 1], got {x}")
    return float(x)


def _candidate_meters(meters: Any, where: str) -> tuple[int, ...]:
    """The meters estimated among when the meter is not given (default 2, 3, 4)."""
    if meters is None:
        return _METERS
    try:
        ms = tuple(sorted({int(m) for m in meters}))
    except (TypeError, ValueError):
        ms = ()
    if not ms or any(m not in _METERS for m in ms):
        raise ParameterError(
            f"{where}: meters must be a non-empty subset of 2, 3, 4, got {meters!r}"
        )
    return ms


_W_BASS, _W_LOUD, _W_HARM = 1.0, 0.5, 1.0
#: a beat interval outside [1 / this, this] x the interval before it is irregular (the bar
#: filter's re-alignment is then ``bar_realign_irregular``)
_IRREGULAR_RATIO = 1.5


def irregular_interval(last: float, cur: float) -> bool:
    """Is beat interval ``cur`` irregular after ``last`` (outside [1 / 1.5, 1.5] x it; never
    when there is no previous interval, ``last`` <= 0)?"""
    r = _IRREGULAR_RATIO
    return bool(last > 0 and not last / r <= cur <= r * last)


_FIRST_BEAT_S = 1.0  # seconds of sound before the first beat is emitted
_MAX_BAR_WAIT_S = 0.05  # the longest wait for a beat's own bar evidence
_ACT_C, _ACT_P = 0.86, 3.0  # activation half point (x peak level) and steepness


@dataclass
class BeatEvent:
    """One tracked beat. Times in seconds of audio (from the sample counter)."""

    index: int  #: running beat count since start / reset
    time_s: float  #: audio time of the beat
    position: int  #: position in the bar, 1 = downbeat
    confidence: float  #: 0..1, posterior mass near the chosen phase and tempo
    tempo_bpm: float
    reported_s: float  #: audio time when the tracker emitted it (end of that block)
    next_beat_s: float  #: predicted time of the next beat
    next_downbeat_s: float  #: predicted time of the next downbeat (after this beat)


_ACT_CACHE: dict[str, dict] = {}


def make_activation(activation: str | Path, sample_rate: int = 44100) -> LearnedActivation | None:
    """``"learned"`` (the shipped weights for ``sample_rate``), ``"flux"`` (the hand-made
    activation: None) or the path of a weights ``.npz``; each file is read once per
    process."""
    if activation == "flux":
        return None
    path = str(default_path(sample_rate) if activation == "learned" else activation)
    if path not in _ACT_CACHE:
        if not Path(path).is_file():
            raise ParameterError(
                f"activation must be 'learned', 'flux' or a weights .npz; no file {path}"
            )
        _ACT_CACHE[path] = LearnedActivation.load(path).weights()
    return LearnedActivation(_ACT_CACHE[path])


def _activation(x: float) -> float:
    """Flux relative to the recent peak level -> beat activation in (0.01, 0.99).

    ``a = x^p / (x^p + c^p)``; with the beat filter's ``obs_lambda`` = 16 a frame favours
    "beat" over "no beat" when ``x > c * 15^(-1/p)`` = 0.35 of the typical beat peak, so
    off-beat onsets at half the peak level argue against doubling the tempo.
    """
    xp = x**_ACT_P
    a = xp / (xp + _ACT_C**_ACT_P)
    return min(0.99, max(0.01, a))


class _PeakLevel:
    """Typical onset-strength peak: median of the per-second maxima of the last 6 s
    (non-silent frames only); the running maximum until the first second is complete."""

    def __init__(self, fps: float, n_seg: int = 6) -> None:
        self.seg_len = int(round(fps))
        self.ring = np.zeros(n_seg)
        self.reset()

    def reset(self) -> None:
        self.ring[:] = 0.0
        self.count = 0  # completed segments
        self.cur_max = 0.0
        self.cur_n = 0
        self.level = 0.0

    def update(self, x: float) -> float:
        """Feed one (non-silent) frame's flux; returns x / level."""
        if x > self.cur_max:
            self.cur_max = x
        self.cur_n += 1
        if self.cur_n >= self.seg_len:
            self.ring[self.count % self.ring.size] = self.cur_max
            self.count += 1
            self.cur_max = 0.0
            self.cur_n = 0
            k = min(self.count, self.ring.size)
            self.level = float(np.median(self.ring[:k]))
        return x / max(self.current, 1e-6)

    @property
    def current(self) -> float:
        """The level ``update`` divides by."""
        return self.level if self.count > 0 else self.cur_max


class _RunningZ:
    """Exponential running mean / variance with bias correction (alpha per update)."""

    def __init__(self, alpha: float = 0.08) -> None:
        self.alpha = alpha
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self.m = 0.0
        self.v = 0.0
        self.w = 0.0

    def z(self, x: float) -> float:
        """z-score of x against the stats so far, then update with x. 0 for the first 2."""
        out = 0.0
        if self.n >= 2 and self.w > 0:
            mean = self.m / self.w
            var = max(self.v / self.w - mean * mean, 1e-12)
            out = (x - mean) / np.sqrt(var + 1e-6 * (mean * mean + 1e-12))
        a = self.alpha
        self.m = (1 - a) * self.m + a * x
        self.v = (1 - a) * self.v + a * x * x
        self.w = (1 - a) * self.w + a
        self.n += 1
        return float(min(3.0, max(-3.0, out)))


class _BarFilter:
    """Forward filter over (meter, position) states, one step per beat (at most 9 states:
    plain Python floats, cheaper than numpy calls on arrays this small)."""

    def __init__(
        self,
        meters: tuple[int, ...],
        *,
        eps: float = 0.02,
        switch: float = 0.002,
        hold_ratio: float = 3.0,
        eps_irregular: float | None = None,
    ) -> None:
        self.meters = tuple(meters)
        self.m_of = [m for m in self.meters for _ in range(m)]
        self.p_of = [p for m in self.meters for p in range(m)]
        self.n = len(self.m_of)
        # the states of each meter, and the deterministic successor (position + 1 within
        # the same meter)
        self.states_of: dict[int, list[int]] = {}
        for i, m in enumerate(self.m_of):
            self.states_of.setdefault(m, []).append(i)
        self.succ = [
            self.states_of[m][(p + 1) % m] for m, p in zip(self.m_of, self.p_of, strict=True)
        ]
        self.eps, self.switch = eps, switch
        #: the re-alignment probability after an irregular beat interval (a beat the beat
        #: filter skipped or inserted moves the bar phase); ``eps`` after a regular one
        self.eps_irregular = eps if eps_irregular is None else eps_irregular
        #: the reported bar position counts on (1, 2, 3, 1, ...) until another
        #: alignment holds this many times its belief (hysteresis: two near-equal
        #: alignments otherwise alternate beat by beat, each swap an irregular bar)
        self.hold_ratio = float(hold_ratio)
        self.auto = len(self.meters) > 1
        self.bias = [_METER_BIAS[m] if self.auto else 0.0 for m in self.m_of]
        # downbeat evidence goes to position 0, "the previous beat was one" to position 1
        self._down_now = [p == 0 for p in self.p_of]
        self._down_prev = [(p - 1) % m == 0 for m, p in zip(self.m_of, self.p_of, strict=True)]
        self.post = [1.0 / self.n] * self.n
        self.prior = list(self.post)
        self.meter = 4 if 4 in self.meters else self.meters[0]
        self._last: tuple[int, int] | None = None  # (meter, 0-based position) last reported

    def marg(self, p: list[float]) -> dict[int, float]:
        return {m: sum(p[i] for i in idx) for m, idx in self.states_of.items()}

    def advance(self, irregular: bool = False) -> None:
        """Predict the next beat's state (call when a beat is emitted; ``irregular``: the
        interval to it was not about one beat period)."""
        pr = [0.0] * self.n
        for i, j in enumerate(self.succ):
            pr[j] += self.post[i]
        mm = self.marg(pr)
        e, sw, n = self.eps_irregular if irregular else self.eps, self.switch, self.n
        pr = [(1 - e) * v + e * (mm[m] / m) for v, m in zip(pr, self.m_of, strict=True)]
        pr = [(1 - sw) * v + sw / n for v in pr]
        tot = sum(pr)
        self.prior = [v / tot for v in pr]
        self.post = list(self.prior)

    def position(self, same_beat: bool = False) -> tuple[int, int]:
        """(meter, 1-based position) of the current beat from the current belief
        (``same_beat``: again for the beat last asked about, after its evidence)."""
        mm = self.marg(self.post)
        best = max(mm, key=mm.get)
        if best != self.meter and mm[best] > _METER_SWITCH * mm.get(self.meter, 0.0):
            self.meter = best
        ps = [self.post[i] for i in self.states_of[self.meter]]
        p = ps.index(max(ps))
        # counting on from the last position wins unless another alignment holds
        # hold_ratio times its belief: a tie (no evidence yet, e.g. the first beats, or
        # identical clicks) keeps counting instead of reporting position 1 at every beat,
        # and two near-equal alignments do not alternate beat by beat
        if self._last is not None and self._last[0] == self.meter:
            c = (self._last[1] + (0 if same_beat else 1)) % self.meter
            if ps[p] <= self.hold_ratio * ps[c] * (1.0 + 1e-6):
                p = c
        self._last = (self.meter, p)
        return self.meter, p + 1

    def update(self, down_now: float, down_prev: float) -> None:
        """Evidence: log-LR that the current beat / the previous beat is a downbeat."""
        ll = [
            b + (down_now if a else 0.0) + (down_prev if c else 0.0)
            for b, a, c in zip(self.bias, self._down_now, self._down_prev, strict=True)
        ]
        top = max(ll)
        p = [q * math.exp(v - top) for q, v in zip(self.post, ll, strict=True)]
        tot = sum(p)
        self.post = [v / tot for v in p]


def comb_loglik(x: np.ndarray, ss: BeatStateSpace, strength: float) -> np.ndarray:
    """Tempo evidence from a stretch of beat activation, shape (n_tempi,), in nats per
    frame (0 for the best tempo, negative elsewhere).

    The autocorrelation of ``x`` (unbiased, normalised) is scored with a comb over 4
    multiples of each beat period (weights 1/k, the maximum within +-1 lag), BTrack-style
    (Davies & Plumbley 2007); the score difference is weighted by ``8 * strength`` nats
    per second.
    """
    n = x.shape[0]
    ll = np.zeros(ss.n_tempi)
    if n >= 8:
        r = np.empty(_comb_lags(ss))
        scale = strength / ss.fps * 8.0
        comb_loglik_into(np.array(x, np.float64), ss.intervals.astype(np.int64), scale, r, ll)
    return ll


def _comb_lags(ss: BeatStateSpace) -> int:
    """The autocorrelation lags the comb reads: up to 4 of the longest period, + 1."""
    return 4 * int(ss.intervals[-1]) + 3


def _check_settings(
    sample_rate: int,
    meter: int | None,
    channels: int,
    bpm_range: tuple[float, float],
    tempo_prior_bpm: float,
    tempo_prior_octaves: float,
) -> None:
    """Raise :class:`ParameterError` for settings :class:`BeatTracker` cannot run with."""
    min_bpm, max_bpm = bpm_range
    if not (8000 <= int(sample_rate) <= 192000):
        raise ParameterError(f"BeatTracker: sample_rate must be 8000..192000 Hz, got {sample_rate}")
    if channels < 1:
        raise ParameterError(f"BeatTracker: channels must be >= 1, got {channels}")
    if not (20.0 <= min_bpm < max_bpm <= 400.0):
        raise ParameterError(
            f"BeatTracker: need 20 <= min_bpm < max_bpm <= 400, got {min_bpm}, {max_bpm}"
        )
    if meter is not None and meter not in _METERS:
        raise ParameterError(f"BeatTracker: meter must be None, 2, 3 or 4, got {meter}")
    if not (tempo_prior_octaves > 0 and min_bpm <= tempo_prior_bpm <= max_bpm):
        raise ParameterError(
            "BeatTracker: need tempo_prior_octaves > 0 and min_bpm <= tempo_prior_bpm <= "
            f"max_bpm, got {tempo_prior_octaves}, {tempo_prior_bpm}"
        )


class BeatTracker:
    """Causal beat, bar and tempo tracker (one stage of the live engine).

    Parameters
    ----------
    sample_rate : Hz (tested at 22050, 44100, 48000; 8000..192000 accepted)
    meter : beats per bar if known (e.g. 3 for waltz), None = estimate among 2, 3, 4
    channels : 1 (blocks (n,) or (n, 1)) or more (blocks (n, channels), averaged)
    min_bpm, max_bpm : tempo range of the search (beats per minute, default 55..215)
    transition_lambda : tempo-change stiffness per beat (higher = steadier, default 60)
    tempo_prior_bpm : centre of the log-normal tempo prior (default 110 BPM)
    tempo_prior_octaves : its standard deviation in octaves (default 0.8; the live engine
        narrows it around the tempo a dance model was trained on, see ``tempo_prior_for``)
    hold_s : seconds of silence during which the beat phase is held before it is
        progressively forgotten (tempo is always held), default 2.0
    gap_bridge_s : a quiet stretch (window below -60 dBFS) shorter than this counts as
        sound (warm-up, activation level, comb) with no beat evidence, not as silence
        (default 1.2 s, longer than the beat period at 55 BPM), so music with digital
        silence between its beats is tracked
    mix : uniform mixing per frame that lets the filter re-lock on a new tempo or metrical
        level (default 1e-9). ``log(mix / n_states)`` is the log-odds a competing
        hypothesis must gain before the tracker follows it: at 1e-5 (-20 nats) the comb term
        and a few off-beat onsets made it up within 1-2 s and the tracker flipped between
        metrical levels; at 1e-9 (-29 nats) it holds its level unless the evidence persists
    comb_strength, comb_window_s : weight (nats per second per unit of comb score) and
        length (s) of the autocorrelation tempo evidence (default 6.0 s; 0 disables). The
        default strength depends on the activation: 1.0 with the learned one (it re-locks
        faster on the synthetic tracks than 2.0), 2.0 with the hand-made one (where 1.0 put
        the syncopated synthetic track off-beat)
    meters : with ``meter=None``, the meters estimated among (default 2, 3, 4; the live
        engine passes a multi-meter model's meters); also after ``set_meter(None)``
    switch_ratio : > 1 follows the current beat hypothesis until the global best one
        holds this many times more posterior mass; 1.0 (default) follows the global best
        state (the hysteresis did not change results on synthetic tracks and costs ~60 us
        per frame)
    activation : ``"learned"`` (default: the shipped MLP on the band flux,
        ``beat_activation.LearnedActivation``), ``"flux"`` (the hand-made activation of the
        broadband flux) or the path of a weights ``.npz`` trained with
        ``python -m learn2dance.offline.training.beat_activation``
    downbeats : None (default: the bar filter weighs hand-made accents: bass, onset,
        harmonic change), ``"network"`` (also the beat network's downbeat evidence, the
        shipped ``beat_network.npz``: its front end and GRU run beside the classic front
        end, and at each beat ``downbeat_weight x log(p(downbeat) / p(beat))`` over the
        network frames within one frame of the beat is added to the accents, scaled by
        ``accent_weight``) or the path of another network ``.npz``. The beats themselves
        are the same with or without it.
    bar_realign : probability per beat that the bar phase moves (the bar filter's
        re-alignment, default 0.02)
    bar_realign_irregular : the same after a beat whose interval to the previous beat is
        outside [1/1.5, 1.5] x the interval before it (a beat skipped or inserted by the
        beat filter, or a jump of metrical level), default None = ``bar_realign``. The hybrid tracker
        (``factory.HYBRID_SETTINGS``) uses 0.002 and 0.3: the bar phase holds for the bars
        of a steady piece and moves when the beats do
    bar_wait_s : how long after a beat the tracker waits for that beat's own bar evidence
        (the accents and the network frames completed by then) before it reports the beat
        with its bar position (default 0: at once, the position predicted from the beats
        before; at most 0.05 s). ``latency_s`` grows by the wait (rounded to frames). The
        hybrid tracker waits 0.01 s (one frame): 28 ms of declared latency

    Attributes: ``latency_s`` (declared analysis latency, s), ``tempo_bpm`` (None until
    the first beat), ``meter``, ``locked`` (True while beats are confident), ``fps``.
    """

    def __init__(
        self,
        sample_rate: int,
        *,
        meter: int | None = None,
        channels: int = 1,
        min_bpm: float = 55.0,
        max_bpm: float = 215.0,
        transition_lambda: float = 60.0,
        tempo_prior_bpm: float = 110.0,
        tempo_prior_octaves: float = 0.8,
        hold_s: float = 2.0,
        gap_bridge_s: float = 1.2,
        mix: float = 1e-9,
        switch_ratio: float = 1.0,
        comb_strength: float | None = None,
        comb_window_s: float = 6.0,
        meters: tuple[int, ...] | None = None,
        activation: str | Path = "learned",
        downbeats: str | Path | None = None,
        downbeat_weight: float = 1.0,
        accent_weight: float = 1.0,
        bar_realign: float = 0.02,
        bar_realign_irregular: float | None = None,
        bar_wait_s: float = 0.0,
    ) -> None:
        self._meters = _candidate_meters(meters, "BeatTracker")
        _check_settings(
            sample_rate, meter, channels, (min_bpm, max_bpm), tempo_prior_bpm, tempo_prior_octaves
        )
        self.sample_rate = int(sample_rate)
        self.channels = int(channels)
        self.hold_s = float(hold_s)
        if not gap_bridge_s >= 0:
            raise ParameterError(f"BeatTracker: gap_bridge_s must be >= 0, got {gap_bridge_s}")
        self.gap_bridge_s = float(gap_bridge_s)
        self.mix = float(mix)
        self._fe = OnsetFrontend(self.sample_rate)
        self.fps = self._fe.fps
        self._bridge_frames = int(round(self.gap_bridge_s * self.fps))
        self._first_beat_frames = _FIRST_BEAT_S * self.fps
        self._forget_frames = self.hold_s * self.fps  # quiet frames before the phase fades
        self._ss = BeatStateSpace(
            self.fps,
            min_bpm=min_bpm,
            max_bpm=max_bpm,
            transition_lambda=transition_lambda,
            tempo_prior_bpm=tempo_prior_bpm,
            tempo_prior_octaves=tempo_prior_octaves,
        )
        if not 0.0 <= bar_wait_s <= _MAX_BAR_WAIT_S:
            raise ParameterError(
                f"BeatTracker: bar_wait_s must be in [0, {_MAX_BAR_WAIT_S}] s, got {bar_wait_s}"
            )
        self._bar_wait = int(round(bar_wait_s * self.fps))  # frames
        # a beat is emitted on the frame that completes ONSET_DELAY_FRAMES after it (and
        # bar_wait_s later with a wait for its own bar evidence)
        self.latency_s = (ONSET_DELAY_FRAMES + self._bar_wait) / self.fps
        self._allocate(comb_window_s)
        self.switch_ratio = float(switch_ratio)
        if comb_strength is None:
            comb_strength = 2.0 if activation == "flux" else 1.0
        self.comb_strength = float(comb_strength)
        self._meter_arg = meter
        self._bar_eps = _probability(bar_realign, "bar_realign")
        self._bar_eps_irr = None
        if bar_realign_irregular is not None:
            self._bar_eps_irr = _probability(bar_realign_irregular, "bar_realign_irregular")
        self._bind_filter()
        self._level = _PeakLevel(self.fps)
        self.activation = activation
        self._act = make_activation(activation, self.sample_rate)
        self._init_downbeats(downbeats, downbeat_weight, accent_weight)
        # two windows of a quiet tone through every stage, then the initial state: the first call
        # of each compiled kernel and the FFT plans happen here, not in the audio callback
        self.reset()
        self.process(0.01 * np.sin(np.arange(2 * self._fe.n, dtype=np.float32)))
        self.reset()

    def _init_downbeats(self, downbeats, weight: float, accent_weight: float) -> None:
        """The network's downbeat evidence for the bar filter (``downbeats``: None = the
        hand-weighted accents only, ``"network"`` = the shipped network, or a weights
        ``.npz``)."""
        #: weight of the network's log(p(downbeat) / p(beat)) and of the accent z-scores
        self.downbeat_weight, self.accent_weight = float(weight), float(accent_weight)
        self._dnet = None
        # frames after a beat at which its bar evidence is read (50 ms with the network:
        # the network frames centred within one frame of the beat have completed)
        self._bar_delay = 3
        if downbeats is None:
            return
        from learn2dance.realtime.beats.downbeat_net import NetworkDownbeats

        self._dnet = NetworkDownbeats(self._fe, None if str(downbeats) == "network" else downbeats)
        self._bar_delay = 5

    def _allocate(self, comb_window_s: float) -> None:
        """The filter's and the feature rings' buffers (no allocation per frame)."""
        ss = self._ss
        self._init_fwd = ss.initial()
        self._fwd = self._init_fwd.copy()
        self._new = np.empty_like(self._fwd)
        self._tn = np.empty(ss.n_tempi)  # the compiled filter step's scratch
        self._first, self._last = ss.first.astype(np.int64), ss.last.astype(np.int64)
        self._intervals = ss.intervals.astype(np.int64)
        self._beat_idx = ss.beat_idx.astype(np.int64)
        # per-state phase fraction, period and phase as Python numbers (beat emission)
        self._frac_l, self._tau_l = ss.frac_of.tolist(), ss.tau_of.tolist()
        self._phase_l = ss.phase_of.tolist()
        self._acf_ring = np.zeros(int(round(comb_window_s * self.fps)))
        self._comb_every = 25
        self._comb_w = np.ones(ss.n_states)
        # comb_weights' scratch: the ring unrolled, the autocorrelation, the log-weights
        self._comb_scratch = (
            np.zeros(self._acf_ring.size),
            np.zeros(_comb_lags(ss)),
            np.zeros(ss.n_tempi),
        )
        self._koff = np.arange(-2, 3)
        self._poff = np.arange(-2, 3)
        self._buf = np.zeros(4096, np.float32)
        self._hist = 64  # ring of per-frame features for the bar accents
        self._odf_ring = np.zeros(self._hist)
        self._bass_ring = np.zeros(self._hist)
        self._chroma_acc = np.zeros(12)

    def _bind_filter(self) -> None:
        """The beat filter step's fixed arguments (``kernels.beat_filter_step`` after
        ``fwd, new, mode, act``; the arrays are updated in place)."""
        ss = self._ss
        self._filter_args = (
            self._first, self._last, ss.trans, ss.frame_prior, self._comb_w, self._tn,
            self._beat_idx, float(ss.obs_lambda), self._intervals, self._init_fwd,
            float(self.mix),
        )  # fmt: skip

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Restore the state right after construction (keeps the meter setting)."""
        self._fe.reset()
        if self._dnet is not None:
            self._dnet.reset()
        self._fwd[:] = self._init_fwd
        self._level.reset()
        if self._act is not None:
            self._act.reset()
        self._silent_frames = 0  # consecutive frames of (bridged) silence
        self._quiet_frames = 0  # consecutive frames below the silence level
        self._sound_frames = 0
        self._last_frac = 0.0
        self._last_beat_frame = -(10**9)
        self._last_ibi = 0.0  # frames from the last beat but one to the last beat
        self._beat_count = 0
        self._best = int(np.argmax(self._fwd))
        self._track = -1
        self._acf_ring[:] = 0.0
        self._acf_n = 0
        self._comb_w[:] = 1.0
        self._comb_pending = False
        self._events: list[BeatEvent] = []
        self._block_end_s = 0.0
        self._odf_ring[:] = 0.0
        self._bass_ring[:] = 0.0
        self._chroma_acc[:] = 0.0
        self._seg_prev: np.ndarray | None = None
        self._pending: tuple[int, float] | None = None  # (frame to update at, beat frame)
        # a beat waiting for its own bar evidence: (index, beat frame, confidence, bpm)
        self._held: tuple[int, int, float, float] | None = None
        self._z_bass, self._z_loud, self._z_harm = _RunningZ(), _RunningZ(), _RunningZ()
        self._h_prev = 0.0
        meters = self._meters if self._meter_arg is None else (self._meter_arg,)
        self._bar = self._new_bar(meters)
        self._position = 0  # position (1-based) of the last emitted beat, 0 = none yet
        self._conf = 0.0
        self.tempo_bpm: float | None = None
        self.locked = False

    def _new_bar(self, meters: tuple[int, ...]) -> _BarFilter:
        return _BarFilter(meters, eps=self._bar_eps, eps_irregular=self._bar_eps_irr)

    @property
    def meter(self) -> int:
        return int(self._bar.meter)

    @property
    def meters(self) -> tuple[int, ...]:
        """The meters the bar filter follows (one when the meter is given)."""
        return tuple(self._bar.meters)

    def set_meter(self, meter: int | None) -> None:
        """Fix the meter (2, 3, 4) or return to estimation (None); keeps beat tracking."""
        if meter is not None and meter not in _METERS:
            raise ParameterError(f"set_meter: meter must be None, 2, 3 or 4, got {meter}")
        self._meter_arg = meter
        old_pos = self._position
        self._bar = self._new_bar(self._meters if meter is None else (meter,))
        if old_pos > 0 and meter is not None:
            post = [0.3 / self._bar.n] * self._bar.n
            post[(old_pos - 1) % meter] += 0.7
            self._bar.post = [v / sum(post) for v in post]

    def tempo_hint(self, bpm: float) -> None:
        """Bias the beat filter towards ``bpm`` (e.g. the tempo a model was trained on)."""
        if not (np.isfinite(bpm) and bpm > 0):
            raise ParameterError(f"tempo_hint: bpm must be a positive number, got {bpm}")
        lp = np.log2(self._ss.bpm_of_tempo / float(bpm)) / 0.08
        w = np.exp(-0.5 * lp**2)[self._ss.tempo_of]
        f = self._fwd * (0.05 + w)
        self._fwd[:] = f / f.sum()

    def predict(self) -> tuple[float, float]:
        """(next beat, next downbeat) audio times (s) predicted from the current state."""
        ss, fe = self._ss, self._fe
        b = self._best
        tau = int(ss.tau_of[b])
        ph = int(ss.phase_of[b])
        t_now = fe.frames - 1
        ahead = tau - ph if ph > 0 else tau
        nb = fe.frame_time(t_now + ahead)
        m = self.meter
        last = self._position + (self._held is not None)  # a held beat counts
        up = (last % m) + 1 if last > 0 else 1
        k = (m - up + 1) % m
        return float(nb), float(nb + k * tau / self.fps)

    # ---------------------------------------------------------------- process
    def process(self, block: np.ndarray) -> list[BeatEvent]:
        """Feed one block, shape (n,) or (n, channels), float (int16/int32 are scaled).

        Non-finite samples become 0, samples are clipped to [-1, 1]. Returns the beats
        whose analysis frame completed inside this block (possibly empty).
        """
        self._events = []
        feed_block(block, self.channels, "BeatTracker", self._buf, self._push)
        self._block_end_s = self._fe.end_s
        for e in self._events:
            e.reported_s = self._block_end_s
        return self._events

    def _push(self, buf: np.ndarray) -> None:
        self._fe.push(buf, self._on_frame)

    def _on_frame(self, t: int) -> None:
        fe = self._fe
        h = t % self._hist
        self._odf_ring[h] = fe.odf
        self._bass_ring[h] = fe.bass
        if self._dnet is not None:
            self._dnet.on_frame(t)
        # quiet before the first sound, or longer than the bridge, is silence
        self._quiet_frames = self._quiet_frames + 1 if fe.silent else 0
        if self._quiet_frames <= self._bridge_frames and (self._sound_frames or not fe.silent):
            act = self._observe()
            # a bridged quiet frame carries no beat evidence either way: the filter
            # predicts through it (a pause in the music must not argue against the
            # beats that continue through it), but it counts as sound
            mode = MODE_PREDICT if fe.silent else MODE_EVIDENCE
        else:
            # silence: no observation; after hold_s the phase is forgotten progressively
            # (time constant 1 s), the tempo kept
            self._silent_frames += 1
            act = 1.0 / self.fps
            mode = MODE_FORGET if self._quiet_frames > self._forget_frames else MODE_PREDICT
        fwd, new = self._fwd, self._new
        best = beat_filter_step(fwd, new, mode, act, *self._filter_args)
        self._fwd, self._new = new, fwd
        if self._comb_pending:  # the new comb weights apply from the next prediction on
            self._comb_pending = False
            self._update_comb()
        best = self._follow(new) if self.switch_ratio > 1.0 else best
        self._best = best
        # --- pending bar update (accents of a beat, a few frames after it)
        if self._pending is not None and t >= self._pending[0]:
            self._bar_update(t)
        self._maybe_emit(t, best)

    def _observe(self) -> float:
        """A frame with sound (or a bridged quiet one): activation level, comb ring and
        the chroma of the beat segment; returns the beat activation."""
        fe = self._fe
        self._silent_frames = 0
        self._sound_frames += 1
        xr = self._level.update(fe.odf)
        if self._act is not None:
            act = self._act(fe.bands, self._level.current)
        else:
            act = _activation(xr)
        if self.comb_strength > 0:
            self._acf_ring[self._acf_n % self._acf_ring.size] = act
            self._acf_n += 1
            if self._acf_n % self._comb_every == 0 and self._acf_n >= self._acf_ring.size // 3:
                self._comb_pending = True
        self._chroma_acc += fe.chroma
        return act

    def _maybe_emit(self, t: int, best: int) -> None:
        """Beat emission: when the best state has just passed phase 0 and no beat came in
        the last 0.6 periods (a phase correction may date the beat a few frames back), or
        when it hopped across phase 0 to another phase hypothesis past 0.2: that beat is
        still emitted, dated to its phase-0 frame, not skipped."""
        frac = self._frac_l[best]
        wrapped = self._last_frac > 0.6 and frac < 0.5
        self._last_frac = frac
        if (
            (frac < 0.2 or wrapped)
            and self._quiet_frames == 0  # never a beat in a quiet frame
            and self._sound_frames >= self._first_beat_frames  # sound before the first beat
        ):
            beat_frame = t - self._phase_l[best]
            if beat_frame - self._last_beat_frame >= 0.6 * self._tau_l[best]:
                self._emit(beat_frame, best, t)

    def _update_comb(self) -> None:
        """Refresh the comb tempo weights from the activation ring (compiled:
        ``kernels.comb_weights``, the arithmetic of :func:`comb_loglik`)."""
        L = self._acf_ring.size
        n = min(self._acf_n, L)
        comb_weights(
            self._acf_ring, self._acf_n % L, n, self._first, self._intervals,
            self.comb_strength / self.fps * 8.0, *self._comb_scratch, self._comb_w,
        )  # fmt: skip

    def _region(self, p: np.ndarray, s: int, advance: bool) -> tuple[int, float]:
        """Best state and probability mass in the neighbourhood of state ``s`` (tempo
        +-2 intervals, phase +-2 frames at the same phase fraction), one frame ahead if
        ``advance``."""
        ss = self._ss
        k = int(ss.tempo_of[s])
        ph = int(ss.phase_of[s]) + (1 if advance else 0)
        frac = ph / ss.tau_of[s]
        ks = np.clip(k + self._koff, 0, ss.n_tempi - 1)
        taus = ss.intervals[ks]
        phs = np.rint(frac * taus).astype(np.intp)
        idx = ss.first[ks][:, None] + (phs[:, None] + self._poff[None, :]) % taus[:, None]
        v = p[idx]
        j = int(np.argmax(v))
        return int(idx.flat[j]), float(v.sum())

    def _follow(self, p: np.ndarray) -> int:
        """The state the tracker follows: the best state near the previous one, unless the
        global best region holds ``switch_ratio`` times more mass (hysteresis against
        flipping between competing tempo / phase hypotheses)."""
        g = int(np.argmax(p))
        if self._track < 0:
            self._track = g
            return g
        loc, m_loc = self._region(p, self._track, True)
        g2, m_g = self._region(p, g, False)
        self._track = g if m_g > self.switch_ratio * m_loc else loc
        return self._track

    def _emit(self, beat_frame: int, best: int, t: int) -> None:
        """A beat at ``beat_frame`` (found at frame ``t``): the beat filter's tempo and
        confidence, the bar filter's prediction; reported now, or with ``bar_wait_s``
        once its own bar evidence up to ``bar_wait_s`` after it has arrived."""
        ss = self._ss
        if self._pending is not None:
            self._bar_update(beat_frame)
        fwd = self._fwd
        # confidence: mass within 8% of the phase and tempo of the best state
        conf, bpm = beat_confidence(fwd, ss.frac_of, ss.tau_of, best, self.fps)
        self._conf = conf
        self.tempo_bpm = bpm
        self.locked = conf > 0.3
        # bar position: harmonic change at the previous beat boundary, then predict
        seg = self._chroma_acc / max(float(np.linalg.norm(self._chroma_acc)), 1e-9)
        hchange = 0.0
        if self._seg_prev is not None:
            hchange = 1.0 - float(np.dot(seg, self._seg_prev))
        self._seg_prev = seg
        self._chroma_acc[:] = 0.0
        self._h_prev = self._z_harm.z(hchange) if self._beat_count >= 1 else 0.0
        if self._beat_count > 0:
            # a beat skipped or inserted by the beat filter (an interval unlike the one
            # before) may move the bar phase
            ibi_f = float(beat_frame - self._last_beat_frame)
            self._bar.advance(irregular_interval(self._last_ibi, ibi_f))
            self._last_ibi = ibi_f
        beat = (self._beat_count, beat_frame, conf, bpm)
        self._beat_count += 1
        self._last_beat_frame = beat_frame
        self._pending = (beat_frame + (self._bar_wait or self._bar_delay), float(beat_frame))
        if not self._bar_wait:
            self._report(*beat)
            return
        self._held = beat
        if t >= self._pending[0]:
            self._bar_update(t)

    def _report(self, index: int, beat_frame: int, conf: float, bpm: float) -> None:
        """The beat's event, at the bar filter's current position."""
        m, pos = self._bar.position()
        self._position = pos
        ibi = 60.0 / bpm
        t_s = self._fe.frame_time(beat_frame)
        k = m - pos + 1
        self._events.append(
            BeatEvent(
                index=index,
                time_s=float(t_s),
                position=int(pos),
                confidence=min(1.0, conf),
                tempo_bpm=bpm,
                reported_s=0.0,
                next_beat_s=float(t_s + ibi),
                next_downbeat_s=float(t_s + k * ibi),
            )
        )

    def _accent_evidence(self, t: int) -> tuple[int, float, float] | None:
        """The pending beat's frame and its classic accent evidence for the bar filter:
        ``(beat frame, downbeat evidence, previous-harmony evidence)``; None when the
        beat's frames are no longer in the rings. Clears the pending beat."""
        bf = int(self._pending[1])
        self._pending = None
        idx = [(bf + j) % self._hist for j in range(-2, 3) if t - self._hist < bf + j <= t]
        if not idx:
            return None
        zb = self._z_bass.z(float(self._bass_ring[idx].max()))
        zl = self._z_loud.z(float(self._odf_ring[idx].max()))
        return bf, _W_BASS * zb + _W_LOUD * zl, _W_HARM * self._h_prev

    def _bar_evidence(self, t: int) -> bool:
        """The pending beat's accents (and the network's evidence) into the bar filter;
        False when its frames are no longer in the rings."""
        ev = self._accent_evidence(t)
        if ev is None:
            return False
        bf, down, prev = ev
        if self._dnet is not None:
            a = self.accent_weight
            down = a * down + self.downbeat_weight * self._dnet.evidence(self._fe.frame_time(bf))
            prev *= a
        self._bar.update(down, prev)
        return True

    def _bar_update(self, t: int) -> None:
        """The pending beat's bar evidence into the bar filter; a beat held for it
        (``bar_wait_s``) is reported after it, otherwise the reported beat's position is
        revised in place (the hysteresis counts from it)."""
        applied = self._bar_evidence(t)
        if self._held is None:
            if applied:
                self._bar.position(same_beat=True)
            return
        held, self._held = self._held, None
        self._report(*held)


# ---------------------------------------------------------------------- tempo priors and bars
def tempo_prior_from_bars(
    bar_durations_s: np.ndarray,
    meters: np.ndarray | int,
    *,
    min_octaves: float = 0.3,
    beat_intervals_s: np.ndarray | None = None,
) -> dict[str, float] | None:
    """The tempo a dance model was trained at, as a tracker prior.

    The beat tempi are ``60 / interval`` of ``beat_intervals_s`` when given (a corpus's
    labelled beats: exact even where a figure splits a bar), else ``60 * meter /
    duration`` of the bars. Returns ``{"median", "p10", "p90", "prior_bpm",
    "prior_octaves", "n"}`` (BPM; ``prior_octaves`` = 1.5 x a robust standard deviation
    of log2 tempo, the interquartile range / 1.349, at least ``min_octaves``, at most 0.8 =
    the default prior; ``n`` = how many bars or beat intervals were used), or None without a
    usable value. A waltz model trained at ~87 BPM then makes the tracker prefer waltz
    tempo over the double tempo the default prior (110 BPM, 0.8 octave) often picks.
    """
    if beat_intervals_s is not None and np.size(beat_intervals_s):
        iv = np.asarray(beat_intervals_s, float).ravel()
        ok = np.isfinite(iv) & (iv > 0.1) & (iv < 4.0)
        bpm = 60.0 / iv[ok]
    else:
        d = np.asarray(bar_durations_s, float).ravel()
        m = np.broadcast_to(np.asarray(meters, float), d.shape)
        ok = np.isfinite(d) & (d > 0.2) & (d < 20.0) & np.isfinite(m) & (m > 0)
        bpm = 60.0 * m[ok] / d[ok]
    bpm = bpm[(bpm >= 20.0) & (bpm <= 400.0)]
    if bpm.size == 0:
        return None
    q25, q75 = np.percentile(np.log2(bpm), [25, 75])
    sd = float(q75 - q25) / 1.349
    return {
        "median": round(float(np.median(bpm)), 3),
        "p10": round(float(np.percentile(bpm, 10)), 3),
        "p90": round(float(np.percentile(bpm, 90)), 3),
        "prior_bpm": round(float(np.median(bpm)), 3),
        "prior_octaves": round(float(np.clip(1.5 * sd, min_octaves, 0.8)), 3),
        "n": int(bpm.size),
    }


def tempo_prior_kwargs(prior: tuple[float, float] | None) -> dict[str, float]:
    """``(BPM, octaves)`` (e.g. ``DanceModel.tempo_prior``) -> the ``tempo_prior_bpm`` /
    ``tempo_prior_octaves`` arguments of :class:`BeatTracker` and :func:`track_offline`,
    the centre kept inside the default tempo range; ``{}`` (the generic prior) for None."""
    if prior is None:
        return {}
    return {
        "tempo_prior_bpm": float(np.clip(prior[0], 56.0, 214.0)),
        "tempo_prior_octaves": float(prior[1]),
    }


def downbeats_to_bars(downbeats: np.ndarray, duration_s: float | None = None) -> np.ndarray:
    """Bar start times -> boundaries (T+1,): one median bar length is appended, capped at
    the audio end (the rule of both ``l2d synth`` and the live engine's look-ahead)."""
    d = np.asarray(downbeats, float)
    if d.size < 2:
        return d
    end = d[-1] + float(np.median(np.diff(d)))
    if duration_s is not None:
        end = min(end, float(duration_s))
    return np.append(d, end) if end > d[-1] + 1e-3 else d
