"""Round-robin tournaments between agents, with the paper's metrics, resumable.

Every pair of agents races ``races_per_pair`` times on each track (3 laps by default); the start
side is drawn from the race's seed (left or right with equal chance, DESIGN.md "Evaluation").
Each finished race is appended to ``races.jsonl`` in the output folder as soon as it ends, so a
stopped tournament resumes where it left off (races already in the file are skipped). The
summary (wins, mean lap time, mean lateral distance from the racing line, wall collisions,
opponent collisions from behind, per agent; and the win matrix) is written atomically to
``summary.json`` and ``summary.md``, and the win matrix as a heat map to ``win_matrix.png``.

The races run on a backend (:mod:`mjrace.eval.backends`): this machine's processes or Ray tasks;
the races and their records are the same on either, only the order of ``races.jsonl`` follows
the finishing order. A race whose Ray worker was lost on every attempt is not recorded (a resume
runs it again) and is listed under ``failed_races`` in the summary.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjrace.errors import ConfigError
from mjrace.eval.backends import Backend, FileRef, JobFailure, LocalBackend, Resources
from mjrace.eval.race_runner import RaceSetup, read_race_log, run_race, write_json_atomic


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
        workers: processes racing side by side with the default (local) backend
            (:func:`mjrace.eval.parallel.run_jobs`); the races and their results do not depend
            on it, only the order of ``races.jsonl``.
        cpus_per_race: CPU cores one race keeps busy (what a Ray task of a race declares).
        policy_files: agents raced from a policy file under a name of their own (agent name ->
            file), e.g. a sweep's chosen policies as ``ours-seed0``; these names need not be
            registered. (A policy file's path in ``agents`` is an agent too, named by its path.)
        pairs: ``"agents"``: every pair of agents races; ``"methods"``: the agents named
            ``<method>-seed<k>`` are one method (:func:`~mjrace.eval.stats.split_agent`), every
            pair of methods races, and its races go through every combination of the two
            methods' seeds in turn (both sides of each combination in consecutive races). Three
            seeds of five methods and ``mcts-lqr`` make 15 pairs instead of 105 (the seeds of
            one method never race each other), so the paper's 20 races per pair stay affordable.
        per_track: ``races_per_pair`` races on each track (the default); ``False``: that many
            over the whole track set, a start (two consecutive races, one per side) per track in
            turn, as the paper's "20 races per pair".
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
    cpus_per_race: float = 1.0
    policy_files: dict[str, str] = field(default_factory=dict)
    pairs: str = "agents"
    per_track: bool = True

    def __post_init__(self) -> None:
        if self.pairs not in ("agents", "methods"):
            raise ConfigError(f"tournament pairs must be 'agents' or 'methods', got {self.pairs!r}")
        if self.workers < 1:
            raise ConfigError(f"tournament workers must be >= 1, got {self.workers}")
        if not self.cpus_per_race > 0:
            raise ConfigError(f"tournament cpus_per_race must be > 0, got {self.cpus_per_race}")


def resolve_tracks(items: tuple[str, ...] | list[str], folder: str | os.PathLike) -> tuple[str, ...]:
    """Track arguments of a tournament from track-set items (:func:`mjrace.tracks.sets.track_set`:
    registry names and groups, TUM files, ``dir:PATH``, ``generated:N:seed=S``): registry tracks
    by name, files by path, generated tracks written once into ``folder`` (a TUM file each).
    Every track is loaded here, so a bad name or file fails before any race."""
    from mjrace.tracks.sets import track_set

    entries = track_set(",".join(items))
    out = Path(folder)
    if any(e.arg is None for e in entries):
        out.mkdir(parents=True, exist_ok=True)
    return tuple(e.race_arg(out) for e in entries)


def method_groups(agents: tuple[str, ...] | list[str]) -> dict[str, list[str]]:
    """The agents by method (``ours-seed1`` is ``ours``), each method's agents by seed, methods in
    the order they first appear."""
    from mjrace.eval.stats import split_agent

    groups: dict[str, list[tuple[int, str]]] = {}
    for a in agents:
        method, seed = split_agent(a)
        groups.setdefault(method, []).append((-1 if seed is None else seed, a))
    return {m: [a for _, a in sorted(g)] for m, g in groups.items()}


def schedule(cfg: TournamentConfig) -> list[dict[str, Any]]:
    """Every race of the tournament, in order, as ``{id, track, agents, seed}``.

    A race's id names its track, its pair (agents, or methods with ``pairs="methods"``) and its
    index ``k`` in the pair; race ``k`` uses seed ``cfg.seed + k``."""
    if cfg.pairs == "methods":
        groups = method_groups(cfg.agents)
        if len(groups) < 2:
            raise ConfigError(f"a tournament of method pairs needs agents of two methods at least, got {list(cfg.agents)}")
        pairs = [(a, b, groups[a], groups[b]) for a, b in itertools.combinations(groups, 2)]
    else:
        pairs = [(a, b, [a], [b]) for a, b in itertools.combinations(cfg.agents, 2)]
    races = []
    for track0 in cfg.tracks if cfg.per_track else (None,):
        for a, b, ga, gb in pairs:
            n_comb = len(ga) * len(gb)
            for k in range(cfg.races_per_pair):
                j = k // 2  # both sides of one start in consecutive races
                if track0 is not None:
                    track, c = track0, j % n_comb  # the seed combination of this start
                else:  # the tracks in turn; the combinations too, one on after each full round of
                    # (track, combination) pairs, so that no combination keeps to one track
                    track = cfg.tracks[j % len(cfg.tracks)]
                    c = (j + j // math.lcm(len(cfg.tracks), n_comb)) % n_comb
                x, y = ga[c % len(ga)], gb[c // len(ga)]
                pair = (y, x) if cfg.swap_sides and k % 2 else (x, y)
                races.append({
                    "id": f"{track}|{a}|{b}|{k}", "track": track, "agents": pair, "seed": cfg.seed + k,
                })
    return races


def use_policy_files(files: dict[str, FileRef]) -> None:
    """Make each policy-file agent of ``files`` (its driver-side path -> a shipped file) load
    from the file's copy on this worker, under its driver-side name (so that the race records
    name it as they would in one process)."""
    from mjrace.agents import register_agent
    from mjrace.agents.policy import PolicyAgent

    for name, ref in files.items():
        local = ref.local_path()
        if local != name:
            register_agent(name, f"policy file {name}")(
                lambda _local=local, _name=name, **_: PolicyAgent.from_file(_local, name=_name))


def policy_file_agents(agents: tuple[str, ...] | list[str]) -> list[str]:
    """The agents that are policy files, not registered names (what a backend ships)."""
    from mjrace.agents import agent_names, is_policy_file

    names = set(agent_names())
    return [a for a in agents if a not in names and is_policy_file(a)]


def _race(setup: RaceSetup, files: dict[str, FileRef] | None = None) -> dict[str, Any]:
    """One race without a progress bar (a worker's job)."""
    if files:
        use_policy_files(files)
    return run_race(setup, progress=False)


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


def _same_race(rec: dict, race: dict) -> bool:
    return rec.get("track") == race["track"] and [c.get("agent") for c in rec.get("cars", [])] == list(race["agents"])


def run_tournament(
    cfg: TournamentConfig,
    out_dir: str | os.PathLike,
    progress: bool = True,
    on_race: Callable[[dict], None] | None = None,
    backend: Backend | None = None,
) -> dict[str, Any]:
    """Run (or resume) the tournament on ``backend`` (default: the local one with
    ``cfg.workers`` processes); returns the summary."""
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"tournament output {str(out)!r} is not a folder")
    out.mkdir(parents=True, exist_ok=True)
    log = out / "races.jsonl"
    done = read_race_log(log)
    _check_resume(out / "config.json", cfg, done)
    if log.exists() and log.stat().st_size and not log.read_bytes().endswith(b"\n"):
        with log.open("a") as f:  # a line cut by a kill: the next record starts on its own line
            f.write("\n")
    planned = schedule(cfg)
    # A recorded race counts only as the very race planned under its id: the same track and
    # cars in the same order (with method pairs, a race's seeds follow the agent list).
    by_id = {r["id"]: r for r in planned}
    done = {i: rec for i, rec in done.items() if i not in by_id or _same_race(rec, by_id[i])}
    todo = [r for r in planned if r["id"] not in done]
    write_json_atomic(out / "config.json", {
        "agents": list(cfg.agents), "tracks": list(cfg.tracks), "races_per_pair": cfg.races_per_pair,
        "laps": cfg.laps, "car": cfg.car, "seed": cfg.seed, "pairs": cfg.pairs, "per_track": cfg.per_track,
        **({"policy_files": dict(cfg.policy_files)} if cfg.policy_files else {}),
    })
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo) + len(done), initial=len(done), desc="tournament", unit="race")
    backend = backend if backend is not None else LocalBackend(cfg.workers)
    files = {**{a: a for a in policy_file_agents(cfg.agents)}, **cfg.policy_files}
    shipped = {a: backend.ship(f) for a, f in files.items() if a in cfg.agents} if todo else {}
    setups = [(RaceSetup(track=race["track"], car=cfg.car, agents=tuple(race["agents"]), laps=cfg.laps,
                         seed=race["seed"], env_overrides=dict(cfg.env_overrides)),
               {a: shipped[a] for a in race["agents"] if a in shipped}) for race in todo]
    failed: list[dict] = []
    for i, result in backend.run(_race, setups, Resources(cpus=cfg.cpus_per_race)):
        race = todo[i]
        if isinstance(result, JobFailure):
            failed.append({"id": race["id"], "error": result.error, "attempts": result.attempts})
            if bar is not None:
                bar.update(1)
            continue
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
    # In schedule order, not finishing order: the means are the same to the last bit whatever
    # order the races ended in (on any backend, with any number of workers).
    summary = summarize([done[r["id"]] for r in planned if r["id"] in done], cfg.agents)
    summary["n_races_on_disk_not_scheduled"] = len(done) - summary["n_races"]
    summary["failed_races"] = failed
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
    failed = summary.get("failed_races") or []
    if failed:
        lines += ["", f"Failed races ({len(failed)}; not recorded, run the tournament again to race them):", ""]
        lines += [f"- {f['id']}: {f['error']} ({f['attempts']} attempts)" for f in failed]
    return "\n".join(lines) + "\n"
