"""Live foot planting: the feet of a stream held on the ground while they support, frame by frame,
with no look-ahead (``stride relay``'s default, ``--plant-feet``; the offline counterpart is
:func:`stride.feet.cleanup.clean_feet`).

Input per frame: the output's canonical joints ``(20, 3)`` (cm, Y up, world: the pose under
stride's root) and the frame's time (s).  Output: per foot (left, right) a correction ``(2, 3)`` cm
to add to the ankle, which the relay turns into leg rotations by two-bone IK
(:func:`leg_deltas_one`, :func:`stride.live.humanoid.moved_leg_rotations`).

Per foot, as :func:`stride.feet.contacts.foot_contacts` but causal:

1. *Contact.*  A foot comes down when one of its joints (ankle or toe) is within ``height_cm``
   (4 cm) of its resting height and slower than ``speed_cm_s`` (50 cm/s; backward difference of the
   uncorrected joint).  It stays down while a joint is within ``height_cm``, unless it has been too
   fast for longer than ``hold_s`` (0.05 s: a brief burst of speed does not end a stance, as the
   offline gap filling).  Resting heights: per joint type (ankles, toes), the 2nd-percentile height
   over the last ``rest_s`` seconds of the stream (the minimum so far before one second has passed).
2. *Lock.*  While the foot is down, its anchor (the ankle or the toe, whichever is lower above its
   resting height) is held still horizontally: the correction takes away the anchor's horizontal
   step of every frame (the same joint at both ends of the step, as offline).  A contact starts
   with the correction the foot already has, so the foot never jumps.
3. *Height* (``vertical``).  While down, the vertical correction moves toward the mean over the
   contact so far of (resting height − anchor height), with a Hermite ramp over ``blend_s`` from
   the contact's start: a foot that the network's height leaves floating or sunk is put on the
   floor (offline, one median per whole contact).
4. *Release.*  When the foot lifts, its correction fades to zero over ``blend_s``
   (:data:`BLEND_S`, 0.2 s, the offline clean-up's) with its Hermite weight.
5. *Reach.*  A horizontal correction longer than ``max_reach`` leg lengths (a fifth) is shortened
   to it: a lock held against a root that keeps moving would otherwise stretch the leg without end.

Unlike offline, a contact's correction is not centred over the contact (its future is unknown
live), so a locked foot stays where it touched down.  Per frame the planter and the IK
(:func:`leg_deltas_one`) work on plain floats: numpy's per-call overhead dominates on (3,) vectors.
"""
from __future__ import annotations

import math

import numpy as np

from stride.feet.cleanup import BLEND_FRAMES, SOFT_CM
from stride.feet.contacts import HEIGHT_THRESHOLD_CM, REST_PERCENTILE, SPEED_THRESHOLD_CM_S
from stride.skeleton import FEET

__all__ = ["BLEND_S", "MAX_REACH", "SOFT_CM", "StreamingFootPlanter", "leg_deltas_one"]

MAX_REACH = 0.2
"""Longest correction, in leg lengths (hip to knee to ankle)."""
BLEND_S = BLEND_FRAMES / 100.0
"""Fade-out of a released foot's correction, s: the offline clean-up's blend (0.2 s since session 27;
with its earlier 0.1 s and 0.5 cm soft-IK zone the knees' 99th-percentile jerk rose 30 % on 60 Bandai
clips and 15 % on 36 LAFAN1 clips streamed at 30 fps, with 0.2 s and 4 cm 9 and 4 %; docs/results.md
"Feet in the live relay").  The soft-IK zone is :data:`stride.feet.cleanup.SOFT_CM` (4 cm) too."""
_FEET = list(FEET)  # left ankle, left toe, right ankle, right toe


class _Foot:
    """One foot's state (plain floats: the planter runs once per forwarded frame)."""

    __slots__ = ("down", "corr", "corr_y", "released", "released_y", "release_t", "fast_since", "start_t",
                 "sum_y", "n_y")

    def __init__(self):
        self.down = False
        self.corr = [0.0, 0.0]         # horizontal correction (x, z), cm
        self.corr_y = 0.0              # vertical correction, cm
        self.released, self.released_y = [0.0, 0.0], 0.0  # the corrections at the last release
        self.release_t = -math.inf
        self.fast_since = math.inf     # since when a down foot has been too fast
        self.start_t = 0.0
        self.sum_y, self.n_y = 0.0, 0  # (resting height - anchor height) summed over the contact


class StreamingFootPlanter:
    """Per-frame foot planting of a live stream (see the module doc).

    Args:
        height_cm, speed_cm_s: the contact test of step 1 (cm above the resting height, cm/s).
        blend_s: the ramp of the height correction and the fade-out of a released foot's, s.
        rest_s: seconds of stream the resting heights are taken over.
        leg_cm: leg length for ``max_reach``, cm (default: measured on the first frame after each
            :meth:`reset`).
        max_reach: longest horizontal correction, leg lengths.
        hold_s: how long a down foot may be too fast before it counts as lifted, s.
        vertical: also correct the height (step 3); False: horizontal only.
    """

    _RING = 2048  # frames of foot heights kept for the resting heights (20 s at 100 Hz)

    def __init__(self, height_cm: float = HEIGHT_THRESHOLD_CM, speed_cm_s: float = SPEED_THRESHOLD_CM_S,
                 blend_s: float = BLEND_S, rest_s: float = 10.0, leg_cm: float | None = None,
                 max_reach: float = MAX_REACH, hold_s: float = 0.05, vertical: bool = True):
        if not (height_cm > 0 and speed_cm_s > 0 and blend_s > 0 and rest_s > 0 and max_reach > 0 and hold_s >= 0):
            raise ValueError("height_cm, speed_cm_s, blend_s, rest_s and max_reach must be positive, hold_s >= 0")
        self.height_cm, self.speed_cm_s, self.blend_s = float(height_cm), float(speed_cm_s), float(blend_s)
        self.rest_s, self.max_reach, self._user_leg = float(rest_s), float(max_reach), leg_cm
        self.hold_s, self.vertical = float(hold_s), bool(vertical)
        self._ring_t = np.full(self._RING, -np.inf)
        self._ring_y = np.zeros((self._RING, 4))
        self._n = 0          # frames stored in the ring so far
        self._rest: list | None = None
        self._rest_at = -math.inf
        self.reset()

    def reset(self) -> None:
        """Forget the feet's state and a measured leg length (a new stream, maybe another performer, or
        the root jumped); resting heights are kept until the stream's time goes back."""
        self.leg_cm = self._user_leg
        self._prev: list | None = None   # [4][3] uncorrected foot joints of the last frame
        self._prev_t = 0.0
        self._feet = (_Foot(), _Foot())

    @property
    def contacts(self) -> np.ndarray:
        """``(2,)`` bool: which feet (left, right) were down on the last frame."""
        return np.array([f.down for f in self._feet])

    def step(self, joints: np.ndarray, t: float) -> np.ndarray:
        """The ankle corrections ``(2, 3)`` cm (left, right) for the frame ``joints`` ``(20, 3)``
        (canonical cm, world) at time ``t`` (s, increasing)."""
        joints = np.asarray(joints, dtype=float)
        if self.leg_cm is None:
            from stride.skeleton.body import leg_length

            self.leg_cm = float(leg_length(joints[None]))
        feet = joints[_FEET].tolist()
        rest = self._rest_heights(joints[_FEET, 1], t)
        h = [p[1] - r for p, r in zip(feet, rest)]
        prev, dt = self._prev, max(t - self._prev_t, 1e-3)
        if prev is None:
            ok = [x < self.height_cm for x in h]
        else:
            ok = [x < self.height_cm and math.dist(p, q) < self.speed_cm_s * dt for x, p, q in zip(h, feet, prev)]
        for side, foot in enumerate(self._feet):
            self._update(foot, 2 * side, feet, h, ok[2 * side] or ok[2 * side + 1], t)
        self._prev, self._prev_t = feet, t
        return np.array([[f.corr[0], f.corr_y, f.corr[1]] for f in self._feet])

    def _update(self, foot: _Foot, a: int, feet: list, h: list, ok: bool, t: float) -> None:
        """One foot's step: ``a`` is its ankle's index in ``feet`` (the toe's is a + 1)."""
        j = a + 1 if h[a + 1] < h[a] else a  # the anchor: the lower of ankle and toe above its rest
        if foot.down:  # stays down while low, unless too fast for longer than hold_s
            if ok:
                foot.fast_since = math.inf
            elif foot.fast_since == math.inf:
                foot.fast_since = t
            down = min(h[a], h[a + 1]) < self.height_cm and t - foot.fast_since < self.hold_s
        else:
            down = ok
            if down:
                foot.start_t, foot.sum_y, foot.n_y, foot.fast_since = t, 0.0, 0, math.inf
        if down:
            if foot.down:
                c = foot.corr
                c[0] -= feet[j][0] - self._prev[j][0]
                c[1] -= feet[j][2] - self._prev[j][2]
                n, reach = math.hypot(c[0], c[1]), self.max_reach * self.leg_cm
                if n > reach:
                    c[0], c[1] = c[0] * reach / n, c[1] * reach / n
            if self.vertical:
                foot.sum_y -= h[j]
                foot.n_y += 1
                w = _hermite((t - foot.start_t) / self.blend_s)
                foot.corr_y = (1.0 - w) * foot.corr_y + w * foot.sum_y / foot.n_y
        else:
            if foot.down:
                foot.released, foot.released_y, foot.release_t = list(foot.corr), foot.corr_y, t
            w = 1.0 - _hermite((t - foot.release_t) / self.blend_s)
            foot.corr = [w * foot.released[0], w * foot.released[1]]
            foot.corr_y = w * foot.released_y
        foot.down = down

    def _rest_heights(self, y: np.ndarray, t: float) -> list:
        """The resting heights ``[4]`` of the foot joints (FEET order), updated every 0.1 s."""
        if self._n and t < self._ring_t[(self._n - 1) % self._RING]:  # time went back: another stream
            self._ring_t[:] = -np.inf
            self._n = 0
        i = self._n % self._RING
        self._ring_t[i], self._ring_y[i] = t, y
        self._n += 1
        if self._rest is None or self._n == 1 or t - self._rest_at >= 0.1:
            keep = self._ring_t >= t - self.rest_s
            ys, span = self._ring_y[keep], t - self._ring_t[keep].min()
            low = np.percentile(ys, REST_PERCENTILE, axis=0) if span >= 1.0 else ys.min(axis=0)
            ankle, toe = min(low[0], low[2]), min(low[1], low[3])  # one per joint type
            self._rest, self._rest_at = [ankle, toe, ankle, toe], t
        return self._rest


def _hermite(s: float) -> float:
    """:func:`stride.feet.cleanup.hermite` of one number."""
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


# ----------------------------------------------------------------------------------------
# Two-bone IK for one frame, on plain floats: :func:`stride.feet.cleanup.leg_deltas` for a single
# leg and frame, with the same conventions and results, about thirty times faster (numpy's
# per-call overhead dominates on (3,) vectors).

_EPS = 1e-9


def _sub(p, q):
    return (p[0] - q[0], p[1] - q[1], p[2] - q[2])


def _dot(p, q) -> float:
    return p[0] * q[0] + p[1] * q[1] + p[2] * q[2]


def _cross(p, q):
    return (p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0])


def _scaled(p, k: float):
    return (p[0] * k, p[1] * k, p[2] * k)


def _unit(p, fallback=None):
    n = math.sqrt(_dot(p, p))
    if n > _EPS:
        return _scaled(p, 1.0 / n)
    return (0.0, 0.0, 0.0) if fallback is None else _unit(fallback)


def _perpendicular(u):
    """A unit vector perpendicular to ``u`` (as :func:`stride.feet.cleanup._any_perpendicular`)."""
    k = min(range(3), key=lambda i: abs(u[i]))
    return _unit(_cross(u, tuple(1.0 if i == k else 0.0 for i in range(3))))


def _basis(v, n) -> np.ndarray:
    e1 = _unit(v)
    e2 = _sub(n, _scaled(e1, _dot(n, e1)))
    e2 = _unit(e2) if math.sqrt(_dot(e2, e2)) > _EPS else _perpendicular(e1)
    return np.array([e1, e2, _cross(e1, e2)]).T  # columns


def _bend_normal(th, ha, pole):
    """Unit normal of the leg's bending plane (thigh ``th``, hip-to-ankle ``ha``), as
    :func:`stride.feet.cleanup.bend_normals` for one frame: for a straight leg, the plane holding ``pole``."""
    n = _cross(ha, th)
    if math.sqrt(_dot(n, n)) > 1e-6 * max(math.sqrt(_dot(ha, ha)) * math.sqrt(_dot(th, th)), _EPS):
        return _unit(n)
    u0 = _unit(ha, fallback=th)
    n = _cross(u0, pole)
    return _unit(n) if math.sqrt(_dot(n, n)) > _EPS else _perpendicular(u0)


def _soft_distance(d: float, a: float, b: float, l_ha: float, soft: float) -> float:
    """The hip-target distance the leg goes for: :func:`stride.feet.cleanup.two_bone_ik`'s soft zone,
    then clipped to what thigh ``a`` and shin ``b`` reach; ``l_ha`` is the input's hip-ankle distance."""
    if soft > 0:
        L = a + b
        e = max(L - soft, min(l_ha, L))
        z = L - e
        if d > e and z > _EPS:
            d = e + z * (1.0 - math.exp(-(d - e) / z))
    return min(max(d, abs(a - b)), a + b)


def leg_deltas_one(hip, knee, ankle, target, pole, soft: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """World rotation deltas ``(D_hip (3, 3), D_knee (3, 3))`` of the thigh and the shin that put the
    ankle on ``target``: :func:`stride.feet.cleanup.leg_deltas` for one frame (points ``(3,)``, arrays
    or sequences of floats, any length unit), the knee kept in the leg's bending plane, or for a
    straight leg in the plane holding ``pole`` (3,) (the knee bends toward it)."""
    if isinstance(hip, np.ndarray):
        hip, knee, ankle, target, pole = (np.asarray(p, dtype=float).tolist() for p in (hip, knee, ankle, target, pole))
    th, sh, ha = _sub(knee, hip), _sub(ankle, knee), _sub(ankle, hip)
    a, b = math.sqrt(_dot(th, th)), math.sqrt(_dot(sh, sh))
    n = _bend_normal(th, ha, pole)
    d_vec = _sub(target, hip)
    u = _unit(d_vec, fallback=_unit(ha, fallback=th))
    d = _soft_distance(math.sqrt(_dot(d_vec, d_vec)), a, b, math.sqrt(_dot(ha, ha)), soft)
    w = _cross(n, u)  # in the plane, toward the knee
    w = _unit(w) if math.sqrt(_dot(w, w)) > _EPS else _perpendicular(u)
    cos_h = min(max((a * a + d * d - b * b) / max(2.0 * a * d, _EPS), -1.0), 1.0)
    sin_h = math.sqrt(1.0 - cos_h * cos_h)
    new_knee = tuple(hip[i] + a * (cos_h * u[i] + sin_h * w[i]) for i in range(3))
    to_reach = tuple(hip[i] + d * u[i] - new_knee[i] for i in range(3))
    shin_dir = _unit(to_reach) if math.sqrt(_dot(to_reach, to_reach)) > _EPS else u
    new_ankle = tuple(new_knee[i] + b * shin_dir[i] for i in range(3))
    u_new = _unit(_sub(new_ankle, hip), fallback=_unit(d_vec, fallback=ha))
    n_new = _sub(n, _scaled(u_new, _dot(n, u_new)))
    n_new = _unit(n_new) if math.sqrt(_dot(n_new, n_new)) > _EPS else _perpendicular(u_new)
    d_hip = _basis(_sub(new_knee, hip), n_new) @ _basis(th, n).T
    shin = (d_hip @ sh).tolist()
    d_knee = _basis(_sub(new_ankle, new_knee), n_new) @ _basis(shin, n_new).T
    return d_hip, d_knee
