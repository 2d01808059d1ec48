"""What a run costs before it runs: agent steps/s per bonus, measured where possible (a device
check of this machine, this CPU's COMPLETED timing or study runs) else built-in figures, and
the seconds a run's config will take at those rates. JSON and Parquet reads only (no torch)."""
from __future__ import annotations

import json
from pathlib import Path

# Fallback agent steps/s per bonus when no measured rate is found: a 2-core AVX512-BF16 CPU's
# timing study (PAAC 1,020, AL 161, DL 215, DU 184, BDU 160) and, for the baselines (one pass
# per rollout), the AVX2 EPYC's (PAAC 823 there).
FALLBACK_SPS = {"none": 1020, "al": 161, "dl": 215, "du": 184, "bdu": 160,
                "icm": 434, "rnd": 465, "disagreement": 474}
BDU_HEADS, BDU_VS_DU = 10, 0.87  # BDU with 10 heads ran at 0.87x DU (timing study, 2 cores)
RUN_START_S = 10                 # start-up and final evaluation of an Atari run [s]
# an Appendix C regression run: seconds per step, the extra share per bootstrap head, start-up
REGRESSION_S_PER_STEP, REGRESSION_PER_HEAD, REGRESSION_START_S = 2e-3, 0.2, 2


def _steady_rate(d: Path, device: str) -> tuple[str, float, str] | None:
    """(bonus, agent steps/s, CPU) of a COMPLETED run: its steady rate (mbpaac/rates.py);
    None for a run that can't tell."""
    from mbpaac import metricstore
    from mbpaac.rates import steady_sps
    from mbpaac.study.status import run_status

    if run_status(d)[0] != "COMPLETED":
        return None
    try:
        cfg = json.loads((d / "config.json").read_text())
        run = json.loads((d / "run.json").read_text())
        steps, sps = metricstore.series(d, "perf/sps")
        if str(cfg.get("device", "auto")) not in ("auto", device):
            return None
        rate = steady_sps(steps, sps, cfg)
    except (OSError, ValueError, KeyError):  # (MetricsDamaged is a ValueError)
        return None
    if rate is None:
        return None
    return cfg["bonus"], rate, str((run.get("host") or {}).get("cpu") or "an unrecorded CPU")


def _host_cpu(d: Path) -> str | None:
    try:
        return (json.loads((d / "run.json").read_text()).get("host") or {}).get("cpu")
    except (OSError, ValueError, AttributeError):
        return None


def measured_rates(results: Path, device: str = "cpu") -> tuple[dict[str, float], str]:
    """bonus -> agent steps/s and where they came from: the device-check JSON for `device`
    (for the CPU, only one taken on this CPU), else the COMPLETED timing runs (per bonus a
    run on this machine's CPU before a newer one on another CPU: a bf16 CPU trains the DDM
    ~4x faster), where those are from another CPU the cpu/paper runs of any study on this
    one, else the fallback constants. Reads JSON only (no torch)."""
    import json

    from mbpaac.machine import cpu_model

    here = cpu_model()
    check = Path(results) / "device_check" / f"{device}.json"
    if check.exists():
        try:
            data = json.loads(check.read_text())
            if device != "cpu" or data.get("device_name") == here:  # a CPU check: this CPU's
                return {r["bonus"]: r["steps_per_s"] for r in data["rows"]}, f"{check}"
        except (OSError, ValueError, KeyError, TypeError):
            pass
    # bonus -> (rank, sps, cpu); rank: (this CPU, a timing run, newest)
    best: dict[str, tuple[tuple, float, str]] = {}

    def consider(d: Path, timing: bool) -> None:
        got = _steady_rate(d, device)
        if got is not None:
            bonus, rate, cpu = got
            rank = (cpu == here, timing, (d / "run.json").stat().st_mtime)
            if bonus not in best or rank > best[bonus][0]:
                best[bonus] = (rank, rate, cpu)

    for scale in ("cpu", "paper", "smoke"):
        for d in sorted((Path(results) / "timing" / scale).glob("*")):
            consider(d, timing=True)
        if not best:
            continue
        if any(cpu != here for _, _, cpu in best.values()):  # this CPU's study runs
            for d in sorted(p for sc in ("cpu", "paper") for p in Path(results).glob(f"*/{sc}/*")):
                if d.parent.parent.name != "timing" and _host_cpu(d) == here:
                    consider(d, timing=False)
        rates = {**FALLBACK_SPS, **{k: v for k, (_, v, _) in best.items()}}
        missing = sorted(set(FALLBACK_SPS) - set(best))
        groups: dict[tuple[bool, str], list[str]] = {}  # (timing run, cpu) -> bonuses
        for k, (rank, _, c) in sorted(best.items()):
            groups.setdefault((rank[1], c), []).append(k)
        parts = []  # timing runs first, then this CPU's study runs
        for (timing, c), ks in sorted(groups.items(), key=lambda g: (not g[0][0], g[0][1])):
            if not timing:
                parts.append(f"{', '.join(ks)} from this CPU's study runs")
            elif c == here:
                parts.append(f"{', '.join(ks)} measured on {c}")
            else:
                parts.append(f"{', '.join(ks)} measured on {c} "
                             f"(not this machine's {here}: its rates may differ)")
        return rates, f"{Path(results) / 'timing' / scale}: {'; '.join(parts)}" + (
            f"; built-in figures for {', '.join(missing)}" if missing else "")
    return dict(FALLBACK_SPS), "built-in timing figures of a 2-core CPU (no timing results found)"


def estimate_seconds(experiment: str, cfg: dict, rates: dict[str, float] | None = None) -> float:
    if experiment == "regression":
        return (REGRESSION_S_PER_STEP * cfg["steps"] * (1 + REGRESSION_PER_HEAD * cfg["heads"])
                + REGRESSION_START_S)
    rates = rates or FALLBACK_SPS
    sps = rates.get(cfg["bonus"], rates.get("du", 184))
    if cfg["bonus"] == "bdu" and "bdu" not in rates:  # from DU's rate, scaled by its heads
        sps *= BDU_HEADS / max(cfg["heads"], 1) * BDU_VS_DU
    return RUN_START_S + cfg["total_steps"] / sps


def fmt_duration(seconds: float) -> str:
    h, rem = divmod(int(seconds), 3600)
    return f"{h}h{rem // 60:02d}m" if h else f"{rem // 60}m{rem % 60:02d}s"
