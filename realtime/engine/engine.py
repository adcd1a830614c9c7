"""The live engine: audio blocks in, beat-locked pose frames out.

Pipeline (one thread, driven by the audio source; see ``docs/live.md``)::

    source.read() -> sanitise (NaN/inf -> 0, clip to [-1, 1]) -> audio history ring
        -> BeatTracker.process(block) -> beats -> bar clock
        -> at each bar end: bar_cscc (the training feature code) -> MeasureScorer
           -> OnlineDecoder.observe -> OnlineDecoder.commit(next bar)
        -> FigureStream.begin_bar(label, duration) ; FigureStream.pose(phase)
        -> PoseFrame at fixed rate (default 60 Hz), stamped k / fps seconds of audio
        -> sinks (avatar, OSC, VMC, BVH recorder ...)

**Time** is the audio sample counter: a block starting at sample ``s`` covers audio time
``[s / sr, (s + n) / sr)``. Pose frame ``k`` is stamped ``k / fps`` and is produced once
the audio clock has passed ``k / fps + pose_delay_s``; the delay (default: the tracker's
declared latency plus one block) lets the beat that starts a bar be reported before the
frame that needs it. It is stated in the stats (``pose_delay_ms``).

**Bar clock (phase lock).** The current bar has a start ``S`` and an expected end ``E``
(the tracker's prediction of the next downbeat, refreshed at every beat). The bar phase
advances each frame by ``(1 - phase) * dt / (E - t)``: it reaches 1 exactly at ``E``, never
jumps and never runs backwards, so a figure's motion spans exactly its bar even when the
tempo drifts (a drift only changes how fast the remaining phase is covered). The rate is
capped at twice the rate of a bar at the current tempo (or of its planned length, if
shorter): a bar cut far short (the hold bar when beats return, a downbeat much earlier
than predicted) ends at the phase it reached and the next bar continues from that pose,
instead of playing the rest of the figure in a frame. Within the bar the clock is also
*beat-locked*: a reported beat at ``t`` that is beat k of the bar (by its time in the bar)
makes the clock aim at phase ``k / meter`` at ``t`` and ``(k + 1) / meter`` at the
tracker's predicted next beat, the same rule, with the beat points as targets before the
bar end. So the figure's beats (and the beat accent of the generated motion,
``--beat-accent``) fall on the music beats, as the offline synthesis warps the bar phase
onto the beats. A downbeat that arrives early ends the bar at the next frame; one within half a beat of ``S`` re-dates ``S`` (used for
the bar's features). At the bar end the bar's CSCC is computed over ``[S, E)`` with
:func:`~learn2dance.realtime.choreography.cscc.bar_cscc` (context samples on both sides, as in
training), scored, observed by the decoder, and the next bar's figure is committed.

**Lost beat lock.** When no beat has been reported for ``max(lost_lock_s, 1.25 bars)`` of audio
(silence, dropout, chaos), the next bars are *hold bars*: the avatar dances the model's
hold figure (a label containing ``HOLD`` if the model has one, else its most likely
start figure) at the last tempo, nothing is decoded, and the decoder restarts from its
start distribution when beats return. Pose frames never stop.

**Replay with look-ahead** (``lookahead >= 1``, file sources only): the file is analysed
before playback exactly as ``l2d synth`` does (offline beat/bar tracking of the whole
file, CSCC of the whole file cut into bars, all bars scored), and the decoder sees, when
it commits bar ``t``, the evidence of bars ``< t + lookahead``. The bar clock then follows
the analysed bar boundaries exactly. With a look-ahead of at least the whole piece the
committed figures equal ``l2d synth``'s (tested).

Queues are bounded: the control queue (``control_queue``), the sinks' own queues; the
engine's logs (figures, bars, timings) are capped (``max_log``).
"""

from __future__ import annotations

import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from learn2dance.realtime.audio.sources import AudioSource
from learn2dance.realtime.beats.tracker import downbeats_to_bars, tempo_prior_kwargs
from learn2dance.realtime.choreography.model import (
    TRACKED_METERS,
    penalty_of_mask,
    trackable_meters,
)
from learn2dance.realtime.choreography.online_decoder import OnlineDecoder, normalise_mode
from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo, Sink
from learn2dance.realtime.errors import L2DError, ModelError, ParameterError
from learn2dance.realtime.motion.figure_models import DEFAULT_BEAT_ACCENT, check_beat_accent

# ============================================================================ protocols


class Tracker(Protocol):
    latency_s: float
    locked: bool

    def process(self, block: np.ndarray) -> list: ...
    def reset(self) -> None: ...
    def set_meter(self, meter: int | None) -> None: ...
    def tempo_hint(self, bpm: float) -> None: ...


class Generator(Protocol):
    """The pose generator. Optional: ``prepare(duration_s)``, called once mid-bar in a
    block without a bar decision, to do the next bar's random draws ahead of time."""

    def begin_bar(self, label: str, *, duration_s: float) -> None: ...
    def set_duration(self, duration_s: float) -> None: ...
    def pose(self, phase: float) -> Any: ...  # .root_pos (3,), .angles (J, 3)


# ============================================================================ model


@dataclass
class LiveModel:
    """What the engine needs from a model directory (an adapter over ``DanceModel``).

    labels : N bar-unit labels; log_trans (N, N); log_start (N,); groups (N, N) bool
    score : bar features (frames, D) -> (N,) log-likelihoods
    features : FeatureSettings (sample rate, hop ...); meter : beats per bar
    figure_models : FigureModels or None (then a generator must be given to the engine)
    """

    labels: list[str]
    log_trans: np.ndarray
    log_start: np.ndarray
    groups: np.ndarray
    score: Any
    features: Any
    meter: int
    figure_models: Any = None
    skeleton: Any = None
    score_bars: Any = None
    source: str = ""
    scorer: Any = None  #: a MeasureScorer (enables per-block streaming scores)
    #: (BPM, octaves) the figures were trained at: the beat tracker's tempo prior
    tempo_prior: tuple[float, float] | None = None
    #: n-gram models (n > 2): decoding state s is the history emitting measure model
    #: ``state_label[s]`` (labels / log_trans / groups / score are then per state, and
    #: ``scorer`` still scores the N measure models); None = states are the labels
    state_label: np.ndarray | None = None
    #: the meters the model was trained in (model.json "meters"; () = just ``meter``)
    meters: tuple[int, ...] = ()
    #: meter -> (N,) bool over the decoding states: the units danced in that meter
    meter_masks: dict[int, np.ndarray] | None = None

    @property
    def tracked_meters(self) -> tuple[int, ...]:
        """The model's meters that the beat tracker can follow (2, 3, 4)."""
        return trackable_meters(self.meters or (self.meter,))

    @property
    def multi_meter(self) -> bool:
        """Trained in several trackable meters (e.g. the demo corpus: 3/4 and 4/4): the
        tracker then estimates the meter among them and each bar is danced with the
        figures of its meter (:meth:`meter_penalty`)."""
        return len(self.tracked_meters) > 1 and bool(self.meter_masks)

    def meter_mask(self, meter: int | None) -> np.ndarray | None:
        """(N,) bool over the decoding states: the units danced in ``meter``. None for
        single-meter models, or a meter with no units."""
        if not self.multi_meter or meter is None:
            return None
        mask = self.meter_masks.get(int(meter))
        return mask if mask is not None and mask.any() else None

    def meter_penalty(self, meter: int | None) -> np.ndarray | None:
        """(N,) offsets added to a bar's log-emissions (:func:`~.model.penalty_of_mask`
        of :meth:`meter_mask`; the rule ``l2d synth`` applies too). None for single-meter
        models, or a meter with no units."""
        return penalty_of_mask(self.meter_mask(meter))

    def tracker_kwargs(self, use_prior: bool = True) -> dict[str, float]:
        """Tempo-prior arguments for ``BeatTracker`` / ``track_offline`` (empty when the
        model has none, or ``use_prior`` is False: the tracker's default prior)."""
        return tempo_prior_kwargs(self.tempo_prior if use_prior else None)

    @property
    def sample_rate(self) -> int:
        return int(self.features.sample_rate)

    @classmethod
    def from_dir(cls, model_dir: str | Path) -> LiveModel:
        """Load a trained model directory (``l2d train``) without the training stack."""
        from learn2dance.realtime.choreography.model import DanceModel

        m = DanceModel.load(model_dir)
        return cls.from_dance_model(m, str(model_dir))

    @classmethod
    def from_dance_model(cls, m: Any, source: str = "") -> LiveModel:
        """Adapter over :class:`learn2dance.realtime.choreography.model.DanceModel`."""
        fm = None
        if getattr(m, "figure_models_meta", None) is not None:
            from learn2dance.realtime.motion.figure_models import FigureModels

            fm = FigureModels.from_model(
                m.figure_models_meta, m.figure_models_arrays, str(Path(source) / "model.json")
            )
        sc = m.scorer
        sl = getattr(m, "state_label", None)
        if sl is None:  # a bigram: the decoding states are the labels
            states: dict[str, Any] = {
                "labels": list(m.labels),
                "log_trans": np.asarray(m.log_A, float),
                "log_start": np.asarray(m.log_start, float),
                "groups": np.asarray(m.groups, dtype=bool),
                "score": sc.score_bar,
                "score_bars": sc.score_bars,
            }
        else:  # an n-gram (n > 2): decode over its expanded histories
            sl = np.asarray(sl, np.intp)
            states = {
                "labels": [m.labels[k] for k in sl],
                "log_trans": np.asarray(m.state_log_A, float),
                "log_start": np.asarray(m.state_log_start, float),
                "groups": np.asarray(m.groups, dtype=bool)[np.ix_(sl, sl)],
                "score": lambda F: sc.score_bar(F)[sl],
                "score_bars": lambda bars: sc.score_bars(bars)[:, sl],
            }
        meters = tuple(int(x) for x in getattr(m, "meters", [m.meter]))
        masks = None
        if hasattr(m, "meter_mask") and len(meters) > 1:
            masks = {}
            for mm in meters:
                lm = np.asarray(m.meter_mask(mm), bool)
                masks[mm] = lm if sl is None else lm[sl]
        return cls(
            **states,
            scorer=sc,
            features=m.features,
            meter=int(m.meter),
            meters=meters,
            meter_masks=masks,
            figure_models=fm,
            skeleton=fm.skeleton if fm is not None else None,
            source=source,
            tempo_prior=getattr(m, "tempo_prior", None),
            state_label=sl,
        )

    def hold_label(self) -> str:
        for lab in self.labels:
            if "HOLD" in lab.upper():
                return lab
        return self.labels[int(np.argmax(self.log_start))]


# ============================================================================ config


@dataclass
class EngineConfig:
    """Engine settings (``l2d live`` options). Times in seconds of audio."""

    mode: str = "best"  #: best | likely | exchangeable
    lag: int = 0  #: bars of delay of the smoothed label stream
    lookahead: int = 0  #: replay only: bars of evidence after the committed bar
    seed: int = 0
    fps: float = 60.0  #: pose frames per second of audio
    pose_delay_s: float | None = None  #: None = tracker latency + one block
    lost_lock_s: float = 2.0  #: no beat for max(this, 1.25 bars) -> hold bars
    history_s: float = 30.0  #: audio kept for bar features
    control_queue: int = 64
    max_log: int = 100_000  #: cap of the figure / bar logs
    anticipate: str = "structure"
    default_bar_s: float = 2.0  #: hold-bar length before any tempo is known
    #: run the pose generator and the sink calls in their own thread (the "pose thread"):
    #: the audio/block path only queues them. Frames are identical either way (the pose
    #: thread executes the same calls in the same order); False runs them inline.
    pose_thread: bool = False
    #: inline (no pose thread): run the pose generation of a newly decided bar (and the
    #: frames after it) at the start of the next block, not in the block of the decision
    defer_bar_poses: bool = True
    pose_queue: int = 256  #: bound of the pose thread's queue (blocks; full = back-pressure)
    #: centre the beat tracker's tempo prior on the tempo the model was trained at
    #: (``--no-model-tempo`` turns it off: the tracker's default 110 BPM / 0.8 octave)
    model_tempo: bool = True
    #: the live beat tracker's activation: "learned" (default), "flux" (hand-made) or a
    #: weights .npz (``--beat-activation``)
    beat_activation: str = "learned"
    #: after ``/l2d/resume`` the avatar blends from the held pose into the dance over this
    #: long (s of audio; 0 = snap back at once)
    resume_blend_s: float = 0.3
    #: the bar clock never runs faster than this many times the rate of a bar at the
    #: current tempo: a bar cut short (a downbeat earlier than predicted) ends where its
    #: phase is and the next figure continues from that pose (2.0 until session 6; 1.5
    #: halved the frames with a joint moving > 10 cm, docs/live.md)
    max_phase_rate: float = 1.5
    #: beat-accent time warp of the generated motion (``figure_models.beat_accent``):
    #: 0 = none; the motion runs at (1 - a)x its speed on each beat, (1 + a)x mid-beat
    beat_accent: float = DEFAULT_BEAT_ACCENT

    def __post_init__(self) -> None:
        self.mode = normalise_mode(self.mode)
        self.beat_accent = check_beat_accent(self.beat_accent)
        if not self.max_phase_rate >= 1.0:
            raise ParameterError(f"max_phase_rate must be >= 1, got {self.max_phase_rate}")
        if not self.resume_blend_s >= 0:
            raise ParameterError(f"resume_blend_s must be >= 0 s, got {self.resume_blend_s}")
        if self.lag < 0:
            raise ParameterError(f"--lag must be >= 0 bars, got {self.lag}")
        if self.lookahead < 0:
            raise ParameterError(f"--lookahead must be >= 0 bars, got {self.lookahead}")
        if not (1.0 <= self.fps <= 480.0):
            raise ParameterError(f"--fps must be in 1..480 frames/s, got {self.fps}")


# ============================================================================ stats


class _Timings:
    """Preallocated ring of durations (ms) with percentile summaries (bounded memory)."""

    def __init__(self, cap: int = 200_000) -> None:
        self._a = np.zeros(cap, dtype=np.float32)
        self.n = 0

    def add(self, ms: float) -> None:
        self._a[self.n % self._a.size] = ms
        self.n += 1

    def summary(self) -> dict[str, float]:
        k = min(self.n, self._a.size)
        if k == 0:
            return {"p50": 0.0, "p99": 0.0, "max": 0.0, "mean": 0.0, "n": 0}
        a = self._a[:k].astype(np.float64)
        return {
            "p50": float(np.percentile(a, 50)),
            "p99": float(np.percentile(a, 99)),
            "max": float(a.max()),
            "mean": float(a.mean()),
            "n": int(self.n),
        }


# ============================================================================ replay analysis


@dataclass
class FileAnalysis:
    """Whole-file analysis for look-ahead replay (what ``l2d synth`` computes).

    bars : (T+1,) bar boundaries (s); beats (B,), positions (B,); log_b (T, N);
    descriptors (T, D)"""

    bars: np.ndarray
    beats: np.ndarray
    positions: np.ndarray
    log_b: np.ndarray
    descriptors: np.ndarray
    tempo_bpm: float
    meter: int = 0  #: the meter tracked (the model's, or estimated among its meters)


def analyse_file(
    y: np.ndarray, sr: int, model: LiveModel, *, model_tempo: bool = True
) -> FileAnalysis:
    """Track beats and bars offline, cut the whole-file CSCC into bars, score every bar:
    the analysis ``l2d synth`` does (``track_offline`` with the model meter, downbeats to
    boundaries, bars ending after the audio dropped, ``cscc`` + ``bar_features``), so both
    see the same bars and the same emission scores."""
    from learn2dance.realtime.beats.tracker import track_offline
    from learn2dance.realtime.choreography.cscc import bar_features, cscc, frame_times

    duration = y.shape[0] / sr
    if model.multi_meter:  # estimated among the model's meters, as l2d synth does
        ob = track_offline(
            y, sr, meter=None, meters=model.tracked_meters, **model.tracker_kwargs(model_tempo)
        )
    else:
        meter = model.meter if model.meter in TRACKED_METERS else None
        ob = track_offline(y, sr, meter=meter, **model.tracker_kwargs(model_tempo))
    bars = downbeats_to_bars(np.asarray(ob.downbeats, float), duration)
    bars = bars[bars <= duration + 0.05]
    if bars.size < 2:
        raise L2DError(f"{model.source}: no complete bar found in the audio")
    F = cscc(y, sr, model.features)
    times = frame_times(F.shape[0], model.features)
    segs = bar_features(F, times, bars)
    if model.score_bars is not None:
        log_b = np.asarray(model.score_bars(segs))
    else:
        log_b = np.stack([model.score(s) for s in segs])
    pen = model.meter_penalty(ob.meter)
    if pen is not None:
        log_b = log_b + pen[None, :]
    desc = np.stack([_descriptor(s) for s in segs])
    return FileAnalysis(
        bars,
        np.asarray(ob.beats),
        np.asarray(ob.positions),
        log_b,
        desc,
        float(ob.tempo_bpm),
        int(ob.meter),
    )


def _loadavg() -> float | None:
    try:
        import os

        return float(os.getloadavg()[0])
    except (OSError, AttributeError):
        return None


def _descriptor(F: np.ndarray) -> np.ndarray:
    """Bar descriptor for anticipation: mean and std of the CSCC frames (2 D,)."""
    if F.shape[0] == 0:
        return np.zeros(2 * F.shape[1])
    return np.concatenate([F.mean(axis=0), F.std(axis=0)])


# ============================================================================ streaming bar scores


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
        self._trans = np.exp(np.asarray(scorer.log_transmat, float))
        self._log_start = np.asarray(scorer.log_startprob, float)
        self.n_static = 0  # static frames computed: 0..n_static-1
        self.n_final = 0  # frames whose full features (and emissions) are final
        self._bar_lo: int | None = None
        self._fw: tuple[np.ndarray, np.ndarray] | None = None  # (a (N,S), ll (N,))
        self._fw_next = 0  # next frame to fold into the forward state

    def frame_of(self, t_s: float) -> int:
        """First frame whose centre is at or after time t_s."""
        return int(np.ceil(t_s * self.st.sample_rate / self.hop - 1e-9))

    def push(self, hist: Callable[[int, int], tuple[np.ndarray, int]], written: int) -> None:
        """Compute the frames completed by the audio written so far (absolute samples)."""
        last = (written - self.half) // self.hop  # newest frame whose window is complete
        if last + 1 - self.n_static >= self.batch:  # batched: per-call overhead dominates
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
        st = self.fx._static(seg.astype(np.float64), centres, self.st)
        idx = np.arange(a, b) % self.cap
        self._static[idx] = st

    def _deltas(self, a: int, b: int, n_avail: int) -> np.ndarray:
        """Full features of frames a..b-1 from statics [a-k, min(b+k, n_avail))."""
        lo = max(0, a - self.k)
        hi = min(b + self.k, n_avail)
        ext = np.arange(lo, hi)
        full = self.fx._with_deltas(self._static[ext % self.cap])
        return full[a - lo : b - lo]

    def _finalise(self, a: int, b: int) -> None:
        feats = self._deltas(a, b, self.n_static)
        idx = np.arange(a, b) % self.cap
        self._feat[idx] = feats
        e = self.sc.frame_log_emissions(self.sc.normalise(feats))  # (n, N, S)
        if self._emis is None:
            self._emis = np.zeros((self.cap,) + e.shape[1:])
        self._emis[idx] = e

    # forward recursion of the current bar (the rescaled forward of MeasureScorer)
    def _fw_init(self, e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            la = self._log_start + e
            mx = la.max(axis=1)
            return np.exp(la - mx[:, None]), mx

    def _fw_step(self, fw: tuple[np.ndarray, np.ndarray], e: np.ndarray):
        a, ll = fw
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            p = np.einsum("ns,nsk->nk", a, self._trans)
            la = np.log(p) + e
            mx = la.max(axis=1)
            return np.exp(la - mx[:, None]), ll + mx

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
        for n in range(lo0, self.n_final):
            e = self._emis[n % self.cap]
            self._fw = self._fw_init(e) if self._fw is None else self._fw_step(self._fw, e)
            self._fw_next = n + 1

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
            e_all = self.sc.frame_log_emissions(self.sc.normalise(feats))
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
            fw = None
            for n in range(lo, hi):
                e = self._emis[n % self.cap]
                fw = self._fw_init(e) if fw is None else self._fw_step(fw, e)
            nxt = hi
        tail0 = max(nxt, lo)
        tail_f = None
        if tail0 < hi:
            if pre is not None and pre[0] <= tail0 and hi <= pre[0] + pre[1].shape[0]:
                tail_f = pre[1][tail0 - pre[0] : hi - pre[0]]
                e_tail = pre[2][tail0 - pre[0] : hi - pre[0]]
            else:
                tail_f = self._deltas(tail0, hi, n_avail)
                e_tail = self.sc.frame_log_emissions(self.sc.normalise(tail_f))
            for e in e_tail:
                fw = self._fw_init(e) if fw is None else self._fw_step(fw, e)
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


# ============================================================================ pose thread


class _PoseThread:
    """Executes the engine's generator and sink calls in order, off the audio path.

    The engine thread puts the ``op`` tuples of each block, as one list, into a bounded
    queue (``maxsize`` lists; full = the engine waits:
    back-pressure, never a drop, so the frames are exactly those of an inline run). An
    exception is kept in :attr:`error` (re-raised by the engine at the next block) and
    the thread keeps draining so the engine never blocks on a dead consumer."""

    def __init__(self, do: Callable[[tuple], None], maxsize: int) -> None:
        self._do = do
        self.q: queue.Queue = queue.Queue(maxsize=max(16, int(maxsize)))
        self.error: BaseException | None = None
        self.cpu_s = 0.0
        self.c0 = 0.0
        self.thread = threading.Thread(target=self._run, name="l2d-poses", daemon=True)
        self.thread.start()

    def put(self, op: tuple) -> None:
        self.q.put(op)

    def call(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn(*args)`` on the pose thread after everything queued; wait for it and
        re-raise its exception here."""
        done = threading.Event()
        err: list[BaseException] = []
        self.q.put(("call", fn, args, err, done))
        while not done.wait(0.5):
            if not self.thread.is_alive():
                raise L2DError("pose thread died")
        if err:
            raise err[0]

    def _run(self) -> None:
        c0 = self.c0 = time.thread_time()
        while True:
            op = self.q.get()
            if op is None:
                break
            if op[0] == "call":
                try:
                    op[1](*op[2])
                except BaseException as e:  # noqa: BLE001 - re-raised by call()
                    op[3].append(e)
                finally:
                    op[4].set()
                continue
            if self.error is not None:
                continue
            try:
                for o in op:  # the calls of one block, in order
                    self._do(o)
            except BaseException as e:  # noqa: BLE001 - reported on the engine thread
                self.error = e
        self.cpu_s = time.thread_time() - c0

    def close(self) -> None:
        self.q.put(None)
        self.thread.join()


# ============================================================================ engine


@dataclass
class _Bar:
    index: int  # show bar number (hold bars included)
    dec: int  # decoder bar index, -1 for a hold bar
    start: float
    end: float  # expected end (s)
    label: str
    confirmed_start: float | None = None
    hold: bool = False
    meter: int | None = None  # the bar's meter when committed (multi-meter models)
    planned: float = field(init=False)  # duration planned at the bar's start (s)

    def __post_init__(self) -> None:
        self.planned = max(self.end - self.start, 1e-3)


@dataclass
class EngineStats:
    blocks: int = 0
    audio_samples: int = 0
    beats: int = 0
    bars: int = 0
    hold_bars: int = 0
    pose_frames: int = 0
    nonfinite_blocks: int = 0
    clipped_blocks: int = 0
    silent_blocks: int = 0
    lost_lock_events: int = 0
    relocks: int = 0
    control_accepted: int = 0
    control_rejected: int = 0
    control_refused: int = 0
    sink_errors: int = 0
    figures: list = field(default_factory=list)
    smoothed: list = field(default_factory=list)
    bar_log: list = field(default_factory=list)
    messages: list = field(default_factory=list)


class Engine:
    """The live pipeline. ``run(source)`` drives it to the end; ``process_block`` is one
    step (tests drive it directly). ``submit(cmd, *args)`` is thread-safe (OSC control).

    Parameters
    ----------
    model : LiveModel
    sinks : outputs (each optional); called from the engine thread, must not block
    config : EngineConfig
    tracker : a BeatTracker-like stage (default: ``BeatTracker(sr, meter=model.meter)``)
    generator : a FigureStream-like pose generator (default: from the model's figure models)
    """

    def __init__(
        self,
        model: LiveModel,
        sinks: list[Sink] | None = None,
        config: EngineConfig | None = None,
        *,
        tracker: Tracker | None = None,
        generator: Generator | None = None,
        block_size: int = 512,
    ) -> None:
        self.model = model
        self.cfg = config or EngineConfig()
        self.sinks = list(sinks or [])
        self.sr = model.sample_rate
        self.block_size = int(block_size)
        self.labels = list(model.labels)
        self._label_index = {lab: i for i, lab in enumerate(self.labels)}
        if tracker is None:
            from learn2dance.realtime.beats.tracker import BeatTracker

            if model.multi_meter:  # estimate the meter among those the model was trained in
                tracker = BeatTracker(
                    self.sr,
                    meter=None,
                    meters=model.tracked_meters,
                    activation=self.cfg.beat_activation,
                    **model.tracker_kwargs(self.cfg.model_tempo),
                )
            else:
                # a meter the tracker cannot follow (e.g. a 5/4 corpus) is estimated among
                # 2, 3, 4, as l2d synth does
                tracker = BeatTracker(
                    self.sr,
                    meter=model.meter if model.meter in TRACKED_METERS else None,
                    activation=self.cfg.beat_activation,
                    **model.tracker_kwargs(self.cfg.model_tempo),
                )
        self.tracker = tracker
        if generator is None:
            if model.figure_models is None:
                raise ModelError(model.source, "model has no figure models: cannot make poses")
            from learn2dance.realtime.motion.figure_models import FigureStream

            generator = FigureStream(
                model.figure_models,
                seed=self.cfg.seed,
                fps=self.cfg.fps,
                accent=self.cfg.beat_accent,
                meter=model.meter,
            )
        self.gen = generator
        self._gen_prepares = hasattr(generator, "prepare")  # optional Generator method
        self.decoder = OnlineDecoder(
            model.log_trans,
            model.log_start,
            mode=self.cfg.mode,
            lag=self.cfg.lag,
            seed=self.cfg.seed,
            groups=model.groups,
            anticipate=self.cfg.anticipate,
            state_label=model.state_label,
        )
        self.control: queue.Queue = queue.Queue(maxsize=self.cfg.control_queue)
        self.hold_label = model.hold_label()
        if self.cfg.pose_delay_s is None:
            lat = float(getattr(self.tracker, "latency_s", 0.0))
            self.pose_delay_s = lat + self.block_size / self.sr
        else:
            self.pose_delay_s = float(self.cfg.pose_delay_s)
        from learn2dance.realtime.choreography.cscc import context_samples

        self._ctx = context_samples(model.features)
        cap = int(self.cfg.history_s * self.sr)
        self._hist = np.zeros(cap, dtype=np.float32)
        self._written = 0
        sc = model.scorer
        self._sbs: StreamingBarScorer | None = None
        if sc is not None and all(
            hasattr(sc, a) for a in ("normalise", "frame_log_emissions", "log_transmat")
        ):
            self._sbs = StreamingBarScorer(sc, model.features)
        self.block_ms = _Timings()  # wall time per block
        self.block_cpu_ms = _Timings()  # CPU time of the engine thread per block
        self.block_cpu_ms_steady = _Timings()  # ... of blocks without a bar boundary
        self.block_cpu_ms_bar = _Timings(20_000)  # ... of blocks with one
        self._bars_at_block = 0
        self.bar_ms = _Timings(20_000)  # features tail + scores + decode + commit
        self.bar_cpu_ms = _Timings(20_000)
        self._c0 = 0.0
        self.gen_ms = _Timings(20_000)  # pose generation of a new bar (begin_bar)
        self.st = EngineStats()
        self._analysis: FileAnalysis | None = None
        self._beat_i = 0  # next analysed beat to report (look-ahead replay)
        self._observed = 0  # look-ahead: bars observed
        self._frame = 0
        self._bar: _Bar | None = None
        self._prepared_bar = -2  # show bar whose successor's random draws are done
        self._phase = 0.0
        self._t_prev = 0.0
        #: beat lock of the bar phase: (bar index, audio time, bar phase) points the phase
        #: must pass (the current bar's reported beat and the predicted next one)
        self._aims: list[tuple[int, float, float]] = []
        self._show_bar = -1
        self._dec_next = 0  # next decoder bar index
        self._need_restart = False
        self._last_beat_t = -math.inf
        self._last_beat_reported = -math.inf
        self._tempo = 0.0
        self._bar_dur = self.cfg.default_bar_s
        self._paused = False
        self._frozen: Any = None  # pose thread: the pose held while paused
        self._blend: tuple[Any, int] | None = None  # (held pose, frames blended) on resume
        self._pose_thread: _PoseThread | None = None
        self._ops: list[tuple] = []  # generator / sink calls queued in this block
        self._carry: list[tuple] = []  # ... deferred to the next block (inline mode)
        self._in_block = False
        self._pre: tuple[int, Any] | None = None  # look-ahead: next bar, committed early
        self._force: int | None = None
        self._commit_meter: int | None = None  # meter of the bar last committed
        self._stopped = False
        self._started = False
        self._next_pred: float | None = None
        self._wall0 = 0.0
        self._wall = 0.0
        self._cpu0 = 0.0
        self._cpu = 0.0
        self.extra_stats: dict[str, Any] = {}

    # ------------------------------------------------------------------ control
    def submit(self, cmd: str, *args: Any) -> bool:
        """Queue a control command (any thread). False (and counted rejected) if full."""
        try:
            self.control.put_nowait((cmd, args))
            return True
        except queue.Full:
            self.st.control_rejected += 1
            return False

    def _log(self, msg: str) -> None:
        self.st.messages.append(msg)
        if len(self.st.messages) > 200:
            del self.st.messages[:100]

    def _apply_controls(self) -> None:
        while True:
            try:
                cmd, args = self.control.get_nowait()
            except queue.Empty:
                return
            try:
                self._apply(cmd, args)
                self.st.control_accepted += 1
            except (L2DError, ValueError, TypeError, IndexError) as e:
                self.st.control_rejected += 1
                self._log(f"control {cmd} {args}: rejected ({e})")

    def _apply(self, cmd: str, args: tuple) -> None:
        if cmd == "mode":
            self.decoder.set_mode(str(args[0]))
        elif cmd == "lag":
            self.decoder.set_lag(int(args[0]))
        elif cmd == "seed":
            self.decoder.set_seed(int(args[0]))
        elif cmd == "figure":
            lab = str(args[0])
            if lab not in self._label_index:
                raise ParameterError(f"unknown figure {lab!r}")
            self._force = self._label_index[lab]
        elif cmd == "meter":
            m = int(args[0])
            self.tracker.set_meter(m)
            if hasattr(self.gen, "meter"):
                self.gen.meter = m  # the beat accent's beats per bar, from the next bar on
            if m not in (self.model.tracked_meters or (self.model.meter,)):
                trained = ", ".join(str(x) for x in (self.model.meters or (self.model.meter,)))
                self._log(f"meter set to {m}; the model was trained in {trained}")
        elif cmd == "accent":
            a = check_beat_accent(args[0])
            if not hasattr(self.gen, "accent"):
                raise ParameterError("this pose generator has no beat accent")
            self.gen.accent = a  # FigureStream applies it from the next bar on
        elif cmd == "tempo":
            bpm = float(args[0])
            if not (math.isfinite(bpm) and 20 <= bpm <= 400):
                raise ParameterError(f"tempo hint must be 20..400 BPM, got {bpm}")
            self.tracker.tempo_hint(bpm)
        elif cmd == "pause":
            self._paused = True
        elif cmd == "resume":
            self._paused = False
        elif cmd == "stop":
            self._stopped = True
        else:
            raise ParameterError(f"unknown command {cmd!r}")

    # ------------------------------------------------------------------ lifecycle
    def start(self, source: AudioSource | None = None) -> None:
        if self._started:
            return
        self._started = True
        if self.cfg.lookahead > 0:
            if source is None or not hasattr(source, "samples"):
                raise ParameterError("--lookahead needs a file --input (replay)")
            if source.sample_rate != self.sr:
                raise ParameterError(
                    f"source rate {source.sample_rate} Hz != model rate {self.sr} Hz"
                )
            self._analysis = analyse_file(
                source.samples, source.sample_rate, self.model, model_tempo=self.cfg.model_tempo
            )
        skel = self.model.skeleton
        if skel is None and self.model.figure_models is not None:
            skel = self.model.figure_models.skeleton
        info = ShowInfo(skeleton=skel, fps=self.cfg.fps, labels=self.labels, meter=self.model.meter)
        if self.cfg.pose_thread:
            # every sink call (start included) is made on the pose thread: sinks that own
            # a thread-bound resource (a GL context) see one thread only
            pt = _PoseThread(self._do, self.cfg.pose_queue)
            try:
                pt.call(self._start_sinks, info)
            except BaseException:
                pt.close()
                raise
            self._pose_thread = pt
        else:
            self._start_sinks(info)
        self._begin_hold(0.0)
        self._flush_ops()
        self._warm_up()
        self._wall0 = time.perf_counter()
        self._cpu0 = time.thread_time()

    def _warm_up(self) -> None:
        """Run the bar-end code once on a throwaway scorer (first-call costs: FFT plans,
        lazy imports) so the first real bar is not the slowest block of the show."""
        if self._sbs is None or self._analysis is not None:
            return
        try:
            z = np.zeros(int(1.5 * self.sr), np.float32)
            tmp = StreamingBarScorer(self.model.scorer, self.model.features, ring_frames=256)

            def seg(a: int, b: int) -> tuple[np.ndarray, int]:
                a = max(a, 0)
                return z[a : max(a, min(b, z.size))], a

            tmp.push(seg, z.size)
            tmp.begin_bar(0.1)
            tmp.end_bar(1.2, seg, z.size)
        except Exception:  # noqa: BLE001 - a warm-up must never stop the show
            pass

    def _start_sinks(self, info: ShowInfo) -> None:
        """Start every sink. A sink that fails is an error (L2DError naming the sink and
        the cause; the sinks already started are closed) unless it has ``optional = True``,
        in which case it is logged, counted in ``sink_errors`` and dropped from the show."""
        started: list[Sink] = []
        for s in list(self.sinks):
            try:
                s.start(info)
                started.append(s)
            except Exception as e:  # noqa: BLE001 - reported below, by name
                name = getattr(s, "name", type(s).__name__)
                if getattr(s, "optional", False):
                    self.st.sink_errors += 1
                    self._log(f"optional sink {name} failed to start, dropped: {e!r}")
                    self.sinks.remove(s)
                    continue
                for o in started:
                    self._close(o)
                raise L2DError(f"sink {name!r} failed to start: {e}") from e

    def _call(self, sink: Sink, hook: str, arg: Any) -> None:
        try:
            getattr(sink, hook)(arg)
        except Exception as e:  # noqa: BLE001 - a broken sink must not stop the show
            self.st.sink_errors += 1
            if self.st.sink_errors <= 5:
                self._log(f"sink {getattr(sink, 'name', sink)}.{hook} failed: {e!r}")

    def run(self, source: AudioSource, *, progress: Any = None) -> dict:
        """Drive the pipeline until the source ends or ``/l2d/stop``; returns the stats."""
        source.start()
        try:
            self.start(source)
            while not self._stopped:
                blk = source.read(timeout_s=1.0)
                if blk is None:
                    break
                self.process_block(*blk)
                if progress is not None:
                    progress(self)
        finally:
            source.stop()
        self.finish()
        st = self.stats()
        st["source"] = source.stats()
        st["dropped_blocks"] = int(st["source"].get("dropped_blocks", 0))
        return st

    # ------------------------------------------------------------------ one block
    def process_block(self, start_sample: int, block: np.ndarray) -> None:
        """Feed one block (mono float32, stamped by its first sample's index)."""
        t0 = time.perf_counter()
        c0 = time.thread_time()
        if self._pose_thread is not None and self._pose_thread.error is not None:
            e = self._pose_thread.error
            raise L2DError(f"pose thread failed: {e!r}") from e
        self._bars_at_block = self.st.bars + self.st.hold_bars
        self._run_carry()  # the previous block's deferred pose calls, first
        self._in_block = True
        x = np.asarray(block, dtype=np.float32)
        if x.ndim == 2:
            x = x.mean(axis=1)
        if not np.all(np.isfinite(x)):
            self.st.nonfinite_blocks += 1
            x = np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0)
        peak = float(np.max(np.abs(x))) if x.size else 0.0
        if peak > 1.0:
            self.st.clipped_blocks += 1
            x = np.clip(x, -1.0, 1.0)
        elif peak < 1e-5:
            self.st.silent_blocks += 1
        n = x.shape[0]
        end_sample = start_sample + n
        self._write_hist(start_sample, x)
        if self._sbs is not None and self._analysis is None:
            self._sbs.push(self._segment, self._written)
        self.st.blocks += 1
        self.st.audio_samples = max(self.st.audio_samples, end_sample)
        self._apply_controls()
        now = end_sample / self.sr
        if self._analysis is None:
            for ev in self.tracker.process(x):
                self._on_beat(ev)
        else:
            self._replay_beats(now)
        # pose frames due: frame k at k / fps once the audio clock passed it + delay
        horizon = now - self.pose_delay_s
        while not self._stopped:
            tk = self._frame / self.cfg.fps
            if tk > horizon:
                break
            self._advance_to(tk)
            self._emit_frame(tk)
        self._maybe_prepare()
        self._in_block = False
        self._flush_ops()
        self.block_ms.add((time.perf_counter() - t0) * 1e3)
        cpu = (time.thread_time() - c0) * 1e3
        self.block_cpu_ms.add(cpu)
        if self._bars_at_block == self.st.bars + self.st.hold_bars:
            self.block_cpu_ms_steady.add(cpu)  # blocks without a bar boundary
        else:
            self.block_cpu_ms_bar.add(cpu)

    def _maybe_prepare(self) -> None:
        """Once per bar, past its middle and in a block without a bar boundary, let the
        generator draw the next bar's random numbers (``prepare``), so the block that
        begins the next bar only does arithmetic. Same calls in the same order whatever
        runs them (inline, deferred or the pose thread): identical frames."""
        bar = self._bar
        if (
            bar is None
            or self._phase < 0.5
            or self._prepared_bar == bar.index
            or self._bars_at_block != self.st.bars + self.st.hold_bars
            or not self._gen_prepares
        ):
            return
        self._prepared_bar = bar.index
        self._out(("prepare", max(bar.end - bar.start, 1e-3)))

    def _write_hist(self, start: int, x: np.ndarray) -> None:
        cap = self._hist.size
        n = x.shape[0]
        if n >= cap:
            x = x[-cap:]
            start += n - cap
            n = cap
        pos = start % cap
        first = min(n, cap - pos)
        self._hist[pos : pos + first] = x[:first]
        if first < n:
            self._hist[: n - first] = x[first:]
        self._written = start + n

    def _segment(self, a: int, b: int) -> tuple[np.ndarray, int]:
        """Audio samples [a, b) (absolute), clamped to what the history still holds."""
        cap = self._hist.size
        a = max(a, 0, self._written - cap)
        b = min(b, self._written)
        if b <= a:
            return np.zeros(0, np.float32), a
        idx = np.arange(a, b) % cap
        return self._hist[idx], a

    # ------------------------------------------------------------------ beats
    def _on_beat(self, ev: Any) -> None:
        self.st.beats += 1
        t = float(ev.time_s)
        tempo = float(getattr(ev, "tempo_bpm", 0.0) or 0.0)
        if tempo > 0:
            self._tempo = tempo
        self._last_beat_t = t
        pos = int(ev.position)
        self._out(
            ("beat", BeatInfo(int(ev.index), t, pos, tempo, float(getattr(ev, "confidence", 1.0))))
        )
        nd = getattr(ev, "next_downbeat_s", None)
        bar = self._bar
        meter = max(1, int(getattr(self.tracker, "meter", self.model.meter) or self.model.meter))
        if tempo > 0:
            self._bar_dur = meter * 60.0 / tempo
        cur = self._t_prev
        if bar is None:
            return
        if bar.hold:
            if pos == 1:
                # beats are back: the next bar starts at this downbeat (or now)
                bar.end = max(t, cur + 1e-6)
                self._next_pred = float(nd) if nd is not None else None
            return
        dur = max(bar.end - bar.start, 1e-3)
        if pos == 1:
            if abs(t - bar.start) < 0.5 * dur / meter:  # within half a beat: re-date S
                bar.confirmed_start = t
                if self._sbs is not None:
                    self._sbs.begin_bar(t)
                if nd is not None and nd > cur:
                    bar.end = float(nd)
            else:
                # the downbeat ends the current bar (early, on time, or a phase jump)
                bar.end = max(t, cur + 1e-6)
                self._next_pred = float(nd) if nd is not None else None
        elif nd is not None and nd > cur and abs(nd - bar.end) < 0.5 * dur:
            bar.end = float(nd)
        self._aim_beats(t, getattr(ev, "next_beat_s", None), meter)
        if hasattr(self.gen, "set_duration"):
            self._out(("dur", max(bar.end - bar.start, 1e-3)))

    def _aim_beats(self, t: float, next_t: float | None, meter: int) -> None:
        """Beat-lock the bar phase: the beat at ``t`` is beat k of the current bar (k by
        its time within the bar), so the phase should be ``k / meter`` at ``t`` and
        ``(k + 1) / meter`` at the predicted next beat: the bar clock aims at those points
        (:meth:`_advance_to`) instead of running linearly to the bar end, as the offline
        synthesis warps the bar phase onto the beats (``bar_phase_knots``)."""
        bar = self._bar
        if bar is None or bar.hold or meter < 2:
            return
        dur = bar.end - bar.start
        if not dur > 0:
            return
        k = round(meter * (t - bar.start) / dur)
        aims = []
        if 1 <= k <= meter - 1:
            aims.append((bar.index, t, k / meter))
        if next_t is not None and next_t > t:
            if 0 <= k <= meter - 2:
                aims.append((bar.index, float(next_t), (k + 1) / meter))
            elif k == meter:
                # the downbeat that ends this bar (reported before the frames reach it):
                # the next beat is the second beat of the next bar
                aims.append((bar.index + 1, float(next_t), 1.0 / meter))
        self._aims = aims

    def _replay_beats(self, now: float) -> None:
        a = self._analysis
        while self._beat_i < a.beats.size and a.beats[self._beat_i] <= now:
            i = self._beat_i
            self.st.beats += 1
            self._out(("beat", BeatInfo(i, float(a.beats[i]), int(a.positions[i]), a.tempo_bpm)))
            self._last_beat_t = float(a.beats[i])
            nxt = float(a.beats[i + 1]) if i + 1 < a.beats.size else None
            self._aim_beats(float(a.beats[i]), nxt, max(1, int(self.model.meter)))
            self._beat_i += 1

    # ------------------------------------------------------------------ bar clock
    def _advance_to(self, t: float) -> None:
        """Move the bar clock to audio time t, rolling bars over at their ends."""
        bar = self._bar
        guard = 0
        while bar is not None and t >= bar.end - 1e-9 and guard < 64:
            self._end_bar(bar)
            bar = self._bar
            guard += 1
        dt = t - self._t_prev
        t_aim, ph_aim = bar.end, 1.0
        for b_i, ta, pa in self._aims:  # the next beat point of this bar still ahead
            if b_i == bar.index and self._t_prev + 1e-9 < ta < bar.end and pa > self._phase:
                t_aim, ph_aim = ta, pa
                break
        rem = t_aim - self._t_prev
        if dt > 0:
            step = (ph_aim - self._phase) * min(1.0, dt / max(rem, dt))
            # never faster than max_phase_rate (1.5) x the rate of a bar at the current
            # tempo (or of the bar's planned length, if shorter: replay bars are exact): a
            # bar cut short (beats return during a hold bar, a downbeat far earlier than
            # predicted) ends where its phase is and the next bar continues from that
            # pose, instead of rushing the rest of the figure (a whole bar of travel)
            nominal = min(self._bar_dur, bar.planned) if self._bar_dur > 0 else bar.planned
            self._phase += min(step, self.cfg.max_phase_rate * dt / nominal)
        self._phase = min(self._phase, 1.0 - 1e-9)
        self._t_prev = t

    def _end_bar(self, bar: _Bar) -> None:
        """Bar ``bar`` ends at ``bar.end``: observe it, commit the next one, begin it."""
        end = bar.end
        t0 = time.perf_counter()
        self._c0 = time.thread_time()
        if not bar.hold and self._analysis is None:
            self._observe_live(bar)
        if self._analysis is not None:
            self._next_replay_bar(end, t0)
            return
        # lock = a beat reported within max(lost_lock_s, 1.25 bars) before this bar end
        locked = (end - self._last_beat_t) < max(self.cfg.lost_lock_s, 1.25 * self._bar_dur)
        if not locked:
            if not bar.hold:
                self.st.lost_lock_events += 1
                self._log(f"beat lock lost at {end:.2f} s: holding")
            self._need_restart = True
            self._begin_hold(end)
            return
        if self._need_restart:
            self.decoder.restart(self._dec_next)
            self._need_restart = False
            if self.st.bars > 0:
                self.st.relocks += 1
        if self._next_pred is not None and self._next_pred > end + 0.3 * self._bar_dur:
            new_end = self._next_pred
        else:
            new_end = end + self._bar_dur
        self._next_pred = None
        self._begin_decoded(end, new_end, t0)

    def _observe_live(self, bar: _Bar) -> None:
        from learn2dance.realtime.choreography.cscc import bar_cscc

        s = bar.confirmed_start if bar.confirmed_start is not None else bar.start
        e = bar.end
        if e - s < 0.25:
            e = s + 0.25
        a = int(s * self.sr) - self._ctx
        b = int(e * self.sr) + self._ctx
        if self._sbs is not None:
            r = self._sbs.end_bar(e, self._segment, self._written)
            if r is None:
                lb, desc = np.zeros(len(self.labels)), None
            else:
                lb, desc = r[0], _descriptor(r[1])
                if self.model.state_label is not None:
                    lb = lb[self.model.state_label]
                lb = self._meter_penalised(lb, bar)
            self.decoder.observe(bar.dec, lb, desc)
            self._after_observe(bar, s, e)
            return
        seg, a0 = self._segment(a, b)
        if seg.size < int(0.2 * self.sr):
            lb = np.zeros(len(self.labels))
            desc = None
        else:
            F = bar_cscc(
                seg,
                self.sr,
                self.model.features,
                segment_start_s=a0 / self.sr,
                bar_start_s=s,
                bar_end_s=e,
            )
            lb = self._meter_penalised(np.asarray(self.model.score(F), float), bar)
            desc = _descriptor(F)
        self.decoder.observe(bar.dec, lb, desc)
        self._after_observe(bar, s, e)

    def _meter_penalised(self, lb: np.ndarray, bar: _Bar) -> np.ndarray:
        """Multi-meter models: a bar's emissions favour the units of the bar's meter."""
        pen = self.model.meter_penalty(bar.meter)
        return lb if pen is None else lb + pen

    def _after_observe(self, bar: _Bar, s: float, e: float) -> None:
        sm = self.decoder.smoothed[-1] if self.decoder.smoothed else None
        if sm is not None and sm[0] == bar.dec - self.decoder.lag:
            self._log_smoothed(sm)
        self._log_bar(bar, s, e)

    def _log_bar(self, bar: _Bar, s: float, e: float) -> None:
        if len(self.st.bar_log) < self.cfg.max_log:
            self.st.bar_log.append((bar.index, round(s, 4), round(e, 4), bar.label))

    def _log_smoothed(self, sm: tuple[int, int]) -> None:
        if len(self.st.smoothed) < self.cfg.max_log:
            self.st.smoothed.append((int(sm[0]), int(sm[1])))

    def _resolve_force(self, force: int) -> int:
        """n-gram models: ``/l2d/figure X`` names a label; several decoding states emit it
        (one per history). Pick the one the committed history can reach (else the first:
        the decoder then refuses it and says why)."""
        if self.model.state_label is None:
            return force
        lab = self.labels[force]
        cand = [i for i, x in enumerate(self.labels) if x == lab]
        prev = self.decoder.committed.get(self._dec_next - 1)
        ok = np.isfinite(self.model.log_start) if prev is None else self.decoder.allowed[prev]
        return next((i for i in cand if ok[i]), cand[0])

    def _current_meter(self) -> int | None:
        """Multi-meter models: the meter of the bar being committed (the offline analysis's
        in replay, else the tracker's current estimate); None otherwise."""
        if not self.model.multi_meter:
            return None
        if self._analysis is not None:
            return int(self._analysis.meter)
        return int(getattr(self.tracker, "meter", self.model.meter) or self.model.meter)

    def _commit(self, t0: float) -> tuple[int, Any]:
        force, self._force = self._force, None
        if force is not None:
            force = self._resolve_force(force)
        meter = self._current_meter()
        # a heard bar's emissions carry its meter already (replay with look-ahead)
        heard = self._analysis is not None and self.cfg.lookahead > 0
        mask = None if heard else self.model.meter_mask(meter)
        self._commit_meter = meter
        c = self.decoder.commit(self._dec_next, force=force, meter_mask=mask)
        if force is not None and self.decoder.last_refusal:
            self.st.control_refused += 1
            self._log(
                f"/l2d/figure {self.labels[force]} refused at bar {self._dec_next}: "
                f"{self.decoder.last_refusal}"
            )
        self._dec_next += 1
        return c.state, c

    def _begin_decoded(
        self, start: float, end: float, t0: float, pre: tuple[int, Any] | None = None
    ) -> None:
        state, c = pre if pre is not None else self._commit(t0)
        label = self.labels[state]
        self._show_bar += 1
        self._bar = _Bar(self._show_bar, c.bar, start, end, label, meter=self._commit_meter)
        if self._sbs is not None and self._analysis is None:
            self._sbs.begin_bar(start)
        self._phase = 0.0
        self._t_prev = start
        nxt = None
        if self._analysis is not None:
            # look-ahead replay: the next bar's figure is decided now (same calls, same
            # order as committing it at its start), so the HUD / OSC get the real next one
            # (after the last analysed bar the engine holds: the hold figure is next)
            nxt = self._precommit(c.bar + 1) or self.hold_label
        self.bar_ms.add((time.perf_counter() - t0) * 1e3)
        self.bar_cpu_ms.add((time.thread_time() - self._c0) * 1e3)
        self._out(("begin", label, max(end - start, 1e-3), self._bar.meter))
        self.st.bars += 1
        if len(self.st.figures) < self.cfg.max_log:
            self.st.figures.append((self._show_bar, round(start, 4), state, c.how))
        self._announce(self._bar, nxt)

    def _precommit(self, t: int) -> str | None:
        """Look-ahead replay: observe the bars bar ``t`` may see (``< t + lookahead``)
        and commit it; kept in ``_pre`` until bar ``t`` starts. None after the last bar."""
        a = self._analysis
        T = a.log_b.shape[0]
        if t >= T:
            return None
        self._observe_upto(min(T, t + self.cfg.lookahead))
        self._pre = self._commit(0.0)
        return self.labels[self._pre[0]]

    def _observe_upto(self, limit: int) -> None:
        a = self._analysis
        while self._observed < limit:
            k = self._observed
            sm = self.decoder.observe(k, a.log_b[k], a.descriptors[k])
            if sm is not None:
                self._log_smoothed(sm)
            self._observed += 1

    def _begin_hold(self, start: float) -> None:
        dur = self._bar_dur if self._bar_dur > 0 else self.cfg.default_bar_s
        self._show_bar += 1
        self._bar = _Bar(self._show_bar, -1, start, start + dur, self.hold_label, hold=True)
        self._phase = 0.0
        self._t_prev = start
        self._out(("begin", self.hold_label, dur))
        if start > 0:
            self.st.hold_bars += 1
        self._announce(self._bar)

    def _announce(self, bar: _Bar, decided: str | None = None) -> None:
        """Send ``on_bar``. ``next_label``: with look-ahead the figure already committed
        for the next bar (``decided``); live, the next figure is committed only when its
        bar starts, so it is a *prediction*: the transition model's most likely allowed
        successor of this bar's figure (``extra["next_is_prediction"]``)."""
        nxt = decided or ""
        predicted = decided is None
        if predicted and not bar.hold and bar.label in self._label_index:
            # the decoding state committed for this bar (an n-gram history, or the label)
            state = self.decoder.committed.get(bar.dec, self._label_index[bar.label])
            row = self.model.log_trans[state]
            if np.isfinite(row).any():
                nxt = self.labels[int(np.argmax(row))]
        info = BarInfo(
            bar.index,
            bar.start,
            bar.end - bar.start,
            bar.label,
            next_label=nxt,
            tempo_bpm=self._tempo,
            meter=bar.meter or self.model.meter,
            extra={"hold": bar.hold, "decoder_bar": bar.dec, "next_is_prediction": predicted},
        )
        self._out(("bar", info))

    def _next_replay_bar(self, end: float, t0: float) -> None:
        a = self._analysis
        T = a.log_b.shape[0]
        pre = self._pre
        t = pre[1].bar if pre is not None else self._dec_next
        # the bar starting at `end` is analysed bar t when end == bars[t]
        if t < T and end >= a.bars[t] - 1e-6:
            if pre is None:
                self._observe_upto(min(T, t + self.cfg.lookahead))
            self._pre = None
            self._begin_decoded(float(a.bars[t]), float(a.bars[t + 1]), t0, pre)
            self._log_bar(self._bar, float(a.bars[t]), float(a.bars[t + 1]))
            return
        # before the first bar: hold until it; after the last: hold at the last tempo
        if t < T:
            self._bar_dur = max(1e-3, float(a.bars[t]) - end)
        elif T > 0:
            self._bar_dur = float(a.bars[T] - a.bars[T - 1])
        self._begin_hold(end)

    # ------------------------------------------------------------------ frames
    def _emit_frame(self, tk: float) -> None:
        bar = self._bar
        meta = (
            self._frame,
            tk,
            bar.index if bar else -1,
            float(self._phase),
            bar.label if bar else "",
            self._paused,
        )
        self._out(("frame", meta))
        self._frame += 1
        self.st.pose_frames += 1

    # ------------------------------------------------------------------ pose thread
    def _out(self, op: tuple) -> None:
        """A generator / sink call: queued during a block, executed in order (by the pose
        thread, or inline at the block end / the next block's start); else at once."""
        if self._in_block:
            self._ops.append(op)
        else:
            self._run_carry()
            self._do(op)

    def _flush_ops(self) -> None:
        """End of a block: hand its calls over. Inline with ``defer_bar_poses``, the calls
        of a block that decided a bar and begins its poses (``begin``) are run at the start
        of the next block instead, so the bar decision and the pose generation of the new
        bar never land in the same block (same calls, same order: identical frames)."""
        if not self._ops:
            return
        ops, self._ops = self._ops, []
        if self._pose_thread is not None:
            self._pose_thread.put(ops)
        elif self.cfg.defer_bar_poses and any(o[0] == "begin" for o in ops):
            self._carry.extend(ops)
        else:
            for o in ops:
                self._do(o)

    def _run_carry(self) -> None:
        if self._carry:
            ops, self._carry = self._carry, []
            for o in ops:
                self._do(o)

    def _blended(self, root: np.ndarray, ang: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """After ``/l2d/resume``: the live pose mixed with the held one, the held one's
        weight easing from 1 to 0 over ``resume_blend_s`` (both poses come from the same
        generator, clipped to the training range, so their angles share a branch)."""
        held, k = self._blend
        n = max(1, round(self.cfg.resume_blend_s * self.cfg.fps))
        if k >= n:
            self._blend = None
            return root, ang
        self._blend = (held, k + 1)
        s = (k + 1) / (n + 1)
        w = 1.0 - s * s * (3.0 - 2.0 * s)  # held pose's weight, smoothstep from 1 to 0
        h_ang = np.asarray(held.angles)
        return root + w * (np.asarray(held.root_pos) - root), ang + w * (h_ang - ang)

    def _do(self, op: tuple) -> None:
        """Execute one queued call (pose thread, or the engine thread when inline)."""
        kind = op[0]
        if kind == "frame":
            index, tk, bar, phase, label, paused = op[1]
            if paused and self._frozen is not None:
                p = self._frozen
                root, ang = np.asarray(p.root_pos), np.asarray(p.angles)
            else:
                p = self.gen.pose(phase)
                root, ang = np.asarray(p.root_pos), np.asarray(p.angles)
                if not paused and self._frozen is not None and self.cfg.resume_blend_s > 0:
                    # resumed: blend from the held pose into the dance over resume_blend_s
                    self._blend = (self._frozen, 0)
                self._frozen = p if paused else None
                if self._blend is not None:
                    root, ang = self._blended(root, ang)
            frame = PoseFrame(
                index=index,
                t=tk,
                root_pos=root,
                angles=ang,
                bar=bar,
                bar_phase=phase,
                label=label,
            )
            for s in self.sinks:
                self._call(s, "on_frame", frame)
        elif kind == "begin":
            t1 = time.perf_counter()
            if len(op) > 3 and op[3] is not None:  # multi-meter model: the bar's meter
                self.gen.begin_bar(op[1], duration_s=op[2], meter=op[3])
            else:
                self.gen.begin_bar(op[1], duration_s=op[2])
            self.gen_ms.add((time.perf_counter() - t1) * 1e3)
        elif kind == "dur":
            self.gen.set_duration(op[1])
        elif kind == "prepare":
            self.gen.prepare(op[1])
        elif kind == "beat":
            for s in self.sinks:
                self._call(s, "on_beat", op[1])
        elif kind == "bar":
            for s in self.sinks:
                self._call(s, "on_bar", op[1])

    # ------------------------------------------------------------------ end
    def finish(self) -> None:
        """Flush the smoothed stream and close the sinks (once)."""
        if getattr(self, "_finished", False):
            return
        self._finished = True
        pt, self._pose_thread = self._pose_thread, None
        pose_cpu = 0.0
        self._in_block = False
        self._flush_ops()
        self._run_carry()
        if pt is not None:  # wait until every queued frame went out
            box: list[float] = []
            pt.call(lambda: box.append(time.thread_time()))
            pose_cpu = box[0] - pt.c0
        self._wall = time.perf_counter() - self._wall0
        self._cpu = time.thread_time() - self._cpu0 + pose_cpu
        for sm in self.decoder.flush():
            self._log_smoothed(sm)
        if pt is not None:
            try:
                pt.call(self._close_sinks)  # on the thread that made all the sink calls
            finally:
                pt.close()
            if pt.error is not None:
                raise L2DError(f"pose thread failed: {pt.error!r}") from pt.error
        else:
            self._close_sinks()

    def _close_sinks(self) -> None:
        for s in self.sinks:
            self._close(s)

    def _close(self, s: Sink) -> None:
        try:
            s.close()
        except Exception as e:  # noqa: BLE001
            self.st.sink_errors += 1
            self._log(f"sink {getattr(s, 'name', s)}.close failed: {e!r}")

    def stats(self) -> dict:
        """The ``--stats`` dictionary (see ``docs/live.md``)."""
        audio_s = self.st.audio_samples / self.sr
        wall = self._wall if self._wall > 0 else time.perf_counter() - self._wall0
        sink_stats = {getattr(s, "name", type(s).__name__): s.stats() for s in self.sinks}
        # OSC + VMC datagrams sent (the sinks count "<name>_packets")
        osc = sum(
            int(n or 0)
            for v in sink_stats.values()
            if isinstance(v, dict)
            for k, n in v.items()
            if k.endswith("_packets") and isinstance(n, (int, float))
        )
        return {
            "audio_seconds": audio_s,
            "wall_seconds": wall,
            "realtime_factor": wall / audio_s if audio_s > 0 else None,
            "blocks": self.st.blocks,
            "block_size": self.block_size,
            "sample_rate": self.sr,
            "block_ms": self.block_ms.summary(),
            "block_cpu_ms": self.block_cpu_ms.summary(),
            "block_cpu_ms_steady": self.block_cpu_ms_steady.summary(),
            "block_cpu_ms_bar_boundary": self.block_cpu_ms_bar.summary(),
            "cpu_seconds": self._cpu,
            "cpu_realtime_factor": self._cpu / audio_s if audio_s > 0 else None,
            "load_average_1min": _loadavg(),
            "bar_decision_ms": self.bar_ms.summary(),
            "bar_decision_cpu_ms": self.bar_cpu_ms.summary(),
            "pose_generation_ms": self.gen_ms.summary(),
            "beats": self.st.beats,
            "bars": self.st.bars,
            "hold_bars": self.st.hold_bars,
            "figures": [
                {"bar": b, "t": t, "label": self.labels[i], "how": h}
                for b, t, i, h in self.st.figures
            ],
            "smoothed": [{"bar": b, "label": self.labels[i]} for b, i in self.st.smoothed],
            "bar_log": [
                {"bar": b, "start": a, "end": e, "label": lab} for b, a, e, lab in self.st.bar_log
            ],
            "pose_frames": self.st.pose_frames,
            "fps": self.cfg.fps,
            "pose_delay_ms": self.pose_delay_s * 1e3,
            "osc_messages": osc,
            "dropped_blocks": 0,
            "nonfinite_blocks": self.st.nonfinite_blocks,
            "clipped_blocks": self.st.clipped_blocks,
            "silent_blocks": self.st.silent_blocks,
            "lost_lock_events": self.st.lost_lock_events,
            "relocks": self.st.relocks,
            "control_messages": {
                "accepted": self.st.control_accepted,
                "rejected": self.st.control_rejected,
                "refused_figures": self.st.control_refused,
            },
            "decoder": {
                "mode": self.decoder.mode,
                "lag": self.decoder.lag,
                "lookahead": self.cfg.lookahead,
                "seed": self.decoder.seed,
                **self.decoder.counts,
            },
            "sinks": sink_stats,
            "sink_errors": self.st.sink_errors,
            "messages": self.st.messages[-50:],
            **self.extra_stats,
        }
