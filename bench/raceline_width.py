"""Does the racing line keep the width it is given? (issue #13)

For each track: the line of ``compute_raceline`` now and the baseline (the same solver with the
fixes of #13 switched off: frozen arc-length weights, bounds at the samples only, no dense
check), both measured independently of the optimiser:

* clearance: the line (its TUM output points, splined) resampled every 0.1 m, distance of each
  sample to the left and right boundary polylines (``Track.boundaries`` every 0.1 m) with
  shapely's STRtree (not the code the optimiser uses); negative where the sample is outside;
* lap time: the line's points through a periodic chord-length cubic spline (scipy), resampled
  every 2 m, three-point (Menger) curvature, and one speed profile (flat g-g limit) for every
  line; also the curvature noise, the RMS of that curvature minus its 22 m moving average;
* where the folder has ``<Track>_raceline.csv`` (the TUM racetrack-database's own line), that
  line measured the same way.

The line measured is the file ``mjrace raceline --out`` writes (``Raceline.to_tum``: the line
every ``out_step_m``), read back, as a user gets it. On a track that crosses itself (Suzuka) each
sample is measured against its own road only: the samples are put on their branch by walking
along the line (``mjrace.raceline.clearance``'s branch assignment; the distances stay shapely's)
and the other branch's boundary inside the crossing is left out.

Prints a JSON table.

    python bench/raceline_width.py TRACKS_DIR [--width 0.5] [--ggv 12,12] [--scale 1.0]
    python bench/raceline_width.py --generated 0,1,2,3 [--car h2h]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import shapely
from scipy.interpolate import CubicSpline

from mjrace.raceline import GGV, RacelineConfig, compute_raceline
from mjrace.raceline.clearance import line_branch_s, outside_window
from mjrace.raceline.io import read_trajectory
from mjrace.raceline.speed_profile import lap_time, speed_profile_closed
from mjrace.tracks.crossings import crossings_of, in_window
from mjrace.tracks.generator import DIRECTIONS, TURN_CLASSES, generate_track
from mjrace.tracks.io import read_tum
from mjrace.tracks.track import Track

#: The solver before issue #13 (fixes off).
BASELINE = RacelineConfig(
    exact_weight_jacobian=False, clearance_max_rounds=0,
    objective_rtol=float("inf"), min_time_weights=(1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1),
    max_step_m=3.0,  # the step of then (2 m since 2026-12-20)
)
CHECK_STEP_M = 0.1
LAP_STEP_M = 2.0
#: Curvature noise: RMS of kappa minus its moving average over 2 * this + 1 samples (22 m).
NOISE_HALF_WINDOW = 5


def spline_resample(xy: np.ndarray, step: float) -> np.ndarray:
    """Points every ``step`` metres (arc length) along the periodic cubic spline through ``xy``."""
    p = np.vstack([xy, xy[:1]])
    u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    cs = CubicSpline(u, p, bc_type="periodic")
    ud = np.linspace(0.0, u[-1], 40 * len(xy) + 1)
    sp = np.linalg.norm(cs(ud, 1), axis=1)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (sp[1:] + sp[:-1]) * np.diff(ud))])
    n = max(8, int(round(s[-1] / step)))
    return cs(np.interp(np.linspace(0.0, s[-1], n, endpoint=False), s, ud))


def menger_curvature(p: np.ndarray) -> np.ndarray:
    a, c = np.roll(p, 1, axis=0), np.roll(p, -1, axis=0)
    ab, bc, ac = p - a, c - p, c - a
    cross = ab[:, 0] * bc[:, 1] - ab[:, 1] * bc[:, 0]
    den = np.linalg.norm(ab, axis=1) * np.linalg.norm(bc, axis=1) * np.linalg.norm(ac, axis=1)
    return 2.0 * cross / den


def _nearest(points: np.ndarray, poly: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Distance of each point to the segments ``poly[i] -> poly[i + 1]`` with ``keep[i]``."""
    seg = np.stack([poly, np.roll(poly, -1, 0)], axis=1)[keep]
    tree = shapely.STRtree(shapely.linestrings(seg))
    _, d = tree.query_nearest(shapely.points(points), return_distance=True, all_matches=False)
    return np.asarray(d, dtype=float)


def measure(track: Track, xy: np.ndarray, ggv: GGV) -> dict:
    """Clearance and lap time of the closed line through ``xy``, measured independently."""
    pts = spline_resample(xy, CHECK_STEP_M)
    s_b = track.sample(CHECK_STEP_M)  # the boundaries, sampled like Track.boundaries
    left, right = track.boundaries(CHECK_STEP_M)
    crossings = crossings_of(track)
    if crossings:
        s, e = track.to_frenet(pts, s_hint=line_branch_s(track, pts, crossings))
    else:
        s, e = track.to_frenet(pts)
    L = track.length
    reach = 2.0 * float(np.max(track.widths_at_points))
    out = {}
    for side, poly, outside in (("left", left, e > track.width_left(s)),
                                ("right", right, e < -track.width_right(s))):
        d = _nearest(pts, poly, np.ones(len(poly), dtype=bool))
        for c in crossings:  # against the own branch's road only
            for mine, other in ((c.window_a, c.window_b), (c.window_b, c.window_a)):
                near = np.array([in_window(float(v), (mine[0] - reach, mine[1] + reach), L) for v in s])
                if near.any():
                    keep = outside_window(s_b, other, L)
                    d[near] = _nearest(pts[near], poly, keep & np.roll(keep, -1))
        d = np.where(outside, -d, d)
        out[f"min_{side}_m"] = round(float(d.min()), 4)
    out["min_m"] = min(out["min_left_m"], out["min_right_m"])
    p = spline_resample(xy, LAP_STEP_M)
    k = menger_curvature(p)
    seg = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)
    s2 = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    v, _ = speed_profile_closed(s2, k, ggv, float(seg.sum()))
    out["lap_time_s"] = round(lap_time(s2, v, float(seg.sum())), 3)
    smooth = np.convolve(np.r_[k[-NOISE_HALF_WINDOW:], k, k[:NOISE_HALF_WINDOW]],
                         np.ones(2 * NOISE_HALF_WINDOW + 1) / (2 * NOISE_HALF_WINDOW + 1), "valid")
    out["kappa_noise"] = round(float(np.sqrt(np.mean((k - smooth) ** 2))), 6)
    return out


def bench_one(track: Track, width: float | None, ggv: GGV, car: str | None,
              db: np.ndarray | None) -> dict:
    row: dict = {"track": track.name, "length_m": round(track.length, 1)}
    for label, cfg in (("baseline", BASELINE), ("now", RacelineConfig())):
        t0 = time.perf_counter()
        line = compute_raceline(track, width=width, car=car, ggv=ggv, config=cfg)
        solve_s = round(time.perf_counter() - t0, 2)
        with tempfile.TemporaryDirectory() as tmp:  # the file the CLI writes, read back
            data, _ = read_trajectory(line.to_tum(Path(tmp) / "line.csv"))
        row[label] = {**measure(track, data[:, 1:3], ggv), "solve_s": solve_s, "points": len(data)}
        row["half_width_m"] = round(0.5 * line.width, 4)
    if db is not None:
        row["database"] = measure(track, db, ggv)
        for label in ("baseline", "now"):
            row[label]["vs_database_pct"] = round(
                100.0 * (row[label]["lap_time_s"] / row["database"]["lap_time_s"] - 1.0), 3
            )
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", nargs="?", help="folder of TUM track CSVs")
    ap.add_argument("--width", type=float, default=None, help="width kept clear (default 0.5 m "
                    "on TUM files, the car's on generated tracks)")
    ap.add_argument("--ggv", default="12,12", help="flat g-g limit A_LAT,A_LONG (m/s^2)")
    ap.add_argument("--scale", type=float, default=1.0, help="scale of the TUM tracks")
    ap.add_argument("--generated", default=None, help="seeds of generated tracks, e.g. 0,1,2")
    ap.add_argument("--car", default="h2h", help="car of the generated tracks' width")
    ap.add_argument("--only", default=None, help="comma-separated track names of the folder")
    args = ap.parse_args()
    a_lat, a_long = (float(x) for x in args.ggv.split(","))
    ggv = GGV.flat(a_lat, a_long)
    rows = []
    if args.folder:
        files = sorted(p for p in Path(args.folder).glob("*.csv")
                       if not p.stem.endswith("_raceline"))
        if args.only:
            files = [p for p in files if p.stem in args.only.split(",")]
        for f in files:
            track = read_tum(f, scale=args.scale, validate=False)
            dbf = f.with_name(f"{f.stem}_raceline.csv")
            db = (np.loadtxt(dbf, delimiter=",", comments="#") * args.scale
                  if dbf.is_file() else None)
            width = 0.5 if args.width is None else args.width
            rows.append(bench_one(track, width, ggv, None, db))
    if args.generated:
        for seed in (int(x) for x in args.generated.split(",")):
            for direction in DIRECTIONS:
                for turns in TURN_CLASSES:
                    track = generate_track(seed, direction, turns)
                    rows.append(bench_one(track, args.width, ggv, args.car, None))
    print(json.dumps({"ggv": args.ggv, "scale": args.scale, "tracks": rows}, indent=1))


if __name__ == "__main__":
    main()
