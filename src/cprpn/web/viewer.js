// cprpn viewer: pick a map, click start and goal, see the planner's region, probability and path.
// Plain JavaScript and a canvas; everything comes from this service's own API (no other hosts).
"use strict";

(function () {
  const MIN_CANVAS_PX = 320;          // the canvas is fitted to the page, never smaller than this
  const UNKNOWN_GREY = 205;           // map_picture's unknown cells (0 occupied, 254 free)
  const FIT_MARGIN = 0.04;            // margin around the known part of the map, of its size
  const SCALE_BAR_FRACTION = 0.2;     // the scale bar is at most this part of the view's width
  // the CLI pictures' colours (GET /v1/style, from cprpn.viz); these only until it answers
  let colours = {
    obstacle: "#292b33", free: "#f5f5f0", probability: "#5e3dc4", probability_alpha: 0.75,
    region: "#298cf2", region_alpha: 0.45, region_edge: "#0d59d9",
    paths: ["#e8590c", "#7048e8", "#0ca678", "#d6336c", "#1c7ed6", "#f59f00", "#495057"],
    start: "#2f9e44", goal: "#e03131",
  };
  const $ = (id) => document.getElementById(id);
  const canvas = $("map-canvas");
  const ctx = canvas.getContext("2d");

  const state = {
    maps: [], map: null, mapImage: null, mapGrey: null, scale: 1,
    view: { x: 0, y: 0, w: 1, h: 1 },  // the part of the map on the canvas, in map pixels
    known: null,                       // bounding box of the map's known cells
    start: null, goal: null,           // [x, y] pixel centres (x = column, y = row)
    results: {},                       // planner name -> last report for this map and query
    layers: { prob: null, region: null, regionFill: null },
    planners: [], defaults: {}, busy: false, runs: 0, requests: 0,
  };

  function rgb(hex) {
    const v = parseInt(hex.slice(1), 16);
    return [(v >> 16) & 255, (v >> 8) & 255, v & 255];
  }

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

  // The map as the CLI draws it: obstacles dark, free light; unknown (occupied for planning)
  // halfway between, so the explored part stands out.
  function mapColour(src, dst) {
    const occ = rgb(colours.obstacle), free = rgb(colours.free);
    for (let i = 0; i < src.length; i += 4) {
      const g = src[i];
      const c = g === UNKNOWN_GREY ? occ.map((v, k) => (v + free[k]) / 2) : g > 127 ? free : occ;
      dst[i] = c[0]; dst[i + 1] = c[1]; dst[i + 2] = c[2]; dst[i + 3] = 255;
    }
  }

  // Probability over free cells: the CLI's ramp from the free colour to the probability colour,
  // at probability_alpha (as an overlay: alpha = probability_alpha x p).
  function probColour(src, dst) {
    const c = rgb(colours.probability), grey = state.mapGrey;
    for (let i = 0; i < src.length; i += 4) {
      const free = !grey || (grey[i] > 127 && grey[i] !== UNKNOWN_GREY);
      dst[i] = c[0]; dst[i + 1] = c[1]; dst[i + 2] = c[2];
      dst[i + 3] = free ? Math.round(255 * colours.probability_alpha * src[i] / 255) : 0;
    }
  }

  function inRegion(src, w, h) {
    return (x, y) => x >= 0 && y >= 0 && x < w && y < h && src[4 * (y * w + x)] > 127;
  }

  // The region's outline (the CLI's region edge colour).
  function regionEdgeColour(src, dst, w, h) {
    const inside = inRegion(src, w, h), c = rgb(colours.region_edge);
    for (let y = 0; y < h; y++) {
      for (let x = 0; x < w; x++) {
        if (!inside(x, y)) continue;
        if (inside(x - 1, y) && inside(x + 1, y) && inside(x, y - 1) && inside(x, y + 1)) continue;
        const i = 4 * (y * w + x);
        dst[i] = c[0]; dst[i + 1] = c[1]; dst[i + 2] = c[2]; dst[i + 3] = 255;
      }
    }
  }

  // The region's tint, drawn (as the CLI does) only when the probability is not shown.
  function regionFillColour(src, dst) {
    const c = rgb(colours.region), a = Math.round(255 * colours.region_alpha);
    for (let i = 0; i < src.length; i += 4) {
      if (src[i] <= 127) continue;
      dst[i] = c[0]; dst[i + 1] = c[1]; dst[i + 2] = c[2]; dst[i + 3] = a;
    }
  }

  // Bounding box of the map's known cells (not UNKNOWN_GREY), or null when there are none.
  function knownBox(grey, w, h) {
    let x0 = w, y0 = h, x1 = -1, y1 = -1;
    for (let y = 0; y < h; y++) {
      for (let x = 0; x < w; x++) {
        if (grey[4 * (y * w + x)] === UNKNOWN_GREY) continue;
        if (x < x0) x0 = x; if (x > x1) x1 = x; if (y < y0) y0 = y; if (y > y1) y1 = y;
      }
    }
    return x1 < 0 ? null : { x: x0, y: y0, w: x1 - x0 + 1, h: y1 - y0 + 1 };
  }

  // ------------------------------------------------------------------ view and drawing
  // Fit the view (the known part of the map with a margin, or the whole map) to the page: the
  // canvas takes the view's aspect and as much of the page as it can.
  function fitView() {
    const m = state.map;
    if (!m) return;
    let v = { x: 0, y: 0, w: m.width, h: m.height };
    if ($("fit-known").checked && state.known) {
      const k = state.known, pad = Math.max(2, Math.round(FIT_MARGIN * Math.max(k.w, k.h)));
      const x0 = Math.max(0, k.x - pad), y0 = Math.max(0, k.y - pad);
      const x1 = Math.min(m.width, k.x + k.w + pad), y1 = Math.min(m.height, k.y + k.h + pad);
      v = { x: x0, y: y0, w: x1 - x0, h: y1 - y0 };
    }
    const box = $("view").getBoundingClientRect();
    const availW = Math.max(MIN_CANVAS_PX, box.width - 4);
    const availH = Math.max(MIN_CANVAS_PX, window.innerHeight - box.top - 90);
    state.view = v;
    state.scale = Math.min(availW / v.w, availH / v.h);
    canvas.width = Math.max(1, Math.round(v.w * state.scale));
    canvas.height = Math.max(1, Math.round(v.h * state.scale));
    draw();
  }

  function toCanvas(p) {
    return [(p[0] + 0.5 - state.view.x) * state.scale, (p[1] + 0.5 - state.view.y) * state.scale];
  }

  function drawLayer(img) {
    const v = state.view;
    ctx.drawImage(img, v.x, v.y, v.w, v.h, 0, 0, canvas.width, canvas.height);
  }

  function drawPath(path, colour, width, dashed) {
    if (!path || path.length < 2) return;
    ctx.save();
    ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.lineJoin = "round"; ctx.lineCap = "round";
    if (dashed) ctx.setLineDash([3 * width, 2 * width]);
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

  // A car or Dubins robot: the footprint about every footprint length along the poses
  // ([x, y, θ, direction] px, θ counter-clockwise with y up) and a mark at each cusp.
  function kinematic() { return $("robot-select").value !== "holonomic"; }

  function heading(id) { return (parseFloat($(id).value) || 0) * Math.PI / 180; }

  function drawFootprints(report) {
    const poses = report && report.poses_px;
    if (!poses || poses.length < 2 || !report.robot || !report.robot.footprint) return 0;
    const fp = report.robot.footprint, res = state.map.resolution_m || 0.05;
    const len = (fp.kind === "disk" ? 2 * fp.radius_m : fp.length_m) / res;
    const wid = (fp.kind === "disk" ? 2 * fp.radius_m : fp.width_m) / res;
    const off = (fp.offset_m || 0) / res;
    let drawn = 0, travelled = Infinity;
    ctx.save();
    ctx.strokeStyle = colours.footprint; ctx.lineWidth = 1.2;
    poses.forEach((p, i) => {
      if (i) travelled += Math.hypot(p[0] - poses[i - 1][0], p[1] - poses[i - 1][1]);
      if (travelled < len && i !== poses.length - 1) return;
      travelled = 0;
      const ux = Math.cos(p[2]), uy = -Math.sin(p[2]);   // along the heading, in pixels
      const cx = p[0] + off * ux, cy = p[1] + off * uy;
      const corners = [[1, 1], [1, -1], [-1, -1], [-1, 1]].map(([a, b]) =>
        toCanvas([cx + a * len / 2 * ux - b * wid / 2 * uy, cy + a * len / 2 * uy + b * wid / 2 * ux]));
      ctx.beginPath();
      corners.forEach(([x, y], k) => (k ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
      ctx.closePath(); ctx.stroke();
      drawn += 1;
    });
    ctx.fillStyle = colours.cusp;
    for (let i = 1; i < poses.length; i++) {
      if (poses[i][3] === poses[i - 1][3]) continue;
      const [x, y] = toCanvas(poses[i]);
      ctx.beginPath(); ctx.arc(x, y, Math.max(4, state.scale * 0.6), 0, 2 * Math.PI); ctx.fill();
    }
    ctx.restore();
    return drawn;
  }

  function drawHeading(p, theta, colour) {
    if (!p || !kinematic()) return;
    const [x, y] = toCanvas(p), r = Math.max(14, state.scale * 3);
    ctx.save();
    ctx.strokeStyle = colour; ctx.lineWidth = 3;
    ctx.beginPath(); ctx.moveTo(x, y); ctx.lineTo(x + r * Math.cos(theta), y - r * Math.sin(theta)); ctx.stroke();
    ctx.restore();
  }

  // Which planner's path is drawn in which colour: the current one in the first path colour
  // (solid), earlier ones in the next colours (dashed), in the order they were run.
  function pathStyles() {
    const current = $("planner-select").value;
    const out = [];
    const others = $("show-others").checked ? Object.keys(state.results).filter((n) => n !== current) : [];
    others.forEach((name, i) => {
      out.push({ name, dashed: true, colour: colours.paths[1 + (i % (colours.paths.length - 1))] });
    });
    if (state.results[current]) out.push({ name: current, dashed: false, colour: colours.paths[0] });
    return out;
  }

  function draw() {
    ctx.imageSmoothingEnabled = false;
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    if (state.mapImage) drawLayer(state.mapImage);
    const prob = $("show-prob").checked && state.layers.prob;
    if (prob) drawLayer(state.layers.prob);
    if ($("show-region").checked && state.layers.region) {
      if (!prob && state.layers.regionFill) drawLayer(state.layers.regionFill);
      drawLayer(state.layers.region);
    }
    const width = Math.max(2.5, Math.min(6, state.scale * 0.5));
    const styles = pathStyles();
    styles.forEach((st) => drawPath(state.results[st.name].path_px, st.colour,
                                    st.dashed ? width * 0.7 : width, st.dashed));
    const mine = state.results[$("planner-select").value];
    canvas.dataset.pathPoints = mine && mine.path_px ? String(mine.path_px.length) : "0";
    canvas.dataset.footprints = String(drawFootprints(mine));
    drawHeading(state.start, heading("start-heading"), colours.start);
    drawHeading(state.goal, heading("goal-heading"), colours.goal);
    drawPoint(state.start, colours.start);
    drawPoint(state.goal, colours.goal);
    showKey(styles);
    showScaleBar();
  }

  // The colour key of the drawn paths: one entry per planner, dashed as on the map.
  function showKey(styles) {
    const key = $("path-key");
    key.textContent = "";
    styles.slice().reverse().forEach((st) => {
      const r = state.results[st.name];
      const li = document.createElement("li");
      li.dataset.planner = st.name;
      const sw = document.createElement("span");
      sw.className = "line" + (st.dashed ? " dashed" : "");
      sw.style.borderTopColor = st.colour;
      li.appendChild(sw);
      const len = r.length_m != null ? " " + r.length_m.toFixed(2) + " m" : " (" + r.status + ")";
      li.appendChild(document.createTextNode(st.name + len + (st.dashed ? " (earlier)" : "")));
      key.appendChild(li);
    });
  }

  // The largest of 1, 2, 5 x 10^k not above ``target`` (as cprpn.viz's scale bar).
  function niceLength(target) {
    const k = Math.pow(10, Math.floor(Math.log10(target)));
    return [5, 2, 1].map((f) => f * k).find((v) => v <= target) || k;
  }

  // A bar of a round number of metres, at most a fifth of the view, under the map's left edge.
  function showScaleBar() {
    const el = $("scale-bar"), m = state.map;
    if (!m || !(m.resolution_m > 0)) { el.hidden = true; return; }
    const metres = niceLength(SCALE_BAR_FRACTION * state.view.w * m.resolution_m);
    const rect = canvas.getBoundingClientRect();
    const cssPerCanvas = rect.width > 0 ? rect.width / canvas.width : 1;
    const px = metres / m.resolution_m * state.scale * cssPerCanvas;
    el.hidden = false;
    el.querySelector(".bar").style.width = px.toFixed(1) + "px";
    el.querySelector(".label").textContent = (+metres.toPrecision(3)) + " m";
    el.dataset.metres = String(metres);
    el.dataset.barPx = px.toFixed(2);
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
    state.layers = { prob: null, region: null, regionFill: null };
    if (report && report.probability) state.layers.prob = await layerFromPng(report.probability.png, probColour);
    if (report && report.region) {
      state.layers.region = await layerFromPng(report.region.png, regionEdgeColour);
      state.layers.regionFill = await layerFromPng(report.region.png, regionFillColour);
    }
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
    if (kinematic()) {  // poses, the robot model and its footprint; the map is not inflated
      body.robot = $("robot-select").value;
      body.turning_radius_m = parseFloat($("turning-radius").value);
      body.footprint_m = [parseFloat($("footprint-l").value), parseFloat($("footprint-w").value)];
      body.start = [state.start[0], state.start[1], heading("start-heading")];
      body.goal = [state.goal[0], state.goal[1], heading("goal-heading")];
      delete body.robot_radius_m;
    }
    setState("planning");
    status("planning with " + planner + " ...");
    const ticket = ++state.requests;  // only the latest request may speak (planner, robot or query changed)
    try {
      const report = await api("/v1/plan", {
        method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
      });
      if (ticket !== state.requests) return;  // superseded by a later request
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
      if (ticket !== state.requests) return;
      status(err.message, "error");
      setState("error");
    }
    draw();
  }

  // A car or Dubins robot is offered the kinematic planners only, a point robot the others.
  function offerPlanners() {
    const kin = kinematic(), sel = $("planner-select");
    for (const o of sel.options) {
      const fits = kin === state.kinematicPlanners.includes(o.value);
      o.hidden = o.disabled = !fits;
    }
    if (sel.selectedOptions.length === 0 || sel.selectedOptions[0].disabled) {
      sel.value = kin ? state.defaultKinematic : state.defaultPlanner;
    }
  }

  function onClick(ev) {
    if (!state.map) return;
    const rect = canvas.getBoundingClientRect();
    const cx = (ev.clientX - rect.left) * canvas.width / rect.width;
    const cy = (ev.clientY - rect.top) * canvas.height / rect.height;
    const p = [Math.min(state.map.width - 1, Math.max(0, Math.floor(cx / state.scale + state.view.x))),
               Math.min(state.map.height - 1, Math.max(0, Math.floor(cy / state.scale + state.view.y)))];
    if (!state.start || state.goal) {
      state.start = p; state.goal = null; state.results = {};
      state.layers = { prob: null, region: null, regionFill: null };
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
    state.layers = { prob: null, region: null, regionFill: null };
    $("map-select").value = id;
    $("map-info").textContent = m.width + " × " + m.height + " px, " + m.resolution_m + " m/px, origin (" +
      m.origin_m.map((v) => v.toFixed(2)).join(", ") + ")";
    showPoints(); showTimings(null); status("");
    try {
      const img = await loadImage("/v1/maps/" + encodeURIComponent(id) + "/image.png");
      const off = document.createElement("canvas");
      off.width = img.naturalWidth; off.height = img.naturalHeight;
      const octx = off.getContext("2d");
      octx.drawImage(img, 0, 0);
      const src = octx.getImageData(0, 0, off.width, off.height);
      state.mapGrey = src.data;
      state.known = knownBox(src.data, off.width, off.height);
      const out = octx.createImageData(off.width, off.height);
      mapColour(src.data, out.data);
      octx.putImageData(out, 0, 0);
      state.mapImage = off;
      setState("ready");
    } catch (err) {
      state.mapImage = null; state.mapGrey = null; state.known = null;
      status(err.message, "error");
      setState("error");
    }
    fitView();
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

  // The legend's swatches in the drawing colours.
  function paintLegend() {
    const occ = rgb(colours.obstacle), free = rgb(colours.free);
    const named = { ...colours, unknown: "rgb(" + occ.map((v, k) => (v + free[k]) / 2).join(",") + ")" };
    document.querySelectorAll("#legend .sw").forEach((sw) => {
      const c = named[sw.dataset.colour];
      if (sw.classList.contains("edge")) sw.style.borderColor = c;
      else sw.style.background = c;
    });
  }

  async function init() {
    try {
      colours = (await api("/v1/style")).colours;
      paintLegend();
      const p = await api("/v1/planners");
      state.planners = p.planners; state.defaults = p.defaults;
      const sel = $("planner-select");
      for (const name of p.planners) {
        const o = document.createElement("option"); o.value = o.textContent = name; sel.appendChild(o);
      }
      sel.value = new URLSearchParams(location.search).get("planner") || p.default;
      $("radius").value = p.defaults.robot_radius_m;
      state.kinematicPlanners = p.kinematic_planners || [];
      state.defaultKinematic = p.default_kinematic;
      state.defaultPlanner = p.default;
      offerPlanners();
      if (p.robot_defaults) {
        $("turning-radius").value = p.robot_defaults.turning_radius_m;
        $("footprint-l").value = p.robot_defaults.footprint_m[0];
        $("footprint-w").value = p.robot_defaults.footprint_m[1];
      }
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
  // a car or Dubins robot needs a kinematic planner, a point robot one of the others
  $("robot-select").addEventListener("change", () => {
    const kin = kinematic();
    $("kinematic-options").hidden = !kin;
    offerPlanners();
    state.results = {};
    draw();
    if (state.goal) plan();
  });
  ["start-heading", "goal-heading"].forEach((id) => $(id).addEventListener("change", () => {
    draw(); if (state.goal) plan();
  }));
  $("map-select").addEventListener("change", (e) => selectMap(e.target.value));
  $("replan").addEventListener("click", plan);
  $("clear").addEventListener("click", () => {
    state.start = state.goal = null; state.results = {};
    state.layers = { prob: null, region: null, regionFill: null };
    showPoints(); showTimings(null); status(""); draw(); setState("ready");
  });
  ["show-prob", "show-region", "show-others"].forEach((id) => $(id).addEventListener("change", draw));
  $("fit-known").addEventListener("change", fitView);
  window.addEventListener("resize", fitView);
  $("upload-form").addEventListener("submit", upload);

  // For tests and the console: where a map pixel (its centre) is on the canvas and on the page.
  window.cprpnViewer = {
    state: state,
    colours: () => colours,
    pixelToCanvas: (x, y) => toCanvas([x, y]),
    pixelToClient: function (x, y) {
      const rect = canvas.getBoundingClientRect(), [cx, cy] = toCanvas([x, y]);
      return [rect.left + cx * rect.width / canvas.width, rect.top + cy * rect.height / canvas.height];
    },
  };
  init();
})();
