"""Runtime assurance (a Simplex architecture): a supervisor around any controller that hands
the vehicle to a recovery controller when the certified controller's guarantees run out,
and hands it back when they hold again (docs/control-laws.md, *Runtime assurance*).

The supervisor is itself a controller (``--supervisor on``; off by default, and then no
flight changes). At every control sample it evaluates signals of the primary controller and
the state; flying the **primary**, it switches to the **recovery** controller
(:mod:`decm_mj.controllers.recovery`) on the first of

* ``metric_margin``: lambda_min(W(x)) < ``switch_margin`` w_lower at the state (the margin
  of :mod:`decm_mj.controllers.metric_margin`; M = W^{-1} is then more than 1 /
  ``switch_margin`` times its bound in X);
* ``controller_failure``: the primary raised :class:`decm_mj.types.ControllerFailure` (W
  not positive definite at x or x*);
* ``energy``: the primary's Riemann energy E above both the level E_0 below which the energy
  proves W positive definite at the state (:func:`~decm_mj.controllers.metric_margin.energy_levels`
  with alpha = 0) and ``energy_growth`` times its certified decay m(t) = min_s E(s)
  exp(-2 lambda (t - s)) since the start or the last hand-back (the start offsets of the tasks
  begin far above E_0 and decay as certified: the relative part keeps them with the primary);
* ``geodesic``: ``geodesic_failures`` consecutive non-converged geodesics;
* ``saturation``: the primary's command clipped to U for ``saturation_s`` in a row.

Flying the recovery, it hands back (signal ``recovered``) once, for ``handback_hold_s`` in a
row and at least ``min_recovery_s`` after the switch, the margin at the state is at least
``handback_margin``, the primary's shadow command was computed (no failure), with a
converged geodesic, not clipped, and its energy at most ``handback_energy_share`` E_0 (which
keeps the (phi, v_x) offset from the reference within half the distance the level
protects; a primary that reports no energy is handed back on the first-order energy
(x - x*)^T M(x*) (x - x*)). Switch and hand-back thresholds differ, and the hand-back
waits: no chattering.

While the recovery flies, the primary runs in **shadow**: it is called at every sample (its
failures never end the flight, they are counted) and its optional hook
``applied_input(u)`` is fed the recovery's command, so that its estimator sees the input the
plant receives. The reference is re-joined at the present time: the recovery tracks x*(t)
itself, at a bounded approach speed (the alternatives, and why not, are in
docs/control-laws.md).

Reported: :meth:`Supervisor.run_summary` (the summary's ``supervisor`` block: the
switches with time, direction and signal, the time under recovery), and per sample
:meth:`Supervisor.certificate_samples` adds ``not_checked`` (the samples the recovery flew),
which the certificate does not check (its span hypothesis ``H_primary``).
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import asdict, dataclass, field

import numpy as np

from decm_mj.ccm.metric import Metric
from decm_mj.controllers.metric_margin import MarginTest, energy_levels
from decm_mj.controllers.recovery import RecoveryController, RecoverySettings
from decm_mj.types import ControllerFailure, ControlOutput

#: The signals a switch to the recovery can give, and the hand-back's.
SWITCH_SIGNALS = ("metric_margin", "controller_failure", "energy", "geodesic", "saturation")
HANDBACK_SIGNAL = "recovered"
#: At most this many switches are listed in the summary (all are counted).
MAX_LISTED_SWITCHES = 50


def _positive(name: str, value, allow_zero: bool = False) -> None:
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
          and math.isfinite(value) and (value >= 0 if allow_zero else value > 0))
    if not ok:
        raise ValueError(f"supervisor {name} must be a finite number "
                         f"{'>= 0' if allow_zero else '> 0'}, got {value!r}")


@dataclass(frozen=True)
class SupervisorSettings:
    """Thresholds of the switching rule (module docstring).

    switch_margin, handback_margin: alpha of lambda_min(W) >= alpha w_lower (dimensionless,
    0 <= switch < handback <= 1); energy_growth: kappa (> 1) of the energy signal;
    handback_energy_share: E_back / E_0 (in (0, 1)); geodesic_failures: consecutive
    non-converged geodesics that switch (>= 1); saturation_s: how long a clipped command
    switches (s); handback_hold_s: how long the hand-back conditions must hold (s);
    min_recovery_s: the recovery's shortest flight (s); recovery: the recovery law's
    settings."""

    switch_margin: float = 0.5
    handback_margin: float = 0.9
    energy_growth: float = 2.0
    handback_energy_share: float = 0.25
    geodesic_failures: int = 2
    saturation_s: float = 0.25
    handback_hold_s: float = 0.2
    min_recovery_s: float = 0.3
    recovery: RecoverySettings = field(default_factory=RecoverySettings)

    def __post_init__(self) -> None:
        _positive("switch_margin", self.switch_margin, allow_zero=True)
        _positive("handback_margin", self.handback_margin)
        if not self.switch_margin < self.handback_margin <= 1.0:
            raise ValueError("supervisor margins must satisfy 0 <= switch_margin < "
                             f"handback_margin <= 1, got {self.switch_margin!r} and "
                             f"{self.handback_margin!r}")
        _positive("energy_growth", self.energy_growth)
        if self.energy_growth <= 1.0:
            raise ValueError(f"supervisor energy_growth must exceed 1, got "
                             f"{self.energy_growth!r}")
        _positive("handback_energy_share", self.handback_energy_share)
        if self.handback_energy_share >= 1.0:
            raise ValueError("supervisor handback_energy_share must be below 1, got "
                             f"{self.handback_energy_share!r}")
        if not (isinstance(self.geodesic_failures, int) and self.geodesic_failures >= 1):
            raise ValueError("supervisor geodesic_failures must be a whole number >= 1, got "
                             f"{self.geodesic_failures!r}")
        for name in ("saturation_s", "handback_hold_s", "min_recovery_s"):
            _positive(name, getattr(self, name), allow_zero=True)


class _ByContent:
    """A metric keyed by its content (the cache of :func:`metric_energy_level`)."""

    def __init__(self, metric: Metric) -> None:
        self.metric = metric
        self.digest = hashlib.sha256(
            np.ascontiguousarray(metric.coeffs).tobytes()
            + np.ascontiguousarray(metric.exponents).tobytes()
            + f"{metric.feature_kind}{metric.w_lower!r}".encode()).hexdigest()

    def __hash__(self) -> int:
        return hash(self.digest)

    def __eq__(self, other) -> bool:
        return isinstance(other, _ByContent) and other.digest == self.digest


@functools.lru_cache(maxsize=8)
def _levels(keyed: _ByContent) -> tuple[float, dict]:
    levels = energy_levels(keyed.metric, 0.0)
    return levels.level, levels.to_dict()


def metric_energy_level(metric: Metric) -> tuple[float, dict]:
    """(E_0, its derivation as a dict) of a metric: the energy below which W is provably
    positive definite at the state (:func:`~decm_mj.controllers.metric_margin.energy_levels`
    with alpha = 0), computed once per metric content and process."""
    return _levels(_ByContent(metric))


class Supervisor:
    """The runtime-assurance supervisor (module docstring) around ``primary`` (any
    controller), switching to ``recovery`` (a :class:`RecoveryController`). metric: the
    contraction metric whose margin and energy level it watches (None: the margin signal and
    the energy level are off; the energy signal needs the primary's energy and rate)."""

    def __init__(self, primary, recovery: RecoveryController, metric: Metric | None,
                 settings: SupervisorSettings | None = None) -> None:
        if not (callable(getattr(primary, "command", None))
                and callable(getattr(primary, "reset", None))):
            raise TypeError(f"supervised controller {primary!r} lacks command / reset")
        self.primary, self.recovery, self.metric = primary, recovery, metric
        self.settings = settings or SupervisorSettings()
        self._margin = None if metric is None else MarginTest(metric)
        if metric is None:
            self.energy_level, self._level_info = math.nan, None
        else:
            self.energy_level, self._level_info = metric_energy_level(metric)
        self._feed = getattr(primary, "applied_input", None)
        self._reset_state(math.nan)

    # -- what the loop and the recorder read from the controller --------------------------
    @property
    def name(self) -> str:
        return str(getattr(self.primary, "name", type(self.primary).__name__))

    @property
    def rate(self) -> float:
        return float(getattr(self.primary, "rate", math.nan))

    @property
    def last_geodesic(self):
        return getattr(self.primary, "last_geodesic", None)

    def __getattr__(self, name: str):
        # what the flight asks of its controller (estimator, estimator_dt, modelled delay,
        # timing lists, summary fields) is the primary's
        if name.startswith("_") or name in ("primary", "recovery", "metric", "settings"):
            raise AttributeError(name)
        return getattr(self.primary, name)

    def __repr__(self) -> str:
        return f"Supervisor({self.primary!r})"

    # -- the Controller protocol -----------------------------------------------------------
    def _reset_state(self, control_dt: float) -> None:
        self._dt = control_dt
        self._recovering = False
        self._flags: list[bool] = []  # per sample: the recovery flew it
        self._switches: list[dict] = []
        self._bound = math.inf  # m(t), the certified decay of the primary's energy
        self._geo_run = self._sat_run = self._hold = 0
        self._since = 0  # samples since the last switch
        self._shadow_failures = 0
        self._takeovers = self._handbacks = 0
        self._recovery_samples = 0

    def reset(self, t0: float, x0: np.ndarray, control_dt: float) -> None:
        self.primary.reset(t0, x0, control_dt)
        predicting = int(getattr(self.primary, "law_delay_samples", 0) or 0) or float(
            getattr(self.primary, "modelled_motor_tau_s", 0.0) or 0.0)
        if predicting:
            raise ValueError("the supervisor does not support predictor feedback (a "
                             "modelled delay or motor lag): its recovery law models neither")
        self.recovery.reset(t0, x0, control_dt)
        self._reset_state(float(control_dt))
        rate = self.rate
        self._decay = math.exp(-2.0 * rate * control_dt) if math.isfinite(rate) else math.nan
        s = self.settings
        self._sat_limit = max(1, round(s.saturation_s / control_dt))
        self._hold_limit = max(1, round(s.handback_hold_s / control_dt))
        self._min_samples = round(s.min_recovery_s / control_dt)
        self._handback_energy = s.handback_energy_share * self.energy_level

    def command(self, t: float, x: np.ndarray) -> ControlOutput:
        self.recovery.observe(x)
        out = self._recovery_step(t, x) if self._recovering else self._primary_step(t, x)
        u = out.u
        self.recovery.applied(float(u[0]), float(u[1]))
        self._flags.append(self._recovering)
        self._since += 1
        return out

    def _shadow(self, t: float, x: np.ndarray) -> ControlOutput | None:
        try:
            return self.primary.command(t, x)
        except ControllerFailure as exc:
            self._failure = str(exc)
            return None

    def _primary_step(self, t: float, x: np.ndarray) -> ControlOutput:
        s = self.settings
        signal = None
        margin = self._margin
        if margin is not None and not margin.at_least(x, s.switch_margin):
            signal = ("metric_margin", margin.value(x), s.switch_margin)
        out = self._shadow(t, x)
        if out is None:
            signal = signal or ("controller_failure", self._failure, None)
        elif signal is None:
            signal = self._output_signal(out)
        if signal is None:
            return out
        return self._take_over(t, x, out, signal)

    def _output_signal(self, out: ControlOutput) -> tuple | None:
        """The signal the primary's output gives (None: keep flying it); updates the
        certified decay and the run counters."""
        s = self.settings
        energy = float(out.energy)
        self._geo_run = 0 if out.geodesic_converged else self._geo_run + 1
        self._sat_run = self._sat_run + 1 if out.saturated else 0
        signal = None
        if math.isfinite(energy) and math.isfinite(self._decay):
            level = max(self.energy_level, s.energy_growth * self._bound) \
                if math.isfinite(self.energy_level) else s.energy_growth * self._bound
            if energy > level:
                signal = ("energy", energy, level)
            self._bound = min(self._bound, energy) * self._decay
        if signal is None and self._geo_run >= s.geodesic_failures:
            signal = ("geodesic", self._geo_run, s.geodesic_failures)
        if signal is None and self._sat_run >= self._sat_limit:
            signal = ("saturation", self._sat_run * self._dt, s.saturation_s)
        return signal

    def _log(self, t: float, to: str, signal: str, value, threshold) -> None:
        if len(self._switches) < MAX_LISTED_SWITCHES:
            self._switches.append({
                "time_s": float(t), "to": to, "signal": signal,
                "value": value if isinstance(value, str) or value is None else float(value),
                "threshold": None if threshold is None else float(threshold)})

    def _take_over(self, t: float, x: np.ndarray, shadow: ControlOutput | None,
                   signal: tuple) -> ControlOutput:
        self._recovering = True
        self._takeovers += 1
        self._since = self._hold = 0
        self._log(t, "recovery", *signal)
        return self._recovery_output(t, x, shadow)

    def _recovery_output(self, t: float, x: np.ndarray, shadow: ControlOutput | None
                         ) -> ControlOutput:
        u1, u2, saturated, x_ref, u_ref = self.recovery.law(t, x)
        u = np.array((u1, u2))
        if self._feed is not None:
            self._feed(u)
        self._recovery_samples += 1
        if shadow is None:
            return ControlOutput(u, np.asarray(x_ref, dtype=float),
                                 np.asarray(u_ref, dtype=float), math.nan,
                                 geodesic_converged=True, rre_satisfied=False,
                                 saturated=saturated)
        # the shadow's energy and estimate are reported (not checked: H_primary)
        return ControlOutput(u, shadow.x_ref, shadow.u_ref, float(shadow.energy),
                             shadow.d_est, shadow.d_learned, float(shadow.eeb),
                             geodesic_converged=True, rre_satisfied=False,
                             saturated=saturated)

    def _recovery_step(self, t: float, x: np.ndarray) -> ControlOutput:
        s = self.settings
        shadow = self._shadow(t, x)
        if shadow is None:
            self._shadow_failures += 1
        ready = (shadow is not None and shadow.geodesic_converged and not shadow.saturated
                 and (self._margin is None or self._margin.at_least(x, s.handback_margin)))
        energy = math.nan if shadow is None else float(shadow.energy)
        if shadow is not None and not math.isfinite(energy) and self.metric is not None:
            energy = self._first_order_energy(x, shadow.x_ref)
        if ready and math.isfinite(self._handback_energy):
            ready = math.isfinite(energy) and energy <= self._handback_energy
        self._hold = self._hold + 1 if ready else 0
        if ready and self._hold >= self._hold_limit and self._since >= self._min_samples:
            self._recovering = False
            self._handbacks += 1
            self._since = self._geo_run = self._sat_run = 0
            self._bound = energy if math.isfinite(energy) else math.inf
            if math.isfinite(self._bound):
                self._bound *= self._decay
            self._log(t, "primary", HANDBACK_SIGNAL, energy, self._handback_energy)
            return shadow
        return self._recovery_output(t, x, shadow)

    def _first_order_energy(self, x: np.ndarray, x_ref) -> float:
        """(x - x*)^T M(x*) (x - x*): the energy a primary without one is handed back on."""
        d = np.asarray(x, dtype=float) - np.asarray(x_ref, dtype=float)
        if not np.all(np.isfinite(d)):
            return math.nan
        return float(d @ np.linalg.solve(self.metric.W(np.asarray(x_ref, dtype=float)), d))

    @property
    def recovery_flags(self) -> np.ndarray:
        """(K,) bool: the control samples so far whose command the recovery computed."""
        return np.array(self._flags, dtype=bool)

    # -- after the flight ------------------------------------------------------------------
    def certificate_samples(self, per_sample: dict, t0: float, control_dt: float) -> dict:
        """The primary's per-sample certificate inputs (its own ``certificate_samples``, if
        any) and ``not_checked`` (K,) bool: the samples the recovery flew."""
        hook = getattr(self.primary, "certificate_samples", None)
        out = dict(hook(per_sample, t0, control_dt)) if callable(hook) else {}
        n = len(per_sample["t_rel"])
        flags = np.zeros(n, dtype=bool)
        m = min(n, len(self._flags))
        flags[:m] = self._flags[:m]
        out["not_checked"] = flags
        return out

    def run_summary(self) -> dict:
        """The summary's ``supervisor`` block (docs/run-contract.md): ``mode`` "on", the
        switches and the thresholds."""
        s = self.settings
        takeovers = [w for w in self._switches if w["to"] == "recovery"]
        handbacks = [w for w in self._switches if w["to"] == "primary"]
        return {"supervisor": {
            "mode": "on",
            "takeovers": int(self._takeovers),
            "handbacks": int(self._handbacks),
            "time_under_recovery_s": float(self._recovery_samples * self._dt),
            "first_takeover_s": takeovers[0]["time_s"] if takeovers else None,
            "first_takeover_signal": takeovers[0]["signal"] if takeovers else None,
            "last_handback_s": handbacks[-1]["time_s"] if handbacks else None,
            "under_recovery_at_end": bool(self._recovering),
            "recovered": (None if not self._takeovers
                          else bool(self._handbacks and not self._recovering)),
            "shadow_failures": int(self._shadow_failures),
            "switches": list(self._switches),
            "thresholds": {
                "switch_margin": float(s.switch_margin),
                "handback_margin": float(s.handback_margin),
                "energy_level": _finite_or_none(self.energy_level),
                "handback_energy": _finite_or_none(self._handback_energy),
                "energy_growth": float(s.energy_growth),
                "geodesic_failures": int(s.geodesic_failures),
                "saturation_s": float(s.saturation_s),
                "handback_hold_s": float(s.handback_hold_s),
                "min_recovery_s": float(s.min_recovery_s),
            },
            "recovery": {k: float(v) for k, v in asdict(s.recovery).items()},
        }}


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def supervise(controller, reference, metric: Metric | None,
              settings: SupervisorSettings | None = None, params=None, obstacles=(),
              arena: tuple[float, float, float, float] | None = None) -> Supervisor:
    """``controller`` inside a supervisor whose recovery tracks ``reference``, keeping clear
    of ``obstacles`` (:class:`decm_mj.params.Obstacle`) and inside ``arena`` (x_min, x_max,
    z_min, z_max; m)."""
    s = settings or SupervisorSettings()
    recovery = RecoveryController(reference, s.recovery, params, obstacles, arena)
    return Supervisor(controller, recovery, metric, s)


def supervised(controller, context) -> Supervisor:
    """``controller`` inside the supervisor for a flight's
    :class:`~decm_mj.controllers.registry.BuildContext`: its recovery tracks the context's
    reference clear of the task's obstacles and inside its arena, and it watches the
    context's metric (the run's ``metric`` setting, loaded for a controller that uses
    none)."""
    from decm_mj.ccm.metric import load_metric

    metric = context.metric
    if metric is None:
        metric = load_metric(getattr(context.settings, "metric", None))
    task = context.task
    if task is None:  # a context made by hand: the task named by its settings
        from decm_mj.task_files import resolve_task

        task = resolve_task(context.settings.task)[0]
    return supervise(controller, context.reference, metric, obstacles=task.obstacles,
                     arena=tuple(task.arena))


def switch_events(summary: dict) -> list[tuple[float, str]]:
    """The supervisor's switches of a flight's summary as (time s, label) events for the
    recording (none without a ``supervisor`` block that lists switches)."""
    block = summary.get("supervisor")
    if not isinstance(block, dict):
        return []
    out = []
    for w in block.get("switches") or ():
        value = w.get("value")
        shown = f" {value:.4g}" if isinstance(value, float) else ""
        if w.get("to") == "recovery":
            out.append((float(w["time_s"]), f"supervisor: recovery takes over "
                                            f"({w.get('signal')}{shown})"))
        else:
            out.append((float(w["time_s"]), f"supervisor: hands back to the primary "
                                            f"(energy{shown})"))
    return out


__all__ = ["HANDBACK_SIGNAL", "MAX_LISTED_SWITCHES", "SWITCH_SIGNALS",
           "Supervisor", "SupervisorSettings", "metric_energy_level", "supervise",
           "supervised", "switch_events"]
