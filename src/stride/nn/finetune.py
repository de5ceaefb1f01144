"""``stride finetune``: the default's network fitted to one rig or suit, checked on takes it did not see.

    stride finetune takes/ -o my_rig.onnx [--check held_out/] [--base unet-sources] [--windows 800000]

A studio that captures its rig or suit beside an optical root (or has optical takes on the same
skeleton) can teach the network that rig.  The takes are prepared into a training cache (beside the
output, ``my_rig.cache/``), the base network is trained on from its own weights and normalisation
(:data:`RECIPE`: the learning rate of the shipped networks' second stage, their augmentation with
synthetic rigs, a fixed number of training windows, so the result does not depend on the machine's
speed), the last weights are exported to ONNX, and the default method (``fusion``) with the base
network and with the fine-tuned one is scored on the check takes, which training never sees (the
checkpoint with the best validation loss is not taken: that would choose on the check takes).

The check takes are ``--check``'s, or else a fifth of the takes, whole takes (and CMU-style subjects)
at a time (:func:`stride.nn.dataset.group_of`).  A fine-tune can make a network worse: on CMU clips
retargeted onto one rig, it was (docs/results.md, "Fine-tuning on one rig"), so the verdict says
whether to use the result; ``stride predict --model my_rig.onnx`` uses it.  A report of the check
(``my_rig.json``) is written beside the model.  An interrupted fine-tune resumes from
``my_rig.run/last.pt`` when run again; remove ``my_rig.run/`` to start it afresh.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import sys
from pathlib import Path

from stride.nn.files import DEFAULT_MODEL

RECIPE = {"lr": 3e-4, "rig": 1.0, "windows_per_epoch": 50_000, "val_windows": 5_000}
"""The training options of a fine-tune (beside the base network's architecture): the shipped networks'
second-stage learning rate, annealed over the second half (:data:`ANNEAL_SHARE`), and their
synthetic-rig augmentation."""
ANNEAL_SHARE = 0.5  # of the epochs at the end, over which the learning rate is annealed to 5 %
WINDOWS = 800_000  # training windows of a fine-tune (about 14 minutes on one core of a 2-core laptop)
CHECK_SHARE = 0.2  # of the take groups, held out for the check when no --check is given
LONG_CM = 100.0  # clips travelling this far are scored in % of their path, shorter ones in cm


def check_split(files: list[Path]) -> tuple[list[Path], list[Path]]:
    """``(train, check)``: a fifth of the take groups (:func:`~stride.nn.dataset.group_of`; at least
    one) held out, chosen by the sha1 of the group's name (deterministic, unrelated to the order).
    Raises ValueError when the files make fewer than two groups."""
    from stride.nn.dataset import group_of

    groups = sorted({group_of(f.name) for f in files}, key=lambda g: hashlib.sha1(g.encode()).hexdigest())
    if len(groups) < 2:
        raise ValueError(f"the takes ({', '.join(f.name for f in files[:3])}{', ...' if len(files) > 3 else ''}) "
                         "are one take: give takes to check the fine-tune on with --check")
    held = set(groups[:max(1, round(CHECK_SHARE * len(groups)))])
    return [f for f in files if group_of(f.name) not in held], [f for f in files if group_of(f.name) in held]


def prepare_cache(train: list[Path], check: list[Path], cache: Path, workers: int | None = None) -> dict:
    """A cache of the takes whose split is ``train`` for ``train`` and ``val`` for ``check``
    (the validation loss is the check takes'); returns its manifest.  Raises ValueError when a file
    name is given twice or every training take fails to read."""
    from stride.io.atomic import atomic_write
    from stride.nn.dataset import RAISED_CM, RAISED_SHARE, Cache, prepare

    names = [f.name for f in (*train, *check)]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(f"{twice[0]} is given twice (the cache names clips by file name): rename one")
    manifest = prepare([str(f) for f in (*train, *check)], cache, workers=workers, progress=False)
    checked = {f.name for f in check}
    loaded = Cache.load(cache)
    raised = {c["name"]: loaded.raised_share(c) for c in manifest["clips"]}
    manifest["left_out"] = []
    for clip in manifest["clips"]:
        clip["split"] = "val" if clip["name"] in checked else "train"
        if clip["split"] == "train" and raised[clip["name"]] > RAISED_SHARE:
            clip["split"] = "test"  # not trained on
            manifest["left_out"].append({"file": clip["name"], "reason": (
                f"its feet are more than {RAISED_CM:g} cm above the floor on {100 * raised[clip['name']]:.0f} % of "
                "its frames: it stands on something, and the height it is at cannot be learned from the pose")})
    if not any(c["split"] == "train" for c in manifest["clips"]):
        reasons = [f"{f['file']}: {f['reason']}" for f in (*manifest["failed"], *manifest["left_out"])]
        raise ValueError(f"no training take is left: {'; '.join(reasons[:2])}")
    manifest["split_rule"] = "stride finetune: the check takes are val, every other take train"
    atomic_write(cache / "manifest.json", lambda tmp: tmp.write_text(json.dumps(manifest, indent=1)))
    return manifest


def train_config(base: str, windows: int, manifest: dict, seed: int = 0, progress: bool = True):
    """The :class:`~stride.nn.config.TrainConfig` of a fine-tune of ``base`` on a cache (its
    ``manifest``): the base's architecture (:func:`~stride.nn.config.init_options`), :data:`RECIPE`
    and ``windows`` training windows in all, an epoch being at most every training window once.
    Raises ValueError when no training take is longer than a window."""
    from stride.nn.config import TrainConfig, init_options
    from stride.nn.dataset import split_clips
    from stride.nn.model import load_checkpoint

    ckpt = load_checkpoint(base)
    options = init_options(ckpt["arch"], ckpt["config"])
    window = options["window"]
    available = sum(max(c["frames"] - window, 0) for c in split_clips(manifest, "train"))
    if available == 0:
        raise ValueError(f"no training take is longer than the network's window ({window} frames at "
                         f"{ckpt['config'].get('fps', 100):g} Hz); give longer takes")
    per_epoch = min(RECIPE["windows_per_epoch"], available)
    epochs = max(1, math.ceil(windows / per_epoch))
    return TrainConfig(**options, **{**RECIPE, "windows_per_epoch": per_epoch}, epochs=epochs,
                       anneal_epochs=max(1, round(ANNEAL_SHARE * epochs)), init=str(base), seed=seed, progress=progress)


def score(check: list[Path], base: str, tuned: Path, workers: int | None = None) -> list[dict]:
    """Per check clip: its name, path (cm), and the end drift (cm and % of path) of the default method
    with the base and with the fine-tuned network, and of lowest-joint locking."""
    from stride.evaluation.report import evaluate_files

    models = {"base": ("fusion", str(base)), "fine-tuned": ("fusion", str(tuned))}
    labels = ("base", "fine-tuned", "lowest-joint")
    rows = []
    for r in evaluate_files([str(f) for f in check], labels, models, workers=workers, progress=False):
        errors = [r["error"]] if "error" in r else [f"{m}: {r['methods'][m]['error']}" for m in labels
                                                    if "error" in r["methods"][m]]
        if errors:
            rows.append({"file": Path(r["file"]).name, "error": "; ".join(errors)})
            continue
        rows.append({"file": r["file"], "path_cm": float(r["path_cm"]),
                     **{m: {k: _number(r["methods"][m][k]) for k in ("end_drift_cm", "end_drift_pct")} for m in labels}})
    return rows


def _number(v) -> float | None:
    """A float for the JSON report; None for NaN (the % of a clip that does not travel)."""
    return float(v) if math.isfinite(v) else None


def verdict(rows: list[dict]) -> dict:
    """The check's summary: per method the mean end drift (% of path) of the clips ≥ 1 m and (cm)
    of the shorter ones, the clips the fine-tune ends nearer on, and whether to use it (its mean
    lower on the long clips, or on the short ones when there are none)."""
    good = [r for r in rows if "error" not in r]
    long, short = [r for r in good if r["path_cm"] >= LONG_CM], [r for r in good if r["path_cm"] < LONG_CM]

    def mean(group, method, key):
        return float(sum(r[method][key] for r in group) / len(group)) if group else None

    out = {"clips": len(good), "failed": [r["file"] for r in rows if "error" in r], "long": len(long),
           "short": len(short), "nearer": sum(bool(r["fine-tuned"]["end_drift_cm"] < r["base"]["end_drift_cm"])
                                               for r in good)}
    for m in ("base", "fine-tuned", "lowest-joint"):
        out[m] = {"long_pct": mean(long, m, "end_drift_pct"), "short_cm": mean(short, m, "end_drift_cm")}
    key = "long_pct" if long else "short_cm"
    out["use"] = bool(good) and out["fine-tuned"][key] < out["base"][key]
    return out


def takes(inputs: list[str], check: list[str] | None) -> tuple[list[Path], list[Path]]:
    """``(training takes, check takes)`` of the command's files and folders: ``check``'s, or a fifth
    of the inputs' takes (:func:`check_split`).  Raises ValueError for a take given as both."""
    from stride.prediction.core import expand_inputs

    files = expand_inputs(list(inputs))
    if not check:
        return check_split(files)
    held = expand_inputs(list(check))
    both = {f.resolve() for f in files} & {f.resolve() for f in held}
    if both:
        raise ValueError(f"{sorted(both)[0]} is a training take and a check take: a check must be unseen")
    return files, held


def finetune(inputs: list[str], out: str | os.PathLike, check: list[str] | None = None, base: str = DEFAULT_MODEL,
             windows: int = WINDOWS, seed: int = 0, workers: int | None = None, progress: bool = True) -> dict:
    """Fine-tune ``base`` on the takes ``inputs`` (files or folders of BVH/FBX/glTF with a real root),
    export it to ``out`` (.onnx) and score it against ``base`` on the check takes (:func:`takes`).
    Returns :func:`verdict`'s summary with the per-clip ``rows``, the ``model``, ``base_model``,
    ``train`` and ``check`` files and the takes ``left_out`` or ``unread``; also written to ``out``
    with the suffix ``.json``.  Refuses (ValueError) an output that exists or is not ``.onnx``."""
    from stride.nn.export import export_onnx
    from stride.nn.train import train

    out = Path(out)
    if out.suffix != ".onnx":
        raise ValueError(f"{out}: the fine-tuned model is written as ONNX; give a name ending in .onnx")
    if out.exists():
        raise ValueError(f"{out} exists; give another name (stride finetune never overwrites a model)")
    files, held = takes(inputs, check)
    cache, run = out.with_suffix(".cache"), out.with_suffix(".run")
    say = (lambda text: print(f"stride finetune: {text}", file=sys.stderr)) if progress else (lambda text: None)
    say(f"{len(files)} takes to train on, {len(held)} to check on; reading them into {cache}")
    manifest = prepare_cache(files, held, cache, workers)
    say(f"training {base} on for {windows:,} windows in {run}")
    last = Path(train(cache, run, train_config(base, windows, manifest, seed, progress))).with_name("last.pt")
    export_onnx(last, out)
    say(f"checking on {_count(len(held), 'take')} it did not train on: the default with {base} and with {out}")
    rows = score(held, base, out, workers)
    left_out = {d["file"] for d in (*manifest["left_out"], *manifest["failed"])}
    summary = {**verdict(rows), "model": str(out), "base_model": str(base), "windows": windows,
               "train": [f.name for f in files if f.name not in left_out], "check": [f.name for f in held],
               "left_out": manifest["left_out"], "unread": manifest["failed"], "rows": rows}
    out.with_suffix(".json").write_text(json.dumps(summary, indent=1))
    return summary


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def report(summary: dict) -> str:
    """The check as lines of text: the table per method and the verdict."""
    labels = {"base": f"default, {summary['base_model']}", "fine-tuned": "default, fine-tuned",
              "lowest-joint": "lowest-joint locking"}
    width = max(len(v) for v in labels.values())
    failed = f"; failed: {', '.join(summary['failed'])}" if summary["failed"] else ""
    lines = [f"not trained on: {d['file']}: {d['reason']}" for d in (*summary["unread"], *summary["left_out"])]
    lines += [f"checked on {_count(summary['clips'], 'clip')} it did not train on ({summary['long']} travelling ≥ 1 m, "
             f"{summary['short']} shorter){failed}",
             f"  {'method':<{width}}  {'end drift, clips ≥ 1 m':>22}  {'clips < 1 m':>11}"]
    for m, label in labels.items():
        pct, cm = summary[m]["long_pct"], summary[m]["short_cm"]
        lines.append(f"  {label:<{width}}  {'–' if pct is None else f'{pct:.2f} % of path':>22}  "
                     f"{'–' if cm is None else f'{cm:.1f} cm':>11}")
    lines.append(f"  the fine-tuned network ends nearer on {summary['nearer']} of {_count(summary['clips'], 'clip')}")
    if summary["use"]:
        lines.append(f"use it: stride predict TAKES --model {summary['model']}")
    else:
        lines.append(f"not better on the check takes: keep the base model ({summary['base_model']}); more or "
                     "more varied takes of the rig may help (docs/rigs.md)")
    return "\n".join(lines)
