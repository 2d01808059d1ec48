"""How a run goes fast on a CPU, beyond torch's defaults: one place, read at a run's start.

glibc's malloc serves a large request (above a threshold that starts at 128 KiB) with a fresh
mmap and returns it to the kernel on free, so every activation of the DDM's autoencoder (a
bf16 (32, 64, 40, 40) batch is 6.5 MB) arrives as new pages the kernel must fault in and zero:
a ReLU over such a tensor cost as much as the convolution before it. Serving requests up to
32 MiB (glibc's largest threshold) from the heap, and never trimming it, reuses those pages.
Measured on the 2-core Intel Xeon (AMX), one DDM minibatch (AE step, the TPM's re-encodes and
step; best of 5 rounds, two niced background runs on the machine, `python -m
mbpaac.bench.ddm_step [--plain-malloc] [--precision fp32]`): bf16 138 -> 124 ms, fp32 355 ->
300 ms. What it computes is unchanged: only where memory comes from.
"""
from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3   # mallopt parameters (malloc.h)
MMAP_THRESHOLD = 32 * 2**20                   # glibc's largest (DEFAULT_MMAP_THRESHOLD_MAX)


def tune_allocator() -> bool:
    """Keep large tensors on the heap (see the module docstring). True where glibc took it;
    False elsewhere (another libc, macOS), where nothing changes."""
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        return bool(libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)
                    and libc.mallopt(M_TRIM_THRESHOLD, 2**31 - 1))
    except (OSError, AttributeError):
        return False
