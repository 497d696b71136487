"""One training run of a method: vector env, PPO, callbacks, resume.

:func:`train` is what ``mjrace train`` calls. A run folder holds::

    config.yaml            the resolved method configuration
    checkpoints/           ckpt_<steps>.zip (model + optimiser), ckpt_<steps>.vecnorm.pkl,
                           latest.json (points at the last complete checkpoint)
    snapshots/             policy snapshots of the self-play pool
    policy.zip             the latest exported policy (the shippable file)
    curves.csv             per-rollout statistics (the training curves)
    evaluation.csv         periodic evaluation races
    tb/                    TensorBoard logs

Every module a run uses (the evaluation races' task core, agents, race runner) is imported at
the top, so a run never mixes versions of the code: imported lazily at the first evaluation, a
file edited after the start once met older modules already loaded and crashed the run.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import pickle
import zipfile
from pathlib import Path
from typing import Any

import yaml

from mjrace.agents import agent_names
from mjrace.agents.networks import policy_class, policy_kwargs
from mjrace.agents.policy import CheckpointError
from mjrace.errors import MjraceError
from mjrace.tracks.registry import track_names
from mjrace.train.callbacks import (
    CheckpointCallback,
    EvalCallback,
    ProgressBarCallback,
    StatsCallback,
    UpdateThreadsCallback,
    write_text_atomic,
)
from mjrace.train.config import MethodConfig, load_method_config
from mjrace.train.curriculum import CurriculumCallback, Schedule
from mjrace.train.envs import TrainingEnv
from mjrace.train.vec_env import run_cores
from mjrace.vehicle import callback as tire_callback


def _make_env(cfg: MethodConfig, track: str, t_s: float, seed: int, solo: bool = False):
    def thunk():
        import torch

        torch.set_num_threads(1)

        env = TrainingEnv(cfg, track, t_s, solo=solo)
        env.reset(seed=seed)
        return env

    return thunk


def make_vec_env(cfg: MethodConfig, t_s: float, seed: int):
    """The ``n_envs`` training environments (tracks cycle through the training set; the last
    ``round(opponents.solo_fraction * n_envs)`` of them have no opponent)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecMonitor

    from mjrace.train.vec_env import BatchedSubprocVecEnv

    tracks = track_names(cfg.training.tracks)
    n = cfg.training.n_envs
    n_solo = round(cfg.opponents.solo_fraction * n)
    fns = [_make_env(cfg, tracks[i % len(tracks)], t_s, seed + i, solo=i >= n - n_solo) for i in range(n)]
    kind = cfg.training.vec_env
    venv: VecEnv
    if kind in ("subproc", "batched") and n > 1:
        method = "fork" if "fork" in mp.get_all_start_methods() else None
        if method == "fork":
            # the forked workers inherit the compiled native tire callback and share numba's
            # memory (docs/vehicle.md, "Backends")
            tire_callback.prepare()
        if kind == "batched":
            venv = BatchedSubprocVecEnv(fns, n_workers=cfg.training.workers or None, start_method=method)
        else:
            venv = SubprocVecEnv(fns, start_method=method)
    else:
        venv = DummyVecEnv(fns)
    venv.seed(seed)
    return VecMonitor(venv)


def _sigterm_as_exit() -> None:
    """Turn SIGTERM into SystemExit so that the vector env's worker processes are closed."""
    import signal
    import threading

    if threading.current_thread() is threading.main_thread():
        def handler(signum, frame):
            raise SystemExit(128 + signum)

        signal.signal(signal.SIGTERM, handler)


def _device(name: str) -> str:
    if name != "auto":
        return name
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def read_latest(out: Path) -> dict:
    """The ``latest.json`` of a run folder, checked; :class:`CheckpointError` names the file."""
    p = out / "checkpoints" / "latest.json"
    if not p.exists():
        raise CheckpointError(f"no checkpoint to resume from: {str(p)!r} does not exist")
    try:
        state = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"checkpoint index {str(p)!r} is corrupt: {exc}") from None
    for key, tp in (("steps", int), ("model", str), ("vecnorm", str)):
        if not isinstance(state.get(key), tp):
            raise CheckpointError(f"checkpoint index {str(p)!r}: key {key!r} missing or not {tp.__name__}")
    for key in ("model", "vecnorm"):
        f = out / "checkpoints" / state[key]
        if not f.exists():
            raise CheckpointError(f"checkpoint file {str(f)!r} named by {str(p)!r} does not exist")
    return state


def _load(out: Path, state: dict, venv, device: str):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    norm_p = out / "checkpoints" / state["vecnorm"]
    model_p = out / "checkpoints" / state["model"]
    try:
        vn = VecNormalize.load(str(norm_p), venv)
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError, TypeError, KeyError) as exc:
        raise CheckpointError(f"normalisation file {str(norm_p)!r} is corrupt: {exc}") from None
    try:
        model = PPO.load(str(model_p), env=vn, device=device)
    except (zipfile.BadZipFile, EOFError, KeyError, ValueError, RuntimeError, pickle.UnpicklingError) as exc:
        raise CheckpointError(f"checkpoint file {str(model_p)!r} is corrupt: {exc}") from None
    if model.num_timesteps != state["steps"]:
        raise CheckpointError(
            f"checkpoint file {str(model_p)!r} holds {model.num_timesteps} steps, latest.json says {state['steps']}"
        )
    return model, vn


def train(
    method: str | Path,
    steps: int | None = None,
    out: str | Path | None = None,
    resume: bool = False,
    overrides: dict[str, Any] | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Train ``method`` for ``steps`` total steps into ``out``; returns a summary dict."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecNormalize

    cfg = load_method_config(method, overrides)
    total = int(steps if steps is not None else cfg.training.total_steps)
    if total < 1:
        raise MjraceError(f"--steps must be >= 1, got {total}")
    out = Path(out if out is not None else Path("runs") / cfg.method)
    latest = out / "checkpoints" / "latest.json"
    if resume:
        state = read_latest(out)
        saved = out / "config.yaml"
        if saved.exists():
            cfg = load_method_config(saved, overrides)
        run_p = out / "run.json"
        if steps is None and run_p.exists():
            total = int(json.loads(run_p.read_text())["total_steps"])
    else:
        if latest.exists():
            raise MjraceError(f"run folder {str(out)!r} already holds a checkpoint: pass --resume or another --out")
        state = {"steps": 0}
    if cfg.evaluation.every and cfg.evaluation.opponent not in agent_names():
        raise MjraceError(f"{cfg.source}: key 'evaluation.opponent': unknown agent {cfg.evaluation.opponent!r}")
    out.mkdir(parents=True, exist_ok=True)

    write_text_atomic(out / "config.yaml", yaml.safe_dump(cfg.to_dict(), sort_keys=False))
    write_text_atomic(out / "run.json", json.dumps({"method": cfg.method, "total_steps": total}))

    torch.set_num_threads(1)
    device = _device(cfg.training.device)
    done = int(state["steps"])
    schedule = Schedule.from_config(cfg.curriculum, total)
    seed = cfg.training.seed + done
    venv = make_vec_env(cfg, schedule(done), seed)
    _sigterm_as_exit()
    try:
        if resume:
            model, vn = _load(out, state, venv, device)
            model.set_random_seed(seed)
        else:
            t = cfg.training
            vn = VecNormalize(venv, norm_obs=t.normalize_obs, norm_reward=t.normalize_reward,
                              clip_obs=t.clip_obs, gamma=cfg.ppo.gamma)
            p = cfg.ppo
            model = PPO(
                policy_class(cfg.network), vn, learning_rate=p.schedule(), n_steps=p.n_steps,
                batch_size=p.batch_size, n_epochs=p.n_epochs, gamma=p.gamma, gae_lambda=p.gae_lambda,
                clip_range=p.clip_range, ent_coef=p.ent_coef, vf_coef=p.vf_coef,
                target_kl=p.target_kl or None, max_grad_norm=p.max_grad_norm, policy_kwargs=policy_kwargs(cfg.network, p.log_std_init),
                seed=t.seed, device=device, verbose=0,
            )
        model.set_logger(configure(str(out / "tb"), ["tensorboard"]))
        cur = CurriculumCallback(schedule, cfg.curriculum.tire, cfg.curriculum.cbf)
        ckpt = CheckpointCallback(out, cfg, state)
        threads = UpdateThreadsCallback(cfg.training.update_threads or run_cores(cfg.training))
        cbs = [cur, StatsCallback(out, cur, done), EvalCallback(out, cfg, state, cur, done), ckpt, threads]
        if progress:
            cbs.append(ProgressBarCallback(total, done))
        remaining = total - done
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=CallbackList(cbs), reset_num_timesteps=False)
        else:
            ckpt.init_callback(model)
        ckpt.save()
    finally:
        venv.close()
    return {"method": cfg.method, "out": str(out), "steps": int(model.num_timesteps),
            "t_s": cur.t_s, "policy": str(out / "policy.zip")}
