"""The beat / downbeat network, run without torch: input normalisation, a stack of
unidirectional GRU layers (PyTorch's ``nn.GRU`` equations, gate order r, z, n) and a
linear layer with a softmax over (none, beat, downbeat).

Causal by construction: the state after frame t depends on frames 0..t only.
:meth:`BeatNetwork.step` runs one frame with the state kept (the live path, no allocation;
compiled, :mod:`~learn2dance.realtime.beats.kernels`), :meth:`BeatNetwork.run` a whole
sequence from the reset state; both give the same numbers.

Weights file (``.npz``, no pickles): ``schema_version``, ``n_layers``, ``mean`` / ``std``
(80,), per layer ``l{i}_w_ih`` (3H, in), ``l{i}_w_hh`` (3H, H), ``l{i}_b_ih``,
``l{i}_b_hh`` (3H,), ``out_w`` (3, H), ``out_b`` (3,), and a ``meta_json`` string (what
trained it). ``learn2dance.offline.training.beat_network`` writes it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from learn2dance.realtime.beats.kernels import network_step
from learn2dance.realtime.errors import ParameterError

SCHEMA_VERSION = 1
DEFAULT_PATH = Path(__file__).with_name("beat_network.npz")
CLASSES = ("none", "beat", "downbeat")


class BeatNetwork:
    """Per-frame (none, beat, downbeat) probabilities from the 80 front-end features."""

    def __init__(self, weights: dict) -> None:
        try:
            ver = int(np.asarray(weights["schema_version"]))
            n_layers = int(np.asarray(weights["n_layers"]))
            self.mean = np.ascontiguousarray(weights["mean"], np.float32).reshape(-1)
            std = np.ascontiguousarray(weights["std"], np.float32).reshape(-1)
            self.inv_std = 1.0 / np.maximum(std, 1e-6)
            self.layers = []
            for i in range(n_layers):
                w_ih = np.ascontiguousarray(weights[f"l{i}_w_ih"], np.float32)
                w_hh = np.ascontiguousarray(weights[f"l{i}_w_hh"], np.float32)
                b_ih = np.ascontiguousarray(weights[f"l{i}_b_ih"], np.float32).reshape(-1)
                b_hh = np.ascontiguousarray(weights[f"l{i}_b_hh"], np.float32).reshape(-1)
                self.layers.append((w_ih, w_hh, b_ih, b_hh))
            self.out_w = np.ascontiguousarray(weights["out_w"], np.float32)
            self.out_b = np.ascontiguousarray(weights["out_b"], np.float32).reshape(-1)
            meta = weights.get("meta_json", "{}")
            self.meta = json.loads(str(np.asarray(meta)))
        except KeyError as e:
            raise ParameterError(f"BeatNetwork: weights lack {e.args[0]!r}") from None
        if ver != SCHEMA_VERSION:
            raise ParameterError(
                f"BeatNetwork: schema_version {ver}, this code reads {SCHEMA_VERSION}"
            )
        self._check_shapes()
        self.hidden = [w_hh.shape[1] for _, w_hh, _, _ in self.layers]
        self._pack()
        self.probs = np.zeros(3, np.float64)
        #: ``kernels.network_step``'s arguments after the features (arrays updated in place)
        self.step_args = (self.mean, self.inv_std, self._weights, self._layout, self._state)
        self.step_args += (self._scratch, self.out_w, self.out_b, self.probs)

    def _pack(self) -> None:
        """The compiled step's arguments (``kernels.network_step``): every layer's weights
        and biases in one float32 vector, their offsets per layer, the states in one
        vector (``_h`` holds views of it) and scratch for the input and the gates."""
        parts, layout, off, h_off = [], [], 0, 0
        n_in = self.mean.size
        for w_ih, w_hh, b_ih, b_hh in self.layers:
            H = w_hh.shape[1]
            row = [n_in, H]
            for a in (w_ih, w_hh, b_ih, b_hh):
                row.append(off)
                parts.append(a.ravel())
                off += a.size
            layout.append([*row, h_off])
            h_off += H
            n_in = H
        self._weights = np.concatenate(parts).astype(np.float32)
        self._layout = np.asarray(layout, np.int64)
        self._state = np.zeros(h_off, np.float32)
        self._h = [self._state[r[6] : r[6] + r[1]] for r in layout]
        self._scratch = np.zeros(self.mean.size + 6 * max(self.hidden) + 3, np.float32)

    def _check_shapes(self) -> None:
        n_in = self.mean.size
        if self.inv_std.size != n_in or not self.layers:
            raise ParameterError("BeatNetwork: mean / std sizes differ or no GRU layer")
        for i, (w_ih, w_hh, b_ih, b_hh) in enumerate(self.layers):
            h = w_hh.shape[1]
            if w_ih.shape != (3 * h, n_in) or w_hh.shape != (3 * h, h) or b_ih.size != 3 * h:
                raise ParameterError(
                    f"BeatNetwork: layer {i} shapes w_ih {w_ih.shape}, w_hh {w_hh.shape} "
                    f"do not fit input {n_in}, hidden {h}"
                )
            if b_hh.size != 3 * h:
                raise ParameterError(f"BeatNetwork: layer {i} b_hh has {b_hh.size} entries")
            n_in = h
        if self.out_w.shape != (3, n_in) or self.out_b.size != 3:
            raise ParameterError(f"BeatNetwork: out_w {self.out_w.shape} does not fit {n_in}")

    @classmethod
    def load(cls, path: str | Path = DEFAULT_PATH) -> BeatNetwork:
        try:
            with np.load(path, allow_pickle=False) as z:
                w = {k: z[k] for k in z.files}
        except (OSError, ValueError) as e:
            raise ParameterError(f"BeatNetwork: cannot read {path}: {e}") from None
        return cls(w)

    def reset(self) -> None:
        for h in self._h:
            h[:] = 0.0

    def step(self, features: np.ndarray) -> np.ndarray:
        """One frame (80,) float32 -> probabilities (3,) (none, beat, downbeat); keeps the
        state."""
        network_step(features, *self.step_args)
        return self.probs

    def run(self, features: np.ndarray) -> np.ndarray:
        """Probabilities (T, 3) of a whole sequence (T, 80) from the reset state: the same
        arithmetic as :meth:`step` frame by frame (so bit-identical to the live path);
        the state is left reset."""
        self.reset()
        out = np.zeros((features.shape[0], 3))
        f = np.ascontiguousarray(features, np.float32)
        for t in range(f.shape[0]):
            out[t] = self.step(f[t])
        self.reset()
        return out


_NET_CACHE: dict[str, dict] = {}


def load_network(path: str | Path | None = None) -> BeatNetwork:
    """The shipped network (or the weights at ``path``), each file read once per process
    (every tracker gets its own state)."""
    p = str(DEFAULT_PATH if path is None else path)
    if p not in _NET_CACHE:
        try:
            with np.load(p, allow_pickle=False) as z:
                _NET_CACHE[p] = {k: z[k] for k in z.files}
        except (OSError, ValueError) as e:
            raise ParameterError(f"BeatNetwork: cannot read {p}: {e}") from None
    return BeatNetwork(_NET_CACHE[p])
