"""Metrics of stride.evaluation.metrics: analytic values on synthetic trajectories, zeros on a real clip."""
from pathlib import Path

import numpy as np
import pytest

from stride.evaluation import metrics as m
from stride.skeleton import FEET, LEFT_HIP, RIGHT_HIP

FPS = 100
BANDAI_WALK = Path(__file__).resolve().parents[1] / "src" / "stride" / "data" / "bandai_walk.bvh"


def straight(n=1201, speed=1.0, theta=0.0):
    """Reference walking straight at ``speed`` cm/frame along heading theta, and its forward
    and lateral unit vectors."""
    f = np.array([np.sin(theta), 0.0, np.cos(theta)])
    lat = np.array([np.cos(theta), 0.0, -np.sin(theta)])
    t = np.arange(n)[:, None]
    ref = np.array([30.0, 90.0, -40.0]) + t * speed * f
    return ref, f, lat, t


def joints_for(traj, theta=0.0):
    """Canonical joints (F, 20, 3) with every joint on ``traj`` except hips facing theta."""
    j = np.repeat(traj[:, None], 20, axis=1).copy()
    lat = np.array([np.cos(theta), 0.0, -np.sin(theta)])
    j[:, LEFT_HIP] += 10 * lat
    j[:, RIGHT_HIP] -= 10 * lat
    return j


def hips_trajectory(path: Path, fps=FPS):
    """Hips position channels (6..8 of each frame line) of a Bandai BVH, resampled to fps."""
    text = path.read_text().split("MOTION")[1].split("\n")
    dt = float(text[2].split()[-1])
    data = np.array([[float(x) for x in line.split()[6:9]] for line in text[3:] if line.strip()])
    t = np.arange(len(data)) * dt
    tn = np.arange(0, t[-1] + 1e-9, 1 / fps)
    return np.stack([np.interp(tn, t, data[:, k]) for k in range(3)], axis=1)


def test_constant_forward_bias_gives_analytic_values():
    ref, f, lat, t = straight()
    pred = ref + t * 0.1 * f + [5.0, 0.0, -7.0]  # bias plus a start offset (aligned away)
    n = len(ref)
    e = m.per_frame_errors(pred, ref, np.zeros(n))
    np.testing.assert_allclose(e["forward"], 0.1, atol=1e-9)
    np.testing.assert_allclose(e["lateral"], 0.0, atol=1e-9)
    np.testing.assert_allclose(e["vertical"], 0.0, atol=1e-9)
    tab = m.table1([e])
    assert tab["mu_f"] == pytest.approx(0.1) and tab["sigma_f"] == pytest.approx(0.0, abs=1e-9)
    assert tab["mu_l"] == pytest.approx(0.0, abs=1e-9) and tab["mu_v"] == pytest.approx(0.0, abs=1e-9)

    cm, pct = m.end_drift(pred, ref)
    assert cm == pytest.approx(0.1 * (n - 1))
    assert pct == pytest.approx(10.0)  # 0.1 cm per 1 cm travelled

    # travelling d metres takes e - s = 100 d frames at 1 cm/frame: error 0.1 * 100 d
    cum = m.cumulative_error_vs_distance(pred, ref)
    for d in range(1, 8):
        assert cum[d] == pytest.approx(0.1 * 100 * d)

    after = m.displacement_error_after(pred, ref, FPS)
    for s in (2, 5, 10):
        assert after[s] == pytest.approx(0.1 * s * FPS)

    assert m.jitter(pred, FPS) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("theta", [np.pi / 2, -2.0, 3.0])
def test_forward_and_lateral_follow_the_heading(theta):
    ref, f, lat, t = straight(n=300, theta=theta)
    pred = ref + t * (0.1 * f - 0.05 * lat) + [0.0, 2.0, 0.0]  # plus a 2 cm height bias
    e = m.per_frame_errors(pred, ref, m.heading(joints_for(ref, theta)))
    np.testing.assert_allclose(e["forward"], 0.1, atol=1e-9)
    np.testing.assert_allclose(e["lateral"], -0.05, atol=1e-9)
    np.testing.assert_allclose(e["vertical"], 2.0, atol=1e-9)
    np.testing.assert_allclose(m.heading(joints_for(ref, theta)), np.arctan2(f[0], f[2]))


def test_cumulative_error_nan_when_clip_too_short_and_aggregation():
    ref, f, _, t = straight(n=401)  # 4 m
    pred = ref + t * 0.1 * f
    cum = m.cumulative_error_vs_distance(pred, ref)
    assert cum[4] == pytest.approx(40.0) and np.isnan(cum[5]) and np.isnan(cum[7])
    # average over start frames: only s = 0 travels 4 m exactly; for 1 m, s = 0..300
    agg = m.aggregate_over_clips([cum, {d: 1.0 for d in range(1, 8)}])
    assert agg[4] == pytest.approx(20.5) and agg[7] == pytest.approx(1.0)
    assert np.isnan(m.aggregate_over_clips([{5: np.nan}])[5])


def test_displacement_after_nan_when_shorter_and_end_drift_on_zero_path():
    ref = np.zeros((150, 3))
    pred = ref.copy()
    pred[:, 0] = np.linspace(0, 3, 150)
    after = m.displacement_error_after(pred, ref, FPS)
    assert all(np.isnan(after[s]) for s in (2, 5, 10))
    cm, pct = m.end_drift(pred, ref)
    assert cm == pytest.approx(3.0) and np.isnan(pct)


def test_jitter_of_a_known_cubic():
    t = np.arange(200) / FPS
    a = 50.0  # x = a t^3 cm: third derivative 6 a cm/s^3 = 3 m/s^3
    root = np.stack([a * t**3, np.full_like(t, 90.0), 2.0 * t], axis=1)
    assert m.jitter(root, FPS) == pytest.approx(6 * a / 100)
    assert np.isnan(m.jitter(root[:3], FPS))


def test_foot_sliding():
    n = 101
    ref = np.zeros((n, 2, 3))
    ref[:, 1, 0] = 2.0 * np.arange(n)  # joint 1 moves 2 cm/frame: not planted
    pred = ref.copy()
    pred[:, 0, 2] = 0.3 * np.arange(n)  # planted joint 0 slides 0.3 cm/frame in prediction
    assert m.foot_sliding(pred, ref) == pytest.approx(0.3)
    assert m.foot_sliding(ref, ref) == pytest.approx(0.0)
    # at 50 fps the same motion per second is 0.6 cm per frame, still 0.3 per 1/100 s
    assert m.foot_sliding(pred[::2] * 1.0, ref[::2], fps=50) == pytest.approx(0.3)


def test_per_frame_errors_require_100hz():
    ref, *_ = straight(n=50)
    with pytest.raises(ValueError):
        m.per_frame_errors(ref, ref, np.zeros(50), fps=30)


def test_evaluate_and_summarise_overall_and_per_class():
    clips, labels = [], []
    for n, bias, label in [(1201, 0.1, "walk"), (601, 0.3, "run"), (301, 0.0, "walk")]:
        ref, f, _, t = straight(n=n)
        pred = ref + t * bias * f
        pj, rj = joints_for(pred), joints_for(ref)
        rj[:, list(FEET)] = ref[0]  # planted reference feet; predicted feet slide with the bias
        pj[:, list(FEET)] = ref[0] + t[:, None] * bias * f
        r = m.evaluate_clip(pj, rj, fps=FPS)
        assert r["end_drift_cm"] == pytest.approx(bias * (n - 1))
        assert r["foot_sliding"] == pytest.approx(bias)
        assert r["jitter"] == pytest.approx(0.0, abs=1e-6)
        clips.append(r)
        labels.append(label)
    s = m.summarise(clips, labels)
    ov, walk = s["overall"], s["by_class"]["walk"]
    assert ov["n_clips"] == 3 and walk["n_clips"] == 2 and s["by_class"]["run"]["n_clips"] == 1
    # per clip: mean of the clips' drifts; per frame: frames pooled (weighted by length)
    assert ov["clip_mean"]["end_drift_cm"] == pytest.approx((120 + 180 + 0) / 3)
    assert ov["table1_pooled_frames"]["mu_f"] == pytest.approx((1200 * 0.1 + 600 * 0.3) / 2100)
    assert walk["table1_pooled_frames"]["mu_f"] == pytest.approx(120 / 1500)
    # only the 12 m clip travels 7 m; 5 m: the 12 m (50 cm) and 6 m (150 cm) clips
    assert ov["clip_mean"]["cum_err_7m"] == pytest.approx(70.0)
    assert ov["clip_mean"]["cum_err_5m"] == pytest.approx(100.0)
    assert ov["clip_mean"]["disp_err_10s"] == pytest.approx(100.0)


def test_real_clip_prediction_equal_to_reference_gives_zero_errors():
    ref = hips_trajectory(BANDAI_WALK)
    assert len(ref) > 500 and m.path_length(ref)[-1] > 500  # a real walk of several metres
    pred = ref + [12.0, 0.0, -3.0]  # same trajectory, other start: aligned at frame 0
    th = np.zeros(len(ref))
    e = m.per_frame_errors(pred, ref, th)
    for key in ("forward", "lateral", "vertical"):
        np.testing.assert_allclose(e[key], 0.0, atol=1e-9)
    assert all(v == pytest.approx(0.0, abs=1e-9) for v in m.table1([e]).values())
    cum = m.cumulative_error_vs_distance(pred, ref)
    assert cum[1] == pytest.approx(0.0, abs=1e-9) and cum[5] == pytest.approx(0.0, abs=1e-9)
    after = m.displacement_error_after(pred, ref, FPS)
    assert after[2] == pytest.approx(0.0, abs=1e-9) and after[5] == pytest.approx(0.0, abs=1e-9)
    cm, pct = m.end_drift(pred, ref)
    assert cm == pytest.approx(0.0, abs=1e-9) and pct == pytest.approx(0.0, abs=1e-9)
    # foot sliding of a perfect prediction is the reference's own sliding (its floor, < 1 cm)
    feet = np.repeat(ref[:, None], len(FEET), axis=1)  # stand-in "feet": the hips' slow frames
    floor = m.foot_sliding(feet, feet)
    assert m.foot_sliding(feet + [12.0, 0.0, -3.0], feet) == pytest.approx(floor) and 0 < floor < 1
    # and a real bias is measured: 0.1 cm/frame along +X shows as drift 0.1 (F - 1)
    biased = ref + np.arange(len(ref))[:, None] * [0.1, 0.0, 0.0]
    assert m.end_drift(biased, ref)[0] == pytest.approx(0.1 * (len(ref) - 1))
