"""Which material trains, which chooses settings (dev) and which is reported (test).

Ballroom (``../shared/data/ballroom``): only pieces not flagged as misaligned in DATA.md;
downbeats where ``start_pos > 0`` (where the labelled bar start is reliable) and on the
``start_pos = 0`` pieces of :data:`BALLROOM_BAR_SHIFT`, shifted by whole beats
(:func:`ballroom_bar_shift`, the same rule in every part). The flagged pieces are used
for nothing. ``../shared/data/beats`` (human annotations) is test
only. music21 works are split by a hash of the work's corpus path (:func:`score_split`),
so a work never lands in two parts; the rendered test set is also rendered through a
soundfont the training set never uses (:data:`TEST_SOUNDFONT`). Synthetic tracks: the
evaluation's fixed cases are dev; training draws other seeds.
"""

from __future__ import annotations

import hashlib

#: ballroom pieces flagged in DATA.md (labelled beat count does not match the audio)
BALLROOM_FLAGGED = frozenset({"C_1", "C_3", "C_4", "C_8", "R_1", "R_7", "W_14", "W_16", "W_18"})
BALLROOM_TEST = ("W_4", "W_10", "W_17", "W_25", "W_29", "W_31", "C_5", "R_3", "R_8", "R_10")
BALLROOM_DEV = ("W_20", "W_24", "W_27", "W_33", "C_6", "R_4", "R_9")
BALLROOM_TRAIN = (
    "W_6", "W_12", "W_21", "W_28", "W_30", "W_32", "W_34",
    "C_2", "C_7", "R_2", "R_5", "R_6",
)  # fmt: skip

#: ``start_pos = 0`` pieces whose bass downbeat is a whole number of beats after (+) or
#: before (-) the labelled bar start, where DATA.md's check and docs/ballroom.md's bass
#: measure agree (W_12: DATA.md says one beat early, the bass measure on time; not used)
BALLROOM_BAR_SHIFT = {"W_21": 1, "W_30": 1, "W_32": 1, "W_33": 1, "W_6": -1}

#: soundfonts (Debian packages fluid-soundfont-gm, timgm6mb-soundfont,
#: musescore-general-soundfont); the last renders the test set only
TRAIN_SOUNDFONTS = (
    "/usr/share/sounds/sf2/FluidR3_GM.sf2",
    "/usr/share/sounds/sf2/TimGM6mb.sf2",
)
TEST_SOUNDFONT = "/usr/share/sounds/sf3/MuseScore_General.sf3"


def ballroom_part(name: str) -> str | None:
    """``"train"``, ``"dev"``, ``"test"`` or None (flagged / not listed) for ``W_4`` etc."""
    if name in BALLROOM_TEST:
        return "test"
    if name in BALLROOM_DEV:
        return "dev"
    if name in BALLROOM_TRAIN:
        return "train"
    return None


def score_split(corpus_path: str) -> str:
    """The part of a music21 corpus work: 70 % train, 15 % dev, 15 % test by a stable
    hash of its corpus path (e.g. ``"essenFolksong/altdeu10.abc#3"``)."""
    h = int(hashlib.sha256(corpus_path.encode()).hexdigest()[:8], 16) % 100
    return "train" if h < 70 else ("dev" if h < 85 else "test")


def ballroom_bar_shift(name: str, start_pos: int) -> int | None:
    """Beats from a ballroom piece's labelled bar start to its real one: 0 where
    ``start_pos > 0``, :data:`BALLROOM_BAR_SHIFT`'s where listed, None (bar phase not
    known) otherwise. Train, dev and test go by this one rule."""
    if start_pos > 0:
        return 0
    return BALLROOM_BAR_SHIFT.get(name)
