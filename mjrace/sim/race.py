"""Race bookkeeping: start grid, checkpoints, laps, lap times, collisions, episode ends.

Everything here is geometry on a :class:`~mjrace.tracks.Track` plus the contact list of a
:class:`~mjrace.sim.world.World`; it does not step physics. A :class:`Race` is updated once per
control step with :meth:`Race.update` and keeps, per car:

* ``progress`` — unwrapped arc length driven since the start line (laps * length + s), metres;
* checkpoint crossings (checkpoints every ``checkpoint_spacing_m`` from the start line), laps and
  lap times, the finishing time and order;
* collision *events* (a contact that starts; a contact lasting many steps counts once) with a wall
  and with another car, from the contacts of every physics step of the control step
  (:attr:`~mjrace.sim.world.World.step_contacts`), and rear-end attribution: when car *i* touches car *j* while *j* is ahead
  of *i* (in progress and in *i*'s forward cone), *i* hit *j* from behind;
* off-track, wrong-way and stuck detection;
* illegal lane changes (:mod:`mjrace.sim.lane_rule`).

Every reason a car's episode ends is a string constant of :class:`EndReason`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mjrace.errors import ConfigError
from mjrace.sim.lane_rule import LaneChangeRule
from mjrace.tracks import Track


class EndReason:
    """Why an episode (or one car's race) ended. Stored in ``info["end_reason"]``."""

    FINISHED = "race_finished"
    OFF_TRACK = "off_track"
    WRONG_WAY = "wrong_way"
    STUCK = "stuck"
    WALL = "wall_collision"
    TIME_LIMIT = "time_limit"
    SIM_DIVERGED = "sim_diverged"
    #: every reason, in a fixed order (the training logs have one column per reason)
    ALL = (FINISHED, OFF_TRACK, WRONG_WAY, STUCK, WALL, TIME_LIMIT, SIM_DIVERGED)


@dataclass(frozen=True)
class RaceConfig:
    """Rules and detection thresholds of a race.

    Attributes:
        laps: laps to complete; the race ends when a car completes them (winner) and the
            other cars finish theirs or the time limit passes.
        checkpoint_spacing_m: spacing of checkpoints along the centerline from the start line
            (rounded so that an integer number fits in one lap).
        grid_offset_m: lateral offset of the start slots from the centerline (left slot at
            ``+grid_offset_m``, right slot at ``-grid_offset_m``).
        grid_s_m: arc length of the grid (0 is on the start line).
        grid_speed_mps: initial forward speed of the cars.
        random_start_side: draw the ego car's slot (left/right) with equal chance from the seed;
            otherwise car 0 takes the left slot.
        max_time_s: time limit of the episode (truncation), seconds.
        off_track_margin_m: a car whose centre is further than this beyond a track boundary is
            off track (only possible with no walls or after a crash through one).
        wrong_way_distance_m: a car that has driven this far backwards from its best progress is
            going the wrong way.
        stuck_speed_mps: below this speed a car counts as not moving...
        stuck_time_s: ...and after this long without moving it is stuck.
        stuck_grace_s: no stuck detection in the first seconds of the race (standing start).
        stall_time_s: a car whose best progress has not grown by ``stall_progress_m`` within this
            many seconds is stuck too (0 disables). This catches a car that creeps or dithers
            without ever standing still, e.g. one held off the walls by a safety shield.
        stall_progress_m: progress that resets the stall timer, metres.
        rear_end_cone_deg: half-angle of the forward cone in which the other car must be for a
            contact to count as hitting it from behind.
        end_on_wall_collision: end a car's episode at its first wall collision.
        contact_merge_s: a contact that starts within this long after the last control step in
            which the same car touched a wall (or the same two cars touched) is the same
            collision: a car grazing a wall bounces off and back within 2-3 control steps
            (contacts 40 ms apart at the same place), one collision counted twice.
        finish_all: after the winner finishes, keep racing until every car finishes (otherwise the
            race ends with the winner).
        finished_keep_driving: a car that has completed its laps keeps being driven by its agent
            (a lap at race pace) until the race ends. Stopped behind the finish line, on the racing
            line, it was in the way of the cars still racing: in 250 generated-track races 279 of
            mcts-lqr's 400 wall contacts came after lqr had finished and braked there.
        finished_stop_speed_mps: a car whose race is over otherwise (stuck, wrong way, off track,
            or any end with ``finished_keep_driving`` off) brakes until its forward speed is
            below this, then rolls with no input (``RaceCore``: a brake held at a standstill
            would reverse it). Collisions after a car's race is over are not counted for it.
        lane_rule_lanes: lanes per checkpoint for counting illegal lane changes
            (:class:`~mjrace.sim.lane_rule.LaneChangeRule`).
        lane_rule_straight_kappa: |curvature| (1/m) under which a checkpoint counts as on a
            straight for the lane-change rule.
        lane_rule_range_m: a lane change on a straight is illegal only while another car is
            within this distance along the track.
    """

    laps: int = 3
    checkpoint_spacing_m: float = 10.0
    grid_offset_m: float = 1.5
    grid_s_m: float = 0.0
    grid_speed_mps: float = 0.0
    random_start_side: bool = True
    max_time_s: float = 300.0
    off_track_margin_m: float = 1.0
    wrong_way_distance_m: float = 15.0
    stuck_speed_mps: float = 0.3
    stuck_time_s: float = 3.0
    stuck_grace_s: float = 2.0
    stall_time_s: float = 0.0
    stall_progress_m: float = 2.0
    rear_end_cone_deg: float = 45.0
    end_on_wall_collision: bool = False
    contact_merge_s: float = 0.1
    finish_all: bool = True
    finished_keep_driving: bool = True
    finished_stop_speed_mps: float = 0.5
    lane_rule_lanes: int = 5
    lane_rule_straight_kappa: float = 0.02
    lane_rule_range_m: float = 25.0

    def __post_init__(self) -> None:
        if self.laps < 1:
            raise ConfigError(f"RaceConfig.laps must be >= 1, got {self.laps}")
        if self.checkpoint_spacing_m <= 0:
            raise ConfigError(
                f"RaceConfig.checkpoint_spacing_m must be positive, got {self.checkpoint_spacing_m}"
            )
        if self.stall_time_s < 0 or self.stall_progress_m <= 0:
            raise ConfigError(
                f"RaceConfig.stall_time_s must be >= 0 and stall_progress_m > 0, got "
                f"{self.stall_time_s}, {self.stall_progress_m}"
            )
        if self.max_time_s <= 0:
            raise ConfigError(f"RaceConfig.max_time_s must be positive, got {self.max_time_s}")
        if not self.contact_merge_s >= 0:
            raise ConfigError(f"RaceConfig.contact_merge_s must be >= 0, got {self.contact_merge_s}")
        if self.lane_rule_lanes < 1:
            raise ConfigError(f"RaceConfig.lane_rule_lanes must be >= 1, got {self.lane_rule_lanes}")


@dataclass
class CarRecord:
    """The race record of one car (all counters are events, not steps)."""

    progress: float = 0.0
    best_progress: float = 0.0
    s: float = 0.0
    e: float = 0.0
    checkpoints_passed: int = 0
    last_checkpoint_time: float = 0.0
    checkpoint_times: list[float] = field(default_factory=list)
    laps_completed: int = 0
    lap_times: list[float] = field(default_factory=list)
    lap_start_time: float = 0.0
    finish_time: float | None = None
    position: int | None = None
    wall_collisions: int = 0
    opponent_collisions: int = 0
    opponent_collisions_from_behind: int = 0
    times_hit_from_behind: int = 0
    still_time: float = 0.0
    stall_progress: float = 0.0
    stall_since: float = 0.0
    done: bool = False
    end_reason: str | None = None
    raceline_distance_sum: float = 0.0
    raceline_distance_n: int = 0
    illegal_lane_changes: int = 0

    @property
    def mean_raceline_distance(self) -> float:
        return self.raceline_distance_sum / max(self.raceline_distance_n, 1)

    def summary(self) -> dict:
        """Per-car metrics with the keys used by ``mjrace race --json``."""
        laps = self.lap_times
        return {
            "position": self.position,
            "total_time_s": self.finish_time,
            "best_lap_s": min(laps) if laps else None,
            "last_lap_s": laps[-1] if laps else None,
            "mean_lap_s": float(np.mean(laps)) if laps else None,
            "lap_times_s": list(laps),
            "laps_completed": self.laps_completed,
            "wall_collisions": self.wall_collisions,
            "opponent_collisions": self.opponent_collisions,
            "opponent_collisions_from_behind": self.opponent_collisions_from_behind,
            "mean_raceline_distance_m": self.mean_raceline_distance,
            "progress_m": self.progress,
            "end_reason": self.end_reason,
            "illegal_lane_changes": self.illegal_lane_changes,
        }


@dataclass
class StepEvents:
    """What happened to each car during the last :meth:`Race.update` (arrays over cars)."""

    checkpoint_crossed: np.ndarray
    checkpoint_dt: np.ndarray
    lap_completed: np.ndarray
    wall_hit: np.ndarray
    opponent_hit: np.ndarray
    rear_end: np.ndarray
    progress_delta: np.ndarray
    illegal_lane_change: np.ndarray
    """The car's checkpoint crossing in this step was an illegal lane change
    (:class:`~mjrace.sim.lane_rule.LaneChangeRule`), counted in its record."""


class Race:
    """Bookkeeping of one race on ``track`` for ``n_cars`` cars.

    Args:
        track: the track (its centerline defines progress and checkpoints).
        n_cars: number of cars.
        config: the race rules.
    """

    def __init__(self, track: Track, n_cars: int, config: RaceConfig | None = None) -> None:
        self.track = track
        self.n_cars = n_cars
        self.config = config or RaceConfig()
        n_cp = max(1, int(round(track.length / self.config.checkpoint_spacing_m)))
        self.n_checkpoints = n_cp
        self.checkpoint_length = track.length / n_cp
        self.checkpoint_s = np.arange(n_cp) * self.checkpoint_length
        self._cos_cone = float(np.cos(np.deg2rad(self.config.rear_end_cone_deg)))
        self.records: list[CarRecord] = []
        self.time = 0.0
        self._wall_contact = np.zeros(n_cars, dtype=bool)
        self._car_contact = np.zeros((n_cars, n_cars), dtype=bool)
        # time of the last control step in contact (a wall per car, each pair of cars)
        self._wall_last_t = np.full(n_cars, -np.inf)
        self._car_last_t = np.full((n_cars, n_cars), -np.inf)
        self.finish_order: list[int] = []
        self.lane_rule = self._make_lane_rule()
        self.reset()

    def _make_lane_rule(self) -> LaneChangeRule:
        cfg = self.config
        return LaneChangeRule(self.track, self.checkpoint_s, self.n_cars, cfg.lane_rule_lanes,
                              cfg.lane_rule_straight_kappa, cfg.lane_rule_range_m)

    # ---------------------------------------------------------------- grid
    def grid_poses(
        self, rng: np.random.Generator | None = None, car0_side: float | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Start poses ``(n_cars, 4)`` = ``(x, y, yaw, vx)`` and the slot side of each car.

        Cars stand side by side at the same longitudinal position; with two cars, car 0 takes the
        left or the right slot with equal chance (from ``rng``) when ``random_start_side``, or
        the slot ``car0_side`` (+1 left, -1 right) when given (an evaluation that must cover both
        sides). Extra cars line up in further rows 2 car lengths behind. Returns
        ``(poses, sides)`` with ``sides[i]`` = +1 (left) or -1 (right).
        """
        cfg = self.config
        sides = np.array([1.0 if i % 2 == 0 else -1.0 for i in range(self.n_cars)])
        if car0_side is not None:
            if car0_side not in (1.0, -1.0):
                raise ConfigError(f"car0_side must be +1 (left) or -1 (right), got {car0_side!r}")
            sides = sides * float(car0_side)
        elif cfg.random_start_side and rng is not None and rng.random() < 0.5:
            sides = -sides
        poses = np.zeros((self.n_cars, 4))
        for i in range(self.n_cars):
            row = i // 2
            s = cfg.grid_s_m - row * 6.0 * cfg.grid_offset_m
            e = sides[i] * cfg.grid_offset_m
            xy = self.track.to_cartesian(np.array(s), np.array(e))
            poses[i] = [xy[0], xy[1], float(self.track.heading(np.array(s))), cfg.grid_speed_mps]
        return poses, sides

    # ---------------------------------------------------------------- state
    def reset(self, states: np.ndarray | None = None) -> None:
        """Clear the records; with ``states`` ``(n_cars, >=2)``, start progress at their s."""
        self.time = 0.0
        self.records = [CarRecord() for _ in range(self.n_cars)]
        self._wall_contact[:] = False
        self._car_contact[:] = False
        self._wall_last_t[:] = -np.inf
        self._car_last_t[:] = -np.inf
        self.finish_order = []
        cfg = self.config
        if self.lane_rule.params != (cfg.lane_rule_lanes, cfg.lane_rule_straight_kappa, cfg.lane_rule_range_m):
            self.lane_rule = self._make_lane_rule()  # the config was replaced since
        self.lane_rule.reset()
        if states is not None:
            st = np.asarray(states)
            s, e = self.track.to_frenet(st[:, :2], yaw=st[:, 2])  # the branch each car points along
            for i, rec in enumerate(self.records):
                d = float(self.track.progress_delta(s[i], 0.0))
                rec.s, rec.e = float(s[i]), float(e[i])
                rec.progress = rec.best_progress = d
                # Checkpoints already behind a car starting ahead of the line don't count.
                rec.checkpoints_passed = max(0, int(np.floor(d / self.checkpoint_length)))

    @property
    def winner(self) -> int | None:
        return self.finish_order[0] if self.finish_order else None

    @property
    def finished(self) -> bool:
        """True when the race is over (every car done, or the winner done and not finish_all)."""
        if all(r.done for r in self.records):
            return True
        return bool(self.finish_order) and not self.config.finish_all

    # ---------------------------------------------------------------- update
    def update(
        self,
        states: np.ndarray,
        dt: float,
        wall_contact: np.ndarray,
        car_contact: np.ndarray,
        raceline_distance: np.ndarray | None = None,
    ) -> StepEvents:
        """Advance the bookkeeping by one control step.

        Args:
            states: ``(n_cars, 6)`` car states ``x, y, yaw, vx, vy, omega`` after the step.
            dt: control period in seconds.
            wall_contact: ``(n_cars,)`` bool, car touches a wall now.
            car_contact: ``(n_cars, n_cars)`` bool symmetric, cars touch each other now.
            raceline_distance: ``(n_cars,)`` lateral distance to the racing line (for the metric).
        """
        n = self.n_cars
        self.time += dt
        t = self.time
        cfg = self.config
        cp_len = self.checkpoint_length
        L = self.track.length
        half = 0.5 * L
        ev = StepEvents(
            checkpoint_crossed=np.zeros(n, dtype=int),
            checkpoint_dt=np.zeros(n),
            lap_completed=np.zeros(n, dtype=bool),
            wall_hit=np.zeros(n, dtype=bool),
            opponent_hit=np.zeros(n, dtype=bool),
            rear_end=np.zeros(n, dtype=bool),
            progress_delta=np.zeros(n),
            illegal_lane_change=np.zeros(n, dtype=bool),
        )
        rows = states.tolist()
        track = self.track
        racing = [not r.done for r in self.records]  # collisions count only while racing
        for i, rec in enumerate(self.records):
            s_i, e_i = track.project_near(rows[i][0], rows[i][1], rec.s)
            d = (s_i - rec.s + half) % L - half
            rec.s, rec.e = s_i, e_i
            ev.progress_delta[i] = d
            if rec.done:
                continue
            rec.progress += d
            rec.best_progress = max(rec.best_progress, rec.progress)
            if raceline_distance is not None:
                rec.raceline_distance_sum += float(raceline_distance[i])
                rec.raceline_distance_n += 1
            # Checkpoint n (n >= 1) sits at unwrapped progress n * cp_len; n = 0 is the start.
            while not rec.done and rec.progress >= (rec.checkpoints_passed + 1) * cp_len:
                rec.checkpoints_passed += 1
                ev.checkpoint_crossed[i] += 1
                ev.checkpoint_dt[i] = t - rec.last_checkpoint_time
                rec.last_checkpoint_time = t
                rec.checkpoint_times.append(t)
                if rec.checkpoints_passed % self.n_checkpoints == 0:
                    rec.laps_completed += 1
                    rec.lap_times.append(t - rec.lap_start_time)
                    rec.lap_start_time = t
                    ev.lap_completed[i] = True
                    if rec.laps_completed >= cfg.laps:
                        rec.finish_time = t
                        self._end(rec, EndReason.FINISHED)
                        self.finish_order.append(i)
                        rec.position = len(self.finish_order)
            # stuck / wrong way / off track
            speed = math.hypot(rows[i][3], rows[i][4])
            if t > cfg.stuck_grace_s and speed < cfg.stuck_speed_mps:
                rec.still_time += dt
            else:
                rec.still_time = 0.0
            if rec.done:
                continue
            if rec.best_progress >= rec.stall_progress + cfg.stall_progress_m:
                rec.stall_progress, rec.stall_since = rec.best_progress, t
            stalled = cfg.stall_time_s > 0 and t > cfg.stuck_grace_s and t - rec.stall_since > cfg.stall_time_s
            if rec.still_time >= cfg.stuck_time_s or stalled:
                self._end(rec, EndReason.STUCK)
            elif rec.best_progress - rec.progress > cfg.wrong_way_distance_m:
                self._end(rec, EndReason.WRONG_WAY)
            else:
                wl, wr = track.widths_at(s_i)
                if e_i > wl + cfg.off_track_margin_m or -e_i > wr + cfg.off_track_margin_m:
                    self._end(rec, EndReason.OFF_TRACK)
        # collision events (rising edges)
        wall_contact = np.asarray(wall_contact, dtype=bool)
        merge = t - cfg.contact_merge_s
        new_wall = wall_contact & ~self._wall_contact & (self._wall_last_t < merge)
        self._wall_contact = wall_contact.copy()
        self._wall_last_t[wall_contact] = t
        car_contact = np.asarray(car_contact, dtype=bool)
        new_car = car_contact & ~self._car_contact & (self._car_last_t < merge)
        self._car_contact = car_contact.copy()
        self._car_last_t[car_contact] = t
        for i, rec in enumerate(self.records):
            if new_wall[i] and racing[i]:
                rec.wall_collisions += 1
                ev.wall_hit[i] = True
                if cfg.end_on_wall_collision and not rec.done:
                    self._end(rec, EndReason.WALL)
        for i in range(n):
            for j in range(i + 1, n):
                if not new_car[i, j]:
                    continue
                for a in (i, j):
                    if racing[a]:
                        self.records[a].opponent_collisions += 1
                        ev.opponent_hit[a] = True
                striker = self._rear_end_striker(states, i, j)
                if striker is not None and racing[striker]:
                    victim = j if striker == i else i
                    self.records[striker].opponent_collisions_from_behind += 1
                    self.records[victim].times_hit_from_behind += 1
                    ev.rear_end[striker] = True
        if t >= cfg.max_time_s:
            for rec in self.records:
                if not rec.done:
                    self._end(rec, EndReason.TIME_LIMIT)
        for i, rec in enumerate(self.records):
            if ev.checkpoint_crossed[i]:  # passed a checkpoint in this step
                gaps = [abs(o.progress - rec.progress) for j, o in enumerate(self.records) if j != i]
                near = bool(gaps) and min(gaps) < self.lane_rule.range_m
                if self.lane_rule.update(i, rec.checkpoints_passed, rec.e, near):
                    rec.illegal_lane_changes += 1
                    ev.illegal_lane_change[i] = True
        return ev

    def _end(self, rec: CarRecord, reason: str) -> None:
        rec.done = True
        rec.end_reason = reason

    def _rear_end_striker(self, states: np.ndarray, i: int, j: int) -> int | None:
        """Which of cars ``i``, ``j`` hit the other from behind (None: side-by-side contact)."""
        pi, pj = self.records[i].progress, self.records[j].progress
        behind, ahead = (i, j) if pi < pj else (j, i)
        rel = states[ahead, :2] - states[behind, :2]
        dist = float(np.hypot(*rel))
        if dist < 1e-9:
            return None
        yaw = states[behind, 2]
        fwd = (np.cos(yaw) * rel[0] + np.sin(yaw) * rel[1]) / dist
        return behind if fwd >= self._cos_cone else None

    def abort(self, reason: str) -> None:
        """End every car's race (e.g. :attr:`EndReason.SIM_DIVERGED`)."""
        for rec in self.records:
            if not rec.done:
                self._end(rec, reason)

    def finalize_positions(self) -> list[int]:
        """Assign positions to cars that did not finish, by progress; returns the full order."""
        order = list(self.finish_order)
        rest = [i for i in range(self.n_cars) if i not in order]
        rest.sort(key=lambda i: -self.records[i].progress)
        for i in rest:
            order.append(i)
            self.records[i].position = len(order)
        return order

    def summary(self) -> list[dict]:
        return [rec.summary() for rec in self.records]
