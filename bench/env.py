"""Speed and memory of the head-to-head environment against its bare physics.

Prints JSON: env steps/s and real-time factor of ``HeadToHead-v0`` (2 cars, 2 x 32 lidar rays, the
tire model in the control callback, race bookkeeping, observation and reward) at the car's
validated physics step, the rate of bare ``mj_step`` on the same model in the same run (no
callback, same number of substeps per control step), their cost ratio, the lidar cost per scan
(the env's ray scene, and the full-model cast of ``Lidar(..., scene="race")`` in the same run,
interleaved, with their ratio), and the peak RSS of the process.

The bare-physics baseline replays the environment's own trajectory: the state at the start of
every control step of one env run and the tire forces of its last substep are recorded, then
each control step is re-simulated from its recorded state with those forces held and the
callback cleared (the copy of the state is timed apart and subtracted). Driving cars touch the
walls and each other like the env's do; an idle model (cars parked at their spawn points, the
``idle`` figures) steps about twice as fast and would flatter nothing but the ratio.

    python bench/env.py [--steps 3000] [--track test-0] [--rays 32] [--tire-backend auto]
"""

from __future__ import annotations

import argparse
import json
import resource
import time

import mujoco
import numpy as np


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--track", default="test-0")
    ap.add_argument("--repeats", type=int, default=3, help="best of this many timing runs")
    ap.add_argument("--rays", type=int, default=32, help="lidar rays per car (lidar.n_rays)")
    ap.add_argument("--tire-backend", default="auto", choices=("auto", "python", "numba", "native"),
                    help="WorldOptions.tire_backend, through MJRACE_TIRE_BACKEND")  # fmt: skip
    args = ap.parse_args()
    if args.tire_backend != "auto":
        import os

        os.environ["MJRACE_TIRE_BACKEND"] = args.tire_backend

    import gymnasium as gym

    import mjrace  # noqa: F401
    from mjrace.mjutil import suspended

    rss0 = _rss_mb()
    # Constant-action opponent: measures the environment, not the opponent's controller.
    env = gym.make("mjrace/HeadToHead-v0", track=args.track, opponent=lambda ob: np.array([0.6, 0.0]),
                   lidar={"n_rays": args.rays})  # fmt: skip
    u = env.unwrapped
    core = u.core
    world = core.world
    rng = np.random.default_rng(0)
    actions = np.column_stack([rng.uniform(0.3, 1.0, args.steps), rng.uniform(-0.2, 0.2, args.steps)])

    def run_env() -> float:
        env.reset(seed=0)
        t0 = time.perf_counter()
        for k in range(args.steps):
            _, _, term, trunc, _ = env.step(actions[k])
            if term or trunc:
                env.reset(seed=k)
        return time.perf_counter() - t0

    def run_bare_idle() -> float:
        m, d = world.model, mujoco.MjData(world.model)
        mujoco.mj_resetData(m, d)
        n = args.steps * world.n_substeps
        with suspended():
            t0 = time.perf_counter()
            for _ in range(n):
                mujoco.mj_step(m, d)
            return time.perf_counter() - t0

    def record() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = world.data
        qpos, qvel, qfrc = [], [], []
        env.reset(seed=0)
        for k in range(args.steps):
            qpos.append(d.qpos.copy())
            qvel.append(d.qvel.copy())
            _, _, term, trunc, _ = env.step(actions[k])
            qfrc.append(d.qfrc_applied.copy())
            if term or trunc:
                env.reset(seed=k)
        return np.array(qpos), np.array(qvel), np.array(qfrc)

    qpos_rec, qvel_rec, qfrc_rec = record()

    def run_bare_replay(simulate: bool = True) -> float:
        m, d = world.model, mujoco.MjData(world.model)
        nsub = world.n_substeps
        with suspended():
            t0 = time.perf_counter()
            for k in range(args.steps):
                d.qpos[:] = qpos_rec[k]
                d.qvel[:] = qvel_rec[k]
                d.qfrc_applied[:] = qfrc_rec[k]
                if simulate:
                    mujoco.mj_step(m, d, nstep=nsub)
            return time.perf_counter() - t0

    def run_world() -> float:
        env.reset(seed=0)
        a2 = np.zeros((core.n_cars, 2))
        t0 = time.perf_counter()
        for k in range(args.steps):
            a2[:] = actions[k]
            world.step(a2)
            if k % 200 == 199:
                world.reset(seed=k)
        return time.perf_counter() - t0

    from mjrace.sim.lidar import Lidar

    # the full-model cast (the lidar's reference path) beside the env's ray scene
    race_lidar = Lidar(world, core.lidar.config, scene="race")

    def run_lidar(lidar) -> float:
        env.reset(seed=0)
        n = max(100, 64000 // args.rays)
        t0 = time.perf_counter()
        for _ in range(n):
            lidar.scan()
        return (time.perf_counter() - t0) / n

    t_env = min(run_env() for _ in range(args.repeats))
    t_copy = min(run_bare_replay(simulate=False) for _ in range(args.repeats))
    t_bare = min(run_bare_replay() for _ in range(args.repeats)) - t_copy
    t_idle = min(run_bare_idle() for _ in range(args.repeats))
    t_world = min(run_world() for _ in range(args.repeats))
    t_scan = t_scan_race = float("inf")
    for _ in range(args.repeats):  # interleaved: the two see the same machine load
        t_scan = min(t_scan, run_lidar(core.lidar))
        t_scan_race = min(t_scan_race, run_lidar(race_lidar))
    sps = args.steps / t_env
    bare_sps = args.steps / t_bare
    result = {
        "track": args.track,
        "n_cars": core.n_cars,
        "n_rays": core.n_rays,
        "tire_backend": type(world._forces).__name__,
        "control_dt_s": world.control_dt,
        "physics_dt_s": world.physics_dt,
        "substeps": world.n_substeps,
        "env_steps_per_s": round(sps, 1),
        "real_time_factor": round(sps * world.control_dt, 2),
        "bare_mj_step_control_steps_per_s": round(bare_sps, 1),
        "bare_real_time_factor": round(bare_sps * world.control_dt, 2),
        "env_cost_over_bare_physics": round(bare_sps / sps, 2),
        "bare_mj_step_idle_cars_control_steps_per_s": round(args.steps / t_idle, 1),
        "env_cost_over_idle_bare_physics": round(t_env / t_idle, 2),
        "world_step_with_tire_callback_per_s": round(args.steps / t_world, 1),
        "env_cost_over_physics_with_callback": round(t_env / t_world, 2),
        "us_per_env_step": round(t_env / args.steps * 1e6, 1),
        "us_per_world_step": round(t_world / args.steps * 1e6, 1),
        "lidar_us_per_scan_all_cars": round(t_scan * 1e6, 1),
        "lidar_us_per_car_scan": round(t_scan * 1e6 / core.n_cars, 1),
        "lidar_scene": core.lidar.scene,
        "lidar_race_model_us_per_car_scan": round(t_scan_race * 1e6 / core.n_cars, 1),
        "lidar_race_model_over_ray_scene": round(t_scan_race / t_scan, 2),
        "rss_mb_peak": round(_rss_mb(), 1),
        "rss_mb_before_env": round(rss0, 1),
        "targets": {"real_time_factor": ">= 40", "env_cost_over_bare_physics": "<= 2", "rss_mb_peak": "<= 150"},
    }
    print(json.dumps(result, indent=2))
    env.close()


if __name__ == "__main__":
    main()
