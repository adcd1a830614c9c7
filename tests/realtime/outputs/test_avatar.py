"""Skinned avatars: the default character round-trips through .glb, the VRM 1.0 sample of
../shared/data loads with its humanoid map, an A-pose rest is corrected, and the GPU
skinning is checked for real through EGL: each bone's vertices are drawn where that bone's
joint puts them (a test avatar coloured by bone, posed, its pixels read back)."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import forward_kinematics
from learn2dance.realtime.outputs.avatar_model import load_avatar, load_avatar_bytes
from learn2dance.realtime.outputs.avatar_rig import AvatarRig, skin_positions
from learn2dance.realtime.outputs.default_character import (
    BONES,
    build_character,
    default_character_glb,
)
from learn2dance.realtime.outputs.gltf_write import write_skinned_glb
from tests.support.render import humanoid_skeleton

PALETTE = {
    "Head": (1.0, 0.0, 0.0),
    "LeftHand": (0.0, 1.0, 0.0),
    "RightHand": (0.0, 0.0, 1.0),
    "LeftLowerLeg": (1.0, 1.0, 0.0),
    "RightLowerLeg": (0.0, 1.0, 1.0),
}


@pytest.fixture(scope="module")
def character():
    return load_avatar_bytes(default_character_glb(), "default")


def _pose(skel, arms_up: float):
    """Arms raised sideways by ``arms_up`` degrees, right knee bent 60 degrees."""
    ang = np.zeros((skel.n_joints, 3))
    for side, sgn in (("l", 1.0), ("r", -1.0)):
        ang[skel.index(f"{side}_shoulder"), 0] = sgn * arms_up  # Z rotation: up at the side
    ang[skel.index("r_knee"), 1] = 60.0
    ang[skel.index("r_hip"), 1] = -30.0
    return np.array([0.0, 95.0, 0.0]), ang


def test_default_character_round_trips_through_glb(character):
    m = character
    assert set(m.humanoid) == {b for b, _, _ in BONES}
    assert len(m.skin_node) == len(BONES) and m.positions.shape[0] > 2000
    np.testing.assert_allclose(m.weights.sum(axis=1), 1.0, atol=1e-6)
    rest = m.rest_global[m.skin_node] @ m.skin_ibm
    np.testing.assert_allclose(rest, np.tile(np.eye(4), (len(BONES), 1, 1)), atol=1e-6)
    built = build_character()["positions"]
    np.testing.assert_allclose(skin_positions(m, rest), built, atol=1e-5)  # bind pose = mesh


def test_hands_follow_our_wrists(character):
    skel = humanoid_skeleton()
    rig = AvatarRig(character, skel)
    for up in (0.0, 60.0):
        root, ang = _pose(skel, up)
        g = rig.pose(root, ang)
        pos, _ = forward_kinematics(skel, root[None], ang[None])
        for side, ours in (("Left", "l"), ("Right", "r")):
            d_ours = pos[0, skel.index(f"{ours}_wrist")] - pos[0, skel.index(f"{ours}_shoulder")]
            hand = g[character.humanoid[f"{side}Hand"], :3, 3]
            arm = g[character.humanoid[f"{side}UpperArm"], :3, 3]
            cos = np.dot(hand - arm, d_ours) / np.linalg.norm(hand - arm) / np.linalg.norm(d_ours)
            assert cos > 0.99, (side, up, cos)


def test_a_pose_rest_is_corrected(character):
    """The same character re-rested in an A-pose (arms 40 degrees down) dances the same."""
    from learn2dance.realtime.motion.kinematics import axis_rotation

    bones = [list(b) for b in BONES]
    mesh = build_character()
    world = {b: np.array(p) for b, _, p in BONES}
    for side, sgn in (("Left", -1.0), ("Right", 1.0)):
        r = axis_rotation("Z", sgn * 40.0)
        pivot = world[f"{side}UpperArm"]
        arm = [f"{side}UpperArm", f"{side}LowerArm", f"{side}Hand"]
        for b in bones:
            if b[0] in arm[1:]:
                b[2] = tuple(pivot + r @ (world[b[0]] - pivot))
        sel = np.isin(mesh["joints"][:, 0], [[i for i, (n, _, _) in enumerate(BONES) if n in arm]])
        mesh["positions"][sel] = pivot + (mesh["positions"][sel] - pivot) @ r.T
    from learn2dance.realtime.outputs.avatar_model import _vertex_normals

    mesh["normals"] = _vertex_normals(mesh["positions"], mesh["indices"])
    a_pose = load_avatar_bytes(write_skinned_glb([tuple(b) for b in bones], mesh), "a-pose")
    skel = humanoid_skeleton()
    root, ang = _pose(skel, 45.0)
    gt = AvatarRig(character, skel).pose(root, ang)
    ga = AvatarRig(a_pose, skel).pose(root, ang)
    for b in ("LeftHand", "RightHand", "LeftLowerArm"):
        n = character.humanoid[b]
        assert np.linalg.norm(gt[n, :3, 3] - ga[n, :3, 3]) < 0.01, b


def _bone_coloured(character):
    mesh = build_character()
    names = [b for b, _, _ in BONES]
    dom = mesh["joints"][np.arange(len(mesh["joints"])), np.argmax(mesh["weights"], axis=1)]
    col = np.tile([0.5, 0.5, 0.5, 1.0], (len(dom), 1))
    for b, c in PALETTE.items():
        col[dom == names.index(b), :3] = c
    mesh["colors"] = col
    from learn2dance.realtime.outputs.avatar_model import _vertex_normals

    mesh["normals"] = _vertex_normals(mesh["positions"], mesh["indices"])
    return load_avatar_bytes(write_skinned_glb(BONES, mesh), "by bone"), dom, names


@pytest.mark.gl
def test_gpu_skinning_puts_each_bone_where_its_joint_is(character):
    from learn2dance.realtime.outputs.gl_backends import HeadlessBackend, RenderError

    try:
        be = HeadlessBackend((480, 480))
    except RenderError as e:  # pragma: no cover - CI has Mesa EGL
        pytest.skip(f"no EGL context: {e}")
    av, dom, names = _bone_coloured(character)
    skel = humanoid_skeleton()
    try:
        moved = {}
        for up in (0.0, 70.0):
            r = be.renderer(skel, hud=False, avatar=av)
            root, ang = _pose(skel, up)
            r.set_pose(root, ang)
            img = be.render(r).astype(float)
            vp = r.camera.matrices(1.0, r.body.height_m, r.floor_y)[0]
            pts = skin_positions(av, r.skin.matrices)
            for b, c in PALETTE.items():
                centre = pts[(dom == names.index(b)) & (av.weights.max(axis=1) > 0.99)].mean(axis=0)
                clip = vp @ np.r_[centre, 1.0]
                x = int((clip[0] / clip[3] + 1) / 2 * 480)
                y = int((1 - clip[1] / clip[3]) / 2 * 480)
                patch = img[y - 2 : y + 3, x - 2 : x + 3].reshape(-1, 3).mean(axis=0)
                hue = patch / max(patch.max(), 1e-9)
                assert np.abs(hue - np.array(c)).max() < 0.35, (b, up, hue)
                moved.setdefault(b, []).append((x, y))
            r.release()
        for b in ("LeftHand", "RightHand"):  # raised: drawn higher up in the image
            assert moved[b][1][1] < moved[b][0][1] - 40, (b, moved[b])
    finally:
        be.close()


def test_default_character_winds_outwards_and_is_single_sided(character):
    """glTF front faces are counter-clockwise seen from outside: every tube's signed volume
    is positive, and each side triangle's normal points away from its tube's axis."""
    from learn2dance.realtime.outputs import default_character as dc

    m = dc._Mesh()
    dc._limb(m, "LeftUpperArm", "LeftLowerArm", 0.05, 0.04, dc.SKIN)
    dc._torso(m)
    for verts, idx in zip(m.pos, m.idx, strict=True):
        tri = verts[idx.reshape(-1, 3) - (idx.min())]
        vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
        assert vol > 0
    assert not character.double_sided  # no doubleSided material: back faces are culled
    tri = m.pos[0][m.idx[0].reshape(-1, 3)]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    axis = dc._POS["LeftLowerArm"] - dc._POS["LeftUpperArm"]
    axis /= np.linalg.norm(axis)
    c = tri.mean(axis=1) - dc._POS["LeftUpperArm"]
    radial = c - np.outer(c @ axis, axis)
    side = np.linalg.norm(np.cross(n, axis), axis=1) > 0.5 * np.linalg.norm(n, axis=1)
    assert np.all(np.einsum("ij,ij->i", n[side], radial[side]) > 0)


@pytest.mark.gl
def test_culling_back_faces_does_not_change_the_default_character(character):
    """The default character is drawn with back faces culled (half the triangles for
    llvmpipe to rasterise); drawn two-sided, every pixel is the same."""
    from learn2dance.realtime.outputs.gl_backends import HeadlessBackend, RenderError
    from tests.support.render import dance_pose

    try:
        be = HeadlessBackend((320, 240))
    except RenderError as e:  # pragma: no cover - CI has Mesa EGL
        pytest.skip(f"no EGL context: {e}")
    skel = humanoid_skeleton()
    try:
        r = be.renderer(skel, hud=False, avatar=character)
        for t in (0.0, 0.9, 2.1):
            root, ang = dance_pose(skel, t)
            imgs = []
            for double in (False, True):
                r.skin.model.double_sided = double
                r.set_pose(root, ang, t)
                imgs.append(be.render(r).astype(int))
            assert (imgs[0] != imgs[1]).any(axis=2).sum() <= 2, t
            assert (imgs[0] != imgs[0][0, 0]).any(axis=2).sum() > 500  # something is drawn
        r.skin.model.double_sided = False
        r.release()
    finally:
        be.close()


@pytest.mark.shared_data
def test_vrm_1_sample_loads_maps_and_moves(shared_data):
    path = shared_data / "avatars" / "vrm1_isbinary_overrides.vrm"
    m = load_avatar(path)
    assert len(m.humanoid) == 22 and m.humanoid["Hips"] == m.nodes.index("Hips")
    skel = humanoid_skeleton()
    rig = AvatarRig(m, skel)
    assert set(rig.bone_of_node.values()) >= {"Hips", "Head", "LeftHand", "RightFoot"}
    a = skin_positions(m, rig.skin_matrices(*_pose(skel, 0.0)))
    root, ang = _pose(skel, 0.0)
    ang[skel.index("neck"), 2] = 45.0  # turn the head: its window quad turns with it
    b = skin_positions(m, rig.skin_matrices(root, ang))
    assert np.abs(a - b).max() > 0.02


def test_bad_avatar_files_name_the_file(tmp_path):
    with pytest.raises(ParameterError, match="file not found"):
        load_avatar(tmp_path / "none.vrm")
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"not a gltf file")
    with pytest.raises(ParameterError, match="bad.glb"):
        load_avatar(bad)


@pytest.mark.gl
@pytest.mark.parametrize("avatar", ["default", "capsules", "vrm"])
def test_render_command_draws_the_chosen_avatar(avatar, tmp_path, request):
    pytest.importorskip("moderngl")
    from learn2dance.realtime.cli.main import main
    from learn2dance.realtime.motion.bvh import write_bvh
    from learn2dance.realtime.outputs import avatar_choice
    from tests.support.render import dance_pose

    if avatar == "vrm":
        data = request.getfixturevalue("shared_data")
        avatar = str(data / "avatars" / "vrm1_isbinary_overrides.vrm")
    skel = humanoid_skeleton()
    poses = [dance_pose(skel, k / 30) for k in range(12)]
    bvh = write_bvh(
        tmp_path / "d.bvh",
        skel,
        np.array([p[0] for p in poses]),
        np.array([p[1] for p in poses]),
        30.0,
    )
    frames = tmp_path / "frames"
    argv = ["render", str(bvh), "--frames", str(frames), "--size", "96x64", "--quiet"]
    assert main(argv + ["--avatar", avatar]) == 0
    assert len(list(frames.glob("*.png"))) == 12
    assert (avatar_choice.current_avatar() is None) == (avatar == "capsules")
    assert main(argv + ["--avatar", str(tmp_path / "missing.vrm")]) == 1


def test_vrm_0x_is_turned_to_face_plus_z(tmp_path):
    """A VRM 0.x file (faces -z, humanoid as a list of {bone, node}) loads facing +z."""
    from pygltflib import GLTF2

    from learn2dance.realtime.outputs.avatar_model import _vertex_normals

    turn = np.array([-1.0, 1.0, -1.0])
    bones = [(b, p, tuple(np.array(x) * turn)) for b, p, x in BONES]
    mesh = build_character()
    mesh["positions"] = mesh["positions"] * turn
    mesh["normals"] = _vertex_normals(mesh["positions"], mesh["indices"])
    g = GLTF2.load_from_bytes(write_skinned_glb(bones, mesh))
    g.extensionsUsed = ["VRM"]
    human = [{"bone": b[0].lower() + b[1:], "node": i} for i, (b, _, _) in enumerate(BONES)]
    g.extensions = {"VRM": {"humanoid": {"humanBones": human}}}
    path = tmp_path / "old.vrm"
    path.write_bytes(b"".join(g.save_to_bytes()))
    m = load_avatar(path)
    assert set(m.humanoid) == {b for b, _, _ in BONES}
    hand = m.rest_global[m.humanoid["LeftHand"], :3, 3]
    toes = (
        m.rest_global[m.humanoid["LeftToes"], :3, 3] - m.rest_global[m.humanoid["LeftFoot"], :3, 3]
    )
    assert hand[0] > 0.5 and toes[2] > 0.1  # the dancer's left is +x, it faces +z
    rest = skin_positions(m, m.rest_global[m.skin_node] @ m.skin_ibm)
    np.testing.assert_allclose(rest, build_character()["positions"], atol=1e-5)
