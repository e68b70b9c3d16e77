// The zswarm dashboard page: draws the frames the server sends on /ws
// (zswarm/dash/server.py says what travels). No build step; the charts
// (plots.js) use uPlot, served from static/vendor/, and find.js names the
// agent under the pointer and finds one by id.
"use strict";

const COLOURS = {
  exploring: "#1e88e5", tracking: "#fb8c00", target: "#e53935", selected: "#000",
  neighbour: "#90a4ae", memory: "#8e24aa", attraction: "#43a047",
  xi: "#e53935", theta: "#1e88e5", alive: "#43a047", duration: "#757575", event: "#8e24aa",
};
const HISTORY_MAX = 20000;
// The plots change little between frames and cost most of a frame's
// drawing: they are redrawn at most this often (ms), the arena every frame.
const PLOT_PERIOD = 500;
let plottedAt = -Infinity;

// Everything the page knows; tests read it (window.dash).
const dash = {
  connected: false, framesReceived: 0, frame: null, k: null, controls: false, replay: null,
  history: [], events: [], selected: null, neighbours: [], agentsDrawn: 0, targetsDrawn: 0, hovered: null,
};
window.dash = dash;

const $ = (id) => document.getElementById(id);
let socket = null;
let seekDragging = false;  // the seek slider is held: frames do not move it

// ---------------------------------------------------------------- the socket

function connect() {
  const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws";
  socket = new WebSocket(url);
  socket.onopen = () => { dash.connected = true; setStatus("live", true); };
  socket.onclose = () => {
    dash.connected = false;
    setStatus("disconnected: retrying...", false);
    setTimeout(connect, 1000);
  };
  socket.onmessage = (ev) => onMessage(JSON.parse(ev.data));
}

function send(msg) {
  if (socket && socket.readyState === WebSocket.OPEN) socket.send(JSON.stringify(msg));
}

function setStatus(text, live) {
  const el = $("status");
  el.textContent = text;
  el.classList.toggle("live", live);
}

function onMessage(msg) {
  if (msg.type === "hello") {
    dash.k = msg.k;
    dash.controls = msg.controls;
    dash.replay = msg.replay;
    dash.history = msg.history.slice(-HISTORY_MAX);
    dash.events = msg.events.slice();
    $("controls").hidden = !msg.controls;
    $("replay").hidden = !msg.replay;
    setStatus(msg.replay ? "replay" : "live", true);
    if (msg.replay) {  // the seek controls take a tick, in the recording's range
      for (const id of ["replay-seek", "replay-tick"]) {
        $(id).min = msg.replay.first;
        $(id).max = msg.replay.last;
      }
    }
    renderEvents();
    if (dash.selected !== null) send({ type: "select", ids: [dash.selected] });
  } else if (msg.type === "frame") {
    onFrame(msg.frame, msg.neighbours);
  } else if (msg.type === "neighbours") {  // the answer to a selection, for the newest frame read
    if (dash.frame && msg.t === dash.frame.t && msg.wall === dash.frame.wall) {
      dash.neighbours = sentNeighbours(msg.neighbours);
      render();
    }
  } else if (msg.type === "history") {  // a replay's seek: the recording up to where it landed
    dash.history = msg.history.slice(-HISTORY_MAX);
    if (dash.frame !== null) render();
  } else if (msg.type === "reply") {
    $(dash.replay ? "replay-reply" : "fault-reply").textContent = (msg.ok ? "" : "refused: ") + msg.text;
  }
}

function onFrame(f, neighbours) {
  dash.frame = f;
  dash.framesReceived += 1;
  const last = dash.history[dash.history.length - 1];
  const again = last && last.t === f.t && last.wall === f.wall;  // the newest frame, sent after the hello
  if (!again) {
    // A restarted world (from its checkpoint) or a seek back: the rows from its tick on go.
    while (dash.history.length && dash.history[dash.history.length - 1].t >= f.t) dash.history.pop();
    dash.history.push({ t: f.t, wall: f.wall, xi: f.xi, theta: f.theta, alive: f.alive,
                        duration_ms: f.duration_ms, late: f.late });
  }
  if (dash.history.length > HISTORY_MAX) dash.history.splice(0, dash.history.length - HISTORY_MAX);
  if (f.events.length) {
    dash.events.push(...f.events);
    renderEvents();
  }
  if (dash.replay && !seekDragging) {  // the seek controls follow the replay
    $("replay-seek").value = f.t;
    if (document.activeElement !== $("replay-tick")) $("replay-tick").value = f.t;
  }
  dash.neighbours = sentNeighbours(neighbours);
  render();
}

// ---------------------------------------------------------------- the neighbours

// The server sends the selected agent's k neighbours (docs/strategy.md,
// Step 4, by zswarm.dash.frames.neighbours) by id; the page draws them.
function sentNeighbours(sent) {
  return dash.selected === null ? [] : ((sent || {})[String(dash.selected)] || []);
}

// Xi and Theta over the last `w` ticks, from the running values at both
// ends: a running value at tick t averages the t + 1 ticks up to it.
function windowed(name, w) {
  const h = dash.history;
  if (h.length < 2) return null;
  const now = h[h.length - 1];
  let then = null;
  for (let i = h.length - 2; i >= 0; i--) {
    if (h[i].t <= now.t - w) { then = h[i]; break; }
  }
  if (then === null) then = h[0];
  if (now.t === then.t) return null;
  return (now[name] * (now.t + 1) - then[name] * (then.t + 1)) / (now.t - then.t);
}

// ---------------------------------------------------------------- drawing

// Text is only written when it changes: every write costs the browser a layout.
function setText(id, text) {
  const el = $(id), s = String(text);
  if (el.textContent !== s) el.textContent = s;
}

function render() {
  const f = dash.frame;
  drawArena(f);
  setText("tick", f.t);
  setText("n-agents", dash.agentsDrawn);
  setText("n-targets", dash.targetsDrawn);
  setText("n-tracking", f.tracking.filter(Boolean).length);
  setText("xi", f.xi.toFixed(4));
  setText("theta", f.theta.toFixed(4));
  const w = Math.max(10, Number($("window").value) || 500);
  const xw = windowed("xi", w), tw = windowed("theta", w);
  setText("xi-window", xw === null ? "-" : xw.toFixed(4));
  setText("theta-window", tw === null ? "-" : tw.toFixed(4));
  setText("alive", f.alive);
  setText("duration", f.duration_ms.toFixed(2));
  setText("late", f.late);
  renderDropped(f.dropped);
  renderSelection(f);
  const now = performance.now();
  if (now - plottedAt >= PLOT_PERIOD) {
    plottedAt = now;
    drawPlots(w);
  }
}

function drawArena(f) {
  const c = $("arena"), g = c.getContext("2d");
  const s = c.width / f.arena;
  const px = (p) => [p[0] * s, c.height - p[1] * s];  // y up, as in the paper's figures
  g.clearRect(0, 0, c.width, c.height);
  g.lineWidth = 1;
  for (const y of f.targets) {
    const [a, b] = px(y);
    g.fillStyle = "rgba(229, 57, 53, 0.12)";
    g.strokeStyle = COLOURS.target;
    g.beginPath(); g.arc(a, b, f.rho * s, 0, 2 * Math.PI); g.fill(); g.stroke();
    g.fillStyle = COLOURS.target;
    g.beginPath(); g.arc(a, b, 4, 0, 2 * Math.PI); g.fill();
  }
  dash.targetsDrawn = f.targets.length;
  const sel = dash.selected, q = sel === null ? -1 : f.ids.indexOf(sel);
  if (q >= 0) {
    const [a, b] = px(f.x[q]);
    g.strokeStyle = COLOURS.neighbour;
    for (const id of dash.neighbours) {
      const [c0, c1] = px(f.x[f.ids.indexOf(id)]);
      g.beginPath(); g.moveTo(a, b); g.lineTo(c0, c1); g.stroke();
    }
    const d = f.agents[String(sel)];
    if (d && d.own) mark(g, px(d.own), COLOURS.memory, "diamond");
    if (d && d.attraction) {
      const p = px(d.attraction);
      g.strokeStyle = COLOURS.attraction; g.setLineDash([4, 3]);
      g.beginPath(); g.moveTo(a, b); g.lineTo(p[0], p[1]); g.stroke(); g.setLineDash([]);
      mark(g, p, COLOURS.attraction, "square");
    }
  }
  f.ids.forEach((id, j) => {
    const [a, b] = px(f.x[j]);
    g.fillStyle = f.tracking[j] ? COLOURS.tracking : COLOURS.exploring;
    g.beginPath(); g.arc(a, b, 4, 0, 2 * Math.PI); g.fill();
    if (id === sel || dash.neighbours.includes(id)) {
      g.strokeStyle = id === sel ? COLOURS.selected : COLOURS.neighbour;
      g.lineWidth = 2;
      g.beginPath(); g.arc(a, b, 7, 0, 2 * Math.PI); g.stroke();
      g.lineWidth = 1;
    }
  });
  dash.agentsDrawn = f.ids.length;
}

function mark(g, p, colour, shape) {
  g.fillStyle = colour;
  g.save(); g.translate(p[0], p[1]);
  if (shape === "diamond") g.rotate(Math.PI / 4);
  g.fillRect(-5, -5, 10, 10);
  g.restore();
}

let droppedShown = null;

function renderDropped(dropped) {
  const key = JSON.stringify(dropped);
  if (key === droppedShown) return;
  droppedShown = key;
  const rows = [];
  for (const [who, counts] of Object.entries(dropped)) {
    for (const [reason, n] of Object.entries(counts)) {
      rows.push(`<tr><th>${esc(who)}</th><td>${esc(reason)}</td><td>${n}</td></tr>`);
    }
  }
  $("dropped").innerHTML = rows.length ? rows.join("") : "<tr><td>none</td></tr>";
}

function renderEvents() {
  const items = dash.events.slice(-200).reverse().map((e) => {
    const clock = new Date(e.wall * 1000).toLocaleTimeString("en-GB");
    const when = (e.t === null ? "" : `t=${e.t} `) + clock;
    const detail = Object.entries(e.detail || {}).map(([k, v]) => `${k}=${v}`).join(" ");
    return `<li>${esc(when)} ${esc(e.event)} ${esc(e.subject)} <i>(${esc(e.source)})</i> ${esc(detail)}</li>`;
  });
  $("events").innerHTML = items.join("");
}

function renderSelection(f) {
  const el = $("selection");
  if (dash.selected === null) return;
  if (!f.ids.includes(dash.selected)) {
    el.textContent = `agent ${dash.selected} is not alive at tick ${f.t}`;
    return;
  }
  const j = f.ids.indexOf(dash.selected);
  const d = f.agents[String(dash.selected)];
  const fmt = (m) => (m ? `(${m[0].toFixed(2)}, ${m[1].toFixed(2)}) seen at t=${m[2]}` : "none");
  let text = `agent ${dash.selected} at (${f.x[j][0].toFixed(2)}, ${f.x[j][1].toFixed(2)}), ` +
    `${f.tracking[j] ? "tracking" : "exploring"}; its ${dash.neighbours.length} neighbours: ` +
    dash.neighbours.join(", ");
  if (d) {
    text += `. Memory: ${fmt(d.own)}; offers: ${fmt(d.offer)}`;
    if ("attraction" in d) text += `; attraction point: ${fmt(d.attraction)}`;
    text += `; a_R = ${d.a_r.toFixed(2)}`;
  }
  if (el.textContent !== text) el.textContent = text;
}

function esc(s) {
  return String(s).replace(/[&<>"]/g, (ch) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[ch]);
}

// ---------------------------------------------------------------- input

function select(id) {
  dash.selected = id;
  dash.neighbours = [];  // until the server answers the selection with them
  send({ type: "select", ids: id === null ? [] : [id] });
  if (id !== null) $("fault-agent").value = id;
  else $("selection").textContent = "Click an agent to see its k neighbours and its memory.";
  if (dash.frame) render();
}

$("arena").addEventListener("click", (ev) => {
  const f = dash.frame;
  if (!f) return;
  const c = $("arena"), r = c.getBoundingClientRect();
  const s = c.width / f.arena, scale = c.width / r.width;
  const cx = (ev.clientX - r.left) * scale, cy = (ev.clientY - r.top) * scale;
  let best = null, bestD = 12 * 12;  // within 12 pixels
  f.ids.forEach((id, j) => {
    const dx = f.x[j][0] * s - cx, dy = c.height - f.x[j][1] * s - cy;
    if (dx * dx + dy * dy < bestD) { bestD = dx * dx + dy * dy; best = id; }
  });
  select(best);
});

for (const b of document.querySelectorAll("#controls button")) {
  b.addEventListener("click", () => {
    const agent = Number($("fault-agent").value);
    $("fault-reply").textContent = `${b.dataset.action} agent ${agent}...`;
    send({ type: "fault", action: b.dataset.action, agent });
  });
}
for (const op of ["pause", "resume"]) {
  $(`replay-${op}`).addEventListener("click", () => {
    $("replay-reply").textContent = "";
    send({ type: "replay", op });
  });
}
// Seeking sends a tick; the server answers only when it refuses one.
function seek(value) {
  seekDragging = false;
  $("replay-reply").textContent = "";
  send({ type: "replay", op: "seek", value: Math.round(Number(value)) });
}
$("replay-seek").addEventListener("input", (ev) => {
  seekDragging = true;
  $("replay-tick").value = ev.target.value;
});
$("replay-seek").addEventListener("change", (ev) => seek(ev.target.value));
$("replay-tick").addEventListener("change", (ev) => seek(ev.target.value));
$("replay-speed").addEventListener("change",
  (ev) => send({ type: "replay", op: "speed", value: Number(ev.target.value) }));

window.dashSelect = select;  // tests select an agent without a mouse
connect();
