"""The command line of :mod:`stride.live`: ``stride relay`` (:class:`~stride.live.relay.VMCRelay`)
and ``stride replay`` (:class:`~stride.live.replay.VMCReplayer`)."""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from stride.live.relay import DEFAULT_IDLE_FLUSH, DEFAULT_MAX_GAP, VMCRelay
from stride.live.replay import VMCReplayer
from stride.live.vmc import DEFAULT_FORWARD, DEFAULT_LISTEN
from stride.nn.files import DEFAULT_MODEL
from stride.prediction.streaming import DEFAULT_DELAY, DEFAULT_STRIDE

__all__ = ["register_cli", "run_relay", "run_replay"]


def register_cli(sub) -> None:
    """Add the ``relay`` and ``replay`` sub-commands to the ``argparse`` sub-parsers ``sub``."""
    _add_relay(sub)
    _add_replay(sub)


def _add_relay(sub) -> None:
    p = sub.add_parser("relay", help="add stride's global position to a live VMC (OSC) stream")
    p.add_argument("--listen", default=DEFAULT_LISTEN, help=f"HOST:PORT to receive on (default {DEFAULT_LISTEN})")
    p.add_argument("--forward", default=DEFAULT_FORWARD, help=f"HOST:PORT to send to (default {DEFAULT_FORWARD})")
    p.add_argument("--model", default=DEFAULT_MODEL,
                   help=f"shipped model (unet, cnn, unet-rwi, unet-sources; default {DEFAULT_MODEL}) or checkpoint path")
    p.add_argument("--delay", type=int, default=DEFAULT_DELAY,
                   help=f"frames (100 Hz) each frame is held back for a better estimate (default {DEFAULT_DELAY})")
    p.add_argument("--method", choices=("fusion", "unet"), default=None,
                   help="fusion (default with the shipped u-nets: the network blended with the feet, live) or unet")
    p.add_argument("--stride", type=int, default=None,
                   help=f"frames between network windows (default {DEFAULT_STRIDE}, at most delay + 1)")
    p.add_argument("--status-every", type=float, default=1.0, help="seconds between status lines (0: none)")
    p.add_argument("--max-gap", type=int, default=DEFAULT_MAX_GAP,
                   help=f"reset after a hole longer than this many frames (default {DEFAULT_MAX_GAP})")
    p.add_argument("--reorder", type=int, default=0, help="frames of reordering buffer (default 0)")
    p.add_argument("--idle-flush", type=float, default=DEFAULT_IDLE_FLUSH,
                   help=f"seconds of silence that end a stream (default {DEFAULT_IDLE_FLUSH})")
    p.add_argument("--leg", type=float, help="leg length in cm (default: measured on the first frame)")
    p.add_argument("--speed-scale", type=float, default=1.0,
                   help="multiply every horizontal root step by this: the factor `stride calibrate` fits for a rig")
    p.add_argument("--plant-feet", action=argparse.BooleanOptionalAction, default=True,
                   help="hold each supporting foot still by turning the leg bones (default); "
                        "--no-plant-feet changes only the root")
    p.add_argument("--allow-remote", action="store_true", help="allow a non-loopback --listen address")
    p.add_argument("-v", "--verbose", action="store_true", help="log every event")
    p.set_defaults(func=run_relay)


def run_relay(args) -> int:
    """``stride relay``: serve until Ctrl-C or SIGTERM, then print the final status line."""
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")
    relay = VMCRelay(args.listen, args.forward, args.model, args.delay, max_gap=args.max_gap,
                     reorder=args.reorder, idle_flush=args.idle_flush, leg=args.leg,
                     status_every=args.status_every or None, allow_remote=args.allow_remote,
                     stride=args.stride, method=args.method, speed_scale=args.speed_scale,
                     plant_feet=args.plant_feet)
    h, port = relay.listen_address
    print(f"stride relay: listening on {h}:{port}, forwarding to {args.forward}, delay {relay.delay} frames "
          f"({relay.delay / relay.fps * 1e3:.0f} ms held back), feet {'planted' if args.plant_feet else 'as sent'}; "
          "Ctrl-C to stop", file=sys.stderr)
    import signal

    try:  # `kill` / a service manager: stop cleanly, forwarding what is held
        signal.signal(signal.SIGTERM, lambda *_: relay.stop())
    except ValueError:  # pragma: no cover - not the main thread
        pass
    try:
        relay.serve_forever()  # forwards what it holds and closes on the way out
    except KeyboardInterrupt:
        pass
    print(relay.status_line(), file=sys.stderr)
    return 0


def _add_replay(sub) -> None:
    r = sub.add_parser("replay", help="send a motion file (BVH, FBX, glTF) as a live VMC stream")
    r.add_argument("clip", help="motion file (BVH, FBX or glTF)")
    r.add_argument("--to", default=DEFAULT_LISTEN, help=f"HOST:PORT to send to (default {DEFAULT_LISTEN})")
    r.add_argument("--rate", type=float, default=100.0, help="frames per second (default 100)")
    r.add_argument("--strip-root", action="store_true", help="send the root position as zeros (pose only)")
    r.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    r.add_argument("--mapping", help="joint mapping file (TOML/JSON) for unknown rigs")
    r.set_defaults(func=run_replay)


def run_replay(args) -> int:
    """``stride replay``: send the clip in real time (until Ctrl-C with ``--loop``)."""
    if not Path(args.clip).is_file():
        raise FileNotFoundError(f"{args.clip}: no such file")
    rep = VMCReplayer(args.clip, args.to, rate=args.rate, strip_root=args.strip_root, loop=args.loop,
                      mapping=args.mapping)
    print(f"stride replay: {rep.clip.name}, {rep.n_frames} frames at {rep.rate:g} Hz to "
          f"{rep.to[0]}:{rep.to[1]}{' (root stripped)' if rep.strip_root else ''}", file=sys.stderr)
    try:
        n = rep.run()
    except KeyboardInterrupt:
        n = rep.sent
    print(f"stride replay: sent {n} frames", file=sys.stderr)
    rep.close()
    return 0
