"""Issue 16: the MPC-NMOL fast path (box-only QP checked against the output rows,
Theta = S h, Hildreth in floats for Nu = 2) gives the commands of the full path
(``MpcNmol(reference=True)``: every step through build_qp and the full constraint
builder) to 1e-9 rad, on recorded closed-loop states and in closed loop."""
import numpy as np
import pytest

from auv_dive_msgs_py.vehicle.model import get_model
from auv_dive_msgs_py.scenario.scenario import Scenario
from auv_dive_mpc import TUNINGS, mpc
from auv_dive_mpc import build_controller
from auv_dive_mpc.hildreth import hildreth, hildreth2
from auv_dive_mpc.linearise import linearise
from auv_dive_mpc.prediction import prediction_matrices, ramp_matrix

TOL = 1e-9


@pytest.mark.parametrize("Np,Nu,block", [(60, 2, 15), (30, 2, 1), (37, 4, 3), (5, 5, 1), (1, 1, 1)])
def test_ramp_matrix_gives_theta(Np, Nu, block):
    m = get_model("remus").resampled(0.1)
    Abar, c = linearise(m, np.array([0.3, -0.1, 2.0, 0.2]), "affine")
    pr = prediction_matrices(Abar, m.B, m.C, Np, Nu, c, block)
    h = np.stack([m.C @ np.linalg.matrix_power(Abar, l) @ m.B for l in range(Np)])   # (Np, 2)
    T3 = (ramp_matrix(Np, Nu, block) @ h).reshape(Nu, Np, 2)
    Theta = T3.transpose(1, 2, 0).reshape(2 * Np, Nu)
    assert np.max(np.abs(Theta - pr.Theta)) <= 1e-12 * np.max(np.abs(pr.Theta))


def test_hildreth2_equals_hildreth_on_random_box_qps():
    rng = np.random.default_rng(3)
    n_active = 0
    for _ in range(300):
        A = rng.normal(size=(2, 2))
        E = A @ A.T + 0.1 * np.eye(2)
        F = rng.normal(size=2) * 3
        M = np.vstack([-np.eye(2), np.eye(2), rng.normal(size=(rng.integers(0, 4), 2))])
        gamma = np.abs(rng.normal(size=len(M))) * 0.5
        Ei = np.linalg.inv(E)
        eta = -(Ei @ F)
        if np.all(M @ eta <= gamma + 1e-12):
            continue
        lam0 = np.where(rng.random(len(M)) < 0.3, rng.random(len(M)), 0.0)
        for polish in (False, True):
            ref = hildreth(E, F, M, gamma, lam0, 1000, 1e-10, Einv=Ei, polish=polish)
            u0, u1, lam, it, conv, viol = hildreth2(tuple(Ei.ravel()), tuple(eta), M.tolist(),
                                                    gamma.tolist(), lam0.tolist(), 1000, 1e-10, polish)
            assert conv == ref.converged
            assert np.max(np.abs(np.array([u0, u1]) - ref.u)) <= 1e-9
            assert np.max(np.abs(np.array(lam) - ref.lam)) <= 1e-7 * (1 + np.max(ref.lam))
            n_active += ref.active > 0
    assert n_active > 100


def _replay(sc, pitch_bound_frac=None):
    """(fast deltas, reference deltas, fast-path steps) on the states of a recorded run of sc;
    ``pitch_bound_frac``: pitch bounds at that fraction of the run's largest |theta^|."""
    from auv_dive_sim.runner import simulate

    log = simulate(sc)
    ref = np.array([sc.z_ref, np.deg2rad(sc.theta_ref_deg)])
    over = {}
    if pitch_bound_frac is not None:
        b = pitch_bound_frac * float(np.max(np.abs(log.xhat[:, 3])))
        over = {"theta_min_rad": -b, "theta_max_rad": b}
    cs = [build_controller(sc, **over)[0] for _ in range(2)]
    cs[1].reference = True
    taken = [0]
    orig = cs[0]._fast

    def counted(x, r):
        res = orig(x, r)
        taken[0] += res is not None
        return res

    cs[0]._fast = counted
    out = np.zeros((2, len(log.t)))
    for k in range(len(log.t)):
        for i, c in enumerate(cs):
            c.set_past(float(log.delta_cmd[k - 1]) if k else 0.0, np.array(log.xhat[k - 1]) if k else None)
            if log.dist is not None:
                c.set_disturbance(log.dist[k])
            out[i, k] = c.step(log.xhat[k], ref).delta
    return out[0], out[1], taken[0], log


@pytest.mark.slow
def test_fast_commands_equal_reference_on_recorded_states():
    sc = Scenario(case=2, duration=6.0)
    fast, full, taken, log = _replay(sc)
    assert np.max(np.abs(fast - full)) <= TOL
    assert np.max(np.abs(fast - log.delta_cmd)) <= TOL
    assert taken > 0.9 * len(fast)        # the fast path is the common one


@pytest.mark.slow
def test_fast_commands_equal_reference_with_binding_pitch_rows():
    # pitch bounds inside the run's pitch range bind: the fast path must hand those steps over
    # (2 s: every step of the dive start is handed over, measured; the mix of fast and full
    # steps is checked by test_fast_equals_reference_on_recorded_states_quick)
    sc = Scenario(case=1, duration=2.0)
    fast, full, taken, _ = _replay(sc, 0.7)
    assert np.max(np.abs(fast - full)) <= TOL
    assert taken < len(fast)              # the full path takes the steps with binding pitch rows


@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2, 3])
def test_closed_loop_equals_reference(case, monkeypatch):
    from auv_dive_sim.runner import simulate

    sc = Scenario(case=case, duration=4.0)
    fast = simulate(sc)
    orig = mpc.MpcNmol.__init__
    monkeypatch.setattr(mpc.MpcNmol, "__init__",
                        lambda self, model, config, reference=False: orig(self, model, config, reference=True))
    full = simulate(sc)
    assert TUNINGS["default"].qp_solver == "hildreth"
    assert np.max(np.abs(fast.delta_cmd - full.delta_cmd)) <= TOL
    assert np.max(np.abs(fast.x - full.x)) <= TOL


@pytest.mark.parametrize("Np,Nu,block", [(60, 2, 15), (30, 2, 1), (37, 4, 3), (5, 5, 1)])
def test_band_prediction_equals_prediction_matrices(Np, Nu, block):
    from auv_dive_mpc.prediction import BandPrediction

    m = get_model("remus").resampled(0.1)
    x = np.array([0.3, -0.1, 2.0, 0.2])
    Abar, c = linearise(m, x, "affine")
    pr = prediction_matrices(Abar, m.B, m.C, Np, Nu, c, block)
    bp = BandPrediction(m.A, m.B, m.C, Np, Nu, block)
    bp.set_block(*Abar[:2, :2].ravel())
    up = 0.05
    Xb = bp.solve(x.tolist(), (m.B * up + c).tolist())
    o = bp.order
    Xs = Xb[bp.nx:, :Nu + 1].reshape(Np, bp.nx, Nu + 1)[:, [o.index(r) for r in (2, 3)], :]   # (Np, 2, .)
    free = pr.Psi @ x + pr.Gamma * up + pr.offset
    assert np.max(np.abs(Xs[:, :, 1].reshape(-1) - free)) <= 1e-12 * np.max(np.abs(free))
    cols = [0] + list(range(2, Nu + 1))
    for j, col in enumerate(cols):
        assert np.max(np.abs(Xs[:, :, col].reshape(-1) - pr.Theta[:, j])) <= 1e-12 * np.max(np.abs(pr.Theta))


@pytest.mark.parametrize("case,duration", [(1, 2.5), (2, 2.5)])
def test_fast_equals_reference_on_recorded_states_quick(case, duration):
    # case 1: the dive start (rate limit binding); case 2: waves; >= 200 states each
    fast, full, taken, log = _replay(Scenario(case=case, duration=duration))
    assert len(fast) >= 200
    assert np.max(np.abs(fast - full)) <= TOL
    assert taken > 0.9 * len(fast)
    # constraints active on many of those steps (the box QP is not the unconstrained optimum)
    sc = Scenario(case=case, duration=duration)
    c = build_controller(sc)[0]
    ref = np.array([sc.z_ref, np.deg2rad(sc.theta_ref_deg)])
    active = 0
    for k in range(len(log.t)):
        c.set_past(float(log.delta_cmd[k - 1]) if k else 0.0, np.array(log.xhat[k - 1]) if k else None)
        c.set_disturbance(log.dist[k])
        active += c.step(log.xhat[k], ref).active_constraints > 0
    assert active > 0.3 * len(log.t)


@pytest.mark.slow
def test_fast_steps_solve_the_full_qp_clarabel():
    # independent solver: the full QP of eq. (57) (all rows of eq. 53-55, no reductions) by
    # Clarabel through cvxpy, against the fast path's first move
    cp = pytest.importorskip("cvxpy")
    sc = Scenario(case=1, duration=1.5)
    from auv_dive_sim.runner import simulate

    log = simulate(sc)
    ref = np.array([sc.z_ref, np.deg2rad(sc.theta_ref_deg)])
    # the depth guidance (issue 24) moves the pitch reference with the history of z^, which
    # these sampled steps skip; it changes only the reference the QP is built on
    fast = build_controller(sc, guidance_kzd=0.0)[0]
    full = build_controller(sc, guidance_kzd=0.0)[0]
    full.reference = True
    n_active = 0
    for k in range(0, len(log.t), 5):
        for c in (fast, full):
            c.set_past(float(log.delta_cmd[k - 1]) if k else 0.0, np.array(log.xhat[k - 1]) if k else None)
            c.set_disturbance(log.dist[k])
        qp, _cons, pred, free = full.build_qp(log.xhat[k], ref)
        M, gamma = full.cons.full(pred.Theta, free, full.u_prev)
        r = fast.step(log.xhat[k], ref)
        u = cp.Variable(qp.E.shape[0])
        s = np.max(np.abs(qp.E))            # scaling leaves the minimiser unchanged
        keep = np.abs(M).sum(axis=1) > 0    # rows 0 <= gamma (theta(k+1), E11) say nothing about u
        assert np.all(gamma[~keep] >= 0)
        prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(u, cp.psd_wrap(qp.E / s)) + (qp.F / s) @ u),
                          [M[keep] @ u <= gamma[keep]])
        prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
        assert prob.status == "optimal"
        # Clarabel's primal is an interior-point approximation: where the cost's linear term is
        # large its u is 4e-7 from the minimiser at a worse cost (k = 145 of the calm dive with the
        # calm bias, issue 24).  So: the fast move is feasible, its cost no worse than Clarabel's,
        # and (E positive definite) within 1e-6 of Clarabel's u
        cost = lambda v: 0.5 * v @ qp.E @ v + qp.F @ v          # noqa: E731
        assert np.max(M[keep] @ r.du - gamma[keep]) <= 1e-9 * max(1.0, np.max(np.abs(gamma[keep])))
        assert cost(r.du) <= cost(u.value) + 1e-12 * max(1.0, abs(cost(u.value)))
        assert np.max(np.abs(r.du - u.value)) <= 1e-6 * max(1.0, np.max(np.abs(u.value)))
        n_active += r.active_constraints > 0
    assert n_active >= 10


@pytest.mark.slow
def test_fast_equals_reference_with_the_load_forecast():
    # the forecast enters the fast path's banded solve, the reference path's cascade response
    fast, full, taken, log = _replay(Scenario(case=2, duration=2.5, observer="kf-wave", disturbance="forecast"))
    assert np.max(np.abs(fast - full)) <= TOL
    assert np.max(np.abs(fast - log.delta_cmd)) <= TOL
    assert taken > 0.5 * len(fast)        # measured 221 of 250 (the surface entry binds pitch rows)


@pytest.mark.parametrize("opts", [dict(offset_free="off"), dict(), dict(observer="kf-wave", disturbance="forecast")])
def test_full_path_builds_with_and_without_a_load_estimate(opts):
    # build_qp (the full path every fallback takes) with no hook, an inactive one and a forecast
    c = build_controller(Scenario(case=2, **opts))[0]
    x, ref = np.array([0.1, 0.01, 2.0, 0.05]), np.array([5.0, 0.0])
    qp, _cons, _pred, _free = c.build_qp(x, ref)
    if c.disturbance is not None:
        c.set_disturbance(np.full(len(c.disturbance.load.names), 0.1))
        qp2 = c.build_qp(x, ref)[0]
        assert np.all(np.isfinite(qp2.F))
    assert np.all(np.isfinite(qp.F))


# ---- the per-step shortcuts of the fast path (issue 16, second round) -----------------------

def _default_ctrl(**over):
    from auv_dive_mpc import make_controller

    return make_controller("mpc-nmol", get_model("remus"), tuning="default", **over)


def test_reference_check_cache_still_rejects_bad_references():
    # check_reference skips the checks for the numbers it passed last: an array changed in
    # place, a new bad array and a non-finite entry are still rejected
    from auv_dive_msgs_py.scenario.errors import BadInput

    c = _default_ctrl(theta_min_rad=-0.5, theta_max_rad=0.5, z_min=0.0, z_max=50.0)
    x = np.array([0.5, 0.0, 2.0, 0.05])
    ref = np.array([5.0, 0.0])
    c.step(x, ref)
    c.step(x, ref)
    for bad in ([5.0, 0.6], [5.0, -0.6], [60.0, 0.0], [-1.0, 0.0], [np.nan, 0.0], [5.0, np.inf]):
        ref[:] = bad                                   # the same array object, new numbers
        with pytest.raises(BadInput):
            c.step(x, ref)
        with pytest.raises(BadInput):
            c.check_reference(np.array(bad))
        with pytest.raises(BadInput):
            c.check_reference(list(bad))
    ref[:] = [5.0, 0.0]
    assert np.array_equal(c.check_reference(ref), [5.0, 0.0])
    # a big-endian float64 array takes the general conversion, the same numbers
    assert np.array_equal(c.check_reference(np.array([5.0, 0.1], dtype=">f8")), [5.0, 0.1])


def test_step_result_fast_construction_equals_the_dataclass():
    import dataclasses

    from auv_dive_mpc.base import StepResult, result

    du = np.array([0.1, -0.2])
    a = result(0.3, 2, True, 1, 1e-9, None, 12.5, "optimal", du)
    b = StepResult(delta=0.3, iterations=2, converged=True, active_constraints=1, max_violation=1e-9,
                   fallback=None, solve_time_us=12.5, status="optimal", du=du)
    assert a == b and type(a) is StepResult
    assert [getattr(a, f.name) is getattr(b, f.name) or getattr(a, f.name) == getattr(b, f.name)
            for f in dataclasses.fields(StepResult)] == [True] * 9
    with pytest.raises(dataclasses.FrozenInstanceError):
        a.delta = 0.0
    assert result(0.0, 0, False, 0, 0.0, "hold", 0.0, "hold").du is None


@pytest.mark.parametrize("frac", [0.6, 0.9, 1.3])
def test_fast_output_bound_decisions_equal_an_exact_check(frac):
    # The fast path accepts the box-QP minimiser when it satisfies every output row of eq. (55),
    # or when the rows it violates are rows no move satisfies (the full path drops exactly
    # those): then its command and status are the full path's.  Independent check on many
    # states: the outputs at that minimiser from prediction_matrices (build_qp's prediction,
    # not the banded solve), against the pitch bounds, and the full path (reference=True).
    xs = []
    rng = np.random.default_rng(11)
    for _ in range(400):
        xs.append(np.array([rng.normal(0.3, 0.3), rng.normal(0, 0.1), rng.uniform(0, 30), rng.normal(0, 0.4)]))
    b = frac * 0.6
    c = _default_ctrl(theta_min_rad=-b, theta_max_rad=b)
    got = {}
    orig = c._solve_box2

    def spy(E, F, M, gamma, lam0):
        got["sol"] = orig(E, F, M, gamma, lam0)
        return got["sol"]

    c._solve_box2 = spy
    n_acc = n_rej = n_unreach = 0
    for x in xs:
        if abs(x[3]) > 0.9 * b:
            continue
        u = float(rng.uniform(-0.3, 0.3))
        c.reset(u)
        ref = np.array([float(rng.uniform(0, 40)), 0.0])
        _qp, _cons, pred, free = c.build_qp(x, ref)      # before _fast moves u(k-1)
        got.clear()
        out = c._fast(x, ref)
        sol = got.get("sol")
        if sol is None:
            continue
        du = np.array(sol[0])
        theta = (pred.Theta @ du + free)[1::2]
        margin = np.min(np.concatenate([b - theta, theta + b]))
        if abs(margin) < 1e-9:          # a tie at round-off: either decision is right
            continue
        if margin > 0:
            assert out is not None, (x, u, margin)
            n_acc += 1
            continue
        if out is None:
            n_rej += 1
            continue
        # accepted with violated rows: they must be unreachable, and the full path must agree
        full = _default_ctrl(theta_min_rad=-b, theta_max_rad=b)
        full.reference = True
        full.reset(u)
        r = full.step(x, ref)
        # (the full path may reach the same minimiser by Hildreth or by its exact solve)
        assert r.status.endswith("+unreachable-output-bound") and out[4].endswith("+unreachable-output-bound")
        assert abs(out[0] - r.delta) <= TOL
        assert out[3] == pytest.approx(r.max_violation, rel=1e-9, abs=1e-12)
        n_unreach += 1
    assert n_acc > 20 and n_rej > 20
    assert n_unreach > 20               # measured 72 / 80 / 92: the branch is exercised
