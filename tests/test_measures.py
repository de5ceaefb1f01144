"""The measures of the leave-one-source-out study (scripts/): what they report must mean what
docs/results.md says."""
from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from stride.features import load_clip

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
from reference_slip import slip_pct  # noqa: E402


def test_reference_slip_grows_when_the_root_slides_under_the_feet(samples):
    """On the bundled Bandai walk the supporting joint moves a few per cent of the path under the
    file's own root (heels and toes roll, Bandai's feet creep: measured 10 %).  Drag the whole body
    forward by 0.3 cm per frame on top of its motion, feet included, and the planted feet slide by
    that much in the world: the slip grows with them (measured 10 → 28 %)."""
    clip = load_clip(samples["bandai_walk"])
    own = slip_pct(clip)
    assert 3.0 < own < 20.0
    drag = np.zeros((clip.n_frames, 1, 3))
    drag[:, 0, 0] = 0.3 * np.arange(clip.n_frames)  # cm, along x
    slid = dataclasses.replace(clip, joints=clip.joints + drag, lumbar=clip.lumbar + drag[:, 0])
    extra = slip_pct(slid) - own
    assert extra > 10.0  # points of the (longer) path


def test_the_tables_default_is_the_fusions_default():
    """docs/results.md reports the default by the name ``loso_table.DEFAULT``, which
    ``scripts/loso_eval.py`` fuses with explicit settings (``VARIANTS``): those must be
    :func:`stride.prediction.fusion.fuse`'s defaults, or the tables describe another fusion.  The
    named steps before it (``NO_DIRECTION_CHECK``, ``NO_FEET_CONFIDENCE``, ``DEFAULT_FEET``) differ from
    it only by the steps they name."""
    import loso_eval
    import loso_table

    assert loso_eval.settings_key(loso_eval.VARIANTS[loso_table.DEFAULT]) == loso_eval.settings_key({})
    default = loso_eval.VARIANTS[loso_table.DEFAULT]
    before = {**default, "direction_check": None}
    assert loso_eval.VARIANTS[loso_table.NO_DIRECTION_CHECK] == before
    assert loso_eval.VARIANTS[loso_table.NO_FEET_CONFIDENCE] == {**before, "feet_confidence": None}
    assert loso_eval.VARIANTS[loso_table.DEFAULT_FEET] == {**before, "feet_confidence": None, "still_standing": None}


def test_the_worst_second_finds_where_the_error_grows():
    """``miss_anatomy.worst_second``: an error that stays 2 cm for 300 frames, grows by 30 cm within
    frames 300–350 and then stays put is one burst holding nearly all of the end error."""
    from miss_anatomy import worst_second

    along = np.concatenate([np.full(300, 2.0), np.linspace(2.0, 32.0, 50), np.full(250, 32.0)])
    err = np.stack([along * 0.6, along * -0.8], axis=1)  # along a direction of length 1
    start, share = worst_second(err, 100)
    assert 249 <= start <= 300  # every second holding all of the growth (frames 300–349)
    assert abs(share - 30.0 / 32.0) < 1e-9


def test_kinds_of_motion_from_clip_names():
    import loso_table

    assert loso_table.kind_of("lafan1", "fightAndSports1_subject1_backward2_filtered.bvh") == "fightAndSports"
    assert loso_table.kind_of("lafan1", "obstacles6_subject4_walk2_filtered.bvh") == "obstacles"
    assert loso_table.kind_of("bandai60", "dataset-2_walk-turn-left_feminine_026.bvh") == "walk-turn-left"
    assert loso_table.kind_of("cmu-iclone", "005_02.bvh") is None
    assert loso_table.kind_of("bandai60", "odd.bvh") is None


def test_path_ratios_are_one_for_the_reference_itself(samples):
    """``miss_anatomy.path_ratios``: a network whose path is the reference's has ratio 1; lowest-joint
    locking on a clean Bandai walk travels within 10 % of it."""
    import dataclasses as dc

    from miss_anatomy import path_ratios
    from stride.prediction.core import predict

    traj = predict(samples["bandai_walk"], method="unet")  # the shipped default network
    ref = dc.replace(traj, com=traj.clip.com.copy(), pelvis=traj.clip.joints[:, 0].copy())
    ratios = path_ratios({"traj": ref})
    assert abs(ratios["network"] - 1.0) < 1e-9
    assert 0.9 < ratios["lowest-joint"] < 1.1


def test_the_learned_blend_starts_at_the_fusion_and_fits_clips_it_knows(samples):
    """``learned_blend``: before fitting, the weights are F's nearly alone (0.909, 0.045, 0.045); fitted
    on two bundled clips, the two end nearer the reference than under the default fusion (in sample: 10.7 → 6.7 cm)."""
    pytest.importorskip("torch")
    import torch
    from learned_blend import blend_weights, blended, candidates, fit, start_model
    from stride.evaluation.metrics import path_length
    from stride.prediction.core import predict

    w = blend_weights(start_model(20, 0), torch.zeros(3, 20))
    assert np.allclose(w.detach().numpy(), [0.9094, 0.0453, 0.0453], atol=1e-4)
    rows = []
    for name in ("bandai_walk", "bandai_run"):
        traj = predict(samples[name], method="unet")
        clip = traj.clip
        rows.append({"traj": traj, "path_cm": float(path_length(clip.com)[-1])})
    clips = candidates({"clips": rows})
    model = fit([clips], hidden=0, chunk=0.5)

    def end_cm(com, ref):
        return np.linalg.norm((com[-1] - com[0] - ref[-1] + ref[0])[[0, 2]])

    refs = [r["traj"].clip.com for r in rows]
    fused = sum(end_cm(c["F"], ref) for c, ref in zip(clips, refs))  # 10.7 cm
    assert sum(end_cm(blended(c, model), ref) for c, ref in zip(clips, refs)) < 0.8 * fused  # 6.7 cm


def test_pooled_decisions_are_the_clips_own_at_prior_0_and_the_groups_alone(samples):
    """``pooled_decisions.pooled``: with no prior each clip keeps its own R and log k (the default's
    per-clip decisions); pooled alone, both clips get the group's, which lies between theirs."""
    from pooled_decisions import evidence, pooled
    from stride.prediction.core import predict
    from stride.prediction.fusion import clip_disagreement, clip_speed_ratio

    trajs = [predict(samples[name], method="unet") for name in ("bandai_walk", "bandai_run")]
    group = [evidence(t) for t in trajs]
    own = [(clip_disagreement(t), clip_speed_ratio(t)) for t in trajs]
    assert np.allclose(pooled(group, 0.0), own)
    both = pooled(group, None)
    assert both[0] == both[1]
    for k in range(2):
        assert min(o[k] for o in own) < both[0][k] < max(o[k] for o in own)


def test_fusion_replay_scores_the_default_as_fuse_does(samples, tmp_path):
    """``fusion_replay``: a stored run of the bundled clips gives the default's mean end drift (clips
    ≥ 1 m) that ``fuse`` on a fresh prediction gives; a ``--set`` setting changes it; a setting that
    ``fuse`` does not have is refused with the list of those it has."""
    import pickle

    from fusion_replay import build, parse_settings, score
    from stride.evaluation import metrics as M
    from stride.prediction.core import Runner, predict_clip
    from stride.prediction.fusion import fuse

    out = tmp_path / "run.pkl"
    build("bundled", "unet-sources", [str(samples[n]) for n in ("bandai_walk", "bandai_run", "bandai_wave")],
          out, None, "test")
    run = pickle.loads(out.read_bytes())
    assert [r["file"] for r in run["clips"]] == ["bandai_walk.bvh", "bandai_run.bvh", "bandai_wave.bvh"]
    runner = Runner("unet-sources", threads=1)
    pcts = []
    for r in run["clips"]:
        clip = r["traj"].clip
        if r["path_cm"] >= 100:
            pcts.append(M.end_drift(fuse(predict_clip(clip, runner, step=1)).com, clip.com)[1])
    default = score(run, {})
    assert default["long"] == len(pcts) == 2 and default["short"] == 1
    assert abs(default["mean_pct"] - np.mean(pcts)) < 1e-3  # the stored metrics are rounded to 1e-4
    assert abs(score(run, parse_settings(["smooth_frames=15"]))["mean_pct"] - default["mean_pct"]) > 1e-3
    with pytest.raises(ValueError, match="with KEY one of .*smooth_frames"):
        parse_settings(["smooth=15"])


def test_a_take_streamed_as_one_starts_as_its_first_piece_alone(samples):
    """``fusion_replay --takes``: pieces ``NAME_NNN`` of one take are pushed back to back into one
    stream, each scored on its own frames; until the second piece enters its windows, the first
    piece's estimates are those of the first piece streamed alone."""
    from fusion_replay import live_com, take_of, take_streams
    from stride.prediction.core import Runner, predict

    assert take_of("dance1_subject1_003.bvh") == "dance1_subject1"
    runner = Runner("unet-sources", threads=1)
    trajs = [predict(samples[n], method="unet") for n in ("bandai_walk", "bandai_run")]
    run = {"clips": [{"file": f"walk_00{i}.bvh", "traj": t} for i, t in enumerate(trajs)]}
    kept, coms = take_streams(run, runner, 16, {}, None)
    assert [r["file"] for r in kept["clips"]] == ["walk_000.bvh", "walk_001.bvh"]
    first = trajs[0].clip
    assert [len(coms[id(t)]) for t in trajs] == [first.n_frames, trajs[1].clip.n_frames]
    settled = first.n_frames - 100  # well before the second piece's frames reach a window or the fusion
    assert np.allclose(coms[id(trajs[0])][:settled], live_com(runner, first, 16, {})[:settled])
    assert not np.allclose(coms[id(trajs[1])][:50], live_com(runner, trajs[1].clip, 16, {})[:50])
    with pytest.raises(ValueError, match="--takes: run not in the run of bundled; its takes: walk"):
        take_streams({**run, "source": "bundled"}, runner, 16, {}, ["run"])


def test_clean_feet_eval_sees_the_feet_planted(samples):
    """`scripts/clean_feet_eval.py` on the bundled walk: with the feet planted the supporting joint
    slips less than with the root alone (measured 9.4 → 8.5 % of the path), the end drift stays
    within 0.1 point, only the legs change and every value is finite; dragging the whole body forward
    by 1 cm per frame on top of the file's own root makes the supporting joint slip that much more
    (measured 10 → 29 % of the path)."""
    import clean_feet_eval as C
    from stride.io import read_motion

    row, jerks = C.evaluate(samples["bandai_walk"], C.DEFAULT_MODEL)
    slip = row["slip_pct"]
    assert slip["clean"] < slip["stride"] - 0.5 and 3.0 < slip["clean"] < 20.0
    assert abs(row["stride --clean-feet"]["end_drift_pct"] - row["stride"]["end_drift_pct"]) < 0.1
    assert row["other_joints_changed"] == [] and row["finite"]
    assert set(jerks) == {"feet", "knees"} and all(len(a) == len(b) for a, b in jerks.values())
    m = read_motion(samples["bandai_walk"])
    support, path = C.support_of(load_clip(m)), row["path_cm"]
    drag = np.zeros_like(m.root_positions)
    drag[:, 0] = 1.0 * np.arange(m.n_frames)  # file units (cm), along x: 30 cm/s
    own, dragged = C.support_slip(m, support, path), C.support_slip(m.with_root_positions(m.root_positions + drag), support, path)
    assert abs(own - slip["file_root"]) < 1e-9 and dragged > own + 10.0
