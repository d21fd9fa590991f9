"""The studio's server without a browser: framing, mesh containment, bad requests, binding, signals."""

from __future__ import annotations

import json
import math
import os
import re
import signal
import socket
import struct
import subprocess
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import torch

from torch_arelief.studio.views import (
    BUILTIN,
    MAX_UPLOAD_BYTES,
    MeshLibrary,
    RequestError,
    ViewParams,
    decode_texture,
    encode_texture,
    frame,
    unframe,
)

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------ framing
def test_frame_round_trip_and_alignment():
    payload = np.arange(10, dtype="<f4").tobytes()
    for header in ({}, {"a": 1}, {"name": "x" * 13}):
        body = frame(header, payload)
        h, p = unframe(body)
        assert h == header and bytes(p) == payload
        assert (len(body) - len(payload)) % 8 == 0  # the payload starts 8-aligned (float views need it)


@pytest.mark.parametrize(
    "body",
    [b"", b"\x01\x00", struct.pack("<I", 100) + b"{}", struct.pack("<I", 2) + b"[]", struct.pack("<I", 3) + b"{x}"],
)
def test_unframe_rejects_malformed(body):
    with pytest.raises(RequestError) as e:
        unframe(body)
    assert e.value.status == 400


def test_texture_round_trip_and_validation():
    tex = torch.rand(3, 5, 7)
    h, p = unframe(encode_texture(tex))
    assert torch.equal(decode_texture(h, p), tex)
    bad = [
        ({"channels": 2, "height": 5, "width": 7}, np.zeros(70, "<f4")),
        ({"channels": 1, "height": 5, "width": 7}, np.zeros(34, "<f4")),
        ({"channels": 1, "height": 1, "width": 7}, np.zeros(7, "<f4")),
        ({"channels": 1, "height": 4096, "width": 2}, np.zeros(8192, "<f4")),
        ({"channels": 1, "height": 2, "width": 2}, np.array([0, 0.5, math.nan, 1], "<f4")),
        ({"channels": 1, "height": 2, "width": 2}, np.array([0, 0.5, 1.5, 1], "<f4")),
        ({"channels": True, "height": 2, "width": 2}, np.zeros(4, "<f4")),
    ]
    for header, data in bad:
        with pytest.raises(RequestError):
            decode_texture(*unframe(frame(header, data.tobytes())))


# ------------------------------------------------------------------ meshes
@pytest.fixture
def mesh_folder(tmp_path):
    import trimesh

    inside = tmp_path / "meshes"
    (inside / "sub").mkdir(parents=True)
    sphere = trimesh.creation.icosphere(subdivisions=1)
    sphere.export(inside / "ball.obj")
    sphere.export(inside / "sub" / "ball2.ply")
    (inside / "notes.txt").write_text("not a mesh")
    outside = tmp_path / "secret.obj"
    sphere.export(outside)
    (inside / "link.obj").symlink_to(outside)
    return inside, outside


def test_mesh_library_lists_and_reads_only_inside_the_folder(mesh_folder):
    inside, outside = mesh_folder
    lib = MeshLibrary(folder=inside)
    assert lib.names() == [BUILTIN, "ball.obj", "sub/ball2.ply"]  # no link out, no .txt
    assert lib.resolve("ball.obj") == (inside / "ball.obj").resolve()
    assert lib.resolve(BUILTIN) is None
    assert lib.load("sub/ball2.ply").num_vertices == 42
    for name, status in [
        ("../secret.obj", 400),
        ("sub/../../secret.obj", 400),
        (str(outside), 400),
        ("/etc/passwd", 400),
        ("C:\\x.obj", 400),
        ("link.obj", 400),
        ("missing.obj", 404),
        ("notes.txt", 404),
        ("", 400),
        (3, 400),
        ("a\0b", 400),
    ]:
        with pytest.raises(RequestError) as e:
            lib.resolve(name)
        assert e.value.status == status, name


def test_mesh_library_without_a_folder(tmp_path):
    lib = MeshLibrary()
    assert lib.names() == [BUILTIN] and lib.default == BUILTIN
    with pytest.raises(RequestError) as e:
        lib.resolve("bunny.obj")
    assert e.value.status == 404
    with pytest.raises(Exception):
        MeshLibrary(folder=tmp_path / "nope")


def test_view_params_validation():
    p = ViewParams.from_json({"width": 64, "height": 48, "yaw": 10, "style": "xtoon"})
    assert (p.width, p.height, p.yaw, p.style) == (64, 48, 10.0, "xtoon")
    for bad in [
        [],
        {"style": "oil"},
        {"width": 4},
        {"width": 1.5},
        {"sigma": float("nan")},
        {"pitch": 95},
        {"light": [0, 0, 0]},
        {"light": [1, 2]},
        {"scale": -1},
        {"zoom": "big"},
        {"colour": 1},
        {"num_scales": 9},
        {"yaw": True},
    ]:
        with pytest.raises(RequestError):
            ViewParams.from_json(bad)


# ------------------------------------------------------------------ HTTP
@pytest.fixture(scope="module")
def server():
    from torch_arelief.studio.server import StudioServer, StudioState

    srv = StudioServer(StudioState(size=(48, 64))).start()
    _TOKENS[srv.url] = srv.token
    yield srv
    srv.stop()


#: The per-launch token of each server a test started, by base URL: _request sends it.
_TOKENS: dict[str, str] = {}


def _request(url, data=None, method=None, headers=None, token=True):
    headers = dict(headers or {})
    base = next((b for b in _TOKENS if url.startswith(b)), None)
    if token and base is not None:
        headers.setdefault("X-Arelief-Token", _TOKENS[base])
    req = urllib.request.Request(
        url, data=data, method=method or ("POST" if data is not None else "GET"), headers=headers
    )
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return r.status, r.read(), r.headers.get("Content-Type", "")
    except urllib.error.HTTPError as e:
        return e.code, e.read(), e.headers.get("Content-Type", "")


def _session(server):
    status, body, _ = _request(server.url + "api/session", b"{}")
    assert status == 200
    return json.loads(body)["id"]


def test_mesh_message_is_the_mesh_with_its_curvature(server):
    """/api/mesh: what the page rasterises itself - the mesh's arrays, its curvature and smoothed
    normals exactly as the library computes them, the bounding sphere Camera.fit frames."""
    from torch_arelief.geometry.curvature import planar_threshold, principal_curvatures
    from torch_arelief.geometry.smoothing import smoothed_normals
    from torch_arelief.render.camera import Camera

    status, body, ctype = _request(server.url + "api/mesh?name=builtin&num_scales=2")
    assert status == 200 and ctype == "application/octet-stream"
    header, payload = unframe(body)
    mesh = server.state.library.load("builtin")
    V, F = mesh.num_vertices, len(mesh.faces)
    assert (header["vertices"], header["faces"], header["smoothed_channels"]) == (V, F, 9)
    assert len(payload) == 4 * (V * (3 + 3 + 2 + 9) + 3 * F)
    f32 = np.frombuffer(payload, "<f4", count=V * 17)
    pos, nrm, k, sn = np.split(f32, np.cumsum([3 * V, 3 * V, 2 * V]))
    np.testing.assert_array_equal(pos.reshape(V, 3), mesh.vertices.astype(np.float32))
    np.testing.assert_array_equal(nrm.reshape(V, 3), np.asarray(mesh.vertex_normals, np.float32))
    kk = principal_curvatures(mesh)
    np.testing.assert_array_equal(k.reshape(V, 2), np.stack([kk.k1, kk.k2], 1).astype(np.float32))
    np.testing.assert_array_equal(sn.reshape(V, 9), smoothed_normals(mesh, 2).astype(np.float32))
    faces = np.frombuffer(payload, "<u4", offset=4 * V * 17).reshape(F, 3)
    np.testing.assert_array_equal(faces, mesh.faces)
    assert header["planar_threshold"] == pytest.approx(planar_threshold(mesh))
    # the page's camera fits this sphere: Camera.fit's distance from it
    cam = Camera.fit(mesh)
    r = header["radius"] * 1.05
    assert float(np.linalg.norm(cam.eye - np.array(header["center"]))) == pytest.approx(r / math.sin(math.radians(20)))


@pytest.mark.parametrize(
    "query, status",
    [
        ("name=builtin&num_scales=9", 400),
        ("name=builtin&num_scales=x", 400),
        ("name=../../etc/passwd", 400),
        ("name=/etc/passwd", 400),
        ("name=nope.obj", 404),
    ],
)
def test_mesh_request_errors(server, query, status):
    got, body, _ = _request(server.url + "api/mesh?" + query)
    assert got == status and "error" in json.loads(body)


def test_mesh_request_needs_the_token(server):
    assert _request(server.url + "api/mesh?name=builtin", token=False)[0] == 401


@pytest.mark.gl
def test_view_is_compact_float16(server):
    sid = _session(server)
    status, body, ctype = _request(
        server.url + "api/view", json.dumps({"session": sid, "width": 64, "height": 48}).encode()
    )
    assert status == 200 and ctype == "application/octet-stream"
    header, payload = unframe(body)
    assert header["dtype"] == "float16" and (header["width"], header["height"]) == (64, 48)
    assert len(payload) == 2 * 48 * 64 * 4 * 2  # two RGBA16F images, nothing else
    data = np.frombuffer(payload, "<f2").reshape(2, 48, 64, 4).astype(np.float32)
    view = server.state.sessions[sid].view
    np.testing.assert_allclose(data[0, ..., :2], view.s[0].permute(1, 2, 0).numpy(), atol=1e-3)
    np.testing.assert_array_equal(data[0, ..., 2], view.gbuffer.mask[0, 0].numpy())
    np.testing.assert_allclose(data[1, ..., :3], view.gbuffer.normal[0].permute(1, 2, 0).numpy(), atol=1e-3)
    assert header["foreground"] > 500


BAD_REQUESTS = [
    ("malformed JSON", "api/view", b'{"session": ', 400),
    ("JSON array", "api/view", b"[1, 2]", 400),
    ("NaN", "api/view", b'{"session": "SID", "sigma": NaN}', 400),
    ("unknown style", "api/view", b'{"session": "SID", "style": "oil"}', 400),
    ("unknown field", "api/view", b'{"session": "SID", "colour": 1}', 400),
    ("size too large", "api/view", b'{"session": "SID", "width": 100000}', 400),
    ("dotdot mesh", "api/view", b'{"session": "SID", "mesh": "../../etc/passwd"}', 400),
    ("absolute mesh", "api/view", b'{"session": "SID", "mesh": "/etc/passwd"}', 400),
    ("unknown session", "api/view", b'{"session": "nope"}', 404),
    ("ARM wrong size", "api/arm/save", frame({"channels": 1, "height": 4, "width": 4}, b"\0" * 60), 400),
    ("ARM channels", "api/arm/save", frame({"channels": 2, "height": 2, "width": 2}, b"\0" * 32), 400),
    (
        "ARM NaN",
        "api/arm/save",
        frame({"channels": 1, "height": 2, "width": 2}, np.array([0, 1, math.nan, 0], "<f4").tobytes()),
        400,
    ),
    (
        "ARM range",
        "api/arm/save",
        frame({"channels": 1, "height": 2, "width": 2}, np.array([0, 1, 2, 0], "<f4").tobytes()),
        400,
    ),
    ("ARM not framed", "api/arm/save", b"\x01", 400),
    ("not a PNG", "api/arm/load", b"GIF89a....", 415),
    ("corrupt PNG", "api/arm/load", b"\x89PNG\r\n\x1a\n" + b"\0" * 40, 400),
    (
        "ONNX unknown style",
        "api/export/onnx",
        frame({"style": "oil", "channels": 1, "height": 2, "width": 2}, b"\0" * 16),
        400,
    ),
    (
        "ONNX colour ARM for xtoon",
        "api/export/onnx",
        frame({"style": "xtoon", "channels": 3, "height": 2, "width": 2}, b"\0" * 48),
        400,
    ),
]


@pytest.mark.gl
@pytest.mark.parametrize("what,path,body,status", BAD_REQUESTS, ids=[b[0] for b in BAD_REQUESTS])
def test_bad_requests_get_4xx_with_a_message_and_the_server_keeps_serving(server, what, path, body, status):
    sid = _session(server)
    body = body.replace(b"SID", sid.encode()) if isinstance(body, bytes) and path == "api/view" else body
    got, answer, ctype = _request(server.url + path, body)
    assert got == status, (what, answer)
    assert ctype.startswith("application/json")
    assert len(json.loads(answer)["error"]) > 10
    ok, data, _ = _request(server.url + "api/view", json.dumps({"session": sid, "width": 32, "height": 32}).encode())
    assert ok == 200 and unframe(data)[0]["width"] == 32


@pytest.mark.gl
def test_foreign_host_headers_are_refused(server):
    got, _, _ = _request(server.url + "api/config", headers={"Host": "evil.example"})
    assert got == 400
    got, _, _ = _request(server.url + "api/config", headers={"Host": f"localhost:{server.port}"})
    assert got == 200


@pytest.mark.gl
def test_bad_get_requests(server):
    for path, status in [
        ("api/arm/preset?name=oil", 400),
        ("api/arm/preset?name=relief&size=1", 400),
        ("api/arm/preset?name=relief&size=big", 400),
        ("api/toon?name=oil", 400),
        ("api/nothing", 404),
        ("static/../../../etc/passwd", 404),
    ]:
        got, answer, _ = _request(server.url + path)
        assert got == status, (path, answer)
    got, _, _ = _request(server.url + "api/config", b"{}")  # wrong method
    assert got == 405
    got, body, _ = _request(server.url + "api/config")
    assert got == 200 and "cel" in json.loads(body)["styles"]


def _post_large(url: str, path: str, size: int, chunked: bool, token: str | None = None) -> tuple[int, bytes]:
    """POST ``size`` bytes; the server may answer 413 and close before the body is sent."""
    import http.client
    from urllib.parse import urlparse

    u = urlparse(url)
    conn = http.client.HTTPConnection(u.hostname, u.port, timeout=60)
    try:
        conn.putrequest("POST", "/" + path)
        if token:
            conn.putheader("X-Arelief-Token", token)
        if chunked:
            conn.putheader("Transfer-Encoding", "chunked")
        else:
            conn.putheader("Content-Length", str(size))
        conn.endheaders()
        chunk = b" " * 2**20
        try:
            sent = 0
            while sent < size:
                part = chunk[: size - sent]
                conn.send(b"%x\r\n%s\r\n" % (len(part), part) if chunked else part)
                sent += len(part)
            if chunked:
                conn.send(b"0\r\n\r\n")
        except OSError:
            pass  # the server stopped reading: it has answered already
        r = conn.getresponse()
        return r.status, r.read()
    finally:
        conn.close()


@pytest.mark.gl
def test_oversized_uploads_get_413(server):
    from torch_arelief.studio.server import MAX_JSON_BYTES

    sid = _session(server)
    for path, limit in (
        ("api/view", MAX_JSON_BYTES),
        ("api/session", MAX_JSON_BYTES),
        ("api/arm/load", MAX_UPLOAD_BYTES),
        ("api/arm/save", MAX_UPLOAD_BYTES),
    ):
        for chunked in (False, True):
            got, answer = _post_large(server.url, path, limit + 1, chunked, server.token)
            assert got == 413 and str(limit) in json.loads(answer)["error"], (path, chunked)
    ok, _, _ = _request(server.url + "api/view", json.dumps({"session": sid, "width": 16, "height": 16}).encode())
    assert ok == 200


@pytest.mark.gl
def test_arm_png_round_trip_through_the_server(server, tmp_path):
    from torch_arelief.arm import ARM

    arm = ARM.preset("convexity", size=16)
    status, png, ctype = _request(server.url + "api/arm/save", encode_texture(arm.texture))
    assert status == 200 and ctype == "image/png"
    (tmp_path / "a.png").write_bytes(png)
    assert torch.equal(ARM.load(tmp_path / "a.png").texture, (arm.texture * 255).round() / 255)
    status, body, _ = _request(server.url + "api/arm/load", png, headers={"Content-Type": "image/png"})
    assert status == 200
    assert torch.equal(decode_texture(*unframe(body)), ARM.load(tmp_path / "a.png").texture)


def test_sessions_are_bounded(monkeypatch):
    from torch_arelief.studio import server as srv

    monkeypatch.setattr(srv, "MAX_SESSIONS", 3)
    state = srv.StudioState(size=(16, 16))
    try:
        ids = [state.new_session().id for _ in range(5)]
        assert list(state.sessions) == ids[2:]
        with pytest.raises(RequestError):
            state.session(ids[0])
    finally:
        state.close()


# ------------------------------------------------------------------ binding and the command
def test_default_bind_is_loopback():
    from torch_arelief.cli import build_parser
    from torch_arelief.studio.server import StudioServer, StudioState, is_loopback

    args = build_parser().parse_args(["studio"])
    assert args.host == "127.0.0.1" and not args.browser
    srv = StudioServer(StudioState(size=(16, 16)), port=0)
    try:
        host, port = srv.socket.getsockname()[:2]
        assert host == "127.0.0.1" and port > 0 and srv.url == f"http://127.0.0.1:{port}/"
    finally:
        srv.socket.close()
        srv.state.close()
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.2") and not is_loopback("example.org")


def test_another_host_warns(monkeypatch, capsys):
    from torch_arelief import cli
    from torch_arelief.studio import server as srv

    calls = {}

    class FakeServer:  # binding 0.0.0.0 for real is not something a test should do
        def __init__(self, state, host, port, **kw):
            calls["host"] = host
            state.close()

        def run(self):
            calls["ran"] = True

    monkeypatch.setattr(srv, "StudioServer", FakeServer)
    assert cli.main(["studio", "--host", "0.0.0.0", "--port", "0"]) == 0
    assert calls == {"host": "0.0.0.0", "ran": True}
    assert "warning" in capsys.readouterr().err
    assert cli.main(["studio", "--port", "0"]) == 0
    assert "warning" not in capsys.readouterr().err
    assert cli.main(["studio", "--port", "70000"]) == 2


def _start_cli(mesh, *extra):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "torch_arelief.cli",
            "studio",
            str(mesh),
            "--port",
            "0",
            "--size",
            "32x24",
            "--log-level",
            "info",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


@pytest.mark.gl
def test_cli_prints_the_url_and_stops_cleanly_on_sigint_and_sigterm(tmp_path):
    import trimesh

    mesh = tmp_path / "ball.obj"  # small: its curvature is instant
    trimesh.creation.icosphere(subdivisions=2).export(mesh)
    procs = {sig: _start_cli(mesh) for sig in (signal.SIGINT, signal.SIGTERM)}  # both at once: imports are slow
    try:
        for sig, proc in procs.items():
            line = proc.stdout.readline()
            m = re.fullmatch(r"http://127\.0\.0\.1:(\d+)/\?token=([A-Za-z0-9_-]{20,})\n", line)
            assert m, line
            url = line.strip().split("?")[0]
            _TOKENS[url] = m.group(2)
            status, body, _ = _request(url + "api/session", b"{}")
            sid = json.loads(body)["id"]
            status, _, _ = _request(url + "api/view", json.dumps({"session": sid, "width": 32, "height": 24}).encode())
            assert status == 200  # a GL context now exists in the server
            proc.send_signal(sig)
            rc = proc.wait(timeout=60)
            out, err = proc.communicate(timeout=10)
            assert rc == 0, (sig, rc, err)
            assert "released the GL context" in err
            assert "Traceback" not in err
            with pytest.raises(OSError):
                socket.create_connection(("127.0.0.1", int(m.group(1))), timeout=2).close()
            assert out.strip() == ""  # the URL was the one line on stdout
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def test_importing_the_studio_and_the_cli_stays_light():
    code = (
        "import sys, torch_arelief, torch_arelief.studio, torch_arelief.cli; torch_arelief.cli.build_parser(); "
        "heavy = [m for m in ('starlette', 'uvicorn', 'playwright', 'moderngl') if m in sys.modules]; "
        "assert not heavy, heavy"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-c", code], check=True, env=env, cwd=ROOT, timeout=120)


def test_studio_help_lists_the_options(capsys):
    from torch_arelief.cli import main

    with pytest.raises(SystemExit):
        main(["studio", "--help"])
    out = capsys.readouterr().out
    for opt in ("--port", "--host", "--arm", "--style", "--size", "--meshes", "--no-browser", "--browser"):
        assert opt in out


@pytest.mark.parametrize("style", ["cel", "descriptor", "lambert", "xtoon", "counter", "exaggerated"])
def test_export_module_matches_the_page_controls(style):
    from torch_arelief.studio.server import _style_module

    channels = 3 if style == "descriptor" else 1
    tex = torch.rand(channels, 8, 8)
    header = {
        "style": style,
        "sigma": 3.0,
        "scale": 0.2,
        "light": [0.0, 0.0, 2.0],
        "contrast": 5.0,
        "num_scales": 2,
        "toon": "smooth",
        "temperature": 0.1 if style == "counter" else None,
    }
    m = _style_module(header, tex)
    assert m.style_name == ("cel" if style == "descriptor" else style)
    if style != "lambert":
        assert torch.equal(m.arm.texture, tex)
    if style not in ("cel", "descriptor"):
        assert torch.allclose(m.light.flatten(), torch.tensor([0.0, 0.0, 1.0]))
    if style == "exaggerated":
        assert m.num_scales == 2 and m.contrast == 5.0 and m.source == "gbuffer"
    if style == "counter":
        assert m.temperature == 0.1


def test_starting_arm_from_a_preset_or_a_png(tmp_path, capsys):
    from torch_arelief.arm import ARM
    from torch_arelief.cli import main
    from torch_arelief.studio.server import StudioState

    st = StudioState(arm="features", size=(16, 16))
    assert torch.equal(st.arm.texture, ARM.preset("features").texture)
    st.close()
    ARM.preset("colorcode", size=8).save(tmp_path / "c.png")
    st = StudioState(arm=str(tmp_path / "c.png"), style="descriptor", size=(16, 16))
    assert st.arm.texture.shape == (3, 8, 8)
    st.close()
    assert main(["studio", "--arm", "no-such-preset", "--port", "0"]) == 2
    assert "no-such-preset" in capsys.readouterr().err
    assert main(["studio", "--meshes", str(tmp_path / "missing"), "--port", "0"]) == 2
