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


# FLOP per cycle per core of the widest unit the flags name, and how it is counted.
FLOP_PER_CYCLE = {
    ("fp32", "avx512f"): (16 * 2 * 2, "16 lanes x 2 (multiply + add) x 2 FMA ports"),
    ("fp32", "avx2"): (8 * 2 * 2, "8 lanes x 2 x 2 FMA ports"),
    ("bf16", "amx_bf16"): (8192 * 2 // 16, "a 16x32 by 32x16 tile product every 16 cycles"),
    ("bf16", "avx512_bf16"): (32 * 2 * 2, "32 bf16 lanes x 2 x 2 FMA ports"),
}


def _cpuinfo() -> list[dict[str, str]]:
    """/proc/cpuinfo as one dict per logical CPU ([] where there is none)."""
    try:
        blocks = Path("/proc/cpuinfo").read_text().strip().split("\n\n")
    except OSError:
        return []
    return [dict((k.strip(), v.strip()) for k, _, v in (ln.partition(":") for ln in b.splitlines()))
            for b in blocks]


def fma_peak(dtype: str) -> dict | None:
    """The chip's nominal peak for `dtype` ("fp32" or "bf16") on the cores this process may
    use: physical cores x clock x FLOP per cycle (FLOP_PER_CYCLE), with the derivation in
    words. None where /proc/cpuinfo or the unit is missing (bf16 without AVX512-BF16/AMX)."""
    import os

    cpus = [c for c in _cpuinfo() if int(c.get("processor", -1)) in os.sched_getaffinity(0)]
    if not cpus:
        return None
    flags = set(cpus[0].get("flags", "").split())
    unit = next((u for (d, u) in FLOP_PER_CYCLE if d == dtype and u in flags), None)
    if unit is None:
        return None
    cores = len({(c.get("physical id"), c.get("core id")) for c in cpus})
    try:  # the rated maximum where cpufreq shows it, else the clock /proc/cpuinfo reports
        ghz = int(Path("/sys/devices/system/cpu/cpu0/cpufreq/cpuinfo_max_freq").read_text()) / 1e6
        clock = "cpufreq max"
    except (OSError, ValueError):
        ghz, clock = float(cpus[0]["cpu MHz"]) / 1000, "/proc/cpuinfo MHz"
    per_cycle, counted = FLOP_PER_CYCLE[(dtype, unit)]
    gflops = cores * ghz * per_cycle
    return {"gflops": gflops, "unit": unit, "cores": cores, "ghz": ghz,
            "derivation": f"{cores} cores x {ghz:.2f} GHz ({clock}) x {per_cycle} {dtype} "
                          f"FLOP/cycle ({unit}: {counted}) = {gflops:,.0f} GFLOP/s"}
