"""Live foot planting (stride.feet.streaming): the planter's corrections on synthetic feet, and the
one-frame IK against the vectorised one it replaces in the relay."""
from __future__ import annotations

import numpy as np
import pytest

from stride import geometry
from stride import skeleton as sk
from stride.feet.cleanup import leg_deltas
from stride.feet.streaming import StreamingFootPlanter, leg_deltas_one
from stride.io import sample_path
from stride.features import load_clip

FPS = 100.0


def standing_body(frames: int, creep_cm_s: float = 0.0) -> np.ndarray:
    """``(frames, 20, 3)``: the bundled walk's first pose, feet on the floor, its root creeping along +X
    at ``creep_cm_s`` (a root estimate that slides under planted feet)."""
    pose = load_clip(sample_path("bandai_walk"), fps=FPS).joints[0]
    pose = pose - [0.0, pose[list(sk.FEET), 1].min(), 0.0]
    t = np.arange(frames) / FPS
    return pose[None] + (creep_cm_s * t)[:, None, None] * np.array([1.0, 0.0, 0.0])


def run(planter: StreamingFootPlanter, joints: np.ndarray, t0: float = 0.0) -> np.ndarray:
    """``(F, 2, 3)`` corrections of every frame of ``joints`` at 100 Hz."""
    return np.stack([planter.step(j, t0 + i / FPS) for i, j in enumerate(joints)])


def test_planted_feet_cancel_a_creeping_root():
    """Both feet stand while the root creeps 10 cm/s: the corrected ankles stay where they were on the
    first frame (to float precision), and the correction is the creep, horizontal only."""
    joints = standing_body(150, creep_cm_s=10.0)
    corr = run(StreamingFootPlanter(vertical=False), joints)
    for side, ankle in enumerate((sk.LEFT_ANKLE, sk.RIGHT_ANKLE)):
        held = joints[:, ankle] + corr[:, side]
        np.testing.assert_allclose(held, np.broadcast_to(joints[0, ankle], held.shape), atol=1e-9)
    np.testing.assert_allclose(corr[-1, :, 0], -14.9, atol=1e-9)  # 149 frames at 0.1 cm
    assert np.all(corr[..., 1] == 0) and np.all(corr[..., 2] == 0)


def test_the_lock_never_reaches_further_than_max_reach():
    """A root that keeps sliding (50 cm in 2 s, under the contact speed): the correction stops at a fifth
    of the leg, and grows no further."""
    joints = standing_body(200, creep_cm_s=25.0)
    planter = StreamingFootPlanter(vertical=False)
    corr = run(planter, joints)
    reach = 0.2 * planter.leg_cm
    assert np.linalg.norm(corr, axis=-1).max() == pytest.approx(reach, rel=1e-9)
    assert 0.15 * planter.leg_cm < reach < 50.0


def test_a_lifted_foot_fades_its_correction_out_within_blend_s():
    """The left foot lifts 20 cm after 1 s of creeping stance: its correction falls smoothly (never up,
    no step above 0.8 cm) to exactly zero blend_s (0.2 s) after the lift; the right foot stays locked."""
    joints = standing_body(160, creep_cm_s=10.0)
    joints[100:, [sk.LEFT_ANKLE, sk.LEFT_TOE], 1] += 20.0
    planter = StreamingFootPlanter(vertical=False)
    assert planter.blend_s == 0.2
    corr = run(planter, joints)
    left = np.linalg.norm(corr[:, 0], axis=-1)
    assert left[99] == pytest.approx(9.9, abs=1e-9)
    fade = left[99:122]
    assert np.all(np.diff(fade) <= 1e-12) and np.abs(np.diff(fade)).max() < 0.8
    assert left[119] > 0.0 and np.all(left[120:] == 0.0)
    np.testing.assert_allclose(corr[-1, 1, 0], -15.9, atol=1e-9)


def test_vertical_correction_puts_the_anchor_on_its_resting_height():
    """The vertical correction starts at 0, ramps over blend_s to what puts each foot's anchor on its
    resting height (the left foot of this pose stands 2.2 cm above it) and holds; when the feet then
    stand 1.5 cm higher (the network's height drifted) it follows the mean over the contact so far."""
    joints = standing_body(400)
    joints[200:, :, 1] += 1.5
    planter = StreamingFootPlanter()
    corr = run(planter, joints)[..., 1]
    assert np.all(corr[0] == 0.0)
    np.testing.assert_allclose(corr[20:200], np.broadcast_to(corr[199], (180, 2)), atol=1e-12)  # 0.2 s ramp
    assert corr[199, 0] == pytest.approx(-2.18, abs=0.01) and corr[199, 1] == pytest.approx(0.0, abs=1e-9)
    assert planter.contacts.all()  # 3.7 cm is still down: no new contact, the running mean follows
    np.testing.assert_allclose(corr[-1] - corr[199], -0.75, atol=1e-9)  # (200 x 0 + 200 x -1.5) / 400


def test_reset_forgets_the_lock():
    joints = standing_body(50, creep_cm_s=10.0)
    planter = StreamingFootPlanter(vertical=False)
    run(planter, joints)
    planter.reset()
    assert np.all(planter.step(joints[-1], 1.0) == 0.0)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="must be positive"):
        StreamingFootPlanter(blend_s=0.0)


def test_leg_deltas_one_is_leg_deltas():
    """The relay's one-frame IK gives cleanup.leg_deltas' rotations on 600 random legs: bent, straight,
    targets near, far (out of reach) and at the hip, with and without the soft-IK zone."""
    rng = np.random.default_rng(0)
    worst = 0.0
    for i in range(600):
        hip = rng.normal(size=3) * 10
        knee = hip + rng.normal(size=3) * 40
        ankle = knee + (knee - hip) * 1.1 if i % 10 == 0 else knee + rng.normal(size=3) * 40
        target = hip if i % 50 == 1 else ankle + rng.normal(size=3) * (60.0 if i % 3 == 0 else 5.0)
        pole, soft = np.array([0.0, 0.0, 1.0]), (0.0, 0.5)[i % 2]
        want_hip, want_knee, _, _ = leg_deltas(hip, knee, ankle, target, pole=pole, soft=soft)
        got_hip, got_knee = leg_deltas_one(hip, knee, ankle, target, pole, soft)
        for got in (got_hip, got_knee):
            np.testing.assert_allclose(got @ got.T, np.eye(3), atol=1e-12)
        worst = max(worst, np.abs(got_hip - want_hip[0]).max(), np.abs(got_knee - want_knee[0]).max())
    assert worst < 1e-12


def test_matrix_to_quat_of_one_matrix_is_the_batched_one():
    from scipy.spatial.transform import Rotation

    mats = np.concatenate([Rotation.random(500, random_state=1).as_matrix(), np.eye(3)[None],
                           Rotation.from_rotvec([[np.pi, 0, 0], [0, np.pi, 0], [0, 0, np.pi]]).as_matrix()])
    batched = geometry.matrix_to_quat(mats)
    one = np.array([geometry.matrix_to_quat(m) for m in mats])
    np.testing.assert_array_equal(one, batched)
