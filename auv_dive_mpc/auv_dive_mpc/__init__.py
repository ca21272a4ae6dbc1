"""auv_dive_mpc: MPC-NMOL (online linearisation + Hildreth QP, paper section 4)
and the NMPC baseline.  Numerical modules are pure numpy/scipy; the ROS node
lives in ``node`` (rclpy imported there only).

    ctrl = make_controller("mpc-nmol" | "nmpc", model, tuning="default" | "paper" | MpcConfig, **overrides)
    ctrl.reset(); res = ctrl.step(xhat, np.array([z_ref, theta_ref]))
"""
from .mpc import KINDS, ControllerBase, MpcNmol, QPInstance, StepResult, make_controller  # noqa: F401
from .tuning import TUNINGS, MpcConfig, resolve_tuning  # noqa: F401
