"""Train the beat / downbeat network of the live tracker (``realtime.beats.network``).

Material: the ``train`` items of a set built by ``python -m
learn2dance.offline.beatdata.build`` (music21 renders, ballroom training pieces, synthetic
tracks); the ``dev`` items pick the epoch (lowest dev loss). Features are the live front
end's (``realtime.beats.logfb.file_features`` at 22.05 kHz), cached per item in
``WORK/features``. Targets per frame: downbeat / beat / none on the frame whose time is
nearest the annotation, half weight on its two neighbours; a beat of unknown bar position
(ballroom) is scored as "beat or downbeat"; unlabelled stretches are not scored.

Model: ``n_layers`` unidirectional GRU layers of ``hidden`` units and a linear layer to 3
classes, PyTorch on CPU, one thread, Adam; every random choice from ``--seed``. Training
runs in chunks: each call trains ``--epochs`` more epochs from the checkpoint in ``WORK``
(``checkpoint.npz``: weights, optimiser state, epoch, best dev loss; no pickles) and
writes the best weights so far to ``--out`` as the ``.npz`` that
``realtime.beats.network.BeatNetwork`` reads.

Usage::

    python -m learn2dance.offline.training.beat_network --data SET --work WORK \
        --epochs 5 --out realtime/beats/beat_network.npz
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from learn2dance.realtime.beats.logfb import N_FEATURES, file_features
from learn2dance.realtime.beats.network import SCHEMA_VERSION

SR = 22050
REPO = Path(__file__).resolve().parents[2]
DATA = Path(os.environ.get("L2D_SHARED_DATA", REPO.parent / "shared" / "data"))
UNKNOWN_POS = 3  # target column: "beat or downbeat"


def frame_of(times: np.ndarray, fps: float, latency_s: float) -> np.ndarray:
    """Frame index nearest each time (inverse of ``LogFilterbankFrontend.frame_time``)."""
    return np.rint((np.asarray(times) + latency_s) * fps - 1.0).astype(int)


def read_beats(path: Path) -> tuple[np.ndarray, np.ndarray, list[tuple[float, float]]]:
    """Beat times, positions (0 = unknown) and unlabelled stretches of a ``.beats`` file."""
    times, pos, gaps = [], [], []
    for ln in path.read_text().splitlines():
        if ln.startswith("# unlabelled"):
            a, b = ln.split()[2:4]
            gaps.append((float(a), float(b)))
        elif ln.strip() and not ln.startswith("#"):
            t, p = ln.split()[:2]
            times.append(float(t))
            pos.append(int(p))
    return np.array(times), np.array(pos, int), gaps


def targets(item: dict, folder: Path, T: int, fps: float, latency_s: float) -> np.ndarray:
    """(T, 4) soft targets: none, beat, downbeat, beat-of-unknown-position; a row of zeros
    is not scored."""
    times, pos, gaps = read_beats(folder / item["beats"])
    Y = np.zeros((T, 4), np.float32)
    if times.size == 0:
        return Y
    first = max(0, frame_of(times[:1], fps, latency_s)[0] - int(0.5 * fps))
    last = min(T, frame_of(times[-1:], fps, latency_s)[0] + int(0.5 * fps) + 1)
    Y[first:last, 0] = 1.0
    f = frame_of(times, fps, latency_s)
    col = np.where(pos == 1, 2, np.where(pos == 0, UNKNOWN_POS, 1))
    for d, w in ((-1, 0.5), (1, 0.5), (0, 1.0)):
        i = f + d
        ok = (i >= first) & (i < last)
        Y[i[ok]] = 0.0
        Y[i[ok], 0] = 1.0 - w
        Y[i[ok], col[ok]] = w
    for a, b in gaps:
        ia, ib = frame_of(np.array([a, b]), fps, latency_s)
        Y[max(ia, 0) : max(ib, 0)] = 0.0
    return Y


def item_audio(item: dict, folder: Path) -> np.ndarray:
    from learn2dance.realtime.audio.files import load_audio

    p = DATA / item["shared_audio"] if "shared_audio" in item else folder / item["audio"]
    y, _ = load_audio(p, sr=SR, mono=True)
    return y


def load_features(folder: Path, work: Path, part: str) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, features (T, 80), targets (T, 4)) of every item of ``part``, cached."""
    from learn2dance.realtime.beats.logfb import LogFilterbankFrontend

    man = json.loads((folder / "manifest.json").read_text())
    cache = work / "features"
    cache.mkdir(parents=True, exist_ok=True)
    lat = LogFilterbankFrontend(SR).latency_s
    out = []
    for it in man["items"]:
        if it["part"] != part:
            continue
        c = cache / f"{it['name']}.npz"
        if c.is_file():
            with np.load(c) as z:
                F = z["F"]
        else:
            F, _, _ = file_features(item_audio(it, folder), SR)
            np.savez_compressed(c, F=F)
        fps = SR / round(SR / 50.0)
        out.append((it["name"], F, targets(it, folder, F.shape[0], fps, lat)))
    return out


# ----------------------------------------------------------------------------- torch
def make_model(hidden: int, n_layers: int):
    import torch

    class Net(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.gru = torch.nn.GRU(N_FEATURES, hidden, n_layers, batch_first=True)
            self.out = torch.nn.Linear(hidden, 3)

        def forward(self, x):
            h, _ = self.gru(x)
            return self.out(h)

    return Net()


def loss_fn(logits, Y):
    """Soft cross-entropy over (none, beat, downbeat) plus "beat or downbeat" targets."""
    import torch

    lp = torch.log_softmax(logits, dim=-1)
    either = torch.logsumexp(lp[..., 1:], dim=-1)
    ll = (Y[..., :3] * lp).sum(-1) + Y[..., 3] * either
    w = Y.sum(-1)
    return -(ll.sum() / w.sum().clamp(min=1.0))


def batches(data, seq: int, batch: int, rng: np.random.Generator, weights=None):
    """Random crops of ``seq`` frames, ``batch`` per step, about one pass over the frames;
    an item is drawn in proportion to its length times its weight (``weights``, default
    1 each)."""
    lens = np.array([F.shape[0] for _, F, _ in data])
    n_steps = max(1, int(lens.sum() // (seq * batch)))
    p = lens * (np.ones(len(data)) if weights is None else np.asarray(weights, float))
    p = p / p.sum()
    for _ in range(n_steps):
        X = np.zeros((batch, seq, N_FEATURES), np.float32)
        Y = np.zeros((batch, seq, 4), np.float32)
        for b, i in enumerate(rng.choice(len(data), size=batch, p=p)):
            _, F, T = data[i]
            s = int(rng.integers(0, max(1, F.shape[0] - seq)))
            k = min(seq, F.shape[0] - s)
            X[b, :k], Y[b, :k] = F[s : s + k], T[s : s + k]
        yield X, Y


def _norm(data) -> tuple[np.ndarray, np.ndarray]:
    allF = np.concatenate([F for _, F, _ in data])
    return allF.mean(axis=0), allF.std(axis=0) + 1e-3


def _state_to_npz(model, opt, extra: dict) -> dict:
    out = {f"model.{k}": v.detach().numpy() for k, v in model.state_dict().items()}
    sd = opt.state_dict()
    for idx, st in sd["state"].items():
        for k, v in st.items():
            out[f"opt.{idx}.{k}"] = np.asarray(v.detach().numpy() if hasattr(v, "numpy") else v)
    out["extra_json"] = np.array(json.dumps(extra))
    return out


def _npz_to_state(z, model, opt) -> dict:
    import torch

    model.load_state_dict({k[6:]: torch.from_numpy(z[k]) for k in z.files if k[:6] == "model."})
    sd = opt.state_dict()
    for k in z.files:
        if k.startswith("opt."):
            _, idx, name = k.split(".", 2)
            sd["state"].setdefault(int(idx), {})[name] = torch.from_numpy(np.array(z[k]))
    opt.load_state_dict(sd)
    return json.loads(str(z["extra_json"]))


def export(model, mean, std, meta: dict) -> dict:
    """The ``BeatNetwork`` weights of a torch model."""
    sd = {k: v.detach().numpy().astype(np.float32) for k, v in model.state_dict().items()}
    n_layers = model.gru.num_layers
    w = {
        "schema_version": np.int64(SCHEMA_VERSION),
        "n_layers": np.int64(n_layers),
        "mean": mean.astype(np.float32),
        "std": std.astype(np.float32),
        "out_w": sd["out.weight"],
        "out_b": sd["out.bias"],
        "meta_json": np.array(json.dumps(meta)),
    }
    for i in range(n_layers):
        for a in ("w_ih", "w_hh", "b_ih", "b_hh"):
            w[f"l{i}_{a}"] = sd[f"gru.{a.replace('w_', 'weight_').replace('b_', 'bias_')}_l{i}"]
    return w


def dev_loss(model, dev, mean, std) -> float:
    import torch

    tot, n = 0.0, 0.0
    with torch.no_grad():
        for _, F, Y in dev:
            x = torch.from_numpy(((F - mean) / std)[None].astype(np.float32))
            y = torch.from_numpy(Y[None])
            w = float(Y.sum())
            tot += float(loss_fn(model(x), y)) * w
            n += w
    return tot / max(n, 1.0)


def train(args) -> dict:
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(args.seed)
    rng = np.random.default_rng(args.seed)
    tr = load_features(args.data, args.work, "train")
    dev = load_features(args.data, args.work, "dev")
    mean, std = _norm(tr)
    trn = [(n, (F - mean) / std, Y) for n, F, Y in tr]
    item_w = [args.ballroom_weight if n.startswith("bal_") else 1.0 for n, _, _ in tr]
    model = make_model(args.hidden, args.layers)
    opt = torch.optim.Adam(model.parameters(), lr=args.lr)
    ck = args.work / "checkpoint.npz"
    state = {"epoch": 0, "best": float("inf"), "history": []}
    if ck.is_file():
        with np.load(ck) as z:
            state = _npz_to_state(z, model, opt)
        rng = np.random.default_rng([args.seed, state["epoch"]])
    meta = {
        "train_items": [n for n, _, _ in tr],
        "dev_items": [n for n, _, _ in dev],
        "hidden": args.hidden,
        "layers": args.layers,
        "seed": args.seed,
        "train_frames": int(sum(F.shape[0] for _, F, _ in tr)),
        "ballroom_weight": args.ballroom_weight,
    }
    start = time.time()
    for _ in range(args.epochs):
        if args.max_minutes and time.time() - start > 60.0 * args.max_minutes:
            print(f"stopping: --max-minutes {args.max_minutes} reached", flush=True)
            break
        t0 = time.time()
        lr = args.lr * (0.5 ** (state["epoch"] // args.halve_every))
        for g in opt.param_groups:
            g["lr"] = lr
        model.train()
        tl = []
        for X, Y in batches(trn, args.seq, args.batch, rng, item_w):
            opt.zero_grad()
            loss = loss_fn(model(torch.from_numpy(X)), torch.from_numpy(Y))
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            tl.append(float(loss.detach()))
        model.eval()
        dl = dev_loss(model, dev, mean, std)
        state["epoch"] += 1
        state["history"].append({"epoch": state["epoch"], "train": float(np.mean(tl)), "dev": dl})
        print(
            f"epoch {state['epoch']}: train {np.mean(tl):.4f} dev {dl:.4f} lr {lr:.1e} "
            f"({time.time() - t0:.0f} s)",
            flush=True,
        )
        if dl < state["best"]:
            state["best"] = dl
            meta |= {"epoch": state["epoch"], "dev_loss": dl}
            np.savez(args.out, **export(model, mean, std, meta))
        np.savez(ck, **_state_to_npz(model, opt, state))
    return state


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--data", type=Path, required=True, help="the set builder's folder")
    ap.add_argument("--work", type=Path, required=True, help="feature cache and checkpoint")
    ap.add_argument("--out", type=Path, required=True, help="weights .npz (best dev loss)")
    ap.add_argument("--epochs", type=int, default=5, help="epochs in this call")
    ap.add_argument("--hidden", type=int, default=48)
    ap.add_argument("--layers", type=int, default=2)
    ap.add_argument("--seq", type=int, default=400, help="frames per training crop (8 s)")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--halve-every", type=int, default=10, help="epochs per halving of lr")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--ballroom-weight",
        type=float,
        default=1.0,
        help="draw the ballroom items this many times as often (per frame) as the others",
    )
    ap.add_argument(
        "--max-minutes", type=float, default=0.0, help="start no epoch after this (0 = no limit)"
    )
    args = ap.parse_args(argv)
    args.work.mkdir(parents=True, exist_ok=True)
    st = train(args)
    print(f"epoch {st['epoch']}, best dev loss {st['best']:.4f}; weights {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
