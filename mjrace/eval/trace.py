"""An optional per-step record of a race: where each car was, how fast, and what happened.

:func:`mjrace.eval.race_runner.run_race` fills a :class:`RaceTrace` only when one is passed
(``mjrace race --plot``); without it the race runs exactly as before. The trace holds, per
control step, every car's position and speed, and a list of :class:`TraceEvent` (wall hits,
car-to-car contacts, overtakes) with their time and place, for :mod:`mjrace.eval.race_plot`.

Events come from the race's own counters (:class:`mjrace.sim.race.CarRecord`): a wall or car
contact is an event when the car's counter grows during the step, so a trace shows exactly the
collisions the results count. An overtake is a change in the order of two racing cars' progress
along the centerline: car *i* overtakes car *j* when it gets ``overtake_margin_m`` ahead of *j*
after having been at least that far behind (the margin keeps side-by-side running from counting
as many overtakes). Cars whose race is over (finished, stuck, ...) take part in no overtake.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Columns of :meth:`RaceTrace.write_csv`, one row per recorded control step and car.
CSV_COLUMNS = ("t", "car", "agent", "x", "y", "z", "yaw", "vx", "vy", "omega", "throttle", "steering",
               "progress_m", "s_m", "lap")

#: Kinds of :class:`TraceEvent`.
EVENT_KINDS = ("wall", "contact", "rear_end", "overtake")


@dataclass(frozen=True)
class TraceEvent:
    """Something that happened to car ``car`` at time ``time`` at ``(x, y)``.

    Attributes:
        kind: ``"wall"`` (hit a wall), ``"contact"`` (touched another car side by side or was hit),
            ``"rear_end"`` (hit another car from behind) or ``"overtake"`` (passed ``other``).
        time: race time in seconds.
        car: the car's index.
        x: the car's position, metres.
        y: see ``x``.
        other: the other car of an overtake (``None`` for the other kinds: the race counts
            contacts per car, not per pair).
    """

    kind: str
    time: float
    car: int
    x: float
    y: float
    other: int | None = None


@dataclass
class RaceTrace:
    """The per-step record of one race, filled by :func:`~mjrace.eval.race_runner.run_race`.

    Attributes:
        overtake_margin_m: lead (metres of progress) a car must gain on another it was behind by
            as much for the pass to count as an overtake.
        agents: agent names, one per car (set when the race starts).
        track: the :class:`~mjrace.tracks.Track` raced on (set when the race starts).
        raceline_xy: ``(M, 2)`` racing line, if the race had one.
        time: ``(T,)`` race time at each recorded step (the start, then after every step).
        xy: ``(T, n_cars, 2)`` car positions.
        speed: ``(T, n_cars)`` car speeds ``hypot(vx, vy)``, m/s.
        racing: ``(T, n_cars)`` bool, the car's race was still on at the step's start (false
            once it finished or was stopped: the plots leave that part out).
        events: every :class:`TraceEvent`, in time order.
        result: the race's results dict (as returned by ``run_race``), set when it ends.
    """

    overtake_margin_m: float = 1.0
    agents: list[str] = field(default_factory=list)
    track: Any = None
    raceline_xy: np.ndarray | None = None
    time: np.ndarray = field(default_factory=lambda: np.zeros(0))
    xy: np.ndarray = field(default_factory=lambda: np.zeros((0, 0, 2)))
    speed: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    racing: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))
    events: list[TraceEvent] = field(default_factory=list)
    result: dict[str, Any] | None = None

    # Growing buffers while the race runs (lists of Python floats: cheap to append).
    _t: list[float] = field(default_factory=list, repr=False)
    #: per step, per car: the values of CSV_COLUMNS after ``t, car, agent`` (x, y, z, yaw, vx,
    #: vy, omega, throttle, steering, progress_m, s_m, lap); kept after finish for write_csv
    _rows: list[list[tuple]] = field(default_factory=list, repr=False)
    _racing: list[list[bool]] = field(default_factory=list, repr=False)
    _done: list[bool] = field(default_factory=list, repr=False)
    _counts: list[tuple[int, int, int]] = field(default_factory=list, repr=False)
    _ahead: dict[tuple[int, int], int] = field(default_factory=dict, repr=False)

    @property
    def n_cars(self) -> int:
        return len(self.agents)

    def start(self, core, agents: list[str] | tuple[str, ...]) -> None:
        """Clear the trace and record the start grid of ``core`` (a reset RaceCore)."""
        self.agents = list(agents)
        self.track = core.track
        xy = getattr(core.raceline, "xy", None)
        self.raceline_xy = None if xy is None else np.asarray(xy, dtype=float)
        self.events = []
        self.result = None
        self._t, self._rows, self._racing, self._ahead = [], [], [], {}
        self._counts = [self._count(r) for r in core.race.records]
        self._done = [r.done for r in core.race.records]
        self._sample(core)

    @staticmethod
    def _count(rec) -> tuple[int, int, int]:
        return (rec.wall_collisions, rec.opponent_collisions, rec.opponent_collisions_from_behind)

    def _sample(self, core) -> None:
        self._t.append(float(core.race.time))
        world = core.world
        z = world.data.xpos[world.car_body_ids, 2].tolist()
        self._rows.append([
            (x, y, zi, yaw, vx, vy, om, u[0], u[1], r.progress, r.s, r.laps_completed)
            for (x, y, yaw, vx, vy, om), zi, u, r in zip(core.states.tolist(), z,
                                                           world.last_actions.tolist(), core.race.records)
        ])
        self._racing.append([not d for d in self._done])
        self._done = [r.done for r in core.race.records]

    def record(self, core) -> None:
        """Record the state after one control step and the events of that step."""
        self._sample(core)
        t = self._t[-1]
        row = self._rows[-1]
        recs = core.race.records
        for i, rec in enumerate(recs):
            wall, car, behind = self._count(rec)
            w0, c0, b0 = self._counts[i]
            x, y = row[i][0], row[i][1]
            if wall > w0:
                self.events.append(TraceEvent("wall", t, i, x, y))
            if behind > b0:
                self.events.append(TraceEvent("rear_end", t, i, x, y))
            elif car > c0:
                self.events.append(TraceEvent("contact", t, i, x, y))
            self._counts[i] = (wall, car, behind)
        margin = self.overtake_margin_m
        for i in range(len(recs)):
            for j in range(i + 1, len(recs)):
                if recs[i].done or recs[j].done:
                    continue
                gap = recs[i].progress - recs[j].progress
                if abs(gap) < margin:
                    continue
                ahead = i if gap > 0 else j
                before = self._ahead.get((i, j))
                self._ahead[(i, j)] = ahead
                if before is not None and before != ahead:
                    behind = j if ahead == i else i
                    self.events.append(TraceEvent("overtake", t, ahead, row[ahead][0],
                                                  row[ahead][1], other=behind))

    def finish(self, result: dict[str, Any]) -> None:
        """Turn the buffers into arrays and keep the race's results."""
        self.time = np.asarray(self._t, dtype=float)
        n_t = len(self._t)
        self.xy = np.asarray([[c[:2] for c in cars] for cars in self._rows], dtype=float).reshape(n_t, self.n_cars, 2)
        self.speed = np.asarray([[math.hypot(c[4], c[5]) for c in cars] for cars in self._rows],
                                dtype=float).reshape(n_t, self.n_cars)
        self.racing = np.asarray(self._racing, dtype=bool).reshape(n_t, self.n_cars)
        self.result = result
        self._t, self._racing = [], []

    def write_csv(self, path) -> None:
        """Write every recorded step of every car as CSV (:data:`CSV_COLUMNS`): race time, car
        index and agent, position (z: the car body's height), yaw, body-frame velocities, the
        throttle and steering the car held during the step that led there (normalised, as
        applied after clipping and any shield), progress along the centerline (unwrapped) and
        the centerline ``s``, laps completed."""
        import csv
        from pathlib import Path

        times = self._t if self._t else self.time.tolist()
        with Path(path).open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(CSV_COLUMNS)
            for t, cars in zip(times, self._rows):
                for i, row in enumerate(cars):
                    w.writerow([f"{t:.2f}", i, self.agents[i], *(f"{v:.6g}" for v in row[:-1]), row[-1]])

    def events_of(self, car: int, kind: str | None = None) -> list[TraceEvent]:
        """Events of car ``car`` (of one ``kind`` when given)."""
        return [e for e in self.events if e.car == car and (kind is None or e.kind == kind)]
