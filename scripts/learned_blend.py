"""A learned per-frame blend of three root tracks, fitted leave one source out: an experiment
(docs/results.md, "A learned per-frame blend"; not adopted, not in stride).

    python scripts/learned_blend.py RUN.pkl... [--hidden H] [--chunk C] [--train S,S,...] [--worst] [--in-sample]

The runs are ``scripts/fusion_replay.py build``'s.  Per frame the horizontal CM step is
Σ_i w_i · step_i over the default fusion (F), the network alone (N) and lowest-joint locking (LJ), with
w = softmax(0, g(x)): g linear (``--hidden 0``) or a tanh layer of H units, of 20 features of the
pose and the three tracks only (never the reference):
- over ±0.5 s and ±1.5 s: the log path ratios LJ/N and F/N, the distances between the windowed
  displacements of N and LJ, F and LJ, F and N (over the windowed paths), LJ's straightness and N's
  speed (leg lengths/s);
- the heading rate (±0.25 s), the larger and the smaller learned contact probability (±0.1 s), the
  network's spread over its speed (log, ±0.5 s), and the clip's R and log k (the default's own).
g starts at F alone (w ≈ 0.9, 0.05, 0.05).  It is fitted (Adam, 400 full-batch steps, L2 1e-3 on the
weights) to the reference of the ``--train`` sources, each source weighted alike and each clip by
1 / max(path, 1 m): the loss is the clip's end error plus ``--chunk`` times the sum of its 1-s errors
(``--worst``: the largest over the sources of each source's loss over the default's, a minimax fit
that may not trade one source for another).
Each training source is scored with the blend fitted on the others (leave one source out); every
other run with the blend fitted on all of them.  Printed per run, the default's figures and the
blend's, as ``fusion_replay.py run`` prints them; with ``--in-sample``, each training source also
with the blend fitted on all of them, itself included (what the blend can do on a source it knows).
Needs torch (``pip install -e '.[train]'``).
"""
from __future__ import annotations

import argparse
import pickle
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import loso_table as L  # noqa: E402
from fusion_replay import com_track, figures_text, metric_rows, summary  # noqa: E402
from stride.prediction.core import predict_method  # noqa: E402
from stride.prediction.fusion import fuse, window_sums  # noqa: E402

TRAIN = ("bandai60", "lafan1", "cmu-iclone", "xsens")
PRIOR_CM = 5.0  # added to the windowed paths before their ratios
CHUNK_FRAMES = 100


def xz_steps(xz: np.ndarray) -> np.ndarray:
    """``(F, 2)`` per-frame steps of an ``(F, 2)`` track (row 0: zero)."""
    return np.diff(xz, axis=0, prepend=xz[:1])


def candidates(run: dict) -> list[dict]:
    """Per clip of a stored run, in its order: its path (cm), F's CM ``(F, 3)``, the three tracks' steps
    ``(F, 3, 2)`` (F, N, LJ), the reference's steps ``(F, 2)`` and the features."""
    out = []
    for r in run["clips"]:
        traj = r["traj"]
        clip = traj.clip
        fused = fuse(traj)
        lj = predict_method(clip, "lowest-joint", step=1)
        steps = np.stack([xz_steps(t.com[:, [0, 2]].astype(float)) for t in (fused, traj, lj)], 1)
        out.append({"path_cm": r["path_cm"], "F": fused.com, "steps": steps, "ref_steps": xz_steps(clip.com[:, [0, 2]]),
                    "x": features(steps, traj, fused.fusion)})
    return out


def track_features(steps: np.ndarray, half: int, fps: float, leg: float) -> list[np.ndarray]:
    """The seven features of the three tracks' ``(F, 3, 2)`` steps over ±``half`` frames."""
    w = [window_sums(steps[:, i], half) for i in range(3)]
    p = [window_sums(np.linalg.norm(steps[:, i], axis=1), half) for i in range(3)]
    den = p[1] + p[2] + PRIOR_CM
    dist = [np.linalg.norm(w[a] - w[b], axis=1) / den for a, b in ((1, 2), (0, 2), (0, 1))]
    return [np.log((p[2] + PRIOR_CM) / (p[1] + PRIOR_CM)), np.log((p[0] + PRIOR_CM) / (p[1] + PRIOR_CM)),
            *dist, np.linalg.norm(w[2], axis=1) / (p[2] + PRIOR_CM), p[1] / (2 * half + 1) * fps / leg]


def features(steps: np.ndarray, traj, decisions: dict) -> np.ndarray:
    """``(F, 20)`` pose-only features of one clip (see the module's docstring)."""
    clip = traj.clip
    fps = clip.fps
    x = track_features(steps, round(0.5 * fps), fps, clip.leg) + track_features(steps, round(1.5 * fps), fps, clip.leg)
    turn, touch, spread_half = round(0.25 * fps), round(0.1 * fps), round(0.5 * fps)
    heading = np.unwrap(clip.heading)
    x.append(window_sums(np.abs(np.diff(heading, prepend=heading[:1])) * fps, turn) / (2 * turn + 1))
    prob = traj.contact_prob if traj.contact_prob is not None else np.full((clip.n_frames, 2), 0.5)
    x += [window_sums(prob.max(1), touch) / (2 * touch + 1), window_sums(prob.min(1), touch) / (2 * touch + 1)]
    spread = window_sums(np.linalg.norm(traj.uncertainty[:, :2], axis=1), spread_half)
    x.append(np.log((spread + 0.1) / (window_sums(np.linalg.norm(steps[:, 1], axis=1), spread_half) + 0.1)))
    x += [np.full(clip.n_frames, decisions[k] or 0.0) for k in ("disagreement", "feet_speed")]
    return np.stack(x, 1).astype(np.float32)


def fit(sources: list[list[dict]], hidden: int, chunk: float, worst: bool = False, seed: int = 0):
    """The blend fitted to ``sources`` (each a list of :func:`candidates`): ``(g, mean, std)``.  With
    ``worst``, the loss is the largest over the sources of each source's loss over F's own (the worst
    source's loss relative to the default's) instead of their mean."""
    import torch

    torch.manual_seed(seed)
    clips = [(c, 1.0 / (len(s) * len(sources)), k) for k, s in enumerate(sources) for c in s]
    x = torch.tensor(np.concatenate([c["x"] for c, _, _ in clips]))
    mean, std = x.mean(0), x.std(0) + 1e-6
    x = (x - mean) / std
    steps = torch.tensor(np.concatenate([c["steps"] for c, _, _ in clips]), dtype=torch.float32)
    ref = torch.tensor(np.concatenate([c["ref_steps"] for c, _, _ in clips]), dtype=torch.float32)
    clip_of = torch.tensor(np.concatenate([np.full(len(c["x"]), i) for i, (c, _, _) in enumerate(clips)]))
    chunk_of = torch.tensor(np.concatenate(_chunk_ids([len(c["x"]) for c, _, _ in clips])))
    chunk_clip = torch.zeros(int(chunk_of.max()) + 1, dtype=torch.long).scatter_(0, chunk_of, clip_of)
    weight = torch.tensor([w / max(c["path_cm"], L.LONG_CM) for c, w, _ in clips])
    source_of = torch.tensor([k for _, _, k in clips])

    def clip_losses(err):
        end = _norms(torch.zeros(len(clips), 2).index_add_(0, clip_of, err))
        chunks = _norms(torch.zeros(len(chunk_clip), 2).index_add_(0, chunk_of, err))
        return 100 * weight * (end + chunk * torch.zeros(len(clips)).index_add_(0, chunk_clip, chunks))

    def per_source(losses):
        return torch.zeros(len(sources)).index_add_(0, source_of, losses)

    default = per_source(clip_losses(steps[:, 0] - ref))
    g = start_model(x.shape[1], hidden)
    opt = torch.optim.Adam(g.parameters(), lr=0.03)
    for _ in range(400):
        losses = clip_losses((blend_weights(g, x)[:, :, None] * steps).sum(1) - ref)
        fit_loss = (per_source(losses) / default).max() if worst else losses.sum()
        l2 = sum((p ** 2).sum() for n, p in g.named_parameters() if n.endswith("weight"))
        opt.zero_grad()
        (fit_loss + 1e-3 * l2).backward()
        opt.step()
    return g, mean, std


def _chunk_ids(lengths: list[int]) -> list[np.ndarray]:
    ids, start = [], 0
    for n in lengths:
        ids.append(start + np.arange(n) // CHUNK_FRAMES)
        start += -(-n // CHUNK_FRAMES)
    return ids


def _norms(v):
    return ((v ** 2).sum(1) + 1.0).sqrt()


def start_model(dim: int, hidden: int):
    """g before fitting: linear (``hidden`` 0) or one tanh layer, its output layer giving F alone, nearly."""
    import torch

    last = torch.nn.Linear(hidden or dim, 2)
    torch.nn.init.zeros_(last.weight)
    torch.nn.init.constant_(last.bias, -3.0)  # F alone, nearly
    return last if hidden == 0 else torch.nn.Sequential(torch.nn.Linear(dim, hidden), torch.nn.Tanh(), last)


def blend_weights(g, x):
    """``(F, 3)`` weights of F, N and LJ per frame: softmax(0, g(x)) of the standardised features ``x``."""
    import torch

    z = g(x)
    return torch.softmax(torch.cat([torch.zeros_like(z[:, :1]), z], 1), 1)


def blended(c: dict, model) -> np.ndarray:
    """``(F, 3)`` CM of one clip under the fitted blend: F's height, the blended horizontal steps."""
    import torch

    g, mean, std = model
    with torch.no_grad():
        w = blend_weights(g, (torch.tensor(c["x"]) - mean) / std).numpy().astype(float)
    com = np.array(c["F"], dtype=float)
    com[:, [0, 2]] = com[0, [0, 2]] + np.cumsum((w[:, :, None] * c["steps"]).sum(1), axis=0)
    return com


def figures(run: dict, coms: list[np.ndarray]) -> str:
    """``fusion_replay.py``'s figures of the run's clips with CM tracks ``coms``, one per clip."""
    by_clip = {id(r["traj"]): com for r, com in zip(run["clips"], coms)}
    return figures_text(summary(metric_rows(run, "fused", lambda traj: com_track(traj.clip, by_clip[id(traj)]))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path)
    ap.add_argument("--hidden", type=int, default=0, help="units of the tanh layer (0: linear)")
    ap.add_argument("--chunk", type=float, default=0.5, help="weight of the 1-s errors in the loss")
    ap.add_argument("--train", default=",".join(TRAIN), help="sources fitted on, each scored held out")
    ap.add_argument("--worst", action="store_true", help="fit the worst source's loss over the default's, not the mean")
    ap.add_argument("--in-sample", action="store_true", help="also score each training source with the blend fitted on all")
    a = ap.parse_args()
    train = a.train.split(",")
    runs, stored = {}, {}
    for p in a.runs:
        run = pickle.loads(p.read_bytes())
        runs[run["source"]], stored[run["source"]] = candidates(run), run
    fitted = [s for s in train if s in runs]
    everything = fit([runs[s] for s in fitted], a.hidden, a.chunk, a.worst)
    for source, clips in runs.items():
        model = fit([runs[s] for s in fitted if s != source], a.hidden, a.chunk, a.worst) if source in fitted else everything
        how = "held out" if source in fitted else "fitted on all"
        run = stored[source]
        print(f"{source}: default {figures(run, [c['F'] for c in clips])}\n"
              f"  blend ({how}) {figures(run, [blended(c, model) for c in clips])}", flush=True)
        if a.in_sample and source in fitted:
            print(f"  blend (in sample) {figures(run, [blended(c, everything) for c in clips])}", flush=True)


if __name__ == "__main__":
    main()
