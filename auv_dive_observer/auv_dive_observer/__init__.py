"""NROO (eq. 10-39) and full-order observer for AUV diving, with LMI (20) gain synthesis."""
from .gain import gain_report, make_observer, observer_gain, paper_certificate, synthesize  # noqa: F401
from .lmi import lmi_max_eig  # noqa: F401
from .transform import check_existence, partition  # noqa: F401
