"""The functional curvature API against a kept operator: ``principal_curvatures(V, F)`` per frame.

``python -m benchmarks.bench_functional_curvature [--quick] [--out FILE]`` prints one
table and writes ``benchmarks/functional_curvature.json`` (atomically, dated).

On the 100k-vertex jittered torus of :mod:`benchmarks.bench_dynamic`:

- ``first_call_s``: ``principal_curvatures(V, F)`` with an empty topology cache
  (the neighbour tables are built; numba is warmed on a small mesh first, so
  its compile is not counted);
- ``uncached_ms``: what every call cost before the cache (a new
  ``CurvatureOperator`` per call, tables included);
- ``repeated_ms``: a later call with the same faces (the tables come from the
  cache: hashing the faces plus the fit);
- ``operator_ms``: a kept ``CurvatureOperator`` per frame, the same input;
- ``ratio``: ``repeated_ms / operator_ms`` (target: at most 1.2).

``repeated`` and ``operator`` are measured in interleaved rounds (one machine state).
Quick mode (a small torus) checks that it runs; its numbers mean nothing.
"""

from __future__ import annotations

import argparse
import datetime
import json
import time
from pathlib import Path
from typing import Any

import torch

from torch_arelief.atomic import atomic_write
from torch_arelief.geometry import curvature as curv
from torch_arelief.geometry.dynamic_curvature import CurvatureOperator

from .bench_dynamic import _torus
from .harness import interleaved_ms, machine_info

__all__ = ["bench_functional_curvature", "main"]

OUT = Path(__file__).resolve().parent / "functional_curvature.json"
TARGET_RATIO = 1.2


def bench_functional_curvature(quick: bool = False, repeats: int | None = None) -> dict[str, Any]:
    nu, nv = (100, 50) if quick else (400, 250)
    reps = repeats or (2 if quick else 9)
    v, f = _torus(nu, nv)
    x = torch.tensor(v, dtype=torch.float32)
    sv, sf = _torus(12, 8)
    CurvatureOperator(sf, len(sv))(torch.tensor(sv, dtype=torch.float32))  # numba's compile, not counted
    curv._OPERATORS.clear()
    t0 = time.perf_counter()
    curv.principal_curvatures(x, f)
    first_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    CurvatureOperator(f, len(v), rings=curv.DEFAULT_RINGS, smoothing=curv.DEFAULT_SMOOTHING)(x)
    uncached_ms = (time.perf_counter() - t0) * 1e3
    op = CurvatureOperator(f, len(v))
    ms = interleaved_ms(
        {"repeated": lambda: curv.principal_curvatures(x, f), "operator": lambda: op(x)}, repeats=reps, warmup=1
    )
    t0 = time.perf_counter()
    for _ in range(reps):
        curv._faces_key(f)
    key_ms = (time.perf_counter() - t0) * 1e3 / reps
    return {
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "quick": quick,
        "machine": machine_info(),
        "vertices": len(v),
        "faces": len(f),
        "backend": op.resolved_backend,
        "threads": torch.get_num_threads(),
        "repeats": reps,
        "first_call_s": first_s,
        "uncached_ms": uncached_ms,
        "repeated_ms": ms["repeated"],
        "operator_ms": ms["operator"],
        "faces_key_ms": key_ms,
        "ratio": ms["repeated"] / ms["operator"],
        "target_ratio": TARGET_RATIO,
        "meets_target": ms["repeated"] / ms["operator"] <= TARGET_RATIO,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--out", default=None, help=f"JSON file (default {OUT}; quick runs write nothing by default)")
    args = p.parse_args(argv)
    res = bench_functional_curvature(args.quick, args.repeats)
    print(
        f"principal_curvatures(V, F) on a {res['vertices']}-vertex torus ({res['backend']}, "
        f"{res['threads']} threads, {res['date']}):"
    )
    for k in ("first_call_s", "uncached_ms", "repeated_ms", "operator_ms", "faces_key_ms", "ratio"):
        print(f"  {k:14s} {res[k]:10.3f}")
    out = args.out or (None if args.quick else OUT)
    if out is not None:
        with atomic_write(out) as tmp:
            tmp.write_text(json.dumps(res, indent=2) + "\n")
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
