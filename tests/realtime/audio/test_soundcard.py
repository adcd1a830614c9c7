"""Real-device test: a PulseAudio null-sink loopback (CI: .ci/test loads ``l2d_null``).

A synthetic 3/4 track is played into the null sink with ``paplay`` while the engine
records its monitor (``l2d_null.monitor``) through PortAudio's ALSA ``pulse`` device
(``PULSE_SOURCE`` selects the monitor; set in a subprocess because PortAudio reads it when
it opens the stream). The bars found from the device must match the file replay's within
one beat, after removing the loopback's start offset (found by the first onset).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.support.pulse import pulse_ready

pytestmark = pytest.mark.audio

SR = 22050
BPM = 120.0
SINK = "l2d_null"

CHILD = r"""
import json, sys, numpy as np
sys.path.insert(0, sys.argv[3])
from tests.support.fakes import FakeGenerator, fake_model
from learn2dance.realtime.audio.sources import SoundcardSource
from learn2dance.realtime.beats.tracker import BeatTracker
from learn2dance.realtime.engine.engine import Engine, EngineConfig

sr, seconds = 22050, float(sys.argv[1])
src = SoundcardSource("pulse", sample_rate=sr, block_size=512, stall_timeout_s=3.0)
rec = []
class Tap:
    def __init__(s, src): s.src = src; s.sample_rate = src.sample_rate; s.block_size = 512; s.name = src.name
    def start(s): s.src.start()
    def stop(s): s.src.stop()
    def stats(s): return s.src.stats()
    def read(s, timeout_s=1.0):
        b = s.src.read(timeout_s)
        if b is None or b[0] >= seconds * sr:
            return None
        rec.append(b[1]); return b
m = fake_model(meter=3)
eng = Engine(m, [], EngineConfig(), tracker=BeatTracker(sr, meter=3), generator=FakeGenerator())
print("READY", flush=True)
st = eng.run(Tap(src))
y = np.concatenate(rec)
np.save(sys.argv[2], y)
print(json.dumps({"bars": [f["t"] for f in st["figures"]], "beats": st["beats"],
                  "source": st["source"]}), flush=True)
"""


def _first_onset(y: np.ndarray, thr: float = 0.05) -> int:
    idx = np.flatnonzero(np.abs(y) > thr)
    return int(idx[0]) if idx.size else -1


@pytest.mark.slow
def test_null_sink_loopback_bars_match_file_replay(tmp_path: Path):
    why = pulse_ready()
    if why:
        pytest.skip(why)
    import soundfile as sf

    from learn2dance.realtime.audio.sources import ArraySource
    from learn2dance.realtime.beats.synthetic import synth_track
    from learn2dance.realtime.beats.tracker import BeatTracker
    from learn2dance.realtime.engine.engine import Engine, EngineConfig
    from tests.support.fakes import FakeGenerator, fake_model

    tr = synth_track(SR, meter=3, bpm=BPM, bars=20, lead_in_s=0.5, seed=3)
    y = np.asarray(tr.y, np.float32) * 0.8
    wav = tmp_path / "track.wav"
    sf.write(wav, y, SR)
    # file replay, as fast as possible
    eng = Engine(
        fake_model(meter=3),
        [],
        EngineConfig(),
        tracker=BeatTracker(SR, meter=3),
        generator=FakeGenerator(),
    )
    st = eng.run(ArraySource(y, SR, block_size=512, speed=0))
    file_bars = np.array([f["t"] for f in st["figures"]])
    assert file_bars.size >= 10
    # device: record the monitor while paplay plays the file into the null sink
    dur = y.size / SR + 1.5
    env = dict(os.environ, PULSE_SOURCE=f"{SINK}.monitor")
    rec_path = tmp_path / "rec.npy"
    tests_dir = str(Path(__file__).resolve().parents[3])  # the repository root (tests.support)
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(dur), str(rec_path), tests_dir],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = child.stdout.readline()
        assert line.startswith("READY"), child.stderr.read()
        time.sleep(0.5)
        subprocess.run(["paplay", f"--device={SINK}", str(wav)], check=True, timeout=60)
        out, err = child.communicate(timeout=90)
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == 0, err[-2000:]
    res = json.loads(out.strip().splitlines()[-1])
    rec = np.load(rec_path)
    off = (_first_onset(rec) - _first_onset(y)) / SR
    assert _first_onset(rec) > 0, "nothing arrived from the null-sink monitor"
    dev_bars = np.array(res["bars"]) - off
    beat = 60.0 / BPM
    # compare bars after the tracker settled (4 bars), inside the music
    ref = file_bars[(file_bars > file_bars[0] + 4 * 3 * beat) & (file_bars < y.size / SR - 1)]
    assert ref.size >= 6
    d = np.min(np.abs(ref[:, None] - dev_bars[None, :]), axis=1)
    print("bar distances (s):", np.round(d, 3), "offset", round(off, 3))
    assert np.mean(d <= beat) >= 0.9, (d, off, res["source"])
    assert res["source"]["callback_errors"] == 0
