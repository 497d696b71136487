"""``mjrace car ...``: list, show, validate the cars, run the step study, plot tire curves.

The command group lives in the sim layer because validating a car builds a MuJoCo
:class:`~mjrace.sim.world.World` (the vehicle layer below it never imports the sim).
"""

from __future__ import annotations

import argparse
import json

from mjrace.errors import ConfigError
from mjrace.vehicle.params import car_names, load_car


def _list(args: argparse.Namespace) -> int:
    print(json.dumps(car_names(), indent=2))
    return 0


def _show(args: argparse.Namespace) -> int:
    print(json.dumps(load_car(args.car).to_dict(), indent=2))
    return 0


def _cars(args: argparse.Namespace) -> list[str]:
    return [args.car] if args.car else car_names()


def _validate(args: argparse.Namespace) -> int:
    from mjrace.sim.validate import validate_car  # lazy: start-up time

    if args.physics_dt is not None and not args.physics_dt > 0:
        raise ConfigError(f"--physics-dt must be positive, got {args.physics_dt}")
    reports = [validate_car(c, physics_dt=args.physics_dt) for c in _cars(args)]
    out = {"passed": all(r["passed"] for r in reports), "cars": reports}
    print(json.dumps(out, indent=2))
    return 0 if out["passed"] else 1


def _study(args: argparse.Namespace) -> int:
    from mjrace.sim.validate import step_study  # lazy: start-up time

    out = [step_study(c) for c in _cars(args)]
    print(json.dumps(out, indent=2))
    return 0


def _plot(args: argparse.Namespace) -> int:
    from mjrace.vehicle.plot import TirePlotConfig, plot_tire_curves  # lazy: start-up time

    cfg = TirePlotConfig(t_s_values=tuple(args.t_s)) if args.t_s else TirePlotConfig()
    for t in cfg.t_s_values:
        if not 0.0 <= t <= 1.0:
            raise ConfigError(f"--t-s values must be in [0, 1], got {t}")
    path = plot_tire_curves(args.car, args.out, cfg)
    print(json.dumps({"car": args.car, "out": str(path), "t_s": list(cfg.t_s_values)}, indent=2))
    return 0


def register(subparsers) -> None:
    """Add the ``car`` command group."""
    car = subparsers.add_parser("car", help="vehicle parameter sets, validation, tire plots")
    sub = car.add_subparsers(dest="car_command", metavar="SUBCOMMAND")
    sub.required = True
    p = sub.add_parser("list", help="names of the shipped cars (JSON)")
    p.set_defaults(func=_list)
    p = sub.add_parser("show", help="parameters of a car (JSON)")
    p.add_argument("car", help="car name or YAML path")
    p.set_defaults(func=_show)
    p = sub.add_parser("validate", help="MuJoCo car vs reference ODE on 4 manoeuvres (JSON)")
    p.add_argument("--car", default=None, help="car name or path (default: every shipped car)")
    p.add_argument("--physics-dt", type=float, default=None, help="physics step (s)")
    p.set_defaults(func=_validate)
    p = sub.add_parser("step-study", help="largest physics step within 0.5%% of a 0.5 ms run")
    p.add_argument("--car", default=None, help="car name or path (default: every shipped car)")
    p.set_defaults(func=_study)
    p = sub.add_parser("plot-tire", help="tire curves for several t_s (paper's Fig.)")
    p.add_argument("--car", default="h2h", help="car name or path")
    p.add_argument("--out", default="tire_curves.png", help="image file")
    p.add_argument("--t-s", type=float, nargs="+", default=None, help="curriculum scales")
    p.set_defaults(func=_plot)
