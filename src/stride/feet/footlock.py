"""Foot-locking baselines: dead-reckoning of the root from planted feet (what IMU suits do live).

Four locks, all from the pose alone (``--method`` names):

* ``foot-locking`` (:func:`foot_locking`, :func:`lowest_joint_support`): lowest-joint locking whose
  flights end — per frame the lowest foot joint by height relative to the pelvis is planted (or a
  knee, wrist or elbow where one is lower than every foot joint: a body kneeling, crawling or on its
  hands), and where even it moves faster than 1.2 leg lengths per second in the world (after 0.2 s
  of support) the root keeps its recent velocity for at most 0.1 s.  The strongest simple lock
  measured on every source (docs/results.md, "A stronger foot-locking baseline" and "Clips on the
  ground");
* ``lowest-joint`` (:func:`lowest_joint_locking`): the lowest foot joint is planted, nothing else;
* ``foot-locking-v2`` (:func:`foot_locking_v2`, :func:`lock_relative`): the rig-relative lock, the
  fusion's lock (:func:`stride.prediction.fusion.foot_support`) and the ``foot-locking`` baseline of
  sessions 9–16 — per frame the foot joint near the floor (within 3 % of the leg length of the
  lowest, the ankle counted from the clip's own foot-flat offset) that moves least in the world,
  flights bridged as above; while the body stands (:func:`standing_frames`), the lowest foot
  joint's steps, as the fusion's standing lock;
* ``foot-locking-v1`` (:func:`foot_locking_v1`, :func:`lock_state_machine`): the state machine described
  below (cm thresholds, an assumed 4 cm toe height, hysteresis), the earlier baseline
  and the fusion's earlier lock (``fuse(..., lock="v1")``).  Its flights can run away
  (a landing needs a joint that is still at the take-off velocity): docs/results.md, "Baselines
  on every source".

The v1 state machine:

Input is the pose only: canonical joints (F, 20, 3) cm relative to the pelvis, in world
orientation (joints minus pelvis; global joints are accepted too, the pelvis is subtracted).
Foot speed relative to the pelvis says nothing about the world, so contacts come from height:

1. **Resting heights.**  The ankle and toe joints do not touch the floor themselves: they
   rest ``r_ankle`` and ``r_toe`` cm above it.  Only their difference can be measured from a
   pelvis-relative pose: it is the median of ankle_y - toe_y of the lower foot (the foot
   whose lowest joint is lower), which is the foot-flat offset.  ``r_toe`` is taken as
   ``toe_height_cm`` (default 4 cm, the Bandai rig has 4.3) and r_ankle = r_toe + offset,
   unless ``rest_heights=(r_ankle, r_toe)`` is given.
2. **Height.**  h_k = y_k - r_k for each foot joint.  The lowest joint (smallest h) rests on
   the floor, so the pelvis height is floor - min_k h_k.
3. **Contacts.**  A foot joint is *near* the floor when it is within ``contact_height_cm``
   (2.5 cm) of the lowest foot joint.  A foot touches when one of its joints is near; the
   per-foot labels are cleaned with :func:`stride.feet.contacts.clean_contacts` (gaps < 15
   frames filled, then contacts < 5 frames removed, at 100 Hz), so a swinging foot that
   skims the floor for a few frames cannot take the support.
4. **Support, with hysteresis.**  One foot joint (heel = ankle, or toe) is locked at a time.
   It keeps the support while it stays near the floor.  It hands over early only to a
   joint of a touching foot that is lower by more than ``hysteresis_cm`` (1 cm) AND moves
   with it (their horizontal relative speed, which is their speed difference in the
   world, under ``speed_threshold_cm_s`` = 50 cm/s, the stance speed of
   :mod:`stride.feet.contacts`): heel to toe at heel-off, and to the other foot once it is
   planted while this toe rolls off.  When the locked joint lifts off, the support goes to
   the lowest joint of a touching foot whose world speed, estimated as its relative motion
   plus the recent root velocity, is under ``landing_speed_cm_s`` (100 cm/s); if there is
   none (a foot still landing, flight when running or jumping) the clip is in flight.
5. **Locking.**  While joint k supports, the pelvis moves so that k stays still on the
   ground: root_t = root_{t-1} - (rel_k,t - rel_k,t-1) horizontally.  When the support
   switches, dead-reckoning continues from the new joint.  In flight the root keeps the
   mean horizontal velocity of the last 10 supported frames (at 100 Hz); the height rule
   still puts the lowest foot on the floor there - the failure mode peers.md names.

Measured on Bandai-Namco dataset 2 (30 fps resampled to 100 Hz, 12 clips per class):
end drift median 7 % of the path on straight walks (max 9 %), 3-4 % on walking turns,
20 % on runs, under 1 cm on waving / raising hands; mean height error 0.4-0.9 cm (walk),
2.5 cm (run).  The walking drift comes from the mocap feet themselves creeping forward
a few tenths of a millimetre per frame while planted.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np

from stride.checks import check_positive_or_none
from stride.feet.contacts import SPEED_THRESHOLD_CM_S, both_feet_down, clean_contacts, frames_at
from stride.skeleton import (LEFT_ANKLE, LEFT_ELBOW, LEFT_KNEE, LEFT_TOE, LEFT_WRIST, PELVIS, RIGHT_ANKLE, RIGHT_ELBOW,
                             RIGHT_KNEE, RIGHT_TOE, RIGHT_WRIST)
from stride.skeleton.body import leg_length, pose_jumps

_JOINTS = np.array([[LEFT_ANKLE, LEFT_TOE], [RIGHT_ANKLE, RIGHT_TOE]])  # (foot, heel/toe)
TOE_HEIGHT_CM = 4.0
CONTACT_HEIGHT_CM = 2.5
HYSTERESIS_CM = 1.0
LANDING_SPEED_CM_S = 100.0
FLIGHT_HISTORY = 10  # frames at 100 Hz


def resting_heights(joints_rel, toe_height_cm=TOE_HEIGHT_CM) -> tuple[float, float]:
    """(ankle, toe) resting heights above the floor, cm, estimated from a pelvis-relative
    clip (F, 20, 3) cm: toe = ``toe_height_cm``, ankle = toe + median foot-flat offset."""
    y = np.asarray(joints_rel, float)[:, _JOINTS, 1]  # (F, 2 feet, 2 joints)
    lower = np.argmin(y.min(axis=2), axis=1)
    y_low = y[np.arange(len(y)), lower]
    return toe_height_cm + float(np.median(y_low[:, 0] - y_low[:, 1])), toe_height_cm


def lock_state_machine(joints_rel, fps, rest_heights, contact_height_cm, hysteresis_cm, speed_threshold_cm_s,
          landing_speed_cm_s, contacts=None, jumps=None):
    """Support state machine (module doc, steps 2-5).

    ``contacts`` (F, 2) bool replaces the height-based per-foot contacts of step 3 (the fusion
    passes the learned contact probabilities, thresholded and cleaned).

    Returns support (F,) canonical joint index or -1, root_step (F, 2) cm horizontal root
    motion per frame (row 0 is zero), lowest (F,) cm and contacts (F, 2) bool.  Where the pose
    jumps (a bind pose, a cut: :func:`stride.skeleton.body.pose_jumps`; ``jumps``: its result if already
    known) the lock starts again.
    """
    rel = np.asarray(joints_rel, float)
    rel = rel - rel[:, PELVIS:PELVIS + 1]
    parts = by_segments(rel, fps, None, contacts, lambda r, c: lock_state_machine(
        r, fps, rest_heights, contact_height_cm, hysteresis_cm, speed_threshold_cm_s, landing_speed_cm_s, c,
        jumps=np.zeros(len(r), bool)), jumps)
    if parts is not None:
        return parts
    rest = np.array(rest_heights if rest_heights is not None else resting_heights(rel), float)
    idx = _JOINTS.ravel()  # left ankle, left toe, right ankle, right toe
    h = rel[:, idx, 1] - np.tile(rest, 2)  # (F, 4) cm
    lowest = h.min(axis=1)
    above = h - lowest[:, None]  # height above the lowest foot joint, cm
    near = above < contact_height_cm
    if contacts is None:
        contacts = clean_contacts(near[:, [0, 2]] | near[:, [1, 3]], fps=fps)
    contacts = np.asarray(contacts, dtype=bool)
    ready = near & np.repeat(contacts, 2, axis=1)  # joints that may take the support
    step = foot_steps(rel)
    v_switch, v_land = speed_threshold_cm_s / fps, landing_speed_cm_s / fps
    hist = frames_at(FLIGHT_HISTORY, fps)

    F = len(rel)
    support, root_step = np.full(F, -1), np.zeros((F, 2))
    recent: list[np.ndarray] = []  # root steps of the last supported frames
    c = int(np.argmin(above[0]))  # locked joint (0..3), -1 in flight
    support[0] = idx[c]
    for t in range(1, F):
        v_root = np.mean(recent, axis=0) if recent else np.zeros(2)
        if c >= 0 and near[t, c]:  # keep, unless a joint planted with it is clearly lower
            moves_with = np.linalg.norm(step[t] - step[t, c], axis=1) < v_switch
            cand = ready[t] & moves_with & (above[t] < above[t, c] - hysteresis_cm)
        else:  # lift-off or flight: land on a ready joint that is still in the world
            still = np.linalg.norm(step[t] + v_root, axis=1) < v_land
            cand = ready[t] & (still if recent else True)
            c = -1
        if cand.any():
            c = int(np.flatnonzero(cand)[np.argmin(above[t, cand])])
        if c >= 0:
            support[t] = idx[c]
            root_step[t] = -step[t, c]
            recent = (recent + [root_step[t]])[-hist:]
        else:
            root_step[t] = v_root
    return support, root_step, lowest, contacts


def support_joints(joints_rel, fps, rest_heights=None, contact_height_cm=CONTACT_HEIGHT_CM,
                   hysteresis_cm=HYSTERESIS_CM, speed_threshold_cm_s=SPEED_THRESHOLD_CM_S,
                   landing_speed_cm_s=LANDING_SPEED_CM_S):
    """Locked foot joint per frame, from a pose-only clip (F, 20, 3) cm at ``fps``.

    Returns (support, lowest_h, contacts): support (F,) int, canonical index of the locked
    joint, -1 in flight; lowest_h (F,) cm, min_k of y_k - r_k (pelvis height = floor -
    lowest_h); contacts (F, 2) bool, cleaned (left, right) foot contacts from heights.
    """
    support, _, lowest, contacts = lock_state_machine(joints_rel, fps, rest_heights, contact_height_cm,
                                         hysteresis_cm, speed_threshold_cm_s, landing_speed_cm_s)
    return support, lowest, contacts


def foot_locking_v1(joints_rel, fps, floor=0.0, start=None, rest_heights=None,
                    contact_height_cm=CONTACT_HEIGHT_CM, hysteresis_cm=HYSTERESIS_CM,
                    speed_threshold_cm_s=SPEED_THRESHOLD_CM_S,
                    landing_speed_cm_s=LANDING_SPEED_CM_S) -> np.ndarray:
    """Root (pelvis) trajectory (F, 3) cm by the cm-threshold state machine of this module's doc
    (``--method foot-locking-v1``; the earlier ``foot-locking`` baseline, and the fusion's
    earlier lock, ``stride.prediction.fusion.fuse(..., lock="v1")``).  It breaks on several rigs
    (runaway flights: docs/results.md, "Baselines on every source"); :func:`foot_locking` is the
    baseline now.

    joints_rel: (F, 20, 3) cm, Y up, pelvis-relative in world orientation, at ``fps``
    (global joints work too: the pelvis is subtracted).  floor: floor height, cm.
    start: (3,) cm, horizontal start position (its Y is ignored: the height follows the
    floor rule); default the origin.  rest_heights: (ankle, toe) cm above the floor, default
    estimated (:func:`resting_heights`).  The other thresholds: see the module doc.
    """
    _, step, lowest, _ = lock_state_machine(joints_rel, fps, rest_heights, contact_height_cm,
                               hysteresis_cm, speed_threshold_cm_s, landing_speed_cm_s)
    return root_from_steps(step, lowest, floor, start)


def root_from_steps(step: np.ndarray, lowest: np.ndarray, floor: float = 0.0, start=None) -> np.ndarray:
    """Root (pelvis) trajectory (F, 3) cm of a lock: its horizontal root steps ``step`` (F, 2)
    cm/frame (row 0 zero) summed from ``start`` ((3,) cm, its Y ignored; default the origin), and
    the height that puts the lowest foot joint, ``lowest`` (F,) cm relative to the pelvis, on
    ``floor``."""
    root = np.empty((len(step), 3))
    start_xz = np.zeros(2) if start is None else np.asarray(start, float)[[0, 2]]
    root[:, [0, 2]] = start_xz + np.cumsum(step, axis=0)
    root[:, 1] = floor - lowest
    return root


def lowest_joint_locking(joints_rel, fps=100.0, floor=0.0, start=None) -> np.ndarray:
    """Root (pelvis) trajectory (F, 3) cm by lowest-joint locking, the simplest dead reckoning.

    Each frame t, the planted joint is the lowest of the four foot joints (ankles and toes), by
    height (Y) relative to the pelvis; the root moves opposite to that joint's horizontal
    motion since the previous frame, root_t = root_{t-1} - (rel_k,t - rel_k,t-1), so the joint
    stays still on the ground.  No thresholds, no resting heights, no hysteresis, no flight.
    Height: the lowest foot joint touches the floor, pelvis_y = floor - min_k rel_k,y (it reads
    low by that joint's own resting height, ~4 cm for a toe joint).  ``fps`` serves only to find
    where the pose jumps (no step there, :func:`stride.skeleton.body.pose_jumps`).

    joints_rel: (F, 20, 3) cm, Y up, pelvis-relative in world orientation (global joints
    work too: the pelvis is subtracted).  start: (3,) cm, horizontal start (its Y is ignored).
    """
    return root_from_steps(*lowest_joint_steps(joints_rel, fps), floor, start)


def by_segments(rel: np.ndarray, fps: float, leg: float | None, contacts, lock, jumps=None):
    """A lock run afresh on each stretch between pose jumps (:func:`stride.skeleton.body.pose_jumps`:
    a bind pose keyed at frame 0, a cut between takes), its outputs joined: ``lock(rel, contacts)``
    on each stretch (``contacts`` ``(F, 2)`` or ``None``); ``None`` when the pose never jumps (the
    caller runs the lock itself).  Each stretch starts with a zero root step and no history.
    ``jumps``: :func:`~stride.skeleton.body.pose_jumps` of ``rel`` if already known."""
    cuts = np.flatnonzero(pose_jumps(rel, fps, leg) if jumps is None else jumps)
    if len(cuts) == 0:
        return None
    edges = [0, *cuts.tolist(), len(rel)]
    parts = [lock(rel[a:b], None if contacts is None else np.asarray(contacts)[a:b]) for a, b in zip(edges, edges[1:])]
    return tuple(np.concatenate(x) for x in zip(*parts))


def foot_steps(rel: np.ndarray, joints=_JOINTS.ravel()) -> np.ndarray:
    """``(F, K, 2)`` cm/frame: the horizontal motion of ``joints`` (K canonical indices; default the
    four foot joints: left ankle, left toe, right ankle, right toe) relative to the pelvis since the
    previous frame (row 0 zero).  ``rel``: ``(F, 20, 3)`` cm, pelvis-relative."""
    xz = rel[:, joints][..., [0, 2]]
    return np.diff(xz, axis=0, prepend=xz[:1])


def lowest_joint_steps(joints_rel, fps: float = 100.0, leg: float | None = None,
                       jumps: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The root steps (F, 2) cm/frame (row 0 zero; zero where the pose jumps,
    :func:`stride.skeleton.body.pose_jumps`) of :func:`lowest_joint_locking` and the height (F,) cm of
    its planted joint relative to the pelvis (``leg``: for that test, default the clip's own;
    ``jumps``: its result if already known, ``Clip.jumps``)."""
    rel = np.asarray(joints_rel, float)
    rel = rel - rel[:, PELVIS:PELVIS + 1]
    feet = rel[:, _JOINTS.ravel()]  # (F, 4, 3)
    low = np.argmin(feet[:, :, 1], axis=1)  # planted joint per frame
    rows = np.arange(len(rel))
    step = -foot_steps(rel)[rows, low]
    step[pose_jumps(rel, fps, leg) if jumps is None else jumps] = 0.0
    return step, feet[rows, low, 1]


# ----------------------------------------------------------------------------------------
# The rig-relative lock: every threshold a fraction of the clip's own leg length,
# no assumed toe height, no hysteresis, and flights that end.

CONTACT_HEIGHT_LEG = 0.03  # 2.5 cm on an 85 cm leg
LANDING_SPEED_LEG_S = 1.2  # 100 cm/s on an 85 cm leg
ROOT_HISTORY_S = 0.05  # the root velocity is the mean step of the last 5 supported frames at 100 Hz
MAX_FLIGHT_S = 0.1  # flights are bridged for at most this long ...
MIN_STANCE_S = 0.2  # ... and only after this much support (a mis-read foot cannot start a runaway)


def foot_flat_offset(joints_rel) -> float:
    """Median height of the ankle above the toe joint of the lower foot, cm: the only resting
    height a pose-only clip measures (the foot-flat offset of :func:`resting_heights`)."""
    y = np.asarray(joints_rel, float)[:, _JOINTS, 1]
    lower = np.argmin(y.min(axis=2), axis=1)
    y_low = y[np.arange(len(y)), lower]
    return float(np.median(y_low[:, 0] - y_low[:, 1]))


def lock_relative(joints_rel, fps, contacts=None, contact_height=CONTACT_HEIGHT_LEG,
                  landing_speed=LANDING_SPEED_LEG_S, max_flight_s=MAX_FLIGHT_S, min_stance_s=MIN_STANCE_S,
                  history_s=ROOT_HISTORY_S, leg=None, jumps=None):
    """Rig-relative support: per frame, the foot joint near the floor that moves least in the world.

    1. Heights: h_toe = y_toe, h_ankle = y_ankle - the clip's foot-flat offset
       (:func:`foot_flat_offset`), pelvis-relative; the toe joint is taken to rest on the floor
       (no toe height is assumed), so the lowest h is the floor.
    2. Near: h within ``contact_height`` leg lengths (``leg``: default the clip's own, hip →
       knee → ankle) of the lowest; with ``contacts`` (F, 2) given (learned, for the fusion),
       only joints of feet in contact, when there are any.
    3. Support: among the near joints, the one whose world step, estimated as its relative step
       plus the mean root step of the last ``history_s`` of support, is smallest.  The root moves
       opposite to its horizontal relative motion (as in :func:`lock_state_machine`).
    4. Flight: when even that joint moves faster than ``landing_speed`` leg lengths per second
       after at least ``min_stance_s`` of support, the root keeps its recent velocity, for at
       most ``max_flight_s``; then the supporting joint is taken whatever its speed.
    5. Pose jumps (:func:`stride.skeleton.body.pose_jumps`; ``jumps``: its result if already known,
       ``Clip.jumps``): a bind pose or a cut; the lock starts again after each (:func:`by_segments`).

    Returns (support, root_step, lowest, contacts) like :func:`lock_state_machine` (support: canonical joint
    index, -1 in flight; root_step (F, 2) cm; lowest (F,) cm, min_k h_k; contacts (F, 2) bool:
    the given ones, or the feet with a near joint, cleaned).
    """
    rel = np.asarray(joints_rel, float)
    rel = rel - rel[:, PELVIS:PELVIS + 1]
    leg = float(leg_length(rel)) if leg is None else float(leg)
    parts = by_segments(rel, fps, leg, contacts, lambda r, c: lock_relative(
        r, fps, c, contact_height, landing_speed, max_flight_s, min_stance_s, history_s, leg,
        jumps=np.zeros(len(r), bool)), jumps)
    if parts is not None:
        return parts
    idx = _JOINTS.ravel()  # left ankle, left toe, right ankle, right toe
    h = rel[:, idx, 1] - np.tile([foot_flat_offset(rel), 0.0], 2)
    lowest = h.min(axis=1)
    near = (h - lowest[:, None]) < contact_height * leg
    if contacts is None:
        contacts = clean_contacts(near[:, [0, 2]] | near[:, [1, 3]], fps=fps)
    else:
        on = np.repeat(np.asarray(contacts, dtype=bool), 2, axis=1) & near
        near = np.where(on.any(axis=1, keepdims=True), on, near)
    contacts = np.asarray(contacts, dtype=bool)
    support, root_step = _supported(rel, h, near, fps, leg, landing_speed, max_flight_s, min_stance_s, history_s)
    return support, root_step, lowest, contacts


def _supported(rel: np.ndarray, h: np.ndarray, near: np.ndarray, fps: float, leg: float, landing_speed: float,
               max_flight_s: float, min_stance_s: float, history_s: float,
               joints: np.ndarray = _JOINTS.ravel()) -> tuple[np.ndarray, np.ndarray]:
    """The support and root steps of :func:`lock_relative` and :func:`lowest_joint_support`:
    :func:`_support_loop` over ``rel`` (F, 20, 3) cm, pelvis-relative, with the candidate joints
    ``joints`` (K,) canonical indices (default the four foot joints: left ankle, left toe, right
    ankle, right toe), of which ``near`` (F, K) bool may take the support, and the constants in leg
    lengths and seconds turned into cm and frames.  Returns the support as a canonical joint index
    (-1 in flight; at frame 0 the candidate whose height ``h`` (F, K) is lowest) and the root steps
    (F, 2) cm/frame."""
    support, root_step = _support_loop(foot_steps(rel, joints).tolist(), near.tolist(), landing_speed * leg / fps,
                                       max(1, round(history_s * fps)), round(max_flight_s * fps),
                                       round(min_stance_s * fps))
    support = np.where(support >= 0, joints[np.maximum(support, 0)], -1)
    support[0] = joints[int(np.argmin(h[0]))]
    return support, root_step


def _support_loop(step: list, near: list, v_land: float, hist: int, max_flight: int,
                  min_stance: int) -> tuple[np.ndarray, np.ndarray]:
    """The frame-by-frame part of :func:`lock_relative` (a hot path: the live fusion runs it on every
    window), in plain Python floats: ``step`` (F, K, 2) and ``near`` (F, K) as nested lists, for K
    candidate joints.  Returns the support as an index 0–(K-1) into them (-1 in flight; frame 0 is left
    to the caller) and the root steps (F, 2) cm/frame.  The arithmetic is numpy's for the same
    values (sums in order, √(x² + y²)), so the result is the same to the bit."""
    F = len(step)
    support, root_step = np.full(F, -1), np.zeros((F, 2))
    recent: deque[tuple[float, float]] = deque(maxlen=hist)  # root steps of the last supported frames
    flight, stance = 0, min_stance
    for t in range(1, F):
        vx = vy = 0.0
        if recent:
            for rx, ry in recent:
                vx += rx
                vy += ry
            vx, vy = vx / len(recent), vy / len(recent)
        best, k = math.inf, 0
        for j, (sx, sy) in enumerate(step[t]):
            if near[t][j]:
                ax, ay = sx + vx, sy + vy
                speed = math.sqrt(ax * ax + ay * ay)
                if speed < best:
                    best, k = speed, j
        if best > v_land and recent and flight < max_flight and (flight > 0 or stance >= min_stance):
            flight += 1
            root_step[t] = vx, vy
            continue
        stance = stance + 1 if flight == 0 else 1
        flight = 0
        support[t] = k
        root_step[t] = held = (-step[t][k][0], -step[t][k][1])
        recent.append(held)
    return support, root_step


STANDING_S = 0.3  # both feet down this long: standing (the fusion's STANDING_FRAMES is this at 100 Hz)
STANDING_SMOOTH_S = 0.05  # the ankles' speed against each other is a running mean over this long
STANDING_SPEED_LEG_S = 1.5
"""Leg lengths per second: the ankles move against each other slower than this while a body stands
(mean over 0.05 s).  A walk's swinging foot, near the floor by height for much of a slow stride on
some rigs, moves faster.  Chosen by leave one source out among 0.3-2 leg lengths/s and no speed
test (docs/results.md, "A standing lock for foot locking")."""


def standing_frames(rel: np.ndarray, support: np.ndarray, contacts: np.ndarray, fps: float, leg: float,
                    max_speed: float = STANDING_SPEED_LEG_S, min_s: float = STANDING_S) -> np.ndarray:
    """``(F,)`` bool: the frames of a standing body, from the pose alone: both feet in contact
    (``contacts`` ``(F, 2)``) with a support joint (``support`` ``(F,)``, -1 in flight: a lock's
    outputs), the two ankles moving against each other horizontally slower than ``max_speed`` leg
    lengths (``leg``, cm) per second, all for at least ``min_s`` seconds.  ``rel``: ``(F, 20, 3)``
    cm, pelvis-relative, at ``fps``."""
    apart = rel[:, LEFT_ANKLE, [0, 2]] - rel[:, RIGHT_ANKLE, [0, 2]]
    speed = np.linalg.norm(np.diff(apart, axis=0, prepend=apart[:1]), axis=1) * fps / leg
    k = max(1, round(STANDING_SMOOTH_S * fps))
    speed = np.convolve(speed, np.ones(k) / k, mode="same")
    return both_feet_down(support, contacts, max(1, round(min_s * fps)), where=speed < max_speed)


SUPPORT_LIMBS = (LEFT_KNEE, RIGHT_KNEE, LEFT_WRIST, RIGHT_WRIST, LEFT_ELBOW, RIGHT_ELBOW)
"""The joints besides the feet that can carry a body: kneeling, crawling, a hand or a forearm on the
floor, a fall, a cartwheel."""
LIMB_MARGIN_LEG = CONTACT_HEIGHT_LEG
"""A knee, wrist or elbow takes the support only where it is lower than every foot joint by more
than this (leg lengths; the lock's contact height, 2.5 cm on an 85 cm leg): a hand that brushes the
floor beside a planted foot leaves the support to the foot.  docs/results.md, "Clips on the ground"."""
LIMB_SPEED_LEG_S = 3.0
"""... and moves horizontally slower than this relative to the pelvis (leg lengths per second, about
2.5 m/s): a limb that carries the body moves against the pelvis at the body's speed over the floor
(under 2 leg lengths/s on 99.3 % of such frames of LAFAN1's full takes), a limb that whips round in
a flip or a kick much faster."""


def limb_candidates(rel: np.ndarray, leg: float, fps: float, limbs: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The joints that may carry the body and their heights, for the lowest-joint locks: the four foot
    joints and, with ``limbs``, :data:`SUPPORT_LIMBS`, counted :data:`LIMB_MARGIN_LEG` higher than
    they are, and not at all (infinitely high) where they move faster than :data:`LIMB_SPEED_LEG_S`
    relative to the pelvis.  ``rel``: (F, 20, 3) cm, pelvis-relative, at ``fps``; ``leg``: cm.
    Returns the candidates (K,) canonical indices and their heights (F, K) cm relative to the pelvis,
    margin included."""
    joints = np.array([*_JOINTS.ravel(), *(SUPPORT_LIMBS if limbs else ())])
    h = rel[:, joints, 1].copy()
    if limbs:
        speed = np.linalg.norm(foot_steps(rel, list(SUPPORT_LIMBS)), axis=2) * fps / leg
        h[:, _JOINTS.size:] = np.where(speed < LIMB_SPEED_LEG_S, h[:, _JOINTS.size:] + LIMB_MARGIN_LEG * leg, np.inf)
    return joints, h


def on_limbs(rel: np.ndarray, leg: float, fps: float) -> np.ndarray:
    """(F,) bool: the frames where a knee, wrist or elbow, not a foot, is the lowest joint of
    :func:`limb_candidates` (a body kneeling, crawling or on its hands).  ``rel``: (F, 20, 3) cm,
    pelvis-relative, at ``fps``; ``leg``: cm."""
    return np.argmin(limb_candidates(rel, leg, fps)[1], axis=1) >= _JOINTS.size  # past the four foot joints


def lowest_joint_support(joints_rel, fps, landing_speed=LANDING_SPEED_LEG_S, max_flight_s=MAX_FLIGHT_S,
                         min_stance_s=MIN_STANCE_S, history_s=ROOT_HISTORY_S, leg=None, jumps=None, limbs=True):
    """Lowest-joint locking whose flights end: the support of :func:`foot_locking`.

    1. Support: each frame, the lowest of the four foot joints by height relative to the pelvis
       (as :func:`lowest_joint_locking`: no resting heights, so on a flat foot the toe joint) and,
       with ``limbs``, of the knees, wrists and elbows where one is lower than every foot joint by
       :data:`LIMB_MARGIN_LEG` and does not swing (:func:`limb_candidates`); the root moves opposite
       to its horizontal relative motion.
    2. Flight: when that joint moves faster than ``landing_speed`` leg lengths per second in the
       world (its relative step plus the mean root step of the last ``history_s`` of support),
       after at least ``min_stance_s`` of support, the root keeps its recent velocity, for at
       most ``max_flight_s``: a running or jumping body's lowest foot swings in the air, and
       planting it would carry the root back.  The constants are :func:`lock_relative`'s.
    3. Pose jumps (:func:`stride.skeleton.body.pose_jumps`; ``jumps``: its result if already known):
       the lock starts again after each (:func:`by_segments`).

    joints_rel: (F, 20, 3) cm, Y up, pelvis-relative in world orientation (global joints work too:
    the pelvis is subtracted), at ``fps``; ``leg``: cm, default the clip's own.  Returns
    ``(support, root_step, lowest)``: support (F,) canonical joint index, -1 in flight; root_step
    (F, 2) cm/frame (row 0 zero); lowest (F,) cm, the height relative to the pelvis of the lowest
    candidate (a foot joint, or a limb joint where it is lower by the margin).
    """
    rel = np.asarray(joints_rel, float)
    rel = rel - rel[:, PELVIS:PELVIS + 1]
    leg = float(leg_length(rel)) if leg is None else float(leg)
    parts = by_segments(rel, fps, leg, None, lambda r, _: lowest_joint_support(
        r, fps, landing_speed, max_flight_s, min_stance_s, history_s, leg, np.zeros(len(r), bool), limbs), jumps)
    if parts is not None:
        return parts
    joints, h = limb_candidates(rel, leg, fps, limbs)
    low = np.argmin(h, axis=1)
    rows = np.arange(len(h))
    only = np.zeros(h.shape, dtype=bool)
    only[rows, low] = True
    support, root_step = _supported(rel, h, only, fps, leg, landing_speed, max_flight_s, min_stance_s, history_s,
                                    joints)
    return support, root_step, rel[rows, joints[low], 1]


def foot_locking(joints_rel, fps, floor=0.0, start=None, **kw) -> np.ndarray:
    """Root (pelvis) trajectory (F, 3) cm from a pose-only clip by foot locking (``--method
    foot-locking``): lowest-joint locking whose flights end, over the feet and, where they carry the
    body, the knees, wrists and elbows (:func:`lowest_joint_support`).

    Chosen by leave one source out over the rig-relative lock (:func:`foot_locking_v2`, the baseline
    until session 16) and the lowest joint by raw height with and without flights bridged:
    docs/results.md, "A stronger foot-locking baseline".  A standing body needs no lock of its own
    here: its lowest joint is what the fusion's standing lock plants too.

    joints_rel: (F, 20, 3) cm, Y up, pelvis-relative in world orientation, at ``fps`` (global
    joints work too: the pelvis is subtracted).  floor: floor height, cm.  start: (3,) cm,
    horizontal start position (its Y is ignored); default the origin.  Keyword arguments go to
    :func:`lowest_joint_support`.  Height: the supporting candidate (the lowest foot joint, or the
    limb joint that carries the body) on the floor, pelvis_y = floor - its rel_y (low by that joint's
    resting height, as :func:`lowest_joint_locking`).
    """
    _, step, lowest = lowest_joint_support(joints_rel, fps, **kw)
    return root_from_steps(step, lowest, floor, start)


def foot_locking_v2(joints_rel, fps, floor=0.0, start=None, standing_speed: float | None = STANDING_SPEED_LEG_S,
                    **kw) -> np.ndarray:
    """Root (pelvis) trajectory (F, 3) cm from a pose-only clip by the rig-relative lock
    (:func:`lock_relative`, the fusion's lock; ``--method foot-locking-v2``, the ``foot-locking``
    baseline of sessions 9–16, which :func:`foot_locking` beats on every source but the Xsens take:
    docs/results.md, "A stronger foot-locking baseline"); while the body stands
    (:func:`standing_frames` at ``standing_speed`` leg lengths/s; ``None``: off), the steps of the
    lowest foot joint (:func:`lowest_joint_steps`), as the fusion's standing lock takes them.

    joints_rel: (F, 20, 3) cm, Y up, pelvis-relative in world orientation, at ``fps``
    (global joints work too: the pelvis is subtracted).  floor: floor height, cm.  start: (3,)
    cm, horizontal start position (its Y is ignored); default the origin.  Keyword arguments go
    to :func:`lock_relative`.  Height: the lowest foot joint on the floor, the ankle counted from
    its foot-flat offset: pelvis_y = floor - min_k h_k.
    """
    check_positive_or_none("standing_speed", standing_speed, "a speed in leg lengths/s", "no standing lock")
    rel = np.asarray(joints_rel, float)
    rel = rel - rel[:, PELVIS:PELVIS + 1]
    if standing_speed is None:
        _, step, lowest, _ = lock_relative(rel, fps, **kw)
        return root_from_steps(step, lowest, floor, start)
    leg = float(leg_length(rel)) if kw.get("leg") is None else float(kw["leg"])
    jumps = pose_jumps(rel, fps, leg) if kw.get("jumps") is None else kw["jumps"]  # once, for both locks
    support, step, lowest, contacts = lock_relative(rel, fps, **{**kw, "leg": leg, "jumps": jumps})
    standing = standing_frames(rel, support, contacts, fps, leg, standing_speed)
    step = np.where(standing[:, None], lowest_joint_steps(rel, fps, leg, jumps)[0], step)
    return root_from_steps(step, lowest, floor, start)
