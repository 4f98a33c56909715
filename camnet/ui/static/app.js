// camnet ui: draws the document camnet.ui.model.NetworkModel.page_doc makes, pushed by Server-Sent Events
// (docs/ui.md). The geometry (frusta, ellipsoid axes, footprints, graph layout) comes computed; this file draws.
"use strict";

const ROLE_COLOURS = {"reference": "#d62728", "peer": "#1f77b4", "cluster head": "#d62728",
  "cluster candidate": "#ff7f0e", "cluster member": "#1f77b4", "cluster idle": "#7f7f7f"};
const PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
  "#bcbd22", "#17becf"];
const colourOf = (id) => PALETTE[id % PALETTE.length];
// a cluster's colour, by its head's id: none of the role colours (blue, red, orange, grey), so a cluster's lines
// and ring do not read as a role
const CLUSTER_PALETTE = ["#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf"];
const clusterColour = (id) => CLUSTER_PALETTE[id % CLUSTER_PALETTE.length];

// What the tests and the benchmark read: render counts, latencies, the first render after the page loaded.
const ui = window.camnetUi = {
  doc: null, history: {}, renders: 0, firstRenderMs: null, connected: false,
  pushToRenderMs: [], pollToRenderMs: [], renderMs: [], lastError: null,
};

let pending = null;
let drawing = false;

function receive(doc, full) {
  const tRecv = Date.now();
  if (full) {
    ui.history = {};
    for (const [id, rows] of Object.entries(doc.history || {})) {
      ui.history[id] = {t: rows.map((r) => new Date(r[0] * 1000)), s: rows.map((r) => r[1] == null ? null : r[1] * 1e3)};
    }
    ui.historyFull = true;
  } else if (doc.sample && doc.sample.t_unix_s != null && (!ui.doc || doc.poll.polls !== ui.doc.poll.polls)) {
    const t = new Date(doc.sample.t_unix_s * 1000);
    for (const [id, s] of Object.entries(doc.sample.sigma_position_m)) {
      const h = ui.history[id] || (ui.history[id] = {t: [], s: []});
      h.t.push(t); h.s.push(s == null ? null : s * 1e3);
      if (h.t.length > 600) { h.t.shift(); h.s.shift(); }
      (ui.newSamples || (ui.newSamples = {}))[id] = (ui.newSamples[id] || 0) + 1;
    }
  }
  doc._tRecv = tRecv;
  pending = doc;
  if (!drawing) setTimeout(drawPending, 0);  // coalesce: a slow draw renders only the newest document
}

async function drawPending() {
  if (drawing || !pending) return;
  drawing = true;
  const doc = pending;
  pending = null;
  const t0 = performance.now();
  try {
    await render(doc);
    ui.renders += 1;
    const now = Date.now();
    ui.renderMs.push(performance.now() - t0);
    if (doc.pushed_unix_ms) ui.pushToRenderMs.push(now - doc.pushed_unix_ms);
    if (doc.poll.t_unix_s) ui.pollToRenderMs.push(now - doc.poll.t_unix_s * 1000);
    for (const a of [ui.renderMs, ui.pushToRenderMs, ui.pollToRenderMs]) if (a.length > 500) a.shift();
    if (ui.firstRenderMs == null && doc.nodes.length) ui.firstRenderMs = performance.now();
  } catch (e) {
    ui.lastError = String(e && e.stack || e);
    console.error(e);
  } finally {
    drawing = false;
    if (pending) setTimeout(drawPending, 0);
  }
}

function connect() {
  const es = new EventSource("/events");
  const link = document.getElementById("link");
  es.addEventListener("full", (e) => { receive(JSON.parse(e.data), true); });
  es.addEventListener("update", (e) => { receive(JSON.parse(e.data), false); });
  es.onopen = () => { ui.connected = true; link.textContent = "live"; link.className = "link-ok"; };
  es.onerror = () => {  // EventSource reconnects by itself; the next "full" event brings the history back
    ui.connected = false; link.textContent = "camnet ui not reachable, retrying"; link.className = "link-lost";
  };
}

// ------------------------------------------------------------------------------------------------ summary
function renderSummary(doc) {
  document.getElementById("network").textContent = doc.network;
  const n = {up: 0, silent: 0, gone: 0};
  for (const x of doc.nodes) n[x.state] += 1;
  const cal = doc.table.rows.filter((r) => r.state === "up" && r.cells.calib === "yes").length;
  const el = document.getElementById("summary");
  el.dataset.answering = n.up; el.dataset.silent = n.silent; el.dataset.gone = n.gone; el.dataset.calibrated = cal;
  const gone = doc.nodes.filter((x) => x.state === "gone").map((x) => x.id);
  el.textContent = `${n.up} answering · ${cal} calibrated · ${n.silent} silent · ${n.gone} gone` +
    (gone.length ? ` (${gone.join(", ")})` : "") +
    (doc.poll.duration_ms != null ? ` · status poll ${doc.poll.duration_ms.toFixed(0)} ms` : "") +
    (doc.poll.t_unix_s ? ` · at ${new Date(doc.poll.t_unix_s * 1000).toLocaleTimeString()}` : "");
  const errs = doc.poll.errors || [];
  const panel = document.getElementById("panel-errors");
  panel.hidden = !errs.length;
  document.getElementById("errors").replaceChildren(...errs.map((e) => li(e)));
}

function li(text) { const x = document.createElement("li"); x.textContent = text; return x; }

// ------------------------------------------------------------------------------------------------ 3-D scene
let unitSphere = null;

function sphere(nLat = 8, nLon = 14) {
  const pts = [], tri = [];
  for (let i = 0; i <= nLat; i++) {
    const th = Math.PI * i / nLat;
    for (let j = 0; j < nLon; j++) {
      const ph = 2 * Math.PI * j / nLon;
      pts.push([Math.sin(th) * Math.cos(ph), Math.sin(th) * Math.sin(ph), Math.cos(th)]);
    }
  }
  for (let i = 0; i < nLat; i++) {
    for (let j = 0; j < nLon; j++) {
      const a = i * nLon + j, b = i * nLon + (j + 1) % nLon, c = a + nLon, d = b + nLon;
      tri.push([a, b, c], [b, d, c]);
    }
  }
  return {pts, tri};
}

// Millimetre ellipsoids are invisible among metre-sized frusta: "auto" magnifies by the largest of 1, 2, 5, 10, 20,
// ... that keeps the largest semi-axis within half a frustum's depth (the legend says by how much).
function ellipsoidScale(sc) {
  const v = document.getElementById("ellipsoid-scale").value;
  if (v !== "auto") return Number(v);
  let big = 0;
  for (const c of sc.cameras) {
    const A = c.ellipsoid_axes_m;
    if (!A || c.state !== "up") continue;
    for (let j = 0; j < 3; j++) big = Math.max(big, Math.hypot(A[0][j], A[1][j], A[2][j]));
  }
  const limit = sc.frustum_depth_m / 2 / big;
  if (!(limit > 1)) return 1;
  const decade = 10 ** Math.floor(Math.log10(limit));
  return [5, 2, 1].map((m) => m * decade).find((f) => f <= limit);
}

function renderScene(doc) {
  const sc = doc.scene;
  const div = document.getElementById("scene");
  const scale = ellipsoidScale(sc);
  unitSphere = unitSphere || sphere();
  const lines = {up: {x: [], y: [], z: []}, gone: {x: [], y: [], z: []}};
  const centres = {x: [], y: [], z: [], text: [], color: [], symbol: [], hover: []};
  const mesh = {x: [], y: [], z: [], i: [], j: [], k: []};
  for (const c of sc.cameras) {
    const L = c.state === "up" ? lines.up : lines.gone;
    const [o, a, b, cc, d] = c.frustum_m;
    for (const seg of [[o, a], [o, b], [o, cc], [o, d], [a, b, cc, d, a]]) {
      for (const p of seg) { L.x.push(p[0]); L.y.push(p[1]); L.z.push(p[2]); }
      L.x.push(null); L.y.push(null); L.z.push(null);
    }
    centres.x.push(c.centre_m[0]); centres.y.push(c.centre_m[1]); centres.z.push(c.centre_m[2]);
    centres.text.push(c.reference ? `${c.id} (ref)` : `${c.id}`);
    centres.color.push(c.state !== "up" ? "#9aa0a6" : c.reference ? "#d62728" : "#1f77b4");
    centres.symbol.push(c.reference ? "diamond" : "circle");
    centres.hover.push(`camera ${c.id}${c.reference ? " (reference)" : ""} · ${c.state}<br>` +
      `σ position ${(c.sigma_position_m * 1e3).toFixed(1)} mm<br>` +
      (c.residual ? `residual ${c.residual.rms_px.toFixed(2)} px RMS (${c.residual.sightings} own sightings, ` +
        `last neighbourhood adjustment)<br>` : "residual: no neighbourhood adjustment yet<br>") +
      `centre ${c.centre_m.map((v) => v.toFixed(2)).join(", ")} m`);
    if (c.ellipsoid_axes_m && c.state === "up") {
      const A = c.ellipsoid_axes_m, base = mesh.x.length;
      for (const p of unitSphere.pts) {
        mesh.x.push(c.centre_m[0] + scale * (A[0][0] * p[0] + A[0][1] * p[1] + A[0][2] * p[2]));
        mesh.y.push(c.centre_m[1] + scale * (A[1][0] * p[0] + A[1][1] * p[1] + A[1][2] * p[2]));
        mesh.z.push(c.centre_m[2] + scale * (A[2][0] * p[0] + A[2][1] * p[1] + A[2][2] * p[2]));
      }
      for (const t of unitSphere.tri) { mesh.i.push(base + t[0]); mesh.j.push(base + t[1]); mesh.k.push(base + t[2]); }
    }
  }
  const L = sc.frustum_depth_m;
  const traces = [
    {type: "scatter3d", mode: "lines", name: "frusta", x: lines.up.x, y: lines.up.y, z: lines.up.z,
     line: {color: "#1f77b4", width: 3}, hoverinfo: "skip"},
    {type: "scatter3d", mode: "lines", name: "gone", x: lines.gone.x, y: lines.gone.y, z: lines.gone.z,
     line: {color: "#9aa0a6", width: 2, dash: "dash"}, hoverinfo: "skip", visible: lines.gone.x.length ? true : "legendonly"},
    {type: "mesh3d", name: `2σ position ×${scale}`, x: mesh.x, y: mesh.y, z: mesh.z, i: mesh.i, j: mesh.j, k: mesh.k,
     color: "#ff7f0e", opacity: 0.6, flatshading: true, hoverinfo: "skip", showlegend: true},
    {type: "scatter3d", mode: "markers+text", name: "cameras", x: centres.x, y: centres.y, z: centres.z,
     text: centres.text, hovertext: centres.hover, hoverinfo: "text", textposition: "top center",
     marker: {size: 5, color: centres.color, symbol: centres.symbol}},
    {type: "scatter3d", mode: "lines", name: "reference axes (x, y, z)", hoverinfo: "skip",
     x: [0, L, null, 0, 0, null, 0, 0], y: [0, 0, null, 0, L, null, 0, 0], z: [0, 0, null, 0, 0, null, 0, L],
     line: {color: ["#d62728", "#d62728", "#d62728", "#2ca02c", "#2ca02c", "#2ca02c", "#1f77b4", "#1f77b4"], width: 6}},
  ];
  const layout = {
    uirevision: "scene", margin: {l: 0, r: 0, t: 0, b: 0}, showlegend: true, legend: {x: 0, y: 1},
    scene: {aspectmode: "data", xaxis: {title: {text: "x m"}}, yaxis: {title: {text: "y m"}}, zaxis: {title: {text: "z m"}},
            camera: {up: {x: 0, y: -1, z: 0}, eye: {x: -0.6, y: -1.2, z: -1.6}}},  // OpenCV frame: y points down
  };
  div.dataset.cameras = sc.cameras.length;
  div.dataset.up = sc.cameras.filter((c) => c.state === "up").length;
  div.dataset.ellipsoids = mesh.x.length / unitSphere.pts.length;
  div.dataset.reference = sc.reference == null ? "" : sc.reference;
  div.dataset.residuals = sc.cameras.filter((c) => c.residual).length;
  const other = Object.entries(sc.other_frames).map(([r, ids]) => `in camera ${r}'s frame: ${ids.join(", ")}`);
  const note = [sc.reference == null ? "no camera placed yet" : `frame of camera ${sc.reference}`, ...other];
  if (sc.not_placed.length) note.push(`not placed: ${sc.not_placed.join(", ")}`);
  document.getElementById("scene-note").textContent = `(${note.join("; ")})`;
  return Plotly.react(div, traces, layout, {displaylogo: false, responsive: true});
}

// ------------------------------------------------------------------------------------------------ table
function renderTable(doc) {
  const t = doc.table;
  const table = document.createElement("table");
  const head = table.createTHead().insertRow();
  for (const h of ["state", ...t.columns]) { const th = document.createElement("th"); th.textContent = h; head.appendChild(th); }
  const body = table.createTBody();
  for (const r of t.rows) {
    const tr = body.insertRow();
    tr.className = `state-${r.state}`;
    tr.dataset.node = r.id; tr.dataset.state = r.state;
    const st = tr.insertCell(); st.className = "st"; st.textContent = r.state;
    for (const h of t.columns) {
      const td = tr.insertCell();
      td.textContent = h === "node" ? String(r.id) : (r.cells[h] ?? "");
      if (h.startsWith("last error")) td.className = "err";
      if (r.changed.includes(h)) td.classList.add("changed");
      td.dataset.col = h;
    }
  }
  const div = document.getElementById("state");
  div.replaceChildren(table);
  div.dataset.rows = t.rows.length;
}

// ------------------------------------------------------------------------------------------------ coverage
function renderCoverage(doc) {
  const div = document.getElementById("coverage");
  const items = [];
  for (const c of doc.coverage) {
    const box = document.createElement("div");
    box.className = `cov state-${c.state}`;
    box.dataset.node = c.id; box.dataset.fraction = c.fraction.toFixed(3); box.dataset.state = c.state;
    const W = 176, H = Math.round(W * c.height_px / c.width_px);
    const cv = document.createElement("canvas");
    cv.width = W; cv.height = H;
    const g = cv.getContext("2d");
    const rows = c.counts.length, cols = c.counts[0].length, cw = W / cols, ch = H / rows;
    const max = Math.max(1, ...c.counts.flat());
    for (let r = 0; r < rows; r++) {
      for (let q = 0; q < cols; q++) {
        const n = c.counts[r][q];
        if (!n) continue;
        const a = 0.15 + 0.85 * Math.log1p(n) / Math.log1p(max);
        g.fillStyle = `rgba(31, 119, 180, ${a.toFixed(3)})`;
        g.fillRect(q * cw, r * ch, cw, ch);
      }
    }
    g.strokeStyle = "rgba(0,0,0,0.08)";
    for (let q = 1; q < cols; q++) { g.beginPath(); g.moveTo(q * cw, 0); g.lineTo(q * cw, H); g.stroke(); }
    for (let r = 1; r < rows; r++) { g.beginPath(); g.moveTo(0, r * ch); g.lineTo(W, r * ch); g.stroke(); }
    g.setLineDash([5, 3]); g.lineWidth = 2; g.strokeStyle = "#d62728"; g.fillStyle = "#d62728";
    g.font = "10px sans-serif"; g.textAlign = "center"; g.textBaseline = "middle";
    for (const e of c.empty) {
      const x0 = e.cols[0] * cw, y0 = e.rows[0] * ch, w = (e.cols[1] - e.cols[0]) * cw, h = (e.rows[1] - e.rows[0]) * ch;
      g.strokeRect(x0 + 2, y0 + 2, w - 4, h - 4);
      if (w > 50) g.fillText("wave here", x0 + w / 2, y0 + h / 2);
    }
    const cap = document.createElement("div");
    cap.className = "cap";
    cap.innerHTML = `<b>camera ${c.id}</b>${(100 * c.fraction).toFixed(0)}% covered · ${c.measurements} detections` +
      (c.state !== "up" ? ` · <b>${c.state}</b>` : "");
    box.append(cv, cap);
    items.push(box);
  }
  div.replaceChildren(...items);
  div.dataset.cameras = doc.coverage.length;
  document.getElementById("guidance").replaceChildren(...doc.guidance.map((g) => li(g)));
}

// ------------------------------------------------------------------------------------------------ graphs
const SVG = "http://www.w3.org/2000/svg";
function el(name, attrs, text) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text != null) e.textContent = text;
  return e;
}

function graphSvg(kind, g, edges) {
  const svg = el("svg", {viewBox: "-1.35 -1.3 2.7 2.6", "data-kind": kind});
  svg.appendChild(el("text", {x: -1.3, y: -1.17, "font-size": 0.1, fill: "#6b7280"},
    kind === "radio" ? "radio: one-hop neighbours" : "vision: shared wand sightings (green: pair pose)"));
  const xy = Object.fromEntries(g.nodes.map((n) => [n.id, n.xy]));
  const maxShared = Math.max(1, ...edges.map((e) => e.shared || 1));
  for (const e of edges) {
    const a = xy[e.a], b = xy[e.b];
    const w = kind === "radio" ? 0.012 : 0.01 + 0.035 * Math.sqrt((e.shared || 0) / maxShared);
    svg.appendChild(el("line", {x1: a[0], y1: a[1], x2: b[0], y2: b[1], "stroke-width": w,
      stroke: kind === "radio" ? "#9aa0a6" : e.calibrated ? "#2ca02c" : "#1f77b4", "stroke-opacity": 0.8,
      "data-a": e.a, "data-b": e.b}));
  }
  const r = g.nodes.length > 16 ? 0.06 : 0.09;
  if (kind === "radio") {  // the clusters over the radio links: head → member in the head's colour, a ring round the head
    for (const c of g.clusters) {
      const col = clusterColour(c.head), h = xy[c.head];
      for (const m of c.members) {
        const b = xy[m];
        svg.appendChild(el("line", {x1: h[0], y1: h[1], x2: b[0], y2: b[1], stroke: col, "stroke-width": 0.035,
          "stroke-opacity": 0.75, "stroke-dasharray": c.confirmed ? "none" : "0.06 0.04", "data-head": c.head,
          "data-member": m, "data-wand": c.wand, class: "cluster-edge"}));
      }
      if (c.confirmed) {
        svg.appendChild(el("circle", {cx: h[0], cy: h[1], r: r * 1.55, fill: "none", stroke: col, "stroke-width": 0.025,
          "data-head": c.head, "data-wand": c.wand, class: "cluster-head"}));
      }
    }
  }
  for (const n of g.nodes) {
    const gone = n.state !== "up";
    svg.appendChild(el("circle", {cx: n.xy[0], cy: n.xy[1], r, "data-node": n.id, "data-state": n.state,
      fill: gone ? "#fff" : (ROLE_COLOURS[n.role] || "#7f7f7f"), stroke: gone ? "#9aa0a6" : "#1d2330",
      "stroke-width": 0.012, "stroke-dasharray": gone ? "0.03 0.02" : "none"}));
    svg.appendChild(el("text", {x: n.xy[0] * 1.17, y: n.xy[1] * 1.17 + 0.035, "font-size": r * 1.2,
      "text-anchor": "middle", fill: gone ? "#9aa0a6" : "#1d2330"}, n.calibrated ? `${n.id}` : `${n.id}?`));
  }
  return svg;
}

function renderGraphs(doc) {
  const g = doc.graphs;
  const div = document.getElementById("graphs");
  div.replaceChildren(graphSvg("radio", g, g.radio.map(([a, b]) => ({a, b}))), graphSvg("vision", g, g.vision));
  div.dataset.nodes = g.nodes.length;
  div.dataset.radioEdges = g.radio.length;
  div.dataset.visionEdges = g.vision.length;
  div.dataset.clusters = g.clusters.length;
  div.dataset.clusterEdges = g.clusters.reduce((k, c) => k + c.members.length, 0);
  const roles = [...new Set(g.nodes.map((n) => n.role).filter((r) => r))].sort();
  document.getElementById("graph-legend").innerHTML = roles.map((r) =>
    `<i style="background:${ROLE_COLOURS[r] || "#7f7f7f"}"></i>${r}`).join("") +
    " · a label with ? : not calibrated · hollow, dashed: gone or silent" +
    (g.clusters.length ? " · clusters (radio graph): a ring round each head and lines to its members, one colour " +
      "per head (dashed: the head no longer says it heads that wand)" : "");
}

// ------------------------------------------------------------------------------------------------ σ over time
let historyIds = null;
let historyDrawnMs = 0;
// σ over time is redrawn at most this often (its samples are kept at every update): with thirty cameras its
// 600-point lines cost as much as the 3-D scene
const HISTORY_REDRAW_MS = 3000;

function renderHistory(doc) {
  const div = document.getElementById("history");
  const ids = Object.keys(ui.history).sort((a, b) => a - b);
  const key = ids.join(",");
  div.dataset.traces = ids.length;
  if (historyIds === key && !ui.historyFull && ui.newSamples) {  // the same cameras: append the new samples only
    if (performance.now() - historyDrawnMs < HISTORY_REDRAW_MS) return Promise.resolve();
    historyDrawnMs = performance.now();
    const upd = {x: [], y: []}, idx = [];
    ids.forEach((id, i) => {
      const n = ui.newSamples[id] || 0;
      if (!n) return;
      const h = ui.history[id];
      upd.x.push(h.t.slice(-n)); upd.y.push(h.s.slice(-n)); idx.push(i);
    });
    ui.newSamples = {};
    return idx.length ? Plotly.extendTraces(div, upd, idx, 600) : Promise.resolve();
  }
  ui.newSamples = {};
  ui.historyFull = false;
  historyIds = key;
  historyDrawnMs = performance.now();
  const traces = ids.map((id) => ({type: "scatter", mode: "lines", name: `camera ${id}`, x: ui.history[id].t.slice(),
    y: ui.history[id].s.slice(), line: {color: colourOf(Number(id)), width: 1.5}, connectgaps: false}));
  const layout = {uirevision: "history", margin: {l: 55, r: 10, t: 10, b: 40},
    xaxis: {title: {text: "time"}}, yaxis: {title: {text: "σ position (1σ) mm"}, type: "log"},
    legend: {orientation: "h", y: -0.2}, showlegend: ids.length <= 12};
  return Plotly.react(div, traces, layout, {displaylogo: false, responsive: true});
}

// ------------------------------------------------------------------------------------------------ tracking
function circle(x, y, r, n = 36) {
  const xs = [], ys = [];
  for (let i = 0; i <= n; i++) { xs.push(x + r * Math.cos(2 * Math.PI * i / n)); ys.push(y + r * Math.sin(2 * Math.PI * i / n)); }
  return [xs, ys];
}

function renderTracking(doc) {
  const panel = document.getElementById("panel-tracking");
  const tr = doc.tracking;
  panel.hidden = !tr;
  if (!tr) return Promise.resolve();
  const traces = [];
  for (const c of tr.cameras) {
    const col = c.state === "up" ? colourOf(c.id) : "#9aa0a6";
    if (c.footprint_m) {
      traces.push({type: "scatter", mode: "lines", fill: "toself", name: `camera ${c.id} view`, hoverinfo: "name",
        x: c.footprint_m.map((p) => p[0]), y: c.footprint_m.map((p) => p[1]), line: {color: col, width: 1},
        fillcolor: col + "22", showlegend: false});
    }
  }
  const cams = tr.cameras.filter((c) => c.position_m);
  traces.push({type: "scatter", mode: "markers+text", name: "cameras", x: cams.map((c) => c.position_m[0]),
    y: cams.map((c) => c.position_m[1]), text: cams.map((c) => `${c.id}${c.imaging != null ? " imaging" : ""}`),
    textposition: "top right", marker: {symbol: "triangle-up", size: 12, color: cams.map((c) => c.state === "up" ? colourOf(c.id) : "#9aa0a6"),
      line: {color: "#1d2330", width: 1}}});
  for (const t of tr.targets) {
    const [xs, ys] = circle(t.x_m, t.y_m, 2 * t.sd_m);
    traces.push({type: "scatter", mode: "lines", x: xs, y: ys, line: {color: "#d62728", width: 1}, hoverinfo: "skip",
      showlegend: false});
  }
  traces.push({type: "scatter", mode: "markers+text", name: "targets (2σ circles)", x: tr.targets.map((t) => t.x_m),
    y: tr.targets.map((t) => t.y_m), text: tr.targets.map((t) => `0x${t.id.toString(16)}`), textposition: "bottom center",
    hovertext: tr.targets.map((t) => `target 0x${t.id.toString(16)}: σ ${t.sd_m.toFixed(2)} m, ` +
      `v ${Math.hypot(t.vx_m_s, t.vy_m_s).toFixed(2)} m/s`), hoverinfo: "text",
    marker: {size: 8, color: "#d62728"}});
  const div = document.getElementById("topview");
  div.dataset.cameras = tr.cameras.length;
  div.dataset.targets = tr.targets.length;
  document.getElementById("tracking-note").textContent =
    `(targets as camera ${tr.source} holds them at image ${tr.cycle ?? "-"}; fields of view at each head's reached setting)`;
  const layout = {uirevision: "top", margin: {l: 50, r: 10, t: 10, b: 40}, xaxis: {title: {text: "x m"}},
    yaxis: {title: {text: "y m"}, scaleanchor: "x", scaleratio: 1}, legend: {orientation: "h", y: -0.15}};
  if (tr.extent_m) {
    layout.xaxis.range = [tr.extent_m[0][0] - 2, tr.extent_m[0][1] + 2];
    layout.yaxis.range = [tr.extent_m[1][0] - 2, tr.extent_m[1][1] + 2];
  }
  return Plotly.react(div, traces, layout, {displaylogo: false, responsive: true});
}

// ------------------------------------------------------------------------------------------------
// A panel is drawn again only when its part of the document changed: most polls change the table's counters
// and nothing else, and a WebGL scene redrawn for nothing holds the page's main thread longest.
const drawnKeys = {};
function changed(panel, ...parts) {
  const key = JSON.stringify(parts);
  if (drawnKeys[panel] === key) return false;
  drawnKeys[panel] = key;
  return true;
}

// each panel's last draw time (ms, the synchronous part), for the benchmark
ui.panelMs = {};
async function timed(name, f) {
  const t0 = performance.now();
  const r = f();
  ui.panelMs[name] = performance.now() - t0;
  return r;
}

async function render(doc) {
  ui.doc = doc;
  timed("summary", () => renderSummary(doc));
  timed("table", () => renderTable(doc));
  if (changed("coverage", doc.coverage, doc.guidance)) timed("coverage", () => renderCoverage(doc));
  if (changed("graphs", doc.graphs)) timed("graphs", () => renderGraphs(doc));
  const scale = document.getElementById("ellipsoid-scale").value;
  await Promise.all([changed("scene", doc.scene, scale) ? timed("scene", () => renderScene(doc)) : null,
    timed("history", () => renderHistory(doc)),
    changed("tracking", doc.tracking) ? timed("tracking", () => renderTracking(doc)) : null]);
  for (const p of document.querySelectorAll("section.panel")) p.dataset.version = doc.version;
}

document.getElementById("ellipsoid-scale").addEventListener("change", () => {
  if (ui.doc && changed("scene", ui.doc.scene, document.getElementById("ellipsoid-scale").value)) renderScene(ui.doc);
});
connect();
