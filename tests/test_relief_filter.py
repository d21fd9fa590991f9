"""The relief value at the screen scale (styles.relief_filter) and what it does to exaggerated shading."""

from __future__ import annotations

import math

import pytest
import torch

from torch_arelief import GBuffer
from torch_arelief.diagnostics import hard_steps
from torch_arelief.errors import DTypeError
from torch_arelief.geometry.smoothing import image_space_smoothed_normals
from torch_arelief.styles.exaggerated import ExaggeratedShading
from torch_arelief.styles.registry import STYLES
from torch_arelief.styles.relief_filter import SMOOTHING, SMOOTHING_RADIUS, smooth_relief


def test_a_constant_relief_is_unchanged_on_the_foreground_and_zero_off_it():
    mask = torch.ones(1, 1, 20, 24)
    mask[..., 5:9, 3:11] = 0.0  # a hole: its pixels take no part
    mask[..., :, 20:] = 0.0
    out = smooth_relief(torch.full((1, 1, 20, 24), 0.37), mask)
    fg = mask > 0
    assert (out[fg] - 0.37).abs().max() < 1e-6
    assert (out[~fg] == 0).all()


def test_one_pixel_spreads_by_the_normalised_gaussian():
    r = torch.zeros(1, 1, 17, 17, dtype=torch.float64)  # every window that sees the pixel lies inside
    r[..., 8, 8] = 1.0
    out = smooth_relief(r, torch.ones_like(r))
    w1 = [math.exp(-(o * o) / (2 * SMOOTHING**2)) for o in range(-SMOOTHING_RADIUS, SMOOTHING_RADIUS + 1)]
    total = sum(w1) ** 2
    assert abs(float(out[0, 0, 8, 8]) - 1.0 / total) < 1e-12
    assert abs(float(out[0, 0, 8, 10]) - w1[SMOOTHING_RADIUS + 2] * w1[SMOOTHING_RADIUS] / total) < 1e-12
    assert float(out[0, 0, 8, 8 + SMOOTHING_RADIUS + 1]) == 0.0  # truncated at the radius
    assert abs(float(out.sum()) - 1.0) < 1e-12  # nothing lost inside the image


def test_the_gradient_reaches_r():
    r = torch.rand(1, 1, 9, 9, dtype=torch.float64, requires_grad=True)
    m = torch.ones(1, 1, 9, 9, dtype=torch.float64)
    m[..., :2, :] = 0
    assert torch.autograd.gradcheck(lambda x: smooth_relief(x, m), (r,))


def test_exaggerated_shading_has_fewer_hard_steps_where_r_switches_per_pixel():
    # smoothed normals with detail at every scale; a convexity whose sign flips from column to column,
    # so the relief ARM's r switches between its ends from one pixel to the next
    h = w = 48
    y, x = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    n = torch.stack([0.6 * torch.sin(9 * x), 0.6 * torch.cos(7 * y), torch.ones_like(x)])[None]
    n = n / n.norm(dim=1, keepdim=True)
    m = torch.ones(1, 1, h, w)
    sn = image_space_smoothed_normals(n, m, 4, 1.0)
    sign = torch.where(torch.arange(w) % 2 == 0, 1.0, -1.0).view(1, 1, 1, w).expand(1, 1, h, w)
    conv = torch.cat([sign, 0.5 * sign], dim=1)
    conv = conv / conv.norm(dim=1, keepdim=True)
    g = GBuffer.from_tensors(n, conv, m, smoothed_normals=sn)
    kw = dict(num_scales=4, sigma=1.0, scale=0.05, outline=0)
    raw = ExaggeratedShading(smooth_relief=False, **kw)(g)
    smooth = ExaggeratedShading(**kw)(g)
    assert float(hard_steps(raw, m)) > 0.05  # the per-pixel switch is a seam at every column
    assert float(hard_steps(smooth, m)) < 0.1 * float(hard_steps(raw, m))


def test_the_studio_redraws_whole_frames_for_styles_that_read_neighbours():
    for name in ("exaggerated", "lines", "xtoon"):
        spec = STYLES[name]
        assert spec.neighbours
        assert name == "lines" or "smooth_relief" in spec.options  # lines always smooths
        src = spec.glsl_source()
        assert src is not None
        assert not [line for line in src.splitlines() if line.startswith("// #include")]  # spliced in
        assert "float smoothedRelief(" in src and ("smoothedRelief(px)" in src or name == "lines")  # lines: c[i]


def test_smooth_relief_is_a_typed_option():
    with pytest.raises(DTypeError, match="smooth_relief: expected True or False, got int"):
        ExaggeratedShading(smooth_relief=1)
    assert "smooth_relief=False" in repr(ExaggeratedShading(smooth_relief=False))
