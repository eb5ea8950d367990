"""Grasping: antipodal pre-planning and its cache, the static planner, the dynamic planner."""
