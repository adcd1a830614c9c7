"""Headless rendering through a real EGL context (Mesa llvmpipe in CI): the dancer is
drawn, inside the frame, and moves with the pose; the body model reads as a human."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo
from tests.support.render import cgspeed_skeleton, dance_pose, humanoid_skeleton

moderngl = pytest.importorskip("moderngl")


@pytest.fixture(scope="module")
def backend():
    from learn2dance.realtime.outputs.gl_backends import HeadlessBackend, RenderError

    try:
        be = HeadlessBackend((320, 240))
    except RenderError as e:  # pragma: no cover - CI has Mesa EGL
        pytest.skip(f"no EGL context: {e}")
    yield be
    be.close()


def _dancer_mask(img: np.ndarray, background: np.ndarray) -> np.ndarray:
    """Pixels that differ strongly from the same frame drawn without the dancer."""
    return np.abs(img.astype(int) - background.astype(int)).sum(axis=2) > 60


def _render_pair(backend, r, root, ang):
    r.set_pose(root, ang, t=0.0)
    img = backend.render(r).copy()
    saved = r._n_mesh
    r._n_mesh = 0  # the same frame without the body (floor, shadow, HUD stay)
    shadow = r.body.n_shadow
    r.body.n_shadow = 0
    bg = backend.render(r).copy()
    r._n_mesh, r.body.n_shadow = saved, shadow
    return img, bg


@pytest.mark.gl
@pytest.mark.parametrize("make", [humanoid_skeleton, cgspeed_skeleton])
def test_known_pose_is_drawn_inside_the_frame(backend, make):
    skel = make()
    r = backend.renderer(skel, hud=False)
    root, ang = dance_pose(skel, 0.25)
    img, bg = _render_pair(backend, r, root, ang)
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    assert img.std() > 10  # not blank
    mask = _dancer_mask(img, bg)
    frac = mask.mean()
    assert 0.02 < frac < 0.4, frac
    ys, xs = np.nonzero(mask)
    # the whole dancer is inside the frame, with a margin, and roughly centred
    assert ys.min() > 3 and ys.max() < 236 and xs.min() > 3 and xs.max() < 316
    assert 0.3 < xs.mean() / 320 < 0.7
    # taller than wide-ish and tall in the frame: the camera frames the whole body
    assert (ys.max() - ys.min()) > 0.55 * 240
    lo, hi = r.bounds_ndc(320, 240)
    assert np.all(lo > -1) and np.all(hi < 1)
    # the head is at the top (skin colour), the feet at the bottom (dark shoes)
    top = img[
        ys.min() : ys.min() + 6, xs[ys < ys.min() + 6].min() : xs[ys < ys.min() + 6].max() + 1
    ]
    assert top.reshape(-1, 3).mean(axis=0)[0] > 80  # skin / hair, not the background
    r.release()


@pytest.mark.gl
def test_image_changes_with_the_pose_and_is_deterministic(backend):
    skel = humanoid_skeleton()
    r = backend.renderer(skel)
    r.camera.follow = False
    root, ang = dance_pose(skel, 0.1)
    r.set_pose(root, ang)
    a = backend.render(r).copy()
    r.set_pose(root, ang)
    a2 = backend.render(r).copy()
    np.testing.assert_array_equal(a, a2)
    root2, ang2 = dance_pose(skel, 0.45)
    r.set_pose(root, ang2)
    b = backend.render(r).copy()
    diff = np.abs(a.astype(int) - b.astype(int)).sum(axis=2) > 30
    assert diff.mean() > 0.005
    r.release()


@pytest.mark.gl
def test_hud_draws_tempo_beats_and_labels(backend):
    skel = humanoid_skeleton()
    r = backend.renderer(skel)
    root, ang = dance_pose(skel, 0.0)
    r.set_pose(root, ang)
    plain = backend.render(r).copy()
    r.hud.on_bar(
        BarInfo(
            index=3,
            t=1.0,
            duration_s=2.0,
            label="W-22-1",
            next_label="W-18-1",
            tempo_bpm=90,
            meter=3,
        )
    )
    r.hud.on_beat(BeatInfo(index=9, t=1.0, position=1, tempo_bpm=90.0))
    r.hud.t = 1.02
    busy = backend.render(r).copy()
    d = np.abs(plain.astype(int) - busy.astype(int)).sum(axis=2) > 40
    h, w = d.shape
    assert d[: h // 4, : w // 3].mean() > 0.01  # tempo + beat dots, top left
    assert d[-h // 6 :, : w // 2].mean() > 0.01  # figure labels, bottom left
    assert d[h // 4 : -h // 5, w // 3 : -w // 3].mean() < 0.01  # the dancer is untouched
    r.release()


def test_body_model_is_humanlike():
    from learn2dance.realtime.outputs.avatar_body import BodyModel

    for make in (humanoid_skeleton, cgspeed_skeleton):
        body = BodyModel.build(make())
        parts = set(body.parts)
        assert {"head", "hair", "nose", "thigh", "shin", "upper_arm", "forearm", "hand"} <= parts
        assert {"foot", "pelvis", "torso"} <= parts or {"foot", "pelvis", "abdomen"} <= parts
        assert 1.6 < body.height_m < 1.8
        assert body.n_shadow <= len(body.parts)
        # limbs come in pairs
        for p in ("thigh", "shin", "upper_arm", "forearm", "hand", "foot"):
            assert body.parts.count(p) % 2 == 0, p


@pytest.mark.gl
@pytest.mark.shared_data
def test_real_cmu_bvh_renders(backend, shared_data):
    from learn2dance.realtime.motion.bvh import read_bvh

    mot = read_bvh(shared_data / "cmu_salsa" / "60_01_scaled.bvh.gz")
    r = backend.renderer(mot.skeleton, hud=False)
    img, bg = _render_pair(backend, r, mot.root_pos[240], mot.angles[240])
    mask = _dancer_mask(img, bg)
    assert 0.02 < mask.mean() < 0.4
    ys, xs = np.nonzero(mask)
    assert ys.min() > 2 and ys.max() < 237 and xs.min() > 2 and xs.max() < 317
    r.release()


@pytest.mark.gl
def test_ballroom_like_skeleton_renders_with_a_centred_head(backend):
    from tests.support.render import ballroom_like_skeleton

    skel = ballroom_like_skeleton()
    r = backend.renderer(skel, hud=False)
    parts = r.body.parts
    assert "chest_side" in parts and parts.count("upper_arm") == 2
    # the head capsule is centred on the head joint (it has lateral head points)
    hi = parts.index("head")
    pts = r.body.points(*_rest_fk(skel))
    centre = 0.5 * (pts[r.body.cap_a[hi]] + pts[r.body.cap_b[hi]])
    head_joint = _rest_fk(skel)[0][skel.index("head")] * r.body.scale
    assert np.linalg.norm(centre - head_joint) < 0.03
    root, ang = dance_pose(skel, 0.3)
    img, bg = _render_pair(backend, r, root + np.array([0, 90, 0]), ang)
    mask = _dancer_mask(img, bg)
    ys, xs = np.nonzero(mask)
    assert 0.02 < mask.mean() < 0.4 and ys.min() > 2 and ys.max() < 237
    r.release()


def _rest_fk(skel):
    from learn2dance.realtime.motion.kinematics import forward_kinematics

    gp, gr = forward_kinematics(skel, np.zeros((1, 3)), np.zeros((1, skel.n_joints, 3)))
    return gp[0], gr[0]
