"""Foot clean-up (two-bone IK on planted feet) and ballistic flight phases (stride.feet.cleanup)."""
import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stride import skeleton as sk
from stride.feet.cleanup import (GRAVITY_CM_S2, airborne_frames, apply_flight, bend_normals, clean_feet,
                            contact_intervals, euler_near, flight_intervals, flight_phase, hermite, leg_deltas,
                            support_from_heights, two_bone_ik)
from stride.feet.contacts import foot_contacts
from stride.features import load_clip
from stride.io import read_bvh, sample_path, write_bvh
from stride.prediction.core import Trajectory, translation_joint

LEGS = (("left_hip", "left_knee", "left_ankle"), ("right_hip", "right_knee", "right_ankle"))


@pytest.fixture(scope="module")
def walk():
    return read_bvh(sample_path("bandai_walk"))


@pytest.fixture(scope="module")
def leg(walk):
    """Left leg (hip, knee, ankle) world positions (F, 3) cm of the bundled walk."""
    rig = sk.map_rig(walk)
    g = walk.global_positions()
    return tuple(g[:, rig.joints[n]] for n in LEGS[0])


def lengths(hip, knee, ankle):
    return np.linalg.norm(knee - hip, axis=1), np.linalg.norm(ankle - knee, axis=1)


# --- two-bone IK --------------------------------------------------------------------------

def test_ik_reaches_reachable_targets(leg):
    hip, knee, ankle = leg
    a, b = lengths(*leg)
    rng = np.random.default_rng(0)
    target = np.concatenate([ankle + rng.normal(0, 6, ankle.shape) for _ in range(4)])
    hip4, knee4, ankle4 = (np.tile(x, (4, 1)) for x in leg)
    a4, b4 = np.tile(a, 4), np.tile(b, 4)
    d = np.linalg.norm(target - hip4, axis=1)
    ok = (d < a4 + b4 - 1e-3) & (d > np.abs(a4 - b4) + 1e-3)
    assert ok.sum() > 200
    new_knee, new_ankle = two_bone_ik(hip4[ok], knee4[ok], ankle4[ok], target[ok])
    assert np.abs(new_ankle - target[ok]).max() < 1e-3  # cm
    na, nb = lengths(hip4[ok], new_knee, new_ankle)
    np.testing.assert_allclose(na, a4[ok], atol=1e-9)
    np.testing.assert_allclose(nb, b4[ok], atol=1e-9)
    # the knee bends to the same side: new plane normal agrees with the input's
    n_in = bend_normals(hip4[ok], knee4[ok], ankle4[ok])
    n_new = np.cross(new_ankle - hip4[ok], new_knee - hip4[ok])
    assert (np.sum(n_in * n_new, axis=1) >= -1e-9).all()


def test_ik_identity_for_the_input_ankle(leg):
    hip, knee, ankle = leg
    new_knee, new_ankle = two_bone_ik(hip, knee, ankle, ankle)
    assert np.abs(new_knee - knee).max() < 1e-5 and np.abs(new_ankle - ankle).max() < 1e-9
    d_hip, d_knee, _, _ = leg_deltas(hip, knee, ankle, ankle)
    assert np.abs(d_hip - np.eye(3)).max() < 1e-6 and np.abs(d_knee - np.eye(3)).max() < 1e-6


def test_ik_unreachable_targets_straight_leg_toward_target_no_nan(leg):
    hip, knee, ankle = leg
    a, b = lengths(*leg)
    rng = np.random.default_rng(1)
    direction = rng.normal(size=hip.shape)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    far = hip + (a + b + rng.uniform(0.01, 100, len(hip)))[:, None] * direction
    new_knee, new_ankle = two_bone_ik(hip, knee, ankle, far)
    assert np.isfinite(new_knee).all() and np.isfinite(new_ankle).all()
    np.testing.assert_allclose(new_ankle, hip + (a + b)[:, None] * direction, atol=1e-9)
    np.testing.assert_allclose(new_knee, hip + a[:, None] * direction, atol=1e-5)
    # degenerate inputs: target on the hip, a straight input leg, a zero-length leg
    u = (ankle - hip) / np.linalg.norm(ankle - hip, axis=1, keepdims=True)
    straight = (hip, hip + a[:, None] * u, hip + (a + b)[:, None] * u, far)
    for args in ((hip, knee, ankle, hip), straight, (hip, hip, hip, far)):
        out = two_bone_ik(*args)
        assert all(np.isfinite(x).all() for x in out)
        d_hip, d_knee, _, _ = leg_deltas(*args)
        assert np.isfinite(d_hip).all() and np.isfinite(d_knee).all()


def test_knee_stays_in_the_bending_plane(leg):
    hip, knee, ankle = leg
    n = bend_normals(hip, knee, ankle)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    rng = np.random.default_rng(2)
    # targets in the input plane: the knee stays in it
    t = ankle + rng.normal(0, 4, ankle.shape)
    t -= np.sum((t - hip) * n, axis=1, keepdims=True) * n
    new_knee, _ = two_bone_ik(hip, knee, ankle, t)
    assert np.abs(np.sum((new_knee - hip) * n, axis=1)).max() < 1e-9
    # any target: the new plane holds the hip-target line and its normal is the input normal
    # made perpendicular to that line
    t = ankle + rng.normal(0, 4, ankle.shape)
    new_knee, new_ankle = two_bone_ik(hip, knee, ankle, t)
    u = (new_ankle - hip) / np.linalg.norm(new_ankle - hip, axis=1, keepdims=True)
    expected = n - np.sum(n * u, axis=1, keepdims=True) * u
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    assert np.abs(np.sum((new_knee - hip) * expected, axis=1)).max() < 1e-9


def test_straight_leg_keeps_the_previous_plane(leg):
    hip, knee, ankle = (x[40:60].copy() for x in leg)
    n = bend_normals(hip, knee, ankle)
    u = (ankle - hip) / np.linalg.norm(ankle - hip, axis=1, keepdims=True)
    a = np.linalg.norm(knee - hip, axis=1)
    knee[5:8] = hip[5:8] + a[5:8, None] * u[5:8]  # straighten three frames
    n2 = bend_normals(hip, knee, ankle)
    np.testing.assert_allclose(n2[5:8], np.repeat(n[4:5], 3, axis=0))
    np.testing.assert_allclose(n2[8:], n[8:])
    # no bent frame at all: the plane holds the pole (knee direction)
    ankle_s = hip + 2 * (knee - hip)
    pole = np.array([0.0, 0.0, 1.0])
    ns = bend_normals(hip, knee, ankle_s, pole=pole)
    assert np.abs(ns @ pole).max() < 1e-9


def test_soft_ik_approaches_full_extension_smoothly(leg):
    a_all, b_all = lengths(*leg)
    f = int(np.argmin(np.linalg.norm(leg[2] - leg[0], axis=1) - a_all - b_all))  # most bent knee
    hip, knee, ankle = (x[f:f + 1] for x in leg)
    a, b = float(a_all[f]), float(b_all[f])
    u = (ankle - hip) / np.linalg.norm(ankle - hip)
    d = np.linspace(a + b - 5, a + b + 3, 801)[:, None]
    tgt = hip + d * u
    rep = [np.repeat(x, len(d), 0) for x in (hip, knee, ankle)]
    _, hard = two_bone_ik(*rep, tgt)
    _, soft = two_bone_ik(*rep, tgt, soft=0.5)
    reach_h, reach_s = (np.linalg.norm(x - rep[0], axis=1) for x in (hard, soft))
    assert np.all(np.diff(reach_s) > 0) and reach_s.max() < a + b  # monotone, never quite straight
    near = d[:, 0] < a + b - 0.5
    np.testing.assert_allclose(reach_s[near], reach_h[near], atol=1e-9)  # exact below the zone
    assert np.abs(reach_s - reach_h)[d[:, 0] <= a + b].max() < 0.5 * 0.37 + 1e-6


def test_euler_near_keeps_the_branch_and_rotation():
    rng = np.random.default_rng(3)
    ref = rng.uniform(-170, 170, (50, 3))
    ref[:, 1] = rng.uniform(95, 170, 50)  # the file's branch has |middle| > 90
    rot = Rotation.from_euler("ZXY", ref, degrees=True).as_matrix()
    out = euler_near(rot, "ZXY", ref)
    np.testing.assert_allclose(out, ref, atol=1e-8)
    out = euler_near(rot, "ZXY", ref + 360.0)
    np.testing.assert_allclose(out, ref + 360.0, atol=1e-8)


# --- clean-up on a real clip ---------------------------------------------------------------

def drifted(motion, amplitude=3.0):
    """The motion with a slow sinusoidal horizontal drift added to its translation joint."""
    rig = sk.map_rig(motion)
    tj = translation_joint(motion, rig)
    col = sum(len(c) for c in motion.channels[:tj])
    cols = {c[0]: col + k for k, c in enumerate(motion.channels[tj]) if c.endswith("position")}
    v = motion.channel_values.copy()
    t = np.arange(motion.n_frames) / motion.fps
    v[:, cols["X"]] += amplitude * np.sin(2 * np.pi * t / 1.7)
    v[:, cols["Z"]] += amplitude * np.sin(2 * np.pi * t / 2.3 + 1.0)
    return dataclasses.replace(motion, channel_values=v)


def leg_rotation_columns(motion):
    rig = sk.map_rig(motion)
    cols = []
    for names in LEGS:
        for n in names:
            j = rig.joints[n]
            start = sum(len(c) for c in motion.channels[:j])
            cols += [start + k for k, c in enumerate(motion.channels[j]) if c.endswith("rotation")]
    return np.array(cols)


@pytest.fixture(scope="module")
def cleaned(walk):
    pert = drifted(walk)
    out, info = clean_feet(pert, return_info=True)
    return pert, out, info


def test_clean_feet_plants_feet_on_their_targets(cleaned):
    pert, out, info = cleaned
    joints = load_clip(out, fps=None).joints
    assert info["contacts"].mean() > 0.4  # a walk: about half the frames per foot
    for side, ankle in ((0, sk.LEFT_ANKLE), (1, sk.RIGHT_ANKLE)):
        target = info["targets"][:, side]
        c = ~np.isnan(target[:, 0])
        assert (c == info["contacts"][:, side]).all()
        err = np.linalg.norm(joints[c, ankle] - target[c], axis=1)
        assert err.max() < 0.5, err.max()
        # the planted joint (heel or toe, whichever is lower) does not slide
        h = joints[:, [ankle, ankle + 1], 1] - np.array(info["rest_heights"])
        toe = h[:, 1] < h[:, 0]
        for s, e in contact_intervals(c):
            idx = np.arange(s + 1, e)
            anchor = np.where(toe[idx], ankle + 1, ankle)
            step = joints[idx, anchor][:, [0, 2]] - joints[idx - 1, anchor][:, [0, 2]]
            assert np.linalg.norm(step, axis=1).max() < 0.2  # cm per frame (soft-IK residue)
    # the planted joints slid before (the drift moves them ~0.3 cm per frame at 30 fps)
    before = load_clip(pert, fps=None).joints
    for side, ankle in ((0, sk.LEFT_ANKLE), (1, sk.RIGHT_ANKLE)):
        h = before[:, [ankle, ankle + 1], 1] - np.array(info["rest_heights"])
        anchor = np.where(h[:, 1] < h[:, 0], ankle + 1, ankle)[1:]
        c = info["contacts"][1:, side] & info["contacts"][:-1, side]
        f = np.arange(1, len(before))
        v0 = np.linalg.norm(before[f, anchor][:, [0, 2]] - before[f - 1, anchor][:, [0, 2]], axis=1)[c].mean()
        v1 = np.linalg.norm(joints[f, anchor][:, [0, 2]] - joints[f - 1, anchor][:, [0, 2]], axis=1)[c].mean()
        assert v1 < 0.1 * v0, (v0, v1)


def test_clean_feet_changes_only_leg_rotation_channels(cleaned, walk, tmp_path):
    pert, out, _ = cleaned
    assert out.joint_names == pert.joint_names and out.channels == pert.channels
    assert np.array_equal(out.parents, pert.parents) and np.array_equal(out.offsets, pert.offsets)
    assert out.frame_time == pert.frame_time and out.n_frames == pert.n_frames
    assert np.isfinite(out.channel_values).all()
    legs = leg_rotation_columns(pert)
    others = np.setdiff1d(np.arange(pert.channel_values.shape[1]), legs)
    assert np.array_equal(out.channel_values[:, others], pert.channel_values[:, others])  # bit-identical
    changed = np.abs(out.channel_values[:, legs] - pert.channel_values[:, legs]).max(axis=0)
    assert changed.max() > 0.1 and changed.max() < 45  # degrees; no 360 jumps or branch flips
    # the ankles keep their world orientation
    rig = sk.map_rig(pert)
    q0, q1 = pert.global_rotations(), out.global_rotations()
    for n in ("left_ankle", "right_ankle"):
        j = rig.joints[n]
        rel = Rotation.from_quat(q0[:, j]).inv() * Rotation.from_quat(q1[:, j])
        assert rel.magnitude().max() < 1e-6
    path = tmp_path / "clean.bvh"
    write_bvh(out, path)
    back = read_bvh(path)
    assert back.joint_names == out.joint_names
    np.testing.assert_allclose(back.channel_values, out.channel_values, atol=1e-9)


def test_clean_feet_at_another_rate_and_with_given_contacts(walk):
    m = drifted(walk).resampled(100.0)
    out, info = clean_feet(m, return_info=True)
    joints = load_clip(out, fps=None).joints
    for side, ankle in ((0, sk.LEFT_ANKLE), (1, sk.RIGHT_ANKLE)):
        c = info["contacts"][:, side]
        assert np.linalg.norm(joints[c, ankle] - info["targets"][c, side], axis=1).max() < 0.75
    none = clean_feet(m, contacts=np.zeros((m.n_frames, 2), bool))
    assert np.array_equal(none.channel_values, m.channel_values)
    with pytest.raises(ValueError, match="contacts"):
        clean_feet(m, contacts=np.zeros((3, 2), bool))


def test_hermite_weights():
    s = np.linspace(0, 1, 11)
    w = hermite(s)
    assert w[0] == 0 and w[-1] == 1 and np.all(np.diff(w) > 0)
    np.testing.assert_allclose(w, 3 * s ** 2 - 2 * s ** 3)
    assert hermite(-1) == 0 and hermite(2) == 1


# --- flight phases ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def run_clip():
    return load_clip(sample_path("bandai_run"))


def flattened_stand_in(clip):
    """Trajectory: the reference CM with each reference flight's height replaced by the
    straight line between take-off and landing (what a network that cannot see flight does)."""
    ref_c = foot_contacts(clip.joints, clip.fps)
    cm = clip.com.copy()
    for t0, t1 in flight_intervals(ref_c, clip.fps, min_flight=1, max_flight_s=10):
        cm[t0:t1 + 1, 1] = np.linspace(cm[t0, 1], cm[t1, 1], t1 - t0 + 1)
    pelvis = clip.joints[:, sk.PELVIS] + (cm - clip.com)
    return Trajectory(com=cm, pelvis=pelvis, uncertainty=np.zeros_like(cm), fps=clip.fps, clip=clip)


def test_height_flights_are_ballistic_in_the_reference(run_clip):
    clip = run_clip
    support = support_from_heights(clip.joints)
    flights = flight_intervals(support, clip.fps)
    air = ~support.any(axis=1)
    assert len(flights) >= 6 and 0.15 < air.mean() < 0.4  # a run: short flights between stances
    arc, _ = flight_phase(clip.com, support, clip.fps)
    assert np.abs(arc - clip.com)[:, 1].max() < 1.0  # the reference CM flies a g = 981 arc
    assert np.abs(arc - clip.com)[air, 1].mean() < 0.3


def test_flight_brings_airborne_height_error_down(run_clip):
    clip = run_clip
    air = airborne_frames(clip.joints, clip.fps)  # reference-airborne (height + speed labels)
    assert 0.3 < air.mean() < 0.7
    traj = flattened_stand_in(clip)
    before = np.abs(traj.com[air, 1] - clip.com[air, 1]).mean()
    assert before > 2.0
    # flights found on the (flattened) prediction by the height + speed labels
    new = apply_flight(traj, detect="contacts")
    after = np.abs(new.com[air, 1] - clip.com[air, 1]).mean()
    assert after < 0.3 * before, (before, after)
    np.testing.assert_allclose(new.pelvis - traj.pelvis, new.com - traj.com)  # pelvis moves with the CM
    assert new.clip is traj.clip and new.fps == traj.fps
    # the height test cannot see flights this flat on the prediction: nothing changes, no harm
    same = apply_flight(traj)
    assert np.abs(same.com[air, 1] - clip.com[air, 1]).mean() <= before + 1e-9
    # a prediction that lifts the feet but gets the arc wrong (twice the reference's rise over
    # the take-off/landing line in each flight): the default height detection fixes it
    over = clip.com.copy()
    for t0, t1 in flight_intervals(support_from_heights(clip.joints), clip.fps):
        chord = np.linspace(over[t0, 1], over[t1, 1], t1 - t0 + 1)
        over[t0:t1 + 1, 1] = chord + 2.0 * (over[t0:t1 + 1, 1] - chord)
    wrong = dataclasses.replace(traj, com=over, pelvis=clip.joints[:, sk.PELVIS] + (over - clip.com))
    before = np.abs(wrong.com[air, 1] - clip.com[air, 1]).mean()
    after = np.abs(apply_flight(wrong).com[air, 1] - clip.com[air, 1]).mean()
    assert before > 0.5 and after < 0.3 * before, (before, after)
    with pytest.raises(ValueError, match="detect"):
        apply_flight(traj, detect="magic")


def test_flight_arc_is_ballistic_and_continuous(run_clip):
    traj = flattened_stand_in(run_clip)
    contacts = foot_contacts(traj.joints, traj.fps)
    cm, flights = flight_phase(traj.com, contacts, traj.fps)
    assert len(flights) >= 5
    touched = np.zeros(len(cm), bool)
    for t0, t1 in flights:
        y = cm[t0:t1 + 1, 1]
        np.testing.assert_allclose(np.diff(y, 2) * traj.fps ** 2, -GRAVITY_CM_S2, rtol=1e-6)
        assert y[0] == traj.com[t0, 1] and y[-1] == pytest.approx(traj.com[t1, 1])
        touched[t0:t1 + 1] = True
    assert np.array_equal(cm[~touched], traj.com[~touched])
    assert np.array_equal(cm[:, [0, 2]], traj.com[:, [0, 2]])


def test_flight_horizontal_takeoff_velocity_then_blend_back(run_clip):
    traj = flattened_stand_in(run_clip)
    contacts = foot_contacts(traj.joints, traj.fps)
    cm, flights = flight_phase(traj.com, contacts, traj.fps, horizontal=True, landing_blend=10)
    t0, t1 = flights[0]
    v = np.diff(cm[t0:t1 + 1][:, [0, 2]], axis=0)
    np.testing.assert_allclose(v, np.broadcast_to(v[0], v.shape), atol=1e-9)  # constant in flight
    np.testing.assert_allclose(v[0], (traj.com[t0, [0, 2]] - traj.com[t0 - 5, [0, 2]]) / 5, atol=1e-9)
    after = min(t1 + 10, flights[1][0])
    np.testing.assert_array_equal(cm[after:flights[1][0], [0, 2]], traj.com[after:flights[1][0]][:, [0, 2]])
    assert np.abs(np.diff(cm[:, [0, 2]], axis=0)).max() < 5.0  # no jumps (cm per 1/100 s)


def test_flight_intervals_thresholds():
    c = np.ones((400, 2), bool)
    c[10:12] = False   # 2 frames: too short (min 3 at 100 Hz)
    c[50:60] = False   # a flight
    c[100:300] = False  # 2 s: longer than 1.5 s, left alone
    c[395:] = False    # runs to the clip's end: no landing
    assert flight_intervals(c, 100) == [(49, 60)]
    assert flight_intervals(c, 100, max_flight_s=3) == [(49, 60), (99, 300)]
    assert flight_intervals(c, 100, min_flight=2) == [(9, 12), (49, 60)]
    c30 = np.ones((100, 2), bool)
    c30[20:21] = False  # one frame at 30 fps = 3.3 frames at 100 Hz
    assert flight_intervals(c30, 30) == [(19, 21)]


def test_flight_least_squares_arc_keeps_level_and_joins_smoothly(run_clip):
    traj = flattened_stand_in(run_clip)
    contacts = foot_contacts(traj.joints, traj.fps)
    cm, flights = flight_phase(traj.com, contacts, traj.fps, fit="lsq")
    air = np.zeros(len(cm), bool)
    for t0, t1 in flights:
        assert cm[t0, 1] == traj.com[t0, 1] and cm[t1, 1] == traj.com[t1, 1]  # joins the input
        mid = slice(t0 + 3, t1 - 2)
        np.testing.assert_allclose(np.diff(cm[mid, 1], 2) * traj.fps ** 2, -GRAVITY_CM_S2, rtol=1e-6)
        air[t0:t1 + 1] = True
    assert np.array_equal(cm[~air], traj.com[~air])
    with pytest.raises(ValueError, match="fit"):
        flight_phase(traj.com, contacts, traj.fps, fit="cubic")


def test_predict_cli_clean_feet_and_flight(tmp_path):
    """`stride predict --clean-feet --flight` on the bundled run writes a BVH whose only changed
    channels are the translation and the leg rotations."""
    from stride.cli import main
    from stride.io import read_bvh, sample_path

    src = sample_path("bandai_run")
    assert main(["predict", str(src), "-o", str(tmp_path), "--clean-feet", "--flight", "--formats", "bvh"]) == 0
    m, out = read_bvh(src), read_bvh(tmp_path / "bandai_run.bvh")
    changed = _changed_joints(m, out)
    assert "Hips" in changed and changed <= {"Hips", "UpperLeg_L", "LowerLeg_L", "Foot_L",
                                             "UpperLeg_R", "LowerLeg_R", "Foot_R"}
    assert np.all(np.isfinite(out.channel_values))


def _changed_joints(a, b) -> set[str]:
    """The joints of motion ``a`` whose channel values differ in ``b``."""
    bounds = np.cumsum([0] + [len(c) for c in a.channels])
    return {a.joint_names[j] for j in range(a.n_joints)
            if not np.array_equal(a.channel_values[:, bounds[j]:bounds[j + 1]], b.channel_values[:, bounds[j]:bounds[j + 1]])}


def test_predict_plants_the_feet_by_default(tmp_path, capsys):
    """Plain `stride predict` plants the feet: the legs change and the root is the same as with
    --no-clean-feet, which changes the root alone; on a rig whose knee has two rotation channels it
    writes the root alone and says why under the file's line."""
    from stride.cli import main

    src = sample_path("bandai_walk")
    assert main(["predict", str(src), "-o", str(tmp_path / "default"), "--formats", "bvh"]) == 0
    assert main(["predict", str(src), "-o", str(tmp_path / "root"), "--formats", "bvh", "--no-clean-feet"]) == 0
    m = read_bvh(src)
    planted, root_only = read_bvh(tmp_path / "default" / "bandai_walk.bvh"), read_bvh(tmp_path / "root" / "bandai_walk.bvh")
    assert _changed_joints(m, root_only) == {"Hips"}
    assert _changed_joints(root_only, planted) == {"UpperLeg_L", "LowerLeg_L", "Foot_L", "UpperLeg_R", "LowerLeg_R",
                                                   "Foot_R"}
    np.testing.assert_array_equal(planted.root_positions, root_only.root_positions)
    np.testing.assert_array_equal(planted.channel_values, clean_feet(root_only).channel_values)

    j = m.joint_names.index("LowerLeg_L")
    yaw = sum(len(c) for c in m.channels[:j]) + m.channels[j].index("Yrotation")
    channels = [tuple(c for c in ch if not (k == j and c == "Yrotation")) for k, ch in enumerate(m.channels)]
    odd = dataclasses.replace(m, channels=channels, channel_values=np.delete(m.channel_values, yaw, axis=1), path=None)
    write_bvh(odd, tmp_path / "odd.bvh")
    capsys.readouterr()
    assert main(["predict", str(tmp_path / "odd.bvh"), "-o", str(tmp_path / "odd"), "--formats", "bvh"]) == 0
    text = capsys.readouterr().out
    assert "feet not planted, only the root written" in text and "'LowerLeg_L'" in text
    assert _changed_joints(read_bvh(tmp_path / "odd.bvh"), read_bvh(tmp_path / "odd" / "odd.bvh")) == {"Hips"}
