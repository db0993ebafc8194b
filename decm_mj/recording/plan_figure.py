"""PNG of a planned path among the obstacles (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from decm_mj.params import OBSTACLES, VEHICLE, Obstacle
from decm_mj.planning.trajectory import Trajectory


def plot_plan(traj: Trajectory, path: str | os.PathLike, margin: float,
              obstacles: Sequence[Obstacle] = OBSTACLES, title: str = "",
              vehicle_every_s: float = 0.5) -> Path:
    """Draw the (p_x, p_z) path (1 ms resampling), the obstacles (filled) with their
    clearance margin (dashed, m), the vehicle's rotor-arm rectangle every
    ``vehicle_every_s`` seconds, start and goal; save to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Polygon

    _, x, _ = traj.dense(1e-3)
    fig, ax = plt.subplots(figsize=(6.0, 6.0), dpi=110)
    for o in obstacles:
        ax.add_patch(Circle(o.center, o.radius, color="0.45", zorder=1))
        ax.add_patch(Circle(o.center, o.radius + margin, fill=False, ls="--", lw=0.8,
                            color="0.3", zorder=1))
    ax.plot(x[:, 0], x[:, 1], color="tab:blue", lw=1.6, zorder=3, label="planned path")
    ts = np.arange(traj.t0, traj.t_final + 1e-9, vehicle_every_s)
    xs, _ = traj.sample(ts)
    hl, hh = VEHICLE.half_length, VEHICLE.half_height
    body = np.array([[-hl, -hh], [hl, -hh], [hl, hh], [-hl, hh]])
    for px, pz, phi in xs[:, :3]:
        c, s = np.cos(phi), np.sin(phi)
        corners = body @ np.array([[c, s], [-s, c]]) + np.array([px, pz])
        ax.add_patch(Polygon(corners, closed=True, fill=False, lw=0.6, color="tab:orange",
                             zorder=2))
    ax.plot(*traj.x[0, :2], "o", color="tab:green", zorder=4, label="start")
    ax.plot(*traj.x[-1, :2], "*", ms=12, color="tab:red", zorder=4, label="goal")
    ax.set_aspect("equal")
    lo = np.minimum(x[:, :2].min(axis=0), 0.0) - 0.5
    hi = np.maximum(x[:, :2].max(axis=0), 10.0) + 0.5
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_xlabel("p_x [m]")
    ax.set_ylabel("p_z [m]")
    ax.set_title(title or f"plan: T_a = {traj.t_final:.2f} s, margin {margin:.3f} m",
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, bbox_inches="tight")
    plt.close(fig)
    return out


__all__ = ["plot_plan"]
