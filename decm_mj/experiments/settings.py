"""The settings of one flight (:class:`RunSettings`): the one definition of every run setting.

Each field carries its declaration (:class:`decm_mj.experiments.setting_kinds.Setting` in
the field's metadata): help text, unit, the kind of value (parsing and checking, with the
choices taken from the registry that owns them: controllers, learning cases, metrics, laws,
backends, tasks, predictors) and its glossary entry. Its default comes from the module that
owns the quantity (controllers, learning, estimation, time steps, the disturbance field).
Generated from the declarations: the flags of ``decm-mj run`` (:func:`add_setting_arguments`,
:func:`settings_from_namespace`), the keys of a campaign SPEC
(:mod:`decm_mj.experiments.campaign.spec`, through :meth:`RunSettings.from_dict`) and the
glossary rows of the settings in docs/run-contract.md (:func:`glossary_rows`).

RunSettings are plain data: constructing them checks each value by its kind and expands a
preset, nothing more. Names that a registry resolves (the task, the controller, the
disturbance field, the metric and learned-model files) are resolved once, with the checks
that need them, by :func:`decm_mj.experiments.resolve.resolve`.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from decm_mj.ccm.names import METRIC_NAMES
from decm_mj.controllers import DEFAULT_ADAPTATION_GAIN, LAWS, ROBUST_TERMS, SUPERVISOR_MODES
from decm_mj.controllers.registry import (
    PREDICTORS,
    controller_help,
    controller_names,
    controllers_where,
)
from decm_mj.dynamics.catalog import DEFAULT_DISTURBANCE_NAME, DISTURBANCES
from decm_mj.dynamics.disturbance import DEFAULT_SIGN
from decm_mj.estimation import DEFAULT_EEB
from decm_mj.experiments.setting_groups import (
    CONTROLLER,
    OUTPUTS,
    ROBUSTNESS,
    RUN_GROUPS,
    SCENARIO,
    TIMING,
)
from decm_mj.experiments.setting_kinds import (
    Choice,
    Composite,
    FrozenOptions,
    Integer,
    Margin,
    NameOrPath,
    Number,
    Options,
    Part,
    Plugin,
    Preset,
    Setting,
    Sign,
    StateStd,
    plain,
    shown,
)
from decm_mj.learning import LEARNING_CASES
from decm_mj.params import ALL_TASKS, DEFAULT_MOTOR_TAU, DEFAULT_TIME_STEPS
from decm_mj.planning import REFERENCE_KINDS
from decm_mj.simulation.certificate import DEFAULT_FLOOR_M
from decm_mj.simulation.config import BACKENDS
from decm_mj.simulation.delay import ACTUATION_PRESETS, actuation_preset
from decm_mj.simulation.mjcf import PlantMismatch, check_motor_tau

_STEPS = DEFAULT_TIME_STEPS
_POSITIVE = Number(lo=0.0, lo_open=True)
_NONNEGATIVE = Number(lo=0.0)


def _nominal_or(**factors) -> PlantMismatch | None:
    mismatch = PlantMismatch(**factors)
    return None if mismatch.is_nominal else mismatch


_MISMATCH = Composite(PlantMismatch, (
    Part("mass", "--mass-scale", "plant mass / the controller's model mass, dimensionless"),
    Part("inertia", "--inertia-scale",
         "plant inertia / the controller's model inertia, dimensionless"),
    Part("arm", "--arm-scale",
         "plant arm length / the controller's model arm length, dimensionless"),
), _nominal_or)


def _actuation_values(name: str) -> dict:
    """The run settings an actuation preset sets (decm_mj.simulation.delay)."""
    preset = actuation_preset(name)
    return {"motor_tau": preset.motor_tau_s, "delay_ms": preset.delay_ms}


def _setting(default, **declaration):
    return field(default=default, metadata={"setting": Setting(**declaration)})


@dataclass(frozen=True)
class RunSettings:
    """Everything that defines one run (the flags of ``decm-mj run``); each field's
    declaration (help, unit, kind, glossary) is in its metadata, see :func:`declaration`.
    ``progress`` is not a run setting: it says whether the run shows a progress bar."""

    task: str = _setting(
        "task1", group=SCENARIO, unit="-", label="task", metavar="TASK|PATH",
        help="one of {choices}, the path of a TOML task file (docs/plugins.md) or a task "
             "plugin's name or module:attribute",
        kind=Plugin(lambda: tuple(ALL_TASKS), "task"),
        meaning="task: `task1..3`, `explore1..9`, the path of a TOML task file, or a task "
                "plugin ([plugins.md](plugins.md))")
    controller: str = _setting(
        controller_names()[0], group=CONTROLLER,
        unit="-", label="controller", metavar="NAME|MODULE:ATTR",
        help="{controllers}; or an installed plugin's name (decm-mj plugins) or "
             "module:attribute of a user's controller (docs/plugins.md)",
        kind=Plugin(controller_names, "controller"),
        meaning="`de-ccm` (the paper's method), `ccm`, `rccm`, `ad-ccm` (its baselines), "
                "`lqr` (a simple baseline: an LQR about hover tracking the plan, no metric, "
                "no energy, no disturbance compensation), or a plugin: an entry point's name "
                "or `module:attribute` ([plugins.md](plugins.md))")
    learning: str = _setting(
        LEARNING_CASES[0], group=SCENARIO, unit="-", label="learning", metavar="NAME|PATH",
        help="learned disturbance model: {choices} or the path of a learned-model file "
             "written by `decm-mj train --out`",
        kind=NameOrPath(lambda: LEARNING_CASES),
        meaning="learned model: `none`, `poor`, `moderate`, `good`, or the path given to "
                "`--learning` (a file written by `decm-mj train --out`)")
    delay_ms: float = _setting(
        0.0, group=ROBUSTNESS, help="input delay, ms", unit="ms", label="delay", metavar="MS",
        kind=_NONNEGATIVE, meaning="input delay between commanded and applied input")
    filter_kf: float | None = _setting(
        None, group=CONTROLLER, unit="rad/s", label="filter bandwidth k_f", metavar="K|none",
        help="bandwidth k_f of the estimate's low-pass filter k_f/(s + k_f), rad/s, or none",
        kind=Number(lo=0.0, lo_open=True, none=True), null="no filter", default_text="none",
        meaning="bandwidth k_f of the estimate filter k_f/(s + k_f)")
    eeb: float = _setting(
        DEFAULT_EEB, group=CONTROLLER, unit="N", label="EEB", metavar="N", kind=_NONNEGATIVE,
        help="de-ccm's estimation error bound (EEB) on its disturbance estimate, used after "
             "the first estimator period, N",
        meaning="estimation error bound in use after the first estimator period (`de-ccm`: "
                "`--eeb`; `rccm`: b_d = 3.536)")
    seed: int = _setting(
        0, group=ROBUSTNESS,
        help="random seed of --start-noise and measurement noise, integer", unit="-",
        label="seed", kind=Integer(),
        meaning="random seed (start noise, measurement noise)")
    start_noise: float = _setting(
        0.0, group=ROBUSTNESS, unit="m", label="start noise", metavar="M", kind=_NONNEGATIVE,
        summary_key="start_noise_m",
        help="half-width of the uniform perturbation of the start position, m",
        meaning="half-width of the uniform start perturbation of p_x, p_z")
    duration: float | None = _setting(
        None, group=SCENARIO, help="simulated time, s", unit="s", label="duration", metavar="S",
        kind=Number(lo=0.0, lo_open=True, none=True), default_text="the plan's arrival time",
        summary_key="requested_duration_s",
        meaning="duration asked for (`--duration`, else the plan's T_a)")
    sim_dt: float = _setting(
        _STEPS.sim_dt, group=TIMING, help="physics step, s", unit="s", label="sim_dt", metavar="S",
        kind=_POSITIVE, meaning="physics step")
    control_dt: float = _setting(
        _STEPS.control_dt, group=TIMING, unit="s", label="control_dt", metavar="S", kind=_POSITIVE,
        help="control period (zero-order hold), a multiple of --sim-dt, s",
        meaning="control period (zero-order hold)")
    estimator_dt: float = _setting(
        _STEPS.estimator_dt, group=TIMING,
        unit="s", label="estimator_dt", metavar="S", kind=_POSITIVE,
        help="estimator period T_s: de-ccm updates its disturbance estimate every T_s and "
             "holds it in between, a multiple of --control-dt, s",
        meaning="estimator period T_s")
    log_dt: float = _setting(
        _STEPS.log_dt, group=TIMING, unit="s", label="log_dt", metavar="S", kind=_POSITIVE,
        help="logging period of rollout.npz and the recording, a multiple of --control-dt, s",
        meaning="logging period of `rollout.npz`")
    margin: str | float = _setting(
        "body", group=SCENARIO,
        unit="- or m", label="margin", metavar="body|paper|M", kind=Margin(),
        help="planner clearance beyond each obstacle radius: body (the vehicle's extent plus "
             "a tube, 0.4018 m), paper (0.2 m) or a distance in m",
        meaning="obstacle clearance margin of the planner: `\"body\"`, `\"paper\"` or metres")
    disturbance_sign: float = _setting(
        DEFAULT_SIGN, group=SCENARIO,
        unit="-", label="disturbance sign", metavar="-1|1", kind=Sign(),
        null="a field other than `paper`",
        help="sign of the paper's disturbance field, dimensionless: -1 (the authors' code) "
             "or 1 (the paper's text)",
        meaning="sign s of the paper's field (-1: the authors' code, +1: the paper's text)")
    backend: str = _setting(
        BACKENDS[0], group=SCENARIO,
        help="mujoco (mj_step) or ode (RK4 on the analytic model)", unit="-",
        label="backend", kind=Choice(lambda: BACKENDS, "backend"),
        meaning="`mujoco` (`mj_step`) or `ode` (RK4 on the analytic model)")
    mismatch: PlantMismatch | None = _setting(  # noqa: RUF009 (a field() with metadata)
        None, group=ROBUSTNESS,
        help="plant scale factors", unit="-", label="mismatch", kind=_MISMATCH,
        summary_key="mismatch.mass, mismatch.inertia, mismatch.arm",
        meaning="plant scale factors (1.0 = nominal; `--mass-scale`, `--inertia-scale`, "
                "`--arm-scale`: the MJCF plant against the controller's nominal model)")
    measurement_noise: float | tuple[float, ...] | None = _setting(
        None, group=ROBUSTNESS,
        unit="state units", label="measurement noise", metavar="STD[,STD...]",
        kind=StateStd(), null="none", default_text="none",
        help="std of the Gaussian noise on the measured state: one value or 6 "
             "comma-separated, in state units (m, rad, m/s, rad/s), seeded by --seed",
        meaning="std of the Gaussian noise on the state the controller sees, 6 values")
    progress: bool = _setting(False, group=OUTPUTS, help="", unit="-", label="progress", kind=None,
                              output=True)
    adaptation_gain: float = _setting(
        DEFAULT_ADAPTATION_GAIN, group=CONTROLLER,
        help="Ad-CCM's Gamma (times I), dimensionless", unit="-",
        label="adaptation gain", metavar="G", kind=_POSITIVE,
        meaning="Ad-CCM's Gamma (times I)")
    metric: str = _setting(
        "own", group=CONTROLLER, unit="-", label="metric", metavar="NAME|PATH",
        kind=NameOrPath(lambda: tuple(METRIC_NAMES)),
        help="contraction metric: own (the project's synthesized metric), authors (the paper "
             "authors' published metric) or the path of a metric file written by "
             "`decm-mj synth-ccm`",
        meaning="contraction metric: `own` (`decm_mj/data/metric.npz`, the default), "
                "`authors` (`decm_mj/data/metric_authors.npz`, see "
                "[authors-metric.md](authors-metric.md)), or the path given to `--metric` "
                "(a file written by `decm-mj synth-ccm`)")
    law: str = _setting(
        LAWS[0], group=CONTROLLER, unit="-", label="law", metavar="min-norm|cancel",
        kind=Choice(lambda: LAWS, "control law"),
        help="control law of the contraction controllers, how their input meets the robust "
             "Riemann energy (RRE) condition: min-norm (the paper's smallest correction) or "
             "cancel (docs/control-laws.md)",
        meaning="control law of the contraction controllers (`--law`): `min-norm` (the "
                "paper's eq:qp, default) or `cancel` (docs/control-laws.md)")
    robust_term: str = _setting(
        ROBUST_TERMS[0], group=CONTROLLER, unit="-", label="robust term",
        metavar="paper|boundary-layer",
        kind=Choice(lambda: ROBUST_TERMS, "robust term"),
        help="the law's robust term, the norm of phi1 times the EEB: the paper's "
             "(discontinuous at x = x*) or a boundary layer whose width the certificate floor "
             "covers (docs/control-laws.md)",
        meaning="the robust term of the contraction laws (`--robust-term`): `paper` (the norm "
                "of phi1 times the EEB, default) or `boundary-layer` (continuous; its width "
                "derived from the certificate floor, docs/control-laws.md)")
    motor_tau: float = _setting(
        DEFAULT_MOTOR_TAU, group=ROBUSTNESS,
        help="first-order thrust lag of each rotor, s", unit="s",
        label="motor_tau", metavar="S", kind=Number(lo=0.0, owner=check_motor_tau),
        default_text="0 = ideal thrust", summary_key="motor_tau_s",
        meaning="the rotors' first-order thrust lag (`--motor-tau`; 0 = ideal thrust). "
                "Modelled in MuJoCo: general actuators with `dyntype=\"filterexact\"`, "
                "`actearly` true (the force of a step uses the activation after that step's "
                "update), thrust state starting at the hover thrust m g / 2; the ODE backend "
                "applies the same filter")
    disturbance_scale: float = _setting(
        1.0, group=ROBUSTNESS,
        help="factor on the disturbance field (matched and body parts), dimensionless",
        unit="-", label="disturbance scale", metavar="F", kind=_POSITIVE,
        meaning="factor on the disturbance field, matched and body parts "
                "(`--disturbance-scale`, > 0)")
    state_margin: float = _setting(
        0.0, group=SCENARIO,
        unit="-", label="state margin", metavar="F", kind=Number(lo=0.0, hi=0.5),
        help="shrink the planner's state bounds X (the set the metric is certified on) by "
             "this share of each interval (phi, v_x, v_z, phidot), dimensionless; 0 = the "
             "paper's plans",
        meaning="share of each interval of phi, v_x, v_z, phidot by which the planner's "
                "state bounds X are shrunk (`--state-margin`; 0 = the paper's plans)")
    reference: str = _setting(
        REFERENCE_KINDS[0], group=SCENARIO, unit="-", label="reference",
        metavar="consistent|plan",
        kind=Choice(lambda: REFERENCE_KINDS, "reference"),
        help="what the controller tracks: consistent (the plan re-integrated once on the "
             "controller's model, a trajectory of it; docs/planner.md) or plan (the "
             "collocation interpolant, held at the goal)",
        meaning="the reference flown (`--reference`): `consistent` (the plan re-integrated "
                "on the controller's model under the hover LQR, a trajectory of the model; "
                "see `consistent_reference` and [planner.md](planner.md)) or `plan` (the "
                "collocation interpolant, held at the goal with the equilibrium input)")
    certificate_floor_m: float = _setting(
        DEFAULT_FLOOR_M, group=CONTROLLER, unit="m", label="certificate floor", metavar="M",
        kind=Number(lo=0.0),
        help="floor of the certificate's energy-decay check, as a position offset at hover, "
             "m (the energy of that offset is added to the decayed bound)",
        meaning="the certificate's energy floor as a position offset at hover "
                "(`--certificate-floor-m`; see *The certificate*)",
        summary_key="certificate.conclusion.floor_m")
    predictor: str = _setting(
        PREDICTORS[0], group=CONTROLLER,
        unit="-", label="predictor", kind=Choice(lambda: PREDICTORS,
                                                                "predictor"),
        help="delay compensation of the contraction controllers: none, or model (predict "
             "the state at the delayed command's arrival with the controller's model)",
        meaning="delay compensation of the contraction controllers (`--predictor`): "
                "`none` or `model`")
    assumed_delay_ms: float | None = _setting(
        None, group=CONTROLLER, unit="ms", label="assumed delay", metavar="MS|none",
        kind=Number(lo=0.0, none=True), default_text="none = --delay-ms",
        null="`predictor` is `none`",
        help="input delay the predictor compensates, ms, or none (the plant's --delay-ms)",
        meaning="input delay the predictor compensates (`--assumed-delay-ms`, default the "
                "plant's `delay_ms`)")

    assumed_motor_tau: float = _setting(
        DEFAULT_MOTOR_TAU, group=CONTROLLER, unit="s", label="assumed motor tau", metavar="S",
        kind=Number(lo=0.0), default_text="0 = none", summary_key="assumed_motor_tau_s",
        null="`predictor` is `none`",
        help="the motor lag the predictor models (needs --predictor model), s",
        meaning="the rotors' first-order lag the predictor models (`--assumed-motor-tau`; "
                "0 = none)")
    actuation: str | None = _setting(
        None, group=ROBUSTNESS, unit="-", label="actuation", metavar="PRESET|none",
        kind=Preset(lambda: tuple(ACTUATION_PRESETS), _actuation_values,
                    ("motor_tau", "delay_ms"), "actuation preset"),
        default_text="none",
        null="no preset",
        help="a named actuation preset that sets --motor-tau and --delay-ms: slow-motors "
             "(72 ms motor lag, 20 ms input latency), or none",
        meaning="the actuation preset that set `motor_tau_s` and `delay_ms` "
                "(`--actuation`; docs/control-laws.md)")
    controller_options: Mapping[str, Any] = _setting(
        FrozenOptions(), group=CONTROLLER,
        unit="-", label="controller options", metavar="KEY=VALUE",
        kind=Options(), default_text="none", summary_key="controller_options",
        help="an option of a plugin controller's factory (repeatable; VALUE a TOML value "
             "or a string), in its context's options",
        meaning="the options of a plugin controller's factory (`--controller-option "
                "KEY=VALUE`, a SPEC's `controller_options` table); `{}` for none")
    supervisor: str = _setting(
        SUPERVISOR_MODES[0], group=CONTROLLER, unit="-", label="supervisor", metavar="off|on",
        kind=Choice(lambda: SUPERVISOR_MODES, "supervisor mode"),
        help="runtime assurance: on flies the controller inside a supervisor that hands the "
             "vehicle to a recovery controller where the metric's guarantees run out and "
             "back when they hold again (docs/control-laws.md)",
        summary_key="supervisor.mode",
        meaning="runtime assurance (`--supervisor`): `off` (default) or `on`, the controller "
                "inside the supervisor of *Runtime assurance* in "
                "[control-laws.md](control-laws.md) (its switches: the rest of the "
                "`supervisor` block)")
    disturbance: str = _setting(
        DEFAULT_DISTURBANCE_NAME, group=SCENARIO,
        unit="-", label="disturbance", metavar="NAME|MODULE:ATTR",
        summary_key="disturbance_name",
        kind=Plugin(lambda: DISTURBANCES.builtin_names, "disturbance"),
        help="the disturbance field: {choices}, an installed plugin's name or "
             "module:attribute (docs/plugins.md)",
        meaning="the disturbance field (`--disturbance`): `paper` (the paper's matched "
                "field), `none`, `gust` (a seeded Dryden gust force on the airframe), `push` "
                "(a force pulse, body or matched), `constant`, or a plugin")
    disturbance_options: Mapping[str, Any] = _setting(
        FrozenOptions(), group=SCENARIO, unit="-", label="disturbance options", metavar="KEY=VALUE",
        kind=Options(), default_text="none",
        help="an option of the disturbance field's factory (repeatable; VALUE a TOML value "
             "or a string), e.g. sigma=0.5",
        meaning="the options of the disturbance field's factory (`--disturbance-option "
                "KEY=VALUE`, a SPEC's `disturbance_options` table); `{}` for none")

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            s = f.metadata["setting"]
            if s.kind is not None:
                # numpy scalars as plain Python numbers: equal values, plain in messages
                # and in JSON; ValueError naming a bad value
                object.__setattr__(self, f.name, s.kind.check(getattr(self, f.name),
                                                              s.label))
        self._expand_presets()

    def _expand_presets(self) -> None:
        """Set the fields a preset expands to; a preset given with a non-default value of one
        of them is refused (ValueError naming both)."""
        for f in dataclasses.fields(self):
            kind, value = f.metadata["setting"].kind, getattr(self, f.name)
            if not isinstance(kind, Preset) or value is None:
                continue
            fields = RunSettings.__dataclass_fields__
            for name, preset_value in kind.values(value).items():
                current = getattr(self, name)
                if current != fields[name].default and current != preset_value:
                    raise ValueError(
                        f"{flag(f.name)} {value} sets "
                        f"{' and '.join(flag(n) for n in kind.expands)}; give either the "
                        f"preset or those flags (got {flag(name)} {plain(current)})")
                object.__setattr__(self, name, preset_value)

    def to_dict(self) -> dict:
        """Every field as plain data (a composite value as a dict of its fields); the
        inverse is :meth:`from_dict`."""
        d = asdict(self)
        d["mismatch"] = None if self.mismatch is None else asdict(self.mismatch)
        return d

    @classmethod
    def from_dict(cls, data: Mapping, *, where: str = "") -> RunSettings:
        """RunSettings from plain data (:meth:`to_dict`, a SPEC's values, a stored
        ``settings`` block), each value read by its setting's kind (``"none"`` for None, a
        table for a composite); ValueError naming an unknown key or a bad value
        (``where`` prefixes the message)."""
        fields = cls.__dataclass_fields__
        prefix = f"{where}: " if where else ""
        kw = {}
        for key, value in data.items():
            if key not in fields:
                raise ValueError(f"{prefix}unknown setting {key!r}; valid: "
                                 f"{', '.join(sorted(setting_names()))}")
            kind = declaration(key).kind
            kw[key] = value if kind is None else read_value(key, value, where)
        return cls(**kw)

    def assumed_delay_in_effect_ms(self) -> float | None:
        """The delay (ms) the predictor compensates (``assumed_delay_ms``, default the
        plant's ``delay_ms``); None without a predictor."""
        if self.predictor == "none":
            return None
        return self.delay_ms if self.assumed_delay_ms is None else self.assumed_delay_ms

    def assumed_delay(self) -> float | None:
        """The delay (s) the predictor compensates; None without a predictor."""
        ms = self.assumed_delay_in_effect_ms()
        return None if ms is None else ms * 1e-3

    @property
    def predictor_delay_s(self) -> float:
        """The delay (s) the predictor compensates, 0 without a predictor."""
        return self.assumed_delay() or 0.0

    def builder_options(self) -> dict:
        """The extra keyword arguments of the controller's builder (only set ones)."""
        if self.predictor == "none":
            return {}
        options = {"predictor": self.predictor, "assumed_delay": self.assumed_delay()}
        if self.assumed_motor_tau:
            options["assumed_motor_tau"] = self.assumed_motor_tau
        return options


def declaration(name: str) -> Setting:
    """The declaration of RunSettings field ``name``."""
    return RunSettings.__dataclass_fields__[name].metadata["setting"]


def read_value(name: str, value, where: str = ""):
    """A plain value (TOML, JSON) of run setting ``name`` as RunSettings stores it, by the
    setting's kind; ValueError naming the setting (``where`` prefixes the message)."""
    kind = declaration(name).kind
    try:
        return kind.from_value(value, name)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}" if where else str(exc)) from None


def setting_names(*, output: bool = False) -> tuple[str, ...]:
    """The names of the run settings in field order (``output=True``: the output ones)."""
    return tuple(f.name for f in dataclasses.fields(RunSettings)
                 if f.metadata["setting"].output == output)


def flag(name: str) -> str:
    """The command-line flag of a (non-composite) run setting (an options table: its
    singular, ``--controller-option KEY=VALUE``)."""
    if isinstance(declaration(name).kind, Options):
        name = name.removesuffix("s")
    return "--" + name.replace("_", "-")


def setting_flags(name: str) -> tuple[str, ...]:
    """The flags that set run setting ``name`` (several for a composite one)."""
    kind = declaration(name).kind
    if isinstance(kind, Composite):
        return tuple(part.flag for part in kind.parts)
    return (flag(name),)


def argument_type(kind, flag_: str):
    """An argparse type from a kind (:mod:`decm_mj.experiments.setting_kinds`): its
    ValueError becomes argparse's one-line error; every numeric flag of the command line
    parses through one."""
    def parse(text: str):
        try:
            return kind.parse(text, flag_)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    parse.numeric = kind.numeric  # tested: every numeric flag's help states a unit
    return parse


def _help(name: str, setting: Setting, default) -> str:
    kind = setting.kind
    names = kind.choices() if hasattr(kind, "choices") else None
    if names is None and hasattr(kind, "names"):
        names = kind.names()
    text = setting.help.format(choices=", ".join(names or ()), controllers=controller_help())
    text_default = setting.default_text if setting.default_text is not None else shown(default)
    return f"{text} (default: {text_default})"


def add_setting_argument(parser: argparse.ArgumentParser, name: str, *,
                         help: str | None = None) -> None:
    """The flag(s) of run setting ``name`` (a composite setting: one flag per part), from
    its declaration; ``help`` replaces the declared help text (another command's words,
    same kind, default and choices)."""
    setting, default = declaration(name), RunSettings.__dataclass_fields__[name].default
    if help is not None:
        setting = dataclasses.replace(setting, help=help)
    kind = setting.kind
    if isinstance(kind, Composite):
        for part in kind.parts:
            parser.add_argument(part.flag, type=argument_type(part.kind, part.flag),
                                default=part.default, metavar=part.metavar,
                                help=f"{part.help} (default: {shown(part.default)})")
        return
    options = dict(dest=name, default=default, metavar=setting.metavar,
                   help=_help(name, setting, default))
    if isinstance(kind, Choice) and kind.listed:
        options["choices"] = kind.choices()
    elif isinstance(kind, Options):  # KEY=VALUE, repeatable
        options.update(action="append", default=None, type=argument_type(kind, flag(name)))
    else:
        options["type"] = argument_type(kind, flag(name))
    parser.add_argument(flag(name), **options)


def add_setting_arguments(parser: argparse.ArgumentParser) -> dict:
    """One flag per run setting, generated from the declarations (the flags of
    ``decm-mj run`` without its output flags), each in the argument group its declaration
    names (:data:`RUN_GROUPS`, in that order); returns {group name: argparse group}."""
    groups = {name: parser.add_argument_group(name, description)
              for name, description in RUN_GROUPS.items()}
    for name in setting_names():
        group = declaration(name).group
        if group not in groups:
            raise ValueError(f"run setting {name!r} declares help group {group!r}; valid: "
                             f"{', '.join(RUN_GROUPS)}")
        add_setting_argument(groups[group], name)
    return groups


def settings_from_namespace(args: argparse.Namespace, **extra) -> RunSettings:
    """RunSettings from the flags of :func:`add_setting_arguments` (plus ``extra`` fields,
    e.g. ``progress``); ValueError naming a bad value."""
    kw = {}
    for name in setting_names():
        kind = declaration(name).kind
        if isinstance(kind, Composite):
            kw[name] = kind.build(**{part.field: getattr(args, part.flag[2:].replace("-", "_"))
                                     for part in kind.parts})
        else:
            kw[name] = getattr(args, name)
    return RunSettings(**kw, **extra)


def glossary_rows() -> list[str]:
    """The rows of the run settings in the summary.json glossary of docs/run-contract.md
    (``| field | unit | meaning | null / notes |``); a setting that applies to some
    controllers only is null for the others (from the controllers' declarations)."""
    rows = []
    for name in setting_names():
        s = declaration(name)
        keys = s.summary_key or name
        field_cell = ", ".join(f"`{k.strip()}`" for k in keys.split(","))
        others = [c for c in controller_names() if c not in controllers_where(name)]
        nulls = [s.null] if s.null else []
        if others:
            nulls.append("a controller it does not apply to ("
                         + ", ".join(f"`{c}`" for c in others) + ")")
        note = f"null: {', or '.join(nulls)}" if nulls else ""
        rows.append(f"| {field_cell} | {s.unit} | {s.meaning} | {note} |".replace("|  |", "| |"))
    return rows


__all__ = ["RUN_GROUPS", "RunSettings", "add_setting_argument", "add_setting_arguments",
           "argument_type", "declaration", "flag", "glossary_rows", "read_value", "setting_flags",
           "setting_names", "settings_from_namespace"]
