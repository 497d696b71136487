"""Evaluate the shipped policies on the held-out test tracks; JSON to stdout (and a file).

    python scripts/evaluate_policies.py [--methods ours,...] [--races 4] [--first-seed 0] [--no-alone]
                                        [--opponent mcts-lqr] [--workers 2] [--out results/evaluation.json]

Per method: (1) alone on each test track (1 car, 3 laps): best and mean lap time against the
racing line's lap-time estimate; (2) 3-lap races against the opponent, seeds first-seed ..
first-seed + races - 1 per track, the policy starting on the left for even seeds and on the
right for odd ones (balanced sides): wins, laps completed. ``--workers`` races in that many
processes; every race is seeded, so the results do not depend on it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mjrace.eval.parallel import run_jobs
from mjrace.eval.race_runner import RaceSetup, alternating_side, run_race, write_json_atomic
from mjrace.tracks.registry import track_names


def _one(kind: str, method: str, opponent: str, track: str, seed: int, laps: int) -> dict:
    """One evaluation race (``kind`` "alone" or "race"), summarised for the report."""
    if kind == "alone":
        r = run_race(RaceSetup(track=track, agents=(method,), laps=laps, seed=0), progress=False)
        c = r["cars"][0]
        return {"track": track, "laps": c["laps_completed"], "best_lap_s": c["best_lap_s"],
                "mean_lap_s": c["mean_lap_s"], "raceline_lap_s": r["raceline_lap_time_s"],
                "ratio": c["best_lap_s"] / r["raceline_lap_time_s"] if c["best_lap_s"] else None,
                "wall_collisions": c["wall_collisions"], "end_reason": c.get("end_reason")}
    r = run_race(RaceSetup(track=track, agents=(method, opponent), laps=laps, seed=seed,
                           start_side=alternating_side(seed)), progress=False)
    return {"track": track, "seed": seed, "winner": r["winner"], "start_side": r["cars"][0]["start_side"],
            "laps": r["cars"][0]["laps_completed"], "opp_laps": r["cars"][1]["laps_completed"],
            "best_lap_s": r["cars"][0]["best_lap_s"], "wall_collisions": r["cars"][0]["wall_collisions"],
            "end_reason": r["cars"][0].get("end_reason")}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--methods", default="ours,ours-no-cbf,thakkar,e2e")
    ap.add_argument("--opponent", default="mcts-lqr")
    ap.add_argument("--races", type=int, default=4, help="races per test track")
    ap.add_argument("--first-seed", type=int, default=0, help="seed of the first race per track")
    ap.add_argument("--no-alone", action="store_true", help="skip the lone-car laps")
    ap.add_argument("--laps", type=int, default=3)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default="results/evaluation.json")
    a = ap.parse_args()
    methods = a.methods.split(",")
    jobs = []
    for m in methods:
        for track in track_names("test"):
            if not a.no_alone:
                jobs.append(("alone", m, a.opponent, track, 0, a.laps))
            jobs.extend(("race", m, a.opponent, track, k, a.laps)
                        for k in range(a.first_seed, a.first_seed + a.races))
    results: dict[int, dict] = {}
    from tqdm import tqdm

    for i, res in tqdm(run_jobs(_one, jobs, a.workers), total=len(jobs), desc="evaluate", unit="race"):
        results[i] = res
    report = {}
    for m in methods:
        idx = [i for i, j in enumerate(jobs) if j[1] == m]
        alone = [results[i] for i in idx if jobs[i][0] == "alone"]
        races = [results[i] for i in idx if jobs[i][0] == "race"]
        wins = sum(1 for r in races if r["winner"] == m)
        per_track = {t: sum(1 for r in races if r["track"] == t and r["winner"] == m) for t in track_names("test")}
        report[m] = {"opponent": a.opponent, "alone": alone, "races": races, "wins": wins,
                     "wins_per_track": per_track, "n_races": len(races), "win_rate": wins / max(1, len(races))}
        print(m, json.dumps({k: v for k, v in report[m].items() if k != "races"}), flush=True)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(a.out, report)


if __name__ == "__main__":
    main()
