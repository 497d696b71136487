"""The racing line keeps the width it is given, between the optimiser's points too (issue #13).

Clearance is measured here independently of :mod:`mjrace.raceline.clearance`: the line sampled
every 5 cm, the distance of each sample to the boundary polylines with shapely.
"""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
import shapely

from mjrace.cli import main
from mjrace.errors import RacelineError
from mjrace.raceline import GGV, RacelineConfig, compute_raceline
from mjrace.raceline.mincurv import curvature_jacobian
from mjrace.resources import TRACKS_DIR
from mjrace.tracks.generator import generate_track
from mjrace.tracks.io import read_tum, write_tum
from mjrace.tracks.track import Track

ASSETS_DIR = TRACKS_DIR
GGV_12 = GGV.flat(12.0, 12.0)
#: The solver before #13: frozen arc-length weights, the curvature gap alone as convergence,
#: the old weight grid of the minimum-time refinement, no dense check.
BEFORE = RacelineConfig(
    exact_weight_jacobian=False, objective_rtol=float("inf"), clearance_max_rounds=0,
    min_time_weights=(1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1),
)
#: Clearance may fall short of width/2 by this much (m).
TOL_M = 0.01


def min_distance(track: Track, xy: np.ndarray) -> float:
    """Smallest distance (m) of the closed line through ``xy`` (linear between points, sampled
    every 5 cm) to either boundary polyline of ``track``; negative if it leaves the track."""
    p = np.vstack([xy, xy[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    q = np.linspace(0.0, s[-1], int(s[-1] / 0.05), endpoint=False)
    pts = np.c_[np.interp(q, s, p[:, 0]), np.interp(q, s, p[:, 1])]
    sc, e = track.to_frenet(pts)
    inside = (e < track.width_left(sc)) & (e > -track.width_right(sc))
    best = np.inf
    for poly in track.boundaries(0.05):
        d = shapely.distance(shapely.points(pts), shapely.LinearRing(poly))
        best = min(best, float(np.min(np.where(inside, d, -d))))
    return best


def dense_line(line) -> np.ndarray:
    """The line the stack follows (``line.path``) every 5 cm."""
    return line.path.xy(line.path.sample(0.05))


@pytest.fixture(scope="module")
def noisy() -> Track:
    """test-0 with widths varying by +-0.3 m from point to point (1 m apart), like the real
    tracks' measured widths: the kinks of the piecewise-linear boundary fall between the QP's
    samples."""
    base = read_tum(ASSETS_DIR / "test-0.csv")
    rng = np.random.default_rng(13)
    n = len(base.points)
    return Track(base.points, 3.5 + rng.uniform(-0.3, 0.3, n), 3.5 + rng.uniform(-0.3, 0.3, n),
                 name="test-0-noisy")


def test_curvature_jacobian_with_the_arc_length_weight_is_exact():
    """The weighted residual kappa_i |p'_i|^(1/2) and its Jacobian (weight included) agree with
    finite differences."""
    rng = np.random.default_rng(0)
    th = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    ref = np.c_[10 * np.cos(th), 6 * np.sin(th)]
    normal = np.c_[np.cos(th), np.sin(th) * 10 / 6]
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    alpha = rng.uniform(-0.5, 0.5, len(th))
    r, jac = curvature_jacobian(ref + alpha[:, None] * normal, normal, 0.5)
    fd = np.empty((len(th), len(th)))
    for j in range(len(th)):
        d = np.zeros(len(th))
        d[j] = 1e-6
        rp, _ = curvature_jacobian(ref + (alpha + d)[:, None] * normal, normal, 0.5)
        rm, _ = curvature_jacobian(ref + (alpha - d)[:, None] * normal, normal, 0.5)
        fd[:, j] = (rp - rm) / 2e-6
    assert np.allclose(jac.toarray(), fd, atol=1e-6 * np.abs(fd).max())
    k, _ = curvature_jacobian(ref + alpha[:, None] * normal, normal)
    p = ref + alpha[:, None] * normal
    d1 = 0.5 * (np.roll(p, -1, axis=0) - np.roll(p, 1, axis=0))
    assert np.allclose(r, k * np.linalg.norm(d1, axis=1) ** 0.5)


def test_line_keeps_half_the_width_between_the_samples(noisy):
    before = compute_raceline(noisy, car="h2h", ggv=GGV_12, config=BEFORE)
    line = compute_raceline(noisy, car="h2h", ggv=GGV_12)
    half = 0.5 * line.width
    # before: bounds at the samples only, the line cut the boundary's kinks between them
    assert min_distance(noisy, dense_line(before)) < half - TOL_M
    assert min_distance(noisy, dense_line(line)) >= half - TOL_M
    assert min_distance(noisy, line.xy) >= half - TOL_M  # the output points (TUM file)
    assert line.clearance["rounds"] >= 1
    assert line.clearance["min_clearance_m"] >= half - RacelineConfig().clearance_tolerance_m


@pytest.mark.parametrize("which", ["test-1.csv", "generated"])
def test_shipped_and_generated_tracks_keep_the_width_and_get_faster(which):
    track = (read_tum(ASSETS_DIR / which) if which.endswith(".csv")
             else generate_track(7, "ccw", "moderate"))
    before = compute_raceline(track, car="h2h", ggv=GGV_12, config=BEFORE)
    line = compute_raceline(track, car="h2h", ggv=GGV_12)
    assert min_distance(track, dense_line(line)) >= 0.5 * line.width - TOL_M
    assert line.lap_time < before.lap_time  # test-1: 12.545 s against 12.706 s


def test_minimum_curvature_line_reaches_a_lower_curvature_integral():
    """Freezing the arc-length weights stops at a line that is not a minimum of the integral of
    kappa^2 (test-0: 11.0 s against 9.95 s for the minimum-curvature line alone)."""
    track = read_tum(ASSETS_DIR / "test-0.csv")

    def integral(line) -> float:
        return float(np.sum(line.kappa**2) * (line.s[1] - line.s[0]))

    cfg = RacelineConfig(min_time=False)
    old = compute_raceline(track, car="h2h", ggv=GGV_12, config=replace(BEFORE, min_time=False))
    new = compute_raceline(track, car="h2h", ggv=GGV_12, config=cfg)
    assert integral(new) < 0.95 * integral(old)
    assert new.lap_time < 0.95 * old.lap_time


def test_too_few_corrective_rounds_is_an_error_naming_the_place(noisy):
    cfg = RacelineConfig(clearance_tolerance_m=0.0, clearance_max_rounds=1, min_time=False)
    with pytest.raises(RacelineError, match=r"corrective solves.*boundary at s = \d+"):
        compute_raceline(noisy, car="h2h", ggv=GGV_12, config=cfg)


def test_cli_reports_the_clearance_and_writes_a_clear_line(tmp_path, capsys, noisy):
    csv = write_tum(noisy, tmp_path / "noisy.csv")
    out = tmp_path / "line.csv"
    rc = main(["raceline", str(csv), "--width", "0.5", "--ggv", "12,12", "--out", str(out)])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["clearance"]["min_clearance_m"] >= 0.25 - TOL_M
    xy = np.loadtxt(out, delimiter=";", comments="#")[:, 1:3]
    assert min_distance(read_tum(csv), xy) >= 0.25 - TOL_M
