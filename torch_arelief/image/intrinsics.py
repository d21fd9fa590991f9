"""What an image-space computation needs to know of the camera: its intrinsics.

A G-buffer source that is not this library's rasterizer (a network, a game
engine, Blender, a depth sensor) knows at most its projection, its field of
view or focal length, and for an orthographic view how many world units a
pixel covers. :class:`Intrinsics` holds exactly that, resolved per image size
so one value serves every resolution (and dynamic ONNX shapes).

Pixel ``(column j, row i)`` has its centre at ``(u, v) = (j + 0.5, i + 0.5)``
(row 0 at the top, as the rasterizer). Camera space is right-handed, looks
down -Z, +Y up. A perspective pixel's viewing ray is, up to scale,

    rho(u, v) = ((u - cx) / fx, (cy - v) / fy, -1)

(the point at depth ``d`` is ``d * rho``); an orthographic view has the ray
``(0, 0, -1)`` everywhere and a pixel of ``pixel_size`` world units (1 when
unknown: then lengths are in pixels).

``camera=`` in :mod:`torch_arelief.image` accepts ``None`` (orthographic, pixel
units), an :class:`Intrinsics`, or a :class:`~torch_arelief.Camera` (its
``fov_y`` / ``ortho_height``; the principal point is the image centre, as the
rasterizer renders).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..checks import _as_float, check_positive
from ..errors import DTypeError, ParameterError

__all__ = ["Intrinsics", "as_intrinsics", "CameraLike"]

#: ``None``, an :class:`Intrinsics` or a :class:`~torch_arelief.Camera`.
CameraLike = Any


@dataclass(frozen=True)
class Intrinsics:
    """Camera intrinsics of an image, in pixels.

    Build with :meth:`perspective` (vertical field of view), :meth:`pinhole`
    (focal lengths and principal point in pixels), :meth:`orthographic` or
    :meth:`from_camera`. Unset principal points are the image centre.

    Attributes:
        projection: ``"perspective"`` or ``"orthographic"``.
        fov_y: vertical field of view in degrees (perspective, when ``fy`` is unset).
        fx, fy: focal lengths in pixels (perspective); ``fx`` defaults to ``fy`` (square pixels).
        cx, cy: principal point in pixels (``None``: ``W / 2``, ``H / 2``).
        pixel_size: world units per pixel (orthographic; ``None``: unknown, lengths in pixels).
        ortho_height: full view height in world units (orthographic; gives
            ``pixel_size = ortho_height / H``).

    Example:
        >>> round(Intrinsics.perspective(90.0).resolve(100, 100)["fy"], 9)
        50.0
    """

    projection: str = "orthographic"
    fov_y: float | None = None
    fx: float | None = None
    fy: float | None = None
    cx: float | None = None
    cy: float | None = None
    pixel_size: float | None = None
    ortho_height: float | None = None

    def __post_init__(self) -> None:
        if self.projection not in ("perspective", "orthographic"):
            raise ParameterError(f"projection: expected 'perspective' or 'orthographic', got {self.projection!r}")
        if self.projection == "perspective":
            if self.fov_y is None and self.fy is None:
                raise ParameterError(
                    "Intrinsics: a perspective camera needs fov_y (degrees) or fy (pixels), got neither"
                )
            if self.fov_y is not None:
                v = _as_float(self.fov_y, "fov_y")
                if not 0.0 < v < 180.0:
                    raise ParameterError(f"fov_y: expected degrees in (0, 180), got {v}")
            for name in ("fx", "fy"):
                if getattr(self, name) is not None:
                    check_positive(getattr(self, name), name)
        for name in ("cx", "cy"):
            if getattr(self, name) is not None:
                _as_float(getattr(self, name), name)
        for name in ("pixel_size", "ortho_height"):
            if getattr(self, name) is not None:
                check_positive(getattr(self, name), name)

    # ---------------------------------------------------------------- build
    @classmethod
    def perspective(cls, fov_y: float = 40.0, *, cx: float | None = None, cy: float | None = None) -> Intrinsics:
        """A pinhole camera of vertical field of view ``fov_y`` degrees (square pixels)."""
        return cls("perspective", fov_y=fov_y, cx=cx, cy=cy)

    @classmethod
    def pinhole(
        cls, fx: float, fy: float | None = None, cx: float | None = None, cy: float | None = None
    ) -> Intrinsics:
        """A pinhole camera from focal lengths and principal point in pixels (OpenCV's ``K``)."""
        return cls("perspective", fx=fx, fy=fx if fy is None else fy, cx=cx, cy=cy)

    @classmethod
    def orthographic(cls, pixel_size: float | None = None, *, ortho_height: float | None = None) -> Intrinsics:
        """An orthographic view; ``pixel_size`` or ``ortho_height`` give world units (else pixels)."""
        return cls("orthographic", pixel_size=pixel_size, ortho_height=ortho_height)

    @classmethod
    def from_camera(cls, camera: Any) -> Intrinsics:
        """The intrinsics of a :class:`~torch_arelief.Camera` (image-centred principal point)."""
        if camera.projection == "orthographic":
            return cls.orthographic(ortho_height=camera.ortho_height)
        return cls.perspective(camera.fov_y)

    # -------------------------------------------------------------- resolve
    @property
    def is_orthographic(self) -> bool:
        return self.projection == "orthographic"

    @property
    def has_scale(self) -> bool:
        """Whether an orthographic view knows its pixel size in world units."""
        return self.pixel_size is not None or self.ortho_height is not None

    def resolve(self, height: Any, width: Any) -> dict[str, Any]:
        """Pixel-unit numbers for an image of ``height x width``.

        Returns ``{"fx", "fy", "cx", "cy"}`` (perspective) or ``{"sx", "sy"}``
        (orthographic, world units per pixel; 1 when unknown). ``height`` and
        ``width`` may be symbolic sizes (while exporting).
        """
        if self.is_orthographic:
            if self.pixel_size is not None:
                s: Any = float(self.pixel_size)
            elif self.ortho_height is not None:
                s = float(self.ortho_height) / height
            else:
                s = 1.0
            return {"sx": s, "sy": s}
        if self.fy is not None:
            fy: Any = float(self.fy)
        else:
            fy = height * (0.5 / math.tan(math.radians(float(self.fov_y)) / 2.0))  # type: ignore[arg-type]
        fx = float(self.fx) if self.fx is not None else fy
        cx = float(self.cx) if self.cx is not None else width * 0.5
        cy = float(self.cy) if self.cy is not None else height * 0.5
        return {"fx": fx, "fy": fy, "cx": cx, "cy": cy}


def as_intrinsics(camera: CameraLike) -> Intrinsics:
    """``None`` -> orthographic in pixels; an :class:`Intrinsics` as is; a ``Camera`` -> its intrinsics."""
    if camera is None:
        return Intrinsics()
    if isinstance(camera, Intrinsics):
        return camera
    if hasattr(camera, "projection") and hasattr(camera, "fov_y") and hasattr(camera, "view_matrix"):
        return Intrinsics.from_camera(camera)
    raise DTypeError(f"camera: expected None, an Intrinsics or a Camera, got {type(camera).__name__}")
