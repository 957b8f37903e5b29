// The run report's behaviour: sortable / filterable tables and the per-scene HDR viewer.
// Loaded from the run folder (assets/report.js); it reads only files inside that folder
// (scenes/<name>/view.js, added as <script> elements: pages opened from file:// may not fetch).
//
// Viewer data (validate/report/viewdata.py): per scene, the linear RGB of every image as half
// floats (row 0 = top, x to the right, radiance units as rendered; each array scaled by 2^k,
// undone here), the worst-channel relative error (DESIGN.md), the FLIP map and the interior
// mask. Display = sRGB(clamp(value * 2^EV, 0, 1)), through a table of all 65536 half codes.
"use strict";

(function () {
  const config = JSON.parse(document.getElementById("report-config").textContent);
  const api = { viewers: {}, load: null, ready: null };
  window.rtReport = api;

  // ---- tables: sort on header click, filter the overview -------------------------------
  function cellKey(cell, kind) {
    const raw = cell.dataset.value !== undefined ? cell.dataset.value : cell.textContent;
    if (kind === "auto") { // numbers numerically, anything else as text after them
      const n = raw === "" || raw === "-" ? NaN : Number(raw);
      return Number.isNaN(n) ? (raw === "" || raw === "-" ? null : "\uffff" + raw.toLowerCase()) : n;
    }
    if (kind === "num") {
      if (raw === "") return null;
      const n = Number(raw);
      return Number.isNaN(n) ? null : n;
    }
    return raw.toLowerCase();
  }

  function sortBy(table, column, kind, direction) {
    const body = table.tBodies[0];
    const rows = Array.from(body.rows);
    rows.sort((ra, rb) => {
      const a = cellKey(ra.cells[column], kind);
      const b = cellKey(rb.cells[column], kind);
      if (a === null && b === null) return 0;
      if (a === null) return 1; // missing values last, whatever the direction
      if (b === null) return -1;
      if (typeof a !== typeof b) return (typeof a === "number" ? -1 : 1) * direction;
      return (a < b ? -1 : a > b ? 1 : 0) * direction;
    });
    for (const row of rows) body.appendChild(row);
  }

  function initSorting(table) {
    const headers = Array.from(table.tHead ? table.tHead.rows[0].cells : []);
    headers.forEach((th, column) => {
      const kind = th.dataset.sort;
      if (!kind) return;
      th.tabIndex = 0;
      th.classList.add("sortable-header");
      const activate = () => {
        const direction = th.getAttribute("aria-sort") === "ascending" ? -1 : 1;
        for (const other of headers) other.removeAttribute("aria-sort");
        th.setAttribute("aria-sort", direction === 1 ? "ascending" : "descending");
        sortBy(table, column, kind, direction);
      };
      th.addEventListener("click", activate);
      th.addEventListener("keydown", (e) => {
        if (e.key === "Enter" || e.key === " ") { e.preventDefault(); activate(); }
      });
    });
  }

  function initFilter() {
    const table = document.getElementById("overview-table");
    const input = document.getElementById("filter");
    const failures = document.getElementById("failures-only");
    const count = document.getElementById("shown-count");
    if (!table || !input || !failures) return;
    const apply = () => {
      const words = input.value.trim().toLowerCase().split(/\s+/).filter(Boolean);
      let shown = 0;
      const rows = Array.from(table.tBodies[0].rows);
      for (const row of rows) {
        const text = row.dataset.search || "";
        const ok = words.every((w) => text.includes(w)) &&
          (!failures.checked || row.dataset.passed === "0");
        row.hidden = !ok;
        if (ok) shown += 1;
      }
      count.textContent = `${shown} of ${rows.length} scenes shown`;
    };
    input.addEventListener("input", apply);
    failures.addEventListener("change", apply);
    apply();
  }

  // ---- decoding -------------------------------------------------------------------------
  const LITTLE_ENDIAN = new Uint8Array(new Uint16Array([1]).buffer)[0] === 1;

  function base64Bytes(b64) {
    const bin = atob(b64);
    const out = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }

  // base64 of zlib-deflated bytes -> the bytes (DecompressionStream: no network involved)
  async function inflate(b64) {
    const stream = new Blob([base64Bytes(b64)]).stream()
      .pipeThrough(new DecompressionStream("deflate"));
    return new Uint8Array(await new Response(stream).arrayBuffer());
  }

  // every half-float code as a number (IEEE binary16: 1 sign, 5 exponent, 10 fraction bits)
  const HALF = (() => {
    const t = new Float64Array(65536);
    for (let h = 0; h < 65536; h++) {
      const sign = h & 0x8000 ? -1 : 1;
      const e = (h >> 10) & 0x1f;
      const f = h & 0x3ff;
      if (e === 0) t[h] = sign * f * Math.pow(2, -24);
      else if (e === 31) t[h] = f ? NaN : sign * Infinity;
      else t[h] = sign * (1024 + f) * Math.pow(2, e - 25);
    }
    return t;
  })();

  // Tables from half codes to display codes, shared by every viewer (most arrays of a page
  // have one of a few scales): 64 KiB each, the oldest dropped beyond TABLES_KEPT.
  const TABLES_KEPT = 48;
  const tables = new Map();
  function cachedTable(key, build) {
    let t = tables.get(key);
    if (!t) {
      t = build();
      tables.set(key, t);
      if (tables.size > TABLES_KEPT) tables.delete(tables.keys().next().value);
    }
    return t;
  }

  // srgb8(HALF[h] * gain) for every code h, by walking the 256 code boundaries along the
  // (monotonic) positive codes: no power function per code
  function srgbTable(gain) {
    return cachedTable(`srgb ${gain}`, () => {
      const lut = new Uint8Array(65536); // negative codes and NaN: 0
      const bound = new Float64Array(256); // linear value from which the code is >= k
      for (let k = 1; k < 256; k++) {
        const s = (k - 0.5) / 255;
        bound[k] = s <= 0.04045 ? s / 12.92 : Math.pow((s + 0.055) / 1.055, 2.4);
      }
      let k = 0;
      for (let h = 0; h <= 0x7c00; h++) { // 0 .. +inf
        const v = HALF[h] * gain;
        while (k < 255 && v >= bound[k + 1]) k++;
        lut[h] = k;
      }
      return lut;
    });
  }

  // {scale_log2, offset, length} of the inflated blob -> {codes: planar Uint16Array of half
  // codes, scale: 2^-k}
  function halvesOf(blob, entry) {
    const bytes = blob.subarray(entry.offset, entry.offset + entry.length);
    const n = bytes.length >> 1;
    const codes = new Uint16Array(n);
    let acc = 0;
    for (let i = 0; i < n; i++) { // low bytes, then high bytes; codes delta-coded
      acc = (acc + (bytes[i] | (bytes[n + i] << 8))) & 0xffff;
      codes[i] = acc;
    }
    return { codes, scale: Math.pow(2, -entry.scale_log2) };
  }

  // sRGB encoding of a linear value (IEC 61966-2-1), clamped to [0, 1], as an 8-bit code.
  function srgb8(linear) {
    const c = linear > 0 ? (linear < 1 ? linear : 1) : 0; // NaN -> 0
    const s = c <= 0.0031308 ? 12.92 * c : 1.055 * Math.pow(c, 1 / 2.4) - 0.055;
    return Math.round(s * 255);
  }

  // a stored half float: 11 significant bits, shown with 4 significant digits (no more than
  // it holds); the float32 values of record are in the run folder's raster.exr / reference.exr
  function fmtValue(v) {
    if (Number.isNaN(v)) return "NaN";
    if (!Number.isFinite(v)) return v > 0 ? "inf" : "-inf";
    return v === 0 ? "0" : v.toPrecision(4);
  }

  // ---- the viewer -------------------------------------------------------------------------
  const PANEL_BOX = 256; // default largest side of a panel, in CSS pixels (small images zoom up)

  class Viewer {
    constructor(root) {
      this.root = root;
      this.id = root.dataset.viewId;
      this.width = Number(root.dataset.width);
      this.height = Number(root.dataset.height);
      this.state = "idle";
      this.ev = 0;
      this.split = 0.5;
      this.hover = null;
      this.view = null; // {z: canvas px per image px, cx, cy: image point at the panel centre}
      this.promise = null;
      this.panelBox = PANEL_BOX; // the "Size" control changes it
      this.pointerInside = false; // key F flips A/B while the pointer is over the viewer
      const range = (root.dataset.errorRange || "").split(",").map(Number);
      this.errorRange = range.length === 2 && range.every(Number.isFinite)
        ? range : config.error_log10_range; // per scene (report.py error_log10_range)
      this.q = (sel) => root.querySelector(sel);
    }

    load() {
      if (this.promise) return this.promise;
      this.state = "loading";
      this.root.dataset.state = "loading";
      this.promise = new Promise((resolve, reject) => {
        const script = document.createElement("script");
        script.src = this.root.dataset.viewSrc;
        script.dataset.viewId = this.id; // view.js registers its data under this id
        script.onload = () => {
          const store = window.RT_VIEW_DATA || {};
          const data = store[this.id];
          delete store[this.id]; // the decoded arrays are kept, not the text
          script.remove();
          if (!data) { reject(new Error(`no view data for ${this.id}`)); return; }
          this.setup(data).then(() => resolve(this), reject);
        };
        script.onerror = () => reject(new Error(`cannot load ${script.src}`));
        document.head.appendChild(script);
      }).catch((err) => {
        this.root.dataset.state = "error";
        this.q(".readout").textContent = String(err);
        throw err;
      });
      return this.promise;
    }

    async setup(data) {
      const n = this.width * this.height;
      this.layers = {};
      const blob = await inflate(data.blob); // every array of the scene, one stream
      // the page's labels (its A / B options) over view.js's: a run of a renderer under test
      // names its image after that renderer, where view.js says rt_shading
      const labels = new Map(Array.from(this.root.querySelectorAll(".ab-a option"))
        .map((o) => [o.value, o.textContent]));
      for (const layer of data.layers) {
        this.layers[layer.name] = { label: labels.get(layer.name) || layer.label,
                                    ...halvesOf(blob, layer) };
        if (this.layers[layer.name].codes.length !== 3 * n) throw new Error("view data size mismatch");
      }
      const m = data.interior;
      this.interior = blob.slice(m.offset, m.offset + m.length); // a copy: the blob goes
      this.relerr = data.relerr ? halvesOf(blob, data.relerr) : null;
      this.flip = data.flip ? halvesOf(blob, data.flip) : null;
      if (this.interior.length !== n) throw new Error("view data size mismatch");
      this.scratch = null; // one ImageData per viewer, reused by every buffer
      this.buffers = {};
      this.panels = Array.from(this.root.querySelectorAll("canvas[data-panel]")).map((canvas) => {
        canvas.tabIndex = 0;
        const ctx = canvas.getContext("2d");
        return { canvas, ctx, kind: canvas.dataset.panel };
      });
      this.resize();
      this.fit();
      this.bind();
      this.renderAll();
      this.state = "ready";
      this.root.dataset.state = "ready";
    }

    // panels of at most panelBox CSS pixels a side (whole-pixel zoom for small images)
    resize() {
      const z0 = Math.min(this.panelBox / this.width, this.panelBox / this.height);
      this.fitZoom = z0 >= 1 ? Math.floor(z0) : z0;
      for (const p of this.panels) {
        p.canvas.width = Math.max(1, Math.round(this.width * this.fitZoom));
        p.canvas.height = Math.max(1, Math.round(this.height * this.fitZoom));
      }
      this.root.dataset.panelBox = String(this.panelBox);
    }

    // -- display buffers (image resolution) -----------------------------------------------
    buffer(name) {
      let b = this.buffers[name];
      if (!b) {
        const canvas = document.createElement("canvas");
        canvas.width = this.width;
        canvas.height = this.height;
        const ctx = canvas.getContext("2d");
        b = { canvas, ctx };
        this.buffers[name] = b;
      }
      return b;
    }

    imageData() {
      if (!this.scratch) this.scratch = new ImageData(this.width, this.height);
      return this.scratch;
    }

    // a layer ({codes, scale}) exposed by 2^EV, through a table of the 65536 codes
    paintRgb(name, layer) {
      const b = this.buffer(name);
      const image = this.imageData();
      const px = image.data;
      const lut = srgbTable(Math.pow(2, this.ev) * layer.scale);
      const c = layer.codes;
      const n = this.width * this.height;
      for (let i = 0; i < n; i++) {
        px[4 * i] = lut[c[i]];
        px[4 * i + 1] = lut[c[n + i]];
        px[4 * i + 2] = lut[c[2 * n + i]];
        px[4 * i + 3] = 255;
      }
      b.ctx.putImageData(image, 0, 0);
    }

    // planar float RGB (|raster - reference|) exposed by 2^EV
    paintFloatRgb(name, rgb) {
      const b = this.buffer(name);
      const image = this.imageData();
      const px = image.data;
      const gain = Math.pow(2, this.ev);
      const n = this.width * this.height;
      for (let i = 0; i < n; i++) {
        px[4 * i] = srgb8(rgb[i] * gain);
        px[4 * i + 1] = srgb8(rgb[n + i] * gain);
        px[4 * i + 2] = srgb8(rgb[2 * n + i] * gain);
        px[4 * i + 3] = 255;
      }
      b.ctx.putImageData(image, 0, 0);
    }

    // a one-channel map ({codes, scale}) in false colour: a colour index per half code
    paintFalseColour(name, map, lut, lo, hi, log, masked) {
      const b = this.buffer(name);
      const image = this.imageData();
      const px = image.data;
      const last = lut.length - 1;
      const grey = config.outside_mask_rgb;
      const magenta = config.nonfinite_rgb;
      const index = cachedTable(`colour ${map.scale} ${lo} ${hi} ${log} ${last}`, () => {
        const out = new Int16Array(65536);
        for (let h = 0; h < 65536; h++) {
          const v = HALF[h] * map.scale;
          if (Number.isNaN(v)) { out[h] = -1; continue; }
          let x = v;
          if (log) x = Math.log10(Math.max(v, Math.pow(10, lo)));
          let t = (x - lo) / (hi - lo);
          t = t > 0 ? (t < 1 ? t : 1) : 0;
          out[h] = Math.round(t * last);
        }
        return out;
      });
      const codes = map.codes;
      for (let i = 0, n = this.width * this.height; i < n; i++) {
        const k = index[codes[i]];
        const rgb = masked && !this.interior[i] ? grey : k < 0 ? magenta : lut[k];
        px[4 * i] = rgb[0];
        px[4 * i + 1] = rgb[1];
        px[4 * i + 2] = rgb[2];
        px[4 * i + 3] = 255;
      }
      b.ctx.putImageData(image, 0, 0);
    }

    value(map, index) { return HALF[map.codes[index]] * map.scale; }

    renderAll() {
      for (const name of Object.keys(this.layers)) this.paintRgb(name, this.layers[name]);
      this.renderDifference();
      if (this.flip) this.paintFalseColour("flip", this.flip, config.luts.magma, 0, 1, false, false);
      this.present();
    }

    renderDifference() {
      const mode = this.q(".diff-mode") ? this.q(".diff-mode").value : "relative";
      const raster = this.layers.raster;
      const reference = this.layers.reference;
      if (!raster || !reference) return;
      if (mode === "absolute") {
        const d = new Float32Array(raster.codes.length);
        for (let i = 0; i < d.length; i++) d[i] = Math.abs(this.value(raster, i) - this.value(reference, i));
        this.paintFloatRgb("difference", d);
      } else if (this.relerr) {
        const [lo, hi] = this.errorRange;
        this.paintFalseColour("difference", this.relerr, config.luts.viridis, lo, hi, true, true);
      }
      const legend = this.root.querySelector(".panel canvas[data-panel=difference] ~ figcaption .legend");
      const caption = this.q(".diff-caption");
      if (legend) legend.classList.toggle("hidden", mode === "absolute");
      if (caption) {
        caption.textContent = mode === "absolute"
          ? "|raster - reference| per channel, exposed like the images"
          : "relative error, worst channel (grey: outside the interior, magenta: non-finite)";
      }
    }

    // -- presenting (zoom / pan shared by all panels) -------------------------------------
    fit() {
      this.view = { z: this.fitZoom, cx: this.width / 2, cy: this.height / 2 };
    }

    sourceFor(kind) {
      if (kind === "compare") return null;
      if (kind === "raster" || kind === "reference") return this.buffers[kind];
      return this.buffers[kind] || null;
    }

    drawBuffer(ctx, canvas, buffer) {
      const { z, cx, cy } = this.view;
      ctx.setTransform(z, 0, 0, z, canvas.width / 2 - cx * z, canvas.height / 2 - cy * z);
      ctx.drawImage(buffer.canvas, 0, 0);
    }

    present() {
      const a = this.q(".ab-a").value;
      const b = this.q(".ab-b").value;
      for (const p of this.panels) {
        const { ctx, canvas } = p;
        ctx.setTransform(1, 0, 0, 1, 0, 0);
        ctx.imageSmoothingEnabled = false;
        ctx.fillStyle = "#1b1b1b";
        ctx.fillRect(0, 0, canvas.width, canvas.height);
        if (p.kind === "compare") {
          if (this.buffers[b]) this.drawBuffer(ctx, canvas, this.buffers[b]);
          const splitX = Math.round(this.split * canvas.width);
          ctx.save();
          ctx.setTransform(1, 0, 0, 1, 0, 0);
          ctx.beginPath();
          ctx.rect(0, 0, splitX, canvas.height);
          ctx.clip();
          if (this.buffers[a]) this.drawBuffer(ctx, canvas, this.buffers[a]);
          ctx.restore();
          ctx.setTransform(1, 0, 0, 1, 0, 0);
          ctx.fillStyle = "rgba(255, 255, 255, 0.8)";
          if (splitX > 0 && splitX < canvas.width) ctx.fillRect(splitX, 0, 1, canvas.height);
        } else {
          const buffer = this.sourceFor(p.kind);
          if (buffer) this.drawBuffer(ctx, canvas, buffer);
        }
        if (this.hover) { // outline the hovered pixel in every panel
          const { z, cx, cy } = this.view;
          ctx.setTransform(1, 0, 0, 1, 0, 0);
          ctx.strokeStyle = "rgba(255, 255, 255, 0.9)";
          ctx.lineWidth = 1;
          const x = canvas.width / 2 + (this.hover.x - cx) * z;
          const y = canvas.height / 2 + (this.hover.y - cy) * z;
          ctx.strokeRect(x - 0.5, y - 0.5, Math.max(z, 2) + 1, Math.max(z, 2) + 1);
        }
      }
      const caption = this.q(".ab-caption");
      if (caption) {
        const label = (name) => (this.layers[name] ? this.layers[name].label : name);
        caption.textContent = `A (left): ${label(a)} | B (right): ${label(b)}`;
      }
      this.root.dataset.zoom = String(this.view.z);
      this.root.dataset.cx = String(this.view.cx);
      this.root.dataset.cy = String(this.view.cy);
      this.root.dataset.ev = String(this.ev);
    }

    // canvas pixel of a pointer event -> image coordinates (x right, y down, in pixels)
    imagePoint(canvas, event) {
      const rect = canvas.getBoundingClientRect();
      const sx = (event.clientX - rect.left) * (canvas.width / rect.width);
      const sy = (event.clientY - rect.top) * (canvas.height / rect.height);
      const { z, cx, cy } = this.view;
      return { x: (sx - canvas.width / 2) / z + cx, y: (sy - canvas.height / 2) / z + cy, sx, sy };
    }

    readout() {
      const out = this.q(".readout");
      if (!this.hover) { out.textContent = "Hover over an image for pixel values."; return; }
      const { x, y } = this.hover;
      const i = y * this.width + x;
      const n = this.width * this.height;
      const parts = [`pixel (${x}, ${y})${this.interior[i] ? "" : " outside the interior"}`];
      for (const name of Object.keys(this.layers)) {
        const l = this.layers[name];
        parts.push(`${l.label}: ${fmtValue(this.value(l, i))} ${fmtValue(this.value(l, n + i))} ${fmtValue(this.value(l, 2 * n + i))}`);
      }
      if (this.relerr) parts.push(`relative error: ${fmtValue(this.value(this.relerr, i))}`);
      if (this.flip) parts.push(`FLIP: ${fmtValue(this.value(this.flip, i))}`);
      parts.push("(half floats: 11 significant bits)");
      out.textContent = parts.join(" \u00b7 ");
      out.dataset.x = String(x);
      out.dataset.y = String(y);
    }

    setHover(point) {
      const x = Math.floor(point.x);
      const y = Math.floor(point.y);
      this.hover = (x >= 0 && y >= 0 && x < this.width && y < this.height) ? { x, y } : null;
      this.readout();
      this.present();
    }

    flipAB() {
      const sa = this.q(".ab-a");
      const sb = this.q(".ab-b");
      const t = sa.value;
      sa.value = sb.value;
      sb.value = t;
      this.present();
    }

    bind() {
      const ev = this.q(".ev");
      const evOut = this.q(".ev-value");
      const setEv = (value) => {
        this.ev = value;
        ev.value = String(value);
        evOut.textContent = `${value >= 0 ? "+" : ""}${value.toFixed(1)} EV`;
        this.renderAll();
      };
      ev.addEventListener("input", () => setEv(Number(ev.value)));
      this.q(".ev-reset").addEventListener("click", () => setEv(0));
      this.q(".ab-a").addEventListener("change", () => this.present());
      this.q(".ab-b").addEventListener("change", () => this.present());
      this.q(".ab-flip").addEventListener("click", () => this.flipAB());
      const swipe = this.q(".swipe");
      swipe.addEventListener("input", () => { this.split = Number(swipe.value); this.present(); });
      const diff = this.q(".diff-mode");
      if (diff) diff.addEventListener("change", () => { this.renderDifference(); this.present(); });
      this.q(".view-fit").addEventListener("click", () => { this.fit(); this.present(); });
      const size = this.q(".panel-size");
      if (size) {
        size.addEventListener("change", () => {
          this.panelBox = Number(size.value);
          this.resize();
          this.fit();
          this.present();
        });
      }
      this.root.addEventListener("pointerenter", () => { this.pointerInside = true; });
      this.root.addEventListener("pointerleave", () => { this.pointerInside = false; });
      for (const p of this.panels) {
        const canvas = p.canvas;
        let drag = null;
        canvas.addEventListener("wheel", (e) => {
          e.preventDefault();
          const before = this.imagePoint(canvas, e);
          const factor = Math.pow(2, -e.deltaY / 240);
          const z = Math.min(Math.max(this.view.z * factor, 0.05), 256);
          // keep the image point under the cursor where it is
          this.view.z = z;
          this.view.cx = before.x - (before.sx - canvas.width / 2) / z;
          this.view.cy = before.y - (before.sy - canvas.height / 2) / z;
          this.present();
        }, { passive: false });
        canvas.addEventListener("pointerdown", (e) => {
          drag = { x: e.clientX, y: e.clientY, cx: this.view.cx, cy: this.view.cy };
          canvas.setPointerCapture(e.pointerId);
        });
        canvas.addEventListener("pointermove", (e) => {
          if (drag) {
            const rect = canvas.getBoundingClientRect();
            const scale = canvas.width / rect.width / this.view.z;
            this.view.cx = drag.cx - (e.clientX - drag.x) * scale;
            this.view.cy = drag.cy - (e.clientY - drag.y) * scale;
          }
          this.setHover(this.imagePoint(canvas, e));
        });
        const end = (e) => {
          drag = null;
          if (canvas.hasPointerCapture(e.pointerId)) canvas.releasePointerCapture(e.pointerId);
        };
        canvas.addEventListener("pointerup", end);
        canvas.addEventListener("pointercancel", end);
        canvas.addEventListener("pointerleave", () => { if (!drag) { this.hover = null; this.readout(); this.present(); } });
        canvas.addEventListener("dblclick", () => { this.fit(); this.present(); });
      }
    }
  }

  // Key F flips A/B of the viewer under the pointer, or of the one holding the focus: no
  // click first. Not while typing in a text field, nor with a modifier (Ctrl+F finds).
  function initFlipKey() {
    document.addEventListener("keydown", (e) => {
      if ((e.key !== "f" && e.key !== "F") || e.ctrlKey || e.metaKey || e.altKey) return;
      const t = e.target;
      if (t && (t.isContentEditable || (t.tagName === "INPUT" && t.type !== "range" &&
          t.type !== "checkbox") || t.tagName === "TEXTAREA")) return;
      const viewers = Object.values(api.viewers).filter((v) => v.state === "ready");
      const target = viewers.find((v) => v.pointerInside) ||
        viewers.find((v) => v.root.contains(document.activeElement));
      if (!target) return;
      e.preventDefault();
      target.flipAB();
    });
  }

  // "copy" buttons beside the commands the report offers (the baseline's triage command)
  function initCopyButtons() {
    document.querySelectorAll("button.copy[data-copy]").forEach((button) => {
      button.addEventListener("click", () => {
        const text = button.dataset.copy;
        const done = () => { button.textContent = "copied"; };
        const select = () => { // no clipboard (a file:// page may lack it): select the text
          const code = button.parentElement.querySelector("code");
          if (code) window.getSelection().selectAllChildren(code);
          button.textContent = "selected: press Ctrl+C";
        };
        if (navigator.clipboard && window.isSecureContext) {
          navigator.clipboard.writeText(text).then(done, select);
        } else {
          select();
        }
      });
    });
  }

  function initViewers() {
    const roots = Array.from(document.querySelectorAll(".viewer[data-view-id]"));
    for (const root of roots) api.viewers[root.dataset.viewId] = new Viewer(root);
    api.load = (id) => api.viewers[id].load();
    if ("IntersectionObserver" in window) {
      const io = new IntersectionObserver((entries) => {
        for (const entry of entries) {
          if (entry.isIntersecting) {
            io.unobserve(entry.target);
            api.viewers[entry.target.dataset.viewId].load().catch(() => {});
          }
        }
      }, { rootMargin: "400px" });
      roots.forEach((r) => io.observe(r));
    } else {
      roots.forEach((r) => api.viewers[r.dataset.viewId].load().catch(() => {}));
    }
  }

  function init() {
    document.querySelectorAll("table.sortable").forEach(initSorting);
    initFilter();
    initViewers();
    initFlipKey();
    initCopyButtons();
    document.documentElement.dataset.reportReady = "1";
  }

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init);
  else init();
})();
