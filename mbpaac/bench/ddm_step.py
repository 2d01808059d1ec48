"""Time the DDM's training minibatch on this machine:

    python -m mbpaac.bench.ddm_step [--precision auto|fp32|bf16] [--plain-malloc] [--profile]

Prints ms per minibatch (AE step, the TPM's re-encodes and step; best of --rounds rounds of
10) beside the best same-dtype matmul of this process. --profile adds torch.profiler's top
operators by self time for one round; `ONEDNN_VERBOSE=1` in the environment names the kernel
each convolution runs."""
from __future__ import annotations

import argparse
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--precision", default="auto")
    p.add_argument("--plain-malloc", action="store_true", help="leave glibc's defaults")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--profile", action="store_true", help="torch.profiler's top operators")
    args = p.parse_args(argv)
    from mbpaac.run.cpu import tune_allocator

    tuned = False if args.plain_malloc else tune_allocator()
    import numpy as np
    import torch

    from mbpaac import config as C
    from mbpaac.bench.device_check import dtype_name, matmul_reference
    from mbpaac.bonus.ddm.model import DDMBonus
    from mbpaac.run.machine import fma_peak

    cfg = C.resolve(dict(bonus="du", device="cpu", ddm_batches=10, replay_capacity=4096,
                         ddm_warmup=0, ddm_precision=args.precision))
    m = DDMBonus(cfg, 4, torch.device("cpu"), np.random.default_rng(0))
    g = torch.Generator().manual_seed(0)
    for _ in range(100):
        row = m.replay.add(torch.randint(0, 255, (32, 84, 84), generator=g, dtype=torch.uint8),
                           torch.zeros(32, dtype=torch.bool))
        m.replay.set_action(row, torch.zeros(32, dtype=torch.long))
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as fc:  # also the warm-up (oneDNN builds its kernels)
        m.train_round(0, lambda *a: None)
    flops = fc.get_total_flops() / cfg["ddm_batches"]
    times = []
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        m.train_round(0, lambda *a: None)
        times.append((time.perf_counter() - t0) / cfg["ddm_batches"])
    mm = matmul_reference(m.dtype, torch.device("cpu"))
    dtype = dtype_name(m.dtype)
    nominal = fma_peak(dtype)
    rate = flops / min(times) / 1e9
    print(f"DDM minibatch ({dtype}, allocator tuned: {tuned}): {min(times) * 1000:.0f} ms "
          f"(best of {args.rounds} rounds), {flops / 1e9:.1f} GFLOP: {rate:.0f} GFLOP/s, "
          f"{rate / mm['gflops']:.0%} of the best {dtype} matmul ({mm['gflops']:.0f} GFLOP/s, "
          f"{mm['best']})" + (f", {rate / nominal['gflops']:.0%} of the nominal peak "
                              f"({nominal['derivation']})" if nominal else ""))
    if args.profile:
        from torch.profiler import ProfilerActivity, profile

        with profile(activities=[ProfilerActivity.CPU]) as prof:
            m.train_round(0, lambda *a: None)
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=15))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
