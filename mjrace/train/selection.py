"""Choosing a training run's policy on validation races, never on the test tracks.

PPO runs of this project can get worse late in training (docs/training.md, "Late-training
decline"), so the last checkpoint is not always the best one. :func:`select_checkpoint` races
candidate policies of a run -- its self-play snapshots (``RUN/snapshots/snap_<steps>.zip``, policy
files exported during training) from ``from_frac`` of the run on, and its final ``policy.zip`` --
against an opponent on the **validation** tracks (registry group ``"val"``, disjoint from the
training and the test tracks), and copies the best to ``RUN/policy_val_best.zip``.

Everything goes to ``RUN/selection/``: ``races.csv`` (one row per race, the training evaluation's
columns plus the candidate), appended candidate by candidate so that a stopped selection resumes
with the next candidate; ``summary.json`` (per candidate: wins, laps, mean best lap over the
racing line's estimate; the choice) written atomically; ``config.json`` (a resumed selection
must use the same settings).

The candidates race on a backend (:mod:`mjrace.eval.backends`: this machine's processes or Ray
tasks, each candidate's policy file shipped to its worker); a candidate whose Ray worker was lost
on every attempt is not recorded, and the selection stops with an error naming it once every
other candidate is on disk (running it again races only the missing ones).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from mjrace.agents import is_agent, make_agent
from mjrace.agents.policy import read_policy_file
from mjrace.errors import ConfigError, MjraceError
from mjrace.eval.backends import Backend, FileRef, JobFailure, LocalBackend, Resources
from mjrace.eval.race_runner import write_json_atomic
from mjrace.tracks.registry import GROUPS, SPECS, track_names
from mjrace.train.callbacks import EVAL_FIELDS, evaluation_races, read_csv, write_csv_atomic

#: Columns of ``races.csv``: the candidate, then the training evaluation's columns.
SELECTION_FIELDS_HEAD = ["candidate", "candidate_steps"]


@dataclass(frozen=True)
class SelectionConfig:
    """How a run's candidate policies are compared.

    Attributes:
        tracks: validation tracks: registry names or group names (``"val"``). Never the test
            tracks: a policy chosen on them would make the test results optimistic.
        opponent: agent name raced against (the paper's evaluation opponent).
        races_per_track: races per candidate and track; car 0 alternates between the grid's left
            and right slots (race ``k`` uses seed ``k``).
        laps: laps per race.
        from_frac: candidates are the snapshots taken at or after this fraction of the run's
            total steps (and the final policy).
        every: keep every ``every``-th snapshot of that window, counted back from the newest.
        workers: processes racing candidates side by side (one candidate per process) with the
            default (local) backend.
        cpus_per_candidate: CPU cores one candidate's races keep busy (what its Ray task
            declares).
    """

    tracks: tuple[str, ...] = ("val",)
    opponent: str = "mcts-lqr"
    races_per_track: int = 2
    laps: int = 3
    from_frac: float = 0.5
    every: int = 2
    workers: int = 1
    cpus_per_candidate: float = 1.0

    def __post_init__(self) -> None:
        if self.races_per_track < 1 or self.laps < 1 or self.every < 1 or self.workers < 1:
            raise ConfigError("selection: races_per_track, laps, every and workers must be >= 1, got "
                              f"{self.races_per_track}, {self.laps}, {self.every}, {self.workers}")
        if not 0.0 <= self.from_frac <= 1.0:
            raise ConfigError(f"selection: from_frac must be in [0, 1], got {self.from_frac}")
        if not self.cpus_per_candidate > 0:
            raise ConfigError(f"selection: cpus_per_candidate must be > 0, got {self.cpus_per_candidate}")

    def track_list(self) -> list[str]:
        """The tracks with group names expanded; a test track is refused."""

        out: list[str] = []
        for t in self.tracks:
            out.extend(track_names(t) if t in GROUPS else [t])
        held = [t for t in out if t in SPECS and SPECS[t].group == "test"]
        if held:
            raise ConfigError(f"selection on test tracks {held} would leak the test set; use the 'val' tracks")
        return out


def candidates(run: Path, cfg: SelectionConfig) -> list[tuple[str, int]]:
    """``(policy file relative to the run, steps)`` of the candidates, oldest first; the final
    policy last. A run still training (fewer steps than its ``run.json`` total) is refused: its
    ``policy.zip`` changes at every checkpoint."""

    final = run / "policy.zip"
    run_json = run / "run.json"
    if not final.exists() or not run_json.exists():
        raise MjraceError(f"{str(run)!r} is not a training run (no policy.zip or run.json)")
    total = int(json.loads(run_json.read_text())["total_steps"])
    final_steps = int(read_policy_file(final)[0]["num_timesteps"])
    if final_steps < total:
        raise MjraceError(f"{str(run)!r} has trained {final_steps} of its {total} steps; "
                          "select once it is finished (mjrace train --resume)")
    snaps = []
    for p in sorted((run / "snapshots").glob("snap_*.zip")):
        steps = int(p.stem.split("_")[1])
        if steps >= cfg.from_frac * total and steps < final_steps:
            snaps.append((f"snapshots/{p.name}", steps))
    kept = snaps[::-1][cfg.every - 1::cfg.every][::-1]
    return [*kept, ("policy.zip", final_steps)]


def _race_candidate(run: str, name: str, steps: int, cfg: SelectionConfig, tracks: list[str],
                    policy: FileRef | None = None) -> list[dict]:
    """All validation races of one candidate (a worker's job); ``policy``: the candidate's file
    as shipped by the backend (default: ``run/name`` read where the worker is)."""

    path = policy.local_path() if policy is not None else str(Path(run) / name)
    rows = evaluation_races(lambda: make_agent(path), cfg.opponent, tracks, cfg.races_per_track,
                            cfg.laps, steps=steps)
    return [{"candidate": name, "candidate_steps": steps, **r} for r in rows]


def score(rows: list[dict]) -> dict[str, Any]:
    """A candidate's figures; ``key`` orders them (wins, then laps, then the later candidate)."""
    wins = sum(int(r["win"]) for r in rows)
    laps = sum(int(r["ego_laps"]) for r in rows)
    ratios = [float(r["lap_ratio"]) for r in rows if r["lap_ratio"] not in ("", None)]
    steps = int(rows[0]["candidate_steps"])
    return {"candidate": rows[0]["candidate"], "steps": steps, "races": len(rows), "wins": wins,
            "win_rate": wins / len(rows), "mean_laps": laps / len(rows),
            "mean_lap_ratio": sum(ratios) / len(ratios) if ratios else None,
            "key": [wins, laps, steps]}


def select_checkpoint(run: str | os.PathLike, cfg: SelectionConfig | None = None, progress: bool = True,
                      on_candidate: Callable[[dict], None] | None = None, backend: Backend | None = None) -> dict[str, Any]:
    """Race the candidates of ``run`` (resuming) on ``backend`` (default: the local one with
    ``cfg.workers`` processes), choose the best, copy it to ``RUN/policy_val_best.zip``; returns
    the summary."""

    cfg = cfg or SelectionConfig()
    run = Path(run)
    tracks = cfg.track_list()
    if not is_agent(cfg.opponent):
        raise ConfigError(f"selection: unknown opponent agent {cfg.opponent!r}")
    cands = candidates(run, cfg)
    out = run / "selection"
    out.mkdir(exist_ok=True)
    settings = {**asdict(cfg), "tracks": tracks}
    settings.pop("workers")
    settings.pop("cpus_per_candidate")
    cfg_p = out / "config.json"
    if cfg_p.exists():
        old = json.loads(cfg_p.read_text())
        diff = [f"{k} {old.get(k)!r} != {v!r}" for k, v in settings.items() if k not in ("from_frac", "every")
                and old.get(k) != v]
        if diff:
            raise ConfigError(f"{str(out)!r} holds a selection with other settings ({', '.join(diff)}); "
                              "remove it or use the same settings")
    write_json_atomic(cfg_p, settings)
    fields = SELECTION_FIELDS_HEAD + EVAL_FIELDS
    rows_p = out / "races.csv"
    expected = len(tracks) * cfg.races_per_track
    by_cand: dict[str, list[dict]] = {}
    for r in read_csv(rows_p):
        by_cand.setdefault(r["candidate"], []).append(r)
    todo = [(p, s) for p, s in cands if len(by_cand.get(p, [])) != expected]
    for p, _ in todo:
        by_cand.pop(p, None)  # a partial candidate (not written that way, but an edited file) reruns

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(cands), initial=len(cands) - len(todo), desc="select", unit="candidate")

    def done(rows: list[dict]) -> None:
        by_cand[rows[0]["candidate"]] = rows
        write_csv_atomic(rows_p, [r for rs in by_cand.values() for r in rs], fields)
        sc = score(rows)
        if on_candidate is not None:
            on_candidate(sc)
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{sc['steps']}: {sc['wins']}/{sc['races']} wins")

    backend = backend if backend is not None else LocalBackend(cfg.workers)
    jobs = [(str(run), p, s, cfg, tracks, backend.ship(run / p)) for p, s in todo]
    failed = []
    for i, rows in backend.run(_race_candidate, jobs, Resources(cpus=cfg.cpus_per_candidate)):
        if isinstance(rows, JobFailure):
            failed.append(f"{todo[i][0]} ({rows.error}; {rows.attempts} attempts)")
        else:
            done(rows)
    if bar is not None:
        bar.close()
    if failed:
        raise MjraceError(f"selection of {str(run)!r}: {len(failed)} candidate(s) failed on every attempt: "
                          f"{'; '.join(failed)}; the others are in {str(rows_p)!r}: run it again to race the rest")
    table = sorted((score(by_cand[p]) for p, _ in cands), key=lambda sc: sc["steps"])
    best = max(table, key=lambda sc: sc["key"])
    dest = run / "policy_val_best.zip"
    tmp = dest.with_name(dest.name + ".tmp")
    shutil.copyfile(run / best["candidate"], tmp)
    os.replace(tmp, dest)
    summary = {"run": str(run), "tracks": tracks, "opponent": cfg.opponent, "laps": cfg.laps,
               "races_per_candidate": expected, "candidates": table, "best": best, "policy": str(dest)}
    write_json_atomic(out / "summary.json", summary)
    return summary
