"""The network beat and bar tracker: log-filterbank front end -> GRU network (beat /
downbeat / none per frame) -> causal bar-pointer filter (tempo x bar position x meter).

Method (live, :class:`NeuralBeatTracker`, same interface as
:class:`~learn2dance.realtime.beats.tracker.BeatTracker`)
----------------------------------------------------------------------------------------
1. **Front end** (:mod:`~learn2dance.realtime.beats.logfb`): any block size re-blocked to
   a hop of ``sr / 50`` samples; 40 log mel bands (30 Hz - 10 kHz) of a 46 ms window and
   their rectified difference; non-finite samples become 0, samples are clipped to [-1, 1].
2. **Network** (:mod:`~learn2dance.realtime.beats.network`): unidirectional GRU layers,
   numpy, state kept between frames; outputs p(none), p(beat), p(downbeat).
3. **Bar pointer** (:mod:`~learn2dance.realtime.beats.barpointer`): forward filter over
   (beat period, phase, meter, beat in bar); the meter is given (``meter``) or estimated
   among ``meters``; a tempo prior (the model's training tempo in the live engine).
4. **Beats**: a beat is emitted when the most probable state has just passed phase 0 (or
   hopped across it), at least 0.6 periods after the last one, dated to its phase-0
   frame; its bar position is the most probable beat-in-bar of the reported meter; the
   reported meter changes when another holds twice its posterior mass.
5. **Silence** (window below -60 dBFS): no beat is emitted in a quiet frame. Quiet up to
   ``gap_bridge_s`` after sound (the digital silence between the clicks of a click track,
   a short pause) still carries the network's evidence; longer quiet carries none (the
   filter only predicts, the tempo is held), and after ``hold_s`` of quiet the phase is
   forgotten progressively (time constant 1 s); tracking resumes with sound.

Latency: a beat is emitted on the frame whose window is centred on it, i.e. half a
window (23.2 ms, :attr:`NeuralBeatTracker.latency_s`) after the beat, plus the wait until
the end of the block in which that frame completes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from learn2dance.realtime.beats.barpointer import METERS, BarPointer
from learn2dance.realtime.beats.frontend import feed_block
from learn2dance.realtime.beats.logfb import LogFilterbankFrontend
from learn2dance.realtime.beats.network import load_network
from learn2dance.realtime.beats.tracker import BeatEvent, _candidate_meters, _check_settings
from learn2dance.realtime.errors import ParameterError

_FIRST_BEAT_S = 1.0
_METER_SWITCH = 2.0
SILENCE_DB = -60.0


class NeuralBeatTracker:
    """Causal beat, downbeat, meter and tempo tracker (network + bar pointer).

    Parameters
    ----------
    sample_rate : Hz (22050 and up recommended; 8000..192000 accepted)
    meter : beats per bar if known (2, 3 or 4), None = estimate among ``meters``
    meters : the meters estimated among (default 2, 3, 4)
    channels : 1, or more (blocks (n, channels), averaged)
    min_bpm, max_bpm : tempo range (default 55..215)
    tempo_prior_bpm, tempo_prior_octaves : log-normal tempo prior (default 120 BPM, 0.5
        octave; the live engine centres it on a model's training tempo)
    transition_lambda : tempo-change stiffness per beat (default 100)
    obs_lambda : a non-beat state's likelihood is p(none) / (obs_lambda - 1) (default 24)
    mix : uniform mixing per frame (default 1e-11: the floor under dead hypotheses)
    (the defaults of the last four were chosen on the dev renders and dev ballroom pieces,
    ``tests/benchmarks/eval_beats_field.py``)
    hold_s : seconds of quiet before the phase is progressively forgotten (default 2)
    gap_bridge_s : quiet frames up to this long after sound still carry the network's
        evidence (so beats placed in the digital silence between clicks count against a
        hypothesis), longer quiet carries none (the tempo is held); default 1.2 s
    hold_ratio : the reported bar position counts on unless another beat in the bar holds
        this many times its posterior mass (default 3, as the classic tracker)
    weights : a network ``.npz`` (default the shipped ``beat_network.npz``)
    """

    def __init__(
        self,
        sample_rate: int,
        *,
        meter: int | None = None,
        meters: tuple[int, ...] | None = None,
        channels: int = 1,
        min_bpm: float = 55.0,
        max_bpm: float = 215.0,
        tempo_prior_bpm: float = 120.0,
        tempo_prior_octaves: float = 0.5,
        transition_lambda: float = 100.0,
        obs_lambda: float = 24.0,
        mix: float = 1e-11,
        hold_s: float = 2.0,
        gap_bridge_s: float = 1.2,
        hold_ratio: float = 3.0,
        weights: str | Path | None = None,
    ) -> None:
        self._meters = _candidate_meters(meters, "NeuralBeatTracker")
        _check_settings(
            sample_rate, meter, channels, (min_bpm, max_bpm), tempo_prior_bpm, tempo_prior_octaves
        )
        self.sample_rate = int(sample_rate)
        self.channels = int(channels)
        self.hold_s = float(hold_s)
        if not gap_bridge_s >= 0:
            raise ParameterError(
                f"NeuralBeatTracker: gap_bridge_s must be >= 0, got {gap_bridge_s}"
            )
        self._bridge_frames = int(round(float(gap_bridge_s) * self._fe_fps(sample_rate)))
        self._fe = LogFilterbankFrontend(self.sample_rate)
        self.fps = self._fe.fps
        self.latency_s = self._fe.latency_s
        self._net = load_network(weights)
        self._ss_kw = dict(
            min_bpm=min_bpm,
            max_bpm=max_bpm,
            transition_lambda=transition_lambda,
            tempo_prior_bpm=tempo_prior_bpm,
            tempo_prior_octaves=tempo_prior_octaves,
            obs_lambda=obs_lambda,
            mix=mix,
        )
        self._meter_arg = meter
        #: bar-position hysteresis (see :meth:`_bar_position`); 1 = plain arg-max
        self.hold_ratio = float(hold_ratio)
        self._silence_energy = 10.0 ** (SILENCE_DB / 10.0)
        self._buf = np.zeros(4096, np.float32)
        self._bp = self._make_filter(meter)
        self.reset()

    @staticmethod
    def _fe_fps(sample_rate: int) -> float:
        from learn2dance.realtime.beats.logfb import frame_params

        return int(sample_rate) / frame_params(int(sample_rate))[0]

    def _make_filter(self, meter: int | None) -> BarPointer:
        meters = self._meters if meter is None else (meter,)
        return BarPointer(self.fps, meters=meters, **self._ss_kw)

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Restore the state right after construction (keeps the meter setting)."""
        self._fe.reset()
        self._net.reset()
        self._bp.reset()
        self._quiet = 0
        self._sound = 0
        self._last_frac = 0.0
        self._last_beat_frame = -(10**9)
        self._beat_count = 0
        self._events: list[BeatEvent] = []
        self._position = 0
        self._last_meter = 0
        self._meter = 4 if 4 in self._bp.meters else self._bp.meters[0]
        self._best = (0, 0)
        self.tempo_bpm: float | None = None
        self.locked = False

    @property
    def meter(self) -> int:
        return int(self._meter)

    @property
    def meters(self) -> tuple[int, ...]:
        """The meters the bar pointer follows (one when the meter is given)."""
        return tuple(self._bp.meters)

    def set_meter(self, meter: int | None) -> None:
        """Fix the meter (2, 3, 4) or return to estimation (None); keeps tempo and phase."""
        if meter is not None and meter not in METERS:
            raise ParameterError(f"set_meter: meter must be None, 2, 3 or 4, got {meter}")
        q = self._bp.P.sum(axis=1)
        self._meter_arg = meter
        self._bp = self._make_filter(meter)
        w = np.full(self._bp.n_slots, 0.3 / self._bp.n_slots)
        if self._position > 0:
            w[(self._bp.slot_beat == (self._position - 1) % self._bp.slot_meter)] += 0.7
        self._bp.P[:] = q[:, None] * (w / w.sum())[None, :]
        self._bp.normalise()
        if meter is not None:
            self._meter = meter
        elif self._meter not in self._bp.meters:
            self._meter = 4 if 4 in self._bp.meters else self._bp.meters[0]

    def tempo_hint(self, bpm: float) -> None:
        """Bias the filter towards ``bpm`` (e.g. the tempo a model was trained on)."""
        if not (np.isfinite(bpm) and bpm > 0):
            raise ParameterError(f"tempo_hint: bpm must be a positive number, got {bpm}")
        bp = self._bp
        lp = np.log2(bp.bpm_of_tempo / float(bpm)) / 0.08
        w = np.exp(-0.5 * lp**2)[bp.tempo_of]
        bp.P *= (0.05 + w)[:, None]
        bp.normalise()

    def predict(self) -> tuple[float, float]:
        """(next beat, next downbeat) audio times (s) predicted from the current state."""
        bp, fe = self._bp, self._fe
        s, _ = self._best
        tau = int(bp.intervals[bp.tempo_of[s]])
        ph = int(bp.phase_of[s])
        ahead = tau - ph if ph > 0 else tau
        nb = fe.frame_time(fe.frames - 1 + ahead)
        m = self.meter
        up = (self._position % m) + 1 if self._position > 0 else 1
        k = (m - up + 1) % m
        return float(nb), float(nb + k * tau / self.fps)

    # ---------------------------------------------------------------- process
    def process(self, block: np.ndarray) -> list[BeatEvent]:
        """Feed one block, (n,) or (n, channels), float (int16 / int32 are scaled).
        Returns the beats whose frame completed inside this block."""
        self._events = []
        feed_block(block, self.channels, "NeuralBeatTracker", self._buf, self._push)
        end_s = self._fe.end_s
        for e in self._events:
            e.reported_s = end_s
        return self._events

    def _push(self, buf: np.ndarray) -> None:
        self._fe.push(buf, self._on_frame)

    def _on_frame(self, t: int) -> None:
        p = self._net.step(self._fe.features)
        self._filter_frame(t, float(p[1]), float(p[2]), self._fe.energy)

    def _filter_frame(self, t: int, p_beat: float, p_down: float, energy: float) -> None:
        """The bar-pointer step of frame ``t`` from its network output and window energy."""
        bp = self._bp
        bp.predict()
        quiet = energy < self._silence_energy
        self._quiet = self._quiet + 1 if quiet else 0
        if self._sound or not quiet:
            self._sound += 1  # frames since the first sound (the first-beat delay)
        if not quiet or (self._sound and self._quiet <= self._bridge_frames):
            bp.observe(p_beat, p_down)
        else:
            if self._quiet > self.hold_s * self.fps:
                bp.forget_phase(1.0 / self.fps)
            bp.tick()
        self._best = bp.best()
        self._maybe_emit(t)

    def _maybe_emit(self, t: int) -> None:
        bp = self._bp
        s, _ = self._best
        tau = float(bp.intervals[bp.tempo_of[s]])
        ph = int(bp.phase_of[s])
        frac = ph / tau
        wrapped = self._last_frac > 0.6 and frac < 0.5
        self._last_frac = frac
        beat_frame = t - ph
        if (
            (frac < 0.2 or wrapped)
            and self._quiet == 0
            and self._sound >= _FIRST_BEAT_S * self.fps
            and beat_frame - self._last_beat_frame >= 0.6 * tau
        ):
            self._emit(beat_frame, s, tau)

    def _update_meter(self, col: np.ndarray) -> None:
        bp = self._bp
        mass = {m: float(col[bp.slot_meter == m].sum()) for m in bp.meters}
        best = max(mass, key=mass.get)
        if self._meter not in mass or (
            best != self._meter and mass[best] > _METER_SWITCH * mass[self._meter]
        ):
            self._meter = best

    def _bar_position(self, col: np.ndarray) -> int:
        """Position (1-based) of the beat being emitted: the most probable beat in bar of
        the reported meter, except that counting on from the last beat (1, 2, 3, 1, ...)
        wins unless the most probable one holds ``hold_ratio`` times its mass (two
        near-equal alignments must not alternate beat by beat: each swap is a bar of the
        wrong length for the live engine)."""
        bp = self._bp
        sel = np.flatnonzero(bp.slot_meter == self._meter)
        mass = col[sel]
        best = int(np.argmax(mass))
        if self._position > 0 and self._last_meter == self._meter and self.hold_ratio > 1.0:
            on = self._position % self._meter  # 0-based index of the counted-on beat
            if mass[best] <= self.hold_ratio * mass[on] * (1.0 + 1e-6):
                best = on
        self._last_meter = self._meter
        return int(bp.slot_beat[sel[best]]) + 1

    def _emit(self, beat_frame: int, s: int, tau: float) -> None:
        bp, fe = self._bp, self._fe
        col = bp.P.sum(axis=0)
        self._update_meter(col)
        pos = self._bar_position(col)
        q = bp.P.sum(axis=1)
        k = bp.tempo_of[s]
        near_t = np.abs(bp.intervals / bp.intervals[k] - 1.0) < 0.08
        tm = np.add.reduceat(q, bp.first)
        tm /= max(float(tm.sum()), 1e-30)
        conf = float(tm[near_t].sum())
        bpm = float((tm[near_t] * bp.bpm_of_tempo[near_t]).sum() / max(conf, 1e-12))
        self.tempo_bpm = bpm
        self.locked = conf > 0.3
        self._position = pos
        m = self._meter
        ibi = 60.0 / bpm
        t_s = fe.frame_time(beat_frame)
        self._events.append(
            BeatEvent(
                index=self._beat_count,
                time_s=float(t_s),
                position=pos,
                confidence=min(1.0, conf),
                tempo_bpm=bpm,
                reported_s=0.0,
                next_beat_s=float(t_s + ibi),
                next_downbeat_s=float(t_s + (m - pos + 1) * ibi),
            )
        )
        self._beat_count += 1
        self._last_beat_frame = beat_frame


def mono_samples(y: np.ndarray) -> np.ndarray:
    """A whole file as :meth:`NeuralBeatTracker.process` sees it: channels averaged
    (float32), integers scaled, non-finite samples 0, clipped to [-1, 1]."""
    x = np.asarray(y)
    scale = 1.0 / float(np.iinfo(x.dtype).max) if x.dtype.kind in "iu" else 1.0
    if x.ndim == 2:
        buf = np.sum(x, axis=1, dtype=np.float32)
        buf *= 1.0 / x.shape[1]
    else:
        buf = x.astype(np.float32)
    if scale != 1.0:
        buf *= scale
    buf[~np.isfinite(buf)] = 0.0
    return np.clip(buf, -1.0, 1.0)


def track_frames(y: np.ndarray, sr: int, **kwargs) -> list[BeatEvent]:
    """Offline inference over a whole file: the front end's features of all frames
    (``logfb.file_features``), the network over the whole sequence
    (``BeatNetwork.run``), then the same filter frame by frame. Gives the events the live
    tracker gives on the same audio (``reported_s`` here: the time the frame completes)."""
    from learn2dance.realtime.beats.logfb import file_features

    x = mono_samples(y)
    bt = NeuralBeatTracker(sr, channels=1, **kwargs)
    F, E, _ = file_features(x, sr)
    P = bt._net.run(F)
    out = []
    for t in range(F.shape[0]):
        bt._events = []
        bt._filter_frame(t, float(P[t, 1]), float(P[t, 2]), float(E[t]))
        for e in bt._events:
            e.reported_s = (t + 1) * bt._fe.hop / sr
        out += bt._events
    return out
