"""The OSC / VMC / BVH sinks in a child process: what they send and record is what the
in-process sinks send and record; start-up and close errors reach the engine's side."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest
from pythonosc.osc_bundle import OscBundle

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo
from learn2dance.realtime.errors import L2DError
from learn2dance.realtime.motion.bvh import read_bvh
from learn2dance.realtime.outputs.output_process import OutputProcess, _messages
from tests.support.render import dance_pose, humanoid_skeleton

pytestmark = pytest.mark.osc


def _receiver() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.3)
    return s


def _all(s: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(s.recv(65536))
        except TimeoutError:
            return out


def _addresses(datagrams: list[bytes]) -> list[str]:
    out = []
    for d in datagrams:
        b = OscBundle(d)
        out += [b.content(i).address for i in range(b.num_contents)]
    return out


def test_child_sinks_send_and_record_the_show(tmp_path):
    r_osc, r_vmc = _receiver(), _receiver()
    bvh = tmp_path / "show.bvh"
    out = OutputProcess(
        [
            ("osc", {"destinations": [r_osc.getsockname()], "skeleton_every_s": 0.0}),
            ("vmc", {"destinations": [r_vmc.getsockname()], "beat_blend": "Beat"}),
            ("bvh", {"path": str(bvh)}),
        ]
    )
    assert out.record == str(bvh)
    skel = humanoid_skeleton()
    out.start(ShowInfo(skeleton=skel, fps=60.0, labels=["a", "b"], meter=3))
    poses = [dance_pose(skel, k / 30) for k in range(30)]
    out.on_beat(BeatInfo(index=0, t=0.0, position=1, tempo_bpm=120.0))
    out.on_bar(BarInfo(index=0, t=0.0, duration_s=1.5, label="a", next_label="b"))
    for k, (root, ang) in enumerate(poses):
        out.on_frame(
            PoseFrame(index=k, t=k / 60, root_pos=root, angles=ang, bar=0, bar_phase=k / 30)
        )
    out.close()
    st = out.stats()
    assert st["outputs_messages"] == 32 and st["outputs_dropped"] == 0
    assert st["osc"]["osc_frames_sent"] == 30 and st["vmc"]["vmc_frames_sent"] == 30
    assert st["bvh"]["bvh_frames"] == 30
    got_osc, got_vmc = _all(r_osc), _all(r_vmc)
    addrs = _addresses(got_osc)
    assert addrs.count("/l2d/pose") == 30 and addrs.count("/l2d/bar") == 1
    assert addrs.count("/l2d/beat") == 1 and addrs.count("/l2d/skeleton") == 1
    assert _addresses(got_vmc).count("/VMC/Ext/Root/Pos") == 30
    assert "/VMC/Ext/Blend/Val" in _addresses(got_vmc)
    mot = read_bvh(bvh)  # the recording holds the very poses sent
    np.testing.assert_allclose(mot.angles, np.array([p[1] for p in poses]), atol=1e-4)
    for s in (r_osc, r_vmc):
        s.close()


def test_a_sink_that_cannot_start_is_an_error_of_the_show():
    out = OutputProcess([("osc", {"destinations": ["no-such-host.invalid:9000"]})])
    t0 = time.perf_counter()
    with pytest.raises(L2DError, match="cannot resolve"):
        out.start(ShowInfo(skeleton=humanoid_skeleton(), fps=60.0, labels=[]))
    assert time.perf_counter() - t0 < 60


def test_a_recording_that_cannot_be_written_fails_at_close(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    out = OutputProcess([("bvh", {"path": str(blocker / "sub" / "show.bvh")})])
    skel = humanoid_skeleton()
    out.start(ShowInfo(skeleton=skel, fps=60.0, labels=[]))
    root, ang = dance_pose(skel, 0.1)
    out.on_frame(PoseFrame(index=0, t=0.0, root_pos=root, angles=ang))
    with pytest.raises(L2DError, match="'bvh' failed to close"):
        out.close()


def test_message_framing_keeps_partial_messages():
    import struct

    a, b = b"Fxyz", b"C"
    buf = bytearray(struct.pack("=I", 4) + a + struct.pack("=I", 1))
    assert _messages(buf) == [a] and len(buf) == 4
    buf += b
    assert _messages(buf) == [b] and not buf


def _frame_msg(index: int, due: float) -> bytes:
    from learn2dance.realtime.outputs.output_process import _FRAME_HEAD

    return _FRAME_HEAD.pack(b"F", index, index / 60, 0, 0.0, due) + bytes(8 * 6)


def test_pacer_holds_each_frame_until_due_and_its_beats_with_it():
    from learn2dance.realtime.outputs.output_process import MAX_HOLD_S, Pacer

    p = Pacer()
    beat, bar = b"B" + bytes(40), b"R{}"
    assert p.due(0.0) == []
    p.add(beat, 10.0)  # nothing paced yet: at once
    assert p.due(10.0) == [beat]
    f0, f1, f2 = _frame_msg(0, 10.1), _frame_msg(1, 10.2), _frame_msg(2, 9.99)
    p.add(f0, 10.0)
    p.add(bar, 10.0)  # queued before frame 1: leaves with it
    p.add(f1, 10.0)
    p.add(beat, 10.0)  # after the last frame: waits for the next one
    assert p.next_due() == pytest.approx(10.1)
    assert p.due(10.099) == []
    assert p.due(10.1) == [f0]
    assert p.due(10.15) == []
    assert p.due(10.25) == [bar, f1]
    p.add(f2, 10.25)  # came after its time: at once, counted
    far = _frame_msg(3, 10.3 + MAX_HOLD_S + 0.1)  # a clock gone wrong: at once, counted
    p.add(far, 10.3)
    assert p.due(10.3) == [beat, f2, far]
    p.add(_frame_msg(4, 0.0), 10.3)  # no due time: at once
    assert len(p.due(10.3)) == 1
    st = p.stats()
    assert st["frames_paced"] == 3 and st["frames_late"] == 1 and st["frames_unpaced"] == 1
    assert st["max_late_ms"] == pytest.approx(260.0)
    assert st["sent_after_due_ms"]["max"] == pytest.approx(310.0)
    p.add(_frame_msg(5, 11.0), 10.4)
    p.add(beat, 10.4)
    assert len(p.flush()) == 2 and p.next_due() is None


def test_paced_frames_reach_the_receiver_at_their_due_time():
    import threading

    r = _receiver()
    arrivals: list[float] = []

    def listen() -> None:
        for _ in range(400):
            try:
                d = r.recv(65536)
            except TimeoutError:
                continue
            if b"/l2d/pose" in d:
                arrivals.append(time.monotonic())
            if len(arrivals) == 20:
                return

    th = threading.Thread(target=listen, daemon=True)
    th.start()
    out = OutputProcess([("osc", {"destinations": [r.getsockname()], "skeleton_every_s": 0.0})])
    skel = humanoid_skeleton()
    out.start(ShowInfo(skeleton=skel, fps=60.0, labels=[]))
    root, ang = dance_pose(skel, 0.1)
    t0 = time.monotonic() + 0.3
    due = [t0 + 0.02 * k for k in range(20)]
    for k, d in enumerate(due):  # handed over at once, ahead of their time
        out.on_frame(PoseFrame(index=k, t=k / 60, root_pos=root, angles=ang, due=d))
    th.join(timeout=5.0)
    out.close()
    r.close()
    assert len(arrivals) == 20
    after = np.array(arrivals) - np.array(due)
    assert after.min() >= -0.002, after  # never early (the child's clock is the same)
    assert np.median(after) <= 0.01, after
    st = out.stats()
    assert st["outputs_frames_paced"] == 20 and st["outputs_frames_late"] == 0
