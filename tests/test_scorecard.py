"""`auv-dive scorecard` (issue 23): the plan, the paired statistics, the files, resuming."""
from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest

from conftest import assert_bad_input, run_cli

from auv_dive_sim.campaign.scorecard import CALM_ROWS, Plan, parse_controllers, parse_seeds_for
from auv_dive_sim.campaign.scorecard_report import RMS, read_bound, summarise


def test_plan_counts_and_names():
    cs = parse_controllers("mpc-nmol,mpc-nmol@paper,pid")
    assert [c["label"] for c in cs] == ["mpc-nmol", "mpc-nmol@paper", "pid"]
    assert cs[1] == {"label": "mpc-nmol@paper", "controller": "mpc-nmol", "tuning": "paper"}
    plan = Plan(cs, list(range(10)), parse_seeds_for(["pid=0-2"], [c["label"] for c in cs]))
    per = plan.runs_per_controller()
    assert len(CALM_ROWS) == 13
    assert per == {"mpc-nmol": 2 * 10 + 13, "mpc-nmol@paper": 33, "pid": 2 * 3 + 13}
    ids = [r["id"] for r in plan.runs]
    assert len(set(ids)) == len(ids)
    munk = [r["kwargs"] for r in plan.runs if r["row"] == "munk0.25"]
    assert all(k["plant_coeffs"] == "M_uw=6" for k in munk)


def test_a_column_with_its_own_observer():
    """NAME+OBSERVER: the NROO loop beside the default (kf-wave + forecast in waves)."""
    from auv_dive_msgs_py.scenario.scenario import Scenario

    cs = parse_controllers("mpc-nmol,mpc-nmol+nroo,pid@paper+foo")
    assert cs[1] == {"label": "mpc-nmol+nroo", "controller": "mpc-nmol", "observer": "nroo"}
    assert cs[2] == {"label": "pid@paper+foo", "controller": "pid", "tuning": "paper", "observer": "foo"}
    plan = Plan(cs[:2], [0])
    loops = {(r["label"], r["row"]): Scenario(**r["kwargs"]) for r in plan.runs}
    assert (loops["mpc-nmol", "case2"].observer, loops["mpc-nmol", "case2"].disturbance) == ("kf-wave", "forecast")
    assert (loops["mpc-nmol+nroo", "case2"].observer, loops["mpc-nmol+nroo", "case2"].disturbance) == ("nroo", "none")
    from auv_dive_sim.campaign.scorecard_report import _loops

    assert _loops(plan) == {"mpc-nmol": {"waves": "kf-wave + forecast", "calm": "nroo"},
                            "mpc-nmol+nroo": {"waves": "nroo", "calm": "nroo"}}


@pytest.mark.parametrize("args, needle", [
    (("--controllers", "pid,pdi"), "unknown controller 'pdi'"),
    (("--controllers", "pid,pid"), "lists a controller twice"),
    (("--controllers", "external"), "external is a foreign node"),
    (("--controllers", "pid", "--seeds-for", "nmpc=0-4"), "--seeds-for 'nmpc=0-4'"),
    (("--controllers", "pid@fast"), "unknown tuning 'fast'"),
    (("--controllers", "mpc-nmol+kalman"), "unknown observer 'kalman'"),
])
def test_bad_arguments_exit_2(tmp_path, args, needle):
    assert_bad_input(run_cli("scorecard", *args, "--out", tmp_path / "sc"), needle)
    assert not (tmp_path / "sc").exists()


def test_bad_bound_csv(tmp_path):
    p = tmp_path / "b.csv"
    p.write_text("case,seed,rms\n2,0,0.1\n")
    assert_bad_input(run_cli("scorecard", "--controllers", "pid", "--bound", p, "--out", tmp_path / "sc"),
                     "needs the columns")
    p.write_text("case,seed,depth_rms_after_30s_m,other\n2,0,0.1,x\n3,1,0.2,y\n")
    assert read_bound(str(p)) == {(2, 0): 0.1, (3, 1): 0.2}


def test_paired_statistics_on_known_rows():
    plan = Plan(parse_controllers("a:f,b:g"), [0, 1, 2, 3])
    rows = {}
    first = [0.2, 0.4, 0.3, 0.5]
    second = [0.1, 0.8, 0.15, 0.25]           # ratios 0.5, 2, 0.5, 0.5
    for lb, vals in (("a:f", first), ("b:g", second)):
        for s, v in enumerate(vals):
            for row in ("case2", "case3"):
                rid = f"{lb}{row}{s}"
                rows[rid] = {"id": rid, "label": lb, "row": row, "seed": s, "status": "ok", RMS: v}
    bound = {(2, 0): 0.1, (2, 1): 0.2}
    s = summarise(plan, rows, bound)
    p = s["paired"]["case2"]["b:g"]
    assert (p["wins"], p["losses"], p["seeds"]) == (3, 1, 4)
    assert p["ratio"]["geomean"] == pytest.approx((0.5 * 2 * 0.5 * 0.5) ** 0.25)
    lo, hi = p["ratio"]["ci95"]
    assert 0.5 <= lo <= p["ratio"]["geomean"] <= hi <= 2.0
    assert s["wave"]["case2"]["a:f"][RMS]["mean"] == pytest.approx(np.mean(first))
    b = s["bound"]["case2"]["a:f"]
    assert b["n"] == 2 and b["geomean"] == pytest.approx((2.0 * 2.0) ** 0.5)
    assert s["bound"]["case3"]["a:f"]["n"] == 0


@pytest.mark.slow
def test_scorecard_two_controllers_two_seeds_resumes(tmp_path):
    out = tmp_path / "sc"
    args = ("scorecard", "--controllers", "pid,lqr-i", "--seeds", "0-1", "--duration", "31", "--workers", "1",
            "--quiet", "--out", out)
    p = run_cli(*args)
    assert p.returncode == 0, p.stderr
    for f in ("scorecard.md", "scorecard.csv", "summary.json", "scorecard.json", "figures/case2_rms.png",
              "figures/case3_rms.png"):
        assert (out / f).is_file(), f
    with open(out / "scorecard.csv") as f:
        table = list(csv.DictReader(f))
    assert len(table) == 2 * (2 * 2 + 13) and all(r["status"] == "ok" for r in table)
    s = json.loads((out / "summary.json").read_text())
    assert s["runs_per_controller"] == {"pid": 17, "lqr-i": 17}
    pr = s["paired"]["case2"]["lqr-i"]
    assert pr["seeds"] == 2 and pr["wins"] + pr["losses"] == 2
    rms = {(r["label"], int(r["seed"])): float(r[RMS]) for r in table if r["row"] == "case2"}
    ratio = np.sqrt(rms[("lqr-i", 0)] / rms[("pid", 0)] * rms[("lqr-i", 1)] / rms[("pid", 1)])
    assert pr["ratio"]["geomean"] == pytest.approx(ratio)
    md = (out / "scorecard.md").read_text()
    assert "vs pid: wins / losses / seeds" in md and "calm, buoyancy +9 N" in md
    # resume: a removed row is the only run done again, the others are kept as they were
    rows = sorted(os.listdir(out / "rows"))
    victim = out / "rows" / rows[3]
    kept = out / "rows" / rows[0]
    before = kept.stat().st_mtime_ns
    victim.unlink()
    p = run_cli(*args)
    assert p.returncode == 0, p.stderr
    assert victim.is_file() and kept.stat().st_mtime_ns == before
    # another plan in the same directory is refused
    assert_bad_input(run_cli("scorecard", "--controllers", "pid", "--seeds", "0-1", "--out", out),
                     "holds a different scorecard")


def test_interrupted_scorecard_writes_the_report_of_finished_runs(tmp_path, monkeypatch):
    from auv_dive_sim.campaign import engines, scorecard

    def one_then_ctrl_c(tasks, on_row):
        t = tasks[0]
        on_row({"id": t["id"], "status": "ok", "error": "", "wall_s": 0.1, "cpu_s": 0.1,
                "metrics": {"depth": {"rms_after_30s_m": 0.2}}})
        raise KeyboardInterrupt

    monkeypatch.setattr(engines, "run_serial", one_then_ctrl_c)
    plan = Plan(parse_controllers("pid"), [0])
    with pytest.raises(KeyboardInterrupt):
        scorecard.run_scorecard(plan, str(tmp_path / "sc"), workers=1)
    assert "pid 1/15" in (tmp_path / "sc" / "scorecard.md").read_text()
    assert len(os.listdir(tmp_path / "sc" / "rows")) == 1


def test_issue24_targets_on_known_rows():
    """Each target flips on the number it names: 0.8x the pid's RMS, 35/45 deg, 1 m after 40 s,
    25 s and 3 deg calm, 0.05 m / 0.3 m held rows, 5 ms / 1 ms step CPU."""
    from auv_dive_sim.campaign import targets as T
    from auv_dive_sim.campaign.scorecard_report import CALM_ROWS, markdown

    plan = Plan(parse_controllers("mpc-nmol,pid"), [0, 1])
    rows = {}

    def add(lb, row, seed, **m):
        rid = f"{lb}-{row}-{seed}"
        rows[rid] = {"id": rid, "label": lb, "row": row, "seed": seed, "status": "ok", **m}

    for seed in (0, 1):
        for row in ("case2", "case3"):
            add("pid", row, seed, **{RMS: 0.2, T.OVERSHOOT: 0.7, T.BROACHED: 2.0, T.PITCH: 40.0, T.HELD: 0.5,
                                     T.CPU_P99: 50.0, T.CPU_MAX: 100.0})
            add("mpc-nmol", row, seed, **{RMS: 0.16 if row == "case2" else 0.17, T.OVERSHOOT: 0.6,
                                          T.BROACHED: 2.5, T.PITCH: 35.0 if seed else 30.0,
                                          T.HELD: 1.2 if (row, seed) == ("case3", 1) else 0.4,
                                          T.CPU_P99: 900.0, T.CPU_MAX: 5200.0 if row == "case3" else 300.0})
    calm = {"depth.settling_time_s": 25.0, "elevator.max_abs_deg": 3.0, "depth.final_error_m": 0.05, T.HELD: 0.3}
    for row in CALM_ROWS:
        add("mpc-nmol", row, 0, **calm)
        add("pid", row, 0, **{**calm, "depth.final_error_m": -0.06 if row == "fin0.5" else 0.0,
                              T.HELD: 0.31 if row == "munk1.5" else 0.1, "elevator.max_abs_deg": 3.5})
    t = summarise(plan, rows)["targets"]
    m = {k: v["met"] for k, v in t["mpc-nmol"].items()}
    assert m["case2.rms"] is True and m["case3.rms"] is False          # 0.80x and 0.85x
    assert "0.80x pid" in t["mpc-nmol"]["case2.rms"]["measured"]
    assert m["case2.overshoot"] is True and m["case2.broached"] is False
    assert m["case2.pitch"] is True                                    # mean 32.5, worst 35
    assert m["case2.held"] is True and m["case3.held"] is False        # 1.2 m on one sea
    assert m["calm.settle"] is True and m["calm.offset_free"] is True and m["calm.model_errors"] is True
    assert m["realtime"] is False                                      # a 5.2 ms step
    p = {k: v["met"] for k, v in t["pid"].items()}
    assert p["case2.rms"] is None and p["case2.pitch"] is False and p["calm.settle"] is False
    assert p["calm.offset_free"] is False and "fin0.5 0.06 m" in t["pid"]["calm.offset_free"]["measured"]
    assert p["calm.model_errors"] is False and p["realtime"] is True
    md = markdown(summarise(plan, rows))
    assert "## Issue 24 targets" in md and "**not met**: 0.85x pid" in md


def test_another_sea_for_the_wave_rows():
    """--hs / --beta: the wave rows run (and are designed for) that sea; calm rows unchanged."""
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_sim.campaign.scorecard_report import CASES_SEA, markdown

    cs = parse_controllers("mpc-nmol,pid")
    assert Scenario(case=2).Hs == CASES_SEA["Hs"] and Scenario(case=2).beta_deg == CASES_SEA["beta_deg"]
    own = Plan(cs, [0, 1])
    same = Plan(cs, [0, 1], sea={"Hs": 0.88, "beta_deg": None})
    assert same.sea == {} and same.to_json()["fingerprint"] == own.to_json()["fingerprint"]
    plan = Plan(cs, [0, 1], sea={"Hs": 1.5, "beta_deg": 90})
    assert plan.to_json()["fingerprint"] != own.to_json()["fingerprint"]
    for r in plan.runs:
        sc = Scenario(**r["kwargs"])
        if r["row"] in ("case2", "case3"):
            assert (sc.Hs, sc.beta_deg) == (1.5, 90.0)
        else:
            assert "Hs" not in r["kwargs"] and sc.case == 1
    waves = Scenario(**next(r["kwargs"] for r in plan.runs if r["label"] == "mpc-nmol" and r["row"] == "case3"))
    assert (waves.observer, waves.disturbance) == ("kf-wave", "forecast")
    rows = {f"{lb}{row}{s}": {"id": f"{lb}{row}{s}", "label": lb, "row": row, "seed": s, "status": "ok", RMS: 0.2}
            for lb in ("mpc-nmol", "pid") for row in ("case2", "case3") for s in (0, 1)}
    md = markdown(summarise(plan, rows))
    assert "in the sea Hs 1.5 m, heading 90 deg (`--hs` / `--beta`" in md
    assert "in the sea Hs 0.88 m, heading 45 deg (the cases' own)" in markdown(summarise(own, rows))


@pytest.mark.parametrize("args, needle", [
    (("--hs", "0"), "--hs must be > 0"),
    (("--hs", "nan"), "--hs must be > 0"),
    (("--beta", "inf"), "--beta must be finite"),
    (("--fin-scale", "0"), "fin_scale"),
    (("--buoyancy-n", "nan"), "buoyancy_n"),
    (("--plant-coeff", "M_uw"), "NAME=VALUE"),
    (("--plant-coeff", "X_uu=1"), "X_uu"),
])
def test_bad_sea_or_plant_exits_2(tmp_path, args, needle):
    assert_bad_input(run_cli("scorecard", "--controllers", "pid", *args, "--out", tmp_path / "sc"), needle)
    assert not (tmp_path / "sc").exists()


@pytest.mark.parametrize("args, needle", [
    (("--hs", "1.5"), "the clairvoyant bound"),
    (("--fin-scale", "0.5"), "for the nominal plant"),
])
def test_bound_refused_in_another_sea_or_plant(tmp_path, args, needle):
    p = tmp_path / "b.csv"
    p.write_text("case,seed,depth_rms_after_30s_m\n2,0,0.1\n")
    assert_bad_input(run_cli("scorecard", "--controllers", "pid", "--seeds", "0", *args, "--bound", p,
                             "--out", tmp_path / "sc"), needle)
    assert not (tmp_path / "sc" / "rows").exists()


def test_a_perturbed_plant_for_the_wave_rows():
    """--fin-scale / --buoyancy-n / --plant-coeff: the wave rows run on that plant (the controllers
    keep the design model); calm rows keep their own; the nominal values change nothing."""
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_sim.campaign.scorecard_report import markdown

    cs = parse_controllers("mpc-nmol,pid")
    own = Plan(cs, [0, 1])
    same = Plan(cs, [0, 1], plant={"fin_scale": 1.0, "buoyancy_n": 0.0, "plant_coeffs": None})
    assert same.plant == {} and same.to_json()["fingerprint"] == own.to_json()["fingerprint"]
    plan = Plan(cs, [0, 1], plant={"fin_scale": 0.25, "buoyancy_n": -9, "plant_coeffs": "M_uw=36"})
    assert plan.plant == {"fin_scale": 0.25, "buoyancy_n": -9.0, "plant_coeffs": "M_uw=36.0"}
    assert plan.to_json()["plant"] == plan.plant and plan.to_json()["fingerprint"] != own.to_json()["fingerprint"]
    for r in plan.runs:
        sc = Scenario(**r["kwargs"])
        if r["row"] in ("case2", "case3"):
            assert (sc.fin_scale, sc.buoyancy_n, sc.coeffs) == (0.25, -9.0, {"M_uw": 36.0})
        else:
            nominal = next(x for x in own.runs if x["id"] == r["id"])
            assert r["kwargs"] == nominal["kwargs"]      # the calm rows' own perturbations, unchanged
    rows = {f"{lb}{row}{s}": {"id": f"{lb}{row}{s}", "label": lb, "row": row, "seed": s, "status": "ok", RMS: 0.2}
            for lb in ("mpc-nmol", "pid") for row in ("case2", "case3") for s in (0, 1)}
    md = markdown(summarise(plan, rows))
    assert "on a perturbed plant: fin lift x0.25, B - W -9 N, M_uw=36 (`--fin-scale`" in md
    assert "perturbed plant" not in markdown(summarise(own, rows))
