"""The scorecard's rows, statistics, scorecard.md, scorecard.csv and figures (scorecard.py plans the runs).

Wave rows (Case 2, Case 3), per controller: the mean depth RMS after 30 s over its seeds
with a 95 % percentile-bootstrap CI (stats.bootstrap_ci), the mean peak |error| after 30 s
and the mean time broached.  Paired against the first controller, on the seeds both ran:
wins (lower RMS), losses, and the geometric mean of the per-seed RMS ratio
(this / first) with a bootstrap CI of the mean log ratio.  With ``--bound CSV``: each
controller's geometric-mean ratio to the clairvoyant bound on the seeds it covers.
Calm rows: one run each (settling, overshoot, final error, time to 90 % of the step,
largest command rate, peak elevator, largest error after 40 s, constraint violations).
Wave rows also give max |pitch| (mean, worst sea), the seas more than 1 m off after 40 s
and the controller's CPU time per step (worst per-run p99 and worst step); with a ``pid``
column, ``targets.py`` checks issue 24's targets against it.
"""
from __future__ import annotations

import csv
import dataclasses
import json
import math
import os

import numpy as np

from auv_dive_msgs_py.scenario.errors import BadInput
from auv_dive_msgs_py.scenario.scenario import Scenario, parse_coeffs

from . import targets
from .stats import bootstrap_ci
from .targets import CPU_MAX, CPU_P99, HELD, PITCH, RMS, _num   # the metric names, defined once
WAVE_METRICS = (RMS, "depth.max_abs_after_30s_m", "depth.overshoot_m", "surface.time_broached_s",
                PITCH, HELD, CPU_P99, CPU_MAX)
CALM_METRICS = ("depth.settling_time_s", "depth.overshoot_m", "depth.final_error_m", "depth.time_to_90pct_s",
                "elevator.max_cmd_rate_deg_s", "constraint_violations", "elevator.max_abs_deg", HELD)
CSV_COLUMNS = tuple(dict.fromkeys(("id", "label", "row", "seed", "controller", "tuning", "status", "error",
                                   "wall_s", "cpu_s", *WAVE_METRICS, *CALM_METRICS)))
BOUND_CASE = {"case2": 2, "case3": 3}
#: The wave rows' sea without ``--hs`` / ``--beta``: Scenario's defaults (SPEC, Cases 2 and 3).
CASES_SEA = {f.name: float(f.default) for f in dataclasses.fields(Scenario) if f.name in ("Hs", "beta_deg")}
#: (row id, description, Scenario fields, over the seeds?)
ROWS = (
    ("case2", "Case 2: waves, dive 0 -> 5 m", {"case": 2}, True),
    ("case3", "Case 3: waves, depth keeping at 5 m", {"case": 3}, True),
    ("calm", "calm Case 1, nominal plant", {"case": 1}, False),
    ("buoy+9", "calm, buoyancy +9 N", {"case": 1, "buoyancy_n": 9.0}, False),
    ("buoy-9", "calm, buoyancy -9 N", {"case": 1, "buoyancy_n": -9.0}, False),
    ("fin0.5", "calm, fin lift x0.5", {"case": 1, "fin_scale": 0.5}, False),
    ("fin2", "calm, fin lift x2", {"case": 1, "fin_scale": 2.0}, False),
    ("fin0.25", "calm, fin lift x0.25", {"case": 1, "fin_scale": 0.25}, False),
    ("b+9f0.5", "calm, +9 N and fin x0.5", {"case": 1, "buoyancy_n": 9.0, "fin_scale": 0.5}, False),
    ("b-9f0.5", "calm, -9 N and fin x0.5", {"case": 1, "buoyancy_n": -9.0, "fin_scale": 0.5}, False),
    ("b+9f2", "calm, +9 N and fin x2", {"case": 1, "buoyancy_n": 9.0, "fin_scale": 2.0}, False),
    ("b-9f2", "calm, -9 N and fin x2", {"case": 1, "buoyancy_n": -9.0, "fin_scale": 2.0}, False),
    ("munk0.25", "calm, Munk moment x0.25 (M_uw=6)", {"case": 1, "plant_coeffs": "M_uw=6"}, False),
    ("munk1.5", "calm, Munk moment x1.5 (M_uw=36)", {"case": 1, "plant_coeffs": "M_uw=36"}, False),
    ("noise", "calm, sensor noise 0.05 m / 0.5 deg", {"case": 1, "sigma_z": 0.05, "sigma_theta_deg": 0.5}, False),
)
WAVE_ROWS = tuple(r[0] for r in ROWS if r[3])
CALM_ROWS = tuple(r[0] for r in ROWS if not r[3])


def read_bound(path: str) -> dict:
    """{(case, seed): depth RMS after 30 s} of a clairvoyant-bound CSV (``auv-dive bound``)."""
    try:
        with open(path, newline="") as f:
            reader = csv.DictReader(f)
            need = {"case", "seed", "depth_rms_after_30s_m"}
            if not need <= set(reader.fieldnames or ()):
                raise BadInput(f"--bound {path}: needs the columns {', '.join(sorted(need))}, "
                               f"has {', '.join(reader.fieldnames or ()) or 'none'}")
            out = {}
            for i, r in enumerate(reader, start=2):
                try:
                    v = float(r["depth_rms_after_30s_m"])
                    key = (int(float(r["case"])), int(float(r["seed"])))
                except (TypeError, ValueError):
                    raise BadInput(f"--bound {path}: line {i} is not case,seed,depth_rms_after_30s_m numbers") from None
                if math.isfinite(v) and v > 0:
                    out[key] = v
    except OSError as e:
        raise BadInput(f"--bound {path}: {e.strerror or e}") from None
    return out


def _mean_ci(x, key: str, ci: bool = True) -> dict:
    x = np.asarray([v for v in x if v is not None], float)
    return {"n": int(len(x)), "mean": float(np.mean(x)) if len(x) else None,
            "max": float(np.max(x)) if len(x) else None,
            "over_1m": int(np.sum(x > 1.0)),
            "ci95": bootstrap_ci(x, key) if ci else None}


def _ratio(ratios, key: str) -> dict:
    """Geometric mean of per-seed ratios, CI from the bootstrap of the mean log ratio."""
    lr = np.log(np.asarray(ratios, float))
    ci = bootstrap_ci(lr, key)
    return {"n": int(len(lr)), "geomean": float(np.exp(lr.mean())) if len(lr) else None,
            "ci95": None if ci is None else [float(np.exp(ci[0])), float(np.exp(ci[1]))]}


def summarise(plan, rows: dict, bound: dict | None = None) -> dict:
    labels = [c["label"] for c in plan.controllers]
    ok = [r for r in rows.values() if r.get("status") == "ok"]
    by = {}
    for r in ok:
        by.setdefault((r["label"], r["row"]), {})[int(r["seed"])] = r
    s = {"controllers": labels, "seeds": plan.seeds, "duration_s": plan.duration, "seeds_for": plan.seeds_for,
         "runs_per_controller": plan.runs_per_controller(),
         "finished": {lb: sum(1 for r in ok if r["label"] == lb) for lb in labels},
         "errors": sorted(({"id": r["id"], "error": r.get("error", "")} for r in rows.values()
                           if r.get("status") != "ok"), key=lambda e: e["id"]),
         "wave": {}, "paired": {}, "calm": {}, "bound": {},
         "sea": {**CASES_SEA, **plan.sea}, "sea_is_cases": not plan.sea,
         "plant": dict(plan.plant)}
    first = labels[0]
    s["wave_seeds_done"] = {lb: sorted(set.intersection(*(set(by.get((lb, row), {})) for row in WAVE_ROWS)))
                            for lb in labels}
    for row in WAVE_ROWS:
        s["wave"][row] = {lb: {m: _mean_ci([_num(r.get(m)) for r in by.get((lb, row), {}).values()],
                                           f"{lb}/{row}/{m}", ci=m == RMS) for m in WAVE_METRICS}
                          for lb in labels}
        base = by.get((first, row), {})
        s["paired"][row] = {}
        for lb in labels[1:]:
            mine = by.get((lb, row), {})
            common = sorted(k for k in set(base) & set(mine) if _num(base[k].get(RMS)) and _num(mine[k].get(RMS)))
            a = np.array([mine[k][RMS] for k in common], float)
            b = np.array([base[k][RMS] for k in common], float)
            s["paired"][row][lb] = {"seeds": len(common), "wins": int(np.sum(a < b)), "losses": int(np.sum(a > b)),
                                    "ratio": _ratio(a / b, f"{lb}/{first}/{row}") if len(common) else None}
        if bound:
            s["bound"][row] = {}
            for lb in labels:
                mine = by.get((lb, row), {})
                pairs = [(mine[k][RMS], bound[(BOUND_CASE[row], k)]) for k in sorted(mine)
                         if _num(mine[k].get(RMS)) and (BOUND_CASE[row], k) in bound]
                s["bound"][row][lb] = (_ratio([a / b for a, b in pairs], f"{lb}/bound/{row}")
                                       if pairs else {"n": 0, "geomean": None, "ci95": None})
    for row in [r for r in plan_rows() if r not in WAVE_ROWS]:
        s["calm"][row] = {lb: {m: _num((by.get((lb, row), {}).get(0) or {}).get(m)) for m in CALM_METRICS}
                          for lb in labels}
    s["loops"] = _loops(plan)
    s["targets"] = targets.evaluate(s, by, labels)
    return s


def _loops(plan) -> dict:
    """{label: {"waves": "OBSERVER[ + forecast]", "calm": ...}}: the observer each column ran
    (the ``auto`` default resolves per sea, ``Scenario.resolve_loop``)."""
    out = {}
    for r in plan.runs:
        where = "waves" if r["row"] in WAVE_ROWS else "calm"
        if where not in out.setdefault(r["label"], {}):
            sc = Scenario(**r["kwargs"])
            out[r["label"]][where] = sc.observer + (" + forecast" if sc.forecast_on else "")
    return out


def plan_rows() -> list:
    return [r[0] for r in ROWS]


def _g(v, fmt="{:.3f}") -> str:
    return "-" if v is None else fmt.format(v)


def _ci(d) -> str:
    if d.get("mean") is None:
        return "-"
    ci = d.get("ci95")
    return f"{d['mean']:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]" if ci else f"{d['mean']:.3f}"


def _ratio_text(r) -> str:
    if not r or r.get("geomean") is None:
        return "-"
    ci = r.get("ci95")
    return f"{r['geomean']:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]" if ci else f"{r['geomean']:.2f}"


def markdown(s: dict) -> str:
    desc = {r[0]: r[1] for r in ROWS}
    labels, first = s["controllers"], s["controllers"][0]
    seeds = s["seeds"]
    L = ["# Controller scorecard", "",
         f"Wave rows over seeds {_seed_text(seeds)}, in the sea Hs {s['sea']['Hs']:g} m, heading "
         f"{s['sea']['beta_deg']:g} deg ("
         + ("the cases' own" if s["sea_is_cases"] else f"`--hs` / `--beta`: not the cases' {CASES_SEA['Hs']:g} m, "
            f"{CASES_SEA['beta_deg']:g} deg; each run is designed for it, as `auv-dive simulate --hs --beta`")
         + ")" + (f", on a perturbed plant: {plant_text(s['plant'])} (`--fin-scale` / `--buoyancy-n` / "
                  "`--plant-coeff`; the controllers and observers keep the design model)" if s.get("plant") else "")
         + f"; every run {s['duration_s']:g} s; "
         + "".join(f"{lb}: seeds {_seed_text(v)}; " for lb, v in s["seeds_for"].items())
         + "calm rows one run each (seed 0).  Runs per controller: "
         + ", ".join(f"{lb} {s['finished'][lb]}/{s['runs_per_controller'][lb]}" for lb in labels) + ".",
         "Wave seeds finished (both cases): "
         + "; ".join(f"{lb} {_seed_text(s['wave_seeds_done'][lb]) or 'none'}" for lb in labels) + ".",
         "Observers (and the MPC's load forecast): "
         + "; ".join(f"{lb} " + ", ".join(f"{k} {v}" for k, v in s.get("loops", {}).get(lb, {}).items())
                     for lb in labels) + ".", ""]
    for row in WAVE_ROWS:
        L += [f"## {desc[row]}", "",
              "| controller | runs | depth RMS after 30 s, m (mean [95 % CI]) | peak after 30 s, m | overshoot, m "
              f"| time broached, s | vs {first}: wins / losses / seeds | RMS ratio to {first} [95 % CI] |"
              + (" ratio to bound [95 % CI] (seeds) |" if s["bound"] else "")
              + " max \\|pitch\\|, deg (mean / worst) | seas > 1 m off after 40 s | step CPU, ms (worst p99 / worst) |",
              "|---|---|---|---|---|---|---|---|" + ("---|" if s["bound"] else "") + "---|---|---|"]
        for lb in labels:
            w = s["wave"][row][lb]
            p = s["paired"][row].get(lb)
            pair = f"{p['wins']} / {p['losses']} / {p['seeds']}" if p else "(reference)"
            line = (f"| {lb} | {w[RMS]['n']} | {_ci(w[RMS])} | {_g(w['depth.max_abs_after_30s_m']['mean'])} "
                    f"| {_g(w['depth.overshoot_m']['mean'])} | {_g(w['surface.time_broached_s']['mean'], '{:.2f}')} "
                    f"| {pair} | {_ratio_text(p['ratio']) if p else '1'} |")
            if s["bound"]:
                b = s["bound"][row][lb]
                line += f" {_ratio_text(b)} ({b['n']}) |"
            line += (f" {_g(w[PITCH]['mean'], '{:.1f}')} / {_g(w[PITCH]['max'], '{:.1f}')} | {w[HELD]['over_1m']}"
                     f" of {w[HELD]['n']} | {_ms(w[CPU_P99]['max'])} / {_ms(w[CPU_MAX]['max'])} |")
            L.append(line)
        L.append("")
    L += ["## Calm water (Case 1, one run each)", "",
          "| row | controller | settling, s | overshoot, m | final error, m | time to 90 %, s "
          "| max command rate, deg/s | peak elevator, deg | max error after 40 s, m | violations |",
          "|---|---|---|---|---|---|---|---|---|---|"]
    for row, per in s["calm"].items():
        for lb in labels:
            m = per[lb]
            settle = _g(m["depth.settling_time_s"], "{:.1f}") if m["depth.final_error_m"] is not None else "-"
            if settle == "-" and m["depth.final_error_m"] is not None:
                settle = "never (0.05 m)"
            L.append(f"| {desc[row]} | {lb} | {settle} | {_g(m['depth.overshoot_m'])} | "
                     f"{_g(m['depth.final_error_m'], '{:+.3f}')} | {_g(m['depth.time_to_90pct_s'], '{:.1f}')} | "
                     f"{_g(m['elevator.max_cmd_rate_deg_s'], '{:.2f}')} | {_g(m['elevator.max_abs_deg'], '{:.2f}')} | "
                     f"{_g(m[HELD])} | {_g(m['constraint_violations'], '{:.0f}')} |")
    L.append("")
    if (not s["sea_is_cases"] or s.get("plant")) and s.get("targets"):
        L += ["Issue 24 states its targets for the cases' own sea and the nominal plant; below they are "
              "measured in this " + ("sea" if not s.get("plant") else "plant" if s["sea_is_cases"] else "sea and plant")
              + ".", ""]
    L += targets.markdown(s.get("targets"))
    if s["errors"]:
        L += ["## Failed runs", "", "| id | error |", "|---|---|"]
        L += [f"| {e['id']} | {e['error']} |" for e in s["errors"]]
        L.append("")
    return "\n".join(L)


def plant_text(plant: dict) -> str:
    """The wave rows' plant perturbation in words: 'fin lift x0.25, B - W +9 N, M_uw=36'."""
    out = []
    if "fin_scale" in plant:
        out.append(f"fin lift x{plant['fin_scale']:g}")
    if "buoyancy_n" in plant:
        out.append(f"B - W {plant['buoyancy_n']:+g} N")
    out += [f"{k}={v:g}" for k, v in parse_coeffs(plant.get("plant_coeffs", "")).items()]
    return ", ".join(out)


def _ms(us) -> str:
    return "-" if us is None else f"{us / 1e3:.2f}"


def _seed_text(seeds) -> str:
    seeds = sorted(seeds)
    if seeds and seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))


def write_csv(path: str, rows: dict) -> None:
    tmp = path + ".tmp"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_COLUMNS, extrasaction="ignore")
        w.writeheader()
        for k in sorted(rows):
            w.writerow({c: rows[k].get(c, "") for c in CSV_COLUMNS})
    os.replace(tmp, path)


def plot_figures(out: str, s: dict, rows: dict) -> list:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = os.path.join(out, "figures")
    os.makedirs(d, exist_ok=True)
    labels, files = s["controllers"], []
    ok = [r for r in rows.values() if r.get("status") == "ok"]
    for row in WAVE_ROWS:
        data = [[r[RMS] for r in ok if r["label"] == lb and r["row"] == row and _num(r.get(RMS))] for lb in labels]
        if not any(data):
            continue
        fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
        ax[0].boxplot([x or [np.nan] for x in data], whis=(5, 95), showmeans=True)
        ax[0].set_xticks(range(1, len(labels) + 1), labels, fontsize=8)
        ax[0].set_ylabel("depth RMS after 30 s, m")
        ax[0].set_title(f"{row}: per seed (box 25-75 %, whiskers 5-95 %)", fontsize=9)
        base = {int(r["seed"]): r[RMS] for r in ok if r["label"] == labels[0] and r["row"] == row and _num(r.get(RMS))}
        for lb in labels[1:]:
            mine = {int(r["seed"]): r[RMS] for r in ok if r["label"] == lb and r["row"] == row and _num(r.get(RMS))}
            ks = sorted(set(base) & set(mine))
            ax[1].plot(ks, [mine[k] / base[k] for k in ks], "o", ms=3, label=lb)
        ax[1].axhline(1.0, color="k", lw=0.8)
        ax[1].set_yscale("log")
        ax[1].set_xlabel("seed")
        ax[1].set_ylabel(f"RMS ratio to {labels[0]}")
        ax[1].set_title("paired: below 1 = better than the first controller", fontsize=9)
        if len(labels) > 1:
            ax[1].legend(fontsize=8)
        for a in ax:
            a.grid(True, alpha=0.3)
        fig.tight_layout()
        name = f"{row}_rms.png"
        fig.savefig(os.path.join(d, name), dpi=110)
        plt.close(fig)
        files.append(name)
    return files


def write_report(out: str, plan, rows: dict, bound: dict | None, figures: bool = True) -> dict:
    s = summarise(plan, rows, bound)
    write_csv(os.path.join(out, "scorecard.csv"), rows)
    if figures:
        s["figures"] = plot_figures(out, s, rows)
    tmp = os.path.join(out, ".summary.json.tmp")
    with open(tmp, "w") as f:
        json.dump(s, f, indent=1)
    os.replace(tmp, os.path.join(out, "summary.json"))
    tmp = os.path.join(out, ".scorecard.md.tmp")
    with open(tmp, "w") as f:
        f.write(markdown(s))
    os.replace(tmp, os.path.join(out, "scorecard.md"))
    return s
