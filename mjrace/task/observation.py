"""The paper's observation of a race: what a car (or a policy driving it) sees each control step.

:class:`Observer` builds the vectors for one observation and target configuration; the
environments own one, and a learned agent builds its own from the same race so that it sees
exactly what it was trained on.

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
from typing import TYPE_CHECKING

import numpy as np

from mjrace.control.frenet import wrap_angle
from mjrace.control.targets import TargetConfig, make_target_provider
from mjrace.task.config import ObservationConfig

if TYPE_CHECKING:
    from mjrace.task.core import RaceCore

OBS_FIELDS = ("vx", "vy", "omega", "e1", "e2", "opp_dx", "opp_dy", "target_de", "target_v")


class Observer:
    """Builds the observation vectors of a race, for one observation/target configuration.

    The environment owns one (its configuration); an agent that needs a different view of the
    same race (a policy trained without the racing line, a planner-driven target) builds its own
    from the :class:`RaceCore` (``AgentContext.extras["core"]``).

    Args:
        core: the race.
        observation: what the observation holds (:class:`~mjrace.task.config.ObservationConfig`).
        target: where the high-level target comes from (:class:`~mjrace.control.targets.TargetConfig`).
    """

    def __init__(self, core: RaceCore, observation: ObservationConfig, target: TargetConfig) -> None:
        self.core = core
        self.config = observation
        self.n_cars = core.n_cars
        if observation.reference == "raceline":
            if core.raceline is None:
                raise ValueError("observation.reference='raceline' needs a racing line")
            self.reference = core.raceline.path
        else:
            self.reference = core.track
        self.targets = make_target_provider(target, core.race, core.track, core.raceline, core.car)
        self.obs_dim = len(OBS_FIELDS) + core.n_rays
        self.ref_s = np.zeros(self.n_cars)
        self.ref_e = np.zeros(self.n_cars)
        self.ref_psi = np.zeros(self.n_cars)
        self.target_values = np.zeros((self.n_cars, 2))
        self.obs = np.zeros((self.n_cars, self.obs_dim), dtype=np.float32)
        self._time = -1.0
        self._projected: np.ndarray | None = None
        self._inv_range = 1.0 / core.config.lidar.range_m
        self._clip_lidar = observation.clip < 1.0

    def reset(self, states: np.ndarray) -> np.ndarray:
        self.ref_s = np.asarray(self.reference.to_frenet(states[:, :2], yaw=states[:, 2])[0],
                                dtype=float).reshape(-1)
        self.targets.reset()
        self._time = -1.0
        return self.update(states)

    def project(self, states: np.ndarray) -> None:
        """Frenet (s, e) and heading of every car on the reference line (scalar fast path)."""
        self._projected = states
        ref = self.reference
        for i in range(self.n_cars):
            s_i, e_i = ref.project_near(float(states[i, 0]), float(states[i, 1]), float(self.ref_s[i]))
            self.ref_s[i] = s_i
            self.ref_e[i] = e_i
            self.ref_psi[i] = ref.heading_curvature_at(s_i)[0]

    def update(self, states: np.ndarray) -> np.ndarray:
        """Observations ``(n_cars, obs_dim)`` at ``states`` (computed once per race time)."""
        t = self.core.race.time
        if t == self._time:
            return self.obs
        self._time = t
        if states is not self._projected:  # RaceCore.step projects before the race update
            self.project(states)
        self.target_values = self.targets.update(states)
        oc = self.config
        obs = self.obs
        inv_opp = 1.0 / oc.opponent_range_m
        records = self.core.race.records
        rows = states.tolist()
        targets = self.target_values.tolist()
        ref_e, ref_psi = self.ref_e.tolist(), self.ref_psi.tolist()
        out = []
        for i, (x, y, yaw, vx, vy, om) in enumerate(rows):
            if self.n_cars == 2:
                j = 1 - i
            elif self.n_cars > 2:
                # nearest other car (plain Python: n_cars is small)
                j = min((k for k in range(self.n_cars) if k != i),
                        key=lambda k: (rows[k][0] - x) ** 2 + (rows[k][1] - y) ** 2)
            if self.n_cars > 1:
                dx, dy = rows[j][0] - x, rows[j][1] - y
                c, s = math.cos(yaw), math.sin(yaw)
                ox = min(1.0, max(-1.0, (c * dx + s * dy) * inv_opp))
                oy = min(1.0, max(-1.0, (-s * dx + c * dy) * inv_opp))
            else:
                ox, oy = 1.0, 0.0
            e2 = wrap_angle(yaw - ref_psi[i])
            out.append((
                vx / oc.v_scale_mps,
                vy / oc.vy_scale_mps,
                om / oc.omega_scale,
                ref_e[i] / oc.e_scale_m,
                e2 / math.pi,
                ox,
                oy,
                (targets[i][0] - records[i].e) / oc.e_scale_m,
                targets[i][1] / oc.v_scale_mps,
            ))  # fmt: skip
        c = oc.clip
        # NaN -> 0, +-inf -> +-clip, then clipped (np.nan_to_num and np.clip on nine Python
        # floats cost more than the test); the bounds are exact in float32, so clipping before
        # the float32 store gives the values clipping after it did
        obs[:, :9] = [
            [v if -c <= v <= c else (0.0 if v != v else (c if v > 0.0 else -c)) for v in row]
            for row in out
        ]
        lidar = obs[:, 9:]
        np.multiply(self.core.lidar.ranges, self._inv_range, out=lidar)
        if self._clip_lidar:  # ranges lie in [0, range]: only a clip below 1 cuts them
            np.clip(lidar, -c, c, out=lidar)
        return obs
