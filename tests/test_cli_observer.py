"""`auv-dive observer-gain` (SPEC s7) as a user runs it."""
import json

import numpy as np
import pytest

from conftest import assert_bad_input, run_cli

KEYS = ("G", "gamma1", "eps1", "P", "Y", "lmi_max_eig", "error_spectral_radius")


def test_paper_method_checks_the_printed_certificate():
    d = json.loads(run_cli("observer-gain", "--method", "paper", "--json", check=True).stdout)
    for k in KEYS:
        assert k in d
    np.testing.assert_allclose(d["G"], [[0.7880, 1.2135], [1.3007, 3.2259]], atol=1e-4)
    assert -0.053 < d["lmi_max_eig"] < -0.043          # SPEC E10: about -0.048
    assert d["gamma1"] == pytest.approx(2356.1) and d["eps1"] == pytest.approx(4387.1)
    assert 0 < d["error_spectral_radius"] < 1


def test_lmi_method_synthesises_a_feasible_stable_gain_of_paper_magnitude():
    d = json.loads(run_cli("observer-gain", "--method", "lmi", "--json", check=True).stdout)
    assert d["lmi_max_eig"] <= 1e-6
    assert d["error_spectral_radius"] < 1
    # E10: of the paper's magnitude (||G_paper|| = 3.76), not the ~160 of min-gamma.
    assert np.linalg.norm(d["G"], 2) < 20


@pytest.mark.parametrize("args,needle", [
    (["observer-gain", "--method", "kalman"], "kalman"),
    (["observer-gain", "--method", "lmi", "--preset", "x"], "'x'"),
])
def test_bad_input(args, needle):
    assert_bad_input(run_cli(*args), needle)
