"""GBuffer.from_images, the image readers, `arelief render --normal-map`, the image-convexity ONNX
models and the real-mesh agreement of the image D (issue 11)."""

from __future__ import annotations

import struct
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _analytic_surfaces import raycast  # noqa: E402

from torch_arelief import Camera, CelShading, GBuffer  # noqa: E402
from torch_arelief.cli import main  # noqa: E402
from torch_arelief.errors import DTypeError, ParameterError, ShapeError  # noqa: E402
from torch_arelief.image import Intrinsics, image_convexity, image_curvatures  # noqa: E402
from torch_arelief.image.io import read_image_array, write_png16  # noqa: E402

FOV = 40.0
SIZE = 64


@pytest.fixture(scope="module")
def egg():
    n, d, m, k = raycast("eggcrate", SIZE, FOV)
    return n.astype(np.float32), d.astype(np.float32), m.astype(np.float32), k


def _encode(n: np.ndarray, m: np.ndarray, bits: int) -> np.ndarray:
    top = 255 if bits == 8 else 65535
    enc = np.where(m[0][..., None] > 0, (n.transpose(1, 2, 0) + 1) / 2, 0)
    return np.round(enc * top).astype(np.uint8 if bits == 8 else np.uint16)


def _png16_paeth(path: Path, a: np.ndarray) -> None:
    """A 16-bit RGB PNG whose scanlines use the Sub, Up, Average and Paeth filters in turn."""
    h, w, c = a.shape
    raw = a.astype(">u2").reshape(h, -1).view(np.uint8).astype(np.int32)
    bpp = c * 2
    out = []
    for y in range(h):
        line, prior = raw[y], raw[y - 1] if y else np.zeros_like(raw[0])
        left = np.concatenate([np.zeros(bpp, np.int32), line[:-bpp]])
        ul = np.concatenate([np.zeros(bpp, np.int32), prior[:-bpp]])
        f = y % 5
        if f == 0:
            pred = np.zeros_like(line)
        elif f == 1:
            pred = left
        elif f == 2:
            pred = prior
        elif f == 3:
            pred = (left + prior) // 2
        else:
            p = left + prior - ul
            pa, pb, pc = abs(p - left), abs(p - prior), abs(p - ul)
            pred = np.where((pa <= pb) & (pa <= pc), left, np.where(pb <= pc, prior, ul))
        out.append(bytes([f]) + ((line - pred) % 256).astype(np.uint8).tobytes())

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, 2, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(b"".join(out)))
        + chunk(b"IEND", b"")
    )


# ------------------------------------------------------------------ readers
def test_png16_reader_all_filters(tmp_path: Path) -> None:
    a = (np.random.default_rng(0).random((9, 7, 3)) * 65535).astype(np.uint16)
    _png16_paeth(tmp_path / "f.png", a)
    b, stored = read_image_array(tmp_path / "f.png")
    assert stored == "uint16"
    assert np.array_equal(np.round(b * 65535).astype(np.uint16), a)
    write_png16(tmp_path / "g.png", a)
    assert np.array_equal(np.round(read_image_array(tmp_path / "g.png")[0] * 65535).astype(np.uint16), a)


def test_readers_reject_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="no such file"):
        read_image_array(tmp_path / "nope.png")
    (tmp_path / "x.txt").write_text("hi")
    with pytest.raises(ParameterError, match="expected a .png"):
        read_image_array(tmp_path / "x.txt")
    (tmp_path / "bad.png").write_bytes(b"not a png")
    with pytest.raises(ParameterError):
        read_image_array(tmp_path / "bad.png")
    np.savez(tmp_path / "two.npz", a=np.zeros((4, 4)), b=np.zeros((4, 4)))
    with pytest.raises(ParameterError, match="one array or a key"):
        read_image_array(tmp_path / "two.npz")


# ------------------------------------------------------------------ from_images
def _reference(egg, sigma=None):
    n, d, m, _ = egg
    N, M, D = torch.from_numpy(n)[None], torch.from_numpy(m)[None], torch.from_numpy(d)[None]
    return N, M, D, image_convexity(N, M, depth=D, camera=Intrinsics.perspective(FOV), sigma=sigma, normalize=True)


@pytest.mark.parametrize("kind", ["tensor", "npy", "npz", "exr", "png16", "png8"])
def test_from_images_sources_agree(kind: str, egg, tmp_path: Path) -> None:
    n, d, m, _ = egg
    N, M, D, ref = _reference(egg, 1.0 if kind == "png8" else None)
    cam = Intrinsics.perspective(FOV)
    if kind == "tensor":
        src, dsrc = N[0], D[0]
    elif kind == "npy":
        np.save(tmp_path / "n.npy", n.transpose(1, 2, 0))
        np.save(tmp_path / "d.npy", d[0])
        src, dsrc = tmp_path / "n.npy", tmp_path / "d.npy"
    elif kind == "npz":
        np.savez(tmp_path / "n.npz", normal=n)
        np.savez(tmp_path / "d.npz", depth=d)
        src, dsrc = tmp_path / "n.npz", tmp_path / "d.npz"
    elif kind == "exr":
        OpenEXR = pytest.importorskip("OpenEXR")
        OpenEXR.File({"type": OpenEXR.scanlineimage}, {"RGB": np.ascontiguousarray(n.transpose(1, 2, 0))}).write(
            str(tmp_path / "n.exr")
        )
        OpenEXR.File({"type": OpenEXR.scanlineimage}, {"Z": np.ascontiguousarray(d[0])}).write(str(tmp_path / "d.exr"))
        src, dsrc = tmp_path / "n.exr", tmp_path / "d.exr"
    elif kind == "png16":
        write_png16(tmp_path / "n.png", _encode(n, m, 16))
        src, dsrc = tmp_path / "n.png", D[0]
    else:
        from PIL import Image

        Image.fromarray(_encode(n, m, 8)).save(tmp_path / "n.png")
        src, dsrc = tmp_path / "n.png", D[0]
    gb = GBuffer.from_images(
        src, dsrc, camera=cam, normalize=kind.startswith("png"), sigma=1.0 if kind == "png8" else None
    )
    assert gb.normal.shape == (1, 3, SIZE, SIZE) and gb.dtype == torch.float32
    assert torch.equal(gb.mask, M)
    fg = (M > 0.5).expand_as(ref)
    tol = {"png8": 0.15, "png16": 1e-3}.get(kind, 1e-5)
    err = (gb.convexity - ref).abs()[fg]
    assert err.median() <= tol
    assert gb.extras["curvature"].shape == (1, 2, SIZE, SIZE)
    # position back-projects the depth along the rays
    assert torch.allclose(-gb.position[:, 2:3], D, atol=1e-5)


def test_from_images_conventions_and_world_space(egg) -> None:
    n, d, m, _ = egg
    N, M, D, ref = _reference(egg)
    cam = Intrinsics.perspective(FOV)
    dx = N.clone()
    dx[:, 1] = -dx[:, 1]
    assert torch.allclose(GBuffer.from_images(dx, D, camera=cam, convention="dx").normal, N)
    camera = Camera.look_at((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), fov_y=FOV)
    r = torch.from_numpy(camera.view_matrix()[:3, :3]).float()
    world = torch.einsum("ji,bjhw->bihw", r, N)  # camera -> world is R^T
    for kw in ({"view_matrix": camera.view_matrix()}, {"camera": camera}):
        gb = GBuffer.from_images(world, D, **({"camera": cam} | kw), normal_space="world")
        assert torch.allclose(gb.normal, N, atol=1e-5)
    with pytest.raises(ParameterError, match="view matrix"):
        GBuffer.from_images(world, D, camera=cam, normal_space="world")
    with pytest.raises(ParameterError, match="rigid"):
        GBuffer.from_images(world, D, camera=cam, normal_space="world", view_matrix=np.eye(4) * 2)


def test_from_images_depth_only(egg) -> None:
    N, M, D, ref = _reference(egg)
    gb = GBuffer.from_images(depth=D[0], camera=Intrinsics.perspective(FOV))
    assert torch.equal(gb.mask, M)
    cos = (gb.normal * N).sum(1)[M[:, 0] > 0.5]
    assert cos.median() > 0.9999
    assert (gb.convexity - ref).abs()[(M > 0.5).expand_as(ref)].median() < 1e-2


def test_from_images_bad_inputs(egg) -> None:
    n, d, m, _ = egg
    N, M, D, _ = _reference(egg)
    with pytest.raises(ParameterError, match="neither"):
        GBuffer.from_images()
    with pytest.raises(ParameterError, match="unit-length"):
        GBuffer.from_images(N * 0.8 + 0.1 * M, mask=M)
    with pytest.raises(ShapeError, match="3 channels"):
        GBuffer.from_images(N[:, :2])
    with pytest.raises(ShapeError, match="1 channel"):
        GBuffer.from_images(N, torch.cat([D, D], 1))
    with pytest.raises(ShapeError, match="size"):
        GBuffer.from_images(N, D[..., :-1])
    with pytest.raises(ShapeError, match="size"):
        GBuffer.from_images(N, mask=M[..., :-1, :])
    with pytest.raises(ParameterError, match="negative"):
        GBuffer.from_images(N, -D)
    # a non-finite depth is background (issue 29: renderers write inf or 1e10 there), not an error
    nan = D.clone()
    fg_pixel = tuple(int(i) for i in (M[0, 0] > 0.5).nonzero()[0])
    nan[(0, 0) + fg_pixel] = float("nan")
    gb = GBuffer.from_images(N, nan, mask=M)
    assert gb.mask[(0, 0) + fg_pixel] == 0 and gb.depth[(0, 0) + fg_pixel] == 0
    assert torch.isfinite(gb.depth).all()
    with pytest.raises(ParameterError, match="convention"):
        GBuffer.from_images(N, convention="vulkan")
    with pytest.raises(ParameterError, match="normal_space"):
        GBuffer.from_images(N, normal_space="object")
    with pytest.raises(DTypeError):
        GBuffer.from_images([1, 2, 3])
    with pytest.raises(ParameterError, match="no such file"):
        GBuffer.from_images("missing.png")


# ------------------------------------------------------------------ CLI
@pytest.fixture(scope="module")
def normal_png(egg, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from PIL import Image

    n, d, m, _ = egg
    path = tmp_path_factory.mktemp("nm") / "egg.png"
    Image.fromarray(_encode(n, m, 8)).save(path)
    return path


@pytest.mark.parametrize("style", ["cel", "descriptor", "lambert", "xtoon", "counter", "exaggerated", "curvature"])
def test_cli_render_from_normal_map_png(
    style: str, normal_png: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from PIL import Image

    out = tmp_path / f"{style}.png"
    assert (
        main(
            [
                "render",
                "--normal-map",
                str(normal_png),
                "--normal-sigma",
                "1",
                "--normalize",
                "--style",
                style,
                "-o",
                str(out),
            ]
        )
        == 0
    )
    img = np.asarray(Image.open(out), dtype=np.float64)
    assert img.shape[:2] == (SIZE, SIZE)
    assert img.std() > 1.0  # not a blank image


def test_cli_normal_map_options(normal_png: Path, egg, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    n, d, m, _ = egg
    np.save(tmp_path / "d.npy", d[0])
    out = tmp_path / "o.png"
    assert (
        main(
            [
                "render",
                "--normal-map",
                str(normal_png),
                "--depth",
                str(tmp_path / "d.npy"),
                "--normalize",
                "--convention",
                "gl",
                "--fov",
                "40",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert main(["render", "--normal-map", str(normal_png), "--ortho", "--normalize", "-o", str(out)]) == 0
    assert main(["render", "--normal-map", str(normal_png), "--normal-space", "world", "-o", str(out)]) == 2
    assert "view matrix" in capsys.readouterr().err
    assert main(["render", "--normal-map", str(tmp_path / "none.png"), "-o", str(out)]) == 2
    with pytest.raises(SystemExit):
        main(["render", "--normal-map", str(normal_png), "--fov", "40", "--ortho", "-o", str(out)])


# ------------------------------------------------------------------ ONNX
def test_onnx_image_convexity_model_matches_torch(tmp_path: Path) -> None:
    pytest.importorskip("onnxruntime")
    pytest.importorskip("onnxscript")
    from torch_arelief.image import ImageConvexity
    from torch_arelief.onnx import OnnxShader, export_onnx

    style = CelShading(convexity=ImageConvexity(Intrinsics.perspective(FOV)))
    path = export_onnx(style, tmp_path / "cel_image.onnx", depth_input=True)
    shader = OnnxShader(path)
    assert list(shader.inputs) == ["normal", "mask", "depth"]
    assert '"convexity": "image"' in shader.metadata["torch_arelief.params"]
    for size in (37, 80):  # a second, odd-sized shape: nothing specialised to the example
        n, d, m, _ = raycast("eggcrate", size, FOV)
        N = torch.from_numpy(n)[None].float().repeat(2, 1, 1, 1)
        N[1] = N[1].flip(-1) * torch.tensor([-1.0, 1, 1]).reshape(3, 1, 1)
        M = torch.from_numpy(m)[None].float().repeat(2, 1, 1, 1)
        D = torch.from_numpy(d)[None].float().repeat(2, 1, 1, 1)
        with torch.no_grad():
            ref = style(N, M, depth=D)
        got = shader(normal=N, mask=M, depth=D)
        assert got.shape == ref.shape
        assert (got - ref).abs().max() < 1e-4
        # the curvatures themselves, through plain torch ops, also match
        k = image_curvatures(N, M, depth=D, camera=Intrinsics.perspective(FOV), backend="reference")
        assert torch.allclose(
            k, image_curvatures(N, M, depth=D, camera=Intrinsics.perspective(FOV)), atol=2e-3 * float(k.abs().max())
        )


# ------------------------------------------------------------------ real meshes
@pytest.mark.gl
@pytest.mark.meshes
def test_real_mesh_agreement_with_mesh_convexity(shared_meshes: Path) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.bench_image import agreement
    from torch_arelief import pipeline
    from torch_arelief.geometry.mesh import load_mesh
    from torch_arelief.image.scale import footprint_sigma, mean_edge_length

    mesh = load_mesh(str(shared_meshes / "bunny.obj"))
    gb = pipeline.rasterize(mesh, (256, 256))
    # the pre-smoothing matched to the mesh's edge length on screen (about 1.8 px here)
    sigma = footprint_sigma(mean_edge_length(mesh), gb.mask, gb.depth, Intrinsics.perspective(FOV))
    assert 1.0 < sigma < 3.0
    r = agreement(gb, sigma=sigma)
    assert r["filtered_pixels"] > 0.5 * r["pixels"]
    assert r["filtered_sign_k1"] >= 0.95 and r["filtered_sign_k2"] >= 0.95, r
    assert r["filtered_cos_gt_0.9"] >= 0.90, r
