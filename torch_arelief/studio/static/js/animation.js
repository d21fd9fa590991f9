// Blend-shape sequences in the page (`arelief studio --blend A.obj B.obj C.obj`, studio/blend.py).
//
// The server sends every sampled frame of `arelief animate A B C --blend 0,0:1,0:0,1 --frames T`
// once (T = (K - 1) steps + 1, keyframe i = sample i * steps), each with the per-frame curvature
// operator's normals and (k1, k2), and the smoothed normals of each keyframe. A time t (in
// keyframes, 0 .. K - 1) is drawn by writing that frame's vertex data into the mesh texture
// (Pipeline.setVertices) and running the page's own pipeline: no request per frame.
//
// In between two samples: positions linearly (exact: within one keyframe segment the blend is
// linear in t), normals and (k1, k2) linearly, normals renormalised (an approximation of the
// operator's per-frame curvature; measured in docs/guides/studio.md). A sample itself is sent
// as the operator computed it and drawn unchanged. Smoothed normals (exaggerated shading) are
// interpolated between keyframes the same way.

/** The sampled frames after decodeMesh's frame 0 (blend.pack_blend's layout). */
export function decodeFrames(mesh, payload) {
    const { V, F, S, header } = mesh, T = header.frames, K = header.keyframes;
    let o = 4 * (8 * V + S * V + 3 * F);
    const take = (n) => { const a = new Float32Array(payload, o, n); o += 4 * n; return a; };
    const frames = [{ positions: mesh.positions, normals: mesh.normals, curvature: mesh.curvature }];
    for (let t = 1; t < T; t++) frames.push({ positions: take(3 * V), normals: take(3 * V), curvature: take(2 * V) });
    const smoothed = [mesh.smoothed];
    for (let k = 1; k < K; k++) smoothed.push(take(S * V));
    if (o !== payload.byteLength) throw new Error(`blend: payload of ${payload.byteLength} bytes, expected ${o}`);
    return { frames, smoothed };
}

function lerp(out, a, b, w) {
    for (let i = 0; i < out.length; i++) out[i] = a[i] + w * (b[i] - a[i]);
}

function nlerp(out, a, b, w) {  // unit 3-vectors, one after the other
    for (let i = 0; i < out.length; i += 3) {
        const x = a[i] + w * (b[i] - a[i]), y = a[i + 1] + w * (b[i + 1] - a[i + 1]), z = a[i + 2] + w * (b[i + 2] - a[i + 2]);
        const n = Math.hypot(x, y, z) || 1;
        out[i] = x / n; out[i + 1] = y / n; out[i + 2] = z / n;
    }
}

export class BlendPlayer {
    /** mesh: decodeMesh(header, payload) of a blend message (header.frames > 1). */
    constructor(pipeline, mesh, payload) {
        this.pipeline = pipeline;
        this.header = mesh.header;
        this.T = mesh.header.frames;
        this.K = mesh.header.keyframes;
        this.steps = mesh.header.steps;
        Object.assign(this, decodeFrames(mesh, payload));
        const V = mesh.V, S = mesh.S;
        this.scratch = { positions: new Float32Array(3 * V), normals: new Float32Array(3 * V),
                         curvature: new Float32Array(2 * V), smoothed: new Float32Array(S * V) };
        this.time = 0;
    }

    /** The last time, in keyframes. */
    get duration() { return this.K - 1; }

    /** The sample frames around time t: [i0, w] with frame = (1 - w) frames[i0] + w frames[i0 + 1]. */
    sampleAt(t) {
        const u = Math.min(Math.max(t, 0), this.duration) * this.steps;
        const i0 = Math.min(Math.floor(u), this.T - 2);
        return [i0, u - i0];
    }

    /** Upload the frame at time t (keyframes, clamped to [0, K - 1]) into the pipeline's mesh. */
    setTime(t) {
        const [i0, w] = this.sampleAt(t), s = this.scratch;
        this.time = Math.min(Math.max(t, 0), this.duration);
        const a = this.frames[i0], b = this.frames[i0 + 1];
        let frame;
        if (w === 0 || w === 1) {
            frame = { ...(w === 0 ? a : b) };
        } else {
            lerp(s.positions, a.positions, b.positions, w);
            nlerp(s.normals, a.normals, b.normals, w);
            lerp(s.curvature, a.curvature, b.curvature, w);
            frame = { positions: s.positions, normals: s.normals, curvature: s.curvature };
        }
        const kt = this.time, k0 = Math.min(Math.floor(kt), this.K - 2), kw = kt - k0;
        if (kw === 0 || kw === 1) frame.smoothed = this.smoothed[kw === 0 ? k0 : k0 + 1];
        else { nlerp(s.smoothed, this.smoothed[k0], this.smoothed[k0 + 1], kw); frame.smoothed = s.smoothed; }
        this.pipeline.setVertices(frame);
        return this.time;
    }
}
