"""Training benchmarks: U-Net throughput (float32 / bfloat16), the rendered-data pipeline, fit_arm round trip.

``python -m benchmarks.bench_train [--quick]`` prints and returns a dict;
:mod:`benchmarks.run` adds it as the ``train`` row group.

- ``throughput``: images per second of one training step (forward + backward
  + AdamW) of the example's U-Net (489k parameters) at 256^2, batch 8, in
  float32 and under bfloat16 autocast, and the bfloat16 output's deviation
  from float32 (max and mean absolute, relative to the output's range).
- ``pipeline``: views per second of :class:`torch_arelief.train.RenderedViews`
  (G-buffer + cel target per view) through a DataLoader with 0, 1, 2 workers.
- ``fit_arm``: the issue's round trip (painted ARM from a constant start,
  several views of the built-in scene and real meshes; held-out views and a
  held-out mesh), PSNR on the foreground and covered-texel error.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any

import torch

from .harness import interleaved_ms

__all__ = ["throughput", "pipeline", "fit_round_trip", "bench_train"]

MESHES = Path(os.environ.get("ARELIEF_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"))


def throughput(size: int = 256, batch: int = 8, repeats: int = 5) -> dict[str, Any]:
    from torch_arelief.train.models import UNet

    torch.manual_seed(0)
    out: dict[str, Any] = {"size": size, "batch": batch}
    x = torch.randn(batch, 5, size, size)
    y = torch.rand(batch, 1, size, size)
    nets = {}
    for name, dt in (("float32", None), ("bfloat16", torch.bfloat16)):
        torch.manual_seed(0)
        net = UNet(5, 1, 16)
        opt = torch.optim.AdamW(net.parameters(), lr=1e-3)

        def step(net: Any = net, opt: Any = opt, dt: Any = dt) -> None:
            opt.zero_grad()
            with torch.autocast("cpu", dtype=dt or torch.bfloat16, enabled=dt is not None):
                loss = (net(x).float() - y).abs().mean()
            loss.backward()
            opt.step()

        nets[name] = step
    ms = interleaved_ms(nets, repeats=repeats, warmup=1)
    for name, v in ms.items():
        out[f"{name}_ms"] = v
        out[f"{name}_images_per_s"] = batch / (v / 1e3)
    out["bf16_speedup"] = ms["float32"] / ms["bfloat16"]
    torch.manual_seed(0)
    net = UNet(5, 1, 16).eval()
    with torch.no_grad():
        ref = net(x)
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = net(x).float()
    rng = float(ref.max() - ref.min())
    out["bf16_max_abs_err_rel_range"] = float((low - ref).abs().max()) / rng
    out["bf16_mean_abs_err_rel_range"] = float((low - ref).abs().mean()) / rng
    return out


def pipeline(size: int = 128, views: int = 16, workers: tuple[int, ...] = (0, 1, 2)) -> dict[str, Any]:
    """Views per second through a DataLoader (GL rendering + cel target), workers spawned."""
    from torch_arelief.styles.cel import CelShading
    from torch_arelief.train.data import RenderedViews, StyleTarget

    src = [MESHES / "bunny.obj", None] if (MESHES / "bunny.obj").is_file() else [None]
    out: dict[str, Any] = {"size": size, "views": views, "meshes": [str(s) if s else "builtin" for s in src]}
    ds = RenderedViews(src, size, length=views * 4, seed=0, target=StyleTarget(CelShading())).prepare()
    for w in workers:
        loader = torch.utils.data.DataLoader(
            ds, batch_size=4, num_workers=w, shuffle=False, multiprocessing_context="spawn" if w else None
        )
        it = iter(loader)
        next(it)  # start-up (spawn, context, mesh upload) not counted
        t0 = time.perf_counter()
        n = 0
        for _ in range(views // 4):
            n += len(next(it)["index"])
        out[f"workers_{w}_views_per_s"] = n / (time.perf_counter() - t0)
        del it, loader
    return out


def fit_round_trip(
    size: int = 128,
    views: int = 24,
    steps: int = 400,
    arm_size: int = 64,
    styles: tuple[str, ...] = ("cel", "xtoon", "counter"),
) -> dict[str, Any]:
    """The issue's round trip. Full size: 128^2, 24 views of each of three meshes (72), 400 steps."""
    import math

    from torch_arelief import ARM, Camera, GLRasterizer, builtin_scene, load_mesh, principal_curvatures
    from torch_arelief.pipeline import build_shader
    from torch_arelief.train import fit as FIT

    names = [n for n in ("bunny", "spot") if (MESHES / f"{n}.obj").is_file()]
    meshes = {"builtin": builtin_scene()} | {n: load_mesh(MESHES / f"{n}.obj") for n in names}
    held_name = "fandisk" if (MESHES / "fandisk.obj").is_file() else None
    true = ARM.preset("relief", arm_size).paint((0.5, 0.0), 0.3, 0.2).paint((-0.4, -0.6), 0.3, 0.9)
    true = true.paint((0.3, -0.5), 0.25, 0.6)
    t = true.texture
    true = ARM(torch.where(FIT._upper(arm_size, "cpu"), FIT._mirror(t), t))
    k = max(1, views)
    golden = (3 - math.sqrt(5)) * 180.0
    train_cams = [(i * golden % 360.0, 20.0 + 50.0 * ((i * 0.618) % 1.0)) for i in range(k)]
    held_cams = [((i + 0.5) * golden % 360.0, 30.0 + 30.0 * ((i * 0.383) % 1.0)) for i in range(4)]
    res: dict[str, Any] = {
        "size": size,
        "views_per_mesh": k,
        "meshes": list(meshes),
        "steps": steps,
        "arm_size": arm_size,
        "held_out_mesh": held_name,
    }
    with GLRasterizer(size) as r:
        gtr = [
            r(m, [Camera.fit(m, yaw=y, pitch=p) for y, p in train_cams], curvature=principal_curvatures(m))
            for m in meshes.values()
        ]
        ghv = [
            r(m, [Camera.fit(m, yaw=y, pitch=p) for y, p in held_cams], curvature=principal_curvatures(m))
            for m in meshes.values()
        ]
        ghm = []
        if held_name:
            hm = load_mesh(MESHES / f"{held_name}.obj")
            ghm = [r(hm, [Camera.fit(hm, yaw=y, pitch=p) for y, p in held_cams], curvature=principal_curvatures(hm))]
    for style in styles:
        kw = {"temperature": 0.1} if style == "counter" else {}
        sh = build_shader(style, arm=true, **kw)
        if style == "counter":
            # fit_arm's named "counter" is the paper's per-pixel formula; the module's default
            # de-speckles (smoothing = 1.5 sigma), a different picture that no per-pixel fit matches.
            sh.smoothing = 0.0
        with torch.no_grad():
            ttr = [sh(g) for g in gtr]
        t0 = time.perf_counter()
        fit = FIT.fit_arm(gtr, ttr, style=style, steps=steps, size=arm_size, progress=False)
        row: dict[str, Any] = {
            "seconds": time.perf_counter() - t0,
            "train_psnr_min": min(fit.psnr),
            "train_psnr_mean": sum(fit.psnr) / len(fit.psnr),
        }
        fitted = build_shader(style, arm=fit.arm, **kw)
        if style == "counter":
            fitted.smoothing = 0.0
        with torch.no_grad():
            hv = torch.cat([FIT.foreground_psnr(fitted(g), sh(g), g.mask) for g in ghv])
            row["held_views_psnr_min"] = float(hv.min())
            if ghm:
                hm_ = torch.cat([FIT.foreground_psnr(fitted(g), sh(g), g.mask) for g in ghm])
                row["held_mesh_psnr_min"] = float(hm_.min())
        err = (fit.arm.texture - true.texture).abs()[0][fit.coverage]
        row["covered_texels"] = int(fit.coverage.sum())
        row["covered_mae"] = float(err.mean())
        res[style] = row
    return res


def bench_train(quick: bool = False, repeats: int = 5) -> dict[str, Any]:
    if quick:
        return {
            "throughput": throughput(64, 4, repeats=2),
            "pipeline": pipeline(48, 8, (0, 1)),
            "fit_arm": fit_round_trip(48, 4, 100, 16, ("cel",)),
        }
    return {"throughput": throughput(256, 8, repeats), "pipeline": pipeline(128, 16), "fit_arm": fit_round_trip()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--part", choices=("throughput", "pipeline", "fit_arm"), default=None)
    ap.add_argument("--size", type=int, default=None)
    ap.add_argument("--steps", type=int, default=None)
    ap.add_argument("--views", type=int, default=None)
    ap.add_argument("--arm-size", type=int, default=None, help="fit_arm: texels per side (default 64)")
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: every core)")
    ap.add_argument("--styles", default=None, help="fit_arm: comma-separated styles (default cel,xtoon,counter)")
    args = ap.parse_args()
    import json

    from .harness import set_threads

    set_threads(args.threads)
    if args.part == "throughput":
        res: Any = throughput(args.size or 256, 8)
    elif args.part == "pipeline":
        res = pipeline(args.size or 128, args.views or 16)
    elif args.part == "fit_arm":
        styles = tuple(args.styles.split(",")) if args.styles else ("cel", "xtoon", "counter")
        res = fit_round_trip(args.size or 128, args.views or 24, args.steps or 400, args.arm_size or 64, styles)
    else:
        res = bench_train(args.quick)
    print(json.dumps(res, indent=2, default=str))


if __name__ == "__main__":
    main()
