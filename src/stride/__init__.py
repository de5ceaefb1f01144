"""stride: global position for pose-only motion capture.

>>> import stride
>>> motion = stride.read_bvh("clip.bvh")                  # any rig, units, up axis, rate
>>> traj = stride.predict(motion, model="unet")          # Trajectory: cm, Y up, 100 Hz
>>> stride.write_bvh(stride.apply_to_motion(traj, motion), "clip_global.bvh")

One object for both: ``p = stride.Predictor(method="fusion")``; ``p.predict(motion)`` offline,
``p.stream(delay=16).push(joints)`` live, one frame at a time.
"""
__version__ = "0.1.0"

from stride.features import Clip, load_clip  # noqa: E402
from stride.io import BVHError, Motion, read_bvh, write_bvh  # noqa: E402
from stride.prediction.core import Runner, Trajectory, apply_to_motion, predict, predict_files  # noqa: E402
from stride.skeleton import CANONICAL_JOINTS, MappingError, map_rig  # noqa: E402
from stride.prediction.predictor import Predictor  # noqa: E402
from stride.prediction.streaming import StreamingPredictor  # noqa: E402

__all__ = ["BVHError", "CANONICAL_JOINTS", "Clip", "MappingError", "Motion", "Predictor", "Runner", "StreamingPredictor",
           "Trajectory", "apply_to_motion", "load_clip", "map_rig", "predict", "predict_files", "read_bvh",
           "write_bvh"]
