"""One speed factor per rig: `stride calibrate`, `--speed-scale` offline and live."""
from __future__ import annotations

import json

import numpy as np
import pytest

from stride.cli import main
from stride.prediction.calibration import (CalibrationClip, calibrate, calibration_clip, fit_speed_scale,
                                          scale_travel)
from stride.prediction.core import Runner, predict
from stride.prediction.streaming import StreamingPredictor

XZ = [0, 2]


def test_scale_travel_scales_every_step_and_keeps_heights(samples):
    traj = predict(samples["bandai_walk"], method="lowest-joint")
    fast = scale_travel(traj, 1.05)
    np.testing.assert_allclose(np.diff(fast.pelvis[:, XZ], axis=0), 1.05 * np.diff(traj.pelvis[:, XZ], axis=0),
                               atol=1e-9)
    np.testing.assert_array_equal(fast.pelvis[0], traj.pelvis[0])
    np.testing.assert_array_equal(fast.pelvis[:, 1], traj.pelvis[:, 1])
    np.testing.assert_allclose(fast.com - fast.pelvis, traj.com - traj.pelvis, atol=1e-9)
    assert (fast.speed_scale, traj.speed_scale) == (1.05, 1.0) and scale_travel(traj, 1.0) is traj
    for bad in (0.2, 3.0, float("nan")):
        with pytest.raises(ValueError, match="speed_scale must be between 0.5 and 2.0"):
            scale_travel(traj, bad)


def test_fit_speed_scale_by_displacements_and_by_distances():
    pred = np.array([[300.0, 0.0], [0.0, 400.0]])
    assert fit_speed_scale(pred, 1.1 * pred) == pytest.approx(1.1)
    # least squares over both clips: (330 * 300 + 400 * 400) / (300² + 400²)
    assert fit_speed_scale(pred, np.array([[330.0, 0.0], [0.0, 400.0]])) == pytest.approx(259000 / 250000)
    assert fit_speed_scale(pred, np.array([330.0, 400.0])) == pytest.approx(259000 / 250000)
    with pytest.raises(ValueError, match="do not travel"):
        fit_speed_scale(np.zeros((1, 2)), np.array([100.0]))


def test_calibrate_fits_on_straight_walks_only():
    """A curved path (its end 0.3 of its path from its start) is left out of the fit; with none
    straight there is nothing to fit on."""
    walk = CalibrationClip("a", np.array([400.0, 0.0]), np.array([420.0, 0.0]), 0.98, 430.0)
    walk2 = CalibrationClip("b", np.array([0.0, 300.0]), np.array([0.0, 318.0]), 0.95, 330.0)
    curve = CalibrationClip("c", np.array([50.0, 0.0]), np.array([200.0, 0.0]), 0.3, 660.0)
    got = calibrate([walk, curve, walk2])
    assert got["used"] == [True, False, True] and got["per_clip"] == pytest.approx([1.05, None, 1.06])
    assert got["speed_scale"] == pytest.approx((420 * 400 + 318 * 300) / (400**2 + 300**2))
    assert [r["path"] for r in got["left_out"]] == ["a", "b"]
    assert got["recommended"] == got["speed_scale"]  # each walk ends nearer with the other's factor
    with pytest.raises(ValueError, match="none of the 1 clip"):
        calibrate([curve])
    measured = CalibrationClip("d", np.array([400.0, 0.0]), np.asarray(410.0), 0.9, None)
    with pytest.raises(ValueError, match="give every clip a distance, or none"):
        calibrate([walk, measured])


def test_calibrate_on_the_bundled_walk_and_run(samples, capsys):
    """The shipped default on the two bundled Bandai clips (a source it trained on): each ends within
    0.6 % of its path, so the factors are near 1 and one fitted on the other clip does not help."""
    clips = [calibration_clip(samples[n]) for n in ("bandai_walk", "bandai_run")]
    got = calibrate(clips)
    assert got["per_clip"] == pytest.approx([1.0046, 0.9949], abs=1e-3)
    assert got["speed_scale"] == pytest.approx(0.9985, abs=1e-3)
    assert [r["end_pct"] for r in got["left_out"]] == pytest.approx([0.462, 0.528], abs=0.01)
    assert all(r["end_pct_scaled"] > r["end_pct"] for r in got["left_out"])
    # the distances walked, measured in the room, instead of the files' roots: 3 % further than predicted
    walked = [1.03 * np.linalg.norm(c.predicted) / 100 for c in clips]
    assert main(["calibrate", str(samples["bandai_walk"]), str(samples["bandai_run"]), "--distance",
                 *map(str, walked), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["speed_scale"] == doc["recommended"] == pytest.approx(1.03, abs=1e-6)
    assert main(["calibrate", str(samples["bandai_walk"]), str(samples["bandai_run"])]) == 0
    out = capsys.readouterr().out
    assert ("factor 0.999 from 2 walks, for --method fusion, but it does not carry over from walk to walk: stride's "
            "speed is as good as these walks can tell; keep --speed-scale 1") in out
    assert got["recommended"] == 1.0
    assert calibrate(clips[:1])["recommended"] is None


def test_calibrate_refuses_what_it_cannot_use(samples, capsys):
    assert main(["calibrate", str(samples["bandai_wave"])]) == 2  # a wave on the spot
    assert "travels 1 cm from start to end; a calibration walk must travel at least 1 m" in capsys.readouterr().err
    assert main(["calibrate", str(samples["bandai_walk"]), "--distance", "3", "4"]) == 2
    assert "2 distance(s) for 1 input(s)" in capsys.readouterr().err
    assert main(["calibrate", str(samples["bandai_walk"]), "--distance", "30"]) == 2  # 7.3 m walked, not 30
    assert "speed_scale must be between 0.5 and 2.0" in capsys.readouterr().err


def test_predict_speed_scale_offline_and_live(samples, tmp_path, capsys):
    """`stride predict --speed-scale` writes the scaled root and says so in the JSON; the live
    predictor scales its steps the same way (the network alone at D = T equals offline)."""
    base = predict(samples["bandai_walk"])
    assert main(["predict", str(samples["bandai_walk"]), "-o", str(tmp_path), "--formats", "json",
                 "--speed-scale", "1.04"]) == 0
    assert "  every horizontal root step × 1.040 (--speed-scale)\n" in capsys.readouterr().out
    doc = json.loads((tmp_path / "bandai_walk.json").read_text())
    assert doc["speed_scale"] == 1.04
    np.testing.assert_allclose(np.array(doc["pelvis_x_cm"]), scale_travel(base, 1.04).pelvis[:, 0], atol=1e-5)
    assert main(["predict", str(samples["bandai_walk"]), "-o", str(tmp_path), "--speed-scale", "0"]) == 2
    runner = Runner("unet")
    offline = predict(samples["bandai_walk"], model=runner, method="unet", step=1, speed_scale=0.9)
    clip = offline.clip
    live = StreamingPredictor(runner, delay=runner.window, stride=1, method="unet", speed_scale=0.9)
    est = live.push_all(clip.joints, clip.lumbar)
    np.testing.assert_allclose(np.array([e.pelvis for e in est]), offline.pelvis, atol=1e-6)
    np.testing.assert_allclose(np.array([e.com for e in est]), offline.com, atol=1e-6)
    from stride import Predictor

    p = Predictor(method="unet", model=runner, step=1, speed_scale=0.9)
    np.testing.assert_allclose(p.predict(samples["bandai_walk"]).pelvis, offline.pelvis, atol=1e-9)
    assert p.stream(delay=16).speed_scale == 0.9
    fused = StreamingPredictor(runner, delay=runner.window, method="fusion")
    fast = StreamingPredictor(runner, delay=runner.window, method="fusion", speed_scale=1.1)
    a = np.array([e.pelvis for e in fused.push_all(clip.joints, clip.lumbar)])
    b = np.array([e.pelvis for e in fast.push_all(clip.joints, clip.lumbar)])
    np.testing.assert_allclose(np.diff(b[:, XZ], axis=0), 1.1 * np.diff(a[:, XZ], axis=0), atol=1e-6)
