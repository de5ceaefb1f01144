"""Foot contacts (stride.contacts) and the foot-locking baseline (stride.footlock)."""
from pathlib import Path

import numpy as np
import pytest

from stride import metrics
from stride.contacts import clean_contacts, detect_contacts, foot_contacts
from stride.footlock import foot_locking, resting_heights, support_joints
from stride.skeleton import LEFT_ANKLE, LEFT_TOE, PELVIS, RIGHT_ANKLE, RIGHT_TOE

FPS = 100
DATA = Path(__file__).resolve().parents[1] / "src" / "stride" / "data"


def bandai_canonical(name: str, fps=FPS) -> np.ndarray:
    """Canonical joints (F, 20, 3) cm of a bundled Bandai clip, positions linearly
    interpolated from 30 fps to ``fps``."""
    path = DATA / name
    if not path.exists():
        pytest.skip(f"bundled clip {name} missing")
    io = pytest.importorskip("stride.io")
    motion = io.read_bvh(path)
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
    assert metrics.path_length(ref)[-1] > 500 and pct < 15.0      # measured: 5.2 %
    assert np.abs(root[:, 1] - ref[:, 1]).mean() < 5.0              # measured: 0.4 cm
    # it really walked: the path is close in length and direction
    d_pred, d_ref = root[-1] - root[0], ref[-1] - ref[0]
    assert np.dot(d_pred[[0, 2]], d_ref[[0, 2]]) / np.linalg.norm(d_ref[[0, 2]]) ** 2 > 0.85
    # global joints give the same (the pelvis is subtracted), the floor shifts the height
    np.testing.assert_allclose(foot_locking(walk, FPS, start=ref[0]), root, atol=1e-9)
    np.testing.assert_allclose(foot_locking(rel, FPS, floor=7.0, start=ref[0])[:, 1], root[:, 1] + 7.0)
    np.testing.assert_allclose(foot_locking(rel, FPS)[:, [0, 2]], root[:, [0, 2]] - ref[0, [0, 2]],
                               atol=1e-9)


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
