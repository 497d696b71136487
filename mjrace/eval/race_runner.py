"""Run one race between agents, with metrics, an optional video and a results table.

:func:`run_race` is what ``mjrace race`` calls and what tournaments repeat. Per car it reports
the paper's metrics (finishing position, lap times, wall collisions, opponent collisions from
behind, mean lateral distance from the racing line) and Thakkar et al.'s per-race log fields
(best and last lap, total time, laps completed, collisions, illegal lane changes).
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjrace.agents import make_agent
from mjrace.control.agent import Agent, AgentContext, AgentObservation
from mjrace.errors import ConfigError, MjraceError
from mjrace.eval.trace import RaceTrace
from mjrace.task.config import EnvConfig, make_config
from mjrace.task.core import RaceCore

#: Keys of each car's entry in the JSON results (the issue's contract).
RESULT_KEYS = (
    "agent", "position", "total_time_s", "best_lap_s", "mean_lap_s", "laps_completed",
    "wall_collisions", "opponent_collisions_from_behind", "mean_raceline_distance_m",
    "illegal_lane_changes",
)


@dataclass(frozen=True)
class RaceSetup:
    """One race.

    Attributes:
        track: registry name or TUM CSV path.
        scale: scale factor of a track file.
        car: vehicle parameter set of every car.
        agents: agent names, one per car (car 0 first).
        laps: laps to race.
        seed: seed of the start sides and of every random choice.
        start_side: ``"left"`` or ``"right"``: car 0's grid slot, instead of drawing it from
            the seed (``None``).
        time_limit_factor: the race is stopped after this many times the racing line's lap time
            per lap (plus ``time_limit_extra_s``), so that a broken agent cannot hang a
            tournament.
        time_limit_extra_s: see ``time_limit_factor``.
        env_overrides: further :class:`~mjrace.task.config.EnvConfig` overrides (the lane-change
            rule's lanes and range are ``race={"lane_rule_...": ...}``, see
            :class:`~mjrace.sim.race.RaceConfig`).
    """

    track: str = "test-0"
    scale: float = 1.0
    car: str = "h2h"
    agents: tuple[str, ...] = ("ours", "mcts-lqr")
    laps: int = 3
    seed: int = 0
    start_side: str | None = None
    time_limit_factor: float = 3.0
    time_limit_extra_s: float = 20.0
    env_overrides: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class VideoConfig:
    """The race video.

    Attributes:
        width: frame width in pixels.
        height: frame height in pixels.
        fps: frames per second of the video (frames are taken every ``1 / fps`` s of race time).
        camera: ``"tv"`` (follows the leader), ``"chase"`` (car 0's chase camera) or ``"overhead"``.
    """

    width: int = 640
    height: int = 360
    fps: int = 25
    camera: str = "tv"

    def __post_init__(self) -> None:
        if self.width < 1 or self.height < 1:
            raise ConfigError(f"video size must be positive, got {self.width}x{self.height}")
        if self.fps < 1:
            raise ConfigError(f"video fps must be >= 1, got {self.fps}")
        if self.camera not in ("tv", "chase", "overhead"):
            raise ConfigError(f"unknown video camera {self.camera!r}; valid: tv, chase, overhead")


def check_output_path(path: str | os.PathLike, suffix: str | None, what: str) -> Path:
    """Fail before the race if the ``what`` file (video, plot, trace, JSON) cannot be written at
    ``path``: a wrong ``suffix`` (``None``: any), a missing or read-only folder."""
    p = Path(path)
    if suffix is not None and p.suffix.lower() != suffix:
        raise MjraceError(f"{what} path {str(p)!r} must end in {suffix}")
    if not p.parent.is_dir() and str(p.parent) not in ("", "."):
        raise MjraceError(f"{what} folder {str(p.parent)!r} does not exist")
    if p.parent.is_dir() and not os.access(p.parent, os.W_OK):
        raise MjraceError(f"{what} folder {str(p.parent)!r} is not writable")
    return p


def check_video_path(path: str | os.PathLike) -> Path:
    """Fail before the race if the video cannot be written there."""
    return check_output_path(path, ".mp4", "video")


def alternating_side(k: int) -> str:
    """Car 0's grid slot in race ``k`` of a series: left for even ``k``, right for odd, so that a
    series of evaluation races is balanced (seeds alone can draw the same side many times)."""
    return "left" if k % 2 == 0 else "right"


def lap_estimate(core: RaceCore) -> float:
    """The racing line's lap time (s), or a lap at 5 m/s without a racing line."""
    return getattr(core.raceline, "lap_time", None) or core.track.length / 5.0


def prepare_race(setup: RaceSetup, agents: list[Agent] | None = None) -> tuple[RaceCore, list[Agent]]:
    """The reset :class:`RaceCore` of ``setup`` (laps, time limit, start sides) and its reset
    agents; ``agents`` replaces building them from ``setup.agents`` (e.g. a human driver)."""
    if setup.start_side not in (None, "left", "right"):
        raise MjraceError(f"RaceSetup.start_side must be 'left', 'right' or None, got {setup.start_side!r}")
    if agents is None:
        agents = [make_agent(name) for name in setup.agents]
    n = len(agents)
    base = make_config(EnvConfig(), track=setup.track, track_scale=setup.scale, car=setup.car, n_cars=n)
    cfg = make_config(base, **setup.env_overrides) if setup.env_overrides else base
    core = RaceCore(cfg)
    core.scored_cars = ()  # a race reads no reward
    max_time = setup.laps * lap_estimate(core) * setup.time_limit_factor + setup.time_limit_extra_s
    core.race.config = dataclasses.replace(cfg.race, laps=setup.laps, max_time_s=max_time)
    core.reset(seed=setup.seed, car0_side=None if setup.start_side is None
               else (1.0 if setup.start_side == "left" else -1.0))
    for i, agent in enumerate(agents):
        agent.reset(
            AgentContext(
                track=core.track, car=core.car, index=i, raceline=core.raceline,
                control_dt=core.dt, n_cars=n, extras={"core": core},
            ),
            seed=setup.seed + i,
        )
    return core, agents


def agent_actions(core: RaceCore, agents: list[Agent], actions: np.ndarray) -> np.ndarray:
    """Ask every agent for its action at the current state; fills and returns ``actions``."""
    states = core.world.car_states()
    s_all = np.array([r.progress for r in core.race.records])
    for i, agent in enumerate(agents):
        ob = AgentObservation(
            states=states, index=i, time=core.race.time, s=s_all,
            vector=core.observations[i].copy(), lidar=core.lidar.ranges[i].copy(),
        )
        actions[i] = agent.act(ob)
    return actions


def run_race(
    setup: RaceSetup,
    video: str | os.PathLike | None = None,
    video_config: VideoConfig | None = None,
    progress: bool = True,
    trace: RaceTrace | None = None,
) -> dict[str, Any]:
    """Race ``setup.agents`` against each other; returns the results dict.

    The dict holds ``track``, ``car``, ``laps``, ``seed``, ``winner`` (agent name or None),
    ``start_sides`` and ``cars`` (one entry per car with :data:`RESULT_KEYS` and more).
    A :class:`~mjrace.eval.trace.RaceTrace` passed as ``trace`` is filled with every car's
    path, speed and events (for :mod:`mjrace.eval.race_plot`); it changes nothing else.
    """
    if video is not None:
        video = check_video_path(video)
    core, agents = prepare_race(setup)
    n = len(agents)
    if trace is not None:
        trace.start(core, setup.agents)
    recorder = None
    if video is not None:
        from mjrace.render.video import RaceRecorder  # lazy: OpenGL and ffmpeg only for a video

        recorder = RaceRecorder(core, Path(video), video_config or VideoConfig(), list(setup.agents))
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=setup.laps, desc=f"race {'-'.join(setup.agents)}", unit="lap", leave=False)
    shown = 0
    actions = np.zeros((n, 2))
    try:
        while not core.race.finished:
            agent_actions(core, agents, actions)
            core.step(actions)
            if trace is not None:
                trace.record(core)
            if recorder is not None:
                recorder.maybe_capture()
            if bar is not None:
                lead = max(r.laps_completed for r in core.race.records)
                if lead > shown:
                    bar.update(lead - shown)
                    shown = lead
    finally:
        if bar is not None:
            bar.close()
        if recorder is not None:
            recorder.close()
    core.race.finalize_positions()
    cars = []
    for i, rec in enumerate(core.race.records):
        entry = {"agent": setup.agents[i], **rec.summary()}
        entry["start_side"] = "left" if core.start_sides[i] > 0 else "right"
        cars.append(entry)
    winner = core.race.winner
    result = {
        "track": setup.track,
        "car": setup.car,
        "laps": setup.laps,
        "seed": setup.seed,
        "raceline_lap_time_s": lap_estimate(core),
        "winner": None if winner is None else setup.agents[winner],
        "winner_index": winner,
        "cars": cars,
    }
    if trace is not None:
        trace.finish(result)
    core.close()
    return result


def format_table(result: dict[str, Any]) -> str:
    """A plain-text results table, one row per car."""
    cols = [
        ("pos", "position", "{}"), ("agent", "agent", "{}"), ("total s", "total_time_s", "{:.2f}"),
        ("best lap", "best_lap_s", "{:.2f}"), ("mean lap", "mean_lap_s", "{:.2f}"),
        ("laps", "laps_completed", "{}"), ("wall", "wall_collisions", "{}"),
        ("opp behind", "opponent_collisions_from_behind", "{}"),
        ("d raceline m", "mean_raceline_distance_m", "{:.2f}"),
        ("illegal lc", "illegal_lane_changes", "{}"), ("end", "end_reason", "{}"),
    ]
    rows = [[h for h, _, _ in cols]]
    for car in sorted(result["cars"], key=lambda c: c["position"] or 99):
        rows.append([("-" if car[k] is None else f.format(car[k])) for _, k, f in cols])
    widths = [max(len(r[c]) for r in rows) for c in range(len(cols))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(r, widths)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    head = f"track {result['track']}  car {result['car']}  laps {result['laps']}  seed {result['seed']}"
    return head + "\n" + "\n".join(lines)


def write_json_atomic(path: str | os.PathLike, data: Any) -> None:
    """Write ``data`` as JSON to ``path`` through a temporary file and a rename."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2))
    os.replace(tmp, p)


def read_race_log(path: str | os.PathLike) -> dict[str, dict]:
    """The records of a resumable ``races.jsonl`` by their ``id``; a line cut by a kill (not
    JSON) is skipped, so that race runs again."""
    done: dict[str, dict] = {}
    p = Path(path)
    if not p.exists():
        return done
    for line in p.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        done[rec["id"]] = rec
    return done
