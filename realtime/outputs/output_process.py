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
index (int64), time (float64), bar (int64), bar phase (float64), due (float64), root (3
float64), angles (3 J float64); ``B`` + beat index, time, position, tempo, confidence; ``R`` +
JSON bar; ``C`` close. Child -> parent: JSON ``{"ok": ...}`` after start, then
``{"stats": ..., "errors": [...]}`` after close. The frame's ``label`` is not sent
(none of these sinks uses it).

**Paced frames** (broadcast mode with ``--play`` / ``--pass-through``): a frame whose
``due`` is set (the monotonic time its sound leaves the output device, from the DAC
times the device reports; ``PoseFrame.due``) is held in the child until then, and the
messages queued before it (its beats and bars) leave with it (:class:`Pacer`); the
engine lets the frames out of its delay line early enough for that
(``engine.PACE_AHEAD_S``). A frame that comes after its time goes at once and is
counted (``outputs_frames_late``), as is a due time more than :data:`MAX_HOLD_S` away
(``outputs_frames_unpaced``: a clock gone wrong; the frame goes at once).
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import struct
from collections import deque
from dataclasses import asdict
from typing import Any

import numpy as np

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo, Sink
from learn2dance.realtime.errors import L2DError

#: the largest message written in one go, with its 4-byte length (PIPE_BUF: atomic)
MAX_MESSAGE_BYTES = 4092
_FRAME_HEAD = struct.Struct("=cqdqdd")
_BEAT = struct.Struct("=cqdqdd")
_F_SETPIPE_SZ = 1031  # Linux fcntl
_LEN = struct.Struct("=I")
#: how often the child looks for new messages (s)
POLL_S = 0.001
#: a paced frame is held at most this long after it arrives (a due time further off is
#: a clock gone wrong: the frame goes at once, counted)
MAX_HOLD_S = 1.0
#: a paced frame that arrives later than this after its due time is counted late (s)
LATE_S = 0.001


#: :meth:`Pacer.add`'s default: the due time is read from the message's bytes
_FROM_MESSAGE = object()


def _frame_due(msg: bytes) -> float | None:
    """The due time of a frame message (``F``; 0: none), None for any other message."""
    return _FRAME_HEAD.unpack_from(msg)[5] if msg[:1] == b"F" else None


class Pacer:
    """Messages in their order, each paced frame (one with a due time) held until it is
    due; the messages before a frame leave with it once frames are paced (before that,
    and for frames without a due time, at once). The child's encoded messages, or any
    items whose due time the caller gives (the avatar window's frames and events)."""

    def __init__(self) -> None:
        self._groups: deque[tuple[float, list[Any]]] = deque()
        self._tail: list[Any] = []
        self.pacing = False
        self.paced = self.late = self.unpaced = 0
        self.max_late_ms = 0.0
        #: how long after its due time each paced frame went to the sinks (s; bounded)
        self._sent_after: list[float] = []

    def add(self, msg: Any, now: float, due: Any = _FROM_MESSAGE) -> None:
        """Queue one message that arrived at ``now`` (monotonic). ``due``: a frame's due
        time (0: none), None for a message that is not a frame; by default read from the
        message's bytes."""
        if due is _FROM_MESSAGE:
            due = _frame_due(msg)
        self._tail.append(msg)
        if due is None:
            return
        if due > 0.0:
            self.pacing = True
            if due > now + MAX_HOLD_S:
                self.unpaced += 1
                due = 0.0
            else:
                self.paced += 1
                if now - due > LATE_S:
                    self.late += 1
                    self.max_late_ms = max(self.max_late_ms, (now - due) * 1e3)
        self._groups.append((due, self._tail))
        self._tail = []

    def due(self, now: float) -> list[Any]:
        """The messages due at ``now``, in order."""
        out: list[Any] = []
        while self._groups and self._groups[0][0] <= now:
            due, msgs = self._groups.popleft()
            if due > 0.0 and len(self._sent_after) < 1_000_000:
                self._sent_after.append(now - due)
            out += msgs
        if not self.pacing and not self._groups and self._tail:
            out += self._tail
            self._tail = []
        return out

    def next_due(self) -> float | None:
        """The due time of the next held frame (None: none held)."""
        return self._groups[0][0] if self._groups else None

    @property
    def held(self) -> int:
        """Frames held (each with the messages before it)."""
        return len(self._groups)

    def flush(self) -> list[Any]:
        """Everything still held, in order (the end of the show)."""
        out = [m for _, g in self._groups for m in g] + self._tail
        self._groups.clear()
        self._tail = []
        return out

    def stats(self) -> dict:
        """Frames paced, late (arrived after their time) and unpaced (due too far off);
        when the paced frames went to the sinks after their due time (median, 90th
        percentile, max; ms)."""
        a = np.array(self._sent_after) * 1e3 if self._sent_after else None
        return {
            "frames_paced": self.paced,
            "frames_late": self.late,
            "max_late_ms": round(self.max_late_ms, 2),
            "frames_unpaced": self.unpaced,
            "sent_after_due_ms": None
            if a is None
            else {
                "median": round(float(np.median(a)), 3),
                "p90": round(float(np.percentile(a, 90)), 3),
                "max": round(float(a.max()), 3),
            },
        }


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
            _, index, t, bar, phase, due = _FRAME_HEAD.unpack_from(msg)
            v = np.frombuffer(msg, dtype=np.float64, offset=_FRAME_HEAD.size)
            fr = PoseFrame(
                index,
                t,
                v[:3].copy(),
                v[3:].reshape(self.n_joints, 3).copy(),
                bar,
                phase,
                due=due,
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

    def close(self, paced: dict | None = None) -> dict:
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
            "paced": paced or {},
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
    """The child process: start the sinks, feed them (each paced frame at its time,
    :class:`Pacer`) until ``C``, report. It polls the pipe every millisecond instead of
    sleeping in ``read``, so the engine's writes wake nobody (a cheaper system call on
    the engine's thread)."""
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
    pacer = Pacer()
    while True:
        try:
            data = os.read(fd, 1 << 20)
        except BlockingIOError:
            data = None
        if data == b"":  # the parent went away
            return
        now = time.monotonic()
        if data:
            buf += data
        for msg in _messages(buf) if data else ():
            if msg[:1] == b"C":
                for m in pacer.flush():
                    child.handle(m)
                outbox.send_bytes(json.dumps(child.close(pacer.stats()), default=str).encode())
                return
            pacer.add(msg, now)
        for m in pacer.due(time.monotonic()):
            child.handle(m)
        if data is None:
            nxt = pacer.next_due()
            wait = POLL_S if nxt is None else min(POLL_S, nxt - time.monotonic())
            if wait > 0:
                time.sleep(wait)


class OutputProcess(Sink):
    """The OSC, VMC and BVH sinks of a show, run in a child process (module docstring).

    specs : (kind, keyword arguments) per sink, kind ``"osc"`` / ``"vmc"`` / ``"bvh"``
        (the constructors' arguments: ``destinations``, ``rate_hz``, ``path`` ...)
    start_timeout_s : how long start-up may take (the child imports numpy and the sinks)
    """

    name = "outputs"
    paces = True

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
        head = _FRAME_HEAD.pack(
            b"F", frame.index, frame.t, frame.bar, frame.bar_phase, float(frame.due)
        )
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
            **{f"outputs_{k}": v for k, v in (r.get("paced") or {}).items()},
            **{k: v for k, v in (r.get("stats") or {}).items()},
        }
