// khepera view: draws what the server sends over /ws. Entries are [t, key suffix, fields], t on one clock
// (receive time live, MCAP log_time in replay). Everything drawn is the state at the cursor time T:
// live T follows the newest entry, replay T is the slider. window.kheperaView exposes that state (tests read it).
"use strict";

const MAX_PER_KEY = 60000;   // entries kept per key in the page
const TRAIL = 3000;          // points drawn per trail
const S = { hello: null, keys: {}, t0: null, t1: null, cursor: null, live: true, playing: false, dirty: true };
const state = window.kheperaView = {
  connected: false, mode: "", messages: 0, t: null, robot: null, odom: null, truth: null, goal: null,
  goalDrawn: false, neurons: 0, links: 0, route: 0, step: null, phase: null, avoiding: false, wheels: null,
  episodes: 0, arena: null, frames: 0,
};
const $ = (id) => document.getElementById(id);

// ---- the store ------------------------------------------------------------------------------------------
function add(entries) {
  for (const [t, k, d] of entries) {
    const s = S.keys[k] || (S.keys[k] = { t: [], d: [] });
    if (s.t.length && t < s.t[s.t.length - 1]) continue;  // keep each key in time order
    s.t.push(t); s.d.push(d);
    if (s.t.length > MAX_PER_KEY) { s.t.splice(0, MAX_PER_KEY / 2); s.d.splice(0, MAX_PER_KEY / 2); }
    S.t0 = S.t0 === null ? t : Math.min(S.t0, t);
    S.t1 = S.t1 === null ? t : Math.max(S.t1, t);
    state.messages++;
  }
  S.dirty = true;
}

function upto(k, T) {  // number of entries of key k with t <= T
  const s = S.keys[k];
  if (!s) return 0;
  let lo = 0, hi = s.t.length;
  while (lo < hi) { const m = (lo + hi) >> 1; if (s.t[m] <= T) lo = m + 1; else hi = m; }
  return lo;
}
function latest(k, T) { const n = upto(k, T); return n ? S.keys[k].d[n - 1] : null; }

// ---- frames ---------------------------------------------------------------------------------------------
function start() { const a = S.hello && S.hello.arena; return a ? a.start : [0, 0, 0]; }
function odomToArena(x, y, th) {  // the odometry origin is the arena start pose
  const [x0, y0, t0] = start(), c = Math.cos(t0), s = Math.sin(t0);
  return { x: x0 + c * x - s * y, y: y0 + s * x + c * y, theta: (th || 0) + t0 };
}
function worldBounds(T) {
  const a = S.hello && S.hello.arena;
  if (a) return a.bounds;
  const m = latest("learner/map", T);
  if (m) {
    const p = [odomToArena(m.bounds[0], m.bounds[1]), odomToArena(m.bounds[2], m.bounds[3])];
    return [Math.min(p[0].x, p[1].x), Math.min(p[0].y, p[1].y), Math.max(p[0].x, p[1].x), Math.max(p[0].y, p[1].y)];
  }
  return [-0.3, -0.3, 0.3, 0.3];
}

// ---- the arena canvas -----------------------------------------------------------------------------------
function mapper(cv, b) {
  const pad = 20, w = b[2] - b[0], h = b[3] - b[1];
  const k = Math.min((cv.width - 2 * pad) / w, (cv.height - 2 * pad) / h);
  const ox = (cv.width - k * w) / 2, oy = (cv.height - k * h) / 2;
  return { k, x: (x) => ox + (x - b[0]) * k, y: (y) => cv.height - oy - (y - b[1]) * k };
}

function utilityColour(q, lo, hi) {
  const f = hi > lo ? Math.max(0, Math.min(1, (q - lo) / (hi - lo))) : 0.5;
  const r = Math.round(59 + f * (180 - 59)), g = Math.round(76 + f * (4 - 76)), b = Math.round(192 + f * (38 - 192));
  return `rgb(${r},${g},${b})`;
}

function ranks(values) {  // ties share the lowest rank
  const order = values.map((v, i) => [v, i]).sort((a, b) => a[0] - b[0]), out = new Array(values.length);
  order.forEach(([v, i], r) => { out[i] = r && v === order[r - 1][0] ? out[order[r - 1][1]] : r; });
  return out;
}

function drawTrail(ctx, M, k, T, toArena, colour, dash) {
  const n = upto(k, T);
  if (!n) return;
  const d = S.keys[k].d, from = Math.max(0, n - TRAIL);
  ctx.strokeStyle = colour; ctx.lineWidth = 1.5; ctx.setLineDash(dash); ctx.beginPath();
  for (let i = from; i < n; i++) {
    const p = toArena(d[i]);
    if (i === from) ctx.moveTo(M.x(p.x), M.y(p.y)); else ctx.lineTo(M.x(p.x), M.y(p.y));
  }
  ctx.stroke(); ctx.setLineDash([]);
}

function drawMap(ctx, M, m) {
  const pts = m.x.map((x, i) => odomToArena(x, m.y[i]));
  ctx.strokeStyle = "rgba(120,120,120,0.35)"; ctx.lineWidth = 1; ctx.beginPath();
  for (let i = 0; i < m.link_from.length; i++) {
    const a = pts[m.link_from[i]], b = pts[m.link_to[i]];
    if (!a || !b) continue;
    ctx.moveTo(M.x(a.x), M.y(a.y)); ctx.lineTo(M.x(b.x), M.y(b.y));
  }
  ctx.stroke();
  if (m.route && m.route.length > 1) {
    ctx.strokeStyle = "#9467bd"; ctx.lineWidth = 3; ctx.beginPath();
    m.route.forEach((i, j) => { const p = pts[i]; if (j) ctx.lineTo(M.x(p.x), M.y(p.y)); else ctx.moveTo(M.x(p.x), M.y(p.y)); });
    ctx.stroke();
  }
  const u = m.value && m.value.length === m.q.length ? m.value : m.q;  // the planned utility when there is one
  const rank = ranks(u);  // by rank: planned utilities fall off geometrically, a linear scale hides them
  pts.forEach((p, i) => {
    ctx.fillStyle = utilityColour(rank[i], 0, Math.max(1, u.length - 1));
    ctx.beginPath(); ctx.arc(M.x(p.x), M.y(p.y), i === m.winner ? 6 : 4, 0, 2 * Math.PI); ctx.fill();
  });
}

function irDistance(v) {  // reading -> distance [m] from the calibration table (reading falls with distance)
  const t = S.hello.ir_table;
  if (v >= t[0][0]) return t[0][1];
  for (let i = 1; i < t.length; i++) {
    if (v >= t[i][0]) { const f = (v - t[i][0]) / (t[i - 1][0] - t[i][0]); return t[i][1] + f * (t[i - 1][1] - t[i][1]); }
  }
  return null;  // nothing in range
}

function drawRobot(ctx, M, pose, prox, avoiding) {
  const r = S.hello.body_radius, c = Math.cos(pose.theta), s = Math.sin(pose.theta);
  if (prox) {
    S.hello.sensors.forEach(([sx, sy, sa], i) => {
      const ox = pose.x + c * sx - s * sy, oy = pose.y + s * sx + c * sy, a = pose.theta + sa;
      const v = prox.values[i], dist = irDistance(v), len = dist === null ? 0.03 : dist;
      ctx.strokeStyle = dist === null ? "rgba(255,140,0,0.25)" : "rgba(220,60,0,0.9)";
      ctx.lineWidth = dist === null ? 1 : 2; ctx.beginPath();
      ctx.moveTo(M.x(ox), M.y(oy)); ctx.lineTo(M.x(ox + len * Math.cos(a)), M.y(oy + len * Math.sin(a))); ctx.stroke();
    });
  }
  ctx.fillStyle = avoiding ? "rgba(210,105,30,0.6)" : "rgba(31,119,180,0.6)";
  ctx.beginPath(); ctx.arc(M.x(pose.x), M.y(pose.y), r * M.k, 0, 2 * Math.PI); ctx.fill();
  ctx.strokeStyle = "#fff"; ctx.lineWidth = 2; ctx.beginPath();
  ctx.moveTo(M.x(pose.x), M.y(pose.y)); ctx.lineTo(M.x(pose.x + r * c), M.y(pose.y + r * s)); ctx.stroke();
}

function drawArena(T) {
  const cv = $("arena"), ctx = cv.getContext("2d"), M = mapper(cv, worldBounds(T)), a = S.hello.arena;
  ctx.clearRect(0, 0, cv.width, cv.height);
  const b = worldBounds(T);
  ctx.strokeStyle = "#bbb"; ctx.setLineDash([4, 4]); ctx.strokeRect(M.x(b[0]), M.y(b[3]), (b[2] - b[0]) * M.k, (b[3] - b[1]) * M.k);
  ctx.setLineDash([]);
  if (a) {
    ctx.strokeStyle = "#333"; ctx.lineWidth = 3; ctx.beginPath();
    for (const [x1, y1, x2, y2] of a.segments) { ctx.moveTo(M.x(x1), M.y(y1)); ctx.lineTo(M.x(x2), M.y(y2)); }
    ctx.stroke();
  }
  const m = latest("learner/map", T);
  state.neurons = m ? m.x.length : 0; state.links = m ? m.link_from.length : 0; state.route = m ? m.route.length : 0;
  if (m) drawMap(ctx, M, m);
  const goal = latest("goal", T);
  state.goal = goal; state.goalDrawn = false;
  if (goal && goal.status !== "cancelled") {
    const g = odomToArena(goal.x, goal.y);
    ctx.strokeStyle = "#2ca02c"; ctx.fillStyle = "rgba(44,160,44,0.15)"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(M.x(g.x), M.y(g.y), Math.max(goal.tolerance * M.k, 3), 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(M.x(g.x) - 6, M.y(g.y)); ctx.lineTo(M.x(g.x) + 6, M.y(g.y));
    ctx.moveTo(M.x(g.x), M.y(g.y) - 6); ctx.lineTo(M.x(g.x), M.y(g.y) + 6); ctx.stroke();
    state.goalDrawn = true;
  }
  drawTrail(ctx, M, "odometry", T, (d) => odomToArena(d.x, d.y), "#aaa", [5, 3]);
  drawTrail(ctx, M, "sim/pose", T, (d) => d, "#1f77b4", []);
  const od = latest("odometry", T), tr = latest("sim/pose", T), step = latest("learner/step", T);
  const obst = latest("obstacle", T);
  state.odom = od ? odomToArena(od.x, od.y, od.theta) : null;
  state.truth = tr ? { x: tr.x, y: tr.y, theta: tr.theta } : null;
  state.robot = state.truth || state.odom;
  state.avoiding = !!((step && step.avoiding) || (obst && obst.near));
  if (state.odom && state.truth) {
    ctx.strokeStyle = "#aaa"; ctx.beginPath(); ctx.arc(M.x(state.odom.x), M.y(state.odom.y), 4, 0, 2 * Math.PI); ctx.stroke();
  }
  if (state.robot) drawRobot(ctx, M, state.robot, latest("sensors/proximity", T), state.avoiding);
  cv.dataset.neurons = state.neurons;
  cv.dataset.goalDrawn = state.goalDrawn;
  if (state.robot) { cv.dataset.robotX = state.robot.x.toFixed(4); cv.dataset.robotY = state.robot.y.toFixed(4); }
}

// ---- the side panel -------------------------------------------------------------------------------------
function drawCurve(T) {
  const cv = $("curve"), ctx = cv.getContext("2d"), n = upto("learner/step", T);
  ctx.clearRect(0, 0, cv.width, cv.height);
  if (!n) return;
  const d = S.keys["learner/step"].d, stride = Math.max(1, Math.ceil(n / cv.width));
  let lo = 0, hi = 0;
  for (let i = 0; i < n; i += stride) { lo = Math.min(lo, d[i].discounted_return); hi = Math.max(hi, d[i].discounted_return); }
  if (hi - lo < 1e-9) { hi += 1; lo -= 1; }
  const X = (i) => 30 + (i / Math.max(1, n - 1)) * (cv.width - 40), Y = (v) => cv.height - 15 - (v - lo) / (hi - lo) * (cv.height - 30);
  ctx.strokeStyle = "#ccc"; ctx.beginPath(); ctx.moveTo(30, Y(0)); ctx.lineTo(cv.width - 10, Y(0)); ctx.stroke();
  ctx.fillStyle = "#666"; ctx.fillText(hi.toFixed(1), 2, 15); ctx.fillText(lo.toFixed(1), 2, cv.height - 15);
  ctx.fillText(`${n} steps`, cv.width - 80, cv.height - 2);
  ctx.lineWidth = 1.5;
  let phase = null;
  for (let i = 0; i < n; i += stride) {
    if (d[i].phase !== phase) {
      if (phase !== null) ctx.stroke();
      phase = d[i].phase; ctx.strokeStyle = phase === "learn" ? "#1f77b4" : "#ff7f0e"; ctx.beginPath();
      ctx.moveTo(X(i), Y(d[i].discounted_return));
    } else ctx.lineTo(X(i), Y(d[i].discounted_return));
  }
  ctx.stroke();
}

function drawIr(T) {
  const cv = $("ir"), ctx = cv.getContext("2d"), p = latest("sensors/proximity", T);
  ctx.clearRect(0, 0, cv.width, cv.height);
  if (!p) return;
  const w = cv.width / 8;
  p.values.forEach((v, i) => {
    const h = (v / 1023) * (cv.height - 16);
    ctx.fillStyle = "#d2691e"; ctx.fillRect(i * w + 4, cv.height - 14 - h, w - 8, h);
    ctx.fillStyle = "#333"; ctx.fillText(`${i}: ${v}`, i * w + 4, cv.height - 2);
  });
}

function text(id, v) { const e = $(id); if (e.textContent !== v) e.textContent = v; }

function drawFacts(T) {
  const step = latest("learner/step", T), wheels = latest("cmd/wheels", T), goal = state.goal;
  state.step = step ? step.step : null; state.phase = step ? step.phase : null;
  state.wheels = wheels ? [wheels.left, wheels.right] : null;
  text("phase", step ? step.phase : "—"); text("step", step ? String(step.step) : "—");
  text("reward", step ? `${step.reward.toFixed(2)} (G ${step.discounted_return.toFixed(2)})` : "—");
  text("wheels", wheels ? `${wheels.left} / ${wheels.right} (${wheels.source})` : "—");
  text("goal", goal ? `#${goal.id} (${goal.x.toFixed(2)}, ${goal.y.toFixed(2)}) ${goal.status}` : "—");
  text("neurons", `${state.neurons} (${state.links} links)`);
  text("messages", String(state.messages));
  const tr = latest("sim/pose", T) || latest("odometry", T);
  text("simtime", tr ? `${tr.stamp.toFixed(1)} s` : "—");
  $("avoid").classList.toggle("hidden", !state.avoiding);
  const n = upto("episode", T);
  state.episodes = n;
  const body = $("episodes").tBodies[0];
  if (body.dataset.n !== String(n)) {
    const rows = (n ? S.keys.episode.d.slice(Math.max(0, n - 12), n) : []).reverse();
    body.innerHTML = rows.map((e) => `<tr class="${e.success ? "ok" : "fail"}"><td>${e.goal_id}</td><td>${e.phase}</td>` +
      `<td>${e.success ? "reached" : e.reason || "failed"}</td><td>${e.steps}</td><td>${e.path_length.toFixed(2)}</td>` +
      `<td>${e.collisions}</td></tr>`).join("");
    body.dataset.n = String(n);
  }
}

function render() {
  if (!S.hello || !S.dirty) return;
  S.dirty = false;
  const T = S.live ? (S.t1 === null ? 0 : S.t1) : S.cursor;
  state.t = T;
  drawArena(T); drawCurve(T); drawIr(T); drawFacts(T);
  if (!S.live) {
    $("slider").value = String(T);
    text("clock", `${(T - S.t0).toFixed(1)} / ${(S.t1 - S.t0).toFixed(1)} s`);
  }
  state.frames++;
}

// ---- replay controls ------------------------------------------------------------------------------------
function setupPlayer() {
  S.live = false; S.cursor = S.t0;
  const slider = $("slider");
  slider.min = String(S.t0); slider.max = String(S.t1); slider.step = "0.01";
  $("player").classList.remove("hidden");
  slider.addEventListener("input", () => { S.cursor = Number(slider.value); S.dirty = true; });
  $("play").addEventListener("click", () => {
    if (S.cursor >= S.t1) S.cursor = S.t0;
    S.playing = !S.playing; $("play").textContent = S.playing ? "pause" : "play";
  });
  let last = performance.now();
  setInterval(() => {
    const now = performance.now(), dt = (now - last) / 1000; last = now;
    if (!S.playing) return;
    S.cursor = Math.min(S.t1, S.cursor + dt * Number($("speed").value));
    if (S.cursor >= S.t1) { S.playing = false; $("play").textContent = "play"; }
    S.dirty = true;
  }, 40);
}

// ---- the socket -----------------------------------------------------------------------------------------
function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onopen = () => { state.connected = true; $("status").textContent = "online"; $("status").classList.add("online"); };
  ws.onclose = () => {
    state.connected = false; $("status").textContent = "offline"; $("status").classList.remove("online");
    if (state.mode === "live") setTimeout(connect, 1000);
  };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "hello") {
      if (S.hello && state.mode === "live") { S.keys = {}; S.t0 = S.t1 = null; state.messages = 0; }  // reconnected
      S.hello = msg; state.mode = msg.mode; state.arena = msg.arena ? msg.arena.name : null;
      text("robot", `robot ${msg.robot}` + (msg.arena ? `, arena ${msg.arena.name}` : ""));
      text("mode", msg.mode === "live" ? "live" : `replay of ${msg.source}`);
    } else if (msg.type === "batch") {
      add(msg.entries);
    } else if (msg.type === "recording") {
      add(msg.entries);
      if (S.t0 !== null) setupPlayer();
    }
    S.dirty = true;
  };
}

setInterval(render, 50);
setInterval(() => { S.dirty = true; }, 1000);  // redraw once a second even when nothing arrives
connect();
