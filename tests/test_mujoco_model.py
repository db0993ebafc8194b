"""The MJCF model against the analytic plant, the state conversion, and load errors."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from decm_mj.dynamics.disturbance import PaperDisturbance
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.params import STATE_SET, VEHICLE, QuadrotorParams, input_set
from decm_mj.simulation import mjcf
from decm_mj.simulation import state as ms
from decm_mj.simulation.callback import PropellerCallback, installed_control_callback

N_STATES = 2000
XML = mjcf.MODEL_PATH.read_text()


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
