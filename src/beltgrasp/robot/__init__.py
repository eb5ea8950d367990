"""The robot: UR5e kinematics (FK, all IK branches), gripper geometry, joint trajectories."""
