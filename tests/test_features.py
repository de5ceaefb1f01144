"""Centre of mass, heading and rig-independent features on real clips."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stride import skeleton as sk
from stride.skeleton.body import centre_of_mass
from stride.features import frame_arrays, load_clip, window_batch, window_inputs
from stride.io import read_bvh
from stride.prediction.core import window_starts

from conftest import scaled_motion

CMU = "cmu-rig_xia_neutral_01_000.bvh"


def features(clip, step=8):
    a = frame_arrays(clip)
    return window_inputs(a["pose"], a["heading"], window_starts(clip.n_frames, 64, step))


def test_cm_inside_body_and_moves_with_pelvis(samples):
    for name in ("bandai_walk", "bandai_run", "bandai_wave"):
        clip = load_clip(samples[name])
        j, cm = clip.joints, clip.com
        assert np.all(cm >= j.min(axis=1) - 1e-6) and np.all(cm <= j.max(axis=1) + 1e-6)
        # about hip height or a bit above, within a hand's width of the pelvis horizontally
        up = cm[:, 1] - j[:, sk.PELVIS, 1]
        assert np.all((up > -10) & (up < 20)), (name, up.min(), up.max())
        horiz = np.linalg.norm((cm - j[:, sk.PELVIS])[:, [0, 2]], axis=1)
        assert np.percentile(horiz, 95) < 12
        # moving the whole body moves the CM by the same vector
        shifted = centre_of_mass(j + [30.0, 5.0, -70.0], clip.lumbar + [30.0, 5.0, -70.0], clip.leg)
        np.testing.assert_allclose(shifted - cm - [0, clip.floor, 0], np.broadcast_to([30.0, 5.0, -70.0], cm.shape), atol=1e-9)


def test_cm_near_pelvis_in_rest_pose(other_rigs):
    """CMU rig at rest (all rotations zero) is a T-pose: CM a few cm above the pelvis, centred."""
    m = read_bvh(other_rigs / CMU)
    v = m.channel_values.copy()
    v[:, 3:] = 0.0
    clip = load_clip(dataclasses.replace(m, channel_values=v[:1]), fps=None)
    d = clip.com[0] - clip.joints[0, sk.PELVIS]
    assert abs(d[0]) < 1.0 and abs(d[2]) < 3.0 and 0.0 < d[1] < 15.0


def test_heading_follows_the_body(samples):
    clip = load_clip(samples["bandai_walk"])
    a = frame_arrays(clip)
    # walking forward: the per-frame displacement points along the heading
    starts = window_starts(clip.n_frames, 64, 16)[1:]
    _, y = window_batch(a["pose"], a["heading"], a["cm"], starts)
    assert y[..., 0].mean() > 5 * np.abs(y[..., 1]).mean()
    # turning the whole clip about the vertical shifts the heading by the same angle
    m = read_bvh(samples["bandai_walk"])
    v = m.channel_values.copy()
    v[:, 5] += 40.0  # joint_Root Yrotation
    turned = load_clip(dataclasses.replace(m, channel_values=v))
    diff = np.angle(np.exp(1j * (turned.heading - clip.heading)))
    np.testing.assert_allclose(diff, np.deg2rad(40.0), atol=1e-6)
    np.testing.assert_allclose(features(turned), features(clip), atol=1e-5)


def _move_root_inside_pelvis(m, delta):
    """Same body, root joint moved by ``delta`` (file units, root frame): children offsets compensate."""
    rot = Rotation.from_quat(m.local_rotations[:, 0])
    v = m.channel_values.copy()
    pos_cols = [k for k, c in enumerate(m.channels[0]) if c.endswith("position")]
    v[:, pos_cols] += rot.apply(delta)
    offsets = m.offsets.copy()
    children = np.flatnonzero(m.parents == 0)
    offsets[children] -= delta
    for c in children:  # children with position channels carry their offset in the channels
        start = sum(len(x) for x in m.channels[:c])
        for k, name in enumerate(m.channels[c]):
            if name.endswith("position"):
                v[:, start + k] -= delta["XYZ".index(name[0])]
    return dataclasses.replace(m, channel_values=v, offsets=offsets)


@pytest.mark.parametrize("which", ["cmu", "neuron"])
def test_features_invariant_to_root_placement_and_scale(other_rigs, which):
    name = CMU if which == "cmu" else "perception-neuron_down.bvh"
    m = read_bvh(other_rigs / name)
    ref = features(load_clip(m))
    scale = np.abs(ref).max()
    moved = features(load_clip(_move_root_inside_pelvis(m, np.array([0.3, -1.2, 0.5]) * (1 if which == "cmu" else 5.6))))
    assert np.abs(moved - ref).max() < 0.01 * scale
    for s in (0.8, 1.25):
        scaled = load_clip(scaled_motion(m, s), units=load_clip(m).units)
        assert np.abs(features(scaled) - ref).max() < 0.01 * scale
        assert scaled.leg == pytest.approx(load_clip(m).leg * s, rel=1e-9)


def test_cmu_features_inside_bandai_range(other_rigs):
    """Features of a CMU-rig walk lie inside the range seen on Bandai training clips
    (0.1-99.9 percentiles over 60,000 training windows, shipped with the package)."""
    from stride.io import SAMPLE_DIR

    rng = np.load(SAMPLE_DIR / "bandai_feature_range.npz")
    x = features(load_clip(other_rigs / CMU)).reshape(-1, rng["p001"].size)
    inside = (x >= rng["p001"] - 0.05) & (x <= rng["p999"] + 0.05)  # 0.05 leg lengths ≈ 4 cm margin
    assert inside.mean() > 0.99
    assert inside.mean(axis=0).min() > 0.9  # no joint coordinate systematically outside


def test_mirror_augmentation_swaps_sides(samples):
    clip = load_clip(samples["bandai_walk"])
    a = frame_arrays(clip)
    s = window_starts(clip.n_frames, 64, 32)[1:]
    x, y = window_batch(a["pose"], a["heading"], a["cm"], s)
    xm, ym = window_batch(a["pose"], a["heading"], a["cm"], s, mirror=np.ones(len(s), bool))
    x, xm = x.reshape(len(s), 64, 19, 3), xm.reshape(len(s), 64, 19, 3)
    perm = np.asarray(sk.MIRROR[1:]) - 1
    np.testing.assert_allclose(xm[..., 0], -x[..., perm, 0], atol=1e-6)
    np.testing.assert_allclose(xm[..., 1:], x[..., perm, 1:], atol=1e-6)
    np.testing.assert_allclose(ym[..., 1], -y[..., 1], atol=1e-6)
    np.testing.assert_allclose(ym[..., [0, 2]], y[..., [0, 2]], atol=1e-6)
