"""Canonical skeleton: 19 joints plus the pelvis, and automatic mapping from common rigs.

Canonical frame used everywhere inside stride: **centimetres, Y up, right-handed**.
A body facing +Z has its left side towards +X.  Conversions to and from a file's own
units and up axis happen only in :mod:`stride.io` readers/writers' callers at the edges
(see :func:`to_canonical` and :func:`from_canonical`).

Canonical joints (index: name)::

    0 pelvis        midpoint of the two hip (femur-head) joints, never the rig's root joint
    1 spine         spine curve, 1/5 of the arc length from pelvis to head
    2 chest         spine curve, 2/5 of the arc length
    3 upper_chest   spine curve, 3/5 of the arc length
    4 neck          spine curve, 4/5 of the arc length (about the base of the neck)
    5 head          head joint
    6 left_hip      7 left_knee    8 left_ankle    9 left_toe (ball of the foot)
   10 right_hip    11 right_knee  12 right_ankle  13 right_toe
   14 left_shoulder (gleno-humeral joint, not the clavicle)  15 left_elbow  16 left_wrist
   17 right_shoulder 18 right_elbow 19 right_wrist

The pelvis and the four spine points are *derived* from the rig rather than picked
from it: rigs disagree on where their root joint sits, on how many spine and neck joints
they have and where (CMU's ``Neck`` sits at the top of the chest, Bandai's at the base of
the neck), but they agree on where the hips and the head are and on the curve between.
"""
from __future__ import annotations

import dataclasses

CANONICAL_JOINTS: tuple[str, ...] = (
    "pelvis", "spine", "chest", "upper_chest", "neck", "head",
    "left_hip", "left_knee", "left_ankle", "left_toe",
    "right_hip", "right_knee", "right_ankle", "right_toe",
    "left_shoulder", "left_elbow", "left_wrist",
    "right_shoulder", "right_elbow", "right_wrist",
)
"""Names of the 20 canonical points; index 0 (pelvis) is the root, 1..19 are the 19 joints."""

JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(CANONICAL_JOINTS)}
PELVIS = 0
SPINE_POINTS = (1, 2, 3, 4)
SPINE_FRACTIONS = (0.2, 0.4, 0.6, 0.8)
LUMBAR_FRACTION = 0.15
"""Where the lumbar (L5/S1) point sits on the spine curve (pelvis 0 → head 1), for the centre of mass."""
NECK, HEAD = 4, 5
LEFT_HIP, LEFT_KNEE, LEFT_ANKLE, LEFT_TOE = 6, 7, 8, 9
RIGHT_HIP, RIGHT_KNEE, RIGHT_ANKLE, RIGHT_TOE = 10, 11, 12, 13
LEFT_SHOULDER, LEFT_ELBOW, LEFT_WRIST = 14, 15, 16
RIGHT_SHOULDER, RIGHT_ELBOW, RIGHT_WRIST = 17, 18, 19
FEET = (LEFT_ANKLE, LEFT_TOE, RIGHT_ANKLE, RIGHT_TOE)

MIRROR: tuple[int, ...] = tuple(
    JOINT_INDEX[n.replace("left_", "@").replace("right_", "left_").replace("@", "right_")]
    for n in CANONICAL_JOINTS
)
"""Index permutation that swaps left and right joints (for mirroring)."""

import json
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from stride.io import Motion

# Canonical tree (parent of each canonical joint) for bone vectors.
PARENTS = (-1, 0, 1, 2, 3, 4,          # pelvis, spine, chest, upper_chest, neck, head
           0, 6, 7, 8, 0, 10, 11, 12,  # left hip, knee, ankle, toe; right ...
           3, 14, 15, 3, 17, 18)       # left shoulder, elbow, wrist; right ...


def _tree_matrices() -> tuple[np.ndarray, np.ndarray]:
    """``(D, A)``, 19 x 19 over joints 1..19: bones = D @ joints (joint minus parent; the pelvis
    is the origin) and joints = A @ bones (A = D⁻¹: A[j, k] = 1 when bone k lies on the path
    from the pelvis to joint j)."""
    D = np.eye(19, dtype=np.float32)
    for j in range(1, 20):
        if PARENTS[j] > 0:
            D[j - 1, PARENTS[j] - 1] = -1.0
    return D, np.rint(np.linalg.inv(D)).astype(np.float32)


BONES_OF_JOINTS, JOINTS_OF_BONES = _tree_matrices()

CANONICAL_BONES = np.array([0.1243, 0.1242, 0.1241, 0.1243, 0.1242,      # pelvis→spine … neck→head
                            0.0808, 0.4881, 0.5119, 0.1468,              # left hip, thigh, shin, foot
                            0.0808, 0.4881, 0.5119, 0.1468,              # right
                            0.1787, 0.3039, 0.2784, 0.1758, 0.3039, 0.2784],  # shoulder girdle, arms
                           dtype=np.float32)
"""Length of the bone ending at each canonical joint 1..19, in leg lengths: the Bandai rig's
(median over the training cache; every Bandai clip uses that one rig), i.e. the proportions the
shipped networks were trained on.  :func:`stride.features.retarget_pose` maps any rig onto them."""


# Rig joints picked directly (the pelvis and spine points are derived, see module doc).
MAPPED_JOINTS: tuple[str, ...] = (
    "head",
    "left_hip", "left_knee", "left_ankle", "left_toe",
    "right_hip", "right_knee", "right_ankle", "right_toe",
    "left_shoulder", "left_elbow", "left_wrist",
    "right_shoulder", "right_elbow", "right_wrist",
)
OPTIONAL_JOINTS = ("left_toe", "right_toe")
"""Joints a rig may lack; they are then placed on the ankle's End Site (see :class:`RigMapping`)."""

TOE_ON_END_SITE = 0.75
"""Fraction of the ankle → foot End Site segment used as the toe when a rig has no toe joint."""


def _to_right(name: str) -> str:
    """The right-side twin of a left-side joint name (``LeftArm`` → ``RightArm``, ``UpperArm_L`` → ``UpperArm_R``)."""
    for pattern, repl in ((r"Left", "Right"), (r"left", "right"), (r"_L$", "_R"), (r"^L_", "R_"),
                          (r"^l(?=[A-Z])", "r"), (r"^L(?=[A-Z])", "R")):
        if re.search(pattern, name):
            return re.sub(pattern, repl, name, count=1)
    raise ValueError(f"no side marker in {name!r}")


# Candidate names per canonical joint, most specific first (MotionBuilder's "LeftShoulder" is a
# clavicle, 3ds Max Biped's is the upper arm: a shoulder not found by name is the elbow's parent).  Matching is exact after
# normalisation (lower case, namespace prefixes such as "mixamorig:" / "Character1_" /
# "Bip01 " removed, separators dropped).  Sources: Bandai Namco Research Motion, CMU
# (MotionBuilder and cgspeed 3ds Max / Daz conversions), Xsens MVN, Perception Neuron /
# Axis, Mixamo, Rokoko Studio, SMPL / AMASS.
_CANDIDATES_LEFT: dict[str, list[str]] = {
    "hip": ["UpperLeg_L", "LeftUpLeg", "LeftUpperLeg", "LeftThigh", "LThigh", "LeftHip",
            "L_Hip", "left_hip", "lThigh", "LHip"],
    "knee": ["LowerLeg_L", "LeftLeg", "LeftLowerLeg", "LeftLowLeg", "LeftShin", "LShin", "LeftKnee",
             "L_Knee", "left_knee", "lShin", "LKnee"],
    "ankle": ["Foot_L", "LeftFoot", "LFoot", "LeftAnkle", "L_Ankle", "left_ankle", "lFoot",
              "LAnkle"],
    "toe": ["Toes_L", "LeftToeBase", "LeftToe", "LToe", "LeftToes", "lToe", "LeftFootToe"],
    "shoulder": ["UpperArm_L", "LeftArm", "LeftUpperArm", "LeftUpArm", "LArm", "LShldr", "lShldr",
                 "L_Shoulder", "left_shoulder", "LeftShoulderJoint"],
    "elbow": ["LowerArm_L", "LeftForeArm", "LeftLowerArm", "LeftLowArm", "LForeArm", "lForeArm", "L_Elbow",
              "left_elbow", "LeftElbow"],
    "wrist": ["Hand_L", "LeftHand", "LHand", "lHand", "L_Wrist", "left_wrist", "LeftWrist"],
}
CANDIDATES: dict[str, list[str]] = {"head": ["Head", "head"]}
for _part, _names in _CANDIDATES_LEFT.items():
    CANDIDATES[f"left_{_part}"] = _names
    CANDIDATES[f"right_{_part}"] = [_to_right(n) for n in _names]

# SMPL names collide with MotionBuilder names ("left_foot" is SMPL's toe, "LeftFoot" is an
# ankle elsewhere; SMPL's "left_shoulder" is the gleno-humeral joint as ours), so SMPL rigs
# are recognised first and mapped with their own table.
_SMPL = {
    "head": "head",
    "left_hip": "left_hip", "left_knee": "left_knee", "left_ankle": "left_ankle",
    "left_toe": "left_foot", "left_shoulder": "left_shoulder", "left_elbow": "left_elbow",
    "left_wrist": "left_wrist",
}
_SMPL.update({k.replace("left", "right"): v.replace("left", "right") for k, v in list(_SMPL.items())})
_SMPL_ALT = {k: v.replace("left_", "L_").replace("right_", "R_")
             .replace("head", "Head").replace("_foot", "_Foot").replace("_hip", "_Hip")
             .replace("_knee", "_Knee").replace("_ankle", "_Ankle").replace("_shoulder", "_Shoulder")
             .replace("_elbow", "_Elbow").replace("_wrist", "_Wrist") for k, v in _SMPL.items()}

_PREFIX = re.compile(r"^(.*[:|])|^(mixamorig\d*_?)|^(character\d*_)|^(bip\d*[ _])|^(b_)", re.I)


def normalise_name(name: str) -> str:
    """Lower-case a joint name and strip namespaces and separators: ``mixamorig:LeftArm`` → ``leftarm``."""
    name = _PREFIX.sub("", name.strip())
    return re.sub(r"[\s_.\-]", "", name).lower()


class MappingError(ValueError):
    """A rig could not be mapped onto the canonical skeleton."""


@dataclass(frozen=True)
class RigMapping:
    """Which rig joint stands for each canonical joint.

    Attributes:
        joints: canonical name → rig joint index, for every name in :data:`MAPPED_JOINTS`.
            A toe missing from the rig maps to ``-1`` and is placed at
            :data:`TOE_ON_END_SITE` of the ankle → End Site segment.
        spine_chain: rig joint indices strictly between the hips' common ancestor and the
            head, bottom to top; with the pelvis point and the head they define the spine curve.
        rig: a short description of what was recognised (``"auto"``, ``"smpl"``, ``"user"``,
            ``"topology"``).
        rules: canonical name → the rule that picked its joint (``"name: Bandai"``,
            ``"name: side prefix l/r"``, ``"parent of the elbow"``, ``"topology"``, ...).
    """

    joints: dict[str, int]
    spine_chain: tuple[int, ...]
    rig: str = "auto"
    rules: dict[str, str] = field(default_factory=dict, compare=False)

    def describe(self, motion: "Motion") -> dict[str, str]:
        """Canonical name → rig joint name (or a note for derived points)."""
        names = motion.joint_names
        out = {"pelvis": f"midpoint of {names[self.joints['left_hip']]} and {names[self.joints['right_hip']]}"}
        chain = " → ".join(["pelvis", *(names[i] for i in self.spine_chain), names[self.joints["head"]]])
        for n in ("spine", "chest", "upper_chest", "neck"):
            out[n] = f"spine curve ({chain})"
        for n in MAPPED_JOINTS:
            i = self.joints[n]
            out[n] = names[i] if i >= 0 else f"End Site of {names[self.joints[n.replace('toe', 'ankle')]]}"
        return {n: out[n] for n in CANONICAL_JOINTS}


def load_mapping_file(path: str | Path) -> dict[str, str]:
    """Read a user mapping (TOML or JSON): ``{canonical_name: rig_joint_name}``.

    TOML example::

        left_hip = "Thigh.L"
        left_knee = "Shin.L"
        ...
    """
    path = Path(path)
    try:
        text = path.read_text()
        data = tomllib.loads(text) if path.suffix.lower() == ".toml" else json.loads(text)
    except (OSError, ValueError) as e:
        raise MappingError(f"{path}: cannot read joint mapping ({e}); expected a TOML or JSON "
                           "table of canonical joint name = rig joint name") from e
    data = data.get("joints", data)
    unknown = sorted(set(data) - set(MAPPED_JOINTS))
    if unknown:
        raise MappingError(f"{path}: unknown canonical joint(s) {unknown}; valid names are "
                           f"{list(MAPPED_JOINTS)}")
    return {k: str(v) for k, v in data.items()}


def mapping_file_text(mapping: "RigMapping", motion: "Motion") -> str:
    """A mapping file (TOML, :func:`load_mapping_file` reads it back) of ``mapping``: one line per
    canonical joint with the rig joint and, as a comment, the rule that picked it; a toe placed on the
    ankle's End Site is written ``"<ankle>.end"``.  Edit a line to fix a joint."""
    names = motion.joint_names
    where = f" for {Path(motion.path).name}" if getattr(motion, "path", None) else ""
    lines = [f"# stride joint mapping{where}: canonical joint = rig joint (stride inspect --write-mapping).",
             "# Fix a wrong line and pass the file with --mapping; lines you delete are found automatically."]
    for canon in MAPPED_JOINTS:
        i = mapping.joints[canon]
        rig = names[i] if i >= 0 else f"{names[mapping.joints[canon.replace('toe', 'ankle')]]}.end"
        rule = mapping.rules.get(canon, "")
        lines.append(f"{canon} = {json.dumps(rig)}" + (f"  # {rule}" if rule else ""))
    return "\n".join(lines) + "\n"


def ancestors_of(parents: np.ndarray, joint: int) -> list[int]:
    """``joint`` and its ancestors up to the root, in that order."""
    out = []
    while joint >= 0:
        out.append(joint)
        joint = int(parents[joint])
    return out


# ----------------------------------------------------------------------------------------
# Naming schemes beyond the exact candidates, and the topology fallback.

_SCHEME_PREFIX = re.compile(r"^(?:(?P<mixamo>mixamorig\d*_?)|(?P<cc>CC_Base_)|(?P<biped>bip\d*[ _])|(?P<vroid>J_Bip_)|"
                            r"(?P<mb>character\d*_)|(?P<rigify>(?:DEF|ORG)[-_.])|(?P<ns>[^:|]*[:|]))", re.I)
_PREFIX_LABEL = {"ns": "namespace", "mixamo": "mixamorig", "cc": "CC_Base_", "biped": "Bip01", "vroid": "J_Bip_",
                 "mb": "Character1_", "rigify": "DEF-"}
_SIDE_FORMS = (  # (pattern on the prefix-stripped name, regex flags, label)
    (r"^(?P<side>left|right)[\s_.\-]*(?P<part>.+)$", re.I, "Left/Right words"),
    (r"^(?P<part>.+?)[\s_.\-]*(?P<side>left|right)$", re.I, "Left/Right suffix words"),
    (r"^(?P<side>[LR])[\s_.\-](?P<part>.+)$", 0, "side prefix L_/R_"),
    (r"^(?P<part>.+?)[\s_.\-](?P<side>[LR])$", 0, "side suffix _L/_R"),
    (r"^(?P<side>[lr])[\s_.\-](?P<part>.+)$", 0, "side prefix l_/r_"),
    (r"^(?P<part>.+?)[\s_.\-](?P<side>[lr])$", 0, "side suffix _l/_r"),
    (r"^(?P<side>[lr])(?P<part>[A-Z].+)$", 0, "side prefix l/r"),
    (r"^(?P<side>[LR])(?P<part>[A-Z][a-z].+)$", 0, "side prefix L/R"),
    (r"^(?P<side>[LR])(?P<part>[A-Z][A-Z][a-z]+)$", 0, "side prefix L/R"),  # OptiTrack Motive: LUArm, LFArm
)
# Body-part words, most specific first.  "shoulder" is absent on purpose (a clavicle in many rigs: the
# shoulder is the elbow's parent); where a rig names both an "ankle" and a "foot", the foot is below
# the ankle, at the toes (Azure Kinect).
_PART_WORDS: dict[str, tuple[str, ...]] = {
    "hip": ("upleg", "upperleg", "thigh", "thighbend", "legupper", "femur", "hip"),
    "knee": ("lowerleg", "lowleg", "leglower", "shin", "calf", "tibia", "knee", "leg"),
    "ankle": ("ankle", "foot"),
    "toe": ("toebase", "toe", "toes", "toe0", "toejoint", "foottoe", "ball", "foot"),
    "elbow": ("forearm", "forearmbend", "lowerarm", "lowarm", "armlower", "farm", "elbow"),
    "wrist": ("hand", "wrist"),
    "shoulder": ("upperarm", "uparm", "uarm", "armupper", "humerus", "shldr", "shldrbend", "arm"),
}
_HEAD_EXCLUDE = ("top", "end", "nub", "site", "tip", "twist", "jaw", "eye")


def parse_joint_name(name: str) -> tuple[str | None, str, str, str]:
    """``(side, part, form, prefix)`` of a rig joint name: side ``"left"``/``"right"`` (``None``
    when the name has no side marker), the body-part word lower-cased without separators, the
    naming form that matched (``"side prefix l/r"``, ...) and the vendor prefix that was removed
    (``"mixamorig"``, ``"CC_Base_"``, ...; ``""`` when none)."""
    raw, prefix = name.strip(), ""
    while (m := _SCHEME_PREFIX.match(raw)) and m.end() < len(raw):
        prefix = prefix or _PREFIX_LABEL[m.lastgroup]
        raw = raw[m.end():]
    raw = raw.lstrip(" _.-") or raw  # mocopi's FBX: "human_low:_l_up_leg"
    for pattern, flags, label in _SIDE_FORMS:
        m = re.match(pattern, raw, flags)
        if m:
            side = "left" if m.group("side").lower().startswith("l") else "right"
            return side, re.sub(r"[\s_.\-]", "", m.group("part")).lower(), label, prefix
    return None, re.sub(r"[\s_.\-]", "", raw).lower(), "", prefix


def _rig_vendor(names: list[str], smpl: bool) -> str:
    """A vendor name for the rule column when the whole rig uses a known naming."""
    if smpl:
        return "SMPL"
    have = {normalise_name(n) for n in names}
    if any(n.lower().startswith("mixamorig") for n in names):
        return "Mixamo"
    if any(re.match(r"bip\d*[ _]", n, re.I) for n in names):
        return "3ds Max Biped"
    for key, vendor in (("upperlegl", "Bandai"), ("leftupleg", "MotionBuilder/CMU"),
                        ("leftupperleg", "Xsens/Unity humanoid"), ("leftthigh", "Rokoko"),
                        ("luarm", "OptiTrack Motive"), ("lthigh", "cgspeed/Daz"), ("lefthip", "3ds Max Biped"),
                        ("lupleg", "mocopi")):
        if key in have:
            return vendor
    return "known names"


def _name_rule(prefix: str, form: str) -> str:
    """The rule column of a joint found by naming scheme: ``"name: CC_Base_ + side prefix L_/R_"``."""
    return f"name: {prefix + ' + ' if prefix else ''}{form}"


def _shared_prefix(names: list[str]) -> str:
    """The start every joint name shares, up to and including its last separator (OptiTrack Motive's
    ``Skeleton1_``), or ``""``."""
    m = re.match(r"^(.*[\s_.:|\-])", os.path.commonprefix(names))
    return m.group(1) if m and all(len(n) > m.end() for n in names) else ""


def _map_by_scheme(names: list[str], joints: dict[str, int], rules: dict[str, str]) -> None:
    """Fill the canonical joints still missing from ``joints`` by side marker and body-part word
    (``lHip``, ``L_Thigh``, ``thigh_l``, ``CC_Base_L_Calf``, ``Bip01 L Forearm``, ...; a start that
    every name shares is dropped where the whole name has no side marker)."""
    shared = _shared_prefix(names)
    parsed = [parse_joint_name(n) for n in names]
    if shared:
        parsed = [p if p[0] else (*parse_joint_name(n[len(shared):])[:3], shared) for n, p in zip(names, parsed)]
    used = set(joints.values())
    for side in ("left", "right"):
        for part, words in _PART_WORDS.items():
            canon = f"{side}_{part}"
            if canon in joints:
                continue
            for word in words:
                hit = next((i for i, (s, w, _, _) in enumerate(parsed) if s == side and w == word and i not in used), None)
                if hit is not None:
                    joints[canon] = hit
                    used.add(hit)
                    form, prefix = parsed[hit][2], parsed[hit][3]
                    rules[canon] = _name_rule(prefix, form)
                    break
    if "head" not in joints:
        heads = [i for i, (s, w, _, _) in enumerate(parsed) if s is None and w.endswith("head")
                 and not any(x in w for x in _HEAD_EXCLUDE) and i not in used]
        if heads:
            hit = min(heads, key=lambda i: (parsed[i][1] != "head", i))
            joints["head"] = hit
            rules["head"] = _name_rule(parsed[hit][3], "head")


def _longest_chain(start: int, children: list[list[int]], bone: np.ndarray) -> list[int]:
    """``start`` and the joints below it along the longest path (sum of bone lengths) to a leaf."""
    memo: dict[int, float] = {}

    def depth(j: int) -> float:
        if j not in memo:
            memo[j] = max((bone[c] + depth(c) for c in children[j]), default=0.0)
        return memo[j]

    chain = [start]
    while children[chain[-1]]:
        chain.append(max(children[chain[-1]], key=lambda c: bone[c] + depth(c)))
    return chain


def _two_long_bones(chain: list[int], bone: np.ndarray) -> int:
    """Index k in ``chain`` of the middle joint of its two longest consecutive bones (knee,
    elbow): maximises bone[chain[k]] + bone[chain[k + 1]]."""
    if len(chain) < 3:
        raise MappingError("a limb chain has fewer than three joints")
    return max(range(1, len(chain) - 1), key=lambda k: bone[chain[k]] + bone[chain[k + 1]])


def _tree(motion: "Motion") -> dict:
    """The hierarchy's shape: ``children``, mean ``bone`` lengths ``(J,)`` over up to 8 frames,
    subtree ``size`` and ``leaves``, the longest path ``reach`` below each joint, and the sampled
    global positions ``g`` ``(k, J, 3)`` with their ``frames``."""
    parents = np.asarray(motion.parents)
    J = len(parents)
    children: list[list[int]] = [[] for _ in range(J)]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    n = motion.n_frames
    frames = np.unique(np.linspace(0, max(n - 1, 0), min(max(n, 1), 8)).astype(int))
    g = dataclasses.replace(motion, channel_values=motion.channel_values[frames]).global_positions()  # (k, J, 3)
    bone = np.linalg.norm(g - g[:, np.maximum(parents, 0)], axis=-1).mean(axis=0)
    bone[parents < 0] = 0.0
    size, leaves = np.ones(J, int), np.array([0 if c else 1 for c in children])
    for j in range(J - 1, -1, -1):  # BVH order: parents before children
        if parents[j] >= 0:
            size[parents[j]] += size[j]
            leaves[parents[j]] += leaves[j]
    reach = np.zeros(J)  # longest path length below each joint
    for j in range(J - 1, -1, -1):
        for c in children[j]:
            reach[j] = max(reach[j], bone[c] + reach[c])
    return {"children": children, "bone": bone, "size": size, "leaves": leaves, "reach": reach, "g": g,
            "frames": frames}


def _spine_and_legs(t: dict, long) -> tuple[int, list[int]]:
    """The spine's first joint and the two legs' first joints, below the first joint that splits
    into three long branches (or two, one of which splits into the legs)."""
    children, size, bone, reach = t["children"], t["size"], t["bone"], t["reach"]
    hub = 0
    while True:
        majors = [c for c in children[hub] if long(c)]
        if len(majors) == 1:
            hub = majors[0]
            continue
        if len(majors) >= 3:
            spine = max(majors, key=lambda c: size[c])
            return spine, sorted((c for c in majors if c != spine), key=lambda c: -(bone[c] + reach[c]))[:2]
        if len(majors) == 2:
            spine, pelvis = sorted(majors, key=lambda c: -size[c])
            legs = [c for c in children[pelvis] if long(c)]
            if len(legs) == 2:
                return spine, legs
        raise MappingError("topology: no joint splits into two legs and a spine")


def _arms_and_head(t: dict, spine: int, scale: float) -> tuple[list[tuple[int, int, int]], int]:
    """(shoulder, elbow, wrist) of both arms, from the first spine joint with two long side
    branches and a third (the neck), and the head at the end of the neck's chain."""
    children, bone, reach, leaves = t["children"], t["bone"], t["reach"], t["leaves"]
    j = spine
    while True:
        side = sorted(children[j], key=lambda c: -(bone[c] + reach[c]))
        arms = [c for c in side if bone[c] + reach[c] >= 0.3 * reach[spine]][:2]
        if len(arms) == 2 and len(side) >= 3:
            neck = side[2]
            break
        if not side:
            raise MappingError("topology: no joint of the spine carries two arms and a neck")
        j = side[0]
    arm_joints = []
    for arm in arms:  # the wrist: the last joint above several fingers; without fingers, two long bones
        chain = _longest_chain(arm, children, bone)
        k = next((i - 1 for i in range(len(chain) - 1, 1, -1) if leaves[chain[i]] >= 2), None)
        k = _two_long_bones(chain, bone) if k is None else k
        arm_joints.append((chain[k - 1], chain[k], chain[k + 1]))
    chain = _longest_chain(neck, children, bone)  # the head: where a face rig branches, else the end
    h = next((i for i in range(1, len(chain)) if len(children[chain[i]]) >= 2), len(chain) - 1)
    if h > 1 and h < len(chain) - 1 and bone[chain[h]] < 0.02 * scale:  # a face hub on the head joint
        h -= 1
    return arm_joints, chain[h]


def _left_first(motion: "Motion", t: dict, limbs: list, arm_joints: list, head: int) -> None:
    """Order ``limbs`` and ``arm_joints`` (in place) left, right: forward (ankle → toe) =
    (left hip − right hip) × up, and the left shoulder on the left hip's side."""
    g, frames = t["g"], t["frames"]
    (h1, _, a1, t1), (h2, _, a2, t2) = limbs
    up = (g[:, head] - 0.5 * (g[:, h1] + g[:, h2])).mean(axis=0)
    up /= max(np.linalg.norm(up), 1e-12)

    def toe_point(ankle, toe):
        if toe >= 0:
            return g[:, toe]
        sub = dataclasses.replace(motion, channel_values=motion.channel_values[frames])
        return g[:, ankle] + _end_site_offsets(sub, ankle)

    fwd = (toe_point(a1, t1) - g[:, a1] + toe_point(a2, t2) - g[:, a2]).mean(axis=0)
    fwd -= up * np.dot(fwd, up)
    lat = (g[:, h1] - g[:, h2]).mean(axis=0)
    if np.dot(np.cross(lat, up), fwd) < 0:
        limbs.reverse()
        lat = -lat
    sh = [g[:, a[0]].mean(axis=0) for a in arm_joints]
    if np.dot(sh[0] - sh[1], lat) < 0:
        arm_joints.reverse()


def map_by_topology(motion: "Motion") -> dict[str, int]:
    """Canonical joints from the hierarchy and the bone lengths alone (names are not read).

    The body splits at the first joint below the root with three long branches, or with two of
    which one splits again into two (a separate pelvis joint): the branch with the most joints
    is the spine, the other two the legs.  Along each leg's longest chain the two longest
    consecutive bones are thigh and shin (hip, knee, ankle; the next joint is the toe, or the
    ankle's End Site).  Up the spine, the first joint with two long side branches is the chest:
    the two longest are the arms (shoulder, elbow, wrist: again the two longest consecutive
    bones), the next one carries the neck, and the end of its longest chain is the head.  Left
    and right come from the geometry: forward (ankle → toe) = (left hip − right hip) × up.

    Raises:
        MappingError: when the hierarchy does not look like a biped.
    """
    t = _tree(motion)
    bone, reach = t["bone"], t["reach"]
    scale = max(reach[0], 1e-9)
    spine, legs = _spine_and_legs(t, lambda j: bone[j] + reach[j] >= 0.2 * scale)
    limbs = []
    for leg in legs:
        chain = _longest_chain(leg, t["children"], bone)
        k = _two_long_bones(chain, bone)
        toe = chain[k + 2] if k + 2 < len(chain) else -1
        if toe < 0 and chain[k + 1] not in motion.end_sites:
            raise MappingError("topology: a leg ends at its ankle without an End Site")
        limbs.append((chain[k - 1], chain[k], chain[k + 1], toe))
    arm_joints, head = _arms_and_head(t, spine, scale)
    _left_first(motion, t, limbs, arm_joints, head)
    out = {"head": head}
    for side, (hip, knee, ankle, toe), (shoulder, elbow, wrist) in zip(("left", "right"), limbs, arm_joints):
        out.update({f"{side}_hip": hip, f"{side}_knee": knee, f"{side}_ankle": ankle, f"{side}_toe": toe,
                    f"{side}_shoulder": shoulder, f"{side}_elbow": elbow, f"{side}_wrist": wrist})
    return out


def mapping_warnings(joints: np.ndarray, pose: bool = True) -> list[str]:
    """Signs that a rig mapping is wrong, from canonical joints ``(frames, 20, 3)`` (cm, Y up):
    left/right bone lengths that disagree by more than 10 %, shoulders closer together than 0.18 leg
    lengths (clavicles taken for shoulders), legs shorter than arms; with ``pose``, also the checks
    that read the pose, which a clip spent lying on the ground sets off too: a head below the hips,
    left and right swapped (the feet point backwards in the hip-line frame)."""
    j = np.asarray(joints, float)
    length = lambda a, b: float(np.median(np.linalg.norm(j[:, a] - j[:, b], axis=-1)))  # noqa: E731
    out = []
    for name, (la, lb), (ra, rb) in (("thigh", (LEFT_HIP, LEFT_KNEE), (RIGHT_HIP, RIGHT_KNEE)),
                                     ("shin", (LEFT_KNEE, LEFT_ANKLE), (RIGHT_KNEE, RIGHT_ANKLE)),
                                     ("foot", (LEFT_ANKLE, LEFT_TOE), (RIGHT_ANKLE, RIGHT_TOE)),
                                     ("upper arm", (LEFT_SHOULDER, LEFT_ELBOW), (RIGHT_SHOULDER, RIGHT_ELBOW)),
                                     ("forearm", (LEFT_ELBOW, LEFT_WRIST), (RIGHT_ELBOW, RIGHT_WRIST))):
        left, right = length(la, lb), length(ra, rb)
        if max(left, right) > 0 and abs(left - right) > 0.1 * max(left, right):
            out.append(f"left and right {name} lengths disagree: {left:.1f} vs {right:.1f} cm")
    legs = np.mean([length(LEFT_HIP, LEFT_KNEE) + length(LEFT_KNEE, LEFT_ANKLE),
                    length(RIGHT_HIP, RIGHT_KNEE) + length(RIGHT_KNEE, RIGHT_ANKLE)])
    arms = np.mean([length(LEFT_SHOULDER, LEFT_ELBOW) + length(LEFT_ELBOW, LEFT_WRIST),
                    length(RIGHT_SHOULDER, RIGHT_ELBOW) + length(RIGHT_ELBOW, RIGHT_WRIST)])
    shoulders = length(LEFT_SHOULDER, RIGHT_SHOULDER)
    if shoulders < 0.18 * legs:
        out.append(f"the shoulders are {shoulders:.1f} cm apart, {shoulders / legs:.2f} of the leg length (0.24 or "
                   "more on every rig we have): is a clavicle mapped as the shoulder?")
    if legs < arms:
        out.append(f"legs shorter than arms ({legs:.1f} vs {arms:.1f} cm): are legs and arms swapped?")
    if not pose:
        return out
    if np.median(j[:, HEAD, 1] - j[:, PELVIS, 1]) <= 0:
        out.append("the head is below the pelvis: wrong up axis or head joint")
    lat = j[:, LEFT_HIP] - j[:, RIGHT_HIP]
    fwd = np.stack([-lat[:, 2], lat[:, 0]], axis=1)
    foot = (j[:, LEFT_TOE] - j[:, LEFT_ANKLE] + j[:, RIGHT_TOE] - j[:, RIGHT_ANKLE])[:, [0, 2]]
    if np.median((fwd * foot).sum(axis=1)) < 0:
        out.append("the feet point backwards in the hip-line frame: left and right may be swapped")
    return out


def map_rig(motion: "Motion", user: dict[str, str] | str | Path | None = None) -> RigMapping:
    """Map a rig onto the canonical skeleton.

    Joints are found by the user's mapping, then by name (known rigs, then naming schemes),
    then by the hierarchy (:func:`map_by_topology`) where the names leave joints missing.

    Args:
        motion: the parsed clip (only joint names and the hierarchy are used).
        user: optional mapping ``{canonical: rig joint name}`` or a path to a TOML/JSON
            file holding one; it overrides the automatic guesses joint by joint.

    Raises:
        MappingError: listing the canonical joints that could not be found and the file's
            joint names, so that the user can write a mapping file.
    """
    where = f"{motion.path}: " if getattr(motion, "path", None) else ""
    if isinstance(user, (str, Path)):
        user = load_mapping_file(user)
    joints, rules, rig = _map_by_names(motion, dict(user or {}), where)
    rig = _complete_by_topology(motion, joints, rules, rig, where)
    chain = _spine_chain(motion, joints, where)
    return RigMapping(joints=joints, spine_chain=chain, rig=rig, rules={c: rules.get(c, "") for c in MAPPED_JOINTS})


def _map_by_names(motion: "Motion", user: dict[str, str], where: str) -> tuple[dict[str, int], dict[str, str], str]:
    """``(joints, rules, rig)`` from the user's mapping, the candidate names and the naming schemes."""
    names = motion.joint_names
    exact = {n: i for i, n in enumerate(names)}
    norm: dict[str, int] = {}
    for i, n in enumerate(names):
        norm.setdefault(normalise_name(n), i)
    joints: dict[str, int] = {}
    rig = "user" if user else "auto"
    smpl = next((t for t in (_SMPL, _SMPL_ALT) if all(normalise_name(v) in norm for v in t.values())), None)
    for canon in MAPPED_JOINTS:
        if canon in user:
            name = user[canon]
            if name in exact:
                joints[canon] = exact[name]
            elif name.endswith(".end") and name[:-4] in exact and canon in OPTIONAL_JOINTS:
                joints[canon] = -1
            else:
                raise MappingError(f"{where}mapping says {canon} = {name!r}, but the file has no joint "
                                   f"of that name; its joints are: {', '.join(names)}")
            continue
        cands = [smpl[canon]] if smpl else CANDIDATES[canon]
        if smpl:
            rig = "smpl"
        hit = next((norm[normalise_name(c)] for c in cands if normalise_name(c) in norm), None)
        if hit is not None:
            joints[canon] = hit
    vendor = _rig_vendor(names, smpl is not None)
    rules = {c: ("user mapping" if c in user else f"name: {vendor}") for c in joints}
    _map_by_scheme(names, joints, rules)  # other naming schemes: lHip, L_Thigh, thigh_l, CC_Base_L_Calf, ...
    _upper_arm_below_clavicle(motion, joints, rules, user)
    for side in ("left", "right"):  # 3ds Max Biped naming: LeftCollar → LeftShoulder (upper arm) → LeftElbow
        shoulder, elbow = f"{side}_shoulder", joints.get(f"{side}_elbow")
        if shoulder not in joints and elbow is not None and motion.parents[elbow] >= 0:
            joints[shoulder] = int(motion.parents[elbow])
            rules[shoulder] = "parent of the elbow"
    for toe in OPTIONAL_JOINTS:
        ankle = joints.get(toe.replace("toe", "ankle"))
        if toe not in joints and ankle is not None and ankle in motion.end_sites:
            joints[toe] = -1
            rules[toe] = "End Site of the ankle"
    return joints, rules, rig


def _upper_arm_below_clavicle(motion: "Motion", joints: dict[str, int], rules: dict[str, str],
                              user: dict[str, str]) -> None:
    """A shoulder found by name with a joint named as the same side's upper arm between it and the
    elbow is a clavicle (mocopi: ``l_shoulder`` → ``l_up_arm`` → ``l_low_arm``): take the upper arm
    (in place; the user's mapping is kept)."""
    for side in ("left", "right"):
        shoulder, elbow = joints.get(f"{side}_shoulder"), joints.get(f"{side}_elbow")
        if f"{side}_shoulder" in user or shoulder is None or elbow is None:
            continue
        up = ancestors_of(np.asarray(motion.parents), elbow)[1:]
        if shoulder not in up:
            continue
        for j in reversed(up[:up.index(shoulder)]):  # from just below the shoulder down to the elbow
            s, part, form, prefix = parse_joint_name(motion.joint_names[j])
            if s == side and part in _PART_WORDS["shoulder"]:
                joints[f"{side}_shoulder"] = j
                rules[f"{side}_shoulder"] = _name_rule(prefix, f"{form} (below a clavicle)")
                break


def _complete_by_topology(motion: "Motion", joints: dict[str, int], rules: dict[str, str], rig: str,
                          where: str) -> str:
    """Fill the joints the names missed from :func:`map_by_topology` (in place), where the
    hierarchy agrees with every joint the names found; returns the rig label."""
    missing = [c for c in MAPPED_JOINTS if c not in joints]
    if not missing:
        return rig
    note = ""
    try:
        topo = map_by_topology(motion)
        clash = [c for c, i in joints.items() if topo[c] != i]
    except MappingError as e:
        topo, clash, note = None, [], f" (topology fallback: {e})"
    if clash:
        note = f" (topology fallback disagrees with the names for {', '.join(clash)})"
    elif topo is not None:
        for c in missing:
            joints[c] = topo[c]
            rules[c] = "topology"
        return "topology" if len(missing) == len(MAPPED_JOINTS) else rig
    raise MappingError(
        f"{where}cannot map this rig onto stride's canonical skeleton: no joint found for "
        f"{', '.join(missing)}{note}. The file's joints are: {', '.join(motion.joint_names)}. Write a mapping "
        "file (TOML or JSON, canonical name = rig joint name, e.g. left_knee = \"Shin_L\") "
        "and pass it with --mapping.")


def _spine_chain(motion: "Motion", joints: dict[str, int], where: str) -> tuple[int, ...]:
    """Check that each limb is a chain of the hierarchy; the spine joints from the lowest common
    ancestor of the hips and the head up to the head (exclusive at both ends)."""
    names = motion.joint_names
    parents = np.asarray(motion.parents)
    ancestors = lambda i: ancestors_of(parents, i)  # noqa: E731
    for side in ("left", "right"):
        for a, b in (("hip", "knee"), ("knee", "ankle"), ("shoulder", "elbow"), ("elbow", "wrist")):
            ia, ib = joints[f"{side}_{a}"], joints[f"{side}_{b}"]
            if ia not in ancestors(ib):
                raise MappingError(f"{where}{side}_{a} ({names[ia]}) is not an ancestor of "
                                   f"{side}_{b} ({names[ib]}); check the joint mapping")
    left_up, right_up = ancestors(joints["left_hip"]), set(ancestors(joints["right_hip"]))
    head_up = ancestors(joints["head"])
    # lowest common ancestor of the hips and the head (the hips' own one on most rigs; on the
    # Reallusion CC rig the legs hang from CC_Base_Pelvis, the spine from its parent CC_Base_Hip)
    base = next(i for i in left_up if i in right_up and i in head_up)
    if base == joints["head"]:
        raise MappingError(f"{where}the head ({names[joints['head']]}) is an ancestor of the hips; "
                           "check the joint mapping")
    return tuple(reversed(head_up[1:head_up.index(base)]))


def points_on_curve(curve: np.ndarray, fractions: tuple[float, ...]) -> np.ndarray:
    """Points at given fractions of the arc length of a polyline.

    Args:
        curve: ``(frames, K, 3)`` polyline vertices per frame.
        fractions: values in [0, 1].
    Returns:
        ``(frames, len(fractions), 3)``.
    """
    seg = np.linalg.norm(np.diff(curve, axis=1), axis=-1)  # (F, K-1)
    cum = np.concatenate([np.zeros_like(seg[:, :1]), np.cumsum(seg, axis=1)], axis=1)  # (F, K)
    target = np.asarray(fractions, dtype=np.float64)[None, :] * cum[:, -1:]  # (F, n)
    k = np.clip((cum[:, None, 1:-1] < target[..., None]).sum(axis=-1), 0, seg.shape[1] - 1)  # segment per point
    rows = np.arange(len(curve))[:, None]
    alpha = (target - cum[rows, k]) / np.maximum(seg[rows, k], 1e-12)
    return curve[rows, k] + alpha[..., None] * (curve[rows, k + 1] - curve[rows, k])


def canonical_joints(motion: "Motion", mapping: RigMapping,
                     positions: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Canonical joint positions of a clip, in the file's own units and axes.

    Args:
        motion: the clip.
        mapping: from :func:`map_rig`.
        positions: ``(frames, joints, 3)`` global rig joint positions if already computed.
    Returns:
        ``(joints, lumbar)``: ``(frames, 20, 3)`` canonical joints and ``(frames, 3)`` the
        lumbar (L5/S1) point at :data:`LUMBAR_FRACTION` of the spine curve.
    """
    g = motion.global_positions() if positions is None else positions
    m = mapping.joints
    out = np.empty(g.shape[:1] + (len(CANONICAL_JOINTS), 3))
    for name in MAPPED_JOINTS:
        i = m[name]
        if i >= 0:
            out[:, JOINT_INDEX[name]] = g[:, i]
    for toe in OPTIONAL_JOINTS:
        if m[toe] < 0:
            ankle = m[toe.replace("toe", "ankle")]
            out[:, JOINT_INDEX[toe]] = g[:, ankle] + TOE_ON_END_SITE * _end_site_offsets(motion, ankle)
    out[:, PELVIS] = 0.5 * (out[:, LEFT_HIP] + out[:, RIGHT_HIP])
    curve = np.concatenate([out[:, PELVIS:PELVIS + 1], g[:, list(mapping.spine_chain)],
                            out[:, HEAD:HEAD + 1]], axis=1)
    pts = points_on_curve(curve, (*SPINE_FRACTIONS, LUMBAR_FRACTION))
    out[:, list(SPINE_POINTS)] = pts[:, :4]
    return out, pts[:, 4]


def _end_site_offsets(motion: "Motion", joint: int) -> np.ndarray:
    """``(frames, 3)`` world-space vector from a joint to its End Site."""
    from stride.geometry import quat_apply

    return quat_apply(motion.global_rotations()[:, joint], motion.end_sites[joint])


# ----------------------------------------------------------------------------------------
# Units and axes: conversions happen here, at the edges, and nowhere else.

UNITS_CM: dict[str, float] = {"cm": 1.0, "m": 100.0, "mm": 0.1, "inch": 2.54, "cmu": 5.644}
"""Centimetres per file unit.  ``cmu``: the CMU database's ASF length unit (≈ 5.644 cm)."""
TYPICAL_LEG_CM = 85.0


def detect_units(leg_file_units: float) -> str:
    """Guess a file's length unit from its leg length (hip→knee→ankle), closest in log-scale
    to an adult's ~85 cm.  Pass the unit explicitly when the guess is wrong (children, giants)."""
    if not np.isfinite(leg_file_units) or leg_file_units <= 0:
        raise ValueError("cannot detect units: the leg length is zero or undefined")
    return min(UNITS_CM, key=lambda u: abs(np.log(leg_file_units * UNITS_CM[u] / TYPICAL_LEG_CM)))


UP_FLOOR_RATIO = 0.25
"""The floor cue decides when the lowest joint's height range along one axis is at most this
fraction of its range along the other ..."""
UP_FLOOR_TRAVEL_LEG = 0.3
"""... and the lowest joint moves at least this far (leg lengths) along the other."""
UP_FLOOR_OVERRULES_LEG = 1.0
"""Where the two cues disagree, the floor cue wins if the lowest joint travels this far along the
other axis (a body lying along it and moving); otherwise the clip is refused."""
UP_UPRIGHT = (0.5, 0.4)
"""The spine cue decides when the pelvis→neck direction's mean component along one axis is at least
0.5 and exceeds the other's by 0.4."""


def detect_up_axis(joints: np.ndarray, leg: float) -> str:
    """``"y"`` or ``"z"``: the file's up axis, from two cues in the pose and its motion.

    * **The floor**: along the up axis the lowest joint of each frame rests on the floor, so its
      height barely changes (5th to 95th percentile), whether the body stands, kneels, crawls or
      lies; along a horizontal axis it moves with the body.  Not decisive for a body that stays in
      place, nor on stairs and obstacles.
    * **The spine**: the pelvis→neck direction points up on average.  Not decisive, or wrong, for
      a body that lies or crawls for much of the clip.

    The floor cue decides where it is decisive (:data:`UP_FLOOR_RATIO`, :data:`UP_FLOOR_TRAVEL_LEG`),
    else the spine cue (:data:`UP_UPRIGHT`).  Where both are decisive and disagree, the floor
    wins only if the lowest joint travels at least :data:`UP_FLOOR_OVERRULES_LEG` along the other
    axis.  On 710 clips of every source (416 ten-second pieces of LAFAN1's full takes, falls, ground
    work and crawls among them) and their twins turned Z up, 1,420 in all, this rule is wrong on 1
    (a body lying still along a horizontal axis: a standing body in a file with that axis up) and
    refuses 19, lying or crawling in place; the spine cue alone was wrong on 48 and refused 108
    (docs/results.md, "Clips on the ground").

    Args:
        joints: ``(frames, 20, 3)`` canonical joints in the file's axes and units.
        leg: the leg length in the same units (:func:`stride.skeleton.body.leg_length`).
    Raises:
        ValueError: when neither cue decides, or they disagree: the message says what each found
            and asks for the up axis.
    """
    return up_axis_and_cue(joints, leg)[0]


def up_axis_and_cue(joints: np.ndarray, leg: float) -> tuple[str, str]:
    """:func:`detect_up_axis` and, in words, the cue that decided it and what it measured (for
    ``stride inspect``).  Same arguments and errors."""
    j = np.asarray(joints, dtype=np.float64)
    lowest = np.nanmin(j[:, :, 1:], axis=1)  # (frames, 2): the lowest joint along y and along z
    spread = (np.nanpercentile(lowest, 95, axis=0) - np.nanpercentile(lowest, 5, axis=0)) / leg
    spine = j[:, NECK] - j[:, PELVIS]
    upright = np.nanmean(spine[:, 1:] / np.linalg.norm(spine, axis=1, keepdims=True), axis=0)
    floor = (f"the lowest joint's height range is {spread[0]:.2f} leg lengths along y and {spread[1]:.2f} along z "
             "(the floor: small along the up axis)")
    spine_text = (f"the spine's mean direction {upright[0]:+.2f} along y and {upright[1]:+.2f} along z "
                  "(upright: near +1)")
    by_floor, by_spine = _floor_cue(spread), _spine_cue(upright)
    if by_floor is not None and (by_spine in (None, by_floor) or spread[1 - by_floor] >= UP_FLOOR_OVERRULES_LEG):
        return "yz"[by_floor], f"the floor: {floor}"
    if by_spine is not None and by_floor is None:
        return "yz"[by_spine], f"the spine: {spine_text}"
    raise ValueError(f"cannot detect the up axis: {floor}, {spine_text}; "
                     + ("they disagree" if by_floor is not None and by_spine is not None else "neither decides")
                     + " (a body lying or crawling in place?); pass the up axis explicitly (--up y or --up z)")


def _floor_cue(spread: np.ndarray) -> int | None:
    """0 (y) or 1 (z): the axis along which the lowest joint stays at one height, or ``None``."""
    b = int(np.argmin(spread))
    ok = spread[b] <= UP_FLOOR_RATIO * spread[1 - b] and spread[1 - b] >= UP_FLOOR_TRAVEL_LEG
    return b if ok else None


def _spine_cue(upright: np.ndarray) -> int | None:
    """0 (y) or 1 (z): the axis the spine points up along on average, or ``None``."""
    b = int(np.argmax(upright))
    ok = upright[b] >= UP_UPRIGHT[0] and upright[b] - upright[1 - b] >= UP_UPRIGHT[1]
    return b if ok else None


def to_canonical(points: np.ndarray, scale_cm: float, up: str) -> np.ndarray:
    """File units and axes → canonical cm, Y up.  ``points``: ``(..., 3)``."""
    p = np.asarray(points, dtype=np.float64) * scale_cm
    if up == "z":
        p = np.stack([p[..., 0], p[..., 2], -p[..., 1]], axis=-1)
    return p


def from_canonical(points: np.ndarray, scale_cm: float, up: str) -> np.ndarray:
    """Canonical cm, Y up → file units and axes (inverse of :func:`to_canonical`)."""
    p = np.asarray(points, dtype=np.float64)
    if up == "z":
        p = np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)
    return p / scale_cm
