"""Dynamic scenes: per-frame curvature, end-to-end animation speed, temporal coherence.

``python -m benchmarks.bench_dynamic [--quick] [--out FILE]`` prints three
tables and writes ``benchmarks/dynamic_results.json`` (atomically):

1. curvature per frame at 100k vertices (a jittered torus): the torch
   backend one frame at a time and amortised over a batch, against libigl's
   default (5-ring) on the same mesh, interleaved so the ratio is from one
   machine state;
2. an animation of a 100k-vertex blend shape (two tori) at 512^2 end to end:
   curvature, G-buffer, cel shading and MP4 encoding, as frames per second;
3. coherence on the shared meshes (bunny turntable and zoom, ogre blend):
   continuity slope, pops ratio and relative flicker per style, and for the
   turntable the relative flicker with per-frame curvature (the mesh rotated
   and its curvature recomputed every frame) over the static one (camera
   orbit, curvature once).

GPU figures are measured only where CUDA is present (``cuda`` keys).
Quick mode (small meshes, few frames) checks that it runs; its numbers mean
nothing about speed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .harness import interleaved_ms, machine_info, set_threads

__all__ = ["bench_dynamic", "main"]

OUT = Path(__file__).resolve().parent / "dynamic_results.json"
MESHES = Path(os.environ.get("ARELIEF_MESHES", Path(__file__).resolve().parents[1].parent / "shared" / "meshes"))
STYLES = ("lambert", "cel", "xtoon", "descriptor", "counter", "exaggerated")


def _torus(nu: int, nv: int, R: float = 1.0, r: float = 0.35, jitter: float = 0.3, seed: int = 0):
    rng = np.random.default_rng(seed)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    th = (i + jitter * rng.uniform(-0.5, 0.5, i.shape)) * 2 * np.pi / nu
    ph = (j + jitter * rng.uniform(-0.5, 0.5, j.shape)) * 2 * np.pi / nv
    v = np.stack([(R + r * np.cos(ph)) * np.cos(th), (R + r * np.cos(ph)) * np.sin(th), r * np.sin(ph)], -1)
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return v.reshape(-1, 3), f


# ------------------------------------------------------------------ curvature
def curvature_rows(quick: bool) -> dict[str, Any]:
    from torch_arelief.geometry.curvature import principal_curvatures
    from torch_arelief.geometry.dynamic_curvature import CurvatureOperator
    from torch_arelief.geometry.mesh import Mesh

    nu, nv = (200, 100) if quick else (400, 250)
    v, f = _torus(nu, nv)
    x1 = torch.tensor(v, dtype=torch.float32)
    batch = 4
    xb = x1.expand(batch, -1, -1).contiguous()
    t0 = time.perf_counter()
    op = CurvatureOperator(f, len(v))  # the default: libigl's 5-ring fit, numba on the CPU
    topo_ms = (time.perf_counter() - t0) * 1e3
    t0 = time.perf_counter()
    op(x1)  # numba's first call (its on-disk cache warm or cold)
    first_s = time.perf_counter() - t0
    one = CurvatureOperator(f, len(v), rings=1)
    ref = CurvatureOperator(f, len(v), backend="reference")  # the same fit in torch (the CUDA path)

    def igl() -> None:
        m = Mesh(v, f)  # a fresh mesh: no cache
        principal_curvatures(m)

    reps = 2 if quick else 5
    threads = torch.get_num_threads()
    few = max(1, reps // 2 + 1)
    ms = interleaved_ms(
        {
            "default": lambda: op(x1),
            "default_batch": lambda: op(xb),
            "one_ring": lambda: one(x1),
            "torch": lambda: ref(x1),
            "libigl": igl,
        },
        repeats=reps,
        warmup=1,
        counts={"libigl": few, "torch": few},
    )
    out = {
        "vertices": len(v),
        "topology_ms": topo_ms,
        "first_call_s": first_s,
        "threads": threads,
        "backend": op.resolved_backend,
        "rings": op.rings,
        "fit_width": op.fit_width,
        "default_ms": ms["default"],
        "default_batch_ms_per_frame": ms["default_batch"] / batch,
        "batch": batch,
        "one_ring_ms": ms["one_ring"],
        "torch_ms": ms["torch"],
        "libigl_ms": ms["libigl"],
        "speedup": ms["libigl"] / ms["default"],
        "speedup_batch": ms["libigl"] / (ms["default_batch"] / batch),
    }
    if torch.cuda.is_available():
        opc = CurvatureOperator(f, len(v), device="cuda")
        xc = xb.cuda()

        def cuda_run() -> None:
            opc(xc)
            torch.cuda.synchronize()

        out["cuda_batch_ms_per_frame"] = interleaved_ms({"c": cuda_run}, repeats=reps, warmup=2)["c"] / batch
    else:
        out["cuda_batch_ms_per_frame"] = "not measured (no CUDA device)"
    return out


# ---------------------------------------------------------------- end to end
def end_to_end(quick: bool) -> dict[str, Any]:
    from torch_arelief.animation import MeshSequence, keyframe_weights
    from torch_arelief.animation.render import Animator
    from torch_arelief.animation.video import VideoWriter

    nu, nv = (100, 50) if quick else (400, 250)
    va, f = _torus(nu, nv, R=1.0, r=0.35)
    vb, _ = _torus(nu, nv, R=1.2, r=0.5)
    frames, size = (4, 128) if quick else (24, 512)
    seq = MeshSequence.from_blend(va, [vb], keyframe_weights([[0.0], [1.0], [0.0]], frames), f, name="tori")
    with tempfile.TemporaryDirectory() as tmp, Animator("cel", (size, size)) as anim:
        cam = anim.default_camera(seq, pitch=35.0)
        # warm-up on this sequence's first batch: GL context, programs, the operator's
        # tables and its compiled code (the compile is timed apart)
        t0 = time.perf_counter()
        for i, _ in anim.frames(seq, cam):
            if i >= anim.batch - 1:
                break
        warm_s = time.perf_counter() - t0
        anim.timings = {k: 0.0 for k in anim.timings}
        t0 = time.perf_counter()
        enc = 0.0
        with VideoWriter(Path(tmp) / "a.mp4", fps=24) as w:
            for _, img in anim.frames(seq, cam):
                te = time.perf_counter()
                w.append(img)
                enc += time.perf_counter() - te
            te = time.perf_counter()
        enc += time.perf_counter() - te
        wall = time.perf_counter() - t0
    stages = {k: 1e3 * v / frames for k, v in anim.timings.items()}
    stages["encode"] = 1e3 * enc / frames
    return {
        "vertices": len(va),
        "size": size,
        "frames": frames,
        "fps": frames / wall,
        "warmup_s": warm_s,
        "compiled": bool(anim.curvature_kwargs.get("compile")),
        "ms_per_frame": 1e3 * wall / frames,
        "stage_ms_per_frame": stages,
        "cuda": "not measured (no CUDA device)" if not torch.cuda.is_available() else "see curvature cuda row",
    }


# ------------------------------------------------------------------ coherence
class _Shots:
    """G-buffers of a shot, shaded by every style with L0 fitted on the shot's first frame."""

    def __init__(self, size: int) -> None:
        from torch_arelief.render.rasterizer import GLRasterizer

        self.size = size
        self.rast = GLRasterizer((size, size))

    def gbuffers(self, seq: Any, cams: list, static: bool) -> Any:
        from torch_arelief.gbuffer import GBuffer

        if static:
            k = seq.curvatures([0])[0]
            parts = [self.rast(seq.base, cams[i : i + 8], curvature=k) for i in range(0, len(cams), 8)]
        else:
            k = seq.curvatures()
            parts = [
                self.rast.render_frames(seq.base, seq.frames[i : i + 8], cams[i : i + 8], curvature=k[i : i + 8])
                for i in range(0, len(cams), 8)
            ]
        return GBuffer(
            **{
                n: torch.cat([getattr(p, n) for p in parts])
                for n in ("normal", "convexity", "depth", "position", "mask")
            }
        )


def _shade_all(gb: Any, styles: tuple[str, ...], scale: float) -> dict[str, torch.Tensor]:
    from torch_arelief.gbuffer import GBuffer
    from torch_arelief.pipeline import build_shader

    out = {}
    n = gb.normal.shape[0]
    for style in styles:
        sh = build_shader(style, scale=scale, source="image")
        imgs = []
        with torch.no_grad():
            for i in range(0, n, 8):
                part = GBuffer(
                    normal=gb.normal[i : i + 8],
                    convexity=gb.convexity[i : i + 8],
                    depth=gb.depth[i : i + 8],
                    position=gb.position[i : i + 8],
                    mask=gb.mask[i : i + 8],
                )
                imgs.append(sh(part))
        out[style] = torch.cat(imgs)
    return out


def coherence(quick: bool) -> dict[str, Any]:
    from torch_arelief.animation import MeshSequence
    from torch_arelief.animation import coherence as co
    from torch_arelief.animation.render import Animator
    from torch_arelief.geometry.mesh import load_mesh
    from torch_arelief.relief import DEFAULT_SIGMA, auto_scale

    size = 96 if quick else 256
    n_even = 6 if quick else 16
    styles = ("lambert", "cel") if quick else STYLES
    if not (MESHES / "bunny.obj").exists():
        return {"status": f"not available: no meshes at {MESHES}"}
    shots = _Shots(size)
    bunny = load_mesh(MESHES / "bunny.obj")
    bseq = MeshSequence(bunny.vertices[None], bunny.faces, name="bunny")
    anim = Animator(size=(size, size))
    cam0 = anim.default_camera(bseq)
    ogre_files = [MESHES / "ogre" / n for n in ("bs_rest.obj", "bs_smile.obj", "bs_angry.obj")]
    ogre = MeshSequence.from_files(ogre_files)
    ocam = anim.default_camera(ogre, pitch=10.0)

    def ogre_seq(ts: list[float]) -> Any:
        w = np.stack([np.asarray(ts), np.zeros(len(ts))], 1)
        return MeshSequence.from_blend(ogre.frames[0], list(ogre.frames[1:]), w, ogre.faces, name="ogre")

    # Each shot: (parameters -> (sequence, cameras, static)), continuity origins and steps, the even path.
    # Origins spread evenly over each shot's range, 16 of them: a thresholded style's per-origin slope
    # scatters by about 0.2 (it counts the few hundred pixels that switch), so 4 origins leave a standard
    # error near 0.1; 16 bring it to about 0.05 (reported with every slope).
    n_orig = 2 if quick else 16
    i = np.arange(n_orig)
    shots_def = {
        "turntable (bunny)": (
            lambda ts: (bseq, [cam0.orbit(yaw=t) for t in ts], True),
            list(360.0 * i / n_orig),
            [0.25, 0.5, 1.0],
            list(np.arange(n_even) * 2.0),
        ),
        "zoom (bunny)": (
            lambda ts: (bseq, [cam0.orbit(distance=cam0.distance * float(np.exp(t))) for t in ts], True),
            list(-0.3 * i / max(n_orig - 1, 1)),
            [0.0025, 0.005, 0.01],
            list(-0.01 * np.arange(n_even)),
        ),
        "blend (ogre)": (
            lambda ts: (ogre_seq(ts), [ocam] * len(ts), False),
            list(0.96 * (i + 0.5) / n_orig),
            [0.01, 0.02, 0.04],
            list(0.2 + 0.02 * np.arange(n_even)),
        ),
    }
    table: dict[str, Any] = {}
    for shot, (make, origins, steps, even) in shots_def.items():
        seq0, cams0, static0 = make([even[0]])
        gb0 = shots.gbuffers(seq0, cams0, static0)
        scale = auto_scale(gb0.normal[:1], gb0.mask[:1], DEFAULT_SIGMA)  # L0 once per shot

        def render_all(ts: list[float]) -> dict[str, torch.Tensor]:
            seq, cams, static = make(ts)
            return _shade_all(shots.gbuffers(seq, cams, static), styles, scale)

        cont = render_all(co.continuity_parameters(origins, steps))
        ev = render_all(even)
        row = {}
        for style in styles:
            st = co.continuity_statistics(steps, co.step_differences(cont[style], len(origins), len(steps)))
            row[style] = {
                "slope": st.slope,
                "slope_stderr": st.stderr,
                "slope_per_origin": list(st.per_origin),
                "pops": co.pops_ratio(ev[style]),
                "flicker": co.relative_flicker(ev[style], ev["lambert"]),
            }
        table[shot] = row
    # Turntable with the mesh itself rotating and curvature recomputed every frame.
    rot = []
    ctr = cam0.target
    for t in shots_def["turntable (bunny)"][3]:
        a = np.radians(-t)
        up = cam0.up / np.linalg.norm(cam0.up)
        K = np.array([[0, -up[2], up[1]], [up[2], 0, -up[0]], [-up[1], up[0], 0]])
        Rm = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K
        rot.append((bunny.vertices - ctr) @ Rm.T + ctr)
    rseq = MeshSequence(np.stack(rot), bunny.faces)
    gb = shots.gbuffers(rseq, [cam0] * len(rot), False)
    seq0, cams0, _ = shots_def["turntable (bunny)"][0]([0.0])
    g0 = shots.gbuffers(seq0, cams0, True)
    scale = auto_scale(g0.normal, g0.mask, DEFAULT_SIGMA)
    dyn = _shade_all(gb, styles, scale)
    per_frame = {}
    for style in styles:
        fl_dyn = co.relative_flicker(dyn[style], dyn["lambert"])
        fl_static = table["turntable (bunny)"][style]["flicker"]
        per_frame[style] = {
            "flicker_per_frame_curvature": fl_dyn,
            "flicker_static": fl_static,
            "ratio": fl_dyn / fl_static,
        }
    shots.rast.release()
    anim.release()
    return {
        "size": size,
        "styles": list(styles),
        "table": table,
        "per_frame_curvature_vs_static": per_frame,
        "origins": {shot: [float(t) for t in d[1]] for shot, d in shots_def.items()},
        "steps": {shot: [float(h) for h in d[2]] for shot, d in shots_def.items()},
    }


PARTS = {"curvature": curvature_rows, "end_to_end": end_to_end, "coherence": coherence}


def bench_dynamic(
    quick: bool = False, repeats: int | None = None, out: Path | str | None = None, only: list[str] | None = None
) -> dict[str, Any]:
    """Every table (or ``only`` some, the others kept from ``out``), returned and written to ``out``."""
    set_threads()
    res: dict[str, Any] = {}
    if only and out is not None and Path(out).exists():
        res = json.loads(Path(out).read_text(encoding="utf-8"))
    res["quick"] = quick
    machines = res.get("machines", {})
    for name, fn in PARTS.items():
        if only and name not in only:
            continue
        machines[name] = machine_info()  # each part with the load it ran under
        res[name] = fn(quick)
    res["machines"] = machines
    res["machine"] = machine_info()
    c, e = res.get("curvature", {}), res.get("end_to_end", {})
    res["ms"] = c.get("default_ms")
    res["targets"] = []
    if c:
        res["targets"] += [
            {
                "target": "curvature ms/frame at 100k (default, one frame)",
                "value": c["default_ms"],
                "op": "<=",
                "limit": 80,
            },
            {"target": "curvature speedup vs libigl's default", "value": c["speedup"], "op": ">=", "limit": 15},
        ]
    if e:
        res["targets"].append(
            {"target": "end-to-end fps, 100k blend at 512^2", "value": e["fps"], "op": ">=", "limit": 5}
        )
    coh = res.get("coherence", {})
    if "table" in coh:
        cells = [(shot, st, v) for shot, row in coh["table"].items() for st, v in row.items()]
        worst = min(cells, key=lambda c: c[2]["slope"])
        res["targets"] += [
            {
                "target": f"continuity slope, every shot and style (lowest: {worst[1]}, {worst[0]})",
                "value": worst[2]["slope"],
                "op": ">=",
                "limit": 0.85,
            },
            {
                "target": "pops ratio, every shot and style",
                "value": max(c[2]["pops"] for c in cells),
                "op": "<=",
                "limit": 3,
            },
            {
                "target": "per-frame / static curvature flicker, largest deviation from 1",
                "value": max(abs(v["ratio"] - 1) for v in coh["per_frame_curvature_vs_static"].values()),
                "op": "<=",
                "limit": 0.1,
            },
        ]
    for t in res["targets"]:
        t["pass"] = t["value"] <= t["limit"] if t["op"] == "<=" else t["value"] >= t["limit"]
    if out is not None:
        out = Path(out)
        tmp = out.with_name(out.name + ".partial")
        tmp.write_text(json.dumps(res, indent=2, default=str) + "\n", encoding="utf-8")
        os.replace(tmp, out)
    return res


def _print(res: dict[str, Any]) -> None:
    c, e = res.get("curvature"), res.get("end_to_end")
    if c:
        print(
            f"curvature, {c['vertices']} vertices, {c['rings']}-ring ({c['backend']}): {c['default_ms']:.1f} ms/frame, "
            f"batched {c['default_batch_ms_per_frame']:.1f} ms/frame (x{c['batch']}), libigl {c['libigl_ms']:.0f} ms "
            f"-> {c['speedup']:.1f}x / {c['speedup_batch']:.1f}x; one ring {c['one_ring_ms']:.1f} ms; same fit in "
            f"torch {c['torch_ms']:.0f} ms; topology once {c['topology_ms']:.0f} ms, first call "
            f"{c['first_call_s']:.1f} s; cuda: {c['cuda_batch_ms_per_frame']}"
        )
    if e:
        print(
            f"end to end, {e['vertices']} vertices at {e['size']}^2: {e['fps']:.2f} fps "
            f"({', '.join(f'{k} {v:.0f} ms' for k, v in e['stage_ms_per_frame'].items())})"
        )
    coh = res.get("coherence", {})
    if "table" in coh:
        print(f"coherence at {coh['size']}^2: slope / pops / flicker vs Lambert")
        for shot, row in coh["table"].items():
            print(
                "  "
                + shot
                + ": "
                + "; ".join(
                    f"{s} {v['slope']:.2f}+-{v['slope_stderr']:.2f}/{v['pops']:.2f}/{v['flicker']:.2f}"
                    for s, v in row.items()
                )
            )
        print(
            "  turntable, per-frame curvature / static flicker: "
            + "; ".join(f"{s} {v['ratio']:.3f}" for s, v in coh["per_frame_curvature_vs_static"].items())
        )
    else:
        print(f"coherence: {coh.get('status')}")
    for t in res["targets"]:
        print(f"  target {t['target']}: {t['value']:.2f} {t['op']} {t['limit']}: {'pass' if t['pass'] else 'FAIL'}")


def markdown(res: dict[str, Any]) -> str:
    """The coherence table of the README (slope / pops / flicker per shot and style)."""
    coh = res["coherence"]
    styles = coh["styles"]
    lines = ["| shot | " + " | ".join(styles) + " |", "|---|" + "---|" * len(styles)]
    for shot, row in coh["table"].items():
        lines.append(
            f"| {shot} | "
            + " | ".join(
                f"{row[s]['slope']:.2f} ± {row[s]['slope_stderr']:.2f} / {row[s]['pops']:.2f} / {row[s]['flicker']:.2f}"
                for s in styles
            )
            + " |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", default=str(OUT))
    ap.add_argument(
        "--only", default=None, help=f"comma-separated parts out of {sorted(PARTS)} (others kept from --out)"
    )
    args = ap.parse_args(argv)
    _print(bench_dynamic(args.quick, out=args.out, only=args.only.split(",") if args.only else None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
