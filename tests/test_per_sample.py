"""The per-control-sample values of a run (RunStatistics.per_sample) and the logged RRE flag."""

from __future__ import annotations

import math

import numpy as np
import pytest

from decm_mj.dynamics.disturbance import ConstantDisturbance
from decm_mj.params import QuadrotorParams
from decm_mj.simulation import summary as summary_mod
from decm_mj.simulation.loop import simulate
from decm_mj.simulation.rollout import Rollout
from decm_mj.types import ControlOutput

P = QuadrotorParams()
HOVER = 0.5 * P.mass * P.gravity
REST = [1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
DT = 2e-4
D_TRUE = (0.1, 0.1)  # N per rotor, the constant field below
D_EST = np.array([0.05, -0.02])  # N, what the controller reports
# ||D_EST - D_TRUE|| = hypot(0.05, 0.12) = 0.13 N
ERROR = math.hypot(D_EST[0] - D_TRUE[0], D_EST[1] - D_TRUE[1])


class Diagnosed:
    """Hover input with scripted diagnostics per control sample k = round(t / DT)."""

    name = "diagnosed"
    rate = 0.8

    def __init__(self, estimates: bool = True) -> None:
        if not estimates:
            self.estimator = None  # the loop's mark of a controller that estimates nothing

    def reset(self, t0, x0, control_dt):
        pass

    def command(self, t, x):
        k = round(t / DT)
        return ControlOutput(
            u=np.array([HOVER, HOVER]), x_ref=np.zeros(6), u_ref=np.zeros(2),
            energy=1.0 + k, d_est=D_EST,
            eeb=math.nan if k % 3 == 0 else (0.2 if k % 3 == 1 else 0.1),
            rre_satisfied=k % 2 == 0, geodesic_converged=k != 7, saturated=k == 4)


@pytest.fixture
def captured(monkeypatch):
    """The RunStatistics of the next simulate call (captured when it builds the summary)."""
    seen = []
    real = summary_mod.RunStatistics.fields

    def fields(self, simulated_s):
        seen.append(self)
        return real(self, simulated_s)

    monkeypatch.setattr(summary_mod.RunStatistics, "fields", fields)
    return seen


def _fly(controller, duration=0.01):
    return simulate(controller, x0=REST, disturbance=ConstantDisturbance(D_TRUE),
                    duration=duration, log_dt=DT)


def test_per_sample_holds_every_control_sample(captured):
    r = _fly(Diagnosed())
    s = r.summary
    per = captured[-1].per_sample()
    assert set(per) == {"t_rel", "energy", "saturated", "rre_ok", "geodesic_ok",
                        "estimation_error", "eeb", "x", "guard_clipped", "d_check", "d_true",
                        "unmatched_acting"}
    assert not per["unmatched_acting"].any()  # a matched field
    K = s["control_samples"]
    assert K == 51 and all(len(v) == K for v in per.values()) and per["x"].shape == (K, 6)
    k = np.arange(K)
    np.testing.assert_allclose(per["t_rel"], k * DT, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(per["energy"], 1.0 + k)
    np.testing.assert_array_equal(per["saturated"], k == 4)
    np.testing.assert_array_equal(per["rre_ok"], k % 2 == 0)
    np.testing.assert_array_equal(per["geodesic_ok"], k != 7)
    eeb = np.where(k % 3 == 0, np.nan, np.where(k % 3 == 1, 0.2, 0.1))
    np.testing.assert_array_equal(per["eeb"], eeb)
    np.testing.assert_allclose(per["estimation_error"], ERROR, rtol=1e-15)
    # logged at every control sample: the same values as the rollout's rows
    np.testing.assert_array_equal(per["x"], r.x[:K])
    np.testing.assert_array_equal(per["rre_ok"], r.rre_satisfied[:K])
    np.testing.assert_array_equal(per["eeb"], r.eeb[:K])
    np.testing.assert_allclose(per["estimation_error"],
                               np.linalg.norm(r.d_est[:K] - r.d_true[:K], axis=1), rtol=1e-15)
    np.testing.assert_array_equal(per["d_check"], r.d_est[:K])
    np.testing.assert_array_equal(per["d_true"], r.d_true[:K])
    np.testing.assert_array_equal(per["guard_clipped"], r.guard_clipped[:K])
    # the summary's counts are those of the per-sample values
    assert s["saturated_samples"] == 1
    assert s["rre_violations"] == int(np.sum(k % 2 == 1))
    assert s["geodesic_failures"] == 1
    assert s["eeb_violations"] == int(np.sum(k % 3 == 2))  # 0.13 N > 0.1, not > 0.2


def test_a_controller_without_an_estimator_records_the_error_of_the_value_it_uses(captured):
    """The certificate's H_EEB compares the value every controller's law uses (CCM's d_hat,
    say) with d_true; only a controller with an estimator counts EEB violations."""
    r = _fly(Diagnosed(estimates=False))
    per = captured[-1].per_sample()
    np.testing.assert_allclose(per["estimation_error"],
                               np.linalg.norm(r.d_est[:len(per["t_rel"])]
                                              - r.d_true[:len(per["t_rel"])], axis=1),
                               rtol=1e-15)
    assert r.summary["eeb_violations"] is None  # no estimator: no error bound to count


def test_a_flight_ended_by_a_verdict_has_no_monitors_at_its_last_state(captured):
    class Falling(Diagnosed):
        def command(self, t, x):
            out = super().command(t, x)
            out.u = np.zeros(2)
            return out

    r = simulate(Falling(), x0=[1.0, 0.3, 0, 0, 0, 0], disturbance=None, duration=2.0,
                 log_dt=DT)
    assert r.summary["status"] == "crashed"
    per = captured[-1].per_sample()
    # the rollout's last row is the crashed state, logged without controller output
    assert len(per["t_rel"]) == len(r) - 1
    assert r.rre_satisfied[-1] and r.geodesic_converged[-1] and not r.saturated[-1]


def test_rre_satisfied_round_trips_and_older_files_load(tmp_path):
    r = _fly(Diagnosed(), duration=0.002)
    back = Rollout.load(r.save(tmp_path / "rollout.npz"))
    np.testing.assert_array_equal(back.rre_satisfied, r.rre_satisfied)
    assert not r.rre_satisfied.all() and r.rre_satisfied.any()
    old = {k: v for k, v in r.arrays().items() if k != "rre_satisfied"}
    np.savez(tmp_path / "old.npz", **old)
    assert Rollout.load(tmp_path / "old.npz").rre_satisfied.all()
    del old["energy"]
    np.savez(tmp_path / "broken.npz", **old)
    with pytest.raises(ValueError, match="energy"):
        Rollout.load(tmp_path / "broken.npz")


class NumpyScalars(Diagnosed):
    """The same diagnostics as numpy scalars (a plugin computing its flags with numpy)."""

    def command(self, t, x):
        out = super().command(t, x)
        out.energy = np.float64(out.energy)
        out.eeb = np.float32(0.1)
        out.rre_satisfied = np.bool_(out.rre_satisfied)
        out.geodesic_converged = np.bool_(out.geodesic_converged)
        out.saturated = np.bool_(out.saturated)
        return out


def test_a_controller_reporting_numpy_scalars_is_recorded_as_plain_values(captured):
    r = _fly(NumpyScalars())
    assert r.summary["status"] == "ok" and r.summary["control_samples"] == 51
    per = captured[-1].per_sample()
    k = np.arange(51)
    np.testing.assert_array_equal(per["saturated"], k == 4)
    np.testing.assert_array_equal(per["geodesic_ok"], k != 7)
    np.testing.assert_array_equal(per["energy"], 1.0 + k)
    assert r.summary["saturated_samples"] == 1 and r.summary["geodesic_failures"] == 1
