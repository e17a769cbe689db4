"""Shared measurement helpers of the benchmark scripts: machine description, a process tree's
peak memory, medians of repeated runs."""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import threading
import time
from pathlib import Path


def machine() -> dict:
    """nproc, CPU model, memory and the load average now (benchmarks record it at their start)."""
    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = 0
    try:
        mem = int(Path("/proc/meminfo").read_text().split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return {"nproc": os.cpu_count(), "cpu": model or platform.processor(), "mem_gib": round(mem / 2**30, 1),
            "loadavg": [round(x, 2) for x in os.getloadavg()], "python": platform.python_version(),
            "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def _tree_rss(pid: int) -> int:
    """Sum of the resident set sizes of ``pid`` and every descendant (bytes; shared pages counted per process)."""
    todo, seen, total = [pid], set(), 0
    while todo:
        p = todo.pop()
        if p in seen:
            continue
        seen.add(p)
        try:
            for line in Path(f"/proc/{p}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1]) * 1024
                    break
            for f in Path(f"/proc/{p}/task").glob("*/children"):
                todo += [int(x) for x in f.read_text().split()]
        except (OSError, ValueError):
            continue
    return total


class PeakMemory:
    """Samples the summed RSS of a process tree every ``every`` seconds (a thread) until stopped."""

    def __init__(self, pid: int | None = None, every: float = 0.2):
        self.pid, self.every, self.peak = pid or os.getpid(), every, 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.peak = max(self.peak, _tree_rss(self.pid))
            self._stop.wait(self.every)

    def __enter__(self) -> "PeakMemory":
        self._t.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, _tree_rss(self.pid)) if exc[0] is None else self.peak


def run_command(cmd: list[str], env: dict | None = None, timeout: float = 3600) -> dict:
    """Run a command to completion; its wall time, exit code, peak tree memory and output tail."""
    t = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, **(env or {})})
    with PeakMemory(p.pid) as mem:
        out, err = p.communicate(timeout=timeout)
    return {"seconds": round(time.perf_counter() - t, 2), "rc": p.returncode, "peak_rss_gib": round(mem.peak / 2**30, 3),
            "stdout": out, "stderr_tail": err[-2000:]}


def median_of(values: list[float]) -> float:
    return round(statistics.median(values), 4) if values else float("nan")
