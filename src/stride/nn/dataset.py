"""Dataset preparation: many BVH clips → one compact cache with labels and a split.

``stride prepare SOURCE... -o CACHE`` (each SOURCE a ``.tar.xz``/``.tar.gz`` archive, a folder or a
``.bvh`` file, optionally named ``NAME=PATH``; several sources go into one cache, and sources
given the same name count as one) converts every clip once with :func:`stride.features.load_clip` and
:func:`stride.features.frame_arrays` and writes:

* ``CACHE/frames.npz`` — the per-frame arrays of all clips concatenated (``pose``,
  ``heading``, ``cm``, ``root``; see :func:`~stride.features.frame_arrays`);
* ``CACHE/manifest.json`` — one entry per clip (name, source, group, content, style, split,
  first frame in the arrays, frame count, leg length in cm, source units and up axis, the floor
  height found, :func:`floor_of`, and the frames kept when its root jumps,
  :func:`stride.features.trim_jumps`) and the clips that failed, each with the reason.

Labels come from Bandai-style file names ``dataset-N_{content}_{style}_{id}.bvh``; other
names get content ``unknown``.  The split is deterministic and by **group** (:func:`group_of`:
the take and subject, so no take is in two splits): within each source and content label, the
groups are ordered by a hash of their key and cut 80 / 10 / 10 into train / validation / test.
A Bandai clip is its own group (its file names do not say the actor), which keeps Bandai's split
exactly as it was before sources and groups existed.
"""
from __future__ import annotations

import dataclasses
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
from stride.skeleton import FEET
from stride.features import DEFAULT_FPS, frame_arrays, load_clip, trim_jumps

ARRAYS = ("pose", "heading", "cm", "root")
SPLITS = ("train", "val", "test")
SPLIT_FRACTIONS = (0.8, 0.1, 0.1)
_NAME = re.compile(r"^dataset-(\d+)_(.+?)_([a-z\-]+)_(\d+)$")
_LAFAN_TAKE = re.compile(r"^(.+?_subject\d+)(?:_.*)?$")  # {take}_{subject}[_{segment}_filtered]
_CMU_SUBJECT = re.compile(r"^(\d{2,3})_\d+$")  # CMU {subject}_{trial}

# Contents of the paper's run / walk / idle (stationary) subset, in Bandai's labels.
RWI_CONTENTS = frozenset({
    "walk", "walk-back", "walk-left", "walk-right", "walk-turn-left", "walk-turn-right", "run", "dash",
    "bow", "bye", "byebye", "respond", "call", "guide",
    "wave-both-hands", "wave-left-hand", "wave-right-hand",
    "raise-up-both-hands", "raise-up-left-hand", "raise-up-right-hand",
})
SUBSETS = ("ALL", "RWI")
RAISED_CM, RAISED_SHARE = 25.0, 0.25
"""A take whose lowest foot joint is more than RAISED_CM above its floor on more than RAISED_SHARE
of its frames stands on something (stairs, boxes, a platform): the height it is at cannot be learned
from the pose, and ``stride train`` and ``stride finetune`` leave it out of training
(:meth:`Cache.raised_share`).  Of the 3,306 clips of our training cache, 7 are: four LAFAN1 obstacle
takes (28–36 % of their frames) and three CMU climbing and stepping takes (33–45 %); the next is a
CMU dance with leaps (20 %), the rest at most 11 %, nearly all 0.  With ``obstacles1_subject5``, a
fine-tune on LAFAN1's subject 5 (400,000 windows) made the default worse on the other subjects,
1.88 → 2.42 % of the path; without it, better: 1.61 % (docs/results.md, "Fine-tuning on one rig"
and "What makes a held-out network weak")."""


def labels_from_name(name: str) -> tuple[str, str]:
    """``(content, style)`` from a Bandai-style file name; ``("unknown", "unknown")`` otherwise."""
    m = _NAME.match(Path(name).stem)
    return (m.group(2), m.group(3)) if m else ("unknown", "unknown")


def group_of(name: str) -> str:
    """The take a clip belongs to, which the split keeps whole.

    LAFAN1 ``{take}_{subject}`` and its segments ``{take}_{subject}_{segment}_filtered`` share
    ``{take}_{subject}``; CMU ``{subject}_{trial}`` clips share ``cmu-{subject}`` (the split is by
    subject); any other clip (Bandai's included) is its own group, its file stem.
    """
    stem = Path(name).stem
    if m := _LAFAN_TAKE.match(stem):
        return m.group(1)
    if m := _CMU_SUBJECT.match(stem):
        return f"cmu-{int(m.group(1)):03d}"
    return stem


def assign_splits(names: list[str], contents: list[str], groups: list[str] | None = None,
                  sources: list[str] | None = None) -> list[str]:
    """Deterministic split by group (default: one group per clip), stratified by source and content:
    within each (source, content), the groups are ordered by the sha1 of their key and cut
    80 / 10 / 10 (no validation or test group when there are fewer than 3)."""
    groups = groups or [Path(n).stem for n in names]
    sources = sources or [""] * len(names)
    out = [""] * len(names)
    for stratum in sorted(set(zip(sources, contents))):
        keys = sorted({g for g, s, c in zip(groups, sources, contents) if (s, c) == stratum},
                      key=lambda g: hashlib.sha1(g.encode()).hexdigest())
        n = len(keys)
        n_val = max(1, round(n * SPLIT_FRACTIONS[1])) if n >= 3 else 0
        n_test = max(1, round(n * SPLIT_FRACTIONS[2])) if n >= 3 else 0
        split_of = {g: "test" if k < n_test else "val" if k < n_test + n_val else "train" for k, g in enumerate(keys)}
        for i, (g, s, c) in enumerate(zip(groups, sources, contents)):
            if (s, c) == stratum:
                out[i] = split_of[g]
    # a group whose clips have different contents must still land in one split: the first clip's
    first = {}
    for i, g in enumerate(groups):
        out[i] = first.setdefault((sources[i], g), out[i])
    return out


FLOOR_PLAUSIBLE_CM = (-10.0, 15.0)
"""Where the lowest foot joint rests (5th percentile of its height over the clip) on a file whose
floor is at height 0: Bandai 2–6 cm (its toe joints sit 4 cm up), LAFAN1 and the Xsens take −1–3."""
FLOOR_REST_CM = 2.0  # where a clip whose file floor is elsewhere gets its lowest foot joint
FLOOR_SPREAD_CM = 50.0  # lowest foot's median − 5th percentile beyond this: no floor (wrong up axis)


def floor_of(clip) -> float:
    """The floor height (cm, canonical Y) of a training clip: 0, where the file puts it, when the
    feet rest there (:data:`FLOOR_PLAUSIBLE_CM`); otherwise under the feet (the CMU clips of
    more-rigs have their origin at the hips, 97 cm up).  Raises ValueError when the lowest foot
    does not rest at one height (a clip read with the wrong up axis)."""
    low = clip.joints[:, list(FEET), 1].min(axis=1)
    p5, p50 = np.percentile(low, [5, 50])
    if p50 - p5 > FLOOR_SPREAD_CM:
        raise ValueError(f"{clip.name}: the lowest foot joint does not rest at one height (5th percentile "
                         f"{p5:.0f} cm, median {p50:.0f} cm): the up axis ({clip.up}) looks wrong")
    lo, hi = FLOOR_PLAUSIBLE_CM
    return 0.0 if lo <= p5 <= hi else float(p5 - FLOOR_REST_CM)


def _convert(path: str, fps: float) -> tuple[str, dict | None, str | None]:
    try:
        full = load_clip(path, fps=fps)
        clip, kept = trim_jumps(full)
        if clip.n_frames < 2:
            raise ValueError(f"{path}: nothing left between the jumps of its root")
        clip = dataclasses.replace(clip, floor=floor_of(clip))
        return path, {"arrays": frame_arrays(clip), "leg_cm": clip.leg, "units": clip.units,
                      "up": clip.up, "floor_cm": round(clip.floor, 2),
                      "kept": None if kept == (0, full.n_frames) else list(kept)}, None
    except Exception as e:  # reported per clip, never silently dropped
        return path, None, f"{type(e).__name__}: {e}"


_ARCHIVES = (".tar.xz", ".tar.gz", ".tgz", ".tar")


def parse_source(spec: str | os.PathLike) -> tuple[str, Path]:
    """``NAME=PATH`` or ``PATH`` → ``(name, path)``; the default name is the folder's or archive's
    name (an archive without its suffix; a ``.bvh`` file: its folder's name)."""
    spec = str(spec)
    name, sep, path = spec.partition("=")
    if not sep or "/" in name or not name:
        name, path = "", spec
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file or folder")
    if not name:
        base = p.parent if p.is_file() and not p.name.endswith(_ARCHIVES) else p
        name = next((base.name[:-len(x)] for x in _ARCHIVES if base.name.endswith(x)), base.name)
    return name, p


def _motion_files(sources: list[tuple[str, Path]], tmp: Path) -> list[tuple[str, Path]]:
    """``(source name, file)`` of every motion file (:data:`stride.io.MOTION_SUFFIXES`) in the
    sources; archives give their ``.bvh`` files, unpacked under ``tmp``."""
    from stride.io import MOTION_SUFFIXES, motion_files_in

    files: list[tuple[str, Path]] = []
    for k, (name, src) in enumerate(sources):
        if src.is_dir():
            found = motion_files_in(src)
        elif src.name.endswith(_ARCHIVES):
            dest = tmp / str(k)
            with tarfile.open(src) as tar:
                members = [m for m in tar.getmembers() if m.name.endswith(".bvh") and m.isfile()]
                tar.extractall(dest, members=members, filter="data")
            found = sorted(dest.rglob("*.bvh"))
        elif src.suffix.lower() in MOTION_SUFFIXES:
            found = [src]
        else:
            raise FileNotFoundError(f"{src}: not a folder, a motion file ({', '.join(MOTION_SUFFIXES)}) "
                                    "or a .tar.xz/.tar.gz archive of .bvh files")
        files += [(name, f) for f in found]
    return files


def prepare(sources, out: str | os.PathLike, fps: float = DEFAULT_FPS, workers: int | None = None,
            progress: bool = True) -> dict:
    """Convert clips into a cache folder; returns the manifest (also written to disk).

    ``sources``: one or several paths (or ``NAME=PATH`` strings, :func:`parse_source`)."""
    sources = [parse_source(s) for s in (sources if isinstance(sources, (list, tuple)) else [sources])]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    workers = workers or os.cpu_count() or 1
    with tempfile.TemporaryDirectory(dir=out) as tmp:
        files = _motion_files(sources, Path(tmp))
        if not files:
            raise FileNotFoundError(f"no motion files found in {', '.join(str(p) for _, p in sources)}")
        source_of = {str(f): name for name, f in files}
        results = {}
        failed = []
        with ProcessPoolExecutor(workers) as ex:
            jobs = ex.map(_convert, list(source_of), [fps] * len(files), chunksize=8)
            for path, res, err in tqdm(jobs, total=len(files), desc="prepare", unit="clip", disable=not progress):
                if err:
                    failed.append({"file": Path(path).name, "source": source_of[path], "reason": err})
                else:
                    results[path] = res
    names = [Path(p).name for p in results]
    srcs = [source_of[p] for p in results]
    groups = [group_of(n) for n in names]
    contents, styles = zip(*(labels_from_name(n) for n in names)) if names else ((), ())
    splits = assign_splits(names, list(contents), groups, srcs)
    clips, chunks, start = [], {k: [] for k in ARRAYS}, 0
    for (path, res), name, src, group, content, style, split in zip(
            results.items(), names, srcs, groups, contents, styles, splits):
        n = len(res["arrays"]["pose"])
        for k in ARRAYS:
            chunks[k].append(res["arrays"][k])
        clips.append({"name": name, "source": src, "group": group, "content": content, "style": style,
                      "split": split, "start": start, "frames": n, "leg_cm": round(res["leg_cm"], 4),
                      "units": res["units"], "up": res["up"], "floor_cm": res["floor_cm"],
                      **({"kept_frames": res["kept"]} if res["kept"] else {})})
        start += n
    if not clips:
        raise RuntimeError(f"every clip failed; first reason: {failed[0]['reason'] if failed else '?'}")
    np.savez(out / "frames.npz", **{k: np.concatenate(v) for k, v in chunks.items()})
    manifest = {"fps": fps, "frames": start, "clips": clips, "failed": failed,
                "sources": {name: str(path) for name, path in sources},
                "split_rule": "by group (take and subject, stride.nn.dataset.group_of), stratified by source "
                              "and content, 80/10/10 by sha1 of the group key",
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

        out = np.zeros((len(self.arrays["pose"]), 2), dtype=bool)
        for c in self.manifest["clips"]:
            out[c["start"]:c["start"] + c["frames"]] = foot_contacts(self.joints_cm(c), self.fps)
        return out

    def joints_cm(self, clip: dict) -> np.ndarray:
        """``(frames, joints, 3)`` canonical global joints of one clip of the manifest (the pelvis
        point, then the pose's joints relative to it), cm, Y up, the clip's floor at 0."""
        sl = slice(clip["start"], clip["start"] + clip["frames"])
        root, pose = self.arrays["root"][sl], self.arrays["pose"][sl]
        return np.concatenate([root[:, None], root[:, None] + pose], axis=1) * clip["leg_cm"]

    def raised_share(self, clip: dict) -> float:
        """The share of one clip's frames whose lowest foot joint is more than :data:`RAISED_CM`
        above the clip's floor."""
        return float((self.joints_cm(clip)[:, list(FEET), 1].min(axis=1) > RAISED_CM).mean())

    @cached_property
    def clip_bounds(self) -> np.ndarray:
        """``(frames, 2)`` int64: the first and last cached frame of the clip each frame belongs to
        (what a window resampled at another speed may reach, ``stride.nn.train.warped_windows``)."""
        out = np.zeros((len(self.arrays["pose"]), 2), dtype=np.int64)
        for c in self.manifest["clips"]:
            out[c["start"]:c["start"] + c["frames"]] = (c["start"], c["start"] + c["frames"] - 1)
        return out

    @property
    def sources(self) -> list[str]:
        """The names of the cache's sources (one ``""`` for a cache made before sources existed)."""
        return sorted({c.get("source", "") for c in self.manifest["clips"]})

    def clips(self, split: str | None = None, subset: str = "ALL", holdout: tuple[str, ...] = ()) -> list[dict]:
        """Manifest entries of a split (``train``/``val``/``test`` or ``None`` = all) and subset,
        without the clips of the sources named in ``holdout``."""
        if subset not in SUBSETS:
            raise ValueError(f"subset must be one of {SUBSETS}, got {subset!r}")
        unknown = set(holdout) - set(self.sources)
        if unknown:
            raise ValueError(f"holdout: no source {sorted(unknown)} in this cache; its sources are {self.sources}")
        return [c for c in self.manifest["clips"]
                if (split is None or c["split"] == split) and (subset == "ALL" or c["content"] in RWI_CONTENTS)
                and c.get("source", "") not in holdout]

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
    p = sub.add_parser("prepare", help="convert clips (BVH, FBX, glTF; folders, archives) into a training cache")
    p.add_argument("sources", nargs="+", metavar="[NAME=]SOURCE",
                   help="motion files (.bvh, .fbx, .glb, .gltf, .vrma), folders of them, or a .tar.xz archive "
                        "of .bvh files; several go into one cache, "
                        "each a named source (default: the folder's name) that `stride train --holdout` can leave out")
    p.add_argument("-o", "--out", required=True, help="cache folder to write")
    p.add_argument("--fps", type=float, default=DEFAULT_FPS, help="resample to this rate (default 100)")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")

    def run(args) -> int:
        m = prepare(args.sources, args.out, fps=args.fps, workers=args.workers)
        counts = {s: sum(c["split"] == s for c in m["clips"]) for s in SPLITS}
        print(f"{len(m['clips'])} clips, {m['frames']} frames at {m['fps']:g} Hz -> {args.out} "
              f"(train {counts['train']}, val {counts['val']}, test {counts['test']})")
        for name in m["sources"]:
            mine = [c for c in m["clips"] if c["source"] == name]
            by = {s: sum(c["split"] == s for c in mine) for s in SPLITS}
            print(f"  {name}: {len(mine)} clips in {len({c['group'] for c in mine})} groups "
                  f"(train {by['train']}, val {by['val']}, test {by['test']})")
        for f in m["failed"]:
            print(f"  failed: {f['file']}: {f['reason']}")
        return 1 if m["failed"] else 0

    p.set_defaults(func=run)
