"""The deep dynamics model (thesis 4.1): autoencoder + transition prediction model, and the
curiosity bonuses drawn from it (thesis 4.2)."""
