"""Camera and Light: conventions (right-handed, -Z view, +Y up), framing, errors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
import trimesh

from torch_arelief import Camera, Light, Mesh
from torch_arelief.errors import DTypeError, MeshError, ParameterError


def to_cam(cam: Camera, p) -> np.ndarray:
    p = np.atleast_2d(np.asarray(p, dtype=np.float64))
    return (np.c_[p, np.ones(len(p))] @ cam.view_matrix().T)[:, :3]


def to_ndc(cam: Camera, p, aspect: float = 1.0) -> np.ndarray:
    p = np.atleast_2d(np.asarray(p, dtype=np.float64))
    clip = np.c_[p, np.ones(len(p))] @ (cam.projection_matrix(aspect) @ cam.view_matrix()).T
    return clip[:, :3] / clip[:, 3:4]


@pytest.fixture
def bunny_like() -> Mesh:
    # An off-centre, anisotropic blob: framing must not assume a centred unit mesh.
    s = trimesh.creation.icosphere(subdivisions=2)
    v = s.vertices * np.array([3.0, 0.5, 1.2]) + np.array([10.0, -4.0, 2.0])
    return Mesh(v, s.faces)


# ------------------------------------------------------------------ look_at
@pytest.mark.parametrize(
    "eye,target,up",
    [
        ((0, 0, 5), (0, 0, 0), (0, 1, 0)),
        ((3, 2, -4), (1, -1, 0.5), (0, 1, 0)),
        ((-2, 7, 1), (0, 0, 0), (0.3, 1, 0.2)),
    ],
)
def test_look_at_maps_target_to_minus_z(eye, target, up):
    cam = Camera.look_at(eye, target, up)
    t = to_cam(cam, target)[0]
    d = np.linalg.norm(np.subtract(target, eye))
    np.testing.assert_allclose(t, [0, 0, -d], atol=1e-12)
    np.testing.assert_allclose(to_cam(cam, eye)[0], 0, atol=1e-12)
    # The view matrix is rigid and right-handed.
    r = cam.view_matrix()[:3, :3]
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_up_stays_up_and_right_is_right():
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 0))
    above, right = to_cam(cam, [[0, 1, 0], [1, 0, 0]])
    assert above[1] > 0 and abs(above[0]) < 1e-12
    assert right[0] > 0 and abs(right[1]) < 1e-12
    # A tilted up vector is orthogonalised, keeping the upward sense.
    cam2 = Camera.look_at((0, 0, 5), (0, 0, 0), up=(0, 1, 3))
    np.testing.assert_allclose(cam2.up, [0, 1, 0], atol=1e-12)
    # Looking from +X at the origin with +Y up: world -Z is on the image right.
    cam3 = Camera.look_at((5, 0, 0), (0, 0, 0))
    assert to_cam(cam3, [0, 0, -1])[0][0] > 0


def test_perspective_projection_and_depth_range():
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), fov_y=90.0, near=1.0, far=10.0)
    # Near and far planes map to NDC z = -1 and +1.
    np.testing.assert_allclose(to_ndc(cam, [[0, 0, 4], [0, 0, -5]])[:, 2], [-1, 1], atol=1e-12)
    # fov 90: a point at 45 degrees above the axis lands on the top edge.
    np.testing.assert_allclose(to_ndc(cam, [0, 2, 3])[0, 1], 1.0, atol=1e-12)
    # Perspective: the same offset looks smaller further away.
    near_pt, far_pt = to_ndc(cam, [[1, 0, 2], [1, 0, -2]])
    assert near_pt[0] > far_pt[0] > 0


def test_orthographic_projection_has_no_foreshortening():
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), projection="orthographic", ortho_height=4.0, near=1, far=10)
    a, b = to_ndc(cam, [[1, 2, 2], [1, 2, -3]])
    np.testing.assert_allclose(a[:2], b[:2], atol=1e-12)
    np.testing.assert_allclose(a[:2], [0.5, 1.0], atol=1e-12)  # height 4 -> y = 2 is the top edge
    np.testing.assert_allclose(to_ndc(cam, [[0, 0, 4], [0, 0, -5]])[:, 2], [-1, 1], atol=1e-12)


@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test_aspect_keeps_vertical_extent(projection):
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), projection=projection, ortho_height=3.0)
    p = [0.7, 0.7, 0.0]
    sq, wide = to_ndc(cam, p, 1.0)[0], to_ndc(cam, p, 2.0)[0]
    assert sq[1] == pytest.approx(wide[1])
    assert wide[0] == pytest.approx(sq[0] / 2.0)


def test_project_row_zero_is_top():
    cam = Camera.look_at((0, 0, 5), (0, 0, 0), projection="orthographic", ortho_height=2.0)
    px = cam.project([[0, 0, 0], [0, 1, 0], [1, 0, 0]], (10, 20))
    # Height 2 over 10 rows; width 20 columns span 4 world units, so x = 1 is column 15.
    np.testing.assert_allclose(px, [[10, 5], [10, 0], [15, 5]], atol=1e-9)


# ---------------------------------------------------------------------- fit
@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
@pytest.mark.parametrize("yaw,pitch", [(0, 0), (37, 20), (-120, -45), (200, 89), (0, 90)])
@pytest.mark.parametrize("aspect", [1.0, 0.5, 2.0])
def test_fit_contains_every_vertex(bunny_like, projection, yaw, pitch, aspect):
    cam = Camera.fit(bunny_like, yaw, pitch, projection=projection, aspect=aspect, margin=0.05)
    ndc = to_ndc(cam, bunny_like.vertices, aspect)
    assert np.all(np.abs(ndc) < 1.0)
    depth = -to_cam(cam, bunny_like.vertices)[:, 2]
    assert np.all(depth > cam.near) and np.all(depth < cam.far)
    assert cam.near > 0
    # Framed tightly: the mesh uses a good part of the view (not a dot in the middle).
    assert np.abs(ndc[:, :2]).max() > 0.3


def test_fit_default_view_reads_mesh_axes(bunny_like):
    cam = Camera.fit(bunny_like)
    np.testing.assert_allclose(cam.forward, [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(cam.up, [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(cam.target, bunny_like.center, atol=1e-12)
    # Positive yaw moves the eye towards +X, positive pitch raises it.
    assert (Camera.fit(bunny_like, yaw=30).eye - cam.target)[0] > 0
    assert (Camera.fit(bunny_like, pitch=30).eye - cam.target)[1] > 0


def test_fit_accepts_points_and_single_point():
    cam = Camera.fit(np.array([[1.0, 2.0, 3.0]]))
    assert cam.near > 0 and cam.far > cam.near
    np.testing.assert_allclose(cam.target, [1, 2, 3])


# -------------------------------------------------------------------- orbit
def test_orbit_keeps_target_distance_and_rotates():
    cam = Camera.look_at((0, 1, 5), (0, 1, 0), near=3.0, far=7.0)
    o = cam.orbit(90, 0)
    np.testing.assert_allclose(o.eye, [5, 1, 0], atol=1e-12)
    assert o.distance == pytest.approx(5.0)
    np.testing.assert_allclose(o.target, cam.target)
    up = cam.orbit(0, 30)
    assert up.eye[1] > 1 and up.distance == pytest.approx(5.0)
    # The target stays on the view axis; up stays orthogonal to the view.
    np.testing.assert_allclose(to_cam(up, up.target)[0][:2], 0, atol=1e-12)
    assert abs(up.up @ up.forward) < 1e-12
    # Orbiting back returns the original camera.
    back = cam.orbit(40, 0).orbit(-40, 0)
    np.testing.assert_allclose(back.view_matrix(), cam.view_matrix(), atol=1e-12)
    # Changing the distance moves near/far with the eye.
    far = cam.orbit(distance=10.0)
    assert far.distance == pytest.approx(10.0)
    assert (far.near, far.far) == pytest.approx((8.0, 12.0))
    assert far.fov_y == cam.fov_y and far.projection == cam.projection


def test_orbit_through_the_pole_stays_valid():
    cam = Camera.look_at((0, 0, 5), (0, 0, 0))
    top = cam.orbit(0, 90)
    np.testing.assert_allclose(top.eye, [0, 5, 0], atol=1e-12)
    np.testing.assert_allclose(top.up, [0, 0, -1], atol=1e-12)


def test_camera_is_immutable():
    cam = Camera.look_at((0, 0, 5), (0, 0, 0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        cam.fov_y = 10.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        cam.eye[0] = 1.0
    assert "perspective" in repr(cam)


# ------------------------------------------------------------------- errors
@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(eye=(0, 0, 0), target=(0, 0, 0)), "eye sits on the target"),
        (dict(eye=(0, 5, 0), target=(0, 0, 0), up=(0, 1, 0)), "not parallel"),
        (dict(eye=(0, 0, 5), target=(0, 0, 0), up=(0, 0, 0)), "non-zero"),
        (dict(eye=(0, 0, float("nan")), target=(0, 0, 0)), "finite"),
        (dict(eye=(0, 0), target=(0, 0, 0)), r"shape \(3,\)"),
        (dict(eye=(0, 0, 5), target=(0, 0, 0), fov_y=0.0), r"\(0, 180\)"),
        (dict(eye=(0, 0, 5), target=(0, 0, 0), fov_y=180.0), r"\(0, 180\)"),
        (dict(eye=(0, 0, 5), target=(0, 0, 0), near=0.0), "near"),
        (dict(eye=(0, 0, 5), target=(0, 0, 0), near=2.0, far=1.0), "far"),
        (dict(eye=(0, 0, 5), target=(0, 0, 0), projection="fisheye"), "projection"),
        (dict(eye=(0, 0, 5), target=(0, 0, 0), projection="orthographic"), "ortho_height"),
        (dict(eye=(0, 0, 5), target=(0, 0, 0), projection="orthographic", ortho_height=-1.0), "ortho_height"),
    ],
)
def test_look_at_bad_args(kwargs, match):
    with pytest.raises(ParameterError, match=match):
        Camera.look_at(**kwargs)


def test_bad_arg_types_and_fit_errors(bunny_like):
    with pytest.raises(DTypeError):
        Camera.look_at(("a", "b", "c"), (0, 0, 0))
    with pytest.raises(DTypeError):
        Camera.look_at((0, 0, 5), (0, 0, 0), fov_y="wide")  # type: ignore[arg-type]
    with pytest.raises(MeshError, match="shape"):
        Camera.fit(np.zeros((0, 3)))
    with pytest.raises(MeshError, match="non-finite"):
        Camera.fit(np.array([[0.0, np.inf, 0.0]]))
    with pytest.raises(ParameterError, match="margin"):
        Camera.fit(bunny_like, margin=-0.1)
    with pytest.raises(ParameterError, match="aspect"):
        Camera.fit(bunny_like, aspect=0.0)
    cam = Camera.fit(bunny_like)
    with pytest.raises(ParameterError, match="aspect"):
        cam.projection_matrix(-1.0)
    with pytest.raises(ParameterError, match="distance"):
        cam.orbit(distance=0.0)
    with pytest.raises(ParameterError, match="yaw"):
        cam.orbit(yaw=float("inf"))


# -------------------------------------------------------------------- Light
def test_light_normalised_and_from_angles():
    np.testing.assert_allclose(Light((0, 0, 3)).direction, [0, 0, 1])
    np.testing.assert_allclose(Light.from_angles(0, 0).direction, [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(Light.from_angles(90, 0).direction, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(Light.from_angles(0, 90).direction, [0, 1, 0], atol=1e-12)
    d = Light.from_angles(33, -21).direction
    assert np.linalg.norm(d) == pytest.approx(1.0)
    assert math.degrees(math.asin(d[1])) == pytest.approx(-21)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_light_tensor(device, dtype):
    light = Light((1, 2, 2))
    t = light.tensor(device, dtype)
    assert t.shape == (3,) and t.dtype == dtype and t.device.type == device.type
    torch.testing.assert_close(t.cpu(), torch.tensor([1 / 3, 2 / 3, 2 / 3], dtype=dtype))
    tb = light.tensor(device, dtype, batch=True)
    assert tb.shape == (1, 3, 1, 1)
    n = torch.zeros(2, 3, 4, 5, device=device, dtype=dtype)
    n[:, 2] = 1
    torch.testing.assert_close((n * tb).sum(1), torch.full((2, 4, 5), 2 / 3, device=device, dtype=dtype))


@pytest.mark.parametrize(
    "bad,err",
    [
        ((0, 0, 0), ParameterError),
        ((0, float("nan"), 1), ParameterError),
        ((1, 0), ParameterError),
        ("up", DTypeError),
    ],
)
def test_light_bad_direction(bad, err):
    with pytest.raises(err):
        Light(bad)


def test_light_bad_args():
    with pytest.raises(ParameterError, match="azimuth"):
        Light.from_angles(float("nan"), 0)
    with pytest.raises(DTypeError, match="dtype"):
        Light((0, 0, 1)).tensor(dtype=torch.int64)


def test_side_yaw_turns_a_deep_mesh_to_show_its_side() -> None:
    import numpy as np

    from torch_arelief.errors import MeshError, ParameterError
    from torch_arelief.render.camera import side_yaw

    box = lambda x, y, z: np.array([[-x, -y, -z], [x, y, z]], dtype=float) / 2  # noqa: E731
    assert side_yaw(box(2, 2, 3)) == 90.0  # long along Z: seen from +X
    assert side_yaw(box(3, 2, 2)) == 0.0  # long along X: the front view shows its side already
    assert side_yaw(box(2, 3, 2)) == 0.0  # long along the up axis: any horizontal view does
    assert side_yaw(box(2, 2, 2.2)) == 0.0  # about as deep as wide (a bust): the front view stays
    # Z-up: the view frame's depth is world -Y
    assert side_yaw(box(2, 3, 2), up="z") == 90.0 and side_yaw(box(2, 3, 2)) == 0.0
    # the camera then sees the long extent across the image
    cam = Camera.fit(box(2, 2, 3), yaw=side_yaw(box(2, 2, 3)))
    assert abs(cam.view_matrix()[:3, :3] @ np.array([0.0, 0.0, 1.0]))[0] > 0.99
    for bad, err in (
        (np.zeros((0, 3)), MeshError),
        (np.full((2, 3), np.nan), MeshError),
        (np.zeros((3, 2)), MeshError),
    ):
        with pytest.raises(err, match="side_yaw"):
            side_yaw(bad)
    with pytest.raises(ParameterError, match="ratio"):
        side_yaw(box(2, 2, 3), ratio=0)
