// Cube-3 browser viewer: one WebSocket to the bridge (/ws), frames in, view updates out.
// Drag turns the view (horizontally about the view-up axis, a turntable; vertically the
// elevation), the wheel zooms; dataset, mode, preset, colour map and time step are menus,
// filled from what the bridge offers (the server's Describe and ListDatasets, the colour maps
// of cube3.presets). When the connection drops the page says "reconnecting…" and opens it
// again with its current view. window.cube3 exposes the state for tests and curious people.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const img = $("view");
  const params = new URLSearchParams(location.search);
  const dataset = params.get("dataset") || "live";
  const size = parseInt(params.get("size") || "512", 10);
  const num = (key, dflt) => (params.has(key) ? parseFloat(params.get(key)) : dflt);
  const pair = (key) => (params.get(key) ? params.get(key).split(",").map(parseFloat) : null);
  const view = {
    azimuth: num("azimuth", 30), elevation: num("elevation", 20), zoom: num("zoom", 1),
    mode: params.get("mode") || "composite", preset: params.get("preset") || "",  // "": the mode's default
    width: parseInt(params.get("width") || size, 10), height: parseInt(params.get("height") || size, 10),
    window: pair("window"), colormap: params.get("colormap") || "", opacity: pair("opacity"),
  };
  img.width = view.width; img.height = view.height;
  const state = window.cube3 = {
    dataset, frames: 0, lastFrame: null, lastBlob: null, fps: 0, latencyMs: null, steps: [], timeStep: null,
    view, errors: [], status: "connecting", connections: 0, playing: false, playFps: null, screenshots: [],
  };
  const sentAt = new Map();   // update id -> time sent; its ack gives the generation
  const genSent = new Map();  // generation -> time sent
  let nextId = 1, pendingHeader = null, frameTimes = [], lastUrl = null, dirty = false;
  let ws = null, retryMs = 500, resendTime = false;

  // The token goes in the WebSocket subprotocol, not the URL (URLs land in logs and history):
  // it is taken out of the address bar and kept for this tab (sessionStorage) for reloads.
  const token = params.get("token") || sessionStorage.getItem("cube3-token");
  if (params.has("token")) {
    sessionStorage.setItem("cube3-token", params.get("token"));
    params.delete("token");
    history.replaceState(null, "", `${location.pathname}?${params.toString()}`);
  }
  const auth = token ? { headers: { Authorization: `Bearer ${token}` } } : {};

  function setStatus(text, status) {
    $("status").textContent = text;
    if (status) state.status = status;
  }

  // The query of /ws and /frame: the page's URL parameters (encoding, fps, ...) with the view as
  // it is now, so a reconnect or a screenshot starts from what is on screen. The bridge checks them.
  function viewQuery(extra) {
    const q = new URLSearchParams(params);
    q.set("dataset", dataset);
    for (const key of ["azimuth", "elevation", "zoom", "width", "height", "mode", "preset", "colormap"]) {
      if (state.view[key] !== "" && state.view[key] !== null) q.set(key, state.view[key]); else q.delete(key);
    }
    for (const key of ["window", "opacity"]) {
      if (state.view[key]) q.set(key, state.view[key].join(",")); else q.delete(key);
    }
    for (const [k, v] of Object.entries(extra || {})) q.set(k, v);
    return q.toString();
  }

  function connect() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    ws = new WebSocket(`${proto}//${location.host}/ws?${viewQuery()}`, token ? ["cube3", `bearer.${token}`] : ["cube3"]);
    ws.binaryType = "blob";
    ws.onopen = () => {
      state.connections += 1; retryMs = 500;
      resendTime = state.connections > 1;
      setStatus(state.connections > 1 ? "reconnected: waiting for data" : "waiting for data", "waiting for data");
    };
    ws.onclose = () => {
      if (!state.frames && !state.connections) {
        setStatus("cannot connect (a server with a token needs ?token=TOKEN in the URL); retrying…", "reconnecting");
      } else {
        setStatus("reconnecting… (the viewer's connection closed)", "reconnecting");
      }
      setTimeout(connect, retryMs);
      retryMs = Math.min(5000, retryMs * 2);
    };
    ws.onmessage = (ev) => {
      if (typeof ev.data !== "string") showFrame(ev.data); else onMessage(JSON.parse(ev.data));
    };
  }

  function send(msg) {
    if (!ws || ws.readyState !== WebSocket.OPEN) return;
    msg.id = nextId++;
    sentAt.set(msg.id, performance.now());
    ws.send(JSON.stringify(msg));
  }
  function sendView() { dirty = true; }
  function flush() {   // at most one view update per animation frame
    if (dirty) { dirty = false; send(Object.assign({ type: "view" }, state.view)); }
    requestAnimationFrame(flush);
  }
  requestAnimationFrame(flush);

  function fillSelect(sel, values, current, titles, labels) {
    sel.innerHTML = "";
    for (const v of values) {
      const o = document.createElement("option");
      o.value = v; o.textContent = (labels && labels[v]) || v; if (v === current) o.selected = true;
      if (titles && titles[v]) o.title = titles[v];
      sel.appendChild(o);
    }
  }

  // Orientation marker: the world axes as the server's camera sees them (the bridge sends where
  // x, y and z point on the screen with each view it applies). Patient data (world space RAS)
  // get anatomical labels at both ends: R/L, A/P, S/I.
  const AXIS_LABELS = { "": [["x", ""], ["y", ""], ["z", ""]], RAS: [["R", "L"], ["A", "P"], ["S", "I"]] };
  function drawAxes(axes) {
    const c = $("axes"), g = c.getContext("2d"), r = c.width / 2 - 12, mid = c.width / 2;
    const labels = AXIS_LABELS[state.patientFrame] || AXIS_LABELS[""];
    const colours = ["#e55", "#5d5", "#58f"];
    g.clearRect(0, 0, c.width, c.height);
    g.font = "11px system-ui, sans-serif";
    for (let i = 0; i < 3; i++) {
      for (const sign of [1, -1]) {
        const name = labels[i][sign > 0 ? 0 : 1];
        if (!name) continue;
        const dx = sign * axes[i][0], dy = sign * axes[i][1], x = mid + dx * r, y = mid - dy * r;
        g.strokeStyle = g.fillStyle = colours[i];
        g.lineWidth = sign > 0 ? 2 : 1;
        g.beginPath(); g.moveTo(mid, mid); g.lineTo(x, y); g.stroke();
        g.fillText(name, x + (dx >= 0 ? 2 : -9), y + (dy >= 0 ? -2 : 10));
      }
    }
    state.axes = axes; state.axisLabels = labels;
    c.title = state.patientFrame === "RAS"
      ? "orientation: patient Right/Left (red), Anterior/Posterior (green), Superior/Inferior (blue)"
      : "orientation: the world's x (red), y (green), z (blue) axes";
  }

  function onVocabulary(msg) {
    state.vocabulary = msg;
    if (!state.view.preset) state.view.preset = msg.mode_presets[state.view.mode] || msg.presets[0].name;
    fillSelect($("mode"), msg.modes, state.view.mode);
    const titles = Object.fromEntries(msg.presets.map((p) => [p.name, `${p.description} (for ${p.mode})`]));
    fillSelect($("preset"), msg.presets.map((p) => p.name), state.view.preset, titles);
    fillSelect($("colormap"), [""].concat(msg.colormaps), state.view.colormap, null, { "": "preset's own" });
    showOpacity();
  }

  function onInfo(msg) {
    state.patientFrame = msg.patient_frame || "";
    if (msg.axes) drawAxes(msg.axes);
    state.steps = msg.steps; state.info = msg;
    if (state.frames === 0) setStatus(msg.time_series && !msg.steps.length ? "waiting for the first step" : "");
    const t = $("time");
    t.max = Math.max(0, msg.steps.length - 1);
    t.disabled = msg.steps.length < 2;
    $("play").disabled = msg.steps.length < 2;
    if ($("live").checked) t.value = t.max;
    $("dataset").textContent = `${msg.dataset} ${msg.dims.join("×")}` + (msg.time_series ? ` · ${msg.steps.length} steps` : "");
    if ($("lo").value === "" && $("hi").value === "") { $("lo").placeholder = msg.range[0]; $("hi").placeholder = msg.range[1]; }
    if (resendTime) { resendTime = false; sendTime(); }   // a new connection: the time the page shows
  }

  function onMessage(msg) {
    if (msg.type === "vocabulary") {
      onVocabulary(msg);
    } else if (msg.type === "datasets") {
      state.datasets = msg.datasets;
      const names = msg.datasets.map((d) => d.name);
      fillSelect($("datasets"), names.includes(dataset) ? names : [""].concat(names), dataset);
    } else if (msg.type === "info") {
      onInfo(msg);
    } else if (msg.type === "frame") {
      pendingHeader = msg;
    } else if (msg.type === "ack") {
      if (msg.axes) drawAxes(msg.axes);
      if (msg.fps) { state.playFps = msg.fps; $("play").title = `${msg.fps.toFixed(1)} steps/s (${msg.fps_source})`; }
      if (sentAt.has(msg.id)) { genSent.set(msg.generation, sentAt.get(msg.id)); sentAt.delete(msg.id); }
    } else if (msg.type === "status") {
      if (msg.missing) state.missing = msg.text;
      setStatus(msg.text, msg.reconnecting ? "reconnecting" : null);
    } else if (msg.type === "error") {
      state.errors.push(msg.text); setStatus(msg.text);
    }
  }

  function showFrame(blob) {
    const h = pendingHeader; pendingHeader = null;
    if (!h) return;
    const now = performance.now();
    if (lastUrl) URL.revokeObjectURL(lastUrl);
    const typed = new Blob([blob], { type: h.format === "png" ? "image/png" : "image/jpeg" });
    lastUrl = URL.createObjectURL(typed);
    img.src = lastUrl;
    state.frames += 1; state.lastFrame = h; state.lastBlob = typed; state.timeStep = h.time_step;
    if (state.status !== "streaming") setStatus("", "streaming");
    frameTimes.push(now);
    while (frameTimes.length && now - frameTimes[0] > 2000) frameTimes.shift();
    state.fps = frameTimes.length > 1 ? (frameTimes.length - 1) * 1000 / (now - frameTimes[0]) : 0;
    if (genSent.has(h.generation)) {            // latency: update sent -> its first frame shown
      state.latencyMs = now - genSent.get(h.generation);
      for (const g of genSent.keys()) if (g <= h.generation) genSent.delete(g);
    }
    $("stats").textContent = `fps ${state.fps.toFixed(1)} · latency ${state.latencyMs === null ? "-" : state.latencyMs.toFixed(0)} ms` +
      ` · render ${h.render_ms.toFixed(0)} ms · ${h.width}×${h.height} · ${levelText(h.level, h.interactive)}`;
    $("step").textContent = h.time_step >= 0 ? `step ${h.time_step}` : "static";
    if (($("live").checked || state.playing) && state.steps.length) $("time").value = Math.max(0, state.steps.indexOf(h.time_step));
  }

  // The frame's level, as the server chose it to hold the target frame rate while dragging:
  // "interactive 0.59× · samples ×2 · q60", then "full" and "supersampled" when the view stops.
  function levelText(level, interactive) {
    if (!level || !level.stage) return interactive ? "interactive" : "full";
    if (level.stage !== "interactive") return level.stage;
    const parts = [`interactive ${level.image_scale.toFixed(2)}×`];
    if (level.mesh_proxy) parts.push("mesh on a grid");  // a large mesh steers on its level of detail
    if (level.sample_distance_scale > 1) parts.push(`samples ×${level.sample_distance_scale.toFixed(1)}`);
    if (level.quality) parts.push(`q${level.quality}`);
    return parts.join(" · ");
  }

  // Time: follow the live step, stay on the slider's step, or play the recorded steps (at the
  // series' rate, which the bridge picks and says in its ack).
  function sliderStep() { return state.steps[parseInt($("time").value, 10)]; }
  function setPlaying(on) { state.playing = on; $("play").textContent = on ? "pause" : "play"; }
  function sendTime() {
    if (state.playing) send({ type: "time", play: true, step: sliderStep() });
    else if ($("live").checked) send({ type: "time", live: true });
    else if (sliderStep() !== undefined) send({ type: "time", step: sliderStep() });
  }

  // drag: horizontally the turntable (azimuth, about the view-up axis), vertically the elevation
  let drag = null;
  img.addEventListener("pointerdown", (e) => { drag = { x: e.clientX, y: e.clientY }; img.setPointerCapture(e.pointerId); e.preventDefault(); });
  img.addEventListener("pointermove", (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag = { x: e.clientX, y: e.clientY };
    state.view.azimuth -= dx * 0.5;
    state.view.elevation = Math.max(-89, Math.min(89, state.view.elevation + dy * 0.5));
    sendView();
  });
  const endDrag = () => { drag = null; };
  img.addEventListener("pointerup", endDrag);
  img.addEventListener("pointercancel", endDrag);
  // scroll to zoom
  img.addEventListener("wheel", (e) => {
    e.preventDefault();
    state.view.zoom = Math.max(0.05, Math.min(50, state.view.zoom * Math.exp(-e.deltaY * 0.001)));
    sendView();
  }, { passive: false });
  $("mode").addEventListener("change", (e) => {   // a new mode takes its default preset, as the CLI does
    state.view.mode = e.target.value;
    state.view.preset = state.vocabulary.mode_presets[state.view.mode] || state.view.preset;
    $("preset").value = state.view.preset; showOpacity(); sendView();
  });
  $("datasets").addEventListener("change", (e) => {   // another dataset: the same page, its name in the URL
    if (!e.target.value) return;
    const next = new URLSearchParams(viewQuery()); next.set("dataset", e.target.value);
    location.search = next.toString();
  });
  $("preset").addEventListener("change", (e) => { state.view.preset = e.target.value; sendView(); });

  // Two numbers, both set (lo < hi, in [lo, hi] bounds given) or both empty (null: the default).
  function numbers(a, b, lo, hi) {
    const x = parseFloat($(a).value), y = parseFloat($(b).value);
    if ($(a).value === "" && $(b).value === "") return null;
    const inside = (v) => Number.isFinite(v) && (lo === undefined || (v >= lo && v <= hi));
    return inside(x) && inside(y) ? [x, y] : undefined;
  }
  // Window / level: the range the preset (or colour map) maps; empty: the preset's own.
  function sendWindow() {
    const w = numbers("lo", "hi");
    if (w === undefined || (w && !(w[1] > w[0]))) { setStatus("window: two numbers, low < high (or both empty)"); return; }
    state.view.window = w; sendView();
  }
  $("lo").addEventListener("change", sendWindow);
  $("hi").addEventListener("change", sendWindow);
  $("window-reset").addEventListener("click", () => { $("lo").value = $("hi").value = ""; state.view.window = null; sendView(); });
  // Colour map over the window, and its opacity ramp (at the window's low and high ends).
  function showOpacity() {
    const on = !!state.view.colormap, d = state.vocabulary && state.vocabulary.default_opacity[state.view.mode];
    for (const id of ["op-lo", "op-hi"]) $(id).disabled = !on;
    if (d) { $("op-lo").placeholder = d[0]; $("op-hi").placeholder = d[1]; }
    if (state.view.opacity) { $("op-lo").value = state.view.opacity[0]; $("op-hi").value = state.view.opacity[1]; }
  }
  $("colormap").addEventListener("change", (e) => { state.view.colormap = e.target.value; showOpacity(); sendView(); });
  function sendOpacity() {
    const o = numbers("op-lo", "op-hi", 0, 1);
    if (o === undefined) { setStatus("opacity: two numbers in [0, 1] (or both empty)"); return; }
    state.view.opacity = o; sendView();
  }
  $("op-lo").addEventListener("change", sendOpacity);
  $("op-hi").addEventListener("change", sendOpacity);

  $("time").addEventListener("input", () => {
    $("live").checked = false; setPlaying(false);
    if (sliderStep() !== undefined) send({ type: "time", step: sliderStep() });
  });
  $("live").addEventListener("change", (e) => { if (e.target.checked) { setPlaying(false); sendTime(); } });
  $("play").addEventListener("click", () => {
    if (state.playing) { setPlaying(false); send({ type: "time", pause: true }); return; }
    $("live").checked = false; setPlaying(true); sendTime();
  });

  // Screenshot: the full-size, full-quality still of the view on screen as a PNG (one /frame
  // fetch, not the stream's interactive JPEG), downloaded.
  $("screenshot").addEventListener("click", async () => {
    const extra = { encoding: "png" };
    if (!$("live").checked && state.timeStep !== null && state.timeStep >= 0) extra.step = state.timeStep;
    setStatus("screenshot…");
    try {
      const r = await fetch(`/frame?${viewQuery(extra)}`, auth);
      if (!r.ok) throw new Error(`${r.status}: ${await r.text()}`);
      const blob = await r.blob();
      const a = document.createElement("a");
      a.href = URL.createObjectURL(blob);
      a.download = `${dataset}_az${Math.round(state.view.azimuth)}_el${Math.round(state.view.elevation)}` +
        (extra.step !== undefined ? `_step${extra.step}` : "") + ".png";
      document.body.appendChild(a); a.click(); a.remove();
      setTimeout(() => URL.revokeObjectURL(a.href), 5000);
      state.screenshots.push({ name: a.download, bytes: blob.size });
      setStatus(`saved ${a.download}`);
    } catch (err) {
      state.errors.push(`screenshot: ${err.message}`); setStatus(`screenshot failed: ${err.message}`);
    }
  });

  // The first view as one HTTP fetch, shown until the stream's first frame: a headless browser
  // with a virtual clock (--virtual-time-budget) waits for a fetch, not for a WebSocket.
  fetch(`/frame?${viewQuery()}`, auth)
    .then((r) => (r.ok ? r.blob() : null))
    .then((b) => { if (b && state.frames === 0 && !img.src) { img.src = URL.createObjectURL(b); state.firstFrame = true; } })
    .catch(() => {});
  $("dataset").textContent = dataset;
  connect();
})();
