"""ONNX export of every shading module, checked against torch in onnxruntime.

An export failure fails its test: nothing here is skipped on error.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from torch_arelief import ARM, ApparentRelief, Curvedness, GBuffer
from torch_arelief.arm import ARMLookup
from torch_arelief.errors import DTypeError, ParameterError, ShapeError
from torch_arelief.onnx import ExportError, OnnxShader, export_onnx
from torch_arelief.pipeline import build_shader

pytest.importorskip("onnxruntime", reason="needs the 'onnx' extra: pip install 'torch_arelief[onnx]'")

EXPORT_SIZE = (48, 64)
SHAPES = [(1, 48, 64), (2, 37, 53)]  # the export shape, then an odd one with another batch size

#: float32 unit roundoff (24 significand bits, round to nearest).
U32 = 2.0**-24
#: Roundings on one pixel's path through a style, counted generously: the curvedness filters
#: (normalised convolution, two separable passes of K <= 13 positive taps, each pass's sum counted
#: as one rounding per tap, the worst case), the central differences and |J|, tanh(L / L0), the
#: descriptor, the bilinear lookup (4 products, 3 sums) and the style's blend: D = 40.
DEPTH = 40
#: onnxruntime's MLAS kernels and torch's (ATen scalar / AVX2 / AVX-512, oneDNN) round in other
#: places and orders, so each runtime's float32 result is within D u g of the exact value, g <= 2
#: the largest gain of a style on a unit-scale rounding (tanh and the presets' texel slopes), and the
#: two differ by at most 2 D u g = 160 u = 9.5e-6 <= PARITY (measured up to 20 u = 1.2e-6, varying
#: with ATEN_CPU_CAPABILITY).
PARITY = 1e-5
assert 2 * DEPTH * U32 * 2 <= PARITY
#: The exaggerated styles' condition number kappa = 1 / |l - n (n . l)| on the bumpy pictures of these
#: tests (every scale's normals, default light): <= 12.5 on 99 % of the foreground, 61-241 at the worst
#: pixel (measured per picture); see test_parity_soft for the bound it gives.
KAPPA_99, KAPPA_MAX = 14.0, 250.0


def exaggerated_bounds(contrast: float) -> tuple[float, float]:
    """(99th percentile, maximum) bounds of |onnxruntime - torch| for an exaggerated style."""
    typical = DEPTH**0.5 * U32 * contrast
    return typical * KAPPA_99, typical * KAPPA_MAX


def _bumpy_gbuffer(b: int, h: int, w: int, scales: int = 0, seed: int = 0) -> GBuffer:
    """A lit, bumpy blob: a sphere-like disk with ripples, plausible D and smoothed normals."""
    g = torch.Generator().manual_seed(seed)
    y, x = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    x, y = x[None].repeat(b, 1, 1), y[None].repeat(b, 1, 1)
    phase = torch.rand(b, 1, 1, generator=g) * 6
    r2 = x**2 + y**2
    m = (r2 < 0.85).float()
    bump = 0.15 * torch.sin(9 * x + phase) * torch.cos(7 * y)
    n = torch.stack([x + bump, -y + bump, torch.sqrt((1 - r2).clamp_min(0.05))], 1)
    n = n / n.norm(dim=1, keepdim=True) * m[:, None]
    ang = torch.atan2(torch.sin(5 * x + phase), torch.cos(4 * y)) * 0.5 - math.pi / 8
    d = torch.stack([torch.cos(ang), torch.sin(ang)], 1)
    d = torch.where(d[:, :1] >= d[:, 1:], d, d.flip(1)) * m[:, None]  # k1 >= k2
    extras = {}
    if scales:
        extras["smoothed_normals"] = torch.cat(
            [
                torch.nn.functional.normalize(n + 0.1 * k * torch.tensor([0, 0, 1.0]).view(1, 3, 1, 1), dim=1)
                * m[:, None]
                for k in range(scales + 1)
            ],
            1,
        )
    return GBuffer.from_tensors(n, convexity=d, mask=m[:, None], **extras)


def _feed(shader: OnnxShader, gb: GBuffer, module: torch.nn.Module) -> dict[str, np.ndarray]:
    feed = {}
    for name in shader.inputs:
        if name == "light":
            light = module.light.tensor() if hasattr(module.light, "tensor") else torch.as_tensor(module.light)
            feed[name] = light.detach().float().reshape(3).numpy()
        elif name == "arm":
            feed[name] = module.arm.texture.detach().numpy()
        elif hasattr(gb, name):
            feed[name] = getattr(gb, name).numpy()
        else:
            feed[name] = gb.extras[name].numpy()
    return feed


def _torch_out(module: torch.nn.Module, gb: GBuffer) -> torch.Tensor:
    with torch.no_grad():
        if isinstance(module, Curvedness):
            return module(gb.normal, gb.mask)
        if isinstance(module, ApparentRelief):
            return module(gb.normal, gb.convexity, gb.mask)
        return module(gb)


SOFT = {
    "curvedness": lambda: Curvedness(sigma=1.5),
    "relief": lambda: ApparentRelief(sigma=2.0),
    "cel": lambda: build_shader("cel"),
    "descriptor": lambda: build_shader("descriptor"),
    "lambert": lambda: build_shader("lambert"),
    "xtoon": lambda: build_shader("xtoon"),  # r at the screen scale (smooth_relief_onnx)
    "xtoon-raw": lambda: build_shader("xtoon", smooth_relief=False),
    "counter-soft": lambda: build_shader("counter", temperature=0.05),
    "exaggerated-image": lambda: build_shader("exaggerated", source="image", num_scales=2),
    "exaggerated-gbuffer": lambda: build_shader("exaggerated", num_scales=2),
    "lines": lambda: build_shader("lines"),
}


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return {"dir": tmp_path_factory.mktemp("onnx"), "cache": {}}


def _export(exported: dict, key: str, module: torch.nn.Module, **kw) -> OnnxShader:
    ck = (key, tuple(sorted(kw.items())))
    if ck not in exported["cache"]:
        path = export_onnx(
            module, exported["dir"] / f"{key}-{len(exported['cache'])}.onnx", example_size=EXPORT_SIZE, **kw
        )
        exported["cache"][ck] = OnnxShader(path)
    return exported["cache"][ck]


@pytest.mark.numerics
@pytest.mark.parametrize("key", sorted(SOFT))
def test_parity_soft(exported: dict, key: str) -> None:
    """Every soft style in onnxruntime against torch, float32: within PARITY (derived above).

    The exaggerated styles re-project the light on the coarser scale's normal,
    ``l' = normalize(l - n (n . l))``, which amplifies a relative rounding by
    ``kappa = 1 / |l - n (n . l)|`` and is then scaled by the contrast ``a``: per pixel the
    runtimes differ by at most ``a D u kappa`` (the image is ``1/2 + 1/2 sum k_i c_i`` with
    ``sum k_i <= 1``: the 1/2 cancels the factor two between the runtimes) and typically by
    ``a sqrt(D) u kappa`` (roundings of random sign). On these pictures ``kappa <= KAPPA_99 = 14``
    on 99 % of the foreground and ``kappa <= KAPPA_MAX = 250`` everywhere (computed on the
    G-buffer source's normals; the image source smooths the same picture), so the 99th percentile
    is bounded by ``a sqrt(D) u 14 = 5.3e-6 a`` and the maximum by ``a sqrt(D) u 250 = 9.4e-5 a``
    (measured: p99 <= 2.5e-7 a, max <= 1.7e-6 a, under ATEN_CPU_CAPABILITY=default and avx2).
    The high percentile replaces a count of pixels above 1e-6 a (<= 0.1 % of the picture), which
    was zero to two pixels of ~3000 depending on the CPU's kernels: three would have failed.
    """
    module = SOFT[key]().eval()
    shader = _export(exported, key, module)
    scales = getattr(module, "num_scales", 0) if "gbuffer" in key else 0
    for b, h, w in SHAPES:
        gb = _bumpy_gbuffer(b, h, w, scales=scales, seed=h)
        ref = _torch_out(module, gb)
        out = shader(**_feed(shader, gb, module))
        assert out.shape == ref.shape, (key, b, h, w)
        assert ref.std() > 1e-3, f"{key}: the test picture is trivial"
        diff = (out - ref).abs()
        if key.startswith("exaggerated"):
            # ill-conditioned where the coarse normal is aligned with l (docstring): bound the
            # 99th percentile of the foreground, and the maximum at the picture's worst kappa
            fg = (gb.mask > 0).expand_as(diff)
            p99, worst = exaggerated_bounds(module.contrast)
            assert float(diff[fg].quantile(0.99)) <= p99, (key, b, h, w)
            assert diff.max().item() <= worst, (key, b, h, w)
        else:
            assert diff.max().item() <= PARITY, (key, b, h, w)


@pytest.mark.numerics
def test_parity_hard_threshold(exported: dict) -> None:
    module = build_shader("counter").eval()
    shader = _export(exported, "counter-hard", module)
    for b, h, w in SHAPES:
        gb = _bumpy_gbuffer(b, h, w, seed=w)
        ref = _torch_out(module, gb)
        out = shader(**_feed(shader, gb, module))
        assert out.shape == ref.shape
        assert 0.05 < ref.mean().item() < 0.95  # both sides of the threshold present
        differing = ((out - ref).abs() > 1e-3).float().mean().item()
        assert differing <= 0.002, differing  # only pixels sitting on the threshold may flip


@pytest.mark.numerics
def test_arm_as_input_needs_no_reexport(exported: dict) -> None:
    module = build_shader("xtoon").eval()
    shader = _export(exported, "xtoon-arm", module, arm_input=True, light_input=True)
    assert "arm" in shader.inputs and "light" in shader.inputs
    gb = _bumpy_gbuffer(2, 37, 53)
    painted = ARM.preset("relief", size=64).paint((0.3, -0.3), 0.4, 0.0)  # a different, smaller ARM
    feed = _feed(shader, gb, module)
    feed["arm"] = painted.texture.numpy()
    light = torch.tensor([-0.5, 0.3, 0.81])
    feed["light"] = (light / light.norm()).numpy()
    out = shader(**feed)
    with torch.no_grad():
        ref = module(gb, arm=painted.texture, light=light / light.norm())
    assert (out - ref).abs().max().item() <= PARITY
    base = shader(**_feed(shader, gb, module))
    assert (out - base).abs().max().item() > 1e-2  # the run-time ARM and light were used


@pytest.mark.numerics
def test_cel_arm_input(exported: dict) -> None:
    module = build_shader("cel").eval()
    shader = _export(exported, "cel-arm", module, arm_input=True)
    gb = _bumpy_gbuffer(1, 41, 43)
    tex = ARM.preset("features", size=32).texture
    out = shader(**{**_feed(shader, gb, module), "arm": tex.numpy()})
    with torch.no_grad():
        ref = module(gb, arm=tex)
    assert (out - ref).abs().max().item() <= PARITY


@pytest.mark.numerics
def test_arm_lookup_exports(exported: dict) -> None:
    class Lookup(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.lookup = ARMLookup(ARM.preset("colorcode", size=32))

        def forward(self, normal: torch.Tensor, convexity: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
            return self.lookup(convexity * 0.8)

    module = Lookup().eval()
    shader = _export(exported, "lookup", module)
    for b, h, w in SHAPES:
        gb = _bumpy_gbuffer(b, h, w)
        with torch.no_grad():
            ref = module(gb.normal, gb.convexity, gb.mask)
        assert (shader(**_feed(shader, gb, module)) - ref).abs().max().item() <= PARITY


def test_metadata(exported: dict) -> None:
    module = build_shader("counter", temperature=0.05)
    shader = _export(exported, "counter-soft", module)
    md = shader.metadata
    assert md["torch_arelief.style"] == "counter"
    params = json.loads(md["torch_arelief.params"])
    assert params["temperature"] == 0.05
    assert "row 0 = top" in md["torch_arelief.conventions"]
    import onnx

    model = onnx.load(str(shader.path))
    assert any(o.domain in ("", "ai.onnx") and o.version == 18 for o in model.opset_import)
    # counter-shading draws the outline by default (its registry entry): depth is an input for its depth edges
    assert [i.name for i in model.graph.input] == ["normal", "convexity", "mask", "depth"]
    assert [o.name for o in model.graph.output] == ["image"]
    plain = onnx.load(
        str(_export(exported, "counter-plain", build_shader("counter", temperature=0.05, outline=0)).path)
    )
    assert [i.name for i in plain.graph.input] == ["normal", "convexity", "mask"]


def test_shader_input_errors(exported: dict) -> None:
    module = build_shader("lambert")
    shader = _export(exported, "lambert", module)
    gb = _bumpy_gbuffer(1, 16, 16)
    ok = _feed(shader, gb, module)
    assert shader(**ok).shape == (1, 1, 16, 16) or shader(**ok).shape[0] == 1
    with pytest.raises(ShapeError, match="normal"):
        shader(**{**ok, "normal": ok["normal"][0]})  # wrong rank
    with pytest.raises(ShapeError, match="normal"):
        shader(**{**ok, "normal": ok["normal"][:, :2]})  # wrong channel count
    with pytest.raises(DTypeError, match="float32"):
        shader(**{**ok, "normal": ok["normal"].astype(np.float64)})
    with pytest.raises(DTypeError, match="float32"):
        shader(**{**ok, "normal": torch.from_numpy(ok["normal"]).double()})
    with pytest.raises(ParameterError, match="missing inputs"):
        shader(normal=ok["normal"])
    with pytest.raises(ParameterError, match="unknown inputs"):
        shader(**ok, position=ok["mask"])  # (depth is an input: the outline reads it)
    with pytest.raises(ShapeError, match="mask"):
        shader(**{**ok, "mask": np.ones((1, 1, 15, 16), np.float32)})
    with pytest.raises(DTypeError):
        shader(**{**ok, "normal": ok["normal"].tolist()})
    # a GBuffer works as well as keywords
    assert torch.equal(shader(gb), shader(**ok))


def test_export_errors(tmp_path) -> None:
    with pytest.raises(ParameterError, match="opset"):
        export_onnx(Curvedness(), tmp_path / "x.onnx", opset=13)
    with pytest.raises(ParameterError, match="holds no ARM"):
        export_onnx(build_shader("lambert"), tmp_path / "x.onnx", arm_input=True)

    class Broken(torch.nn.Module):
        def forward(self, normal, convexity, mask):
            if normal.sum() > 0:  # data-dependent Python control flow: not exportable
                return normal * 2
            return normal

    with pytest.raises(ExportError, match="Broken"):
        export_onnx(Broken(), tmp_path / "broken.onnx")
    with pytest.raises(ParameterError, match="no such ONNX file"):
        OnnxShader(tmp_path / "missing.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ParameterError, match="cannot load"):
        OnnxShader(tmp_path / "junk.onnx")
    with pytest.raises(ParameterError, match="optimization"):
        OnnxShader(tmp_path / "junk.onnx", optimization="fast")
