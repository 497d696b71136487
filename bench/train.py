"""Training throughput: env steps/s including PPO updates, and the env / learner split.

Runs a few PPO rollouts+updates of a method with its full configuration (8 x 128 MLP) for each
vector-env kind (the batched one, SubprocVecEnv and DummyVecEnv, 16 envs by default) and prints
JSON: steps/s overall, seconds per rollout spent collecting (env + policy inference) and
updating (learner). The kinds run one after another in the same process: their ratios are the
comparison (the machine is shared).

    python bench/train.py [--method ours] [--envs 16] [--rollouts 3] [--kinds batched,subproc,dummy]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time


def run(method: str, kind: str, n_envs: int, rollouts: int) -> dict:
    from mjrace.train.config import load_method_config
    from mjrace.train.trainer import train

    cfg = load_method_config(method)
    steps = rollouts * n_envs * cfg.ppo.n_steps
    out = tempfile.mkdtemp(prefix="bench_train_")
    try:
        t0 = time.perf_counter()
        train(method, steps=steps, out=os.path.join(out, method), progress=False, overrides={
            "training.vec_env": kind, "training.n_envs": n_envs, "evaluation.every": 0,
            "training.checkpoint_every": 10**9, "training.snapshot_every": 0,
        })
        wall = time.perf_counter() - t0
        import csv

        rows = list(csv.DictReader(open(os.path.join(out, method, "curves.csv"))))
    finally:
        shutil.rmtree(out, ignore_errors=True)
    collect = [float(r["collect_s"]) for r in rows]
    upd = [float(r["train_s"]) for r in rows[1:]]  # train_s of a row is the update before it
    per_rollout = n_envs * cfg.ppo.n_steps
    c = sum(collect[1:]) / max(1, len(collect) - 1)  # skip the first (start-up) rollout
    u = sum(upd) / max(1, len(upd))
    return {
        "vec_env": kind, "n_envs": n_envs, "steps": steps, "wall_s_incl_startup": round(wall, 1),
        "collect_s_per_rollout": round(c, 3), "update_s_per_rollout": round(u, 3),
        "steps_per_s": round(per_rollout / (c + u), 1), "env_fraction": round(c / (c + u), 3),
        "samples_per_rollout": per_rollout,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--method", default="ours")
    ap.add_argument("--envs", type=int, default=16)
    ap.add_argument("--rollouts", type=int, default=3)
    ap.add_argument("--kinds", default="batched,subproc,dummy")
    a = ap.parse_args()
    res = {"method": a.method, "cpus": os.cpu_count(),
           "results": [run(a.method, k, a.envs, a.rollouts) for k in a.kinds.split(",")]}
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
