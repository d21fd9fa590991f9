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


# No fast-math: every loop version (with and without depth) must round alike, so that D is the
# same with any depth (the counters are integers, whose reductions vectorise without it).
_FM = False

if NUMBA_AVAILABLE:
    # Module-level kernels, so numba's on-disk cache (cache=True) keeps them across processes.
    _njit_inline = nb.njit(inline="always", cache=True, nogil=True, fastmath=_FM)
    _njit_parallel = nb.njit(parallel=True, cache=True, nogil=True, error_model="numpy", fastmath=_FM)
else:  # pragma: no cover
    def _njit_inline(f: Any) -> Any:
        return f

    _njit_parallel = _njit_inline


@_njit_inline
def _px(n0, n1, n2, r0, r1, r2, l0, l1, l2, d0, d1, d2, t0, t1, t2,
        rel, wr, wl, wd, wt, aj, bi, ex, cst):  # pragma: no cover - jitted
    """``(k1, k2, ok)`` of one pixel from its normal, its four neighbours' and their 0/1 weights.

    Branch-free (the stencil choice is arithmetic on the weights), so a row's inner
    loop vectorises. The tangents of the torch code written out: with ``s = n . rho``,
    ``P_u = ex (e_x - n_x rho / s)`` and ``P_v = -e_y + n_y rho / s``.
    """
    zero, half, one, two = cst[0], cst[1], cst[2], cst[3]
    both = wr * wl
    bv = wd * wt
    nu0 = both * half * (r0 - l0) + (wr - both) * (r0 - n0) + (wl - both) * (n0 - l0)
    nu1 = both * half * (r1 - l1) + (wr - both) * (r1 - n1) + (wl - both) * (n1 - l1)
    nu2 = both * half * (r2 - l2) + (wr - both) * (r2 - n2) + (wl - both) * (n2 - l2)
    nv0 = bv * half * (d0 - t0) + (wd - bv) * (d0 - n0) + (wt - bv) * (n0 - t0)
    nv1 = bv * half * (d1 - t1) + (wd - bv) * (d1 - n1) + (wt - bv) * (n1 - t1)
    nv2 = bv * half * (d2 - t2) + (wd - bv) * (d2 - n2) + (wt - bv) * (n2 - t2)
    ok = rel * min(wr + wl, one) * min(wd + wt, one)
    sdot = n0 * aj + n1 * bi - n2
    inv = one / (sdot * ok + (ok - one))  # s where ok, -1 elsewhere
    px = n0 * inv
    py = n1 * inv
    rr = aj * aj + bi * bi + one
    e = ex * ex * (one - two * px * aj + px * px * rr)
    f = ex * (py * aj + px * bi - px * py * rr)
    g = one - two * py * bi + py * py * rr
    urho = nu0 * aj + nu1 * bi - nu2
    vrho = nv0 * aj + nv1 * bi - nv2
    ll = ex * (nu0 - px * urho)
    nn = -nv1 + py * vrho
    mm = half * (-nu1 + py * urho + ex * (nv0 - px * vrho))
    det = e * g - f * f
    inv_det = one / (det * ok + (one - ok))
    h = half * (e * nn - two * f * mm + g * ll) * inv_det
    kk = (ll * nn - mm * mm) * inv_det
    root = np.sqrt(max(h * h - kk, zero))
    return ok * (h + root), ok * (h - root), ok


@_njit_inline
def _jw(d0, dq, jump, cst):  # pragma: no cover - jitted
    return cst[2] if abs(dq - d0) <= jump * min(d0, dq) else cst[0]


@_njit_inline
def _at(nf, df, relf, kf, okf, a, bb, ex, jump, cst, i, j, jl, jr, hl, hr,
        idn, iu, hd, hu, W, HW, nb0, mb, kb, use_depth):  # pragma: no cover - jitted
    """One pixel of row ``i``: neighbours ``jl``/``jr`` with edge weights ``hl``/``hr``."""
    p, pl, pr, pd, pt = i * W + j, i * W + jl, i * W + jr, idn * W + j, iu * W + j
    wr = relf[mb + pr] * hr
    wl = relf[mb + pl] * hl
    wd = relf[mb + pd] * hd
    wt = relf[mb + pt] * hu
    if use_depth:  # a literal at each call site: folded away
        d0 = df[mb + p]
        wr *= _jw(d0, df[mb + pr], jump, cst)
        wl *= _jw(d0, df[mb + pl], jump, cst)
        wd *= _jw(d0, df[mb + pd], jump, cst)
        wt *= _jw(d0, df[mb + pt], jump, cst)
    k1, k2, ok = _px(nf[nb0 + p], nf[nb0 + HW + p], nf[nb0 + 2 * HW + p],
                     nf[nb0 + pr], nf[nb0 + HW + pr], nf[nb0 + 2 * HW + pr],
                     nf[nb0 + pl], nf[nb0 + HW + pl], nf[nb0 + 2 * HW + pl],
                     nf[nb0 + pd], nf[nb0 + HW + pd], nf[nb0 + 2 * HW + pd],
                     nf[nb0 + pt], nf[nb0 + HW + pt], nf[nb0 + 2 * HW + pt],
                     relf[mb + p], wr, wl, wd, wt, a[j], bb, ex, cst)
    kf[kb + p] = k1
    kf[kb + HW + p] = k2
    okf[mb + p] = ok


@_njit_parallel
def k_shape(nf, mf, df, has_depth, B, H, W, a, b, ex, g2, jump, lo2, hi2, cst, relf, kf, okf, row):  # pragma: no cover
    """Flat (C-order) arrays: normals ``nf (B*3*H*W)``, mask ``mf``, depth ``df`` (read only with
    ``has_depth``), outputs ``kf (B*2*H*W)``, ``okf (B*H*W)``; ``row (B*H, 3)`` counts per row the
    normals whose squared length is outside ``[lo2, hi2]``, NaN / negative depths and foreground
    pixels without a positive finite depth. ``g2`` is the squared grazing threshold."""
    HW = H * W
    zero, one = cst[0], cst[2]
    for t in nb.prange(B * H):
        bi, i = t // H, t % H
        nb0 = bi * 3 * HW + i * W
        mb = bi * HW + i * W
        c_off = 0
        c_nan = 0
        c_bad = 0
        bb = b[i]
        for j in range(W):  # no branches, no square roots: vectorises
            nx, ny, nz = nf[nb0 + j], nf[nb0 + HW + j], nf[nb0 + 2 * HW + j]
            sq = nx * nx + ny * ny + nz * nz
            fgv = (mf[mb + j] > 0.5) & np.isfinite(sq)
            c_off += 1 if (fgv & ((sq < lo2) | (sq > hi2))) else 0
            if has_depth:
                dd = df[mb + j]
                c_nan += 0 if dd >= zero else 1
                c_bad += 1 if (fgv & ~((dd > zero) & np.isfinite(dd))) else 0
            aj = a[j]
            ndr = nx * aj + ny * bb - nz
            # -ndr >= grazing |rho| |n|, squared (both sides >= 0)
            reliable = fgv & (ndr <= zero) & (ndr * ndr >= g2 * (aj * aj + bb * bb + one) * sq) & (sq > 1e-24)
            relf[mb + j] = one if reliable else zero
        row[t, 0], row[t, 1], row[t, 2] = c_off, c_nan, c_bad
    for t in nb.prange(B * H):
        bi, i = t // H, t % H
        iu = i - 1 if i >= 1 else 0
        idn = i + 1 if i + 1 < H else H - 1
        hu = one if i >= 1 else zero
        hd = one if i + 1 < H else zero
        nb0 = bi * 3 * HW
        mb = bi * HW
        kb = bi * 2 * HW
        bb = b[i]
        last = one if W > 1 else zero
        if has_depth:
            _at(nf, df, relf, kf, okf, a, bb, ex, jump, cst, i, 0, 0, min(1, W - 1), zero, last,
                idn, iu, hd, hu, W, HW, nb0, mb, kb, True)
            for j in range(1, W - 1):  # the interior: affine indices, no branches, so it vectorises
                _at(nf, df, relf, kf, okf, a, bb, ex, jump, cst, i, j, j - 1, j + 1, one, one,
                    idn, iu, hd, hu, W, HW, nb0, mb, kb, True)
            if W > 1:
                _at(nf, df, relf, kf, okf, a, bb, ex, jump, cst, i, W - 1, W - 2, W - 1, one, zero,
                    idn, iu, hd, hu, W, HW, nb0, mb, kb, True)
        else:
            _at(nf, df, relf, kf, okf, a, bb, ex, jump, cst, i, 0, 0, min(1, W - 1), zero, last,
                idn, iu, hd, hu, W, HW, nb0, mb, kb, False)
            for j in range(1, W - 1):
                _at(nf, df, relf, kf, okf, a, bb, ex, jump, cst, i, j, j - 1, j + 1, one, one,
                    idn, iu, hd, hu, W, HW, nb0, mb, kb, False)
            if W > 1:
                _at(nf, df, relf, kf, okf, a, bb, ex, jump, cst, i, W - 1, W - 2, W - 1, one, zero,
                    idn, iu, hd, hu, W, HW, nb0, mb, kb, False)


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
    d = depth.detach().to(normal.dtype).contiguous().numpy() if depth is not None else None
    av = (a.detach().reshape(-1).to(normal.dtype).numpy() if isinstance(a, torch.Tensor)
          else np.full(W, float(a), dt))
    bv = (b.detach().reshape(-1).to(normal.dtype).numpy() if isinstance(b, torch.Tensor)
          else np.full(H, float(b), dt))
    if d is None:
        d = np.zeros(1, dt)  # never read
    k = np.empty((B, 2, H, W), dt)
    ok = np.empty((B, 1, H, W), dt)
    rel = np.empty((B, 1, H, W), dt)
    row = np.zeros((B * H, 3), np.int64)
    cst = (dt(0.0), dt(0.5), dt(1.0), dt(2.0))  # a tuple: values, not memory the vectoriser must alias-check
    tol = min(float(tolerance), 1e30)
    lo2, hi2 = max(1.0 - tol, 0.0) ** 2, (1.0 + tol) ** 2
    k_shape(n.reshape(-1), mk.reshape(-1), d.reshape(-1), depth is not None, B, H, W, av, bv, dt(ex),
            dt(grazing * grazing), dt(jump), dt(lo2), dt(min(hi2, 1e30)), cst, rel.reshape(-1), k.reshape(-1),
            ok.reshape(-1), row)
    counts = row.astype(np.float64).sum(0)
    worst = 0.0
    if counts[0] > 0:  # the error path only: the worst deviation for the message
        length = np.sqrt((n.astype(np.float64) ** 2).sum(1, keepdims=True))
        fgm = (mk > 0.5) & np.isfinite(length)
        worst = float(np.where(fgm, np.abs(length - 1.0), 0.0).max())
    stats = np.array([counts[0], worst, counts[1], counts[2]])
    names = ("off_unit", "worst_deviation", "depth_nan_or_negative", "depth_bad_foreground")
    return torch.from_numpy(k), torch.from_numpy(ok > 0.5), dict(zip(names, stats.tolist()))
