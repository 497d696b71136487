"""Benchmark of the racing line on the 4 real tracks of ../shared/tracks (TUM racetrack-database).

For each track: our line (width 0.5 m, flat 12 m/s^2 g-g limit, no top-speed cap below 100 m/s)
against the database's own minimum-curvature line driven with the same speed profile
procedure (same spline, same sampling step), the largest boundary violation of our line (< 0:
inside by that much) and the end-to-end time (read, solve, speed profile, write). Prints JSON.

    python bench/raceline.py [TRACKS_DIR]
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mjrace.raceline import GGV, compute_raceline, evaluate_line
from mjrace.tracks.io import read_tum

TRACKS = ("Monza", "BrandsHatch", "Norisring", "Spielberg")
WIDTH_M = 0.5
A_G = 12.0


def bench_track(folder: Path, name: str) -> dict:
    ggv = GGV.flat(A_G, A_G, v_max=100.0)
    t0 = time.perf_counter()
    # validate=False: Norisring's database centerline folds its left boundary at s = 1647 m by
    # 1 cm (radius 8.45 m < width 8.46 m), which the track validator rejects.
    track = read_tum(folder / f"{name}.csv", validate=False)
    line = compute_raceline(track, width=WIDTH_M, ggv=ggv)
    with tempfile.TemporaryDirectory() as tmp:
        line.to_tum(Path(tmp) / "line.csv")
    t_total = time.perf_counter() - t0
    db = np.loadtxt(folder / f"{name}_raceline.csv", delimiter=",", comments="#")
    ev = evaluate_line(db, ggv, float(line.s[1] - line.s[0]))
    s, e = track.to_frenet(line.path.xy(line.path.sample(0.1)), )
    viol = float(max(np.max(e - track.width_left(s)), np.max(-track.width_right(s) - e)))
    sd, ed = track.to_frenet(ev.path.xy(ev.path.sample(0.1)))
    viol_db = float(max(np.max(ed - track.width_left(sd)), np.max(-track.width_right(sd) - ed)))
    return {
        "track": name,
        "length_m": round(track.length, 1),
        "points": len(track.points),
        "lap_time_ours_s": round(line.lap_time, 3),
        "lap_time_min_curvature_only_s": line.min_time.get("lap_time_min_curvature_s"),
        "lap_time_database_s": round(ev.lap_time, 3),
        "ours_minus_database_s": round(line.lap_time - ev.lap_time, 3),
        "max_boundary_violation_ours_m": round(viol, 3),
        "max_boundary_violation_database_m": round(viol_db, 3),
        "iterations": line.iterations,
        "solve_time_s": round(line.solve_time_s, 3),
        "end_to_end_s": round(t_total, 3),
    }


def main() -> None:
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else Path(__file__).parents[1] / "../shared/tracks")
    rows = [bench_track(folder, n) for n in TRACKS]
    # The CLI end to end on Monza (process start, import, solve, write), as a user runs it.
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "mjrace.cli", "raceline", str(folder / "Monza.csv"),
             "--width", str(WIDTH_M), "--ggv", f"{A_G},{A_G}", "--out", f"{tmp}/m.csv"],
            check=False, capture_output=True,
        )
        cli_s = time.perf_counter() - t0
    print(json.dumps({"width_m": WIDTH_M, "ggv": f"flat {A_G} m/s^2", "tracks": rows,
                      "monza_cli_end_to_end_s": round(cli_s, 3),
                      "tum_reference_monza_s": {"mincurv": 112, "mincurv_iqp": 361}}, indent=2))


if __name__ == "__main__":
    main()
