"""``mjrace raceline FILE.csv``: compute a racing line, print its figures as JSON."""

from __future__ import annotations

import argparse
import json

from mjrace.errors import ConfigError

#: Car used for the width and the g-g-v when neither --car nor --width/--ggv say otherwise.
DEFAULT_CAR = "h2h"


def _parse_ggv(text: str):
    from mjrace.raceline.ggv import GGV  # lazy: start-up time

    try:
        a_lat, a_long = (float(x) for x in text.split(","))
    except ValueError:
        raise ConfigError(f"--ggv expects A_LAT,A_LONG (two numbers), got {text!r}") from None
    return GGV.flat(a_lat, a_long)


def cmd_raceline(args: argparse.Namespace) -> int:
    from mjrace.raceline.config import RacelineConfig  # lazy: start-up time
    from mjrace.raceline.ggv import GGV  # lazy: start-up time
    from mjrace.raceline.raceline import compute_raceline, resolve_car  # lazy: start-up time
    from mjrace.tracks.registry import load_track  # lazy: start-up time

    if args.out_step is not None and not args.out_step >= 0:
        raise ConfigError(f"--out-step must be >= 0 (0: the solver's samples), got {args.out_step}")
    track = load_track(args.track, scale=args.scale)
    # The car gives the default width and the default g-g-v; an explicit --ggv without --car
    # is a pure friction limit (no top speed from a car).
    car = resolve_car(args.car) if args.car else None
    ggv = _parse_ggv(args.ggv) if args.ggv else None
    if ggv is not None and car is not None:
        ggv = GGV.flat(float(ggv.a_lat[0]), float(ggv.a_accel[0]), v_max=GGV.from_car(car).v_max)
    if car is None and (args.width is None or ggv is None):
        car = resolve_car(DEFAULT_CAR)
    cfg = RacelineConfig(min_time=not args.no_min_time)
    line = compute_raceline(track, width=args.width, car=car, ggv=ggv, config=cfg)
    out = {"track": track.name, **line.summary(), "ggv": line.ggv.source if line.ggv else None}
    if args.out:
        from mjrace.raceline.line import OUT_STEP_M  # lazy: start-up time

        step = OUT_STEP_M if args.out_step is None else (args.out_step if args.out_step > 0 else None)
        out["out"] = str(line.to_tum(args.out, step_m=step))
    if args.png:
        from mjrace.raceline.plot import plot_raceline  # lazy: start-up time

        out["png"] = str(plot_raceline(track, line, args.png))
    print(json.dumps(out, indent=2))
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "raceline", help="minimum-curvature racing line, speed profile and lap time"
    )
    p.add_argument("track", help="TUM CSV path or registry track name")
    p.add_argument("--scale", type=float, default=1.0, help="scale factor of the track")
    p.add_argument(
        "--car", default=None, help=f"car name (width and g-g-v); default {DEFAULT_CAR}"
    )
    p.add_argument(
        "--width", type=float, default=None,
        help="total width kept clear (m); default the car's width plus a margin",
    )
    p.add_argument("--ggv", default=None, help="flat g-g limit A_LAT,A_LONG in m/s^2")
    p.add_argument("--out", default=None, help="write the line as a TUM trajectory CSV")
    p.add_argument("--out-step", type=float, default=None,
                   help="the written points are at most this far apart along the line (m; 0: the "
                        "solver's samples; default mjrace.raceline.line.OUT_STEP_M, 1 m)")
    p.add_argument("--png", default=None, help="save a plot of the line")
    p.add_argument("--no-min-time", action="store_true", help="skip the minimum-time refinement")
    p.set_defaults(func=cmd_raceline)
