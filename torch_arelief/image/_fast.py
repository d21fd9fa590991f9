"""The numba kernel of the image-space shape operator: the same arithmetic as
:func:`torch_arelief.image.curvature._core` in one fused pass, for inference on
CPU (no autograd). Tested equal to the torch ops up to rounding.

Layout of the work (why it is fast):

- ``prange`` over blocks of :data:`ROWS_PER_BLOCK` rows; a block keeps the
  reliability (foreground, finite, not grazing) of three rows in a rolling
  scratch padded with a 0 column at both ends, so each row's reliability is
  computed once per block (plus the block's two halo rows) and the left / right
  neighbour tests at the image edges need no branch;
- per row, one inner loop over the interior columns reads the normals of the
  row and of its two neighbours straight from the input and writes ``k1, k2``
  and ``ok``: every stencil choice (central / one-sided / none, depth jumps)
  is a select, not a branch, and all arithmetic stays in the input's dtype
  (float32 constants for float32 inputs), so LLVM vectorises it (AVX2 /
  AVX-512 ``vdivps`` / ``vsqrtps``); the two edge columns take the same inline
  pixel function with clamped indices; the conversion to mesh units (``fy /
  depth`` or ``1 / pixel_size``) happens in the same loop;
- one loop for every case: without depth the kernel reads a row of ones as the
  depth (no jump anywhere), so D with and without depth comes from the same
  arithmetic and rounds alike;
- no per-pixel temporaries, no allocation but the outputs and the block's
  three scratch rows.

No fast-math: it would let LLVM contract and reassociate, and ``sqrt(H^2 - K)``
amplifies such rounding near umbilics (the tolerance against the torch ops
would grow); it would also fold away the ``isfinite`` tests that keep NaN
background normals out. The division and square root vectorise without it
(IEEE ``vdivps`` / ``vsqrtps``). Threads: numba's ``parallel=True`` layer (omp
or tbb or workqueue, whichever is installed) with ``numba.get_num_threads()``
threads; the benchmark harness sets it to the core count.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from .. import _fast as cf
from .. import defaults
from ..checks import tracing
from ..errors import ParameterError

try:  # numba is the optional ``fast`` extra
    import numba as nb

    NUMBA_AVAILABLE = True
except ImportError:  # pragma: no cover
    nb = None  # type: ignore[assignment]
    NUMBA_AVAILABLE = False

__all__ = [
    "NUMBA_AVAILABLE",
    "ROWS_PER_BLOCK",
    "fast_applicable",
    "core_fast",
    "occlusion_band_fast",
    "smooth_normals_fast",
]

#: Rows per parallel work item: large enough that the two halo rows cost little, small enough
#: that two cores (and more) get balanced work at 256² and up.
ROWS_PER_BLOCK = 16


def fast_applicable(*tensors: torch.Tensor | None) -> bool:
    """Whether the kernel may run: numba present, plain CPU float32/64 tensors, no gradient, not tracing."""
    if not NUMBA_AVAILABLE:
        return False
    if tracing():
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
    # The block, row and pixel functions are inlined into the parallel loop: numba compiles a
    # parfor body with ``noalias`` arrays (it checks they do not alias), which is what lets LLVM
    # vectorise the row loop without runtime alias checks; a plain njit function gets no such
    # flag and stays scalar. There is one copy of the row loop (plus the two edge pixels): with
    # a copy per case (depth or not, units) the compile took minutes.
    _njit_inline = nb.njit(inline="always", cache=True, nogil=True, error_model="numpy")
    _njit = nb.njit(cache=True, nogil=True, error_model="numpy")
    _njit_parallel = nb.njit(parallel=True, cache=True, nogil=True, error_model="numpy")
else:  # pragma: no cover

    def _njit_inline(f: Any) -> Any:
        return f

    _njit = _njit_parallel = _njit_inline


@_njit
def _rel_row(n, m, a, bi, img, i, g2, lo2, hi2, cst, out):  # pragma: no cover - jitted
    """Reliability of row ``i`` of image ``img`` into ``out[1:W+1]`` (``out[0]``, ``out[W+1]``
    stay 0); returns the number of foreground normals whose squared length is outside ``[lo2, hi2]``."""
    zero, one = cst[0], cst[2]
    W = n.shape[3]
    n0, n1, n2, mk = n[img, 0, i], n[img, 1, i], n[img, 2, i], m[img, 0, i]
    c_off = 0
    for j in range(W):  # selects only: vectorises
        nx, ny, nz = n0[j], n1[j], n2[j]
        sq = nx * nx + ny * ny + nz * nz
        fgv = (mk[j] > cst[1]) & np.isfinite(sq)
        c_off += 1 if (fgv & ((sq < lo2) | (sq > hi2))) else 0
        aj = a[j]
        ndr = nx * aj + ny * bi - nz
        # -ndr >= grazing |rho| |n|, squared (both sides >= 0)
        rel = fgv & (ndr <= zero) & (ndr * ndr >= g2 * (aj * aj + bi * bi + one) * sq) & (sq > cst[4])
        out[j + 1] = 1 if rel else 0
    return c_off


@_njit_inline
def _jump_ok(d0, dq, jump):  # pragma: no cover - jitted
    return abs(dq - d0) <= jump * min(d0, dq)


@_njit_inline
def _pixel(
    j,
    jl,
    jr,
    c0,
    c1,
    c2,
    u0,
    u1,
    u2,
    w0,
    w1,
    w2,
    dc,
    du,
    dw,
    ru,
    rc,
    rw,
    aj,
    bi,
    ex,
    jump,
    cst,
    k1o,
    k2o,
    oko,
    per_pixel,
    scale,
):  # pragma: no cover - jitted
    """One pixel ``j`` of a row (``c*`` this row, ``u*`` the row above, ``w*`` below; ``r*``
    their padded reliability, ``d*`` their depth: a row of ones without depth, so that every
    case runs the same code and rounds alike), neighbours ``jl`` / ``jr``. The tangents of the
    torch code written out: with ``s = n . rho``, ``P_u = ex (e_x - n_x rho / s)``,
    ``P_v = -e_y + n_y rho / s``."""
    zero, half, one, two = cst[0], cst[1], cst[2], cst[3]
    d0 = dc[j]
    wr = (rc[j + 2] != 0) & _jump_ok(d0, dc[jr], jump)
    wl = (rc[j] != 0) & _jump_ok(d0, dc[jl], jump)
    wd = (rw[j + 1] != 0) & _jump_ok(d0, dw[j], jump)
    wt = (ru[j + 1] != 0) & _jump_ok(d0, du[j], jump)
    n0, n1, n2 = c0[j], c1[j], c2[j]
    r0, r1, r2 = c0[jr], c1[jr], c2[jr]
    l0, l1, l2 = c0[jl], c1[jl], c2[jl]
    d0_, d1_, d2_ = w0[j], w1[j], w2[j]
    t0, t1, t2 = u0[j], u1[j], u2[j]
    both = wr & wl
    bv = wd & wt
    # central where both neighbours qualify, one-sided where one does (selects, as the torch code)
    nu0 = half * (r0 - l0) if both else ((r0 - n0) if wr else ((n0 - l0) if wl else zero))
    nu1 = half * (r1 - l1) if both else ((r1 - n1) if wr else ((n1 - l1) if wl else zero))
    nu2 = half * (r2 - l2) if both else ((r2 - n2) if wr else ((n2 - l2) if wl else zero))
    nv0 = half * (d0_ - t0) if bv else ((d0_ - n0) if wd else ((n0 - t0) if wt else zero))
    nv1 = half * (d1_ - t1) if bv else ((d1_ - n1) if wd else ((n1 - t1) if wt else zero))
    nv2 = half * (d2_ - t2) if bv else ((d2_ - n2) if wd else ((n2 - t2) if wt else zero))
    ok = (rc[j + 1] != 0) & (wr | wl) & (wd | wt)
    sdot = n0 * aj + n1 * bi - n2
    inv = one / (sdot if ok else -one)
    px = (n0 if ok else zero) * inv
    py = (n1 if ok else zero) * inv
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
    inv_det = one / (det if ok else one)
    h = half * (e * nn - two * f * mm + g * ll) * inv_det
    kk = (ll * nn - mm * mm) * inv_det
    root = np.sqrt(max(h * h - kk, zero))
    # units: times scale / depth (perspective mesh units) or times scale (1: inverse pixels)
    sc = scale / (d0 if (ok & per_pixel) else one)
    k1o[j] = (h + root) * sc if ok else zero
    k2o[j] = (h - root) * sc if ok else zero
    oko[j] = ok


@_njit_inline
def _row(n, d, has_depth, a, b, ex, jump, cst, img, i, ru, rc, rw, k, okm, per_pixel, scale):  # pragma: no cover
    H, W = n.shape[2], n.shape[3]
    iu = i - 1 if i >= 1 else 0  # clamped: the padded reliability row of a missing row is all 0
    iw = i + 1 if i + 1 < H else H - 1
    c0, c1, c2 = n[img, 0, i], n[img, 1, i], n[img, 2, i]
    u0, u1, u2 = n[img, 0, iu], n[img, 1, iu], n[img, 2, iu]
    w0, w1, w2 = n[img, 0, iw], n[img, 1, iw], n[img, 2, iw]
    # without depth ``d`` is one row of ones (no jump anywhere, the same arithmetic): row
    # indices, not a choice between arrays, so there is one loop for both cases
    di = img if has_depth else 0
    dc, du, dw = d[di, 0, i if has_depth else 0], d[di, 0, iu if has_depth else 0], d[di, 0, iw if has_depth else 0]
    k1o, k2o, oko = k[img, 0, i], k[img, 1, i], okm[img, 0, i]
    bi = b[i]
    _pixel(
        0,
        0,
        min(1, W - 1),
        c0,
        c1,
        c2,
        u0,
        u1,
        u2,
        w0,
        w1,
        w2,
        dc,
        du,
        dw,
        ru,
        rc,
        rw,
        a[0],
        bi,
        ex,
        jump,
        cst,
        k1o,
        k2o,
        oko,
        per_pixel,
        scale,
    )
    for j in range(1, W - 1):  # the interior: affine indices, selects only, so it vectorises
        _pixel(
            j,
            j - 1,
            j + 1,
            c0,
            c1,
            c2,
            u0,
            u1,
            u2,
            w0,
            w1,
            w2,
            dc,
            du,
            dw,
            ru,
            rc,
            rw,
            a[j],
            bi,
            ex,
            jump,
            cst,
            k1o,
            k2o,
            oko,
            per_pixel,
            scale,
        )
    if W > 1:
        _pixel(
            W - 1,
            W - 2,
            W - 1,
            c0,
            c1,
            c2,
            u0,
            u1,
            u2,
            w0,
            w1,
            w2,
            dc,
            du,
            dw,
            ru,
            rc,
            rw,
            a[W - 1],
            bi,
            ex,
            jump,
            cst,
            k1o,
            k2o,
            oko,
            per_pixel,
            scale,
        )


@_njit
def _depth_counts(d, m, img, i, cst):  # pragma: no cover - jitted
    """(NaN or negative depths, foreground pixels without a positive finite depth) in row ``i``."""
    zero = cst[0]
    dr, mk = d[img, 0, i], m[img, 0, i]
    c_nan = 0
    c_bad = 0
    for j in range(dr.shape[0]):
        dd = dr[j]
        c_nan += 0 if dd >= zero else 1
        c_bad += 1 if ((mk[j] > cst[1]) & ~((dd > zero) & np.isfinite(dd))) else 0
    return c_nan, c_bad


@_njit_inline
def _block(
    n, m, d, has_depth, a, b, ex, g2, jump, lo2, hi2, cst, rows, k, okm, counts, per_pixel, scale, t
):  # pragma: no cover
    """Rows ``[r0, r1)`` of one image: work item ``t`` of :func:`k_shape`."""
    H, W = n.shape[2], n.shape[3]
    per = (H + rows - 1) // rows
    img, blk = t // per, t % per
    r0 = blk * rows
    r1 = min(r0 + rows, H)
    scratch = np.zeros((3, W + 2), np.uint8)  # rolling padded reliability of rows i-1, i, i+1
    c_off = 0
    c_nan = 0
    c_bad = 0
    if r0 >= 1:
        _rel_row(n, m, a, b[r0 - 1], img, r0 - 1, g2, lo2, hi2, cst, scratch[0])
    c_off += _rel_row(n, m, a, b[r0], img, r0, g2, lo2, hi2, cst, scratch[1])
    for i in range(r0, r1):
        cu, cc, cw = (i - r0) % 3, (i - r0 + 1) % 3, (i - r0 + 2) % 3
        nxt = scratch[cw]
        if i + 1 < H:
            c = _rel_row(n, m, a, b[i + 1], img, i + 1, g2, lo2, hi2, cst, nxt)
            if i + 1 < r1:  # the halo row below the block is counted by its own block
                c_off += c
        else:
            nxt[:] = 0
        _row(n, d, has_depth, a, b, ex, jump, cst, img, i, scratch[cu], scratch[cc], nxt, k, okm, per_pixel, scale)
        if has_depth:
            cn, cb = _depth_counts(d, m, img, i, cst)
            c_nan += cn
            c_bad += cb
    counts[t, 0], counts[t, 1], counts[t, 2] = c_off, c_nan, c_bad


@_njit_parallel
def k_shape(
    n, m, d, has_depth, a, b, ex, g2, jump, lo2, hi2, cst, rows, k, okm, counts, per_pixel, scale
):  # pragma: no cover
    """Normals ``n (B, 3, H, W)``, mask ``m (B, 1, H, W)`` (same dtype), depth ``d (B, 1, H, W)``
    (with ``has_depth``; else ``(1, 1, 1, W)`` ones), rays ``a (W,)``, ``b (H,)``; outputs
    ``k (B, 2, H, W)``, ``okm (B, 1, H, W)`` bool and ``counts (blocks, 3)``: normals whose squared
    length is outside ``[lo2, hi2]``, NaN / negative depths and foreground pixels without a
    positive finite depth. ``g2`` is the squared grazing threshold. ``k`` is multiplied by
    ``scale``, and divided by the depth with ``per_pixel``."""
    B, H = n.shape[0], n.shape[2]
    per = (H + rows - 1) // rows
    for t in nb.prange(B * per):  # a small body: the work is in _block
        _block(n, m, d, has_depth, a, b, ex, g2, jump, lo2, hi2, cst, rows, k, okm, counts, per_pixel, scale, t)


@_njit_parallel
def k_band(fg, d, jump, r, hor, out):  # pragma: no cover - jitted
    """The occlusion band: ``out`` (bool ``(B, 1, H, W)``) is True within ``r`` pixels (a square
    window, clipped to the image) of a foreground pixel that has a foreground 4-neighbour across
    a relative depth jump above ``jump``. ``fg`` bool, ``d`` depth, ``hor`` an int32 scratch of
    the same shape (the horizontal pass: occluding pixels within ``r`` columns)."""
    B, H, W = fg.shape[0], fg.shape[2], fg.shape[3]
    for t in nb.prange(B * H):
        img, i = t // H, t % H
        f, dr = fg[img, 0, i], d[img, 0, i]
        fu, du = fg[img, 0, max(i - 1, 0)], d[img, 0, max(i - 1, 0)]
        fw, dw = fg[img, 0, min(i + 1, H - 1)], d[img, 0, min(i + 1, H - 1)]
        hu = i >= 1
        hw = i + 1 < H
        cs = np.zeros(W + 1, np.int32)  # prefix counts of the occluding pixels of the row
        for j in range(W):
            d0 = dr[j]
            jl, jr = max(j - 1, 0), min(j + 1, W - 1)
            o = f[j] & (
                ((j >= 1) & f[jl] & ~(abs(dr[jl] - d0) <= jump * min(d0, dr[jl])))
                | ((j + 1 < W) & f[jr] & ~(abs(dr[jr] - d0) <= jump * min(d0, dr[jr])))
                | (hu & fu[j] & ~(abs(du[j] - d0) <= jump * min(d0, du[j])))
                | (hw & fw[j] & ~(abs(dw[j] - d0) <= jump * min(d0, dw[j])))
            )
            cs[j + 1] = cs[j] + (1 if o else 0)
        hrow = hor[img, 0, i]
        for j in range(W):
            hrow[j] = cs[min(j + r, W - 1) + 1] - cs[max(j - r, 0)]
    for t in nb.prange(B * H):
        img, i = t // H, t % H
        orow = out[img, 0, i]
        acc = np.zeros(W, np.int32)
        for q in range(max(i - r, 0), min(i + r, H - 1) + 1):
            hq = hor[img, 0, q]
            for j in range(W):
                acc[j] += hq[j]
        for j in range(W):
            orow[j] = acc[j] > 0


@_njit_parallel
def k_stack(n, m, img, X, fgo):  # pragma: no cover - jitted
    """The smoothing stack of image ``img``: ``X[0] = fg``, ``X[1:] = n fg`` on the image grown by
    a zero ring (``X (4, H + 2, W + 2)``; the ring is never written), ``fg = mask > 0.5`` with a
    finite normal, also into ``fgo (B, 1, H, W)`` bool."""
    H, W = n.shape[2], n.shape[3]
    zero, one = X.dtype.type(0), X.dtype.type(1)
    for i in nb.prange(H):
        n0, n1, n2, mk, fr = n[img, 0, i], n[img, 1, i], n[img, 2, i], m[img, 0, i], fgo[img, 0, i]
        x0, x1, x2, x3 = X[0, i + 1], X[1, i + 1], X[2, i + 1], X[3, i + 1]
        for j in range(W):
            a, b, c = n0[j], n1[j], n2[j]
            f = (mk[j] > 0.5) & np.isfinite(a * a + b * b + c * c)
            fr[j] = f
            x0[j + 1] = one if f else zero
            x1[j + 1] = a if f else zero
            x2[j + 1] = b if f else zero
            x3[j + 1] = c if f else zero


@_njit_parallel
def k_unstack(Y, fg, img, eps_m, tiny, out):  # pragma: no cover - jitted
    """``out[img] = normalize(Y[1:] / max(Y[0], eps_m))`` on ``fg``, 0 elsewhere (the grown
    stack's interior)."""
    H, W = out.shape[2], out.shape[3]
    zero = out.dtype.type(0)
    for i in nb.prange(H):
        y0, y1, y2, y3 = Y[0, i + 1], Y[1, i + 1], Y[2, i + 1], Y[3, i + 1]
        o0, o1, o2, fr = out[img, 0, i], out[img, 1, i], out[img, 2, i], fg[img, 0, i]
        for j in range(W):
            mm = max(y0[j + 1], eps_m)
            a, b, c = y1[j + 1] / mm, y2[j + 1] / mm, y3[j + 1] / mm
            ln = max(np.sqrt(a * a + b * b + c * c), tiny)
            f = fr[j]
            o0[j] = a / ln if f else zero
            o1[j] = b / ln if f else zero
            o2[j] = c / ln if f else zero


def smooth_normals_fast(normal: torch.Tensor, mask: torch.Tensor, sigma: float) -> tuple[torch.Tensor, torch.Tensor]:
    """``(smoothed normals, fg)``: :func:`torch_arelief.image.curvature._smooth_normals` of the
    foreground (``mask > 0.5`` with a finite normal) on the numba path, with the separable FIR
    Gaussian kernel of the curvedness (:mod:`torch_arelief._fast`: the same sampled kernel and
    zero padding), equal to the torch ops up to rounding."""
    B, _, H, W = normal.shape
    dt = np.float64 if normal.dtype == torch.float64 else np.float32
    g = cf._gaussian(float(sigma), defaults.TRUNCATE, normal.dtype)
    ws = cf._workspace(H, W, dt, (g.shape[0] - 1) // 2)
    n = normal.detach().contiguous().numpy()
    m = mask.detach().to(normal.dtype).contiguous().numpy()
    fg = np.empty((B, 1, H, W), np.bool_)
    out = np.empty((B, 3, H, W), dt)
    X = np.zeros((4, H + 2, W + 2), dt)
    Y = np.empty_like(X)
    fir = cf._build_kernels()["fir"]
    for b in range(B):
        k_stack(n, m, b, X, fg)
        fir(X, g, Y, ws["WV"])
        k_unstack(Y, fg, b, dt(1e-6), dt(1e-12), out)
    return torch.from_numpy(out), torch.from_numpy(fg)


def occlusion_band_fast(fg: torch.Tensor, depth: torch.Tensor, jump: float, r: int) -> torch.Tensor:
    """:func:`torch_arelief.image.curvature._occlusion_band` on the numba path (equal: counts,
    not floats)."""
    f = fg.detach().contiguous().numpy()
    dt = np.float64 if depth.dtype == torch.float64 else np.float32
    d = depth.detach().to(torch.float64 if dt is np.float64 else torch.float32).contiguous().numpy()
    hor = np.empty(f.shape, np.int32)
    out = np.empty(f.shape, np.bool_)
    k_band(f, d, dt(jump), int(r), hor, out)
    return torch.from_numpy(out)


def core_fast(
    normal: torch.Tensor,
    mask: torch.Tensor,
    depth: torch.Tensor | None,
    a: Any,
    b: Any,
    ex: float,
    grazing: float,
    jump: float,
    tolerance: float = float("inf"),
    units: int = 0,
    scale: float = 1.0,
) -> tuple[torch.Tensor, torch.Tensor, dict[str, float]]:
    """``(k (B, 2, H, W), ok (B, 1, H, W) bool, stats)`` as the torch core (without smoothing or
    the occlusion band); ``stats`` counts the bad values the torch checks would reject.

    ``units``: 0 leaves ``k`` in inverse pixels; 1 converts to inverse mesh units with a
    perspective camera (``k * scale / depth``, ``scale = fy``); 2 multiplies by ``scale``
    (orthographic: one over the pixel size). Fused here because the same conversion in torch
    ops costs several full passes over the image."""
    if units not in (0, 1, 2) or (units == 1 and depth is None):
        raise ParameterError(f"units: expected 0, 1 (with depth) or 2, got {units}")
    B, _, H, W = normal.shape
    dt = np.float64 if normal.dtype == torch.float64 else np.float32
    n = normal.detach().contiguous().numpy()
    mk = mask.detach().to(normal.dtype).contiguous().numpy()
    d = depth.detach().to(normal.dtype).contiguous().numpy() if depth is not None else np.ones((1, 1, 1, W), dt)
    av = (
        a.detach().reshape(-1).to(normal.dtype).contiguous().numpy()
        if isinstance(a, torch.Tensor)
        else np.full(W, float(a), dt)
    )
    bv = (
        b.detach().reshape(-1).to(normal.dtype).contiguous().numpy()
        if isinstance(b, torch.Tensor)
        else np.full(H, float(b), dt)
    )
    k = np.empty((B, 2, H, W), dt)
    ok = np.empty((B, 1, H, W), np.bool_)
    blocks = B * ((H + ROWS_PER_BLOCK - 1) // ROWS_PER_BLOCK)
    counts = np.zeros((blocks, 3), np.int64)
    # a tuple: values, not memory the vectoriser must alias-check; in the input's dtype, so float32
    # stays float32 (0, 1/2, 1, 2, the floor of |n|^2, mask threshold 0.5 is cst[1])
    cst = (dt(0.0), dt(0.5), dt(1.0), dt(2.0), dt(1e-24))
    tol = min(float(tolerance), 1e30)
    lo2, hi2 = max(1.0 - tol, 0.0) ** 2, min((1.0 + tol) ** 2, 1e30)
    k_shape(
        n,
        mk,
        d,
        depth is not None,
        av,
        bv,
        dt(ex),
        dt(grazing * grazing),
        dt(jump),
        dt(lo2),
        dt(hi2),
        cst,
        ROWS_PER_BLOCK,
        k,
        ok,
        counts,
        units == 1,
        dt(scale if units else 1.0),
    )
    c = counts.sum(0).astype(np.float64)
    worst = 0.0
    if c[0] > 0:  # the error path only: the worst deviation for the message
        length = np.sqrt((n.astype(np.float64) ** 2).sum(1, keepdims=True))
        fgm = (mk > 0.5) & np.isfinite(length)
        worst = float(np.where(fgm, np.abs(length - 1.0), 0.0).max())
    stats = {
        "off_unit": float(c[0]),
        "worst_deviation": worst,
        "depth_nan_or_negative": float(c[1]),
        "depth_bad_foreground": float(c[2]),
    }
    return torch.from_numpy(k), torch.from_numpy(ok), stats
