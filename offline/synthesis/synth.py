"""``l2d synth``: music in, a choreography and its motion out (paper Sections III-B and IV).

Pipeline: bars (tracked in the audio, or read from ``--bars``) -> CSCC per bar
(:mod:`learn2dance.realtime.choreography.cscc`) -> figure decoding with the model's decoders
(:class:`learn2dance.realtime.choreography.model.DanceModel`) -> motion with the dance figure models
(:class:`learn2dance.realtime.motion.figure_models.FigureModels`) -> ``OUT.json`` + ``OUT.bvh``.

Bars file (``--bars FILE``), JSON, one of:

- ``{"bars": [t_0, t_1, ..., t_T]}``: T + 1 bar boundaries in seconds (the corpus
  ``piece.json`` format; bar i is ``[t_i, t_{i+1})``);
- ``{"downbeats": [d_0, ..., d_{T-1}]}``: bar start times in seconds (e.g. the ``l2d beats``
  output); the last bar ends one median bar length after its start (or at the audio end);
- a bare JSON list of boundary times ``[t_0, ..., t_T]``.

Times must increase. Output motion frame k is at ``k / fps`` s; before the first bar the
first pose is held, after the last bar the last pose (the BVH lasts as long as the music).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from learn2dance.realtime.beats.offline import track_offline
from learn2dance.realtime.beats.tracker import downbeats_to_bars, tempo_prior_kwargs
from learn2dance.realtime.choreography.online_decoder import DEFAULT_MODE
from learn2dance.realtime.errors import CorpusError, ModelError, ParameterError
from learn2dance.realtime.motion.figure_models import (
    DEFAULT_BEAT_ACCENT,
    DEFAULT_DEVIATION_SMOOTH,
    FigureModels,
    bar_phase_knots,
    beat_accent_inverse,
    check_beat_accent,
)
from learn2dance.realtime.paths import check_output_path

#: CLI mode -> decoder name of learn2dance.realtime.choreography.decoding
MODES = {
    "best": "single_best",
    "likely": "likely",
    "exchangeable": "exchangeable",
    "acoustic": "acoustic_only",
    "figure": "figure_only",
}


def read_bars_file(path: str | Path, duration_s: float | None = None) -> np.ndarray:
    """Bar boundaries (T + 1,) in seconds from a bars JSON file (formats: module doc)."""
    p = Path(path)
    if not p.is_file():
        raise CorpusError(p, None, "bars file not found")
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CorpusError(p, None, f"not valid JSON ({e})") from e
    field = "bars"
    if isinstance(d, dict) and "bars" in d:
        vals = d["bars"]
    elif isinstance(d, dict) and "downbeats" in d:
        field = "downbeats"
        vals = d["downbeats"]
    elif isinstance(d, list):
        field = "(list)"
        vals = d
    else:
        raise CorpusError(p, None, "expected {'bars': [...]}, {'downbeats': [...]} or a list")
    try:
        t = np.array([float(v[0] if isinstance(v, list) else v) for v in vals], float)
    except (TypeError, ValueError):
        raise CorpusError(p, field, "must be a list of times in seconds") from None
    if not np.all(np.isfinite(t)):
        raise CorpusError(p, field, "times must be finite")
    if field == "downbeats":
        t = downbeats_to_bars(t, duration_s)
    if t.size < 2:
        raise CorpusError(p, field, "need at least one bar (2 boundaries)")
    if np.any(np.diff(t) <= 0):
        i = int(np.nonzero(np.diff(t) <= 0)[0][0]) + 1
        raise CorpusError(p, f"{field}[{i}]", "times must increase")
    if t[0] < 0:
        raise CorpusError(p, f"{field}[0]", "must be >= 0 s")
    return t


def track_bars(
    y: np.ndarray,
    sr: int,
    meter: int,
    *,
    with_beats: bool = False,
    tempo_prior: tuple[float, float] | None = None,
    meters: tuple[int, ...] | None = None,
    with_meter: bool = False,
):
    """Bar boundaries (s) tracked in the audio with ``realtime.beats.track_offline``.
    With ``with_beats=True`` returns ``(bars, beats)`` (both in seconds), with
    ``with_meter=True`` also the tracked meter: ``(bars, beats, meter)``. ``tempo_prior``
    (BPM, octaves): the model's training tempo as the tracker's prior (see
    ``DanceModel.tempo_prior``); None = the tracker's default. ``meters``: estimate the
    meter among these (a multi-meter model's ``tracked_meters``) instead of ``meter``."""
    duration = y.shape[0] / sr
    kw = tempo_prior_kwargs(tempo_prior)
    if meters is not None and len(meters) > 1:
        r = track_offline(y, sr, meter=None, meters=tuple(meters), **kw)
    else:
        r = track_offline(y, sr, meter=meter if meter in (2, 3, 4) else None, **kw)
    bars = downbeats_to_bars(np.asarray(r.downbeats, float), duration)
    beats = np.asarray(r.beats, float)
    if bars.size < 2:
        raise ParameterError("could not track at least one bar in the audio (try --bars)")
    if with_meter:
        return bars, beats, int(r.meter)
    return (bars, beats) if with_beats else bars


def bar_frame_starts(bar_times: np.ndarray, fps: float) -> np.ndarray:
    """First output frame of each bar (and of the end): ``ceil(t * fps)``."""
    return np.ceil(np.asarray(bar_times, float) * fps - 1e-9).astype(int)


def synthesize_motion(
    fm: FigureModels,
    units: list[str],
    bar_times: np.ndarray,
    frame_times: np.ndarray,
    rng: np.random.Generator,
    *,
    beats: np.ndarray | None = None,
    accent: float = 0.0,
    **gen: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """Motion at ``frame_times`` (s) for bars ``bar_times`` (T + 1,) with units (T,).

    Each bar is generated on its own grid of ``round(duration * model fps)`` samples
    (:meth:`FigureModels.generate_sequence`, which smooths the boundaries), then sampled at
    the exact frame times (linear interpolation of the unwrapped angles), so the motion
    is in phase with the bars to a fraction of a frame at any output fps. With ``beats``
    (s) and the ``meter`` keyword, each bar's phase is beat-warped
    (:func:`~learn2dance.realtime.motion.figure_models.bar_phase_knots`), as in training. ``accent``
    (with ``meter``) time-warps each beat (:func:`~learn2dance.realtime.motion.figure_models.beat_accent`;
    0 = none). Frames before
    the first bar hold the first pose, frames after the last bar hold the last one.

    Returns ``(root_pos (F, 3), angles (F, J, 3))``.
    """
    accent = check_beat_accent(accent)
    bt = np.asarray(bar_times, float)
    if len(units) != bt.size - 1:
        raise ParameterError(f"{len(units)} units for {bt.size - 1} bars")
    dur = np.diff(bt)
    n = np.maximum(1, np.round(dur * fm.fps).astype(int))
    root, ang = fm.generate_sequence(units, list(n), rng, **gen)
    # sample times of the virtual frames
    # each bar's sample j is at bar phase j / n_i; with music beats, phase is beat-warped
    meter = int(gen.get("meter") or 0)
    ts = []
    for i in range(len(n)):
        kt, kp = bar_phase_knots(bt[i], bt[i + 1], beats, meter)
        ph = beat_accent_inverse(np.arange(n[i]) / n[i], meter, accent)
        ts.append(np.interp(ph, kp, kt))
    ts = np.concatenate(ts)
    flat = np.unwrap(ang.reshape(ang.shape[0], -1), period=360.0, axis=0)
    ft = np.asarray(frame_times, float)
    out_a = np.stack([np.interp(ft, ts, flat[:, d]) for d in range(flat.shape[1])], axis=1)
    out_r = np.stack([np.interp(ft, ts, root[:, d]) for d in range(3)], axis=1)
    out_a = fm.clip(out_a.reshape(ft.size, -1, 3)) if gen.get("clip", True) else out_a
    return out_r, out_a.reshape(ft.size, -1, 3)


def decode_units(
    model: Any,
    y: np.ndarray,
    sr: int,
    bar_times: np.ndarray,
    mode: str,
    seed: int,
    meter: int | None = None,
) -> list[str]:
    """Decode a bar-unit label per bar from the audio with the model's decoder ``mode``.
    ``meter``: the bars' tracked meter; a multi-meter model then dances them with the
    units of that meter (``DanceModel.meter_penalty``)."""
    from learn2dance.realtime.choreography.cscc import bar_features, cscc, frame_times

    if mode not in MODES:
        raise ParameterError(f"mode must be one of {sorted(MODES)}, got {mode!r}")
    feats = cscc(y, sr, model.features)
    times = frame_times(feats.shape[0], model.features)
    bars = bar_features(feats, times, bar_times)
    log_b = model.score_bars(bars)
    pen = model.meter_penalty(meter)
    if pen is not None:
        log_b = np.asarray(log_b) + pen[None, :]
    return model.decode(log_b, mode=MODES[mode], seed=seed)


def output_stem(out: str | Path) -> Path:
    """The path stem of ``OUT.json`` / ``OUT.bvh`` (a ``.json`` / ``.bvh`` suffix is dropped)."""
    stem = Path(out)
    return stem.with_suffix("") if stem.suffix in (".json", ".bvh") else stem


def relative_to_dir(path: str | Path, base: str | Path) -> str:
    """``path`` written relative to the directory ``base`` (absolute when that is not
    possible, e.g. another drive), so that a JSON in ``base`` finds it from any cwd."""
    p = Path(path).absolute()
    try:
        return Path(os.path.relpath(p, Path(base).absolute())).as_posix()
    except ValueError:
        return str(p)


def _music_bars(
    model: Any,
    y: np.ndarray,
    sr: int,
    bars_file: str | Path | None,
    model_tempo: bool,
    say: Callable[[str], None],
) -> MusicBars:
    """The bars to dance: from ``bars_file``, else tracked; cut to the audio (>= 1 bar)."""
    duration = y.shape[0] / sr
    if bars_file is not None:
        mb = MusicBars(read_bars_file(bars_file, duration), None, None, f"file {bars_file}")
    else:
        mb = _track_music_bars(model, y, sr, model_tempo, say)
    bar_times = mb.bar_times[mb.bar_times <= duration + 0.05]
    if bar_times.size < 2:
        raise ParameterError("no complete bar inside the audio")
    return MusicBars(bar_times, mb.beat_times, mb.meter, mb.source)


def synth(
    model_dir: str | Path,
    audio: str | Path,
    out: str | Path,
    *,
    mode: str = DEFAULT_MODE,
    bars_file: str | Path | None = None,
    seed: int = 0,
    fps: float = 30.0,
    video: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
    model_tempo: bool = True,
    ground: bool = True,
    **gen: Any,
) -> dict[str, Any]:
    """Run the whole pipeline and write ``OUT.json`` and ``OUT.bvh``; return the summary.

    ``out`` is the output path stem (``.json`` / ``.bvh`` suffixes are replaced).
    ``model_tempo``: centre the beat tracker's tempo prior on the model's training tempo.
    ``ground``: ground the motion and lock planted feet frame by frame, as the live engine
    does (:mod:`learn2dance.realtime.motion.grounding`).
    """
    from learn2dance.realtime.audio.content import check_music
    from learn2dance.realtime.audio.files import load_audio
    from learn2dance.realtime.choreography.model import DanceModel
    from learn2dance.realtime.motion.bvh import write_bvh

    stem = _check_synth_options(out, mode, fps, video)
    say = progress or (lambda s: None)
    model = DanceModel.load(model_dir)
    fm = _figure_models_of(model, model_dir)
    y, sr = load_audio(audio, sr=model.sample_rate)
    check_music(y, sr, audio)  # silence, DC or noise: a clear error, not a dance
    duration = y.shape[0] / sr
    mb = _music_bars(model, y, sr, bars_file, model_tempo, say)
    bar_times, beat_times, meter, bar_src = mb.bar_times, mb.beat_times, mb.meter, mb.source
    say(f"{bar_times.size - 1} bars ({bar_src}); decoding figures ({mode}) ...")
    units = decode_units(model, y, sr, bar_times, mode, seed, meter=meter)
    say("generating motion ...")
    n_out = max(1, int(np.ceil(duration * fps - 1e-9)))
    ft = np.arange(n_out) / fps
    gen.setdefault("meter", int(meter or model.meter))
    gen.setdefault("accent", DEFAULT_BEAT_ACCENT)
    gen.setdefault("smooth", DEFAULT_DEVIATION_SMOOTH)
    root, ang = synthesize_motion(
        fm, units, bar_times, ft, np.random.default_rng(seed), beats=beat_times, **gen
    )
    root, ang, ground = _grounded(fm, root, ang, fps, ground)
    try:
        stem.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ParameterError(f"-o {out}: cannot create {stem.parent} ({e})") from e
    bvh_path = write_bvh(stem.with_suffix(".bvh"), fm.skeleton, root, ang, fps)
    summary = _synth_summary(
        model_dir, audio, stem, mode, seed, fps, duration, mb, int(meter or model.meter)
    )
    summary.update(n_frames=int(n_out), grounded=bool(ground), bvh=bvh_path.name)
    summary["bars"] = _bar_summaries(bar_times, units, fps)
    stem.with_suffix(".json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    if video is not None:
        say(f"rendering {n_out} frames to {video} ...")
        _render_synth_video(video, fm, root, ang, fps, audio, summary)
    return summary


def _synth_summary(
    model_dir: str | Path,
    audio: str | Path,
    stem: Path,
    mode: str,
    seed: int,
    fps: float,
    duration: float,
    mb: MusicBars,
    meter: int,
) -> dict[str, Any]:
    """The head of ``OUT.json``: what was danced, to what, with which decoder and bars
    (``synth`` adds the frame count, grounding, the BVH name and the bars)."""
    return {
        # relative to OUT.json's directory, as "bvh" is (see resolve_synth_path)
        "model": relative_to_dir(model_dir, stem.parent),
        "audio": relative_to_dir(audio, stem.parent),
        "mode": mode,
        "decoder": MODES[mode],
        "seed": int(seed),
        "fps": float(fps),
        "duration_s": round(duration, 6),
        "bars_source": mb.source,
        "meter": meter,
    }


def _render_synth_video(
    video: str | Path,
    fm: FigureModels,
    root: np.ndarray,
    ang: np.ndarray,
    fps: float,
    audio: str | Path,
    summary: dict[str, Any],
) -> None:
    """Render the dance of ``summary`` to ``video`` (with the music) and note it there."""
    render_video(
        video, fm, root, ang, fps, audio=audio, bars=summary["bars"], meter=summary["meter"]
    )
    summary["video"] = str(video)


def _grounded(
    fm: FigureModels, root: np.ndarray, ang: np.ndarray, fps: float, ground: bool
) -> tuple[np.ndarray, np.ndarray, bool]:
    """The motion grounded (``ground`` and a skeleton with two legs), and whether it is."""
    from learn2dance.realtime.motion.grounding import (
        can_ground,
        generated_settings,
        ground_motion,
    )

    if not (ground and can_ground(fm.skeleton)):
        return root, ang, False
    root, ang = ground_motion(fm.skeleton, root, ang, fps, generated_settings())
    return root, ang, True


def _check_synth_options(out: str | Path, mode: str, fps: float, video: str | Path | None) -> Path:
    """Check :func:`synth`'s options and output paths before the slow steps (not when
    writing them); returns the output path stem."""
    from learn2dance.realtime.outputs.video import check_video_path

    if not fps > 0:
        raise ParameterError(f"--fps must be > 0, got {fps}")
    if mode not in MODES:
        raise ParameterError(f"--mode must be one of {'|'.join(MODES)}, got {mode!r}")
    stem = output_stem(out)
    for suffix in (".json", ".bvh"):
        check_output_path(stem.with_suffix(suffix), kind="file", option="-o")
    if video is not None:
        check_video_path(video, option="--video")
    return stem


@dataclass
class MusicBars:
    """The bars :func:`synth` dances to: boundaries (T + 1,) s, the tracked beats (s; None
    for a bars file), the music's meter when estimated (multi-meter models; else None)
    and where the bars came from (``bars_source`` of OUT.json)."""

    bar_times: np.ndarray
    beat_times: np.ndarray | None
    meter: int | None
    source: str


def _figure_models_of(model: Any, model_dir: str | Path) -> FigureModels:
    """The dance figure models H^d of a loaded ``DanceModel`` (from ``model_dir``)."""
    if model.figure_models_meta is None or model.figure_models_arrays is None:
        raise ModelError(
            Path(model_dir) / "model.json",
            "no figure_models section: train on a corpus with motion to synthesize motion",
        )
    return model.figure_models  # built from that section by DanceModel


def _track_music_bars(
    model: Any, y: np.ndarray, sr: int, model_tempo: bool, say: Callable[[str], None]
) -> MusicBars:
    """Bars and beats tracked in the audio ``y`` for ``model`` (the meter estimated among
    the model's tracked meters when it has several)."""
    if int(model.meter) not in (2, 3, 4):
        say(
            f"note: the model's meter ({model.meter} beats per bar) is not one the beat "
            "tracker follows (2, 3, 4): it estimates the meter of the music"
        )
    multi = model.tracked_meters if len(model.tracked_meters) > 1 else ()
    say(
        "tracking beats and bars"
        + (f" (meter estimated among the model's {multi})" if multi else "")
        + " ..."
    )
    bar_times, beat_times, bar_meter = track_bars(
        y,
        sr,
        int(model.meter),
        with_meter=True,
        tempo_prior=model.tempo_prior if model_tempo else None,
        meters=multi or None,
    )
    return MusicBars(bar_times, beat_times, bar_meter if multi else None, "tracked")


def _bar_summaries(bar_times: np.ndarray, units: list[str], fps: float) -> list[dict[str, Any]]:
    """The ``bars`` list of OUT.json: per bar its index, start, duration, unit label and
    first output frame."""
    return [
        {
            "index": i,
            "start_s": round(float(bar_times[i]), 6),
            "duration_s": round(float(bar_times[i + 1] - bar_times[i]), 6),
            "label": u,
            "first_frame": int(np.ceil(bar_times[i] * fps - 1e-9)),
        }
        for i, u in enumerate(units)
    ]


def render_video(
    path: str | Path,
    fm: FigureModels,
    root_pos: np.ndarray,
    angles: np.ndarray,
    fps: float,
    *,
    audio: str | Path | None = None,
    bars: list[dict] | None = None,
    meter: int = 4,
    size: tuple[int, int] = (640, 360),
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Render motion (F frames at ``fps``) with the avatar renderer (headless EGL) to an
    .mp4, muxing ``audio`` when given. ``bars`` (the OUT.json bar list) drives the HUD."""
    import imageio_ffmpeg

    from learn2dance.realtime.engine.sinks import BarInfo, PoseFrame
    from learn2dance.realtime.outputs.gl_backends import HeadlessBackend
    from learn2dance.realtime.outputs.video import check_video_path

    p = check_video_path(path, option="--video")
    p.parent.mkdir(parents=True, exist_ok=True)
    be = HeadlessBackend(size)
    try:
        r = be.renderer(fm.skeleton)
        w = imageio_ffmpeg.write_frames(
            str(p),
            size,
            fps=float(fps),
            macro_block_size=8,
            audio_path=str(audio) if audio else None,
            audio_codec="aac" if audio else None,
            output_params=["-shortest"] if audio else None,
        )
        w.send(None)
        starts = [b["first_frame"] for b in bars] if bars else []
        bi = -1
        for k in range(angles.shape[0]):
            while bi + 1 < len(starts) and starts[bi + 1] <= k:
                bi += 1
                b = bars[bi]
                nxt = bars[bi + 1]["label"] if bi + 1 < len(bars) else ""
                bpm = 60.0 * meter / b["duration_s"]
                r.hud.on_bar(
                    BarInfo(bi, b["start_s"], b["duration_s"], b["label"], nxt, bpm, meter)
                )
            t = k / fps
            ph = 0.0
            if bi >= 0:
                b = bars[bi]
                ph = min(max((t - b["start_s"]) / b["duration_s"], 0.0), 1.0)
            r.hud.on_frame(PoseFrame(k, t, root_pos[k], angles[k], bi, ph))
            r.set_pose(root_pos[k], angles[k], t)
            w.send(np.ascontiguousarray(be.render(r)))
            if progress is not None:
                progress(k + 1, angles.shape[0])
        w.close()
    finally:
        be.close()
    return p
