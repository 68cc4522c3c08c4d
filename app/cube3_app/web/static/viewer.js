// Cube-3 browser viewer: one WebSocket to the bridge (/ws), frames in, view updates out.
// Drag orbits (azimuth / elevation), the wheel zooms; dataset, mode, preset and time step are
// menus, filled from what the server offers (its Describe and ListDatasets, via the bridge).
// window.cube3 exposes the state for tests and curious people.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const img = $("view");
  const params = new URLSearchParams(location.search);
  const dataset = params.get("dataset") || "live";
  const size = parseInt(params.get("size") || "512", 10);
  const num = (key, dflt) => (params.has(key) ? parseFloat(params.get(key)) : dflt);
  const view = {
    azimuth: num("azimuth", 30), elevation: num("elevation", 20), zoom: num("zoom", 1),
    mode: params.get("mode") || "composite", preset: params.get("preset") || "",  // "": the mode's default
    width: parseInt(params.get("width") || size, 10), height: parseInt(params.get("height") || size, 10),
  };
  img.width = view.width; img.height = view.height;
  const state = window.cube3 = {
    dataset, frames: 0, lastFrame: null, lastBlob: null, fps: 0, latencyMs: null, steps: [], timeStep: null,
    view, errors: [], status: "connecting",
  };
  const sentAt = new Map();   // update id -> time sent; its ack gives the generation
  const genSent = new Map();  // generation -> time sent
  let nextId = 1, pendingHeader = null, frameTimes = [], lastUrl = null, dirty = false;

  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  // The page's URL parameters (dataset, size, width, height, azimuth, elevation, zoom, mode, preset,
  // encoding, token) go to the bridge as they are: it checks them and starts the view from them.
  const wsParams = new URLSearchParams(params);
  wsParams.set("dataset", dataset);
  // The token goes in the WebSocket subprotocol, not the URL (URLs land in logs and history):
  // it is taken out of the address bar and kept for this tab (sessionStorage) for reloads.
  const token = wsParams.get("token") || sessionStorage.getItem("cube3-token");
  wsParams.delete("token");
  if (params.has("token")) {
    sessionStorage.setItem("cube3-token", params.get("token"));
    const shown = new URLSearchParams(params); shown.delete("token");
    history.replaceState(null, "", `${location.pathname}?${shown.toString()}`);
  }
  const ws = new WebSocket(`${proto}//${location.host}/ws?${wsParams.toString()}`,
    token ? ["cube3", `bearer.${token}`] : ["cube3"]);
  // The first view as one HTTP fetch, shown until the stream's first frame: a headless browser
  // with a virtual clock (--virtual-time-budget) waits for a fetch, not for a WebSocket.
  fetch(`/frame?${wsParams.toString()}`, token ? { headers: { Authorization: `Bearer ${token}` } } : {})
    .then((r) => (r.ok ? r.blob() : null))
    .then((b) => { if (b && state.frames === 0 && !img.src) { img.src = URL.createObjectURL(b); state.firstFrame = true; } })
    .catch(() => {});
  ws.binaryType = "blob";
  $("dataset").textContent = dataset;

  function send(msg) {
    if (ws.readyState !== WebSocket.OPEN) return;
    msg.id = nextId++;
    sentAt.set(msg.id, performance.now());
    ws.send(JSON.stringify(msg));
  }
  function sendView() { dirty = true; }
  function flush() {   // at most one camera update per animation frame
    if (dirty) { dirty = false; send(Object.assign({ type: "view" }, state.view)); }
    requestAnimationFrame(flush);
  }
  requestAnimationFrame(flush);

  function fillSelect(sel, values, current, titles) {
    sel.innerHTML = "";
    for (const v of values) {
      const o = document.createElement("option");
      o.value = o.textContent = v; if (v === current) o.selected = true;
      if (titles && titles[v]) o.title = titles[v];
      sel.appendChild(o);
    }
  }

  // Orientation marker: the world axes as the server's camera sees them (the bridge sends where
  // x, y and z point on the screen with each view it applies).
  function drawAxes(axes) {
    const c = $("axes"), g = c.getContext("2d"), r = c.width / 2 - 12;
    g.clearRect(0, 0, c.width, c.height);
    const names = ["x", "y", "z"], colours = ["#e55", "#5d5", "#58f"];
    g.lineWidth = 2; g.font = "11px system-ui, sans-serif";
    for (let i = 0; i < 3; i++) {
      const [dx, dy] = axes[i], x = c.width / 2 + dx * r, y = c.height / 2 - dy * r;
      g.strokeStyle = g.fillStyle = colours[i];
      g.beginPath(); g.moveTo(c.width / 2, c.height / 2); g.lineTo(x, y); g.stroke();
      g.fillText(names[i], x + (dx >= 0 ? 2 : -9), y + (dy >= 0 ? -2 : 10));
    }
    state.axes = axes;
  }

  ws.onopen = () => { state.status = "waiting for data"; $("status").textContent = state.status; };
  ws.onclose = (ev) => {
    state.status = "disconnected";
    $("status").textContent = state.frames ? "disconnected" : "cannot connect (a server with a token needs ?token=TOKEN in the URL)";
  };
  ws.onmessage = (ev) => {
    if (typeof ev.data !== "string") { showFrame(ev.data); return; }
    const msg = JSON.parse(ev.data);
    if (msg.type === "vocabulary") {
      state.vocabulary = msg;
      if (!state.view.preset) state.view.preset = msg.mode_presets[state.view.mode] || msg.presets[0].name;
      fillSelect($("mode"), msg.modes, state.view.mode);
      const titles = Object.fromEntries(msg.presets.map((p) => [p.name, `${p.description} (for ${p.mode})`]));
      fillSelect($("preset"), msg.presets.map((p) => p.name), state.view.preset, titles);
    } else if (msg.type === "datasets") {
      state.datasets = msg.datasets;
      const names = msg.datasets.map((d) => d.name);
      fillSelect($("datasets"), names.includes(dataset) ? names : [""].concat(names), dataset);
    } else if (msg.type === "info") {
      if (msg.axes) drawAxes(msg.axes);
      state.steps = msg.steps;
      if (state.frames === 0) $("status").textContent = msg.time_series && !msg.steps.length ? "waiting for the first step" : "";
      const t = $("time");
      t.max = Math.max(0, msg.steps.length - 1);
      t.disabled = msg.steps.length < 2;
      if ($("live").checked) t.value = t.max;
      $("dataset").textContent = `${msg.dataset} ${msg.dims.join("×")}` + (msg.time_series ? ` · ${msg.steps.length} steps` : "");
      if ($("lo").value === "" && $("hi").value === "") { $("lo").placeholder = msg.range[0]; $("hi").placeholder = msg.range[1]; }
    } else if (msg.type === "frame") {
      pendingHeader = msg;
    } else if (msg.type === "ack") {
      if (msg.axes) drawAxes(msg.axes);
      if (sentAt.has(msg.id)) { genSent.set(msg.generation, sentAt.get(msg.id)); sentAt.delete(msg.id); }
    } else if (msg.type === "status") {
      $("status").textContent = msg.text;
    } else if (msg.type === "error") {
      state.errors.push(msg.text); $("status").textContent = msg.text;
    }
  };

  function showFrame(blob) {
    const h = pendingHeader; pendingHeader = null;
    if (!h) return;
    const now = performance.now();
    if (lastUrl) URL.revokeObjectURL(lastUrl);
    const typed = new Blob([blob], { type: h.format === "png" ? "image/png" : "image/jpeg" });
    lastUrl = URL.createObjectURL(typed);
    img.src = lastUrl;
    state.frames += 1; state.lastFrame = h; state.lastBlob = typed; state.timeStep = h.time_step;
    state.status = "streaming"; $("status").textContent = "";
    frameTimes.push(now);
    while (frameTimes.length && now - frameTimes[0] > 2000) frameTimes.shift();
    state.fps = frameTimes.length > 1 ? (frameTimes.length - 1) * 1000 / (now - frameTimes[0]) : 0;
    if (genSent.has(h.generation)) {            // latency: update sent -> its first frame shown
      state.latencyMs = now - genSent.get(h.generation);
      for (const g of genSent.keys()) if (g <= h.generation) genSent.delete(g);
    }
    $("stats").textContent = `fps ${state.fps.toFixed(1)} · latency ${state.latencyMs === null ? "-" : state.latencyMs.toFixed(0)} ms` +
      ` · render ${h.render_ms.toFixed(0)} ms · ${h.width}×${h.height}${h.interactive ? " (interactive)" : ""}`;
    $("step").textContent = h.time_step >= 0 ? `step ${h.time_step}` : "static";
    if ($("live").checked && state.steps.length) $("time").value = Math.max(0, state.steps.indexOf(h.time_step));
  }

  // drag to orbit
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
  $("mode").addEventListener("change", (e) => { state.view.mode = e.target.value; sendView(); });
  $("datasets").addEventListener("change", (e) => {   // another dataset: the same page, its name in the URL
    if (!e.target.value) return;
    const next = new URLSearchParams(params); next.set("dataset", e.target.value);
    location.search = next.toString();
  });
  $("preset").addEventListener("change", (e) => { state.view.preset = e.target.value; sendView(); });
  // Window / level: the range the preset maps; both ends set, lo < hi, or the preset's own.
  function sendWindow() {
    const lo = parseFloat($("lo").value), hi = parseFloat($("hi").value);
    if (Number.isFinite(lo) && Number.isFinite(hi) && hi > lo) { state.view.window = [lo, hi]; sendView(); }
  }
  $("lo").addEventListener("change", sendWindow);
  $("hi").addEventListener("change", sendWindow);
  $("window-reset").addEventListener("click", () => { $("lo").value = $("hi").value = ""; state.view.window = null; sendView(); });
  $("time").addEventListener("input", (e) => {
    $("live").checked = false;
    const step = state.steps[parseInt(e.target.value, 10)];
    if (step !== undefined) send({ type: "time", step });
  });
  // Save: the frame on screen, as the server encoded it (with ?encoding=png, lossless).
  $("save").addEventListener("click", () => {
    if (!state.lastBlob) return;
    const a = document.createElement("a");
    const h = state.lastFrame;
    a.href = URL.createObjectURL(state.lastBlob);
    a.download = `${dataset}_step${Math.max(0, h.time_step)}_${h.sequence}.${h.format === "png" ? "png" : "jpg"}`;
    document.body.appendChild(a); a.click(); a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 1000);
  });
  $("live").addEventListener("change", (e) => { if (e.target.checked) send({ type: "time", live: true }); });
})();
