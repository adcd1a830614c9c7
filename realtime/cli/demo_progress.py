"""Progress of ``l2d demo`` on stderr: the step lines and their wall times
(:class:`Steps`), a progress bar over seconds of audio while the show runs
(:class:`LiveProgress`), and the number formats of those lines (:func:`fmt_s`,
:func:`fmt_bpm`)."""

from __future__ import annotations

import shutil
import sys
import time


class Steps:
    """Step lines on stderr (``[demo] 2/4 model ...``) and their wall times (s)."""

    def __init__(self, total: int, quiet: bool = False) -> None:
        self.total, self.quiet = total, quiet
        self.seconds: dict[str, float] = {}
        self._t0 = time.perf_counter()
        self._i = 0

    def say(self, msg: str) -> None:
        if not self.quiet:
            print(f"[demo] {msg}", file=sys.stderr, flush=True)

    def begin(self, name: str, what: str) -> float:
        self._i += 1
        self.say(f"{self._i}/{self.total} {name}: {what}")
        return time.perf_counter()

    def end(self, name: str, t0: float, what: str = "") -> None:
        dt = time.perf_counter() - t0
        self.seconds[name] = round(dt, 3)
        self.say(f"    {name} {what + ' ' if what else ''}({fmt_s(dt)})")

    def elapsed(self) -> float:
        return time.perf_counter() - self._t0


def fmt_s(s: float) -> str:
    """``83.2`` -> ``'1 min 23 s'``; ``4.21`` -> ``'4.2 s'``."""
    if s < 60:
        return f"{s:.1f} s"
    m, r = divmod(int(round(s)), 60)
    return f"{m} min {r:02d} s"


def fmt_bpm(tempo: list[float] | None) -> str:
    """``[120.2, 120.2]`` -> ``'120 BPM'``; ``[124, 122]`` -> ``'124->122 BPM'``."""
    if not tempo:
        return "? BPM"
    a, b = float(tempo[0]), float(tempo[-1])
    return f"{a:.0f} BPM" if abs(a - b) < 0.5 else f"{a:.0f}->{b:.0f} BPM"


class LiveProgress:
    """Progress over seconds of audio: a tqdm bar on a terminal, else a line every 5 s."""

    def __init__(self, total_s: float, desc: str, quiet: bool = False) -> None:
        self.total = float(total_s)
        self.quiet = quiet
        self._bar = None
        self._last_line = time.perf_counter()
        if not quiet and sys.stderr.isatty() and shutil.get_terminal_size().columns >= 40:
            try:
                from tqdm import tqdm
            except ImportError:  # the show install has no tqdm (the "train" extra): lines
                return
            self._bar = tqdm(
                total=round(self.total, 1),
                desc=desc,
                unit="s",
                file=sys.stderr,
                mininterval=0.5,
                bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s audio "
                "[{elapsed}<{remaining}]{postfix}",
            )

    def update(self, t_s: float, figure: str = "") -> None:
        t = min(float(t_s), self.total)
        if self.quiet:
            return
        if self._bar is not None:
            if figure:
                self._bar.set_postfix_str(figure, refresh=False)
            self._bar.n = min(round(t, 2), self._bar.total)
            self._bar.update(0)  # redraws at most every mininterval
        elif time.perf_counter() - self._last_line >= 5.0:
            self._last_line = time.perf_counter()
            print(
                f"[demo]     live {t:6.1f} / {self.total:.1f} s audio  figure {figure}",
                file=sys.stderr,
                flush=True,
            )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.n = self._bar.total
            self._bar.refresh()
            self._bar.close()
            self._bar = None
