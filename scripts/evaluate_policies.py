"""Evaluate the shipped policies on the held-out test tracks; JSON to stdout (and a file).

    python scripts/evaluate_policies.py [--methods ours,...] [--races 4] [--first-seed 0] [--no-alone]
                                        [--out docs/training_eval.json]

Per method: (1) alone on each test track (1 car, 3 laps): best and mean lap time against the
racing line's lap-time estimate; (2) 3-lap races against mcts-lqr with the start side drawn from
the seed (seeds first-seed .. first-seed + races - 1 per track): wins, laps completed.
"""

from __future__ import annotations

import argparse
import json

from mjrace.eval.race_runner import RaceSetup, run_race, write_json_atomic
from mjrace.tracks.registry import track_names


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--methods", default="ours,ours-no-cbf,thakkar,e2e")
    ap.add_argument("--opponent", default="mcts-lqr")
    ap.add_argument("--races", type=int, default=4, help="races per test track")
    ap.add_argument("--first-seed", type=int, default=0, help="seed of the first race per track")
    ap.add_argument("--no-alone", action="store_true", help="skip the lone-car laps")
    ap.add_argument("--laps", type=int, default=3)
    ap.add_argument("--out", default="docs/training_eval.json")
    a = ap.parse_args()
    report = {}
    for m in a.methods.split(","):
        alone, races = [], []
        for track in track_names("test"):
            if not a.no_alone:
                r = run_race(RaceSetup(track=track, agents=(m,), laps=a.laps, seed=0), progress=False)
                c = r["cars"][0]
                alone.append({"track": track, "laps": c["laps_completed"], "best_lap_s": c["best_lap_s"],
                              "mean_lap_s": c["mean_lap_s"], "raceline_lap_s": r["raceline_lap_time_s"],
                              "ratio": c["best_lap_s"] / r["raceline_lap_time_s"] if c["best_lap_s"] else None,
                              "wall_collisions": c["wall_collisions"], "end_reason": c.get("end_reason")})
            for k in range(a.first_seed, a.first_seed + a.races):
                r = run_race(RaceSetup(track=track, agents=(m, a.opponent), laps=a.laps, seed=k), progress=False)
                races.append({"track": track, "seed": k, "winner": r["winner"],
                              "start_side": r["cars"][0]["start_side"],
                              "laps": r["cars"][0]["laps_completed"],
                              "opp_laps": r["cars"][1]["laps_completed"],
                              "best_lap_s": r["cars"][0]["best_lap_s"]})
        wins = sum(1 for r in races if r["winner"] == m)
        report[m] = {"alone": alone, "races": races, "wins": wins, "n_races": len(races),
                     "win_rate": wins / max(1, len(races))}
        print(m, json.dumps({k: v for k, v in report[m].items() if k != "races"}), flush=True)
    write_json_atomic(a.out, report)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
