// The G-buffer's visibility step on the CPU: the visible triangle per pixel, with the library's
// coverage rule (the rule shaders/visibility.frag.glsl emulates on the GPU): the vertices in window
// coordinates snapped to 1/256 pixel, the pixel centre against the edges of each counter-clockwise
// (front-facing) triangle, a shared edge owned by one side (the side that sees it going up, or going
// left when horizontal), the nearest fragment kept (depth test LESS, first drawn wins a tie).
//
// Why on the CPU: SwiftShader (and llvmpipe) run WebGL on the same CPU cores, and there the cost of
// a draw is per primitive (vertex routine, set-up and one task per batch of primitives and per
// cluster of scanlines): 82k triangles with a shader that outputs nothing took as long as the whole
// visibility pass (measured). This loop, in integers (1/256-pixel units, exact in float64), does the
// same work in a few milliseconds. pipeline.js keeps the GPU pass for what this one does not handle
// (a vertex outside the near or far plane, or far outside the view) and for machines where the GPU
// pass is faster (it times both once per mesh and size).

const SUB = 256;          // sub-pixel steps per pixel (the library's rasteriser, llvmpipe: 8 bits)
const MAX_WINDOW = 16384; // pixels: beyond this a vertex goes to the GPU pass (clipping, precision)

export class CpuVisibility {
    constructor() {
        this.cap = 0;
        this.ids = null;
    }

    _buffers(nv, npx) {
        if (!this.X || this.X.length < nv) {
            this.X = new Float64Array(nv); this.Y = new Float64Array(nv); this.Z = new Float64Array(nv);
        }
        if (this.cap < npx) {
            this.cap = npx;
            this.depth = new Float64Array(npx);
            this.ids = new Float32Array(npx);
        }
    }

    /**
     * The visible triangle (index + 1, 0 = background) of every pixel of rect = [x0, y0, x1, y1]
     * (GL window pixels, row 0 at the bottom, inclusive), as a Float32Array of the rect's size,
     * rows bottom first (this.bounds: [x0, y0, x1, y1], the covered pixels' bounding box, or null
     * when none is covered); null when a vertex lies outside the near or far plane (or too far outside
     * the view): the GPU pass then decides.
     * positions: Float32Array (3 V), object space; faces: Uint32Array (3 F), counter-clockwise;
     * M: the 4x4 row-major proj * view (float64).
     */
    run(positions, faces, M, w, h, rect) {
        const nv = positions.length / 3, nf = faces.length / 3;
        const [rx0, ry0, rx1, ry1] = rect, rw = rx1 - rx0 + 1, rh = ry1 - ry0 + 1;
        this._buffers(nv, rw * rh);
        const X = this.X, Y = this.Y, Z = this.Z;
        const m0 = M[0], m1 = M[1], m2 = M[2], m3 = M[3], m4 = M[4], m5 = M[5], m6 = M[6], m7 = M[7];
        const m8 = M[8], m9 = M[9], m10 = M[10], m11 = M[11], m12 = M[12], m13 = M[13], m14 = M[14], m15 = M[15];
        const hw = 0.5 * w, hh = 0.5 * h;
        for (let v = 0, o = 0; v < nv; v++, o += 3) {
            const px = positions[o], py = positions[o + 1], pz = positions[o + 2];
            const cw = m12 * px + m13 * py + m14 * pz + m15;
            const cz = m8 * px + m9 * py + m10 * pz + m11;
            if (!(cw > 0) || !(cz >= -cw) || !(cz <= cw)) return null;
            const iw = 1 / cw;
            const sx = ((m0 * px + m1 * py + m2 * pz + m3) * iw + 1) * hw;
            const sy = ((m4 * px + m5 * py + m6 * pz + m7) * iw + 1) * hh;
            if (!(Math.abs(sx) < MAX_WINDOW && Math.abs(sy) < MAX_WINDOW)) return null;
            X[v] = Math.floor(sx * SUB + 0.5);
            Y[v] = Math.floor(sy * SUB + 0.5);
            Z[v] = cz * iw;
        }
        const n = rw * rh, depth = this.depth, ids = this.ids;
        depth.fill(1, 0, n);  // the depth buffer's clear value (NDC z = 1: far)
        ids.fill(0, 0, n);
        const HALF = SUB / 2;
        let bx0 = Infinity, by0 = Infinity, bx1 = -Infinity, by1 = -Infinity;
        for (let t = 0, o = 0; t < nf; t++, o += 3) {
            const a = faces[o], b = faces[o + 1], c = faces[o + 2];
            const ax = X[a], ay = Y[a], bx = X[b], by = Y[b], cx = X[c], cy = Y[c];
            const area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax);
            if (area <= 0) continue;  // back-facing or degenerate: culled
            // pixels whose centre (SUB x + HALF) lies in the bounding box
            const lx = ax < bx ? (ax < cx ? ax : cx) : (bx < cx ? bx : cx), hx = ax > bx ? (ax > cx ? ax : cx) : (bx > cx ? bx : cx);
            const ly = ay < by ? (ay < cy ? ay : cy) : (by < cy ? by : cy), hy = ay > by ? (ay > cy ? ay : cy) : (by > cy ? by : cy);
            let x0 = Math.ceil((lx - HALF) / SUB), x1 = Math.floor((hx - HALF) / SUB);
            let y0 = Math.ceil((ly - HALF) / SUB), y1 = Math.floor((hy - HALF) / SUB);
            if (x0 < rx0) x0 = rx0;
            if (x1 > rx1) x1 = rx1;
            if (y0 < ry0) y0 = ry0;
            if (y1 > ry1) y1 = ry1;
            if (x0 > x1 || y0 > y1) continue;
            // Edge functions at the first pixel centre, e(q) = d x (q - start) (> 0 inside); an edge
            // owns its points (e == 0) when it goes up, or left when horizontal: inside iff e >= bias.
            const dx0 = cx - bx, dy0 = cy - by;   // edge b -> c: weight of a
            const dx1 = ax - cx, dy1 = ay - cy;   // edge c -> a: weight of b
            const dx2 = bx - ax, dy2 = by - ay;   // edge a -> b: weight of c
            const b0 = (dy0 > 0 || (dy0 === 0 && dx0 < 0)) ? 0 : 1;
            const b1 = (dy1 > 0 || (dy1 === 0 && dx1 < 0)) ? 0 : 1;
            const b2 = (dy2 > 0 || (dy2 === 0 && dx2 < 0)) ? 0 : 1;
            const qx = SUB * x0 + HALF, qy = SUB * y0 + HALF;
            let r0 = dx0 * (qy - by) - dy0 * (qx - bx);
            let r1 = dx1 * (qy - cy) - dy1 * (qx - cx);
            let r2 = dx2 * (qy - ay) - dy2 * (qx - ax);
            const sx0 = -dy0 * SUB, sx1 = -dy1 * SUB, sx2 = -dy2 * SUB;   // per pixel to the right
            const sy0 = dx0 * SUB, sy1 = dx1 * SUB, sy2 = dx2 * SUB;      // per row up
            const ia = 1 / area, za = Z[a] * ia, zb = Z[b] * ia, zc = Z[c] * ia;
            const tri = t + 1;
            for (let y = y0; y <= y1; y++) {
                let hit = false, e0 = r0, e1 = r1, e2 = r2, i = (y - ry0) * rw + (x0 - rx0);
                for (let x = x0; x <= x1; x++, i++) {
                    if (e0 >= b0 && e1 >= b1 && e2 >= b2) {
                        const z = e0 * za + e1 * zb + e2 * zc;
                        if (z < depth[i]) { depth[i] = z; ids[i] = tri; }
                        if (x < bx0) bx0 = x;
                        if (x > bx1) bx1 = x;
                        hit = true;
                    }
                    e0 += sx0; e1 += sx1; e2 += sx2;
                }
                r0 += sy0; r1 += sy1; r2 += sy2;
                if (hit) {
                    if (y < by0) by0 = y;
                    if (y > by1) by1 = y;
                }
            }
        }
        this.bounds = bx1 >= bx0 ? [bx0, by0, bx1, by1] : null;
        return ids.subarray(0, n);
    }
}
