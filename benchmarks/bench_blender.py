"""A real external renderer through the mesh-free path: Blender (the ``bpy`` module) renders a shared mesh
with Cycles on the CPU, writes its default multilayer EXR, and ``arelief render --normal-map FILE.exr
--normal-space world --view-matrix M`` shades it in every style (issue 29).

``make test-blender`` (its own venv, ``.venv-blender``, with the ``blender`` extra) runs
``tests/test_blender.py`` and then ``python -m benchmarks.bench_blender --out benchmarks/blender_results.json
--figure docs/images/blender_bunny.png``.

What is measured, against the library's own rasteriser at the same camera (both through the same
mesh-free path, :meth:`GBuffer.from_images`): mask IoU, the median angle between the normals, the ratio
of Blender's Z to the library's depth, and the share of common foreground pixels whose cel tones agree
(:func:`tone_agreement`: within :data:`TONE_TOLERANCE` of the grey range).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

#: Two cel tones agree when they differ by at most this, a tenth of the grey range (the cel ARM is a
#: smooth ramp, so a tone is a value, not a band); ``compare`` also reports 0.02, 0.05 and 0.2.
TONE_TOLERANCE = 0.1
#: The size, Cycles samples and the reference rasteriser's sub-samples of ``make test-blender``
#: (and of the recorded measurement): 256² with 32 samples renders in about 20 s on 2 cores.
TEST_SIZE, TEST_SAMPLES, TEST_LIBRARY_SAMPLES = 256, 32, 16
#: The mesh the recipe renders, under the shared meshes folder.
MESH = "bunny.obj"
#: Blender's OBJ importer turns a Y-up file into its Z-up world: ``(x, y, z) -> (x, -z, y)`` (+90 degrees
#: about X). The mesh goes into Blender so, so its Normal pass is in a world frame other than the camera's.
Z_UP = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def blender_view_matrix(camera: Any) -> np.ndarray:
    """The world -> camera matrix of the library's ``camera`` in Blender's Z-up world (:data:`Z_UP`):
    what ``camera.matrix_world.inverted()`` gives in Blender."""
    return camera.view_matrix() @ Z_UP.T


def write_camera_file(cam: Any, scene: Any, path: Path) -> Path:
    """The recipe's camera file, from Blender's camera object and scene (docs/guides/renderers.md):
    the view matrix ``matrix_world.inverted()`` and the vertical field of view."""
    r = scene.render
    width, height = r.resolution_x * r.pixel_aspect_x, r.resolution_y * r.pixel_aspect_y
    fit = cam.data.sensor_fit
    horizontal = fit == "HORIZONTAL" or (fit == "AUTO" and width >= height)
    fov = 2 * math.atan(math.tan(cam.data.angle / 2) * height / width) if horizontal else cam.data.angle
    view = [list(row) for row in cam.matrix_world.inverted()]
    path.write_text(json.dumps({"view_matrix": view, "fov": math.degrees(fov)}))
    return path


def library_camera(mesh: Any, size: int) -> Any:
    """The library's default front view of ``mesh`` (as ``arelief render`` frames it)."""
    from torch_arelief.pipeline import view_camera

    return view_camera(mesh, (size, size), 0.0, None, "perspective", up="y", builtin=False)


def render_blender(mesh: Any, camera: Any, out: Path, size: int = 128, samples: int = 16) -> Path:
    """Render ``mesh`` (vertices, faces) with Blender's Cycles on the CPU from ``camera`` (a library
    :class:`~torch_arelief.Camera`) into Blender's default multilayer EXR at ``out``: film transparent,
    shade smooth, the Normal and Z passes on. The mesh is turned Z-up (:data:`Z_UP`) as Blender's OBJ
    importer does, and the camera's ``matrix_world`` is the inverse of :func:`blender_view_matrix`, so
    the Normal pass is in Blender's world space, as a user's would be. Writes the recipe's camera file
    ``camera.json`` beside ``out`` (:func:`write_camera_file`)."""
    import bpy
    from mathutils import Matrix

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    data = bpy.data.meshes.new("shared_mesh")
    v = np.asarray(mesh.vertices, np.float64) @ Z_UP[:3, :3].T
    data.from_pydata(v.tolist(), [], np.asarray(mesh.faces, np.int64).tolist())
    data.update()
    for poly in data.polygons:  # Shade Smooth: interpolated vertex normals (Blender's default import is flat)
        poly.use_smooth = True
    obj = bpy.data.objects.new("shared_mesh", data)
    scene.collection.objects.link(obj)
    cam_data = bpy.data.cameras.new("camera")
    cam_data.sensor_fit = "VERTICAL"
    cam_data.angle_y = math.radians(float(camera.fov_y))
    cam_data.clip_start, cam_data.clip_end = float(camera.near), float(camera.far)
    cam = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(cam)
    cam.matrix_world = Matrix(np.linalg.inv(blender_view_matrix(camera)).tolist())
    scene.camera = cam
    light_data = bpy.data.lights.new("sun", "SUN")
    light_data.energy = 2.5
    light = bpy.data.objects.new("sun", light_data)
    # from the upper left of the view, as the library's default light
    light.matrix_world = (
        cam.matrix_world @ Matrix.Rotation(math.radians(35.0), 4, "X") @ Matrix.Rotation(math.radians(-30.0), 4, "Y")
    )
    scene.collection.objects.link(light)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.render.threads_mode = "FIXED"
    scene.render.threads = max(1, min(2, os.cpu_count() or 1))
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = True
    layer = scene.view_layers[0]
    layer.use_pass_normal = True
    layer.use_pass_z = True
    settings = scene.render.image_settings
    if hasattr(settings, "media_type"):  # Blender 5: the multilayer EXR is a media type
        settings.media_type = "MULTI_LAYER_IMAGE"
    else:  # Blender 4
        settings.file_format = "OPEN_EXR_MULTILAYER"
    scene.render.filepath = str(out)
    bpy.ops.render.render(write_still=True)
    write_camera_file(cam, scene, out.parent / "camera.json")
    return out


def reference_gbuffer(mesh: Any, camera: Any, size: int, samples: int = 1) -> Any:
    """The library's rasteriser's normal, depth and coverage of the same view (``samples`` sub-samples
    per pixel), through the same mesh-free path (:meth:`GBuffer.from_images`, camera space)."""
    from torch_arelief import GBuffer
    from torch_arelief.image import Intrinsics
    from torch_arelief.render.rasterizer import GLRasterizer

    with GLRasterizer((size, size), samples=samples) as gl:
        g = gl(mesh, camera)
    return GBuffer.from_images(g.normal, g.depth, g.mask, Intrinsics.perspective(float(camera.fov_y)), normalize=True)


def blender_gbuffer(exr: Path, camera: Any) -> Any:
    """Blender's multilayer EXR through the mesh-free path, as the command line reads it."""
    from torch_arelief import GBuffer
    from torch_arelief.image import Intrinsics

    return GBuffer.from_images(
        exr,
        camera=Intrinsics.perspective(float(camera.fov_y)),
        normal_space="world",
        view_matrix=blender_view_matrix(camera),
    )


def tone_agreement(a: torch.Tensor, b: torch.Tensor, fg: torch.Tensor, tolerance: float = TONE_TOLERANCE) -> float:
    """The share of ``fg`` pixels whose grey values (the mean of the colour channels) differ by at most ``tolerance``."""
    ga, gb = a[:, :3].mean(1, keepdim=True), b[:, :3].mean(1, keepdim=True)
    return float(((ga - gb).abs() <= tolerance)[fg].float().mean())


def compare(exr: Path, mesh: Any, camera: Any, size: int, library_samples: int = 1) -> dict[str, Any]:
    """Blender's buffers against the library's rasteriser's, and their cel pictures through one path."""
    from torch_arelief import pipeline
    from torch_arelief.relief import auto_scale

    ref, blend = reference_gbuffer(mesh, camera, size, library_samples), blender_gbuffer(exr, camera)
    fa, fb = ref.mask > 0.5, blend.mask > 0.5
    both = fa & fb
    iou = float(both.sum() / (fa | fb).sum())
    cos = (ref.normal * blend.normal).sum(1, keepdim=True).clamp(-1, 1)[both]
    ratio = (blend.depth / ref.depth.clamp_min(1e-12))[both]
    scale = auto_scale(ref.normal, ref.mask)
    shader = pipeline.build_shader("cel", scale=scale)
    with torch.no_grad():
        cel_ref, cel_blend = shader(ref), shader(blend)
    return {
        "mask_iou": iou,
        "normal_angle_median_deg": float(torch.rad2deg(torch.acos(cos)).median()),
        "depth_ratio_median": float(ratio.median()),
        "depth_ratio_p01_p99": [float(torch.quantile(ratio, 0.01)), float(torch.quantile(ratio, 0.99))],
        "cel_tone_agreement": tone_agreement(cel_ref, cel_blend, both),
        "tone_tolerance": TONE_TOLERANCE,
        "cel_tone_agreement_by_tolerance": {
            f"{t:g}": tone_agreement(cel_ref, cel_blend, both, t) for t in (0.02, 0.05, 0.2)
        },
        "foreground_pixels": int(both.sum()),
        "cel_ref": cel_ref,
        "cel_blend": cel_blend,
    }


def every_style(exr: Path, camera_file: Path, out_dir: Path) -> dict[str, bool]:
    """``arelief render --normal-map EXR --normal-space world --camera camera.json`` for each registry style
    (the recipe's command)."""
    from torch_arelief.cli import main
    from torch_arelief.styles.registry import style_names

    ok = {}
    for style in style_names():
        out = out_dir / f"{style}.png"
        rc = main(
            [
                "render",
                "--normal-map",
                str(exr),
                "--normal-space",
                "world",
                "--camera",
                str(camera_file),
                "--style",
                style,
                "-o",
                str(out),
            ]
        )
        ok[style] = rc == 0 and out.is_file()
    return ok


def run(
    root: Path,
    size: int = 128,
    samples: int = 16,
    work: Path | None = None,
    figure: Path | None = None,
    library_samples: int = 1,
) -> dict[str, Any]:
    """Render, read, shade and compare; the result row (without the pictures)."""
    import bpy

    from torch_arelief.geometry.mesh import load_mesh

    mesh = load_mesh(str(root / MESH))
    camera = library_camera(mesh, size)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(work or tmp)
        exr = render_blender(mesh, camera, work / "render.exr", size, samples)
        row = compare(exr, mesh, camera, size, library_samples)
        styles = every_style(exr, exr.parent / "camera.json", work)
        facing_refused = _refused_as_camera_space(exr)
        if figure is not None:
            _figure(exr, row["cel_blend"], row["cel_ref"], figure)
    for k in ("cel_ref", "cel_blend"):
        row.pop(k)
    return {
        "row": f"blender {MESH}",
        "blender": bpy.app.version_string,
        "size": size,
        "samples": samples,
        "library_samples": library_samples,
        "world_normals_as_camera_space_refused": facing_refused,
        "engine": "CYCLES (CPU)",
        **row,
        "styles_rendered": styles,
        "group": "blender",
    }


def _refused_as_camera_space(exr: Path) -> bool:
    """Whether the EXR's world-space normals, given as camera space (no flags), are refused."""
    from torch_arelief.cli import main

    return main(["render", "--normal-map", str(exr), "-o", str(exr.parent / "refused.png")]) == 2


def _figure(exr: Path, cel_blend: torch.Tensor, cel_ref: torch.Tensor, out: Path) -> Path:
    """Blender's beauty pass over white | the cel picture from Blender's EXR | from the library's rasteriser."""
    from PIL import Image

    from torch_arelief.image.io import read_passes

    rgba = read_passes(exr)["ViewLayer.Combined"].array  # linear, premultiplied
    alpha = rgba[..., 3:]
    beauty = np.clip(rgba[..., :3] + (1 - alpha), 0, 1) ** (1 / 2.2)
    panels = [beauty] + [p[0, :3].expand(3, -1, -1).permute(1, 2, 0).clamp(0, 1).numpy() for p in (cel_blend, cel_ref)]
    Image.fromarray((np.concatenate(panels, 1) * 255).round().astype(np.uint8)).save(out)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=TEST_SIZE, help="image side (default: %(default)s)")
    ap.add_argument("--samples", type=int, default=TEST_SAMPLES, help="Cycles samples (default: %(default)s)")
    ap.add_argument(
        "--library-samples",
        type=int,
        default=TEST_LIBRARY_SAMPLES,
        help="the reference rasteriser's sub-samples per pixel (default: %(default)s)",
    )
    ap.add_argument("--out", default=None, help="write the dated result JSON here")
    ap.add_argument(
        "--figure", default=None, help="write the picture (beauty | cel from Blender | cel from the library)"
    )
    a = ap.parse_args(argv)
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    root = Path(os.environ.get("ARELIEF_MESHES", Path(__file__).resolve().parents[2] / "shared" / "meshes"))
    row = run(root, a.size, a.samples, figure=Path(a.figure) if a.figure else None, library_samples=a.library_samples)
    row["date"] = datetime.date.today().isoformat()
    text = json.dumps([row], indent=1)
    if a.out:
        tmp = Path(a.out).with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(a.out)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
