"""MPC-NMOL numerical core: prediction (eq. 50-51), constraints (eq. 52-55,
E9, E11), Hildreth (eq. 64-69, E12) against an exact solver, configuration."""
import math

import numpy as np
import pytest

from auv_dive_msgs_py.scenario.errors import BadInput
from auv_dive_msgs_py.vehicle.model import get_model
from auv_dive_mpc import TUNINGS, MpcConfig, make_controller
from auv_dive_mpc.constraints import ConstraintBuilder
from auv_dive_mpc.hildreth import hildreth, solve_exact, solve_qp2
from auv_dive_mpc.linearise import linearise, linearise_fast
from auv_dive_mpc.prediction import prediction_matrices, simulate_linear

REF = np.array([5.0, 0.0])


@pytest.mark.parametrize("preset", ["paper", "remus"])
@pytest.mark.parametrize("form", ["printed", "affine"])
def test_prediction_matches_direct_simulation(preset, form):
    rng = np.random.default_rng(1)
    for Np, Nu, block, Tp in [(30, 2, 1, 0.01), (60, 2, 10, 0.1), (37, 4, 3, 0.05), (5, 5, 1, 0.01), (1, 1, 1, 0.01)]:
        m = get_model(preset).resampled(Tp)
        for _ in range(5):
            x = rng.normal(size=4) * [0.3, 0.2, 3.0, 0.5]
            Abar, c = linearise(m, x, form)
            pr = prediction_matrices(Abar, m.B, m.C, Np, Nu, c, block)
            du = rng.normal(size=Nu) * 0.01
            up = rng.normal() * 0.2
            y_direct = simulate_linear(Abar, m.B, m.C, x, up, du, Np, c, block)
            assert np.max(np.abs(pr.predict(x, up, du) - y_direct)) <= 1e-12 * max(1.0, np.max(np.abs(y_direct)))


def test_linearisation_forms():
    m = get_model("remus")
    x = np.array([0.2, -0.1, 3.0, 0.05])
    Abar, c = linearise(m, x, "affine")
    # the affine form is exact at the linearisation point
    assert np.allclose(Abar @ x + c, m.A @ x + m.g(x), atol=1e-15)
    # printed form: (dg/dx) x = 2 g(x) for the quadratic terms (E4); remus has the
    # x1 x2 term too, which is also homogeneous of degree 2
    Ap, cp = linearise(m, x, "printed")
    assert np.allclose((Ap - m.A) @ x, 2 * m.g(x), atol=1e-15) and not cp.any()
    for form in ("printed", "affine"):
        Ab, cc = linearise(m, x, form)
        Ab2, c2 = np.empty((4, 4)), np.empty(4)
        linearise_fast(m.A, m.g_coeffs, x, form, Ab2, c2)
        assert np.array_equal(Ab, Ab2) or np.allclose(Ab, Ab2, atol=1e-16)
        assert np.allclose(cc, c2, atol=1e-16)


def test_rate_limit_per_step_e9():
    m = get_model("paper")
    assert make_controller("mpc-nmol", m, "paper").du_max == pytest.approx(math.radians(0.05))
    d = make_controller("mpc-nmol", m, "default")
    assert d.du_max == pytest.approx(math.radians(5.0) * 0.1)       # per 0.1 s prediction step
    assert d.du_max_ctrl == pytest.approx(math.radians(0.05))      # per 10 ms control step


def _instances():
    """QPs from short closed-loop runs (paper and default tunings) and seeded
    perturbations of the states along them."""
    rng = np.random.default_rng(7)
    out = []
    for preset, tuning, n, pert in [("paper", "paper", 300, 2), ("paper", "default", 250, 2),
                                    ("remus", "default", 150, 1)]:
        m = get_model(preset)
        ctrl = make_controller("mpc-nmol", m, tuning)
        x = np.zeros(4)
        for k in range(n):
            for _ in range(pert):
                xp = x + rng.normal(size=4) * [0.05, 0.05, 0.5, 0.1]
                out.append(ctrl.build_qp(xp, REF)[0])
            r = ctrl.step(x, REF)
            out.append(ctrl.last_qp)
            x = m.step(x, r.delta)
    return out


@pytest.mark.slow   # ~3 s or more alone (issue 22: the quick loop under a minute)
def test_hildreth_matches_exact_solver_on_closed_loop_qps():
    qps = _instances()
    assert len(qps) >= 1000
    n_conv = {False: 0, True: 0}
    n_constrained = 0
    for qp in qps:
        ex = solve_exact(qp.E, qp.F, qp.M, qp.gamma)
        assert ex.converged
        for polish in (False, True):
            h = hildreth(qp.E, qp.F, qp.M, qp.gamma, None, 2000, 1e-10, polish=polish)
            assert np.all(np.isfinite(h.u))
            if h.converged:
                n_conv[polish] += 1
                assert np.max(np.abs(h.u - ex.u)) <= 1e-6 * max(1.0, np.max(np.abs(ex.u)))
                assert h.max_violation <= 1e-7
            else:
                # the controller flags it and falls back to the input/rate box
                assert h.status == "max-iter"
        n_constrained += np.any(qp.M @ ex.u >= qp.gamma - 1e-10)
    assert n_constrained > 500                      # the instances do exercise constraints
    assert n_conv[True] >= n_conv[False] >= 0.5 * len(qps)


def test_controller_fallback_is_flagged_and_feasible():
    m = get_model("paper")
    # the paper's handling: no exact solve, the input/rate box fallback
    ctrl = make_controller("mpc-nmol", m, "paper", hildreth_max_iter=2, exact_fallback=False)
    x = np.zeros(4)
    seen = 0
    for _ in range(200):
        up = ctrl.u_prev
        r = ctrl.step(x, REF)
        assert math.isfinite(r.delta) and abs(r.delta) <= ctrl.u_max
        assert abs(r.delta - up) <= ctrl.du_max_ctrl * (1 + 1e-12)
        if not r.converged:
            seen += 1
            assert r.fallback is not None
        x = m.step(x, r.delta)
    assert seen > 0


def test_e11_zero_theta_rows_dropped_no_division_by_zero():
    Np, Nu = 3, 2
    Theta = np.zeros((2 * Np, Nu))
    Theta[2:, 0] = 1.0
    Theta[4:, 1] = 1.0      # rows of step 1 (z and theta) are zero
    b = ConstraintBuilder(Np, Nu, 0.01, -0.5, 0.5, [(1, -0.1, 0.1), (0, 0.0, 10.0)])
    free = np.zeros(2 * Np)
    free[1] = 0.3           # theta(k+1) above its bound, unreachable by any input
    cons = b.build(Theta, free, 0.0)
    assert np.all(np.abs(cons.M).sum(axis=1) > 0)
    assert cons.unreachable == pytest.approx(0.2)
    # Hildreth on a matrix that still has an empty row: skipped, finite result
    E = np.eye(2) * 2
    M = np.vstack([np.zeros(2), [1.0, 0.0]])
    res = hildreth(E, np.array([-2.0, 0.0]), M, np.array([1.0, 0.5]))
    assert res.converged and np.allclose(res.u, [0.5, 0.0])


def test_redundant_rows_removed_exactly():
    rng = np.random.default_rng(3)
    m = get_model("paper")
    ctrl = make_controller("mpc-nmol", m, "default")
    for _ in range(50):
        x = rng.normal(size=4) * [0.1, 0.05, 2.0, 0.3]
        qp, cons, pred, free = ctrl.build_qp(x, REF)
        Mf, gf = ctrl.cons.full(pred.Theta, free, ctrl.u_prev)
        a = solve_exact(qp.E, qp.F, qp.M, qp.gamma)
        b = solve_exact(qp.E, qp.F, Mf, gf)
        if b.converged:
            assert np.max(np.abs(a.u - b.u)) <= 1e-9


def test_e12_dependent_constraints_stop_at_cap():
    # u1 + u2 <= 0 and u1 + u2 >= 1: dependent rows, no feasible point
    E = np.eye(2)
    F = np.array([-1.0, -1.0])
    M = np.array([[1.0, 1.0], [-1.0, -1.0]])
    g = np.array([0.0, -1.0])
    res = hildreth(E, F, M, g, max_iter=300, polish=True)
    assert not res.converged and res.iterations == 300 and res.status == "max-iter"
    assert res.max_violation > 0.1 and np.all(np.isfinite(res.u))


@pytest.mark.slow
def test_infeasible_output_bounds_fallback_never_nan():
    m = get_model("paper")
    n_box_only = n_fast = 0
    for tuning in ("paper", "default"):
        ctrl = make_controller("mpc-nmol", m, tuning, theta_min_rad=-0.05, theta_max_rad=0.05)
        x = np.array([0.0, 0.3, 1.0, 0.8])          # pitch far above its bound, pitching up
        for _ in range(20):
            r = ctrl.step(x, REF)
            assert math.isfinite(r.delta) and abs(r.delta) <= ctrl.u_max
            # the pitch rows no move can satisfy are reported (flag, least violation) and left out;
            # the step is the exact minimiser of the QP that remains (DAQP on the same rows)
            assert "unreachable-output-bound" in r.status and r.max_violation > 0.1, r
            assert r.fallback is None, r
            qp, cons = ctrl.last_qp, ctrl.last_cons
            if cons is None:              # the fast path dropped the same rows: last_qp is box rows only
                rows = np.ones(len(qp.gamma), bool)
                n_fast += 1
            elif "infeasible-output-bounds" in r.status:   # the kept output rows conflict: box rows only
                rows = cons.index < ctrl.cons.n_box
                n_box_only += 1
            else:
                rows = np.ones(len(cons.index), bool)
            ex = solve_qp2(qp.E, qp.F, qp.M[rows], qp.gamma[rows])
            assert ex.converged and np.max(np.abs(r.du - ex.u)) <= 1e-9 * max(1.0, np.max(np.abs(ex.u)))
            x = m.step(x, r.delta)
    assert n_box_only > 0      # both branches: rows left out one by one, and all together
    assert n_fast > 0          # and the fast path's (unreachable rows only; measured 27 of 40 steps)


def test_nonfinite_state_holds_previous_command():
    m = get_model("paper")
    ctrl = make_controller("mpc-nmol", m, "default")
    ctrl.step(np.zeros(4), REF)
    d0 = ctrl.u_prev
    r = ctrl.step(np.array([np.nan, 0, 0, 0]), REF)
    assert r.fallback == "nonfinite-state" and r.delta == d0
    ctrl.reset()
    assert ctrl.u_prev == 0.0


def test_paper_tuning_is_the_printed_configuration():
    p = TUNINGS["paper"]
    assert (p.Np, p.Nu, p.move_block, p.Tp) == (30, 2, 1, None)
    assert (p.q_depth, p.q_pitch, p.r, p.terminal_weight) == (1.0, 1.0, 10.0, 1.0)
    assert p.linearisation == "printed" and not p.disturbance_ff and p.qp_solver == "hildreth"
    assert p.delta_max_rad == pytest.approx(math.radians(30)) and p.rate_max_rad_s == pytest.approx(math.radians(5))
    assert p.theta_max_rad == pytest.approx(math.pi / 2) and p.theta_min_rad == pytest.approx(-math.pi / 2)


def test_daqp_option_gives_same_command_as_hildreth():
    m = get_model("paper")
    a = make_controller("mpc-nmol", m, "default")
    b = make_controller("mpc-nmol", m, "default", qp_solver="daqp")
    x = np.zeros(4)
    for _ in range(300):
        ra, rb = a.step(x, REF), b.step(x, REF)
        if ra.converged and rb.converged:
            assert abs(ra.delta - rb.delta) <= 1e-8
        x = m.step(x, ra.delta)
        b.u_prev = a.u_prev


@pytest.mark.parametrize("bad", [
    dict(Np=2, Nu=3), dict(Np=10, Nu=2, move_block=6), dict(q_depth=0.0), dict(q_pitch=-1.0), dict(r=0.0),
    dict(r=float("nan")), dict(theta_min_rad=1.0, theta_max_rad=0.5), dict(z_min=3.0, z_max=1.0),
    dict(linearisation="exact"), dict(qp_solver="osqp"), dict(Tp=-0.1), dict(Np=2.5), dict(terminal_weight=0.0),
    dict(delta_max_rad=float("inf")), dict(disturbance_ff="yes"),
])
def test_bad_config_raises_badinput(bad):
    with pytest.raises(BadInput) as ei:
        MpcConfig(**bad)
    assert "\n" not in str(ei.value)


def test_bad_controller_inputs():
    m = get_model("paper")
    with pytest.raises(BadInput):
        make_controller("pid", m)
    with pytest.raises(BadInput):
        make_controller("mpc-nmol", m, "fast")
    with pytest.raises(BadInput):
        make_controller("mpc-nmol", m, "default", nonsense=1)
    with pytest.raises(BadInput):
        make_controller("mpc-nmol", m, "default", Tp=0.001)     # shorter than Ts
    c = make_controller("mpc-nmol", m, "default", z_min=0.0, z_max=10.0)
    with pytest.raises(BadInput):
        c.step(np.zeros(4), np.array([5.0, 2.0]))               # pitch ref beyond 90 deg
    with pytest.raises(BadInput):
        c.step(np.zeros(4), np.array([12.0, 0.0]))              # depth ref beyond z_max
    with pytest.raises(BadInput):
        c.step(np.zeros(4), np.array([np.nan, 0.0]))


def test_default_iteration_cap_gives_the_same_commands_without_the_long_steps(monkeypatch):
    """Issue 24 (real time): Case 2 seed 74 has QPs on which Hildreth runs past 100 sweeps
    (degenerate duals, k = 291-354). The default's cap of 30 hands them to the exact solve:
    the commands are those of a 1000-sweep cap to 1e-9, and no step takes more than 30 sweeps."""
    import auv_dive_mpc
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_mpc.tuning import DEFAULT
    from auv_dive_sim.runner import simulate

    assert DEFAULT.hildreth_max_iter == 30
    sc = Scenario(case=2, seed=74, duration=4.0, observer="nroo")     # the NROO loop measured
    capped = simulate(sc)
    orig = auv_dive_mpc.build_controller
    monkeypatch.setattr(auv_dive_mpc, "build_controller",
                        lambda s, *a, **kw: orig(s, *a, **{**kw, "hildreth_max_iter": 1000}))
    long = simulate(sc)
    assert int(np.sum(long.qp_iterations > 100)) >= 5          # the case exercises the cap
    assert int(np.max(capped.qp_iterations)) <= 30 and bool(np.all(capped.converged))
    np.testing.assert_allclose(capped.delta_cmd, long.delta_cmd, rtol=0, atol=1e-9)
