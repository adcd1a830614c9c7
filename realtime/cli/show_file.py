"""Show files: every ``l2d live`` setting in one TOML file (``docs/show-files.md``).

``l2d live --show show.toml`` reads the settings of a show from a file, the model and the
input included; options given on the command line override the file's (a list option
such as ``--osc`` replaces the file's list). ``l2d live ... --print-show`` prints the
effective show file of that command line and exits, so that ``--print-show > show.toml``
then ``--show show.toml`` runs the same show.

The keys are the ``l2d live`` options' names with ``_`` for ``-`` (``beat_accent`` for
``--beat-accent``, ``model`` for the model directory, ``model_tempo = false`` for
``--no-model-tempo``); values are TOML strings, numbers, booleans and, for the
repeatable options, lists of strings. Relative paths (``model``, ``input`` when it names
a file, ``record``, ``stats``, ``log``, a ``beat_activation`` .npz) are relative to the
show file's folder (``input`` when it is an existing file or ends like an audio file);
``--print-show`` writes absolute ones. An unknown key or a bad value
is an error naming the key and the file.

How it works: :func:`defer_defaults` replaces every option's default by :data:`UNSET`
(``None`` for lists), so that after parsing :func:`resolve` knows which options the
command line gave; those keep their value, the others take the show file's value or,
failing that, the option's own default.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from learn2dance.realtime.errors import ParameterError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


class _Unset:
    """The default of every option until :func:`resolve`: "not on the command line"."""

    def __repr__(self) -> str:
        return "<unset>"


UNSET = _Unset()

#: options that are not show settings
NOT_SETTINGS = frozenset({"help", "show", "print_show"})
#: settings that are paths (relative ones are relative to the show file's folder)
PATH_KEYS = frozenset({"model", "record", "stats", "log"})

#: an ``input`` with one of these endings is a file (else a sound card's name or index)
_AUDIO_SUFFIXES = (".wav", ".flac", ".ogg", ".mp3", ".aiff", ".opus")

_INT_TYPES = {"int", "int_range", "seed_type"}
_FLOAT_TYPES = {"float", "finite_float", "beat_accent_type"}


@dataclass
class Setting:
    """One ``l2d live`` option as a show setting."""

    key: str
    action: argparse.Action
    default: Any
    kind: str  #: bool | list | int | float | str

    @property
    def help(self) -> str:
        h = " ".join(str(self.action.help or "").split())
        return h.split(" (default")[0].split("; ")[0][:140]


def _kind(a: argparse.Action) -> str:
    if isinstance(a, (argparse._StoreTrueAction, argparse._StoreFalseAction)):
        return "bool"
    if isinstance(a, argparse._AppendAction):
        return "list"
    name = getattr(a.type, "__name__", "")
    if name in _INT_TYPES:
        return "int"
    if name in _FLOAT_TYPES:
        return "float"
    return "str"


class ShowSpec:
    """The settings of a parser (its options less :data:`NOT_SETTINGS`), in order."""

    def __init__(self, parser: argparse.ArgumentParser) -> None:
        self.settings: dict[str, Setting] = {}
        for a in parser._actions:
            if a.dest in NOT_SETTINGS or a.dest == argparse.SUPPRESS:
                continue
            if isinstance(a, argparse._HelpAction):
                continue
            self.settings[a.dest] = Setting(a.dest, a, a.default, _kind(a))
        #: options that exclude each other (``--window`` / ``--headless``)
        self.exclusive = [
            [a.dest for a in g._group_actions] for g in parser._mutually_exclusive_groups
        ]


def defer_defaults(parser: argparse.ArgumentParser) -> ShowSpec:
    """Record the parser's settings and make their defaults :data:`UNSET` (lists:
    ``None``); the parsed namespace then tells which options were given. Call
    :func:`resolve` before using it."""
    spec = ShowSpec(parser)
    for s in spec.settings.values():
        s.action.default = None if s.kind == "list" else UNSET
    return spec


def _given(args: argparse.Namespace, s: Setting) -> bool:
    v = getattr(args, s.key, UNSET)
    return v is not UNSET and not (s.kind == "list" and v is None)


def resolve(args: argparse.Namespace, spec: ShowSpec) -> argparse.Namespace:
    """The effective settings: the command line's, then the show file's
    (``args.show``), then the defaults."""
    show = load_show(Path(args.show), spec) if getattr(args, "show", None) else {}
    given = {k for k, s in spec.settings.items() if _given(args, s)}
    for group in spec.exclusive:  # a command-line choice in a group overrides the file's
        if given & set(group):
            for k in group:
                show.pop(k, None)
    out = argparse.Namespace(**vars(args))
    for k, s in spec.settings.items():
        if k in given:
            continue
        setattr(out, k, show[k] if k in show else _default(s))
    return out


def _default(s: Setting) -> Any:
    d = s.default
    if s.kind == "list":
        return list(d or [])
    if isinstance(d, str) and s.action.type is not None:
        return s.action.type(d)
    return d


# ----------------------------------------------------------------------------- reading


def load_show(path: Path, spec: ShowSpec) -> dict[str, Any]:
    """The settings of a show file, checked (unknown key, wrong type, bad value: a
    :class:`ParameterError` naming the file and the key); relative paths resolved."""
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParameterError(f"--show {path}: show file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ParameterError(f"--show {path}: cannot be read ({e})") from e
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ParameterError(f"{path}: not a valid TOML show file ({e})") from e
    out: dict[str, Any] = {}
    for key, value in raw.items():
        s = spec.settings.get(key)
        if s is None:
            hint = ", ".join(sorted(spec.settings))
            raise ParameterError(f"{path}: unknown key {key!r} (show keys: {hint})")
        try:
            out[key] = _checked(s, value)
        except (argparse.ArgumentTypeError, ValueError, TypeError) as e:
            raise ParameterError(f"{path}: {key}: {e}") from None
    _resolve_paths(out, path.parent)
    return out


def _checked(s: Setting, v: Any) -> Any:
    """A show file value as the option would have parsed it."""
    a = s.action
    if s.kind == "bool":
        if not isinstance(v, bool):
            raise ValueError(f"expected true or false, got {v!r}")
        return v
    if s.kind == "list":
        items = [v] if isinstance(v, str) else v
        if not isinstance(items, list) or not all(isinstance(x, str) for x in items):
            raise ValueError(f"expected a string or a list of strings, got {v!r}")
        return list(items)
    if isinstance(v, bool) or isinstance(v, (dict, list)):
        raise ValueError(f"expected {'a number' if s.kind != 'str' else 'a string'}, got {v!r}")
    if s.kind == "int" and not isinstance(v, int):
        raise ValueError(f"expected an integer, got {v!r}")
    if s.kind == "float" and not isinstance(v, (int, float)):
        raise ValueError(f"expected a number, got {v!r}")
    if s.kind == "str" and not isinstance(v, str):
        raise ValueError(f"expected a string, got {v!r}")
    out = a.type(str(v)) if a.type is not None else v
    if a.choices is not None and out not in a.choices:
        raise ValueError(f"must be one of {', '.join(map(str, a.choices))}; got {v!r}")
    return out


def _resolve_paths(values: dict[str, Any], base: Path) -> None:
    """Relative paths of a show file -> relative to its folder."""
    for k in PATH_KEYS & set(values):
        if isinstance(values[k], str) and values[k]:
            values[k] = str(base / values[k]) if not Path(values[k]).is_absolute() else values[k]
    inp = values.get("input")
    if isinstance(inp, str) and not Path(inp).is_absolute():
        if (base / inp).is_file() or Path(inp).suffix.lower() in _AUDIO_SUFFIXES:
            values["input"] = str(base / inp)
    act = values.get("beat_activation")
    if isinstance(act, str) and act.lower().endswith(".npz") and not Path(act).is_absolute():
        values["beat_activation"] = str(base / act)


# ----------------------------------------------------------------------------- writing


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(str(v), ensure_ascii=False)  # a TOML basic string


def _absolute(key: str, v: Any) -> Any:
    """Paths as absolute paths (a printed show file runs from any folder)."""
    if not isinstance(v, str) or not v:
        return v
    if key in PATH_KEYS or (key == "input" and Path(v).is_file()):
        return str(Path(v).resolve())
    if key == "beat_activation" and v.lower().endswith(".npz"):
        return str(Path(v).resolve())
    return v


def show_text(args: argparse.Namespace, spec: ShowSpec, command: str = "l2d live") -> str:
    """The show file of the resolved settings ``args`` (``--print-show``): every setting
    with its help as a comment; unset ones (None) commented out."""
    lines = [
        f"# learn2dance show file: {command} --show THIS_FILE",
        "# every key is an option of `l2d live` (its name with _ for -); command-line",
        "# options override the file; relative paths are relative to this file's folder",
        "",
    ]
    for k, s in spec.settings.items():
        v = getattr(args, k, None)
        lines.append(f"# {s.help}" if s.help else f"# --{k.replace('_', '-')}")
        if v is None or v is UNSET:
            lines.append(f"# {k} =")
        else:
            lines.append(f"{k} = {_toml_value(_absolute(k, v))}")
    return "\n".join(lines) + "\n"
