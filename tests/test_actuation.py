"""Real actuation: the motors' first-order thrust lag (``--motor-tau``), measurement noise,
plant mismatch and the disturbance scale on the command line and in the Python API.

The lag is modelled in MuJoCo (general actuators, dyntype filterexact, actearly): checked
against the analytic step response of that actuator, in the closed loop (the logged applied
thrust is the commanded thrust through the filter, from the hover thrust), on the ODE
backend (the same filter), in the dm-control suite (the state starts at hover), and the
cost J comes from the thrust received. Bad input: one line naming the value, exit 2.
"""

import json
import math

import mujoco
import numpy as np
import pytest

from decm_mj.cli import main
from decm_mj.controllers.contraction import make_controller
from decm_mj.dynamics.disturbance import PaperDisturbance
from decm_mj.experiments.flight_files import run_and_write
from decm_mj.experiments.settings import RunSettings
from decm_mj.params import QuadrotorParams
from decm_mj.planning.reference import climb_and_turn_reference
from decm_mj.simulation.loop import simulate
from decm_mj.simulation.mjcf import (
    MOTOR_ACTEARLY,
    check_motor_tau,
    compile_model,
    motor_time_constant,
    set_motor_thrust,
)

DT = 2e-4
TAU = 0.02
HOVER = QuadrotorParams().hover_thrust


def test_lagged_model_is_a_filterexact_general_actuator():
    ideal = compile_model()
    assert ideal.na == 0 and motor_time_constant(ideal) == 0.0
    assert list(ideal.actuator_dyntype) == [int(mujoco.mjtDyn.mjDYN_NONE)] * 2
    lagged = compile_model(motor_tau=TAU)
    assert lagged.na == 2 and motor_time_constant(lagged) == TAU
    assert list(lagged.actuator_dyntype) == [int(mujoco.mjtDyn.mjDYN_FILTEREXACT)] * 2
    assert list(lagged.actuator_actearly) == [MOTOR_ACTEARLY] * 2
    np.testing.assert_array_equal(lagged.actuator_gainprm[:, 0], 1.0)


@pytest.mark.parametrize("tau", [TAU, 1e-5])  # also tau << sim_dt: exact, no instability
def test_step_response_is_the_analytic_first_order_lag(tau):
    """From hover, a thrust step to (5, 1) N: the force of physics step n (actearly: after
    that step's update) is u + (hover - u) exp(-n sim_dt / tau)."""
    model = compile_model(motor_tau=tau)
    data = mujoco.MjData(model)
    set_motor_thrust(model, data, HOVER, HOVER)
    target = np.array([5.0, 1.0])
    data.ctrl[:] = target
    n = np.arange(1, 401)
    force = np.empty((n.size, 2))
    for i in range(n.size):
        mujoco.mj_step(model, data)
        force[i] = data.actuator_force
    expected = target + (HOVER - target) * np.exp(-n * DT / tau)[:, None]
    np.testing.assert_allclose(force, expected, rtol=0, atol=1e-12)
    if tau == TAU:  # 63.2 % of the step after one time constant (100 steps)
        frac = (force[99] - HOVER) / (target - HOVER)
        np.testing.assert_allclose(frac, 1 - math.exp(-1), atol=1e-12)


@pytest.fixture(scope="module")
def reference():
    return climb_and_turn_reference(duration=1.0)


def _fly(metric, reference, backend="mujoco", motor_tau=TAU, duration=0.3):
    ctrl = make_controller("de-ccm", metric, reference)
    x0 = reference.sample(np.array([0.0]))[0][0] + np.array([0.2, -0.1, 0, 0, 0, 0])
    return simulate(ctrl, reference=reference, x0=x0, disturbance=PaperDisturbance(),
                    duration=duration, log_dt=DT, backend=backend, motor_tau=motor_tau,
                    estimator_dt=ctrl.estimator_dt)


def _filtered(u_cmd: np.ndarray, tau: float) -> np.ndarray:
    """The first-order filter of the commands, from the hover thrust (the actuator state
    after reset), sampled after each step's update."""
    blend = 1.0 - math.exp(-DT / tau)
    out, f = np.empty_like(u_cmd), np.full(2, HOVER)
    for k, u in enumerate(u_cmd):
        f = f + (u - f) * blend
        out[k] = f
    return out


@pytest.mark.parametrize("backend", ["mujoco", "ode"])
def test_logged_applied_thrust_is_the_lagged_command(metric, reference, backend):
    ro = _fly(metric, reference, backend)
    s = ro.summary
    assert s["status"] == "ok" and s["motor_tau_s"] == TAU
    n = len(ro) - 1  # the final row repeats the last period's applied thrust
    expected = _filtered(ro.u_cmd[:n], TAU)
    np.testing.assert_allclose(ro.u[:n], expected, rtol=0, atol=1e-9)
    assert np.abs(ro.u[:n] - ro.u_cmd[:n]).max() > 0.05  # the lag is visible
    # J from the thrust received (every physics step; here one per control period)
    np.testing.assert_allclose(s["cost_J"], np.sum(ro.u[:n] ** 2) * DT + 5 * s["duration_s"],
                               rtol=1e-12)


def test_ode_and_mujoco_lags_agree(metric, reference):
    """The same filter on both backends: the thrust each receives from the same commands
    (the trajectories differ slightly: Euler vs RK4)."""
    a = _fly(metric, reference, "mujoco", duration=0.1)
    b = _fly(metric, reference, "ode", duration=0.1)
    n = min(len(a), len(b)) - 1
    np.testing.assert_allclose(a.u[:n], _filtered(a.u_cmd[:n], TAU), atol=1e-9)
    np.testing.assert_allclose(b.u[:n], _filtered(b.u_cmd[:n], TAU), atol=1e-9)


def test_suite_motor_state_starts_at_hover():
    from decm_mj.suite.quad2d import SUITE

    env = SUITE["task1"](reference="straight", motor_tau=TAU)
    env.reset()
    np.testing.assert_allclose(env.physics.data.act, HOVER)
    env.step(np.array([HOVER + 1.0, HOVER]))
    assert HOVER < env.physics.data.act[0] < HOVER + 1.0
    ideal = SUITE["task1"](reference="straight")
    ideal.reset()
    assert ideal.physics.model.na == 0


# ------------------------------------------------------------------ settings and CLI
@pytest.mark.parametrize("value", [-0.01, math.nan, math.inf, "0.02"])
def test_bad_motor_tau_is_named(value):
    with pytest.raises(ValueError, match="motor time constant"):
        check_motor_tau(value)
    with pytest.raises(ValueError):
        RunSettings(motor_tau=value)


def test_disturbance_scale_scales_the_field_and_one_is_bitwise():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(50, 6)) + 5
    base, one, two = PaperDisturbance(), PaperDisturbance(scale=1.0), PaperDisturbance(scale=2.0)
    assert one.batch(x).tobytes() == base.batch(x).tobytes()
    assert all(one.scalar(xi) == base.scalar(xi) for xi in x)
    np.testing.assert_allclose(two.batch(x), 2 * base.batch(x), rtol=1e-15)
    with pytest.raises(ValueError, match="-1"):
        PaperDisturbance(scale=-1.0)


@pytest.mark.parametrize("argv,named", [
    (["--motor-tau", "-1"], "--motor-tau must be >= 0, got -1"),
    (["--motor-tau", "nan"], "--motor-tau must be >= 0, got nan"),
    (["--motor-tau", "inf"], "--motor-tau must be >= 0, got inf"),
    (["--mass-scale", "0"], "--mass-scale must be positive, got 0"),
    (["--inertia-scale", "-2"], "--inertia-scale must be positive, got -2"),
    (["--arm-scale", "nan"], "--arm-scale must be positive, got nan"),
    (["--disturbance-scale", "0"], "--disturbance-scale must be positive, got 0"),
    (["--measurement-noise", "-0.1"], "'-0.1'"),
    (["--measurement-noise", "0.1,0.1"], "'0.1,0.1'"), (["--law", "sliding"], "'sliding'"),
])
def test_cli_bad_input_is_one_line_exit_2(tmp_path, capsys, argv, named):
    try:  # argparse's own checks exit, the settings' checks return the status
        code = main(["run", "--out", str(tmp_path / "x"), "--no-recording", "--quiet", *argv])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and named in err[0], err
    assert not (tmp_path / "x").exists()


def test_settings_are_recorded_and_noise_is_seeded(tmp_path, capsys):
    argv = ["run", "--duration", "0.1", "--no-recording", "--quiet", "--motor-tau", "0.01",
            "--measurement-noise", "0.001,0.001,0.002,0.01,0.01,0.02", "--mass-scale", "1.1",
            "--inertia-scale", "0.9", "--arm-scale", "1.05", "--disturbance-scale", "1.5",
            "--law", "cancel"]
    assert main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert main([*argv, "--out", str(tmp_path / "b")]) == 0
    assert main([*argv, "--seed", "3", "--out", str(tmp_path / "c")]) == 0
    capsys.readouterr()
    s = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert s["motor_tau_s"] == 0.01 and s["law"] == "cancel"
    assert s["measurement_noise"] == [0.001, 0.001, 0.002, 0.01, 0.01, 0.02]
    assert s["mismatch"] == {"mass": 1.1, "inertia": 0.9, "arm": 1.05}
    assert s["disturbance_scale"] == 1.5 and "scale=1.5" in s["disturbance"]
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert manifest["settings"]["motor_tau"] == 0.01
    ra, rb, rc = (np.load(tmp_path / d / "rollout.npz") for d in "abc")
    assert all(np.array_equal(ra[k], rb[k], equal_nan=True) for k in ra.files)
    assert not np.array_equal(ra["u_cmd"], rc["u_cmd"])  # another seed, other noise


def test_python_api_settings_reach_the_plant(tmp_path):
    s = run_and_write(RunSettings(duration=0.05, motor_tau=0.005, disturbance_scale=2.0,
                                  measurement_noise=0.0), tmp_path, recording=False)
    assert s["motor_tau_s"] == 0.005 and s["disturbance_scale"] == 2.0
    assert s["measurement_noise"] is None  # all-zero std: no noise
