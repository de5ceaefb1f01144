"""``stride inspect FILE``: what stride sees in a clip before predicting anything."""
from __future__ import annotations

import json

import numpy as np

from stride import skeleton as sk
from stride.features import load_clip
from stride.io import read_motion


def inspect_clip(path, mapping=None, units: str | None = None, up: str | None = None) -> dict:
    """Summary of a clip: frames, rate, units, up axis, joint mapping, root path length.

    Returns a JSON-ready dict; lengths are given in cm and in the file's units.
    """
    motion = read_motion(path)
    info = {"file": str(path), "frames": motion.n_frames, "fps": round(motion.fps, 6),
            "duration_s": round(max(motion.n_frames - 1, 0) / motion.fps, 4),
            "joints": motion.n_joints, "channels": int(motion.channel_values.shape[1])}
    clip = load_clip(motion, fps=None, mapping=mapping, units=units, up=up)
    pelvis = clip.joints[:, sk.PELVIS]
    path_cm = float(np.linalg.norm(np.diff(pelvis[:, [0, 2]], axis=0), axis=1).sum())
    feet = clip.joints[:, list(sk.FEET), 1]
    info.update({
        "units": clip.units, "cm_per_unit": clip.scale_cm, "up_axis": clip.up,
        "up_axis_from": "given (--up)" if clip.up_from == "given" else clip.up_from,
        "rig": clip.mapping.rig,
        "leg_length_cm": round(clip.leg, 2),
        "root_path_length_cm": round(path_cm, 2),
        "root_path_length_file_units": round(path_cm / clip.scale_cm, 4),
        "lowest_foot_height_cm": round(float(np.percentile(feet.min(axis=1), 5)), 2),
        "mapping": clip.mapping.describe(motion),
        # which rule picked each joint (name scheme, parent of the elbow, End Site, topology, user file)
        "mapping_rules": {k: clip.mapping.rules.get(k) or "derived (spine curve / hip midpoint)"
                          for k in sk.CANONICAL_JOINTS},
        "warnings": sk.mapping_warnings(clip.joints),
    })
    jumps = np.flatnonzero(clip.jumps)  # a bind pose keyed at frame 0, a T-pose, a cut between takes
    info["pose_jumps"] = jumps.tolist()
    if len(jumps):
        shown = ", ".join(map(str, jumps[:10])) + (", ..." if len(jumps) > 10 else "")
        info["warnings"].append(f"the pose jumps into frame {shown} (a third of the joints move faster than any body: "
                                "a bind pose, a T-pose or a cut between takes); stride takes no root step there and "
                                "starts its foot locks again after it")
    if hasattr(motion, "fbx_settings"):  # FBX: what the file states and whether stride used it
        from stride.io.fbx import settings_report

        info["fbx"], warning = settings_report(motion, clip, units)
        info["warnings"] += [warning] if warning else []
    if hasattr(motion, "gltf_info"):  # glTF: which animation and skin were read, at what rate
        info["gltf"] = motion.gltf_info
    return info


def register_cli(sub) -> None:
    p = sub.add_parser("inspect", help="show frames, rate, units, up axis and joint mapping of a clip")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--mapping", help="joint mapping file (TOML/JSON) for unknown rigs")
    p.add_argument("--units", choices=list(sk.UNITS_CM), help="override the detected length unit")
    p.add_argument("--up", choices=["y", "z"], help="override the detected up axis")

    def run(args) -> int:
        info = inspect_clip(args.file, args.mapping, args.units, args.up)
        if args.json:
            print(json.dumps(info, indent=1))
            return 0
        for k, v in info.items():
            if k not in ("mapping", "mapping_rules", "warnings"):
                print(f"{k:28s} {v}")
        print("mapping (canonical <- rig)  [rule]:")
        for k, v in info["mapping"].items():
            print(f"  {k:15s} {v}  [{info['mapping_rules'][k]}]")
        for w in info["warnings"]:
            print(f"WARNING: {w}")
        return 0

    p.set_defaults(func=run)
