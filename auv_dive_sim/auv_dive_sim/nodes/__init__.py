"""The simulator's ROS 2 nodes (``ros2 run auv_dive_sim sim_node`` / ``recorder``).

Importing this package does not import rclpy; each node module does.
"""
