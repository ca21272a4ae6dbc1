"""A node that hangs says where, and never waits for SIGKILL (node_main, procs.stop).

CI once saw the MPC node of a completed lockstep run ignore SIGINT and SIGTERM
until the launcher's SIGKILL, with nothing in its log.  These tests run
node_main in a subprocess with a stand-in node (rclpy is initialised, no DDS
participant is made) and check the three defences:

* SIGUSR1 writes every thread's stack to stderr and the node goes on;
* the rclpy teardown after the node's work is bounded (TEARDOWN_S): past it the
  stacks go to stderr and the process exits with its run's code (0 here) if the stuck
  call released the GIL, else with 1 at 2 TEARDOWN_S; the node's own close() has run;
* procs.stop sends SIGUSR1 to a node still running grace_s after SIGINT, so the
  stack of a stuck node is in its log before it is killed.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import isolated_env

ENV = isolated_env()

FAKE_NODE = r'''
import gc, sys, time
from auv_dive_msgs_py.runtime.loop import node_main

MODE = sys.argv[1]


class StandIn:
    """run/close/destroy_node as node_main calls them; MODE chooses where it hangs."""

    def run(self, stop):
        # the start-up heap is out of the collector's passes (runtime/heap.py)
        print('running frozen' if gc.get_freeze_count() > 1000 else 'running', flush=True)
        while not stop or MODE == 'stuck_in_run':
            time.sleep(0.01)
        return 0

    def close(self):
        print('closed', flush=True)

    def destroy_node(self):
        if MODE == 'stuck_in_teardown':
            time.sleep(120)                  # blocked with the GIL released
        elif MODE == 'stuck_in_teardown_gil':
            import ctypes
            ctypes.PyDLL(None).sleep(120)    # libc sleep with the GIL held


sys.exit(node_main('stand_in', lambda argv, stop: StandIn(), ['stand_in']))
'''


def _start(mode, stdout=subprocess.PIPE, stderr=subprocess.PIPE):
    p = subprocess.Popen([sys.executable, '-c', FAKE_NODE, mode], env=ENV, stdout=stdout, stderr=stderr,
                         text=True, start_new_session=True)
    line = p.stdout.readline() if stdout is subprocess.PIPE else None
    return p, line


def _wait_for(path, needle, timeout=30.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        with open(path, encoding='utf-8', errors='replace') as f:
            if needle in f.read():
                return True
        time.sleep(0.05)
    return False


def _finish(p, timeout):
    try:
        out, err = p.communicate(timeout=timeout)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    return out, err


def test_sigusr1_writes_the_stacks_and_the_node_goes_on():
    p, line = _start('clean')
    try:
        assert line.strip() == 'running frozen'
        p.send_signal(signal.SIGUSR1)
        time.sleep(0.5)
        assert p.poll() is None      # still running after the dump
        p.send_signal(signal.SIGINT)
        out, err = _finish(p, 20.0)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 0, err
    assert 'in run' in err and 'most recent call first' in err, err   # faulthandler's stack of run()
    assert 'closed' in out
    assert 'Timeout' not in err


@pytest.mark.slow
@pytest.mark.parametrize("mode, rc, after", [("stuck_in_teardown", 0, 1), ("stuck_in_teardown_gil", 1, 2)])
def test_a_hanging_teardown_is_cut_short_with_its_stack(mode, rc, after):
    from auv_dive_msgs_py.runtime.loop import TEARDOWN_S

    p, line = _start(mode)
    try:
        assert line.strip() == 'running frozen'
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        out, err = _finish(p, 2 * TEARDOWN_S + 20.0)
        waited = time.monotonic() - t0
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == rc, (p.returncode, err)
    assert 'closed' in out                      # the node's own close() was not cut short
    assert 'in destroy_node' in err, err        # where it hung
    if rc == 0:
        assert 'stand_in: rclpy teardown still running after' in err, err
    else:
        assert 'Timeout' in err, err            # faulthandler's own dump, then exit 1
    assert after * TEARDOWN_S - 0.5 < waited < after * TEARDOWN_S + 15.0, waited


def test_stop_dumps_the_stack_of_a_stuck_node_into_its_log(tmp_path):
    from auv_dive_sim.graph import procs as P

    log = tmp_path / 'stand_in.log'
    with open(log, 'w', encoding='utf-8') as f:
        p = subprocess.Popen([sys.executable, '-c', FAKE_NODE, 'stuck_in_run'], env=ENV, stdout=f,
                             stderr=subprocess.STDOUT, start_new_session=True)
    try:
        assert _wait_for(log, 'running')
        P.stop({'stand_in': p}, ['stand_in'], grace_s=0.5)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == -signal.SIGKILL   # it ignored SIGINT and SIGTERM (flags it never reads)
    text = log.read_text()
    assert 'in run' in text and 'most recent call first' in text, text
