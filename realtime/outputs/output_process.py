"""The show's network and recording outputs in their own process, off the engine's path.

Encoding a pose for OSC and VMC and the ``sendto`` system calls cost a few hundred
microseconds per pose frame on the engine thread, and a thread does not help: the
Python work of the sends needs the interpreter lock the engine holds. :class:`OutputProcess`
is one :class:`~.engine.sinks.Sink` that hands every event to a child process (spawned,
so nothing of the parent's threads or BLAS state is inherited) where the real sinks
(:class:`~.osc.OscSink`, :class:`~.vmc.VmcSink`, :class:`~.bvh_recorder.BvhRecorderSink`)
run. Per pose frame the engine only packs the pose's numbers and writes them to a pipe
(one non-blocking ``write`` of a few hundred bytes, which wakes nobody: the child polls
the pipe every :data:`POLL_S`); the second core does the rest.

**Never blocking.** Every write is at most ``PIPE_BUF`` (4,096) bytes, so it is
atomic: either the whole message goes into the pipe (enlarged to 1 MiB where Linux
allows: thousands of frames) or, when the child is that far behind, nothing does and the
message is dropped and counted (``outputs_dropped``). Start-up waits for the child to
have started its sinks (an error there is an error of the show); ``close`` waits for
the child to close them (a BVH recording that cannot be written fails the command, as
in-process) and brings back their statistics.

Wire format (parent -> child; native byte order; each message its 4-byte length and
its bytes, in one ``write``): ``S`` + JSON show info (skeleton, fps, labels, meter, title) at start; ``F`` + frame
index (int64), time (float64), bar (int64), bar phase (float64), root (3 float64),
angles (3 J float64); ``B`` + beat index, time, position, tempo, confidence; ``R`` +
JSON bar; ``C`` close. Child -> parent: JSON ``{"ok": ...}`` after start, then
``{"stats": ..., "errors": [...]}`` after close. The frame's ``label`` is not sent
(none of these sinks uses it).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import struct
from dataclasses import asdict
from typing import Any

import numpy as np

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo, Sink
from learn2dance.realtime.errors import L2DError

#: the largest message written in one go, with its 4-byte length (PIPE_BUF: atomic)
MAX_MESSAGE_BYTES = 4092
_FRAME_HEAD = struct.Struct("=cqdqd")
_BEAT = struct.Struct("=cqdqdd")
_F_SETPIPE_SZ = 1031  # Linux fcntl
_LEN = struct.Struct("=I")
#: how often the child looks for new messages (s)
POLL_S = 0.001


def build_sink(kind: str, kwargs: dict) -> Sink:
    """The sink of a (kind, keyword arguments) spec: ``"osc"``, ``"vmc"`` or ``"bvh"``."""
    if kind == "osc":
        from learn2dance.realtime.outputs.osc import OscSink

        return OscSink(**kwargs)
    if kind == "vmc":
        from learn2dance.realtime.outputs.vmc import VmcSink

        return VmcSink(**kwargs)
    if kind == "bvh":
        from learn2dance.realtime.outputs.bvh_recorder import BvhRecorderSink

        return BvhRecorderSink(**kwargs)
    raise L2DError(f"output process: unknown sink kind {kind!r}")


def _show_info(d: dict) -> ShowInfo:
    from learn2dance.realtime.motion.kinematics import Skeleton

    return ShowInfo(
        skeleton=Skeleton.from_dict(d["skeleton"]),
        fps=d["fps"],
        labels=d["labels"],
        meter=d["meter"],
        title=d["title"],
    )


class _Child:
    """The child's side: the sinks, fed message by message."""

    def __init__(self, specs: list[tuple[str, dict]]) -> None:
        self.sinks = [build_sink(k, kw) for k, kw in specs]
        self.n_joints = 0
        self.errors: list[str] = []
        self.sink_errors = 0

    def start(self, info: ShowInfo) -> None:
        self.n_joints = info.skeleton.n_joints
        for s in self.sinks:
            s.start(info)

    def handle(self, msg: bytes) -> None:
        kind = msg[:1]
        if kind == b"F":
            _, index, t, bar, phase = _FRAME_HEAD.unpack_from(msg)
            v = np.frombuffer(msg, dtype=np.float64, offset=_FRAME_HEAD.size)
            fr = PoseFrame(
                index, t, v[:3].copy(), v[3:].reshape(self.n_joints, 3).copy(), bar, phase
            )
            self._to_sinks("on_frame", fr)
        elif kind == b"B":
            _, index, t, pos, tempo, conf = _BEAT.unpack(msg)
            self._to_sinks("on_beat", BeatInfo(index, t, pos, tempo, conf))
        elif kind == b"R":
            self._to_sinks("on_bar", BarInfo(**json.loads(msg[1:])))

    def _to_sinks(self, hook: str, arg: Any) -> None:
        for s in self.sinks:
            try:
                getattr(s, hook)(arg)
            except Exception as e:  # noqa: BLE001 - a broken sink must not stop the show
                self.sink_errors += 1
                if self.sink_errors <= 5:
                    self.errors.append(f"sink {s.name}.{hook} failed: {e!r}")

    def close(self) -> dict:
        failed: dict[str, str] = {}
        for s in self.sinks:
            try:
                s.close()
            except Exception as e:  # noqa: BLE001 - reported to the parent, by name
                failed[s.name] = (str(e).splitlines() or [type(e).__name__])[0]
        return {
            "stats": {s.name: s.stats() for s in self.sinks},
            "errors": self.errors,
            "sink_errors": self.sink_errors,
            "close_failed": failed,
        }


def _messages(buf: bytearray):
    """Complete messages (4-byte native length + payload) at the front of ``buf``,
    removed from it."""
    out, pos = [], 0
    while len(buf) - pos >= 4:
        (n,) = _LEN.unpack_from(buf, pos)
        if len(buf) - pos - 4 < n:
            break
        out.append(bytes(buf[pos + 4 : pos + 4 + n]))
        pos += 4 + n
    del buf[:pos]
    return out


def _child_main(specs: list[tuple[str, dict]], inbox, outbox) -> None:
    """The child process: start the sinks, feed them until ``C``, report. It polls the
    pipe every millisecond instead of sleeping in ``read``, so the engine's writes wake
    nobody (a cheaper system call on the engine's thread)."""
    import os
    import time

    try:
        child = _Child(specs)
        child.start(_show_info(json.loads(inbox.recv_bytes()[1:])))
    except Exception as e:  # noqa: BLE001 - the parent raises it
        outbox.send_bytes(json.dumps({"ok": False, "error": f"{e}"}).encode())
        return
    outbox.send_bytes(json.dumps({"ok": True}).encode())
    fd = inbox.fileno()
    os.set_blocking(fd, False)
    buf = bytearray()
    while True:
        try:
            data = os.read(fd, 1 << 20)
        except BlockingIOError:
            time.sleep(POLL_S)
            continue
        if not data:  # the parent went away
            return
        buf += data
        for msg in _messages(buf):
            if msg[:1] == b"C":
                outbox.send_bytes(json.dumps(child.close(), default=str).encode())
                return
            child.handle(msg)


class OutputProcess(Sink):
    """The OSC, VMC and BVH sinks of a show, run in a child process (module docstring).

    specs : (kind, keyword arguments) per sink, kind ``"osc"`` / ``"vmc"`` / ``"bvh"``
        (the constructors' arguments: ``destinations``, ``rate_hz``, ``path`` ...)
    start_timeout_s : how long start-up may take (the child imports numpy and the sinks)
    """

    name = "outputs"

    def __init__(self, specs: list[tuple[str, dict]], *, start_timeout_s: float = 60.0) -> None:
        self.specs = [(k, dict(kw)) for k, kw in specs]
        self.start_timeout_s = float(start_timeout_s)
        self.record = next((kw["path"] for k, kw in self.specs if k == "bvh"), None)
        self._proc = None
        self._send = None
        self._recv = None
        self._frame_bytes = 0
        self._fd = -1
        self.sent = 0
        self.dropped = 0
        self.result: dict | None = None

    def start(self, info: ShowInfo) -> None:
        self._frame_bytes = _FRAME_HEAD.size + 8 * 3 * (1 + info.skeleton.n_joints)
        if self._frame_bytes > MAX_MESSAGE_BYTES:
            raise L2DError(
                f"output process: a pose of {info.skeleton.n_joints} joints does not fit one "
                f"{MAX_MESSAGE_BYTES}-byte message"
            )
        ctx = mp.get_context("spawn")
        child_in, self._send = ctx.Pipe(duplex=False)
        self._recv, child_out = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(
            target=_child_main,
            args=(self.specs, child_in, child_out),
            name="l2d-outputs",
            daemon=True,
        )
        self._proc.start()
        child_in.close()
        child_out.close()
        d = {**asdict(info), "skeleton": info.skeleton.to_dict()}
        self._send.send_bytes(b"S" + json.dumps(d, default=str).encode())
        reply = self._reply(self.start_timeout_s)
        if not reply.get("ok"):
            self._proc.join(5.0)
            raise L2DError(f"output process: {reply.get('error', 'did not start')}")
        self._nonblocking()

    def _nonblocking(self) -> None:
        import fcntl

        fd = self._fd = self._send.fileno()
        try:
            fcntl.fcntl(fd, _F_SETPIPE_SZ, 1 << 20)
        except OSError:  # not Linux, or above /proc/sys/fs/pipe-max-size: the default pipe
            pass
        os.set_blocking(fd, False)

    def _reply(self, timeout_s: float) -> dict:
        if not self._recv.poll(timeout_s):
            raise L2DError(f"output process: no answer in {timeout_s:g} s")
        try:
            return json.loads(self._recv.recv_bytes())
        except EOFError:
            raise L2DError("output process: ended unexpectedly") from None

    def _put(self, msg: bytes) -> None:
        try:
            os.write(self._fd, _LEN.pack(len(msg)) + msg)  # atomic: <= PIPE_BUF bytes
            self.sent += 1
        except BlockingIOError:  # the pipe is full: the child is far behind
            self.dropped += 1
        except OSError:  # the child is gone
            self.dropped += 1

    def on_frame(self, frame: PoseFrame) -> None:
        if self._send is None:
            raise L2DError("OutputProcess.on_frame before start()")
        head = _FRAME_HEAD.pack(b"F", frame.index, frame.t, frame.bar, frame.bar_phase)
        root = np.asarray(frame.root_pos, np.float64)
        ang = np.asarray(frame.angles, np.float64)
        self._put(head + root.tobytes() + ang.tobytes())

    def on_beat(self, beat: BeatInfo) -> None:
        self._put(
            _BEAT.pack(b"B", beat.index, beat.t, beat.position, beat.tempo_bpm, beat.confidence)
        )

    def on_bar(self, bar: BarInfo) -> None:
        msg = b"R" + json.dumps(asdict(bar), default=str).encode()
        if len(msg) <= MAX_MESSAGE_BYTES:
            self._put(msg)
        else:
            self.dropped += 1

    def close(self) -> None:
        """Close the child's sinks and bring back their statistics; a sink that failed to
        close (a lost recording) raises here."""
        if self._proc is None or self.result is not None:
            return
        os.set_blocking(self._fd, True)
        try:
            os.write(self._fd, _LEN.pack(1) + b"C")
            self.result = self._reply(120.0)
        except (OSError, L2DError) as e:
            self.result = {}
            self._proc.join(5.0)
            raise L2DError(
                f"output process ended before closing its sinks (exit code "
                f"{self._proc.exitcode}; {e})"
            ) from e
        finally:
            self._send.close()
            self._proc.join(10.0)
        failed = self.result.get("close_failed") or {}
        if failed:
            name, msg = next(iter(failed.items()))
            raise L2DError(f"sink {name!r} failed to close: {msg}")

    def stats(self) -> dict:
        r = self.result or {}
        return {
            "outputs_messages": self.sent,
            "outputs_dropped": self.dropped,
            "outputs_sink_errors": r.get("sink_errors", 0),
            "outputs_errors": r.get("errors", []),
            **{k: v for k, v in (r.get("stats") or {}).items()},
        }
