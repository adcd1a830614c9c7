"""OSC out (/l2d namespace): byte-exact builders, bundles, rate control, the sender that
never blocks, and a loopback run received by python-osc."""

from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np
import pytest
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.osc_server import ThreadingOSCUDPServer

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import local_matrices, quat_to_matrix
from learn2dance.realtime.outputs.osc import (
    FrameRate,
    OscSink,
    UdpSender,
    bar_message,
    beat_message,
    frame_bundle,
    osc_address,
    osc_bundle,
    osc_message,
    osc_string,
    pose_message,
    root_message,
    skeleton_message,
    tempo_message,
)
from tests.support.render import cgspeed_skeleton, dance_pose, humanoid_skeleton


def _f(x: float) -> bytes:
    return struct.pack(">f", x)


def _i(x: int) -> bytes:
    return struct.pack(">i", x)


# ----------------------------------------------------------------------------- bytes


def test_osc_string_padding():
    assert osc_string("") == b"\x00\x00\x00\x00"
    assert osc_string("abc") == b"abc\x00"
    assert osc_string("abcd") == b"abcd\x00\x00\x00\x00"
    assert osc_string("/l2d/bar") == b"/l2d/bar\x00\x00\x00\x00"
    with pytest.raises(ParameterError):
        osc_string("a\x00b")


def test_tempo_message_bytes():
    assert tempo_message(120.0) == b"/l2d/tempo\x00\x00,f\x00\x00\x42\xf0\x00\x00"


def test_beat_message_bytes():
    want = b"/l2d/beat\x00\x00\x00,ifi\x00\x00\x00\x00" + _i(17) + _f(8.5) + _i(2)
    assert beat_message(17, 8.5, 2) == want


def test_bar_message_bytes():
    want = (
        b"/l2d/bar\x00\x00\x00\x00,ifss\x00\x00\x00"
        + _i(3)
        + _f(6.0)
        + b"W-22-1\x00\x00"
        + b"W-18-1\x00\x00"
    )
    assert bar_message(3, 6.0, "W-22-1", "W-18-1") == want


def test_pose_message_bytes_one_joint():
    q = np.array([[1.0, 0.0, 0.5, -0.25]])
    want = (
        b"/l2d/pose\x00\x00\x00,ifffff\x00"
        + _i(42)
        + _f(1.5)
        + _f(1.0)
        + _f(0.0)
        + _f(0.5)
        + _f(-0.25)
    )
    assert pose_message(42, 1.5, q) == want


def test_pose_message_matches_python_osc_builder(rng):
    q = rng.normal(size=(23, 4))
    b = OscMessageBuilder("/l2d/pose")
    b.add_arg(7, "i")
    b.add_arg(0.25, "f")
    for v in q.reshape(-1):
        b.add_arg(float(v), "f")
    assert pose_message(7, 0.25, q) == b.build().dgram


def test_generic_message_matches_python_osc_builder():
    b = OscMessageBuilder("/x/y")
    for v, t in ((1, "i"), ("hello", "s"), (2.5, "f"), ("", "s"), (3.25, "d")):
        b.add_arg(v, t)
    assert osc_message("/x/y", "isfsd", [1, "hello", 2.5, "", 3.25]) == b.build().dgram
    with pytest.raises(ParameterError):
        osc_message("nope", "i", [1])
    with pytest.raises(ParameterError):
        osc_message("/a", "ii", [1])


def test_bundle_layout_and_parse():
    m1, m2 = tempo_message(100.0), beat_message(0, 0.0, 1)
    b = osc_bundle([m1, m2])
    assert b[:8] == b"#bundle\x00"
    assert b[8:16] == b"\x00\x00\x00\x00\x00\x00\x00\x01"
    assert b[16:20] == _i(len(m1)) and b[20 : 20 + len(m1)] == m1
    parsed = OscBundle(b)
    assert [m.address for m in parsed] == ["/l2d/tempo", "/l2d/beat"]
    assert osc_address(b) == "/l2d/tempo"
    assert osc_address(m2) == "/l2d/beat"
    assert osc_address(b"garbage") == ""


def test_root_and_skeleton_messages():
    assert root_message(np.array([1.0, 2.0, -0.5])) == (
        b"/l2d/root\x00\x00\x00,fff\x00\x00\x00\x00" + _f(1.0) + _f(2.0) + _f(-0.5)
    )
    skel = humanoid_skeleton()
    m = OscMessage(skeleton_message(skel, 0.01))
    p = m.params
    assert p[0] == skel.n_joints
    names = p[1::5]
    parents = p[2::5]
    assert names == skel.names and parents == skel.parents
    off = np.array([p[3 + 5 * j : 6 + 5 * j] for j in range(skel.n_joints)])
    np.testing.assert_allclose(off, skel.offsets * 0.01, atol=1e-6)


def test_frame_bundle_quaternions_are_local_rotations():
    skel = cgspeed_skeleton()
    root, ang = dance_pose(skel, 0.37)
    fr = PoseFrame(index=5, t=0.125, root_pos=root, angles=ang)
    msgs = list(OscBundle(frame_bundle(skel, fr, 0.01)))
    assert [m.address for m in msgs] == ["/l2d/pose", "/l2d/root"]
    pose = msgs[0].params
    assert pose[0] == 5 and pose[1] == pytest.approx(0.125)
    q = np.array(pose[2:]).reshape(skel.n_joints, 4)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    want = local_matrices(skel, ang[None])[0]
    np.testing.assert_allclose(quat_to_matrix(q), want, atol=1e-5)
    np.testing.assert_allclose(msgs[1].params, (root + skel.offsets[0]) * 0.01, atol=1e-6)


def test_frame_rate_decimation():
    r = FrameRate(30.0)
    sent = sum(r.due(i / 60.0) for i in range(600))
    assert sent == 300
    r = FrameRate(None)
    assert all(r.due(i / 60.0) for i in range(10))
    r = FrameRate(24.0)
    sent = sum(r.due(i / 60.0) for i in range(600))
    assert abs(sent - 240) <= 1


# ----------------------------------------------------------------------------- transport


class _FakeSocket:
    def __init__(self, exc=None):
        self.exc = exc
        self.sent: list[tuple[bytes, tuple]] = []

    def sendto(self, data, addr):
        if self.exc is not None:
            raise self.exc
        self.sent.append((data, addr))
        return len(data)

    def recvfrom(self, n):
        raise BlockingIOError

    def close(self):
        pass


def _show(skel):
    return ShowInfo(skeleton=skel, fps=60.0, labels=["A", "B"], meter=4)


def test_sink_with_fake_socket_several_destinations_and_rate():
    sock = _FakeSocket()
    sink = OscSink(
        ["127.0.0.1:9001", "127.0.0.1:9002"], rate_hz=30.0, sock=sock, skeleton_every_s=0
    )
    skel = humanoid_skeleton()
    sink.start(_show(skel))
    assert [osc_address(d) for d, _ in sock.sent] == ["/l2d/skeleton"] * 2
    sock.sent.clear()
    for i in range(60):
        root, ang = dance_pose(skel, i / 60)
        sink.on_frame(PoseFrame(index=i, t=i / 60, root_pos=root, angles=ang))
    sink.on_beat(BeatInfo(index=0, t=0.5, position=1, tempo_bpm=120.0))
    sink.on_bar(BarInfo(index=0, t=0.5, duration_s=2.0, label="A", next_label="B"))
    addrs = [osc_address(d) for d, _ in sock.sent]
    assert addrs.count("/l2d/pose") == 60  # 30 frames x 2 destinations
    assert {a for _, a in sock.sent} == {("127.0.0.1", 9001), ("127.0.0.1", 9002)}
    assert addrs[-4:] == ["/l2d/beat", "/l2d/beat", "/l2d/bar", "/l2d/bar"]
    st = sink.stats()
    assert st["osc_frames_sent"] == 30 and st["osc_frames_skipped"] == 30


@pytest.mark.parametrize(
    "exc", [BlockingIOError(), ConnectionRefusedError(), OSError(101, "unreachable")]
)
def test_sender_counts_and_never_raises(exc):
    s = UdpSender(["127.0.0.1:9"], default_port=9000, sock=_FakeSocket(exc))
    for _ in range(10):
        s.send(b"x" * 8)
    if isinstance(exc, BlockingIOError):
        assert s.dropped == 10 and s.errors == 0
    else:
        assert s.errors == 10 and s.dropped == 0
    assert s.packets == 0


def test_bad_destinations():
    with pytest.raises(ParameterError):
        UdpSender([], default_port=1)
    with pytest.raises(ParameterError):
        UdpSender(["127.0.0.1:notaport"], default_port=1)
    with pytest.raises(ParameterError):
        UdpSender(["127.0.0.1:70000"], default_port=1)


# ----------------------------------------------------------------------------- real UDP


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.osc
def test_loopback_every_frame_of_10s_at_60hz_in_order():
    got: list[tuple[int, float]] = []
    roots: list[int] = []
    skel_msgs: list[int] = []
    lock = threading.Lock()
    cond = threading.Condition(lock)

    def on_pose(addr, *args):
        with cond:
            got.append((args[0], args[1]))
            cond.notify_all()

    disp = Dispatcher()
    disp.map("/l2d/pose", on_pose)
    disp.map("/l2d/root", lambda addr, *a: roots.append(len(a)))
    disp.map("/l2d/skeleton", lambda addr, *a: skel_msgs.append(a[0]))
    server = ThreadingOSCUDPServer(("127.0.0.1", 0), disp)
    port = server.server_address[1]
    th = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.01}, daemon=True)
    th.start()
    try:
        skel = cgspeed_skeleton()
        sink = OscSink([f"127.0.0.1:{port}"], skeleton_every_s=0)
        sink.start(_show(skel))
        poses = [dance_pose(skel, i / 120) for i in range(60)]
        n = 600  # 10 s at 60 Hz
        t0 = time.perf_counter()
        for i in range(n):
            root, ang = poses[i % 60]
            sink.on_frame(PoseFrame(index=i, t=i / 60.0, root_pos=root, angles=ang))
            with cond:  # as fast as the receiver keeps up: one frame in flight
                ok = cond.wait_for(lambda i=i: len(got) > i, timeout=2.0)
            assert ok, f"frame {i} never arrived"
        elapsed = time.perf_counter() - t0
        sink.close()
    finally:
        server.shutdown()
        server.server_close()
    assert [g[0] for g in got] == list(range(n))
    np.testing.assert_allclose([g[1] for g in got], np.arange(n) / 60.0, atol=1e-5)
    assert len(roots) == n and set(roots) == {3}
    assert skel_msgs == [skel.n_joints]
    assert elapsed < 30.0


@pytest.mark.osc
def test_skeleton_sent_on_request():
    asker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    asker.bind(("127.0.0.1", 0))
    asker.settimeout(2.0)
    sink_port = _free_port()
    sink = OscSink(["127.0.0.1:9"], bind=("127.0.0.1", sink_port), skeleton_every_s=0)
    skel = humanoid_skeleton()
    sink.start(_show(skel))
    try:
        asker.sendto(osc_message("/l2d/skeleton/get", "", []), ("127.0.0.1", sink_port))
        time.sleep(0.05)
        root, ang = dance_pose(skel, 0.0)
        sink.on_frame(PoseFrame(index=0, t=0.0, root_pos=root, angles=ang))
        data, _ = asker.recvfrom(65536)
    finally:
        asker.close()
        sink.close()
    msgs = list(OscBundle(data))
    assert msgs[0].address == "/l2d/skeleton" and msgs[0].params[1::5] == skel.names
    assert sink.stats()["osc_skeleton_requests"] == 1


@pytest.mark.osc
def test_receiver_down_never_blocks_the_sender():
    closed = _free_port()  # nobody listens there
    skel = cgspeed_skeleton()
    sink = OscSink([f"127.0.0.1:{closed}", "192.0.2.1:9000"], skeleton_every_s=1.0)
    sink.start(_show(skel))
    poses = [dance_pose(skel, i / 60) for i in range(60)]
    worst = 0.0
    t0 = time.perf_counter()
    for i in range(600):
        root, ang = poses[i % 60]
        a = time.perf_counter()
        sink.on_frame(PoseFrame(index=i, t=i / 60.0, root_pos=root, angles=ang))
        worst = max(worst, time.perf_counter() - a)
    total = time.perf_counter() - t0
    sink.close()
    st = sink.stats()
    # 600 frames to two dead receivers: well under the 10 s they represent, no frame stalls
    assert total < 1.5, total
    assert worst < 0.05, worst
    assert st["osc_frames_sent"] == 600
    assert st["osc_packets"] + st["osc_errors"] + st["osc_dropped"] >= 1200
