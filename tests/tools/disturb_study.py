"""Print the issue 14 / 17 tables (auv_dive_sim.disturb_study) as markdown, and write JSON."""
from __future__ import annotations

import argparse
import json
import sys

from auv_dive_sim import disturb_study as S


def _pert(p):
    if not p:
        return "nominal"
    return ", ".join(f"B - W = {v:+g} N" if k == "buoyancy_n" else f"fin x {v:g}" for k, v in p.items())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("which", choices=["issue14", "issue17", "surface9"])
    ap.add_argument("--offset", default="off,on", help="issue17/surface9: offset-free settings to run")
    ap.add_argument("--seeds", default="0-4")
    ap.add_argument("--noise", action="store_true")
    ap.add_argument("--fin", default="off", help="issue17: --fin-estimate settings to run (off,on)")
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    if a.which == "issue17":
        rows = S.issue17(offset=tuple(a.offset.split(",")), fin=tuple(a.fin.split(",")))
        print("| plant | observer | offset-free | z(60)-5 | max abs(z-5) t>=40 | max pitch | max elevator | settle 0.05 m |")
        print("|---|---|---|---|---|---|---|---|")
        for p, obs, of, m in rows:
            st = "-" if m["settling_s"] is None else f"{m['settling_s']:.1f} s"
            print(f"| {_pert(p)} | {obs} | {of} | {m['z60_err']:+.3f} | {m['max_err_after_40']:.3f} | "
                  f"{m['max_pitch_deg']:.1f} | {m['max_elevator_deg']:.1f} | {st} |")
        out = [dict(perturbation=p, observer=o, offset_free=f, **m) for p, o, f, m in rows]
    elif a.which == "surface9":
        lo, _, hi = a.seeds.partition("-")
        res = S.surface9(range(int(lo), int(hi or lo) + 1), offset=tuple(a.offset.split(",")))
        print("| offset-free | seed | min depth (m) | time broached (s) | overshoot (m) | depth RMS t>=30 (m) | max pitch | max elevator |")
        print("|---|---|---|---|---|---|---|---|")
        for of, rs in res.items():
            for i, r in enumerate(rs):
                print(f"| {of} | {int(lo) + i} | {r['min_depth_m']:.3f} | {r['time_broached_s']:.2f} | {r['overshoot']:.2f} | "
                      f"{r['rms_after_30']:.3f} | {r['max_pitch_deg']:.1f} | {r['max_elevator_deg']:.1f} |")
            print(f"| {of} | mean | {S.mean(rs, 'min_depth_m'):.3f} | {S.mean(rs, 'time_broached_s'):.2f} | "
                  f"{S.mean(rs, 'overshoot'):.2f} | {S.mean(rs, 'rms_after_30'):.3f} | | |")
        out = res
    else:
        lo, _, hi = a.seeds.partition("-")
        seeds = range(int(lo), int(hi or lo) + 1)
        res = S.issue14(seeds, noise=a.noise)
        print("| variant | heave RMSE t>=30 (m/s) | depth RMS t>=30 (m) | overshoot (m) | max pitch | max elevator | solve median (us) |")
        print("|---|---|---|---|---|---|---|")
        for label, rs in res.items():
            print(f"| {label} | {S.mean(rs, 'w_rmse_after_30'):.4f} | {S.mean(rs, 'rms_after_30'):.3f} | "
                  f"{S.mean(rs, 'overshoot'):.3f} | {max(r['max_pitch_deg'] for r in rs):.1f} | "
                  f"{max(r['max_elevator_deg'] for r in rs):.1f} | {S.mean(rs, 'solve_us_median'):.0f} |")
        out = res
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
