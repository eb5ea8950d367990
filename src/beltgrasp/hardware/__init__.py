"""The World interfaces on real devices (UR via RTDE, RealSense, Robotiq, a belt driver)."""
