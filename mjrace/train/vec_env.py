"""A vector env that runs several environments in each worker process.

SB3's ``SubprocVecEnv`` runs one process per environment. The paper's 16 environments on a
two-core machine are then 16 processes taking turns on two cores, with one pipe round trip
(pickled observation, reward and ``info`` dict) per environment and step; ``DummyVecEnv`` runs
them all in the learner's process, on one core. :class:`BatchedSubprocVecEnv` sits between: a
few worker processes (by default one per CPU core), each stepping its slice of the environments
in a :class:`~stable_baselines3.common.vec_env.DummyVecEnv` and answering with one message per
step for the whole slice.

Every environment is stepped, reset and auto-reset exactly as ``DummyVecEnv`` does it (the
worker *is* one), so for the same environment functions and seeds the observations, rewards,
``dones`` and ``infos`` are the same whichever vector env runs them (tests/test_train.py checks
it against ``DummyVecEnv``); only the wall time differs.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnvIndices

from mjrace.errors import ConfigError


def cpu_cores() -> int:
    """The CPU cores this process may use (``os.sched_getaffinity``; ``os.cpu_count`` off Linux)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def default_workers(n_envs: int) -> int:
    """Worker processes for ``n_envs`` environments: one per CPU core, at most one per env."""
    return max(1, min(n_envs, cpu_cores()))


def run_cores(training) -> int:
    """The CPU cores a training run keeps busy (``training`` a
    :class:`~mjrace.train.config.TrainingConfig`): one per environment process of a ``subproc``
    vector env, one per worker of a ``batched`` one (``workers``, or one per core when 0), else
    one. The PPO update gets as many torch threads (``update_threads: 0``), so that runs side by
    side do not each take every core."""
    if training.n_envs <= 1:
        return 1
    if training.vec_env == "subproc":
        return int(training.n_envs)
    if training.vec_env == "batched":
        return min(training.workers, training.n_envs) if training.workers else default_workers(training.n_envs)
    return 1


def split(n_envs: int, n_workers: int) -> list[range]:
    """Contiguous slices of the environment indices, one per worker, sizes differing by <= 1."""
    base, extra = divmod(n_envs, n_workers)
    out, start = [], 0
    for w in range(n_workers):
        size = base + (1 if w < extra else 0)
        out.append(range(start, start + size))
        start += size
    return out


def _worker(remote: Connection, parent: Connection, fns: CloudpickleWrapper) -> None:
    parent.close()
    venv = DummyVecEnv(fns.var)
    try:
        while True:
            cmd, data = remote.recv()
            if cmd == "step":
                obs, rews, dones, infos = venv.step(data)
                remote.send((obs, rews, dones, infos))
            elif cmd == "reset":
                seeds, options = data
                venv._seeds = list(seeds)
                venv._options = list(options)
                obs = venv.reset()
                remote.send((obs, list(venv.reset_infos)))
            elif cmd == "env_method":
                name, args, kwargs, local = data
                remote.send(venv.env_method(name, *args, indices=local, **kwargs))
            elif cmd == "get_attr":
                name, local = data
                remote.send(venv.get_attr(name, indices=local))
            elif cmd == "set_attr":
                name, value, local = data
                venv.set_attr(name, value, indices=local)
                remote.send(None)
            elif cmd == "has_attr":
                remote.send(venv.has_attr(data))
            elif cmd == "is_wrapped":
                cls, local = data
                remote.send(venv.env_is_wrapped(cls, indices=local))
            elif cmd == "render":
                remote.send(venv.get_images())
            elif cmd == "spaces":
                remote.send((venv.observation_space, venv.action_space))
            elif cmd == "close":
                venv.close()
                remote.close()
                break
            else:
                raise NotImplementedError(f"unknown command {cmd!r}")
    except KeyboardInterrupt:
        pass
    except EOFError:  # the parent went away
        venv.close()


class BatchedSubprocVecEnv(VecEnv):
    """``n_envs`` environments in ``n_workers`` processes (``DummyVecEnv`` slices).

    Args:
        env_fns: one function per environment that builds it (called in the worker).
        n_workers: worker processes (``None``: :func:`default_workers`); capped at ``n_envs``.
        start_method: multiprocessing start method (``None``: ``fork`` where available, so that
            the workers share the parent's imported modules, else the platform default).
    """

    def __init__(self, env_fns: list[Callable[[], gym.Env]], n_workers: int | None = None,
                 start_method: str | None = None) -> None:  # fmt: skip
        n_envs = len(env_fns)
        if n_envs < 1:
            raise ConfigError("BatchedSubprocVecEnv needs at least one environment")
        workers = default_workers(n_envs) if n_workers is None else int(n_workers)
        if workers < 1:
            raise ConfigError(f"BatchedSubprocVecEnv: n_workers must be >= 1, got {n_workers}")
        self.slices = split(n_envs, min(workers, n_envs))
        if start_method is None:
            start_method = "fork" if "fork" in mp.get_all_start_methods() else None
        ctx = mp.get_context(start_method)
        self.remotes: list[Connection] = []
        self.processes = []
        for sl in self.slices:
            remote, work_remote = ctx.Pipe()
            fns = CloudpickleWrapper([env_fns[i] for i in sl])
            # daemon: a crashed learner does not leave the workers behind
            p = ctx.Process(target=_worker, args=(work_remote, remote, fns), daemon=True)  # type: ignore[attr-defined]
            p.start()
            work_remote.close()
            self.remotes.append(remote)
            self.processes.append(p)
        self.waiting = False
        self.closed = False
        self.remotes[0].send(("spaces", None))
        obs_space, act_space = self.remotes[0].recv()
        super().__init__(n_envs, obs_space, act_space)

    @property
    def n_workers(self) -> int:
        return len(self.slices)

    # ------------------------------------------------------------------ stepping
    def step_async(self, actions: np.ndarray) -> None:
        for remote, sl in zip(self.remotes, self.slices):
            remote.send(("step", actions[sl.start : sl.stop]))
        self.waiting = True

    def step_wait(self):  # type: ignore[no-untyped-def]
        results = [remote.recv() for remote in self.remotes]
        self.waiting = False
        obs = _concat([r[0] for r in results])
        rews = np.concatenate([r[1] for r in results])
        dones = np.concatenate([r[2] for r in results])
        infos = [info for r in results for info in r[3]]
        return obs, rews, dones, infos

    def reset(self):  # type: ignore[no-untyped-def]
        for remote, sl in zip(self.remotes, self.slices):
            remote.send(("reset", ([self._seeds[i] for i in sl], [self._options[i] for i in sl])))
        results = [remote.recv() for remote in self.remotes]
        self.reset_infos = [info for r in results for info in r[1]]
        self._reset_seeds()
        self._reset_options()
        return _concat([r[0] for r in results])

    def close(self) -> None:
        if self.closed:
            return
        if self.waiting:
            for remote in self.remotes:
                remote.recv()
        for remote in self.remotes:
            remote.send(("close", None))
        for p in self.processes:
            p.join()
        self.closed = True

    def get_images(self) -> Sequence[np.ndarray | None]:
        for remote in self.remotes:
            remote.send(("render", None))
        return [img for remote in self.remotes for img in remote.recv()]

    # ------------------------------------------------------------------ attributes and methods
    def _targets(self, indices: VecEnvIndices) -> list[tuple[int, list[int], list[int]]]:
        """``(worker, local indices, positions in the answer)`` for the global ``indices``."""
        wanted = self._get_indices(indices)
        out: dict[int, tuple[list[int], list[int]]] = {}
        for pos, i in enumerate(wanted):
            w = next(k for k, sl in enumerate(self.slices) if i in sl)
            loc, where = out.setdefault(w, ([], []))
            loc.append(i - self.slices[w].start)
            where.append(pos)
        return [(w, loc, where) for w, (loc, where) in out.items()]

    def _gather(self, cmd: str, make: Callable[[list[int]], tuple], indices: VecEnvIndices) -> list[Any]:
        targets = self._targets(indices)
        for w, loc, _ in targets:
            self.remotes[w].send((cmd, make(loc)))
        answer: list[Any] = [None] * sum(len(loc) for _, loc, _ in targets)
        for w, _, where in targets:
            for pos, value in zip(where, self.remotes[w].recv()):
                answer[pos] = value
        return answer

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:  # type: ignore[no-untyped-def]
        return self._gather("env_method", lambda loc: (method_name, method_args, method_kwargs, loc), indices)

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._gather("get_attr", lambda loc: (attr_name, loc), indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        targets = self._targets(indices)
        for w, loc, _ in targets:
            self.remotes[w].send(("set_attr", (attr_name, value, loc)))
        for w, _, _ in targets:
            self.remotes[w].recv()

    def has_attr(self, attr_name: str) -> bool:
        self.remotes[0].send(("has_attr", attr_name))
        return bool(self.remotes[0].recv())

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._gather("is_wrapped", lambda loc: (wrapper_class, loc), indices)


def _concat(parts: list[Any]) -> Any:
    """Concatenate the workers' observation batches (arrays, or dicts/tuples of arrays)."""
    first = parts[0]
    if isinstance(first, dict):
        return {k: np.concatenate([p[k] for p in parts]) for k in first}
    if isinstance(first, tuple):
        return tuple(np.concatenate([p[j] for p in parts]) for j in range(len(first)))
    return np.concatenate(parts)
