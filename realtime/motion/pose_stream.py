"""Streaming pose generation for the live engine: :class:`FigureStream` plays the figure
models (:mod:`.figure_models`) bar by bar, the pose a function of the bar phase, so a
tempo change re-times the bar without a jump, C1-continuous across bars (paper Section
IV-B, the causal equivalent of :meth:`~.figure_models.FigureModels.generate_sequence`).

Angles are degrees in each joint's BVH Euler order (kinematics glossary); times seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion import pose_kernels as pk
from learn2dance.realtime.motion.figure_models import (
    FigureModels,
    check_beat_accent,
    root_heading,
)


@dataclass
class StreamPose:
    """One pose from :class:`FigureStream`: root (3,), angles (J, 3) degrees."""

    root_pos: np.ndarray
    angles: np.ndarray
    phase: float
    label: str


class FigureStream:
    """Streaming bar-by-bar generator for the live engine.

    Usage::

        s = FigureStream(models, seed=0)
        s.begin_bar("F03", duration_s=2.1)      # when a bar's figure is committed
        pose = s.pose(phase)                    # each render frame, phase in [0, 1]
        s.set_duration(2.2)                     # tempo drift: re-time, no jump
        s.begin_bar("F07#1/2", duration_s=2.2)  # the next bar continues from the last pose

    Each bar's trajectory is generated (with :meth:`FigureModels.generate_bar`) on a
    normalised phase grid, so the pose is a function of the bar *phase*: a duration change
    while the bar plays only changes how fast the phase advances, never the pose at a
    given phase, so there is no jump. At ``begin_bar`` the new trajectory is corrected by
    a cubic Hermite term over the first ``delta_s`` seconds of the bar that matches the
    position and velocity of the last pose returned (which may be before phase 1 if the
    previous bar was cut short): the stream is C1-continuous across bars.

    ``next_bar(label, n_frames=...)`` is a convenience for frame-based use: it begins a bar
    and returns its ``n_frames`` poses at phases ``k / n_frames``.

    Parameters
    ----------
    models : the figure models
    seed : seed of the stream's generator (same seed and same calls -> identical frames)
    K, variation, recentre, clip : as in :meth:`FigureModels.generate_sequence`
    delta_s : smoothing time at each bar start (s); at most half of the bar
    fps : output frame rate for frame-based calls (default: the model fps)
    accent : beat-accent strength (:func:`beat_accent`; 0 = none, the paper's generation)
    meter : beats per bar for the accent (the live engine passes the model's meter)
    """

    def __init__(
        self,
        models: FigureModels,
        *,
        seed: int = 0,
        K: int = 4,
        variation: float = 1.0,
        smooth: float = 0.0,
        envelope: bool = False,
        recentre: float = 0.25,
        delta_s: float = 0.2,
        clip: bool = True,
        fps: float | None = None,
        accent: float = 0.0,
        meter: int | None = None,
    ) -> None:
        self.models = models
        self.accent = accent  # validated by the property
        #: beats per bar for the beat accent (None or 0: no accent); ``begin_bar(meter=)``
        #: overrides it for one bar
        self.meter = int(meter) if meter else 0
        self.seed = int(seed)
        self.K = int(K)
        self.variation = float(variation)
        self.smooth = float(smooth)
        self.envelope = bool(envelope)
        self.recentre = float(recentre)
        self.delta_s = float(delta_s)
        self.clip_angles = bool(clip)
        self.fps = float(fps) if fps else models.fps
        self.reset()
        # the compiled kernels of pose() and begin_bar() load (or compile) now, not in the show
        z = np.zeros((2, models.centre.size + 3))
        pk.traj_eval(z, 0.5, True, z[0], z[0], 0.5, z[1], z[1])
        one = np.ones((1, 1, 1))
        pk.state_deviation(z[:, :1].copy(), np.array([2], np.int64), one, 2, True, z[:1, :1].copy())
        pk.turn_root(np.zeros((2, 3)), np.arange(3), 0.0, np.zeros((2, 3)))
        models.clip(models.centre)
        models.wrap_to_range(models.centre)

    def reset(self) -> None:
        """Forget all bars and restart the random generator from ``seed``."""
        self._rng = np.random.default_rng(self.seed)
        self._traj: np.ndarray | None = None  # (G+1, D+3) angles + root on phase grid
        self._corr: tuple[np.ndarray, np.ndarray, float] | None = None
        self._dur = 1.0
        self._label = ""
        self._last: np.ndarray | None = None  # last output (D + 3,)
        self._last_vel = np.zeros(0)  # per second
        self._pos = self.models.home_root.copy()
        self._phase = 0.0
        self._z: np.ndarray | None = None  # normals drawn ahead for the next bar
        self._bar_beats = self.meter
        self._bar_accent = self.accent

    @property
    def accent(self) -> float:
        """Beat-accent strength; a change (e.g. ``/l2d/accent``) applies from the next bar."""
        return self._accent

    @accent.setter
    def accent(self, value: float) -> None:
        self._accent = check_beat_accent(value)

    def prepare(self, duration_s: float) -> None:
        """Draw the next bar's random numbers now (the live engine calls it mid-bar, in a
        block without a bar decision, so that the bar-start block only does arithmetic).
        Sized for a bar of up to 1.5 x ``duration_s``; a longer next bar draws afresh.
        Deterministic: the same calls in the same order give the same frames."""
        if self._z is not None or not duration_s > 0:
            return
        d = int(self.models.active.sum())  # the units' feature dimension
        g = max(8, round(1.5 * duration_s * self.models.fps))
        self._z = self._rng.standard_normal((self.K * g, d))

    @property
    def duration_s(self) -> float:
        return self._dur

    def begin_bar(
        self,
        label: str,
        *,
        duration_s: float | None = None,
        n_frames: int | None = None,
        start: tuple[np.ndarray, np.ndarray] | None = None,
        meter: int | None = None,
    ) -> None:
        """Start the next bar of unit ``label`` lasting ``duration_s`` seconds (or
        ``n_frames`` output frames). ``start = (root_pos (3,), angles (J, 3))`` overrides
        the pose to continue from (default: the last pose returned)."""
        if duration_s is None:
            if n_frames is None:
                raise ParameterError("begin_bar: give duration_s or n_frames")
            duration_s = n_frames / self.fps
        if not duration_s > 0:
            raise ParameterError(f"begin_bar: duration must be > 0 s, got {duration_s}")
        # the end state of the previous bar: the last pose returned, else its phase-1 pose
        if start is not None:
            last = np.concatenate(
                [np.asarray(start[1], float).ravel(), np.asarray(start[0], float)]
            )
            vel = np.zeros_like(last)
        elif self._last is not None:
            last, vel = self._last, self._last_vel
        else:
            last, vel = None, None
        g = max(8, round(duration_s * self.models.fps))
        z, self._z = self._z, None
        a, r = self.models.generate_bar(
            label,
            g,
            self._rng,
            K=self.K,
            variation=self.variation,
            smooth=self.smooth,
            envelope=self.envelope,
            meter=meter,
            z=z,
        )
        a = a.reshape(g + 1, -1)
        base = last[-3:] if last is not None else self._pos
        if last is not None:
            heading = float(root_heading(self.models.skeleton, last[None, :3])[0])
        else:
            heading = self.models.home_heading
        a, rr, _ = self.models.place_bar(a, r, heading, base, self.recentre)
        if last is not None:
            a += 360.0 * np.round((last[:-3] - a[0]) / 360.0)
        traj = np.concatenate([a, rr], axis=1)
        self._traj = traj
        self._dur = float(duration_s)
        self._label = label
        self._corr = None
        self._bar_beats = int(meter) if meter else self.meter
        self._bar_accent = self.accent  # a change applies from the next bar
        if last is not None:
            d_phase = min(0.5, self.delta_s / self._dur)
            v_new = (traj[1] - traj[0]) * g  # per motion phase
            dp = last - traj[0]
            # the previous bar's velocity, per motion phase of this bar (the accent warp
            # runs the motion phase at 1 - accent of the bar phase rate at a bar start)
            dv = vel * self._dur / self._slope(0.0) - v_new
            self._corr = (dp, dv, d_phase)
        self._last = None

    def set_duration(self, duration_s: float) -> None:
        """Re-time the current bar (tempo drift): the pose stays a function of phase."""
        if not duration_s > 0:
            raise ParameterError(f"set_duration: duration must be > 0 s, got {duration_s}")
        self._dur = float(duration_s)

    def _eval(self, phase: float) -> tuple[np.ndarray, np.ndarray]:
        """The trajectory's value and velocity (per phase) at motion phase ``phase``, with
        the bar-start correction (:func:`~.pose_kernels.traj_eval`; new arrays)."""
        traj = self._traj
        val, vel = np.empty(traj.shape[1]), np.empty(traj.shape[1])
        if self._corr is not None:
            dp, dv, dph = self._corr
            pk.traj_eval(traj, float(phase), True, dp, dv, float(dph), val, vel)
        else:
            pk.traj_eval(traj, float(phase), False, val, val, 1.0, val, vel)
        return val, vel

    def _motion_phase(self, phase: float) -> float:
        """Scalar :func:`beat_accent` of the current bar (no array allocation)."""
        n, a = self._bar_beats, self._bar_accent
        if a <= 0.0 or n < 1:
            return phase
        x = min(max(phase, 0.0), 1.0) * n
        k = min(math.floor(x), n - 1)
        psi = x - k
        return (k + psi - a / (2.0 * math.pi) * math.sin(2.0 * math.pi * psi)) / n

    def _slope(self, phase: float) -> float:
        """d(motion phase) / d(bar phase) of the beat accent at ``phase``."""
        n, a = self._bar_beats, self._bar_accent
        if a <= 0.0 or n < 1:
            return 1.0
        return 1.0 - a * math.cos(2.0 * math.pi * min(max(phase, 0.0), 1.0) * n)

    def pose(self, phase: float) -> StreamPose:
        """The pose at bar phase ``phase`` (0 = bar start, 1 = next bar start); with a
        beat accent the motion is evaluated at :func:`beat_accent` of it."""
        if self._traj is None:
            raise ParameterError("pose: call begin_bar first")
        val, vel = self._eval(self._motion_phase(float(phase)))
        self._last = val
        self._last_vel = vel * self._slope(float(phase)) / self._dur  # per second
        self._phase = float(phase)
        d = self.models.skeleton.n_joints
        ang = val[:-3].reshape(d, 3)
        ang = self.models.clip(ang) if self.clip_angles else self.models.wrap_to_range(ang)
        return StreamPose(val[-3:].copy(), ang, float(phase), self._label)

    def next_bar(
        self,
        label: str,
        *,
        n_frames: int | None = None,
        duration_s: float | None = None,
        start: tuple[np.ndarray, np.ndarray] | None = None,
        meter: int | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Begin a bar and return all its frames: ``(root_pos (n, 3), angles (n, J, 3))``
        at phases ``k / n``, k = 0..n-1 (n = ``n_frames`` or ``round(duration_s * fps)``)."""
        if n_frames is None:
            if duration_s is None:
                raise ParameterError("next_bar: give n_frames or duration_s")
            n_frames = max(1, round(duration_s * self.fps))
        if duration_s is None:
            duration_s = n_frames / self.fps
        self.begin_bar(label, duration_s=duration_s, start=start, meter=meter)
        poses = [self.pose(k / n_frames) for k in range(n_frames)]
        # the bar's end state (phase 1) is where the next bar continues from
        self._eval_end()
        return np.stack([p.root_pos for p in poses]), np.stack([p.angles for p in poses])

    def _eval_end(self) -> None:
        val, vel = self._eval(1.0)
        self._last = val
        self._last_vel = vel * self._slope(1.0) / self._dur
