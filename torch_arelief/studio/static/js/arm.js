// The ARM as the page holds it: float32 texels (h, w, C) channels last, row 0 = k2 = +1,
// column 0 = k1 = -1, texel centres on -1 and +1 (torch_arelief.arm). Painting uses the
// same brush as ARM.paint / ARM.erase: weight = opacity * (1 - smoothstep(hardness r, r, d)),
// texel = texel (1 - w) + value w.

const f32 = Math.fround;
const UNDO_LIMIT = 100;

function smoothstep(e0, e1, x) {
    const t = Math.min(1, Math.max(0, (x - e0) / (e1 - e0)));
    return t * t * (3 - 2 * t);
}

// torch.linspace(-1, 1, n) in float32: the first half counts up from -1, the second down from +1.
function linspace(n) {
    const out = new Float32Array(n), step = 2 / (n - 1), half = Math.floor(n / 2);
    for (let i = 0; i < n; i++) out[i] = i < half ? -1 + step * i : 1 - step * (n - 1 - i);
    return out;
}

export class ArmModel {
    constructor(tex) {
        this.undoStack = [];
        this.redoStack = [];
        this.set(tex, true);
    }

    // Replace the texture; `initial` is what erase brushes back (as a freshly loaded ARM).
    set(tex, asInitial = true) {
        this.channels = tex.channels;
        this.height = tex.height;
        this.width = tex.width;
        this.data = new Float32Array(tex.data);
        if (asInitial) this.initial = new Float32Array(tex.data);
        this.xs = linspace(this.width);   // k1 of each column
        this.ys = linspace(this.height);  // grid y of each row; k2 = -y
    }

    snapshot() {
        return { channels: this.channels, height: this.height, width: this.width,
                 data: new Float32Array(this.data), initial: this.initial };
    }

    restore(s) {
        const initial = s.initial;
        this.set(s, false);
        this.initial = initial;
    }

    // Call before an edit (a stroke, a fill, a new preset) so that undo returns to now.
    pushUndo() {
        this.undoStack.push(this.snapshot());
        if (this.undoStack.length > UNDO_LIMIT) this.undoStack.shift();
        this.redoStack.length = 0;
    }

    undo() {
        if (!this.undoStack.length) return false;
        this.redoStack.push(this.snapshot());
        this.restore(this.undoStack.pop());
        return true;
    }

    redo() {
        if (!this.redoStack.length) return false;
        this.undoStack.push(this.snapshot());
        this.restore(this.redoStack.pop());
        return true;
    }

    // A level or a colour -> C values (RGB into RGBA is painted opaque, as ARM._as_value).
    valueOf(value) {
        let v = Array.isArray(value) ? value.map(Number) : [Number(value)];
        if (v.length === 1) v = new Array(this.channels).fill(v[0]);
        else if (v.length === 3 && this.channels === 4) v = [...v, 1];
        else if (v.length === 4 && this.channels === 3) v = v.slice(0, 3);
        else if (v.length === 3 && this.channels === 1) v = [(v[0] + v[1] + v[2]) / 3];
        if (v.length !== this.channels || v.some((x) => !(x >= 0 && x <= 1))) {
            throw new Error(`value: expected 1 or ${this.channels} numbers in [0, 1], got ${JSON.stringify(value)}`);
        }
        return v.map(f32);
    }

    // One brush dab at (k1, k2); target = a value/colour, or null for erase. Returns the dirty rectangle.
    dab(k1, k2, { radius = 0.1, value = 1, hardness = 0.5, opacity = 1 } = {}, erase = false) {
        if (!(radius > 0)) throw new Error(`radius: expected > 0, got ${radius}`);
        k1 = Math.min(1, Math.max(-1, k1));
        k2 = Math.min(1, Math.max(-1, k2));
        const C = this.channels, w = this.width, h = this.height;
        const target = erase ? null : this.valueOf(value);
        const inner = hardness * radius;
        // Columns and rows the brush can reach (texel spacing 2 / (n - 1)).
        const c0 = Math.max(0, Math.floor((k1 - radius + 1) / 2 * (w - 1)));
        const c1 = Math.min(w - 1, Math.ceil((k1 + radius + 1) / 2 * (w - 1)));
        const r0 = Math.max(0, Math.floor((1 - k2 - radius) / 2 * (h - 1)));
        const r1 = Math.min(h - 1, Math.ceil((1 - k2 + radius) / 2 * (h - 1)));
        for (let i = r0; i <= r1; i++) {
            const dy = -this.ys[i] - k2;
            for (let j = c0; j <= c1; j++) {
                const dx = this.xs[j] - k1;
                const d = Math.sqrt(dx * dx + dy * dy);
                const fall = inner >= radius ? (d <= radius ? 1 : 0) : 1 - smoothstep(inner, radius, d);
                const wgt = f32(opacity * fall);
                if (wgt === 0) continue;
                const keep = f32(1 - wgt), base = (i * w + j) * C;
                for (let c = 0; c < C; c++) {
                    const t = erase ? this.initial[base + c] : target[c];
                    this.data[base + c] = f32(f32(this.data[base + c] * keep) + f32(t * wgt));
                }
            }
        }
        return { x: c0, y: r0, w: Math.max(0, c1 - c0 + 1), h: Math.max(0, r1 - r0 + 1) };
    }

    fill(value) {
        const v = this.valueOf(value), C = this.channels;
        for (let i = 0; i < this.data.length; i += C) for (let c = 0; c < C; c++) this.data[i + c] = v[c];
        return { x: 0, y: 0, w: this.width, h: this.height };
    }

    // Canvas pixel (u, v) of a display `size` px wide -> (k1, k2); the inverse of toDisplay.
    fromDisplay(u, v, sizeX, sizeY) {
        const tx = u * this.width / sizeX - 0.5, ty = v * this.height / sizeY - 0.5;
        return [-1 + 2 * tx / (this.width - 1), 1 - 2 * ty / (this.height - 1)];
    }

    toDisplay(k1, k2, sizeX, sizeY) {
        const tx = (k1 + 1) / 2 * (this.width - 1), ty = (1 - k2) / 2 * (this.height - 1);
        return [(tx + 0.5) * sizeX / this.width, (ty + 0.5) * sizeY / this.height];
    }
}
