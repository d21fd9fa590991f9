"""Timing and machine description shared by the benchmark rows.

Every timing is the median of ``repeats`` runs after ``warmup`` untimed runs,
with torch (and numba, when present) using every CPU core of the machine.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import torch

__all__ = ["set_threads", "median_ms", "interleaved_ms", "machine_info"]


def set_threads(n: int | None = None) -> int:
    """Use ``n`` threads (default: all cores) in torch and numba; returns ``n``."""
    if n is None:
        try:
            n = len(os.sched_getaffinity(0))  # honours taskset / cgroups, unlike cpu_count
        except (AttributeError, OSError):
            n = os.cpu_count() or 1
    n = max(1, n)
    torch.set_num_threads(n)
    try:
        import numba

        numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    except ImportError:
        pass
    return n


def median_ms(fn: Callable[[], Any], repeats: int = 7, warmup: int = 2) -> float:
    """Median wall time of ``fn()`` in milliseconds."""
    for _ in range(max(0, warmup)):
        fn()
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return float(statistics.median(times))


def interleaved_ms(
    fns: dict[str, Callable[[], Any]], repeats: int = 7, warmup: int = 2, counts: dict[str, int] | None = None
) -> dict[str, float]:
    """Median wall times (ms) of several functions measured in interleaved rounds.

    Round ``k`` runs every function once (those with a smaller entry in
    ``counts`` only in their first rounds), so all of them see the same machine
    state: on a shared VM whose speed drifts over seconds, the ratios between
    them stay meaningful where back-to-back blocks of repeats would not.
    """
    counts = counts or {}
    for fn in fns.values():
        for _ in range(max(0, warmup)):
            fn()
    times: dict[str, list[float]] = {k: [] for k in fns}
    for k_round in range(max(1, repeats)):
        for name, fn in fns.items():
            if k_round >= max(1, counts.get(name, repeats)):
                continue
            t0 = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - t0) * 1e3)
    return {k: float(statistics.median(v)) for k, v in times.items()}


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _version(name: str) -> str:
    try:
        mod = __import__(name)
    except ImportError:
        return "not installed"
    return str(getattr(mod, "__version__", "unknown"))


def machine_info() -> dict[str, Any]:
    """CPU model, core count, threads, library versions and the date."""
    try:
        load = os.getloadavg()[0]
    except OSError:
        load = float("nan")
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "load_avg_1min": load,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "torch": torch.__version__,
        "numba": _version("numba"),
        "kornia": _version("kornia"),
        "onnxruntime": _version("onnxruntime"),
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
