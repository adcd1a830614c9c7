"""Is the demo video in time with its music? Measured from the .mp4 alone.

    python -m tests.benchmarks.eval_demo_sync [OUT_DIR] [--json OUT]   (default: l2d-demo)

Reads ``OUT_DIR/demo.mp4`` (picture and its muxed audio) and the track's true beat grid
(``OUT_DIR/demo_track.json``: bar times and meter; beats = bars split evenly). Folds on
the beat phase (0..1 of a beat):

- the **audio** onset strength of the mp4's own audio track (librosa): onsets should sit
  at phase ~0 (the mux kept audio time = video time);
- the avatar's **motion energy** (mean absolute difference of consecutive frames,
  greyscale, HUD boxes masked): beat-synchronous dancing gives a strong phase
  concentration R (1 = every movement at the same beat phase, 0 = none).

Reports R and the mean phase of each, plus the motion's R on a detuned grid (the same
beats stretched by 7 %) as the no-lock control. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def beat_grid(track: dict) -> np.ndarray:
    bars = np.asarray(track["bars"], float)
    m = int(track["meter"])
    beats = [
        bars[i] + k * (bars[i + 1] - bars[i]) / m for i in range(len(bars) - 1) for k in range(m)
    ]
    return np.asarray(beats + [bars[-1]])


def phase_of(t: np.ndarray, beats: np.ndarray) -> np.ndarray:
    """Beat phase in [0, 1) of times t inside the grid (NaN outside)."""
    i = np.searchsorted(beats, t, side="right") - 1
    ok = (i >= 0) & (i < len(beats) - 1)
    ph = np.full(t.shape, np.nan)
    ii = i[ok]
    ph[ok] = (t[ok] - beats[ii]) / (beats[ii + 1] - beats[ii])
    return ph


def concentration(ph: np.ndarray, w: np.ndarray) -> tuple[float, float]:
    """Weighted phase concentration R (0..1) and mean phase (fraction of a beat)."""
    ok = np.isfinite(ph)
    w = np.clip(w[ok] - np.median(w[ok]), 0, None)
    z = np.sum(w * np.exp(2j * np.pi * ph[ok])) / max(np.sum(w), 1e-12)
    return float(abs(z)), float((np.angle(z) / (2 * np.pi)) % 1.0)


def main(out: str = "l2d-demo") -> dict:
    import imageio_ffmpeg
    import librosa

    out_dir = Path(out)
    mp4 = out_dir / "demo.mp4"
    track = json.loads((out_dir / "demo_track.json").read_text())
    beats = beat_grid(track)
    # audio of the mp4 itself
    with tempfile.TemporaryDirectory() as td:
        wav = Path(td) / "a.wav"
        ff = imageio_ffmpeg.get_ffmpeg_exe()
        subprocess.run(
            [ff, "-v", "error", "-y", "-i", str(mp4), "-ac", "1", "-ar", "22050", str(wav)],
            check=True,
        )
        y, sr = librosa.load(str(wav), sr=22050)
    hop = 256
    env = librosa.onset.onset_strength(y=y, sr=sr, hop_length=hop)
    ta = librosa.frames_to_time(np.arange(env.size), sr=sr, hop_length=hop)
    ra, pa = concentration(phase_of(ta, beats), env)
    # motion energy of the picture
    gen = imageio_ffmpeg.read_frames(
        str(mp4), pix_fmt="gray", bits_per_pixel=8, output_params=["-vf", "scale=320:180"]
    )
    meta = next(gen)
    fps = float(meta["fps"])
    prev, energy = None, []
    for buf in gen:
        f = np.frombuffer(buf, np.uint8).reshape(180, 320).astype(np.float32)
        f[:40, :80] = 0  # HUD: tempo / beat box (top left)
        f[-30:, :120] = 0  # HUD: figure box (bottom left)
        energy.append(0.0 if prev is None else float(np.mean(np.abs(f - prev))))
        prev = f
    e = np.asarray(energy)
    # the difference of frames k-1 and k is centred at (k - 0.5) / fps
    tv = (np.arange(e.size) - 0.5) / fps
    rm, pm = concentration(phase_of(tv, beats), e)
    detuned = beats[0] + (beats - beats[0]) * 1.07
    rc, _ = concentration(phase_of(tv, detuned), e)
    res = {
        "video": str(mp4),
        "frames": int(e.size),
        "fps": fps,
        "beats": int(len(beats) - 1),
        "audio_onsets_R": round(ra, 3),
        "audio_onsets_mean_phase": round(pa, 3),
        "audio_onsets_mean_offset_ms": round(
            ((pa + 0.5) % 1.0 - 0.5) * float(np.median(np.diff(beats))) * 1e3, 1
        ),
        "motion_R": round(rm, 3),
        "motion_mean_phase": round(pm, 3),
        "motion_R_detuned_grid": round(rc, 3),
    }
    print(json.dumps(res))
    return res


def cli(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("out_dir", nargs="?", default="l2d-demo", help="l2d demo's output folder")
    ap.add_argument("--json", help="write the result here (docs/results.md)")
    a = ap.parse_args(argv)
    res = main(a.out_dir)
    if a.json:
        from tests.benchmarks.record import figure, write

        figs = [
            figure(
                "audio onsets: mean offset from the beat", res["audio_onsets_mean_offset_ms"], "ms"
            ),
            figure("motion: beat-phase concentration R", res["motion_R"]),
            figure("motion: R on a 7 % detuned grid (control)", res["motion_R_detuned_grid"]),
        ]
        write(a.json, "tests.benchmarks.eval_demo_sync", "Demo video in sync", figs, res, argv)
    return 0


if __name__ == "__main__":
    sys.exit(cli())
