// neubtf viewer: the page's JavaScript (embedded by neubtf_mi/render/viewer/page.py).
// Reads the materials from <script id="neubtf-data">, compiles each one's generated
// shader, draws the view on demand and defines window.neubtf (docs/viewer.md).
"use strict";
(function () {
  const DATA = JSON.parse(document.getElementById("neubtf-data").textContent);
  const $ = (id) => document.getElementById(id);

  function fromBase64(s, Type) {
    const bin = atob(s);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new (Type || Float32Array)(bytes.buffer);
  }
  function toBase64(typed) {
    const bytes = new Uint8Array(typed.buffer, typed.byteOffset, typed.byteLength);
    let s = "";
    for (let i = 0; i < bytes.length; i += 0x8000)
      s += String.fromCharCode.apply(null, bytes.subarray(i, i + 0x8000));
    return btoa(s);
  }
  function halfToFloat(h) {
    const out = new Float32Array(h.length);
    for (let i = 0; i < h.length; i++) {
      const x = h[i], s = x & 0x8000 ? -1 : 1, e = (x >> 10) & 0x1f, m = x & 0x3ff;
      out[i] = e === 0 ? s * m * 5.960464477539063e-8
        : e === 31 ? (m ? NaN : s * Infinity) : s * Math.pow(2, e - 15) * (1 + m / 1024);
    }
    return out;
  }

  function fail(message) {
    const box = $("message");
    box.textContent = message;
    box.hidden = false;
    const refuse = () => Promise.reject(new Error(message));
    window.neubtf = {
      error: message, ready: refuse(), evaluate: refuse, lookupUV: refuse, capture: refuse,
      toBase64, fromBase64,
    };
    window.neubtf.ready.catch(() => {});
    return null;
  }

  const canvas = $("view");
  const gl = canvas.getContext("webgl2", { antialias: false, preserveDrawingBuffer: true });
  if (!gl) {
    fail("This viewer needs WebGL2, which this browser does not provide (or has switched off). " +
         "Use a current Chrome, Firefox or Safari with hardware acceleration or WebGL enabled.");
    return;
  }
  const floatTargets = !!gl.getExtension("EXT_color_buffer_float");
  canvas.addEventListener("webglcontextlost", (e) => {
    e.preventDefault();
    fail("The WebGL2 context was lost (the GPU was reset, or a frame took too long for the " +
         "browser's watchdog). Reload the page; a smaller window draws faster.");
  });

  // ---- programs -------------------------------------------------------------------
  const VERTEX = "#version 300 es\nvoid main() { vec2 p = vec2(gl_VertexID == 1 ? 3.0 : -1.0, " +
                 "gl_VertexID == 2 ? 3.0 : -1.0); gl_Position = vec4(p, 0.0, 1.0); }";
  const PREFIX = "#version 300 es\nprecision highp float;\nprecision highp int;\n" +
                 "precision highp sampler2D;\n";

  function compile(type, source, what) {
    const s = gl.createShader(type);
    gl.shaderSource(s, source);
    gl.compileShader(s);
    if (!gl.getShaderParameter(s, gl.COMPILE_STATUS))
      throw new Error(what + ": the shader does not compile: " + gl.getShaderInfoLog(s));
    return s;
  }

  // Materials of the same configuration have the same code: one program serves them
  // (a software renderer compiles each program again), with their own data bound.
  const programs = new Map();
  function program(m) {
    const source = PREFIX + m.shader + DATA.view;
    if (programs.has(source)) return programs.get(source);
    const prog = gl.createProgram();
    gl.attachShader(prog, compile(gl.VERTEX_SHADER, VERTEX, m.name));
    gl.attachShader(prog, compile(gl.FRAGMENT_SHADER, source, m.name));
    gl.linkProgram(prog);
    if (!gl.getProgramParameter(prog, gl.LINK_STATUS))
      throw new Error(m.name + ": the shader does not link: " + gl.getProgramInfoLog(prog));
    programs.set(source, prog);
    return prog;
  }

  function makeMaterial(m, index) {
    const prog = program(m);
    const tex = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, tex);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, m.texture.width, m.texture.height, 0,
                  gl.RGBA, gl.FLOAT, fromBase64(m.texture.data));
    for (const p of [gl.TEXTURE_MIN_FILTER, gl.TEXTURE_MAG_FILTER])
      gl.texParameteri(gl.TEXTURE_2D, p, gl.NEAREST);
    const blocks = [];
    const bind = (name, data) => {
      const index = gl.getUniformBlockIndex(prog, name);
      if (index === gl.INVALID_INDEX) return;   // optimised away
      const buf = gl.createBuffer();
      gl.bindBuffer(gl.UNIFORM_BUFFER, buf);
      gl.bufferData(gl.UNIFORM_BUFFER, fromBase64(data), gl.STATIC_DRAW);
      const binding = blocks.length;
      gl.uniformBlockBinding(prog, index, binding);
      blocks.push([binding, buf]);
    };
    m.blocks.forEach((d, b) => bind("NbW" + b, d));
    bind("NbBias", m.bias);
    const loc = {};
    const n = gl.getProgramParameter(prog, gl.ACTIVE_UNIFORMS);
    for (let i = 0; i < n; i++) {
      const name = gl.getActiveUniform(prog, i).name;
      loc[name] = gl.getUniformLocation(prog, name);
    }
    return { info: m, index, prog, tex, blocks, loc };
  }

  let materials;
  try {
    materials = DATA.materials.map(makeMaterial);

  } catch (e) {
    fail(String(e.message || e));
    return;
  }
  const queryTex = gl.createTexture();
  const vao = gl.createVertexArray();

  // ---- state ----------------------------------------------------------------------
  const state = {
    material: 0, shape: "plane", yaw: -90, pitch: 55, distance: 3.2, fov: 40,
    light: normalize([-0.3, 0.45, 0.84]), exposure: 1, tiling: 1,
    lodMode: "footprint", lod: 0, parallax: true, display: "radiance",
  };
  function normalize(v) {
    const n = Math.hypot(v[0], v[1], v[2]);
    return [v[0] / n, v[1] / n, v[2] / n];
  }
  function camera() {
    const y = state.yaw * Math.PI / 180, p = state.pitch * Math.PI / 180, r = state.distance;
    const eye = [r * Math.cos(p) * Math.cos(y), r * Math.cos(p) * Math.sin(y), r * Math.sin(p)];
    const f = normalize(eye.map((x) => -x));
    let right = [f[1], -f[0], 0];           // f x z
    if (Math.hypot(right[0], right[1]) < 1e-6) right = [1, 0, 0];
    right = normalize(right);
    const up = [right[1] * f[2] - right[2] * f[1], right[2] * f[0] - right[0] * f[2],
                right[0] * f[1] - right[1] * f[0]];
    return { eye, f, right, up };
  }

  function setUniforms(mat, mode, width, height) {
    const L = mat.loc, c = camera(), info = mat.info;
    gl.useProgram(mat.prog);
    gl.bindVertexArray(vao);
    gl.activeTexture(gl.TEXTURE0);
    gl.bindTexture(gl.TEXTURE_2D, mat.tex);
    gl.activeTexture(gl.TEXTURE1);
    gl.bindTexture(gl.TEXTURE_2D, queryTex);
    for (const [binding, buf] of mat.blocks) gl.bindBufferBase(gl.UNIFORM_BUFFER, binding, buf);
    const set = (name, fn, ...v) => { if (L[name]) gl[fn](L[name], ...v); };
    set("nb_pyr", "uniform1i", 0);
    set("u_queries", "uniform1i", 1);
    set("u_mode", "uniform1i", mode);
    set("u_size", "uniform2f", width, height);
    set("u_eye", "uniform3fv", c.eye);
    set("u_right", "uniform3fv", c.right);
    set("u_up", "uniform3fv", c.up);
    set("u_forward", "uniform3fv", c.f);
    set("u_tan_half", "uniform1f", Math.tan(state.fov * Math.PI / 360));
    set("u_shape", "uniform1i", state.shape === "sphere" ? 1 : 0);
    set("u_light", "uniform3fv", state.light);
    set("u_gain", "uniform1f", Math.pow(2, state.exposure));
    set("u_tiling", "uniform1f", state.tiling);
    set("u_lod_fixed", "uniform1i", state.lodMode === "fixed" ? 1 : 0);
    set("u_lod", "uniform1f", state.lod);
    set("u_lod_range", "uniform2f", info.lod_range[0], info.lod_range[1]);
    set("u_parallax", "uniform1i", state.parallax ? 1 : 0);
    set("u_resolution", "uniform1i", info.config.resolution);
  }

  const MODES = { display: 0, radiance: 1, query: 2, light: 3, view: 4, offset: 5 };

  function draw() {
    if (gl.isContextLost()) return NaN;
    const t0 = performance.now();
    const mat = materials[state.material];
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.viewport(0, 0, canvas.width, canvas.height);
    setUniforms(mat, state.display === "offset" ? MODES.offset : MODES.display,
                canvas.width, canvas.height);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    const px = new Uint8Array(4);
    gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);   // wait for the frame
    const ms = performance.now() - t0;
    $("stats").textContent = `${canvas.width}×${canvas.height}: ${ms.toFixed(0)} ms per frame; ` +
      `${networksPerPixel(mat)} network evaluations per covered pixel`;
    drawWidget();
    return ms;
  }
  function networksPerPixel(mat) {
    const c = mat.info.config;
    return 1 + (c.parallax && state.parallax ? 1 : 0) + (c.visibility ? 1 : 0);
  }
  let pending = false;
  function redraw() {
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => { pending = false; draw(); syncControls(); });
  }

  // ---- float read-back: evaluate and capture ---------------------------------------
  function needFloat() {
    if (!floatTargets)
      throw new Error("this browser's WebGL2 has no EXT_color_buffer_float: " +
                      "float results cannot be read back");
  }
  function renderFloat(mat, mode, width, height) {
    needFloat();
    const fb = gl.createFramebuffer(), target = gl.createTexture();
    gl.bindTexture(gl.TEXTURE_2D, target);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, width, height, 0, gl.RGBA, gl.FLOAT, null);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
    gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, target, 0);
    if (gl.checkFramebufferStatus(gl.FRAMEBUFFER) !== gl.FRAMEBUFFER_COMPLETE)
      throw new Error("a float render target is not supported here");
    gl.viewport(0, 0, width, height);
    setUniforms(mat, mode, width, height);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    const out = new Float32Array(4 * width * height);
    gl.readPixels(0, 0, width, height, gl.RGBA, gl.FLOAT, out);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    gl.deleteFramebuffer(fb);
    gl.deleteTexture(target);
    return out;
  }
  const ROW = 512, MAX_ROWS = 2048;
  // B (mode 10) or uv' (mode 11) of 9-float queries, per material.
  function runQueries(q, i, mode, keep) {
    if (!(q instanceof Float32Array)) q = new Float32Array(q);
    if (q.length % 9 !== 0) throw new Error(`evaluate: ${q.length} floats is not 9 per query`);
    const mat = materials[i === undefined ? 0 : i];
    if (!mat) throw new Error(`evaluate: no material ${i} (this page has ${materials.length})`);
    const n = q.length / 9, out = new Float32Array(keep * n);
    for (let start = 0; start < n; start += ROW * MAX_ROWS) {
      const count = Math.min(ROW * MAX_ROWS, n - start);
      const w = Math.min(count, ROW), h = Math.ceil(count / w);
      const packed = new Float32Array(12 * w * h);
      for (let k = 0; k < count; k++)
        for (let j = 0; j < 9; j++) packed[12 * k + j] = q[9 * (start + k) + j];
      gl.bindTexture(gl.TEXTURE_2D, queryTex);
      gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, 3 * w, h, 0, gl.RGBA, gl.FLOAT, packed);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.NEAREST);
      gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.NEAREST);
      const res = renderFloat(mat, mode, w, h);
      for (let k = 0; k < count; k++)
        for (let j = 0; j < keep; j++) out[keep * (start + k) + j] = res[4 * k + j];
    }
    return out;
  }
  // One of the view's float images (top row first, 4 floats per pixel).
  function capture(kind, i) {
    const mode = MODES[kind];
    if (mode === undefined || mode === 0) throw new Error(`capture: unknown kind ${kind}`);
    const mat = materials[i === undefined ? state.material : i];
    const w = canvas.width, h = canvas.height;
    const raw = renderFloat(mat, mode, w, h), out = new Float32Array(raw.length);
    for (let y = 0; y < h; y++)
      out.set(raw.subarray(4 * w * (h - 1 - y), 4 * w * (h - y)), 4 * w * y);
    return { width: w, height: h, data: out };
  }

  // ---- controls ----------------------------------------------------------------------
  const widget = $("light");
  function drawWidget() {
    const ctx = widget.getContext("2d"), W = widget.width, R = W / 2 - 6, cx = W / 2;
    ctx.clearRect(0, 0, W, W);
    ctx.fillStyle = "#2a2a2e";
    ctx.beginPath(); ctx.arc(cx, cx, R, 0, 2 * Math.PI); ctx.fill();
    ctx.strokeStyle = "#555"; ctx.beginPath(); ctx.arc(cx, cx, R * Math.cos(Math.PI / 4), 0, 2 * Math.PI); ctx.stroke();
    const c = camera(), v = normalize(c.eye);
    ctx.fillStyle = "#6aa0ff"; ctx.beginPath(); ctx.arc(cx + R * v[0], cx - R * v[1], 3, 0, 2 * Math.PI); ctx.fill();
    const l = state.light;
    ctx.fillStyle = "#ffd25a"; ctx.beginPath(); ctx.arc(cx + R * l[0], cx - R * l[1], 6, 0, 2 * Math.PI); ctx.fill();
  }
  // The widget is the upper hemisphere seen from above: a point of the disc is (x, y).
  function lightFromWidget(ev) {
    const r = widget.getBoundingClientRect(), W = widget.width, R = W / 2 - 6;
    let x = ((ev.clientX - r.left) * W / r.width - W / 2) / R;
    let y = -((ev.clientY - r.top) * W / r.height - W / 2) / R;
    const n = Math.hypot(x, y);
    if (n > 0.999) { x *= 0.999 / n; y *= 0.999 / n; }
    state.light = [x, y, Math.sqrt(Math.max(0, 1 - x * x - y * y))];
    redraw();
  }
  let widgetDrag = false;
  widget.addEventListener("pointerdown", (e) => {
    widgetDrag = true;
    widget.setPointerCapture(e.pointerId);      // the drag goes on outside the widget
    lightFromWidget(e);
  });
  window.addEventListener("pointerup", () => { widgetDrag = false; drag = null; });
  widget.addEventListener("pointermove", (e) => { if (widgetDrag) lightFromWidget(e); });

  // Main view: drag orbits, shift-drag (or the right button) moves the light, wheel zooms.
  let drag = null;
  canvas.addEventListener("contextmenu", (e) => e.preventDefault());
  canvas.addEventListener("pointerdown", (e) => {
    canvas.setPointerCapture(e.pointerId);
    drag = { x: e.clientX, y: e.clientY, light: e.shiftKey || e.button === 2 };
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX; drag.y = e.clientY;
    if (drag.light) {
      let phi = Math.atan2(state.light[1], state.light[0]);
      let theta = Math.acos(Math.min(1, state.light[2]));
      phi -= dx * 0.01; theta = Math.min(Math.max(theta + dy * 0.01, 0), 1.55);
      state.light = [Math.sin(theta) * Math.cos(phi), Math.sin(theta) * Math.sin(phi), Math.cos(theta)];
    } else {
      state.yaw -= dx * 0.4;
      state.pitch = Math.min(Math.max(state.pitch + dy * 0.4, state.shape === "plane" ? 5 : -85), 89);
    }
    redraw();
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    state.distance = Math.min(Math.max(state.distance * Math.exp(e.deltaY * 0.001), 1.2), 40);
    redraw();
  }, { passive: false });

  const select = $("material");
  DATA.materials.forEach((m, i) => {
    const o = document.createElement("option");
    o.value = i; o.textContent = `${i + 1}: ${m.name}`;
    select.appendChild(o);
  });
  const inputs = {
    material: [select, (v) => parseInt(v, 10)], shape: [$("shape"), String],
    exposure: [$("exposure"), parseFloat], tiling: [$("tiling"), parseFloat],
    lodMode: [$("lodmode"), String], lod: [$("lod"), parseFloat],
    display: [$("display"), String],
  };
  for (const [key, [el, parse]] of Object.entries(inputs))
    el.addEventListener("input", () => { state[key] = parse(el.value); redraw(); });
  $("parallax").addEventListener("change", () => { state.parallax = $("parallax").checked; redraw(); });
  window.addEventListener("keydown", (e) => {
    const k = parseInt(e.key, 10);
    if (k >= 1 && k <= materials.length) { state.material = k - 1; redraw(); }
  });
  function syncControls() {
    for (const [key, [el]] of Object.entries(inputs)) if (document.activeElement !== el) el.value = state[key];
    $("parallax").checked = state.parallax;
    const info = materials[state.material].info;
    $("parallax").disabled = !info.config.parallax;
    $("lodvalue").textContent = (state.lodMode === "fixed" ? "level " : "bias ") + state.lod.toFixed(1);
    $("expvalue").textContent = state.exposure.toFixed(1);
    $("tilevalue").textContent = state.tiling.toFixed(0);
    $("summary").textContent = info.summary;
    if (heldout) {
      try { heldout.update(); } catch (e) { $("data-caption").textContent = String(e.message || e); }
    }
  }

  function resize(width, height) {
    canvas.width = width; canvas.height = height;
    canvas.style.width = width + "px"; canvas.style.height = height + "px";
  }

  // ---- held-out images (neubtf view --data) ------------------------------------------
  const heldout = DATA.heldout ? makeHeldout(DATA.heldout) : null;
  function makeHeldout(h) {
    $("data").hidden = false;
    const images = h.images.map((im) => ({ ...im, rgb: null }));
    const W = h.width, H = h.height;
    function nearest() {
      const c = camera(), v = normalize(c.eye), l = state.light;
      let best = 0, bestD = Infinity;
      images.forEach((im, k) => {
        const d = (im.wi[0] - l[0]) ** 2 + (im.wi[1] - l[1]) ** 2 + (im.wi[2] - l[2]) ** 2 +
                  (im.wo[0] - v[0]) ** 2 + (im.wo[1] - v[1]) ** 2 + (im.wo[2] - v[2]) ** 2 +
                  0.01 * (im.lod - (state.lodMode === "fixed" ? state.lod : 0)) ** 2;
        if (d < bestD) { bestD = d; best = k; }
      });
      return best;
    }
    function paint(el, rgb) {
      el.width = W; el.height = H;
      const ctx = el.getContext("2d"), img = ctx.createImageData(W, H), g = Math.pow(2, state.exposure);
      for (let p = 0; p < W * H; p++) {
        const y = H - 1 - Math.floor(p / W), x = p % W;   // row 0 of the data is v = 0: at the bottom
        for (let c = 0; c < 3; c++) {
          let s = Math.min(Math.max(rgb[3 * p + c] * g, 0), 1);
          s = s <= 0.0031308 ? 12.92 * s : 1.055 * Math.pow(s, 1 / 2.4) - 0.055;
          img.data[4 * (y * W + x) + c] = Math.round(255 * s);
        }
        img.data[4 * (y * W + x) + 3] = 255;
      }
      ctx.putImageData(img, 0, 0);
    }
    let shown = -1, shownExposure = null, shownMaterial = -1, lastHeldout = null;
    return {
      nearest,
      last: () => lastHeldout,
      update() {
        const k = nearest();
        if (k === shown && shownExposure === state.exposure && shownMaterial === state.material) return;
        shown = k; shownExposure = state.exposure; shownMaterial = state.material;
        const im = images[k];
        if (!im.rgb) im.rgb = halfToFloat(fromBase64(im.data, Uint16Array));
        const q = new Float32Array(9 * W * H);
        for (let p = 0; p < W * H; p++) {
          const x = p % W, y = Math.floor(p / W);
          q.set([(x + 0.5) / W, (y + 0.5) / H, ...im.wi, ...im.wo, im.lod], 9 * p);
        }
        const net = runQueries(q, state.material, 10, 3);
        paint($("data-image"), im.rgb);
        paint($("data-net"), net);
        lastHeldout = { image: im.index, network: net };
        $("data-caption").textContent = `${h.name}: held-out image ${im.index}: light (${im.wi.map((x) => x.toFixed(2))}),` +
          ` view (${im.wo.map((x) => x.toFixed(2))}), level ${im.lod}; left: data, right: network`;
      },
    };
  }

  // ---- the query interface -----------------------------------------------------------
  const settle = (fn) => new Promise((resolve, reject) => {
    try { resolve(fn()); } catch (e) { reject(e); }
  });
  window.neubtf = {
    error: null,
    ready: Promise.resolve(),
    materials: DATA.materials.map((m) => ({ name: m.name, config: m.config, lod_range: m.lod_range })),
    state,
    /** B(uv, light, view) at lod: 9 floats per query in, 3 floats per query out. */
    evaluate: (q, i) => settle(() => runQueries(q, i, 10, 3)),
    /** uv' (where the decoder is looked up): 2 floats per query. */
    lookupUV: (q, i) => settle(() => runQueries(q, i, 11, 2)),
    capture: (kind, i) => settle(() => capture(kind, i)),
    set: (changes) => {
      Object.assign(state, changes);
      if (changes.light) state.light = normalize(state.light);
      const ms = draw();
      syncControls();
      return ms;
    },
    draw, resize,
    benchmark: (frames) => { draw(); let total = 0; for (let k = 0; k < frames; k++) total += draw(); return total / frames; },
    networksPerPixel: () => networksPerPixel(materials[state.material]),
    /** The held-out image shown (--data): its index, and the network's values there. */
    heldoutShown: () => {
      const h = heldout ? heldout.last() : null;
      return h && { image: h.image, network: toBase64(h.network) };
    },
    toBase64, fromBase64,
  };
  resize(parseInt(canvas.getAttribute("width"), 10), parseInt(canvas.getAttribute("height"), 10));
  draw();
  syncControls();
})();
