"""The MJCF model against the analytic plant, the state conversion, and load errors."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from decm_mj.dynamics.disturbance import PaperDisturbance
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import STATE_SET, VEHICLE, QuadrotorParams, get_task, input_set
from decm_mj.simulation import mjcf
from decm_mj.simulation import state as ms
from decm_mj.simulation.callback import PropellerCallback, installed_control_callback

N_STATES = 2000


def self_contained_scene() -> str:
    """scene.xml with the quad2d.xml it includes inlined: one file the tests mutate as text."""
    scene = mjcf.MODEL_PATH.read_text()
    world = scene.split("<worldbody>")[1].split("</worldbody>")[0].strip("\n")
    return mjcf.VEHICLE_PATH.read_text().replace("  </worldbody>", world + "\n  </worldbody>")


XML = self_contained_scene()


def random_states_and_inputs(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    box = input_set()
    return rng.uniform(STATE_SET.lo, STATE_SET.hi, (n, 6)), rng.uniform(box.lo, box.hi, (n, 2))


def mujoco_derivatives(model: mujoco.MjModel, x: np.ndarray, u: np.ndarray,
                       disturbance) -> np.ndarray:
    """Paper-state derivative from MuJoCo's qacc (mj_forward) for each (x, u)."""
    data = mujoco.MjData(model)
    callback = PropellerCallback(model, data, disturbance)
    out = np.empty_like(x)
    with installed_control_callback(callback):
        for k in range(len(x)):
            ms.write_state(data, x[k])
            callback.set_input(*u[k])
            mujoco.mj_forward(model, data)
            out[k] = ms.paper_state_derivative(data.qpos, data.qvel, data.qacc)
    return out


def write_variant(tmp_path: Path, old: str, new: str, name: str = "variant.xml") -> Path:
    assert old in XML, old
    path = tmp_path / name
    path.write_text(XML.replace(old, new))
    return path


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mjcf.compile_model(contacts=False)


@pytest.mark.parametrize("disturbance", [None, PaperDisturbance(-1.0), PaperDisturbance(1.0)],
                         ids=["no-disturbance", "paper-sign-minus", "paper-sign-plus"])
def test_mujoco_accelerations_equal_the_analytic_model(model, disturbance):
    x, u = random_states_and_inputs(N_STATES, 0)
    got = mujoco_derivatives(model, x, u, disturbance)
    d = np.zeros_like(u) if disturbance is None else disturbance.batch(x)
    expected = PlanarQuadrotor().xdot(x, u, d)
    assert np.abs(got - expected).max() <= 1e-9


@pytest.mark.parametrize("replacements", [
    [('name="phi" type="hinge" axis="0 -1 0"', 'name="phi" type="hinge" axis="0 1 0"')],
    [('<general name="u1" site="rotor1"', '<general name="u1" site="rotorB"'),
     ('<general name="u2" site="rotor2"', '<general name="u2" site="rotor1"'),
     ('site="rotorB"', 'site="rotor2"')],
], ids=["phi-sign-flipped", "motors-swapped"])
def test_a_mutated_model_fails_the_comparison_and_the_validation(tmp_path, replacements):
    text = XML
    for old, new in replacements:
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / "mutated.xml"
    path.write_text(text)
    mutated = mjcf.compile_model(path, contacts=False, validate=False)
    x, u = random_states_and_inputs(200, 1)
    got = mujoco_derivatives(mutated, x, u, PaperDisturbance(-1.0))
    expected = PlanarQuadrotor().xdot(x, u, PaperDisturbance(-1.0).batch(x))
    assert np.abs(got - expected).max() > 1e-3
    with pytest.raises(mjcf.MjcfError):
        mjcf.compile_model(path)


def test_mass_matrix_is_diag_m_m_J_at_any_pose(model):
    data = mujoco.MjData(model)
    M = np.zeros((3, 3))
    for phi in (-1.0, 0.0, 0.7, 2.5):
        data.qpos[:] = [1.0, 2.0, phi]
        mujoco.mj_forward(model, data)
        mujoco.mj_fullM(model, data, M)
        np.testing.assert_allclose(M, np.diag([0.486, 0.486, 0.00383]), rtol=0, atol=1e-15)


def test_model_has_the_conventions_and_reads_back_the_parameters(model):
    ids = mjcf.model_ids(model)
    assert ids.qpos_adr == (0, 1, 2)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert mjcf.plant_params(model) == QuadrotorParams()
    np.testing.assert_allclose(model.geom_size[ids.frame_geom],
                               [VEHICLE.half_length, VEHICLE.half_depth, VEHICLE.half_height])
    np.testing.assert_allclose(mjcf.ctrl_guard(model)[:, 1], 1.5 * 0.486 * 9.81, rtol=1e-6)
    for i in range(model.nbody):  # every element is named
        assert model.body(i).name or i == 0
    for i in range(model.ngeom):
        assert model.geom(i).name


def test_positive_phi_turns_body_x_toward_world_z(model):
    data = mujoco.MjData(model)
    data.qpos[2] = 0.3
    mujoco.mj_kinematics(model, data)
    body_x = data.xmat[mjcf.model_ids(model).body].reshape(3, 3)[:, 0]
    np.testing.assert_allclose(body_x, [np.cos(0.3), 0.0, np.sin(0.3)], atol=1e-15)


def test_sim_dt_is_set_at_load():
    assert mjcf.compile_model(sim_dt=1e-3).opt.timestep == 1e-3


def test_mismatch_scales_the_compiled_plant_and_its_dynamics():
    mismatch = mjcf.PlantMismatch(mass=1.2, inertia=0.8, arm=1.1)
    model = mjcf.compile_model(mismatch=mismatch, contacts=False)
    params = mjcf.plant_params(model)
    assert params.mass == pytest.approx(0.486 * 1.2)
    assert params.inertia == pytest.approx(0.00383 * 0.8)
    assert params.arm == pytest.approx(0.25 * 1.1)
    x, u = random_states_and_inputs(200, 2)
    got = mujoco_derivatives(model, x, u, PaperDisturbance(-1.0))
    expected = PlanarQuadrotor(mismatch.params()).xdot(x, u, PaperDisturbance(-1.0).batch(x))
    assert np.abs(got - expected).max() <= 1e-9


def test_state_conversion_round_trips_and_rotates_velocities():
    x, _ = random_states_and_inputs(500, 3)
    qpos, qvel = ms.mujoco_coordinates(x)
    np.testing.assert_allclose(ms.paper_state(qpos, qvel), x, atol=1e-14)
    # world velocity = v_x body_x + v_z body_z
    c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
    np.testing.assert_allclose(qvel[:, 0], x[:, 3] * c - x[:, 4] * s, atol=1e-15)
    np.testing.assert_allclose(qvel[:, 1], x[:, 3] * s + x[:, 4] * c, atol=1e-15)
    view_out = np.empty(6)
    data = mujoco.MjData(mjcf.compile_model())
    ms.StateView(data).write(x[7])
    np.testing.assert_allclose(ms.StateView(data).read(view_out), x[7], atol=1e-14)
    np.testing.assert_allclose(ms.read_state(data), x[7], atol=1e-14)


def test_paper_state_derivative_matches_finite_differences_of_the_conversion():
    rng = np.random.default_rng(4)
    q0, v0, a = rng.normal(size=(3, 50, 3))
    h = 1e-5

    def state_at(t):
        return ms.paper_state(q0 + v0 * t + 0.5 * a * t * t, v0 + a * t)

    fd = (state_at(h) - state_at(-h)) / (2 * h)
    np.testing.assert_allclose(ms.paper_state_derivative(q0, v0, a), fd, atol=1e-8)


def test_missing_file_is_an_mjcf_error_naming_the_path(tmp_path):
    with pytest.raises(mjcf.MjcfError, match=r"nope\.xml"):
        mjcf.compile_model(tmp_path / "nope.xml")


def test_malformed_file_is_an_mjcf_error(tmp_path):
    path = tmp_path / "bad.xml"
    path.write_text(XML[: len(XML) // 2])
    with pytest.raises(mjcf.MjcfError, match="malformed"):
        mjcf.compile_model(path)


@pytest.mark.parametrize("old,new,needle", [
    ('<geom name="obstacle2"', '<geom name="obstacleX"', "obstacle2"),
    ('<joint name="pz"', '<joint name="z"', "pz"),
    ('<general name="u2"', '<general name="thrust2"', "u2"),
    ('integrator="Euler"', 'integrator="RK4"', "RK4"),
    ('pos="6.9 0 6"', 'pos="7.9 0 6"', "obstacle2"),
    ('size="0.25 0.05 0.03"', 'size="0.2 0.05 0.03"', "quad_frame"),
])
def test_inconsistent_file_is_an_mjcf_error_naming_the_element(tmp_path, old, new, needle):
    path = write_variant(tmp_path, old, new)
    with pytest.raises(mjcf.MjcfError, match=needle):
        mjcf.compile_model(path)


@pytest.mark.parametrize("sim_dt", [0.0, -1e-4, float("nan"), float("inf")])
def test_non_positive_sim_dt_is_a_value_error(sim_dt):
    with pytest.raises(ValueError, match="sim_dt"):
        mjcf.compile_model(sim_dt=sim_dt)


def test_bad_mismatch_factor_is_a_value_error():
    with pytest.raises(ValueError, match="mass"):
        mjcf.PlantMismatch(mass=0.0)


def test_compile_model_works_while_a_python_callback_is_installed_and_keeps_it():
    def callback(m, d):
        pass

    with installed_control_callback(callback):
        with pytest.raises(ValueError):  # MuJoCo itself cannot compile now (known behaviour)
            mujoco.MjModel.from_xml_string(XML)
        model = mjcf.compile_model()
        assert mujoco.get_mjcb_control() is callback
    assert model.nq == 3
    assert mujoco.get_mjcb_control() is None


# ------------------------------------------------------------------ the scenes in models/
def _model_arrays(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """The numeric arrays of a compiled model, without the name tables."""
    out = {}
    for k in dir(model):
        v = getattr(model, k, None) if not k.startswith("_") else None
        if isinstance(v, np.ndarray) and not k.startswith("name"):
            out[k] = v
    return out


def test_the_repository_reads_its_top_level_models_folder():
    assert mjcf.MODELS_DIR == mjcf.SOURCE_MODELS_DIR
    assert mjcf.MODELS_DIR == Path(__file__).resolve().parent.parent / "models"
    assert mjcf.MODEL_PATH.parent == mjcf.VEHICLE_PATH.parent == mjcf.MODELS_DIR


def test_the_generated_scenes_are_current():
    stale = mjcf.stale_scenes()
    assert not stale, (f"stale scenes in models/: {stale}; run "
                       "python -m decm_mj.simulation.mjcf write-scenes")
    on_disk = {p.name for p in mjcf.MODELS_DIR.glob("*.xml")}
    assert on_disk == {"quad2d.xml", *mjcf.scene_files()}, "unexpected files in models/"


def test_a_stale_scene_is_detected_and_rewritten(tmp_path):
    for p in mjcf.MODELS_DIR.glob("*.xml"):
        (tmp_path / p.name).write_text(p.read_text())
    assert mjcf.stale_scenes(tmp_path) == []
    text = (tmp_path / "task2.xml").read_text()
    (tmp_path / "task2.xml").write_text(text.replace('pos="6.9 0 6"', 'pos="7.0 0 6"'))
    (tmp_path / "explore3.xml").unlink()
    assert mjcf.stale_scenes(tmp_path) == ["task2.xml", "explore3.xml"]
    assert mjcf.main(["check-scenes", "--dir", str(tmp_path)]) == 1
    assert mjcf.main(["write-scenes", "--dir", str(tmp_path)]) == 0
    assert mjcf.stale_scenes(tmp_path) == []
    assert (tmp_path / "task2.xml").read_text() == text


@pytest.mark.parametrize("name", sorted(mjcf.scene_files()))
def test_every_scene_loads_in_mujoco_and_follows_the_conventions(name):
    path = mjcf.MODELS_DIR / name
    model = mujoco.MjModel.from_xml_path(str(path))  # what `python -m mujoco.viewer` does
    mjcf.validate_model(model, str(path))
    # the same plant as the simulation's model (names aside; a task's marker sites come
    # before the rotor sites, which shifts the motors' site ids)
    reference = _model_arrays(mjcf.compile_model(validate=False, sim_dt=model.opt.timestep))
    got = _model_arrays(model)
    assert mjcf.plant_params(model) == QuadrotorParams()
    for key, value in reference.items():
        if key.startswith(("site_", "key_")) or key == "actuator_trnid":
            continue
        np.testing.assert_array_equal(got[key], value, err_msg=key)
    if name == "scene.xml":
        assert model.nkey == 0
        return
    spec = get_task(name.removesuffix(".xml"))
    np.testing.assert_array_equal(model.site("planned_start").pos,
                                  [spec.planned_start[0], 0.0, spec.planned_start[1]])
    np.testing.assert_array_equal(model.site("target").pos, [spec.target[0], 0.0, spec.target[1]])
    np.testing.assert_array_equal(model.key("start").qpos,
                                  [spec.actual_start[0], spec.actual_start[1], 0.0])


def test_the_vehicle_file_alone_is_a_valid_mjcf_without_obstacles():
    model = mujoco.MjModel.from_xml_path(str(mjcf.VEHICLE_PATH))
    assert model.nq == 3 and model.nu == 2 and model.ngeom == 1
    with pytest.raises(mjcf.MjcfError, match="obstacle1"):
        mjcf.validate_model(model)


def test_the_inlined_text_compiles_to_the_simulations_model():
    inlined = _model_arrays(mujoco.MjModel.from_xml_string(XML))
    for key, value in _model_arrays(mujoco.MjModel.from_xml_path(str(mjcf.MODEL_PATH))).items():
        np.testing.assert_array_equal(inlined[key], value, err_msg=key)


def test_task_scene_path_names_the_task_file():
    assert mjcf.task_scene_path("task3") == mjcf.MODELS_DIR / "task3.xml"
    with pytest.raises(ValueError, match="task9"):
        mjcf.task_scene_path("task9")
