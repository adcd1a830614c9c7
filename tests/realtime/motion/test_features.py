"""Eq. 4-6 motion features and the eq. 5 wrap-around rule."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.features import (
    angle_difference,
    motion_features,
    unwrap_degrees,
    wrap_difference,
)
from learn2dance.realtime.motion.kinematics import wrap_degrees


def test_wrap_difference_range():
    d = np.array([-540.0, -360, -190, -180, -179, 0, 179, 180, 181, 359, 360, 540])
    w = wrap_difference(d)
    assert np.all(w > -180) and np.all(w <= 180)
    np.testing.assert_allclose(np.mod(w - d, 360.0) % 360.0, 0.0, atol=1e-9)
    assert wrap_difference(np.array(-180.0)) == 180.0


@pytest.mark.parametrize("rule", ["wrap", "paper"])
def test_wrap_rule_removes_180_jumps(rule):
    # a joint spinning at +7 deg/frame and one at -9 deg/frame, stored wrapped to [-180, 180)
    n = 200
    true = np.stack([100 + 7.0 * np.arange(n), -150 - 9.0 * np.arange(n)], axis=1)
    stored = wrap_degrees(true)
    assert np.abs(np.diff(stored, axis=0)).max() > 300  # the raw data jumps at +-180
    naive = (stored[2:] - stored[:-2]) / 2
    assert np.abs(naive).max() > 90  # unwrapped eq. 4 alone has the jumps
    d = angle_difference(stored, rule=rule)
    np.testing.assert_allclose(d[:, 0], 7.0, atol=1e-9)
    np.testing.assert_allclose(d[:, 1], -9.0, atol=1e-9)
    # second differences of a constant-speed spin are zero: no spikes left
    f = motion_features(stored, rule=rule)
    np.testing.assert_allclose(f[:, 2:], 0.0, atol=1e-9)


def test_paper_rule_is_eq5_on_halved_difference():
    a = np.array([[170.0], [179.0], [-172.0]])  # crosses +180 between frames 1 and 2
    d_paper = angle_difference(a, rule="paper")
    # eq. 4: (-172 - 170) / 2 = -171 < -90 -> + 180 = 9
    assert d_paper[1, 0] == pytest.approx(9.0)
    assert d_paper[1, 0] == pytest.approx(angle_difference(a)[1, 0])


def test_rules_agree_on_random_smooth_motion(rng):
    true = np.cumsum(rng.normal(0, 20, size=(300, 6)), axis=0)
    stored = wrap_degrees(true)
    d_w = angle_difference(stored, rule="wrap")
    d_p = angle_difference(stored, rule="paper")
    np.testing.assert_allclose(d_w, d_p, atol=1e-9)
    np.testing.assert_allclose(d_w, np.gradient(true, axis=0), atol=1e-9)
    np.testing.assert_allclose(
        unwrap_degrees(stored) - unwrap_degrees(stored)[0], true - true[0], atol=1e-9
    )


def test_feature_shapes_and_units(rng):
    ang = rng.normal(size=(50, 4, 3))
    f = motion_features(ang)
    assert f.shape == (50, 24)
    # linear ramp: d1 = slope per frame, d2 = 0
    ramp = np.arange(10.0)[:, None] * np.array([[2.0, -3.0]])
    f = motion_features(ramp)
    np.testing.assert_allclose(f[:, :2], [[2.0, -3.0]] * 10)
    np.testing.assert_allclose(f[:, 2:], 0.0)
    with pytest.raises(ParameterError):
        motion_features(np.zeros((2, 3)))
    with pytest.raises(ParameterError):
        angle_difference(np.zeros((5, 2)), rule="other")
