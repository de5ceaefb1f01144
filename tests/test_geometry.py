"""stride.geometry against scipy.spatial.transform.Rotation (the conventions it replaces)."""
import itertools
import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from stride import geometry as g
from stride.io import read_bvh, sample_path

N = 4000
TAIT_BRYAN = ["".join(p) for p in itertools.permutations("XYZ")]
ALL_ORDERS = ["".join(p) for n in (1, 2, 3) for p in itertools.permutations("XYZ", n)]


@pytest.fixture(scope="module")
def quats():
    return Rotation.random(N, random_state=7).as_quat()


def euler_angles(n: int, k: int, seed: int = 0) -> np.ndarray:
    """``(n, k)`` degrees: uniform, plus (for k = 3) middle angles at and very near ±90 (gimbal
    lock) and angles at exact multiples of 90."""
    rng = np.random.default_rng(seed)
    a = rng.uniform(-360, 360, (n, k))
    if k == 3:
        m = n // 4
        a[:m, 1] = rng.choice([-90.0, 90.0], m) + rng.choice([0.0, 1e-9, -1e-7, 1e-5, 1e-3, -0.1], m)
        a[m:2 * m] = 90.0 * rng.integers(-4, 5, (m, 3))
    return a


def scipy_euler(order, angles):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # gimbal lock
        return Rotation.from_euler(order, angles, degrees=True)


def angle_diff(a, b):
    d = np.abs(a - b) % 360.0
    return np.minimum(d, 360.0 - d)


@pytest.mark.parametrize("order", ALL_ORDERS)
def test_euler_to_matrix_and_quat_match_scipy(order):
    a = euler_angles(N, len(order))
    r = scipy_euler(order, a)
    np.testing.assert_allclose(g.euler_to_matrix(a, order), r.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(g.euler_to_quat(a, order), r.as_quat(), atol=1e-12)  # same sign
    np.testing.assert_allclose(g.euler_to_matrix(np.radians(a), order, degrees=False), r.as_matrix(), atol=1e-12)


@pytest.mark.parametrize("order", TAIT_BRYAN)
def test_to_euler_matches_scipy_away_from_gimbal_lock(order, quats):
    ref = Rotation.from_quat(quats).as_euler(order, degrees=True)
    ok = np.abs(np.abs(ref[:, 1]) - 90.0) > 1e-3
    mats = Rotation.from_quat(quats).as_matrix()
    for got in (g.quat_to_euler(quats, order), g.matrix_to_euler(mats, order)):
        assert np.abs(got[ok] - ref[ok]).max() < 1e-9
    rad = g.quat_to_euler(quats, order, degrees=False)
    assert np.abs(rad[ok] - Rotation.from_quat(quats).as_euler(order)[ok]).max() < 1e-11


@pytest.mark.parametrize("order", TAIT_BRYAN)
def test_matrix_euler_matrix_round_trips(order):
    a = euler_angles(N, 3, seed=1)
    mats = g.euler_to_matrix(a, order)
    e = g.matrix_to_euler(mats, order)
    assert np.all(np.abs(e) <= 180.0) and np.all(np.abs(e[:, 1]) <= 90.0)
    err = np.abs(g.euler_to_matrix(e, order) - mats).max(axis=(1, 2))
    assert err.max() < 1e-6  # within GIMBAL_EPS of the lock: the third angle is snapped to 0
    locked = np.abs(np.abs(e[:, 1]) - 90.0) < np.degrees(g.GIMBAL_EPS)
    assert err[~locked].max() < 1e-12
    np.testing.assert_array_equal(e[locked, 2], 0.0)  # like scipy: third angle set to zero
    # the same rotation as scipy's angles (which may differ by branch at the lock)
    sc = Rotation.from_matrix(mats)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = sc.as_euler(order, degrees=True)
    assert angle_diff(e, ref).max() < 1e-9
    q = g.euler_to_quat(a, order)
    np.testing.assert_allclose(g.euler_to_matrix(g.quat_to_euler(-2.5 * q, order), order), mats, atol=1e-6)  # any scale, sign


def test_quat_matrix_conversions_match_scipy(quats):
    r = Rotation.from_quat(quats)
    np.testing.assert_allclose(g.quat_to_matrix(quats), r.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(g.quat_to_matrix(3.0 * quats), r.as_matrix(), atol=1e-14)  # normalised
    mats = r.as_matrix()
    q = g.matrix_to_quat(mats)
    np.testing.assert_allclose(q, Rotation.from_matrix(mats).as_quat(), atol=1e-14)  # same sign as scipy
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1.0, atol=1e-15)
    np.testing.assert_allclose(g.quat_to_matrix(q), mats, atol=1e-14)
    # every Shepperd branch: rotations by ~180 degrees about each axis, and the identity
    special = g.euler_to_matrix(np.array([[180, 0, 0], [0, 180, 0], [0, 0, 180], [0, 0, 0], [179.9, 0.1, 0.2]]), "XYZ")
    np.testing.assert_allclose(g.matrix_to_quat(special), Rotation.from_matrix(special).as_quat(), atol=1e-14)


def test_multiply_inverse_apply_match_scipy(quats):
    p, q = quats[: N // 2], quats[N // 2:]
    rp, rq = Rotation.from_quat(p), Rotation.from_quat(q)
    np.testing.assert_allclose(g.quat_multiply(p, q), (rp * rq).as_quat(), atol=1e-14)
    np.testing.assert_allclose(g.quat_to_matrix(g.quat_multiply(p, q)),
                               g.quat_to_matrix(p) @ g.quat_to_matrix(q), atol=1e-14)
    np.testing.assert_allclose(g.quat_inverse(p), rp.inv().as_quat(), atol=0)
    v = np.random.default_rng(2).normal(size=(N // 2, 3))
    np.testing.assert_allclose(g.quat_apply(p, v), rp.apply(v), atol=1e-13)
    np.testing.assert_allclose(g.quat_apply(p, [1.0, -2.0, 3.0]), rp.apply([1.0, -2.0, 3.0]), atol=1e-13)
    np.testing.assert_allclose(g.quat_apply(g.quat_inverse(p), v), rp.inv().apply(v), atol=1e-13)
    np.testing.assert_allclose(g.quat_apply(g.identity(len(v)), v), v, atol=0)


def test_slerp_is_the_geodesic(quats):
    q0, q1 = quats[: N // 2], quats[N // 2:]
    q1 = np.where(np.arange(len(q1))[:, None] % 2 == 0, -q1, q1)  # either sign of the end
    t = np.random.default_rng(4).uniform(0, 1, len(q0))
    r0 = Rotation.from_quat(q0)
    ref = r0 * Rotation.from_rotvec(t[:, None] * (r0.inv() * Rotation.from_quat(q1)).as_rotvec())
    out = g.slerp(q0, q1, t)
    np.testing.assert_allclose(g.quat_to_matrix(out), ref.as_matrix(), atol=1e-12)
    np.testing.assert_allclose(g.slerp(q0, q1, 0.0), q0, atol=1e-15)
    np.testing.assert_allclose(g.slerp(q0, q0, 0.3), q0, atol=1e-15)


def test_vectorised_over_leading_axes(quats):
    q = quats[:60].reshape(3, 4, 5, 4)
    assert g.quat_to_matrix(q).shape == (3, 4, 5, 3, 3)
    np.testing.assert_array_equal(g.matrix_to_quat(g.quat_to_matrix(q)).reshape(-1, 4),
                                  g.matrix_to_quat(g.quat_to_matrix(quats[:60])))
    e = g.quat_to_euler(q, "ZXY")
    assert e.shape == (3, 4, 5, 3)
    np.testing.assert_array_equal(g.euler_to_quat(e, "ZXY").reshape(-1, 4), g.euler_to_quat(e.reshape(-1, 3), "ZXY"))
    assert g.euler_to_matrix([10.0, 20.0, 30.0], "ZXY").shape == (3, 3)
    assert g.matrix_to_euler(np.eye(3), "ZXY").shape == (3,)
    assert g.quat_apply(q, np.ones(3)).shape == (3, 4, 5, 3)
    assert g.quat_multiply(q, g.identity()).shape == (3, 4, 5, 4)
    assert g.identity().shape == (4,) and g.identity(5).shape == (5, 4) and g.identity((2, 3)).shape == (2, 3, 4)
    assert g.euler_to_quat(np.zeros((0, 3)), "XYZ").shape == (0, 4)
    assert g.matrix_to_quat(np.zeros((0, 2, 3, 3))).shape == (0, 2, 4)


def test_hand_values():
    s = np.sqrt(0.5)
    rx = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)
    ry = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], dtype=float)
    rz = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], dtype=float)
    for k, (axis, mat) in enumerate(zip("XYZ", (rx, ry, rz))):
        np.testing.assert_allclose(g.euler_to_matrix([90.0], axis), mat, atol=1e-15)
        quat = np.array([0.0, 0.0, 0.0, s])
        quat[k] = s
        np.testing.assert_allclose(g.euler_to_quat([90.0], axis), quat, atol=1e-15)
        np.testing.assert_allclose(g.matrix_to_quat(mat), quat, atol=1e-15)
        np.testing.assert_allclose(g.quat_to_matrix(quat), mat, atol=1e-15)
        np.testing.assert_allclose(g.quat_apply(quat, np.eye(3)[(k + 1) % 3]), np.eye(3)[(k + 2) % 3], atol=1e-15)
    # intrinsic, in channel order: ZXY means Rz @ Rx @ Ry
    np.testing.assert_allclose(g.euler_to_matrix([90.0, 90.0, 90.0], "ZXY"), rz @ rx @ ry, atol=1e-15)
    np.testing.assert_allclose(g.euler_to_matrix([90.0, 90.0], "YZ"), ry @ rz, atol=1e-15)
    np.testing.assert_allclose(g.matrix_to_euler(rz @ ry, "ZXY"), [90.0, 0.0, 90.0], atol=1e-12)
    # gimbal lock (middle angle 90): only a + c (ZXY) or a - c (ZYX) is defined; c is set to 0
    np.testing.assert_allclose(g.matrix_to_euler(rz @ rx @ ry, "ZXY"), [-180.0, 90.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(g.matrix_to_euler(rz @ ry @ rx, "ZYX"), [0.0, 90.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(g.matrix_to_euler(rx, "XYZ"), [90.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(g.quat_to_euler(g.euler_to_quat([10.0, 20.0, 30.0], "YXZ"), "YXZ"),
                               [10.0, 20.0, 30.0], atol=1e-12)


@pytest.mark.parametrize("bad", ["ZZX", "xyz", "XYW", "", "XYZX", 3])
def test_bad_orders(bad):
    with pytest.raises(ValueError):
        g.euler_to_matrix(np.zeros(3), bad)
    with pytest.raises(ValueError):
        g.quat_to_euler(g.identity(), bad)


def test_bad_shapes():
    with pytest.raises(ValueError):
        g.euler_to_matrix(np.zeros(2), "XYZ")
    with pytest.raises(ValueError):
        g.euler_to_quat(0.0, "X")
    with pytest.raises(ValueError):
        g.matrix_to_euler(np.eye(3), "ZX")  # to Euler needs 3 axes


def test_motion_rotations_match_scipy():
    m = read_bvh(sample_path("bandai_walk"))
    for order, (joints, cols) in m._rot_groups.items():
        ref = Rotation.from_euler(order, m.channel_values[:, cols].reshape(-1, len(order)), degrees=True)
        np.testing.assert_allclose(m.local_rotations[:, joints].reshape(-1, 4), ref.as_quat(), atol=1e-14)
    rot, _ = m._forward_kinematics()
    np.testing.assert_allclose(m.global_rotations().reshape(-1, 4),
                               Rotation.from_matrix(rot.reshape(-1, 3, 3)).as_quat(), atol=1e-14)


def test_quat_continuous_keeps_the_rotations_and_removes_the_sign_jumps():
    from stride.geometry import euler_to_quat, quat_continuous, quat_to_matrix

    q = euler_to_quat(np.stack([np.linspace(0, 720, 50), np.zeros(50), np.zeros(50)], axis=-1), "ZXY")
    q = np.stack([q, -q], axis=1)  # (50, 2, 4): two joints, one starting on the other hemisphere
    q[10:20] *= -1.0
    out = quat_continuous(q)
    np.testing.assert_allclose(quat_to_matrix(out), quat_to_matrix(q), atol=1e-12)
    assert (np.sum(out[1:] * out[:-1], axis=-1) > 0).all()
    np.testing.assert_array_equal(out[0], q[0])  # the first frame is kept
