"""Several sources in one cache: groups (takes, subjects) kept whole by the split, training with
a source held out, and each source's share of the training windows."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from stride.nn.config import TrainConfig
from stride.nn.dataset import Cache, assign_splits, group_of, labels_from_name, parse_source, prepare

DATA = Path(__file__).resolve().parents[1] / "src" / "stride" / "data"


def test_group_of_names_the_take():
    assert group_of("walk1_subject5_sidesteps_filtered.bvh") == "walk1_subject5"
    assert group_of("walk1_subject5.bvh") == "walk1_subject5"  # the full take and its segments
    assert group_of("fallAndGetUp1_subject1_jog2walk_filtered.bvh") == "fallAndGetUp1_subject1"
    assert group_of("002_04.bvh") == group_of("02_01.bvh") == "cmu-002"  # CMU: by subject
    assert group_of("dataset-2_walk_normal_013.bvh") == "dataset-2_walk_normal_013"  # Bandai: the clip
    assert group_of("locomotion.bvh") == "locomotion"


def test_split_keeps_every_group_in_one_split():
    names = [f"take{t}_subject{s}_seg{k}_filtered.bvh" for t in range(12) for s in range(1, 4) for k in range(5)]
    groups = [group_of(n) for n in names]
    splits = assign_splits(names, ["unknown"] * len(names), groups, ["lafan1"] * len(names))
    by_group = {}
    for g, s in zip(groups, splits):
        by_group.setdefault(g, set()).add(s)
    assert all(len(s) == 1 for s in by_group.values())
    counts = {s: sum(v == {s} for v in by_group.values()) for s in ("train", "val", "test")}
    assert counts == {"train": 28, "val": 4, "test": 4}  # 36 takes, 80 / 10 / 10


def test_bandai_split_is_unchanged_by_groups():
    """Bandai clips are their own groups: the split with groups and a source is the split by clip."""
    names = [f"dataset-2_{c}_{s}_{i:03d}.bvh" for c in ("walk", "run", "wave-left-hand")
             for s in ("normal", "happy") for i in range(14)]
    contents = [labels_from_name(n)[0] for n in names]
    by_clip = assign_splits(names, contents)
    assert by_clip == assign_splits(names, contents, [group_of(n) for n in names], ["bandai"] * len(names))
    assert by_clip.count("test") == by_clip.count("val") == 9  # 3 contents × round(28 × 0.1)


def test_parse_source():
    name, path = parse_source(f"bandai={DATA}")
    assert (name, path) == ("bandai", DATA)
    assert parse_source(DATA)[0] == "data"  # a folder's name
    assert parse_source(DATA / "bandai_walk.bvh")[0] == "data"  # a file: its folder's
    with pytest.raises(FileNotFoundError, match="nowhere"):
        parse_source("x=/nowhere")


@pytest.fixture(scope="module")
def two_sources(tmp_path_factory):
    """A cache of two sources: the 3 bundled clips as "a", the walk again (renamed) as "b"."""
    root = tmp_path_factory.mktemp("sources")
    (root / "b").mkdir()
    shutil.copy(DATA / "bandai_walk.bvh", root / "b" / "walk9_subject1_walk_filtered.bvh")
    out = root / "cache"
    manifest = prepare([f"a={DATA}", f"b={root / 'b'}"], out, workers=1, progress=False)
    return out, manifest


def test_prepare_records_source_and_group(two_sources):
    out, manifest = two_sources
    rows = {c["name"]: c for c in manifest["clips"]}
    assert rows["walk9_subject1_walk_filtered.bvh"]["source"] == "b"
    assert rows["walk9_subject1_walk_filtered.bvh"]["group"] == "walk9_subject1"
    assert {c["source"] for c in manifest["clips"]} == {"a", "b"}
    assert set(manifest["sources"]) == {"a", "b"}
    cache = Cache.load(out)
    assert cache.sources == ["a", "b"]
    assert [c["source"] for c in cache.clips(holdout=("b",))] == ["a"] * 3
    with pytest.raises(ValueError, match=r"no source \['c'\].*\['a', 'b'\]"):
        cache.clips(holdout=("c",))


def test_source_weights_give_each_source_its_share(two_sources):
    from stride.nn.train import source_weights

    cache = Cache.load(two_sources[0])
    clips = cache.clips()
    starts = cache.window_starts(clips, 64)
    source = np.concatenate([[c["source"]] * (c["frames"] - 64) for c in clips if c["frames"] > 64])
    assert len(source) == len(starts)
    n = {s: (source == s).sum() for s in ("a", "b")}
    assert source_weights(cache, clips, 64, 1.0) is None  # every window alike
    for balance in (0.0, 0.5):
        w = source_weights(cache, clips, 64, balance)
        share = {s: w[source == s].sum() for s in n}
        expected = {s: n[s] ** balance / sum(v ** balance for v in n.values()) for s in n}
        assert share == pytest.approx(expected)


def test_train_leaves_the_held_out_source_out(two_sources, tmp_path):
    import torch
    from stride.nn.train import train

    best = train(two_sources[0], tmp_path, epochs=1, batch_size=16, windows_per_epoch=64, val_windows=64,
                 width=8, progress=False, holdout=("b",), source_balance=0.5)
    config = torch.load(best, weights_only=False)["config"]["train"]
    assert config["holdout"] == ["b"] and config["sources"] == {"a": 1}
    assert config["source_balance"] == 0.5


def test_holdout_and_balance_are_validated():
    with pytest.raises(ValueError, match=r"source_balance must be a number in \[0, 1\], got 2"):
        TrainConfig(source_balance=2)
    with pytest.raises(ValueError, match="holdout must be a tuple of source names"):
        TrainConfig(holdout="bandai")


# ----------------------------------------------------------------------------------------
# Training-data hygiene: jumps in the root and floors not at height 0.

def _walk():
    from stride.features import load_clip

    return load_clip(DATA / "bandai_walk.bvh")


def test_trim_jumps_keeps_the_longest_stretch():
    import dataclasses

    from stride.features import trim_jumps

    clip = _walk()
    assert trim_jumps(clip)[1] == (0, clip.n_frames)  # a real walk has no jump
    moved = clip.joints.copy()
    moved[:12] += np.array([150.0, 0.0, 40.0])  # a T-pose 1.5 m away, as in the CMU clips of more-rigs
    trimmed, kept = trim_jumps(dataclasses.replace(clip, joints=moved))
    assert kept == (12, clip.n_frames)
    assert np.array_equal(trimmed.joints, clip.joints[12:]) and len(trimmed.lumbar) == trimmed.n_frames


def test_floor_of_moves_only_implausible_floors():
    import dataclasses

    from stride.nn.dataset import FLOOR_REST_CM, floor_of
    from stride.skeleton import FEET

    clip = _walk()
    assert floor_of(clip) == 0.0  # Bandai's feet rest 2-6 cm above its floor at 0
    low = dataclasses.replace(clip, joints=clip.joints - np.array([0.0, 97.0, 0.0]))  # origin at the hips
    floor = floor_of(low)
    assert floor == pytest.approx(np.percentile(low.joints[:, list(FEET), 1].min(axis=1), 5) - FLOOR_REST_CM)
    assert -97.0 < floor < -90.0
    travel = 0 if np.ptp(clip.joints[:, 0, 0]) > np.ptp(clip.joints[:, 0, 2]) else 2
    axes = [0, 1, 2]
    axes[1], axes[travel] = travel, 1  # read with the wrong up axis: "height" is the walking direction
    lying = dataclasses.replace(clip, joints=clip.joints[..., axes])
    with pytest.raises(ValueError, match="bandai_walk.bvh: the lowest foot joint does not rest at one height"):
        floor_of(lying)


def test_planted_sliding_scores_a_motion_without_reference():
    from stride.evaluation.metrics import planted_sliding
    from stride.skeleton import FEET

    feet = _walk().joints[:, list(FEET)]
    own = planted_sliding(feet, 100)
    assert 0.3 < own < 0.8  # Bandai's planted feet creep, and heels and toes roll within 3 cm of the floor
    drift = feet + np.arange(len(feet))[:, None, None] * np.array([1.0, 0.0, 0.0])  # the root 1 cm/frame off
    assert planted_sliding(drift, 100) > own + 0.6
    assert planted_sliding(feet[::2], 50) == pytest.approx(own, rel=0.1)  # per 1/100 s at any rate


def test_prepare_reads_gltf_like_bvh(tmp_path):
    """A folder with the walk as BVH and as stride's own .glb: the two clips' cached arrays agree
    (the .glb is read at the rate of its keys and resampled to 100 Hz as the BVH is)."""
    from stride.io import read_bvh
    from stride.io.gltf import write_glb

    folder = tmp_path / "takes"
    folder.mkdir()
    shutil.copy(DATA / "bandai_walk.bvh", folder / "walk.bvh")
    write_glb(read_bvh(DATA / "bandai_walk.bvh"), folder / "walk_gltf.glb")
    (folder / "notes.txt").write_text("not a take")
    manifest = prepare([str(folder)], tmp_path / "cache", workers=1, progress=False)
    rows = {c["name"]: c for c in manifest["clips"]}
    assert set(rows) == {"walk.bvh", "walk_gltf.glb"} and not manifest["failed"]
    cache = Cache.load(tmp_path / "cache")
    bvh, glb = rows["walk.bvh"], rows["walk_gltf.glb"]
    assert bvh["frames"] == glb["frames"] and bvh["leg_cm"] == pytest.approx(glb["leg_cm"], abs=0.01)
    for k in ("pose", "root"):
        a = cache.arrays[k][bvh["start"]:bvh["start"] + bvh["frames"]]
        b = cache.arrays[k][glb["start"]:glb["start"] + glb["frames"]]
        np.testing.assert_allclose(a, b, atol=1e-3)  # leg lengths
    with pytest.raises(FileNotFoundError, match=r"notes.txt: not a folder, a motion file \(.bvh, .fbx"):
        prepare([str(folder / "notes.txt")], tmp_path / "c2", workers=1, progress=False)
