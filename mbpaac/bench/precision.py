"""How much does bf16 DDM compute change the DL and DU bonuses? (docs/performance.md, "bf16 vs fp32 bonuses")

    python -m mbpaac.bench.precision RUN_DIR [--samples 2048] [--out FILE]

Loads the DDM of an MB-PAAC run's checkpoint (trained >= 200k agent steps, so the AE encodes
the moving objects), draws transitions from its replay, and computes each bonus per
transition in fp32 and under bf16 autocast (the ddm_precision=auto path on devices with
bf16), the MC-dropout passes from the same seed in both. Reports the median per-transition
relative difference and the relative difference of the mean bonus; for DU also fp32 against
fp32 with another dropout seed (the Monte Carlo noise the bf16 error is to be read against).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

MIN_STEPS = 200_000


def measure(run_dir: Path, samples: int = 2048, seed: int = 0) -> dict:
    import numpy as np
    import torch

    from mbpaac import config as C
    from mbpaac.bonus.ddm.model import DDMBonus, Transitions
    from mbpaac.run.train import load_checkpoint

    state = load_checkpoint(Path(run_dir), torch.device("cpu"))
    if state is None or state.get("bonus") is None:
        raise SystemExit(f"{run_dir}: no MB-PAAC checkpoint (needs a DDM)")
    if state["step"] < MIN_STEPS:
        raise SystemExit(f"{run_dir}: checkpoint at step {state['step']:,}; needs a DDM "
                         f"trained >= {MIN_STEPS:,} steps")
    cfg = json.loads((Path(run_dir) / "config.json").read_text())
    cfg = C.resolve({k: v for k, v in cfg.items() if k in C.SCHEMA} | {"device": "cpu"})
    n_actions = int(state["bonus"]["tpm"]["body.0.weight"].shape[1] - 2 * cfg["latent_dim"])
    model = DDMBonus(cfg, n_actions, torch.device("cpu"), np.random.default_rng(seed))
    model.load_state_dict(state["bonus"])
    gen = torch.Generator().manual_seed(seed)
    xp, x, a, xn, *_ = model.replay.sample(samples, gen)
    model.tpm.eval()

    def bonuses(dtype: torch.dtype, mc_seed: int) -> dict:
        """DL and DU through the model's own code path (`_encode`, `score`), in dtype."""
        model.dtype = dtype
        zp, z, zn = (model._encode(f)[0] for f in (xp, x, xn))
        batch = Transitions(zp, z, zn, a, None)
        torch.manual_seed(mc_seed)
        model.parts = {"dl": 1.0, "du": 1.0}
        return model.score(batch)

    fp32, bf16 = bonuses(torch.float32, 1), bonuses(torch.bfloat16, 1)
    fp32_other_seed = bonuses(torch.float32, 2)

    def rel(a, b):
        per = ((a - b).abs() / b.abs().clamp_min(1e-12))
        return {"median_rel_diff": float(per.median()),
                "mean_rel_diff_of_means": float(abs(a.mean() - b.mean()) / b.mean().abs())}

    from mbpaac.bonus.ddm.model import bf16_supported
    from mbpaac.run.machine import cpu_model

    return {"run": str(run_dir), "step": state["step"], "samples": samples,
            # native: this CPU's bf16 kernels (AVX512-BF16/AMX); else torch emulates bf16
            "cpu": cpu_model(), "bf16_native": bf16_supported(torch.device("cpu")),
            "ae_arch": cfg["ae_arch"], "mc_passes": cfg["mc_passes"],
            "dl_bf16_vs_fp32": rel(bf16["dl"], fp32["dl"]),
            "du_bf16_vs_fp32": rel(bf16["du"], fp32["du"]),
            "du_fp32_other_dropout_seed": rel(fp32_other_seed["du"], fp32["du"]),
            "dl_mean_fp32": float(fp32["dl"].mean()), "du_mean_fp32": float(fp32["du"].mean())}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run_dir", type=Path)
    p.add_argument("--samples", type=int, default=2048)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    res = measure(args.run_dir, args.samples)
    text = json.dumps(res, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
