// The per-pixel inputs of a view, computed in the page (WebGL2, float32 render targets through
// EXT_color_buffer_float) from a mesh uploaded once: the library's G-buffer (shaders/gbuffer.*.glsl),
// the curvedness's normalised convolution as two separable Gaussian passes (shaders/blur.frag.glsl)
// and the descriptor S with exaggerated shading's terms (shaders/relief.frag.glsl). The result is
// three RGBA32F textures, in0 = (s1, s2, mask, base), in1 = (n.xyz, detail) and in2 = (depth, k1, k2, 0)
// (the G-buffer's second target), row 0 = the image top (the G-buffer and the blur passes too) (the library's order, which the styles' shaders read), which
// shaders/view.frag.glsl looks up and shades.
import { glMatrix, projectionMatrix, studioCamera, viewMatrix } from "./camera.js";
import { CpuVisibility } from "./visibility.js";

const MAX_RADIUS = 48;   // blur.frag.glsl's u_g[97]
const MAX_SLOTS = 6;     // relief.frag.glsl's u_extra0 .. u_extra5
const TEX_SHIFT = 12;
const TEX_WIDTH = 1 << TEX_SHIFT;  // the mesh textures' width (texel i at (i % TEX_WIDTH, i / TEX_WIDTH))
const ZERO4 = new Float32Array(4);

export async function shaderSource(name) {
    const res = await fetch(`static/shaders/${name}`);
    if (!res.ok) throw new Error(`shader ${name}: ${res.status}`);
    return res.text();
}

function compile(gl, type, source, name) {
    const sh = gl.createShader(type);
    gl.shaderSource(sh, source);
    gl.compileShader(sh);
    if (!gl.getShaderParameter(sh, gl.COMPILE_STATUS)) throw new Error(`${name}: ${gl.getShaderInfoLog(sh)}`);
    return sh;
}

export function program(gl, vs, fs, names) {
    const p = gl.createProgram();
    gl.attachShader(p, compile(gl, gl.VERTEX_SHADER, vs, names[0]));
    gl.attachShader(p, compile(gl, gl.FRAGMENT_SHADER, fs, names[1]));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(`link ${names}: ${gl.getProgramInfoLog(p)}`);
    const uniforms = {};
    const n = gl.getProgramParameter(p, gl.ACTIVE_UNIFORMS);
    for (let i = 0; i < n; i++) {
        const u = gl.getActiveUniform(p, i);
        uniforms[u.name.replace(/\[0\]$/, "")] = gl.getUniformLocation(p, u.name);
    }
    return { p, uniforms };
}

export function withDefines(src, defines) {
    const text = Object.entries(defines).map(([k, v]) => `#define ${k} ${v}\n`).join("");
    return src.replace(/^(#version[^\n]*\n)/, `$1${text}`);
}

export function floatTarget(gl, w, h) {
    const t = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, t);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    gl.texStorage2D(gl.TEXTURE_2D, 1, gl.RGBA32F, w, h);
    return t;
}

export function framebuffer(gl, textures, depth) {
    const fb = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
    textures.forEach((t, i) => gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0 + i, gl.TEXTURE_2D, t, 0));
    if (depth) gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, depth);
    const status = gl.checkFramebufferStatus(gl.FRAMEBUFFER);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    if (status !== gl.FRAMEBUFFER_COMPLETE) throw new Error(`framebuffer incomplete (0x${status.toString(16)})`);
    return fb;
}

/** filters.gaussian_kernels1d: the sampled Gaussian, radius ceil(truncate sigma) (at least 1), sum 1. */
export function gaussianKernel(sigma, truncate) {
    const r = Math.max(1, Math.ceil(truncate * sigma));
    const g = new Float64Array(2 * r + 1);
    let sum = 0;
    for (let i = -r; i <= r; i++) { g[i + r] = Math.exp(-0.5 * (i / sigma) ** 2); sum += g[i + r]; }
    for (let i = 0; i < g.length; i++) g[i] /= sum;
    return { radius: r, g: Float32Array.from(g) };
}

/** styles.exaggerated.scale_weights(b, lam): k_i = sigma_i^lam / sum_j sigma_j^lam, sigma_i = sqrt(2)^i. */
export function scaleWeights(b, lam) {
    const e = [];
    for (let i = 0; i <= b; i++) e.push(lam * i * Math.log(Math.SQRT2));
    const mx = Math.max(...e), w = e.map((x) => Math.exp(x - mx)), s = w.reduce((a, c) => a + c, 0);
    return w.map((x) => x / s);
}

/** The mesh message of /api/mesh (views.pack_mesh): header and typed views into its payload. */
export function decodeMesh(header, payload) {
    const V = header.vertices, F = header.faces, S = header.smoothed_channels;
    let o = 0;
    const take = (T, n) => { const a = new T(payload, o, n); o += 4 * n; return a; };
    return {
        header, V, F, S,
        positions: take(Float32Array, 3 * V), normals: take(Float32Array, 3 * V),
        curvature: take(Float32Array, 2 * V), smoothed: take(Float32Array, S * V), faces: take(Uint32Array, 3 * F),
    };
}

export class Pipeline {
    constructor(gl) {
        this.gl = gl;
        if (!gl.getExtension("EXT_color_buffer_float")) {
            throw new Error("this browser's WebGL2 cannot render to float32 targets (no EXT_color_buffer_float)");
        }
        this.size = null;
        this.mesh = null;
        this.programs = new Map();
        this.vao = gl.createVertexArray();  // the full-screen triangle (no attributes)
        this.lastCamera = null;
        // Where the visible triangle per pixel is decided: "cpu" (visibility.js), "gpu"
        // (visibility.frag.glsl) or "auto": both timed on a mesh's first frame, the faster kept.
        this.visibility = "auto";
        this.cpuVisibility = new CpuVisibility();
    }

    async init() {
        const names = ["gbuffer.vert.glsl", "visibility.frag.glsl", "gbuffer.frag.glsl", "fullscreen.vert.glsl",
                       "blur.frag.glsl", "relief.frag.glsl"];
        const src = await Promise.all(names.map(shaderSource));
        this.src = Object.fromEntries(names.map((n, i) => [n, src[i]]));
        this.maxDrawBuffers = this.gl.getParameter(this.gl.MAX_DRAW_BUFFERS);
        // float32 textures filtered by the sampler: the blur passes' bilinear tap pairs
        this.linearFloat = !!this.gl.getExtension("OES_texture_float_linear");
    }

    // The visibility pass (triangle ids, coverage) for a mesh of `stride` texels a vertex.
    _visibilityProgram(stride) {
        const key = `v${stride}`;
        let p = this.programs.get(key);
        if (!p) {
            const defs = { TEX_WIDTH, STRIDE: stride };
            p = program(this.gl, withDefines(this.src["gbuffer.vert.glsl"], defs),
                        withDefines(this.src["visibility.frag.glsl"], defs), ["gbuffer.vert.glsl", "visibility.frag.glsl"]);
            this.programs.set(key, p);
        }
        return p;
    }

    // One blur pass (blur.frag.glsl) for a kernel radius.
    _blurProgram(pass, radius) {
        const pairs = this.linearFloat && this.pairs !== false ? 1 : 0;
        const key = `b${pass}/${radius}/${pairs}`;
        let p = this.programs.get(key);
        if (!p) {
            const fs = withDefines(this.src["blur.frag.glsl"], { RADIUS: radius, PASS: pass, PAIRS: pairs });
            p = program(this.gl, this.src["fullscreen.vert.glsl"], fs, ["fullscreen.vert.glsl", `blur.frag.glsl (${key})`]);
            this.programs.set(key, p);
        }
        return p;
    }

    // The attribute pass writing `slots` extra targets from a mesh of `stride` texels a vertex.
    _gbufferProgram(slots, stride) {
        const key = `g${slots}/${stride}`;
        let p = this.programs.get(key);
        if (p) return p;
        let fDecl = "", fCopy = "", fZero = "";
        for (let i = 0; i < slots; i++) {
            fDecl += `layout(location = ${2 + i}) out vec4 o_extra${i};\n`;
            fCopy += `o_extra${i} = b.x * vtx(i0, ${2 + i}) + b.y * vtx(i1, ${2 + i}) + b.z * vtx(i2, ${2 + i});\n`;
            fZero += `o_extra${i} = vec4(0.0);\n`;
        }
        const defs = { TEX_WIDTH, TEX_SHIFT, STRIDE: stride };
        const fs = withDefines(this.src["gbuffer.frag.glsl"], defs).replace("// @EXTRA_DECL", fDecl)
            .replace("// @EXTRA_COPY", fCopy).replace("// @EXTRA_ZERO", fZero);
        p = program(this.gl, this.src["fullscreen.vert.glsl"], fs, ["fullscreen.vert.glsl", `gbuffer.frag.glsl (${slots} extra)`]);
        this.programs.set(key, p);
        return p;
    }

    _reliefProgram(slots, fit) {
        const key = `r${slots}/${fit}`;
        let p = this.programs.get(key);
        if (!p) {
            const fs = withDefines(this.src["relief.frag.glsl"], { N_EXTRA: slots, FIT_L0: fit ? 1 : 0 });
            p = program(this.gl, this.src["fullscreen.vert.glsl"], fs, ["fullscreen.vert.glsl", `relief.frag.glsl (${key})`]);
            this.programs.set(key, p);
        }
        return p;
    }

    /** Upload a mesh (decodeMesh) once, as two textures the G-buffer pass reads: per vertex
     *  (p.xyz, k1), (n.xyz, k2) and the smoothed normals in vec4 slots; per triangle its indices. */
    setMesh(mesh) {
        const gl = this.gl;
        if (this.mesh) { gl.deleteTexture(this.mesh.vtx); gl.deleteTexture(this.mesh.faces); }
        const slots = Math.ceil(mesh.S / 4), stride = 2 + slots;
        if (slots > MAX_SLOTS || 2 + slots > this.maxDrawBuffers) {
            throw new Error(`smoothed normals: ${mesh.S} channels need ${2 + slots} draw buffers, this WebGL2 has ${this.maxDrawBuffers}`);
        }
        const texels = mesh.V * stride, rows = Math.ceil(texels / TEX_WIDTH);
        const maxSize = gl.getParameter(gl.MAX_TEXTURE_SIZE);
        if (rows > maxSize || Math.ceil(mesh.F / TEX_WIDTH) > maxSize) {
            throw new Error(`mesh: ${mesh.V} vertices and ${mesh.F} faces are more than this WebGL2's textures hold`);
        }
        const data = new Float32Array(TEX_WIDTH * rows * 4);
        for (let v = 0; v < mesh.V; v++) {
            const o = 4 * stride * v;
            data[o] = mesh.positions[3 * v]; data[o + 1] = mesh.positions[3 * v + 1]; data[o + 2] = mesh.positions[3 * v + 2];
            data[o + 3] = mesh.curvature[2 * v];
            data[o + 4] = mesh.normals[3 * v]; data[o + 5] = mesh.normals[3 * v + 1]; data[o + 6] = mesh.normals[3 * v + 2];
            data[o + 7] = mesh.curvature[2 * v + 1];
            for (let c = 0; c < mesh.S; c++) data[o + 8 + c] = mesh.smoothed[mesh.S * v + c];
        }
        const frows = Math.ceil(mesh.F / TEX_WIDTH), fdata = new Uint32Array(TEX_WIDTH * frows * 4);
        for (let t = 0; t < mesh.F; t++) {
            fdata[4 * t] = mesh.faces[3 * t]; fdata[4 * t + 1] = mesh.faces[3 * t + 1]; fdata[4 * t + 2] = mesh.faces[3 * t + 2];
        }
        const tex = (internal, format, type, h, d) => {
            const t = gl.createTexture();
            gl.bindTexture(gl.TEXTURE_2D, t);
            for (const k of [gl.TEXTURE_MIN_FILTER, gl.TEXTURE_MAG_FILTER]) gl.texParameteri(gl.TEXTURE_2D, k, gl.NEAREST);
            gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
            gl.texImage2D(gl.TEXTURE_2D, 0, internal, TEX_WIDTH, h, 0, format, type, d);
            return t;
        };
        this.mesh = {
            positions: mesh.positions, faceList: mesh.faces, visibility: null,
            vtx: tex(gl.RGBA32F, gl.RGBA, gl.FLOAT, rows, data),
            faces: tex(gl.RGBA32UI, gl.RGBA_INTEGER, gl.UNSIGNED_INT, frows, fdata),
            count: 3 * mesh.F, slots, stride, header: mesh.header,
            bounds: { center: mesh.header.center, radius: mesh.header.radius },
        };
        this._allocate(this.size ? this.size[0] : 0, this.size ? this.size[1] : 0, true);
    }

    /** Replace the uploaded mesh's per-vertex data in place (an animation frame, studio/static/js/animation.js):
     *  `frame` has decodeMesh's positions, normals, curvature and smoothed arrays for the same V and S
     *  (kept by reference: the CPU visibility step reads `positions` at the next frame). */
    setVertices(frame) {
        const gl = this.gl, m = this.mesh, V = m.header.vertices, S = m.header.smoothed_channels, stride = m.stride;
        const rows = Math.ceil(V * stride / TEX_WIDTH);
        if (!m.scratch) m.scratch = new Float32Array(TEX_WIDTH * rows * 4);
        const data = m.scratch, { positions: p, normals: n, curvature: k, smoothed: sm } = frame;
        for (let v = 0; v < V; v++) {
            const o = 4 * stride * v;
            data[o] = p[3 * v]; data[o + 1] = p[3 * v + 1]; data[o + 2] = p[3 * v + 2]; data[o + 3] = k[2 * v];
            data[o + 4] = n[3 * v]; data[o + 5] = n[3 * v + 1]; data[o + 6] = n[3 * v + 2]; data[o + 7] = k[2 * v + 1];
            for (let c = 0; c < S; c++) data[o + 8 + c] = sm[S * v + c];
        }
        gl.bindTexture(gl.TEXTURE_2D, m.vtx);
        gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
        gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, TEX_WIDTH, rows, gl.RGBA, gl.FLOAT, data);
        m.positions = p;  // what the CPU visibility step (visibility.js) reads
    }

    // Render targets for a W x H view (and the mesh's number of extra slots).
    _allocate(w, h, force = false) {
        if (!w || !h) return;
        const slots = this.mesh ? this.mesh.slots : 0;
        if (!force && this.size && this.size[0] === w && this.size[1] === h && this.slots === slots) return;
        const gl = this.gl;
        if (this.targets) {
            for (const t of this.targets.textures) gl.deleteTexture(t);
            for (const f of this.targets.fbos) gl.deleteFramebuffer(f);
            gl.deleteRenderbuffer(this.targets.depth);
        }
        const depth = gl.createRenderbuffer();
        gl.bindRenderbuffer(gl.RENDERBUFFER, depth);
        gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT24, w, h);
        const g = [floatTarget(gl, w, h), floatTarget(gl, w, h)], ids = floatTarget(gl, w, h);
        const idsCpu = gl.createTexture();  // the CPU visibility's ids (R32F, uploaded per frame)
        gl.bindTexture(gl.TEXTURE_2D, idsCpu);
        for (const k of [gl.TEXTURE_MIN_FILTER, gl.TEXTURE_MAG_FILTER]) gl.texParameteri(gl.TEXTURE_2D, k, gl.NEAREST);
        gl.texStorage2D(gl.TEXTURE_2D, 1, gl.R32F, w, h);
        const extra = [];
        for (let i = 0; i < slots; i++) extra.push(floatTarget(gl, w, h));
        const h0 = floatTarget(gl, w + 2, h), h1 = floatTarget(gl, w + 2, h + 2);
        // the blur passes' inputs, read in bilinear tap pairs: (n, m) and pass 0's output
        for (const t of [g[0], h0]) {
            if (!this.linearFloat) continue;
            gl.bindTexture(gl.TEXTURE_2D, t);
            gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR);
            gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
        }
        const in0 = floatTarget(gl, w, h), in1 = floatTarget(gl, w, h), in2 = g[1];
        const spans = floatTarget(gl, h + 2, 1);  // the blur passes' columns per row (_rowSpans)
        const visFbo = framebuffer(gl, [ids], depth);
        const gFbo = framebuffer(gl, [...g, ...extra]);
        const b0 = framebuffer(gl, [h0]), b1 = framebuffer(gl, [h1]);
        const rFbo = framebuffer(gl, [in0, in1]);
        this.targets = { g, ids, idsCpu, extra, h0, h1, in0, in1, in2, spans, visFbo, gFbo, b0, b1, rFbo, depth,
                         spanData: new Float32Array(4 * (h + 2)), fgLo: new Int32Array(h), fgHi: new Int32Array(h),
                         textures: [...g, ids, idsCpu, ...extra, h0, h1, in0, in1, spans], fbos: [visFbo, gFbo, b0, b1, rFbo] };
        this.size = [w, h];
        this.slots = slots;
    }

    // The pixels the mesh can cover, from its bounding box's corners: [x0, y0, x1, y1] in GL rows
    // (bottom first), inclusive, grown by a pixel; the whole image when a corner is behind the eye.
    _screenRect(cam, w, h) {
        const [lo, hi] = this.mesh.header.bbox || [[-1e30, -1e30, -1e30], [1e30, 1e30, 1e30]];
        const M = clipMatrix(cam);
        let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
        for (let c = 0; c < 8; c++) {
            const p = [c & 1 ? hi[0] : lo[0], c & 2 ? hi[1] : lo[1], c & 4 ? hi[2] : lo[2], 1];
            const clip = [0, 1, 3].map((r) => M[4 * r] * p[0] + M[4 * r + 1] * p[1] + M[4 * r + 2] * p[2] + M[4 * r + 3]);
            if (!(clip[2] > 1e-9) || !Number.isFinite(clip[0] / clip[2])) return [0, 0, w - 1, h - 1];
            const sx = (clip[0] / clip[2] * 0.5 + 0.5) * w, sy = (clip[1] / clip[2] * 0.5 + 0.5) * h;
            x0 = Math.min(x0, sx); x1 = Math.max(x1, sx); y0 = Math.min(y0, sy); y1 = Math.max(y1, sy);
        }
        const clampX = (v) => Math.max(0, Math.min(w - 1, v)), clampY = (v) => Math.max(0, Math.min(h - 1, v));
        return [clampX(Math.floor(x0) - 1), clampY(Math.floor(y0) - 1), clampX(Math.ceil(x1) + 1), clampY(Math.ceil(y1) + 1)];
    }

    // The visible triangle per pixel of rect (GL rows), by the CPU (visibility.js) or the GPU pass;
    // returns the texture the attribute pass reads (triangle index + 1, 0 on background).
    _visibility(cam, w, h, rect) {
        const m = this.mesh;
        let mode = this.visibility;
        if (mode === "auto") mode = m.visibility;
        if (!mode) {  // a mesh's first frame: time both and keep the faster
            const px = new Float32Array(4), t0 = performance.now();
            const cpu = this._cpuVisibility(cam, w, h, rect);
            if (!cpu) return this._gpuVisibility(cam, w, h);
            this.gl.bindFramebuffer(this.gl.FRAMEBUFFER, this.targets.gFbo);
            this.gl.readPixels(0, 0, 1, 1, this.gl.RGBA, this.gl.FLOAT, px);
            const t1 = performance.now();
            const gpu = this._gpuVisibility(cam, w, h);
            this.gl.bindFramebuffer(this.gl.FRAMEBUFFER, this.targets.visFbo);
            this.gl.readPixels(0, 0, 1, 1, this.gl.RGBA, this.gl.FLOAT, px);
            const t2 = performance.now();
            m.visibility = t1 - t0 <= t2 - t1 ? "cpu" : "gpu";
            m.visibilityMs = { cpu: t1 - t0, gpu: t2 - t1 };
            return m.visibility === "cpu" ? cpu : gpu;
        }
        this.lastVisibility = mode;
        return (mode === "cpu" && this._cpuVisibility(cam, w, h, rect)) || this._gpuVisibility(cam, w, h);
    }

    // The blur passes' columns per image row (rows from the top; texel y + 1 for rows -1 .. h), from the covered
    // pixels' first and last column per row (ids: the CPU visibility's, over rect; null: every column):
    // pass 1 where a foreground pixel lies within one step (the relief pass's central differences),
    // pass 0 where pass 1 reads it (RADIUS rows up or down) and foreground lies within RADIUS columns.
    _rowSpans(ids, rect, w, h, r) {
        const T = this.targets, d = T.spanData, lo = T.fgLo, hi = T.fgHi;
        if (!ids || this.spans === false) {
            for (let i = 0; i < h + 2; i++) { d[4 * i] = -1; d[4 * i + 1] = w; d[4 * i + 2] = -1; d[4 * i + 3] = w; }
        } else {
            const [x0, y0, x1, y1] = rect, rw = x1 - x0 + 1;
            lo.fill(w + 1 + 2 * r); hi.fill(-2 - 2 * r);
            for (let y = y0; y <= y1; y++) {  // GL row y is row h - 1 - y from the top
                const o = (y - y0) * rw;
                let a = 0;
                while (a < rw && ids[o + a] === 0) a++;
                if (a === rw) continue;
                let b = rw - 1;
                while (ids[o + b] === 0) b--;
                lo[h - 1 - y] = x0 + a; hi[h - 1 - y] = x0 + b;
            }
            // pass 1, rows -1 .. h
            for (let y = -1; y <= h; y++) {
                let l = Infinity, u = -Infinity;
                for (let k = y - 1; k <= y + 1; k++) {
                    if (k < 0 || k >= h) continue;
                    if (lo[k] < l) l = lo[k];
                    if (hi[k] > u) u = hi[k];
                }
                d[4 * (y + 1) + 2] = l - 1; d[4 * (y + 1) + 3] = u + 1;
            }
            // pass 0, rows 0 .. h - 1: the hull of pass 1's spans over rows y - r .. y + r, within r of foreground
            for (let y = 0; y < h; y++) {
                let l = Infinity, u = -Infinity;
                for (let k = Math.max(-1, y - r); k <= Math.min(h, y + r); k++) {
                    const i = 4 * (k + 1);
                    if (d[i + 2] < l) l = d[i + 2];
                    if (d[i + 3] > u) u = d[i + 3];
                }
                d[4 * (y + 1)] = Math.max(l, lo[y] - r); d[4 * (y + 1) + 1] = Math.min(u, hi[y] + r);
            }
        }
        const gl = this.gl;
        gl.activeTexture(gl.TEXTURE1);
        gl.bindTexture(gl.TEXTURE_2D, T.spans);
        gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
        gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, h + 2, 1, gl.RGBA, gl.FLOAT, d);
    }

    _cpuVisibility(cam, w, h, [x0, y0, x1, y1]) {
        const m = this.mesh, gl = this.gl;
        const tc = performance.now();
        const ids = this.cpuVisibility.run(m.positions, m.faceList, clipMatrix(cam), w, h, [x0, y0, x1, y1]);
        this.cpuMs = performance.now() - tc;
        if (!ids) return null;
        this.cpuIds = ids;
        this.cpuRect = [x0, y0, x1, y1];
        gl.activeTexture(gl.TEXTURE2);
        gl.bindTexture(gl.TEXTURE_2D, this.targets.idsCpu);
        gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
        gl.texSubImage2D(gl.TEXTURE_2D, 0, x0, y0, x1 - x0 + 1, y1 - y0 + 1, gl.RED, gl.FLOAT, ids);
        this.lastVisibility = "cpu";
        return this.targets.idsCpu;
    }

    _gpuVisibility(cam, w, h) {
        const gl = this.gl, T = this.targets, m = this.mesh;
        gl.bindFramebuffer(gl.FRAMEBUFFER, T.visFbo);
        gl.viewport(0, 0, w, h);
        gl.disable(gl.SCISSOR_TEST);
        gl.enable(gl.DEPTH_TEST);
        gl.depthFunc(gl.LESS);
        gl.enable(gl.CULL_FACE);
        gl.frontFace(gl.CCW);
        gl.cullFace(gl.BACK);
        gl.clearBufferfv(gl.COLOR, 0, [0, 0, 0, 0]);
        gl.clearBufferfv(gl.DEPTH, 0, [1]);
        const vp = this._visibilityProgram(m.stride), vu = vp.uniforms;
        gl.useProgram(vp.p);
        gl.uniformMatrix4fv(vu.u_view, false, glMatrix(cam.view));
        gl.uniformMatrix4fv(vu.u_proj, false, glMatrix(cam.proj));
        gl.uniform2f(vu.u_viewport, w, h);
        gl.activeTexture(gl.TEXTURE0);
        gl.bindTexture(gl.TEXTURE_2D, m.vtx);
        gl.uniform1i(vu.u_vtx, 0);
        gl.activeTexture(gl.TEXTURE1);
        gl.bindTexture(gl.TEXTURE_2D, m.faces);
        gl.uniform1i(vu.u_faces, 1);
        gl.bindVertexArray(this.vao);
        gl.drawArrays(gl.TRIANGLES, 0, m.count);
        gl.disable(gl.DEPTH_TEST);
        gl.disable(gl.CULL_FACE);
        this.lastVisibility = "gpu";
        return T.ids;
    }

    // The Gaussian (gaussianKernel) and its bilinear pairs (blur.frag.glsl): taps k, k + 1 for
    // k = 1, 3, ... (the last alone when the radius is odd); kept while sigma and truncate stay.
    _kernel(sigma, truncate) {
        const c = this.kernelCache;
        if (c && c.sigma === sigma && c.truncate === truncate) return c;
        const { radius, g } = gaussianKernel(sigma, truncate);
        const npair = (radius + 1) >> 1, pw = new Float32Array(npair), po = new Float32Array(npair);
        for (let j = 0; j < npair; j++) {
            const k = 2 * j + 1, a = g[radius + k], b = k + 1 <= radius ? g[radius + k + 1] : 0;
            pw[j] = a + b;
            po[j] = k + b / (a + b);
        }
        this.kernelCache = { sigma, truncate, radius, g, pw, po };
        return this.kernelCache;
    }

    /** The library's camera for this view (camera.js), with its matrices. */
    camera(p) {
        const [w, h] = [p.width, p.height];
        const cam = studioCamera(this.mesh.bounds, w, h, p.yaw, p.pitch, p.zoom, p.fov);
        return { ...cam, view: viewMatrix(cam), proj: projectionMatrix(cam, w / h) };
    }

    /**
     * One view's per-pixel inputs: G-buffer, the two blur passes, S (or L for fitting L0).
     * p: {width, height, yaw, pitch, zoom, fov, sigma, truncate, scale, light, contrast, numScales, lam, exaggerated}.
     */
    run(p, fit = false) {
        const gl = this.gl, t0 = performance.now();
        // profile: wait for the GPU after each pass (one-pixel read-back) and keep the times
        const px = new Float32Array(4), marks = [];
        const mark = (name) => {
            if (!this.profile) return;
            gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.FLOAT, px);
            marks.push([name, performance.now()]);
        };
        this._allocate(p.width, p.height);
        const T = this.targets, [w, h] = this.size, m = this.mesh;
        const cam = this.camera(p);
        this.lastCamera = cam;
        const slots = p.exaggerated ? m.slots : 0;
        // 1. G-buffer: the visible triangle per pixel (coverage as the library's rasteriser decides it;
        // back faces culled, as the library's default), then every channel at the pixel centre.
        // Only the mesh's screen rectangle is shaded from here on: the G-buffer and the descriptor
        // are cleared to 0 (background) and the passes are scissored (the blur passes read no
        // texel outside what they computed: see below).
        let [x0, y0, x1, y1] = this._screenRect(cam, w, h);
        const kern = this._kernel(p.sigma, p.truncate), r = kern.radius;
        const idTex = this._visibility(cam, w, h, [x0, y0, x1, y1]);
        if (this.lastVisibility === "cpu") {
            // the covered pixels' own bounding box, grown by a pixel, is tighter than the mesh box's
            const b = this.cpuVisibility.bounds || [x0, y0, x0, y0];
            [x0, y0, x1, y1] = [Math.max(x0, b[0] - 1), Math.max(y0, b[1] - 1), Math.min(x1, b[2] + 1), Math.min(y1, b[3] + 1)];
        }
        this.rect = [x0, y0, x1, y1];  // the pixels that can be foreground (GL rows): view.js shades only these
        this._rowSpans(this.lastVisibility === "cpu" ? this.cpuIds : null, this.cpuRect, w, h, r);
        // from here on rows count from the image top (the G-buffer, blur and descriptor targets)
        [y0, y1] = [h - 1 - y1, h - 1 - y0];
        gl.bindFramebuffer(gl.FRAMEBUFFER, T.gFbo);
        mark("visibility");
        const scissor = (x, y, xe, ye) => { gl.enable(gl.SCISSOR_TEST); gl.scissor(x, y, xe - x + 1, ye - y + 1); };
        const e0 = 2, bufs = [gl.COLOR_ATTACHMENT0, gl.COLOR_ATTACHMENT1];
        for (let i = 0; i < m.slots; i++) bufs.push(i < slots ? gl.COLOR_ATTACHMENT0 + e0 + i : gl.NONE);
        gl.drawBuffers(bufs);
        gl.viewport(0, 0, w, h);  // (the CPU visibility sets none: after a resize the last one is stale)
        // Outside the rectangle every G-buffer and descriptor texel is 0 (the extra slots are read at
        // foreground pixels only): the passes write every pixel inside it (0 on background), so only
        // what the last frame wrote outside this one's rectangle is cleared.
        const prev = T.written;
        const stale = prev && !(prev[0] >= x0 && prev[1] >= y0 && prev[2] <= x1 && prev[3] <= y1);
        if (stale) {
            scissor(...prev);
            for (let i = 0; i < 2; i++) gl.clearBufferfv(gl.COLOR, i, ZERO4);
        }
        T.written = [x0, y0, x1, y1];
        scissor(x0, y0, x1, y1);
        const gp = this._gbufferProgram(slots, m.stride), gu = gp.uniforms;
        gl.useProgram(gp.p);
        gl.uniformMatrix4fv(gu.u_view, false, glMatrix(cam.view));
        const vm = cam.view;  // row-major: eye = -R^T t
        gl.uniform3f(gu.u_eye, -(vm[0] * vm[3] + vm[4] * vm[7] + vm[8] * vm[11]), -(vm[1] * vm[3] + vm[5] * vm[7] + vm[9] * vm[11]),
                     -(vm[2] * vm[3] + vm[6] * vm[7] + vm[10] * vm[11]));
        gl.uniform2f(gu.u_focal, cam.proj[0], cam.proj[5]);
        gl.uniform2i(gu.u_size, w, h);
        gl.activeTexture(gl.TEXTURE0);
        gl.bindTexture(gl.TEXTURE_2D, m.vtx);
        gl.uniform1i(gu.u_vtx, 0);
        gl.activeTexture(gl.TEXTURE1);
        gl.bindTexture(gl.TEXTURE_2D, m.faces);
        gl.uniform1i(gu.u_faces, 1);
        gl.activeTexture(gl.TEXTURE2);
        gl.bindTexture(gl.TEXTURE_2D, idTex);
        gl.uniform1i(gu.u_id, 2);
        gl.drawArrays(gl.TRIANGLES, 0, 3);
        gl.disable(gl.SCISSOR_TEST);
        mark("gbuffer");
        // 2. the normalised convolution, x then y, on the image grown by one pixel.
        const { radius, g, pw, po } = kern;  // radius = r above
        if (radius > MAX_RADIUS) throw new Error(`sigma: a kernel radius of ${radius} px is beyond the page's ${MAX_RADIUS}`);
        gl.bindVertexArray(this.vao);
        gl.activeTexture(gl.TEXTURE1);
        gl.bindTexture(gl.TEXTURE_2D, T.spans);
        gl.activeTexture(gl.TEXTURE0);
        // The relief pass reads the grown grid at pixels x0-1..x1+1, y0-1..y1+1 (texels one more);
        // pass 1 there reads pass 0 at the same columns and r rows more each way.
        const rects = [[x0, Math.max(0, y0 - 1 - r), x1 + 2, Math.min(h - 1, y1 + 1 + r)], [x0, y0, x1 + 2, y1 + 2]];
        for (const [pass, fbo, src, tw, th] of [[0, T.b0, T.g[0], w + 2, h], [1, T.b1, T.h0, w + 2, h + 2]]) {
            const bp = this._blurProgram(pass, radius), bu = bp.uniforms;
            gl.useProgram(bp.p);
            gl.uniform1fv(bu.u_g, g);
            if (bu.u_pw) { gl.uniform1fv(bu.u_pw, pw); gl.uniform1fv(bu.u_po, po); }
            gl.uniform2i(bu.u_size, w, h);
            if (bu.u_srcSize) gl.uniform2f(bu.u_srcSize, pass === 0 ? w : w + 2, h);
            gl.uniform1i(bu.u_src, 0);
            gl.uniform1i(bu.u_spans, 1);
            gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
            gl.viewport(0, 0, tw, th);
            scissor(...rects[pass]);
            gl.bindTexture(gl.TEXTURE_2D, src);
            gl.drawArrays(gl.TRIANGLES, 0, 3);
            mark(`blur${pass}`);
        }
        gl.disable(gl.SCISSOR_TEST);
        // 3. S (and exaggerated shading's terms).
        const rp = this._reliefProgram(slots, fit), ru = rp.uniforms;
        gl.bindFramebuffer(gl.FRAMEBUFFER, T.rFbo);
        gl.drawBuffers([gl.COLOR_ATTACHMENT0, gl.COLOR_ATTACHMENT1]);
        gl.viewport(0, 0, w, h);
        if (stale) {
            scissor(...prev);
            for (let i = 0; i < 2; i++) gl.clearBufferfv(gl.COLOR, i, ZERO4);
        }
        scissor(x0, y0, x1, y1);
        gl.useProgram(rp.p);
        const units = [["u_g0", T.g[0]], ["u_g1", T.g[1]], ["u_blur", T.h1]];
        for (let i = 0; i < slots; i++) units.push([`u_extra${i}`, T.extra[i]]);
        units.forEach(([name, tex], i) => {
            gl.activeTexture(gl.TEXTURE0 + i);
            gl.bindTexture(gl.TEXTURE_2D, tex);
            if (ru[name]) gl.uniform1i(ru[name], i);
        });
        if (ru.u_scale) gl.uniform1f(ru.u_scale, p.scale);
        if (ru.u_threshold) gl.uniform1f(ru.u_threshold, m.header.planar_threshold);
        if (slots) {
            const v = cam.view, b = p.numScales;
            // mat3(u_view) in column-major order: the view matrix's rotation rows go in as columns.
            gl.uniformMatrix3fv(ru.u_rot, false, new Float32Array([v[0], v[4], v[8], v[1], v[5], v[9], v[2], v[6], v[10]]));
            gl.uniform3fv(ru.u_light, p.light);
            gl.uniform1f(ru.u_contrast, p.contrast);
            gl.uniform1i(ru.u_scales, b);
            const k = new Float32Array(8);
            scaleWeights(b, p.lam).forEach((x, i) => { k[i] = x; });
            gl.uniform1fv(ru.u_k, k);
        }
        gl.drawArrays(gl.TRIANGLES, 0, 3);
        gl.disable(gl.SCISSOR_TEST);
        mark("relief");
        if (this.profile) {
            let last = t0;
            this.passesMs = Object.fromEntries(marks.map(([n, t]) => { const d = t - last; last = t; return [n, d]; }));
            if (this.lastVisibility === "cpu") this.passesMs.visibilityCpu = this.cpuMs;
        }
        gl.activeTexture(gl.TEXTURE0);
        gl.bindFramebuffer(gl.FRAMEBUFFER, null);
        this.generation = (this.generation || 0) + 1;
        return performance.now() - t0;
    }

    /** in0 (in1, in2) as float32 (H, W, 4), row 0 = the image top (texture row 0, as stored). */
    readInputs(which = 0) {
        const gl = this.gl, [w, h] = this.size, out = new Float32Array(w * h * 4);
        // in2 is the G-buffer's second target
        gl.bindFramebuffer(gl.READ_FRAMEBUFFER, which === 2 ? this.targets.gFbo : this.targets.rFbo);
        gl.readBuffer(which === 2 ? gl.COLOR_ATTACHMENT1 : gl.COLOR_ATTACHMENT0 + which);
        gl.readPixels(0, 0, w, h, gl.RGBA, gl.FLOAT, out);
        gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
        return out;
    }

    /** in0 at pixel (x, y), row 0 = the image top. */
    inputAt(x, y) {
        const gl = this.gl, px = new Float32Array(4);
        gl.bindFramebuffer(gl.READ_FRAMEBUFFER, this.targets.rFbo);
        gl.readBuffer(gl.COLOR_ATTACHMENT0);
        gl.readPixels(x, y, 1, 1, gl.RGBA, gl.FLOAT, px);
        gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
        return px;
    }
}

/** proj * view, row-major (float64). */
function clipMatrix(cam) {
    const M = [];
    for (let i = 0; i < 4; i++) for (let j = 0; j < 4; j++) {
        let v = 0;
        for (let k = 0; k < 4; k++) v += cam.proj[4 * i + k] * cam.view[4 * k + j];
        M.push(v);
    }
    return M;
}

/**
 * relief.auto_scale: factor x the quantile of L over the pixels with mask > 0.5 that are curved on
 * screen (L >= flat, defaults.FLAT_CURVEDNESS), torch.quantile's linear rule; `fallback` when none is.
 */
export function autoScale(in0, minScale, fallback, flat, quantile = 0.5, factor = 2.0) {
    const vals = [];
    for (let i = 0; i < in0.length; i += 4) if (in0[i + 2] > 0.5 && in0[i] >= flat) vals.push(in0[i]);
    if (!vals.length) return fallback;
    const s = Float32Array.from(vals).sort();
    const pos = (s.length - 1) * quantile, lo = Math.floor(pos), hi = Math.min(lo + 1, s.length - 1);
    const q = s[lo] + (s[hi] - s[lo]) * (pos - lo);
    return Math.max(minScale, factor * q);
}
