"""Racing line: speed profile, g-g-v, min-curvature QP, TUM I/O, lanes and the CLI.

Synthetic tracks only (a fresh clone has no ../shared); the real-track comparison is in
test_raceline_real.py (slow).
"""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.optimize import least_squares

from mjrace.cli import main
from mjrace.errors import ConfigError, RacelineError
from mjrace.raceline import GGV, Raceline, RacelineConfig, compute_raceline, lap_time, speed_profile
from mjrace.raceline.ggv import GGVFromCarConfig
from mjrace.raceline.lanes import make_lane_grid
from mjrace.raceline.raceline import evaluate_line
from mjrace.tracks.track import Track
from mjrace.vehicle.dynamics import accelerations, slip_angles
from mjrace.vehicle.params import load_car


def rounded_rectangle(a=60.0, b=30.0, r=10.0, step=0.5, w=(3.5, 3.5), vary=0.0) -> Track:
    """Counter-clockwise rounded rectangle: straights a (x) and b (y), corner radius r."""
    pts = []
    corners = [(a / 2, -b / 2, -np.pi / 2), (a / 2, b / 2, 0.0), (-a / 2, b / 2, np.pi / 2),
               (-a / 2, -b / 2, np.pi)]
    for k, (cx, cy, th0) in enumerate(corners):
        th = np.linspace(th0, th0 + np.pi / 2, int(np.pi / 2 * r / step), endpoint=False)
        pts.append(np.c_[cx + r * np.cos(th), cy + r * np.sin(th)])
        nxt = corners[(k + 1) % 4]
        p0 = np.array([cx + r * np.cos(th0 + np.pi / 2), cy + r * np.sin(th0 + np.pi / 2)])
        p1 = np.array([nxt[0] + r * np.cos(nxt[2]), nxt[1] + r * np.sin(nxt[2])])
        n = max(1, int(np.linalg.norm(p1 - p0) / step))
        t = np.linspace(0, 1, n, endpoint=False)[:, None]
        pts.append(p0 + t * (p1 - p0))
    xy = np.vstack(pts)
    phase = np.linspace(0, 2 * np.pi, len(xy), endpoint=False)
    return Track(xy, w[0] + vary * np.sin(phase), w[1] + vary * np.cos(phase), name="rr")


@pytest.fixture(scope="module")
def track() -> Track:
    return rounded_rectangle(vary=0.8)


@pytest.fixture(scope="module")
def line(track) -> Raceline:
    return compute_raceline(track, width=1.0, ggv=GGV.flat(10.0, 8.0, v_max=25.0))


# ------------------------------------------------------------------ speed profile and g-g-v
def test_speed_profile_on_a_circle_is_the_lateral_limit():
    radius, a = 20.0, 9.0
    s = np.linspace(0, 2 * np.pi * radius, 400, endpoint=False)
    v, ax = speed_profile(s, np.full_like(s, 1 / radius), GGV.flat(a, 5.0, v_max=100.0))
    assert np.allclose(v, np.sqrt(a * radius), rtol=1e-6)
    assert np.allclose(ax, 0.0, atol=1e-6)
    assert lap_time(s, v, 2 * np.pi * radius) == pytest.approx(
        2 * np.pi * radius / np.sqrt(a * radius), rel=1e-6
    )


def test_open_straight_accelerates_and_brakes_at_the_limits():
    s = np.linspace(0, 100, 1001)
    ggv = GGV.flat(10.0, 4.0, v_max=1000.0, a_brake=8.0)
    v, _ = speed_profile(s, np.zeros_like(s), ggv, closed=False, v_start=0.0)
    # v^2 = 2 a s while accelerating, then the braking parabola to ... the end is free: accel only.
    assert v[500] == pytest.approx(np.sqrt(2 * 4.0 * 50.0), rel=1e-3)
    assert v[-1] == pytest.approx(np.sqrt(2 * 4.0 * 100.0), rel=1e-3)


def test_closed_profile_brakes_before_a_tight_corner():
    s = np.linspace(0, 400, 800, endpoint=False)
    kappa = np.where((s > 300) & (s < 320), 0.1, 0.0)
    ggv = GGV.flat(10.0, 5.0, v_max=60.0, a_brake=10.0)
    v, ax = speed_profile(s, kappa, ggv)
    assert v[(s > 301) & (s < 319)].max() <= np.sqrt(10.0 / 0.1) + 1e-9
    assert ax.min() == pytest.approx(-10.0, rel=0.05)
    assert ax.max() <= 5.0 + 1e-6
    assert np.all(np.abs(v**2 * kappa) <= 10.0 + 1e-6)


def test_ggv_from_car_uses_tires_drivetrain_and_top_speed():
    car = SimpleNamespace(name="t", m=2.0, D_f=10.0, D_r=8.0, C_m1=20.0, C_m2=0.5,
                          C_roll=1.0, C_d=0.01, v_max=1e9)
    ggv = GGV.from_car(car)
    assert ggv.a_lat_max(5.0) == pytest.approx(GGVFromCarConfig().lat_fraction * 9.0)
    assert GGV.from_car(car, GGVFromCarConfig(lat_fraction=1.0)).a_lat_max(5.0) == pytest.approx(9.0)
    # top speed where C_m1 - C_m2 v - C_roll - C_d v^2 = 0
    v0 = (-0.5 + np.sqrt(0.25 + 4 * 0.01 * 19.0)) / (2 * 0.01)
    assert ggv.v_max == pytest.approx(v0)
    assert ggv.a_long_accel(0.0) == pytest.approx(min(19.0 / 2.0, 8.0 / 2.0))
    assert ggv.a_long_accel(0.9 * v0) < ggv.a_long_accel(0.1 * v0)
    assert ggv.a_long_brake(0.0) > 0


@pytest.mark.parametrize("bad", [0.0, -0.5, 1.2])
def test_ggv_lat_fraction_out_of_range_is_refused(bad):
    with pytest.raises(ConfigError, match="lat_fraction"):
        GGVFromCarConfig(lat_fraction=bad)


def _steady_corner_slip_over_peak(params, v: float, a_lat: float) -> tuple[float, float]:
    """Eq. 2 in a steady corner at speed ``v`` and lateral acceleration ``a_lat``: each axle's
    slip angle over the slip of its Pacejka peak (1 = at the peak)."""
    w = a_lat / v

    def residual(x):
        beta, delta, d = x
        state = np.array([0.0, 0.0, 0.0, v * np.cos(beta), v * np.sin(beta), w])
        return accelerations(state, np.array([d, delta]), params) * np.array([1.0, 1.0, 10.0])

    sol = least_squares(residual, [0.0, 0.02, 0.2],
                        bounds=([-0.5, -params.delta_max, -1.0], [0.5, params.delta_max, 1.0]))
    assert np.abs(sol.fun).max() < 1e-8, "no steady corner at this lateral acceleration"
    beta, delta, _ = sol.x
    slips = slip_angles(np.array([0.0, 0.0, 0.0, v * np.cos(beta), v * np.sin(beta), w]), delta, params)
    peak_f = np.tan(np.pi / (2 * params.C_f)) / params.B_f
    peak_r = np.tan(np.pi / (2 * params.C_r)) / params.B_r
    return abs(slips[0]) / peak_f, abs(slips[1]) / peak_r


def test_speed_profile_corners_leave_the_tires_a_margin():
    """At the g-g-v's lateral limit the full-size car corners with both axles clear of their
    peak slip, so the tracker keeps lateral force to correct with (with lat_fraction = 1 they sit
    at 0.92 of it and the car spun in Austin's esses)."""
    car = load_car("formula")
    ggv = GGV.from_car(car)
    for v in (0.4 * ggv.v_max, 0.8 * ggv.v_max):
        front, rear = _steady_corner_slip_over_peak(car, v, float(ggv.a_lat_max(v)))
        assert front < 0.8 and rear < 0.8
    at_peak = GGV.from_car(car, GGVFromCarConfig(lat_fraction=1.0))
    _, rear = _steady_corner_slip_over_peak(car, 30.0, float(at_peak.a_lat_max(30.0)))
    assert rear > 0.85


# ------------------------------------------------------------------ the racing line
def test_raceline_stays_inside_and_beats_the_centerline(track, line):
    s, e = track.to_frenet(line.path.xy(line.path.sample(0.05)))
    clearance = np.minimum(track.width_left(s) - e, track.width_right(s) + e)
    assert clearance.min() >= 0.5 - 0.02  # width 1.0: centre stays 0.5 m from the boundaries
    centre = evaluate_line(track.points, line.ggv, line.s[1] - line.s[0])
    assert np.abs(line.kappa).max() < 0.8 * np.abs(centre.kappa).max()
    assert line.lap_time < centre.lap_time
    assert line.iterations >= 1 and line.solve_time_s > 0
    assert line.length == pytest.approx(line.path.length)


def test_min_time_refinement_never_slower(track):
    ggv = GGV.flat(10.0, 8.0, v_max=25.0)
    mc = compute_raceline(track, width=1.0, ggv=ggv, config=RacelineConfig(min_time=False))
    mt = compute_raceline(track, width=1.0, ggv=ggv)
    assert mt.lap_time <= mc.lap_time + 1e-9
    assert mt.min_time["lap_time_min_curvature_s"] == pytest.approx(mc.lap_time, abs=1e-3)


def test_raceline_path_has_the_centerline_interface(track, line):
    s_mid = line.s[::25]
    sl, el = line.path.to_frenet(line.path.xy(s_mid) + 0.3 * line.path.normal(s_mid))
    assert np.allclose(el, 0.3, atol=1e-3)
    assert np.allclose(np.mod(sl - s_mid + 1, line.length) - 1, 0, atol=1e-2)
    assert np.allclose(line.path.heading(line.s), line.psi)
    assert np.allclose(line.path.curvature(line.s), line.kappa)
    # offsets: the point at the centerline offset lies on the line
    sc = np.linspace(0, track.length, 50, endpoint=False)
    _, e = line.path.to_frenet(track.to_cartesian(sc, line.offset_at(sc)))
    assert np.abs(e).max() < 0.02
    assert line.speed(line.s[10] + line.length) == pytest.approx(line.vx[10])


def test_wide_clearance_gives_the_centerline_back(track):
    w_min = float(np.min(track.width_left(track.sample(0.5)) + track.width_right(track.sample(0.5))))
    # track with constant widths: keeping (almost) all of it clear pins the line to the middle
    t2 = rounded_rectangle()
    narrow = compute_raceline(t2, width=6.9, ggv=GGV.flat(10, 8))
    assert np.abs(narrow.offset).max() <= 0.05 + 1e-6
    assert w_min > 0


def test_too_narrow_track_names_the_place(track):
    with pytest.raises(RacelineError, match=r"narrower than the width.*s = \d+"):
        compute_raceline(track, width=6.5, ggv=GGV.flat(10, 8))


def test_no_convergence_names_the_place(track):
    cfg = RacelineConfig(max_iterations=1, trust_region_m=0.01, fail_curvature_tol=1e-12,
                         curvature_tol=1e-12, offset_tol_m=1e-12, min_time=False)
    with pytest.raises(RacelineError, match=r"did not converge.*s = \d+"):
        compute_raceline(track, width=1.0, ggv=GGV.flat(10, 8), config=cfg)


def test_default_width_margin_grows_with_car_length(track):
    """The width kept clear is the car's width plus max(margin, a fraction of its length): a long
    car needs room for its corners at a yaw error; the small car keeps the plain margin."""
    from mjrace.vehicle import load_car

    margin, frac = RacelineConfig().width_margin_m, RacelineConfig().width_margin_length_frac
    for name in ("h2h", "formula"):
        car = load_car(name)
        expected = car.width + max(margin, frac * car.length)
        cfg = RacelineConfig(max_iterations=1, fail_curvature_tol=10.0)
        if 2 * min(track.width_left(track.sample(5.0)).min(), track.width_right(track.sample(5.0)).min()) <= expected:
            with pytest.raises(RacelineError, match="narrower|width"):
                compute_raceline(track, car=car, ggv=GGV.flat(10, 8), config=cfg)
        else:
            line = compute_raceline(track, car=car, ggv=GGV.flat(10, 8), config=cfg)
            assert line.width == pytest.approx(expected)
    assert load_car("formula").length * frac > margin > load_car("h2h").length * frac


def test_missing_width_and_car_is_an_error(track):
    with pytest.raises(RacelineError, match="width"):
        compute_raceline(track, ggv=GGV.flat(10, 8))


# ------------------------------------------------------------------ TUM I/O
def test_tum_round_trip(tmp_path, track, line):
    out = line.to_tum(tmp_path / "line.csv")
    first = out.read_text().splitlines()
    assert first[1] == "# s_m;x_m;y_m;psi_rad;kappa_radpm;vx_mps;ax_mps2"
    back = Raceline.from_tum(out, track=track)
    assert np.allclose(back.xy, line.xy, atol=1e-5)
    assert np.allclose(back.psi, line.psi, atol=1e-5)
    assert np.allclose(back.vx, line.vx, atol=1e-5)
    assert back.lap_time == pytest.approx(line.lap_time, rel=1e-3)
    assert back.width == pytest.approx(line.width)
    sc = np.linspace(0, track.length, 40, endpoint=False)
    assert np.allclose(back.offset_at(sc), line.offset_at(sc), atol=0.02)
    # psi is the plain heading of the motion
    d = np.roll(line.xy, -1, axis=0) - line.xy
    ang = np.angle(np.exp(1j * (np.arctan2(d[:, 1], d[:, 0]) - line.psi)))
    assert np.abs(ang).max() < 0.05


def test_the_written_line_is_dense_enough_for_any_spline(tmp_path, track):
    """The file holds the line's own path every metre at most, so that a reader's spline of it
    is the line the clearance was checked on (a chord-length cubic spline through the solver's
    3 m samples strayed 8 mm from it, 1 cm past the clearance on YasMarina)."""
    from scipy.interpolate import CubicSpline

    from mjrace.raceline.io import read_trajectory
    from mjrace.raceline.line import OUT_STEP_M

    coarse = compute_raceline(track, width=1.0, ggv=GGV.flat(10.0, 8.0, v_max=25.0),
                              config=RacelineConfig(step_m=3.0))
    assert np.median(np.diff(coarse.s)) > 2.5
    data, _ = read_trajectory(coarse.to_tum(tmp_path / "line.csv"))
    xy = data[:, 1:3]
    gaps = np.linalg.norm(np.diff(np.vstack([xy, xy[:1]]), axis=0), axis=1)
    assert gaps.max() <= OUT_STEP_M * 1.01
    # on the line's own path, with its speed
    s = data[:, 0]
    np.testing.assert_allclose(xy, coarse.path.xy(s), atol=1e-5)
    np.testing.assert_allclose(data[:, 5], np.interp(s, coarse.s, coarse.vx, period=coarse.length), atol=1e-5)

    def stray(points: np.ndarray) -> float:  # a reader's spline against the line's path
        p = np.vstack([points, points[:1]])
        u = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
        dense = CubicSpline(u, p, bc_type="periodic")(np.linspace(0.0, u[-1], 20 * len(points)))
        s_d, _ = coarse.path.to_frenet(dense)
        return float(np.max(np.linalg.norm(dense - coarse.path.xy(s_d), axis=1)))

    assert stray(xy) < 1e-3
    assert stray(coarse.xy) > 2.0 * stray(xy)
    # the samples themselves on request; a bad step is an error
    data3, _ = read_trajectory(coarse.to_tum(tmp_path / "samples.csv", step_m=None))
    assert len(data3) == len(coarse.s)
    with pytest.raises(RacelineError, match="step_m"):
        coarse.to_tum(tmp_path / "bad.csv", step_m=0.0)


def test_tum_read_errors(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("# s_m;x_m;y_m;psi_rad;kappa_radpm;vx_mps;ax_mps2\n0;1;2;3\n")
    with pytest.raises(RacelineError, match=r"bad.csv:2: expected 7 columns"):
        Raceline.from_tum(bad)
    bad.write_text("# s_m;x_m;y_m;psi_rad;kappa_radpm;vx_mps;ax_mps2\n0;1;x;3;0;1;0\n")
    with pytest.raises(RacelineError, match=r"bad.csv:2: not a number"):
        Raceline.from_tum(bad)


# ------------------------------------------------------------------ lanes
def test_lane_grid(track, line):
    grid = make_lane_grid(track, line, n_checkpoints=24, n_lanes=5, margin=0.5)
    assert grid.lane_offsets.shape == (24, 5) and grid.lane_edges.shape == (24, 6)
    assert grid.lane_xy.shape == (24, 5, 2)
    assert np.all(np.diff(grid.lane_edges, axis=1) > 0)
    e = line.offset_at(grid.checkpoint_s)
    k = np.arange(24)
    lo, hi = grid.lane_edges[k, grid.optimal_lane], grid.lane_edges[k, grid.optimal_lane + 1]
    inside = (e >= lo - 1e-9) & (e <= hi + 1e-9)
    assert np.all(inside | (grid.optimal_lane == 0) | (grid.optimal_lane == 4))
    assert np.array_equal(grid.lane_of(grid.checkpoint_s, grid.lane_offsets[:, 2]), np.full(24, 2))
    assert np.array_equal(grid.lane_of(grid.checkpoint_s, e), grid.optimal_lane)
    assert np.allclose(grid.raceline_speed, line.speed(line.path.to_frenet(
        track.to_cartesian(grid.checkpoint_s, e))[0]))
    # the rounded rectangle has both straights and corners
    assert grid.is_straight.any() and (~grid.is_straight).any()
    # lanes change sides: the racing line uses more than one lane
    assert len(set(grid.optimal_lane.tolist())) > 1
    by_spacing = make_lane_grid(track, line, spacing=10.0, n_lanes=3)
    assert by_spacing.n_checkpoints == round(track.length / 10.0)
    with pytest.raises(RacelineError, match="no room"):
        make_lane_grid(track, line, n_checkpoints=10, n_lanes=3, margin=4.0)


# ------------------------------------------------------------------ CLI
def test_cli_prints_json_and_writes_files(tmp_path, capsys, track):
    from mjrace.tracks.io import write_tum

    csv = write_tum(track, tmp_path / "rr.csv")
    out, png = tmp_path / "line.csv", tmp_path / "line.png"
    rc = main(["raceline", str(csv), "--width", "1.0", "--ggv", "10,8", "--out", str(out),
               "--png", str(png)])
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("lap_time_s", "length_m", "max_abs_curvature", "solve_time_s", "iterations"):
        assert key in data
    assert data["lap_time_s"] > 0 and out.is_file() and png.stat().st_size > 10_000
    assert Raceline.from_tum(out).lap_time == pytest.approx(data["lap_time_s"], rel=1e-3)


def test_cli_out_step_sets_the_spacing_of_the_written_points(tmp_path, capsys, track):
    from mjrace.raceline.io import read_trajectory
    from mjrace.tracks.io import write_tum

    csv = write_tum(track, tmp_path / "rr.csv")
    written = {}
    for step in ("0", "0.1"):  # the solver's samples (about 0.27 m apart here), 0.1 m
        out = tmp_path / f"line-{step}.csv"
        assert main(["raceline", str(csv), "--width", "1.0", "--ggv", "10,8", "--out", str(out),
                     "--out-step", step, "--no-min-time"]) == 0
        written[step], _ = read_trajectory(out)
    capsys.readouterr()
    gaps = np.linalg.norm(np.diff(written["0.1"][:, 1:3], axis=0), axis=1)
    assert gaps.max() <= 0.1 * 1.01
    samples = np.linalg.norm(np.diff(written["0"][:, 1:3], axis=0), axis=1)
    assert samples.min() > 0.1 and len(written["0.1"]) > 2 * len(written["0"])
    assert main(["raceline", str(csv), "--out", str(tmp_path / "x.csv"), "--out-step", "-1"]) == 2
    assert "--out-step" in capsys.readouterr().err


def test_cli_narrow_track_exits_2(tmp_path, capsys, track):
    from mjrace.tracks.io import write_tum

    csv = write_tum(track, tmp_path / "rr.csv")
    rc = main(["raceline", str(csv), "--width", "20", "--ggv", "10,8"])
    err = capsys.readouterr().err
    assert rc == 2 and "narrower" in err and "s = " in err and "Traceback" not in err
    rc = main(["raceline", str(csv), "--width", "1", "--ggv", "10"])
    assert rc == 2 and "--ggv" in capsys.readouterr().err
