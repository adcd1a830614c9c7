"""Causal bar-pointer state space: tempo x position in the bar x meter, forward filtering.

States (Krebs, Böck, Widmer 2015 layout, factored): a beat pointer ``(tau, phase)`` with
one tempo per integer beat period ``tau`` (frames) between ``max_bpm`` and ``min_bpm`` and
``phase = 0 .. tau - 1``, times a bar slot ``(meter, beat in bar)`` for each allowed meter
(2, 3, 4: up to 9 slots). Per frame the phase advances by one; when it wraps, the tempo may
change (probability ``exp(-lambda |tau' / tau - 1|)``, normalised) and the bar slot moves
to the next beat of the same meter. The belief is a ``(n_phase_states, n_slots)`` array.

Observation (madmom's ``RNNDownBeatTrackingObservationModel`` form): a state within one
frame of a beat (phase 0, 1 or tau - 1) that is the first beat of its bar takes the
network's downbeat probability, another beat state its beat probability, every other state
``p(none) / (obs_lambda - 1)``.

Priors: a log-normal tempo prior (centre, octaves), applied as a log-density per second of
audio (so the metrical levels compete fairly), and a meter prior (log weight per slot at
the start). A tiny uniform mixing per frame lets the filter re-lock after tempo jumps.
"""

from __future__ import annotations

import numpy as np

METERS = (2, 3, 4)


class BarPointer:
    """The state space and its forward filter (buffers allocated once)."""

    def __init__(
        self,
        fps: float,
        *,
        meters: tuple[int, ...] = METERS,
        min_bpm: float = 55.0,
        max_bpm: float = 215.0,
        transition_lambda: float = 100.0,
        obs_lambda: float = 16.0,
        tempo_prior_bpm: float | None = None,
        tempo_prior_octaves: float = 1.0,
        prior_strength: float = 1.0,
        meter_prior: dict[int, float] | None = None,
        mix: float = 1e-7,
    ) -> None:
        self.fps = float(fps)
        self.meters = tuple(int(m) for m in meters)
        lo = max(int(np.floor(60.0 * fps / max_bpm)), 3)
        hi = int(np.ceil(60.0 * fps / min_bpm))
        self.intervals = np.arange(lo, hi + 1)
        self.n_tempi = self.intervals.size
        self.first = np.concatenate([[0], np.cumsum(self.intervals)[:-1]]).astype(np.intp)
        self.last = (self.first + self.intervals - 1).astype(np.intp)
        self.n_states = int(self.intervals.sum())
        self.tempo_of = np.repeat(np.arange(self.n_tempi), self.intervals)
        self.phase_of = np.arange(self.n_states) - self.first[self.tempo_of]
        self.bpm_of_tempo = 60.0 * fps / self.intervals
        # slots: (meter, beat in bar)
        self.slot_meter = np.concatenate([[m] * m for m in self.meters])
        self.slot_beat = np.concatenate([np.arange(m) for m in self.meters])
        self.n_slots = self.slot_meter.size
        starts = np.concatenate([[0], np.cumsum(self.meters)[:-1]])
        start_of = np.repeat(starts, self.meters)
        succ = start_of + (self.slot_beat + 1) % self.slot_meter
        self.pred = np.empty(self.n_slots, np.intp)  # slot that moves into slot j
        self.pred[succ] = np.arange(self.n_slots)
        ratio = self.intervals[None, :] / self.intervals[:, None]
        T = np.exp(-transition_lambda * np.abs(ratio - 1.0))
        self.trans_t = np.ascontiguousarray((T / T.sum(axis=1, keepdims=True)).T, np.float32)
        circ = np.minimum(self.phase_of, self.intervals[self.tempo_of] - self.phase_of)
        self.beat_states = np.flatnonzero(circ <= 1)
        down = self.slot_beat == 0
        self.down_slots, self.beat_slots = np.flatnonzero(down), np.flatnonzero(~down)
        self.obs_lambda = float(obs_lambda)
        self.mix = float(mix)
        if tempo_prior_bpm is not None:
            lp = -0.5 * (np.log2(self.bpm_of_tempo / tempo_prior_bpm) / tempo_prior_octaves) ** 2
        else:
            lp = np.zeros(self.n_tempi)
        #: the tempo prior's density per tempo (not normalised)
        self.tempo_prior = np.exp(lp)
        fp = np.exp(prior_strength * lp / self.fps)[self.tempo_of]
        #: per-frame tempo prior, one row per state, shifted by one row: ``fp_shift[i]`` is
        #: the weight of the state that row i of the belief moves into
        self.fp = np.repeat(fp[:, None], self.n_slots, axis=1).astype(np.float32)
        self.fp_first = fp[self.first][:, None].astype(np.float32)
        mp = meter_prior or {}
        slot_w = np.array([np.exp(mp.get(int(m), 0.0)) for m in self.slot_meter])
        p0 = np.exp(lp)[self.tempo_of] / self.intervals[self.tempo_of]
        init = p0[:, None] * slot_w[None, :]
        self.initial = (init / init.sum()).astype(np.float32)
        self.P = self.initial.copy()
        self._new = np.empty_like(self.P)
        self._wrap = np.empty((self.n_tempi, self.n_slots), np.float32)
        self._beat = np.empty((self.beat_states.size, self.n_slots), np.float32)
        self._ratio = np.ones(self.n_slots, np.float32)
        self._since_norm = 0
        #: frames between renormalisations (the belief is exact up to a common scale)
        self.norm_every = 4

    def reset(self) -> None:
        self.P[:] = self.initial
        self._since_norm = 0

    def predict(self) -> None:
        """One frame of the transition model (into ``P``), with the tempo prior."""
        P, new = self.P, self._new
        np.multiply(P[:-1], self.fp[1:], out=new[1:])
        np.dot(self.trans_t, P[self.last], out=self._wrap)
        w = self._wrap[:, self.pred]
        w *= self.fp_first
        new[self.first] = w
        self.P, self._new = new, P

    def observe(self, p_beat: float, p_down: float) -> None:
        """Multiply in one frame's network probabilities (relative to "no beat", whose
        likelihood ``p(none) / (obs_lambda - 1)`` is common to every other state)."""
        p_none = max(1.0 - p_beat - p_down, 1e-6) / (self.obs_lambda - 1.0)
        r = self._ratio
        r[self.down_slots] = max(p_down, 1e-6) / p_none
        r[self.beat_slots] = max(p_beat, 1e-6) / p_none
        b = self._beat
        np.take(self.P, self.beat_states, axis=0, out=b)
        b *= r
        self.P[self.beat_states] = b
        self.tick()

    def tick(self) -> None:
        """Count a frame; renormalise (with the uniform mixing) every ``norm_every``."""
        self._since_norm += 1
        if self._since_norm >= self.norm_every:
            self.normalise()

    def normalise(self) -> None:
        """Scale the belief to sum 1 and mix in the uniform floor (``mix`` per frame)."""
        P = self.P
        s = float(P.sum(dtype=np.float64))
        if not (s > 0.0 and np.isfinite(s)):
            P[:] = self.initial
            self._since_norm = 0
            return
        m = min(self.mix * max(self._since_norm, 1), 0.5)
        P *= (1.0 - m) / s
        P += m / P.size
        self._since_norm = 0

    def forget_phase(self, rate: float) -> None:
        """Move a fraction ``rate`` of each tempo's mass to a uniform phase and bar slot
        (tempo and meter kept): the phase is forgotten in a long silence."""
        self.normalise()
        P = self.P
        per_tempo = np.add.reduceat(P.sum(axis=1), self.first) / self.intervals
        meter_mass = np.array([P[:, self.slot_meter == m].sum() for m in self.slot_meter])
        w = meter_mass / np.maximum(meter_mass.sum(), 1e-30) / self.slot_meter
        P *= 1.0 - rate
        P += (rate * per_tempo[self.tempo_of][:, None] * w[None, :]).astype(np.float32)

    def best(self) -> tuple[int, int]:
        """(phase state, slot) of the most probable state."""
        i = int(np.argmax(self.P))
        return i // self.n_slots, i % self.n_slots

    def meter_mass(self) -> dict[int, float]:
        col = self.P.sum(axis=0)
        col = col / max(float(col.sum()), 1e-30)
        return {m: float(col[self.slot_meter == m].sum()) for m in self.meters}
