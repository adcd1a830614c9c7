"""VMC out: the Unity frame conversion, byte-exact messages, protocol addresses and
argument types, HumanBodyBones mapping of our skeletons, and retargeting correctness."""

from __future__ import annotations

import socket
import struct
import threading

import numpy as np
import pytest
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_server import ThreadingOSCUDPServer

from learn2dance.realtime.engine.sinks import PoseFrame, ShowInfo
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import (
    Skeleton,
    euler_to_matrix,
    forward_kinematics,
    matrix_to_quat,
    quat_to_matrix,
)
from learn2dance.realtime.outputs.humanoid import HUMAN_BONE_PARENT, TPOSE_DIRECTION, humanoid_map
from learn2dance.realtime.outputs.vmc import (
    VMC_PORT,
    VmcRetarget,
    VmcSink,
    bone_message,
    ok_message,
    time_message,
    to_unity_position,
    to_unity_quat,
)
from tests.support.render import cgspeed_skeleton, dance_pose, humanoid_skeleton

S = np.diag([-1.0, 1.0, 1.0])


def _xyzw_to_matrix(q: np.ndarray) -> np.ndarray:
    """Unity (x, y, z, w) -> matrix with the standard (handedness-free) formula."""
    q = np.asarray(q, float)
    return quat_to_matrix(np.concatenate([q[..., 3:], q[..., :3]], axis=-1))


def test_unity_conversion_is_the_mirror_conjugation(rng):
    ang = rng.uniform(-180, 180, size=(50, 3))
    r = euler_to_matrix(ang, "ZXY")
    qu = to_unity_quat(matrix_to_quat(r))
    ru = _xyzw_to_matrix(qu)
    np.testing.assert_allclose(ru, S @ r @ S, atol=1e-9)
    v = rng.normal(size=(50, 3))
    # mirror(R v) == R_unity mirror(v)
    lhs = to_unity_position(np.einsum("nab,nb->na", r, v))
    rhs = np.einsum("nab,nb->na", ru, to_unity_position(v))
    np.testing.assert_allclose(lhs, rhs, atol=1e-9)
    assert np.all(qu[:, 3] >= 0)
    # the documented component rule: (w, x, y, z) -> (-x, y, z, -w) up to the sign of q
    q = matrix_to_quat(r)
    rule = np.stack([-q[:, 1], q[:, 2], q[:, 3], -q[:, 0]], axis=1)
    np.testing.assert_allclose(np.abs(np.sum(rule * qu, axis=1)), 1.0, atol=1e-9)
    # rotation about our +y by +90 deg turns +z towards +x; in Unity the mirrored
    # picture turns +z towards -x, i.e. Unity's y rotation by -90 deg
    qy = to_unity_quat(matrix_to_quat(euler_to_matrix(np.array([0.0, 90.0, 0.0]), "XYZ")))
    np.testing.assert_allclose(qy, [0, -np.sqrt(0.5), 0, np.sqrt(0.5)], atol=1e-9)


def test_vmc_messages_bytes():
    assert ok_message(1) == b"/VMC/Ext/OK\x00,i\x00\x00" + struct.pack(">i", 1)
    assert time_message(2.5) == b"/VMC/Ext/T\x00\x00,f\x00\x00" + struct.pack(">f", 2.5)
    want = (
        b"/VMC/Ext/Bone/Pos\x00\x00\x00,sfffffff\x00\x00\x00"
        + b"Hips\x00\x00\x00\x00"
        + struct.pack(">7f", 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    )
    assert bone_message("Hips", np.array([0, 1.0, 0]), np.array([0, 0, 0, 1.0])) == want
    with pytest.raises(ParameterError):
        bone_message("hips", np.zeros(3), np.array([0, 0, 0, 1.0]))


def _typetags(dgram: bytes) -> str:
    end = dgram.index(b"\x00")
    start = (end // 4 + 1) * 4
    return dgram[start : dgram.index(b"\x00", start)].decode()


def _frame_messages(datagrams: list[bytes]) -> tuple[list, list[bytes]]:
    """The messages of one frame sent as several bundles (each at most 1,400 bytes; the
    ``/VMC/Ext/T`` that starts every bundle after the first dropped), and their bytes."""
    msgs, raw = [], []
    for n, d in enumerate(datagrams):
        assert len(d) <= 1400
        b = OscBundle(d)
        for i in range(b.num_contents):
            m = b.content(i)
            if n > 0 and i == 0:
                assert m.address == "/VMC/Ext/T"
                continue
            msgs.append(m)
            raw.append(m.dgram)
    return msgs, raw


def _check_vmc_bundle(data: bytes | list[bytes], n_bones: int) -> dict[str, tuple]:
    if isinstance(data, bytes):
        b = OscBundle(data)
        msgs, raw = list(b), [b.content(i).dgram for i in range(b.num_contents)]
    else:
        msgs, raw = _frame_messages(data)
    addrs = [m.address for m in msgs]
    assert addrs[:3] == ["/VMC/Ext/OK", "/VMC/Ext/T", "/VMC/Ext/Root/Pos"]
    assert addrs[3:] == ["/VMC/Ext/Bone/Pos"] * n_bones
    assert _typetags(raw[0]) == ",i" and msgs[0].params == [1]
    assert _typetags(raw[1]) == ",f"
    assert _typetags(raw[2]) == ",sfffffff" and msgs[2].params[0] == "root"
    bones = {}
    for m, d in zip(msgs[3:], raw[3:], strict=True):
        assert _typetags(d) == ",sfffffff"
        name, *vals = m.params
        assert name in HUMAN_BONE_PARENT
        assert name not in bones
        q = np.array(vals[3:])
        assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-5)
        bones[name] = (np.array(vals[:3]), q)
    return bones


def test_mapping_of_location_named_skeleton():
    skel = humanoid_skeleton()
    m = {skel.names[j]: b for j, b in humanoid_map(skel).items()}
    assert m["pelvis"] == "Hips" and m["spine"] == "Spine" and m["chest"] == "Chest"
    assert m["l_collar"] == "LeftShoulder" and m["l_shoulder"] == "LeftUpperArm"
    assert m["l_elbow"] == "LeftLowerArm" and m["r_wrist"] == "RightHand"
    assert m["l_hip"] == "LeftUpperLeg" and m["r_knee"] == "RightLowerLeg"
    assert m["l_ankle"] == "LeftFoot" and m["head"] == "Head" and m["neck"] == "Neck"


def test_mapping_of_cmu_named_skeleton():
    skel = cgspeed_skeleton()
    m = {skel.names[j]: b for j, b in humanoid_map(skel).items()}
    assert "LHipJoint" not in m and m["LeftUpLeg"] == "LeftUpperLeg"
    assert m["LowerBack"] == "Spine" and m["Spine"] == "Chest" and m["Spine1"] == "UpperChest"
    assert m["LeftArm"] == "LeftUpperArm" and m["RightToeBase"] == "RightToes"
    assert "Neck1" not in m


def test_mapping_heuristics_side_from_geometry():
    # limb names without a side: the side comes from the rest x (left = +x)
    names = ["root", "torso", "neck", "head", "knee_a", "knee_b"]
    parents = [-1, 0, 1, 2, 0, 0]
    offs = [[0, 0, 0], [0, 20, 0], [0, 30, 0], [0, 10, 0], [10, -45, 0], [-10, -45, 0]]
    skel = Skeleton(names, parents, np.array(offs, float), ["ZXY"] * 6)
    m = {skel.names[j]: b for j, b in humanoid_map(skel).items()}
    assert m["knee_a"] == "LeftLowerLeg" and m["knee_b"] == "RightLowerLeg"
    assert m["root"] == "Hips" and m["torso"] == "Spine"


@pytest.mark.shared_data
def test_mapping_of_real_cmu_salsa_skeleton(shared_data):
    bvh = pytest.importorskip("learn2dance.realtime.motion.bvh")
    mot = bvh.read_bvh(shared_data / "cmu_salsa" / "60_01_scaled.bvh.gz")
    skel = mot.skeleton
    m = {skel.names[j]: b for j, b in humanoid_map(skel).items()}
    for ours, unity in [
        ("hip", "Hips"),
        ("abdomen", "Spine"),
        ("chest", "Chest"),
        ("lCollar", "LeftShoulder"),
        ("lShldr", "LeftUpperArm"),
        ("rForeArm", "RightLowerArm"),
        ("lThigh", "LeftUpperLeg"),
        ("rShin", "RightLowerLeg"),
        ("lFoot", "LeftFoot"),
        ("head", "Head"),
    ]:
        assert m[ours] == unity
    ret = VmcRetarget(skel)
    fr = PoseFrame(index=0, t=0.0, root_pos=mot.root_pos[200], angles=mot.angles[200])
    bones = _check_vmc_bundle(ret.bundle(fr), len(ret.names))
    assert "LeftUpperArm" in bones and "RightFoot" in bones
    _check_chain_directions(ret, mot.root_pos[200], mot.angles[200])


def _check_chain_directions(ret: VmcRetarget, root: np.ndarray, ang: np.ndarray) -> None:
    """Compose the sent local rotations down the humanoid chain; each bone's Unity
    T-pose direction must land on the mirrored direction of our real bone."""
    skel = ret.skeleton
    _, _, names, _, lq = ret.solve(root, ang)
    gpos = forward_kinematics(skel, root[None], ang[None])[0][0]
    glob: dict[int, np.ndarray] = {}
    checked = 0
    for k, j in enumerate(ret.joints):
        loc = _xyzw_to_matrix(lq[k])
        p = ret.parent[k]
        glob[j] = loc if p < 0 else glob[p] @ loc
        tdir = TPOSE_DIRECTION.get(names[k])
        child = ret._main_child(j)
        if tdir is None or child is None:
            continue
        # where that child point is now
        rest_child = child
        kids = [i for i in range(skel.n_joints) if np.allclose(_rest(skel)[i], rest_child)]
        if kids:
            now = gpos[kids[0]] - gpos[j]
        else:  # end site
            gr = forward_kinematics(skel, root[None], ang[None])[1][0][j]
            now = gr @ skel.end_sites[j]
        want = to_unity_position(now / np.linalg.norm(now))
        got = glob[j] @ to_unity_position(np.asarray(tdir, float))
        np.testing.assert_allclose(got, want, atol=1e-6, err_msg=names[k])
        checked += 1
    assert checked >= 12


def _rest(skel):
    from learn2dance.realtime.outputs.humanoid import rest_positions

    return rest_positions(skel)


@pytest.mark.parametrize("make", [humanoid_skeleton, cgspeed_skeleton])
def test_retarget_directions_follow_our_bones(make):
    skel = make()
    ret = VmcRetarget(skel)
    for ph in (0.0, 0.2, 0.55):
        root, ang = dance_pose(skel, ph)
        _check_chain_directions(ret, root, ang)


def test_retarget_tpose_rest_is_identity_and_apose_rest_is_corrected():
    skel = cgspeed_skeleton()  # rests in an exact T-pose: every local rotation is identity
    ret = VmcRetarget(skel)
    _, _, names, lp, lq = ret.solve(np.zeros(3), np.zeros((skel.n_joints, 3)))
    for n, q in zip(names, lq, strict=True):
        if not n.endswith(("Foot", "Toes")):  # CMU feet rest straight down / forward
            np.testing.assert_allclose(q, [0, 0, 0, 1], atol=1e-9, err_msg=n)
    i = names.index("LeftUpperArm")
    assert lp[i][0] < 0  # the left arm is on Unity's -x side
    # A-pose: arms 45 deg down at rest
    a = humanoid_skeleton()
    for side, sx in (("l", 1.0), ("r", -1.0)):
        for jn, length in ((f"{side}_elbow", 28), (f"{side}_wrist", 25)):
            j = a.index(jn)
            a.offsets[j] = np.array([sx, -1.0, 0.0]) / np.sqrt(2) * length
        a.end_sites[a.index(f"{side}_wrist")] = np.array([sx, -1.0, 0.0]) / np.sqrt(2) * 9
    ret = VmcRetarget(a)
    _, _, names, _, lq = ret.solve(np.zeros(3), np.zeros((a.n_joints, 3)))
    glob: dict[int, np.ndarray] = {}
    for k, j in enumerate(ret.joints):
        loc = _xyzw_to_matrix(lq[k])
        glob[j] = loc if ret.parent[k] < 0 else glob[ret.parent[k]] @ loc
    r_upper = glob[a.index("l_shoulder")]
    want = np.array([-1.0, -1.0, 0]) / np.sqrt(2)  # mirrored A-pose arm, Unity frame
    np.testing.assert_allclose(r_upper @ [-1.0, 0, 0], want, atol=1e-9)
    np.testing.assert_allclose(lq[names.index("LeftLowerArm")], [0, 0, 0, 1], atol=1e-9)
    _check_chain_directions(ret, *dance_pose(a, 0.3))


def test_root_and_hips_split():
    skel = humanoid_skeleton()
    ret = VmcRetarget(skel)
    root = np.array([50.0, 90.0, -20.0])
    rp, rq, names, lp, _ = ret.solve(root, np.zeros((skel.n_joints, 3)))
    np.testing.assert_allclose(rp, [-0.5, 0.0, -0.2])
    np.testing.assert_allclose(rq, [0, 0, 0, 1])
    np.testing.assert_allclose(lp[names.index("Hips")], [0.0, 0.9, 0.0])


def test_vmc_sink_bundle_with_fake_socket():
    class Sock:
        def __init__(self):
            self.sent = []

        def sendto(self, d, a):
            self.sent.append((d, a))

        def recvfrom(self, n):
            raise BlockingIOError

        def close(self):
            pass

    sock = Sock()
    sink = VmcSink(sock=sock, rate_hz=30.0)
    assert sink.sender.destinations == [("127.0.0.1", VMC_PORT)]
    skel = cgspeed_skeleton()
    sink.start(ShowInfo(skeleton=skel, fps=60.0, labels=[]))
    for i in range(6):
        root, ang = dance_pose(skel, i / 60)
        sink.on_frame(PoseFrame(index=i, t=i / 60, root_pos=root, angles=ang))
    per_frame = sink.encoder.packed.n_datagrams
    assert per_frame == 2  # 22 bones: 1,744 bytes in one bundle, too big for a datagram
    assert len(sock.sent) == 3 * per_frame
    frame0 = [d for d, _ in sock.sent[:per_frame]]
    bones = _check_vmc_bundle(frame0, len(sink.retarget.names))
    assert {"Hips", "Spine", "Chest", "UpperChest", "Neck", "Head", "LeftToes"} <= set(bones)


@pytest.mark.osc
def test_vmc_loopback_python_osc_receiver():
    got = []
    disp = Dispatcher()
    disp.map("/VMC/Ext/T", lambda addr, *a: got.append(a[0]))
    server = ThreadingOSCUDPServer(("127.0.0.1", 0), disp)
    th = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.01}, daemon=True)
    th.start()
    try:
        sink = VmcSink([f"127.0.0.1:{server.server_address[1]}"])
        skel = humanoid_skeleton()
        sink.start(ShowInfo(skeleton=skel, fps=60.0, labels=[]))
        for i in range(5):
            root, ang = dance_pose(skel, i / 60)
            sink.on_frame(PoseFrame(index=i, t=i / 60, root_pos=root, angles=ang))
        import time

        deadline = time.time() + 3.0
        while len(set(got)) < 5 and time.time() < deadline:
            time.sleep(0.01)
        sink.close()
    finally:
        server.shutdown()
        server.server_close()
    # every bundle of a frame carries its /VMC/Ext/T
    assert sorted(set(got)) == pytest.approx([i / 60 for i in range(5)], abs=1e-6)
    assert socket is not None


def test_ballroom_like_skeleton_arms_from_the_neck():
    from learn2dance.realtime.outputs.humanoid import humanoid_parent
    from tests.support.render import ballroom_like_skeleton

    skel = ballroom_like_skeleton()
    m = humanoid_map(skel)
    by = {skel.names[j]: b for j, b in m.items()}
    assert by["r_shoulder"] == "RightUpperArm" and by["l_wrist"] == "LeftHand"
    assert by["l_ankle"] == "LeftFoot" and by["l_toe"] == "LeftToes"
    assert by["spine"] == "Spine" and by["neck"] == "Neck" and by["head"] == "Head"
    assert "head_l" not in by and "l_hand" not in by and "l_heel" not in by
    # the receiver's UpperArm hangs under its chest chain, not under the neck
    assert skel.names[humanoid_parent(m, skel.index("l_shoulder"))] == "spine"
    ret = VmcRetarget(skel)
    # arms rest down: the correction turns Unity's T-pose arm (-x for the left) down
    _, _, names, _, lq = ret.solve(np.zeros(3), np.zeros((skel.n_joints, 3)))
    r_up = _xyzw_to_matrix(lq[names.index("LeftUpperArm")])
    r_sp = _xyzw_to_matrix(lq[names.index("Spine")])
    r_hips = _xyzw_to_matrix(lq[names.index("Hips")])
    np.testing.assert_allclose(r_hips @ r_sp @ r_up @ [-1.0, 0, 0], [0, -1.0, 0], atol=1e-9)
    for ph in (0.1, 0.6):
        _check_chain_directions(ret, *dance_pose(skel, ph))


def test_demo_corpus_skeleton_maps_by_heuristics():
    democorpus = pytest.importorskip("learn2dance.offline.corpus.demo")
    skel = democorpus.demo_skeleton()
    by = {skel.names[j]: b for j, b in humanoid_map(skel).items()}
    assert by["Spine"] == "Spine" and by["Chest"] == "Chest"  # not the CMU table's meaning
    assert by["LeftArm"] == "LeftUpperArm" and by["LeftToe"] == "LeftToes"
    ret = VmcRetarget(skel)
    _check_chain_directions(ret, *dance_pose(skel, 0.3))
