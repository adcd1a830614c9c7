"""The PulseAudio null-sink loopback the device tests and benchmarks use (``.ci/test``
loads the sink ``l2d_null``): what is played into it can be recorded from its monitor
``l2d_null.monitor`` through PortAudio's ALSA ``pulse`` device (``PULSE_SINK`` /
``PULSE_SOURCE`` select them; set in a child process, PortAudio reads them when it opens
a stream)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

SINK = "l2d_null"
#: a second null sink (the pass-through's output in its tests), loaded by the tests
SINK_B = "l2d_null2"

#: child process: record the monitor for ARGV[2] s at ARGV[1] Hz into ARGV[3].npy, with
#: every callback's (monotonic, wall, stream time, ADC time of its first sample, frames)
#: in ARGV[3].json
RECORDER = r"""
import json, sys, time
import numpy as np, sounddevice as sd
sr, seconds, out = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
chunks, stamps = [], []
def cb(indata, frames, ti, status):
    stamps.append((time.monotonic(), time.time(), ti.currentTime, ti.inputBufferAdcTime, frames))
    chunks.append(indata[:, 0].copy())
with sd.InputStream(device="pulse", samplerate=sr, channels=1, dtype="float32",
                    blocksize=256, callback=cb) as s:
    lat = s.latency
    print("READY", flush=True)
    time.sleep(seconds)
np.save(out + ".npy", np.concatenate(chunks) if chunks else np.zeros(0, np.float32))
json.dump({"stamps": stamps, "latency": lat, "sr": sr}, open(out + ".json", "w"))
"""


def pulse_ready() -> str | None:
    """None when a PulseAudio server with the ``l2d_null`` sink and a PortAudio 'pulse'
    device are available (starting the server / loading the sink if needed), else why not."""
    if not (shutil.which("pactl") and shutil.which("paplay")):
        return "pactl/paplay not installed (pulseaudio-utils)"
    if subprocess.run(["pactl", "info"], capture_output=True).returncode != 0:
        if shutil.which("pulseaudio"):
            subprocess.run(["pulseaudio", "--start", "--exit-idle-time=-1"], capture_output=True)
            time.sleep(1.0)
        if subprocess.run(["pactl", "info"], capture_output=True).returncode != 0:
            return "no PulseAudio server (start one: pulseaudio --start)"
    sinks = subprocess.run(["pactl", "list", "short", "sinks"], capture_output=True, text=True)
    if SINK not in sinks.stdout:
        r = subprocess.run(
            ["pactl", "load-module", "module-null-sink", f"sink_name={SINK}"],
            capture_output=True,
        )
        if r.returncode != 0:
            return f"cannot load module-null-sink {SINK}"
    try:
        import sounddevice as sd

        names = [d["name"] for d in sd.query_devices()]
    except Exception as e:  # noqa: BLE001
        return f"PortAudio unavailable ({e})"
    if "pulse" not in names:
        return f"PortAudio has no 'pulse' device (devices: {names})"
    return None


def load_null_sink(name: str) -> str:
    """Load a null sink ``name``; returns the module index (for :func:`unload_module`)."""
    r = subprocess.run(
        ["pactl", "load-module", "module-null-sink", f"sink_name={name}"],
        capture_output=True,
        text=True,
        check=True,
    )
    return r.stdout.strip()


def unload_module(module: str) -> None:
    subprocess.run(["pactl", "unload-module", module], capture_output=True)


def start_recorder(source: str, sr: int, seconds: float, out: Path) -> subprocess.Popen:
    """A :data:`RECORDER` process of the PulseAudio source ``source`` (recording once this
    returns): ``out``.npy and ``out``.json when it ends."""
    env = dict(os.environ, PULSE_SOURCE=source)
    p = subprocess.Popen(
        [sys.executable, "-c", RECORDER, str(sr), str(seconds), str(out)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    if not p.stdout.readline().startswith("READY"):
        p.kill()
        raise RuntimeError(f"recorder of {source} failed: {p.stderr.read()[-2000:]}")
    return p
