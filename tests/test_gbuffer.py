"""Tests for GBuffer: validation, from_tensors defaults, transforms, indexing, cat, frozenness."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from torch_arelief import GBuffer
from torch_arelief.errors import DeviceError, DTypeError, ShapeError

B, H, W = 2, 6, 5


def sphere_normals(b: int = B, h: int = H, w: int = W) -> torch.Tensor:
    """Orthographic unit-sphere normals ``(x, y, sqrt(1 - r^2))`` inside the disk, 0 outside."""
    y, x = torch.meshgrid(torch.linspace(1, -1, h), torch.linspace(-1, 1, w), indexing="ij")
    r2 = x**2 + y**2
    inside = r2 < 0.9
    n = torch.stack([x, y, torch.sqrt((1 - r2).clamp_min(0))]) * inside
    return n.unsqueeze(0).repeat(b, 1, 1, 1)


def fields(b: int = B, h: int = H, w: int = W, dtype: torch.dtype = torch.float32) -> dict[str, torch.Tensor]:
    n = sphere_normals(b, h, w).to(dtype)
    m = (n.abs().sum(1, keepdim=True) > 0).to(dtype)
    return {
        "normal": n,
        "convexity": torch.full((b, 2, h, w), 2**-0.5, dtype=dtype) * m,
        "depth": torch.rand(b, 1, h, w, dtype=dtype) * m,
        "position": torch.randn(b, 3, h, w, dtype=dtype) * m,
        "mask": m,
    }


def make(**overrides: object) -> GBuffer:
    kw: dict[str, object] = fields()
    kw.update(overrides)
    return GBuffer(**kw)  # type: ignore[arg-type]


# --------------------------------------------------------------- validation
def test_valid_gbuffer_properties() -> None:
    gb = make(extras={"curvature": torch.zeros(B, 2, H, W)})
    assert gb.batch_size == B
    assert gb.size == (H, W)
    assert gb.device == torch.device("cpu")
    assert gb.dtype == torch.float32
    assert set(gb.extras) == {"curvature"}


def test_normal_wrong_rank() -> None:
    with pytest.raises(ShapeError) as e:
        make(normal=torch.zeros(3, H, W))
    msg = str(e.value)
    assert "GBuffer.normal" in msg and "(B, 3, H, W)" in msg and f"(3, {H}, {W})" in msg


@pytest.mark.parametrize(
    "name, shape",
    [
        ("normal", (B, 4, H, W)),
        ("convexity", (B, 3, H, W)),
        ("depth", (B, 3, H, W)),
        ("position", (B, 2, H, W)),
        ("mask", (B, 3, H, W)),
    ],
)
def test_wrong_channel_count_names_field(name: str, shape: tuple[int, ...]) -> None:
    with pytest.raises(ShapeError) as e:
        make(**{name: torch.zeros(shape)})
    msg = str(e.value)
    assert f"GBuffer.{name}" in msg
    assert str(shape) in msg


@pytest.mark.parametrize("name", ["convexity", "depth", "position", "mask"])
def test_batch_mismatch_names_field_expected_and_got(name: str) -> None:
    ch = {"convexity": 2, "depth": 1, "position": 3, "mask": 1}[name]
    with pytest.raises(ShapeError) as e:
        make(**{name: torch.zeros(B + 1, ch, H, W)})
    msg = str(e.value)
    assert f"GBuffer.{name}" in msg
    assert f"({B}, {ch}, {H}, {W})" in msg  # expected, with the bound sizes
    assert f"({B + 1}, {ch}, {H}, {W})" in msg  # got


@pytest.mark.parametrize("shape", [(B, 1, H + 1, W), (B, 1, H, W - 1), (B, 1, W, H)])
def test_size_mismatch(shape: tuple[int, ...]) -> None:
    with pytest.raises(ShapeError) as e:
        make(mask=torch.zeros(shape))
    assert "GBuffer.mask" in str(e.value) and str(shape) in str(e.value)


@pytest.mark.parametrize("name", ["normal", "convexity", "depth", "position", "mask"])
def test_non_float_field_raises_dtype_error(name: str) -> None:
    t = fields()[name].to(torch.int32)
    with pytest.raises(DTypeError) as e:
        make(**{name: t})
    assert f"GBuffer.{name}" in str(e.value) and "torch.int32" in str(e.value)


def test_mixed_float_dtypes_raise_dtype_error() -> None:
    # The docstring promises one floating dtype; a float64 depth with float32 normals is a bug upstream.
    with pytest.raises(DTypeError) as e:
        make(depth=fields()["depth"].double())
    assert "depth" in str(e.value) and "float64" in str(e.value) and "float32" in str(e.value)


def test_non_tensor_field() -> None:
    with pytest.raises(DTypeError, match=r"GBuffer.mask: expected a torch.Tensor, got list"):
        make(mask=[[0.0]])


@pytest.mark.parametrize("name", ["convexity", "mask"])
def test_device_mismatch(name: str) -> None:
    t = fields()[name].to("meta")
    with pytest.raises(DeviceError) as e:
        make(**{name: t})
    msg = str(e.value)
    assert name in msg and "meta" in msg and "cpu" in msg


def test_extras_device_mismatch() -> None:
    with pytest.raises(DeviceError, match="smoothed_normals"):
        make(extras={"smoothed_normals": torch.zeros(B, 9, H, W, device="meta")})


@pytest.mark.parametrize(
    "shape",
    [(9, H, W), (B + 1, 9, H, W), (B, 9, H + 1, W), (B, 9, H, W + 2), (B, 9, H, W, 1)],
)
def test_extras_shape_checks(shape: tuple[int, ...]) -> None:
    with pytest.raises(ShapeError) as e:
        make(extras={"smoothed_normals": torch.zeros(shape)})
    msg = str(e.value)
    assert "extras['smoothed_normals']" in msg
    assert f"({B}, C, {H}, {W})" in msg and str(shape) in msg


def test_extras_any_channel_count() -> None:
    gb = make(extras={"one": torch.zeros(B, 1, H, W), "many": torch.zeros(B, 12, H, W)})
    assert gb.extras["many"].shape == (B, 12, H, W)


def test_extras_non_tensor() -> None:
    with pytest.raises(DTypeError, match=r"extras\['k'\]: expected a torch.Tensor, got float"):
        make(extras={"k": 1.0})


def test_extras_are_copied() -> None:
    ex = {"k": torch.zeros(B, 1, H, W)}
    gb = make(extras=ex)
    ex["other"] = torch.zeros(B, 1, H, W)
    assert set(gb.extras) == {"k"}


# ----------------------------------------------------------- from_tensors
def test_from_tensors_defaults() -> None:
    n = sphere_normals()
    gb = GBuffer.from_tensors(n)
    expected_mask = (n.norm(dim=1, keepdim=True) > 0).float()
    assert 0 < expected_mask.sum() < expected_mask.numel()  # the fixture has both
    torch.testing.assert_close(gb.mask, expected_mask)
    assert torch.equal(gb.convexity, torch.zeros(B, 2, H, W))
    assert torch.equal(gb.depth, torch.zeros(B, 1, H, W))
    assert torch.equal(gb.position, torch.zeros(B, 3, H, W))
    assert gb.normal is n
    assert gb.extras == {}


def test_from_tensors_mask_follows_dtype_and_keeps_given_fields() -> None:
    f = fields(dtype=torch.float64)
    gb = GBuffer.from_tensors(f["normal"], convexity=f["convexity"], depth=f["depth"])
    assert gb.mask.dtype == torch.float64 and gb.depth.dtype == torch.float64
    assert gb.convexity is f["convexity"] and gb.depth is f["depth"]
    # An explicit mask wins over the derived one (e.g. fractional coverage).
    soft = f["mask"] * 0.5
    assert GBuffer.from_tensors(f["normal"], mask=soft).mask is soft


def test_from_tensors_adds_batch_dim_to_3d_inputs() -> None:
    n = sphere_normals(1)[0]
    gb = GBuffer.from_tensors(
        n,
        convexity=torch.zeros(2, H, W),
        mask=torch.ones(1, H, W),
        depth=torch.ones(1, H, W),
        position=torch.zeros(3, H, W),
        curvature=torch.zeros(2, H, W),
    )
    assert gb.batch_size == 1 and gb.size == (H, W)
    for t in (gb.normal, gb.convexity, gb.mask, gb.depth, gb.position, gb.extras["curvature"]):
        assert t.dim() == 4 and t.shape[0] == 1
    torch.testing.assert_close(gb.normal[0], n)


def test_from_tensors_errors() -> None:
    with pytest.raises(ShapeError, match=r"normal: expected a 4-D tensor"):
        GBuffer.from_tensors(torch.zeros(H, W))
    with pytest.raises(ShapeError, match="normal"):
        GBuffer.from_tensors(torch.zeros(B, 2, H, W))
    with pytest.raises(DTypeError, match="normal"):
        GBuffer.from_tensors("not a tensor")  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="GBuffer.mask"):
        GBuffer.from_tensors(sphere_normals(), mask=torch.ones(1, H + 1, W))


# ------------------------------------------------------------- transforms
def test_to_casts_every_field_and_extras() -> None:
    gb = make(extras={"curvature": torch.zeros(B, 2, H, W)})
    g64 = gb.to(torch.float64)
    assert isinstance(g64, GBuffer)
    for f in ("normal", "convexity", "depth", "position", "mask"):
        assert getattr(g64, f).dtype == torch.float64
        torch.testing.assert_close(getattr(g64, f), getattr(gb, f).double())
    assert g64.extras["curvature"].dtype == torch.float64
    assert gb.dtype == torch.float32  # the original is untouched
    meta = gb.to("meta")
    assert meta.device.type == "meta" and meta.extras["curvature"].device.type == "meta"


def test_to_device_dtype_kwargs(device: torch.device) -> None:
    gb = make().to(device=device, dtype=torch.float64)
    assert gb.device.type == device.type and gb.dtype == torch.float64


def test_detach() -> None:
    f = fields()
    n = f["normal"].clone().requires_grad_(True)
    extra = torch.zeros(B, 3, H, W, requires_grad=True)
    f["normal"] = n
    gb = GBuffer(**f, extras={"e": extra})
    d = gb.detach()
    assert not d.normal.requires_grad and not d.extras["e"].requires_grad
    assert d.normal.data_ptr() == n.data_ptr()  # a view, not a copy
    assert gb.normal.requires_grad


def test_indexing_keeps_batch_dim() -> None:
    f = fields(b=3)
    f["depth"] = torch.arange(3.0).view(3, 1, 1, 1).expand(3, 1, H, W).clone()
    gb = GBuffer(**f, extras={"e": f["depth"].clone()})
    for i in range(3):
        g = gb[i]
        assert g.batch_size == 1 and g.normal.shape == (1, 3, H, W)
        assert torch.all(g.depth == i) and torch.all(g.extras["e"] == i)
    assert torch.all(gb[-1].depth == 2) and gb[-1].batch_size == 1
    assert torch.all(gb[-2].depth == 1) and gb[-2].batch_size == 1
    sl = gb[1:3]
    assert sl.batch_size == 2 and torch.equal(sl.depth[:, 0, 0, 0], torch.tensor([1.0, 2.0]))


def test_cat() -> None:
    a = make(extras={"e": torch.zeros(B, 2, H, W)})
    b = GBuffer(**fields(b=1), extras={"e": torch.ones(1, 2, H, W)})
    c = GBuffer.cat([a, b])
    assert c.batch_size == B + 1
    torch.testing.assert_close(c.normal, torch.cat([a.normal, b.normal]))
    torch.testing.assert_close(c.mask, torch.cat([a.mask, b.mask]))
    assert torch.equal(c.extras["e"][:B], torch.zeros(B, 2, H, W))
    assert torch.equal(c.extras["e"][B:], torch.ones(1, 2, H, W))
    # cat then index round-trips
    torch.testing.assert_close(c[B].position, b.position)
    assert GBuffer.cat([a]).batch_size == B


def test_cat_errors() -> None:
    a = make(extras={"e": torch.zeros(B, 2, H, W)})
    b = make()
    with pytest.raises(ShapeError) as e:
        GBuffer.cat([a, b])
    assert "extras differ" in str(e.value) and "['e']" in str(e.value) and "[]" in str(e.value)
    with pytest.raises(ShapeError, match="at least one"):
        GBuffer.cat([])
    with pytest.raises(ShapeError) as e:
        GBuffer.cat([make(), GBuffer(**fields(h=H + 1))])
    assert f"({H}, {W})" in str(e.value) and f"({H + 1}, {W})" in str(e.value)
    with pytest.raises(ShapeError, match=r"extras\['e'\]: expected 2 channels.*got 9"):
        GBuffer.cat([a, make(extras={"e": torch.zeros(B, 9, H, W)})])
    with pytest.raises(DTypeError, match="float64"):
        GBuffer.cat([b, b.to(torch.float64)])
    with pytest.raises(DeviceError, match="meta"):
        GBuffer.cat([b, b.to("meta")])
    with pytest.raises(DTypeError, match=r"buffers\[1\]: expected a GBuffer, got Tensor"):
        GBuffer.cat([b, b.normal])  # type: ignore[list-item]


def test_frozen() -> None:
    gb = make()
    with pytest.raises(dataclasses.FrozenInstanceError):
        gb.normal = torch.zeros(B, 3, H, W)  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        gb.extras = {}  # type: ignore[misc]


# ------------------------------------------------------------------ save / load
def _full_gbuffer() -> GBuffer:
    g = torch.Generator().manual_seed(3)
    n = torch.nn.functional.normalize(torch.randn(2, 3, 5, 7, generator=g), dim=1)
    n[..., 2] = n[..., 2].abs()
    mask = (torch.rand(2, 1, 5, 7, generator=g) > 0.3).float()
    return GBuffer(
        normal=n * mask,
        convexity=torch.rand(2, 2, 5, 7, generator=g) * mask,
        depth=torch.rand(2, 1, 5, 7, generator=g) * mask,
        position=torch.randn(2, 3, 5, 7, generator=g) * mask,
        mask=mask,
        extras={
            "curvature": torch.randn(2, 2, 5, 7, generator=g),
            "smoothed_normals": torch.randn(2, 6, 5, 7, generator=g),
        },
    )


def test_save_load_round_trips_every_field_and_extra(tmp_path):
    gb = _full_gbuffer()
    path = gb.save(tmp_path / "sub" / "g.npz")
    assert path == tmp_path / "sub" / "g.npz"
    back = GBuffer.load(path)
    for f in ("normal", "convexity", "depth", "position", "mask"):
        assert torch.equal(getattr(back, f), getattr(gb, f)), f
    assert set(back.extras) == set(gb.extras)
    for k, v in gb.extras.items():
        assert torch.equal(back.extras[k], v), k
    assert sorted(p.name for p in path.parent.iterdir()) == ["g.npz"]  # no temporary left


def test_save_to_a_file_object_and_load_bytes():
    import io

    gb = _full_gbuffer()
    buf = io.BytesIO()
    assert gb.save(buf) is buf
    assert torch.equal(GBuffer.load(buf.getvalue()).extras["smoothed_normals"], gb.extras["smoothed_normals"])


def test_save_is_atomic(tmp_path, monkeypatch):
    import numpy as np

    path = _full_gbuffer().save(tmp_path / "g.npz")
    before = path.read_bytes()

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(OSError, match="disk full"):
        _full_gbuffer()[0].save(path)
    assert path.read_bytes() == before  # the old file, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.npz"]


def test_save_checks_the_name(tmp_path):
    from torch_arelief.errors import GBufferFileError

    with pytest.raises(GBufferFileError, match=r"\.npz"):
        _full_gbuffer().save(tmp_path / "g.png")
    with pytest.raises(GBufferFileError, match="folder"):
        _full_gbuffer().save(tmp_path)


def test_load_refuses_hostile_and_broken_files(tmp_path, monkeypatch):
    import numpy as np

    from torch_arelief import gbuffer as gbmod
    from torch_arelief.errors import GBufferFileError, ParameterError

    assert issubclass(GBufferFileError, ParameterError)
    n = np.zeros((1, 3, 4, 4), np.float32)
    n[:, 2] = 1
    m = np.ones((1, 1, 4, 4), np.float32)
    cases = {}
    np.save(tmp_path / "bare.npy", n)
    (tmp_path / "bare.npz").write_bytes((tmp_path / "bare.npy").read_bytes())
    cases["bare.npz"] = "one array"
    (tmp_path / "junk.npz").write_bytes(b"PK\x03\x04 not a zip")
    cases["junk.npz"] = "not a readable"
    np.savez(tmp_path / "nomask.npz", normal=n)
    cases["nomask.npz"] = "missing arrays"
    np.savez(tmp_path / "obj.npz", normal=n, mask=m, extra_x=np.array([{"a": 1}], dtype=object))
    cases["obj.npz"] = "not a readable"
    np.savez(tmp_path / "int.npz", normal=n, mask=m.astype(np.int32))
    cases["int.npz"] = "floating-point"
    np.savez(tmp_path / "many.npz", normal=n, mask=m, **{f"extra_{i}": m for i in range(gbmod.MAX_GBUFFER_ARRAYS)})
    cases["many.npz"] = "at most"
    np.savez(tmp_path / "empty.npz", normal=n, mask=np.zeros_like(m))
    cases["empty.npz"] = "no foreground"
    cases["missing.npz"] = "file not found"
    for name, words in cases.items():
        with pytest.raises(GBufferFileError, match=words):
            GBuffer.load(tmp_path / name)
    np.savez(tmp_path / "shape.npz", normal=n, mask=m[:, :, :2])
    with pytest.raises(ShapeError, match="shape.npz"):
        GBuffer.load(tmp_path / "shape.npz")
    np.savez(tmp_path / "ok.npz", normal=n, mask=m)
    monkeypatch.setattr(gbmod, "MAX_GBUFFER_BYTES", 100)
    with pytest.raises(GBufferFileError, match="unpacks to"):
        GBuffer.load(tmp_path / "ok.npz")


def test_the_cli_helpers_are_gone():
    from torch_arelief import _cli_commands

    for name in ("save_gbuffer", "load_gbuffer", "MAX_GBUFFER_BYTES", "_GB_FIELDS"):
        assert not hasattr(_cli_commands, name), name
