"""Fast CPU curvedness: fused numba kernels behind a ``torch.autograd.Function``.

It computes exactly the quantity documented at the top of :mod:`torch_arelief.relief`
(mask-normalised Gaussian-derivative filtering of the stack ``[m, m n]``, then
``_jacobian_norm``) without materialising the twelve filtered planes: the image
is cut into strips of rows; each strip cleans its rows (non-finite normals ->
background) into a small buffer, runs the vertical pass (``G`` and ``G'`` at
once, using the symmetry of ``G`` and the antisymmetry of ``G'``), the
horizontal pass, and turns the twelve filtered values of a pixel into ``L``
right away. Everything a strip touches stays in the L2 cache.

The filters are the reference's own sampled, truncated kernels
(:func:`torch_arelief.relief.gaussian_kernels1d`), so the result equals
:func:`torch_arelief.relief.curvedness_reference` up to float rounding (tested
to ``1e-4`` of the range of ``L`` in float32, ``1e-10`` in float64).

The backward pass is the adjoint of the same linear filters (``G`` is
symmetric and ``G'`` antisymmetric, so the adjoint is the same kind of pass
with ``G'`` negated), fused with a recomputation of the forward fields, so no
planes are saved between forward and backward. Gradients flow to the normals
and to the mask (except through the ``mask > 0`` gate and where ``M`` is
clamped, as in the reference). Double backward is not supported: use
``backend="reference"`` for higher-order derivatives.

numba is optional (the ``fast`` extra). Kernels compile on first use (one
signature per dtype, float32 and float64) and are cached on disk.
"""
from __future__ import annotations

import math
import os
from typing import Any

import torch

__all__ = [
    "NUMBA_AVAILABLE",
    "fast_applicable",
    "curvedness_fast",
]

try:  # numba is the optional ``fast`` extra
    import numba as _nb
    import numpy as _np

    NUMBA_AVAILABLE = True
except ImportError:  # pragma: no cover - exercised by monkeypatching the flag
    _nb = None  # type: ignore[assignment]
    _np = None  # type: ignore[assignment]
    NUMBA_AVAILABLE = False

# Keep NaN/inf semantics: the kernels test finiteness to contain broken normals.
_FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}
# Rows per strip: big enough that the 2r halo rows are a small overhead.
_MIN_STRIP = 32
# Must match relief._MASS_EPS / relief._NORM_EPS (imported below at call time).
_KERNELS: dict[str, Any] = {}


def _build_kernels() -> dict[str, Any]:
    """Compile-on-first-call numba kernels (built lazily so importing is cheap)."""
    if _KERNELS:
        return _KERNELS
    nb = _nb
    np = _np
    jit = nb.njit(fastmath=_FASTMATH, cache=True, nogil=True, error_model="numpy")
    pjit = nb.njit(fastmath=_FASTMATH, cache=True, parallel=True, nogil=True, error_model="numpy")

    @jit
    def clean_rows(normal, mask, b, ya, yb, cst, X):  # pragma: no cover - numba
        # X[c, i, x] for image rows ya..yb-1: [m, m n0, m n1, m n2], broken normals -> 0
        W = normal.shape[3]
        zero = cst[2]
        big = cst[5]
        for i in range(yb - ya):
            y = ya + i
            a0 = normal[b, 0, y]
            a1 = normal[b, 1, y]
            a2 = normal[b, 2, y]
            am = mask[b, 0, y]
            x0 = X[0, i]
            x1 = X[1, i]
            x2 = X[2, i]
            x3 = X[3, i]
            for x in range(W):
                n0 = a0[x]
                n1 = a1[x]
                n2 = a2[x]
                # a comparison, not math.isfinite: fastmath folds isfinite's x - x == 0
                ok = abs(n0 + n1 + n2) <= big
                m = am[x] if ok else zero
                x0[x] = m
                x1[x] = m * n0 if ok else zero
                x2[x] = m * n1 if ok else zero
                x3[x] = m * n2 if ok else zero

    @jit
    def vert_row(X, ya, nrows, y, H, g, d, r, Gv, Dv):  # pragma: no cover - numba
        # Gv/Dv[c, r + x]: correlation of column x with g / d around image row y (zero padded).
        W = X.shape[2]
        i0 = y - ya
        for c in range(4):
            gv = Gv[c, r:r + W]
            dv = Dv[c, r:r + W]
            xc = X[c, i0]
            gc = g[r]
            for x in range(W):
                gv[x] = gc * xc[x]
                dv[x] = 0.0
            for k in range(1, r + 1):
                gk = g[r + k]
                dk = d[r + k]
                up = y - k >= 0
                dn = y + k < H
                if up and dn:
                    xa = X[c, i0 + k]
                    xb = X[c, i0 - k]
                    for x in range(W):
                        a = xa[x]
                        bb = xb[x]
                        gv[x] += gk * (a + bb)
                        dv[x] += dk * (a - bb)
                elif dn:
                    xa = X[c, i0 + k]
                    for x in range(W):
                        a = xa[x]
                        gv[x] += gk * a
                        dv[x] += dk * a
                elif up:
                    xb = X[c, i0 - k]
                    for x in range(W):
                        bb = xb[x]
                        gv[x] += gk * bb
                        dv[x] -= dk * bb

    @jit
    def horiz_fields(Gv, Dv, g, d, r, W, F):  # pragma: no cover - numba
        # F[0:4] = G*G (M, F), F[4:8] = G'x (Mx, Fx), F[8:12] = G'y (My, Fy), per column.
        gc = g[r]
        for c in range(4):
            f0 = F[c]
            fx = F[4 + c]
            fy = F[8 + c]
            gv0 = Gv[c, r:r + W]
            dv0 = Dv[c, r:r + W]
            for x in range(W):
                f0[x] = gc * gv0[x]
                fx[x] = 0.0
                fy[x] = gc * dv0[x]
            for k in range(1, r + 1):
                gk = g[r + k]
                dk = d[r + k]
                ga = Gv[c, r + k:r + k + W]
                gb = Gv[c, r - k:r - k + W]
                da = Dv[c, r + k:r + k + W]
                db = Dv[c, r - k:r - k + W]
                for x in range(W):
                    a = ga[x]
                    bb = gb[x]
                    f0[x] += gk * (a + bb)
                    fx[x] += dk * (a - bb)
                    fy[x] += gk * (da[x] + db[x])

    @jit
    def l_row(F, Xrow0, W, cst, out):  # pragma: no cover - numba
        # constants typed like the data, so float32 stays float32 (and vectorises)
        eps_m = cst[0]
        eps_n = cst[1]
        zero = cst[2]
        one = cst[3]
        eps2 = eps_n * eps_n
        m0 = F[0]
        mxr = F[4]
        myr = F[8]
        f1 = F[1]
        f2 = F[2]
        f3 = F[3]
        fx1 = F[5]
        fx2 = F[6]
        fx3 = F[7]
        fy1 = F[9]
        fy2 = F[10]
        fy3 = F[11]
        for x in range(W):
            m = max(m0[x], eps_m)
            inv = one / m
            inv2 = inv * inv
            mx = mxr[x]
            my = myr[x]
            jx1 = (fx1[x] * m - f1[x] * mx) * inv2
            jy1 = (fy1[x] * m - f1[x] * my) * inv2
            jx2 = (fx2[x] * m - f2[x] * mx) * inv2
            jy2 = (fy2[x] * m - f2[x] * my) * inv2
            jx3 = (fx3[x] * m - f3[x] * mx) * inv2
            jy3 = (fy3[x] * m - f3[x] * my) * inv2
            sq = jx1 * jx1 + jy1 * jy1 + jx2 * jx2 + jy2 * jy2 + jx3 * jx3 + jy3 * jy3
            # as relief._jacobian_norm: |J|^2 <= eps^2 counts as exactly 0
            v = math.sqrt(max(sq, eps2)) if sq > eps2 else zero
            out[x] = v if Xrow0[x] > zero else zero

    @pjit
    def forward(normal, mask, g, d, strip, cst, out):  # pragma: no cover - numba
        B, _, H, W = normal.shape
        r = (g.shape[0] - 1) // 2
        nstrips = (H + strip - 1) // strip
        dt = g.dtype
        for job in nb.prange(B * nstrips):
            b = job // nstrips
            y0 = (job % nstrips) * strip
            y1 = min(H, y0 + strip)
            ya = max(0, y0 - r)
            yb = min(H, y1 + r)
            X = np.empty((4, yb - ya, W), dt)
            clean_rows(normal, mask, b, ya, yb, cst, X)
            Gv = np.zeros((4, W + 2 * r), dt)
            Dv = np.zeros((4, W + 2 * r), dt)
            F = np.empty((12, W), dt)
            for y in range(y0, y1):
                vert_row(X, ya, yb - ya, y, H, g, d, r, Gv, Dv)
                horiz_fields(Gv, Dv, g, d, r, W, F)
                l_row(F, X[0, y - ya], W, cst, out[b, 0, y])

    @jit
    def grad_fields_row(F, Xrow0, gl, W, cst, GF):  # pragma: no cover - numba
        # d L / d (the twelve fields) at each column of one row, chained with dL/dout = gl.
        eps_m = cst[0]
        eps_n = cst[1]
        zero = cst[2]
        one = cst[3]
        two = cst[4]
        eps2 = eps_n * eps_n
        for x in range(W):
            if not Xrow0[x] > zero:
                for j in range(12):
                    GF[j, x] = zero
                continue
            mraw = F[0, x]
            clamped = mraw < eps_m
            m = eps_m if clamped else mraw
            inv = one / m
            inv2 = inv * inv
            mx = F[4, x]
            my = F[8, x]
            sq = zero
            for c in range(1, 4):
                jx = (F[4 + c, x] * m - F[c, x] * mx) * inv2
                jy = (F[8 + c, x] * m - F[c, x] * my) * inv2
                sq += jx * jx + jy * jy
            s = gl[x] / math.sqrt(sq) if sq > eps2 else zero
            gmx = zero
            gmy = zero
            gm = zero
            for c in range(1, 4):
                f = F[c, x]
                fx = F[4 + c, x]
                fy = F[8 + c, x]
                ax = s * (fx * m - f * mx) * inv2
                ay = s * (fy * m - f * my) * inv2
                GF[4 + c, x] = ax * inv
                GF[8 + c, x] = ay * inv
                GF[c, x] = -(ax * mx + ay * my) * inv2
                gmx -= ax * f
                gmy -= ay * f
                gm += ax * (two * f * mx * inv - fx) + ay * (two * f * my * inv - fy)
            GF[4, x] = gmx * inv2
            GF[8, x] = gmy * inv2
            GF[0, x] = zero if clamped else gm * inv2

    @jit
    def horiz_adjoint(GF, g, d, r, W, P, HG, HD):  # pragma: no cover - numba
        # Adjoint of horiz_fields: HG[c] = G^T GF[c] + G'^T GF[4+c], HD[c] = G^T GF[8+c];
        # G^T = G (symmetric), G'^T = -G' (antisymmetric). Inputs are zero padded in P.
        gc = g[r]
        for c in range(4):
            p0 = P[0]
            px = P[1]
            py = P[2]
            for x in range(W):
                p0[r + x] = GF[c, x]
                px[r + x] = GF[4 + c, x]
                py[r + x] = GF[8 + c, x]
            hg = HG[c]
            hd = HD[c]
            for x in range(W):
                hg[x] = gc * p0[r + x]
                hd[x] = gc * py[r + x]
            for k in range(1, r + 1):
                gk = g[r + k]
                dk = d[r + k]
                for x in range(W):
                    hg[x] += gk * (p0[r + x + k] + p0[r + x - k]) - dk * (px[r + x + k] - px[r + x - k])
                    hd[x] += gk * (py[r + x + k] + py[r + x - k])

    @pjit
    def backward(normal, mask, g, d, strip, cst, gout, gnormal, gmask):  # pragma: no cover
        B, _, H, W = normal.shape
        r = (g.shape[0] - 1) // 2
        nstrips = (H + strip - 1) // strip
        dt = g.dtype
        big = cst[5]
        for job in nb.prange(B * nstrips):
            b = job // nstrips
            y0 = (job % nstrips) * strip
            y1 = min(H, y0 + strip)
            # rows whose fields feed this strip's input gradient, and the inputs those need
            fa = max(0, y0 - r)
            fb = min(H, y1 + r)
            ya = max(0, fa - r)
            yb = min(H, fb + r)
            X = np.empty((4, yb - ya, W), dt)
            clean_rows(normal, mask, b, ya, yb, cst, X)
            Gv = np.zeros((4, W + 2 * r), dt)
            Dv = np.zeros((4, W + 2 * r), dt)
            F = np.empty((12, W), dt)
            GF = np.empty((12, W), dt)
            HG = np.zeros((4, fb - fa, W), dt)
            HD = np.zeros((4, fb - fa, W), dt)
            P = np.zeros((3, W + 2 * r), dt)
            for y in range(fa, fb):
                vert_row(X, ya, yb - ya, y, H, g, d, r, Gv, Dv)
                horiz_fields(Gv, Dv, g, d, r, W, F)
                grad_fields_row(F, X[0, y - ya], gout[b, 0, y], W, cst, GF)
                horiz_adjoint(GF, g, d, r, W, P, HG[:, y - fa], HD[:, y - fa])
            # vertical adjoint: gX[y'] = sum_k g[k] HG[y'+k] - d[k] HD[y'+k]
            gx = np.empty((4, W), dt)
            for y in range(y0, y1):
                i0 = y - fa
                for c in range(4):
                    acc = gx[c]
                    hg0 = HG[c, i0]
                    gc = g[r]
                    for x in range(W):
                        acc[x] = gc * hg0[x]
                    for k in range(1, r + 1):
                        gk = g[r + k]
                        dk = d[r + k]
                        up = y - k >= 0
                        dn = y + k < H
                        if up and dn:
                            ga = HG[c, i0 + k]
                            gb = HG[c, i0 - k]
                            da = HD[c, i0 + k]
                            db = HD[c, i0 - k]
                            for x in range(W):
                                acc[x] += gk * (ga[x] + gb[x]) - dk * (da[x] - db[x])
                        elif dn:
                            ga = HG[c, i0 + k]
                            da = HD[c, i0 + k]
                            for x in range(W):
                                acc[x] += gk * ga[x] - dk * da[x]
                        elif up:
                            gb = HG[c, i0 - k]
                            db = HD[c, i0 - k]
                            for x in range(W):
                                acc[x] += gk * gb[x] + dk * db[x]
                xrow = X[0, y - ya]
                for x in range(W):
                    n0 = normal[b, 0, y, x]
                    n1 = normal[b, 1, y, x]
                    n2 = normal[b, 2, y, x]
                    finite = abs(n0 + n1 + n2) <= big
                    if finite:
                        m = mask[b, 0, y, x]
                        gnormal[b, 0, y, x] = m * gx[1, x]
                        gnormal[b, 1, y, x] = m * gx[2, x]
                        gnormal[b, 2, y, x] = m * gx[3, x]
                        gmask[b, 0, y, x] = gx[0, x] + n0 * gx[1, x] + n1 * gx[2, x] + n2 * gx[3, x]
                    else:
                        gnormal[b, 0, y, x] = 0.0
                        gnormal[b, 1, y, x] = 0.0
                        gnormal[b, 2, y, x] = 0.0
                        gmask[b, 0, y, x] = 0.0
                _ = xrow

    _KERNELS.update(forward=forward, backward=backward, clean_rows=clean_rows, vert_row=vert_row,
                    horiz_fields=horiz_fields, l_row=l_row)
    return _KERNELS


def _strip(h: int, r: int, batch: int) -> int:
    # enough strips for every thread, but each at least _MIN_STRIP (and >= 2r) rows tall
    threads = max(1, torch.get_num_threads())
    want = max(_MIN_STRIP, 2 * r, -(-h * batch // (4 * threads)))
    return max(1, min(h, want))


def _consts(dtype: torch.dtype) -> Any:
    from .relief import _MASS_EPS, _NORM_EPS

    big = torch.finfo(dtype).max
    return torch.tensor([_MASS_EPS, _NORM_EPS, 0.0, 1.0, 2.0, big], dtype=dtype).numpy()


def _tracing() -> bool:
    if torch.jit.is_tracing() or torch.jit.is_scripting():
        return True
    if torch.onnx.is_in_onnx_export():
        return True
    compiler = getattr(torch, "compiler", None)
    if compiler is not None:
        if getattr(compiler, "is_compiling", lambda: False)():
            return True
        if getattr(compiler, "is_exporting", lambda: False)():
            return True
    return False


def fast_applicable(normal: torch.Tensor, mask: torch.Tensor) -> bool:
    """Whether ``backend="auto"`` may take the numba path for these (validated) tensors."""
    if not NUMBA_AVAILABLE:
        return False
    if type(normal) is not torch.Tensor or type(mask) is not torch.Tensor:  # fake / functional tensors
        return False
    if normal.device.type != "cpu" or mask.device.type != "cpu":
        return False
    if normal.dtype not in (torch.float32, torch.float64):
        return False
    return not _tracing()


class _CurvednessFn(torch.autograd.Function):
    @staticmethod
    def forward(ctx: Any, normal: torch.Tensor, mask: torch.Tensor, g: torch.Tensor, d: torch.Tensor) -> torch.Tensor:
        k = _build_kernels()
        normal_c = normal.detach().contiguous()
        mask_c = mask.detach().to(normal.dtype).contiguous()
        B, _, H, W = normal_c.shape
        r = (g.numel() - 1) // 2
        out = torch.empty((B, 1, H, W), dtype=normal.dtype)
        k["forward"](
            normal_c.numpy(), mask_c.numpy(), g.numpy(), d.numpy(), _strip(H, r, B),
            _consts(normal.dtype), out.numpy(),
        )
        ctx.save_for_backward(normal_c, mask_c, g, d)
        ctx.mask_dtype = mask.dtype
        return out

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx: Any, gout: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        normal_c, mask_c, g, d = ctx.saved_tensors
        k = _build_kernels()
        B, _, H, W = normal_c.shape
        r = (g.numel() - 1) // 2
        gout_c = gout.detach().to(normal_c.dtype).contiguous()
        gnormal = torch.empty_like(normal_c)
        gmask = torch.empty_like(mask_c)
        k["backward"](
            normal_c.numpy(), mask_c.numpy(), g.numpy(), d.numpy(), _strip(H, 2 * r, B),
            _consts(normal_c.dtype), gout_c.numpy(), gnormal.numpy(), gmask.numpy(),
        )
        gm = gmask.to(ctx.mask_dtype) if ctx.needs_input_grad[1] else None
        gn = gnormal if ctx.needs_input_grad[0] else None
        return gn, gm, None, None


def curvedness_fast(
    normal: torch.Tensor, mask: torch.Tensor, sigma: float, truncate: float
) -> torch.Tensor:
    """Curvedness on the numba path; inputs already validated (CPU, float32/float64).

    Same result as :func:`torch_arelief.relief.curvedness_reference` up to rounding,
    differentiable w.r.t. ``normal`` and ``mask``.
    """
    from .relief import gaussian_kernels1d

    g, d = gaussian_kernels1d(sigma, truncate, dtype=normal.dtype)
    return _CurvednessFn.apply(normal, mask, g, d)


def _cpu_threads() -> int:
    return max(1, os.cpu_count() or 1)
