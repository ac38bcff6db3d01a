// The live page: draws the room and the robot from the server's states and
// sends the user's input. Everything here is local: no network beyond the
// server that served this page.
"use strict";

const params = new URLSearchParams(location.search);
const token = params.get("token");
const query = token ? "?token=" + encodeURIComponent(token) : "";
const $ = (id) => document.getElementById(id);

let scene = null;
let state = null;
let status = null;
let socket = null;
const trail = [];
const TRAIL_LENGTH = 400;

// Input: normalized axes in [-1, 1], turned into velocities with the
// joystick limits of the scene.
const keys = new Set();
let padAxes = null;
let inputSource = "keyboard";
let lastSent = 0;
let lastVelocity = [0, 0, 0];

function connect() {
  const scheme = location.protocol === "https:" ? "wss://" : "ws://";
  socket = new WebSocket(scheme + location.host + "/ws" + query);
  socket.onopen = () => { $("connection").textContent = "connected"; };
  socket.onclose = () => {
    $("connection").textContent = "offline (reconnecting)";
    setTimeout(connect, 1000);
  };
  socket.onmessage = (event) => {
    const message = JSON.parse(event.data);
    if (message.type === "scene") { scene = message; layout(); listFront(); }
    else if (message.type === "state") { onState(message); }
    else if (message.type === "status") { onStatus(message); }
    else if (message.type === "notice") { showNotice(message.level, message.text); }
  };
}

function send(message) {
  if (socket && socket.readyState === WebSocket.OPEN) socket.send(JSON.stringify(message));
}

function showNotice(level, text) {
  const el = $("notice");
  el.textContent = text;
  el.className = level === "error" ? "" : "info";
}

function fmt(values, digits) { return values.map((v) => v.toFixed(digits)).join(", "); }

function onState(s) {
  state = s;
  if (s.moving) {
    trail.push([s.ee[0], s.ee[1]]);
    if (trail.length > TRAIL_LENGTH) trail.shift();
  }
  $("ee").textContent = fmt(s.ee, 3);
  $("ee").dataset.x = s.ee[0];
  $("ee").dataset.y = s.ee[1];
  $("reference").textContent = fmt(s.reference, 3);
  $("realized").textContent = fmt(s.ee_velocity, 3);
  $("clearance").textContent = (s.min_clearance * 100).toFixed(1) + " cm";
  $("status").textContent = s.moving ? s.status : "at rest";
  $("solve").textContent = s.moving ? s.solve_ms.toFixed(3) + " ms (" + s.sqp_iterations + " SQP)" : "-";
}

function onStatus(s) {
  status = s;
  $("mode").textContent = s.mode;
  $("controller").textContent = s.controller || "-";
  $("study-panel").classList.toggle("hidden", !s.study);
  $("drive-panel").classList.toggle("hidden", s.mode === "trial");
  const trialPanel = $("trial-panel");
  trialPanel.classList.toggle("hidden", !s.trial);
  if (s.trial) {
    $("trial-label").textContent = "Controller " + s.trial.label;
    $("trial-text").textContent = (s.trial.running ? "running: " : "next: ") + "trial " +
      (s.trial.index + 1) + " of " + s.trials_total + ", goal " + s.trial.goal;
  }
  // What needs attention until it is resolved: unsaved trials, node restarts.
  const problems = s.problems || [];
  $("problems").textContent = problems.join("\n");
  $("problems").classList.toggle("hidden", problems.length === 0);
  $("progress").textContent = s.participant
    ? s.participant + ": " + s.trials_done + " of " + s.trials_total + " trials done" +
      (s.last_result ? "; " + s.last_result : "")
    : "no participant";
}

// Drawing ------------------------------------------------------------------

function clearanceColour(c) {
  if (c < 0) return "#b00020";
  if (c < 0.02) return "#e05020";
  if (c < 0.1) return "#f0a020";
  return "#2a9d3a";
}

function layout() {
  // Canvases keep the room's aspect ratio.
  const w = scene.room_max[0] - scene.room_min[0];
  const d = scene.room_max[1] - scene.room_min[1];
  const h = scene.room_max[2] - scene.room_min[2];
  $("top").height = Math.round($("top").width * d / w);
  $("side").height = Math.round($("side").width * h / w);
}

function view(canvas, axisX, axisY) {
  const x0 = scene.room_min[axisX], x1 = scene.room_max[axisX];
  const y0 = scene.room_min[axisY], y1 = scene.room_max[axisY];
  const sx = canvas.width / (x1 - x0), sy = canvas.height / (y1 - y0);
  return {
    ctx: canvas.getContext("2d"),
    px: (x) => (x - x0) * sx,
    py: (y) => canvas.height - (y - y0) * sy,
    scale: sx,
  };
}

function arrow(v, ox, oy, dx, dy, colour) {
  const ctx = v.ctx;
  const x0 = v.px(ox), y0 = v.py(oy);
  const x1 = v.px(ox + dx), y1 = v.py(oy + dy);
  ctx.strokeStyle = colour; ctx.fillStyle = colour; ctx.lineWidth = 3;
  ctx.beginPath(); ctx.moveTo(x0, y0); ctx.lineTo(x1, y1); ctx.stroke();
  const a = Math.atan2(y1 - y0, x1 - x0);
  if (Math.hypot(x1 - x0, y1 - y0) > 4) {
    ctx.beginPath();
    ctx.moveTo(x1, y1);
    ctx.lineTo(x1 - 10 * Math.cos(a - 0.4), y1 - 10 * Math.sin(a - 0.4));
    ctx.lineTo(x1 - 10 * Math.cos(a + 0.4), y1 - 10 * Math.sin(a + 0.4));
    ctx.fill();
  }
}

function drawTop() {
  const canvas = $("top");
  const v = view(canvas, 0, 1);
  const ctx = v.ctx;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  ctx.fillStyle = "#9aa3ad";
  for (const o of scene.obstacles) {
    ctx.fillRect(v.px(o.min[0]), v.py(o.max[1]), (o.max[0] - o.min[0]) * v.scale,
      (o.max[1] - o.min[1]) * v.scale);
  }
  if (status && status.trial) {
    ctx.strokeStyle = "#7a3fd0"; ctx.lineWidth = 3; ctx.setLineDash([6, 4]);
    ctx.beginPath();
    ctx.arc(v.px(status.trial.target[0]), v.py(status.trial.target[1]),
      status.trial.radius * v.scale, 0, 2 * Math.PI);
    ctx.stroke(); ctx.setLineDash([]);
  }
  if (!state) return;
  ctx.strokeStyle = "#444"; ctx.lineWidth = 1.5;
  ctx.beginPath();
  trail.forEach((p, i) => (i ? ctx.lineTo(v.px(p[0]), v.py(p[1])) : ctx.moveTo(v.px(p[0]), v.py(p[1]))));
  ctx.stroke();
  // Spheres, lowest first so the upper C shows over the lower.
  const spheres = [...state.spheres].sort((a, b) => a.centre[2] - b.centre[2]);
  for (const s of spheres) {
    ctx.fillStyle = clearanceColour(s.clearance) + "55";
    ctx.strokeStyle = clearanceColour(s.clearance);
    ctx.lineWidth = 1.5;
    ctx.beginPath();
    ctx.arc(v.px(s.centre[0]), v.py(s.centre[1]), s.radius * v.scale, 0, 2 * Math.PI);
    ctx.fill(); ctx.stroke();
  }
  const [x, y, theta] = state.ee;
  ctx.fillStyle = "#000";
  ctx.beginPath(); ctx.arc(v.px(x), v.py(y), 5, 0, 2 * Math.PI); ctx.fill();
  ctx.strokeStyle = "#000"; ctx.lineWidth = 1;
  ctx.beginPath(); ctx.moveTo(v.px(x), v.py(y));
  ctx.lineTo(v.px(x + 0.3 * Math.cos(theta)), v.py(y + 0.3 * Math.sin(theta))); ctx.stroke();
  // Velocities, 2 s of motion long.
  arrow(v, x, y, 2 * state.reference[0], 2 * state.reference[1], "#1f5fd0");
  arrow(v, x, y, 2 * state.ee_velocity[0], 2 * state.ee_velocity[1], "#111");
}

function drawSide() {
  const canvas = $("side");
  const v = view(canvas, 0, 2);
  const ctx = v.ctx;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  // Seen from the front (y = 0): farther boxes first and fainter, so the
  // back wall is a backdrop and the table stands out.
  const boxes = [...scene.obstacles].sort((a, b) => b.min[1] - a.min[1]);
  const depth = scene.room_max[1] - scene.room_min[1];
  for (const o of boxes) {
    const near = 1 - (o.min[1] - scene.room_min[1]) / depth;
    ctx.fillStyle = "rgba(120, 130, 142, " + (0.15 + 0.7 * near * near).toFixed(2) + ")";
    ctx.fillRect(v.px(o.min[0]), v.py(o.max[2]), (o.max[0] - o.min[0]) * v.scale,
      (o.max[2] - o.min[2]) * v.scale);
  }
  if (!state) return;
  for (const s of state.spheres) {
    ctx.fillStyle = clearanceColour(s.clearance) + "55";
    ctx.strokeStyle = clearanceColour(s.clearance);
    ctx.beginPath();
    ctx.arc(v.px(s.centre[0]), v.py(s.centre[2]), s.radius * v.scale, 0, 2 * Math.PI);
    ctx.fill(); ctx.stroke();
  }
}

function drawPad() {
  const canvas = $("pad");
  const ctx = canvas.getContext("2d");
  const r = canvas.width / 2;
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  ctx.strokeStyle = "#888"; ctx.beginPath(); ctx.arc(r, r, r - 2, 0, 2 * Math.PI); ctx.stroke();
  const axes = padAxes || [0, 0];
  ctx.fillStyle = padAxes ? "#1f5fd0" : "#bbb";
  ctx.beginPath(); ctx.arc(r + axes[0] * (r - 12), r - axes[1] * (r - 12), 10, 0, 2 * Math.PI); ctx.fill();
}

// Input --------------------------------------------------------------------

function keyboardAxes() {
  const ax = (keys.has("ArrowRight") || keys.has("d") ? 1 : 0) - (keys.has("ArrowLeft") || keys.has("a") ? 1 : 0);
  const ay = (keys.has("ArrowUp") || keys.has("w") ? 1 : 0) - (keys.has("ArrowDown") || keys.has("s") ? 1 : 0);
  const aw = (keys.has("q") ? 1 : 0) - (keys.has("e") ? 1 : 0);
  return [ax, ay, aw];
}

function gamepadAxes() {
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  for (const pad of pads) {
    if (!pad || pad.axes.length < 2) continue;
    const dead = (a) => (Math.abs(a) < 0.1 ? 0 : a);
    const turn = pad.axes.length >= 3 ? -dead(pad.axes[2]) : 0;
    const axes = [dead(pad.axes[0]), -dead(pad.axes[1]), turn];
    if (axes.some((a) => a !== 0)) return axes;
  }
  return null;
}

function currentVelocity() {
  let axes = gamepadAxes();
  if (axes) inputSource = "gamepad";
  else if (padAxes) { axes = [padAxes[0], padAxes[1], 0]; inputSource = "mouse"; }
  else { axes = keyboardAxes(); inputSource = "keyboard"; }
  // The planar request stays inside the joystick's circle.
  const n = Math.hypot(axes[0], axes[1]);
  const k = n > 1 ? 1 / n : 1;
  const lin = scene ? scene.linear_speed_max : 0;
  const ang = scene ? scene.angular_speed_max : 0;
  return [axes[0] * k * lin, axes[1] * k * lin, Math.max(-1, Math.min(1, axes[2])) * ang];
}

function sendInput(now) {
  const velocity = currentVelocity();
  const changed = velocity.some((v, i) => v !== lastVelocity[i]);
  // On every change at once, else as a heartbeat well inside the stall limit.
  if (changed || now - lastSent > 40) {
    send({ type: "input", vx: velocity[0], vy: velocity[1], omega: velocity[2] });
    lastSent = now;
    lastVelocity = velocity;
  }
  $("input-source").textContent = inputSource;
}

const DRIVING_KEYS = new Set(["ArrowUp", "ArrowDown", "ArrowLeft", "ArrowRight", "w", "a", "s", "d", "q", "e"]);
function keyName(event) { return event.key.length === 1 ? event.key.toLowerCase() : event.key; }
document.addEventListener("keydown", (event) => {
  if (event.target.tagName === "INPUT") return;
  const key = keyName(event);
  if (DRIVING_KEYS.has(key)) { keys.add(key); event.preventDefault(); sendInput(performance.now()); }
});
document.addEventListener("keyup", (event) => {
  keys.delete(keyName(event));
  sendInput(performance.now());
});
window.addEventListener("blur", () => { keys.clear(); padAxes = null; });

function padFromEvent(event) {
  const rect = $("pad").getBoundingClientRect();
  const r = rect.width / 2;
  let x = (event.clientX - rect.left - r) / (r - 12);
  let y = -(event.clientY - rect.top - r) / (r - 12);
  const n = Math.hypot(x, y);
  if (n > 1) { x /= n; y /= n; }
  padAxes = [x, y];
}
$("pad").addEventListener("pointerdown", (event) => { $("pad").setPointerCapture(event.pointerId); padFromEvent(event); });
$("pad").addEventListener("pointermove", (event) => { if (padAxes) padFromEvent(event); });
$("pad").addEventListener("pointerup", () => { padAxes = null; });

// Controls -----------------------------------------------------------------

$("drive-base").onclick = () => send({ type: "drive", controller: "base" });
$("drive-tuned").onclick = () => send({ type: "drive", controller: "tuned" });
$("drive-custom").onclick = () => send({ type: "drive", controller: "custom", params: $("custom-params").value });
$("drive-front").onclick = () => send({ type: "drive", controller: "front", point: Number($("front-point").value) });

// The front's points (tuner live --front), by position, with their values.
function listFront() {
  const points = scene.front || [];
  $("front-controls").classList.toggle("hidden", points.length === 0);
  const select = $("front-point");
  select.replaceChildren(...points.map((p, k) => {
    const option = document.createElement("option");
    option.value = String(k);
    option.textContent = p.label;
    return option;
  }));
}
$("stop").onclick = () => send({ type: "idle" });
$("set-participant").onclick = () => send({ type: "participant", id: $("participant").value.trim() });
$("start-trial").onclick = () => send({ type: "start_trial" });
$("abort-trial").onclick = () => send({ type: "abort_trial" });

// Frame loop and figures ---------------------------------------------------

let frames = 0;
let frameWindow = performance.now();
let fps = 0;
function frame(now) {
  if (scene) { drawTop(); drawSide(); drawPad(); sendInput(now); }
  frames += 1;
  if (now - frameWindow >= 2000) {
    fps = (frames * 1000) / (now - frameWindow);
    frames = 0; frameWindow = now;
    $("fps").textContent = fps.toFixed(1) + " frames/s";
    $("fps").dataset.value = fps;
    send({ type: "fps", value: fps });
  }
  requestAnimationFrame(frame);
}

async function pollStats() {
  try {
    const response = await fetch("/api/stats" + query);
    const s = await response.json();
    $("misses").textContent = s.deadline_misses + " of " + s.samples + " samples";
    $("failed").textContent = s.failed_solves + ", " + s.fallback_solves;
    $("latency").textContent = s.latency_median_ms == null ? "-"
      : s.latency_median_ms.toFixed(1) + " ms, " + s.latency_p99_ms.toFixed(1) + " ms (n = " + s.latency_samples + ")";
  } catch (e) { /* the server is restarting; the socket says so */ }
  setTimeout(pollStats, 2000);
}

connect();
pollStats();
requestAnimationFrame(frame);
