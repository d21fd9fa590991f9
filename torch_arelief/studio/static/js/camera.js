// The library's camera (torch_arelief/render/camera.py) in float64 JavaScript, so the page and the
// torch modules see the same view: Camera.fit (the bounding sphere in view, perspective, fov_y
// vertical), Camera.orbit(distance = d / zoom) as the studio's zoom, view_matrix and
// projection_matrix (column-vector convention; the arrays below are row-major 4x4).

const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => Math.sqrt(dot(a, a));
const unit = (a) => mul(a, 1 / norm(a));
const rad = (d) => d * Math.PI / 180;

// Camera.__post_init__: the stored up is orthogonalised against the view direction.
function make(eye, target, up, fovY, near, far) {
    const forward = unit(sub(target, eye));
    const u = unit(up);
    const side = cross(forward, u);
    const up2 = cross(mul(side, 1 / norm(side)), forward);
    return { eye, target, up: up2, fov_y: fovY, near, far, projection: "perspective" };
}

// _spherical(yaw, pitch): the unit offset from the target to the eye and the matching up.
function spherical(yaw, pitch) {
    const y = rad(yaw), p = rad(pitch);
    return [
        [Math.cos(p) * Math.sin(y), Math.sin(p), Math.cos(p) * Math.cos(y)],
        [-Math.sin(p) * Math.sin(y), Math.cos(p), -Math.sin(p) * Math.cos(y)],
    ];
}

/** Camera.fit(mesh, yaw, pitch, fov_y, margin, aspect) from the mesh's bounding sphere (centre, radius). */
export function fitCamera(center, radius, yaw, pitch, aspect, fovY, margin = 0.05) {
    const r = radius * (1 + margin);
    const [offset, up] = spherical(yaw, pitch);
    const halfY = rad(fovY) / 2, halfX = Math.atan(Math.tan(halfY) * aspect);
    const distance = r / Math.sin(Math.min(halfY, halfX));
    return make(add(center, mul(offset, distance)), center.slice(), up, fovY, distance - r, distance + r);
}

export function distanceOf(cam) { return norm(sub(cam.target, cam.eye)); }

/** Camera.orbit(distance=d): the eye moved along its ray, near and far moving with it. */
export function withDistance(cam, d) {
    const d0 = distanceOf(cam);
    const offset = mul(sub(cam.eye, cam.target), 1 / d0);
    const far = cam.far + (d - d0);
    const near = Math.max(cam.near + (d - d0), far * 1e-6);
    return make(add(cam.target, mul(offset, d)), cam.target, cam.up, cam.fov_y, near, far);
}

/** The studio's view: view_camera(mesh, (H, W), yaw, pitch), then orbit(distance = distance / zoom) unless zoom is 1. */
export function studioCamera(bounds, width, height, yaw, pitch, zoom, fovY) {
    const cam = fitCamera(bounds.center, bounds.radius, yaw, pitch, width / height, fovY);
    return zoom === 1 ? cam : withDistance(cam, distanceOf(cam) / zoom);
}

/** Camera.view_matrix(): rows right, up, -forward; row-major. */
export function viewMatrix(cam) {
    const f = unit(sub(cam.target, cam.eye)), u = cam.up, r = cross(f, u);
    const rows = [r, u, mul(f, -1)];
    const m = [];
    for (let i = 0; i < 3; i++) m.push(rows[i][0], rows[i][1], rows[i][2], -dot(rows[i], cam.eye));
    m.push(0, 0, 0, 1);
    return m;
}

/** Camera.projection_matrix(aspect) (gluPerspective); row-major. */
export function projectionMatrix(cam, aspect) {
    const n = cam.near, f = cam.far, t = 1 / Math.tan(rad(cam.fov_y) / 2);
    return [t / aspect, 0, 0, 0, 0, t, 0, 0, 0, 0, (f + n) / (n - f), 2 * f * n / (n - f), 0, 0, -1, 0];
}

/** A row-major 4x4 as the column-major Float32Array uniformMatrix4fv reads. */
export function glMatrix(m) {
    const out = new Float32Array(16);
    for (let i = 0; i < 4; i++) for (let j = 0; j < 4; j++) out[4 * j + i] = m[4 * i + j];
    return out;
}
