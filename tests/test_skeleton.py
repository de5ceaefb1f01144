"""Canonical skeleton: rig mapping, units and axes, on real clips."""
from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from stride import skeleton as sk
from stride.features import load_clip
from stride.io import read_bvh

from conftest import scaled_motion

CMU = "cmu-rig_xia_neutral_01_000.bvh"
NEURON = "perception-neuron_down.bvh"


def renamed(motion, mapping: dict[str, str]):
    return dataclasses.replace(motion, joint_names=[mapping.get(n, n) for n in motion.joint_names])


def test_bandai_mapping(samples):
    m = read_bvh(samples["bandai_walk"])
    desc = sk.map_rig(m).describe(m)
    assert desc["left_hip"] == "UpperLeg_L" and desc["right_toe"] == "Toes_R"
    assert desc["left_shoulder"] == "UpperArm_L" and desc["head"] == "Head"
    assert "Spine → Chest → Neck" in desc["chest"]
    assert desc["pelvis"] == "midpoint of UpperLeg_L and UpperLeg_R"


def test_cmu_and_neuron_mapping(other_rigs):
    m = read_bvh(other_rigs / CMU)
    d = sk.map_rig(m).describe(m)
    assert (d["left_hip"], d["left_knee"], d["left_ankle"], d["left_toe"]) == (
        "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase")
    assert (d["right_shoulder"], d["right_elbow"], d["right_wrist"]) == ("RightArm", "RightForeArm", "RightHand")
    n = read_bvh(other_rigs / NEURON)
    dn = sk.map_rig(n).describe(n)
    assert dn["left_toe"] == "End Site of LeftFoot"  # Neuron has no toe joint
    assert "Spine3" in dn["neck"]


# Real clips renamed to other vendors' conventions (the motion stays real).
XSENS = {"Hips": "Pelvis", "Spine": "L5", "Chest": "T8", "Neck": "Neck", "Head": "Head",
         "Shoulder_L": "LeftShoulder", "UpperArm_L": "LeftUpperArm", "LowerArm_L": "LeftForeArm",
         "Hand_L": "LeftHand", "UpperLeg_L": "LeftUpperLeg", "LowerLeg_L": "LeftLowerLeg",
         "Foot_L": "LeftFoot", "Toes_L": "LeftToe"}
ROKOKO = {"UpperLeg_L": "LeftThigh", "LowerLeg_L": "LeftShin", "Foot_L": "LeftFoot", "Toes_L": "LeftToe",
          "Shoulder_L": "LeftShoulder", "UpperArm_L": "LeftArm", "LowerArm_L": "LeftForeArm", "Hand_L": "LeftHand"}
MAX_BIPED = {"Spine": "Chest", "Chest": "Chest2", "Shoulder_L": "LeftCollar", "UpperArm_L": "LeftShoulder",
             "LowerArm_L": "LeftElbow", "Hand_L": "LeftWrist", "UpperLeg_L": "LeftHip", "LowerLeg_L": "LeftKnee",
             "Foot_L": "LeftAnkle", "Toes_L": "LeftToe"}
SMPL = {"Hips": "pelvis", "Spine": "spine1", "Chest": "spine3", "Neck": "neck", "Head": "head",
        "Shoulder_L": "left_collar", "UpperArm_L": "left_shoulder", "LowerArm_L": "left_elbow",
        "Hand_L": "left_wrist", "UpperLeg_L": "left_hip", "LowerLeg_L": "left_knee",
        "Foot_L": "left_ankle", "Toes_L": "left_foot"}


def _both_sides(left: dict[str, str]) -> dict[str, str]:
    out = dict(left)
    for k, v in left.items():
        if k.endswith("_L"):
            out[k[:-2] + "_R"] = v.replace("Left", "Right").replace("left", "right")
    return out


@pytest.mark.parametrize("vendor,names", [("xsens", XSENS), ("rokoko", ROKOKO), ("smpl", SMPL),
                                          ("3dsmax-biped", MAX_BIPED)])
def test_vendor_names_map_to_same_joints(samples, vendor, names):
    m = read_bvh(samples["bandai_walk"])
    ref = sk.map_rig(m).joints
    got = sk.map_rig(renamed(m, _both_sides(names)))
    assert got.joints == ref
    assert got.rig == ("smpl" if vendor == "smpl" else "auto")


def test_mixamo_prefix(other_rigs):
    m = read_bvh(other_rigs / CMU)
    mixamo = renamed(m, {n: f"mixamorig:{n}" for n in m.joint_names})
    assert sk.map_rig(mixamo).joints == sk.map_rig(m).joints


def test_unmappable_rig_lists_missing_and_names(samples):
    m = renamed(read_bvh(samples["bandai_walk"]), {"LowerLeg_L": "Thingy", "Hand_R": "Paw"})
    with pytest.raises(sk.MappingError) as e:
        sk.map_rig(m)
    msg = str(e.value)
    assert "left_knee" in msg and "right_wrist" in msg and "Thingy" in msg and "bandai_walk.bvh" in msg


def test_user_mapping_file(samples, tmp_path):
    m = renamed(read_bvh(samples["bandai_walk"]), {"LowerLeg_L": "Thingy", "Hand_R": "Paw"})
    toml = tmp_path / "map.toml"
    toml.write_text('left_knee = "Thingy"\nright_wrist = "Paw"\n')
    ref = sk.map_rig(read_bvh(samples["bandai_walk"])).joints
    assert sk.map_rig(m, toml).joints == ref
    js = tmp_path / "map.json"
    js.write_text(json.dumps({"left_knee": "Thingy", "right_wrist": "Paw"}))
    assert sk.map_rig(m, js).joints == ref
    bad = tmp_path / "bad.toml"
    bad.write_text('left_kneee = "Thingy"\n')
    with pytest.raises(sk.MappingError, match="left_kneee"):
        sk.map_rig(m, bad)


def test_units_detected_and_converted(samples, other_rigs):
    ref = load_clip(samples["bandai_walk"], fps=None)
    assert (ref.units, ref.up) == ("cm", "y")
    m = read_bvh(samples["bandai_walk"])
    metres = scaled_motion(m, 0.01)
    clip_m = load_clip(metres, fps=None)
    assert clip_m.units == "m"
    np.testing.assert_allclose(clip_m.joints, ref.joints, atol=1e-6)
    cmu = load_clip(other_rigs / CMU, fps=None)
    assert cmu.units == "cmu" and 75 < cmu.leg < 95  # CMU length unit ≈ 5.644 cm




def test_z_up_file_detected(samples):
    """Rotate a real clip to Z up through its static root joint: the canonical joints are unchanged."""
    m = read_bvh(samples["bandai_walk"])
    assert m.joint_names[0] == "joint_Root" and m.channels[0][3:] == ("Zrotation", "Xrotation", "Yrotation")
    v = m.channel_values.copy()
    v[:, 4] = 90.0  # joint_Root Xrotation: +90° about X turns +Y into +Z
    zup = dataclasses.replace(m, channel_values=v)
    clip = load_clip(zup, fps=None)
    assert clip.up == "z"
    np.testing.assert_allclose(clip.joints, load_clip(m, fps=None).joints, atol=1e-6)
    back = sk.from_canonical(clip.joints, 1.0, "z")
    np.testing.assert_allclose(sk.to_canonical(back, 1.0, "z"), clip.joints, atol=1e-9)


def test_resampling_rates(other_rigs):
    clip = load_clip(other_rigs / CMU)  # 120 Hz -> 100 Hz
    assert clip.fps == 100.0
    src = read_bvh(other_rigs / CMU)
    assert clip.n_frames == int(np.floor((src.n_frames - 1) * src.frame_time * 100 + 1e-9)) + 1
