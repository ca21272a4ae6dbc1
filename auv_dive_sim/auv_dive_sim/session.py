"""A whole recorded run: bag, metrics.json and figures, written atomically."""
from __future__ import annotations

import json
import os
import shutil
import tempfile

from .metrics import compute_metrics
from auv_dive_msgs_py.scenario import Scenario


def write_json_atomic(path: str, obj) -> None:
    """Write JSON to a temporary file in the same directory, then rename."""
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=d)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(obj, f, indent=2)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def rate_limit_of(sc: Scenario) -> float:
    """The elevator rate limit (rad/s) the scenario's controller is held to."""
    from auv_dive_mpc import TUNINGS

    return float(TUNINGS[sc.tuning].rate_max_rad_s)


def simulate_metrics(sc: Scenario, sink=None, progress=None):
    """(RunLog, metrics.json dict) of the in-process closed loop: the one path of simulate and sweep."""
    from .runner import simulate

    log = simulate(sc, sink=sink, progress=progress)
    return log, compute_metrics(log, rate_max_rad_s=rate_limit_of(sc))


def run_inprocess(sc: Scenario, out: str, figures: bool = True, progress=None) -> dict:
    """`auv-dive simulate`: closed loop in process, recorded to out/bag like a graph run."""
    from .bagio import BagSink

    os.makedirs(out, exist_ok=True)
    # The bag is written in a hidden staging directory (keeping its name, which
    # the rosbag2 layout repeats in the .mcap file name) and moved when complete.
    staging = os.path.join(out, ".partial")
    if os.path.exists(staging):
        shutil.rmtree(staging)
    os.makedirs(staging)
    tmp_bag = os.path.join(staging, "bag")
    with BagSink(tmp_bag, sc) as sink:
        log, metrics = simulate_metrics(sc, sink=sink, progress=progress)
    os.replace(tmp_bag, os.path.join(out, "bag"))
    os.rmdir(staging)
    write_json_atomic(os.path.join(out, "metrics.json"), metrics)
    if figures:
        from .figures import plot_run

        plot_run(log, out)
    return metrics


def run_graph_session(sc: Scenario, out: str, mode: str = "lockstep", figures: bool = True,
                      timeout_s: float | None = None, faults=None, cmd_timeout_s: float | None = None) -> dict:
    """`auv-dive launch`: the node graph as separate processes, then metrics from its bag.

    ``faults`` (a faults.FaultSchedule) are injected by the sim and the launcher;
    metrics.json then says what was injected under "faults".
    """
    from .bagio import log_from_bag
    from .launcher import CMD_TIMEOUT_S, run_graph

    summary = run_graph(sc, out, mode=mode, timeout_s=timeout_s, faults=faults,
                        cmd_timeout_s=CMD_TIMEOUT_S if cmd_timeout_s is None else cmd_timeout_s)
    log = log_from_bag(os.path.join(out, "bag"), scenario=sc)
    metrics = compute_metrics(log, rate_max_rad_s=rate_limit_of(sc))
    metrics["graph"] = {"mode": mode, "wall_s": summary.get("wall_s"), "topics": summary.get("topics")}
    if summary.get("faults"):
        metrics["faults"] = {"injected": summary["faults"], "kills": summary.get("kills"),
                             "sim_timeouts": summary.get("sim", {}).get("timeouts")}
    write_json_atomic(os.path.join(out, "metrics.json"), metrics)
    if figures:
        from .figures import plot_run

        plot_run(log, out)
    return metrics
