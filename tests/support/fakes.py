"""Small fakes for the live-engine tests: a tracker with beats at a known tempo, a model
with random measure models, a pose generator that records what it was asked, and a
PortAudio output stream driven by its own device clock."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from learn2dance.realtime.choreography.cscc import FeatureSettings
from learn2dance.realtime.choreography.model import DanceModel
from learn2dance.realtime.engine.sinks import Sink


@dataclass
class FakeBeat:
    index: int
    time_s: float
    position: int
    confidence: float
    tempo_bpm: float
    reported_s: float
    next_beat_s: float
    next_downbeat_s: float


class FakeTracker:
    """Beats every 60/bpm s from ``offset_s``, meter ``meter``; reported ``latency_s``
    after the beat, at the end of the block in which that falls. ``silent_if`` mutes
    beats while the block peak is below it (a dropout / silence)."""

    def __init__(self, sr, bpm=120.0, meter=3, offset_s=0.25, latency_s=0.03, tempo_fn=None):
        self.sr, self.bpm, self._meter, self.offset = sr, bpm, meter, offset_s
        self.latency_s = latency_s
        self.tempo_fn = tempo_fn  # t -> bpm, for tempo jumps
        self.locked = False
        self.reset()

    @property
    def meter(self):
        return self._meter

    def reset(self):
        self.n = 0
        self.k = 0
        self.next_t = self.offset
        self.hints = []

    def set_meter(self, m):
        self._meter = int(m)

    def tempo_hint(self, bpm):
        self.hints.append(bpm)

    def process(self, block):
        x = np.asarray(block)
        self.n += x.shape[0]
        end = self.n / self.sr
        out = []
        loud = float(np.max(np.abs(x))) > 1e-4 if x.size else False
        while self.next_t + self.latency_s <= end:
            t = self.next_t
            bpm = self.tempo_fn(t) if self.tempo_fn else self.bpm
            per = 60.0 / bpm
            pos = self.k % self._meter + 1
            if loud:
                nd = t + per * (self._meter - pos + 1)
                out.append(FakeBeat(self.k, t, pos, 1.0, bpm, end, t + per, nd))
            self.k += 1
            self.next_t = t + per
        self.locked = bool(out) or self.locked
        return out


class FakeGenerator:
    """Pose = (phase, bar count) encoded in the angles; records every begin_bar."""

    def __init__(self, n_joints=3):
        self.j = n_joints
        self.accent = 0.0  # set by /l2d/accent
        self.bars = []
        self.meters = []  # the meter passed with each bar (multi-meter models), else None
        self.durations = []

    def begin_bar(self, label, *, duration_s, meter=None):
        self.bars.append((label, duration_s))
        self.meters.append(meter)

    def set_duration(self, d):
        self.durations.append(d)

    def pose(self, phase):
        class P:
            pass

        p = P()
        p.root_pos = np.zeros(3)
        p.angles = np.full((self.j, 3), float(phase))
        return p


class FakeScorer:
    """Measure models stand-in: a bar's score is a fixed linear map of its mean frame
    (no ``normalise`` / ``frame_log_emissions``, so the engine scores at the bar end)."""

    def __init__(self, W: np.ndarray) -> None:
        self.W = W

    def score_bar(self, F):
        F = np.asarray(F)
        return (F.mean(axis=0) @ self.W.T) * 0.1 * F.shape[0]

    def score_bars(self, bars):
        return np.stack([self.score_bar(b) for b in bars])


def fake_model(
    n=6, seed=0, p_forbid=0.4, meter=3, meters=None, unit_meters=None, tempo_prior=None
) -> DanceModel:
    """A :class:`DanceModel` of ``n`` figures ``F0..`` with a random bigram, random
    exchangeable groups and :class:`FakeScorer` measure models. ``meters`` /
    ``unit_meters`` (label -> meters) make it a multi-meter model; ``tempo_prior``
    (BPM, octaves) records a training tempo."""
    rng = np.random.default_rng(seed)
    A = rng.random((n, n))
    A[rng.random((n, n)) < p_forbid] = 0
    A[np.arange(n), (np.arange(n) + 1) % n] = 1.0
    A /= A.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore"):
        logA = np.log(A)
    W = rng.normal(0, 1, (n, 36))
    labels = [f"F{i}" for i in range(n)]
    meta = {"meter": meter, "labels": labels, "figures": {lab: [lab, 1, 1] for lab in labels}}
    if meters is not None:
        meta["meters"] = [int(m) for m in meters]
    if unit_meters is not None:
        meta["unit_meters"] = {u: [int(m) for m in v] for u, v in unit_meters.items()}
    if tempo_prior is not None:
        bpm, octaves = tempo_prior
        meta["training"] = {"tempo_bpm": {"prior_bpm": bpm, "prior_octaves": octaves}}
    return DanceModel(
        path=Path("fake"),
        meta=meta,
        labels=labels,
        features=FeatureSettings(),
        scorer=FakeScorer(W),
        log_A=logA,
        log_start=np.full(n, -np.log(n)),
        groups=rng.random((n, n)) < 0.3,
    )


class RecordingSink(Sink):
    name = "rec"

    def __init__(self):
        self.frames, self.bars, self.beats, self.info, self.closed = [], [], [], None, False

    def start(self, info):
        self.info = info

    def on_frame(self, f):
        self.frames.append((f.index, f.t, f.bar, f.bar_phase, f.label))

    def on_bar(self, b):
        self.bars.append(b)

    def on_beat(self, b):
        self.beats.append(b)

    def close(self):
        self.closed = True


def music(sr, seconds, bpm=120.0, offset=0.25, seed=0):
    """A click-and-chord track: noisy chords changing every beat, so bars differ."""
    rng = np.random.default_rng(seed)
    n = int(seconds * sr)
    t = np.arange(n) / sr
    y = 0.02 * rng.normal(0, 1, n)
    per = 60 / bpm
    k = 0
    while offset + k * per < seconds:
        a = int((offset + k * per) * sr)
        f = 220 * 2 ** (((k * 5) % 12) / 12)
        seg = slice(a, min(n, a + int(per * sr)))
        tt = t[seg] - t[a]
        y[seg] += 0.3 * np.sin(2 * np.pi * f * tt) * np.exp(-3 * tt)
        k += 1
    return y.astype(np.float32)


class _OutputStatus:
    output_underflow = False


class FakeOutputStream:
    """A ``sounddevice.OutputStream`` stand-in: a thread calls the callback every block at
    a device clock ``speed`` times faster than real time (and stops calling back after
    ``stall_after_s``, a stalled device); every block it was given is appended to the
    class attribute ``played`` (clear it before a run). Takes exactly the arguments
    ``audio_sources`` opens the stream with, plus the two fake settings."""

    played: list = []

    def __init__(
        self,
        *,
        device,
        samplerate,
        channels,
        dtype,
        blocksize,
        latency,
        callback,
        speed: float = 4.0,
        stall_after_s: float | None = None,
    ) -> None:
        self.samplerate, self.blocksize, self.cb = samplerate, blocksize, callback
        self.speed, self.stall_after_s = speed, stall_after_s
        self.latency = 0.05
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        t0 = time.monotonic()
        while not self._stop.is_set():
            if self.stall_after_s is not None and time.monotonic() - t0 > self.stall_after_s:
                time.sleep(0.01)
                continue
            out = np.empty((self.blocksize, 1), np.float32)
            self.cb(out, self.blocksize, None, _OutputStatus())
            FakeOutputStream.played.append(out[:, 0].copy())
            time.sleep(self.blocksize / self.samplerate / self.speed)

    def start(self) -> None:
        self._t.start()

    def stop(self) -> None:
        self._stop.set()
        self._t.join(2)

    def close(self) -> None:
        pass
