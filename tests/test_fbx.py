"""FBX input (stride.io.fbx, ufbx): forward kinematics against ufbx's own world transforms on every
frame of the shared CMU FBX clips, the settings the files state, errors, predict and evaluate."""
from __future__ import annotations

import numpy as np
import pytest

from stride.io.fbx import FBXError, FBXMotion, read_fbx, world_positions
from stride.io import BVHError, read_bvh, read_motion

FK_TOLERANCE = 0.005
"""File units: the clips' legs are about 1,430 units long, so this is 3.5e-6 of a leg.  What is
left is the float32 noise every exporter keys on bone translations that do not move (Blender:
about 1e-6 of a bone), which the Motion keeps as constant offsets."""


@pytest.fixture(scope="module")
def fbx_files(fbx_dir):
    files = sorted(fbx_dir.glob("*.fbx"))
    assert len(files) == 6
    return files


def test_forward_kinematics_equals_ufbx_world_transforms(fbx_files):
    for f in fbx_files:
        m = read_fbx(f)
        names, ref = world_positions(f)  # ufbx evaluate_scene -> node_to_world, every node, every frame
        assert ref.shape[0] == m.n_frames
        g = m.global_positions(include_end_sites=True)
        ends = sorted(m.end_sites)
        nodes = m.joint_names + [m.end_site_names[j] for j in ends]
        assert sorted(nodes) == sorted(names)  # every node of the file's skeleton is in the Motion
        err = np.abs(g - ref[:, [names.index(n) for n in nodes]]).max()
        leg = np.linalg.norm(np.diff(g[0, [m.joint_names.index(n) for n in ("LeftUpLeg", "LeftLeg", "LeftFoot")]],
                                     axis=0), axis=1).sum()
        assert err < FK_TOLERANCE, (f.name, err)
        assert 1200 < leg < 1700, (f.name, leg)  # the skeleton the shared README describes (~1,430)


def test_sampled_at_the_files_frame_rate_with_stated_settings(fbx_files):
    m = read_motion(fbx_files[3])  # cmu_09_11, through the suffix dispatch
    assert isinstance(m, FBXMotion)
    assert m.fps == pytest.approx(120.0)
    assert m.n_frames == 166  # 0 .. 1.375 s at 120 fps
    assert m.fbx_settings["unit_meters"] == pytest.approx(0.01)
    assert (m.fbx_settings["up"], m.fbx_settings["front"], m.fbx_settings["version"]) == ("+y", "+z", 7400)
    assert m.units == "cm" and m.up_axis == "y"
    assert m.joint_names[:2] == ["09_11", "Hips"]
    # only the root and the joint carrying the translation (Hips) have position channels
    assert [j for j, c in enumerate(m.channels) if "Xposition" in c] == [0, 1]


def test_stated_unit_is_used_only_when_it_makes_a_human_leg(fbx_files):
    from stride.features import load_clip
    from stride.inspect_clip import inspect_clip

    m = read_fbx(fbx_files[3])
    assert m.units_for(85.0) == "cm" and m.units_for(60.0) == "cm"
    assert m.units_for(1430.0) is None  # the shared files: 17 times human size in the stated cm
    clip = load_clip(m)
    assert clip.units == "mm" and clip.up == "y"  # detected from the leg instead
    info = inspect_clip(fbx_files[3])
    assert info["fbx"]["stated_unit"] == "cm" and info["fbx"]["units_from"] == "detected from the leg length"
    assert any("the file states cm" in w and "would make the leg 15" in w for w in info["warnings"]), info["warnings"]
    assert load_clip(m, units="cm").units == "cm"  # --units still wins
    mapping = clip.mapping.describe(m)
    assert (mapping["left_hip"], mapping["right_knee"], mapping["head"]) == ("LeftUpLeg", "RightLeg", "Head")


def test_malformed_files_give_one_clear_error_naming_the_file(fbx_files, tmp_path):
    raw = fbx_files[1].read_bytes()
    cases = {"truncated.fbx": raw[:200_000], "header_only.fbx": raw[:20], "empty.fbx": b"",
             "text.fbx": b"this is not an FBX file\n", "random.fbx": bytes(np.random.default_rng(0).integers(0, 256, 5000,
                                                                                                         dtype=np.uint8))}
    for name, data in cases.items():
        p = tmp_path / name
        p.write_bytes(data)
        with pytest.raises(FBXError) as e:
            read_motion(p)
        assert str(p) in str(e.value) and isinstance(e.value, BVHError)
        assert ("truncated" in str(e.value)) == (name in ("truncated.fbx", "header_only.fbx")), str(e.value)
    with pytest.raises(FBXError, match="missing.fbx: cannot read the file"):
        read_fbx(tmp_path / "missing.fbx")


def test_cli_reports_a_truncated_fbx_in_one_line(fbx_files, tmp_path, capsys):
    from stride.cli import main

    p = tmp_path / "cut.fbx"
    p.write_bytes(fbx_files[1].read_bytes()[:100_000])
    assert main(["inspect", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(p) in err and "truncated FBX file" in err


def test_predict_writes_bvh_glb_and_csv_for_an_fbx_input(fbx_files, tmp_path):
    from stride.feet.cleanup import clean_feet
    from stride.io.gltf import read_glb_animation
    from stride.prediction.core import apply_to_motion, predict, predict_files

    f = fbx_files[3]
    written, failed = predict_files([str(f)], tmp_path, formats=("bvh", "glb", "csv"), method="unet", workers=1,
                                    progress=False)
    assert not failed and len(written[str(f)]) == 3
    m = read_fbx(f)
    expected = clean_feet(apply_to_motion(predict(m, method="unet"), m))  # the root replaced, the feet planted
    out = read_bvh(tmp_path / f"{f.stem}.bvh")  # the FBX converted properly: Y up, file units, 120 fps
    assert out.joint_names == m.joint_names and out.frame_time == pytest.approx(m.frame_time)
    # the same prediction (up to float32 rounding of the network on differently split batches), file units (mm)
    np.testing.assert_allclose(out.global_positions(True), expected.global_positions(True), atol=1e-4)
    glb = read_glb_animation(tmp_path / f"{f.stem}.glb")
    assert len(glb["times"]) == m.n_frames
    hips = glb["names"].index("Hips")
    # the glb's Hips track = the predicted motion's, in metres (mm detected: 0.1 cm per unit)
    local = expected.local_positions[:, 1] * 0.001
    np.testing.assert_allclose(glb["translation"][:, hips], local, atol=1e-5)


def test_an_output_file_name_chooses_its_format_and_fbx_is_refused(fbx_files, tmp_path, capsys):
    """``-o take_global.glb`` for one input writes that file (and the default formats beside it), not a
    folder named ``take_global.glb``; ``-o take_global.fbx`` is refused before anything runs: stride
    reads FBX, it does not write it."""
    from stride.cli import main

    f = fbx_files[3]
    assert main(["predict", str(f), "-o", str(tmp_path / "take_global.glb"), "--method", "unet"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"take_global.{x}" for x in ("bvh", "csv", "glb", "png")]
    capsys.readouterr()
    assert main(["predict", str(f), "-o", str(tmp_path / "take_global.fbx")]) == 2
    err = capsys.readouterr().err
    assert "stride reads FBX but does not write it" in err and "take_global.glb" in err
    assert main(["predict", str(f), "-o", str(tmp_path / "take_global.gltf")]) == 2
    assert "stride writes glTF as one binary file (.glb)" in capsys.readouterr().err
    assert main(["predict", str(f), str(fbx_files[1]), "-o", str(tmp_path / "both.glb")]) == 2
    assert "several inputs need an output folder, not a .glb file" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"take_global.{x}" for x in ("bvh", "csv", "glb", "png")]
    folder = tmp_path / "named.glb"  # an existing folder stays a folder, whatever its name
    folder.mkdir()
    assert main(["predict", str(f), "-o", str(folder), "--method", "unet", "--formats", "csv"]) == 0
    assert [p.name for p in folder.iterdir()] == [f"{f.stem}.csv"]


def test_evaluate_scores_each_fbx_against_its_own_root(fbx_files, tmp_path):
    from stride.evaluation import metrics as M
    from stride.evaluation.report import evaluate_files, write_report
    from stride.features import load_clip

    files = [fbx_files[2], fbx_files[3]]  # cmu_08_02 (walk), cmu_09_11 (run)
    records = evaluate_files([str(f) for f in files], methods=("unet",), workers=1, progress=False)
    assert [r.get("error") for r in records] == [None, None]
    for f, r in zip(files, records):
        clip = load_clip(f)
        own = float(M.path_length(clip.com)[-1])
        assert r["path_cm"] == pytest.approx(own, rel=1e-9) and own > 500  # the file's own root moves
        np.testing.assert_allclose(r["reference_com"], clip.com)
        assert np.isfinite(r["methods"]["unet"]["end_drift_pct"])
    write_report(records, ["unet"], tmp_path / "report", command="test", figure_clips=0)
    text = (tmp_path / "report" / "report.md").read_text()
    assert "(viewer/cmu_08_02.html)" in text and (tmp_path / "report" / "viewer" / "cmu_09_11.html").is_file()
    assert (tmp_path / "report" / "viewer" / "stride-viewer.js").is_file()  # the pages share the viewer


def test_the_bind_pose_at_frame_0_moves_no_root(fbx_files):
    """Every shared CMU FBX file keys its rest pose at frame 0 (8–17 of the 20 joints jump into frame
    1; `Clip.jumps`).  Read as motion, the jump threw the rig-relative lock 4.8 m back on the walk
    `cmu_07_01` (88 % of its path off, the default 17 %); the locks start again after it and no
    method takes a step there (measured: foot locking 5.9 %, the default 2.3 %, as on the clip
    without its frame 0), offline and live."""
    from stride.evaluation import metrics as M
    from stride.features import load_clip
    from stride.prediction.core import predict_method

    for f in fbx_files:
        clip = load_clip(f, fps=100)
        assert np.flatnonzero(clip.jumps).tolist() == [1], f.name
    walk = load_clip(fbx_files[1], fps=100)  # cmu_07_01
    assert fbx_files[1].name == "cmu_07_01.fbx"
    for method, most in (("foot-locking", 8.0), ("fusion", 4.0)):
        traj = predict_method(walk, method, step=4)
        assert M.end_drift(traj.com, walk.com)[1] < most, method
    from stride.prediction.streaming import StreamingPredictor

    sp = StreamingPredictor(delay=16, start=walk.com[0])  # live, the default fusion (measured 2.4 %)
    live = np.array([e.com for e in sp.push_all(walk.joints, walk.lumbar)])
    assert M.end_drift(live, walk.com)[1] < 4.0
    from stride.inspect_clip import inspect_clip

    info = inspect_clip(fbx_files[1])  # `stride inspect` says so, at the file's own 120 fps
    assert info["pose_jumps"] == [1] and any("pose jumps into frame 1" in w for w in info["warnings"])
