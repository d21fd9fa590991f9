"""The numba kernels behind :mod:`torch_arelief._fast` (imported on first use: numba is the ``fast`` extra).

Layout: images are channels-first numpy views of the torch tensors; the stack
``X = [m, m n]`` lives on the image grown by one zero pixel (``Hp = H + 2``,
``Wp = W + 2``). The forward kernels run in strips of ``STRIP`` output rows,
one strip at a time per thread (strips dealt round-robin), so that everything
between the inputs and the output pixels stays in the core's cache:

1. the strip prepares its own rows of ``X`` (its rows, the two the central
   differences need, and ``r`` more above and below), the extent of each
   row's non-zero mask and a run of pixels where ``m = 1``;
2. the vertical Gaussian of those rows, only on the columns the rows cover
   (outside, ``X`` is 0), into a buffer padded by ``r`` zeros left and right;
3. per row, the horizontal Gaussian and the normalisation. Where the whole
   kernel window lies in runs of ones (the inside of an object), the mass is
   the constant ``M = ch`` (the filter's sum, squared): there the kernels
   neither filter ``M`` nor divide, and keep ``ch n~ = F``; elsewhere
   ``ch F / max(M, eps)``. The ``1 / ch^2`` is folded into ``|J|^2``;
4. per output row, the central differences, ``L`` and what the layer does with
   it (the cel kernel skips the background outside the row's extent; its ARM
   lookup reads each texel's bilinear patch, two complex numbers, see
   :func:`pack_quads`).

The FIR loops are written out for blocks of four symmetric tap pairs (the first
block fused with the centre tap) so that each pass over a row does eight loads
per store; the loops index pre-offset 1-D views with the bare loop variable so
that LLVM vectorises them. Scalars arrive typed like the arrays, and constants
are made from them (a float64 literal, or ``x * 4``, silently promotes a
float32 loop to float64: measured 2x on the lookup loop).

Longer kernels run at half resolution (:func:`half_stack`, the strips again,
:func:`upsample_curvedness`, :func:`cel_from_l`; see ``_fast._two_level``).

The descriptor layer ``S = D tanh(L / L0)`` (:func:`torch_arelief.apparent_relief`) has its own
fused forward, :func:`relief_strips` (and :func:`relief_from_l` at half resolution): the cel
kernel's strips without the ARM lookup, writing the two channels of ``S``.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

# Keep NaN/inf semantics (no nnan/ninf): the kernels test finiteness to contain broken normals.
FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}
_hjit = nb.njit(fastmath=FASTMATH, cache=True, nogil=True, error_model="numpy")
_pjit = nb.njit(fastmath=FASTMATH, cache=True, parallel=True, nogil=True, error_model="numpy")
#: Output rows per strip of the fused forward kernels.
STRIP = 32
#: Strips per block: a thread runs the strips of a block in order, each one preparing only the rows
#: its window adds to the previous one's (blocks are dealt to the threads round-robin).
BLOCK = 4
#: Column block of the vertical FIR pass: whole rows up to this width (measured: smaller blocks
#: cost more in per-call overhead than they gain in L1 hits).
COLUMN_BLOCK = 2048


@_hjit
def prepare_row(normal, mask, i, X, xr, E, extent, zero, one):  # pragma: no cover - numba
    # X[:, xr, 1:W + 1] = [m, m n] of image row i (0 where a normal or the mask is not finite),
    # or zeros for a row outside the image. Returns (lo, hi, f0, f1): the row's extent [lo, hi) of
    # pixels with mask != 0 (empty: lo >= hi; X is 0 outside it), also written to E[i] when
    # `extent`, and a run [f0, f1) inside it where X[0] == 1 (the whole extent when it is all ones,
    # else the run through its middle; may be empty)
    H, W = mask.shape
    x0 = X[0, xr, 1 : W + 1]
    x1 = X[1, xr, 1 : W + 1]
    x2 = X[2, xr, 1 : W + 1]
    x3 = X[3, xr, 1 : W + 1]
    if i < 0 or i >= H:
        for j in range(W):
            x0[j] = zero
            x1[j] = zero
            x2[j] = zero
            x3[j] = zero
        return W, W, W, W
    n0 = normal[0, i]
    n1 = normal[1, i]
    n2 = normal[2, i]
    mi = mask[i]
    for j in range(W):  # the whole row: measured faster than the extent and fills apart
        nx = n0[j]
        ny = n1[j]
        nz = n2[j]
        mm = mi[j]
        ok = math.isfinite(nx) & math.isfinite(ny) & math.isfinite(nz) & math.isfinite(mm)  # no branches
        x0[j] = mm if ok else zero
        x1[j] = mm * nx if ok else zero
        x2[j] = mm * ny if ok else zero
        x3[j] = mm * nz if ok else zero
    lo = W
    for j in range(W):
        if mi[j] != 0:  # NaN counts: the layer's output there is not the background
            lo = j
            break
    hi = lo
    for j in range(W - 1, lo - 1, -1):
        if mi[j] != 0:
            hi = j + 1
            break
    if extent:
        E[i, 0] = lo
        E[i, 1] = hi
    if hi <= lo:
        return lo, hi, W, W
    inside = x0[lo:hi]
    others = 0  # pixels of the extent that are not 1 (a count: it vectorises, a search does not)
    for j in range(hi - lo):
        others += 1 if inside[j] != one else 0
    if others == 0:
        return lo, hi, lo, hi
    mid = (lo + hi) // 2
    f0 = lo
    for j in range(mid - 1, lo - 1, -1):
        if x0[j] != one:
            f0 = j + 1
            break
    f1 = hi
    for j in range(mid, hi):
        if x0[j] != one:
            f1 = j
            break
    return lo, hi, f0, f1


@_pjit
def prepare(normal, mask, X, E, zero, one):  # pragma: no cover - numba
    # the whole stack X (4, H + 2, W + 2), zero on its one-pixel ring, and the row extents E (H, 2)
    H = mask.shape[0]
    for i in nb.prange(H):
        prepare_row(normal, mask, i, X, i + 1, E, True, zero, one)


@_hjit
def prepare_window(normal, mask, i0, i1, r, XS, E, RE, first, ph, zero, one):  # pragma: no cover - numba
    # The rows the strip's vertical pass reads, grown rows i0 - r + l for l in [0, i1 - i0 + 2 + 2r),
    # in the ring XS of R rows (logical row l stored at (ph + l) % R). `first`: prepare them all;
    # otherwise the window slid by STRIP rows since the previous strip and only the rows past its
    # end are new. RE (R, 4) keeps, per stored row, its extent and its run of ones (prepare_row;
    # image columns), E (H, 2) the extents of the image rows.
    # Returns the grown columns [c0, c1) outside which all the window's rows are 0.
    W = mask.shape[1]
    R = XS.shape[1]
    n = i1 - i0 + 2 + 2 * r
    start = 0 if first else 2 + 2 * r
    for l in range(start, n):
        i = i0 - r + l - 1  # image row of grown row i0 - r + l
        p = _wrap(ph + l, R)
        lo, hi, f0, f1 = prepare_row(normal, mask, i, XS, p, E, True, zero, one)
        RE[p, 0] = lo
        RE[p, 1] = hi
        RE[p, 2] = f0
        RE[p, 3] = f1
    lo_u = W
    hi_u = 0
    for l in range(n):
        p = _wrap(ph + l, R)
        if RE[p, 1] > RE[p, 0]:
            lo_u = min(lo_u, RE[p, 0])
            hi_u = max(hi_u, RE[p, 1])
    return lo_u + 1, hi_u + 1


# ----------------------------------------------------------------------------- FIR rows
@_hjit
def _wrap(x, R):  # pragma: no cover - numba
    # x % R for 0 <= x < 2R (the ring's row indices; an integer division costs ~20 cycles)
    return x - R if x >= R else x


@_hjit
def vrow_fast(X, c, y, g, r, j0, j1, dst, ph, R):  # pragma: no cover - numba
    # rows y - r .. y + r all present; row y is stored at (ph + y) % R (a ring of R rows;
    # 0 <= ph + y - r and ph + y + r < 2R)
    n = j1 - j0
    g0 = g[r]
    yy = ph + y
    x0 = X[c, _wrap(yy, R), j0:j1]
    p = min(r, 4)
    if p == 1:
        w1 = g[r + 1]
        a1 = X[c, _wrap(yy - 1, R), j0:j1]
        b1 = X[c, _wrap(yy + 1, R), j0:j1]
        for j in range(n):
            dst[j] = g0 * x0[j] + (w1 * (a1[j] + b1[j]))
    elif p == 2:
        w1 = g[r + 1]
        w2 = g[r + 2]
        a1 = X[c, _wrap(yy - 1, R), j0:j1]
        b1 = X[c, _wrap(yy + 1, R), j0:j1]
        a2 = X[c, _wrap(yy - 2, R), j0:j1]
        b2 = X[c, _wrap(yy + 2, R), j0:j1]
        for j in range(n):
            dst[j] = g0 * x0[j] + (w1 * (a1[j] + b1[j]) + w2 * (a2[j] + b2[j]))
    elif p == 3:
        w1 = g[r + 1]
        w2 = g[r + 2]
        w3 = g[r + 3]
        a1 = X[c, _wrap(yy - 1, R), j0:j1]
        b1 = X[c, _wrap(yy + 1, R), j0:j1]
        a2 = X[c, _wrap(yy - 2, R), j0:j1]
        b2 = X[c, _wrap(yy + 2, R), j0:j1]
        a3 = X[c, _wrap(yy - 3, R), j0:j1]
        b3 = X[c, _wrap(yy + 3, R), j0:j1]
        for j in range(n):
            dst[j] = g0 * x0[j] + ((w1 * (a1[j] + b1[j]) + w2 * (a2[j] + b2[j])) + w3 * (a3[j] + b3[j]))
    else:
        w1 = g[r + 1]
        w2 = g[r + 2]
        w3 = g[r + 3]
        w4 = g[r + 4]
        a1 = X[c, _wrap(yy - 1, R), j0:j1]
        b1 = X[c, _wrap(yy + 1, R), j0:j1]
        a2 = X[c, _wrap(yy - 2, R), j0:j1]
        b2 = X[c, _wrap(yy + 2, R), j0:j1]
        a3 = X[c, _wrap(yy - 3, R), j0:j1]
        b3 = X[c, _wrap(yy + 3, R), j0:j1]
        a4 = X[c, _wrap(yy - 4, R), j0:j1]
        b4 = X[c, _wrap(yy + 4, R), j0:j1]
        for j in range(n):
            dst[j] = g0 * x0[j] + (
                (w1 * (a1[j] + b1[j]) + w2 * (a2[j] + b2[j])) + (w3 * (a3[j] + b3[j]) + w4 * (a4[j] + b4[j]))
            )
    k = p + 1
    while k + 3 <= r:
        w1 = g[r + k]
        w2 = g[r + k + 1]
        w3 = g[r + k + 2]
        w4 = g[r + k + 3]
        a1 = X[c, _wrap(yy - k, R), j0:j1]
        b1 = X[c, _wrap(yy + k, R), j0:j1]
        a2 = X[c, _wrap(yy - k - 1, R), j0:j1]
        b2 = X[c, _wrap(yy + k + 1, R), j0:j1]
        a3 = X[c, _wrap(yy - k - 2, R), j0:j1]
        b3 = X[c, _wrap(yy + k + 2, R), j0:j1]
        a4 = X[c, _wrap(yy - k - 3, R), j0:j1]
        b4 = X[c, _wrap(yy + k + 3, R), j0:j1]
        for j in range(n):
            dst[j] += (w1 * (a1[j] + b1[j]) + w2 * (a2[j] + b2[j])) + (w3 * (a3[j] + b3[j]) + w4 * (a4[j] + b4[j]))
        k += 4
    while k + 1 <= r:
        w1 = g[r + k]
        w2 = g[r + k + 1]
        a1 = X[c, _wrap(yy - k, R), j0:j1]
        b1 = X[c, _wrap(yy + k, R), j0:j1]
        a2 = X[c, _wrap(yy - k - 1, R), j0:j1]
        b2 = X[c, _wrap(yy + k + 1, R), j0:j1]
        for j in range(n):
            dst[j] += w1 * (a1[j] + b1[j]) + w2 * (a2[j] + b2[j])
        k += 2
    if k <= r:
        w1 = g[r + k]
        a1 = X[c, _wrap(yy - k, R), j0:j1]
        b1 = X[c, _wrap(yy + k, R), j0:j1]
        for j in range(n):
            dst[j] += w1 * (a1[j] + b1[j])


@_hjit
def vrow(X, c, y, g, r, j0, j1, dst, ph, R):  # pragma: no cover - numba
    # dst[:] = sum_k g[r + k] X[c, y + k, j0:j1], zero outside the R rows of X; row y is stored
    # at (ph + y) % R (ph = 0, R = X.shape[1] for a plain array)
    if y - r >= 0 and y + r < R:
        vrow_fast(X, c, y, g, r, j0, j1, dst, ph, R)
        return
    n = j1 - j0
    g0 = g[r]
    x0 = X[c, (ph + y) % R, j0:j1]
    for j in range(n):
        dst[j] = g0 * x0[j]
    for k in range(1, r + 1):
        w = g[r + k]
        if y - k >= 0:
            a = X[c, (ph + y - k) % R, j0:j1]
            for j in range(n):
                dst[j] += w * a[j]
        if y + k < R:
            b = X[c, (ph + y + k) % R, j0:j1]
            for j in range(n):
                dst[j] += w * b[j]


@_hjit
def hrow(src, g, r, dst):  # pragma: no cover - numba
    # src: the row with r zeros on each side; dst[j] = sum_k g[r + k] src[r + j + k]
    # (few slices, read at constant offsets: a slice per tap costs a reference count each,
    # measured 250 ns per call against 50; constant offsets keep the loops vectorised)
    n = dst.shape[0]
    g0 = g[r]
    p = min(r, 4)
    s = src[r - p : r + p + n]  # tap d of output j at s[j + p -+ d]
    if p == 1:
        w1 = g[r + 1]
        for j in range(n):
            dst[j] = g0 * s[j + 1] + (w1 * (s[j] + s[j + 2]))
    elif p == 2:
        w1 = g[r + 1]
        w2 = g[r + 2]
        for j in range(n):
            dst[j] = g0 * s[j + 2] + (w1 * (s[j + 1] + s[j + 3]) + w2 * (s[j] + s[j + 4]))
    elif p == 3:
        w1 = g[r + 1]
        w2 = g[r + 2]
        w3 = g[r + 3]
        for j in range(n):
            dst[j] = g0 * s[j + 3] + (
                (w1 * (s[j + 2] + s[j + 4]) + w2 * (s[j + 1] + s[j + 5])) + w3 * (s[j] + s[j + 6])
            )
    else:
        w1 = g[r + 1]
        w2 = g[r + 2]
        w3 = g[r + 3]
        w4 = g[r + 4]
        for j in range(n):
            dst[j] = g0 * s[j + 4] + (
                (w1 * (s[j + 3] + s[j + 5]) + w2 * (s[j + 2] + s[j + 6]))
                + (w3 * (s[j + 1] + s[j + 7]) + w4 * (s[j] + s[j + 8]))
            )
    k = p + 1
    while k + 3 <= r:  # taps k .. k + 3: left ones in a = src[r - k - 3:], right ones in b = src[r + k:]
        w1 = g[r + k]
        w2 = g[r + k + 1]
        w3 = g[r + k + 2]
        w4 = g[r + k + 3]
        a = src[r - k - 3 : r - k + 1 + n]
        b = src[r + k : r + k + 4 + n]
        for j in range(n):
            dst[j] += (w1 * (a[j + 3] + b[j]) + w2 * (a[j + 2] + b[j + 1])) + (
                w3 * (a[j + 1] + b[j + 2]) + w4 * (a[j] + b[j + 3])
            )
        k += 4
    while k + 1 <= r:  # taps k, k + 1
        w1 = g[r + k]
        w2 = g[r + k + 1]
        a = src[r - k - 1 : r - k + 1 + n]
        b = src[r + k : r + k + 2 + n]
        for j in range(n):
            dst[j] += w1 * (a[j + 1] + b[j]) + w2 * (a[j] + b[j + 1])
        k += 2
    if k <= r:
        w1 = g[r + k]
        a = src[r - k : r - k + n]
        b = src[r + k : r + k + n]
        for j in range(n):
            dst[j] += w1 * (a[j] + b[j])


@_hjit
def vrow2(X, c, y, g, r, j0, j1, d0, d1, ph, R):  # pragma: no cover - numba
    # vrow_fast for the two rows y (into d0) and y + 1 (into d1) at once: each row loaded serves
    # both (measured 35-40 % faster than two calls); rows y - r .. y + 1 + r all present
    n = j1 - j0
    g0 = g[r]
    yy = ph + y
    p = min(r, 4)
    x0 = X[c, _wrap(yy, R), j0:j1]
    x1 = X[c, _wrap(yy + 1, R), j0:j1]
    if p == 1:
        w1 = g[r + 1]
        m1 = X[c, _wrap(yy - 1, R), j0:j1]
        p2 = X[c, _wrap(yy + 2, R), j0:j1]
        for j in range(n):
            a0 = x0[j]
            b1 = x1[j]
            d0[j] = g0 * a0 + w1 * (m1[j] + b1)
            d1[j] = g0 * b1 + w1 * (a0 + p2[j])
    elif p == 2:
        w1 = g[r + 1]
        w2 = g[r + 2]
        m1 = X[c, _wrap(yy - 1, R), j0:j1]
        m2 = X[c, _wrap(yy - 2, R), j0:j1]
        p2 = X[c, _wrap(yy + 2, R), j0:j1]
        p3 = X[c, _wrap(yy + 3, R), j0:j1]
        for j in range(n):
            a0 = x0[j]
            b1 = x1[j]
            a1 = m1[j]
            b2 = p2[j]
            d0[j] = g0 * a0 + (w1 * (a1 + b1) + w2 * (m2[j] + b2))
            d1[j] = g0 * b1 + (w1 * (a0 + b2) + w2 * (a1 + p3[j]))
    elif p == 3:
        w1 = g[r + 1]
        w2 = g[r + 2]
        w3 = g[r + 3]
        m1 = X[c, _wrap(yy - 1, R), j0:j1]
        m2 = X[c, _wrap(yy - 2, R), j0:j1]
        m3 = X[c, _wrap(yy - 3, R), j0:j1]
        p2 = X[c, _wrap(yy + 2, R), j0:j1]
        p3 = X[c, _wrap(yy + 3, R), j0:j1]
        p4 = X[c, _wrap(yy + 4, R), j0:j1]
        for j in range(n):
            a0 = x0[j]
            b1 = x1[j]
            a1 = m1[j]
            a2 = m2[j]
            b2 = p2[j]
            b3 = p3[j]
            d0[j] = g0 * a0 + ((w1 * (a1 + b1) + w2 * (a2 + b2)) + w3 * (m3[j] + b3))
            d1[j] = g0 * b1 + ((w1 * (a0 + b2) + w2 * (a1 + b3)) + w3 * (a2 + p4[j]))
    else:
        w1 = g[r + 1]
        w2 = g[r + 2]
        w3 = g[r + 3]
        w4 = g[r + 4]
        m1 = X[c, _wrap(yy - 1, R), j0:j1]
        m2 = X[c, _wrap(yy - 2, R), j0:j1]
        m3 = X[c, _wrap(yy - 3, R), j0:j1]
        m4 = X[c, _wrap(yy - 4, R), j0:j1]
        p2 = X[c, _wrap(yy + 2, R), j0:j1]
        p3 = X[c, _wrap(yy + 3, R), j0:j1]
        p4 = X[c, _wrap(yy + 4, R), j0:j1]
        p5 = X[c, _wrap(yy + 5, R), j0:j1]
        for j in range(n):
            a0 = x0[j]
            b1 = x1[j]
            a1 = m1[j]
            a2 = m2[j]
            a3 = m3[j]
            b2 = p2[j]
            b3 = p3[j]
            b4 = p4[j]
            d0[j] = g0 * a0 + ((w1 * (a1 + b1) + w2 * (a2 + b2)) + (w3 * (a3 + b3) + w4 * (m4[j] + b4)))
            d1[j] = g0 * b1 + ((w1 * (a0 + b2) + w2 * (a1 + b3)) + (w3 * (a2 + b4) + w4 * (a3 + p5[j])))
    k = p + 1
    while k + 3 <= r:  # taps k .. k + 3: rows yy + 1 - k .. yy - k - 3 and yy + k .. yy + k + 4
        w1 = g[r + k]
        w2 = g[r + k + 1]
        w3 = g[r + k + 2]
        w4 = g[r + k + 3]
        l0 = X[c, _wrap(yy + 1 - k, R), j0:j1]
        l1 = X[c, _wrap(yy - k, R), j0:j1]
        l2 = X[c, _wrap(yy - k - 1, R), j0:j1]
        l3 = X[c, _wrap(yy - k - 2, R), j0:j1]
        l4 = X[c, _wrap(yy - k - 3, R), j0:j1]
        q0 = X[c, _wrap(yy + k, R), j0:j1]
        q1 = X[c, _wrap(yy + k + 1, R), j0:j1]
        q2 = X[c, _wrap(yy + k + 2, R), j0:j1]
        q3 = X[c, _wrap(yy + k + 3, R), j0:j1]
        q4 = X[c, _wrap(yy + k + 4, R), j0:j1]
        for j in range(n):
            a1 = l1[j]
            a2 = l2[j]
            a3 = l3[j]
            b1 = q1[j]
            b2 = q2[j]
            b3 = q3[j]
            d0[j] += (w1 * (a1 + q0[j]) + w2 * (a2 + b1)) + (w3 * (a3 + b2) + w4 * (l4[j] + b3))
            d1[j] += (w1 * (l0[j] + b1) + w2 * (a1 + b2)) + (w3 * (a2 + b3) + w4 * (a3 + q4[j]))
        k += 4
    while k + 1 <= r:  # taps k, k + 1
        w1 = g[r + k]
        w2 = g[r + k + 1]
        l0 = X[c, _wrap(yy + 1 - k, R), j0:j1]
        l1 = X[c, _wrap(yy - k, R), j0:j1]
        l2 = X[c, _wrap(yy - k - 1, R), j0:j1]
        q0 = X[c, _wrap(yy + k, R), j0:j1]
        q1 = X[c, _wrap(yy + k + 1, R), j0:j1]
        q2 = X[c, _wrap(yy + k + 2, R), j0:j1]
        for j in range(n):
            a1 = l1[j]
            b1 = q1[j]
            d0[j] += w1 * (a1 + q0[j]) + w2 * (l2[j] + b1)
            d1[j] += w1 * (l0[j] + b1) + w2 * (a1 + q2[j])
        k += 2
    if k <= r:
        w1 = g[r + k]
        l0 = X[c, _wrap(yy + 1 - k, R), j0:j1]
        l1 = X[c, _wrap(yy - k, R), j0:j1]
        q0 = X[c, _wrap(yy + k, R), j0:j1]
        q1 = X[c, _wrap(yy + k + 1, R), j0:j1]
        for j in range(n):
            d0[j] += w1 * (l1[j] + q0[j])
            d1[j] += w1 * (l0[j] + q1[j])


@_hjit
def vstrip(X, g, r, y0, y1, c0, c1, V, ph, R, k0, k1):  # pragma: no cover - numba
    # V[k, l, r + c0:r + c1] = vertical FIR of channel k0 <= k < k1 of X at rows y0 + l, columns
    # c0:c1, block by block, two rows at a time where both have all their rows (X a ring of R rows
    # from ph, see vrow)
    for c in range(k0, k1):
        for j0 in range(c0, c1, COLUMN_BLOCK):
            j1 = min(j0 + COLUMN_BLOCK, c1)
            y = y0
            while y < y1:
                if y + 1 < y1 and y - r >= 0 and y + 1 + r < R:
                    vrow2(
                        X, c, y, g, r, j0, j1, V[c, y - y0, r + j0 : r + j1], V[c, y + 1 - y0, r + j0 : r + j1], ph, R
                    )
                    y += 2
                else:
                    vrow(X, c, y, g, r, j0, j1, V[c, y - y0, r + j0 : r + j1], ph, R)
                    y += 1


@_hjit
def scalerow(M, ch, eps_m, N, l, a, b):  # pragma: no cover - numba
    # N[:, l, a:b] *= ch / max(M, eps) (columns a:b of the smoothed mass M)
    m = M[a:b]
    n0 = N[0, l, a:b]
    n1 = N[1, l, a:b]
    n2 = N[2, l, a:b]
    for j in range(b - a):
        mm = m[j]
        s = ch / (mm if mm > eps_m else eps_m)
        n0[j] *= s
        n1[j] *= s
        n2[j] *= s


@_pjit
def fir(X, g, Y, WV):  # pragma: no cover - numba
    # the whole FIR Gaussian (zero padding): X -> Y, in strips; WV (threads, C, STRIP, Wp + 2r) zero pads
    C, Hp, Wp = X.shape
    r = (g.shape[0] - 1) // 2
    nt = WV.shape[0]
    ns = (Hp + STRIP - 1) // STRIP
    for t in nb.prange(nt):
        V = WV[t]
        for s in range(t, ns, nt):
            y0 = s * STRIP
            y1 = min(y0 + STRIP, Hp)
            vstrip(X, g, r, y0, y1, 0, Wp, V, 0, Hp, 0, C)
            for y in range(y0, y1):
                for c in range(C):
                    hrow(V[c, y - y0], g, r, Y[c, y])


# ----------------------------------------------------------------------------- fused forward
@_hjit
def strip_normals(XS, RE, g, r, i0, i1, c0, c1, ph, eps_m, one, cv, ch, V, Yt, N):  # pragma: no cover - numba
    # N[:, l] = ch * F / max(M, eps): the smoothed normals at grown rows i0 + l, l in [0, i1 - i0 + 2),
    # times ch, from the strip's window of the stack (grown rows i0 - r .., a ring from ph, see
    # prepare_window); only on the columns c0:c1 where the window is not 0, widened by r (N is 0
    # elsewhere). cv = the vertical pass of a column of ones (the sum of g), ch = cv * cv its
    # horizontal pass: where the whole (2r + 1)^2 window lies in runs of ones (RE[:, 2:4]), M = ch
    # and N = F, so neither the mass M nor the division is computed there.
    nr = i1 - i0 + 2
    Wp = N.shape[2]
    R = XS.shape[1]
    zero = one - one
    a = max(0, c0 - r)
    b = min(Wp, c1 + r)
    if c1 <= c0:
        a = b = 0
    for l in range(nr):
        for c in range(3):  # outside the window
            row = N[c, l]
            for j in range(a):
                row[j] = zero
            for j in range(b, Wp):
                row[j] = zero
    if b <= a:
        return
    vstrip(XS, g, r, r, r + nr, c0, c1, V, ph, R, 1, 4)  # the normal channels F
    m = Yt[0]
    for l in range(nr):
        # grown columns [f0, f1) where the 2r + 1 rows the vertical pass of row l reads are all 1
        f0 = c0
        f1 = c1
        for k in range(l, l + 2 * r + 1):
            p = _wrap(ph + k, R)
            f0 = max(f0, RE[p, 2] + 1)
            f1 = min(f1, RE[p, 3] + 1)
        if f1 <= f0:
            f0 = f1 = c1
        vm = V[0, l]  # padded index = grown column + r
        vrow(XS, 0, r + l, g, r, c0, f0, vm[r + c0 : r + f0], ph, R)
        vrow(XS, 0, r + l, g, r, f1, c1, vm[r + f1 : r + c1], ph, R)
        if f1 - f0 <= 4 * r:
            for j in range(r + f0, r + f1):
                vm[j] = cv
        else:  # only what the horizontal pass outside [f0 + r, f1 - r) reads
            for j in range(r + f0, r + f0 + 2 * r):
                vm[j] = cv
            for j in range(r + f1 - 2 * r, r + f1):
                vm[j] = cv
        for c in range(4):
            pad = V[c, l]  # zero where the horizontal pass reads beyond c0:c1
            for j in range(a, c0 + r):
                pad[j] = zero
            for j in range(c1 + r, b + 2 * r):
                pad[j] = zero
        for c in range(3):
            hrow(V[c + 1, l, a : b + 2 * r], g, r, N[c, l, a:b])
        z0 = max(a, f0 + r)  # the columns where M = ch: [z0, z1)
        z1 = min(b, f1 - r)
        if z1 <= z0:
            z0 = z1 = b
        if z0 > a:
            hrow(vm[a : z0 + 2 * r], g, r, m[a:z0])
            scalerow(m, ch, eps_m, N, l, a, z0)
        if b > z1:
            hrow(vm[z1 : b + 2 * r], g, r, m[z1:b])
            scalerow(m, ch, eps_m, N, l, z1, b)


@_hjit
def jacobian_sq(N, l, lo, hi, zero, sq):  # pragma: no cover - numba
    # sq[j - lo] = 4 |J|^2 at output row l of the strip, pixels lo <= j < hi (central differences
    # without the 1/2)
    n = hi - lo
    for j in range(n):
        sq[j] = zero
    for c in range(3):
        rgt = N[c, l + 1, lo + 2 : hi + 2]
        lft = N[c, l + 1, lo:hi]
        dn = N[c, l + 2, lo + 1 : hi + 1]
        up = N[c, l, lo + 1 : hi + 1]
        for j in range(n):
            jx = rgt[j] - lft[j]
            jy = dn[j] - up[j]
            sq[j] += jx * jx + jy * jy


@_pjit
def curv_strips(normal, mask, E, g, eps_m, eps2, quarter, L, WX, WR, WV, WY, WN, WS):  # pragma: no cover - numba
    # L (H, W) = |J|_F gated by the (contained) mask; each strip prepares its window of the stack
    # (in the ring WX[t], row extents in WR[t] and E)
    H, W = L.shape
    r = (g.shape[0] - 1) // 2
    nt = WV.shape[0]
    ns = (H + STRIP - 1) // STRIP
    zero = quarter - quarter
    one = (quarter + quarter) + (quarter + quarter)  # typed like the data: quarter * 4 would be float64
    cv = zero  # the vertical pass of a column of ones, and ch its horizontal pass (strip_normals)
    for k in range(g.shape[0]):
        cv += g[k]
    ch = cv * cv
    qn = quarter / (ch * ch)  # |J|^2 = sq * qn from N = ch n~
    for t in nb.prange(nt):
        N = WN[t]
        sq = WS[t, 0]
        ph = 0
        for s in range(t * BLOCK, ns):
            if (s // BLOCK) % nt != t:  # blocks of BLOCK strips, dealt round-robin
                continue
            i0 = s * STRIP
            i1 = min(i0 + STRIP, H)
            first = s % BLOCK == 0
            XS = WX[t]
            R = XS.shape[1]
            ph = 0 if first else (ph + STRIP) % R
            c0, c1 = prepare_window(normal, mask, i0, i1, r, XS, E, WR[t], first, ph, zero, one)
            off = r + 1 - i0
            strip_normals(XS, WR[t], g, r, i0, i1, c0, c1, ph, eps_m, one, cv, ch, WV[t], WY[t], N)
            for i in range(i0, i1):
                jacobian_sq(N, i - i0, 0, W, zero, sq)
                gi = XS[0, (ph + i + off) % R, 1 : W + 1]
                li = L[i]
                for j in range(W):
                    v = sq[j] * qn
                    li[j] = math.sqrt(v) if (v > eps2 and gi[j] > zero) else zero


@_hjit
def pack_quads(tex, P):  # pragma: no cover - numba
    # P (C, 2 th tw), complex: per texel (y, x), k = y tw + x, the bilinear patch between it and its
    # neighbours right and below (border clamping: past the last row / column is the last one),
    # v(fx, fy) = A + fx B + fy (C + fx D), as P[c, 2k] = A + iB and P[c, 2k + 1] = C + iD: a lookup
    # reads two adjacent complex numbers (measured 1.6x faster than four scalar corners)
    Cn, th, tw = tex.shape
    for c in range(Cn):
        for y in range(th):
            y1 = min(y + 1, th - 1)
            for x in range(tw):
                x1 = min(x + 1, tw - 1)
                q00 = tex[c, y, x]
                q01 = tex[c, y, x1]
                q10 = tex[c, y1, x]
                q11 = tex[c, y1, x1]
                k = y * tw + x
                P[c, 2 * k] = complex(q00, q01 - q00)
                P[c, 2 * k + 1] = complex(q10 - q00, (q11 - q10) - (q01 - q00))


@_pjit
def cel_strips(
    normal, mask, E, g, eps_m, eps2, quarter, inv_scale, tc, sx, sy, tw, conv, P, bg, out, WX, WR, WV, WY, WN, WS, WI
):  # pragma: no cover - numba
    # The cel layer: L -> tanh -> S -> bilinear ARM (border, align_corners) -> composite, row by
    # row; the stack as in curv_strips
    H, W = mask.shape
    r = (g.shape[0] - 1) // 2
    nt = WV.shape[0]
    ns = (H + STRIP - 1) // STRIP
    zero = quarter - quarter
    one = (quarter + quarter) + (quarter + quarter)  # typed like the data: quarter * 4 would be float64
    cv = zero  # the vertical pass of a column of ones, and ch its horizontal pass (strip_normals)
    for k in range(g.shape[0]):
        cv += g[k]
    ch = cv * cv
    qn = quarter / (ch * ch)  # |J|^2 = sq * qn from N = ch n~
    C = P.shape[0]
    Co = out.shape[0]
    # rational minimax tanh (as in Eigen; vectorises, unlike math.tanh), coefficients typed like the data
    c9 = tc[0]
    p1 = tc[1]
    p2 = tc[2]
    p3 = tc[3]
    p4 = tc[4]
    p5 = tc[5]
    p6 = tc[6]
    p7 = tc[7]
    q1 = tc[8]
    q2 = tc[9]
    q3 = tc[10]
    q4 = tc[11]
    tw2 = np.int32(tw + tw)  # row stride of the texture's patches (pack_quads: two per texel)
    for t in nb.prange(nt):
        N = WN[t]
        sq = WS[t, 0]
        fxs = WS[t, 1]
        fys = WS[t, 2]
        idx = WI[t]
        ph = 0
        for s in range(t * BLOCK, ns):
            if (s // BLOCK) % nt != t:  # blocks of BLOCK strips, dealt round-robin
                continue
            i0 = s * STRIP
            i1 = min(i0 + STRIP, H)
            first = s % BLOCK == 0
            XS = WX[t]
            R = XS.shape[1]
            ph = 0 if first else (ph + STRIP) % R
            c0, c1 = prepare_window(normal, mask, i0, i1, r, XS, E, WR[t], first, ph, zero, one)
            off = r + 1 - i0
            strip_normals(XS, WR[t], g, r, i0, i1, c0, c1, ph, eps_m, one, cv, ch, WV[t], WY[t], N)
            for i in range(i0, i1):
                lo = E[i, 0]
                hi = E[i, 1]
                mi = mask[i]
                for c in range(Co):  # the background outside the row's extent (mask 0 there)
                    o = out[c, i]
                    b = bg[c]
                    for j in range(lo):
                        o[j] = b
                    for j in range(max(lo, hi), W):
                        o[j] = b
                if hi <= lo:
                    continue
                n = hi - lo
                gi = XS[0, (ph + i + off) % R, 1 + lo : 1 + hi]
                c1 = conv[0, i, lo:hi]
                c2 = conv[1, i, lo:hi]
                l = i - i0  # the central differences of N (as jacobian_sq) in the same loop
                rx = N[0, l + 1, lo + 2 : hi + 2]
                lx = N[0, l + 1, lo:hi]
                dx = N[0, l + 2, lo + 1 : hi + 1]
                ux = N[0, l, lo + 1 : hi + 1]
                ry = N[1, l + 1, lo + 2 : hi + 2]
                ly = N[1, l + 1, lo:hi]
                dy = N[1, l + 2, lo + 1 : hi + 1]
                uy = N[1, l, lo + 1 : hi + 1]
                rz = N[2, l + 1, lo + 2 : hi + 2]
                lz = N[2, l + 1, lo:hi]
                dz = N[2, l + 2, lo + 1 : hi + 1]
                uz = N[2, l, lo + 1 : hi + 1]
                for j in range(n):
                    ax = rx[j] - lx[j]
                    bx = dx[j] - ux[j]
                    ay = ry[j] - ly[j]
                    by = dy[j] - uy[j]
                    az = rz[j] - lz[j]
                    bz = dz[j] - uz[j]
                    v = ((ax * ax + bx * bx) + (ay * ay + by * by) + (az * az + bz * bz)) * qn
                    z = min(max(math.sqrt(v) * inv_scale, -c9), c9)
                    z2 = z * z
                    th_ = (((((((p7 * z2 + p6) * z2 + p5) * z2 + p4) * z2 + p3) * z2 + p2) * z2 + p1) * z) / (
                        ((q4 * z2 + q3) * z2 + q2) * z2 + q1
                    )
                    ln = th_ if (v > eps2 and gi[j] > zero) else zero
                    d1 = c1[j]
                    d2 = c2[j]
                    s1 = d1 * ln if math.isfinite(d1) else zero  # non-finite D counts as planar
                    s2 = d2 * ln if math.isfinite(d2) else zero
                    x = min(max((s1 + one) * sx, zero), sx + sx)
                    y = min(max((one - s2) * sy, zero), sy + sy)
                    x0 = np.int32(x)
                    y0 = np.int32(y)
                    fxs[j] = x - np.float32(x0)  # exact: x0 < 2^24
                    fys[j] = y - np.float32(y0)
                    idx[j] = y0 * tw2 + (x0 + x0)
                mr = mi[lo:hi]
                for c in range(Co):
                    q = P[c if C > 1 else 0]
                    b = bg[c]
                    o = out[c, i, lo:hi]
                    for j in range(n):
                        fx = fxs[j]
                        fy = fys[j]
                        k = idx[j]
                        u = q[k]
                        w = q[k + 1]
                        v = (u.real + fx * u.imag) + fy * (w.real + fx * w.imag)
                        m = mr[j]
                        o[j] = v * m + b * (one - m)


@_pjit
def relief_strips(
    normal, mask, E, g, eps_m, eps2, quarter, inv_scale, tc, conv, out, WX, WR, WV, WY, WN, WS
):  # pragma: no cover - numba
    # The descriptor layer: L -> tanh -> S = D tanh(L / L0), out (2, H, W), 0 outside each row's
    # extent of mask != 0 and where L is 0; the stack, the strips and the tanh as in cel_strips
    # (written out here too, on purpose: see cel_from_l)
    H, W = mask.shape
    r = (g.shape[0] - 1) // 2
    nt = WV.shape[0]
    ns = (H + STRIP - 1) // STRIP
    zero = quarter - quarter
    one = (quarter + quarter) + (quarter + quarter)  # typed like the data: quarter * 4 would be float64
    cv = zero
    for k in range(g.shape[0]):
        cv += g[k]
    ch = cv * cv
    qn = quarter / (ch * ch)  # |J|^2 = sq * qn from N = ch n~
    c9 = tc[0]
    p1 = tc[1]
    p2 = tc[2]
    p3 = tc[3]
    p4 = tc[4]
    p5 = tc[5]
    p6 = tc[6]
    p7 = tc[7]
    q1 = tc[8]
    q2 = tc[9]
    q3 = tc[10]
    q4 = tc[11]
    for t in nb.prange(nt):
        N = WN[t]
        ph = 0
        for s in range(t * BLOCK, ns):
            if (s // BLOCK) % nt != t:  # blocks of BLOCK strips, dealt round-robin
                continue
            i0 = s * STRIP
            i1 = min(i0 + STRIP, H)
            first = s % BLOCK == 0
            XS = WX[t]
            R = XS.shape[1]
            ph = 0 if first else (ph + STRIP) % R
            c0, c1 = prepare_window(normal, mask, i0, i1, r, XS, E, WR[t], first, ph, zero, one)
            off = r + 1 - i0
            strip_normals(XS, WR[t], g, r, i0, i1, c0, c1, ph, eps_m, one, cv, ch, WV[t], WY[t], N)
            for i in range(i0, i1):
                lo = E[i, 0]
                hi = E[i, 1]
                o1 = out[0, i]
                o2 = out[1, i]
                for j in range(lo):
                    o1[j] = zero
                    o2[j] = zero
                for j in range(max(lo, hi), W):
                    o1[j] = zero
                    o2[j] = zero
                if hi <= lo:
                    continue
                n = hi - lo
                gi = XS[0, (ph + i + off) % R, 1 + lo : 1 + hi]
                c1_ = conv[0, i, lo:hi]
                c2_ = conv[1, i, lo:hi]
                s1 = out[0, i, lo:hi]
                s2 = out[1, i, lo:hi]
                l = i - i0
                rx = N[0, l + 1, lo + 2 : hi + 2]
                lx = N[0, l + 1, lo:hi]
                dx = N[0, l + 2, lo + 1 : hi + 1]
                ux = N[0, l, lo + 1 : hi + 1]
                ry = N[1, l + 1, lo + 2 : hi + 2]
                ly = N[1, l + 1, lo:hi]
                dy = N[1, l + 2, lo + 1 : hi + 1]
                uy = N[1, l, lo + 1 : hi + 1]
                rz = N[2, l + 1, lo + 2 : hi + 2]
                lz = N[2, l + 1, lo:hi]
                dz = N[2, l + 2, lo + 1 : hi + 1]
                uz = N[2, l, lo + 1 : hi + 1]
                for j in range(n):
                    ax = rx[j] - lx[j]
                    bx = dx[j] - ux[j]
                    ay = ry[j] - ly[j]
                    by = dy[j] - uy[j]
                    az = rz[j] - lz[j]
                    bz = dz[j] - uz[j]
                    v = ((ax * ax + bx * bx) + (ay * ay + by * by) + (az * az + bz * bz)) * qn
                    z = min(max(math.sqrt(v) * inv_scale, -c9), c9)
                    z2 = z * z
                    th_ = (((((((p7 * z2 + p6) * z2 + p5) * z2 + p4) * z2 + p3) * z2 + p2) * z2 + p1) * z) / (
                        ((q4 * z2 + q3) * z2 + q2) * z2 + q1
                    )
                    ln = th_ if (v > eps2 and gi[j] > zero) else zero
                    d1 = c1_[j]
                    d2 = c2_[j]
                    s1[j] = d1 * ln if math.isfinite(d1) else zero  # non-finite D counts as planar
                    s2[j] = d2 * ln if math.isfinite(d2) else zero


@_pjit
def relief_from_l(L, conv, mask, inv_scale, tc, out):  # pragma: no cover - numba
    # S = D tanh(L / L0) from a given curvedness L (H, W) (the half-resolution path); L is 0 on
    # the background already, so is S; non-finite D counts as planar
    H, W = mask.shape
    zero = inv_scale - inv_scale
    c9 = tc[0]
    p1 = tc[1]
    p2 = tc[2]
    p3 = tc[3]
    p4 = tc[4]
    p5 = tc[5]
    p6 = tc[6]
    p7 = tc[7]
    q1 = tc[8]
    q2 = tc[9]
    q3 = tc[10]
    q4 = tc[11]
    for i in nb.prange(H):
        li = L[i]
        c1 = conv[0, i]
        c2 = conv[1, i]
        o1 = out[0, i]
        o2 = out[1, i]
        for j in range(W):
            z = min(max(li[j] * inv_scale, -c9), c9)
            z2 = z * z
            ln = (((((((p7 * z2 + p6) * z2 + p5) * z2 + p4) * z2 + p3) * z2 + p2) * z2 + p1) * z) / (
                ((q4 * z2 + q3) * z2 + q2) * z2 + q1
            )
            d1 = c1[j]
            d2 = c2[j]
            o1[j] = d1 * ln if math.isfinite(d1) else zero
            o2[j] = d2 * ln if math.isfinite(d2) else zero


@_pjit
def counter_stack(normal, mask, relief, X, zero, one):  # pragma: no cover - numba
    # X (5, H, W) = [m, m n, m clamp(r, 0, 1)]: what counter-shading at a scale averages first
    H, W = mask.shape
    for i in nb.prange(H):
        mi = mask[i]
        ri = relief[i]
        for j in range(W):
            mm = mi[j]
            X[0, i, j] = mm
            X[1, i, j] = mm * normal[0, i, j]
            X[2, i, j] = mm * normal[1, i, j]
            X[3, i, j] = mm * normal[2, i, j]
            X[4, i, j] = mm * min(max(ri[j], zero), one)


@_pjit
def counter_mid(Y, mask, light, eps_m, Z):  # pragma: no cover - numba
    # From Y = G * [m, m n, m r]: n_s = normalize(F / M), r_s = G * (m r) / M, d_s = clamp(n_s . l, 0, 1),
    # I = (1 - r_s) d_s + r_s (1 - d_s); Z (1, H, W) = m I (the second average's numerator)
    H, W = mask.shape
    zero = eps_m - eps_m
    one = zero + 1
    lx = light[0]
    ly = light[1]
    lz = light[2]
    for i in nb.prange(H):
        mi = mask[i]
        for j in range(W):
            mass = max(Y[0, i, j], eps_m)
            fx = Y[1, i, j]
            fy = Y[2, i, j]
            fz = Y[3, i, j]
            inv = one / math.sqrt(max(fx * fx + fy * fy + fz * fz, 1e-12 * one))
            d = min(max((fx * lx + fy * ly + fz * lz) * inv, zero), one)
            rs = Y[4, i, j] / mass
            Z[0, i, j] = mi[j] * ((one - rs) * d + rs * (one - d))


@_hjit
def contained_row(normal, mask, i, zero, t):  # pragma: no cover - numba
    # t (4, >= W) = [m, m n] of image row i, 0 where a normal or the mask is not finite
    W = mask.shape[1]
    n0 = normal[0, i]
    n1 = normal[1, i]
    n2 = normal[2, i]
    mi = mask[i]
    t0 = t[0]
    t1 = t[1]
    t2 = t[2]
    t3 = t[3]
    for j in range(W):
        nx = n0[j]
        ny = n1[j]
        nz = n2[j]
        mm = mi[j]
        ok = math.isfinite(nx) & math.isfinite(ny) & math.isfinite(nz) & math.isfinite(mm)
        t0[j] = mm if ok else zero
        t1[j] = mm * nx if ok else zero
        t2[j] = mm * ny if ok else zero
        t3[j] = mm * nz if ok else zero


@_pjit
def half_stack(normal, mask, nh, mh, zero, one, nt):  # pragma: no cover - numba
    # The half-resolution image of the two-level curvedness: X = [m, m n] (0 where not finite)
    # averaged over 2x2 blocks (the image padded with zeros to even sizes); mh = the mean of m,
    # nh = the mean of m n over mh (0 where mh = 0).
    H, W = mask.shape
    Hh, Wh = mh.shape
    quarter = (one / (one + one)) / (one + one)  # typed like the data (one / 4 would be float64)
    for t in nb.prange(nt):
        T = np.zeros((2, 4, 2 * Wh), dtype=mh.dtype)  # two image rows, padded to an even width
        S = np.empty((4, Wh), dtype=mh.dtype)
        for I in range(t, Hh, nt):
            for q in range(2):
                if 2 * I + q < H:
                    contained_row(normal, mask, 2 * I + q, zero, T[q])
                else:
                    for c in range(4):
                        row = T[q, c]
                        for j in range(2 * Wh):
                            row[j] = zero
            for c in range(4):
                a = T[0, c]
                b = T[1, c]
                sc = S[c]
                for J in range(Wh):
                    sc[J] = (a[2 * J] + a[2 * J + 1]) + (b[2 * J] + b[2 * J + 1])
            s0 = S[0]
            m_o = mh[I]
            for J in range(Wh):
                m_o[J] = s0[J] * quarter
            for c in range(3):
                sc = S[c + 1]
                o = nh[c, I]
                for J in range(Wh):
                    sm = s0[J]
                    o[J] = sc[J] / sm if sm > zero else zero  # the 1/4 of the means cancels


@_pjit
def upsample_curvedness(lh, mh, normal, mask, L, one, nt):  # pragma: no cover - numba
    # L = 1/2 up(lh) / up(mh > 0) on the pixels with a (finite) mask > 0, 0 elsewhere; up = bilinear
    # doubling with half-pixel centres and border clamping (torch's align_corners=False): fine
    # pixel 2k takes 1/4 of coarse k - 1 and 3/4 of k, pixel 2k + 1 3/4 of k and 1/4 of k + 1.
    H, W = mask.shape
    Hh, Wh = lh.shape
    zero = one - one
    half = one / (one + one)  # typed like the data (one / 2 would be float64)
    quarter = half * half
    three = one - quarter
    for t in nb.prange(nt):
        A = np.empty(Wh, dtype=lh.dtype)
        G = np.empty(Wh, dtype=lh.dtype)
        NUM = np.empty(2 * Wh, dtype=lh.dtype)
        DEN = np.empty(2 * Wh, dtype=lh.dtype)
        for i in range(t, H, nt):
            k = i // 2
            if i % 2 == 0:
                r0 = max(k - 1, 0)
                r1 = k
                wy = three if k > 0 else one  # weight of r1
            else:
                r0 = k
                r1 = min(k + 1, Hh - 1)
                wy = quarter
            a0 = lh[r0]
            a1 = lh[r1]
            b0 = mh[r0]
            b1 = mh[r1]
            for J in range(Wh):
                A[J] = (one - wy) * a0[J] + wy * a1[J]
                G[J] = (one - wy) * (one if b0[J] > zero else zero) + wy * (one if b1[J] > zero else zero)
            NUM[0] = A[0]
            DEN[0] = G[0]
            for J in range(1, Wh):
                NUM[2 * J] = quarter * A[J - 1] + three * A[J]
                DEN[2 * J] = quarter * G[J - 1] + three * G[J]
            for J in range(Wh - 1):
                NUM[2 * J + 1] = three * A[J] + quarter * A[J + 1]
                DEN[2 * J + 1] = three * G[J] + quarter * G[J + 1]
            NUM[2 * Wh - 1] = A[Wh - 1]
            DEN[2 * Wh - 1] = G[Wh - 1]
            out = L[i]
            mi = mask[i]
            n0 = normal[0, i]
            n1 = normal[1, i]
            n2 = normal[2, i]
            for j in range(W):
                mm = mi[j]
                ok = math.isfinite(n0[j]) & math.isfinite(n1[j]) & math.isfinite(n2[j]) & math.isfinite(mm)
                d = DEN[j]
                out[j] = half * NUM[j] / d if (ok & (mm > zero) & (d > zero)) else zero


@_hjit
def _up_rows(k, i, n):  # pragma: no cover - numba
    # the two coarse rows of the bilinear doubling at fine row i = 2k or 2k + 1 (as in
    # upsample_curvedness) and the weight of the second in quarters: (r0, r1, 1, 3 or 4)
    if i % 2 == 0:
        return max(k - 1, 0), k, 3 if k > 0 else 4
    return k, min(k + 1, n - 1), 1


@_pjit
def upsample_backward(gL, mh, normal, mask, glh, T, one, nt):  # pragma: no cover - numba
    # The adjoint of upsample_curvedness w.r.t. lh: from dLoss/dL (gL, (H, W)) to dLoss/dlh
    # (glh, (Hh, Wh)). gNUM = 1/2 gL / DEN on the pixels upsample_curvedness writes, then the
    # transposed doubling: along the columns per fine row into T (H, Wh), then along the rows.
    H, W = mask.shape
    Hh, Wh = mh.shape
    zero = one - one
    half = one / (one + one)
    quarter = half * half
    three = one - quarter
    for t in nb.prange(nt):
        G = np.empty(Wh, dtype=gL.dtype)
        GN = np.empty(2 * Wh, dtype=gL.dtype)
        for i in range(t, H, nt):
            r0, r1, w = _up_rows(i // 2, i, Hh)
            wy = quarter if w == 1 else (three if w == 3 else one)  # typed like the data
            b0 = mh[r0]
            b1 = mh[r1]
            for J in range(Wh):
                G[J] = (one - wy) * (one if b0[J] > zero else zero) + wy * (one if b1[J] > zero else zero)
            mi = mask[i]
            n0 = normal[0, i]
            n1 = normal[1, i]
            n2 = normal[2, i]
            gi = gL[i]
            for j in range(2 * Wh):
                GN[j] = zero
            for j in range(W):
                J = j // 2
                if j == 0 or j == 2 * Wh - 1:
                    d = G[J]
                elif j % 2 == 0:
                    d = quarter * G[J - 1] + three * G[J]
                else:
                    d = three * G[J] + quarter * G[J + 1]
                mm = mi[j]
                ok = math.isfinite(n0[j]) & math.isfinite(n1[j]) & math.isfinite(n2[j]) & math.isfinite(mm)
                GN[j] = half * gi[j] / d if (ok & (mm > zero) & (d > zero)) else zero
            row = T[i]
            for J in range(Wh):
                row[J] = zero
            row[0] += GN[0]
            for J in range(1, Wh):  # NUM[2J] = 1/4 A[J - 1] + 3/4 A[J]
                row[J - 1] += quarter * GN[2 * J]
                row[J] += three * GN[2 * J]
            for J in range(Wh - 1):  # NUM[2J + 1] = 3/4 A[J] + 1/4 A[J + 1]
                row[J] += three * GN[2 * J + 1]
                row[J + 1] += quarter * GN[2 * J + 1]
            row[Wh - 1] += GN[2 * Wh - 1]
    for I in nb.prange(Hh):
        o = glh[I]
        for J in range(Wh):
            o[J] = zero
        for i in range(max(0, 2 * I - 2), min(H, 2 * I + 4)):
            r0, r1, w = _up_rows(i // 2, i, Hh)
            wy = quarter if w == 1 else (three if w == 3 else one)  # typed like the data
            row = T[i]
            if r0 == I:
                for J in range(Wh):
                    o[J] += (one - wy) * row[J]
            if r1 == I:
                for J in range(Wh):
                    o[J] += wy * row[J]


@_pjit
def half_stack_backward(normal, mask, nh, mh, gnh, gmh, gnormal, gmask, one, nt):  # pragma: no cover - numba
    # The adjoint of half_stack and of X = [m, m n] (0 where not finite): from dLoss/dnh, dLoss/dmh
    # to dLoss/dnormal, dLoss/dmask. nh = Xh[1:] / mh where mh > 0 (else 0), mh = Xh[0], Xh the 2x2
    # means of X: dXh_c = gnh_c / mh, dXh_0 = gmh - sum_c gnh_c nh_c / mh; each pixel of a block
    # takes 1/4 of its block's.
    H, W = mask.shape
    Hh, Wh = mh.shape
    zero = one - one
    quarter = (one / (one + one)) / (one + one)
    for t in nb.prange(nt):
        GX = np.empty((4, Wh), dtype=mh.dtype)
        for I in range(t, Hh, nt):
            m_ = mh[I]
            g0 = GX[0]
            gm_ = gmh[I]
            for J in range(Wh):
                g0[J] = gm_[J]
            for c in range(3):
                gc = GX[c + 1]
                gn_ = gnh[c, I]
                nn_ = nh[c, I]
                for J in range(Wh):
                    mm = m_[J]
                    inv = one / mm if mm > zero else zero
                    gc[J] = gn_[J] * inv * quarter
                    g0[J] -= gn_[J] * nn_[J] * inv
            for J in range(Wh):
                g0[J] *= quarter
            for q in range(2):
                i = 2 * I + q
                if i >= H:
                    break
                n0 = normal[0, i]
                n1 = normal[1, i]
                n2 = normal[2, i]
                mi = mask[i]
                o0 = gnormal[0, i]
                o1 = gnormal[1, i]
                o2 = gnormal[2, i]
                om = gmask[i]
                for j in range(W):
                    J = j // 2
                    nx = n0[j]
                    ny = n1[j]
                    nz = n2[j]
                    mm = mi[j]
                    ok = math.isfinite(nx) & math.isfinite(ny) & math.isfinite(nz) & math.isfinite(mm)
                    a1 = GX[1, J]
                    a2 = GX[2, J]
                    a3 = GX[3, J]
                    o0[j] = mm * a1 if ok else zero
                    o1[j] = mm * a2 if ok else zero
                    o2[j] = mm * a3 if ok else zero
                    om[j] = GX[0, J] + nx * a1 + ny * a2 + nz * a3 if ok else zero


@_pjit
def cel_from_l(L, conv, mask, inv_scale, tc, sx, sy, tw, P, bg, out, WS, WI):  # pragma: no cover - numba
    # The cel layer from a given curvedness L (H, W): tanh -> S -> bilinear ARM (border,
    # align_corners) -> composite, row by row; the background outside each row's extent of mask != 0.
    # (The loops are those of cel_strips, which computes L on the fly; written out in both, and the
    # strip driver in curv_strips and cel_strips, on purpose: as shared helpers, measured 5-10 % slower.)
    H, W = mask.shape
    nt = WS.shape[0]
    zero = inv_scale - inv_scale
    one = tc[0] / tc[0]
    C = P.shape[0]
    Co = out.shape[0]
    c9 = tc[0]
    p1 = tc[1]
    p2 = tc[2]
    p3 = tc[3]
    p4 = tc[4]
    p5 = tc[5]
    p6 = tc[6]
    p7 = tc[7]
    q1 = tc[8]
    q2 = tc[9]
    q3 = tc[10]
    q4 = tc[11]
    tw2 = np.int32(tw + tw)  # row stride of the texture's patches (pack_quads: two per texel)
    for t in nb.prange(nt):
        fxs = WS[t, 1]
        fys = WS[t, 2]
        idx = WI[t]
        for i in range(t, H, nt):
            mi = mask[i]
            lo = W
            for j in range(W):
                if mi[j] != 0:
                    lo = j
                    break
            hi = lo
            for j in range(W - 1, lo - 1, -1):
                if mi[j] != 0:
                    hi = j + 1
                    break
            for c in range(Co):
                o = out[c, i]
                b = bg[c]
                for j in range(lo):
                    o[j] = b
                for j in range(max(lo, hi), W):
                    o[j] = b
            if hi <= lo:
                continue
            n = hi - lo
            li = L[i, lo:hi]
            c1 = conv[0, i, lo:hi]
            c2 = conv[1, i, lo:hi]
            for j in range(n):
                z = min(max(li[j] * inv_scale, -c9), c9)
                z2 = z * z
                ln = (((((((p7 * z2 + p6) * z2 + p5) * z2 + p4) * z2 + p3) * z2 + p2) * z2 + p1) * z) / (
                    ((q4 * z2 + q3) * z2 + q2) * z2 + q1
                )
                d1 = c1[j]
                d2 = c2[j]
                s1 = d1 * ln if math.isfinite(d1) else zero
                s2 = d2 * ln if math.isfinite(d2) else zero
                x = min(max((s1 + one) * sx, zero), sx + sx)
                y = min(max((one - s2) * sy, zero), sy + sy)
                x0 = np.int32(x)
                y0 = np.int32(y)
                fxs[j] = x - np.float32(x0)
                fys[j] = y - np.float32(y0)
                idx[j] = y0 * tw2 + (x0 + x0)
            mr = mi[lo:hi]
            for c in range(Co):
                q = P[c if C > 1 else 0]
                b = bg[c]
                o = out[c, i, lo:hi]
                for j in range(n):
                    fx = fxs[j]
                    fy = fys[j]
                    k = idx[j]
                    u = q[k]
                    w = q[k + 1]
                    v = (u.real + fx * u.imag) + fy * (w.real + fx * w.imag)
                    m = mr[j]
                    o[j] = v * m + b * (one - m)


# ----------------------------------------------------------------------------- backward, G-buffer
@_pjit
def normalise(Y, eps_m, one, N):  # pragma: no cover - numba
    # N = F / max(M, eps) for the whole stack Y = [M, F]
    Wp = Y.shape[2]
    for i in nb.prange(Y.shape[1]):
        m = Y[0, i]
        f1 = Y[1, i]
        f2 = Y[2, i]
        f3 = Y[3, i]
        n0 = N[0, i]
        n1 = N[1, i]
        n2 = N[2, i]
        for j in range(Wp):
            mm = m[j]
            inv = one / (mm if mm > eps_m else eps_m)
            n0[j] = f1[j] * inv
            n1[j] = f2[j] * inv
            n2[j] = f3[j] * inv


@_pjit
def curv_backward(Y, N, X, gL, eps_m, eps2, half, A, GF, sq):  # pragma: no cover - numba
    # The adjoint of n~ = F / max(M, eps), J = central differences of n~, L = |J|: from dLoss/dL
    # (gL, (H, W)) to dLoss/d[M, F] (GF, (4, Hp, Wp)). A (6, Hp + 2, Wp + 2) holds dLoss/dJ on
    # the image grown by two pixels (its ring of two stays 0); sq (threads, >= 1, W) scratch.
    H, W = gL.shape
    Hp, Wp = H + 2, W + 2
    zero = half - half
    one = half + half
    nt = sq.shape[0]
    for t in nb.prange(nt):
        s = sq[t, 0]
        for i in range(t, H, nt):
            for j in range(W):
                s[j] = zero
            for c in range(3):
                rgt = N[c, i + 1, 2 : W + 2]
                lft = N[c, i + 1, 0:W]
                dn = N[c, i + 2, 1 : W + 1]
                up = N[c, i, 1 : W + 1]
                for j in range(W):
                    jx = half * (rgt[j] - lft[j])
                    jy = half * (dn[j] - up[j])
                    s[j] += jx * jx + jy * jy
            gate = X[0, i + 1, 1 : W + 1]
            gi = gL[i]
            for j in range(W):  # s <- dL/dJ scale: gL / L where L > 0, else 0
                v = s[j]
                s[j] = gi[j] / math.sqrt(v) if (v > eps2 and gate[j] > zero) else zero
            for c in range(3):
                rgt = N[c, i + 1, 2 : W + 2]
                lft = N[c, i + 1, 0:W]
                dn = N[c, i + 2, 1 : W + 1]
                up = N[c, i, 1 : W + 1]
                ax = A[c, i + 2, 2 : W + 2]
                ay = A[3 + c, i + 2, 2 : W + 2]
                for j in range(W):
                    ax[j] = s[j] * (half * (rgt[j] - lft[j]))
                    ay[j] = s[j] * (half * (dn[j] - up[j]))
    for y in nb.prange(Hp):
        m = Y[0, y]
        g0 = GF[0, y]
        for x in range(Wp):
            g0[x] = zero
        for c in range(3):
            # grown pixel (y, x) is A's (y + 1, x + 1); N[c, y, x] enters jx at x -+ 1 and jy at y -+ 1
            al = A[c, y + 1, 0:Wp]
            ar = A[c, y + 1, 2 : Wp + 2]
            au = A[3 + c, y, 1 : Wp + 1]
            ad = A[3 + c, y + 2, 1 : Wp + 1]
            nc = N[c, y]
            gc = GF[c + 1, y]
            for x in range(Wp):
                mm = m[x]
                inv = one / (mm if mm > eps_m else eps_m)
                gn = half * ((al[x] - ar[x]) + (au[x] - ad[x]))
                gc[x] = gn * inv
                g0[x] -= gn * nc[x] * inv if mm > eps_m else zero


@_pjit
def input_grads(normal, mask, GX, gnormal, gmask):  # pragma: no cover - numba
    # the adjoint of X = [m, m n] (0 where not finite): from dLoss/dX (GX) to the inputs
    H, W = mask.shape
    for i in nb.prange(H):
        n0 = normal[0, i]
        n1 = normal[1, i]
        n2 = normal[2, i]
        mi = mask[i]
        g0 = GX[0, i + 1, 1 : W + 1]
        g1 = GX[1, i + 1, 1 : W + 1]
        g2 = GX[2, i + 1, 1 : W + 1]
        g3 = GX[3, i + 1, 1 : W + 1]
        o0 = gnormal[0, i]
        o1 = gnormal[1, i]
        o2 = gnormal[2, i]
        om = gmask[i]
        for j in range(W):
            nx = n0[j]
            ny = n1[j]
            nz = n2[j]
            mm = mi[j]
            ok = math.isfinite(nx) & math.isfinite(ny) & math.isfinite(nz) & math.isfinite(mm)
            o0[j] = mm * g1[j] if ok else 0.0
            o1[j] = mm * g2[j] if ok else 0.0
            o2[j] = mm * g3[j] if ok else 0.0
            om[j] = g0[j] + nx * g1[j] + ny * g2[j] + nz * g3[j] if ok else 0.0


@_pjit
def gbuffer_split(st0, st1, thr, normal, position, depth, k, conv, mask):  # pragma: no cover - numba
    # GL read-back (B, h, w, 4) bottom-up, (n, k1) and (p, k2) -> the GBuffer fields,
    # channels first, row 0 at the top, in one pass (see render/rasterizer.py).
    B, h, w, _ = st0.shape
    for idx in nb.prange(B * h):
        b = idx // h
        y = idx % h
        sy = h - 1 - y
        for x in range(w):
            nx = st0[b, sy, x, 0]
            ny = st0[b, sy, x, 1]
            nz = st0[b, sy, x, 2]
            k1 = st0[b, sy, x, 3]
            k2 = st1[b, sy, x, 3]
            normal[b, 0, y, x] = nx
            normal[b, 1, y, x] = ny
            normal[b, 2, y, x] = nz
            position[b, 0, y, x] = st1[b, sy, x, 0]
            position[b, 1, y, x] = st1[b, sy, x, 1]
            position[b, 2, y, x] = st1[b, sy, x, 2]
            depth[b, 0, y, x] = -st1[b, sy, x, 2]
            k[b, 0, y, x] = k1
            k[b, 1, y, x] = k2
            mask[b, 0, y, x] = 1.0 if (nx != 0.0 or ny != 0.0 or nz != 0.0) else 0.0
            lk = math.sqrt(k1 * k1 + k2 * k2)
            # the smooth planar ramp of torch_arelief.convexity (smoothstep(0.5 t, 1.5 t, |K|))
            if thr > 0.0:
                r = min(max(lk / thr - 0.5, 0.0), 1.0)
                wr = r * r * (3.0 - 2.0 * r)
            else:
                wr = 1.0
            if lk > 0.0 and wr > 0.0 and math.isfinite(lk):
                conv[b, 0, y, x] = wr * k1 / lk
                conv[b, 1, y, x] = wr * k2 / lk
            else:
                conv[b, 0, y, x] = 0.0
                conv[b, 1, y, x] = 0.0
