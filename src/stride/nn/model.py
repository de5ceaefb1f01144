"""Networks: the paper's temporal u-net (section 3.1), its CNN baseline (section 4), and the
self-contained :class:`Network` wrapper that is trained, saved, shipped and exported.

Shapes used throughout (see :mod:`stride.features`):

* input ``x``: ``(B, T, N)`` — B windows of T frames (T = 64 at 100 Hz), each frame a pose
  feature vector of N = 57 values: (lateral, up, forward) of the 19 joints relative to the
  pelvis point in the window's heading frame, in leg lengths;
* output ``y``: ``(B, T, 3)`` — per frame (forward displacement, lateral displacement,
  absolute height or vertical displacement) of the track point (CM or pelvis), in leg
  lengths (per frame for displacements).

The architectures (:class:`UNet`, :class:`CNN`) work on *normalised* values (zero mean, unit
variance per channel); :class:`Network` adds the normalisation so that
``Network.forward(x_raw) -> y_raw`` needs nothing else, which keeps ONNX export and
inference self-contained.

Checkpoints are ``torch.save`` dicts::

    {"arch": "unet" | "cnn",
     "config": {constructor args..., "window", "target", "vertical", "subset", "fps", ...},
     "state_dict": Network.state_dict() (weights and normalisation buffers),
     "epoch": completed epochs, "history": [{"epoch", "train_loss", "val_loss", "lr", "seconds"}, ...],
     "optimizer": Adam state (resumable checkpoints only), "rng": RNG states, ...}
"""
from __future__ import annotations

import os
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

from stride.io.atomic import atomic_write
from stride.features import N_CONTACTS, N_FEATURES, WINDOW
from stride.nn.files import MODELS_DIR, SHIPPED, resolve_model_path  # noqa: F401  (re-exported)
from stride.nn.config import ARCHS  # noqa: F401  (re-exported)

ARCH_ARGS: dict[str, tuple[str, ...]] = {
    "unet": ("n_features", "width", "kernel", "depth", "out"),
    "cnn": ("n_features", "out", "kernel"),
}
"""Constructor arguments of each architecture (the keys of ``config`` that build it)."""



def _check_input(x: torch.Tensor, n_features: int) -> None:
    if x.dim() != 3 or x.shape[-1] != n_features:
        raise ValueError(f"expected input of shape (batch, T, {n_features}), got {tuple(x.shape)}")


# ----------------------------------------------------------------------------------------
# Architectures (normalised in, normalised out).

class _DoubleConv(nn.Module):
    """Two "same" temporal convolutions with ReLU: ``(B, c_in, T) -> (B, c_out, T)``."""

    def __init__(self, c_in: int, c_out: int, kernel: int):
        super().__init__()
        self.conv1 = nn.Conv1d(c_in, c_out, kernel, padding=kernel // 2)
        self.conv2 = nn.Conv1d(c_out, c_out, kernel, padding=kernel // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.conv2(F.relu(self.conv1(x))))


class UNet(nn.Module):
    """Temporal u-net for regression (paper section 3.1, Figure 3).

    Input ``(B, T, N)``, output ``(B, T, out)``; T must be a multiple of ``2**depth`` (8 for
    the paper's 3 scales; the paper uses T = 64).

    The paper describes the first convolution of each scale as a 2D convolution over a
    ``[B x 1 x T x N]`` image whose kernel spans the *whole* feature dimension N (size
    ``kernel x N``, "valid" along N, "same" along T), giving ``[B x C x T x 1]``, which is then
    reshaped to ``[B x 1 x T x C]`` for the next layer.  A kernel covering the entire feature
    axis is exactly a 1D convolution over time with the features as input channels, so here
    it is ``Conv1d(in_channels=N (or the previous scale's width), out_channels=width * 2**s,
    kernel)``.  The second convolution is "exclusively in the temporal dimension, over all the
    output channels of the first", i.e. ``Conv1d(width * 2**s, width * 2**s, kernel)``.

    Layout (C_s = ``width * 2**s``, T_s = ``T / 2**s``)::

        encoder, s = 0 .. depth-1:  two convs -> C_s channels at T_s (ReLU each), kept as
                                    skip_s, then MaxPool1d(2) along time
        bottleneck:                 two convs -> C_depth channels at T_depth
        decoder, s = depth-1 .. 0:  linear up-sampling to T_s, concatenate skip_s
                                    (C_{s+1} + C_s channels), two convs -> C_s (ReLU each)
        head:                       1x1 conv C_0 -> ``out`` per frame (no activation)

    Args:
        n_features: N, values per frame (57).
        width: channels of the first scale (doubles per scale down, halves per scale up).
        kernel: temporal kernel size (5 as in the paper; 3 selectable).
        depth: number of scales (3 in the paper).
        out: output channels per frame (3).
    """

    def __init__(self, n_features: int = N_FEATURES, width: int = 16, kernel: int = 5, depth: int = 3, out: int = 3):
        super().__init__()
        if kernel % 2 != 1:
            raise ValueError(f"kernel must be odd for 'same' padding, got {kernel}")
        self.n_features, self.depth = n_features, depth
        chans = [width * 2 ** s for s in range(depth + 1)]
        self.down = nn.ModuleList(_DoubleConv(n_features if s == 0 else chans[s - 1], chans[s], kernel)
                                  for s in range(depth))
        self.bottleneck = _DoubleConv(chans[depth - 1], chans[depth], kernel)
        self.up = nn.ModuleList(_DoubleConv(chans[s + 1] + chans[s], chans[s], kernel) for s in range(depth))
        self.head = nn.Conv1d(chans[0], out, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, T, N) -> (B, T, out)``."""
        _check_input(x, self.n_features)
        T = x.shape[1]
        if T % (2 ** self.depth) != 0:
            raise ValueError(f"UNet: the window length T must be a multiple of 2**depth = {2 ** self.depth} "
                             f"(it is halved {self.depth} times), got T = {T}; the paper uses T = 64")
        h = x.transpose(1, 2)  # (B, N, T): features are the convolution's channels
        skips = []
        for block in self.down:
            h = block(h)
            skips.append(h)
            h = F.max_pool1d(h, 2)
        h = self.bottleneck(h)
        for s in reversed(range(self.depth)):
            skip = skips[s]
            h = F.interpolate(h, size=skip.shape[-1], mode="linear", align_corners=False)
            h = self.up[s](torch.cat([h, skip], dim=1))
        return self.head(h).transpose(1, 2)


class CNN(nn.Module):
    """The paper's baseline (section 4): 4 temporal Conv1d layers, channels N -> 40 -> 20 -> 10 -> out.

    The paper writes the first layer's input as "T x N": a window of T frames, each frame a
    feature vector of N values.  The N values are the convolution's input *channels* and the
    convolution slides along the time axis of length T, so layer 1 is
    ``Conv1d(in_channels=N, out_channels=40, kernel=5)`` over T.  BatchNorm1d + LeakyReLU
    follow the first three layers; "same" padding keeps T.  Input ``(B, T, N)``, output
    ``(B, T, out)``; any T works.
    """

    def __init__(self, n_features: int = N_FEATURES, out: int = 3, kernel: int = 5):
        super().__init__()
        self.n_features = n_features
        chans = [n_features, 40, 20, 10]
        layers: list[nn.Module] = []
        for a, b in zip(chans[:-1], chans[1:]):
            layers += [nn.Conv1d(a, b, kernel, padding=kernel // 2), nn.BatchNorm1d(b), nn.LeakyReLU()]
        layers.append(nn.Conv1d(chans[-1], out, kernel, padding=kernel // 2))
        self.layers = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, T, N) -> (B, T, out)``."""
        _check_input(x, self.n_features)
        return self.layers(x.transpose(1, 2)).transpose(1, 2)


def build_arch(arch: str, config: dict) -> nn.Module:
    """The architecture ``arch`` built from the matching keys of ``config`` (others ignored)."""
    if arch not in ARCHS:
        raise ValueError(f"unknown architecture {arch!r}; choose one of {ARCHS}")
    kwargs = {k: config[k] for k in ARCH_ARGS[arch] if k in config}
    return UNet(**kwargs) if arch == "unet" else CNN(**kwargs)


# ----------------------------------------------------------------------------------------
# The stride model: architecture + normalisation.

class Network(nn.Module):
    """An architecture with its input/target normalisation: ``forward(x_raw) -> y_raw``.

    Buffers (saved in the state dict): ``x_mean``, ``x_std`` ``(N,)`` and ``y_mean``,
    ``y_std`` ``(out,)``, the per-channel statistics of the training windows.

    Args:
        arch: ``"unet"`` or ``"cnn"``.
        config: constructor arguments of the architecture (see :data:`ARCH_ARGS`) plus
            anything else (window, target, ...), which is kept in ``self.config``.
    """

    def __init__(self, arch: str = "unet", config: dict | None = None):
        super().__init__()
        self.arch = arch
        self.config = dict(config or {})
        self.net = build_arch(arch, self.config)
        n, out = self.config.get("n_features", N_FEATURES), self.config.get("out", 3)
        self.n_contacts = N_CONTACTS if self.config.get("contacts") else 0
        out -= self.n_contacts
        self.register_buffer("x_mean", torch.zeros(n))
        self.register_buffer("x_std", torch.ones(n))
        mask = torch.ones(n)
        for j in self.config.get("drop_joints", ()):  # inputs the network must not see (zero after normalising)
            mask[3 * (j - 1):3 * j] = 0.0
        self.register_buffer("x_mask", mask, persistent=False)
        self.register_buffer("y_mean", torch.zeros(out))
        self.register_buffer("y_std", torch.ones(out))

    @property
    def window(self) -> int:
        return int(self.config.get("window", WINDOW))

    def set_normalisation(self, x_mean, x_std, y_mean, y_std) -> None:
        """Store the training statistics (array-likes of shapes ``(N,)`` and ``(out,)``)."""
        for name, v in (("x_mean", x_mean), ("x_std", x_std), ("y_mean", y_mean), ("y_std", y_std)):
            buf = getattr(self, name)
            buf.copy_(torch.as_tensor(v, dtype=buf.dtype).reshape(buf.shape))

    def normalise_x(self, x: torch.Tensor) -> torch.Tensor:
        """Normalised inputs; the joints of ``config["drop_joints"]`` (canonical indices) are zeroed."""
        return (x - self.x_mean) / self.x_std * self.x_mask

    def normalise_y(self, y: torch.Tensor) -> torch.Tensor:
        return (y - self.y_mean) / self.y_std

    def denormalise_y(self, y: torch.Tensor) -> torch.Tensor:
        return y * self.y_std + self.y_mean

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Raw features ``(B, T, N)`` (leg lengths) -> raw targets ``(B, T, 3)`` (leg lengths),
        followed, for a network trained with contacts, by the (left, right) foot contact
        probabilities: ``(B, T, 5)``."""
        y = self.net(self.normalise_x(x))
        if not self.n_contacts:
            return self.denormalise_y(y)
        k = y.shape[-1] - self.n_contacts
        return torch.cat([self.denormalise_y(y[..., :k]), torch.sigmoid(y[..., k:])], dim=-1)


# ----------------------------------------------------------------------------------------
# Checkpoints.

def save_checkpoint(path: str | os.PathLike, network: Network, epoch: int = 0, history: list | None = None,
                    optimizer: torch.optim.Optimizer | None = None, rng: dict | None = None, **extra) -> Path:
    """Write a checkpoint atomically (temporary file + rename, so a crash never leaves half a file).

    Args:
        path: file to write.
        network: its ``arch``, ``config`` and ``state_dict`` are saved.
        epoch: completed epochs.
        history: per-epoch dicts (``train_loss``, ``val_loss``, ``lr``, ``seconds``, ...).
        optimizer: include its state (makes the checkpoint resumable).
        rng: RNG states to restore on resume.
        **extra: further picklable-by-torch entries (plain Python values and tensors).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    net = network.module if hasattr(network, "module") else network
    ckpt = {"arch": net.arch, "config": dict(net.config),
            "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()},
            "epoch": int(epoch), "history": list(history or [])}
    if optimizer is not None:
        ckpt["optimizer"] = optimizer.state_dict()
    if rng is not None:
        ckpt["rng"] = rng
    ckpt.update(extra)
    return atomic_write(path, lambda tmp: torch.save(ckpt, tmp))


def load_checkpoint(path_or_name: str | os.PathLike, map_location="cpu") -> dict:
    """The raw checkpoint dict (see the module docstring) of a file or shipped model name."""
    path = resolve_model_path(path_or_name)
    if path.suffix == ".onnx":
        return checkpoint_from_onnx(path)
    return torch.load(path, map_location=map_location, weights_only=True)


def checkpoint_from_onnx(path: str | os.PathLike) -> dict:
    """The checkpoint dict (``arch``, ``config``, ``state_dict``; no history) of a ``stride export``
    file, so that an ONNX network can start a fine-tune (``stride train --init NET.onnx``).

    The export keeps every weight and normalisation buffer as an initializer under its PyTorch
    name, and the config in the metadata (``stride_config``).  Raises ValueError naming the file
    when it is not a stride export (no config, or a weight the config's network lacks).
    """
    import json

    import onnx
    from onnx import numpy_helper

    model = onnx.load(str(path))
    meta = {p.key: p.value for p in model.metadata_props}
    if "stride_config" not in meta:
        raise ValueError(f"{path}: not a `stride export` file (no stride_config in its metadata)")
    config = json.loads(meta["stride_config"])
    arch = config.pop("arch", "unet")
    wanted = Network(arch, config).state_dict()
    weights = {i.name: torch.from_numpy(numpy_helper.to_array(i).copy()) for i in model.graph.initializer
               if i.name in wanted}
    missing = sorted(set(wanted) - set(weights))
    if missing:
        raise ValueError(f"{path}: the export lacks the weights {missing[:3]} of its {arch} network; "
                         "export it again with `stride export CHECKPOINT`")
    return {"arch": arch, "config": config, "state_dict": weights, "epoch": 0, "history": []}


def load_network(path_or_name: str | os.PathLike, device: str | torch.device = "cpu") -> tuple[Network, dict]:
    """Load a trained network for inference.

    Args:
        path_or_name: a checkpoint file or a shipped model name (``"unet"``, ``"cnn"``, ``"unet-rwi"``).
        device: where to put it.
    Returns:
        ``(network, config)`` with the network in eval mode; ``config`` holds the
        architecture arguments plus ``window``, ``target`` (``"cm"``/``"root"``), ``vertical``
        (``"absolute"``/``"displacement"``), ``subset`` and ``fps``.
    """
    ckpt = load_checkpoint(path_or_name)
    net = Network(ckpt["arch"], ckpt["config"])
    net.load_state_dict(ckpt["state_dict"])
    return net.to(device).eval(), dict(ckpt["config"])


def load_matching(network: Network, path_or_name: str | os.PathLike) -> None:
    """Copy a checkpoint's weights and normalisation into ``network`` (a fine-tune's start).

    Every tensor must match in shape, except the output head, whose matching leading rows are
    copied (a 3-output model starting a 5-output one with contacts: the contact rows keep
    their fresh initialisation).  Raises ValueError naming the first tensor that does not fit.
    """
    ckpt = load_checkpoint(path_or_name)
    if ckpt["arch"] != network.arch:
        raise ValueError(f"{path_or_name}: a {ckpt['arch']} checkpoint cannot start a {network.arch}")
    own = network.state_dict()
    for name, value in ckpt["state_dict"].items():
        if name not in own:
            raise ValueError(f"{path_or_name}: tensor {name} has no counterpart in the new network")
        target = own[name]
        if target.shape == value.shape:
            target.copy_(value)
        elif name.startswith("net.head.") and target.shape[1:] == value.shape[1:] and target.shape[0] > value.shape[0]:
            target[:value.shape[0]].copy_(value)
        else:
            raise ValueError(f"{path_or_name}: tensor {name} has shape {tuple(value.shape)}, the new network "
                             f"needs {tuple(target.shape)}; only the output head may differ")


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def conv_macs(module: nn.Module, window: int = WINDOW) -> int:
    """Multiply-accumulates of all Conv1d layers for one window of T = ``window`` frames,
    counted analytically (``C_in * C_out * kernel * T_out`` per layer; T_out follows the
    u-net's scales).  FLOPs ≈ 2 × MACs."""
    net = module.net if isinstance(module, Network) else module
    total = 0
    if isinstance(net, UNet):
        for s, block in enumerate(net.down):
            total += _double_conv_macs(block, window // 2 ** s)
        total += _double_conv_macs(net.bottleneck, window // 2 ** net.depth)
        for s, block in enumerate(net.up):
            total += _double_conv_macs(block, window // 2 ** s)
        total += _conv_macs(net.head, window)
    else:
        total = sum(_conv_macs(m, window) for m in net.modules() if isinstance(m, nn.Conv1d))
    return total


def _conv_macs(conv: nn.Conv1d, t: int) -> int:
    return conv.in_channels * conv.out_channels * conv.kernel_size[0] * t // conv.groups


def _double_conv_macs(block: _DoubleConv, t: int) -> int:
    return _conv_macs(block.conv1, t) + _conv_macs(block.conv2, t)
