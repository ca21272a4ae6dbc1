"""QPs Hildreth cannot decide: unreachable output rows, ill-conditioned E, no convergence.

Found on kf-wave near the surface (Case 2, 20 s): 70 of 2,000 steps had an
infeasible QP (HiGHS on the same rows agreed) or an E with condition number up
to 4.8e9; Hildreth ran its whole budget (up to 110 ms a step) and the box
fallback clipped an unconverged iterate.  Now: rows no move can satisfy are left
out and reported (ConstraintBuilder), an ill-conditioned or unconverged QP is
solved by DAQP, and output rows that conflict with each other are left out
together.  A QP Hildreth solves is untouched (the default system's commands are
the goldens' and the bench's).
"""
from __future__ import annotations

import numpy as np
import pytest

from auv_dive_msgs_py.vehicle.model import get_model
from auv_dive_mpc import FEAS_TOL, make_controller
from auv_dive_mpc.constraints import ConstraintBuilder
from auv_dive_mpc.hildreth import solve_exact


def _builder():
    # Np 4, Nu 2, du_max 0.01, pitch bounds +-0.1 (output 1)
    return ConstraintBuilder(4, 2, 0.01, -0.5, 0.5, [(1, -0.1, 0.1)])


def _theta(rng):
    T = np.zeros((8, 2))
    T[1::2] = rng.uniform(0.5, 2.0, (4, 2))      # pitch rows, all reachable in direction
    return T


def test_an_unreachable_row_is_left_out_with_its_least_violation():
    rng = np.random.default_rng(3)
    T = _theta(rng)
    b = _builder()
    free = np.zeros(8)
    free[1::2] = [0.0, 0.095, 0.095, 0.0]       # rows 1, 2 near the upper bound: kept
    ok = b.build(T, free, 0.0)
    assert ok.unreachable == 0.0
    free2 = free.copy()
    reach3 = np.abs(T[7]).sum() * 0.01
    free2[7] = 0.1 + reach3 + 0.05              # pitch(k+4) above the bound by more than any move
    bad = b.build(T, free2, 0.0)
    assert bad.unreachable == pytest.approx(0.05, rel=1e-12)
    # the same rows as the feasible QP: the unreachable one is the only difference
    assert np.array_equal(bad.index, ok.index) and np.array_equal(bad.M, ok.M)
    # a row just inside the reach stays
    free2[7] = 0.1 + reach3 - 1e-3
    edge = b.build(T, free2, 0.0)
    assert edge.unreachable == 0.0 and len(edge.index) == len(ok.index) + 1


def test_feasible_qps_keep_exactly_the_documented_rows():
    """No row is left out of a QP some move satisfies (the reduction is exact)."""
    rng = np.random.default_rng(4)
    b = _builder()
    for _ in range(300):
        T = _theta(rng) * rng.choice([-1.0, 1.0], (8, 1))
        free = rng.uniform(-0.12, 0.12, 8)
        c = b.build(T, free, rng.uniform(-0.4, 0.4))
        M, g = b.full(T, free, 0.0)
        reach = np.abs(M).sum(axis=1) * 0.01
        if np.all(g >= -reach - FEAS_TOL):
            assert c.unreachable == 0.0


def _ill_conditioned_qp():
    # E with condition number 1.7e8 and a large F, as kf-wave produced near the surface
    E = np.array([[4.8e3, 2.0e5], [2.0e5, 8.0e11]])
    F = np.array([-2.0e12, 2.0e10])
    d = 0.0087
    M = np.vstack([-np.eye(2), np.eye(2)])
    g = np.full(4, d)
    return E, F, M, g


def test_ill_conditioned_qp_is_solved_exactly():
    """E with condition number 1.7e8 skips Hildreth (HILDRETH_COND_MAX).  DAQP, scaled or
    not, answers this one "optimal" with a rate row violated by 0.016; the KKT enumeration
    (solve_qp2) gives cvxpy/Clarabel's u = [du_max, -du_max], and so does the controller."""
    cp = pytest.importorskip("cvxpy")
    from auv_dive_mpc.constraints import Constraints
    from auv_dive_mpc.hildreth import solve_qp2
    from auv_dive_mpc.mpc import HILDRETH_COND_MAX, QPInstance, _cond

    E, F, M, g = _ill_conditioned_qp()
    assert _cond(E) > HILDRETH_COND_MAX
    u = cp.Variable(2)
    cp.Problem(cp.Minimize(0.5 * cp.quad_form(u, E, assume_PSD=True) + F @ u), [M @ u <= g]).solve(
        solver=cp.CLARABEL)
    bad = solve_exact(E, F, M, g, scaled=True)
    assert bad.max_violation > 0.01                     # why DAQP is not the fallback for Nu = 2
    q = solve_qp2(E, F, M, g)
    assert q.converged and np.max(np.abs(q.u - u.value)) <= 1e-6 * 0.0087
    ctrl = make_controller("mpc-nmol", get_model("paper"), "paper")
    cons = Constraints(M, g, np.arange(4, 8), ctrl.cons.n_full, 0.0)     # the four rate rows
    res = ctrl._solve(QPInstance(E, F, M, g, 0.0), cons)
    assert res.converged and res.status == "optimal-exact" and np.array_equal(res.u, q.u)


@pytest.mark.slow
def test_solve_qp2_agrees_with_clarabel():
    """The KKT enumeration against cvxpy/Clarabel on random 2-variable QPs: a rate box plus
    up to 12 rows, E with condition numbers 1 to 1e8; the same verdict and minimiser."""
    cp = pytest.importorskip("cvxpy")
    from auv_dive_mpc.hildreth import solve_qp2

    rng = np.random.default_rng(6)
    box = np.vstack([-np.eye(2), np.eye(2)])
    n_opt = n_inf = 0
    for _ in range(150):
        Q, _ = np.linalg.qr(rng.normal(size=(2, 2)))
        E = Q @ np.diag([1.0, 10.0 ** rng.uniform(0, 8)]) @ Q.T
        F = rng.normal(size=2) * 10.0 ** rng.uniform(-1, 3)
        k = rng.integers(0, 12)
        M = np.vstack([box, rng.normal(size=(k, 2))])
        g = np.concatenate([np.full(4, 1.0), rng.normal(0.2, 0.5, k)])
        u = cp.Variable(2)
        prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(u, E, assume_PSD=True) + F @ u), [M @ u <= g])
        prob.solve(solver=cp.CLARABEL)
        q = solve_qp2(E, F, M, g)
        if prob.status == "infeasible":
            n_inf += 1
            assert not q.converged and q.status == "infeasible"
        else:
            assert prob.status == "optimal"
            n_opt += 1
            assert q.converged and q.max_violation <= 1e-8
            J = lambda x: 0.5 * x @ E @ x + F @ x
            # same cost to the solver's accuracy (the minimiser itself is ill-determined along
            # E's weak direction when the condition number is 1e8)
            assert J(q.u) <= J(u.value) + 1e-7 * (1.0 + abs(J(u.value)))
    assert n_opt > 50 and n_inf > 5


def test_unconverged_hildreth_steps_are_exact_minimisers():
    """hildreth_max_iter 2: every step Hildreth leaves unsolved is the exact minimiser
    (exact_fallback, the default), never the box clip of an iterate."""
    m = get_model("paper")
    ctrl = make_controller("mpc-nmol", m, "paper", hildreth_max_iter=2)
    x = np.zeros(4)
    seen = 0
    for _ in range(200):
        r = ctrl.step(x, np.array([5.0, 0.0]))
        assert r.fallback is None and r.converged
        if r.status.startswith("optimal-exact"):
            seen += 1
            qp = ctrl.last_qp
            from auv_dive_mpc.hildreth import solve_qp2
            ex = solve_qp2(qp.E, qp.F, qp.M, qp.gamma)
            assert np.max(np.abs(r.du - ex.u)) <= 1e-12 * max(1.0, np.max(np.abs(ex.u)))
        x = m.step(x, r.delta)
    assert seen > 0


@pytest.mark.slow
def test_kf_wave_near_the_surface_has_no_stalled_steps():
    """Case 2 with kf-wave, 10 s from z = 0: every step's command is a QP minimiser (no box
    fallback), and no step runs Hildreth's whole budget and then the box clip."""
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_sim.runner import simulate

    sc = Scenario(case=2, observer="kf-wave", duration=10.0)
    log = simulate(sc)
    assert log.fallback == [], log.fallback[:5]
    assert np.all(log.converged)


def test_no_solution_agrees_with_highs():
    """The pair enumeration of _no_solution against scipy's HiGHS LP on random 2-D sets."""
    from scipy.optimize import linprog

    from auv_dive_mpc.mpc import _no_solution

    rng = np.random.default_rng(5)
    box = np.vstack([-np.eye(2), np.eye(2)])
    n_inf = 0
    for _ in range(400):
        k = rng.integers(1, 12)
        M = np.vstack([box, rng.normal(size=(k, 2))])
        g = np.concatenate([np.full(4, 0.01), rng.normal(-0.005, 0.01, k)])
        lp = linprog(np.zeros(2), A_ub=M, b_ub=g, bounds=[(None, None)] * 2, method="highs")
        if lp.status == 2:
            n_inf += 1
            assert _no_solution(M, g)
        else:
            assert lp.status == 0 and not _no_solution(M, g)
    assert 20 < n_inf < 380


def test_condition_number_of_a_diverging_loops_qp_does_not_overflow():
    """The printed tuning on the remus plant diverges (E8) and its E reaches ~1e200: the closed-form
    2 x 2 condition number must give a number (or inf), never OverflowError (it did on 48 of 138
    scorecard runs of mpc-nmol@paper)."""
    import math

    from auv_dive_mpc.mpc import _cond

    E = np.array([[3e200, 1e199], [1e199, 1e199]])
    c = _cond(E)
    ev = np.linalg.eigvalsh(0.5 * (E + E.T))
    assert c == pytest.approx(ev[-1] / ev[0], rel=1e-9)
    assert _cond(np.array([[1e300, 0.0], [0.0, -1e300]])) == math.inf


def test_the_fast_path_answers_unconverged_steps_exactly_itself():
    """Issue 24 (real time): a step Hildreth leaves unsolved on the two-move fast path takes the
    exact answer of the same rows there (solve_qp2), not the full path's rebuild and second
    Hildreth run: the commands are those of the full path (reference=True) to 1e-12."""
    from auv_dive_mpc.mpc import MpcNmol
    from auv_dive_mpc.tuning import DEFAULT

    m = get_model("remus")
    cfg = DEFAULT.with_overrides(hildreth_max_iter=1)     # one sweep: Hildreth never finishes
    fast, full = MpcNmol(m, cfg), MpcNmol(m, cfg, reference=True)
    x = np.zeros(4)
    on_fast = 0
    for _ in range(300):
        a = fast.step(x, np.array([5.0, 0.0]))
        b = full.step(x, np.array([5.0, 0.0]))
        assert a.fallback is None and a.converged
        assert abs(a.delta - b.delta) <= 1e-12
        if a.status.startswith("optimal-exact") and isinstance(fast._last, tuple):   # kept on the fast path
            on_fast += 1
        x = m.step(x, a.delta)
    assert on_fast == 300
