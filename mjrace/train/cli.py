"""``mjrace train``: train a method's PPO policy (progress bar, TensorBoard, checkpoints, resume)."""

from __future__ import annotations

import argparse
import json

import yaml

from mjrace.errors import ConfigError


def _set(text: str) -> tuple[str, object]:
    if "=" not in text:
        raise argparse.ArgumentTypeError(f"--set needs KEY=VALUE, got {text!r}")
    key, value = text.split("=", 1)
    return key.strip(), yaml.safe_load(value)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train a PPO policy of one method (ours, ours-no-cbf, thakkar, e2e)",
        description="Train a method's PPO low-level controller with its curriculum. Checkpoints "
        "(with normalisation statistics) go to --out every training.checkpoint_every steps; "
        "--resume continues a stopped run from its last checkpoint.",
    )
    p.add_argument("--method", required=True, help="method name (a shipped config) or a YAML file")
    p.add_argument("--steps", type=int, default=None, help="total training steps (default: the config's)")
    p.add_argument("--out", default=None, help="run folder (default: runs/<method>)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint")
    p.add_argument("--set", type=_set, action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set training.n_envs=4 (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_train)


def _train(args: argparse.Namespace) -> int:
    from mjrace.train.trainer import train

    overrides = dict(args.set)
    if args.steps is not None and args.steps < 1:
        raise ConfigError(f"--steps must be >= 1, got {args.steps}")
    summary = train(args.method, steps=args.steps, out=args.out, resume=args.resume,
                    overrides=overrides or None, progress=not args.no_progress)
    print(json.dumps(summary, indent=2))
    return 0
