"""The hostile show: ``l2d live`` (the real command, in its own process, paced in real
time) against a scripted session of malformed packets, floods, documented messages at
odd times and out-of-range values, sent over real UDP to its ``--control`` port, while
its ``--osc`` pose stream is received and timed.

The session (seconds of show time, after the engine's first block):

====  =====================================================================================
 t    what is sent
====  =====================================================================================
 2    documented messages as artists' tools send them (floats, 1.0 / 0.0 buttons, patterns)
 4    out-of-range values: /l2d/lag -1, 65, 10**9, 2**63-1 (int64), /l2d/tempo 500, nan,
      /l2d/seed 2**40, /l2d/accent 1.0, /l2d/meter 7, a 200-character figure
 6    malformed datagrams: the -4-size bundle, lying sizes, 6-deep bundles, 100-message
      bundles, 60 KB datagrams, 40-wildcard patterns, ``--n-random`` random byte strings
10    the control flood: ``--flood`` /l2d/mode messages in ``--flood-s`` seconds
15    /l2d/lag 5 (issue 23: ended the show), 100 /l2d/status queries
25    /l2d/lag 64, /l2d/pause 1.0, 0.0 (release), /l2d/resume 1.0
30    /l2d/lag 1000000000 (refused), then /l2d/stop 1.0: the show must end by itself
====  =====================================================================================

Reports: exit code, tracebacks on stderr, a hang (no exit ``--grace-s`` after the stop),
the engine's worst block and p99 (``--stats``), the pose stream's rate over the whole
show and during the flood (frames received per second of wall time), and the control
accounting: datagrams sent vs received + kernel-dropped, ``accepted + rejected ==
datagrams``, status replies.

    python -m tests.benchmarks.hostile_show [--model DIR] [--code CHECKOUT] [--json OUT]

Without ``--model`` a small demo model is trained once into ``--cache`` (about a minute).
"""

from __future__ import annotations

import argparse
import json
import random
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from tests.benchmarks import record
from tests.benchmarks.checkout import code_env

REPO = Path(__file__).resolve().parents[2]


def _pad(b: bytes) -> bytes:
    b += b"\x00"
    return b + b"\x00" * (-len(b) % 4)


def msg(address: str, *args: object) -> bytes:
    """An OSC message, encoded by hand (any type a sender may send)."""
    tags, data = ",", b""
    for a in args:
        if isinstance(a, bool):
            tags += "T" if a else "F"
        elif isinstance(a, int):
            if -(2**31) <= a < 2**31:
                tags, data = tags + "i", data + struct.pack(">i", a)
            else:
                tags, data = tags + "h", data + struct.pack(">q", a)
        elif isinstance(a, float):
            tags, data = tags + "f", data + struct.pack(">f", a)
        else:
            tags, data = tags + "s", data + _pad(str(a).encode())
    return _pad(address.encode()) + _pad(tags.encode()) + data


def bundle(*elems: bytes, sizes: list[int] | None = None) -> bytes:
    out = b"#bundle\x00" + b"\x00" * 7 + b"\x01"
    for i, e in enumerate(elems):
        n = len(e) if sizes is None else sizes[i]
        out += struct.pack(">i", n) + e
    return out


def documented() -> list[bytes]:
    return [
        msg("/l2d/lag", 2.0),
        msg("/l2d/meter", 3.0),
        msg("/l2d/mode", "likely"),
        msg("/l2d/pause", 1.0),
        msg("/l2d/pause", 0.0),
        msg("/l2d/resume", 1.0),
        msg("/l2d/{mode}", "best"),
        msg("/l2d/s?ed", 7),
        bundle(msg("/l2d/tempo", 124.0), msg("/l2d/accent", 0.3)),
        msg("/l2d/skeleton/get", 1.0),
        msg("/l2d/meter", 4),
    ]


def out_of_range() -> list[bytes]:
    return [
        msg("/l2d/lag", -1),
        msg("/l2d/lag", 65),
        msg("/l2d/lag", 10**9),
        msg("/l2d/lag", 2**63 - 1),
        msg("/l2d/tempo", 500.0),
        msg("/l2d/tempo", float("nan")),
        msg("/l2d/seed", 2**40),
        msg("/l2d/accent", 1.0),
        msg("/l2d/meter", 7),
        msg("/l2d/figure", "x" * 200),
        msg("/l2d/mode", "fastest"),
    ]


def malformed(n_random: int, rng: random.Random, minus4: bool = True) -> list[bytes]:
    deep = msg("/l2d/pause")
    for _ in range(6):
        deep = bundle(deep)
    out = [bundle(msg("/l2d/stop"), sizes=[-4])] if minus4 else []  # python-osc looped
    out += [
        bundle(msg("/l2d/stop"), sizes=[10**6]),
        bundle(msg("/l2d/stop"), sizes=[3]),
        deep,
        bundle(*[msg("/l2d/seed", i) for i in range(100)]),
        msg("/l2d/figure", "y" * 60_000),
        msg("/" + "*" * 40, 1.0),
        b"",
        b"\x00" * 16,
    ]
    for _ in range(n_random):
        k = rng.randrange(1, 200)
        out.append(bytes(rng.randrange(256) for _ in range(k)))
    return out


class PoseCounter:
    """Receive the --osc stream; wall time of each datagram holding /l2d/pose."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.times: list[float] = []
        self._stop = threading.Event()
        self.th = threading.Thread(target=self._run, daemon=True)
        self.th.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except OSError:
                continue
            if b"/l2d/pose" in data:
                self.times.append(time.perf_counter())

    def stop(self) -> None:
        self._stop.set()
        self.th.join(2)
        self.sock.close()


class Session:
    """Send the scripted session to 127.0.0.1:port; count what was sent."""

    def __init__(self, port: int, args: argparse.Namespace) -> None:
        self.port, self.args = port, args
        self.sent = 0
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        self.reply = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.reply.bind(("127.0.0.1", 0))
        self.reply.settimeout(0.05)
        self.replies = 0
        self.flood_window: tuple[float, float] = (0.0, 0.0)
        self.log: list[str] = []

    def send(self, data: bytes, sock: socket.socket | None = None) -> None:
        try:
            (sock or self.sock).sendto(data, ("127.0.0.1", self.port))
            self.sent += 1
        except OSError as e:  # a datagram the local stack refused (too big): not sent
            self.log.append(f"not sent ({len(data)} bytes): {e}")

    def at(self, t0: float, t: float) -> None:
        time.sleep(max(0.0, t0 + t - time.perf_counter()))

    def run(self, t0: float) -> None:
        a, rng = self.args, random.Random(0)
        self.at(t0, 2)
        for d in documented():
            self.send(d)
        self.at(t0, 4)
        for d in out_of_range():
            self.send(d)
        self.at(t0, 6)
        for d in malformed(a.n_random, rng, not a.no_minus4):
            self.send(d)
        self.at(t0, 10)
        self._flood(msg("/l2d/mode", "exchangeable"), a.flood, a.flood_s)
        self.at(t0, 15)
        self.send(msg("/l2d/lag", 5.0))
        for _ in range(100):
            self.send(msg("/l2d/status"), self.reply)
        self._collect_replies(1.0)
        self.at(t0, 25)
        for d in (msg("/l2d/lag", 64), msg("/l2d/pause", 1.0), msg("/l2d/pause", 0.0)):
            self.send(d)
        self.send(msg("/l2d/resume", 1.0))
        self.at(t0, 30)
        self.send(msg("/l2d/lag", 1_000_000_000))
        self.send(msg("/l2d/stop", 1.0))

    def _flood(self, data: bytes, n: int, seconds: float) -> None:
        start = time.perf_counter()
        for i in range(n):
            due = start + seconds * i / n
            now = time.perf_counter()
            if due > now:
                time.sleep(due - now)
            self.send(data)
        self.flood_window = (start, time.perf_counter())

    def _collect_replies(self, seconds: float) -> None:
        end = time.perf_counter() + seconds
        while time.perf_counter() < end:
            try:
                data = self.reply.recv(4096)
            except OSError:
                continue
            self.replies += data.startswith(b"/l2d/status")


def demo_model(cache: Path) -> Path:
    """A small demo model with figure models (trained once into ``cache``)."""
    model = cache / "model"
    if (model / "model.json").is_file():
        return model
    corpus = cache / "corpus"
    l2d = [sys.executable, "-m", "learn2dance.realtime.cli"]
    subprocess.run([*l2d, "corpus", "demo", str(corpus), "--pieces", "3"], check=True)
    train = ["train", str(corpus), "-o", str(model), "--iter", "3", "--states", "3"]
    subprocess.run([*l2d, *train, "--mix", "1", "--k-max", "4"], check=True)
    return model


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def run_show(model: Path, audio: Path, work: Path, args: argparse.Namespace) -> dict:
    port = free_port()
    poses = PoseCounter()
    stats = work / "hostile_stats.json"
    stats.unlink(missing_ok=True)  # no stale stats from an earlier run
    cmd = [sys.executable, "-m", "learn2dance.realtime.cli", "live", str(model)]
    cmd += ["--input", str(audio), "--speed", "1", "--headless", "--quiet"]
    cmd += ["--control", f"127.0.0.1:{port}", "--osc", f"127.0.0.1:{poses.port}"]
    cmd += ["--stats", str(stats)]
    env = code_env(args.code, work)
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, env=env)
    t_wait = time.perf_counter()
    while not poses.times and time.perf_counter() - t_wait < 60 and proc.poll() is None:
        time.sleep(0.01)
    sess = Session(port, args)
    t0 = time.perf_counter()
    sess.run(t0)
    t_stop = time.perf_counter()
    hang = False
    try:
        _, err = proc.communicate(timeout=args.grace_s)
    except subprocess.TimeoutExpired:
        hang = True
        proc.kill()
        _, err = proc.communicate()
    t_end = time.perf_counter()
    poses.stop()
    st = json.loads(stats.read_text()) if stats.is_file() else {}
    return summarise(proc.returncode, err, hang, st, sess, poses, (t0, t_stop, t_end))


def _rate(times: np.ndarray, a: float, b: float) -> float | None:
    sel = times[(times >= a) & (times < b)]
    return float(sel.size / (b - a)) if b > a else None


def summarise(rc, err, hang, st, sess, poses, times) -> dict:  # noqa: ANN001
    t0, t_stop, t_end = times
    cs = st.get("control_server", {})
    pt = np.array(poses.times)
    fa, fb = sess.flood_window
    gaps = np.diff(pt[(pt >= t0) & (pt <= t_stop)]) if pt.size > 1 else np.zeros(0)
    return {
        "exit_code": rc,
        "tracebacks": err.count("Traceback"),
        "hang": hang,
        "stop_to_exit_s": round(t_end - t_stop, 3),
        "audio_seconds": st.get("audio_seconds"),
        "block_ms": st.get("block_ms"),
        "fps": st.get("fps"),
        "pose_rate_show_hz": _rate(pt, t0, t_stop),
        "pose_rate_flood_hz": _rate(pt, fa, fb),
        "pose_max_gap_ms": float(gaps.max() * 1e3) if gaps.size else None,
        "datagrams_sent": sess.sent,
        "datagrams_received": cs.get("datagrams"),
        "kernel_dropped": cs.get("kernel_dropped"),
        "accepted": cs.get("accepted"),
        "rejected": cs.get("rejected"),
        "accounting_holds": cs.get("accepted", -1) + cs.get("rejected", -1) == cs.get("datagrams"),
        "sent_equals_received_plus_dropped": sess.sent
        == (cs.get("datagrams", 0) + cs.get("kernel_dropped", 0)),
        "by_reason": {k: v for k, v in cs.items() if isinstance(v, int)},
        "messages": cs.get("messages"),
        "status_replies_received": sess.replies,
        "engine_control": st.get("control_messages"),
        "decoder": st.get("decoder"),
        "not_sent": sess.log,
        "stderr_tail": err[-1500:],
    }


def table(before: Path, after: Path) -> str:
    """Markdown: the figures of a before and an after record side by side."""
    b = {f["name"]: f for f in json.loads(before.read_text())["figures"]}
    rows = ["| figure | before (main) | after |", "|---|---|---|"]
    for f in json.loads(after.read_text())["figures"]:
        was = b.get(f["name"], {})
        rows.append(f"| {f['name']} | {_text(was)} | {_text(f)} |")
    return "\n".join(rows) + "\n"


def _text(f: dict) -> str:
    v = f.get("value")
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return f"{v} {f['unit']}" if f.get("unit") else str(v)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--code", type=Path, help="run another checkout's l2d (e.g. main's)")
    ap.add_argument("--model", type=Path, help="model directory (default: a small demo model)")
    ap.add_argument("--audio", type=Path, help="music (default: a piece of the model's corpus)")
    ap.add_argument("--cache", type=Path, default=REPO / ".cache" / "hostile_show")
    ap.add_argument("--flood", type=int, default=20_000, help="flood messages (default 20000)")
    ap.add_argument("--flood-s", type=float, default=2.0, help="flood duration (default 2 s)")
    ap.add_argument("--n-random", type=int, default=2000, help="random datagrams (default 2000)")
    ap.add_argument(
        "--no-minus4",
        action="store_true",
        help="leave the -4-size bundle out (on main it disables the control port for good, "
        "so the flood after it measures nothing)",
    )
    ap.add_argument("--grace-s", type=float, default=15.0, help="hang if no exit by then")
    ap.add_argument("--json", help="write the record here")
    ap.add_argument("--table", nargs=2, type=Path, metavar=("BEFORE", "AFTER"))
    args = ap.parse_args(argv)
    if args.table:
        print(table(*args.table), end="")
        return 0
    args.cache.mkdir(parents=True, exist_ok=True)
    model = args.model or demo_model(args.cache)
    audio = args.audio or sorted((args.cache / "corpus" / "pieces").glob("*/audio.wav"))[0]
    out = run_show(model, audio, args.cache, args)
    print(json.dumps({k: v for k, v in out.items() if k != "stderr_tail"}, indent=1))
    bm = out["block_ms"] or {}
    ok = (
        out["exit_code"] == 0
        and out["tracebacks"] == 0
        and not out["hang"]
        and out["accounting_holds"]
        and (bm.get("max") or 1e9) <= 50.0
    )
    if args.json:
        figs = [
            record.figure("exit code", out["exit_code"]),
            record.figure("tracebacks", out["tracebacks"]),
            record.figure("hang", out["hang"]),
            record.figure("engine worst block", bm.get("max"), "ms"),
            record.figure("engine block p99", bm.get("p99"), "ms"),
            record.figure("pose stream rate, whole show", out["pose_rate_show_hz"], "Hz"),
            record.figure("pose stream rate, during the flood", out["pose_rate_flood_hz"], "Hz"),
            record.figure("pose stream longest gap", out["pose_max_gap_ms"], "ms"),
            record.figure("datagrams sent", out["datagrams_sent"]),
            record.figure("datagrams received", out["datagrams_received"]),
            record.figure("datagrams dropped by the kernel", out["kernel_dropped"]),
            record.figure("accepted", out["accepted"]),
            record.figure("rejected", out["rejected"]),
            record.figure("accepted + rejected == received", out["accounting_holds"]),
            record.figure("/l2d/status replies (of 100)", out["status_replies_received"]),
        ]
        record.write(args.json, "tests.benchmarks.hostile_show", "The hostile show", figs, out)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
