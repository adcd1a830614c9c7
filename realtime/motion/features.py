"""Dance motion features of the paper (Section II-B): first and second differences of
joint angles, with the wrap-around update of eq. 5.

Units and order
---------------
- Input angles are **degrees**, Euler angles per joint in the joint's BVH rotation order
  (``skeleton.orders[j]``, see :mod:`learn2dance.realtime.motion.kinematics`); ``angles[f, j, k]``
  is the angle about axis ``orders[j][k]``. They are 360-periodic.
- Output differences are **degrees per frame** at the motion's frame rate.

Eq. 4 and 5
-----------
Eq. 4 is the central difference ``D[n] = (f[n+1] - f[n-1]) / 2``. Eq. 5 removes the
jumps that a periodic angle makes when it crosses the ±180° cut: ``D - 180`` if
``D > 90``, ``D + 180`` if ``D < -90``. Note that the thresholds apply to the *halved*
difference: a crossing changes ``f[n+1] - f[n-1]`` by ±360°, hence ``D`` by ±180°, and
"``|D| > 90``" is exactly "``|f[n+1] - f[n-1]| > 180``". So eq. 5 is, for degrees with a
360° period, the same as wrapping the full difference into (-180°, 180°] before halving
(``rule="wrap"``, the default here), as long as the true motion moves less than 180°
in two frames. ``rule="paper"`` applies eq. 5 literally (one correction of ±180°), which
gives the same numbers whenever ``|f[n+1] - f[n-1]| < 540°``.

The first and last frames use one-sided differences (``f[1] - f[0]``, wrapped), so the
output has as many frames as the input. Second differences apply eq. 4 to the first
differences (which are no longer periodic, so no wrapping).
"""

from __future__ import annotations

import numpy as np

from learn2dance.realtime.errors import ParameterError


def wrap_difference(d: np.ndarray) -> np.ndarray:
    """Wrap angle differences (degrees) into (-180, 180]."""
    d = np.asarray(d, float)
    return 180.0 - np.mod(180.0 - d, 360.0)


def angle_difference(angles: np.ndarray, *, rule: str = "wrap") -> np.ndarray:
    """Eq. 4 + 5: wrapped central first differences of angles, degrees per frame.

    Parameters
    ----------
    angles : (F, ...) degrees, time on axis 0, F >= 2
    rule : ``"wrap"`` (wrap the two-frame difference into (-180, 180], then halve) or
        ``"paper"`` (halve, then eq. 5: -180 if > 90, +180 if < -90)

    Returns
    -------
    (F, ...) first differences; ``out[0] = f[1] - f[0]``, ``out[-1] = f[-1] - f[-2]``
    (wrapped the same way).
    """
    a = np.asarray(angles, float)
    if a.ndim < 1 or a.shape[0] < 2:
        raise ParameterError(f"angle_difference: need at least 2 frames, got shape {a.shape}")
    if rule not in ("wrap", "paper"):
        raise ParameterError(f"angle_difference: rule must be 'wrap' or 'paper', got {rule!r}")
    out = np.empty_like(a)
    if rule == "wrap":
        out[1:-1] = wrap_difference(a[2:] - a[:-2]) / 2.0
        out[0] = wrap_difference(a[1] - a[0])
        out[-1] = wrap_difference(a[-1] - a[-2])
        return out
    d = (a[2:] - a[:-2]) / 2.0
    d = np.where(d > 90.0, d - 180.0, np.where(d < -90.0, d + 180.0, d))
    out[1:-1] = d
    # one-sided ends: the full one-frame difference, same rule in its own scale
    for dst, e in ((0, a[1] - a[0]), (-1, a[-1] - a[-2])):
        out[dst] = np.where(e > 180.0, e - 360.0, np.where(e < -180.0, e + 360.0, e))
    return out


def central_difference(x: np.ndarray) -> np.ndarray:
    """Eq. 4 without wrapping (for non-periodic signals), one-sided at the ends."""
    x = np.asarray(x, float)
    if x.shape[0] < 2:
        raise ParameterError(f"central_difference: need at least 2 frames, got {x.shape}")
    return np.gradient(x, axis=0)


def motion_features(angles: np.ndarray, *, rule: str = "wrap") -> np.ndarray:
    """Eq. 6: per frame ``[Δf, Δ²f]`` of the flattened joint angles.

    Parameters
    ----------
    angles : (F, J, 3) or (F, D) degrees
    rule : see :func:`angle_difference`

    Returns
    -------
    (F, 2 D) with D = J * 3: the first D columns are Δf (degrees/frame), the last D are
    Δ²f (degrees/frame²).
    """
    a = np.asarray(angles, float)
    if a.ndim == 3:
        a = a.reshape(a.shape[0], -1)
    if a.ndim != 2:
        raise ParameterError(f"motion_features: angles must be (F, J, 3) or (F, D), got {a.shape}")
    if a.shape[0] < 3:
        raise ParameterError(f"motion_features: need at least 3 frames, got {a.shape[0]}")
    d1 = angle_difference(a, rule=rule)
    d2 = central_difference(d1)
    return np.concatenate([d1, d2], axis=1)


def unwrap_degrees(angles: np.ndarray) -> np.ndarray:
    """Remove ±360° jumps along time (axis 0): the integral of the wrapped differences."""
    a = np.asarray(angles, float)
    return np.unwrap(a, period=360.0, axis=0)


def root_features(root_pos: np.ndarray) -> np.ndarray:
    """Optional root-translation features: central first differences (F, 3), units/frame."""
    return central_difference(np.asarray(root_pos, float).reshape(-1, 3))
