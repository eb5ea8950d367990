"""Similarity matching: pre-screeners (LLM, offline, none), RANSAC+ICP registration, grasp transfer."""
