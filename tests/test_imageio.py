"""Tests for PNG in and out (torch_arelief.imageio)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from torch_arelief.errors import ARMError, DTypeError, ShapeError
from torch_arelief.imageio import load_image, save_image, to_uint8

H, W = 5, 7


def levels(c: int, seed: int = 0) -> torch.Tensor:
    """Random 8-bit levels as floats, so a PNG round trip is exact."""
    g = torch.Generator().manual_seed(seed)
    return torch.randint(0, 256, (c, H, W), generator=g).float() / 255.0


@pytest.mark.parametrize("c, mode", [(1, "L"), (3, "RGB"), (4, "RGBA")])
def test_round_trip(tmp_path: Path, c: int, mode: str) -> None:
    img = levels(c)
    path = save_image(img, tmp_path / f"x{c}.png")
    assert path == tmp_path / f"x{c}.png" and path.is_file()
    with Image.open(path) as im:
        assert im.mode == mode and im.size == (W, H)
    back = load_image(path)
    assert back.dtype == torch.float32 and back.shape == (c, H, W)
    torch.testing.assert_close(back, img, atol=1e-6, rtol=0)


def test_round_trip_grey_alpha(tmp_path: Path) -> None:
    img = levels(2)
    back = load_image(save_image(img, tmp_path / "la.png"))
    # Grey + alpha is stored as RGBA (the grey in every colour channel).
    assert back.shape == (4, H, W)
    for ch in range(3):
        torch.testing.assert_close(back[ch], img[0], atol=1e-6, rtol=0)
    torch.testing.assert_close(back[3], img[1], atol=1e-6, rtol=0)


def test_load_la_png(tmp_path: Path) -> None:
    arr = np.stack([np.full((H, W), 51, np.uint8), np.full((H, W), 204, np.uint8)], axis=-1)
    Image.fromarray(arr, mode="LA").save(tmp_path / "la.png")
    back = load_image(tmp_path / "la.png")
    assert back.shape == (4, H, W)
    torch.testing.assert_close(back[:3], torch.full((3, H, W), 0.2))
    torch.testing.assert_close(back[3], torch.full((H, W), 0.8))


def test_row_zero_is_the_top(tmp_path: Path) -> None:
    img = torch.zeros(1, H, W)
    img[0, 0] = 1.0  # top row white
    img[0, :, 0] = 0.5  # left column grey (below the top)
    path = save_image(img, tmp_path / "top.png")
    with Image.open(path) as im:
        assert im.getpixel((3, 0)) == 255  # (x, y): PIL's y = 0 is the top of the file
        assert im.getpixel((3, H - 1)) == 0
        assert im.getpixel((0, H - 1)) == 128
        assert im.getpixel((W - 1, 2)) == 0
    back = load_image(path)
    assert torch.all(back[0, 0, 1:] == 1.0) and torch.all(back[0, 1:, 1:] == 0.0)


def test_batched_single_image_accepted_and_batch_rejected(tmp_path: Path) -> None:
    img = levels(3)
    path = save_image(img[None], tmp_path / "b1.png")
    torch.testing.assert_close(load_image(path), img, atol=1e-6, rtol=0)
    with pytest.raises(ShapeError) as e:
        save_image(torch.zeros(2, 3, H, W), tmp_path / "b2.png")
    assert "(1, C, H, W)" in str(e.value) and "2" in str(e.value)
    assert not (tmp_path / "b2.png").exists()


@pytest.mark.parametrize("shape", [(5, H, W), (H, W), (1, 1, 1, H, W), (0, H, W)])
def test_bad_channel_count_or_rank(tmp_path: Path, shape: tuple[int, ...]) -> None:
    with pytest.raises(ShapeError) as e:
        save_image(torch.zeros(shape), tmp_path / "bad.png")
    assert str(shape) in str(e.value)


def test_non_tensor_rejected(tmp_path: Path) -> None:
    with pytest.raises(DTypeError, match="ndarray"):
        save_image(np.zeros((1, H, W)), tmp_path / "np.png")  # type: ignore[arg-type]


def test_to_uint8_clamps_rounds_and_zeroes_nan() -> None:
    img = torch.tensor([[[-1.0, 0.0, 0.5, 1.0, 2.0, float("nan"), 1.0 / 255.0 * 0.49]]])
    out = to_uint8(img)
    assert out.dtype == np.uint8 and out.shape == (1, 7)
    assert out.tolist() == [[0, 0, 128, 255, 255, 0, 0]]
    assert to_uint8(torch.zeros(3, H, W)).shape == (H, W, 3)


def test_save_creates_parent_folders(tmp_path: Path) -> None:
    path = save_image(levels(1), tmp_path / "a" / "b" / "x.png")
    assert path.is_file()


def test_save_accepts_gradients_and_double(tmp_path: Path) -> None:
    img = levels(3).double().requires_grad_(True)
    back = load_image(save_image(img, tmp_path / "g.png"))
    torch.testing.assert_close(back, img.detach().float(), atol=1e-6, rtol=0)


def test_sixteen_bit_grey_uses_the_full_range(tmp_path: Path) -> None:
    # A dark 16-bit image must read as dark, not as if it were 8-bit.
    arr = np.array([[0, 200, 65535, 32768]], dtype=np.uint16)
    Image.fromarray(arr).save(tmp_path / "g16.png")
    back = load_image(tmp_path / "g16.png")
    assert back.shape == (1, 1, 4)
    torch.testing.assert_close(back[0, 0], torch.from_numpy(arr[0].astype(np.float32) / 65535.0))


def test_palette_image_loads_as_rgb(tmp_path: Path) -> None:
    Image.new("P", (W, H), 0).save(tmp_path / "p.png")
    assert load_image(tmp_path / "p.png").shape == (3, H, W)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ARMError) as e:
        load_image(tmp_path / "nope.png")
    assert "nope.png" in str(e.value) and "no such" in str(e.value)
    with pytest.raises(ARMError, match="no such"):
        load_image(tmp_path)  # a folder is not an image file


@pytest.mark.parametrize("content", [b"not a png at all", b"\x89PNG\r\n\x1a\n" + b"\x00" * 20, b""])
def test_bad_file_names_the_file(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "broken.png"
    path.write_bytes(content)
    with pytest.raises(ARMError) as e:
        load_image(path)
    assert str(path) in str(e.value) and "not a readable image" in str(e.value)
