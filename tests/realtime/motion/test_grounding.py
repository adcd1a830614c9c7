"""Grounding and foot contacts (realtime.motion.grounding): the Euler branch and the two-bone
IK are exact, a floating or gliding dancer is put on the floor with planted feet locked, a
ballistic jump is kept, the streaming wrapper gives the offline frames, and it can be off."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.offline.corpus.demo import demo_skeleton
from learn2dance.offline.evaluation.dance_metrics import DanceClip, clip_metrics
from learn2dance.realtime.motion.grounding import (
    GroundedStream,
    Grounder,
    GroundingSettings,
    can_ground,
    find_legs,
    generated_settings,
    ground_motion,
    nearest_euler,
    two_bone_ik,
)
from learn2dance.realtime.motion.kinematics import euler_to_matrix, forward_kinematics

FPS = 30.0


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "YZX", "ZYX", "XZY", "YXZ"])
def test_nearest_euler_is_the_same_rotation_near_the_previous_angles(order, rng):
    for _ in range(20):
        a = rng.uniform(-400, 400, size=3)
        r = euler_to_matrix(a, order)
        e = nearest_euler(r, order, a + rng.normal(0, 5, size=3))
        np.testing.assert_allclose(euler_to_matrix(e, order), r, atol=1e-9)
        assert np.abs(e - a).max() < 1e-6 or abs(abs(a[1] % 180) - 90) < 1  # away from gimbal


def test_two_bone_ik_reaches_a_reachable_target(rng):
    for _ in range(20):
        a = np.zeros(3)
        b = a + np.array([0, -45.0, 3.0])
        c = b + np.array([0, -42.0, -4.0])
        t = a + rng.uniform(-30, 30, size=3) + np.array([0, -60.0, 0])
        if np.linalg.norm(t - a) > 0.98 * (np.linalg.norm(b - a) + np.linalg.norm(c - b)):
            continue  # out of reach
        ra, rb = two_bone_ik(a, b, c, t, np.array([1.0, 0, 0]))
        b2 = a + ra @ (b - a)
        c2 = b2 + ra @ rb @ (c - b)
        np.testing.assert_allclose(c2, t, atol=1e-6)
        assert np.linalg.norm(b2 - a) == pytest.approx(np.linalg.norm(b - a))


def _standing(n: int) -> tuple[np.ndarray, np.ndarray]:
    sk = demo_skeleton()
    rest = forward_kinematics(sk, np.zeros((1, 3)), np.zeros((1, sk.n_joints, 3)))[0][0]
    root = np.zeros((n, 3))
    root[:, 1] = -rest[:, 1].min()  # lowest joint on y = 0
    return root, np.zeros((n, sk.n_joints, 3))


def _metrics(root, ang):
    sk = demo_skeleton()
    pos, _ = forward_kinematics(sk, root, ang)
    return clip_metrics(DanceClip(pos, FPS, sk, np.arange(0, 20, 0.5)))


def _stepping(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Alternating leg lifts (hip flexion with a bent knee) on slightly bent legs, 1 s per
    step, floating 20 cm up and gliding forward at 0.25 m/s: feet planted in the pose,
    skating in the world."""
    sk = demo_skeleton()
    root, ang = _standing(n)
    t = np.arange(n) / FPS
    root[:, 1] += 20.0
    root[:, 2] += 25.0 * t
    lift = np.clip(np.sin(np.pi * t), 0, None) ** 2
    rlift = np.clip(-np.sin(np.pi * t), 0, None) ** 2
    for side, w in (("Left", lift), ("Right", rlift)):
        ang[:, sk.index(f"{side}UpLeg"), 1] = -20 - 35 * w
        ang[:, sk.index(f"{side}Leg"), 1] = 40 + 60 * w
    return root, ang


def test_floating_gliding_dancer_is_grounded_and_stops_skating():
    root, ang = _stepping(240)
    before = _metrics(root, ang)
    assert before["lowest_foot_median_cm"] > 19
    r2, a2 = ground_motion(demo_skeleton(), root, ang, FPS)
    after = _metrics(r2, a2)
    assert after["lowest_foot_median_cm"] < 0.5 and after["lowest_foot_p90_cm"] < 1.5
    root_only = _metrics(
        *ground_motion(demo_skeleton(), root, ang, FPS, GroundingSettings(lock_feet=False))
    )
    assert root_only["lowest_foot_median_cm"] < 0.01
    assert root_only["foot_skating"] > 0.5  # the standing foot glides at 0.25 m/s
    assert after["foot_skating"] < 0.5 * root_only["foot_skating"]


def test_root_follow_lets_the_planted_foot_carry_the_body():
    # the pose glides 0.25 m/s while its legs step in place: with the root's travel taken
    # from the planted feet the body stays over them (little travel, less skating than the
    # IK lock alone); a decaying offset gives the pose's root back part of the travel
    root, ang = _stepping(300)
    sk = demo_skeleton()
    lock = _metrics(*ground_motion(sk, root, ang, FPS))
    r1, a1 = ground_motion(sk, root, ang, FPS, GroundingSettings(root_follow=1.0, follow_leak_s=0))
    follow = _metrics(r1, a1)
    assert follow["foot_skating"] < 0.5 * lock["foot_skating"]
    assert follow["lowest_foot_p90_cm"] < 1.5
    travel = r1[-1, 2] - r1[0, 2]
    assert abs(travel) < 0.2 * (root[-1, 2] - root[0, 2])
    r2, _ = ground_motion(sk, root, ang, FPS, GroundingSettings(root_follow=1.0, follow_leak_s=4))
    assert abs(travel) < r2[-1, 2] - r2[0, 2] < root[-1, 2] - root[0, 2]
    np.testing.assert_allclose(r1[:, 1], ground_motion(sk, root, ang, FPS)[0][:, 1], atol=1e-6)
    # followed by a spring: the same travel, a smaller largest root acceleration
    cfg = GroundingSettings(root_follow=1.0, follow_leak_s=0, follow_s=0.5)
    r3, _ = ground_motion(sk, root, ang, FPS, cfg)
    assert abs(r3[-1, 2] - r3[0, 2]) < 0.2 * (root[-1, 2] - root[0, 2])

    def peak_acc(r):  # noqa: ANN001, ANN202
        return np.abs(np.diff(r[:, [0, 2]], n=2, axis=0)).max()

    assert peak_acc(r3) < 0.5 * peak_acc(r1)


def test_a_ballistic_jump_is_kept():
    n = 90
    root, ang = _standing(n)
    t = (np.arange(n) - 30) / FPS
    flight = (t >= 0) & (t <= 0.5)
    root[flight, 1] += 100 * (2.45 * t[flight] - 0.5 * 9.81 * t[flight] ** 2)  # cm, 0.5 s up
    r2, _ = ground_motion(demo_skeleton(), root, ang, FPS)
    rise = r2[:, 1] - r2[0, 1]
    assert rise.max() > 25  # apex 30.6 cm
    assert abs(rise[-1]) < 0.5 and abs(rise[:29]).max() < 0.5  # on the floor before and after


def test_stream_matches_offline_and_turns_off():
    from learn2dance.realtime.motion.pose_stream import StreamPose

    root, ang = _stepping(60)

    class Replay:
        def __init__(self) -> None:
            self.k = 0
            self.accent = 0.0

        def reset(self) -> None:
            self.k = 0

        def pose(self, phase: float) -> StreamPose:
            self.k += 1
            return StreamPose(root[self.k - 1], ang[self.k - 1], phase, "A")

    s = GroundedStream(Replay(), demo_skeleton(), FPS)
    s.accent = 0.3  # a setting goes to the wrapped generator
    assert s.generator.accent == 0.3 and s.accent == 0.3
    live = [s.pose(k / 60) for k in range(60)]
    r2, a2 = ground_motion(demo_skeleton(), root, ang, FPS)
    np.testing.assert_allclose(np.array([p.root_pos for p in live]), r2)
    np.testing.assert_allclose(np.array([p.angles for p in live]), a2)
    s.reset()
    assert s.pose(0.0).root_pos[1] == pytest.approx(r2[0, 1])


def test_a_skeleton_without_two_legs_is_not_grounded():
    from tests.support.motion import tiny_skeleton

    assert can_ground(demo_skeleton()) and not can_ground(tiny_skeleton())  # one leg only


def test_legs_come_from_the_rest_pose():
    sk = demo_skeleton()
    left, right = find_legs(sk)
    assert [sk.names[j] for j in (left.hip, left.knee, left.ankle)] == [
        "LeftUpLeg",
        "LeftLeg",
        "LeftFoot",
    ]
    assert sk.names[right.ankle] == "RightFoot" and "RightToe" in [
        sk.names[j] for j in right.points
    ]
    g = Grounder(sk, FPS)
    assert g.unit_m == 0.01


def _foot_accelerations(cfg: GroundingSettings) -> tuple[list[float], list[float]]:
    """Largest horizontal ankle acceleration (m/s^2) near each lock onset and release of
    the stepping dancer grounded with ``cfg``."""
    sk = demo_skeleton()
    root, ang = _stepping(240)
    g = Grounder(sk, FPS, cfg)
    out, con = [], []
    for k in range(root.shape[0]):
        out.append(g.step(root[k], ang[k]))
        con.append(list(g.contacts))
    pos, _ = forward_kinematics(sk, np.array([o[0] for o in out]), np.array([o[1] for o in out]))
    con = np.array(con)
    onset, release = [], []
    for i, leg in enumerate(g.legs):
        x = pos[:, leg.ankle][:, [0, 2]] / 100.0
        acc = np.linalg.norm(np.diff(x, 2, axis=0), axis=1) * FPS**2  # acc[k]: frame k + 1
        for k in np.flatnonzero(con[1:, i] & ~con[:-1, i]) + 1:
            onset.append(float(acc[max(0, k - 3) : k + 6].max()))
        for k in np.flatnonzero(~con[1:, i] & con[:-1, i]) + 1:
            release.append(float(acc[max(0, k - 3) : k + 8].max()))
    return onset, release


def test_lock_onset_and_release_keep_the_foot_acceleration_bounded():
    """The lock's correction is blended in (critically damped) and out (smootherstep):
    a planted foot decelerates instead of stopping in one frame, and leaves the floor
    without a velocity step. The old switch (``onset_s = 0``, linear fade) is the
    reference; the stepping dancer's contacts last long enough to lock and release."""
    far = {"max_drift_m": 1.0}  # releases by the end of a contact, not by drift
    on_snap, rel_snap = _foot_accelerations(GroundingSettings(onset_s=0.0, release_s=0.12, **far))
    on, rel = _foot_accelerations(GroundingSettings(**far))
    assert len(on) >= 6 and len(rel) >= 6
    assert max(on) < 0.5 * max(on_snap)
    assert max(on) < 1.0  # m/s^2: a 0.25 m/s glide stopped over ~0.15 s
    assert max(rel) < 0.7 * max(rel_snap)


def _jumping(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The stepping dancer with a 0.5 s ballistic jump at 1 s."""
    root, ang = _stepping(n)
    t = (np.arange(n) - 30) / FPS
    flight = (t >= 0) & (t <= 0.5)
    root[flight, 1] += 100 * (2.45 * t[flight] - 0.5 * 9.81 * t[flight] ** 2)
    return root, ang


@pytest.mark.parametrize(
    "settings",
    [
        GroundingSettings(),
        GroundingSettings(onset_s=0.0, release_s=0.12),
        GroundingSettings(max_drift_m=0.02, settle_s=0.0),
        GroundingSettings(lock_feet=False),
        generated_settings(),
        GroundingSettings(root_follow=1.0, follow_leak_s=0.0, follow_s=0.0),
    ],
    ids=["default", "snap", "drift", "root-only", "generated", "follow-raw"],
)
@pytest.mark.parametrize("motion", [_stepping, _jumping])
def test_the_compiled_grounder_matches_the_plain_reference(settings, motion, rng):
    """The compiled kernel (grounding_kernels) gives the frames, contacts and flights of the
    plain numpy implementation it replaced (tests/support/grounding_reference.py), to float
    round-off: the motions lock, drift, release, fade and jump, with noise on every angle.
    Angles to 1e-5 degrees: a correction just above the IK threshold (1e-6 cm) has an
    ill-conditioned axis, its rotation a few 1e-8 rad."""
    from tests.support import grounding_reference as ref

    root, ang = motion(240)
    ang = ang + rng.normal(0.0, 2.0, size=ang.shape)
    sk = demo_skeleton()
    new, old = Grounder(sk, FPS, settings), ref.Grounder(sk, FPS, settings)
    locks = flights = 0
    for k in range(root.shape[0]):
        r_new, a_new = new.step(root[k], ang[k])
        r_old, a_old = old.step(root[k], ang[k])
        np.testing.assert_allclose(r_new, r_old, rtol=0, atol=1e-9)
        np.testing.assert_allclose(a_new, a_old, rtol=0, atol=1e-5)
        assert new.contacts == old.contacts and new.airborne == old.airborne
        locks += sum(new.contacts)
        flights += new.airborne
    assert locks > 0 if settings.lock_feet else locks == 0
    assert (flights > 5) == (motion is _jumping)


def test_kernel_euler_and_ik_match_the_reference(rng):
    from tests.support import grounding_reference as ref

    for order in ("ZXY", "XYZ", "YZX", "ZYX", "XZY", "YXZ"):
        for _ in range(50):
            a = rng.uniform(-400, 400, size=3)
            r = euler_to_matrix(a, order)
            prev = a + rng.normal(0, 30, size=3)
            np.testing.assert_allclose(
                nearest_euler(r, order, prev), ref.nearest_euler(r, order, prev), atol=1e-9
            )
    for _ in range(50):
        a, b, c, t = (rng.normal(0, 40, size=3) for _ in range(4))
        bend = rng.normal(size=3)
        new, old = two_bone_ik(a, b, c, t, bend), ref.two_bone_ik(a, b, c, t, bend)
        np.testing.assert_allclose(new[0], old[0], atol=1e-9)
        np.testing.assert_allclose(new[1], old[1], atol=1e-9)
