"""The cases of issue 23, each built and run the way a user meets it, on this checkout's
code or on another checkout's (``--code DIR``, e.g. a worktree of ``main``: the "before"
column of docs/robustness.md).

Each case writes its hostile input under ``--work`` and runs one command (an ``l2d``
command in a subprocess, or for the decoder and the control port a few lines of Python
in a subprocess), with a timeout; the outcome is classified:

- ``traceback``: a Python traceback on stderr;
- ``hang``: no exit within the case's timeout;
- ``silent``: exit 0 although the input is bad, or a wrong result without a word;
- ``clear error``: exit 1 with a one-line message and no traceback (the bad input named);
- ``ok``: the input was fine after all and the result is right (e.g. the tempo of a
  96 kHz file).

    python -m tests.benchmarks.hostile_cases [--code DIR] [--only NAME ...] [--json OUT]

The model, corpus and audio it needs are made once into ``--work`` (a small demo model).
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tests.benchmarks import record
from tests.benchmarks.checkout import code_env

REPO = Path(__file__).resolve().parents[2]
CASES: dict[str, tuple[str, Callable]] = {}


def case(name: str, what: str) -> Callable:
    def reg(fn: Callable) -> Callable:
        CASES[name] = (what, fn)
        return fn

    return reg


class Runner:
    """Runs commands with the code of ``code`` (a checkout) first on the import path."""

    def __init__(self, code: Path | None, work: Path) -> None:
        self.work = work
        self.env = code_env(code, work)

    def run(self, argv: list[str], timeout: float = 120.0) -> dict:
        t0 = time.perf_counter()
        try:
            p = subprocess.run(
                argv, capture_output=True, text=True, timeout=timeout, env=self.env, cwd=self.work
            )
            rc, err, out = p.returncode, p.stderr, p.stdout
        except subprocess.TimeoutExpired as e:
            rc, out = None, (e.stdout or b"").decode(errors="replace") if e.stdout else ""
            err = (e.stderr or b"").decode(errors="replace") if e.stderr else ""
        return {"rc": rc, "stderr": err, "stdout": out, "wall_s": time.perf_counter() - t0}

    def l2d(self, *args: str, timeout: float = 120.0) -> dict:
        return self.run([sys.executable, "-m", "learn2dance.realtime.cli", *args], timeout)

    def py(self, code: str, timeout: float = 60.0) -> dict:
        return self.run([sys.executable, "-c", code], timeout)


def classify(r: dict, good: Callable[[dict], bool] | None = None) -> str:
    """The outcome of one run (see the module docstring); ``good`` says whether an exit-0
    run's result is right."""
    if r["rc"] is None:
        return "hang"
    if "Traceback" in r["stderr"]:
        return "traceback"
    if r["rc"] == 0:
        return "ok" if good is not None and good(r) else "silent"
    lines = [ln for ln in r["stderr"].strip().splitlines() if ln.strip()]
    return "clear error" if r["rc"] == 1 and lines else f"exit {r['rc']}"


SAYS_CHARS = 160  #: the message kept per case


def short_text(line: str, cut: bool = False) -> str:
    """A message with its absolute paths shortened to ``…/file`` and without the
    ``l2d CMD: error:`` prefix;
    ``cut``: it was truncated (a half path at its end is dropped, ... appended)."""
    if cut:
        line = re.sub(r"\s*(->\s*)?/\S*$", "", line) + " ..."
    line = re.sub(r"(?<![\w.])/(?:[^\s:'/]+/)+([^/\s:']+)", r"…/\1", line)  # absolute
    return re.sub(r"^l2d \w+: (error: )?", "", line)


def last_line(r: dict) -> str:
    text = r["stderr"] if r["stderr"].strip() else r["stdout"]
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    return short_text(lines[-1])[:SAYS_CHARS] if lines else ""


# ------------------------------------------------------------------ shared inputs
def assets(work: Path, rn: Runner) -> dict:
    """A small demo corpus + model (with figure models) and a clip of its music, made once
    with this checkout's code (the inputs, not the code under test)."""
    base = work / "assets"
    model, corpus = base / "model", base / "corpus"
    if not (model / "model.json").is_file():
        l2d = [sys.executable, "-m", "learn2dance.realtime.cli"]
        subprocess.run([*l2d, "corpus", "demo", str(corpus), "--pieces", "3"], check=True)
        train = ["train", str(corpus), "-o", str(model), "--iter", "3", "--states", "3"]
        subprocess.run([*l2d, *train, "--mix", "1", "--k-max", "4"], check=True)
    wav = sorted((corpus / "pieces").glob("*/audio.wav"))[0]
    return {"model": model, "corpus": corpus, "wav": wav}


def _clip(a: dict, work: Path, seconds: float = 12.0, rate: int = 22050) -> Path:
    import soundfile as sf

    from learn2dance.realtime.audio.files import load_audio

    y, sr = load_audio(a["wav"], sr=rate)
    out = work / f"clip_{rate}.wav"
    sf.write(out, y[: int(seconds * sr)], sr, subtype="FLOAT")
    return out


def _copy_model(a: dict, work: Path, name: str) -> Path:
    d = work / name
    if d.exists():
        shutil.rmtree(d)
    shutil.copytree(a["model"], d)
    return d


def _live(rn: Runner, model: Path, audio: Path, timeout: float = 120.0) -> dict:
    return rn.l2d("live", str(model), "--input", str(audio), "--speed", "0", "--headless",
                  "--quiet", timeout=timeout)  # fmt: skip


# ------------------------------------------------------------------ control and decoder
DECODER = """
import numpy as np
from learn2dance.realtime.choreography.online_decoder import OnlineDecoder
rng = np.random.default_rng(0)
n = 6
A = rng.random((n, n)); A /= A.sum(1, keepdims=True)
dec = OnlineDecoder(np.log(A), np.full(n, -np.log(n)))
for t in range(60):
    if t == {at}:
        try:
            dec.set_lag({lag})
        except Exception as e:
            print("refused:", e); break
    dec.commit(t)
    dec.observe(t, rng.normal(0, 3, n))
dec.flush()
print("lag", dec.lag, "bars published", len(dec.smoothed))
"""


@case("lag_5_mid_show", "/l2d/lag 5 at bar 15 (the decoder `l2d live` runs)")
def _lag5(rn: Runner, a: dict, work: Path) -> dict:
    r = rn.py(DECODER.format(at=15, lag=5))
    return r | {"outcome": classify(r, lambda r: "bars published 60" in r["stdout"])}


@case("lag_1e9_then_stop", "/l2d/lag 1000000000 at bar 30, then the stop's flush")
def _lag_huge(rn: Runner, a: dict, work: Path) -> dict:
    r = rn.py(DECODER.format(at=30, lag=10**9))
    if "refused" in r["stdout"]:
        r["stderr"] = r["stdout"].splitlines()[0]
        return r | {"outcome": "clear error"}
    return r | {"outcome": classify(r)}


BUNDLE = """
import struct, threading
from learn2dance.realtime.control.server import ControlServer
got = []
srv = ControlServer(lambda c, *a: got.append(c) or True)
inner = b"/l2d/stop\\x00\\x00\\x00,\\x00\\x00\\x00"
bad = b"#bundle\\x00" + b"\\x00" * 7 + b"\\x01" + struct.pack(">i", -4) + inner
srv.handle_datagram(bad) if "sender" not in ControlServer.handle_datagram.__doc__ else \\
    srv.handle_datagram(bad, ("127.0.0.1", 1))
srv.handle_datagram(inner) if "sender" not in ControlServer.handle_datagram.__doc__ else \\
    srv.handle_datagram(inner, ("127.0.0.1", 1))
print("stop heard" if "stop" in got else "stop lost", srv.stats())
"""


@case("bundle_size_minus_4", "a 40-byte OSC bundle whose element size is -4, then /l2d/stop")
def _bundle(rn: Runner, a: dict, work: Path) -> dict:
    r = rn.py(BUNDLE, timeout=15)
    return r | {"outcome": classify(r, lambda r: "stop heard" in r["stdout"])}


# ------------------------------------------------------------------ audio
def _nan_wav(a: dict, work: Path) -> Path:
    import soundfile as sf

    y = np.asarray(sf.read(_clip(a, work, 12.0, 44100))[0], np.float32)
    y[44100 : 44100 + 50] = np.nan
    y[88200] = np.inf
    out = work / "nan_44k.wav"
    sf.write(out, y, 44100, subtype="FLOAT")
    return out


@case("nan_wav_44k_synth", "`l2d synth` on a 44.1 kHz float WAV with NaN / inf samples")
def _nan_synth(rn: Runner, a: dict, work: Path) -> dict:
    r = rn.l2d("synth", str(a["model"]), str(_nan_wav(a, work)), "-o", str(work / "syn_nan"))
    return r | {"outcome": classify(r, lambda r: (work / "syn_nan.bvh").is_file())}


@case("nan_wav_44k_live", "`l2d live` on the same file")
def _nan_live(rn: Runner, a: dict, work: Path) -> dict:
    r = _live(rn, a["model"], _nan_wav(a, work))
    return r | {"outcome": classify(r, lambda r: True)}


#: the song of the sample-rate cases (CC BY, ../shared/data/music_cc), 128 BPM
SONG = REPO.parent / "shared" / "data" / "music_cc" / "Kevin_MacLeod_-_Vibe_Ace.hq.ogg"


def _tempo(rn: Runner, f: Path, out: Path) -> tuple[dict, float | None]:
    r = rn.l2d("beats", str(f), "--json", str(out))
    bpm = json.loads(out.read_text())["tempo_bpm"] if out.is_file() and r["rc"] == 0 else None
    return r, bpm


def _beats_at(rn: Runner, a: dict, work: Path, rate: int) -> dict:
    """The tempo `l2d beats` reports for a ``rate`` copy of the song, against the one
    it reports for the 44.1 kHz copy (a synthetic 128 BPM track without the song)."""
    import soundfile as sf

    from learn2dance.realtime.audio.files import load_audio
    from learn2dance.realtime.beats.synthetic import synth_track

    copies = {}
    for r in (44100, rate):
        if SONG.is_file():
            y, _ = load_audio(SONG, sr=r)
        else:
            y = synth_track(r, bpm=128.0, bars=24).y
        copies[r] = work / f"song_{r}.wav"
        sf.write(copies[r], y, r, subtype="FLOAT")
    _, ref = _tempo(rn, copies[44100], work / "beats_44100.json")
    r, bpm = _tempo(rn, copies[rate], work / f"beats_{rate}.json")
    r["result"] = f"{bpm:.1f} BPM vs {ref:.1f} at 44.1 kHz" if bpm and ref else None
    good = bpm is not None and ref is not None and abs(bpm / ref - 1) < 0.03
    return r | {"outcome": classify(r, lambda r: good)}


@case("beats_96k", "`l2d beats` on a 96 kHz copy of a 128 BPM song")
def _b96(rn: Runner, a: dict, work: Path) -> dict:
    return _beats_at(rn, a, work, 96000)


@case("beats_192k", "`l2d beats` on a 192 kHz copy")
def _b192(rn: Runner, a: dict, work: Path) -> dict:
    return _beats_at(rn, a, work, 192000)


@case("synth_dc", "`l2d synth` on 10 s of DC")
def _dc(rn: Runner, a: dict, work: Path) -> dict:
    import soundfile as sf

    f = work / "dc.wav"
    sf.write(f, np.full(220500, 0.3, np.float32), 22050)
    r = rn.l2d("synth", str(a["model"]), str(f), "-o", str(work / "syn_dc"))
    return r | {"outcome": classify(r)}


# ------------------------------------------------------------------ models
def _model_case(rn: Runner, a: dict, work: Path, name: str, edit: Callable) -> dict:
    d = _copy_model(a, work, f"model_{name}")
    edit(d)
    r = _live(rn, d, _clip(a, work))
    return r | {"outcome": classify(r)}


def _npz_edit(d: Path, group: str, fn: Callable) -> None:
    f = d / f"{group}.npz"
    with np.load(f) as z:
        arrs = {k: z[k] for k in z.files}
    fn(arrs)
    np.savez_compressed(f, **arrs)


def _json_edit(d: Path, fn: Callable) -> None:
    mj = d / "model.json"
    meta = json.loads(mj.read_text())
    fn(meta)
    mj.write_text(json.dumps(meta))


@case("model_symlink_loop", "a model whose transitions.npz is a symbolic link loop")
def _m_loop(rn: Runner, a: dict, work: Path) -> dict:
    def edit(d: Path) -> None:
        (d / "transitions.npz").unlink()
        (d / "transitions.npz").symlink_to(d / "transitions.npz")

    return _model_case(rn, a, work, "loop", edit)


@case("model_flat_measure_arrays", "measure_models.npz arrays flattened")
def _m_flat(rn: Runner, a: dict, work: Path) -> dict:
    def flat(arrs: dict) -> None:
        for k in arrs:
            arrs[k] = arrs[k].ravel()

    return _model_case(rn, a, work, "flat", lambda d: _npz_edit(d, "measure_models", flat))


@case("model_figure_row_short", "figure-model arrays one row short")
def _m_short(rn: Runner, a: dict, work: Path) -> dict:
    def short(arrs: dict) -> None:
        for k in [k for k in arrs if k.endswith("_means")]:
            arrs[k] = arrs[k][:-1]

    return _model_case(rn, a, work, "short", lambda d: _npz_edit(d, "figure_models", short))


@case("model_deep_json", "a model.json nested 100,000 deep")
def _m_deep(rn: Runner, a: dict, work: Path) -> dict:
    def edit(d: Path) -> None:
        mj = d / "model.json"
        text = mj.read_text().rstrip()[:-1]
        mj.write_text(text + ', "x": ' + "[" * 100_000 + "]" * 100_000 + "}")

    return _model_case(rn, a, work, "deep", edit)


@case("model_groups_strings", "exchangeable.npz groups stored as strings")
def _m_groups(rn: Runner, a: dict, work: Path) -> dict:
    def s(arrs: dict) -> None:
        arrs["groups"] = np.where(arrs["groups"], "yes", "")

    return _model_case(rn, a, work, "groups", lambda d: _npz_edit(d, "exchangeable", s))


@case("model_no_meters", "model.json without 'meters'")
def _m_meters(rn: Runner, a: dict, work: Path) -> dict:
    return _model_case(rn, a, work, "meters", lambda d: _json_edit(d, lambda m: m.pop("meters")))


@case("model_no_unit_meters", "model.json without 'unit_meters'")
def _m_um(rn: Runner, a: dict, work: Path) -> dict:
    return _model_case(rn, a, work, "um", lambda d: _json_edit(d, lambda m: m.pop("unit_meters")))


# ------------------------------------------------------------------ corpora
def _corpus_case(rn: Runner, a: dict, work: Path, name: str, edit: Callable) -> dict:
    d = work / f"corpus_{name}"
    if d.exists():
        shutil.rmtree(d)
    shutil.copytree(a["corpus"], d)
    edit(d)
    r = rn.l2d("corpus", "check", str(d))
    return r | {"outcome": classify(r)}


def _piece_edit(d: Path, fn: Callable) -> None:
    pj = sorted((d / "pieces").glob("*/piece.json"))[0]
    p = json.loads(pj.read_text())
    fn(p, pj.parent)
    pj.write_text(json.dumps(p))


@case("corpus_motion_dotdot", "piece.json motion.file: ../p001/motion.npz")
def _c_dotdot(rn: Runner, a: dict, work: Path) -> dict:
    def e(d: Path) -> None:
        _piece_edit(d, lambda p, _: p["motion"].__setitem__("file", "../p001/motion.npz"))

    return _corpus_case(rn, a, work, "dotdot", e)


@case("corpus_motion_absolute", "piece.json motion.file: an absolute path")
def _c_abs(rn: Runner, a: dict, work: Path) -> dict:
    def e(d: Path) -> None:
        other = sorted((a["corpus"] / "pieces").glob("*/motion.npz"))[1].resolve()
        _piece_edit(d, lambda p, _: p["motion"].__setitem__("file", str(other)))

    return _corpus_case(rn, a, work, "abs", e)


@case("corpus_piece_id_escape", "corpus.json piece id ../../other/pieces/p000")
def _c_pid(rn: Runner, a: dict, work: Path) -> dict:
    def e(d: Path) -> None:
        other = work / "other" / "pieces"
        if not other.exists():
            other.mkdir(parents=True)
            shutil.copytree(sorted((a["corpus"] / "pieces").glob("*"))[0], other / "p000")
        cj = d / "corpus.json"
        c = json.loads(cj.read_text())
        rel = os.path.relpath(other / "p000", d / "pieces")
        c["pieces"][0] = rel
        cj.write_text(json.dumps(c))

    return _corpus_case(rn, a, work, "pid", e)


@case("corpus_sample_rate_wrong", "piece.json audio.sample_rate disagreeing with the file")
def _c_sr(rn: Runner, a: dict, work: Path) -> dict:
    def e(d: Path) -> None:
        _piece_edit(d, lambda p, _: p["audio"].__setitem__("sample_rate", 44100))

    return _corpus_case(rn, a, work, "sr", e)


@case("corpus_garbage_wav", "a garbage audio.wav")
def _c_garbage(rn: Runner, a: dict, work: Path) -> dict:
    def e(d: Path) -> None:
        _piece_edit(d, lambda p, pdir: (pdir / p["audio"]["file"]).write_bytes(b"RIFFjunk" * 99))

    return _corpus_case(rn, a, work, "garbage", e)


@case("corpus_nan_offset", "a NaN skeleton offset")
def _c_nan(rn: Runner, a: dict, work: Path) -> dict:
    def e(d: Path) -> None:
        sk = sorted((d / "skeletons").glob("*.json"))[0]
        s = json.loads(sk.read_text())
        s["joints"][1]["offset"][1] = float("nan")
        sk.write_text(json.dumps(s))

    return _corpus_case(rn, a, work, "nan", e)


# ------------------------------------------------------------------ BVH / render
SMALL_BVH = """HIERARCHY
ROOT Hips
{{
  OFFSET 0.0 90.0 0.0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Spine
  {{
    OFFSET 0.0 10.0 0.0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {{
      OFFSET 0.0 20.0 0.0
    }}
  }}
}}
MOTION
Frames: {n}
Frame Time: {ft}
{data}"""


def _bvh(work: Path, name: str, n: int = 30, ft: str = "0.0333333", value: str = "1") -> Path:
    row = " ".join(["0", "0", "0"] + [value] * 6)
    p = work / name
    p.write_text(SMALL_BVH.format(n=n, ft=ft, data="\n".join([row] * n) + "\n"))
    return p


def _render(rn: Runner, bvh: Path, work: Path, timeout: float = 120.0) -> dict:
    out = work / (bvh.name.split(".")[0] + ".mp4")
    return rn.l2d("render", str(bvh), "-o", str(out), "--size", "320x240", "--no-hud",
                  "--quiet", timeout=timeout)  # fmt: skip


@case("corpus_bvh_zero_frames", "`l2d corpus bvh` on a 0-frame BVH")
def _bvh0(rn: Runner, a: dict, work: Path) -> dict:
    import soundfile as sf

    f = _bvh(work, "zero.bvh", n=0)
    sf.write(work / "a.wav", np.zeros(22050 * 4, np.float32), 22050)
    (work / "labels.txt").write_text("0.5 A\n1.5 B\n2.5\n")
    out = work / "bvh_corpus"
    shutil.rmtree(out, ignore_errors=True)
    r = rn.l2d("corpus", "bvh", str(f), str(work / "a.wav"), str(work / "labels.txt"), str(out))
    return r | {"outcome": classify(r)}


@case("render_deep_hierarchy", "`l2d render` on a 20,000-deep hierarchy")
def _deep(rn: Runner, a: dict, work: Path) -> dict:
    head = "HIERARCHY\nROOT J0\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n"
    body = "".join(f"JOINT J{i}\n{{\n OFFSET 0 1 0\n CHANNELS 0\n" for i in range(1, 20_000))
    p = work / "deep.bvh"
    p.write_text(head + body + "}\n" * 20_000 + "MOTION\nFrames: 1\nFrame Time: 0.033\n0 0 0\n")
    r = _render(rn, p, work)
    return r | {"outcome": classify(r)}


@case("render_nan_channels", "`l2d render` on a BVH with NaN channels")
def _nanbvh(rn: Runner, a: dict, work: Path) -> dict:
    r = _render(rn, _bvh(work, "nanch.bvh", value="nan"), work)
    return r | {"outcome": classify(r)}


@case("render_frame_time_1e-9", "`l2d render` on a BVH with Frame Time: 1e-9")
def _ft(rn: Runner, a: dict, work: Path) -> dict:
    r = _render(rn, _bvh(work, "ft.bvh", n=30, ft="1e-9"), work, timeout=120)
    return r | {"outcome": classify(r)}


@case(
    "render_gzip_bomb", "`l2d render` on a 3 MB .bvh.gz that inflates to 3 GB (memory cap 1.5 GB)"
)
def _bomb(rn: Runner, a: dict, work: Path) -> dict:
    p = work.parent / "bomb.bvh.gz"  # made once
    if not p.is_file():
        head = SMALL_BVH.format(n=1, ft="0.0333333", data="").encode()
        with gzip.open(p, "wb", compresslevel=9) as f:
            f.write(head)
            chunk = b"0 " * (1 << 20)
            for _ in range(3 * 1024 // 2):  # ~3 GB of text
                f.write(chunk)
    argv = [sys.executable, "-m", "learn2dance.realtime.cli", "render", str(p), "-o",
            str(work / "bomb.mp4"), "--quiet"]  # fmt: skip
    r = rn.run(["bash", "-c", 'ulimit -v 1500000; exec "$@"', "_", *argv], timeout=180)
    r["input_bytes"] = p.stat().st_size
    return r | {"outcome": classify(r)}


# ------------------------------------------------------------------ main
def table(before: Path, after: Path) -> str:
    """The markdown table of docs/robustness.md from a before and an after record."""
    b = json.loads(before.read_text())["details"]
    a = json.loads(after.read_text())["details"]
    rows = [
        "| case | before (main) | after | after: what the user sees |",
        "|---|---|---|---|",
    ]
    for name, r in a.items():
        was = b.get(name, {})
        before_text = was.get("outcome", "–") + (f" ({was['result']})" if was.get("result") else "")
        after_text = r["outcome"] + (f" ({r['result']})" if r.get("result") else "")
        says = short_text(r["says"], cut=len(r["says"]) >= SAYS_CHARS).replace("|", "\\|")
        rows.append(f"| `{name}`: {r['case']} | {before_text} | {after_text} | {says} |")
    return "\n".join(rows) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--code", type=Path, help="run another checkout's code (e.g. main's)")
    ap.add_argument("--work", type=Path, default=REPO / ".cache" / "hostile_cases")
    ap.add_argument("--only", nargs="*", help="case names (default: all)")
    ap.add_argument("--json", help="write the record here")
    ap.add_argument(
        "--table", nargs=2, type=Path, metavar=("BEFORE", "AFTER"), help="print the table"
    )
    args = ap.parse_args(argv)
    if args.table:
        print(table(*args.table), end="")
        return 0
    args.work.mkdir(parents=True, exist_ok=True)
    rn = Runner(args.code, args.work)
    a = assets(args.work, Runner(None, args.work))
    results = {}
    for name, (what, fn) in CASES.items():
        if args.only and name not in args.only:
            continue
        w = Path(tempfile.mkdtemp(prefix=f"{name}_", dir=args.work))
        r = fn(rn, a, w)
        results[name] = {
            "case": what,
            "outcome": r["outcome"],
            "rc": r["rc"],
            "says": last_line(r),
            "result": r.get("result"),
            "wall_s": round(r["wall_s"], 2),
        }
        print(f"{name:28s} {r['outcome']:12s} {last_line(r)}", flush=True)
        shutil.rmtree(w, ignore_errors=True)
    if args.json and args.only and Path(args.json).is_file():  # update those cases only
        old = json.loads(Path(args.json).read_text())["details"]
        results = {**old, **results}
        results = {k: results[k] for k in CASES if k in results}
    if args.json:
        counts: dict[str, int] = {}
        for v in results.values():
            counts[v["outcome"]] = counts.get(v["outcome"], 0) + 1
        figs = [record.figure(k, v) for k, v in sorted(counts.items())]
        title = "Issue 23 cases" + (" (another checkout's code)" if args.code else "")
        full = ["--code", str(args.code)] if args.code else []  # what the whole record is
        full += ["--json", args.json]
        record.write(args.json, "tests.benchmarks.hostile_cases", title, figs, results, full)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
