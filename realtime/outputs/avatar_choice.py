"""Which body the built-in renderer draws: ``--avatar`` of ``l2d live``, ``l2d render`` and
``l2d demo``.

- ``default``: the project's own skinned character (:mod:`.default_character`, built and
  written as glTF binary in memory, then loaded like any file);
- ``capsules``: the shaded capsules of :mod:`.avatar_body`;
- ``FILE``: a glTF 2.0 (``.glb`` / ``.gltf``) or VRM 0.x / 1.0 (``.vrm``) avatar.

The command sets the show's choice once (:func:`set_avatar`, which loads and checks the
file so a bad one fails before the show starts); the window and video sinks read it when
they create their renderer (:func:`current_avatar`). Until a command sets it, renderers
draw capsules.
"""

from __future__ import annotations

import argparse

from learn2dance.realtime.outputs.avatar_model import AvatarModel, load_avatar, load_avatar_bytes

_STATE: dict[str, AvatarModel | None] = {"model": None}


def load_choice(spec: str) -> AvatarModel | None:
    """The avatar model of a ``--avatar`` value (None = capsules)."""
    if spec == "capsules":
        return None
    if spec == "default":
        from learn2dance.realtime.outputs.default_character import default_character_glb

        return load_avatar_bytes(default_character_glb(), "the default character")
    return load_avatar(spec)


def set_avatar(spec: str) -> AvatarModel | None:
    """Load ``spec`` and make it the body every renderer created after this draws."""
    _STATE["model"] = load_choice(spec)
    return _STATE["model"]


def current_avatar() -> AvatarModel | None:
    """The show's avatar (None = capsules)."""
    return _STATE["model"]


def add_avatar_option(p: argparse.ArgumentParser) -> None:
    """``--avatar FILE|default|capsules``."""
    p.add_argument(
        "--avatar",
        default="default",
        metavar="FILE",
        help="the dancer's body: a glTF 2.0 (.glb/.gltf) or VRM 0.x/1.0 (.vrm) avatar, "
        "'default' (the built-in skinned character, the default) or 'capsules'",
    )
