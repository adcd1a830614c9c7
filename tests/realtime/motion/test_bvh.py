"""BVH reading/writing: exact round trip, End Sites, channel orders, gz, FK on CMU salsa,
and agreement with the independent PyPI parser ``bvh``."""

from __future__ import annotations

import numpy as np
import pytest

from learn2dance.realtime.errors import CorpusError
from learn2dance.realtime.motion.bvh import read_bvh, standard_channels, write_bvh
from learn2dance.realtime.motion.kinematics import Skeleton, forward_kinematics
from tests.support.motion import SMALL_BVH as SMALL


def _skel() -> Skeleton:
    return Skeleton(
        ["root", "a", "b", "c"],
        [-1, 0, 1, 0],
        np.array([[0, 90.0, 0], [0, 10, 0], [0, 20, 0], [5, -5, 0]]),
        ["ZXY", "ZXY", "XYZ", "YXZ"],
        end_sites={2: np.array([0, 5.0, 0]), 3: np.array([0, -30.0, 0])},
    )


def test_parse_small_file(tmp_path):
    p = tmp_path / "s.bvh"
    p.write_text(SMALL)
    m = read_bvh(p)
    assert m.skeleton.names == ["Hips", "Spine", "Leg"]
    assert m.skeleton.parents == [-1, 0, 0]
    assert m.skeleton.orders == ["ZYX", "ZXY", "XYZ"]
    assert m.n_frames == 3 and m.frame_time == 0.0333333
    np.testing.assert_array_equal(m.skeleton.end_sites[1], [0, 20, 0])
    np.testing.assert_array_equal(m.root_pos[0], [1.5, 0.25, -3])
    np.testing.assert_array_equal(m.angles[0, 0], [10, 20, 30])  # Z, Y, X in order ZYX
    np.testing.assert_array_equal(m.angles[1, 1], [90, 0, 0])
    np.testing.assert_array_equal(m.angles[2, 2], [0, 0, 90])
    # FK: frame 0, root rotation applies; spine tip above the root
    pos = m.positions()
    np.testing.assert_allclose(pos[0, 0], [1.5, 90.25, -3])


def test_round_trip_exact_and_gz(tmp_path, rng):
    sk = _skel()
    ang = rng.uniform(-180, 180, size=(7, 4, 3))
    ang[0, 0, 0] = -0.0
    ang[1, 1, 1] = 1e-17
    root = rng.normal(size=(7, 3)) * 100
    for name in ("x.bvh", "x.bvh.gz"):
        write_bvh(tmp_path / name, sk, root, ang, 29.97)
        m = read_bvh(tmp_path / name, units="cm")
        np.testing.assert_array_equal(m.angles, ang)
        np.testing.assert_array_equal(m.root_pos, root)
        np.testing.assert_array_equal(m.skeleton.offsets, sk.offsets)
        assert m.skeleton.orders == sk.orders and m.skeleton.names == sk.names
        assert m.fps == pytest.approx(29.97, rel=1e-12)
        assert set(m.skeleton.end_sites) == {2, 3}
        # the raw writer is exact too
        m.save(tmp_path / ("y" + name))
        m2 = read_bvh(tmp_path / ("y" + name))
        np.testing.assert_array_equal(m2.data, m.data)
        assert m2.frame_time == m.frame_time


def test_independent_parser_agrees(tmp_path, rng):
    bvh = pytest.importorskip("bvh")
    sk = _skel()
    ang = rng.uniform(-90, 90, size=(5, 4, 3))
    root = rng.normal(size=(5, 3))
    p = write_bvh(tmp_path / "x.bvh", sk, root, ang, 30.0)
    other = bvh.Bvh(p.read_text())
    assert other.nframes == 5
    assert other.frame_time == pytest.approx(1 / 30)
    assert other.get_joints_names() == sk.names
    lay = standard_channels(sk)
    for j, name in enumerate(sk.names):
        assert other.joint_channels(name) == lay[j]
        np.testing.assert_allclose(other.joint_offset(name), sk.offsets[j])
    for f in range(5):
        vals = other.frame_joint_channels(f, "a", ["Zrotation", "Xrotation", "Yrotation"])
        np.testing.assert_array_equal(vals, ang[f, 1])
        vals = other.frame_joint_channels(f, "root", ["Xposition", "Yposition", "Zposition"])
        np.testing.assert_array_equal(vals, root[f])


def test_malformed_files_name_the_problem(tmp_path):
    p = tmp_path / "bad.bvh"
    p.write_text(SMALL.replace("Frames: 3", "Frames: 4"))
    with pytest.raises(CorpusError, match="Frames"):
        read_bvh(p)
    p.write_text(SMALL.replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation"))
    with pytest.raises(CorpusError, match="Spine.CHANNELS"):
        read_bvh(p)
    p.write_text(SMALL.replace("MOTION", ""))
    with pytest.raises(CorpusError, match="MOTION"):
        read_bvh(p)
    with pytest.raises(CorpusError, match="not found"):
        read_bvh(tmp_path / "missing.bvh")


@pytest.mark.shared_data
@pytest.mark.slow
def test_cmu_salsa_round_trip_all_files(shared_data, tmp_path):
    bvh = pytest.importorskip("bvh")
    files = sorted((shared_data / "cmu_salsa").glob("*.bvh.gz"))
    if not files:
        pytest.skip("no CMU salsa BVH files in shared data")
    for i, f in enumerate(files):
        m = read_bvh(f, units="m")
        out = write_bvh(
            tmp_path / "rt.bvh",
            m.skeleton,
            m.root_pos,
            m.angles,
            m.fps,
            channels=m.channels,
            frame_time=m.frame_time,
        )
        m2 = read_bvh(out)
        np.testing.assert_array_equal(m2.data, m.data, err_msg=f.name)
        np.testing.assert_array_equal(m2.skeleton.offsets, m.skeleton.offsets)
        assert m2.frame_time == m.frame_time and m2.channels == m.channels
        assert {k: list(v) for k, v in m2.skeleton.end_sites.items()} == {
            k: list(v) for k, v in m.skeleton.end_sites.items()
        }
        if i == 0:  # the independent parser reads the same frames from our file
            other = bvh.Bvh(out.read_text())
            np.testing.assert_array_equal(np.array(other.frames, float), m.data)


@pytest.mark.shared_data
def test_cmu_salsa_fk_looks_human(shared_data):
    files = sorted((shared_data / "cmu_salsa").glob("*.bvh.gz"))
    if not files:
        pytest.skip("no CMU salsa BVH files in shared data")
    for f in files[::7]:
        m = read_bvh(f, units="m")
        assert m.skeleton.n_joints == 43 and m.fps == pytest.approx(120, rel=1e-3)
        assert m.channels[0][:3] == ["Xposition", "Yposition", "Zposition"]
        pos, _ = forward_kinematics(m.skeleton, m.root_pos, m.angles)
        n = m.skeleton.names
        hip, head = pos[:, n.index("hip")], pos[:, n.index("head")]
        feet = pos[:, [n.index("lFoot"), n.index("rFoot")]]
        # CMU here: y up, metres. Head above the hips in (almost) every frame
        assert np.mean(head[:, 1] > hip[:, 1] + 0.2) > 0.98, f.name
        # the lower foot is near the floor (the take's lowest foot height) most of the time
        low = feet[:, :, 1].min(axis=1)
        floor = np.percentile(low, 1)
        height = np.median(head[:, 1]) - floor
        assert 0.9 < height < 2.2, f.name  # a human, in metres
        assert np.mean(low - floor < 0.1 * height) > 0.9, f.name
        # feet below hips, below head
        assert np.median(hip[:, 1] - low) > 0.3 * height


# ------------------------------------------------------------------ issue 23: hostile BVH
def deep_bvh(depth: int) -> str:
    """A chain of ``depth`` joints, each inside the last."""
    head = "HIERARCHY\nROOT J0\n{\n OFFSET 0 0 0\n CHANNELS 3 Zrotation Xrotation Yrotation\n"
    body = "".join(f"JOINT J{i}\n{{\n OFFSET 0 1 0\n CHANNELS 0\n" for i in range(1, depth))
    return head + body + "}\n" * depth + "MOTION\nFrames: 1\nFrame Time: 0.033\n0 0 0\n"


def test_deep_hierarchy_refused_quickly(tmp_path):
    """A 20,000-deep hierarchy gave `l2d render` a RecursionError traceback."""
    from learn2dance.realtime.motion.bvh import MAX_DEPTH

    p = tmp_path / "deep.bvh"
    p.write_text(deep_bvh(20_000))
    with pytest.raises(CorpusError, match=f"nested deeper than {MAX_DEPTH}"):
        read_bvh(p)
    p.write_text(deep_bvh(MAX_DEPTH))  # the bound itself reads
    assert read_bvh(p).skeleton.n_joints == MAX_DEPTH


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_channels_refused(tmp_path, bad):
    """A BVH with NaN channels rendered with exit 0 and no avatar."""
    p = tmp_path / "nan.bvh"
    p.write_text(SMALL.replace("0 0 0 45 0 0\n", f"0 0 0 45 0 {bad}\n", 1))
    with pytest.raises(CorpusError, match="frame 0, channel 11"):
        read_bvh(p)


@pytest.mark.parametrize("ft", ["1e-9", "0", "-0.01", "inf", "nan", "2.0"])
def test_frame_time_bounded(tmp_path, ft):
    """`Frame Time: 1e-9` made a 1,000,000 fps video."""
    p = tmp_path / "ft.bvh"
    p.write_text(SMALL.replace("Frame Time: 0.0333333", f"Frame Time: {ft}"))
    with pytest.raises(CorpusError, match="Frame Time"):
        read_bvh(p)


def test_gzip_bomb_bounded(tmp_path, monkeypatch):
    """A 306 KB .bvh.gz took 3.45 GB before failing: the text read is bounded."""
    import gzip

    import learn2dance.realtime.motion.bvh as bvh_mod

    assert bvh_mod.MAX_BVH_BYTES <= 256 * 2**20
    monkeypatch.setattr(bvh_mod, "MAX_BVH_BYTES", 2**20)
    p = tmp_path / "bomb.bvh.gz"
    with gzip.open(p, "wb") as f:
        f.write(SMALL.encode() + b"0 " * (4 * 2**20))
    assert p.stat().st_size < 50_000
    with pytest.raises(CorpusError, match="decompresses to more than 1 MB"):
        read_bvh(p)
    (tmp_path / "broken.bvh.gz").write_bytes(gzip.compress(SMALL.encode())[:40])
    with pytest.raises(CorpusError, match="cannot read BVH"):
        read_bvh(tmp_path / "broken.bvh.gz")


def test_render_and_corpus_bvh_refuse_hostile_files(tmp_path, capsys):
    """`l2d render` on the deep hierarchy and `l2d corpus bvh` on a 0-frame BVH: exit 1,
    one line naming the file, no traceback."""
    from learn2dance.realtime.cli.main import main

    deep = tmp_path / "deep.bvh"
    deep.write_text(deep_bvh(20_000))
    assert main(["render", str(deep), "-o", str(tmp_path / "x.mp4")]) == 1
    zero = tmp_path / "zero.bvh"
    zero.write_text(SMALL.split("Frames:")[0] + "Frames: 0\nFrame Time: 0.0333333\n")
    assert read_bvh(zero).n_frames == 0  # a skeleton-only file reads ...
    import soundfile as sf

    sf.write(tmp_path / "a.wav", np.zeros(22050 * 4, np.float32), 22050)
    (tmp_path / "labels.txt").write_text("0.5 A\n1.5 B\n2.5\n")
    rc = main(
        [
            "corpus",
            "bvh",
            str(zero),
            str(tmp_path / "a.wav"),
            str(tmp_path / "labels.txt"),
            str(tmp_path / "corpus"),
        ]
    )
    err = capsys.readouterr().err
    assert rc == 1 and "zero.bvh" in err and "no frames" in err  # ... but is no take
    assert "Traceback" not in err and "deep.bvh" in err
