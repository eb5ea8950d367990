"""Perception: segmentation, per-object clouds, frame-difference tracking, speed estimation."""
