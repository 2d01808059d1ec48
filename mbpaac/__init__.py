"""mbpaac: a reproduction harness for MB-PAAC (model-based intrinsic motivation on PAAC)."""
__version__ = "0.1.0"
