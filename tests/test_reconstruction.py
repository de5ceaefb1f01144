"""Reconstruction mechanics (windows, ensemble, integration, writing back, streaming).

These tests use a small deterministic network, so that they check the pipeline itself
whatever the shipped weights; the shipped models are tested in test_model.py.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from stride import skeleton as sk
from stride.evaluation import metrics as M
from stride.features import load_clip
from stride.io import read_bvh, write_bvh
from stride.prediction.core import (Runner, apply_to_motion, predict, predict_files, save_trajectory,
                                   translation_joint, window_starts)
from stride.prediction.streaming import StreamingPredictor

from conftest import tiny_network_checkpoint


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    return tiny_network_checkpoint(tmp_path_factory.mktemp("model") / "tiny.pt")


def test_window_starts_cover_every_frame():
    s = window_starts(200, 64, 10)
    assert s[0] == 0 and s[-1] == 136 and np.all(np.diff(s) > 0)
    assert window_starts(64, 64, 1).tolist() == [0]


def test_offline_ensemble_and_integration(samples, tiny_model):
    traj = predict(samples["bandai_walk"], model=tiny_model, method="unet")
    clip = traj.clip
    assert traj.com.shape == (clip.n_frames, 3) and traj.fps == 100.0
    # starts at the input's own CM, integrates displacements, height used directly
    np.testing.assert_allclose(traj.com[0, [0, 2]], clip.com[0, [0, 2]], atol=1e-9)
    # the CM-to-pelvis offset comes from the pose
    np.testing.assert_allclose(traj.com - traj.pelvis, clip.com - clip.joints[:, sk.PELVIS], atol=1e-9)
    assert np.all(traj.uncertainty >= 0) and traj.uncertainty[clip.n_frames // 2].max() > 0
    # first frame is covered by one window only: no spread
    assert np.allclose(traj.uncertainty[0], 0.0)
    # a given start moves the whole path
    moved = predict(samples["bandai_walk"], model=tiny_model, method="unet", start=np.array([100.0, 0.0, -50.0]))
    np.testing.assert_allclose(moved.com[:, [0, 2]] - traj.com[:, [0, 2]],
                               np.broadcast_to([100.0 - clip.com[0, 0], -50.0 - clip.com[0, 2]], (clip.n_frames, 2)),
                               atol=1e-9)


def test_short_clip_is_padded_not_dropped(samples, tiny_model):
    m = read_bvh(samples["bandai_wave"]).crop(0, 12)  # 12 frames at 30 fps -> 37 at 100 Hz
    traj = predict(m, model=tiny_model, method="unet")
    assert traj.n_frames == load_clip(m).n_frames == 37
    assert np.all(np.isfinite(traj.com))


def streamed(sp: StreamingPredictor, clip) -> list:
    return sp.push_all(clip.joints, clip.lumbar)


@pytest.mark.parametrize("delay, stride", [(64, 1), (63, 1), (64, 8), (64, 5), (64, 32)])
def test_streaming_equals_offline_where_the_schedule_says(samples, tiny_model, delay, stride):
    """At D = T (and D = T - 1 with a window every frame) a frame's estimate has every window that
    will ever contain it: the stream equals offline prediction with step = stride."""
    runner = Runner(tiny_model)
    offline = predict(samples["bandai_walk"], model=runner, method="unet", step=stride)
    clip = offline.clip
    est = streamed(StreamingPredictor(runner, delay=delay, stride=stride), clip)
    assert [e.frame for e in est] == list(range(clip.n_frames))
    np.testing.assert_allclose(np.array([e.com for e in est]), offline.com, atol=1e-6)
    np.testing.assert_allclose(np.array([e.pelvis for e in est]), offline.pelvis, atol=1e-6)
    np.testing.assert_allclose(np.array([e.uncertainty for e in est]), offline.uncertainty, atol=1e-5)


def test_streaming_a_take_shorter_than_a_window_is_padded_as_offline(samples, tiny_model):
    runner = Runner(tiny_model)
    clip = load_clip(samples["bandai_walk"])
    short = dataclasses.replace(clip, joints=clip.joints[:37], lumbar=clip.lumbar[:37])
    offline = predict(short, model=runner, method="unet", step=1)
    est = streamed(StreamingPredictor(runner, delay=16), short)
    assert [e.frame for e in est] == list(range(37))
    np.testing.assert_allclose(np.array([e.com for e in est]), offline.com, atol=1e-6)


def test_streaming_low_latency_schedule(samples, tiny_model):
    clip = load_clip(samples["bandai_walk"])
    sp = StreamingPredictor(tiny_model, delay=0)
    assert sp.stride == 1  # a window every frame: D = 0 needs each frame's own window
    counts = [len(sp.push(clip.joints[i], clip.lumbar[i])) for i in range(100)]
    assert counts[:63] == [0] * 63 and counts[63] == 64 and counts[64:] == [1] * 36
    sp = StreamingPredictor(tiny_model, delay=16, stride=8)
    counts = [len(sp.push(clip.joints[i], clip.lumbar[i])) for i in range(100)]
    assert counts[:63] == [0] * 63 and counts[63] == 48 and counts[64:] == [1] * 36
    assert StreamingPredictor(tiny_model, delay=4, stride=8).stride == 5  # capped at D + 1
    with pytest.raises(ValueError, match="delay"):
        StreamingPredictor(tiny_model, delay=65)
    with pytest.raises(ValueError, match="stride"):
        StreamingPredictor(tiny_model, delay=16, stride=0)


def test_written_bvh_has_predicted_root_and_original_pose(samples, tiny_model, tmp_path):
    import bvhio

    m = read_bvh(samples["bandai_walk"])
    traj = predict(m, model=tiny_model, method="unet")
    out = apply_to_motion(traj, m)
    path = tmp_path / "walk_pred.bvh"
    write_bvh(out, path)
    back = read_bvh(path)
    tj = translation_joint(m, sk.map_rig(m))
    assert m.joint_names[tj] == "Hips"
    # only the translation joint's position channels changed
    col = sum(len(c) for c in m.channels[:tj])
    changed = np.flatnonzero(np.any(back.channel_values != m.channel_values, axis=0))
    assert set(changed) <= {col, col + 1, col + 2} and len(changed) == 3
    assert back.joint_names == m.joint_names and back.frame_time == m.frame_time
    # the re-read root follows the prediction (pelvis resampled to the input's 30 fps)
    clip_back = load_clip(back)
    np.testing.assert_allclose(clip_back.joints[:, sk.PELVIS], traj.pelvis, atol=0.05)
    # pose relative to the translation joint unchanged (its descendants follow in file order)
    g0, g1 = m.global_positions(), back.global_positions()
    np.testing.assert_allclose(g1[:, tj:] - g1[:, tj:tj + 1], g0[:, tj:] - g0[:, tj:tj + 1], atol=1e-6)
    # an independent reader agrees
    root = bvhio.readAsHierarchy(str(path))
    hips = root.filter("Hips")[0]
    for f in (0, len(g1) // 2, len(g1) - 1):
        root.loadPose(f)
        np.testing.assert_allclose(np.array(hips.PositionWorld), g1[f, tj], atol=1e-3)


def test_reference_trajectory_round_trips(samples, tiny_model):
    """Writing back the input's own trajectory reproduces its channels (through 100 Hz and back:
    linear interpolation of the 100 Hz track at the 30 fps frame times costs < 0.2 cm on a run)."""
    m = read_bvh(samples["bandai_run"])
    traj = predict(m, model=tiny_model, method="unet")
    ref = dataclasses.replace(traj, pelvis=traj.reference_pelvis)
    out = apply_to_motion(ref, m)
    np.testing.assert_allclose(out.channel_values, m.channel_values, atol=0.2)


def test_trajectory_files(samples, tiny_model, tmp_path):
    traj = predict(samples["bandai_wave"], model=tiny_model, method="unet")
    for suffix in (".csv", ".npz", ".json"):
        save_trajectory(traj, tmp_path / f"t{suffix}")
    csv = np.loadtxt(tmp_path / "t.csv", delimiter=",", skiprows=1)
    assert csv.shape == (traj.n_frames, 10)
    np.testing.assert_allclose(csv[:, 1:4], traj.pelvis, atol=1e-5)
    assert np.load(tmp_path / "t.npz")["com_y_cm"].shape == (traj.n_frames,)


def test_many_files_one_bad(samples, tiny_model, tmp_path):
    src = tmp_path / "in"
    src.mkdir()
    for name in ("bandai_walk", "bandai_wave"):
        (src / f"{name}.bvh").write_bytes(samples[name].read_bytes())
    (src / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    before = {p.name: p.read_bytes() for p in src.iterdir()}
    written, failed = predict_files([str(src)], tmp_path / "out", ("bvh", "json", "png"), tiny_model,
                                    workers=2, progress=False)
    assert sorted(map(lambda p: p.split("/")[-1], written)) == ["bandai_walk.bvh", "bandai_wave.bvh"]
    assert list(failed) == [str(src / "broken.bvh")] and "broken.bvh" in failed[str(src / "broken.bvh")]
    assert (tmp_path / "out" / "bandai_walk.png").stat().st_size > 10_000
    assert {p.name: p.read_bytes() for p in src.iterdir()} == before  # inputs untouched
    with pytest.raises(FileExistsError):
        from stride.prediction.core import predict_file

        predict_file(src / "bandai_walk.bvh", src / "bandai_walk.bvh", ("bvh",), tiny_model)


def test_fusion_holds_a_standing_body_still(samples, tiny_model):
    """The tiny network says 'walk forward ~1 cm/frame' whatever the pose; on a standing clip
    the fusion's standing lock must keep the body in place, the network alone must not."""
    raw = predict(samples["bandai_wave"], model=tiny_model, method="unet")
    fused = predict(samples["bandai_wave"], model=tiny_model, method="fusion")
    excursion = lambda t: np.linalg.norm((t.com - t.com[:1])[:, [0, 2]], axis=1).max()  # noqa: E731
    ref = excursion(dataclasses.replace(raw, com=raw.reference_com))
    assert excursion(raw) > 100.0
    assert excursion(fused) < ref + 5.0
    np.testing.assert_allclose(fused.com[:, 1], np.maximum(raw.com[:, 1], fused.com[:, 1]), atol=1e-9)


def test_standing_lock_lowest_plants_the_lowest_joint(samples, tiny_model):
    """standing_lock="lowest": while standing, the root moves as lowest-joint locking moves it, so a
    standing clip ends where lowest-joint locking ends it; elsewhere nothing changes."""
    from stride.feet.contacts import foot_contacts
    from stride.feet.footlock import lowest_joint_locking
    from stride.prediction.fusion import fuse

    raw = predict(samples["bandai_wave"], model=tiny_model, method="unet")
    clip = raw.clip
    truth = dataclasses.replace(raw, contact_prob=foot_contacts(clip.joints, clip.fps).astype(float))
    lowest = fuse(truth, standing_lock="lowest")
    lj = lowest_joint_locking(clip.joints, clip.fps)
    end = lambda x: x[-1, [0, 2]] - x[0, [0, 2]]  # noqa: E731
    assert np.linalg.norm(end(lowest.pelvis) - end(lj)) < 0.5  # cm: the clip stands throughout but for its ends
    assert np.linalg.norm(end(fuse(truth, standing_lock="lock").pelvis) - end(lj)) > np.linalg.norm(end(lowest.pelvis) - end(lj))
    np.testing.assert_array_equal(fuse(truth).pelvis, lowest.pelvis)  # the default
    walk = predict(samples["bandai_walk"], model=tiny_model, method="unet")
    walk = dataclasses.replace(walk, contact_prob=foot_contacts(walk.clip.joints, walk.clip.fps).astype(float))
    moved = np.abs(fuse(walk, standing_lock="lowest").pelvis - fuse(walk, standing_lock="lock").pelvis).max()
    assert moved < 0.05 * np.abs(walk.clip.joints[-1, 0] - walk.clip.joints[0, 0]).max()
    with pytest.raises(ValueError, match="standing_lock"):
        fuse(truth, standing_lock="toe")


def test_speed_scale_measures_the_network_against_the_feet():
    from stride.prediction.fusion import speed_scale

    rng = np.random.default_rng(0)
    lock = rng.normal(size=(300, 2))
    stance = np.r_[np.ones(200), np.zeros(100)]
    k = speed_scale(lock, 2.0 * lock, stance, 100.0, None, prior_cm=0.0)
    np.testing.assert_allclose(k, 0.5)  # the network runs twice too fast
    np.testing.assert_allclose(speed_scale(lock, 2.0 * lock, stance, 100.0, None, bias=1.1, prior_cm=0.0), 0.55)
    local = speed_scale(lock, 2.0 * lock, stance, 100.0, 0.2, prior_cm=10.0)
    assert np.all(local[:150] < 0.7) and np.allclose(local[-50:], 1.0)  # no stance nearby: the prior, k = 1


def test_direction_confidence_trusts_feet_that_walk_straight_where_the_network_turns_away():
    """``direction_confidence``: 0 where the network heads where the feet do, the angle's ramp (20–40°)
    where it turns away from feet walking straight, 0 where the feet zigzag (a spin, a shuffle) or
    hardly move, or the foot is in the air."""
    from stride.prediction.fusion import direction_confidence

    frames, fps = 300, 100.0
    lock = np.tile([1.0, 0.0], (frames, 1))  # cm/frame, straight along +x
    support = np.zeros(frames, dtype=int)
    turned = lambda deg: np.tile([np.cos(np.radians(deg)), np.sin(np.radians(deg))], (frames, 1))  # noqa: E731
    check = (0.5, 20.0, 40.0, 0.5, 0.8)
    np.testing.assert_allclose(direction_confidence(lock, support, turned(0.0), fps, *check), 0.0)
    np.testing.assert_allclose(direction_confidence(lock, support, turned(30.0), fps, *check), 0.5)
    np.testing.assert_allclose(direction_confidence(lock, support, turned(-90.0), fps, *check), 1.0)
    zigzag = lock * np.where(np.arange(frames) % 2, 1.0, -0.8)[:, None]  # back and forth: straightness 1/9
    np.testing.assert_allclose(direction_confidence(zigzag, support, turned(90.0), fps, *check), 0.0)
    still = 0.01 * lock  # 1 cm over ±0.5 s: under DIRECTION_MIN_CM
    np.testing.assert_allclose(direction_confidence(still, support, turned(90.0), fps, *check), 0.0)
    air = np.full(frames, -1)
    np.testing.assert_allclose(direction_confidence(lock, air, turned(90.0), fps, *check), 0.0)
    with pytest.raises(ValueError, match="deg0 < deg1"):
        direction_confidence(lock, support, turned(90.0), fps, 0.5, 40.0, 20.0, 0.5, 0.8)


def test_fuse_refuses_a_bad_direction_check_whether_or_not_it_runs(samples, tiny_model):
    """A bad ``direction_check`` is an error before anything runs, also where the check would not
    (a network without a contact head, as the tiny one)."""
    from stride.prediction.fusion import fuse

    raw = predict(samples["bandai_walk"], model=tiny_model, method="unet")
    assert raw.contact_prob is None
    for bad, match in (((0.5, 40.0, 20.0, 0.5, 0.8), "deg0 < deg1"), ((0.5, 20.0, 40.0), "window_s, deg0"),
                       (0.5, "window_s, deg0"), ((0.0, 20.0, 40.0, 0.5, 0.8), "window_s > 0"),
                       ((0.5, 20.0, 40.0, "a", 0.8), "window_s, deg0")):
        with pytest.raises(ValueError, match=match):
            fuse(raw, direction_check=bad)


def test_fusion_with_learned_contacts(samples, tiny_model):
    """Fusion reads ``contact_prob``: none down = the network's path; the reference contacts
    with full weight = foot locking on them (close to the truth, with either lock; the
    rig-relative default reads this clean Bandai walk's speed a little low, 6 % vs v1's 4.7 %);
    calibration fixes the speed."""
    from stride.feet.contacts import foot_contacts
    from stride.prediction.fusion import fuse

    raw = predict(samples["bandai_walk"], model=tiny_model, method="unet")
    clip = raw.clip
    path = np.linalg.norm(np.diff(clip.com[:, [0, 2]], axis=0), axis=1).sum()
    end_error = lambda t: np.linalg.norm((t.com[-1] - t.com[0] - clip.com[-1] + clip.com[0])[[0, 2]])  # noqa: E731
    # (the feet confidence and the direction check, off here, give a far and slow network's flights, and
    # a network heading away from the feet, to the feet: tested below)
    none = fuse(dataclasses.replace(raw, contact_prob=np.zeros((clip.n_frames, 2))), calibrate_s=0, feet_confidence=None,
                direction_check=None)
    np.testing.assert_allclose(none.pelvis[:, [0, 2]], raw.pelvis[:, [0, 2]], atol=1e-9)  # height: floor clamp
    truth = dataclasses.replace(raw, contact_prob=foot_contacts(clip.joints, clip.fps).astype(float))
    locked = fuse(truth, stance_weight=1.0, calibrate_s=0, still_point=None, bridge_flights=False, lock="v1")
    assert end_error(locked) < 0.05 * path < end_error(raw)
    locked = fuse(truth, stance_weight=1.0, calibrate_s=0, still_point=None, bridge_flights=False)  # lock="relative"
    assert end_error(locked) < 0.07 * path < end_error(raw) / 4
    np.testing.assert_array_equal(fuse(truth).pelvis, fuse(truth, lock="relative").pelvis)  # the default lock
    with pytest.raises(ValueError, match="lock"):
        fuse(truth, lock="v2")
    calibrated = fuse(truth, stance_weight=0.0, calibrate_s=1.0, still_point=None)
    travelled = lambda t: np.linalg.norm(t.com[-1, [0, 2]] - t.com[0, [0, 2]])  # noqa: E731
    ref = np.linalg.norm(clip.com[-1, [0, 2]] - clip.com[0, [0, 2]])
    assert abs(travelled(calibrated) / ref - 1) < 0.1 < abs(travelled(raw) / ref - 1)


def test_still_point_is_the_point_the_foot_rolls_over():
    from stride.prediction.fusion import still_point_steps

    F = 20
    rel = np.zeros((F, 20, 3))
    t = np.arange(F)[:, None]
    # the root moves +1 cm/frame in x; the left toe stays put in the world, the ankle rolls forward
    rel[:, sk.LEFT_TOE, 0] = 10.0 - 1.0 * t[:, 0]
    rel[:, sk.LEFT_ANKLE, 0] = -0.5 * t[:, 0]
    support = np.full(F, sk.LEFT_ANKLE)
    steps = still_point_steps(rel, support, np.tile([1.0, 0.0], (F, 1)))
    np.testing.assert_allclose(steps[1:], np.tile([1.0, 0.0], (F - 1, 1)), atol=1e-12)  # the toe: exact speed
    lazy = still_point_steps(rel, support, np.tile([0.4, 0.0], (F, 1)))  # a slow guide picks the ankle's speed
    np.testing.assert_allclose(lazy[1:, 0], 0.5, atol=1e-12)


def test_flights_are_bridged_ballistically():
    from stride.prediction.fusion import bridge_flight_steps

    step = np.tile([2.0, 0.0], (40, 1))
    step[15:25] = [[9.0, -3.0]]  # nonsense during a 10-frame flight
    flight = np.zeros(40, dtype=bool)
    flight[15:25] = True
    out = bridge_flight_steps(step, flight, np.zeros((40, 2)), 100.0)
    np.testing.assert_allclose(out, np.tile([2.0, 0.0], (40, 1)))  # constant CM velocity across the flight
    long = np.zeros(200, dtype=bool)
    long[20:120] = True  # 1 s "flight": not a flight, left alone
    np.testing.assert_array_equal(bridge_flight_steps(np.ones((200, 2)) * 3, long, np.zeros((200, 2)), 100.0), 3.0)


def test_foot_locking_method_needs_no_model(samples):
    traj = predict(samples["bandai_walk"], method="foot-locking")
    drift = np.linalg.norm((traj.pelvis[-1] - traj.reference_pelvis[-1])[[0, 2]])
    path = np.linalg.norm(np.diff(traj.reference_pelvis[:, [0, 2]], axis=0), axis=1).sum()
    assert drift < 0.15 * path
    with pytest.raises(ValueError, match="unknown method"):
        predict(samples["bandai_walk"], method="magic")


def test_live_fusion_follows_the_offline_fusion(samples):
    """The default method live: with the shipped u-net (it has a contact head) the stream runs the
    fusion; at D = T it stays within centimetres of the offline fusion over a 7 m walk, and at the
    default delay it ends closer to the file's own root than the streamed u-net alone."""
    from stride.prediction.core import predict_method

    runner = Runner("unet", threads=1)
    clip = load_clip(samples["bandai_walk"])
    offline = predict_method(clip, "fusion", runner, step=1)
    assert StreamingPredictor(runner).method == "fusion"
    end = {}
    for delay, method in ((64, "fusion"), (16, "fusion"), (16, "unet")):
        est = streamed(StreamingPredictor(runner, delay=delay, method=method, start=clip.com[0]), clip)
        assert [e.frame for e in est] == list(range(clip.n_frames))
        com = np.array([e.com for e in est])
        assert np.all(np.isfinite(com))
        if (delay, method) == (64, "fusion"):
            assert np.abs(com - offline.com).max() < 2.0  # cm (measured 0.4)
        end[(delay, method)] = np.linalg.norm((com[-1] - clip.com[-1])[[0, 2]])
    assert end[(16, "fusion")] < 0.75 * end[(16, "unet")]  # measured 10.7 vs 22.2 cm


def test_live_fusion_is_smooth(samples):
    """Live, each frame has one or two windows (offline 64), whose raw heights spike from frame to
    frame; the emitted heights are smoothed over their neighbours (EMIT_SIGMA). On the bundled walk
    and run the live height's mean |second difference| is under 2.5 times the offline fusion's
    (measured 1.8 times on both; 7.6 and 4.5 times with height_sigma=0, each frame its own fused
    height), and the horizontal path is the same to the bit: the steps are left as fused."""
    from stride.prediction.core import predict_method

    def roughness(com):
        return np.abs(np.diff(com[64:, 1], 2)).mean()

    def live(clip, **kw):
        return np.array([e.com for e in streamed(StreamingPredictor(runner, delay=16, start=clip.com[0], **kw), clip)])

    runner = Runner("unet-sources", threads=1)
    for name in ("bandai_walk", "bandai_run"):
        clip = load_clip(samples[name])
        offline = predict_method(clip, "fusion", runner, step=1).com
        smooth, raw = live(clip), live(clip, height_sigma=0.0)
        assert roughness(smooth) < 2.5 * roughness(offline) < roughness(raw)
        assert np.array_equal(smooth[:, [0, 2]], raw[:, [0, 2]])
        assert np.abs(smooth[:, 1] - raw[:, 1]).max() < 5.0  # cm: the spikes, not the height


class _BackwardsRunner(Runner):
    """The shipped u-net with its forward velocity negated: a network far from the feet."""

    def __call__(self, x):
        out = super().__call__(x).copy()
        out[..., 0] *= -1.0  # (windows, T, channels): forward, lateral, height, contacts
        return out


def test_live_fusion_switches_on_the_streams_disagreement(samples):
    """The live per-clip switch decides on the disagreement of the stream so far: it follows the
    offline R (the shipped u-net: 0.12 vs 0.11 on a walk, below r0), and for a network walking
    backwards (R ≈ 2) the stream, like the offline default, fuses with the pose-based contacts; there
    the stance handover alone already keeps most of the path."""
    from stride.prediction.fusion import SWITCH, clip_disagreement, fuse
    from stride.prediction.core import predict_clip

    clip = load_clip(samples["bandai_walk"])
    for runner, low in ((Runner("unet", threads=1), True), (_BackwardsRunner("unet", threads=1), False)):
        raw = predict_clip(clip, runner, step=1)
        sp = StreamingPredictor(runner, delay=64, start=clip.com[0])
        com = np.array([e.com for e in streamed(sp, clip)])
        assert sp.disagreement == pytest.approx(clip_disagreement(raw), abs=0.03)
        assert (sp.disagreement < SWITCH[0]) == low and (sp.disagreement > SWITCH[1]) != low
        expected = fuse(raw, switch=None) if low else fuse(raw, learned=False, stance_weight=1.0)
        np.testing.assert_array_equal(fuse(raw).com, expected.com)
        assert np.abs(com - expected.com).max() < 2.0  # cm (measured 0.4 and 0.8)
    neither = fuse(raw, switch=None, stance_handover=None, direction_check=None).com  # the network's contacts
    assert np.abs(neither - expected.com).max() > 100.0  # the switch and the stance handover matter there
    handover = fuse(raw, switch=None, direction_check=None)  # R ≈ 2: single stance is the feet's alone
    assert np.abs(handover.com - expected.com).max() < 20.0  # the handover alone mends most of it (measured 10.7)
    # the direction check trusts the feet where a network walks the other way (measured 8.6 → 6.1 %)
    assert M.end_drift(fuse(raw, switch=None).com, clip.com)[1] < M.end_drift(handover.com, clip.com)[1] - 1.0


def test_live_fusion_needs_a_contact_head(tiny_model):
    assert StreamingPredictor(tiny_model).method == "unet"  # no contact head: the network alone
    with pytest.raises(ValueError, match="contact head"):
        StreamingPredictor(tiny_model, method="fusion")
    with pytest.raises(ValueError, match="method"):
        StreamingPredictor(tiny_model, method="lock")


def test_one_predictor_offline_and_live(samples, tiny_model):
    """stride.Predictor: one network and ensemble for both; live at D = T equals offline."""
    import stride

    p = stride.Predictor(method="unet", model=tiny_model, step=8)
    offline = p.predict(samples["bandai_walk"])
    live = p.stream(delay=64, stride=8)
    assert live.runner is p.runner and live.method == "unet"
    est = streamed(live, offline.clip)
    np.testing.assert_allclose(np.array([e.com for e in est]), offline.com, atol=1e-6)
    with pytest.raises(ValueError, match="no live version"):
        stride.Predictor(method="foot-locking").stream()
    with pytest.raises(ValueError, match="step"):
        stride.Predictor(method="unet", model=tiny_model, step=0)


def test_disagreement_confidence_rises_where_the_network_leaves_the_feet():
    from stride.prediction.fusion import disagreement_confidence

    F = 400
    lock = np.tile([1.0, 0.0], (F, 1))  # the feet: 1 cm/frame along x
    net = lock.copy()
    net[200:] = [0.0, 1.0]  # the network turns 90 degrees half-way
    c = disagreement_confidence(net, lock, np.ones(F, bool), 100.0, 0.3, 0.5, window_s=0.5)
    assert np.all(c[:140] == 0.0) and np.all(c[260:] == 1.0)  # R = 0 before, sqrt(2) after
    assert np.all(disagreement_confidence(net, lock, np.zeros(F, bool), 100.0, 0.3, 0.5) == 0.0)  # no stance: no evidence


def test_switch_drops_the_learned_contacts_of_a_network_far_from_the_feet(samples, tiny_model):
    """The tiny network walks ~1 cm/frame whatever the pose: on the standing wave clip it is far from
    the feet (clip_disagreement >> 1), so fuse(switch=...) fuses with the pose-based contacts."""
    from stride.prediction.fusion import clip_disagreement, fuse

    raw = predict(samples["bandai_wave"], model=tiny_model, method="unet")
    assert clip_disagreement(raw) > 5.0
    pose = fuse(raw, learned=False, stance_weight=1.0)
    np.testing.assert_array_equal(fuse(raw, switch=1.0).pelvis, pose.pelvis)
    np.testing.assert_array_equal(fuse(raw).pelvis, pose.pelvis)  # the default switch, SWITCH
    np.testing.assert_array_equal(fuse(raw, switch=1e9).pelvis, fuse(raw, switch=None).pelvis)  # below it: unchanged
    truth = dataclasses.replace(raw, pelvis=raw.clip.joints[:, 0].copy())  # the file's own root: no disagreement
    assert clip_disagreement(truth) < 0.5


def test_switch_blends_the_two_fusions_between_r0_and_r1(samples):
    """The shipped u-net in distribution stays below r0 (the default is its own fusion); a given R
    between r0 and r1 gives exactly the blend of the two fusions, which differ by cm on a walk."""
    from stride.prediction.fusion import SWITCH, clip_disagreement, fuse, switch_weight

    raw = predict(samples["bandai_walk"], method="unet")
    assert clip_disagreement(raw) < SWITCH[0]
    own, pose = fuse(raw, switch=None), fuse(raw, learned=False, stance_weight=1.0)
    assert np.abs(own.pelvis - pose.pelvis).max() > 10.0
    np.testing.assert_array_equal(fuse(raw).pelvis, own.pelvis)
    mid = (SWITCH[0] + SWITCH[1]) / 2
    half = fuse(raw, disagreement=mid)
    assert switch_weight(mid, SWITCH) == pytest.approx(0.5)
    # both fusions at that R (where the stance handover is complete in both)
    own, pose = fuse(raw, switch=None, disagreement=mid), fuse(raw, learned=False, stance_weight=1.0, disagreement=mid)
    np.testing.assert_allclose(half.pelvis, (own.pelvis + pose.pelvis) / 2, atol=1e-9)
    np.testing.assert_allclose(half.com, (own.com + pose.com) / 2, atol=1e-9)
    assert switch_weight(SWITCH[0] - 0.01, SWITCH) == 0.0 and switch_weight(SWITCH[1] + 0.01, SWITCH) == 1.0
    with pytest.raises(ValueError, match="r0 <= r1"):
        switch_weight(0.5, (0.8, 0.4))


def test_stance_handover_gives_single_stance_to_the_feet_as_r_rises(samples):
    """Below r0 of STANCE_HANDOVER the fusion is the network's (its still point, stance weight 0.9);
    from r1 on, single stance is the lock's joint at full weight, exactly the fusion with those
    settings; in between it moves from one to the other.  Every R here is below the switch's r0."""
    from stride.prediction.fusion import STANCE_HANDOVER, SWITCH, fuse

    r0, r1 = STANCE_HANDOVER
    assert r1 < SWITCH[0]
    raw = predict(samples["bandai_walk"], method="unet")
    trusted = fuse(raw, stance_handover=None).pelvis
    np.testing.assert_array_equal(fuse(raw, disagreement=r0).pelvis, trusted)
    feet = fuse(raw, stance_handover=None, still_point=None, stance_weight=1.0).pelvis
    np.testing.assert_array_equal(fuse(raw, disagreement=r1).pelvis, feet)
    assert np.abs(feet - trusted).max() > 1.0  # cm: the two differ on a walk
    half = fuse(raw, disagreement=(r0 + r1) / 2).pelvis
    assert 0.0 < np.abs(half - trusted).max() < np.abs(feet - trusted).max()
    with pytest.raises(ValueError, match="stance_handover must be"):
        fuse(raw, stance_handover=(0.6, 0.3))


def test_fuse_reports_what_it_decided_and_predict_says_it(samples, tmp_path, capsys):
    """The default's result carries R, log k, λ, μ and ν of the clip, the values its parts compute;
    `stride predict` says them in one line per file and writes them into the JSON; the other methods
    carry none.  The shipped u-net on the Bandai walk agrees with the feet (R 0.12: λ = μ = 0); a
    given R past the switch's r1 hands the clip to the pose's contacts, and the line says so."""
    import json

    from stride.cli import main
    from stride.prediction.fusion import (FEET_CONFIDENCE, SWITCH, clip_disagreement, clip_speed_ratio,
                                          describe_decisions, feet_weight, fuse)

    raw = predict(samples["bandai_walk"], method="unet")
    assert raw.fusion is None and describe_decisions(raw.fusion) == ""
    fused = fuse(raw)
    r, k = clip_disagreement(raw), clip_speed_ratio(raw)
    assert fused.fusion == pytest.approx({"disagreement": r, "feet_speed": k, "switch": 0.0, "handover": 0.0,
                                          "feet_confidence": feet_weight(r, k, FEET_CONFIDENCE), "on_limbs": 0.0})
    assert 0.05 < r < SWITCH[0]
    assert describe_decisions(fused.fusion).startswith(f"the network agrees with the planted feet (R {r:.2f})")
    far = fuse(raw, disagreement=SWITCH[1] + 0.1).fusion
    assert far["switch"] == 1.0 and far["handover"] == 1.0 and far["feet_confidence"] is None
    assert describe_decisions(far).startswith(f"the network's path leaves the planted feet's (R {SWITCH[1] + 0.1:.2f}): "
                                              "a body or motion it has not seen, so the feet decide (100% on the "
                                              "pose's contacts)")
    part = describe_decisions(fuse(raw, disagreement=0.75 * SWITCH[0] + 0.25 * SWITCH[1]).fusion)
    assert "partly off the planted feet's" in part and "single stance 100% on the feet, 25% on the pose's contacts" in part
    short = describe_decisions(far, path_cm=40.0)
    assert short.startswith(f"a short path (40 cm), on which R {SWITCH[1] + 0.1:.2f} says little: single stance 100% "
                            "on the feet, 100% on the pose's contacts")
    slow = describe_decisions({**fused.fusion, "feet_speed": np.log(1.2)})
    assert slow.endswith("; the planted feet measure 20% more speed than the network")
    assert main(["predict", str(samples["bandai_walk"]), "-o", str(tmp_path), "--formats", "json"]) == 0
    default = predict(samples["bandai_walk"]).fusion  # the default network's (DEFAULT_MODEL)
    assert f"  {describe_decisions(default)}\n" in capsys.readouterr().out
    assert json.loads((tmp_path / "bandai_walk.json").read_text())["fusion"] == pytest.approx(default)
    assert main(["predict", str(samples["bandai_walk"]), "-o", str(tmp_path), "--formats", "json",
                 "--method", "lowest-joint"]) == 0
    assert "the network" not in capsys.readouterr().out
    assert "fusion" not in json.loads((tmp_path / "bandai_walk.json").read_text())


class _SlowRunner(Runner):
    """The shipped u-net with its horizontal velocity halved: a network that runs slow on the feet."""

    def __call__(self, x):
        out = super().__call__(x).copy()
        out[..., :2] *= 0.5  # (windows, T, channels): forward, lateral, height, contacts
        return out


def test_feet_handover_hands_stance_to_feet_that_read_faster_than_the_network(samples):
    """log k (clip_speed_ratio) says how much faster the planted feet move the body than the network:
    on the Bandai walk the shipped u-net runs with the feet (|log k| < 0.1); at half speed the feet read
    about twice as fast (log k ≈ log 2).  The feet handover then gives single stance to the feet exactly
    as the stance handover does at μ = 1; where log k is below k0 it changes nothing.  Live, log k is the
    stream's so far and follows the offline one."""
    from stride.prediction.core import predict_clip
    from stride.prediction.fusion import clip_disagreement, clip_speed_ratio, fuse

    clip = load_clip(samples["bandai_walk"])
    raw = predict_clip(clip, Runner("unet", threads=1), step=1)
    slow = predict_clip(clip, _SlowRunner("unet", threads=1), step=1)
    assert abs(clip_speed_ratio(raw)) < 0.1
    assert 0.5 < clip_speed_ratio(slow) < 0.8  # log 2 = 0.69
    for traj in (raw, slow):
        r = clip_disagreement(traj)
        assert 0.0 < r < 1.0
        feet = fuse(traj, feet_handover=(0.0, 0.0, 0.2, 0.2)).pelvis
        expected = fuse(traj, stance_handover=(0.0, 0.0)) if traj is slow else fuse(traj, feet_handover=None)
        np.testing.assert_array_equal(feet, expected.pelvis)
    assert np.abs(fuse(slow, feet_handover=None).pelvis - feet).max() > 1.0  # cm (measured 8.7)
    # the default (FEET_HANDOVER): R 0.12 on the walk is below its r0, the slow network's R 0.48 and log k 0.6 are past it
    np.testing.assert_array_equal(fuse(raw).pelvis, fuse(raw, feet_handover=None).pelvis)
    np.testing.assert_array_equal(fuse(slow).pelvis, feet)
    live = {}
    for key, settings in (("default", None), ("off", {"feet_handover": None})):
        sp = StreamingPredictor(_SlowRunner("unet", threads=1), delay=64, start=clip.com[0], fusion_settings=settings)
        live[key] = np.array([e.com for e in streamed(sp, clip)])
        assert sp.feet_speed == pytest.approx(clip_speed_ratio(slow), abs=0.05)
    assert np.abs(live["default"] - fuse(slow).com).max() < np.abs(live["off"] - fuse(slow).com).max()
    with pytest.raises(ValueError, match="unknown 'feet_speed'.*stance_handover"):
        StreamingPredictor("unet", fusion_settings={"feet_speed": 0.1})
    with pytest.raises(ValueError, match=r"feet_handover must be \(r0, r1, k0, k1\)"):
        fuse(raw, feet_handover=(0.1, 0.3))
    with pytest.raises(ValueError, match="feet_handover must be"):
        fuse(raw, feet_handover=(0.3, 0.1, 0.0, 0.1))


class _NoContactRunner(Runner):
    """The default network with its contact probabilities set to 0: it calls every frame a flight."""

    def __call__(self, x):
        out = super().__call__(x).copy()
        out[..., 3:] = 0.0
        return out


class _SlowNoContactRunner(_SlowRunner):
    """The slow u-net of :class:`_SlowRunner` with its contact probabilities set to 0: it runs at half
    speed and calls every frame a flight."""

    def __call__(self, x):
        out = super().__call__(x).copy()
        out[..., 3:] = 0.0
        return out


def test_feet_confidence_gives_a_far_and_slow_networks_flights_to_the_feet(samples):
    """A network far from the planted feet (R) and slower than they are (log k) has not seen the
    source, and its contact probability, which gates the feet's share, is no better than its velocity:
    the feet confidence keeps c_t ≥ ν = feet_weight(R, log k).  On the Bandai walk, a network at half
    speed that calls every frame a flight (R 0.48, log k 0.60: ν = 1) gets the network's own path
    without it (51 % of the path off) and the feet's with it (9 %; lowest-joint locking 2.7 %); the
    real network (R 0.12: ν = 0) is unchanged to the bit.  Live, on the stream's R and log k, the same."""
    from stride.prediction.core import predict_clip
    from stride.prediction.fusion import FEET_CONFIDENCE, clip_disagreement, clip_speed_ratio, feet_weight, fuse

    clip = load_clip(samples["bandai_walk"])
    path = np.linalg.norm(np.diff(clip.com[:, [0, 2]], axis=0), axis=1).sum()
    drift = lambda com: 100 * np.linalg.norm((com[-1] - com[0] - clip.com[-1] + clip.com[0])[[0, 2]]) / path  # noqa: E731
    raw = predict_clip(clip, Runner("unet", threads=1), step=1)
    lost = predict_clip(clip, _SlowNoContactRunner("unet", threads=1), step=1)
    assert feet_weight(clip_disagreement(raw), clip_speed_ratio(raw), FEET_CONFIDENCE) == 0.0
    assert feet_weight(clip_disagreement(lost), clip_speed_ratio(lost), FEET_CONFIDENCE) == 1.0
    np.testing.assert_array_equal(fuse(raw).pelvis, fuse(raw, feet_confidence=None).pelvis)
    off, on = drift(fuse(lost, feet_confidence=None).com), drift(fuse(lost).com)
    assert off == pytest.approx(drift(lost.com), abs=1e-6) and off > 40.0 and on < 15.0  # % (51.0, 9.0)
    live = {}
    for key, settings in (("default", None), ("off", {"feet_confidence": None})):
        sp = StreamingPredictor(_SlowNoContactRunner("unet", threads=1), delay=64, start=clip.com[0],
                                fusion_settings=settings)
        live[key] = drift(np.array([e.com for e in streamed(sp, clip)]))
    assert live["default"] < 15.0 and live["off"] > 40.0
    with pytest.raises(ValueError, match=r"feet_confidence must be \(r0, r1, k0, k1\)"):
        fuse(raw, feet_confidence=(0.1, 0.3))


def test_still_standing_holds_a_body_the_network_calls_airborne(samples):
    """On the bundled wave clip (standing, 4.6 cm of CM path) a network whose contacts say flight lets the
    body creep (0.41 cm from the file's end, lowest-joint locking 0.02 cm); still_standing gives the
    frames where the pose has both feet down and the network moves slower than STILL_STANDING (40 cm/s)
    to the standing lock, and the end is lowest-joint locking's.  The real network's contacts say
    standing: no change."""
    from stride.prediction.core import predict_clip, predict_method
    from stride.prediction.fusion import STILL_STANDING, foot_support, fuse, still_standing_frames

    clip = load_clip(samples["bandai_wave"])
    lj_end = np.linalg.norm((predict_method(clip, "lowest-joint", step=1).com[-1] - clip.com[-1])[[0, 2]])
    real = predict_clip(clip, Runner("unet-sources", threads=1), step=1)
    airborne = predict_clip(clip, _NoContactRunner("unet-sources", threads=1), step=1)
    assert still_standing_frames(airborne, foot_support(airborne, learned=False), STILL_STANDING).all()
    assert not still_standing_frames(real, foot_support(real, learned=False), STILL_STANDING).any()
    end = {v: np.linalg.norm((fuse(airborne, still_standing=v, feet_confidence=None).com[-1] - clip.com[-1])[[0, 2]])
           for v in (None, STILL_STANDING)}
    assert end[None] > lj_end + 0.3 and end[STILL_STANDING] == pytest.approx(lj_end, abs=0.01)  # cm (0.41, 0.02, 0.02)
    # the feet confidence alone (R 0.97, log k 0.09: ν 0.43) halves the creep; with still standing, the same end
    assert lj_end < np.linalg.norm((fuse(airborne, still_standing=None).com[-1] - clip.com[-1])[[0, 2]]) < end[None]
    np.testing.assert_array_equal(fuse(airborne).com, fuse(airborne, still_standing=STILL_STANDING).com)
    np.testing.assert_array_equal(fuse(real).com, fuse(real, still_standing=None).com)
    for bad in (0.0, -5.0, "fast", True):
        with pytest.raises(ValueError, match="still_standing must be a speed in cm/s"):
            fuse(real, still_standing=bad)


def test_the_default_method_runs_the_default_network_offline_and_live(samples):
    """The fusion's network is DEFAULT_MODEL (unet-sources, chosen by leave one source out), offline,
    in a Predictor, live and in the relay's CLI; `--method unet` is still the Bandai-only u-net."""
    import argparse

    from stride.live.commands import register_cli
    from stride.nn.files import DEFAULT_MODEL
    from stride.prediction.core import method_model
    from stride.prediction.predictor import Predictor
    from stride.prediction.streaming import StreamingPredictor

    assert DEFAULT_MODEL == "unet-sources"
    assert method_model("fusion") == DEFAULT_MODEL and method_model("unet") == "unet"
    default = predict(samples["bandai_walk"])
    np.testing.assert_array_equal(default.com, predict(samples["bandai_walk"], model=DEFAULT_MODEL).com)
    assert np.abs(default.com - predict(samples["bandai_walk"], model="unet", method="fusion").com).max() > 1.0
    assert Path(Predictor().runner.path).stem == DEFAULT_MODEL
    live = StreamingPredictor()
    assert Path(live.runner.path).stem == DEFAULT_MODEL and live.method == "fusion"
    p = argparse.ArgumentParser()
    register_cli(p.add_subparsers())
    assert p.parse_args(["relay"]).model == DEFAULT_MODEL


def test_predict_into_a_folder_under_its_inputs_does_not_take_its_results_as_inputs(samples, tmp_path, capsys):
    """`stride predict takes/ -o takes/out/`, run twice: the second run predicts the one take again
    and not the BVH and glb the first run wrote under takes/out/."""
    import shutil

    from stride.cli import main

    takes = tmp_path / "takes"
    takes.mkdir()
    shutil.copy(samples["bandai_walk"], takes / "walk.bvh")
    args = ["predict", str(takes), "-o", str(takes / "out"), "--formats", "bvh,glb", "--method", "lowest-joint"]
    for _ in range(2):
        assert main(args) == 0
        assert capsys.readouterr().out.endswith("1 done, 0 failed\n")
    assert sorted(p.name for p in (takes / "out").iterdir()) == ["walk.bvh", "walk.glb"]
