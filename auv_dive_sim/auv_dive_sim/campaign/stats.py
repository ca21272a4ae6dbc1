"""Per-group statistics of a sweep's main metrics: mean, median, 5-95 % range, bootstrap CI.

Groups are the combinations of the --vary fields (the seeds are the sample).
The 95 % CI is a percentile bootstrap of the mean with a generator seeded
from the group and metric names, so a summary is the same on every run.
"""
from __future__ import annotations

import math
import zlib

import numpy as np

BOOT_RESAMPLES = 2000

# (column, label); the first present of each alternatives list is used.
MAIN_METRICS = (
    ((("depth.rms_after_30s_m", "depth RMS after 30 s, m"),),
     (("depth.rmse_after_settling_m", "depth RMSE after settling, m"), ("depth.final_error_m", "final depth error, m"))),
    ((("depth.overshoot_m", "depth overshoot, m"),),),
    ((("pitch.max_abs_deg", "max |pitch|, deg"),),),
    ((("elevator.max_abs_deg", "max |elevator|, deg"),),),
    ((("solve_time_us.median", "median solve time, us"),),),
    ((("surface.time_broached_s", "time broached, s"),),),
)


def main_metrics(columns) -> list:
    """[(column, label)] of the main metrics present in `columns`."""
    cols = set(columns)
    out = []
    for alternatives in MAIN_METRICS:
        for option in alternatives:
            if all(c in cols for c, _ in option):
                out.extend(option)
                break
    return out


def _values(rows, col) -> np.ndarray:
    v = [r.get(col) for r in rows]
    v = [float(x) for x in v if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)]
    return np.asarray(v, float)


def bootstrap_ci(x: np.ndarray, key: str, resamples: int = BOOT_RESAMPLES, level: float = 0.95):
    """Percentile bootstrap CI of the mean of `x`; the generator is seeded by crc32(key)."""
    n = len(x)
    if n < 2:
        return None
    rng = np.random.default_rng(zlib.crc32(key.encode()))
    means = x[rng.integers(0, n, size=(resamples, n))].mean(axis=1)
    a = (1 - level) / 2
    lo, hi = np.percentile(means, [100 * a, 100 * (1 - a)])
    return [float(lo), float(hi)]


def describe(x: np.ndarray, key: str) -> dict:
    if len(x) == 0:
        return {"n": 0, "mean": None, "median": None, "p5": None, "p95": None, "ci95": None}
    p5, p95 = np.percentile(x, [5, 95])
    return {"n": int(len(x)), "mean": float(np.mean(x)), "median": float(np.median(x)),
            "p5": float(p5), "p95": float(p95), "ci95": bootstrap_ci(x, key)}


def group_label(group: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in group.items()) or "all runs"


def summarise(table, group_by: list) -> dict:
    """summary.json: per group of `group_by` values the statistics of the main metrics."""
    metrics = main_metrics(table.columns)
    groups: dict = {}
    for r in table.rows:
        key = tuple(r.get(f) for f in group_by)
        groups.setdefault(key, []).append(r)
    out_groups = []
    for key, rows in groups.items():   # rows are in id order: groups in sweep order
        group = dict(zip(group_by, key))
        ok = [r for r in rows if r.get("status") == "ok"]
        label = group_label(group)
        out_groups.append({
            "group": group, "label": label, "runs": len(rows), "ok": len(ok),
            "seeds": sorted({r.get("seed") for r in ok}),
            "metrics": {col: describe(_values(ok, col), f"{label}|{col}") for col, _ in metrics},
        })
    n_ok = len(table.ok)
    return {
        "runs": len(table), "ok": n_ok, "error": len(table) - n_ok, "group_by": list(group_by),
        "metrics": {col: label for col, label in metrics},
        "statistics": {"mean": "over the ok runs of the group", "p5_p95": "5th and 95th percentiles (linear)",
                       "ci95": f"95 % percentile bootstrap of the mean, {BOOT_RESAMPLES} resamples, "
                               "generator seeded by crc32(group label|metric)"},
        "groups": out_groups,
        "errors": [{"id": r["id"], "error": r.get("error")} for r in table.rows if r.get("status") != "ok"][:50],
    }


def _g(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def summary_markdown(summary: dict, title: str = "Sweep summary") -> str:
    lines = [f"# {title}", "",
             f"{summary['runs']} runs: {summary['ok']} ok, {summary['error']} error; "
             f"grouped by {', '.join(summary['group_by']) or '(nothing: one group)'}; "
             "statistics over the ok runs of each group (the seeds); "
             f"95 % CI: percentile bootstrap of the mean ({BOOT_RESAMPLES} resamples, seeded).", ""]
    for col, label in summary["metrics"].items():
        lines += [f"## {label} (`{col}`)", "", "| group | n | mean | 95 % CI of mean | median | 5-95 % |",
                  "|---|---:|---:|---:|---:|---:|"]
        for g in summary["groups"]:
            s = g["metrics"][col]
            ci = "-" if s["ci95"] is None else f"{_g(s['ci95'][0])} .. {_g(s['ci95'][1])}"
            rng = "-" if s["p5"] is None else f"{_g(s['p5'])} .. {_g(s['p95'])}"
            lines.append(f"| {g['label']} | {s['n']} | {_g(s['mean'])} | {ci} | {_g(s['median'])} | {rng} |")
        lines.append("")
    if summary["errors"]:
        lines += ["## Failed runs", "", "| id | error |", "|---|---|"]
        lines += [f"| {e['id']} | {e['error']} |" for e in summary["errors"]]
        lines.append("")
    return "\n".join(lines)


def box_plots(table, summary: dict, fig_dir: str) -> list:
    """figures/<metric>.png: one box per group (whiskers 5-95 %). Returns the file names."""
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(fig_dir, exist_ok=True)
    group_by = summary["group_by"]
    files = []
    for col, label in summary["metrics"].items():
        data, names = [], []
        for g in summary["groups"]:
            rows = [r for r in table.ok if all(r.get(k) == v for k, v in g["group"].items())]
            data.append(_values(rows, col))
            names.append(", ".join(str(v) for v in g["group"].values()) or "all")
        if not any(len(d) for d in data):
            continue
        fig, ax = plt.subplots(figsize=(max(4.0, 0.6 * len(data) + 2), 3.6))
        ax.boxplot([d if len(d) else [np.nan] for d in data], whis=(5, 95), showmeans=True)
        ax.set_xticks(range(1, len(names) + 1), names, rotation=30 if len(data) > 4 else 0, ha="right"
                      if len(data) > 4 else "center", fontsize=8)
        ax.set_ylabel(label)
        ax.set_xlabel(", ".join(group_by) if group_by else "")
        ax.set_title(f"{label}: box 25-75 %, whiskers 5-95 %, triangle = mean", fontsize=9)
        ax.grid(True, axis="y", alpha=0.3)
        fig.tight_layout()
        name = col.replace(".", "_") + ".png"
        fig.savefig(os.path.join(fig_dir, name), dpi=110)
        plt.close(fig)
        files.append(name)
    return files
