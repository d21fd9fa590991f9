// The studio page: UI wiring, direct feedback, picking, and the window.studio automation API.
import {
    EXPORTED, decodeTexture, download, encodeTexture, getBytes, getJSON, postBytes, postJSON, unframe,
} from "./api.js";
import { BlendPlayer } from "./animation.js";
import { ArmModel } from "./arm.js";
import { autoScale, decodeMesh } from "./pipeline.js";
import { ViewRenderer } from "./view.js";

const $ = (id) => document.getElementById(id);
// Every default comes from the server's /api/config (torch_arelief.defaults and the style registry);
// these placeholders hold only until it answers.

const state = {
    session: null,
    config: null,
    params: { mesh: "builtin", width: 512, height: 512, yaw: 0, pitch: 35, zoom: 1, sigma: 2, scale: null,
              style: "cel", light: [0, 0, 1], contrast: 30, num_scales: 4 },
    mesh: null,           // the uploaded mesh's header (views.pack_mesh), or null
    fitted: {},           // L0 fitted per (mesh, sigma) on its first view, then kept (no popping)
    temperature: 0,
    toon: "detail",
    background: [1, 1, 1],
    brush: { radius: 0.1, value: 1, hardness: 0.5, opacity: 1, mode: "paint" },
    inputs: null,         // the view's size once its per-pixel inputs exist: {width, height}
    armHover: null,       // (k1, k2) under the pointer on the ARM, or null
    viewHover: null,      // S of the view pixel under the pointer, or null
    stats: { frameMs: null, inputsMs: null, lookupMs: null, frames: 0, meshMs: null, meshBytes: 0, lastPaintMs: null },
};

let renderer = null;
let blend = null;        // the blend-shape sequence being shown (animation.js), or null
let arm = null;          // the current style's map (arms[style])
const arms = {};         // each style's own ArmModel, with its own undo history (#25: painting is kept)
let armImage = null;

function normalize(v) {
    const n = Math.hypot(v[0], v[1], v[2]);
    return v.map((x) => x / n);
}

function fromAngles(az, el) {  // Light.from_angles
    const a = az * Math.PI / 180, e = el * Math.PI / 180;
    return [Math.cos(e) * Math.sin(a), Math.sin(e), Math.cos(e) * Math.cos(a)];
}

function showError(err) {
    const box = $("error");
    if (!err) { box.hidden = true; return; }
    box.hidden = false;
    box.textContent = String(err.message || err);
    console.error(err);
}

// ------------------------------------------------------------------ frames
function hoverUniform() {
    // While a stroke is painted the view shows the paint itself; the highlight is for aiming.
    if (!state.armHover || state.painting) return [0, 0, 0, 0];
    return [state.armHover[0], state.armHover[1], state.brush.radius, 1];
}

function frameParams() {
    return { style: state.params.style, light: state.params.light, background: state.background,
             temperature: state.temperature, detailWeight: detailWeight(), hover: hoverUniform() };
}

// exaggerated shading's w = sum_{i<b} k_i / k_b (views.detail_weight), for E's denominator.
function detailWeight() {
    const info = state.config && state.config.style_info[state.params.style];
    if (!info || !info.smoothed_normals) return 0;
    const b = state.params.num_scales, lam = info.lam;
    let sum = 0;
    for (let i = 0; i < b; i++) sum += Math.SQRT2 ** (lam * (i - b));
    return sum;
}

function reliefParams() {
    const p = state.params, d = state.config.defaults, info = state.config.style_info[p.style];
    return {
        width: p.width, height: p.height, yaw: p.yaw, pitch: p.pitch, zoom: p.zoom, fov: d.fov, truncate: d.truncate,
        sigma: p.sigma, scale: currentScale(), light: p.light, contrast: p.contrast, numScales: p.num_scales,
        lam: (state.config.style_info.exaggerated || {}).lam ?? -0.5, exaggerated: !!(info && info.smoothed_normals),
    };
}

function scaleKey() { return `${state.params.mesh}/${state.params.sigma}`; }

function currentScale() {
    return state.params.scale ?? state.fitted[scaleKey()] ?? state.config.defaults.scale;
}

// A view in the page: the G-buffer, curvedness and S (pipeline.js), then the lookup and the style,
// then a one-pixel read-back so the time is the whole frame's. No request reaches the server.
function viewFrame() {
    if (!state.mesh) return null;
    const t0 = performance.now();
    if (state.params.scale == null && state.fitted[scaleKey()] == null) {
        // L0 fitted once per mesh and sigma on its first view, then kept (relief.auto_scale).
        const d = state.config.defaults;
        let l0 = state.mesh.scale;
        if (l0 == null) {
            renderer.computeInputs({ ...reliefParams(), scale: 1 }, true);
            l0 = autoScale(renderer.pipeline.readInputs(0), d.min_scale, d.scale, d.flat_curvedness);
        }
        state.fitted[scaleKey()] = l0;
        showScale(l0);
    }
    state.stats.inputsMs = renderer.computeInputs(reliefParams());
    state.inputs = { width: state.params.width, height: state.params.height };
    const view = $("view");
    view.style.width = `${state.params.width}px`;
    view.style.height = `${state.params.height}px`;
    render();
    state.stats.frameMs = performance.now() - t0;
    updateStatus();
    return state.stats.frameMs;
}

// A frame of the current inputs (a new style, light, hover...); a dab redraws only what it changed (dab()).
function render(rect) {
    if (!state.inputs) return null;
    // a style whose pixel reads its neighbours' r (lines) redraws whole frames: a dab's pixels are not enough
    const info = state.config && state.config.style_info[state.params.style];
    const ms = rect && !(info && info.neighbours) ? renderer.drawDirty(frameParams(), rect) : renderer.draw(frameParams());
    state.stats.lookupMs = ms;
    state.stats.frames += 1;
    updateStatus();
    return ms;
}

function updateStatus() {
    const s = state.stats;
    const f = s.frameMs == null ? "-" : s.frameMs.toFixed(1);
    const v = s.lookupMs == null ? "-" : s.lookupMs.toFixed(1);
    const gpu = renderer ? String(renderer.renderer) : "";
    $("status").textContent = `frame ${f} ms · lookup ${v} ms · ${/SwiftShader/.test(gpu) ? "SwiftShader" : gpu.slice(0, 40)}`;
    $("status").title = gpu;
}

// ------------------------------------------------------------------ the ARM canvas
function drawArm(rect) {
    const c = $("armCanvas"), ctx = c.getContext("2d");
    if (c.width !== arm.width || c.height !== arm.height || !armImage) {
        c.width = arm.width;
        c.height = arm.height;
        armImage = ctx.createImageData(arm.width, arm.height);
        rect = undefined;
    }
    const r = rect || { x: 0, y: 0, w: arm.width, h: arm.height };
    const C = arm.channels, px = armImage.data, d = arm.data;
    for (let i = r.y; i < r.y + r.h; i++) {
        for (let j = r.x; j < r.x + r.w; j++) {
            const k = i * arm.width + j, o = 4 * k, b = k * C;
            if (C === 1) {
                px[o] = px[o + 1] = px[o + 2] = Math.round(d[b] * 255);
            } else {
                px[o] = Math.round(d[b] * 255);
                px[o + 1] = Math.round(d[b + 1] * 255);
                px[o + 2] = Math.round(d[b + 2] * 255);
            }
            px[o + 3] = C === 4 ? Math.round(d[b + 3] * 255) : 255;
        }
    }
    ctx.putImageData(armImage, 0, 0, r.x, r.y, r.w, r.h);
}

function drawOverlay() {
    const c = $("armOverlay"), ctx = c.getContext("2d"), W = c.width, H = c.height;
    const at = (k1, k2) => arm.toDisplay(k1, k2, W, H);
    ctx.clearRect(0, 0, W, H);
    // The unreachable half k2 > k1 (above the diagonal), shaded.
    ctx.save();
    ctx.beginPath();
    ctx.moveTo(...at(-1, -1));
    ctx.lineTo(...at(1, 1));
    ctx.lineTo(...at(-1, 1));
    ctx.closePath();
    ctx.fillStyle = "rgba(20, 22, 30, 0.55)";
    ctx.fill();
    ctx.clip();
    ctx.strokeStyle = "rgba(255, 255, 255, 0.12)";
    for (let t = -W; t < 2 * W; t += 8) { ctx.beginPath(); ctx.moveTo(t, 0); ctx.lineTo(t + H, H); ctx.stroke(); }
    ctx.restore();
    // The unit disk S lives in, and the axes through S = 0.
    const [cx, cy] = at(0, 0), [rx] = at(1, 0);
    ctx.strokeStyle = "rgba(128, 128, 128, 0.6)";
    ctx.setLineDash([3, 3]);
    ctx.beginPath(); ctx.arc(cx, cy, rx - cx, 0, 2 * Math.PI); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(0, cy); ctx.lineTo(W, cy); ctx.moveTo(cx, 0); ctx.lineTo(cx, H); ctx.stroke();
    ctx.setLineDash([]);
    // Labels white on a dark halo, readable over any map (black ridges, white creases, colour codes).
    ctx.font = "600 12px system-ui, sans-serif";
    ctx.lineJoin = "round";
    ctx.lineWidth = 4;
    ctx.strokeStyle = "rgba(15, 17, 22, 0.9)";
    ctx.fillStyle = "rgba(250, 250, 250, 1)";
    ctx.textAlign = "center";
    const labels = [["cap", 0.62, 0.5], ["cylinder", 0.7, 0.27], ["saddle", 0.52, -0.55], ["cup", -0.55, -0.72],
                    ["flat", 0, 0.1]];
    for (const [t, k1, k2] of labels) { const [x, y] = at(k1, k2); ctx.strokeText(t, x, y); ctx.fillText(t, x, y); }
    ctx.textAlign = "start";
    for (const [t, x, y] of [["k1 →", W - 38, cy - 6], ["k2 ↑", cx + 6, 15]]) { ctx.strokeText(t, x, y); ctx.fillText(t, x, y); }
    ctx.lineWidth = 1;
    if (state.viewHover) {  // where the hovered view pixel sits in the ARM
        const [x, y] = at(state.viewHover[0], state.viewHover[1]);
        ctx.strokeStyle = "#00e5ff";
        ctx.lineWidth = 2;
        ctx.beginPath(); ctx.arc(x, y, 5, 0, 2 * Math.PI);
        ctx.moveTo(x - 10, y); ctx.lineTo(x - 5, y); ctx.moveTo(x + 5, y); ctx.lineTo(x + 10, y);
        ctx.moveTo(x, y - 10); ctx.lineTo(x, y - 5); ctx.moveTo(x, y + 5); ctx.lineTo(x, y + 10);
        ctx.stroke();
        ctx.lineWidth = 1;
    }
    if (state.armHover) {  // the brush
        const [x, y] = at(state.armHover[0], state.armHover[1]);
        const r = state.brush.radius * (rx - cx);
        ctx.strokeStyle = "#ff8a3d";
        ctx.beginPath(); ctx.arc(x, y, r, 0, 2 * Math.PI); ctx.stroke();
        ctx.beginPath(); ctx.arc(x, y, r * state.brush.hardness, 0, 2 * Math.PI); ctx.stroke();
    }
}

function armChanged(rect) {
    renderer.setArm(arm, rect);
    drawArm(rect);
    const chans = { 1: "relief value", 3: "RGB", 4: "RGBA" }[arm.channels];
    $("armInfo").textContent = `${arm.width}×${arm.height} · ${chans} · undo ${arm.undoStack.length} · redo ${arm.redoStack.length}`;
    $("valueRow").hidden = arm.channels !== 1;
    $("colorRow").hidden = arm.channels === 1;
}

function exaggerated() {
    return !!state.config.style_info[state.params.style].smoothed_normals;
}

// A new texture for the current style's map, as one undo step of it.
function setArmTexture(tex, asInitial = true, preset = null) {
    if (arm) arm.pushUndo();
    if (!arm) arm = new ArmModel(tex);
    else {
        arm.set(tex, asInitial);
    }
    arm.preset = preset;
    armChanged();
    render();
    drawOverlay();
}

// ------------------------------------------------------------------ brush
function brushValue() {
    if (arm.channels === 1) return state.brush.value;
    const hex = $("color").value;
    return [1, 3, 5].map((i) => parseInt(hex.slice(i, i + 2), 16) / 255);
}

function brushOptions(opts = {}) {
    return {
        radius: opts.radius ?? state.brush.radius,
        value: opts.value ?? brushValue(),
        hardness: opts.hardness ?? state.brush.hardness,
        opacity: opts.opacity ?? state.brush.opacity,
    };
}

// One dab, then the frame: upload the texels it touched, draw, read one pixel back.
function dab(k1, k2, opts, erase) {
    const t0 = performance.now();
    const rect = arm.dab(k1, k2, brushOptions(opts), erase);
    renderer.setArm(arm, rect);
    render(rect);
    state.stats.lastPaintMs = performance.now() - t0;
    drawArm(rect);
    return rect;
}

// ------------------------------------------------------------------ views
// The mesh (positions, normals, curvature, smoothed normals) comes from the server once per mesh
// (and per number of smoothing scales); every view of it is computed in the page.
async function loadMesh() {
    const p = state.params, key = `${p.mesh}/${p.num_scales}`;
    if (state.mesh && state.meshKey === key) return;
    const t0 = performance.now();
    const url = `/api/mesh?name=${encodeURIComponent(p.mesh)}&num_scales=${p.num_scales}`;
    const buf = await getBytes(url);
    const { header, payload } = unframe(buf);
    const decoded = decodeMesh(header, payload);
    renderer.pipeline.setMesh(decoded);
    // a blend-shape sequence (arelief studio --blend): every sampled frame, played in the page
    const time = blend && state.mesh && state.mesh.name === header.name ? blend.time : 0;
    blend = header.frames > 1 ? new BlendPlayer(renderer.pipeline, decoded, payload) : null;
    if (blend && time) blend.setTime(time);
    showBlend();
    // a mesh's first view is `arelief render`'s default view of it (views._default_yaw)
    if (state.yawFromMesh && (!state.mesh || state.mesh.name !== header.name)) p.yaw = header.yaw ?? 0;
    state.yawFromMesh = false;
    state.mesh = header;
    state.meshKey = key;
    state.stats.meshMs = performance.now() - t0;
    state.stats.meshBytes = buf.byteLength;
    // a low-poly mesh comes refined for display (views.displayed_mesh): its own faces, then what is drawn
    const refined = header.source_faces && header.source_faces !== header.faces;
    const counts = refined
        ? `${header.source_vertices} vertices · ${header.source_faces} faces (drawn as ${header.faces}, refined)`
        : `${header.vertices} vertices · ${header.faces} faces`;
    $("viewInfo").textContent = `${header.name} · ${counts} · `
        + `${(buf.byteLength / 1048576).toFixed(1)} MiB`;
}

// ------------------------------------------------------------------ blend shapes
let playing = null;     // the running blend playback's animation frame request, or null

function showBlend() {
    $("blendRow").hidden = !blend;
    if (!blend) { playing = null; return; }
    $("time").max = blend.duration;
    $("time").step = 1 / (4 * blend.steps);
    $("time").value = blend.time;
    $("timeOut").textContent = blend.time.toFixed(2);
}

// The frame at time t (keyframes): its vertex data into the mesh texture, then the page's pipeline.
function blendFrame(t) {
    if (!blend) throw new Error("no blend-shape sequence is open (arelief studio --blend A.obj B.obj ...)");
    blend.setTime(t);
    $("time").value = blend.time;
    $("timeOut").textContent = blend.time.toFixed(2);
    return viewFrame();
}

function togglePlay() {
    if (playing || !blend) { playing = null; $("play").textContent = "play"; return; }
    $("play").textContent = "pause";
    let dir = 1;
    const step = () => {
        if (!playing || !blend) return;
        // one sampled frame per animation frame (arelief animate's frames), back and forth
        let t = blend.time + dir / blend.steps;
        if (t > blend.duration || t < 0) { dir = -dir; t = blend.time + dir / blend.steps; }
        blendFrame(t);
        playing = requestAnimationFrame(step);
    };
    playing = requestAnimationFrame(step);
}

let viewChain = Promise.resolve();
let turntable = null;   // the running turntable's animation frame request, or null

// A new view; the mesh request (only when the mesh or the smoothing scales change) is queued in order.
function requestView() {
    const run = async () => {
        await loadMesh();
        viewFrame();
        showError(null);
    };
    viewChain = viewChain.then(run, run);
    return viewChain.catch((err) => { showError(err); throw err; });
}

// A view change that needs no mesh request: computed now, in the handler.
function changeView() {
    if (state.mesh && state.meshKey === `${state.params.mesh}/${state.params.num_scales}`) {
        viewFrame();
        return Promise.resolve();
    }
    return requestView();
}

function pixelOf(e) {
    const r = $("view").getBoundingClientRect();
    const x = Math.floor((e.clientX - r.left) * state.inputs.width / r.width);
    const y = Math.floor((e.clientY - r.top) * state.inputs.height / r.height);
    return [x, y];
}

function inputAt(x, y) {
    const v = state.inputs;
    if (!v || !(x >= 0 && y >= 0 && x < v.width && y < v.height)) return null;
    const in0 = renderer.inputs(), o = 4 * ((y | 0) * v.width + (x | 0));
    return { s: [in0[o], in0[o + 1]], mask: in0[o + 2] };
}

// The paper's inverse tool: paint the ARM at the S of a view pixel (ARM.pick clamps S to [-1, 1]).
function pick(x, y, opts = {}) {
    const at = inputAt(x, y);
    if (!at || !(at.mask > 0)) return null;
    arm.pushUndo();
    const s = at.s.map((v) => Math.min(1, Math.max(-1, v)));
    dab(s[0], s[1], opts, false);
    armChanged();
    drawOverlay();
    return at.s;
}

// ------------------------------------------------------------------ style
function showStyleControls() {
    for (const fs of document.querySelectorAll("[data-styles]")) {
        fs.hidden = !fs.dataset.styles.split(" ").includes(state.params.style);
    }
}

async function presetTexture(name, size = 256) {
    return decodeTexture(await getBytes(`/api/arm/preset?name=${encodeURIComponent(name)}&size=${size}`));
}

// A preset into the current style's map: one undo step of that map, never a silent replacement.
async function loadPreset(name, size = 256) {
    setArmTexture(await presetTexture(name, size), true, name);
    $("preset").value = name;
}

async function loadToon(name) {
    renderer.setToon(decodeTexture(await getBytes(`/api/toon?name=${encodeURIComponent(name)}`)));
    state.toon = name;
    $("toon").value = name;
}

// Each style keeps its own map (#25): the first visit starts from the registry's default for it
// (STYLES[name].arm, as `arelief render` uses), later visits find what was painted there.
// Styles that read no ARM (lambert) leave the maps alone.
async function setStyle(name) {
    if (!state.config.styles.includes(name)) throw new Error(`style: expected one of ${state.config.styles}, got ${name}`);
    const info = state.config.style_info[name];
    if (info.arm && !arms[name]) {
        const tex = await presetTexture(info.arm);
        arms[name] = new ArmModel(tex);
        arms[name].preset = info.arm;
    }
    const wasExaggerated = state.config.style_info[state.params.style].smoothed_normals;
    state.params.style = name;
    $("style").value = name;
    showStyleControls();
    if (info.arm) {
        arm = arms[name];
        armChanged();
        drawOverlay();
        if (arm.preset) $("preset").value = arm.preset;
    }
    // exaggerated shading's terms come from the smoothed normals: a pass of the page's pipeline
    if (info.smoothed_normals || wasExaggerated) await changeView();
    else render();
}

// ------------------------------------------------------------------ exports
async function armPng() {
    const res = await postBytes("/api/arm/save", encodeTexture(arm));
    return res.blob();
}

function imagePng() {
    render();  // the drawing buffer is read in the same task as the draw
    return new Promise((resolve) => $("view").toBlob(resolve, "image/png"));
}

async function onnxModel() {
    const header = {
        style: state.params.style, sigma: state.params.sigma, scale: currentScale(),
        light: state.params.light, contrast: state.params.contrast, num_scales: state.params.num_scales,
        toon: state.toon, temperature: state.temperature > 0 ? state.temperature : null,
    };
    const res = await postBytes("/api/export/onnx", encodeTexture(arm, header));
    return res.blob();
}

// ------------------------------------------------------------------ controls
function bindRange(id, fmt, onInput) {
    const el = $(id), out = $(`${id}Out`);
    const show = () => { if (out) out.textContent = fmt(Number(el.value)); };
    el.addEventListener("input", () => { show(); onInput(Number(el.value)); });
    show();
    return el;
}

function showScale(scale) {
    $("scale").value = Math.log10(scale);
    $("scaleOut").textContent = scale.toPrecision(2);
}

function lightToSliders() {
    const [x, y, z] = state.params.light;
    $("azimuth").value = Math.round(Math.atan2(x, z) * 180 / Math.PI);
    $("elevation").value = Math.round(Math.asin(y) * 180 / Math.PI);
    $("azimuthOut").textContent = $("azimuth").value;
    $("elevationOut").textContent = $("elevation").value;
}

function wireControls() {
    const cfg = state.config;
    for (const [id, items] of [["style", cfg.styles], ["preset", cfg.presets], ["toon", cfg.toons], ["mesh", cfg.meshes]]) {
        const sel = $(id);
        sel.innerHTML = "";
        for (const it of items) sel.add(new Option(it, it));
    }
    $("mesh").value = state.params.mesh;
    // the sliders start at the server's defaults, not at the page's markup
    $("sigma").value = state.params.sigma;
    $("contrast").value = state.params.contrast;
    $("scales").value = state.params.num_scales;
    $("style").addEventListener("change", (e) => setStyle(e.target.value).catch(showError));
    $("mesh").addEventListener("change", (e) => {
        const d = state.config.defaults;
        state.params.mesh = e.target.value;
        state.params.scale = null;
        state.params.yaw = 0;
        state.yawFromMesh = true;
        state.params.zoom = d.zoom;
        state.params.pitch = state.params.mesh === "builtin" ? d.pitch_builtin : d.pitch_mesh;
        requestView().catch(() => {});
    });
    $("preset").addEventListener("change", (e) => loadPreset(e.target.value).catch(showError));
    $("toon").addEventListener("change", (e) => loadToon(e.target.value).then(render).catch(showError));
    bindRange("radius", (v) => v.toFixed(3), (v) => { state.brush.radius = v; drawOverlay(); });
    bindRange("value", (v) => v.toFixed(2), (v) => { state.brush.value = v; });
    bindRange("hardness", (v) => v.toFixed(2), (v) => { state.brush.hardness = v; drawOverlay(); });
    bindRange("opacity", (v) => v.toFixed(2), (v) => { state.brush.opacity = v; });
    bindRange("sigma", (v) => v.toFixed(1), (v) => { state.params.sigma = v; state.params.scale = null; changeView().catch(() => {}); });
    bindRange("scale", (v) => (10 ** v).toPrecision(2), (v) => { state.params.scale = 10 ** v; changeView().catch(() => {}); });
    const light = () => {
        state.params.light = fromAngles(Number($("azimuth").value), Number($("elevation").value));
        if (exaggerated()) changeView().catch(() => {});  // its terms depend on the light
        else render();
    };
    bindRange("azimuth", (v) => v.toFixed(0), light);
    bindRange("elevation", (v) => v.toFixed(0), light);
    lightToSliders();
    bindRange("temperature", (v) => (v > 0 ? v.toFixed(3) : "hard"), (v) => { state.temperature = v; render(); });
    bindRange("contrast", (v) => v.toFixed(1), (v) => { state.params.contrast = v; changeView().catch(() => {}); });
    bindRange("scales", (v) => v.toFixed(0), (v) => { state.params.num_scales = v; requestView().catch(() => {}); });
    for (const r of document.querySelectorAll("input[name=mode]")) {
        r.addEventListener("change", () => { state.brush.mode = r.value; });
    }
    $("fill").addEventListener("click", () => api.fill(brushValue()));
    $("undo").addEventListener("click", () => api.undo());
    $("redo").addEventListener("click", () => api.redo());
    document.addEventListener("keydown", (e) => {
        if (!(e.ctrlKey || e.metaKey)) return;
        if (e.key.toLowerCase() === "z") { e.preventDefault(); e.shiftKey ? api.redo() : api.undo(); }
        if (e.key.toLowerCase() === "y") { e.preventDefault(); api.redo(); }
    });
    $("loadArm").addEventListener("change", async (e) => {
        const file = e.target.files[0];
        if (!file) return;
        try {
            const res = await postBytes("/api/arm/load", await file.arrayBuffer(), "image/png");
            setArmTexture(decodeTexture(await res.arrayBuffer()));
            showError(null);
        } catch (err) { showError(err); }
        e.target.value = "";
    });
    $("saveArm").addEventListener("click", () => armPng().then((b) => download(b, "arm.png")).catch(showError));
    $("saveImage").addEventListener("click", () => imagePng().then((b) => download(b, "arelief.png")).catch(showError));
    $("saveOnnx").addEventListener("click", () => {
        $("status").textContent = "exporting ONNX…";
        onnxModel().then((b) => download(b, `${state.params.style}.onnx`)).catch(showError).finally(updateStatus);
    });
    wireArmCanvas();
    wireViewCanvas();
    $("play").addEventListener("click", togglePlay);
    bindRange("time", (v) => v.toFixed(2), (v) => { if (blend) blendFrame(v); });
    $("turntable").addEventListener("click", () => {
        if (turntable) { turntable = null; $("turntable").textContent = "turntable"; return; }
        $("turntable").textContent = "stop";
        const step = () => {
            if (!turntable) return;
            state.params.yaw = ((state.params.yaw + 2 + 180) % 360) - 180;  // 2 degrees a frame
            viewFrame();
            turntable = requestAnimationFrame(step);
        };
        turntable = requestAnimationFrame(step);
    });
    if (EXPORTED) {
        // No server behind an exported page: what needs the library is switched off, said so.
        for (const id of ["saveArm", "saveOnnx", "loadArm", "scales", "mesh"]) {
            const el = $(id);
            el.disabled = true;
            (el.closest("label") || el).title = "needs the arelief server (an exported page has none)";
        }
    }
}

function wireArmCanvas() {
    const ov = $("armOverlay");
    let painting = false;
    const kOf = (e) => {
        const r = ov.getBoundingClientRect();
        return arm.fromDisplay(e.clientX - r.left, e.clientY - r.top, r.width, r.height);
    };
    const paintEvent = (e) => {
        const [k1, k2] = kOf(e);
        state.armHover = [k1, k2];
        dab(k1, k2, {}, state.brush.mode === "erase");
        drawOverlay();
    };
    ov.addEventListener("pointerdown", (e) => {
        if (e.button !== 0) return;
        ov.setPointerCapture(e.pointerId);
        painting = true;
        state.painting = true;
        arm.pushUndo();
        paintEvent(e);
    });
    ov.addEventListener("pointermove", (e) => {
        if (painting) { paintEvent(e); return; }
        state.armHover = kOf(e);
        render();  // highlight the view pixels whose S lies under the brush
        drawOverlay();
    });
    const end = () => {
        if (painting) armChanged();
        painting = false;
        state.painting = false;
        render();
    };
    ov.addEventListener("pointerup", end);
    ov.addEventListener("pointercancel", end);
    ov.addEventListener("pointerleave", () => {
        if (painting) return;
        state.armHover = null;
        render();
        drawOverlay();
    });
}

function wireViewCanvas() {
    const view = $("view");
    let drag = null;
    view.addEventListener("pointerdown", (e) => {
        if (e.button !== 0 || !state.inputs) return;
        view.setPointerCapture(e.pointerId);
        drag = { x: e.clientX, y: e.clientY, yaw: state.params.yaw, pitch: state.params.pitch, moved: false };
    });
    view.addEventListener("pointermove", (e) => {
        if (drag) {
            const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
            if (!drag.moved && Math.hypot(dx, dy) < 4) return;
            drag.moved = true;
            state.params.yaw = drag.yaw - 0.5 * dx;
            state.params.pitch = Math.max(-89, Math.min(89, drag.pitch + 0.5 * dy));
            changeView().catch(() => {});
            return;
        }
        if (!state.inputs) return;
        const at = inputAt(...pixelOf(e));
        state.viewHover = at && at.mask > 0 ? at.s : null;
        drawOverlay();
    });
    view.addEventListener("pointerup", (e) => {
        if (drag && !drag.moved) pick(...pixelOf(e));
        drag = null;
    });
    view.addEventListener("pointerleave", () => { state.viewHover = null; drawOverlay(); });
    view.addEventListener("wheel", (e) => {
        e.preventDefault();
        state.params.zoom = Math.max(0.2, Math.min(10, state.params.zoom * Math.exp(-0.0015 * e.deltaY)));
        changeView().catch(() => {});
    }, { passive: false });
}

// ------------------------------------------------------------------ window.studio
function median(xs) {
    const s = [...xs].sort((a, b) => a - b), n = s.length;
    return n % 2 ? s[(n - 1) / 2] : 0.5 * (s[n / 2 - 1] + s[n / 2]);
}

let resolveReady, rejectReady;
const readyPromise = new Promise((res, rej) => { resolveReady = res; rejectReady = rej; });

const api = {
    /** Resolves once the first view is drawn. */
    ready: () => readyPromise,
    /** Paint one dab at (k1, k2) (one undo step); returns the frame time in ms. */
    paint(k1, k2, opts = {}) { arm.pushUndo(); dab(k1, k2, opts, false); armChanged(); return state.stats.frameMs; },
    /** Brush back the initial ARM around (k1, k2). */
    erase(k1, k2, opts = {}) { arm.pushUndo(); dab(k1, k2, opts, true); armChanged(); return state.stats.frameMs; },
    /** Paint the ARM at the S of view pixel (x, y) (column, row from the top); returns that S or null. */
    pick: (x, y, opts = {}) => pick(x, y, opts),
    /** S = [s1, s2] at view pixel (x, y), or null outside the image. */
    descriptorAt(x, y) { const at = inputAt(x, y); return at ? at.s : null; },
    /** Coverage at view pixel (x, y). */
    maskAt(x, y) { const at = inputAt(x, y); return at ? at.mask : null; },
    /** The per-pixel S and mask the page holds: {width, height, s: [s1, s2, ...], mask: [...]}. */
    inputs() {
        const v = state.inputs, in0 = renderer.inputs(), n = v.width * v.height, s = new Array(2 * n), mask = new Array(n);
        for (let i = 0; i < n; i++) { s[2 * i] = in0[4 * i]; s[2 * i + 1] = in0[4 * i + 1]; mask[i] = in0[4 * i + 2]; }
        return { width: v.width, height: v.height, s, mask };
    },
    /** The curvedness L the page measures on the current view: {width, height, L: [...]}, row 0 = the top. */
    curvedness() {
        const v = state.inputs;
        renderer.computeInputs(reliefParams(), true);
        const in0 = renderer.pipeline.readInputs(0), n = v.width * v.height, L = new Array(n);
        for (let i = 0; i < n; i++) L[i] = in0[4 * i];
        viewFrame();
        return { width: v.width, height: v.height, L };
    },
    /** The camera-space normals the page rasterised: {width, height, normal: [nx, ny, nz, ...]}, row 0 = the top. */
    normals() {
        const v = state.inputs, in1 = renderer.pipeline.readInputs(1), n = v.width * v.height, out = new Array(3 * n);
        for (let i = 0; i < n; i++) for (let c = 0; c < 3; c++) out[3 * i + c] = in1[4 * i + c];
        return { width: v.width, height: v.height, normal: out };
    },
    /** The library's camera of the current view (camera.js): eye, target, up, fov_y, near, far, view, proj (row-major). */
    camera: () => JSON.parse(JSON.stringify(renderer.pipeline.lastCamera)),
    /** The uploaded mesh's header (views.pack_mesh): name, vertices, faces, bounds, planar threshold. */
    meshInfo: () => state.mesh && JSON.parse(JSON.stringify(state.mesh)),
    /** The curvedness scale L0 of the current view (given, or fitted on the mesh's first view at this sigma). */
    scale: () => currentScale(),
    /** Forget every style's map: each style starts again from its registry default on its next visit. */
    async resetMaps() {
        for (const k of Object.keys(arms)) delete arms[k];
        const name = state.params.style;
        if (state.config.style_info[name].arm) {
            arms[name] = arm = new ArmModel(await presetTexture(state.config.style_info[name].arm));
            arm.preset = state.config.style_info[name].arm;
            armChanged();
            render();
            drawOverlay();
        }
    },
    /** Each style's map: {style: {channels, height, width, data}} (the maps the page keeps per style). */
    armsPixels() {
        const out = {};
        for (const [k, a] of Object.entries(arms)) out[k] = { channels: a.channels, height: a.height, width: a.width, data: Array.from(a.data) };
        return out;
    },
    /** A turntable in the page: n frames turning the view by `degrees` about the vertical axis
     *  (Animator's turntable: the yaw steps evenly); returns each frame's time (ms) and RGBA bytes. */
    turntable(n = 12, degrees = 30, pixels = false) {
        const yaw0 = state.params.yaw, times = [], frames = [];
        for (let i = 1; i <= n; i++) {
            state.params.yaw = yaw0 + degrees * i / n;
            times.push(viewFrame());
            if (pixels) frames.push(Array.from(renderer.readAll()));
        }
        return { times, frames, yaw: state.params.yaw };
    },
    /** The open blend-shape sequence: {frames, keyframes, steps, time, duration, playing}, or null. */
    blend: () => blend && { frames: blend.T, keyframes: blend.K, steps: blend.steps, time: blend.time,
                            duration: blend.duration, playing: !!playing },
    /** Draw the blend-shape sequence at time t (in keyframes, 0 .. K - 1); returns the frame's time (ms). */
    setTime: (t) => blendFrame(t),
    /** Play the blend-shape sequence in the page: one frame at each time of `times` (keyframes);
     *  returns each frame's time (ms) and, with `pixels`, its RGBA bytes. */
    playBlend(times, pixels = false) {
        const out = [], frames = [];
        for (const t of times) {
            out.push(blendFrame(t));
            if (pixels) frames.push(Array.from(renderer.readAll()));
        }
        return { times: out, frames, time: blend.time };
    },
    /** Benchmark: the time of each pass of one frame (the GPU waited for after each): {gbuffer, blur0, blur1, relief}. */
    profileFrame() {
        renderer.pipeline.profile = true;
        try { viewFrame(); return { ...renderer.pipeline.passesMs, frame: state.stats.frameMs }; }
        finally { renderer.pipeline.profile = false; }
    },
    /** Benchmark: median ms of whole frames (G-buffer, curvedness, S, lookup, style, one-pixel read-back) over n yaws. */
    benchFrame(n = 20) {
        const times = [], yaw0 = state.params.yaw;
        for (let i = 0; i < n; i++) { state.params.yaw = yaw0 + 3 * (i + 1); times.push(viewFrame()); }
        state.params.yaw = yaw0;
        viewFrame();
        return { median: median(times), times };
    },
    fill(value) { arm.pushUndo(); const r = arm.fill(value ?? brushValue()); armChanged(r); render(); },
    undo() { const ok = arm.undo(); if (ok) { armChanged(); render(); } return ok; },
    redo() { const ok = arm.redo(); if (ok) { armChanged(); render(); } return ok; },
    /** The ARM: {channels, height, width, data} with data (h, w, C) float32 values, row 0 = k2 = +1. */
    armPixels: () => ({ channels: arm.channels, height: arm.height, width: arm.width, data: Array.from(arm.data) }),
    setArm(tex) { setArmTexture({ ...tex, data: new Float32Array(tex.data) }); },
    /** The shaded view: {width, height, data} with data RGBA bytes, row 0 = the image top. */
    viewPixels() {
        return { width: renderer.width, height: renderer.height, data: Array.from(renderer.readAll()) };
    },
    /** frameMs: the last whole frame (G-buffer, curvedness, S, lookup, style, one-pixel read-back); inputsMs: its
     *  G-buffer to S part; lookupMs: the last lookup + style + read-back alone (a dab, a style change); mesh request. */
    stats: () => ({ ...state.stats, renderer: renderer.renderer, width: renderer.width, height: renderer.height,
                    pointsLastDab: renderer.lastPoints ?? null, visibility: renderer.pipeline.lastVisibility ?? null, foreground: renderer.index ? renderer.index.count : null }),
    state: () => JSON.parse(JSON.stringify({ ...state.params, temperature: state.temperature, toon: state.toon,
                                             brush: state.brush, session: state.session })),
    setStyle,
    /** Where the visible triangle per pixel is decided: "cpu", "gpu" or "auto" (the faster, timed once per mesh). */
    setVisibility(mode) { renderer.pipeline.visibility = mode; },
    /** Change view parameters (yaw, pitch, zoom, sigma, scale, mesh, width, height, light, contrast, num_scales). */
    async setView(p) { Object.assign(state.params, p); await requestView(); },
    async setControls({ light, temperature, toon, background } = {}) {
        if (light) state.params.light = normalize(light);
        if (temperature !== undefined) state.temperature = temperature;
        if (background !== undefined) state.background = Array.isArray(background) ? background : [background, background, background];
        if (toon) await loadToon(toon);
        if (light && exaggerated()) await changeView();
        render();
    },
    /** What the pointer shows: {view: S of the hovered view pixel (marked on the ARM), arm: (k1, k2) under the ARM brush}. */
    hover: () => ({ view: state.viewHover, arm: state.armHover }),
    setBrush(b) {
        Object.assign(state.brush, b);
        for (const k of ["radius", "value", "hardness", "opacity"]) {
            if (b[k] !== undefined) { $(k).value = b[k]; $(`${k}Out`).textContent = Number(b[k]).toFixed(k === "radius" ? 3 : 2); }
        }
        if (b.mode) document.querySelector(`input[name=mode][value=${b.mode}]`).checked = true;
        drawOverlay();
    },
    loadPreset,
    armPng, imagePng, onnxModel,
    /** Benchmark: median ms from a paint call to the updated frame (n dabs along a circle). */
    benchPaint(n = 30, opts = {}) {
        const times = [], points = [];
        for (let i = 0; i < n; i++) {
            // Dabs around the reachable half of S (caps to cups through saddles), alternating values.
            const a = Math.PI * (0.25 - 1.0 * i / n), rho = opts.rho ?? 0.45, t0 = performance.now();
            dab(rho * Math.cos(a), rho * Math.sin(a), { radius: 0.08, value: (i % 2), ...opts }, false);
            times.push(performance.now() - t0);
            points.push(renderer.lastPoints ?? renderer.width * renderer.height);
        }
        armChanged();
        return { median: median(times), times, redrawn: median(points) / (renderer.width * renderer.height) };
    },
    /** Benchmark: a bare full-screen pass sampling one texture with a one-pixel read-back, same canvas. */
    benchFloor(n = 30) {
        const tex = renderer.floorTexture(), times = [];
        for (let i = 0; i < n; i++) times.push(renderer.floorFrame(tex));
        renderer.gl.deleteTexture(tex);
        render();
        return { median: median(times), times };
    },
};
window.studio = api;


async function main() {
    renderer = new ViewRenderer($("view"));
    await renderer.init();
    state.config = await getJSON("/api/config");
    const cfg = state.config;
    state.params.mesh = cfg.mesh;
    state.params.width = cfg.width;
    state.params.height = cfg.height;
    state.params.style = cfg.style;
    const d = cfg.defaults;
    state.params.light = normalize(d.light);
    state.params.sigma = d.sigma;
    state.params.zoom = d.zoom;
    state.params.pitch = cfg.mesh === "builtin" ? d.pitch_builtin : d.pitch_mesh;
    state.params.contrast = cfg.style_info.exaggerated ? cfg.style_info.exaggerated.contrast : state.params.contrast;
    state.params.num_scales = cfg.style_info.exaggerated ? cfg.style_info.exaggerated.num_scales : state.params.num_scales;
    renderer.setStyles(cfg.style_info, cfg.outline);
    state.yawFromMesh = true;
    if (!EXPORTED) state.session = (await (await postJSON("/api/session", {})).json()).id;
    wireControls();
    // The starting style's map is the command line's --arm, or the registry's default for it.
    arm = new ArmModel(decodeTexture(await getBytes("/api/arm/initial")));
    const initial = cfg.arm || cfg.default_arms[cfg.style] || "convexity";
    arm.preset = cfg.presets.includes(initial) ? initial : null;
    if (cfg.style_info[cfg.style].arm) arms[cfg.style] = arm;
    armChanged();
    if (arm.preset) $("preset").value = initial;
    await loadToon(state.toon);
    $("style").value = cfg.style;
    showStyleControls();
    await requestView();
    drawOverlay();
    resolveReady(true);
}

main().catch((err) => { showError(err); rejectReady(err); });
