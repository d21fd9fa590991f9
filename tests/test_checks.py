"""Tests for the validation helpers in torch_arelief.checks and the typed errors."""

from __future__ import annotations

import math
import sys

import pytest
import torch

from torch_arelief import checks
from torch_arelief.checks import (
    check_float,
    check_int,
    check_positive,
    check_range,
    check_same_device,
    check_shape,
    check_tensor,
    require,
)
from torch_arelief.errors import (
    AReliefError,
    DeviceError,
    DTypeError,
    MissingDependencyError,
    ParameterError,
    ShapeError,
)


# ---------------------------------------------------------------- check_shape
def test_check_shape_binds_symbols_to_sizes() -> None:
    binds = check_shape(torch.zeros(2, 3, 5, 7), ["B", "3", "H", "W"], "x")
    assert binds == {"B": 2, "H": 5, "W": 7}


def test_check_shape_same_symbol_must_match() -> None:
    # A square image: both spatial dims are "N".
    assert check_shape(torch.zeros(4, 4), ["N", "N"], "sq") == {"N": 4}
    with pytest.raises(ShapeError) as e:
        check_shape(torch.zeros(4, 5), ["N", "N"], "sq")
    msg = str(e.value)
    assert "sq" in msg and "(N, N)" in msg and "(4, 5)" in msg


def test_check_shape_numeric_dim_mismatch_names_expected_and_got() -> None:
    with pytest.raises(ShapeError) as e:
        check_shape(torch.zeros(1, 4, 8, 8), ["B", "3", "H", "W"], "normal")
    msg = str(e.value)
    assert "normal" in msg
    assert "(B, 3, H, W)" in msg
    assert "(1, 4, 8, 8)" in msg


def test_check_shape_wrong_rank_names_ranks() -> None:
    with pytest.raises(ShapeError) as e:
        check_shape(torch.zeros(3, 8, 8), ["B", "3", "H", "W"], "normal")
    msg = str(e.value)
    assert "4-D" in msg and "3-D" in msg and "(3, 8, 8)" in msg


def test_check_shape_rejects_non_tensor_with_dtype_error() -> None:
    with pytest.raises(DTypeError, match=r"x: expected a torch.Tensor, got list"):
        check_shape([1, 2, 3], ["N"], "x")
    with pytest.raises(DTypeError, match="ndarray"):
        import numpy as np

        check_tensor(np.zeros(3), "x")


def test_shape_error_is_a_value_error_and_an_arelief_error() -> None:
    with pytest.raises(ValueError):
        check_shape(torch.zeros(2), ["3"], "x")
    with pytest.raises(AReliefError):
        check_shape(torch.zeros(2), ["3"], "x")


def test_check_float_and_same_device() -> None:
    check_float(torch.zeros(2, dtype=torch.float64), "x")
    with pytest.raises(DTypeError, match=r"x: expected a floating-point tensor, got dtype torch.int64"):
        check_float(torch.zeros(2, dtype=torch.int64), "x")
    check_same_device(a=torch.zeros(1), b=None, c=torch.zeros(1))
    with pytest.raises(DeviceError) as e:
        check_same_device(a=torch.zeros(1), b=torch.zeros(1, device="meta"))
    assert "b is on meta" in str(e.value) and "a is on cpu" in str(e.value)


# ------------------------------------------------------------ scalar checks
def test_check_positive_accepts_numbers_and_one_element_tensors() -> None:
    assert check_positive(2, "s") == 2.0
    assert check_positive(0.5, "s") == 0.5
    assert check_positive(torch.tensor([3.0]), "s") == 3.0
    assert isinstance(check_positive(2, "s"), float)


@pytest.mark.parametrize("bad", [0, -1.0, -1e-9])
def test_check_positive_rejects_non_positive(bad: float) -> None:
    with pytest.raises(ParameterError) as e:
        check_positive(bad, "sigma")
    assert "sigma" in str(e.value) and "> 0" in str(e.value) and str(float(bad)) in str(e.value)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, torch.tensor(math.nan)])
def test_scalar_checks_reject_nan_and_inf(bad: object) -> None:
    with pytest.raises(ParameterError, match="finite"):
        check_positive(bad, "sigma")
    with pytest.raises(ParameterError, match="finite"):
        check_range(bad, "t", 0.0, 1.0)


@pytest.mark.parametrize("bad", [True, False, "1.0", None, [1.0]])
def test_scalar_checks_reject_non_numbers(bad: object) -> None:
    with pytest.raises(DTypeError) as e:
        check_positive(bad, "sigma")
    assert "sigma" in str(e.value) and type(bad).__name__ in str(e.value)


def test_scalar_checks_reject_tensors_of_more_than_one_element() -> None:
    with pytest.raises(ParameterError) as e:
        check_positive(torch.ones(2), "sigma")
    assert "scalar" in str(e.value) and "(2,)" in str(e.value)
    with pytest.raises(ParameterError, match=r"\(2, 2\)"):
        check_range(torch.ones(2, 2), "t", 0, 1)


def test_check_range_bounds_are_inclusive() -> None:
    assert check_range(0, "t", 0.0, 1.0) == 0.0
    assert check_range(1, "t", 0.0, 1.0) == 1.0
    with pytest.raises(ParameterError) as e:
        check_range(1.5, "t", 0.0, 1.0)
    assert "t" in str(e.value) and "[0.0, 1.0]" in str(e.value) and "1.5" in str(e.value)
    with pytest.raises(ParameterError):
        check_range(-0.01, "t", 0.0, 1.0)


def test_check_int() -> None:
    assert check_int(3, "n") == 3
    assert check_int(3, "n", minimum=3) == 3
    with pytest.raises(ParameterError) as e:
        check_int(2, "n", minimum=3)
    assert ">= 3" in str(e.value) and "2" in str(e.value)
    # bool is an int subclass in Python, but True scales is a bug, not a number.
    with pytest.raises(DTypeError, match=r"n: expected an int, got bool"):
        check_int(True, "n")
    with pytest.raises(DTypeError, match="float"):
        check_int(3.0, "n")
    with pytest.raises(DTypeError, match="str"):
        check_int("3", "n")


# ------------------------------------------------------------------ require
def test_require_returns_the_module() -> None:
    assert require("math", "none", "feature") is math


def test_require_missing_module_names_extra_and_install_command() -> None:
    with pytest.raises(MissingDependencyError) as e:
        require("definitely_not_a_module", "onnx", "feature")
    err = e.value
    assert isinstance(err, ImportError) and isinstance(err, AReliefError)
    assert err.package == "definitely_not_a_module"
    assert err.extra == "onnx"
    msg = str(err)
    assert "feature" in msg and "definitely_not_a_module" in msg
    assert "pip install 'torch_arelief[onnx]'" in msg


def test_require_names_the_top_level_package_of_a_submodule() -> None:
    with pytest.raises(MissingDependencyError) as e:
        require("definitely_not_a_module.sub", "gl", "feature")
    assert e.value.package == "definitely_not_a_module"


def test_onnx_shader_without_onnxruntime(monkeypatch: pytest.MonkeyPatch, tmp_path) -> None:
    from torch_arelief.onnx import OnnxShader

    # A None entry makes `import onnxruntime` raise ImportError, as if it were not installed.
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    with pytest.raises(MissingDependencyError) as e:
        OnnxShader(tmp_path / "model.onnx")
    assert e.value.package == "onnxruntime" and e.value.extra == "onnx"
    assert "pip install 'torch_arelief[onnx]'" in str(e.value)


@pytest.mark.parametrize("package", ["onnx", "onnxscript"])
def test_export_onnx_without_onnx_packages(monkeypatch: pytest.MonkeyPatch, tmp_path, package: str) -> None:
    from torch_arelief.onnx import _export, export_onnx
    from torch_arelief.styles import CelShading

    monkeypatch.setitem(sys.modules, package, None)
    with pytest.raises(MissingDependencyError) as e:
        # onnxscript serves only the traced exporter; onnx every export
        _export(CelShading(), tmp_path / "cel.onnx", graph="traced")
    assert e.value.package == package and e.value.extra == "onnx"
    assert "torch_arelief[onnx]" in str(e.value)
    assert not (tmp_path / "cel.onnx").exists()
    if package == "onnxscript":  # the runtime-shaped graphs are written with onnx alone
        assert export_onnx(CelShading(), tmp_path / "cel.onnx").is_file()


def test_create_context_without_moderngl(monkeypatch: pytest.MonkeyPatch) -> None:
    from torch_arelief.render.context import create_context

    monkeypatch.setitem(sys.modules, "moderngl", None)
    with pytest.raises(MissingDependencyError) as e:
        create_context()
    assert e.value.package == "moderngl" and e.value.extra == "gl"
    assert "pip install 'torch_arelief[gl]'" in str(e.value)


def test_all_is_explicit() -> None:
    for name in checks.__all__:
        assert callable(getattr(checks, name))


# ------------------------------------------------------------------ samples: one meaning
def test_check_samples_one_meaning():
    from torch_arelief.checks import check_samples
    from torch_arelief.errors import DTypeError, ParameterError

    assert [check_samples(n) for n in (1, 4, 9, 64)] == [1, 2, 3, 8]
    with pytest.raises(
        ParameterError, match=r"--samples: expected 1 \(no supersampling\).*got 0 \(0 does not mean off"
    ):
        check_samples(0, "--samples")
    for bad in (-1, 2, 5, 81):
        with pytest.raises(ParameterError, match=f"samples: .*got {bad}"):
            check_samples(bad)
    with pytest.raises(DTypeError, match="samples: expected an int"):
        check_samples(4.0)


def test_samples_default_and_zero_agree_everywhere():
    import inspect

    from torch_arelief import cli, defaults, pipeline
    from torch_arelief.animation.render import Animator
    from torch_arelief.batch.config import BatchConfig
    from torch_arelief.errors import ParameterError
    from torch_arelief.render import rasterizer
    from torch_arelief.train.data import RenderedViews

    p = cli.build_parser()
    for argv in (
        ["render", "-o", "x.png"],
        ["gbuffer", "-o", "x.npz"],
        ["animate", "m.obj", "-o", "x.mp4", "--frames", "2", "--turntable", "90"],
        ["batch", "-o", "out"],
    ):
        assert p.parse_args(argv).samples == defaults.SAMPLES == 4, argv[0]  # 2x2 supersampling
    for fn in (
        rasterizer.GLRasterizer.__init__,
        rasterizer.rasterize,
        pipeline.rasterize,
        Animator.__init__,
        RenderedViews.__init__,
    ):
        assert inspect.signature(fn).parameters["samples"].default == defaults.SAMPLES, fn.__qualname__
    assert BatchConfig().samples == defaults.SAMPLES
    for make in (
        lambda: BatchConfig(samples=0).validate(),
        lambda: Animator(samples=0),
        lambda: RenderedViews([None], samples=0),
        lambda: rasterizer.GLRasterizer(8, samples=0),
    ):
        with pytest.raises(ParameterError, match="samples.*got 0"):
            make()
