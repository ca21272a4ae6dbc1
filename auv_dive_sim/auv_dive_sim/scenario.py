"""Re-export: the Scenario lives in the contract package (auv_dive_msgs_py.scenario)."""
from auv_dive_msgs_py.scenario import *  # noqa: F401,F403
from auv_dive_msgs_py.scenario import CASES, CONTROLLERS, GAINS, OBSERVERS, TUNINGS, Scenario  # noqa: F401
