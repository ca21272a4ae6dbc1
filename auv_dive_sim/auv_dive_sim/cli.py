"""`auv-dive`: the command line of the AUV diving SIL (SPEC s7).

Every subcommand exits 0 on success and 2 on bad input with a one-line reason
on stderr; a result promised as a whole (a bag, metrics.json) is written to a
temporary name and moved into place only when complete.
"""
from __future__ import annotations

import argparse
import json
import os
import sys

from auv_dive_msgs_py.errors import BadInput

from auv_dive_msgs_py.scenario import CONTROLLERS, GAINS, OBSERVERS, TUNINGS, Scenario


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line on stderr and exit 2."""

    def error(self, message):
        raise BadInput(message)


def _print_json(obj) -> None:
    json.dump(obj, sys.stdout, indent=2)
    sys.stdout.write("\n")


def _add_scenario_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--case", type=int, default=2, help="1 = no waves, 2 = waves (default 2)")
    p.add_argument("--observer", default="nroo", help=f"{'|'.join(OBSERVERS)} (default nroo)")
    p.add_argument("--controller", default="mpc-nmol", help=f"{'|'.join(CONTROLLERS)} (default mpc-nmol)")
    p.add_argument("--tuning", default="default", help=f"{'|'.join(TUNINGS)} (default default)")
    p.add_argument("--plant", default="remus", help="paper|remus (default remus)")
    p.add_argument("--duration", type=float, default=60.0, help="seconds (default 60)")
    p.add_argument("--seed", type=int, default=0, help="wave/noise seed (default 0)")
    p.add_argument("--hs", type=float, default=0.88, dest="Hs", help="significant wave height, m (default 0.88)")
    p.add_argument("--beta", type=float, default=45.0, dest="beta_deg", help="wave heading, deg (default 45)")
    p.add_argument("--n-waves", type=int, default=271, dest="n_waves", help="wave components (default 271)")
    p.add_argument("--depth-ref", type=float, default=5.0, dest="z_ref", help="depth setpoint, m (default 5)")
    p.add_argument("--pitch-ref", type=float, default=0.0, dest="theta_ref_deg", help="pitch setpoint, deg (default 0)")
    p.add_argument("--sigma-z", type=float, default=0.0, dest="sigma_z", help="depth sensor noise std, m")
    p.add_argument("--sigma-theta", type=float, default=0.0, dest="sigma_theta_deg", help="pitch sensor noise std, deg")
    p.add_argument("--observer-gain", default="auto", dest="observer_gain",
                   help=f"{'|'.join(GAINS)}: auto = printed G with --tuning paper, synthesised otherwise")
    p.add_argument("--disturbance", default="none",
                   help="none|forecast: the observer's wave-load forecast in the MPC prediction "
                        "(needs --observer kf-wave or nroo-wave; default none)")
    p.add_argument("--offset-free", default="auto", dest="offset_free",
                   help="auto|on|off: bias estimate + steady-state target (auto = on with --tuning default)")
    p.add_argument("--buoyancy-n", type=float, default=0.0, dest="buoyancy_n",
                   help="plant B - W in N, [-30, 30] (remus plant only; default 0)")
    p.add_argument("--fin-scale", type=float, default=1.0, dest="fin_scale",
                   help="plant fin lift x F, [0.1, 5] (remus plant only; default 1)")
    p.add_argument("--plant-coeff", action="append", default=[], dest="plant_coeff", metavar="NAME=VALUE",
                   help="set a RemusCoefficients field of the plant only (repeatable; 0.1-10 x nominal)")


def _scenario(args) -> Scenario:
    return Scenario(
        case=args.case, observer=args.observer, controller=args.controller, tuning=args.tuning,
        plant=args.plant, duration=args.duration, seed=args.seed, Hs=args.Hs, beta_deg=args.beta_deg,
        n_waves=args.n_waves, z_ref=args.z_ref, theta_ref_deg=args.theta_ref_deg, sigma_z=args.sigma_z,
        sigma_theta_deg=args.sigma_theta_deg, observer_gain=args.observer_gain,
        disturbance=args.disturbance, offset_free=args.offset_free, buoyancy_n=args.buoyancy_n,
        fin_scale=args.fin_scale, plant_coeffs=",".join(args.plant_coeff),
    )


def cmd_model(args) -> int:
    from auv_dive_msgs_py.model import get_model

    model = get_model(args.preset, args.ts)
    if args.json:
        _print_json(model.to_json())
    else:
        import numpy as np

        np.set_printoptions(precision=5, suppress=True)
        print(f"preset {model.preset}, Ts = {model.Ts} s, U = {model.U} m/s")
        print("A =\n", model.A, "\nB =", model.B, "\nD =\n", model.D, "\ng_coeffs =\n", model.g_coeffs)
        print("eigenvalues of A:", np.round(model.eigenvalues.real, 5))
    return 0


def cmd_observer_gain(args) -> int:
    from auv_dive_observer import gain_report

    rep = gain_report(args.method, preset=args.preset)
    if args.json:
        _print_json(rep)
    else:
        for k in ("G", "gamma1", "eps1", "lmi_max_eig", "error_spectral_radius"):
            print(f"{k}: {rep[k]}")
    return 0


def _check_out(out: str) -> str:
    out = os.path.abspath(out)
    if os.path.exists(out) and not os.path.isdir(out):
        raise BadInput(f"output path {out} exists and is not a directory")
    if os.path.exists(out) and os.listdir(out):
        raise BadInput(f"output directory {out} exists and is not empty")
    parent = os.path.dirname(out)
    try:
        os.makedirs(parent, exist_ok=True)
    except OSError as e:
        raise BadInput(f"cannot create output directory {out}: {e.strerror or e}") from None
    if not os.access(parent, os.W_OK):
        raise BadInput(f"output directory {out} is not writable")
    return out


def _summary(metrics: dict) -> str:
    """One line of the headline metrics of a run."""
    d = metrics["depth"]
    st = d["settling_time_s"]
    settle = f"settled within 0.05 m at {st:.1f} s" if st is not None else "depth never stayed within 0.05 m"
    return (f"{settle}, final depth error {d['final_error_m']:+.3f} m, "
            f"peak elevator {metrics['elevator']['max_abs_deg']:.2f} deg, "
            f"{metrics['constraint_violations']} constraint violations")


def cmd_simulate(args) -> int:
    sc = _scenario(args)
    out = _check_out(args.out)
    from .session import run_inprocess

    metrics = run_inprocess(sc, out, figures=not args.no_figures)
    if not args.quiet:
        print(f"wrote {out}: {_summary(metrics)}")
    return 0


def cmd_launch(args) -> int:
    sc = _scenario(args)
    from auv_dive_msgs_py.node_common import as_float, check_mode

    from .faults import FaultSchedule
    from .launcher import CMD_TIMEOUT_S, check_out_dir
    from .session import run_graph_session

    check_mode(args.mode)
    faults = FaultSchedule.parse(args.inject or [], duration=sc.duration)
    if args.timeout is not None:
        as_float("--timeout", args.timeout, positive=True)
    cmd_timeout = as_float("--cmd-timeout", CMD_TIMEOUT_S if args.cmd_timeout is None else args.cmd_timeout,
                           positive=True)
    out = check_out_dir(_check_out(args.out))
    metrics = run_graph_session(sc, out, mode=args.mode, figures=not args.no_figures, timeout_s=args.timeout,
                          faults=faults, cmd_timeout_s=cmd_timeout)
    if not args.quiet:
        print(f"wrote {out} ({args.mode} graph run): {_summary(metrics)}")
    return 0


def cmd_report(args) -> int:
    from .bagio import log_from_bag
    from .figures import plot_run
    from .metrics import compute_metrics
    from .session import rate_limit_of, write_json_atomic

    if not os.path.exists(args.bag):
        raise BadInput(f"no such bag: {args.bag}")
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    log = log_from_bag(args.bag)
    metrics = compute_metrics(log, rate_max_rad_s=rate_limit_of(log.scenario))
    # Where the scenario came from (the bag's record, or defaults and why).
    metrics["scenario_from_bag"] = bool(getattr(log, "scenario_from_bag", True))
    if getattr(log, "scenario_note", ""):
        metrics["scenario_note"] = log.scenario_note
    write_json_atomic(os.path.join(out, "metrics.json"), metrics)
    if not args.no_figures:
        plot_run(log, out)
    note = " (the bag was cut short: metrics cover what is there)" if log.truncated else ""
    print(f"wrote {out}/metrics.json from {len(log.t)} samples{note}")
    if getattr(log, "scenario_note", ""):
        print(f"note: {log.scenario_note}")
    return 0


def cmd_replay(args) -> int:
    from .replay import RERUN_MODES, run_replay

    if args.rerun not in RERUN_MODES:
        raise BadInput(f"unknown --rerun {args.rerun!r} (choose from {', '.join(RERUN_MODES)})")
    out = _check_out(args.out) if args.out and args.rerun != "none" else args.out
    res = run_replay(args.bag, args.rerun, out=out, rate=args.rate, timeout_s=args.timeout, delay_s=args.delay)
    if args.quiet:
        return 0
    if args.rerun == "none":
        print(f"played {res['messages']} messages of {len(res['topics'])} topics in {res['wall_s']:.2f} s "
              f"(bag {res['bag_duration_s']:.2f} s at x{res['rate']:g})")
        return 0
    for n in res["notes"]:
        print(f"note: {n}")
    for topic, f in res.get("node_faults", {}).items():
        if f["count"]:
            t0, msg = f["first"][0]
            print(f"note: {f['count']} non-OK status(es) on {topic}, the first at t = {t0:.2f} s: {msg}")
    d = ", ".join(f"{t} {v:.3g}" if v is not None else f"{t} (not in the source)"
                  for t, v in res["max_abs_diff"].items())
    verdict = "reproduced" if res["reproduced"] else "NOT reproduced"
    print(f"wrote {res['bag']}: {res['steps']} steps in {res['wall_s']:.2f} s ({res['steps_per_s']:.0f} steps/s); "
          f"max |fresh - recorded|: {d} ({verdict} to {res['tolerance']:g})")
    return 0


def cmd_bench(args) -> int:
    from .bench import bench_table_markdown, run_bench

    result = run_bench(quick=args.quick, out_dir=args.out)
    if args.json:
        _print_json(result)
    else:
        print(bench_table_markdown(result))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="auv-dive", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    m = sub.add_parser("model", help="the design model of a preset (eq. 70 / eq. 4-5)")
    m.add_argument("--preset", default="remus", help="paper|remus")
    m.add_argument("--ts", type=float, default=0.01, help="sampling period, s (remus only; default 0.01)")
    m.add_argument("--json", action="store_true")
    m.set_defaults(func=cmd_model)

    g = sub.add_parser("observer-gain", help="NROO gain: check the printed certificate or synthesise one")
    g.add_argument("--method", default="paper", help="paper|lmi")
    g.add_argument("--preset", default="paper", help="paper|remus")
    g.add_argument("--json", action="store_true")
    g.set_defaults(func=cmd_observer_gain)

    s = sub.add_parser("simulate", help="in-process closed loop, recorded like a graph run")
    _add_scenario_args(s)
    s.add_argument("--out", required=True, help="output directory (bag/, metrics.json, figures)")
    s.add_argument("--no-figures", action="store_true")
    s.add_argument("--quiet", action="store_true")
    s.set_defaults(func=cmd_simulate)

    la = sub.add_parser("launch", help="the same run as separate ROS 2 node processes, recorded")
    _add_scenario_args(la)
    la.add_argument("--mode", default="lockstep", help="lockstep|realtime (default lockstep)")
    la.add_argument("--timeout", type=float, default=None, help="wall-clock limit for the run, s")
    la.add_argument("--inject", action="append", default=[], metavar="KIND@T[:DUR]",
                    help="inject a fault (repeatable): nan-measurement, drop-measurement, stale-measurement, "
                         "spike-measurement (DUR sim s, default 0.1; spike 0.05), kill-observer, kill-controller "
                         "(killed at sim time T, restarted DUR wall s later, default 1)")
    la.add_argument("--cmd-timeout", type=float, default=None, dest="cmd_timeout",
                    help="lockstep: wall s the sim waits for a command before holding the last one (default 2)")
    la.add_argument("--out", required=True, help="output directory (bag/, metrics.json, figures, logs/)")
    la.add_argument("--no-figures", action="store_true")
    la.add_argument("--quiet", action="store_true")
    la.set_defaults(func=cmd_launch)

    r = sub.add_parser("report", help="metrics.json and figures from any bag with the SPEC s4 topics")
    r.add_argument("bag", help="bag directory (rosbag2 layout) or .mcap file")
    r.add_argument("--out", required=True)
    r.add_argument("--no-figures", action="store_true")
    r.set_defaults(func=cmd_report)

    rp = sub.add_parser("replay", help="feed a bag's inputs to fresh nodes and record them, or play the bag")
    rp.add_argument("bag", help="bag directory (rosbag2 layout) or .mcap file")
    rp.add_argument("--rerun", required=True,
                    help="observer|controller|both: re-run fresh node(s) in lockstep on the recorded inputs; "
                         "none: play every recorded topic at --rate x real time (no nodes)")
    rp.add_argument("--out", default=None, help="output directory (bag/, replay.json, logs/); needed to re-run")
    rp.add_argument("--rate", type=float, default=None,
                    help="x real time: play speed for --rerun none (default 1); for a re-run a cap on "
                         "the lockstep pace (default: as fast as the nodes answer)")
    rp.add_argument("--delay", type=float, default=1.0, help="--rerun none: seconds for discovery before playing")
    rp.add_argument("--timeout", type=float, default=None, help="wall-clock limit for a re-run, s")
    rp.add_argument("--quiet", action="store_true")
    rp.set_defaults(func=cmd_replay)
    b = sub.add_parser("bench", help="timing benchmark of estimator, controller, loop and graph")
    b.add_argument("--json", action="store_true")
    b.add_argument("--quick", action="store_true", help="short version (under a minute)")
    b.add_argument("--out", default=None, help="also write bench.json, bench.md and figures here (e.g. docs)")
    b.set_defaults(func=cmd_bench)
    return p


def main(argv=None) -> int:
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except BadInput as e:
        print(f"auv-dive: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `auv-dive ... | head`: the reader left, nothing to report
        return 0
    except KeyboardInterrupt:
        print("auv-dive: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - the edge never shows a traceback
        if os.environ.get("AUV_DIVE_DEBUG"):
            raise
        print(f"auv-dive: internal error: {type(e).__name__}: {e} (set AUV_DIVE_DEBUG=1 for a traceback)",
              file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
