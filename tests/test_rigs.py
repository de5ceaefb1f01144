"""Rig independence (issue 8): the same motion on a synthetic rig gives the same trajectory.

A bundled Bandai walk is replayed on a rig with other proportions and another root placement
(:mod:`stride.skeleton.rigs`); the default method's trajectory, scaled back by the leg-length ratio,
must stay within 5 % of the path of the original rig's trajectory at every frame.
"""
from __future__ import annotations

import numpy as np
import pytest

from stride.io import read_bvh
from stride.prediction.core import DEFAULT_METHOD, predict
from stride.skeleton.rigs import move_joint, scale_bones

SYNTHETIC_RIGS = {
    "wide shoulders, wide hips, root moved": lambda m: move_joint(
        scale_bones(scale_bones(m, ["Shoulder_", "UpperArm_"], 1.4), ["UpperLeg_"], 1.25), "Hips", [0.0, 8.0, 3.0]),
    "long legs and arms, short neck": lambda m: scale_bones(scale_bones(scale_bones(
        m, ["LowerLeg", "Foot", "Toes"], 1.1), ["LowerArm", "Hand"], 1.15), ["Head"], 0.7),
    "narrow everything, small": lambda m: scale_bones(scale_bones(
        m, ["Shoulder_", "UpperLeg_"], 0.85), [""], 0.8),
}


def test_rig_helpers_change_only_what_they_say(samples):
    m = read_bvh(samples["bandai_walk"])
    moved = move_joint(m, "Hips", [0.0, 8.0, 3.0])
    g0, g1 = m.global_positions(), moved.global_positions()
    hips = m.joint_names.index("Hips")
    others = [j for j in range(m.n_joints) if j != hips]
    np.testing.assert_allclose(g1[:, others], g0[:, others], atol=1e-6)  # the body is where it was
    np.testing.assert_allclose(np.linalg.norm(g1[:, hips] - g0[:, hips], axis=-1), np.hypot(8.0, 3.0), rtol=1e-6)
    wide = scale_bones(m, ["UpperLeg_"], 1.25)
    left, right = (m.joint_names.index(n) for n in ("UpperLeg_L", "UpperLeg_R"))
    width = lambda g: np.linalg.norm(g[:, left] - g[:, right], axis=-1)  # noqa: E731
    np.testing.assert_allclose(width(wide.global_positions()), 1.25 * width(g0), rtol=1e-6)


@pytest.mark.parametrize("rig", list(SYNTHETIC_RIGS))
def test_synthetic_rig_gives_the_same_trajectory(samples, rig):
    m = read_bvh(samples["bandai_walk"])
    base = predict(m, method=DEFAULT_METHOD)
    alt = predict(SYNTHETIC_RIGS[rig](m), method=DEFAULT_METHOD)
    s = alt.clip.leg / base.clip.leg
    path = np.linalg.norm(np.diff(base.reference_com[:, [0, 2]], axis=0), axis=1).sum()
    moved = lambda t, k: (t.com[:, [0, 2]] - t.com[:1, [0, 2]]) / k  # noqa: E731
    gap = np.linalg.norm(moved(alt, s) - moved(base, 1.0), axis=1).max()
    print(f"{rig}: leg x{s:.3f}, largest gap {gap:.1f} cm = {100 * gap / path:.2f} % of the {path / 100:.1f} m path")
    assert gap < 0.05 * path


def test_retarget_pose_removes_proportions(samples):
    from stride import skeleton as sk
    from stride.features import frame_arrays, load_clip, retarget_pose

    m = read_bvh(samples["bandai_walk"])
    pose = frame_arrays(load_clip(m))["pose"]
    same = retarget_pose(pose)  # Bandai is the canonical rig: (almost) nothing changes
    assert np.abs(same - pose).max() < 5e-3
    bones = np.einsum("ij,fjk->fik", sk.BONES_OF_JOINTS, same)
    np.testing.assert_allclose(np.linalg.norm(bones, axis=-1), np.broadcast_to(sk.CANONICAL_BONES, bones.shape[:2]),
                               rtol=1e-4)
    # longer arms, feet and legs: same bone directions, other lengths
    other = scale_bones(scale_bones(scale_bones(m, ["LowerArm", "Hand"], 1.3), ["Toes"], 1.2), ["LowerLeg", "Foot"], 0.9)
    other = frame_arrays(load_clip(other))["pose"]
    assert np.abs(other - pose).max() > 0.05  # the rig differs ...
    np.testing.assert_allclose(retarget_pose(other), same, atol=1e-4)  # ... its retargeted pose does not
