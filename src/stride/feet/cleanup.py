"""Foot clean-up (paper section 4) and ballistic flight phases (the paper's section 5 failure).

**Foot clean-up** (:func:`clean_feet`), after Schreiner et al. (2021) section 4, which follows
Lee et al. (2002).  Input: a motion whose global translation was replaced by a prediction
(:func:`stride.prediction.core.apply_to_motion`), at its own frame rate.

1. *Contacts.*  Per foot, from the motion's own global ankle/toe joints
   (:func:`stride.feet.contacts.foot_contacts`: height above the joint's resting height < 4 cm and
   speed < 50 cm/s; gaps < 15 frames filled, contacts < 5 frames removed; frame counts at
   100 Hz, scaled by fps/100).  Or pass ``contacts`` (F, 2) yourself.
2. *Static targets.*  In every contact, the foot's **anchor** (the ankle = heel, or the toe,
   whichever is lower above its resting height, so heel strike and heel-off both keep the
   joint that touches) is held still horizontally: the ankle's horizontal target is its
   input position minus the anchor's horizontal motion since the contact began, shifted so
   that the mean horizontal correction over the contact is zero (the foot stays where the
   prediction put it on average).  Vertically the whole contact is moved by one offset,
   the median over the contact of (floor + resting height - anchor height), so that every
   contact stands at the same, floor-level height, while the pose's own lift at heel strike
   and toe-off is kept (the contact labels include frames where the toe already rises
   2-4 cm; forcing those onto the floor would snap the knee straight).  When the toe
   anchors, the ankle keeps its pose offset from the toe.  Resting heights
   (``rest_heights``):

   * ``"clip"`` (default): the motion's own stance level, per joint type (ankle, toe): the
     median height over the contact frames where that joint anchors (the 2nd-percentile
     height of :mod:`stride.feet.contacts` decides the anchor).  Rig- and floor-agnostic;
     removes contact-to-contact height noise of the prediction but keeps its overall level.
   * ``"pose"``: :func:`stride.feet.footlock.resting_heights` above ``floor`` (toe 4 cm as on
     the Bandai rig, ankle = toe + the foot-flat offset), so a constant height bias of the
     prediction is removed too; only for rigs whose toe joint sits about 4 cm above a known
     floor (on CMU-rig files, whose toe joint is at floor level, it lifts feet by 4-5 cm).
   * ``(ankle, toe)`` in cm above ``floor``.
3. *Blending.*  The correction (target minus input ankle) fades in over ``blend_frames``
   frames (100 Hz; default 20 = 0.2 s) before each contact and out after it with the cubic
   Hermite (smoothstep) weight 3s^2 - 2s^3.
4. *IK.*  Analytic two-joint IK (:func:`two_bone_ik`) moves the ankle onto the corrected
   position with the knee in the leg's own bending plane (the plane of hip, knee and
   ankle of the input pose; for a straight leg the last bent frame's plane, else the body's
   forward direction as the knee direction).  The thigh and knee rotations become new local
   rotations; the ankle's local rotation is changed so that the foot keeps its world
   orientation.  Only the rotation channels of those three joints per leg change, and only
   on frames with a correction; every other channel value is bit-identical.  Angles are
   written on the Euler branch nearest to the input's own values, so curves stay continuous.

Targets out of reach (the leg would have to be longer) leave the leg straight, pointing at
the target; nothing becomes NaN.  Near full extension the knee would snap straight (the
exact solution's knee angle has an infinite slope there, and heel strikes come with an
almost straight leg), so clean-up uses a 4 cm soft-IK zone (``soft_cm``): targets within
4 cm of full extension (and beyond the input's own hip-ankle distance) are approached smoothly
and missed by at most 1.5 cm.  The blend and the zone were 0.1 s and 0.5 cm until session 27;
0.2 s and 4 cm (those of the live relay, :mod:`stride.feet.streaming`) leave the feet's jerk
within 1 % and sliding within 1.2 %, lower the knees' 99th-percentile jerk by 0-5 % on six
sources and lower the support slip on all of them (docs/results.md, "Planting the feet by
default").

Measured with the blend and zone of before session 27 (benchmarks/eval_flight.py, all 310
clips of the Bandai test split, per-clip means, at the files' 30 fps; an early u-net
checkpoint, 3 epochs, as the prediction): foot sliding (:func:`stride.evaluation.metrics.foot_sliding`,
cm per 1/100 s where the reference joint is slower than 1 cm per 1/100 s) 0.123 raw,
0.076 cleaned, 0.077 for the mocap reference itself; on the frames where the reference
joint is in contact by the height + speed test, 0.087 raw, 0.023 cleaned (reference
0.028); penetration below the reference resting height 0.000 cm before and after
(``rest_heights="pose"``: 0.119 cm, 1.9 % of joint-frames more than 1 cm below); the
cumulative error after 5 m is unchanged (26.6 cm: only leg rotations change).

**Flight phases** (:func:`flight_phase`, :func:`apply_flight`).  A frame is airborne when
neither foot supports.  By default (:func:`support_from_heights`) support comes from the
*predicted* global feet (:attr:`stride.prediction.core.Trajectory.joints`) by height alone:
a foot supports while its lower joint (ankle or toe) is within ``air_height_cm`` (3 cm) of
its resting height (the 2nd-percentile height of that joint type over the clip, as in
:mod:`stride.feet.contacts`, so a constant height bias of the prediction does not matter).
The height + speed labels of :func:`stride.feet.contacts.foot_contacts` are not used for this:
their speed test ends a contact while the toe still pushes off and starts it only once
the heel has slowed, so the "flights" they give are about twice as long as the ballistic
ones (54 % of run frames instead of 25 %) and the reference CM is not ballistic over them
(it still rises at a constant ~1 m/s during push-off).  Over the 3 cm height flights the
reference CM follows a g = 981 cm/s^2 arc through its own take-off and landing heights
to 0.2 cm (mean over those flights' frames, test split run/dash clips).  The height test needs the prediction to lift
the feet in the air at least roughly (a prediction that flattens a flight by more than the
feet's clearance hides it); ``detect="contacts"`` uses the height + speed labels instead.
An airborne run of at least
``min_flight`` frames (100 Hz; default 3) and at most ``max_flight_s`` (default 1.5 s:
longer runs are treated as detection failures and left alone) is replaced between the
take-off frame t0 (last supported frame) and the landing frame t1 (first supported one):

* height: the ballistic arc y(t) = y0 + v0 t - g t^2 / 2, g = 981 cm/s^2, through the
  network's own heights y0 at t0 and y1 at t1 (v0 = (y1 - y0) / T + g T / 2, T = flight
  time), so it is continuous at both ends;
* horizontal (``horizontal=True``; off by default): the take-off velocity (mean over the
  last ``takeoff_frames`` supported frames, 100 Hz; default 5) held constant; the offset
  this leaves at landing is blended back to the network's estimate over ``landing_blend``
  frames (default 10) with the same Hermite weight, so the network's integrated position
  (and drift) is restored.  Off by default because it did not help where measured: with
  the reference itself as the prediction it adds 0.45 cm of horizontal error on the
  flight frames of the test split's run/dash clips (the segment-model CM is not exactly
  ballistic horizontally), and with an early u-net checkpoint it raised the per-frame
  horizontal error in the air from 0.206 to 0.255 cm (benchmarks/eval_flight.py).

The arc is applied to the centre of mass; the pelvis moves by the same amount.

Measured (benchmarks/eval_flight.py, Bandai test split, 35 run/dash clips, CM height error
on the reference-airborne frames): an early u-net checkpoint (3 epochs) 1.50 cm raw, 1.46 cm with :func:`apply_flight`'s defaults, 1.48 cm
with ``fit="lsq"``, 2.53 cm with ``detect="contacts"``.  Short running flights are what
the network already tracks; the paper's failure case, long jumps, is not in the Bandai
data.  Not applied by default anywhere: call :func:`apply_flight` to opt in.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from stride import geometry
from stride.geometry import unit
from stride import skeleton as sk
from stride.feet.contacts import foot_rest_heights, foot_contacts, frames_at
from stride.skeleton import FEET

BLEND_FRAMES = 20  # Hermite blend in/out of a contact, frames at 100 Hz
SOFT_CM = 4.0  # soft-IK zone below full leg extension, cm (see two_bone_ik)
GRAVITY_CM_S2 = 981.0
MIN_FLIGHT = 3  # frames at 100 Hz
MAX_FLIGHT_S = 1.5
TAKEOFF_FRAMES = 5  # frames at 100 Hz averaged for the take-off velocity
LANDING_BLEND = 10  # frames at 100 Hz to blend the horizontal offset back after landing
AIR_HEIGHT_CM = 3.0  # flight: every foot joint this far above its resting height
EDGE_FRAMES = 3  # frames at 100 Hz to fade a least-squares arc in and out (fit="lsq")
_EPS = 1e-9
_LEGS = (("left_hip", "left_knee", "left_ankle"), ("right_hip", "right_knee", "right_ankle"))


def hermite(s) -> np.ndarray:
    """Cubic Hermite blend weight 3s^2 - 2s^3 of s clipped to [0, 1] (0 -> 0, 1 -> 1, flat ends)."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return s * s * (3.0 - 2.0 * s)


# ----------------------------------------------------------------------------------------
# Vector helpers and two-bone IK (all vectorised over frames, shapes (F, 3)).

def _norm(v: np.ndarray) -> np.ndarray:
    return np.linalg.norm(v, axis=-1, keepdims=True)


def _any_perpendicular(u: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each row of ``u`` (F, 3)."""
    axis = np.zeros_like(u)
    axis[np.arange(len(u)), np.argmin(np.abs(u), axis=1)] = 1.0
    return unit(np.cross(u, axis))


def _rows(*arrays) -> tuple[np.ndarray, ...]:
    arrs = [np.asarray(a, dtype=float) for a in arrays]
    n = max(len(a) if a.ndim == 2 else 1 for a in arrs)
    return tuple(np.broadcast_to(a if a.ndim == 2 else a[None], (n, 3)).astype(float) for a in arrs)


def bend_normals(hip, knee, ankle, pole=None) -> np.ndarray:
    """Unit normal (F, 3) of each frame's leg bending plane, n = (ankle - hip) x (knee - hip).

    Where the leg is straight (sine of the angle between hip-knee and hip-ankle < 1e-6)
    the normal of the last bent frame is used (the next one before the first
    bent frame); if no frame is bent, the plane holding ``pole`` (a knee direction (3,) or
    (F, 3); default: any plane).
    """
    hip, knee, ankle = _rows(hip, knee, ankle)
    n = np.cross(ankle - hip, knee - hip)
    scale = _norm(ankle - hip)[..., 0] * _norm(knee - hip)[..., 0]
    ok = _norm(n)[..., 0] > 1e-6 * np.maximum(scale, _EPS)
    u = unit(ankle - hip, fallback=knee - hip)
    if ok.any():
        idx = np.where(ok, np.arange(len(n)), -1)
        idx = np.maximum.accumulate(idx)  # forward fill
        first = int(np.flatnonzero(ok)[0])
        idx[idx < 0] = first  # back fill before the first bent frame
        out = unit(n)[idx]
    else:
        if pole is None:
            out = _any_perpendicular(u)
        else:
            p = np.broadcast_to(np.asarray(pole, float), u.shape)
            out = unit(np.cross(u, p), fallback=_any_perpendicular(u))
    return out


def two_bone_ik(hip, knee, ankle, target, pole=None, soft: float = 0.0,
                normals=None) -> tuple[np.ndarray, np.ndarray]:
    """New (knee, ankle) positions (F, 3) that put the ankle on ``target`` (F, 3).

    hip, knee, ankle: the input leg (F, 3) (or (3,)), any length unit; the thigh and shin
    keep their lengths.  The knee stays in the leg's bending plane: the new plane contains
    the hip-target line and its normal is the input plane's normal (:func:`bend_normals`,
    ``pole`` for straight legs) made perpendicular to that line, so for a target in the
    input plane the knee stays in that plane.  The knee bends to the same side as in the
    input.  Targets out of reach: the leg straight, pointing at the target (too far), or
    folded toward it (closer than |thigh - shin|).  Never NaN: the cosines are clamped to
    [-1, 1] and zero-length vectors are guarded.

    soft: length (same unit) of a "soft IK" zone below full extension L = thigh + shin.
    0 (default) is exact: every reachable target is reached.  With soft = s > 0, hip-target
    distances d beyond e = max(L - s, input hip-ankle distance) are mapped to
    e + z (1 - exp(-(d - e) / z)), z = L - e, which approaches L smoothly: the knee
    straightens without the snap of the exact solution (whose knee angle has an infinite
    slope at full extension), at the price of missing targets in the zone by at most
    0.37 s at d = L.  The input pose itself is never changed by the zone.

    normals: precomputed bending-plane normals (F, 3) (e.g. :func:`bend_normals` over a whole
    clip when only some frames are solved); default ``bend_normals(hip, knee, ankle, pole)``.
    """
    hip, knee, ankle, target = _rows(hip, knee, ankle, target)
    a = _norm(knee - hip)[..., 0]
    b = _norm(ankle - knee)[..., 0]
    n = bend_normals(hip, knee, ankle, pole) if normals is None else _rows(normals)[0]
    d_vec = target - hip
    u = unit(d_vec, fallback=unit(ankle - hip, fallback=knee - hip))
    d = _norm(d_vec)[..., 0]
    if soft > 0:
        L = a + b
        e = np.maximum(L - soft, np.minimum(_norm(ankle - hip)[..., 0], L))
        z = L - e
        soft_zone = (d > e) & (z > _EPS)
        x = np.where(soft_zone, (d - e) / np.maximum(z, _EPS), 0.0)
        d = np.where(soft_zone, e + z * (1.0 - np.exp(-x)), d)
    d = np.clip(d, np.abs(a - b), a + b)
    w = unit(np.cross(n, u), fallback=_any_perpendicular(u))  # in-plane, toward the knee
    cos_h = np.clip((a * a + d * d - b * b) / np.maximum(2.0 * a * d, _EPS), -1.0, 1.0)
    sin_h = np.sqrt(1.0 - cos_h * cos_h)
    new_knee = hip + a[:, None] * (cos_h[:, None] * u + sin_h[:, None] * w)
    reach = hip + d[:, None] * u
    new_ankle = new_knee + b[:, None] * unit(reach - new_knee, fallback=u)
    return new_knee, new_ankle


def frame_rotation(v_from, n_from, v_to, n_to) -> np.ndarray:
    """Rotation matrices (F, 3, 3) taking the orthonormal frame of (v_from, n_from) onto that
    of (v_to, n_to): v maps to v exactly, n (made perpendicular to v) to n (idem)."""
    def basis(v, n):
        e1 = unit(v)
        e2 = unit(n - np.sum(n * e1, -1, keepdims=True) * e1, fallback=_any_perpendicular(e1))
        return np.stack([e1, e2, np.cross(e1, e2)], axis=-1)  # columns

    v_from, n_from, v_to, n_to = _rows(v_from, n_from, v_to, n_to)
    return basis(v_to, n_to) @ np.swapaxes(basis(v_from, n_from), -1, -2)


def leg_deltas(hip, knee, ankle, target, pole=None, soft: float = 0.0, normals=None):
    """World-space rotation deltas of the thigh and the shin that put the ankle on target.

    Returns (D_hip, D_knee, new_knee, new_ankle): D_hip (F, 3, 3) rotates the thigh about the
    hip; D_knee (F, 3, 3) then rotates the shin about the new knee.  The new global rotation
    of the hip joint (and of every joint between hip and knee) is D_hip @ R, that of the
    knee (and the joints between knee and ankle) D_knee @ D_hip @ R.  pole, soft, normals:
    see :func:`two_bone_ik`.
    """
    hip, knee, ankle, target = _rows(hip, knee, ankle, target)
    n = bend_normals(hip, knee, ankle, pole) if normals is None else _rows(normals)[0]
    new_knee, new_ankle = two_bone_ik(hip, knee, ankle, target, soft=soft, normals=n)
    u_new = unit(new_ankle - hip, fallback=unit(target - hip, fallback=ankle - hip))
    n_new = unit(n - np.sum(n * u_new, -1, keepdims=True) * u_new, fallback=_any_perpendicular(u_new))
    d_hip = frame_rotation(knee - hip, n, new_knee - hip, n_new)
    shin = (d_hip @ (ankle - knee)[..., None])[..., 0]
    d_knee = frame_rotation(shin, n_new, new_ankle - new_knee, n_new)
    return d_hip, d_knee, new_knee, new_ankle


# ----------------------------------------------------------------------------------------
# Contacts -> ankle corrections.

def contact_intervals(contacts) -> list[tuple[int, int]]:
    """[start, stop) frame ranges of the True runs of a (F,) bool array."""
    c = np.asarray(contacts, dtype=bool).astype(np.int8)
    edges = np.diff(np.r_[0, c, 0])
    return list(zip(np.flatnonzero(edges == 1).tolist(), np.flatnonzero(edges == -1).tolist()))


def ankle_corrections(ankle, toe, contacts, fps, floor=0.0, rest_heights=(0.0, 0.0),
                      blend_frames=BLEND_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """Corrections (F, 3) cm to add to one foot's ankle, and the in-contact targets.

    ankle, toe: (F, 3) cm, canonical (Y up) global positions of the foot's joints at ``fps``.
    contacts: (F,) bool, cleaned.  rest_heights: (ankle, toe) resting heights above
    ``floor`` (cm).  Returns (corr, target): target (F, 3) is NaN outside contacts; see the
    module doc (steps 2-3) for how they are built.
    """
    ankle, toe = np.asarray(ankle, float), np.asarray(toe, float)
    F = len(ankle)
    c = np.asarray(contacts, bool)
    corr = np.zeros((F, 3))
    target = np.full((F, 3), np.nan)
    r_a, r_t = float(rest_heights[0]), float(rest_heights[1])
    h = np.stack([ankle[:, 1] - floor - r_a, toe[:, 1] - floor - r_t], axis=1)
    toe_anchor = h[:, 1] < h[:, 0]
    anchor = np.where(toe_anchor[:, None], toe, ankle)
    anchor_prev = np.where(toe_anchor[1:, None], toe[:-1], ankle[:-1])  # same joint, frame before
    B = frames_at(blend_frames, fps)
    intervals = contact_intervals(c)
    for s, e in intervals:
        step = np.zeros((e - s, 3))
        step[1:] = (anchor[s + 1:e] - anchor_prev[s:e - 1])
        drift = np.cumsum(step, axis=0)  # anchor motion since the contact began
        ci = np.zeros((e - s, 3))
        ci[:, [0, 2]] = drift[:, [0, 2]].mean(axis=0) - drift[:, [0, 2]]
        rest = np.where(toe_anchor[s:e], r_t, r_a)
        ci[:, 1] = np.median(floor + rest - anchor[s:e, 1])  # one vertical offset per contact
        corr[s:e] = ci
        target[s:e] = ankle[s:e] + ci
    k = np.arange(1, B)
    fade = 1.0 - hermite(k / B)  # weights of frames 1..B-1 away from a contact
    for s, e in intervals:
        after = e - 1 + k
        ok = (after < F) & ~c[np.minimum(after, F - 1)]
        ok &= np.cumsum(~ok) == 0  # stop at the next contact
        corr[after[ok]] += fade[ok, None] * corr[e - 1]
        before = s - k
        ok = (before >= 0) & ~c[np.maximum(before, 0)]
        ok &= np.cumsum(~ok) == 0
        corr[before[ok]] += fade[ok, None] * corr[s]
    return corr, target


def stance_heights(joints, contacts, floor: float = 0.0) -> tuple[float, float]:
    """(ankle, toe) stance level, cm above ``floor``, of global canonical joints (F, 20, 3)
    with per-foot contacts (F, 2): per joint type, the median height over the contact frames
    where it is the anchor (lower above its 2nd-percentile height than the other joint of
    its foot); the 2nd-percentile height where a type never anchors."""
    y = np.asarray(joints, float)[:, list(FEET), 1] - floor  # (F, 4): LA, LT, RA, RT
    low = foot_rest_heights(y, np.array([0, 1, 0, 1])) if len(y) else np.zeros(4)
    c = np.asarray(contacts, bool)
    out = []
    for k in (0, 1):  # ankle, toe
        vals = []
        for side in (0, 1):
            ankle, toe = y[:, 2 * side], y[:, 2 * side + 1]
            toe_anchor = toe - low[1] < ankle - low[0]
            sel = c[:, side] & (toe_anchor if k else ~toe_anchor)
            vals.append((toe if k else ankle)[sel])
        v = np.concatenate(vals)
        out.append(float(np.median(v)) if v.size else float(low[k]))
    return out[0], out[1]


# ----------------------------------------------------------------------------------------
# Writing rotations back.

def _rotation_columns(motion, j: int) -> tuple[str, np.ndarray]:
    start = sum(len(c) for c in motion.channels[:j])
    rot = [(start + k, name[0].upper()) for k, name in enumerate(motion.channels[j]) if name.endswith("rotation")]
    if len(rot) != 3:
        raise ValueError(f"{motion.path or 'motion'}: leg joint {motion.joint_names[j]!r} has rotation channels "
                         f"{motion.channels[j]}; foot clean-up needs three rotation channels on hip, "
                         "knee and ankle")
    return "".join(a for _, a in rot), np.array([c for c, _ in rot])


def euler_near(mat: np.ndarray, order: str, ref_deg: np.ndarray) -> np.ndarray:
    """Intrinsic Euler angles (F, 3) in degrees of the rotation matrices ``mat`` (F, 3, 3) for a
    3-axis ``order`` (e.g. "ZXY"), on the branch (a, b, c) or (a + 180, 180 - b, c + 180), each
    angle shifted by a multiple of 360, that is nearest to ``ref_deg`` (F, 3)."""
    a = geometry.matrix_to_euler(mat, order.upper())
    alt = a + [180.0, 0.0, 180.0]
    alt[:, 1] = 180.0 - a[:, 1]
    best, cost = None, None
    for cand in (a, alt):
        cand = cand + 360.0 * np.round((ref_deg - cand) / 360.0)
        d = np.abs(cand - ref_deg).sum(axis=1)
        if best is None:
            best, cost = cand, d
        else:
            take = d < cost
            best = np.where(take[:, None], cand, best)
            cost = np.minimum(cost, d)
    return best


def _chain(parents: np.ndarray, top: int, bottom: int) -> list[int]:
    """Joints from ``bottom`` up to (excluding) ``top``, bottom first."""
    out, i = [], int(bottom)
    while i != top:
        if i < 0:
            raise ValueError("leg joints are not a chain in the hierarchy")
        out.append(i)
        i = int(parents[i])
    return out


def _rest_heights(rest_heights, joints, contacts, floor: float) -> tuple[float, float]:
    """:func:`clean_feet`'s (ankle, toe) resting heights, cm above the floor: ``"clip"`` (or
    ``None``: :func:`stance_heights` of the contacts), ``"pose"`` (:func:`~stride.feet.footlock.resting_heights`)
    or the pair given; ``joints`` (F, 20, 3) canonical cm, ``contacts`` (F, 2) bool."""
    from stride.feet.footlock import resting_heights

    if rest_heights is None or (isinstance(rest_heights, str) and rest_heights == "clip"):
        return stance_heights(joints, contacts, floor)
    if isinstance(rest_heights, str) and rest_heights == "pose":
        return resting_heights(joints - joints[:, :1])
    if isinstance(rest_heights, str):
        raise ValueError(f"rest_heights must be 'clip', 'pose' or (ankle, toe) in cm, got {rest_heights!r}")
    return tuple(float(x) for x in rest_heights)


def _leg_rotations(motion, leg: tuple[int, int, int], frames: np.ndarray, goal: np.ndarray, g_pos: np.ndarray,
                   g_rot: np.ndarray, forward: np.ndarray, soft: float) -> dict[int, np.ndarray]:
    """New local rotation matrices ``{joint: (n, 3, 3)}`` of one leg's hip, knee and ankle (``leg``,
    the motion's joint indices) on ``frames`` that bring its ankle to ``goal`` (n, 3) in file units by
    two-bone IK, the bend plane kept (:func:`bend_normals` with the body's ``forward`` (F, 3) as pole);
    ``g_pos`` (F, J, 3) and ``g_rot`` (F, J, 3, 3) are the motion's global positions and rotations,
    ``soft`` the soft-IK zone in file units.  The ankle keeps its global rotation."""
    h, k, a = leg
    normals = bend_normals(g_pos[:, h], g_pos[:, k], g_pos[:, a], pole=forward)  # whole clip
    d_hip, d_knee, _, _ = leg_deltas(g_pos[frames, h], g_pos[frames, k], g_pos[frames, a], goal,
                                     soft=soft, normals=normals[frames])
    R = g_rot[frames]
    p_hip, p_knee, p_ankle = int(motion.parents[h]), int(motion.parents[k]), int(motion.parents[a])
    # parents' new global rotations
    par_hip = R[:, p_hip] if p_hip >= 0 else np.broadcast_to(np.eye(3), (len(frames), 3, 3))
    _chain(motion.parents, h, k), _chain(motion.parents, k, a)  # validates the chains
    par_knee = d_hip @ R[:, p_knee]  # joints between hip and knee turn with the thigh
    par_ankle = d_knee @ d_hip @ R[:, p_ankle]
    return {h: np.swapaxes(par_hip, -1, -2) @ d_hip @ R[:, h],
            k: np.swapaxes(par_knee, -1, -2) @ d_knee @ d_hip @ R[:, k],
            a: np.swapaxes(par_ankle, -1, -2) @ R[:, a]}


def clean_feet(motion, contacts=None, floor: float = 0.0, blend_frames: float = BLEND_FRAMES,
               rest_heights=None, soft_cm: float = SOFT_CM, mapping=None, units: str | None = None,
               up: str | None = None, return_info: bool = False):
    """Foot clean-up of a motion whose translation was predicted (see the module doc).

    Args:
        motion: a :class:`~stride.io.Motion`, typically from
            :func:`~stride.prediction.core.apply_to_motion`, at any frame rate.
        contacts: (F, 2) bool per-foot (left, right) contacts at the motion's rate; default
            :func:`stride.feet.contacts.foot_contacts` on the motion's own global feet.
        floor: floor height in the file's units along its up axis (as ``--floor``); it only
            matters with ``rest_heights="pose"`` or given heights.
        blend_frames: Hermite blend length in and out of each contact, frames at 100 Hz.
        rest_heights: ``"clip"`` (default), ``"pose"`` or (ankle, toe) cm above the floor;
            see the module doc, step 2.
        soft_cm: soft-IK zone below full leg extension, cm (:func:`two_bone_ik`); 0 = exact.
        mapping, units, up: see :func:`stride.features.load_clip`.
        return_info: also return a dict with ``contacts`` (F, 2), ``targets`` (F, 2, 3)
            canonical cm (NaN outside contacts), ``corrections`` (F, 2, 3) cm,
            ``rest_heights``, ``scale_cm``, ``up``.
    Returns:
        A new Motion (same hierarchy, units and frame rate) with only the hip, knee and ankle
        rotation channels of both legs changed; with ``return_info``, ``(motion, info)``.
    """
    from stride.features import load_clip

    clip = load_clip(motion, fps=None, mapping=mapping, units=units, up=up, floor=floor)
    rig = clip.mapping
    fps = motion.fps
    joints = clip.joints  # canonical cm, global, at the motion's rate
    if contacts is None:
        contacts = foot_contacts(joints, fps) if len(joints) > 1 else np.zeros((len(joints), 2), bool)
    contacts = np.asarray(contacts, bool)
    if contacts.shape != (motion.n_frames, 2):
        raise ValueError(f"contacts has shape {contacts.shape}, expected ({motion.n_frames}, 2)")
    rest = _rest_heights(rest_heights, joints, contacts, clip.floor)

    g_pos = motion.global_positions()
    g_rot = geometry.quat_to_matrix(motion.global_rotations())  # (F, J, 3, 3)
    values = motion.channel_values.copy()
    info = {"contacts": contacts, "targets": np.full((motion.n_frames, 2, 3), np.nan),
            "corrections": np.zeros((motion.n_frames, 2, 3)), "rest_heights": rest,
            "scale_cm": clip.scale_cm, "up": clip.up}
    # knee direction for straight legs: the body's forward, in file axes
    lat = joints[:, sk.LEFT_HIP] - joints[:, sk.RIGHT_HIP]
    forward = sk.from_canonical(np.stack([-lat[:, 2], np.zeros(len(lat)), lat[:, 0]], axis=1), 1.0, clip.up)
    for side, (hip_n, knee_n, ankle_n) in enumerate(_LEGS):
        canon_ankle = sk.JOINT_INDEX[ankle_n]
        corr, target = ankle_corrections(joints[:, canon_ankle], joints[:, canon_ankle + 1],
                                         contacts[:, side], fps, clip.floor, rest, blend_frames)
        info["targets"][:, side], info["corrections"][:, side] = target, corr
        frames = np.flatnonzero(np.abs(corr).max(axis=1) > 0)
        if len(frames) == 0:
            continue
        leg = tuple(rig.joints[n] for n in (hip_n, knee_n, ankle_n))
        goal = g_pos[frames, leg[2]] + sk.from_canonical(corr[frames], clip.scale_cm, clip.up)
        new_local = _leg_rotations(motion, leg, frames, goal, g_pos, g_rot, forward, soft_cm / clip.scale_cm)
        for j, mat in new_local.items():
            order, cols = _rotation_columns(motion, j)
            values[frames[:, None], cols] = euler_near(mat, order, values[frames][:, cols])
    out = dataclasses.replace(motion, channel_values=values)
    return (out, info) if return_info else out


# ----------------------------------------------------------------------------------------
# Flight phases.

def flight_intervals(contacts, fps: float, min_flight: float = MIN_FLIGHT,
                     max_flight_s: float = MAX_FLIGHT_S) -> list[tuple[int, int]]:
    """Flights as (t0, t1): t0 the take-off frame (last supported), t1 the landing frame
    (first supported), for airborne runs (no foot in contact, ``contacts`` (F, 2) bool) of
    ``min_flight`` (frames at 100 Hz) to ``max_flight_s`` seconds that start and end
    inside the clip."""
    c = np.asarray(contacts, bool)
    air = ~c.any(axis=1)
    lo, hi = frames_at(min_flight, fps), max_flight_s * fps
    return [(s - 1, e) for s, e in contact_intervals(air) if s > 0 and e < len(air) and lo <= e - s <= hi]


def flight_phase(cm, contacts, fps: float, gravity: float = GRAVITY_CM_S2, min_flight: float = MIN_FLIGHT,
                 max_flight_s: float = MAX_FLIGHT_S, takeoff_frames: float = TAKEOFF_FRAMES,
                 landing_blend: float = LANDING_BLEND, horizontal: bool = False, fit: str = "ends"):
    """Ballistic flights in a CM (or pelvis) trajectory (F, 3) cm, Y up (see the module doc).

    contacts: (F, 2) bool per-foot contacts at ``fps``.  fit: ``"ends"`` (the arc through
    the heights at take-off and landing, as in the module doc) or ``"lsq"`` (the arc with
    gravity g closest, in least squares, to the input heights over the whole flight, faded
    in and out over the first and last ``EDGE_FRAMES`` frames at 100 Hz so it joins the
    input continuously; keeps the input's mean level and slope, imposes only the curvature).
    Returns ``(new_cm, flights)``: the adjusted copy and the list of (take-off, landing)
    frames that were replaced.
    """
    y_in = np.asarray(cm, dtype=float)
    out = y_in.copy()
    flights = flight_intervals(contacts, fps, min_flight, max_flight_s)
    K, B = frames_at(takeoff_frames, fps), frames_at(landing_blend, fps)
    for i, (t0, t1) in enumerate(flights):
        T = (t1 - t0) / fps
        tau = np.arange(t1 - t0 + 1) / fps
        y = y_in[t0:t1 + 1, 1]
        if fit == "ends":
            v0 = (y[-1] - y[0]) / T + 0.5 * gravity * T
            out[t0:t1 + 1, 1] = y[0] + v0 * tau - 0.5 * gravity * tau ** 2
        elif fit == "lsq":
            A = np.stack([np.ones_like(tau), tau], axis=1)
            c0, c1 = np.linalg.lstsq(A, y + 0.5 * gravity * tau ** 2, rcond=None)[0]
            k, E = np.arange(len(tau)), frames_at(EDGE_FRAMES, fps)
            w = np.minimum(hermite(k / E), hermite((len(tau) - 1 - k) / E))
            out[t0:t1 + 1, 1] = y + w * (c0 + c1 * tau - 0.5 * gravity * tau ** 2 - y)
        else:
            raise ValueError(f"fit must be 'ends' or 'lsq', got {fit!r}")
        if not horizontal:
            continue
        lo = max(0, t0 - K)
        v = (out[t0, [0, 2]] - out[lo, [0, 2]]) * fps / max(t0 - lo, 1) if t0 > lo else np.zeros(2)
        xz = out[t0, [0, 2]] + tau[:, None] * v
        offset = xz[-1] - y_in[t1, [0, 2]]
        out[t0:t1 + 1, 0], out[t0:t1 + 1, 2] = xz[:, 0], xz[:, 1]
        stop = min(len(out), t1 + B, flights[i + 1][0] + 1 if i + 1 < len(flights) else len(out))
        kk = np.arange(t1, stop)
        wgt = 1.0 - hermite((kk - t1) / B)
        out[kk[:, None], [0, 2]] = y_in[kk[:, None], [0, 2]] + wgt[:, None] * offset
    return out, flights


def support_from_heights(joints, air_height_cm: float = AIR_HEIGHT_CM) -> np.ndarray:
    """Per-foot support (F, 2) bool (left, right) from global canonical joints (F, 20, 3) cm:
    the foot's lower joint (ankle or toe, each minus its resting height, the 2nd-percentile
    height of its joint type over the clip) is under ``air_height_cm``."""
    y = np.asarray(joints, float)[:, list(FEET), 1]
    if len(y) == 0:
        return np.zeros((0, 2), bool)
    h = y - foot_rest_heights(y, np.array([0, 1, 0, 1]))
    return np.stack([h[:, :2].min(axis=1) < air_height_cm, h[:, 2:].min(axis=1) < air_height_cm], axis=1)


def trajectory_contacts(traj, detect: str = "height", air_height_cm: float = AIR_HEIGHT_CM) -> np.ndarray:
    """Per-foot support (F, 2) of a predicted trajectory for flight detection, from its
    global canonical joints (the pose moved onto the predicted pelvis): ``detect="height"``
    :func:`support_from_heights`; ``"contacts"`` :func:`stride.feet.contacts.foot_contacts`
    (height + speed; finds flights even where the predicted height is flattened, but makes
    them too long, see the module doc)."""
    if detect == "height":
        return support_from_heights(traj.joints, air_height_cm)
    if detect == "contacts":
        return foot_contacts(traj.joints, traj.fps)
    raise ValueError(f"detect must be 'height' or 'contacts', got {detect!r}")


def apply_flight(traj, contacts=None, gravity: float = GRAVITY_CM_S2, min_flight: float = MIN_FLIGHT,
                 max_flight_s: float = MAX_FLIGHT_S, takeoff_frames: float = TAKEOFF_FRAMES,
                 landing_blend: float = LANDING_BLEND, horizontal: bool = False, fit: str = "ends",
                 detect: str = "height", air_height_cm: float = AIR_HEIGHT_CM):
    """A new :class:`~stride.prediction.core.Trajectory` with ballistic flight phases.

    contacts: (F, 2) bool per-foot support at ``traj.fps``; default
    :func:`trajectory_contacts` with ``detect`` (``"height"``, ``air_height_cm``, or
    ``"contacts"``).  The CM follows the arc (:func:`flight_phase`, other arguments as
    there); the pelvis moves by the same amount.
    """
    c = trajectory_contacts(traj, detect, air_height_cm) if contacts is None else np.asarray(contacts, bool)
    cm, _ = flight_phase(traj.com, c, traj.fps, gravity, min_flight, max_flight_s, takeoff_frames,
                         landing_blend, horizontal, fit)
    delta = cm - traj.com
    return dataclasses.replace(traj, com=cm, pelvis=traj.pelvis + delta)


def airborne_frames(joints, fps: float) -> np.ndarray:
    """(F,) bool: neither foot in contact (:func:`stride.feet.contacts.foot_contacts`, height +
    speed) in global canonical joints (F, 20, 3) cm, e.g. a reference clip's: the
    "reference-airborne" frames on which the flight benchmark measures the height error."""
    return ~foot_contacts(joints, fps).any(axis=1)


__all__ = ["hermite", "bend_normals", "two_bone_ik", "frame_rotation", "leg_deltas", "contact_intervals",
           "ankle_corrections", "stance_heights", "euler_near", "clean_feet", "flight_intervals", "flight_phase",
           "support_from_heights", "trajectory_contacts", "apply_flight", "airborne_frames"]
