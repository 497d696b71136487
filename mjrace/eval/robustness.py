"""A robustness evaluation: the chosen agents alone and in pairs over a set of tracks, resumable.

Each agent of :attr:`RobustnessConfig.agents` drives alone ``laps`` laps from the grid on every
track of the set (with 2 or more laps the best lap is a flying one; it is compared with the
racing line's lap-time estimate ``raceline_lap_time_s``), and each pair of
:attr:`RobustnessConfig.pairs` races ``pair_races`` times ``pair_laps`` laps, car 0's start
side alternating left and right. Every race goes through
:func:`mjrace.eval.race_runner.run_race` with a :class:`~mjrace.eval.trace.RaceTrace`, so each
car's wall contacts are also counted per lap and the first contacts are kept with their place.

Races run in worker processes (:func:`mjrace.eval.parallel.run_jobs`) and each one is appended
to ``OUT/races.jsonl`` as it ends; run again with the same ``OUT`` and the races already there
are skipped. ``OUT/config.json`` keeps the settings that change a race (car, laps, seeds, time
limit, scale) and each track's geometry hash: resuming with other settings, or with another
track under a known name, is refused. Agents, pairs, tracks and targets may change between runs
(new races are added; the summary covers only the asked ones). The summary
(:mod:`mjrace.eval.robustness_report`) goes to ``OUT/summary.json`` and ``OUT/summary.csv``.
A generated track is written to ``OUT/tracks/{name}.csv`` (``mjrace race --track`` takes it).
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjrace.agents import agent_names, is_agent
from mjrace.errors import ConfigError, MjraceError, UnknownNameError
from mjrace.eval.parallel import run_jobs
from mjrace.eval.race_runner import (
    RaceSetup,
    alternating_side,
    read_race_log,
    run_race,
    write_json_atomic,
)
from mjrace.eval.robustness_report import format_report, summarize, write_csv
from mjrace.eval.trace import RaceTrace
from mjrace.tracks.sets import TrackEntry, track_set

__all__ = ["RobustnessConfig", "Target", "run_robustness", "schedule", "track_set"]


@dataclass(frozen=True)
class Target:
    """What one car must achieve on one track to pass (a limit of ``None`` is not checked).

    Attributes:
        finish: every race of the row ends with ``race_finished`` (all laps driven).
        max_wall_per_lap: most wall contacts in any one lap of any of the row's races (the lap
            a car did not complete counts as a lap).
        max_rear_ends_per_race: most contacts in which this car hit the other from behind, in
            any one race.
        max_lap_ratio: best lap over the racing line's lap-time estimate.
    """

    finish: bool = True
    max_wall_per_lap: int | None = None
    max_rear_ends_per_race: int | None = None
    max_lap_ratio: float | None = None


def _issue_alone_targets() -> dict[str, Target]:
    """Issue 13's targets alone: ``lqr`` and ``mcts-lqr`` finish without a wall contact within
    5 % of the racing line's lap time; ``pure-pursuit`` finishes with at most 1 contact a lap."""
    clean = Target(max_wall_per_lap=0, max_lap_ratio=1.05)
    return {"lqr": clean, "mcts-lqr": clean, "pure-pursuit": Target(max_wall_per_lap=1)}


@dataclass(frozen=True)
class RobustnessConfig:
    """A robustness evaluation.

    Attributes:
        agents: agents that drive alone on every track (registry names or policy files).
        pairs: pairs ``(car 0, car 1)`` that race each other on every track.
        tracks: the track set (:func:`mjrace.tracks.sets.track_set`), e.g. ``"shipped"`` or
            ``"generated:50:seed=2000"``.
        scale: scale factor of the file tracks of the set.
        car: vehicle parameter set of every car.
        laps: laps of a race alone, from a standing start (>= 2 for a flying lap).
        pair_laps: laps of a race of a pair.
        pair_races: races of each pair on each track; car 0 starts on the left in even races,
            on the right in odd ones.
        seed: seed of a race alone; race ``k`` of a pair uses ``seed + k``.
        generated_seed: first seed of a ``generated:N`` set written without ``seed=``.
        time_limit_factor: a race is stopped after this many times the racing line's lap time
            per lap (plus ``time_limit_extra_s``): :class:`~mjrace.eval.race_runner.RaceSetup`.
        time_limit_extra_s: see ``time_limit_factor``.
        env_overrides: further :class:`~mjrace.task.config.EnvConfig` overrides of every race.
        alone_targets: the target of each agent alone (an agent without one gets no verdict).
        pair_target: the target of each car of a pair.
        max_events: wall and car contacts kept per car and race (time and place) in
            ``races.jsonl``; the counts are always complete.
    """

    agents: tuple[str, ...] = ("lqr", "mcts-lqr", "pure-pursuit")
    pairs: tuple[tuple[str, str], ...] = (("mcts-lqr", "lqr"),)
    tracks: str = "shipped"
    scale: float = 1.0
    car: str = "h2h"
    laps: int = 2
    pair_laps: int = 3
    pair_races: int = 2
    seed: int = 0
    generated_seed: int = 2000
    time_limit_factor: float = 3.0
    time_limit_extra_s: float = 20.0
    env_overrides: dict[str, Any] = field(default_factory=dict)
    alone_targets: dict[str, Target] = field(default_factory=_issue_alone_targets)
    pair_target: Target = Target(max_wall_per_lap=1, max_rear_ends_per_race=2)
    max_events: int = 20

    def __post_init__(self) -> None:
        for key in ("laps", "pair_laps", "pair_races"):
            if getattr(self, key) < 1:
                raise ConfigError(f"RobustnessConfig.{key} must be >= 1, got {getattr(self, key)}")
        if self.max_events < 0:
            raise ConfigError(f"RobustnessConfig.max_events must be >= 0, got {self.max_events}")
        if not self.agents and not self.pairs:
            raise ConfigError("a robustness evaluation needs agents alone or pairs (both are empty)")
        for pair in self.pairs:
            if len(pair) != 2:
                raise ConfigError(f"RobustnessConfig.pairs: {pair!r} is not a pair of agents")

    def race_settings(self) -> dict[str, Any]:
        """The settings that change a race's result (``config.json`` compares them on resume)."""
        return {"car": self.car, "laps": self.laps, "pair_laps": self.pair_laps, "seed": self.seed,
                "scale": self.scale, "time_limit_factor": self.time_limit_factor,
                "time_limit_extra_s": self.time_limit_extra_s, "env_overrides": self.env_overrides}


def entry_label(agents: tuple[str, ...] | list[str]) -> str:
    """``"lqr"`` for an agent alone, ``"mcts-lqr vs lqr"`` for a pair."""
    return " vs ".join(agents)


def schedule(cfg: RobustnessConfig, tracks: list[TrackEntry]) -> list[dict[str, Any]]:
    """Every race of the evaluation, track by track: ``{id, track, mode, agents, race, laps,
    seed, start_side}`` (``start_side`` ``None``: drawn from the seed)."""
    races: list[dict[str, Any]] = []
    for t in tracks:
        for a in cfg.agents:
            races.append({"id": f"{t.name}|alone|{a}", "track": t.name, "mode": "alone",
                          "agents": [a], "race": 0, "laps": cfg.laps, "seed": cfg.seed,
                          "start_side": None})
        for a, b in cfg.pairs:
            for k in range(cfg.pair_races):
                races.append({"id": f"{t.name}|pair|{a}|{b}|{k}", "track": t.name, "mode": "pair",
                              "agents": [a, b], "race": k, "laps": cfg.pair_laps,
                              "seed": cfg.seed + k, "start_side": alternating_side(k)})
    return races


def _per_lap(times: list[float], lap_times: list[float], laps_driven: int) -> list[int]:
    """Events at ``times`` counted per lap: lap ``k`` ends at the sum of the first ``k + 1`` lap
    times; an event after the last completed lap belongs to the lap being driven."""
    counts = [0] * max(laps_driven, 1)
    ends = np.cumsum(lap_times)
    for t in times:
        k = min(int(np.searchsorted(ends, t, side="left")), len(counts) - 1)
        counts[k] += 1
    return counts


def add_contact_details(result: dict[str, Any], events: list, max_events: int) -> dict[str, Any]:
    """Give each car of ``result`` (:func:`run_race`'s) ``wall_contacts_per_lap``,
    ``rear_ends_per_lap`` (contacts in which it hit the other car from behind),
    ``wall_contacts_after_other_finished`` (after another car's finish, when that car brakes to
    a stop and rolls on the track; ``None`` alone) and its first ``max_events`` contacts
    ``events`` (``[kind, time, x, y]``), from the race's
    :class:`~mjrace.eval.trace.TraceEvent` list ``events``."""
    finish = [c["total_time_s"] for c in result["cars"]]
    for i, car in enumerate(result["cars"]):
        finished = car["end_reason"] == "race_finished"
        driven = car["laps_completed"] + (0 if finished else 1)
        mine = [e for e in events if e.car == i and e.kind != "overtake"]
        walls = [e.time for e in mine if e.kind == "wall"]
        car["wall_contacts_per_lap"] = _per_lap(walls, car["lap_times_s"], driven)
        rears = [e.time for e in mine if e.kind == "rear_end"]
        car["rear_ends_per_lap"] = _per_lap(rears, car["lap_times_s"], driven)
        others = [t for j, t in enumerate(finish) if j != i and t is not None]
        car["wall_contacts_after_other_finished"] = (
            None if len(finish) == 1 else sum(t > min(others) for t in walls) if others else 0)
        car["events"] = [[e.kind, round(e.time, 2), round(e.x, 2), round(e.y, 2)]
                         for e in mine[:max_events]]
    return result


def race_job(setup: RaceSetup, max_events: int) -> dict[str, Any]:
    """One race (a worker's job): :func:`run_race`'s result with :func:`add_contact_details`.
    A race that cannot be run on its track (e.g. no racing line) returns
    ``{"error": message}`` instead of stopping the evaluation."""
    trace = RaceTrace()
    try:
        result = run_race(setup, progress=False, trace=trace)
    except MjraceError as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}
    return add_contact_details(result, trace.events, max_events)


def _check_resume(out: Path, cfg: RobustnessConfig, tracks: list[TrackEntry], n_done: int) -> None:
    """Refuse to add races to a folder whose races were run with other settings or tracks."""
    path = out / "config.json"
    if not n_done:
        return
    if not path.exists():
        raise ConfigError(f"{str(out)!r} holds races but no config.json; use another output folder")
    try:
        old = json.loads(path.read_text())
    except json.JSONDecodeError:
        raise ConfigError(f"{str(path)!r} is not valid JSON; use another output folder") from None
    new = json.loads(json.dumps(cfg.race_settings()))
    diff = [f"{k} {old['race_settings'].get(k)!r} != {v!r}" for k, v in new.items()
            if old.get("race_settings", {}).get(k) != v]
    if diff:
        raise ConfigError(f"{str(out)!r} holds races run with other settings ({', '.join(diff)}); "
                          "use another output folder")
    digests = old.get("track_digests", {})
    changed = [t.name for t in tracks if t.name in digests and digests[t.name] != t.digest]
    if changed:
        raise ConfigError(f"{str(out)!r} holds races on other tracks named {', '.join(changed)}; "
                          "use another output folder")


def _write_config(out: Path, cfg: RobustnessConfig, tracks: list[TrackEntry]) -> None:
    path = out / "config.json"
    digests: dict[str, str] = {}
    if path.exists():
        try:
            digests = json.loads(path.read_text()).get("track_digests", {})
        except json.JSONDecodeError:
            digests = {}
    digests.update({t.name: t.digest for t in tracks})
    write_json_atomic(path, {
        "race_settings": cfg.race_settings(),
        "config": dataclasses.asdict(cfg),
        "tracks": [dataclasses.asdict(t) for t in tracks],
        "track_digests": digests,
    })


def _check_agents(cfg: RobustnessConfig) -> None:
    names = list(cfg.agents) + [a for p in cfg.pairs for a in p]
    unknown = sorted({a for a in names if not is_agent(a)})
    if unknown:
        raise UnknownNameError(f"unknown agent(s) {unknown}; valid agents: {', '.join(agent_names())}, "
                               "or a policy .zip file")


def run_robustness(
    cfg: RobustnessConfig,
    out_dir: str | os.PathLike,
    progress: bool = True,
    workers: int = 1,
) -> dict[str, Any]:
    """Run (or resume) the evaluation ``cfg`` into ``out_dir``; returns the summary
    (:func:`mjrace.eval.robustness_report.summarize`), also written to ``summary.json`` and
    ``summary.csv``. ``workers`` processes race side by side; the results do not depend on it.
    """
    if workers < 1:
        raise ConfigError(f"workers must be >= 1, got {workers}")
    _check_agents(cfg)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"robustness output {str(out)!r} is not a folder")
    tracks = track_set(cfg.tracks, scale=cfg.scale, generated_seed=cfg.generated_seed)
    log = out / "races.jsonl"
    done = read_race_log(log)
    _check_resume(out, cfg, tracks, len(done))
    out.mkdir(parents=True, exist_ok=True)
    if log.exists() and log.stat().st_size and not log.read_bytes().endswith(b"\n"):
        with log.open("a") as f:  # a line cut by a kill: the next record starts on its own line
            f.write("\n")
    _write_config(out, cfg, tracks)
    planned = schedule(cfg, tracks)
    todo = [r for r in planned if r["id"] not in done]
    by_name = {t.name: t for t in tracks}
    args = {t.name: t.race_arg(out / "tracks") for t in tracks}  # writes missing generated ones
    jobs = [(RaceSetup(track=args[r["track"]], scale=by_name[r["track"]].scale, car=cfg.car,
                       agents=tuple(r["agents"]), laps=r["laps"], seed=r["seed"],
                       start_side=r["start_side"], time_limit_factor=cfg.time_limit_factor,
                       time_limit_extra_s=cfg.time_limit_extra_s,
                       env_overrides=dict(cfg.env_overrides)), cfg.max_events) for r in todo]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(planned), initial=len(planned) - len(todo), desc="robustness", unit="race")
    try:
        for i, result in run_jobs(race_job, jobs, workers):
            race = todo[i]
            if "error" not in result:
                result["track_arg"] = result.pop("track")
            rec = {**race, **result}
            with log.open("a") as f:
                f.write(json.dumps(rec) + "\n")
                f.flush()
                os.fsync(f.fileno())
            done[race["id"]] = rec
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"{race['track']} {entry_label(race['agents'])}")
    finally:
        if bar is not None:
            bar.close()
    ids = {r["id"] for r in planned}
    summary = summarize([rec for rid, rec in done.items() if rid in ids], cfg, tracks)
    summary["n_races_on_disk_not_asked"] = len(done) - summary["n_races"]
    write_json_atomic(out / "summary.json", summary)
    write_csv(out / "summary.csv", summary["rows"])
    tmp = out / "summary.md.tmp"
    tmp.write_text(format_report(summary))
    os.replace(tmp, out / "summary.md")
    return summary
