"""music21 corpus works as note events on an exact beat grid.

A work is usable when it has one time signature throughout whose beat count is 2, 3 or 4
(2/4, 2/2, 6/8, 6/4 -> 2; 3/4, 3/8 is refused (one beat per bar), 9/8, 3/2 -> 3; 4/4,
12/8 -> 4; the beat is music21's ``TimeSignature.beatDuration``) and whose measures are
all full bars except a pickup at the start and a short last bar. The pickup and the short
last bar are dropped, so the body starts on a downbeat and can be looped; beats are then
at ``k * beat_ql`` quarter notes, position ``k % meter + 1``.

:func:`accompaniment` adds a bass note on each downbeat and chords on the other beats
(the key's I, IV, V or vi triad that best fits each bar's melody), for the many one-line
folk tunes; :func:`drum_pattern` adds a kit part (kick / snare / hat per meter).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: corpus folders used, in order (dance and folk tunes first); others are not used
CORPUS_FOLDERS = ("ryansMammoth", "essenFolksong", "oneills1850", "nottingham-dataset", "bach")
SCORE_EXT = (".abc", ".mxl", ".xml", ".musicxml", ".krn")


@dataclass
class Work:
    """A usable work: ``notes`` (N, 5) = onset_ql, dur_ql, midi pitch, part, velocity;
    ``meter`` beats per bar; ``beat_ql`` quarter notes per beat; ``n_beats`` in the body;
    ``key_tonic`` (pitch class) and ``minor``."""

    spec: str
    notes: np.ndarray
    meter: int
    beat_ql: float
    n_beats: int
    n_parts: int
    key_tonic: int = 0
    minor: bool = False
    extra: dict = field(default_factory=dict)


def work_specs(max_per_file: int = 40) -> list[str]:
    """Every candidate work as ``"folder/file.abc#n"`` (an ABC opus: tune number n) or
    ``"folder/file"``, in a fixed order (no parsing: opus files are listed by scanning
    their ``X:`` lines)."""
    from music21 import corpus

    out = []
    paths = sorted(str(p) for p in corpus.getCorePaths())
    for folder in CORPUS_FOLDERS:
        for p in paths:
            rel = p.split("/corpus/", 1)[-1]
            if not rel.startswith(folder + "/") or not rel.endswith(SCORE_EXT):
                continue
            if p.endswith(".abc"):
                with open(p, encoding="utf-8", errors="replace") as f:
                    nums = [ln[2:].strip() for ln in f if ln.startswith("X:")]
                nums = [n for n in nums if n.isdigit()]
                if len(nums) > 1:
                    out += [f"{rel}#{n}" for n in nums[:max_per_file]]
                    continue
            out.append(rel)
    return out


def parse(spec: str):
    """The music21 score of a spec from :func:`work_specs`."""
    from music21 import corpus

    if "#" in spec:
        rel, num = spec.rsplit("#", 1)
        return corpus.parse(rel, number=int(num))
    return corpus.parse(spec)


def _meter_of(score) -> tuple[int, float, float] | None:
    """(beats per bar, beat length, bar length) in quarter notes, or None."""
    tss = list(score.recurse().getElementsByClass("TimeSignature"))
    if not tss or len({t.ratioString for t in tss}) != 1:
        return None
    ts = tss[0]
    m = int(ts.beatCount)
    if m not in (2, 3, 4):
        return None
    return m, float(ts.beatDuration.quarterLength), float(ts.barDuration.quarterLength)


def _body_span(part, bar_ql: float) -> tuple[float, float] | None:
    """Offsets (ql) of the longest stretch of whole bars (at least 4): a short measure
    followed by one that completes the bar (a section's pickup) counts as one bar."""
    ms = [
        (float(m.offset), float(m.duration.quarterLength))
        for m in part.getElementsByClass("Measure")
    ]
    bars = []  # bar start offsets
    i = 0
    while i < len(ms):
        o, d = ms[i]
        if abs(d - bar_ql) < 1e-6:
            bars.append(o)
            i += 1
        elif i + 1 < len(ms) and abs(d + ms[i + 1][1] - bar_ql) < 1e-6:
            bars.append(o)
            i += 2
        else:
            bars.append(None)
            i += 1
    best, run = (0, 0), 0
    for j, o in enumerate(bars):
        if o is None:
            run = 0
            continue
        contiguous = run > 0 and abs(o - bars[j - 1] - bar_ql) < 1e-6
        run = run + 1 if contiguous else 1
        if run > best[1] - best[0]:
            best = (j - run + 1, j + 1)
    if best[1] - best[0] < 4:
        return None
    return bars[best[0]], bars[best[1] - 1] + bar_ql


def load(spec: str) -> Work | None:
    """Parse a work and return its body as a :class:`Work`, or None when not usable."""
    try:
        score = parse(spec)
    except Exception:  # noqa: BLE001 - a corpus file music21 cannot read is skipped
        return None
    if not hasattr(score, "parts") or len(score.parts) == 0:
        return None
    met = _meter_of(score)
    if met is None:
        return None
    meter, beat_ql, bar_ql = met
    span = _body_span(score.parts[0], bar_ql)
    if span is None:
        return None
    start, end = span
    rows = []
    for pi, part in enumerate(score.parts[:4]):
        for n in part.flatten().notes:
            on = float(n.offset) - start
            if on < -1e-6 or on >= end - start - 1e-6:
                continue
            dur = max(float(n.duration.quarterLength), 0.125)
            for p in n.pitches:
                rows.append((on, dur, int(p.midi), pi, 80))
    if len(rows) < 16:
        return None
    tonic, minor = 0, False
    try:
        k = score.analyze("key")
        tonic, minor = int(k.tonic.pitchClass), k.mode == "minor"
    except Exception:  # noqa: BLE001 - no key: C major accompaniment
        pass
    n_beats = int(round((end - start) / beat_ql))
    return Work(
        spec,
        np.array(rows, float),
        meter,
        beat_ql,
        n_beats,
        min(len(score.parts), 4),
        tonic,
        minor,
    )


def _triads(tonic: int, minor: bool) -> list[tuple[int, int, int]]:
    third = 3 if minor else 4
    out = []
    for deg, qual in (
        (0, third),
        (5, third),
        (7, 4),
        (9 if not minor else 8, 3 if not minor else 4),
    ):
        r = (tonic + deg) % 12
        out.append((r, (r + qual) % 12, (r + 7) % 12))
    return out


def accompaniment(work: Work, rng: np.random.Generator) -> np.ndarray:
    """Bass on each downbeat, chord on the other beats (rows like ``Work.notes``, parts
    10 = bass, 11 = chords)."""
    triads = _triads(work.key_tonic, work.minor)
    bar_ql = work.meter * work.beat_ql
    n_bars = work.n_beats // work.meter
    notes = work.notes
    rows = []
    for b in range(n_bars):
        a, z = b * bar_ql, (b + 1) * bar_ql
        sel = notes[(notes[:, 0] >= a) & (notes[:, 0] < z)]
        hist = np.zeros(12)
        for _on, dur, p, _, _ in sel:
            hist[int(p) % 12] += dur
        score = [hist[list(t)].sum() + (0.1 if i == 0 else 0.0) for i, t in enumerate(triads)]
        root, third, fifth = triads[int(np.argmax(score))]
        for k in range(work.meter):
            on = a + k * work.beat_ql
            if k == 0:
                rows.append((on, work.beat_ql * 0.9, 36 + root, 10, 90))
            else:
                for pc in (root, third, fifth):
                    rows.append((on, work.beat_ql * 0.6, 60 + pc - (12 if pc > 7 else 0), 11, 60))
        if rng.random() < 0.3 and work.meter >= 3:  # a second bass note mid-bar
            rows.append((a + 2 * work.beat_ql, work.beat_ql * 0.9, 43 + root, 10, 70))
    return np.array(rows, float).reshape(-1, 5)


#: General MIDI percussion keys
KICK, SNARE, HAT, RIDE = 36, 38, 42, 51


def drum_pattern(work: Work, rng: np.random.Generator) -> np.ndarray:
    """A kit part (part 9) with a pattern drawn per work: kick on the downbeat (and
    mid-bar in 4), snare / hat elsewhere, sometimes off-beat hats or a syncopated kick."""
    bq = work.beat_ql
    style = int(rng.integers(0, 3))
    rows = []
    for k in range(work.n_beats):
        on = k * bq
        pos = k % work.meter
        if pos == 0:
            rows.append((on, 0.2, KICK, 9, 110))
        elif work.meter == 4 and pos == 2 and style != 2:
            rows.append((on, 0.2, KICK, 9, 90))
        if pos > 0 and (style != 1 or pos % 2 == 1):
            rows.append((on, 0.2, SNARE, 9, 70 + 20 * (pos % 2)))
        rows.append((on, 0.1, HAT if style != 2 else RIDE, 9, 60))
        if style >= 1:
            rows.append((on + bq / 2, 0.1, HAT, 9, 45))
        if style == 2 and rng.random() < 0.2:
            rows.append((on + bq / 2, 0.2, KICK, 9, 70))
    return np.array(rows, float)
