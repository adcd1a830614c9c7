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
