"""Train a stylisation network: mesh-free G-buffer channels -> an Apparent Relief style.

A compact U-Net (in the spirit of Deep Shading, Nalbach et al. 2017) sees only
what any renderer gives: camera-space normals, depth (standardised per image)
and the mask; no curvature. Its target is an Apparent Relief style computed
with the *mesh* curvature (cel shading through the convexity ARM by default,
``L0`` fitted per view as ``arelief batch`` does: ``--scale``). The loss is
L1 + MSE + (1 - SSIM) on the foreground (``--ssim-weight``), the head linear
and clamped at evaluation.
It trains on random views of some meshes of ``../shared/meshes`` (or on what
``arelief batch --gbuffers`` wrote: ``--data DIR``) and is
evaluated on new views of those and on meshes held out by name, beside three
baselines on the same views: a constant image, the Lambert image (the input
shading), and the analytic mesh-free path (image-space curvature) where the
library has it.

One process::

    python examples/train_stylization.py --steps 1200 --size 128 --batch 8 --out runs/cel

Data-parallel (gloo on CPU, NCCL on CUDA; each rank renders its own shard of
every global batch, which must be divisible by the number of processes)::

    torchrun --nproc_per_node=2 examples/train_stylization.py --steps 1200 --batch 8 --out runs/cel2

Resume after an interruption (SIGKILL included) with the same command plus
``--resume``. Deterministic settings (bit-identical resume on CPU): this script
calls ``torch.use_deterministic_algorithms(True)`` and fixes the thread count
(``--threads``, default 2); resume with the same ``--threads`` and world size.

Writes ``OUT/checkpoint.pt``, ``OUT/log.csv``, ``OUT/loss.png``,
``OUT/before_after.png`` (held-out meshes: Lambert input | network before
training | after | target), ``OUT/results.json``; prints the held-out PSNR and
SSIM (foreground only).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

DEFAULT_MESHES = Path(os.environ.get("ARELIEF_MESHES", ROOT.parent / "shared" / "meshes"))
DEFAULT_TRAIN = "bunny,armadillo,spot,fandisk,builtin"
DEFAULT_HELD_OUT = "lucy,ogre/bs_rest"
STYLES = ("cel", "descriptor", "xtoon", "counter")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--steps", type=int, default=1200, help="optimiser steps (default %(default)s)")
    p.add_argument("--size", type=int, default=128, help="image size in pixels, a multiple of 8 (default %(default)s)")
    p.add_argument(
        "--batch", type=int, default=8, help="global batch, divisible by the world size (default %(default)s)"
    )
    p.add_argument("--style", choices=STYLES, default="cel", help="target style (default %(default)s)")
    p.add_argument("--out", default="runs/stylization", help="output folder (default %(default)s)")
    p.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    p.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default %(default)s)")
    p.add_argument(
        "--scale",
        default="fit",
        help="the target's curvedness normalisation L0: 'fit' (per view, as 'arelief batch' does; "
        "default) or a number (the library's fixed default is 0.05)",
    )
    p.add_argument("--lr", type=float, default=3e-3)
    p.add_argument(
        "--ssim-weight",
        type=float,
        default=1.0,
        help="weight of the (1 - foreground SSIM) loss term (0: L1 + MSE only; default %(default)s)",
    )
    p.add_argument("--width", type=int, default=16, help="U-Net first-level channels (16: 489k parameters)")
    p.add_argument("--workers", type=int, default=1, help="DataLoader workers per process (each its own GL context)")
    p.add_argument("--amp", choices=("bf16", "fp16"), default=None, help="mixed precision autocast")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2, help="torch threads per process (fixed for determinism)")
    p.add_argument("--meshes", default=str(DEFAULT_MESHES), help="folder of meshes (default %(default)s)")
    p.add_argument("--train", default=DEFAULT_TRAIN, help="training meshes by name ('builtin': the built-in scene)")
    p.add_argument("--held-out", default=DEFAULT_HELD_OUT, help="held-out meshes by name")
    p.add_argument("--eval-views", type=int, default=16, help="views per evaluation set (default %(default)s)")
    p.add_argument("--checkpoint-every", type=int, default=50)
    p.add_argument(
        "--eval-only",
        action="store_true",
        help="evaluate OUT/checkpoint.pt (of this config, at whatever step it holds) and exit",
    )
    p.add_argument(
        "--data",
        default=None,
        metavar="DIR",
        help="train on what 'arelief batch --gbuffers -o DIR' wrote (its G-buffers and its --style "
        "pictures) instead of rendering views; the held-out views are new renders of its meshes",
    )
    p.add_argument(
        "--pool",
        type=int,
        default=384,
        help="train on a fixed pool of this many views, each rendered once (0: new views every step; "
        "default %(default)s)",
    )
    return p.parse_args(argv)


def mesh_sources(names: str, folder: Path) -> list[Any]:
    """Names -> paths (``None`` for the built-in scene)."""
    from torch_arelief.errors import ParameterError

    out: list[Any] = []
    for name in [n.strip() for n in names.split(",") if n.strip()]:
        if name == "builtin":
            out.append(None)
            continue
        hits = [folder / f"{name}{ext}" for ext in ("", ".obj", ".ply", ".stl", ".off")]
        path = next((h for h in hits if h.is_file()), None)
        if path is None:
            raise ParameterError(f"mesh {name!r}: not found in {folder} (tried {[h.name for h in hits]})")
        out.append(path)
    if not out:
        raise ParameterError(f"expected at least one mesh name, got {names!r}")
    return out


def target_style(style: str, scale: str = "fit") -> Any:
    """The target maker: ``style`` over white, ``L0`` fitted per view (``"fit"``) or fixed (a number).

    Fitted by default, as ``arelief batch`` does without ``--scale``: at the
    library's fixed ``L0 = 0.05`` the scans' curvedness saturates ``tanh(L / L0)``
    almost everywhere, so their convexity pictures are black with sub-pixel
    white cracks, decided by the per-vertex ``D`` below the image's resolution
    (:func:`~torch_arelief.relief.auto_scale` exists for them).
    """
    from torch_arelief.errors import ParameterError
    from torch_arelief.pipeline import build_shader
    from torch_arelief.train import StyleTarget

    if scale == "fit":
        return StyleTarget(build_shader(style, background=1.0), fit_scale=True)
    try:
        value = float(scale)
    except ValueError:
        raise ParameterError(f"--scale: expected 'fit' or a number > 0, got {scale!r}") from None
    return StyleTarget(build_shader(style, scale=value, background=1.0))


def make_loss(ssim_weight: float = 1.0, bg: float = 1.0) -> Any:
    """Per-item L1 + MSE + ``ssim_weight * (1 - SSIM)`` over the foreground, averaged over the batch.

    A mean of per-item terms, so DDP's gradient average over equal slices is
    exact. The SSIM term is the evaluation's own foreground SSIM (the prediction
    composited over the background as at evaluation): L1 + MSE alone settle on
    grey where the target's black/white is uncertain, which SSIM, comparing
    local contrast and structure, scores low.
    """
    from torch_arelief.compose import composite
    from torch_arelief.train.data import mesh_free_inputs
    from torch_arelief.train.metrics import foreground_ssim

    def loss_fn(model: torch.nn.Module, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        x = mesh_free_inputs(batch["normal"], batch["depth"], batch["mask"])
        pred = model(x).float()
        m = batch["mask"]
        d = (pred - batch["target"]) * m
        per_item = (d.abs() + d * d).sum(dim=(1, 2, 3)) / (m.sum(dim=(1, 2, 3)) * pred.shape[1]).clamp_min(1.0)
        if ssim_weight:
            per_item = per_item + ssim_weight * (1.0 - foreground_ssim(composite(pred, m, bg), batch["target"], m))
        return per_item.mean()

    return loss_fn


def batch_data(args: argparse.Namespace, out_channels: int) -> tuple[Any, Any, list[Any]]:
    """``--data DIR``: the batch's items, a target maker like the batch's, its meshes (for new views).

    The targets are the batch's own pictures of ``--style``. Evaluation renders
    new views, so its targets are computed the way the batch computed its own:
    the same curvedness scale (fitted per view unless the batch fixed one) and
    sigma; a batch rendered with another ARM or background is refused, since
    the evaluation could not reproduce its pictures.
    """
    from torch_arelief.errors import ParameterError
    from torch_arelief.pipeline import DEFAULT_ARMS, build_shader
    from torch_arelief.train import BatchViews, StyleTarget

    ds = BatchViews(args.data, args.style, channels=out_channels)
    h, w = ds[0]["mask"].shape[-2:]
    if (h, w) != (args.size, args.size):
        raise ParameterError(f"--data: the batch's images are {w}x{h}, expected --size {args.size} (square)")
    rec = ds.batch.records[0]["styles"][args.style]
    settings = json.loads((Path(args.data) / "batch.json").read_text(encoding="utf-8"))["settings"]
    arm = (settings.get("arms") or {}).get(args.style)
    if arm not in (None, "default", DEFAULT_ARMS[args.style]) or settings.get("background", 1.0) not in (
        1.0,
        [1.0, 1.0, 1.0],
    ):
        raise ParameterError(
            f"--data: the batch used arm={arm!r}, background={settings.get('background')!r}; "
            f"the example's targets use the {DEFAULT_ARMS[args.style]!r} ARM over white (1.0)"
        )
    fitted = bool(rec.get("scale_fitted"))
    style = build_shader(args.style, sigma=rec.get("sigma"), scale=None if fitted else rec["scale"], background=1.0)
    return ds, StyleTarget(style, fit_scale=fitted), [Path(p) for p in ds.sources]


def collect(ds: Any, n: int) -> dict[str, torch.Tensor]:
    items = [ds[i] for i in range(n)]
    return {
        k: torch.stack([it[k] for it in items])
        if isinstance(items[0][k], torch.Tensor)
        else torch.tensor([it[k] for it in items])
        for k in items[0]
    }


def analytic_mesh_free(target: Any, batch: dict[str, torch.Tensor]) -> torch.Tensor | str:
    """The style with D from image-space curvature (issue 11's path), or why it is not available."""
    try:
        from torch_arelief.image import image_convexity  # type: ignore[attr-defined]
    except ImportError as exc:
        return f"not available ({exc})"
    from torch_arelief import GBuffer

    try:
        d = image_convexity(batch["normal"], batch["mask"])
        if isinstance(d, tuple):
            d = d[0]
        g = GBuffer.from_tensors(
            batch["normal"], convexity=d.to(batch["normal"].dtype), mask=batch["mask"], depth=batch["depth"]
        )
        with torch.no_grad():
            return torch.cat([target(g[i], batch["light"][i]) for i in range(g.batch_size)])
    except Exception as exc:  # noqa: BLE001 - report, never crash the evaluation on a foreign API
        return f"not available ({type(exc).__name__}: {exc})"


def evaluate(
    model: torch.nn.Module, batch: dict[str, torch.Tensor], target: Any, constant: torch.Tensor, device: torch.device
) -> tuple[dict[str, Any], torch.Tensor]:
    from torch_arelief.compose import composite
    from torch_arelief.styles.lambert import lambert_shading
    from torch_arelief.train.data import mesh_free_inputs
    from torch_arelief.train.metrics import foreground_psnr, foreground_ssim

    m, t = batch["mask"], batch["target"]
    model.eval()
    with torch.no_grad():
        x = mesh_free_inputs(batch["normal"], batch["depth"], m).to(device)
        net = composite(model(x).float().clamp(0, 1).cpu(), m, 1.0)
    lam = torch.cat(
        [
            lambert_shading(batch["normal"][i : i + 1], m[i : i + 1], batch["light"][i], ambient=0.1)
            for i in range(len(m))
        ]
    )
    if t.shape[1] != lam.shape[1]:
        lam = lam.expand(-1, t.shape[1], -1, -1)
    const = composite(constant.view(1, -1, 1, 1).expand_as(t).contiguous(), m, 1.0)
    rows: dict[str, Any] = {}
    cands: dict[str, Any] = {
        "network": net,
        "constant": const,
        "lambert": lam,
        "analytic mesh-free": analytic_mesh_free(target, batch),
    }
    for name, img in cands.items():
        if isinstance(img, str):
            rows[name] = img
            continue
        rows[name] = {
            "psnr": float(foreground_psnr(img, t, m).mean()),
            "ssim": float(foreground_ssim(img, t, m).mean()),
        }
    return rows, net


def loss_plot(history: list[dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = [h["step"] for h in history]
    loss = [h["loss"] for h in history]
    fig, ax = plt.subplots(figsize=(4.5, 2.6), dpi=100)
    ax.plot(steps, loss, lw=0.6, alpha=0.5, label="per step")
    k = max(1, len(loss) // 30)
    if len(loss) > k:
        smooth = [sum(loss[max(0, i - k) : i + 1]) / len(loss[max(0, i - k) : i + 1]) for i in range(len(loss))]
        ax.plot(steps, smooth, lw=1.5, label=f"mean of {k + 1}")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("L1 + MSE + (1 - SSIM), fg")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def picture_grid(columns: list[torch.Tensor], path: Path, n: int = 3) -> None:
    """Rows = views, columns = the given ``(B, C, H, W)`` images (grey expanded to RGB)."""
    from torch_arelief.imageio import save_image

    cols = [c[:n].expand(-1, 3, -1, -1) if c.shape[1] == 1 else c[:n, :3] for c in columns]
    rows = [torch.cat([c[i] for c in cols], dim=2) for i in range(min(n, len(cols[0])))]
    save_image(torch.cat(rows, dim=1).clamp(0, 1), path)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from torch_arelief.train import RenderedViews, UNet, init_distributed, train_model
    from torch_arelief.train.distributed import check_global_batch

    torch.set_num_threads(args.threads)
    torch.use_deterministic_algorithms(True)
    rank, world_size = init_distributed()
    check_global_batch(args.batch, world_size)
    if args.size % 8:
        raise SystemExit(f"--size: expected a multiple of 8 (the U-Net halves it 3 times), got {args.size}")
    out = Path(args.out)
    device = torch.device(args.device)
    folder = Path(args.meshes)
    train_src = mesh_sources(args.train, folder) if not args.data else []  # --data: the batch's meshes
    held_src = mesh_sources(args.held_out, folder)
    out_channels = 3 if args.style == "descriptor" else 1
    cache = out.parent / ".arelief-cache"
    if args.data:
        train_ds, target, train_src = batch_data(args, out_channels)
    else:
        target = target_style(args.style, args.scale)
        train_ds = RenderedViews(
            train_src,
            args.size,
            length=args.pool or max(64, args.steps * args.batch),
            seed=args.seed,
            target=target,
            cache_dir=cache,
            fixed=args.pool > 0,
        )
    if rank == 0:
        t0 = time.time()
        # curvature into the disk cache once, no GL in this process
        RenderedViews(train_src, args.size, cache_dir=cache).prepare()
        RenderedViews(held_src, args.size, cache_dir=cache).prepare()
        print(f"meshes ready in {time.time() - t0:.1f} s (curvature cached in {cache})", flush=True)
    if world_size > 1:
        torch.distributed.barrier()
    if not args.data:
        train_ds.prepare()

    torch.manual_seed(args.seed)
    model = UNet(5, out_channels, width=args.width)
    initial = {k: v.clone() for k, v in model.state_dict().items()}
    config = {
        "style": args.style,
        "size": args.size,
        "pool": args.pool,
        "width": args.width,
        "train": args.train,
        "held_out": args.held_out,
        "example": "train_stylization",
        "ssim_weight": args.ssim_weight,
        "scale": args.scale if not args.data else "batch",
        "data": str(Path(args.data).resolve()) if args.data else None,
    }
    if rank == 0:
        n_par = sum(p.numel() for p in model.parameters())
        print(
            f"U-Net {n_par / 1e3:.0f}k parameters; {world_size} process(es), global batch {args.batch}; "
            f"train {args.train}; held out {args.held_out}",
            flush=True,
        )
    if args.eval_only:
        from types import SimpleNamespace

        from torch_arelief.train.checkpoint import load_checkpoint
        from torch_arelief.train.loop import CHECKPOINT

        full = dict(
            config,
            steps=args.steps,
            batch_size=args.batch,
            lr=args.lr,
            seed=args.seed,
            amp=args.amp,
            weight_decay=0.0,
            shuffle=True,
        )
        ck = load_checkpoint(out / CHECKPOINT, full)
        model.load_state_dict(ck["model"])
        res = SimpleNamespace(model=model.to(device), history=ck["history"], step=ck["step"], resumed_from=ck["step"])
        evaluate_and_report(args, res, initial, target, train_src, held_src, cache, 0.0, device, world_size)
        return 0
    t0 = time.time()
    res = train_model(
        model,
        train_ds,
        make_loss(args.ssim_weight),
        steps=args.steps,
        batch_size=args.batch,
        lr=args.lr,
        out=out,
        config=config,
        seed=args.seed,
        resume=args.resume,
        checkpoint_every=args.checkpoint_every,
        num_workers=args.workers,
        device=device,
        amp=args.amp,
    )
    train_s = time.time() - t0
    if rank == 0:
        evaluate_and_report(args, res, initial, target, train_src, held_src, cache, train_s, device, world_size)
    if world_size > 1:
        torch.distributed.barrier()
        torch.distributed.destroy_process_group()
    return 0


def evaluate_and_report(
    args: argparse.Namespace,
    res: Any,
    initial: dict[str, torch.Tensor],
    target: Any,
    train_src: list[Any],
    held_src: list[Any],
    cache: Path,
    train_s: float,
    device: torch.device,
    world_size: int,
) -> None:
    from torch_arelief.train import RenderedViews, UNet

    out = Path(args.out)
    n = args.eval_views
    # Other seeds than training's: new views of the training meshes, and the held-out meshes.
    views = collect(
        RenderedViews(train_src, args.size, length=n, seed=args.seed + 1000, target=target, cache_dir=cache), n
    )
    meshes = collect(
        RenderedViews(held_src, args.size, length=n, seed=args.seed + 2000, target=target, cache_dir=cache), n
    )
    train_few = collect(
        RenderedViews(train_src, args.size, length=16, seed=args.seed, target=target, cache_dir=cache), 16
    )
    m = train_few["mask"]
    constant = (train_few["target"] * m).sum(dim=(0, 2, 3)) / m.sum().clamp_min(1)
    model = res.model
    results: dict[str, Any] = {
        "steps": res.step,
        "train_seconds_this_run": round(train_s, 1),
        "resumed_from": res.resumed_from,
        "world_size": world_size,
        "final_loss": res.history[-1]["loss"] if res.history else None,
        "data": str(Path(args.data).resolve()) if args.data else "rendered views",
    }
    results["held-out views"], net_v = evaluate(model, views, target, constant, device)
    results["held-out meshes"], net_m = evaluate(model, meshes, target, constant, device)
    before = UNet(5, model.out_channels, width=args.width)
    before.load_state_dict(initial)
    _, before_m = evaluate(before.to(device), meshes, target, constant, device)
    from torch_arelief.styles.lambert import lambert_shading

    lam = torch.cat(
        [lambert_shading(meshes["normal"][i : i + 1], meshes["mask"][i : i + 1], meshes["light"][i]) for i in range(n)]
    )
    picture_grid([lam, before_m, net_m, meshes["target"]], out / "before_after.png")
    picture_grid([views["target"], net_v], out / "held_out_views.png")
    loss_plot(res.history, out / "loss.png")
    (out / "results.json").write_text(json.dumps(results, indent=2))
    print(f"\n{'':24s}{'held-out views':>22s}{'held-out meshes':>22s}")
    print(f"{'':24s}{'PSNR dB':>11s}{'SSIM fg':>11s}{'PSNR dB':>11s}{'SSIM fg':>11s}")
    for name in ("network", "constant", "lambert", "analytic mesh-free"):
        cells = []
        for where in ("held-out views", "held-out meshes"):
            r = results[where][name]
            cells += [f"{r['psnr']:11.2f}", f"{r['ssim']:11.3f}"] if isinstance(r, dict) else [f"{'n/a':>11s}"] * 2
        print(f"{name:24s}" + "".join(cells))
    for where in ("held-out views", "held-out meshes"):
        r = results[where]["analytic mesh-free"]
        if isinstance(r, str):
            print(f"analytic mesh-free path on {where}: {r}")
    print(f"\nwrote {out}/loss.png, before_after.png, held_out_views.png, results.json, log.csv, checkpoint.pt")


if __name__ == "__main__":
    from torch_arelief.errors import AReliefError

    try:
        sys.exit(main())
    except AReliefError as exc:  # bad settings (a batch the world size does not divide, ...): no traceback
        print(f"train_stylization: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        sys.exit(2)
