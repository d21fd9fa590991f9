"""Cameras and lights, in the project's one set of conventions.

World and camera space are right-handed. Camera space has the eye at the
origin, looks down **-Z**, with **+Y up** and **+X right** on the image. The
matrices are plain ``numpy.float64`` ``(4, 4)`` arrays in the column-vector
convention (``p_cam = V @ [p_world, 1]``); the rasterizer converts them to
float32 for OpenGL in one place. Angles are in **degrees** everywhere.

Depth is the positive distance along the view axis, ``-z_cam``; ``near`` and
``far`` are such distances (both > 0 for both projections, ``near < far``).
A vertical field of view (``fov_y``) or view height (``ortho_height``) is
fixed, so an image of aspect ``W / H`` widens horizontally and never squashes.

A :class:`Light` is a camera-space direction pointing from the surface
towards the light (the ``l`` of ``n . l``), unit length.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

from .. import defaults
from ..checks import _as_float, check_positive
from ..errors import DTypeError, MeshError, ParameterError

__all__ = ["Camera", "Light", "Projection", "UP_AXES", "up_rotation", "side_yaw"]

Projection = Literal["perspective", "orthographic"]
_PROJECTIONS = ("perspective", "orthographic")

# World -> "view frame" rotations for Camera.fit(up=...): signed axis permutations (det +1)
# that send the named up axis to +Y and the named front to +Z (the side the eye sits on at
# yaw = pitch = 0). Y up looks from +Z (OpenGL, the Stanford scans, most OBJ); Z up looks
# from -Y (Blender's front view, most scans and CAD files); X up from +Z.
_UP_ROTATIONS: dict[str, tuple[tuple[int, int, int], ...]] = {
    "y": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "-y": ((1, 0, 0), (0, -1, 0), (0, 0, -1)),
    "z": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),
    "-z": ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
    "x": ((0, -1, 0), (1, 0, 0), (0, 0, 1)),
    "-x": ((0, 1, 0), (-1, 0, 0), (0, 0, 1)),
}
#: The world axes :meth:`Camera.fit` accepts as the mesh's up (``--up`` on the command line).
UP_AXES = tuple(_UP_ROTATIONS)


def up_rotation(up: str) -> np.ndarray:
    """``(3, 3)`` rotation ``R`` taking world coordinates to the view frame of ``Camera.fit(up=up)``.

    ``R`` maps the world axis ``up`` to +Y and the front to +Z: for ``"y"`` the
    identity; for ``"z"`` ``(x, y, z) -> (x, z, -y)``, so the front view of a
    Z-up file looks from -Y (as Blender's does); ``"-y"``, ``"-z"`` are the
    same turned upside down; ``"x"`` and ``"-x"`` keep +Z as the front.

    Raises:
        ParameterError: ``up`` is not one of :data:`UP_AXES`.
    """
    key = up.strip().lower() if isinstance(up, str) else up
    if key not in _UP_ROTATIONS:
        raise ParameterError(f"up: expected one of {', '.join(UP_AXES)}, got {up!r}")
    return np.array(_UP_ROTATIONS[key], dtype=np.float64)


def _points(mesh: Any, what: str) -> np.ndarray:
    """A mesh's (or a point array's) finite ``(V, 3)`` float64 vertices, or :class:`MeshError`."""
    pts = np.asarray(getattr(mesh, "vertices", mesh), dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise MeshError(f"{what}: expected a mesh or (V, 3) points, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise MeshError(f"{what}: the mesh has non-finite vertex coordinates")
    return pts


def side_yaw(mesh: Any, up: str = "y", ratio: float = defaults.SIDE_VIEW_RATIO) -> float:
    """The yaw of :meth:`Camera.fit` whose view axis runs across the mesh's longest horizontal extent.

    The default view keeps the mesh's up axis and looks from +Z (yaw 0) at its own
    axes; an elongated mesh lying along Z would then be seen end-on (a 2 x 2 x 3
    capsule along Z is a disc). When the extent along the view frame's Z exceeds
    ``ratio`` times the extent along X, the view turns by 90 degrees (from +X), so the
    long side faces the camera. ``ratio > 1`` keeps the front view of meshes that are
    about as deep as wide (statues, busts: their front faces +Z by convention).

    Args:
        mesh: a :class:`~torch_arelief.Mesh` or ``(V, 3)`` points.
        up: the mesh's up axis (:func:`up_rotation`).
        ratio: how much deeper than wide a mesh must be to be turned (default
            :data:`torch_arelief.defaults.SIDE_VIEW_RATIO`).

    Returns:
        0.0 or 90.0 (degrees).

    Example:
        >>> side_yaw(np.array([[0.0, 0.0, -1.5], [1.0, 1.0, 1.5], [-1.0, -1.0, 0.0]]))  # long along Z
        90.0
    """
    pts = _points(mesh, "side_yaw")
    ratio = check_positive(ratio, "ratio")
    view = pts @ up_rotation(up).T
    extent = view.max(axis=0) - view.min(axis=0)
    return 90.0 if extent[2] > ratio * extent[0] else 0.0


def _vec3(value: Any, name: str) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        value = value.detach().cpu().numpy()
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DTypeError(f"{name}: expected 3 numbers, got {value!r}") from None
    if v.shape != (3,):
        raise ParameterError(f"{name}: expected 3 numbers (shape (3,)), got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ParameterError(f"{name}: expected finite numbers, got {v.tolist()}")
    return v.copy()


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if not n > 1e-12:
        raise ParameterError(f"{name}: expected a non-zero direction, got {v.tolist()}")
    return v / n


def _check_projection(projection: Any) -> str:
    if projection not in _PROJECTIONS:
        raise ParameterError(f"projection: expected one of {_PROJECTIONS}, got {projection!r}")
    return str(projection)


def _check_fov(fov_y: Any) -> float:
    v = _as_float(fov_y, "fov_y")
    if not 0.0 < v < 180.0:
        raise ParameterError(f"fov_y: expected degrees in (0, 180), got {v}")
    return v


def _spherical(yaw: float, pitch: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit offset from the target to the eye, and the matching up vector.

    ``yaw = pitch = 0`` puts the eye on +Z looking down -Z with +Y up, so the
    world axes read as the camera axes. The up vector is the derivative of the
    offset with respect to pitch, which stays perpendicular to the view even
    at ``pitch = +-90`` (a top view), where a fixed world up would degenerate.
    """
    y, p = math.radians(yaw), math.radians(pitch)
    offset = np.array([math.cos(p) * math.sin(y), math.sin(p), math.cos(p) * math.cos(y)])
    up = np.array([-math.sin(p) * math.sin(y), math.cos(p), -math.sin(p) * math.cos(y)])
    return offset, up


def _rotation(axis: np.ndarray, degrees: float) -> np.ndarray:
    """Rodrigues' rotation matrix about a unit axis."""
    a = math.radians(degrees)
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(a) * k + (1.0 - math.cos(a)) * (k @ k)


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole (perspective) or orthographic camera.

    Build one with :meth:`look_at` or :meth:`fit`; derive new views with
    :meth:`orbit` or :func:`dataclasses.replace`. Instances are immutable.

    Attributes:
        eye: ``(3,)`` camera position in world units.
        target: ``(3,)`` the point looked at; it projects to the image centre.
        up: ``(3,)`` unit vector, orthogonal to the view direction, that points
            to the top of the image.
        fov_y: vertical field of view in degrees (perspective only).
        near: distance of the near plane along the view axis (> 0).
        far: distance of the far plane (> near).
        projection: ``"perspective"`` or ``"orthographic"``.
        ortho_height: full height of the orthographic view volume in world
            units (orthographic only; ``None`` for perspective).

    Example:
        >>> cam = Camera.look_at((0, 0, 3), (0, 0, 0))
        >>> cam.view_matrix().shape, cam.projection_matrix(4 / 3).dtype
        ((4, 4), dtype('float64'))
    """

    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fov_y: float = defaults.FOV
    near: float = 0.1
    far: float = 100.0
    projection: str = "perspective"
    ortho_height: float | None = None

    def __post_init__(self) -> None:
        eye = _vec3(self.eye, "eye")
        target = _vec3(self.target, "target")
        up = _unit(_vec3(self.up, "up"), "up")
        forward = _unit(target - eye, "target - eye (the eye sits on the target)")
        side = np.cross(forward, up)
        if np.linalg.norm(side) < 1e-9:
            raise ParameterError(
                f"up: expected a direction not parallel to the view direction {forward.tolist()}, got {up.tolist()}"
            )
        # Store the orthogonalised up so the matrices, the docs and `orbit` agree.
        up = np.cross(side / np.linalg.norm(side), forward)
        projection = _check_projection(self.projection)
        fov_y = _check_fov(self.fov_y)
        near = check_positive(self.near, "near")
        far = check_positive(self.far, "far")
        if not far > near:
            raise ParameterError(f"far: expected a distance > near = {near}, got {far}")
        ortho_height = self.ortho_height
        if projection == "orthographic":
            if ortho_height is None:
                raise ParameterError("ortho_height: expected a height > 0 for an orthographic camera, got None")
            ortho_height = check_positive(ortho_height, "ortho_height")
        elif ortho_height is not None:
            ortho_height = check_positive(ortho_height, "ortho_height")
        for k, v in dict(
            eye=eye,
            target=target,
            up=up,
            fov_y=fov_y,
            near=near,
            far=far,
            projection=projection,
            ortho_height=ortho_height,
        ).items():
            object.__setattr__(self, k, v)
        for a in (self.eye, self.target, self.up):
            a.setflags(write=False)

    # ---------------------------------------------------------------- factories
    @classmethod
    def look_at(
        cls,
        eye: Sequence[float],
        target: Sequence[float],
        up: Sequence[float] = (0.0, 1.0, 0.0),
        *,
        fov_y: float = defaults.FOV,
        near: float = 0.1,
        far: float = 100.0,
        projection: Projection = "perspective",
        ortho_height: float | None = None,
    ) -> Camera:
        """A camera at ``eye`` looking at ``target``, ``up`` towards the image top.

        ``up`` need not be orthogonal to the view direction (it is
        orthogonalised), only not parallel to it. For ``projection=
        "orthographic"`` give ``ortho_height`` (full view height, world units).

        Raises:
            ParameterError: eye on the target, up parallel to the view, zero or
                non-finite vectors, ``fov_y`` outside (0, 180), ``near <= 0``,
                ``far <= near``, missing or non-positive ``ortho_height``.
        """
        return cls(
            eye=eye,
            target=target,
            up=up,
            fov_y=fov_y,
            near=near,
            far=far,  # type: ignore[arg-type]
            projection=projection,
            ortho_height=ortho_height,
        )

    @classmethod
    def fit(
        cls,
        mesh: Any,
        yaw: float = 0.0,
        pitch: float = 0.0,
        *,
        fov_y: float = defaults.FOV,
        margin: float = 0.05,
        projection: Projection = "perspective",
        aspect: float = 1.0,
        up: str = "y",
    ) -> Camera:
        """A camera that frames the whole of ``mesh``, its bounding sphere in view.

        The bounding sphere is centred on the bounding-box centre with the
        radius of the farthest vertex. ``yaw = pitch = 0`` looks from +Z at the
        mesh's own axes (+X right, +Y up); ``yaw`` turns the eye about world +Y
        (towards +X), ``pitch`` raises it (a positive pitch looks down on the
        mesh). ``up`` names the mesh's up axis for files that are not Y-up
        (:func:`up_rotation`): with ``up="z"`` the image's top is world +Z,
        ``yaw = pitch = 0`` is the front view from -Y, ``yaw`` turns about +Z and
        ``pitch`` raises the eye towards +Z. The sphere, grown by ``margin`` (a fraction of its radius), fits
        in both the vertical and the horizontal field of view of an image of
        ``aspect = W / H``; ``near``/``far`` hug the grown sphere, which keeps
        depth-buffer precision high.

        Args:
            mesh: a :class:`~torch_arelief.Mesh` (anything with ``vertices``
                ``(V, 3)``) or a ``(V, 3)`` array of points.
            yaw: degrees about world +Y.
            pitch: degrees of elevation.
            fov_y: vertical field of view, degrees (perspective).
            margin: extra room around the sphere, ``>= 0``.
            projection: ``"perspective"`` or ``"orthographic"``.
            aspect: ``W / H`` of the image that will be rendered.
            up: the mesh's up axis, one of :data:`UP_AXES` (``"y"``, ``"z"``, ``"x"``,
                ``"-y"``, ``"-z"``, ``"-x"``).

        Raises:
            MeshError: no vertices, or non-finite coordinates.
            ParameterError: bad angles, margin, fov, aspect or up axis.

        Example:
            >>> pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 2.0]])  # a Z-up segment
            >>> Camera.fit(pts, up="z").up.round(6).tolist()
            [0.0, 0.0, 1.0]
        """
        pts = _points(mesh, "Camera.fit")
        yaw = _as_float(yaw, "yaw")
        pitch = _as_float(pitch, "pitch")
        margin = _as_float(margin, "margin")
        if margin < 0:
            raise ParameterError(f"margin: expected a number >= 0, got {margin}")
        aspect = check_positive(aspect, "aspect")
        projection = _check_projection(projection)  # type: ignore[assignment]
        fov_y = _check_fov(fov_y)
        rot = up_rotation(up)

        center = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
        radius = float(np.linalg.norm(pts - center, axis=1).max())
        # A single point (or a tiny mesh) still needs a finite, non-zero view volume.
        radius = max(radius, 1e-6 * max(1.0, float(np.abs(center).max())))
        r = radius * (1.0 + margin)
        offset, view_up = _spherical(yaw, pitch)
        # the angles are taken in the view frame; R is orthogonal, so R^T takes them back
        offset, view_up = rot.T @ offset, rot.T @ view_up
        if projection == "perspective":
            half_y = math.radians(fov_y) / 2.0
            half_x = math.atan(math.tan(half_y) * aspect)
            distance = r / math.sin(min(half_y, half_x))
            ortho_height = None
        else:
            distance = 3.0 * r
            ortho_height = 2.0 * r * max(1.0, 1.0 / aspect)
        return cls(
            eye=center + distance * offset,
            target=center,
            up=view_up,
            fov_y=fov_y,
            near=distance - r,
            far=distance + r,
            projection=projection,
            ortho_height=ortho_height,
        )

    # ----------------------------------------------------------------- queries
    @property
    def forward(self) -> np.ndarray:
        """``(3,)`` unit view direction (world space): camera -Z."""
        f = self.target - self.eye
        return f / np.linalg.norm(f)

    @property
    def right(self) -> np.ndarray:
        """``(3,)`` unit world direction of the image's +X."""
        return np.cross(self.forward, self.up)

    @property
    def distance(self) -> float:
        """Distance from the eye to the target."""
        return float(np.linalg.norm(self.target - self.eye))

    @property
    def is_orthographic(self) -> bool:
        return self.projection == "orthographic"

    def view_matrix(self) -> np.ndarray:
        """``(4, 4)`` float64 world -> camera transform (rigid, right-handed).

        Rows of the rotation are the camera's right, up and backward axes in
        world space, so ``target`` maps onto the -Z axis at ``-distance``.
        """
        r, u, f = self.right, self.up, self.forward
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = r, u, -f
        m[:3, 3] = -m[:3, :3] @ self.eye
        return m

    def projection_matrix(self, aspect: float = 1.0) -> np.ndarray:
        """``(4, 4)`` float64 camera -> OpenGL clip transform for an image of ``aspect = W / H``.

        Perspective: the usual ``gluPerspective`` matrix of vertical field of
        view ``fov_y``; orthographic: ``glOrtho`` with height
        ``ortho_height`` and width ``ortho_height * aspect``. Both map
        ``-near`` to NDC z = -1 and ``-far`` to +1.
        """
        aspect = check_positive(aspect, "aspect")
        n, f = self.near, self.far
        m = np.zeros((4, 4))
        if self.projection == "perspective":
            t = 1.0 / math.tan(math.radians(self.fov_y) / 2.0)
            m[0, 0], m[1, 1] = t / aspect, t
            m[2, 2], m[2, 3] = (f + n) / (n - f), 2.0 * f * n / (n - f)
            m[3, 2] = -1.0
        else:
            h = float(self.ortho_height) / 2.0  # type: ignore[arg-type]
            m[0, 0], m[1, 1] = 1.0 / (h * aspect), 1.0 / h
            m[2, 2], m[2, 3] = -2.0 / (f - n), -(f + n) / (f - n)
            m[3, 3] = 1.0
        return m

    def project(self, points: Any, size: tuple[int, int]) -> np.ndarray:
        """Pixel coordinates ``(N, 2)`` as ``(column, row)`` of world ``points`` ``(N, 3)``.

        Row 0 is the image top and pixel ``(c, r)`` covers ``[c, c+1) x [r, r+1)``,
        so a pixel centre is at ``(c + 0.5, r + 0.5)``, matching the rasterizer.
        """
        h, w = int(size[0]), int(size[1])
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        clip = np.c_[p, np.ones(len(p))] @ (self.projection_matrix(w / h) @ self.view_matrix()).T
        ndc = clip[:, :2] / clip[:, 3:4]
        return np.stack([(ndc[:, 0] + 1.0) * 0.5 * w, (1.0 - ndc[:, 1]) * 0.5 * h], axis=1)

    # -------------------------------------------------------------- new views
    def orbit(self, yaw: float = 0.0, pitch: float = 0.0, distance: float | None = None) -> Camera:
        """A new camera moved around ``target``, relative to this view.

        ``yaw`` turns the eye about the camera's up axis (positive: the eye
        moves right, so the object appears to turn left), ``pitch`` about its
        right axis (positive: the eye moves up, looking down). ``distance``
        (``None``: unchanged) sets the eye-target distance; ``near`` and
        ``far`` move with the eye, keeping the same slab around the target
        (``near`` is kept positive). An orthographic camera's ``ortho_height``
        is unchanged: its zoom is the height, not the distance.
        """
        yaw = _as_float(yaw, "yaw")
        pitch = _as_float(pitch, "pitch")
        d0 = self.distance
        d = d0 if distance is None else check_positive(distance, "distance")
        rot = _rotation(self.right, -pitch) @ _rotation(self.up, yaw)
        offset = rot @ ((self.eye - self.target) / d0)
        up = rot @ self.up
        far = self.far + (d - d0)
        near = self.near + (d - d0)
        if far <= 0:
            raise ParameterError(f"distance: {d} puts the whole view volume behind the eye (far = {far})")
        near = max(near, far * 1e-6)
        return dataclasses.replace(self, eye=self.target + d * offset, up=up, near=near, far=far)

    def __repr__(self) -> str:
        fmt = lambda v: "(" + ", ".join(f"{x:.4g}" for x in v) + ")"  # noqa: E731
        lens = f"fov_y={self.fov_y:g}" if self.projection == "perspective" else f"ortho_height={self.ortho_height:.4g}"
        return (
            f"Camera({self.projection}, eye={fmt(self.eye)}, target={fmt(self.target)}, "
            f"up={fmt(self.up)}, {lens}, near={self.near:.4g}, far={self.far:.4g})"
        )


@dataclass(frozen=True, eq=False)
class Light:
    """A directional light in camera space, pointing from the surface to the light.

    Args:
        direction: ``(3,)`` camera-space direction (normalised on construction).
            ``(0, 0, 1)`` is a headlight (from the viewer), ``(0, 1, 0)`` lights
            from above, ``(1, 0, 0)`` from the right of the image.

    Raises:
        ParameterError: a zero, NaN or infinite direction, or not 3 numbers.

    Example:
        >>> Light((0, 0, 2)).direction.tolist()
        [0.0, 0.0, 1.0]
        >>> Light.from_angles(30, 45).tensor(batch=True).shape
        torch.Size([1, 3, 1, 1])
    """

    direction: np.ndarray

    def __post_init__(self) -> None:
        d = _unit(_vec3(self.direction, "Light.direction"), "Light.direction")
        d.setflags(write=False)
        object.__setattr__(self, "direction", d)

    @classmethod
    def from_angles(cls, azimuth: float, elevation: float) -> Light:
        """A light at ``azimuth`` degrees towards +X (the image right) and ``elevation``
        degrees towards +Y (the image top); ``(0, 0)`` is the headlight ``(0, 0, 1)``.

        ``direction = (cos(el) sin(az), sin(el), cos(el) cos(az))``.
        """
        az = math.radians(_as_float(azimuth, "azimuth"))
        el = math.radians(_as_float(elevation, "elevation"))
        return cls(np.array([math.cos(el) * math.sin(az), math.sin(el), math.cos(el) * math.cos(az)]))

    def tensor(
        self,
        device: torch.device | str | None = None,
        dtype: torch.dtype = torch.float32,
        *,
        batch: bool = False,
    ) -> torch.Tensor:
        """The direction as a tensor: ``(3,)``, or ``(1, 3, 1, 1)`` with ``batch=True``
        (broadcasts against ``(B, 3, H, W)`` normal images)."""
        if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
            raise DTypeError(f"dtype: expected a floating torch.dtype, got {dtype!r}")
        t = torch.tensor(self.direction.tolist(), dtype=dtype, device=device)
        return t.view(1, 3, 1, 1) if batch else t

    def __repr__(self) -> str:
        return "Light(" + ", ".join(f"{x:.4g}" for x in self.direction) + ")"
