"""The prepared check of a GPU machine, for the day one is lent (under 10 minutes on one GPU):
every CUDA path the harness has, each a pass/fail with what it saw, written as one JSON.

    python -m mbpaac.bench.gpu_check --out DIR        # make gpu-check OUT=DIR

1. precision: a short DU run on cuda:0 under ddm_precision auto and fp32; each result's device
   name, DDM dtype (bf16 only where the GPU has it natively) and TF32/cudnn flags;
2. resume: a DU run SIGKILLed after its first checkpoint resumes on the GPU (RNG states
   restored from CPU copies) with the unbroken run's metric steps;
3. placement: `study run --gpus 0` of a smoke study (each worker sees its GPU alone);
4. Ray: a local cluster runs a smoke study with `--gpus-per-run 0.5`, each task on the GPU,
   and one with no GPU asked, each task on the CPU (it sees no GPU);
5. rates: the device check's settings at 5,120 steps each (`study show` estimates from them);
6. overlap: PAAC and DU with env_overlap off and on (the envs' halves pipelined with the
   policy's forwards and the DDM round), each run's steps/s and the ratio on/off.

On a machine without CUDA it says so and checks only what runs there (a dry run of the
plumbing: `--cpu`). Exit 0 when every check it ran passed.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SMOKE = dict(game="Breakout", n_envs=8, total_steps=2048, log_every=512, checkpoint_every=1024,
             eval_episodes=1, eval_max_frames=500, ddm_warmup=512, ddm_every=512,
             ddm_batches=4, ddm_batch_size=8, replay_capacity=2048, mc_passes=4,
             sample_every=10**9)


def _precision(device: str, work: Path) -> dict:
    from mbpaac.run.experiment import run_training

    out = {}
    for precision in ("auto", "fp32"):
        run = run_training({**SMOKE, "bonus": "du", "device": device,
                            "ddm_precision": precision}, work / f"du-{precision}")
        r = run.result
        out[precision] = {"status": run.status, "device": r.get("device"),
                          "ddm_dtype": r.get("ddm_dtype"), "cuda_flags": r.get("cuda_flags")}
    ok = all(v["status"] == "COMPLETED" for v in out.values())
    if device.startswith("cuda"):
        ok = ok and out["fp32"]["cuda_flags"] == {"tf32_conv": False, "tf32_matmul": False,
                                                  "cudnn_benchmark": True}
        ok = ok and out["fp32"]["ddm_dtype"] == "float32"
    return {"ok": ok, **out}


def _resume(device: str, work: Path) -> dict:
    from mbpaac.bench.device_check import kill_and_resume

    return kill_and_resume({**SMOKE, "device": device}, work)


def _study(args: list[str], results: Path, timeout: int = 300) -> dict:
    cmd = [sys.executable, "-m", "mbpaac.cli", "study", "run", "foundation", "--scale", "smoke",
           "--results", str(results), "--no-report", *args]
    t0 = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    devices = {}
    for run_json in sorted(results.glob("foundation/smoke/*/run.json")):
        rec = json.loads(run_json.read_text())
        devices[run_json.parent.name] = ((rec.get("result") or {}).get("device"),
                                         rec.get("status"))
    return {"rc": out.returncode, "seconds": time.perf_counter() - t0, "runs": devices,
            "stderr_tail": out.stderr[-1500:]}


def _placement(cuda: bool, work: Path) -> dict:
    if not cuda:
        return {"ok": True, "gpus_0": "skipped (no CUDA)"}
    got = _study(["--gpus", "0", "--runs-per-gpu", "2"], work / "gpus")
    on_gpu = bool(got["runs"]) and all(str(d or "").startswith("cuda") and s == "COMPLETED"
                                       for d, s in got["runs"].values())
    return {"ok": got["rc"] == 0 and on_gpu, "gpus_0": got}


def _ray(cuda: bool, work: Path) -> dict:
    """A smoke study through a local Ray cluster: with --gpus-per-run 0.5 every run on the GPU;
    with none (the default), every run on the CPU (the task sees no GPU, device=auto)."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return {"ok": True, "skipped": "ray not installed"}
    out = {}
    for name, extra, want in (("gpu", ["--gpus-per-run", "0.5"], "cuda"), ("no_gpu", [], "cpu")):
        if name == "gpu" and not cuda:
            continue
        got = _study(["--launcher", "ray", "--cpus-per-run", "2", *extra], work / name,
                     timeout=400)
        got["ok"] = got["rc"] == 0 and bool(got["runs"]) and all(
            str(d or "").startswith(want) and s == "COMPLETED" for d, s in got["runs"].values())
        out[name] = got
    return {"ok": all(v["ok"] for v in out.values()), **out}


def _rates(device: str, out: Path) -> dict:
    from mbpaac.bench import device_check

    path = out / "device_check.json"
    code = device_check.main(["--steps", "5120", "--device", device, "--out", str(path)])
    return {"ok": code == 0, "json": str(path)}


def _overlap(device: str, work: Path, steps: int = 10_240) -> dict:
    from mbpaac.run import metricstore
    from mbpaac.run.experiment import run_training
    from mbpaac.run.rates import steady_sps

    out: dict = {}
    for bonus in ("none", "du"):
        rates = {}
        for overlap in (False, True):
            d = work / f"{bonus}-{overlap}"
            cfg = {**SMOKE, "n_envs": 32, "total_steps": steps, "log_every": steps // 8,
                   "checkpoint_every": steps, "ddm_warmup": 0, "ddm_every": steps // 2,
                   "bonus": bonus, "device": device, "env_overlap": overlap}
            run = run_training(cfg, d)
            rates[f"overlap_{overlap}".lower()] = (
                steady_sps(*metricstore.series(d, "perf/sps"), cfg)
                if run.status == "COMPLETED" else None)
        on, off = rates["overlap_true"], rates["overlap_false"]
        out[bonus] = {**rates, "ratio": on / off if on and off else None}
    return {"ok": all(v["ratio"] for v in out.values()), **out}


CHECKS = ("precision", "resume", "placement", "ray", "rates", "overlap")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True, help="folder for gpu_check.json")
    p.add_argument("--cpu", action="store_true", help="no CUDA here: check the plumbing only")
    p.add_argument("--only", default=None, help=f"comma-separated checks of {', '.join(CHECKS)}")
    args = p.parse_args(argv)
    import torch

    cuda = torch.cuda.is_available()
    if not cuda and not args.cpu:
        print("gpu_check: torch sees no CUDA device here (--cpu checks the plumbing alone)",
              file=sys.stderr)
        return 2
    device = "cuda" if cuda else "cpu"
    only = set(args.only.split(",")) if args.only else set(CHECKS)
    args.out.mkdir(parents=True, exist_ok=True)
    report = {"device": torch.cuda.get_device_name(0) if cuda else "cpu",
              "torch": torch.__version__, "cuda": torch.version.cuda, "checks": {}}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        steps = {"precision": lambda: _precision(device, work / "precision"),
                 "resume": lambda: _resume(device, work / "resume"),
                 "placement": lambda: _placement(cuda, work / "placement"),
                 "ray": lambda: _ray(cuda, work / "ray"),
                 "rates": lambda: _rates(device, args.out),
                 "overlap": lambda: _overlap(device, work / "overlap")}
        for name, run in steps.items():
            if name not in only:
                continue
            (work / name).mkdir(parents=True, exist_ok=True)
            start = time.perf_counter()
            try:
                got = run()
            except Exception as e:  # noqa: BLE001 - a check that raises fails, said whole
                got = {"ok": False, "error": f"{e.__class__.__name__}: {e}"}
            got["seconds"] = time.perf_counter() - start
            report["checks"][name] = got
            print(f"{name:10s} {'ok' if got['ok'] else 'FAILED'} ({got['seconds']:.0f} s)",
                  flush=True)
            (args.out / "gpu_check.json").write_text(json.dumps(report, indent=2, default=str))
    report["seconds"] = time.perf_counter() - t0
    (args.out / "gpu_check.json").write_text(json.dumps(report, indent=2, default=str))
    return 0 if all(c["ok"] for c in report["checks"].values()) else 1


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
