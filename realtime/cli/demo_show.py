"""The show of ``l2d demo``: the live engine (the same code as ``l2d live``) on the demo track.

- *window* (:func:`run_window`): the file is replayed paced in real time and played to
  the default output device (when there is one), and the avatar dances in a window; OSC
  control on 127.0.0.1:9010;
- *headless* (:func:`run_headless`): the file is replayed as fast as possible (or paced)
  through the headless video sink (EGL), which writes ``OUT/demo.mp4`` with the track
  muxed in (video time = audio time).

Both stream OSC (``/l2d`` namespace) to 127.0.0.1:9000 and VMC to 127.0.0.1:39539
unless turned off, and record the timeline (:class:`~.demo_timeline.TimelineSink`).
:func:`window_available`, :func:`headless_gl` and :func:`output_device` probe what this
machine can show and play.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from learn2dance.realtime.cli.demo_assets import DemoPlan
from learn2dance.realtime.cli.demo_progress import LiveProgress, Steps
from learn2dance.realtime.cli.demo_timeline import TimelineSink
from learn2dance.realtime.engine.sinks import Sink

OSC_PORT = 9000
VMC_PORT = 39539
CONTROL_PORT = 9010

GL_HINT = """\
Troubleshooting OpenGL:
  - headless rendering uses EGL (Mesa llvmpipe works without a GPU). Debian/Ubuntu:
      sudo apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgles2
    check it with:
      python -c "import moderngl; print(moderngl.create_context(standalone=True, backend='egl').info['GL_RENDERER'])"
  - the window needs an X11 or Wayland display with OpenGL 3.3 (over ssh without X
    forwarding use --headless; a virtual display: xvfb-run -a l2d demo --window);
  - a broken GPU driver: try LIBGL_ALWAYS_SOFTWARE=1 l2d demo ..."""


def window_available() -> tuple[bool, str]:
    """Can glfw open an OpenGL 3.3 window here? Probed in a subprocess (a broken driver
    cannot take the demo down). Returns (ok, renderer name or the reason)."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False, "no DISPLAY / WAYLAND_DISPLAY set"
    code = (
        "from learn2dance.realtime.outputs.gl_backends import WindowBackend\n"
        "b = WindowBackend((64, 64), visible=False)\n"
        "print(b.ctx.info.get('GL_RENDERER', '?'))\n"
        "b.close()\n"
    )
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30)
    except subprocess.TimeoutExpired:
        return False, "opening a test window timed out (30 s)"
    if r.returncode != 0:
        last = (r.stderr.strip().splitlines() or ["unknown error"])[-1]
        return False, f"glfw could not open an OpenGL 3.3 window: {last}"
    return True, (r.stdout.strip().splitlines() or ["?"])[-1]


def headless_gl() -> tuple[bool, str]:
    """Can we create a headless EGL context? (ok, renderer name or the error)."""
    try:
        from learn2dance.realtime.outputs.gl_backends import HeadlessBackend

        b = HeadlessBackend((64, 64))
        name = b.ctx.info.get("GL_RENDERER", "?")
        b.close()
        return True, str(name)
    except Exception as e:  # noqa: BLE001 - reported with a hint
        return False, str(e)


def output_device() -> tuple[bool, str]:
    """Is there a default audio output device? (ok, its name or the reason)."""
    try:
        import sounddevice as sd

        d = sd.query_devices(kind="output")
        return True, str(d["name"])
    except Exception as e:  # noqa: BLE001 - PortAudio missing, no device ...
        return False, str(e).strip() or type(e).__name__


@dataclass
class ShowResult:
    stats: dict
    timeline: TimelineSink
    outputs: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    window_failed: str | None = None


def _net_sinks(no_osc: bool) -> tuple[list[Sink], dict[str, str]]:
    if no_osc:
        return [], {}
    from learn2dance.realtime.outputs.osc import OscSink
    from learn2dance.realtime.outputs.vmc import VmcSink

    return (
        [OscSink([f"127.0.0.1:{OSC_PORT}"]), VmcSink([f"127.0.0.1:{VMC_PORT}"])],
        {
            "osc": f"/l2d namespace -> 127.0.0.1:{OSC_PORT} (UDP)",
            "vmc": f"VMC -> 127.0.0.1:{VMC_PORT} (UDP)",
        },
    )


def run_show(
    model_dir: Path,
    track: Path,
    sinks: list[Sink],
    *,
    mode: str,
    seed: int,
    plan: DemoPlan,
    speed: float,
    play: bool,
    control: bool,
    quiet: bool,
    desc: str,
    watch: Any = None,
    lookahead: int = 0,
) -> tuple[dict, list[str]]:
    """Run the live engine on ``track`` with ``sinks``; returns (stats, notes).

    ``watch(engine) -> str | None`` is called after each block; a string stops the show
    (the reason goes to the notes)."""
    from learn2dance.realtime.audio.sources import FileSource
    from learn2dance.realtime.choreography.model import DanceModel
    from learn2dance.realtime.engine.engine import Engine, EngineConfig

    notes: list[str] = []
    model = DanceModel.load(model_dir)
    cfg = EngineConfig(mode=mode, seed=seed, fps=plan.pose_fps, lookahead=lookahead)
    if play:
        # replay paced by the sound card that plays it (callback output, device clock)
        src: Any = FileSource(
            track, sample_rate=model.sample_rate, block_size=plan.block, speed=1.0, play=True
        )
    else:
        src = FileSource(track, sample_rate=model.sample_rate, block_size=plan.block, speed=speed)
    eng = Engine(model, sinks, cfg, block_size=plan.block)
    ctl = _start_control(eng, notes) if control else None
    prog = LiveProgress(src.duration_s, desc, quiet)
    state = {"stop": None}

    def cb(e: Any) -> None:
        now = e.status()
        prog.update(now.time_s, now.figure)
        if watch is not None and state["stop"] is None:
            why = watch(e)
            if why:
                state["stop"] = why
                e.submit("stop")

    try:
        st = eng.run(src, progress=cb)
    except KeyboardInterrupt:
        eng.finish()
        st = eng.stats()
        st["interrupted"] = True
        notes.append("interrupted (Ctrl-C)")
    except BaseException:
        eng.finish()  # close the window / video / sockets before reporting
        raise
    finally:
        prog.close()
        if ctl is not None:
            cs = ctl.stats()
            ctl.stop()
    if ctl is not None:
        st["control_server"] = cs
        st["control_messages"]["rejected"] += cs.get("rejected", 0)
    if state["stop"]:
        notes.append(str(state["stop"]))
        st["stopped_because"] = state["stop"]
    st["input"] = str(track)
    st["model"] = str(model_dir)
    st["source_speed"] = speed
    return st, notes


def _start_control(eng: Any, notes: list[str]) -> Any:
    """The OSC control server on 127.0.0.1:CONTROL_PORT, started; None (and a note) when
    it cannot start (the port may be taken: the show dances anyway)."""
    from learn2dance.realtime.control.server import ControlServer

    try:
        ctl = ControlServer(eng.submit, "127.0.0.1", CONTROL_PORT)
        h, p = ctl.start()
        notes.append(f"OSC control listened on {h}:{p}")
    except Exception as e:  # noqa: BLE001 - the port may be taken: dance anyway
        ctl = None
        notes.append(f"OSC control not started (127.0.0.1:{CONTROL_PORT}: {e})")
    return ctl


def run_headless(
    out: Path,
    model_dir: Path,
    track: Path,
    plan: DemoPlan,
    args: argparse.Namespace,
    steps: Steps,
) -> ShowResult:
    """Headless show: live engine -> video sink (OUT/demo.mp4 with audio) + OSC/VMC."""
    timeline = TimelineSink()
    sinks: list[Sink] = [timeline]
    outputs: dict[str, str] = {}
    notes: list[str] = []
    ok, gl = headless_gl()
    video = None
    mp4 = out / "demo.mp4"
    if mp4.exists():
        mp4.unlink()  # never leave an old video next to a new timeline
    if ok:
        from learn2dance.realtime.outputs.video import VideoSink

        video = VideoSink(
            mp4, size=plan.video_size, fps=plan.video_fps, audio=track, threaded=False
        )
        sinks.append(video)
        steps.say(f"    headless OpenGL: {gl}")
    else:
        notes.append(f"NO VIDEO: headless OpenGL (EGL) failed: {gl}")
        steps.say(f"    headless OpenGL (EGL) failed: {gl}\n{GL_HINT}")
        steps.say("    going on without the video (timeline, stats, OSC/VMC still written)")
    net, net_out = _net_sinks(args.no_osc)
    sinks += net
    outputs.update(net_out)
    speed = 1.0 if args.realtime else 0.0
    st, n2 = run_show(
        model_dir,
        track,
        sinks,
        mode=args.mode,
        seed=args.seed,
        plan=plan,
        speed=speed,
        play=False,
        control=bool(args.realtime),
        quiet=args.quiet,
        desc="live+video" if video else "live",
        lookahead=args.lookahead,
    )
    notes += n2
    if video is not None:
        vs = video.stats()
        if vs.get("video_error") or not mp4.is_file():
            notes.append(f"NO VIDEO: the video sink failed: {vs.get('video_error')}")
        else:
            outputs["video"] = str(mp4)
    return ShowResult(st, timeline, outputs, notes)


def run_window(
    out: Path,
    model_dir: Path,
    track: Path,
    plan: DemoPlan,
    args: argparse.Namespace,
    steps: Steps,
    size: tuple[int, int] = (1280, 720),
) -> ShowResult:
    """Window show: real-time replay (played to the output device when there is one)
    -> avatar window + OSC/VMC, OSC control in on 127.0.0.1:9010."""
    from learn2dance.realtime.errors import AudioError
    from learn2dance.realtime.outputs.avatar_sink import AvatarSink

    notes: list[str] = []
    has_out, dev = output_device()
    if has_out:
        steps.say(f"    playing the track on the audio output: {dev}")
    else:
        notes.append(f"no audio output device ({dev}): the replay is paced in real time, silent")
        steps.say(
            f"    no audio output device ({dev}): the replay stays paced in real time "
            "but you will not hear it"
        )

    def show(play: bool) -> tuple[dict, list[str], TimelineSink, AvatarSink, dict]:
        timeline, avatar = TimelineSink(), AvatarSink(size)
        net, outputs = _net_sinks(args.no_osc)

        def watch(e: Any) -> str | None:
            s = avatar.stats()
            if s.get("avatar_error"):
                return f"window failed: {s['avatar_error']}"
            if avatar.quit_requested:
                return "window closed (Q / Esc)"
            return None

        st, n2 = run_show(
            model_dir,
            track,
            [timeline, avatar, *net],
            mode=args.mode,
            seed=args.seed,
            plan=plan,
            speed=1.0,
            play=play,
            control=True,
            quiet=args.quiet,
            desc="live (window)",
            watch=watch,
            lookahead=args.lookahead,
        )
        return st, n2, timeline, avatar, outputs

    try:
        st, n2, timeline, avatar, outputs = show(has_out)
    except AudioError as e:
        if not has_out:
            raise
        notes.append(f"audio output failed ({e}): replayed silently, paced in real time")
        steps.say(f"    audio output failed ({e}): replaying silently, paced in real time")
        st, n2, timeline, avatar, outputs = show(False)
    notes += n2
    rate = st.get("source", {}).get("device_clock_rate")
    if rate and abs(rate - 1.0) > 0.03:
        notes.append(
            f"the audio output played {rate:.2f} s of audio per second (a virtual or "
            "overloaded device?); the show follows the device's clock, so picture and "
            "sound stay together"
        )
    res = ShowResult(st, timeline, outputs, notes)
    err = avatar.stats().get("avatar_error")
    if err or avatar.frames_shown == 0:
        res.window_failed = str(err or "the window showed no frame")
    else:
        outputs["window"] = f"{avatar.frames_shown} frames shown"
    return res
