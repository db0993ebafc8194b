"""What ``decm-mj run`` prints: one line that reads as the flight's verdict, then the details
(docs/run-contract.md, *What the terminal shows*).

The first line, fields separated by two spaces::

    ok  task1  de-ccm/cancel  final 0.18 mm  after 4 s 47.1 mm  J 187.4  certificate held

status; task; controller (and its law, for the contraction controllers); the final position
error; the largest position error after 4 s; the cost J; the certificate's verdict: ``held``,
or its reason code (``conclusion_violated``, ``unmodelled_delay``, ...); at the end, when a
runtime-assurance supervisor's recovery flew part of the flight, ``recovered`` (the primary
flies again at the end) or ``under recovery`` (the recovery flew the last sample). Lengths
are in mm below 1 m and in m from 1 m on, each with 3 significant digits; J with one decimal;
a quantity that does not apply reads ``n/a``.
"""

from __future__ import annotations

import math


def length(value) -> str:
    """A length in m as text: "0.18 mm", "47.1 mm", "1.19 m", "n/a"."""
    if value is None or not isinstance(value, (int, float)) or not math.isfinite(value):
        return "n/a"
    if abs(value) < 1.0:
        return f"{_sig(value * 1e3)} mm"
    return f"{_sig(value)} m"


def share(value) -> str:
    """A share in [0, 1] as a percentage, "99.9 %"."""
    if value is None or not math.isfinite(value):
        return "n/a"
    return f"{100.0 * value:.3g} %"


def _sig(v: float, digits: int = 3) -> str:
    """v with ``digits`` significant digits, never in exponent form."""
    if v == 0:
        return "0"
    decimals = max(0, digits - 1 - math.floor(math.log10(abs(v))))
    return f"{v:.{decimals}f}"


def certificate_word(summary: dict) -> str:
    """``held``, or the certificate's reason code (``n/a`` without a certificate)."""
    block = summary.get("certificate") or {}
    if block.get("held") is True:
        return "held"
    return str(block.get("reason_code") or "n/a")


def recovery_word(summary: dict) -> str | None:
    """``recovered`` when the supervisor's recovery took over and handed back for good (the
    ``supervisor`` block's ``recovered``), ``under recovery`` when the recovery flew the last
    sample (``under_recovery_at_end``), None when it never took over or no supervisor flew."""
    block = summary.get("supervisor")
    if not isinstance(block, dict) or not block.get("takeovers"):
        return None
    if block.get("recovered"):
        return "recovered"
    return "under recovery" if block.get("under_recovery_at_end") else None


def summary_line(summary: dict) -> str:
    """The first line of ``decm-mj run``'s output (module docstring)."""
    controller = str(summary.get("controller"))
    if summary.get("law"):
        controller += f"/{summary['law']}"
    cost = summary.get("cost_J")
    parts = [str(summary.get("status")), str(summary.get("task")), controller,
             f"final {length(summary.get('final_position_error_m'))}",
             f"after 4 s {length(summary.get('max_position_error_after_4s_m'))}",
             "J n/a" if cost is None else f"J {cost:.1f}",
             f"certificate {certificate_word(summary)}"]
    word = recovery_word(summary)
    if word:
        parts.append(word)
    return "  ".join(parts)


#: The details printed under the first line: (label, summary key, how it is shown).
DETAILS = (
    ("plan cost J", "plan_cost_J", lambda v: f"{v:.1f}"),
    ("min clearance", "min_clearance_m", length),
    ("collided", "collided", str),
    ("max error after 1 s", "max_position_error_after_1s_m", length),
    ("energy bound ratio max", "energy_bound_ratio_max", lambda v: f"{v:.3g}"),
    ("saturated samples", "saturated_samples", str),
    ("guard-clipped samples", "guard_clipped_samples", str),
    ("geodesic failures", "geodesic_failures", str),
    ("wall time", "wall_time_s", lambda v: f"{v:.2f} s"),
    ("real-time factor", "realtime_factor", lambda v: f"{v:.3g}"),
)


def detail_lines(summary: dict) -> list[str]:
    """The lines under the first: the details of :data:`DETAILS` present in the summary,
    the certificate's sentence and the share of samples its hypotheses held on, and why a
    flight ended early."""
    out = []
    for label, key, show in DETAILS:
        if key in summary:
            value = summary[key]
            out.append(f"  {label:24s} {'n/a' if value is None else show(value)}")
    block = summary.get("certificate") or {}
    if block:
        out.append(f"  {'certificate':24s} {block.get('reason')}")
        out.append(f"  {'':24s} hypotheses held on {share(block.get('applicable_fraction'))} "
                   "of the samples")
    warmup = summary.get("hot_path_warmup_s")
    if warmup is not None and warmup >= 1.0:
        out.append(f"  {'hot path compilation':24s} {warmup:.1f} s (not in the wall time)")
    if summary.get("status") not in ("ok", "interrupted"):
        out.append(f"  {'reason':24s} {summary.get('reason')}")
    return out


__all__ = ["DETAILS", "certificate_word", "detail_lines", "length", "recovery_word", "share",
           "summary_line"]
