"""Model directories: ``model.json`` + ``.npz`` arrays, never pickle.

A model directory holds

- ``model.json``: ``{"schema": "learn2dance.model", "schema_version": 1, ...}``
  with the feature settings, sample rate, meter, figure labels, a training summary
  and one section per sub-model;
- one or more ``.npz`` files named in ``model.json`` (``"arrays": {"name": "file.npz"}``),
  each loaded with ``allow_pickle=False``.

This module only reads and writes the container; the sub-models define their
own sections. It needs nothing but numpy, so the live engine can load a model
without the training stack.
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from learn2dance.realtime.errors import ModelError

SCHEMA = "learn2dance.model"
SCHEMA_VERSION = 1


def save_model_dir(
    out_dir: str | Path, meta: dict[str, Any], arrays: dict[str, dict[str, np.ndarray]]
) -> Path:
    """Write ``meta`` to ``out_dir/model.json`` and each array group to ``out_dir/<group>.npz``.

    ``arrays`` maps a group name (for example ``"measure_models"``) to a dict of arrays.
    Files are written to a temporary name first and renamed, so an interrupted save never
    leaves a half-written model that looks complete.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = dict(meta)
    meta["schema"] = SCHEMA
    meta["schema_version"] = SCHEMA_VERSION
    files: dict[str, str] = {}
    for group, arrs in arrays.items():
        fname = f"{group}.npz"
        tmp = out / f".{fname}.tmp.npz"
        clean = {}
        for k, v in arrs.items():
            a = np.asarray(v)
            if a.dtype == object:
                raise ModelError(
                    out / fname, f"array {k!r} has dtype object; models are plain arrays"
                )
            clean[k] = a
        np.savez_compressed(tmp, **clean)
        os.replace(tmp, out / fname)
        files[group] = fname
    meta["arrays"] = files
    tmp = out / ".model.json.tmp"
    tmp.write_text(json.dumps(meta, indent=2, sort_keys=False) + "\n", encoding="utf-8")
    os.replace(tmp, out / "model.json")
    return out


def load_model_dir(
    model_dir: str | Path,
) -> tuple[dict[str, Any], dict[str, dict[str, np.ndarray]]]:
    """Load and validate a model directory; return ``(meta, arrays)``.

    Raises :class:`ModelError` naming the file when the directory, ``model.json`` or an
    array file is missing or corrupt, or when the schema or its version do not match.
    """
    d = Path(model_dir)
    if _is_loop(d):
        raise ModelError(d, "is a symbolic link loop, not a model directory")
    if d.exists() and not d.is_dir():
        raise ModelError(
            d, "is not a directory: give the model directory `l2d train` wrote (with model.json)"
        )
    if not d.is_dir():
        raise ModelError(d, "model directory does not exist (train one with `l2d train`)")
    mj = d / "model.json"
    if _is_loop(mj):
        raise ModelError(mj, "is a symbolic link loop")
    if not mj.is_file():
        raise ModelError(mj, "missing model.json: not a learn2dance model directory")
    meta = read_json_bounded(mj, MAX_JSON_BYTES, MAX_JSON_DEPTH)
    if not isinstance(meta, dict):
        raise ModelError(mj, f"must hold a JSON object, got a JSON {type(meta).__name__}")
    if meta.get("schema") != SCHEMA:
        raise ModelError(mj, f"field 'schema' must be {SCHEMA!r}, got {meta.get('schema')!r}")
    ver = meta.get("schema_version")
    if ver != SCHEMA_VERSION:
        raise ModelError(
            mj, f"schema_version {ver!r} is not supported (this learn2dance reads {SCHEMA_VERSION})"
        )
    files = meta.get("arrays")
    files = {} if files is None else files
    if not isinstance(files, dict):
        raise ModelError(mj, "field 'arrays' must be an object {group: file.npz}")
    arrays: dict[str, dict[str, np.ndarray]] = {}
    for group, fname in files.items():
        f = _array_file(d, mj, group, fname)
        if not f.is_file():
            raise ModelError(f, f"array file for {group!r} named in model.json is missing")
        try:
            with np.load(f, allow_pickle=False) as z:
                arrays[group] = {k: z[k] for k in z.files}
        except Exception as e:  # zipfile.BadZipFile, ValueError, OSError ...
            raise ModelError(f, f"corrupt array file ({type(e).__name__}: {e})") from e
        for k, a in arrays[group].items():
            if a.dtype.kind not in "biuf":
                raise ModelError(
                    f, f"array {k!r} has dtype {a.dtype}: model arrays are numbers or bools"
                )
            check_finite(f, k, a)
    return meta, arrays


#: model.json: at most this many bytes and this deep (objects / lists inside each other)
MAX_JSON_BYTES = 64 * 2**20
MAX_JSON_DEPTH = 32


def _is_loop(p: Path) -> bool:
    try:
        p.stat()
    except OSError as e:
        return e.errno == errno.ELOOP
    return False


def json_depth(text: str) -> int:
    """The deepest nesting of ``[`` / ``{`` in JSON text (brackets inside strings count
    too: an upper bound), without recursion."""
    b = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    step = np.isin(b, (91, 123)).astype(np.int64) - np.isin(b, (93, 125))
    return int(np.cumsum(step).max()) if b.size else 0


def read_json_bounded(path: Path, max_bytes: int, max_depth: int) -> Any:
    """``json.loads`` of ``path`` with its size and nesting bounded (ModelError naming the
    file otherwise): a hostile file can neither exhaust memory nor the recursion limit."""
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise ModelError(path, f"is {size} bytes; at most {max_bytes} are read")
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ModelError(path, f"cannot read ({type(e).__name__}: {e})") from e
    if json_depth(text) > max_depth:
        raise ModelError(path, f"nested deeper than {max_depth} levels")
    try:
        return json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        raise ModelError(path, f"corrupt JSON ({e})") from e


def _array_file(d: Path, mj: Path, group: str, fname: Any) -> Path:
    """``d / fname`` for the ``arrays`` entry ``group``: a relative file name that stays
    inside the model directory (no absolute paths, no ``..`` out of it)."""
    where = f"field 'arrays.{group}'"
    if not isinstance(fname, str) or not fname:
        raise ModelError(mj, f"{where} must be a file name, got {fname!r}")
    rel = Path(fname)
    if rel.is_absolute() or rel.drive or ".." in rel.parts:
        raise ModelError(mj, f"{where}: {fname!r} must be a file inside the model directory")
    f = d / rel
    try:
        inside = f.resolve().is_relative_to(d.resolve())
    except (OSError, RuntimeError):  # RuntimeError: a symbolic link loop (Python < 3.13)
        inside = False
    if not inside:  # e.g. a symbolic link out of the directory
        raise ModelError(mj, f"{where}: {fname!r} must be a file inside the model directory")
    return f


def check_finite(
    f: str | Path,
    name: str,
    a: np.ndarray,
    advice: str = "the model is corrupt (retrain it with `l2d train`)",
) -> None:
    """Reject NaN / infinite numbers in array ``name`` of file ``f`` (:class:`ModelError`
    naming both, the first bad index and ``advice``). ``-inf`` is allowed only in
    log-probability arrays (a ``log`` word in the name: ``log_A``, ``state_log_A``), where
    it means "impossible". The rule of both loading and writing a model (``l2d train``)."""
    a = np.asarray(a)
    if a.dtype.kind not in "fc" or a.size == 0:
        return
    bad = np.isnan(a) | np.isposinf(a) if a.dtype.kind == "f" else ~np.isfinite(a)
    if a.dtype.kind == "f" and "log" not in name.split("_"):
        bad |= np.isneginf(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ModelError(
            f,
            f"array {name!r} contains {a[idx]} at index {idx} ({int(bad.sum())} non-finite "
            f"values): {advice}",
        )
