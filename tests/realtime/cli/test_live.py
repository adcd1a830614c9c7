"""`l2d live` end to end on a tiny trained demo model: stats keys, OSC control in, and
`--lookahead` >= the piece reproducing `l2d synth` (same file, mode, seed)."""

from __future__ import annotations

import json
import threading
import time

import pytest

from learn2dance.realtime.choreography.online_decoder import DEFAULT_MODE
from learn2dance.realtime.cli.main import main

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("live_cli")
    corpus, model = d / "corpus", d / "model"
    assert main(["corpus", "demo", str(corpus), "--pieces", "2"]) == 0
    assert (
        main(
            [
                "train",
                str(corpus),
                "-o",
                str(model),
                "--iter",
                "3",
                "--states",
                "3",
                "--mix",
                "1",
                "--k-max",
                "4",
            ]
        )
        == 0
    )
    audio = sorted((corpus / "pieces").glob("*/audio.wav"))[0]
    return model, audio, d


@pytest.mark.parametrize("mode,seed", [("exchangeable", 7), ("likely", 2)])
def test_lookahead_equals_l2d_synth(tiny, mode, seed):
    model, audio, d = tiny
    out = d / f"synth_{mode}"
    assert (
        main(["synth", str(model), str(audio), "--mode", mode, "--seed", str(seed), "-o", str(out)])
        == 0
    )
    syn = json.loads(out.with_suffix(".json").read_text())
    ref = [b["label"] for b in syn["bars"]]
    st_path = d / f"live_{mode}.json"
    assert (
        main(
            [
                "live",
                str(model),
                "--input",
                str(audio),
                "--speed",
                "0",
                "--headless",
                "--quiet",
                "--mode",
                mode,
                "--seed",
                str(seed),
                "--lookahead",
                "100000",
                "--stats",
                str(st_path),
            ]
        )
        == 0
    )
    st = json.loads(st_path.read_text())
    assert [f["label"] for f in st["figures"]] == ref


def test_live_stats_and_control(tiny):
    from pythonosc.udp_client import SimpleUDPClient

    model, audio, d = tiny
    st_path = d / "live.json"
    port = 39871
    stop = threading.Event()

    def sender():
        time.sleep(2.5)  # model load + first blocks (speed 1: paced)
        c = SimpleUDPClient("127.0.0.1", port)
        c.send_message("/l2d/mode", "likely")
        c.send_message("/l2d/lag", "x")  # wrong type: rejected
        c.send_message("/l2d/nonsense", 1)  # unknown: rejected
        time.sleep(1.0)
        c.send_message("/l2d/stop", [])
        stop.set()

    th = threading.Thread(target=sender, daemon=True)
    th.start()
    rc = main(
        [
            "live",
            str(model),
            "--input",
            str(audio),
            "--speed",
            "1",
            "--headless",
            "--quiet",
            "--control",
            f"127.0.0.1:{port}",
            "--lag",
            "1",
            "--stats",
            str(st_path),
        ]
    )
    th.join(5)
    assert rc == 0 and stop.is_set()
    st = json.loads(st_path.read_text())
    for k in (
        "audio_seconds",
        "wall_seconds",
        "realtime_factor",
        "blocks",
        "block_ms",
        "beats",
        "bars",
        "figures",
        "pose_frames",
        "osc_messages",
        "dropped_blocks",
        "control_messages",
    ):
        assert k in st, k
    assert set(st["block_ms"]) >= {"p50", "p99", "max"}
    assert st["control_messages"]["accepted"] >= 2  # mode + stop
    assert st["control_messages"]["rejected"] == 2
    assert st["decoder"]["mode"] == "likely"
    assert 2.0 < st["audio_seconds"] < 10.0  # stopped early, paced in real time
    assert 0.8 < st["realtime_factor"] < 1.5
    assert st["pose_frames"] >= int(st["audio_seconds"] * 60) - 10


def test_bad_input_is_a_clear_error(tiny, capsys):
    model, _, d = tiny
    assert main(["live", str(model), "--input", str(d / "missing.wav"), "--speed", "0"]) == 1
    assert "not found" in capsys.readouterr().err
    assert main(["live", str(d / "nomodel"), "--input", "default"]) == 1


def test_beat_activation_option(tiny, capsys):
    model, audio, d = tiny
    base = ["live", str(model), "--input", str(audio), "--speed", "0", "--headless"]
    bad = d / "no_weights.npz"
    assert main(base + ["--beat-activation", str(bad)]) == 1
    assert "no_weights.npz" in capsys.readouterr().err
    for act in ("flux", "learned", "hybrid"):
        out = d / f"stats_{act}.json"
        assert main(base + ["--beat-activation", act, "--stats", str(out)]) == 0
        st = json.loads(out.read_text())
        assert st["bars"] > 0 and st["pose_frames"] > 0


@pytest.mark.gl
def test_headless_record_muxes_the_input_audio(tiny):
    import numpy as np
    import soundfile as sf

    from learn2dance.realtime.outputs.video import probe

    model, audio, d = tiny
    y, sr = sf.read(str(audio), dtype="float32")
    clip = d / "clip.wav"
    sf.write(str(clip), y[: int(3 * sr)], sr)
    out = d / "rec.mp4"
    args = ["live", str(model), "--input", str(clip), "--speed", "0", "--headless"]
    assert main(args + ["--quiet", "--fps", "15", "--record", str(out)]) == 0
    p = probe(out)
    assert p["video"] and p["audio"]
    assert abs(p["frames"] - 15 * 3) <= 3 and np.isfinite(p["seconds"])


def test_new_device_options_are_checked(tiny, capsys):
    model, audio, d = tiny
    base = ["live", str(model), "--quiet"]
    # --play only with a file at --speed 1; --samplerate / --channels are validated
    assert main(base + ["--input", str(audio), "--speed", "0", "--play"]) != 0
    assert "--play needs --speed 1" in capsys.readouterr().err
    assert main(base + ["--input", "default", "--samplerate", "100"]) != 0
    assert "--samplerate" in capsys.readouterr().err
    assert main(base + ["--input", "default", "--channels", "0"]) != 0
    assert "--channels" in capsys.readouterr().err


def test_multi_meter_model_tracks_the_music_meter(tiny):
    """The tiny demo model was trained on a 3/4 and a 4/4 piece: `l2d synth` and
    `l2d live` estimate the music's meter among the model's meters (before: fixed to the
    model's most common one) and dance each bar with units of that meter."""
    import numpy as np
    import soundfile as sf

    from learn2dance.realtime.beats.synthetic import synth_track

    model, _, d = tiny
    meta = json.loads((model / "model.json").read_text())
    assert sorted(meta["meters"]) == [3, 4]
    um = meta["unit_meters"]
    for meter in (3, 4):
        tr = synth_track(22050, meter=meter, bpm=100, bars=12, seed=5)
        wav = d / f"click{meter}.wav"
        sf.write(wav, tr.y, 22050)
        out = d / f"mm{meter}"
        assert main(["synth", str(model), str(wav), "-o", str(out)]) == 0
        syn = json.loads(out.with_suffix(".json").read_text())
        assert syn["meter"] == meter
        durs = [b["duration_s"] for b in syn["bars"]]
        assert abs(float(np.median(durs)) - meter * 0.6) < 0.1, durs
        labels = [b["label"] for b in syn["bars"]]
        assert all(meter in um[lab] for lab in labels), labels
        st_path = d / f"mm_live{meter}.json"
        args = ["live", str(model), "--input", str(wav), "--speed", "0", "--headless"]
        assert main(args + ["--quiet", "--stats", str(st_path)]) == 0
        live = [f["label"] for f in json.loads(st_path.read_text())["figures"]]
        right = [meter in um[lab] for lab in live[2:]]  # after the meter is settled
        assert len(right) >= 6 and all(right), live


def test_delay_bars_broadcast_mode(tiny, capsys):
    """--delay-bars L: the stats report the delay; every frame the recorder gets is a
    committed figure; --delay-bars with --lookahead is refused."""
    model, audio, d = tiny
    out = d / "stats_delay.json"
    base = ["live", str(model), "--input", str(audio), "--speed", "0", "--headless"]
    assert main(base + ["--delay-bars", "2", "--stats", str(out)]) == 0
    st = json.loads(out.read_text())
    b = st["broadcast"]
    assert b["delay_bars"] == 2 and b["delay_s"] > 2 * st["pose_delay_ms"] / 1e3
    assert st["bars"] > 0 and all(f["label"] != "<pending>" for f in st["figures"])
    assert "broadcast mode" in capsys.readouterr().err
    assert main(base + ["--delay-bars", "1", "--lookahead", "2"]) == 1
    assert "cannot be combined" in capsys.readouterr().err


def test_live_controlled_as_touchosc_and_touchdesigner_send(tiny):
    """`l2d live` steered over real UDP with messages shaped as TouchOSC (fader floats,
    buttons 1.0 / 0.0) and TouchDesigner (a bundle per cook) send them, /l2d/lag 5 mid-show
    (issue 23: it ended the show), /l2d/status answered, `/l2d/stop 1.0` ends the show;
    every datagram counted once (accepted + rejected = datagrams)."""
    import socket
    import struct

    from pythonosc.osc_message import OscMessage
    from pythonosc.osc_message_builder import OscMessageBuilder
    from pythonosc.udp_client import SimpleUDPClient

    model, audio, d = tiny
    st_path = d / "live_touch.json"
    port = 39873
    replies: list = []

    def m(addr, *args):
        b = OscMessageBuilder(address=addr)
        for a in args:
            b.add_arg(a)
        return b.build().dgram

    def sender():
        time.sleep(2.5)
        ask = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        ask.bind(("127.0.0.1", 0))
        ask.settimeout(2.0)
        c = SimpleUDPClient("127.0.0.1", port)
        c.send_message("/l2d/lag", 5.0)  # a TouchOSC fader
        c.send_message("/l2d/pause", 1.0)  # a button: press ...
        c.send_message("/l2d/pause", 0.0)  # ... release (ignored)
        c.send_message("/l2d/resume", 1.0)
        c.send_message("/l2d/{mode,figure}", "x")  # a pattern: rejected whole
        el = [m("/l2d/tempo", 120.0), m("/l2d/accent", 0.3)]  # TouchDesigner bundle
        head = b"#bundle\x00" + b"\x00" * 7 + b"\x01"
        ask.sendto(head + b"".join(struct.pack(">i", len(e)) + e for e in el), ("127.0.0.1", port))
        ask.sendto(head + struct.pack(">i", -4) + m("/l2d/stop"), ("127.0.0.1", port))  # bomb
        ask.sendto(m("/l2d/status", 1.0), ("127.0.0.1", port))
        try:
            replies.append(OscMessage(ask.recvfrom(4096)[0]))
        except OSError:
            pass
        time.sleep(1.5)
        c.send_message("/l2d/stop", 1.0)
        ask.close()

    th = threading.Thread(target=sender, daemon=True)
    th.start()
    args = ["live", str(model), "--input", str(audio), "--speed", "1", "--headless", "--quiet"]
    rc = main(args + ["--control", f"127.0.0.1:{port}", "--stats", str(st_path)])
    th.join(5)
    assert rc == 0
    st = json.loads(st_path.read_text())
    cs = st["control_server"]
    assert cs["datagrams"] == 9 and cs["accepted"] + cs["rejected"] == cs["datagrams"]
    assert cs["rejected"] == 2 and cs["malformed"] == 1 and cs["messages"]["ignored"] == 1
    assert st["audio_seconds"] < 12.0  # /l2d/stop 1.0 ended it
    assert replies and replies[0].address == "/l2d/status"
    mode, clock, tempo, bar, figure, nxt = replies[0].params
    assert mode == DEFAULT_MODE and isinstance(tempo, float) and isinstance(bar, int)
    # the lag grows one decoded bar at a time; the show went on
    assert st["decoder"]["lag_target"] == 5 and 0 <= st["decoder"]["lag"] <= 5


def test_synth_refuses_input_without_music(tiny, tmp_path, capsys):
    """Issue 23: `l2d synth` on 10 s of DC wrote five bars of dance."""
    import numpy as np
    import soundfile as sf

    model, _, _ = tiny
    dc = tmp_path / "dc.wav"
    sf.write(dc, np.full(220500, 0.25, np.float32), 22050)
    assert main(["synth", str(model), str(dc), "-o", str(tmp_path / "s")]) == 1
    err = capsys.readouterr().err
    assert "dc.wav" in err and "no music" in err and "Traceback" not in err
    assert not (tmp_path / "s.bvh").exists()
