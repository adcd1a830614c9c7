"""Fuzz harness of the corpus validator (hypothesis, bounded examples): a valid corpus
with one field of ``corpus.json``, a ``piece.json`` or a skeleton file replaced by a
hostile value (other JSON types, paths out of the corpus, NaN, huge numbers) either
loads or raises :class:`CorpusError` naming a file of the corpus; nothing else escapes,
and no file outside the corpus is opened."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from learn2dance.offline.corpus.format import load_corpus
from learn2dance.realtime.errors import CorpusError
from tests.support.format_corpus import make_corpus

pytestmark = pytest.mark.fuzz

#: examples per property (each writes and loads a 2-piece corpus: ~10 ms)
EXAMPLES = 150
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

HOSTILE = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=10),
    st.sampled_from(["../p1/motion.npz", "/etc/passwd", "../../x", "..", "a/../../b", ""]),
    st.lists(st.integers(-3, 3), max_size=3),
    st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    return make_corpus(tmp_path_factory.mktemp("fz") / "c")


def _files(root: Path) -> list[Path]:
    return sorted(
        [root / "corpus.json", *root.glob("pieces/*/piece.json"), *root.glob("skeletons/*.json")]
    )


def _paths_in(d: object, prefix: tuple = ()) -> list[tuple]:
    out = [prefix] if prefix else []
    if isinstance(d, dict):
        for k, v in d.items():
            out += _paths_in(v, prefix + (k,))
    elif isinstance(d, list) and d:
        for i in {0, len(d) - 1}:
            out += _paths_in(d[i], prefix + (i,))
    return out


_OPENED: list[Path] = []
_WATCH = [False]


def _audit(event: str, args: tuple) -> None:
    if _WATCH[0] and event == "open" and isinstance(args[0], (str, Path)):
        p = Path(args[0])
        if p.suffix not in (".py", ".pyc", ".so"):  # lazy imports are not data
            _OPENED.append(p)


sys.addaudithook(_audit)  # Python-level file opens (numpy, pathlib, json files)


@FUZZ
@given(data=st.data())
def test_one_field_replaced(template, tmp_path_factory, data):
    root = tmp_path_factory.mktemp("c") / "c"
    shutil.copytree(template, root)
    f = data.draw(st.sampled_from(_files(root)))
    d = json.loads(f.read_text())
    path = data.draw(st.sampled_from(_paths_in(d)))
    node = d
    for k in path[:-1]:
        node = node[k]
    if isinstance(node, dict) and data.draw(st.integers(0, 5)) == 0:
        del node[path[-1]]
    else:
        node[path[-1]] = data.draw(HOSTILE)
    f.write_text(json.dumps(d))
    _OPENED.clear()
    _WATCH[0] = True
    try:
        c = load_corpus(root, deep=True)
    except CorpusError as e:
        assert str(root) in str(e.path) or str(e.path).startswith(str(root)), e
    else:
        for p in c.pieces:
            if p.has_motion:
                m = p.load_motion()
                assert np.all(np.isfinite(m.angles))
    finally:
        _WATCH[0] = False
    outside = [p for p in _OPENED if not p.resolve().is_relative_to(root.resolve())]
    assert not outside, outside
    shutil.rmtree(root.parent)
