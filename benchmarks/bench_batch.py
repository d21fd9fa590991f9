"""Batch rendering throughput: ``arelief batch`` (local pool, Ray) against one ``arelief render`` per picture.

Every figure is an end-to-end wall time of :func:`~torch_arelief.batch.run_batch`
(worker start-up, GL contexts, loading, curvature, rasterisation, shading, PNG
encoding, atomic writes), in **items per second**, an item being one (mesh,
view) with all its styles. Rows:

- ``batch local`` / ``batch ray`` for 1 and 2 workers at each size, with the
  curvature cache warm (a second pass over the same meshes); Ray's rows start
  and stop their own local Ray (``ray.init`` is part of the cost);
- ``batch local cold``: the first pass (empty curvature cache), 2 workers at
  the first size: what a user's first run costs;
- ``arelief render per picture``: the baseline, one ``python -m
  torch_arelief.cli render`` process per (mesh, view, style), sequential; its
  items/s is ``1 / (styles x seconds per process)``.

Each row also reports ``steady_items_per_s``: items after the first finished
mesh over the time since it (start-up excluded), which is what a run over
thousands of meshes approaches. Targets: batch (cold, 2 workers) over the
baseline >= 10x at 256^2 with 4 views and 3 styles; Ray / local time <= 1.3x.

Run: ``python benchmarks/bench_batch.py [--quick] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("ARELIEF_MESHES", ROOT.parent / "shared" / "meshes"))
MESHES = ("spot.obj", "fandisk.obj", "bunny.obj", "armadillo.obj")
STYLES = ("cel", "descriptor", "xtoon")


def _inputs(folder: Path, quick: bool, copies: int) -> list[Path]:
    """The shared meshes (copied ``copies`` times under distinct names: distinct tasks, one content)."""
    folder.mkdir(parents=True, exist_ok=True)
    if not quick and not SHARED.is_dir():
        raise FileNotFoundError(f"the shared meshes are not at {SHARED}: set ARELIEF_MESHES (or use --quick)")
    if quick:
        import trimesh

        srcs = []
        for i, sub in enumerate((3, 4)):
            p = folder / f"sphere{i}.obj"
            trimesh.creation.icosphere(subdivisions=sub).export(p)
            srcs.append(p)
        return srcs
    out = []
    for c in range(copies):
        for name in MESHES:
            dst = folder / f"c{c}_{name}"
            shutil.copyfile(SHARED / name, dst)
            out.append(dst)
    return out


def _batch(inputs: list[Path], size: int, views: int, workers: int, ray: bool, cache: Path) -> dict[str, Any]:
    from torch_arelief.batch import BatchConfig, run_batch

    out = Path(tempfile.mkdtemp(prefix="bench-batch-"))
    stamps: list[tuple[float, int]] = []
    try:
        cfg = BatchConfig(styles=STYLES, size=(size, size), views=views, seed=0, cache_dir=str(cache))
        t0 = time.perf_counter()
        s = run_batch(
            inputs,
            out,
            cfg,
            workers=workers,
            ray=ray,
            progress="none",
            on_result=lambda r: stamps.append((time.perf_counter(), len(r.get("items", [])))),
        )
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(out, ignore_errors=True)
    if s.failed:
        raise RuntimeError(f"benchmark batch failed on {[f['mesh']['path'] for f in s.failed]}: {s.failed[0]['error']}")
    steady = None
    if len(stamps) > 1 and stamps[-1][0] > stamps[0][0]:
        steady = sum(n for _, n in stamps[1:]) / (stamps[-1][0] - stamps[0][0])
    return {
        "seconds": wall,
        "items": s.rendered_items,
        "items_per_s": s.rendered_items / wall,
        "steady_items_per_s": steady,
        "first_result_s": stamps[0][0] - t0 if stamps else None,
    }


def _baseline(inputs: list[Path], size: int, n: int) -> dict[str, Any]:
    """Seconds per ``arelief render`` process (``n`` of them, rotating meshes and styles)."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(n):
            mesh, style = inputs[i % len(inputs)], STYLES[i % len(STYLES)]
            cmd = [
                sys.executable,
                "-m",
                "torch_arelief.cli",
                "render",
                str(mesh),
                "--style",
                style,
                "--size",
                str(size),
                "--yaw",
                str(37 * i),
                "--pitch",
                "20",
                "-o",
                f"{tmp}/{i}.png",
            ]
            t0 = time.perf_counter()
            subprocess.run(cmd, env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            times.append(time.perf_counter() - t0)
    per = statistics.mean(times)
    return {"seconds_per_process": per, "processes": n, "items_per_s": 1.0 / (len(STYLES) * per)}


def bench_batch(
    quick: bool = False,
    repeats: int = 1,
    *,
    sizes: tuple[int, ...] | None = None,
    views: int = 4,
    copies: int = 1,
    workers: tuple[int, ...] = (1, 2),
    baseline_processes: int | None = None,
    ray: bool | None = None,
) -> dict[str, Any]:
    """The rows described in the module docstring (``repeats`` is unused: every run is long)."""
    sizes = sizes or ((64,) if quick else (256, 512))
    if ray is None:
        try:
            import ray as _ray  # noqa: F401

            ray = True
        except ImportError:
            ray = False
    work = Path(tempfile.mkdtemp(prefix="bench-batch-in-"))
    rows: list[dict[str, Any]] = []
    try:
        inputs = _inputs(work / "in", quick, copies)
        cache = work / "cache"
        n_items = len(inputs) * views
        cold = _batch(inputs, sizes[0], views, max(workers), False, cache)
        rows.append({"row": "batch local cold", "size": sizes[0], "workers": max(workers), **cold})
        for size in sizes:
            for backend in ["local", "ray"] if ray else ["local"]:
                for w in workers:
                    r = _batch(inputs, size, views, w, backend == "ray", cache)
                    rows.append({"row": f"batch {backend}", "size": size, "workers": w, **r})
        n_base = baseline_processes or (2 if quick else len(inputs))
        base = {s: _baseline(inputs, s, n_base) for s in sizes[:1]}
        for s, b in base.items():
            rows.append({"row": "arelief render per picture", "size": s, "workers": 1, **b})
    finally:
        shutil.rmtree(work, ignore_errors=True)

    def find(name: str, size: int, w: int) -> dict[str, Any] | None:
        return next((r for r in rows if r["row"] == name and r["size"] == size and r["workers"] == w), None)

    s0, wmax = sizes[0], max(workers)
    b = find("arelief render per picture", s0, 1)
    targets = []
    speedup = cold["items_per_s"] / b["items_per_s"] if b else None
    targets.append(
        {
            "target": f"batch (cold cache, {wmax} workers) / arelief render per item ({s0}^2, "
            f"{views} views x {len(STYLES)} styles)",
            "value": speedup,
            "op": ">=",
            "limit": 10.0,
            "pass": None if speedup is None else speedup >= 10.0,
        }
    )
    for size in sizes:
        for w in workers:
            lo, ra = find("batch local", size, w), find("batch ray", size, w)
            if lo and ra:
                ratio = ra["seconds"] / lo["seconds"]
                targets.append(
                    {
                        "target": f"ray / local time ({size}^2, {w} workers, ray start-up included)",
                        "value": ratio,
                        "op": "<=",
                        "limit": 1.3,
                        "pass": ratio <= 1.3,
                    }
                )
                if lo["steady_items_per_s"] and ra["steady_items_per_s"]:
                    st = lo["steady_items_per_s"] / ra["steady_items_per_s"]
                    targets.append(
                        {
                            "target": f"ray / local steady time per item ({size}^2, {w} workers)",
                            "value": st,
                            "op": "<=",
                            "limit": 1.3,
                            "pass": st <= 1.3,
                        }
                    )
    try:
        load = os.getloadavg()[0]
    except OSError:  # pragma: no cover
        load = None
    return {
        "rows": rows,
        "targets": targets,
        "items_per_run": n_items,
        "meshes": [p.name for p in inputs],
        "views": views,
        "styles": list(STYLES),
        "load_avg_1min": load,
        "quick": quick,
        "ms": 1e3 * cold["seconds"] / max(1, cold["items"]),
        "size": s0,
    }


def _print(res: dict[str, Any]) -> None:
    print(
        f"# {res['items_per_run']} items a run ({', '.join(res['meshes'])}; {res['views']} views x "
        f"{len(res['styles'])} styles), load {res['load_avg_1min']}"
    )
    print(f"{'row':28s} {'size':>5s} {'workers':>7s} {'seconds':>8s} {'items/s':>8s} {'steady':>8s}")
    for r in res["rows"]:
        st = r.get("steady_items_per_s")
        print(
            f"{r['row']:28s} {r['size']:5d} {r['workers']:7d} "
            f"{r.get('seconds', r.get('seconds_per_process', 0)):8.2f} {r['items_per_s']:8.3f} "
            f"{'-' if st is None else f'{st:.3f}':>8s}"
        )
    for t in res["targets"]:
        v = "-" if t["value"] is None else f"{t['value']:.2f}"
        print(f"{t['target']:86s} {v:>7s} {t['op']}{t['limit']}  {'PASS' if t['pass'] else 'FAIL'}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two generated spheres at 64^2 (asserts nothing)")
    ap.add_argument("--sizes", default=None, help="comma-separated square sizes (default 256,512)")
    ap.add_argument("--copies", type=int, default=1, help="times each shared mesh is listed (distinct tasks)")
    ap.add_argument("--no-ray", action="store_true")
    ap.add_argument("--out", default=None, help="write the JSON result here")
    args = ap.parse_args(argv)
    sizes = tuple(int(s) for s in args.sizes.split(",")) if args.sizes else None
    res = bench_batch(args.quick, sizes=sizes, copies=args.copies, ray=False if args.no_ray else None)
    _print(res)
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
