"""Perception: the paper's contour pipeline and each object's position and attitude in the base frame."""
