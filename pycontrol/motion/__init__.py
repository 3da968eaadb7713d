"""Objective trajectories: geometric paths (circles, the training curve, polylines with the
paper's corner arcs), the phase plane along a path, and time laws (fixed period, the
paper's strategy, minimum time) that respect torque and speed limits."""
