"""``mjrace track ...``: generate, check, export, plot and list tracks.

A TRACK argument is a TUM CSV path or a registry name (``mjrace track list``).
"""

from __future__ import annotations

import argparse
import json
import math


def _load(args):
    from mjrace.tracks.registry import load_track  # lazy: start-up time

    return load_track(args.track, scale=args.scale, bridges=not getattr(args, "no_bridges", False))


def _summary(track) -> dict:
    import numpy as np

    from mjrace.tracks.generator import profile_grade  # lazy: start-up time

    s = track.sample(0.5)
    w = track.width_left(s) + track.width_right(s)
    return {
        "name": track.name,
        "length_m": round(float(track.length), 3),
        "min_radius_m": round(float(track.min_radius()), 3),
        "min_width_m": round(float(np.min(w)), 3),
        "max_width_m": round(float(np.max(w)), 3),
        "direction": track.direction,
        "n_points": int(len(track.points)),
        "has_elevation": bool(track.has_elevation),
        "has_banking": bool(track.has_banking),
        "elevation_range_m": [round(float(np.min(track.elevation(s))), 3), round(float(np.max(track.elevation(s))), 3)],
        "max_grade": round(profile_grade(track.elevation(s), float(track.length)), 4),
        "max_bank_deg": round(float(np.degrees(np.max(np.abs(track.banking(s))))), 3),
        "valid": True,
    }


def cmd_generate(args) -> int:
    from mjrace.tracks.generator import GeneratorConfig, generate_track  # lazy: start-up time
    from mjrace.tracks.io import write_tum  # lazy: start-up time

    cfg = GeneratorConfig(elevation_amplitude_m=args.elevation, max_grade=args.max_grade,
                          bank_max_rad=math.radians(args.banking))  # fmt: skip
    track = generate_track(args.seed, args.direction, args.turns, config=cfg)
    write_tum(track, args.out)
    if args.png:
        from mjrace.tracks.plot import save_track_png  # lazy: start-up time

        save_track_png(track, args.png)
    out = _summary(track) | {"out": str(args.out)}
    print(json.dumps(out, indent=2))
    return 0


def cmd_check(args) -> int:
    from mjrace.tracks.validate import validate_track  # lazy: start-up time

    track = _load(args)
    if not str(args.track).lower().endswith(".csv"):
        validate_track(track)  # files are validated on reading
    from mjrace.tracks.crossings import CrossingConfig, find_crossings  # lazy: start-up time

    out = _summary(track)
    clearance = CrossingConfig().clearance_m * args.scale
    out["crossings"] = [c.as_dict() | {"bridge": abs(c.separation_m) >= clearance - 1e-3}
                        for c in find_crossings(track)]  # fmt: skip
    if track.import_notes:
        out["repairs"] = track.import_notes
    print(json.dumps(out, indent=2))
    return 0


def cmd_mjcf(args) -> int:
    import mujoco

    from mjrace.mjutil import suspended  # lazy: start-up time
    from mjrace.tracks.mjcf import export_track_mjcf  # lazy: start-up time

    track = _load(args)
    path = export_track_mjcf(track, args.out)
    with suspended():
        model = mujoco.MjModel.from_xml_path(str(path))
    print(json.dumps({"xml": str(path), "ngeom": int(model.ngeom),
                      "nmesh": int(model.nmesh)}, indent=2))
    return 0


def cmd_show(args) -> int:
    from mjrace.tracks.plot import save_track_png  # lazy: start-up time

    track = _load(args)
    path = save_track_png(track, args.png)
    print(json.dumps({"png": str(path)}, indent=2))
    return 0


def cmd_list(args) -> int:
    from mjrace.tracks.registry import SPECS, track_names  # lazy: start-up time

    names = track_names(args.group)
    rows = [{"name": n, "group": SPECS[n].group, "direction": SPECS[n].direction,
             "turns": SPECS[n].turns, "seed": SPECS[n].seed} for n in names]
    print(json.dumps(rows, indent=2))
    return 0


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be positive and finite: {text!r}")
    return v


def _non_negative(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be >= 0 and finite: {text!r}")
    return v


def _banking_deg(text: str) -> float:
    v = _non_negative(text)
    if v >= 45.0:
        raise argparse.ArgumentTypeError(f"must be below 45 degrees: {text!r}")
    return v


def register(subparsers) -> None:
    p = subparsers.add_parser("track", help="generate, check, export and plot tracks")
    sub = p.add_subparsers(dest="track_command", metavar="SUBCOMMAND")
    sub.required = True

    g = sub.add_parser("generate", help="generate a track and write it as TUM CSV")
    g.add_argument("--seed", type=int, required=True)
    g.add_argument("--direction", choices=("cw", "ccw"), default="ccw")
    g.add_argument("--turns", choices=("moderate", "steep"), default="moderate")
    g.add_argument("--out", required=True, help="output CSV")
    g.add_argument("--png", help="also write a top-down plot")
    g.add_argument("--elevation", type=_non_negative, default=0.0, metavar="M",
                   help="a smooth elevation profile within +-M metres (default 0: flat)")
    g.add_argument("--max-grade", type=_positive, default=0.12, metavar="G",
                   help="steepest slope of the profile, rise over run (default 0.12: 12%%)")
    g.add_argument("--banking", type=_banking_deg, default=0.0, metavar="DEG",
                   help="banking in the corners up to DEG degrees, raised outer edge (default 0)")
    g.set_defaults(func=cmd_generate)

    for name, func, hlp in (("check", cmd_check, "validate a track and print a JSON summary"),
                            ("mjcf", cmd_mjcf, "write DIR/track.xml and its meshes"),
                            ("show", cmd_show, "top-down plot as PNG")):
        c = sub.add_parser(name, help=hlp)
        c.add_argument("track", help="TUM CSV file or registry name")
        c.add_argument("--scale", type=_positive, default=1.0, help="scale factor")
        c.add_argument("--no-bridges", action="store_true",
                       help="refuse a flat file whose centerline crosses itself instead of "
                            "building a bridge over the crossing")  # fmt: skip
        if name == "mjcf":
            c.add_argument("--out", required=True, help="output directory")
        if name == "show":
            c.add_argument("--png", required=True, help="output PNG")
        c.set_defaults(func=func)

    ls = sub.add_parser("list", help="list registry track names (JSON)")
    ls.add_argument("--group", choices=("paper16", "val", "test", "basic"))
    ls.set_defaults(func=cmd_list)
