"""Evaluation inputs for issue 13's baseline table (docs/results.md, "Baselines on every source"):
everything under /tmp/b13, nothing in the repository.  Needs more-rigs unpacked in /tmp/more-rigs
and the Bandai archive in /tmp/bandai.

* xsens-segments/: the 98 s Xsens-style take cut into 10 s segments (the last shorter piece dropped);
* bandai60_manifest.json: 60 clips of the Bandai test split (stride.nn.dataset.assign_splits over every
  file name; every 310/60-th test clip in name order), marked "test";
* bandai_rest_manifest.json: the other 3,016 Bandai clips, in name order, marked "a" and "b" by turns
  (two halves to build side by side: ``fusion_replay.py build ... --split a``), for the network held
  out from Bandai on every clip that no choice of the fusion's settings saw.
"""
import json
from pathlib import Path
from stride.io import read_bvh, write_bvh
from stride.nn.dataset import assign_splits, labels_from_name


def main() -> None:
    Path("/tmp/b13/data/xsens-segments").mkdir(parents=True, exist_ok=True)

    x = read_bvh("/tmp/more-rigs/more-rigs/xsens-locomotion/locomotion.bvh")
    n = round(10.0 / x.frame_time)
    for k, s in enumerate(range(0, x.n_frames - n + 1, n)):
        write_bvh(x.crop(s, s + n), f"/tmp/b13/data/xsens-segments/locomotion_{k:02d}.bvh")
    files = sorted(Path("/tmp/bandai/dataset").rglob("*.bvh"))
    names = [f.name for f in files]
    splits = assign_splits(names, [labels_from_name(n)[0] for n in names])
    test = sorted(n for n, s in zip(names, splits) if s == "test")
    chosen = [test[round(i * len(test) / 60)] for i in range(60)]
    Path("/tmp/b13/bandai60_manifest.json").write_text(json.dumps({"clips": [{"name": n, "split": "test"} for n in chosen]}))
    rest = sorted(set(names) - set(chosen))
    Path("/tmp/b13/bandai_rest_manifest.json").write_text(
        json.dumps({"clips": [{"name": n, "split": "ab"[i % 2]} for i, n in enumerate(rest)]}))
    print(len(files), len(test), len(chosen), sorted({labels_from_name(n)[0] for n in chosen}))


if __name__ == "__main__":
    main()
