"""Trained policies as race agents, and the policy file they are read from.

A shipped policy is one small zip (``mjrace/assets/policies/<method>.zip``) with ``meta.json`` (method,
network sizes, the method's environment overrides, observation normalisation statistics) and
``policy.pt`` (the actor's ``state_dict``, no optimiser). :class:`PolicyAgent` computes ITS OWN
observation with an :class:`~mjrace.task.observation.Observer` built on the race's
:class:`~mjrace.task.core.RaceCore` for its method's reference line and target source (so that a
``thakkar`` policy sees centerline errors and min-time plans whatever the race's env shows),
normalises it with the training statistics and returns the deterministic action (the Tanh of
the Gaussian's mean, wherever the method puts its Tanh: :mod:`mjrace.agents.networks`).

torch, gymnasium and stable-baselines3 are imported inside the functions that need them: they
cost about a second of start-up, and the registry imports this module for every race.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING, cast

import numpy as np

from mjrace import resources
from mjrace.control.agent import AgentContext, AgentObservation
from mjrace.control.frenet import wrap_angle
from mjrace.control.recovery import Recovery, RecoveryConfig
from mjrace.errors import MjraceError
from mjrace.task.config import make_config
from mjrace.task.observation import Observer

if TYPE_CHECKING:
    import torch

POLICY_DIR = resources.POLICIES_DIR
FORMAT = "mjrace-policy-1"


class CheckpointError(MjraceError, ValueError):
    """A checkpoint or policy file is missing, corrupt or of the wrong kind (names the file)."""


def export_policy(model, obs_rms, method_cfg, path: str | os.PathLike, extra: dict | None = None) -> Path:
    """Write the actor of ``model`` and the normalisation statistics to ``path`` (atomically)."""
    import torch

    path = Path(path)
    meta = {
        "format": FORMAT,
        "method": method_cfg.method,
        "network": dataclasses.asdict(method_cfg.network),
        "log_std_init": method_cfg.ppo.log_std_init,
        "env": method_cfg.env,
        "obs_dim": int(model.observation_space.shape[0]),
        "clip_obs": float(method_cfg.training.clip_obs),
        "obs_mean": None if obs_rms is None else np.asarray(obs_rms.mean).tolist(),
        "obs_var": None if obs_rms is None else np.asarray(obs_rms.var).tolist(),
        "epsilon": 1e-8,
        "num_timesteps": int(model.num_timesteps),
        **(extra or {}),
    }
    buf = io.BytesIO()
    state = {k: v for k, v in model.policy.state_dict().items() if not k.startswith(("value_net", "mlp_extractor.value_net"))}
    torch.save(state, buf)
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
        z.writestr("meta.json", json.dumps(meta, indent=1))
        z.writestr("policy.pt", buf.getvalue())
    os.replace(tmp, path)
    return path


class _Actor:
    """The deterministic actor rebuilt from a policy file (torch MLP, Tanh of the mean)."""

    def __init__(self, meta: dict, state: dict) -> None:
        import torch
        from gymnasium import spaces

        from mjrace.agents.networks import (  # lazy: torch and SB3 cost ~1 s of start-up
            policy_class,
            policy_kwargs,
        )

        torch.set_num_threads(1)
        net = type("Net", (), {"squash": "mean", **meta["network"]})  # files before squash: mean
        obs_space = spaces.Box(-np.inf, np.inf, (meta["obs_dim"],), dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        self.policy = policy_class(net)(obs_space, act_space, lambda _: 0.0,
                                        **policy_kwargs(net, meta["log_std_init"]))
        missing, _ = self.policy.load_state_dict(state, strict=False)
        bad = [k for k in missing if not k.startswith(("value_net", "mlp_extractor.value_net"))]
        if bad:
            raise ValueError(f"missing weights {bad[:3]}")
        self.policy.eval()
        self.torch = torch

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        with self.torch.no_grad():
            t = self.torch.as_tensor(obs, dtype=self.torch.float32).reshape(1, -1)
            # One features extractor given: SB3 returns a single tensor (its stub says maybe a pair).
            features = cast("torch.Tensor", self.policy.extract_features(t, self.policy.pi_features_extractor))
            latent = self.policy.mlp_extractor.forward_actor(features)
            return self.policy.race_action(latent).numpy().reshape(-1)


def read_policy_file(path: str | os.PathLike) -> tuple[dict, dict]:
    """``(meta, state_dict)`` of a policy file; :class:`CheckpointError` names the file."""
    import torch

    p = Path(path)
    if not p.exists():
        raise CheckpointError(f"policy file {str(p)!r} does not exist (train it with `mjrace train`)")
    try:
        with zipfile.ZipFile(p) as z:
            meta = json.loads(z.read("meta.json"))
            state = torch.load(io.BytesIO(z.read("policy.pt")), map_location="cpu", weights_only=True)
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError, RuntimeError, EOFError, OSError) as exc:
        raise CheckpointError(f"policy file {str(p)!r} is corrupt or not a policy: {exc}") from None
    if meta.get("format") != FORMAT:
        raise CheckpointError(f"policy file {str(p)!r}: key 'format' is {meta.get('format')!r}, expected {FORMAT!r}")
    for key in ("method", "network", "env", "obs_dim", "log_std_init", "clip_obs"):
        if key not in meta:
            raise CheckpointError(f"policy file {str(p)!r}: missing key {key!r} in meta.json")
    return meta, state


class PolicyAgent:
    """A trained PPO policy as an :class:`~mjrace.control.agent.Agent`.

    Args:
        actor: callable normalised observation -> action in ``[-1, 1]``.
        meta: the policy file's metadata (method, env overrides, normalisation statistics).
        name: agent name.
        recovery: the scripted reverse-out manoeuvre that the classical agents use too
            (:class:`~mjrace.control.recovery.Recovery`: after ``stuck_time_s`` nearly still,
            reverse with the steering that turns the car back to the driving direction). Training
            episodes end at a wall hit or a stall, so a policy never learned to back out of a
            wall; in a race the car would sit there. ``RecoveryConfig(enabled=False)``: the bare
            policy. Default: enabled.
    """

    def __init__(self, actor, meta: dict, name: str | None = None,
                 recovery: RecoveryConfig | None = None) -> None:
        self.actor = actor
        self.meta = meta
        self.name = name or meta.get("method", "policy")
        self.recovery = Recovery(recovery if recovery is not None else RecoveryConfig())
        mean, var = meta.get("obs_mean"), meta.get("obs_var")
        self.mean = None if mean is None else np.asarray(mean, dtype=np.float32)
        self.std = None if var is None else np.sqrt(np.asarray(var, dtype=np.float32) + meta.get("epsilon", 1e-8))
        self.clip = float(meta["clip_obs"])
        self.observer: Observer | None = None
        self.index = 0

    @classmethod
    def from_file(cls, path: str | os.PathLike, name: str | None = None,
                  recovery: RecoveryConfig | None = None) -> PolicyAgent:
        meta, state = read_policy_file(path)
        try:
            actor = _Actor(meta, state)
        except (ValueError, RuntimeError, TypeError) as exc:
            raise CheckpointError(f"policy file {str(path)!r}: weights do not fit the network: {exc}") from None
        return cls(actor, meta, name, recovery=recovery)

    @classmethod
    def from_model(cls, model, obs_rms, method_cfg, name: str = "training") -> PolicyAgent:
        """The live policy of a training run (used by the periodic evaluation races)."""
        meta = {
            "method": method_cfg.method, "env": method_cfg.env, "clip_obs": method_cfg.training.clip_obs,
            "obs_mean": None if obs_rms is None else np.asarray(obs_rms.mean).tolist(),
            "obs_var": None if obs_rms is None else np.asarray(obs_rms.var).tolist(), "epsilon": 1e-8,
        }

        def actor(obs: np.ndarray) -> np.ndarray:
            a, _ = model.predict(obs.reshape(1, -1), deterministic=True)
            return np.asarray(a).reshape(-1)

        return cls(actor, meta, name)

    def _observation_configs(self, index: int):
        env = dict(self.meta["env"])
        cfg = make_config(None, observation=env.get("observation", {}), target=env.get("target", {}))
        target = cfg.target
        if index != 0 and "planner_cars" in {f.name for f in dataclasses.fields(target)}:
            target = dataclasses.replace(target, planner_cars="all")
        return cfg.observation, target

    def reset(self, context: AgentContext, seed: int | None = None) -> None:
        core = context.extras.get("core") if context.extras else None
        if core is None:
            raise MjraceError(f"agent {self.name!r} needs the race core in AgentContext.extras['core']")
        self.index = context.index
        obs_cfg, target_cfg = self._observation_configs(context.index)
        self.observer = Observer(core, obs_cfg, target_cfg)
        self.observer.reset(core.world.car_states())
        self.recovery.reset()

    def observe(self, observation: AgentObservation) -> np.ndarray:
        """The normalised observation vector this policy was trained on."""
        assert self.observer is not None  # set by reset
        obs = self.observer.update(observation.states)[self.index].astype(np.float32)
        if self.mean is not None:
            obs = np.clip((obs - self.mean) / self.std, -self.clip, self.clip)
        return obs

    def act(self, observation: AgentObservation) -> np.ndarray:
        obs = self.observe(observation)
        assert self.observer is not None  # set by reset
        st = observation.ego
        e2 = wrap_angle(float(st[2]) - float(self.observer.ref_psi[self.index]))
        backing = self.recovery.action(observation.time, float(st[3]), e2)
        if backing is not None:
            return np.clip(np.asarray(backing, dtype=float), -1.0, 1.0)
        return np.clip(np.asarray(self.actor(obs), dtype=float).reshape(2), -1.0, 1.0)
