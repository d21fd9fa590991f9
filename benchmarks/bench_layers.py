"""Benchmark rows for the descriptor layers: the fast layer, the naive kornia chain, the floor.

All rows run on the same synthetic G-buffer (a bumpy sphere filling the frame),
float32, batch 1, side by side in one process.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile
from typing import Any

import torch
import torch.nn.functional as F

from .harness import interleaved_ms, median_ms

__all__ = [
    "make_inputs",
    "naive_layer",
    "floor_pass",
    "layer_rows",
    "backward_rows",
    "lookup_rows",
    "descriptor_rows",
    "accuracy_rows",
    "compile_rows",
]


def make_inputs(size: int, dtype: torch.dtype = torch.float32) -> dict[str, torch.Tensor]:
    """A bumpy sphere: ``normal (1,3,H,W)``, ``convexity (1,2,H,W)``, ``mask (1,1,H,W)``."""
    t = torch.linspace(-1, 1, size, dtype=torch.float64)
    y, x = torch.meshgrid(t, t, indexing="ij")
    rr = x * x + y * y
    mask = (rr < 0.9).to(torch.float64)
    z = torch.sqrt((1 - rr).clamp_min(1e-3))
    bump = 0.03 * torch.sin(9 * x) * torch.cos(7 * y)  # detail at several scales
    zx = -x / z + 0.27 * torch.cos(9 * x) * torch.cos(7 * y)
    zy = y / z - 0.21 * torch.sin(9 * x) * torch.sin(7 * y)
    n = torch.stack([-zx, -zy, torch.ones_like(zx)])
    n = n / n.norm(dim=0, keepdim=True) * mask
    k = torch.stack([torch.ones_like(x), torch.cos(5 * x + bump)])
    k = torch.stack([torch.maximum(k[0], k[1]), torch.minimum(k[0], k[1])])
    conv = k / k.norm(dim=0, keepdim=True) * mask
    return {
        "normal": n[None].to(dtype).contiguous(),
        "convexity": conv[None].to(dtype).contiguous(),
        "mask": mask[None, None].to(dtype).contiguous(),
    }


def _texture(size: int = 256) -> torch.Tensor:
    from torch_arelief.arm import ARM

    return ARM.preset("convexity", size=size).texture


def naive_layer(
    normal: torch.Tensor,
    convexity: torch.Tensor,
    mask: torch.Tensor,
    sigma: float,
    texture: torch.Tensor,
    scale: float = 0.05,
    background: float = 1.0,
) -> torch.Tensor:
    """The straightforward chain: kornia blur, kornia spatial gradient, descriptor, grid_sample, composite."""
    import kornia.filters as KF

    k = 2 * int(math.ceil(3 * sigma)) + 1
    blurred = KF.gaussian_blur2d(normal, (k, k), (sigma, sigma))
    grad = KF.spatial_gradient(blurred)  # (B, 3, 2, H, W)
    lval = grad.pow(2).sum(dim=(1, 2)).sqrt().unsqueeze(1) * (mask > 0).to(normal.dtype)
    s = convexity * torch.tanh(lval / scale)
    grid = torch.stack((s[:, 0], -s[:, 1]), dim=-1)
    r = F.grid_sample(texture[None], grid, mode="bilinear", padding_mode="border", align_corners=True)
    return r * mask + background * (1 - mask)


_FLOOR: Any = None


def floor_pass(normal: torch.Tensor, convexity: torch.Tensor, mask: torch.Tensor, out: torch.Tensor) -> None:
    """One elementwise pass reading normal, convexity and mask and writing one channel (memory-bound floor)."""
    global _FLOOR
    try:
        import numba
    except ImportError:
        torch.add(normal.sum(1, keepdim=True), convexity.sum(1, keepdim=True), out=out).mul_(mask)
        return
    if _FLOOR is None:

        @numba.njit(parallel=True, fastmath=True, cache=True)
        def _floor(n, c, m, o):  # pragma: no cover - numba
            H, W = n.shape[2], n.shape[3]
            for y in numba.prange(H):
                for x in range(W):
                    o[0, 0, y, x] = m[0, 0, y, x] * (
                        n[0, 0, y, x] + n[0, 1, y, x] + n[0, 2, y, x] + c[0, 0, y, x] + c[0, 1, y, x]
                    )

        _FLOOR = _floor
    _FLOOR(normal.numpy(), convexity.numpy(), mask.numpy(), out.numpy())


def _layer(sigma: float, backend: str = "auto", learnable: bool = False) -> torch.nn.Module:
    from torch_arelief.arm import ARM
    from torch_arelief.styles.cel import CelShading

    layer = CelShading(ARM(_texture(), learnable=learnable), sigma=sigma)
    layer.backend = backend
    return layer


def layer_rows(sizes: list[int], sigmas: list[float], repeats: int, naive: bool = True) -> list[dict[str, Any]]:
    """Per size and sigma: the fast layer, the reference-backend layer, the naive chain; per size: the floor.

    All rows of one size are timed in interleaved rounds (:func:`interleaved_ms`),
    so their ratios come from the same stretch of machine time; the floor and the
    fast layer are timed back to back as well (``warm_ms``: inputs still in cache
    from the previous identical call, the floor's most favourable case).
    """
    rows: list[dict[str, Any]] = []
    tex = _texture()
    for size in sizes:
        inp = make_inputs(size)
        n, c, m = inp["normal"], inp["convexity"], inp["mask"]
        out = torch.empty_like(m)
        fns: dict[str, Any] = {"floor": lambda: floor_pass(n, c, m, out)}
        counts: dict[str, int] = {}
        for sigma in sigmas:
            fast, ref = _layer(sigma), _layer(sigma, "reference")
            fns[f"fast{sigma}"] = lambda layer=fast: layer(n, c, m)
            fns[f"ref{sigma}"] = lambda layer=ref: layer(n, c, m)
            counts[f"ref{sigma}"] = max(1, repeats // 2)
            if naive:
                fns[f"naive{sigma}"] = lambda s=sigma: naive_layer(n, c, m, s, tex)
                counts[f"naive{sigma}"] = max(1, repeats // 2)
        with torch.no_grad():
            t = interleaved_ms(fns, repeats, warmup=1, counts=counts)
            # and back to back, caches warm from the previous identical call (the floor's best case)
            warm = {"floor": median_ms(fns["floor"], repeats + 4)}
            warm.update({s: median_ms(fns[f"fast{s}"], repeats) for s in sigmas})
        floor = t["floor"]
        rows.append(
            {"row": "floor (1 elementwise pass)", "size": size, "sigma": None, "ms": floor, "warm_ms": warm["floor"]}
        )
        for sigma in sigmas:
            t_fast, t_ref = t[f"fast{sigma}"], t[f"ref{sigma}"]
            row = {
                "row": "layer (ApparentRelief+CelShading, auto)",
                "size": size,
                "sigma": sigma,
                "ms": t_fast,
                "x_floor": t_fast / floor,
                "warm_ms": warm[sigma],
                "x_floor_warm": warm[sigma] / warm["floor"],
                "ref_backend_ms": t_ref,
                "speedup_vs_ref_backend": t_ref / t_fast,
            }
            if naive:
                row["naive_ms"] = t[f"naive{sigma}"]
                row["speedup_vs_naive"] = t[f"naive{sigma}"] / t_fast
            rows.append(row)
    return rows


def backward_rows(size: int, sigmas: list[float], repeats: int) -> list[dict[str, Any]]:
    """Forward + backward (gradients to the ARM texture and to the normals) against forward alone."""
    rows = []
    inp = make_inputs(size)
    c, m = inp["convexity"], inp["mask"]
    for sigma in sigmas:
        layer = _layer(sigma, learnable=True)
        n = inp["normal"].clone().requires_grad_()

        def fwd() -> None:  # the training forward: the same graph the backward runs through
            layer(n, c, m)

        def fwd_inference() -> None:  # no gradient wanted: the fused one-pass kernel
            with torch.no_grad():
                layer(n, c, m)

        def fwd_bwd() -> None:
            n.grad = None
            layer.arm.texture.grad = None
            layer(n, c, m).sum().backward()

        t = interleaved_ms({"f": fwd, "i": fwd_inference, "fb": fwd_bwd}, repeats)
        t_f, t_i, t_fb = t["f"], t["i"], t["fb"]
        ok = n.grad is not None and layer.arm.texture.grad is not None
        rows.append(
            {
                "row": "forward+backward (grad normal, ARM)",
                "size": size,
                "sigma": sigma,
                "ms": t_fb,
                "forward_ms": t_f,
                "x_forward": t_fb / t_f,
                "inference_forward_ms": t_i,
                "x_inference_forward": t_fb / t_i,
                "grads_present": ok,
            }
        )
    return rows


def lookup_rows(size: int, repeats: int) -> list[dict[str, Any]]:
    """The pieces after L: tanh + S, grid_sample ARM lookup, cel composite (their share of the layer)."""
    from torch_arelief.arm import arm_lookup
    from torch_arelief.relief import curvedness, normalize_curvedness
    from torch_arelief.styles.cel import cel_shading

    inp = make_inputs(size)
    n, c, m = inp["normal"], inp["convexity"], inp["mask"]
    tex = _texture()
    with torch.no_grad():
        lval = curvedness(n, m, 2.0)
        s = c * normalize_curvedness(lval)
        r = arm_lookup(s, tex)
        return [
            {
                "row": "curvedness only (fast)",
                "size": size,
                "sigma": 2.0,
                "ms": median_ms(lambda: curvedness(n, m, 2.0), repeats),
            },
            {
                "row": "tanh + S",
                "size": size,
                "sigma": None,
                "ms": median_ms(lambda: c * normalize_curvedness(lval), repeats),
            },
            {
                "row": "ARM lookup (grid_sample)",
                "size": size,
                "sigma": None,
                "ms": median_ms(lambda: arm_lookup(s, tex), repeats),
            },
            {"row": "cel composite", "size": size, "sigma": None, "ms": median_ms(lambda: cel_shading(r, m), repeats)},
        ]


def descriptor_rows(size: int, sigma: float, repeats: int) -> list[dict[str, Any]]:
    """The descriptor layer ``ApparentRelief`` (S itself) against the fused ``CelShading``, same rounds.

    Three rows timed in interleaved rounds on the same frame, no gradient: the
    fused cel layer, the fused descriptor layer, and the descriptor as it was
    composed before it had its own kernel (fast curvedness, then ``tanh`` and the
    product with ``D`` as torch ops).
    """
    from torch_arelief.relief import ApparentRelief, curvedness, normalize_curvedness

    inp = make_inputs(size)
    n, c, m = inp["normal"], inp["convexity"], inp["mask"]
    cel, desc = _layer(sigma), ApparentRelief(sigma)

    def composed() -> torch.Tensor:
        return c * normalize_curvedness(curvedness(n, m, sigma))

    with torch.no_grad():
        t = interleaved_ms({"cel": lambda: cel(n, c, m), "desc": lambda: desc(n, c, m), "composed": composed}, repeats)
    return [
        {"row": "CelShading (fused)", "size": size, "sigma": sigma, "ms": t["cel"]},
        {"row": "ApparentRelief (fused)", "size": size, "sigma": sigma, "ms": t["desc"], "x_cel": t["desc"] / t["cel"]},
        {
            "row": "ApparentRelief (composed: fast L + torch ops)",
            "size": size,
            "sigma": sigma,
            "ms": t["composed"],
            "x_cel": t["composed"] / t["cel"],
        },
    ]


def accuracy_rows(size: int, sigmas: list[float]) -> list[dict[str, Any]]:
    """max |L_fast - L_reference| / range(L_reference), float32."""
    from torch_arelief import _fast
    from torch_arelief.relief import curvedness, curvedness_reference

    inp = make_inputs(size)
    n, m = inp["normal"], inp["mask"]
    rows = []
    for sigma in sigmas:
        fast = curvedness(n, m, sigma, backend="auto")
        ref = curvedness_reference(n, m, sigma)
        err = float((fast - ref).abs().max()) / max(float(ref.max() - ref.min()), 1e-30)
        two = _fast.uses_two_level(math.ceil(3.0 * sigma), size, size)
        rows.append(
            {
                "row": "fast vs reference: max err / range(L)",
                "size": size,
                "sigma": sigma,
                "ms": None,
                "rel_err": err,
                "two_level": two,
            }
        )
    return rows


_COLD = (
    "import time, torch; t = time.perf_counter(); from torch_arelief import _fast; "
    "n = torch.zeros(1, 3, 8, 8); n[:, 2] = 1; m = torch.ones(1, 1, 8, 8); a = n.clone().requires_grad_(); "
    "_fast.curvedness_fast(a, m, 1.0, 3.0).sum().backward(); print(time.perf_counter() - t)"
)


def compile_rows() -> list[dict[str, Any]]:
    """numba compile time (float32 forward + backward) with an empty cache, then from the disk cache."""
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        for label in ("numba cold compile (empty cache)", "numba load from cache"):
            res = subprocess.run([sys.executable, "-c", _COLD], env=env, capture_output=True, text=True, check=False)
            if res.returncode != 0:
                raise RuntimeError(f"compile-time probe failed:\n{res.stderr[-2000:]}")
            rows.append({"row": label, "size": None, "sigma": None, "ms": float(res.stdout.split()[-1]) * 1e3})
    return rows
