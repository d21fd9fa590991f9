"""Property-based fuzzing of the surfaces issue #30 hardened (Hypothesis).

Studio request bodies and headers, PNG headers, mesh archives and batch
manifest lines: each property asserts a typed error or a correct result, and
for the server a 4xx / 2xx answer, never a 5xx, within generous time bounds.
Profiles as in ``test_fuzz.py`` (``ARELIEF_FUZZ_PROFILE``, ``ARELIEF_FUZZ_EXAMPLES``).
"""

from __future__ import annotations

import json
import os
import struct
import tempfile
import urllib.error
import urllib.request
import zlib
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from torch_arelief.errors import AReliefError

_EXAMPLES = int(os.environ.get("ARELIEF_FUZZ_EXAMPLES", "60"))
fuzz = settings(
    max_examples=_EXAMPLES,
    deadline=None,
    derandomize=os.environ.get("ARELIEF_FUZZ_PROFILE") != "long",
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)

json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**30), 10**30) | st.floats(allow_nan=False) | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=30,
)
view_fields = st.fixed_dictionaries(
    {},
    optional={
        "width": json_values | st.integers(-5, 5000),
        "height": json_values | st.integers(-5, 5000),
        "yaw": json_values,
        "pitch": json_values,
        "zoom": json_values,
        "sigma": json_values,
        "scale": json_values,
        "style": st.sampled_from(["cel", "xtoon", "oil", ""]) | json_values,
        "light": st.lists(st.floats() | st.integers(-(10**400), 10**400), min_size=0, max_size=4) | json_values,
        "contrast": json_values,
        "num_scales": json_values,
        "mesh": st.text(max_size=30) | json_values,
    },
)


# ------------------------------------------------------------------ studio
@pytest.fixture(scope="module")
def studio():
    pytest.importorskip("uvicorn")
    from torch_arelief.studio.server import StudioServer, StudioState

    srv = StudioServer(StudioState(size=(16, 16))).start()
    yield srv
    srv.stop()


def _http(url: str, data: bytes | None, headers: dict[str, str]) -> int:
    req = urllib.request.Request(url, data=data, method="POST" if data is not None else "GET", headers=headers)
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            r.read()
            return r.status
    except urllib.error.HTTPError as e:
        e.read()
        return e.code


@fuzz
@given(
    body=st.one_of(
        view_fields.map(lambda d: json.dumps(d).encode()),
        st.binary(max_size=300),
        json_values.map(lambda v: json.dumps(v).encode()),
    ),
    path=st.sampled_from(["api/view", "api/session", "api/arm/save", "api/arm/load", "api/export/onnx"]),
)
def test_studio_bodies_never_get_a_5xx(studio, body: bytes, path: str) -> None:
    status = _http(studio.url + path, body, {"X-Arelief-Token": studio.token})
    assert status < 500, (path, body[:200])


header_text = st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=40)


@fuzz
@given(
    origin=st.none() | header_text | st.sampled_from(["null", "http://evil.example", "http://127.0.0.1"]),
    token=st.none() | header_text,
    cookie=st.none() | header_text,
    site=st.none() | st.sampled_from(["cross-site", "same-site", "same-origin", "none"]),
)
def test_studio_headers_without_the_token_get_401_or_403(studio, origin, token, cookie, site) -> None:
    headers = {
        k: v
        for k, v in (("Origin", origin), ("X-Arelief-Token", token), ("Cookie", cookie), ("Sec-Fetch-Site", site))
        if v is not None
    }
    status = _http(studio.url + "api/session", b"{}", headers)
    assert status in (400, 401, 403), headers


# ------------------------------------------------------------------ PNG headers
@fuzz
@given(
    w=st.integers(0, 2**31 - 1),
    h=st.integers(0, 2**31 - 1),
    depth=st.sampled_from([1, 2, 4, 8, 16, 3]),
    ctype=st.sampled_from([0, 2, 3, 4, 6, 5]),
    interlace=st.integers(0, 2),
    body=st.binary(max_size=200),
    compress=st.booleans(),
)
def test_png_headers_give_a_typed_error_or_a_bounded_image(w, h, depth, ctype, interlace, body, compress) -> None:
    from torch_arelief.checks import MAX_IMAGE_PIXELS
    from torch_arelief.image.io import read_image_array
    from torch_arelief.imageio import load_image

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    idat = zlib.compress(body) if compress else body
    png = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, depth, ctype, 0, 0, interlace))
        + chunk(b"IDAT", idat)
        + chunk(b"IEND", b"")
    )
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "x.png"
        p.write_bytes(png)
        for reader in (load_image, read_image_array):
            try:
                out = reader(p)
            except AReliefError:
                continue
            arr = out[0] if isinstance(out, tuple) else out  # (H, W, C) array, or a (C, H, W) tensor
            assert 0 < w * h <= MAX_IMAGE_PIXELS and tuple(arr.shape[:2]) in ((h, w), (arr.shape[0], h))


# ------------------------------------------------------------------ archives and mesh headers
@fuzz
@given(
    data=st.binary(max_size=400),
    name=st.sampled_from(["m.zip", "m.ply.bz2", "m.tar.gz", "m.obj.gz", "m.ply", "m.obj", "m.off", "m.stl"]),
    prefix=st.sampled_from(
        [b"", b"PK\x03\x04", b"BZh9", b"\x1f\x8b", b"ply\nformat ascii 1.0\n", b"\xef\xbb\xbfv 0 0 0\n", b"OFF\n"]
    ),
)
def test_mesh_files_give_a_typed_error_or_a_mesh(data: bytes, name: str, prefix: bytes) -> None:
    from torch_arelief.errors import MeshError
    from torch_arelief.geometry.mesh import ARCHIVE_SUFFIXES, load_mesh

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / name
        p.write_bytes(prefix + data)
        try:
            m = load_mesh(p)
        except MeshError:
            return
        assert not name.endswith(ARCHIVE_SUFFIXES)
        assert m.num_faces > 0


# ------------------------------------------------------------------ manifest lines and records
@fuzz
@given(
    record=json_values
    | st.fixed_dictionaries(
        {"schema": st.just(1)},
        optional={
            "status": st.sampled_from(["ok", "failed", "x"]) | json_values,
            "id": json_values | st.text(max_size=5),
            "mesh": json_values | st.fixed_dictionaries({"path": st.text(max_size=10)}),
            "items": json_values,
            "timings": json_values,
            "version": json_values,
            "error": json_values,
        },
    ),
    raw=st.booleans(),
)
def test_batch_records_are_read_or_refused_never_raise(record: Any, raw: bool) -> None:
    from torch_arelief.batch.runner import _read_record

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "r.json"
        p.write_text(json.dumps(record) if not raw else str(record)[:500])
        got = _read_record(p, Path(d))
        assert got is None or got is False or isinstance(got, dict)


@fuzz
@given(lines=st.lists(json_values.map(json.dumps) | st.text(max_size=40), max_size=5))
def test_manifest_lines_are_read_or_a_typed_error(lines: list[str]) -> None:
    from torch_arelief.batch.dataset import BatchDataset, read_manifest

    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "manifest.jsonl").write_text("\n".join(lines) + "\n")
        try:
            read_manifest(d)
            BatchDataset(d)
        except AReliefError:
            pass
