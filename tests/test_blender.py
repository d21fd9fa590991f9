"""A real external renderer's files through the whole mesh-free path (issue 29).

Always: a multilayer EXR with Blender 5's exact channel names (written by the OpenEXR library from the
library's own rasterisation, the normals turned into world space as Blender writes them) goes through
``arelief render --normal-map FILE.exr --normal-space world --view-matrix M`` in every style.

With ``bpy`` (Blender as a Python module; ``make test-blender`` builds ``.venv-blender`` with the
``blender`` extra): Blender itself renders a shared mesh with Cycles on the CPU, and its default
multilayer EXR goes through the same path; its cel picture agrees with the library rasteriser's on at
least 95 % of the foreground tones (``benchmarks/bench_blender.py`` measures it, dated, in
``benchmarks/blender_results.json``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from _renderer_files import write_blender_exr

from torch_arelief.cli import main
from torch_arelief.styles.registry import style_names

pytest.importorskip("OpenEXR", reason="the exr extra (pip install 'torch_arelief[exr]') reads EXR files")
bench = pytest.importorskip("benchmarks.bench_blender", reason="benchmarks/ is importable from the repository root")

pytestmark = pytest.mark.gl


def _mesh(shared_meshes_or_none: Path | None):
    from torch_arelief import Mesh
    from torch_arelief.geometry.mesh import load_mesh

    if shared_meshes_or_none is not None and (shared_meshes_or_none / bench.MESH).is_file():
        return load_mesh(str(shared_meshes_or_none / bench.MESH))
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=4)
    v = s.vertices * (1 + 0.15 * np.sin(3 * s.vertices[:, :1]) * np.cos(2 * s.vertices[:, 1:2]))
    return Mesh(v, s.faces)


@pytest.fixture(scope="module")
def meshes_root() -> Path | None:
    from conftest import SHARED_MESHES

    return SHARED_MESHES if SHARED_MESHES.is_dir() else None


def _view_arg(view: np.ndarray) -> str:
    return " ".join(f"{v:.17g}" for v in view.ravel())


def test_blender_named_exr_every_style(tmp_path: Path, meshes_root, capsys) -> None:
    from torch_arelief.render.rasterizer import GLRasterizer

    size = 96
    mesh = _mesh(meshes_root)
    camera = bench.library_camera(mesh, size)
    with GLRasterizer((size, size), samples=4) as gl:
        g = gl(mesh, camera)
    view = bench.blender_view_matrix(camera)  # the camera in Blender's Z-up world
    r = torch.from_numpy(view[:3, :3]).float()
    world = torch.einsum("ji,jhw->ihw", r, g.normal[0]).numpy()  # Blender's Normal pass is in world space
    exr = write_blender_exr(tmp_path / "render.exr", world, g.depth[0, 0].numpy(), g.mask[0, 0].numpy())
    # every style, from the command line, with the flags the recipe gives
    for style in style_names():
        out = tmp_path / f"{style}.png"
        assert (
            main(
                [
                    "render",
                    "--normal-map",
                    str(exr),
                    "--normal-space",
                    "world",
                    "--view-matrix",
                    _view_arg(view),
                    "--fov",
                    str(camera.fov_y),
                    "--style",
                    style,
                    "-o",
                    str(out),
                ]
            )
            == 0
        ), style
        assert out.is_file()
    capsys.readouterr()
    # without the world-space flags: refused, in the command line's words
    assert main(["render", "--normal-map", str(exr), "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "--normal-space world --view-matrix" in err
    # the same pictures as the library's own rasterisation through the same path
    row = bench.compare(exr, mesh, camera, size, library_samples=4)
    assert row["mask_iou"] > 0.999
    assert row["normal_angle_median_deg"] < 0.1  # half floats
    assert abs(row["depth_ratio_median"] - 1) < 1e-6
    assert row["cel_tone_agreement"] >= 0.99


def test_bpy_renders_a_shared_mesh_through_the_whole_path(tmp_path: Path, shared_meshes: Path) -> None:
    pytest.importorskip(
        "bpy",
        reason="Blender as a Python module (bpy, the 'blender' extra) is not installed: "
        "make test-blender builds .venv-blender with it",
    )
    row = bench.run(
        shared_meshes,
        size=bench.TEST_SIZE,
        samples=bench.TEST_SAMPLES,
        work=tmp_path,
        library_samples=bench.TEST_LIBRARY_SAMPLES,
    )
    assert all(row["styles_rendered"].values()), row["styles_rendered"]
    assert row["world_normals_as_camera_space_refused"]
    assert row["mask_iou"] > 0.99
    assert abs(row["depth_ratio_median"] - 1) < 1e-4  # Blender's Z is the library's depth
    assert row["normal_angle_median_deg"] < 1.0
    assert row["cel_tone_agreement"] >= 0.95, row
