"""Start the node graph (sim, observer, MPC, recorder) as separate processes, the `ros2 run` way.

``run_graph(sc, out_dir, mode)`` resolves each executable exactly as
``ros2 run PKG EXE`` does (``ros2_shim.run_command``: ament index lookup in
a sourced-workspace environment), passes the scenario as one params file
(``out_dir/params.yaml``, section ``/**`` so every node reads the same
values) plus a few node-specific ``-p name:=value`` arguments, and waits:

1. all four start together; the sim waits until the observer, MPC and
   recorder are in the graph (see sim_node), so start order does not matter;
2. the sim runs K steps, announces 'complete' on /auv/sim/diagnostics with
   the message counts to expect, and exits 0;
3. the recorder stops itself once it holds those counts and closes the bag;
4. the observer and MPC are then stopped by SIGINT (SIGTERM after
   ``grace_s``, SIGKILL after as long again).

Any failure, timeout, KeyboardInterrupt or SIGTERM of the caller stops every
process the same way, in a ``finally``.  The bag is written to
``out_dir/.partial/bag`` and moved to ``out_dir/bag`` only when the run
completed, so ``out_dir/bag`` is always a whole bag.  ROS_DOMAIN_ID and the
discovery settings are the caller's (never overridden).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import threading
import time
from typing import Dict, List, Optional

from auv_dive_msgs_py.errors import BadInput
from auv_dive_msgs_py.node_common import check_mode
from auv_dive_msgs_py.scenario import Scenario

from .ros2_shim import ShimError, run_command

#: role -> (package, executable)
NODES = {
    'recorder': ('auv_dive_sim', 'recorder'),
    'observer': ('auv_dive_observer', 'observer_node'),
    'mpc': ('auv_dive_mpc', 'mpc_node'),
    'sim': ('auv_dive_sim', 'sim_node'),
}


def write_params(path: str, sc: Scenario, mode: str) -> str:
    """The params file every node reads: all Scenario fields + mode under ``/**``."""
    import yaml

    params = {**sc.to_dict(), 'mode': mode}
    with open(path, 'w', encoding='utf-8') as f:
        yaml.safe_dump({'/**': {'ros__parameters': params}}, f, sort_keys=False)
    return path


def _default_timeout(sc: Scenario, mode: str) -> float:
    # graph start-up and ready wait (<= 60 s) + the run: lockstep at >= 20 steps/s
    run = sc.steps / 20.0 if mode == 'lockstep' else 2.0 * sc.duration
    return 90.0 + run


def _stop(procs: Dict[str, subprocess.Popen], names: List[str], grace_s: float) -> None:
    """SIGINT, then SIGTERM after grace_s, then SIGKILL; waits for each (never leaves one behind)."""
    live = [n for n in names if procs.get(n) is not None and procs[n].poll() is None]
    for sig, wait in ((signal.SIGINT, grace_s), (signal.SIGTERM, grace_s), (signal.SIGKILL, 10.0)):
        for n in live:
            try:
                procs[n].send_signal(sig)
            except ProcessLookupError:
                pass
        t_end = time.monotonic() + wait
        while time.monotonic() < t_end and any(procs[n].poll() is None for n in live):
            time.sleep(0.05)
        live = [n for n in live if procs[n].poll() is None]
        if not live:
            return


def _log_tail(path: str, n: int = 15) -> str:
    try:
        with open(path, encoding='utf-8', errors='replace') as f:
            return ''.join(f.readlines()[-n:])
    except OSError:
        return ''


def _bad_input_line(path: str, exe: str) -> Optional[str]:
    try:
        with open(path, encoding='utf-8', errors='replace') as f:
            lines = [ln.strip() for ln in f if ln.strip().startswith(f'{exe}: ')]
    except OSError:
        return None
    return lines[-1] if lines else None


def run_graph(sc: Scenario, out_dir: str, mode: str = 'lockstep', timeout_s: Optional[float] = None,
              extra_env: Optional[Dict[str, str]] = None, grace_s: float = 5.0) -> dict:
    """Run the four-node graph for ``sc``; leave ``out_dir/bag`` (complete) and return a summary.

    Summary keys: mode, steps, bag, params_file, logs {role: path},
    returncodes {role: rc}, wall_s, topics {topic: count} (from the bag),
    sim (the values of the sim's final 'complete' status: timeouts, retries,
    steps_per_s, and in real time the tick lateness).
    Raises BadInput (a node rejected a parameter: its one line), or
    RuntimeError (a node failed, or the run timed out; the logs are named).
    """
    check_mode(mode)
    if not isinstance(sc, Scenario):
        raise BadInput(f'run_graph needs a Scenario, got {type(sc).__name__}')
    out_dir = os.path.abspath(out_dir)
    final_bag = os.path.join(out_dir, 'bag')
    if os.path.exists(final_bag) and (not os.path.isdir(final_bag) or os.listdir(final_bag)):
        raise BadInput(f'{final_bag} exists: choose another --out')
    os.makedirs(out_dir, exist_ok=True)
    staging = os.path.join(out_dir, '.partial')
    shutil.rmtree(staging, ignore_errors=True)
    os.makedirs(staging)
    tmp_bag = os.path.join(staging, 'bag')
    log_dir = os.path.join(out_dir, 'logs')
    os.makedirs(log_dir, exist_ok=True)
    params = write_params(os.path.join(out_dir, 'params.yaml'), sc, mode)

    base = dict(os.environ)
    base.update({k: str(v) for k, v in (extra_env or {}).items()})
    base.setdefault('OPENBLAS_NUM_THREADS', '1')
    base['PYTHONUNBUFFERED'] = '1'
    sim_time = 'true' if mode == 'lockstep' else 'false'
    node_args = {
        'recorder': [f'bag:={tmp_bag}', f'use_sim_time:={sim_time}'],
        'observer': [f'use_sim_time:={sim_time}'],
        'mpc': [f'use_sim_time:={sim_time}'],
        'sim': ['wait_for:=observer,mpc,recorder'],
    }
    cmds = {}
    for role, (pkg, exe) in NODES.items():
        args = ['--ros-args', '--params-file', params]
        for a in node_args[role]:
            args += ['-p', a]
        try:
            cmds[role] = run_command(pkg, exe, args, base)
        except ShimError as e:
            raise RuntimeError(f'cannot start {pkg} {exe}: {e} (run `make build`)') from None

    logs = {role: os.path.join(log_dir, f'{role}.log') for role in NODES}
    procs: Dict[str, subprocess.Popen] = {}
    deadline = time.monotonic() + (timeout_s if timeout_s is not None else _default_timeout(sc, mode))
    t0 = time.monotonic()
    prev_term = None
    if threading.current_thread() is threading.main_thread():
        def _on_term(signum, frame):
            raise KeyboardInterrupt
        prev_term = signal.signal(signal.SIGTERM, _on_term)
    ok = False
    try:
        for role, (argv, env) in cmds.items():
            with open(logs[role], 'w', encoding='utf-8') as log:
                # own session: a terminal's Ctrl-C reaches the launcher, which stops them in order
                procs[role] = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT,
                                               stdin=subprocess.DEVNULL, start_new_session=True)
        t_sim_done = None
        while True:
            time.sleep(0.05)
            rcs = {r: p.poll() for r, p in procs.items()}
            for role, rc in rcs.items():
                if rc is None or rc == 0 and role in ('sim', 'recorder'):
                    continue
                exe = NODES[role][1]
                line = _bad_input_line(logs[role], exe) if rc == 2 else None
                if line:
                    raise BadInput(line)
                raise RuntimeError(f'{exe} exited with {rc} (log {logs[role]}):\n{_log_tail(logs[role])}')
            if rcs['sim'] == 0 and t_sim_done is None:
                t_sim_done = time.monotonic()
            if rcs['recorder'] == 0:
                # The sim may still be waiting for its last acknowledgements.
                try:
                    rc_sim = procs['sim'].wait(timeout=15.0)
                except subprocess.TimeoutExpired:
                    rc_sim = None
                if rc_sim != 0:
                    raise RuntimeError(f'recorder stopped before the sim finished (logs in {log_dir})')
                break
            if t_sim_done is not None and time.monotonic() - t_sim_done > 30.0:
                _stop(procs, ['recorder'], grace_s)  # it closes the bag on SIGINT
                break
            if time.monotonic() > deadline:
                raise RuntimeError(f'graph run timed out after {time.monotonic() - t0:.0f} s '
                                   f'(logs in {log_dir})')
        ok = True
    finally:
        _stop(procs, ['sim', 'observer', 'mpc', 'recorder'], grace_s)
        if prev_term is not None:
            signal.signal(signal.SIGTERM, prev_term)
    wall = time.monotonic() - t0
    rcs = {r: p.returncode for r, p in procs.items()}
    if not ok:  # pragma: no cover - raised above
        raise RuntimeError('graph run failed')
    if not os.path.isfile(os.path.join(tmp_bag, 'metadata.yaml')):
        raise RuntimeError(f'the recorder left no complete bag (log {logs["recorder"]})')
    os.replace(tmp_bag, final_bag)
    shutil.rmtree(staging, ignore_errors=True)
    return {'mode': mode, 'steps': sc.steps, 'bag': final_bag, 'params_file': params, 'logs': logs,
            'returncodes': rcs, 'wall_s': wall, **_bag_facts(final_bag)}


def _bag_facts(bag: str) -> dict:
    """Per-topic counts and the sim's final status, read back from the bag."""
    from auv_dive_msgs_py import bag as B
    from auv_dive_msgs_py import contract as C
    from auv_dive_msgs_py import convert as cv

    summary = B.bag_summary(bag)
    topics = {t: int(v.get('count', 0)) for t, v in summary.get('topics', {}).items()}
    sim = {}
    for topic, _, _, _, msg in B.read_messages(bag, topics=[C.SIM_DIAGNOSTICS]):
        d = cv.diagnostics_to_dict(msg)
        if d['message'] in ('complete', 'stopped'):
            sim = d['values']
    return {'topics': topics, 'sim': sim}
