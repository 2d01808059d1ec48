"""Time the DDM's training minibatch on this machine: `python -m mbpaac.bench.ddm_step
[--precision auto|fp32|bf16] [--plain-malloc]`. Prints ms per minibatch (AE step, the TPM's
re-encodes and step) and the same process's bf16 or fp32 2048^2 matmul rate."""
from __future__ import annotations

import argparse
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser()
    p.add_argument("--precision", default="auto")
    p.add_argument("--plain-malloc", action="store_true", help="leave glibc's defaults")
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args(argv)
    from mbpaac.cpu import tune_allocator

    tuned = False if args.plain_malloc else tune_allocator()
    import numpy as np
    import torch

    from mbpaac import config as C
    from mbpaac.ddm.model import CuriosityModel

    cfg = C.resolve(dict(bonus="du", device="cpu", ddm_batches=10, replay_capacity=4096,
                         ddm_warmup=0, ddm_precision=args.precision))
    m = CuriosityModel(cfg, 4, torch.device("cpu"), np.random.default_rng(0))
    g = torch.Generator().manual_seed(0)
    for _ in range(100):
        row = m.replay.add(torch.randint(0, 255, (32, 84, 84), generator=g, dtype=torch.uint8),
                           torch.zeros(32, dtype=torch.bool))
        m.replay.set_action(row, torch.zeros(32, dtype=torch.long))
    m.train_round(0, lambda *a: None)  # warm-up
    times = []
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        m.train_round(0, lambda *a: None)
        times.append((time.perf_counter() - t0) / cfg["ddm_batches"])
    a = torch.randn(2048, 2048, dtype=m.dtype)
    for _ in range(3):
        a @ a
    t0 = time.perf_counter()
    for _ in range(10):
        a @ a
    mm = 2 * 2048**3 * 10 / (time.perf_counter() - t0) / 1e9
    print(f"DDM minibatch ({str(m.dtype).replace('torch.', '')}, allocator tuned: {tuned}): "
          f"{min(times) * 1000:.0f} ms (best of {args.rounds} rounds); "
          f"2048^2 matmul {mm:.0f} GFLOP/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
