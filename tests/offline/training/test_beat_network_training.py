"""The beat-network training script end to end on a tiny set: builds synthetic items,
trains one chunk, resumes from its checkpoint, and the exported ``.npz`` run by numpy
gives what torch gives."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from learn2dance.offline.beatdata import build  # noqa: E402
from learn2dance.offline.training import beat_network  # noqa: E402
from learn2dance.realtime.beats.network import BeatNetwork  # noqa: E402


def test_build_train_resume_export(tmp_path):
    data, work = tmp_path / "set", tmp_path / "work"
    data.mkdir()
    assert build.build_synth(data, 3, 8.0) == 3
    man = json.loads(build.write_manifest(data).read_text())
    # the first synthetic item doubles as the dev set
    for it in man["items"][:1]:
        it["part"] = "dev"
        (data / f"{it['name']}.json").write_text(json.dumps(it))
    build.write_manifest(data)
    out = tmp_path / "net.npz"
    args = ["--data", str(data), "--work", str(work), "--out", str(out)]
    args += ["--epochs", "1", "--hidden", "8", "--seq", "100", "--batch", "2"]
    assert beat_network.main(args) == 0
    assert beat_network.main(args) == 0  # resumes: epoch 2
    ck = np.load(work / "checkpoint.npz")
    assert json.loads(str(ck["extra_json"]))["epoch"] == 2
    net = BeatNetwork.load(out)
    assert net.meta["train_items"] and net.meta["dev_items"]
    # numpy == torch on the same (normalised) features
    model = beat_network.make_model(8, 2)
    sd = {}
    for i in range(2):
        for a, b in (("w_ih", "weight_ih"), ("w_hh", "weight_hh"), ("b_ih", "bias_ih")):
            sd[f"gru.{b}_l{i}"] = torch.from_numpy(np.load(out)[f"l{i}_{a}"])
        sd[f"gru.bias_hh_l{i}"] = torch.from_numpy(np.load(out)[f"l{i}_b_hh"])
    sd["out.weight"] = torch.from_numpy(np.load(out)["out_w"])
    sd["out.bias"] = torch.from_numpy(np.load(out)["out_b"])
    model.load_state_dict(sd)
    F = np.random.default_rng(0).random((60, 80)).astype(np.float32) * 3
    with torch.no_grad():
        x = torch.from_numpy(((F - net.mean) * net.inv_std)[None])
        ref = torch.softmax(model(x), dim=-1)[0].numpy()
    assert np.allclose(net.run(F), ref, atol=1e-5)


def test_targets_mark_beats_downbeats_and_unlabelled(tmp_path):
    (tmp_path / "a.beats").write_text("1.0 1\n1.5 2\n2.0 0\n# unlabelled 2.5 3.0\n3.0 1\n")
    Y = beat_network.targets({"beats": "a.beats"}, tmp_path, 250, 50.0, 0.0232)
    f = beat_network.frame_of(np.array([1.0, 1.5, 2.0]), 50.0, 0.0232)
    assert Y[f[0], 2] == 1.0 and Y[f[1], 1] == 1.0 and Y[f[2], 3] == 1.0
    assert Y[f[0] + 1, 2] == 0.5 and Y[f[0] + 1, 0] == 0.5
    gap = beat_network.frame_of(np.array([2.7]), 50.0, 0.0232)[0]
    assert Y[gap].sum() == 0.0  # not scored
    assert Y[10].sum() == 0.0  # before the first beat (minus 0.5 s): not scored
