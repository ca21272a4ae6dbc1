"""Issues 14 and 17: load model identification, kf-wave invariants, augmented NROO
existence, the MPC's known-input prediction and target, offset-free property,
plant perturbations, forecast refusal."""
from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from auv_dive_msgs_py.scenario.errors import BadInput
from auv_dive_msgs_py.vehicle.loadmodel import (AugmentedModel, LoadModel, encounter_load_spectra,
                                        identify_oscillators, make_load_model, offset_free_rank,
                                        pm_spectrum)
from auv_dive_msgs_py.vehicle.model import get_model
from auv_dive_msgs_py.scenario.scenario import Scenario


# --- the load model ----------------------------------------------------------------
def test_pm_spectrum_is_the_simulators():
    from auv_dive_sim.physics.waves import pm_spectrum as sim_pm

    w = np.linspace(0.3, 8, 50)
    assert np.array_equal(pm_spectrum(w, 0.88), sim_pm(w, 0.88))


@pytest.mark.slow
def test_oscillators_match_the_simulated_loads():
    """sigma from the spectrum vs the RMS of the simulator's Morison loads on a
    vehicle held at 5 m (600 s); w0 vs the periodogram peak."""
    from auv_dive_sim.physics.waves import SeaState, WaveField

    oz, om = identify_oscillators(0.88, 45.0, 1.51, 5.0)
    assert 1.0 < oz.omega0 < 1.4 and 0.1 < oz.zeta < 0.4
    assert om.omega0 > oz.omega0            # the moment weighs short waves more (k x)
    wf = WaveField(SeaState(seed=3), U=1.51)
    t = np.arange(0, 600, 0.05)
    L = np.array([wf.loads(tt, [0, 0, 5.0, 0]) for tt in t])
    rms = np.sqrt(np.mean(L ** 2, axis=0))
    assert abs(oz.sigma / rms[0] - 1) < 0.15, (oz.sigma, rms)
    assert abs(om.sigma / rms[1] - 1) < 0.15, (om.sigma, rms)
    f = np.fft.rfftfreq(len(t), 0.05) * 2 * np.pi
    P = np.abs(np.fft.rfft(L[:, 0])) ** 2
    Ps = np.convolve(P, np.ones(41) / 41, mode="same")
    assert abs(f[np.argmax(Ps)] - oz.omega0) < 0.2


def test_oscillator_identification_is_memoised_and_equal_to_a_fresh_fit():
    from auv_dive_msgs_py.vehicle import loadmodel as lm
    from auv_dive_msgs_py.vehicle.model import RemusCoefficients

    args = (0.7, 30.0, 1.51, 4.0)
    first = identify_oscillators(*args)
    assert identify_oscillators(np.float64(0.7), 30, 1.51, 4.0) is first       # the same key
    we, SZ, SM = encounter_load_spectra(*args)
    assert first == (lm._fit("Z_wave", we, SZ), lm._fit("M_wave", we, SM))
    other = identify_oscillators(*args, RemusCoefficients(hull_diameter=0.25))  # a different hull
    assert other != first


def test_oscillator_discretisation_stationary_variance():
    oz, _ = identify_oscillators(0.88, 45.0, 1.51, 5.0)
    Ad, Qd = oz.discrete(0.01)
    from scipy.linalg import solve_discrete_lyapunov

    S = solve_discrete_lyapunov(Ad, Qd)
    assert abs(math.sqrt(S[0, 0]) / oz.sigma - 1) < 1e-3


def test_encounter_spectrum_preserves_variance():
    we, SZ, _ = encounter_load_spectra(0.88, 45.0, 1.51, 5.0)
    oz, _ = identify_oscillators(0.88, 45.0, 1.51, 5.0)
    assert abs(np.sum(SZ) * (we[1] - we[0]) - oz.sigma ** 2) < 1e-9 * oz.sigma ** 2


def test_offset_free_detectability_and_augmented_observability():
    from auv_dive_observer.nroo_aug import existence

    for preset in ("remus", "paper"):
        base = get_model(preset)
        r, n = offset_free_rank(base)
        assert r == n == 6
        for waves in (False, True):
            info = existence(AugmentedModel(base, make_load_model(0.01, waves=waves, bias=True)))
            assert info["observable"]


def test_unobservable_augmentation_is_refused():
    """A bias on z (not through D) next to the integrator z: rank drops, PBH says so."""
    from auv_dive_observer.transform import check_existence

    base = get_model("remus")
    A = np.zeros((5, 5))
    A[:4, :4] = base.A
    A[4, 4] = 1.0
    A[0, 4] = 0.0                     # a disturbance state that feeds nothing
    C = np.zeros((2, 5))
    C[0, 2] = C[1, 3] = 1
    with pytest.raises(BadInput, match="not observable"):
        check_existence(A, C, np.zeros((5, 1)), require_rank_condition=False)


# --- kf-wave ----------------------------------------------------------------------
@pytest.mark.parametrize("waves", [False, True])
def test_kf_gain_invariants(waves):
    from auv_dive_observer.kf_wave import KfWave

    kf = KfWave(get_model("remus"), make_load_model(0.01, waves=waves, bias=True), 0.01, math.radians(0.1))
    A, C, Q, R, P, K = kf.aug.A, kf.aug.C, kf.Q, kf.R, kf.P, kf.K
    # Riccati solution: residual of the DARE and agreement with scipy on the transposed problem
    S = C @ P @ C.T + R
    res = A @ P @ A.T - A @ P @ C.T @ np.linalg.solve(S, C @ P @ A.T) + Q - P
    assert np.max(np.abs(res)) < 1e-9 * np.max(np.abs(P))
    assert np.allclose(P, solve_discrete_are(A.T, C.T, Q, R), rtol=1e-8, atol=0)
    assert np.all(np.linalg.eigvalsh(P) > 0)
    # error dynamics of the filter: x~(k+1) = (I - K C) A x~(k)
    rho = max(abs(np.linalg.eigvals((np.eye(kf.aug.n) - K @ C) @ A)))
    assert rho < 1.0
    assert rho > 0.9                  # not a dead-beat filter (R is not zero)


def test_kf_tracks_a_constant_force_on_the_design_model():
    from auv_dive_observer.kf_wave import KfWave

    base = get_model("remus")
    kf = KfWave(base, make_load_model(0.01, waves=False, bias=True))
    x = np.zeros(4)
    b = np.array([9.0, -0.5])
    for k in range(3000):
        y = x[2:].copy()
        kf.update(y, 0.01)
        x = base.step(x, 0.01, b)
    assert np.allclose(kf.d, b, rtol=0.02, atol=0.05), kf.d
    assert abs(kf.xhat[0] - x[0]) < 1e-3


def test_kf_surface_gate_forgets_the_loads_learnt_above_it():
    """kf-wave's surface gate (issue 24): the load states are 0 the step the measured depth
    passes SURFACE_GATE_M going down, and learnt again below it; above the gate (and at
    depth) they are left to the filter."""
    from auv_dive_observer.kf_wave import SURFACE_GATE_M, KfWave

    base = get_model("remus")
    kf = KfWave(base, make_load_model(0.01, waves=True, bias=True))
    x = np.zeros(4)
    b = np.array([-9.0, 0.5])          # the design model sinks past the gate
    crossed, before = None, None
    for k in range(3000):
        y = x[2:].copy()
        kf.update(y, 0.01)
        if crossed is None:
            if y[0] >= SURFACE_GATE_M:
                crossed = k
                assert np.all(kf.d == 0.0)          # forgotten at the crossing
                assert np.any(before != 0.0)        # and only then: above the gate it learnt
            else:
                before = kf.d
        x = base.step(x, 0.01, b)
    assert crossed is not None and x[2] > SURFACE_GATE_M
    assert np.allclose(kf.load_estimate(), b, rtol=0.05, atol=0.1), kf.load_estimate()   # learnt again
    # a vehicle that stays below the gate keeps what it learns
    kf2 = KfWave(base, make_load_model(0.01, waves=True, bias=True))
    x = np.array([0.0, 0.0, 3.0, 0.0])
    for k in range(200):
        kf2.update(x[2:].copy(), 0.01)
        x = base.step(x, 0.01, b)
    assert np.all(kf2.d != 0.0)


# --- augmented NROO ------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("rw_m", [0.1, None])
def test_augmented_nroo_bias_certified_by_lmi20(rw_m):
    """LMI (20) certifies the bias-only NROO gain with a 0.1 N m/sqrt(s) moment bias
    (measured: max eigenvalue -1e-7); the default 0.03 (docs/notes/offsetfree.md) is
    not certified (measured +0.259 on this code; 0.05: +0.16): its margin is asserted."""
    from auv_dive_observer.nroo_aug import certify_augmented, reduced_gain
    from auv_dive_observer.lmi import spectral_radius

    aug = AugmentedModel(get_model("remus"), make_load_model(0.01, waves=False, bias=True, bias_rw_m=rw_m))
    G, P, part = reduced_gain(aug)
    assert G.shape == (4, 2)
    assert spectral_radius(part.A11 - G @ part.A21) < 1.0
    cert = certify_augmented(aug, G)
    if rw_m is None:
        # the default is not certified (the target, max eigenvalue < 0, is in docs/robustness.md):
        # hold the measured margin, 0.259, so it cannot drift further unnoticed
        assert not cert["feasible"] and cert["lmi_max_eig"] <= 0.30, cert
    else:
        assert cert["feasible"] and cert["lmi_max_eig"] < 0


@pytest.mark.slow
def test_sea_state_bias_gains_calm_certified_waves_stable():
    """The bias intensities of the design sea (loadmodel.bias_rw_for, issue 24): the calm
    gain (BIAS_RW_CALM) is certified by LMI (20) (measured max eigenvalue -1e-7); the wave
    gain (BIAS_RW_WAVES) is stable but not certified (measured +0.60; docs/robustness.md)."""
    from auv_dive_msgs_py.vehicle.loadmodel import BIAS_RW_CALM, BIAS_RW_WAVES
    from auv_dive_observer.lmi import spectral_radius
    from auv_dive_observer.nroo_aug import certify_augmented, reduced_gain

    for rw, certified in ((BIAS_RW_CALM, True), (BIAS_RW_WAVES, False)):
        aug = AugmentedModel(get_model("remus"), make_load_model(0.01, waves=False, bias=True,
                                                                 bias_rw_z=rw[0], bias_rw_m=rw[1]))
        G, P, part = reduced_gain(aug)
        assert spectral_radius(part.A11 - G @ part.A21) < 1.0, rw
        if certified:
            cert = certify_augmented(aug, G)
            assert cert["feasible"] and cert["lmi_max_eig"] < 0, (rw, cert)


def test_augmented_nroo_wave_gain_is_stable():
    from auv_dive_observer.nroo_aug import reduced_gain
    from auv_dive_observer.lmi import spectral_radius

    aug = AugmentedModel(get_model("remus"), make_load_model(0.01, waves=True, bias=True))
    G, P, part = reduced_gain(aug)
    assert G.shape == (8, 2)
    assert spectral_radius(part.A11 - G @ part.A21) < 1.0


def test_augmented_nroo_equals_design_model_noise_free():
    """On the augmented design model itself (constant load), the NROO converges to the truth."""
    from auv_dive_observer.nroo_aug import AugmentedNroo

    base = get_model("remus")
    obs = AugmentedNroo(base, make_load_model(0.01, waves=False, bias=True))
    x = np.zeros(4)
    b = np.array([-5.0, 0.4])
    # 80 s: with the moment bias at 0.03 N m/sqrt(s) the estimate is within 0.01 N of b
    # (measured -4.991, 0.395 N); after 40 s it is still 0.07 N off (0.1: 0.0005 N)
    for k in range(8000):
        obs.update(x[2:].copy(), 0.0)
        x = base.step(x, 0.0, b)
    obs.update(x[2:].copy(), 0.0)
    assert np.allclose(obs.d, b, atol=0.05) and np.allclose(obs.xhat, x, atol=1e-3)


# --- the MPC hook ----------------------------------------------------------------------
def _forecast_case():
    """(controller, its hook, Abar, C, the cascade's output response) at one state with load states."""
    from auv_dive_mpc import build_controller

    ctrl, _ = build_controller(Scenario(observer="kf-wave", disturbance="forecast"))
    h = ctrl.disturbance
    h.set(np.array([5.0, 2.0, 0.2, -0.1, 3.0, 0.1]))
    x = np.array([0.05, 0.01, 4.8, 0.02])
    ctrl.build_qp(x, np.array([5.0, 0.0]))
    Ab, C = ctrl._Abar.copy(), ctrl._C
    return ctrl, h, Ab, C, h.output_response(Ab, C)


def test_forecast_response_equals_direct_simulation():
    ctrl, h, Ab, C, y = _forecast_case()
    v = h.sequence()
    xx = np.zeros(4)
    out = []
    for i in range(ctrl.config.Np):
        xx = Ab @ xx + v[i]
        out.append(C @ xx)
    assert np.max(np.abs(np.concatenate(out) - y)) < 1e-12 * max(1.0, np.max(np.abs(y)))
    # v(0) is the load half a prediction step ahead (the forecast's oscillators), through D_p
    w_half = h.load.resampled(ctrl.Tp / 2, ctrl.config.forecast_zeta_scale).Ad[:4, :4] @ h.d[:4]
    assert np.allclose(v[0], ctrl.pmodel.D @ np.array([w_half[0], w_half[2]]))


@pytest.mark.parametrize("preset", ["remus", "paper"])
def test_closed_form_target_equals_newton(preset):
    from auv_dive_mpc.disturbance import SteadyTarget, steady_target

    m = get_model(preset)
    T = SteadyTarget(m)
    for b in ([9.0, 0.0], [-9.0, 0.3], [0.0, 0.0], [20.0, -1.5]):
        xs, us = steady_target(m, np.array(b), 5.0, iters=10)
        F = m.step(xs, us, np.array(b)) - xs
        assert np.max(np.abs(F)) < 1e-12
        assert abs(T.theta(np.array(b)) - xs[3]) < 1e-12


@pytest.mark.slow
def test_offset_free_property_design_model():
    """A constant unmodelled force on the design model itself: zero steady-state depth error
    with the offset-free MPC + augmented NROO, a clear offset without."""
    from auv_dive_mpc import build_controller
    from auv_dive_observer import build_estimator

    base = get_model("remus")
    b = np.array([-6.0, 0.2])           # 6 N up (buoyant), 0.2 N m nose up
    out = {}
    for of in ("on", "off"):
        sc = Scenario(case=1, offset_free=of)
        obs = build_estimator(sc)
        ctrl, _ = build_controller(sc)
        x = np.array([0.0, 0.0, 5.0, 0.0])
        obs.reset(x)
        u = 0.0
        # without the bias the hull leaves 5 m at once (2.6 m off at 10 s, 30 m at 40 s, where
        # the QP falls back on most steps: 3.9 ms a step), so 20 s of it show the offset
        for k in range(20000 if of == "on" else 2000):
            xh = obs.update(x[2:].copy(), u)
            ctrl.set_disturbance(getattr(obs, "d", None))
            u = ctrl.step(xh, np.array([5.0, 0.0])).delta
            x = base.step(x, u, b)
        out[of] = x
    assert abs(out["on"][2] - 5.0) < 2e-4, out["on"]      # 200 s: measured 4.5e-5
    assert abs(out["off"][2] - 5.0) > 0.05, out["off"]     # 20 s: measured 9.4 m


# --- scenario / CLI ---------------------------------------------------------------------
@pytest.mark.parametrize("opts, needle", [
    (dict(disturbance="forecast", observer="nroo"), "needs an observer with a load estimate"),
    (dict(disturbance="forecast", case=1), "needs an observer with a load estimate"),   # auto: nroo in calm
    (dict(disturbance="forecast", observer="foo"), "needs an observer with a load estimate"),
    (dict(buoyancy_n=31.0), "outside"),
    (dict(fin_scale=0.05), "outside"),
    (dict(plant_coeffs="Z_ww=-2000"), "outside"),
    (dict(plant_coeffs="Z_ww=131"), "outside"),
    (dict(plant_coeffs="B=308"), "buoyancy"),
    (dict(plant_coeffs="nope=1"), "unknown plant coefficient"),
    (dict(plant="paper", buoyancy_n=3.0), "remus plant only"),
    (dict(offset_free="on", observer="foo"), "bias model"),
])
def test_bad_disturbance_options(opts, needle):
    with pytest.raises(BadInput, match=needle):
        Scenario(**opts)


def test_cli_forecast_refusal_exits_2(tmp_path):
    from conftest import VENV_BIN
    import os

    r = subprocess.run([os.path.join(VENV_BIN, "auv-dive"), "simulate", "--disturbance", "forecast",
                        "--observer", "nroo", "--duration", "0.1", "--out", str(tmp_path / "x")], capture_output=True, text=True)
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "load estimate" in r.stderr
    r = subprocess.run([os.path.join(VENV_BIN, "auv-dive"), "simulate", "--buoyancy-n", "99",
                        "--duration", "0.1", "--out", str(tmp_path / "y")], capture_output=True, text=True)
    assert r.returncode == 2 and "buoyancy_n" in r.stderr


def test_paper_tuning_is_untouched():
    from auv_dive_mpc import build_controller

    sc = Scenario(tuning="paper")
    assert not sc.offset_free_on and not sc.forecast_on
    ctrl, sb = build_controller(sc)
    assert ctrl.disturbance is None and sb is None
    from auv_dive_mpc.tuning import PAPER, MpcConfig

    assert PAPER == MpcConfig() and not PAPER.offset_free


def test_plant_perturbation_reaches_the_plant_only():
    from auv_dive_mpc import build_controller
    from auv_dive_sim.runner import build_plant

    sc = Scenario(case=1, buoyancy_n=9.0, fin_scale=0.5, plant_coeffs="Z_ww=-150")
    plant, _ = build_plant(sc)
    assert plant.B - plant.W == 9.0
    assert plant.coeffs.Z_delta_at_U == -48.7 * 0.5 and plant.coeffs.Z_ww == -150.0
    assert np.array_equal(build_controller(sc, **sc.actuator_overrides)[0].model.B, get_model("remus").B)
    assert Scenario.from_dict(sc.to_dict()) == sc


# --- the perturbations on the in-process loop (issue 17 numbers) --------------------------
PERTURBATIONS = [dict(buoyancy_n=9.0), dict(buoyancy_n=3.0), dict(buoyancy_n=-3.0), dict(buoyancy_n=-9.0),
                 dict(fin_scale=2.0)]


@pytest.mark.slow
@pytest.mark.parametrize("observer", ["nroo", "truth"])
@pytest.mark.parametrize("pert", PERTURBATIONS)
def test_offset_free_under_plant_perturbation(observer, pert):
    from auv_dive_sim.disturb_study import run_metrics

    m = run_metrics(Scenario(case=1, observer=observer, **pert))
    assert m["max_err_after_40"] <= 0.3 and abs(m["z60_err"]) <= 0.05, m
    assert m["max_pitch_deg"] <= 45.0 and not m["saturated"], m


#: measured (2026-12-22): (|z(60) - 5|, max |z - 5| after 40 s) with the NROO and the bias alone,
#: fin lift x 0.25: 0.600 / 0.769 m, x 0.5: 0.225 / 0.282 m; issue 17 asks for 0.05 / 0.3 m,
#: which the default reaches only with the fin-effectiveness estimate (tests/test_fin_estimate.py).
#: The floors below are the measured values + ~5 %, so a regression fails here.
LOW_FIN_FLOOR = {0.25: (0.63, 0.81), 0.5: (0.24, 0.30)}


@pytest.mark.slow
@pytest.mark.parametrize("fin", [0.25, 0.5])
def test_low_fin_effectiveness_with_the_bias_alone_holds_its_measured_floor(fin):
    """With the fin-effectiveness estimate off (it is on by default: tests/test_fin_estimate.py
    checks the issue-17 targets with it).  Measured: the additive bias does not cover a 2-4x
    weaker fin (the bias has to follow a delta-proportional error during every manoeuvre; a
    slow oscillation of the bias and the target pitch remains): the gap to 0.05 / 0.3 m is in
    docs/robustness.md; here the measured floor is held."""
    from auv_dive_sim.disturb_study import run_metrics

    m = run_metrics(Scenario(case=1, fin_scale=fin, fin_estimate="off"))   # the bias alone
    assert m["max_pitch_deg"] <= 45.0 and not m["saturated"], m
    z60, e40 = LOW_FIN_FLOOR[fin]
    assert abs(m["z60_err"]) <= z60 and m["max_err_after_40"] <= e40, m


@pytest.mark.slow
def test_nominal_case1_within_10_percent_of_before():
    from auv_dive_sim.disturb_study import run_metrics

    before = run_metrics(Scenario(case=1, offset_free="off"))
    after = run_metrics(Scenario(case=1))
    assert abs(after["max_elevator_deg"] / before["max_elevator_deg"] - 1) <= 0.10, (before, after)
    assert after["settling_s"] is not None and abs(after["z60_err"]) < 0.01, after
    # measured: 23.7 s against 24.3 s with the moment bias at 0.03 N m/sqrt(s) (0.1: 30.6 s)
    assert abs(after["settling_s"] / before["settling_s"] - 1) <= 0.10, (before, after)


@pytest.mark.slow
def test_wave_case_depth_rms_not_worse_with_offset_free():
    """Issue 17: Case 2 depth RMS after 30 s, seeds 0-4, default (offset-free) no worse
    than offset-free off by more than 10 % (measured: 0.321 vs 0.348 m)."""
    from auv_dive_sim.disturb_study import mean, run_metrics

    rms = {of: mean([run_metrics(Scenario(case=2, seed=s, offset_free=of)) for s in range(5)], "rms_after_30")
           for of in ("off", "on")}
    assert rms["on"] <= 1.10 * rms["off"], rms


def test_state_bias_estimator_time_constant():
    """On the design model with a constant load b the estimate is first order:
    b^(k) = (1 - (1 - Ts/tau)^k) b exactly (the true state and the model agree)."""
    from auv_dive_mpc.disturbance import TAU_STATE_BIAS, StateBiasEstimator

    model = get_model("remus")
    est = StateBiasEstimator(model)
    b = np.array([9.0, -0.5])
    x = np.array([0.0, 0.0, 5.0, 0.0])
    n = int(round(TAU_STATE_BIAS / model.Ts))
    est.update(x, 0.0)
    for _ in range(n):
        x = model.step(x, 0.01, b)
        bh = est.update(x, 0.01)
    expect = (1 - (1 - model.Ts / TAU_STATE_BIAS) ** n) * b
    assert np.allclose(bh, expect, rtol=1e-6, atol=1e-9), (bh, expect)
    assert 0.6 < bh[0] / b[0] < 0.65          # one time constant: 1 - 1/e


def test_forecast_in_the_banded_solve_equals_the_cascade_response():
    """The fast path adds v(i) to the banded solve's right-hand side; its output response
    equals the cascade's (``output_response``, checked above against direct simulation)."""
    from auv_dive_mpc.prediction import BandPrediction

    ctrl, h, Ab, C, y = _forecast_case()
    m = ctrl.pmodel
    Np = ctrl.config.Np
    bp = BandPrediction(m.A, m.B, C, Np, ctrl.config.Nu, ctrl.config.move_block)
    bp.set_block(*Ab[:2, :2].ravel())
    zero = [0.0] * 4
    Xb = bp.solve(zero, zero, 1.0, h.forcing_sequence(bp.order))
    got = Xb[bp.nx:, 1].reshape(Np, bp.nx)[:, list(bp.rows)].reshape(-1)
    assert np.max(np.abs(got - y)) < 1e-12 * max(1.0, np.max(np.abs(y)))
    assert np.max(np.abs(y)) > 1e-3                      # a forecast that moves the outputs
