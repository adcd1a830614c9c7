"""Video out: an .mp4 with the right number of frames and an audio stream, PNG frames,
`l2d render` on BVH and on `l2d synth` JSON, the threaded live sink, the BVH recorder."""

from __future__ import annotations

import json

import numpy as np
import pytest
import soundfile as sf

from learn2dance.realtime.engine.sinks import PoseFrame, ShowInfo
from learn2dance.realtime.errors import CorpusError, ParameterError
from learn2dance.realtime.motion.bvh import read_bvh, write_bvh
from tests.support.render import dance_pose, humanoid_skeleton

pytest.importorskip("moderngl")


def _motion(n: int, fps: float):
    skel = humanoid_skeleton()
    poses = [dance_pose(skel, i / fps) for i in range(n)]
    root = np.array([p[0] for p in poses])
    ang = np.array([p[1] for p in poses])
    return skel, root, ang


def _wav(path, seconds: float, sr: int = 22050):
    t = np.arange(int(seconds * sr)) / sr
    sf.write(path, 0.3 * np.sin(2 * np.pi * 440 * t), sr)
    return path


@pytest.mark.gl
def test_video_sink_frames_and_audio_stream(tmp_path):
    from learn2dance.realtime.cli.render import feed
    from learn2dance.realtime.outputs.video import VideoSink, probe

    skel, root, ang = _motion(60, 60.0)  # 1 s of poses at 60 Hz
    wav = _wav(tmp_path / "a.wav", 2.0)
    out = tmp_path / "v.mp4"
    sink = VideoSink(out, size=(160, 120), fps=30.0, audio=wav, threaded=False)
    data = {"skeleton": skel, "root_pos": root, "angles": ang, "fps": 60.0, "bars": []}
    feed(sink, data, meter=4, start_s=0.0, end_s=1.0)
    pr = probe(out)
    assert sink.frames_written == 30
    assert pr["frames"] == 30 and pr["video"] and pr["audio"]
    assert pr["seconds"] == pytest.approx(1.0, abs=0.1)


@pytest.mark.gl
def test_render_command_on_synth_json_and_frames_dir(tmp_path, capsys):
    from learn2dance.realtime.cli.main import main
    from learn2dance.realtime.outputs.video import probe

    skel, root, ang = _motion(45, 30.0)  # 1.5 s at 30 fps
    write_bvh(tmp_path / "out.bvh", skel, root, ang, 30.0)
    wav = _wav(tmp_path / "song.wav", 1.5)
    bars = [
        {"index": 0, "start_s": 0.0, "duration_s": 0.75, "label": "W-22-1", "first_frame": 0},
        {"index": 1, "start_s": 0.75, "duration_s": 0.75, "label": "W-18-1", "first_frame": 23},
    ]
    js = tmp_path / "out.json"
    js.write_text(json.dumps({"fps": 30.0, "bvh": "out.bvh", "audio": str(wav), "bars": bars}))
    mp4 = tmp_path / "out.mp4"
    assert (
        main(["render", str(js), "--size", "160x120", "--meter", "3", "-o", str(mp4), "--quiet"])
        == 0
    )
    pr = probe(mp4)
    assert pr["frames"] == 45 and pr["audio"]  # the JSON's audio is the default --audio
    frames = tmp_path / "frames"
    assert (
        main(
            [
                "render",
                str(js),
                "--size",
                "160x120",
                "--fps",
                "10",
                "--frames",
                str(frames),
                "--quiet",
            ]
        )
        == 0
    )
    assert len(list(frames.glob("frame_*.png"))) == 15
    # the HUD shows the label: the bottom-left differs between the two bars' frames
    from PIL import Image

    a = np.asarray(Image.open(frames / "frame_000002.png")).astype(int)
    b = np.asarray(Image.open(frames / "frame_000012.png")).astype(int)
    assert np.abs(a[-25:, :80] - b[-25:, :80]).sum() > 0
    assert "rendered 45 poses -> 15 frames" in capsys.readouterr().out


def test_render_command_errors(tmp_path):
    from learn2dance.realtime.cli.render import load_input, parse_size

    with pytest.raises(ParameterError):
        parse_size("1281x720")
    with pytest.raises(ParameterError):
        parse_size("big")
    with pytest.raises(CorpusError, match="not found"):
        load_input(tmp_path / "nope.bvh")
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"bars": [{"start_s": 0.0}]}))
    with pytest.raises(CorpusError, match=r"bars\[0\]\.duration_s"):
        load_input(bad)
    bad.write_text(json.dumps({"bars": []}))
    with pytest.raises(CorpusError, match="no BVH"):
        load_input(bad)


@pytest.mark.gl
def test_threaded_video_sink_never_blocks_and_counts_drops(tmp_path):
    import time

    from learn2dance.realtime.outputs.video import VideoSink, probe

    skel, root, ang = _motion(120, 60.0)
    # 640x360: rendering + encoding one frame takes several ms here, so a sink that
    # rendered inside on_frame could not meet the median below
    sink = VideoSink(tmp_path / "live.mp4", size=(640, 360), threaded=True, queue_size=4)
    sink.start(ShowInfo(skeleton=skel, fps=60.0, labels=[]))
    took = []
    for i in range(120):
        a = time.perf_counter()
        sink.on_frame(PoseFrame(index=i, t=i / 60.0, root_pos=root[i], angles=ang[i]))
        took.append(time.perf_counter() - a)
    sink.close()
    st = sink.stats()
    # a hand-over, not a render: (the max allows for the GIL held by the render thread)
    assert np.median(took) < 0.001 and max(took) < 0.2, (np.median(took), max(took))
    assert st["video_frames_in"] == 120
    # every video frame up to the last pose exists (held poses fill the drops)
    assert probe(tmp_path / "live.mp4")["frames"] == st["video_frames_written"]
    assert st["video_frames_written"] >= 120 - st["video_frames_dropped"]


def test_bvh_recorder_round_trip(tmp_path):
    from learn2dance.realtime.outputs.bvh_recorder import BvhRecorderSink

    skel, root, ang = _motion(50, 60.0)
    rec = BvhRecorderSink(tmp_path / "rec.bvh", max_frames=40)
    rec.start(ShowInfo(skeleton=skel, fps=60.0, labels=[]))
    for i in range(50):
        rec.on_frame(PoseFrame(index=i, t=i / 60.0, root_pos=root[i], angles=ang[i]))
    rec.close()
    mot = read_bvh(tmp_path / "rec.bvh")
    assert mot.n_frames == 40 and rec.stats()["bvh_dropped"] == 10
    assert mot.fps == pytest.approx(60.0)
    assert mot.skeleton.names == skel.names
    np.testing.assert_allclose(mot.angles, ang[:40], atol=1e-9)
    np.testing.assert_allclose(mot.root_pos, root[:40], atol=1e-9)
