"""The avatar's HUD: tempo, beat dots, bar number and time, the current / next figure
and the bar progress, as textured quads over the scene (pixels, top-left origin).

:class:`HudState` is what the HUD shows (updated by the sink hooks); :func:`hud_vertices`
lays it out into one vertex array for ``shaders/hud.*``. Text comes from a
:class:`FontAtlas` rendered once with Pillow from DejaVu Sans Bold, found in the system's
font folders (Debian/Ubuntu ``fonts-dejavu-core``), or Pillow's built-in scalable font
(Pillow >= 10.1) where DejaVu is not installed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from learn2dance.realtime.engine.sinks import BarInfo, BeatInfo, PoseFrame
from learn2dance.realtime.errors import L2DError
from learn2dance.realtime.outputs.avatar_body import Style

_FONT_PX = 48
_FIRST, _LAST = 32, 126
_FONT_FILE = "DejaVuSans-Bold.ttf"
#: where fonts live (Linux distributions, per user, macOS, Windows), searched in order
FONT_DIRS = (
    "/usr/share/fonts",
    "/usr/local/share/fonts",
    "~/.local/share/fonts",
    "~/.fonts",
    "/Library/Fonts",
    "/System/Library/Fonts",
    "C:/Windows/Fonts",
)


@lru_cache(maxsize=4)
def find_font_file(name: str = _FONT_FILE) -> Path | None:
    """The first file called ``name`` in :data:`FONT_DIRS` (searched recursively), or None."""
    for d in FONT_DIRS:
        root = Path(d).expanduser()
        if not root.is_dir():
            continue
        hits = sorted(root.rglob(name))
        if hits:
            return hits[0]
    return None


def _load_font(px: int):
    """DejaVu Sans Bold at ``px`` pixels, else Pillow's built-in scalable font."""
    from PIL import ImageFont

    path = find_font_file()
    if path is not None:
        return ImageFont.truetype(str(path), px)
    try:
        return ImageFont.load_default(size=px)
    except TypeError as e:  # Pillow < 10.1: only a small bitmap font
        raise L2DError(
            f"no {_FONT_FILE} in {', '.join(FONT_DIRS)} and Pillow < 10.1 has no scalable "
            "built-in font: install DejaVu fonts (apt install fonts-dejavu-core) or Pillow >= 10.1"
        ) from e


class FontAtlas:
    """ASCII 32..126 rendered once with Pillow (DejaVu Sans Bold, see :func:`_load_font`)
    into a (R8) texture atlas.

    ``advance[c]`` and ``box[c]`` (x0, y0, x1, y1 relative to the pen at the baseline)
    are in atlas pixels at the atlas size ``px``; ``uv[c]`` is (u0, v0, u1, v1).
    """

    def __init__(self, px: int = _FONT_PX) -> None:
        from PIL import Image, ImageDraw

        font = _load_font(px)
        cell = int(px * 1.5)
        cols = 16
        rows = math.ceil((_LAST - _FIRST + 1) / cols)
        img = Image.new("L", (cols * cell, rows * cell), 0)
        draw = ImageDraw.Draw(img)
        ascent, _descent = font.getmetrics()
        self.px = px
        self.ascent = ascent
        self.advance: dict[str, float] = {}
        self.box: dict[str, tuple[float, float, float, float]] = {}
        self.uv: dict[str, tuple[float, float, float, float]] = {}
        w, h = img.size
        for i, code in enumerate(range(_FIRST, _LAST + 1)):
            ch = chr(code)
            cx, cy = (i % cols) * cell, (i // cols) * cell
            ox, oy = cx + px // 4, cy + px // 6
            draw.text((ox, oy), ch, font=font, fill=255)
            x0, y0, x1, y1 = font.getbbox(ch)
            self.advance[ch] = font.getlength(ch)
            x0, y0, x1, y1 = x0 - 1, y0 - 1, x1 + 1, y1 + 1
            self.box[ch] = (x0, y0 - ascent, x1, y1 - ascent)
            self.uv[ch] = ((ox + x0) / w, (oy + y0) / h, (ox + x1) / w, (oy + y1) / h)
        self.image = np.asarray(img, dtype=np.uint8)

    def width(self, text: str, size_px: float) -> float:
        sc = size_px / self.px
        return sum(self.advance.get(c, self.advance["?"]) for c in text) * sc


@dataclass
class HudState:
    """What the HUD shows; updated by the sink hooks (all times are audio seconds)."""

    title: str = "learn2dance"
    tempo_bpm: float = 0.0
    meter: int = 4
    beat_position: int = 0  # 1 = downbeat, 0 = none yet
    beat_index: int = -1
    last_beat_t: float = -1e9
    bar_index: int = -1
    label: str = ""
    next_label: str = ""
    bar_phase: float = 0.0
    t: float = 0.0
    paused: bool = False
    visible: bool = True

    def on_beat(self, beat: BeatInfo) -> None:
        self.beat_index, self.beat_position = beat.index, beat.position
        self.last_beat_t = beat.t
        if beat.tempo_bpm > 0:
            self.tempo_bpm = beat.tempo_bpm

    def on_bar(self, bar: BarInfo) -> None:
        self.bar_index, self.label, self.next_label = bar.index, bar.label, bar.next_label
        if bar.tempo_bpm > 0:
            self.tempo_bpm = bar.tempo_bpm
        if bar.meter > 0:
            self.meter = bar.meter

    def on_frame(self, frame: PoseFrame) -> None:
        self.t = frame.t
        self.bar_phase = float(frame.bar_phase)
        if frame.bar >= 0:
            self.bar_index = frame.bar
        if frame.label:
            self.label = frame.label


class _HudBuilder:
    """Collects HUD quads (pixels, top-left origin) into one (N, 9) vertex array:
    x, y, u, v, r, g, b, a, mode. Glyph runs are cached per (text, size)."""

    _CORNERS = np.array([[0, 0], [1, 0], [1, 1], [0, 0], [1, 1], [0, 1]], "f4")

    def __init__(self, font: FontAtlas, cache: dict) -> None:
        self.font = font
        self.parts: list[np.ndarray] = []
        self.cache = cache

    def quad(self, x0, y0, x1, y1, color, mode, uv=(0.0, 0.0, 1.0, 1.0)) -> None:
        q = np.empty((6, 9), "f4")
        c = self._CORNERS
        q[:, 0] = x0 + c[:, 0] * (x1 - x0)
        q[:, 1] = y0 + c[:, 1] * (y1 - y0)
        q[:, 2] = uv[0] + c[:, 0] * (uv[2] - uv[0])
        q[:, 3] = uv[1] + c[:, 1] * (uv[3] - uv[1])
        q[:, 4:8] = tuple(color) + ((1.0,) if len(color) == 3 else ())
        q[:, 8] = mode
        self.parts.append(q)

    def _run(self, s: str, size: float) -> tuple[np.ndarray, float]:
        key = (s, round(size, 2))
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        f = self.font
        sc = size / f.px
        rows = []
        x = 0.0
        c = self._CORNERS
        for ch in s:
            if ch not in f.uv:
                ch = "?"
            if ch != " ":
                x0, y0, x1, y1 = f.box[ch]
                u0, v0, u1, v1 = f.uv[ch]
                q = np.zeros((6, 9), "f4")
                q[:, 0] = x + (x0 + c[:, 0] * (x1 - x0)) * sc
                q[:, 1] = (y0 + c[:, 1] * (y1 - y0)) * sc
                q[:, 2] = u0 + c[:, 0] * (u1 - u0)
                q[:, 3] = v0 + c[:, 1] * (v1 - v0)
                rows.append(q)
            x += f.advance[ch] * sc
        arr = np.concatenate(rows) if rows else np.zeros((0, 9), "f4")
        if len(self.cache) > 512:
            self.cache.clear()
        self.cache[key] = (arr, x)
        return arr, x

    def text(self, x, y, s, size, color, shadow: float = 0.0) -> float:
        """Draw ``s`` with its baseline at y (with a dark drop shadow offset by ``shadow``
        px when > 0); returns the pen x after the text."""
        arr, w = self._run(s, size)
        if len(arr):
            if shadow > 0:
                d = arr.copy()
                d[:, 0] += x + shadow
                d[:, 1] += y + shadow
                d[:, 4:8] = (0.0, 0.0, 0.0, 0.75)
                self.parts.append(d)
            q = arr.copy()
            q[:, 0] += x
            q[:, 1] += y
            q[:, 4:8] = tuple(color) + ((1.0,) if len(color) == 3 else ())
            self.parts.append(q)
        return x + w

    def array(self) -> np.ndarray:
        return np.concatenate(self.parts) if self.parts else np.zeros((0, 9), "f4")


def _clip(s: str, n: int) -> str:
    return s if len(s) <= n else s[: n - 1] + "~"


def hud_vertices(
    font: FontAtlas, cache: dict, hud: HudState, style: Style, width: int, height: int
) -> tuple[np.ndarray, int]:
    """The HUD of ``hud`` for a ``width`` x ``height`` px frame: ((N, 9) float32 vertices,
    number of leading panel vertices to draw opaque). ``cache`` keeps glyph runs."""
    ui = max(height / 720.0, 0.35)
    hb = _HudBuilder(font, cache)
    pad = 18 * ui
    panel = (0.06, 0.06, 0.085, 1.0)  # opaque: no blending over big areas (cheaper)
    meter = max(int(hud.meter), 1)
    dot = 22 * ui
    pw = max(250 * ui, pad * 2 + meter * dot * 1.6)
    now_s = _clip(hud.label or "-", 28)
    next_s = _clip(hud.next_label or "-", 40)
    need = max(font.width(now_s, 38 * ui), font.width(next_s, 24 * ui))
    bw = min(width - 2 * pad, max(440 * ui, need + pad * 2 + 80 * ui))
    x0, y1 = pad, height - pad
    y0 = y1 - 104 * ui
    if style.hud_panels:  # opaque panels first (drawn without blending)
        hb.quad(pad, pad, pad + pw, pad + 128 * ui, panel, 1)
        hb.quad(x0, y0, x0 + bw, y1, panel, 1)
    n_panels = len(hb.parts) * 6
    sh = 0.0 if style.hud_panels else max(1.5 * ui, 1.0)  # drop shadow without panels
    _tempo_and_beats(hb, hud, style, ui, pad, meter, sh)
    # bottom: current and next figure, bar progress
    _figures(hb, style, ui, pad, (x0, y0, bw, y1), (now_s, next_s), hud.bar_phase, sh)
    # top-right: title and pause state
    dim = (0.75, 0.76, 0.82, 1.0)
    title = hud.title + ("   PAUSED" if hud.paused else "")
    tw = font.width(title, 20 * ui)
    hb.text(width - pad - tw, pad + 24 * ui, title, 20 * ui, dim, sh)
    return hb.array(), n_panels


def _tempo_and_beats(
    hb: _HudBuilder, hud: HudState, style: Style, ui: float, pad: float, meter: int, sh: float
) -> None:
    """Top left: tempo, beat dots (the current one flashes), bar number and time."""
    white = (0.96, 0.96, 0.98, 1.0)
    dim = (0.75, 0.76, 0.82, 1.0)
    acc = style.accent + (1.0,)
    dot = 22 * ui
    tempo = f"{hud.tempo_bpm:5.1f}" if hud.tempo_bpm > 0 else "  ---"
    x = hb.text(pad * 2, pad + 52 * ui, tempo, 44 * ui, white, sh)
    hb.text(x + 8 * ui, pad + 52 * ui, "BPM", 20 * ui, dim, sh)
    flash = math.exp(-max(hud.t - hud.last_beat_t, 0.0) / 0.18) if hud.t >= hud.last_beat_t else 0.0
    for i in range(meter):
        cx = pad * 2 + i * dot * 1.6 + dot / 2
        cy = pad + 82 * ui
        on = hud.beat_position == i + 1
        base = (0.35, 0.36, 0.42)
        col = acc[:3] if i == 0 else (0.55, 0.85, 1.0)
        c = tuple(
            b + (cc - b) * (0.35 + 0.65 * flash if on else 0.0)
            for b, cc in zip(base, col, strict=True)
        )
        r = dot / 2 * (1.0 + (0.35 * flash if on else 0.0))
        if sh:
            rr = r + sh
            hb.quad(cx - rr, cy - rr, cx + rr, cy + rr, (0.0, 0.0, 0.0, 0.6), 2)
        hb.quad(cx - r, cy - r, cx + r, cy + r, c + (1.0,), 2)
    bar = f"bar {hud.bar_index + 1}" if hud.bar_index >= 0 else "bar -"
    hb.text(pad * 2, pad + 118 * ui, bar, 20 * ui, dim, sh)
    hb.text(pad * 2 + 110 * ui, pad + 118 * ui, f"{hud.t:7.2f} s", 20 * ui, dim, sh)


def _figures(
    hb: _HudBuilder,
    style: Style,
    ui: float,
    pad: float,
    box: tuple[float, float, float, float],
    labels: tuple[str, str],
    bar_phase: float,
    sh: float,
) -> None:
    """Bottom left, in ``box`` = (x0, y0, width, y1): the current and the next figure, and
    the bar progress."""
    x0, y0, bw, y1 = box
    now_s, next_s = labels
    white = (0.96, 0.96, 0.98, 1.0)
    dim = (0.75, 0.76, 0.82, 1.0)
    acc = style.accent + (1.0,)
    hb.text(x0 + pad, y0 + 30 * ui, "NOW", 18 * ui, acc, sh)
    hb.text(x0 + pad + 70 * ui, y0 + 44 * ui, now_s, 38 * ui, white, sh)
    hb.text(x0 + pad, y0 + 78 * ui, "NEXT", 18 * ui, dim, sh)
    hb.text(x0 + pad + 70 * ui, y0 + 80 * ui, next_s, 24 * ui, (0.88, 0.88, 0.92, 1.0), sh)
    px0, px1 = x0 + pad, x0 + bw - pad
    py = y1 - 12 * ui
    hb.quad(px0, py, px1, py + 5 * ui, (0.12, 0.12, 0.15, 0.85), 1)
    ph = float(np.clip(bar_phase, 0.0, 1.0))
    hb.quad(px0, py, px0 + (px1 - px0) * ph, py + 5 * ui, acc, 1)
