"""Run a training checkpoint in its own training environments; how its episodes end (JSON).

    python scripts/probe_checkpoint.py RUN [--ckpt ckpt_002002944] [--t-s 1.0] [--episodes 24]
                                           [--envs 8] [--solo] [--seed 100] [--stochastic]

The checkpoint (model and VecNormalize statistics, ``RUN/checkpoints/<ckpt>``) drives the
deterministic policy (its race-time action; ``--stochastic``: sampled, as in training) in
``--envs`` training environments of the run's own config (tracks cycling through its training
set) at a fixed curriculum ``--t-s``, against the run's opponent pool
without self-play snapshots (so two checkpoints meet the same opponents), or alone with
``--solo``. Prints the end reasons of the first ``--episodes`` episodes, their mean laps and
progress. It tells a policy that got worse from a pool that got harder, and what kills the
episodes at the real tire.
"""

from __future__ import annotations

import argparse
import collections
import json
from pathlib import Path

import numpy as np


def probe(run: Path, ckpt: str | None, t_s: float, episodes: int, envs: int, solo: bool, seed: int,
          stochastic: bool = False) -> dict:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from mjrace.agents.policy import CheckpointError
    from mjrace.tracks.registry import track_names
    from mjrace.train.config import load_method_config
    from mjrace.train.trainer import _load, _make_env, read_latest

    cfg = load_method_config(run / "config.yaml")
    if ckpt is None:
        state = read_latest(run)
    else:  # ckpt_<steps>: the checkpoint callback's names
        steps = ckpt.rsplit("_", 1)[-1]
        if not (ckpt.startswith("ckpt_") and steps.isdigit()):
            raise CheckpointError(f"checkpoint name {ckpt!r} is not ckpt_<steps> (see {run / 'checkpoints'})")
        state = {"model": f"{ckpt}.zip", "vecnorm": f"{ckpt}.vecnorm.pkl", "steps": int(steps)}
    name = Path(state["model"]).stem
    tracks = track_names(cfg.training.tracks)
    venv = DummyVecEnv([_make_env(cfg, tracks[i % len(tracks)], t_s, seed + i, solo=solo) for i in range(envs)])
    # the trainer's loader: a missing or corrupt file is a CheckpointError naming it
    model, vn = _load(run, state, venv, "cpu")
    vn.training, vn.norm_reward = False, False
    model.set_random_seed(seed)  # the sampled actions of --stochastic repeat with the seed
    obs = vn.reset()
    ends: collections.Counter = collections.Counter()
    laps, progress = [], []
    while len(laps) < episodes:
        act, _ = model.predict(obs, deterministic=not stochastic)
        obs, _, done, infos = vn.step(act)
        for d, info in zip(done, infos):
            if d and len(laps) < episodes:
                st = info["episode_stats"]
                ends[st["end_reason"]] += 1
                laps.append(st["laps"])
                progress.append(st["progress_m"])
    vn.close()
    return {"run": str(run), "ckpt": name, "t_s": t_s, "solo": solo, "stochastic": stochastic,
            "episodes": episodes, "ends": dict(ends), "mean_laps": float(np.mean(laps)), "mean_progress_m": float(np.mean(progress))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--ckpt", default=None, help="checkpoint stem (default: the latest)")
    ap.add_argument("--t-s", type=float, default=1.0)
    ap.add_argument("--episodes", type=int, default=24)
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--solo", action="store_true")
    ap.add_argument("--seed", type=int, default=100)
    ap.add_argument("--stochastic", action="store_true", help="sample the actions (as in training)")
    a = ap.parse_args()
    from mjrace.errors import MjraceError

    try:
        print(json.dumps(probe(a.run, a.ckpt, a.t_s, a.episodes, a.envs, a.solo, a.seed, a.stochastic)))
    except (MjraceError, FileNotFoundError) as exc:  # a wrong folder or checkpoint name: no traceback
        import sys

        print(f"probe_checkpoint: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
