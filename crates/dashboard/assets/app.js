// The AirSwarm dashboard: draws each WebSocket snapshot and turns buttons into the documented
// HTTP actions. No libraries: it must work with no internet.
"use strict";

const COLOURS = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf"];
const TRAIL = 900; // points per drone, about a minute at 15 Hz
const trails = new Map();
let last = null;
let updates = 0;
// What the last frame drew where, per canvas (canvas pixels), for tests and debugging.
const marks = {};
window.__airswarm = { updates: () => updates, snapshot: () => last, marks: () => marks };

// A token given in the URL (#token=...) or typed in is kept for this browser.
const fromHash = new URLSearchParams(location.hash.slice(1)).get("token");
if (fromHash) localStorage.setItem("airswarm-token", fromHash);
const tokenInput = document.getElementById("token");
tokenInput.value = localStorage.getItem("airswarm-token") || "";
tokenInput.addEventListener("change", () => localStorage.setItem("airswarm-token", tokenInput.value.trim()));

async function action(path, body) {
  const answer = document.getElementById("answer");
  const headers = { "Content-Type": "application/json" };
  const token = tokenInput.value.trim();
  if (token) headers["Authorization"] = "Bearer " + token;
  answer.textContent = path.replace("/api/", "") + "…";
  try {
    const r = await fetch(path, { method: "POST", headers, body: JSON.stringify(body) });
    const j = await r.json().catch(() => ({}));
    answer.textContent = r.ok ? path.replace("/api/", "") + ": " + JSON.stringify(j.results || j.started || "ok") : "refused: " + (j.error || r.status);
    return j;
  } catch (e) {
    answer.textContent = "no answer: " + e;
  }
}

// Motors off makes the drones fall: an emergency button fires only when held for HOLD_MS (mouse,
// touch, or Space/Enter held down), so that one misclick cannot drop the swarm. The HTTP
// endpoint itself stays immediate.
const HOLD_MS = 1000;
function holdToConfirm(b, fire) {
  let timer = null, started = 0;
  const progress = () => {
    if (timer === null) return;
    b.style.setProperty("--held", Math.min(100, (100 * (performance.now() - started)) / HOLD_MS) + "%");
    requestAnimationFrame(progress);
  };
  const start = () => {
    if (timer !== null) return;
    started = performance.now();
    b.classList.add("holding");
    timer = setTimeout(() => { cancel(); fire(); }, HOLD_MS);
    requestAnimationFrame(progress);
  };
  const cancel = () => {
    if (timer !== null) clearTimeout(timer);
    timer = null;
    b.classList.remove("holding");
    b.style.removeProperty("--held");
  };
  b.addEventListener("pointerdown", (e) => { if (e.button === 0) start(); });
  for (const ev of ["pointerup", "pointerleave", "pointercancel", "blur"]) b.addEventListener(ev, cancel);
  b.addEventListener("keydown", (e) => { if ((e.key === " " || e.key === "Enter") && !e.repeat) { e.preventDefault(); start(); } });
  b.addEventListener("keyup", (e) => { if (e.key === " " || e.key === "Enter") cancel(); });
  b.addEventListener("click", () => {
    if (timer === null) document.getElementById("answer").textContent = "emergency: hold the button for " + HOLD_MS / 1000 + " s (motors off, the drones fall)";
  });
  b.title = "hold for " + HOLD_MS / 1000 + " s: motors off, the drones fall";
}

const all = { drones: "all" };
document.getElementById("takeoff-all").onclick = () => action("/api/takeoff", all);
document.getElementById("land-all").onclick = () => action("/api/land", all);
document.getElementById("stop-all").onclick = () => action("/api/stop", all);
holdToConfirm(document.getElementById("emergency-all"), () => action("/api/emergency", all));
document.getElementById("start-uploaded").onclick = () => action("/api/start", all);
document.getElementById("letters-start").onclick = () =>
  action("/api/letters", { drones: "all", letters: document.getElementById("letters").value });

const gainsForm = document.getElementById("gains");
async function loadGains() {
  const g = await (await fetch("/api/gains")).json();
  for (let i = 0; i < 4; i++) {
    gainsForm.elements["kp" + i].value = g.kp[i];
    gainsForm.elements["kd" + i].value = g.kd[i];
  }
  for (const k of ["alpha", "beta", "max_speed_m_s"]) gainsForm.elements[k].value = g[k];
}
gainsForm.onsubmit = async (ev) => {
  ev.preventDefault();
  const num = (n) => Number(gainsForm.elements[n].value);
  await action("/api/gains", {
    kp: [0, 1, 2, 3].map((i) => num("kp" + i)),
    kd: [0, 1, 2, 3].map((i) => num("kd" + i)),
    alpha: num("alpha"), beta: num("beta"), max_speed_m_s: num("max_speed_m_s"),
  });
  loadGains();
};
loadGains().catch(() => {});

function fmt(v, digits) {
  return v === null || v === undefined ? "–" : Number(v).toFixed(digits);
}

function cell(tr, cls) {
  const td = document.createElement("td");
  if (cls) td.className = cls;
  tr.appendChild(td);
  return td;
}

function button(td, label, cls) {
  const b = document.createElement("button");
  b.textContent = label;
  if (cls) b.className = cls;
  td.appendChild(b);
  return b;
}

// One row per drone, built once and updated in place: a button under the pointer (an emergency
// being held) must not be replaced by the next update.
const rows = new Map();
function row(d, i) {
  let r = rows.get(d.id);
  if (r) return r;
  const tr = document.createElement("tr");
  tr.dataset.id = d.id;
  const c = {};
  for (const [k, cls] of [["id"], ["link"], ["mode", "mode"], ["battery", "num battery"], ["height", "num"], ["temp", "num"],
    ["rtt", "num"], ["loss", "num"], ["hz", "num"], ["source", "source"], ["age", "num"], ["position", "num position"], ["video"], ["act", "act"]]) c[k] = cell(tr, cls);
  c.id.textContent = d.id;
  c.id.title = d.family + " at " + d.address;
  c.id.style.color = COLOURS[i % COLOURS.length];
  const one = { drones: [d.id] };
  button(c.act, "Takeoff").onclick = () => action("/api/takeoff", one);
  button(c.act, "Land").onclick = () => action("/api/land", one);
  holdToConfirm(button(c.act, "Emergency", "danger"), () => action("/api/emergency", one));
  r = { tr, c, video: null };
  rows.set(d.id, r);
  return r;
}

function table(s) {
  const body = document.querySelector("#drones tbody");
  s.drones.forEach((d, i) => {
    const { c } = row(d, i);
    c.link.textContent = d.link;
    c.link.className = "link-" + d.link;
    c.mode.textContent = d.mode === "off" ? (d.height_m > 0.1 ? "flying (no control)" : "on the ground") : d.mode;
    c.battery.textContent = d.battery_pct === null ? "–" : String(d.battery_pct);
    c.height.textContent = fmt(d.height_m, 2);
    c.temp.textContent = d.temp_low_c === null ? "–" : d.temp_low_c + "–" + d.temp_high_c;
    c.rtt.textContent = fmt(d.rtt_ms, 1);
    c.loss.textContent = (100 * d.reply_loss).toFixed(1) + " %";
    c.hz.textContent = fmt(d.state_hz, 1);
    c.source.textContent = d.pose_source;
    if (d.pose_frames !== null) {
      const q = document.createElement("div");
      q.className = "quality";
      q.textContent = (100 * d.pose_localized_share).toFixed(0) + " % of " + d.pose_frames + " · " + d.pose_inliers_mean.toFixed(0) + " inliers";
      c.source.appendChild(q);
    }
    c.age.textContent = fmt(d.pose_age_ms, 0);
    const xyz = (p) => p.map((v) => v.toFixed(2)).join(", ");
    c.position.textContent = d.position_m ? xyz(d.position_m) : "–";
    if (d.position_m && d.truth_m) {
      // On a line of its own, so that the table fits a 1280 px screen.
      const off = Math.hypot(...d.position_m.map((v, k) => v - d.truth_m[k]));
      const truth = document.createElement("div");
      truth.className = "truth";
      truth.textContent = " (truth " + xyz(d.truth_m) + ", " + (100 * off).toFixed(1) + " cm off)";
      c.position.appendChild(truth);
    }
    const r = rows.get(d.id);
    if (d.video) {
      if (!(r.video instanceof HTMLImageElement)) {
        r.video = document.createElement("img");
        r.video.width = 96;
        c.video.replaceChildren(r.video);
      }
      if (r.video.src !== d.video) r.video.src = d.video;
    } else if (r.video === null || r.video instanceof HTMLImageElement) {
      r.video = document.createElement("div");
      r.video.className = "thumb";
      r.video.textContent = "no video";
      c.video.replaceChildren(r.video);
    }
  });
  const ids = new Set(s.drones.map((d) => d.id));
  for (const id of rows.keys()) if (!ids.has(id)) rows.delete(id);
  const want = s.drones.map((d) => rows.get(d.id).tr);
  if (want.length !== body.children.length || want.some((tr, k) => body.children[k] !== tr)) body.replaceChildren(...want);
}

// Every point drawn for these drones (pose, truth, uploaded path, trail).
function pointsOf(drones) {
  let pts = [];
  for (const d of drones) {
    if (d.position_m) pts.push(d.position_m);
    if (d.truth_m) pts.push(d.truth_m);
    if (d.path_m) pts = pts.concat(d.path_m);
    pts = pts.concat(trails.get(d.id) || []);
  }
  return pts;
}

function fenceCorners(s) {
  if (!s.geofence) return [];
  const a = s.geofence.min_m, b = s.geofence.max_m, c = [];
  for (const x of [a[0], b[0]]) for (const y of [a[1], b[1]]) for (const z of [a[2], b[2]]) c.push([x, y, z]);
  return c;
}

// The projected extent of `pts`, 0.3 m round it: [x0, x1, y0, y1].
function extent(pts, project) {
  if (pts.length === 0) pts = [[-1, -1, 0], [1, 1, 1]];
  const p = pts.map(project);
  const xs = p.map((q) => q[0]), ys = p.map((q) => q[1]);
  return [Math.min(...xs) - 0.3, Math.max(...xs) + 0.3, Math.min(...ys) - 0.3, Math.max(...ys) + 0.3];
}

// Draws the drones in `canvas` with one scale. `split` gives each drone a panel of its own, side
// by side, sharing the vertical axis: upright letters seen from the front would otherwise lie on
// top of each other (drones side by side in y fly theirs over the same x), as the report draws
// its front view.
function view(canvas, s, project, floor, split) {
  const g = canvas.getContext("2d");
  const W = canvas.width, H = canvas.height, M = 30;
  const groups = split && s.drones.length > 1 ? s.drones.map((d) => [d]) : [s.drones];
  const PW = (W - 2 * M) / groups.length;
  const fence = fenceCorners(s);
  let boxes;
  if (groups.length === 1) {
    boxes = [extent(pointsOf(s.drones).concat(fence), project)];
  } else {
    boxes = groups.map((ds) => extent(pointsOf(ds), project));
    const all = extent(pointsOf(s.drones).concat(fence), project);
    boxes = boxes.map((b) => [b[0], b[1], all[2], all[3]]);
  }
  const k = Math.min(...boxes.map(([x0, x1, y0, y1]) => Math.min(PW / (x1 - x0), (H - 2 * M) / (y1 - y0))));
  const drawn = (marks[canvas.id] = { px_per_m: k, panels: groups.length, marks: [] });
  g.clearRect(0, 0, W, H);
  groups.forEach((ds, n) => {
    const [x0, x1, y0] = boxes[n];
    const left = M + n * PW + (PW - (x1 - x0) * k) / 2;
    const px = (p) => { const q = project(p); return [left + (q[0] - x0) * k, H - M - (q[1] - y0) * k]; };
    const line = (pts, colour, dash, width) => {
      if (pts.length < 2) return;
      g.beginPath();
      g.setLineDash(dash);
      g.strokeStyle = colour;
      g.lineWidth = width;
      pts.forEach((p, i) => { const [x, y] = px(p); i ? g.lineTo(x, y) : g.moveTo(x, y); });
      g.stroke();
      g.setLineDash([]);
    };
    g.save();
    g.beginPath();
    g.rect(groups.length === 1 ? 0 : M + n * PW, 0, groups.length === 1 ? W : PW, H);
    g.clip();
    if (floor) {
      // Floor grid every 0.5 m over the fence or the data.
      const a = s.geofence ? s.geofence.min_m : [-2, -2, 0], b = s.geofence ? s.geofence.max_m : [2, 2, 2];
      for (let x = Math.floor(a[0] * 2) / 2; x <= b[0] + 1e-9; x += 0.5) line([[x, a[1], 0], [x, b[1], 0]], "#e4e4e4", [], 1);
      for (let y = Math.floor(a[1] * 2) / 2; y <= b[1] + 1e-9; y += 0.5) line([[a[0], y, 0], [b[0], y, 0]], "#e4e4e4", [], 1);
    }
    if (s.geofence) {
      // The fence's twelve edges: from above or the front they fall onto a rectangle.
      const a = s.geofence.min_m, b = s.geofence.max_m;
      const box = (z) => [[a[0], a[1], z], [b[0], a[1], z], [b[0], b[1], z], [a[0], b[1], z], [a[0], a[1], z]];
      line(box(a[2]), "#999", [3, 3], 1);
      line(box(b[2]), "#bbb", [3, 3], 1);
      for (const x of [a[0], b[0]]) for (const y of [a[1], b[1]]) line([[x, y, a[2]], [x, y, b[2]]], "#bbb", [3, 3], 1);
    }
    for (const d of ds) {
      const i = s.drones.indexOf(d);
      const c = COLOURS[i % COLOURS.length];
      if (groups.length > 1) {
        g.fillStyle = c;
        g.fillText(d.id, M + n * PW + 4, 14);
      }
      if (d.path_m) line(d.path_m, "#333", [6, 4], 1.2);
      line(trails.get(d.id) || [], c, [], 1.6);
      if (d.reference_m) {
        const [x, y] = px(d.reference_m);
        g.strokeStyle = "#333";
        g.strokeRect(x - 4, y - 4, 8, 8);
      }
      if (d.truth_m) {
        // The truth as a ring beside the pose the drone flies on (a dot).
        const [x, y] = px(d.truth_m);
        g.strokeStyle = c;
        g.lineWidth = 1.5;
        g.beginPath();
        g.arc(x, y, 9, 0, 2 * Math.PI);
        g.stroke();
        drawn.marks.push({ kind: "truth", id: d.id, panel: n, x, y, r: 9, colour: c });
      }
      if (d.position_m) {
        const [x, y] = px(d.position_m);
        drawn.marks.push({ kind: "pose", id: d.id, panel: n, x, y, r: 6, colour: c });
        g.fillStyle = c;
        g.beginPath();
        g.arc(x, y, 6, 0, 2 * Math.PI);
        g.fill();
        g.fillText(d.id, x + 8, y - 8);
      }
    }
    g.restore();
    if (n > 0) {
      g.strokeStyle = "#ddd";
      g.beginPath();
      g.moveTo(M + n * PW, 20);
      g.lineTo(M + n * PW, H - 24);
      g.stroke();
    }
  });
  // A 1 m scale bar (one scale for every panel, and x has the same scale in every projection).
  g.strokeStyle = "#555";
  g.fillStyle = "#555";
  g.beginPath();
  g.moveTo(M, H - 12);
  g.lineTo(M + k, H - 12);
  g.stroke();
  g.fillText("1 m", M + k + 4, H - 8);
}

// The plan view is the one the server chose (`plan_view`, by the rule the report's plots use):
// from the front (x-z) for an upright formation, from above (x-y) where that shows the paths.
const PLAN = {
  front: { project: (p) => [p[0], p[2]], split: true, caption: "front view (x right, z up), a panel per drone" },
  top: { project: (p) => [p[0], p[1]], split: false, caption: "top view (x right, y up)" },
};
const isoView = (p) => [p[0] + 0.49 * p[1], p[2] + 0.34 * p[1]];

function draw(s) {
  for (const d of s.drones) {
    if (!d.position_m) continue;
    const t = trails.get(d.id) || [];
    t.push(d.position_m);
    if (t.length > TRAIL) t.shift();
    trails.set(d.id, t);
  }
  table(s);
  const plan = PLAN[s.plan_view] || PLAN.top;
  view(document.getElementById("plan"), s, plan.project, false, plan.split);
  marks.plan.view = s.plan_view;
  document.getElementById("plan-caption").textContent = plan.caption;
  view(document.getElementById("iso"), s, isoView, true, false);
  document.getElementById("clock").textContent = s.t_s.toFixed(1) + " s";
  document.getElementById("token-box").hidden = !s.token_required;
  const refused = Object.values(s.refused || {}).reduce((a, b) => a + b, 0);
  const badge = document.getElementById("refused");
  badge.hidden = refused === 0;
  badge.textContent = refused + " refused from other sites";
  badge.title = Object.entries(s.refused || {}).map(([k, n]) => k + ": " + n).join(", ");
  const workers = s.workers || [];
  const wbox = document.getElementById("workers");
  wbox.hidden = workers.length === 0;
  wbox.querySelector("tbody").replaceChildren(...workers.map((w) => {
    const tr = document.createElement("tr");
    for (const v of [w.name, w.drones.join(", ") || "-", w.pictures_per_s.toFixed(1),
      (100 * w.busy).toFixed(0) + " %", w.pose_age_ms_p50.toFixed(0)]) {
      const td = document.createElement("td");
      td.textContent = v;
      tr.append(td);
    }
    return tr;
  }));
  const ev = document.getElementById("events");
  ev.replaceChildren(...s.events.slice().reverse().map((e) => { const li = document.createElement("li"); li.textContent = e; return li; }));
}

let window_start = performance.now(), window_count = 0;
function connect() {
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
  const badge = document.getElementById("link");
  ws.onopen = () => { badge.textContent = "live"; badge.className = "badge on"; };
  ws.onmessage = (m) => {
    last = JSON.parse(m.data);
    updates++;
    window_count++;
    const now = performance.now();
    if (now - window_start > 1000) {
      document.getElementById("rate").textContent = (1000 * window_count / (now - window_start)).toFixed(0) + " updates/s";
      window_start = now;
      window_count = 0;
    }
    draw(last);
  };
  ws.onclose = () => { badge.textContent = "reconnecting"; badge.className = "badge off"; setTimeout(connect, 1000); };
}
connect();
