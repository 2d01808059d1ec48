"""The bonus (layer 2): the interface the training loop calls (`base.Bonus`), the beta
schedule and clip, the deep dynamics model (`ddm/`) and the field's baselines."""
