"""Find, generate, load, adjust and compile the planar-quadrotor MJCF scenes.

The scenes live in the repository's top-level ``models/`` (:data:`MODELS_DIR`; an installed
wheel carries a copy inside the package, see :func:`find_models_dir`): ``quad2d.xml`` is the
vehicle (hand-written), ``scene.xml`` the vehicle and the obstacles (:data:`MODEL_PATH`, what
the simulation compiles), ``<task>.xml`` one scene per task of ``params.ALL_TASKS`` with the
obstacles, markers at the planned start and the target and a keyframe ``start`` at the actual
start. The scenes are generated from ``decm_mj/params.py`` by :func:`write_scenes`
(``python -m decm_mj.simulation.mjcf write-scenes``; ``check-scenes`` exits 1 when a file is
stale) and include ``quad2d.xml``.

The one place that turns the XML into a ``mujoco.MjModel``:

* :func:`load_spec` parses the file (clear :class:`MjcfError` for a missing or malformed file),
* :func:`apply_mismatch` scales mass, inertia and arm length in the spec (plant-parameter
  mismatch studies), before compiling,
* :func:`compile_model` sets the physics step ``sim_dt``, optionally gives the rotors a
  first-order thrust lag (``motor_tau``, see :func:`apply_motor_lag`), disables contacts, compiles
  and validates the result against the project's MJCF conventions (docs/run-contract.md),
* :func:`model_ids` / :class:`QuadModelIds` give the indices (joints, actuators, body, geoms)
  that the simulation, the callback and the collision audit use,
* :func:`plant_params` reads m, J, l, g back from a compiled model.

MuJoCo 4.0.1 fails compilation with "Python exception raised" while a Python control callback
is installed; :func:`compile_model` therefore removes it for the compilation and restores it.
Other compilations (``MjModel.from_xml_string``, ``MjSpec.compile``) must happen before a
callback is installed.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from decm_mj.fileio import PACKAGE_DIR
from decm_mj.params import (
    ALL_TASKS,
    DEFAULT_MOTOR_TAU,
    DEFAULT_TIME_STEPS,
    OBSTACLES,
    VEHICLE,
    Obstacle,
    QuadrotorParams,
    TaskSpec,
    get_task,
    input_set,
)

if TYPE_CHECKING:  # mujoco is imported in the functions that use it: the scenes' paths,
    import mujoco  # PlantMismatch and check_motor_tau load without it (``decm-mj --help``)

#: The folder of the scenes in an installed wheel (copied there by the build step of
#: setup.py) and in the repository (the single source).
PACKAGED_MODELS_DIR = PACKAGE_DIR / "models"
SOURCE_MODELS_DIR = PACKAGE_DIR.parent / "models"


def find_models_dir() -> Path:
    """The scenes' folder: the wheel's copy inside the package if it exists, else the
    repository's ``models/`` beside the package (a checkout or an editable install: a
    ``pyproject.toml`` sits next to it); the packaged path when neither exists, so that
    loading names the missing file."""
    if (PACKAGED_MODELS_DIR / "quad2d.xml").is_file():
        return PACKAGED_MODELS_DIR
    if (SOURCE_MODELS_DIR / "quad2d.xml").is_file() \
            and (SOURCE_MODELS_DIR.parent / "pyproject.toml").is_file():
        return SOURCE_MODELS_DIR
    return PACKAGED_MODELS_DIR


#: Where the scenes are read from (see :func:`find_models_dir`).
MODELS_DIR = find_models_dir()
#: The vehicle alone.
VEHICLE_PATH = MODELS_DIR / "quad2d.xml"
#: The simulation's model: the vehicle and the obstacles.
MODEL_PATH = MODELS_DIR / "scene.xml"

JOINT_NAMES = ("px", "pz", "phi")
ACTUATOR_NAMES = ("u1", "u2")
BODY_NAME = "quad"
FRAME_GEOM_NAME = "quad_frame"
ROTOR_SITE_NAMES = ("rotor1", "rotor2")
OBSTACLE_GEOM_NAMES = tuple(o.name for o in OBSTACLES)

_GEOMETRY_TOL = 1e-9

#: The motors' ``actearly`` choice under a thrust lag: the force of a step uses the
#: activation *after* that step's filter update, act_{n+1} = act_n + (ctrl - act_n)
#: (1 - exp(-sim_dt / tau)), so a step command reaches the plant in the same step (no extra
#: sim_dt of delay) and tau -> 0 gives back the ideal thrust.
MOTOR_ACTEARLY = True


def check_motor_tau(value) -> float:
    """The motor time constant (s) as a float; ValueError unless finite and >= 0."""
    if not (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value) and value >= 0):
        raise ValueError(f"motor time constant must be a finite number of seconds >= 0 "
                         f"(0 = ideal thrust), got {value!r}")
    return float(value)


class MjcfError(ValueError):
    """A model file that is missing, malformed, or inconsistent with the conventions."""


@dataclass(frozen=True)
class PlantMismatch:
    """Scale factors of the *plant* relative to the nominal model (1 = no mismatch).

    mass scales the body mass, inertia the whole body inertia tensor, arm the rotor sites'
    distance from the centre and the collision box's half-length (the box spans the arms).
    """

    mass: float = 1.0
    inertia: float = 1.0
    arm: float = 1.0

    def __post_init__(self) -> None:
        for name in ("mass", "inertia", "arm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"mismatch factor {name} must be positive and finite, "
                                 f"got {value!r}")

    @property
    def is_nominal(self) -> bool:
        return self.mass == 1.0 and self.inertia == 1.0 and self.arm == 1.0

    def params(self, nominal: QuadrotorParams | None = None) -> QuadrotorParams:
        """The plant's parameters: the nominal ones scaled by these factors."""
        return (nominal or QuadrotorParams()).scaled(self.mass, self.inertia, self.arm)


@dataclass(frozen=True)
class QuadModelIds:
    """Indices into a compiled quadrotor model.

    qpos_adr / dof_adr: addresses of px, pz, phi in qpos / qvel (3,) each;
    actuators: ids of u1, u2; body: id of ``quad``; frame_geom: id of ``quad_frame``;
    obstacle_geoms: ids of the obstacles: the world body's cylinder geoms, in model order
    (obstacle1..3 in the reference scene; a task file's named circles in its scene).
    """

    qpos_adr: tuple[int, int, int]
    dof_adr: tuple[int, int, int]
    actuators: tuple[int, int]
    body: int
    frame_geom: int
    obstacle_geoms: tuple[int, ...]


def _compile_without_python_callback(spec: mujoco.MjSpec) -> mujoco.MjModel:
    """Compile with MuJoCo's control callback removed for the duration (restored after):
    MuJoCo 4.0.1 fails compilation ("Python exception raised") while a Python one is set."""
    import mujoco

    previous = mujoco.get_mjcb_control()
    if previous is None:
        return spec.compile()
    mujoco.set_mjcb_control(None)
    try:
        return spec.compile()
    finally:
        mujoco.set_mjcb_control(previous)


def load_spec(path: str | os.PathLike = MODEL_PATH) -> mujoco.MjSpec:
    """Parse the MJCF at ``path`` into an editable spec; MjcfError if missing or malformed."""
    import mujoco

    path = Path(path)
    if not path.is_file():
        raise MjcfError(f"MJCF file not found: {str(path)!r}")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:  # mujoco reports parse errors as ValueError
        raise MjcfError(f"malformed MJCF file {str(path)!r}: {exc}") from exc


def _spec_element(spec: mujoco.MjSpec, kind: str, name: str, path: str):
    element = getattr(spec, kind)(name)
    if element is None:
        raise MjcfError(f"MJCF {path!r} has no {kind} named {name!r}")
    return element


def apply_mismatch(spec: mujoco.MjSpec, mismatch: PlantMismatch, path: str = "<spec>") -> None:
    """Scale mass, inertia and arm length of the ``quad`` body in ``spec`` in place."""
    if mismatch.is_nominal:
        return
    body = _spec_element(spec, "body", BODY_NAME, path)
    body.mass = body.mass * mismatch.mass
    body.inertia = np.asarray(body.inertia) * mismatch.inertia
    for name in ROTOR_SITE_NAMES:
        site = _spec_element(spec, "site", name, path)
        site.pos = np.asarray(site.pos) * mismatch.arm
    frame = _spec_element(spec, "geom", FRAME_GEOM_NAME, path)
    size = np.array(frame.size, dtype=float)
    size[0] *= mismatch.arm
    frame.size = size


def apply_motor_lag(spec: mujoco.MjSpec, tau: float, path: str = "<spec>") -> None:
    """Give motors u1, u2 a first-order thrust lag with time constant ``tau`` (s) in place:
    ``dyntype="filterexact"`` (the exact discretization, stable for any tau; the Euler
    ``filter`` is unstable for tau < sim_dt / 2), ``dynprm[0] = tau``, ``actearly`` =
    :data:`MOTOR_ACTEARLY`. Thrust f obeys tau f' = ctrl - f per rotor; the activation is the
    thrust in N. tau = 0 leaves the ideal motors untouched."""
    import mujoco

    tau = check_motor_tau(tau)
    if tau == 0:
        return
    for name in ACTUATOR_NAMES:
        act = _spec_element(spec, "actuator", name, path)
        act.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
        dynprm = np.zeros(len(act.dynprm))
        dynprm[0] = tau
        act.dynprm = dynprm
        act.actearly = MOTOR_ACTEARLY


def motor_time_constant(model: mujoco.MjModel) -> float:
    """The motors' thrust time constant (s) of a compiled model; 0 for ideal thrust."""
    import mujoco

    ids = model_ids(model)
    a = ids.actuators[0]
    if int(model.actuator_dyntype[a]) == int(mujoco.mjtDyn.mjDYN_NONE):
        return 0.0
    return float(model.actuator_dynprm[a, 0])


def set_motor_thrust(model: mujoco.MjModel, data: mujoco.MjData, u1: float,
                     u2: float) -> None:
    """Set the motors' thrust state (the filter activations, N) of a lagged model; nothing
    for ideal motors (they have no state). Used at reset: after ``mj_resetData`` the
    activations are 0, a free fall start; the run starts them at the initial thrust."""
    ids = model_ids(model)
    for a, value in zip(ids.actuators, (u1, u2), strict=True):
        adr = int(model.actuator_actadr[a])
        if adr >= 0:
            data.act[adr] = float(value)


def compile_model(path: str | os.PathLike = MODEL_PATH,
                  sim_dt: float = DEFAULT_TIME_STEPS.sim_dt,
                  mismatch: PlantMismatch | None = None, contacts: bool = True,
                  validate: bool = True, motor_tau: float = DEFAULT_MOTOR_TAU,
                  obstacles: Sequence[Obstacle] = OBSTACLES) -> mujoco.MjModel:
    """Compile the quadrotor model with physics step ``sim_dt`` (s).

    motor_tau: the rotors' first-order thrust lag time constant (s, :func:`apply_motor_lag`;
    default 0 = ideal thrust, the paper's model).

    mismatch scales the plant (see :class:`PlantMismatch`); ``contacts=False`` disables
    contact forces (collision detection for the audit is unaffected: it uses
    ``mj_geomDistance`` and ``mj_collision`` on its own data). With ``validate`` the compiled
    model is checked against the conventions (:func:`validate_model`, with ``obstacles``:
    the scene's, default ``params.OBSTACLES``).
    Raises MjcfError for a missing/malformed/inconsistent file, ValueError for a bad sim_dt.
    """
    import mujoco

    if not (isinstance(sim_dt, (int, float)) and math.isfinite(sim_dt) and sim_dt > 0):
        raise ValueError(f"sim_dt must be a positive finite number of seconds, got {sim_dt!r}")
    spec = load_spec(path)
    apply_mismatch(spec, mismatch or PlantMismatch(), str(path))
    apply_motor_lag(spec, motor_tau, str(path))
    spec.option.timestep = float(sim_dt)
    if not contacts:
        spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    try:
        model = _compile_without_python_callback(spec)
    except ValueError as exc:
        raise MjcfError(f"MJCF file {str(path)!r} does not compile: {exc}") from exc
    if validate:
        validate_model(model, str(path), (mismatch or PlantMismatch()).arm, obstacles)
    return model


def _named_id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str, kind: str,
              path: str) -> int:
    import mujoco

    i = mujoco.mj_name2id(model, obj, name)
    if i < 0:
        raise MjcfError(f"MJCF {path!r} has no {kind} named {name!r}")
    return int(i)


def model_ids(model: mujoco.MjModel, path: str = "<model>") -> QuadModelIds:
    """The indices of the named elements; MjcfError naming any missing element."""
    import mujoco

    joints = [_named_id(model, mujoco.mjtObj.mjOBJ_JOINT, n, "joint", path) for n in JOINT_NAMES]
    acts = [_named_id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, n, "actuator", path)
            for n in ACTUATOR_NAMES]
    body = _named_id(model, mujoco.mjtObj.mjOBJ_BODY, BODY_NAME, "body", path)
    frame = _named_id(model, mujoco.mjtObj.mjOBJ_GEOM, FRAME_GEOM_NAME, "geom", path)
    obstacles = [g for g in range(model.ngeom) if int(model.geom_bodyid[g]) == 0
                 and int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_CYLINDER)]
    return QuadModelIds(
        qpos_adr=tuple(int(model.jnt_qposadr[j]) for j in joints),
        dof_adr=tuple(int(model.jnt_dofadr[j]) for j in joints),
        actuators=tuple(acts), body=body, frame_geom=frame, obstacle_geoms=tuple(obstacles))


def _check(condition: bool, path: str, message: str) -> None:
    if not condition:
        raise MjcfError(f"MJCF {path!r} violates the conventions: {message}")


def validate_model(model: mujoco.MjModel, path: str = "<model>", arm_scale: float = 1.0,
                   obstacles: Sequence[Obstacle] = OBSTACLES) -> None:
    """Check a compiled model against the MJCF conventions; MjcfError naming the first problem.

    Checks: joint types and axes, qpos layout [px, pz, phi] with nothing else, joint
    armature/damping/stiffness zero, motors on the rotor sites along body z with gear 1 and
    the rotors symmetric about the centre (u1 at body +x), the body's centre of mass at the
    joint origin, gravity, the integrator (not RK4), obstacles as y-axis cylinders at
    ``obstacles`` (default ``params.OBSTACLES``; a task file's scene: its own) and the frame
    box with ``params.VEHICLE``'s half-sizes (half-length
    times ``arm_scale``).
    """
    import mujoco

    ids = model_ids(model, path)
    _check(model.nq == 3 and model.nv == 3, path, f"expected nq = nv = 3, got {model.nq}, "
           f"{model.nv}")
    _check(ids.qpos_adr == (0, 1, 2), path, f"qpos order must be px, pz, phi, got addresses "
           f"{ids.qpos_adr}")
    expected = {"px": (mujoco.mjtJoint.mjJNT_SLIDE, (1, 0, 0)),
                "pz": (mujoco.mjtJoint.mjJNT_SLIDE, (0, 0, 1)),
                "phi": (mujoco.mjtJoint.mjJNT_HINGE, (0, -1, 0))}
    for name, (jtype, axis) in expected.items():
        j = model.joint(name)
        _check(int(j.type[0]) == int(jtype), path, f"joint {name!r} has type {int(j.type[0])}, "
               f"expected {jtype.name}")
        _check(np.allclose(j.axis, axis, atol=_GEOMETRY_TOL), path,
               f"joint {name!r} axis {np.round(j.axis, 6).tolist()}, expected {list(axis)}")
        _check(np.allclose(j.pos, 0.0, atol=_GEOMETRY_TOL), path,
               f"joint {name!r} is not at the body origin")
    for dof in ids.dof_adr:
        _check(model.dof_armature[dof] == 0 and model.dof_damping[dof] == 0, path,
               "joints must have zero armature and damping")
    _check(np.all(model.jnt_stiffness == 0), path, "joints must have zero stiffness")
    _check(int(model.opt.integrator) != int(mujoco.mjtIntegrator.mjINT_RK4), path,
           "integrator RK4 calls the control callback four times per step; use Euler or "
           "implicitfast")
    _check(np.allclose(model.opt.gravity, (0, 0, -9.81)), path,
           f"gravity {model.opt.gravity.tolist()}, expected [0, 0, -9.81]")
    _check(np.allclose(model.body_ipos[ids.body], 0.0, atol=_GEOMETRY_TOL), path,
           "the centre of mass of 'quad' must be at the joint origin")
    _check(np.allclose(model.body_iquat[ids.body], (1, 0, 0, 0), atol=_GEOMETRY_TOL), path,
           "the inertia of 'quad' must be given in the body axes (J about y)")
    for k, a in enumerate(ids.actuators):
        name = ACTUATOR_NAMES[k]
        _check(int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_SITE), path,
               f"actuator {name!r} must use a site transmission")
        site = int(model.actuator_trnid[a, 0])
        _check(model.site(site).name == ROTOR_SITE_NAMES[k], path,
               f"actuator {name!r} acts on site {model.site(site).name!r}, expected "
               f"{ROTOR_SITE_NAMES[k]!r}")
        _check(np.allclose(model.actuator_gear[a], (0, 0, 1, 0, 0, 0)), path,
               f"actuator {name!r} gear {model.actuator_gear[a].tolist()}, expected a unit "
               "force along the site's z axis")
        _check(np.allclose(model.site_quat[site], (1, 0, 0, 0)), path,
               f"site {ROTOR_SITE_NAMES[k]!r} must not be rotated")
        _check(int(model.actuator_gaintype[a]) == int(mujoco.mjtGain.mjGAIN_FIXED)
               and model.actuator_gainprm[a, 0] == 1.0
               and int(model.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_NONE), path,
               f"actuator {name!r} must have unit fixed gain and no bias (force = thrust)")
        dyn = int(model.actuator_dyntype[a])
        _check(dyn == int(mujoco.mjtDyn.mjDYN_NONE)
               or (dyn == int(mujoco.mjtDyn.mjDYN_FILTEREXACT)
                   and model.actuator_dynprm[a, 0] > 0), path,
               f"actuator {name!r} must have dyntype none (ideal thrust) or filterexact "
               "with a positive time constant")
    s1 = model.site_pos[int(model.actuator_trnid[ids.actuators[0], 0])]
    s2 = model.site_pos[int(model.actuator_trnid[ids.actuators[1], 0])]
    _check(s1[0] > 0 and np.allclose(s1, -s2, atol=_GEOMETRY_TOL)
           and np.allclose(s1[1:], 0.0, atol=_GEOMETRY_TOL), path,
           f"rotor sites must sit at (+l, 0, 0) for u1 and (-l, 0, 0) for u2, got "
           f"{s1.tolist()} and {s2.tolist()}")
    frame_size = model.geom_size[ids.frame_geom]
    want = (VEHICLE.half_length * arm_scale, VEHICLE.half_depth, VEHICLE.half_height)
    _check(int(model.geom_type[ids.frame_geom]) == int(mujoco.mjtGeom.mjGEOM_BOX)
           and np.allclose(frame_size, want, atol=_GEOMETRY_TOL), path,
           f"geom {FRAME_GEOM_NAME!r} must be a box with half-sizes {want}, got "
           f"{frame_size.tolist()}")
    names = [model.geom(g).name for g in ids.obstacle_geoms]
    _check(names == [o.name for o in obstacles], path,
           f"obstacle geoms {names}, expected {[o.name for o in obstacles]}")
    for gid, obstacle in zip(ids.obstacle_geoms, obstacles, strict=True):
        g = model.geom(gid)
        zaxis = np.empty(9)
        mujoco.mju_quat2Mat(zaxis, model.geom_quat[gid])
        _check(int(g.type[0]) == int(mujoco.mjtGeom.mjGEOM_CYLINDER), path,
               f"geom {obstacle.name!r} must be a cylinder")
        _check(np.allclose(np.abs(zaxis.reshape(3, 3)[:, 2]), (0, 1, 0), atol=1e-9), path,
               f"geom {obstacle.name!r} must have its axis along y")
        _check(int(model.geom_bodyid[gid]) == 0, path,
               f"geom {obstacle.name!r} must be static (in the world body)")
        _check(np.allclose(model.geom_pos[gid], (obstacle.center_x, 0.0, obstacle.center_z),
                           atol=_GEOMETRY_TOL)
               and abs(model.geom_size[gid, 0] - obstacle.radius) < _GEOMETRY_TOL, path,
               f"geom {obstacle.name!r} at {model.geom_pos[gid].tolist()} radius "
               f"{model.geom_size[gid, 0]}, expected {obstacle}")
        _check(model.geom_size[gid, 1] > 2 * VEHICLE.half_depth, path,
               f"geom {obstacle.name!r} is too short along y for planar distances")


# ------------------------------------------------------------------ scene generation
#: Half-length of the obstacle cylinders along y, m (> the frame's half-depth, so that the
#: box-to-cylinder distance equals the planar one).
OBSTACLE_HALF_LENGTH = 1.0
_GENERATED = ("<!-- Generated from decm_mj/params.py by `python -m decm_mj.simulation.mjcf "
              "write-scenes`: do not edit.\n     {what} -->")


def _num(v: float) -> str:
    return f"{float(v):.12g}"


def _obstacle_lines(obstacles: Sequence[Obstacle] = OBSTACLES) -> list[str]:
    return [f'    <geom name="{o.name}" type="cylinder" pos="{_num(o.center_x)} 0 '
            f'{_num(o.center_z)}" zaxis="0 1 0"\n          size="{_num(o.radius)} '
            f'{_num(OBSTACLE_HALF_LENGTH)}" rgba="0.8 0.3 0.2 1"/>' for o in obstacles]


def scene_xml(task: TaskSpec | str | None = None) -> str:
    """The text of ``scene.xml`` (None) or of a task's scene: ``quad2d.xml`` included, the
    obstacles of ``params.OBSTACLES`` and, for a task, visual sites ``planned_start`` and
    ``target`` (no collision) and a keyframe ``start`` (qpos at the actual start, level)."""
    spec = get_task(task) if isinstance(task, str) else task
    if spec is None:
        head, name, extra, key = "The simulation's model: the vehicle and the obstacles.", \
            "scene", [], []
    else:
        (sx, sz), (tx, tz), (ax, az) = spec.planned_start, spec.target, spec.actual_start
        head = (f"Task {spec.name}: planned start ({_num(sx)}, {_num(sz)}), target "
                f"({_num(tx)}, {_num(tz)}), actual start ({_num(ax)}, {_num(az)}) m; "
                "load the keyframe start to put the vehicle there.")
        name = spec.name
        extra = [f'    <site name="planned_start" pos="{_num(sx)} 0 {_num(sz)}" size="0.08" '
                 'rgba="0.9 0.8 0.1 0.6"/>',
                 f'    <site name="target" pos="{_num(tx)} 0 {_num(tz)}" size="0.08" '
                 'rgba="0.1 0.8 0.2 0.6"/>']
        key = ["  <keyframe>", f'    <key name="start" qpos="{_num(ax)} {_num(az)} 0"/>',
               "  </keyframe>"]
    lines = [_GENERATED.format(what=head), f'<mujoco model="{name}">',
             '  <include file="quad2d.xml"/>', "", "  <worldbody>",
             *_obstacle_lines(OBSTACLES if spec is None else spec.obstacles),
             *extra, "  </worldbody>", *(["", *key] if key else []), "</mujoco>"]
    return "\n".join(lines) + "\n"


def scene_files() -> dict[str, str]:
    """File name -> text of every generated scene (``scene.xml`` and one per task)."""
    out = {"scene.xml": scene_xml(None)}
    out.update({f"{name}.xml": scene_xml(spec) for name, spec in ALL_TASKS.items()})
    return out


def scene_for(task: TaskSpec) -> Path:
    """The MJCF file a task flies in: ``models/scene.xml`` for a task of the reference scene
    (its obstacles), else the task's generated scene (its own obstacles, start and target
    markers), written once per content into a folder of the temporary directory with the
    vehicle's ``quad2d.xml`` next to it (content-addressed: a changed task is another file)."""
    import hashlib
    import tempfile

    if task.obstacles == OBSTACLES:
        return MODEL_PATH
    text = scene_xml(task)
    vehicle = VEHICLE_PATH.read_bytes()
    digest = hashlib.sha256(text.encode() + b"\0" + vehicle).hexdigest()[:16]
    folder = Path(tempfile.gettempdir()) / "decm-mj-scenes" / digest
    target = folder / "scene.xml"
    if not target.is_file():
        folder.mkdir(parents=True, exist_ok=True)
        for name, blob in (("quad2d.xml", vehicle), ("scene.xml", text.encode())):
            tmp = folder / f".{name}.{os.getpid()}.tmp"
            tmp.write_bytes(blob)
            os.replace(tmp, folder / name)
    return target


def task_scene_path(task: TaskSpec | str) -> Path:
    """The scene file of a task (``models/<task>.xml``); ValueError for an unknown task."""
    spec = get_task(task) if isinstance(task, str) else task
    return MODELS_DIR / f"{spec.name}.xml"


def stale_scenes(directory: str | os.PathLike = SOURCE_MODELS_DIR) -> list[str]:
    """The generated scene files in ``directory`` that are missing or differ from what
    :func:`scene_files` generates now."""
    d = Path(directory)
    return [n for n, text in scene_files().items()
            if not (d / n).is_file() or (d / n).read_text() != text]


def write_scenes(directory: str | os.PathLike = SOURCE_MODELS_DIR) -> list[Path]:
    """Write every generated scene into ``directory`` (the repository's ``models/``);
    returns the paths written (only the stale ones)."""
    d = Path(directory)
    if not (d / "quad2d.xml").is_file():
        raise MjcfError(f"no quad2d.xml in {str(d)!r}: the scenes include it")
    written = []
    for n in stale_scenes(d):
        (d / n).write_text(scene_files()[n])
        written.append(d / n)
    return written


def plant_params(model: mujoco.MjModel) -> QuadrotorParams:
    """m, J (about the hinge), l (rotor-site distance) and g of a compiled model."""
    ids = model_ids(model)
    site = int(model.actuator_trnid[ids.actuators[0], 0])
    return QuadrotorParams(
        mass=float(model.body_mass[ids.body]),
        inertia=float(model.body_inertia[ids.body, 1]),
        arm=float(model.site_pos[site, 0]),
        gravity=float(-model.opt.gravity[2]))


def ctrl_guard(model: mujoco.MjModel) -> np.ndarray:
    """The motors' ctrlrange (2, 2) [[lo1, hi1], [lo2, hi2]], N (a last guard; U is the
    controller's business)."""
    ids = model_ids(model)
    return np.array([model.actuator_ctrlrange[a] for a in ids.actuators])


def nominal_ctrl_upper(params: QuadrotorParams | None = None) -> float:
    """Upper bound of U per rotor (1.5 m g), N."""
    return float(input_set(params).hi[0])


__all__ = [
    "ACTUATOR_NAMES", "BODY_NAME", "FRAME_GEOM_NAME", "JOINT_NAMES", "MODELS_DIR", "MODEL_PATH",
    "MOTOR_ACTEARLY", "OBSTACLE_GEOM_NAMES", "OBSTACLE_HALF_LENGTH", "PACKAGED_MODELS_DIR",
    "SOURCE_MODELS_DIR", "VEHICLE_PATH", "MjcfError", "PlantMismatch", "QuadModelIds",
    "apply_mismatch", "apply_motor_lag", "check_motor_tau", "compile_model", "ctrl_guard",
    "find_models_dir", "load_spec", "model_ids", "motor_time_constant", "nominal_ctrl_upper",
    "plant_params", "scene_files", "scene_for", "scene_xml", "set_motor_thrust", "stale_scenes",
    "task_scene_path", "validate_model", "write_scenes",
]


def main(argv: list[str] | None = None) -> int:
    """``write-scenes`` (regenerate the stale scenes in models/) or ``check-scenes``
    (exit 1 naming the stale ones)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m decm_mj.simulation.mjcf",
                                     description="the MuJoCo scenes in models/")
    parser.add_argument("action", choices=("write-scenes", "check-scenes"))
    parser.add_argument("--dir", default=str(SOURCE_MODELS_DIR),
                        help="the models folder (default: the repository's models/)")
    args = parser.parse_args(argv)
    if args.action == "check-scenes":
        stale = stale_scenes(args.dir)
        for n in stale:
            print(f"stale: {Path(args.dir) / n}")
        return 1 if stale else 0
    for path in write_scenes(args.dir):
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
