"""Recover an Apparent Relief Map from example pictures: inverse shading through the lookup.

Given G-buffers (several views, several meshes) and the pictures a style made
of them with an unknown ARM, :func:`fit_arm` finds a texture that reproduces
the pictures. The descriptor ``S`` of each view does not depend on the ARM,
so it is computed once; every step is then one bilinear lookup, the style
and their backward.

- **Parameterisation.** The texture is ``sin^2(pi theta / 2)`` with ``theta``
  unconstrained, so every step gives valid values in ``[0, 1]``. With
  ``symmetric=True`` (default) only the reachable half ``k1 >= k2`` is
  free and the other half mirrors it across the diagonal, as the presets do,
  so bilinear lookups next to the diagonal blend consistent texels.
- **Loss.** ``(sum_fg |pred - target|^2 + smoothness * TV(texture)) / N_fg``:
  the squared error summed over foreground pixels (weighted by the mask) and
  channels, plus a smoothed total variation ``sum sqrt(dx^2 + dy^2 + eps^2)``
  of the texture. Both are sums, so a texel reached with total bilinear weight
  ``w`` is biased by at most about ``2 * smoothness / w`` by the prior,
  whatever the number of pixels; texels no pixel reaches follow the prior
  alone (piecewise-smooth continuation of their neighbours) and are reported
  as not covered.
- **Optimiser.** Adam with a cosine-decayed learning rate: Adam moves texels
  that get tiny gradients (the prior's only) at the same pace as well covered
  ones, and the decay lets the final steps settle to a few 1e-3.
- **Coverage.** The summed bilinear weight of the foreground pixels on every
  texel (the adjoint of the lookup applied to the mask), each pixel weighted
  by how much the picture responds to ``r`` there (``sum_q |d picture_q / d r_p|``,
  1 for cel; small where counter-shading's soft threshold saturates, so those
  texels are honestly reported as unconstrained), folded across the diagonal
  when symmetric; ``coverage = weight >= min_weight``.
- **What is fitted.** Each named style as it renders by default, so the fitted
  ARM reproduces the pictures the user sees. X-Toon reads ``r`` at the screen
  scale (``smooth_relief=True``: a 1.5-pixel Gaussian of ``r``,
  :mod:`~torch_arelief.styles.relief_filter`), and its studio page draws it so: its
  fit matches the pictures, but a texel that only a thin band of pixels reaches is
  then blurred with its neighbours' (a deconvolution), so the texels themselves are
  recovered less exactly than from a per-pixel style (pass
  ``XToonShading(smooth_relief=False)`` as ``style`` to fit the per-pixel X-Toon).
  Counter-shading is the exception the other way: its registry's per-pixel variant
  (the paper's formula) is what both ``fit_arm`` and the studio page draw.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

from .. import defaults
from ..arm import ARM, arm_lookup
from ..checks import check_int, check_positive, check_tensor
from ..errors import ARMError, DTypeError, ParameterError, ShapeError
from ..gbuffer import GBuffer
from ..relief import DEFAULT_SCALE, DEFAULT_SIGMA, apparent_relief, curvedness
from ..styles.base import reads_light
from ..styles.registry import STYLES, StyleSpec, style_names
from ..styles.relief_filter import smooth_relief

__all__ = [
    "FIT_STYLES",
    "FitResult",
    "fit_arm",
    "arm_fit_loss",
    "descriptor",
    "total_variation",
    "texture_from_logits",
    "logits_from_texture",
    "lookup_weight",
    "foreground_psnr",
]

#: Styles :func:`fit_arm` knows by name (the registry's ``fit`` entries; any style module works too).
FIT_STYLES = style_names(fit=True)
#: Temperature of the soft counter-shading threshold used when fitting by name.
DEFAULT_TEMPERATURE = 0.1
# Smoothing of the TV's square root: keeps it differentiable (gradcheck) where the texture is flat.
_TV_EPS = 1e-3
# PSNR of a perfect match (MSE = 0) is reported as this many dB, not infinity.
_PSNR_CAP = 120.0


@dataclass
class FitResult:
    """What :func:`fit_arm` returns.

    Attributes:
        arm: the fitted :class:`~torch_arelief.ARM` (a buffer texture, values in ``(0, 1)``).
        losses: the total loss of every step (before that step's update).
        coverage: ``(h, w)`` bool, texels the pictures constrain (bilinear weight
            ``>= min_weight``); nothing is promised elsewhere.
        weight: ``(h, w)`` the summed bilinear weight of foreground pixels per texel,
            times the picture's sensitivity to ``r`` (named styles).
        psnr: foreground PSNR in dB of every example view with the fitted ARM.
        logits: the final unconstrained parameter (to continue a fit: ``init=``).
    """

    arm: ARM
    losses: list[float]
    coverage: torch.Tensor
    weight: torch.Tensor
    psnr: list[float] = field(default_factory=list)
    logits: torch.Tensor | None = None


# ------------------------------------------------------------ parameterisation
def _mirror(t: torch.Tensor) -> torch.Tensor:
    """Reflect ``(..., n, n)`` across the diagonal ``k1 = k2`` (texel ``(i, j)`` <- ``(n-1-j, n-1-i)``)."""
    return t.flip(-1).flip(-2).transpose(-1, -2)


def _upper(n: int, device: Any) -> torch.Tensor:
    """``(n, n)`` bool: texels of the unreachable half ``s2 > s1`` (row + col < n - 1)."""
    i = torch.arange(n, device=device).view(n, 1)
    j = torch.arange(n, device=device).view(1, n)
    return (i + j) < (n - 1)


def texture_from_logits(logits: torch.Tensor, symmetric: bool = True) -> torch.Tensor:
    """``sin^2(pi theta / 2)``, the unreachable half mirrored from the reachable one when ``symmetric``.

    The map sends every real ``theta`` into ``[0, 1]``, reaches 0 and 1 at
    finite ``theta`` (0 and 1 themselves) and is smooth. A sigmoid was tried
    first: texels meant to be exactly 0 or 1 need logits of +-5 or more, and
    the fit stalled around 29 dB in 200 steps where this map reaches 40+ dB.

    Args:
        logits: ``(C, n, n)`` (or ``(C, h, w)`` with ``symmetric=False``) unconstrained values.

    Returns:
        the texture, same shape, values in ``[0, 1]``.
    """
    half = 0.5 * math.pi * logits
    tex = torch.sin(half) ** 2
    if symmetric:
        up = _upper(tex.shape[-1], tex.device)
        tex = torch.where(up, _mirror(tex), tex)
    return tex


def logits_from_texture(texture: torch.Tensor) -> torch.Tensor:
    """The inverse of :func:`texture_from_logits` on ``[0, 1]``: ``theta = 2 asin(sqrt(v)) / pi``."""
    t = texture.detach().to(torch.float64).clamp(0.0, 1.0)
    return (2.0 / math.pi * torch.asin(torch.sqrt(t))).to(texture.dtype)


def total_variation(texture: torch.Tensor, eps: float = _TV_EPS) -> torch.Tensor:
    """Smoothed isotropic TV ``sum sqrt(dx^2 + dy^2 + eps^2) - eps`` of ``(..., C, h, w)`` (a scalar)."""
    dx = texture[..., :-1, 1:] - texture[..., :-1, :-1]
    dy = texture[..., 1:, :-1] - texture[..., :-1, :-1]
    return (torch.sqrt(dx * dx + dy * dy + eps * eps) - eps).sum()


# ------------------------------------------------------------------- the loss
def descriptor(
    normal: torch.Tensor,
    convexity: torch.Tensor,
    mask: torch.Tensor,
    sigma: float | None = None,
    scale: float | torch.Tensor | None = None,
) -> torch.Tensor:
    """``S = D tanh(L / scale)`` like :func:`~torch_arelief.apparent_relief`, with a tensor ``scale`` allowed.

    A 0-d tensor ``scale`` that requires grad receives the gradient of the
    curvedness normalisation (``apparent_relief`` takes a float).
    """
    sigma = DEFAULT_SIGMA if sigma is None else sigma
    scale = DEFAULT_SCALE if scale is None else scale
    if not isinstance(scale, torch.Tensor):
        return apparent_relief(normal, convexity, mask, sigma, scale)
    if scale.numel() != 1:
        raise ShapeError(f"scale: expected a scalar tensor, got shape {tuple(scale.shape)}")
    lval = curvedness(normal, mask, sigma)
    conv = torch.where(torch.isfinite(convexity), convexity, torch.zeros_like(convexity))
    return conv.to(lval.dtype) * torch.tanh(lval / scale.reshape(()).to(lval.dtype))


class _View:
    """One example: the fixed per-pixel inputs of a G-buffer and its target picture."""

    def __init__(self, g: GBuffer, target: torch.Tensor, s: torch.Tensor, light: Any) -> None:
        self.g, self.target, self.s, self.light = g, target, s, light
        self.mask = g.mask
        self.fg = float(g.mask.sum())


def _shade_fn(
    style: Any, *, background: Any, temperature: float, toon: Any, raw: bool = False
) -> Callable[[_View, torch.Tensor], torch.Tensor] | None:
    """``shade(view, r) -> picture`` for a named style: its registry entry's per-pixel variant
    (:attr:`~torch_arelief.styles.StyleSpec.per_pixel`: counter-shading's paper formula, each pixel's
    r its own texel's; to fit the de-speckled default, pass a ``CounterShading`` module as ``style``)
    and its :meth:`~torch_arelief.styles.StyleBase.shade_relief`; ``None`` for modules. A style that
    reads ``r`` at the screen scale (X-Toon) is fitted so, as it renders; ``raw=True``: without
    that smoothing (the picture as a per-pixel function of the smoothed ``r``, for :func:`_sensitivity`)."""
    if isinstance(style, nn.Module):
        return None
    spec = _fit_spec(style)
    options = {"background": background, "temperature": temperature, "toon": toon, **spec.per_pixel}
    if raw:
        options["smooth_relief"] = False
    module = spec.build(**{k: v for k, v in options.items() if k in spec.keywords()})

    def shade(v: _View, r: torch.Tensor) -> torch.Tensor:
        fields = module.check_fields({"normal": v.g.normal, "mask": v.mask})
        # the style's outline (its registry default) is drawn over the pictures it fits, as rendered
        return module.draw_outline(module.shade_relief(fields, r, v.light), {**fields, "depth": v.g.depth})

    return shade


def _fit_spec(style: Any) -> StyleSpec:
    if style not in FIT_STYLES:
        raise ParameterError(f"style: expected one of {FIT_STYLES} or a style module, got {style!r}")
    return STYLES[style]


def _style_fn(
    style: Any, *, background: Any, light: Any, temperature: float, toon: Any, sigma: Any, scale: Any
) -> Callable[[_View, torch.Tensor], torch.Tensor]:
    """``f(view, texture) -> picture``: from the view's fixed ``S`` for named styles; a module gets the G-buffer."""
    shade = _shade_fn(style, background=background, temperature=temperature, toon=toon)
    if shade is None:

        def run_module(v: _View, tex: torch.Tensor) -> torch.Tensor:
            kw = {"light": v.light} if v.light is not None and reads_light(style) else {}
            return style(v.g, arm=tex, **kw)

        return run_module
    return lambda v, tex: shade(v, arm_lookup(v.s, tex))


def _pixel_sensitivity(shade: Any, v: _View, r: torch.Tensor) -> torch.Tensor:
    """``(B, 1, H, W)``: ``sum_c |d picture_c / d r|`` at ``r`` of a per-pixel ``shade``."""
    with torch.enable_grad():
        r = r.detach().requires_grad_(True)
        out = shade(v, r)
        total = torch.zeros_like(r[:, :1])
        for c in range(out.shape[1]):
            (g,) = torch.autograd.grad(out[:, c].sum(), r, retain_graph=c + 1 < out.shape[1])
            total = total + g.abs().sum(dim=1, keepdim=True)
    return total / r.shape[1]


def _sensitivity(shade: Any, v: _View, tex: torch.Tensor, raw: Any = None) -> torch.Tensor:
    """``(B, 1, H, W)``: ``sum_q sum_c |d picture_c(q) / d r(p)|`` at the fitted texture.

    ``raw`` (a style that reads ``r`` at the screen scale: ``picture = raw(r_s)``, ``r_s = K clamp(r, 0, 1)``
    with the positive weights ``K`` of :func:`~torch_arelief.styles.relief_filter.smooth_relief`): the sum
    is ``K^T |d raw / d r_s|``. The gradient of ``sum(picture)`` would be ``K^T (d raw / d r_s)``, whose
    signs cancel where the toon's detail slope changes sign (at the terminator)."""
    r = arm_lookup(v.s, tex).detach()
    if raw is None:
        return _pixel_sensitivity(shade, v, r)
    with torch.enable_grad():
        x = r.requires_grad_(True)
        rs = smooth_relief(x.clamp(0.0, 1.0), v.mask)
        d = _pixel_sensitivity(raw, v, rs.detach())
        (g,) = torch.autograd.grad((rs * d).sum(), x)
    return g.sum(dim=1, keepdim=True) / r.shape[1]


def _sq_error(pred: torch.Tensor, v: _View) -> torch.Tensor:
    """``sum_fg (pred - target)^2``: mask-weighted, summed over pixels and channels."""
    if pred.shape != v.target.shape:
        raise ShapeError(
            f"target: the style makes pictures of shape {tuple(pred.shape)} from this G-buffer, "
            f"the target has shape {tuple(v.target.shape)} (channels must match the style's output)"
        )
    d = pred - v.target
    return (d * d * v.mask).sum()


def arm_fit_loss(
    texture: torch.Tensor,
    gbuffer: GBuffer,
    target: torch.Tensor,
    *,
    style: Any = "cel",
    sigma: float | None = None,
    scale: float | torch.Tensor | None = None,
    smoothness: float = 1e-4,
    light: Any = None,
    temperature: float = DEFAULT_TEMPERATURE,
    toon: Any = "detail",
    background: Any = 1.0,
) -> torch.Tensor:
    """The loss :func:`fit_arm` minimises, end to end from the G-buffer (for gradients and gradcheck).

    ``(sum_fg |style(ARM(S)) - target|^2 + smoothness TV(texture)) / sum(mask)``
    with ``S`` recomputed from ``gbuffer``: differentiable in the texture, the
    G-buffer's normals (through the curvedness and the style) and a tensor ``scale``.

    Args:
        texture: ``(C, h, w)`` ARM texture (values in [0, 1]).
        gbuffer: the view, batch ``B``.
        target: ``(B, C', H, W)`` the picture.
        style, light, temperature, toon, background: as in :func:`fit_arm`.
        sigma, scale: the descriptor's curvedness scale and ``L0`` (``scale`` may be a tensor).
        smoothness: weight of the total-variation prior.

    Returns:
        a 0-d tensor.
    """
    check_tensor(texture, "texture")
    s = descriptor(gbuffer.normal, gbuffer.convexity, gbuffer.mask, sigma, scale)
    v = _View(gbuffer, target, s, defaults.LIGHT if light is None else light)
    f = _style_fn(
        style, background=background, light=light, temperature=temperature, toon=toon, sigma=sigma, scale=scale
    )
    err = _sq_error(f(v, texture), v)
    return (err + smoothness * total_variation(texture)) / gbuffer.mask.sum().clamp_min(1.0)


# ---------------------------------------------------------------- validation
def _as_list(x: Any, name: str) -> list[Any]:
    if isinstance(x, (GBuffer, torch.Tensor)):
        return [x]
    if isinstance(x, (list, tuple)):
        return list(x)
    raise DTypeError(f"{name}: expected a GBuffer/tensor or a list of them, got {type(x).__name__}")


def _check_examples(gbuffers: Any, targets: Any) -> tuple[list[GBuffer], list[torch.Tensor]]:
    gs = _as_list(gbuffers, "gbuffers")
    ts = _as_list(targets, "targets")
    if not gs:
        raise ParameterError("gbuffers: expected at least one G-buffer to fit to, got an empty list")
    if not ts:
        raise ParameterError("targets: expected at least one target picture, got an empty list")
    if len(gs) != len(ts):
        raise ShapeError(f"targets: expected one target per G-buffer ({len(gs)}), got {len(ts)}")
    out_t = []
    for i, (g, t) in enumerate(zip(gs, ts)):
        if not isinstance(g, GBuffer):
            raise DTypeError(f"gbuffers[{i}]: expected a GBuffer, got {type(g).__name__}")
        check_tensor(t, f"targets[{i}]")
        if not t.is_floating_point():
            raise DTypeError(f"targets[{i}]: expected a floating-point picture in [0, 1], got dtype {t.dtype}")
        if t.dim() == 3:
            t = t.unsqueeze(0)
        if t.dim() != 4:
            raise ShapeError(f"targets[{i}]: expected (B, C, H, W) or (C, H, W), got shape {tuple(t.shape)}")
        if t.shape[0] != g.batch_size or tuple(t.shape[2:]) != g.size:
            raise ShapeError(
                f"targets[{i}]: expected a picture of {g.batch_size} x (C, {g.size[0]}, {g.size[1]}) "
                f"to match gbuffers[{i}], got shape {tuple(t.shape)}"
            )
        if not bool(torch.isfinite(t).all()):
            bad = int((~torch.isfinite(t)).sum())
            raise ParameterError(f"targets[{i}]: expected finite values, got {bad} NaN/infinite pixels")
        if float(g.mask.sum()) <= 0:
            raise ParameterError(f"gbuffers[{i}]: the view has no foreground pixel: nothing to fit")
        out_t.append(t)
    return gs, out_t


def _init_logits(init: Any, size: int, channels: int, symmetric: bool, dtype: torch.dtype, device: Any) -> torch.Tensor:
    if init is None:
        return torch.full((channels, size, size), 0.5, dtype=dtype, device=device)  # sin^2(pi / 4) = 0.5
    if isinstance(init, (int, float)) and not isinstance(init, bool):
        v = float(init)
        if not 0.0 <= v <= 1.0:
            raise ParameterError(f"init: expected a constant in [0, 1], got {v}")
        return logits_from_texture(torch.full((channels, size, size), v, dtype=dtype, device=device))
    tex = init.texture if isinstance(init, ARM) else init
    check_tensor(tex, "init")
    if tex.dim() != 3:
        raise ShapeError(f"init: expected an ARM or a (C, h, w) texture, got shape {tuple(tex.shape)}")
    if symmetric and tex.shape[1] != tex.shape[2]:
        raise ShapeError(f"init: symmetric fitting needs a square ARM, got {tuple(tex.shape[1:])}")
    t = tex.detach().to(device=device, dtype=dtype)
    if not bool(torch.isfinite(t).all()) or float(t.min()) < 0 or float(t.max()) > 1:
        raise ARMError("init: expected texture values in [0, 1]")
    return logits_from_texture(t)


# ------------------------------------------------------------------ coverage
def lookup_weight(s: torch.Tensor, mask: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """``(h, w)`` summed bilinear weight that the foreground pixels of ``S`` put on each texel.

    The adjoint of :func:`~torch_arelief.arm_lookup` applied to the mask: the
    gradient of ``sum(mask * lookup(S, T))`` with respect to ``T``.
    """
    with torch.enable_grad():
        tex = torch.zeros(1, *size, dtype=s.dtype, device=s.device, requires_grad=True)
        (arm_lookup(s.detach(), tex) * mask).sum().backward()
    assert tex.grad is not None
    return tex.grad[0]


def foreground_psnr(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """``(B,)`` PSNR in dB of each picture over its foreground (mask-weighted MSE, peak 1).

    A perfect match reports 120 dB.
    """
    m = mask.to(pred.dtype)
    mse = ((pred - target) ** 2 * m).sum(dim=(1, 2, 3)) / (m.sum(dim=(1, 2, 3)) * pred.shape[1]).clamp_min(1e-12)
    return (10.0 * torch.log10(1.0 / mse.clamp_min(10.0 ** (-_PSNR_CAP / 10.0)))).clamp(max=_PSNR_CAP)


# ----------------------------------------------------------------------- fit
def fit_arm(
    gbuffers: GBuffer | Sequence[GBuffer],
    targets: torch.Tensor | Sequence[torch.Tensor],
    *,
    style: Any = "cel",
    steps: int = 400,
    lr: float = 0.2,
    init: Any = None,
    size: int = 64,
    channels: int | None = None,
    smoothness: float = 1e-4,
    symmetric: bool = True,
    sigma: float | None = None,
    scale: float | None = None,
    light: Any = None,
    temperature: float = DEFAULT_TEMPERATURE,
    toon: Any = "detail",
    background: Any = 1.0,
    min_weight: float = 1.0,
    progress: bool = True,
    callback: Callable[[int, float], None] | None = None,
) -> FitResult:
    """Fit an ARM so that a style reproduces example pictures of given G-buffers.

    Args:
        gbuffers: one :class:`~torch_arelief.GBuffer` or a list (several views,
            several meshes, any sizes); each holds a batch of views.
        targets: the pictures, one ``(B, C, H, W)`` (or ``(C, H, W)``) tensor in
            ``[0, 1]`` per G-buffer, same ``B``, ``H``, ``W``; composited over
            ``background`` (only foreground pixels count).
        style: ``"cel"`` (the picture is ``r``; ``C`` = the ARM's channels),
            ``"xtoon"`` (``toon`` texture, detail ``r`` at the screen scale, as X-Toon
            renders: the module docstring), ``"counter"`` (the paper's per-pixel formula,
            soft threshold at ``temperature``), or any style module called as
            ``style(gbuffer, arm=texture)`` whose output is differentiable in ``r``.
        steps: optimisation steps (>= 1).
        lr: Adam's initial learning rate on the logits (cosine-decayed to 1 %).
        init: ``None`` (constant 0.5), a constant in ``[0, 1]``, an ARM or a
            ``(C, h, w)`` texture to start from (its size wins over ``size``).
        size: texels per side of the fitted (square) ARM.
        channels: ARM channels (default: the targets' for cel, 1 otherwise).
        smoothness: weight of the total-variation prior (see the module docstring).
        symmetric: fit only the reachable half ``k1 >= k2`` and mirror it.
        sigma, scale: the descriptor's curvedness scale (pixels) and ``L0``,
            as the pictures were made with (defaults: the library's).
        light: light of the shaded styles: one for all, or one per G-buffer (a list).
        temperature, toon, background: style parameters (see the styles).
        min_weight: bilinear weight from which a texel counts as covered.
        progress: show a tqdm progress bar (when tqdm is installed).
        callback: ``callback(step, loss)`` after every step.

    Returns:
        :class:`FitResult` (ARM, per-step loss, coverage mask, texel weights, per-view PSNR).

    Raises:
        ParameterError: empty lists, NaN targets, views without foreground, bad steps / lr.
        ShapeError: a target whose batch or size differs from its G-buffer, or
            whose channels differ from the style's output.
        DTypeError: not G-buffers / tensors.

    Example:
        >>> import torch
        >>> from torch_arelief import GBuffer
        >>> n = torch.zeros(1, 3, 16, 16); n[:, 2] = 1
        >>> g = GBuffer.from_tensors(n)
        >>> fit_arm(g, torch.full((1, 1, 16, 16), 0.3), steps=5, size=8, progress=False).arm.size
        (8, 8)
    """
    steps = check_int(steps, "steps", minimum=1)
    lr = check_positive(lr, "lr")
    smoothness = float(smoothness)
    if not math.isfinite(smoothness) or smoothness < 0:
        raise ParameterError(f"smoothness: expected a number >= 0, got {smoothness}")
    size = check_int(size, "size", minimum=2)
    spec = None if isinstance(style, nn.Module) else _fit_spec(style)
    gs, ts = _check_examples(gbuffers, targets)
    lights = list(light) if isinstance(light, list) else [light] * len(gs)
    if len(lights) != len(gs):
        raise ShapeError(f"light: expected one light per G-buffer ({len(gs)}), got {len(lights)}")
    dtype, device = gs[0].dtype, gs[0].device
    if channels is None:
        # a style that reads colour ARMs fits the target's channels; the others one relief value
        channels = int(ts[0].shape[1]) if spec is not None and spec.arm_channels != (1,) else 1
    if isinstance(init, (ARM, torch.Tensor)):
        tex0 = init.texture if isinstance(init, ARM) else init
        size, channels = int(tex0.shape[-1]), int(tex0.shape[-3])
    logits = nn.Parameter(_init_logits(init, size, channels, symmetric, dtype, device))

    views = []
    with torch.no_grad():
        for g, t, li in zip(gs, ts, lights):
            s = descriptor(g.normal, g.convexity, g.mask, sigma, scale)
            views.append(_View(g, t.to(device=device, dtype=dtype), s, defaults.LIGHT if li is None else li))
    f = _style_fn(
        style, background=background, light=light, temperature=temperature, toon=toon, sigma=sigma, scale=scale
    )
    n_fg = sum(v.fg for v in views)

    opt = torch.optim.Adam([logits], lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps, eta_min=0.01 * lr)
    bar = _progress(steps, progress, "fit-arm")
    losses: list[float] = []
    for step in range(steps):
        opt.zero_grad(set_to_none=True)
        tex = texture_from_logits(logits, symmetric)
        err = sum(_sq_error(f(v, tex), v) for v in views)
        loss = (err + smoothness * total_variation(tex)) / n_fg
        loss.backward()
        opt.step()
        sched.step()
        value = float(loss.detach())
        losses.append(value)
        if bar is not None:
            bar.update(1)
            if step % 10 == 0 or step == steps - 1:
                bar.set_postfix(loss=f"{value:.3g}")
        if callback is not None:
            callback(step, value)
    if bar is not None:
        bar.close()

    with torch.no_grad():
        tex = texture_from_logits(logits.detach(), symmetric)
        shade = _shade_fn(style, background=background, temperature=temperature, toon=toon)
        raw = None
        if spec is not None and "smooth_relief" in spec.options:
            raw = _shade_fn(style, background=background, temperature=temperature, toon=toon, raw=True)
        weight = sum(
            lookup_weight(v.s, v.mask if shade is None else v.mask * _sensitivity(shade, v, tex, raw), (size, size))
            for v in views
        )
        assert isinstance(weight, torch.Tensor)
        if symmetric:
            folded = weight + _mirror(weight)
            weight = torch.where(torch.eye(size, dtype=torch.bool, device=device).flip(-1), weight, folded)
        psnr = [p for v in views for p in foreground_psnr(f(v, tex), v.target, v.mask).tolist()]
    return FitResult(
        arm=ARM(tex.clone()),
        losses=losses,
        coverage=weight >= min_weight,
        weight=weight,
        psnr=psnr,
        logits=logits.detach().clone(),
    )


def _progress(total: int, enabled: bool, desc: str) -> Any:
    if not enabled:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # progress bars are a nicety, never a requirement
        return None
    return tqdm(total=total, desc=desc, leave=False)
