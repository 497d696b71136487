"""``mjrace stats``: the paper's tables and figures with error bars, from a tournament folder
(Table I, the win matrix of Fig. 5) and from a sweep folder (Fig. 3a/3b over seeds).

    mjrace stats table results/sweep/tournament --out results/replication/test
    mjrace stats curves results/sweep --methods ours,ours-no-curriculum --out results/replication

``table`` writes ``table1.json``, ``table1.md`` and ``win_matrix_methods.png`` (seeds folded into
their method, :mod:`mjrace.eval.stats`); ``curves`` writes ``fig3a_training_reward.png`` (mean and
seed band per method, t_start and t_end marked), ``fig3b_wins.png`` and ``curves.json`` (the
bands' numbers).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import yaml

from mjrace.errors import ConfigError
from mjrace.train.cli import _list


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("stats", help="Table I with confidence intervals, win matrix and training "
                       "curves over seeds", description=__doc__.splitlines()[0])
    ssub = p.add_subparsers(dest="stats_command", metavar="WHAT")
    ssub.required = True
    t = ssub.add_parser("table", help="Table I and the method win matrix of a tournament folder")
    t.add_argument("tournament", type=Path, help="a tournament folder (its races.jsonl)")
    t.add_argument("--out", type=Path, required=True, help="folder for table1.{json,md} and the heat map")
    t.add_argument("--methods", type=_list, default=None, help="rows and their order (default: as met)")
    t.add_argument("--resamples", type=int, default=2000, help="bootstrap draws (default 2000)")
    t.add_argument("--level", type=float, default=0.95, help="confidence level (default 0.95)")
    t.add_argument("--seed", type=int, default=0, help="seed of the bootstrap draws")
    t.set_defaults(func=_table)
    c = ssub.add_parser("curves", help="training reward and wins over seeds from a sweep folder")
    c.add_argument("sweep", type=Path, help="a sweep folder of <method>-seed<k>/ runs")
    c.add_argument("--out", type=Path, required=True, help="folder for the figures and curves.json")
    c.add_argument("--methods", type=_list, default=None, help="methods to plot (default: every one found)")
    c.add_argument("--step", type=float, default=50_000.0, help="window of the curves in env steps")
    c.set_defaults(func=_curves)


def _records(folder: Path) -> list[dict]:
    from mjrace.eval.race_runner import read_race_log

    log = folder / "races.jsonl"
    if not log.exists():
        raise ConfigError(f"no tournament in {str(folder)!r}: {str(log)!r} does not exist")
    return list(read_race_log(log).values())


def _table(args: argparse.Namespace) -> int:
    from mjrace.eval.race_plot import plot_win_matrix
    from mjrace.eval.stats import BootstrapConfig, format_table_one, method_win_matrix, table_one
    from mjrace.train.callbacks import write_text_atomic

    cfg = BootstrapConfig(n_resamples=args.resamples, level=args.level, seed=args.seed)
    records = _records(args.tournament)
    if not records:
        raise ConfigError(f"the tournament in {str(args.tournament)!r} has no races yet")
    table = table_one(records, cfg, methods=args.methods)
    matrix = method_win_matrix(records, cfg)
    args.out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(args.out / "table1.json", json.dumps(
        {"tournament": str(args.tournament), "n_records": len(records), **table, "win_matrix": matrix}, indent=2))
    text = format_table_one(table)
    write_text_atomic(args.out / "table1.md", text)
    if len(matrix["wins"]) >= 2:
        plot_win_matrix(matrix, args.out / "win_matrix_methods.png")
    print(text, end="")
    return 0


def _sweep_groups(sweep: Path, methods: tuple[str, ...] | None) -> dict[str, list[Path]]:
    from mjrace.eval.stats import split_agent

    groups: dict[str, list[Path]] = {}
    for run in sorted(p for p in sweep.iterdir() if p.is_dir() and (p / "curves.csv").exists()):
        method, seed = split_agent(run.name)
        if seed is not None and (methods is None or method in methods):
            groups.setdefault(method, []).append(run)
    if methods is not None:
        missing = [m for m in methods if m not in groups]
        if missing:
            raise ConfigError(f"no runs of {missing} in {str(sweep)!r} (folders <method>-seed<k>/ with curves.csv)")
        groups = {m: groups[m] for m in methods}
    if not groups:
        raise ConfigError(f"no runs in {str(sweep)!r} (folders <method>-seed<k>/ with curves.csv)")
    return groups


def _marks(run: Path) -> dict[str, float]:
    """t_start and t_end of a run's curriculum in env steps (none when it has no curriculum)."""
    cfg = yaml.safe_load((run / "config.yaml").read_text()) if (run / "config.yaml").exists() else {}
    total = json.loads((run / "run.json").read_text())["total_steps"] if (run / "run.json").exists() else None
    cur = (cfg or {}).get("curriculum", {})
    if not total or not cur.get("enabled"):
        return {}
    return {"t_start": cur["t_start_frac"] * total, "t_end": cur["t_end_frac"] * total}


def _curves(args: argparse.Namespace) -> int:
    from mjrace.train.callbacks import write_text_atomic
    from mjrace.train.plots import plot_seed_bands, plot_seed_wins, seed_band

    if not args.step > 0:
        raise ConfigError(f"--step must be > 0, got {args.step}")
    groups = _sweep_groups(args.sweep, args.methods)
    marks: dict[str, float] = {}
    for folders in groups.values():
        marks = marks or _marks(folders[0])
    args.out.mkdir(parents=True, exist_ok=True)
    a = plot_seed_bands(groups, args.out / "fig3a_training_reward.png", marks=marks, step=args.step)
    b = plot_seed_wins(groups, args.out / "fig3b_wins.png")
    bands = {m: {"runs": [str(f) for f in fs], "ep_return": seed_band(fs, "ep_return", args.step),
                 "laps": seed_band(fs, "laps", args.step)} for m, fs in groups.items()}
    write_text_atomic(args.out / "curves.json", json.dumps({"marks": marks, "methods": bands}, indent=2))
    print(json.dumps({"figures": [str(a), str(b)], "methods": {m: len(f) for m, f in groups.items()}}, indent=2))
    return 0
