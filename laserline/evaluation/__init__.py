"""Evaluation in numpy: the paper's metrics, standard crops and depth caps (no torch)."""
