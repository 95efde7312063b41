// The live page: Server-Sent Events from "api/events" (relative: BlueOS serves the page
// under a path prefix), a canvas map in the local NED frame (x north up, y east right) and
// strip charts drawn here, with no library.
"use strict";

const S = { info: null, cols: {}, rows: [], count: 0, targets: [], engagement: {}, notices: [] };
const WINDOW_S = 60; // seconds of history the strip charts show
const COLORS = { boat: "#1565c0", trail: "#1e88e5", path: "#7a8793", rmin: "#c62828",
  guard: "#ef6c00", plan: "#f9a825", ais: "#6d4c41", grid: "#e3e8ee", axis: "#55606c" };

function col(name) { return S.cols[name]; }
function last(name) { const r = S.rows[S.rows.length - 1]; return r ? r[col(name)] : null; }
function fmt(v, digits, unit) { return v === null || v === undefined ? "-" : v.toFixed(digits) + (unit ? " " + unit : ""); }

function onUpdate(msg) {
  if (msg.info) {
    S.info = msg.info;
    S.rows = [];
    document.getElementById("mission").textContent = "USV Companion: " + msg.info.mission +
      " (" + msg.info.safety + ")";
    document.getElementById("operator").hidden = !msg.info.control;
  }
  msg.columns.forEach((c, i) => { S.cols[c] = i; });
  S.rows.push(...msg.samples);
  const keep = S.info ? S.info.history_s : 120;
  const tNow = last("t");
  if (tNow !== null) {
    let cut = 0;
    while (cut < S.rows.length && (S.rows[cut][col("t")] < tNow - keep || S.rows[cut][col("t")] > tNow)) cut++;
    if (cut) S.rows.splice(0, cut);
  }
  S.count = msg.count;
  S.targets = msg.targets;
  S.engagement = msg.engagement;
  S.notices = msg.notices;
  render();
}

function render() {
  renderHeader();
  renderReadout();
  drawMap();
  drawCharts();
}

function renderHeader() {
  const e = S.engagement;
  const phase = document.getElementById("phase");
  let label = e.phase || "-";
  if (e.paused) label += " (paused)";
  if (e.phase === "faulted") label = "FAILSAFE: " + (e.fault || "");
  phase.textContent = label;
  phase.className = "badge " + (e.phase || "");
  document.getElementById("status").textContent = e.status || "";
  document.getElementById("link").textContent = (e.link_ok ? "link ok" : "no link") + ", " +
    (e.armed ? "armed" : "disarmed") + ", mode " + (e.mode || "-") + ", preflight " + (e.preflight || "-");
  const list = document.getElementById("notices");
  list.innerHTML = "";
  for (const n of S.notices.slice().reverse()) {
    const li = document.createElement("li");
    li.textContent = (n.t === null ? "" : "t " + n.t.toFixed(1) + " s: ") + n.text;
    li.className = n.severity <= 2 ? "crit" : n.severity <= 4 ? "warn" : "";
    list.appendChild(li);
  }
}

function renderReadout() {
  const r = document.getElementById("readout");
  const set = (id, text) => { document.getElementById(id).textContent = text; };
  r.dataset.count = S.count;
  set("r-count", String(S.count));
  if (!S.rows.length) return;
  const v = (n) => last(n);
  r.dataset.t = v("t"); r.dataset.x = v("x"); r.dataset.y = v("y");
  r.dataset.distance = v("nearest_distance"); r.dataset.error = v("tracking_error");
  set("r-t", fmt(v("t"), 2, "s"));
  set("r-x", fmt(v("x"), 2, "m"));
  set("r-y", fmt(v("y"), 2, "m"));
  set("r-psi", fmt(v("psi") * 180 / Math.PI, 1, "deg"));
  set("r-distance", fmt(v("nearest_distance"), 2, "m"));
  set("r-clearance", fmt(v("clearance"), 2, "m"));
  set("r-error", fmt(v("tracking_error"), 2, "m"));
  set("r-filter", (v("filter_active") ? "ON" : "off") + (v("guard_active") ? ", guard ON" : ""));
}

// ---------------------------------------------------------------------------- map

function mapBounds() {
  let n0 = Infinity, n1 = -Infinity, e0 = Infinity, e1 = -Infinity;
  const add = (n, e, r) => { n0 = Math.min(n0, n - r); n1 = Math.max(n1, n + r);
    e0 = Math.min(e0, e - r); e1 = Math.max(e1, e + r); };
  if (S.info) for (const [n, e] of S.info.path) add(n, e, 0);
  for (const row of S.rows) add(row[col("x")], row[col("y")], 0);
  for (const t of S.targets) add(t.x, t.y, Math.max(t.r_min, t.plan_radius || 0));
  if (!isFinite(n0)) { n0 = -10; n1 = 10; e0 = -10; e1 = 10; }
  const pad = 0.08 * Math.max(n1 - n0, e1 - e0, 10);
  return [n0 - pad, n1 + pad, e0 - pad, e1 + pad];
}

function niceStep(span, ticks) {
  const raw = span / ticks, p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return m * p;
  return 10 * p;
}

function drawMap() {
  const c = document.getElementById("map"), g = c.getContext("2d");
  const W = c.width, H = c.height, M = 36;
  const [n0, n1, e0, e1] = mapBounds();
  const scale = Math.min((W - 2 * M) / (e1 - e0), (H - 2 * M) / (n1 - n0));
  const ec = (e0 + e1) / 2, nc = (n0 + n1) / 2;
  const px = (e) => W / 2 + (e - ec) * scale; // east to the right
  const py = (n) => H / 2 - (n - nc) * scale; // north up
  g.clearRect(0, 0, W, H);
  // grid with metre labels
  const step = niceStep((W - 2 * M) / scale, 6);
  g.font = "11px system-ui"; g.lineWidth = 1;
  for (let e = Math.ceil((ec - W / 2 / scale) / step) * step; px(e) < W; e += step) {
    g.strokeStyle = COLORS.grid; g.beginPath(); g.moveTo(px(e), 0); g.lineTo(px(e), H); g.stroke();
    g.fillStyle = COLORS.axis; g.fillText(e.toFixed(0), px(e) + 2, H - 4);
  }
  for (let n = Math.ceil((nc - H / 2 / scale) / step) * step; py(n) > 0; n += step) {
    g.strokeStyle = COLORS.grid; g.beginPath(); g.moveTo(0, py(n)); g.lineTo(W, py(n)); g.stroke();
    g.fillStyle = COLORS.axis; g.fillText(n.toFixed(0), 2, py(n) - 2);
  }
  g.fillStyle = COLORS.axis;
  g.fillText("east y (m) →", W - 84, H - 18);
  g.fillText("↑ north x (m)", 40, 32);
  // planned path
  if (S.info) {
    g.strokeStyle = COLORS.path; g.setLineDash([6, 4]); g.lineWidth = 1.5; g.beginPath();
    S.info.path.forEach(([n, e], i) => (i ? g.lineTo(px(e), py(n)) : g.moveTo(px(e), py(n))));
    g.stroke(); g.setLineDash([]);
  }
  // targets and their circles
  const circle = (t, r, color, dash, width) => {
    g.strokeStyle = color; g.setLineDash(dash); g.lineWidth = width; g.beginPath();
    g.arc(px(t.y), py(t.x), r * scale, 0, 2 * Math.PI); g.stroke(); g.setLineDash([]);
  };
  for (const t of S.targets) {
    const ais = t.kind === "ais";
    if (t.plan_radius) circle(t, t.plan_radius, COLORS.plan, [2, 3], 1.5);
    if (t.guard_radius) circle(t, t.guard_radius, COLORS.guard, [6, 3], 1.5);
    circle(t, t.r_min, ais ? COLORS.ais : COLORS.rmin, [], 2);
    g.fillStyle = ais ? COLORS.ais : COLORS.rmin;
    g.beginPath(); g.arc(px(t.y), py(t.x), 4, 0, 2 * Math.PI); g.fill();
    g.strokeStyle = g.fillStyle; g.lineWidth = 1.5; g.beginPath(); g.moveTo(px(t.y), py(t.x));
    g.lineTo(px(t.y + 3 * t.vy), py(t.x + 3 * t.vx)); g.stroke(); // 3 s of its velocity
    g.fillText(t.name + (ais ? " (AIS)" : ""), px(t.y) + 6, py(t.x) - 6);
  }
  // trail and boat
  if (S.rows.length) {
    g.strokeStyle = COLORS.trail; g.lineWidth = 2; g.beginPath();
    S.rows.forEach((r, i) => (i ? g.lineTo(px(r[col("y")]), py(r[col("x")])) : g.moveTo(px(r[col("y")]), py(r[col("x")]))));
    g.stroke();
    const x = last("x"), y = last("y"), psi = last("psi");
    const L = Math.max(10, 2.5 * scale); // the WAM-V is about 5 m: drawn to scale when large enough
    g.save(); g.translate(px(y), py(x)); g.rotate(psi); // psi from north, clockwise
    g.fillStyle = COLORS.boat; g.beginPath();
    g.moveTo(0, -L); g.lineTo(0.45 * L, 0.7 * L); g.lineTo(-0.45 * L, 0.7 * L); g.closePath(); g.fill();
    g.restore();
  }
  // legend and scale
  const items = [["planned path", COLORS.path, [6, 4]], ["trail", COLORS.trail, []],
    ["r_min", COLORS.rmin, []], ["guard circle (robust)", COLORS.guard, [6, 3]],
    ["plan circle (robust)", COLORS.plan, [2, 3]], ["other AIS", COLORS.ais, []]];
  g.fillStyle = "rgba(255,255,255,0.85)"; g.fillRect(W - 178, 6, 172, 16 * items.length + 8);
  items.forEach(([name, color, dash], i) => {
    const yy = 20 + 16 * i;
    g.strokeStyle = color; g.setLineDash(dash); g.lineWidth = 2; g.beginPath();
    g.moveTo(W - 170, yy - 4); g.lineTo(W - 140, yy - 4); g.stroke(); g.setLineDash([]);
    g.fillStyle = "#1d2733"; g.fillText(name, W - 134, yy);
  });
  g.fillText("grid " + step + " m", 40, 16);
  c.dataset.frames = String(Number(c.dataset.frames) + 1);
}

// ------------------------------------------------------------------------- charts

const CHARTS = [
  { id: "c-distance", title: "distance to nearest target and clearance to its r_min", unit: "m",
    series: [["nearest_distance", "distance", "#1565c0"], ["clearance", "clearance", "#2e7d32"]],
    zero: true, limits: () => [[0, "r_min reached (clearance 0)"]] },
  { id: "c-error", title: "tracking error", unit: "m",
    series: [["tracking_error", "||x - x_d||", "#6a1b9a"]], zero: true, limits: () => [] },
  { id: "c-switching", title: "safety filter switching (on when I > J)", unit: "",
    series: [["filter_active", "filter on", "#c62828"], ["guard_active", "guard on", "#ef6c00"]],
    range: [-0.1, 1.1], limits: () => [] },
  { id: "c-tau_x", title: "surge force tau_x", unit: "N",
    series: [["tau_x", "tau_x applied", "#00838f"], ["tau_x_cmd", "commanded", "#90a4ae"]],
    limits: () => S.info ? [[S.info.tau_x_max_n, "limit +" + S.info.tau_x_max_n + " N"],
      [-S.info.tau_x_max_n, "limit -" + S.info.tau_x_max_n + " N"]] : [] },
  { id: "c-tau_psi", title: "yaw moment tau_psi", unit: "N m",
    series: [["tau_psi", "tau_psi applied", "#ad1457"], ["tau_psi_cmd", "commanded", "#90a4ae"]],
    limits: () => S.info ? [[S.info.tau_psi_max_nm, "limit +" + S.info.tau_psi_max_nm + " N m"],
      [-S.info.tau_psi_max_nm, "limit -" + S.info.tau_psi_max_nm + " N m"]] : [] },
];

function drawCharts() {
  const tNow = last("t");
  const t1 = tNow === null ? WINDOW_S : Math.max(tNow, WINDOW_S);
  const t0 = t1 - WINDOW_S;
  const rows = S.rows.filter((r) => r[col("t")] >= t0);
  for (const ch of CHARTS) drawChart(ch, rows, t0, t1);
}

function drawChart(ch, rows, t0, t1) {
  const c = document.getElementById(ch.id), g = c.getContext("2d");
  const W = c.width, H = c.height, L = 64, R = 10, T = 20, B = 20;
  g.clearRect(0, 0, W, H);
  const limits = ch.limits();
  let lo = Infinity, hi = -Infinity;
  for (const r of rows) for (const [name] of ch.series) {
    const v = r[col(name)]; if (v !== null) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  }
  for (const [v] of limits) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
  if (ch.zero) lo = Math.min(lo, 0);
  if (ch.range) [lo, hi] = ch.range;
  if (!isFinite(lo)) { lo = 0; hi = 1; }
  if (hi - lo < 1e-9) { hi += 1; lo -= 1; }
  const pad = 0.05 * (hi - lo); lo -= ch.range ? 0 : pad; hi += ch.range ? 0 : pad;
  const X = (t) => L + (t - t0) / (t1 - t0) * (W - L - R);
  const Y = (v) => T + (hi - v) / (hi - lo) * (H - T - B);
  g.font = "11px system-ui"; g.lineWidth = 1;
  const step = niceStep(hi - lo, 5);
  for (let v = Math.ceil(lo / step) * step; v <= hi; v += step) {
    g.strokeStyle = COLORS.grid; g.beginPath(); g.moveTo(L, Y(v)); g.lineTo(W - R, Y(v)); g.stroke();
    g.fillStyle = COLORS.axis; g.textAlign = "right";
    g.fillText((Math.abs(step) >= 1 ? v.toFixed(0) : v.toFixed(2)) + (ch.unit ? " " + ch.unit : ""), L - 4, Y(v) + 4);
  }
  g.textAlign = "center";
  for (let t = Math.ceil(t0 / 10) * 10; t <= t1; t += 10) {
    g.strokeStyle = COLORS.grid; g.beginPath(); g.moveTo(X(t), T); g.lineTo(X(t), H - B); g.stroke();
    g.fillStyle = COLORS.axis; g.fillText(t.toFixed(0) + " s", X(t), H - 6);
  }
  g.textAlign = "left";
  for (const [v, label] of limits) {
    g.strokeStyle = COLORS.rmin; g.setLineDash([5, 4]); g.beginPath();
    g.moveTo(L, Y(v)); g.lineTo(W - R, Y(v)); g.stroke(); g.setLineDash([]);
    g.fillStyle = COLORS.rmin; g.fillText(label, L + 4, Y(v) + (v > 0 ? 12 : -3));
  }
  for (const [name, , color] of ch.series.slice().reverse()) {
    g.strokeStyle = color; g.lineWidth = 1.6; g.beginPath();
    let pen = false;
    for (const r of rows) {
      const v = r[col(name)];
      if (v === null) { pen = false; continue; }
      if (pen) g.lineTo(X(r[col("t")]), Y(v)); else { g.moveTo(X(r[col("t")]), Y(v)); pen = true; }
    }
    g.stroke();
  }
  g.fillStyle = "#1d2733"; g.font = "600 12px system-ui"; g.fillText(ch.title, L, 14);
  g.font = "11px system-ui";
  let x = W - R;
  for (const [name, label, color] of ch.series.slice().reverse()) {
    const v = last(name);
    const text = label + (v === null ? "" : " " + v.toFixed(Math.abs(v) >= 100 ? 0 : 2));
    x -= g.measureText(text).width + 26;
    g.fillStyle = color; g.fillRect(x, 6, 16, 3);
    g.fillStyle = "#1d2733"; g.fillText(text, x + 20, 12);
  }
  c.dataset.last = JSON.stringify(ch.series.map(([name]) => last(name)));
}

// ----------------------------------------------------------------------- operator

function operator(action) {
  const token = document.getElementById("token").value;
  const out = document.getElementById("operator-result");
  fetch("api/" + action, { method: "POST", headers: { "X-Operator-Token": token } })
    .then((r) => r.json().then((j) => { out.textContent = r.ok ? action + ": sent" : j.error; }))
    .catch((e) => { out.textContent = String(e); });
}
document.getElementById("pause").addEventListener("click", () => operator("pause"));
document.getElementById("continue").addEventListener("click", () => operator("continue"));

const events = new EventSource("api/events");
events.onmessage = (ev) => onUpdate(JSON.parse(ev.data));
events.onerror = () => {
  const phase = document.getElementById("phase");
  phase.textContent = "disconnected"; phase.className = "badge";
};
render();
