"""Issue 12, reliability second pass: one test per numbered defect (test_itemN_...).

Node tests drive a real node object in a subprocess (its own DDS participant in
the session's isolated domain, see conftest) by calling its callbacks with
messages built by the contract's builders, and read what it publishes.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import time

import numpy as np
import pytest

from conftest import VENV_BIN, assert_bad_input, isolated_env, run_cli
from reliability_tools import GOLDEN, alive, children, cli_popen, node_script, observer_session, run_observer, sim_bag, wait


def test_item1_domain_auto_isolates_and_a_held_domain_is_refused(monkeypatch, tmp_path):
    from auv_dive_msgs_py.scenario.errors import BadInput
    from auv_dive_sim.graph import isolation

    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    a = isolation.claim_domain("auto")
    b = isolation.claim_domain("auto")
    assert a.domain != b.domain and 1 <= a.domain <= 101 and 1 <= b.domain <= 101
    monkeypatch.setenv("ROS_DOMAIN_ID", str(a.domain))
    with pytest.raises(BadInput):
        isolation.claim_domain("auto")        # the caller's domain, held by another run
    with pytest.raises(BadInput):
        isolation.claim_domain(str(b.domain))
    a.release()
    assert isolation.claim_domain("auto").domain == a.domain


@pytest.mark.slow
def test_item1_bag_with_two_ground_truths_per_stamp_is_refused(tmp_path):
    from auv_dive_msgs_py.interface import contract as C
    def second_sim(sink):   # another sim's states on the same stamps (a second run in the domain)
        for k in range(0, 50):
            sink._put(C.GROUND_TRUTH, sink._cv.odometry_msg(k * 10_000_000, np.array([0.1, 0.0, 3.0, 0.1])),
                      k * 10_000_000)
    bag = sim_bag(tmp_path, extra=second_sim)
    p = run_cli("report", bag, "--out", tmp_path / "rep", "--no-figures")
    assert_bad_input(p, C.GROUND_TRUTH)
    assert not (tmp_path / "rep" / "metrics.json").exists()


def test_item1_foreign_line_names_each_second_publisher():
    from auv_dive_msgs_py.interface import contract as C
    from auv_dive_sim.nodes.sim_session import OWNED_TOPICS, foreign_line

    alone = {t: 1 for t in OWNED_TOPICS}
    assert foreign_line(alone) is None
    assert foreign_line({**alone, C.ELEVATOR_CMD: 3}) is None      # not a topic the sim owns
    line = foreign_line({**alone, C.CLOCK: 2, C.GROUND_TRUTH: 2})
    assert C.CLOCK in line and C.GROUND_TRUTH in line and C.MEASUREMENT not in line and "2 publishers" in line


@pytest.mark.slow
def test_item1_foreign_sim_in_the_domain_fails_the_launch(tmp_path):
    """A second sim publishing /clock in the run's domain: launch exits 2 naming /clock (never 0)."""
    from auv_dive_sim.graph.ros2_shim import run_command

    env = isolated_env()
    argv, env2 = run_command("auv_dive_sim", "sim_node", ["--ros-args", "-p", "wait_for:=none", "-p",
                                                          "duration:=600", "-p", "case:=1"], env)
    flog = open(tmp_path / "foreign.log", "w")
    foreign = subprocess.Popen(argv, env=env2, stdout=flog, stderr=subprocess.STDOUT)
    try:
        # the launch must start with the foreign sim in the domain: on a loaded machine its
        # start-up (imports, gains) can take longer than the whole 8 s launch
        t_end = time.monotonic() + 120.0
        while "sim_node: progress" not in (tmp_path / "foreign.log").read_text() and foreign.poll() is None:
            assert time.monotonic() < t_end, (tmp_path / "foreign.log").read_text()
            time.sleep(0.1)
        assert foreign.poll() is None, (tmp_path / "foreign.log").read_text()
        p = run_cli("launch", "--case", "1", "--duration", "8", "--out", tmp_path / "run", "--no-figures",
                    "--quiet", timeout=300)
    finally:
        foreign.send_signal(signal.SIGINT)
        try:
            foreign.wait(timeout=15)
        except subprocess.TimeoutExpired:
            foreign.kill()
            foreign.wait()
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    assert "/clock" in p.stderr
    assert not (tmp_path / "run" / "metrics.json").exists()


# --- 2. one hostile message ------------------------------------------------------------------
@pytest.mark.slow
def test_item2_report_and_replay_skip_a_malformed_command(tmp_path):
    from auv_dive_msgs_py.interface import contract as C
    bag = sim_bag(tmp_path, extra=lambda s: s._put(C.ELEVATOR_CMD, s._cv.JointState(), 500_000_000))
    p = run_cli("report", bag, "--out", tmp_path / "rep", "--no-figures")
    assert p.returncode == 0, p.stderr
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert m["skipped_messages"] == {C.ELEVATOR_CMD: {"malformed": 1}}
    assert m["constraint_violations"] == 0 and m["duration_s"] == pytest.approx(1.0)


@pytest.mark.slow
def test_item2_replay_skips_a_malformed_command(tmp_path):
    from auv_dive_msgs_py.interface import contract as C
    bag = sim_bag(tmp_path, extra=lambda s: s._put(C.ELEVATOR_CMD, s._cv.JointState(), 500_000_000))
    p = run_cli("replay", bag, "--rerun", "observer", "--out", tmp_path / "rp", "--quiet", timeout=300)
    assert p.returncode == 0, p.stderr
    r = json.loads((tmp_path / "rp" / "replay.json").read_text())
    assert r["skipped_messages"] == {C.ELEVATOR_CMD: 1} and r["steps"] == 100 and r["reproduced"]


@pytest.mark.slow
def test_item2_observer_node_ignores_and_reports_a_malformed_command():
    """The node's wiring: a JointState without 'elevator' reaches the session as malformed, is said once."""
    res = node_script("""
        from auv_dive_observer.node import ObserverNode
        n = ObserverNode(); out = capture(n)
        for k in range(20):
            if k:
                n._on_u(cv.elevator_msg((k - 1) * TS, 0.0))
            if k == 10:
                n._on_u(cv.JointState())     # hostile: no 'elevator' joint
            n._on_y(y_at(k))
        result = {'n_est': len(out['est']), 'faults': [d['values'].get('fault', '') for d in out['diag']]}
    """)
    assert res["n_est"] == 20
    assert sum("malformed_cmd" in f for f in res["faults"]) == 1


def test_item2_sim_session_counts_a_malformed_command():
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_sim.nodes.sim_session import WARN, SimSession
    from auv_dive_sim.runner import build_plant

    sc = Scenario(case=1, duration=0.05)
    s = SimSession(sc, *build_plant(sc))
    d1, d2 = s.on_malformed("JointState has no 'elevator' joint"), s.on_malformed("again")
    assert d1.level == WARN and d1.values["fault"] == "malformed_cmd" and d2.values["malformed_messages"] == 2
    while not s.done:          # the run goes on, on the held command
        s.sample()
        s.step()
    assert s.completion("lockstep", 1.0).values["malformed_messages"] == 2


# --- observer sessions as the node builds them (no ROS: milliseconds) ---------------------------------


def test_item3_observer_uses_the_command_the_actuator_applies():
    s = observer_session()
    est, faults = run_observer(s, range(100), u=lambda k: {0: 1e6, 1: float("nan")}.get(k, 0.0))
    x = np.array([est[k] for k in range(100)])
    w, q, z, theta = np.max(np.abs(x), axis=0)
    # truth: at rest at the surface; one 1e6 rad command gave w = -6254 m/s, z = -62.5 m before
    assert w < 0.5 and z < 0.2, (w, z)
    assert "cmd_limited" in faults[1] and "nonfinite_cmd" in faults[2]
    # the actuator moved 5 deg/s x 10 ms toward 1e6 rad, then held (NaN), then went back toward 0
    assert s.actuator.delta == 0.0


def test_item3_actuator_is_the_plants():
    from auv_dive_msgs_py.vehicle.actuator import ActuatorGuard
    from auv_dive_sim.physics.plant import make_plant

    rng = np.random.default_rng(3)
    cmds = np.concatenate([rng.uniform(-1.0, 1.0, 200), [np.nan, 1e6, -1e6, np.inf], rng.normal(0, 0.01, 50)])
    plant = make_plant("paper", Ts=0.01)
    guard = ActuatorGuard(0.01)
    for c in cmds:
        plant.step(c)
        u, _ = guard.apply(c)
        assert u == plant.delta      # bit for bit: one model


# --- 4. four-terminal recipe ------------------------------------------------------------------
def test_item4_no_invented_violation_at_a_cut_start():
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_sim.metrics import compute_metrics
    from auv_dive_sim.runner import RunLog

    sc = Scenario(case=1, duration=1.0)
    K = 50
    t = (np.arange(K) + 30) * sc.Ts            # the recording starts at t = 0.3 s
    cmd = np.full(K, 0.05)                      # a steady 2.9 deg command, |du| = 0 throughout
    x = np.zeros((K, 4))
    log = RunLog(scenario=sc, t=t, x=x, y=x[:, 2:], xhat=x, delta_cmd=cmd, delta=cmd, wave=np.zeros((K, 2)),
                 solve_time_us=np.zeros(K), qp_iterations=np.zeros(K, int), converged=np.ones(K, bool),
                 max_violation=np.zeros(K), fallback=[])
    assert compute_metrics(log, rate_max_rad_s=np.deg2rad(5.0))["constraint_violations"] == 0


@pytest.mark.slow
def test_item4_recorder_started_late_says_so_unless_the_sim_waits(tmp_path):
    from auv_dive_sim.graph.launcher import write_params
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_sim.graph.ros2_shim import run_command

    # The late recorder needs a run still going when it (and the echo before it) has started: a
    # real-time run of 8 s lasts 8 s of wall time whatever the machine (a lockstep run's wall time
    # is its CPU time: 60 s of Case 1 took 8-40 s here, and cost that much CPU).
    params = {"lockstep": write_params(str(tmp_path / "params_lockstep.yaml"), Scenario(case=1, duration=20.0),
                                       "lockstep"),
              "realtime": write_params(str(tmp_path / "params_realtime.yaml"), Scenario(case=1, duration=8.0),
                                       "realtime")}
    env = isolated_env()

    def start(pkg, exe, *p, mode="lockstep"):
        argv, e = run_command(pkg, exe, ["--ros-args", "--params-file", params[mode],
                                         *sum((["-p", a] for a in p), [])], env)
        return subprocess.Popen(argv, env=e, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    rcs = {}
    for wait_for in ("observer,mpc", "observer,mpc,recorder"):
        d = "realtime" if wait_for == "observer,mpc" else "lockstep"
        procs = [start("auv_dive_sim", "sim_node", f"wait_for:={wait_for}", mode=d),
                 start("auv_dive_observer", "observer_node", mode=d),
                 start("auv_dive_mpc", "mpc_node", mode=d)]
        try:
            if wait_for == "observer,mpc":
                # the recipe's terminals started seconds apart: the run is going when the recorder comes
                subprocess.run([os.path.join(VENV_BIN, "ros2"), "topic", "echo", "/clock", "--once"], env=env,
                               capture_output=True, timeout=120)
            else:
                time.sleep(3.0)   # the recorder comes seconds after the nodes: the sim waits for it
            # the late one lacks the start's messages: 1 s of grace after the completion, not 10
            rec = start("auv_dive_sim", "recorder", f"bag:={tmp_path / wait_for.replace(',', '_')}",
                        f"use_sim_time:={'true' if d == 'lockstep' else 'false'}",
                        f"complete_grace_s:={1.0 if d == 'realtime' else 10.0:g}", mode=d)
            procs.append(rec)
            procs[0].wait(timeout=240)         # the sim finishes the run
            try:
                rec_out, _ = rec.communicate(timeout=30)
            except subprocess.TimeoutExpired:  # it never saw the completion: stop it as a user would
                rec.send_signal(signal.SIGINT)
                rec_out, _ = rec.communicate(timeout=30)
            rcs[wait_for] = (rec.returncode, rec_out)
        finally:
            for p in procs:
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            for p in procs:
                try:
                    p.wait(timeout=15)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
    late, waited = rcs["observer,mpc"], rcs["observer,mpc,recorder"]
    assert late[0] != 0 or "missed the start" in late[1], late
    assert waited[0] == 0, waited
    p = run_cli("report", tmp_path / "observer_mpc_recorder", "--out", tmp_path / "rep", "--no-figures")
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert p.returncode == 0 and not m["truncated"] and m["duration_s"] == pytest.approx(20.0)


# --- 5. report overwrote a run -------------------------------------------------------------------
@pytest.mark.slow
def test_item5_report_refuses_a_non_empty_out_unless_forced(tmp_path):
    out = tmp_path / "existing_run"
    out.mkdir()
    (out / "metrics.json").write_text('{"mine": 1}\n')
    p = run_cli("report", GOLDEN, "--out", out, "--no-figures")
    assert_bad_input(p, str(out))
    assert json.loads((out / "metrics.json").read_text()) == {"mine": 1}
    p = run_cli("report", GOLDEN, "--out", out, "--no-figures", "--force")
    assert p.returncode == 0, p.stderr
    assert "constraint_violations" in json.loads((out / "metrics.json").read_text())


# --- 6. SIGHUP and orphans -----------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGHUP, signal.SIGKILL])
def test_item6_children_die_with_a_hung_up_or_killed_replay(tmp_path, sig):
    # 30 s of samples: the replay (~500 steps/s) is still running when the signal comes
    # (the 3 s golden bag was often replayed before it, and the signal met an exiting process)
    bag = sim_bag(tmp_path, duration=30.0)
    p = cli_popen("replay", bag, "--rerun", "observer", "--out", tmp_path / "rp", "--quiet")
    try:
        assert wait(lambda: children(p.pid), 60), "replay started no node"
        kids = children(p.pid)
        time.sleep(2.0)
        p.send_signal(sig)
        p.wait(timeout=60)
        gone = wait(lambda: not any(alive(c) for c in kids), 30)
    finally:
        if p.poll() is None:
            p.kill()
        for c in children(p.pid):
            os.kill(c, signal.SIGKILL)
    if sig == signal.SIGHUP:
        assert p.returncode != -signal.SIGHUP, "SIGHUP killed the replay without clean-up"
    assert gone, f"orphans left: {[c for c in kids if alive(c)]}"


# --- 7. observer faults in metrics from bags ------------------------------------------------------
