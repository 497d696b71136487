"""Round-robin tournaments between agents, with the paper's metrics, resumable.

Every pair of agents races ``races_per_pair`` times on each track (3 laps by default); the start
side is drawn from the race's seed (left or right with equal chance, DESIGN.md "Evaluation").
Each finished race is appended to ``races.jsonl`` in the output folder as soon as it ends, so a
stopped tournament resumes where it left off (races already in the file are skipped). The
summary (wins, mean lap time, mean lateral distance from the racing line, wall collisions,
opponent collisions from behind, per agent; and the win matrix) is written atomically to
``summary.json`` and ``summary.md``, and the win matrix as a heat map to ``win_matrix.png``.
"""

from __future__ import annotations

import itertools
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjrace.errors import ConfigError
from mjrace.eval.parallel import run_jobs
from mjrace.eval.race_runner import RaceSetup, run_race, write_json_atomic


@dataclass(frozen=True)
class TournamentConfig:
    """A tournament.

    Attributes:
        agents: agent names taking part.
        tracks: tracks raced on (registry names or TUM files).
        races_per_pair: races of each pair on each track (the paper: 20).
        laps: laps per race (the paper: 3).
        car: vehicle parameter set of every car.
        seed: base seed; race ``k`` of a pair on a track uses ``seed + k``.
        swap_sides: alternate which agent is car 0 between consecutive races of a pair.
        env_overrides: further :class:`~mjrace.task.config.EnvConfig` overrides of every race.
        workers: processes racing side by side (:func:`mjrace.eval.parallel.run_jobs`); the
            races and their results do not depend on it, only the order of ``races.jsonl``.
    """

    agents: tuple[str, ...] = ("ours", "ours-no-cbf", "thakkar", "mcts-lqr", "e2e")
    tracks: tuple[str, ...] = ("test-0", "test-1")
    races_per_pair: int = 20
    laps: int = 3
    car: str = "h2h"
    seed: int = 0
    swap_sides: bool = True
    env_overrides: dict[str, Any] = field(default_factory=dict)
    workers: int = 1

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ConfigError(f"tournament workers must be >= 1, got {self.workers}")


def schedule(cfg: TournamentConfig) -> list[dict[str, Any]]:
    """Every race of the tournament, in order, as ``{id, track, agents, seed}``."""
    races = []
    for track in cfg.tracks:
        for a, b in itertools.combinations(cfg.agents, 2):
            for k in range(cfg.races_per_pair):
                pair = (b, a) if cfg.swap_sides and k % 2 else (a, b)
                races.append({
                    "id": f"{track}|{a}|{b}|{k}", "track": track, "agents": pair,
                    "seed": cfg.seed + k,
                })
    return races


def _race(setup: RaceSetup) -> dict[str, Any]:
    """One race without a progress bar (a worker process's job)."""
    return run_race(setup, progress=False)


def _done_ids(path: Path) -> dict[str, dict]:
    done: dict[str, dict] = {}
    if not path.exists():
        return done
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue  # a line cut by a kill: that race runs again
        done[rec["id"]] = rec
    return done


def _check_resume(path: Path, cfg: TournamentConfig, done: dict[str, dict]) -> None:
    """Refuse to resume races of a tournament with other laps, car or seed (their ids match)."""
    if not done or not path.exists():
        return
    try:
        old = json.loads(path.read_text())
    except json.JSONDecodeError:
        return
    diff = [f"{k} {old[k]!r} != {new!r}" for k, new in (("laps", cfg.laps), ("car", cfg.car),
            ("seed", cfg.seed)) if k in old and old[k] != new]
    if diff:
        raise ConfigError(f"{str(path.parent)!r} holds races of another tournament "
                          f"({', '.join(diff)}); use another output folder")


def run_tournament(
    cfg: TournamentConfig,
    out_dir: str | os.PathLike,
    progress: bool = True,
    on_race: Callable[[dict], None] | None = None,
) -> dict[str, Any]:
    """Run (or resume) the tournament; returns the summary."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"tournament output {str(out)!r} is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    log = out / "races.jsonl"
    done = _done_ids(log)
    _check_resume(out / "config.json", cfg, done)
    if log.exists() and log.stat().st_size and not log.read_bytes().endswith(b"\n"):
        with log.open("a") as f:  # a line cut by a kill: the next record starts on its own line
            f.write("\n")
    planned = schedule(cfg)
    todo = [r for r in planned if r["id"] not in done]
    write_json_atomic(out / "config.json", {
        "agents": list(cfg.agents), "tracks": list(cfg.tracks), "races_per_pair": cfg.races_per_pair,
        "laps": cfg.laps, "car": cfg.car, "seed": cfg.seed,
    })
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo) + len(done), initial=len(done), desc="tournament", unit="race")
    setups = [(RaceSetup(track=race["track"], car=cfg.car, agents=tuple(race["agents"]), laps=cfg.laps,
                         seed=race["seed"], env_overrides=dict(cfg.env_overrides)),) for race in todo]
    for i, result in run_jobs(_race, setups, cfg.workers):
        race = todo[i]
        rec = {"id": race["id"], **result}
        with log.open("a") as f:
            f.write(json.dumps(rec) + "\n")
            f.flush()
            os.fsync(f.fileno())
        done[race["id"]] = rec
        if on_race is not None:
            on_race(rec)
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{race['agents'][0]} v {race['agents'][1]}: {result['winner']}")
    if bar is not None:
        bar.close()
    # Races on disk from a wider earlier schedule (more races per pair, other tracks or
    # agents) stay in races.jsonl but are not counted: the summary is of this tournament.
    ids = {r["id"] for r in planned}
    summary = summarize([rec for rid, rec in done.items() if rid in ids], cfg.agents)
    summary["n_races_on_disk_not_scheduled"] = len(done) - summary["n_races"]
    write_json_atomic(out / "summary.json", summary)
    tmp = out / "summary.md.tmp"
    tmp.write_text(format_summary(summary))
    os.replace(tmp, out / "summary.md")
    from mjrace.eval.race_plot import plot_win_matrix

    png = plot_win_matrix(summary, out / "win_matrix.png.tmp")
    os.replace(png, out / "win_matrix.png")
    return summary


def summarize(records: list[dict], agents: tuple[str, ...] | list[str]) -> dict[str, Any]:
    """Per-agent metrics (the paper's Table I) and the win matrix from race records."""
    per: dict[str, dict[str, list]] = {
        a: {"laps": [], "dist": [], "wall": [], "behind": [], "races": [], "wins": [], "illegal": []}
        for a in agents
    }
    wins = {a: {b: 0 for b in agents} for a in agents}
    for rec in records:
        names = [c["agent"] for c in rec["cars"]]
        for c in rec["cars"]:
            a = c["agent"]
            if a not in per:
                continue
            d = per[a]
            d["laps"] += list(c.get("lap_times_s") or [])
            d["dist"].append(c["mean_raceline_distance_m"])
            d["wall"].append(c["wall_collisions"])
            d["behind"].append(c["opponent_collisions_from_behind"])
            d["illegal"].append(c.get("illegal_lane_changes", 0))
            d["races"].append(1)
            d["wins"].append(1 if rec["winner"] == a else 0)
        if rec["winner"] is not None:
            for other in names:
                if other != rec["winner"] and rec["winner"] in wins and other in wins:
                    wins[rec["winner"]][other] += 1
    table = {}
    for a, d in per.items():
        n = len(d["races"])
        table[a] = {
            "races": n,
            "wins": int(sum(d["wins"])),
            "win_rate": float(np.mean(d["wins"])) if n else None,
            "mean_lap_time_s": float(np.mean(d["laps"])) if d["laps"] else None,
            "mean_raceline_distance_m": float(np.mean(d["dist"])) if n else None,
            "wall_collisions": int(sum(d["wall"])),
            "opponent_collisions_from_behind": int(sum(d["behind"])),
            "illegal_lane_changes": int(sum(d["illegal"])),
        }
    return {"agents": table, "wins": wins, "n_races": len(records)}


def format_summary(summary: dict[str, Any]) -> str:
    """Markdown tables: per-agent metrics and the win matrix (row beat column)."""
    lines = [
        "| agent | races | wins | win rate | mean lap (s) | mean dist. to raceline (m) | wall coll. | opp. coll. from behind | illegal lane ch. |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def f(v, fmt):
        return "-" if v is None else fmt.format(v)

    for a, r in summary["agents"].items():
        lines.append(
            f"| {a} | {r['races']} | {r['wins']} | {f(r['win_rate'], '{:.2f}')} | "
            f"{f(r['mean_lap_time_s'], '{:.2f}')} | {f(r['mean_raceline_distance_m'], '{:.2f}')} | "
            f"{r['wall_collisions']} | {r['opponent_collisions_from_behind']} | {r['illegal_lane_changes']} |"
        )
    agents = list(summary["wins"])
    lines += ["", "Wins (row beat column):", "", "| | " + " | ".join(agents) + " |",
              "|---" * (len(agents) + 1) + "|"]
    for a in agents:
        lines.append(f"| {a} | " + " | ".join(str(summary["wins"][a][b]) for b in agents) + " |")
    return "\n".join(lines) + "\n"
