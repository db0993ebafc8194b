"""``decm-mj synth-ccm``: synthesize, verify and store the contraction metric
(:func:`decm_mj.ccm.build.synth_ccm`).

The metric is written to ``--out`` (default ``metric.npz`` in the user cache,
:func:`decm_mj.fileio.user_cache_dir`); the shipped ``decm_mj/data/metric.npz`` is never
touched unless a developer passes ``--to-package``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from decm_mj.ccm.names import (
    DEFAULT_METRIC_PATH,
    FEATURE_KINDS,
    GRID_DEFAULTS,
    METHODS,
    SOS_DEFAULTS,
)
from decm_mj.fileio import user_cache_dir

#: The flag of each synth_ccm keyword an error may tell the user to change.
FLAG_OF = {"rate": "--rate", "degree": "--degree", "margin": "--margin",
           "max_margin": "--max-margin", "tolerance": "--tolerance",
           "max_condition_number": "--max-condition-number",
           "smooth_condition_number": "--smooth-to", "rate_margin": "--rate-margin",
           "grid": "--grid"}


def default_out() -> Path:
    """``metric.npz`` in the user cache."""
    return user_cache_dir("metric.npz")


def add_arguments(parser) -> None:
    """Add the ``synth-ccm`` options to an argparse (sub)parser."""
    parser.add_argument("--out", default=None, metavar="PATH.npz",
                        help="artifact path (default: metric.npz in the user cache, "
                             "$DECM_MJ_CACHE_DIR or ~/.cache/decm-mj)")
    parser.add_argument("--to-package", action="store_true",
                        help="developer only: replace the shipped metric "
                             "decm_mj/data/metric.npz (changes every later flight)")
    parser.add_argument("--method", choices=METHODS, default="sos",
                        help="sos (certified) or grid (gridded LMIs, fast) (default: sos)")
    parser.add_argument("--rate", type=float, default=0.8,
                        help="contraction rate lambda, 1/s (default: 0.8)")
    parser.add_argument("--features", choices=sorted(FEATURE_KINDS), default="trig",
                        help="feature basis (default: trig)")
    parser.add_argument("--degree", type=int, default=None,
                        help="total feature degree, count (default: trig 2, poly 4)")
    parser.add_argument("--w-lower", type=float, default=0.01,
                        help="fixed lower bound of W, dimensionless (default: 0.01)")
    parser.add_argument("--grid", type=int, nargs=2, default=(15, 15),
                        metavar=("N_PHI", "N_VX"),
                        help="grid method only: grid points, count (default: 15 15)")
    parser.add_argument("--rate-margin", type=float, default=0.005,
                        help="grid method only: design-rate excess, 1/s (default: 0.005)")
    parser.add_argument("--smooth-to", type=float, default=None, metavar="COND",
                        help="sos only: flatten the metric within this condition number, "
                             "dimensionless (default: no smoothing)")
    parser.add_argument("--max-condition-number", type=float,
                        default=SOS_DEFAULTS.max_condition_number, metavar="COND",
                        help="cap on w_upper / w_lower that keeps the program bounded, "
                             "dimensionless (default: "
                             f"{SOS_DEFAULTS.max_condition_number:g})")
    parser.add_argument("--margin", type=float, default=SOS_DEFAULTS.margin, metavar="M",
                        help="the program imposes -C >= M I: room for the solver's errors, "
                             "which the a posteriori certificate must stay below, 1/s "
                             f"(default: {SOS_DEFAULTS.margin:g})")
    parser.add_argument("--max-margin", type=float, default=None, metavar="M",
                        help="sos only: largest margin a stage is re-solved with when its "
                             "certificate fails at a smaller one (3 x the error found), 1/s "
                             f"(default: {SOS_DEFAULTS.max_margin:g}, or --margin if larger)")
    parser.add_argument("--tolerance", type=float, default=None, metavar="TOL",
                        help="Clarabel's gap and feasibility tolerance, dimensionless "
                             f"(default: {SOS_DEFAULTS.tolerance:g} for sos, "
                             f"{GRID_DEFAULTS.tolerance:g} for grid)")


def describe(exc: Exception) -> str:
    """The error's message with the flags of the settings it tells the user to change."""
    if hasattr(exc, "describe"):
        return exc.describe(lambda setting: FLAG_OF.get(setting, setting))
    return str(exc)


def attempts_text(certificate: dict) -> str:
    """One line on the solves behind a certificate: per solve its margin and the error bound
    of the solver's Gram matrices (and after refinement, when the check needed it)."""
    stages = [("", certificate["attempts"])]
    if certificate.get("stage1_attempts"):
        stages = [("stage 1 ", certificate["stage1_attempts"]),
                  ("smoothing ", certificate["attempts"])]
    parts = []
    for label, attempts in stages:
        for a in attempts:
            text = f"{label}margin {a['margin']:.1e}: error {a['solver_error_bound']:.2e}"
            if a["refined"]:
                text += f", refined {a['error_bound']:.2e}"
            parts.append(text)
    return "; ".join(parts)


def out_path(args) -> Path:
    """The artifact path of the parsed arguments (ValueError for --out with --to-package)."""
    if args.to_package and args.out is not None:
        raise ValueError("give either --out or --to-package, not both")
    if args.to_package:
        return DEFAULT_METRIC_PATH
    return Path(args.out) if args.out is not None else default_out()


def run(args) -> int:
    """Run ``synth-ccm`` from parsed arguments; print a summary; return the exit status."""
    from decm_mj.ccm.build import synth_ccm
    from decm_mj.ccm.problem import SynthesisError, SynthesisInfeasibleError
    from decm_mj.experiments.outputs import check_output_file

    path = check_output_file(out_path(args), "--out", suffix=".npz")
    try:
        report = synth_ccm(path, method=args.method, rate=args.rate,
                           features=args.features, degree=args.degree, w_lower=args.w_lower,
                           margin=args.margin, max_margin=args.max_margin,
                           tolerance=args.tolerance,
                           max_condition_number=args.max_condition_number,
                           grid=tuple(args.grid), rate_margin=args.rate_margin,
                           smooth_condition_number=args.smooth_to)
    except SynthesisInfeasibleError as exc:  # the request: exit 2, as for bad input
        print(f"decm-mj synth-ccm: error: {describe(exc)}", file=sys.stderr)
        return 2
    except SynthesisError as exc:
        print(f"decm-mj synth-ccm: {describe(exc)}", file=sys.stderr)
        return 1
    ver = report["verification"]
    print(f"wrote {report['path']}: {report['method']} {report['features']} degree "
          f"{report['degree']}, rate {report['rate']:g}, condition number "
          f"{report['condition_number']:.2f} (solve {report['synthesis']['solve_time_s']:.1f} s)")
    cert = report["synthesis"].get("certificate")
    if cert is not None:
        print(f"certificate: -C >= {cert['condition_slack']:.3e} I proved (margin "
              f"{cert['margin']:.3e} 1/s, error bound {cert['condition_error_bound']:.3e}); "
              f"{attempts_text(cert)}")
    print(f"verification: certified rate {ver['certified_rate']:.6f}, max eig C / ||W|| "
          f"{ver['max_eig_C_relative']:.2e}, alpha_1 {ver['alpha_1']:.4f}, alpha_2 "
          f"{ver['alpha_2']:.3f}, overshoot {ver['overshoot']:.3f}")
    if not args.to_package:
        print("the shipped metric is unchanged; load this one with "
              f"decm_mj.load_metric({str(path)!r})")
    return 0
