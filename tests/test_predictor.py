"""Predictor feedback (decm_mj.controllers.predictor) against independent integrations.

A CCM controller with a 30 ms predictor flies the ODE backend without disturbance and
without noise (d = 0, so the estimate the prediction holds is 0); at every control sample
the predicted state and the command are recorded. Checks:

* the prediction equals a separate numpy RK4 integration of the nominal model over the
  same steps and mean inputs (the recorded commands of the last tau, the hover input
  before the first one arrives) to 1e-9;
* the ODE backend's state tau later (the true plant, RK4 at sim_dt with the exact
  piecewise-constant input) agrees with the prediction within a bound derived from the
  prediction's step and the state (see :func:`_averaging_bound`);
* with a zero assumed delay the predictor changes nothing (bitwise).
"""

import numpy as np
import pytest

from decm_mj.controllers.contraction import make_controller
from decm_mj.controllers.predictor import P_THRUST, P_X, PREDICTOR_STEP_S, samples_per_step
from decm_mj.dynamics.model import PlanarQuadrotor
from decm_mj.planning.reference import climb_and_turn_reference
from decm_mj.simulation.loop import simulate

DT = 2e-4
DELAY = 0.03
D = round(DELAY / DT)
OFFSET = np.array([0.3, -0.2, 0.0, 0.0, 0.0, 0.0])


class Recorder:
    """Wraps a controller; records the measured state, the command and the prediction."""

    def __init__(self, ctrl) -> None:
        self.ctrl = ctrl
        self.name, self.rate = ctrl.name, ctrl.rate
        self.estimator_dt = ctrl.estimator_dt
        self.x, self.u, self.pred = [], [], []

    def reset(self, t0, x0, dt):
        self.ctrl.reset(t0, x0, dt)

    def command(self, t, x):
        out = self.ctrl.command(t, x)
        self.x.append(x.copy())
        self.u.append(np.array(out.u))
        self.pred.append(self.ctrl._pbuf[P_X:P_X + 6].copy())
        return out


@pytest.fixture(scope="module")
def flight(metric):
    ref = climb_and_turn_reference(duration=1.5)
    ctrl = make_controller("ccm", metric, ref, predictor="model", assumed_delay=DELAY)
    rec = Recorder(ctrl)
    x0 = ref.sample(np.array([ref.t0]))[0][0] + OFFSET
    ro = simulate(rec, reference=ref, x0=x0, disturbance=None, duration=0.6, delay=DELAY,
                  backend="ode", sim_dt=DT, control_dt=DT, log_dt=DT)
    assert ro.summary["status"] == "ok"
    return ctrl, np.array(rec.x), np.array(rec.u), np.array(rec.pred)


def _applied(u: np.ndarray, hover: np.ndarray, k: int) -> np.ndarray:
    """The inputs (D, 2) applied over [t_k, t_k + tau): commands k - D .. k - 1 (hover
    before the first)."""
    rows = [u[j] if j >= 0 else hover for j in range(k - D, k)]
    return np.array(rows)


def _rk4_numpy(model: PlanarQuadrotor, x: np.ndarray, inputs: np.ndarray, q: int
               ) -> np.ndarray:
    """Classical RK4 of x' = f(x) + B u over the inputs (n, 2) of n control periods, steps
    of q periods with their mean input (the last step the remainder)."""
    B = model.B_const
    x = np.array(x, dtype=float)
    for j in range(0, len(inputs), q):
        chunk = inputs[j:j + q]
        u = chunk.mean(axis=0)
        h = len(chunk) * DT

        def xdot(z, u=u):
            return model.f(z) + B @ u

        k1 = xdot(x)
        k2 = xdot(x + 0.5 * h * k1)
        k3 = xdot(x + 0.5 * h * k2)
        k4 = xdot(x + h * k3)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


def test_prediction_equals_a_separate_rk4_integration(flight):
    ctrl, xs, us, preds = flight
    model = PlanarQuadrotor()
    hover = model.hover_input()
    q = samples_per_step(DT)
    assert q * DT == pytest.approx(PREDICTOR_STEP_S)
    worst = 0.0
    for k in range(0, len(xs), 7):
        expected = _rk4_numpy(model, xs[k], _applied(us, hover, k), q)
        worst = max(worst, float(np.max(np.abs(preds[k] - expected))))
    assert worst <= 1e-9, worst
    assert ctrl.modelled_delay_s == pytest.approx(DELAY)
    assert ctrl.modelled_motor_tau_s == 0.0


def _averaging_bound(model: PlanarQuadrotor, x: np.ndarray, inputs: np.ndarray, q: int
                     ) -> float:
    """A bound on |x_true(t + tau) - x_pred| (max norm) from the prediction's step h and the
    state. The plant integrates the exact piecewise-constant input, the prediction its mean
    over each step of h = q DT. With the deviation w(s) = B (u(s) - u_mean) (zero mean over
    the step), the first-order difference at the step's end is
    int_0^h (e^{A (h - s)} - I) w(s) ds ~ A int_0^h (h/2 - s) w(s) ds (the mean of w is 0),
    bounded by ||A|| (h^2 / 4) max|w| e^{||A|| h} (A = df/dx at the state); it then
    propagates over the rest of the
    window with e^{L tau}, L = ||A||. The terms are summed over the steps, doubled for the
    second-order remainder, and the RK4 truncation (O(h^5) per step, below 1e-12 here) is
    covered by a floor of 1e-9."""
    B = model.B_const
    A = model.dfdx(x)
    L = np.linalg.norm(A, np.inf)
    h = q * DT
    total = 0.0
    for j in range(0, len(inputs), q):
        chunk = inputs[j:j + q]
        w = np.abs((chunk - chunk.mean(axis=0)) @ B.T).max()
        total += L * 0.25 * h * h * w * np.exp(L * h)
    return 2.0 * total * np.exp(L * len(inputs) * DT) + 1e-9


def test_prediction_matches_the_plant_tau_later_within_the_step_bound(flight):
    _, xs, us, preds = flight
    model = PlanarQuadrotor()
    hover = model.hover_input()
    q = samples_per_step(DT)
    checked = 0
    for k in range(0, len(xs) - D, 5):
        inputs = _applied(us, hover, k)
        bound = _averaging_bound(model, xs[k], inputs, q)
        err = float(np.max(np.abs(xs[k + D] - preds[k])))
        assert err <= bound, (k, err, bound)
        checked += 1
    assert checked > 100


def test_a_zero_assumed_delay_changes_nothing(metric):
    ref = climb_and_turn_reference(duration=1.0)
    x0 = ref.sample(np.array([ref.t0]))[0][0] + OFFSET
    rollouts = []
    for kw in ({}, {"predictor": "model", "assumed_delay": 0.0}):
        ctrl = make_controller("de-ccm", metric, ref, law="cancel", **kw)
        rollouts.append(simulate(ctrl, reference=ref, x0=x0, duration=0.3,
                                 estimator_dt=ctrl.estimator_dt))
        assert ctrl.modelled_delay_s == 0.0
    a, b = rollouts
    for name in ("x", "u", "u_cmd", "energy", "d_est"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes(), name


def test_bad_predictor_settings_are_named(metric):
    ref = climb_and_turn_reference(duration=1.0)
    with pytest.raises(ValueError, match="unknown predictor 'smith'"):
        make_controller("ccm", metric, ref, predictor="smith", assumed_delay=0.01)
    with pytest.raises(ValueError, match="needs the assumed delay"):
        make_controller("ccm", metric, ref, predictor="model")
    ctrl = make_controller("ccm", metric, ref, predictor="model", assumed_delay=0.0101)
    with pytest.raises(ValueError, match=r"assumed delay = 0\.0101 s is not a whole multiple"):
        ctrl.reset(0.0, ref.sample(np.array([0.0]))[0][0], DT)


LAG = 0.05


@pytest.fixture(scope="module")
def lag_flight(metric):
    """CCM with the lag-aware predictor (30 ms delay, 50 ms motor lag modelled exactly) on
    the lagged ODE plant, d = 0; records the modelled thrust after each command."""
    ref = climb_and_turn_reference(duration=1.5)
    ctrl = make_controller("ccm", metric, ref, predictor="model", assumed_delay=DELAY,
                           assumed_motor_tau=LAG)
    rec = Recorder(ctrl)
    thrust, thrust0 = [], []
    command = rec.command

    def recording_command(t, x):
        thrust0.append(ctrl._pbuf[P_THRUST:P_THRUST + 2].copy())  # T_k before the step
        out = command(t, x)
        thrust.append(ctrl._pbuf[P_THRUST:P_THRUST + 2].copy())  # T_{k+1}
        return out

    rec.command = recording_command
    x0 = ref.sample(np.array([ref.t0]))[0][0] + OFFSET
    ro = simulate(rec, reference=ref, x0=x0, disturbance=None, duration=0.4, delay=DELAY,
                  backend="ode", sim_dt=DT, control_dt=DT, log_dt=DT, motor_tau=LAG)
    assert ro.summary["status"] == "ok"
    return ctrl, ro, np.array(rec.x), np.array(rec.u), np.array(rec.pred), \
        np.array(thrust0), np.array(thrust)


def test_the_modelled_thrust_is_the_lagged_plant_thrust(lag_flight):
    ctrl, ro, *_, thrust = lag_flight
    assert ctrl.modelled_motor_tau_s == LAG and ctrl.modelled_delay_s == pytest.approx(DELAY)
    n = min(len(ro.u), len(thrust)) - 1
    # the same exact filter from the same hover start (the ODE plant's u is the thrust of
    # each period's first step); equal up to rounding
    np.testing.assert_allclose(thrust[:n], ro.u[:n], rtol=0, atol=1e-9)


def test_the_lag_prediction_equals_a_separate_rk4_integration(lag_flight):
    _, _, xs, us, preds, thrust0, _ = lag_flight
    model = PlanarQuadrotor()
    hover = model.hover_input()
    B = model.B_const
    q = samples_per_step(DT)

    def zdot(z, u):
        return np.concatenate([model.f(z[:6]) + B @ z[6:], (u - z[6:]) / LAG])

    worst = 0.0
    for k in range(0, len(xs), 11):
        z = np.concatenate([xs[k], thrust0[k]])
        inputs = _applied(us, hover, k)
        for j in range(0, D, q):
            u = inputs[j:j + q].mean(axis=0)
            h = len(inputs[j:j + q]) * DT
            k1 = zdot(z, u)
            k2 = zdot(z + 0.5 * h * k1, u)
            k3 = zdot(z + 0.5 * h * k2, u)
            k4 = zdot(z + h * k3, u)
            z = z + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        worst = max(worst, float(np.max(np.abs(preds[k] - z[:6]))))
    assert worst <= 1e-9, worst


def test_a_motor_lag_model_needs_the_predictor(metric):
    ref = climb_and_turn_reference(duration=1.0)
    with pytest.raises(ValueError, match="modelled motor lag needs predictor 'model'"):
        make_controller("ccm", metric, ref, assumed_motor_tau=0.05)


def test_the_run_flags_of_the_predictor_and_the_actuation_preset():
    from decm_mj.cli import build_parser
    from decm_mj.commands.run import settings_from_args

    def settings(*flags):
        return settings_from_args(build_parser().parse_args(["run", "--out", "x", *flags]))

    s = settings("--actuation", "slow-motors", "--law", "cancel", "--predictor", "model")
    assert (s.motor_tau, s.delay_ms, s.predictor) == (0.072, 20.0, "model")
    assert s.predictor_delay_s == pytest.approx(0.02) and s.assumed_delay_ms is None
    s = settings("--delay-ms", "30", "--predictor", "model", "--assumed-delay-ms", "15")
    assert s.predictor_delay_s == pytest.approx(0.015)
    with pytest.raises(SystemExit) as exit_:  # argparse: one line naming it, exit 2
        settings("--actuation", "fast")
    assert exit_.value.code == 2
    with pytest.raises(ValueError, match="sets --motor-tau and --delay-ms"):
        settings("--actuation", "slow-motors", "--delay-ms", "5")
    with pytest.raises(SystemExit) as exit_:  # a listed choice: argparse names it, exit 2
        settings("--predictor", "smith")
    assert exit_.value.code == 2
