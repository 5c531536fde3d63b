"""Sequences of frames: LiDAR trajectories and their errors against a ground truth."""
