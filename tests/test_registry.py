"""The style registry and the style base class (issue 24, items 1-3).

Every consumer derives its styles from ``torch_arelief.styles.STYLES``; every style is a
``StyleBase`` whose signature type checkers and ``help()`` see; a new style is one module
and one registry entry.
"""

from __future__ import annotations

import inspect
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from torch_arelief import ARM, GBuffer  # noqa: E402
from torch_arelief.errors import DTypeError, ParameterError  # noqa: E402
from torch_arelief.styles import STYLES, StyleBase, StyleSpec, registry  # noqa: E402
from torch_arelief.styles.base import as_arm  # noqa: E402


def _flat(size: int = 16) -> GBuffer:
    n = torch.zeros(1, 3, size, size)
    n[:, 2] = 1
    return GBuffer.from_tensors(n, torch.full((1, 2, size, size), 0.7071), torch.ones(1, 1, size, size))


@pytest.mark.parametrize("name", list(STYLES))
def test_every_entry_is_a_style_base(name: str) -> None:
    spec = STYLES[name]
    cls = spec.module_class()
    assert issubclass(cls, StyleBase)
    module = spec.build()
    assert isinstance(module, cls)
    if spec.arm is None:
        assert module.arm is None
    else:
        torch.testing.assert_close(module.arm.texture, ARM.preset(spec.arm).texture)
        assert module.arm.channels in spec.arm_channels
    params = inspect.signature(cls).parameters
    for kw in spec.keywords():  # the keywords build_shader passes exist on the constructor
        assert kw in params, (name, kw)
    assert "convexity" in params  # a real parameter, not one added by a decorator
    assert (spec.onnx is None) == (spec.onnx_builder() is None)
    if spec.glsl is not None:
        assert "vec3 shadeStyle(" in spec.glsl_source()


def test_consumers_derive_from_the_registry() -> None:
    from torch_arelief import pipeline
    from torch_arelief.cli import STYLES as CLI_STYLES
    from torch_arelief.studio.views import STUDIO_STYLES
    from torch_arelief.train.fit import FIT_STYLES

    names = tuple(STYLES)
    assert CLI_STYLES[: len(names)] == names and set(CLI_STYLES[len(names) :]) == set(pipeline.VIEWS)
    assert pipeline.SHADING_STYLES == names
    assert STUDIO_STYLES == tuple(n for n, s in STYLES.items() if s.glsl)
    assert FIT_STYLES == tuple(n for n, s in STYLES.items() if s.fit)
    from torch_arelief.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command").choices
    for cmd in ("animate",):
        style = next(a for a in sub[cmd]._actions if a.dest == "style")
        assert tuple(style.choices) == names
    studio_style = next(a for a in sub["studio"]._actions if a.dest == "style")
    assert tuple(studio_style.choices) == STUDIO_STYLES


def test_a_new_style_is_one_module_and_one_entry(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    from torch_arelief.pipeline import build_shader

    entry = StyleSpec("poster", "two tones", "_toy_style:PosterShading", arm="relief", reads=("convexity",))
    monkeypatch.setattr(registry, "STYLES", {**STYLES, "poster": entry})
    module = build_shader("poster", light=(0, 0, 1))
    g = _flat()
    out = module(g)
    assert out.shape == (1, 1, 16, 16) and float(out.min()) >= 0
    # it inherits the whole edge: the convexity source, the overrides, the checks, the precision policy
    assert module.convexity_source == "auto"
    assert module(g.normal, g.mask).shape == out.shape  # tensors without D: D from the image ("auto")
    assert module(g.to(torch.bfloat16)).dtype == torch.bfloat16
    with pytest.raises(ParameterError, match="scale"):
        build_shader("poster", scale=1e-9)
    from torch_arelief.onnx import export_onnx

    path = export_onnx(module, tmp_path / "poster.onnx", example_size=(16, 20))  # traced: no builder given
    assert path.is_file()


@pytest.mark.parametrize("name", [n for n, s in STYLES.items() if s.arm is not None])
def test_the_same_parameter_follows_the_same_rule(name: str) -> None:
    """Issue 24: XToon, Counter and Exaggerated accepted scale=1e-9; Cel and ApparentRelief refused it."""
    cls = STYLES[name].module_class()
    for bad in (1e-9, 0.0, -1.0, float("nan")):
        with pytest.raises(ParameterError, match="scale"):
            cls(scale=bad)
    for bad in (0.0, -2.0, float("inf")):
        with pytest.raises(ParameterError, match="sigma"):
            cls(sigma=bad)
    with pytest.raises(ParameterError, match="backend"):
        cls(backend="numba")
    with pytest.raises(ParameterError, match="mode"):
        cls(mode="cubic")


def test_arm_is_anything_as_arm_reads(tmp_path: Path) -> None:
    from torch_arelief import CelShading

    # the README's captions print exactly this call; it raised DTypeError (ARM(arm), not as_arm)
    assert CelShading(arm="colorcode").arm.channels == 3
    path = ARM.preset("features", 16).save(tmp_path / "arm.png")
    assert CelShading(arm=path).arm.size == (16, 16)
    assert CelShading(arm=str(path)).arm.size == (16, 16)
    with pytest.raises(ParameterError, match="preset"):
        as_arm("no_such_preset")
    with pytest.raises(DTypeError, match="arm"):
        as_arm(42)


def test_per_call_overrides_name_what_a_style_reads() -> None:
    from torch_arelief import CelShading, LambertShading

    g = _flat()
    with pytest.raises(ParameterError, match="light"):
        CelShading()(g, light=(0, 0, 1))
    with pytest.raises(ParameterError, match="arm"):
        LambertShading()(g, arm=ARM.preset("relief", 8))
    painted = ARM.constant(0.25, size=8)
    out = CelShading()(g, arm=painted)
    torch.testing.assert_close(out, torch.full_like(out, 0.25))


def test_signatures_are_real() -> None:
    from torch_arelief import CelShading, ExaggeratedShading, XToonShading

    fwd = inspect.signature(CelShading.forward).parameters
    assert {"light", "arm", "depth"} <= set(fwd)
    for cls in (CelShading, XToonShading, ExaggeratedShading):
        assert not hasattr(cls.__init__, "__wrapped__"), cls  # no decorator rewrites the constructor
        assert "convexity" in inspect.signature(cls.__init__).parameters
    doc = CelShading.__doc__ or ""
    assert "convexity" in doc


def test_one_definition_of_each_check() -> None:
    """One tracing test, one set of eps constants, one unpacking: nowhere else defines them."""
    root = Path(__file__).resolve().parents[1] / "torch_arelief"
    for f in root.rglob("*.py"):
        text = f.read_text()
        if f.name != "checks.py":
            assert "def _tracing(" not in text and "def tracing(" not in text, f
            assert "_MASS_EPS =" not in text and "MASS_EPS =" not in text, f
        if f.name != "gbuffer.py":
            assert "def _unpack(" not in text, f


def test_the_edge_bounds_a_batch_before_any_copy() -> None:
    """Issue 30 (item 8): an expand()-ed (2000, 3, 512, 512) input allocated until a raw RuntimeError."""
    from torch_arelief import CelShading
    from torch_arelief.errors import ShapeError

    n = torch.zeros(1, 3, 512, 512).expand(2000, -1, -1, -1)
    d = torch.zeros(1, 2, 512, 512).expand(2000, -1, -1, -1)
    m = torch.ones(1, 1, 512, 512).expand(2000, -1, -1, -1)
    with pytest.raises(ShapeError, match="split the batch"):
        CelShading()(n, d, m)


def test_presets_on_an_absent_device_are_typed_errors() -> None:
    """Issue 30 (item 10): ARM.preset(device="cuda") and toon_texture(device="cuda") raised AssertionError."""
    from torch_arelief.errors import DeviceError
    from torch_arelief.styles.xtoon import toon_texture

    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present: 'cuda' is a valid device here")
    with pytest.raises(DeviceError, match="cuda"):
        ARM.preset("relief", device="cuda")
    with pytest.raises(DeviceError, match="cuda"):
        toon_texture(device="cuda")
