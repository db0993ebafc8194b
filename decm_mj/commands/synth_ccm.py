"""``decm-mj synth-ccm``: synthesize, verify and store the contraction metric
(:func:`decm_mj.ccm.build.synth_ccm`)."""

from __future__ import annotations

from decm_mj.ccm.build import METHODS, synth_ccm
from decm_mj.ccm.metric import DEFAULT_METRIC_PATH, FEATURE_KINDS
from decm_mj.ccm.problem import SynthesisError


def add_arguments(parser) -> None:
    """Add the ``synth-ccm`` options to an argparse (sub)parser."""
    parser.add_argument("--out", default=str(DEFAULT_METRIC_PATH),
                        help="artifact path (.npz); default: the packaged metric")
    parser.add_argument("--method", choices=METHODS, default="sos")
    parser.add_argument("--rate", type=float, default=0.8, help="contraction rate lambda (1/s)")
    parser.add_argument("--features", choices=sorted(FEATURE_KINDS), default="trig")
    parser.add_argument("--degree", type=int, default=None,
                        help="total feature degree (default: trig 2, poly 4)")
    parser.add_argument("--w-lower", type=float, default=0.01)
    parser.add_argument("--grid", type=int, nargs=2, default=(15, 15),
                        metavar=("N_PHI", "N_VX"), help="grid method only")
    parser.add_argument("--rate-margin", type=float, default=0.005, help="grid method only")
    parser.add_argument("--smooth-to", type=float, default=None, metavar="COND",
                        help="sos only: flatten the metric within this condition number")


def run(args) -> int:
    """Run ``synth-ccm`` from parsed arguments; print a summary; return the exit status."""
    try:
        report = synth_ccm(args.out, method=args.method, rate=args.rate,
                           features=args.features, degree=args.degree, w_lower=args.w_lower,
                           grid=tuple(args.grid), rate_margin=args.rate_margin,
                           smooth_condition_number=args.smooth_to)
    except (ValueError, SynthesisError) as exc:
        print(f"synth-ccm: {exc}")
        return 1
    ver = report["verification"]
    print(f"wrote {report['path']}: {report['method']} {report['features']} degree "
          f"{report['degree']}, rate {report['rate']:g}, condition number "
          f"{report['condition_number']:.2f} (solve {report['synthesis']['solve_time_s']:.1f} s)")
    print(f"verification: certified rate {ver['certified_rate']:.6f}, max eig C / ||W|| "
          f"{ver['max_eig_C_relative']:.2e}, alpha_1 {ver['alpha_1']:.4f}, alpha_2 "
          f"{ver['alpha_2']:.3f}, overshoot {ver['overshoot']:.3f}")
    return 0
