"""The outputs of a live show, as ``l2d live`` and ``l2d demo`` set them up.

- :func:`build_sinks`: the sink objects for the outputs a show names (OSC and VMC
  receivers, the avatar window, a BVH or video recording); each sink module is imported
  only when it is used;
- :func:`watch_recordings` / :func:`watch_close`: the engine logs and swallows a sink
  whose ``close`` fails (so that the other sinks still close); a lost recording must
  still fail the command, so the recording sinks' failures are kept;
- :func:`json_default`: ``json.dumps(default=...)`` for the engine's statistics (numpy
  scalars and arrays).
"""

from __future__ import annotations

from typing import Any

#: the motion recording's file endings (the video ones are ``video.VIDEO_SUFFIXES``)
BVH_SUFFIXES = (".bvh", ".bvh.gz")


def build_sinks(
    *,
    osc: list[str],
    vmc: list[str],
    window: bool,
    record: str | None,
    audio_file: str | None,
    paced: bool,
    osc_rate: float | None = None,
    vmc_rate: float | None = None,
    vmc_beat_blend: str | None = None,
    output_process: bool = True,
) -> list[Any]:
    """The sinks of a show.

    ``osc`` / ``vmc``: ``HOST[:PORT]`` receivers (default ports 9000 and 39539; a bare
    number is a port on 127.0.0.1); ``osc_rate`` / ``vmc_rate``: their pose frames per
    second of audio (None: every pose frame); ``vmc_beat_blend``: a blend shape pulsed
    on every beat; ``window``: the avatar window (which records ``record`` when it is a
    video); ``record``: ``OUT.bvh`` / ``OUT.bvh.gz`` (motion) or a video file (rendered
    headless when there is no window); ``audio_file``: the music muxed into a video
    recording; ``paced``: a real-time replay, whose video renders in a worker thread and
    drops frames when behind (otherwise every frame); ``output_process``: run the OSC, VMC
    and BVH sinks in a child process (:mod:`~.outputs.output_process`), off the engine's
    path (False: in the engine's thread)."""
    from learn2dance.realtime.outputs.osc import OscSink, parse_destination

    specs: list[tuple[str, dict]] = []
    if osc:
        dests = [parse_destination(s, OscSink.default_port, "--osc") for s in osc]
        specs.append(("osc", {"destinations": dests, "rate_hz": osc_rate}))
    if vmc:
        from learn2dance.realtime.outputs.vmc import VMC_PORT

        dests = [parse_destination(s, VMC_PORT, "--vmc") for s in vmc]
        kw = {"destinations": dests, "rate_hz": vmc_rate, "beat_blend": vmc_beat_blend}
        specs.append(("vmc", kw))
    rec = record
    if rec and rec.lower().endswith(BVH_SUFFIXES):
        specs.append(("bvh", {"path": rec}))
        rec = None
    sinks = _network_sinks(specs, process=output_process)
    if window:
        from learn2dance.realtime.outputs.avatar_sink import AvatarSink

        mp4 = rec if rec and not rec.lower().endswith(BVH_SUFFIXES) else None
        sinks.append(AvatarSink(record=mp4, record_audio=audio_file if mp4 else None))
        if mp4:
            rec = None
    if rec:
        from learn2dance.realtime.outputs.video import VideoSink

        sinks.append(VideoSink(rec, audio=audio_file, threaded=paced))
    return sinks


def _network_sinks(specs: list[tuple[str, dict]], *, process: bool) -> list[Any]:
    """The OSC / VMC / BVH sinks of ``specs``: one :class:`~.output_process.OutputProcess`
    running them all in a child process, or (``process=False``) the sinks themselves."""
    if not specs:
        return []
    if process:
        from learn2dance.realtime.outputs.output_process import OutputProcess

        return [OutputProcess(specs)]
    from learn2dance.realtime.outputs.output_process import build_sink

    return [build_sink(kind, kw) for kind, kw in specs]


def watch_close(sink: Any, failures: list[tuple[Any, BaseException]]) -> None:
    """Make ``sink.close`` record its exception in ``failures`` (the engine logs and
    swallows a failing close so that the other sinks still close; a lost recording must
    still fail the command)."""
    close = sink.close

    def watched() -> None:
        try:
            close()
        except Exception as e:
            failures.append((sink, e))
            raise

    sink.close = watched


def watch_recordings(sinks: list[Any]) -> list[tuple[Any, BaseException]]:
    """:func:`watch_close` on the sinks that write a recording (BVH, video, or an avatar
    window that records); returns the list their close failures go to."""
    failures: list[tuple[Any, BaseException]] = []
    for s in sinks:
        if getattr(s, "name", "") in ("bvh", "video") or getattr(s, "record", None):
            watch_close(s, failures)
    return failures


def recording_lost_message(record: str, failures: list[tuple[Any, BaseException]]) -> str:
    """The error of a show whose recording ``record`` failed to close (the first failure)."""
    s, e = failures[0]
    msg = (str(e).splitlines() or [type(e).__name__])[0]
    return (
        f"--record {record}: the recording was lost "
        f"(sink {getattr(s, 'name', type(s).__name__)!r} failed to close: {msg})"
    )


def json_default(o: Any) -> Any:
    """``json.dumps(default=...)``: numpy scalars and arrays as Python values, anything
    else as its ``str``."""
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)
