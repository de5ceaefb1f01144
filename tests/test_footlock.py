"""Foot contacts (stride.feet.contacts) and the foot-locking baseline (stride.feet.footlock)."""
from pathlib import Path

import numpy as np
import pytest

from stride.evaluation import metrics
from stride.io import read_bvh
from stride.feet.contacts import clean_contacts, detect_contacts, foot_contacts
from stride.feet.footlock import (MAX_FLIGHT_S, MIN_STANCE_S, SUPPORT_LIMBS, foot_locking, foot_locking_v1,
                                  foot_locking_v2, lowest_joint_locking, lowest_joint_support, on_limbs,
                                  resting_heights, support_joints)
from stride.skeleton import LEFT_ANKLE, LEFT_TOE, PELVIS, RIGHT_ANKLE, RIGHT_TOE

FPS = 100
DATA = Path(__file__).resolve().parents[1] / "src" / "stride" / "data"


def bandai_canonical(name: str, fps=FPS) -> np.ndarray:
    """Canonical joints (F, 20, 3) cm of a bundled Bandai clip, positions linearly
    interpolated from 30 fps to ``fps``."""
    motion = read_bvh(DATA / name)
    pos = motion.global_positions()
    g = {n: pos[:, i] for i, n in enumerate(motion.joint_names)}
    cols = [(g["UpperLeg_L"] + g["UpperLeg_R"]) / 2, g["Spine"], g["Chest"],
            (g["Chest"] + g["Neck"]) / 2, g["Neck"], g["Head"]]
    for s in "LR":
        cols += [g[f"UpperLeg_{s}"], g[f"LowerLeg_{s}"], g[f"Foot_{s}"], g[f"Toes_{s}"]]
    for s in "LR":
        cols += [g[f"UpperArm_{s}"], g[f"LowerArm_{s}"], g[f"Hand_{s}"]]
    joints = np.stack(cols, axis=1)
    t = np.arange(len(joints)) / motion.fps
    tn = np.arange(0, t[-1] + 1e-9, 1 / fps)
    flat = joints.reshape(len(joints), -1)
    return np.stack([np.interp(tn, t, flat[:, c]) for c in range(flat.shape[1])], 1).reshape(-1, 20, 3)


@pytest.fixture(scope="module")
def walk():
    return bandai_canonical("bandai_walk.bvh")


@pytest.fixture(scope="module")
def wave():
    return bandai_canonical("bandai_wave.bvh")


def onsets(c):
    return np.flatnonzero(c[1:] & ~c[:-1]) + 1


# --- contacts -----------------------------------------------------------------------

def test_clean_contacts_fills_gaps_then_removes_short_contacts():
    c = np.zeros(100, bool)
    c[10:30] = c[40:50] = True      # gap of 10 < 15 between them: filled
    c[70:73] = True                 # 3-frame contact, 20 frames away: removed
    c[97:] = True                   # touches the clip end: kept (cut by the clip)
    out = clean_contacts(c)
    expect = np.zeros(100, bool)
    expect[10:50] = expect[97:] = True
    np.testing.assert_array_equal(out, expect)
    # filling first: two 3-frame contacts 4 frames apart become one 10-frame contact
    c = np.zeros(50, bool)
    c[20:23] = c[27:30] = True
    assert clean_contacts(c).sum() == 10
    # (F, K) columns cleaned separately; at 50 fps the counts halve (gap 8, contact 3)
    two = np.stack([c, np.roll(c, 5)], 1)
    np.testing.assert_array_equal(clean_contacts(two)[:, 1], np.roll(clean_contacts(c), 5))
    c = np.zeros(40, bool)
    c[10:13] = True
    assert clean_contacts(c, fps=50).sum() == 3 and clean_contacts(c).sum() == 0


def test_detect_contacts_height_and_speed():
    n = 200
    feet = np.zeros((n, 1, 3))
    feet[:, 0, 1] = 4.0                                    # resting 4 cm above the floor
    feet[50:100, 0, 1] += 10 * np.sin(np.linspace(0, np.pi, 50))  # lifted
    feet[150:, 0, 0] = np.arange(50) * 1.0                 # slides at 100 cm/s on the floor
    c = detect_contacts(feet, FPS)[:, 0]
    assert c[:45].all() and not c[60:90].any() and c[110:145].all() and not c[152:198].any()
    # explicit resting heights use the floor: 4 cm above floor -1 is 5 cm, above 4 + 0 cm
    assert not detect_contacts(feet, FPS, floor=-1.0, rest_heights=[0.0])[:45].any()


def test_walk_contacts_alternate_with_plausible_steps(walk):
    c = foot_contacts(walk, FPS)
    assert c.shape == (len(walk), 2)
    assert c.any(axis=1).mean() > 0.95          # walking: (nearly) always a foot down
    on = sorted([(t, 0) for t in onsets(c[:, 0])] + [(t, 1) for t in onsets(c[:, 1])])
    assert len(on) >= 8                         # 6 s of walking: about 10 steps
    feet = [f for _, f in on]
    assert all(a != b for a, b in zip(feet, feet[1:]))     # left, right, left, ...
    steps = np.diff([t for t, _ in on]) / FPS
    assert np.all((steps > 0.35) & (steps < 0.8))           # one step about 0.55 s
    for k in range(2):                                      # stance 0.3 .. 1 s
        c_k = c[:, k]
        starts, ends = onsets(c_k), np.flatnonzero(c_k[:-1] & ~c_k[1:]) + 1
        durations = [(e - s) / FPS for s in starts for e in ends[ends > s][:1]]
        assert durations and all(0.3 < d < 1.0 for d in durations)


# --- foot locking -------------------------------------------------------------------

def test_resting_heights_from_pose_only(walk):
    rel = walk - walk[:, PELVIS:PELVIS + 1]
    ankle, toe = resting_heights(rel)
    true_ankle = np.percentile(walk[:, [LEFT_ANKLE, RIGHT_ANKLE], 1], 2)
    true_toe = np.percentile(walk[:, [LEFT_TOE, RIGHT_TOE], 1], 2)
    assert toe == 4.0 and abs(true_toe - toe) < 1.0
    assert ankle - toe == pytest.approx(true_ankle - true_toe, abs=0.3)  # foot-flat offset


def test_foot_locking_walk_drift_and_height(walk):
    ref = walk[:, PELVIS]
    rel = walk - walk[:, PELVIS:PELVIS + 1]
    root = foot_locking(rel, FPS, start=ref[0])
    assert root.shape == ref.shape
    assert np.allclose(root[0, [0, 2]], ref[0, [0, 2]])
    cm, pct = metrics.end_drift(root, ref)
    assert metrics.path_length(ref)[-1] > 500 and pct < 5.0       # measured: 2.8 % (foot-locking-v2 9.2 %)
    assert np.abs(root[:, 1] - ref[:, 1]).mean() < 5.0              # measured: 4.4 cm (the toe joint on the floor)
    # it really walked: the path is close in length and direction
    d_pred, d_ref = root[-1] - root[0], ref[-1] - ref[0]
    assert np.dot(d_pred[[0, 2]], d_ref[[0, 2]]) / np.linalg.norm(d_ref[[0, 2]]) ** 2 > 0.85
    # global joints give the same (the pelvis is subtracted), the floor shifts the height
    np.testing.assert_allclose(foot_locking(walk, FPS, start=ref[0]), root, atol=1e-9)
    np.testing.assert_allclose(foot_locking(rel, FPS, floor=7.0, start=ref[0])[:, 1], root[:, 1] + 7.0)
    np.testing.assert_allclose(foot_locking(rel, FPS)[:, [0, 2]], root[:, [0, 2]] - ref[0, [0, 2]],
                               atol=1e-9)


def test_foot_locking_is_lowest_joint_locking_whose_flights_end(walk):
    """Foot locking plants the lowest foot joint, as lowest-joint locking does (the same root on the
    walk, which never leaves the floor); on the run, where even that joint moves faster than 1.2
    leg lengths/s, the root keeps the mean of its last 5 supported steps, for at most 0.1 s and only
    after 0.2 s of support (measured: a quarter of the run's frames)."""
    from stride.feet.contacts import bool_runs
    from stride.feet.footlock import lowest_joint_support

    ref = walk[:, PELVIS]
    np.testing.assert_allclose(foot_locking(walk, FPS, start=ref[0]), lowest_joint_locking(walk, FPS, start=ref[0]),
                               atol=1e-9)
    run = bandai_canonical("bandai_run.bvh")
    support, step, lowest = lowest_joint_support(run, FPS)
    feet = (run - run[:, :1])[:, [LEFT_ANKLE, LEFT_TOE, RIGHT_ANKLE, RIGHT_TOE], 1]
    np.testing.assert_allclose(lowest, feet.min(axis=1))
    assert 0.15 < (support < 0).mean() < 0.35
    starts, lens, vals = bool_runs(support < 0)
    assert (lens[vals] <= round(MAX_FLIGHT_S * FPS)).all()
    before = [lens[i - 1] for i in np.flatnonzero(vals) if i > 1]  # the stances before each flight but the first
    assert len(before) >= 5 and min(before) >= round(MIN_STANCE_S * FPS)
    for a, n in zip(starts[vals][1:], lens[vals][1:]):
        np.testing.assert_allclose(step[a:a + n], np.broadcast_to(step[a - 5:a].mean(axis=0), (n, 2)), atol=1e-9)


def test_lock_relative_steps_on_walk_are_the_recorded_ones(walk):
    """The lock's frame loop (a hot path, in plain Python floats) keeps its arithmetic: the root
    steps of the bundled walk sum to the values recorded before it was rewritten (cm)."""
    from stride.feet.footlock import lock_relative

    support, step, _, _ = lock_relative(walk - walk[:, :1], FPS)
    np.testing.assert_allclose(step.sum(axis=0), [5.19761396, 667.53279376], atol=1e-6)
    assert np.abs(step).sum() == pytest.approx(740.2435441514374, abs=1e-6) and (support >= 0).all()


def test_foot_locking_support_alternates_on_walk(walk):
    support, lowest, contacts = support_joints(walk - walk[:, :1], FPS)
    foot = np.where(np.isin(support, [LEFT_ANKLE, LEFT_TOE]), 0, np.where(support >= 0, 1, -1))
    assert (foot >= 0).mean() > 0.95
    changes = foot[np.r_[True, foot[1:] != foot[:-1]]]
    changes = changes[changes >= 0]
    assert len(changes) >= 8 and np.all(changes[1:] != changes[:-1])
    # heel strike first, then the toe: each stance locks the ankle before the toe
    seq = support[np.r_[True, support[1:] != support[:-1]]]
    seq = seq[seq >= 0]
    assert {(LEFT_ANKLE, LEFT_TOE), (RIGHT_ANKLE, RIGHT_TOE)} <= set(zip(seq, seq[1:]))


def test_foot_locking_stationary_clip_stays_put(wave):
    ref = wave[:, PELVIS]
    root = foot_locking(wave - wave[:, :1], FPS, start=ref[0])
    away = np.linalg.norm(root[:, [0, 2]] - root[0, [0, 2]], axis=1)
    assert away.max() < 10.0                                        # measured: 1.4 cm
    assert metrics.end_drift(root, ref)[0] < 5.0
    assert np.abs(root[:, 1] - ref[:, 1]).mean() < 5.0


# --- issue 13: lowest-joint locking and the rig-relative foot lock, on real clips ---------

def _stripped(motion):
    """The clip with its root translation frozen at frame 0: pose-only input."""
    import dataclasses

    v = motion.channel_values.copy()
    j = motion.joint_names.index("Hips")
    col = sum(len(c) for c in motion.channels[:j])
    for k, ch in enumerate(motion.channels[j]):
        if ch.endswith("position"):
            v[:, col + k] = v[0, col + k]
    return dataclasses.replace(motion, channel_values=v)


@pytest.fixture(scope="module")
def walk_motion():
    from stride.io import read_bvh, sample_path

    return read_bvh(sample_path("bandai_walk"))


@pytest.mark.parametrize("method,limit", [("lowest-joint", 5.0), ("foot-locking", 5.0), ("foot-locking-v2", 12.0)])
def test_pose_only_walk_end_drift(walk_motion, method, limit):
    """stride.predict on the bundled walk with its root stripped, against the real root."""
    import stride
    from stride.features import load_clip

    ref = load_clip(walk_motion)
    traj = stride.predict(_stripped(walk_motion), method=method)
    cm, pct = metrics.end_drift(traj.com, ref.com)
    assert metrics.path_length(ref.com)[-1] > 700
    assert pct < limit  # measured: lowest-joint and foot-locking 2.7 %, foot-locking-v2 9.0 % (v1: 5.1 %)
    assert np.abs(traj.pelvis[:, 1] - ref.joints[:, PELVIS, 1]).mean() < 6.0  # the toe joint put on the floor: 4.4 cm low


def test_lowest_joint_locking_is_the_lowest_joint(walk):
    rel = walk - walk[:, PELVIS:PELVIS + 1]
    root = lowest_joint_locking(rel, FPS, floor=2.0, start=walk[0, PELVIS])
    feet = rel[:, [LEFT_ANKLE, LEFT_TOE, RIGHT_ANKLE, RIGHT_TOE]]
    low = feet[:, :, 1].argmin(axis=1)
    rows = np.arange(1, len(rel))
    expect = -(feet[rows, low[1:]] - feet[rows - 1, low[1:]])[:, [0, 2]]
    np.testing.assert_allclose(np.diff(root[:, [0, 2]], axis=0), expect, atol=1e-9)
    np.testing.assert_allclose(root[:, 1], 2.0 - feet[:, :, 1].min(axis=1))
    np.testing.assert_allclose(root[0, [0, 2]], walk[0, PELVIS, [0, 2]])


@pytest.mark.parametrize("lock", [foot_locking, foot_locking_v2, lowest_joint_locking])
def test_rig_relative_locks_scale_with_the_body(walk, lock):
    """No threshold in cm: a body 0.8x the size walks the same path 0.8x as long, exactly."""
    rel = walk - walk[:, PELVIS:PELVIS + 1]
    np.testing.assert_allclose(lock(0.8 * rel, FPS), 0.8 * lock(rel, FPS), atol=1e-9)


def test_v1_lock_kept_unchanged(walk):
    """foot_locking_v1 is the state machine before issue 13 (the fusion's), numbers as measured then."""
    ref = walk[:, PELVIS]
    root = foot_locking_v1(walk - walk[:, :1], FPS, start=ref[0])
    assert metrics.end_drift(root, ref)[1] == pytest.approx(5.2, abs=0.3)


@pytest.mark.parametrize("method", ["lowest-joint", "foot-locking", "foot-locking-v2"])
def test_locks_on_synthetic_rigs(walk_motion, method):
    """The same walk replayed on other rigs (stride.skeleton.rigs): the end point, in leg lengths, moves by
    under 3 % of the path (measured at most 1.4 %)."""
    import stride
    from stride.skeleton import rigs
    from stride.features import load_clip

    ref = load_clip(walk_motion)
    base = stride.predict(_stripped(walk_motion), method=method)
    path = metrics.path_length(ref.com)[-1]
    for alt in (rigs.scale_bones(walk_motion, ["LowerLeg", "Foot"], 1.15),
                rigs.scale_bones(walk_motion, ["UpperLeg_"], 1.4),
                rigs.move_joint(walk_motion, "Hips", [0.0, 8.0, 0.0])):
        clip = load_clip(alt)
        t = stride.predict(_stripped(alt), method=method)
        d = (t.pelvis[-1] - t.pelvis[0])[[0, 2]] / clip.leg - (base.pelvis[-1] - base.pelvis[0])[[0, 2]] / ref.leg
        assert 100 * np.linalg.norm(d) * ref.leg / path < 3.0


def test_foot_locks_bridge_run_flights_and_stand_still():
    """On the bundled run the flights are bridged (foot-locking 21.4 %, foot-locking-v2 22.4 % end
    drift; lowest-joint locking, which locks a swinging foot in flight, 53.3 %); on the wave clip
    the body stays within 1.5 cm."""
    import stride
    from stride.features import load_clip
    from stride.io import read_bvh, sample_path

    run = read_bvh(sample_path("bandai_run"))
    ref = load_clip(run)
    drift = {m: metrics.end_drift(stride.predict(_stripped(run), method=m).com, ref.com)[1]
             for m in ("foot-locking", "foot-locking-v2", "lowest-joint")}
    assert drift["foot-locking"] < 30.0 and drift["foot-locking-v2"] < 30.0 and drift["lowest-joint"] > 40.0
    wave = read_bvh(sample_path("bandai_wave"))
    for method in ("foot-locking", "foot-locking-v2", "lowest-joint"):
        p = stride.predict(_stripped(wave), method=method).pelvis
        assert np.linalg.norm((p - p[0])[:, [0, 2]], axis=1).max() < 3.0  # measured 1.4 cm


def test_evaluate_knows_the_foot_methods():
    from stride.evaluation.report import parse_methods

    labels, table = parse_methods("fusion,lowest-joint,foot-locking,foot-locking-v2,foot-locking-v1")
    assert labels == ["fusion", "lowest-joint", "foot-locking", "foot-locking-v2", "foot-locking-v1"]
    assert table["lowest-joint"] == ("lowest-joint", None)


def _bind_pose(frame: np.ndarray) -> np.ndarray:
    """A T-pose (20, 3) at the place of ``frame``: arms straight out sideways, legs straight down,
    what exporters key at frame 0 (the shared CMU FBX files)."""
    import stride.skeleton as sk
    from stride.skeleton.body import leg_length

    leg = leg_length(frame[None])
    pose = frame.copy()
    side = frame[sk.LEFT_HIP] - frame[sk.RIGHT_HIP]
    side[1] = 0.0
    side /= np.linalg.norm(side)
    fwd = np.cross(side, [0.0, 1.0, 0.0])
    for hip, knee, ankle, toe, s in ((sk.LEFT_HIP, sk.LEFT_KNEE, LEFT_ANKLE, LEFT_TOE, 1),
                                     (sk.RIGHT_HIP, sk.RIGHT_KNEE, RIGHT_ANKLE, RIGHT_TOE, -1)):
        pose[knee] = frame[hip] - [0.0, 0.5 * leg, 0.0]
        pose[ankle] = frame[hip] - [0.0, leg, 0.0]
        pose[toe] = pose[ankle] - 0.2 * leg * fwd
    for shoulder, elbow, wrist, s in ((sk.LEFT_SHOULDER, sk.LEFT_ELBOW, sk.LEFT_WRIST, 1),
                                      (sk.RIGHT_SHOULDER, sk.RIGHT_ELBOW, sk.RIGHT_WRIST, -1)):
        pose[elbow] = frame[shoulder] + s * 0.35 * leg * side
        pose[wrist] = frame[shoulder] + s * 0.7 * leg * side
    return pose


def test_a_bind_pose_keyed_at_frame_0_moves_no_root(walk):
    """Exporters often key the rest pose at frame 0 (every shared CMU FBX file does): the pose jumps
    by a leg length into frame 1.  pose_jumps finds that frame and nothing in the walk itself; both
    locks start again after it, so from frame 1 on they give the walk's own trajectory; before, the
    rig-relative lock turned the jump into a 4.8 m flight (the FBX walk `cmu_07_01`: 88 % of its path
    off)."""
    from stride.skeleton.body import pose_jumps

    bound = np.concatenate([_bind_pose(walk[0])[None], walk])
    assert not pose_jumps(walk, FPS).any()
    np.testing.assert_array_equal(np.flatnonzero(pose_jumps(bound, FPS)), [1])
    for lock in (foot_locking, lowest_joint_locking):
        own, with_bind = lock(walk, FPS), lock(bound, FPS)
        np.testing.assert_allclose(with_bind[1:, [0, 2]] - with_bind[1, [0, 2]], own[:, [0, 2]] - own[0, [0, 2]],
                                   atol=1e-6)
        np.testing.assert_allclose(with_bind[1, [0, 2]], with_bind[0, [0, 2]])  # the bind pose: no step


def test_pose_jumps_need_a_third_of_the_body_at_once(walk):
    """A glitch or a kick moves a joint or two faster than 0.1 leg lengths per 1/100 s (the data's own:
    up to 5 joints, a glitch of the Xsens take); a bind pose or a cut moves most of the body. One
    frame of the walk with k joints displaced by 0.2 leg lengths jumps (in and out) only from k = 6."""
    from stride.skeleton.body import POSE_JUMP_JOINTS, leg_length, pose_jumps

    leg = leg_length(walk)
    for k in (1, 5, POSE_JUMP_JOINTS, 12):
        glitch = walk.copy()
        glitch[100, 1:k + 1, 0] += 0.2 * leg  # joints 1..k (not the pelvis) 0.2 leg along x
        expected = [100, 101] if k >= 6 else []
        assert np.flatnonzero(pose_jumps(glitch, FPS, leg)).tolist() == expected, k
    assert POSE_JUMP_JOINTS == 6
    slow = walk[::4]  # 25 fps: per 1/100 s the same motion, no jump
    assert not pose_jumps(slow, FPS / 4).any()


def test_standing_frames_of_the_wave_and_the_walk(walk, wave):
    """A standing body is both feet down with a support for 0.3 s and the ankles still against each
    other: the bundled wave (the actor stands in place) stands on at least 95 % of its frames (all of
    them today), the walk on none (its double supports last less than 0.3 s); every standing frame
    has both feet down, and each run lasts 0.3 s or more."""
    from stride.feet.contacts import bool_runs, both_feet_down
    from stride.feet.footlock import STANDING_S, lock_relative, standing_frames
    from stride.skeleton.body import leg_length

    min_len = round(STANDING_S * FPS)
    for clip, least, most in ((wave, 0.95, 1.0), (walk, 0.0, 0.0)):
        rel = clip - clip[:, :1]
        support, _, _, contacts = lock_relative(rel, FPS)
        standing = standing_frames(rel, support, contacts, FPS, float(leg_length(rel)))
        assert least <= standing.mean() <= most
        assert (contacts[standing].all(axis=1) & (support[standing] >= 0)).all()
        _, lens, vals = bool_runs(standing)
        assert (lens[vals] >= min_len).all()
        assert not (standing & ~both_feet_down(support, contacts, min_len)).any()
        assert not both_feet_down(support, contacts, 1, where=np.zeros(len(rel), bool)).any()


def test_foot_locking_v2_standing_lock_on_other_rigs(other_rigs):
    """While the body stands (both feet down 0.3 s, the ankles still against each other) the
    rig-relative lock (``foot-locking-v2``, the fusion's lock) takes the lowest joint's steps: the Perception Neuron clip (0.9 m of path, mostly standing) ends
    as near as lowest-joint locking or nearer (measured 2.8 cm; without the standing lock 7.5,
    lowest-joint 4.6); a walk whose swinging foot stays low by height is no standing body (the same
    end either way, 5.1 cm, lowest-joint 36.3)."""
    from stride.features import load_clip
    from stride.feet.footlock import lowest_joint_locking

    def ends(name):
        ref = load_clip(other_rigs / name)
        rel, start = ref.joints - ref.joints[:, :1], ref.joints[0, PELVIS]
        roots = (foot_locking_v2(rel, ref.fps, ref.floor, start),
                 foot_locking_v2(rel, ref.fps, ref.floor, start, standing_speed=None),
                 lowest_joint_locking(rel, ref.fps, ref.floor, start))
        return [metrics.end_drift(r + ref.com_offset, ref.com)[0] for r in roots]

    standing, off, lowest = ends("perception-neuron_down.bvh")
    assert standing < 3.5 and off > 6.5 and standing <= lowest
    standing, off, lowest = ends("cmu-rig_xia_sexy_01_000.bvh")
    assert standing == pytest.approx(off, abs=1e-6) and standing < 6.0 and lowest > 30.0
    for bad in (-1.0, 0, True, "1.5"):
        with pytest.raises(ValueError, match=r"standing_speed must be a speed in leg lengths/s above 0 \(or None"):
            foot_locking_v2(np.zeros((10, 20, 3)), FPS, standing_speed=bad)


def test_a_body_on_its_hands_and_knees_is_carried_by_them(fbx_dir, walk, wave):
    """CMU 49_08 (FBX) spends a quarter of its frames on the floor with a knee, hand or elbow lower than
    either foot.  Planting only feet there drags the root: foot locking ended 41 % of the path off
    (lowest-joint locking 22 %); with the limbs as candidates, 11 %.  The fusion takes the same
    steps there: the default went 32.5 → 9.5 % with the Bandai network (docs/results.md, "Clips on
    the ground").  An upright body never rests on a limb: its locks are unchanged to the bit."""
    from stride.features import load_clip
    from stride.prediction.core import Runner, predict_clip
    from stride.prediction.fusion import describe_decisions, fuse

    clip = load_clip(fbx_dir / "cmu_49_08.fbx")
    rel = clip.joints - clip.joints[:, :1]
    limbs = on_limbs(rel, clip.leg, clip.fps)
    assert 0.15 < limbs.mean() < 0.35
    support, _, _ = lowest_joint_support(rel, clip.fps, leg=clip.leg, jumps=clip.jumps)
    assert np.isin(support[limbs], SUPPORT_LIMBS + (-1,)).all() and np.isin(support[limbs], SUPPORT_LIMBS).mean() > 0.8

    def drift(pelvis):
        return metrics.end_drift(pelvis - pelvis[0] + clip.joints[0, PELVIS] + clip.com_offset, clip.com)[1]

    with_limbs = drift(foot_locking(clip.joints, clip.fps, leg=clip.leg, jumps=clip.jumps))
    feet_only = drift(foot_locking(clip.joints, clip.fps, leg=clip.leg, jumps=clip.jumps, limbs=False))
    assert with_limbs < 13.0 < 35.0 < feet_only, (with_limbs, feet_only)
    traj = predict_clip(clip, Runner("unet", threads=1), step=1)
    fused, unfused = fuse(traj), fuse(traj, limb_support=False)
    default, off = (metrics.end_drift(t.com, clip.com)[1] for t in (fused, unfused))
    assert default < 12.0 < 25.0 < off, (default, off)
    assert fused.fusion["on_limbs"] == limbs.mean() and unfused.fusion["on_limbs"] is None
    assert describe_decisions(fused.fusion).endswith(
        f"; a knee, hand or elbow carried the body on {limbs.mean():.0%} of the frames (there the feet and limbs decide)")
    assert "knee" not in describe_decisions(unfused.fusion)
    for joints in (walk, wave):
        assert not on_limbs(joints - joints[:, :1], 80.0, FPS).any()
        np.testing.assert_array_equal(foot_locking(joints, FPS), foot_locking(joints, FPS, limbs=False))


def test_crawling_and_rolling_on_the_floor_are_locked_on_the_limbs(lafan1_ground):
    """LAFAN1's two ground takes in 10-s pieces of the take at 100 Hz (the 15 of each that travel
    ≥ 1 m): planting only feet, foot locking ends 22.9 and 10.3 % of the path off on average; with
    knees, wrists and elbows as candidates, 13.9 and 5.2 %."""
    from stride.features import load_clip

    for name, path in lafan1_ground.items():
        clip = load_clip(path)
        with_limbs, feet_only = [], []
        for a in range(0, clip.n_frames - 999, 1000):  # 10-s pieces at 100 Hz
            j, com, off = clip.joints[a:a + 1000], clip.com[a:a + 1000], clip.com_offset[a:a + 1000]
            if metrics.path_length(com)[-1] < 100.0:
                continue
            for out, limbs in ((with_limbs, True), (feet_only, False)):
                pelvis = foot_locking(j, clip.fps, limbs=limbs)
                out.append(metrics.end_drift(pelvis - pelvis[0] + j[0, PELVIS] + off, com)[1])
        assert len(with_limbs) >= 10, name
        assert np.mean(with_limbs) < 0.7 * np.mean(feet_only), (name, np.mean(with_limbs), np.mean(feet_only))
