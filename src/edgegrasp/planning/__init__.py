"""Grasp planning: workspace gate, grasp candidates with IK, joint trajectories, collision checks."""
