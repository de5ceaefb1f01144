"""After README command 1: its three outputs exist, the BVH parses, and no torch was installed."""
import importlib.util
import sys
from pathlib import Path

import stride

out = Path("out")
paths = [out / f"bandai_walk.{ext}" for ext in ("bvh", "csv", "png")]
missing = [str(p) for p in paths if not p.is_file() or p.stat().st_size == 0]
if missing:
    sys.exit(f"ci: README command 1 did not write {missing}")
written = stride.read_bvh(paths[0])
source = stride.read_bvh("src/stride/data/bandai_walk.bvh")
if written.n_frames != source.n_frames or written.joint_names != source.joint_names:
    sys.exit(f"ci: {paths[0]} does not match its input ({written.n_frames} vs {source.n_frames} frames)")
if importlib.util.find_spec("torch") is not None:
    sys.exit("ci: the core install (README command 1) installed torch")
print(f"ci: command 1 wrote {', '.join(map(str, paths))}; the BVH parses ({written.n_frames} frames); no torch")
