"""The refactor check (tests.benchmarks.golden) finds a changed output and ignores timings."""

from __future__ import annotations

import json
from pathlib import Path

from tests.benchmarks.golden import compare, without_timings


def _write(root: Path, stats: dict, bvh: bytes) -> Path:
    root.mkdir()
    (root / "live_stats.json").write_text(json.dumps(stats))
    (root / "live.bvh").write_bytes(bvh)
    (root / "live.log").write_text("log lines differ freely")
    return root


def test_timings_are_ignored_and_results_are_not() -> None:
    stats = {"wall_seconds": 1.0, "block_ms": {"p99": 2.0}, "figures": ["A"], "seconds": 3}
    assert without_timings(stats) == {"figures": ["A"]}


def test_compare_flags_a_changed_output(tmp_path: Path) -> None:
    a = _write(tmp_path / "a", {"figures": ["A", "B"], "wall_seconds": 1.0}, b"MOTION 1")
    b = _write(tmp_path / "b", {"figures": ["A", "B"], "wall_seconds": 9.0}, b"MOTION 1")
    c = _write(tmp_path / "c", {"figures": ["A", "C"], "wall_seconds": 1.0}, b"MOTION 2")
    assert all(line.startswith("same") for line in compare(a, b))
    assert len(compare(a, b)) == 2  # logs are not compared
    assert [line.split()[0] for line in compare(a, c)] == ["DIFF", "DIFF"]
