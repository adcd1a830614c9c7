"""`l2d live` on stage: the outputs at network size from the command line (--vmc HOST
reaches 39539, --osc-rate / --vmc-rate), show files (--show / --print-show round trip,
errors naming the key and the file, the example in demo/) and the show log (-v / -q /
--log) of a run."""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from learn2dance.realtime.cli.main import build_parser, main

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("show_cli")
    corpus, model = d / "corpus", d / "model"
    assert main(["corpus", "demo", str(corpus), "--pieces", "2"]) == 0
    train = ["train", str(corpus), "-o", str(model), "--iter", "3", "--states", "3"]
    assert main(train + ["--mix", "1", "--k-max", "4"]) == 0
    audio = sorted((corpus / "pieces").glob("*/audio.wav"))[0]
    return model, audio, d


def _live(model, audio, *extra) -> list[str]:
    return ["live", str(model), "--input", str(audio), "--speed", "0", "--headless", *extra]


# ----------------------------------------------------------------------------- outputs


def test_vmc_default_port_is_the_vmc_port():
    from learn2dance.realtime.cli.live import VMC_DEFAULT_PORT
    from learn2dance.realtime.outputs.vmc import VMC_PORT

    assert VMC_DEFAULT_PORT == VMC_PORT == 39539


@pytest.mark.osc
def test_vmc_host_without_a_port_reaches_39539(tiny, tmp_path):
    model, audio, _ = tiny
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    try:
        rx.bind(("127.0.0.1", 39539))
    except OSError as e:
        rx.close()
        pytest.skip(f"port 39539 on 127.0.0.1 is in use here ({e})")
    got: list[bytes] = []
    stop = threading.Event()

    def recv():
        rx.settimeout(0.2)
        while not stop.is_set():
            try:
                got.append(rx.recv(65536))
            except TimeoutError:
                pass

    th = threading.Thread(target=recv, daemon=True)
    th.start()
    st_path = tmp_path / "s.json"
    try:
        rc = main(_live(model, audio, "-q", "--vmc", "127.0.0.1", "--stats", str(st_path)))
        time.sleep(0.5)
    finally:
        stop.set()
        th.join(2)
        rx.close()
    assert rc == 0
    st = json.loads(st_path.read_text())
    vmc = st["sinks"]["outputs"]["vmc"]
    assert got and len(got) == vmc["vmc_packets"]
    assert max(map(len, got)) <= 1400
    assert all(d.startswith(b"#bundle") for d in got)


def test_output_rates_are_independent_of_the_pose_rate(tiny, tmp_path):
    model, audio, _ = tiny
    st_path = tmp_path / "s.json"
    argv = _live(model, audio, "-q", "--osc", "127.0.0.1:9", "--osc-rate", "30")
    argv += ["--vmc", "127.0.0.1:9", "--vmc-rate", "20", "--stats", str(st_path)]
    assert main(argv) == 0
    st = json.loads(st_path.read_text())
    osc, vmc = st["sinks"]["outputs"]["osc"], st["sinks"]["outputs"]["vmc"]
    frames = st["pose_frames"]
    assert osc["osc_rate_hz"] == 30 and vmc["vmc_rate_hz"] == 20
    assert osc["osc_frames_sent"] == pytest.approx(frames / 2, abs=2)
    assert vmc["vmc_frames_sent"] == pytest.approx(frames / 3, abs=2)


def test_bad_output_destinations_name_the_option(tiny, capsys):
    model, audio, _ = tiny
    assert main(_live(model, audio, "--vmc", "127.0.0.1:notaport")) == 1
    assert "--vmc '127.0.0.1:notaport': port must be an integer" in capsys.readouterr().err


# ----------------------------------------------------------------------------- show files


def _resolved(argv: list[str]):
    from learn2dance.realtime.cli.show_file import resolve

    args = build_parser().parse_args(argv)
    return resolve(args, args.show_spec)


def _settings(ns) -> dict:
    skip = {"func", "show_spec", "command", "show", "print_show"}
    return {k: v for k, v in vars(ns).items() if k not in skip}


def test_print_show_then_show_gives_the_same_run(tiny, tmp_path, capsys):
    model, audio, _ = tiny
    argv = _live(model, audio, "--mode", "likely", "--seed", "3", "--fps", "50")
    argv += ["--osc", "127.0.0.1:9", "--vmc-rate", "25", "--beat-accent", "0.2", "-q"]
    assert main(argv + ["--print-show"]) == 0
    text = capsys.readouterr().out
    show = tmp_path / "show.toml"
    show.write_text(text)
    assert 'mode = "likely"' in text and "seed = 3" in text and "fps = 50.0" in text
    # the settings round-trip exactly ...
    assert _settings(_resolved(["live", "--show", str(show)])) == _settings(_resolved(argv))
    # ... and so does the run
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(argv + ["--stats", str(a)]) == 0
    assert main(["live", "--show", str(show), "--stats", str(b)]) == 0
    sa, sb = json.loads(a.read_text()), json.loads(b.read_text())
    assert sa["bar_log"] == sb["bar_log"] and sa["figures"] == sb["figures"]
    assert sa["pose_frames"] == sb["pose_frames"] and sa["decoder"] == sb["decoder"]


def test_command_line_overrides_the_show_file(tiny, tmp_path):
    model, audio, _ = tiny
    show = tmp_path / "s" / "show.toml"
    show.parent.mkdir()
    show.write_text(
        f'model = "{model}"\ninput = "{audio}"\nmode = "likely"\nosc = ["127.0.0.1:9000"]\n'
        'window = true\nrecord = "out.bvh"\n'
    )
    ns = _resolved(["live", "--show", str(show), "--mode", "best", "--osc", "1.2.3.4"])
    assert ns.mode == "best" and ns.osc == ["1.2.3.4"]  # a list option replaces the file's
    assert ns.model == str(model) and ns.window is True
    assert ns.record == str(show.parent / "out.bvh")  # relative to the show file
    assert _resolved(["live", "--show", str(show), "--headless"]).window is False
    assert _resolved(["live", "--show", str(show)]).lag == 0  # unset: the default


@pytest.mark.parametrize(
    "line,words",
    [
        ("tempo_prior = 3", ["unknown key 'tempo_prior'"]),
        ('lag = "two"', ["lag:", "expected an integer"]),
        ("lag = 1.5", ["lag:", "expected an integer"]),
        ('mode = "fastest"', ["mode:", "must be one of"]),
        ("fps = true", ["fps:", "expected a number"]),
        ("beat_accent = 1.5", ["beat_accent:", "[0, 1)"]),
        ("osc = [1, 2]", ["osc:", "list of strings"]),
        ("play = 1", ["play:", "true or false"]),
        ("mode = ", ["not a valid TOML show file"]),
    ],
)
def test_bad_show_files_name_the_key_and_the_file(tmp_path, capsys, line, words):
    show = tmp_path / "bad.toml"
    show.write_text(line + "\n")
    assert main(["live", "--show", str(show)]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert str(show) in err and "Traceback" not in err
    for w in words:
        assert w in err


def test_missing_model_and_missing_show_file(tmp_path, capsys):
    assert main(["live", "--input", "x.wav"]) == 1
    assert "give MODEL_DIR" in capsys.readouterr().err
    assert main(["live", "--show", str(tmp_path / "nope.toml")]) == 1
    assert "show file not found" in capsys.readouterr().err


def test_the_demo_show_file_is_valid():
    from learn2dance.realtime.cli.show_file import load_show

    path = REPO / "demo" / "show.toml"
    args = build_parser().parse_args(["live"])
    values = load_show(path, args.show_spec)
    assert {"model", "input", "osc", "vmc", "control"} <= set(values)


# ----------------------------------------------------------------------------- show log


def _with_silence(audio: Path, out: Path) -> Path:
    x, sr = sf.read(audio, dtype="float32")
    x = x[: 12 * sr]
    sf.write(out, np.concatenate([x, np.zeros(6 * sr, np.float32), x]), sr)
    return out


def test_show_log_of_a_run(tiny, tmp_path, capsys):
    from pythonosc.udp_client import SimpleUDPClient

    model, audio, _ = tiny
    log = tmp_path / "logs" / "show.log"
    port = 39873

    def sender():
        time.sleep(2.5)
        c = SimpleUDPClient("127.0.0.1", port)
        c.send_message("/l2d/mode", "likely")
        c.send_message("/l2d/figure", "NO_SUCH_FIGURE")  # rejected by the engine
        for _ in range(20):  # a burst: logged at most a few a second
            c.send_message("/l2d/seed", 1)
        time.sleep(1.0)
        c.send_message("/l2d/stop", [])

    th = threading.Thread(target=sender, daemon=True)
    th.start()
    argv = ["live", str(model), "--input", str(audio), "--speed", "1", "--headless"]
    argv += ["--control", f"127.0.0.1:{port}", "--osc", "127.0.0.1:9", "--log", str(log)]
    assert main(argv) == 0
    th.join(5)
    text = log.read_text()
    for words in (
        "INFO    learn2dance.live: model ",
        "audio: block 512 samples",
        "clock: audio",
        "output process: osc to 127.0.0.1:9",
        "OSC control on 127.0.0.1:39873",
        "control mode ('likely',): accepted",
        "control figure ('NO_SUCH_FIGURE',): rejected",
        "control messages not logged",
        "end of show:",
    ):
        assert words in text, words
    assert text.count("control seed") < 20  # rate-limited
    err = capsys.readouterr().err
    assert "[live] end of show:" in err  # INFO also on stderr by default


def test_show_log_says_when_beat_lock_is_lost_and_regained(tiny, tmp_path, capsys):
    model, audio, _ = tiny
    wav = _with_silence(audio, tmp_path / "gap.wav")
    log = tmp_path / "show.log"
    assert main(_live(model, wav, "-q", "--log", str(log))) == 0
    text = log.read_text()
    assert "WARNING learn2dance.engine: beat lock lost at" in text
    assert "beat lock regained" in text
    assert "beat lock lost 1, regained 1" in text
    # -q: only errors on stderr (the log file has everything)
    err = capsys.readouterr().err
    assert "end of show" not in err and "beat lock lost" not in err


def test_nothing_is_logged_from_the_audio_callback(caplog):
    """The sound-card callback only copies into the ring buffer: called as PortAudio
    calls it (with a status flag, and with a block it cannot take), it logs nothing."""
    import logging

    from learn2dance.realtime.audio.sources import SoundcardSource

    src = SoundcardSource("default", sample_rate=22050, block_size=512, channels=2)
    with caplog.at_level(logging.DEBUG):
        src._callback(np.ones((512, 2), np.float32), 512, None, 1)
        src._callback(np.ones((20000, 1), np.float32), 20000, None, 0)  # too big: fails
    assert src.status_flags == 1 and src.callback_errors == 1
    assert caplog.records == []


# ----------------------------------------------------------------------------- clocks


def test_clock_options_are_checked(tiny, capsys):
    model, audio, _ = tiny
    assert main(_live(model, audio, "--clock", "link")) == 1  # --speed 0: not real time
    assert "needs real-time input" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(_live(model, audio, "--clock", "link:5"))
    assert "midi:PORT" in capsys.readouterr().err
    argv = ["live", str(model), "--input", str(audio), "--speed", "1", "--clock", "midi"]
    from learn2dance.realtime.clock.midi import alsa_sequencer_present

    if not alsa_sequencer_present():
        assert main(argv) == 1
        assert "no ALSA sequencer" in capsys.readouterr().err
