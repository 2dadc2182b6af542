"""Perception: per-pixel goal-category labels from observations."""
