"""``mjrace track ...``: generate, check, export, plot and list tracks.

A TRACK argument is a TUM CSV path or a registry name (``mjrace track list``).
"""

from __future__ import annotations

import argparse
import json


def _load(args):
    from mjrace.tracks.registry import load_track  # lazy: start-up time

    return load_track(args.track, scale=args.scale)


def _summary(track) -> dict:
    import numpy as np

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
        "valid": True,
    }


def cmd_generate(args) -> int:
    from mjrace.tracks.generator import generate_track  # lazy: start-up time
    from mjrace.tracks.io import write_tum  # lazy: start-up time

    track = generate_track(args.seed, args.direction, args.turns)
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
    out = _summary(track)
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
    g.set_defaults(func=cmd_generate)

    for name, func, hlp in (("check", cmd_check, "validate a track and print a JSON summary"),
                            ("mjcf", cmd_mjcf, "write DIR/track.xml and its meshes"),
                            ("show", cmd_show, "top-down plot as PNG")):
        c = sub.add_parser(name, help=hlp)
        c.add_argument("track", help="TUM CSV file or registry name")
        c.add_argument("--scale", type=_positive, default=1.0, help="scale factor")
        if name == "mjcf":
            c.add_argument("--out", required=True, help="output directory")
        if name == "show":
            c.add_argument("--png", required=True, help="output PNG")
        c.set_defaults(func=func)

    ls = sub.add_parser("list", help="list registry track names (JSON)")
    ls.add_argument("--group", choices=("paper16", "val", "test", "basic"))
    ls.set_defaults(func=cmd_list)
