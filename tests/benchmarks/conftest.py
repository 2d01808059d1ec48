"""What several throughput benchmarks give together, derived from pytest-benchmark's own
records once the session's benchmarks are done (no benchmark reads another's result)."""


def derived(benchmarks: list[dict]) -> dict:
    """From the benchmarks' JSON records (name, extra_info): P's ceiling 1 / (1/E + 1/L)
    (env and learner share the cores) and P's share of it, each bonus's slowdown against P,
    and env_overlap's speedup of P and DU, for those of them that ran."""
    rate = {b["name"]: b.get("extra_info", {}).get("steps_per_s") for b in benchmarks}
    e, l, p = (rate.get(f"test_{n}") for n in ("E_env_alone", "L_learner_alone",
                                               "P_end_to_end_paac"))
    out: dict = {}
    if e and l:
        out["ceiling_steps_per_s"] = 1 / (1 / e + 1 / l)
        if p:
            out["paac_share_of_ceiling"] = p / out["ceiling_steps_per_s"]
    if p:
        out["slowdown_vs_paac"] = {name[len("test_mbpaac_per_bonus["):-1]: p / r
                                   for name, r in rate.items()
                                   if name.startswith("test_mbpaac_per_bonus[") and r}
    # env_overlap on against off, each from its pair that ran (> 1: the overlap is faster)
    pairs = {"paac": ("test_P_end_to_end_paac_env_overlap", "test_P_end_to_end_paac"),
             "du": ("test_mbpaac_du_env_overlap", "test_mbpaac_per_bonus[du]")}
    speedup = {k: rate[on] / rate[off] for k, (on, off) in pairs.items()
               if rate.get(on) and rate.get(off)}
    if speedup:
        out["env_overlap_speedup"] = speedup
    return out


def pytest_benchmark_update_json(config, benchmarks, output_json):
    output_json["derived"] = derived(output_json["benchmarks"])
    print("\nderived from this session's benchmarks:", output_json["derived"])
