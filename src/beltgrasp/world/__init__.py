"""The simulated workcell in MuJoCo: arm, gripper, belt, wrist camera, objects, box, world clock."""
