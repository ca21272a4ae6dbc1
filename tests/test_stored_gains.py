"""The stored observer gains (auv_dive_observer.stored_gains): each one a certificate, the one
the models use, and what this machine's solver reaches too (to the solver's tolerance)."""
from __future__ import annotations

import numpy as np
import pytest

from auv_dive_observer import lmi, stored_gains
from auv_dive_observer.transform import partition

ARGS = stored_gains.default_arguments()


@pytest.mark.parametrize("args", ARGS, ids=[a[0] for a in ARGS])
def test_stored_gain_is_a_certificate_for_todays_model(args):
    label, kind, A, C, D, Lg, cond, r = args
    res = stored_gains.lookup(kind, A, C, D, Lg, cond, r)
    assert res is not None, f"{label}: no stored gain for today's model (regenerate: python -m auv_dive_observer.stored_gains)"
    if kind == "nroo":
        part = partition(A, np.zeros(A.shape[0]), C, D)
        # G = P^-1 Y (eq. 74), LMI (20) negative definite, error poles in the disk (E10)
        assert np.allclose(res.gain, np.linalg.solve(res.P, res.Y), rtol=1e-6, atol=1e-9)
        assert lmi.lmi_max_eig(res.P, res.Y, res.eps1, res.gamma1, part, Lg) < 0
        poles = np.linalg.eigvals(part.A11 - res.gain @ part.A21)
    else:
        assert lmi.foo_lmi_max_eig(res.P, res.Y, res.eps1, res.gamma1, A, C, D, Lg) < 0
        poles = np.linalg.eigvals(A - res.gain @ C)
    assert np.all(np.abs(poles - (1 - r)) <= r + 1e-6), poles
    assert np.max(np.abs(poles)) == pytest.approx(res.error_spectral_radius, rel=1e-9)


@pytest.mark.parametrize("args", ARGS, ids=[a[0] for a in ARGS])
def test_this_machine_reaches_the_stored_gamma(args):
    label, kind, A, C, D, Lg, cond, r = args
    fresh = stored_gains.solve(kind, A, C, D, Lg, cond, r)
    stored = stored_gains.lookup(kind, A, C, D, Lg, cond, r)
    # the optimum is unique in gamma1, not in the gain (why the gains are stored)
    assert fresh.gamma1 == pytest.approx(stored.gamma1, rel=1e-3), (fresh.gamma1, stored.gamma1)


def test_another_model_is_solved_not_looked_up():
    _, kind, A, C, D, Lg, cond, r = ARGS[0]
    assert stored_gains.lookup(kind, A * (1 + 1e-9), C, D, Lg, cond, r) is None
    assert stored_gains.lookup(kind, A, C, D, Lg, cond, r * 0.5) is None
