"""``mjrace race`` (one race, table, JSON, video, plot), ``mjrace tournament``, ``mjrace
robustness`` (agents alone and in pairs over a track set) and ``mjrace view`` (a race you drive
in MuJoCo's viewer)."""

from __future__ import annotations

import argparse
import itertools
from pathlib import Path

from mjrace.errors import MjraceError, UnknownNameError
from mjrace.eval.backends import add_backend_args


def _agents(text: str) -> tuple[str, ...]:
    names = tuple(a.strip() for a in text.split(",") if a.strip())
    if not names:
        raise argparse.ArgumentTypeError("give at least one agent name")
    return names


def _agent_list(text: str) -> tuple[str, ...]:
    return () if text.strip() == "none" else _agents(text)


def _pairs(text: str) -> tuple[tuple[str, str], ...] | str:
    if text.strip() == "all":
        return "all"
    pairs = []
    for item in text.split(","):
        a, sep, b = item.strip().partition(":")
        if not sep or not a.strip() or not b.strip() or ":" in b:
            raise argparse.ArgumentTypeError(f"{item.strip()!r} is not a pair car0:car1 (e.g. mcts-lqr:lqr)")
        pairs.append((a.strip(), b.strip()))
    return tuple(pairs)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "race",
        help="run a head-to-head race and print the results",
        description="Run a race between agents; prints a results table (and JSON / video on request).",
    )
    p.add_argument("--track", default="test-0", help="registry name or TUM CSV file (default: test-0)")
    p.add_argument("--scale", type=float, default=1.0, help="scale factor of a track file")
    p.add_argument("--car", default="h2h", help="vehicle parameter set (default: h2h)")
    p.add_argument("--agents", type=_agents, default=("ours", "mcts-lqr"),
                   help="comma-separated agent names or policy .zip files (e.g. runs/ours/policy.zip), "
                   "car 0 first (default: ours,mcts-lqr: the paper's system against its classical "
                   "baseline)")
    p.add_argument("--laps", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--start-side", choices=("left", "right"), default=None,
                   help="car 0's grid slot (default: drawn from --seed)")
    p.add_argument("--video", default=None, help="write an mp4 of the race here")
    p.add_argument("--camera", choices=("tv", "chase", "overhead"), default="tv")
    p.add_argument("--fps", type=int, default=25)
    p.add_argument("--size", default="640x360", help="video frame size WxH")
    p.add_argument("--json", default=None, help="write the results as JSON here")
    p.add_argument("--plot", default=None, help="write a PNG of the race here: each car's path "
                   "coloured by speed, collisions and overtakes marked, speeds and lap times")
    p.add_argument("--trace", default=None, help="write every control step of every car here as "
                   "CSV: t, car, agent, x, y, z, yaw, vx, vy, omega, throttle, steering, progress_m, "
                   "s_m, lap")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_race)

    t = sub.add_parser(
        "tournament",
        help="round-robin races between agents with the paper's metrics (resumable)",
        description="Every pair of agents races N times per track; results are appended as they "
        "come to OUT/races.jsonl and summarised in OUT/summary.md. Re-running with the same OUT "
        "resumes.",
    )
    t.add_argument("--agents", type=_agents, default=("ours", "ours-no-cbf", "thakkar", "e2e", "mcts-lqr"),
                   help="comma-separated agent names or policy .zip files (default: the paper's five "
                   "methods)")
    t.add_argument("--tracks", type=_agents, default=("test-0", "test-1"),
                   help="comma-separated tracks or track sets, as mjrace robustness takes them (names, "
                   "groups such as test, TUM files, dir:PATH, generated:N:seed=S; generated tracks are "
                   "written to OUT/tracks) (default: test-0,test-1)")
    t.add_argument("--races", type=int, default=20, help="races per pair and track (default 20)")
    t.add_argument("--pairs", choices=("agents", "methods"), default="agents",
                   help="agents: every pair of agents races; methods: agents named <method>-seed<k> "
                   "are one method, every pair of methods races, its races going through the "
                   "methods' seed combinations (default agents)")
    t.add_argument("--races-over-set", action="store_true",
                   help="--races per pair over the whole track set (one start per track in turn) "
                   "instead of per track")
    t.add_argument("--laps", type=int, default=3)
    t.add_argument("--car", default="h2h")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", required=True, help="output folder (resumes if it holds races)")
    add_backend_args(t, "processes racing side by side (local backend; default 1)")
    t.add_argument("--no-progress", action="store_true")
    t.set_defaults(func=_tournament)

    r = sub.add_parser(
        "robustness",
        help="drive agents alone and in pairs over a track set; finished, contacts, lap ratio "
        "(resumable)",
        description="Every agent of --agents drives --laps laps alone from the grid on every track "
        "of --tracks (the best lap, a flying one from 2 laps on, is compared with the racing "
        "line's lap-time estimate), and every pair of --pairs races --pair-races times --pair-laps "
        "laps (car 0 starting left, then right). Prints per track and agent: verdict against the "
        "targets, wall and rear-end contacts, best lap over the racing line, end reasons; then the "
        "totals. Races are appended to OUT/races.jsonl as they end (re-running with the same OUT "
        "resumes); OUT/summary.json, OUT/summary.csv and OUT/summary.md hold the summary.",
    )
    r.add_argument("--agents", type=_agent_list, default=("lqr", "mcts-lqr", "pure-pursuit"),
                   help="agents alone, comma-separated; 'none' for no races alone "
                   "(default: lqr,mcts-lqr,pure-pursuit)")
    r.add_argument("--pairs", type=_pairs, default=(("mcts-lqr", "lqr"),),
                   help="pairs as car0:car1, comma-separated, or 'all' (every pair of --agents) "
                   "(default: mcts-lqr:lqr)")
    r.add_argument("--no-pairs", action="store_true", help="no pair races")
    r.add_argument("--tracks", default="shipped",
                   help="track set: shipped | generated:N[:seed=S] | dir:FOLDER | registry "
                   "names, groups or CSV files, comma-separated (default: shipped)")
    r.add_argument("--scale", type=float, default=1.0, help="scale factor of the file tracks")
    r.add_argument("--car", default="h2h", help="vehicle parameter set (default: h2h)")
    r.add_argument("--laps", type=int, default=2, help="laps alone, from the grid (default 2)")
    r.add_argument("--pair-laps", type=int, default=3, help="laps of a pair race (default 3)")
    r.add_argument("--pair-races", type=int, default=2,
                   help="races per pair and track, start sides alternating (default 2)")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--out", required=True, help="output folder (resumes if it holds races)")
    r.add_argument("--workers", type=int, default=1, help="processes racing side by side (default 1)")
    r.add_argument("--no-progress", action="store_true")
    r.set_defaults(func=_robustness)

    p = sub.add_parser(
        "view",
        help="drive car 0 with the arrow keys against an agent in MuJoCo's viewer (needs a desktop)",
        description="Open MuJoCo's interactive viewer on a race and step it in real time. The agent "
        "'human' is you: Up raises the throttle (latched), Down cuts it and then brakes, Left/Right "
        "steer (each press adds steering that returns to straight by itself). Lap times and "
        "standings are shown on screen; close the window to quit. Without a display it exits with "
        "status 2 (record a video with mjrace race --video instead).",
    )
    p.add_argument("--track", default="test-0", help="registry name or TUM CSV file (default: test-0)")
    p.add_argument("--scale", type=float, default=1.0, help="scale factor of a track file")
    p.add_argument("--car", default="h2h", help="vehicle parameter set (default: h2h)")
    p.add_argument("--agents", type=_agents, default=("human", "mcts-lqr"),
                   help="comma-separated agents, car 0 first; 'human' is the keyboard "
                   "(default: human,mcts-lqr)")
    p.add_argument("--laps", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--realtime", type=float, default=1.0,
                   help="race seconds per second of wall time (default 1: real time)")
    p.add_argument("--max-time", type=float, default=None,
                   help="close the viewer after this many seconds of race time (default: when the "
                   "window is closed)")
    p.add_argument("--ui", action="store_true", help="show MuJoCo's side panels")
    p.set_defaults(func=_view)


def _check_agents(agents) -> None:
    """UnknownNameError naming every agent that is neither registered nor a policy file."""
    from mjrace.agents import agent_names, is_agent  # lazy: start-up time

    unknown = [a for a in agents if not is_agent(a)]
    if unknown:
        raise UnknownNameError(f"unknown agent(s) {unknown}; valid agents: "
                               f"{', '.join(agent_names())}, or a policy .zip file")


def _race(args: argparse.Namespace) -> int:
    from mjrace.eval.race_runner import (  # lazy: start-up time
        RaceSetup,
        VideoConfig,
        check_output_path,
        check_video_path,
        format_table,
        run_race,
        write_json_atomic,
    )
    from mjrace.task import assets  # lazy: start-up time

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
        check_output_path(args.json, None, "JSON")
    if args.trace is not None:
        check_output_path(args.trace, ".csv", "trace")
    trace = None
    if args.plot is not None or args.trace is not None:
        from mjrace.eval.race_plot import check_png_path  # lazy: start-up time
        from mjrace.eval.trace import RaceTrace  # lazy: start-up time

        if args.plot is not None:
            check_png_path(args.plot)
        trace = RaceTrace()
    setup = RaceSetup(track=args.track, scale=args.scale, car=args.car, agents=args.agents,
                      laps=args.laps, seed=args.seed, start_side=args.start_side)
    result = run_race(setup, video=args.video, video_config=video_cfg, progress=not args.no_progress,
                      trace=trace)
    print(format_table(result))
    if args.video:
        print(f"video: {args.video}")
    if trace is not None and args.plot is not None:
        from mjrace.eval.race_plot import plot_race  # lazy: start-up time

        plot_race(trace, args.plot)
        print(f"plot: {args.plot}")
    if trace is not None and args.trace is not None:
        trace.write_csv(args.trace)
        print(f"trace: {args.trace}")
    if args.json:
        write_json_atomic(args.json, result)
        print(f"results: {args.json}")
    return 0


def _tournament(args: argparse.Namespace) -> int:
    from mjrace.eval.backends import (  # lazy: start-up time
        backend_config,
        make_backend,
        report_failures,
    )
    from mjrace.eval.tournament import (  # lazy: start-up time
        TournamentConfig,
        format_summary,
        resolve_tracks,
        run_tournament,
    )
    from mjrace.task import assets  # lazy: start-up time

    _check_agents(args.agents)
    if len(args.agents) < 2:
        raise MjraceError("a tournament needs at least two agents")
    if args.races < 1 or args.laps < 1:
        raise MjraceError("--races and --laps must be >= 1")
    assets.car(args.car)
    tracks = resolve_tracks(args.tracks, Path(args.out) / "tracks")
    bcfg = backend_config(args)
    cfg = TournamentConfig(agents=args.agents, tracks=tracks, races_per_pair=args.races,
                           laps=args.laps, car=args.car, seed=args.seed, workers=bcfg.workers or 1,
                           pairs=args.pairs, per_track=not args.races_over_set)
    with make_backend(bcfg) as backend:
        summary = run_tournament(cfg, args.out, progress=not args.no_progress, backend=backend)
    print(format_summary(summary))
    print(f"results: {args.out}/races.jsonl, {args.out}/summary.md")
    report_failures("race(s)", summary["failed_races"], "run the same command again to race them")
    return 1 if summary["failed_races"] else 0


def _robustness(args: argparse.Namespace) -> int:
    from mjrace.eval.robustness import RobustnessConfig, run_robustness  # lazy: start-up time
    from mjrace.eval.robustness_report import format_report  # lazy: start-up time
    from mjrace.task import assets  # lazy: start-up time

    pairs = () if args.no_pairs else args.pairs
    if pairs == "all":
        pairs = tuple(itertools.combinations(args.agents, 2))
        if not pairs:
            raise MjraceError("--pairs all needs at least two --agents")
    _check_agents(list(args.agents) + [a for p in pairs for a in p])
    for key in ("laps", "pair_laps", "pair_races", "workers"):
        if getattr(args, key) < 1:
            raise MjraceError(f"--{key.replace('_', '-')} must be >= 1, got {getattr(args, key)}")
    assets.car(args.car)  # fail early on an unknown car
    cfg = RobustnessConfig(agents=args.agents, pairs=pairs, tracks=args.tracks, scale=args.scale,
                           car=args.car, laps=args.laps, pair_laps=args.pair_laps,
                           pair_races=args.pair_races, seed=args.seed)
    summary = run_robustness(cfg, args.out, progress=not args.no_progress, workers=args.workers)
    print(format_report(summary))
    print(f"results: {args.out}/races.jsonl, {args.out}/summary.json, {args.out}/summary.csv")
    return 0


def _view(args: argparse.Namespace) -> int:
    from mjrace.eval.viewer import (  # lazy: start-up time
        HUMAN,
        ViewerConfig,
        check_display,
        run_viewer,
    )

    check_display()  # before anything slow: no desktop, no race
    from mjrace.eval.race_runner import RaceSetup, format_table  # lazy: start-up time
    from mjrace.task import assets  # lazy: start-up time

    _check_agents([a for a in args.agents if a != HUMAN])
    if args.laps < 1:
        raise MjraceError(f"--laps must be >= 1, got {args.laps}")
    assets.car(args.car)
    assets.track(args.track, args.scale)
    cfg = ViewerConfig(realtime=args.realtime, max_time_s=args.max_time, show_ui=args.ui)
    setup = RaceSetup(track=args.track, scale=args.scale, car=args.car, agents=args.agents,
                      laps=args.laps, seed=args.seed)
    result = run_viewer(setup, cfg)
    print(format_table(result))
    v = result["viewer"]
    rate = v["race_time_s"] / v["wall_time_s"] if v["wall_time_s"] > 0 else float("nan")
    print(f"viewer: {v['race_time_s']:.1f} s of race in {v['wall_time_s']:.1f} s ({rate:.2f}x real time)")
    return 0
