"""Fuzz harness of the BVH reader (hypothesis, bounded examples): random bytes, and a
valid file with tokens replaced, deleted or repeated, either read into finite arrays of
the declared size or raise :class:`CorpusError` naming the file; nothing else escapes."""

from __future__ import annotations

import gzip

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from learn2dance.realtime.errors import CorpusError
from learn2dance.realtime.motion.bvh import read_bvh
from tests.support.motion import SMALL_BVH as SMALL

pytestmark = pytest.mark.fuzz

#: examples per property (each reads one small file: ~1 ms)
EXAMPLES = 300
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
NASTY = st.one_of(
    st.sampled_from(
        [
            "{",
            "}",
            "ROOT",
            "JOINT",
            "End",
            "Site",
            "OFFSET",
            "CHANNELS",
            "MOTION",
            "Frames:",
            "Frame",
            "Time:",
            "nan",
            "inf",
            "-inf",
            "1e309",
            "-1",
            "0",
            "1e-9",
            "99999999999",
            "Xrotation",
            "Xposition",
            "HIERARCHY",
            "",
        ]
    ),
    st.text(max_size=6),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)


def _check(path) -> None:
    try:
        m = read_bvh(path)
    except CorpusError as e:
        assert str(path) in str(e)
        return
    f, j = m.n_frames, m.skeleton.n_joints
    assert m.angles.shape == (f, j, 3) and m.root_pos.shape == (f, 3)
    assert np.all(np.isfinite(m.angles)) and np.all(np.isfinite(m.root_pos))
    assert np.all(np.isfinite(m.skeleton.offsets)) and 1e-3 <= 1.0 / m.fps <= 1.0


@FUZZ
@given(st.binary(max_size=400))
def test_random_bytes(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("b") / "x.bvh"
    p.write_bytes(data)
    _check(p)
    g = p.with_suffix(".bvh.gz")
    g.write_bytes(data)  # not gzip at all
    _check(g)


LINES = [ln.split() for ln in SMALL.splitlines()]


def _edited(edits: list[tuple[int, int, int, str]]) -> str:
    """SMALL with line-preserving edits (line, token, how, new): how 0 replaces the token,
    1 deletes it, 2 repeats it three times, 3 deletes the line, 4 repeats the line."""
    lines = [list(ln) for ln in LINES]
    for li, ti, how, new in edits:
        li %= len(lines)
        ln = lines[li]
        if how == 3:
            del lines[li]
        elif how == 4:
            lines[li:li] = [list(ln)] * 2
        elif ln:
            ti %= len(ln)
            if how == 0:
                ln[ti] = new
            elif how == 1:
                del ln[ti]
            else:
                ln[ti:ti] = [ln[ti]] * 2
        if not lines:
            break
    return "\n".join(" ".join(ln) for ln in lines) + "\n"


def test_unedited_template_reads():
    """The harness edits a file that reads (so an edit's effect is what is tested)."""
    import tempfile
    from pathlib import Path

    p = Path(tempfile.mkdtemp()) / "ok.bvh"
    p.write_text(_edited([]))
    assert read_bvh(p).n_frames == 3


@FUZZ
@given(
    st.lists(
        st.tuples(st.integers(0, 99), st.integers(0, 99), st.integers(0, 4), NASTY),
        min_size=1,
        max_size=4,
    ),
    st.booleans(),
)
def test_tokens_and_lines_edited(tmp_path_factory, edits, gz):
    p = tmp_path_factory.mktemp("t") / ("x.bvh.gz" if gz else "x.bvh")
    data = _edited(edits).encode("utf-8", "replace")
    p.write_bytes(gzip.compress(data) if gz else data)
    _check(p)
