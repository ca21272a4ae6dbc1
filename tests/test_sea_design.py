"""The default loop follows the design sea state (issue 24; docs/controller_design.md, Status):
calm water gets the NROO with a fast offset-free bias and no depth guidance; waves the kf-wave
observer with its load forecast and ``tuning.WAVES_FORECAST`` (``Scenario.resolve_loop``), or
with ``--observer nroo`` a slow bias and the guided tuning (whose held-out floor is
tests/test_trust.py's).  Quick tests pin the wiring; the slow ones assert the calm floors
measured (the issue's rows: within 0.3 m after 40 s and 0.05 m at 60 s; the nominal dive) and
the default's held-out wave floor.
"""
import pytest

from auv_dive_msgs_py.scenario.scenario import Scenario
from auv_dive_msgs_py.vehicle.loadmodel import (BIAS_RW_CALM, BIAS_RW_WAVES, BIAS_RW_WAVES_KF, bias_rw_for,
                                                load_model_for)
from auv_dive_mpc import TUNINGS
from auv_dive_mpc.factory import build_controller
from auv_dive_mpc.tuning import WAVES_FORECAST, for_sea


@pytest.mark.parametrize("kw, calm", [(dict(case=1), True), (dict(case=2), False), (dict(case=3), False),
                                      (dict(case=2, Hs=0.0), True)])
def test_design_sea_of_a_scenario(kw, calm):
    sc = Scenario(**kw)
    assert sc.design_sea_calm is calm
    # the default loop: NROO in a calm design sea, kf-wave with its forecast in waves
    assert (sc.observer, sc.disturbance) == (("nroo", "none") if calm else ("kf-wave", "forecast"))
    assert bias_rw_for(sc) == (BIAS_RW_CALM if calm else BIAS_RW_WAVES_KF)
    assert load_model_for(sc).bias_rw == (BIAS_RW_CALM if calm else BIAS_RW_WAVES_KF)
    nroo = Scenario(observer="nroo", **kw)
    assert bias_rw_for(nroo) == (BIAS_RW_CALM if calm else BIAS_RW_WAVES)


@pytest.mark.parametrize("kw, loop", [
    (dict(controller="pid"), ("nroo", "none")), (dict(controller="lqr-i"), ("nroo", "none")),
    (dict(controller="nmpc"), ("nroo", "none")), (dict(tuning="paper"), ("nroo", "none")),
    (dict(tuning="guided"), ("nroo", "none")), (dict(disturbance="none"), ("nroo", "none")),
    (dict(disturbance="forecast"), ("kf-wave", "forecast")), (dict(observer="kf-wave"), ("kf-wave", "none")),
    (dict(observer="nroo-wave"), ("nroo-wave", "none")), (dict(observer="foo"), ("foo", "none")),
    (dict(observer="nroo", disturbance="none"), ("nroo", "none")),
])
def test_auto_observer_and_disturbance_in_waves(kw, loop):
    """--observer / --disturbance auto pick kf-wave + forecast only for the default loop in waves."""
    sc = Scenario(case=2, **kw)
    assert (sc.observer, sc.disturbance) == loop
    again = Scenario.from_dict(sc.to_dict())          # the record replays the same loop
    assert (again.observer, again.disturbance) == loop


def test_calm_bias_is_faster_than_the_wave_bias():
    assert all(c > w for c, w in zip(BIAS_RW_CALM, BIAS_RW_WAVES))


def test_default_is_guided_in_waves_only():
    assert for_sea("default", calm=True) == "default"
    assert for_sea("default", calm=False) == "guided"
    assert for_sea("default", calm=False, forecast=True) is WAVES_FORECAST
    assert for_sea("default", calm=True, forecast=True) == "default"
    assert for_sea("guided", calm=False, forecast=True) == "guided"
    for name in ("paper", "guided"):
        assert for_sea(name, calm=False) == name and for_sea(name, calm=True) == name
    cfg = TUNINGS["default"]
    assert for_sea(cfg, calm=False) is cfg        # an MpcConfig is taken as given


@pytest.mark.parametrize("case, observer, kzd", [(1, "auto", 0.0), (2, "auto", WAVES_FORECAST.guidance_kzd),
                                                 (3, "auto", WAVES_FORECAST.guidance_kzd),
                                                 (2, "nroo", TUNINGS["guided"].guidance_kzd)])
def test_the_built_default_controller_follows_the_sea(case, observer, kzd):
    ctrl, _ = build_controller(Scenario(case=case, observer=observer))
    assert ctrl.config.guidance_kzd == kzd
    assert kzd == 0.0 or ctrl.guidance is not None
    forecast = case != 1 and observer == "auto"
    assert ctrl.config.disturbance_forecast is forecast
    # the wave-forecast loop has no pitch rows in its QP; the others keep the printed +-90 deg
    assert (ctrl.output_bounds == []) is forecast
    # only the wave-forecast loop holds depth at capture (guidance.py, depth_band)
    assert (ctrl.guidance is not None
            and ctrl.guidance.depth_band == WAVES_FORECAST.guidance_depth_band > 0
            and ctrl.guidance.k_z == WAVES_FORECAST.guidance_kz) is forecast


def test_no_pitch_rows_config():
    """theta bounds None: no pitch rows, an unbounded reference; one None alone is refused."""
    from auv_dive_msgs_py.scenario.errors import BadInput

    assert WAVES_FORECAST.theta_min_rad is None and WAVES_FORECAST.theta_max_rad is None
    with pytest.raises(BadInput, match="both numbers or both None"):
        TUNINGS["default"].with_overrides(theta_min_rad=None)


def test_paper_tuning_and_nmpc_keep_their_configuration_in_waves():
    ctrl, _ = build_controller(Scenario(case=2, tuning="paper"))
    assert ctrl.config == TUNINGS["paper"]
    assert load_model_for(Scenario(case=2, tuning="paper")) is None      # no bias, no load model
    nmpc, _ = build_controller(Scenario(case=2, controller="nmpc"))
    assert not nmpc.config.guidance_on


def _calm_metrics(**kw) -> dict:
    """metrics.json of a 60 s calm run of the default loop (the scorecard's own numbers)."""
    from auv_dive_sim import simulate
    from auv_dive_sim.metrics import compute_metrics

    return compute_metrics(simulate(Scenario(case=1, **kw)))


#: Calm model-error rows of issue 24 with the default loop: (max |z - 5| after 40 s, |z(60) - 5|)
#: measured, m.  Targets 0.3 / 0.05 m; with the earlier bias (0.5 N, 0.03 N m per sqrt s) five
#: of these six rows missed them (docs/scorecard/scorecard.md of 2026-12-24).
CALM_ROWS = {
    "M_uw=6": (dict(plant_coeffs="M_uw=6"), 0.283, 0.043),
    "M_uw=36": (dict(plant_coeffs="M_uw=36"), 0.013, 0.003),
    "+9N fin x0.5": (dict(buoyancy_n=9.0, fin_scale=0.5), 0.070, 0.035),
    "-9N fin x0.5": (dict(buoyancy_n=-9.0, fin_scale=0.5), 0.063, 0.018),
    "+9N fin x2": (dict(buoyancy_n=9.0, fin_scale=2.0), 0.021, 0.006),
    "-9N fin x2": (dict(buoyancy_n=-9.0, fin_scale=2.0), 0.019, 0.007),
}


@pytest.mark.slow
@pytest.mark.parametrize("row", list(CALM_ROWS))
def test_calm_model_error_rows_held_by_the_default(row):
    kw, after40, at60 = CALM_ROWS[row]
    d = _calm_metrics(**kw)["depth"]
    late, final = d["max_abs_after_40s_m"], abs(d["final_error_m"])
    assert late <= 0.3, f"{row}: {late:.3f} m after 40 s (measured {after40})"
    assert final <= 0.05, f"{row}: {final:.3f} m at 60 s (measured {at60})"


@pytest.mark.slow
def test_calm_nominal_dive_of_the_default():
    m = _calm_metrics()
    assert m["depth"]["settling_time_s"] <= 25.0         # measured 24.6 s (target 25 s)
    assert m["elevator"]["max_abs_deg"] <= 6.6           # measured 6.5 deg (target 3 deg: not met)


@pytest.mark.parametrize("kw, rw", [(dict(case=2), "waves_kf"), (dict(case=3), "waves_kf"), (dict(case=1), "calm"),
                                    (dict(case=2, Hs=0.0), "calm")])
def test_kf_wave_bias_is_faster_in_waves(kw, rw):
    """kf-wave's oscillators carry the wave band: in waves its bias is BIAS_RW_WAVES_KF, faster
    than the NROO's BIAS_RW_WAVES; in calm water both have BIAS_RW_CALM."""
    from auv_dive_msgs_py.vehicle.loadmodel import BIAS_RW_WAVES_KF
    sc = Scenario(observer="kf-wave", **kw)
    want = BIAS_RW_WAVES_KF if rw == "waves_kf" else BIAS_RW_CALM
    assert bias_rw_for(sc) == want and load_model_for(sc).bias_rw == want
    assert all(k > w for k, w in zip(BIAS_RW_WAVES_KF, BIAS_RW_WAVES))


#: Case 2 seeds 1000-1002 (held out), depth RMS after 30 s of the default loop (kf-wave +
#: forecast, WAVES_FORECAST), measured 0.1116 / 0.1931 / 0.2167 m (mean 0.174; 0.182 before the
#: depth hold at capture); the NROO loop 0.2070 / 0.2502 / 0.2613 m; the pid 0.1539 / 0.2167 /
#: 0.2258 m (docs/scorecard/heldout/).
DEFAULT_WAVE_FLOOR_1000_1002 = 0.183          # the measured mean + 5 %


@pytest.mark.slow
def test_the_default_in_waves_beats_the_nroo_loop_on_held_out_seas():
    from auv_dive_sim import simulate
    from auv_dive_sim.metrics import compute_metrics

    rms = {}
    for obs in ("auto", "nroo"):
        for seed in (1000, 1001, 1002):
            m = compute_metrics(simulate(Scenario(case=2, seed=seed, observer=obs)))
            rms[obs, seed] = m["depth"]["rms_after_30s_m"]
            if obs == "auto":
                assert m["pitch"]["max_abs_deg"] < 45.0 and m["depth"]["max_abs_after_40s_m"] < 1.0
    assert sum(rms["auto", s] for s in (1000, 1001, 1002)) / 3 <= DEFAULT_WAVE_FLOOR_1000_1002
    assert all(rms["auto", s] < rms["nroo", s] for s in (1000, 1001, 1002))
