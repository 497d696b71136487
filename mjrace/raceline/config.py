"""Settings of the racing-line computation (every coefficient in one place)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class RacelineConfig:
    """How the racing line is computed.

    Attributes:
        step_m: spacing of the uniform resampling of the centerline on which the offsets live
            (m). ``None``: ``length / target_points`` clamped to ``[min_step_m, max_step_m]``.
        target_points: number of samples aimed at when ``step_m`` is ``None``.
        min_step_m: smallest automatic step (m).
        max_step_m: largest automatic step (m). 2: on the 26 full-size TUM circuits (a track
            longer than 3 km hits the cap) the lines of a 2 m step were as fast as or up to
            0.21 % faster than those of 3 m on 22 and at most 0.11 % slower on 4, and faster
            than the database's lines on all 26 (with 3 m, YasMarina was 0.12 % slower);
            docs/raceline.md.
        width_margin_m: margin added to the car's width when no width is given (m); the line
            then keeps ``(car width + margin) / 2`` from each boundary. 0.3: with 0.2 (0.1 m
            from each side of the `h2h` car to the wall) `lqr` and `mcts-lqr` alone touched a
            wall on 1-2 of 30-50 generated tracks and on val-2, always at v_max through a fast
            bend where the body slips 0.15 rad and its rear corner swings 0.07 m out; with 0.3
            they lap the 50 + 30 generated and 8 shipped tracks with one wall contact in all
            (the 50-track set's hardest, gen-cw-steep-2043). 0.4 was tried with the corners at
            0.95 of the tire peaks (``GGVFromCarConfig.lat_fraction``; the `h2h` car's soft tire
            then corners at ~0.25 rad of body slip, its rear corner 0.11 m out): it kept
            gen-cw-steep-7011 clean alone, but pairs and `pure-pursuit` were no better (48 and
            49 of 50 against 49 and 50) and the default race's `mcts-lqr` touched a wall in
            traffic, so the margin stayed 0.3 (results/robustness/*-margin04). Those counts read
            the contacts of a control step's final state only; counted in every physics step
            (2026-12-20), `lqr` and `mcts-lqr` alone touched gen-cw-steep-2043's wall once a lap
            at 0.3 m, where the line runs 0.15 m beside the car's half-width and the car corners
            at 0.18 rad of body slip, 0.13 m outside the line. 0.5 (0.25 m beside the half-width):
            0 contacts alone on the 50 generated tracks, `pure-pursuit` 1 a lap on 2043 (0.4:
            2043 and 2027 3-4 a lap). `formula`'s margin is set by its length either way.
        width_margin_length_frac: the margin is at least this fraction of the car's length: a
            long car's corners swing out further at a given yaw error (a 4.7 m car at 0.05 rad
            by 0.12 m), so 0.2 m is too little for a full-size car at 35 m/s. With 0.1 (0.235 m
            from each side of the `formula` car to the boundary) `lqr` and `mcts-lqr` touched
            Spa's wall at the same place every lap: the tracker 0.07 m off the line, its corner
            0.1 m further out where the boundary bends; with 0.15 (0.35 m) none of the eight
            TUM circuits has a wall contact in 2 laps of either, and the line's lap time grows
            by 0.2 %.
        boundary_tolerance_m: extra clearance kept inside the corridor at the samples, so that
            the spline between samples does not cross the boundary (m).
        max_iterations: re-linearisations of the curvature (QP solves) at most.
        curvature_tol: convergence: the largest gap between the linearised and the true
            curvature of the new line, relative to the line's largest curvature.
        objective_rtol: convergence needs, besides the small curvature gap, the objective to
            change by less than this fraction between iterations: the gap alone is small while
            the trust region still limits the steps (the line sliding across a straight by a
            metre per solve); stopping there left a minimum-curvature line up to 6 % slower on
            generated tracks.
        offset_tol_m: convergence: the largest change of the offsets between iterations (m).
        fail_curvature_tol: if after ``max_iterations`` the curvature gap is still above this
            (relative) value the solve is declared not converged and an error is raised.
        trust_region_m: largest change of an offset in one iteration (m); ``None``: a quarter of
            the mean corridor width. Keeps the Gauss-Newton steps inside the region where the
            linearisation holds.
        arc_length_weighting: weight each sample's squared curvature by the line length it
            stands for (integral of kappa^2 ds rather than a plain sum over samples).
        exact_weight_jacobian: with ``arc_length_weighting``, take the residual of the
            Gauss-Newton step as the weighted curvature ``kappa_i sqrt(|p'_i| / h)`` and
            linearise it whole (weight included). ``False``: freeze the weights at each iterate
            (the line before issue #13), whose fixed point is not a minimum of the integral of
            kappa^2: on the 8 real tracks that minimum-curvature line had a 0.1-18 % larger
            integral (Sepang 8.8 %).
        regularisation: weight of ``sum(alpha^2)`` relative to the (normalised) curvature term;
            makes straights (where every straight line has zero curvature) well posed.
        osqp_eps_abs: OSQP absolute tolerance.
        osqp_eps_rel: OSQP relative tolerance.
        osqp_max_iter: OSQP iteration cap.
        active_set_polish: refine each OSQP solution with projected Newton steps (sparse
            direct solves on the free variables); OSQP alone converges slowly on this
            ill-conditioned QP and leaves the straights near the centerline.
        polish_max_iter: projected Newton steps at most in that refinement.
        min_time: run the minimum-time refinement (see :mod:`mjrace.raceline.mintime`).
        min_time_weights: weights of the path-length term tried by the refinement, relative to
            the curvature term (both normalised); the best lap time wins. Tried in increasing
            order, stopping after two in a row that are not better; the small ones matter on
            short tracks (best 1e-5 to 3e-5 on generated tracks, up to 5 % faster than the
            minimum-curvature line).
        min_time_refine_steps: golden-section steps on ``log(weight)`` around the best grid value.
        output_step_m: spacing of the output arrays (``s, xy, psi, kappa, vx, ax``); ``None``:
            the QP step.
        clearance_check_step_m: spacing of the dense check of the final line against the
            boundaries (along the line, and of the boundary polylines), m; see
            :mod:`mjrace.raceline.clearance`.
        clearance_tolerance_m: the line may come this much closer than ``width / 2`` to a
            boundary before a corrective solve is run (m).
        clearance_max_rounds: corrective solves at most; a line still too close after them
            is an error (0: no corrective solve, the bounds hold at the samples only and the
            line's clearance is only reported).
        v_min_mps: smallest speed kept in the speed profile (guards the lap time at standstill).
    """

    step_m: float | None = None
    target_points: int = 1500
    min_step_m: float = 0.25
    max_step_m: float = 2.0
    width_margin_m: float = 0.5
    width_margin_length_frac: float = 0.15
    boundary_tolerance_m: float = 0.0
    max_iterations: int = 20
    curvature_tol: float = 0.01
    objective_rtol: float = 1e-4
    offset_tol_m: float = 1e-3
    fail_curvature_tol: float = 0.2
    trust_region_m: float | None = None
    arc_length_weighting: bool = True
    exact_weight_jacobian: bool = True
    regularisation: float = 1e-9
    osqp_eps_abs: float = 1e-3
    osqp_eps_rel: float = 1e-3
    osqp_max_iter: int = 20000
    active_set_polish: bool = True
    polish_max_iter: int = 25
    min_time: bool = True
    min_time_weights: tuple[float, ...] = field(
        default=(3e-6, 1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 1e-1)
    )
    min_time_refine_steps: int = 3
    output_step_m: float | None = None
    clearance_check_step_m: float = 0.1
    clearance_tolerance_m: float = 0.002
    clearance_max_rounds: int = 6
    v_min_mps: float = 0.1
