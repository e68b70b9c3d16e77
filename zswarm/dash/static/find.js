// Finding agents on the arena: the id of the agent under the pointer (a
// tip beside it, and the canvas's title), and a search box that selects an
// agent by id as a click does (dash.js's select).
"use strict";

const HOVER_PX = 10;  // an agent within this many canvas pixels of the pointer is the one meant

// The agent nearest to canvas pixel (cx, cy) within `px` pixels, or null.
function agentAt(f, cx, cy, px) {
  const c = $("arena"), s = c.width / f.arena;
  let best = null, bestD = px * px;
  f.ids.forEach((id, j) => {
    const dx = f.x[j][0] * s - cx, dy = c.height - f.x[j][1] * s - cy;
    if (dx * dx + dy * dy < bestD) { bestD = dx * dx + dy * dy; best = j; }
  });
  return best;
}

function showTip(ev) {
  const f = dash.frame, tip = $("arena-tip"), c = $("arena");
  if (!f) return;
  const r = c.getBoundingClientRect(), scale = c.width / r.width;
  const j = agentAt(f, (ev.clientX - r.left) * scale, (ev.clientY - r.top) * scale, HOVER_PX);
  if (j === null) {
    tip.hidden = true;
    dash.hovered = null;
    c.title = "click an agent to see its neighbours and memory";
    return;
  }
  const id = f.ids[j];
  const text = `agent ${id}: ${f.tracking[j] ? "tracking" : "exploring"} at (${f.x[j][0].toFixed(2)}, ` +
    `${f.x[j][1].toFixed(2)})`;
  dash.hovered = id;
  tip.textContent = text;
  c.title = text;
  tip.style.left = `${ev.clientX - c.parentElement.getBoundingClientRect().left + 14}px`;
  tip.style.top = `${ev.clientY - c.parentElement.getBoundingClientRect().top + 14}px`;
  tip.hidden = false;
}

$("arena").addEventListener("mousemove", showTip);
$("arena").addEventListener("mouseleave", () => { $("arena-tip").hidden = true; dash.hovered = null; });

// The search box: an id selects that agent (Enter, or leaving the field); anything else says why not.
function findAgent() {
  const text = $("find-agent").value.trim(), f = dash.frame, say = $("find-reply");
  if (text === "") { say.textContent = ""; return; }
  const id = Number(text);
  if (!Number.isInteger(id) || id < 0) { say.textContent = `"${text}" is not an agent id`; return; }
  if (!f || !f.ids.includes(id)) { say.textContent = `agent ${id} is not alive`; return; }
  say.textContent = "";
  select(id);
}

$("find-agent").addEventListener("change", findAgent);
$("find-agent").addEventListener("keydown", (ev) => { if (ev.key === "Enter") findAgent(); });
