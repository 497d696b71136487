"""The paper's Table I with error bars: per-method metrics of a tournament, mean and a bootstrap
confidence interval over training seeds and races.

A sweep's tournament races every seed's policy as its own agent, named ``<method>-seed<k>``
(:func:`mjrace.train.sweep.run_name`). :func:`table_one` folds those agents back into their
method and estimates each metric with a **two-level bootstrap**: resample the method's seeds
with replacement, then within each drawn seed its races with replacement, and take the metric
over the pooled draw. The interval so covers both the variation between training seeds (is the
difference the method or the seed?) and between races. An agent without a seed suffix (the
classical ``mcts-lqr``) is one "seed": its interval is over races only.

Metrics per car and race (from the tournament's ``races.jsonl``), as Table I reads them:

* ``win_rate``: share of the method's races it won, counted against *other* methods only;
* ``mean_lap_time_s``: the race's mean lap time (races without a finished lap left out);
* ``raceline_distance_m``: mean lateral distance from the racing line;
* ``wall_collisions``, ``rear_end_collisions`` (hitting the opponent from behind) and
  ``illegal_lane_changes``, per race.

Races between two seeds of the same method are left out of every metric (a method does not
race itself in the paper's table). :func:`method_win_matrix` gives the method-by-method wins
for the heat map of the paper's Fig. 5 (:func:`mjrace.eval.race_plot.plot_win_matrix`).
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mjrace.errors import ConfigError

#: ``<method>-seed<k>``: a sweep run's agent name.
_SEED_SUFFIX = re.compile(r"^(?P<method>.+)-seed(?P<seed>\d+)$")

#: Table I's metrics: key -> column title.
METRICS: dict[str, str] = {
    "win_rate": "win rate",
    "mean_lap_time_s": "mean lap (s)",
    "raceline_distance_m": "dist. to racing line (m)",
    "wall_collisions": "wall coll. / race",
    "rear_end_collisions": "rear-end coll. / race",
    "illegal_lane_changes": "illegal lane ch. / race",
}


@dataclass(frozen=True)
class BootstrapConfig:
    """How the confidence intervals are drawn.

    Attributes:
        n_resamples: bootstrap draws per estimate (2000: the interval's ends move by about 1 %
            of its width between seeds of the draw).
        level: confidence level of the percentile interval (0.95: the paper's error bars, if it
            had any).
        seed: seed of the draws (the same records give the same intervals).
    """

    n_resamples: int = 2000
    level: float = 0.95
    seed: int = 0

    def __post_init__(self) -> None:
        if self.n_resamples < 1:
            raise ConfigError(f"bootstrap n_resamples must be >= 1, got {self.n_resamples}")
        if not 0.0 < self.level < 1.0:
            raise ConfigError(f"bootstrap level must be in (0, 1), got {self.level}")


def split_agent(agent: str) -> tuple[str, int | None]:
    """``"ours-seed2"`` -> ``("ours", 2)``; a name without a seed suffix -> ``(name, None)``."""
    m = _SEED_SUFFIX.match(agent)
    return (m["method"], int(m["seed"])) if m else (agent, None)


def bootstrap(groups: Sequence[Sequence[float]], config: BootstrapConfig | None = None) -> dict[str, Any]:
    """Mean of the pooled ``groups`` and its two-level percentile interval.

    Each draw takes ``len(groups)`` groups with replacement and, within each, as many values as
    it holds with replacement; the draw's statistic is the mean of everything drawn. Empty groups
    are dropped; with no value at all the result is ``None`` everywhere.

    Returns:
        ``{"mean", "lo", "hi", "n_groups", "n"}``.
    """
    cfg = config or BootstrapConfig()
    arrays = [np.asarray(g, dtype=float) for g in groups if len(g)]
    n = int(sum(len(a) for a in arrays))
    if not arrays:
        return {"mean": None, "lo": None, "hi": None, "n_groups": 0, "n": 0}
    if any(not np.all(np.isfinite(a)) for a in arrays):
        raise ConfigError("bootstrap values must be finite")
    rng = np.random.default_rng(cfg.seed)
    k = len(arrays)
    sums = np.array([a.sum() for a in arrays])
    sizes = np.array([len(a) for a in arrays], dtype=float)
    stats = np.empty(cfg.n_resamples)
    for i in range(cfg.n_resamples):
        picks = rng.integers(0, k, size=k)
        total = 0.0
        for j in picks:
            a = arrays[j]
            total += a[rng.integers(0, len(a), size=len(a))].sum()
        stats[i] = total / sizes[picks].sum()
    alpha = (1.0 - cfg.level) / 2.0
    lo, hi = np.quantile(stats, [alpha, 1.0 - alpha])
    return {"mean": float(sums.sum() / sizes.sum()), "lo": float(lo), "hi": float(hi),
            "n_groups": k, "n": n}


def _car_values(record: dict[str, Any], car: dict[str, Any]) -> dict[str, float | None]:
    lap = car.get("mean_lap_s")
    return {
        "win_rate": 1.0 if record.get("winner") == car["agent"] else 0.0,
        "mean_lap_time_s": None if lap is None else float(lap),
        "raceline_distance_m": car.get("mean_raceline_distance_m"),
        "wall_collisions": float(car.get("wall_collisions", 0)),
        "rear_end_collisions": float(car.get("opponent_collisions_from_behind", 0)),
        "illegal_lane_changes": float(car.get("illegal_lane_changes", 0)),
    }


def _cross_method(records: Iterable[dict[str, Any]]) -> tuple[list[tuple], int]:
    """``(record, car, method, seed)`` of every car in a race between two different methods,
    and the number of two-car races between one method's seeds (left out)."""
    rows, same = [], 0
    for rec in records:
        cars = rec.get("cars", [])
        methods = [split_agent(c["agent"])[0] for c in cars]
        if len(cars) != 2 or methods[0] == methods[1]:
            same += len(cars) == 2
            continue
        rows += [(rec, car, method, split_agent(car["agent"])[1]) for car, method in zip(cars, methods)]
    return rows, same


def table_one(
    records: Iterable[dict[str, Any]],
    config: BootstrapConfig | None = None,
    methods: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Table I: per method, each metric's mean and bootstrap interval over seeds and races.

    Args:
        records: a tournament's race records (``races.jsonl`` lines as dicts).
        config: the bootstrap's settings.
        methods: the rows and their order (default: every method met, in order of appearance).

    Returns:
        ``{"methods": {method: {"seeds": [...], "races": n, metric: bootstrap dict, ...}},
        "bootstrap": {...}, "excluded_same_method_races": n}``.
    """
    cfg = config or BootstrapConfig()
    cars, same = _cross_method(records)
    values: dict[str, dict[Any, dict[str, list[float]]]] = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    races: dict[str, int] = defaultdict(int)
    order: list[str] = []
    for rec, car, method, seed in cars:
        if method not in order:
            order.append(method)
        races[method] += 1
        for key, v in _car_values(rec, car).items():
            if v is not None:
                values[method][seed][key].append(float(v))
    rows = list(methods) if methods is not None else order
    out: dict[str, Any] = {}
    for method in rows:
        by_seed = values.get(method, {})
        row: dict[str, Any] = {"seeds": sorted(s for s in by_seed if s is not None), "races": races.get(method, 0)}
        for key in METRICS:
            row[key] = bootstrap([by_seed[s][key] for s in by_seed], cfg)
        out[method] = row
    return {"methods": out, "bootstrap": {"n_resamples": cfg.n_resamples, "level": cfg.level, "seed": cfg.seed},
            "excluded_same_method_races": same}


def method_win_matrix(records: Iterable[dict[str, Any]], config: BootstrapConfig | None = None) -> dict[str, Any]:
    """Method-by-method wins (row beat column), for the heat map of
    :func:`mjrace.eval.race_plot.plot_win_matrix`, with each pair's win rate and its bootstrap
    interval (groups: the pair of seeds that raced)."""
    cfg = config or BootstrapConfig()
    wins: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    outcomes: dict[tuple[str, str], dict[tuple, list[float]]] = defaultdict(lambda: defaultdict(list))
    order: list[str] = []
    for rec in records:
        cars = rec.get("cars", [])
        if len(cars) != 2:
            continue
        parts = [split_agent(c["agent"]) for c in cars]
        if parts[0][0] == parts[1][0]:
            continue
        for m, _ in parts:
            if m not in order:
                order.append(m)
        for i in (0, 1):
            (m1, s1), (m2, s2) = parts[i], parts[1 - i]
            won = 1.0 if rec.get("winner") == cars[i]["agent"] else 0.0
            wins[m1][m2] += int(won)
            outcomes[(m1, m2)][(s1, s2)].append(won)
    table = {a: {b: wins[a][b] for b in order} for a in order}
    totals = {a: sum(wins[a].values()) for a in order}
    raced = {a: sum(len(v) for (m1, _), g in outcomes.items() if m1 == a for v in g.values()) for a in order}
    pair_rates = {f"{a}|{b}": bootstrap(list(g.values()), cfg) for (a, b), g in outcomes.items()}
    return {
        "wins": table,
        "agents": {a: {"win_rate": totals[a] / raced[a] if raced[a] else None, "races": raced[a]} for a in order},
        "pair_win_rate": pair_rates,
    }


def _fmt(est: dict[str, Any], digits: int) -> str:
    if est["mean"] is None:
        return "-"
    f = f"{{:.{digits}f}}"
    return f"{f.format(est['mean'])} [{f.format(est['lo'])}, {f.format(est['hi'])}]"


#: Decimals shown for every metric in the Markdown table.
_DIGITS = 2


def format_table_one(table: dict[str, Any]) -> str:
    """Table I as Markdown: one row per method, ``mean [lo, hi]`` per metric."""
    level = int(round(100 * table["bootstrap"]["level"]))
    head = "| method | seeds | races | " + " | ".join(METRICS.values()) + " |"
    lines = [head, "|" + "---|" * (3 + len(METRICS))]
    for method, row in table["methods"].items():
        seeds = ",".join(str(s) for s in row["seeds"]) or "-"
        cells = [_fmt(row[k], _DIGITS) for k in METRICS]
        lines.append(f"| {method} | {seeds} | {row['races']} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(f"Mean [{level} % interval] over seeds and races (two-level bootstrap, "
                 f"{table['bootstrap']['n_resamples']} draws); races between seeds of one method "
                 f"left out ({table['excluded_same_method_races']}).")
    return "\n".join(lines) + "\n"
