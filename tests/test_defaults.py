"""One set of defaults (issue 24, item 5): every entry point renders a mesh the same way.

``torch_arelief.defaults`` holds the light, the camera pitch, the supersampling, the
background and the size; each style's ARM is its registry entry's. ``render``,
``animate``, ``batch``, the studio and the pipeline read them, and every ``--help``
prints them. Before this, the same mesh was lit from opposite sides by ``render``
(upper left) and ``batch`` (30,45: upper right) and seen from pitches 10, 15 and 35.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from torch_arelief import defaults
from torch_arelief.cli import build_parser, main
from torch_arelief.pipeline import build_shader, rasterize, view_camera
from torch_arelief.relief import auto_scale
from torch_arelief.styles import STYLES

MESH = Path(__file__).resolve().parents[2] / "shared" / "meshes" / "spot.obj"
SIZE = 64


def _png(path: Path) -> np.ndarray:
    """A PNG as int16 ``(H, W)`` for grey pictures (video frames store grey as three equal channels)."""
    a = np.asarray(Image.open(path)).astype(np.int16)
    if a.ndim == 3 and a.shape[-1] == 3 and (a == a[..., :1]).all():
        a = a[..., 0]
    return a


def _subparser(name: str):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    return sub.choices[name]


def test_parsers_default_to_the_library_defaults() -> None:
    for name in ("render", "gbuffer", "animate", "batch"):
        p = _subparser(name)
        d = {a.dest: a.default for a in p._actions}
        assert d["samples"] == defaults.SAMPLES, name
        if name != "batch":  # batch draws its views (or reads them): ViewSpec's defaults, tested below
            assert d["pitch"] is None, name  # None: defaults.default_pitch (built-in scene or mesh)
        if "background" in d:
            assert d["background"] == defaults.BACKGROUND, name
        if "light" in d:
            assert d["light"] is None, name  # None: defaults.LIGHT
    for name in ("render", "gbuffer", "animate", "studio"):
        assert {a.dest: a.default for a in _subparser(name)._actions}["size"] == defaults.SIZE, name
    for name in ("render", "animate", "studio"):
        assert {a.dest: a.default for a in _subparser(name)._actions}["style"] == defaults.STYLE, name


def test_help_prints_the_real_defaults() -> None:
    az, el = defaults.LIGHT_ANGLES
    assert az < 0 < el  # upper left: the light the styles use
    for name in ("render", "animate"):
        text = " ".join(_subparser(name).format_help().split())
        assert f"{az:.1f},{el:.1f}" in text, name
        assert "30,45" not in text, name
        assert f"default: {defaults.PITCH_MESH:g} for a mesh file" in text, name
        assert f"(default: {defaults.SAMPLES})" in text, name
    render = " ".join(_subparser("render").format_help().split())
    assert f"(default: {defaults.SIGMA:g})" in render and f"default: {defaults.SCALE:g} for the built-in" in render


def test_batch_views_default_to_the_library_defaults() -> None:
    from torch_arelief.batch.views import ViewSpec

    v = ViewSpec()
    assert v.light == defaults.LIGHT_ANGLES and v.pitch == defaults.PITCH_MESH and v.fov_y == defaults.FOV


def test_light_angles_are_the_light() -> None:
    from torch_arelief.render.camera import Light

    d = Light.from_angles(*defaults.LIGHT_ANGLES).direction
    want = np.asarray(defaults.LIGHT) / np.linalg.norm(defaults.LIGHT)
    np.testing.assert_allclose(d, want, atol=1e-12)


def test_style_defaults_come_from_the_registry() -> None:
    from torch_arelief.pipeline import DEFAULT_ARMS
    from torch_arelief.studio.views import ViewParams, style_info, view_defaults

    assert DEFAULT_ARMS == {n: s.arm for n, s in STYLES.items() if s.arm is not None}
    p = ViewParams()
    assert p.light == defaults.LIGHT and p.sigma == defaults.SIGMA and p.pitch is None
    info = style_info()
    assert info["exaggerated"]["contrast"] == build_shader("exaggerated").contrast  # not the page's own 10
    assert info["lambert"]["ambient"] == build_shader("lambert").ambient
    assert view_defaults()["pitch_mesh"] == defaults.PITCH_MESH


@pytest.mark.gl
@pytest.mark.meshes
@pytest.mark.parametrize("style", ["cel", "xtoon"])
def test_one_mesh_through_every_entry_point(style: str, tmp_path: Path) -> None:
    if not MESH.is_file():
        pytest.skip(f"{MESH} is absent (the shared meshes folder)")
    size = str(SIZE)
    render = tmp_path / "render.png"
    assert main(["render", str(MESH), "--style", style, "--size", size, "-o", str(render)]) == 0
    frames = tmp_path / "frames"
    assert (
        main(
            [
                "animate",
                str(MESH),
                "--turntable",
                "0",
                "--frames",
                "1",
                "--style",
                style,
                "--size",
                size,
                "-o",
                str(frames) + "/",
            ]
        )
        == 0
    )
    cams = tmp_path / "cams.json"
    cams.write_text(json.dumps([{}]))  # one view, every field at its default
    out = tmp_path / "batch"
    assert (
        main(
            [
                "batch",
                str(MESH),
                "-o",
                str(out),
                "--styles",
                style,
                "--cameras",
                str(cams),
                "--size",
                size,
                "--workers",
                "1",
                "--progress",
                "none",
            ]
        )
        == 0
    )
    batch_png = next(out.glob(f"images/*/v000_{style}.png"))

    gb = rasterize(MESH, (SIZE, SIZE))
    with torch.no_grad():
        lib = build_shader(style, scale=auto_scale(gb.normal, gb.mask))(gb)
    want = np.round(lib[0].clamp(0, 1).permute(1, 2, 0).numpy() * 255).astype(np.int16)
    if want.shape[-1] == 1:
        want = want[..., 0]
    pictures = {"render": _png(render), "animate": _png(next(frames.glob("*.png"))), "batch": _png(batch_png)}
    for name, pic in pictures.items():
        assert pic.shape == want.shape, name
        close = np.abs(pic - want) <= 1
        assert close.mean() >= 0.995, (name, float(close.mean()))


@pytest.mark.gl
@pytest.mark.meshes
def test_studio_view_is_the_pipelines() -> None:
    if not MESH.is_file():
        pytest.skip(f"{MESH} is absent (the shared meshes folder)")
    from torch_arelief.studio.views import MeshLibrary, ViewParams, ViewRenderer

    lib = MeshLibrary(MESH)
    renderer = ViewRenderer(lib)
    try:
        p = ViewParams(mesh=lib.default, width=SIZE, height=SIZE)
        view = renderer.executor.submit(renderer.compute, p).result(timeout=300)
    finally:
        renderer.close()
    # the studio's interactive views keep one sample per pixel (defaults.STUDIO_SAMPLES); the view is the same.
    # A low-poly mesh is drawn refined at the levels its first (512²) view needs, for every view
    # (studio.views.displayed_mesh): the pipeline draws it so with those levels.
    from torch_arelief.studio.views import displayed_mesh

    mesh = lib.load(lib.default)
    levels = round(math.log(displayed_mesh(mesh, lib.default)[0].num_faces / mesh.num_faces, 4))
    assert levels >= 1  # spot (7 px per edge at 512²) is refined: the test covers that path
    gb = rasterize(MESH, (SIZE, SIZE), samples=defaults.STUDIO_SAMPLES, refine=levels)
    assert view_camera(lib.load(lib.default), (SIZE, SIZE)).eye.tolist() == pytest.approx(
        view_camera(lib.load(lib.default), (SIZE, SIZE), pitch=defaults.PITCH_MESH).eye.tolist()
    )
    torch.testing.assert_close(view.gbuffer.mask, gb.mask)
    torch.testing.assert_close(view.gbuffer.normal, gb.normal, rtol=0, atol=1e-5)
