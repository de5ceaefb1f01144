"""What `--clean-feet` does to stride's output on every source (docs/results.md, "Planting the feet by
default"): the feet's sliding, the end drift, new pops in the feet, which channels change, and its cost.

    python scripts/clean_feet_eval.py NAME=INPUTS... [--model M] [--json OUT]

For each clip, at the file's own rate, the default method (step 1) written into the file
(:func:`stride.prediction.core.apply_to_motion`) without and with
:func:`stride.feet.cleanup.clean_feet`:

* the support slip: the foot lock on the input's pose alone (:func:`stride.feet.footlock.lock_relative`,
  as ``scripts/reference_slip.py``) picks the supporting joint of every frame, the same frames and
  joints for every output, and the slip is how far that joint moves horizontally in the output's
  world, summed over the supported frames, in % of the input's horizontal CM path (and under the
  file's own root);
* planted sliding of the foot joints (:func:`stride.evaluation.metrics.planted_sliding`, cm per
  1/100 s where a joint is within 3 cm of its lowest height; the figure of "Feet on suits"): a
  height band that a swing foot passing 3 cm above its lowest point also falls in;
* the end drift of the CM (% of the file root's path) of both outputs;
* the foot joints' jerk, |d³x/dt³| of the global ankles and toes (m/s³), pooled over the source's
  frames: its mean and 99th percentile, which an IK pop would raise; the same for the knees, which
  the IK bends;
* the joints whose channels clean-up changed (only the hips, knees and ankles may);
* the seconds clean-up took against the prediction.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from stride import skeleton as sk
from stride.evaluation import metrics as M
from stride.feet.cleanup import clean_feet
from stride.features import DEFAULT_FPS, load_clip
from stride.feet.footlock import lock_relative
from stride.io import read_motion
from stride.nn.files import DEFAULT_MODEL
from stride.prediction.core import apply_to_motion, expand_inputs, predict_method, shared_runner
from suit_feet import score

FEET = list(sk.FEET)
KNEES = [sk.JOINT_INDEX["left_knee"], sk.JOINT_INDEX["right_knee"]]
LEGS = ("left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle")


def jerk(joints: np.ndarray, idx: list[int], fps: float) -> np.ndarray:
    """``(n,)`` m/s³: |third difference| of each of the global canonical joints ``idx`` of ``joints``
    ``(F, 20, 3)`` cm at ``fps`` (a file's own rate: ``load_clip(motion, fps=None)``) per frame."""
    x = joints[:, idx] / 100.0
    return np.linalg.norm(np.diff(x, n=3, axis=0), axis=-1).ravel() * fps ** 3


def support_of(clip) -> np.ndarray:
    """``(F,)`` the supporting canonical joint of each frame of a clip (at its rate), -1 in flight, from its
    pose alone."""
    return lock_relative(clip.joints - clip.joints[:, :1], clip.fps, leg=clip.leg)[0]


def joint_slip(joints: np.ndarray, support: np.ndarray, path_cm: float) -> float:
    """% of ``path_cm``: horizontal travel of the supporting joint of each frame (``support``, -1 in
    flight) in the world of ``joints`` ``(F, 20, 3)`` cm, summed over the frames it supports in."""
    t = np.flatnonzero(support[1:] >= 0) + 1
    j = support[t]
    step = joints[t, j][:, [0, 2]] - joints[t - 1, j][:, [0, 2]]
    return float(100.0 * np.linalg.norm(step, axis=1).sum() / max(path_cm, 1e-6))


def support_slip(motion, support: np.ndarray, path_cm: float) -> float:
    """% of ``path_cm`` (the input's CM path): :func:`joint_slip` of ``motion`` at 100 Hz, the supporting
    joints (``support``) those of :func:`support_of` of the input."""
    return joint_slip(load_clip(motion, fps=DEFAULT_FPS).joints, support, path_cm)


def changed_joints(a, b) -> set[str]:
    """Names of the joints whose channel values differ between motions ``a`` and ``b``."""
    names, start = set(), 0
    for name, ch in zip(a.joint_names, a.channels):
        if not np.array_equal(a.channel_values[:, start:start + len(ch)], b.channel_values[:, start:start + len(ch)]):
            names.add(name)
        start += len(ch)
    return names


def evaluate(path: Path, model: str) -> tuple[dict, dict]:
    """One clip's row, and its foot and knee jerk (``{"feet" | "knees": (without, with clean-up)}``)."""
    motion = read_motion(path)
    clip = load_clip(motion, fps=DEFAULT_FPS)
    t0 = time.perf_counter()
    traj = predict_method(clip, "fusion", shared_runner(model), step=1)
    out = apply_to_motion(traj, motion)
    t1 = time.perf_counter()
    cleaned = clean_feet(out)
    t2 = time.perf_counter()
    legs = {motion.joint_names[clip.mapping.joints[j]] for j in LEGS}
    extra = sorted(changed_joints(out, cleaned) - legs)
    native = [load_clip(m, fps=None) for m in (out, cleaned)]  # each output once, for the feet and the knees
    jerks = {part: tuple(jerk(c.joints, idx, c.fps) for c in native)
             for part, idx in (("feet", FEET), ("knees", KNEES))}
    finite = bool(np.isfinite(cleaned.channel_values).all())
    support, path_cm = support_of(clip), float(M.path_length(clip.com)[-1])
    slip = {k: support_slip(m, support, path_cm) for k, m in (("file_root", motion), ("stride", out), ("clean", cleaned))}
    row = {"file": path.name, "slip_pct": slip, "path_cm": path_cm,
           "file_root": score(motion, clip.com), "stride": score(out, clip.com),
           "stride --clean-feet": score(cleaned, clip.com), "other_joints_changed": extra, "finite": finite,
           "predict_s": t1 - t0, "clean_s": t2 - t1}
    return row, jerks


def source_summary(name: str, rows: list[dict], jerks: list[dict]) -> dict:
    """The means over a source's clips and its pooled jerk figures (feet; knees as ``knee_jerk_*``)."""
    pooled = {part: [np.concatenate([j[part][k] for j in jerks]) for k in (0, 1)] for part in ("feet", "knees")}
    (raw, clean), (knee, knee_clean) = pooled["feet"], pooled["knees"]
    long = [r for r in rows if r["path_cm"] >= 100.0]
    # planted sliding is NaN where no frame lies within 3 cm of the lowest (a bind pose keyed far below)
    mean = lambda key, field: float(np.nanmean([r[key][field] for r in rows]))  # noqa: E731
    drift = lambda key: float(np.mean([r[key]["end_drift_pct"] for r in long])) if long else float("nan")  # noqa: E731
    slip = lambda key: float(np.median([r["slip_pct"][key] for r in long])) if long else float("nan")  # noqa: E731
    return {"source": name, "clips": len(rows), "clips_long": len(long),
            "slip_file_root": slip("file_root"), "slip": slip("stride"), "slip_clean": slip("clean"),
            "sliding_file_root": mean("file_root", "planted_sliding"), "sliding": mean("stride", "planted_sliding"),
            "sliding_clean": mean("stride --clean-feet", "planted_sliding"),
            "drift_pct": drift("stride"), "drift_pct_clean": drift("stride --clean-feet"),
            "jerk_mean": float(raw.mean()), "jerk_mean_clean": float(clean.mean()),
            "jerk_p99": float(np.percentile(raw, 99)), "jerk_p99_clean": float(np.percentile(clean, 99)),
            "knee_jerk_mean": float(knee.mean()), "knee_jerk_mean_clean": float(knee_clean.mean()),
            "knee_jerk_p99": float(np.percentile(knee, 99)), "knee_jerk_p99_clean": float(np.percentile(knee_clean, 99)),
            "other_joints_changed": sorted({n for r in rows for n in r["other_joints_changed"]}),
            "not_finite": [r["file"] for r in rows if not r["finite"]],
            "predict_s": float(sum(r["predict_s"] for r in rows)), "clean_s": float(sum(r["clean_s"] for r in rows))}


def summary_line(s: dict) -> str:
    """One source's summary (:func:`source_summary`) in one line: root only -> feet planted."""
    def pair(key, nd):
        return f"{s[key]:.{nd}f} -> {s[key + '_clean']:.{nd}f}"
    return (f"{s['source']} ({s['clips']} clips, {s['clips_long']} >= 1 m): support slip (median, % of path) file root "
            f"{s['slip_file_root']:.2f}, stride {pair('slip', 2)}; planted sliding file root "
            f"{s['sliding_file_root']:.3f}, stride {pair('sliding', 3)}; drift {pair('drift_pct', 2)} %; foot jerk mean "
            f"{pair('jerk_mean', 1)}, p99 {pair('jerk_p99', 1)} m/s3; knee jerk mean {pair('knee_jerk_mean', 1)}, "
            f"p99 {pair('knee_jerk_p99', 1)}; other joints changed {s['other_joints_changed'] or 'none'}; not finite "
            f"{s['not_finite'] or 'none'}; predict {s['predict_s']:.1f} s, clean-up {s['clean_s']:.1f} s")


def clip_record(row: dict) -> dict:
    """The figures of one clip's row kept in the JSON file: its path, slips, planted sliding and drifts."""
    outputs = ("file_root", "stride", "stride --clean-feet")
    return {"file": row["file"], "path_cm": row["path_cm"], "slip_pct": row["slip_pct"],
            "planted_sliding": {k: row[k]["planted_sliding"] for k in outputs},
            "end_drift_pct": {k: row[k]["end_drift_pct"] for k in outputs}}


def rounded(x, digits: int = 4):
    """``x`` (nested dicts and lists) with every float rounded to ``digits`` decimals, for the JSON file."""
    if isinstance(x, float):
        return round(x, digits)
    if isinstance(x, dict):
        return {k: rounded(v, digits) for k, v in x.items()}
    if isinstance(x, list):
        return [rounded(v, digits) for v in x]
    return x


def source_groups(ap: argparse.ArgumentParser, items: list[str]) -> dict[str, list[str]]:
    """``NAME=FILE_OR_FOLDER`` arguments as ``{name: [inputs]}`` (a name may repeat); a malformed one
    is the parser's error."""
    groups: dict[str, list[str]] = {}
    for item in items:
        name, sep, inputs = item.partition("=")
        if not sep:
            ap.error(f"{item!r}: expected NAME=FILE_OR_FOLDER")
        groups.setdefault(name, []).append(inputs)
    return groups


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sources", nargs="+", help="NAME=FILE_OR_FOLDER (a name may repeat)")
    ap.add_argument("--model", default=DEFAULT_MODEL)
    ap.add_argument("--json")
    args = ap.parse_args(argv)
    groups = source_groups(ap, args.sources)
    summaries, rows_all = [], {}
    for name, inputs in groups.items():
        rows, jerks = [], []
        for f in expand_inputs(inputs):
            row, jerk_of = evaluate(f, args.model)
            rows.append(row)
            jerks.append(jerk_of)
        summaries.append(source_summary(name, rows, jerks))
        rows_all[name] = rows
        print(summary_line(summaries[-1]), flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rounded({"sources": summaries, "clips": {
            name: [clip_record(r) for r in rows] for name, rows in rows_all.items()}})))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
