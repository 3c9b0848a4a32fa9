"""The driver's overhead per piece on each executor: 2,000 no-op tasks on 2 workers after a
warm-up, the median of 3 rounds."""

import os
import statistics
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # the workers import noop

from noop import noop  # noqa: E402

from cdfbench.studies.piece_runner import Workers, close_pools, run_pieces  # noqa: E402

TASKS, ROUNDS = 2000, 3

if __name__ == "__main__":
    for executor in ("processes", "dask"):
        workers = Workers(2, executor)
        run_pieces(list(range(50)), noop, jobs=workers)  # the pool started and warm
        times = []
        for _ in range(ROUNDS):
            start = time.perf_counter()
            run_pieces(list(range(TASKS)), noop, jobs=workers)
            times.append(time.perf_counter() - start)
        per_task = 1e3 * statistics.median(times) / TASKS
        print(f"{executor}: {per_task:.3f} ms per task (median of {ROUNDS} x {TASKS})")
    close_pools()
