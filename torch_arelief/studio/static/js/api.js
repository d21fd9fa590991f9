// Talking to the studio server: JSON, the binary framing and float16 decoding.
// Framing (both ways): uint32 LE header length N | N bytes JSON | zero padding to 8 | payload.
//
// An exported page (`arelief studio --export DIR`, window.ARELIEF_EXPORT set in its index.html) has
// no server: the GET requests it makes are the files the export wrote under data/, and the
// requests that need Python (saving a PNG through ARM.save, ONNX, another mesh) are refused.

/** Whether this page is an exported folder with no server behind it. */
export const EXPORTED = typeof window !== "undefined" && !!window.ARELIEF_EXPORT;

// /api/... -> the exported file (studio/export.py writes the same names).
function exportedUrl(url) {
    const u = new URL(url, "http://x");
    const q = (k) => encodeURIComponent(u.searchParams.get(k) || "");
    switch (u.pathname) {
        case "/api/config": return "data/config.json";
        case "/api/mesh": return `data/mesh_${q("num_scales")}.bin`;
        case "/api/arm/initial": return "data/arm_initial.bin";
        case "/api/arm/preset": return `data/arm_${q("name")}_${q("size") || "256"}.bin`;
        case "/api/toon": return `data/toon_${q("name")}.bin`;
        default: throw new ServerError(404, `${u.pathname}: not available in an exported page (it has no server)`);
    }
}

export class ServerError extends Error {
    constructor(status, message) { super(message); this.status = status; }
}

// The per-launch token the server printed in the page's URL (?token=...): sent with every
// request as X-Arelief-Token (the server also set it in a SameSite=Strict cookie on this page load).
const TOKEN = (() => {
    const fromUrl = new URLSearchParams(window.location.search).get("token");
    try {
        if (fromUrl) sessionStorage.setItem("arelief-token", fromUrl);
        return fromUrl || sessionStorage.getItem("arelief-token") || "";
    } catch (_) { return fromUrl || ""; }
})();

function route(url) { return EXPORTED ? exportedUrl(url) : url; }

function refuseExported(url) {
    if (EXPORTED) throw new ServerError(404, `${url}: not available in an exported page (it has no server)`);
}

function withToken(init = {}) {
    const headers = Object.assign({}, init.headers || {});
    if (TOKEN) headers["X-Arelief-Token"] = TOKEN;
    return Object.assign({}, init, { headers, credentials: "same-origin" });
}

async function check(res) {
    if (res.ok) return res;
    let message = `${res.status} ${res.statusText}`;
    try { message = (await res.json()).error || message; } catch (_) { /* not JSON */ }
    throw new ServerError(res.status, message);
}

export async function getJSON(url) {
    return (await check(await fetch(route(url), withToken()))).json();
}

export async function postJSON(url, body) {
    refuseExported(url);
    return check(await fetch(url, withToken({
        method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
    })));
}

export async function postBytes(url, bytes, type = "application/octet-stream") {
    refuseExported(url);
    return check(await fetch(url, withToken({ method: "POST", headers: { "Content-Type": type }, body: bytes })));
}

export async function getBytes(url) {
    return (await check(await fetch(route(url), withToken()))).arrayBuffer();
}

export function unframe(buffer) {
    const n = new DataView(buffer).getUint32(0, true);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, n)));
    const start = 4 + n + ((8 - ((4 + n) % 8)) % 8);
    return { header, payload: buffer.slice(start) };
}

export function frame(header, payload) {
    const head = new TextEncoder().encode(JSON.stringify(header));
    const pad = (8 - ((4 + head.length) % 8)) % 8;
    const out = new Uint8Array(4 + head.length + pad + payload.byteLength);
    new DataView(out.buffer).setUint32(0, head.length, true);
    out.set(head, 4);
    out.set(new Uint8Array(payload.buffer, payload.byteOffset, payload.byteLength), 4 + head.length + pad);
    return out;
}

// float16 -> float32, exact, through a 65536-entry table built once.
let HALF = null;
function halfTable() {
    if (HALF) return HALF;
    HALF = new Float32Array(65536);
    for (let h = 0; h < 65536; h++) {
        const sign = h & 0x8000 ? -1 : 1, e = (h >> 10) & 0x1f, m = h & 0x3ff;
        let v;
        if (e === 0) v = m * 2 ** -24;
        else if (e === 31) v = m ? NaN : Infinity;
        else v = (1 + m / 1024) * 2 ** (e - 15);
        HALF[h] = sign * v;
    }
    return HALF;
}

export function decodeHalf(u16) {
    const t = halfTable(), out = new Float32Array(u16.length);
    for (let i = 0; i < u16.length; i++) out[i] = t[u16[i]];
    return out;
}

// A (h, w, C) float32 texture message -> {channels, height, width, data}.
export function decodeTexture(buffer) {
    const { header, payload } = unframe(buffer);
    return { ...header, data: new Float32Array(payload) };
}

export function encodeTexture(tex, extra = {}) {
    return frame({ channels: tex.channels, height: tex.height, width: tex.width, ...extra }, tex.data);
}

export function download(blob, name) {
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = name;
    document.body.appendChild(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
}
