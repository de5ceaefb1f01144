"""stride live: a VMC (OSC over UDP) relay that adds the global position to a pose-only stream,
and a replayer that sends a clip as such a stream.

Modules: :mod:`~stride.live.vmc` (the protocol: addresses, building messages, parsing and
validating packets), :mod:`~stride.live.humanoid` (Unity ↔ canonical axes, the humanoid bone set,
forward kinematics to the canonical joints), :mod:`~stride.live.relay` (:class:`RelayCore`, the
socket-free relay, and :class:`VMCRelay`, the relay on UDP), :mod:`~stride.live.replay`
(:class:`VMCReplayer`) and :mod:`~stride.live.commands` (``stride relay`` / ``stride replay``).
"""
from stride.live.humanoid import (BODY_BONES, CANONICAL_BONE, HUMANOID_BONES, HUMANOID_PARENTS, MIN_LEG_CM,
                                  REQUIRED_BONES, SPINE_SLOTS, TOE_DOWN, TOE_FORWARD, IncompleteFrame,
                                  canonical_to_unity, canonical_to_unity_quat, forward_kinematics, nearest_present,
                                  quat_matrices, unity_to_canonical, unity_to_canonical_quat, vmc_to_canonical)
from stride.live.relay import DEFAULT_IDLE_FLUSH, DEFAULT_MAX_GAP, RESTART_AFTER_S, SNAP, RelayCore, VMCRelay
from stride.live.replay import VMCReplayer
from stride.live.vmc import (BONE_ADDRESS, DEFAULT_FORWARD, DEFAULT_LISTEN, MAX_BUNDLE_DEPTH, MAX_POSITION_M,
                             MAX_TIME_S, OK_ADDRESS, ROOT_ADDRESS, TIME_ADDRESS, VMC_PORT, DroppedPacket,
                             MalformedPacket, VMCFrame, build_message, is_loopback, parse_address, parse_packet,
                             with_root_position)

__all__ = [
    # the protocol (vmc)
    "VMC_PORT", "DEFAULT_LISTEN", "DEFAULT_FORWARD", "ROOT_ADDRESS", "BONE_ADDRESS", "TIME_ADDRESS", "OK_ADDRESS",
    "MAX_POSITION_M", "MAX_TIME_S", "MAX_BUNDLE_DEPTH", "parse_address", "is_loopback", "build_message",
    "MalformedPacket", "DroppedPacket", "VMCFrame", "parse_packet", "with_root_position",
    # the humanoid
    "HUMANOID_PARENTS", "HUMANOID_BONES", "BODY_BONES", "SPINE_SLOTS", "REQUIRED_BONES", "CANONICAL_BONE",
    "MIN_LEG_CM", "TOE_FORWARD", "TOE_DOWN", "IncompleteFrame", "nearest_present", "unity_to_canonical",
    "canonical_to_unity", "unity_to_canonical_quat", "canonical_to_unity_quat", "quat_matrices",
    "vmc_to_canonical", "forward_kinematics",
    # the relay and the replayer
    "DEFAULT_MAX_GAP", "DEFAULT_IDLE_FLUSH", "RESTART_AFTER_S", "SNAP", "RelayCore", "VMCRelay", "VMCReplayer",
]
