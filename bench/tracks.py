"""Track benchmarks: generation, validation, MJCF build/compile, Frenet throughput (JSON).

Run: ``python bench/tracks.py [--seeds N]``. Times are wall-clock on this machine; the MJCF
numbers are for a paper16 track and, if the development copies exist, for Monza (5.8 km).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import mujoco
import numpy as np

from mjrace.tracks.generator import generate_track
from mjrace.tracks.io import read_tum
from mjrace.tracks.mjcf import build_track_spec
from mjrace.tracks.registry import get_track
from mjrace.tracks.validate import validate_track


def _mjcf(track) -> dict:
    t0 = time.perf_counter()
    spec = build_track_spec(track)
    t1 = time.perf_counter()
    model = spec.compile()
    t2 = time.perf_counter()
    data = mujoco.MjData(model)
    n = 2000
    t3 = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(model, data)
    t4 = time.perf_counter()
    nwall = sum(1 for i in range(model.ngeom) if model.geom(i).name.startswith("wall_")
                and not model.geom(i).name.endswith("visual"))
    return {"track": track.name, "length_m": round(track.length, 1), "ngeom": int(model.ngeom),
            "wall_boxes": nwall, "build_ms": round(1e3 * (t1 - t0), 1),
            "compile_ms": round(1e3 * (t2 - t1), 1),
            "empty_step_us": round(1e6 * (t4 - t3) / n, 2)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=20)
    args = ap.parse_args()
    out: dict = {}
    gen = {}
    for turns in ("moderate", "steep"):
        for direction in ("ccw", "cw"):
            t0 = time.perf_counter()
            for seed in range(args.seeds):
                generate_track(seed, direction, turns)
            gen[f"{direction}-{turns}"] = round(1e3 * (time.perf_counter() - t0) / args.seeds, 2)
    out["generate_ms_per_track"] = gen
    tr = get_track("paper16-ccw-steep-0")
    t0 = time.perf_counter()
    for _ in range(10):
        validate_track(tr)
    out["validate_ms"] = round(1e3 * (time.perf_counter() - t0) / 10, 2)
    out["mjcf"] = [_mjcf(tr)]
    monza = Path("/work/shared/tracks/Monza.csv")
    if monza.exists():
        out["mjcf"].append(_mjcf(read_tum(monza)))
    rng = np.random.default_rng(0)
    n = 100_000
    s = rng.uniform(0, tr.length, n)
    e = rng.uniform(-3.0, 3.0, n)
    xy = tr.to_cartesian(s, e)
    t0 = time.perf_counter()
    s2, e2 = tr.to_frenet(xy)
    dt = time.perf_counter() - t0
    t0 = time.perf_counter()
    tr.to_frenet(xy, s_hint=s)
    dt_hint = time.perf_counter() - t0
    one = xy[0]
    t0 = time.perf_counter()
    for _ in range(2000):
        tr.to_frenet(one)
    dt_one = (time.perf_counter() - t0) / 2000
    x, y = float(one[0]), float(one[1])
    t0 = time.perf_counter()
    for _ in range(5000):
        tr.project_near(x, y, float(s[0]) + 0.3)
    dt_fast = (time.perf_counter() - t0) / 5000
    out["frenet"] = {
        "project_near_us": round(1e6 * dt_fast, 1),
        "points_per_s": round(n / dt), "points_per_s_with_hint": round(n / dt_hint),
        "single_point_us": round(1e6 * dt_one, 1),
        "max_error_mm": round(1e3 * float(max(np.abs(tr.progress_delta(s2, s)).max(),
                                              np.abs(e2 - e).max())), 5),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
