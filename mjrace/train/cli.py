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

    s = sub.add_parser(
        "select-checkpoint",
        help="choose a finished run's best policy on validation races (never the test tracks)",
        description="Race a run's self-play snapshots (from --from-frac of the run on, every "
        "--every-th counted back from the end) and its final policy against --opponent on the "
        "validation tracks; copy the best (most wins, then most laps) to RUN/policy_val_best.zip. "
        "Races go to RUN/selection/races.csv as each candidate ends; a stopped selection resumes.",
    )
    s.add_argument("run", help="training run folder (holds policy.zip, run.json and snapshots/)")
    s.add_argument("--tracks", default="val", help="comma-separated tracks or groups (default: val)")
    s.add_argument("--opponent", default="mcts-lqr")
    s.add_argument("--races", type=int, default=2, help="races per candidate and track (default 2)")
    s.add_argument("--laps", type=int, default=3)
    s.add_argument("--from-frac", type=float, default=0.5, help="first candidate's fraction of the run")
    s.add_argument("--every", type=int, default=2, help="every k-th snapshot, counted back from the end")
    s.add_argument("--workers", type=int, default=1, help="processes racing candidates side by side")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=_select)


def _train(args: argparse.Namespace) -> int:
    from mjrace.train.trainer import train  # lazy: start-up time

    overrides = dict(args.set)
    if args.steps is not None and args.steps < 1:
        raise ConfigError(f"--steps must be >= 1, got {args.steps}")
    summary = train(args.method, steps=args.steps, out=args.out, resume=args.resume,
                    overrides=overrides or None, progress=not args.no_progress)
    print(json.dumps(summary, indent=2))
    return 0


def _select(args: argparse.Namespace) -> int:
    from mjrace.train.selection import SelectionConfig, select_checkpoint  # lazy: start-up time

    cfg = SelectionConfig(tracks=tuple(t for t in args.tracks.split(",") if t), opponent=args.opponent,
                          races_per_track=args.races, laps=args.laps, from_frac=args.from_frac,
                          every=args.every, workers=args.workers)
    summary = select_checkpoint(args.run, cfg, progress=not args.no_progress)
    print(json.dumps({k: summary[k] for k in ("run", "best", "policy")}, indent=2))
    return 0
