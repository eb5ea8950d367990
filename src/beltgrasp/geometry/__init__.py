"""Pure NumPy geometry: SE(3), AABBs and areas, the pinhole camera, point-cloud helpers, planar poses.

Nothing here imports the simulator, the robot or the pipeline.
"""
