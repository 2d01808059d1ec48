"""Appendix C: MC-dropout and bootstrap uncertainty on a 1-D regression toy."""
