"""``mjrace train``: train a method's PPO policy (progress bar, TensorBoard, checkpoints, resume)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import yaml

from mjrace.errors import ConfigError
from mjrace.eval.backends import add_backend_args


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
    add_backend_args(s, "processes racing candidates side by side (local backend; default 1)")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=_select)

    _register_sweep(sub)


def _list(text: str) -> tuple[str, ...]:
    items = tuple(t.strip() for t in text.split(",") if t.strip())
    if not items:
        raise argparse.ArgumentTypeError("give at least one comma-separated item")
    return items


def _seeds(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(t) for t in _list(text))
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be comma-separated integers, got {text!r}") from None


def _register_sweep(sub: argparse._SubParsersAction) -> None:
    w = sub.add_parser(
        "sweep",
        help="one training run per method and seed (resumable), then checkpoint selection and a tournament",
        description="Train every (method, seed) into OUT/<method>-seed<k>/ on this machine or on Ray; "
        "--resume continues every unfinished run from its last checkpoint. --select then chooses each "
        "run's checkpoint on the validation tracks, --tournament races the chosen policies (and "
        "--tournament-agents) on the test tracks into OUT/tournament/.",
    )
    w.add_argument("--methods", type=_list, required=True, help="comma-separated method names or YAML files")
    w.add_argument("--seeds", type=_seeds, default=(0,), help="comma-separated training seeds (default 0)")
    w.add_argument("--steps", type=int, default=None, help="total steps of every run (default: each config's)")
    w.add_argument("--out", required=True, help="sweep folder (on Ray: a path every node sees)")
    w.add_argument("--resume", action="store_true", help="continue the sweep in --out")
    w.add_argument("--set", type=_set, action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key of every run (repeatable), as in mjrace train")
    w.add_argument("--cpus-per-run", type=float, default=None,
                   help="CPU cores a run declares (default: training.n_envs for subproc envs, else 1)")
    w.add_argument("--select", action="store_true", help="choose each run's checkpoint on the validation tracks")
    w.add_argument("--select-tracks", type=_list, default=("val",), help="selection tracks or groups (default val)")
    w.add_argument("--select-opponent", default="mcts-lqr", help="selection opponent (default mcts-lqr)")
    w.add_argument("--select-races", type=int, default=2, help="selection races per candidate and track (default 2)")
    w.add_argument("--select-from-frac", type=float, default=0.5, help="first candidate's fraction of a run (default 0.5)")
    w.add_argument("--select-every", type=int, default=2, help="every k-th snapshot, counted back from the end (default 2)")
    w.add_argument("--tournament", action="store_true", help="race the runs' (chosen) policies in a tournament")
    w.add_argument("--tournament-agents", type=_list, default=(),
                   help="further agents of the tournament, comma-separated (e.g. mcts-lqr)")
    w.add_argument("--tournament-tracks", type=_list, default=("test-0", "test-1"),
                   help="tournament tracks or track sets (as mjrace tournament --tracks, e.g. "
                   "generated:8:seed=60000) (default test-0,test-1)")
    w.add_argument("--tournament-races", type=int, default=20, help="tournament races per pair and track (default 20)")
    w.add_argument("--tournament-pairs", choices=("agents", "methods"), default="agents",
                   help="agents: every pair of runs races; methods: every pair of methods, its races "
                   "going through the methods' seeds (as mjrace tournament --pairs)")
    w.add_argument("--tournament-out", default="tournament",
                   help="the tournament's folder inside OUT (default tournament; e.g. tournament-fresh "
                   "for a second track set)")
    w.add_argument("--tournament-races-over-set", action="store_true",
                   help="--tournament-races per pair over the whole track set instead of per track")
    w.add_argument("--laps", type=int, default=3, help="laps of the selection and tournament races (default 3)")
    add_backend_args(w, "local backend: runs side by side (default: as many as the cores allow)")
    w.add_argument("--no-progress", action="store_true", help="no progress bars")
    w.set_defaults(func=_sweep)


def _sweep(args: argparse.Namespace) -> int:
    from mjrace.eval.backends import backend_config, make_backend, report_failures
    from mjrace.eval.tournament import TournamentConfig, resolve_tracks
    from mjrace.train.selection import SelectionConfig
    from mjrace.train.sweep import SweepConfig, run_sweep

    if args.select_races < 1 or args.tournament_races < 1 or args.laps < 1:
        raise ConfigError("--select-races, --tournament-races and --laps must be >= 1")
    tracks: tuple[str, ...] = ()
    if args.tournament:
        from mjrace.eval.cli import _check_agents

        _check_agents(args.tournament_agents)
        tracks = resolve_tracks(args.tournament_tracks, Path(args.out) / args.tournament_out / "tracks")
    bcfg = backend_config(args)
    select = (SelectionConfig(tracks=args.select_tracks, opponent=args.select_opponent,
                              races_per_track=args.select_races, laps=args.laps, from_frac=args.select_from_frac,
                              every=args.select_every) if args.select else None)
    tournament = (TournamentConfig(agents=args.tournament_agents, tracks=tracks,
                                   races_per_pair=args.tournament_races, laps=args.laps,
                                   pairs=args.tournament_pairs, per_track=not args.tournament_races_over_set)
                  if args.tournament else None)
    cfg = SweepConfig(methods=args.methods, seeds=args.seeds, steps=args.steps, overrides=dict(args.set),
                      cpus_per_run=args.cpus_per_run, select=select, tournament=tournament,
                      tournament_out=args.tournament_out)
    with make_backend(bcfg, default_workers=None) as backend:
        summary = run_sweep(cfg, args.out, resume=args.resume, backend=backend, progress=not args.no_progress)
    print(json.dumps(summary, indent=2))
    report_failures("run(s)", summary["failed_runs"],
                    "run the same command with --resume to continue them from their last checkpoints")
    failed_races = summary.get("tournament", {}).get("failed_races", [])
    report_failures("tournament race(s)", failed_races, "run the same command with --resume to race them")
    return 1 if summary["failed_runs"] or failed_races else 0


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
    from mjrace.eval.backends import backend_config, make_backend  # lazy: start-up time
    from mjrace.train.selection import SelectionConfig, select_checkpoint  # lazy: start-up time

    bcfg = backend_config(args)
    cfg = SelectionConfig(tracks=tuple(t for t in args.tracks.split(",") if t), opponent=args.opponent,
                          races_per_track=args.races, laps=args.laps, from_frac=args.from_frac,
                          every=args.every, workers=bcfg.workers or 1)
    with make_backend(bcfg) as backend:
        summary = select_checkpoint(args.run, cfg, progress=not args.no_progress, backend=backend)
    print(json.dumps({k: summary[k] for k in ("run", "best", "policy")}, indent=2))
    return 0
