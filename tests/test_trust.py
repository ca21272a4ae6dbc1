"""Issue 24: the depth-rate guidance of the MPC (auv_dive_mpc/guidance.py, `--tuning guided`,
and the default in waves: tuning.for_sea) and the floors it reaches (docs/controller_design.md).

The slow tests assert the floors measured, not the issue's targets (the gaps are in the doc).
"""
import dataclasses
import math

import numpy as np
import pytest

from auv_dive_msgs_py.scenario.errors import BadInput
from auv_dive_mpc import TUNINGS, MpcConfig, make_controller
from auv_dive_mpc.guidance import BiasLowPass, DepthGuidance


def test_guidance_rate_of_a_ramp_and_its_saturation():
    g = DepthGuidance(0.01, 0.0, 0.6, 0.5, math.radians(30.0))
    th = [g.theta_d(0.3 * k * 0.01, 5.0) for k in range(2000)]   # z^ descending at 0.3 m/s
    assert th[0] == 0.0                      # no rate before two samples
    assert th[-1] == pytest.approx(0.6 * 0.3, rel=1e-9)   # the filter has converged (20 s = 40 tau)
    g2 = DepthGuidance(0.01, 0.2, 0.0, 0.5, math.radians(30.0))
    assert g2.theta_d(0.0, 5.0) == pytest.approx(-math.radians(30.0))   # -0.2 * 5 = -1 rad -> -30 deg
    assert g2.theta_d(4.5, 5.0) == pytest.approx(-0.1)


def test_guidance_integral_is_conditional():
    g = DepthGuidance(0.01, 0.2, 0.0, 0.5, math.radians(30.0), k_i=0.1)
    for _ in range(100):
        g.theta_d(0.0, 5.0)                  # 5 m off: outside the band and saturated
    assert g.I == 0.0
    for _ in range(100):
        g.theta_d(4.8, 5.0)                  # 0.2 m off for 1 s
    assert g.I == pytest.approx(0.2, rel=1e-9)
    g.reset()
    assert g.I == 0.0 and g.z_prev is None


def test_bias_low_pass_keeps_a_constant_bias():
    f = BiasLowPass(0.01, 5.0, slice(2, 4))
    d = np.array([7.0, -1.0, 3.0, 0.5])
    for _ in range(10):
        out = f(d)
    assert np.array_equal(out, d)            # constant in, constant out: offset-free kept
    out = f(np.array([7.0, -1.0, 4.0, 0.5]))
    assert out[0] == 7.0 and out[2] == pytest.approx(3.0 + 0.01 / 5.01)


def test_guided_has_the_guidance_and_default_and_paper_have_none():
    g, d, p = TUNINGS["guided"], TUNINGS["default"], TUNINGS["paper"]
    assert g.guidance_on and (g.guidance_kz, g.guidance_kzd, g.guidance_tau) == (0.0, 0.6, 0.5)
    assert not d.guidance_on and d == dataclasses.replace(g, guidance_kzd=0.0)
    assert not p.guidance_on and p.bias_tau == 0.0 and p == MpcConfig()


def test_nmpc_refuses_the_guidance():
    from auv_dive_msgs_py.vehicle.model import get_model

    with pytest.raises(BadInput, match="guided"):
        make_controller("nmpc", get_model("remus"), "guided")


@pytest.mark.parametrize("bad", [dict(guidance_kz=-0.1), dict(guidance_kzd=float("nan")),
                                 dict(guidance_tau=-1.0), dict(bias_tau=-1.0), dict(guidance_theta_max_rad=0.0)])
def test_bad_guidance_options(bad):
    with pytest.raises(BadInput):
        MpcConfig(**bad)


def test_depth_hold_engages_at_capture():
    """guidance_depth_band: no depth term during the dive, -kz sat(e) once within the band,
    off again for a new target until the next capture (guidance.py)."""
    kz, band = 0.8, 0.3
    g = DepthGuidance(0.01, kz, 0.0, 0.5, math.radians(30.0), depth_band=band)
    assert g.theta_d(0.0, 5.0) == 0.0                    # 5 m above: the dive is the MPC's
    assert g.theta_d(4.0, 5.0) == 0.0                    # 1 m above, not captured yet
    assert g.theta_d(4.8, 5.0) == pytest.approx(-kz * 0.2)   # captured
    assert g.theta_d(4.0, 5.0) == pytest.approx(-kz * band)  # held, saturated at kz band
    assert g.theta_d(6.0, 5.0) == pytest.approx(kz * band)   # below: nose up
    assert g.theta_d(4.0, 8.0) == 0.0                    # a new target 3 m away: off ...
    assert g.theta_d(7.9, 8.0) == pytest.approx(-kz * 0.1)   # ... until captured there
    g.reset()
    assert g.captured_ref is None and g.theta_d(4.0, 5.0) == 0.0
    # a ramped reference followed within the band stays captured (the capture moves with it)
    g = DepthGuidance(0.01, kz, 0.0, 0.5, math.radians(30.0), depth_band=band)
    th = [g.theta_d(0.1 + 0.002 * k, 0.2 + 0.002 * k) for k in range(500)]
    assert th[-1] == pytest.approx(-kz * 0.1)
    with pytest.raises(BadInput):
        MpcConfig(guidance_depth_band=-0.1)


def test_guidance_shifts_the_pitch_reference_only_while_moving():
    """At rest (z^ constant) the guided MPC gives the unguided command bit for bit."""
    from auv_dive_msgs_py.vehicle.model import get_model

    m = get_model("remus")
    a = make_controller("mpc-nmol", m, "guided")
    b = make_controller("mpc-nmol", m, "guided", guidance_kzd=0.0)
    x = np.array([0.0, 0.0, 4.0, 0.0])
    ref = np.array([5.0, 0.0])
    for _ in range(5):
        assert a.step(x, ref).delta == b.step(x, ref).delta
    x2 = np.array([0.0, 0.0, 4.01, 0.0])      # z^ moving down: pitch reference up, less nose-down command
    assert a.step(x2, ref).delta < b.step(x2, ref).delta


def _run(**kw):
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_sim import simulate

    log = simulate(Scenario(tuning="guided", **kw))
    t, z, th = log.t, log.x[:, 2], log.x[:, 3]
    return log, t, z - 5.0, th


@pytest.mark.slow
def test_calm_nominal_dive_floor():
    log, t, e, th = _run(case=1)
    out = np.flatnonzero(np.abs(e) > 0.05)
    settle = t[out[-1] + 1]
    assert settle <= 34.0                                   # measured 33.4 s (target 25 s)
    assert np.degrees(np.max(np.abs(log.delta))) <= 6.6     # measured 6.46 deg (target 3 deg)
    assert np.max(e) <= 0.05                                # overshoot measured 0.023 m


@pytest.mark.slow
@pytest.mark.parametrize("coeff", ["M_uw=6", "M_uw=36"])
def test_munk_moment_errors_held(coeff):
    _, t, e, _ = _run(case=1, plant_coeffs=coeff)
    late = t >= 40.0
    assert np.max(np.abs(e[late])) <= 0.3        # measured 0.247 (x0.25) / 0.222 m (x1.5)
    assert abs(e[-1]) <= 0.16                    # measured 0.136 / 0.141 m (target 0.05 m)


@pytest.mark.slow
def test_waves_held_out_seeds_floor():
    """Case 2 on held-out seas: depth RMS after 30 s below the pre-issue-24 default's level
    on the same seas, pitch below 45 deg, no |z - 5| > 1 m after 40 s."""
    rms, pitch, late_max = [], [], []
    for seed in (1000, 1001, 1002):
        _, t, e, th = _run(case=2, seed=seed)
        rms.append(float(np.sqrt(np.mean(e[t >= 30.0] ** 2))))
        pitch.append(float(np.degrees(np.max(np.abs(th)))))
        late_max.append(float(np.max(np.abs(e[t >= 40.0]))))
    assert np.mean(rms) <= RMS_FLOOR_1000_1002
    assert max(pitch) < 45.0
    assert max(late_max) < 1.0


#: mean depth RMS after 30 s of --tuning guided on Case 2 seeds 1000-1002, measured (see the doc), + 5 %
RMS_FLOOR_1000_1002 = 0.255      # measured 0.243 m (pre-issue-24 default ~0.31 m over 100 seas)


@pytest.mark.slow
def test_kf_wave_forecast_surface_gate_keeps_seed_23():
    """kf-wave + forecast on Case 2 seed 23: before the surface gate (kf_wave.SURFACE_GATE_M)
    its load estimate swung to +-500 N at the surface and left a +10 N bias that held the
    vehicle 2 m too deep (depth RMS after 30 s 2.04 m, 2.85 m off after 40 s)."""
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_sim.metrics import compute_metrics
    from auv_dive_sim.runner import simulate

    m = compute_metrics(simulate(Scenario(case=2, seed=23, duration=60, observer="kf-wave",
                                          disturbance="forecast")))
    assert m["depth"]["rms_after_30s_m"] < 0.35          # measured 0.187 m (0.27 m when this test was written)
    assert m["depth"]["max_abs_after_40s_m"] < 1.0


def _case3_rms(monkeypatch, seeds, sea=None, **overrides):
    """Mean depth RMS after 30 s of the default loop, Case 3 (in the cases' sea, or with the
    Scenario fields ``sea``, e.g. head seas), with MPC options ``overrides`` (through the
    runner's builder, so the load hook is wired as usual)."""
    import auv_dive_mpc
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_sim import simulate
    from auv_dive_sim.metrics import compute_metrics

    build = auv_dive_mpc.build_controller
    out = []
    with monkeypatch.context() as m:
        m.setattr(auv_dive_mpc, "build_controller", lambda sc, *a, **kw: build(sc, *a, **{**kw, **overrides}))
        for seed in seeds:
            log = simulate(Scenario(case=3, seed=seed, **(sea or {})))
            out.append(compute_metrics(log)["depth"]["rms_after_30s_m"])
    return float(np.mean(out))


@pytest.mark.slow
def test_head_seas_one_second_moves(monkeypatch):
    """The default in waves plans two 1 s moves (tuning.WAVES_FORECAST, move_block 10): in head
    seas the 1.5 s moves lagged the waves (docs/controller_design.md, third 2026-12-25 session)."""
    from auv_dive_mpc.tuning import WAVES_FORECAST

    assert WAVES_FORECAST.move_block == 10 and WAVES_FORECAST.Nu == 2
    head = {"beta_deg": 180.0}
    now = _case3_rms(monkeypatch, (0, 1, 2), head)
    before = _case3_rms(monkeypatch, (0, 1, 2), head, move_block=15)
    assert now <= 0.086                  # measured 0.082 m (+5 %; 0.0875 before the depth hold)
    assert now <= 0.9 * before           # measured 0.082 against 0.101 m with 1.5 s moves


@pytest.mark.slow
def test_depth_hold_at_capture_in_waves(monkeypatch):
    """The default in waves holds depth once captured (tuning.WAVES_FORECAST: guidance_kz 0.8
    rad/m within 0.3 m; docs/controller_design.md, fourth 2026-12-25 session)."""
    from auv_dive_mpc.tuning import WAVES_FORECAST

    assert (WAVES_FORECAST.guidance_kz, WAVES_FORECAST.guidance_depth_band) == (0.8, 0.3)
    seeds = (20, 21, 22, 23)
    now = _case3_rms(monkeypatch, seeds)
    without = _case3_rms(monkeypatch, seeds, guidance_kz=0.0)
    assert now <= 0.176                  # measured 0.167 m (+5 %)
    assert now <= 0.92 * without         # measured 0.167 against 0.196 m without the hold


def test_the_forecast_damping_option():
    """``MpcConfig.forecast_zeta_scale`` s: each oscillator block of the forecast's 0.1 s
    transition has |eigenvalue| = exp(-s zeta w0 Tp), the observer's own model is untouched; the
    default in waves keeps s = 1 (0.5 was measured and not kept: docs/controller_design.md, sixth
    2026-12-25 session); s <= 0 is refused."""
    from auv_dive_msgs_py.scenario.scenario import Scenario
    from auv_dive_mpc import build_controller
    from auv_dive_mpc.tuning import WAVES_FORECAST

    assert WAVES_FORECAST.forecast_zeta_scale == 1.0
    for s in (1.0, 0.5):
        ctrl, _ = build_controller(Scenario(case=2), forecast_zeta_scale=s)
        hook = ctrl.disturbance
        assert hook.use_forecast
        Tp = hook.pmodel.Ts
        for i, osc in enumerate(hook.load.oscillators):
            blk = hook.Ap[2 * i:2 * i + 2, 2 * i:2 * i + 2]
            assert max(abs(np.linalg.eigvals(blk))) == pytest.approx(
                math.exp(-s * osc.zeta * osc.omega0 * Tp), rel=1e-9)
            own = hook.load.Ad[2 * i:2 * i + 2, 2 * i:2 * i + 2]      # the observer's, at Ts
            assert max(abs(np.linalg.eigvals(own))) == pytest.approx(
                math.exp(-osc.zeta * osc.omega0 * hook.load.Ts), rel=1e-9)
    for bad in (0.0, -0.5, float("nan")):
        with pytest.raises(BadInput):
            MpcConfig(forecast_zeta_scale=bad)
