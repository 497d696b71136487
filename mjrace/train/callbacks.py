"""SB3 callbacks of a training run: statistics, checkpoints, snapshots and evaluation races.

* :class:`StatsCallback` — per rollout: the mean of every reward term per episode, t_s, CBF
  interference, laps and lap times, episode return, the fraction of episodes that ended for
  each reason (``end_<reason>``: what kills the episodes), the mean laps against each kind of
  opponent (``laps_vs_<kind>``: follower, classical agent, self-play snapshot, none), and the
  split of wall time between rollout collection (env) and the PPO update (learner); to
  TensorBoard and to ``curves.csv``.
* :class:`CheckpointCallback` — every ``checkpoint_every`` steps, at a rollout boundary (after the
  update): the model with its optimiser, the VecNormalize statistics and ``latest.json``, each
  written to a temporary name and renamed, ``latest.json`` last, so a run killed at any moment
  resumes from its last complete checkpoint. Also the self-play snapshots of the policy.
* :class:`EvalCallback` — every ``evaluation.every`` steps: 3-lap races against the evaluation
  opponent on the held-out test tracks, one row per race in ``evaluation.csv``.
"""

from __future__ import annotations

import csv
import io
import json
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from mjrace.agents import register_agent
from mjrace.agents.policy import PolicyAgent, export_policy
from mjrace.eval.race_runner import RaceSetup, alternating_side, run_race
from mjrace.sim.race import EndReason
from mjrace.task.reward import TERMS
from mjrace.tracks.registry import track_names

if TYPE_CHECKING:
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
    from tqdm import tqdm


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_csv_atomic(path: Path, rows: list[dict], fields: list[str]) -> None:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    write_text_atomic(path, buf.getvalue())


def read_csv(path: Path) -> list[dict]:
    if not path.exists():
        return []
    with path.open() as f:
        return list(csv.DictReader(f))


#: kinds of training opponent, for the per-kind laps (``laps_vs_<kind>``)
OPPONENT_KINDS = ("follower", "agent", "snapshot", "none")

CURVE_FIELDS = [
    "steps", "episodes", "ep_return", "ep_length", "t_s", "interference", "laps", "best_lap_s",
    "lap_ratio", "progress_m", "collect_s", "train_s", "fps", "learning_rate",
] + [f"r_{k}" for k in TERMS] + [f"end_{k}" for k in EndReason.ALL] + [f"laps_vs_{k}" for k in OPPONENT_KINDS]


def opponent_kind(name: str | None) -> str:
    """The kind of a pool opponent from its name: ``follower``, ``snapshot`` (``snapshot-<k>``),
    ``none`` (a lone-car episode) or ``agent`` (a classical agent: ``lqr``, ``pure-pursuit``)."""
    if name in ("follower", "none"):
        return str(name)
    if name is not None and name.startswith("snapshot"):
        return "snapshot"
    return "agent"


class UpdateThreadsCallback(BaseCallback):
    """Torch threads of the learner: ``update`` threads for the PPO update, one while collecting.

    While the rollout is collected the learner only runs the policy on a batch of 16
    observations between the workers' steps, and more threads there compete with the workers
    for the cores (measured: collecting took 1.8x as long with 2 threads); during the update the
    workers wait, and the cores are the learner's (the update took 0.75x as long with 2)."""

    def __init__(self, update: int) -> None:
        super().__init__()
        self.update = max(1, int(update))

    def _on_rollout_start(self) -> None:
        import torch

        torch.set_num_threads(1)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        import torch

        torch.set_num_threads(self.update)


class StatsCallback(BaseCallback):
    """Logs the per-episode statistics of the finished episodes of each rollout."""

    def __init__(self, out: Path, curriculum, resume_steps: int = 0) -> None:
        super().__init__()
        self.path = out / "curves.csv"
        self.rows = [r for r in read_csv(self.path) if int(r["steps"]) <= resume_steps]
        self.curriculum = curriculum
        self._episodes: list[dict] = []
        self._t_start: float | None = None
        self._t_end: float | None = None
        self.collect_s = self.train_s = 0.0

    def _on_rollout_start(self) -> None:
        now = time.perf_counter()
        if self._t_end is not None:
            self.train_s = now - self._t_end
        self._t_start = now

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            st = info.get("episode_stats")
            if st is not None:
                ep = info.get("episode", {})
                self._episodes.append({**st, "r": ep.get("r", np.nan), "l": ep.get("l", np.nan)})
        return True

    def _on_rollout_end(self) -> None:
        now = time.perf_counter()
        assert self._t_start is not None  # set by _on_rollout_start
        self.collect_s = now - self._t_start
        self._t_end = now
        eps, self._episodes = self._episodes, []
        n_samples = cast("OnPolicyAlgorithm", self.model).n_steps * self.model.n_envs
        row: dict[str, Any] = {
            "steps": self.num_timesteps, "episodes": len(eps), "t_s": self.curriculum.t_s,
            "collect_s": round(self.collect_s, 3), "train_s": round(self.train_s, 3),
            "fps": round(n_samples / max(1e-9, self.collect_s + self.train_s), 1),
            # the step size of the update that follows this rollout (SB3's progress formula)
            "learning_rate": float(self.model.lr_schedule(1.0 - self.num_timesteps / self.model._total_timesteps)),
        }
        lg = self.logger
        lg.record("curriculum/t_s", self.curriculum.t_s)
        lg.record("time/collect_s", self.collect_s)
        lg.record("time/train_s_prev", self.train_s)
        if eps:
            def mean(key: str) -> float:
                return float(np.nanmean([e[key] for e in eps]))

            for k in TERMS:
                v = float(np.mean([e["terms"][k] for e in eps]))
                row[f"r_{k}"] = round(v, 4)
                lg.record(f"reward/{k}", v)
            best = [min(e["lap_times"]) for e in eps if e["lap_times"]]
            ratio = [min(e["lap_times"]) / e["raceline_lap_s"] for e in eps if e["lap_times"]]
            row.update(
                ep_return=round(mean("r"), 4), ep_length=round(mean("l"), 1),
                interference=round(mean("interference"), 5), laps=round(mean("laps"), 3),
                progress_m=round(mean("progress_m"), 1),
                best_lap_s=round(float(np.mean(best)), 3) if best else "",
                lap_ratio=round(float(np.mean(ratio)), 4) if ratio else "",
            )
            for kind in OPPONENT_KINDS:  # what the policy does against each kind of opponent
                laps = [e["laps"] for e in eps if opponent_kind(e.get("opponent")) == kind]
                if laps:
                    row[f"laps_vs_{kind}"] = round(float(np.mean(laps)), 3)
                    lg.record(f"race/laps_vs_{kind}", row[f"laps_vs_{kind}"])
            for k in EndReason.ALL:
                frac = sum(e["end_reason"] == k for e in eps) / len(eps)
                row[f"end_{k}"] = round(frac, 4)
                lg.record(f"end_reason/{k}", frac)
            lg.record("rollout/ep_return", row["ep_return"])
            lg.record("cbf/interference", row["interference"])
            lg.record("race/laps", row["laps"])
            lg.record("race/progress_m", row["progress_m"])
            if best:
                lg.record("race/best_lap_s", row["best_lap_s"])
                lg.record("race/lap_ratio_to_raceline", row["lap_ratio"])
        self.rows.append(row)
        write_csv_atomic(self.path, self.rows, CURVE_FIELDS)


class CheckpointCallback(BaseCallback):
    """Checkpoints, policy exports and self-play snapshots at rollout boundaries."""

    def __init__(self, out: Path, method_cfg, state: dict) -> None:
        super().__init__()
        self.out = out
        self.dir = out / "checkpoints"
        self.dir.mkdir(parents=True, exist_ok=True)
        (out / "snapshots").mkdir(exist_ok=True)
        self.cfg = method_cfg
        self.state = state  # persisted in latest.json: last checkpoint, snapshots, last eval
        self.every = method_cfg.training.checkpoint_every
        self.snap_every = method_cfg.training.snapshot_every

    def _on_training_start(self) -> None:
        if self.state.get("snapshots"):
            self.training_env.env_method("set_snapshots", self.state["snapshots"])

    def _on_rollout_start(self) -> None:
        t = self.model.num_timesteps
        if self.snap_every and t - self.state.get("last_snapshot", 0) >= self.snap_every:
            self.snapshot()
        if t - self.state.get("last_checkpoint", 0) >= self.every:
            self.save()

    def _on_step(self) -> bool:
        return True

    def snapshot(self) -> None:
        t = self.model.num_timesteps
        vn = self.model.get_vec_normalize_env()
        assert vn is not None  # training always wraps its envs in VecNormalize
        p = export_policy(self.model, vn.obs_rms,
                          self.cfg, self.out / "snapshots" / f"snap_{t:09d}.zip")
        snaps = self.state.setdefault("snapshots", [])
        snaps.append(str(p))
        self.state["last_snapshot"] = t
        self.training_env.env_method("set_snapshots", snaps)

    def save(self) -> Path:
        """Write a complete checkpoint and then point ``latest.json`` at it."""

        t = self.model.num_timesteps
        model_p = self.dir / f"ckpt_{t:09d}.zip"
        norm_p = self.dir / f"ckpt_{t:09d}.vecnorm.pkl"
        tmp = self.dir / f"ckpt_{t:09d}.tmp.zip"
        self.model.save(tmp)
        os.replace(tmp, model_p)
        vn = self.model.get_vec_normalize_env()
        assert vn is not None  # training always wraps its envs in VecNormalize
        tmpn = norm_p.with_name(norm_p.name + ".tmp")
        vn.save(cast(str, tmpn))  # SB3 annotates str; it opens any path
        os.replace(tmpn, norm_p)
        export_policy(self.model, vn.obs_rms, self.cfg, self.out / "policy.zip")
        self.state.update(last_checkpoint=t, steps=t, model=model_p.name, vecnorm=norm_p.name)
        write_text_atomic(self.dir / "latest.json", json.dumps(self.state, indent=2))
        self.logger.record("checkpoint/steps", t)
        return model_p


EVAL_FIELDS = [
    "steps", "t_s", "track", "seed", "opponent", "winner", "win", "ego_start_side", "ego_laps",
    "ego_best_lap_s", "ego_mean_lap_s", "opp_laps", "opp_best_lap_s", "raceline_lap_s",
    "lap_ratio", "ego_wall_collisions", "ego_end_reason",
]


def evaluation_races(agent_factory, opponent: str, tracks: list[str], races_per_track: int,
                     laps: int, steps: int = 0, t_s: float = 1.0) -> list[dict]:
    """Race the agent made by ``agent_factory()`` against ``opponent``; one row per race."""

    name = "__training__"
    register_agent(name, "the policy being trained")(lambda **_: agent_factory())
    rows = []
    for track in tracks:
        for k in range(races_per_track):
            # car 0 alternates between the grid's left and right slots (seeds alone drew
            # "left" for both of the default 2 races per track)
            res = run_race(RaceSetup(track=track, agents=(name, opponent), laps=laps, seed=k,
                                     start_side=alternating_side(k)), progress=False)
            ego, opp = res["cars"][0], res["cars"][1]
            rl = res["raceline_lap_time_s"]
            rows.append({
                "steps": steps, "t_s": t_s, "track": track, "seed": k, "opponent": opponent,
                "winner": "policy" if res["winner_index"] == 0 else (opponent if res["winner_index"] == 1 else ""),
                "win": int(res["winner_index"] == 0), "ego_start_side": ego.get("start_side"),
                "ego_laps": ego["laps_completed"], "ego_best_lap_s": ego["best_lap_s"],
                "ego_mean_lap_s": ego["mean_lap_s"], "opp_laps": opp["laps_completed"],
                "opp_best_lap_s": opp["best_lap_s"], "raceline_lap_s": rl,
                "lap_ratio": (ego["best_lap_s"] / rl) if ego["best_lap_s"] else "",
                "ego_wall_collisions": ego["wall_collisions"], "ego_end_reason": ego.get("end_reason"),
            })
    return rows


class EvalCallback(BaseCallback):
    """Evaluation races every ``evaluation.every`` steps, appended to ``evaluation.csv``."""

    def __init__(self, out: Path, method_cfg, state: dict, curriculum, resume_steps: int = 0) -> None:
        super().__init__()

        self.path = out / "evaluation.csv"
        self.rows = [r for r in read_csv(self.path) if int(r["steps"]) <= resume_steps]
        self.cfg = method_cfg
        self.state = state
        self.curriculum = curriculum
        self.tracks = track_names(method_cfg.evaluation.tracks)
        self.every = method_cfg.evaluation.every

    def _on_rollout_start(self) -> None:
        if self.every and self.num_timesteps - self.state.get("last_eval", 0) >= self.every:
            self.evaluate()

    def _on_training_end(self) -> None:
        if self.every and self.num_timesteps > self.state.get("last_eval", 0):
            self.evaluate()

    def _on_step(self) -> bool:
        return True

    def evaluate(self) -> list[dict]:
        ev = self.cfg.evaluation
        model = self.model
        vn = model.get_vec_normalize_env()
        assert vn is not None  # training always wraps its envs in VecNormalize
        obs_rms = vn.obs_rms.copy()
        rows = evaluation_races(
            lambda: PolicyAgent.from_model(model, obs_rms, self.cfg), ev.opponent, self.tracks,
            ev.races_per_track, ev.laps, steps=self.num_timesteps, t_s=self.curriculum.t_s,
        )
        self.rows.extend(rows)
        write_csv_atomic(self.path, self.rows, EVAL_FIELDS)
        self.state["last_eval"] = self.num_timesteps
        self.logger.record("eval/win_rate", float(np.mean([r["win"] for r in rows])))
        self.logger.record("eval/laps", float(np.mean([r["ego_laps"] for r in rows])))
        return rows


class ProgressBarCallback(BaseCallback):
    """A tqdm bar over the whole run (starting at the resumed step)."""

    def __init__(self, total: int, initial: int) -> None:
        super().__init__()
        self.total, self.initial = total, initial
        self.bar: tqdm | None = None

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=self.total, initial=self.initial, unit="step", desc="train", dynamic_ncols=True)

    def _on_step(self) -> bool:
        assert self.bar is not None  # set by _on_training_start
        self.bar.update(self.model.num_timesteps - self.bar.n)
        return True

    def _on_training_end(self) -> None:
        assert self.bar is not None  # set by _on_training_start
        self.bar.close()
