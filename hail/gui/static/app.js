// The HAIL page: a live map in local metres (x east, y north), a table per vehicle, the run's
// recorded variables, operator controls. Everything arrives over one WebSocket (/ws): a hello
// (the scene), then batches of what changed; commands go back over it and get a reply each.
"use strict";

const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf", "#7f7f7f", "#bcbd22"];
const TRAIL_POINTS = 600;
const CONTACT_SHOW_MS = 1500;
const PLOT_POINTS = 600;

const hail = window.hail = {
  scene: null, mode: "live", clock: {}, t: 0, vehicles: {}, order: [], selected: null,
  variables: {}, contacts: [], batches: 0, replies: [], replay: null, ended: false,
  view: { cx: 0, cy: 0, scale: 20 }, // metres at the canvas centre, pixels per metre
};
let ws = null, nextId = 1, dirty = true, rateSample = null;
const pending = {};  // command id -> vehicle id
const $ = (id) => document.getElementById(id);
const canvas = $("map"), ctx = canvas.getContext("2d");

// ---- the connection -------------------------------------------------------------------
function connect() {
  const q = new URLSearchParams(location.search);
  const token = q.get("token");
  const url = `ws://${location.host}/ws` + (token ? `?token=${encodeURIComponent(token)}` : "");
  ws = new WebSocket(url);
  ws.onopen = () => { $("conn").textContent = "connected"; $("conn").className = "ok"; };
  ws.onclose = () => {
    $("conn").textContent = hail.ended ? "run ended" : "disconnected";
    $("conn").className = "bad";
  };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "hello") onHello(msg);
    else if (msg.type === "batch") onBatch(msg);
    else if (msg.type === "reply") onReply(msg);
  };
}

function send(obj) {
  if (!ws || ws.readyState !== WebSocket.OPEN) return null;
  obj.id = nextId++;
  ws.send(JSON.stringify(obj));
  return obj.id;
}

function command(words, vehicle) {
  const id = send({ type: "command", words: words.map(String) });
  if (id !== null) {
    pending[id] = vehicle || null;
    if (vehicle && hail.vehicles[vehicle]) setReply(vehicle, `${words[0]}: sent`, "");
  }
}

// ---- messages ---------------------------------------------------------------------------
function onHello(msg) {
  hail.scene = msg.scene; hail.mode = msg.mode; hail.clock = msg.clock || {};
  $("config").textContent = `${msg.scene.config || "run"} (${msg.scene.algorithm})`;
  $("drivers").textContent = "drivers: " + msg.scene.drivers.join(", ");
  $("conn").textContent = msg.mode === "replay" ? "replay" : "live";
  if (msg.mode === "replay") {
    $("replaybar").hidden = false;
    $("seek").max = String(msg.replay.duration_s);
    for (const id of ["controls"]) $(id).style.display = "none";
  }
  for (const vid of msg.scene.vehicles) ensureVehicle(vid);
  fitView();
  dirty = true;
}

function onBatch(b) {
  hail.batches++;
  if (b.reset) resetRunData();
  const wall = performance.now();
  if (rateSample && wall - rateSample.wall > 2000) {
    hail.measuredRate = (b.t - rateSample.t) / ((wall - rateSample.wall) / 1000);
    rateSample = { wall, t: b.t };
  } else if (!rateSample) rateSample = { wall, t: b.t };
  hail.t = b.t;
  for (const s of b.states) onState(s);
  for (const c of b.commands) onCommand(c);
  for (const v of b.variables) onVariable(v);
  for (const e of b.log) onLog(e);
  if (b.replay) onReplayStatus(b.replay);
  if (b.ended) hail.ended = true;
  showClock();
  dirty = true;
}

function resetRunData() {
  for (const v of Object.values(hail.vehicles)) { v.trail = []; v.row = null; v.cmd = null; }
  hail.variables = {}; hail.contacts = []; $("plots").innerHTML = ""; $("log").innerHTML = "";
  rateSample = null;
}

function ensureVehicle(vid) {
  if (hail.vehicles[vid]) return hail.vehicles[vid];
  const v = hail.vehicles[vid] = { id: vid, color: COLORS[hail.order.length % COLORS.length], trail: [], row: null, cmd: null, reply: null };
  hail.order.push(vid);
  const tr = document.createElement("tr");
  tr.id = "row-" + vid;
  tr.dataset.vehicle = vid;
  tr.innerHTML = `<td class="vid"><span style="color:${v.color}">&#9650;</span> ${vid}</td><td class="pos"></td><td class="vel"></td>` +
    `<td class="bat"></td><td class="age"></td><td class="st"></td>` +
    `<td><button class="auto off" data-vehicle="${vid}">-</button></td><td class="cmd"><div class="last"></div><div class="reply"></div></td>`;
  tr.addEventListener("click", (ev) => { if (ev.target.tagName !== "BUTTON") select(vid); });
  tr.querySelector("button.auto").addEventListener("click", () => {
    const on = !(v.row && v.row.autonomy);
    command(["auto", on ? "on" : "off", vid], vid);
  });
  $("vehicles").querySelector("tbody").appendChild(tr);
  v.tr = tr;
  return v;
}

function onState(s) {
  const v = ensureVehicle(s.vehicle);
  v.row = s;
  const last = v.trail[v.trail.length - 1];
  if (!last || Math.hypot(last[0] - s.x, last[1] - s.y) > 0.01) {
    v.trail.push([s.x, s.y]);
    if (v.trail.length > TRAIL_POINTS) v.trail.shift();
  }
  const f = (x, d = 1) => (x === null || x === undefined ? "-" : Number(x).toFixed(d));
  const td = (c) => v.tr.querySelector("td." + c);
  td("pos").textContent = `${f(s.x)}, ${f(s.y)}, ${f(s.z)}`;
  td("vel").textContent = `${f(s.vx, 2)}, ${f(s.vy, 2)}, ${f(s.vz, 2)}`;
  td("bat").textContent = s.battery === null || s.battery === undefined ? "-" : `${Math.round(s.battery * 100)}%`;
  td("age").textContent = s.age_s === null ? "-" : `${f(s.age_s, 2)} s` + (s.link_ok ? "" : " LOST");
  td("st").textContent = `${s.armed ? "armed" : "disarmed"}, ${s.in_air ? "in air" : "on ground"}, ${s.mode || "-"}`;
  const b = v.tr.querySelector("button.auto");
  b.textContent = s.autonomy ? "on" : "off";
  b.className = "auto " + (s.autonomy ? "on" : "off");
  b.title = s.autonomy ? "switch Autonomy Mode off (take over)" : "switch Autonomy Mode on (hand back)";
}

function onCommand(c) {
  const v = ensureVehicle(c.vehicle);
  v.cmd = c;
  const el = v.tr.querySelector(".last");
  el.className = "last " + (c.accepted ? "okc" : "refused");
  el.textContent = `${c.path} ${c.command}: ` + (c.accepted ? "accepted" : `${c.reason}${c.detail ? ": " + c.detail : ""}`);
}

function setReply(vid, text, cls) {
  const v = hail.vehicles[vid];
  if (!v) return;
  v.reply = text;
  const el = v.tr.querySelector(".reply");
  el.className = "reply " + cls;
  el.textContent = "operator " + text;
}

function onReply(r) {
  hail.replies.push(r);
  const vid = r.vehicle || pending[r.id];
  delete pending[r.id];
  const text = r.ok ? `${r.command}: accepted` : `${r.command || "command"}: refused ${r.reason || ""}: ${r.detail}`;
  if (vid) setReply(vid, text, r.ok ? "okc" : "refused");
  else for (const v of hail.order) setReply(v, text, r.ok ? "okc" : "refused");
}

function onVariable(rec) {
  if (typeof rec.value !== "number") return;
  const tags = Object.keys(rec).filter((k) => !["t", "vehicle", "name", "value"].includes(k)).map((k) => `${k}=${rec[k]}`).join(",");
  const series = ((hail.variables[rec.name] ||= {})[(rec.vehicle || "") + (tags ? " " + tags : "")] ||= []);
  const last = series[series.length - 1];
  if (!last || last[0] !== rec.t) series.push([rec.t, rec.value]);
  if (series.length > PLOT_POINTS) series.shift();
}

function onLog(e) {
  if (e.log_kind === "contact") {
    hail.contacts.push({ a: e.sender, b: e.receiver, until: performance.now() + CONTACT_SHOW_MS });
    if (hail.contacts.length > 200) hail.contacts.shift();
    return;
  }
  const line = document.createElement("div");
  line.textContent = `t=${Number(e.t).toFixed(1)} ${e.vehicle || ""} ${e.event}${e.detail ? ": " + e.detail : ""}`;
  $("log").prepend(line);
  while ($("log").childNodes.length > 200) $("log").lastChild.remove();
}

function showClock() {
  const c = hail.clock;
  let text = `t = ${hail.t.toFixed(1)} s`;
  if (hail.mode === "replay") text += " (replay of a run log)";
  else if (c.virtual) text += ` virtual time, x${c.rate} real time` + (hail.measuredRate ? ` (measured x${hail.measuredRate.toFixed(2)})` : "");
  else text += " real time";
  if (hail.ended) text += " - run ended";
  $("clock").textContent = text;
}

// ---- replay -------------------------------------------------------------------------------
function onReplayStatus(r) {
  hail.replay = r;
  $("play").textContent = r.playing ? "pause" : "play";
  if (!hail.seeking) $("seek").value = String(r.t);
  $("replaytime").textContent = `${r.t.toFixed(1)} / ${r.duration_s.toFixed(1)} s`;
}
$("play").addEventListener("click", () => send({ type: "replay", action: hail.replay && hail.replay.playing ? "pause" : "play" }));
$("seek").addEventListener("input", () => { hail.seeking = true; });
$("seek").addEventListener("change", () => { hail.seeking = false; send({ type: "replay", action: "seek", t: Number($("seek").value) }); });
$("speed").addEventListener("change", () => send({ type: "replay", action: "speed", speed: Number($("speed").value) }));

// ---- controls -----------------------------------------------------------------------------
function select(vid) {
  hail.selected = vid;
  $("selected").textContent = vid || "none";
  for (const v of Object.values(hail.vehicles)) v.tr.classList.toggle("sel", v.id === vid);
  dirty = true;
}
function needSelected() {
  if (!hail.selected) { $("selected").textContent = "none (click a vehicle first)"; return null; }
  return hail.selected;
}
$("takeoff").addEventListener("click", () => { const v = needSelected(); if (v) command(["takeoff", v, $("takeoffalt").value], v); });
$("land").addEventListener("click", () => { const v = needSelected(); if (v) command(["land", v], v); });
$("hold").addEventListener("click", () => { const v = needSelected(); if (v) command(["hold", v], v); });
$("velocity").addEventListener("click", () => { const v = needSelected(); if (v) command(["velocity", v, $("vx").value, $("vy").value, $("vz").value], v); });
$("allon").addEventListener("click", () => command(["auto", "on"]));
$("alloff").addEventListener("click", () => command(["auto", "off", "all"]));

function gotoAt(x, y) {
  const vid = needSelected();
  if (!vid) return;
  const row = hail.vehicles[vid].row;
  const alt = $("gotoalt").value !== "" ? Number($("gotoalt").value) : (row ? row.z : 1);
  command(["goto", vid, x.toFixed(3), y.toFixed(3), alt.toFixed(3), $("gotospeed").value], vid);
}

// ---- the map ------------------------------------------------------------------------------
function worldToScreen(x, y) {
  const r = canvas.getBoundingClientRect(), v = hail.view;
  return [r.width / 2 + (x - v.cx) * v.scale, r.height / 2 - (y - v.cy) * v.scale];
}
function screenToWorld(px, py) {
  const r = canvas.getBoundingClientRect(), v = hail.view;
  return [v.cx + (px - r.width / 2) / v.scale, v.cy - (py - r.height / 2) / v.scale];
}
hail.worldToScreen = worldToScreen;
hail.screenToWorld = screenToWorld;

function fitView() {
  const pts = [];
  const s = hail.scene;
  if (s && s.geofence) pts.push(...s.geofence.polygon);
  if (s) for (const n of s.ground_nodes) pts.push(n.position);
  for (const v of Object.values(hail.vehicles)) if (v.row) pts.push([v.row.x, v.row.y]);
  if (!pts.length) return;
  const xs = pts.map((p) => p[0]), ys = pts.map((p) => p[1]);
  const r = canvas.getBoundingClientRect();
  const w = Math.max(...xs) - Math.min(...xs) || 10, h = Math.max(...ys) - Math.min(...ys) || 10;
  hail.view = { cx: (Math.max(...xs) + Math.min(...xs)) / 2, cy: (Math.max(...ys) + Math.min(...ys)) / 2,
    scale: 0.85 * Math.min(r.width / w, r.height / h) };
}

let drag = null;
canvas.addEventListener("mousedown", (e) => { drag = { x: e.offsetX, y: e.offsetY, cx: hail.view.cx, cy: hail.view.cy, moved: false }; });
canvas.addEventListener("mousemove", (e) => {
  if (!drag) return;
  const dx = e.offsetX - drag.x, dy = e.offsetY - drag.y;
  if (Math.abs(dx) + Math.abs(dy) > 4) drag.moved = true;
  if (drag.moved) { hail.view.cx = drag.cx - dx / hail.view.scale; hail.view.cy = drag.cy + dy / hail.view.scale; dirty = true; }
});
canvas.addEventListener("mouseup", (e) => {
  const d = drag; drag = null;
  if (!d || d.moved) return;
  const near = nearestVehicle(e.offsetX, e.offsetY);
  if (near && !$("clickgoto").checked) { select(near); return; }
  if ($("clickgoto").checked && hail.mode === "live") { const [x, y] = screenToWorld(e.offsetX, e.offsetY); gotoAt(x, y); }
  else if (near) select(near);
});
canvas.addEventListener("wheel", (e) => {
  e.preventDefault();
  const [wx, wy] = screenToWorld(e.offsetX, e.offsetY);
  const k = Math.exp(-e.deltaY * 0.0015);
  hail.view.scale = Math.min(1e5, Math.max(1e-3, hail.view.scale * k));
  const [nx, ny] = screenToWorld(e.offsetX, e.offsetY);
  hail.view.cx += wx - nx; hail.view.cy += wy - ny;
  dirty = true;
}, { passive: false });

function nearestVehicle(px, py) {
  let best = null, bestD = 14;
  for (const v of Object.values(hail.vehicles)) {
    if (!v.row) continue;
    const [sx, sy] = worldToScreen(v.row.x, v.row.y);
    const d = Math.hypot(sx - px, sy - py);
    if (d < bestD) { best = v.id; bestD = d; }
  }
  return best;
}

function niceStep(pixelsPerMetre) {
  const target = 80 / pixelsPerMetre;  // about 80 px between grid lines
  const p = Math.pow(10, Math.floor(Math.log10(target)));
  for (const m of [1, 2, 5, 10]) if (m * p >= target) return m * p;
  return 10 * p;
}

function positionOf(id) {
  const v = hail.vehicles[id];
  if (v && v.row) return [v.row.x, v.row.y];
  const n = hail.scene && hail.scene.ground_nodes.find((g) => g.id === id);
  return n ? n.position : null;
}

function draw() {
  const r = canvas.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
  if (canvas.width !== Math.round(r.width * dpr) || canvas.height !== Math.round(r.height * dpr)) {
    canvas.width = Math.round(r.width * dpr); canvas.height = Math.round(r.height * dpr);
  }
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, r.width, r.height);
  // grid and axes
  const step = niceStep(hail.view.scale);
  const [x0, y1] = screenToWorld(0, 0), [x1, y0] = screenToWorld(r.width, r.height);
  ctx.lineWidth = 1; ctx.font = "10px sans-serif"; ctx.fillStyle = "#889";
  for (let gx = Math.ceil(x0 / step) * step; gx <= x1; gx += step) {
    const [sx] = worldToScreen(gx, 0);
    ctx.strokeStyle = Math.abs(gx) < step / 1e6 ? "#99a" : "#eceef2";
    ctx.beginPath(); ctx.moveTo(sx, 0); ctx.lineTo(sx, r.height); ctx.stroke();
    ctx.fillText(`${+gx.toFixed(6)}`, sx + 2, r.height - 22);
  }
  for (let gy = Math.ceil(y0 / step) * step; gy <= y1; gy += step) {
    const [, sy] = worldToScreen(0, gy);
    ctx.strokeStyle = Math.abs(gy) < step / 1e6 ? "#99a" : "#eceef2";
    ctx.beginPath(); ctx.moveTo(0, sy); ctx.lineTo(r.width, sy); ctx.stroke();
    ctx.fillText(`${+gy.toFixed(6)}`, 2, sy - 2);
  }
  ctx.fillStyle = "#556"; ctx.fillText("x east (m) \u2192", r.width - 90, r.height - 8);
  ctx.save(); ctx.translate(12, 90); ctx.rotate(-Math.PI / 2); ctx.fillText("y north (m) \u2192", 0, 0); ctx.restore();
  // scale bar
  const barPx = step * hail.view.scale;
  ctx.strokeStyle = "#223"; ctx.lineWidth = 3;
  ctx.beginPath(); ctx.moveTo(20, r.height - 40); ctx.lineTo(20 + barPx, r.height - 40); ctx.stroke();
  ctx.fillStyle = "#223"; ctx.fillText(`${+step.toFixed(6)} m`, 20, r.height - 46);
  const s = hail.scene;
  if (!s) return;
  // geofence
  if (s.geofence) {
    ctx.strokeStyle = "#e03131"; ctx.lineWidth = 2; ctx.setLineDash([8, 4]); ctx.beginPath();
    s.geofence.polygon.forEach((p, i) => { const [sx, sy] = worldToScreen(p[0], p[1]); i ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy); });
    ctx.closePath(); ctx.stroke(); ctx.setLineDash([]);
    ctx.fillStyle = "rgba(224,49,49,.04)"; ctx.fill();
  }
  // ground nodes
  for (const n of s.ground_nodes) {
    const [sx, sy] = worldToScreen(n.position[0], n.position[1]);
    ctx.fillStyle = "#495057"; ctx.fillRect(sx - 5, sy - 5, 10, 10);
    ctx.fillText(n.id, sx + 7, sy + 4);
  }
  // contacts as they happen
  const now = performance.now();
  hail.contacts = hail.contacts.filter((c) => c.until > now);
  for (const c of hail.contacts) {
    const a = positionOf(c.a), b = positionOf(c.b);
    if (!a || !b) continue;
    const [ax, ay] = worldToScreen(a[0], a[1]), [bx, by] = worldToScreen(b[0], b[1]);
    ctx.strokeStyle = `rgba(245,159,0,${(c.until - now) / CONTACT_SHOW_MS})`; ctx.lineWidth = 4;
    ctx.beginPath(); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); ctx.stroke();
    ctx.beginPath(); ctx.arc(bx, by, 9, 0, 2 * Math.PI); ctx.stroke();
  }
  // vehicles: trail, target, heading
  for (const v of Object.values(hail.vehicles)) {
    if (!v.row) continue;
    ctx.strokeStyle = v.color; ctx.globalAlpha = 0.45; ctx.lineWidth = 1.5; ctx.beginPath();
    v.trail.forEach((p, i) => { const [sx, sy] = worldToScreen(p[0], p[1]); i ? ctx.lineTo(sx, sy) : ctx.moveTo(sx, sy); });
    ctx.stroke(); ctx.globalAlpha = 1;
    const [sx, sy] = worldToScreen(v.row.x, v.row.y);
    if (v.row.target_x !== null && v.row.target_x !== undefined) {
      const [tx, ty] = worldToScreen(v.row.target_x, v.row.target_y);
      ctx.setLineDash([3, 3]); ctx.lineWidth = 1; ctx.beginPath(); ctx.moveTo(sx, sy); ctx.lineTo(tx, ty); ctx.stroke(); ctx.setLineDash([]);
      ctx.beginPath(); ctx.moveTo(tx - 5, ty - 5); ctx.lineTo(tx + 5, ty + 5); ctx.moveTo(tx + 5, ty - 5); ctx.lineTo(tx - 5, ty + 5); ctx.stroke();
    }
    const speed = Math.hypot(v.row.vx || 0, v.row.vy || 0);
    if (speed > 0.02) {  // the course, which a multirotor's heading need not follow
      const k = 25 / Math.max(speed, 0.5);
      ctx.strokeStyle = v.color; ctx.lineWidth = 1; ctx.beginPath(); ctx.moveTo(sx, sy);
      ctx.lineTo(sx + v.row.vx * k, sy - v.row.vy * k); ctx.stroke();
    }
    const yaw = (v.row.yaw_deg || 0) * Math.PI / 180;  // the heading: ENU, 0 east, counter-clockwise
    ctx.save(); ctx.translate(sx, sy); ctx.rotate(-yaw);
    ctx.beginPath(); ctx.moveTo(12, 0); ctx.lineTo(-7, 7); ctx.lineTo(-3, 0); ctx.lineTo(-7, -7); ctx.closePath();
    ctx.fillStyle = v.row.autonomy ? v.color : "#fff"; ctx.strokeStyle = v.color; ctx.lineWidth = 2;
    ctx.fill(); ctx.stroke(); ctx.restore();
    if (hail.selected === v.id) { ctx.strokeStyle = "#000"; ctx.lineWidth = 1; ctx.beginPath(); ctx.arc(sx, sy, 15, 0, 2 * Math.PI); ctx.stroke(); }
    ctx.fillStyle = "#111"; ctx.fillText(`${v.id}${v.row.autonomy ? "" : " (manual)"}`, sx + 12, sy - 10);
  }
}

function drawPlots() {
  for (const [name, series] of Object.entries(hail.variables)) {
    let box = document.getElementById("plot-" + name);
    if (!box) {
      box = document.createElement("div"); box.className = "plot"; box.id = "plot-" + name;
      box.innerHTML = `<div>${name}</div><canvas></canvas>`;
      $("plots").appendChild(box);
    }
    const c = box.querySelector("canvas"), g = c.getContext("2d");
    const w = c.clientWidth, h = c.clientHeight;
    c.width = w; c.height = h; g.clearRect(0, 0, w, h);
    const all = Object.values(series).flat();
    if (!all.length) continue;
    const t0 = Math.min(...all.map((p) => p[0])), t1 = Math.max(...all.map((p) => p[0]), hail.t, t0 + 1);
    let lo = Math.min(...all.map((p) => p[1])), hi = Math.max(...all.map((p) => p[1]));
    if (hi - lo < 1e-9) { lo -= 0.5; hi += 0.5; }
    const X = (t) => 30 + (t - t0) / (t1 - t0) * (w - 36), Y = (val) => h - 14 - (val - lo) / (hi - lo) * (h - 22);
    g.font = "9px sans-serif"; g.fillStyle = "#667";
    g.fillText(hi.toPrecision(3), 0, 10); g.fillText(lo.toPrecision(3), 0, h - 14); g.fillText(`t ${t0.toFixed(0)}..${t1.toFixed(0)} s`, 30, h - 2);
    let i = 0;
    for (const [key, pts] of Object.entries(series)) {
      const veh = hail.vehicles[key.split(" ")[0]];
      g.strokeStyle = veh ? veh.color : COLORS[i % COLORS.length]; i++;
      // a recorded value holds until the next one: steps, up to the run's current time
      g.beginPath();
      pts.forEach((p, j) => { if (j) { g.lineTo(X(p[0]), Y(pts[j - 1][1])); g.lineTo(X(p[0]), Y(p[1])); } else g.moveTo(X(p[0]), Y(p[1])); });
      g.lineTo(X(Math.min(t1, hail.t)), Y(pts[pts.length - 1][1])); g.stroke();
      g.fillStyle = g.strokeStyle; g.fillText(key, w - 90, 10 + 10 * i);
    }
  }
}

let lastPlots = 0;
function frame(ts) {
  if (dirty || hail.contacts.length) { draw(); dirty = false; }
  if (ts - lastPlots > 500) { drawPlots(); lastPlots = ts; }
  requestAnimationFrame(frame);
}
window.addEventListener("resize", () => { dirty = true; });
requestAnimationFrame(frame);
connect();
