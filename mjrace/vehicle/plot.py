"""Tire curves of eq. 2 under the curriculum of eq. 4 (the paper's "tire curve variation")."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mjrace.vehicle.params import CarParams, load_car
from mjrace.vehicle.tire import curriculum_tire, pacejka


@dataclass(frozen=True)
class TirePlotConfig:
    """What the tire figure shows."""

    t_s_values: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)
    """Curriculum scales drawn, one curve each."""
    max_slip: float = 0.6
    """Slip-angle range (rad), drawn symmetric about zero."""
    n_points: int = 400
    """Samples per curve."""
    figsize: tuple[float, float] = (9.0, 3.8)
    """Figure size (inches)."""
    dpi: int = 120
    """Resolution of the saved image."""


def tire_curves(
    car: str | CarParams, t_s_values: Sequence[float], max_slip: float, n: int
) -> dict[str, np.ndarray]:
    """``alpha`` and front/rear lateral force per ``t_s``: arrays for plotting or checks."""
    p = load_car(car)
    alpha = np.linspace(-max_slip, max_slip, n)
    out: dict[str, np.ndarray] = {"alpha": alpha}
    for t in t_s_values:
        out[f"front_{t:g}"] = np.asarray(pacejka(alpha, *curriculum_tire(p.B_f, p.C_f, p.D_f, t)))
        out[f"rear_{t:g}"] = np.asarray(pacejka(alpha, *curriculum_tire(p.B_r, p.C_r, p.D_r, t)))
    return out


def plot_tire_curves(
    car: str | CarParams, out: str | Path, config: TirePlotConfig | None = None
) -> Path:
    """Draw front and rear tire curves for each curriculum scale to ``out`` (png/pdf/svg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = config or TirePlotConfig()
    p = load_car(car)
    curves = tire_curves(p, cfg.t_s_values, cfg.max_slip, cfg.n_points)
    fig, axes = plt.subplots(1, 2, figsize=cfg.figsize, sharey=True)
    cmap = plt.get_cmap("viridis")
    for j, (axle, ax) in enumerate(zip(("front", "rear"), axes)):
        for k, t in enumerate(cfg.t_s_values):
            color = cmap(k / max(1, len(cfg.t_s_values) - 1))
            ax.plot(curves["alpha"], curves[f"{axle}_{t:g}"], color=color, label=f"$t_s$ = {t:g}")
        ax.set_title(f"{p.name}: {axle} tire")
        ax.set_xlabel(r"slip angle $\alpha$ (rad)")
        ax.grid(alpha=0.3)
        if j == 0:
            ax.set_ylabel("lateral force F_y (N)")
            ax.legend(fontsize=8)
    fig.suptitle("Tire curve variation with the curriculum (eq. 4)")
    fig.tight_layout()
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=cfg.dpi)
    plt.close(fig)
    return path
