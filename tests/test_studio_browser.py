"""`arelief studio` in a real browser: Debian's chromium driven by Playwright (WebGL2 on SwiftShader).

The page computes every view itself (G-buffer, curvedness, S, lookup, style); these tests hold it
to the library: the same camera, and the same picture as the torch modules on the library's own
rasteriser (samples=1 on both sides: the page does not supersample). One browser and one server
for the module. The view is non-square (W != H) so that a swapped axis or a flipped row order
cannot pass.
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import torch
from conftest import open_studio_page

from torch_arelief.arm import ARM

pytestmark = [pytest.mark.gl, pytest.mark.browser]

H, W = 120, 160


@pytest.fixture(scope="module")
def server():
    from torch_arelief.studio.server import StudioServer, StudioState

    srv = StudioServer(StudioState(size=(H, W))).start()
    yield srv
    srv.stop()


def _open(browser, server):
    # the URL with the token, as 'arelief studio' prints it
    return open_studio_page(browser, server.page_url, viewport={"width": 1100, "height": 760}, accept_downloads=True)


@pytest.fixture(scope="module")
def shared_page(browser, server):
    pg, errors = _open(browser, server)
    yield pg, errors
    pg.close()


@pytest.fixture
def page(shared_page):
    """One page for the module (a page load costs seconds), reset to the defaults for each test."""
    pg, errors = shared_page
    pg.mouse.move(5, 5)
    pg.evaluate("""async () => {
        await studio.setView({yaw: 0, pitch: 35, zoom: 1, sigma: 2, scale: null});
        await studio.setStyle('cel');
        await studio.resetMaps();
        await studio.setControls({temperature: 0, light: [-0.4, 0.6, 0.7], toon: 'detail'});
        studio.setBrush({radius: 0.1, value: 1, hardness: 0.5, opacity: 1, mode: 'paint'});
        await studio.loadPreset('convexity');
    }""")
    yield pg
    assert not errors, errors


# The API returns plain arrays; they cross into Python as base64 of typed arrays, which is much
# faster than Playwright's per-element serialisation.
_PACK = """(what) => {
    const enc = (arr, T) => {
        const b = new Uint8Array(new T(arr).buffer);
        let s = "";
        for (let i = 0; i < b.length; i += 32768) s += String.fromCharCode.apply(null, b.subarray(i, i + 32768));
        return btoa(s);
    };
    if (what === "arm") { const a = studio.armPixels(); return {...a, data: enc(a.data, Float32Array)}; }
    if (what === "view") { const v = studio.viewPixels(); return {...v, data: enc(v.data, Uint8Array)}; }
    const d = studio.inputs();
    return {width: d.width, height: d.height, s: enc(d.s, Float32Array), mask: enc(d.mask, Float32Array)};
}"""


def _unpack(text: str, dtype: str) -> np.ndarray:
    import base64

    return np.frombuffer(base64.b64decode(text), dtype=dtype)


def _arm_tensor(page) -> torch.Tensor:
    a = page.evaluate(_PACK, "arm")
    arr = _unpack(a["data"], "<f4").reshape(a["height"], a["width"], a["channels"])
    return torch.from_numpy(arr.copy()).permute(2, 0, 1).contiguous()


# Three cameras: the default, an orbit with a zoom in, and a view from the other side zoomed out.
CAMERAS = [
    {"yaw": 0.0, "pitch": 35.0, "zoom": 1.0},
    {"yaw": -37.5, "pitch": 52.0, "zoom": 1.6},
    {"yaw": 140.0, "pitch": 20.0, "zoom": 0.8},
]


def _library_camera(server, page):
    """The camera the library's studio view uses for the page's yaw, pitch and zoom."""
    from torch_arelief.pipeline import view_camera

    st = page.evaluate("studio.state()")
    mesh = server.state.library.load(st["mesh"])
    cam = view_camera(mesh, (st["height"], st["width"]), st["yaw"], st["pitch"], builtin=st["mesh"] == "builtin")
    if st["zoom"] != 1.0:
        cam = cam.orbit(distance=cam.distance / st["zoom"])
    return mesh, cam


def _reference(server, page, style: str):
    """The torch module's frame and G-buffer for the page's current view, ARM and controls
    (the library's rasteriser at samples=1, as the page draws)."""
    from torch_arelief.geometry.curvature import principal_curvatures
    from torch_arelief.geometry.smoothing import smoothed_normals
    from torch_arelief.pipeline import build_shader
    from torch_arelief.render.camera import Light
    from torch_arelief.render.rasterizer import GLRasterizer
    from torch_arelief.styles.registry import STYLES

    st = page.evaluate("studio.state()")
    mesh, cam = _library_camera(server, page)
    spec = STYLES[style]
    smoothed = "smoothed_normals" in spec.reads
    attrs = {"smoothed_normals": smoothed_normals(mesh, st["num_scales"])} if smoothed else None
    with GLRasterizer((st["height"], st["width"]), samples=1) as r:
        gb = r(
            mesh,
            cam,
            curvature=principal_curvatures(mesh),
            attributes=attrs,
            normal_attributes=("smoothed_normals",) if smoothed else (),
        )
    module = build_shader(
        style,
        arm=None if spec.arm is None else ARM(_arm_tensor(page)),
        sigma=st["sigma"],
        scale=page.evaluate("studio.scale()"),
        light=Light(st["light"]),
        toon=st["toon"],
        contrast=st["contrast"],
        num_scales=st["num_scales"],
        temperature=st["temperature"] or None,
        source="gbuffer",
        **spec.per_pixel,
    )
    with torch.no_grad():
        return module(gb)[0], gb


def _parity(got: np.ndarray, ref: torch.Tensor, mask: torch.Tensor) -> tuple[float, int, float, np.ndarray]:
    """(share of foreground pixels within 2/255, their worst difference, share of background pixels
    that differ, ref as bytes)."""
    ref8 = np.round(ref.clamp(0, 1).numpy() * 255).astype(int)
    if ref8.shape[0] == 1:
        ref8 = np.repeat(ref8, 3, axis=0)
    diff = np.abs(got[..., :3].astype(int) - ref8.transpose(1, 2, 0)).max(axis=2)
    fg = mask[0, 0].numpy() > 0
    return float((diff[fg] <= 2).mean()), int(diff[fg].max()), float((diff[~fg] > 0).mean()), ref8


def _view_pixels(page) -> np.ndarray:
    v = page.evaluate(_PACK, "view")
    return _unpack(v["data"], "u1").reshape(v["height"], v["width"], 4)


def _inputs(page) -> tuple[np.ndarray, np.ndarray]:
    d = page.evaluate(_PACK, "inputs")
    s = _unpack(d["s"], "<f4").astype(np.float64).reshape(d["height"], d["width"], 2)
    return s, _unpack(d["mask"], "<f4").astype(np.float64).reshape(d["height"], d["width"])


def _set_camera(page, c) -> None:
    page.evaluate(f"studio.setView({{yaw: {c['yaw']}, pitch: {c['pitch']}, zoom: {c['zoom']}}})")


def test_page_camera_is_the_librarys(page, server):
    for c in CAMERAS:
        _set_camera(page, c)
        got = page.evaluate("studio.camera()")
        _, cam = _library_camera(server, page)
        np.testing.assert_allclose(got["eye"], cam.eye, atol=1e-12)
        np.testing.assert_allclose(got["up"], cam.up, atol=1e-12)
        np.testing.assert_allclose([got["near"], got["far"], got["fov_y"]], [cam.near, cam.far, cam.fov_y], rtol=1e-12)
        np.testing.assert_allclose(np.reshape(got["view"], (4, 4)), cam.view_matrix(), atol=1e-12)
        np.testing.assert_allclose(np.reshape(got["proj"], (4, 4)), cam.projection_matrix(W / H), atol=1e-12)


def _studio_styles() -> list[str]:
    from torch_arelief.studio.views import STUDIO_STYLES

    return [*STUDIO_STYLES, "counter-soft"]  # every style of the registry with a studio shader


@pytest.mark.parametrize("style", _studio_styles())
def test_page_frame_equals_the_torch_module_at_three_cameras(page, server, style):
    """Within 2/255 on >= 99.5 % of foreground pixels, every style, three cameras, a painted ARM."""
    name = style.split("-")[0]
    page.evaluate(f"studio.setStyle('{name}')")
    if style == "counter-soft":
        page.evaluate("studio.setControls({temperature: 0.05})")
    from torch_arelief.styles.registry import STYLES

    if STYLES[name].light:
        page.evaluate("studio.setControls({light: [0.5, 0.4, 0.77]})")  # not the default light
    if STYLES[name].arm is not None:
        value = "[0.1, 0.9, 0.3]" if name == "descriptor" else "0.15"
        page.evaluate(f"studio.paint(0.45, -0.1, {{radius: 0.25, value: {value}, hardness: 0.3}})")
        page.evaluate(f"studio.paint(0.1, -0.3, {{radius: 0.2, value: {value}, hardness: 1}})")  # a step too
    for c in CAMERAS:
        _set_camera(page, c)
        ref, gb = _reference(server, page, name)
        within, worst, bg_bad, ref8 = _parity(_view_pixels(page), ref, gb.mask)
        fg = gb.mask[0, 0].numpy() > 0
        assert fg.sum() > 2000, c
        # coverage is the library's too (gbuffer.frag.glsl): at most a pixel or two differ
        assert ((_inputs(page)[1] > 0) != fg).sum() <= 2, f"{style} at {c}: coverage differs"
        assert within >= 0.995, f"{style} at {c}: {within:.4f} of foreground pixels within 2/255 (max diff {worst})"
        assert bg_bad <= 0.0005, f"{style} at {c}: {bg_bad:.4f} of background pixels differ"
        assert ref8[:, fg].std() > 10  # the picture is not trivially flat


def test_cpu_and_gpu_visibility_agree(page, server):
    """The visible triangle per pixel decided on the CPU (js/visibility.js) and by the GPU pass
    (visibility.frag.glsl), the two ways of the page: the same coverage, the same S, and the
    GPU fallback still the library's frame."""
    page.evaluate("studio.setStyle('cel')")
    try:
        for c in CAMERAS[:2]:
            _set_camera(page, c)
            got = {}
            for mode in ("gpu", "cpu"):
                page.evaluate(f"studio.setVisibility('{mode}')")
                page.evaluate(f"studio.setView({{yaw: {c['yaw']}}})")  # a new frame in that mode
                assert page.evaluate("studio.stats().visibility") == mode
                got[mode] = _inputs(page)
            (s_gpu, m_gpu), (s_cpu, m_cpu) = got["gpu"], got["cpu"]
            assert m_cpu.sum() > 2000 and ((m_cpu > 0) != (m_gpu > 0)).sum() <= 2, c
            fg = (m_cpu > 0) & (m_gpu > 0)
            assert (np.abs(s_cpu - s_gpu).max(axis=2)[fg] <= 1e-3).mean() >= 0.995, c
        page.evaluate("studio.setVisibility('gpu')")
        page.evaluate(f"studio.setView({{yaw: {CAMERAS[1]['yaw']}}})")
        ref, gb = _reference(server, page, "cel")
        within, worst, _, _ = _parity(_view_pixels(page), ref, gb.mask)
        assert within >= 0.995, (within, worst)
    finally:
        page.evaluate("studio.setVisibility('auto')")


def test_page_curvedness_is_the_librarys_on_the_same_normals(page):
    """The separable passes, mask handling and truncation: L of the page's own normal image
    equals relief.curvedness of that image (the rasteriser aside), at two sigmas."""
    from torch_arelief.relief import curvedness

    for sigma in (2.0, 3.7):
        page.evaluate(f"studio.setView({{sigma: {sigma}, yaw: 20}})")
        d = page.evaluate("studio.normals()")
        n = torch.tensor(d["normal"], dtype=torch.float32).reshape(H, W, 3).permute(2, 0, 1)[None].contiguous()
        mask = (n * n).sum(1, keepdim=True).gt(0).float()
        ref = curvedness(n, mask, sigma, backend="reference")[0, 0].numpy()
        got = np.array(page.evaluate("studio.curvedness()")["L"]).reshape(H, W)
        assert (mask > 0).sum() > 2000 and ref.max() > 0.05
        np.testing.assert_allclose(got, ref, atol=2e-5 * max(1.0, float(ref.max())), rtol=0)


def test_orbit_and_zoom_by_mouse_send_no_request(page):
    """A real drag and a wheel turn change the view in the page; no request reaches the server."""
    page.api_requests.clear()
    before = _view_pixels(page)
    box = page.locator("#view").bounding_box()
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    page.mouse.move(cx, cy)
    page.mouse.down()
    page.mouse.move(cx + 40, cy + 10, steps=4)
    page.mouse.up()
    st = page.evaluate("studio.state()")
    assert st["yaw"] == -20 and math.isclose(st["pitch"], 40.0)
    dragged = _view_pixels(page)
    assert (dragged != before).any(axis=2).mean() > 0.05
    page.mouse.wheel(0, -200)
    page.wait_for_function("studio.state().zoom > 1.2")
    zoomed = _view_pixels(page)
    assert (zoomed != dragged).any(axis=2).mean() > 0.05
    # Light, sigma and L0 stay in the page too.
    page.evaluate("studio.setControls({light: [0.3, 0.5, 0.8]})")
    page.evaluate("studio.setView({sigma: 3, scale: 0.08})")
    assert page.api_requests == [], page.api_requests
    stats = page.evaluate("studio.stats()")
    assert stats["frameMs"] > 0 and stats["inputsMs"] > 0 and stats["frameMs"] >= stats["inputsMs"]


def test_each_style_keeps_its_painting(page):
    """#25: paint, visit every style, come back: the painting is there; each style starts from
    the registry's default map (as `arelief render`), and a preset is an undo step, never silent."""
    from torch_arelief.styles.registry import STYLES

    page.evaluate("studio.paint(0.5, 0.2, {radius: 0.3, value: 0.0, hardness: 0.5})")
    painted = _arm_tensor(page)
    for name in [n for n, s in STYLES.items() if s.glsl is not None]:
        page.evaluate(f"studio.setStyle('{name}')")
    maps = page.evaluate("studio.armsPixels()")
    assert set(maps) == {n for n, s in STYLES.items() if s.glsl is not None and s.arm is not None}
    page.evaluate("studio.setStyle('cel')")
    assert torch.equal(_arm_tensor(page), painted)
    for name, tex in maps.items():
        if name == "cel":
            continue
        want = ARM.preset(STYLES[name].arm, size=tex["width"]).texture
        got = torch.tensor(tex["data"], dtype=torch.float32).reshape(tex["height"], tex["width"], tex["channels"])
        torch.testing.assert_close(got.permute(2, 0, 1), want, atol=1e-6, rtol=0)
    # a preset loaded into a style's map is one undo step of that map
    page.evaluate("studio.loadPreset('relief')")
    assert page.evaluate("studio.undo()")
    assert torch.equal(_arm_tensor(page), painted)


def test_layout_fits_1280x720(browser):
    """Paint and watch at once: the 512x512 view, the map and the brush fit 1280x720 without scrolling."""
    from torch_arelief.studio.server import StudioServer, StudioState

    pg = browser.new_page(viewport={"width": 1280, "height": 720})
    try:
        with StudioServer(StudioState(size=(512, 512))) as srv:
            pg.goto(srv.page_url)
            pg.evaluate("window.studio.ready()")
            pg.evaluate("studio.paint(0.3, -0.2, {radius: 0.25, value: 0.9})")
            sw, sh = pg.evaluate("[document.documentElement.scrollWidth, document.documentElement.scrollHeight]")
            assert sw <= 1280 and sh <= 720, (sw, sh)
            for sel in ("#view", "#armOverlay", "#radius", "#value", "#undo", "#style"):
                b = pg.locator(sel).bounding_box()
                assert b["x"] >= 0 and b["y"] >= 0 and b["x"] + b["width"] <= 1280 and b["y"] + b["height"] <= 720, sel
            out = os.environ.get("ARELIEF_STUDIO_SCREENSHOT")
            if out:
                pg.screenshot(path=out)
    finally:
        pg.close()


def _display_point(page, selector: str, k1: float, k2: float) -> tuple[float, float]:
    box = page.locator(selector).bounding_box()
    w, h = page.evaluate("[studio.armPixels().width, studio.armPixels().height]")
    tx, ty = (k1 + 1) / 2 * (w - 1), (1 - k2) / 2 * (h - 1)
    return box["x"] + (tx + 0.5) * box["width"] / w, box["y"] + (ty + 0.5) * box["height"] / h


def _dist_to_segment(s: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((s - a) @ ab) / float(ab @ ab), 0.0, 1.0)
    return np.linalg.norm(s - (a + t[..., None] * ab), axis=-1)


def test_mouse_drag_on_the_arm_changes_the_view_only_where_s_lies_under_the_brush(page):
    radius = 0.12
    page.evaluate("studio.fill(0)")
    page.evaluate(f"studio.setBrush({{radius: {radius}, value: 1, hardness: 1, opacity: 1, mode: 'paint'}})")
    s, mask = _inputs(page)
    fg = mask > 0
    mag = np.linalg.norm(s, axis=-1)
    # A stroke from a well-populated strongly curved S towards the centre.
    ys, xs = np.nonzero(fg & (mag > np.quantile(mag[fg], 0.85)))
    a = s[ys[len(ys) // 2], xs[len(xs) // 2]].clip(-0.95, 0.95)
    b = 0.4 * a
    before = _view_pixels(page)
    arm_before = _arm_tensor(page)
    p0, p1 = _display_point(page, "#armOverlay", *a), _display_point(page, "#armOverlay", *b)
    page.mouse.move(*p0)
    page.mouse.down()
    page.mouse.move(*p1, steps=12)
    page.mouse.up()
    page.mouse.move(5, 5)  # off the ARM: no brush highlight in the view
    assert page.evaluate("studio.hover().arm") is None
    after = _view_pixels(page)
    changed = (after != before).any(axis=2)
    aw = page.evaluate("studio.armPixels().width")
    texel = 2.0 / (aw - 1)
    css_px = 2.0 * aw / (aw - 1) / page.locator("#armOverlay").bounding_box()["width"]
    margin = 1.5 * texel + css_px  # bilinear footprint + rounding of mouse positions
    d = _dist_to_segment(s, a, b)
    assert changed[fg].sum() > 50
    assert not changed[~fg].any(), "the background changed"
    assert (d[changed] <= radius + margin).all(), "a pixel changed whose S lies outside the stroke"
    sure = fg & (np.minimum(np.linalg.norm(s - a, axis=-1), np.linalg.norm(s - b, axis=-1)) < radius - margin)
    assert sure.sum() > 10 and changed[sure].all(), "a pixel whose S lies under a dab did not change"
    assert (fg & ~changed).sum() > 50, "the whole view changed"
    # The drag was one stroke: one undo returns to the ARM before it, exactly, and so does the view.
    assert page.evaluate("studio.undo()")
    assert torch.equal(_arm_tensor(page), arm_before)
    assert (_view_pixels(page) == before).all()


def test_click_on_the_view_paints_the_arm_at_that_pixels_s(page, server):
    page.evaluate("studio.fill(0)")
    page.evaluate("studio.setBrush({radius: 0.08, value: 1, hardness: 0.5, opacity: 1})")
    s, mask = _inputs(page)
    mag = np.linalg.norm(s, axis=-1)
    ys, xs = np.nonzero((mask > 0) & (mag > 0.3))
    y, x = int(ys[len(ys) // 3]), int(xs[len(xs) // 3])
    from torch_arelief.relief import apparent_relief

    _, gb = _reference(server, page, "cel")
    s_lib = apparent_relief(gb.normal, gb.convexity, gb.mask, 2.0, page.evaluate("studio.scale()"))[0, :, y, x].numpy()
    s_page = np.array(page.evaluate(f"studio.descriptorAt({x}, {y})"))
    np.testing.assert_allclose(s_page, s_lib, atol=2e-3)
    arm0 = ARM(_arm_tensor(page))
    box = page.locator("#view").bounding_box()
    page.mouse.click(box["x"] + (x + 0.5) * box["width"] / W, box["y"] + (y + 0.5) * box["height"] / H)
    got = _arm_tensor(page)
    s_img = torch.from_numpy(s.transpose(2, 0, 1)[None].astype(np.float32))
    arm0.pick(s_img, (y, x), 1.0, radius=0.08, hardness=0.5)
    torch.testing.assert_close(got, arm0.texture, atol=1e-5, rtol=0)  # float32 vs float64 brush maths
    # The texel nearest that S is now (almost) the brush value, and far texels are untouched.
    h, w = got.shape[1:]
    col, row = round((s_page[0] + 1) / 2 * (w - 1)), round((1 - s_page[1]) / 2 * (h - 1))
    assert float(got[0, row, col]) > 0.99
    assert float(got[0, 0, 0]) == 0.0
    # Clicking the background paints nothing.
    bg = np.argwhere(mask == 0)[0]
    assert page.evaluate(f"studio.pick({bg[1]}, {bg[0]})") is None


def test_hover_marks_s_on_the_arm_and_highlights_pixels_under_the_brush(page):
    s, mask = _inputs(page)
    ys, xs = np.nonzero(mask > 0)
    y, x = int(ys[len(ys) // 2]), int(xs[len(xs) // 2])
    box = page.locator("#view").bounding_box()
    page.mouse.move(box["x"] + (x + 0.5) * box["width"] / W, box["y"] + (y + 0.5) * box["height"] / H)
    np.testing.assert_allclose(page.evaluate("studio.hover().view"), s[y, x], atol=1e-7)
    plain = _view_pixels(page)
    radius = 0.15
    page.evaluate(f"studio.setBrush({{radius: {radius}}})")
    k = s[y, x]
    page.mouse.move(*_display_point(page, "#armOverlay", *k))
    hk = np.array(page.evaluate("studio.hover().arm"))
    lit = (_view_pixels(page) != plain).any(axis=2)
    d = np.linalg.norm(s - hk, axis=-1)
    inside = (mask > 0) & (d <= radius - 1e-4)
    outside = (mask == 0) | (d > radius + 1e-4)
    assert inside.sum() > 20
    assert lit[inside].all() and not lit[outside].any()
    page.mouse.move(5, 5)  # leaving the ARM removes the highlight
    assert (_view_pixels(page) == plain).all()


def test_undo_redo_are_exact(page):
    a0 = _arm_tensor(page)
    for i, (k1, k2) in enumerate([(0.5, 0.2), (0.1, -0.6), (-0.3, -0.5)]):
        page.evaluate(f"studio.paint({k1}, {k2}, {{radius: 0.2, value: {0.3 * i}, hardness: 0.2, opacity: 0.7}})")
    a3 = _arm_tensor(page)
    assert not torch.equal(a0, a3)
    for _ in range(3):
        assert page.evaluate("studio.undo()")
    assert torch.equal(_arm_tensor(page), a0)
    for _ in range(3):
        assert page.evaluate("studio.redo()")
    assert torch.equal(_arm_tensor(page), a3)
    # The browser's brush is ARM.paint's.
    ref = ARM(a0.clone())
    for i, (k1, k2) in enumerate([(0.5, 0.2), (0.1, -0.6), (-0.3, -0.5)]):
        ref.paint((k1, k2), 0.2, 0.3 * i, opacity=0.7, hardness=0.2)
    torch.testing.assert_close(a3, ref.texture, atol=1e-6, rtol=0)


def test_saved_arm_png_loads_with_arm_load_and_loads_back(page, tmp_path):
    page.evaluate("studio.loadPreset('colorcode', 64)")
    page.evaluate("studio.paint(0.2, -0.4, {radius: 0.3, value: [0.2, 0.4, 0.9]})")
    tex = _arm_tensor(page)
    with page.expect_download() as dl:
        page.click("#saveArm")
    path = tmp_path / "arm.png"
    dl.value.save_as(path)
    loaded = ARM.load(path)
    assert loaded.texture.shape == tex.shape == (3, 64, 64)
    torch.testing.assert_close(loaded.texture, (tex * 255).round() / 255, atol=1e-7, rtol=0)
    # ... and the page loads it back to the texture ARM.load reads.
    page.evaluate("studio.loadPreset('relief', 32)")
    page.set_input_files("#loadArm", str(path))
    page.wait_for_function("studio.armPixels().channels === 3")
    torch.testing.assert_close(_arm_tensor(page), loaded.texture, atol=0, rtol=0)


def test_rendered_png_download_is_the_view(page, tmp_path):
    from torch_arelief.imageio import load_image

    with page.expect_download() as dl:
        page.click("#saveImage")
    path = tmp_path / "view.png"
    dl.value.save_as(path)
    img = load_image(path)
    got = _view_pixels(page)
    assert tuple(img.shape[1:]) == (H, W)
    np.testing.assert_array_equal(np.round(img[:3].numpy() * 255).astype(np.uint8).transpose(1, 2, 0), got[..., :3])


@pytest.mark.slow
def test_onnx_export_runs_like_the_page(page, server, tmp_path):
    from torch_arelief.onnx import OnnxShader

    page.evaluate("studio.paint(0.3, 0.0, {radius: 0.3, value: 0.9})")
    with page.expect_download(timeout=120_000) as dl:
        page.click("#saveOnnx")
    path = tmp_path / "cel.onnx"
    dl.value.save_as(path)
    ref, gb = _reference(server, page, "cel")
    out = OnnxShader(path)(gb)
    torch.testing.assert_close(torch.as_tensor(out)[0], ref, atol=1e-4, rtol=0)


def test_tabs_keep_their_own_state(browser, server):
    pages = []
    try:
        for _ in range(2):
            pages.append(_open(browser, server)[0])
        a, b = pages
        s_a = _inputs(a)[0]
        b.evaluate("studio.setView({yaw: 40, sigma: 3})")
        b.evaluate("studio.paint(0.5, 0.0, {radius: 0.4, value: 0.0})")
        assert a.evaluate("studio.state()")["yaw"] == 0 and b.evaluate("studio.state()")["yaw"] == 40
        a.evaluate("studio.setView({pitch: 30})")  # a's next view keeps a's own yaw
        assert a.evaluate("studio.camera()")["eye"] != b.evaluate("studio.camera()")["eye"]
        assert a.evaluate("studio.state()")["yaw"] == 0
        assert not np.array_equal(_inputs(b)[0], s_a)
        assert not torch.equal(_arm_tensor(a), _arm_tensor(b))
    finally:
        for pg in pages:
            pg.close()


def test_mesh_chosen_in_the_page_from_the_meshes_folder(browser, tmp_path):
    import trimesh

    from torch_arelief.studio.server import StudioServer, StudioState

    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.icosphere(subdivisions=3).export(folder / "ball.obj")
    with StudioServer(StudioState(meshes=folder, size=(64, 80))) as srv:
        pg, errors = _open(browser, srv)
        try:
            options = pg.eval_on_selector_all("#mesh option", "els => els.map(e => e.value)")
            assert options == ["builtin", "ball.obj"]
            pg.select_option("#mesh", "ball.obj")
            pg.wait_for_function("document.getElementById('viewInfo').textContent.startsWith('ball.obj')")
            assert pg.evaluate("studio.state()")["mesh"] == "ball.obj"
            # A sphere is a cap everywhere: its S points along (1, 1) / sqrt 2 on the foreground.
            s, mask = _inputs(pg)
            fg = (mask > 0) & (np.linalg.norm(s, axis=-1) > 0.2)
            assert fg.sum() > 200
            ang = np.degrees(np.arctan2(s[fg, 1], s[fg, 0]))
            assert np.median(np.abs(ang - 45.0)) < 5.0
            assert not errors, errors
        finally:
            pg.close()


def test_page_fits_l0_by_the_librarys_rule_on_a_view_that_is_mostly_flat(browser, tmp_path):
    """The page fits L0 itself on a mesh's first view (relief.auto_scale's rule in pipeline.js): on a
    box seen face-on, whose faces cover most of the view, it is twice the median of the page's own L
    over the pixels curved on screen, not float rounding (the median over every pixel, the flat
    faces included, put L0 at MIN_SCALE: every pixel within reach of an edge's filter saturated)."""
    import trimesh

    from torch_arelief import defaults
    from torch_arelief.relief import MIN_SCALE
    from torch_arelief.studio.server import StudioServer, StudioState

    folder = tmp_path / "meshes"
    folder.mkdir()
    trimesh.creation.box(extents=(1.6, 1.0, 0.7)).subdivide_to_size(0.05).export(folder / "box.obj")
    with StudioServer(StudioState(meshes=folder, size=(H, W))) as srv:
        pg, errors = _open(browser, srv)
        try:
            pg.select_option("#mesh", "box.obj")
            pg.wait_for_function("document.getElementById('viewInfo').textContent.startsWith('box.obj')")
            got = float(pg.evaluate("studio.scale()"))
            lval = np.asarray(pg.evaluate("studio.curvedness()")["L"], np.float64)
            _, mask = _inputs(pg)
            fg = mask.reshape(-1) > 0.5
            curved = lval[fg & (lval >= defaults.FLAT_CURVEDNESS)]
            assert (lval[fg] < defaults.FLAT_CURVEDNESS).mean() > 0.5  # mostly flat: the old rule's case
            assert got == pytest.approx(2 * float(np.quantile(curved, 0.5)), rel=1e-4)
            assert got > 1e3 * MIN_SCALE
            assert not errors, errors
        finally:
            pg.close()


def test_turntable_in_the_page_is_coherent_and_sends_no_request(page, server):
    """A turntable of 12 frames over 30 degrees: each frame is the library's view at its yaw, no
    request reaches the server, and no frame pops (the largest frame-to-frame change stays within
    twice the median, as the library measures animations: animation.coherence.pops_ratio)."""
    from torch_arelief.animation.coherence import pops_ratio

    page.api_requests.clear()
    res = page.evaluate("studio.turntable(12, 30, true)")
    assert res["yaw"] == 30 and page.api_requests == []
    frames = torch.tensor(np.array(res["frames"], np.uint8).reshape(12, H, W, 4)[..., :3], dtype=torch.float32)
    frames = frames.permute(0, 3, 1, 2) / 255
    assert pops_ratio(frames) < 2.0
    ref, gb = _reference(server, page, "cel")  # the last frame is the library's view at yaw 30
    within, worst, _, _ = _parity(_view_pixels(page), ref, gb.mask)
    assert within >= 0.995, (within, worst)
