"""A sweep's summary: per parameter combination, the distribution of every headline figure
(median, 10 % and 90 % quantiles) and the share of runs meeting each check; box/strip figures."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["cell_label", "summarise", "markdown", "figures"]


def cell_label(params: dict) -> str:
    """``"key=value, key=value"`` (``"all runs"`` for a sweep over seeds only)."""
    return ", ".join(f"{k}={v}" for k, v in params.items()) or "all runs"


def summarise(cells: list, records: list, metrics: list, checks: list) -> list[dict]:
    """One entry per cell: task counts, per metric ``{n, median, p10, p90}`` over the runs that
    finished (quantiles by linear interpolation, numpy's default), per check the share of
    finished runs meeting it (None without finished runs)."""
    out = []
    for cell in cells:
        rs = [r for r in records if r["params"] == cell]
        ok = [r for r in rs if r["status"] == "ok"]
        m = {}
        for name in metrics:
            v = np.array([r["metrics"][name] for r in ok if r["metrics"].get(name) is not None], dtype=float)
            m[name] = ({"n": int(v.size), "median": float(np.median(v)), "p10": float(np.percentile(v, 10)),
                        "p90": float(np.percentile(v, 90))} if v.size else {"n": 0, "median": None, "p10": None,
                                                                            "p90": None})
        c = {name: (float(np.mean([bool(r["checks"].get(name)) for r in ok])) if ok else None) for name in checks}
        out.append({"params": dict(cell), "label": cell_label(cell), "n_tasks": len(rs), "n_ok": len(ok),
                    "n_error": sum(r["status"] == "error" for r in rs),
                    "n_not_run": sum(r["status"] not in ("ok", "error") for r in rs), "metrics": m, "checks": c})
    return out


def _g(x: Any) -> str:
    return "—" if x is None else f"{x:.4g}"


def markdown(doc: dict, figure_files: list) -> str:
    """``report.md`` of a sweep document (the content of ``sweep.json``)."""
    spec, counts = doc["spec"], doc["counts"]
    seeds = spec["seeds"]
    lines = [f"# Sweep of {spec['problem']}", "",
             f"{doc['n_tasks']} runs: " + (" × ".join(f"{k} ∈ {{{', '.join(v)}}}" for k, v in spec["params"].items())
                                           or "default configuration")
             + f" × seeds {seeds[0]}…{seeds[-1]} ({len(seeds)})"
             + (f"; options {', '.join(f'{k}={v}' for k, v in spec['options'].items() if v not in (None, False))}"
                if any(v not in (None, False) for v in spec["options"].values()) else ""), "",
             f"Status **{doc['status']}**: {counts['ok']} finished, {counts['error']} failed, "
             f"{counts['not_run']} not run. Scheduler {doc['scheduler']}, {doc['n_workers']} worker(s), "
             f"wall time {doc['wall_seconds']:.1f} s (sum of task times {doc['task_seconds']:.1f} s).", ""]
    summary = doc["summary"]
    for name in doc["metrics"]:
        lines += [f"## {name}", "", "| parameters | n | median | 10 % | 90 % |", "|---|---|---|---|---|"]
        for s in summary:
            st = s["metrics"][name]
            lines.append(f"| {s['label']} | {st['n']} | {_g(st['median'])} | {_g(st['p10'])} | {_g(st['p90'])} |")
        lines.append("")
    if doc["checks"]:
        lines += ["## Share of runs meeting the problem's checks", "",
                  "| parameters | finished | " + " | ".join(doc["checks"]) + " |",
                  "|---|---|" + "---|" * len(doc["checks"])]
        for s in summary:
            lines.append(f"| {s['label']} | {s['n_ok']}/{s['n_tasks']} | "
                         + " | ".join("—" if s["checks"][c] is None else f"{100 * s['checks'][c]:.0f} %"
                                      for c in doc["checks"]) + " |")
        lines.append("")
    failed = [r for r in doc["records"] if r["status"] == "error"]
    if failed:
        lines += ["## Failed runs", "", "| task | parameters | seed | error |", "|---|---|---|---|"]
        for r in failed:
            lines.append(f"| {r['task']} | {cell_label(r['params'])} | {r['seed']} | {r['error'].replace('|', '/')} |")
        lines.append("")
    lines += [f"![{f}]({f})" for f in figure_files] + [""]
    return "\n".join(lines)


def figures(doc: dict, out_dir: Path) -> list[str]:
    """One box/strip figure per metric (a box per parameter combination, every run a dot);
    :func:`gpff_opt.report.new_figure` figures, saved as PNG. Returns the file names."""
    from ..report import new_figure, save_figure

    names = []
    summary = doc["summary"]
    ok = [r for r in doc["records"] if r["status"] == "ok"]
    for metric in doc["metrics"]:
        data = [np.array([r["metrics"][metric] for r in ok if r["params"] == s["params"]
                          and r["metrics"].get(metric) is not None], dtype=float) for s in summary]
        if not any(d.size for d in data):
            continue
        fig = new_figure(figsize=(max(4.0, 1.2 * len(data) + 2.0), 3.6), layout="constrained")
        ax = fig.subplots()
        pos = np.arange(1, len(data) + 1)
        filled = [i for i, d in enumerate(data) if d.size]
        ax.boxplot([data[i] for i in filled], positions=pos[filled], widths=0.5, showfliers=False)
        for i in filled:
            d = data[i]
            x = pos[i] + (np.linspace(-0.15, 0.15, d.size) if d.size > 1 else np.zeros(1))  # strip, no random jitter
            ax.plot(x, d, "o", ms=3.5, alpha=0.7, color="C0")
        ax.set_xticks(pos, [s["label"].replace(", ", "\n") for s in summary], fontsize=8)
        ax.set_ylabel(metric)
        ax.set_title(f"{doc['spec']['problem']}: {metric} per parameter combination", fontsize=9)
        ax.grid(True, axis="y", alpha=0.3)
        names.append(save_figure(fig, out_dir, f"sweep_{metric}"))
    return names
