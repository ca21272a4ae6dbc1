"""Regenerate the golden bags under tests/data/golden (run from the repo root):

    .venv/bin/python tests/golden_tool.py            # all of them
    .venv/bin/python tests/golden_tool.py case2_default
    .venv/bin/python tests/golden_tool.py --check    # compare only, exit 1 on drift

Each golden bag is an in-process `auv-dive simulate` run (runner.simulate with
BagSink: the same topics and format as a graph run, the scenario in the
`auv_dive_scenario` record), a few seconds long, zstd-compressed by BagWriter.
tests/test_golden.py re-runs each bag's scenario and fails when the code's
estimates, commands or plant drift from it.  After an intended change of
the numbers (e.g. a new MPC default tuning), run this script and commit
tests/data/golden/ together with the change.

MANIFEST.json lists each bag's scenario, step count and size, and the
summary numbers the run ended at, so a regenerated set can be reviewed
in a diff.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GOLDEN_DIR = os.path.join(REPO, "tests", "data", "golden")


def golden_scenarios():
    """name -> Scenario of the golden set (short: a few seconds at Ts = 0.01 s)."""
    from auv_dive_msgs_py.scenario.scenario import Scenario

    return {
        # Case 1 (calm water) and Case 2 (sea state 3), default tuning, remus plant
        "case1_default": Scenario(case=1, duration=3.0),
        # (the default loop in waves is kf-wave + its load forecast, issue 24)
        "case2_default": Scenario(case=2, duration=4.0),
        # the full-order observer, with seeded sensor noise (exercises the noise stream)
        "case2_foo_noise": Scenario(case=2, observer="foo", duration=3.0, seed=7,
                                    sigma_z=0.02, sigma_theta_deg=0.2),
        # the printed configuration exactly (Hildreth, printed G), paper plant
        "case1_paper_tuning": Scenario(case=1, tuning="paper", plant="paper", duration=3.0),
        # the NROO loop in waves (the default before issue 24's kf-wave switch; --observer nroo)
        "case2_nroo": Scenario(case=2, observer="nroo", duration=3.0),
        # issue 17: a 9 N buoyant plant under the offset-free default
        "case1_buoyancy9": Scenario(case=1, buoyancy_n=9.0, duration=3.0),
    }


def record(name: str, sc, out_dir: str) -> dict:
    """Simulate `sc` into out_dir/name (a rosbag2 directory); return its manifest entry."""
    import numpy as np

    from auv_dive_sim.bagio import BagSink
    from auv_dive_sim.runner import simulate

    bag = os.path.join(out_dir, name)
    with BagSink(bag, sc) as sink:
        log = simulate(sc, sink=sink)
    size = sum(os.path.getsize(os.path.join(bag, f)) for f in os.listdir(bag))
    return {
        "scenario": sc.to_dict(), "steps": int(len(log.t)), "bytes": int(size),
        "final": {"z_m": float(log.x[-1, 2]), "theta_deg": float(np.degrees(log.x[-1, 3])),
                  "delta_cmd_deg": float(np.degrees(log.delta_cmd[-1])),
                  "max_abs_delta_cmd_deg": float(np.degrees(np.max(np.abs(log.delta_cmd))))},
    }


def check(names) -> int:
    """Compare the stored bags with fresh runs (what tests/test_golden.py does)."""
    sys.path.insert(0, os.path.join(REPO, "tests"))
    from test_golden import compare_with_inprocess  # noqa: E402

    bad = 0
    for name in names:
        problems = compare_with_inprocess(os.path.join(GOLDEN_DIR, name))
        print(f"{name}: {'ok' if not problems else 'DRIFT: ' + '; '.join(problems)}")
        bad += bool(problems)
    return 1 if bad else 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="which bags (default: all)")
    ap.add_argument("--check", action="store_true", help="compare with the stored bags, write nothing")
    args = ap.parse_args(argv)
    scen = golden_scenarios()
    names = args.names or list(scen)
    unknown = [n for n in names if n not in scen]
    if unknown:
        print(f"golden_tool: unknown golden bag(s) {', '.join(unknown)} (have {', '.join(scen)})", file=sys.stderr)
        return 2
    if args.check:
        return check(names)
    os.makedirs(GOLDEN_DIR, exist_ok=True)
    manifest_path = os.path.join(GOLDEN_DIR, "MANIFEST.json")
    manifest = {}
    if os.path.exists(manifest_path):
        with open(manifest_path, encoding="utf-8") as f:
            manifest = json.load(f).get("bags", {})
    # Written beside the golden set, then swapped in: a failed run leaves the old bags.
    with tempfile.TemporaryDirectory(prefix=".golden-", dir=GOLDEN_DIR) as tmp:
        for name in names:
            entry = record(name, scen[name], tmp)
            final = os.path.join(GOLDEN_DIR, name)
            if os.path.exists(final):
                shutil.rmtree(final)
            os.replace(os.path.join(tmp, name), final)
            manifest[name] = entry
            print(f"wrote {os.path.relpath(final, REPO)}: {entry['steps']} steps, {entry['bytes'] / 1e3:.0f} kB")
    manifest = {k: manifest[k] for k in scen if k in manifest}
    doc = {"regenerate": ".venv/bin/python tests/golden_tool.py", "bags": manifest,
           "total_bytes": sum(e["bytes"] for e in manifest.values())}
    from auv_dive_sim.rundir import write_json_atomic

    write_json_atomic(manifest_path, doc)
    print(f"total {doc['total_bytes'] / 1e3:.0f} kB in {os.path.relpath(GOLDEN_DIR, REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
