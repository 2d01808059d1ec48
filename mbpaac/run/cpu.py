"""How a run goes fast on a CPU, beyond torch's defaults: one place, read at a run's start.

glibc's malloc serves a large request (above a threshold that starts at 128 KiB and can rise
to 32 MiB, no further) with a fresh mmap and returns it to the kernel on free, so every large
activation arrives as new pages the kernel must fault in and zero: a ReLU over the DDM's bf16
(32, 64, 40, 40) batch cost as much as the convolution before it, and the bonus pass's
(h, T*B, |z|) MC-dropout outputs (49 MB for BDU's 10 heads x 30 passes x 160 transitions)
are above any threshold. Serving every request from the heap (`M_MMAP_MAX` = 0) and never
trimming it reuses those pages. The price: memory a run freed is kept for its next request,
not handed back, so a run's resident size is its peak. Measured on the 2-core Intel Xeon
(AMX), `python -m mbpaac.bench.ddm_step [--plain-malloc]`: see docs/performance.md.
What it computes is unchanged: only where memory comes from.
"""
from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4   # mallopt parameters (malloc.h)


def tune_allocator() -> bool:
    """Every tensor from the heap, and the heap kept (see the module docstring). True where
    glibc took it; False elsewhere (another libc, macOS), where nothing changes."""
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        return bool(libc.mallopt(M_MMAP_MAX, 0) and libc.mallopt(M_TRIM_THRESHOLD, 2**31 - 1))
    except (OSError, AttributeError):
        return False
