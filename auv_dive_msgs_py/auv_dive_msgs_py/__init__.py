"""auv_dive_msgs_py: the contract shared by every package of the AUV diving SIL.

The vehicle design model (``model``), topic names, QoS and frames
(``contract``), message <-> numpy conversion (``convert``) and the rosbag2 MCAP
format (``bag``).  ``model`` and ``errors`` are pure numpy.
"""
from .errors import BadInput  # noqa: F401
