"""`stride finetune`: a fine-tune of the default's network on takes of one rig, checked on takes it did not see."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("torch")

from stride.nn.finetune import check_split, finetune, prepare_cache, report, verdict  # noqa: E402
from stride.nn.dataset import group_of  # noqa: E402
from stride.nn.model import load_network  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / "src" / "stride" / "data"
SAMPLES = sorted(DATA.glob("*.bvh"))  # bandai_run, bandai_walk, bandai_wave


def test_check_split_holds_out_whole_takes():
    lafan = [Path(f"{take}_subject{s}{seg}.bvh") for take in ("walk1", "run2", "aiming1", "dance2", "jumps1")
             for s in (1, 2) for seg in ("", "_a_filtered", "_b_filtered")]
    train, check = check_split(lafan)
    held, kept = {group_of(f.name) for f in check}, {group_of(f.name) for f in train}
    assert (len(held), len(kept), len(check), len(train)) == (2, 8, 6, 24)  # 2 of 10 takes, with their segments
    assert not held & kept
    assert check_split(list(reversed(lafan))) == ([f for f in reversed(lafan) if f in train],
                                                  [f for f in reversed(lafan) if f in check])  # order-free
    with pytest.raises(ValueError, match="are one take: give takes to check the fine-tune on with --check"):
        check_split([Path("walk1_subject1.bvh"), Path("walk1_subject1_a_filtered.bvh")])


def test_prepare_cache_makes_the_check_takes_its_validation(tmp_path):
    manifest = prepare_cache(SAMPLES[:2], SAMPLES[2:], tmp_path / "cache", workers=1)
    saved = json.loads((tmp_path / "cache" / "manifest.json").read_text())
    assert {c["name"]: c["split"] for c in saved["clips"]} == {
        "bandai_run.bvh": "train", "bandai_walk.bvh": "train", "bandai_wave.bvh": "val"}
    assert saved["clips"] == manifest["clips"]
    with pytest.raises(ValueError, match="bandai_run.bvh is given twice"):
        prepare_cache(SAMPLES[:1], SAMPLES[:1], tmp_path / "again", workers=1)


def _onto_a_platform(folder: Path) -> Path:
    """The walk stepping onto a 40 cm platform half-way (its root raised for the second half)."""
    from stride.io import read_bvh, write_bvh

    walk = read_bvh(SAMPLES[1])
    root = walk.root_positions.copy()
    root[len(root) // 2:, 1] += 40.0  # cm, Y up
    raised = folder / "walk_onto_a_platform.bvh"
    write_bvh(walk.with_root_positions(root), raised)
    return raised


def test_a_take_standing_on_something_is_not_trained_on(tmp_path):
    """The walk onto a platform: the height it is at cannot come from the pose, so the fine-tune
    leaves it out, and says why."""
    raised = _onto_a_platform(tmp_path)
    manifest = prepare_cache([SAMPLES[0], raised], SAMPLES[2:], tmp_path / "cache", workers=1)
    assert {c["name"]: c["split"] for c in manifest["clips"]} == {
        "bandai_run.bvh": "train", "walk_onto_a_platform.bvh": "test", "bandai_wave.bvh": "val"}
    (left,) = manifest["left_out"]
    assert left["file"] == "walk_onto_a_platform.bvh"
    assert "its feet are more than 25 cm above the floor on 5" in left["reason"]  # about half its frames
    with pytest.raises(ValueError, match="no training take is left: walk_onto_a_platform.bvh: its feet are"):
        prepare_cache([raised], SAMPLES[2:], tmp_path / "cache2", workers=1)


def test_stride_train_leaves_out_a_take_standing_on_something(tmp_path, capsys):
    """`stride train` leaves the walk onto a platform out of its training clips and names it;
    `--keep-raised` trains on it."""
    from stride.cli import main
    from stride.nn.dataset import Cache, prepare

    cache = tmp_path / "cache"
    prepare([str(SAMPLES[0]), str(_onto_a_platform(tmp_path)), str(SAMPLES[2])], cache, workers=1, progress=False)
    manifest = json.loads((cache / "manifest.json").read_text())
    for c in manifest["clips"]:
        c["split"] = "val" if c["name"] == "bandai_wave.bvh" else "train"
    (cache / "manifest.json").write_text(json.dumps(manifest))
    shares = {c["name"]: round(Cache.load(cache).raised_share(c), 2) for c in manifest["clips"]}
    assert shares["bandai_run.bvh"] == shares["bandai_wave.bvh"] == 0.0
    assert 0.45 < shares["walk_onto_a_platform.bvh"] < 0.55
    argv = ["train", "--cache", str(cache), "--epochs", "1", "--windows-per-epoch", "32", "--batch-size", "16",
            "--val-windows", "32", "--no-progress", "--width", "8"]
    assert main([*argv, "--out", str(tmp_path / "without")]) == 0
    assert "left out of training, standing on something" in capsys.readouterr().err
    for run, clips in (("without", 1), ("with", 2)):
        if run == "with":
            assert main([*argv, "--out", str(tmp_path / run), "--keep-raised"]) == 0
        trained = load_network(tmp_path / run / "last.pt")[1]["train"]
        assert (trained["train_clips"], trained["keep_raised"]) == (clips, run == "with")
    for c in manifest["clips"]:  # the raised walk the only training clip: the refusal says why
        c["split"] = "train" if c["name"] == "walk_onto_a_platform.bvh" else "val"
    (cache / "manifest.json").write_text(json.dumps(manifest))
    capsys.readouterr()
    assert main([*argv, "--out", str(tmp_path / "none")]) == 2
    assert "(0 training clips; 1 left out as standing on something (--keep-raised trains on them))" in \
        capsys.readouterr().err


def test_finetune_trains_exports_and_checks(tmp_path, capsys):
    """A short fine-tune of the shipped default's network on two bundled takes, checked on the
    third: the model reads back with the base's architecture, the check scores both networks the
    way `stride evaluate` does, and the verdict follows the numbers."""
    out = tmp_path / "my_rig.onnx"
    summary = finetune([str(f) for f in SAMPLES[:2]], out, check=[str(SAMPLES[2])], windows=64, workers=1,
                       progress=False)
    net, config = load_network(out.with_suffix(".run") / "last.pt")
    assert (config["width"], config["contacts"], config["train"]["init"]) == (16, True, "unet-sources")
    assert summary["train"] == ["bandai_run.bvh", "bandai_walk.bvh"] and summary["check"] == ["bandai_wave.bvh"]
    (row,) = summary["rows"]
    assert row["file"] == "bandai_wave.bvh" and row["path_cm"] < 100  # the wave: a short clip
    from stride.evaluation.report import evaluate_files

    (ref,) = evaluate_files([str(SAMPLES[2])], ("fusion",), workers=1, progress=False)
    assert row["base"]["end_drift_cm"] == pytest.approx(ref["methods"]["fusion"]["end_drift_cm"], abs=1e-6)
    assert summary["short"] == 1 and summary["long"] == 0 and summary["base"]["long_pct"] is None
    assert summary["use"] == (row["fine-tuned"]["end_drift_cm"] < row["base"]["end_drift_cm"])
    assert json.loads(out.with_suffix(".json").read_text())["rows"] == summary["rows"]
    text = report(summary)
    assert "checked on 1 clip it did not train on (0 travelling ≥ 1 m, 1 shorter)" in text
    assert f"{row['base']['end_drift_cm']:.1f} cm" in text
    # the fine-tuned model predicts as any model file does
    from stride.cli import main

    assert main(["predict", str(SAMPLES[1]), "-o", str(tmp_path / "pred"), "--model", str(out), "--formats", "json"]) == 0
    pred = json.loads(next((tmp_path / "pred").glob("*.json")).read_text())
    assert pred["method"] == "my_rig+fusion" and np.isfinite(np.asarray(pred["com_x_cm"], float)).all()
    with pytest.raises(ValueError, match="my_rig.onnx exists; give another name"):
        finetune([str(f) for f in SAMPLES[:2]], out, check=[str(SAMPLES[2])], windows=64, workers=1)
    capsys.readouterr()


def test_finetune_refuses_what_it_cannot_check(tmp_path):
    with pytest.raises(ValueError, match="model.pt: the fine-tuned model is written as ONNX"):
        finetune([str(SAMPLES[0])], tmp_path / "model.pt")
    with pytest.raises(ValueError, match="bandai_walk.bvh is a training take and a check take"):
        finetune([str(f) for f in SAMPLES], tmp_path / "m.onnx", check=[str(SAMPLES[1])])
    copy = tmp_path / "takes"
    copy.mkdir()
    shutil.copy(SAMPLES[0], copy / "walk1_subject1.bvh")
    with pytest.raises(ValueError, match="are one take"):
        finetune([str(copy)], tmp_path / "m.onnx")
    from stride.cli import main

    assert main(["finetune", str(copy), "-o", str(tmp_path / "m.onnx")]) == 2
    assert not (tmp_path / "m.onnx").exists() and not (tmp_path / "m.cache").exists()


def test_verdict_weighs_the_long_clips_first():
    def row(path, base, tuned):
        return {"file": "x", "path_cm": path, "base": {"end_drift_cm": base, "end_drift_pct": 100 * base / path},
                "fine-tuned": {"end_drift_cm": tuned, "end_drift_pct": 100 * tuned / path},
                "lowest-joint": {"end_drift_cm": base, "end_drift_pct": 100 * base / path}}

    v = verdict([row(400, 20, 8), row(50, 1, 3), {"file": "bad.bvh", "error": "ValueError: no"}])
    assert (v["clips"], v["long"], v["short"], v["nearer"], v["failed"]) == (2, 1, 1, 1, ["bad.bvh"])
    assert v["base"]["long_pct"] == 5.0 and v["fine-tuned"]["long_pct"] == 2.0 and v["use"]
    assert not verdict([row(400, 8, 20), row(50, 3, 1)])["use"]
    assert not verdict([])["use"]
