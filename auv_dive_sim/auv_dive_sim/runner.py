"""In-process closed loop: plant + waves + sensors -> observer -> controller.

The order of operations at each sample t_k is the lockstep contract of the node
graph (SPEC s4), so a lockstep graph run reproduces this loop:

1. the sim measures y(k) of the true state and publishes it (with /clock,
   ground truth);
2. the observer turns (y(k), u(k-1)) into x^(k);
3. the controller turns x^(k) into u(k), stamped t_k;
4. the sim applies u(k) over [t_k, t_k+1) and records the wave load it used.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from auv_dive_msgs_py.interface.contract import disturbance_joints
from auv_dive_msgs_py.vehicle.model import get_model

from auv_dive_msgs_py.scenario.scenario import Scenario


@dataclass
class RunLog:
    """Everything a run produced, one row per sample t_k (SI units, radians)."""

    scenario: Scenario
    t: np.ndarray
    x: np.ndarray          # true state at t_k
    y: np.ndarray          # measurement at t_k
    xhat: np.ndarray       # estimate at t_k
    delta_cmd: np.ndarray  # command u(k) answering t_k
    delta: np.ndarray      # elevator angle applied over [t_k, t_k+1)
    wave: np.ndarray       # [Z_wave, M_wave] over [t_k, t_k+1)
    solve_time_us: np.ndarray
    qp_iterations: np.ndarray
    converged: np.ndarray
    max_violation: np.ndarray
    wave_hat: np.ndarray | None = None   # estimated [Z_wave, M_wave] (observers with a load model)
    dist: np.ndarray | None = None       # the load states d^ the controller got (None: none)
    fallback: list = field(default_factory=list)
    observer_faults: list = field(default_factory=list)
    truncated: bool = False
    sea_surface: np.ndarray | None = None  # free-surface z over the CB at t_k (/auv/sea_surface)
    z_ref_used: np.ndarray | None = None   # the depth reference the controller saw (ramped or z_ref)
    fin_gain: np.ndarray | None = None     # the estimation side's F^ the controller got (None: fin estimate off)
    step_cpu_us: np.ndarray | None = None  # CPU time of each controller step (thread time: no preemption)

    @property
    def reference(self) -> np.ndarray:
        sc = self.scenario
        return np.array([sc.z_ref, np.deg2rad(sc.theta_ref_deg)])


def build_plant(sc: Scenario):
    """Plant, waves and sensors of a scenario (used by the runner and sim node)."""
    from .physics.plant import make_plant
    from .physics.sensors import Sensors
    from .physics.waves import SeaState, WaveField

    waves = None
    if sc.waves_on:
        waves = WaveField(SeaState(Hs=sc.Hs, beta_deg=sc.beta_deg, N=sc.n_waves, seed=sc.seed), U=get_model(sc.plant, sc.Ts).U)
    plant = make_plant(sc.plant, Ts=sc.Ts, waves=waves, x0=sc.x0, max_angle_rad=sc.delta_max_rad,
                       max_rate_rad_s=sc.rate_max_rad_s, **plant_perturbation(sc))
    # The sensor noise stream is seeded apart from the waves so turning noise on
    # does not change the sea.
    sensors = Sensors(sigma_z=sc.sigma_z, sigma_theta=np.deg2rad(sc.sigma_theta_deg), seed=sc.seed + 1_000_003)
    return plant, sensors


def _check_plant(plant) -> None:
    from auv_dive_msgs_py.scenario.errors import BadInput

    from .physics.protocol import Plant

    if not isinstance(plant, Plant):
        missing = [m for m in ("x", "delta", "last_wave", "reset", "step") if not hasattr(plant, m)]
        raise BadInput(f"plant {type(plant).__name__} lacks {', '.join(missing)} (see auv_dive_sim.physics.protocol.Plant)")


def plant_perturbation(sc: Scenario) -> dict:
    """make_plant options of --buoyancy-n, --fin-scale, --plant-coeff (the remus plant
    only; the observer and controller keep the design model)."""
    if sc.plant != "remus" or (sc.buoyancy_n == 0.0 and sc.fin_scale == 1.0 and not sc.plant_coeffs):
        return {}
    from dataclasses import replace

    from auv_dive_msgs_py.vehicle.model import RemusCoefficients

    c = replace(RemusCoefficients(), **sc.coeffs)
    c = replace(c, Z_delta_at_U=c.Z_delta_at_U * sc.fin_scale, M_delta_at_U=c.M_delta_at_U * sc.fin_scale)
    W = c.W
    return {"coeffs": c, "W": W, "B": W + sc.buoyancy_n}


def simulate(sc: Scenario, plant=None, controller=None, observer=None, sink=None, progress=None) -> RunLog:
    """Run the closed loop of `sc` in process and return its RunLog.

    ``plant``: the vehicle (any object with the physics.protocol.Plant
    members, stepped once per sc.Ts; default: the scenario's built-in plant
    with its waves); ``sink`` (a BagSink) records the topics; ``progress(k, K)``
    is called every 1000 steps.  ``controller`` / ``observer``: protocol objects
    (auv_dive_mpc.protocol, auv_dive_observer.protocol: ``step(x_hat, ref)`` ->
    rad, ``update(y, u_prev)`` -> x_hat) used instead of the scenario's; by default
    the scenario's (built-in or MODULE:FACTORY), designed on the model of ``sc.plant``.
    """
    from auv_dive_mpc import build_controller
    from auv_dive_msgs_py.runtime.heap import frozen_heap
    from auv_dive_observer import build_observer, fin_source

    builtin, sensors = build_plant(sc)
    if plant is None:
        plant = builtin
    else:
        _check_plant(plant)
    observer = build_observer(sc, observer)
    controller, state_bias = build_controller(sc, controller, **sc.actuator_overrides)
    if getattr(controller, "kind", None) == "user":
        controller.reset()
    if getattr(observer, "kind", None) == "user":
        observer.reset()
    has_load = getattr(observer, "load_model", None) is not None
    # The loop's one F^ (auv_dive_observer.fin_effectiveness): the observer's, or for truth a
    # TruthFin's, sent to the controller (contract.FIN_GAIN, with the load states if any), as
    # in the graph.  The controller has no estimate of its own.
    fin_src = fin_source(sc, observer)
    has_fin = fin_src is not None
    truth_fin = fin_src if (has_fin and observer is None) else None
    load_names = observer.load_model.names if has_load else ()
    ref = np.array([sc.z_ref, np.deg2rad(sc.theta_ref_deg)])
    K = sc.steps
    Ts_ns = sc.Ts_ns
    log = RunLog(
        scenario=sc, t=np.arange(K) * sc.Ts, x=np.zeros((K, 4)), y=np.zeros((K, 2)),
        xhat=np.zeros((K, 4)), delta_cmd=np.zeros(K), delta=np.zeros(K), wave=np.zeros((K, 2)),
        solve_time_us=np.zeros(K), qp_iterations=np.zeros(K, int), converged=np.ones(K, bool),
        max_violation=np.zeros(K), sea_surface=np.zeros(K), z_ref_used=np.zeros(K),
        wave_hat=np.full((K, 2), np.nan) if has_load else None,
        fin_gain=np.full(K, np.nan) if has_fin else None, step_cpu_us=np.zeros(K),
    )
    if sink is not None:
        sink.reference(0, ref)
    # Pitch travels as a quaternion between nodes; give the in-process loop the
    # same doubles a graph run sees so the two runs stay bit-identical.
    from auv_dive_msgs_py.interface.pitch import transported_float

    # A user's plant without a free surface (no sea_surface_z) reports the mean surface.
    sea_z = getattr(plant, "sea_surface_z", lambda: 0.0)
    # The per-step work is a few us of numpy calls on 2- and 4-vectors, so the loop
    # keeps bound methods and the log's rows in locals and writes each sample once
    # (issue 16: the bookkeeping was a third of a step).
    measure, plant_step, ctrl_step, set_dist = sensors.measure, plant.step, controller.step, controller.set_disturbance
    obs_update = None if observer is None else observer.update
    load_estimate = observer.load_estimate if has_load else None
    ramped = sc.depth_ref_rate > 0
    Lx, Ly, Lxh, Lcmd, Ldelta, Lwave = log.x, log.y, log.xhat, log.delta_cmd, log.delta, log.wave
    Lsolve, Lit, Lconv, Lviol, Lsea, Lzref = (log.solve_time_us, log.qp_iterations, log.converged,
                                             log.max_violation, log.sea_surface, log.z_ref_used)
    Lcpu = log.step_cpu_us
    # the controller's own CPU time per step: wall time (solve_time_us) also counts the time the
    # OS gave other processes, which on a shared machine is most of a slow step (issue 24)
    cpu_ns = time.thread_time_ns
    u_prev = 0.0
    # the collector's passes off the objects made before the loop (runtime/heap.py): a full
    # pass inside a step cost 20-35 ms of its CPU time
    with frozen_heap():
        for k in range(K):
            t_ns = k * Ts_ns
            x = plant.x
            z_sea = sea_z()  # the free surface over the CB at t_k
            y = measure(x)
            y[1] = transported_float(y[1])
            if sink is not None:
                sink.clock(t_ns)
                sink.measurement(t_ns, y, sensors.covariance)
                sink.ground_truth(t_ns, x)
                sink.sea_surface(t_ns, z_sea)
            if obs_update is None:
                xhat = x.copy()
                fault = None
            else:
                xhat = np.array(obs_update(y, u_prev), float)
                fault = getattr(observer, "last_fault", None)
            xhat[3] = transported_float(xhat[3])
            if truth_fin is not None:            # F^ from x(k) (as the graph carries it) and u(k-1)
                truth_fin.update(xhat, u_prev)
            d = None
            fin = None
            if has_fin:
                fin = float(fin_src.fin_gain)
                log.fin_gain[k] = fin
            if has_load:
                d = observer.d
                w_hat = load_estimate()
                if sink is not None:
                    sink.disturbance_state(t_ns, *disturbance_joints(load_names, d, fin))
                    sink.wave_estimate(t_ns, w_hat)
                log.wave_hat[k] = w_hat
            else:
                if sink is not None and has_fin:   # F^ alone (no load states; truth)
                    sink.disturbance_state(t_ns, *disturbance_joints((), (), fin))
                if state_bias is not None:       # with the F^ the last step predicted with
                    d = state_bias.update(xhat, u_prev, controller.fin_gain)
            if has_fin:
                controller.set_fin_gain(fin)
            if sink is not None:
                sink.state_estimate(t_ns, xhat)
            if d is not None:
                if log.dist is None:
                    log.dist = np.full((K, len(d)), np.nan)
                log.dist[k] = d
            set_dist(d)
            ref_k = np.array([sc.depth_reference(k * sc.Ts), ref[1]]) if ramped else ref
            c0 = cpu_ns()
            res = ctrl_step(xhat, ref_k)
            Lcpu[k] = (cpu_ns() - c0) * 1e-3
            u = float(res.delta)
            if sink is not None:
                sink.elevator_cmd(t_ns, u)
                sink.mpc_diagnostics(t_ns, res)
            plant_step(u)
            if sink is not None:
                sink.wave_wrench(t_ns, plant.last_wave)
            Lx[k] = x
            Lsea[k] = z_sea
            Lzref[k] = ref_k[0]
            Ly[k] = y
            Lxh[k] = xhat
            Lcmd[k] = u
            Ldelta[k] = plant.delta
            Lwave[k] = plant.last_wave
            Lsolve[k] = res.solve_time_us
            Lit[k] = res.iterations
            Lconv[k] = res.converged
            Lviol[k] = res.max_violation
            if res.fallback:
                log.fallback.append((k, res.fallback))
            if fault:
                log.observer_faults.append((k, fault))
            u_prev = u
            if progress is not None and k % 1000 == 0:
                progress(k, K)
    return log
