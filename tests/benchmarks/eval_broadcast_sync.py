"""Broadcast mode: are sound and poses in sync? Measured through the PulseAudio null-sink
loopback (``l2d_null``, loaded by ``.ci/test``).

``l2d live MODEL --input click.wav --speed 1 --play --delay-bars L --osc 127.0.0.1:PORT``
plays a click track (a click every beat, the bar's first louder, on silence) into the null
sink, delayed by the broadcast delay, while

- a recorder process records the sink's monitor through PortAudio; each recorded sample
  is dated on the monotonic clock from PortAudio's ADC time of its callback (the stream
  clock mapped onto ``time.monotonic()`` at the callback) -- the time the null sink
  rendered it, i.e. when an audience would hear it;
- this process receives the OSC ``/l2d/pose`` frames and dates their arrival on the same
  monotonic clock.

For every click at audio time ``c`` (all on frame boundaries) the sync error is the
arrival of the pose frame stamped ``c`` minus the time the click was heard (positive:
the pose comes late). Target: within one frame (1 / fps) of each other.

    python -m tests.benchmarks.eval_broadcast_sync MODEL_DIR [--delay-bars 2]
        [--seconds 30] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from tests.support.pulse import SINK, pulse_ready, start_recorder

BEAT_S = 0.5
LEAD_IN_S = 1.0


def click_track(sr: int, seconds: float, meter: int) -> tuple[np.ndarray, np.ndarray]:
    """Clicks (3 ms noise bursts) every ``BEAT_S`` after ``LEAD_IN_S`` of silence, the
    bar's first one louder. Returns (samples, click times)."""
    rng = np.random.default_rng(0)
    y = np.zeros(int(seconds * sr), np.float32)
    times = np.arange(LEAD_IN_S, seconds - 0.5, BEAT_S)
    n = int(0.003 * sr)
    burst = (rng.uniform(-1, 1, n) * np.exp(-np.arange(n) / (0.001 * sr))).astype(np.float32)
    for k, t in enumerate(times):
        i = int(round(t * sr))
        y[i : i + n] += (0.9 if k % meter == 0 else 0.5) * burst
    return y, times


class PoseReceiver:
    """OSC receiver on 127.0.0.1: (arrival on the monotonic clock, frame index, stamp)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.frames: list[tuple[float, int, float]] = []
        self._stop = False
        self._th = threading.Thread(target=self._run, daemon=True)
        self._th.start()

    def _run(self) -> None:
        while not self._stop:
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            now = time.monotonic()
            p = pose_stamp(data)
            if p is not None:
                self.frames.append((now, *p))

    def close(self) -> None:
        self._stop = True
        self._th.join(timeout=2)
        self.sock.close()


def pose_stamp(data: bytes) -> tuple[int, float] | None:
    """(frame index, audio time) of the ``/l2d/pose`` message in an OSC datagram."""
    i = data.find(b"/l2d/pose\x00")
    if i < 0:
        return None
    j = i + 12  # "/l2d/pose" + NUL, padded to 4
    k = data.index(b"\x00", j)
    j = k + (4 - k % 4)  # the type tags, NUL-padded to 4
    idx, t = struct.unpack(">if", data[j : j + 8])
    return idx, t


def heard_times(rec: np.ndarray, meta: dict) -> tuple[np.ndarray, dict]:
    """Monotonic time of each recorded sample's first click onset (threshold crossings
    after 0.2 s of quiet) and how the samples were dated."""
    sr = meta["sr"]
    st = np.array(meta["stamps"], float)  # mono, wall, stream time, adc time, frames
    n0 = np.concatenate([[0.0], np.cumsum(st[:-1, 4])])
    if np.all(st[:, 3] > 0) and np.all(st[:, 2] > 0):
        first = st[:, 3] + (st[:, 0] - st[:, 2])  # ADC time on the monotonic clock
        how = "portaudio_adc_time"
    else:
        first = st[:, 0] - st[:, 4] / sr - meta["latency"]
        how = "callback_time_minus_latency"
    a = float(np.median(first - n0 / sr))
    loud = np.flatnonzero(np.abs(rec) > 0.1)
    onsets = [int(loud[0])] if loud.size else []
    for p, q in zip(loud[:-1], loud[1:], strict=True):
        if q - p > 0.2 * sr:
            onsets.append(int(q))
    jitter = float(np.percentile(np.abs(first - n0 / sr - a), 90))
    return a + np.array(onsets) / sr, {"dated_by": how, "dating_jitter_p90_ms": jitter * 1e3}


def sync_errors(
    heard: np.ndarray, clicks: np.ndarray, frames: list[tuple[float, int, float]], fps: float
) -> np.ndarray:
    """Per click: arrival of the pose frame stamped at the click minus when it was heard
    (the recorded onsets are the clicks in order; the first ones may be lost while the
    sink starts, so they are aligned on the last)."""
    arrival = {int(round(t * fps)): now for now, _, t in frames}
    n = min(len(heard), len(clicks))
    heard, clicks = heard[-n:], clicks[len(clicks) - n :]
    err = [
        arrival[int(round(c * fps))] - h
        for c, h in zip(clicks, heard, strict=True)
        if int(round(c * fps)) in arrival
    ]
    return np.array(err)


def measure(model: str, delay_bars: int, seconds: float, fps: float = 60.0) -> dict:
    """Run the loopback measurement; returns the figures and details."""
    import soundfile as sf

    from learn2dance.realtime.choreography.model import DanceModel

    m = DanceModel.load(model)
    sr = int(m.sample_rate)
    y, clicks = click_track(sr, seconds, m.meter)
    with tempfile.TemporaryDirectory() as tmp:
        wav, stats, rec = Path(tmp) / "click.wav", Path(tmp) / "stats.json", Path(tmp) / "rec"
        sf.write(wav, y, sr)
        rx = PoseReceiver()
        env = dict(os.environ, PULSE_SOURCE=f"{SINK}.monitor", PULSE_SINK=SINK)
        rec_s = seconds + 6.0 * max(1, delay_bars) + 6.0
        recorder = start_recorder(f"{SINK}.monitor", sr, rec_s, rec)
        try:
            cmd = live_command(model, replay_source(wav), delay_bars, rx.port, fps, stats)
            live = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
            if live.returncode != 0:
                raise RuntimeError(f"l2d live failed: {live.stderr[-2000:]}")
            recorder.communicate(timeout=rec_s + 60)
        finally:
            if recorder.poll() is None:
                recorder.kill()
            rx.close()
        st = json.loads(stats.read_text())
        meta = json.loads(Path(str(rec) + ".json").read_text())
        heard, dating = heard_times(np.load(str(rec) + ".npy"), meta)
    err = sync_errors(heard, clicks, rx.frames, fps)
    return {
        **error_figures(err, fps),
        "delay_bars": delay_bars,
        "delay_s": st["broadcast"]["delay_s"],
        "clicks": int(len(clicks)),
        "recorder": {**dating, "input_latency_ms": meta["latency"] * 1e3},
        "source": st["source"],
        "broadcast": st["broadcast"],
        "outputs": st.get("sinks", {}).get("outputs"),
        "sync_errors_ms": [round(float(e) * 1e3, 2) for e in err],
        "pose_frames_received": len(rx.frames),
    }


def live_command(
    model: str, source: list[str], delay_bars: int, port: int, fps: float, stats: Path
) -> list[str]:
    """``l2d live MODEL SOURCE... --delay-bars L --osc 127.0.0.1:PORT`` (headless, quiet,
    ``--stats``); ``source`` is the input and its playback options."""
    return [
        sys.executable,
        "-m",
        "learn2dance.realtime.cli.main",
        "live",
        model,
        *source,
        "--delay-bars",
        str(delay_bars),
        "--osc",
        f"127.0.0.1:{port}",
        "--fps",
        str(fps),
        "--headless",
        "--quiet",
        "--stats",
        str(stats),
    ]


def replay_source(wav: Path) -> list[str]:
    """The click track replayed at speed 1 and played to the null sink (``--play``)."""
    return ["--input", str(wav), "--speed", "1", "--play", "--device-out", "pulse"]


def sync_figures(delay_bars: int, r: dict, extra: list | None = None) -> list:
    """The record's figures of one run of :func:`measure`: the delay, ``extra`` figures,
    then the sync error's median, 90th percentile and max, the share within a frame."""
    from tests.benchmarks import record

    L, e = delay_bars, r["sync_error_ms"]
    return [
        record.figure(f"delay {L} bars: broadcast delay", r["delay_s"], "s"),
        *(extra or []),
        record.figure(f"delay {L} bars: sync error (pose - sound), median", e["median"], "ms"),
        record.figure(f"delay {L} bars: 90th percentile of abs(sync error)", e["p90_abs"], "ms"),
        record.figure(f"delay {L} bars: max abs(sync error)", e["max_abs"], "ms"),
        record.figure(f"delay {L} bars: clicks within one frame (16.7 ms)", r["within_one_frame"]),
        record.figure(f"delay {L} bars: clicks measured", r["clicks_matched"]),
    ]


def error_figures(err: np.ndarray, fps: float) -> dict:
    """The sync errors (s) summarised: median, 90th percentile and max of |error| (ms),
    the share within one frame."""
    a = np.abs(err)
    return {
        "fps": fps,
        "frame_ms": 1e3 / fps,
        "clicks_matched": int(err.size),
        "sync_error_ms": {
            "median": float(np.median(err) * 1e3) if err.size else None,
            "p90_abs": float(np.percentile(a, 90) * 1e3) if err.size else None,
            "max_abs": float(a.max() * 1e3) if err.size else None,
        },
        "within_one_frame": float(np.mean(a <= 1.0 / fps)) if err.size else None,
    }


def main(argv: list[str] | None = None) -> int:
    from tests.benchmarks import record

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("model")
    ap.add_argument("--delay-bars", default="0,2", help="comma-separated (0 = no delay)")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    why = pulse_ready()
    if why:
        print(f"eval_broadcast_sync: {why}", file=sys.stderr)
        return 1
    runs = {}
    figs = []
    for L in (int(x) for x in a.delay_bars.split(",")):
        r = runs[f"delay_{L}"] = measure(a.model, L, a.seconds)
        print(json.dumps(r, indent=1))
        figs += sync_figures(L, r)
    if a.json:
        record.write(
            a.json,
            "tests.benchmarks.eval_broadcast_sync",
            "Broadcast mode: sound and poses through the null-sink loopback",
            figs,
            runs,
            argv=argv,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
