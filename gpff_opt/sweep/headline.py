"""The headline figures of one run's report: the numbers and checks a sweep tabulates.

Per catalogue problem: ``metrics`` (numbers whose distribution over seeds the sweep reports),
``checks`` (booleans whose share the sweep reports) and ``theta`` (the learned parameters, kept
in ``sweep.json`` so that runs can be compared bit for bit). A problem module may define its own
``sweep_headline(report) -> {"metrics": {...}, "checks": {...}, "theta": ...}``; a problem known
to neither falls back to the scalars of its report's ``"checks"``.
"""

from __future__ import annotations

import math
from typing import Any, Callable

__all__ = ["HEADLINES", "headline", "metric_names"]


def _num(x: Any) -> float | None:
    if x is None or isinstance(x, bool):
        return None
    v = float(x)
    return v if math.isfinite(v) else None


def _wire_bonder(r: dict) -> dict:
    c = r["checks"]
    y1 = c["gp_over_local_y1_interpolation"]
    return {"metrics": {"max_gp_over_local": _num(c["max_gp_over_local"]),
                        "max_gp_over_local_y1": _num(max(y1)) if y1 else None,
                        "pitch_rel_error": _num(r.get("pitch_rel_error"))},
            # "within 10 % of local ILCBF" (y1, every interpolation test position) is the paper's Fig. 9 claim
            "checks": {"gp_within_10pct_of_local_y1": bool(c["gp_within_10pct_of_local_y1"]),
                       "y2_within_15pct": bool(c["y2_within_15pct"]),
                       "center_ge_2x_gp_y1_where_ripple_differs": bool(c["center_ge_2x_gp_y1_where_ripple_differs"])},
            "theta": {"center": r["theta_center"],
                      "gp": [t["theta"]["gp"] for t in r["test_positions"]],
                      "local": [t["theta"]["local"] for t in r["test_positions"]]}}


def _example1(r: dict) -> dict:
    rel = _num(r["rms_error_inside_relative"])
    # Example 1 states no pass/fail relation; the sweep's check: posterior mean within 2 % RMS of m̄
    return {"metrics": {"rms_error_inside_relative": rel, "band_coverage_inside": _num(r["band_coverage_inside"])},
            "checks": {"rms_within_2pct": rel is not None and rel <= 0.02},
            "theta": r["training_theta"]}


def _mass_damper(r: dict) -> dict:
    err = max(float(v) for v in r["theta_rel_error"])
    return {"metrics": {"theta_rel_error_max": _num(err), "final_error_2norm": _num(r["runs"][0]["error_2norm"][-1])},
            "checks": {"theta_within_1pct": err <= 0.01},
            "theta": r["theta_final"]}


def _flexible_stage(r: dict) -> dict:
    by = {c["design"]: c for c in r["cases"]}
    return {"metrics": {f"{d.replace(' ', '_')}_max_gp_over_local": _num(c["max_gp_over_local"]) for d, c in by.items()},
            "checks": {k: bool(v) for k, v in r["checks"].items()},
            "theta": None}


def _generic(r: dict) -> dict:
    c = r.get("checks") or {}
    return {"metrics": {k: _num(v) for k, v in c.items() if isinstance(v, (int, float)) and not isinstance(v, bool)},
            "checks": {k: v for k, v in c.items() if isinstance(v, bool)}, "theta": None}


#: Problem name → headline extractor.
HEADLINES: dict[str, Callable[[dict], dict]] = {
    "wire-bonder": _wire_bonder, "example1": _example1, "mass-damper": _mass_damper,
    "flexible-stage": _flexible_stage,
}


def headline(problem: str, report: dict, module: Any = None) -> dict:
    """``{"metrics": {name: float | None}, "checks": {name: bool}, "theta": …}`` of one run.

    Parameters
    ----------
    problem : str
        Catalogue name.
    report : dict
        The run's report (JSON-compatible, as written to ``report.json``).
    module : module, optional
        The problem's module; its ``sweep_headline(report)`` is used when it has one.
    """
    fn = getattr(module, "sweep_headline", None) or HEADLINES.get(problem, _generic)
    out = fn(report)
    return {"metrics": dict(out.get("metrics", {})), "checks": {k: bool(v) for k, v in out.get("checks", {}).items()},
            "theta": out.get("theta")}


def metric_names(records: list) -> tuple[list, list]:
    """Metric and check names over ``records`` in first-seen order."""
    metrics: dict = {}
    checks: dict = {}
    for r in records:
        metrics.update(dict.fromkeys(r.get("metrics") or {}))
        checks.update(dict.fromkeys(r.get("checks") or {}))
    return list(metrics), list(checks)
