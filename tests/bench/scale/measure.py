"""Run one command (argv[2:]) with its output in the log argv[1]; sample the RSS of its
whole process tree every 0.5 s; print its wall time and peak memory as one JSON line."""

import json
import os
import subprocess
import sys
import time

PAGE = os.sysconf("SC_PAGE_SIZE")


def children() -> dict[int, list[int]]:
    """Every process's children, from /proc."""
    kids: dict[int, list[int]] = {}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            with open(f"/proc/{pid}/stat") as stat:
                parent = int(stat.read().rsplit(")", 1)[1].split()[1])
        except OSError:
            continue
        kids.setdefault(parent, []).append(int(pid))
    return kids


def tree_rss(root: int) -> tuple[int, int]:
    """(the tree's RSS, its largest process's), in bytes."""
    kids, stack, total, largest = children(), [root], 0, 0
    while stack:
        pid = stack.pop()
        try:
            with open(f"/proc/{pid}/statm") as statm:
                rss = int(statm.read().split()[1]) * PAGE
        except OSError:
            rss = 0
        total, largest = total + rss, max(largest, rss)
        stack += kids.get(pid, [])
    return total, largest


def main() -> None:
    log_path, command = sys.argv[1], sys.argv[2:]
    start = time.time()
    with open(log_path, "w") as log:
        process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT)
        peak = largest = 0
        while process.poll() is None:
            total, one = tree_rss(process.pid)
            peak, largest = max(peak, total), max(largest, one)
            time.sleep(0.5)
    print(json.dumps({
        "name": os.path.splitext(os.path.basename(log_path))[0],
        "wall_s": round(time.time() - start, 1),
        "peak_tree_rss_mb": round(peak / 2**20),
        "peak_process_rss_mb": round(largest / 2**20),
        "rc": process.returncode,
    }), flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
