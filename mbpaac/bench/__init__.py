"""Measurement tools above the model code: the device check and the bf16 check."""
