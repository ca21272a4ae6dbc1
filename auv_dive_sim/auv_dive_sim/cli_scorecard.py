"""`auv-dive scorecard` on the command line (campaign/scorecard.py has the suite)."""
from __future__ import annotations

import os
import sys

from auv_dive_msgs_py.scenario.errors import BadInput


def cmd_scorecard(args) -> int:
    from .campaign.scorecard import Plan, parse_controllers, parse_seeds_for, run_scorecard
    from .campaign.spec import parse_seeds
    from .progress import Progress

    if not args.out:
        raise BadInput("scorecard needs --out DIR")
    controllers = parse_controllers(args.controllers)
    seeds = parse_seeds(args.seeds or "0-99")
    plan = Plan(controllers, seeds, parse_seeds_for(args.seeds_for, [c["label"] for c in controllers]),
                duration=args.duration, sea={"Hs": args.hs, "beta_deg": args.beta},
                plant={"fin_scale": args.fin_scale, "buoyancy_n": args.buoyancy_n,
                       "plant_coeffs": ",".join(args.plant_coeffs) if args.plant_coeffs else None})
    if not args.quiet:
        per = plan.runs_per_controller()
        print("scorecard: " + ", ".join(f"{k} {v} runs" for k, v in per.items()), flush=True)
    bar = Progress(1, "scorecard", "runs", rate_unit="runs/s", enabled=not args.quiet)
    try:
        s = run_scorecard(plan, args.out, workers=args.workers, engine=args.engine or "local",
                          ray_address=args.ray_address, progress=bar, bound=args.bound,
                          figures=not args.no_figures)
    except KeyboardInterrupt:
        print(f"auv-dive: interrupted; the finished runs are kept in {os.path.abspath(args.out)} "
              "(run the same command again to resume)", file=sys.stderr)
        return 130
    if not args.quiet:
        n = sum(s["finished"].values())
        print(f"wrote {os.path.abspath(args.out)}: {n} runs ok, {len(s['errors'])} failed; scorecard.md, "
              "scorecard.csv, summary.json, figures/")
    return 0


def add_parser(sub) -> None:
    sc = sub.add_parser("scorecard", help="the standard suite per controller: Case 2/3 over seeds + calm rows, "
                                          "paired comparisons (scorecard.md, CSV, figures)")
    sc.add_argument("--controllers", required=True,
                    help="comma list: mpc-nmol, nmpc, pid, lqr-i, MODULE:FACTORY; NAME@paper = --tuning paper; "
                         "NAME+OBSERVER = that observer (e.g. mpc-nmol+nroo); "
                         "the first is the reference of the paired comparisons")
    sc.add_argument("--seeds", default=None, help="wave seeds (default 0-99): 0-99, 0,3,7 or 0-4,10")
    sc.add_argument("--seeds-for", action="append", default=[], dest="seeds_for", metavar="CONTROLLER=SEEDS",
                    help="fewer seeds for one controller (repeatable), e.g. nmpc=0-4")
    sc.add_argument("--duration", type=float, default=60.0, help="seconds per run (default 60)")
    sc.add_argument("--bound", default=None, help="clairvoyant-bound CSV (case,seed,depth_rms_after_30s_m,...): "
                                                  "each controller's ratio to it")
    sc.add_argument("--hs", type=float, default=None,
                    help="the wave rows' significant wave height, m (default the cases' 0.88); also their design sea")
    sc.add_argument("--beta", type=float, default=None,
                    help="the wave rows' heading, deg (default the cases' 45; 0 following, 90 beam, 180 head)")
    sc.add_argument("--fin-scale", type=float, default=None, dest="fin_scale",
                    help="the wave rows' plant: fin lift x F (the controllers keep the design model)")
    sc.add_argument("--buoyancy-n", type=float, default=None, dest="buoyancy_n",
                    help="the wave rows' plant: B - W, N")
    sc.add_argument("--plant-coeff", action="append", default=[], dest="plant_coeffs", metavar="NAME=VALUE",
                    help="the wave rows' plant: a RemusCoefficients field (repeatable), e.g. M_uw=36")
    sc.add_argument("--workers", type=int, default=None, help="parallel runs (default: all cores)")
    sc.add_argument("--engine", default=None, help="local|ray (default local)")
    sc.add_argument("--ray-address", default=None, dest="ray_address")
    sc.add_argument("--out", default=None, help="scorecard directory; the same command on the same DIR resumes")
    sc.add_argument("--no-figures", action="store_true")
    sc.add_argument("--quiet", action="store_true")
    sc.set_defaults(func=cmd_scorecard)
