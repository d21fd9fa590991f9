"""The numba kernel of the image-space shape operator: the same arithmetic as
:func:`torch_arelief.image.curvature._core` in one pass over the pixels, for
inference on CPU (no autograd). Tested equal to the torch ops up to rounding.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

try:  # numba is the optional ``fast`` extra
    import numba as nb

    NUMBA_AVAILABLE = True
except ImportError:  # pragma: no cover
    nb = None  # type: ignore[assignment]
    NUMBA_AVAILABLE = False

__all__ = ["NUMBA_AVAILABLE", "fast_applicable", "core_fast"]


def fast_applicable(*tensors: torch.Tensor | None) -> bool:
    """Whether the kernel may run: numba present, plain CPU float32/64 tensors, no gradient, not tracing."""
    if not NUMBA_AVAILABLE:
        return False
    if torch.jit.is_tracing() or torch.compiler.is_compiling() or torch.compiler.is_exporting():
        return False
    for t in tensors:
        if t is None:
            continue
        if type(t) is not torch.Tensor or t.device.type != "cpu" or t.dtype not in (torch.float32, torch.float64):
            return False
        if torch.is_grad_enabled() and t.requires_grad:
            return False
    return True


if NUMBA_AVAILABLE:
    # Module-level kernels, so numba's on-disk cache (cache=True) keeps them across processes.
    _njit_inline = nb.njit(inline="always", cache=True, nogil=True)
    _njit_parallel = nb.njit(parallel=True, cache=True, nogil=True, error_model="numpy")
else:  # pragma: no cover
    def _njit_inline(f: Any) -> Any:
        return f

    _njit_parallel = _njit_inline


@_njit_inline
def diff(xn, xp, x, okn, okp):  # pragma: no cover - jitted
    # central where both neighbours qualify, one-sided where one does (as _diff in torch)
    if okn and okp:
        return 0.5 * (xn - xp)
    if okn:
        return xn - x
    return x - xp

@_njit_parallel
def k_shape(n, mask, depth, has_depth, a, b, ex, grazing, jump, tol, out_k, out_ok, stats):  # pragma: no cover
    B, _, H, W = n.shape
    rel = np.zeros((B, H, W), np.bool_)
    # per row: [normals off unit length, worst deviation, depth NaN / negative, foreground depth 0 / inf]
    row = np.zeros((B * H, 4))
    for t in nb.prange(B * H):
        bi, i = t // H, t % H
        for j in range(W):
            if has_depth:
                dd = depth[bi, 0, i, j]
                if not dd >= 0.0:
                    row[t, 2] += 1.0
            if not mask[bi, 0, i, j] > 0.5:
                continue
            nx, ny, nz = n[bi, 0, i, j], n[bi, 1, i, j], n[bi, 2, i, j]
            sq = nx * nx + ny * ny + nz * nz
            if not np.isfinite(sq):
                continue
            nl = np.sqrt(sq)
            dev = abs(nl - 1.0)
            if dev > tol:
                row[t, 0] += 1.0
                if dev > row[t, 1]:
                    row[t, 1] = dev
            if has_depth:
                dd = depth[bi, 0, i, j]
                if not (dd > 0.0 and np.isfinite(dd)):
                    row[t, 3] += 1.0
            ndr = nx * a[j] + ny * b[i] - nz
            rl = np.sqrt(a[j] * a[j] + b[i] * b[i] + 1.0)
            rel[bi, i, j] = (-ndr >= grazing * rl * nl) and (nl > 1e-12)
    for c in range(4):
        stats[c] = row[:, c].max() if c == 1 else row[:, c].sum()
    for t in nb.prange(B * H):
        bi, i = t // H, t % H
        for j in range(W):
            out_k[bi, 0, i, j] = 0.0
            out_k[bi, 1, i, j] = 0.0
            out_ok[bi, 0, i, j] = False
            if not rel[bi, i, j]:
                continue
            d0 = depth[bi, 0, i, j] if has_depth else 1.0
            okr = j + 1 < W and rel[bi, i, j + 1]
            okl = j >= 1 and rel[bi, i, j - 1]
            okd = i + 1 < H and rel[bi, i + 1, j]
            okt = i >= 1 and rel[bi, i - 1, j]
            if has_depth:
                if okr:
                    dq = depth[bi, 0, i, j + 1]
                    okr = abs(dq - d0) <= jump * min(d0, dq)
                if okl:
                    dq = depth[bi, 0, i, j - 1]
                    okl = abs(dq - d0) <= jump * min(d0, dq)
                if okd:
                    dq = depth[bi, 0, i + 1, j]
                    okd = abs(dq - d0) <= jump * min(d0, dq)
                if okt:
                    dq = depth[bi, 0, i - 1, j]
                    okt = abs(dq - d0) <= jump * min(d0, dq)
            if not ((okr or okl) and (okd or okt)):
                continue
            nu0 = diff(n[bi, 0, i, j + 1] if okr else 0.0, n[bi, 0, i, j - 1] if okl else 0.0, n[bi, 0, i, j], okr, okl)
            nu1 = diff(n[bi, 1, i, j + 1] if okr else 0.0, n[bi, 1, i, j - 1] if okl else 0.0, n[bi, 1, i, j], okr, okl)
            nu2 = diff(n[bi, 2, i, j + 1] if okr else 0.0, n[bi, 2, i, j - 1] if okl else 0.0, n[bi, 2, i, j], okr, okl)
            nv0 = diff(n[bi, 0, i + 1, j] if okd else 0.0, n[bi, 0, i - 1, j] if okt else 0.0, n[bi, 0, i, j], okd, okt)
            nv1 = diff(n[bi, 1, i + 1, j] if okd else 0.0, n[bi, 1, i - 1, j] if okt else 0.0, n[bi, 1, i, j], okd, okt)
            nv2 = diff(n[bi, 2, i + 1, j] if okd else 0.0, n[bi, 2, i - 1, j] if okt else 0.0, n[bi, 2, i, j], okd, okt)
            nx, ny, nz = n[bi, 0, i, j], n[bi, 1, i, j], n[bi, 2, i, j]
            aj, bi_ = a[j], b[i]
            inv = 1.0 / (nx * aj + ny * bi_ - nz)
            pu0, pu1, pu2 = ex - nx * ex * aj * inv, -nx * ex * bi_ * inv, nx * ex * inv
            pv0, pv1, pv2 = ny * aj * inv, -1.0 + ny * bi_ * inv, -ny * inv
            e = pu0 * pu0 + pu1 * pu1 + pu2 * pu2
            f = pu0 * pv0 + pu1 * pv1 + pu2 * pv2
            g = pv0 * pv0 + pv1 * pv1 + pv2 * pv2
            l2 = nu0 * pu0 + nu1 * pu1 + nu2 * pu2
            n2 = nv0 * pv0 + nv1 * pv1 + nv2 * pv2
            m2 = 0.5 * ((nu0 * pv0 + nu1 * pv1 + nu2 * pv2) + (nv0 * pu0 + nv1 * pu1 + nv2 * pu2))
            inv_det = 1.0 / (e * g - f * f)
            h = 0.5 * (e * n2 - 2.0 * f * m2 + g * l2) * inv_det
            kk = (l2 * n2 - m2 * m2) * inv_det
            disc = h * h - kk
            root = np.sqrt(disc) if disc > 0.0 else 0.0
            out_k[bi, 0, i, j] = h + root
            out_k[bi, 1, i, j] = h - root
            out_ok[bi, 0, i, j] = True


def core_fast(
    normal: torch.Tensor, mask: torch.Tensor, depth: torch.Tensor | None, a: Any, b: Any, ex: float,
    grazing: float, jump: float, tolerance: float = float("inf"),
) -> tuple[torch.Tensor, torch.Tensor, dict[str, float]]:
    """``(k (B, 2, H, W), ok (B, 1, H, W) bool, stats)`` as the torch core (without smoothing or
    the occlusion band); ``stats`` counts the bad values the torch checks would reject."""
    B, _, H, W = normal.shape
    dt = np.float64 if normal.dtype == torch.float64 else np.float32
    n = normal.detach().contiguous().numpy()
    mk = mask.detach().to(normal.dtype).contiguous().numpy()
    d = depth.detach().to(normal.dtype).contiguous().numpy() if depth is not None else np.zeros((1, 1, 1, 1), dt)
    av = (a.detach().reshape(-1).to(normal.dtype).numpy() if isinstance(a, torch.Tensor)
          else np.full(W, float(a), dt))
    bv = (b.detach().reshape(-1).to(normal.dtype).numpy() if isinstance(b, torch.Tensor)
          else np.full(H, float(b), dt))
    k = np.empty((B, 2, H, W), dt)
    ok = np.empty((B, 1, H, W), np.bool_)
    stats = np.zeros(4)
    k_shape(n, mk, d, depth is not None, av, bv, dt(ex), dt(grazing), dt(jump), float(tolerance), k, ok, stats)
    names = ("off_unit", "worst_deviation", "depth_nan_or_negative", "depth_bad_foreground")
    return torch.from_numpy(k), torch.from_numpy(ok), dict(zip(names, stats.tolist()))
