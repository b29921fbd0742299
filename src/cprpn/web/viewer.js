// cprpn viewer: pick a map, click start and goal, see the planner's region, probability and path.
// Plain JavaScript and a canvas; everything comes from this service's own API (no other hosts).
"use strict";

(function () {
  const MAX_CANVAS_PX = 720;          // longest canvas side; small maps are scaled up
  const OTHER_COLOURS = ["#8e44ad", "#e67e22", "#2c3e50", "#16a085", "#c0392b", "#7f8c8d"];
  const $ = (id) => document.getElementById(id);
  const canvas = $("map-canvas");
  const ctx = canvas.getContext("2d");

  const state = {
    maps: [], map: null, mapImage: null, scale: 1,
    start: null, goal: null,           // [x, y] pixel centres (x = column, y = row)
    results: {},                       // planner name -> last report for this map and query
    layers: { prob: null, region: null },
    planners: [], defaults: {}, busy: false, runs: 0,
  };

  function setState(s) { document.body.dataset.state = s; }

  function status(text, kind) {
    const el = $("status");
    el.textContent = text;
    el.className = kind || "";
  }

  async function api(path, options) {
    const resp = await fetch(path, options);
    let body = null;
    const type = resp.headers.get("content-type") || "";
    if (type.includes("application/json")) body = await resp.json();
    if (!resp.ok) {
      const msg = body && body.error ? body.error : resp.status + " " + resp.statusText;
      const retry = resp.headers.get("retry-after");
      throw new Error(msg + (retry ? " (retry after " + retry + " s)" : ""));
    }
    return body;
  }

  function loadImage(src) {
    return new Promise((resolve, reject) => {
      const img = new Image();
      img.onload = () => resolve(img);
      img.onerror = () => reject(new Error("cannot load image " + src.slice(0, 60)));
      img.src = src;
    });
  }

  // An offscreen W x H canvas made from a grey PNG by a per-pixel colour function.
  async function layerFromPng(b64, colour) {
    const img = await loadImage("data:image/png;base64," + b64);
    const w = img.naturalWidth, h = img.naturalHeight;
    const off = document.createElement("canvas");
    off.width = w; off.height = h;
    const octx = off.getContext("2d");
    octx.drawImage(img, 0, 0);
    const src = octx.getImageData(0, 0, w, h);
    const out = octx.createImageData(w, h);
    colour(src.data, out.data, w, h);
    octx.putImageData(out, 0, 0);
    return off;
  }

  function probColour(src, dst) {
    for (let i = 0; i < src.length; i += 4) {
      const p = src[i] / 255;
      dst[i] = 255; dst[i + 1] = 120; dst[i + 2] = 0; dst[i + 3] = Math.round(150 * p);
    }
  }

  function regionColour(src, dst, w, h) {
    const inside = (x, y) => x >= 0 && y >= 0 && x < w && y < h && src[4 * (y * w + x)] > 127;
    for (let y = 0; y < h; y++) {
      for (let x = 0; x < w; x++) {
        if (!inside(x, y)) continue;
        const i = 4 * (y * w + x);
        const edge = !inside(x - 1, y) || !inside(x + 1, y) || !inside(x, y - 1) || !inside(x, y + 1);
        dst[i] = 0; dst[i + 1] = 160; dst[i + 2] = 176; dst[i + 3] = edge ? 255 : 35;
      }
    }
  }

  // ------------------------------------------------------------------ drawing
  function toCanvas(p) { return [(p[0] + 0.5) * state.scale, (p[1] + 0.5) * state.scale]; }

  function drawPath(path, colour, width, dashed) {
    if (!path || path.length < 2) return;
    ctx.save();
    ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.lineJoin = "round"; ctx.lineCap = "round";
    if (dashed) ctx.setLineDash([6, 4]);
    ctx.beginPath();
    path.forEach((p, i) => { const [x, y] = toCanvas(p); if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y); });
    ctx.stroke();
    ctx.restore();
  }

  function drawPoint(p, colour) {
    if (!p) return;
    const [x, y] = toCanvas(p);
    ctx.save();
    ctx.fillStyle = colour; ctx.strokeStyle = "#fff"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(x, y, Math.max(5, state.scale * 0.8), 0, 2 * Math.PI);
    ctx.fill(); ctx.stroke();
    ctx.restore();
  }

  function draw() {
    ctx.imageSmoothingEnabled = false;
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    if (state.mapImage) ctx.drawImage(state.mapImage, 0, 0, canvas.width, canvas.height);
    if ($("show-prob").checked && state.layers.prob) ctx.drawImage(state.layers.prob, 0, 0, canvas.width, canvas.height);
    if ($("show-region").checked && state.layers.region) ctx.drawImage(state.layers.region, 0, 0, canvas.width, canvas.height);
    const current = $("planner-select").value;
    const width = Math.max(2.5, state.scale * 0.5);
    if ($("show-others").checked) {
      Object.keys(state.results).filter((n) => n !== current).forEach((name, i) => {
        drawPath(state.results[name].path_px, OTHER_COLOURS[i % OTHER_COLOURS.length], width * 0.7, true);
      });
    }
    const mine = state.results[current];
    drawPath(mine ? mine.path_px : null, "#1565c0", width, false);
    canvas.dataset.pathPoints = mine && mine.path_px ? String(mine.path_px.length) : "0";
    drawPoint(state.start, "#19a34a");
    drawPoint(state.goal, "#d93025");
  }

  // ------------------------------------------------------------------ panels
  function metres(p) {
    const m = state.map;
    const x = m.origin_m[0] + (p[0] + 0.5) * m.resolution_m;
    const y = m.origin_m[1] + (m.height - p[1] - 0.5) * m.resolution_m;
    return "(" + x.toFixed(2) + ", " + y.toFixed(2) + ") m";
  }

  function showPoints() {
    const part = (name, p) => p ? name + " px (" + p[0] + ", " + p[1] + ") = " + metres(p) : "";
    $("points").textContent = [part("start", state.start), part("goal", state.goal)].filter(Boolean).join("; ");
    $("hint").textContent = !state.start ? "Click the map: first the start, then the goal."
      : !state.goal ? "Now click the goal." : "Click again to choose a new start.";
  }

  function showTimings(report) {
    const body = $("timings").tBodies[0];
    body.textContent = "";
    if (!report) return;
    const t = report.timings_s || {};
    const total = t.total || Math.max(...Object.values(t), 1e-9);
    Object.entries(t).forEach(([stage, s]) => {
      const tr = body.insertRow();
      tr.insertCell().textContent = stage;
      const ms = tr.insertCell(); ms.className = "num"; ms.textContent = (s * 1000).toFixed(1) + " ms";
      const bar = document.createElement("span"); bar.className = "bar";
      bar.style.width = Math.round(100 * Math.min(1, s / total)) + "px";
      tr.insertCell().appendChild(bar);
    });
  }

  function addRun(report) {
    const body = $("history").tBodies[0];
    const tr = body.insertRow(0);
    const cells = [report.planner, report.status,
      report.length_m != null ? report.length_m.toFixed(3) : "–",
      ((report.timings_s || {}).total * 1000).toFixed(1),
      report.region_px != null ? String(report.region_px) : "–",
      report.rung != null ? String(report.rung) : "–"];
    cells.forEach((c, i) => { const td = tr.insertCell(); td.textContent = c; if (i >= 2) td.className = "num"; });
    while (body.rows.length > 12) body.deleteRow(-1);
  }

  async function showLayers(report) {
    state.layers = { prob: null, region: null };
    if (report && report.probability) state.layers.prob = await layerFromPng(report.probability.png, probColour);
    if (report && report.region) state.layers.region = await layerFromPng(report.region.png, regionColour);
  }

  // ------------------------------------------------------------------ actions
  async function plan() {
    if (!state.map || !state.start || !state.goal) return;
    const planner = $("planner-select").value;
    const body = {
      map_id: state.map.id, start: state.start, goal: state.goal, units: "px", planner: planner,
      robot_radius_m: parseFloat($("radius").value), time_limit: parseFloat($("time-limit").value),
    };
    if (!isFinite(body.robot_radius_m)) delete body.robot_radius_m;
    if (!isFinite(body.time_limit)) delete body.time_limit;
    setState("planning");
    status("planning with " + planner + " ...");
    const query = [state.map.id, state.start, state.goal].join("|");
    try {
      const report = await api("/v1/plan", {
        method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
      });
      if (query !== [state.map.id, state.start, state.goal].join("|")) return;  // superseded
      state.results[planner] = report;
      state.runs += 1;
      await showLayers(report);
      showTimings(report);
      addRun(report);
      const len = report.length_m != null ? ", " + report.length_m.toFixed(2) + " m" : "";
      const why = report.info && report.info.reason ? " (" + report.info.reason + ")" : "";
      status(planner + ": " + report.status + len + why, report.success ? "ok" : "error");
      setState(report.success ? "done" : "no-path");
    } catch (err) {
      status(err.message, "error");
      setState("error");
    }
    draw();
  }

  function onClick(ev) {
    if (!state.map) return;
    const rect = canvas.getBoundingClientRect();
    const cx = (ev.clientX - rect.left) * canvas.width / rect.width;
    const cy = (ev.clientY - rect.top) * canvas.height / rect.height;
    const p = [Math.min(state.map.width - 1, Math.max(0, Math.floor(cx / state.scale))),
               Math.min(state.map.height - 1, Math.max(0, Math.floor(cy / state.scale)))];
    if (!state.start || state.goal) {
      state.start = p; state.goal = null; state.results = {};
      state.layers = { prob: null, region: null };
      showTimings(null);
      status("");
      setState("ready");
    } else {
      state.goal = p;
    }
    showPoints();
    draw();
    if (state.goal) plan();
  }

  async function selectMap(id) {
    const m = state.maps.find((x) => x.id === id);
    if (!m) return;
    setState("loading");
    state.map = m; state.start = state.goal = null; state.results = {};
    state.layers = { prob: null, region: null };
    $("map-select").value = id;
    $("map-info").textContent = m.width + " × " + m.height + " px, " + m.resolution_m + " m/px, origin (" +
      m.origin_m.map((v) => v.toFixed(2)).join(", ") + ")";
    state.scale = MAX_CANVAS_PX / Math.max(m.width, m.height);
    canvas.width = Math.max(1, Math.round(m.width * state.scale));
    canvas.height = Math.max(1, Math.round(m.height * state.scale));
    showPoints(); showTimings(null); status("");
    try {
      state.mapImage = await loadImage("/v1/maps/" + encodeURIComponent(id) + "/image.png");
      setState("ready");
    } catch (err) {
      state.mapImage = null;
      status(err.message, "error");
      setState("error");
    }
    draw();
  }

  async function refreshMaps(selectId) {
    const data = await api("/v1/maps");
    state.maps = data.maps;
    const sel = $("map-select");
    sel.textContent = "";
    for (const m of state.maps) {
      const o = document.createElement("option");
      o.value = m.id; o.textContent = m.name + (m.source === "upload" ? " (uploaded)" : "");
      sel.appendChild(o);
    }
    const wanted = selectId || new URLSearchParams(location.search).get("map");
    const first = state.maps.find((m) => m.id === wanted) || state.maps.find((m) => m.id.startsWith("ros-")) || state.maps[0];
    if (first) await selectMap(first.id);
    else { status("no maps yet: upload one", "error"); setState("ready"); }
  }

  async function upload(ev) {
    ev.preventDefault();
    const files = $("upload-files").files;
    if (!files.length) { status("choose a map file first", "error"); return; }
    const form = new FormData();
    for (const f of files) form.append("files", f, f.name);
    status("uploading ...");
    try {
      const info = await api("/v1/maps", { method: "POST", body: form });
      await refreshMaps(info.id);
      status("uploaded " + info.name, "ok");
    } catch (err) {
      status("upload failed: " + err.message, "error");
    }
  }

  async function init() {
    try {
      const p = await api("/v1/planners");
      state.planners = p.planners; state.defaults = p.defaults;
      const sel = $("planner-select");
      for (const name of p.planners) {
        const o = document.createElement("option"); o.value = o.textContent = name; sel.appendChild(o);
      }
      sel.value = new URLSearchParams(location.search).get("planner") || p.default;
      $("radius").value = p.defaults.robot_radius_m;
      if (p.defaults.time_limit != null) $("time-limit").value = p.defaults.time_limit;
      const h = await api("/healthz");
      $("health").textContent = h.workers + " planning workers · " + h.maps + " maps";
      await refreshMaps();
    } catch (err) {
      status("cannot reach the service: " + err.message, "error");
      setState("error");
    }
  }

  canvas.addEventListener("click", onClick);
  $("planner-select").addEventListener("change", () => { draw(); if (state.goal) plan(); });
  $("map-select").addEventListener("change", (e) => selectMap(e.target.value));
  $("replan").addEventListener("click", plan);
  $("clear").addEventListener("click", () => {
    state.start = state.goal = null; state.results = {}; state.layers = { prob: null, region: null };
    showPoints(); showTimings(null); status(""); draw(); setState("ready");
  });
  ["show-prob", "show-region", "show-others"].forEach((id) => $(id).addEventListener("change", draw));
  $("upload-form").addEventListener("submit", upload);

  // For tests and the console: where a map pixel is on the page.
  window.cprpnViewer = {
    state: state,
    pixelToClient: function (x, y) {
      const rect = canvas.getBoundingClientRect();
      return [rect.left + (x + 0.5) * state.scale * rect.width / canvas.width,
              rect.top + (y + 0.5) * state.scale * rect.height / canvas.height];
    },
  };
  init();
})();
