"""`l2d demo` end to end (headless, --fast) and the demo/ operator scripts.

The slow test runs the whole Quickstart path in a temporary directory: corpus, training,
a new track, the live engine with the video sink, and checks the outputs: an mp4 with an
audio stream as long as the track, a timeline with one figure per tracked bar whose bars
line up with the track's true bars, and the stats. A second run must reuse the caches.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from learn2dance.realtime.cli import demo_assets, demo_progress, demo_show, demo_timeline
from learn2dance.realtime.cli.main import main
from learn2dance.realtime.engine.sinks import BarInfo, PoseFrame
from tests.support.fakes import FakeOutputStream

REPO = Path(__file__).resolve().parents[3]
DEMO = REPO / "demo"


# ----------------------------------------------------------------------------- fast


def test_demo_help_teaches(capsys):
    with pytest.raises(SystemExit) as e:
        main(["demo", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for s in ("--headless", "--window", "--fast", "--rebuild", "--no-osc", "default: 40", "9000"):
        assert s in out


def test_unit_labels_expand_multibar_figures():
    figs = [{"label": "F00", "bars": 1}, {"label": "F11", "bars": 2}, {"label": "F03", "bars": 1}]
    assert demo_assets.unit_labels(figs) == ["F00", "F11#1/2", "F11#2/2", "F03"]
    assert demo_timeline.base_figure("F11#2/2") == "F11"


def test_tree_digest_sees_content_changes(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "x.bin").write_bytes(b"123")
    d0 = demo_assets.tree_digest(tmp_path)
    demo_assets.write_stamp(tmp_path, {"digest": d0})  # the stamp itself is excluded
    assert demo_assets.tree_digest(tmp_path) == d0
    (tmp_path / "a" / "x.bin").write_bytes(b"124")
    assert demo_assets.tree_digest(tmp_path) != d0
    assert demo_assets.tree_digest(tmp_path / "missing") == ""


def test_cut_at_bar_keeps_whole_bars_and_fades_out():
    sr = 100
    y = np.ones(1200, dtype=np.float32)
    bars = np.array([0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0])
    cut, k = demo_assets.cut_at_bar(y, sr, bars, 9.0)
    assert k == 5  # 5 whole bars (10 s) are the fewest reaching 9 s
    assert cut.size == 1100 and y[-1] == 1.0  # 1 s tail; the input is not changed
    assert cut[999] == 1.0 and cut[1000] == 1.0 and cut[1079] < 0.02
    assert np.all(cut[1080:] == 0.0)
    assert demo_assets.cut_at_bar(y, sr, bars, 1.0)[1] == 4  # at least 4 bars


def _feed(sink, bars):
    for i, (t, lab, hold) in enumerate(bars):
        sink.on_bar(BarInfo(i, t, 2.0, lab, extra={"hold": hold}))
        sink.on_frame(PoseFrame(i, t + 0.1, np.zeros(3), np.zeros((2, 3)), bar=i, label=lab))


def test_timeline_rows_and_quality_against_truth():
    track = {
        "bars": [0.5, 2.5, 4.5, 6.5],
        "reference_figures": ["F00", "F01", "F03"],
        "bar_patterns": ["P0", "P0", "P2"],
        "pattern_figures": {"P0": ["F00", "F01"], "P2": ["F03", "F04"]},
    }
    sink = demo_timeline.TimelineSink()
    # a hold bar, then three tracked bars (20 ms late, on time, 150 ms early), then a tail
    _feed(sink, [(0.0, "F00", True), (0.52, "F01", False), (2.5, "F01", False),
                 (4.35, "F05", False), (6.5, "F00", False)])  # fmt: skip
    rows = demo_timeline.timeline_rows(sink, 7.5, track, 30.0)
    assert [r["hud_bar"] for r in rows] == [1, 2, 3, 4, 5]
    assert rows[0]["end_s"] == 0.52 and rows[-1]["end_s"] == 7.5
    assert rows[1]["video_frames"] == [16, 75]
    assert rows[1]["true_bar"] == 0 and rows[1]["true_start_error_ms"] == pytest.approx(20.0)
    assert "true_bar" not in rows[4]  # the tail after the last true bar has no truth
    q = demo_timeline.timeline_quality(rows, track)
    assert q["decoded_bars"] == 4 and q["hold_bars"] == 1 and q["true_bars"] == 3
    assert q["true_bars_matched_100ms"] == 2  # the 150 ms early bar does not count
    assert q["figure_fits_pattern"] == pytest.approx(
        2 / 3, abs=1e-3
    )  # F01 on P0 twice, F05 on P2 no
    assert q["figure_equals_reference"] == pytest.approx(1 / 3, abs=1e-3)
    assert sink.stats()["timeline_frame_label_mismatches"] == 0


def test_fmt_helpers():
    assert demo_progress.fmt_s(4.21) == "4.2 s" and demo_progress.fmt_s(83.2) == "1 min 23 s"
    assert demo_progress.fmt_bpm([120.2, 120.3]) == "120 BPM"
    assert demo_progress.fmt_bpm([124.0, 110.0]) == "124->110 BPM"


def _fake_sd(monkeypatch, **stream_kw):
    import types

    fake = types.ModuleType("sounddevice")
    fake.check_output_settings = lambda *a, **k: None
    fake.query_devices = lambda *a, **k: {"name": "fake", "default_samplerate": 22050.0}
    fake.OutputStream = lambda **kw: FakeOutputStream(**kw, **stream_kw)
    monkeypatch.setitem(sys.modules, "sounddevice", fake)
    FakeOutputStream.played = []


def test_playback_source_is_paced_by_the_device(monkeypatch, tmp_path):
    import soundfile as sf

    _fake_sd(monkeypatch, speed=4.0)
    sr = 22050
    y = (0.1 * np.sin(np.arange(sr * 2) * 0.05)).astype(np.float32)  # 2 s
    sf.write(str(tmp_path / "t.wav"), y, sr, subtype="FLOAT")
    from learn2dance.realtime.audio.sources import FileSource

    src = FileSource(tmp_path / "t.wav", sample_rate=sr, block_size=512, speed=1.0, play=True)
    src.start()
    t0 = time.monotonic()
    blocks = []
    while (b := src.read()) is not None:
        blocks.append(b)
    wall = time.monotonic() - t0
    rate = src.clock_rate()
    src.stop()
    assert [s for s, _ in blocks] == list(range(0, len(y), 512))
    got = np.concatenate([b for _, b in blocks])[: len(y)]
    np.testing.assert_allclose(got, y, atol=1e-6)  # the engine gets the track
    pre = src._pre  # the pre-roll silence, then the track
    played = np.concatenate(FakeOutputStream.played)[pre : pre + len(y)]
    np.testing.assert_allclose(played, y, atol=1e-6)  # the device plays the track
    # paced by the device (4x real time here): ~0.5 s, not as fast as possible
    assert 0.35 < wall < 1.5
    assert rate is None or 2.0 < rate < 6.0


def test_playback_source_stalled_device_raises_audio_error(monkeypatch, tmp_path):
    import soundfile as sf

    from learn2dance.realtime.errors import AudioError

    _fake_sd(monkeypatch, speed=4.0, stall_after_s=0.1)
    sr = 22050
    sf.write(str(tmp_path / "t.wav"), np.zeros(sr * 3, np.float32), sr)
    from learn2dance.realtime.audio.sources import FileSource

    src = FileSource(tmp_path / "t.wav", sample_rate=sr, block_size=512, speed=1.0, play=True)
    src.stall_timeout_s = 0.3
    src.start()
    with pytest.raises(AudioError, match="stalled"):
        while src.read() is not None:
            pass
    src.stop()


@pytest.mark.parametrize(
    "script", ["quickstart.sh", "train_your_corpus.sh", "live_soundcard.sh", "render_replay.sh"]
)
def test_demo_shell_scripts_parse_and_teach(script):
    path = DEMO / script
    assert subprocess.run(["bash", "-n", str(path)]).returncode == 0
    if script == "quickstart.sh":
        return  # --help goes through to `l2d demo --help` after the venv setup
    r = subprocess.run(["bash", str(path), "--help"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    assert "l2d " in r.stdout and len(r.stdout.splitlines()) >= 5


def test_osc_control_help_and_bad_value():
    r = subprocess.run(
        [sys.executable, str(DEMO / "osc_control.py"), "--help"], capture_output=True, text=True
    )
    assert r.returncode == 0 and "/l2d/figure" in r.stdout and "udpsend" in r.stdout
    r = subprocess.run(
        [sys.executable, str(DEMO / "osc_control.py"), "lag", "two"], capture_output=True
    )
    assert r.returncode == 2


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.osc
def test_osc_control_messages_reach_the_engine_control_server():
    """demo/osc_control.py -> the real ControlServer of `l2d live --control`."""
    from learn2dance.realtime.control.server import ControlServer

    got: list = []
    port = _free_udp_port()
    srv = ControlServer(lambda cmd, *a: got.append((cmd, a)) or True, "127.0.0.1", port)
    srv.start()
    try:
        for argv in (["figure", "F03"], ["mode", "likely"], ["lag", "2"], ["tempo", "120"],
                     ["pause"], ["resume"], ["stop"]):  # fmt: skip
            r = subprocess.run(
                [sys.executable, str(DEMO / "osc_control.py"), "--port", str(port), *argv],
                capture_output=True,
                text=True,
                timeout=30,
            )
            assert r.returncode == 0, r.stderr
        t_end = time.monotonic() + 5
        while len(got) < 7 and time.monotonic() < t_end:
            time.sleep(0.05)
    finally:
        srv.stop()
    assert got == [
        ("figure", ("F03",)),
        ("mode", ("likely",)),
        ("lag", (2,)),
        ("tempo", (120.0,)),
        ("pause", ()),
        ("resume", ()),
        ("stop", ()),
    ]
    assert srv.stats()["rejected"] == 0


def test_max_patch_is_valid_json_wired_to_udpsend():
    p = json.loads((DEMO / "l2d_control.maxpat").read_text())["patcher"]
    ids = {b["box"]["id"]: b["box"] for b in p["boxes"]}
    send = [i for i, b in ids.items() if b.get("text", "").startswith("udpsend 127.0.0.1 9010")]
    assert len(send) == 1
    msgs = {ln["patchline"]["source"][0] for ln in p["lines"]
            if ln["patchline"]["destination"][0] == send[0]}  # fmt: skip
    texts = {ids[m]["text"].split()[0] for m in msgs}
    from learn2dance.realtime.control.server import NAMESPACE

    assert texts <= set(NAMESPACE) and {"/l2d/figure", "/l2d/mode", "/l2d/pause"} <= texts


def test_vmc_doc_names_the_ports():
    text = (DEMO / "vmc_vseeface_unity.md").read_text()
    for s in ("39539", "VSeeFace", "EVMC4U", "Warudo", "--vmc"):
        assert s in text


# ----------------------------------------------------------------------------- slow


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "l2d-demo"
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "learn2dance.realtime.cli.main", "demo", "--out", str(out)]
    r = subprocess.run(
        [*cmd, "--headless", "--fast"], capture_output=True, text=True, env=env, timeout=600
    )
    return out, r, cmd, env


@pytest.mark.slow
@pytest.mark.gl
def test_demo_headless_fast_outputs(demo_run):
    from learn2dance.realtime.outputs.video import probe

    out, r, _, _ = demo_run
    assert r.returncode == 0, r.stderr[-3000:]
    # where everything went, and what to try next
    for s in ("demo.mp4", "timeline.txt", "stats.json", "Try next:", "l2d live"):
        assert s in r.stdout
    assert "1/4 corpus" in r.stderr and "4/4 live" in r.stderr
    track = json.loads((out / "demo_track.json").read_text())
    dur = track["duration_s"]
    assert 14.0 <= dur <= 30.0
    # the track is a new piece: its audio differs from every corpus piece's start
    import soundfile as sf

    y, _ = sf.read(str(out / "demo_track.wav"))
    for wav in (out / "corpus" / "pieces").glob("*/audio.wav"):
        z, _ = sf.read(str(wav), frames=len(y))
        n = min(len(y), len(z))
        assert np.abs(y[:n] - z[:n]).mean() > 1e-3
    # the video: picture + audio, as long as the track (-shortest), 30 fps
    v = probe(out / "demo.mp4")
    assert v["video"] and v["audio"]
    assert abs(v["seconds"] - dur) < 0.25
    assert abs(v["frames"] - dur * 30) <= 8
    # the timeline: one figure per tracked bar, lined up with the true bars
    tl = json.loads((out / "timeline.json").read_text())
    bars = tl["bars"]
    model_labels = json.loads((out / "model" / "model.json").read_text())["labels"]
    assert all(b["figure"] in model_labels for b in bars)
    starts = [b["start_s"] for b in bars]
    assert starts == sorted(starts) and all(b["end_s"] > b["start_s"] for b in bars)
    n_true = len(track["bars"]) - 1
    decoded = [b for b in bars if not b["hold"]]
    assert n_true - 3 <= len(decoded) <= n_true + 2
    matched = {b["true_bar"] for b in decoded if abs(b.get("true_start_error_ms", 1e9)) <= 100}
    assert len(matched) >= n_true - 3
    txt = (out / "timeline.txt").read_text().splitlines()
    assert len([ln for ln in txt if not ln.startswith("#")]) == len(bars)
    # the stats: the live engine's keys + the demo's
    st = json.loads((out / "stats.json").read_text())
    for k in ("audio_seconds", "realtime_factor", "block_ms", "bars", "figures", "pose_frames"):
        assert k in st
    assert st["demo"]["show"] == "headless" and "video" in st["demo"]["outputs"]
    assert st["pose_frames"] == pytest.approx(st["audio_seconds"] * 60, abs=5)
    assert st["sinks"]["timeline"]["timeline_frame_label_mismatches"] == 0
    assert st["sinks"]["osc"]["messages"] > 0 and st["sinks"]["vmc"]["messages"] > 0
    assert st["sinks"]["video"]["video_frames_written"] == v["frames"]
    assert st["decoder"]["lookahead"] == 0  # the live path, not an offline render


@pytest.mark.slow
@pytest.mark.gl
def test_demo_second_run_reuses_corpus_and_model(demo_run):
    out, r0, cmd, env = demo_run
    assert r0.returncode == 0
    r = subprocess.run(
        [*cmd, "--headless", "--fast", "--seconds", "8", "--no-osc", "--lookahead", "2"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "corpus unchanged: reused" in r.stderr and "model up to date" in r.stderr
    st = json.loads((out / "stats.json").read_text())
    assert st["demo"]["cached"] == {"corpus": True, "model": True}
    assert "osc" not in st["demo"]["outputs"]
    assert st["demo"]["track"]["duration_s"] < 14.0
    assert st["decoder"]["lookahead"] == 2


def _window_show(cmd: list, env: dict, out: Path):
    """Run the 8 s window show (no OSC) and return (completed process, stats.json)."""
    r = subprocess.run(
        [*cmd, "--window", "--fast", "--seconds", "8", "--no-osc"],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return r, json.loads((out / "stats.json").read_text())


@pytest.mark.slow
@pytest.mark.gl
def test_demo_window_real_time(demo_run):
    """With a display (Xvfb in CI): the window show, paced in real time (played to the
    output device when there is one: the PulseAudio null sink in CI)."""
    ok, why = demo_show.window_available()
    if not ok:
        pytest.skip(f"no window: {why}")
    out, r0, cmd, env = demo_run
    assert r0.returncode == 0
    r, st = _window_show(cmd, env, out)
    assert st["demo"]["show"] == "window"
    assert st["sinks"]["avatar"]["avatar_frames_shown"] > 0
    assert st["sinks"]["avatar"]["avatar_error"] is None
    # paced: not faster than the music (the device clock may run a little slow)
    assert st["demo"]["steps_seconds"]["live"] >= 0.95 * st["audio_seconds"]
    assert st["decoder"]["lookahead"] == 0
    tl = json.loads((out / "timeline.json").read_text())
    assert len([b for b in tl["bars"] if not b["hold"]]) >= 2


@pytest.mark.slow
@pytest.mark.gl
def test_demo_window_without_audio_device_still_dances(demo_run, tmp_path):
    """No PortAudio at all (a stand-in `sounddevice` that fails to import): the window
    show replays paced in real time, silent, and says so."""
    ok, why = demo_show.window_available()
    if not ok:
        pytest.skip(f"no window: {why}")
    out, r0, cmd, env = demo_run
    assert r0.returncode == 0
    fake = tmp_path / "nosd"
    fake.mkdir()
    (fake / "sounddevice.py").write_text('raise OSError("PortAudio library not found")\n')
    env2 = dict(env, PYTHONPATH=os.pathsep.join([str(fake), env.get("PYTHONPATH", "")]))
    r, st = _window_show(cmd, env2, out)
    assert "no audio output device" in r.stderr
    assert st["demo"]["show"] == "window"
    assert any("no audio output device" in n for n in st["demo"]["notes"])
    assert st["demo"]["steps_seconds"]["live"] >= 0.95 * st["audio_seconds"]
    assert st["sinks"]["avatar"]["avatar_frames_shown"] > 0
