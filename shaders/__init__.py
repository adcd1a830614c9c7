"""GLSL shader files, shipped as package data. Use :func:`shader_path` to find one."""

from __future__ import annotations

from pathlib import Path

SHADER_DIR = Path(__file__).resolve().parent


def shader_path(name: str) -> Path:
    """Return the path of the shader file ``name`` (for example ``"limb.vert"``)."""
    p = SHADER_DIR / name
    if not p.is_file():
        raise FileNotFoundError(f"shader {name!r} not found in {SHADER_DIR}")
    return p


def read_shader(name: str) -> str:
    """Return the source text of the shader file ``name``."""
    return shader_path(name).read_text(encoding="utf-8")
