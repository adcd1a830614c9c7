"""Evaluate the beat / bar tracker against librosa.beat.beat_track, side by side.

Datasets
--------
- ``beats``: ../shared/data/beats (human beat annotations; downbeats where given;
  jtd's bar positions are automatic, reported as such), or any folder of annotated audio
  with ``--beats-dir DIR`` (e.g. GTZAN / Ballroom-style pairs ``x.wav`` + ``x.beats``).
- ``ballroom``: ../shared/data/ballroom; APPROXIMATE ground truth: a uniform beat grid
  of sum(durations) beats from start_pos to end_pos (25 fps frames), downbeats at figure
  starts and every meter (3 for W, 4 for C/R) beats inside a figure. The pieces flagged
  as misaligned in DATA.md are reported separately.
- ``excerpts``: 30 s excerpts of the not-flagged ballroom pieces, starting 5 s and 40 s
  after the labelled start (as a 30 s dataset excerpt starts mid-song): local F per 8 s
  window (0-8, 8-16, 16-24 s), online (generic and live configuration) and librosa, to
  measure the online tracker's warm-up.
- ``synth``: synthetic tracks with exact ground truth (beats_synth.synth_track).

Per file: ours online (fed block by block, 512 samples, meter estimated, generic tempo
prior), ours offline (Viterbi), librosa (offline). Ballroom also: ``online_model`` = the
live engine's configuration with a model trained on the *other* (not flagged) pieces of
the same dance: meter given, tempo prior centred on their tempo
(``beats.tempo_prior_from_bars``; a leave-one-piece-out prior, never the piece's own). Scores: mir_eval beat F-measure (70 ms), CMLt, AMLt, downbeat F. No 5 s
trimming (the online tracker's warm-up counts against it). Estimated beats are kept only
inside the annotated span (first beat - half a beat .. last beat + half a beat).

Usage::

    python -m tests.benchmarks.eval_beats --datasets beats ballroom excerpts synth --json out.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import mir_eval  # noqa: E402
import numpy as np  # noqa: E402

from learn2dance.realtime.audio.files import load_audio  # noqa: E402
from learn2dance.realtime.beats.offline import track_offline
from learn2dance.realtime.beats.synthetic import synth_track  # noqa: E402
from learn2dance.realtime.beats.tracker import (
    BeatTracker,
    tempo_prior_from_bars,
    tempo_prior_kwargs,
)

REPO = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("L2D_SHARED_DATA", REPO.parent / "shared" / "data"))
MISALIGNED = {"C_1", "C_3", "C_4", "C_8", "R_1", "R_7", "W_14", "W_16", "W_18"}


#: the online tracker's activation ("learned", "flux" or a weights .npz), and per ballroom
#: piece the cross-validated weights (``--activation-folds``); set by ``main``
ACTIVATION = {"default": "learned", "piece": {}}


def activation_for(name: str | None):
    """The activation a file is tracked with (its held-out fold's weights, if given)."""
    return ACTIVATION["piece"].get(name, ACTIVATION["default"])


def run_online(y: np.ndarray, sr: int, block: int = 512, meter: int | None = None, **kw):
    ch = 1 if y.ndim == 1 else y.shape[1]
    kw.setdefault("activation", ACTIVATION["default"])
    bt = BeatTracker(sr, meter=meter, channels=ch, **kw)
    ev = []
    for i in range(0, y.shape[0], block):
        ev += bt.process(y[i : i + block])
    run_online.last_meter = bt.meter
    return ev


def run_librosa(y_mono: np.ndarray, sr: int) -> np.ndarray:
    import librosa

    _, b = librosa.beat.beat_track(y=y_mono, sr=sr, units="time")
    return np.asarray(b, dtype=float)


def _span(est: np.ndarray, ref: np.ndarray) -> np.ndarray:
    if ref.size < 2:
        return est
    half = 0.5 * float(np.median(np.diff(ref)))
    return est[(est >= ref[0] - half) & (est <= ref[-1] + half)]


def local_f(
    ref: np.ndarray,
    est: np.ndarray,
    win_s: float = 8.0,
    ref_db: np.ndarray | None = None,
    est_db: np.ndarray | None = None,
) -> tuple[float, float | None]:
    """Mean over 8 s windows of the beat F-measure after the best shift of the reference
    by up to +-half a beat (one free offset per window, the same search for every method),
    and the downbeat F-measure in the same windows with the same shift (if downbeats are
    given). Meant for the ballroom grid, whose tempo drifts about 1 % from the audio."""
    if ref.size < 4:
        return float("nan"), None
    ibi = float(np.median(np.diff(ref)))
    fs, dfs = [], []
    t = ref[0]
    while t + win_s <= ref[-1] + 1e-9:
        r = ref[(ref >= t) & (ref < t + win_s)]
        e = est[(est >= t - 0.5 * ibi) & (est < t + win_s + 0.5 * ibi)]
        best, best_sh = -1.0, 0.0
        for sh in np.linspace(-0.5, 0.5, 41) * ibi:
            rr = r + sh
            ee = e[(e >= rr[0] - 0.5 * ibi) & (e <= rr[-1] + 0.5 * ibi)]
            f = mir_eval.beat.f_measure(rr, ee)
            if f > best:
                best, best_sh = f, sh
        fs.append(best)
        if ref_db is not None and est_db is not None:
            rd = ref_db[(ref_db >= t) & (ref_db < t + win_s)] + best_sh
            if rd.size:
                ed = est_db[(est_db >= rd[0] - 0.5 * ibi) & (est_db <= rd[-1] + 0.5 * ibi)]
                dfs.append(mir_eval.beat.f_measure(rd, ed))
        t += win_s
    lf = float(np.mean(fs)) if fs else float("nan")
    return lf, (float(np.mean(dfs)) if dfs else None)


def tempo_acc(ref: np.ndarray, est: np.ndarray) -> dict:
    """Tempo from the median inter-beat interval: Acc1 (within 4 %), Acc2 (also x2, x1/2,
    x3, x1/3)."""
    if est.size < 3:
        return {"bpm": None, "acc1": 0.0, "acc2": 0.0}
    bpm = 60.0 / float(np.median(np.diff(est)))
    rb = 60.0 / float(np.median(np.diff(ref)))
    ok = [abs(bpm / (rb * k) - 1) <= 0.04 for k in (1, 2, 0.5, 3, 1 / 3)]
    return {"bpm": bpm, "acc1": float(ok[0]), "acc2": float(any(ok))}


def scores(ref: np.ndarray, est: np.ndarray, local: bool = False, ref_db=None, est_db=None) -> dict:
    est = _span(np.asarray(est, float), ref)
    f = mir_eval.beat.f_measure(ref, est)
    if ref.size >= 2 and est.size >= 2:
        _, cmlt, _, amlt = mir_eval.beat.continuity(ref, est)
    else:
        cmlt = amlt = 0.0
    out = {"F": float(f), "CMLt": float(cmlt), "AMLt": float(amlt)}
    out |= {"tempo_" + k: v for k, v in tempo_acc(ref, est).items()}
    if local:
        out["localF"], out["local_downbeat_F"] = local_f(
            ref, est, ref_db=ref_db, est_db=None if est_db is None else np.asarray(est_db, float)
        )
    return out


def irregular_bars(ev: list, meter: int) -> float | None:
    """Fraction of the online tracker's bars (downbeat to downbeat) that do not hold
    ``meter`` beats: every such bar is a figure the live engine must play faster or
    slower than the music's bar (a downbeat slip of the bar filter)."""
    d = np.flatnonzero(np.array([e.position for e in ev]) == 1)
    if d.size < 2:
        return None
    return float(np.mean(np.diff(d) != meter))


def down_f(ref_db: np.ndarray | None, est_db: np.ndarray, ref: np.ndarray) -> float | None:
    if ref_db is None or ref_db.size == 0:
        return None
    return float(mir_eval.beat.f_measure(ref_db, _span(np.asarray(est_db, float), ref)))


def evaluate_file(
    name, y, sr, ref, ref_db, meter=None, extra=None, local=False, model_prior=None
) -> dict:
    mono = y if y.ndim == 1 else y.mean(axis=1)
    t0 = time.perf_counter()
    act = activation_for(name)
    ev = run_online(y, sr, meter=meter, activation=act)
    t_on = time.perf_counter() - t0
    on_b = np.array([e.time_s for e in ev])
    on_db = np.array([e.time_s for e in ev if e.position == 1])
    off = track_offline(y, sr, meter=meter)
    lb = run_librosa(mono, sr)
    row = {
        "file": name,
        "duration_s": y.shape[0] / sr,
        "online": scores(ref, on_b, local, ref_db, on_db)
        | {"downbeat_F": down_f(ref_db, on_db, ref)},
        "offline": scores(ref, off.beats, local, ref_db, off.downbeats)
        | {"downbeat_F": down_f(ref_db, off.downbeats, ref)},
        "librosa": scores(ref, lb, local),
        "online_rtf": t_on / (y.shape[0] / sr),
        "online_meter": run_online.last_meter,
        "online_irregular_bars": irregular_bars(ev, run_online.last_meter),
        "offline_meter": off.meter,
        "online_latency_ms": float(np.median([1e3 * (e.reported_s - e.time_s) for e in ev]))
        if ev
        else None,
    }
    evaluate_file.last_events = ev
    if model_prior is not None:
        # the live engine's configuration: the model's meter and training-tempo prior
        ev_m = run_online(y, sr, meter=model_prior["meter"], activation=act, **model_prior["kw"])
        row["online_model"] = scores(
            ref,
            np.array([e.time_s for e in ev_m]),
            local,
            ref_db,
            np.array([e.time_s for e in ev_m if e.position == 1]),
        )
        row["online_model_prior"] = model_prior["kw"]
        row["online_model_irregular_bars"] = irregular_bars(ev_m, model_prior["meter"])
    if extra:
        row.update(extra)
    return row


AUDIO_EXT = (".wav", ".flac", ".ogg", ".mp3", ".aiff", ".aif")
ANNOT_EXT = (".beats", ".txt", ".csv", ".tsv", ".lab")
_POS_COLUMNS = ("metre_auto", "position", "beat_position", "pos", "bar_position", "beat")


def read_beat_annotation(path: Path) -> tuple[np.ndarray, np.ndarray | None]:
    """Beats (s) and bar positions (1 = downbeat; None when not given) from an annotation
    file: lines ``time [position]`` (whitespace, comma or tab separated; ``#`` comments),
    or a CSV / TSV with a header naming a ``beats`` / ``time`` column (and a position
    column such as ``metre_auto`` or ``position``)."""
    import csv

    text = path.read_text(encoding="utf-8", errors="replace")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"{path}: no beats")
    first = lines[0].replace(",", " ").replace("\t", " ").split()
    try:
        float(first[0])
        header = False
    except ValueError:
        header = True
    if header:
        delim = "\t" if "\t" in lines[0] else ","
        rows = list(csv.DictReader(lines, delimiter=delim))
        keys = {k.strip().lower(): k for k in rows[0]} if rows else {}
        tk = next((keys[k] for k in ("beats", "beat_time", "time", "times") if k in keys), None)
        if tk is None:
            raise ValueError(f"{path}: no beats/time column in {list(keys)}")
        pk = next((keys[k] for k in _POS_COLUMNS if k in keys and keys[k] != tk), None)
        t = np.array([float(r[tk]) for r in rows])
        pos = np.array([float(r[pk]) for r in rows]) if pk else None
    else:
        vals = [ln.replace(",", " ").replace("\t", " ").split() for ln in lines]
        t = np.array([float(v[0]) for v in vals])
        pos = None
        if all(len(v) >= 2 for v in vals):
            try:
                pos = np.array([float(v[1]) for v in vals])
            except ValueError:
                pos = None
    order = np.argsort(t, kind="stable")
    t = t[order]
    return t, (None if pos is None else pos[order])


def _annotation_for(audio: Path) -> Path | None:
    """The annotation of an audio file: same stem with an annotation extension, else the
    only ``.beats`` / beats CSV in a folder holding this one audio file."""
    for ext in ANNOT_EXT:
        cand = audio.with_suffix(ext)
        if cand.is_file():
            return cand
    d = audio.parent
    audios = [f for f in d.iterdir() if f.suffix.lower() in AUDIO_EXT]
    if len(audios) != 1:
        return None
    ann = [f for f in d.iterdir() if f.suffix.lower() == ".beats" or f.name == "beats.csv"]
    return ann[0] if len(ann) == 1 else None


def ds_beats(root: Path | None = None) -> list:
    """Every annotated audio file under ``root`` (default ../shared/data/beats): an audio
    file (wav/flac/ogg/mp3/aiff) with its annotation (:func:`_annotation_for`,
    :func:`read_beat_annotation`). Downbeats where the annotation gives positions."""
    root = Path(root) if root is not None else DATA / "beats"
    out = []
    if not root.is_dir():
        return out
    for audio in sorted(f for f in root.rglob("*") if f.suffix.lower() in AUDIO_EXT):
        ann = _annotation_for(audio)
        if ann is None:
            continue
        try:
            ref, pos = read_beat_annotation(ann)
        except (OSError, ValueError) as e:
            print(f"skipping {audio}: {e}", file=sys.stderr)
            continue
        if ref.size < 2:
            continue
        y, sr = load_audio(audio, mono=False)
        name = audio.parent.name if audio.parent != root else audio.stem
        if "metre_auto" in ann.read_text(errors="replace")[:200]:
            name += " (auto downbeats)"
        db = None if pos is None else ref[pos == 1]
        out.append((name, y, sr, ref, db, None, {"annotation": str(ann.relative_to(root))}))
    return out


def ballroom_truth(entry: dict) -> tuple[np.ndarray, np.ndarray, int]:
    m = 3 if entry["dance_type"] == "W" else 4
    s, e = entry["start_pos"] / 25.0, entry["end_pos"] / 25.0
    n = int(sum(entry["durations"]))
    ibi = (e - s) / n
    beats = s + ibi * np.arange(n)
    db = []
    k = 0
    for d in entry["durations"]:
        db += [k + j for j in range(0, int(d), m)]
        k += int(d)
    return beats, beats[np.array(db, dtype=int)], m


def ds_ballroom(limit: int | None) -> list:
    out = []
    root = DATA / "ballroom"
    for dt in ("W", "C", "R"):
        p = root / "choreography" / f"{dt}.json"
        if not p.is_file():
            continue
        for entry in json.loads(p.read_text()):
            mp3 = root / "music" / dt / f"{entry['dance_id']}.mp3"
            if not mp3.is_file():
                continue
            out.append((f"{dt}_{entry['dance_id']}", mp3, entry))
    if limit:
        out = out[:limit]
    return out


def loo_model_prior(items: list, name: str) -> dict:
    """The live engine's tracker configuration for ballroom piece ``name``: the dance's
    meter and the tempo prior of a model trained on the *other* (not flagged) pieces of the
    same dance (leave one piece out), as ``l2d train`` computes it from their bars."""
    bars = []
    meter = 4
    for n, _, entry in items:
        r_, _, m_ = ballroom_truth(entry)
        if n == name:
            meter = m_
        elif n[0] == name[0] and n not in MISALIGNED:
            bars.append((np.full(max(len(r_) // m_, 1), m_ * float(np.median(np.diff(r_)))), m_))
    tp = tempo_prior_from_bars(
        np.concatenate([b for b, _ in bars]),
        np.concatenate([np.full(b.size, mm) for b, mm in bars]),
    )
    return {"meter": meter, "kw": tempo_prior_kwargs((tp["prior_bpm"], tp["prior_octaves"]))}


EXCERPT_S = 30.0
EXCERPT_OFFSETS_S = (5.0, 40.0)
EXCERPT_WINDOWS_S = ((0.0, 8.0), (8.0, 16.0), (16.0, 24.0))


def eval_excerpts(limit: int | None) -> list:
    """30 s excerpts of the not-flagged ballroom pieces, starting 5 s and 40 s after the
    labelled start (the tracker starts mid-song, as on a 30 s dataset excerpt): local F per
    8 s window (0-8, 8-16, 16-24 s) for the online tracker (generic, and in the live
    engine's configuration), our offline mode (generic) and librosa, so the online
    tracker's warm-up is measured."""
    items = ds_ballroom(limit)
    rows = []
    for name, mp3, entry in items:
        if name in MISALIGNED:
            continue
        ref, _, _ = ballroom_truth(entry)
        prior = loo_model_prior(items, name)
        act = activation_for(name)
        y_all, sr = load_audio(mp3, mono=True)
        for off in EXCERPT_OFFSETS_S:
            t0 = float(ref[0]) + off
            if t0 + EXCERPT_S > ref[-1]:
                continue
            y = y_all[int(t0 * sr) : int((t0 + EXCERPT_S) * sr)]
            r = ref[(ref >= t0) & (ref < t0 + EXCERPT_S)] - t0
            est = {
                "online": np.array([e.time_s for e in run_online(y, sr, activation=act)]),
                "online_model": np.array(
                    [
                        e.time_s
                        for e in run_online(
                            y, sr, meter=prior["meter"], activation=act, **prior["kw"]
                        )
                    ]
                ),
                "offline": np.asarray(track_offline(y, sr).beats, float),
                "librosa": run_librosa(y, sr),
            }
            row = {"file": f"{name}@{off:.0f}s", "offset_s": off}
            for k, b in est.items():
                win = []
                for w0, w1 in EXCERPT_WINDOWS_S:
                    rr = r[(r >= w0) & (r < w1)]
                    ee = b[(b >= w0 - 0.3) & (b < w1 + 0.3)]
                    win.append(
                        local_f(rr, ee, win_s=float(rr[-1] - rr[0]) - 1e-6)[0]
                        if rr.size >= 4
                        else float("nan")
                    )
                # mir_eval's standard protocol also ignores the first 5 s (trim_beats)
                r5 = r[r >= 5.0]
                row[k] = {
                    "localF": local_f(r, b)[0],
                    "window_localF": win,
                    "localF_trim5": local_f(r5, b[b >= 5.0 - 0.3])[0],
                }
            rows.append(row)
            print(
                f"{row['file']}: first 8 s online {row['online']['window_localF'][0]:.3f} "
                f"librosa {row['librosa']['window_localF'][0]:.3f}",
                file=sys.stderr,
                flush=True,
            )
    return rows


def print_excerpts(rows: list) -> None:
    print(f"\n## ballroom 30 s excerpts, mid-song start ({len(rows)} excerpts)\n")
    print(
        "| method | local F, whole excerpt | 0-8 s | 8-16 s | 16-24 s "
        "| whole, first 5 s ignored (mir_eval's trim) |"
    )
    print("|---|---|---|---|---|---|")
    for k in ("online", "online_model", "offline", "librosa"):
        if k not in rows[0]:
            continue
        w = np.array([r[k]["window_localF"] for r in rows], float)
        lf = np.nanmean([r[k]["localF"] for r in rows])
        l5 = np.nanmean([r[k].get("localF_trim5", np.nan) for r in rows])
        ws = " | ".join(f"{v:.3f}" for v in np.nanmean(w, axis=0))
        print(f"| {k} | {lf:.3f} | {ws} | {l5:.3f} |")


SYNTH_CASES = [
    ("4/4 120", dict(meter=4, bpm=120)),
    ("3/4 88 (waltz)", dict(meter=3, bpm=88)),
    ("2/4 140", dict(meter=2, bpm=140)),
    ("4/4 100 syncopated", dict(meter=4, bpm=100, syncopation=True)),
    ("3/4 80->110 ramp", dict(meter=3, bpm=80, bpm_end=110, bars=24)),
    ("4/4 120 jump +15%", dict(meter=4, bpm=120, jump_bar=8, bars=20)),
    ("4/4 120 jump -15%", dict(meter=4, bpm=120, jump_bar=8, jump_factor=0.85, bars=20)),
    ("3/4 96 jump +15%", dict(meter=3, bpm=96, jump_bar=8, bars=20)),
    ("4/4 110 silence 4 s", dict(meter=4, bpm=110, silence_bar=8, bars=20)),
    ("3/4 90 silence 4 s", dict(meter=3, bpm=90, silence_bar=8, bars=20)),
    ("4/4 128 mid-song start", dict(meter=4, bpm=128, start_s=7.3, bars=24)),
    ("4/4 120 stereo 48k", dict(meter=4, bpm=120, sr=48000, stereo=True)),
    ("3/4 90 22.05k", dict(meter=3, bpm=90, sr=22050)),
]


def _relock(ev, tr, t_event: float, bar_s: float) -> dict:
    """Bars after t_event until 4 consecutive beats match (20 ms) and have the right
    bar position; None if never."""
    gt, gp = tr.beats, tr.positions
    after = [e for e in ev if e.time_s >= t_event - 0.05]
    res = {"beats_bars": None, "bars_bars": None}
    ok_b, ok_p = [], []
    for e in after:
        j = int(np.argmin(np.abs(gt - e.time_s)))
        ok_b.append(abs(gt[j] - e.time_s) <= 0.02)
        ok_p.append(ok_b[-1] and gp[j] == e.position)
    for key, ok in (("beats_bars", ok_b), ("bars_bars", ok_p)):
        for i in range(len(ok) - 3):
            if all(ok[i : i + 4]):
                res[key] = max(0.0, (after[i].time_s - t_event) / bar_s)
                break
    return res


def eval_synth() -> list:
    rows = []
    for name, kw in SYNTH_CASES:
        kw = dict(kw)
        sr = kw.pop("sr", 44100)
        bars = kw.pop("bars", 16)
        tr = synth_track(sr, bars=bars, seed=len(rows), **kw)
        meter = tr.meter
        ref_db = tr.beats[tr.positions == 1]
        row = evaluate_file(name, tr.y, sr, tr.beats, ref_db)
        ev = evaluate_file.last_events
        bar_s = meter * float(np.median(np.diff(tr.beats)))
        t4 = tr.beats[0] + 4 * bar_s  # after 4 bars
        # judged inside the ground-truth span: a beat predicted after the music stops is
        # not an error the tracker could avoid
        late = [e for e in ev if t4 <= e.time_s <= tr.beats[-1] + 0.2]
        if "silence" in tr.events:
            a, z = tr.events["silence"]
            late = [e for e in late if not (a - 0.1 <= e.time_s <= z + 4 * bar_s)]
        if "jump_s" in tr.events:
            js = tr.events["jump_s"]
            late = [e for e in late if not (js - 0.1 <= e.time_s <= js + 4 * bar_s)]
        err = []
        pos_ok = []
        for e in late:
            j = int(np.argmin(np.abs(tr.beats - e.time_s)))
            err.append(abs(tr.beats[j] - e.time_s))
            pos_ok.append(tr.positions[j] == e.position)
        err = np.array(err)
        row["synth"] = {
            "n_beats_after_4_bars": len(late),
            "within_20ms": float(np.mean(err <= 0.02)) if err.size else 0.0,
            "max_err_ms": float(1e3 * err.max()) if err.size else None,
            "bar_pos_correct": float(np.mean(pos_ok)) if pos_ok else 0.0,
            "meter_online": row["online_meter"],
            "first_lock_bars": _relock(ev, tr, tr.beats[0], bar_s)["bars_bars"],
        }
        # the live engine passes the model's meter (3 for a waltz model): lock with it given
        ev_m = run_online(tr.y, sr, meter=meter)
        row["synth"]["first_lock_bars_meter_given"] = _relock(ev_m, tr, tr.beats[0], bar_s)[
            "bars_bars"
        ]
        if "jump_s" in tr.events:
            row["synth"]["relock_jump"] = _relock(ev, tr, tr.events["jump_s"], bar_s)
        if "silence" in tr.events:
            row["synth"]["relock_silence"] = _relock(ev, tr, tr.events["silence"][1], bar_s)
        rows.append(row)
    return rows


def fmt(v) -> str:
    return "  -  " if v is None else f"{v:.3f}"


def print_table(title: str, rows: list) -> None:
    print(f"\n## {title}\n")
    print(
        "| file | online F | CMLt | AMLt | dbF | offline F | CMLt | AMLt | dbF | librosa F | CMLt | AMLt |"
    )
    print("|---|" + "---|" * 11)
    for r in rows:
        o, f, lb = r["online"], r["offline"], r["librosa"]
        print(
            f"| {r['file']} | {fmt(o['F'])} | {fmt(o['CMLt'])} | {fmt(o['AMLt'])} | "
            f"{fmt(o['downbeat_F'])} | {fmt(f['F'])} | {fmt(f['CMLt'])} | {fmt(f['AMLt'])} | "
            f"{fmt(f['downbeat_F'])} | {fmt(lb['F'])} | {fmt(lb['CMLt'])} | {fmt(lb['AMLt'])} |"
        )
    if rows:
        mean = {
            k: {
                m: np.mean([r[k][m] for r in rows if r[k].get(m) is not None] or [np.nan])
                for m in ("F", "CMLt", "AMLt", "downbeat_F")
                if m in rows[0][k]
            }
            for k in ("online", "offline", "librosa")
        }
        o, f, lb = mean["online"], mean["offline"], mean["librosa"]
        print(
            f"| **mean ({len(rows)})** | {fmt(o['F'])} | {fmt(o['CMLt'])} | {fmt(o['AMLt'])} | "
            f"{fmt(o['downbeat_F'])} | {fmt(f['F'])} | {fmt(f['CMLt'])} | {fmt(f['AMLt'])} | "
            f"{fmt(f['downbeat_F'])} | {fmt(lb['F'])} | {fmt(lb['CMLt'])} | {fmt(lb['AMLt'])} |"
        )


def print_ballroom_summary(rows: list) -> None:
    print("\n## ballroom summary (grid-robust measures)\n")
    print(
        "| set | n | method | local F (8 s, best shift) | local downbeat F | tempo Acc1 "
        "| tempo Acc2 | grid F | meter correct | irregular bars |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for label, sel in (
        ("not flagged", [r for r in rows if not r["misaligned_flag"]]),
        (
            "not flagged, start_pos > 0",
            [r for r in rows if not r["misaligned_flag"] and r["start_pos"] > 0],
        ),
        ("flagged", [r for r in rows if r["misaligned_flag"]]),
        ("all", rows),
    ):
        if not sel:
            continue
        for k in ("online", "online_model", "offline", "librosa"):
            if not all(k in r for r in sel):
                continue
            lf = np.nanmean([r[k]["localF"] for r in sel])
            a1 = np.mean([r[k]["tempo_acc1"] for r in sel])
            a2 = np.mean([r[k]["tempo_acc2"] for r in sel])
            gf = np.mean([r[k]["F"] for r in sel])
            ldb = [r[k].get("local_downbeat_F") for r in sel]
            ldb = [v for v in ldb if v is not None]
            ld = f"{np.mean(ldb):.3f}" if ldb else "-"
            if k == "librosa":
                mc = "-"
            elif k == "online_model":
                mc = "given"
            else:
                mk = "online_meter" if k == "online" else "offline_meter"
                mc = f"{np.mean([r[mk] == r['true_meter'] for r in sel]):.3f}"
            irr = [r.get(f"{k}_irregular_bars") for r in sel]
            irr = [v for v in irr if v is not None]
            ib = f"{np.mean(irr):.3f}" if irr else "-"
            print(
                f"| {label} | {len(sel)} | {k} | {lf:.3f} | {ld} | {a1:.3f} | {a2:.3f} | "
                f"{gf:.3f} | {mc} | {ib} |"
            )


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--datasets",
        nargs="+",
        default=["beats", "ballroom", "excerpts", "synth"],
        choices=["beats", "ballroom", "excerpts", "synth"],
        help="which sets to run (default all)",
    )
    ap.add_argument("--limit", type=int, default=None, help="ballroom: first N pieces only")
    ap.add_argument(
        "--beats-dir",
        type=Path,
        default=None,
        help="the 'beats' dataset: any folder of annotated audio (audio files with a "
        "same-stem .beats/.txt/.csv/.tsv/.lab of 'time [position]' lines or a CSV with a "
        "beats/time column; or one audio + one .beats per subfolder); default "
        "../shared/data/beats",
    )
    ap.add_argument(
        "--activation",
        default="learned",
        help="online tracker's beat activation: learned (shipped weights, default), flux "
        "(hand-made) or a weights .npz",
    )
    ap.add_argument(
        "--activation-folds",
        type=Path,
        default=None,
        help="folder with fold0.npz / fold1.npz (python -m learn2dance.offline.training.beat_activation "
        "--hold-out-fold K): every ballroom piece and excerpt is tracked with the weights "
        "that did not see it. Without it the shipped weights, trained on these pieces, are "
        "used on them (a warning says so)",
    )
    ap.add_argument("--json", default=None, help="write all per-file results here")
    return ap.parse_args(argv)


def set_activation(args: argparse.Namespace) -> None:
    """The online tracker's activation weights, per piece with --activation-folds."""
    ACTIVATION["default"] = args.activation
    if args.activation_folds is not None:
        from learn2dance.offline.training.beat_activation import fold_of

        folds = fold_of([n for n, _, _ in ds_ballroom(None)])
        ACTIVATION["piece"] = {
            n: str(args.activation_folds / f"fold{k}.npz") for n, k in folds.items()
        }
    elif args.activation == "learned" and {"ballroom", "excerpts"} & set(args.datasets):
        print(
            "warning: the shipped learned activation was trained on the ballroom pieces; "
            "give --activation-folds DIR for held-out scores",
            file=sys.stderr,
        )


def eval_ballroom(limit: int | None) -> list[dict]:
    """Every ballroom piece (up to ``limit``), its tables printed; the per-file rows."""
    rows = []
    items = ds_ballroom(limit)
    for i, (name, mp3, entry) in enumerate(items):
        ref, ref_db, m = ballroom_truth(entry)
        prior = loo_model_prior(items, name)
        y, sr = load_audio(mp3, mono=False)
        y = y[: int((ref[-1] + 3.0) * sr)]  # audio up to the end of the labelled span
        r = evaluate_file(
            name,
            y,
            sr,
            ref,
            ref_db,
            local=True,
            model_prior=prior,
            extra={
                "misaligned_flag": name in MISALIGNED,
                "label_bpm": 60.0 / float(np.median(np.diff(ref))),
                "true_meter": m,
                "start_pos": entry["start_pos"],
            },
        )
        rows.append(r)
        print(
            f"[{i + 1}/{len(items)}] {name}: localF online {r['online']['localF']:.3f}  "
            f"online+model {r['online_model']['localF']:.3f}  offline "
            f"{r['offline']['localF']:.3f}  librosa {r['librosa']['localF']:.3f}  tempo "
            f"{r['online']['tempo_bpm'] or 0:.1f} / {r['online_model']['tempo_bpm'] or 0:.1f} "
            f"(labels {r['label_bpm']:.1f})",
            file=sys.stderr,
            flush=True,
        )
    print_table(
        "ballroom, pieces not flagged (approximate grid ground truth)",
        [r for r in rows if not r["misaligned_flag"]],
    )
    print_table(
        "ballroom, pieces flagged misaligned in DATA.md",
        [r for r in rows if r["misaligned_flag"]],
    )
    print_ballroom_summary(rows)
    return rows


def print_synth(rows: list[dict]) -> None:
    print_table("synthetic (exact ground truth)", rows)
    print(
        "\n| case | beats <=20 ms (after 4 bars) | max err ms | bar pos correct | meter | "
        "first bar lock (bars) | same, meter given | re-lock beats / bars (bars after event) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        s = r["synth"]
        rl = s.get("relock_jump") or s.get("relock_silence")
        rl_s = "-" if rl is None else f"{fmt(rl['beats_bars'])} / {fmt(rl['bars_bars'])}"
        print(
            f"| {r['file']} | {s['within_20ms']:.3f} | {fmt(s['max_err_ms'])} | "
            f"{s['bar_pos_correct']:.3f} | {s['meter_online']} | {fmt(s['first_lock_bars'])} | "
            f"{fmt(s['first_lock_bars_meter_given'])} | {rl_s} |"
        )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    set_activation(args)
    out: dict = {}
    if "beats" in args.datasets:
        rows = [
            evaluate_file(n, y, sr, ref, db, extra=ex)
            for n, y, sr, ref, db, _, ex in ds_beats(args.beats_dir)
        ]
        out["beats"] = rows
        print_table("beats/ (human annotations)", rows)
    if "ballroom" in args.datasets:
        out["ballroom"] = eval_ballroom(args.limit)
    if "excerpts" in args.datasets:
        rows = eval_excerpts(args.limit)
        out["excerpts"] = rows
        print_excerpts(rows)
    if "synth" in args.datasets:
        out["synth"] = rows = eval_synth()
        print_synth(rows)
    if args.json:
        from tests.benchmarks import record

        record.write(
            args.json,
            "tests.benchmarks.eval_beats",
            "Beat and bar tracking (mir_eval beat F-measure; librosa side by side)",
            headline(out),
            out,
            argv,
        )
    return 0


def _mean(rows: list, method: str, key: str) -> float:
    v = [r[method][key] for r in rows if r.get(method, {}).get(key) is not None]
    return float(np.nanmean(v)) if v else float("nan")


def headline(out: dict) -> list[dict]:
    """The headline numbers of a run, for docs/results.md."""
    from tests.benchmarks.record import figure

    methods = (("online", "ours online"), ("offline", "ours offline"), ("librosa", "librosa"))
    figs = []
    for ds, label in (("beats", "beats/ clips"), ("synth", "synthetic tracks")):
        rows = out.get(ds) or []
        for k, name in methods:
            if rows:
                figs.append(
                    figure(f"{label} ({len(rows)}): beat F, {name}", _mean(rows, k, "F"), digits=3)
                )
    rows = [r for r in out.get("ballroom") or [] if not r["misaligned_flag"]]
    for k, name in (("online_model", "ours online, live-engine configuration"), *methods):
        if rows:
            figs.append(
                figure(
                    f"ballroom, {len(rows)} pieces not flagged: local beat F, {name}",
                    _mean(rows, k, "localF"),
                    digits=3,
                    readme=k == "online_model",
                )
            )
    rows = out.get("excerpts") or []
    for k, name in (("online_model", "ours online, live-engine configuration"), *methods):
        if rows:
            figs.append(
                figure(
                    f"ballroom, {len(rows)} excerpts of 30 s from mid-song: local beat F, {name}",
                    _mean(rows, k, "localF"),
                    digits=3,
                )
            )
    return figs


if __name__ == "__main__":
    sys.exit(main())
