"""Foundation: kinematics conventions, model directories, the CLI structure, packaging."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from learn2dance.realtime.cli.main import build_parser, command_modules, main
from learn2dance.realtime.errors import ModelError, ParameterError
from learn2dance.realtime.modeldir import SCHEMA_VERSION, load_model_dir, save_model_dir
from learn2dance.realtime.motion import kinematics as K

ORDERS = ["ZXY", "XYZ", "ZYX", "YXZ", "XZY", "YZX"]


@pytest.mark.parametrize("order", ORDERS)
def test_euler_matrix_round_trip(order: str, rng: np.random.Generator) -> None:
    a = rng.uniform(-170, 170, (200, 3))
    a[:, 1] = rng.uniform(-89, 89, 200)
    r = K.euler_to_matrix(a, order)
    b = K.matrix_to_euler(r, order)
    np.testing.assert_allclose(K.euler_to_matrix(b, order), r, atol=1e-10)
    np.testing.assert_allclose(b, a, atol=1e-8)


def test_euler_order_is_intrinsic_bvh_style() -> None:
    # ZXY with only Z = 90: x axis goes to y
    r = K.euler_to_matrix(np.array([90.0, 0, 0]), "ZXY")
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-12)
    # R = Rz(a) Rx(b): the X rotation is applied first to a vector
    a = np.array([30.0, 40.0, 0.0])
    expect = K.axis_rotation("Z", 30.0) @ K.axis_rotation("X", 40.0)
    np.testing.assert_allclose(K.euler_to_matrix(a, "ZXY"), expect, atol=1e-12)


def test_quaternion_round_trip_and_convention(rng: np.random.Generator) -> None:
    r = K.euler_to_matrix(rng.uniform(-180, 180, (300, 3)), "XYZ")
    q = K.matrix_to_quat(r)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(K.quat_to_matrix(q), r, atol=1e-10)
    # (w, x, y, z): 90 degrees about y
    q90 = K.matrix_to_quat(K.axis_rotation("Y", 90.0))
    np.testing.assert_allclose(q90, [np.sqrt(0.5), 0, np.sqrt(0.5), 0], atol=1e-12)


def test_rotation_between_incl_antiparallel(rng: np.random.Generator) -> None:
    u = rng.normal(size=(100, 3))
    v = rng.normal(size=(100, 3))
    v[0] = -u[0]
    r = K.rotation_between(u, v)
    un = u / np.linalg.norm(u, axis=1, keepdims=True)
    vn = v / np.linalg.norm(v, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("nab,nb->na", r, un), vn, atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)


def _chain() -> K.Skeleton:
    return K.Skeleton(
        ["root", "a", "b"], [-1, 0, 1], np.array([[0, 0, 0], [0, 10, 0], [0, 10, 0]]), ["ZXY"] * 3
    )


def test_forward_kinematics_chain() -> None:
    sk = _chain()
    ang = np.zeros((1, 3, 3))
    ang[0, 1, 0] = 90.0  # joint a rotates 90 deg about Z: b's offset (0,10,0) -> (-10,0,0)
    pos, rot = K.forward_kinematics(sk, np.array([[1.0, 2.0, 3.0]]), ang)
    np.testing.assert_allclose(pos[0, 0], [1, 2, 3])
    np.testing.assert_allclose(pos[0, 1], [1, 12, 3])
    np.testing.assert_allclose(pos[0, 2], [-9, 12, 3], atol=1e-12)
    assert rot.shape == (1, 3, 3, 3)


def test_skeleton_validation_and_json(tmp_path) -> None:
    sk = _chain()
    p = tmp_path / "s.json"
    sk.save(p)
    sk2 = K.Skeleton.load(p)
    assert sk2.names == sk.names and sk2.parents == sk.parents
    np.testing.assert_allclose(sk2.offsets, sk.offsets)
    with pytest.raises(ParameterError, match="parent"):
        K.Skeleton(["r", "a"], [-1, 5], np.zeros((2, 3)), ["ZXY"] * 2)
    with pytest.raises(ParameterError, match="rotation order must be"):
        K.Skeleton(["r"], [-1], np.zeros((1, 3)), ["ZZY"])


def test_model_dir_round_trip_and_errors(tmp_path) -> None:
    d = save_model_dir(
        tmp_path / "m", {"labels": ["a", "b"]}, {"g": {"x": np.arange(6.0).reshape(2, 3)}}
    )
    meta, arrs = load_model_dir(d)
    assert meta["labels"] == ["a", "b"] and meta["schema_version"] == SCHEMA_VERSION
    np.testing.assert_array_equal(arrs["g"]["x"], np.arange(6.0).reshape(2, 3))
    # corrupt npz
    (d / "g.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="g.npz"):
        load_model_dir(d)
    # wrong version
    m = json.loads((d / "model.json").read_text())
    m["schema_version"] = 999
    (d / "model.json").write_text(json.dumps(m))
    with pytest.raises(ModelError, match="schema_version"):
        load_model_dir(d)
    (d / "model.json").write_text("{broken")
    with pytest.raises(ModelError, match="corrupt JSON"):
        load_model_dir(d)
    with pytest.raises(ModelError, match="does not exist"):
        load_model_dir(tmp_path / "nope")


def test_every_subcommand_has_help(capsys) -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    assert sub.choices, "no subcommands registered"
    for name, p in sub.choices.items():
        text = p.format_help()
        assert len(text) > 200, f"`l2d {name} --help` is too thin to teach anything"


def test_cli_reports_errors_cleanly(tmp_path, capsys) -> None:
    rc = main(["corpus", "check", str(tmp_path / "missing")])
    assert rc == 1
    assert "corpus directory not found" in capsys.readouterr().err


def test_console_script_installed() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "learn2dance.realtime.cli.main", "--version"],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0 and "learn2dance" in out.stdout
    names = list(command_modules())
    # the offline commands come through the entry-point group, in the --help order
    assert names[:8] == ["demo", "corpus", "train", "eval", "synth", "beats", "live", "render"]


def test_shaders_are_package_data() -> None:
    from learn2dance.shaders import SHADER_DIR

    assert SHADER_DIR.is_dir()
