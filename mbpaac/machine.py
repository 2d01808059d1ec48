"""What machine this is, in the words sacred records it (`run.json` host.cpu): the CPU model.

Provenance (info.json) and the study layer's time estimates read it; it imports nothing heavy.
"""
from __future__ import annotations

import platform
from pathlib import Path


def cpu_model() -> str:
    """The CPU's model name ("AMD EPYC ..."), as /proc/cpuinfo gives it (and sacred records it);
    platform.processor() is empty on Linux."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()
