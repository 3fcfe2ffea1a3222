"""Monte Carlo campaigns (issue 16): wall time and peak memory of `afotis montecarlo`, and the backends.

1. ``afotis montecarlo --controller afotismc --scenario S2 --n-seeds N`` (default 1,000, full R155) on local
   processes (``--workers 2``) as a user runs it: wall time and the peak resident memory of the whole
   process tree (the command and its workers, sampled every 0.1 s from /proc). Targets: ≤ 120 s, ≤ 2 GB.
2. The same campaign (``--small`` seeds) serially, on 2 local processes, and on a Dask ``LocalCluster`` with
   1 and 2 workers: wall time and speed-up over serial, measured in the same run.

Run: ``python bench/bench_montecarlo.py [--seeds 1000] [--small 200]``.
"""
import argparse
import os
import platform
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path


def _tree_rss(pid):
    """Resident memory (bytes) of ``pid`` and all its descendants."""
    total, stack = 0, [pid]
    while stack:
        p = stack.pop()
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) * 1024
            for task in Path(f"/proc/{p}/task").iterdir():
                stack += [int(c) for c in (task / "children").read_text().split()]
        except (OSError, ValueError):
            pass
    return total


def run_cli(args):
    proc = subprocess.Popen([sys.executable, "-m", "afotis_casadi", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    peak = [0]

    def sample():
        while proc.poll() is None:
            peak[0] = max(peak[0], _tree_rss(proc.pid))
            time.sleep(0.1)
    t = threading.Thread(target=sample, daemon=True)
    t0 = time.perf_counter()
    t.start()
    rc = proc.wait()
    wall = time.perf_counter() - t0
    t.join()
    return rc, wall, peak[0]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=1000)
    ap.add_argument("--small", type=int, default=200)
    a = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    with tempfile.TemporaryDirectory(prefix="afotis-mc-bench-") as tmp:
        rc, wall, peak = run_cli(["montecarlo", "--controller", "afotismc", "--scenario", "S2", "--n-seeds",
                                  str(a.seeds), "--workers", "2", "--quiet", "--out", f"{tmp}/big"])
        print(f"{a.seeds} × S2 AFOTISMC (full R155), 2 processes: {wall:.1f} s wall "
              f"({wall / a.seeds * 1e3:.0f} ms per run), peak RSS {peak / 2 ** 30:.2f} GiB, exit {rc}")
    import distributed

    from afotis_casadi.sim import batch, montecarlo
    seeds = range(a.small)
    rows = []
    t0 = time.perf_counter()
    montecarlo.montecarlo_response("afotismc", "S2", seeds)
    serial = time.perf_counter() - t0
    rows.append(("serial", serial))
    with batch.Evaluator(workers=2) as ev:
        t0 = time.perf_counter()
        montecarlo.montecarlo_response("afotismc", "S2", seeds, evaluator=ev)
        rows.append(("2 local processes", time.perf_counter() - t0))
    for n in (1, 2):
        with distributed.LocalCluster(n_workers=n, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                      processes=True) as cluster:
            with batch.Evaluator(dask=cluster.scheduler_address) as ev:
                t0 = time.perf_counter()
                montecarlo.montecarlo_response("afotismc", "S2", seeds, evaluator=ev)
                rows.append((f"Dask LocalCluster, {n} worker{'s' if n > 1 else ''}", time.perf_counter() - t0))
    print(f"\n{a.small} × S2 AFOTISMC, each backend from a cold start (workers build and load the loop):")
    print(f"{'backend':<28} {'wall s':>8} {'speed-up':>9}")
    for name, w in rows:
        print(f"{name:<28} {w:8.2f} {serial / w:9.2f}")


if __name__ == "__main__":
    main()
