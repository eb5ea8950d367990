"""Grasping: antipodal pre-planning and its cache, the static and dynamic planners, the pre-close
verification of a grasp and the motion check of the arm against the clutter."""
