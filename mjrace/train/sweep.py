"""Training sweeps: one full run per (method, seed), resumable, then selection and a tournament.

:func:`run_sweep` is what ``mjrace sweep`` calls. Every run is an ordinary training run
(:func:`mjrace.train.trainer.train`, its own vector envs, checkpoints and ``--resume``), run as
one job of a backend (:mod:`mjrace.eval.backends`): on this machine, one after another or as many
side by side as the cores allow; on Ray, one task per run declaring the CPUs it keeps busy (one
per environment process of a ``subproc`` run, else one). A run whose Ray worker is lost is
started again and continues from its last checkpoint. The sweep folder holds::

    sweep.json            the sweep's settings (steps and overrides: a resume must use the same)
    methods/<name>.yaml   the resolved config of each method given as a YAML file (what the
                          workers read: the driver's own file need not exist on them)
    <method>-seed<k>/     one training run folder per method and seed (``mjrace train``'s layout),
                          plus worker.json (host and process of its latest start)
    summary.json          per run: status, steps, policy; the chosen checkpoint; the tournament
    tournament/           the tournament of the chosen policies (``mjrace tournament``'s layout)

With ``resume``, a finished run is left alone, a run with a checkpoint continues from it and a
run without one starts again; then (when asked) each run's checkpoint is chosen on the
validation tracks (:func:`mjrace.train.selection.select_checkpoint`, resumable) and the chosen
policies race each other, and any further agents, in a tournament (resumable). On Ray, the sweep
folder must be on a file system that every node sees (the runs are written by the workers).
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from mjrace.errors import ConfigError, MjraceError
from mjrace.eval.backends import Backend
from mjrace.eval.tournament import TournamentConfig
from mjrace.train.selection import SelectionConfig


@dataclass(frozen=True)
class SweepConfig:
    """A sweep of training runs.

    Attributes:
        methods: method names (shipped configs) or YAML files.
        seeds: training seeds; each method is trained once per seed (``training.seed``).
        steps: total steps of every run (``None``: each method's ``training.total_steps``).
        overrides: config overrides of every run, dotted keys (as ``mjrace train --set``).
        cpus_per_run: CPU cores a run declares (``None``: from its config: ``training.n_envs``
            for a ``subproc`` vector env, 1 for ``dummy``).
        select: after training, choose each run's checkpoint on validation races with these
            settings (``None``: no selection; the tournament then races each ``policy.zip``).
        tournament: after training (and selection), a tournament of the runs' policies, named
            ``<method>-seed<k>``; its ``agents`` are further agents added to them (``None``: no
            tournament).
        tournament_out: the tournament's folder, relative to the sweep's (or absolute): a
            second tournament on other tracks (a fresh set) goes into a folder of its own.
    """

    methods: tuple[str, ...]
    seeds: tuple[int, ...] = (0,)
    steps: int | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    cpus_per_run: float | None = None
    select: SelectionConfig | None = None
    tournament: TournamentConfig | None = None
    tournament_out: str = "tournament"

    def __post_init__(self) -> None:
        if not self.methods:
            raise ConfigError("a sweep needs at least one method")
        if not self.seeds:
            raise ConfigError("a sweep needs at least one seed")
        if len(set(self.seeds)) != len(self.seeds):
            raise ConfigError(f"sweep seeds repeat: {list(self.seeds)}")
        if self.steps is not None and self.steps < 1:
            raise ConfigError(f"sweep steps must be >= 1, got {self.steps}")
        if self.cpus_per_run is not None and not self.cpus_per_run > 0:
            raise ConfigError(f"sweep cpus_per_run must be > 0, got {self.cpus_per_run}")
        if "training.seed" in self.overrides:
            raise ConfigError("a sweep sets training.seed from its seeds; leave it out of the overrides")
        names = [run_name(m, 0) for m in self.methods]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ConfigError(f"sweep methods give the same run names: {dup}")
        if self.tournament is not None and len(self.methods) * len(self.seeds) + len(self.tournament.agents) < 2:
            raise ConfigError("a sweep's tournament needs at least two agents: more runs or further agents")

    def runs(self) -> list[tuple[str, str, int]]:
        """``(run name, method, seed)`` of every run, methods first."""
        return [(run_name(m, s), m, s) for m in self.methods for s in self.seeds]


def run_name(method: str, seed: int) -> str:
    """A run's folder name: ``<method>-seed<k>`` (a YAML file's stem for a file)."""
    p = Path(method)
    stem = p.stem if p.suffix in (".yaml", ".yml") else method
    return f"{stem}-seed{seed}"


def run_cpus(method_cfg) -> float:
    """The CPU cores a training run keeps busy (:func:`mjrace.train.vec_env.run_cores`): one per
    environment process of a ``subproc`` vector env, one per worker of a ``batched`` one
    (``training.workers``, or one per core of this machine when 0), else one (the learner's
    update runs while the workers wait)."""
    from mjrace.train.vec_env import run_cores

    return float(run_cores(method_cfg.training))


def run_status(run: Path) -> tuple[str, int]:
    """``("done" | "partial" | "new", steps)`` of a run folder from its last checkpoint."""
    from mjrace.train.trainer import read_latest

    if not (run / "checkpoints" / "latest.json").exists():
        return "new", 0
    steps = int(read_latest(run)["steps"])
    run_json = run / "run.json"
    total = int(json.loads(run_json.read_text())["total_steps"]) if run_json.exists() else None
    return ("done" if total is not None and steps >= total else "partial"), steps


def train_run(method: str, seed: int, steps: int | None, overrides: dict[str, Any], out: str) -> dict[str, Any]:
    """One run of the sweep (a worker's job): continue it from its checkpoint, or start it."""
    from mjrace.train.callbacks import write_text_atomic
    from mjrace.train.trainer import train

    run = Path(out)
    run.mkdir(parents=True, exist_ok=True)
    write_text_atomic(run / "worker.json", json.dumps(
        {"host": socket.gethostname(), "pid": os.getpid(), "started": time.time()}))
    status, _ = run_status(run)
    summary = train(method, steps=steps, out=run, resume=status != "new",
                    overrides={**overrides, "training.seed": seed}, progress=False)
    return {k: summary[k] for k in ("steps", "t_s", "policy")}


def _check_state(out: Path, cfg: SweepConfig, resume: bool) -> None:
    p = out / "sweep.json"
    settings = {"steps": cfg.steps, "overrides": cfg.overrides}
    if p.exists():
        if not resume:
            raise MjraceError(f"{str(out)!r} holds a sweep: pass --resume to continue it, or another --out")
        try:
            old = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise ConfigError(f"sweep settings {str(p)!r} are corrupt: {exc}") from None
        diff = [f"{k} {old.get(k)!r} != {v!r}" for k, v in settings.items() if old.get(k) != v]
        if diff:
            raise ConfigError(f"{str(out)!r} holds a sweep with other settings ({', '.join(diff)}); "
                              "resume it with the same --steps and --set, or use another --out")
    elif resume:
        raise MjraceError(f"no sweep to resume in {str(out)!r} (no sweep.json)")


def run_sweep(
    cfg: SweepConfig,
    out_dir: str | os.PathLike,
    resume: bool = False,
    backend: Backend | None = None,
    progress: bool = True,
    on_run: Callable[[str, dict], None] | None = None,
) -> dict[str, Any]:
    """Train (or resume) every run of ``cfg`` into ``out_dir`` on ``backend`` (default: local,
    as many runs side by side as the cores allow), then select and race as asked; returns the
    summary (also written to ``out_dir/summary.json``)."""
    from mjrace.eval.backends import JobFailure, LocalBackend, Resources
    from mjrace.eval.race_runner import write_json_atomic
    from mjrace.train.callbacks import write_text_atomic
    from mjrace.train.config import load_method_config

    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"sweep output {str(out)!r} is not a folder")
    # Every method's config with the overrides, checked before anything starts.
    method_cfgs = {m: load_method_config(m, {**cfg.overrides, "training.seed": cfg.seeds[0]}) for m in cfg.methods}
    if cfg.select is not None:
        cfg.select.track_list()
    _check_state(out, cfg, resume)
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "sweep.json", {"methods": list(cfg.methods), "seeds": list(cfg.seeds),
                                           "steps": cfg.steps, "overrides": cfg.overrides})
    backend = backend if backend is not None else LocalBackend(None)
    job_method = {}
    for m, mc in method_cfgs.items():
        if Path(m).suffix in (".yaml", ".yml"):  # resolved (extends merged) into the sweep folder
            p = out / "methods" / f"{Path(m).stem}.yaml"
            p.parent.mkdir(exist_ok=True)
            write_text_atomic(p, yaml.safe_dump(mc.to_dict(), sort_keys=False))
            job_method[m] = str(p.resolve())
        else:
            job_method[m] = m

    runs = cfg.runs()
    table: dict[str, dict[str, Any]] = {}
    todo = []
    for name, method, seed in runs:
        status, steps = run_status(out / name)
        table[name] = {"method": method, "seed": seed, "status": "done" if status == "done" else "todo",
                       "steps": steps, "policy": str(out / name / "policy.zip")}
        if status != "done":
            todo.append((name, method, seed))

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(runs), initial=len(runs) - len(todo), desc="sweep", unit="run")
    # absolute paths: a worker's current folder is not the driver's
    jobs = [(job_method[m], s, cfg.steps, dict(cfg.overrides), str((out / n).resolve())) for n, m, s in todo]
    cpus = [Resources(cpus=cfg.cpus_per_run or run_cpus(method_cfgs[m])) for _, m, _ in todo]
    failed = []
    for i, result in backend.run(train_run, jobs, cpus):
        name = todo[i][0]
        if isinstance(result, JobFailure):
            table[name].update(status="failed", error=result.error, attempts=result.attempts)
            failed.append({"id": name, "error": result.error, "attempts": result.attempts})
        else:
            table[name].update(status="done", steps=result["steps"])
        if on_run is not None:
            on_run(name, table[name])
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    summary: dict[str, Any] = {"runs": table, "failed_runs": failed}

    def write() -> dict[str, Any]:
        write_json_atomic(out / "summary.json", summary)
        return summary

    if failed:  # selection and tournament need every run
        return write()
    if cfg.select is not None:
        from mjrace.train.selection import select_checkpoint

        for name, _, _ in runs:
            sel = select_checkpoint(out / name, cfg.select, progress=progress, backend=backend)
            table[name].update(chosen=sel["policy"], chosen_steps=sel["best"]["steps"])
            write()
    if cfg.tournament is not None:
        from mjrace.eval.tournament import run_tournament

        files = {name: table[name].get("chosen", table[name]["policy"]) for name, _, _ in runs}
        tcfg = dataclasses.replace(cfg.tournament, agents=(*files, *cfg.tournament.agents),
                                   policy_files={**cfg.tournament.policy_files, **files})
        t_out = out / cfg.tournament_out
        ts = run_tournament(tcfg, t_out, progress=progress, backend=backend)
        summary["tournament"] = {
            "out": str(t_out), "n_races": ts["n_races"], "failed_races": ts["failed_races"],
            "win_rate": {a: row["win_rate"] for a, row in ts["agents"].items()},
        }
    return write()
