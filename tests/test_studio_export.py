"""`arelief studio --export DIR`: the studio as static files, served by `python -m http.server`
with no arelief process, paints and orbits in chromium (WebGL2 on SwiftShader)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import static_site

from torch_arelief.errors import ParameterError
from torch_arelief.geometry.smoothing import DEFAULT_NUM_SCALES
from torch_arelief.studio.export import EXPORT_MARKER, export_studio

H, W = 96, 128


def test_export_writes_a_self_contained_folder(tmp_path):
    from torch_arelief.cli import main

    out = tmp_path / "site"
    assert main(["studio", "--export", str(out), "--size", f"{W}x{H}", "--style", "xtoon"]) == 0
    assert EXPORT_MARKER in (out / "index.html").read_text()
    cfg = json.loads((out / "data" / "config.json").read_text())
    assert cfg["exported"] is True and cfg["style"] == "xtoon" and (cfg["width"], cfg["height"]) == (W, H)
    assert cfg["meshes"] == ["builtin"]
    for name in (
        "js/main.js",
        "js/pipeline.js",
        "js/visibility.js",
        "js/camera.js",
        "shaders/gbuffer.frag.glsl",
        "shaders/relief.frag.glsl",
    ):
        assert (out / "static" / name).is_file(), name
    assert (out / "data" / f"mesh_{DEFAULT_NUM_SCALES}.bin").stat().st_size > 10_000
    for preset in cfg["presets"]:
        assert (out / "data" / f"arm_{preset}_256.bin").is_file()
    # no temporary files are left behind
    assert not [p for p in out.rglob("*") if ".tmp" in p.name]


def test_export_refuses_bad_arguments(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(ParameterError, match="not a folder"):
        export_studio(f)
    with pytest.raises(ParameterError, match="style: expected one of"):
        export_studio(tmp_path / "a", style="oil")


@pytest.mark.gl
@pytest.mark.browser
def test_exported_page_paints_and_orbits_with_only_a_static_server(tmp_path):
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install 'torch_arelief[test]')")
    from torch_arelief.studio.browser import CHROMIUM, launch_chromium

    if not Path(CHROMIUM).exists():
        pytest.skip(f"no chromium at {CHROMIUM}")
    out = export_studio(tmp_path / "site", size=(H, W))
    # the plain standard-library file server, in its own process: no arelief code serves the page
    with static_site(out) as url, sync_playwright() as pw:
        browser = launch_chromium(pw)
        pg = browser.new_page(viewport={"width": 1280, "height": 720})
        errors: list[str] = []
        urls: list[tuple[str, int]] = []
        pg.on("pageerror", lambda e: errors.append(str(e)))
        pg.on("response", lambda r: urls.append((r.url, r.status)))
        pg.goto(url)
        pg.evaluate("window.studio.ready()")
        pixels = "() => Array.from(studio.viewPixels().data)"
        before = np.array(pg.evaluate(pixels), np.uint8)
        # paint with the mouse on the ARM
        box = pg.locator("#armOverlay").bounding_box()
        pg.mouse.move(box["x"] + 0.75 * box["width"], box["y"] + 0.3 * box["height"])
        pg.mouse.down()
        pg.mouse.move(box["x"] + 0.6 * box["width"], box["y"] + 0.6 * box["height"], steps=6)
        pg.mouse.up()
        painted = np.array(pg.evaluate(pixels), np.uint8)
        changed = (painted != before).reshape(-1, 4).any(axis=1)
        assert changed.sum() > 50, changed.sum()  # the pixels whose S lies under the stroke
        # orbit with the mouse on the view
        box = pg.locator("#view").bounding_box()
        cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
        pg.mouse.move(cx, cy)
        pg.mouse.down()
        pg.mouse.move(cx + 30, cy, steps=3)
        pg.mouse.up()
        assert pg.evaluate("studio.state().yaw") == -15
        orbited = np.array(pg.evaluate(pixels), np.uint8)
        assert (orbited != painted).reshape(-1, 4).any(axis=1).mean() > 0.05
        assert not errors, errors
        assert all(status == 200 for _, status in urls), urls
        assert not [u for u, _ in urls if "/api/" in u]
        assert pg.locator("#saveOnnx").is_disabled()
        browser.close()
