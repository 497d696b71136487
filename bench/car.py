"""Benchmark of the car physics: mj_step rate without and with the tire callback.

Prints JSON: for a two-car world on flat ground and (when the tracks package is present) on the
``oval`` and ``test-0`` tracks, for each tire backend (``WorldOptions.tire_backend``: the
plain-Python reference and numba): mj_step rate with the callback cleared and with it, their
ratio (target >= 0.8: the tire model costs at most a quarter of MuJoCo's own step), microseconds per ``World.step`` (one
control step), the cost of one force evaluation of both cars in scalar ``math`` (shipped) and
in numpy (rejected alternative), and ``World.car_states``. Each figure is the best of
``--repeats`` runs (the machine is shared).

    python bench/car.py [--steps 4000] [--repeats 5] [--car h2h] [--backend both]
"""

from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np

from mjrace.mjutil import suspended
from mjrace.sim.world import World, WorldOptions
from mjrace.vehicle import callback as cb
from mjrace.vehicle.dynamics import _body_forces_np


class NumpyTireForces:
    """The same forces as :class:`mjrace.vehicle.callback.TireForces`, vectorised in numpy."""

    def __init__(self, forces: cb.TireForces) -> None:
        self.f = forces
        self.bodies = np.array(forces.body_ids)
        self.didx = np.array(forces.dof_adr)[:, None] + np.arange(6)
        self.c = forces.coeffs[0]
        self.uidx = np.array(forces.ctrl_adr)[:, None] + np.arange(2)
        self.scale = np.column_stack([np.ones(len(forces.delta_max)), forces.delta_max])

    def __call__(self) -> None:
        d = self.f.data
        R = d.xmat[self.bodies].reshape(-1, 3, 3)
        v = d.qvel[self.didx]
        ex, ey = R[:, :, 0], R[:, :, 1]
        vx = (ex * v[:, :3]).sum(1)
        vy = (ey * v[:, :3]).sum(1)
        u = np.clip(d.ctrl[self.uidx], -1.0, 1.0) * self.scale
        fx, fy, mz = _body_forces_np(self.c, vx, vy, v[:, 5], u[:, 0], u[:, 1])
        out = np.zeros_like(v)
        out[:, :3] = fx[:, None] * ex + fy[:, None] * ey
        out[:, 5] = mz
        d.qfrc_applied[self.didx] = out


def _best(fn, n: int, repeats: int) -> float:
    """Best mean seconds per call of ``fn`` over ``repeats`` runs of ``n`` calls."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def bench_world(world: World, steps: int, repeats: int) -> dict:
    m, d = world.model, world.data
    world.reset()
    for _ in range(25):  # get moving, contacts settled
        world.step(np.tile([0.6, 0.1], (world.n_cars, 1)))

    def raw() -> None:
        mujoco.mj_step(m, d)

    with suspended():
        t_plain = _best(raw, steps, repeats)
    t_cb = _best(raw, steps, repeats)
    acts = np.tile([0.5, 0.05], (world.n_cars, 1))
    burst = 50  # 1 s of driving from the start pose: no wall contact on the oval

    def control_burst() -> None:
        world.reset()
        for _ in range(burst):
            world.step(acts)

    t_ctrl = _best(control_burst, max(1, steps // (world.n_substeps * burst)), repeats) / burst
    t_math = _best(world._forces, steps, repeats)
    t_np = _best(NumpyTireForces(world._forces), steps, repeats)
    t_states = _best(world.car_states, steps, repeats)
    return {
        "ngeom": int(m.ngeom),
        "physics_dt": world.physics_dt,
        "n_substeps": world.n_substeps,
        "mj_step_per_s_without_callback": 1.0 / t_plain,
        "mj_step_per_s_with_callback": 1.0 / t_cb,
        "ratio": t_plain / t_cb,
        "us_per_control_step": t_ctrl * 1e6,
        "real_time_factor": world.control_dt / t_ctrl,
        "us_forces_math_all_cars": t_math * 1e6,
        "us_forces_numpy_all_cars": t_np * 1e6,
        "us_car_states": t_states * 1e6,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=4000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--car", default="h2h")
    ap.add_argument("--backend", choices=("python", "numba", "both"), default="both",
                    help="tire-force backend(s) to measure (WorldOptions.tire_backend)")  # fmt: skip
    ap.add_argument("--tracks", default="flat,oval,test-0",
                    help="comma-separated: 'flat' (no track) and track names")  # fmt: skip
    args = ap.parse_args()
    out: dict = {"car": args.car, "target_ratio": 0.8}
    backends = ("python", "numba") if args.backend == "both" else (args.backend,)
    from mjrace.tracks.registry import get_track

    for name in args.tracks.split(","):
        track = None if name == "flat" else get_track(name)
        for backend in backends:
            opts = WorldOptions(tire_backend=backend)
            with World(track, [args.car, args.car], options=opts) as w:
                out[f"{name}/{backend}"] = bench_world(w, args.steps, args.repeats)
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
