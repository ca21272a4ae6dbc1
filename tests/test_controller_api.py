"""The controller and observer protocol (issue 23): a user's objects in simulate, the
registry's MODULE:FACTORY names, and the errors of bad ones."""
from __future__ import annotations

import os
import subprocess
import textwrap

import numpy as np
import pytest

from auv_dive_msgs_py.scenario.errors import BadInput
from auv_dive_msgs_py.scenario.scenario import Scenario
from auv_dive_sim.runner import simulate

from conftest import VENV_BIN, assert_bad_input, isolated_env


class Recording:
    """A protocol controller: answers with a known sequence and keeps what it was given."""

    def __init__(self, as_result=False):
        self.calls, self.out, self.resets, self.dists = [], [], 0, []
        self.as_result = as_result

    def reset(self):
        self.resets += 1

    def set_disturbance(self, d):
        self.dists.append(d)

    def step(self, xhat, ref):
        self.calls.append((np.array(xhat, float), np.array(ref, float)))
        k = len(self.calls)
        u = 0.01 * np.sin(0.05 * k)        # slow enough for the rate limit: applied exactly
        self.out.append(u)
        if self.as_result:
            from auv_dive_mpc.base import StepResult
            return StepResult(delta=u, iterations=3, converged=True, active_constraints=0, max_violation=0.0,
                              fallback=None, solve_time_us=1.0, status="mine")
        return u


@pytest.mark.parametrize("as_result", [False, True])
def test_user_controller_called_every_step_and_applied_exactly(as_result):
    c = Recording(as_result)
    sc = Scenario(case=1, duration=2.0)
    log = simulate(sc, controller=c)
    assert len(c.calls) == sc.steps == len(log.delta_cmd)
    assert c.resets == 1 and len(c.dists) == sc.steps
    assert np.array_equal(log.delta_cmd, np.array(c.out))          # the commands, bit for bit
    assert np.allclose(log.delta, c.out, rtol=0, atol=1e-15)       # inside the limits: applied as given
    assert np.array_equal(np.array([x for x, _ in c.calls]), log.xhat)  # it saw the logged estimates
    assert np.allclose([r for _, r in c.calls], [5.0, 0.0])
    if as_result:
        assert np.all(log.qp_iterations == 3)


def test_the_loop_runs_with_the_start_up_heap_frozen():
    """runtime/heap.py: the collector's passes do not walk the objects made before the loop (a
    full pass inside a step cost 20-35 ms of its CPU time); after the run they are its again."""
    import gc

    seen = []

    class Ctl:
        def step(self, x, ref):
            seen.append(gc.get_freeze_count())
            return 0.0

    before = gc.get_freeze_count()
    simulate(Scenario(case=1, duration=0.05), controller=Ctl())
    assert min(seen) > 1000 and gc.get_freeze_count() == before


def test_plain_function_object_and_user_observer():
    class Obs:
        def __init__(self):
            self.n = 0

        def update(self, y, u_prev):
            self.n += 1
            return [0.0, 0.0, y[0], y[1]]

    class Pd:
        def step(self, x, ref):     # a plain float, no reset
            return float(np.clip(0.3 * (x[3] - np.clip(-0.2 * (ref[0] - x[2]), -0.4, 0.4)), -0.5, 0.5))

    obs = Obs()
    log = simulate(Scenario(case=1, duration=30.0), controller=Pd(), observer=obs)
    assert obs.n == len(log.t)
    assert np.array_equal(log.xhat[:, 2:], log.y)             # the estimate is what update returned
    assert log.x[-1, 2] > 4.0                                  # it dives toward 5 m


@pytest.mark.parametrize("obj, needle", [
    (object(), r"controller object has no step\(\) method"),
    (type("S", (), {"step": lambda self, x, r: "up"})(), "not a float"),
    (type("S", (), {"step": lambda self, x, r: 1 / 0})(), "ZeroDivisionError"),
])
def test_bad_controller_objects(obj, needle):
    with pytest.raises(BadInput, match=needle):
        simulate(Scenario(case=1, duration=0.1), controller=obj)


def test_bad_observer_object():
    with pytest.raises(BadInput, match="no update"):
        simulate(Scenario(case=1, duration=0.1), observer=object())
    with pytest.raises(BadInput, match=r"not x_hat"):
        simulate(Scenario(case=1, duration=0.1), observer=type("O", (), {"update": lambda s, y, u: [1, 2]})())


def test_nonfinite_command_holds():
    class NanAt:
        def __init__(self):
            self.k = 0

        def step(self, x, r):
            self.k += 1
            return float("nan") if self.k == 5 else 0.001 * self.k

    log = simulate(Scenario(case=1, duration=0.1), controller=NanAt())
    assert log.delta_cmd[4] == log.delta_cmd[3] == pytest.approx(0.004)
    assert (4, "nonfinite-command") in log.fallback


MODULE = '''
import numpy as np

class Ctl:
    def __init__(self, sc):
        self.z_ref = sc.z_ref
    def step(self, x, ref):
        return float(np.clip(0.3 * (x[3] - np.clip(-0.2 * (ref[0] - x[2]), -0.4, 0.4)) + 0.6 * x[1], -0.5, 0.5))

def make(sc):
    return Ctl(sc)

def broken(sc):
    raise RuntimeError("no gains for " + sc.plant)

def nothing(sc):
    return 42

class Obs:
    def update(self, y, u):
        return [0.0, 0.0, y[0], y[1]]

def observer(sc):
    return Obs()
'''


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    (tmp_path / "my_ctl_mod.py").write_text(textwrap.dedent(MODULE))
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def test_factory_names_in_scenario(user_module):
    log = simulate(Scenario(case=1, duration=1.0, controller="my_ctl_mod:make", observer="my_ctl_mod:observer"))
    assert len(log.t) == 100 and np.array_equal(log.xhat[:, 2:], log.y)


@pytest.mark.parametrize("name, needle", [
    ("no_such_mod_xyz:make", "cannot import module 'no_such_mod_xyz'"),
    ("my_ctl_mod:missing", "has no attribute 'missing'"),
    ("my_ctl_mod:broken", "raised RuntimeError: no gains for remus"),
    ("my_ctl_mod:nothing", "returned int, which has no step() method"),
])
def test_bad_factories(user_module, name, needle):
    with pytest.raises(BadInput, match=needle.replace("(", r"\(").replace(")", r"\)")):
        simulate(Scenario(case=1, duration=0.1, controller=name))


def test_scenario_names():
    assert Scenario(controller="pkg.sub:make.inner").controller == "pkg.sub:make.inner"
    for bad in ("pkg:", "pkg", "a b:c", "pid2"):
        with pytest.raises(BadInput, match="MODULE:FACTORY"):
            Scenario(controller=bad)
    with pytest.raises(BadInput, match="launch --controller external"):
        simulate(Scenario(controller="external", duration=0.1))
    # a user's observer has no bias model: no offset-free MPC with it
    assert not Scenario(observer="m:f").offset_free_on
    with pytest.raises(BadInput, match="offset_free on"):
        Scenario(observer="m:f", offset_free="on")


def _cli(tmp_path, *args):
    env = isolated_env(PYTHONPATH=str(tmp_path))
    return subprocess.run([os.path.join(VENV_BIN, "auv-dive"), *args], capture_output=True, text=True,
                          timeout=300, env=env)


def test_cli_factory_and_errors(user_module, tmp_path):
    p = _cli(user_module, "simulate", "--case", "1", "--duration", "1", "--controller", "my_ctl_mod:make",
             "--no-figures", "--quiet", "--out", str(tmp_path / "run"))
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "run" / "metrics.json").is_file()
    assert_bad_input(_cli(user_module, "simulate", "--controller", "my_ctl_mod:broken", "--out",
                          str(tmp_path / "r2")), "raised RuntimeError")
    assert_bad_input(_cli(user_module, "simulate", "--controller", "nosuchmod:make", "--out",
                          str(tmp_path / "r3")), "cannot import module 'nosuchmod'")
    assert_bad_input(_cli(user_module, "simulate", "--controller", "pdi", "--out", str(tmp_path / "r4")),
                     "unknown controller 'pdi'", "MODULE:FACTORY")


def test_sweep_varies_controllers():
    from auv_dive_sim.campaign import SweepSpec

    spec = SweepSpec.from_flags(vary=["controller=mpc-nmol,pid,lqr-i,my_pkg.ctl:make"], seeds="0-1")
    assert [k["controller"] for k in spec.run_kwargs()] == ["mpc-nmol"] * 2 + ["pid"] * 2 + ["lqr-i"] * 2 + \
        ["my_pkg.ctl:make"] * 2
    with pytest.raises(BadInput, match="unknown controller 'pdi'"):
        SweepSpec.from_flags(vary=["controller=pid,pdi"])
