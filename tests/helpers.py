"""Helpers shared by the test modules (importable because pytest puts ``tests/`` on the path)."""

from __future__ import annotations


def wall_contact(world) -> bool:
    """Whether any car's chassis touches a wall in ``world``'s current contacts."""
    walls, chassis = set(world.wall_geom_ids.tolist()), set(world.chassis_geom_ids.tolist())
    d = world.data
    for c in d.contact[: d.ncon]:
        g1, g2 = int(c.geom[0]), int(c.geom[1])
        if (g1 in walls and g2 in chassis) or (g2 in walls and g1 in chassis):
            return True
    return False


def car_state(track, s: float, e: float, v: float) -> list[float]:
    """A car state ``x, y, yaw, vx, vy, omega`` at centerline place ``(s, e)`` of ``track``,
    heading along the centerline at forward speed ``v``."""
    import numpy as np

    x, y = track.to_cartesian(np.array(s), np.array(e))
    return [float(x), float(y), float(track.heading(np.array(s))), v, 0.0, 0.0]


#: A training run of a few seconds for the sweep tests: 1 in-process env, a tiny net, racing-line
#: targets (no MCTS), 1 s episodes, 64-step rollouts, a checkpoint every rollout.
TINY_SWEEP = {
    "training.n_envs": 1, "training.vec_env": "dummy", "training.checkpoint_every": 64,
    "training.snapshot_every": 64, "ppo.n_steps": 64, "ppo.batch_size": 64, "ppo.n_epochs": 1,
    "network.layers": 1, "network.units": 8, "evaluation.every": 0,
    "env.target": {"source": "raceline"}, "env.race.max_time_s": 1.0,
}


def set_args(overrides: dict) -> list[str]:
    """``--set KEY=VALUE`` arguments of ``overrides`` (JSON values are YAML)."""
    import json

    return [a for k, v in overrides.items() for a in ("--set", f"{k}={json.dumps(v)}")]
