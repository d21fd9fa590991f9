"""Renderers' files as they come (issue 29): multilayer / multi-part EXR passes, camera files, and the
traps at the door of the mesh-free path, each refused or warned about with the fix in the caller's words."""

from __future__ import annotations

import json
import math
import struct
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch
from _renderer_files import BLENDER_CHANNELS, rotation, sphere, write_blender_exr

from torch_arelief import GBuffer
from torch_arelief.cli import main
from torch_arelief.errors import InputWarning, ParameterError
from torch_arelief.image import Intrinsics
from torch_arelief.image import io as image_io
from torch_arelief.image.io import MAX_EXR_CHANNELS, find_pass, read_camera, read_passes, write_png16
from torch_arelief.image.source import _towards_camera, facing_away_share, silhouette_orientation

pytest.importorskip("OpenEXR", reason="the exr extra (pip install 'torch_arelief[exr]') reads EXR files")

CAM = Intrinsics.perspective(40.0)
SIZE = 48
#: A world frame as Blender's: the camera's view is rotated 75 degrees from the world axes.
R_VIEW = rotation((1.0, 0.3, 0.0), 75.0)


@pytest.fixture(scope="module")
def ball() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A supersampled perspective sphere: coverage-weighted normals at its antialiased silhouette."""
    return sphere(SIZE, supersample=4)


def _view4() -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = R_VIEW
    m[:3, 3] = (0.0, 0.0, -0.5)  # the translation does not touch normals
    return m


def _blender_file(tmp_path: Path, ball, **kw) -> Path:
    n, d, c = ball
    world = np.einsum("ji,jhw->ihw", R_VIEW, n)  # camera -> world: R^T
    return write_blender_exr(tmp_path / "blender.exr", world, d, c, **kw)


def _reference(ball) -> GBuffer:
    n, d, c = ball
    return GBuffer.from_images(
        torch.from_numpy(n).float(), torch.from_numpy(d).float()[None], torch.from_numpy(c).float()[None], CAM
    )


# ------------------------------------------------------------------ reading the passes
@pytest.mark.parametrize("half", [True, False])
@pytest.mark.parametrize("multipart", [False, True])
def test_blender_multilayer_exr_reads_as_it_comes(tmp_path: Path, ball, half: bool, multipart: bool) -> None:
    path = _blender_file(tmp_path, ball, half=half, multipart=multipart)
    import OpenEXR

    with OpenEXR.File(str(path), header_only=True) as f:
        names = sorted(
            str(c.name) if not multipart else f"{p.name()}.{c.name}" for p in f.parts for c in p.header["channels"]
        )
    assert names == sorted(BLENDER_CHANNELS)  # exactly Blender's names
    passes = read_passes(path)
    assert set(passes) == {"ViewLayer.Combined", "ViewLayer.Depth", "ViewLayer.Normal"}
    assert passes["ViewLayer.Normal"].channels == ("X", "Y", "Z")
    assert passes["ViewLayer.Combined"].channels == ("R", "G", "B", "A")
    assert passes["ViewLayer.Normal"].stored == ("half" if half else "float")
    assert passes["ViewLayer.Depth"].stored == "float"
    # one file gives the normal, the depth and the coverage
    gb = GBuffer.from_images(path, camera=CAM, normal_space="world", view_matrix=_view4())
    ref = _reference(ball)
    fg = ref.mask > 0.5
    assert torch.equal(gb.mask > 0.5, fg)
    assert torch.allclose(gb.depth, ref.depth, rtol=1e-6, atol=0)  # float32 Z, background 1e10 -> 0
    unit = lambda t: t / t.norm(dim=1, keepdim=True).clamp_min(1e-12)  # noqa: E731
    err = torch.rad2deg(torch.acos((unit(gb.normal) * unit(ref.normal)).sum(1).clamp(-1, 1)))[fg[:, 0]]
    assert float(err.max()) < (0.2 if half else 0.05)  # float32 acos resolves about 0.02 deg near 1
    cos = (gb.convexity * ref.convexity).sum(1)[fg[:, 0] & (ref.convexity.norm(dim=1) > 0.5)]
    assert float((cos > 0.99).float().mean()) > 0.99


def test_pass_names_by_keyword_and_flag(tmp_path: Path, ball) -> None:
    import OpenEXR

    n, d, c = ball
    chans = {f"RenderLayer.CamN.{a}": n[i].astype(np.float32) for i, a in enumerate("XYZ")}
    chans["RenderLayer.Dist.V"] = np.where(c > 0, d, np.inf).astype(np.float32)
    with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, chans) as f:
        f.write(str(tmp_path / "odd.exr"))
    path = tmp_path / "odd.exr"
    with pytest.raises(
        ParameterError, match=r"cannot tell which pass is the normal.*RenderLayer\.CamN.*passes=\{'normal'"
    ):
        GBuffer.from_images(path, camera=CAM)
    gb = GBuffer.from_images(
        path, camera=CAM, passes={"normal": "RenderLayer.CamN", "depth": "RenderLayer.Dist.V"}, normalize=True
    )
    ref = _reference(ball)
    both = (gb.mask > 0.5) & (ref.mask > 0.5)  # the mask from the normals' lengths: no alpha in this file
    assert float(both.sum()) > 0.98 * float((ref.mask > 0.5).sum())
    assert torch.allclose(gb.depth[both], ref.depth[both], rtol=1e-6, atol=0)
    with pytest.raises(ParameterError, match="no pass 'Nope'"):
        GBuffer.from_images(path, camera=CAM, passes={"normal": "Nope"})
    with pytest.raises(ParameterError, match="passes: expected"):
        GBuffer.from_images(path, camera=CAM, passes={"colour": "X"})
    out = tmp_path / "o.png"
    assert main(["render", "--normal-map", str(path), "-o", str(out)]) == 2
    assert (
        main(
            [
                "render",
                "--normal-map",
                str(path),
                "--pass",
                "RenderLayer.CamN",
                "--pass",
                "depth=RenderLayer.Dist.V",
                "--normalize",
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert main(["render", "--normal-map", str(path), "--pass", "shade=X", "-o", str(out)]) == 2


def test_cli_names_the_pass_flag(tmp_path: Path, ball, capsys) -> None:
    import OpenEXR

    n = ball[0]
    with OpenEXR.File(
        {"type": OpenEXR.scanlineimage}, {f"L.Q.{a}": n[i].astype(np.float32) for i, a in enumerate("XYZ")}
    ) as f:
        f.write(str(tmp_path / "q.exr"))
    assert main(["render", "--normal-map", str(tmp_path / "q.exr"), "-o", str(tmp_path / "o.png")]) == 2
    err = capsys.readouterr().err
    assert "--pass normal=NAME" in err and "passes=" not in err


def test_exr_bounds_before_decoding(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import OpenEXR

    many = {f"L.P{i}.Y": np.zeros((2, 2), np.float16) for i in range(MAX_EXR_CHANNELS + 1)}
    with OpenEXR.File({"type": OpenEXR.scanlineimage}, many) as f:
        f.write(str(tmp_path / "many.exr"))
    with pytest.raises(ParameterError, match=f"at most {MAX_EXR_CHANNELS} EXR channels"):
        read_passes(tmp_path / "many.exr")
    # a small file whose header claims 100000 x 100000 pixels: refused from the header
    with OpenEXR.File(
        {"type": OpenEXR.scanlineimage, "compression": OpenEXR.NO_COMPRESSION}, {"Z": np.ones((4, 4), np.float32)}
    ) as f:
        f.write(str(tmp_path / "small.exr"))
    data = bytearray((tmp_path / "small.exr").read_bytes())
    i = data.index(b"dataWindow\x00box2i\x00") + len(b"dataWindow\x00box2i\x00") + 4
    assert struct.unpack("<4i", data[i : i + 16]) == (0, 0, 3, 3)
    data[i + 8 : i + 16] = struct.pack("<2i", 99999, 99999)
    (tmp_path / "bomb.exr").write_bytes(bytes(data))
    with pytest.raises(ParameterError, match="before decoding|at most"):
        read_passes(tmp_path / "bomb.exr")
    # the values to decode, from the header: 8 channels of 4x4 against a bound of 100
    with OpenEXR.File(
        {"type": OpenEXR.scanlineimage}, {f"L.P{i}.Y": np.zeros((4, 4), np.float16) for i in range(8)}
    ) as f:
        f.write(str(tmp_path / "eight.exr"))
    assert len(read_passes(tmp_path / "eight.exr")) == 8
    monkeypatch.setattr(image_io, "MAX_EXR_VALUES", 100)
    with pytest.raises(ParameterError, match="at most 100 values"):
        read_passes(tmp_path / "eight.exr")
    (tmp_path / "junk.exr").write_bytes(b"not an exr at all")
    with pytest.raises(ParameterError, match="not a readable EXR"):
        read_passes(tmp_path / "junk.exr")
    with pytest.raises(ParameterError, match="no such file"):
        read_passes(tmp_path / "none.exr")


def test_other_formats_are_one_unnamed_pass(tmp_path: Path, ball) -> None:
    n = ball[0]
    write_png16(tmp_path / "n.png", np.round((n.transpose(1, 2, 0) * 0.5 + 0.5) * 65535).astype(np.uint16))
    np.save(tmp_path / "n.npy", n.astype(np.float32))  # channels-first
    for name in ("n.png", "n.npy"):
        p = read_passes(tmp_path / name)
        assert list(p) == [""] and p[""].array.shape == (SIZE, SIZE, 3)
        assert find_pass(p, "normal").shape == (SIZE, SIZE, 3)
    assert read_passes(tmp_path / "n.png")[""].stored == "uint16"
    with pytest.raises(ParameterError, match="pass kind"):
        find_pass(read_passes(tmp_path / "n.npy"), "colour")


# ------------------------------------------------------------------ cameras from the renderer
def test_camera_file_eye_target_up(tmp_path: Path) -> None:
    from torch_arelief.render.camera import Camera

    eye, target, up = [1.0, 2.0, 5.0], [0.0, 0.5, 0.0], [0.0, 1.0, 0.0]
    (tmp_path / "cam.json").write_text(json.dumps({"eye": eye, "target": target, "up": up, "fov": 35}))
    cam = read_camera(tmp_path / "cam.json")
    m = cam["view_matrix"]
    assert cam["fov"] == 35
    assert np.allclose(m @ [*eye, 1], [0, 0, 0, 1])  # the eye at the origin
    t = m @ [*target, 1]
    assert np.allclose(t[:2], 0) and t[2] < 0  # looking down -Z at the target
    assert (m[:3, :3] @ up)[1] > 0  # up is up
    lib = Camera(eye=eye, target=target, up=up).view_matrix()
    assert np.allclose(m, lib)
    (tmp_path / "m.json").write_text(json.dumps({"view_matrix": m.tolist(), "projection": "orthographic"}))
    c2 = read_camera(tmp_path / "m.json")
    assert np.allclose(c2["view_matrix"], m) and c2["fov"] is None


@pytest.mark.parametrize(
    "body, match",
    [
        ("{", "JSON"),
        ("[1, 2]", "JSON object"),
        ('{"eye": [0,0,0], "target": [0,0,0], "up": [0,1,0], "fov": 40}', "different"),
        ('{"eye": [0,0,1], "target": [0,0,0], "up": [0,0,1], "fov": 40}', "parallel"),
        ('{"eye": [0,0,1], "target": [0,0,0], "fov": 40}', "missing"),
        ('{"eye": [0,0,"x"], "target": [0,0,0], "up": [0,1,0], "fov": 40}', "3 numbers"),
        ('{"view_matrix": [2,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1], "fov": 40}', "rigid"),
        ('{"view_matrix": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1], "fov": 400}', "fov"),
        ('{"view_matrix": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1], "fov": 40, "projection": "fish"}', "projection"),
    ],
)
def test_camera_file_errors(tmp_path: Path, body: str, match: str) -> None:
    (tmp_path / "c.json").write_text(body)
    with pytest.raises(ParameterError, match=match):
        read_camera(tmp_path / "c.json")


def test_camera_file_bounded(tmp_path: Path) -> None:
    (tmp_path / "big.json").write_text(" " * 70000 + "{}")
    with pytest.raises(ParameterError, match="at most"):
        read_camera(tmp_path / "big.json")


def test_cli_camera_file(tmp_path: Path, ball) -> None:
    path = _blender_file(tmp_path, ball)
    (tmp_path / "cam.json").write_text(json.dumps({"view_matrix": _view4().tolist(), "fov": 40}))
    out = tmp_path / "o.png"
    assert (
        main(
            [
                "render",
                "--normal-map",
                str(path),
                "--normal-space",
                "world",
                "--camera",
                str(tmp_path / "cam.json"),
                "-o",
                str(out),
            ]
        )
        == 0
    )
    assert (
        main(
            [
                "render",
                "--normal-map",
                str(path),
                "--normal-space",
                "world",
                "--camera",
                str(tmp_path / "cam.json"),
                "--view-matrix",
                " ".join(map(str, _view4().ravel())),
                "-o",
                str(out),
            ]
        )
        == 2
    )


# ------------------------------------------------------------------ the traps
def test_world_space_normals_never_pass_silently(tmp_path: Path, ball, capsys) -> None:
    path = _blender_file(tmp_path, ball)
    with pytest.raises(ParameterError, match=r"expected camera-space normals.*normal_space='world', view_matrix="):
        GBuffer.from_images(path, camera=CAM)
    assert main(["render", "--normal-map", str(path), "-o", str(tmp_path / "o.png")]) == 2
    err = capsys.readouterr().err
    assert "--normal-space world --view-matrix" in err and "normal_space=" not in err
    # camera.matrix_world (camera -> world) given for its inverse: named
    inv = np.linalg.inv(_view4())
    with pytest.raises(ParameterError, match="looks like camera -> world"):
        GBuffer.from_images(path, camera=CAM, normal_space="world", view_matrix=inv)
    # opting out takes the map as it is
    gb = GBuffer.from_images(path, camera=CAM, facing_check=False, normalize=True)
    assert gb.normal.shape == (1, 3, SIZE, SIZE)


def test_camera_space_map_with_grazing_back_faces_passes(ball) -> None:
    """A true camera-space map whose silhouette pixels face slightly away (interpolated normals at
    grazing angles) passes without a warning; a few percent clearly facing away warns; more is refused."""
    n, d, c = (torch.from_numpy(a).float() for a in ball)
    n = n / n.norm(dim=0, keepdim=True).clamp_min(1e-12) * (c > 0)
    m = c[None]
    fg = c > 0.5
    # tilt every pixel of the silhouette's 2-px ring to n . v = -0.1 (v: towards the camera)
    ring = fg & ~(torch.nn.functional.max_pool2d((~fg).float()[None], 5, 1, 2)[0] < 0.5)
    v = _towards_camera(CAM, SIZE, SIZE, torch.float32)[0]
    tilted = n + (-0.1 - (n * v).sum(0, keepdim=True)) * v
    tilted = tilted / tilted.norm(dim=0, keepdim=True).clamp_min(1e-12)
    grazed = torch.where(ring, tilted, n) * (c > 0)
    share = facing_away_share(grazed[None], m[None], CAM, threshold=0.0)
    assert share > 0.05  # many pixels do face away, slightly
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputWarning)
        GBuffer.from_images(grazed, mask=m, camera=CAM, depth=torch.from_numpy(ball[1]).float()[None])
    # 5 % of the foreground facing clearly away: a warning naming the fix
    away = n.clone()
    idx = fg.nonzero()
    pick = idx[torch.randperm(len(idx), generator=torch.Generator().manual_seed(0))[: int(0.05 * len(idx))]]
    away[:, pick[:, 0], pick[:, 1]] *= -1
    with pytest.warns(InputWarning, match="normal_space='world'"):
        GBuffer.from_images(away, mask=m, camera=CAM)
    away[:, idx[:, 0], idx[:, 1]] = torch.from_numpy(R_VIEW).float() @ n[:, idx[:, 0], idx[:, 1]]
    with pytest.raises(ParameterError, match="faces away"):
        GBuffer.from_images(away, mask=m, camera=CAM)


def test_coverage_weighted_edges(tmp_path: Path, ball, capsys) -> None:
    n, d, c = (torch.from_numpy(a).float() for a in ball)
    edge = (c > 0) & (c < 1)
    assert float((n.norm(dim=0)[edge] / c[edge]).min()) > 0.99  # coverage-weighted, as Cycles writes it
    assert float(n.norm(dim=0)[edge].min()) < 0.3
    gb = GBuffer.from_images(n, d[None], c[None], CAM)
    ref = GBuffer.from_images(n / n.norm(dim=0).clamp_min(1e-12) * (c > 0), d[None], c[None], CAM)
    unit = lambda t: t / t.norm(dim=1, keepdim=True).clamp_min(1e-12)  # noqa: E731
    assert torch.allclose(unit(gb.normal), unit(ref.normal), atol=1e-6)
    assert bool((gb.normal.norm(dim=1)[(edge & (c > 0.5))[None]] > 0.999).all())  # the edges renormalised
    assert torch.allclose(gb.convexity, ref.convexity, atol=1e-3)
    assert torch.equal(gb.mask, ref.mask)  # the coverage is kept as the mask
    # shorter than the coverage allows: refused, with the fix in the caller's words
    short = n.clone()
    short[:, edge] *= 0.3
    with pytest.raises(ParameterError, match=r"coverage-weighted.*antialiased edges.*normalize=True"):
        GBuffer.from_images(short, d[None], c[None], CAM)
    GBuffer.from_images(short, d[None], c[None], CAM, normalize=True)
    np.save(tmp_path / "n.npy", short.numpy())
    np.save(tmp_path / "c.npy", c.numpy())
    assert (
        main(
            [
                "render",
                "--normal-map",
                str(tmp_path / "n.npy"),
                "--mask",
                str(tmp_path / "c.npy"),
                "-o",
                str(tmp_path / "o.png"),
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "--normalize" in err and "normalize=True" not in err


def test_unit_check_names_the_flag(tmp_path: Path, ball, capsys) -> None:
    n = torch.from_numpy(ball[0]).float() * 0.9
    with pytest.raises(ParameterError, match="normalize=True"):
        GBuffer.from_images(n, camera=CAM)
    np.save(tmp_path / "n.npy", n.numpy())
    assert main(["render", "--normal-map", str(tmp_path / "n.npy"), "-o", str(tmp_path / "o.png")]) == 2
    err = capsys.readouterr().err
    assert "pass --normalize" in err and "normalize=True" not in err


def test_far_and_non_finite_depth_is_background(ball) -> None:
    n, d, c = (torch.from_numpy(a).float() for a in ball)
    for bg in (1e10, float("inf"), float("nan"), 2e9):
        dd = torch.where(c > 0, d, torch.full_like(d, bg))
        gb = GBuffer.from_images(n, dd[None], camera=CAM, normalize=True)
        assert torch.equal(gb.mask > 0, (c > 0.5)[None, None]) and torch.isfinite(gb.depth).all()
    # a nearer far plane
    gb = GBuffer.from_images(n, d[None], c[None], CAM, far=3.0)
    assert bool(((gb.mask > 0) <= (d < 3.0)).all()) and bool((gb.mask[0, 0][d >= 3.0] == 0).all())
    with pytest.raises(ParameterError, match="far"):
        GBuffer.from_images(n, d[None], c[None], CAM, far=0)


def test_bottom_up_rows(tmp_path: Path, ball, capsys) -> None:
    n, d, c = (torch.from_numpy(a).float() for a in ball)
    ref = GBuffer.from_images(n, d[None], c[None], CAM)
    flip = lambda t: torch.flip(t, [-2])  # noqa: E731 - a GL read-back: the bottom row first
    sx, sy, count = silhouette_orientation(flip(n)[None], flip(c)[None, None])
    assert sy < -0.3 < 0.3 < sx and count >= 16
    with pytest.raises(ParameterError, match=r"bottom-up.*origin='bottom'.*convention='dx'"):
        GBuffer.from_images(flip(n), flip(d)[None], flip(c)[None], CAM)
    gb = GBuffer.from_images(flip(n), flip(d)[None], flip(c)[None], CAM, origin="bottom")
    assert torch.allclose(gb.normal, ref.normal) and torch.allclose(gb.convexity, ref.convexity)
    with pytest.raises(ParameterError, match="origin"):
        GBuffer.from_images(n, origin="left")
    # a DirectX green channel looks the same at the silhouette, and --convention dx fixes it
    dx = n * torch.tensor([1.0, -1.0, 1.0]).reshape(3, 1, 1)
    with pytest.raises(ParameterError, match="convention='dx'"):
        GBuffer.from_images(dx, d[None], c[None], CAM)
    assert torch.allclose(GBuffer.from_images(dx, d[None], c[None], CAM, convention="dx").normal, ref.normal)
    np.save(tmp_path / "n.npy", flip(n).numpy())
    np.save(tmp_path / "c.npy", flip(c).numpy())
    args = [
        "render",
        "--normal-map",
        str(tmp_path / "n.npy"),
        "--mask",
        str(tmp_path / "c.npy"),
        "-o",
        str(tmp_path / "o.png"),
    ]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "--origin bottom" in err and "--convention dx" in err and "origin=" not in err
    assert main(args + ["--origin", "bottom"]) == 0


def test_flat_shaded_map_warns(ball) -> None:
    n, d, c = (torch.from_numpy(a).float() for a in ball)
    fg = c >= 1
    # constant normals over 3x3 facets (a tessellated sphere shaded flat)
    flat = torch.nn.functional.avg_pool2d(n[None], 3, 3).repeat_interleave(3, -1).repeat_interleave(3, -2)[0]
    flat = flat / flat.norm(dim=0, keepdim=True).clamp_min(1e-12) * fg
    with pytest.warns(InputWarning, match="flat-shaded.*Shade Smooth"):
        GBuffer.from_images(flat, mask=fg.float()[None], camera=CAM)
    # a plane is flat, not flat-shaded: no warning
    plane = torch.zeros(3, SIZE, SIZE)
    plane[2] = 1
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputWarning)
        GBuffer.from_images(plane, camera=CAM)


@pytest.mark.parametrize("dtype", [torch.bfloat16, torch.float16])
def test_low_precision_normal_map(ball, dtype: torch.dtype) -> None:
    """A network's bf16 / fp16 normals go straight in: computed in float64, returned in the input's dtype
    (the precision policy), with D as from float32 normals but for the inputs' rounding."""
    n, d, c = (torch.from_numpy(a).float() for a in ball)
    n = n / n.norm(dim=0, keepdim=True).clamp_min(1e-12) * (c > 0.5)
    ref = GBuffer.from_images(n, mask=(c > 0.5).float()[None], camera=CAM)
    gb = GBuffer.from_images(n.to(dtype), mask=(c > 0.5).to(dtype)[None], camera=CAM)
    assert gb.dtype == dtype and all(t.dtype == dtype for t in (gb.convexity, gb.mask, gb.extras["curvature"]))
    sel = (ref.convexity.norm(dim=1) > 0.5) & (gb.convexity.float().norm(dim=1) > 0.5)
    assert float(sel.float().mean()) > 0.5
    cos = (gb.convexity.float() * ref.convexity).sum(1)[sel]
    assert float((cos > 0.99).float().mean()) > 0.95
    # asked for float32: float32, the same D
    gb32 = GBuffer.from_images(n.to(dtype), mask=(c > 0.5)[None].float(), camera=CAM, dtype=torch.float32)
    assert gb32.dtype == torch.float32
    assert math.isclose(
        float(gb32.convexity.float().sum()), float(gb.convexity.float().sum()), rel_tol=2e-2, abs_tol=1.0
    )


def test_cli_flags_of_the_door(tmp_path: Path, ball) -> None:
    """--depth-map (an alias of --depth), --far, --no-facing-check, and --origin with the same files."""
    n, d, c = ball
    world = np.einsum("ji,jhw->ihw", R_VIEW, n)
    np.save(tmp_path / "w.npy", world.astype(np.float32))
    np.save(tmp_path / "d.npy", np.where(c > 0, d, 5e9).astype(np.float32))
    np.save(tmp_path / "c.npy", c.astype(np.float32))
    out = tmp_path / "o.png"
    base = ["render", "--normal-map", str(tmp_path / "w.npy"), "--mask", str(tmp_path / "c.npy"), "-o", str(out)]
    assert (
        main(
            base
            + [
                "--depth-map",
                str(tmp_path / "d.npy"),
                "--normal-space",
                "world",
                "--view-matrix",
                " ".join(map(str, _view4().ravel())),
            ]
        )
        == 0
    )
    # 5e9 is beyond the default far plane; with --far 1e10 it is a depth, and the zero coverage alone
    # keeps those pixels background
    assert (
        main(
            base
            + [
                "--depth",
                str(tmp_path / "d.npy"),
                "--far",
                "1e10",
                "--normal-space",
                "world",
                "--view-matrix",
                " ".join(map(str, _view4().ravel())),
            ]
        )
        == 0
    )
    assert main(base + ["--far", "0"]) == 2
    assert main(base) == 2  # world-space normals as camera space
    assert main(base + ["--no-facing-check"]) == 0
