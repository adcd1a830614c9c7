"""``l2d render``: render a BVH motion or an ``l2d synth`` result to video (headless EGL)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from learn2dance.realtime.cli.args import add_command, finite_float, int_range

HELP = """\
Render a dance headless (EGL; Mesa llvmpipe on a CPU-only machine) with the avatar
renderer of the live show, and write an H.264 .mp4 (ffmpeg from imageio-ffmpeg) with the
audio muxed in, or a PNG sequence with --frames DIR.

INPUT is either
  MOTION.bvh / MOTION.bvh.gz  any BVH (our skeletons, CMU, ...); the HUD shows no figures
  SYNTH.json                  what `l2d synth` writes: per-bar index/start_s/duration_s/label
                              next to SYNTH.bvh (found beside it, or from its "bvh" field);
                              the HUD shows tempo, beats, bar and current / next figure, and
                              its "audio" field is the default --audio

Video time 0 is motion frame 0 (= audio time 0 for `l2d synth` output).
"""


#: largest video frame rate (--fps, or the motion's own rate when --fps is not given)
MAX_VIDEO_FPS = 240.0
#: largest --size side in pixels (also capped by the GL driver's GL_MAX_RENDERBUFFER_SIZE)
MAX_SIDE = 8192


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(
        sub,
        "render",
        help="render a BVH or an `l2d synth` result to .mp4 (or PNG frames), headless",
        description=HELP,
    )
    p.add_argument("input", metavar="MOTION.bvh|SYNTH.json", help="motion to render")
    p.add_argument("-o", "--output", metavar="OUT.mp4", help="output video (.mp4)")
    p.add_argument(
        "--audio",
        metavar="FILE",
        help="audio to mux (any format ffmpeg reads); default for SYNTH.json: its 'audio' "
        "field if that file exists; 'none' disables",
    )
    p.add_argument(
        "--size",
        default="1280x720",
        metavar="WxH",
        help=f"frame size in pixels, both even, at most {MAX_SIDE} (and the OpenGL "
        "renderbuffer limit) (default: 1280x720)",
    )
    p.add_argument(
        "--fps",
        type=finite_float(0.0, MAX_VIDEO_FPS, min_open=True),
        default=None,
        metavar="N",
        help=f"video frames per second, 0 < N <= {MAX_VIDEO_FPS:g} (default: the motion's "
        "frame rate); poses are held / skipped to this rate",
    )
    p.add_argument(
        "--frames", metavar="DIR", help="write DIR/frame_000000.png ... instead of a video"
    )
    p.add_argument(
        "--meter",
        type=int_range(min=1),
        default=None,
        help="beats per bar, >= 1, for the HUD's beat dots and tempo with SYNTH.json (default: its "
        "'meter' field, else the meter in its model's model.json, else 4)",
    )
    p.add_argument(
        "--start",
        type=finite_float(min=0.0),
        default=0.0,
        metavar="S",
        help="first second to render, >= 0 (default 0)",
    )
    p.add_argument(
        "--duration",
        type=finite_float(0.0, min_open=True),
        default=None,
        metavar="S",
        help="seconds to render, > 0 (default: all)",
    )
    p.add_argument("--no-hud", action="store_true", help="no HUD overlay")
    from learn2dance.realtime.outputs.avatar_choice import add_avatar_option

    add_avatar_option(p)
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def parse_size(s: str) -> tuple[int, int]:
    from learn2dance.realtime.errors import ParameterError

    try:
        w, h = (int(v) for v in s.lower().split("x"))
    except ValueError:
        raise ParameterError(f"--size must look like 1280x720, got {s!r}") from None
    if w < 16 or h < 16 or w % 2 or h % 2:
        raise ParameterError(f"--size: width and height must be even and >= 16, got {s!r}")
    if w > MAX_SIDE or h > MAX_SIDE:
        raise ParameterError(f"--size: width and height must be <= {MAX_SIDE}, got {s!r}")
    return w, h


def video_fps(option: float | None, motion_fps: float, name: str) -> float:
    """The video's frame rate: ``--fps``, else the motion's own rate when it is at most
    MAX_VIDEO_FPS (a ParameterError asks for --fps otherwise)."""
    from learn2dance.realtime.errors import ParameterError

    if option is not None:
        return float(option)
    if motion_fps > MAX_VIDEO_FPS:
        raise ParameterError(
            f"{name}: the motion has {motion_fps:g} frames per second; give --fps (at most "
            f"{MAX_VIDEO_FPS:g}) for the video"
        )
    return float(motion_fps)


def load_input(path: str | Path) -> dict:
    """Read MOTION.bvh or SYNTH.json -> {skeleton, root_pos, angles, fps, bars, audio,
    audio_missing, meter}.

    ``bars`` is the synth bar list (index, start_s, duration_s, label) or [];
    ``audio_missing`` is the JSON's "audio" field when that file was not found, else None.
    """
    from learn2dance.realtime.errors import CorpusError
    from learn2dance.realtime.motion.bvh import read_bvh

    p = Path(path)
    if not p.is_file():
        raise CorpusError(p, None, "file not found")
    bars: list[dict] = []
    audio = None
    audio_missing = None
    meter = None
    if p.suffix.lower() == ".json":
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
            raise CorpusError(p, None, f"corrupt JSON ({str(e)[:200]})") from e
        if not isinstance(d, dict) or not isinstance(d.get("bars"), list):
            raise CorpusError(p, "bars", "expected the `l2d synth` OUT.json (a 'bars' list)")
        for i, b in enumerate(d["bars"]):
            for k in ("start_s", "duration_s", "label"):
                if not isinstance(b, dict) or k not in b:
                    raise CorpusError(p, f"bars[{i}].{k}", "missing")
        bars = d["bars"]
        cands = [p.with_suffix(".bvh")]
        if isinstance(d.get("bvh"), str):
            cands.insert(0, p.parent / d["bvh"])
        bvh = next((c for c in cands if c.is_file()), None)
        if bvh is None:
            raise CorpusError(
                p, "bvh", f"no BVH beside it (looked for {', '.join(map(str, cands))})"
            )
        # "audio" / "model": relative to the JSON (older files: to the cwd of `l2d synth`)
        from learn2dance.realtime.paths import resolve_synth_path

        if isinstance(d.get("audio"), str) and d["audio"]:
            found = resolve_synth_path(p, d["audio"])
            if found is not None and found.is_file():
                audio = str(found)
            else:
                audio_missing = d["audio"]
        meter = d.get("meter")
        if meter is None and isinstance(d.get("model"), str):  # the model's meter
            md = resolve_synth_path(p, d["model"])
            try:
                meter = json.loads((md / "model.json").read_text(encoding="utf-8")).get("meter")
            except (OSError, TypeError, json.JSONDecodeError, UnicodeDecodeError, AttributeError):
                meter = None
        mot = read_bvh(bvh)
    else:
        mot = read_bvh(p)
    return {
        "skeleton": mot.skeleton,
        "root_pos": mot.root_pos,
        "angles": mot.angles,
        "fps": mot.fps,
        "bars": bars,
        "audio": audio,
        "audio_missing": audio_missing,
        "meter": meter,
    }


def feed(sink, data: dict, *, meter: int, start_s: float, end_s: float, progress=None) -> int:
    """Drive a sink through the motion as the live engine would: start, then bars and
    their beats (synthesised evenly inside each bar) and pose frames in time order."""
    import numpy as np

    from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo

    bars = data["bars"]
    fps = float(data["fps"])
    labels = sorted({b["label"] for b in bars})
    sink.start(ShowInfo(skeleton=data["skeleton"], fps=fps, labels=labels, meter=meter))
    events: list[tuple[float, int, object]] = []
    beat_i = 0
    for i, b in enumerate(bars):
        t0, dur = float(b["start_s"]), float(b["duration_s"])
        nxt = bars[i + 1]["label"] if i + 1 < len(bars) else ""
        bpm = 60.0 * meter / dur if dur > 0 else 0.0
        events.append((t0, 0, BarInfo(i, t0, dur, b["label"], nxt, bpm, meter)))
        for k in range(meter):
            tb = t0 + k * dur / meter
            events.append((tb, 1, BeatInfo(beat_i, tb, k + 1, bpm)))
            beat_i += 1
    n = data["angles"].shape[0]
    ts = np.arange(n) / fps
    bar_starts = np.array([float(b["start_s"]) for b in bars]) if bars else np.zeros(0)
    ev = 0
    events.sort(key=lambda e: (e[0], e[1]))
    count = 0
    sel = np.flatnonzero((ts >= start_s - 1e-9) & (ts < end_s - 1e-9))
    for k in sel:
        t = ts[k]
        while ev < len(events) and events[ev][0] <= t + 1e-9:
            e = events[ev][2]
            (sink.on_bar if isinstance(e, BarInfo) else sink.on_beat)(e)
            ev += 1
        bi = int(np.searchsorted(bar_starts, t + 1e-9) - 1) if bars else -1
        phase, label = 0.0, ""
        if bi >= 0:
            b = bars[bi]
            phase = float(np.clip((t - b["start_s"]) / max(b["duration_s"], 1e-9), 0.0, 1.0))
            label = b["label"]
        sink.on_frame(
            PoseFrame(
                index=int(k),
                t=float(t - start_s),
                root_pos=data["root_pos"][k],
                angles=data["angles"][k],
                bar=bi,
                bar_phase=phase,
                label=label,
            )
        )
        count += 1
        if progress is not None:
            progress(count, len(sel))
    sink.close()
    return count


def _check_render_args(args: argparse.Namespace) -> None:
    """The output path and the numeric options of ``l2d render``."""
    from learn2dance.realtime.errors import ParameterError
    from learn2dance.realtime.outputs.video import check_video_path
    from learn2dance.realtime.paths import check_output_path

    if args.frames:
        check_output_path(args.frames, kind="dir", option="--frames")
    else:
        check_video_path(args.output, option="-o")
    if args.fps is not None and not 0 < args.fps <= MAX_VIDEO_FPS:
        raise ParameterError(f"--fps must be a number in (0, {MAX_VIDEO_FPS:g}], got {args.fps}")
    if not 0 <= args.start < float("inf"):  # argparse refuses these; a Namespace may not
        raise ParameterError(f"--start must be a finite number >= 0, got {args.start}")
    if args.duration is not None and not 0 < args.duration < float("inf"):
        raise ParameterError(f"--duration must be a finite number > 0, got {args.duration}")


def _render_audio(args: argparse.Namespace, data: dict) -> str | None:
    """The audio to mux: --audio, else the motion's own (warned about when missing)."""
    audio = args.audio if args.audio not in (None, "none") else None
    if args.audio is None and data["audio"]:
        audio = data["audio"]
    if args.audio is None and data.get("audio_missing") and not args.frames:
        print(
            f"l2d render: warning: {args.input}: its audio {data['audio_missing']!r} was not "
            "found (looked beside the JSON and in the current directory); rendering without "
            "audio (give --audio FILE)",
            file=sys.stderr,
        )
    return audio


def run(args: argparse.Namespace) -> int:
    from learn2dance.realtime.errors import ParameterError
    from learn2dance.realtime.outputs.video import VideoSink, probe

    if not args.output and not args.frames:
        raise ParameterError("give -o OUT.mp4 or --frames DIR")
    from learn2dance.realtime.outputs.avatar_choice import set_avatar

    set_avatar(args.avatar)
    _check_render_args(args)
    size = parse_size(args.size)
    data = load_input(args.input)
    audio = _render_audio(args, data)
    meter = args.meter or data["meter"] or 4
    if not isinstance(meter, int) or isinstance(meter, bool) or meter < 1:
        raise ParameterError(f"--meter must be an integer >= 1, got {meter!r}")
    n = data["angles"].shape[0]
    fps = video_fps(args.fps, data["fps"], args.input)
    total_s = n / data["fps"]
    start = float(args.start)
    end = total_s if args.duration is None else min(total_s, start + float(args.duration))
    if end <= start:
        raise ParameterError(
            f"nothing to render: --start {start} is past the motion ({total_s:.2f} s)"
        )
    sink = VideoSink(
        None if args.frames else args.output,
        frames_dir=args.frames,
        size=size,
        fps=fps,
        audio=audio if (audio and not args.frames) else None,
        hud=not args.no_hud,
        threaded=False,  # offline: render every frame, drop nothing
    )
    if audio and start > 0 and not args.frames:
        sink.audio = None  # audio offset handled below by muxing from `start`
    t0 = time.perf_counter()
    last = [0.0]

    def progress(k: int, total: int) -> None:
        now = time.perf_counter()
        if not args.quiet and (now - last[0] > 2.0 or k == total):
            last[0] = now
            fps = k / max(now - t0, 1e-9)
            print(f"[render] {k}/{total} frames  {fps:5.1f} fps", file=sys.stderr)

    count = feed(sink, data, meter=meter, start_s=start, end_s=end, progress=progress)
    if audio and start > 0 and not args.frames:
        from learn2dance.realtime.outputs.video import mux_audio

        tmp = Path(args.output).with_suffix(".noaudio.mp4")
        Path(args.output).rename(tmp)
        mux_audio(tmp, audio, args.output, offset_s=start)
        tmp.unlink()
    wall = time.perf_counter() - t0
    out = args.frames or args.output
    info = ""
    if not args.frames:
        pr = probe(args.output)
        info = f", {pr['frames']} frames, {pr['seconds']:.2f} s, audio: {'yes' if pr['audio'] else 'no'}"
    print(
        f"rendered {count} poses -> {sink.frames_written} frames {size[0]}x{size[1]} "
        f"in {wall:.1f} s ({sink.frames_written / max(wall, 1e-9):.1f} fps) -> {out}{info}"
    )
    return 0
