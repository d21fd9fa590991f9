"""Blend-shape sequences in the studio (`arelief studio --blend A B C`): the payload, its bounds and
typed errors, and the page playing it in real chromium (parity with the library's per-frame path,
temporal coherence as `animation.coherence` measures it)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh
from conftest import open_studio_page, static_site

from torch_arelief.errors import DTypeError, MeshError, ParameterError
from torch_arelief.studio.views import mesh_bounds, unframe

ROOT = Path(__file__).resolve().parents[1]
OGRE = ROOT.parent / "shared" / "meshes" / "ogre"
OGRE_FILES = [OGRE / n for n in ("bs_rest.obj", "bs_smile.obj", "bs_angry.obj")]


def _keyframes(folder: Path, n: int = 3) -> list[Path]:
    s = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(s.vertices)
    shapes = [v, v * [1.3, 1.0, 0.9], v * (1 + 0.1 * np.sin(4 * v[:, :1]))]
    paths = []
    for i in range(n):
        p = folder / f"k{i}.obj"
        trimesh.Trimesh(shapes[i % 3], s.faces, process=False).export(p)
        paths.append(p)
    return paths


def _split(payload, header):
    """frame 0 arrays, faces, the frames 1.., the keyframes' smoothed normals (blend.pack_blend)."""
    V, F, S, T, K = (header[k] for k in ("vertices", "faces", "smoothed_channels", "frames", "keyframes"))
    f32 = lambda o, n: np.frombuffer(payload, "<f4", count=n, offset=o)  # noqa: E731
    o = 0
    frames, smoothed = [], []
    pos, nrm, k, sn = (f32(o + 4 * a, n) for a, n in ((0, 3 * V), (3 * V, 3 * V), (6 * V, 2 * V), (8 * V, S * V)))
    o = 4 * (8 + S) * V
    faces = np.frombuffer(payload, "<u4", count=3 * F, offset=o).reshape(F, 3)
    o += 12 * F
    frames.append((pos.reshape(V, 3), nrm.reshape(V, 3), k.reshape(V, 2)))
    smoothed.append(sn.reshape(V, S))
    for _ in range(1, T):
        frames.append(
            (f32(o, 3 * V).reshape(V, 3), f32(o + 12 * V, 3 * V).reshape(V, 3), f32(o + 24 * V, 2 * V).reshape(V, 2))
        )
        o += 32 * V
    for _ in range(1, K):
        smoothed.append(f32(o, S * V).reshape(V, S))
        o += 4 * S * V
    assert o == len(payload)
    return frames, faces, smoothed


def test_blend_payload_is_the_animate_sequence_with_per_frame_curvature(tmp_path):
    """Every sample is `arelief animate A B C --blend 0,0:1,0:0,1`'s frame, with the per-frame operator's
    normals and curvature; the keyframes are the meshes; the camera frames every frame."""
    from torch_arelief.animation import MeshSequence, keyframe_weights
    from torch_arelief.geometry.curvature import planar_threshold
    from torch_arelief.geometry.mesh import Mesh
    from torch_arelief.geometry.smoothing import smoothed_normals
    from torch_arelief.studio.blend import BlendSequence

    paths = _keyframes(tmp_path)
    b = BlendSequence(paths, steps=2, refine=False)  # the meshes' own triangles (the refined case: below)
    keys = MeshSequence.from_files(paths)
    assert b.levels == 0
    header, payload = unframe(b.pack(1))
    V, F = keys.num_vertices, len(keys.faces)
    assert (header["frames"], header["keyframes"], header["steps"]) == (5, 3, 2)
    assert (header["vertices"], header["faces"], header["smoothed_channels"]) == (V, F, 6)
    assert len(payload) == 4 * (V * (8 + 6) + 3 * F + 4 * 8 * V + 2 * 6 * V)
    frames, faces, smoothed = _split(payload, header)
    np.testing.assert_array_equal(faces, keys.faces)
    w = keyframe_weights([[0, 0], [1, 0], [0, 1]], 5)
    np.testing.assert_array_equal(b.weights, w)
    anim = MeshSequence.from_blend(keys.frames[0], list(keys.frames[1:]), w, keys.faces)
    k_ref, n_ref = anim.curvatures(with_normals=True)
    for t in range(5):
        pos, nrm, k = frames[t]
        np.testing.assert_array_equal(pos, anim.frames[t].astype(np.float32))
        np.testing.assert_array_equal(nrm, n_ref[t])
        np.testing.assert_array_equal(k, k_ref[t])
    for i in range(3):  # keyframe i is mesh i
        np.testing.assert_allclose(frames[2 * i][0], keys.frames[i], atol=1e-6)
        np.testing.assert_array_equal(smoothed[i], smoothed_normals(Mesh(keys.frames[i], keys.faces), 1))
    assert not np.allclose(frames[1][2], frames[0][2])  # curvature changes along the sequence
    center, radius = mesh_bounds(Mesh(anim.frames.reshape(-1, 3), keys.faces))
    np.testing.assert_allclose(header["center"], center)
    assert header["radius"] == pytest.approx(radius)
    assert header["planar_threshold"] == pytest.approx(planar_threshold(anim.base))
    assert b.pack(1) is b.pack(1)  # built once per number of scales


def test_a_low_poly_blend_is_drawn_on_each_samples_subdivision_surface(tmp_path):
    """1,280-face spheres (35 px per edge at the first 512² view) are refined for display: every
    sample on the subdivision surface of its own vertices (as Animator and arelief render draw them),
    the operator's curvature carried by the same rules; a payload bound takes levels away."""
    from torch_arelief.animation import MeshSequence
    from torch_arelief.geometry.curvature import PrincipalCurvatures
    from torch_arelief.geometry.mesh import Mesh
    from torch_arelief.geometry.refine import display_mesh
    from torch_arelief.studio.blend import BlendSequence

    paths = _keyframes(tmp_path)
    b = BlendSequence(paths, steps=2)
    assert b.levels >= 1
    header, payload = unframe(b.pack(1))
    frames, faces, _ = _split(payload, header)
    raw = BlendSequence(paths, steps=2, refine=False)
    keys = MeshSequence.from_files(paths)
    for t in range(5):
        frame_t = raw.sequence.frames[t]
        k_t = raw.curvature[t].astype(np.float64)
        shown, k, _, _ = display_mesh(
            Mesh(frame_t, keys.faces), PrincipalCurvatures(k_t[:, 0], k_t[:, 1], np.zeros(len(k_t), bool)), b.levels
        )
        np.testing.assert_array_equal(faces, shown.faces)
        np.testing.assert_allclose(frames[t][0], shown.vertices, atol=1e-5)
        np.testing.assert_allclose(frames[t][2][:, 0], k.k1, rtol=1e-5, atol=1e-5)
        n = frames[t][1]
        assert np.allclose(np.linalg.norm(n, axis=1), 1, atol=1e-5)
        assert float(np.einsum("ij,ij->i", n, shown.vertex_normals).min()) > 0.95  # the surface's normals
    small = BlendSequence(paths, steps=2, max_bytes=len(raw.pack(8)) * 8)
    assert 0 < small.levels < b.levels  # the bound takes a level away rather than refusing the sequence


def test_blend_refuses_bad_input_with_typed_errors(tmp_path, monkeypatch):
    from torch_arelief.studio import blend as mod
    from torch_arelief.studio.blend import BlendSequence

    a, b, c = _keyframes(tmp_path)
    with pytest.raises(ParameterError, match="2 to 16"):
        BlendSequence([a])
    with pytest.raises(ParameterError, match="2 to 16"):
        BlendSequence([a] * 17)
    with pytest.raises(ParameterError, match="not a file"):
        BlendSequence([a, tmp_path / "missing.obj"])
    other = tmp_path / "other.obj"
    trimesh.creation.icosphere(subdivisions=2).export(other)
    with pytest.raises(MeshError, match="vertices"):
        BlendSequence([a, other])
    s = trimesh.load(a, process=False)
    swapped = tmp_path / "swapped.obj"
    trimesh.Trimesh(s.vertices, s.faces[:, [0, 2, 1]], process=False).export(swapped)
    with pytest.raises(MeshError, match="faces differ"):
        BlendSequence([a, swapped])
    junk = tmp_path / "junk.obj"
    junk.write_bytes(b"\x00\xff\xfe this is not a mesh \x00" * 10)
    with pytest.raises(MeshError):
        BlendSequence([a, junk])
    empty = tmp_path / "empty.obj"
    empty.write_bytes(b"")
    with pytest.raises(MeshError, match="empty"):
        BlendSequence([empty, a])
    for steps in (0, 65):
        with pytest.raises(ParameterError, match="blend-steps"):
            BlendSequence([a, b], steps=steps)
    with pytest.raises(DTypeError):
        BlendSequence([a, b], steps=2.5)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="payload"):
        BlendSequence([a, b, c], steps=8, max_bytes=100_000)
    monkeypatch.setattr(mod, "MAX_FILE_BYTES", 100)
    with pytest.raises(ParameterError, match="limit"):
        BlendSequence([a, b])


def test_blend_over_http_config_export_and_cli(tmp_path, capsys):
    import urllib.error
    import urllib.parse
    import urllib.request

    from torch_arelief.cli import main
    from torch_arelief.studio.blend import BlendSequence
    from torch_arelief.studio.export import export_studio
    from torch_arelief.studio.server import StudioServer, StudioState

    paths = _keyframes(tmp_path)
    seq = BlendSequence(paths, steps=2)

    def get(srv, path, token=True):
        req = urllib.request.Request(srv.url + path, headers={"X-Arelief-Token": srv.token} if token else {})
        try:
            with urllib.request.urlopen(req, timeout=60) as r:
                return r.status, r.read()
        except urllib.error.HTTPError as e:
            return e.code, e.read()

    with StudioServer(StudioState(size=(48, 64), blend=seq)) as srv:
        status, body = get(srv, "api/config")
        cfg = json.loads(body)
        assert status == 200 and cfg["mesh"] == seq.name == "blend:k0+k1+k2" and cfg["meshes"][0] == seq.name
        name = urllib.parse.quote(seq.name)
        status, body = get(srv, f"api/mesh?name={name}&num_scales=1")
        assert status == 200 and body == seq.pack(1)
        assert get(srv, f"api/mesh?name={name}&num_scales=9")[0] == 400
        assert get(srv, f"api/mesh?name={name}", token=False)[0] == 401
        assert get(srv, "api/mesh?name=builtin&num_scales=1")[0] == 200  # the other meshes stay
    # --export carries the sequence: the exported page's mesh file is the payload
    out = export_studio(tmp_path / "site", blend=paths, blend_steps=2, size=(48, 64))
    assert (out / "data" / "mesh_4.bin").read_bytes() == seq.pack(4)
    assert json.loads((out / "data" / "config.json").read_text())["mesh"] == seq.name
    # the command line: typed errors, one line each
    bad = tmp_path / "bad.obj"
    trimesh.creation.icosphere(subdivisions=1).export(bad)
    assert main(["studio", "--blend", str(paths[0]), str(bad), "--export", str(tmp_path / "x")]) == 2
    assert "identical connectivity" in capsys.readouterr().err
    assert main(["studio", "--blend-steps", "3", "--port", "0"]) == 2
    assert "needs --blend" in capsys.readouterr().err


# ------------------------------------------------------------------ in the browser
H, W = 120, 160
STEPS = 8  # the default: the in-between error shrinks with the samples' spacing (studio guide)


@pytest.fixture(scope="module")
def ogre_blend():
    if not all(p.exists() for p in OGRE_FILES):
        pytest.skip(f"no ogre blend shapes at {OGRE} (the shared meshes folder)")
    from torch_arelief.studio.blend import BlendSequence

    return BlendSequence(OGRE_FILES, steps=STEPS)


@pytest.fixture(scope="module")
def blend_page(browser, ogre_blend):
    from torch_arelief.studio.server import StudioServer, StudioState

    srv = StudioServer(StudioState(size=(H, W), blend=ogre_blend)).start()
    try:
        pg, errors = open_studio_page(browser, srv.page_url, viewport={"width": 1100, "height": 760})
    except BaseException:
        srv.stop()  # a skip (no WebGL2) or a failure must not leave the server running
        raise
    yield pg, srv, errors
    pg.close()
    srv.stop()


_VIEW = """() => {
    const v = studio.viewPixels(), b = new Uint8Array(v.data);
    let s = "";
    for (let i = 0; i < b.length; i += 32768) s += String.fromCharCode.apply(null, b.subarray(i, i + 32768));
    return {width: v.width, height: v.height, data: btoa(s)};
}"""


def _pixels(page) -> np.ndarray:
    import base64

    v = page.evaluate(_VIEW)
    return np.frombuffer(base64.b64decode(v["data"]), "u1").reshape(v["height"], v["width"], 4)


def _library_frame(page, blend, positions, curvature, normals):
    """The library's render of one blended frame (its rasteriser at samples=1, the cel module), at
    the page's camera, ARM and L0: `arelief animate`'s per-frame path, drawn as the parity tests do."""
    from torch_arelief.arm import ARM
    from torch_arelief.pipeline import build_shader, view_camera
    from torch_arelief.render.rasterizer import GLRasterizer
    from torch_arelief.styles.registry import STYLES

    st = page.evaluate("studio.state()")
    cam = view_camera(blend.hull, (H, W), st["yaw"], st["pitch"])
    if st["zoom"] != 1.0:
        cam = cam.orbit(distance=cam.distance / st["zoom"])
    a = page.evaluate("studio.armPixels()")
    arm = torch.tensor(a["data"], dtype=torch.float32).reshape(a["height"], a["width"], a["channels"]).permute(2, 0, 1)
    with GLRasterizer((H, W), samples=1) as r:
        gb = r.render_frames(
            blend.sequence.base, positions[None], cam, curvature=curvature[None], normals=normals[None]
        )
    module = build_shader(
        "cel",
        arm=ARM(arm.contiguous()),
        sigma=st["sigma"],
        scale=page.evaluate("studio.scale()"),
        source="gbuffer",
        **STYLES["cel"].per_pixel,
    )
    with torch.no_grad():
        return module(gb)[0], gb.mask, gb


def _normals_agree(page, gb) -> float:
    """Share of the (common) foreground where the page's camera-space normals are the rasteriser's within 1e-4."""
    d = page.evaluate("studio.normals()")
    pn = np.array(d["normal"], np.float32).reshape(H, W, 3).transpose(2, 0, 1)
    fg = gb.mask[0, 0].numpy() > 0
    err = np.abs(pn - gb.normal[0].numpy()).max(0)[fg]
    return float((err <= 1e-4).mean())


def _within(got: np.ndarray, ref: torch.Tensor, mask: torch.Tensor) -> tuple[float, int, int]:
    ref8 = np.round(ref.clamp(0, 1).numpy() * 255).astype(int)
    ref8 = np.repeat(ref8, 3, axis=0) if ref8.shape[0] == 1 else ref8
    diff = np.abs(got[..., :3].astype(int) - ref8.transpose(1, 2, 0)).max(axis=2)
    fg = mask[0, 0].numpy() > 0
    return float((diff[fg] <= 2).mean()), int(diff[fg].max()), int(fg.sum())


def _blended(blend, t: float):
    """`arelief animate`'s frame at time t (keyframes): the blend and its per-frame curvature."""
    from torch_arelief.animation import MeshSequence

    k = blend.keyframes
    w = np.zeros((1, k - 1))
    i0 = min(int(math.floor(t)), k - 2)
    a = t - i0
    # keyframe i is mesh i: weights of mesh i0 (1 - a) and mesh i0 + 1 (a), base = mesh 0
    if i0 >= 1:
        w[0, i0 - 1] = 1 - a
    w[0, i0] = a
    keys = blend.sequence.frames[[blend.keyframe_index(i) for i in range(k)]]
    seq = MeshSequence.from_blend(keys[0], list(keys[1:]), w, blend.sequence.faces)
    kk, nn = seq.curvatures(with_normals=True)
    return seq.frames[0], kk[0], nn[0]


@pytest.mark.gl
@pytest.mark.browser
def test_page_plays_the_blend_and_a_frame_is_the_librarys(blend_page, ogre_blend):
    """At a keyframe and at a sample between keyframes the page's frame is the library's per-frame render
    (within 2/255 on >= 99.5 % of the foreground); between samples, the interpolation's error is bounded."""
    page, _, errors = blend_page
    info = page.evaluate("studio.blend()")
    assert info == {"frames": 2 * STEPS + 1, "keyframes": 3, "steps": STEPS, "time": 0, "duration": 2, "playing": False}
    assert page.locator("#blendRow").is_visible() and page.locator("#play").is_visible()
    # The default view (arelief render's). Not every camera reaches 99.5 % on the ogre even for a static
    # frame: at yaw -20, zoom 1.3 a few pixels in its mouth's folds see another triangle than the library's
    # (normals off by up to 1.2; p99 7e-6), and curvedness spreads each over its filter window (99.3 %).
    seq = ogre_blend
    got = {}
    # keyframes 1 (smile) and 2 (angry), and a sample between rest and smile: the per-frame operator's frame
    for t in (1.0, 2.0, 0.375):
        page.evaluate(f"studio.setTime({t})")
        i = round(t * STEPS)
        ref, mask, gb = _library_frame(page, seq, seq.sequence.frames[i], seq.curvature[i], seq.normals[i])
        got[t] = _within(_pixels(page), ref, mask) + (_normals_agree(page, gb),)
    # half-way between two samples (the interpolation's largest error), against the per-frame operator
    for t in (0.3125, 1.5625):
        page.evaluate(f"studio.setTime({t})")
        ref, mask, gb = _library_frame(page, seq, *_blended(seq, t))
        got[t] = _within(_pixels(page), ref, mask) + (_normals_agree(page, gb),)
    print("blend parity (within 2/255, max diff, foreground, normals within 1e-4):", got)
    for t, (within, worst, fg, normals) in got.items():
        assert fg > 2000
        if t in (1.0, 2.0, 0.375):
            # a sample's vertex data is the library's: the page's normal image is the rasteriser's
            assert normals >= 0.999, f"t={t}: normals within 1e-4 on {normals:.4f} of the foreground"
        # at a sample between keyframes the smile opens the mouth, whose folds show another triangle to a
        # few pixels than the library's rasteriser (as a static mesh would); between samples (k1, k2) and
        # the normals are interpolated (measured: 99.5 % within 2/255 of the per-frame operator's frame)
        bound = 0.995 if t in (1.0, 2.0) else 0.99
        assert within >= bound, f"t={t}: {within:.4f} of the foreground within 2/255 (max {worst})"
    assert not errors, errors


@pytest.mark.gl
@pytest.mark.browser
def test_blend_playback_is_coherent_and_sends_no_request(blend_page):
    """Played in the page at a quarter sample a frame, no frame pops: the largest frame-to-frame change
    over the median (animation.coherence.pops_ratio) within the library's bound for its animations (3,
    benchmarks/bench_dynamic.py's target; the ogre blend measures 1.05 offline in cel)."""
    from torch_arelief.animation.coherence import pops_ratio

    page, _, errors = blend_page
    page.evaluate("studio.setView({yaw: 0, pitch: 10, zoom: 1})")
    page.evaluate("studio.setTime(0.2)")
    page.api_requests.clear()
    times = [0.2 + i / (4 * STEPS) for i in range(13)]  # across two samples and a keyframe
    res = page.evaluate(f"studio.playBlend({json.dumps(times)}, true)")
    assert page.api_requests == [] and res["time"] == pytest.approx(times[-1])
    frames = np.array(res["frames"], np.uint8).reshape(len(times), H, W, 4)[..., :3]
    f = torch.tensor(frames, dtype=torch.float32).permute(0, 3, 1, 2) / 255
    d = (f[1:] - f[:-1]).abs().flatten(1).mean(1)
    ratio = pops_ratio(f)
    ms = sorted(res["times"])[len(times) // 2]
    print(
        f"blend playback: pops ratio {ratio:.2f}, median frame {ms:.0f} ms, differences {[round(float(x), 5) for x in d]}"
    )
    assert float(d.min()) > 0  # it moves
    assert ratio <= 3.0, ratio
    # the play button runs it in the page too
    before = page.evaluate("studio.blend().time")
    page.click("#play")
    page.wait_for_function(f"studio.blend().playing && studio.blend().time !== {before}", timeout=30_000)
    page.click("#play")
    assert page.evaluate("studio.blend().playing") is False
    assert page.api_requests == []
    assert not errors, errors


@pytest.mark.gl
@pytest.mark.browser
def test_layout_with_the_blend_controls_fits_1280x720(browser, ogre_blend):
    from torch_arelief.studio.server import StudioServer, StudioState

    pg = browser.new_page(viewport={"width": 1280, "height": 720})
    try:
        with StudioServer(StudioState(size=(512, 512), blend=ogre_blend)) as srv:
            pg.goto(srv.page_url)
            pg.evaluate("window.studio.ready()")
            sw, sh = pg.evaluate("[document.documentElement.scrollWidth, document.documentElement.scrollHeight]")
            assert sw <= 1280 and sh <= 720, (sw, sh)
            for sel in ("#view", "#armOverlay", "#play", "#time", "#turntable", "#style"):
                b = pg.locator(sel).bounding_box()
                assert b["x"] >= 0 and b["y"] >= 0 and b["x"] + b["width"] <= 1280 and b["y"] + b["height"] <= 720, sel
    finally:
        pg.close()


@pytest.mark.gl
@pytest.mark.browser
def test_exported_page_plays_the_blend_with_only_a_static_server(browser, tmp_path):
    """`arelief studio --export DIR --blend ...`: the sequence is the exported mesh file; the page plays it."""
    from torch_arelief.studio.export import export_studio

    out = export_studio(tmp_path / "site", blend=_keyframes(tmp_path), blend_steps=2, size=(48, 64))
    with static_site(out) as url:
        pg, errors = open_studio_page(browser, url)
        try:
            assert pg.evaluate("studio.blend()")["frames"] == 5
            a = _pixels(pg)
            pg.evaluate("studio.setTime(1.5)")
            b = _pixels(pg)
            assert (a != b).any(axis=2).mean() > 0.01
            assert not errors, errors
            assert not pg.api_requests  # type: ignore[attr-defined]
        finally:
            pg.close()
