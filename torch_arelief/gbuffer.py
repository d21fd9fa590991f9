"""The G-buffer: the one structure every G-buffer source returns."""

from __future__ import annotations

import dataclasses
import io
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import torch

from .atomic import atomic_write
from .checks import (
    check_float,
    check_image_pixels,
    check_input_file,
    check_output_path,
    check_same_device,
    check_same_dtype,
    check_shape,
    check_tensor,
    clean_pixels,
)
from .errors import AReliefError, DeviceError, DTypeError, GBufferFileError, ParameterError, ShapeError
from .image.source import gbuffer_fields_from_images

__all__ = ["GBuffer", "unpack", "MAX_GBUFFER_BYTES", "MAX_GBUFFER_ARRAYS"]

#: Most bytes a G-buffer file may unpack to (its arrays' total): a small ``.npz`` must not
#: inflate into many GB before anything is checked.
MAX_GBUFFER_BYTES = 2 * 1024**3
#: Most arrays a G-buffer file may hold (5 fields and the extras).
MAX_GBUFFER_ARRAYS = 64
#: The fields :meth:`GBuffer.save` writes under their own names (extras get the prefix ``extra_``).
_FIELDS = ("normal", "convexity", "depth", "position", "mask")
_EXTRA = "extra_"


@dataclass(frozen=True)
class GBuffer:
    """Per-pixel geometry of a rendered view, channels first, row 0 at the top.

    Every field is a tensor of shape ``(B, C, H, W)`` on one device with one
    floating dtype. Camera space is right-handed: the camera looks down -Z and
    +Y is up (see ``shared/DESIGN.md``).

    Attributes:
        normal: ``(B, 3, H, W)`` camera-space unit normal; front-facing
            surfaces have ``n_z > 0``. Exactly 0 on background pixels.
        convexity: ``(B, 2, H, W)`` convexity direction ``D = K / |K|`` with
            ``K = (k1, k2)``, ``k1 >= k2``, convex positive; ``(0, 0)`` on
            planar regions (``|K|`` below the planar threshold) and on the
            background.
        depth: ``(B, 1, H, W)`` positive distance along the view axis (-Z), in
            mesh units; 0 on the background.
        position: ``(B, 3, H, W)`` camera-space position in mesh units; 0 on
            the background.
        mask: ``(B, 1, H, W)`` coverage: 1 on foreground, 0 on background
            (fractional on anti-aliased silhouettes).
        extras: further named per-pixel attributes, each ``(B, C, H, W)``,
            0 on the background. The rasterizer fills ``"curvature"``
            (``(B, 2, H, W)``: interpolated ``k1, k2`` in inverse mesh units)
            and, when asked, ``"smoothed_normals"`` (``(B, 3 * (b + 1), H, W)``,
            camera space, finest scale first).
    """

    normal: torch.Tensor
    convexity: torch.Tensor
    depth: torch.Tensor
    position: torch.Tensor
    mask: torch.Tensor
    extras: Mapping[str, torch.Tensor] = field(default_factory=dict)

    def __post_init__(self) -> None:
        b = check_shape(self.normal, ["B", "3", "H", "W"], "GBuffer.normal")
        B, H, W = b["B"], b["H"], b["W"]
        check_float(self.normal, "GBuffer.normal")
        for name, ch in (("convexity", 2), ("depth", 1), ("position", 3), ("mask", 1)):
            t = getattr(self, name)
            check_shape(t, [str(B), str(ch), str(H), str(W)], f"GBuffer.{name}")
            check_float(t, f"GBuffer.{name}")
        extras = dict(self.extras)
        for k, t in extras.items():
            check_tensor(t, f"GBuffer.extras[{k!r}]")
            if t.dim() != 4 or t.shape[0] != B or t.shape[2:] != (H, W):
                raise ShapeError(f"GBuffer.extras[{k!r}]: expected shape ({B}, C, {H}, {W}), got {tuple(t.shape)}")
        check_same_dtype(
            normal=self.normal,
            convexity=self.convexity,
            depth=self.depth,
            position=self.position,
            mask=self.mask,
        )
        check_same_device(
            normal=self.normal,
            convexity=self.convexity,
            depth=self.depth,
            position=self.position,
            mask=self.mask,
            **{f"extras[{k!r}]": v for k, v in extras.items()},
        )
        object.__setattr__(self, "extras", extras)

    # ------------------------------------------------------------------ build
    @classmethod
    def from_tensors(
        cls,
        normal: torch.Tensor,
        convexity: torch.Tensor | None = None,
        mask: torch.Tensor | None = None,
        depth: torch.Tensor | None = None,
        position: torch.Tensor | None = None,
        **extras: torch.Tensor,
    ) -> GBuffer:
        """Build a G-buffer from user tensors; missing fields are derived or zero.

        ``mask`` defaults to the pixels whose normal is non-zero; ``convexity``,
        ``depth`` and ``position`` default to zeros. Tensors of shape
        ``(C, H, W)`` get a batch dimension.
        """

        def batched(t: torch.Tensor | None, name: str) -> torch.Tensor | None:
            if t is None:
                return None
            check_tensor(t, name)
            return t.unsqueeze(0) if t.dim() == 3 else t

        normal = batched(normal, "normal")  # type: ignore[assignment]
        check_shape(normal, ["B", "3", "H", "W"], "normal")
        B, _, H, W = normal.shape
        z = lambda c: normal.new_zeros(B, c, H, W)  # noqa: E731
        mask = batched(mask, "mask")
        if mask is None:
            mask = (normal.abs().sum(1, keepdim=True) > 0).to(normal.dtype)
        return cls(
            normal=normal,
            convexity=batched(convexity, "convexity") if convexity is not None else z(2),
            depth=batched(depth, "depth") if depth is not None else z(1),
            position=batched(position, "position") if position is not None else z(3),
            mask=mask,
            extras={k: batched(v, k) for k, v in extras.items()},  # type: ignore[misc]
        )

    @classmethod
    def from_images(
        cls,
        normal: Any = None,
        depth: Any = None,
        mask: Any = None,
        camera: Any = None,
        **options: Any,
    ) -> GBuffer:
        """A full G-buffer from another renderer's normal and/or depth passes (no mesh).

        ``convexity`` is D from the image-space principal curvatures
        (:func:`torch_arelief.image.image_convexity`) and ``extras["curvature"]``
        the curvatures themselves; a depth map alone first gets its normals
        (:func:`torch_arelief.image.normals_from_depth`).

        Args:
            normal: normal map: a path (8/16-bit ``.png``, half/float ``.exr`` with the
                ``exr`` extra, single-layer or a renderer's multilayer / multi-part file,
                ``.npy``/``.npz``), a numpy array (channels-last ``(H, W, 3|4)``) or a
                tensor (``(B, 3|4, H, W)`` or ``(3|4, H, W)``; bfloat16 / float16 from a
                network too). PNG and integer arrays are unsigned encodings
                (``n = 2 v - 1``), floats are signed normals. A 4th channel is the
                coverage. A multilayer EXR (Blender's ``ViewLayer.Normal.X/Y/Z``,
                ``ViewLayer.Depth.Z``, ``ViewLayer.Combined.A``) also gives the depth and
                the coverage when ``depth`` / ``mask`` are ``None``.
            depth: depth map (same forms; 1 channel): positive distance along the
                view axis, times ``depth_scale``; 0, non-finite or ``>= far`` is background.
            mask: coverage (same forms); default: the alpha channel, else the pixels
                with a near-unit normal (and a positive finite depth).
            camera: ``None`` (orthographic, pixel units), an
                :class:`~torch_arelief.image.Intrinsics` or a :class:`~torch_arelief.Camera`.
            **options: ``passes`` (``{"normal"|"depth"|"alpha": NAME}``: EXR pass names),
                ``origin`` (``"top"``, or ``"bottom"`` for an OpenGL read-back), ``far``
                (default :data:`~torch_arelief.defaults.FAR_DEPTH`), ``coverage_tolerance``,
                ``facing_check`` (False: accept a map much of which faces away), ``messages``,
                ``normal_space`` (``"camera"`` or ``"world"``, which needs
                ``view_matrix`` (world -> camera) or a Camera), ``convention``
                (``"gl"``: green = +Y up; ``"dx"``: green = +Y down), ``encoding``
                (``"auto"``, ``"unit"``, ``"signed"``), ``depth_scale``, ``normalize``
                (renormalise instead of rejecting non-unit normals), ``tolerance``,
                ``sigma`` (pre-smoothing for 8-bit maps), ``planar_threshold``,
                ``grazing``, ``depth_jump``, ``dtype``, ``device``, ``curvature``
                (False: no D, which the style modules then compute themselves); see
                :func:`torch_arelief.image.source.gbuffer_fields_from_images`.

        Returns:
            The G-buffer, in ``dtype`` (default: the dtype of the floating tensor inputs,
            float32 for files and arrays; computed in float64 whatever it is).

        Raises:
            ShapeError: wrong channel counts, mismatched sizes.
            ParameterError: non-unit normals (beyond the coverage allowance at
                antialiased edges), negative depth, a world-space map without a view
                matrix, normals that evidently are not in camera space (much of the
                foreground facing away: a world-space map given as camera space),
                silhouette normals pointing inwards (bottom-up rows or a DirectX green
                channel), a missing EXR pass, unreadable files; each names the fix.

        Warns:
            InputWarning: a map a few percent of which faces away; a flat-shaded map.

        Example:
            >>> n = torch.zeros(3, 8, 8); n[2] = 1
            >>> GBuffer.from_images(n).convexity.shape
            torch.Size([1, 2, 8, 8])
        """
        return cls(**gbuffer_fields_from_images(normal, depth, mask, camera, **options))

    # -------------------------------------------------------------------- I/O
    def save(self, path: str | os.PathLike[str] | BinaryIO) -> Path | BinaryIO:
        """Write the G-buffer as a compressed ``.npz``; read it back with :meth:`load`.

        Every field is stored as a float32 array under its own name, each extra
        as ``extra_<name>``. A path is written atomically (a temporary file beside
        it, flushed to disk, renamed over it), so a reader never sees half a file;
        a binary file object (``io.BytesIO``) is written in place.

        Args:
            path: a file name ending in ``.npz``, or a writable binary file object.

        Returns:
            The path written (or the file object).

        Raises:
            GBufferFileError: the name does not end in ``.npz`` or is a folder.
            DTypeError: ``path`` is neither a path nor a binary file object.

        Example:
            >>> import tempfile, pathlib
            >>> n = torch.zeros(3, 4, 6); n[2] = 1
            >>> p = GBuffer.from_tensors(n).save(pathlib.Path(tempfile.mkdtemp()) / "g.npz")
            >>> GBuffer.load(p).normal.shape
            torch.Size([1, 3, 4, 6])
        """
        arrays = {f: getattr(self, f).detach().cpu().float().numpy() for f in _FIELDS}
        arrays.update({f"{_EXTRA}{k}": v.detach().cpu().float().numpy() for k, v in self.extras.items()})
        if hasattr(path, "write") and not isinstance(path, (str, os.PathLike)):
            np.savez_compressed(path, **arrays)  # type: ignore[arg-type]
            return path  # type: ignore[return-value]
        dest = check_output_path(path, (".npz",), "path", GBufferFileError)
        with atomic_write(dest) as tmp:
            np.savez_compressed(tmp, **arrays)
        return dest

    @classmethod
    def load(cls, path: str | os.PathLike[str] | bytes) -> GBuffer:
        """Read a G-buffer written by :meth:`save` (``arelief gbuffer``, ``arelief batch --gbuffers``).

        Hostile files are refused before any array is decoded: no pickles
        (``allow_pickle=False``), at most :data:`MAX_GBUFFER_ARRAYS` arrays and
        :data:`MAX_GBUFFER_BYTES` bytes unpacked, floating-point arrays only; the
        size is bounded like any image (:func:`~torch_arelief.checks.check_image_pixels`).

        Args:
            path: an ``.npz`` file, or its bytes.

        Returns:
            The :class:`GBuffer` (float32, CPU), extras included.

        Raises:
            GBufferFileError: missing or unreadable file, not an ``.npz`` archive,
                missing ``normal``/``mask``, too many or too large arrays, a
                non-float array, no foreground pixel.
            ShapeError, DTypeError: arrays of the wrong shape (named with the file).
        """
        if isinstance(path, (bytes, bytearray, memoryview)):
            name, src = "G-buffer bytes", io.BytesIO(bytes(path))
        else:
            src = check_input_file(path, "G-buffer file (.npz)", GBufferFileError)
            name = str(src)
        try:
            data = np.load(src, allow_pickle=False)
        except Exception as exc:  # noqa: BLE001 - any reader failure is "not a G-buffer file"
            raise GBufferFileError(f"{name}: not a readable .npz G-buffer ({type(exc).__name__}: {exc})") from None
        if not hasattr(data, "files"):  # a bare .npy
            raise GBufferFileError(f"{name}: not a G-buffer: expected an .npz archive of named arrays, got one array")
        with data:
            infos = data.zip.infolist()
            if len(infos) > MAX_GBUFFER_ARRAYS:
                raise GBufferFileError(f"{name}: expected at most {MAX_GBUFFER_ARRAYS} arrays, got {len(infos)}")
            missing = [f for f in ("normal", "mask") if f not in data.files]
            if missing:
                raise GBufferFileError(f"{name}: not a G-buffer: missing arrays {missing} (has {sorted(data.files)})")
            total = sum(i.file_size for i in infos)
            if total > MAX_GBUFFER_BYTES:
                raise GBufferFileError(
                    f"{name}: expected at most {MAX_GBUFFER_BYTES} bytes of arrays, the file unpacks to {total}"
                )
            try:
                arrays = {k: data[k] for k in data.files}
            except Exception as exc:  # noqa: BLE001 - a corrupt member, an object array, ...
                raise GBufferFileError(f"{name}: not a readable .npz G-buffer ({type(exc).__name__}: {exc})") from None
        for k, a in arrays.items():
            if a.dtype.kind != "f":
                raise GBufferFileError(f"{name}: array {k!r}: expected floating-point values, got dtype {a.dtype}")
        t = {k: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32)) for k, a in arrays.items()}
        extras = {k[len(_EXTRA) :]: v for k, v in t.items() if k.startswith(_EXTRA)}
        try:
            gb = cls.from_tensors(
                t["normal"],
                convexity=t.get("convexity"),
                mask=t.get("mask"),
                depth=t.get("depth"),
                position=t.get("position"),
                **extras,
            )
        except GBufferFileError:
            raise
        except AReliefError as exc:  # typed errors from the checks; name the file in front of them
            raise type(exc)(f"{name}: {exc}") from None
        h, w = gb.size
        check_image_pixels(h, w, f"{name}: size")
        # A G-buffer with no usable pixel would shade to a uniform background: say so instead.
        _, mask = clean_pixels(gb.normal, gb.mask)
        if not bool((mask > 0).any()):
            bad = int((~torch.isfinite(gb.normal)).any(dim=1).sum())
            why = f" ({bad} pixels have NaN/inf normals, which count as background)" if bad else ""
            raise GBufferFileError(f"{name}: the G-buffer has no foreground pixel (mask > 0 with a finite normal){why}")
        return gb

    # ------------------------------------------------------------- properties
    @property
    def batch_size(self) -> int:
        return int(self.normal.shape[0])

    @property
    def size(self) -> tuple[int, int]:
        """``(H, W)``."""
        return int(self.normal.shape[2]), int(self.normal.shape[3])

    @property
    def device(self) -> torch.device:
        return self.normal.device

    @property
    def dtype(self) -> torch.dtype:
        return self.normal.dtype

    # ------------------------------------------------------------- transforms
    def _map(self, fn: Any) -> GBuffer:
        return GBuffer(
            **{f.name: fn(getattr(self, f.name)) for f in dataclasses.fields(self) if f.name != "extras"},
            extras={k: fn(v) for k, v in self.extras.items()},
        )

    def to(self, *args: Any, **kwargs: Any) -> GBuffer:
        """Like ``Tensor.to``: move / cast every field."""
        return self._map(lambda t: t.to(*args, **kwargs))

    def detach(self) -> GBuffer:
        return self._map(lambda t: t.detach())

    def __getitem__(self, index: int | slice) -> GBuffer:
        """Select batch items; an int keeps the batch dimension (size 1)."""
        if isinstance(index, int):
            index = slice(index, index + 1 if index != -1 else None)
        return self._map(lambda t: t[index])

    @staticmethod
    def cat(buffers: list[GBuffer]) -> GBuffer:
        """Concatenate along the batch dimension."""
        if not buffers:
            raise ShapeError("GBuffer.cat: expected at least one GBuffer, got none")
        for i, g in enumerate(buffers):
            if not isinstance(g, GBuffer):
                raise DTypeError(f"GBuffer.cat: buffers[{i}]: expected a GBuffer, got {type(g).__name__}")
        first = buffers[0]
        keys = set(first.extras)
        for g in buffers[1:]:
            if set(g.extras) != keys:
                raise ShapeError(f"GBuffer.cat: extras differ: {sorted(keys)} vs {sorted(g.extras)}")
        for i, g in enumerate(buffers[1:], start=1):
            if g.size != first.size:
                raise ShapeError(f"GBuffer.cat: buffers[{i}]: expected size (H, W) = {first.size}, got {g.size}")
            if g.device != first.device:
                raise DeviceError(f"GBuffer.cat: buffers[{i}] is on {g.device} but buffers[0] is on {first.device}")
            if g.dtype != first.dtype:
                raise DTypeError(f"GBuffer.cat: buffers[{i}] has dtype {g.dtype} but buffers[0] has {first.dtype}")
            for k in keys:
                if g.extras[k].shape[1] != first.extras[k].shape[1]:
                    raise ShapeError(
                        f"GBuffer.cat: extras[{k!r}]: expected {first.extras[k].shape[1]} channels "
                        f"(as buffers[0]), got {g.extras[k].shape[1]} in buffers[{i}]"
                    )
        return GBuffer(
            **{
                f.name: torch.cat([getattr(g, f.name) for g in buffers])
                for f in dataclasses.fields(first)
                if f.name != "extras"
            },
            extras={k: torch.cat([g.extras[k] for g in buffers]) for k in keys},
        )


def unpack(inputs: tuple[Any, ...], names: tuple[str, ...]) -> tuple[Any, ...]:
    """The fields ``names`` of a module's positional inputs: ``(gbuffer,)`` (its fields, then its
    extras), or exactly those tensors in that order. The one unpacking of every module.

    Raises:
        DTypeError: neither a G-buffer nor ``len(names)`` tensors (a non-tensor among them).
        ParameterError: a G-buffer without an extra field ``names`` asks for.
    """
    if len(inputs) == 1 and isinstance(inputs[0], GBuffer):
        g = inputs[0]
        missing = [n for n in names if not hasattr(g, n) and n not in g.extras]
        if missing:
            raise ParameterError(
                f"gbuffer: expected the fields {list(names)}, but extras has no {missing} (it has {sorted(g.extras)})"
            )
        return tuple(getattr(g, n) if hasattr(g, n) else g.extras[n] for n in names)
    if len(inputs) != len(names):
        raise DTypeError(
            f"expected a GBuffer or {len(names)} tensors ({', '.join(names)}), got {len(inputs)} arguments"
        )
    for n, t in zip(names, inputs):
        check_tensor(t, n)
    return inputs
