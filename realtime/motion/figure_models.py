"""Dance figure models H^d and motion generation (paper Section IV), numpy only.

The models are trained offline by :mod:`learn2dance.offline.training.figure_models` and stored in
a model directory (section ``model.json["figure_models"]`` + npz group ``figure_models``);
this module loads them without hmmlearn, so the live engine can use it.

One model per **bar unit** (``corpus.unit_label``: a bar of a multi-bar figure is its own
unit), each with

- a left-to-right HMM over the motion features of :mod:`~learn2dance.realtime.motion.features`
  (``[Δf, Δ²f]`` of the joint angles, degrees/frame at the model ``fps``): ``a_ik != 0`` only
  for ``k = i, i + 1``, one full-covariance Gaussian per state;
- the unit's **mean trajectory** μ: the joint angles (degrees, unwrapped) averaged over the
  unit's bars after resampling each bar to a common phase grid of ``n_mean`` points from
  phase 0 (bar start) to phase 1 (next bar start);
- the mean root trajectory: x and z relative to the bar's start position, y absolute.

Generation of one bar of L frames (paper IV-B)
----------------------------------------------
1. The ``K L`` oversampled frames are distributed over the P states in proportion to the
   expected state durations ``o_i = 1 / (1 - a_ii)`` (for the last state, whose
   ``a_PP = 1`` in a left-to-right model, the mean occupancy measured in training).
2. Each oversampled frame draws a feature vector from its state's Gaussian; the ``K``
   draws of each output frame are averaged (downsampling by K), which smooths the
   state transitions and divides the per-frame noise by ``sqrt(K)``.
3. The generated first differences Δf (rescaled from model frames to output frames by
   ``n_train / L``, where ``n_train`` is the unit's median bar length in training frames)
   are integrated *onto the mean trajectory*: ``angles = μ_L + bridge(cumsum(Δf_gen - Δμ_L))``
   where ``μ_L`` is μ resampled to the L output frames, ``Δμ_L`` its own differences, and
   the bridge subtracts the linear trend so the deviation is zero at the bar's start and
   end. So the HMM supplies the timing and the bar-to-bar variation, the mean trajectory
   the shape, and every bar starts and ends at its unit's mean pose: no drift.
   ``variation`` scales the deviation (1 = as sampled).
   Option ``envelope=True`` (off by default): before integration the sampled deviation
   of each angle is weighted by that angle's mean speed ``|Δμ_L|`` (relative to its RMS,
   capped at 2). Real repetitions of a figure differ mostly where it moves (timing and
   amplitude variation scale with velocity), and a dancer is still on the beats; white
   deviation added at still moments can move the speed minima off the beats. The
   default is the paper's additive rule as is. ``smooth`` (samples, default 0 here;
   the product commands use :data:`DEFAULT_DEVIATION_SMOOTH`) low-passes the sampled
   first differences with a Gaussian of that sigma before integration. The HMM draws
   each frame's differences independently, so the integrated deviation is a random walk
   whose velocity is white noise: jerky, with accelerations far above real dance.
   Smoothing the differences keeps their low frequencies (the bar-scale variation of
   the walk) and removes the frame-to-frame jitter.
   A unit trained in several meters (a figure danced in 3/4 and in 4/4) has one model
   per meter, ``"LABEL@3"``/``"LABEL@4"``; pass ``meter`` to pick it.
4. Figure-to-figure boundaries: :meth:`FigureModels.generate_sequence` replaces the frames
   within ``delta`` frames of each boundary by a cubic Hermite curve that matches position
   and velocity at both ends of the window (the paper's cubic interpolation in a
   Δ-neighbourhood). With ``adaptive=True`` (default) the window of a boundary is widened
   (up to half of the shorter bar) until the curve moves no joint (FK) faster than the
   motion just outside the window: a large gap between two units' mean poses is spread
   over more frames instead of being crossed in 2Δ frames. The streaming
   :class:`~.pose_stream.FigureStream` does the causal equivalent (fixed window).
5. Joint angles are clipped to the per-joint range seen in training (``clip=True``).
6. Optional *beat accent* (not in the paper; :func:`beat_accent`, ``accent`` of
   :class:`~.pose_stream.FigureStream` and ``offline.synth.synthesize_motion``; the product
   commands use :data:`DEFAULT_BEAT_ACCENT`): a time warp within each beat that slows the motion
   on the beat and speeds it up mid-beat, so its speed minima fall on the music beats.

Root translation: the root's height follows the unit's mean (absolute); its x/z motion is
the unit's mean displacement relative to the bar start, scaled and turned per bar as the
unit's training bars were (``root_dev``, two standard normal draws per bar after the
angles' ones, scaled by ``variation``: the bars of a figure differ in step length and
direction, and the mean path alone travels less far than a bar does and the same in every
bar; a model without ``root_dev`` travels the mean path), and each bar also removes a
fraction ``recentre`` (default 0.25) of the current offset from the training mean
position, so travel figures move the dancer but the avatar never drifts away (the offset
is bounded by ``max bar displacement / recentre``). Root rotation is the root joint's
angles, modelled like every joint.

Angles are degrees in each joint's BVH Euler order (kinematics glossary). Output angles
of a dimension are kept within ±180° of the training mean of that dimension.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy.ndimage import correlate1d

from learn2dance.realtime.errors import ModelError, ParameterError
from learn2dance.realtime.motion.features import motion_features
from learn2dance.realtime.motion.kinematics import Skeleton, euler_to_matrix, matrix_to_euler

SECTION_VERSION = 1


@dataclass
class FigureHMM:
    """One unit's model (arrays in feature space restricted to the active dimensions)."""

    label: str
    transmat: np.ndarray  # (P, P)
    startprob: np.ndarray  # (P,)
    means: np.ndarray  # (P, Da)
    covars: np.ndarray  # (P, Da, Da)
    chol: np.ndarray  # (P, Da, Da) lower Cholesky factors of covars
    resid_chol: np.ndarray  # (P, Da, Da) Cholesky factors of the instance-variation covariances
    occupancy: np.ndarray  # (P,) mean frames per state per bar in training
    mean_angles: np.ndarray  # (M, D) degrees, phase grid 0..1
    mean_root: np.ndarray  # (M, 3) x,z relative to bar start, y absolute
    n_train: float  # median bar length in model frames
    n_bars: int
    #: (C, M, 2) the bars' x/z root deviation from the mean path, C principal components
    #: scaled by their std (None or C = 0: every bar travels the mean path)
    root_dev: np.ndarray | None = None

    @property
    def n_states(self) -> int:
        return int(self.transmat.shape[0])

    def expected_durations(self) -> np.ndarray:
        """o_i = 1 / (1 - a_ii) (eq. 21); the absorbing last state uses its training occupancy."""
        a = np.clip(np.diag(self.transmat), 0.0, 1.0)
        o = np.empty_like(a)
        fin = a < 1.0 - 1e-9
        o[fin] = 1.0 / (1.0 - a[fin])
        o[~fin] = np.maximum(self.occupancy[~fin], 1.0)
        return o


def bar_phase_knots(
    t0: float, t1: float, beats: np.ndarray | None, meter: int
) -> tuple[np.ndarray, np.ndarray]:
    """Knots ``(times, phases)`` of the piecewise-linear map from time to bar phase.

    With ``beats`` (s) and exactly ``meter - 1`` of them strictly inside the bar
    ``(t0, t1)`` (beyond 1 % of the bar from its ends), beat k of the bar is phase
    ``k / meter`` (*beat-warped phase*: a bar whose beats are unevenly spaced, as in a
    Viennese waltz or an expressive performance, keeps each beat's motion on its beat);
    otherwise phase is linear in time."""
    if beats is not None and meter > 1:
        b = np.asarray(beats, float)
        eps = 0.01 * (t1 - t0)
        inner = b[(b > t0 + eps) & (b < t1 - eps)]
        if inner.size == meter - 1:
            return np.concatenate([[t0], inner, [t1]]), np.arange(meter + 1) / meter
    return np.array([t0, t1]), np.array([0.0, 1.0])


_ACCENT_GRID = np.linspace(0.0, 1.0, 2049)

#: beat-accent strength of the product commands (``l2d synth``, ``l2d live``): the motion
#: runs at 0.8x its speed on each beat and 1.2x mid-beat (see :func:`beat_accent`)
DEFAULT_BEAT_ACCENT = 0.2

#: Gaussian sigma (samples of the generated bar, at the model's fps) with which the
#: product commands (``l2d synth``, ``l2d live``, ``l2d eval --motion``) low-pass the
#: sampled deviation (``smooth`` of :meth:`FigureModels.generate_bar`); chosen on the
#: Waltz dev split (docs/motion-quality.md)
DEFAULT_DEVIATION_SMOOTH = 4.0


def check_beat_accent(accent: float) -> float:
    """``accent`` as a float, or a :class:`ParameterError` unless ``0 <= accent < 1`` (the
    warp must stay monotone)."""
    a = float(accent)
    if not 0.0 <= a < 1.0:
        raise ParameterError(f"beat accent must be in [0, 1), got {accent}")
    return a


def beat_accent(phase: np.ndarray | float, meter: int, accent: float) -> np.ndarray:
    """Motion phase for bar phase ``phase`` with a *beat accent* time warp.

    Within each of the bar's ``meter`` beats (beat phase ψ in [0, 1)) the motion phase is
    ``w(ψ) = ψ - accent / (2π) · sin(2πψ)``: the motion slows to ``1 - accent`` of its speed
    on the beat and speeds up to ``1 + accent`` mid-beat, so the speed minima of the
    generated motion (its kinematic beats) fall on the music beats, as the motion beats
    of Kim et al. (SIGGRAPH 2003) and Shiratori et al. (2006) are aligned to the music by
    time warping. ``w(0) = 0`` and ``w(1) = 1``: every beat and bar boundary keeps its
    time, and the warp's slope is the same at both ends of a beat, so the motion's
    velocity stays continuous. ``accent = 0`` is the identity; ``0 <= accent < 1``.
    """
    ph = np.asarray(phase, float)
    if accent <= 0.0 or meter < 1:
        return ph
    x = np.clip(ph, 0.0, 1.0) * meter
    k = np.minimum(np.floor(x), meter - 1)
    psi = x - k
    return (k + psi - accent / (2.0 * np.pi) * np.sin(2.0 * np.pi * psi)) / meter


def beat_accent_inverse(phase: np.ndarray | float, meter: int, accent: float) -> np.ndarray:
    """The bar phase whose :func:`beat_accent` motion phase is ``phase`` (its inverse)."""
    ph = np.asarray(phase, float)
    if accent <= 0.0 or meter < 1:
        return ph
    x = np.clip(ph, 0.0, 1.0) * meter
    k = np.minimum(np.floor(x), meter - 1)
    wg = _ACCENT_GRID - accent / (2.0 * np.pi) * np.sin(2.0 * np.pi * _ACCENT_GRID)
    return (k + np.interp(x - k, wg, _ACCENT_GRID)) / meter


def _ry(h: np.ndarray | float) -> np.ndarray:
    """Rotation matrices about the vertical (y) axis by ``h`` radians."""
    h = np.asarray(h, float)
    c, s = np.cos(h), np.sin(h)
    # filled entry by entry (no nested-list array + moveaxis: this is on the live path)
    m = np.zeros(h.shape + (3, 3))
    m[..., 0, 0] = c
    m[..., 0, 2] = s
    m[..., 1, 1] = 1.0
    m[..., 2, 0] = -s
    m[..., 2, 2] = c
    return m


def root_heading(skel: Skeleton, root_angles: np.ndarray) -> np.ndarray:
    """Heading (radians, unwrapped over time) of root rotations (F, 3) in the root's order:
    the direction of the root's +z axis projected on the floor, ``atan2(x, z)``."""
    return _heading_of(euler_to_matrix(np.asarray(root_angles, float), skel.orders[0]))


def _heading_of(r: np.ndarray) -> np.ndarray:
    """:func:`root_heading` of root rotation matrices (F, 3, 3)."""
    fwd = r[..., :, 2]
    h = np.arctan2(fwd[..., 0], fwd[..., 2])
    return np.unwrap(h) if h.shape[-1] > 1 else h  # one pose (a bar start): nothing to unwrap


def heading_relative(
    skel: Skeleton, angles: np.ndarray, root: np.ndarray, h0: float
) -> tuple[np.ndarray, np.ndarray]:
    """A bar in the frame of its start heading ``h0``: the root rotation (first 3 angles)
    pre-rotated by ``Ry(-h0)`` and the root x/z displacement from the bar start rotated the
    same way (y stays absolute). ``angles`` (n, D) flat degrees, ``root`` (n, 3)."""
    a = np.array(angles, float)
    r = np.array(root, float)
    order = skel.orders[0]
    rel = _ry(-h0) @ euler_to_matrix(a[:, :3], order)
    e = np.unwrap(matrix_to_euler(rel, order), period=360.0, axis=0)
    a[:, :3] = e
    d = r - r[0]
    rot = _ry(-h0)
    r[:, [0, 2]] = (d @ rot.T)[:, [0, 2]]
    return a, r


def _hermite(p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray, n: int) -> np.ndarray:
    """n + 1 points of the cubic Hermite from p0 (s=0) to p1 (s=1); v in units per unit s."""
    s = np.linspace(0.0, 1.0, n + 1)[:, None]
    h00 = 2 * s**3 - 3 * s**2 + 1
    h10 = s**3 - 2 * s**2 + s
    h01 = -2 * s**3 + 3 * s**2
    h11 = s**3 - s**2
    return h00 * p0 + h10 * v0 + h01 * p1 + h11 * v1


def _alloc(weights: np.ndarray, total: int) -> np.ndarray:
    """Integer counts summing to ``total`` in proportion to ``weights`` (largest remainder)."""
    w = np.maximum(np.asarray(weights, float), 1e-12)
    q = w / w.sum() * total
    n = np.floor(q).astype(int)
    rest = total - int(n.sum())
    if rest > 0:
        n[np.argsort(-(q - n), kind="stable")[:rest]] += 1
    return n


def _want(source: str, name: str, a: np.ndarray, shape: tuple[int, ...]) -> None:
    if a.shape != shape:
        raise ModelError(
            source, f"figure_models array {name!r} must have shape {shape}, got {a.shape}"
        )


def check_figure_arrays(
    arrays: dict[str, np.ndarray], labels: list[str], n_joints: int, source: str
) -> None:
    """Shapes and dtypes of the ``figure_models`` arrays against ``model.json`` (the
    skeleton's J joints, the units' labels): ``active`` (2*3J,) bool, ``angle_min`` /
    ``angle_max`` / ``centre`` (J, 3), ``home_root`` (3,); per unit ``uI_``: ``transmat``
    (P, P), ``startprob`` / ``occupancy`` (P,), ``means`` (P, Da), ``covars`` /
    ``resid_covars`` (P, Da, Da) with Da active dimensions, ``mean_angles`` (M, 3J),
    ``mean_root`` (M, 3), optional ``root_dev`` (C, M, 2). A missing array raises KeyError
    (the caller names it)."""
    d = 3 * n_joints
    active = np.asarray(arrays["active"])
    _want(source, "active", active, (2 * d,))
    if active.dtype != bool:
        raise ModelError(source, f"figure_models array 'active' must be bool, got {active.dtype}")
    da = int(active.sum())
    for k in ("angle_min", "angle_max", "centre"):
        _want(source, k, np.asarray(arrays[k]), (n_joints, 3))
    _want(source, "home_root", np.asarray(arrays["home_root"]), (3,))
    for i, _ in enumerate(labels):
        g = f"u{i}_"
        tm, ma = np.asarray(arrays[g + "transmat"]), np.asarray(arrays[g + "mean_angles"])
        p = tm.shape[0] if tm.ndim else 0
        m = ma.shape[0] if ma.ndim else 0
        if p < 1 or m < 1:
            raise ModelError(source, f"figure_models unit {i}: no states or no mean trajectory")
        want = {
            "transmat": (p, p),
            "startprob": (p,),
            "occupancy": (p,),
            "means": (p, da),
            "covars": (p, da, da),
            "mean_angles": (m, d),
            "mean_root": (m, 3),
        }
        if g + "resid_covars" in arrays:
            want["resid_covars"] = (p, da, da)
        if g + "root_dev" in arrays:
            c = np.asarray(arrays[g + "root_dev"])
            want["root_dev"] = (c.shape[0] if c.ndim == 3 else -1, m, 2)
        for k, shape in want.items():
            _want(source, g + k, np.asarray(arrays[g + k]), shape)


class _UnitConstants(NamedTuple):
    """What :meth:`FigureModels._unit_constants` keeps per unit."""

    grid: np.ndarray
    durations: np.ndarray
    cols: np.ndarray
    chol: np.ndarray
    tri: bool


class FigureModels:
    """The set H^d of dance figure models, loaded from a model directory section.

    Attributes
    ----------
    skeleton : the training skeleton
    fps : model frame rate (frames/s) of the training motion features
    labels : the bar-unit labels that have a model
    angle_min, angle_max : (J, 3) degrees, per-joint range seen in training
    centre : (J, 3) degrees, circular mean of each angle in training
    """

    def __init__(
        self,
        skeleton: Skeleton,
        fps: float,
        units: dict[str, FigureHMM],
        active: np.ndarray,
        angle_min: np.ndarray,
        angle_max: np.ndarray,
        centre: np.ndarray,
        home_root: np.ndarray,
        *,
        fallback: dict[str, str] | None = None,
        rule: str = "wrap",
        heading: bool = False,
    ) -> None:
        self.skeleton = skeleton
        self.fps = float(fps)
        self.units = units
        self.labels = list(units)
        self.active = np.asarray(active, bool)
        self.angle_min = np.asarray(angle_min, float)
        self.angle_max = np.asarray(angle_max, float)
        self.centre = np.asarray(centre, float)
        self.home_root = np.asarray(home_root, float)
        self.fallback = dict(fallback or {})
        self.rule = rule
        self.heading = bool(heading)
        self._d = skeleton.n_joints * 3
        #: the root's rotation order as axis indices (X, Y, Z = 0, 1, 2)
        self._root_axes = np.array(["XYZ".index(c) for c in skeleton.orders[0]], np.int64)
        self._consts: dict[int, tuple[FigureHMM, _UnitConstants]] = {}  # _unit_constants
        self._grids: dict[tuple[int, int, int], tuple[FigureHMM, tuple]] = {}  # _bar_grid
        self._flat_range: tuple[np.ndarray, ...] | None = None  # _wrap_clip
        self.home_heading = float(root_heading(skeleton, self.centre.reshape(-1, 3)[:1])[0])

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_model(
        cls, meta: dict, arrays: dict[str, np.ndarray], source: str = "model.json"
    ) -> FigureModels:
        """Build from ``model.json["figure_models"]`` and the npz group ``figure_models``."""
        if not isinstance(meta, dict) or meta.get("version") != SECTION_VERSION:
            raise ModelError(source, f"figure_models.version must be {SECTION_VERSION}")
        try:
            skel = Skeleton.from_dict(meta["skeleton"], source)
            fps = float(meta["fps"])
            labels = list(meta["labels"])
            check_figure_arrays(arrays, labels, skel.n_joints, source)
            if not (np.isfinite(fps) and fps > 0):
                raise ModelError(source, f"figure_models.fps must be > 0, got {fps}")
            units = {}
            for i, lab in enumerate(labels):
                info = meta["units"][lab]
                g = f"u{i}_"
                cov = np.asarray(arrays[g + "covars"], float)
                try:
                    chol = np.linalg.cholesky(cov)
                except np.linalg.LinAlgError:
                    raise ModelError(
                        source, f"figure_models unit {lab!r}: covariance not positive definite"
                    ) from None
                rc = np.asarray(arrays.get(g + "resid_covars", cov), float)
                try:
                    rchol = np.linalg.cholesky(rc)
                except np.linalg.LinAlgError:
                    raise ModelError(
                        source, f"figure_models unit {lab!r}: resid_covars not positive definite"
                    ) from None
                units[lab] = FigureHMM(
                    label=lab,
                    transmat=np.asarray(arrays[g + "transmat"], float),
                    startprob=np.asarray(arrays[g + "startprob"], float),
                    means=np.asarray(arrays[g + "means"], float),
                    covars=cov,
                    chol=chol,
                    resid_chol=rchol,
                    occupancy=np.asarray(arrays[g + "occupancy"], float),
                    mean_angles=np.asarray(arrays[g + "mean_angles"], float),
                    mean_root=np.asarray(arrays[g + "mean_root"], float),
                    n_train=float(info["n_frames_median"]),
                    n_bars=int(info["n_bars"]),
                    root_dev=_optional(arrays, g + "root_dev"),
                )
            return cls(
                skel,
                fps,
                units,
                arrays["active"],
                arrays["angle_min"],
                arrays["angle_max"],
                arrays["centre"],
                arrays["home_root"],
                fallback=meta.get("fallback", {}),
                rule=str(meta.get("rule", "wrap")),
                heading=bool(meta.get("root_heading", False)),
            )
        except KeyError as e:
            raise ModelError(source, f"figure_models: missing field or array {e}") from None
        except (TypeError, ValueError) as e:
            raise ModelError(source, f"figure_models: bad field ({e})") from None

    @classmethod
    def load(cls, model_dir: str) -> FigureModels:
        """Load from a model directory written by ``l2d train``."""
        from learn2dance.realtime.modeldir import load_model_dir

        meta, arrays = load_model_dir(model_dir)
        if "figure_models" not in meta or "figure_models" not in arrays:
            raise ModelError(
                f"{model_dir}/model.json", "no figure_models section (train with motion)"
            )
        return cls.from_model(
            meta["figure_models"], arrays["figure_models"], f"{model_dir}/model.json"
        )

    # ------------------------------------------------------------------ helpers
    def resolve(self, label: str, meter: int | None = None) -> FigureHMM:
        """The model of a bar unit (``"LABEL@METER"`` first when the unit was trained in
        several meters); units without one use the fallback chosen in training."""
        if meter is not None and f"{label}@{meter}" in self.units:
            return self.units[f"{label}@{meter}"]
        if label in self.units:
            return self.units[label]
        fb = self.fallback.get(label)
        if fb in self.units:
            return self.units[fb]
        base = label.split("#", 1)[0].split("@", 1)[0]
        for lab in self.labels:  # another bar of the same figure
            if lab.split("#", 1)[0].split("@", 1)[0] == base:
                return self.units[lab]
        if not self.labels:
            raise ModelError("figure_models", "no figure models")
        return self.units[self.labels[0]]

    def wrap_to_range(self, angles: np.ndarray) -> np.ndarray:
        """Shift angles (..., J, 3) by multiples of 360° to within ±180° of ``centre``."""
        return self._wrap_clip(angles, False)

    def clip(self, angles: np.ndarray) -> np.ndarray:
        """Wrap (:meth:`wrap_to_range`) then clip to the training range per joint angle."""
        return self._wrap_clip(angles, True)

    def _wrap_clip(self, angles: np.ndarray, clip: bool) -> np.ndarray:
        """:func:`~.pose_kernels.wrap_clip` of angles (..., J, 3) (a new array). The
        kernel's module (numba) is imported at the first call: loading a model does not
        need it (``FigureStream`` calls this when it is built)."""
        from learn2dance.realtime.motion import pose_kernels as pk

        a = np.asarray(angles, dtype=float)
        if self._flat_range is None:  # the range as flat contiguous arrays, made once
            self._flat_range = tuple(
                np.ascontiguousarray(x, dtype=float).reshape(-1)
                for x in (self.centre, self.angle_min, self.angle_max)
            )
        c, lo, hi = self._flat_range
        shape = a.shape if a.shape[-2:] == self.centre.shape else None
        if shape is None:  # broadcast as numpy would (e.g. one joint's 3 angles)
            shape = np.broadcast_shapes(a.shape, self.centre.shape)
            a = np.broadcast_to(a, shape)
        a = a.reshape(-1, c.size)  # a copy where a is not contiguous: then it is
        out = np.empty_like(a)
        pk.wrap_clip(a, c, lo, hi, clip, out)
        return out.reshape(shape)

    # ------------------------------------------------------------------ generation
    def _unit_constants(self, u: FigureHMM) -> _UnitConstants:
        """A unit's constants, computed at its first bar (read-only; the units do not
        change): the phase grid of its mean trajectory, its expected state durations, and
        what the sampled deviation's angle part (the model columns below ``_d``) needs
        (:func:`~.pose_kernels.state_deviation`): the unit's first ``m = len(cols)``
        columns (``cols``: their model columns) when its factors are lower-triangular
        there (``tri``), otherwise all of them, and ``chol`` (P, m, m) the factors'
        leading blocks, contiguous."""
        hit = self._consts.get(id(u))
        if hit is not None and hit[0] is u:
            return hit[1]
        grid = np.linspace(0.0, 1.0, u.mean_angles.shape[0])
        dur = u.expected_durations()
        grid.setflags(write=False)
        dur.setflags(write=False)
        full = np.flatnonzero(self.active)
        m = int(np.searchsorted(full, self._d))
        chol = np.asarray(u.resid_chol, dtype=np.float64)
        if np.any(chol[:, :m, m:] != 0):
            m = full.size
        tri = not np.any(np.triu(chol[:, :m, :m], 1))
        c = _UnitConstants(grid, dur, full[:m], np.ascontiguousarray(chol[:, :m, :m]), tri)
        self._consts[id(u)] = (u, c)
        return c

    def _bar_grid(
        self, u: FigureHMM, n: int, k: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(phases (n+1,), mean angles (n+1, D), mean root (n+1, 3), state counts (P,)
        of the k n oversampled frames)`` of a bar of ``n`` frames of unit ``u``: the mean
        trajectory resampled and the expected durations allotted (read-only; the last 64
        (unit, n, k) are kept: at a steady tempo the bars of a figure repeat their length)."""
        key = (id(u), int(n), int(k))
        hit = self._grids.get(key)
        if hit is not None and hit[0] is u:
            return hit[1]
        uc = self._unit_constants(u)
        ph = np.arange(n + 1) / n
        mu, root = _interp_rows(ph, uc.grid, u.mean_angles, u.mean_root)
        counts = _alloc(uc.durations, k * n).astype(np.int64)
        for a in (ph, mu, root):  # (counts stays writable: the kernel's argument type)
            a.setflags(write=False)
        if len(self._grids) >= 64:
            del self._grids[next(iter(self._grids))]  # the oldest
        self._grids[key] = (u, (ph, mu, root, counts))
        return ph, mu, root, counts

    def place_bar(
        self, a: np.ndarray, r: np.ndarray, heading: float, pos: np.ndarray, recentre: float
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """Put a generated bar (``a`` (n, D) flat degrees, ``r`` (n, 3) from
        :meth:`generate_bar`) into the world: root rotation turned to ``heading`` (radians)
        when the model is heading-relative, root x/z displacement rotated likewise and
        added to ``pos`` minus the recentring pull. Returns ``(a, root, end heading)``."""
        a = np.array(a, float)
        n = a.shape[0]
        ph = np.arange(n) / max(n - 1, 1)
        d = np.zeros((n, 3))
        d[:, [0, 2]] = r[:, [0, 2]] - r[0, [0, 2]]
        end_h = heading
        if self.heading:  # Ry(heading) @ the root rotations, unwrapped: one compiled call
            from learn2dance.realtime.motion.pose_kernels import turn_root

            turned = np.empty((n, 3))
            end_h = heading + turn_root(
                np.ascontiguousarray(a[:, :3]), self._root_axes, float(heading), turned
            )
            a[:, :3] = turned
            d = d @ _ry(heading).T
        pull = recentre * (pos[[0, 2]] - self.home_root[[0, 2]])
        root = r.copy()
        root[:, [0, 2]] = pos[[0, 2]] + d[:, [0, 2]] - ph[:, None] * pull
        return a, root, end_h

    def generate_bar(
        self,
        label: str,
        n_frames: int,
        rng: np.random.Generator,
        *,
        K: int = 4,
        variation: float = 1.0,
        smooth: float = 0.0,
        envelope: bool = False,
        meter: int | None = None,
        z: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """One bar as L + 1 samples at phases k / L, k = 0..L (the last one is the pose
        at the next bar's start), unwrapped, unclipped.

        ``z``: standard normal draws to use, at least (K L, D) (the first K L rows are
        used); default: drawn from ``rng`` here. (The live stream draws them ahead, in a
        quiet audio block, see :meth:`~.pose_stream.FigureStream.prepare`.)

        Returns ``(angles (L+1, J, 3) degrees, root (L+1, 3))`` with root x/z relative to
        the bar start and y absolute.
        """
        L = int(n_frames)
        if L < 1:
            raise ParameterError(f"generate: n_frames must be >= 1, got {n_frames}")
        if K < 1:
            raise ParameterError(f"generate: K must be >= 1, got {K}")
        u = self.resolve(label, meter)
        ph, mu, root, counts = self._bar_grid(u, L, K)
        d = u.means.shape[1]
        if z is not None and z.ndim == 2 and z.shape[0] >= K * L and z.shape[1] == d:
            z = z[: K * L]
        else:
            z = rng.standard_normal((K * L, d))
        # each oversampled frame draws its state's Gaussian (instance-variation covariance,
        # see offline.figure_training); only the deviation from the state mean is used
        # (the mean motion comes from the mean trajectory), and only its angle columns,
        # which lower-triangular factors make from the draws' first columns alone; the K
        # oversampled frames of an output frame are averaged (downsampled by K), in one
        # compiled call (the draws of a frame and state are summed before the product)
        from learn2dance.realtime.motion.pose_kernels import state_deviation

        uc = self._unit_constants(u)
        x = np.empty((L, uc.cols.size))
        zc = np.ascontiguousarray(z, dtype=np.float64)
        state_deviation(zc, counts, uc.chol, int(K), uc.tri, x)
        e = np.zeros((L, self.active.size))
        e[:, uc.cols] = x
        e = e[:, : self._d] * (u.n_train / L)  # degrees per output frame
        dmu = np.diff(mu, axis=0)  # (L, D): forward differences of the mean, per output frame
        if smooth > 0:
            e = _gauss_smooth(e, smooth)
        if envelope:
            sp = np.abs(dmu)
            e = e * np.minimum(sp / (np.sqrt(np.mean(sp**2, axis=0)) + 1e-6), 2.0)
        r = np.concatenate([np.zeros((1, self._d)), np.cumsum(e, axis=0)])
        r -= ph[:, None] * r[-1]
        ang = mu + float(variation) * r
        if u.root_dev is not None and u.root_dev.shape[0] and variation:
            # the bar's own travel: the units' bars differ in step length and direction
            # (drawn after the angles' normals, so ``z`` keeps its meaning)
            # (``root`` is the cached mean path, read-only: a new array)
            c = rng.standard_normal(u.root_dev.shape[0]) * float(variation)
            grid = self._unit_constants(u).grid
            (dev,) = _interp_rows(ph, grid, np.tensordot(c, u.root_dev, axes=1))
            root = root.copy()
            root[:, [0, 2]] += dev
        return ang.reshape(L + 1, -1, 3), root

    def generate(
        self,
        label: str,
        n_frames: int,
        rng: np.random.Generator,
        *,
        clip: bool = True,
        **bar_kw: Any,
    ) -> np.ndarray:
        """Joint angles (n_frames, J, 3), degrees, of one bar of unit ``label`` (IV-B):
        :meth:`generate_bar` (``bar_kw``: its keywords K, variation, smooth, envelope,
        meter, z) without the next bar's start sample, clipped to the training range
        unless ``clip`` is False."""
        ang, _ = self.generate_bar(label, n_frames, rng, **bar_kw)
        ang = ang[:-1]
        return self.clip(ang) if clip else ang

    def generate_sequence(
        self,
        labels: Sequence[str],
        bar_frames: Sequence[int],
        rng: np.random.Generator,
        *,
        delta: int | None = None,
        K: int = 4,
        variation: float = 1.0,
        smooth: float = 0.0,
        envelope: bool = False,
        meter: int | None = None,
        recentre: float = 0.25,
        clip: bool = True,
        adaptive: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Consecutive bars, smoothed at the boundaries.

        Parameters
        ----------
        labels : bar-unit label per bar
        bar_frames : frames per bar at the output rate (each >= 1)
        rng : random generator (same seed -> same frames)
        delta : half-width (frames) of the cubic smoothing window at each boundary;
            default ``round(0.2 * fps)`` of the model; at most a third of the shorter of
            the two bars; 0 disables smoothing
        K : oversampling factor
        variation : scale of the HMM-sampled deviation from the mean trajectory
        smooth, envelope : see the module docstring
        meter : beats per bar, to pick per-meter models of a unit (None: the default one)
        recentre : fraction of the root's offset from home removed per bar (0 = free travel)
        clip : clip angles to the training range
        adaptive : widen a boundary's window (up to half of the shorter bar) until the
            smoothing curve moves no joint faster than the motion around it
            (:meth:`_boundary_window`); False: the fixed ``delta``

        Returns
        -------
        ``(root_pos (F, 3), angles (F, J, 3))`` with F = sum(bar_frames), degrees.
        """
        if len(labels) != len(bar_frames):
            raise ParameterError(
                "generate_sequence: labels and bar_frames must have the same length"
            )
        if not labels:
            return np.zeros((0, 3)), np.zeros((0, self.skeleton.n_joints, 3))
        delta = max(1, round(0.2 * self.fps)) if delta is None else int(delta)
        bar_kw = {"K": K, "variation": variation, "smooth": smooth, "envelope": envelope}
        angs, roots = self._placed_bars(labels, bar_frames, rng, bar_kw, meter, recentre)
        # concatenate (drop each bar's end sample), keep the end samples for velocities
        flat = np.concatenate([a[:-1] for a in angs])
        rflat = np.concatenate([r[:-1] for r in roots])
        both = np.concatenate([flat, rflat], axis=1)
        self._smooth_boundaries(both, [a.shape[0] - 1 for a in angs], delta, adaptive)
        ang = both[:, : self._d].reshape(-1, self.skeleton.n_joints, 3)
        ang = self.clip(ang) if clip else self.wrap_to_range(ang)
        return both[:, self._d :], ang

    def _placed_bars(
        self,
        labels: Sequence[str],
        bar_frames: Sequence[int],
        rng: np.random.Generator,
        bar_kw: dict,
        meter: int | None,
        recentre: float,
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Each bar generated (``bar_kw``: K, variation, smooth, envelope of
        :meth:`generate_bar`) and placed after the previous one: (angles (n + 1, D) per bar,
        on the previous bar's 360° branch; root positions (n + 1, 3) per bar)."""
        angs, roots = [], []
        pos = self.home_root.copy()
        heading = self.home_heading
        prev_end = None
        for lab, n in zip(labels, bar_frames, strict=True):
            a, r = self.generate_bar(lab, int(n), rng, meter=meter, **bar_kw)
            a, rr, heading = self.place_bar(a.reshape(a.shape[0], -1), r, heading, pos, recentre)
            if prev_end is not None:  # align the 360° branch to the previous bar's end
                a += 360.0 * np.round((prev_end - a[0]) / 360.0)
            pos = rr[-1].copy()
            prev_end = a[-1]
            angs.append(a)
            roots.append(rr)
        return angs, roots

    def _smooth_boundaries(
        self, both: np.ndarray, lengths: list[int], delta: int, adaptive: bool
    ) -> None:
        """Replace the frames around each bar boundary of ``both`` (F, D + 3; bars of
        ``lengths`` frames) by the Hermite curve (in place)."""
        b = 0
        for i in range(len(lengths) - 1):
            n_a, n_b = lengths[i], lengths[i + 1]
            b += n_a
            d = min(delta, n_a // 3, n_b // 3) if min(n_a, n_b) >= 3 else 0
            if d < 1:
                continue
            if adaptive:
                d = self._boundary_window(both, b, d, min(n_a, n_b) // 2 - 1)
            both[b - d : b + d + 1] = self._boundary_curve(both, b, d)

    @staticmethod
    def _boundary_curve(both: np.ndarray, b: int, d: int) -> np.ndarray:
        """Cubic Hermite replacing frames ``b - d .. b + d`` of ``both`` (F, D + 3): it
        matches position and velocity at both window ends."""
        lo, hi = b - d, b + d
        p0, p1 = both[lo], both[hi]
        v0 = both[lo] - both[lo - 1] if lo >= 1 else both[lo + 1] - both[lo]
        v1 = both[hi + 1] - both[hi] if hi + 1 < both.shape[0] else both[hi] - both[hi - 1]
        return _hermite(p0, v0 * 2 * d, p1, v1 * 2 * d, 2 * d)

    def _boundary_window(self, both: np.ndarray, b: int, d0: int, d_max: int) -> int:
        """Half-width of the smoothing window at boundary frame ``b``: the smallest
        ``d >= d0`` (at most ``d_max``, the bars' half lengths) whose Hermite moves no
        joint faster (largest FK joint step per frame) than the motion just outside the
        window does; if none does, the ``d`` with the slowest window.

        A fixed window must cover in 2 d frames both the figures' own motion and the gap
        between the two units' mean poses at the boundary; where that gap is large the
        curve would move faster than the dancer ever does. Widening the window spreads
        the gap over more frames instead (no per-piece tuning)."""
        from learn2dance.realtime.motion.kinematics import forward_kinematics

        n_j = self.skeleton.n_joints
        best, best_m = d0, math.inf
        for d in range(d0, max(d0, d_max) + 1):
            lo, hi = b - d, b + d
            a0, a1 = max(lo - d, 0), min(hi + d, both.shape[0] - 1)
            seg = both[a0 : a1 + 1].copy()
            pos0, _ = forward_kinematics(
                self.skeleton, seg[:, self._d :], seg[:, : self._d].reshape(-1, n_j, 3)
            )
            step0 = np.linalg.norm(np.diff(pos0, axis=0), axis=2).max(axis=1)
            seg[lo - a0 : hi - a0 + 1] = self._boundary_curve(both, b, d)
            pos, _ = forward_kinematics(
                self.skeleton, seg[:, self._d :], seg[:, : self._d].reshape(-1, n_j, 3)
            )
            step = np.linalg.norm(np.diff(pos, axis=0), axis=2).max(axis=1)
            inner = float(step[lo - a0 : hi - a0].max())
            outer = np.concatenate([step0[: lo - a0], step0[hi - a0 :]])
            ref = float(outer.max()) if outer.size else math.inf
            if inner <= ref:
                return d
            if inner < best_m:
                best, best_m = d, inner
        return best

    # ------------------------------------------------------------------ scoring
    def log_likelihood(self, label: str, features: np.ndarray, meter: int | None = None) -> float:
        """Mean per-frame log-likelihood of motion features (F, 2 D) under unit ``label``'s
        HMM (forward algorithm, natural log). Features at the model fps."""
        u = self.resolve(label, meter)
        x = np.asarray(features, float)[:, self.active]
        if x.shape[0] < 1:
            raise ParameterError("log_likelihood: no frames")
        p, da = u.means.shape
        logb = np.empty((x.shape[0], p))
        for i in range(p):
            diff = x - u.means[i]
            sol = np.linalg.solve(u.chol[i], diff.T)  # (Da, F)
            logdet = 2.0 * np.sum(np.log(np.diag(u.chol[i])))
            logb[:, i] = -0.5 * (np.sum(sol**2, axis=0) + logdet + da * math.log(2 * math.pi))
        with np.errstate(divide="ignore"):
            logA = np.log(u.transmat)
            alpha = np.log(u.startprob) + logb[0]
        for t in range(1, x.shape[0]):
            alpha = _logsumexp(alpha[:, None] + logA, axis=0) + logb[t]
        return float(_logsumexp(alpha, axis=0) / x.shape[0])

    def features(self, angles: np.ndarray) -> np.ndarray:
        """Motion features (F, 2 D) of angles (F, J, 3) with this model's rule."""
        return motion_features(angles, rule=self.rule)


def _gauss_smooth(x: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian low-pass along axis 0 (sigma in samples), edges reflected (the sample at
    the edge not repeated; repeated when there are too few samples to reflect): one
    ``scipy.ndimage.correlate1d`` pass (the kernel is symmetric)."""
    k = _gauss_kernel(float(sigma))
    r = k.size // 2
    return correlate1d(x, k, axis=0, mode="mirror" if x.shape[0] > r else "nearest")


@functools.lru_cache(maxsize=8)
def _gauss_kernel(sigma: float) -> np.ndarray:
    """The normalised Gaussian taps of :func:`_gauss_smooth` (read-only, made once)."""
    r = max(1, int(np.ceil(3 * sigma)))
    k = np.exp(-0.5 * (np.arange(-r, r + 1) / sigma) ** 2)
    k /= k.sum()
    k.setflags(write=False)
    return k


def _logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    with np.errstate(divide="ignore"):  # all -inf (unreachable state) -> -inf
        return np.squeeze(m, axis=axis) + np.log(np.sum(np.exp(a - m), axis=axis))


def _optional(arrays: dict[str, np.ndarray], key: str) -> np.ndarray | None:
    """``arrays[key]`` as floats, None if absent (a model trained before it existed)."""
    return np.asarray(arrays[key], float) if key in arrays else None


def _interp_rows(x: np.ndarray, xp: np.ndarray, *fps: np.ndarray) -> tuple[np.ndarray, ...]:
    """np.interp applied to every column of each fp (N, D) at points x (one search and one
    set of weights for all of them)."""
    idx = np.clip(np.searchsorted(xp, x, side="right") - 1, 0, len(xp) - 2)
    w = ((x - xp[idx]) / (xp[idx + 1] - xp[idx]))[:, None]
    w1 = 1 - w
    out = []
    for fp in fps:
        fp = np.asarray(fp, float)
        out.append(fp[idx] * w1 + fp[idx + 1] * w)
    return tuple(out)
