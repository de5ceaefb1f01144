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
    """Meaningless names on a hierarchy that is no biped (the right leg hung below the left
    foot): neither names nor topology map it, and the error lists what is missing and the names."""
    m = read_bvh(samples["bandai_walk"])
    parents = m.parents.copy()
    parents[m.joint_names.index("UpperLeg_R")] = m.joint_names.index("Foot_L")
    m = dataclasses.replace(m, parents=parents, joint_names=["Thingy"] + [f"j{i}" for i in range(1, m.n_joints)])
    with pytest.raises(sk.MappingError) as e:
        sk.map_rig(m)
    msg = str(e.value)
    assert "left_knee" in msg and "right_wrist" in msg and "Thingy" in msg and "bandai_walk.bvh" in msg
    assert "topology" in msg


def test_names_that_miss_joints_are_completed_by_topology(samples):
    m = read_bvh(samples["bandai_walk"])
    odd = renamed(m, {"LowerLeg_L": "Thingy", "Hand_R": "Paw"})
    got = sk.map_rig(odd)
    assert got.joints == sk.map_rig(m).joints
    assert got.rules["left_knee"] == got.rules["right_wrist"] == "topology"
    assert got.rules["left_hip"] == "name: Bandai"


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


# --- issue 13: more naming schemes, the topology fallback, mapping warnings ----------------

BANDAI_LEFT = ("UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L", "Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L")
SCHEMES = {  # Bandai's left-side joints (and Head) in each naming scheme; the right side mirrors it
    "side prefix l/r": (["lHip", "lKnee", "lAnkle", "lToeJoint", "lCollar", "lShoulder", "lElbow", "lWrist"],
                        "torso_head", lambda n: "r" + n[1:]),
    "side prefix L_/R_": (["L_Thigh", "L_Calf", "L_Foot", "L_ToeBase", "L_Clavicle", "L_UpperArm", "L_Forearm",
                           "L_Hand"], "Head", lambda n: "R_" + n[2:]),
    "side suffix _l/_r": (["thigh_l", "calf_l", "foot_l", "ball_l", "clavicle_l", "upperarm_l", "lowerarm_l", "hand_l"],
                          "head", lambda n: n[:-1] + "r"),
    "CC_Base_": (["CC_Base_L_Thigh", "CC_Base_L_Calf", "CC_Base_L_Foot", "CC_Base_L_ToeBase", "CC_Base_L_Clavicle",
                  "CC_Base_L_Upperarm", "CC_Base_L_Forearm", "CC_Base_L_Hand"], "CC_Base_Head",
                 lambda n: n.replace("_L_", "_R_")),
    "mixamorig": (["mixamorig:LeftUpLeg", "mixamorig:LeftLeg", "mixamorig:LeftFoot", "mixamorig:LeftToeBase",
                   "mixamorig:LeftShoulder", "mixamorig:LeftArm", "mixamorig:LeftForeArm", "mixamorig:LeftHand"],
                  "mixamorig:Head", lambda n: n.replace("Left", "Right")),
    "Unity humanoid": (["LeftUpperLeg", "LeftLowerLeg", "LeftFoot", "LeftToes", "LeftShoulder", "LeftUpperArm",
                        "LeftLowerArm", "LeftHand"], "Head", lambda n: n.replace("Left", "Right")),
    "Blender .L": (["thigh.L", "shin.L", "foot.L", "toe.L", "shoulder.L", "upper_arm.L", "forearm.L", "hand.L"],
                   "head", lambda n: n[:-1] + "R"),
    "3ds Max Bip01": (["Bip01 L Thigh", "Bip01 L Calf", "Bip01 L Foot", "Bip01 L Toe0", "Bip01 L Clavicle",
                       "Bip01 L UpperArm", "Bip01 L Forearm", "Bip01 L Hand"], "Bip01 Head",
                      lambda n: n.replace(" L ", " R ")),
    "3ds Max Bip001": (["Bip001 L Thigh", "Bip001 L Calf", "Bip001 L Foot", "Bip001 L Toe0", "Bip001 L Clavicle",
                        "Bip001 L UpperArm", "Bip001 L Forearm", "Bip001 L Hand"], "Bip001 Head",
                       lambda n: n.replace(" L ", " R ")),
    # mocopi's BVH: l_shoulder is the clavicle, above l_up_arm (it must not be taken for the shoulder)
    "mocopi": (["l_up_leg", "l_low_leg", "l_foot", "l_toes", "l_shoulder", "l_up_arm", "l_low_arm", "l_hand"],
               "head", lambda n: "r" + n[1:]),
    "mocopi FBX": (["human_low:_l_up_leg", "human_low:_l_low_leg", "human_low:_l_foot", "human_low:_l_toes",
                    "human_low:_l_shoulder", "human_low:_l_up_arm", "human_low:_l_low_arm", "human_low:_l_hand"],
                   "human_low:_head", lambda n: n.replace(":_l_", ":_r_")),
    "VRoid J_Bip_": (["J_Bip_L_UpperLeg", "J_Bip_L_LowerLeg", "J_Bip_L_Foot", "J_Bip_L_ToeBase", "J_Bip_L_Shoulder",
                      "J_Bip_L_UpperArm", "J_Bip_L_LowerArm", "J_Bip_L_Hand"], "J_Bip_C_Head",
                     lambda n: n.replace("_L_", "_R_")),
    # OptiTrack Motive: LShoulder is the clavicle, LUArm / LFArm the upper arm and forearm
    "OptiTrack Motive": (["LThigh", "LShin", "LFoot", "LToe", "LShoulder", "LUArm", "LFArm", "LHand"], "Head",
                         lambda n: "R" + n[1:]),
    # Azure Kinect body tracking: ANKLE_LEFT is the ankle and FOOT_LEFT below it the toe
    "Azure Kinect": (["HIP_LEFT", "KNEE_LEFT", "ANKLE_LEFT", "FOOT_LEFT", "CLAVICLE_LEFT", "SHOULDER_LEFT",
                      "ELBOW_LEFT", "WRIST_LEFT"], "HEAD", lambda n: n.replace("LEFT", "RIGHT")),
    "Daz Genesis": (["lThighBend", "lShin", "lFoot", "lToe", "lCollar", "lShldrBend", "lForearmBend", "lHand"],
                    "head", lambda n: "r" + n[1:]),
}


@pytest.mark.parametrize("scheme", list(SCHEMES))
def test_naming_schemes_map_to_same_joints(samples, scheme):
    """The bundled walk renamed to each scheme maps onto the same joints, with the rule shown."""
    m = read_bvh(samples["bandai_walk"])
    left, head, to_right = SCHEMES[scheme]
    names = dict(zip(BANDAI_LEFT, left))
    names.update({k.replace("_L", "_R"): to_right(v) for k, v in zip(BANDAI_LEFT, left)})
    names.update({"Head": head, "Hips": "pelvis_root", "Spine": "spine_01", "Chest": "spine_02", "Neck": "neck_01"})
    got = sk.map_rig(renamed(m, names))
    assert got.joints == sk.map_rig(m).joints
    assert got.spine_chain == sk.map_rig(m).spine_chain
    assert all(r.startswith("name") or r == "parent of the elbow" for r in got.rules.values())
    assert "topology" not in got.rules.values()


def test_a_start_every_name_shares_is_dropped(samples):
    """OptiTrack Motive's exports put the skeleton's name before every joint (``Skeleton1_LThigh``)."""
    m = read_bvh(samples["bandai_walk"])
    left, head, to_right = SCHEMES["OptiTrack Motive"]
    names = dict(zip(BANDAI_LEFT, left))
    names.update({k.replace("_L", "_R"): to_right(v) for k, v in zip(BANDAI_LEFT, left)})
    names.update({"Head": head, "Hips": "Hip", "Spine": "Ab", "Chest": "Chest", "Neck": "Neck"})
    prefixed = renamed(m, {n: "Skeleton1_" + names.get(n, n) for n in m.joint_names})
    got = sk.map_rig(prefixed)
    assert got.joints == sk.map_rig(m).joints
    assert got.rules["left_shoulder"] == "name: Skeleton1_ + side prefix L/R"
    assert prefixed.joint_names[got.joints["left_shoulder"]] == "Skeleton1_LUArm"


@pytest.mark.parametrize("clip", ["bandai_walk", CMU, NEURON])
def test_meaningless_names_mapped_by_topology(samples, other_rigs, clip):
    """joint0 .. jointN: the hierarchy and bone lengths alone give the same mapping as the names
    (CMU: a hip-offset bone above each thigh, a clavicle and fingers on each arm; Neuron: no toe
    joints, 59 joints with fingers)."""
    m = read_bvh(samples[clip] if clip in samples else other_rigs / clip)
    anon = renamed(m, {n: f"joint{i}" for i, n in enumerate(m.joint_names)})
    ref, got = sk.map_rig(m), sk.map_rig(anon)
    assert got.joints == ref.joints and got.spine_chain == ref.spine_chain
    assert got.rig == "topology"
    assert {got.rules[c] for c in sk.MAPPED_JOINTS if got.joints[c] >= 0} == {"topology"}


def test_topology_left_right_from_geometry(samples):
    """Mirror the joint order (right leg and arm first in the file): left is still left."""
    m = read_bvh(samples["bandai_walk"])
    swap = {n: n.replace("_L", "@").replace("_R", "_L").replace("@", "_R") for n in m.joint_names}
    mirrored = renamed(m, swap)  # now "UpperLeg_L" names the body's right thigh
    anon = renamed(m, {n: f"joint{i}" for i, n in enumerate(m.joint_names)})
    got = sk.map_rig(anon)
    assert m.joint_names[got.joints["left_hip"]] == "UpperLeg_L"
    assert mirrored.joint_names[got.joints["left_hip"]] == "UpperLeg_R"


def test_mapping_warnings(samples, other_rigs):
    from stride.skeleton.rigs import scale_bones

    m = read_bvh(samples["bandai_walk"])
    assert sk.mapping_warnings(load_clip(m, fps=None).joints) == []
    assert sk.mapping_warnings(load_clip(other_rigs / CMU, fps=None).joints) == []
    longer = scale_bones(m, ["LowerLeg_L"], 1.3)  # the left thigh 30 % longer
    w = sk.mapping_warnings(load_clip(longer, fps=None).joints)
    assert any("thigh" in x for x in w)
    swapped = {f"{s}_{a}": f"{o}_{a}" for a in ("hip", "knee", "ankle", "toe")
               for s, o in (("left", "right"), ("right", "left"))}  # the legs' sides swapped
    names = sk.map_rig(m).describe(m)
    user = {k: names[swapped.get(k, k)] for k in sk.MAPPED_JOINTS}
    w = sk.mapping_warnings(load_clip(m, fps=None, mapping=user).joints)
    assert any("swapped" in x for x in w)
    arms_for_legs = {k: names[k.replace("hip", "shoulder").replace("knee", "elbow").replace("ankle", "wrist")]
                     if k.split("_")[-1] in ("hip", "knee", "ankle") else names[k] for k in sk.MAPPED_JOINTS}
    arms_for_legs.update({k: names[k.replace("shoulder", "hip").replace("elbow", "knee").replace("wrist", "ankle")]
                          for k in sk.MAPPED_JOINTS if k.split("_")[-1] in ("shoulder", "elbow", "wrist")})
    arms_for_legs.update({"left_toe": "Toes_L", "right_toe": "Toes_R"})
    w = sk.mapping_warnings(load_clip(m, fps=None, mapping=arms_for_legs).joints)
    assert any("legs shorter than arms" in x for x in w)
    clavicles = {**{k: names[k] for k in sk.MAPPED_JOINTS}, "left_shoulder": "Shoulder_L", "right_shoulder": "Shoulder_R"}
    w = sk.mapping_warnings(load_clip(m, fps=None, mapping=clavicles).joints)
    assert w == ["the shoulders are 10.0 cm apart, 0.12 of the leg length (0.24 or more on every rig we have): "
                 "is a clavicle mapped as the shoulder?"]


def test_predict_warns_of_a_mapping_that_looks_wrong(samples, tmp_path, capsys):
    """`stride predict` says, under the file's line, what `stride inspect` would warn of the mapping
    (the checks that do not read the pose): here a mapping file that takes the clavicles for the
    shoulders.  The right mapping gets no warning."""
    from stride.cli import main

    walk = str(samples["bandai_walk"])
    args = ["predict", walk, "-o", str(tmp_path), "--formats", "json", "--method", "lowest-joint"]
    assert main(args) == 0
    assert "warning" not in capsys.readouterr().out
    wrong = tmp_path / "clavicles.toml"
    wrong.write_text('left_shoulder = "Shoulder_L"\nright_shoulder = "Shoulder_R"\n')
    assert main([*args, "--mapping", str(wrong)]) == 0
    out = capsys.readouterr().out
    assert ("  warning: the shoulders are 10.0 cm apart, 0.12 of the leg length (0.24 or more on every rig we "
            "have): is a clavicle mapped as the shoulder? (`stride inspect` shows the mapping)\n") in out


def test_inspect_writes_a_mapping_file_to_edit(samples, other_rigs, tmp_path, capsys):
    """`stride inspect --write-mapping` writes the mapping stride found (the rule as a comment, a toe on
    the ankle's End Site as "<ankle>.end"); passed back with --mapping it gives the same joints, and a
    line edited there changes that joint.  An existing file is not overwritten."""
    from stride.cli import main

    neuron = other_rigs / NEURON
    out = tmp_path / "neuron.toml"
    assert main(["inspect", str(neuron), "--write-mapping", str(out)]) == 0
    text = out.read_text()
    assert 'left_toe = "LeftFoot.end"  # End Site of the ankle\n' in text
    assert 'left_shoulder = "LeftArm"  # name: MotionBuilder/CMU\n' in text
    m = read_bvh(neuron)
    assert sk.map_rig(m, out).joints == sk.map_rig(m).joints
    out.write_text(text.replace('left_shoulder = "LeftArm"', 'left_shoulder = "LeftShoulder"'))
    assert m.joint_names[sk.map_rig(m, out).joints["left_shoulder"]] == "LeftShoulder"
    capsys.readouterr()
    assert main(["inspect", str(samples["bandai_walk"]), "--write-mapping", str(out)]) == 2
    assert "exists: stride does not overwrite it" in capsys.readouterr().err
    assert "LeftShoulder" in out.read_text()  # left as it was
    assert main(["inspect", str(samples["bandai_walk"]), "--write-mapping", str(tmp_path / "m.json")]) == 2


def test_inspect_shows_rules_and_warnings(samples):
    from stride.inspect_clip import inspect_clip

    info = inspect_clip(samples["bandai_walk"])
    assert info["mapping_rules"]["left_hip"] == "name: Bandai" and info["warnings"] == []


def _pieces(joints: np.ndarray, frames: int) -> list[np.ndarray]:
    return [joints[a:a + frames] for a in range(0, len(joints) - frames + 1, frames)]


def _detected(joints: np.ndarray, leg: float) -> str | None:
    try:
        return sk.detect_up_axis(joints, leg)
    except ValueError as e:
        assert "pass the up axis explicitly (--up y or --up z)" in str(e) and "along y" in str(e)
        return None


def test_up_axis_of_bodies_on_the_ground(lafan1_ground):
    """LAFAN1's two takes of crawling, rolling and lying on the floor are Y up.  The spine's mean
    direction alone (the rule before session 18) read one as Z up and refused the other; the floor
    (the lowest joint stays at one height along the up axis) tells.  In 10-s pieces the body often
    lies along a horizontal axis for the whole piece: the answer is right or a refusal, never wrong,
    for the file as it is and turned to Z up."""
    from stride.skeleton.body import leg_length

    for name, path in lafan1_ground.items():
        clip = load_clip(path, fps=None)
        assert clip.up == "y", name
        m = read_bvh(path)
        raw, _ = sk.canonical_joints(m, sk.map_rig(m))
        leg = leg_length(raw)
        zup = sk.from_canonical(raw, 1.0, "z")
        assert sk.detect_up_axis(zup, leg) == "z", name
        spine = np.nanmean(raw[:, sk.NECK] - raw[:, sk.PELVIS], axis=0)
        assert abs(spine[1]) < max(abs(spine[0]), abs(spine[2])), name  # the spine alone cannot tell
        found = [(_detected(p, leg), _detected(sk.from_canonical(p, 1.0, "z"), leg)) for p in _pieces(raw, 300)]
        assert all(y in ("y", None) and z in ("z", None) for y, z in found), (name, found)
        assert sum(y == "y" for y, _ in found) >= 0.8 * len(found), (name, found)
        assert sum(z == "z" for _, z in found) >= 0.8 * len(found), (name, found)


def test_up_axis_of_bundled_clips_both_ways(samples):
    """Standing, walking, running and waving in place: Y up as they are, Z up when turned."""
    from stride.skeleton.body import leg_length

    for name, path in samples.items():
        m = read_bvh(path)
        raw, _ = sk.canonical_joints(m, sk.map_rig(m))
        leg = leg_length(raw)
        assert sk.detect_up_axis(raw, leg) == "y", name
        assert sk.detect_up_axis(sk.from_canonical(raw, 1.0, "z"), leg) == "z", name


def test_inspect_says_which_cue_gave_the_up_axis(samples):
    """A walk's lowest joint stays at the floor's height while it travels (the floor decides); a body
    waving in place moves too little for that, and its spine decides; ``--up`` is reported as given."""
    from stride.inspect_clip import inspect_clip

    walk, wave = inspect_clip(samples["bandai_walk"]), inspect_clip(samples["bandai_wave"])
    assert walk["up_axis"] == wave["up_axis"] == "y"
    assert walk["up_axis_from"].startswith("the floor: ") and "along z" in walk["up_axis_from"]
    assert wave["up_axis_from"].startswith("the spine: ")
    assert inspect_clip(samples["bandai_wave"], up="y")["up_axis_from"] == "given (--up)"


def test_a_rig_without_leg_length_is_refused_by_name(samples):
    """A skeleton scaled to nothing has no leg length to read units or the up axis from: one error
    that names the file and the legs, not a warning about dividing by zero."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ValueError, match=r"bandai_wave\.bvh: the legs have no length"):
            load_clip(scaled_motion(read_bvh(samples["bandai_wave"]), 0.0))
