"""Runtime-shaped ONNX graphs: the shading math written for onnxruntime, not traced from torch.

The traced export (``torch.onnx.export`` of the kornia reference graph) is correct
but slow where it is deployed: onnxruntime runs ``GridSample`` on one thread, the
per-pixel non-finite containment costs a third of the frame, the separable
Gaussian and the central differences go through ``Pad`` copies and im2col, and
dynamic shapes add shape-computation subgraphs. The graphs built here compute
the same math (the reference, to float rounding) from the operators the
runtime executes well (each choice measured with onnxruntime's profiler):

* the whole frame inside one ``If``: the sums of the inputs tell whether every
  value is finite (a sum of finite values is finite unless it overflows, which
  only sends the frame down the exact branch); the exact branch applies the
  non-finite policy and the descriptor's containment per pixel first. The sum
  of ``m n``, computed before the ``If`` because the curvedness needs it, stands
  for the sums of ``n`` and ``m`` (``NaN * 0`` and ``inf * 0`` are NaN);
* the curvedness on four row strips of the stack ``[m, m n]`` with halos,
  packed as 16 channels (one ``Concat`` and one ``Gather`` of rows from the
  runtime height), whose Gaussian is two depthwise ``Conv`` nodes that
  ``ORT_ENABLE_ALL`` runs as NCHWc (:func:`curvedness_strips`); with
  ``strips=False`` (runtimes without NCHWc) the Gaussian is one-channel
  ``Conv`` nodes whose ``pads`` do the zero padding (no ``Pad`` node). The
  central differences are 1x3 / 3x1 one-channel ``Conv`` nodes with
  ``1 / scale`` in their weights, squared and summed before the one-pixel
  margin is cropped (one ``Slice``); the channel sums of the strips are 1x1 ``Conv`` nodes;
* a bilinear texture lookup as ``GatherElements`` of one ``(1, h w)`` row per
  precomputed coefficient ``a, b, c, d`` (``v = a + b fx + c fy + d fx fy``) at
  the cell ``x0 + w y0``: onnxruntime runs ``GatherElements`` as a tight
  per-element loop where ``Gather`` copies each index's block through a call
  (15-20x slower per element) and its channels-last result needs a strided
  ``Split``. The last texel row and column continue the border, so a coordinate
  clamped to ``[0, w - 1]`` needs no clamp of its cell; with the ARM as a graph
  input the rows are built inside the graph (a few small ops on ``(C, h, w)``);
* the composite as one multiply-add per channel with the style's affine map
  (ambient, colours) and the background folded in; ``max(., eps)`` after a
  ``Conv`` as a ``Clip`` (onnxruntime fuses it into the ``Conv``); no ``Where``
  on the fast path (onnxruntime runs it on one thread); unit vectors that are
  only dotted with something are never written out;
* no shape arithmetic on image tensors (one ``Shape`` gives the flat lookup
  results back their shape; the strips' row indices are a few integer ops on
  the height), float32 throughout.

The builder is organised as the library is: :func:`descriptor` takes the
*name* of a convexity tensor, so another source of D (an image-space
convexity, say) plugs in by producing that tensor first; each style is a
function from input names to output names.

Only exact module types are built here (a subclass may override ``forward``);
anything else returns ``None`` and the caller traces the module instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from . import defaults
from .checks import MASS_EPS, NORM_EPS
from .filters import gaussian_kernels1d
from .styles.outline import disc_offsets

__all__ = ["MIN_OPSET", "build_model", "Unsupported"]

#: The lowest opset these graphs are written for (ReduceSum / Split / Squeeze take inputs from 13).
MIN_OPSET = 13
_F32 = np.float32


class Unsupported(Exception):
    """A module configuration this builder does not write; the caller traces it instead."""


# --------------------------------------------------------------------- graph
@dataclass
class Graph:
    """Nodes and initialisers with unique names; ``sub()`` gives an ``If`` branch sharing them."""

    opset: int
    nodes: list[Any] = field(default_factory=list)
    inits: list[Any] = field(default_factory=list)
    counter: list[int] = field(default_factory=lambda: [0])
    consts: dict[Any, str] = field(default_factory=dict)
    values: dict[str, np.ndarray] = field(default_factory=dict)  # initialiser name -> its array
    finite: bool = False  # True in the If branch that runs only on all-finite inputs
    hoisted: dict[str, str] = field(default_factory=dict)  # values computed before the If, by what they are
    strips: bool = True  # the curvedness on row strips packed as 16 channels (see curvedness_strips)

    def name(self, hint: str) -> str:
        self.counter[0] += 1
        return f"{hint}_{self.counter[0]}"

    def sub(self) -> Graph:
        return Graph(
            self.opset, [], self.inits, self.counter, self.consts, self.values, self.finite, self.hoisted, self.strips
        )

    def const(self, value: Any, dtype: Any = _F32, hint: str = "c") -> str:
        import onnx.numpy_helper as nh

        arr = np.array(value, dtype=dtype, order="C")  # (not ascontiguousarray: it makes scalars 1-D)
        key = (arr.dtype.str, arr.shape, arr.tobytes())
        if key not in self.consts:
            nm = self.name(hint)
            self.inits.append(nh.from_array(arr, nm))
            self.consts[key] = nm
            self.values[nm] = arr
        return self.consts[key]

    def op(self, kind: str, inputs: Sequence[str], n_out: int = 1, **attrs: Any) -> Any:
        import onnx.helper as oh

        outs = [self.name(kind.lower()) for _ in range(n_out)]
        self.nodes.append(oh.make_node(kind, list(inputs), outs, **attrs))
        return outs[0] if n_out == 1 else outs

    def local_const(self, value: Any, hint: str = "w") -> str:
        """A float32 ``Constant`` node in this (branch) graph, not an initialiser of the outer one.

        onnxruntime's NCHWc transformer takes a ``Conv`` only if its weight is an
        initialiser of the graph the ``Conv`` is in; inside an ``If`` branch that
        means a ``Constant`` node (which onnxruntime turns into one).
        """
        import onnx.numpy_helper as nh

        arr = np.array(value, dtype=_F32, order="C")
        nm = self.name(hint)
        self.op_named("Constant", [], nm, value=nh.from_array(arr, nm + "_v"))
        return nm

    def op_named(self, kind: str, inputs: Sequence[str], out: str, **attrs: Any) -> str:
        import onnx.helper as oh

        self.nodes.append(oh.make_node(kind, list(inputs), [out], **attrs))
        return out

    # opset-dependent forms
    def reduce_sum(self, x: str, axes: Sequence[int] | None, keepdims: int = 1) -> str:
        if axes is None:
            return self.op("ReduceSum", [x], keepdims=keepdims)
        return self.op("ReduceSum", [x, self.const(list(axes), np.int64, "axes")], keepdims=keepdims)

    def split(self, x: str, sizes: Sequence[int], axis: int) -> list[str]:
        outs = self.op("Split", [x, self.const(list(sizes), np.int64, "split")], n_out=len(sizes), axis=axis)
        return outs if len(sizes) > 1 else [outs]

    def pick(self, x: str, sizes: Sequence[int], axis: int) -> list[str]:
        """What :meth:`split` gives, as one ``Gather`` of consecutive indices per part: onnxruntime
        copies a ``Gather``'s blocks (here whole planes) on its threads, a ``Split`` on one
        (measured 2-3 % of a cel frame at one thread, more at two, for the two splits of planes)."""
        outs, start = [], 0
        for n in sizes:
            outs.append(self.op("Gather", [x, self.const(list(range(start, start + n)), np.int64, "idx")], axis=axis))
            start += n
        return outs

    def squeeze(self, x: str, axes: Sequence[int]) -> str:
        return self.op("Squeeze", [x, self.const(list(axes), np.int64, "axes")])

    def clip(self, x: str, lo: float | None, hi: float | None) -> str:
        return self.op("Clip", [x, self.const(lo) if lo is not None else "", self.const(hi) if hi is not None else ""])

    # arithmetic with constants folded into initialisers
    def mul(self, x: str, y: Any) -> str:
        return self.op("Mul", [x, y if isinstance(y, str) else self.const(y)])

    def add(self, x: str, y: Any) -> str:
        return self.op("Add", [x, y if isinstance(y, str) else self.const(y)])

    def sub_(self, x: Any, y: Any) -> str:
        return self.op("Sub", [x if isinstance(x, str) else self.const(x), y if isinstance(y, str) else self.const(y)])


# ----------------------------------------------------------- shared pieces
def gaussian(sigma: float, truncate: float) -> np.ndarray:
    """The library's sampled Gaussian (:func:`~torch_arelief.filters.gaussian_kernels1d`) as float32."""
    return gaussian_kernels1d(sigma, truncate, dtype=torch.float64)[0].float().numpy()


def blur(g: Graph, x: str, kernel: np.ndarray, grow: int) -> str:
    """Separable zero-padded correlation of a one-channel image, output grown by ``grow`` px a side.

    One-channel ``Conv`` nodes: onnxruntime's grouped convolution loops over the
    groups through im2col and costs three times as much per channel, and a
    one-channel ``Conv`` over channels folded into the batch axis twice as much
    (measured). The padding is the ``pads`` attribute: the runtime pads on the
    fly instead of writing a padded copy.
    """
    k = len(kernel)
    p = (k - 1) // 2 + grow
    y = g.op("Conv", [x, g.const(kernel.reshape(1, 1, 1, k), hint="gauss_w")], pads=[0, p, 0, p], kernel_shape=[1, k])
    return g.op(
        "Conv", [y, g.const(kernel.reshape(1, 1, k, 1), hint="gauss_h")], pads=[p, 0, p, 0], kernel_shape=[k, 1]
    )


def curvedness_core(
    g: Graph, normal: str, mask: str, sigma: float, truncate: float, scale: float = 1.0, masked: bool = True
) -> str:
    """``L / scale`` ``(B, 1, H, W)`` for finite inputs (``relief.curvedness_reference`` after containment).

    Measured choices (onnxruntime 1.32, per-node profiles, 1024^2): each
    channel of ``m n`` is blurred on its own (see :func:`_blur`); the central
    differences are 1x3 and 3x1 one-channel ``Conv`` nodes (cheaper than 3x3
    ones with zero rows), ``1 / scale`` in their weights, padded so that all
    six have the image's size plus the margin: their squares are summed before
    the one-pixel margin is cropped (one ``Slice``, not six). ``masked=False`` leaves out the ``mask > 0`` test where the caller
    multiplies the result by the mask anyway (it is 0 there).
    """
    kernel = gaussian(sigma, truncate)
    # max(., eps) as a Clip: onnxruntime fuses a Conv and a following Clip into one node
    den = g.clip(blur(g, mask, kernel, 1), MASS_EPS, None)
    kx, ky = _difference_weights(g, scale)
    mn = g.hoisted.get(f"{normal}*{mask}") if g.finite else None
    sq = None
    for nc in g.split(mn or g.op("Mul", [normal, mask]), [1, 1, 1], axis=1):
        n = g.op("Div", [blur(g, nc, kernel, 1), den])  # (B, 1, H + 2, W + 2)
        for d in (
            g.op("Conv", [n, kx], kernel_shape=[1, 3], pads=[0, 1, 0, 1]),  # both (B, 1, H + 2, W + 2)
            g.op("Conv", [n, ky], kernel_shape=[3, 1], pads=[1, 0, 1, 0]),
        ):
            d2 = g.op("Mul", [d, d])
            sq = d2 if sq is None else g.op("Add", [sq, d2])
    # the one-pixel margin cropped once, after the sums (one Slice of one channel)
    return _finish_l(g, _crop2(g, g.op("Sub", [sq, g.const(_eps2(scale))]), 2), mask, masked)


def _difference_weights(g: Graph, scale: float) -> tuple[str, str]:
    """The central differences ``(x[i + 1] - x[i - 1]) / 2`` along the width and the height, with
    ``1 / scale`` in the weights, as ``(1, 1, 1, 3)`` and ``(1, 1, 3, 1)`` ``Conv`` weights."""
    d = np.array([-0.5, 0.0, 0.5], np.float64) / scale
    return g.const(d.reshape(1, 1, 1, 3), hint="dx"), g.const(d.reshape(1, 1, 3, 1), hint="dy")


def _eps2(scale: float) -> float:
    """The squared gradient norm under which ``L`` is 0 (``relief.NORM_EPS``), in units of ``scale``."""
    return (NORM_EPS / scale) ** 2


def _crop2(g: Graph, x: str, first_axis: int) -> str:
    """Drop the first and last row and column (the axes ``first_axis`` and ``first_axis + 1``): one ``Slice``."""
    i64 = np.int64
    return g.op(
        "Slice",
        [x, g.const([1, 1], i64, "st"), g.const([-1, -1], i64, "en"), g.const([first_axis, first_axis + 1], i64, "ax")],
    )


_STRIPS = 4  # row strips of the strip-packed curvedness: 4 x [m, m n] = 16 channels, one AVX-512 NCHWc block


def _strip_rows(g: Graph, parts: Sequence[str], c: int, halo: int) -> tuple[str, str]:
    """The ``c`` channels of ``parts`` (each ``(B, C_i, H, W)``) cut into ``_STRIPS`` row strips of
    ``hs = ceil(H / S)`` rows with ``halo`` rows each side, zeros outside the image:
    ``(B, S C, hs + 2 halo, W)``, channel ``i C + c`` holding strip ``i`` of channel ``c``
    (strip-major, so that a broadcast over the channels of a strip loops over ``S C`` spans
    of one strip's size, which onnxruntime spreads over its threads, not ``C`` of the image's).

    One ``Concat`` of the parts' rows (``(B, C H + 1, 1, W)``, views of the inputs, the last row
    zeros) and one ``Gather`` of rows whose indices come from the runtime height (any ``H``;
    rows outside the image read the zero row): no ``Pad`` copy. Returns the strips and ``H``
    (an int64 ``(1,)`` tensor).
    """
    s = _STRIPS
    i64 = np.int64
    first = parts[0]
    h = g.op("Slice", [g.op("Shape", [first]), g.const([2], i64, "st"), g.const([3], i64, "en")])  # (1,): H
    hs = g.op("Div", [g.op("Add", [h, g.const([s - 1], i64, "c")]), g.const([s], i64, "c")])
    length = g.op("Add", [hs, g.const([2 * halo], i64, "c")])
    j = g.op("Range", [g.const(0, i64, "c"), g.squeeze(length, [0]), g.const(1, i64, "c")])  # (L,)
    starts = g.op("Mul", [g.const(np.arange(s, dtype=i64).reshape(s, 1, 1), i64, "c"), hs])  # (S, 1, 1)
    rows = g.op(
        "Add", [g.op("Add", [starts, g.const(-halo, i64, "c")]), g.op("Unsqueeze", [j, g.const([0, 1], i64, "axes")])]
    )  # (S, 1, L): image rows
    inside = g.op("And", [g.op("Not", [g.op("Less", [rows, g.const(0, i64, "c")])]), g.op("Less", [rows, h])])
    flat = [g.op("Reshape", [x, g.const([0, -1, 1, 0], i64, "shape")]) for x in parts]  # (B, C_i H, 1, W)
    zero = g.op(
        "Mul",
        [
            g.op("Slice", [flat[0], g.const([0], i64, "st"), g.const([1], i64, "en"), g.const([1], i64, "ax")]),
            g.const(0.0),
        ],
    )  # (B, 1, 1, W)
    src = g.op("Concat", flat + [zero], axis=1)  # (B, C H + 1, 1, W)
    offsets = g.op("Mul", [g.const(np.arange(c, dtype=i64).reshape(1, c, 1), i64, "c"), h])  # (1, C, 1)
    idx = g.op(
        "Where", [inside, g.op("Add", [offsets, rows]), g.op("Mul", [h, g.const([c], i64, "c")])]
    )  # (S, C, L); outside: the zero row
    idx = g.op("Reshape", [idx, g.const([s * c, -1], i64, "shape")])
    out = g.squeeze(g.op("Gather", [src, idx], axis=1), [3])  # (B, S C, L, W)
    return out, h


def _fold(g: Graph, x: str, c: int) -> str:
    """``(B, A, C', L, W)`` -> ``(B, c = A C', L, W)`` (views: Reshape's 0 copies the same index's size)."""
    return g.squeeze(g.op("Reshape", [x, g.const([0, c, 1, 0, 0], np.int64, "shape")]), [2])


def curvedness_strips(
    g: Graph, normal: str, mask: str, sigma: float, truncate: float, scale: float = 1.0, masked: bool = True
) -> str:
    """:func:`curvedness_core` on ``_STRIPS`` row strips packed as ``4 S`` channels.

    The stack ``[m, m n]`` is cut into row strips with halos (see
    :func:`_strip_rows`) folded into the channel axis: ``4 S = 16`` channels
    fill one AVX-512 NCHWc block, so that ``ORT_ENABLE_ALL`` runs the
    depthwise Gaussian of all four channels (the mask's with the normals')
    as two blocked ``Conv`` nodes; their weights are ``Constant`` nodes of
    the branch (see :meth:`Graph.local_const`). The rest stays NCHW (see the
    comment on the differences). Only ``L`` is put back into image rows,
    with one ``Slice`` to the runtime height. At ``ORT_ENABLE_EXTENDED``
    (no NCHWc) the grouped ``Conv`` is slower than one-channel ones: export
    with ``strips=False`` there (:func:`curvedness_core`).
    """
    s = _STRIPS
    i64 = np.int64
    kernel = gaussian(sigma, truncate)
    k = len(kernel)
    p = (k - 1) // 2 + 1
    c = 4 * s
    mn = g.hoisted.get(f"{normal}*{mask}") if g.finite else None
    x, h = _strip_rows(g, [mask, mn or g.op("Mul", [normal, mask])], 4, p)  # (B, c, L, W), L = hs + 2 p
    wk = np.tile(kernel.reshape(1, 1, 1, k), (c, 1, 1, 1))
    x = g.op("Conv", [x, g.local_const(wk, "gauss_w")], pads=[0, p, 0, p], kernel_shape=[1, k], group=c)
    x = g.op("Conv", [x, g.local_const(wk.reshape(c, 1, k, 1), "gauss_h")], kernel_shape=[k, 1], group=c)
    y = g.op(
        "Reshape", [g.op("Unsqueeze", [x, g.const([2], i64, "axes")]), g.const([0, s, -1, 0, 0], i64, "shape")]
    )  # (B, S, 4, hs + 2, W + 2)
    # den and the numerators; the normalised stack leaves the mask channel out
    den, num = g.pick(y, [1, 3], axis=2)
    n = _fold(g, g.op("Div", [num, g.clip(den, MASS_EPS, None)]), 3 * s)  # (B, S 3, hs + 2, W + 2)
    # the differences as one-channel Convs over the channels folded into the batch axis (a free
    # Reshape), their weights outer initialisers so that NCHWc leaves them alone: blocked
    # depthwise ones cost the same CPU time but need a reorder in and two out, which onnxruntime
    # runs on one thread. 1 / scale is in the weights; both are padded to the same size, so that
    # the squares of all six sum before the one-pixel margins are cropped (one Slice)
    nb = g.op("Reshape", [n, g.const([-1, 1, 0, 0], i64, "shape")])  # (B S 3, 1, hs + 2, W + 2)
    kx, ky = _difference_weights(g, scale)
    ones = g.const(np.ones((1, 3, 1, 1), np.float32), hint="ones")

    def sum_sq(
        t: str, bias: float | None = None
    ) -> str:  # (B S 3, 1, h, w) -> the sum of squares over the channels, (B S, 1, h, w)
        # the square, then the channel sum as a 1x1 Conv: ReduceSumSquare over the middle axis of
        # (B, S, 3, h, w) took 2.4x the time of the two (measured); the Conv's bias adds `bias`
        t = g.op("Reshape", [g.op("Mul", [t, t]), g.const([-1, 3, 0, 0], i64, "shape")])  # (B S, 3, h, w)
        return g.op("Conv", [t, ones] + ([] if bias is None else [g.const(np.array([bias], np.float32), hint="bias")]))

    sx = sum_sq(g.op("Conv", [nb, kx], kernel_shape=[1, 3], pads=[0, 1, 0, 1]), -_eps2(scale))
    sy = sum_sq(g.op("Conv", [nb, ky], kernel_shape=[3, 1], pads=[1, 0, 1, 0]))
    sq = _crop2(g, g.op("Add", [sx, sy]), 2)  # (B S, 1, hs, W): |grad|^2 - eps^2
    # (B S, 1, hs, W) -> (B, S, 1, hs, W) -> (B, 1, S hs, W): views (Reshape's 0 copies the
    # dimension at the same index)
    sq = g.op("Reshape", [g.op("Unsqueeze", [sq, g.const([0], i64, "axes")]), g.const([-1, s, 0, 0, 0], i64, "shape")])
    sq = g.squeeze(g.op("Reshape", [sq, g.const([0, 1, -1, 1, 0], i64, "shape")]), [3])
    sq = g.op("Slice", [sq, g.const([0], i64, "st"), h, g.const([2], i64, "ax")])
    return _finish_l(g, sq, mask, masked)


def _finish_l(g: Graph, sq: str, mask: str, masked: bool) -> str:
    """``L`` from ``sq = |grad|^2 - eps^2``: ``sqrt(relu(sq))`` (times ``mask > 0`` if ``masked``).

    The reference takes ``sqrt(|grad|^2)`` where ``|grad|^2 > eps^2`` and 0 elsewhere: both are
    exactly 0 below the threshold, and above it they differ by at most ``eps`` (``relief.NORM_EPS``,
    1e-6 in ``L``'s units; ``eps^2 / (2 L)`` well above it), with two passes instead of four.
    """
    out = g.op("Sqrt", [g.op("Relu", [sq])])
    if masked:
        # a multiplication by the cast test (onnxruntime's Where with a scalar branch runs on one
        # thread, 2 ms at 1024^2 against 0.6 ms for Cast and Mul)
        out = g.op("Mul", [out, g.op("Cast", [g.op("Greater", [mask, g.const(0.0)])], to=1)])
    return out


def _contain(g: Graph, normal: str, mask: str) -> tuple[str, str]:
    """``relief._contain_nonfinite``: pixels with a non-finite normal become background."""
    bad = g.op("Cast", [g.op("Or", [g.op("IsNaN", [normal]), g.op("IsInf", [normal])])], to=1)
    if g.opset >= 18:
        any_bad = g.op("ReduceMax", [bad, g.const([1], np.int64, "axes")], keepdims=1)
    else:
        any_bad = g.op("ReduceMax", [bad], axes=[1], keepdims=1)
    ok = g.op("Not", [g.op("Cast", [any_bad], to=9)])
    zero = g.const(0.0)
    return g.op("Where", [ok, normal, zero]), g.op("Where", [ok, mask, zero])


def _policy_exact(g: Graph, inputs: dict[str, str]) -> None:
    """The library's non-finite policy (``styles.base.check_style_pixels``), in place on ``inputs``.

    A pixel whose normal(s) or mask hold a NaN/inf is background: mask 0 and
    values 0 there, so it neither shows nor spreads. Written into the exact
    branch of the graph's ``If`` only: finite frames pay two sums, not this.
    """
    names = [f for f in inputs if f not in ("convexity", "depth")]  # a bad depth draws no line (outline)
    if "mask" not in names or len(names) < 2:
        return
    any_bad = None
    for f in names:
        x = inputs[f]
        bad = g.op("Cast", [g.op("Or", [g.op("IsNaN", [x]), g.op("IsInf", [x])])], to=1)
        if g.opset >= 18:
            bad = g.op("ReduceMax", [bad, g.const([1], np.int64, "axes")], keepdims=1)
        else:
            bad = g.op("ReduceMax", [bad], axes=[1], keepdims=1)
        any_bad = bad if any_bad is None else g.op("Max", [any_bad, bad])
    ok = g.op("Not", [g.op("Cast", [any_bad], to=9)])
    zero = g.const(0.0)
    inputs.update({f: g.op("Where", [ok, inputs[f], zero]) for f in names})


def _finite_only(g: Graph, x: str) -> str:
    return g.op("Where", [g.op("Or", [g.op("IsNaN", [x]), g.op("IsInf", [x])]), g.const(0.0), x])


def _all_finite(g: Graph, tensors: Sequence[str]) -> str:
    """A bool scalar: every value of ``tensors`` is finite (their sum is finite)."""
    total = None
    for t in tensors:
        # rows first: onnxruntime sums a whole tensor on one thread, its rows in parallel
        s = g.reduce_sum(g.reduce_sum(t, [-1]), None, keepdims=0)
        total = s if total is None else g.op("Add", [total, s])
    assert total is not None
    return g.op("Equal", [g.op("Sub", [total, total]), g.const(0.0)])


def _guarded(
    g: Graph, check: Sequence[str], fast: Callable[[Graph], list[str]], exact: Callable[[Graph], list[str]]
) -> list[str]:
    """``If(all finite(check)) fast else exact``: both are builders writing into a branch graph.

    The fast branch's graph has ``finite = True`` (its builders leave every
    non-finite test out), the exact one ``finite = False``.
    """
    import onnx.helper as oh
    from onnx import TensorProto

    cond = _all_finite(g, check)
    branches = []
    outs_names: list[str] = []
    for build, finite in ((fast, True), (exact, False)):
        sub = g.sub()
        sub.finite = finite
        outs = build(sub)
        ids = []
        for o in outs:  # branch outputs get their own names
            ids.append(sub.op("Identity", [o]))
        branches.append(
            oh.make_graph(
                sub.nodes, g.name("branch"), [], [oh.make_tensor_value_info(i, TensorProto.FLOAT, None) for i in ids]
            )
        )
        outs_names = outs
    res = g.op("If", [cond], n_out=len(outs_names), then_branch=branches[0], else_branch=branches[1])
    return res if isinstance(res, list) else [res]


def descriptor(
    g: Graph, normal: str, convexity: str, mask: str, sigma: float, scale: float, truncate: float, masked: bool = True
) -> str:
    """``S = D tanh(L / scale)``, ``(B, 2, H, W)``.

    ``convexity`` is any ``(B, 2, H, W)`` tensor name: the G-buffer input, or
    one an image-space estimate of D wrote earlier in the graph. In the exact
    branch (``g.finite`` False) the non-finite normals and convexity values are
    contained per pixel first, as ``relief`` does.
    """
    if not g.finite:
        normal, mask = _contain(g, normal, mask)
        convexity = _finite_only(g, convexity)
    core = curvedness_strips if g.strips else curvedness_core
    ln = g.op("Tanh", [core(g, normal, mask, sigma, truncate, scale, masked)])
    return g.op("Mul", [convexity, ln])


def curvedness(g: Graph, normal: str, mask: str, sigma: float, truncate: float) -> str:
    if not g.finite:
        normal, mask = _contain(g, normal, mask)
    return (curvedness_strips if g.strips else curvedness_core)(g, normal, mask, sigma, truncate)


# ---------------------------------------------------------------- lookups
def _bilinear_table(tex: np.ndarray) -> np.ndarray:
    """``(C, h, w)`` texture -> ``(h w, 4C)`` coefficients ``a, b, c, d`` per texel, channel-major.

    One cell per texel: the last row and column continue the border (their
    ``b``, ``c``, ``d`` are 0), so a coordinate clamped to ``[0, w - 1]`` indexes
    the table directly (``x0 = floor(x)``, no clamp of the cell index).
    """
    t = np.pad(tex.astype(np.float64), ((0, 0), (0, 1), (0, 1)), mode="edge")
    t00, t01, t10, t11 = t[:, :-1, :-1], t[:, :-1, 1:], t[:, 1:, :-1], t[:, 1:, 1:]
    coef = np.stack([t00, t01 - t00, t10 - t00, t11 - t01 - t10 + t00])  # (4, C, h, w)
    c = tex.shape[0]
    return coef.transpose(2, 3, 1, 0).reshape(-1, 4 * c).astype(np.float32)  # cell-major, then (channel, coef)


@dataclass
class _Table:
    """A texture ready for :func:`lookup`: its coefficient table and size (constants or graph values)."""

    channels: int
    half_w: str  # (w - 1) / 2
    half_h: str
    max_x: str  # w - 1 (the clip bound of the coordinate)
    max_y: str
    half: str  # (1, 2, 1, 1): half_w, half_h
    row: str  # (1, 2, 1, 1): 1, w (the cell index of (x0, y0) is x0 + w y0)
    width: str  # w
    rows: list[str] = field(default_factory=list)  # the table's 4C columns, each as a (1, h w) row
    square: float | None = None  # (w - 1) / 2 of a baked square texture (h = w)


def baked_table(g: Graph, tex: torch.Tensor, offset: Sequence[float] | None = None) -> _Table:
    """The table of a constant texture; ``offset[c]`` is subtracted from channel ``c``'s values."""
    arr = tex.detach().cpu().double().numpy()
    c, h, w = arr.shape
    table = _bilinear_table(arr)
    if offset is not None:
        table = table.astype(np.float64)
        table[:, 0::4] -= np.asarray(offset, np.float64)[None, :]
        table = table.astype(np.float32)
    rows = [g.const(np.ascontiguousarray(table[:, j]).reshape(1, -1), hint="lut") for j in range(4 * c)]
    return _Table(
        c,
        g.const((w - 1) / 2),
        g.const((h - 1) / 2),
        g.const(w - 1),
        g.const(h - 1),
        g.const(np.array([(w - 1) / 2, (h - 1) / 2]).reshape(1, 2, 1, 1)),
        g.const(np.array([1.0, w]).reshape(1, 2, 1, 1), hint="row"),
        g.const(float(w)),
        rows,
        (w - 1) / 2 if h == w else None,
    )


def input_table(g: Graph, tex: str, channels: int, offset: Sequence[float] | None = None) -> _Table:
    """The table built inside the graph from a ``(C, h, w)`` texture input (a few ops on the texture only)."""

    def sl(t: str, starts: Sequence[int], ends: Sequence[int], axis: int) -> str:
        return g.op(
            "Slice",
            [t, g.const(starts, np.int64, "st"), g.const(ends, np.int64, "en"), g.const([axis], np.int64, "ax")],
        )

    def shift(t: str, axis: int) -> str:  # t[i + 1] along axis, the last one repeated (the border)
        return g.op("Concat", [sl(t, [1], [2**62], axis), sl(t, [-1], [2**62], axis)], axis=axis)

    t00 = tex
    t01, t10 = shift(tex, 2), shift(tex, 1)
    t11 = shift(t10, 2)
    b = g.op("Sub", [t01, t00])
    c = g.op("Sub", [t10, t00])
    d = g.op("Sub", [g.op("Sub", [t11, t01]), c])
    a = t00 if offset is None else g.op("Sub", [t00, g.const(np.asarray(offset).reshape(-1, 1, 1))])
    coef = g.op(
        "Concat", [g.op("Unsqueeze", [x, g.const([1], np.int64, "axes")]) for x in (a, b, c, d)], axis=1
    )  # (C, 4, h, w): row 4 ch + j is coefficient j of channel ch
    table = g.op("Reshape", [coef, g.const([4 * channels, -1], np.int64, "shape")])
    shape = g.op("Cast", [g.op("Shape", [tex])], to=1)  # (C, h, w) as floats
    h = g.op("Gather", [shape, g.const(1, np.int64)], axis=0)
    w = g.op("Gather", [shape, g.const(2, np.int64)], axis=0)
    wm1, hm1 = g.sub_(w, 1.0), g.sub_(h, 1.0)
    hw, hh = g.mul(wm1, 0.5), g.mul(hm1, 0.5)

    def pair(x: str, y: str) -> str:
        return g.op(
            "Reshape",
            [
                g.op("Concat", [g.op("Reshape", [v, g.const([1], np.int64)]) for v in (x, y)], axis=0),
                g.const([1, 2, 1, 1], np.int64),
            ],
        )

    rows = g.split(table, [1] * (4 * channels), axis=0)
    return _Table(channels, hw, hh, wm1, hm1, pair(hw, hh), pair(g.const(1.0), w), w, rows)


def _interpolate(g: Graph, tab: _Table, cell: str, fx: str, fy: str) -> list[str]:
    """The bilinear values at the cell indices ``cell`` (float) and fractions ``fx``, ``fy``: one ``Gather``."""
    idx = g.op("Cast", [cell], to=6)  # int32: half the bytes of int64
    if not g.finite:  # a NaN coordinate (the exact branch only) reads texel 0; its NaN weight shows
        idx = g.op("Max", [idx, g.const(0, np.int32)])
    # GatherElements of one (1, N) row per coefficient: onnxruntime runs it as a tight per-element
    # loop, where Gather copies each index's block through a call (measured 15-20x slower per
    # element), and the coefficients come out as separate (B, 1, H, W) images: no Split of a
    # channels-last (B, 1, H, W, 4) tensor. The Shape gives the flat results back their shape.
    shape = g.op("Shape", [idx])
    flat = g.op("Reshape", [idx, g.const([1, -1], np.int64, "shape")])
    parts = [g.op("Reshape", [g.op("GatherElements", [r, flat], axis=1), shape]) for r in tab.rows]
    out = []
    for ch in range(tab.channels):
        a, b, c, d = parts[4 * ch : 4 * ch + 4]
        # a + b fx + c fy + d fx fy = (a + c fy) + fx (b + d fy)
        out.append(
            g.op(
                "Add",
                [g.op("Add", [a, g.op("Mul", [c, fy])]), g.op("Mul", [fx, g.op("Add", [b, g.op("Mul", [d, fy])])])],
            )
        )
    return out


def lookup(g: Graph, tab: _Table, gx: str, gy: str) -> list[str]:
    """Bilinear, ``align_corners=True``, border-clamped lookup at grid coordinates ``(gx, gy)`` in [-1, 1].

    ``gx`` runs along the texture's width (-1 = column 0), ``gy`` along its
    height (-1 = row 0), as ``grid_sample``'s grid; the pixel coordinate is
    ``(g + 1) (size - 1) / 2`` as torch computes it (the toon textures have
    steps between neighbouring texels, where a different rounding of the
    coordinate would show). Returns one ``(B, 1, H, W)`` name per channel.
    In the exact branch the index is clipped after the cast, so that a NaN
    coordinate reads some texel (and its NaN weight makes the pixel NaN, as in
    torch) instead of indexing outside the table.
    """
    zero = g.const(0.0)
    ix = g.op("Clip", [g.op("Mul", [g.add(gx, 1.0), tab.half_w]), zero, tab.max_x])
    iy = g.op("Clip", [g.op("Mul", [g.add(gy, 1.0), tab.half_h]), zero, tab.max_y])
    x0, y0 = g.op("Floor", [ix]), g.op("Floor", [iy])
    cell = g.op("Add", [x0, g.op("Mul", [y0, tab.width])])  # exact: integers below 2^24
    return _interpolate(g, tab, cell, g.op("Sub", [ix, x0]), g.op("Sub", [iy, y0]))


def arm_lookup(g: Graph, tab: _Table, s: str) -> list[str]:
    """``arm.arm_lookup`` of the descriptor ``s`` ``(B, 2, H, W)``: grid ``(x, y) = (s1, -s2)``.

    Both coordinates in one two-channel chain; clipping to ``[-1, 1]`` before
    the scaling gives the coordinates ``grid_sample``'s border clamp gives,
    with the same rounding (``(x + 1) / 2`` is exact).
    """
    if tab.square is not None:
        # ((x + 1) (w - 1) / 2, (1 - y) (h - 1) / 2) as one 1x1 Conv with bias (onnxruntime folds a
        # following Mul into the Conv anyway), clamped after it: the map is monotone and gives
        # exactly w - 1 at x = 1, so the clamp is grid_sample's border; the Clip fuses into the Conv
        xy = g.op(
            "Conv",
            [
                s,
                g.const(np.array([[tab.square, 0.0], [0.0, -tab.square]]).reshape(2, 2, 1, 1), hint="flip"),
                g.const(np.array([tab.square, tab.square]), hint="half"),
            ],
        )
        xy = g.clip(xy, 0.0, 2.0 * tab.square)
    else:
        c = g.clip(s, -1.0, 1.0)
        # (x + 1, 1 - y) as one 1x1 Conv with bias: 1 x + 0 y is exact, then one rounding of + 1
        q = g.op(
            "Conv",
            [
                c,
                g.const(np.array([[1.0, 0.0], [0.0, -1.0]]).reshape(2, 2, 1, 1), hint="flip"),
                g.const(np.array([1.0, 1.0]), hint="one"),
            ],
        )
        xy = g.op("Mul", [q, tab.half])
    x0y0 = g.op("Floor", [xy])
    fx, fy = g.pick(g.op("Sub", [xy, x0y0]), [1, 1], axis=1)
    # the cell index x0 + w y0 as a 1x1 Conv of the two channels (exact: integers below 2^24)
    return _interpolate(g, tab, g.op("Conv", [x0y0, tab.row]), fx, fy)


# ------------------------------------------------------------- compositing
def bg_values(background: Any) -> list[float] | None:
    if background is None:
        return None
    if isinstance(background, str) or isinstance(background, bool):
        raise Unsupported("background")
    vals = torch.as_tensor(background, dtype=torch.float64).flatten().tolist()
    if not all(math.isfinite(v) for v in vals) or len(vals) not in (1, 3, 4):
        raise Unsupported("background")
    return vals


def _affine(g: Graph, x: str, scale: float, offset: float) -> str:
    """``x * scale + offset``, leaving out a multiplication by 1 and an addition of 0."""
    if scale != 1.0:
        x = g.mul(x, scale)
    return x if offset == 0.0 else g.add(x, offset)


def composite(
    g: Graph, channels: list[str], mask: str, background: Any, affine: Sequence[tuple[float, float]] | None = None
) -> str:
    """``compose.composite`` of the per-channel images ``channels[c] * scale_c + offset_c``.

    Returns the ``(B, C', H, W)`` output. Over a background colour it is written
    ``m (x - bg) + bg`` with the affine map and the ``- bg`` folded into one
    multiply-add (four passes per channel at most, none for a unit scale and
    a zero offset), where ``x m + (1 - m) bg`` takes five.
    """
    bg = bg_values(background)
    c = len(channels)
    aff = list(affine) if affine is not None else [(1.0, 0.0)] * c
    if bg is None:
        fg = g.op("Cast", [g.op("Greater", [mask, g.const(0.0)])], to=1)
        outs = [g.op("Mul", [_affine(g, ch, a, b), fg]) for ch, (a, b) in zip(channels, aff)] + [mask]
        return g.op("Concat", outs, axis=1)
    if len(bg) == 1:
        bg = bg * c
    elif len(bg) != c:
        if c != 1:
            raise Unsupported("background channels")
        channels, aff = channels * len(bg), aff * len(bg)
    outs = [
        _affine(g, g.op("Mul", [_affine(g, ch, a, b - v), mask]), 1.0, v) for ch, (a, b), v in zip(channels, aff, bg)
    ]
    return outs[0] if len(outs) == 1 else g.op("Concat", outs, axis=1)


# ------------------------------------------------------------------ light
def light_scalars(g: Graph, module: Any, light_input: str | None) -> list[str]:
    """The unit light as three scalars (constants, or computed from the ``(3,)`` input)."""
    if light_input is None:
        t = module.light.detach().double().reshape(-1)
        if t.numel() != 3:
            raise Unsupported("light")
        t = (t.float() / torch.sqrt((t.float() ** 2).sum()).clamp_min(1e-12)).tolist()
        return [g.const(v) for v in t]
    norm = g.op("Max", [g.op("Sqrt", [g.reduce_sum(g.op("Mul", [light_input, light_input]), [0])]), g.const(1e-12)])
    unit = g.op("Div", [light_input, norm])
    return [g.op("Gather", [unit, g.const(i, np.int64)], axis=0) for i in range(3)]


def light_weight(g: Graph, light: list[str]) -> str:
    """The light as a ``(1, 3, 1, 1)`` tensor (a constant when the light is baked)."""
    if all(n in g.values for n in light):
        return g.const(np.array([float(g.values[n]) for n in light], np.float32).reshape(1, 3, 1, 1), hint="light")
    return g.op(
        "Reshape",
        [
            g.op("Concat", [g.op("Reshape", [x, g.const([1], np.int64)]) for x in light], axis=0),
            g.const([1, 3, 1, 1], np.int64),
        ],
    )


def sum_channels(g: Graph, x: str, channels: int = 3, weight: float = 1.0) -> str:
    """``weight * x.sum(1, keepdim=True)`` as a 1x1 ``Conv``: a third of ``ReduceSum`` over the
    channel axis of an NCHW tensor (measured), which reduces with a stride."""
    return g.op("Conv", [x, g.const(np.full((1, channels, 1, 1), weight, np.float32), hint="ones")])


def n_dot_l(g: Graph, normal: str, light: list[str]) -> str:
    """``(n * l).sum(1)`` as one 1x1 ``Conv`` (3 -> 1 channel) whose weight is the light."""
    return g.op("Conv", [normal, light_weight(g, light)])


# ----------------------------------------------------------------- styles
def relief_channels(
    g: Graph,
    inputs: dict[str, str],
    arm: Any,
    sigma: float,
    scale: float,
    truncate: float,
    arm_input: str | None,
    offset: Sequence[float] | None = None,
) -> list[str]:
    """``ARM(S)``, one name per channel: the descriptor and the bilinear lookup (a baked table, or the
    ``arm`` graph input)."""
    # every caller multiplies the looked-up values by the mask (or its > 0 test): no mask test in L
    s = descriptor(g, inputs["normal"], inputs["convexity"], inputs["mask"], sigma, scale, truncate, masked=False)
    tex = arm.texture if hasattr(arm, "texture") else arm
    c = int(tex.shape[0])
    tab = input_table(g, arm_input, c, offset) if arm_input else baked_table(g, tex, offset)
    return arm_lookup(g, tab, s)


def one_channel_relief(g: Graph, m: Any, inputs: dict[str, str], arm: str | None) -> str:
    """The style's one-channel relief value ``r`` (:meth:`StyleBase.relief_value`)."""
    if int(m.arm.texture.shape[0]) != 1:
        raise Unsupported("arm channels")
    return relief_channels(g, inputs, m.arm, m.sigma, m.scale, m.truncate, arm)[0]


def relief_in(g: Graph, m: Any, inputs: dict[str, str], arm: str | None, lo: float, hi: float | None) -> str:
    """The one-channel relief clamped to ``[lo, hi]``; no clamp where a baked ARM's texels lie there
    already (a bilinear value is a convex combination of four texels)."""
    r = one_channel_relief(g, m, inputs, arm)
    tex = m.arm.texture.detach()
    if arm is None and float(tex.min()) >= lo and (hi is None or float(tex.max()) <= hi):
        return r
    return g.clip(r, lo, hi)


def rsqrt_norm(g: Graph, x: str, eps2: float) -> str:
    """``rsqrt(max(|x|^2, eps^2))`` of a ``(B, 3, H, W)`` tensor, ``(B, 1, H, W)``."""
    # max(., eps^2) as a Clip, which onnxruntime fuses into the summing Conv
    return g.op("Reciprocal", [g.op("Sqrt", [g.clip(sum_channels(g, g.op("Mul", [x, x])), eps2, None)])])


def normalize3(g: Graph, x: str, eps2: float) -> str:
    # x * rsqrt(max(|x|^2, eps^2)), as styles.exaggerated._safe_normalize writes it
    sq = sum_channels(g, g.op("Mul", [x, x]))
    return g.op("Mul", [x, g.op("Reciprocal", [g.op("Sqrt", [g.op("Max", [sq, g.const(eps2)])])])])


def image_smoothed(g: Graph, normal: str, mask: str, num_scales: int, sigma0: float, truncate: float) -> list[str]:
    """``smoothing.image_space_smoothed_normals``, one unit ``(B, 3, H, W)`` name per scale."""
    fg = g.op("Cast", [g.op("Greater", [mask, g.const(0.0)])], to=1)
    mn = [g.op("Mul", [nc, mask]) for nc in g.split(normal, [1, 1, 1], axis=1)]
    out = []
    for i in range(num_scales + 1):
        kernel = gaussian(sigma0 * math.sqrt(2.0) ** i, truncate)
        den = g.clip(blur(g, mask, kernel, 0), 1e-6, None)
        f = g.op("Concat", [g.op("Div", [blur(g, c, kernel, 0), den]) for c in mn], axis=1)
        out.append(g.op("Mul", [normalize3(g, f, 1e-24), fg]))
    return out


def relief_module(g: Graph, m: Any, inputs: dict[str, str], light: str | None, arm: str | None) -> str:
    """The graph of :class:`~torch_arelief.ApparentRelief`."""
    return descriptor(g, inputs["normal"], inputs["convexity"], inputs["mask"], m.sigma, m.scale, m.truncate)


def curvedness_module(g: Graph, m: Any, inputs: dict[str, str], light: str | None, arm: str | None) -> str:
    """The graph of :class:`~torch_arelief.Curvedness`."""
    return curvedness(g, inputs["normal"], inputs["mask"], m.sigma, m.truncate)


# ----------------------------------------------------------------- outline
def edge_pad(g: Graph, x: str, r: int) -> str:
    """``x`` grown by ``r`` pixels on each side, clamp-to-edge (``F.pad(mode="replicate")``), as two
    ``Concat`` nodes of edge slices (measured in the profile: onnxruntime's ``Pad`` is slow)."""
    big = np.iinfo(np.int64).max
    for axis in (2, 3):
        first = g.op(
            "Slice",
            [x, g.const([0], np.int64, "starts"), g.const([1], np.int64, "ends"), g.const([axis], np.int64, "axes")],
        )
        last = g.op(
            "Slice",
            [x, g.const([-1], np.int64, "starts"), g.const([big], np.int64, "ends"), g.const([axis], np.int64, "axes")],
        )
        x = g.op("Concat", [first] * r + [x] + [last] * r, axis=axis)
    return x


def edge_shifts(g: Graph, x: str, offsets: Sequence[tuple[int, int, float]]) -> list[str]:
    """``x(p + o)`` per offset with clamp-to-edge borders: one padded copy, one ``Slice`` each."""
    r = max(max(abs(dy), abs(dx)) for dy, dx, _ in offsets)
    if r == 0:
        return [x for _ in offsets]
    xp = edge_pad(g, x, r)
    big = np.iinfo(np.int64).max
    outs = []
    for dy, dx, _ in offsets:
        # rows r + dy .. r + dy + H of H + 2 r: the end counted from the back, -(r - dy) (none when dy = r)
        ends = [-(r - dy) if r - dy > 0 else big, -(r - dx) if r - dx > 0 else big]
        outs.append(
            g.op(
                "Slice",
                [
                    xp,
                    g.const([r + dy, r + dx], np.int64, "starts"),
                    g.const(ends, np.int64, "ends"),
                    g.const([2, 3], np.int64, "axes"),
                ],
            )
        )
    return outs


def outline_ink(g: Graph, mask: str, depth: str | None, width: float, depth_jump: float) -> str:
    """The outline's ink ``E (B, 1, H, W)``: :func:`torch_arelief.styles.outline.outline_ink`, op for op."""
    offsets = disc_offsets(width)
    rho = 0.5 * float(width)
    big = g.const(rho + 2.0)
    zero, one = g.const(0.0), g.const(1.0)
    # as the torch code: a = 1/2 - m (m > 0), b = m - 1/2 (m < 1), one Add and one Min per offset
    ab = g.op(
        "Concat",
        [
            g.op("Where", [g.op("Greater", [mask, zero]), g.sub_(0.5, mask), big]),
            g.op("Where", [g.op("Less", [mask, one]), g.add(mask, -0.5), big]),
        ],
        axis=1,
    )
    terms = [
        g.add(so, math.hypot(dy, dx)) if (dy, dx) != (0, 0) else so
        for so, (dy, dx, _) in zip(edge_shifts(g, ab, offsets), offsets)
    ]
    acc = g.op("Min", terms) if len(terms) > 1 else terms[0]
    a_in, a_out = g.split(acc, [1, 1], axis=1)
    ink = g.clip(g.sub_(rho + 0.5, g.op("Min", [g.op("Max", [a_in, a_out]), big])), 0.0, 1.0)
    if depth is None:
        return ink
    fg = g.op("Cast", [g.op("Greater", [mask, zero])], to=1)
    safe = g.op("Where", [g.op("Greater", [fg, zero]), depth, one])
    lz = g.op("Mul", [g.op("Log", [g.clip(safe, 1e-12, None)]), fg])
    both = g.op("Concat", [lz, fg], axis=1)
    by_k: dict[float, list[str]] = {}
    for so, (_, _, k) in zip(edge_shifts(g, both, offsets), offsets):
        zo, fo = g.split(so, [1, 1], axis=1)
        by_k.setdefault(k, []).append(g.op("Mul", [g.op("Abs", [g.op("Sub", [zo, lz])]), fo]))
    tau = float(depth_jump)
    ez = []
    for k, js in by_k.items():
        j = g.op("Max", js) if len(js) > 1 else js[0]
        jump = g.add(g.op("Exp", [j]), -1.0)
        t = g.clip(g.mul(g.add(jump, -tau), 1.0 / tau), 0.0, 1.0)
        ez.append(g.mul(g.op("Mul", [g.op("Mul", [t, t]), g.add(g.mul(t, -2.0), 3.0)]), float(k)))
    e = g.op("Max", ez) if len(ez) > 1 else ez[0]
    return g.op("Max", [ink, g.op("Mul", [e, fg])])


def outline(g: Graph, image: str, m: Any, inputs: dict[str, str]) -> str:
    """The outline of ``m`` (its ``outline`` width, ``outline_colour``; the ``depth`` input where the
    graph has one) over ``image``: :meth:`StyleBase.draw_outline`, one piece for every builder
    (:func:`build_model` applies it after the style's own graph)."""
    depth = inputs.get("depth")
    if depth is not None:
        bad = g.op("Or", [g.op("IsNaN", [depth]), g.op("IsInf", [depth])])
        depth = g.op("Relu", [g.op("Where", [bad, g.const(0.0), depth])])
    ink = outline_ink(g, inputs["mask"], depth, float(m.outline), defaults.OUTLINE_DEPTH_JUMP)
    colour = [float(v) for v in m.outline_colour]
    rgba = m.background is None
    keep = g.sub_(1.0, ink)
    c = g.const(np.array(colour, np.float32).reshape(1, -1, 1, 1), hint="outline_colour")
    if rgba:  # straight alpha: the last channel is the coverage
        big = np.iinfo(np.int64).max
        col = g.op(
            "Slice",
            [image, g.const([0], np.int64, "starts"), g.const([-1], np.int64, "ends"), g.const([1], np.int64, "axes")],
        )
        alpha = g.op(
            "Slice",
            [
                image,
                g.const([-1], np.int64, "starts"),
                g.const([big], np.int64, "ends"),
                g.const([1], np.int64, "axes"),
            ],
        )
        a2 = g.op("Add", [ink, g.op("Mul", [alpha, keep])])
        num = g.op("Add", [g.op("Mul", [c, ink]), g.op("Mul", [col, g.op("Mul", [alpha, keep])])])
        col2 = g.op(
            "Where", [g.op("Greater", [a2, g.const(0.0)]), g.op("Div", [num, g.clip(a2, 1e-12, None)]), g.const(0.0)]
        )
        return g.op("Concat", [col2, a2], axis=1)  # (an RGB line broadcasts a grey image to RGB)
    return g.op("Add", [g.op("Mul", [image, keep]), g.op("Mul", [c, ink])])


#: A graph builder: ``(graph, module, inputs, light input or None, arm input or None) -> output name``;
#: it raises :class:`Unsupported` for a configuration it does not write.
Builder = Callable[[Graph, Any, "dict[str, str]", "str | None", "str | None"], str]


def build_model(
    module: Any,
    build: Builder | None,
    fields: Sequence[str],
    output: str,
    *,
    opset: int,
    arm_input: bool,
    light_input: bool,
    out_channels: int,
    uses_curvedness: bool,
    strips: bool = True,
) -> Any:
    """The ``onnx.ModelProto`` of ``module``'s forward written by ``build``, or ``None`` when there is
    no builder or it does not write this configuration.

    ``fields`` are the G-buffer inputs in graph order; ``uses_curvedness`` says whether the graph
    filters ``m n`` (then its sum stands for the finiteness test of ``n`` and ``m``); ``out_channels`` is the
    output's channel count (from a torch run, so the declared shape is right).
    ``strips=False`` writes the curvedness with one-channel convolutions
    (:func:`curvedness_core`) instead of strips: for runtimes without NCHWc
    kernels (onnxruntime-web, ``ORT_ENABLE_EXTENDED``), where it is faster.
    """
    import onnx
    import onnx.helper as oh
    from onnx import TensorProto

    if build is None or opset < MIN_OPSET:
        return None
    g = Graph(opset, strips=strips)
    chans = {"normal": 3, "convexity": 2, "mask": 1, "depth": 1}
    inputs = {f: f for f in fields}
    graph_inputs = []
    for f in fields:
        c = chans.get(f)
        if c is None:  # multi-scale normals: 3 (b + 1)
            c = 3 * (int(getattr(module, "num_scales", 0)) + 1)
        graph_inputs.append(oh.make_tensor_value_info(f, TensorProto.FLOAT, ["batch", c, "height", "width"]))
    light = "light" if light_input else None
    arm = "arm" if arm_input else None
    if light_input:
        graph_inputs.append(oh.make_tensor_value_info("light", TensorProto.FLOAT, [3]))
    if arm_input:
        c = int(module.arm.texture.shape[0]) if getattr(module, "arm", None) is not None else 1
        graph_inputs.append(oh.make_tensor_value_info("arm", TensorProto.FLOAT, [c, "arm_height", "arm_width"]))

    def branch(sub: Graph) -> list[str]:
        ins = dict(inputs)
        if not sub.finite:
            _policy_exact(sub, ins)
        out = build(sub, module, ins, light, arm)
        if float(getattr(module, "outline", 0.0) or 0.0) > 0:  # every style's last step (StyleBase.draw_outline)
            out = outline(sub, out, module, ins)
        return [out]

    # one If for the whole frame: the sums of every input decide whether it is finite
    check = [inputs[f] for f in fields] + ([light] if light else []) + ([arm] if arm else [])
    if "normal" in fields and "mask" in fields and uses_curvedness:
        # m n, which the curvedness needs anyway, computed before the If: its sum is finite only
        # where both are (NaN * 0 and inf * 0 are NaN), so it replaces the sums of n and m
        mn = g.op("Mul", ["normal", "mask"])
        g.hoisted["normal*mask"] = mn
        check = [mn] + [c for c in check if c not in ("normal", "mask")]
    try:
        out = _guarded(g, check, branch, branch)[0]
    except Unsupported:
        return None
    g.nodes.append(oh.make_node("Identity", [out], [output]))
    graph = oh.make_graph(
        g.nodes,
        "torch_arelief",
        graph_inputs,
        [oh.make_tensor_value_info(output, TensorProto.FLOAT, ["batch", out_channels, "height", "width"])],
        initializer=g.inits,
    )
    model = oh.make_model(graph, opset_imports=[oh.make_opsetid("", opset)], producer_name="torch_arelief")
    model.ir_version = min(model.ir_version, 8)  # onnxruntime >= 1.14 reads IR 8
    onnx.checker.check_model(model)
    return model
