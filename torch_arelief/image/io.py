"""Reading the images a renderer writes: 8/16-bit PNG, float EXR, ``.npy`` / ``.npz``.

Every reader returns a float32 numpy array ``(H, W, C)`` and what the file
held (``"uint8"``, ``"uint16"`` or ``"float"``), so the caller knows whether the
values are an unsigned encoding (``[0, 1]``) or signed floats.

- PNG: 8-bit through Pillow; 16-bit grey through Pillow; 16-bit RGB(A) and
  grey + alpha through a small decoder here (Pillow reads those as 8-bit),
  non-interlaced, all five scanline filters (Avg and Paeth rows run in Python:
  a few seconds for a 1024² image that uses them).
- EXR: through the ``OpenEXR`` package (extra ``exr``), channels
  ``R, G, B[, A]`` or one of ``Z``, ``Y``, ``R``, ``depth``.
- ``.npy``: the array; ``.npz``: the array named by ``key`` or the only one.
"""
from __future__ import annotations

import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from ..checks import require
from ..errors import ParameterError
from ..imageio import check_image_size, open_image

__all__ = ["read_image_array", "write_png16"]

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
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind = data[pos + 4:pos + 8]
        body = data[pos + 8:pos + 8 + n]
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
    path.write_bytes(_PNG_SIG + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 16, ctype, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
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


def _read_exr(path: Path) -> np.ndarray:
    exr = require("OpenEXR", "exr", "reading EXR files")
    try:
        with exr.File(str(path), separate_channels=True) as f:
            ch = {k: np.asarray(v.pixels, dtype=np.float32) for k, v in f.channels().items()}
    except Exception as exc:  # noqa: BLE001 - the reader's own errors vary by version
        raise ParameterError(f"{path}: not a readable EXR file ({exc})") from None
    for names in (("R", "G", "B", "A"), ("R", "G", "B"), ("X", "Y", "Z")):
        if all(n in ch for n in names):
            return np.stack([ch[n] for n in names], -1)
    for n in ("Z", "depth", "Depth", "Y", "R", "V"):
        if n in ch:
            return ch[n][..., None]
    if len(ch) == 1:
        return next(iter(ch.values()))[..., None]
    raise ParameterError(f"{path}: cannot tell which EXR channels to read (has {sorted(ch)})")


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
