"""Ableton Link as the bar clock, with a real second Link peer in another process (Link
discovers peers over the loopback): the engine's bars follow the peer's bar grid (period
within 1 %, bar starts within 20 ms); when the peer leaves, the audio tracker takes over
with no gap in the pose stream."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
import soundfile as sf
from pythonosc.osc_bundle import OscBundle

from learn2dance.realtime.cli.main import main
from learn2dance.realtime.clock.base import beats_between
from learn2dance.realtime.clock.link import LinkClock, aligned_beat

BPM, QUANTUM = 123.0, 4


def test_aligned_beat_and_the_beats_crossed():
    assert aligned_beat(10.2, 2.2, 4) == pytest.approx(10.2)
    assert aligned_beat(10.2, 0.2, 4) == pytest.approx(8.2)  # bar starts at multiples of 4
    assert aligned_beat(10.2, 3.9, 4) == pytest.approx(11.9)
    got = beats_between(7.5, 9.25, host_now_s=100.0, tempo_bpm=120.0, meter=4)
    assert [(k, p) for k, _, p in got] == [(8, 1), (9, 2)]
    assert got[0][1] == pytest.approx(100.0 - 1.25 * 0.5)


class FakeLink:
    """Link's properties, set by the test."""

    def __init__(self) -> None:
        self.quantum, self.enabled, self.tempo, self.num_peers = 4, False, 120.0, 0
        self.beat = self.phase = 0.0
        self.t = 50.0

    @property
    def time(self):
        import datetime

        return datetime.timedelta(seconds=self.t)


def test_link_leads_only_with_peers_and_publishes_when_asked():
    fl = FakeLink()
    clock = LinkClock(3, publish=True, link=fl)
    assert fl.quantum == 3 and fl.enabled
    assert clock.poll(0.0, 4) is None and fl.quantum == 4  # alone: the audio leads
    clock.tempo_hint(97.0)
    assert fl.tempo == 97.0  # published while the audio leads
    fl.num_peers, fl.tempo = 1, 120.0
    assert clock.poll(0.1, 4) == []  # joined: no backlog
    fl.t, fl.beat, fl.phase = 50.6, 1.2, 1.2
    beats = clock.poll(0.7, 4)
    assert [(b.index, b.position) for b in beats] == [(1, 2)]
    assert beats[0].time_s == pytest.approx(0.7 - 0.2 * 0.5)
    assert beats[0].next_downbeat_s == pytest.approx(beats[0].time_s + 3 * 0.5)
    clock.tempo_hint(90.0)
    assert fl.tempo == 120.0  # not while Link leads


def _receiver() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.2)
    return s


def _poses(datagrams: list[bytes]) -> list[tuple[int, float]]:
    out = []
    for d in datagrams:
        b = OscBundle(d)
        for i in range(b.num_contents):
            m = b.content(i)
            if m.address == "/l2d/pose":
                out.append((m.params[0], m.params[1]))
    return out


def _peer_downbeats(lines: list[str]) -> np.ndarray:
    """The peer's bar starts (Link time, s) from its ``T time phase`` lines."""
    spb = 60.0 / BPM
    starts = [float(t) + (QUANTUM - float(ph)) * spb for _, t, ph in (ln.split() for ln in lines)]
    return np.array(starts)


@pytest.fixture(scope="module")
def one_meter_model(tmp_path_factory):
    d = tmp_path_factory.mktemp("link")
    corpus, model = d / "corpus", d / "model"
    assert main(["corpus", "demo", str(corpus), "--pieces", "1"]) == 0  # one piece: 4/4
    train = ["train", str(corpus), "-o", str(model), "--iter", "3", "--states", "3"]
    assert main(train + ["--mix", "1", "--k-max", "4"]) == 0
    x, sr = sf.read(sorted((corpus / "pieces").glob("*/audio.wav"))[0], dtype="float32")
    clip = d / "clip.wav"
    sf.write(clip, x[: 15 * sr], sr)
    return model, clip, d


@pytest.mark.slow
@pytest.mark.osc
def test_bars_follow_a_real_link_peer_then_the_audio_when_it_leaves(one_meter_model):
    model, clip, d = one_meter_model
    assert json.loads((model / "model.json").read_text())["meter"] == QUANTUM
    peer = subprocess.Popen(
        [sys.executable, "-m", "tests.support.link_peer", str(BPM), str(QUANTUM), "7"],
        stdout=subprocess.PIPE,
        text=True,
    )
    rx = _receiver()
    got: list[bytes] = []
    stop = threading.Event()

    def recv():
        while not stop.is_set():
            try:
                got.append(rx.recv(65536))
            except TimeoutError:
                pass

    th = threading.Thread(target=recv, daemon=True)
    th.start()
    st_path = d / "stats.json"
    argv = ["live", str(model), "--input", str(clip), "--speed", "1", "--headless", "-q"]
    host, port = rx.getsockname()
    argv += ["--clock", "link", "--osc", f"{host}:{port}", "--stats", str(st_path)]
    try:
        rc = main(argv)
        out, _ = peer.communicate(timeout=30)
    finally:
        peer.kill()
        time.sleep(0.3)
        stop.set()
        th.join(2)
        rx.close()
    assert rc == 0
    lines = out.splitlines()
    assert lines[0] == "READY" and lines[-1] == "LEFT"
    st = json.loads(st_path.read_text())
    clock = st["clock"]
    assert [s["clock"] for s in clock["switches"]] == ["link", "audio"]
    left_at = clock["switches"][1]["t"]
    link_bars = [b for b in st["bar_log"] if b["clock"] == "link"]
    assert len(link_bars) >= 2
    period = 60.0 * QUANTUM / BPM
    for b in link_bars:  # the period within 1 %
        assert b["end"] - b["start"] == pytest.approx(period, rel=0.01)
        assert b["clock_tempo_bpm"] == pytest.approx(BPM, rel=1e-3)
    downbeats = _peer_downbeats([ln for ln in lines if ln.startswith("T ")])
    for b in link_bars:  # bar starts on the peer's bar grid within 20 ms
        t_link = b["start"] + clock["link_offset_s"]
        assert np.min(np.abs(downbeats - t_link)) < 0.020, b
    # after the peer left: the audio tracker's bars, and the poses never stopped
    assert any(b["clock"] == "audio" and b["start"] > left_at for b in st["bar_log"])
    poses = _poses(got)
    idx = [i for i, _ in poses]
    assert idx == list(range(len(idx))) and len(idx) == st["pose_frames"]
    t = np.array([t for _, t in poses])
    assert t[-1] > left_at + 3.0
    assert np.max(np.diff(t)) < 1.5 / st["fps"]
