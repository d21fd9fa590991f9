"""Object-space multi-scale smoothed normals: time per mesh, incremental vs direct.

Times :func:`torch_arelief.geometry.smoothing.smoothed_normals` (cache cleared before
every run) on the armadillo (50k vertices) and on the armadillo subdivided
once with trimesh (~200k vertices), for the default ``"incremental"`` method
and, on the 50k mesh, the ``"direct"`` reference. Reports the median of
``repeats`` runs and the mean angle between the two methods.

Run: ``python benchmarks/bench_smoothing.py`` or ``--quick`` (an icosphere
and one repeat, a couple of seconds).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ARMADILLO = ROOT.parent / "shared" / "meshes" / "armadillo.obj"


def _time(fn: Any, repeats: int) -> float:
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(statistics.median(times)) * 1e3


def _meshes(quick: bool, path: Path) -> list[Any]:
    import trimesh

    from torch_arelief import Mesh, load_mesh

    if quick or not path.is_file():
        s = trimesh.creation.icosphere(4)
        return [Mesh(s.vertices, s.faces, name="icosphere4")]
    base = load_mesh(path)
    v, f = trimesh.remesh.subdivide(base.vertices, base.faces)
    return [base, Mesh(v, f, name=f"{path.stem}_subdivided")]


def run(
    quick: bool = False, num_scales: int = 4, sigma0_rel: float = 1.0, repeats: int = 3, path: Path = ARMADILLO
) -> dict[str, Any]:
    """Time the smoothing; returns a JSON-able dict of rows (milliseconds) and the machine."""
    import sys

    sys.path.insert(0, str(ROOT))
    from benchmarks.harness import machine_info
    from torch_arelief.geometry.smoothing import smoothed_normals

    repeats = 1 if quick else repeats
    rows = []
    for mesh in _meshes(quick, path):
        _ = mesh.mean_edge_length, mesh.vertex_normals  # mesh basics are not the smoothing's cost

        def once(method: str, mesh: Any = mesh) -> np.ndarray:
            mesh.cache.clear()
            return smoothed_normals(mesh, num_scales, sigma0_rel, method=method, dtype=np.float64)

        row: dict[str, Any] = {
            "mesh": mesh.name,
            "vertices": mesh.num_vertices,
            "num_scales": num_scales,
            "sigma0_rel": sigma0_rel,
        }
        row["incremental_ms"] = _time(lambda: once("incremental"), repeats)
        if mesh.num_vertices <= 60_000:
            row["direct_ms"] = _time(lambda: once("direct"), 1)
            a = once("incremental").reshape(-1, num_scales + 1, 3)
            b = once("direct").reshape(-1, num_scales + 1, 3)
            ang = np.degrees(np.arccos(np.clip((a * b).sum(-1), -1, 1)))
            row["mean_angle_deg_per_scale"] = [round(float(x), 3) for x in ang.mean(0)]
        rows.append(row)
    return {"benchmark": "smoothed_normals", "quick": quick, "rows": rows, "machine": machine_info()}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="an icosphere, one repeat")
    p.add_argument("--scales", type=int, default=4, help="number of scales b (default: %(default)s)")
    p.add_argument("--sigma0-rel", type=float, default=1.0, help="sigma_0 in mean edge lengths")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--mesh", type=Path, default=ARMADILLO)
    a = p.parse_args()
    print(json.dumps(run(a.quick, a.scales, a.sigma0_rel, a.repeats, a.mesh), indent=2))


if __name__ == "__main__":
    main()
