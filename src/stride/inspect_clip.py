"""``stride inspect FILE``: what stride sees in a clip before predicting anything."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from stride import skeleton as sk
from stride.features import load_clip
from stride.io import Motion, read_motion
from stride.io.atomic import atomic_write


def inspect_clip(path, mapping=None, units: str | None = None, up: str | None = None) -> dict:
    """Summary of a clip (a file's path, or the :class:`~stride.io.Motion` read from it): frames,
    rate, units, up axis, joint mapping, root path length.

    Returns a JSON-ready dict; lengths are given in cm and in the file's units.
    """
    motion = path if isinstance(path, Motion) else read_motion(path)
    info = {"file": str(motion.path or path), "frames": motion.n_frames, "fps": round(motion.fps, 6),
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


def write_mapping_file(motion: Motion, out, mapping=None) -> Path:
    """Write the joint mapping of ``motion`` (with the user's ``mapping``, if any) to the new TOML
    file ``out`` (:func:`stride.skeleton.mapping_file_text`); an existing file is not overwritten."""
    out = Path(out)
    if out.suffix.lower() != ".toml":
        raise ValueError(f"--write-mapping {out}: the mapping file must end in .toml")
    if out.exists():
        raise FileExistsError(f"{out} exists: stride does not overwrite it; remove it or choose another name")
    text = sk.mapping_file_text(sk.map_rig(motion, mapping), motion)
    return atomic_write(out, lambda tmp: Path(tmp).write_text(text))


def register_cli(sub) -> None:
    p = sub.add_parser("inspect", help="show frames, rate, units, up axis and joint mapping of a clip")
    p.add_argument("file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--mapping", help="joint mapping file (TOML/JSON) for unknown rigs")
    p.add_argument("--units", choices=list(sk.UNITS_CM), help="override the detected length unit")
    p.add_argument("--up", choices=["y", "z"], help="override the detected up axis")
    p.add_argument("--write-mapping", metavar="FILE.toml",
                   help="write the joint mapping as a file to edit and pass back with --mapping")

    def run(args) -> int:
        import sys

        motion = read_motion(args.file)
        info = inspect_clip(motion, args.mapping, args.units, args.up)
        if args.write_mapping:
            out = write_mapping_file(motion, args.write_mapping, args.mapping)
            print(f"stride inspect: wrote the joint mapping to {out}: fix a line there and pass it with "
                  f"--mapping {out}", file=sys.stderr)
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
