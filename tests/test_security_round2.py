"""Issue #30: security and reliability, round 2 (one test or more per class)."""

from __future__ import annotations

import os
import pickle
import subprocess
from pathlib import Path

import pytest
import torch

from torch_arelief.errors import CheckpointError


# ---------------------------------------------------------------- 1. checkpoints run no code
class _Payload:
    def __init__(self, target: str) -> None:
        self.target = target

    def __reduce__(self):  # type: ignore[override]
        return (Path.write_text, (Path(self.target), "pwned"))


def test_hostile_checkpoint_runs_nothing(tmp_path: Path) -> None:
    from torch_arelief.train.checkpoint import load_checkpoint

    target = tmp_path / "pwned.txt"
    ck = tmp_path / "checkpoint.pt"
    torch.save({"format": 1, "evil": _Payload(str(target))}, ck)
    with pytest.raises(CheckpointError, match="not a readable checkpoint"):
        load_checkpoint(ck)
    assert not target.exists()


def test_raw_pickle_checkpoint_runs_nothing(tmp_path: Path) -> None:
    from torch_arelief.train.checkpoint import load_checkpoint

    target = tmp_path / "pwned.txt"
    ck = tmp_path / "checkpoint.pt"
    ck.write_bytes(pickle.dumps(_Payload(str(target))))
    with pytest.raises(CheckpointError):
        load_checkpoint(ck)
    assert not target.exists()


def test_checkpoint_round_trips_rng_states(tmp_path: Path) -> None:
    import random

    import numpy as np

    from torch_arelief.train import loop
    from torch_arelief.train.checkpoint import load_checkpoint, save_checkpoint

    state = loop._rng_state()
    save_checkpoint(tmp_path / "c.pt", {"rng": [state], "step": 3}, {"a": 1})
    a = (torch.rand(1).item(), np.random.rand(), random.random())
    ck = load_checkpoint(tmp_path / "c.pt", {"a": 1})
    loop._set_rng_state(ck["rng"][0])
    assert (torch.rand(1).item(), np.random.rand(), random.random()) == a


# ---------------------------------------------------------------- 2. compressed mesh bombs
def _bomb_bytes(n: int = 4 << 20) -> bytes:
    return b"ply\nformat ascii 1.0\nelement vertex 3\n" + b"0" * n


@pytest.mark.parametrize("name", ["bomb.ply.bz2", "bomb.tar.gz", "bomb.zip", "bomb.obj.gz", "bomb.tar.bz2"])
def test_mesh_archives_are_refused(tmp_path: Path, name: str) -> None:
    import bz2
    import gzip
    import io
    import tarfile
    import zipfile

    from torch_arelief.errors import MeshError
    from torch_arelief.geometry.mesh import load_mesh

    p = tmp_path / name
    payload = _bomb_bytes()
    if name.endswith(".tar.gz") or name.endswith(".tar.bz2"):
        mode = "w:gz" if name.endswith("gz") else "w:bz2"
        with tarfile.open(p, mode) as tf:
            info = tarfile.TarInfo("bomb.ply")
            info.size = len(payload)
            tf.addfile(info, io.BytesIO(payload))
    elif name.endswith(".zip"):
        with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("bomb.ply", payload)
    elif name.endswith(".bz2"):
        p.write_bytes(bz2.compress(payload))
    else:
        p.write_bytes(gzip.compress(payload))
    assert p.stat().st_size < 64 << 10
    with pytest.raises(MeshError, match="compressed archive"):
        load_mesh(p)


def test_batch_folder_search_skips_archives(tmp_path: Path) -> None:
    import bz2

    from torch_arelief.batch.inputs import discover_meshes, mesh_extensions

    (tmp_path / "bomb.ply.bz2").write_bytes(bz2.compress(_bomb_bytes()))
    (tmp_path / "a.zip").write_bytes(b"PK")
    (tmp_path / "ok.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert not {"zip", "bz2", "tar.gz", "tar.bz2"} & set(mesh_extensions())
    tasks = discover_meshes([tmp_path])
    assert [Path(t.path).name for t in tasks] == ["ok.obj"]


# ---------------------------------------------------------------- Latin-1 PLY header, UTF-8 BOM OBJ
_TET_V = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)]
_TET_F = [(0, 2, 1), (0, 1, 3), (0, 3, 2), (1, 2, 3)]


@pytest.mark.parametrize("binary", [False, True])
def test_ply_with_latin1_comment_loads(tmp_path: Path, binary: bool) -> None:
    import struct

    from torch_arelief.geometry.mesh import load_mesh

    fmt = "binary_little_endian" if binary else "ascii"
    head = (
        f"ply\nformat {fmt} 1.0\ncomment caf\xe9 Ren\xe9\nelement vertex 4\nproperty float x\n"
        "property float y\nproperty float z\nelement face 4\nproperty list uchar int vertex_indices\n"
        "end_header\n"
    ).encode("latin-1")
    if binary:
        body = b"".join(struct.pack("<3f", *v) for v in _TET_V)
        body += b"".join(struct.pack("<B3i", 3, *f) for f in _TET_F)
    else:
        body = (
            "".join(f"{x} {y} {z}\n" for x, y, z in _TET_V) + "".join(f"3 {a} {b} {c}\n" for a, b, c in _TET_F)
        ).encode()
    p = tmp_path / "latin1.ply"
    p.write_bytes(head + body)
    m = load_mesh(p)
    assert m.num_vertices == 4 and m.num_faces == 4


def test_obj_with_utf8_bom_loads(tmp_path: Path) -> None:
    from torch_arelief.geometry.mesh import load_mesh

    text = "".join(f"v {x} {y} {z}\n" for x, y, z in _TET_V) + "".join(
        f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in _TET_F
    )
    p = tmp_path / "bom.obj"
    p.write_bytes(b"\xef\xbb\xbf" + text.encode())
    m = load_mesh(p)
    assert m.num_vertices == 4 and m.num_faces == 4


# ---------------------------------------------------------------- 4. PNG decompression bombs
def _png(path: Path, w: int, h: int, depth: int = 8, ctype: int = 0, idat: bytes | None = None) -> Path:
    import struct
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    if idat is None:  # a few rows only: a header-first check never gets to them
        idat = zlib.compress(b"\0" * (w + 1) * 4)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, ctype, 0, 0, 0))
        + chunk(b"IDAT", idat)
        + chunk(b"IEND", b"")
    )
    return path


def _zeros_png(path: Path, w: int, h: int) -> Path:
    import zlib

    co = zlib.compressobj(9)
    row = b"\0" * (w + 1)
    data = b"".join(co.compress(row) for _ in range(h)) + co.flush()
    return _png(path, w, h, idat=data)


@pytest.mark.parametrize("side", [16000, 5000])
def test_image_bombs_are_refused_from_the_header(tmp_path: Path, side: int) -> None:
    from torch_arelief.errors import ARMError, ParameterError
    from torch_arelief.image.io import read_image_array
    from torch_arelief.imageio import load_image

    p = _png(tmp_path / "bomb.png", side, side)
    with pytest.raises(ARMError, match="at most"):
        load_image(p)
    with pytest.raises(ParameterError, match="at most"):
        read_image_array(p)
    p16 = _png(tmp_path / "bomb16.png", side, side, depth=16)
    with pytest.raises(ParameterError, match="at most"):
        read_image_array(p16)


def test_arm_load_refuses_more_than_max_arm_size_before_decoding(tmp_path: Path) -> None:
    from torch_arelief.arm import ARM
    from torch_arelief.errors import ARMError

    p = _zeros_png(tmp_path / "big.png", 3000, 3000)
    assert p.stat().st_size < 64 << 10
    with pytest.raises(ARMError, match="2048"):
        ARM.load(p)


def test_pil_limit_follows_the_library() -> None:
    from PIL import Image

    import torch_arelief.imageio  # noqa: F401
    from torch_arelief.checks import MAX_IMAGE_PIXELS

    assert Image.MAX_IMAGE_PIXELS == MAX_IMAGE_PIXELS


def _cli(*args: str, cwd: Path | None = None, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    import subprocess
    import sys

    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    return subprocess.run(
        [sys.executable, "-m", "torch_arelief.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=env,
        cwd=cwd,
    )


def test_cli_image_bombs_exit_2_with_one_line(tmp_path: Path) -> None:
    bomb = _png(tmp_path / "bomb.png", 16000, 16000)
    mesh = Path("/work/shared/meshes/spot.obj")
    runs = [
        ("render", "--normal-map", str(bomb), "-o", str(tmp_path / "a.png")),
        ("fit-arm", "/work/shared/meshes/spot.obj", "--target", str(bomb), "-o", str(tmp_path / "b.png")),
    ]
    if mesh.is_file():
        runs.append(("render", str(mesh), "--arm", str(bomb), "--size", "32x32", "-o", str(tmp_path / "c.png")))
    for argv in runs:
        r = _cli(*argv)
        assert r.returncode == 2, (argv, r.stderr[-2000:])
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "at most" in r.stderr


# ---------------------------------------------------------------- 3. the studio: token, Origin, Host, limits
def _http(
    url: str, data: bytes | None = None, headers: dict[str, str] | None = None, method: str | None = None
) -> tuple[int, bytes, dict[str, str]]:
    import urllib.error
    import urllib.request

    req = urllib.request.Request(
        url, data=data, method=method or ("POST" if data is not None else "GET"), headers=headers or {}
    )
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return r.status, r.read(), dict(r.headers)
    except urllib.error.HTTPError as e:
        return e.code, e.read(), dict(e.headers)


@pytest.fixture(scope="module")
def studio():
    pytest.importorskip("uvicorn")
    from torch_arelief.studio.server import StudioServer, StudioState

    srv = StudioServer(StudioState(size=(32, 32))).start()
    yield srv
    srv.stop()


def test_studio_requires_its_token(studio) -> None:
    import json

    assert studio.page_url == f"{studio.url}?token={studio.token}" and len(studio.token) >= 24
    for path in ("api/config", "api/arm/preset?name=relief&size=8", "api/meshes"):
        assert _http(studio.url + path)[0] == 401, path
        assert _http(studio.url + path, headers={"X-Arelief-Token": "wrong"})[0] == 403, path
        assert _http(studio.url + path, headers={"X-Arelief-Token": studio.token})[0] == 200, path
    assert _http(studio.url + "api/session", b"{}")[0] == 401
    assert _http(studio.url)[0] == 401  # the page too, without the token
    status, _, headers = _http(studio.page_url)
    assert status == 200
    cookie = headers["set-cookie"] if "set-cookie" in headers else headers["Set-Cookie"]
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie
    pair = cookie.split(";")[0]
    status, body, _ = _http(studio.url + "api/session", b"{}", {"Cookie": pair})
    assert status == 200 and json.loads(body)["id"]


@pytest.mark.parametrize("path", ["api/session", "api/arm/save", "api/export/onnx", "api/view"])
def test_studio_refuses_cross_origin_text_plain_posts(studio, path: str) -> None:
    evil = {"Origin": "http://evil.example", "Content-Type": "text/plain"}
    status, _, _ = _http(studio.url + path, b"{}", evil)
    assert status == 403
    # Even a page that somehow had the cookie gets nothing cross-origin.
    status, _, _ = _http(studio.url + path, b"{}", dict(evil, **{"X-Arelief-Token": studio.token}))
    assert status == 403
    status, _, _ = _http(studio.url + path, b"{}", {"Origin": "null", "X-Arelief-Token": studio.token})
    assert status == 403
    status, _, _ = _http(
        studio.url + "api/arm/preset?name=relief",
        headers={"Sec-Fetch-Site": "cross-site", "X-Arelief-Token": studio.token},
    )
    assert status == 403


def test_studio_same_origin_requests_pass(studio) -> None:
    from urllib.parse import urlparse

    u = urlparse(studio.url)
    status, _, _ = _http(
        studio.url + "api/session",
        b"{}",
        {"Origin": f"http://{u.netloc}", "X-Arelief-Token": studio.token, "Sec-Fetch-Site": "same-origin"},
    )
    assert status == 200


@pytest.mark.parametrize(
    "body",
    [
        b"[" * 100_000 + b"]" * 100_000,
        b'{"session": ' + b"[" * 5000 + b"]" * 5000 + b"}",
        b'{"session": "SID", "light": [0, 0, 1e308]}',
        b'{"session": "SID", "light": [0, 0, ' + b"9" * 400 + b"]}",
        b'{"session": "SID", "yaw": ' + b"9" * 400 + b"}",
        b'{"session": "SID", "light": [1e308, 1e308, 1e308]}',
    ],
)
def test_studio_malformed_bodies_get_4xx_not_500(studio, body: bytes) -> None:
    import json

    tok = {"X-Arelief-Token": studio.token}
    sid = json.loads(_http(studio.url + "api/session", b"{}", tok)[1])["id"]
    status, answer, _ = _http(studio.url + "api/view", body.replace(b"SID", sid.encode()), tok)
    if b"1e308" in body and status == 200:
        return  # a light of length 1e308 is a direction: rendering it is the correct answer
    assert 400 <= status < 500, answer[:300]
    assert json.loads(answer)["error"]


def test_studio_deep_framed_header_gets_4xx(studio) -> None:
    import struct

    hdr = b"[" * 100_000 + b"]" * 100_000
    body = struct.pack("<I", len(hdr)) + hdr
    for path in ("api/arm/save", "api/export/onnx"):
        status, _, _ = _http(studio.url + path, body, {"X-Arelief-Token": studio.token})
        assert 400 <= status < 500, path


def test_studio_closes_idle_and_slow_connections(monkeypatch: pytest.MonkeyPatch) -> None:
    import socket
    import time

    pytest.importorskip("uvicorn")
    from torch_arelief.studio import server as S

    monkeypatch.setattr(S, "REQUEST_TIMEOUT", 1.0)
    with S.StudioServer(S.StudioState(size=(16, 16))) as srv:
        idle = [socket.create_connection(("127.0.0.1", srv.port), timeout=15) for _ in range(8)]
        slow = socket.create_connection(("127.0.0.1", srv.port), timeout=15)
        slow.sendall(b"GET /api/config HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # never finishes its head
        t0 = time.monotonic()
        for s in [*idle, slow]:
            try:
                assert s.recv(1024) == b""  # closed by the server (a generous bound: the socket timeout)
            except ConnectionResetError:
                pass
            s.close()
        assert time.monotonic() - t0 < 15
        # the server still serves
        assert _http(srv.url + "api/config", headers={"X-Arelief-Token": srv.token})[0] == 200


def test_studio_host_flag_is_honoured() -> None:
    import socket

    pytest.importorskip("uvicorn")
    from torch_arelief.studio.server import StudioServer, StudioState

    try:
        socket.create_server(("127.0.0.2", 0)).close()
    except OSError:
        pytest.skip("127.0.0.2 cannot be bound here")
    with StudioServer(StudioState(size=(16, 16)), host="127.0.0.2") as srv:
        assert srv.page_url.startswith("http://127.0.0.2:")
        assert _http(srv.page_url)[0] == 200
        assert _http(srv.url + "api/config", headers={"X-Arelief-Token": srv.token})[0] == 200


def test_studio_heavy_queue_is_bounded(studio, monkeypatch: pytest.MonkeyPatch) -> None:
    from torch_arelief.studio import server as S

    monkeypatch.setattr(S, "MAX_PENDING", 0)
    status, _, _ = _http(studio.url + "api/arm/preset?name=relief&size=8", headers={"X-Arelief-Token": studio.token})
    assert status == 503


def test_studio_arm_png_bomb_is_refused_from_the_header(studio, tmp_path: Path) -> None:
    bomb = _png(tmp_path / "bomb.png", 12000, 12000).read_bytes()
    status, answer, _ = _http(
        studio.url + "api/arm/load", bomb, {"X-Arelief-Token": studio.token, "Content-Type": "image/png"}
    )
    assert status == 400 and b"at most" in answer


# ---------------------------------------------------------------- 5. outputs written atomically
def _strays(folder: Path) -> list[str]:
    return sorted(
        p.name for p in folder.iterdir() if p.name.startswith(".") or "partial" in p.name or p.name.endswith(".tmp")
    )


def _failing_pil_save(monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    from PIL import Image

    def full_disk(self, fp, *a, **k):  # writes half a file, then the disk is full
        with open(fp, "wb") as fh:
            fh.write(b"\x89PNG\r\n\x1a\n half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Image.Image, "save", full_disk)


def test_save_image_and_arm_save_keep_the_old_file_on_a_full_disk(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from torch_arelief.arm import ARM
    from torch_arelief.imageio import save_image

    good = tmp_path / "render.png"
    save_image(torch.full((3, 4, 4), 0.5), good)
    arm_png = ARM.preset("relief", size=8).save(tmp_path / "arm.png")
    before = good.read_bytes(), arm_png.read_bytes()
    _failing_pil_save(monkeypatch)
    with pytest.raises(OSError):
        save_image(torch.zeros(3, 4, 4), good)
    with pytest.raises(OSError):
        ARM.preset("convexity", size=8).save(arm_png)
    assert (good.read_bytes(), arm_png.read_bytes()) == before
    assert _strays(tmp_path) == []


def test_onnx_export_leaves_no_temporary_on_failure(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("onnx")
    import errno

    import onnx

    from torch_arelief.onnx import export_onnx
    from torch_arelief.pipeline import build_shader

    def full_disk(model, f, *a, **k):
        Path(f).write_bytes(b"half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(onnx, "save", full_disk)
    with pytest.raises(OSError):
        export_onnx(build_shader("cel"), tmp_path / "cel.onnx")
    assert list(tmp_path.iterdir()) == []


def test_gif_interrupted_while_encoding_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("imageio")
    import imageio.v2 as iio

    from torch_arelief.animation.video import VideoWriter

    def interrupted(path, *a, **k):
        Path(path).write_bytes(b"GIF89a half")
        raise KeyboardInterrupt

    monkeypatch.setattr(iio, "mimsave", interrupted)
    with pytest.raises(KeyboardInterrupt):
        with VideoWriter(tmp_path / "a.gif", fps=10) as w:
            w.append(torch.zeros(3, 8, 8))
    assert list(tmp_path.iterdir()) == []


def test_sigterm_during_an_atomic_write_removes_the_temporary(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys

    code = (
        "import sys, time\n"
        "from torch_arelief.atomic import atomic_write\n"
        f"with atomic_write({str(tmp_path / 'out.npz')!r}) as tmp:\n"
        "    tmp.write_bytes(b'half')\n"
        "    print('ready', flush=True)\n"
        "    time.sleep(60)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env)
    try:
        assert p.stdout.readline().strip() == "ready"
        p.send_signal(signal.SIGTERM)
        rc = p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert rc == 128 + signal.SIGTERM
    assert list(tmp_path.iterdir()) == []


# ---------------------------------------------------------------- 7. workers die with a killed run
def _children(pid: int) -> set[int]:
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc (Linux)")
def test_sigkilled_batch_leaves_no_worker(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys
    import time

    import trimesh

    src = tmp_path / "in"
    src.mkdir()
    for i in range(6):
        trimesh.creation.icosphere(subdivisions=4).export(src / f"m{i}.obj")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "torch_arelief.cli",
            "batch",
            str(src),
            "-o",
            str(tmp_path / "out"),
            "--workers",
            "2",
            "--views",
            "2",
            "--size",
            "64x64",
            "--styles",
            "cel",
            "--progress",
            "none",
        ],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    kids: set[int] = set()
    try:
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end and p.poll() is None:
            kids |= _children(p.pid)
            if len(kids) >= 3:  # two workers and the resource tracker
                break
            time.sleep(0.1)
        assert p.poll() is None and len(kids) >= 2, "the workers never started"
        time.sleep(1.0)
        kids |= _children(p.pid)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
        t_end = time.monotonic() + 30  # a generous bound: the kernel or the watchdog ends them at once
        while time.monotonic() < t_end and any(_alive(k) for k in kids):
            time.sleep(0.2)
        left = [k for k in kids if _alive(k)]
        assert not left, f"processes left after the run was killed: {left}"
    finally:
        for k in kids:
            if _alive(k):
                os.kill(k, signal.SIGKILL)
        if p.poll() is None:
            p.kill()
            p.wait()


# ---------------------------------------------------------------- 6. / 13. the batch index cannot lose work
def _tet_obj(path: Path, scale: float = 1.0) -> Path:
    import trimesh

    trimesh.creation.icosphere(subdivisions=1, radius=scale).export(path)
    return path


def _batch(inputs, out, **kw):
    from torch_arelief.batch import BatchConfig, run_batch

    cfg = BatchConfig(styles=("cel",), size=(32, 32), views=1, cache_dir=str(out.parent / "cache"))
    return run_batch([str(i) for i in inputs], out, cfg, workers=1, progress="none", **kw)


@pytest.fixture(scope="module")
def two_sets(tmp_path_factory: pytest.TempPathFactory):
    root = tmp_path_factory.mktemp("sets")
    a, b = root / "A", root / "B"
    a.mkdir()
    b.mkdir()
    _tet_obj(a / "a1.obj")
    _tet_obj(b / "b1.obj", 2.0)
    return a, b


@pytest.mark.gl
def test_another_input_set_into_out_is_refused_unless_extended(two_sets, tmp_path: Path) -> None:
    from torch_arelief.batch.dataset import read_manifest
    from torch_arelief.errors import ParameterError

    a, b = two_sets
    out = tmp_path / "out"
    assert _batch([a], out).rendered_meshes == 1
    with pytest.raises(ParameterError, match="--extend"):
        _batch([b], out)
    assert {r["mesh"]["name"] for r in read_manifest(out)} == {"a1.obj"}
    s = _batch([b], out, extend=True)
    assert s.rendered_meshes == 1
    assert {r["mesh"]["name"] for r in read_manifest(out)} == {"a1.obj", "b1.obj"}
    # now A alone is a subset: refused as well, and A + B is a plain resume
    with pytest.raises(ParameterError, match="--extend"):
        _batch([a], out)
    assert _batch([a, b], out).rendered_meshes == 0


def test_a_second_concurrent_run_is_refused(two_sets, tmp_path: Path) -> None:
    import fcntl

    from torch_arelief.batch.runner import LOCK
    from torch_arelief.errors import ParameterError

    a, _ = two_sets
    out = tmp_path / "out"
    out.mkdir()
    with open(out / LOCK, "w") as fh:  # another run holds the lock
        fcntl.flock(fh, fcntl.LOCK_EX)
        fh.write("4242")
        fh.flush()
        with pytest.raises(ParameterError, match="another batch"):
            _batch([a], out)
    assert not (out / "manifest.jsonl").exists()


@pytest.mark.gl
def test_resume_rerenders_a_replaced_mesh_and_retries_failures(tmp_path: Path) -> None:
    from torch_arelief.batch.dataset import read_manifest

    src = tmp_path / "in"
    src.mkdir()
    m = _tet_obj(src / "m.obj")
    bad = src / "bad.obj"
    bad.write_text("v 0 0 0\nf 1 2 3\n")  # indices out of range: a failure
    out = tmp_path / "out"
    s = _batch([src], out)
    assert s.rendered_meshes == 1 and len(s.failed) == 1
    first = {r["id"]: r for r in read_manifest(out) if r["kind"] == "item"}
    # the same run again: nothing to do
    s = _batch([src], out)
    assert s.rendered_meshes == 0 and len(s.failed) == 1
    # the mesh is replaced by another: its images are rendered again
    _tet_obj(m, 3.0)
    s = _batch([src], out)
    assert s.rendered_meshes == 1 and s.changed == 1
    second = {r["id"]: r for r in read_manifest(out) if r["kind"] == "item"}
    assert [r["mesh"]["content_hash"] for r in first.values()] != [r["mesh"]["content_hash"] for r in second.values()]
    # the broken mesh is fixed: its file changed, so it is tried again
    _tet_obj(bad)
    s = _batch([src], out)
    assert s.rendered_meshes == 1 and not s.failed
    # --retry-failed tries a failed mesh again even when unchanged
    bad2 = src / "bad2.obj"
    bad2.write_text("v 0 0 0\nf 1 2 3\n")
    s = _batch([src], out, extend=True)
    assert len(s.failed) == 1
    s = _batch([src], out, retry_failed=True)
    assert s.rendered_meshes == 0 and len(s.failed) == 1 and s.skipped_meshes == 2


@pytest.mark.gl
@pytest.mark.parametrize(
    "record",
    [
        {"schema": 1},
        {"schema": 1, "status": "ok", "id": "x", "mesh": {"path": "P"}},
        {
            "schema": 1,
            "status": "ok",
            "id": "x",
            "mesh": {"path": "P"},
            "version": "0",
            "items": [{"view": "0"}],
            "timings": {},
        },
        {
            "schema": 1,
            "status": "ok",
            "id": "x",
            "mesh": {"path": "P"},
            "version": "0",
            "items": [{"view": 0, "images": {"cel": "../../outside.png"}}],
            "timings": {k: 0 for k in ("load_s", "curvature_s", "curvature_cached", "raster_s", "encode_s", "total_s")}
            | {"shade_s": {}},
        },
        "[" * 50_000 + "]" * 50_000,
        "not json",
    ],
)
def test_malformed_records_are_skipped_counted_and_rerendered(tmp_path: Path, record) -> None:
    import json

    from torch_arelief.batch.dataset import read_manifest

    src = tmp_path / "in"
    src.mkdir()
    m = _tet_obj(src / "m.obj")
    out = tmp_path / "out"
    _batch([src], out)
    rec_path = next((out / "records").glob("*.json"))
    text = record if isinstance(record, str) else json.dumps(record).replace('"P"', json.dumps(str(m.resolve())))
    rec_path.write_text(text)
    s = _batch([src], out)
    assert s.malformed == 1 and s.rendered_meshes == 1 and "malformed" in s.line()
    assert [r["kind"] for r in read_manifest(out)] == ["item"]
    assert _batch([src], out).malformed == 0


def test_batch_config_bounds_views_and_seeds() -> None:
    from torch_arelief.batch import BatchConfig
    from torch_arelief.errors import ParameterError

    for kw in ({"views": 10**7}, {"seed": 2**64}, {"seed": -1}):
        with pytest.raises(ParameterError):
            BatchConfig(styles=("cel",), **kw).validate()


# ---------------------------------------------------------------- 8. / 11. wrong results with exit 0
@pytest.mark.gl
def test_a_tiny_mesh_renders_and_its_gbuffer_is_refused(tmp_path: Path) -> None:
    import numpy as np
    import trimesh
    from PIL import Image

    m = trimesh.creation.icosphere(subdivisions=3)
    p = tmp_path / "tiny.obj"
    with open(p, "w") as f:
        f.writelines("v %.17g %.17g %.17g\n" % tuple(v) for v in m.vertices * 1e-8)
        f.writelines("f %d %d %d\n" % tuple(t) for t in m.faces + 1)
    r = _cli("render", str(p), "--size", "48x48", "-o", str(tmp_path / "a.png"))
    assert r.returncode == 0, r.stderr
    a = np.asarray(Image.open(tmp_path / "a.png"))
    assert (a != a[0, 0]).sum() > 300  # the sphere, not a blank image
    r = _cli("gbuffer", str(p), "--size", "48x48", "-o", str(tmp_path / "a.npz"))
    assert r.returncode == 2 and "diagonal" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.gl
def test_toon_file_png_is_accepted(tmp_path: Path) -> None:
    from torch_arelief.imageio import save_image
    from torch_arelief.styles.xtoon import toon_texture

    t = save_image(toon_texture("warm-cool"), tmp_path / "toon.png")
    r = _cli("render", "--style", "xtoon", "--toon", str(t), "--size", "32x32", "-o", str(tmp_path / "a.png"))
    assert r.returncode == 0, r.stderr
    r = _cli(
        "render",
        "--style",
        "xtoon",
        "--toon",
        str(_png(tmp_path / "b.png", 16000, 16000)),
        "--size",
        "32x32",
        "-o",
        str(tmp_path / "b_out.png"),
    )
    assert r.returncode == 2 and "at most" in r.stderr and "Traceback" not in r.stderr
    r = _cli("render", "--style", "xtoon", "--toon", "nope", "--size", "32x32", "-o", str(tmp_path / "c.png"))
    assert r.returncode == 2 and "Traceback" not in r.stderr


def _onnx_cel(tmp_path: Path):
    pytest.importorskip("onnxruntime")
    from torch_arelief.onnx import OnnxShader, export_onnx
    from torch_arelief.pipeline import build_shader

    shader = build_shader("cel")
    return shader, OnnxShader(export_onnx(shader, tmp_path / "cel.onnx"))


def test_onnx_shader_clamps_the_mask_as_torch(tmp_path: Path) -> None:
    from torch_arelief.gbuffer import GBuffer

    shader, ort = _onnx_cel(tmp_path)
    n = torch.nn.functional.normalize(torch.randn(1, 3, 16, 16), dim=1)
    n[:, 2] = n[:, 2].abs()
    conv = torch.nn.functional.normalize(torch.randn(1, 2, 16, 16), dim=1)
    for m in (5.0, -3.0, float("nan")):
        mask = torch.ones(1, 1, 16, 16)
        mask[..., :8, :] = m
        gb = GBuffer(
            normal=n, convexity=conv, depth=torch.ones(1, 1, 16, 16), position=torch.zeros(1, 3, 16, 16), mask=mask
        )
        want = shader(gb)
        got = ort(gb)
        assert float(got.min()) >= 0 and float(got.max()) <= 1
        torch.testing.assert_close(got, want, atol=2e-3, rtol=0)


def test_onnx_shader_zero_size_and_expanded_inputs_get_typed_errors(tmp_path: Path) -> None:
    from torch_arelief.errors import ShapeError

    _, ort = _onnx_cel(tmp_path)

    def feed(b: int, h: int, w: int, expand: bool = False) -> dict:
        def t(c: int) -> torch.Tensor:
            return torch.zeros(1, c, 1, 1).expand(b, c, h, w) if expand else torch.zeros(b, c, h, w)

        return {k: t(c) for k, c in (("normal", 3), ("convexity", 2), ("mask", 1)) if k in ort.inputs}

    with pytest.raises(ShapeError, match="non-empty"):
        ort(**feed(0, 8, 8))
    with pytest.raises(ShapeError, match="non-empty"):
        ort(**feed(1, 0, 8))
    with pytest.raises(ShapeError, match="at most"):
        ort(**feed(2000, 512, 512, expand=True))


# ---------------------------------------------------------------- 14. BatchDataset stays inside OUT
@pytest.mark.parametrize("rel", ["../../outside/secret.png", "/etc/hostname", "images/../../x.png", "link/s.png"])
def test_batch_dataset_confines_paths_to_out(tmp_path: Path, rel: str) -> None:
    import json

    from torch_arelief.batch.dataset import BatchDataset
    from torch_arelief.errors import ParameterError
    from torch_arelief.imageio import save_image

    outside = tmp_path / "outside"
    outside.mkdir()
    save_image(torch.zeros(3, 4, 4), outside / "secret.png")
    out = tmp_path / "a" / "out"
    out.mkdir(parents=True)
    (out / "link").symlink_to(outside)
    (out / "s.png").write_bytes((outside / "secret.png").read_bytes())
    line = {"kind": "item", "id": "m/v000", "images": {"cel": rel}, "camera": {}, "light": {}, "mesh": {}}
    (out / "manifest.jsonl").write_text(json.dumps(line) + "\n")
    with pytest.raises(ParameterError, match="outside|relative"):
        BatchDataset(out)


def test_batch_dataset_deep_manifest_line_is_a_typed_error(tmp_path: Path) -> None:
    from torch_arelief.batch.dataset import read_manifest
    from torch_arelief.errors import ParameterError

    (tmp_path / "manifest.jsonl").write_text("[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ParameterError, match="deep"):
        read_manifest(tmp_path)


# ---------------------------------------------------------------- 9. / 10. / 15. CLI arguments before work
@pytest.mark.parametrize("kind", ["object", "text", "npz", "strings", "nan"])
def test_view_matrix_odd_inputs_are_one_line_errors(tmp_path: Path, kind: str) -> None:
    import numpy as np

    from torch_arelief.imageio import save_image

    nmap = save_image(torch.full((3, 8, 8), 0.5), tmp_path / "n.png")
    if kind == "object":
        p = tmp_path / "m.npy"
        np.save(p, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    elif kind == "text":
        p = tmp_path / "m.txt"
        p.write_text("hello world\n")
    elif kind == "npz":
        p = tmp_path / "m.npz"
        np.savez(p, a=np.eye(4))
    elif kind == "strings":
        p = tmp_path / "m.npy"
        np.save(p, np.array(["a"] * 16))
    else:
        p = tmp_path / "m.npy"
        np.save(p, np.full((4, 4), np.nan))
    r = _cli(
        "render",
        "--normal-map",
        str(nmap),
        "--normal-space",
        "world",
        "--view-matrix",
        str(p),
        "-o",
        str(tmp_path / "o.png"),
    )
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "--view-matrix" in r.stderr, r.stderr


def test_fit_arm_checks_outputs_and_arm_size_before_work(tmp_path: Path) -> None:
    from torch_arelief.imageio import save_image

    t = save_image(torch.full((3, 16, 16), 0.5), tmp_path / "t.png")
    for extra in (
        ["-o", str(tmp_path / "a.txt")],
        ["-o", str(tmp_path / "a.png"), "--coverage", "c.txt"],
        ["-o", str(tmp_path / "a.png"), "--arm-size", "1000000"],
    ):
        r = _cli("fit-arm", "/no/such/mesh.obj", "--target", str(t), *extra)
        # the output names and bounds are refused before the (missing) mesh is even looked at
        assert r.returncode == 2 and "mesh.obj" not in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
    assert not (tmp_path / "a.png").exists()


def test_batch_cameras_nested_deep_is_a_typed_error(tmp_path: Path) -> None:
    p = tmp_path / "cams.json"
    p.write_text("[" * 100_000 + "]" * 100_000)
    r = _cli("batch", str(tmp_path), "-o", str(tmp_path / "out"), "--cameras", str(p))
    assert r.returncode == 2 and "Traceback" not in r.stderr and "deep" in r.stderr, r.stderr


@pytest.mark.parametrize("device", ["bogus:7", "cuda:99"])
def test_device_is_checked(device: str) -> None:
    from torch_arelief.animation.render import Animator
    from torch_arelief.checks import check_device
    from torch_arelief.errors import DeviceError

    with pytest.raises(DeviceError):
        check_device(device)
    with pytest.raises(DeviceError):
        Animator("cel", 16, device=device)
    assert check_device("cpu").type == "cpu"


def test_animate_device_is_refused_or_honoured(tmp_path: Path) -> None:
    r = _cli(
        "animate",
        "/work/shared/meshes/spot.obj",
        "--turntable",
        "30",
        "--frames",
        "2",
        "--device",
        "bogus:7",
        "-o",
        str(tmp_path / "a.gif"),
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr and "--device" in r.stderr, r.stderr


def test_studio_arm_bomb_on_the_command_line_is_one_line(tmp_path: Path) -> None:
    pytest.importorskip("uvicorn")
    bomb = _png(tmp_path / "bomb.png", 16000, 16000)
    r = _cli("studio", "--arm", str(bomb), "--port", "0")
    assert r.returncode == 2 and "at most" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_renderable_is_the_one_rule_for_tiny_and_huge_meshes() -> None:
    """The CLI, the studio and batch share geometry.mesh.renderable: rescaled for pictures, refused for G-buffers."""
    import numpy as np

    from torch_arelief.errors import MeshError
    from torch_arelief.geometry.mesh import RENDER_DIAGONAL, Mesh, renderable

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    ok = Mesh(v, f, name="tetra")
    assert renderable(ok) is ok
    for factor in (1e-8, 1e14):
        m = Mesh(v * factor, f, name="scaled")
        assert not RENDER_DIAGONAL[0] <= m.diagonal <= RENDER_DIAGONAL[1]
        r = renderable(m)
        assert abs(r.diagonal - 1.0) < 1e-9 and np.allclose(r.center, 0.0)
        with pytest.raises(MeshError, match="diagonal"):
            renderable(m, rescale=False)


def test_animator_refuses_a_device_a_static_mesh_cannot_use() -> None:
    """Issue 30 (item 10): Animator(device=...) was ignored for a static turntable (libigl runs on the CPU)."""
    import numpy as np

    from torch_arelief import Animator, Camera, MeshSequence
    from torch_arelief.errors import ParameterError

    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float64)
    f = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    seq = MeshSequence(v[None], f)
    anim = Animator("cel", (16, 16))
    anim.curvature_kwargs["device"] = "cuda:0"  # as Animator(device="cuda:0") sets it on a machine with a GPU
    with pytest.raises(ParameterError, match="static_method='quadric'"):
        next(iter(anim.frames(seq, Camera.look_at(eye=(0, 0, 3), target=(0, 0, 0)))))
