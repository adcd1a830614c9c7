"""Fuzz harness of the model loader (hypothesis, bounded examples): a trained model
directory with one field of ``model.json`` or one array of an ``.npz`` replaced by a
hostile value (other JSON types, huge / negative / NaN numbers, other shapes, dtypes,
non-finite entries) either loads or raises :class:`ModelError` naming the file; nothing
else escapes. Loading what loads also scores a bar and decodes it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from learn2dance.realtime.choreography.model import DanceModel
from learn2dance.realtime.errors import ModelError
from learn2dance.realtime.modeldir import load_model_dir, save_model_dir
from tests.support.corpora import chord_corpus

pytestmark = pytest.mark.fuzz

#: examples per property (each loads a model directory: ~20 ms)
EXAMPLES = 120
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


@pytest.fixture(scope="module")
def base(tmp_path_factory) -> tuple[dict, dict]:
    from learn2dance.realtime.cli.main import main

    root = chord_corpus(tmp_path_factory.mktemp("fz") / "c", [3, 3, 4])
    out = tmp_path_factory.mktemp("fzm") / "model"
    assert (
        main(["train", str(root), "-o", str(out), "--states", "2", "--mix", "1", "--iter", "2"])
        == 0
    )
    return load_model_dir(out)


JSON_VALUES = st.recursive(
    st.one_of(
        st.none(),
        st.booleans(),
        st.integers(min_value=-(2**70), max_value=2**70),
        st.floats(allow_nan=True, allow_infinity=True),
        st.text(max_size=12),
    ),
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=10,
)


def _array_variant(a: np.ndarray, how: int, rng: np.random.Generator) -> np.ndarray:
    if how == 0:
        return a.ravel()  # flattened
    if how == 1:
        return a[:-1] if a.ndim and a.shape[0] > 1 else np.zeros((0,))  # one row short
    if how == 2:
        return a.astype(np.float32)
    if how == 3:
        return a.astype(str)
    if how == 4 and a.size and a.dtype.kind == "f":
        b = a.copy()
        b.flat[int(rng.integers(b.size))] = rng.choice([np.nan, np.inf, -np.inf, 1e308])
        return b
    if how == 5:
        return np.zeros(a.shape + (2,), a.dtype)  # one more axis
    if how == 6:
        return np.asarray(rng.integers(-5, 5, size=a.shape)).astype(np.int64)
    return np.zeros((), a.dtype)  # a scalar


def _load_and_use(d: Path) -> None:
    try:
        m = DanceModel.load(d)
    except ModelError as e:
        assert str(d) in str(e)
        return
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(40, m.scorer.n_features))
    lb = m.scorer.score_bars([feats, feats])
    assert lb.shape == (2, len(m.labels))
    m.decode(lb, "best")


@FUZZ
@given(st.data())
def test_model_json_field_replaced(base, tmp_path_factory, data):
    meta, arrays = base
    meta = json.loads(json.dumps(meta))
    path = [data.draw(st.sampled_from(sorted(meta)))]
    node = meta[path[0]]
    while isinstance(node, dict) and node and data.draw(st.booleans()):
        k = data.draw(st.sampled_from(sorted(node)))
        path.append(k)
        node = node[k]
    parent = meta
    for k in path[:-1]:
        parent = parent[k]
    if data.draw(st.integers(0, 4)) == 0:
        del parent[path[-1]]
    else:
        parent[path[-1]] = data.draw(JSON_VALUES)
    d = tmp_path_factory.mktemp("m")
    save_model_dir(d, meta, arrays)
    if path == ["schema"] or path == ["schema_version"]:  # save_model_dir writes these
        (d / "model.json").write_text(json.dumps(dict(meta, schema=parent.get("schema"))))
    _load_and_use(d)
    shutil.rmtree(d)


@FUZZ
@given(st.data())
def test_model_array_replaced(base, tmp_path_factory, data):
    meta, arrays = base
    group = data.draw(st.sampled_from(sorted(arrays)))
    name = data.draw(st.sampled_from(sorted(arrays[group])))
    how = data.draw(st.integers(0, 7))
    rng = np.random.default_rng(data.draw(st.integers(0, 2**16)))
    new = {g: dict(a) for g, a in arrays.items()}
    try:
        new[group][name] = _array_variant(arrays[group][name], how, rng)
    except (ValueError, TypeError):
        return  # not a variant of this array
    d = tmp_path_factory.mktemp("a")
    try:
        save_model_dir(d, meta, new)
    except ModelError:
        return  # refused when written (object arrays)
    _load_and_use(d)
    shutil.rmtree(d)
