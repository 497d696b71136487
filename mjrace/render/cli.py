"""``mjrace view``: drive a race yourself in MuJoCo's interactive viewer."""

from __future__ import annotations

import argparse

from mjrace.errors import MjraceError


def register(sub: argparse._SubParsersAction) -> None:
    from mjrace.eval.cli import _agents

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


def _view(args: argparse.Namespace) -> int:
    from mjrace.render.viewer import HUMAN, ViewerConfig, check_display, run_viewer

    check_display()  # before anything slow: no desktop, no race
    from mjrace.envs import assets
    from mjrace.eval.cli import _check_agents
    from mjrace.eval.race_runner import RaceSetup, format_table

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
