"""Intrinsic-reward models: the interface the training loop sees, and the field's baselines."""
