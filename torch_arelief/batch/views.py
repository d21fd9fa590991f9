"""The views of a batch: drawn reproducibly from a seed, or read from a JSON camera file.

A :class:`ViewSpec` is either *relative* (``yaw``, ``pitch`` and a
``distance`` factor applied to :meth:`Camera.fit`, so one spec frames every
mesh whatever its size) or *absolute* (an explicit ``eye``, ``target``, ``up``
... in world units). Either carries a light ``(azimuth, elevation)`` in
degrees, camera space, as ``arelief render --light``.

Drawn views depend only on the seed, the view index and the mesh's content
hash (never on the order of the inputs, the number of workers or where a
task runs), so a resumed run, a local run and a Ray run draw the same views.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import defaults
from ..errors import ParameterError
from ..render.camera import Camera, Light, side_yaw

__all__ = ["ViewSpec", "ViewSampler", "load_camera_file", "parse_cameras"]

_RELATIVE_KEYS = {"yaw", "pitch", "distance", "light", "fov_y"}
_ABSOLUTE_KEYS = {"eye", "target", "up", "fov_y", "near", "far", "projection", "ortho_height", "light"}
# Keys a manifest's camera record carries besides the absolute ones (so a manifest's
# cameras can be fed back as a camera file).
_INFORMATIVE_KEYS = {"yaw", "pitch", "distance", "kind"}


@dataclass(frozen=True)
class ViewSpec:
    """One view of a mesh.

    Attributes:
        light: ``(azimuth, elevation)`` in degrees (camera space, see
            :meth:`Light.from_angles`).
        yaw, pitch: degrees, as :meth:`Camera.fit` (relative views); ``yaw=None`` (a camera file's
            view without one) is the default view's, across the mesh's longest horizontal
            extent (:func:`~torch_arelief.render.camera.side_yaw`), as ``arelief render``.
        distance: factor on the distance at which :meth:`Camera.fit` frames
            the mesh's bounding sphere (1 frames it exactly, 2 is twice as far).
        fov_y: vertical field of view in degrees.
        absolute: ``None`` for a relative view, else the keyword arguments of
            :meth:`Camera.look_at` (``eye``, ``target``, ``up``, ``near``, ...).
    """

    light: tuple[float, float] = defaults.LIGHT_ANGLES
    yaw: float | None = None
    pitch: float = defaults.PITCH_MESH
    distance: float = 1.0
    fov_y: float = defaults.FOV
    absolute: tuple[tuple[str, Any], ...] | None = None

    def camera(self, mesh: Any, size: tuple[int, int], projection: str = "perspective") -> Any:
        """The :class:`~torch_arelief.Camera` of this view for ``mesh`` and an image of ``size = (H, W)``."""

        if self.absolute is not None:
            return Camera.look_at(**dict(self.absolute))
        h, w = size
        yaw = side_yaw(mesh) if self.yaw is None else self.yaw  # None: the default view, as 'arelief render'
        cam = Camera.fit(mesh, yaw=yaw, pitch=self.pitch, fov_y=self.fov_y, projection=projection, aspect=w / h)  # type: ignore[arg-type]
        if self.distance == 1.0:
            return cam
        # Move the eye along the view axis; near/far keep hugging the bounding sphere.
        d = cam.distance
        r = 0.5 * (cam.far - cam.near)
        nd = d * self.distance
        kw: dict[str, Any] = dict(
            eye=cam.target + (cam.eye - cam.target) * self.distance, near=max(nd - r, 1e-3 * nd), far=nd + r
        )
        if cam.ortho_height is not None:
            kw["ortho_height"] = cam.ortho_height * self.distance
        return dataclasses.replace(cam, **kw)

    def light_object(self) -> Any:

        return Light.from_angles(*self.light)

    def record(self, camera: Any) -> dict[str, Any]:
        """JSON-ready description: the spec and the camera it made (absolute, reusable as a camera file)."""
        rec: dict[str, Any] = {
            "kind": "absolute" if self.absolute is not None else "relative",
            "eye": camera.eye.tolist(),
            "target": camera.target.tolist(),
            "up": camera.up.tolist(),
            "fov_y": camera.fov_y,
            "near": camera.near,
            "far": camera.far,
            "projection": camera.projection,
            "ortho_height": camera.ortho_height,
        }
        if self.absolute is None:
            rec.update(yaw=self.yaw, pitch=self.pitch, distance=self.distance)
        return rec

    def light_record(self) -> dict[str, Any]:
        return {
            "azimuth": self.light[0],
            "elevation": self.light[1],
            "direction": self.light_object().direction.tolist(),
        }


@dataclass(frozen=True)
class ViewSampler:
    """Uniform random views: each range is ``(low, high)`` in degrees (distance: a factor).

    The defaults go all around the mesh, from slightly below to well above,
    framed to 1-1.4 times the fitting distance, lit from the front half-space.
    """

    yaw: tuple[float, float] = (0.0, 360.0)
    pitch: tuple[float, float] = (-20.0, 60.0)
    distance: tuple[float, float] = (1.0, 1.4)
    light_azimuth: tuple[float, float] = (-60.0, 60.0)
    light_elevation: tuple[float, float] = (0.0, 60.0)
    fov_y: float = defaults.FOV

    def draw(self, n: int, seed: int, key: str = "") -> list[ViewSpec]:
        """``n`` views from ``seed`` and ``key`` (the mesh's content hash): same inputs, same views."""
        words = [int(seed) & 0xFFFFFFFF, (int(seed) >> 32) & 0xFFFFFFFF]
        if key:
            words += [int(key[i : i + 8], 16) for i in range(0, min(len(key), 32), 8)]
        rng = np.random.default_rng(np.random.SeedSequence(words))
        u = rng.random((n, 5))

        def lerp(r: tuple[float, float], t: float) -> float:
            # Rounded so the manifest's numbers read well and re-enter a camera file exactly.
            return round(r[0] + (r[1] - r[0]) * float(t), 6)

        return [
            ViewSpec(
                yaw=lerp(self.yaw, a),
                pitch=lerp(self.pitch, b),
                distance=lerp(self.distance, c),
                light=(lerp(self.light_azimuth, d), lerp(self.light_elevation, e)),
                fov_y=self.fov_y,
            )
            for a, b, c, d, e in u
        ]


def _number(value: Any, where: str, *, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterError(f"{where}: expected a finite number, got {value!r}")
    if positive and not value > 0:
        raise ParameterError(f"{where}: expected a number > 0, got {value!r}")
    return float(value)


def _vector(value: Any, where: str, n: int = 3) -> list[float]:
    if not isinstance(value, (list, tuple)) or len(value) != n:
        raise ParameterError(f"{where}: expected a list of {n} numbers, got {value!r}")
    return [_number(v, f"{where}[{i}]") for i, v in enumerate(value)]


def _light(value: Any, where: str) -> tuple[float, float]:
    if isinstance(value, dict):
        if "azimuth" in value and "elevation" in value:
            return (_number(value["azimuth"], f"{where}.azimuth"), _number(value["elevation"], f"{where}.elevation"))
        raise ParameterError(
            f"{where}: expected [azimuth, elevation] or {{'azimuth': .., 'elevation': ..}}, got {value!r}"
        )
    az, el = _vector(value, where, 2)
    return az, el


def parse_cameras(data: Any, source: str = "cameras") -> list[ViewSpec]:
    """View specs from decoded JSON: a non-empty list (or ``{"cameras": [...]}``) of objects.

    Each object is either relative, ``{"yaw": 30, "pitch": 20, "distance": 1.2}``
    (all optional; defaults 0, ``defaults.PITCH_MESH``, 1), or absolute, ``{"eye": [x, y, z],
    "target": [x, y, z]}`` with optional ``up``, ``fov_y``, ``near``, ``far``,
    ``projection``, ``ortho_height``; both take an optional ``"light":
    [azimuth, elevation]`` (default 30, 45). The ``camera`` objects of a
    batch manifest are valid entries, so a manifest's views can be re-rendered.

    Raises:
        ParameterError: anything else, naming ``source``, the entry and the key.
    """
    if isinstance(data, dict) and set(data) == {"cameras"}:
        data = data["cameras"]
    if not isinstance(data, list) or not data:
        raise ParameterError(
            f'{source}: expected a non-empty JSON list of cameras (or {{"cameras": [...]}}), '
            f"got {type(data).__name__ if not isinstance(data, list) else 'an empty list'}"
        )
    specs = []
    for i, entry in enumerate(data):
        where = f"{source}: camera {i}"
        if not isinstance(entry, dict):
            raise ParameterError(f"{where}: expected a JSON object, got {entry!r}")
        light = _light(entry["light"], f"{where}.light") if "light" in entry else defaults.LIGHT_ANGLES
        if "eye" in entry or "target" in entry:
            unknown = set(entry) - _ABSOLUTE_KEYS - _INFORMATIVE_KEYS
            if unknown:
                raise ParameterError(
                    f"{where}: unknown keys {sorted(unknown)} (an absolute camera takes {sorted(_ABSOLUTE_KEYS)})"
                )
            if "eye" not in entry or "target" not in entry:
                raise ParameterError(f"{where}: an absolute camera needs both 'eye' and 'target', got {sorted(entry)}")
            kw: dict[str, Any] = {
                "eye": tuple(_vector(entry["eye"], f"{where}.eye")),
                "target": tuple(_vector(entry["target"], f"{where}.target")),
            }
            if "up" in entry:
                kw["up"] = tuple(_vector(entry["up"], f"{where}.up"))
            for k in ("fov_y", "near", "far"):
                if k in entry:
                    kw[k] = _number(entry[k], f"{where}.{k}", positive=True)
            if entry.get("ortho_height") is not None:
                kw["ortho_height"] = _number(entry["ortho_height"], f"{where}.ortho_height", positive=True)
            if "projection" in entry:
                kw["projection"] = entry["projection"]

            try:  # validate now, before any work starts
                Camera.look_at(**kw)
            except ParameterError as exc:
                raise ParameterError(f"{where}: {exc}") from None
            specs.append(ViewSpec(light=light, absolute=tuple(sorted(kw.items()))))
        else:
            unknown = set(entry) - _RELATIVE_KEYS - {"kind"}
            if unknown:
                raise ParameterError(
                    f"{where}: unknown keys {sorted(unknown)} (a relative camera takes "
                    f"{sorted(_RELATIVE_KEYS)}; an absolute one needs 'eye' and 'target')"
                )
            fov = _number(entry.get("fov_y", defaults.FOV), f"{where}.fov_y", positive=True)
            if not fov < 180:
                raise ParameterError(f"{where}.fov_y: expected degrees in (0, 180), got {fov}")
            yaw = entry.get("yaw")
            specs.append(
                ViewSpec(
                    light=light,
                    yaw=None if yaw is None else _number(yaw, f"{where}.yaw"),
                    pitch=_number(entry.get("pitch", defaults.PITCH_MESH), f"{where}.pitch"),
                    distance=_number(entry.get("distance", 1.0), f"{where}.distance", positive=True),
                    fov_y=fov,
                )
            )
    return specs


#: Largest camera file read (a camera is ~200 bytes; MAX_VIEWS of them fit many times over).
MAX_CAMERA_FILE_BYTES = 16 * 2**20


def load_camera_file(path: str | Path) -> list[ViewSpec]:
    """Read a JSON camera file (see :func:`parse_cameras`).

    Raises:
        ParameterError: missing or unreadable file, invalid JSON (with line
            and column), or an entry that is not a camera.
    """
    p = Path(path)
    if not p.is_file():
        raise ParameterError(f"--cameras {p}: no such file")
    if p.stat().st_size > MAX_CAMERA_FILE_BYTES:
        raise ParameterError(f"--cameras {p}: expected at most {MAX_CAMERA_FILE_BYTES} bytes, got {p.stat().st_size}")
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"--cameras {p}: cannot read the file ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ParameterError(
            f"--cameras {p}: not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}"
        ) from None
    except RecursionError:  # a camera is two levels deep; 100k nested brackets are not a camera file
        raise ParameterError(f"--cameras {p}: the JSON nests too deep (expected a list of camera objects)") from None
    return parse_cameras(data, f"--cameras {p}")


def specs_to_json(specs: Sequence[ViewSpec]) -> list[dict[str, Any]]:
    """The specs as plain JSON (what ``batch.json`` stores to compare runs)."""
    out = []
    for s in specs:
        d = {"light": list(s.light)}
        if s.absolute is not None:
            d.update({k: list(v) if isinstance(v, tuple) else v for k, v in s.absolute})
        else:
            d.update(yaw=s.yaw, pitch=s.pitch, distance=s.distance, fov_y=s.fov_y)
        out.append(d)
    return out
