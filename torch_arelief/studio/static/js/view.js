// WebGL2: the per-pixel inputs (pipeline.js: G-buffer, curvedness, S, in the page), the ARM and
// toon textures as float32, and one full-screen pass doing the lookup and the style
// (shaders/view.frag.glsl, with the style's own shader from the registry spliced in:
// /api/config's style_info[name].glsl).
import { Pipeline, floatTarget, framebuffer, program, shaderSource } from "./pipeline.js";

function nearestTexture(gl) {
    const t = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, t);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    return t;
}

// grid g in [-1, 1] -> texture coordinate of align_corners=True texel centres: uv = g * a + b,
// a = (n - 1) / (2 n), b = (n - 1) / (2 n) + 1 / (2 n) = 1/2 per axis.
function uvMap(w, h) {
    return [(w - 1) / (2 * w), (h - 1) / (2 * h), 0.5, 0.5];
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
            preserveDrawingBuffer: true, powerPreference: "high-performance",
        });
        if (!gl) throw new Error("this browser has no WebGL2");
        this.gl = gl;
        this.vao = gl.createVertexArray();
        this.pipeline = new Pipeline(gl);
        this.tex = { arm: nearestTexture(gl), toon: nearestTexture(gl) };
        this.width = 0;
        this.height = 0;
        this.armChannels = 1;
        this.toonChannels = 1;
        this.pixel = new Uint8Array(4);
    }

    async init() {
        const [vs, pvs, fs, ffs, rbs] = await Promise.all([
            shaderSource("fullscreen.vert.glsl"), shaderSource("points.vert.glsl"), shaderSource("view.frag.glsl"),
            shaderSource("floor.frag.glsl"), shaderSource("relief_blur.frag.glsl"),
        ]);
        this.reliefBlurProg = program(this.gl, vs, rbs, ["fullscreen.vert.glsl", "relief_blur.frag.glsl"]);
        this.relief = null;  // the smoothing passes' targets, made at the first view that needs them
        this.vs = vs;
        this.pvs = pvs;
        this.pointBuffer = this.gl.createBuffer();
        this.pointVao = this.gl.createVertexArray();
        this.fs = fs;
        this.variants = new Map();
        await this.pipeline.init();
        // Float textures filter bilinearly where the extension says so; else four texelFetch.
        this.hwFilter = !!this.gl.getExtension("OES_texture_float_linear") && !this.forceManual;
        this.floorProg = program(this.gl, vs, ffs, ["fullscreen.vert.glsl", "floor.frag.glsl"]);
        const dbg = this.gl.getExtension("WEBGL_debug_renderer_info");
        this.renderer = dbg ? this.gl.getParameter(dbg.UNMASKED_RENDERER_WEBGL) : this.gl.getParameter(this.gl.RENDERER);
    }

    /** Compute a view's per-pixel inputs in the page (pipeline.js); returns its time in ms. */
    computeInputs(p, fit = false) {
        const { width, height } = p;
        if (this.canvas.width !== width || this.canvas.height !== height) {
            this.canvas.width = width;
            this.canvas.height = height;
        }
        this.width = width;
        this.height = height;
        const ms = this.pipeline.run(p, fit);
        this.tex.in0 = this.pipeline.targets.in0;
        this.tex.in1 = this.pipeline.targets.in1;
        this.tex.in2 = this.pipeline.targets.in2;
        this.in0f = null;   // the CPU copy of S, read back when first needed (picking, the dab index)
        this.index = null;
        this.drawn = false;
        return ms;
    }

    /** in0 = (s1, s2, mask, base) as float32 (H, W, 4), row 0 = the image top (read back once per view). */
    inputs() {
        if (!this.in0f) this.in0f = this.pipeline.readInputs(0);
        return this.in0f;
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
    _filter(texture) {
        const gl = this.gl, f = this.hwFilter ? gl.LINEAR : gl.NEAREST;
        gl.bindTexture(gl.TEXTURE_2D, texture);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, f);
        gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, f);
    }

    setArm(arm, rect) {
        if (!rect || arm.channels !== this.armChannels || arm.width !== this.armWidth || arm.height !== this.armHeight) {
            rect = undefined;
        }
        this.armChannels = arm.channels;
        this.armWidth = arm.width;
        this.armHeight = arm.height;
        if (!rect) this._filter(this.tex.arm);
        this._upload(this.tex.arm, arm, rect);
    }

    setToon(toon) {
        this.toonChannels = toon.channels;
        this.toonWidth = toon.width;
        this.toonHeight = toon.height;
        this._filter(this.tex.toon);
        this._upload(this.tex.toon, toon);
    }

    // The registry's styles as the server describes them (/api/config's style_info).
    setStyles(info, outline = null) {
        this.styles = info;
        this.outline = outline;  // {glsl, colour, depth_jump} from /api/config, or null
        this.variants = new Map();
    }

    // The program for a style and channel counts (compiled once, then cached); `reliefPass`: the
    // variant that writes the relief value for the smoothing passes instead of the style.
    variant(style, armC, toonC, hover, points = false, reliefPass = false) {
        const key = `${style}/${armC}/${toonC}/${this.hwFilter}/${hover}/${points}/${reliefPass}`;
        let v = this.variants.get(key);
        if (!v) {
            const info = this.styles && this.styles[style];
            if (!info || !info.glsl) throw new Error(`style ${style}: the server sent no shader for it`);
            const outline = !reliefPass && !!(this.outline && this.outline.glsl && info.outline > 0);
            const defines = `#define READS_ARM ${info.arm ? 1 : 0}\n#define ARM_C ${armC}\n#define OUTLINE ${outline ? 1 : 0}\n`
                + `#define TOON_C ${toonC}\n#define HW_FILTER ${this.hwFilter ? 1 : 0}\n#define HOVER ${hover ? 1 : 0}\n`
                + `#define RELIEF_PASS ${reliefPass ? 1 : 0}\n`;
            const fs = this.fs.replace(/^(#version[^\n]*\n)/, `$1${defines}`)
                .replace(/^\/\/ @STYLE$/m, () => (reliefPass ? "" : info.glsl))
                .replace(/^\/\/ @OUTLINE$/m, () => (outline ? this.outline.glsl : ""));
            v = points
                ? program(this.gl, this.pvs, fs, ["points.vert.glsl", `view.frag.glsl (${key})`])
                : program(this.gl, this.vs, fs, ["fullscreen.vert.glsl", `view.frag.glsl (${key})`]);
            this.variants.set(key, v);
        }
        return v;
    }

    _setup(p, points, reliefPass = false) {
        const gl = this.gl;
        const hover = !reliefPass && !!(p.hover && p.hover[3] > 0);
        const prog = this.variant(p.style, this.armChannels, this.toonChannels, hover, points, reliefPass), u = prog.uniforms;
        gl.viewport(0, 0, this.width, this.height);
        gl.useProgram(prog.p);
        const units = [["u_in0", this.tex.in0], ["u_in1", this.tex.in1], ["u_arm", this.tex.arm], ["u_toon", this.tex.toon],
                       ["u_in2", this.tex.in2], ["u_rs", this.relief ? this.relief.tex[0] : null]];
        units.forEach(([name, t], i) => {
            gl.activeTexture(gl.TEXTURE0 + i);
            gl.bindTexture(gl.TEXTURE_2D, t);
            if (u[name]) gl.uniform1i(u[name], i);  // a variant may not read every texture
        });
        if (u.u_size) gl.uniform2i(u.u_size, this.width, this.height);
        if (u.u_light) gl.uniform3fv(u.u_light, p.light);
        gl.uniform3fv(u.u_bg, p.background);
        if (u.u_height) gl.uniform1i(u.u_height, this.height);
        if (u.u_outlineWidth) {
            const o = this.outline, c = o.colour;
            gl.uniform1f(u.u_outlineWidth, p.outline ?? this.styles[p.style].outline);
            gl.uniform1f(u.u_outlineTau, o.depth_jump);
            gl.uniform3fv(u.u_outlineColour, Array.isArray(c) ? c.slice(0, 3) : [c, c, c]);
        }
        if (u.u_ambient) gl.uniform1f(u.u_ambient, this.styles[p.style].ambient ?? 0.0);
        if (u.u_temperature) gl.uniform1f(u.u_temperature, p.temperature > 0 ? p.temperature : 0.0);
        if (u.u_detailWeight) gl.uniform1f(u.u_detailWeight, p.detailWeight ?? 0.0);
        if (hover) gl.uniform4fv(u.u_hover, p.hover);
        if (u.u_armUV) gl.uniform4fv(u.u_armUV, uvMap(this.armWidth, this.armHeight));
        if (u.u_toonUV) gl.uniform4fv(u.u_toonUV, uvMap(this.toonWidth, this.toonHeight));
        return hover;
    }

    // For a style that reads its neighbours' r (the registry's `neighbours`: exaggerated, xtoon, lines):
    // r_s's numerator and denominator into relief.tex[0] (styles/glsl/relief_smooth.glsl): the
    // relief pass into tex[0], the x pass into tex[1], the y pass back into tex[0].
    _reliefPasses(p) {
        const gl = this.gl, w = this.width, h = this.height;
        if (!this.relief || this.relief.w !== w || this.relief.h !== h) {
            if (this.relief) {
                this.relief.fb.forEach((f) => gl.deleteFramebuffer(f));
                this.relief.tex.forEach((t) => gl.deleteTexture(t));
            }
            const tex = [floatTarget(gl, w, h), floatTarget(gl, w, h)];
            this.relief = { w, h, tex, fb: tex.map((t) => framebuffer(gl, [t])) };
        }
        const r = this.relief;
        gl.bindFramebuffer(gl.FRAMEBUFFER, r.fb[0]);
        this._setup(p, false, true);
        gl.bindVertexArray(this.vao);
        gl.drawArrays(gl.TRIANGLES, 0, 3);
        gl.useProgram(this.reliefBlurProg.p);
        const u = this.reliefBlurProg.uniforms;
        gl.activeTexture(gl.TEXTURE0);
        gl.uniform1i(u.u_src, 0);
        for (const [src, dst, dir] of [[0, 1, [1, 0]], [1, 0, [0, 1]]]) {
            gl.bindFramebuffer(gl.FRAMEBUFFER, r.fb[dst]);
            gl.bindTexture(gl.TEXTURE_2D, r.tex[src]);
            gl.uniform2i(u.u_dir, dir[0], dir[1]);
            gl.drawArrays(gl.TRIANGLES, 0, 3);
        }
        gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    }

    // One full frame; returns its time in ms, measured around the draw and a one-pixel read-back
    // (the read-back waits for the GPU, so the time is the frame's, not just the call's).
    draw(p) {
        const gl = this.gl;
        const t0 = performance.now();
        if (this.styles && this.styles[p.style] && this.styles[p.style].neighbours) this._reliefPasses(p);
        const bg = p.background.join(",");
        // Only the pixels the mesh covers (the pipeline's rectangle, grown by the outline's reach)
        // are shaded; the rest of the canvas is the background, cleared.
        const rect = this.pipeline.rect;
        if (!this.drawn || this.clearedTo !== bg || rect) {
            gl.clearColor(p.background[0], p.background[1], p.background[2], 1);
            gl.clear(gl.COLOR_BUFFER_BIT);
            this.clearedTo = bg;
        }
        this._setup(p, false);
        if (rect) {
            const g = 2 + 2 * Math.ceil(Math.max(0, p.outline ?? (this.styles[p.style] || {}).outline ?? 0));
            const x0 = Math.max(0, rect[0] - g), y0 = Math.max(0, rect[1] - g);
            gl.enable(gl.SCISSOR_TEST);
            gl.scissor(x0, y0, Math.min(this.width - 1, rect[2] + g) - x0 + 1, Math.min(this.height - 1, rect[3] + g) - y0 + 1);
        }
        gl.bindVertexArray(this.vao);
        gl.drawArrays(gl.TRIANGLES, 0, 3);
        gl.disable(gl.SCISSOR_TEST);
        this.lastPoints = this.width * this.height;
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, this.pixel);
        this.drawn = true;
        return performance.now() - t0;
    }

    // Index the foreground pixels by the ARM cell their S falls in (the texel left of and above
    // it in the bilinear footprint, as the shader computes it), sorted by cell: the pixels a dab
    // can change are then one contiguous run of points per ARM row.
    buildIndex(in0, armW, armH) {
        const n = this.width * this.height, cells = armW * armH;
        const cellOf = new Int32Array(n), start = new Int32Array(cells + 1);
        const cell = (g, last) => Math.floor(Math.min(last, Math.max(0, (g + 1) * 0.5 * last)));
        for (let p = 0; p < n; p++) {
            if (!(in0[4 * p + 2] > 0)) { cellOf[p] = -1; continue; }  // background never changes with the ARM
            const c = cell(-in0[4 * p + 1], armH - 1) * armW + cell(in0[4 * p], armW - 1);
            cellOf[p] = c;
            start[c + 1]++;
        }
        for (let c = 0; c < cells; c++) start[c + 1] += start[c];
        const fill = start.slice(0, cells), order = new Uint32Array(start[cells]);
        for (let p = 0; p < n; p++) if (cellOf[p] >= 0) order[fill[cellOf[p]]++] = p;
        const gl = this.gl;
        gl.bindVertexArray(this.pointVao);
        gl.bindBuffer(gl.ARRAY_BUFFER, this.pointBuffer);
        gl.bufferData(gl.ARRAY_BUFFER, order, gl.STATIC_DRAW);
        const loc = 0;
        gl.enableVertexAttribArray(loc);
        gl.vertexAttribIPointer(loc, 1, gl.UNSIGNED_INT, 0, 0);
        gl.bindVertexArray(null);
        this.index = { armW, armH, start, count: order.length };
    }

    // After a dab that changed the ARM texels in `rect`: redraw only the pixels that read them.
    // Falls back to a full frame when there is no index for this ARM size or the brush is hovering.
    // Returns the frame time in ms (with the one-pixel read-back).
    drawDirty(p, rect) {
        if (this.drawn && this.armWidth && (!this.index || this.index.armW !== this.armWidth || this.index.armH !== this.armHeight)) {
            this.buildIndex(this.inputs(), this.armWidth, this.armHeight);
        }
        const ix = this.index, gl = this.gl;
        if (!this.drawn || !ix || ix.armW !== this.armWidth || ix.armH !== this.armHeight || (p.hover && p.hover[3] > 0)) {
            return this.draw(p);
        }
        const t0 = performance.now();
        // A cell (i0, j0) reads texels i0..i0+1, j0..j0+1; one more cell each way absorbs the
        // float32 (shader) vs float64 (index) rounding of a pixel sitting exactly on a texel line.
        const c0 = Math.max(0, rect.x - 2), c1 = Math.min(ix.armW - 1, rect.x + rect.w);
        const r0 = Math.max(0, rect.y - 2), r1 = Math.min(ix.armH - 1, rect.y + rect.h);
        const runs = [];
        let points = 0;
        for (let i = r0; i <= r1 && c1 >= c0; i++) {
            const a = ix.start[i * ix.armW + c0], b = ix.start[i * ix.armW + c1 + 1];
            if (b > a) { runs.push(a, b - a); points += b - a; }
        }
        // Points cost more per pixel than a full-screen triangle: a brush over most of S redraws all.
        if (points > 0.3 * this.width * this.height) return this.draw(p);
        this._setup(p, true);
        gl.bindVertexArray(this.pointVao);
        for (let k = 0; k < runs.length; k += 2) gl.drawArrays(gl.POINTS, runs[k], runs[k + 1]);
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, this.pixel);
        this.lastPoints = points;
        return performance.now() - t0;
    }

    // The drawing buffer as RGBA bytes, row 0 = the image top (it is preserved between frames).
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
        this.drawn = false;  // it overwrites the whole canvas: the next frame starts afresh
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
