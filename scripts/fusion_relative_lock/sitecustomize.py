"""Issue 13 experiment, not the default: with this folder on PYTHONPATH and STRIDE_FUSION_LOCK=relative,
every Python process (evaluation workers too) runs the fusion with the rig-relative lock
(stride.footlock.lock_relative) in place of the v1 state machine (stride.fusion._lock)."""
import os
if os.environ.get("STRIDE_FUSION_LOCK") == "relative":
    import stride.fusion as _f
    from stride.footlock import lock_relative as _rel

    def _lock_relative(joints_rel, fps, rest_heights=None, *args, contacts=None):
        return _rel(joints_rel, fps, contacts=contacts)

    _f._lock = _lock_relative
