"""Sweep throughput: the same runs on 1 and on J local processes (harness.batch.LocalPool).

    python benchmarks/bench_sweep.py                 # 4 runs of 4 s, 1 process then 2
    python benchmarks/bench_sweep.py --runs 6 --jobs 2 --duration 6

Prints runs per hour for each and the ratio (target: 2 processes >= 1.8x one). Each run is
``examples/walk.py`` on a randomized plant (seeds 0..runs-1), as in a sweep. Run it on an
idle machine: the ratio is only meaningful when the J cores are free.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

from harness.batch import LocalPool, RunSpec, run_all  # noqa: E402

WALK = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "examples", "walk.py")


def specs(folder: str, runs: int, duration: float, backend: str) -> list[RunSpec]:
    return [RunSpec("walk", ("--backend", backend, "--duration", f"{duration:g}", "--profile", "0.5:0:10",
                             "--plant-seed", str(k)), os.path.join(folder, f"run{k}"), {"k": k}, script=WALK)
            for k in range(runs)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=4)
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--duration", type=float, default=4.0)
    p.add_argument("--backend", default="mujoco", choices=("mujoco", "pybullet"))
    args = p.parse_args()
    import robots

    for k in range(args.runs):  # generate the plant models first (cached): not part of the timing
        robots.load("cassie", plant=robots.draw_plant(k))
    rates = {}
    for jobs in (1, args.jobs):
        folder = tempfile.mkdtemp(prefix=f"bench_sweep_j{jobs}_")
        t0 = time.perf_counter()
        records = run_all(specs(folder, args.runs, args.duration, args.backend), LocalPool(jobs), progress=False)
        wall = time.perf_counter() - t0
        shutil.rmtree(folder, ignore_errors=True)
        bad = [r["status"] for r in records if r.get("status") not in ("completed", "fell")]
        rates[jobs] = 3600 * len(records) / wall
        print(f"{jobs} process(es): {len(records)} runs of {args.duration:g} s in {wall:.1f} s wall "
              f"= {rates[jobs]:.0f} runs/hour{'  (errors: %s)' % bad if bad else ''}")
    print(f"throughput {args.jobs} processes / 1 process: {rates[args.jobs] / rates[1]:.2f}x "
          f"(target >= 1.8x on {args.jobs} free cores; this machine has {os.cpu_count()} CPUs)")


if __name__ == "__main__":
    main()
