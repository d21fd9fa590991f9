"""Reading the images a renderer writes: 8/16-bit PNG, float EXR, ``.npy`` / ``.npz``.

Every reader returns a float32 numpy array ``(H, W, C)`` and what the file
held (``"uint8"``, ``"uint16"`` or ``"float"``), so the caller knows whether the
values are an unsigned encoding (``[0, 1]``) or signed floats.

- PNG: 8-bit through Pillow; 16-bit grey through Pillow; 16-bit RGB(A) and
  grey + alpha through a small decoder here (Pillow reads those as 8-bit),
  non-interlaced, all five scanline filters (Avg and Paeth rows run in Python:
  a few seconds for a 1024² image that uses them).
- EXR: through the ``OpenEXR`` package (extra ``exr``): single- or multi-part,
  single-layer or multilayer, half or float. :func:`read_passes` returns every
  pass by name (Blender's ``ViewLayer.Normal`` from ``ViewLayer.Normal.X/Y/Z``,
  ``ViewLayer.Depth`` from ``ViewLayer.Depth.Z``, ``ViewLayer.Combined`` from
  ``.R/G/B/A``); :func:`find_pass` picks the normal, depth or alpha pass by the
  usual names of renderers, or by the name given. The header is read first and
  the size, the number of parts and channels and the bytes they decode to are
  bounded before one pixel is decoded.
- ``.npy``: the array; ``.npz``: the array named by ``key`` or the only one.
- camera files (:func:`read_camera`): JSON with ``eye``/``target``/``up``/``fov``
  or ``view_matrix``/``fov``.
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..checks import MAX_IMAGE_PIXELS, require
from ..errors import ParameterError
from ..imageio import check_image_size, open_image

__all__ = [
    "read_image_array",
    "write_png16",
    "read_passes",
    "find_pass",
    "Pass",
    "PASS_KINDS",
    "PASS_NAMES",
    "read_camera",
    "MAX_EXR_CHANNELS",
    "MAX_EXR_VALUES",
    "MAX_CAMERA_FILE_BYTES",
]

#: Most channels (over all parts) an EXR may declare: a render's passes are tens, not thousands.
MAX_EXR_CHANNELS = 256
#: Most values (channels x pixels) an EXR may decode: 16 channels at the largest image size (Blender's
#: default Combined + Depth + Normal file is 8), about 1 GiB as float32.
MAX_EXR_VALUES = 16 * MAX_IMAGE_PIXELS
#: Most bytes a camera file may have (a few numbers).
MAX_CAMERA_FILE_BYTES = 64 * 1024
#: What :func:`find_pass` looks for.
PASS_KINDS = ("normal", "depth", "alpha")
#: The usual pass names, compared case-insensitively with a pass's last name component (Blender's
#: ``ViewLayer.Normal`` is ``normal``; Arnold's and Houdini's ``N``; V-Ray's ``VRayNormals``; a depth
#: pass ``Depth``/``Z``/``ZDepth``; alpha is a pass's ``A`` channel, ``Combined`` (Blender) first).
PASS_NAMES: dict[str, tuple[str, ...]] = {
    "normal": ("normal", "normals", "n", "vraynormals", "worldnormal", "world_normal", "cameranormal"),
    "depth": ("depth", "z", "zdepth", "vrayzdepth", "distance"),
    "alpha": ("combined", "rgba", "", "image", "beauty", "alpha", "a"),
}
# The order of a pass's channels: colour, then vectors, then the rest alphabetically.
_CHANNEL_ORDER = "RGBAXYZWUV"


class Pass(NamedTuple):
    """One named pass of a file: ``array (H, W, C)`` float32, its channel names in that order, and the
    precision it was stored in (``"half"``, ``"float"`` or ``"uint"``)."""

    array: np.ndarray
    channels: tuple[str, ...]
    stored: str


_PNG_SIG = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 4: 2, 6: 4}


def _unfilter(raw: bytes, height: int, stride: int, bpp: int) -> np.ndarray:
    out = np.zeros((height, stride), np.uint8)
    prior = np.zeros(stride, np.uint8)
    pos = 0
    for y in range(height):
        ftype = raw[pos]
        line = np.frombuffer(raw, np.uint8, stride, pos + 1).copy()
        pos += stride + 1
        if ftype == 1:  # Sub: a running sum per byte position, modulo 256
            pad = (-stride) % bpp
            v = np.concatenate([line, np.zeros(pad, np.uint8)]).reshape(-1, bpp)
            line = np.cumsum(v, axis=0, dtype=np.uint8).reshape(-1)[:stride]
        elif ftype == 2:
            line = line + prior
        elif ftype in (3, 4):
            cur = bytearray(line.tobytes())
            up = prior.tobytes()
            for i in range(stride):
                a = cur[i - bpp] if i >= bpp else 0
                b = up[i]
                if ftype == 3:
                    cur[i] = (cur[i] + ((a + b) >> 1)) & 0xFF
                else:
                    c = up[i - bpp] if i >= bpp else 0
                    p = a + b - c
                    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                    pred = a if (pa <= pb and pa <= pc) else (b if pb <= pc else c)
                    cur[i] = (cur[i] + pred) & 0xFF
            line = np.frombuffer(bytes(cur), np.uint8)
        elif ftype != 0:
            raise ParameterError(f"PNG: unknown scanline filter {ftype}")
        out[y] = line
        prior = line
    return out


def _read_png16(path: Path) -> np.ndarray | None:
    """The 16-bit image of a PNG as uint16 ``(H, W, C)``, or ``None`` when it is not 16-bit."""
    data = path.read_bytes()
    if not data.startswith(_PNG_SIG):
        raise ParameterError(f"{path}: not a PNG file")
    pos, idat, hdr = 8, [], None
    while pos + 8 <= len(data):
        (n,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + n]
        pos += 12 + n
        if kind == b"IHDR":
            hdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    if hdr is None:
        raise ParameterError(f"{path}: a PNG without a header")
    w, h, depth, ctype, _, _, interlace = hdr
    if depth != 16:
        return None
    check_image_size(w, h, str(path), error=ParameterError)  # from the header, before inflating
    if ctype not in _CHANNELS:
        raise ParameterError(f"{path}: 16-bit PNG of colour type {ctype} is not supported")
    if interlace:
        raise ParameterError(f"{path}: interlaced 16-bit PNG is not supported; save it without interlacing")
    c = _CHANNELS[ctype]
    try:
        # Inflate no more than the header's image needs: extra data is never decoded.
        raw = zlib.decompressobj().decompress(b"".join(idat), h * (w * c * 2 + 1))
    except zlib.error as exc:
        raise ParameterError(f"{path}: corrupt PNG data ({exc})") from None
    stride = w * c * 2
    if len(raw) < h * (stride + 1):
        raise ParameterError(f"{path}: truncated PNG data")
    rows = _unfilter(raw, h, stride, c * 2)
    return rows.view(">u2").reshape(h, w, c).astype(np.uint16)


def write_png16(path: str | Path, array: np.ndarray) -> Path:
    """Write ``(H, W[, C])`` uint16 (C = 1, 2, 3 or 4) as a 16-bit PNG (no filtering)."""
    a = np.asarray(array)
    if a.dtype != np.uint16:
        raise ParameterError(f"write_png16: expected a uint16 array, got {a.dtype}")
    if a.ndim == 2:
        a = a[..., None]
    h, w, c = a.shape
    ctype = {1: 0, 2: 4, 3: 2, 4: 6}.get(c)
    if ctype is None:
        raise ParameterError(f"write_png16: expected 1 to 4 channels, got {c}")
    rows = a.astype(">u2").reshape(h, -1).view(np.uint8)
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rows], axis=1).tobytes()

    def chunk(kind: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body) & 0xFFFFFFFF)

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(
        _PNG_SIG
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, ctype, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(raw, 6))
        + chunk(b"IEND", b"")
    )
    return path


def _read_png(path: Path) -> tuple[np.ndarray, str]:
    a16 = _read_png16(path)
    if a16 is not None:
        return a16.astype(np.float32) / 65535.0, "uint16"
    with open_image(path, what="PNG file", error=ParameterError) as im:
        if im.mode in ("I;16", "I;16B", "I;16L", "I"):
            return np.asarray(im, dtype=np.float32)[..., None] / 65535.0, "uint16"
        if im.mode not in ("L", "LA", "RGB", "RGBA"):
            im = im.convert("RGBA" if "transparency" in im.info else "RGB")
        a = np.asarray(im, dtype=np.float32) / 255.0
    return (a[..., None] if a.ndim == 2 else a), "uint8"


def _split(full: str) -> tuple[str, str]:
    """``"ViewLayer.Normal.X"`` -> ``("ViewLayer.Normal", "X")``; ``"R"`` -> ``("", "R")``."""
    layer, _, ch = full.rpartition(".")
    return layer, ch


def _exr_headers(path: Path, exr: Any) -> list[tuple[str, list[str], int, int]]:
    """``[(part name, [full channel names], width, height)]`` from the header alone, bounded."""
    try:
        with exr.File(str(path), header_only=True) as f:
            parts = []
            for i, part in enumerate(f.parts):
                h = part.header
                lo, hi = (np.asarray(w, dtype=np.int64) for w in h["dataWindow"])
                width, height = int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1)
                name = str(h.get("name") or "") if len(f.parts) > 1 else ""
                chans = [str(c.name) for c in h["channels"]]
                parts.append((name, chans, width, height))
                if i >= MAX_EXR_CHANNELS:
                    break
    except Exception as exc:  # noqa: BLE001 - the reader's own errors vary by version
        raise ParameterError(f"{path}: not a readable EXR file ({type(exc).__name__}: {exc})") from None
    return parts


def read_passes(path: str | Path) -> dict[str, Pass]:
    """Every pass of an EXR file, by name: ``{"ViewLayer.Normal": Pass(array (H, W, 3), ("X", "Y", "Z"), "half"), ...}``.

    A channel ``LAYER.CH`` belongs to the pass ``LAYER`` (the part's name in front of it in a multi-part
    file, unless the channel's name already starts with it); bare channels (``R``, ``G``, ``B``, ``A``,
    ``Z``) form the pass ``""``. Channels are ordered R, G, B, A, X, Y, Z, W, U, V, then by name.
    PNG, ``.npy`` and ``.npz`` files give one pass ``""`` (``.npz``: one pass per array).

    Bounded before decoding: every part's size (:func:`~torch_arelief.imageio.check_image_size`), at
    most :data:`MAX_EXR_CHANNELS` channels, and at most :data:`MAX_EXR_VALUES` values decoded.

    Raises:
        ParameterError: missing or unreadable file, too large, parts of different sizes.
        MissingDependencyError: an EXR without the ``exr`` extra.
    """
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".npz":
        return {
            k: Pass(a, tuple("RGBA"[: a.shape[2]]) if a.shape[2] <= 4 else (), "float")
            for k, a in ((k, read_image_array(path, k)[0]) for k in _npz_keys(path))
        }
    if suffix != ".exr":
        a, stored = read_image_array(path)
        return {"": Pass(a, tuple(("Y",) if a.shape[2] == 1 else "RGBA"[: a.shape[2]]), stored)}
    exr = require("OpenEXR", "exr", "reading EXR files")
    parts = _exr_headers(path, exr)
    n_channels = sum(len(c) for _, c, _, _ in parts)
    if n_channels > MAX_EXR_CHANNELS:
        raise ParameterError(
            f"{path}: expected at most {MAX_EXR_CHANNELS} EXR channels, the header declares {n_channels}"
        )
    sizes = {(w, h) for _, c, w, h in parts if c}
    if not sizes:
        raise ParameterError(f"{path}: the EXR file holds no channel")
    for w, h in sizes:
        check_image_size(w, h, str(path), error=ParameterError)  # from the header, before decoding
    if len(sizes) > 1:
        raise ParameterError(f"{path}: expected every EXR part at one size, got {sorted(sizes)}")
    w, h = sizes.pop()
    if n_channels * w * h > MAX_EXR_VALUES:
        raise ParameterError(
            f"{path}: expected at most {MAX_EXR_VALUES} values to decode, the header declares "
            f"{n_channels} channels of {w}x{h}"
        )
    groups: dict[str, dict[str, tuple[np.ndarray, str]]] = {}
    try:
        with exr.File(str(path), separate_channels=True) as f:
            for (pname, _, _, _), part in zip(parts, f.parts):
                for full, ch in part.channels.items():
                    full = str(full)
                    if pname and not full.startswith(pname + "."):
                        full = f"{pname}.{full}"
                    layer, cname = _split(full)
                    px = np.asarray(ch.pixels)
                    kind = {"f": "float", "u": "uint"}.get(px.dtype.kind, "float")
                    if px.dtype == np.float16:
                        kind = "half"
                    groups.setdefault(layer, {})[cname] = (px.astype(np.float32), kind)
    except ParameterError:
        raise
    except Exception as exc:  # noqa: BLE001 - a corrupt body
        raise ParameterError(f"{path}: not a readable EXR file ({type(exc).__name__}: {exc})") from None
    out = {}
    for layer, chans in groups.items():
        names = sorted(
            chans, key=lambda c: (_CHANNEL_ORDER.index(c) if c in _CHANNEL_ORDER else len(_CHANNEL_ORDER), c)
        )
        stored = "half" if all(chans[c][1] == "half" for c in names) else "float"
        out[layer] = Pass(np.stack([chans[c][0] for c in names], -1), tuple(names), stored)
    return out


def _npz_keys(path: Path) -> list[str]:
    try:
        with np.load(path, allow_pickle=False) as data:
            return list(data.files)
    except Exception as exc:  # noqa: BLE001
        raise ParameterError(f"{path}: not a readable numpy file ({exc})") from None


def _describe(passes: dict[str, Pass]) -> str:
    return ", ".join(f"{k or '(unnamed)'} ({','.join(p.channels)})" for k, p in sorted(passes.items()))


def find_pass(
    passes: dict[str, Pass],
    kind: str,
    name: str | None = None,
    *,
    path: Any = "file",
    required: bool = True,
    hint: str | None = None,
) -> np.ndarray | None:
    """The ``(H, W, C)`` array of the ``kind`` pass (``"normal"``: 3 channels, ``"depth"``: 1, ``"alpha"``: 1).

    ``name``: the pass to take (``"ViewLayer.Normal"``), or one channel of it for depth and alpha
    (``"ViewLayer.Combined.A"``); by default the first pass whose last name component is one of
    :data:`PASS_NAMES` ``[kind]`` (a single-layer file's ``R, G, B`` is the normal, its ``A`` the alpha,
    its ``Z`` the depth). ``required=False`` returns ``None`` where none is found; ``hint`` says how
    to name the pass in the error (``"--pass normal=NAME"`` from the command line).

    Raises:
        ParameterError: no such pass (naming the passes the file has), the wrong number of channels.
    """
    if kind not in PASS_KINDS:
        raise ParameterError(f"pass kind: expected one of {PASS_KINDS}, got {kind!r}")
    want = {"normal": 3, "depth": 1, "alpha": 1}[kind]
    if name is not None:
        if name in passes:
            p = passes[name]
            if kind == "alpha" and "A" in p.channels:
                return p.array[..., p.channels.index("A") : p.channels.index("A") + 1]
            if kind == "normal" and p.array.shape[2] == 4:
                return p.array[..., :3]
            if p.array.shape[2] != want:
                raise ParameterError(
                    f"{path}: pass {name!r}: expected {want} channel(s) for the {kind}, got "
                    f"{p.array.shape[2]} ({','.join(p.channels)})"
                )
            return p.array
        layer, ch = _split(name)
        if layer in passes and ch in passes[layer].channels and want == 1:
            i = passes[layer].channels.index(ch)
            return passes[layer].array[..., i : i + 1]
        raise ParameterError(f"{path}: no pass {name!r} for the {kind}; the file has {_describe(passes)}")
    usual = PASS_NAMES[kind]
    for layer in sorted(passes, key=lambda k: (k.count("."), k)):
        p = passes[layer]
        last = _split(layer)[1].lower()
        if kind == "normal":
            if (
                last in usual
                and p.array.shape[2] in (3, 4)
                or (layer == "" and p.channels[:3] in (("R", "G", "B"), ("X", "Y", "Z")))
            ):
                return p.array[..., :3]
        elif kind == "depth":
            if last in usual and p.array.shape[2] == 1:
                return p.array
            if last in ("", "depth") and "Z" in p.channels:
                return p.array[..., p.channels.index("Z") : p.channels.index("Z") + 1]
        elif last in usual and "A" in p.channels:
            return p.array[..., p.channels.index("A") : p.channels.index("A") + 1]
    if required:
        raise ParameterError(
            f"{path}: cannot tell which pass is the {kind} (expected one named "
            f"{'/'.join(n for n in usual if n)}); the file has {_describe(passes)}; name it "
            f"({hint or f'passes={{{kind!r}: NAME}}'})"
        )
    return None


def _read_exr(path: Path) -> np.ndarray:
    """A single-pass reading of an EXR (``read_image_array``): RGB(A) or XYZ of the bare layer, else the
    normal or the depth pass by its usual name, else the only pass."""
    passes = read_passes(path)
    bare = passes.get("")
    if bare is not None and bare.channels[:3] in (("R", "G", "B"), ("X", "Y", "Z")):
        return bare.array[..., :4] if bare.channels[:4] == ("R", "G", "B", "A") else bare.array[..., :3]
    for kind in ("normal", "depth"):
        a = find_pass(passes, kind, path=path, required=False)
        if a is not None:
            return a
    if len(passes) == 1:
        return next(iter(passes.values())).array
    raise ParameterError(f"{path}: cannot tell which EXR channels to read; the file has {_describe(passes)}")


def read_camera(path: str | Path) -> dict[str, Any]:
    """A renderer's camera from a JSON file: ``{"view_matrix": (4, 4) float64 world -> camera, "fov": degrees
    or None (orthographic)}``.

    The file holds either ``eye``, ``target`` and ``up`` (3 numbers each; the camera at ``eye`` looks at
    ``target``, ``up`` is the image's up), or ``view_matrix`` (16 numbers, row-major, world -> camera;
    Blender's ``camera.matrix_world.inverted()``), and ``fov`` (vertical, degrees) unless
    ``"projection": "orthographic"``.

    Raises:
        ParameterError: a missing, too large or malformed file, numbers that are not finite, a degenerate
            ``eye``/``target``/``up``, a ``view_matrix`` that is not a rigid transform.
    """
    p = Path(path)
    if not p.is_file():
        raise ParameterError(f"{p}: no such camera file")
    size = p.stat().st_size
    if size > MAX_CAMERA_FILE_BYTES:
        raise ParameterError(f"{p}: expected a camera file of at most {MAX_CAMERA_FILE_BYTES} bytes, got {size}")
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{p}: expected a JSON camera file ({type(exc).__name__}: {exc})") from None
    if not isinstance(data, dict):
        raise ParameterError(
            f"{p}: expected a JSON object with eye/target/up/fov or view_matrix/fov, got {type(data).__name__}"
        )

    def numbers(key: str, n: int) -> np.ndarray:
        v = data.get(key)
        try:
            a = np.asarray(v, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise ParameterError(f"{p}: {key}: expected {n} numbers, got {v!r}") from None
        if a.size != n or not np.isfinite(a).all():
            raise ParameterError(f"{p}: {key}: expected {n} finite numbers, got {v!r}")
        return a

    projection = data.get("projection", "perspective")
    if projection not in ("perspective", "orthographic"):
        raise ParameterError(f"{p}: projection: expected 'perspective' or 'orthographic', got {projection!r}")
    fov = None
    if projection == "perspective":
        fov = float(numbers("fov", 1)[0])
        if not 0 < fov < 180:
            raise ParameterError(f"{p}: fov: expected a vertical field of view in (0, 180) degrees, got {fov}")
    if "view_matrix" in data:
        m = numbers("view_matrix", 16).reshape(4, 4)
        r = m[:3, :3]
        if np.abs(r @ r.T - np.eye(3)).max() > 1e-3 or np.abs(m[3] - [0, 0, 0, 1]).max() > 1e-6:
            raise ParameterError(
                f"{p}: view_matrix: expected a rigid world -> camera transform (an orthonormal "
                "rotation and a translation, last row 0 0 0 1)"
            )
        return {"view_matrix": m, "fov": fov}
    missing = [k for k in ("eye", "target", "up") if k not in data]
    if missing:
        raise ParameterError(f"{p}: expected eye, target and up (or view_matrix), missing {missing}")
    eye, target, up = numbers("eye", 3), numbers("target", 3), numbers("up", 3)
    fwd = target - eye
    if np.linalg.norm(fwd) < 1e-12:
        raise ParameterError(f"{p}: eye and target: expected two different points, got {eye.tolist()} twice")
    f = fwd / np.linalg.norm(fwd)
    side = np.cross(f, up)
    if np.linalg.norm(side) < 1e-9 * max(float(np.linalg.norm(up)), 1e-300) or not math.isfinite(
        float(np.linalg.norm(side))
    ):
        raise ParameterError(f"{p}: up: expected a direction not parallel to target - eye, got {up.tolist()}")
    s_ = side / np.linalg.norm(side)
    u = np.cross(s_, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s_, u, -f  # camera space: +X right, +Y up, looking down -Z
    m[:3, 3] = -m[:3, :3] @ eye
    return {"view_matrix": m, "fov": fov}


def read_image_array(path: str | Path, key: str | None = None) -> tuple[np.ndarray, str]:
    """``(array (H, W, C) float32, stored)`` from a PNG, EXR, ``.npy`` or ``.npz`` file.

    ``stored`` is ``"uint8"`` / ``"uint16"`` (PNG: values scaled to ``[0, 1]``) or ``"float"``
    (EXR, numpy: values as stored; numpy arrays of shape ``(H, W)``, ``(H, W, C)`` or
    ``(C, H, W)`` with C <= 4 are returned channels-last).
    """
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"{path}: no such file")
    suffix = path.suffix.lower()
    if suffix == ".png":
        return _read_png(path)
    if suffix == ".exr":
        return _read_exr(path), "float"
    if suffix in (".npy", ".npz"):
        try:
            data: Any = np.load(path, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001
            raise ParameterError(f"{path}: not a readable numpy file ({exc})") from None
        if suffix == ".npz":
            files = list(data.files)
            if key is None and len(files) != 1:
                raise ParameterError(f"{path}: expected one array or a key, got arrays {files}")
            k = key or files[0]
            if k not in files:
                raise ParameterError(f"{path}: no array {k!r} (has {files})")
            data = data[k]
        a = np.asarray(data)
        if a.dtype.kind not in "fiub":
            raise ParameterError(f"{path}: expected a numeric array, got dtype {a.dtype}")
        a = a.astype(np.float32)
        if a.ndim == 2:
            a = a[..., None]
        elif a.ndim == 3 and a.shape[0] <= 4 and a.shape[-1] > 4:
            a = a.transpose(1, 2, 0)
        elif a.ndim == 4 and a.shape[0] == 1:
            a = a[0].transpose(1, 2, 0) if a.shape[1] <= 4 else a[0]
        if a.ndim != 3:
            raise ParameterError(f"{path}: expected an image array (H, W[, C]), got shape {a.shape}")
        return a, "float"
    raise ParameterError(f"{path}: expected a .png, .exr, .npy or .npz file, got {suffix or 'no suffix'}")
