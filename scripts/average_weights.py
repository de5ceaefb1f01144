"""Average the weights of runs that started from the same checkpoint (a "soup"), and validate it.

    python scripts/average_weights.py runs/s23/src4/last.pt runs/s23/src4-seed5/last.pt \
        -o runs/s24/src4-soup/last.pt --cache cache/all

writes a checkpoint whose every float tensor (weights, biases, the input and output
normalisation; the CNN's BatchNorm running statistics) is the mean of the inputs' and whose other
entries (config, history, integer buffers) are the first input's. With ``--cache`` it then prints
the validation loss of each input and of the average on the first input's own validation windows
(its seed, holdout and window count: windows of no held-out source). A run stopped by its time
limit saves ``last.pt`` inside an epoch, so its loss here differs a little from its last recorded
epoch's. Averaging only makes sense for fine-tunes of one start: their weights lie
in one basin, so the mean of two seeds is a network too. ``stride export`` or
``scripts/ship_model.py`` then turns the average into a model.
"""
import argparse
import sys
from pathlib import Path
from types import SimpleNamespace

import torch

from stride.nn.config import TrainConfig
from stride.nn.model import Network, save_checkpoint
from stride.nn.train import evaluate, load_data, setup_process


def load(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=False)


def average(ckpts: list[dict], names: list[str]) -> dict:
    """The first of the checkpoints ``ckpts`` (read from ``names``), each float tensor of its
    ``state_dict`` the mean over them all."""
    first = ckpts[0]
    for c, p in zip(ckpts[1:], names[1:]):
        if c["arch"] != first["arch"] or c["state_dict"].keys() != first["state_dict"].keys():
            raise ValueError(f"{p}: another architecture than {names[0]}; only runs of one network can be averaged")
        if c["config"]["train"].get("init") != first["config"]["train"].get("init"):  # copies of one file?
            print(f"warning: {p} started from {c['config']['train'].get('init')}, {names[0]} from "
                  f"{first['config']['train'].get('init')}: average only fine-tunes of one start", file=sys.stderr)
    state = {}
    for key, value in first["state_dict"].items():
        if value.is_floating_point():
            state[key] = torch.stack([c["state_dict"][key] for c in ckpts]).mean(0)
        else:
            state[key] = value.clone()
    return {**first, "state_dict": state}


def validation_losses(ckpts: list[dict], like: dict, cache: Path) -> list[dict]:
    """``stride.nn.train.evaluate``'s losses of each of ``ckpts`` on the validation windows of run ``like``."""
    train, conf = like["config"]["train"], like["config"]
    cfg = TrainConfig(arch=like["arch"], width=conf.get("width", 16), kernel=conf["kernel"], window=conf["window"],
                      subset=conf["subset"], target=conf["target"], vertical=conf["vertical"],
                      holdout=tuple(train["holdout"]), contacts=bool(conf.get("contacts")),
                      val_windows=train["val_windows"], seed=train["seed"], source_balance=train["source_balance"])
    dev, dist = setup_process(cfg)
    data, out = load_data(cache, cfg, dist), []
    for ckpt in ckpts:
        net = Network(ckpt["arch"], ckpt["config"])
        net.load_state_dict(ckpt["state_dict"])
        net.eval()
        out.append(evaluate(SimpleNamespace(cfg=cfg, dev=dev, dist=dist, network=net, model=net.net, data=data)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="checkpoints (last.pt) of fine-tunes of one start")
    ap.add_argument("-o", "--out", type=Path, required=True, help="the averaged checkpoint to write")
    ap.add_argument("--cache", type=Path, help="the runs' cache: print the validation losses")
    args = ap.parse_args()
    if len(args.runs) < 2:
        ap.error("give at least two checkpoints to average")
    ckpts = [load(p) for p in args.runs]
    soup = average(ckpts, [str(p) for p in args.runs])
    net = Network(soup["arch"], soup["config"])
    net.load_state_dict(soup["state_dict"])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(args.out, net, soup["epoch"], soup.get("history"), averaged_from=[str(p) for p in args.runs])
    print(f"wrote {args.out}: the mean of {len(args.runs)} runs")
    if args.cache:
        names = [str(p) for p in args.runs] + [f"{args.out} (average)"]
        for name, losses in zip(names, validation_losses(ckpts + [soup], ckpts[0], args.cache)):
            print(f"{name}: " + ", ".join(f"{k} {v:.5f}" for k, v in losses.items()))


if __name__ == "__main__":
    main()
