"""The agent (layer 1): the Atari envs, the policy/value networks, the optimiser and the PAAC
learner (thesis 2.4.3, 5.2, Appendix B). Imports only config and registry."""
