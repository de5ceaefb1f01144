"""The canonical skeleton and how any rig maps onto it (:mod:`stride.skeleton.mapping`), the
body model and centre of mass (:mod:`stride.skeleton.body`), and synthetic rig variations for
training and tests (:mod:`stride.skeleton.rigs`)."""
from stride.skeleton.mapping import *  # noqa: F401,F403  (CANONICAL_JOINTS, joint indices, map_rig, ...)
