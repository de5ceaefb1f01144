"""Write src/stride/models/README.md (model cards) from the shipped checkpoints and a report.

    python scripts/model_cards.py docs/results/bandai-test/metrics.json
"""
import json
import sys
from pathlib import Path

import torch

from stride.nn.files import DEFAULT_MODEL, SHIPPED

sys.path.insert(0, str(Path(__file__).resolve().parent))
from loso_table import DEFAULT  # noqa: E402  (the default fusion, by its explicit name in every run)

LICENCES = {  # the sources of `stride prepare NAME=...` (scripts/train_sources.sh) and their terms
    "bandai": "Bandai Namco Research Motion datasets 1 and 2, 3 actors, CC BY-NC 4.0",
    "lafan1": "Ubisoft La Forge LAFAN1, 5 actors, CC BY-NC-ND 4.0",
    "cmu-iclone": "CMU Graphics Lab Motion Capture Database (subjects 1, 2, 3, 5, 6, 7) on the Reallusion CC rig, "
                  "free for research and commercial use with acknowledgement",
    "xsens": "an Xsens-MVN-style 98 s locomotion take from the JLPM22/MotionMatching project, MIT",
}


NOTES = {  # what a reader of a card must know about how a shipped model came to be
    "unet-sources": "the Xsens take is in the cache but was kept out of the training (validation only): its reference, "
                    "the suit's own root, slides the planted feet, and a network trained with it generalises worse to "
                    "every source it never saw (docs/results.md, \"What makes a held-out network weak\"; the "
                    "previous `unet-sources`, trained with it, ended 8.9 cm after 5 m on the Bandai test split in "
                    "the fusion of the time, this one 6.8 cm). A third stage of 80 minutes from these weights "
                    "(session 15) gained on the Bandai test split (6.92 → 6.61 cm after 5 m in the default fusion) "
                    "but not on the sources it never saw (the other rigs 3.33 → 3.44 %, the Xsens take 10.43 → "
                    "10.51 %; the same stage on the network held out from LAFAN1: 1.78 → 2.04 %), so it was not "
                    "shipped (docs/results.md, \"What makes a held-out network weak\", \"A third stage\"). "
                    "The third stage (session 22, 25 minutes at stage 2's learning rate) trained without the two "
                    "LAFAN1 training takes that stand on boxes (obstacles1_subject2, obstacles3_subject4; "
                    "`stride train` leaves such takes out by default since then, `--keep-raised` trains on them; "
                    "the cache of its hyper-parameters is `cache/all` with those two moved out of training). Against "
                    "the same stage with them, the default on the sources it never saw: the other rigs 3.66 → "
                    "2.91 %, the Xsens take 10.45 → 10.30 %; the Bandai test split 6.85 → 6.70 cm after 5 m; a "
                    "second seed of the pair gave the same on the other rigs (3.69 → 2.95 %) and the Bandai test "
                    "split (6.87 → 6.71 cm), and the Xsens take the other way (10.34 → 10.64 %: inside a seed's "
                    "spread) (docs/results.md, \"A third stage without the takes that stand on something\"). Its "
                    "validation loss rose over the stage (0.33 → 0.36): the validation split holds two such "
                    "takes itself (LAFAN1 obstacles1_subject1, CMU 001_14; 9 % of its frames), which is the "
                    "likeliest cause; it was not measured clip by clip. The final stage (session 23) is 25 more "
                    "minutes from the third stage's weights, the same learning rate and takes, and a new seed (4) "
                    "for fresh windows. The rule set before it ran (every source it never saw at least as good as "
                    "with the third stage, the Bandai test split within 7 cm after 5 m) held: the other rigs "
                    "2.91 → 2.87 %, the Xsens take 10.303 → 10.297 %, the Bandai test split 6.70 → 6.81 cm (the "
                    "network alone 1.54 → 1.46 % of the path there, but 7.0 → 7.8 cm after 5 m); a second seed (5) of "
                    "the stage gained on every one of them as well (the other rigs 2.79 %, the Xsens take 10.01 %, "
                    "the Bandai test split 6.63 cm) (docs/results.md, \"A fourth stage\").",
}


def data_line(train: dict) -> str:
    """Which sources a checkpoint was trained on, with their licences (multi-source caches only)."""
    sources = train.get("sources")
    if not sources or set(sources) == {""}:
        return "- data: Bandai only (see above)"
    held = train.get("holdout") or []
    return ("- made by `bash scripts/train_sources.sh` (`no-xsens`, its stage 2 `no-xsens-2` and "
            "stages 3 and 4 `no-xsens-3`, `no-xsens-4`), "
            "from the cache `stride prepare bandai=... lafan1=... lafan1=... cmu-iclone=... xsens=... -o cache/all` "
            "(split by take and subject)\n"
            "- data: " + "; ".join(f"{s} ({n} training clips): {LICENCES.get(s, '?')}" for s, n in sorted(sources.items()))
            + (f"; held out (validation only): {', '.join(held)}" if held else "")
            + f"; each source's share of the windows ∝ its window count ^ {train.get('source_balance', 1.0)}. "
            "**Licence of the weights: non-commercial use only** (derived from CC BY-NC data)")


RIG_RUNS = (  # docs/results folders with a loso_eval run on the other rigs, and what else they hold
    ("loso", "leave-one-source-out estimates for the sources it was trained on: docs/results.md, "
             "\"Leave one source out\""),
    ("unseen-sources", "on LAFAN1, CMU-on-CC and the Xsens take, which it never saw either: docs/results.md, "
                       "\"The shipped model on sources it never saw\""),
)


def loso_lines(results: Path, name: str) -> list[str]:
    """The figures of a model evaluated by scripts/loso_eval.py (docs/results/loso_{name}_bandai_test.json:
    the Bandai test split; docs/results/loso/other-rigs: the rigs no model trained on)."""
    import numpy as np

    out = []
    bt = results / f"loso_{name}_bandai_test.json"
    if bt.exists():
        rows = [r for r in json.loads(bt.read_text())["clips"] if "methods" in r]
        cum = {m: float(np.nanmean([r["methods"][m]["cum_err_5m"] for r in rows])) for m in ("unet", DEFAULT)}
        out.append(f"- Bandai test split ({len(rows)} clips, `scripts/loso_eval.py`): cumulative error at 5 m "
                   f"{cum['unet']:.1f} cm alone, {cum[DEFAULT]:.1f} cm in the default fusion")
    # the run of this very model on the other rigs: "unet-sources (runs/...)" is unet-sources', not unet's
    for folder, more in RIG_RUNS:
        rigs = results / folder / "other-rigs" / "metrics.json"
        if not rigs.exists() or json.loads(rigs.read_text())["model"].split(" (")[0] != name:
            continue
        rows = [r for r in json.loads(rigs.read_text())["clips"] if "methods" in r and r["path_cm"] >= 100]
        drift = {m: float(np.mean([r["methods"][m]["end_drift_pct"] for r in rows])) for m in ("unet", DEFAULT)}
        out.append(f"- other rigs ({len(rows)} clips ≥ 1 m, never trained on): end drift {drift['unet']:.1f} % of the "
                   f"path alone, {drift[DEFAULT]:.1f} % in the default fusion; {more}")
        break
    return out + ([""] if out else [])


def main() -> None:
    root = Path(__file__).resolve().parents[1]
    models = root / "src" / "stride" / "models"
    metrics = json.loads(Path(sys.argv[1]).read_text()) if len(sys.argv) > 1 else {"methods": {}}
    manifest_note = ("Bandai Namco Research Motion datasets 1 and 2 (3,076 clips, 30 fps resampled to 100 Hz), "
                     "split by clip, stratified by content, 80/10/10 by a hash of the file name "
                     "(`stride prepare`; 2,456 train / 310 validation / 310 test clips).")
    def convergence(name: str, h: list[dict]) -> str:
        """The convergence line: a check run continuing the shipped weights (docs/results/
        convergence_NAME.json) when there is one, else the training curve's own end."""
        check = root / "docs" / "results" / f"convergence_{name}.json"
        if check.exists() and h:
            c = json.loads(check.read_text())
            spread = max(abs(v / h[-1]["val_loss"] - 1) for v in c["val_loss"])
            verdict = "flat" if spread <= 0.03 else "NOT flat"
            return (f"{verdict}: {len(c['val_loss'])} further epochs from the shipped weights at a low learning rate gave "
                    f"{', '.join(format(v, '.4f') for v in c['val_loss'])} (within {100 * spread:.1f} % of "
                    f"{h[-1]['val_loss']:.4f}; `{c['command']}`)")
        if len(h) == 2 and abs(h[1]["val_loss"] / h[0]["val_loss"] - 1) <= 0.02:
            return (f"flat: the last stage's 2 epochs (lr {h[-1]['lr']:g}) gave {h[0]['val_loss']:.4f}, "
                    f"{h[1]['val_loss']:.4f} (within {100 * abs(h[1]['val_loss'] / h[0]['val_loss'] - 1):.1f} %)")
        if len(h) < 3:
            return f"NOT demonstrated: only {len(h)} epochs in the last stage"
        if h[-1]["val_loss"] < min(r["val_loss"] for r in h[:-2]):
            return "NOT demonstrated, the validation loss was still falling when the time ran out"
        return "validation loss flat over the last epochs"


    lines = ["# Shipped models", "", "Each model is a `.pt` checkpoint (architecture, normalisation, training history) "
             "and its verified ONNX export (`stride export`, max |ONNX − PyTorch| ≤ 1e-4 on real windows).", "",
             f"Data: {manifest_note} Licence of the weights: CC BY-NC 4.0 (derived from the data).", ""]
    for name in SHIPPED:
        p = models / f"{name}.pt"
        if not p.exists():
            continue
        ck = torch.load(p, map_location="cpu", weights_only=False)
        cfg, h = ck["config"], ck.get("history", [])
        best = min(h, key=lambda r: r["val_loss"]) if h else {}
        train = cfg.get("train", {})
        lines += [f"## `{name}`", "",
                  *([f"- **the default network** (`stride.nn.files.DEFAULT_MODEL`) of the default method, the "
                     "fusion, offline and live: docs/results.md, \"Choosing the default network\""]
                    if name == DEFAULT_MODEL else []),
                  f"- architecture: {ck['arch']} ({', '.join(f'{k}={cfg[k]}' for k in ('width', 'kernel', 'depth') if k in cfg)}), "
                  f"window {cfg.get('window')}, target {cfg.get('target')}, vertical {cfg.get('vertical')}, subset {cfg.get('subset')}",
                  f"- size: {p.stat().st_size / 1e6:.1f} MB (.pt), {(models / f'{name}.onnx').stat().st_size / 1e6:.1f} MB (.onnx)",
                  f"- training: {len(h)} epochs of {h[0].get('windows') if h else '?'} windows, "
                  f"{sum(r.get('windows', 0) for r in h):,} windows in all, {sum(r.get('seconds', 0) for r in h) / 60:.0f} min "
                  f"wall time on 1 CPU core (2-core machine shared with other jobs), no GPU",
                  *[f"- stage {k + 1} (started from an earlier checkpoint, `{c['checkpoint']}`): {len(c['history'])} epochs, "
                    f"{sum(r.get('windows', 0) for r in c['history']):,} windows, "
                    f"{sum(r.get('seconds', 0) for r in c['history']) / 60:.0f} min, augmentation "
                    f"{json.dumps(c['config'].get('train', {}).get('augment'))}, contacts {bool(c['config'].get('contacts'))}, "
                    f"cache {c['config'].get('train', {}).get('cache')}"
                    # a stage without a features signature trained on the cache made by older feature code
                    f"{'' if c['config'].get('train', {}).get('features_signature') else ' (made by older feature code: stale spine points)'}"
                    f"; last val loss "
                    f"{c['history'][-1]['val_loss'] if c['history'] else float('nan'):.4f}"
                    for k, c in enumerate(ck.get("init_chain", []))],
                  *([f"- final stage (below) started from the stage before"] if ck.get("init_chain") else []),
                  data_line(train),
                  f"- hyper-parameters: {json.dumps({k: v for k, v in train.items()})}",
                  *([f"- contact head: (left, right) foot contact probability; validation accuracy "
                     f"{h[-1].get('val_contact_acc', float('nan')):.4f}, BCE {h[-1].get('val_contact_bce', float('nan')):.4f}"]
                    if cfg.get("contacts") and h else []),
                  f"- best validation loss (MSE, normalised targets): {best.get('val_loss', float('nan')):.4f} at epoch "
                  f"{best.get('epoch')}; last: {h[-1]['val_loss']:.4f}" if h else "- no history",
                  "- loss per epoch (validation): " + ", ".join(format(r["val_loss"], ".4f") for r in h),
                  f"- convergence: {convergence(name, h)}; loss curve: docs/results/loss_{name}.png", ""]
        lines += loso_lines(root / "docs" / "results", name)
        if name in NOTES:
            lines += [f"- note: {NOTES[name]}", ""]
        m = metrics.get("methods", {}).get(name)
        if m:
            t, c = m["overall"]["table1_pooled_frames"], m["overall"]["clip_mean"]
            lines += [f"- test split ({m['overall']['n_clips']} clips): μ_f {t['mu_f']:.3f}, μ_l {t['mu_l']:.3f}, "
                      f"μ_v {t['mu_v']:.2f}, σ_f {t['sigma_f']:.3f}, σ_l {t['sigma_l']:.3f}, σ_v {t['sigma_v']:.2f}; "
                      f"cumulative error at 5 m {c.get('cum_err_5m', float('nan')):.1f} cm; end drift "
                      f"{c.get('end_drift_cm', float('nan')):.1f} cm ({c.get('end_drift_pct', float('nan')):.1f} % of path, per-clip mean)", ""]
    (models / "README.md").write_text("\n".join(lines) + "\n")
    print((models / "README.md").read_text())


if __name__ == "__main__":
    main()
