"""Rotations with numpy: quaternions, rotation matrices and Euler angles.

Conventions (those of the BVH format and of :mod:`stride.io`; they are scipy's
``Rotation``'s, and the results match it to rounding):

- Quaternions are scalar-last ``(x, y, z, w)``.  The conversions from a quaternion accept any
  non-zero norm; :func:`quat_multiply`, :func:`quat_inverse` and :func:`slerp` expect unit
  quaternions.  ``q`` and ``-q`` are the same rotation: the functions that return quaternions
  say which sign they give.
- Rotation matrices act on column vectors, ``v' = R @ v``; the quaternion product ``p * q``
  (:func:`quat_multiply`) is the matrix product ``R(p) @ R(q)``.
- Euler angles are intrinsic, in the order given (the BVH channel order): ``"ZXY"`` means
  ``R = Rz(a[0]) @ Rx(a[1]) @ Ry(a[2])``, scipy's ``Rotation.from_euler("ZXY", a)``.  An order
  is 1 to 3 distinct axes from ``"XYZ"`` (upper case); converting *to* Euler angles needs all 3.
  Angles are in degrees unless ``degrees=False``.
- Every function is vectorised over (and broadcasts) the leading axes ``...``.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["identity", "euler_to_matrix", "euler_to_quat", "matrix_to_euler", "quat_to_euler",
           "quat_to_matrix", "matrix_to_quat", "quat_multiply", "quat_inverse", "quat_apply", "slerp",
           "axis_angle_to_matrix", "unit", "to_heading_frame", "from_heading_frame"]

_AXIS = {"X": 0, "Y": 1, "Z": 2}
GIMBAL_EPS = 1e-7
"""Radians from gimbal lock (middle angle at ±90°) below which the third angle is set to 0."""


def _check_order(order: str, three: bool = False) -> str:
    if not (isinstance(order, str) and 1 <= len(order) <= 3 and set(order) <= set("XYZ")
            and len(set(order)) == len(order)) or (three and len(order) != 3):
        raise ValueError(f"Euler order must be {'3' if three else '1 to 3'} distinct axes from 'XYZ' "
                         f"(intrinsic, upper case), got {order!r}")
    return order


def _angles(angles, order: str, degrees: bool) -> np.ndarray:
    _check_order(order)
    a = np.asarray(angles, dtype=np.float64)
    if a.ndim == 0 or a.shape[-1] != len(order):
        raise ValueError(f"angles of shape {a.shape} do not end in {len(order)} (order {order!r})")
    return np.radians(a) if degrees else a


def identity(shape: int | tuple[int, ...] = ()) -> np.ndarray:
    """``(*shape, 4)`` identity quaternions ``(0, 0, 0, 1)``."""
    shape = (int(shape),) if np.ndim(shape) == 0 else tuple(shape)
    q = np.zeros(shape + (4,))
    q[..., 3] = 1.0
    return q


def euler_to_matrix(angles, order: str, degrees: bool = True) -> np.ndarray:
    """``(..., len(order))`` intrinsic Euler angles → ``(..., 3, 3)`` rotation matrices,
    the product of the per-axis rotations in ``order``."""
    rad = np.moveaxis(_angles(angles, order, degrees), -1, 0).copy()  # (len(order), ...): contiguous
    m = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]  # entries: scalars, then (...) arrays
    for k, axis in enumerate(order):
        # m @ R_axis: R has cos at (i, i) and (j, j), -sin at (i, j), sin at (j, i); column `axis` stays
        a = _AXIS[axis]
        i, j = (a + 1) % 3, (a + 2) % 3
        c, s = np.cos(rad[k]), np.sin(rad[k])
        for row in m:
            row[i], row[j] = row[i] * c + row[j] * s, row[j] * c - row[i] * s
    shape = rad.shape[1:]
    return np.stack([np.broadcast_to(e, shape) for row in m for e in row], axis=-1).reshape(shape + (3, 3))


def euler_to_quat(angles, order: str, degrees: bool = True) -> np.ndarray:
    """``(..., len(order))`` intrinsic Euler angles → ``(..., 4)`` quaternions, the product of
    the per-axis quaternions ``(sin(a/2) axis, cos(a/2))`` in ``order`` (scipy's sign)."""
    rad = _angles(angles, order, degrees)
    q = None
    for k, axis in enumerate(order):
        qk = np.zeros(rad.shape[:-1] + (4,))
        qk[..., 3] = np.cos(rad[..., k] / 2.0)
        qk[..., _AXIS[axis]] = np.sin(rad[..., k] / 2.0)
        q = qk if q is None else quat_multiply(q, qk)
    return q


def quat_to_euler(quat, order: str, degrees: bool = True) -> np.ndarray:
    """``(..., 4)`` quaternions → ``(..., 3)`` intrinsic Euler angles for a 3-axis ``order``.

    The first and third angles are in [-180, 180] (180 only by rounding), the middle one in
    [-90, 90].  Within :data:`GIMBAL_EPS` of gimbal lock (middle angle ±90°) the third angle is
    set to 0 and the first one carries the whole rotation about the locked axis, as in scipy
    (the angles then reproduce the rotation to about 1e-7).  The algorithm is scipy's
    (Bernardes & Viollet 2022, all ``arctan2``: accurate near gimbal lock too).
    """
    q = np.asarray(quat, dtype=np.float64)
    # The intrinsic order equals the extrinsic one with the axes reversed, which the method handles.
    i, j, k = (_AXIS[a] for a in reversed(_check_order(order, three=True)))
    sign = (i - j) * (j - k) * (k - i) // 2  # +1 for cyclic orders (XYZ, YZX, ZXY), else -1
    w = q[..., 3]
    a, b = w - q[..., j], q[..., i] + q[..., k] * sign
    c, d = q[..., j] + w, q[..., k] * sign - q[..., i]
    half_sum, half_diff = np.arctan2(b, a), np.arctan2(d, c)
    middle = 2.0 * np.arctan2(np.hypot(c, d), np.hypot(a, b))  # in [0, pi]
    near0, near_pi = np.abs(middle) <= GIMBAL_EPS, np.abs(middle - np.pi) <= GIMBAL_EPS
    lock = near0 | near_pi
    first = np.where(lock, 2.0 * np.where(near0, half_sum, half_diff), half_sum + half_diff) * sign
    third = np.where(lock, 0.0, half_sum - half_diff)
    angles = np.stack([first, middle - np.pi / 2, third], axis=-1)
    angles = (angles + np.pi) % (2 * np.pi) - np.pi
    return np.degrees(angles) if degrees else angles


def matrix_to_euler(mat, order: str, degrees: bool = True) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices → ``(..., 3)`` intrinsic Euler angles for a 3-axis
    ``order`` (ranges and gimbal lock as :func:`quat_to_euler`)."""
    return quat_to_euler(matrix_to_quat(mat), order, degrees)


def quat_to_matrix(quat) -> np.ndarray:
    """``(..., 4)`` quaternions (normalised first) → ``(..., 3, 3)`` rotation matrices."""
    q = np.asarray(quat, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    m = np.stack([x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw),
                  2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw),
                  2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2], axis=-1)
    return m.reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(mat) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices → ``(..., 4)`` unit quaternions.

    Shepperd's method: the formula is picked by the largest of the diagonal and the trace, so
    that it never divides by a small number.  Sign: that picked component is positive (``w``
    when the trace is largest), as scipy's ``from_matrix``.  Matrices are assumed to be
    rotations (not checked, not re-orthogonalised).
    """
    m = np.asarray(mat, dtype=np.float64)
    if m.shape == (3, 3):  # one matrix (the relay's legs, per frame): the same on floats, ~20x faster
        return _matrix_to_quat_one(m.tolist())
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    cases = np.stack([  # (..., case, xyzw)
        np.stack([1 - tr + 2 * m00, m10 + m01, m20 + m02, m21 - m12], axis=-1),
        np.stack([m10 + m01, 1 - tr + 2 * m11, m21 + m12, m02 - m20], axis=-1),
        np.stack([m20 + m02, m21 + m12, 1 - tr + 2 * m22, m10 - m01], axis=-1),
        np.stack([m21 - m12, m02 - m20, m10 - m01, 1 + tr], axis=-1)], axis=-2)
    choice = np.argmax(np.stack([m00, m11, m22, tr], axis=-1), axis=-1)
    q = np.take_along_axis(cases, choice[..., None, None], axis=-2)[..., 0, :]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _matrix_to_quat_one(m: list) -> np.ndarray:
    """:func:`matrix_to_quat` of one matrix given as nested lists."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = m
    tr = m00 + m11 + m22
    cases = ((1 - tr + 2 * m00, m10 + m01, m20 + m02, m21 - m12),
             (m10 + m01, 1 - tr + 2 * m11, m21 + m12, m02 - m20),
             (m20 + m02, m21 + m12, 1 - tr + 2 * m22, m10 - m01),
             (m21 - m12, m02 - m20, m10 - m01, 1 + tr))
    diag = (m00, m11, m22, tr)
    q = cases[max(range(4), key=diag.__getitem__)]  # first of equal maxima, as np.argmax
    n = math.sqrt(sum(v * v for v in q))
    return np.array([v / n for v in q])


def quat_multiply(p, q) -> np.ndarray:
    """``(..., 4)`` product ``p * q`` of quaternions (``q`` applied first, then ``p``)."""
    p, q = np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64)
    px, py, pz, pw = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qx, qy, qz, qw = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([pw * qx + qw * px + (py * qz - pz * qy),
                     pw * qy + qw * py + (pz * qx - px * qz),
                     pw * qz + qw * pz + (px * qy - py * qx),
                     pw * qw - px * qx - py * qy - pz * qz], axis=-1)


def quat_inverse(quat) -> np.ndarray:
    """``(..., 4)`` inverse rotations of unit quaternions: the conjugates ``(-x, -y, -z, w)``."""
    q = np.array(quat, dtype=np.float64)
    q[..., :3] *= -1.0
    return q


def quat_apply(quat, v) -> np.ndarray:
    """Rotate vectors: quaternions ``(..., 4)`` (normalised first) and vectors ``(..., 3)``,
    broadcast → ``(..., 3)``."""
    return (quat_to_matrix(quat) @ np.asarray(v, dtype=np.float64)[..., None])[..., 0]


def quat_continuous(quat) -> np.ndarray:
    """Quaternions ``(F, ..., 4)`` with each one's sign flipped where needed so that neighbours
    along the first axis (frames) lie in the same hemisphere (a positive dot product): the same
    rotations, no 360° jump when a player interpolates them.  The first frame is kept."""
    q = np.array(quat, dtype=np.float64)
    flip = np.sum(q[1:] * q[:-1], axis=-1) < 0
    odd = np.cumsum(np.concatenate([np.zeros((1,) + flip.shape[1:], bool), flip]), axis=0) % 2 == 1
    q[odd] *= -1.0
    return q


def slerp(q0, q1, t) -> np.ndarray:
    """Spherical linear interpolation of unit quaternions ``(..., 4)`` along the shorter arc,
    with weights ``t`` (broadcast to ``...``; 0 gives ``q0``, 1 gives ``q1`` or ``-q1``) →
    ``(..., 4)`` unit quaternions."""
    q0, q1, t = (np.asarray(x, dtype=np.float64) for x in (q0, q1, t))
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[..., None] < 0, -q1, q1)
    theta = np.arccos(np.clip(np.abs(dot), 0.0, 1.0))
    s = np.sin(theta)
    small = s < 1e-9
    s = np.where(small, 1.0, s)
    a = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / s)
    b = np.where(small, t, np.sin(t * theta) / s)
    q = a[..., None] * q0 + b[..., None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def axis_angle_to_matrix(axis, angle) -> np.ndarray:
    """Rotations by ``angle`` ``(...)`` radians about unit ``axis`` ``(..., 3)`` →
    ``(..., 3, 3)`` (Rodrigues: R = cos·I + sin·K + (1 − cos)·k kᵀ, K the cross-product matrix of k)."""
    k, angle = np.asarray(axis, dtype=np.float64), np.asarray(angle, dtype=np.float64)
    cos, sin = np.cos(angle)[..., None, None], np.sin(angle)[..., None, None]
    K = np.zeros(k.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K -= K.swapaxes(-1, -2)
    return cos * np.eye(3) + sin * K + (1.0 - cos) * k[..., :, None] * k[..., None, :]


def unit(v, fallback=None, eps: float = 1e-9) -> np.ndarray:
    """Unit vectors ``(..., 3)`` along ``v``; rows shorter than ``eps`` take ``fallback``
    (broadcast to ``v``, normalised the same way) when given, else stay 0."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    out = np.divide(v, n, out=np.zeros_like(v), where=n > eps)
    if fallback is not None:
        bad = n[..., 0] <= eps
        if bad.any():
            out[bad] = unit(np.broadcast_to(fallback, v.shape)[bad], eps=eps)
    return out


# Headings.  A heading θ (radians, about +Y) has forward (sin θ, 0, cos θ) and lateral
# (cos θ, 0, −sin θ): θ = 0 faces +Z with the body's left towards +X (stride's canonical frame).

def to_heading_frame(x, z, theta):
    """World horizontal components ``x``, ``z`` → ``(forward, lateral)`` in the heading frame θ
    (all broadcast together)."""
    c, s = np.cos(theta), np.sin(theta)
    return x * s + z * c, x * c - z * s


def from_heading_frame(forward, lateral, theta):
    """``(forward, lateral)`` in the heading frame θ → world horizontal ``(x, z)`` (the inverse of
    :func:`to_heading_frame`)."""
    c, s = np.cos(theta), np.sin(theta)
    return forward * s + lateral * c, forward * c - lateral * s
