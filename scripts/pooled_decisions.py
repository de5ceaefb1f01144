"""The default's per-clip decisions pooled over a folder of one rig or one performer: an experiment
(docs/results.md, "Decisions pooled over a source or a performer"; not adopted, not in stride).

    python scripts/pooled_decisions.py RUN.pkl... [--by source|performer] [--prior CM ...]

The runs are ``scripts/fusion_replay.py build``'s.  The default decides per clip on its disagreement R
and the feet's speed over the network's, log k (:func:`stride.prediction.fusion.clip_disagreement`,
:func:`~stride.prediction.fusion.clip_speed_ratio`), from that clip's pose alone.  Here both come from
the sums of the whole group of clips instead (R = Σ off / Σ path, log k from Σ feet and Σ net), or,
with ``--prior C``, from the clip's own sums with C cm of the group's added: R' = (off + C · R_group)
/ (path + C), and log k on the feet and net sums plus 2C cm split in the group's proportion.  So a
short clip leans on the group and a long one on itself.  Groups (``--by``): the whole run, or each
performer as the file names say (LAFAN1 ``subjectN``, CMU-on-CC the subject number, Bandai its
``dataset-N``, the other rigs' ``xia`` clips, else each file or the whole run).  Printed per run, as
``fusion_replay.py run`` prints them: the default, then each pooling.
"""
from __future__ import annotations

import argparse
import pickle
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from fusion_replay import line, metric_rows, summary  # noqa: E402
from stride.prediction.fusion import disagreement_steps, foot_support, fuse, speed_ratio, speed_steps  # noqa: E402


def performer(source: str, name: str) -> str:
    """The performer (or session) of one clip of ``source``, as its file name says."""
    if source == "lafan1":
        return re.search(r"subject\d+", name).group(0)
    if source in ("cmu-iclone", "bandai60", "bandai-test"):
        return name.split("_")[0]
    if source == "other-rigs":
        return "xia" if "_xia_" in name else name
    return source


def evidence(traj) -> tuple[float, float, float, float, tuple]:
    """``(off, path, feet, net, pose_lock)`` of one clip: the sums behind its R and log k, and the lock."""
    pose_lock = foot_support(traj, learned=False)
    off, path = disagreement_steps(traj, pose_lock)
    feet, net = speed_steps(traj, pose_lock)
    return off.sum(), path.sum(), feet.sum(), net.sum(), pose_lock


def pooled(group: list[tuple], prior: float | None) -> list[tuple[float, float]]:
    """``(R, log k)`` of each clip of a group of :func:`evidence`: the group's own (``prior`` None) or
    the clip's with ``prior`` cm of the group's added."""
    off, path, feet, net = (sum(e[i] for e in group) for i in range(4))
    r_group = off / max(path, 1e-6)
    if prior is None:
        return [(r_group, speed_ratio(feet, net))] * len(group)
    share = feet / max(feet + net, 1e-6)
    return [((o + prior * r_group) / max(p + prior, 1e-6), speed_ratio(f + 2 * prior * share, n + 2 * prior * (1 - share)))
            for o, p, f, n, _ in group]


def decisions(run: dict, ev: list[tuple], by: str, prior: float | None) -> dict[int, dict]:
    """Per clip (by ``id`` of its trajectory) the ``fuse`` keywords of the pooled decisions, from the
    clips' :func:`evidence` ``ev`` (in the run's order)."""
    groups: dict[str, list[int]] = {}
    for i, r in enumerate(run["clips"]):
        groups.setdefault(performer(run["source"], r["file"]) if by == "performer" else "all", []).append(i)
    out = {}
    for idx in groups.values():
        for i, (rr, logk) in zip(idx, pooled([ev[i] for i in idx], prior)):
            out[id(run["clips"][i]["traj"])] = {"disagreement": rr, "feet_speed": logk, "pose_lock": ev[i][4]}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--by", choices=("source", "performer"), default="performer")
    ap.add_argument("--prior", nargs="+", default=["none", "300", "1000"], help="cm of the group's path ('none': the group's alone)")
    a = ap.parse_args()
    priors = [None if p == "none" else float(p) for p in a.prior]
    for p in a.runs:
        run = pickle.loads(p.read_bytes())
        print(f"default: {line(run['source'], summary(metric_rows(run, 'fused', fuse)))}", flush=True)
        ev = [evidence(r["traj"]) for r in run["clips"]]  # once for every prior
        for prior in priors:
            kw = decisions(run, ev, a.by, prior)
            s = summary(metric_rows(run, "fused", lambda traj: fuse(traj, **kw[id(traj)])))
            print(f"  by {a.by}, prior {prior or 'none'}: {line(run['source'], s)}", flush=True)


if __name__ == "__main__":
    main()
