"""A Markdown report gathering the comparison's table, figure of merit and figures."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd


def write_report(out_dir, residuals: pd.DataFrame, summary: dict, figures: dict, model: dict,
                 previous: dict | None = None) -> Path:
    """Write ``report.md`` (+ ``residuals.csv``, ``summary.json``) into ``out_dir``."""
    out = Path(out_dir)
    residuals.to_csv(out / "residuals.csv", index=False)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    lines = ["# riceomm: model vs measurements", "", "## Model", "", "```json", json.dumps(model, indent=2), "```",
             "", "## Figure of merit", "",
             f"chi^2 per degree of freedom: **{summary['chi2_per_dof']:.3g}** over {summary['dof']} "
             f"observable-conditions ({summary['n_flagged']} with |z| > 2; the 99 % range for a model "
             f"that matches is {summary['chi2_per_dof_99pct_range'][0]:.2f}-"
             f"{summary['chi2_per_dof_99pct_range'][1]:.2f})", "",
             "| observable | chi^2/dof | n | flagged |" + (" change |" if previous else ""),
             "|---|---|---|---|" + ("---|" if previous else "")]
    for obs, p in summary["per_observable"].items():
        row = f"| {obs} | {p['chi2_per_dof']:.3g} | {p['n']} | {p['n_flagged']} |"
        if previous:
            old = previous.get("per_observable", {}).get(obs, {}).get("chi2_per_dof")
            row += f" {p['chi2_per_dof'] - old:+.3g} |" if old is not None else " new |"
        lines.append(row)
    if summary.get("dropped_replicates"):
        lines += ["", "Dropped replicates (not in the statistics): " + "; ".join(
            f"{d['observable']} seed {d['seed']} ({d['why']})" for d in summary["dropped_replicates"])]
    role = residuals["role"] if "role" in residuals else pd.Series("test", index=residuals.index)
    anchor = residuals[role == "calibration"]
    if len(anchor):
        lines += ["", "## Fitted, not predicted", "",
                  "These rows set the physical scale (the stress unit) and are left out of the figure of merit:", ""]
        for _, r in anchor.iterrows():
            lines.append(f"- {r['observable']} at {r['condition']}: measured {_cell(r['measured'], '.4g')} "
                         f"{r['unit']}, simulated {_cell(r['simulated'], '.4g')} (fitted)")
    lines += ["", "## Where it fails (|z| > 2)", ""]
    bad = residuals[residuals["flag"] & (role == "test")].sort_values("z", key=abs, ascending=False)
    if bad.empty:
        lines.append("Nothing flagged.")
    else:
        lines += ["| observable | table | condition | measured | sd | simulated | sim sd | unit | z |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for _, r in bad.iterrows():
            lines.append(f"| {r['observable']} | {_cell(r.get('table'))} | {r['condition']} | {_cell(r['measured'], '.4g')} | "
                         f"{_cell(r['sd'], '.2g')} | {_cell(r['simulated'], '.4g')} | {_cell(r['sim_sd'], '.2g')} | "
                         f"{r['unit']} | {_cell(r['z'], '+.2f')} |")
    lines += ["", "## Figures", ""]
    for title, path in figures.items():
        if path:
            lines += [f"### {title}", "", f"![{title}]({Path(path).name})", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def _cell(v, fmt: str = "") -> str:
    """A table cell: '-' for a missing value (never '<NA>' or 'nan')."""
    if v is None or v is pd.NA or (isinstance(v, float) and v != v):
        return "-"
    try:
        return format(v, fmt) if fmt else str(v)
    except (TypeError, ValueError):
        return str(v)
