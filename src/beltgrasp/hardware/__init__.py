"""The World interfaces on real devices (UR via RTDE, RealSense, Robotiq, a belt driver).

So far only the gripper exists: :mod:`beltgrasp.hardware.robotiq` (the Robotiq 2F-140 over the URCap socket).
"""
