"""OSC out: pure builders (pose -> bytes) for our ``/l2d`` namespace, a non-blocking UDP
sender with several destinations, and :class:`OscSink` for the live engine.

Wire format: OSC 1.0 (big-endian int32 ``i`` / float32 ``f``, NUL-terminated strings
padded to 4 bytes), one **bundle per pose frame** with time tag 1 ("immediately").

The ``/l2d`` namespace (also in ``docs/outputs.md``)
----------------------------------------------------
====================  ======================  ===========================================
address               types                   meaning
====================  ======================  ===========================================
``/l2d/pose``         ``i f`` + 4J x ``f``    frame index, audio time (s), then per joint
                                              in skeleton order the **local** rotation
                                              (relative to the parent) as a unit
                                              quaternion **(w, x, y, z)**, right-handed
                                              y-up frame, dancer faces +z (kinematics
                                              glossary), ``w >= 0``
``/l2d/root``         ``f f f``               root (hips) position x, y, z in **metres**
``/l2d/beat``         ``i f i``               beat index, audio time (s), position in the
                                              bar (1 = downbeat)
``/l2d/bar``          ``i f s s``             bar index, audio time (s), figure label,
                                              next figure label ("" if unknown)
``/l2d/tempo``        ``f``                   tempo in BPM (sent with every beat)
``/l2d/skeleton``     ``i`` + J x ``s i f f f``  joint count, then per joint: name,
                                              parent index (-1 for the root), rest offset
                                              from the parent x, y, z in metres
====================  ======================  ===========================================

``/l2d/pose`` and ``/l2d/root`` travel together in the frame's bundle; ``/l2d/beat`` +
``/l2d/tempo`` and ``/l2d/bar`` go out as their own bundles the moment they happen.
``/l2d/skeleton`` is sent at start, every ``skeleton_every_s`` seconds of audio time,
and whenever any OSC message to ``/l2d/skeleton`` (e.g. ``/l2d/skeleton/get``) reaches
the sender's socket (reply to the asker and to every destination).
"""

from __future__ import annotations

import socket
import struct
from collections.abc import Iterable, Sequence

import numpy as np

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo, Sink
from learn2dance.realtime.errors import ParameterError
from learn2dance.realtime.motion.kinematics import Skeleton, local_matrices, matrix_to_quat
from learn2dance.realtime.outputs.datagrams import (
    BUNDLE_HEAD_BYTES,
    MAX_DATAGRAM_BYTES,
    PackedBundles,
    SlottedMessage,
)
from learn2dance.realtime.outputs.humanoid import metres_per_unit
from learn2dance.realtime.outputs.local_quats import shared_local_quaternions

#: time tag meaning "immediately" (OSC 1.0)
IMMEDIATE = 1

_BUNDLE_HEAD = b"#bundle\x00"

# ----------------------------------------------------------------------------- encoding


def osc_string(s: str) -> bytes:
    """OSC-string: UTF-8 bytes, a NUL, padded with NULs to a multiple of 4."""
    b = s.encode("utf-8")
    if b"\x00" in b:
        raise ParameterError(f"OSC strings cannot contain NUL: {s!r}")
    return b + b"\x00" * (4 - len(b) % 4)


def osc_message(address: str, types: str, args: Sequence) -> bytes:
    """One OSC message. ``types`` is the type-tag string without the comma, one of
    ``i`` (int32), ``f`` (float32), ``d`` (float64), ``s`` (string) per argument."""
    if not address.startswith("/"):
        raise ParameterError(f"OSC address must start with '/', got {address!r}")
    if len(types) != len(args):
        raise ParameterError(f"{address}: {len(types)} type tags for {len(args)} arguments")
    out = [osc_string(address), osc_string("," + types)]
    run_fmt, run_vals = "", []
    for t, a in zip(types, args, strict=True):
        if t in "ifd":
            run_fmt += t
            run_vals.append(int(a) if t == "i" else float(a))
        elif t == "s":
            if run_fmt:
                out.append(struct.pack(">" + run_fmt, *run_vals))
                run_fmt, run_vals = "", []
            out.append(osc_string(str(a)))
        else:
            raise ParameterError(f"{address}: unsupported OSC type tag {t!r}")
    if run_fmt:
        out.append(struct.pack(">" + run_fmt, *run_vals))
    return b"".join(out)


def osc_bundle(messages: Iterable[bytes], timetag: int = IMMEDIATE) -> bytes:
    """An OSC bundle of already-encoded messages (or bundles)."""
    parts = [_BUNDLE_HEAD, struct.pack(">Q", timetag)]
    for m in messages:
        parts.append(struct.pack(">i", len(m)))
        parts.append(m)
    return b"".join(parts)


# ----------------------------------------------------------------------------- /l2d builders

_POSE_ADDR = osc_string("/l2d/pose")
_ROOT_HEAD = osc_string("/l2d/root") + osc_string(",fff")


def pose_message(index: int, t: float, quats_wxyz: np.ndarray) -> bytes:
    """``/l2d/pose``: frame index, audio time (s), then (J, 4) local quaternions (w,x,y,z)."""
    q = np.asarray(quats_wxyz, dtype=">f4").reshape(-1)
    tags = osc_string(",if" + "f" * q.size)
    return _POSE_ADDR + tags + struct.pack(">if", int(index), float(t)) + q.tobytes()


def root_message(pos_m: np.ndarray) -> bytes:
    """``/l2d/root``: root position x, y, z in metres."""
    p = np.asarray(pos_m, float).reshape(3)
    return _ROOT_HEAD + struct.pack(">fff", *p)


def beat_message(index: int, t: float, position: int) -> bytes:
    """``/l2d/beat``: beat index, audio time (s), position in the bar (1 = downbeat)."""
    return osc_message("/l2d/beat", "ifi", [index, t, position])


def bar_message(index: int, t: float, label: str, next_label: str = "") -> bytes:
    """``/l2d/bar``: bar index, audio time (s), figure label, next figure label."""
    return osc_message("/l2d/bar", "ifss", [index, t, label, next_label])


def tempo_message(bpm: float) -> bytes:
    """``/l2d/tempo``: tempo in beats per minute."""
    return osc_message("/l2d/tempo", "f", [bpm])


def skeleton_message(skel: Skeleton, metres_per_unit: float) -> bytes:
    """``/l2d/skeleton``: J, then per joint name, parent, rest offset x y z (metres)."""
    types = "i" + "sifff" * skel.n_joints
    args: list = [skel.n_joints]
    for n, p, o in zip(skel.names, skel.parents, skel.offsets, strict=True):
        args += [n, int(p), *(np.asarray(o, float) * metres_per_unit)]
    return osc_message("/l2d/skeleton", types, args)


def local_quaternions(skel: Skeleton, angles_deg: np.ndarray) -> np.ndarray:
    """Local joint rotations (J, 4) as (w, x, y, z), w >= 0, from angles (J, 3) degrees."""
    ang = np.asarray(angles_deg, float).reshape(1, skel.n_joints, 3)
    return matrix_to_quat(local_matrices(skel, ang)[0])


def frame_bundle(skel: Skeleton, frame: PoseFrame, metres_per_unit: float) -> bytes:
    """The bundle for one pose frame: ``/l2d/pose`` + ``/l2d/root``."""
    q = local_quaternions(skel, frame.angles)
    root = (np.asarray(frame.root_pos, float) + skel.offsets[0]) * metres_per_unit
    return osc_bundle([pose_message(frame.index, frame.t, q), root_message(root)])


# ----------------------------------------------------------------------------- network size


def skeleton_datagrams(
    skel: Skeleton, metres_per_unit: float, limit: int = MAX_DATAGRAM_BYTES
) -> list[bytes]:
    """``/l2d/skeleton`` as bundles of at most ``limit`` bytes: one message when it fits,
    else ``/l2d/skeleton/part`` messages ``i i i`` + k x ``s i f f f`` (joint count, first
    joint, joints in this part, then the joints as in ``/l2d/skeleton``)."""
    whole = osc_bundle([skeleton_message(skel, metres_per_unit)])
    if len(whole) <= limit:
        return [whole]
    out, first = [], 0
    rows = [
        [n, int(p), *(np.asarray(o, float) * metres_per_unit)]
        for n, p, o in zip(skel.names, skel.parents, skel.offsets, strict=True)
    ]
    while first < skel.n_joints:
        k = 1
        while first + k < skel.n_joints and len(_skeleton_part(skel, rows, first, k + 1)) <= limit:
            k += 1
        part = _skeleton_part(skel, rows, first, k)
        if len(part) > limit:
            raise ParameterError(
                f"/l2d/skeleton: joint {skel.names[first]!r} alone exceeds {limit} bytes"
            )
        out.append(part)
        first += k
    return out


def _skeleton_part(skel: Skeleton, rows: list[list], first: int, k: int) -> bytes:
    args = [skel.n_joints, first, k] + [a for r in rows[first : first + k] for a in r]
    return osc_bundle([osc_message("/l2d/skeleton/part", "iii" + "sifff" * k, args)])


class OscPoseEncoder:
    """The ``/l2d/pose`` + ``/l2d/root`` datagrams of a frame at network size
    (:mod:`.datagrams`): one bundle as :func:`frame_bundle` makes (tested) when it fits
    ``limit`` bytes (skeletons up to ~65 joints), else the rotations go as
    ``/l2d/pose/part`` messages ``i i i f`` + 4k x ``f`` (first joint, joints in this
    part, frame index, audio time, then their quaternions), packed with ``/l2d/root``
    into as few bundles as fit. The quaternions come from
    :class:`~.local_quats.LocalQuaternions` (shared with the VMC sink)."""

    def __init__(self, skel: Skeleton, metres_per_unit: float, limit: int = MAX_DATAGRAM_BYTES):
        self.skeleton = skel
        self.scale = float(metres_per_unit)
        self.local = shared_local_quaternions(skel)
        n = skel.n_joints
        pose = SlottedMessage(_POSE_ADDR + osc_string(",if" + "f" * 4 * n), "if" + "f" * 4 * n)
        root = SlottedMessage(_ROOT_HEAD, "fff")
        self.split = BUNDLE_HEAD_BYTES + 8 + pose.size + root.size > limit
        if not self.split:
            msgs, self._parts = [pose, root], [(0, n)]
        else:
            self._parts = self._part_ranges(n, limit)
            msgs = [self._part_message(a, k) for a, k in self._parts] + [root]
        self.packed = PackedBundles(msgs, limit=limit)
        self._values = np.zeros(self.packed.n_values)

    @staticmethod
    def _part_message(first: int, k: int) -> SlottedMessage:
        head = osc_string("/l2d/pose/part") + osc_string(",iiif" + "f" * 4 * k)
        return SlottedMessage(head + struct.pack(">ii", first, k), "if" + "f" * 4 * k)

    def _part_ranges(self, n: int, limit: int) -> list[tuple[int, int]]:
        out, first = [], 0
        room = limit - BUNDLE_HEAD_BYTES - 4
        while first < n:
            k = n - first
            while k > 1 and self._part_message(first, k).size > room:
                k -= 1
            out.append((first, k))
            first += k
        return out

    def datagrams(
        self, index: int, t: float, root_pos: np.ndarray, angles: np.ndarray, *, shared=False
    ) -> list[bytes]:
        """The datagrams of pose frame ``index`` at audio time ``t`` (root_pos (3,) skeleton
        units, angles (J, 3) degrees); ``shared``: the quaternions may be those another
        sink computed for the same frame (index, t, angles array)."""
        q = self.local(angles, (index, t) if shared else None).reshape(-1)
        v, pos = self._values, 0
        for first, k in self._parts:
            v[pos], v[pos + 1] = index, t
            v[pos + 2 : pos + 2 + 4 * k] = q[4 * first : 4 * (first + k)]
            pos += 2 + 4 * k
        off = self.skeleton.offsets[0]
        v[pos : pos + 3] = (np.asarray(root_pos, float).reshape(3) + off) * self.scale
        return self.packed.fill(v)


# ----------------------------------------------------------------------------- transport


def parse_destination(
    spec: str | tuple[str, int], default_port: int, what: str = "OSC destination"
) -> tuple[str, int]:
    """``"host:port"``, ``"host"`` (the default port), ``":port"`` or ``"port"`` (on
    127.0.0.1), or a (host, port) tuple -> (host, port). ``what`` names the option in
    the error."""
    if isinstance(spec, tuple):
        host, port = spec
    else:
        text = spec.strip()
        host, sep, port_s = text.rpartition(":")
        if not sep:
            host, port_s = (text, "") if not text.isdigit() else ("", text)
        host = host or "127.0.0.1"
        try:
            port = int(port_s) if port_s else default_port
        except ValueError:
            raise ParameterError(f"{what} {spec!r}: port must be an integer") from None
    if not 0 < int(port) < 65536:
        raise ParameterError(f"{what} {spec!r}: port must be 1-65535")
    return str(host), int(port)


class UdpSender:
    """Non-blocking UDP datagrams to several destinations.

    Addresses are resolved once here (never on the engine's path). ``send`` never
    waits: a full socket buffer drops the datagram (``dropped``), and errors such as an
    unreachable network or a refused port are counted (``errors``), never raised.

    Parameters
    ----------
    destinations : list of "host:port" strings or (host, port) tuples
    default_port : port for destinations given without one
    bind : optional (host, port) to bind, so receivers can send requests to a known port
    sock : an injected socket-like object (tests); it needs ``sendto`` / ``recvfrom``
    """

    def __init__(
        self,
        destinations: Sequence[str | tuple[str, int]],
        *,
        default_port: int,
        bind: tuple[str, int] | None = None,
        sock=None,
    ) -> None:
        if not destinations:
            raise ParameterError("UdpSender: give at least one destination")
        self.destinations: list[tuple[str, int]] = []
        for d in destinations:
            host, port = parse_destination(d, default_port)
            try:
                info = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
            except socket.gaierror as e:
                raise ParameterError(f"OSC destination {host}:{port}: cannot resolve ({e})") from e
            self.destinations.append(info[0][4][:2])
        if sock is None:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sock.setblocking(False)
            if bind is not None:
                sock.bind(bind)
        self.sock = sock
        self.packets = 0
        self.bytes = 0
        self.max_bytes = 0
        self.dropped = 0
        self.errors = 0

    def send(self, data: bytes, extra: Sequence[tuple[str, int]] = ()) -> None:
        """Send ``data`` to every destination (and ``extra`` addresses), never blocking."""
        self.send_many((data,), extra)

    def send_many(self, datagrams: Sequence[bytes], extra: Sequence[tuple[str, int]] = ()) -> None:
        """Send each of ``datagrams``, in order, to every destination (and ``extra``)."""
        sendto = self.sock.sendto
        for dest in (*self.destinations, *extra) if extra else self.destinations:
            for data in datagrams:
                try:
                    sendto(data, dest)
                    self.packets += 1
                    self.bytes += len(data)
                    if len(data) > self.max_bytes:
                        self.max_bytes = len(data)
                except BlockingIOError:
                    self.dropped += 1
                except OSError:
                    self.errors += 1

    def poll(self, max_packets: int = 16) -> list[tuple[bytes, tuple[str, int]]]:
        """Datagrams that arrived on the sender's socket (requests), without waiting."""
        out = []
        for _ in range(max_packets):
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. an error reported from an earlier datagram
                self.errors += 1
                break
            out.append((data, addr))
        return out

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


def osc_address(data: bytes) -> str:
    """The address of an OSC message (or the first message of a bundle); "" if malformed."""
    if data.startswith(_BUNDLE_HEAD):
        if len(data) < 20:
            return ""
        n = struct.unpack(">i", data[16:20])[0]
        return osc_address(data[20 : 20 + n])
    end = data.find(b"\x00")
    return data[:end].decode("utf-8", "replace") if end > 0 and data[:1] == b"/" else ""


class FrameRate:
    """Decimates a pose stream to ``rate_hz`` by audio time (None or <= 0: every frame)."""

    def __init__(self, rate_hz: float | None) -> None:
        self.period = 1.0 / rate_hz if rate_hz and rate_hz > 0 else 0.0
        self.next_t: float | None = None

    def due(self, t: float) -> bool:
        if self.period == 0.0:
            return True
        if self.next_t is None or t >= self.next_t - 1e-9:
            base = t if self.next_t is None or t - self.next_t > self.period else self.next_t
            self.next_t = base + self.period
            return True
        return False


# ----------------------------------------------------------------------------- sink


class OscSink(Sink):
    """Streams the show in the ``/l2d`` namespace (module docstring) over UDP.

    Parameters
    ----------
    destinations : "host:port" strings (default port 9000); several receivers at once
    rate_hz : pose bundles per second of audio time (None: every pose frame)
    skeleton_every_s : resend ``/l2d/skeleton`` this often (audio seconds; 0 = only at
        start and on request)
    bind : optional (host, port) for the sender's socket (where requests arrive)
    sock : injected socket (tests)
    """

    name = "osc"
    default_port = 9000

    def __init__(
        self,
        destinations: Sequence[str | tuple[str, int]] = ("127.0.0.1:9000",),
        *,
        rate_hz: float | None = None,
        skeleton_every_s: float = 5.0,
        bind: tuple[str, int] | None = None,
        max_datagram: int = MAX_DATAGRAM_BYTES,
        sock=None,
    ) -> None:
        self.sender = UdpSender(destinations, default_port=self.default_port, bind=bind, sock=sock)
        self.rate = FrameRate(rate_hz)
        self.skeleton_every_s = float(skeleton_every_s)
        self.max_datagram = int(max_datagram)
        self.skeleton: Skeleton | None = None
        self.scale = 1.0
        self.encoder: OscPoseEncoder | None = None
        self._skel_msgs: list[bytes] = []
        self._next_poll_t = 0.0
        self._last_skel_t = 0.0
        self.frames_sent = 0
        self.frames_skipped = 0
        self.events_sent = 0
        self.requests = 0

    def start(self, info: ShowInfo) -> None:
        self.skeleton = info.skeleton
        self.scale = metres_per_unit(info.skeleton)
        self.encoder = OscPoseEncoder(info.skeleton, self.scale, self.max_datagram)
        self._skel_msgs = skeleton_datagrams(info.skeleton, self.scale, self.max_datagram)
        self.send_skeleton()
        self._last_skel_t = 0.0

    def send_skeleton(self, extra: Sequence[tuple[str, int]] = ()) -> None:
        """Send ``/l2d/skeleton`` now (to every destination and ``extra``)."""
        if self._skel_msgs:
            self.sender.send_many(self._skel_msgs, extra)

    def _serve_requests(self) -> None:
        for data, addr in self.sender.poll():
            if osc_address(data).startswith("/l2d/skeleton"):
                self.requests += 1
                self.send_skeleton(extra=[addr] if addr not in self.sender.destinations else [])

    def on_beat(self, beat: BeatInfo) -> None:
        msgs = [beat_message(beat.index, beat.t, beat.position)]
        if beat.tempo_bpm > 0:
            msgs.append(tempo_message(beat.tempo_bpm))
        self.sender.send(osc_bundle(msgs))
        self.events_sent += 1

    def on_bar(self, bar: BarInfo) -> None:
        self.sender.send(osc_bundle([bar_message(bar.index, bar.t, bar.label, bar.next_label)]))
        self.events_sent += 1

    def on_frame(self, frame: PoseFrame) -> None:
        if self.encoder is None:
            raise ParameterError("OscSink.on_frame before start()")
        if frame.t >= self._next_poll_t:  # requests: looked for every 0.1 s of audio
            self._next_poll_t = frame.t + 0.1
            self._serve_requests()
        if self.skeleton_every_s > 0 and frame.t - self._last_skel_t >= self.skeleton_every_s:
            self.send_skeleton()
            self._last_skel_t = frame.t
        if not self.rate.due(frame.t):
            self.frames_skipped += 1
            return
        self.sender.send_many(
            self.encoder.datagrams(frame.index, frame.t, frame.root_pos, frame.angles, shared=True)
        )
        self.frames_sent += 1

    def close(self) -> None:
        self.sender.close()

    def stats(self) -> dict:
        s = self.sender
        return {
            f"{self.name}_frames_sent": self.frames_sent,
            f"{self.name}_frames_skipped": self.frames_skipped,
            f"{self.name}_events_sent": self.events_sent,
            f"{self.name}_packets": s.packets,
            f"{self.name}_bytes": s.bytes,
            f"{self.name}_max_datagram_bytes": s.max_bytes,
            f"{self.name}_rate_hz": None if self.rate.period == 0 else 1.0 / self.rate.period,
            f"{self.name}_dropped": s.dropped,
            f"{self.name}_errors": s.errors,
            f"{self.name}_skeleton_requests": self.requests,
            "messages": s.packets,  # datagrams sent (bundles), summed by the engine
        }
