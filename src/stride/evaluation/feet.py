"""Flight phases and foot clean-up on a split of real clips, against the reference.

For every clip of the split (manifest ``"split"``) found in the data folders:

* **Flight** (clips whose content is in ``--flight-contents``, default run and dash): the
  prediction's CM height error (mean |y_pred - y_ref|, cm) on the reference-airborne frames
  (neither REFERENCE foot in contact, :func:`stride.feet.contacts.foot_contacts` at 100 Hz),
  without flight handling; with the defaults of :func:`stride.feet.cleanup.apply_flight`
  (flights by the height test on the predicted feet, arc through the take-off and landing
  heights, no horizontal change); with the take-off horizontal velocity as well; with the
  least-squares arc (``fit="lsq"``); with flights from the height + speed contact labels of
  the prediction (``detect="contacts"``); and with flights from the REFERENCE feet's height
  test (an oracle: how much better flight detection could do); also the per-frame
  horizontal displacement error on those frames (cm per 1/100 s), the height error over
  all frames and the cumulative error after 5 m (cm), so that a gain in the air is not
  paid for elsewhere.
* **Clean-up** (clips whose content is in ``--clean-contents``, default all): the
  prediction written into the file (:func:`stride.prediction.core.apply_to_motion`, at the
  file's own rate), then :func:`stride.feet.cleanup.clean_feet` (default ``rest_heights="clip"``,
  and ``"pose"``: feet put at the pose-only resting heights above the floor).  Foot sliding
  (:func:`stride.evaluation.metrics.foot_sliding`: cm per 1/100 s of the ankles and toes on the frames
  where the REFERENCE joint is planted), penetration below the floor (mean depth, cm, of
  the ankle/toe joints below their reference resting height - the 2nd percentile of the
  reference joint's height, as in :mod:`stride.feet.contacts` - over all frames, and the share of
  joint-frames more than 1 cm below), and the cumulative error after 5 m of the CM (100 Hz)
  before and after clean-up.  Also "sliding in reference contacts": the same foot speed
  over the joint-frames where the reference joint is in contact by the height + speed test
  of :func:`stride.feet.contacts.detect_contacts` (< 4 cm above rest, < 50 cm/s), a stricter
  "planted" than foot_sliding's (reference joint slower than 1 cm per 1/100 s = 100 cm/s,
  which admits landing and lift-off frames where the reference foot itself moves).

``--model`` is a learned model (shipped name or checkpoint) or ``foot-locking`` (the
baseline, a stand-in to exercise the script: its numbers are NOT the accuracy claim for
the u-net).  ``stride evaluate --cleanup`` adds these tables to its report; standalone::

    .venv/bin/python benchmarks/eval_flight.py --model unet \\
        --data /tmp/bandai/dataset/Bandai-Namco-Research-Motiondataset-1/data \\
               /tmp/bandai/dataset/Bandai-Namco-Research-Motiondataset-2/data \\
        --manifest cache/bandai/manifest.json --out /tmp/eval_flight_unet.json
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from stride.evaluation import metrics as M
from stride import skeleton as sk
from stride.feet.cleanup import apply_flight, clean_feet, support_from_heights, trajectory_contacts
from stride.feet.contacts import foot_rest_heights, detect_contacts, foot_contacts
from stride.nn.dataset import split_clips
from stride.features import DEFAULT_FPS, load_clip
from stride.io import read_bvh
from stride.prediction.core import Trajectory, apply_to_motion

FEET = list(sk.FEET)
CLEAN_VARIANTS = ("reference", "raw", "clean", "clean, pose rest heights")
FLIGHT_VARIANTS = ("raw", "flight", "flight+horizontal", "flight, least-squares arc",
                   "flight, height+speed labels", "flight, reference support")


def prediction(clip, model: str, step: int) -> Trajectory:
    """The network's (or foot locking's) trajectory of a canonical clip at 100 Hz."""
    from stride.prediction.core import predict_method, shared_runner

    if model == "foot-locking":
        return predict_method(clip, "foot-locking")
    return predict_method(clip, "unet", shared_runner(model), step=step)


def contact_sliding(feet, contact, fps) -> float:
    """Mean horizontal speed, cm per 1/100 s, of feet (F, 4, 3) over the (frame step, joint)
    pairs in ``contact`` (F - 1, 4) (the reference joint in contact at both ends)."""
    v = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1) * fps / 100.0
    return float(v[contact].mean()) if contact.any() else float("nan")


def penetration(feet, rest) -> tuple[float, float]:
    """(mean depth cm, share of joint-frames > 1 cm) of feet (F, 4, 3) below rest (4,) cm."""
    depth = np.maximum(0.0, rest[None] - feet[..., 1])
    return float(depth.mean()), float((depth > 1.0).mean())


def _flight_rows(clip, traj) -> dict:
    """The flight-phase rows of one clip: airborne frames (reference, prediction, both) and, per
    flight variant of :func:`~stride.feet.cleanup.apply_flight`, its height and horizontal errors in
    the air and its cumulative error at 5 m."""
    ref_com = clip.com
    air = ~foot_contacts(clip.joints, clip.fps).any(axis=1)
    pred_air = ~trajectory_contacts(traj).any(axis=1)  # height test on the prediction
    out = {"airborne_frames": int(air.sum()), "pred_airborne_frames": int(pred_air.sum()),
           "airborne_overlap": int((air & pred_air).sum())}
    variants = {"raw": traj, "flight": apply_flight(traj),
                "flight+horizontal": apply_flight(traj, horizontal=True),
                "flight, least-squares arc": apply_flight(traj, fit="lsq"),
                "flight, height+speed labels": apply_flight(traj, detect="contacts"),
                "flight, reference support": apply_flight(traj, contacts=support_from_heights(clip.joints))}
    d_ref = np.diff(ref_com[:, [0, 2]], axis=0)
    for name, tr in variants.items():
        cm = M.align_start(tr.com, ref_com)
        err = np.abs(cm[:, 1] - ref_com[:, 1])
        dd = np.linalg.norm(np.diff(cm[:, [0, 2]], axis=0) - d_ref, axis=1)
        out[f"{name}/height_err_air_sum"] = float(err[air].sum())
        out[f"{name}/height_err_all"] = float(err.mean())
        out[f"{name}/horiz_err_air_sum"] = float(dd[air[1:]].sum())
        out[f"{name}/cum_err_5m"] = M.cumulative_error_vs_distance(cm, ref_com, (5,))[5]
    return out


def _cleanup_rows(motion, clip, traj) -> dict:
    """The foot clean-up rows of one clip: sliding, contact sliding, penetration and cumulative error
    at 5 m of the raw prediction, of :func:`~stride.feet.cleanup.clean_feet` (with the clip's and the
    pose's rest heights) and of the reference itself."""
    out = {}
    ref_com = clip.com
    pred_motion = apply_to_motion(traj, motion)
    cleaned = clean_feet(pred_motion)
    cleaned_pose = clean_feet(pred_motion, rest_heights="pose")
    fps = motion.fps
    ref_j = load_clip(motion, fps=None).joints
    rest = foot_rest_heights(ref_j[:, FEET, 1], np.array([0, 1, 0, 1]))
    ref_contact = detect_contacts(ref_j[:, FEET], fps)  # per joint, height + speed (F, 4)
    ref_contact = ref_contact[1:] & ref_contact[:-1]
    for name, m in (("raw", pred_motion), ("clean", cleaned), ("clean, pose rest heights", cleaned_pose)):
        j = load_clip(m, fps=None).joints
        out[f"{name}/foot_sliding"] = M.foot_sliding(j[:, FEET], ref_j[:, FEET], fps)
        out[f"{name}/contact_sliding"] = contact_sliding(j[:, FEET], ref_contact, fps)
        out[f"{name}/penetration_cm"], out[f"{name}/penetration_gt1cm"] = penetration(j[:, FEET], rest)
        cm100 = load_clip(m, fps=DEFAULT_FPS).com
        n = min(len(cm100), len(ref_com))
        out[f"{name}/cum_err_5m"] = M.cumulative_error_vs_distance(cm100[:n], ref_com[:n], (5,))[5]
    out["reference/foot_sliding"] = M.foot_sliding(ref_j[:, FEET], ref_j[:, FEET], fps)
    out["reference/contact_sliding"] = contact_sliding(ref_j[:, FEET], ref_contact, fps)
    out["reference/penetration_cm"], out["reference/penetration_gt1cm"] = penetration(ref_j[:, FEET], rest)
    return out


def evaluate(job) -> dict:
    """One clip's rows (``job``: path, model, window step, whether to measure flights and the
    clean-up), or its ``error``; ``seconds`` it took."""
    path, model, step, do_flight, do_clean = job
    t = time.time()
    try:
        motion = read_bvh(path)
        clip = load_clip(motion, fps=DEFAULT_FPS)
        traj = prediction(clip, model, step)
    except Exception as e:  # one bad clip must not stop the others
        return {"file": Path(path).name, "error": f"{type(e).__name__}: {e}"}
    out = {"file": Path(path).name}
    if do_flight:
        out.update(_flight_rows(clip, traj))
    if do_clean:
        out.update(_cleanup_rows(motion, clip, traj))
    out["seconds"] = time.time() - t
    return out


def _mean(rows, key):
    x = np.array([r[key] for r in rows if key in r and np.isfinite(r[key])], float)
    return float(x.mean()) if x.size else float("nan")


def summarise(rows) -> dict:
    s: dict = {}
    fl = [r for r in rows if "airborne_frames" in r]
    if fl:
        n_air = sum(r["airborne_frames"] for r in fl)
        s["flight"] = {"clips": len(fl), "airborne_frames": n_air,
                       "pred_airborne_frames": sum(r["pred_airborne_frames"] for r in fl),
                       "airborne_overlap": sum(r["airborne_overlap"] for r in fl)}
        for v in FLIGHT_VARIANTS:
            s["flight"][v] = {
                "height_err_air_cm": sum(r[f"{v}/height_err_air_sum"] for r in fl) / max(n_air, 1),
                "horiz_err_air_cm_per_frame": sum(r[f"{v}/horiz_err_air_sum"] for r in fl) / max(n_air, 1),
                "height_err_all_cm": _mean(fl, f"{v}/height_err_all"),
                "cum_err_5m_cm": _mean(fl, f"{v}/cum_err_5m")}
    cl = [r for r in rows if "raw/foot_sliding" in r]
    if cl:
        s["clean"] = {"clips": len(cl)}
        for v in CLEAN_VARIANTS:
            s["clean"][v] = {k: _mean(cl, f"{v}/{k}") for k in
                             ("foot_sliding", "contact_sliding", "penetration_cm", "penetration_gt1cm",
                              "cum_err_5m")}
    return s


def report(s: dict, title: str) -> str:
    lines = [f"## {title}", ""]
    if "flight" in s:
        f = s["flight"]
        lines += [f"Flight: {f['clips']} clips, {f['airborne_frames']} reference-airborne frames at 100 Hz "
                  f"(airborne by the height test on the prediction: {f['pred_airborne_frames']}, of which "
                  f"{f['airborne_overlap']} reference-airborne).", "",
                  "| variant | height err airborne cm | horiz. err airborne cm/frame | height err all cm | "
                  "cum. err 5 m cm |", "|---|---|---|---|---|"]
        for v in FLIGHT_VARIANTS:
            x = f[v]
            lines.append(f"| {v} | {x['height_err_air_cm']:.2f} | {x['horiz_err_air_cm_per_frame']:.3f} | "
                         f"{x['height_err_all_cm']:.2f} | {x['cum_err_5m_cm']:.1f} |")
        lines.append("")
    if "clean" in s:
        c = s["clean"]
        lines += [f"Clean-up: {c['clips']} clips (per-clip means).", "",
                  "| motion | foot sliding cm/(1/100 s) | sliding in reference contacts | penetration cm | "
                  "joint-frames > 1 cm below | cum. err 5 m cm |", "|---|---|---|---|---|---|"]
        for v in CLEAN_VARIANTS:
            x = c[v]
            cum = "–" if v == "reference" else f"{x['cum_err_5m']:.1f}"
            lines.append(f"| {v} | {x['foot_sliding']:.3f} | {x['contact_sliding']:.3f} | "
                         f"{x['penetration_cm']:.3f} | {100 * x['penetration_gt1cm']:.1f} % | {cum} |")
        lines.append("")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--model", default="unet", help="shipped model, checkpoint, or foot-locking (stand-in)")
    p.add_argument("--data", nargs="+", required=True, help="folders with the BVH clips")
    p.add_argument("--manifest", required=True, help="cache manifest.json with the split")
    p.add_argument("--split", default="test")
    p.add_argument("--flight-contents", default="run,dash")
    p.add_argument("--clean-contents", default="all", help="comma-separated contents, or all")
    p.add_argument("--step", type=int, default=1, help="window step of the learned model")
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--limit", type=int, default=None, help="at most this many clips (quick checks)")
    p.add_argument("--out", help="write per-clip rows and the summary as JSON")
    a = p.parse_args(argv)

    clips = split_clips(a.manifest, a.split)
    flight_set = set(a.flight_contents.split(",")) if a.flight_contents else set()
    clean_all = a.clean_contents == "all"
    clean_set = set(a.clean_contents.split(","))
    files = {}
    for d in a.data:
        for f in Path(d).glob("*.bvh"):
            files.setdefault(f.name, f)
    jobs = []
    for c in clips:
        do_f, do_c = c["content"] in flight_set, clean_all or c["content"] in clean_set
        if (do_f or do_c) and c["name"] in files:
            jobs.append((str(files[c["name"]]), a.model, a.step, do_f, do_c))
    missing = sum(c["name"] not in files for c in clips)
    jobs = jobs[:a.limit] if a.limit else jobs
    print(f"{len(jobs)} clips ({missing} of the split not found in --data)", file=sys.stderr)
    t0 = time.time()
    if a.workers > 1:
        with ProcessPoolExecutor(a.workers) as ex:
            rows = list(ex.map(evaluate, jobs))
    else:
        rows = [evaluate(j) for j in jobs]
    bad = [r for r in rows if "error" in r]
    good = [r for r in rows if "error" not in r]
    s = summarise(good)
    s.update({"model": a.model, "split": a.split, "failed": bad, "seconds": time.time() - t0})
    print(report(s, f"{a.model} on the {a.split} split"))
    for r in bad:
        print(f"FAILED {r['file']}: {r['error']}", file=sys.stderr)
    if a.out:
        Path(a.out).write_text(json.dumps({"summary": s, "clips": rows}, indent=1, default=float))
    return 1 if bad and not good else 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    raise SystemExit(main())
