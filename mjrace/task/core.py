"""The multi-car racing core shared by the Gymnasium, PettingZoo and dm_control interfaces.

:class:`RaceCore` owns a :class:`~mjrace.sim.world.World`, a :class:`~mjrace.sim.race.Race`, a
:class:`~mjrace.sim.lidar.Lidar`, the CBF shields and an :class:`~mjrace.task.observation.Observer`
(with the high-level targets), and computes, for every car, the paper's observation vector and
reward terms at each control step. The single-agent and multi-agent environments, the learned
agents and the race runner are all views on it.

The observation of each car is the table of :mod:`mjrace.task.observation`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mjrace.control.cbf import CBFShield
from mjrace.sim.lidar import Lidar
from mjrace.sim.race import EndReason, Race
from mjrace.sim.world import World, WorldOptions
from mjrace.task import assets as env_assets
from mjrace.task.config import EnvConfig
from mjrace.task.observation import OBS_FIELDS, Observer
from mjrace.task.reward import FAULT_ENDS, TERMS, checkpoint_distance, reward_terms
from mjrace.vehicle.car_mjcf import LidarLayout

_ZERO_TERMS = dict.fromkeys(TERMS, 0.0)


@dataclass
class StepResult:
    """One control step of every car (arrays over cars)."""

    obs: np.ndarray
    rewards: np.ndarray
    terms: list[dict[str, float]]
    done: np.ndarray
    truncated: np.ndarray
    clipped: np.ndarray


class RaceCore:
    """World + race + lidar + targets + observations + rewards for ``n_cars`` cars.

    Args:
        config: the :class:`EnvConfig`.
        track: an already loaded :class:`~mjrace.tracks.Track` (default: ``config.track``).
        raceline: an already computed racing line (default: computed and cached per track).
    """

    def __init__(self, config: EnvConfig, track=None, raceline=None) -> None:
        self.config = config
        self.track = track if track is not None else env_assets.track(config.track, config.track_scale)
        self.car = env_assets.car(config.car)
        self.raceline = raceline
        if raceline is None:
            self.raceline = env_assets.raceline(self.track, self.car, config.raceline_width_m)
        self.world = World(
            self.track,
            cars=[self.car] * config.n_cars,
            physics_dt=config.physics_dt,
            control_dt=config.control_dt,
            t_s=config.t_s,
            lidar=LidarLayout(n_rays=config.lidar.n_rays, fov=math.radians(config.lidar.fov_deg)),
            options=WorldOptions(road_contact=config.road_contact, load_sensitivity=config.load_sensitivity),
        )
        self.model = self.world.model
        self.data = self.world.data
        self.dt = self.world.control_dt
        self.n_cars = config.n_cars
        self.race = Race(self.track, self.n_cars, config.race)
        self.lidar = Lidar(self.world, config.lidar)
        self._front_list = self.lidar.front_mask.tolist()
        self.n_rays = self.lidar.n_rays
        self.obs_dim = len(OBS_FIELDS) + self.n_rays
        self.observer = Observer(self, config.observation, config.target)
        # The racing-line distance metric always uses the racing line, whatever the observation.
        self._metric = (
            self.observer if config.observation.reference == "raceline"
            else Observer(self, dataclasses.replace(config.observation, reference="raceline"),
                          dataclasses.replace(config.target, source="none"))
        )
        self.shields = self._make_shields()
        #: The cars whose reward terms :meth:`after_step` computes (the others get zero terms
        #: and reward 0): every car by default; the single-agent environments score car 0 only,
        #: the race runner none (nobody reads them there).
        self.scored_cars: tuple[int, ...] = tuple(range(self.n_cars))
        # Geom lookups for contact classification (cached once).
        ngeom = self.model.ngeom
        # as plain lists: _contacts indexes them with Python ints every control step
        self._geom_car_list = [-1] * ngeom
        for i, g in enumerate(self.world.chassis_geom_ids):
            self._geom_car_list[int(g)] = i
        self._geom_wall_list = [False] * ngeom
        for g in self.world.wall_geom_ids:
            self._geom_wall_list[int(g)] = True
        self._prev_e = np.zeros(self.n_cars)
        self.violation_sq = np.zeros(self.n_cars)
        self.interference = np.zeros(self.n_cars)
        self.start_sides = np.ones(self.n_cars)
        self.rng = np.random.default_rng()
        self.n_clipped = 0
        self._pending: tuple[np.ndarray, np.ndarray, list[bool]] | None = None
        #: ``(n_cars, 6)`` car states after the last reset or step (World.car_states()).
        self.states = np.zeros((self.n_cars, 6))
        self.set_t_s(config.t_s)
        if config.cbf.t_s is not None:  # the shield's own curriculum value (ShieldConfig.t_s)
            for sh in self.shields:
                if sh is not None:
                    sh.set_t_s(config.cbf.t_s, tire_t_s=self.world.t_s)

    def _make_shields(self) -> list:
        cfg = self.config.cbf
        if not cfg.enabled:
            return [None] * self.n_cars
        cars = range(self.n_cars) if cfg.cars == "all" else [0]
        return [
            CBFShield(self.track, self.car, cfg.shield, control_dt=self.dt, t_s_init=self.config.t_s)
            if i in cars else None
            for i in range(self.n_cars)
        ]

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, poses: np.ndarray | None = None,
              car0_side: float | None = None) -> np.ndarray:
        """Start a new race; returns the observations ``(n_cars, obs_dim)``.

        ``poses`` overrides the grid; ``car0_side`` (+1 left, -1 right) fixes car 0's grid slot
        instead of drawing it from the seed."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        if poses is None:
            poses, self.start_sides = self.race.grid_poses(self.rng, car0_side)
        self.world.reset(seed=seed, poses=np.asarray(poses, dtype=float))
        states = self.states = self.world.car_states()
        self.race.reset(states)
        self._prev_e = np.array([r.e for r in self.race.records])
        self.violation_sq[:] = 0.0
        self.interference[:] = 0.0
        self.n_clipped = 0
        self._pending = None
        for sh in self.shields:
            if sh is not None:
                sh.reset()
        self.lidar.scan(self.rng)
        if self._metric is not self.observer:
            self._metric.reset(states)
        return self.observer.reset(states).copy()

    # ------------------------------------------------------------------ step
    @staticmethod
    def validate_actions(actions: Any, n_cars: int) -> np.ndarray:
        """Actions as a float ``(n_cars, 2)`` array; ValueError on a wrong shape or NaN/inf."""
        a = np.asarray(actions, dtype=float)
        if a.size != 2 * n_cars:
            raise ValueError(
                f"actions must have shape ({n_cars}, 2) = [throttle, steering] per car, got shape {a.shape}"
            )
        a = a.reshape(n_cars, 2)
        if not all(map(math.isfinite, a.ravel().tolist())):  # cheaper than numpy on 2 to 4 values
            raise ValueError(f"actions must be finite, got {a.tolist()}")
        return a

    def _shield(self, a: np.ndarray) -> bool:
        """Filter the actions of shielded cars in place; record violation and interference.
        Returns whether any car is shielded."""
        states = None
        for i, sh in enumerate(self.shields):
            if sh is None:
                continue
            if states is None:
                states = self.world.car_states()
            u, info = sh.filter(states[i], a[i], s_hint=self.race.records[i].s)
            self.violation_sq[i] = info["violation_left"] ** 2 + info["violation_right"] ** 2
            self.interference[i] = info["interference"]
            a[i] = u
        return states is not None

    def step(self, actions: Any) -> StepResult:
        """Apply ``actions`` ``(n_cars, 2)``, advance one control step, score every car.

        The same as :meth:`before_step`, ``world.advance()`` and :meth:`after_step` (the
        dm_control task calls the halves around its physics step)."""
        self.before_step(actions)
        self.world.advance()
        return self.after_step()

    def before_step(self, actions: Any) -> np.ndarray:
        """First half of :meth:`step`: validate and clip ``actions`` ``(n_cars, 2)``, let the
        cars whose race is over coast, filter through the shields, and write the result into
        the cars' inputs (``world.set_inputs``). Returns the actions the cars will hold."""
        a = self.validate_actions(actions, self.n_cars)
        flat = a.ravel().tolist()
        clipped = np.array([abs(flat[2 * i]) > 1.0 or abs(flat[2 * i + 1]) > 1.0
                            for i in range(self.n_cars)])  # fmt: skip
        if clipped.any():
            self.n_clipped += int(clipped.sum())
            a = np.clip(a, -1.0, 1.0)
        else:
            a = a.copy()  # the caller's array stays untouched
        done_before = [r.done for r in self.race.records]
        if any(done_before):
            # A car that finished keeps driving (RaceConfig.finished_keep_driving); one whose
            # race ended otherwise brakes to a stop, then rolls: braking at a standstill reverses.
            rcfg = self.config.race
            for i, (was_done, rec) in enumerate(zip(done_before, self.race.records)):
                if was_done and not (rcfg.finished_keep_driving and rec.end_reason == EndReason.FINISHED):
                    a[i] = (-1.0, 0.0) if self.states[i, 3] > rcfg.finished_stop_speed_mps else (0.0, 0.0)
        if self._shield(a):
            np.clip(a, -1.0, 1.0, out=a)
        self.world.set_inputs(a, validated=True)
        self._pending = (a, clipped, done_before)
        return a.copy()

    def after_step(self) -> StepResult:
        """Second half of :meth:`step`, once the world has advanced one control step: the race
        update (laps, collisions, ends), the lidar scan, the rewards and the observations."""
        if self._pending is None:
            raise RuntimeError("RaceCore.after_step needs a before_step first")
        a, clipped, done_before = self._pending
        self._pending = None
        n = self.n_cars
        if self.world.diverged:
            self.states = self.world.car_states()
            self.race.abort(EndReason.SIM_DIVERGED)
            terms = [_ZERO_TERMS.copy() for _ in range(n)]
            return StepResult(
                self.observer.obs.copy(), np.zeros(n), terms, np.ones(n, dtype=bool),
                np.zeros(n, dtype=bool), clipped,
            )
        states = self.states = self.world.car_states()
        wall_contact, car_contact = self._contacts()
        if self._metric is not self.observer:
            self._metric.project(states)
        else:
            self.observer.project(states)
        ev = self.race.update(states, self.dt, wall_contact, car_contact, np.abs(self._metric.ref_e))
        self.lidar.scan(self.rng)
        scored = [i for i in self.scored_cars if not done_before[i]]
        terms = [_ZERO_TERMS.copy() for _ in range(n)]
        rewards = np.zeros(n)
        if scored:
            self._score(scored, states, ev, a, terms, rewards)
        self._prev_e = np.array([r.e for r in self.race.records])
        obs = self.observer.update(states)
        done = np.array([r.done and r.end_reason != EndReason.TIME_LIMIT for r in self.race.records])
        truncated = np.array([r.end_reason == EndReason.TIME_LIMIT for r in self.race.records])
        return StepResult(obs.copy(), rewards, terms, done, truncated, clipped)

    def _score(self, scored: list[int], states: np.ndarray, ev, a: np.ndarray,
               terms: list[dict[str, float]], rewards: np.ndarray) -> None:
        """Reward terms of the ``scored`` cars into ``terms`` and ``rewards`` (in place).

        Per scored car only (scalars read from the arrays of that car): cheaper than
        converting every car's arrays, as this runs at every control step."""
        lidar = self.lidar
        rr = lidar.reward_rays
        rows = states.tolist()
        alphas = self.world.slip_angle_rows(rows, scored)
        cfg = self.config.reward
        straight_kappa = self.config.target.straight_kappa
        targets = self.observer.target_values  # still the previous step's targets
        records = self.race.records
        for k, i in enumerate(scored):
            rec, row = records[i], rows[i]
            e_target, v_target = targets[i].tolist()
            crossed = int(ev.checkpoint_crossed[i])
            kappa = self.track.heading_curvature_at(rec.s)[1]
            d_tc = checkpoint_distance(rec.e, row[3], e_target, v_target, cfg) if crossed else 0.0
            t = reward_terms(
                cfg,
                crossed=crossed,
                checkpoint_dt=float(ev.checkpoint_dt[i]),
                d_tc=d_tc,
                on_straight=abs(kappa) < straight_kappa,
                lateral_rate=(rec.e - float(self._prev_e[i])) / self.dt,
                ray_ranges=lidar.ranges[i, rr].tolist(),
                ray_hits=lidar.hits[i, rr].tolist(),
                front=self._front_list,
                speed=row[3],
                v_target=v_target,
                throttle=float(a[i, 0]),
                alpha_f=alphas[k][0],
                alpha_r=alphas[k][1],
                violation_sq=float(self.violation_sq[i]),
                progress=float(ev.progress_delta[i]),
                crashed=rec.done and rec.end_reason in FAULT_ENDS,  # ended in this step
                illegal_lane_change=bool(ev.illegal_lane_change[i]),
            )
            terms[i] = t
            rewards[i] = sum(t.values())

    # ------------------------------------------------------------------ pieces
    def _contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """``(wall (n,), cars (n, n))``: which cars touched a wall, which touched each other in
        any physics step of the last control step (:attr:`~mjrace.sim.world.World.step_contacts`).

        A plain loop over the few contacts (Python lists of the geom classes, cached at build):
        cheaper than a dozen small numpy operations at every control step.
        """
        n = self.n_cars
        wall = np.zeros(n, dtype=bool)
        cars = np.zeros((n, n), dtype=bool)
        car_of, is_wall = self._geom_car_list, self._geom_wall_list
        for g1, g2 in self.world.step_contacts:
            c1, c2 = car_of[g1], car_of[g2]
            if c1 >= 0:
                if c2 >= 0:
                    cars[c1, c2] = cars[c2, c1] = True
                elif is_wall[g2]:
                    wall[c1] = True
            elif c2 >= 0 and is_wall[g1]:
                wall[c2] = True
        return wall, cars

    # ------------------------------------------------------------------ info
    @property
    def observations(self) -> np.ndarray:
        """``(n_cars, obs_dim)`` current observations of the environment's observer."""
        return self.observer.obs

    @property
    def target_values(self) -> np.ndarray:
        """``(n_cars, 2)`` current high-level targets (lane offset e on the centerline, speed)."""
        return self.observer.target_values

    def car_info(self, i: int) -> dict[str, Any]:
        """Race figures of car ``i`` for ``info`` dicts."""
        rec = self.race.records[i]
        return {
            "progress_m": rec.progress,
            "s_m": rec.s,
            "e_m": rec.e,
            "lap": rec.laps_completed,
            "lap_times_s": list(rec.lap_times),
            "checkpoints": rec.checkpoints_passed,
            "wall_collisions": rec.wall_collisions,
            "opponent_collisions": rec.opponent_collisions,
            "opponent_collisions_from_behind": rec.opponent_collisions_from_behind,
            "illegal_lane_changes": rec.illegal_lane_changes,
            "position": rec.position,
            "end_reason": rec.end_reason,
            "time_s": self.race.time,
            "t_s": self.world.t_s,
        }

    def set_t_s(self, t_s: float, tire: bool = True, cbf: bool = True) -> None:
        """Set the curriculum parameter: tire model (eq. 4) and CBF lambdas (eq. 6), no recompile."""
        t_s = float(t_s)
        if tire:
            self.world.set_tire_scale(t_s)
        if cbf:
            for sh in self.shields:
                if sh is not None:
                    sh.set_t_s(t_s, tire_t_s=self.world.t_s)
        self.t_s = t_s

    def close(self) -> None:
        self.world.close()
