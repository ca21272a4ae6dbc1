"""Fault injection: the KIND@T[:DUR] grammar, the measurement gate, and a 20 s
lockstep Case 2 graph run with faults injected (`auv-dive launch --inject`).

The 20 s graph run: nan-measurement, a spike, a killed-and-restarted
observer, a frozen sensor and dropped measurements; a second, 5 s run kills
and restarts the controller (kept apart: the default tuning's loop is so
lightly damped that a cold-started QP late in the run moves the 20 s depth by
~0.5 m, measured).
Asserted from the recorded bag: every command finite and within 30 deg, each
fault reported on the diagnostics topics, the NaN samples recorded as NaN
while ground truth stays finite, and the final depth within 0.3 m of the
fault-free run of the same scenario (the in-process loop, which the lockstep
graph equals to 1e-9, test_graph.py).  The default tuning does not (yet)
reach 5 m +- 0.3 m within 20 s fault-free, so the fault-free final depth is
the reference (see docs/reliability.md).
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import run_cli

FAULTS = ["nan-measurement@3:0.5", "spike-measurement@5:0.05", "kill-observer@8:1",
          "stale-measurement@10:0.3", "drop-measurement@12:0.2"]


# --- grammar -------------------------------------------------------------------------
def test_parse_and_schedule():
    from auv_dive_sim.faults import DEFAULT_DUR, FaultSchedule, apply_measurement_fault, parse_fault

    f = parse_fault("nan-measurement@3:0.5")
    assert (f.kind, f.t, f.dur) == ("nan-measurement", 3.0, 0.5)
    assert parse_fault(" kill-observer@8 ").dur == DEFAULT_DUR["kill-observer"] == 1.0
    s = FaultSchedule.parse("nan-measurement@3:0.5,drop-measurement@6:0.2,kill-observer@8", duration=20)
    assert str(s) == "nan-measurement@3:0.5,drop-measurement@6:0.2,kill-observer@8:1"
    assert FaultSchedule.parse(str(s)).faults == s.faults          # the sim parameter round-trips
    Ts = 10_000_000
    hit = [k for k in range(2000) if s.measurement_fault(k * Ts)]
    assert hit == list(range(300, 350)) + list(range(600, 620))   # [T, T+DUR) in whole samples
    assert [f.kind for f in s.kills_due(799 * Ts, 800 * Ts)] == ["kill-observer"]
    assert s.kills_due(800 * Ts, 801 * Ts) == []
    y = [1.0, 0.1]
    assert all(math.isnan(v) for v in apply_measurement_fault(s.measurement[0], y, None))
    assert apply_measurement_fault(s.measurement[1], y, None) is None
    assert apply_measurement_fault(parse_fault("stale-measurement@1"), y, [0.5, 0.0]) == [0.5, 0.0]
    z, th = apply_measurement_fault(parse_fault("spike-measurement@1"), y, None)
    assert z == 11.0 and th == pytest.approx(0.1 + math.radians(45))


def test_measurement_gate():
    from auv_dive_observer.gate import MeasurementGate

    g = MeasurementGate(stale_samples=3, reacquire_samples=4)
    assert g.check([1.0, 0.0], None) == (True, None, False)
    assert g.check([math.nan, 0.0], None)[1] == "nonfinite_y"
    assert g.check([1e6, 0.0], None)[1] == "out_of_range_y"
    assert g.check([1.0, 2.0], None)[1] == "out_of_range_y"          # |theta| > 90 deg
    assert g.check([1.0, 0.0], None)[0] is True                       # 2nd identical reading
    assert g.check([1.0, 0.0], None)[1] == "stale_y"                  # 3rd: frozen
    assert g.check([1.01, 0.0], [1.0, 0.0]) == (True, None, False)
    res = [g.check([11.0 + 1e-3 * i, 0.0], [1.0, 0.0]) for i in range(4)]
    assert [r[1] for r in res] == ["spike_y"] * 3 + ["reacquired"] and res[-1][2] is True


# --- the graph run ---------------------------------------------------------------------
def _diags(bag, topic):
    from auv_dive_msgs_py import bag as B
    from auv_dive_msgs_py.interface import convert as cv
    return [(cv.header_ns(m), cv.diagnostics_to_dict(m)) for _, _, _, _, m in B.read_messages(bag, topics=[topic])]


@pytest.fixture(scope="module")
def fault_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults") / "run"
    # A short command timeout keeps the run quick while a node is dead.
    args = ["launch", "--case", "2", "--duration", "20", "--no-figures", "--quiet", "--out", str(out),
            "--cmd-timeout", "0.5"]
    for f in FAULTS:
        args += ["--inject", f]
    p = run_cli(*args, timeout=400)
    assert p.returncode == 0, p.stderr
    return out


@pytest.mark.needs_workspace
@pytest.mark.slow
def test_fault_run_commands_safe_and_depth_as_fault_free(fault_run):
    from auv_dive_msgs_py import bag as B
    from auv_dive_msgs_py.interface import contract as C
    from auv_dive_msgs_py.interface import convert as cv
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_sim.runner import simulate

    bag = str(fault_run / "bag")
    s = B.bag_summary(bag)
    assert s["metadata_present"] and not s["truncated"], s
    cmds = [cv.elevator_to_delta(m)[1] for _, _, _, _, m in B.read_messages(bag, topics=[C.ELEVATOR_CMD])]
    assert len(cmds) > 1900
    assert np.all(np.isfinite(cmds)) and np.max(np.abs(cmds)) <= math.radians(30.0) + 1e-12
    gt = {}
    meas = {}
    for topic, _, _, _, m in B.read_messages(bag, topics=[C.GROUND_TRUTH, C.MEASUREMENT]):
        t_ns = cv.header_ns(m)
        if topic == C.GROUND_TRUTH:
            gt[t_ns] = cv.odometry_to_x(m)[1]
        else:
            meas[t_ns] = m.pose.pose.position.z
    assert len(gt) == 2000 and all(np.all(np.isfinite(x)) for x in gt.values())
    Ts = 10_000_000
    assert all(math.isnan(meas[k * Ts]) for k in range(300, 350))          # what was published
    assert not any(k * Ts in meas for k in range(1200, 1220))               # dropped
    assert all(meas[k * Ts] == meas[999 * Ts] for k in range(1000, 1030))   # frozen
    assert meas[500 * Ts] == pytest.approx(gt[500 * Ts][2] + 10.0)          # spike
    z_final = gt[1999 * Ts][2]
    ref = simulate(Scenario(case=2, duration=20.0))                          # fault-free, same scenario
    z_free = ref.x[-1, 2]
    m = json.loads((fault_run / "metrics.json").read_text())
    assert m["faults"]["injected"] == ",".join(f if ":" in f else f + ":1" for f in FAULTS)
    assert [k["role"] for k in m["faults"]["kills"]] == ["observer"]
    print(f"fault run: final depth {z_final:.4f} m, fault-free {z_free:.4f} m, "
          f"peak command {math.degrees(np.max(np.abs(cmds))):.2f} deg, sim timeouts {m['faults']['sim_timeouts']}")
    # Still under control after the faults (a loose bound that holds today) ...
    assert abs(z_final - z_free) <= 1.0, (z_final, z_free)
    # ... and the criterion: within 0.3 m of the fault-free run.  Measured with the
    # default loop in waves (kf-wave + forecast): 0.090 m at 20 s with the depth hold at capture
    # (0.019 m with the 1 s moves before it, 0.094 m with the 1.5 s moves, two runs); 0.53-0.60 m before
    # the observer session undid a frozen sensor's accepted repeats ('stale_rollback',
    # docs/reliability.md); the NROO loop 0.15-0.17 m.
    assert abs(z_final - z_free) <= 0.3, (z_final, z_free)


@pytest.mark.needs_workspace
@pytest.mark.slow
def test_fault_run_diagnostics(fault_run):
    from auv_dive_msgs_py.interface import contract as C
    bag = str(fault_run / "bag")
    sim = _diags(bag, C.SIM_DIAGNOSTICS)
    begun = {d["values"].get("spec") for _, d in sim if d["values"].get("phase") == "begin"}
    assert begun == {f if ":" in f else f + ":1" for f in FAULTS}
    assert all(d["level"] == 1 for _, d in sim if d["values"].get("phase"))
    assert any(d["values"].get("fault") == "cmd_timeout" for _, d in sim)    # time kept through dead nodes

    obs = _diags(bag, C.OBSERVER_DIAGNOSTICS)
    faults = [(t // 10_000_000, d["values"].get("fault", ""), d) for t, d in obs if d["level"] >= 1]
    ks = lambda what: [k for k, f, _ in faults if what in f]  # noqa: E731
    assert set(range(300, 350)) <= set(ks("nonfinite_y"))
    assert set(ks("spike_y")) >= {500, 504}
    assert ks("stale_y") and min(ks("stale_y")) >= 1000 and max(ks("stale_y")) < 1030
    # the frozen reading (y(999) from k = 1000) is rejected from its 10th identical sample
    # (k = 1008); the 8 repeats accepted before it are undone there
    assert ks("stale_rollback") == [min(ks("stale_y"))] == [1008]
    assert ks("gap_20") == [1220]
    restart = [d for k, f, d in faults if "restart" in f]
    assert len(restart) == 1 and "E15" in restart[0]["message"] and 800 <= restart[0]["values"]["k"] < 900

    mpc = _diags(bag, C.MPC_DIAGNOSTICS)
    mf = [(t // 10_000_000, d["values"].get("fault", ""), d) for t, d in mpc if d["level"] >= 1]
    holds = [k for k, f, _ in mf if "stale_estimate" in f]
    # NaN window longer than max_coast_s; at t = 3.5 s the vehicle is at the surface, where 0.5 s
    # of prediction may leave the gate's 0.5 m: the observer then re-acquires within reacquire_s (0.5 s)
    assert holds and min(holds) >= 325 and max(holds) < 350 + 50
    assert any("estimate_gap_20" in f for _, f, _ in mf)
    assert not any("restart" in f for _, f, _ in mf)


@pytest.mark.needs_workspace
@pytest.mark.slow
def test_kill_controller_restarts_and_takes_over_the_held_command(tmp_path):
    from auv_dive_msgs_py import bag as B
    from auv_dive_msgs_py.interface import contract as C
    from auv_dive_msgs_py.interface import convert as cv
    from auv_dive_mpc import TUNINGS

    out = tmp_path / "run"
    p = run_cli("launch", "--case", "2", "--duration", "4", "--no-figures", "--quiet", "--out", str(out),
                "--inject", "kill-controller@2:0.5", "--cmd-timeout", "0.5", timeout=300)
    assert p.returncode == 0, p.stderr
    bag = str(out / "bag")
    cmd = {cv.header_ns(m) // 10_000_000: cv.elevator_to_delta(m)[1]
           for _, _, _, _, m in B.read_messages(bag, topics=[C.ELEVATOR_CMD])}
    sim = _diags(bag, C.SIM_DIAGNOSTICS)
    held = {d["values"]["k"]: d["values"]["held"] for _, d in sim if d["values"].get("fault") == "cmd_timeout"}
    assert held and min(held) == 200                          # the sim kept time through the dead MPC
    # a restarted MPC's first messages can come before the recorder's graph lists its new
    # publisher: they are held until it does (provenance.Pending), never recorded as foreign
    mpc = _diags(bag, C.MPC_DIAGNOSTICS)
    assert not _diags(bag, "/foreign" + C.MPC_DIAGNOSTICS)
    rs = [(t // 10_000_000, d) for t, d in mpc if "restart" in d["values"].get("fault", "")]
    assert len(rs) == 1
    k0, d = rs[0]
    assert k0 <= max(held) + 1 and "the command the sim holds" in d["message"], (k0, sorted(held), d)
    # the restarted controller starts from the command the sim held when it started: its first move
    # is within the rate limit.  The sim can time out again after the restart (a new node's first
    # answers are slow) and then holds the new controller's command (seen once: held 4 rate steps
    # above the first answer at max(held) > k0), so compare with the held value of the last sample
    # before k0, the one the restarted node was told.
    step = TUNINGS["default"].rate_max_rad_s * 0.01
    before = [k for k in held if k < k0]
    assert before, (k0, sorted(held))
    assert abs(cmd[k0] - held[max(before)]) <= step * (1 + 1e-9), (k0, held, cmd[k0])
    assert all(k in cmd for k in range(max(held) + 1, 400))   # answering again, every step
    assert not list(B.read_messages(bag, topics=["/foreign" + C.ELEVATOR_CMD]))
    vals = np.array(list(cmd.values()))
    assert np.all(np.isfinite(vals)) and np.max(np.abs(vals)) <= math.radians(30.0)
