"""The node graph as processes: the launcher (`auv-dive launch`), the replay player
(`auv-dive replay`) and the `ros2` stand-in that resolves ``ros2 run PKG EXE``.
"""
