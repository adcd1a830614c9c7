"""The engine's audio history: a preallocated ring of the last samples (absolute sample
indices), from which bar features are cut (:class:`AudioHistory`)."""

from __future__ import annotations

import numpy as np


class AudioHistory:
    """A ring of ``capacity`` float32 samples; ``written`` = absolute index one past the
    newest sample."""

    def __init__(self, capacity: int) -> None:
        self.samples = np.zeros(capacity, dtype=np.float32)
        self.written = 0

    def write(self, start: int, x: np.ndarray) -> None:
        """Store block ``x`` whose first sample has absolute index ``start``."""
        cap = self.samples.size
        n = x.shape[0]
        if n >= cap:
            x = x[-cap:]
            start += n - cap
            n = cap
        pos = start % cap
        first = min(n, cap - pos)
        self.samples[pos : pos + first] = x[:first]
        if first < n:
            self.samples[: n - first] = x[first:]
        self.written = start + n

    def segment(self, a: int, b: int) -> tuple[np.ndarray, int]:
        """Audio samples [a, b) (absolute), clamped to what the history still holds;
        returns (samples, absolute index of the first)."""
        cap = self.samples.size
        a = max(a, 0, self.written - cap)
        b = min(b, self.written)
        if b <= a:
            return np.zeros(0, np.float32), a
        idx = np.arange(a, b) % cap
        return self.samples[idx], a
