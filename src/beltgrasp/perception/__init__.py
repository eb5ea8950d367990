"""Perception: segmentation, per-object clouds, frame-difference tracking, speed estimation, per-object
pose tracking on the belt."""
