"""Build the beat / downbeat training and evaluation set (reproducibly, in resumable chunks).

Sources (:mod:`~learn2dance.offline.beatdata.split` says which part each item is in):

- ``music21``: works of music21's corpus (:mod:`~learn2dance.offline.beatdata.scores`),
  the same number per meter (2, 3, 4) in each part; each performed with a tempo curve,
  swing (a quarter of the works with a quarter-note beat), humanisation, an accompaniment
  (60 %) and a drum kit (50 %), rendered with FluidSynth (train / dev: FluidR3_GM or
  TimGM6mb, test: MuseScore_General, which training never hears), then augmented
  (:mod:`~learn2dance.offline.beatdata.augment`: EQ, reverb, noise, gain), cut to at most
  ``--seconds`` starting at a random point of the first bar. Exact beats and downbeats.
- ``ballroom``: the training pieces of ``../shared/data/ballroom`` (no audio is copied:
  the item names the file). Beats: the labels' grid fitted onto our offline tracker's
  beats, where the two agree within 70 ms (:func:`ballroom_labels`), elsewhere
  unlabelled; bar positions from the evaluation's bar reference
  (:func:`ballroom_bar_reference`: the labels' grid aligned on the audio's onsets, only
  where the bar phase is known, ``split.ballroom_bar_shift``, and the alignment moved
  the grid by less than a quarter beat), else beats without position.
- ``synth``: the synthetic generator (seeds 1000 + i; the evaluation uses seeds 0-9),
  meters 2-4, 70-170 BPM, half syncopated, augmented as above.

Each item is written as ``<name>.flac`` (22.05 kHz, 16 bit; not for ballroom), and
``<name>.json`` (source, part, meter, seed, what was applied) and ``<name>.beats``
(``time position`` per line, position 0 = beat of unknown bar position; a line
``# unlabelled a b`` marks a stretch without labels). Items already written are skipped,
so a run can be stopped and repeated; ``manifest.json`` lists every item written.

Usage::

    python -m learn2dance.offline.beatdata.build --out DIR --source music21 --part train \
        --count 300 [--max-new 150]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from learn2dance.offline.beatdata import split

SR = 22050
REPO = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("L2D_SHARED_DATA", REPO.parent / "shared" / "data"))


def _seed(*parts) -> int:
    return int(hashlib.sha256("|".join(map(str, parts)).encode()).hexdigest()[:8], 16)


def _write_item(out: Path, name: str, y, beats, positions, meta: dict, unlabelled=()) -> None:
    import soundfile as sf

    if y is not None:
        sf.write(out / f"{name}.flac", np.asarray(y, np.float32), SR, subtype="PCM_16")
        meta["audio"] = f"{name}.flac"
    lines = [f"{t:.4f} {int(p)}" for t, p in zip(beats, positions, strict=True)]
    lines += [f"# unlabelled {a:.3f} {b:.3f}" for a, b in unlabelled]
    (out / f"{name}.beats").write_text("\n".join(lines) + "\n")
    meta["beats"] = f"{name}.beats"
    meta["name"] = name
    (out / f"{name}.json").write_text(json.dumps(meta, indent=1) + "\n")


def _cut(y, beats, positions, seconds: float, rng):
    """Start at a random point of the first bar (so the audio does not start on a
    downbeat), keep at most ``seconds``."""
    meter = int(positions.max())
    t0 = float(rng.uniform(0.0, beats[min(meter, beats.size - 1)])) if rng.random() < 0.8 else 0.0
    i0 = int(t0 * SR)
    y = y[i0 : i0 + int(seconds * SR)]
    b = beats - i0 / SR
    keep = (b >= 0) & (b < y.shape[0] / SR)
    return y, b[keep], positions[keep]


def render_work(work, part: str, seconds: float, rng) -> tuple:
    """Perform, render and augment one work; returns (audio, beats, positions, meta)."""
    from learn2dance.offline.beatdata import augment, render, scores

    reps = 1
    bpm = float(np.exp(rng.uniform(np.log(60.0), np.log(170.0))))
    body_s = work.n_beats * 60.0 / bpm
    reps = int(np.ceil((seconds + 6.0) / max(body_s, 1.0)))
    notes = [work.notes]
    acc = rng.random() < 0.6 or work.n_parts == 1 and rng.random() < 0.5
    drums = rng.random() < 0.5
    if acc:
        notes.append(scores.accompaniment(work, rng))
    if drums:
        notes.append(scores.drum_pattern(work, rng))
    one = np.vstack(notes)
    body_ql = work.n_beats * work.beat_ql
    allnotes = np.vstack([one + np.array([r * body_ql, 0, 0, 0, 0]) for r in range(reps)])
    looped = scores.Work(**{**work.__dict__, "n_beats": work.n_beats * reps})
    swing = 0.5
    if work.beat_ql == 1.0 and rng.random() < 0.25:
        swing = float(rng.uniform(0.58, 0.67))
    events, bt, _ = render.perform(looped, allnotes, bpm, rng, swing=swing)
    sfonts = (split.TEST_SOUNDFONT,) if part == "test" else split.TRAIN_SOUNDFONTS
    sf2 = str(sfonts[int(rng.integers(len(sfonts)))])
    y = render.render_events(events, sf2, SR, reverb=bool(rng.random() < 0.3))
    pos = (np.arange(bt.size) % work.meter) + 1
    y, b, p = _cut(y, bt, pos, seconds, rng)
    y, info = augment.augment(y, SR, rng)
    meta = {
        "source": "music21",
        "spec": work.spec,
        "part": part,
        "meter": work.meter,
        "bpm": round(bpm, 2),
        "swing": round(swing, 3),
        "accompaniment": bool(acc),
        "drums": bool(drums),
        "soundfont": Path(sf2).name,
        "augment": info,
    }
    return y, b, p, meta


def build_music21(out: Path, part: str, count: int, seconds: float, max_new: int) -> int:
    """Render ``count`` works of ``part`` (count / 3 per meter); returns how many new."""
    from learn2dance.offline.beatdata import scores

    specs = [s for s in scores.work_specs() if split.score_split(s) == part]
    order = np.random.default_rng(_seed("order", part)).permutation(len(specs))
    quota = {m: count // 3 for m in (2, 3, 4)}
    done = {m: 0 for m in quota}
    new = 0
    for i in order:
        spec = specs[i]
        name = f"m21_{part}_{_seed(spec) % 10**8:08d}"
        meta_p = out / f"{name}.json"
        if meta_p.is_file():
            m = json.loads(meta_p.read_text())["meter"]
            done[m] += 1
            continue
        if all(done[m] >= quota[m] for m in quota) or new >= max_new:
            break
        work = scores.load(spec)
        if work is None or done[work.meter] >= quota[work.meter]:
            continue
        rng = np.random.default_rng(_seed("render", spec, part))
        try:
            y, b, p, meta = render_work(work, part, seconds, rng)
        except Exception as e:  # noqa: BLE001 - one work that fails to render is skipped
            print(f"skipping {spec}: {e}", file=sys.stderr)
            continue
        if b.size < 8:
            continue
        meta["seed"] = _seed("render", spec, part)
        _write_item(out, name, y, b, p, meta)
        done[work.meter] += 1
        new += 1
        print(f"{name} {spec} meter {work.meter} {meta['bpm']} BPM", file=sys.stderr, flush=True)
    return new


def ballroom_positions(entry: dict, meter: int, shift: int = 0) -> np.ndarray:
    """Bar position (1..meter) of each labelled beat: figure starts are downbeats, then
    every ``meter`` beats inside a figure; ``shift`` > 0 puts the downbeats that many
    beats later (``split.ballroom_bar_shift``)."""
    pos = []
    for d in entry["durations"]:
        pos += [j % meter + 1 for j in range(int(d))]
    return (np.array(pos, int) - 1 - shift) % meter + 1


def align_grid(y: np.ndarray, sr: int, grid: np.ndarray) -> tuple[np.ndarray, float]:
    """The labels' uniform grid moved (by up to half a beat) and stretched (by up to 2 %)
    onto the audio's onsets, tracker-independently: the offset and scale that maximise
    the mean onset strength (librosa's, 100 frames per second, the maximum within one
    frame) at the grid's beats. Returns the fitted grid and the offset (s)."""
    import librosa

    y = (y if y.ndim == 1 else y.mean(axis=1)).astype(np.float32)
    hop = int(round(sr / 100.0))
    env = librosa.onset.onset_strength(y=y, sr=sr, hop_length=hop)
    env = np.maximum(np.maximum(env, np.roll(env, 1)), np.roll(env, -1))
    fps = sr / hop
    ibi = float(np.median(np.diff(grid)))
    r0 = grid - grid[0]
    best = (-np.inf, 0.0, 1.0)
    for sc in np.linspace(0.98, 1.02, 81):
        for off in np.linspace(-0.5, 0.5, 101) * ibi:
            g = grid[0] + off + sc * r0
            i = np.rint(g * fps).astype(int)
            i = i[(i >= 0) & (i < env.size)]
            v = float(env[i].mean()) if i.size else -np.inf
            if v > best[0]:
                best = (v, off, sc)
    return grid[0] + best[1] + best[2] * r0, best[1]


def ballroom_bar_reference(
    name: str, entry: dict, y: np.ndarray, sr: int, meter: int
) -> tuple[np.ndarray, np.ndarray | None]:
    """The bar reference of a ballroom piece, one rule for train, dev and test: the labels'
    grid aligned on the audio's onsets (:func:`align_grid`) and each grid beat's bar
    position (1..meter), shifted by ``split.ballroom_bar_shift``; the positions are None
    where that shift is unknown or the fit moved the grid by a quarter beat or more."""
    from learn2dance.offline.training.beat_activation import ballroom_grid

    grid = ballroom_grid(entry)
    ref, offset = align_grid(y, sr, grid)
    shift = split.ballroom_bar_shift(name, entry["start_pos"])
    if shift is None or abs(offset) >= 0.25 * float(np.median(np.diff(grid))):
        return ref, None
    return ref, ballroom_positions(entry, meter, shift)[: grid.size]


def ballroom_labels(
    entry: dict,
    tracked: np.ndarray,
    meter: int,
    bar_ref: tuple[np.ndarray, np.ndarray | None] | None = None,
):
    """(beat times, positions, unlabelled stretches) of a ballroom piece: the labels' grid
    fitted onto our offline tracker's beats (``fit_grid``); a grid beat with no tracked
    beat within 70 ms is unlabelled. A beat's position is that of the bar reference's beat
    (:func:`ballroom_bar_reference`) within 70 ms of it, else 0 = unknown (all 0 without
    a reference or where its positions are None)."""
    from learn2dance.offline.training.beat_activation import ballroom_grid, fit_grid

    grid = ballroom_grid(entry)
    g, kept, _ = fit_grid(grid, tracked)
    ibi = float(np.median(np.diff(grid)))
    ok = ~np.isnan(kept)
    beats = kept[ok]
    pos = np.zeros(beats.size, int)
    if bar_ref is not None and bar_ref[1] is not None:
        ref, ref_pos = bar_ref
        j = np.clip(np.searchsorted(ref, beats), 1, ref.size - 1)
        j = np.where(np.abs(ref[j - 1] - beats) < np.abs(ref[j] - beats), j - 1, j)
        pos = np.where(np.abs(ref[j] - beats) < 0.07, ref_pos[j], 0)
    gaps = [(float(t - ibi / 2), float(t + ibi / 2)) for t in g[~ok]]
    return beats, pos, gaps


def build_ballroom(out: Path) -> int:
    """Label files for the ballroom training pieces (:func:`ballroom_labels`)."""
    from learn2dance.offline.training.beat_activation import ballroom_items
    from learn2dance.realtime.audio.files import load_audio
    from learn2dance.realtime.beats.offline import track_offline

    new = 0
    for name, mp3, entry in ballroom_items(DATA):
        if split.ballroom_part(name) != "train" or (out / f"bal_{name}.json").is_file():
            continue
        y, sr = load_audio(mp3, mono=True)
        meter = 3 if name[0] == "W" else 4
        bar_ref = ballroom_bar_reference(name, entry, y, sr, meter)
        beats, pos, gaps = ballroom_labels(entry, track_offline(y, sr).beats, meter, bar_ref)
        meta = {
            "source": "ballroom",
            "part": "train",
            "meter": meter,
            "shared_audio": str(mp3.relative_to(DATA)),
            "labelled_beats": int(beats.size),
            "downbeats_used": bool(pos.any()),
            "bar_shift": split.ballroom_bar_shift(name, entry["start_pos"]),
        }
        _write_item(out, f"bal_{name}", None, beats, pos, meta, gaps)
        new += 1
        print(f"bal_{name}: {beats.size} beats, positions {bool(pos.any())}", file=sys.stderr)
    return new


def build_synth(out: Path, count: int, seconds: float) -> int:
    """``count`` synthetic training tracks (seeds 1000 + i), augmented."""
    from learn2dance.offline.beatdata import augment
    from learn2dance.realtime.beats.synthetic import synth_track

    new = 0
    for i in range(count):
        name = f"syn_{i:04d}"
        if (out / f"{name}.json").is_file():
            continue
        rng = np.random.default_rng(1000 + i)
        m = int(rng.choice([2, 3, 4]))
        bpm = float(rng.uniform(70, 170))
        bars = int(np.ceil(seconds * bpm / 60.0 / m)) + 1
        kw: dict = {"syncopation": bool(i % 2)}
        if rng.random() < 0.3:
            kw["bpm_end"] = bpm * float(rng.uniform(0.85, 1.15))
        tr = synth_track(SR, meter=m, bpm=bpm, bars=bars, seed=1000 + i, **kw)
        y, b, p = _cut(tr.y, tr.beats, tr.positions, seconds, rng)
        y, info = augment.augment(y, SR, rng)
        meta = {"source": "synth", "part": "train", "meter": m, "bpm": round(bpm, 2)}
        meta |= {"seed": 1000 + i, "augment": info, **kw}
        _write_item(out, name, y, b, p, meta)
        new += 1
    return new


def write_manifest(out: Path) -> Path:
    """``manifest.json``: every item's metadata, sorted by name."""
    items = [json.loads(p.read_text()) for p in sorted(out.glob("*.json"))]
    items = [it for it in items if "source" in it]
    p = out / "manifest.json"
    p.write_text(json.dumps({"sample_rate": SR, "items": items}, indent=1) + "\n")
    return p


def summary(out: Path, names: list[str] | None = None) -> str:
    """A markdown table of the set (or of the items ``names``, e.g. the ones that trained
    a weights file): items, minutes and meters per source and part."""
    import soundfile as sf

    man = json.loads((out / "manifest.json").read_text())
    keep = None if names is None else set(names)
    rows: dict = {}
    for it in man["items"]:
        if keep is not None and it["name"] not in keep:
            continue
        if "audio" in it:
            dur = sf.info(str(out / it["audio"])).duration
        else:
            dur = sf.info(str(DATA / it["shared_audio"])).duration
        r = rows.setdefault((it["source"], it["part"]), {"n": 0, "s": 0.0, "m": {}})
        r["n"] += 1
        r["s"] += dur
        r["m"][it["meter"]] = r["m"].get(it["meter"], 0) + 1
    lines = ["| source | part | items | minutes | meter 2 / 3 / 4 |", "|---|---|---|---|---|"]
    for (src, part), r in sorted(rows.items()):
        ms = " / ".join(str(r["m"].get(m, 0)) for m in (2, 3, 4))
        lines.append(f"| {src} | {part} | {r['n']} | {r['s'] / 60:.1f} | {ms} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", type=Path, required=True, help="folder of the set (not in git)")
    ap.add_argument("--source", choices=["music21", "ballroom", "synth"], default=None)
    ap.add_argument(
        "--summary",
        nargs="?",
        const="",
        default=None,
        metavar="WEIGHTS",
        help="print a table of the set (or of the items that trained WEIGHTS .npz) and exit",
    )
    ap.add_argument("--part", choices=["train", "dev", "test"], default="train")
    ap.add_argument("--count", type=int, default=300, help="items of this part (music21, synth)")
    ap.add_argument("--seconds", type=float, default=30.0, help="longest item (s)")
    ap.add_argument("--max-new", type=int, default=10**9, help="stop after this many new items")
    args = ap.parse_args(argv)
    if args.summary is not None:
        names = None
        if args.summary:
            from learn2dance.realtime.beats.network import BeatNetwork

            names = BeatNetwork.load(args.summary).meta["train_items"]
        print(summary(args.out, names))
        return 0
    if args.source is None:
        ap.error("--source is required (or --summary)")
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    if args.source == "music21":
        n = build_music21(args.out, args.part, args.count, args.seconds, args.max_new)
    elif args.source == "ballroom":
        n = build_ballroom(args.out)
    else:
        n = build_synth(args.out, args.count, args.seconds)
    write_manifest(args.out)
    print(f"{n} new items in {time.time() - t0:.0f} s; manifest {args.out / 'manifest.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
