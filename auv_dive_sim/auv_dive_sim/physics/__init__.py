"""The vehicle's world in plain numpy: the diving plant (eq. 1-5), surface waves (eq. 6-12) and the sensors.

No ROS here: the runner and the sim node both build these (``runner.build_plant``).
"""
