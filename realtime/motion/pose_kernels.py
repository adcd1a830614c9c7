"""Compiled (numba ``njit``, cached on disk) arithmetic of the pose stream: per frame, a
bar trajectory evaluated at a phase with its bar-start Hermite correction
(:func:`traj_eval`, :class:`~.pose_stream.FigureStream`) and the angle wrap / clip of the
figure models (:func:`wrap_clip`, :meth:`~.figure_models.FigureModels.clip`); per bar, the
figure HMM's sampled deviation (:func:`state_deviation`) and the root rotations turned to
the dancer's heading (:func:`turn_root`, :meth:`~.figure_models.FigureModels.place_bar`).
One call each instead of dozens of numpy operations on small arrays, checked against
those operations in the tests."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def traj_eval(
    traj: np.ndarray,
    phase: float,
    corr: bool,
    dp: np.ndarray,
    dv: np.ndarray,
    dph: float,
    val: np.ndarray,
    vel: np.ndarray,
) -> None:
    """``val`` = the trajectory ``traj`` (G+1, D) on the phase grid k / G, linearly
    interpolated at ``phase`` (clamped to [0, 1]), ``vel`` its slope per phase; with
    ``corr``, before phase ``dph`` the cubic Hermite that adds ``dp`` (position) and
    ``dv`` (velocity per phase) at phase 0 and fades to zero at ``dph``."""
    g = traj.shape[0] - 1
    x = min(max(phase, 0.0), 1.0) * g
    i = min(int(x), g - 1)
    w = x - i
    for d in range(traj.shape[1]):
        val[d] = traj[i, d] * (1 - w) + traj[i + 1, d] * w
        vel[d] = (traj[i + 1, d] - traj[i, d]) * g
    if corr and phase < dph:
        s = max(phase, 0.0) / dph
        h00 = 2 * s**3 - 3 * s**2 + 1
        h10 = s**3 - 2 * s**2 + s
        dh00 = (6 * s**2 - 6 * s) / dph
        dh10 = (3 * s**2 - 4 * s + 1) / dph
        for d in range(traj.shape[1]):
            val[d] = val[d] + h00 * dp[d] + h10 * dph * dv[d]
            vel[d] = vel[d] + dh00 * dp[d] + dh10 * dph * dv[d]


@njit(cache=True)
def wrap_clip(
    a: np.ndarray, centre: np.ndarray, lo: np.ndarray, hi: np.ndarray, clip: bool, out: np.ndarray
) -> None:
    """Rows of ``a`` (N, M): each value shifted by a multiple of 360 to within +-180 of
    ``centre`` (M,), then (``clip``) clipped to ``[lo, hi]`` (M,), into ``out`` (N, M)."""
    for n in range(a.shape[0]):
        for m in range(a.shape[1]):
            c = centre[m]
            v = c + (a[n, m] - c + 180.0) % 360.0 - 180.0
            if clip:  # np.clip: max with lo, then min with hi (NaN stays NaN)
                if v < lo[m]:
                    v = lo[m]
                if v > hi[m]:
                    v = hi[m]
            out[n, m] = v


@njit(cache=True, fastmath={"reassoc", "contract"})
def state_deviation(
    z: np.ndarray, counts: np.ndarray, chol: np.ndarray, k: int, tri: bool, x: np.ndarray
) -> None:
    """The figure HMM's sampled deviation of one bar (:meth:`~.figure_models.FigureModels.
    generate_bar`): the ``k`` oversampled rows of each output frame drawn from their
    states' Gaussians and averaged. Rows ``z`` (k L, >= m) of standard normals are given
    to the states in order (``counts`` (S,) rows each, summing to k L); output frame ``f``
    is ``x[f] = sum over its rows r of chol[s(r)] @ z[r, :m] / k`` into ``x`` (L, m),
    ``chol`` (S, m, m). The rows of one frame and state are summed before the product (it
    is linear); ``tri``: the factors are lower-triangular, so the zeros above the
    diagonal are skipped. The sums may be reordered (``fastmath`` reassociation: rounding
    only; the numbers are random draws)."""
    n_out, m = x.shape
    acc = np.empty(m)
    for f in range(n_out):
        for i in range(m):
            x[f, i] = 0.0
    r0 = 0
    for s in range(counts.shape[0]):
        a, b = r0, r0 + counts[s]
        r0 = b
        f = a // k
        while f * k < b and f < n_out:
            lo, hi = max(a, f * k), min(b, (f + 1) * k)
            for j in range(m):
                acc[j] = 0.0
            for r in range(lo, hi):
                for j in range(m):
                    acc[j] += z[r, j]
            for i in range(m):
                t = 0.0
                for j in range(i + 1 if tri else m):
                    t += chol[s, i, j] * acc[j]
                x[f, i] += t
            f += 1
    for f in range(n_out):
        for i in range(m):
            x[f, i] /= k


@njit(cache=True)
def _rotate_axis(m: np.ndarray, axis: int, angle_deg: float) -> None:
    """``m = m @ R_axis(angle)`` in place (``kinematics.axis_rotation``'s matrix)."""
    a = angle_deg * (math.pi / 180.0)
    c, s = math.cos(a), math.sin(a)
    j, k = (axis + 1) % 3, (axis + 2) % 3
    for r in range(3):
        mj, mk = m[r, j], m[r, k]
        m[r, j] = mj * c + mk * s
        m[r, k] = -mj * s + mk * c


@njit(cache=True)
def _wrap_step(dd: float, period: float) -> float:
    """``np.unwrap``'s correction of one step ``dd`` (discontinuity ``period / 2``)."""
    high = period / 2.0
    ddmod = (dd + high) % period - high
    if ddmod == -high and dd > 0:
        ddmod = high
    return 0.0 if abs(dd) < high else ddmod - dd


@njit(cache=True)
def turn_root(angles: np.ndarray, axes: np.ndarray, heading: float, out: np.ndarray) -> float:
    """A heading-relative bar's root rotations turned to ``heading`` (radians):
    ``out`` (n, 3) = the Euler angles (degrees, order ``axes``, e.g. ZXY = 2, 0, 1) of
    ``Ry(heading) @ R(angles[f])``, unwrapped over the frames (period 360), as
    :meth:`~.figure_models.FigureModels.place_bar` does with ``euler_to_matrix``,
    ``matrix_to_euler`` and ``np.unwrap``. Returns the bar's own heading change (the
    unwrapped heading of its last frame minus its first; heading = ``atan2(R[0, 2],
    R[2, 2])``)."""
    n = angles.shape[0]
    i, j, k = axes[0], axes[1], axes[2]
    sign = 1.0 if (j - i) % 3 == 1 else -1.0
    ch, sh = math.cos(heading), math.sin(heading)
    m = np.empty((3, 3))
    raw, corr = np.zeros(3), np.zeros(3)
    turn = 0.0
    prev_h = 0.0
    for f in range(n):
        for r in range(3):
            for c in range(3):
                m[r, c] = 1.0 if r == c else 0.0
        for q in range(3):
            _rotate_axis(m, axes[q], angles[f, q])
        h = math.atan2(m[0, 2], m[2, 2])
        if f > 0:
            turn += h - prev_h + _wrap_step(h - prev_h, 2.0 * math.pi)
        prev_h = h
        for c in range(3):  # m = Ry(heading) @ m
            m0, m2 = m[0, c], m[2, c]
            m[0, c] = ch * m0 + sh * m2
            m[2, c] = -sh * m0 + ch * m2
        sb = min(max(sign * m[i, k], -1.0), 1.0)
        b = math.asin(sb)
        if math.cos(b) < 1e-8:  # gimbal lock: everything into the first angle
            a, c3 = math.atan2(sign * m[k, j], m[j, j]), 0.0
        else:
            a = math.atan2(-sign * m[j, k], m[k, k])
            c3 = math.atan2(-sign * m[i, j], m[i, i])
        e = (a * (180.0 / math.pi), b * (180.0 / math.pi), c3 * (180.0 / math.pi))
        for q in range(3):  # np.unwrap: each raw value plus the corrections so far
            if f > 0:
                corr[q] += _wrap_step(e[q] - raw[q], 360.0)
            raw[q] = e[q]
            out[f, q] = e[q] + corr[q]
    return turn
