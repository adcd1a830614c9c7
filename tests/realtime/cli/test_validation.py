"""Command-line validation: bad --seed values, unwritable or unsupported output paths and
render sizes are one-line errors before any work; a recording lost at the end of
`l2d live` fails the command; malformed or non-finite model directories are refused at
load naming the file and field; `l2d synth` JSON paths resolve from any directory."""

from __future__ import annotations

import argparse
import json
import shutil

import numpy as np
import pytest
import soundfile as sf

from learn2dance.realtime.cli.args import SEED_MAX, seed_type
from learn2dance.realtime.cli.main import main
from learn2dance.realtime.errors import ModelError, ParameterError
from learn2dance.realtime.paths import check_output_path


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny trained model (1 demo piece, small HMMs: ~4 s) and a 3 s clip."""
    d = tmp_path_factory.mktemp("cli_validation")
    corpus, model = d / "corpus", d / "model"
    assert main(["corpus", "demo", str(corpus), "--pieces", "1"]) == 0
    train = ["train", str(corpus), "-o", str(model), "--iter", "1", "--states", "2"]
    assert main(train + ["--mix", "1", "--k-max", "4"]) == 0
    audio = sorted((corpus / "pieces").glob("*/audio.wav"))[0]
    y, sr = sf.read(str(audio), dtype="float32")
    clip = d / "clip.wav"
    sf.write(str(clip), y[: int(3 * sr)], sr)
    return model, clip


# ----------------------------------------------------------------------------- 1. --seed

SEED_COMMANDS = {
    "synth": ["synth", "MODEL", "a.wav", "-o", "out"],
    "live": ["live", "MODEL", "--input", "a.wav", "--speed", "0"],
    "eval": ["eval", "CORPUS", "--json", "out.json"],
    "corpus demo": ["corpus", "demo", "OUT"],
    "train": ["train", "CORPUS", "-o", "MODEL"],
    "demo": ["demo", "--out", "OUT"],
}


@pytest.mark.parametrize("bad", ["-1", str(SEED_MAX + 1), "x"])
@pytest.mark.parametrize("cmd", list(SEED_COMMANDS))
def test_seed_out_of_range_is_a_usage_error(cmd, bad, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(SEED_COMMANDS[cmd] + ["--seed", bad])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--seed" in err and f"0..{SEED_MAX}" in err and "Traceback" not in err


def test_seed_type_range():
    assert seed_type("0") == 0 and seed_type(str(SEED_MAX)) == SEED_MAX
    for bad in ("-1", str(2**32), "1.5", ""):
        with pytest.raises(argparse.ArgumentTypeError, match="4294967295"):
            seed_type(bad)


# ------------------------------------------------------------------- 2. output paths


def test_check_output_path(tmp_path):
    f = tmp_path / "afile"
    f.write_text("x")
    d = tmp_path / "adir"
    d.mkdir()
    assert check_output_path(tmp_path / "new" / "deeper" / "x.json") == (
        tmp_path / "new" / "deeper" / "x.json"
    )
    assert check_output_path(d, kind="dir") == d
    assert check_output_path(f) == f  # overwriting a file is fine
    with pytest.raises(ParameterError, match="--json .*not a directory"):
        check_output_path(f / "x.json", option="--json")
    with pytest.raises(ParameterError, match="is a directory"):
        check_output_path(d, kind="file")
    with pytest.raises(ParameterError, match="not a directory"):
        check_output_path(f, kind="dir")
    with pytest.raises(ParameterError, match="not a directory"):
        check_output_path(f / "sub" / "m", kind="dir")
    with pytest.raises(ParameterError, match=r"unsupported file type; use \.mp4"):
        check_output_path(tmp_path / "v.txt", suffixes=(".mp4",))
    assert check_output_path(tmp_path / "V.MP4", suffixes=(".mp4",))


def _unwritable_cases(f, d):
    """(argv, option named in the error): every output sits under the plain file ``f``
    (or is the existing directory ``d`` where a file is wanted). The inputs do not
    exist: the output check must come first."""
    x = str(f / "x")
    return [
        (["synth", "nomodel", "no.wav", "-o", x], "-o"),
        (["synth", "nomodel", "no.wav", "-o", "ok", "--video", x + ".mp4"], "--video"),
        (["live", "nomodel", "--input", "no.wav", "--speed", "0", "--stats", x], "--stats"),
        (["live", "nomodel", "--input", "no.wav", "--stats", str(d)], "--stats"),
        (["live", "nomodel", "--input", "no.wav", "--record", x + ".bvh"], "--record"),
        (["render", "no.json", "-o", x + ".mp4"], "-o"),
        (["render", "no.json", "--frames", str(f)], "--frames"),
        (["eval", "nocorpus", "--json", x], "--json"),
        (["eval", "nocorpus", "--json", "ok.json", "--plots", x], "--plots"),
        (["beats", "no.wav", "--json", x], "--json"),
        (["corpus", "demo", x], "OUT_DIR"),
        (["corpus", "demo", str(f)], "OUT_DIR"),
        (["corpus", "check", "nocorpus", "--json", x], "--json"),
        (["corpus", "check", "nocorpus", "--json", str(d)], "--json"),
        (["train", "nocorpus", "-o", x], "--out"),
    ]


def test_unwritable_outputs_fail_before_the_work(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    f = tmp_path / "afile"
    f.write_text("x")
    d = tmp_path / "adir"
    d.mkdir()
    for argv, opt in _unwritable_cases(f, d):
        assert main(argv) == 1, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1, (argv, err)
        assert err.startswith("l2d ") and f": {opt} " in err, (argv, err)
        assert "not a directory" in err or "is a directory" in err, (argv, err)
    assert not (tmp_path / "ok").exists() and not (tmp_path / "ok.json").exists()


# ------------------------------------------------- 3. file types, sizes, lost recordings


@pytest.mark.parametrize(
    "argv,opt",
    [
        (["live", "nomodel", "--input", "no.wav", "--record", "out.txt"], "--record"),
        (["live", "nomodel", "--input", "no.wav", "--record", "out"], "--record"),
        (["synth", "nomodel", "no.wav", "-o", "s", "--video", "out.txt"], "--video"),
        (["render", "no.json", "-o", "out.txt"], "-o"),
        (["render", "no.json", "-o", "out.webm"], "-o"),
    ],
)
def test_unsupported_output_types_fail_up_front(argv, opt, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert f"{opt} " in err and "unsupported file type" in err and ".mp4" in err


def test_render_size_is_capped_up_front(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["render", "no.json", "-o", "out.mp4", "--size", "20000x20000"]) == 1
    assert "--size" in capsys.readouterr().err


@pytest.mark.gl
def test_headless_backend_checks_the_gl_size_limit():
    pytest.importorskip("moderngl")
    from learn2dance.realtime.outputs.gl_backends import HeadlessBackend

    be = HeadlessBackend((16, 16))
    limit = int(be.ctx.info["GL_MAX_RENDERBUFFER_SIZE"])
    be.close()
    with pytest.raises(ParameterError, match="OpenGL driver's limit"):
        HeadlessBackend((limit + 2, 16))


def test_live_fails_when_the_recording_is_lost(tiny, tmp_path, monkeypatch, capsys):
    import learn2dance.realtime.motion.bvh as bvh

    model, clip = tiny

    def disk_full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(bvh, "write_bvh", disk_full)
    out = tmp_path / "show.bvh"
    stats = tmp_path / "stats.json"
    argv = ["live", str(model), "--input", str(clip), "--speed", "0", "--quiet"]
    # in the engine's process, where the patch applies (the output process's own close
    # failure: tests/realtime/outputs/test_output_process.py)
    argv += ["--outputs-inline"]
    assert main(argv + ["--fps", "15", "--record", str(out), "--stats", str(stats)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "lost" in err[0]
    assert "No space left" in err[0]
    assert json.loads(stats.read_text())["sink_errors"] >= 1  # the stats are still written


# --------------------------------------------------------------------- 4. model files


def _edit_model(src, dst, edit=None, arrays=None):
    shutil.copytree(src, dst)
    if edit is not None:
        mj = dst / "model.json"
        mj.write_text(json.dumps(edit(json.loads(mj.read_text()))))
    if arrays is not None:
        group, name, value = arrays
        f = dst / f"{group}.npz"
        with np.load(f) as z:
            arrs = {k: z[k].copy() for k in z.files}
        arrs[name].flat[0] = value
        np.savez(f, **arrs)
    return dst


@pytest.mark.parametrize(
    "edit,match",
    [
        (lambda m: [m], "must hold a JSON object"),
        (lambda m: {**m, "meter": "x"}, "field 'meter' must be an integer"),
        (lambda m: {**m, "meter": 0}, "field 'meter' must be an integer"),
        (lambda m: {**m, "meter": True}, "field 'meter' must be an integer"),
        (lambda m: {**m, "meter": 7}, r"field 'meter' \(7\) is not one of field 'meters'"),
        (lambda m: {**m, "meters": ["x"]}, "field 'meters'"),
        (lambda m: {**m, "unit_meters": {"F00": [0]}}, "field 'unit_meters'"),
        (lambda m: {**m, "figures": []}, "field 'figures'"),
        (lambda m: {**m, "arrays": []}, "field 'arrays'"),
        (
            lambda m: {**m, "arrays": {**m["arrays"], "exchangeable": "../../x.npz"}},
            r"field 'arrays.exchangeable'.*inside the model directory",
        ),
        (
            lambda m: {**m, "arrays": {**m["arrays"], "exchangeable": "/etc/x.npz"}},
            "inside the model directory",
        ),
    ],
)
def test_malformed_model_json_names_the_field(tiny, tmp_path, edit, match):
    from learn2dance.realtime.choreography.model import DanceModel

    bad = _edit_model(tiny[0], tmp_path / "bad", edit=edit)
    with pytest.raises(ModelError, match=match) as e:
        DanceModel.load(bad)
    assert "model.json" in str(e.value)


@pytest.mark.parametrize(
    "group,name,value",
    [
        ("figure_models", "u0_means", np.nan),
        ("figure_models", "home_root", np.inf),
        ("measure_models", "means", -np.inf),
        ("measure_models", "log_transmat", np.nan),
        ("transitions", "log_A", np.inf),
    ],
)
def test_non_finite_model_arrays_are_refused(tiny, tmp_path, group, name, value):
    from learn2dance.realtime.choreography.model import DanceModel

    bad = _edit_model(tiny[0], tmp_path / "bad", arrays=(group, name, value))
    with pytest.raises(ModelError, match=rf"{group}\.npz.*array '{name}'"):
        DanceModel.load(bad)


def test_non_finite_model_fails_live_and_synth(tiny, tmp_path, capsys):
    model, clip = tiny
    bad = _edit_model(model, tmp_path / "bad", arrays=("figure_models", "u0_mean_angles", np.nan))
    live = ["live", str(bad), "--input", str(clip), "--speed", "0", "--quiet"]
    assert main(live + ["--osc", "127.0.0.1:9"]) == 1
    assert "figure_models.npz" in capsys.readouterr().err
    assert main(["synth", str(bad), str(clip), "-o", str(tmp_path / "s")]) == 1
    assert "u0_mean_angles" in capsys.readouterr().err


def test_log_probability_arrays_may_hold_minus_inf(tiny):
    from learn2dance.realtime.choreography.model import DanceModel

    m = DanceModel.load(tiny[0])  # log_A has forbidden transitions (-inf)
    assert np.isneginf(m.log_A).any()


# ----------------------------------------------------------- 5. synth JSON paths


def _synth_json(tmp_path, audio_field):
    from learn2dance.realtime.motion.bvh import write_bvh
    from tests.support.render import dance_pose, humanoid_skeleton

    sub = tmp_path / "show"
    sub.mkdir()
    skel = humanoid_skeleton()
    poses = [dance_pose(skel, i / 30.0) for i in range(30)]
    write_bvh(sub / "s.bvh", skel, np.array([p[0] for p in poses]), [p[1] for p in poses], 30.0)
    sr = 22050
    sf.write(str(sub / "song.wav"), 0.1 * np.sin(np.arange(sr) * 0.05), sr)
    bars = [{"index": 0, "start_s": 0.0, "duration_s": 1.0, "label": "A", "first_frame": 0}]
    js = sub / "s.json"
    js.write_text(json.dumps({"fps": 30.0, "bvh": "s.bvh", "audio": audio_field, "bars": bars}))
    return js


def test_render_finds_synth_audio_from_another_directory(tmp_path, monkeypatch):
    from learn2dance.realtime.cli.render import load_input

    js = _synth_json(tmp_path, "song.wav")  # relative to the JSON (what synth writes now)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    data = load_input(js)
    assert data["audio"] is not None and (tmp_path / "show" / "song.wav").samefile(data["audio"])
    # an older file: relative to the directory `l2d synth` ran in
    js.write_text(json.dumps({**json.loads(js.read_text()), "audio": "show/song.wav"}))
    monkeypatch.chdir(tmp_path)
    data = load_input(js)
    assert data["audio"] is not None and (tmp_path / "show" / "song.wav").samefile(data["audio"])
    assert data["audio_missing"] is None


@pytest.mark.gl
def test_render_warns_when_the_synth_audio_is_missing(tmp_path, monkeypatch, capsys):
    pytest.importorskip("moderngl")
    js = _synth_json(tmp_path, "gone.wav")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "r.mp4"
    argv = ["render", str(js), "-o", str(out), "--size", "64x48", "--quiet"]
    assert main(argv + ["--duration", "0.2"]) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "gone.wav" in err and "not found" in err


def test_synth_stores_paths_relative_to_its_json(tiny, tmp_path, monkeypatch):
    from learn2dance.realtime.paths import resolve_synth_path

    model, clip = tiny
    monkeypatch.chdir(tmp_path)
    shutil.copy(clip, tmp_path / "clip.wav")
    (tmp_path / "bars.json").write_text(json.dumps({"bars": [0.0, 1.0, 2.0, 3.0]}))
    argv = ["synth", str(model), "clip.wav", "-o", "out/s", "--fps", "10", "--bars", "bars.json"]
    assert main(argv) == 0
    js = tmp_path / "out" / "s.json"
    d = json.loads(js.read_text())
    assert d["audio"] == "../clip.wav" and d["bvh"] == "s.bvh"
    other = tmp_path / "other"
    other.mkdir()
    monkeypatch.chdir(other)
    assert resolve_synth_path(js, d["audio"]).samefile(tmp_path / "clip.wav")
    assert (resolve_synth_path(js, d["model"]) / "model.json").is_file()


# ------------------------------------------------------- 6. numeric option ranges

BAD_NUMBERS = [
    (["synth", "nomodel", "no.wav", "-o", "s", "--variation", "-1"], "--variation", ">= 0"),
    (["synth", "nomodel", "no.wav", "-o", "s", "--variation", "nan"], "--variation", ">= 0"),
    (["synth", "nomodel", "no.wav", "-o", "s", "--smooth", "-1"], "--smooth", ">= 0"),
    (["synth", "nomodel", "no.wav", "-o", "s", "--delta", "-1"], "--delta", ">= 0"),
    (["synth", "nomodel", "no.wav", "-o", "s", "-K", "0"], "-K", ">= 1"),
    (["synth", "nomodel", "no.wav", "-o", "s", "--beat-accent", "1"], "--beat-accent", "[0, 1)"),
    (["synth", "nomodel", "no.wav", "-o", "s", "--fps", "inf"], "--fps", "> 0"),
    (["live", "nomodel", "--input", "no.wav", "--speed", "nan"], "--speed", ">= 0"),
    (["live", "nomodel", "--input", "no.wav", "--beat-accent", "-0.5"], "--beat-accent", "[0, 1)"),
    (["render", "no.json", "-o", "o.mp4", "--start", "-5"], "--start", ">= 0"),
    (["render", "no.json", "-o", "o.mp4", "--duration", "0"], "--duration", "> 0"),
    (["render", "no.json", "-o", "o.mp4", "--duration", "-1"], "--duration", "> 0"),
    (["render", "no.json", "-o", "o.mp4", "--meter", "0"], "--meter", ">= 1"),
]


@pytest.mark.parametrize(
    "argv,opt,rng", BAD_NUMBERS, ids=[" ".join(c[0][-2:]) for c in BAD_NUMBERS]
)
def test_out_of_range_numbers_are_usage_errors(argv, opt, rng, tmp_path, monkeypatch, capsys):
    """Refused while parsing (before any model, audio or tracking), naming the option
    and the allowed range, in one line."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"argument {opt}:" in err and rng in err and "Traceback" not in err, err


def test_finite_float_and_int_range():
    from learn2dance.realtime.cli.args import finite_float, int_range
    from learn2dance.realtime.cli.live import beat_accent_type
    from learn2dance.realtime.motion.figure_models import check_beat_accent

    pos = finite_float(0.0, min_open=True)
    assert pos("0.5") == 0.5 and pos("1e3") == 1000.0
    for bad in ("0", "-1", "nan", "inf", "-inf", "x", ""):
        with pytest.raises(argparse.ArgumentTypeError, match="> 0"):
            pos(bad)
    unit = finite_float(0.0, 1.0, max_open=True)
    assert unit("0") == 0.0 and unit("0.99") == 0.99
    with pytest.raises(argparse.ArgumentTypeError, match=r"in \[0, 1\)"):
        unit("1")
    k = int_range(min=1)
    assert k("1") == 1 and k("64") == 64
    for bad in ("0", "-3", "1.5", "x"):
        with pytest.raises(argparse.ArgumentTypeError, match=">= 1"):
            k(bad)
    assert int_range(0, 3)("3") == 3
    # --beat-accent takes what the generator's own check takes
    for a in ("0", "0.3", "0.999"):
        assert beat_accent_type(a) == check_beat_accent(float(a))
    for a in ("1", "-0.1", "nan"):
        with pytest.raises(argparse.ArgumentTypeError):
            beat_accent_type(a)
        if a != "nan":
            with pytest.raises(ParameterError):
                check_beat_accent(float(a))


# --------------------------------------------- 7. wrong kind of path, undecodable audio


def test_wrong_kind_of_input_path_says_so(tmp_path, monkeypatch, capsys):
    """A file as the model directory, a directory as the audio file or as --input: the
    message says which it is (not "does not exist" / "not found" / "needs a file")."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    cases = [
        (["live", "afile", "--input", "no.wav", "--speed", "0"], "afile: is not a directory"),
        (["synth", "afile", "no.wav", "-o", "s"], "afile: is not a directory"),
        (["beats", "adir", "--json", "b.json"], "adir: is a directory, not an audio file"),
        (["live", "afile", "--input", "adir", "--speed", "0"], "--input adir: is a directory"),
    ]
    for argv, msg in cases:
        assert main(argv) == 1, argv
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and msg in err, (argv, err)
        assert "does not exist" not in err and "not found" not in err and "needs a" not in err
    from learn2dance.realtime.audio.files import load_audio
    from learn2dance.realtime.errors import AudioError

    with pytest.raises(AudioError, match="is a directory"):
        load_audio(tmp_path / "adir")


def test_synth_audio_directory_says_so(tiny, tmp_path, capsys):
    model, _ = tiny
    assert main(["synth", str(model), str(tmp_path), "-o", str(tmp_path / "s")]) == 1
    err = capsys.readouterr().err
    assert "is a directory, not an audio file" in err and "not found" not in err


@pytest.mark.parametrize("content", [b"", b"hello, not audio\n"])
def test_undecodable_audio_is_one_clean_error(content, tmp_path, capsys):
    import warnings

    bad = tmp_path / "bad.wav"
    bad.write_bytes(content)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["beats", str(bad), "--json", str(tmp_path / "b.json")]) == 1
    texts = [str(w.message) for w in caught]
    assert not [t for t in texts if "PySoundFile" in t or "audioread" in t], texts
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.wav: cannot decode audio" in err, err
    assert "Warning" not in err


# ------------------------------------------------------------- 8. demo "Try next"


def test_demo_try_next_keeps_the_run_options():
    from learn2dance.realtime.cli.demo import demo_compare_line
    from learn2dance.realtime.cli.main import build_parser

    parse = build_parser().parse_args
    line = demo_compare_line(parse(["demo", "--out", "my demo", "--fast"]))
    assert "l2d demo --out 'my demo' --fast --lookahead 4 --headless" in line
    assert "# replay" in line
    line = demo_compare_line(parse(["demo", "--fast", "--seed", "3", "--seconds", "20"]))
    assert "l2d demo --fast --seed 3 --seconds 20 --lookahead 4 --headless" in line
    assert demo_compare_line(parse(["demo"])).split("#")[0].strip() == (
        "l2d demo --lookahead 4 --headless"
    )
    # a look-ahead run suggests the live one to compare with
    line = demo_compare_line(parse(["demo", "--out", "d", "--lookahead", "4"]))
    assert "l2d demo --out d --headless" in line and "--lookahead" not in line.split("#")[0]


def test_pass_through_needs_broadcast_mode_and_a_sound_card(tiny, capsys):
    model, clip = tiny
    assert main(["live", str(model), "--input", "default", "--pass-through", "--quiet"]) == 1
    assert "--pass-through needs broadcast mode (--delay-bars 1" in capsys.readouterr().err
    file_in = ["live", str(model), "--input", str(clip), "--delay-bars", "1", "--quiet"]
    assert main(file_in + ["--pass-through"]) == 1
    assert "--pass-through needs a sound-card --input" in capsys.readouterr().err
