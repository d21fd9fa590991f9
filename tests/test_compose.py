"""Tests for composite(): foreground over a background with the coverage mask."""

from __future__ import annotations

import math

import pytest
import torch

from torch_arelief import composite
from torch_arelief.errors import DTypeError, ParameterError, ShapeError

H, W = 4, 6


def half_mask(b: int = 1) -> torch.Tensor:
    """Left half foreground (1), right half background (0)."""
    m = torch.zeros(b, 1, H, W)
    m[..., : W // 2] = 1.0
    return m


def test_grey_over_grey_background() -> None:
    img = torch.full((2, 1, H, W), 0.25)
    m = half_mask(2)
    out = composite(img, m, 0.75)
    assert out.shape == (2, 1, H, W)
    assert torch.all(out[..., : W // 2] == 0.25)
    assert torch.all(out[..., W // 2 :] == 0.75)


def test_default_background_is_white() -> None:
    out = composite(torch.zeros(1, 1, H, W), half_mask())
    assert torch.all(out[..., W // 2 :] == 1.0) and torch.all(out[..., : W // 2] == 0.0)


def test_rgb_over_rgb_background() -> None:
    img = torch.tensor([0.1, 0.2, 0.3]).view(1, 3, 1, 1).expand(1, 3, H, W)
    bg = (0.9, 0.5, 0.0)
    out = composite(img, half_mask(), bg)
    assert out.shape == (1, 3, H, W)
    torch.testing.assert_close(out[0, :, 0, 0], torch.tensor([0.1, 0.2, 0.3]))
    torch.testing.assert_close(out[0, :, 0, -1], torch.tensor(bg))


def test_rgb_image_grey_background_and_tensor_background() -> None:
    img = torch.rand(1, 3, H, W)
    m = half_mask()
    a = composite(img, m, 0.5)
    b = composite(img, m, torch.tensor([0.5, 0.5, 0.5]))
    torch.testing.assert_close(a, b)
    assert torch.all(a[..., W // 2 :] == 0.5)


def test_grey_image_expanded_for_rgb_background() -> None:
    img = torch.full((1, 1, H, W), 0.2)
    out = composite(img, half_mask(), [1.0, 0.0, 0.5])
    assert out.shape == (1, 3, H, W)
    # Foreground: the grey value in every channel; background: the colour.
    assert torch.all(out[:, :, :, : W // 2] == 0.2)
    torch.testing.assert_close(out[0, :, 0, -1], torch.tensor([1.0, 0.0, 0.5]))


def test_rgba_output_when_background_is_none() -> None:
    img = torch.full((1, 3, H, W), 0.6)
    m = half_mask()
    out = composite(img, m, None)
    assert out.shape == (1, 4, H, W)
    torch.testing.assert_close(out[:, 3:], m)
    assert torch.all(out[:, :3, :, : W // 2] == 0.6)
    assert torch.all(out[:, :3, :, W // 2 :] == 0.0)  # colour is 0 where nothing covers
    grey = composite(img[:, :1], m, None)
    assert grey.shape == (1, 2, H, W)


def test_fractional_mask_blends_linearly() -> None:
    alpha = torch.linspace(0, 1, W).view(1, 1, 1, W).expand(1, 1, H, W)
    fg, bg = 0.2, 0.8
    out = composite(torch.full((1, 1, H, W), fg), alpha, bg)
    torch.testing.assert_close(out, fg * alpha + bg * (1 - alpha))
    # Fractional coverage stays in the alpha channel of RGBA output, colour untouched.
    rgba = composite(torch.full((1, 1, H, W), fg), alpha, None)
    torch.testing.assert_close(rgba[:, 1:], alpha)
    assert torch.all(rgba[:, 0, :, 1:] == fg)


def test_dtype_and_device_follow_the_image(device: torch.device) -> None:
    img = torch.rand(1, 3, H, W, dtype=torch.float64, device=device)
    out = composite(img, half_mask().to(device), (0.0, 0.0, 1.0))
    assert out.dtype == torch.float64 and out.device.type == device.type


def test_gradients_reach_image_and_mask() -> None:
    img = torch.rand(1, 3, H, W, dtype=torch.float64, requires_grad=True)
    m = torch.rand(1, 1, H, W, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda i, k: composite(i, k, (0.2, 0.4, 0.6)), (img, m))


@pytest.mark.parametrize("bg", [(0.0, 1.0), (0.0, 0.0, 0.0, 0.0, 0.0)])
def test_wrong_background_length(bg: tuple[float, ...]) -> None:
    with pytest.raises(ShapeError) as e:
        composite(torch.zeros(1, 3, H, W), half_mask(), bg)
    msg = str(e.value)
    assert "background" in msg and "1 or 3" in msg and f"got {len(bg)}" in msg


@pytest.mark.parametrize("bg", [math.nan, (0.0, math.nan, 0.0), math.inf])
def test_non_finite_background(bg: object) -> None:
    with pytest.raises(ParameterError, match="background: expected finite values"):
        composite(torch.zeros(1, 3, H, W), half_mask(), bg)  # type: ignore[arg-type]


def test_bad_image_and_mask() -> None:
    with pytest.raises(ShapeError, match="image"):
        composite(torch.zeros(3, H, W), half_mask())
    with pytest.raises(ShapeError) as e:
        composite(torch.zeros(1, 3, H, W), torch.zeros(1, 1, H, W + 1))
    assert "mask" in str(e.value) and f"(1, 1, {H}, {W + 1})" in str(e.value)
    with pytest.raises(ShapeError, match="mask"):
        composite(torch.zeros(2, 3, H, W), half_mask(1))
    with pytest.raises(DTypeError, match="image"):
        composite([[0.0]], half_mask())  # type: ignore[arg-type]


@pytest.mark.parametrize("bg", ["red", [[0.1, 0.2], [0.3]], object()])
def test_background_of_wrong_type(bg: object) -> None:
    with pytest.raises(DTypeError, match="background: expected a number, a sequence of numbers or None"):
        composite(torch.zeros(1, 3, H, W), half_mask(), bg)  # type: ignore[arg-type]
