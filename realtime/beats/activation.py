"""A learned, causal beat activation: a small MLP on the recent band flux.

The hand-made activation (``beats._activation``) squashes the broadband log-mel flux
relative to its recent peak level, so every onset counts alike: a hi-hat on the off-beat
argues for a beat as much as the kick and the snare on it. This model looks at *which*
bands moved over the last ``ctx`` frames and returns how likely the frame is a beat.

Input per frame: the front end's 48 half-wave-rectified log-mel flux bands, averaged in
groups of 3 into 16 bands, divided by the tracker's peak level (the same level the
hand-made activation uses, so the input does not depend on the gain), ``log1p``-compressed;
the current and the ``ctx - 1`` previous frames are stacked (causal). One tanh hidden layer,
a logistic output ``p``, then a fixed calibration ``a = sigmoid(k * logit(p) + b)`` that maps
the frame probability onto the beat filter's observation scale; ``a`` is clipped to
[0.01, 0.99] like the hand-made activation.

The weights are data, never pickled: an ``.npz`` with ``schema_version``, ``W1``
(16 ctx, H), ``b1`` (H,), ``W2`` (H,), ``b2``, ``ctx``, ``calib_k``, ``calib_b``.
``learn2dance.offline.training.beat_activation`` trains them (``python -m
learn2dance.offline.training.beat_activation --help``); the shipped file is
``realtime/beats/beat_activation.npz``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from learn2dance.realtime.beats.kernels import mlp_activation
from learn2dance.realtime.errors import ParameterError

SCHEMA_VERSION = 1
N_BANDS = 16
#: the front end's mel bands averaged into one model band
GROUP = 3
DEFAULT_PATH = Path(__file__).with_name("beat_activation.npz")
#: the weights for sample rates below 32 kHz (the live engine's usual 22.05 kHz), where
#: the front end's mel bands end at sr / 2 and its window is 1024 samples, so the same
#: band index is another frequency than at 44.1 / 48 kHz
DEFAULT_PATH_LOW_SR = Path(__file__).with_name("beat_activation_22k.npz")


def default_path(sample_rate: int) -> Path:
    """The shipped weights trained for ``sample_rate``'s front-end layout."""
    return DEFAULT_PATH_LOW_SR if int(sample_rate) < 32000 else DEFAULT_PATH


def features(diff48: np.ndarray, level: np.ndarray, ctx: int) -> np.ndarray:
    """Model inputs of a whole file at once: (T, 48) flux and (T,) levels -> (T, 16 ctx).

    Row t holds frames t, t-1, ..., t-ctx+1 (zeros before the first frame), exactly what
    :class:`LearnedActivation` sees when fed frame by frame.
    """
    d = np.asarray(diff48, np.float64)
    if d.ndim != 2 or d.shape[1] != N_BANDS * GROUP:
        raise ParameterError(f"features: need (T, {N_BANDS * GROUP}) flux, got {d.shape}")
    x = d.reshape(d.shape[0], N_BANDS, GROUP).mean(axis=2)
    x = np.log1p(x / np.maximum(np.asarray(level, np.float64), 1e-6)[:, None])
    cols = [x] + [np.vstack([np.zeros((k, N_BANDS)), x[:-k]]) for k in range(1, ctx)]
    return np.hstack(cols)


class LearnedActivation:
    """Per-frame beat activation from the front end's 48-band flux (preallocated, causal)."""

    def __init__(self, weights: dict) -> None:
        try:
            ver = int(np.asarray(weights["schema_version"]))
            self.W1 = np.ascontiguousarray(weights["W1"], np.float64)
            self.b1 = np.ascontiguousarray(weights["b1"], np.float64).reshape(-1)
            self.W2 = np.ascontiguousarray(weights["W2"], np.float64).reshape(-1)
            self.b2 = float(np.asarray(weights["b2"]).reshape(-1)[0])
            self.ctx = int(np.asarray(weights["ctx"]))
            self.calib_k = float(np.asarray(weights["calib_k"]))
            self.calib_b = float(np.asarray(weights["calib_b"]))
        except KeyError as e:
            raise ParameterError(f"LearnedActivation: weights lack {e.args[0]!r}") from None
        if ver != SCHEMA_VERSION:
            raise ParameterError(
                f"LearnedActivation: schema_version {ver}, this code reads {SCHEMA_VERSION}"
            )
        if (
            self.ctx < 1
            or self.W1.shape != (N_BANDS * self.ctx, self.b1.size)
            or self.W2.size != self.b1.size
        ):
            raise ParameterError(
                f"LearnedActivation: W1 {self.W1.shape}, b1 {self.b1.shape}, W2 "
                f"{self.W2.shape} do not fit ctx={self.ctx} x {N_BANDS} bands"
            )
        # context ring, stored twice so the newest-first window is one contiguous view:
        # frame t is written at slot p and p + ctx, the window is slots p .. p + ctx - 1
        self._ring = np.zeros(2 * self.ctx * N_BANDS)
        self._pos = 0
        self._h = np.zeros(self.b1.size)

    @classmethod
    def load(cls, path: str | Path = DEFAULT_PATH) -> LearnedActivation:
        """Read a weights file (``.npz``, no pickles)."""
        try:
            with np.load(path, allow_pickle=False) as z:
                w = {k: z[k] for k in z.files}
        except (OSError, ValueError) as e:
            raise ParameterError(f"LearnedActivation: cannot read {path}: {e}") from None
        return cls(w)

    def weights(self) -> dict:
        """The arrays :meth:`load` reads (for ``np.savez``)."""
        return {
            "schema_version": np.int64(SCHEMA_VERSION),
            "W1": self.W1,
            "b1": self.b1,
            "W2": self.W2,
            "b2": np.float64(self.b2),
            "ctx": np.int64(self.ctx),
            "calib_k": np.float64(self.calib_k),
            "calib_b": np.float64(self.calib_b),
        }

    def reset(self) -> None:
        self._ring[:] = 0.0
        self._pos = 0

    def __call__(self, diff48: np.ndarray, level: float) -> float:
        """Feed one frame's rectified 48-band flux (float32) and the peak level; return the
        activation (compiled: :func:`~learn2dance.realtime.beats.kernels.mlp_activation`)."""
        c = self.ctx
        p = self._pos - 1 if self._pos > 0 else c - 1  # the window moves back one slot
        self._pos = p
        return mlp_activation(
            diff48, level, self._ring, p, c, GROUP, self.W1, self.b1, self.W2, self.b2,
            self.calib_k, self.calib_b, self._h,
        )  # fmt: skip

    def logits(self, X: np.ndarray) -> np.ndarray:
        """Uncalibrated output logits for a (T, 16 ctx) feature matrix."""
        return np.tanh(X @ self.W1 + self.b1) @ self.W2 + self.b2

    def batch(self, X: np.ndarray) -> np.ndarray:
        """Calibrated activations for a (T, 16 ctx) feature matrix (as ``__call__``)."""
        z = self.calib_k * self.logits(X) + self.calib_b
        return np.clip(1.0 / (1.0 + np.exp(-np.clip(z, -50, 50))), 0.01, 0.99)
