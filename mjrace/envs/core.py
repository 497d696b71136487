"""The multi-car racing core shared by the Gymnasium, PettingZoo and dm_control interfaces.

:class:`RaceCore` owns a :class:`~mjrace.sim.world.World`, a :class:`~mjrace.sim.race.Race`, a
:class:`~mjrace.sim.lidar.Lidar` and the high-level targets, and computes, for every car, the
paper's observation vector and reward terms at each control step. The single-agent and
multi-agent environments are thin views on it.

Observation of car *i* (``OBS_FIELDS``; all normalised by :class:`ObservationConfig` scales and
clipped to ``[-clip, clip]``):

=====  ==============  ==================================================================
index  name            meaning
=====  ==============  ==================================================================
0      vx              body-frame forward speed / v_scale
1      vy              body-frame lateral speed / vy_scale
2      omega           yaw rate / omega_scale
3      e1              signed lateral offset (left +) from the reference line / e_scale
4      e2              heading error to the reference line / pi
5      opp_dx          opponent position ahead in the ego frame / opponent_range (clipped)
6      opp_dy          opponent position to the left in the ego frame / opponent_range
7      target_de       target lane centre minus the car's lateral position / e_scale
8      target_v        target speed / v_scale
9...   lidar_k         ray k range / lidar range (k = 0 is the leftmost ray)
=====  ==============  ==================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from mjrace.envs.config import EnvConfig
from mjrace.envs.reward import TERMS, checkpoint_distance, reward_terms
from mjrace.sim.lidar import Lidar
from mjrace.sim.race import EndReason, Race

OBS_FIELDS = ("vx", "vy", "omega", "e1", "e2", "opp_dx", "opp_dy", "target_de", "target_v")


def _wrap_angle(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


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
        from mjrace.envs import assets as env_assets
        from mjrace.sim.world import World

        self.config = config
        self.track = track if track is not None else env_assets.track(config.track, config.track_scale)
        self.car = env_assets.car(config.car)
        self.raceline = raceline
        if raceline is None and (
            config.observation.reference == "raceline" or config.target.source != "none"
        ):
            self.raceline = env_assets.raceline(self.track, self.car, config.raceline_width_m)
        self.world = World(
            self.track,
            cars=[self.car] * config.n_cars,
            physics_dt=config.physics_dt,
            control_dt=config.control_dt,
            t_s=config.t_s,
        )
        self.model = self.world.model
        self.data = self.world.data
        self.dt = self.world.control_dt
        self.n_cars = config.n_cars
        self.race = Race(self.track, self.n_cars, config.race)
        self.lidar = Lidar(self.world, config.lidar)
        self.n_rays = self.lidar.n_rays
        self.obs_dim = len(OBS_FIELDS) + self.n_rays
        self.reference = self.raceline.path if config.observation.reference == "raceline" else self.track
        from mjrace.envs.targets import make_target_provider

        self.targets = make_target_provider(config.target, self)
        # Geom lookups for contact classification (cached once).
        ngeom = self.model.ngeom
        self._geom_car = np.full(ngeom, -1, dtype=int)
        self._geom_car[np.asarray(self.world.chassis_geom_ids, dtype=int)] = np.arange(self.n_cars)
        self._geom_wall = np.zeros(ngeom, dtype=bool)
        self._geom_wall[np.asarray(self.world.wall_geom_ids, dtype=int)] = True
        self._ref_s = np.zeros(self.n_cars)
        self._ref_e = np.zeros(self.n_cars)
        self._ref_psi = np.zeros(self.n_cars)
        self._prev_e = np.zeros(self.n_cars)
        self._obs = np.zeros((self.n_cars, self.obs_dim), dtype=np.float32)
        self._targets = np.zeros((self.n_cars, 2))
        self.violation_sq = np.zeros(self.n_cars)
        self.start_sides = np.ones(self.n_cars)
        self.rng = np.random.default_rng()
        self.n_clipped = 0

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, poses: np.ndarray | None = None) -> np.ndarray:
        """Start a new race; returns the observations ``(n_cars, obs_dim)``."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        if poses is None:
            poses, self.start_sides = self.race.grid_poses(self.rng)
        self.world.reset(seed=seed, poses=np.asarray(poses, dtype=float))
        states = self.world.car_states()
        self.race.reset(states)
        self._ref_s = self.reference.to_frenet(states[:, :2])[0]
        self._project_reference(states)
        self._prev_e = np.array([r.e for r in self.race.records])
        self.violation_sq[:] = 0.0
        self.n_clipped = 0
        self.targets.reset()
        self._targets = self.targets.update(states)
        self.lidar.scan(self.rng)
        self._compute_obs(states)
        return self._obs.copy()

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
        if not np.all(np.isfinite(a)):
            raise ValueError(f"actions must be finite, got {a.tolist()}")
        return a

    def step(self, actions: Any, violation_sq: np.ndarray | None = None) -> StepResult:
        """Apply ``actions`` ``(n_cars, 2)``, advance one control step, score every car."""
        a = self.validate_actions(actions, self.n_cars)
        clipped = np.any(np.abs(a) > 1.0, axis=1)
        self.n_clipped += int(clipped.sum())
        a = np.clip(a, -1.0, 1.0)
        if violation_sq is not None:
            self.violation_sq[:] = violation_sq
        done_before = np.array([r.done for r in self.race.records])
        # Cars whose race is over coast to a stop.
        a[done_before] = (-1.0, 0.0)
        self.world.step(a)
        n = self.n_cars
        if self.world.diverged:
            self.race.abort(EndReason.SIM_DIVERGED)
            terms = [dict.fromkeys(TERMS, 0.0) for _ in range(n)]
            return StepResult(
                self._obs.copy(), np.zeros(n), terms, np.ones(n, dtype=bool),
                np.zeros(n, dtype=bool), clipped,
            )
        states = self.world.car_states()
        wall_contact, car_contact = self._contacts()
        self._project_reference(states)
        ev = self.race.update(states, self.dt, wall_contact, car_contact, np.abs(self._ref_e))
        ranges, hits = self.lidar.scan(self.rng)
        alphas = self.world.slip_angles()
        cfg = self.config.reward
        terms = []
        rewards = np.zeros(n)
        prev_targets = self._targets
        for i, rec in enumerate(self.race.records):
            if done_before[i]:
                terms.append(dict.fromkeys(TERMS, 0.0))
                continue
            kappa = self.track.heading_curvature_at(rec.s)[1]
            d_tc = 0.0
            if ev.checkpoint_crossed[i]:
                d_tc = checkpoint_distance(
                    rec.e, float(states[i, 3]), prev_targets[i, 0], prev_targets[i, 1], cfg
                )
            lat_rate = (rec.e - self._prev_e[i]) / self.dt
            t = reward_terms(
                cfg,
                crossed=int(ev.checkpoint_crossed[i]),
                checkpoint_dt=float(ev.checkpoint_dt[i]),
                d_tc=d_tc,
                on_straight=abs(kappa) < self.config.target.straight_kappa,
                lateral_rate=lat_rate,
                ranges=ranges[i],
                hits=hits[i],
                reward_rays=self.lidar.reward_rays,
                front_mask=self.lidar.front_mask,
                speed=float(states[i, 3]),
                v_target=float(prev_targets[i, 1]),
                throttle=float(a[i, 0]),
                alpha_f=float(alphas[i, 0]),
                alpha_r=float(alphas[i, 1]),
                violation_sq=float(self.violation_sq[i]),
                progress=float(ev.progress_delta[i]),
            )
            terms.append(t)
            rewards[i] = sum(t.values())
        self._prev_e = np.array([r.e for r in self.race.records])
        self._targets = self.targets.update(states)
        self._compute_obs(states)
        done = np.array([r.done and r.end_reason != EndReason.TIME_LIMIT for r in self.race.records])
        truncated = np.array([r.end_reason == EndReason.TIME_LIMIT for r in self.race.records])
        return StepResult(self._obs.copy(), rewards, terms, done, truncated, clipped)

    # ------------------------------------------------------------------ pieces
    def _contacts(self) -> tuple[np.ndarray, np.ndarray]:
        n = self.n_cars
        wall = np.zeros(n, dtype=bool)
        cars = np.zeros((n, n), dtype=bool)
        ncon = self.data.ncon
        if ncon:
            g = self.data.contact.geom[:ncon]
            c1 = self._geom_car[g[:, 0]]
            c2 = self._geom_car[g[:, 1]]
            w1 = self._geom_wall[g[:, 0]]
            w2 = self._geom_wall[g[:, 1]]
            wall[c1[(c1 >= 0) & w2]] = True
            wall[c2[(c2 >= 0) & w1]] = True
            both = (c1 >= 0) & (c2 >= 0)
            cars[c1[both], c2[both]] = True
            cars[c2[both], c1[both]] = True
        return wall, cars

    def _project_reference(self, states: np.ndarray) -> None:
        """Frenet (s, e) and heading of every car on the reference line (scalar fast path)."""
        ref = self.reference
        for i in range(self.n_cars):
            s_i, e_i = ref.project_near(float(states[i, 0]), float(states[i, 1]), float(self._ref_s[i]))
            self._ref_s[i] = s_i
            self._ref_e[i] = e_i
            self._ref_psi[i] = ref.heading_curvature_at(s_i)[0]

    def _compute_obs(self, states: np.ndarray) -> None:
        oc = self.config.observation
        obs = self._obs
        e2 = _wrap_angle(states[:, 2] - self._ref_psi)
        inv_range = 1.0 / self.config.lidar.range_m
        inv_opp = 1.0 / oc.opponent_range_m
        for i in range(self.n_cars):
            x, y, yaw, vx, vy, om = states[i].tolist()
            if self.n_cars > 1:
                j = self._nearest_opponent(states, i)
                dx, dy = states[j, 0] - x, states[j, 1] - y
                c, s = math.cos(yaw), math.sin(yaw)
                ox = min(1.0, max(-1.0, (c * dx + s * dy) * inv_opp))
                oy = min(1.0, max(-1.0, (-s * dx + c * dy) * inv_opp))
            else:
                ox, oy = 1.0, 0.0
            e_center = self.race.records[i].e
            obs[i, :9] = (
                vx / oc.v_scale_mps,
                vy / oc.vy_scale_mps,
                om / oc.omega_scale,
                self._ref_e[i] / oc.e_scale_m,
                e2[i] / math.pi,
                ox,
                oy,
                (self._targets[i, 0] - e_center) / oc.e_scale_m,
                self._targets[i, 1] / oc.v_scale_mps,
            )
        obs[:, 9:] = self.lidar.ranges * inv_range
        np.nan_to_num(obs, copy=False, nan=0.0, posinf=oc.clip, neginf=-oc.clip)
        np.clip(obs, -oc.clip, oc.clip, out=obs)

    def _nearest_opponent(self, states: np.ndarray, i: int) -> int:
        d = np.sum((states[:, :2] - states[i, :2]) ** 2, axis=1)
        d[i] = np.inf
        return int(np.argmin(d))

    # ------------------------------------------------------------------ info
    @property
    def observations(self) -> np.ndarray:
        return self._obs

    @property
    def target_values(self) -> np.ndarray:
        """``(n_cars, 2)`` current high-level targets (lane offset e on the centerline, speed)."""
        return self._targets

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
            "position": rec.position,
            "end_reason": rec.end_reason,
            "time_s": self.race.time,
            "t_s": self.world.t_s,
        }

    def set_t_s(self, t_s: float) -> None:
        """Set the tire curriculum parameter (no recompile)."""
        self.world.set_tire_scale(float(t_s))

    def close(self) -> None:
        self.world.close()
