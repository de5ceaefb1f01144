"""Networks, training (learning, resume, DDP), ONNX export and the shipped models.

Everything trains on a tiny cache of the three bundled sample clips (one train, one
validation, one test clip), with small widths and a few dozen steps, to stay fast on 2 cores.
"""
from __future__ import annotations

import hashlib
import itertools
import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from stride import skeleton as sk
from stride.nn.dataset import Cache, prepare
from stride.features import frame_arrays, heading_frame_windows, load_clip, window_inputs
from stride.nn.model import (CNN, MODELS_DIR, SHIPPED, Network, UNet, conv_macs, count_parameters, load_checkpoint,
                          load_matching, load_network, resolve_model_path)
from stride.nn.train import RIG_RANGES, augment_pose, make_batch, train, warped_windows
from stride.skeleton import PARENTS

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "src" / "stride" / "data"
REFERENCE = ROOT / "tests" / "data" / "reference_predictions.npz"
FAST = dict(batch_size=16, windows_per_epoch=64, val_windows=64, width=8, progress=False)


@pytest.fixture(scope="session")
def cache(tmp_path_factory):
    clips = sorted(DATA.glob("*.bvh"))
    assert len(clips) == 3, f"expected the 3 bundled sample clips in {DATA}"
    out = tmp_path_factory.mktemp("cache")
    prepare(DATA, out, workers=1, progress=False)
    return out


@pytest.fixture(scope="session")
def tiny_run(cache, tmp_path_factory):
    """A u-net trained for 2 short epochs: ``(out_dir, best checkpoint)``."""
    out = tmp_path_factory.mktemp("tiny_run")
    return out, train(cache, out, epochs=2, **FAST)


def real_windows(count: int = 8) -> np.ndarray:
    a = frame_arrays(load_clip(DATA / "bandai_walk.bvh"))
    starts = np.linspace(1, len(a["pose"]) - 64, count).astype(np.int64)
    return window_inputs(a["pose"], a["heading"], starts)


# ----------------------------------------------------------------------------------------
# Architectures.

@pytest.mark.parametrize("arch", ["unet", "cnn"])
def test_shapes(arch):
    net = Network(arch, {"width": 8}).eval()
    assert net(torch.randn(3, 64, 57)).shape == (3, 64, 3)
    assert net(torch.from_numpy(real_windows(2))).shape == (2, 64, 3)


def test_unet_kernel_and_depth():
    assert UNet(width=8, kernel=3)(torch.randn(2, 64, 57)).shape == (2, 64, 3)
    assert UNet(width=8, depth=2)(torch.randn(2, 32, 57)).shape == (2, 32, 3)
    with pytest.raises(ValueError, match="odd"):
        UNet(kernel=4)


def test_unet_rejects_bad_window_and_features():
    with pytest.raises(ValueError, match=r"multiple of 2\*\*depth = 8.*T = 60"):
        UNet(width=8)(torch.randn(1, 60, 57))
    with pytest.raises(ValueError, match=r"\(batch, T, 57\)"):
        UNet(width=8)(torch.randn(1, 64, 50))
    with pytest.raises(ValueError, match=r"\(batch, T, 57\)"):
        CNN()(torch.randn(64, 57))


def test_conv_macs_match_traced_convolutions():
    """The analytic count equals C_in·C_out·k·T_out summed over the convolutions actually run."""
    for net in (UNet(width=8), UNet(width=16, kernel=3), CNN()):
        seen = []
        hooks = [m.register_forward_hook(lambda m, i, o: seen.append(
            m.in_channels * m.out_channels * m.kernel_size[0] * o.shape[-1]))
            for m in net.modules() if isinstance(m, torch.nn.Conv1d)]
        net.eval()(torch.randn(1, 64, 57))
        for h in hooks:
            h.remove()
        assert conv_macs(net, 64) == sum(seen)
    assert count_parameters(CNN()) == 57 * 40 * 5 + 40 + 40 * 20 * 5 + 20 + 20 * 10 * 5 + 10 + 10 * 3 * 5 + 3 + 2 * (40 + 20 + 10)


def test_network_normalisation_round_trip():
    net = Network("cnn").eval()
    net.set_normalisation(np.full(57, 0.5), np.full(57, 2.0), [1.0, 2.0, 3.0], [0.1, 0.2, 0.3])
    x = torch.randn(2, 64, 57)
    y = net(x)
    assert torch.allclose(y, net.net((x - 0.5) / 2.0) * torch.tensor([0.1, 0.2, 0.3]) + torch.tensor([1.0, 2.0, 3.0]))


# ----------------------------------------------------------------------------------------
# Augmentation.

def _joints(x):
    B, T = x.shape[:2]
    j = np.zeros((B, T, 20, 3))
    j[:, :, 1:] = x.reshape(B, T, 19, 3)
    return j


def _leg(j):
    seg = lambda a, b: np.linalg.norm(j[..., a, :] - j[..., b, :], axis=-1)  # noqa: E731
    return 0.5 * (seg(sk.LEFT_HIP, sk.LEFT_KNEE) + seg(sk.LEFT_KNEE, sk.LEFT_ANKLE)
                  + seg(sk.RIGHT_HIP, sk.RIGHT_KNEE) + seg(sk.RIGHT_KNEE, sk.RIGHT_ANKLE))


def test_augment_pose():
    x = real_windows(4)
    rng = np.random.default_rng(0)
    assert augment_pose(x, rng) is x
    j0 = _joints(x)
    bone_len = lambda j: np.linalg.norm(j[:, :, 1:] - j[:, :, list(PARENTS[1:])], axis=-1)  # noqa: E731

    jp = _joints(augment_pose(x, rng, proportions=0.15))
    np.testing.assert_allclose(_leg(jp), _leg(j0), rtol=1e-5)  # legs stay the unit
    ratio = bone_len(jp) / bone_len(j0)  # (B, T, 19): constant in time, varies by body part
    np.testing.assert_allclose(ratio, np.broadcast_to(ratio[:, :1], ratio.shape), rtol=1e-4)
    arm = ratio[:, 0, sk.LEFT_ELBOW - 1]
    assert np.all((arm > 0.85 / 1.15 - 1e-6) & (arm < 1.15 / 0.85 + 1e-6)) and np.ptp(arm) > 0.01
    np.testing.assert_allclose(ratio[:, 0, sk.LEFT_ELBOW - 1], ratio[:, 0, sk.RIGHT_WRIST - 1], rtol=1e-4)

    jr = _joints(augment_pose(x, rng, rotation_noise_deg=5.0))
    np.testing.assert_allclose(bone_len(jr), bone_len(j0), rtol=1e-4, atol=1e-6)  # rotations keep lengths
    np.testing.assert_allclose(jr[:, :, [sk.LEFT_HIP, sk.RIGHT_HIP]], j0[:, :, [sk.LEFT_HIP, sk.RIGHT_HIP]], atol=1e-6)
    moved = np.linalg.norm(jr[:, :, sk.HEAD] - j0[:, :, sk.HEAD], axis=-1)
    assert 0.005 < moved.mean() < 0.3


def test_augment_pose_synthetic_rigs():
    x = real_windows(64)
    j0 = _joints(x)
    j = _joints(augment_pose(x, np.random.default_rng(1), rig=1.0))
    width = lambda j, a, b: np.linalg.norm(j[:, 0, a] - j[:, 0, b], axis=-1)  # noqa: E731
    hips = width(j, sk.LEFT_HIP, sk.RIGHT_HIP) / width(j0, sk.LEFT_HIP, sk.RIGHT_HIP)
    shoulders = (np.linalg.norm(j[:, 0, sk.LEFT_SHOULDER] - j[:, 0, 3], axis=-1)
                 / np.linalg.norm(j0[:, 0, sk.LEFT_SHOULDER] - j0[:, 0, 3], axis=-1))
    for f, (lo, hi) in ((hips, RIG_RANGES["hips"]), (shoulders, RIG_RANGES["shoulders"])):
        assert f.min() >= lo - 1e-5 and f.max() <= hi + 1e-5 and f.max() / f.min() > 1.3
    np.testing.assert_allclose(_leg(j), _leg(j0), rtol=1e-5)  # the unit of every target is unchanged
    np.testing.assert_allclose(j[..., [sk.LEFT_HIP, sk.RIGHT_HIP], :].mean(axis=-2), 0.0, atol=1e-6)  # pelvis point
    np.testing.assert_allclose(j[..., sk.LEFT_KNEE, :] - j[..., sk.LEFT_HIP, :],  # thighs keep their vectors
                               j0[..., sk.LEFT_KNEE, :] - j0[..., sk.LEFT_HIP, :], atol=1e-5)


def test_make_batch_contacts_follow_mirroring(cache):
    c = Cache.load(cache)
    starts = c.window_starts(c.clips(), 64)[:16]
    x, y, labels = make_batch(c.arrays, "cm", starts, 64, "absolute", contacts=c.contacts)
    assert labels.shape == (16, 64, 2) and set(np.unique(labels)) <= {0.0, 1.0}
    _, _, mirrored = make_batch(c.arrays, "cm", starts, 64, "absolute", {"mirror": True},
                                np.random.default_rng(0), contacts=c.contacts)
    flipped = (mirrored != labels).any(axis=(1, 2))
    np.testing.assert_array_equal(mirrored[flipped], labels[flipped][..., ::-1])


def test_time_warp_plays_windows_faster_and_slower(cache):
    """Speed 1 is the window itself; speed 2 is every second frame, with steps of two frames; a
    window near its clip's end is slowed so it stays inside the clip."""
    c = Cache.load(cache)
    clip = c.clips()[0]
    starts = np.array([clip["start"] + 1, clip["start"] + 40, clip["start"] + clip["frames"] - 64])
    x1, y1, l1 = make_batch(c.arrays, "cm", starts, 64, "absolute", contacts=c.contacts)
    pose, step, height, frames = warped_windows(c.arrays, "cm", starts, 64, np.ones(3), c.clip_bounds)
    x, y = heading_frame_windows(pose, step, height, c.arrays["heading"][starts])
    np.testing.assert_allclose(x, x1, atol=1e-6)
    np.testing.assert_allclose(y, y1, atol=1e-6)
    pose, step, height, frames = warped_windows(c.arrays, "cm", starts, 64, np.full(3, 2.0), c.clip_bounds)
    cm = c.arrays["cm"]
    idx = starts[1] + 2 * np.arange(64)
    np.testing.assert_allclose(pose[1], c.arrays["pose"][idx], atol=1e-6)
    np.testing.assert_allclose(step[1], cm[idx] - cm[idx - 2], atol=1e-6)  # two frames' motion per step
    assert np.abs(step[1, :, [0, 2]]).sum() > 1.5 * np.abs(cm[idx] - cm[idx - 1])[:, [0, 2]].sum()
    np.testing.assert_array_equal(frames[1], idx)
    assert frames[0, 0] == starts[0] and frames[2].max() <= clip["start"] + clip["frames"] - 1  # slowed inside
    np.testing.assert_allclose(step[0, 0], cm[starts[0]] - cm[starts[0] - 1], atol=1e-6)  # not before frame 0
    pose, step, _, _ = warped_windows(c.arrays, "cm", starts, 64, np.full(3, 0.5), c.clip_bounds)
    np.testing.assert_allclose(pose[1, 1], 0.5 * (c.arrays["pose"][starts[1]] + c.arrays["pose"][starts[1] + 1]),
                               atol=1e-6)
    x, y, labels = make_batch(c.arrays, "cm", starts, 64, "absolute", {"time_warp": 0.25},
                              np.random.default_rng(0), contacts=c.contacts, bounds=c.clip_bounds)
    assert x.shape == x1.shape and y.shape == y1.shape and labels.shape == l1.shape
    assert not np.allclose(y, y1)


# ----------------------------------------------------------------------------------------
# Training.

@pytest.mark.parametrize("arch", ["unet", "cnn"])
def test_training_loss_falls(cache, tmp_path, arch):
    # 12 epochs x 4 batches of 16 = 48 steps; compare the first and last 8 steps.
    best = train(cache, tmp_path, arch=arch, epochs=12, **{**FAST, "width": 16, "lr": 2e-3})
    losses = [h["train_loss"] for h in json.loads((tmp_path / "history.json").read_text())]
    assert len(losses) == 12
    assert np.mean(losses[-2:]) < 0.7 * np.mean(losses[:2]), losses
    assert best == tmp_path / "best.pt" and (tmp_path / "loss.png").stat().st_size > 1000
    net, config = load_network(best)
    assert net.arch == arch and config["window"] == 64 and config["target"] == "cm"
    assert config["vertical"] == "absolute" and config["subset"] == "ALL" and config["fps"] == 100.0


def test_contact_head_learns_and_fine_tunes(cache, tiny_run, tmp_path):
    """A 3-output u-net starts a 5-output one (--init): displacement rows copied, and the contact
    head fits the training clip's reference contacts."""
    _, start = tiny_run
    train(cache, tmp_path, epochs=8, contacts=True, init=start, contact_weight=1.0,
          **{**FAST, "lr": 3e-3, "windows_per_epoch": 512, "batch_size": 32})
    hist = json.loads((tmp_path / "history.json").read_text())
    assert {"val_contact_bce", "val_contact_acc"} <= set(hist[-1])
    net, config = load_network(tmp_path / "last.pt")
    assert config["contacts"] and net.n_contacts == 2
    c = Cache.load(cache)
    starts = c.window_starts(c.clips("train"), 64, step=16)
    x, _, labels = make_batch(c.arrays, "cm", starts, 64, "absolute", contacts=c.contacts)
    out = net(torch.from_numpy(x)).detach().numpy()
    assert out.shape == (len(starts), 64, 5) and ((out[..., 3:] >= 0) & (out[..., 3:] <= 1)).all()
    accuracy = ((out[..., 3:] > 0.5) == (labels > 0.5)).mean()
    assert accuracy > max(0.8, labels.mean(), 1 - labels.mean()), accuracy
    fresh = Network("unet", {"width": 8, "out": 5, "contacts": True})
    load_matching(fresh, start)
    old, _ = load_network(start)
    np.testing.assert_array_equal(fresh.net.head.weight[:3].detach(), old.net.head.weight.detach())
    with pytest.raises(ValueError, match="only the output head may differ"):
        load_matching(Network("unet", {"width": 16}), start)


def test_input_subset_hides_joints(cache, tmp_path):
    from stride.nn.config import DROP_JOINTS

    train(cache, tmp_path, epochs=1, drop_joints="arms", **FAST)
    net, config = load_network(tmp_path / "last.pt")
    x = torch.from_numpy(real_windows(2))
    moved = x.clone().reshape(2, 64, 19, 3)
    moved[:, :, [j - 1 for j in DROP_JOINTS["arms"]]] += 0.3  # other arms entirely
    np.testing.assert_array_equal(net(moved.reshape(2, 64, 57)).detach(), net(x).detach())
    moved[:, :, sk.HEAD - 1] += 0.3  # the head is still an input
    assert not torch.equal(net(moved.reshape(2, 64, 57)), net(x))
    with pytest.raises(ValueError, match="drop_joints must be one of"):
        train(cache, tmp_path / "bad", epochs=1, drop_joints="toes", **FAST)


def test_anneal_lowers_the_learning_rate_on_the_clock(cache, tmp_path):
    # time limit 1000 s, anneal over the last 2000 s: half-way through the cosine from the start;
    # a clock that stands still, so the result does not depend on how fast the machine trains
    train(cache, tmp_path, epochs=1, time_limit_s=1000.0, anneal_s=2000.0, clock=lambda: 1e6, **FAST)
    lr = json.loads((tmp_path / "history.json").read_text())[-1]["lr"]
    assert lr == pytest.approx(1e-3 * (0.05 + 0.95 * 0.5), rel=0.01)


def test_anneal_by_epochs_follows_the_windows_done(cache, tmp_path):
    # 4 epochs of 4 batches, annealed over the last 2: the learning rate of each epoch's last batch
    train(cache, tmp_path, epochs=4, anneal_epochs=2, **FAST)
    lrs = [h["lr"] for h in json.loads((tmp_path / "history.json").read_text())]

    def cosine(frac):
        return 1e-3 * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * frac)))

    assert lrs == pytest.approx([1e-3, 1e-3, cosine(0.375), cosine(0.875)], rel=1e-6)
    with pytest.raises(ValueError, match=r"anneal_epochs must be None or at most epochs \(4\), got 5"):
        train(cache, tmp_path / "x", epochs=4, anneal_epochs=5, **FAST)


def test_resume_continues(cache, tiny_run, tmp_path):
    out, _ = tiny_run
    full = json.loads((out / "history.json").read_text())
    train(cache, tmp_path, epochs=1, **FAST)  # "killed" after one epoch
    first = load_checkpoint(tmp_path / "last.pt")
    assert first["epoch"] == 1 and len(first["history"]) == 1 and "optimizer" in first
    train(cache, tmp_path, epochs=2, **FAST)
    last = load_checkpoint(tmp_path / "last.pt")
    assert last["epoch"] == 2 and [h["epoch"] for h in last["history"]] == [1, 2]
    assert last["history"][0] == first["history"][0]
    # Same windows, augmentation and optimizer state as the uninterrupted run.
    for a, b in zip(last["history"], full):
        assert a["train_loss"] == pytest.approx(b["train_loss"], rel=1e-4)
        assert a["val_loss"] == pytest.approx(b["val_loss"], rel=1e-4)
    want = load_checkpoint(out / "last.pt")["state_dict"]
    for k, v in last["state_dict"].items():
        torch.testing.assert_close(v, want[k], rtol=1e-4, atol=1e-5)


def test_time_limit_saves_mid_epoch_and_resumes(cache, tmp_path):
    ticks = itertools.count()  # a clock that moves 1 s per reading: the limit is passed at the first check
    train(cache, tmp_path, epochs=1, time_limit_s=0.5, clock=lambda: float(next(ticks)), **FAST)  # stops after the first batch
    ckpt = load_checkpoint(tmp_path / "last.pt")
    assert ckpt["epoch"] == 0 and ckpt["step"] == 1 and ckpt["partial"]["steps"] == 1
    assert not (tmp_path / "best.pt").exists()
    best = train(cache, tmp_path, epochs=1, **FAST)
    ckpt = load_checkpoint(tmp_path / "last.pt")
    assert ckpt["epoch"] == 1 and ckpt["step"] == 0 and best.exists()


def test_resume_refuses_other_settings(cache, tiny_run):
    out, _ = tiny_run
    with pytest.raises(ValueError, match="other settings"):
        train(cache, out, epochs=3, **{**FAST, "width": 16})


def test_optimizer_restart_is_recorded(cache, tmp_path):
    train(cache, tmp_path, epochs=3, restart_optimizer_every=2, **FAST)
    history = json.loads((tmp_path / "history.json").read_text())
    assert [h["optimizer_restart"] for h in history] == [False, False, True]  # after every 2 epochs


def test_cli_defaults_are_the_api_defaults():
    """`stride train` builds its options from TrainConfig: same defaults, minutes on the command line."""
    import argparse
    import dataclasses

    from stride.nn.config import DEFAULT_AUGMENT, TrainConfig, add_arguments, config_from_args

    p = argparse.ArgumentParser()
    add_arguments(p)
    assert config_from_args(p.parse_args(["--cache", "c", "--out", "o"])) == TrainConfig()
    assert TrainConfig().augment == DEFAULT_AUGMENT  # the shipped models' augmentation
    dests = {a.dest for a in p._actions}
    assert {f.name for f in dataclasses.fields(TrainConfig)} - dests == {"checkpoint_every_s",  # API only
                                                                        "time_limit_s", "anneal_s"}  # in minutes:
    assert {"time_limit", "anneal"} <= dests  # --time-limit, --anneal
    args = p.parse_args(["--cache", "c", "--out", "o", "--time-limit", "2", "--anneal", "0.5", "--no-mirror",
                         "--yaw-deg", "0", "--proportions", "0", "--no-resume", "--no-progress", "--contacts",
                         "--drop-joints", "arms", "--windows-per-epoch", "64", "--init", "x.pt"])
    cfg = config_from_args(args)
    assert (cfg.time_limit_s, cfg.anneal_s) == (120.0, 30.0)
    assert cfg.augment == {**DEFAULT_AUGMENT, "mirror": False, "yaw_deg": 0.0, "proportions": 0.0}
    assert not cfg.resume and not cfg.progress and cfg.contacts
    assert (cfg.drop_joints, cfg.windows_per_epoch, cfg.init) == ("arms", 64, "x.pt")
    with pytest.raises(ValueError, match="--time-limit: time_limit_s must be None .* or a positive number"):
        config_from_args(p.parse_args(["--cache", "c", "--out", "o", "--time-limit", "-1"]))


@pytest.mark.parametrize("options, message", [
    ({"arch": "mlp"}, r"arch must be one of \('unet', 'cnn'\), got 'mlp'"),
    ({"width": 0}, "width must be a positive integer, got 0"),
    ({"window": 60}, "window must be a positive integer, a multiple of 8 for the u-net, got 60"),
    ({"kernel": 4}, "kernel must be a positive odd integer"),
    ({"lr": -1e-3}, "lr must be a positive number"),
    ({"batch_size": 16.0}, "batch_size must be a positive integer, got 16.0"),
    ({"proportions": 1.5}, r"proportions must be a fraction in \[0, 1\)"),
    ({"yaw_deg": -5}, "yaw_deg must be a non-negative number of degrees"),
    ({"mirror": "yes"}, "mirror must be True or False"),
    ({"anneal_s": 60.0}, "anneal_s must be None without a time_limit_s"),
    ({"drop_joints": "toes"}, "drop_joints must be one of"),
    ({"augment": {"blur": 1}}, r"unknown augmentation\(s\) \['blur'\]"),
])
def test_invalid_options_say_what_is_expected(options, message, tmp_path):
    from stride.nn.config import TrainConfig

    with pytest.raises(ValueError, match=message):
        TrainConfig().replace(**options)
    with pytest.raises(ValueError, match=message):  # before any file is read or written
        train(tmp_path / "no-cache", tmp_path / "out", **options)
    assert not (tmp_path / "out").exists()
    with pytest.raises(TypeError, match=r"unknown training option\(s\) \['widht'\]"):
        train(tmp_path / "no-cache", tmp_path / "out", widht=8)


def test_ddp_two_cpu_processes(cache, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "STRIDE_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           "-m", "stride.nn.train", "--cache", str(cache), "--out", str(tmp_path), "--epochs", "1",
           "--batch-size", "16", "--windows-per-epoch", "64", "--val-windows", "64", "--width", "8",
           "--device", "cpu", "--no-progress"]
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    ckpt = load_checkpoint(tmp_path / "best.pt")
    assert ckpt["epoch"] == 1 and ckpt["config"]["train"]["world_size"] == 2
    assert ckpt["history"][0]["windows"] == 64
    net, _ = load_network(tmp_path / "best.pt")
    assert torch.isfinite(net(torch.from_numpy(real_windows(2)))).all()


# ----------------------------------------------------------------------------------------
# Export and loading.

def test_onnx_export_matches_pytorch(tiny_run, tmp_path):
    import onnxruntime as ort

    from stride.nn.export import export_onnx

    _, best = tiny_run
    path = export_onnx(best, tmp_path / "unet.onnx")
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["pose"] and [o.name for o in session.get_outputs()] == ["track"]
    net, config = load_network(best)
    for count in (1, 5):  # dynamic batch
        x = real_windows(count)
        got = session.run(None, {"pose": x})[0]
        assert got.shape == (count, 64, 3)
        np.testing.assert_allclose(got, net(torch.from_numpy(x)).detach().numpy(), atol=1e-4, rtol=0)
    meta = json.loads(session.get_modelmeta().custom_metadata_map["stride_config"])
    assert meta["arch"] == "unet" and meta["window"] == config["window"]


def test_an_onnx_export_starts_a_fine_tune(tmp_path):
    """The shipped ONNX export gives the checkpoint it was exported from: same arch, config and
    tensors, so `stride train --init NET.onnx` starts from any committed network."""
    from stride.nn.model import checkpoint_from_onnx

    pt = load_checkpoint("unet-sources")
    onnx_ckpt = load_checkpoint(MODELS_DIR / "unet-sources.onnx")
    assert onnx_ckpt["arch"] == pt["arch"] == "unet" and onnx_ckpt["config"] == pt["config"]
    assert set(onnx_ckpt["state_dict"]) == set(pt["state_dict"])
    for name, value in pt["state_dict"].items():
        torch.testing.assert_close(onnx_ckpt["state_dict"][name], value, rtol=0, atol=0)
    net = Network("unet", {"width": 16, "out": 5, "contacts": True})
    load_matching(net, MODELS_DIR / "unet-sources.onnx")
    x = real_windows(4)
    reference, _ = load_network("unet-sources")
    np.testing.assert_array_equal(net.eval()(torch.from_numpy(x)).detach().numpy(),
                                  reference(torch.from_numpy(x)).detach().numpy())
    import onnx

    bare = onnx.load(str(MODELS_DIR / "unet-sources.onnx"))
    del bare.metadata_props[:]
    onnx.save(bare, str(tmp_path / "bare.onnx"))
    with pytest.raises(ValueError, match="bare.onnx: not a `stride export` file"):
        checkpoint_from_onnx(tmp_path / "bare.onnx")


def test_a_fine_tune_takes_the_network_of_its_init(cache, tmp_path, capsys):
    """`stride train --init unet-sources.onnx` with no architecture flags trains the same network
    (width 16, the contact head); a flag given is kept, and a mismatch is named."""
    from stride.cli import main

    out = tmp_path / "ft"
    argv = ["train", "--cache", str(cache), "--out", str(out), "--init", str(MODELS_DIR / "unet-sources.onnx"),
            "--epochs", "1", "--windows-per-epoch", "32", "--batch-size", "16", "--val-windows", "32", "--no-progress"]
    assert main(argv) == 0
    net, config = load_network(out / "last.pt")
    assert (net.arch, config["width"], config["contacts"], config["out"]) == ("unet", 16, True, 5)
    assert config["train"]["init"].endswith("unet-sources.onnx")
    assert main([*argv[:4], str(tmp_path / "w8"), *argv[5:], "--width", "8"]) == 2  # a flag given is kept
    assert "net.down.0.conv1.weight has shape (16, 57, 5), the new network needs (8, 57, 5)" in capsys.readouterr().err


def test_load_network_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="unet, cnn, unet-rwi"):
        load_network("no-such-model")
    with pytest.raises(FileNotFoundError, match="unet, cnn, unet-rwi"):
        resolve_model_path(tmp_path / "missing.pt")


def test_cli_registers_train_and_export():
    from stride.cli import build_parser

    p = build_parser()
    args = p.parse_args(["train", "--cache", "c", "--out", "o", "--arch", "cnn", "--no-mirror", "--time-limit", "5"])
    assert args.arch == "cnn" and args.mirror is False and args.time_limit == 5.0 and callable(args.func)
    args = p.parse_args(["export", "unet", "-o", "x.onnx"])
    assert args.model == "unet" and args.out == "x.onnx" and callable(args.func)


# ----------------------------------------------------------------------------------------
# Shipped models against stored reference predictions.

def _reference_script():
    spec = importlib.util.spec_from_file_location("make_reference_predictions",
                                                  ROOT / "benchmarks" / "make_reference_predictions.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_model_matches_reference(name):
    path = MODELS_DIR / f"{name}.pt"
    assert path.is_file(), f"shipped model {path.name} missing from {MODELS_DIR}"
    assert REFERENCE.is_file(), f"{REFERENCE} missing: run `python benchmarks/make_reference_predictions.py`"
    ref = np.load(REFERENCE)
    assert name in ref, (f"{REFERENCE.name} has no predictions for {name}: run "
                         "`python benchmarks/make_reference_predictions.py`")
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    assert str(ref[f"{name}__sha256"]) == sha, (
        f"{path.name} changed since {REFERENCE.name} was made; if it was retrained on purpose, rerun "
        "`python benchmarks/make_reference_predictions.py`")
    net, config = load_network(name)
    assert config["window"] == ref["x"].shape[1]
    with torch.inference_mode():
        got = net(torch.from_numpy(ref["x"])).numpy()
    np.testing.assert_allclose(got, ref[name], atol=1e-4, rtol=0)
    # The feature pipeline must still produce the windows the model was checked on.
    x, _, _ = _reference_script().reference_windows(config["window"])
    np.testing.assert_allclose(x, ref["x"], atol=1e-5, rtol=0)


def test_a_soup_of_two_runs_is_their_midpoint_and_validates_as_the_run_does(cache, tiny_run):
    """scripts/average_weights.py: every float tensor (weights, biases, normalisation) is the mean,
    and the validation loss of a run on its own windows is the one its training recorded."""
    sys.path.insert(0, str(ROOT / "scripts"))
    from average_weights import average, validation_losses

    out, _ = tiny_run
    a = torch.load(out / "last.pt", map_location="cpu", weights_only=False)
    b = {**a, "state_dict": {k: (v + 1.0 if v.is_floating_point() else v + 7) for k, v in a["state_dict"].items()}}
    soup = average([a, b], ["a", "b"])
    for k, v in a["state_dict"].items():
        want = v + 0.5 if v.is_floating_point() else v
        torch.testing.assert_close(soup["state_dict"][k], want)
    assert "x_mean" in soup["state_dict"] and "net.down.0.conv1.weight" in soup["state_dict"]
    own, = validation_losses([a], a, cache)
    assert own["val_loss"] == pytest.approx(a["history"][-1]["val_loss"], rel=1e-4)
    with pytest.raises(ValueError, match="another architecture"):
        average([a, {**a, "arch": "cnn"}], ["a", "c"])
