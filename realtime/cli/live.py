"""``l2d live``: run the live engine on a sound card or a file (see ``docs/live.md``)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

from learn2dance.realtime.choreography.online_decoder import DEFAULT_MODE
from learn2dance.realtime.cli.args import add_command, finite_float, int_range, seed_type
from learn2dance.realtime.cli.clock_setup import (
    add_clock_options,
    check_clock_args,
    clock_text,
    open_clock,
)
from learn2dance.realtime.cli.show_file import defer_defaults, resolve, show_text
from learn2dance.realtime.cli.show_log import add_log_options, start_logging
from learn2dance.realtime.cli.show_setup import (
    BVH_SUFFIXES,
    build_sinks,
    json_default,
    recording_lost_message,
    watch_recordings,
)
from learn2dance.realtime.errors import L2DError, ParameterError
from learn2dance.realtime.paths import check_output_path

log = logging.getLogger("learn2dance.live")


def beat_accent_type(s: str) -> float:
    """argparse ``type`` of ``--beat-accent``: a finite number with ``0 <= A < 1`` (the
    range :func:`~.figure_models.check_beat_accent` accepts: the warp must stay monotone)."""
    from learn2dance.realtime.motion.figure_models import check_beat_accent

    v = finite_float(0.0, 1.0, max_open=True)(s)
    try:
        return check_beat_accent(v)
    except ParameterError as e:  # pragma: no cover - same range as above
        raise argparse.ArgumentTypeError(str(e)) from None


def add_beat_accent_option(p: argparse.ArgumentParser) -> None:
    """``--beat-accent A`` (shared by ``l2d live`` and ``l2d synth``)."""
    from learn2dance.realtime.motion.figure_models import DEFAULT_BEAT_ACCENT

    p.add_argument(
        "--beat-accent",
        type=beat_accent_type,
        default=DEFAULT_BEAT_ACCENT,
        metavar="A",
        help="time-warp the generated motion within each beat so that it slows to (1 - A)x its "
        "speed on the beat and runs (1 + A)x mid-beat: its speed minima (kinematic beats) "
        "land on the music beats. 0 = the paper's plain generation; 0 <= A < 1 "
        f"(default: {DEFAULT_BEAT_ACCENT:g})",
    )


#: the VMC protocol's default port (``outputs.vmc.VMC_PORT``; not imported at registration)
VMC_DEFAULT_PORT = 39539

HELP = "dance live to a sound card or a file: beats -> figures -> poses -> avatar / OSC / VMC"

DESCRIPTION = """\
Run the live engine: audio blocks from a sound card (or a file replayed in real time
or as fast as possible) go to the causal beat/bar tracker; at each bar end the bar's
CSCC features are scored by the musical measure models, the online decoder commits the
next bar's figure (never a forbidden transition), and the figure models stream poses at
--fps, phase-locked to the tracked bars, to the sinks (avatar window, OSC, VMC, BVH/video
recorder). Control it over OSC with --control (namespace: docs/live.md). The tracker
follows the model's meter; a model trained in several meters estimates the music's meter
among them and dances each bar with that meter's figures (/l2d/meter N fixes it).

Examples:
  l2d live model --input default --window                 # sound card, avatar window
  l2d live model --input song.ogg --speed 1 --play --osc 127.0.0.1:9000
  l2d live model --input song.ogg --speed 0 --headless --stats run.json
  l2d live model --input song.ogg --speed 0 --lookahead 10000 --stats s.json  # = l2d synth
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "live",
        help=HELP,
        description=DESCRIPTION,
    )
    p.add_argument(
        "model",
        metavar="MODEL_DIR",
        nargs="?",
        help="a model directory from `l2d train` (or `model` in the --show file)",
    )
    _add_input_options(p)
    _add_decoder_options(p)
    add_clock_options(p)
    _add_output_options(p)
    _add_engine_options(p)
    add_log_options(p)
    add_show_options(p)
    p.set_defaults(func=run, show_spec=defer_defaults(p))


def add_show_options(p: argparse.ArgumentParser) -> None:
    """``--show FILE`` and ``--print-show`` (:mod:`.show_file`)."""
    p.add_argument(
        "--show",
        metavar="SHOW.toml",
        default=None,
        help="read the show's settings from this TOML file (every option of this command, "
        "the model and the input included; see docs/show-files.md); options given here "
        "override the file's",
    )
    p.add_argument(
        "--print-show",
        action="store_true",
        help="print the effective show file of this command line (and --show) and exit",
    )


def _add_input_options(p: argparse.ArgumentParser) -> None:
    """``--input``, ``--speed``, ``--play``, ``--device-out``, ``--samplerate``,
    ``--channels``."""
    p.add_argument(
        "--input",
        default="default",
        metavar="default|DEVICE|FILE",
        help="'default' sound card, a device index or (part of) its name (see "
        "`python -m sounddevice`), or an audio file (wav/flac/ogg/mp3) to replay "
        "(default: default)",
    )
    p.add_argument(
        "--speed",
        type=finite_float(min=0.0),
        default=1.0,
        help="file replay pace: 1 = real time, 0 = as fast as possible (file input only) "
        "(default: 1)",
    )
    p.add_argument(
        "--play",
        action="store_true",
        help="with a file at --speed 1, also play it to the output device (--device-out); "
        "the replay is then paced by that device's clock",
    )
    p.add_argument(
        "--device-out",
        default=None,
        metavar="DEVICE",
        help="output device for --play: an index or (part of) its name (default: the "
        "system default output)",
    )
    p.add_argument(
        "--pass-through",
        nargs="?",
        const="input",
        default=None,
        metavar="DEVICE",
        help="broadcast mode with a sound-card input (needs --delay-bars >= 1): also play "
        "the input to DEVICE (an index or (part of) its name; 'input' or none: the input "
        "device), delayed as the poses are, through one full-duplex stream (default: off)",
    )
    p.add_argument(
        "--samplerate",
        type=int,
        default=None,
        metavar="HZ",
        help="sound-card input: the rate to open the device at, in Hz (e.g. 48000); the "
        "audio is resampled to the model's rate (default: the model's rate, usually 22050)",
    )
    p.add_argument(
        "--channels",
        type=int,
        default=1,
        metavar="N",
        help="sound-card input: channels to open (mixed to mono) (default: 1)",
    )


def _add_decoder_options(p: argparse.ArgumentParser) -> None:
    """``--mode``, ``--lag``, ``--no-model-tempo``, ``--beat-activation``, ``--lookahead``,
    ``--seed``: how beats are tracked and figures decided."""
    p.add_argument(
        "--mode",
        default=DEFAULT_MODE,
        choices=["best", "likely", "exchangeable"],
        help="decoder: single best path, likely path (top-2 random predecessor) or "
        f"exchangeable path (paper Sec. III-B) (default: {DEFAULT_MODE})",
    )
    p.add_argument(
        "--lag",
        type=int_range(0, 64),
        default=0,
        metavar="L",
        help="bars of delay of the smoothed label stream, 0..64 (logged in --stats "
        "'smoothed'; the avatar always dances the committed figures) (default: 0)",
    )
    p.add_argument(
        "--delay-bars",
        type=int,
        default=0,
        metavar="L",
        help="broadcast mode, for shows where the audience hears the music through this "
        "system (--play) or a stream behind it: decode with fixed lag L (each figure is "
        "chosen having heard its bar and L-1 more) and delay the audio of --play or "
        "--pass-through and every "
        "pose output (window, OSC, VMC, recording) by the same time, L bars at the model's "
        "tempo x 1.5 plus the pose delay (in --stats 'broadcast'); OSC/VMC frames carry the "
        "delayed audio's time (default: 0 = off)",
    )
    p.add_argument(
        "--no-model-tempo",
        dest="model_tempo",
        action="store_false",
        help="do not centre the beat tracker's tempo prior on the tempo the model was "
        "trained at (default: on when the model records it, `l2d train` does; e.g. a waltz "
        "model makes the tracker prefer ~87 BPM over the double tempo); off = the "
        "tracker's generic prior (110 BPM, 0.8 octave)",
    )
    p.add_argument(
        "--beat-activation",
        default=None,
        metavar="hybrid|network|learned|flux|NPZ",
        help="the live beat tracker: hybrid (the classic tracker's beats with the beat "
        "network's downbeat evidence), network (the network + bar-pointer tracker), or the "
        "classic tracker with the activation learned (a small MLP on the band flux), flux "
        "(the hand-made broadband flux) or a weights .npz from python -m "
        "learn2dance.offline.training.beat_activation (default: "
        "realtime/beats/factory.py DEFAULT_ACTIVATION)",
    )
    p.add_argument(
        "--lookahead",
        type=int,
        default=0,
        metavar="N",
        help="file replay only: analyse the file ahead (as `l2d synth` does) and commit "
        "bar t with the evidence of bars < t+N; N >= number of bars reproduces `l2d synth` "
        "(default: 0 = live behaviour)",
    )
    p.add_argument(
        "--seed",
        type=seed_type,
        default=0,
        help="seed of the decoder randomisation and the pose generator (default: 0)",
    )


#: the control values' ranges (checked: learn2dance.realtime.control.namespace.LIMITS)
CONTROL_RANGES = (
    "Ranges: /l2d/mode best, likely or exchangeable, /l2d/lag 0..64 bars, /l2d/seed "
    "0..4294967295, /l2d/meter 2, 3 or 4, "
    "/l2d/tempo 20..400 BPM, /l2d/accent 0 <= A < 1, /l2d/figure a model label (<= 64 "
    "chars); triggers (/l2d/pause, /l2d/resume, /l2d/stop, /l2d/skeleton/get, /l2d/status) "
    "act on no argument or a number >= 0.5 (docs/control.md)"
)


def _add_output_options(p: argparse.ArgumentParser) -> None:
    """``--control`` (OSC in), ``--osc``, ``--vmc``, ``--window`` / ``--headless``,
    ``--record``, ``--stats``."""
    p.add_argument(
        "--control",
        metavar="HOST:PORT",
        help="listen for OSC control (/l2d/mode, /l2d/figure ...) on this UDP address; "
        "HOST defaults to 127.0.0.1 (e.g. --control 9010; --control 0.0.0.0:9010 listens on "
        "every interface). " + CONTROL_RANGES,
    )
    p.add_argument(
        "--control-allow",
        metavar="IP[,IP...]",
        help="accept OSC control only from these sender addresses (default: any sender "
        "that can reach the --control address)",
    )
    p.add_argument(
        "--osc",
        metavar="HOST[:PORT]",
        action="append",
        default=[],
        help="stream poses in the /l2d/* OSC namespace to this receiver (default port 9000; "
        "a bare number is a port on 127.0.0.1) (repeatable)",
    )
    p.add_argument(
        "--osc-rate",
        type=finite_float(0.0, min_open=True),
        default=None,
        metavar="HZ",
        help="OSC pose bundles per second of audio, independent of --fps (at most --fps: "
        "every pose frame) (default: every pose frame)",
    )
    p.add_argument(
        "--vmc",
        metavar="HOST[:PORT]",
        action="append",
        default=[],
        help="stream poses as VMC to a marionette (VSeeFace, Warudo, EVMC4U ...; default "
        f"port {VMC_DEFAULT_PORT}) (repeatable)",
    )
    p.add_argument(
        "--vmc-rate",
        type=finite_float(0.0, min_open=True),
        default=None,
        metavar="HZ",
        help="VMC frames per second of audio, independent of --fps (at most --fps: every "
        "pose frame) (default: every pose frame)",
    )
    p.add_argument(
        "--vmc-beat-blend",
        default=None,
        metavar="NAME",
        help="also send /VMC/Ext/Blend/Val NAME: 1 on every beat, falling to 0 in 0.2 s "
        "(a blend shape or VRM expression of the avatar, e.g. 'A' or a custom 'Beat') "
        "(default: off)",
    )
    p.add_argument(
        "--outputs-inline",
        action="store_true",
        help="run the OSC, VMC and BVH outputs in the engine's thread instead of their own "
        "process (default: a child process, so their encoding and sends stay off the audio "
        "block path)",
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument("--window", action="store_true", help="show the avatar in a window")
    g.add_argument(
        "--headless", action="store_true", help="no window (default when --window is not given)"
    )
    p.add_argument(
        "--record",
        metavar="OUT",
        help="record the show: OUT.bvh / OUT.bvh.gz (motion) or OUT.mp4 / .m4v / .mov / "
        ".mkv (what the window shows; headless rendering without --window); checked before "
        "the show, and a recording that cannot be written makes the command exit 1",
    )
    p.add_argument("--stats", metavar="OUT.json", help="write run statistics as JSON")


def _add_engine_options(p: argparse.ArgumentParser) -> None:
    """``--fps``, ``--beat-accent``, ``--block``, ``--pose-thread``, ``--quiet``."""
    p.add_argument(
        "--fps", type=float, default=60.0, help="pose frames per second of audio (default: 60)"
    )
    add_beat_accent_option(p)
    p.add_argument(
        "--no-ground",
        dest="ground",
        action="store_false",
        help="leave root height and feet as generated (default: grounded, planted feet locked)",
    )
    from learn2dance.realtime.outputs.avatar_choice import add_avatar_option

    add_avatar_option(p)
    p.add_argument(
        "--block",
        type=int,
        default=512,
        help="audio block size in samples at the model's rate (engine step; also the "
        "sound card's block at --samplerate) (default: 512 = 23 ms at 22050 Hz)",
    )
    p.add_argument(
        "--pose-thread",
        action="store_true",
        help="run the pose generator and the outputs in their own thread (frames are "
        "identical; helps when a bar's pose generation is slow, costs ~50%% more CPU "
        "in thread hand-offs). Default: inline, with a new bar's pose generation run in "
        "the block after its bar decision",
    )
    p.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        help="only errors on stderr: no start-up, progress, warning or summary lines (the "
        "--log file still gets them)",
    )


def check_outputs(args: argparse.Namespace) -> None:
    """``--stats`` and ``--record`` can be written (and --record has a known type): checked
    before the model is loaded, not found out at the end of the show."""
    from learn2dance.realtime.outputs.video import VIDEO_SUFFIXES

    if args.stats:
        check_output_path(args.stats, kind="file", option="--stats")
    if args.record:
        check_output_path(
            args.record, kind="file", option="--record", suffixes=BVH_SUFFIXES + VIDEO_SUFFIXES
        )


def _progress(every_s: float = 5.0):
    """The engine's per-block callback: a window's quit key stops the show; a progress
    line every ``every_s`` seconds of audio (INFO)."""
    state = {"next": every_s}

    def cb(eng: Any) -> None:
        for s in eng.sinks:
            if getattr(s, "quit_requested", False):
                eng.submit("stop")
        if eng.st.audio_samples < state["next"] * eng.sr:
            return None
        now = eng.status()
        state["next"] = now.time_s + every_s
        log.info(
            "t=%7.1f s  beats=%5d  bars=%4d  tempo=%5.1f (%s)  figure=%s",
            now.time_s,
            now.beats,
            now.bars,
            now.tempo_bpm,
            now.clock,
            now.figure or "-",
        )
        return None

    return cb


def run(args: argparse.Namespace) -> int:
    args = resolve(args, args.show_spec)
    if args.print_show:
        sys.stdout.write(show_text(args, args.show_spec))
        return 0
    if not args.model:
        raise ParameterError("give MODEL_DIR (or `model = ...` in a --show file)")
    check_args(args)
    show_log = start_logging(args)
    try:
        return _run_show(args)
    finally:
        show_log.close()


def _run_show(args: argparse.Namespace) -> int:
    """The show of the resolved settings ``args`` (with its log started)."""
    from learn2dance.realtime.choreography.model import DanceModel
    from learn2dance.realtime.engine.engine import Engine
    from learn2dance.realtime.outputs.avatar_choice import set_avatar

    set_avatar(getattr(args, "avatar", "default"))
    model = DanceModel.load(args.model)
    cfg = engine_config(args)
    src, audio_file = open_source(args, model)
    warn_no_music(src)
    sinks = build_sinks(
        osc=args.osc,
        vmc=args.vmc,
        window=args.window,
        record=args.record,
        audio_file=audio_file,
        paced=args.speed > 0,
        osc_rate=args.osc_rate,
        vmc_rate=args.vmc_rate,
        vmc_beat_blend=args.vmc_beat_blend,
        output_process=not args.outputs_inline,
    )
    close_failures = watch_recordings(sinks)  # the sinks that write --record
    clock = open_clock(args, model)
    eng = Engine(model, sinks, cfg, block_size=args.block, clock=clock)
    if cfg.delay_bars and hasattr(src, "set_lead"):
        src.set_lead(eng.delay_s)  # --play / --pass-through: the sound is delayed as the poses
    ctl = start_control(args, eng)
    log_start(args, model, cfg, src, sinks)
    log.info("clock: %s", clock_text(args, clock, model))
    t0 = time.perf_counter()
    st = run_engine(eng, src, args, ctl)
    st["wall_seconds_total"] = time.perf_counter() - t0
    if ctl is not None:
        cs = ctl.stats()
        st["control_messages"]["rejected"] += cs["rejected"]
        st["control_server"] = cs
    st["input"] = src.name
    st["model"] = str(args.model)
    if args.stats:
        write_stats(Path(args.stats), st)
    log_summary(st)
    if close_failures:
        raise L2DError(recording_lost_message(args.record, close_failures))
    return 0


def warn_no_music(src: Any) -> None:
    """A file input that holds silence, DC or noise: say so (the avatar will dance its
    hold figure: no beats to follow)."""
    if getattr(src, "samples", None) is None:
        return
    from learn2dance.realtime.audio.content import describe_content

    what = describe_content(src.samples, src.sample_rate)
    if what is not None:
        log.warning(
            "input %s holds %s: no music to dance to; the avatar holds its hold figure "
            "until beats are heard",
            src.name,
            what,
        )


def check_args(args: argparse.Namespace) -> None:
    """What can be checked before the model loads: --speed / --play, the outputs
    (:func:`check_outputs`) and an --input that is a directory."""
    if not 0 <= args.speed < float("inf"):  # argparse refuses these too; nan fails here
        raise ParameterError(f"--speed must be a finite number >= 0, got {args.speed}")
    if args.play and args.speed != 1:
        raise ParameterError(f"--play needs --speed 1 (real time), got --speed {args.speed:g}")
    if getattr(args, "pass_through", None) is not None and args.delay_bars < 1:
        raise ParameterError(
            "--pass-through needs broadcast mode (--delay-bars 1 or more): without a delay "
            "the input is heard directly"
        )
    check_outputs(args)
    check_clock_args(args)
    inp = str(args.input)
    if inp != "default" and not inp.isdigit() and Path(inp).is_dir():  # before the model loads
        raise ParameterError(f"--input {inp}: is a directory, not an audio file")


def engine_config(args: argparse.Namespace) -> Any:
    """The :class:`~.engine.EngineConfig` of the command line."""
    from learn2dance.realtime.beats.factory import DEFAULT_ACTIVATION
    from learn2dance.realtime.engine.engine import EngineConfig

    return EngineConfig(
        mode=args.mode,
        lag=args.lag,
        lookahead=args.lookahead,
        delay_bars=args.delay_bars,
        seed=args.seed,
        fps=args.fps,
        pose_thread=args.pose_thread,
        model_tempo=args.model_tempo,
        beat_accent=args.beat_accent,
        beat_activation=args.beat_activation or DEFAULT_ACTIVATION,
        ground=getattr(args, "ground", True),
    )


#: file endings that make a missing --input "audio file not found" (not a device name)
AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3", ".aiff", ".opus")


def open_source(args: argparse.Namespace, model: Any) -> tuple[Any, str | None]:
    """The audio source of --input: (source, the audio file's path or None for a sound
    card)."""
    from learn2dance.realtime.audio.sources import FileSource

    inp = str(args.input)
    p = Path(inp)
    if p.is_file():
        if args.pass_through is not None:
            raise ParameterError(
                "--pass-through needs a sound-card --input (a file is played with --play)"
            )
        src = FileSource(
            p,
            sample_rate=model.sample_rate,
            block_size=args.block,
            speed=args.speed,
            play=args.play,
            output_device=_device(args.device_out),
        )
        return src, str(p)
    if p.suffix.lower() in AUDIO_SUFFIXES:
        raise ParameterError(f"--input {inp}: audio file not found")
    return open_soundcard(args, model, inp), None


def open_soundcard(args: argparse.Namespace, model: Any, device: str) -> Any:
    """The sound-card source of --input DEVICE (resampled to the model's rate when
    --samplerate differs); refuses the options only a file replay takes."""
    from learn2dance.realtime.audio.sources import ResampledSource, SoundcardSource

    if args.speed == 0:
        raise ParameterError("--speed 0 (as fast as possible) needs a file --input")
    if args.lookahead:
        raise ParameterError("--lookahead needs a file --input (a device cannot look ahead)")
    if args.play:
        raise ParameterError("--play needs a file --input (a sound card is not replayed)")
    rate = int(args.samplerate or model.sample_rate)
    if not 8000 <= rate <= 384000:
        raise ParameterError(f"--samplerate must be 8000..384000 Hz, got {rate}")
    if args.channels < 1:
        raise ParameterError(f"--channels must be >= 1, got {args.channels}")
    dev_block = max(16, round(args.block * rate / model.sample_rate))
    pt = args.pass_through
    src = SoundcardSource(
        device,
        sample_rate=rate,
        block_size=dev_block,
        channels=args.channels,
        pass_through=pt is not None,
        pass_through_device=None if pt in (None, "", "input") else _device(pt),
    )
    if rate != model.sample_rate:
        src = ResampledSource(src, model.sample_rate, args.block)
    return src


def start_control(args: argparse.Namespace, eng: Any) -> Any:
    """The OSC control server of --control, started (None without --control)."""
    if not args.control:
        if getattr(args, "control_allow", None):
            raise ParameterError("--control-allow needs --control HOST:PORT")
        return None
    from learn2dance.realtime.control.server import ControlServer, parse_allow, parse_hostport

    host, port = parse_hostport(args.control)
    allow = parse_allow(getattr(args, "control_allow", None))
    ctl = ControlServer(eng.submit, host, port, status=eng.status, allow=allow)
    h, pt = ctl.start()
    log.info("OSC control on %s:%s", h, pt)
    return ctl


def tempo_prior_text(model: Any, model_tempo: bool) -> str:
    """What the beat tracker's tempo prior is, and why."""
    tk = model.tracker_kwargs(model_tempo)
    if tk:
        return (
            f"{tk['tempo_prior_bpm']:.1f} BPM +- {tk['tempo_prior_octaves']:.2f} octave "
            "(the model's training tempo)"
        )
    if not model_tempo:
        return "generic 110 BPM +- 0.8 octave (--no-model-tempo)"
    return (
        "generic 110 BPM +- 0.8 octave (the model records no training tempo: retrain it to use one)"
    )


def log_start(args: argparse.Namespace, model: Any, cfg: Any, src: Any, sinks: list) -> None:
    """The start-up lines of the show log: model, input and rates, decoder, tempo prior,
    meter, outputs."""
    log.info(
        "model %s: %d figures, meter %s, %d Hz; input %s; mode %s, lag %d, lookahead %d",
        args.model,
        len(model.labels),
        model.meter,
        model.sample_rate,
        src.name,
        cfg.mode,
        cfg.lag,
        cfg.lookahead,
    )
    log.info(
        "audio: block %d samples (%.1f ms) at %d Hz; poses %.4g per s; pose delay from the "
        "tracker latency + one block",
        args.block,
        1e3 * args.block / model.sample_rate,
        model.sample_rate,
        cfg.fps,
    )
    if cfg.delay_bars:
        log.info(
            "broadcast mode: figures decided %d bar(s) after they are heard; sound and poses "
            "delayed (see --stats 'broadcast')",
            cfg.delay_bars,
        )
    log.info("beat tracker tempo prior: %s", tempo_prior_text(model, cfg.model_tempo))
    if model.meter not in (2, 3, 4):
        log.info(
            "note: the model's meter (%s beats per bar) is not one the beat tracker follows "
            "(2, 3, 4): it estimates the meter of the music",
            model.meter,
        )
    for s in sinks:
        log.info("output %s", sink_text(s))


def sink_text(s: Any) -> str:
    """One sink for the start-up log: its kind, destinations and rate (the sinks of an
    output process, each)."""
    specs = getattr(s, "specs", None)
    if specs is not None:  # OutputProcess: (kind, keyword arguments) per sink
        return "process: " + "; ".join(_spec_text(k, kw) for k, kw in specs)
    name = getattr(s, "name", type(s).__name__)
    sender = getattr(s, "sender", None)
    rate = getattr(getattr(s, "rate", None), "period", 0.0)
    parts = [name]
    if sender is not None:
        parts.append("to " + ", ".join(f"{h}:{p}" for h, p in sender.destinations))
    if rate:
        parts.append(f"at {1.0 / rate:.4g} frames per s")
    path = getattr(s, "path", None)
    if path is not None:
        parts.append(f"to {path}")
    return " ".join(parts)


def _spec_text(kind: str, kw: dict) -> str:
    parts = [kind]
    if "destinations" in kw:
        parts.append("to " + ", ".join(f"{h}:{p}" for h, p in kw["destinations"]))
    if kw.get("rate_hz"):
        parts.append(f"at {kw['rate_hz']:.4g} frames per s")
    if kw.get("beat_blend"):
        parts.append(f"beat blend {kw['beat_blend']!r}")
    if "path" in kw:
        parts.append(f"to {kw['path']}")
    return " ".join(parts)


def run_engine(eng: Any, src: Any, args: argparse.Namespace, ctl: Any) -> dict:
    """``eng.run(src)`` with progress lines (unless --quiet); Ctrl-C ends the show with
    the statistics so far (``interrupted``). Stops the control server ``ctl`` after."""
    # --pose-thread: the pose thread runs Python code beside the engine thread; a 1 ms
    # GIL switch interval (CPython's default is 5 ms) bounds how long a block waits for it
    si = sys.getswitchinterval()
    if args.pose_thread:
        sys.setswitchinterval(min(si, 0.001))
    try:
        st = eng.run(src, progress=_progress())
    except KeyboardInterrupt:
        eng.finish()
        st = eng.stats()
        st["source"] = src.stats()
        st["interrupted"] = True
    finally:
        sys.setswitchinterval(si)
        if ctl is not None:
            ctl.stop()
    return st


def write_stats(out: Path, st: dict) -> None:
    """--stats: the run statistics as JSON."""
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(st, indent=1, default=json_default) + "\n")
    except OSError as e:
        raise L2DError(f"{out}: cannot write stats ({e})") from e


def log_summary(st: dict) -> None:
    """The end-of-show summary of the show log: timing, counts, outputs, the last engine
    messages."""
    bm = st["block_ms"]
    cm = st["control_messages"]
    log.info(
        "end of show: %.1f s audio in %.2f s (rtf %.4f); blocks %d (p50 %.3f / p99 %.3f / "
        "max %.2f ms); beats %d, bars %d (+%d hold), frames %d, dropped blocks %d; beat lock "
        "lost %d, regained %d; control accepted %d, rejected %d; sink errors %d",
        st["audio_seconds"],
        st["wall_seconds"],
        st["realtime_factor"] or 0.0,
        st["blocks"],
        bm["p50"],
        bm["p99"],
        bm["max"],
        st["beats"],
        st["bars"],
        st["hold_bars"],
        st["pose_frames"],
        st["dropped_blocks"],
        st["lost_lock_events"],
        st["relocks"],
        cm["accepted"],
        cm["rejected"],
        st["sink_errors"],
    )
    sinks = dict(st.get("sinks", {}))
    out = sinks.pop("outputs", None)
    if isinstance(out, dict):  # the sinks of the output process
        log.info(
            "output process: %d messages, %d dropped",
            out["outputs_messages"],
            out["outputs_dropped"],
        )
        sinks.update({k: v for k, v in out.items() if isinstance(v, dict)})
    for name, s in sinks.items():
        if isinstance(s, dict) and f"{name}_packets" in s:
            log.info(
                "output %s: %d datagrams, %d bytes, largest %s, dropped %d, errors %d",
                name,
                s[f"{name}_packets"],
                s[f"{name}_bytes"],
                s.get(f"{name}_max_datagram_bytes", "-"),
                s.get(f"{name}_dropped", 0),
                s.get(f"{name}_errors", 0),
            )
    for m in st["messages"][-5:]:
        log.debug("engine: %s", m)


def _device(spec: str | None) -> str | int | None:
    """``--device-out`` value: None (default device), an index, or a name substring."""
    if spec is None or spec in ("", "default"):
        return None
    return int(spec) if spec.isdigit() else spec
