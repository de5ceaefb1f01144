"""Dataset preparation: many BVH clips → one compact cache with labels and a split.

``stride prepare SOURCE -o CACHE`` (SOURCE: a ``.tar.xz``/``.tar.gz`` archive, a folder, or
files) converts every clip once with :func:`stride.features.load_clip` and
:func:`stride.features.frame_arrays` and writes:

* ``CACHE/frames.npz`` — the per-frame arrays of all clips concatenated (``pose``,
  ``heading``, ``cm``, ``root``; see :func:`~stride.features.frame_arrays`);
* ``CACHE/manifest.json`` — one entry per clip (name, content, style, split, first frame in
  the arrays, frame count, leg length in cm, source units) and the clips that failed, each
  with the reason.

Labels come from Bandai-style file names ``dataset-N_{content}_{style}_{id}.bvh``; other
names get content ``unknown``.  The split is deterministic and by clip: within each content
label, clips are ordered by a hash of their name and cut 80 / 10 / 10 into
train / validation / test.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import tarfile
import tempfile
from functools import cached_property
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from stride.io.atomic import atomic_write
from stride.features import DEFAULT_FPS, frame_arrays, load_clip

ARRAYS = ("pose", "heading", "cm", "root")
SPLITS = ("train", "val", "test")
SPLIT_FRACTIONS = (0.8, 0.1, 0.1)
_NAME = re.compile(r"^dataset-(\d+)_(.+?)_([a-z\-]+)_(\d+)$")

# Contents of the paper's run / walk / idle (stationary) subset, in Bandai's labels.
RWI_CONTENTS = frozenset({
    "walk", "walk-back", "walk-left", "walk-right", "walk-turn-left", "walk-turn-right", "run", "dash",
    "bow", "bye", "byebye", "respond", "call", "guide",
    "wave-both-hands", "wave-left-hand", "wave-right-hand",
    "raise-up-both-hands", "raise-up-left-hand", "raise-up-right-hand",
})
SUBSETS = ("ALL", "RWI")


def labels_from_name(name: str) -> tuple[str, str]:
    """``(content, style)`` from a Bandai-style file name; ``("unknown", "unknown")`` otherwise."""
    m = _NAME.match(Path(name).stem)
    return (m.group(2), m.group(3)) if m else ("unknown", "unknown")


def assign_splits(names: list[str], contents: list[str]) -> list[str]:
    """Deterministic split by clip, stratified by content (80/10/10 by name hash)."""
    out = [""] * len(names)
    for content in sorted(set(contents)):
        idx = [i for i, c in enumerate(contents) if c == content]
        idx.sort(key=lambda i: hashlib.sha1(Path(names[i]).stem.encode()).hexdigest())
        n = len(idx)
        n_val = max(1, round(n * SPLIT_FRACTIONS[1])) if n >= 3 else 0
        n_test = max(1, round(n * SPLIT_FRACTIONS[2])) if n >= 3 else 0
        for k, i in enumerate(idx):
            out[i] = "test" if k < n_test else "val" if k < n_test + n_val else "train"
    return out


def _convert(path: str, fps: float) -> tuple[str, dict | None, str | None]:
    try:
        clip = load_clip(path, fps=fps)
        return path, {"arrays": frame_arrays(clip), "leg_cm": clip.leg, "units": clip.units,
                      "up": clip.up, "source_fps": None}, None
    except Exception as e:  # reported per clip, never silently dropped
        return path, None, f"{type(e).__name__}: {e}"


def _bvh_files(sources: list[Path], tmp: Path) -> list[Path]:
    files: list[Path] = []
    for src in sources:
        if src.is_dir():
            files += sorted(src.rglob("*.bvh"))
        elif src.name.endswith((".tar.xz", ".tar.gz", ".tgz", ".tar")):
            with tarfile.open(src) as tar:
                members = [m for m in tar.getmembers() if m.name.endswith(".bvh") and m.isfile()]
                tar.extractall(tmp, members=members, filter="data")
            files += sorted(tmp.rglob("*.bvh"))
        elif src.suffix.lower() == ".bvh":
            files.append(src)
        else:
            raise FileNotFoundError(f"{src}: not a folder, a .bvh file or a .tar.xz/.tar.gz archive")
    return files


def prepare(sources, out: str | os.PathLike, fps: float = DEFAULT_FPS, workers: int | None = None,
            progress: bool = True) -> dict:
    """Convert clips into a cache folder; returns the manifest (also written to disk)."""
    sources = [Path(s) for s in (sources if isinstance(sources, (list, tuple)) else [sources])]
    for s in sources:
        if not s.exists():
            raise FileNotFoundError(f"{s}: no such file or folder")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    workers = workers or os.cpu_count() or 1
    with tempfile.TemporaryDirectory(dir=out) as tmp:
        files = _bvh_files(sources, Path(tmp))
        if not files:
            raise FileNotFoundError(f"no .bvh files found in {', '.join(map(str, sources))}")
        results = {}
        failed = []
        with ProcessPoolExecutor(workers) as ex:
            jobs = ex.map(_convert, [str(f) for f in files], [fps] * len(files), chunksize=8)
            for path, res, err in tqdm(jobs, total=len(files), desc="prepare", unit="clip", disable=not progress):
                if err:
                    failed.append({"file": Path(path).name, "reason": err})
                else:
                    results[path] = res
    names = [Path(p).name for p in results]
    contents, styles = zip(*(labels_from_name(n) for n in names)) if names else ((), ())
    splits = assign_splits(names, list(contents))
    clips, chunks, start = [], {k: [] for k in ARRAYS}, 0
    for (path, res), name, content, style, split in zip(results.items(), names, contents, styles, splits):
        n = len(res["arrays"]["pose"])
        for k in ARRAYS:
            chunks[k].append(res["arrays"][k])
        clips.append({"name": name, "content": content, "style": style, "split": split, "start": start,
                      "frames": n, "leg_cm": round(res["leg_cm"], 4), "units": res["units"], "up": res["up"]})
        start += n
    if not clips:
        raise RuntimeError(f"every clip failed; first reason: {failed[0]['reason'] if failed else '?'}")
    np.savez(out / "frames.npz", **{k: np.concatenate(v) for k, v in chunks.items()})
    manifest = {"fps": fps, "frames": start, "clips": clips, "failed": failed,
                "split_rule": "by clip, stratified by content, 80/10/10 by sha1 of the file stem",
                "features_signature": features_signature(fps)}
    atomic_write(out / "manifest.json", lambda tmp: tmp.write_text(json.dumps(manifest, indent=1)))
    return manifest


def features_signature(fps: float = DEFAULT_FPS) -> str:
    """A hash of the per-frame arrays this version of stride computes for the bundled walk.

    ``stride prepare`` stores it in the manifest and :meth:`Cache.load` compares: a cache made
    by other feature code (another canonical skeleton, CM model or normalisation) would train a
    network on inputs that inference never produces."""
    from stride.io import sample_path

    arrays = frame_arrays(load_clip(sample_path("bandai_walk"), fps=fps))
    h = hashlib.sha1()
    for k in ARRAYS:
        h.update(np.round(arrays[k].astype(np.float64), 4).tobytes())
    return h.hexdigest()[:16]


class StaleCacheError(ValueError):
    """The cache was prepared by feature code other than this stride's."""


@dataclass
class Cache:
    """A prepared cache loaded in memory (arrays are read once; windows are views/gathers)."""

    arrays: dict[str, np.ndarray]
    manifest: dict

    @classmethod
    def load(cls, path: str | os.PathLike, check: bool = True) -> "Cache":
        """Load a cache; ``check`` refuses one whose features signature is not this code's
        (:func:`features_signature`, :class:`StaleCacheError`)."""
        path = Path(path)
        if not (path / "manifest.json").exists():
            raise FileNotFoundError(f"{path}: not a stride cache (no manifest.json); make one with "
                                    "`stride prepare SOURCE -o CACHE`")
        manifest = json.loads((path / "manifest.json").read_text())
        expected = features_signature(float(manifest["fps"])) if check else None
        if check and manifest.get("features_signature") != expected:
            raise StaleCacheError(
                f"{path}: this cache was prepared by another version of stride's feature code "
                f"(signature {manifest.get('features_signature', 'none')}, this version computes "
                f"{expected}); a network trained on it would see inputs that "
                "inference never produces. Prepare it again: `stride prepare SOURCE -o CACHE`")
        with np.load(path / "frames.npz") as z:
            arrays = {k: z[k] for k in ARRAYS}
        return cls(arrays, manifest)

    @property
    def fps(self) -> float:
        return float(self.manifest["fps"])

    @cached_property
    def contacts(self) -> np.ndarray:
        """``(frames, 2)`` bool reference foot contacts (left, right) of every cached frame.

        Computed on first use from each clip's global joints (pelvis point + pose, times the
        clip's leg length, cm) with :func:`stride.feet.contacts.foot_contacts`: the labels the
        learned contact head is trained on and the metrics' "reference planted" frames.
        """
        from stride.feet.contacts import foot_contacts

        pose, root = self.arrays["pose"], self.arrays["root"]
        out = np.zeros((len(pose), 2), dtype=bool)
        for c in self.manifest["clips"]:
            sl = slice(c["start"], c["start"] + c["frames"])
            joints = np.concatenate([root[sl, None], root[sl, None] + pose[sl]], axis=1) * c["leg_cm"]
            out[sl] = foot_contacts(joints, self.fps)
        return out

    def clips(self, split: str | None = None, subset: str = "ALL") -> list[dict]:
        """Manifest entries of a split (``train``/``val``/``test`` or ``None`` = all) and subset."""
        if subset not in SUBSETS:
            raise ValueError(f"subset must be one of {SUBSETS}, got {subset!r}")
        return [c for c in self.manifest["clips"]
                if (split is None or c["split"] == split) and (subset == "ALL" or c["content"] in RWI_CONTENTS)]

    def window_starts(self, clips: list[dict], window: int, step: int = 1) -> np.ndarray:
        """All valid window starts (global frame indices) of the given clips, each window inside
        one clip; the first frame of a clip is skipped so every frame has a previous frame."""
        parts = [c["start"] + 1 + np.arange(0, c["frames"] - window, step) for c in clips if c["frames"] > window]
        return np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)


def split_clips(manifest: dict | str | os.PathLike, split: str) -> list[dict]:
    """The manifest entries (a manifest dict or its ``manifest.json`` path) of one split
    (``train``, ``val`` or ``test``)."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    if not isinstance(manifest, dict):
        manifest = json.loads(Path(manifest).read_text())
    return [c for c in manifest["clips"] if c["split"] == split]


def register_cli(sub) -> None:
    p = sub.add_parser("prepare", help="convert BVH clips (archive, folder, files) into a training cache")
    p.add_argument("sources", nargs="+", help=".tar.xz archive, folder of .bvh files, or .bvh files")
    p.add_argument("-o", "--out", required=True, help="cache folder to write")
    p.add_argument("--fps", type=float, default=DEFAULT_FPS, help="resample to this rate (default 100)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")

    def run(args) -> int:
        m = prepare(args.sources, args.out, fps=args.fps, workers=args.workers)
        counts = {s: sum(c["split"] == s for c in m["clips"]) for s in SPLITS}
        print(f"{len(m['clips'])} clips, {m['frames']} frames at {m['fps']:g} Hz -> {args.out} "
              f"(train {counts['train']}, val {counts['val']}, test {counts['test']})")
        for f in m["failed"]:
            print(f"  failed: {f['file']}: {f['reason']}")
        return 1 if m["failed"] else 0

    p.set_defaults(func=run)
