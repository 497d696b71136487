"""``mjrace race`` (one race, table, JSON, video) and ``mjrace tournament``."""

from __future__ import annotations

import argparse

from mjrace.errors import MjraceError, UnknownNameError
from mjrace.eval.backends import add_backend_args


def _agents(text: str) -> tuple[str, ...]:
    names = tuple(a.strip() for a in text.split(",") if a.strip())
    if not names:
        raise argparse.ArgumentTypeError("give at least one agent name")
    return names


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "race",
        help="run a head-to-head race and print the results",
        description="Run a race between agents; prints a results table (and JSON / video on request).",
    )
    p.add_argument("--track", default="test-0", help="registry name or TUM CSV file (default: test-0)")
    p.add_argument("--scale", type=float, default=1.0, help="scale factor of a track file")
    p.add_argument("--car", default="h2h", help="vehicle parameter set (default: h2h)")
    p.add_argument("--agents", type=_agents, default=("mcts-lqr", "lqr"),
                   help="comma-separated agent names or policy .zip files (e.g. runs/ours/policy.zip), "
                   "car 0 first (default: mcts-lqr,lqr)")
    p.add_argument("--laps", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--video", default=None, help="write an mp4 of the race here")
    p.add_argument("--camera", choices=("tv", "chase", "overhead"), default="tv")
    p.add_argument("--fps", type=int, default=25)
    p.add_argument("--size", default="640x360", help="video frame size WxH")
    p.add_argument("--json", default=None, help="write the results as JSON here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_race)

    t = sub.add_parser(
        "tournament",
        help="round-robin races between agents with the paper's metrics (resumable)",
        description="Every pair of agents races N times per track; results are appended as they "
        "come to OUT/races.jsonl and summarised in OUT/summary.md. Re-running with the same OUT "
        "resumes.",
    )
    t.add_argument("--agents", type=_agents, default=("mcts-lqr", "lqr", "pure-pursuit"),
                   help="comma-separated agent names or policy .zip files")
    t.add_argument("--tracks", type=_agents, default=("test-0", "test-1"),
                   help="comma-separated tracks (default: test-0,test-1)")
    t.add_argument("--races", type=int, default=20, help="races per pair and track (default 20)")
    t.add_argument("--laps", type=int, default=3)
    t.add_argument("--car", default="h2h")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", required=True, help="output folder (resumes if it holds races)")
    add_backend_args(t, "processes racing side by side (local backend; default 1)")
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(func=_tournament)


def _check_agents(agents) -> None:
    """UnknownNameError naming every agent that is neither registered nor a policy file."""
    from mjrace.control.agent import agent_names, is_agent

    unknown = [a for a in agents if not is_agent(a)]
    if unknown:
        raise UnknownNameError(f"unknown agent(s) {unknown}; valid agents: "
                               f"{', '.join(agent_names())}, or a policy .zip file")


def _race(args: argparse.Namespace) -> int:
    from mjrace.envs import assets
    from mjrace.eval.race_runner import (
        RaceSetup,
        VideoConfig,
        check_video_path,
        format_table,
        run_race,
        write_json_atomic,
    )

    _check_agents(args.agents)
    if args.laps < 1:
        raise MjraceError(f"--laps must be >= 1, got {args.laps}")
    assets.car(args.car)  # fail early on an unknown car
    assets.track(args.track, args.scale)  # ... or track
    video_cfg = None
    if args.video is not None:
        check_video_path(args.video)
        try:
            w, h = (int(v) for v in args.size.lower().split("x"))
        except ValueError:
            raise MjraceError(f"--size must look like 640x360, got {args.size!r}") from None
        video_cfg = VideoConfig(width=w, height=h, fps=args.fps, camera=args.camera)
    if args.json is not None:
        from pathlib import Path

        parent = Path(args.json).parent
        if not parent.exists():
            raise MjraceError(f"JSON folder {str(parent)!r} does not exist")
    setup = RaceSetup(track=args.track, scale=args.scale, car=args.car, agents=args.agents,
                      laps=args.laps, seed=args.seed)
    result = run_race(setup, video=args.video, video_config=video_cfg, progress=not args.no_progress)
    print(format_table(result))
    if args.video:
        print(f"video: {args.video}")
    if args.json:
        write_json_atomic(args.json, result)
        print(f"results: {args.json}")
    return 0


def _tournament(args: argparse.Namespace) -> int:
    from mjrace.envs import assets
    from mjrace.eval.backends import backend_config, make_backend, report_failures
    from mjrace.eval.tournament import TournamentConfig, format_summary, run_tournament

    _check_agents(args.agents)
    if len(args.agents) < 2:
        raise MjraceError("a tournament needs at least two agents")
    if args.races < 1 or args.laps < 1:
        raise MjraceError("--races and --laps must be >= 1")
    assets.car(args.car)
    for tr in args.tracks:
        assets.track(tr)
    bcfg = backend_config(args)
    cfg = TournamentConfig(agents=args.agents, tracks=args.tracks, races_per_pair=args.races,
                           laps=args.laps, car=args.car, seed=args.seed, workers=bcfg.workers or 1)
    with make_backend(bcfg) as backend:
        summary = run_tournament(cfg, args.out, progress=not args.no_progress, backend=backend)
    print(format_summary(summary))
    print(f"results: {args.out}/races.jsonl, {args.out}/summary.md")
    report_failures("race(s)", summary["failed_races"], "run the same command again to race them")
    return 1 if summary["failed_races"] else 0
