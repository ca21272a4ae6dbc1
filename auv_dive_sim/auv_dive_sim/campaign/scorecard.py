"""`auv-dive scorecard`: the standard suite per controller on the sweep engine (issue 23).

    auv-dive scorecard --controllers mpc-nmol,pid,lqr-i --seeds 0-99 --out DIR
                       [--seeds-for nmpc=0-4] [--engine local|ray] [--workers N] [--bound CSV]
                       [--hs H] [--beta DEG] [--fin-scale F] [--buoyancy-n N] [--plant-coeff NAME=V]

Rows (``ROWS``): Case 2 and Case 3 over the seeds (the wave sea of each seed: the cases'
Hs 0.88 m, heading 45 deg, or another sea with ``--hs`` / ``--beta``, which is then also
the sea each run is designed for, as in ``auv-dive simulate``; with ``--fin-scale`` /
``--buoyancy-n`` / ``--plant-coeff`` on a perturbed plant, the controllers and observers
keeping the design model, as in ``auv-dive simulate``); calm
Case 1 nominal, buoyancy +9 / -9 N, fin lift x0.5 / x2, Munk moment x0.25 / x1.5
(M_uw = 6 / 36 of 24), sensor noise (seed 0 each: one run, the same for every
controller).  A controller is a registry name (``mpc-nmol``, ``pid``, ``MODULE:FACTORY``,
...), with ``@paper`` for ``--tuning paper`` (``mpc-nmol@paper``) and ``+OBSERVER`` for an
observer other than the default loop's (``mpc-nmol+nroo``).  Runs per controller:
2 x (its seeds) + 7.  ``--seeds-for NAME=A-B`` gives one controller fewer seeds (nmpc is
about 60x slower); the paired statistics use the seeds both controllers ran.

DIR layout (resumable like a sweep: the same command on the same DIR runs only what
is missing; error rows are retried)::

    scorecard.json   the plan (controllers, seeds, rows), its fingerprint and the code
                     stamp (codestamp.py): a resume must match both
    rows/<id>.json   one finished run each (the sweep's row format)
    scorecard.csv    every run, scorecard.md + summary.json, figures/*.png
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re

from auv_dive_msgs_py.scenario.errors import BadInput
from auv_dive_msgs_py.scenario.scenario import Scenario

from . import codestamp, engines
from .run import _write_json, load_rows, make_row, open_campaign_dir
from .scorecard_report import CALM_ROWS, CASES_SEA, ROWS, WAVE_ROWS, read_bound, write_report  # noqa: F401 - the rows, here too
from .spec import parse_seeds

SCHEMA = "auv-dive-scorecard/1"


def parse_controller(item: str) -> dict:
    """``NAME[@TUNING][+OBSERVER]`` -> {"label", "controller"[, "tuning"][, "observer"]} (validated
    by Scenario).  Without ``+OBSERVER`` the scenario's ``auto`` observer (the default loop:
    kf-wave + forecast in waves for mpc-nmol, the NROO otherwise); ``mpc-nmol+nroo`` is the NROO
    loop in waves too."""
    item = item.strip()
    head, _, observer = item.partition("+")
    name, _, tuning = head.partition("@")
    kw = {"controller": name}
    if tuning:
        kw["tuning"] = tuning
    if observer:
        kw["observer"] = observer
    try:
        Scenario(**kw)
    except BadInput as e:
        raise BadInput(f"--controllers {item!r}: {e}") from None
    if name == "external":
        raise BadInput("--controllers: external is a foreign node (launch only), not an in-process controller")
    return {"label": item, **kw}


def parse_controllers(text: str) -> list:
    items = [t for t in str(text).split(",") if t.strip()]
    if not items:
        raise BadInput("--controllers needs one or more names, e.g. mpc-nmol,pid,lqr-i")
    out = [parse_controller(t) for t in items]
    labels = [c["label"] for c in out]
    if len(set(labels)) != len(labels):
        raise BadInput(f"--controllers lists a controller twice: {','.join(labels)}")
    return out


def parse_seeds_for(items, labels) -> dict:
    """``--seeds-for LABEL=SEEDS`` (repeatable) -> {label: [seeds]}."""
    out = {}
    for item in items or ():
        label, sep, seeds = str(item).partition("=")
        if not sep or label.strip() not in labels:
            raise BadInput(f"--seeds-for {item!r}: expected CONTROLLER=SEEDS with CONTROLLER one of "
                           f"{', '.join(labels)}")
        out[label.strip()] = parse_seeds(seeds, where="--seeds-for")
    return out


def parse_sea(sea: dict | None) -> dict:
    """``{"Hs": m, "beta_deg": deg}`` (either may be missing or None) -> the fields that differ
    from the cases' sea, validated; {} for the cases' own sea (the plan's fingerprint, and so
    the resume of an older scorecard, is unchanged then)."""
    out = {}
    for key, flag in (("Hs", "--hs"), ("beta_deg", "--beta")):
        v = (sea or {}).get(key)
        if v is None:
            continue
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise BadInput(f"{flag} must be a number, got {v!r}") from None
        if not math.isfinite(v) or (key == "Hs" and v <= 0):
            raise BadInput(f"{flag} must be {'> 0 (the wave rows need waves)' if key == 'Hs' else 'finite'}, got {v!r}")
        if v != CASES_SEA[key]:
            out[key] = v
    return out


#: The plant perturbations of the wave rows (``--fin-scale`` / ``--buoyancy-n`` / ``--plant-coeff``)
#: and the nominal value each is left out at (Scenario's defaults).
PLANT_FIELDS = {f.name: f.default for f in dataclasses.fields(Scenario)
                if f.name in ("fin_scale", "buoyancy_n", "plant_coeffs")}


def parse_plant(plant: dict | None) -> dict:
    """``{"fin_scale": F, "buoyancy_n": N, "plant_coeffs": "NAME=V,..."}`` (any may be missing or
    None) -> the perturbations that differ from the nominal plant, validated and normalised by
    Scenario; {} for the nominal plant (the plan's fingerprint, and so the resume of an older
    scorecard, is unchanged then)."""
    given = {k: v for k, v in (plant or {}).items() if v is not None}
    unknown = sorted(set(given) - set(PLANT_FIELDS))
    if unknown:
        raise BadInput(f"unknown plant perturbation {unknown[0]!r} (choose from {', '.join(PLANT_FIELDS)})")
    sc = Scenario(case=2, **given)
    return {k: getattr(sc, k) for k, nominal in PLANT_FIELDS.items() if getattr(sc, k) != nominal}


def _safe(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.+-]", "_", label)


class Plan:
    """The runs of a scorecard: (id, controller label, row, seed, Scenario kwargs)."""

    def __init__(self, controllers: list, seeds: list, seeds_for: dict | None = None,
                 duration: float = 60.0, sea: dict | None = None, plant: dict | None = None):
        self.controllers, self.seeds, self.seeds_for = controllers, list(seeds), dict(seeds_for or {})
        self.duration = float(duration)
        self.sea = parse_sea(sea)
        self.plant = parse_plant(plant)
        wave_fields = {**self.sea, **self.plant}
        self.runs = []
        for c in controllers:
            ctl = {k: v for k, v in c.items() if k != "label"}
            for row, _, fields, waves in ROWS:
                for s in (self.seeds_of(c["label"]) if waves else [0]):
                    kw = {**fields, **(wave_fields if waves else {}), **ctl, "seed": s, "duration": self.duration}
                    rid = f"{_safe(c['label'])}__{row}__{s:03d}"
                    self.runs.append({"id": rid, "label": c["label"], "row": row, "seed": s, "kwargs": kw})
        for r in self.runs:
            Scenario(**r["kwargs"])        # every run valid before any starts

    def seeds_of(self, label: str) -> list:
        return self.seeds_for.get(label, self.seeds)

    def runs_per_controller(self) -> dict:
        return {c["label"]: sum(1 for r in self.runs if r["label"] == c["label"]) for c in self.controllers}

    def to_json(self) -> dict:
        d = {"schema": SCHEMA, "controllers": self.controllers, "seeds": self.seeds,
             "seeds_for": self.seeds_for, "duration": self.duration,
             **({"sea": self.sea} if self.sea else {}),
             **({"plant": self.plant} if self.plant else {}),
             "rows": [{"id": r, "description": dsc, "scenario": f, "over_seeds": w} for r, dsc, f, w in ROWS]}
        d["fingerprint"] = hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]
        d["runs_per_controller"] = self.runs_per_controller()
        return d


def _prepare(out: str, plan: Plan) -> None:
    open_campaign_dir(out, {**plan.to_json(), "code": codestamp.current()}, "scorecard.json", "scorecard",
                      "other controllers/seeds")


def run_scorecard(plan: Plan, out: str, *, workers: int | None = None, engine: str = "local",
                  ray_address: str | None = None, progress=None, bound: str | None = None,
                  figures: bool = True) -> dict:
    """Run (or resume) ``plan`` into ``out``; write scorecard.md/.csv/summary.json/figures.
    Returns the summary (scorecard_report.summarise)."""
    if engine not in engines.ENGINES:
        raise BadInput(f"unknown engine {engine!r} (choose from {', '.join(engines.ENGINES)})")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise BadInput(f"--workers must be an integer >= 1, got {workers!r}")
    if bound and plan.sea:
        raise BadInput(f"--bound: the clairvoyant bound (auv-dive bound) is for the cases' own sea "
                       f"(Hs {CASES_SEA['Hs']:g} m, heading {CASES_SEA['beta_deg']:g} deg); drop --bound or --hs / --beta")
    if bound and plan.plant:
        raise BadInput("--bound: the clairvoyant bound (auv-dive bound) is for the nominal plant; "
                       "drop --bound or --fin-scale / --buoyancy-n / --plant-coeff")
    bound_rows = read_bound(bound) if bound else None      # a bad CSV fails before any run
    out = os.path.abspath(out)
    _prepare(out, plan)
    by_id = {r["id"]: r for r in plan.runs}
    rows = {k: v for k, v in load_rows(out).items() if k in by_id}
    # seed-major order: an interrupted scorecard holds the same seeds for every controller
    order = {c["label"]: i for i, c in enumerate(plan.controllers)}
    todo = sorted((r for r in plan.runs if rows.get(r["id"], {}).get("status") != "ok"),
                  key=lambda r: (r["seed"], order[r["label"]], r["row"]))
    done0 = len(plan.runs) - len(todo)
    if progress is not None:
        progress.total, progress.start, progress.done = float(len(plan.runs)), float(done0), float(done0)
    finished = [done0]

    def on_row(result: dict) -> None:
        run = by_id[result["id"]]
        row = {**make_row(result, run["kwargs"]), "label": run["label"], "row": run["row"]}
        _write_json(os.path.join(out, "rows", f"{row['id']}.json"), row)
        rows[row["id"]] = row
        finished[0] += 1
        if progress is not None:
            progress.update(finished[0])

    tasks = [{"id": r["id"], "kwargs": r["kwargs"], "record_dir": None} for r in todo]
    try:
        engines.run_tasks(tasks, on_row, engine, workers, ray_address)
    except KeyboardInterrupt:
        if progress is not None:
            progress.close()
        # the report of the finished runs (rows/ is the source of truth), then the caller exits 130
        rows.update({k: v for k, v in load_rows(out).items() if k in by_id})
        write_report(out, plan, rows, bound_rows, figures=False)
        raise
    if progress is not None:
        progress.close()
    rows.update({k: v for k, v in load_rows(out).items() if k in by_id})
    return write_report(out, plan, rows, bound_rows, figures=figures)
