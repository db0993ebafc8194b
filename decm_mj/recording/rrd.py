"""The Rerun recording of a run (``recording.rrd``, entities in docs/run-contract.md).

The module that writes recordings (rerun is imported only here and in the other modules of
:mod:`decm_mj.recording`: blueprint, dataset). :func:`write_recording` turns a
:class:`decm_mj.simulation.rollout.Rollout` (arrays sampled every ``log_dt``) plus the planned
path into an ``.rrd`` file, headless, through a per-call :class:`rerun.RecordingStream` (no global
recording state). Every per-sample series goes through ``send_columns`` (one call per
entity, about 0.3 us per sample), so logging a 20 s run at ``log_dt = 2 ms`` costs well
under a second (see ``benchmarks/bench_env_step.py``).

Timeline ``sim_time``: a duration timeline in seconds (stored as integer nanoseconds).

Entities (all positions in the paper's (p_x, p_z) plane, metres):

================================  ==========================================================
``world``                         static Transform3D scale (1, -1, 1): Rerun's 2-D views draw
                                  +y downward, so the flip shows +p_z up. The logged data keep
                                  the paper's coordinates (the viewer's hover readout of the
                                  scene's y is -p_z).
``world/obstacles``               static circles (LineStrips2D outlines, plus their centres).
``world/quad``                    pose over time: Transform3D (translation (p_x, p_z, 0),
                                  rotation phi about the out-of-plane axis), with a static box
                                  spanning the rotor arms (Boxes2D) and ``world/quad/rotors``
                                  (u1 at body +x, u2 at body -x).
``world/path/planned``            static line strip of the planned path.
``world/path/actual``             static line strip of the flown path x[:, :2].
``world/reference``               the reference position x_ref(t)[:2] over time (Points2D).
``world/tube``                    the tube cross-section at t: a circle around x_ref(t)[:2]
                                  of radius :func:`tube_radius` (LineStrips2D per sample).
``geodesic``                      the current geodesic's (p_x, p_z) projection (line strip per
                                  logged sample); same flip as ``world``.
``geodesic/samples/<state>``      the full 6-D geodesic samples: one entity per state
                                  component, S scalars per time (node 0 = x*(t), s = 0; node
                                  S-1 = x(t), s = 1).
``energy/E``                      Riemann energy E(t).
``energy/bound``                  E(t0) exp(-2 lambda (t - t0)).
``energy/tube_radius``            the tube radius r(t) (m).
``energy/log10/E``                log10 E(t) (NaN where E <= 0 or undefined): the decay over
                                  the whole flight (Rerun 0.41's plots have no log axis).
``energy/log10/bound``            log10 of the bound E(t0) exp(-2 lambda (t - t0)).
``disturbance/true/{1,2}``        d(x) on the plant, N.
``disturbance/learned/{1,2}``     d_hat(x), N.
``disturbance/estimated/{1,2}``   the estimate the controller used, N.
``disturbance/eeb``               the estimation error bound in use, N.
``control/u/{1,2}``               input applied to the plant, N.
``control/u_cmd/{1,2}``           input commanded by the controller, N.
``control/u_ref/{1,2}``           reference input u*(t), N.
``state/<name>``                  the paper state x(t), ``state_ref/<name>`` the reference.
``audit/clearance``               signed vehicle-obstacle clearance, m.
``audit/saturated``,              flags as 0/1 scalars.
``audit/geodesic_converged``
``events``                        TextLog entries at the flight's events (first exit from X,
                                  certificate broken, first saturation, first EEB violation,
                                  crash or other early end), from the ``events`` argument.
``energy/events``                 the same events as points on the energy plot (E at the
                                  logged sample nearest each event).
``certificate/ratio``             the certificate's conclusion ratio where checked, and
``certificate/hypotheses_failed`` 1 where a span hypothesis failed (logged samples).
``metadata``                      static TextDocument (JSON of the metadata argument).
================================  ==========================================================

The tube (``world/tube``): with alpha_1 I <= M(x) (alpha_1 = 1 / w_upper for the dual metric
bound W <= w_upper I), the Riemann energy satisfies E(x*, x) >= alpha_1 ||x - x*||^2 (the
geodesic's length in the metric is at least sqrt(alpha_1) times its Euclidean length, which is
at least ||x - x*||; Cauchy-Schwarz on s in [0, 1]). If the energy bound
E(t) <= E(t0) e^{-2 lambda (t - t0)} holds, then

    ||(p_x, p_z) - (p_x*, p_z*)|| <= ||x - x*|| <= r(t),
    r(t) = sqrt(E(t0) / alpha_1) e^{-lambda (t - t0)},

a disc of radius r(t) around the reference position. The tube is skipped (not logged) when
E(t0) or lambda is not finite (controllers without an energy) or alpha1 is None.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import rerun as rr
from rerun.chunk import RrdReader
from rerun.error_utils import RerunWarning

from decm_mj.params import OBSTACLES, STATE_NAMES, VEHICLE, Obstacle, VehicleShape
from decm_mj.recording.blueprint import default_blueprint, scene_bounds
from decm_mj.simulation.rollout import Rollout

TIMELINE = "sim_time"
APPLICATION_ID = "decm-mj"

#: Entities every recording of a run with an energy (finite E(t0), rate and alpha1) contains.
REQUIRED_ENTITIES: tuple[str, ...] = (
    "world/obstacles", "world/quad", "world/path/planned", "world/path/actual", "world/tube",
    "geodesic", "energy/E", "energy/bound",
    "disturbance/true/1", "disturbance/true/2",
    "disturbance/learned/1", "disturbance/learned/2",
    "disturbance/estimated/1", "disturbance/estimated/2", "disturbance/eeb",
    "control/u/1", "control/u/2", "control/u_ref/1", "control/u_ref/2",
    *(f"state/{name}" for name in STATE_NAMES),
)

_SCALARS = "Scalars:scalars"
_BLUE, _GREY, _RED, _GREEN, _ORANGE = (
    (40, 90, 220), (120, 120, 120), (210, 60, 50), (40, 160, 80), (230, 140, 30))


class RecordingError(ValueError):
    """Bad input to the recorder, or a recording that cannot be read back."""


def tube_radius(t: np.ndarray, energy0: float, rate: float, alpha1: float) -> np.ndarray:
    """Radius (m) of the tube implied by the energy bound, for times t (T,) s from t[0].

    r(t) = sqrt(E0 / alpha1) exp(-rate (t - t[0])); see the module docstring. energy0: the
    initial Riemann energy E(t0); rate: lambda, 1/s; alpha1: lower eigenvalue bound on M.
    """
    if not (math.isfinite(alpha1) and alpha1 > 0):
        raise RecordingError(f"alpha1 must be a positive finite number, got {alpha1!r}")
    if not (math.isfinite(energy0) and energy0 >= 0):
        raise RecordingError(f"energy0 must be a non-negative finite number, got {energy0!r}")
    t = np.asarray(t, dtype=float)
    return math.sqrt(energy0 / alpha1) * np.exp(-rate * (t - t[0]))


def energy_bound(t: np.ndarray, energy0: float, rate: float) -> np.ndarray:
    """E(t0) exp(-2 rate (t - t[0])) for times t (T,) s."""
    t = np.asarray(t, dtype=float)
    return energy0 * np.exp(-2.0 * rate * (t - t[0]))


def _circle(center: np.ndarray, radius: float, n: int) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    return np.stack([center[0] + radius * np.cos(a), center[1] + radius * np.sin(a)], axis=-1)


def _as_path(name: str, path: np.ndarray | None) -> np.ndarray:
    """(N, 2) positions from a path (N, 2) or states (N, 6)."""
    if path is None:
        return np.zeros((0, 2))
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 6):
        raise RecordingError(f"{name} must have shape (N, 2) or (N, 6), got {p.shape}")
    if not np.all(np.isfinite(p[:, :2])):
        raise RecordingError(f"{name} contains non-finite positions")
    return p[:, :2]


class _Writer:
    """Sends the columns of one rollout into one RecordingStream."""

    def __init__(self, rec: rr.RecordingStream, t: np.ndarray):
        self.rec = rec
        self.t = t
        self.index = [rr.TimeColumn(TIMELINE, duration=t)]

    def scalars(self, entity: str, values: np.ndarray) -> None:
        self.rec.send_columns(entity, indexes=self.index,
                              columns=rr.Scalars.columns(scalars=np.asarray(values, float)))

    def strips(self, entity: str, strips: np.ndarray, stride: int = 1) -> None:
        """One line strip per sample: strips (T, K, 2), every stride-th sample."""
        idx = [rr.TimeColumn(TIMELINE, duration=self.t[::stride])]
        sub = np.ascontiguousarray(strips[::stride], dtype=np.float32)
        self.rec.send_columns(
            entity, indexes=idx,
            columns=rr.LineStrips2D.columns(strips=sub).partition(np.ones(len(sub), int)))


def _log_static_scene(rec: rr.RecordingStream, planned: np.ndarray, actual: np.ndarray,
                      obstacles: Sequence[Obstacle], vehicle: VehicleShape,
                      circle_points: int) -> None:
    flip = rr.Transform3D(scale=[1.0, -1.0, 1.0])
    rec.log("world", flip, static=True)
    rec.log("geodesic", flip, static=True)
    rec.log("world/obstacles", rr.LineStrips2D(
        [_circle(o.center, o.radius, circle_points) for o in obstacles],
        colors=[_RED], labels=[o.name for o in obstacles], radii=0.02), static=True)
    rec.log("world/obstacles/centers", rr.Points2D(
        [o.center for o in obstacles], colors=[_RED], radii=0.04), static=True)
    rec.log("world/path/planned", rr.LineStrips2D([planned], colors=[_GREY], radii=0.015),
            static=True)
    rec.log("world/path/actual", rr.LineStrips2D([actual], colors=[_BLUE], radii=0.015),
            static=True)
    rec.log("world/quad", rr.Boxes2D(half_sizes=[[vehicle.half_length, vehicle.half_height]],
                                     colors=[_BLUE], labels=["quad"]), static=True)
    rec.log("world/quad/rotors", rr.Points2D(
        [[vehicle.half_length, 0.0], [-vehicle.half_length, 0.0]],
        labels=["u1", "u2"], colors=[_ORANGE], radii=0.03), static=True)


_SERIES_STYLES = {
    "energy/E": ("E", _BLUE), "energy/bound": ("E(0) exp(-2 lambda t)", _RED),
    "energy/tube_radius": ("tube radius (m)", _GREEN), "disturbance/eeb": ("EEB", _GREY),
    "energy/log10/E": ("log10 E", _BLUE),
    "energy/log10/bound": ("log10 E(0) exp(-2 lambda t)", _RED),
}


def log10_or_nan(values: np.ndarray) -> np.ndarray:
    """log10 of ``values`` (T,), NaN where a value is not positive and finite."""
    v = np.asarray(values, dtype=float)
    out = np.full(v.shape, np.nan)
    good = np.isfinite(v) & (v > 0)
    out[good] = np.log10(v[good])
    return out


def _style(rec: rr.RecordingStream, entity: str) -> None:
    name, color = _SERIES_STYLES[entity]
    rec.log(entity, rr.SeriesLines(names=name, colors=[color]), static=True)


def write_recording(
    path: str | os.PathLike,
    rollout: Rollout,
    planned_path: np.ndarray | None = None,
    *,
    rate: float,
    alpha1: float | None,
    application_id: str = APPLICATION_ID,
    recording_id: str | None = None,
    metadata: Mapping | None = None,
    events: Sequence[tuple[float, str]] = (),
    certificate: Mapping | None = None,
    obstacles: Sequence[Obstacle] = OBSTACLES,
    vehicle: VehicleShape = VEHICLE,
    scene_dt: float | None = 0.01,
    circle_points: int = 48,
    scene_points: np.ndarray | None = None,
) -> Path:
    """Write the Rerun recording of one run to ``path`` and return the path.

    rollout: the logged arrays (sampled every log_dt; ``rollout.geodesic`` (T, S, 6) is
    optional); planned_path: the plan's positions (N, 2) or states (N, 6) (None: empty);
    rate: the contraction rate lambda (1/s; nan for controllers without one);
    alpha1: lower eigenvalue bound of M (alpha1 I <= M; = 1 / w_upper), None to skip the tube;
    metadata: JSON-able dict shown as the ``metadata`` document (task, controller, ...);
    events: (time s, label) pairs logged on the timeline as ``events`` (TextLog) and as
    points ``energy/events`` (e.g. :func:`decm_mj.simulation.certificate.certificate_events`);
    certificate: the certificate's trace at the logged samples (``t``, ``ratio``,
    ``applicable``: :func:`decm_mj.simulation.certificate.certificate_trace`), logged as
    ``certificate/ratio`` and ``certificate/hypotheses_failed``; None to skip;
    scene_dt: decimation of the per-sample scene data (tube circles, geodesic strips and
    samples): logged every max(1, round(scene_dt / dt)) samples, dt the median log interval
    (None: every sample); the scalar series are never decimated. circle_points: vertices of
    the circles drawn for obstacles and the tube. scene_points: extra positions (N, 2) the
    scene view's initial bounds must contain (e.g. the task's start and goal); the bounds
    always contain the planned and flown paths, the reference and the obstacles
    (:func:`decm_mj.recording.blueprint.scene_bounds`).

    The file is written to a temporary name beside ``path`` and moved into place when
    complete (with its footer), so a reader never sees a partial file. Data that rerun
    rejects (it would only warn and drop it) raises RecordingError; no file is left.
    """
    path = Path(path)
    n = len(rollout)
    if n == 0:
        raise RecordingError("cannot record an empty rollout (0 samples)")
    t = rollout.t
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise RecordingError("rollout.t must be finite and strictly increasing")
    if scene_dt is not None and not (math.isfinite(scene_dt) and scene_dt > 0):
        raise RecordingError(f"scene_dt must be a positive number or None, got {scene_dt!r}")
    stride = 1
    if scene_dt is not None and n > 1:
        stride = max(1, round(scene_dt / float(np.median(np.diff(t)))))
    if not (isinstance(circle_points, int) and circle_points >= 3):
        raise RecordingError(f"circle_points must be an integer >= 3, got {circle_points!r}")
    if alpha1 is not None and not (math.isfinite(alpha1) and alpha1 > 0):
        raise RecordingError(f"alpha1 must be a positive finite number or None, got {alpha1!r}")
    if not (math.isnan(rate) or (math.isfinite(rate) and rate >= 0)):
        raise RecordingError(f"rate must be a non-negative finite number or nan, got {rate!r}")
    planned = _as_path("planned_path", planned_path)
    geodesic = rollout.geodesic
    if geodesic is not None and (geodesic.ndim != 3 or geodesic.shape[0] != n
                                 or geodesic.shape[2] != 6):
        raise RecordingError(
            f"rollout.geodesic must have shape ({n}, S, 6), got {geodesic.shape}")

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    rec = rr.RecordingStream(application_id, recording_id=recording_id,
                             send_properties=False)
    try:
        # rerun reports bad data as a RerunWarning and drops it: make that an error
        with warnings.catch_warnings():
            warnings.simplefilter("error", RerunWarning)
            try:
                bounds = scene_bounds(
                    [planned, rollout.x[:, :2], rollout.x_ref[:, :2],
                     np.zeros((0, 2)) if scene_points is None else scene_points], obstacles)
                rec.save(tmp, default_blueprint=default_blueprint(bounds))
                _log_all(rec, rollout, planned, rate, alpha1, metadata, obstacles, vehicle,
                         stride, circle_points)
                _log_events(rec, rollout, events)
                _log_certificate(rec, certificate)
                rec.flush()
            except RerunWarning as exc:
                raise RecordingError(f"rerun rejected data for {path}: {exc}") from exc
        rec.disconnect()
        os.replace(tmp, path)
    finally:
        del rec
        if tmp.exists():
            tmp.unlink()
    return path


def _log_all(rec: rr.RecordingStream, ro: Rollout, planned: np.ndarray, rate: float,
             alpha1: float | None, metadata: Mapping | None, obstacles: Sequence[Obstacle],
             vehicle: VehicleShape, stride: int, circle_points: int) -> None:
    t = ro.t
    w = _Writer(rec, t)
    _log_static_scene(rec, planned, ro.x[:, :2], obstacles, vehicle, circle_points)
    if metadata is not None:
        text = json.dumps(dict(metadata), indent=2, sort_keys=True, default=str)
        rec.log("metadata", rr.TextDocument(text, media_type=rr.MediaType.TEXT), static=True)

    # vehicle pose: rotation by phi about the out-of-plane axis, quaternion (x, y, z, w)
    phi = ro.x[:, 2]
    quat = np.stack([np.zeros_like(phi), np.zeros_like(phi),
                     np.sin(0.5 * phi), np.cos(0.5 * phi)], axis=-1)
    trans = np.stack([ro.x[:, 0], ro.x[:, 1], np.zeros_like(phi)], axis=-1)
    rec.send_columns("world/quad", indexes=w.index,
                     columns=rr.Transform3D.columns(translation=trans, quaternion=quat))
    rec.send_columns("world/reference", indexes=w.index,
                     columns=rr.Points2D.columns(positions=ro.x_ref[:, :2]))

    # energy, its bound and the tube
    w.scalars("energy/E", ro.energy)
    _style(rec, "energy/E")
    w.scalars("energy/log10/E", log10_or_nan(ro.energy))
    _style(rec, "energy/log10/E")
    e0 = float(ro.energy[0])
    if math.isfinite(e0) and e0 >= 0 and math.isfinite(rate):
        bound = energy_bound(t, e0, rate)
        w.scalars("energy/bound", bound)
        _style(rec, "energy/bound")
        w.scalars("energy/log10/bound", log10_or_nan(bound))
        _style(rec, "energy/log10/bound")
        if alpha1 is not None:
            radius = tube_radius(t, e0, rate, alpha1)
            w.scalars("energy/tube_radius", radius)
            _style(rec, "energy/tube_radius")
            rec.log("world/tube", rr.LineStrips2D.from_fields(colors=[_GREEN], radii=0.01),
                    static=True)
            unit = _circle(np.zeros(2), 1.0, circle_points)  # (K, 2)
            circles = ro.x_ref[:, None, :2] + radius[:, None, None] * unit[None]
            w.strips("world/tube", circles, stride)

    # geodesic: (p_x, p_z) strip per sample and the full samples per state component
    if ro.geodesic is not None and ro.geodesic.shape[1] > 0:
        g = ro.geodesic
        w.strips("geodesic", g[:, :, :2], stride)
        rec.log("geodesic", rr.LineStrips2D.from_fields(colors=[_ORANGE], radii=0.012),
                static=True)
        idx = [rr.TimeColumn(TIMELINE, duration=t[::stride])]
        for k, name in enumerate(STATE_NAMES):
            rec.send_columns(f"geodesic/samples/{name}", indexes=idx,
                             columns=rr.Scalars.columns(scalars=g[::stride, :, k]))

    for i in (0, 1):
        j = str(i + 1)
        w.scalars(f"disturbance/true/{j}", ro.d_true[:, i])
        w.scalars(f"disturbance/learned/{j}", ro.d_learned[:, i])
        w.scalars(f"disturbance/estimated/{j}", ro.d_est[:, i])
        w.scalars(f"control/u/{j}", ro.u[:, i])
        w.scalars(f"control/u_cmd/{j}", ro.u_cmd[:, i])
        w.scalars(f"control/u_ref/{j}", ro.u_ref[:, i])
    w.scalars("disturbance/eeb", ro.eeb)
    _style(rec, "disturbance/eeb")
    for k, name in enumerate(STATE_NAMES):
        w.scalars(f"state/{name}", ro.x[:, k])
        w.scalars(f"state_ref/{name}", ro.x_ref[:, k])
    w.scalars("audit/clearance", ro.clearance)
    w.scalars("audit/saturated", ro.saturated.astype(float))
    w.scalars("audit/geodesic_converged", ro.geodesic_converged.astype(float))


def _log_events(rec: rr.RecordingStream, ro: Rollout, events: Sequence[tuple[float, str]]
                ) -> None:
    """The events as TextLog entries and as points on the energy plot."""
    if not events:
        return
    times = np.array([float(t) for t, _ in events])
    if not np.all(np.isfinite(times)):
        raise RecordingError(f"event times must be finite, got {times}")
    labels = [str(text) for _, text in events]
    levels = ["WARN" if ("crash" in s or "broken" in s or ":" in s) else "INFO"
              for s in labels]
    index = [rr.TimeColumn(TIMELINE, duration=times)]
    rec.send_columns("events", indexes=index,
                     columns=rr.TextLog.columns(text=labels, level=levels))
    nearest = np.clip(np.searchsorted(ro.t, times), 0, len(ro) - 1)
    energy = np.nan_to_num(ro.energy[nearest], nan=0.0)
    rec.log("energy/events", rr.SeriesPoints(names="events", colors=[(0, 0, 0)], marker_sizes=6.0),
            static=True)
    rec.send_columns("energy/events", indexes=index, columns=rr.Scalars.columns(scalars=energy))


def _log_certificate(rec: rr.RecordingStream, trace: Mapping | None) -> None:
    """The certificate's trace (certificate_trace): its conclusion ratio where checked and
    1 where a span hypothesis failed (0 elsewhere), on the logged samples."""
    if not trace or not len(trace["t"]):
        return
    t, ratio = np.asarray(trace["t"], float), np.asarray(trace["ratio"], float)
    ok = np.isfinite(ratio)
    if ok.any():
        rec.send_columns("certificate/ratio", indexes=[rr.TimeColumn(TIMELINE, duration=t[ok])],
                         columns=rr.Scalars.columns(scalars=ratio[ok]))
    failed = 1.0 - np.asarray(trace["applicable"], dtype=float)
    rec.send_columns("certificate/hypotheses_failed",
                     indexes=[rr.TimeColumn(TIMELINE, duration=t)],
                     columns=rr.Scalars.columns(scalars=failed))


def _entity_path(entity: str) -> str:
    return "/" + entity.strip("/")


def list_entities(path: str | os.PathLike) -> set[str]:
    """Entity paths (without the leading '/') that hold data in the recording at ``path``."""
    path = _existing(path)
    return {c.entity_path.lstrip("/") for c in RrdReader(path).stream()
            if not c.entity_path.startswith("/__")}


def read_scalar_series(path: str | os.PathLike,
                       entity: str) -> tuple[np.ndarray, np.ndarray]:
    """The scalar series of ``entity`` in the recording at ``path``.

    Returns t (N,) in seconds on the ``sim_time`` timeline (sorted) and values (N,) for a
    one-scalar series, (N, k) for k scalars per sample. RecordingError when the entity has no
    scalars on that timeline.
    """
    path = _existing(path)
    want = _entity_path(entity)
    times, values = [], []
    stream = RrdReader(path).stream().filter(content=want, components=_SCALARS)
    for chunk in stream:
        if chunk.entity_path != want or TIMELINE not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        ns = batch.column(TIMELINE).cast("int64").to_numpy()
        col = batch.column(_SCALARS)
        widths = np.diff(col.offsets.to_numpy())
        flat = col.flatten().to_numpy(zero_copy_only=False)
        if widths.size and np.any(widths != widths[0]):
            raise RecordingError(f"{entity}: rows have different numbers of scalars")
        k = int(widths[0]) if widths.size else 1
        times.append(ns)
        values.append(flat.reshape(len(ns), k))
    if not times:
        raise RecordingError(f"no scalar series {entity!r} on timeline {TIMELINE!r} in {path}")
    ns = np.concatenate(times)
    vals = np.concatenate(values)
    order = np.argsort(ns, kind="stable")
    vals = vals[order]
    return ns[order] * 1e-9, vals[:, 0] if vals.shape[1] == 1 else vals


def read_component(path: str | os.PathLike, entity: str,
                   component: str) -> tuple[np.ndarray, list]:
    """Rows of one component (e.g. ``"LineStrips2D:strips"``, ``"Transform3D:translation"``)
    of ``entity`` on the ``sim_time`` timeline: t (N,) s (sorted) and the N row values as
    numpy arrays (one row = the component batch logged at that time; rows of ragged batches,
    e.g. strips of different lengths, are not supported). For tests and users;
    RecordingError when there is no such data."""
    path = _existing(path)
    want = _entity_path(entity)
    times, rows = [], []
    for chunk in RrdReader(path).stream().filter(content=want, components=component):
        if chunk.entity_path != want or TIMELINE not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        times.append(batch.column(TIMELINE).cast("int64").to_numpy())
        rows.extend(None if r is None else np.asarray(r)
                    for r in batch.column(component).to_pylist())
    if not times:
        raise RecordingError(f"no {component!r} rows for {entity!r} on {TIMELINE!r} in {path}")
    ns = np.concatenate(times)
    order = np.argsort(ns, kind="stable")
    return ns[order] * 1e-9, [rows[i] for i in order]


def read_static(path: str | os.PathLike, entity: str, component: str) -> list:
    """The static value of one component of ``entity`` (the last static row): a list with one
    entry per instance (e.g. one strip (K, 2) per obstacle, as numpy arrays; strings as str).
    RecordingError when there is none."""
    path = _existing(path)
    want = _entity_path(entity)
    last = None
    for chunk in RrdReader(path).stream().filter(content=want, components=component,
                                                is_static=True):
        if chunk.entity_path == want and chunk.num_rows:
            last = chunk.to_record_batch().column(component).to_pylist()[-1]
    if last is None:
        raise RecordingError(f"no static {component!r} for {entity!r} in {path}")
    return [v if isinstance(v, str) else np.asarray(v) for v in last]


def _existing(path: str | os.PathLike) -> Path:
    path = Path(path)
    if not path.is_file():
        raise RecordingError(f"recording file not found: {path}")
    return path


__all__ = [
    "APPLICATION_ID", "REQUIRED_ENTITIES", "TIMELINE", "RecordingError", "default_blueprint",
    "energy_bound", "list_entities", "log10_or_nan", "read_component", "read_scalar_series",
    "read_static", "tube_radius",
    "write_recording",
]
