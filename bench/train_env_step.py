"""Time per step of the training environment of a method (default ``ours``, shielded).

Builds ``mjrace.train.trainer._make_env(cfg, track, 0.5, 0)()`` with the method's
configuration on the 4th track of its training set and steps it with random actions (throttle
in [0, 1], steering in [-0.3, 0.3]), resetting on done. Prints JSON.

    python bench/train_env_step.py [--method ours] [--steps 2000]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from mjrace.tracks.sets import track_names
from mjrace.train.config import load_method_config
from mjrace.train.trainer import _make_env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", default="ours")
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    cfg = load_method_config(args.method)
    track = track_names(cfg.training.tracks)[3]
    env = _make_env(cfg, track, 0.5, 0)()
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    shape = env.action_space.shape
    core = getattr(env.unwrapped, "core", None)
    shields = [sh for sh in getattr(core, "shields", []) if sh is not None]
    n_calls = n_qp = 0
    shield_s = [0.0]
    reset_s, n_resets = 0.0, 0
    for sh in shields:  # time the shield's share of the step

        def timed(*a, _f=sh.filter, **k):
            t = time.perf_counter()
            out = _f(*a, **k)
            shield_s[0] += time.perf_counter() - t
            return out

        sh.filter = timed  # type: ignore[method-assign]
    t0 = time.perf_counter()
    for _ in range(args.steps):
        a = np.empty(shape)
        a[..., 0] = rng.uniform(0.0, 1.0, shape[:-1])
        a[..., 1] = rng.uniform(-0.3, 0.3, shape[:-1])
        _, _, term, trunc, _ = env.step(a)
        for sh in shields:
            n_calls += 1
            n_qp += bool(sh.last_info.get("qp_solves"))
        if np.any(term) or np.any(trunc):
            t = time.perf_counter()
            env.reset()
            reset_s += time.perf_counter() - t
            n_resets += 1
    dt = time.perf_counter() - t0
    env.close()
    out = {"benchmark": "train_env_step", "method": args.method, "track": track,
           "steps": args.steps, "us_per_step": dt / args.steps * 1e6,
           "shield_us_per_step": shield_s[0] / args.steps * 1e6,
           "resets": n_resets, "reset_us_per_step": reset_s / args.steps * 1e6,
           "shield_calls": n_calls, "shield_calls_with_qp": n_qp}  # fmt: skip
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
