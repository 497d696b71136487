"""Benchmark of the CBF shield: OSQP solve time per filter call and the full call time.

Drives a car at the wall (full throttle, full lock) on a long stadium oval with the shield on,
so most calls solve the QP, and also times calls with a safe command (no QP). The calls are
then repeated, on the same states, with a second shield on the reference method
(``CBFShield(reference=True)``: the straightforward row evaluation and finite-difference
linearisation the fast path replaced), and the largest command difference between the two is
reported. Prints JSON.

    python bench/cbf.py [--steps N]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from mjrace.control.cbf import CBFConfig, CBFShield
from mjrace.tracks import Track
from mjrace.vehicle import load_car
from mjrace.vehicle.dynamics import step


def stadium(straight: float = 400.0, radius: float = 30.0, half_width: float = 3.5) -> Track:
    per = 2 * straight + 2 * np.pi * radius
    pts = []
    for s in np.linspace(0.0, per, 800, endpoint=False):
        if s < straight:
            pts.append((s - straight / 2, -radius))
        elif s < straight + np.pi * radius:
            a = (s - straight) / radius - np.pi / 2
            pts.append((straight / 2 + radius * np.cos(a), radius * np.sin(a)))
        elif s < 2 * straight + np.pi * radius:
            pts.append((straight / 2 - (s - straight - np.pi * radius), radius))
        else:
            a = (s - 2 * straight - np.pi * radius) / radius + np.pi / 2
            pts.append((-straight / 2 + radius * np.cos(a), radius * np.sin(a)))
    return Track(np.array(pts), half_width, half_width, name="stadium")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=150, help="control steps per start")
    args = ap.parse_args()
    track, car = stadium(), load_car("h2h")
    shield = CBFShield(track, car, CBFConfig(), control_dt=0.02, tire_t_s_init=1.0)
    ref = CBFShield(track, car, CBFConfig(), control_dt=0.02, tire_t_s_init=1.0, reference=True)
    solve_us, qp_call_us, per_solve_us, safe_us, n_solves = [], [], [], [], []
    ref_qp_us, ref_safe_us, du_max, runs = [], [], 0.0, []
    for e0, mu, v, side in [(0.0, 0.0, 8.0, 1), (1.5, 0.3, 12.0, 1), (-1.5, -0.3, 5.0, -1)]:
        p = track.to_cartesian(10.0, e0)
        st = np.array([p[0], p[1], float(track.heading(10.0)) + mu, v, 0.0, 0.0])
        shield.reset()
        run: list = []
        runs.append(run)
        for _ in range(args.steps):
            t0 = time.perf_counter()
            u, info = shield.filter(st, np.array([1.0, float(side)]))
            dt_us = (time.perf_counter() - t0) * 1e6
            run.append((st.copy(), np.array([1.0, float(side)]), u))
            if info["qp_solves"]:
                qp_call_us.append(dt_us)
                solve_us.append(info["solve_time_us"])
                per_solve_us.append(info["solve_time_us"] / info["qp_solves"])
                n_solves.append(info["qp_solves"])
            for _ in range(4):
                st = step(st, [u[0], u[1] * car.delta_max], car, 0.005, t_s=1.0, method="euler")
    # the reference method on the same states, in a pass of its own (interleaving the two
    # shields' calls slows both through the caches)
    for run in runs:
        ref.reset()
        for st_k, u_ref, u_k in run:
            t0 = time.perf_counter()
            u_r, info_r = ref.filter(st_k, u_ref)
            if info_r["qp_solves"]:
                ref_qp_us.append((time.perf_counter() - t0) * 1e6)
            du_max = max(du_max, float(np.max(np.abs(u_k - u_r))))
    p = track.to_cartesian(50.0, 0.0)
    st = np.array([p[0], p[1], float(track.heading(50.0)), 8.0, 0.0, 0.0])
    for _ in range(300):
        t0 = time.perf_counter()
        shield.filter(st, np.array([0.3, 0.0]))
        safe_us.append((time.perf_counter() - t0) * 1e6)
    for _ in range(300):
        t0 = time.perf_counter()
        ref.filter(st, np.array([0.3, 0.0]))
        ref_safe_us.append((time.perf_counter() - t0) * 1e6)
    out = {
        "benchmark": "cbf",
        "calls_with_qp": len(solve_us),
        "median_osqp_solve_us_per_solve": float(np.median(per_solve_us)),
        "median_osqp_solve_us_per_call": float(np.median(solve_us)),
        "mean_qp_solves_per_call": float(np.mean(n_solves)),
        "median_filter_call_us_with_qp": float(np.median(qp_call_us)),
        "median_filter_call_us_safe_command": float(np.median(safe_us)),
        "reference_median_filter_call_us_with_qp": float(np.median(ref_qp_us)),
        "reference_median_filter_call_us_safe_command": float(np.median(ref_safe_us)),
        "ratio_with_qp_new_over_reference": float(np.median(qp_call_us) / np.median(ref_qp_us)),
        "max_command_difference_to_reference": du_max,
        "target_filter_call_us_with_qp": 200.0,
        "meets_filter_target": bool(np.median(qp_call_us) <= 200.0),
        "target_osqp_solve_us": 100.0,
        "meets_target": bool(np.median(solve_us) <= 100.0),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
