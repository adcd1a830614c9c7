"""The demo's timeline: what the HUD showed, bar by bar, against the track's ground truth.

:class:`TimelineSink` records the bars, beats and pose frames the engine announces;
:func:`timeline_rows` lines each shown bar up with the nearest true bar of the track,
:func:`timeline_quality` sums that up, :func:`write_timeline` writes
``OUT/timeline.json`` and the readable ``OUT/timeline.txt``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame, ShowInfo, Sink


class TimelineSink(Sink):
    """Records what the HUD shows: every bar the engine announces (committed figure or
    hold), the beats, and for each bar the pose frames stamped inside it."""

    name = "timeline"

    def __init__(self) -> None:
        self.bars: list[dict[str, Any]] = []
        self.beats: list[tuple[float, int]] = []
        self.frames = 0
        self.frame_labels_ok = 0
        self.frame_labels_bad = 0
        self.meter = 4
        self._cur = ""

    def start(self, info: ShowInfo) -> None:
        self.meter = int(info.meter)

    def on_beat(self, beat: BeatInfo) -> None:
        if len(self.beats) < 100_000:
            self.beats.append((round(float(beat.t), 4), int(beat.position)))

    def on_bar(self, bar: BarInfo) -> None:
        self._cur = bar.label
        if len(self.bars) < 100_000:
            self.bars.append(
                {
                    "bar": int(bar.index),
                    "t": round(float(bar.t), 4),
                    "label": bar.label,
                    "hold": bool(bar.extra.get("hold", False)),
                    "tempo_bpm": round(float(bar.tempo_bpm), 2),
                }
            )

    def on_frame(self, frame: PoseFrame) -> None:
        self.frames += 1
        if frame.label == self._cur:
            self.frame_labels_ok += 1
        else:
            self.frame_labels_bad += 1

    def stats(self) -> dict:
        return {
            "timeline_bars": len(self.bars),
            "timeline_frames": self.frames,
            "timeline_frame_label_mismatches": self.frame_labels_bad,
        }


def timeline_rows(
    sink: TimelineSink, audio_s: float, track: dict, video_fps: float | None
) -> list[dict[str, Any]]:
    """One row per shown bar: start/end (s), figure, hold, the video frames it spans, and
    the nearest true bar of the track (its reference figure, pattern, start error)."""
    true = np.asarray(track.get("bars", []), float)
    ref = track.get("reference_figures", [])
    pats = track.get("bar_patterns", [])
    rows = []
    for i, b in enumerate(sink.bars):
        end = sink.bars[i + 1]["t"] if i + 1 < len(sink.bars) else audio_s
        row: dict[str, Any] = {
            "bar": b["bar"],
            "hud_bar": b["bar"] + 1,
            "start_s": b["t"],
            "end_s": round(float(end), 4),
            "figure": b["label"],
            "hold": b["hold"],
            "tempo_bpm": b["tempo_bpm"],
        }
        if video_fps:
            row["video_frames"] = [int(np.ceil(b["t"] * video_fps)), int(np.ceil(end * video_fps))]
        if true.size > 1 and not b["hold"]:
            j = int(np.argmin(np.abs(true[:-1] - b["t"])))
            half = 0.5 * float(true[j + 1] - true[j])
            if abs(b["t"] - float(true[j])) > half:  # e.g. the tail after the last bar
                rows.append(row)
                continue
            row["true_bar"] = j
            row["true_start_error_ms"] = round((b["t"] - float(true[j])) * 1e3, 1)
            if j < len(ref):
                row["reference_figure"] = ref[j]
            if j < len(pats):
                row["pattern"] = pats[j]
        rows.append(row)
    return rows


def base_figure(unit: str) -> str:
    """``'F11#2/2'`` -> ``'F11'``."""
    return unit.split("#", 1)[0]


def timeline_quality(rows: list[dict], track: dict) -> dict[str, Any]:
    """How the shown bars line up with the track's ground truth.

    ``bar_start_error_ms`` (median / p90 / max of |shown bar start - nearest true
    downbeat|, decoded bars only), ``true_bars_matched`` (true bars with a shown bar
    starting within 100 ms), ``figure_fits_pattern`` (fraction of decoded bars whose
    figure is one the corpus grammar dances to that bar's pattern),
    ``figure_equals_reference`` (fraction equal to the reference choreography's unit).
    """
    dec = [r for r in rows if not r["hold"] and "true_start_error_ms" in r]
    true = track.get("bars", [])
    n_true = max(0, len(true) - 1)
    out: dict[str, Any] = {
        "true_bars": n_true,
        "shown_bars": len(rows),
        "decoded_bars": len([r for r in rows if not r["hold"]]),
        "hold_bars": len([r for r in rows if r["hold"]]),
    }
    if not dec:
        return out
    err = np.abs([r["true_start_error_ms"] for r in dec])
    pf = track.get("pattern_figures", {})
    fits = [base_figure(r["figure"]) in pf.get(r.get("pattern", ""), []) for r in dec]
    eq = [r["figure"] == r.get("reference_figure") for r in dec]
    matched = {r["true_bar"] for r in dec if abs(r["true_start_error_ms"]) <= 100}
    out.update(
        {
            "bar_start_error_ms": {
                "median": round(float(np.median(err)), 1),
                "p90": round(float(np.percentile(err, 90)), 1),
                "max": round(float(err.max()), 1),
            },
            "true_bars_matched_100ms": len(matched),
            "figure_fits_pattern": round(float(np.mean(fits)), 3),
            "figure_equals_reference": round(float(np.mean(eq)), 3),
        }
    )
    return out


def write_timeline(out: Path, rows: list[dict], meta: dict[str, Any]) -> tuple[Path, Path]:
    """``out/timeline.json`` (meta + rows) and the readable ``out/timeline.txt``."""
    pj, pt = out / "timeline.json", out / "timeline.txt"
    pj.write_text(json.dumps({**meta, "bars": rows}, indent=1) + "\n")
    lines = [
        f"# learn2dance demo timeline: {meta.get('track')} ({meta.get('run')})",
        "# one line per bar as the HUD shows it ('bar N' and 'NOW figure'); 'hold' = the hold",
        "# figure while the beat tracker has no lock yet. video frames: the frames of demo.mp4",
        "# inside the bar (frame k shows audio time k / fps). truth: the nearest true bar of",
        "# the track (0-based), its reference figure and pattern, and how far the tracked",
        "# bar start is from the true downbeat (ms).",
        f"# {'bar':>4} {'start_s':>8} {'end_s':>8}  {'figure':<10} {'video frames':<13} truth",
    ]
    for r in rows:
        vf = r.get("video_frames")
        vfs = f"{vf[0]}-{max(vf[0], vf[1] - 1)}" if vf else "-"
        fig = r["figure"] + (" (hold)" if r["hold"] else "")
        truth = ""
        if "true_bar" in r:
            truth = (
                f"bar {r['true_bar']:>3} {r.get('reference_figure', '?'):<8} "
                f"{r.get('pattern', '?'):<3} {r['true_start_error_ms']:+7.1f} ms"
            )
        lines.append(
            f"  {r['hud_bar']:>4} {r['start_s']:8.3f} {r['end_s']:8.3f}  {fig:<10} {vfs:<13} {truth}"
        )
    pt.write_text("\n".join(lines) + "\n")
    return pj, pt
