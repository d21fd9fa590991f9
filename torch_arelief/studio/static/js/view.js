// WebGL2: the per-pixel inputs as float16 textures, the ARM and toon textures as float32,
// and one full-screen pass doing the lookup and the style (shaders/view.frag.glsl).

const STYLE_CODE = { cel: 0, descriptor: 0, lambert: 1, xtoon: 2, counter: 3, exaggerated: 4 };

async function shaderSource(name) {
    const res = await fetch(`/static/shaders/${name}`);
    if (!res.ok) throw new Error(`shader ${name}: ${res.status}`);
    return res.text();
}

function compile(gl, type, source, name) {
    const sh = gl.createShader(type);
    gl.shaderSource(sh, source);
    gl.compileShader(sh);
    if (!gl.getShaderParameter(sh, gl.COMPILE_STATUS)) {
        throw new Error(`${name}: ${gl.getShaderInfoLog(sh)}`);
    }
    return sh;
}

function program(gl, vs, fs, names) {
    const p = gl.createProgram();
    gl.attachShader(p, compile(gl, gl.VERTEX_SHADER, vs, names[0]));
    gl.attachShader(p, compile(gl, gl.FRAGMENT_SHADER, fs, names[1]));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(`link ${names}: ${gl.getProgramInfoLog(p)}`);
    const uniforms = {};
    const n = gl.getProgramParameter(p, gl.ACTIVE_UNIFORMS);
    for (let i = 0; i < n; i++) {
        const u = gl.getActiveUniform(p, i);
        uniforms[u.name] = gl.getUniformLocation(p, u.name);
    }
    return { p, uniforms };
}

function nearestTexture(gl) {
    const t = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, t);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    return t;
}

function floatFormat(gl, channels) {
    return {
        1: [gl.R32F, gl.RED], 3: [gl.RGB32F, gl.RGB], 4: [gl.RGBA32F, gl.RGBA],
    }[channels];
}

export class ViewRenderer {
    constructor(canvas) {
        this.canvas = canvas;
        const gl = canvas.getContext("webgl2", {
            antialias: false, alpha: false, depth: false, stencil: false, premultipliedAlpha: false,
            preserveDrawingBuffer: false, powerPreference: "high-performance",
        });
        if (!gl) throw new Error("this browser has no WebGL2");
        this.gl = gl;
        this.vao = gl.createVertexArray();
        this.tex = { in0: nearestTexture(gl), in1: nearestTexture(gl), arm: nearestTexture(gl), toon: nearestTexture(gl) };
        this.width = 0;
        this.height = 0;
        this.armChannels = 1;
        this.toonChannels = 1;
        this.pixel = new Uint8Array(4);
    }

    async init() {
        const [vs, fs, ffs] = await Promise.all([
            shaderSource("fullscreen.vert.glsl"), shaderSource("view.frag.glsl"), shaderSource("floor.frag.glsl"),
        ]);
        this.prog = program(this.gl, vs, fs, ["fullscreen.vert.glsl", "view.frag.glsl"]);
        this.floorProg = program(this.gl, vs, ffs, ["fullscreen.vert.glsl", "floor.frag.glsl"]);
        const dbg = this.gl.getExtension("WEBGL_debug_renderer_info");
        this.renderer = dbg ? this.gl.getParameter(dbg.UNMASKED_RENDERER_WEBGL) : this.gl.getParameter(this.gl.RENDERER);
    }

    // in0, in1: Uint16Array (H, W, 4) float16 bits, row 0 = the image top.
    setInputs(width, height, in0, in1) {
        const gl = this.gl;
        if (this.canvas.width !== width || this.canvas.height !== height) {
            this.canvas.width = width;
            this.canvas.height = height;
        }
        this.width = width;
        this.height = height;
        gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
        for (const [t, data] of [[this.tex.in0, in0], [this.tex.in1, in1]]) {
            gl.bindTexture(gl.TEXTURE_2D, t);
            gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA16F, width, height, 0, gl.RGBA, gl.HALF_FLOAT, data);
        }
    }

    _upload(texture, tex, rect) {
        const gl = this.gl, [internal, format] = floatFormat(gl, tex.channels);
        gl.bindTexture(gl.TEXTURE_2D, texture);
        gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
        if (!rect) {
            gl.texImage2D(gl.TEXTURE_2D, 0, internal, tex.width, tex.height, 0, format, gl.FLOAT, tex.data);
            return;
        }
        if (rect.w <= 0 || rect.h <= 0) return;
        gl.pixelStorei(gl.UNPACK_ROW_LENGTH, tex.width);
        gl.pixelStorei(gl.UNPACK_SKIP_PIXELS, rect.x);
        gl.pixelStorei(gl.UNPACK_SKIP_ROWS, rect.y);
        gl.texSubImage2D(gl.TEXTURE_2D, 0, rect.x, rect.y, rect.w, rect.h, format, gl.FLOAT, tex.data);
        gl.pixelStorei(gl.UNPACK_ROW_LENGTH, 0);
        gl.pixelStorei(gl.UNPACK_SKIP_PIXELS, 0);
        gl.pixelStorei(gl.UNPACK_SKIP_ROWS, 0);
    }

    // The whole ARM (rect undefined) or the texels a dab touched.
    setArm(arm, rect) {
        if (!rect || arm.channels !== this.armChannels || arm.width !== this.armWidth || arm.height !== this.armHeight) {
            rect = undefined;
        }
        this.armChannels = arm.channels;
        this.armWidth = arm.width;
        this.armHeight = arm.height;
        this._upload(this.tex.arm, arm, rect);
    }

    setToon(toon) {
        this.toonChannels = toon.channels;
        this._upload(this.tex.toon, toon);
    }

    // One frame; returns its time in ms, measured around the draw and a one-pixel read-back
    // (the read-back waits for the GPU, so the time is the frame's, not just the call's).
    draw(p) {
        const gl = this.gl, u = this.prog.uniforms;
        const t0 = performance.now();
        gl.viewport(0, 0, this.width, this.height);
        gl.useProgram(this.prog.p);
        gl.bindVertexArray(this.vao);
        const units = [["u_in0", this.tex.in0], ["u_in1", this.tex.in1], ["u_arm", this.tex.arm], ["u_toon", this.tex.toon]];
        units.forEach(([name, t], i) => {
            gl.activeTexture(gl.TEXTURE0 + i);
            gl.bindTexture(gl.TEXTURE_2D, t);
            gl.uniform1i(u[name], i);
        });
        gl.uniform1i(u.u_style, STYLE_CODE[p.style]);
        gl.uniform1i(u.u_armChannels, this.armChannels);
        gl.uniform1i(u.u_toonChannels, this.toonChannels);
        gl.uniform1i(u.u_height, this.height);
        gl.uniform3fv(u.u_light, p.light);
        gl.uniform3fv(u.u_bg, p.background);
        gl.uniform1f(u.u_ambient, p.style === "lambert" ? 0.1 : 0.0);
        gl.uniform1f(u.u_temperature, p.temperature > 0 ? p.temperature : 0.0);
        gl.uniform4fv(u.u_hover, p.hover || [0, 0, 0, 0]);
        gl.drawArrays(gl.TRIANGLES, 0, 3);
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, this.pixel);
        return performance.now() - t0;
    }

    // The drawing buffer as RGBA bytes, row 0 = the image top (call right after draw()).
    readAll() {
        const gl = this.gl, w = this.width, h = this.height;
        const raw = new Uint8Array(w * h * 4), out = new Uint8Array(w * h * 4);
        gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, raw);
        for (let y = 0; y < h; y++) out.set(raw.subarray((h - 1 - y) * w * 4, (h - y) * w * 4), y * w * 4);
        return out;
    }

    // The latency floor: a bare full-screen pass sampling one texture, with one-pixel read-back.
    floorFrame(tex) {
        const gl = this.gl;
        const t0 = performance.now();
        gl.viewport(0, 0, this.width, this.height);
        gl.useProgram(this.floorProg.p);
        gl.bindVertexArray(this.vao);
        gl.activeTexture(gl.TEXTURE0);
        gl.bindTexture(gl.TEXTURE_2D, tex);
        gl.uniform1i(this.floorProg.uniforms.u_tex, 0);
        gl.drawArrays(gl.TRIANGLES, 0, 3);
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, this.pixel);
        return performance.now() - t0;
    }

    floorTexture() {
        const gl = this.gl, w = this.width, h = this.height;
        const t = nearestTexture(gl), data = new Uint8Array(w * h * 4);
        for (let i = 0; i < data.length; i++) data[i] = (i * 7) & 255;
        gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, w, h, 0, gl.RGBA, gl.UNSIGNED_BYTE, data);
        return t;
    }
}
