"""The default Rerun blueprint of a run's recording, and reading it back from a file.

Layout: the scene (a 2-D view of ``world/`` and the geodesic) above the events log, beside a
column of time series: energy (two tabs: ``energy (log10)``, log10 E and log10 of its bound,
shown first, since E falls several decades in a flight and a linear axis shows nothing
after the first seconds, and ``energy``, the linear E, bound, tube radius and events; Rerun
0.41's plots have no logarithmic axis), disturbance, control, and a tab per state component
plus the audit flags.

Scene bounds: the view opens on :func:`scene_bounds`, a box around the planned path (start
to goal), the flown path (from the actual start), the reference, the obstacles and any
extra points, padded; without it the viewer frames whatever it sees first and may cut off
the start. The world is logged with a (1, -1) flip (``decm_mj.recording.rrd``), so the
view's y range is -p_z.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import rerun.blueprint as rrb

from decm_mj.params import STATE_NAMES, Obstacle

SCENE_VIEW = "scene"
LOG_ENERGY_VIEW = "energy (log10)"
ENERGY_VIEW = "energy"
#: Padding of the scene bounds around what they contain, m.
SCENE_PADDING_M = 0.5


@dataclass(frozen=True)
class SceneBounds:
    """An axis-aligned box in the paper's plane: p_x in [x_min, x_max], p_z in [z_min,
    z_max], m."""

    x_min: float
    x_max: float
    z_min: float
    z_max: float

    def contains(self, px: float, pz: float, radius: float = 0.0) -> bool:
        """Whether the disc of ``radius`` (m) around (px, pz) lies inside."""
        return (self.x_min <= px - radius and px + radius <= self.x_max
                and self.z_min <= pz - radius and pz + radius <= self.z_max)

    def view_ranges(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """(x range, y range) of the 2-D view (y = -p_z, the flip of ``world``)."""
        return (self.x_min, self.x_max), (-self.z_max, -self.z_min)


def scene_bounds(paths: Sequence[np.ndarray], obstacles: Sequence[Obstacle],
                 padding: float = SCENE_PADDING_M) -> SceneBounds:
    """The box around every finite point of ``paths`` (each (N, 2) positions, m) and every
    obstacle's disc, padded by ``padding`` m on each side. ValueError when there is nothing
    to bound."""
    pts = [np.asarray(p, dtype=float).reshape(-1, 2) for p in paths]
    pts = [p[np.all(np.isfinite(p), axis=1)] for p in pts]
    lo = [p.min(axis=0) for p in pts if len(p)]
    hi = [p.max(axis=0) for p in pts if len(p)]
    for o in obstacles:
        c = np.asarray(o.center, dtype=float)
        lo.append(c - o.radius)
        hi.append(c + o.radius)
    if not lo:
        raise ValueError("scene_bounds needs at least one point or obstacle")
    a, b = np.min(lo, axis=0) - padding, np.max(hi, axis=0) + padding
    return SceneBounds(float(a[0]), float(b[0]), float(a[1]), float(b[1]))


def default_blueprint(bounds: SceneBounds | None = None) -> rrb.Blueprint:
    """The layout of the module docstring; ``bounds``: the scene view's initial bounds
    (None: the viewer's automatic framing)."""
    visual = None
    if bounds is not None:
        x_range, y_range = bounds.view_ranges()
        visual = rrb.VisualBounds2D(x_range=x_range, y_range=y_range)
    scene = rrb.Vertical(
        rrb.Spatial2DView(name=SCENE_VIEW, origin="/", contents=["+ /world/**", "+ /geodesic"],
                          visual_bounds=visual),
        rrb.TextLogView(name="events", origin="/events"), row_shares=[5, 1])
    energy = rrb.Tabs(
        rrb.TimeSeriesView(name=LOG_ENERGY_VIEW, origin="/energy/log10"),
        rrb.TimeSeriesView(name=ENERGY_VIEW, origin="/energy",
                           contents=["+ /energy/**", "- /energy/log10/**"]),
        active_tab=0)
    series = rrb.Vertical(
        energy,
        rrb.TimeSeriesView(name="disturbance", origin="/disturbance"),
        rrb.TimeSeriesView(name="control", origin="/control"),
        rrb.Tabs(*(rrb.TimeSeriesView(name=name, origin="/",
                                      contents=[f"+ /state/{name}", f"+ /state_ref/{name}"])
                   for name in STATE_NAMES),
                 rrb.TimeSeriesView(name="audit", origin="/audit")),
    )
    return rrb.Blueprint(rrb.Horizontal(scene, series, column_shares=[3, 2]),
                         collapse_panels=True)


def read_view_bounds(path: str | os.PathLike, view: str = SCENE_VIEW) -> SceneBounds | None:
    """The initial bounds of the 2-D view named ``view`` in the default blueprint stored in
    the recording at ``path``, in the paper's plane (None: the view sets none). ValueError
    when the file has no blueprint or no such view."""
    from rerun.chunk import RrdReader

    reader = RrdReader(path)
    if not reader.blueprints():
        raise ValueError(f"{path} holds no blueprint")
    names, ranges = {}, {}
    for chunk in reader.stream(store=reader.blueprints()[0]):
        batch = chunk.to_record_batch()
        entity = chunk.entity_path
        for field in batch.schema.names:
            if field.endswith(":display_name"):
                value = batch.column(field).to_pylist()[-1]
                names[entity] = value[0] if isinstance(value, list) else value
            elif field == "VisualBounds2D:range":
                ranges[entity.rsplit("/", 1)[0]] = batch.column(field).to_pylist()[-1]
    views = [e for e, n in names.items() if n == view and e.startswith("/view/")]
    if not views:
        raise ValueError(f"no view named {view!r} in the blueprint of {path}")
    value = ranges.get(views[0])
    if value is None:
        return None
    rng = value[0] if isinstance(value, list) else value
    (x0, x1), (y0, y1) = rng["x_range"], rng["y_range"]
    return SceneBounds(float(x0), float(x1), -float(y1), -float(y0))


__all__ = ["ENERGY_VIEW", "LOG_ENERGY_VIEW", "SCENE_PADDING_M", "SCENE_VIEW", "SceneBounds",
           "default_blueprint", "read_view_bounds", "scene_bounds"]
