"""Contact + velocity fusion in the manner of TransPose (Yi et al. 2021), made rig-robust.

The network's velocity is reliable when the body is in distribution and during flight; a
planted foot is reliable on every rig (stance is rig-independent by nature).  Per frame:

1. **Contacts** come from the network's learned per-foot contact probability p when it has a
   contact head (``stride train --contacts``, trained on the reference contacts of the same
   split, :attr:`stride.nn.dataset.Cache.contacts`): a foot is down where p > 0.5 (cleaned like
   every contact label), with confidence c_t = clip((p − 0.5) / 0.4, 0, 1) (TransPose reaches
   full weight at p ≥ 0.9).  A network without one falls back to the pose-based support
   detection of foot locking (height above the lowest foot), c_t = 1.  The rig-relative lock of
   the ``foot-locking-v2`` baseline (:func:`stride.feet.footlock.lock_relative`: the foot joint near
   the floor, in leg lengths, that moves least in the world) picks the supporting foot and joint
   (``lock="v1"``: the earlier cm-threshold state machine,
   :func:`stride.feet.footlock.lock_state_machine`, kept for comparison; docs/results.md,
   "Baselines on every source").
2. **Lock step** d_lock: the root step that keeps the supporting foot still — its stillest
   point on the heel → toe line according to the network's velocity, speed-calibrated by the
   planted feet where they disagree by more than :data:`GUIDE_TOLERANCE` (:func:`still_point_steps`),
   or the lock's ankle/toe joint when ``still_point`` is off; while standing, the lowest foot
   joint of each frame (``standing_lock="lowest"``, as lowest-joint locking).
3. **Speed calibration**: the network's step is scaled by k_t, the ratio of the speed the
   planted feet measure to the network's over ±1 s of stance (:func:`speed_scale`).  A new rig
   or style makes the network run fast or slow; the feet do not care.
4. **Blend**: d_t = w_t · d_lock + (1 − w_t) · k_t · d_net with w_t = 1 while standing (both
   feet down ≥ 0.3 s: a standing body cannot creep; also where the network calls such a body
   airborne, :data:`STILL_STANDING`), w_stance · c_t in single stance, 0 in
   flight; w is smoothed over ``smooth_frames``.
5. **Flights** (no foot down, ≤ 0.5 s) are bridged ballistically: the CM's horizontal velocity
   is interpolated between take-off and landing (:func:`bridge_flight_steps`).
6. Heights come from the network with a **floor clamp**: the lowest foot joint may not go below
   the floor.
7. **Stance handover**: the further the network's steps leave the feet's over the whole clip (R of
   :func:`clip_disagreement`), the less it is trusted in stance: as R goes from r0 to r1
   (:data:`STANCE_HANDOVER`), the lock step moves from the network's still point to the lock's own
   joint, and the single-stance weight from ``stance_weight`` to 1.  With the **feet handover**
   (:data:`FEET_HANDOVER`) it also moves there, from a lower R on, when the planted feet say the body
   moves faster than the network does (log k of :func:`clip_speed_ratio`): feet that creep read
   short, so feet that read long are trusted.  On the same evidence the **feet confidence**
   (:data:`FEET_CONFIDENCE`) keeps c_t from falling below a floor: the network's contact
   probability is no better than its velocity on a source it has not seen.  The **direction check**
   (:data:`DIRECTION_CHECK`) raises c_t the same way, per frame, where the network heads tens of
   degrees away from planted feet that walk straight (:func:`direction_confidence`): the turns of
   a source it has not seen.
8. **Per-clip switch**: where R exceeds r0 of :data:`SWITCH`, the network has not seen this source
   and its contacts mislead too; the result hands over, up to R = r1, to the same fusion with the
   pose-based contacts at full stance weight (:func:`switch_weight`).  Live, R is the stream's so far.
9. **On the limbs** (:data:`LIMB_SUPPORT`): where a knee, wrist or elbow is lower than every foot
   joint and does not swing (:func:`stride.feet.footlock.on_limbs`: kneeling, crawling, a fall,
   hands on the floor), the root steps are those of the lowest-joint lock over the feet and limbs
   (:func:`stride.feet.footlock.lowest_joint_support`), whatever the network says: it learned its
   contacts on feet, and has seen little of bodies on the ground.
"""
from __future__ import annotations

import dataclasses
import inspect

import numpy as np

from stride.checks import check_positive_or_none, is_real
from stride.feet.contacts import bool_runs, both_feet_down, clean_contacts, frames_at
from stride.feet.footlock import (
    CONTACT_HEIGHT_CM,
    HYSTERESIS_CM,
    LANDING_SPEED_CM_S,
    SPEED_THRESHOLD_CM_S,
    STANDING_S,
    lock_relative,
    lock_state_machine,
    lowest_joint_steps,
    lowest_joint_support,
    on_limbs,
)
from stride.skeleton import LEFT_ANKLE, LEFT_TOE, RIGHT_ANKLE, RIGHT_TOE

STANCE_WEIGHT = 0.9
"""Default w during single stance (TransPose's upper clamp).  The settings below were chosen with
``scripts/fusion_sweep.py`` on 80 Bandai validation clips and the 7 other-rig clips that travel
≥ 1 m (docs/results.md: the table and what each setting costs).  With the Bandai-only ``unet`` the network alone
reaches 6.2 cm cumulative error at 5 m on the validation clips and the default fusion 10.8 cm, but
on the other rigs 11.8 % vs 3.0 % end drift (foot locking: 58.3 cm, 5.5 %); guiding the still
point by the speed-calibrated velocity instead ("calibrated") favours the rigs further (2.3 %)
at a Bandai cost (18.1 cm).  (That sweep ran with the v1 lock; the lock is now the rig-relative
one, :data:`LOCK`.)"""
FLIGHT_WEIGHT = 0.0  # flights are bridged (BRIDGE_FLIGHTS), not dead-reckoned from take-off
CALIBRATE_S = 1.0  # speed calibration window (±s); 0 off, < 0 the whole clip
LOCK_BIAS = 1.05
"""The feet's speed is read 5 % up: planted feet read the reference path short on every source (the
foot-locking path is 2.6–10 % shorter, median per source: feet creep and roll); chosen across
sources (docs/results.md, "Choosing the default across sources"): 9.8 → 6.6 cm after 5 m on the
Bandai test split, and a better mean of the leave-one-source-out drifts."""
TOLERANCE = 0.0
STILL_POINT = "calibrated"
"""Lock the stillest point of the supporting foot as the network's velocity, speed-calibrated by the
planted feet, sees it (``"network"``: uncalibrated; ``None``: the lock's joint)."""
GUIDE_TOLERANCE = 0.02
"""With ``still_point="calibrated"``: the tolerance τ (in log k, :func:`speed_scale`) of the speed
calibration of the velocity that places the still point.  Chosen across sources (docs/results.md,
"Choosing the default across sources"; the Bandai-only sweep behind :data:`STANCE_WEIGHT` had found
the calibrated guide costly in distribution, without a tolerance and with the earlier lock): Bandai
held out 4.3 → 3.2 %, the mean of the source means 5.54 → 5.28 %, the Bandai test split 6.61 →
6.91 cm after 5 m (τ = 0: 7.78 cm, past issue 13's 7 cm)."""
BRIDGE_FLIGHTS = True
SMOOTH_FRAMES = 5  # at 100 Hz
STANDING_FRAMES = round(STANDING_S * 100)  # 30: both feet down this long (at 100 Hz): standing, the feet alone decide
CONFIDENT = (0.5, 0.9)  # contact probability giving confidence 0 and 1
LOCK = "relative"
"""Which foot lock gives the support joint, the lock step and the standing detection:
``"relative"`` (:func:`stride.feet.footlock.lock_relative`, the ``foot-locking-v2`` baseline) or
``"v1"`` (:func:`stride.feet.footlock.lock_state_machine`, the ``foot-locking-v1`` baseline and the
fusion's lock before the comparison on every source, docs/results.md "Baselines on
every source")."""
LOCKS = ("relative", "v1")
STANDING_LOCK = "lowest"
"""What holds a standing body (both feet down ≥ 0.3 s): ``"lock"``, the lock's own support joint,
or ``"lowest"``, the lowest foot joint of each frame (:func:`stride.feet.footlock.lowest_joint_steps`)."""
STANDING_LOCKS = ("lock", "lowest")
DISTRUST = None
"""``(r0, r1)`` of :func:`disagreement_confidence` (``None``: off)."""
SWITCH = (0.8, 1.2)
"""``(r0, r1)``: as the clip's disagreement R (:func:`clip_disagreement`) goes from r0 to r1, the fusion
hands over from the learned contacts to the pose-based ones at full stance weight
(:func:`switch_weight`; ``None``: never).  Chosen across sources by leave one source out, on networks
trained without the Xsens take (docs/results.md, "The per-clip switch"): the mean drift of the
held-out sources 5.85 → 5.61 % (CMU-on-CC 8.2 → 6.9 %, nearly all of the gain), the Bandai test
split unchanged (6.7 cm after 5 m with the default network)."""

STANCE_HANDOVER = (0.25, 0.65)
"""``(r0, r1)``: as the clip's disagreement R goes from r0 to r1, single stance hands over from the
network to the feet (μ = :func:`switch_weight` (R, ``(r0, r1)``)): the lock step is (1 − μ) · the
network's still point + μ · the lock joint's step, and w = ((1 − μ) · stance_weight + μ) · c.
``None``: μ = 0.  Chosen with the switch by leave one source out (docs/results.md, "The stance
handover"): the clips ending more than 1 point beyond lowest-joint locking 45 → 33 of 240, the mean
of the held-out sources 5.61 → 5.58 %, the Bandai test split 6.72 → 6.61 cm after 5 m."""

STILL_STANDING = 40.0
"""cm/s: where the network calls a flight but the pose has both feet down for ``STANDING_FRAMES`` and
the network moves slower than this, the body stands (:func:`still_standing_frames`); ``None``: off.
Chosen by leave one source out among 10, 20 and 40 cm/s (docs/results.md, "A standing body the
network calls airborne"): the
clips under 1 m ending beyond lowest-joint locking + 0.5 cm 1 → 0 of 44 (the Bandai wave clip, held
out, 2.0 → 0.26 cm; lowest-joint 0.04 cm), every source's mean drift the same or better (20 cm/s: the
same to 0.01)."""

FEET_HANDOVER = (0.15, 0.35, -0.05, 0.0)
"""``(r0, r1, k0, k1)``: a second trigger of the stance handover, on how fast the planted feet say the
body moves.  μ = max(μ of :data:`STANCE_HANDOVER`, ramp(R; r0, r1) · ramp(log k; k0, k1)), where log k
is the clip's log ratio of the feet's speed to the network's in stance (:func:`clip_speed_ratio`):
planted feet that read *faster* than the network do not creep (creeping feet read short), so a network
that runs slow on them hands over sooner.  ``None``: off.  Chosen across sources by leave one source
out among nine ramps (docs/results.md, "The feet handover"): the clips ending more than 1 point beyond
lowest-joint locking 37 → 25 of 240 (LAFAN1 24 → 14), the mean of the source means 5.35 → 5.32 %
(held out, chosen without the source: 5.36 %), the Bandai test split 6.91 → 6.92 cm after 5 m."""

FEET_CONFIDENCE = (0.25, 0.45, 0.0, 0.2)
"""``(r0, r1, k0, k1)``: on the same evidence as :data:`FEET_HANDOVER` (the network far from the feet,
R, and slower than they are, log k), the confidence c_t in a supporting foot is at least ν =
ramp(R; r0, r1) · ramp(log k; k0, k1) (:func:`feet_weight`): a network that has not seen the source
runs slow on feet that hold, and its own contact probability, which gates the feet's share, is no
better there than its velocity; where it calls a false flight (both p < 0.5 on a planted foot), the
feet still get ν.  ``None``: off.  Chosen across sources by leave one source out among fifteen ramps
(docs/results.md, "The network's contact confidence on a source it has not seen"): the mean of the
source means 5.32 → 5.23 % (held out, chosen without the source: 5.29 %), LAFAN1 2.22 → 1.95 %, the
clips ending more than 1 point beyond lowest-joint locking 25 → 21 of 240, the Bandai test split
6.92 cm after 5 m either way."""
DIRECTION_CHECK = (0.5, 20.0, 40.0, 0.5, 0.8)
"""``(window_s, deg0, deg1, straight0, straight1)`` of :func:`direction_confidence`: where the network
heads 20–40° or more away from planted feet that walk at least half straight over ±0.5 s, c_t is at
least the confidence it gives; ``None``: off.  Chosen across sources by leave one source out among
eighteen settings (docs/results.md, "The direction check"): the clips ending more than 1 point beyond
lowest-joint locking 21 → 19 of 240 (LAFAN1's sharp turns: `fight1_subject3_walk` 7.95 → 4.32 %),
LAFAN1 1.95 → 1.90 %, the mean of the source means 5.23 → 5.22 %, no source worse, the Bandai test
split 6.92 cm after 5 m either way."""
LIMB_SUPPORT = True
"""Where a knee, wrist or elbow carries the body (:func:`stride.feet.footlock.on_limbs`), the root
steps of the lowest-joint lock over the feet and limbs replace the fusion's (:func:`rest_on_limbs`);
``False``: off.  No frame of the five sources' clips of the leave-one-source-out table rests on a limb
but a few of one CMU-on-CC clip (`001_14`, 15.71 → 15.85 % of the path; no source mean moves by
0.01); on 399 ten-second pieces of LAFAN1's full takes (falls, ground work, dance; the network held
out from LAFAN1) the mean end drift goes 9.02 → 5.89 % of the path, and the clips more than 1 point
beyond lowest-joint locking 75 → 54 (docs/results.md, "Clips on the ground")."""
SHORT_PATH_CM = 100.0  # a clip travelling less has too little path for R to judge the network by (describe_decisions)
DIRECTION_MIN_CM = 5.0  # the feet must move this far within the window for their direction to count


def window_sums(x: np.ndarray, half: int) -> np.ndarray:
    """Sum of ``x`` ``(F,)`` or ``(F, k)`` over frames t - half .. t + half (cut at the ends)."""
    c = np.concatenate([np.zeros((1,) + x.shape[1:]), np.cumsum(x, axis=0)])
    t = np.arange(len(x))
    return c[np.minimum(t + half + 1, len(x))] - c[np.maximum(t - half, 0)]


def _ramp(x, x0: float, x1: float):
    """0 up to ``x0``, 1 from ``x1``, linear between (``x`` a number or an array)."""
    return np.clip((x - x0) / max(x1 - x0, 1e-9), 0.0, 1.0)


def speed_scale(lock_step: np.ndarray, net_step: np.ndarray, weight: np.ndarray, fps: float,
                window_s: float | None, bias: float = 1.0, prior_cm: float = 20.0,
                limits: tuple[float, float] = (0.5, 2.0), tolerance: float = 0.0) -> np.ndarray:
    """Per-frame factor k_t that brings the network's speed to the speed the planted feet measure.

    k_t = (Σ w_s |d_lock,s| · bias + P) / (Σ w_s |d_net,s| + P) over the frames s within
    ``window_s`` of t (the whole clip when ``None``), where w is the stance confidence and P =
    ``prior_cm`` pulls k to 1 where the feet have measured little; clipped to ``limits``.
    ``tolerance`` τ: disagreements within ±τ (in log k) are left alone and larger ones are
    corrected only beyond it (log k ← sign · max(|log k| − τ, 0)): the feet themselves under-read
    the speed by a few per cent (planted mocap feet creep, heels roll), which must not slow a
    network that is right.

    Args:
        lock_step, net_step: ``(F, 2)`` horizontal root steps, cm/frame.
        weight: ``(F,)`` stance confidence in [0, 1] (0 in flight).
    Returns:
        ``(F,)`` factors.
    """
    num = np.linalg.norm(lock_step, axis=1) * weight * bias
    den = np.linalg.norm(net_step, axis=1) * weight
    if window_s is None:
        num, den = np.full(len(num), num.sum()), np.full(len(den), den.sum())
    else:
        k = max(1, round(window_s * fps))
        num, den = window_sums(num, k), window_sums(den, k)
    log_k = np.log(np.clip((num + prior_cm) / (den + prior_cm), *limits))
    return np.exp(np.sign(log_k) * np.maximum(np.abs(log_k) - tolerance, 0.0))


def track_disagreement(net: np.ndarray, lock: np.ndarray, lock_cm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per step t → t + 1, ``(off, path)`` ``(F − 1,)`` cm: |Δnet − Δlock| and |Δlock_cm|, for
    horizontal tracks ``(F, 2)`` cm of the network and of foot locking (the same point of the body
    in both, pelvis or CM) and the foot-locking CM."""
    off = np.linalg.norm(np.diff(net, axis=0) - np.diff(lock, axis=0), axis=1)
    return off, np.linalg.norm(np.diff(lock_cm, axis=0), axis=1)


def disagreement_steps(traj, pose_lock=None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`track_disagreement` of a trajectory's pelvis and the pelvis of the rig-relative lock
    (:func:`stride.feet.footlock.lock_relative`: foot locking without its standing lock) on the pose
    alone.  :func:`clip_disagreement` is Σ off / Σ path; a stream adds them up as it goes.
    ``pose_lock``: that lock's :func:`foot_support` (``learned=False``) if already computed."""
    clip = traj.clip
    if pose_lock is None:
        pose_lock = foot_support(traj, learned=False)
    lock = np.cumsum(pose_lock[1], axis=0)  # the foot-locking pelvis, from the origin (row 0 steps 0)
    return track_disagreement(traj.pelvis[:, [0, 2]], lock, lock + clip.com_offset[:, [0, 2]])


def clip_disagreement(traj, pose_lock=None) -> float:
    """How far the network's path leaves the feet's over a whole clip, R = Σ off / Σ path of
    :func:`disagreement_steps` (``pose_lock``: as there).  In distribution a network's long clips
    stay below ~0.4; a network on a source it never saw often goes above (docs/results.md, "The
    per-clip switch")."""
    off, path = disagreement_steps(traj, pose_lock)
    return float(off.sum() / max(path.sum(), 1e-6))


def pelvis_steps(traj) -> np.ndarray:
    """``(F, 2)`` cm/frame: the trajectory's horizontal pelvis step into each frame (0 into frame 0)."""
    return np.diff(traj.pelvis[:, [0, 2]], axis=0, prepend=traj.pelvis[:1, [0, 2]])


def speed_steps(traj, pose_lock=None) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, ``(feet, net)`` ``(F,)`` cm: the length of the horizontal root step the pose-based
    foot lock (:func:`foot_support`, ``learned=False``; ``pose_lock`` if already computed) takes and of
    the network's pelvis step, where the lock has a support (0 in flight).  :func:`clip_speed_ratio`
    is their log ratio over a clip; a stream adds them up as it goes."""
    if pose_lock is None:
        pose_lock = foot_support(traj, learned=False)
    support, lock_step = pose_lock[0], pose_lock[1]
    net = pelvis_steps(traj)
    stance = support >= 0
    return np.linalg.norm(lock_step, axis=1) * stance, np.linalg.norm(net, axis=1) * stance


def speed_ratio(feet: float, net: float, prior_cm: float = 20.0) -> float:
    """log k = log((feet + P) / (net + P)) of summed step lengths (cm, :func:`speed_steps`); P =
    ``prior_cm`` keeps it near 0 where the feet have measured little."""
    return float(np.log((feet + prior_cm) / (net + prior_cm)))


def clip_speed_ratio(traj, pose_lock=None) -> float:
    """log k of a whole clip: how much faster (> 0) or slower the planted feet say the body moves than
    the network does (:func:`speed_steps`, :func:`speed_ratio`)."""
    feet, net = speed_steps(traj, pose_lock)
    return speed_ratio(feet.sum(), net.sum())


def still_standing_frames(traj, pose_lock, max_speed_cm_s: float, standing_frames: int = STANDING_FRAMES) -> np.ndarray:
    """``(F,)`` bool: within the runs of at least ``standing_frames`` (at 100 Hz) where the pose-based
    lock (``pose_lock``, :func:`foot_support` with ``learned=False``) has both feet down and a support
    and the network's horizontal pelvis speed is below ``max_speed_cm_s``, the frames where the
    network's learned contacts (if any) have neither foot down.  A network held out from a source can
    call a standing body airborne and let it creep; the pose and the network's own slowness say it
    stands."""
    support, _, _, contacts = pose_lock
    clip = traj.clip
    net = pelvis_steps(traj)
    slow = np.linalg.norm(net, axis=1) * clip.fps < max_speed_cm_s
    still = both_feet_down(support, contacts, frames_at(standing_frames, clip.fps), where=slow)
    if traj.contact_prob is None:
        return still
    return still & (traj.contact_prob <= 0.5).all(axis=1)  # only where the network calls it a flight


def direction_confidence(lock_step: np.ndarray, support: np.ndarray, net_step: np.ndarray, fps: float,
                         window_s: float, deg0: float, deg1: float, straight0: float, straight1: float) -> np.ndarray:
    """Per-frame confidence (F,) in the feet where the network heads elsewhere than they do.

    Over the supported frames within ``window_s`` of t, let D_lock and D_net be the sums of the
    lock's and the network's root steps: the confidence is ramp(angle(D_net, D_lock); ``deg0``,
    ``deg1``) · ramp(|D_lock| / Σ |d_lock|; ``straight0``, ``straight1``), and 0 where |D_lock| is
    under :data:`DIRECTION_MIN_CM`.  Planted feet that walk straight know the direction of travel on
    any rig; a network that turns away from them by tens of degrees is lost (the turns of a source it
    has not seen), while a network in its own distribution heads where they do, even where the feet
    creep.  Feet that zigzag (spins, pivots, shuffling) are not trusted on direction.

    Args:
        lock_step, net_step: ``(F, 2)`` horizontal root steps, cm/frame.
        support: ``(F,)`` supporting joint of the lock, -1 in flight.
    """
    _check_direction((window_s, deg0, deg1, straight0, straight1))
    half = max(1, round(window_s * fps))
    stance = (support >= 0).astype(float)
    a = window_sums(stance[:, None] * lock_step, half)
    b = window_sums(stance[:, None] * net_step, half)
    angle = np.degrees(np.abs(np.arctan2(b[:, 0] * a[:, 1] - b[:, 1] * a[:, 0], (a * b).sum(axis=1))))
    moved = np.linalg.norm(a, axis=1)
    straight = moved / np.maximum(window_sums(stance * np.linalg.norm(lock_step, axis=1), half), 1e-9)
    return np.where(moved > DIRECTION_MIN_CM, _ramp(angle, deg0, deg1) * _ramp(straight, straight0, straight1), 0.0)


def feet_weight(disagreement: float, feet_speed: float, ramp, name: str = "feet_handover") -> float:
    """ramp(R; r0, r1) · ramp(log k; k0, k1) in [0, 1] for ``ramp`` = ``(r0, r1, k0, k1)``: how far
    the network is from the planted feet (R, :func:`clip_disagreement`) and how much faster than the
    network they say the body moves (``feet_speed``, log k of :func:`clip_speed_ratio`).  ``name`` is
    the setting a bad ramp is reported as."""
    if np.isscalar(ramp) or len(ramp) != 4:
        raise ValueError(f"{name} must be (r0, r1, k0, k1), got {ramp!r}")
    r0, r1, k0, k1 = ramp
    return switch_weight(disagreement, (r0, r1), name) * switch_weight(feet_speed, (k0, k1), name)


def handover_weight(disagreement: float, stance_handover, feet_handover=None, feet_speed: float | None = None) -> float:
    """μ of the stance handover: :func:`switch_weight` of R on ``stance_handover`` and, with
    ``feet_handover`` ``(r0, r1, k0, k1)`` (:data:`FEET_HANDOVER`), at least :func:`feet_weight`,
    ``feet_speed`` being log k (:func:`clip_speed_ratio`)."""
    mu = switch_weight(disagreement, stance_handover, "stance_handover")
    if feet_handover is None:
        return mu
    return max(mu, feet_weight(disagreement, feet_speed, feet_handover))


def switch_weight(disagreement: float, switch: float | tuple[float, float] | None, name: str = "switch") -> float:
    """λ in [0, 1], the share of the pose-contact fusion: 0 up to r0, 1 from r1, linear between
    (``switch`` = (r0, r1); a number τ is the hard switch (τ, τ): 1 only above τ).  The stance
    handover's μ is the same ramp; ``name`` is the setting a bad ramp is reported as."""
    if switch is None:
        return 0.0
    r0, r1 = (switch, switch) if np.isscalar(switch) else switch
    if r1 < r0:
        raise ValueError(f"{name} must be (r0, r1) with r0 <= r1, got {switch!r}")
    if disagreement <= r0:
        return 0.0
    return 1.0 if disagreement >= r1 else float((disagreement - r0) / (r1 - r0))


def disagreement_confidence(net_step: np.ndarray, lock_step: np.ndarray, stance: np.ndarray, fps: float,
                            r0: float, r1: float, window_s: float = 1.0, prior_cm: float = 20.0) -> np.ndarray:
    """Per-frame confidence (F,) in the feet from how much the network disagrees with them.

    R_t = Σ |d_net − d_lock| / (Σ |d_lock| + P) over the stance frames within ``window_s`` of t
    (P = ``prior_cm`` keeps R small where the feet have measured little); the confidence is
    (R − r0) / (r1 − r0) clipped to [0, 1].  A network in its own distribution follows the feet to
    a few tenths of their step; on a source it never saw its steps can point elsewhere, and its
    learned contacts are then no guide either.

    Args:
        net_step, lock_step: ``(F, 2)`` horizontal root steps, cm/frame.  stance: ``(F,)`` bool.
    """
    k = max(1, round(window_s * fps))
    off = window_sums(np.linalg.norm(net_step - lock_step, axis=1) * stance, k)
    ref = window_sums(np.linalg.norm(lock_step, axis=1) * stance, k)
    return _ramp(off / (ref + prior_cm), r0, r1)


def still_point_steps(rel: np.ndarray, support: np.ndarray, net_step: np.ndarray,
                      alpha_max: float = 1.4) -> np.ndarray:
    """Root steps that keep the stillest point of the supporting foot in place.

    For the foot holding the support at frame t, points p(α) = ankle + α (toe − ankle),
    α ∈ [0, ``alpha_max``], cover heel to toe tip; the network's root step plus a point's
    relative step is that point's world step, and the α minimising its length (closed form,
    clipped) is the point the foot rolls over.  Returns ``(F, 2)`` cm/frame (``-Δp(α*)``).

    Args:
        rel: ``(F, 20, 3)`` joints minus the pelvis, cm.
        support: ``(F,)`` supporting canonical joint (-1: none); only its foot is used.
        net_step: ``(F, 2)`` the network's horizontal root steps, cm/frame.
    """
    left = np.isin(support, (LEFT_ANKLE, LEFT_TOE))[:, None]
    d = np.diff(rel[..., [0, 2]], axis=0, prepend=rel[:1, :, [0, 2]])  # (F, 20, 2) relative steps
    d_ankle = np.where(left, d[:, LEFT_ANKLE], d[:, RIGHT_ANKLE])
    d_toe = np.where(left, d[:, LEFT_TOE], d[:, RIGHT_TOE])
    a, b = net_step + d_ankle, d_toe - d_ankle
    alpha = np.clip(-(a * b).sum(axis=1) / np.maximum((b * b).sum(axis=1), 1e-12), 0.0, alpha_max)
    return -(d_ankle + alpha[:, None] * b)


def bridge_flight_steps(step: np.ndarray, flight: np.ndarray, com_offset: np.ndarray, fps: float,
                        edge_frames: int = 5, max_flight_s: float = 0.5) -> np.ndarray:
    """Pelvis steps ``(F, 2)`` with every flight replaced by a ballistic bridge.

    A flight is a run of ``flight`` frames with support on both sides, at most ``max_flight_s``
    long.  Its CM steps (pelvis step + change of the pose's CM offset) become the linear
    interpolation between the mean CM step of the ``edge_frames`` frames before take-off and
    after landing; the pelvis keeps moving relative to the CM as the pose says.

    Args:
        step: ``(F, 2)`` pelvis steps, cm/frame.  flight: ``(F,)`` bool.
        com_offset: ``(F, 2)`` horizontal CM minus pelvis of the pose, cm.
    """
    out = step.copy()
    d_off = np.diff(com_offset, axis=0, prepend=com_offset[:1])
    cm_step = step + d_off
    starts, lens, vals = bool_runs(flight)
    e = frames_at(edge_frames, fps)
    for a, n, v in zip(starts, lens, vals):
        b = a + n
        if not v or a < e or b + e > len(step) or n > max_flight_s * fps:
            continue
        before, after = cm_step[a - e:a].mean(axis=0), cm_step[b:b + e].mean(axis=0)
        t = (np.arange(n) + 1.0) / (n + 1.0)
        out[a:b] = before + t[:, None] * (after - before) - d_off[a:b]
    return out


def foot_support(traj, learned: bool = True, lock: str = LOCK):
    """The foot lock (:data:`LOCK`) on a trajectory's clip, fed its learned contacts.

    Contacts: ``traj.contact_prob`` > 0.5, cleaned, when ``learned`` and the network has a
    contact head; else the lock's own height-based contacts.  ``lock``: ``"relative"``
    (:func:`stride.feet.footlock.lock_relative`) or ``"v1"``
    (:func:`stride.feet.footlock.lock_state_machine` with its default thresholds).
    Returns ``(support, lock_step, lowest, contacts)``: support (F,) canonical joint or -1 in
    flight, lock_step (F, 2) cm/frame, lowest (F,) cm (pelvis height = floor - lowest), contacts (F, 2).
    """
    if lock not in LOCKS:
        raise ValueError(f"lock must be one of {', '.join(map(repr, LOCKS))}, got {lock!r}")
    clip = traj.clip
    prob = traj.contact_prob if learned else None
    contacts = None if prob is None else clean_contacts(prob > 0.5, fps=clip.fps)
    rel = clip.joints - clip.joints[:, :1]
    if lock == "relative":
        return lock_relative(rel, clip.fps, contacts=contacts, leg=clip.leg, jumps=clip.jumps)
    return lock_state_machine(rel, clip.fps, None, CONTACT_HEIGHT_CM, HYSTERESIS_CM,
                              SPEED_THRESHOLD_CM_S, LANDING_SPEED_CM_S, contacts=contacts, jumps=clip.jumps)


def fuse(traj, stance_weight: float = STANCE_WEIGHT, flight_weight: float = FLIGHT_WEIGHT,
         smooth_frames: int = SMOOTH_FRAMES, standing_frames: int = STANDING_FRAMES, learned: bool = True,
         calibrate_s: float | None = CALIBRATE_S, lock_bias: float = LOCK_BIAS, tolerance: float = TOLERANCE,
         still_point: str | None = STILL_POINT, guide_tolerance: float = GUIDE_TOLERANCE,
         bridge_flights: bool = BRIDGE_FLIGHTS, lock: str = LOCK, standing_lock: str = STANDING_LOCK,
         distrust: tuple[float, float] | None = DISTRUST,
         switch: float | tuple[float, float] | None = SWITCH, disagreement: float | None = None,
         pose_lock=None, stance_handover: tuple[float, float] | None = STANCE_HANDOVER,
         feet_handover: tuple[float, float, float, float] | None = FEET_HANDOVER, feet_speed: float | None = None,
         still_standing: float | None = STILL_STANDING,
         feet_confidence: tuple[float, float, float, float] | None = FEET_CONFIDENCE,
         direction_check: tuple[float, float, float, float, float] | None = DIRECTION_CHECK,
         limb_support: bool = LIMB_SUPPORT):
    """Blend a network :class:`~stride.prediction.core.Trajectory` with foot locking.

    Args:
        stance_weight: w while one foot joint is locked (clamped to [0, 1]).
        flight_weight: w while no foot is down (clamped to [0, 1]); there ``d_lock`` is the
            mean root step of the last 0.1 s of support (the horizontal momentum of take-off).
        standing_frames: where both feet have been down at least this long (100 Hz frames),
            the body is standing and w = 1: a body standing still cannot creep.
        learned: use the trajectory's learned contact probabilities when it has them
            (``traj.contact_prob``); ``False`` forces the pose-based contacts.
        still_point: lock, instead of the lock's ankle or toe joint, the point of the
            supporting foot (on the ankle → toe line, up to 1.4 × beyond the ankle) that moves
            least in the world (:func:`still_point_steps`) according to the network's velocity
            (``"network"``) or to its speed-calibrated velocity (``"calibrated"``); ``None``: off.
        guide_tolerance: with ``"calibrated"``, the calibration of that velocity leaves speeds
            within ±τ (in log k) of the feet's alone (:func:`speed_scale`'s ``tolerance``): a
            network that knows the source is not corrected for the few per cent its planted feet
            creep (:data:`GUIDE_TOLERANCE`).
        bridge_flights: in flight (no foot down, at most 0.5 s) the centre of mass moves
            ballistically, its horizontal velocity constant: replace the steps of each flight
            by the CM velocity interpolated between the 5 fused frames before take-off and
            after landing (:func:`bridge_flight_steps`).
        lock: the foot lock giving the supporting joint, the lock step and (with the contacts)
            the standing detection (:func:`foot_support`): ``"relative"`` (default, the
            rig-relative lock of ``foot-locking-v2``) or ``"v1"`` (the cm-threshold state machine of
            ``foot-locking-v1``, the earlier default, for comparison).
        standing_lock: while standing, the root steps of the lock's support joint (``"lock"``)
            or of the lowest foot joint (``"lowest"``, :data:`STANDING_LOCK`).
        distrust: ``(r0, r1)`` or ``(r0, r1, window_s)``: in stance, the confidence in the feet
            rises from the learned one to 1 as the network's disagreement with the planted feet (:func:`disagreement_confidence`)
            goes from r0 to r1; ``None``: the learned confidence alone.
        switch: ``(r0, r1)`` (:data:`SWITCH`) or a hard threshold τ: with the learned contacts, the
            result is (1 − λ) · this fusion + λ · the fusion with the pose-based contacts at full
            stance weight (``learned=False, stance_weight=1``), λ = :func:`switch_weight` of the
            disagreement R: a network far from the feet has not seen this source, and its
            contacts mislead.  ``None``: λ = 0.
        disagreement: R to decide on (the switch and the stance handover); default
            :func:`clip_disagreement` of ``traj`` (the whole clip).  The live fusion passes the
            stream's R so far.
        pose_lock: :func:`foot_support` of ``traj`` with ``learned=False`` if already computed
            (the live fusion's R needs it too); it serves R and, with ``lock="relative"``, the
            pose-contact fusion, so the lock runs once.
        stance_handover: ``(r0, r1)`` (:data:`STANCE_HANDOVER`): as R goes from r0 to r1, single
            stance moves from the network's still point and ``stance_weight`` to the lock's joint
            and full weight, in both fusions the switch blends; ``None``: off.
        feet_handover: ``(r0, r1, k0, k1)`` (:data:`FEET_HANDOVER`): the handover also moves to the
            feet as R goes from r0 to r1 *and* log k, the feet's speed over the network's, from k0 to
            k1 (:func:`handover_weight`); ``None``: off.
        feet_speed: log k to decide on; default :func:`clip_speed_ratio` of ``traj`` (the whole
            clip).  The live fusion passes the stream's so far.
        still_standing: cm/s (:data:`STILL_STANDING`): the body is also standing where the network
            calls a flight (both learned contacts ≤ 0.5) inside a run of ``standing_frames`` where the
            pose-based contacts have both feet down and the network moves the pelvis slower than
            this (:func:`still_standing_frames`); ``None``: off.
        feet_confidence: ``(r0, r1, k0, k1)`` (:data:`FEET_CONFIDENCE`): with the learned contacts,
            the confidence c_t in a supporting foot is at least :func:`feet_weight` of R and log k on
            this ramp; ``None``: off.
        direction_check: ``(window_s, deg0, deg1, straight0, straight1)`` (:data:`DIRECTION_CHECK`):
            with the learned contacts, c_t is also at least :func:`direction_confidence` of the
            pose-based lock and the network's steps; ``None``: off.
        limb_support: where a knee, wrist or elbow carries the body, the root steps of the
            lowest-joint lock over the feet and limbs (:func:`rest_on_limbs`, :data:`LIMB_SUPPORT`).
    Returns a new Trajectory (pelvis and CM replaced; uncertainty and contacts kept), whose
    ``fusion`` holds what was decided on this clip: ``disagreement`` (R), ``feet_speed`` (log k),
    ``switch`` (λ), ``handover`` (μ), ``feet_confidence`` (ν) and ``on_limbs`` (the share of frames
    a knee, wrist or elbow carried, with ``limb_support``); ``None`` for what was not needed
    (:func:`describe_decisions` says it in words).
    """
    _check_settings(standing_lock, still_standing, direction_check)
    settings = dict(stance_weight=stance_weight, flight_weight=flight_weight, smooth_frames=smooth_frames,
                    standing_frames=standing_frames, learned=learned, calibrate_s=calibrate_s, lock_bias=lock_bias,
                    tolerance=tolerance, still_point=still_point, guide_tolerance=guide_tolerance,
                    bridge_flights=bridge_flights, lock=lock, standing_lock=standing_lock, distrust=distrust)
    own_contacts = learned and traj.contact_prob is not None
    switching = switch is not None and own_contacts
    checking = direction_check is not None and own_contacts
    need_r = disagreement is None and (switching or stance_handover is not None or feet_handover is not None
                                       or feet_confidence is not None)
    need_k = (feet_handover is not None or feet_confidence is not None) and feet_speed is None
    if (need_r or need_k or still_standing is not None or checking) and pose_lock is None:
        pose_lock = foot_support(traj, learned=False)
    if still_standing is not None:
        settings["also_standing"] = still_standing_frames(traj, pose_lock, still_standing, standing_frames)
    if need_r:
        disagreement = clip_disagreement(traj, pose_lock)
    if need_k:
        feet_speed = clip_speed_ratio(traj, pose_lock)
    settings["handover"] = handover_weight(disagreement, stance_handover, feet_handover, feet_speed)
    lam = switch_weight(disagreement, switch) if switching else 0.0
    nu = None if feet_confidence is None or lam == 1.0 else feet_weight(disagreement, feet_speed, feet_confidence,
                                                                      "feet_confidence")
    if lam < 1.0:  # the pose-contact fusion, all there is at λ = 1, has no floor
        settings["confidence_floor"] = _confidence_floor(traj, pose_lock, nu, direction_check if checking else None)
    fused = _switched(traj, settings, lam, pose_lock if lock == "relative" else None)
    limbs = None
    if limb_support:
        fused, limbs = rest_on_limbs(fused)
    decisions = {"disagreement": disagreement, "feet_speed": feet_speed, "switch": lam,
                 "handover": settings["handover"], "feet_confidence": nu,
                 "on_limbs": None if limbs is None else limbs.mean()}
    return dataclasses.replace(fused, fusion={k: None if v is None else float(v) for k, v in decisions.items()})


def rest_on_limbs(traj) -> tuple:
    """``(trajectory, limbs)``: the trajectory with its horizontal pelvis steps replaced, where a knee,
    wrist or elbow is the lowest joint (``limbs``, ``(F,)`` bool: :func:`stride.feet.footlock.on_limbs`
    of its clip), by those of the lowest-joint lock over the feet and limbs
    (:func:`stride.feet.footlock.lowest_joint_support`); unchanged (the same object) where no frame
    rests on a limb.  Heights are kept."""
    clip = traj.clip
    rel = clip.joints - clip.joints[:, :1]
    limbs = on_limbs(rel, clip.leg, clip.fps)
    if not limbs.any():
        return traj, limbs
    _, limb_step, _ = lowest_joint_support(rel, clip.fps, leg=clip.leg, jumps=clip.jumps)
    xz = traj.pelvis[:, [0, 2]]
    step = np.where(limbs[:, None], limb_step, np.diff(xz, axis=0, prepend=xz[:1]))
    pelvis = traj.pelvis.copy()
    pelvis[:, [0, 2]] = xz[0] + np.cumsum(step, axis=0)
    return dataclasses.replace(traj, pelvis=pelvis, com=pelvis + clip.com_offset), limbs


def describe_decisions(decisions: dict | None, path_cm: float | None = None) -> str:
    """One line in words on what :func:`fuse` decided on a clip (``decisions``: its result's
    ``fusion``); ``""`` without them.  How far the network's path left the planted feet's (R) says
    whether it has seen a body and motion like this one: near the feet its learned contacts are
    trusted; further off, single stance goes to the feet (μ) and then the contacts to the pose (λ,
    the switch).  On a path shorter than :data:`SHORT_PATH_CM` (``path_cm``, the result's horizontal
    path, if given) R says little, and the line says so.  Log k, the planted feet's speed over the
    network's, is named where it is 5 % or more; the share of frames a knee, wrist or elbow carried
    the body, where it is 1 % or more."""
    if not decisions or decisions.get("disagreement") is None:
        return ""
    r, lam, mu = decisions["disagreement"], decisions["switch"], decisions["handover"]
    stance = f"single stance {mu:.0%} on the feet" + (f", {lam:.0%} on the pose's contacts" if lam > 0.0 else "")
    if path_cm is not None and path_cm < SHORT_PATH_CM:
        text = f"a short path ({path_cm:.0f} cm), on which R {r:.2f} says little: {stance}"
    elif lam >= 0.5:
        text = (f"the network's path leaves the planted feet's (R {r:.2f}): a body or motion it has not seen, "
                f"so the feet decide ({lam:.0%} on the pose's contacts)")
    elif lam > 0.0 or mu > 0.0:
        text = f"the network's path is partly off the planted feet's (R {r:.2f}): {stance}"
    else:
        text = f"the network agrees with the planted feet (R {r:.2f}): its learned contacts are trusted"
    k = decisions.get("feet_speed")
    if k is not None and abs(k) >= 0.05:
        text += f"; the planted feet measure {abs(np.expm1(k)):.0%} {'more' if k > 0 else 'less'} speed than the network"
    limbs = decisions.get("on_limbs")
    if limbs is not None and limbs >= 0.01:
        text += (f"; a knee, hand or elbow carried the body on {limbs:.0%} of the frames "
                 "(there the feet and limbs decide)")
    return text


def _check_settings(standing_lock, still_standing, direction_check) -> None:
    """ValueError for the settings of :func:`fuse` that its steps do not check themselves."""
    if standing_lock not in STANDING_LOCKS:
        raise ValueError(f"standing_lock must be one of {STANDING_LOCKS}, got {standing_lock!r}")
    check_positive_or_none("still_standing", still_standing, "a speed in cm/s", "off")
    if direction_check is not None:
        _check_direction(direction_check)


def _check_direction(direction_check) -> None:
    """ValueError unless ``direction_check`` is ``(window_s, deg0, deg1, straight0, straight1)`` with
    window_s > 0, deg0 < deg1 and straight0 < straight1 (:func:`direction_confidence`)."""
    if (np.isscalar(direction_check) or len(direction_check) != 5
            or not all(is_real(v) for v in direction_check)):
        raise ValueError(f"direction_check must be (window_s, deg0, deg1, straight0, straight1), got {direction_check!r}")
    window_s, deg0, deg1, straight0, straight1 = direction_check
    if not (window_s > 0 and deg0 < deg1 and straight0 < straight1):
        raise ValueError("direction_check must be (window_s, deg0, deg1, straight0, straight1) with window_s > 0, "
                         f"deg0 < deg1 and straight0 < straight1, got {tuple(direction_check)!r}")


def _confidence_floor(traj, pose_lock, nu, direction_check):
    """The least c_t of :func:`fuse`'s own fusion: ν of :data:`FEET_CONFIDENCE` (a number, ``None``:
    off) and, with ``direction_check``, :func:`direction_confidence` per frame (then ``(F,)``)."""
    floor = 0.0 if nu is None else nu
    if direction_check is None:
        return floor
    lost = direction_confidence(pose_lock[1], pose_lock[0], pelvis_steps(traj), traj.clip.fps, *direction_check)
    return np.maximum(floor, lost)


def _switched(traj, settings: dict, lam: float, pose_support):
    """The per-clip switch: (1 − λ) · the fusion with ``settings`` + λ · the same with the pose-based
    contacts at full stance weight (``pose_support``: :func:`foot_support` without the learned contacts,
    if already computed)."""
    if lam == 0.0:
        return _fuse_once(traj, **settings)
    pose = _fuse_once(traj, **{**settings, "learned": False, "stance_weight": 1.0, "confidence_floor": 0.0},
                      support=pose_support)
    if lam == 1.0:
        return pose
    own = _fuse_once(traj, **settings)
    pelvis = (1.0 - lam) * own.pelvis + lam * pose.pelvis
    return dataclasses.replace(own, pelvis=pelvis, com=pelvis + traj.clip.com_offset)


FUSE_DEFAULTS = {name: p.default for name, p in inspect.signature(fuse).parameters.items()
                 if p.default is not inspect.Parameter.empty}
"""Every setting of :func:`fuse` with its default, by name: the one list the live fusion's
``fusion_settings`` and the scripts' ``--set`` are checked against."""


def _fuse_once(traj, stance_weight, flight_weight, smooth_frames, standing_frames, learned, calibrate_s,
               lock_bias, tolerance, still_point, guide_tolerance, bridge_flights, lock, standing_lock, distrust,
               handover, also_standing=None, support=None, confidence_floor=0.0):
    """One fusion with the given settings (those of :func:`fuse`, without the switch; ``handover``: μ
    of :data:`STANCE_HANDOVER`; ``also_standing``: ``(F,)`` frames standing whatever the contacts say,
    :func:`still_standing_frames`; ``confidence_floor``: the least c_t, ν of :data:`FEET_CONFIDENCE` or
    ``(F,)`` with the direction check); ``support``:
    :func:`foot_support` ``(traj, learned, lock)`` if already computed."""
    if still_point not in (None, False, "network", "calibrated"):
        raise ValueError(f"still_point must be 'network', 'calibrated' or None, got {still_point!r}")
    clip = traj.clip
    rel = clip.joints - clip.joints[:, :1]
    support, lock_step, lowest, contacts = foot_support(traj, learned, lock) if support is None else support
    standing = both_feet_down(support, contacts, frames_at(standing_frames, clip.fps))
    if also_standing is not None:
        standing = standing | also_standing
    net_step = pelvis_steps(traj)
    confidence = _stance_confidence(traj.contact_prob if learned else None, support, net_step, lock_step, distrust,
                                    clip.fps, confidence_floor)
    w = _blend_weights(standing, support, confidence, stance_weight, flight_weight, handover, smooth_frames, clip.fps)
    stance = np.where(support >= 0, confidence, 0.0)
    calibrate = calibrate_s is not None and calibrate_s != 0
    window = None if calibrate and calibrate_s < 0 else calibrate_s
    scale = lambda lock, tol=tolerance: speed_scale(lock, net_step, stance, clip.fps, window, lock_bias,  # noqa: E731
                                                    tolerance=tol)[:, None]
    if still_point:  # the still point as the network's velocity (optionally calibrated by the joint lock) sees it
        guide = net_step * scale(lock_step, guide_tolerance) if calibrate and still_point == "calibrated" else net_step
        walking = (support >= 0) & ~standing  # standing keeps the lock's joint: its steps telescope
        still = (1.0 - handover) * still_point_steps(rel, support, guide) + handover * lock_step
        lock_step = np.where(walking[:, None], still, lock_step)
    if calibrate:
        net_step = net_step * scale(lock_step)
    if standing_lock == "lowest":
        lock_step = np.where(standing[:, None], lowest_joint_steps(rel, clip.fps, clip.leg, clip.jumps)[0], lock_step)
    step = w[:, None] * lock_step + (1.0 - w[:, None]) * net_step
    if bridge_flights:
        step = bridge_flight_steps(step, support < 0, clip.com_offset[:, [0, 2]], clip.fps)
    step[0] = 0.0
    step[clip.jumps] = 0.0  # a bind pose or a cut moves no root
    pelvis = traj.pelvis.copy()
    pelvis[:, [0, 2]] = traj.pelvis[0, [0, 2]] + np.cumsum(step, axis=0)
    pelvis[:, 1] = np.maximum(traj.pelvis[:, 1], clip.floor - lowest)  # floor clamp
    return dataclasses.replace(traj, pelvis=pelvis, com=pelvis + clip.com_offset, method=f"{traj.method}+fusion")


def _stance_confidence(prob, support, net_step, lock_step, distrust, fps, floor=0.0) -> np.ndarray:
    """``(F,)`` confidence c_t in the supporting foot: from the learned contact probability ``prob``
    ``(F, 2)`` of its foot (1 without one), at least ``floor`` (a number or ``(F,)``:
    :data:`FEET_CONFIDENCE`, :data:`DIRECTION_CHECK`), raised by ``distrust``
    (:func:`disagreement_confidence`)."""
    if prob is None:
        confidence = np.ones(len(support))
    else:
        foot = np.where(np.isin(support, (LEFT_ANKLE, LEFT_TOE)), 0, 1)
        p = prob[np.arange(len(support)), foot]
        confidence = np.maximum(_ramp(p, *CONFIDENT), floor)
    if distrust is not None:  # where the network disagrees with the planted feet, the feet decide
        confidence = np.maximum(confidence, disagreement_confidence(net_step, lock_step, support >= 0, fps,
                                                                    *distrust[:2], *distrust[2:3]))
    return confidence


def _blend_weights(standing, support, confidence, stance_weight, flight_weight, handover, smooth_frames,
                   fps) -> np.ndarray:
    """``(F,)`` w_t, the feet's share of each step: 1 while standing, ((1 − μ) · stance_weight + μ) · c_t
    in single stance (μ = ``handover``), ``flight_weight`` in flight; smoothed over ``smooth_frames``
    (at 100 Hz)."""
    w_stance, w_flight = float(np.clip(stance_weight, 0.0, 1.0)), float(np.clip(flight_weight, 0.0, 1.0))
    w_stance += handover * (1.0 - w_stance)
    w = np.where(standing, 1.0, np.where(support >= 0, w_stance * confidence, w_flight))
    k = frames_at(smooth_frames, fps)
    if k > 1:
        w = np.convolve(np.pad(w, (k // 2, k - 1 - k // 2), mode="edge"), np.ones(k) / k, mode="valid")
    return w
