"""OSC and VMC at network size and engine cost: the vectorised quaternion / VMC solve
equals the matrix reference, the fixed-layout encoders send the reference messages, and
every datagram is at most 1,400 bytes (split over several bundles), checked over real
UDP with the 43-joint CMU skeleton and the demo skeleton."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_message import OscMessage

from learn2dance.realtime.engine.sinks import BeatInfo, PoseFrame, ShowInfo
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import Skeleton, local_matrices, matrix_to_quat
from learn2dance.realtime.outputs.datagrams import MAX_DATAGRAM_BYTES, PackedBundles, SlottedMessage
from learn2dance.realtime.outputs.local_quats import LocalQuaternions
from learn2dance.realtime.outputs.osc import (
    OscPoseEncoder,
    OscSink,
    frame_bundle,
    local_quaternions,
    osc_message,
    skeleton_datagrams,
)
from learn2dance.realtime.outputs.vmc import VmcEncoder, VmcRetarget, VmcSink
from tests.support.render import (
    ballroom_like_skeleton,
    cgspeed_skeleton,
    dance_pose,
    humanoid_skeleton,
)

ORDERS = ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"]


def _demo_skeleton() -> Skeleton:
    demo = pytest.importorskip("learn2dance.offline.corpus.demo")
    return demo.demo_skeleton()


def _cmu_skeleton(shared_data) -> tuple[Skeleton, np.ndarray, np.ndarray]:
    from learn2dance.realtime.motion.bvh import read_bvh

    mot = read_bvh(shared_data / "cmu_salsa" / "60_01_scaled.bvh.gz")
    return mot.skeleton, mot.root_pos, mot.angles


def _chain_skeleton(n: int) -> Skeleton:
    """A long chain of ``n`` joints, every rotation order."""
    return Skeleton(
        names=[f"j{i}" for i in range(n)],
        parents=[-1] + list(range(n - 1)),
        offsets=np.tile([0.0, 3.0, 1.0], (n, 1)),
        orders=[ORDERS[i % 6] for i in range(n)],
    )


@pytest.mark.parametrize("n", [1, 6, 43])
def test_local_quaternions_equal_the_matrix_path(rng, n):
    skel = _chain_skeleton(n)
    lq = LocalQuaternions(skel)
    for _ in range(20):
        ang = rng.uniform(-360, 360, size=(n, 3))
        want = matrix_to_quat(local_matrices(skel, ang[None])[0])
        np.testing.assert_allclose(lq(ang), want, atol=1e-12)
    # the same frame (key and array) is computed once; another frame is recomputed
    q1 = lq(ang, key=(1, 0.5))
    assert lq(ang, key=(1, 0.5)) is q1
    ang2 = ang.copy()
    ang2[0, 0] += 10.0
    want = matrix_to_quat(local_matrices(skel, ang2[None])[0])
    np.testing.assert_allclose(lq(ang2, key=(2, 0.6)), want, atol=1e-12)
    np.testing.assert_allclose(lq(ang2), want, atol=1e-12)  # no key: always computed


@pytest.mark.parametrize(
    "make", [humanoid_skeleton, cgspeed_skeleton, ballroom_like_skeleton, _demo_skeleton]
)
def test_vmc_solver_equals_the_reference(rng, make):
    skel = make()
    ret = VmcRetarget(skel)
    assert ret.solver.ok
    for k in range(10):
        root, ang = dance_pose(skel, k / 10)
        ang = ang + rng.normal(scale=20.0, size=ang.shape)
        fast, ref = ret.solve(root, ang), ret.solve_reference(root, ang)
        for a, b in zip(fast[:2] + fast[3:], ref[:2] + ref[3:], strict=True):
            np.testing.assert_allclose(a, b, atol=1e-9)


def test_vmc_solver_on_the_cmu_skeleton(shared_data):
    skel, root, ang = _cmu_skeleton(shared_data)
    ret = VmcRetarget(skel)
    assert ret.solver.ok and ret.solver.long_rows.size == 2  # lButtock -> lThigh, rThigh
    for f in (0, 100, 200):
        fast, ref = ret.solve(root[f], ang[f]), ret.solve_reference(root[f], ang[f])
        np.testing.assert_allclose(fast[3], ref[3], atol=1e-9)
        np.testing.assert_allclose(fast[4], ref[4], atol=1e-9)


def test_a_known_bad_solve_is_caught(rng):
    """The comparison above can fail: a solver with one wrong rest correction differs."""
    skel = humanoid_skeleton()
    ret = VmcRetarget(skel)
    ret.solver.k[3] = ret.solver.k[3][[1, 0, 2, 3]]
    ret.solver.a[12:16] = ret.solver.a[[13, 12, 14, 15]]
    root, ang = dance_pose(skel, 0.4)
    assert np.abs(ret.solve(root, ang)[4] - ret.solve_reference(root, ang)[4]).max() > 1e-3


def _messages(datagrams: list[bytes], *, drop_repeated: str = "") -> list[OscMessage]:
    out = []
    for n, d in enumerate(datagrams):
        b = OscBundle(d)
        for i in range(b.num_contents):
            m = b.content(i)
            if n > 0 and i == 0 and m.address == drop_repeated:
                continue
            out.append(m)
    return out


def _same_messages(got: list[OscMessage], want: list[OscMessage]) -> None:
    assert [m.address for m in got] == [m.address for m in want]
    for g, w in zip(got, want, strict=True):
        assert len(g.params) == len(w.params)
        for a, b in zip(g.params, w.params, strict=True):
            if isinstance(b, float):
                assert a == pytest.approx(b, abs=2e-6)
            else:
                assert a == b


@pytest.mark.parametrize("blend", [None, "Beat"])
def test_vmc_encoder_sends_the_reference_messages_in_small_datagrams(blend):
    skel = cgspeed_skeleton()
    ret = VmcRetarget(skel)
    enc = VmcEncoder(ret, blend=blend)
    root, ang = dance_pose(skel, 0.7)
    dgrams = enc.datagrams(1.25, root, ang, 0.5)
    assert len(dgrams) == 2 and max(map(len, dgrams)) <= MAX_DATAGRAM_BYTES
    got = _messages(dgrams, drop_repeated="/VMC/Ext/T")
    want = list(OscBundle(ret.bundle(PoseFrame(0, 1.25, root, ang))))
    if blend is not None:
        blends, got = got[3:5], got[:3] + got[5:]
        assert [m.address for m in blends] == ["/VMC/Ext/Blend/Val", "/VMC/Ext/Blend/Apply"]
        assert blends[0].params == ["Beat", 0.5] and blends[1].params == []
    _same_messages(got, want)
    for d in dgrams[1:]:  # every later bundle says which frame it belongs to
        assert OscBundle(d).content(0).address == "/VMC/Ext/T"


def test_vmc_beat_blend_pulse():
    class Sock:
        sent: list = []

        def sendto(self, d, a):
            self.sent.append(d)

        def close(self):
            pass

    sink = VmcSink(sock=Sock(), beat_blend="Beat", beat_blend_s=0.2)
    skel = humanoid_skeleton()
    sink.start(ShowInfo(skeleton=skel, fps=60.0, labels=[]))
    sink.on_beat(BeatInfo(index=0, t=1.0, position=1, tempo_bpm=120.0))
    assert sink.blend_value(1.0) == 1.0
    assert sink.blend_value(1.1) == pytest.approx(0.5)
    assert sink.blend_value(1.3) == 0.0
    root, ang = dance_pose(skel, 0.1)
    sink.on_frame(PoseFrame(0, 1.05, root, ang))
    val = [m for m in _messages(Sock.sent) if m.address == "/VMC/Ext/Blend/Val"]
    assert val[0].params[0] == "Beat" and val[0].params[1] == pytest.approx(0.75)
    with pytest.raises(ParameterError):
        VmcSink(sock=Sock(), beat_blend="Beat", beat_blend_s=0.0)


def test_osc_encoder_equals_frame_bundle_when_it_fits():
    skel = cgspeed_skeleton()
    enc = OscPoseEncoder(skel, 0.01)
    assert not enc.split
    root, ang = dance_pose(skel, 0.3)
    fr = PoseFrame(index=17, t=0.5, root_pos=root, angles=ang)
    (d,) = enc.datagrams(17, 0.5, root, ang)
    _same_messages(_messages([d]), list(OscBundle(frame_bundle(skel, fr, 0.01))))
    assert len(d) == len(frame_bundle(skel, fr, 0.01))


def test_osc_pose_of_a_large_skeleton_is_split_into_parts(rng):
    skel = _chain_skeleton(150)
    enc = OscPoseEncoder(skel, 0.01)
    assert enc.split
    ang = rng.uniform(-90, 90, size=(150, 3))
    dgrams = enc.datagrams(3, 0.05, np.zeros(3), ang)
    assert len(dgrams) >= 3 and max(map(len, dgrams)) <= MAX_DATAGRAM_BYTES
    q = np.full((150, 4), np.nan)
    msgs = _messages(dgrams)
    for m in msgs[:-1]:
        assert m.address == "/l2d/pose/part"
        first, k, index, t, *vals = m.params
        assert index == 3 and t == pytest.approx(0.05)
        q[first : first + k] = np.reshape(vals, (k, 4))
    assert msgs[-1].address == "/l2d/root"
    np.testing.assert_allclose(q, local_quaternions(skel, ang), atol=1e-6)


def test_skeleton_message_parts_reassemble():
    skel = _chain_skeleton(80)
    parts = skeleton_datagrams(skel, 0.01)
    assert len(parts) > 1 and max(map(len, parts)) <= MAX_DATAGRAM_BYTES
    names = []
    for d in parts:
        (m,) = _messages([d])
        assert m.address == "/l2d/skeleton/part"
        n, first, k, *rows = m.params
        assert n == 80 and first == len(names) and len(rows) == 5 * k
        names += rows[0::5]
    assert names == skel.names
    small = skeleton_datagrams(humanoid_skeleton(), 0.01)
    assert len(small) == 1 and _messages(small)[0].address == "/l2d/skeleton"


def test_packed_bundles_refuse_what_cannot_fit():
    big = SlottedMessage(osc_message("/x", "s", ["a" * 1500]))
    with pytest.raises(ParameterError, match="cannot fit"):
        PackedBundles([big])
    pb = PackedBundles([SlottedMessage(osc_message("/x", "", []), "ff")])
    with pytest.raises(ParameterError):
        pb.fill(np.zeros(3))


def _receiver() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.5)
    return s


def _drain(s: socket.socket, want_frames: int, addr_of_frame: str) -> list[bytes]:
    got: list[bytes] = []
    deadline = time.time() + 5.0
    while time.time() < deadline:
        try:
            got.append(s.recv(65536))
        except TimeoutError:
            if sum(addr_of_frame.encode() in d for d in got) >= want_frames:
                break
    return got


def _stream_both(skel: Skeleton, roots: np.ndarray, angles: np.ndarray) -> tuple[list, list, int]:
    r_osc, r_vmc = _receiver(), _receiver()
    osc = OscSink([r_osc.getsockname()], skeleton_every_s=0.1)
    vmc = VmcSink([r_vmc.getsockname()], beat_blend="Beat")
    info = ShowInfo(skeleton=skel, fps=60.0, labels=["a"])
    try:
        for s in (osc, vmc):
            s.start(info)
        n = len(roots)
        for i in range(n):
            fr = PoseFrame(index=i, t=i / 60, root_pos=roots[i], angles=angles[i])
            if i % 30 == 0:
                b = BeatInfo(index=i // 30, t=i / 60, position=1, tempo_bpm=120.0)
                osc.on_beat(b)
                vmc.on_beat(b)
            osc.on_frame(fr)
            vmc.on_frame(fr)
            time.sleep(0.0005)
        got_osc = _drain(r_osc, n, "/l2d/root")
        got_vmc = _drain(r_vmc, n, "/VMC/Ext/Root/Pos")
        return got_osc, got_vmc, len(vmc.retarget.names)
    finally:
        for s in (osc, vmc, r_osc, r_vmc):
            s.close()


def _check_stream(got_osc: list, got_vmc: list, n: int, n_bones: int) -> None:
    assert got_osc and got_vmc
    assert max(map(len, got_osc)) <= MAX_DATAGRAM_BYTES
    assert max(map(len, got_vmc)) <= MAX_DATAGRAM_BYTES
    roots = [m for m in _messages(got_osc) if m.address == "/l2d/root"]
    assert len(roots) == n
    # every frame's bones all arrive, each bone once per frame
    per_t: dict[float, set] = {}
    for d in got_vmc:
        b = OscBundle(d)
        t = next(
            b.content(i).params[0]
            for i in range(b.num_contents)
            if b.content(i).address == "/VMC/Ext/T"
        )
        for i in range(b.num_contents):
            m = b.content(i)
            if m.address == "/VMC/Ext/Bone/Pos":
                assert m.params[0] not in per_t.setdefault(t, set())
                per_t[t].add(m.params[0])
    assert len(per_t) == n
    assert all(len(v) == n_bones for v in per_t.values())


@pytest.mark.osc
def test_loopback_datagrams_fit_with_the_demo_skeleton():
    skel = _demo_skeleton()
    poses = [dance_pose(skel, k / 40) for k in range(40)]
    roots, angles = np.array([p[0] for p in poses]), np.array([p[1] for p in poses])
    got_osc, got_vmc, n_bones = _stream_both(skel, roots, angles)
    _check_stream(got_osc, got_vmc, 40, n_bones)


@pytest.mark.osc
@pytest.mark.shared_data
def test_loopback_datagrams_fit_with_the_43_joint_cmu_skeleton(shared_data):
    skel, root, ang = _cmu_skeleton(shared_data)
    assert skel.n_joints == 43
    got_osc, got_vmc, n_bones = _stream_both(skel, root[:40], ang[:40])
    _check_stream(got_osc, got_vmc, 40, n_bones)
    skel_msgs = [m for m in _messages(got_osc) if m.address.startswith("/l2d/skeleton")]
    assert skel_msgs  # sent at start (and again every 0.1 s)
