"""What one paper-size checkpoint costs the Ray launcher: a task on a worker node ships it to
the driver node's checkpoint sink, which writes it into results/ (mbpaac/study/ray_launcher.py).

    unshare --net bash -c "ip link set lo up && python -m mbpaac.bench.ray_checkpoint --mb 450"

A two-node cluster on this machine (ray.cluster_utils.Cluster: two raylets, each with its own
object store, talking over loopback only: run it in a network namespace). The payload is
incompressible bytes of the given size (a 64k-frame replay's checkpoint is ~450 MB). Prints
the seconds of the transfer and write, and the sink's and the driver node's peak memory.
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mbpaac.bench.ray_checkpoint")
    ap.add_argument("--mb", type=int, default=450, help="checkpoint size [MB]")
    ap.add_argument("--store-mb", type=int, default=2000, help="each node's object store [MB]")
    args = ap.parse_args(argv)
    import numpy as np
    import psutil
    import ray
    from ray.cluster_utils import Cluster

    store = args.store_mb * 2**20
    cluster = Cluster(initialize_head=True, head_node_args={
        "num_cpus": 1, "resources": {"driver_node": 1}, "object_store_memory": store})
    cluster.add_node(num_cpus=1, resources={"worker_node": 1}, object_store_memory=store)
    ray.init(address=cluster.address, include_dashboard=False, log_to_driver=False)
    out = Path(tempfile.mkdtemp(prefix="ray-ckpt-"))

    @ray.remote(num_cpus=0, resources={"driver_node": 0.01})
    class Sink:  # as ray_launcher's CheckpointSink: write through, keep nothing in memory
        def store(self, blob: bytes) -> dict:
            t0 = time.perf_counter()
            (out / "checkpoint.pt").write_bytes(blob)
            return {"write_s": time.perf_counter() - t0, "node": ray.get_runtime_context().get_node_id(),
                    "sink_rss_mb": psutil.Process().memory_info().rss / 2**20}

    @ray.remote(num_cpus=1, resources={"worker_node": 1})
    def task(sink, mb: int) -> dict:
        blob = np.random.default_rng(0).integers(0, 256, mb * 2**20, dtype=np.uint8).tobytes()
        t0 = time.perf_counter()
        got = ray.get(sink.store.remote(blob))
        return {**got, "ship_s": time.perf_counter() - t0,
                "task_node": ray.get_runtime_context().get_node_id()}

    sink = Sink.remote()
    res = ray.get(task.remote(sink, args.mb))
    res.update(mb=args.mb, on_disk_mb=(out / "checkpoint.pt").stat().st_size / 2**20,
               two_nodes=res["node"] != res["task_node"],
               throughput_mb_s=args.mb / res["ship_s"])
    (out / "checkpoint.pt").unlink()
    ray.shutdown()
    cluster.shutdown()
    os.rmdir(out)
    print(json.dumps(res, indent=2))
    return 0 if res["two_nodes"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
