// hallnav dashboard page: the telemetry stream (WebSocket /ws) drawn on the map, and operator actions.
// Plain JS, no build step, nothing fetched from elsewhere. The server sends a snapshot, then deltas
// (the latest value of each changed topic: "<robot>/<kind>", "fleet", "map") ten times a second.
"use strict";

const SVGNS = "http://www.w3.org/2000/svg";
const ACTIVE = new Set(["planned", "dispatched", "underway", "paused"]);
const S = {
  values: {},          // topic -> latest value
  geo: null,           // the map's geometry (built from the "map" topic)
  selected: null,      // the robot the panel shows and actions address
  operator: null,      // the operator logged in, or null (read-only)
  events: new Map(),   // "robot|t|kind" -> event, from safety telemetry's last_events
  dirty: new Set(),    // topics changed since the last render
  frames: 0,
  lastFrameT: 0,       // server time of the last frame
  scheduled: false,
};
window.hallnav = S;   // for tests and for the curious (devtools)

const $ = (id) => document.getElementById(id);
function el(tag, attrs, parent) {
  const e = document.createElementNS(SVGNS, tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}
const fmt = (v, digits = 0, none = "-") => (v === null || v === undefined ? none : Number(v).toFixed(digits));
const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c]));

// --- geometry -------------------------------------------------------------------

function polyLength(pts) {
  const cum = [0];
  for (let i = 1; i < pts.length; i++) cum.push(cum[i - 1] + Math.hypot(pts[i][0] - pts[i - 1][0], pts[i][1] - pts[i - 1][1]));
  return cum;
}

// Point and heading (radians, map frame) at distance d along a polyline.
function along(line, d) {
  const {pts, cum} = line;
  const total = cum[cum.length - 1];
  d = Math.max(0, Math.min(total, d));
  for (let i = 1; i < pts.length; i++) {
    if (d <= cum[i] || i === pts.length - 1) {
      const seg = cum[i] - cum[i - 1] || 1;
      const f = (d - cum[i - 1]) / seg;
      const [a, b] = [pts[i - 1], pts[i]];
      return {x: a[0] + f * (b[0] - a[0]), y: a[1] + f * (b[1] - a[1]), heading: Math.atan2(b[1] - a[1], b[0] - a[0])};
    }
  }
  return {x: pts[0][0], y: pts[0][1], heading: 0};
}

function buildGeo(map) {
  const nodes = new Map(map.intersections.map((i) => [i.id, i.xy]));
  const halls = [], directed = new Map();
  for (const h of map.hallways) {
    const pts = [nodes.get(h.from), ...(h.via || []), nodes.get(h.to)];
    const fwd = {pts, cum: polyLength(pts)};
    const rev = {pts: [...pts].reverse(), cum: polyLength([...pts].reverse())};
    const hall = {ids: h.ids, width: h.width, fwd};
    halls.push(hall);
    directed.set(h.ids[0], {line: fwd, hall});
    directed.set(h.ids[1], {line: rev, hall});
  }
  const xs = [...nodes.values()].map((p) => p[0]).concat(map.hallways.flatMap((h) => (h.via || []).map((p) => p[0])));
  const ys = [...nodes.values()].map((p) => p[1]).concat(map.hallways.flatMap((h) => (h.via || []).map((p) => p[1])));
  return {map, nodes, halls, directed, box: [Math.min(...xs), Math.min(...ys), Math.max(...xs), Math.max(...ys)]};
}

function pointOnHallway(id, frac) {
  const d = S.geo && S.geo.directed.get(id);
  if (!d) return null;
  return along(d.line, frac * d.line.cum[d.line.cum.length - 1]);
}

// Where to draw a robot: its pose's x, y when the service knows them; else along its hallway.
function robotPlace(pose) {
  if (!pose) return null;
  if (typeof pose.x === "number" && typeof pose.y === "number") {
    let heading = typeof pose.heading === "number" ? pose.heading : null;
    if (heading === null && pose.hallway) heading = (pointOnHallway(pose.hallway, 0.5) || {heading: 0}).heading;
    return {x: pose.x, y: pose.y, heading: heading || 0, exact: true};
  }
  if (!pose.hallway || !S.geo || !S.geo.directed.get(pose.hallway)) return null;
  const line = S.geo.directed.get(pose.hallway).line;
  if (typeof pose.along_m === "number") return {...along(line, pose.along_m), exact: false};
  return {...pointOnHallway(pose.hallway, 0.5), exact: false};
}

// --- the map --------------------------------------------------------------------

const layers = {};
function drawMap() {
  const svg = $("map");
  svg.textContent = "";
  const g = S.geo;
  const pad = 4;
  const [x0, y0, x1, y1] = g.box;
  svg.setAttribute("viewBox", `${x0 - pad} ${-y1 - pad} ${x1 - x0 + 2 * pad} ${y1 - y0 + 2 * pad}`);
  for (const name of ["halls", "marks", "labels", "routes", "places", "robots"]) layers[name] = el("g", {id: `layer-${name}`}, svg);
  for (const h of g.halls) {
    const points = h.fwd.pts.map((p) => `${p[0]},${-p[1]}`).join(" ");
    const line = el("polyline", {points, class: "hall", "stroke-width": h.width, "data-hallway": h.ids[0]}, layers.halls);
    line.addEventListener("click", (ev) => hallMenu(h, ev));
    h.el = line;
    h.mark = el("polyline", {points, class: "hall-mark"}, layers.marks);
    const mid = along(h.fwd, h.fwd.cum[h.fwd.cum.length - 1] / 2);
    const t = el("text", {x: mid.x, y: -mid.y + 0.45, class: "hall-label"}, layers.labels);
    t.textContent = `${h.ids[0]}/${h.ids[1]}`;
  }
  for (const [id, xy] of g.nodes) {
    el("circle", {cx: xy[0], cy: -xy[1], r: 1.1, class: "node"}, layers.labels);
    const t = el("text", {x: xy[0], y: -xy[1] + 0.4, class: "node-label"}, layers.labels);
    t.textContent = id;
  }
  for (const p of g.map.places) {
    const at = pointOnHallway(p.hallway, p.at);
    if (!at) continue;
    const c = el("circle", {cx: at.x, cy: -at.y, r: 1.0, class: "place", "data-place": p.name}, layers.places);
    const title = el("title", {}, c);
    title.textContent = `${p.name}: hallway ${p.hallway} at ${p.at}; click to send the robot there`;
    c.addEventListener("click", (ev) => { ev.stopPropagation(); act("goto", {dest: p.name}); });
    const t = el("text", {x: at.x + 1.3, y: -at.y - 1.0, class: "place-label"}, layers.places);
    t.textContent = p.name;
  }
  $("map-msg").textContent = "";
  for (const r of robotNames()) S.dirty.add(`${r}/pose`);
  S.dirty.add("fleet");
  S.robotEls = new Map();
  S.routeEls = new Map();
}

function hallMenu(h, ev) {
  ev.stopPropagation();
  const menu = $("hall-menu");
  const closed = new Set(((S.values.fleet || {}).closed) || []);
  const robot = S.selected || "-";
  menu.innerHTML = `<b>hallway ${h.ids[0]}/${h.ids[1]}</b>`
    + `<button data-go="${h.ids[0]}">send ${esc(robot)} to ${h.ids[0]}</button>`
    + `<button data-go="${h.ids[1]}">send ${esc(robot)} to ${h.ids[1]}</button>`
    + (closed.has(h.ids[0]) ? `<button data-hall="open_hallway">open hallway</button>`
                            : `<button data-hall="close_hallway">close hallway</button>`);
  const pane = $("map-pane").getBoundingClientRect();
  menu.style.left = `${Math.min(ev.clientX - pane.left, pane.width - 190)}px`;
  menu.style.top = `${ev.clientY - pane.top}px`;
  menu.hidden = false;
  for (const b of menu.querySelectorAll("button")) {
    b.addEventListener("click", () => {
      menu.hidden = true;
      if (b.dataset.go) act("goto", {dest: b.dataset.go});
      else act(b.dataset.hall, {hallway: h.ids[0]}, true);
    });
  }
}

function robotNames() {
  const names = new Set();
  for (const t of Object.keys(S.values)) if (t.includes("/")) names.add(t.split("/")[0]);
  for (const r of ((S.values.fleet || {}).robots || [])) names.add(r.robot);
  return [...names].sort();
}

function robotClass(name) {
  const safety = S.values[`${name}/safety`] || {};
  const health = S.values[`${name}/health`] || {};
  if (safety.state === "estop" || safety.mode === "estop") return "estop";
  if (health.link === "down" || health.edge_alive === false) return "offline";
  if (safety.state === "stop") return "stop";
  return "ok";
}

function drawRobot(name) {
  if (!S.geo) return;
  const place = robotPlace(S.values[`${name}/pose`]);
  let g = S.robotEls.get(name);
  if (!place) { if (g) g.setAttribute("visibility", "hidden"); return; }
  if (!g) {
    g = el("g", {class: "robot", "data-robot": name}, layers.robots);
    g.inner = el("g", {}, g);
    el("polygon", {points: "1.9,0 -1.1,1.2 -0.6,0 -1.1,-1.2", class: "body"}, g.inner);
    const t = el("text", {x: 1.4, y: -1.4, class: "robot-label"}, g);
    t.textContent = name;
    g.addEventListener("click", (ev) => { ev.stopPropagation(); select(name); });
    S.robotEls.set(name, g);
  }
  g.setAttribute("visibility", "visible");
  g.setAttribute("transform", `translate(${place.x.toFixed(2)},${(-place.y).toFixed(2)})`);
  g.inner.setAttribute("transform", `rotate(${(-place.heading * 180 / Math.PI).toFixed(1)})`);
  g.setAttribute("class", `robot ${robotClass(name)}${name === S.selected ? " sel" : ""}`);
  g.dataset.x = place.x.toFixed(2);
  g.dataset.y = place.y.toFixed(2);
  g.dataset.exact = place.exact;
}

function drawRoute(name) {
  if (!S.geo) return;
  const m = S.values[`${name}/mission`], pose = S.values[`${name}/pose`];
  let line = S.routeEls.get(name);
  const steps = m && ACTIVE.has(m.state) ? (m.steps || []).slice(m.step || 0) : [];
  const parts = [];
  steps.forEach((s, i) => {
    const d = S.geo.directed.get(s.hallway);
    if (!d) return;
    const total = d.line.cum[d.line.cum.length - 1];
    // From where the robot is on its current step (when the pose says), to the stop point on the last.
    const from = i === 0 && pose && pose.hallway === s.hallway && typeof pose.along_m === "number" ? pose.along_m : 0;
    const to = i === steps.length - 1 && s.stop_at !== null && s.stop_at !== undefined ? s.stop_at * total : total;
    const a = along(d.line, from), b = along(d.line, to);
    const p = [[a.x, a.y], ...d.line.pts.filter((_, k) => d.line.cum[k] > from && d.line.cum[k] < to), [b.x, b.y]];
    parts.push("M" + p.map((q) => `${q[0].toFixed(2)},${(-q[1]).toFixed(2)}`).join("L"));
  });
  if (!line) {
    line = el("path", {class: "route", "data-robot": name}, layers.routes);
    S.routeEls.set(name, line);
  }
  line.setAttribute("d", parts.join(" "));
  line.setAttribute("class", `route${name === S.selected ? " sel" : ""}`);
  line.dataset.steps = steps.map((s) => s.hallway).join(",");
}

function drawFleetMarks() {
  if (!S.geo) return;
  const fleet = S.values.fleet || {};
  const closed = new Set(fleet.closed || []);
  const blocked = new Set((fleet.blocked || []).flatMap((b) => [b.hallway, b.reverse]));
  for (const h of S.geo.halls) {
    const c = closed.has(h.ids[0]) || closed.has(h.ids[1]);
    const b = blocked.has(h.ids[0]) || blocked.has(h.ids[1]);
    h.el.setAttribute("class", `hall${c ? " closed" : ""}`);
    h.mark.setAttribute("class", `hall-mark${c ? " closed" : b ? " blocked" : ""}`);
    h.el.dataset.closed = c;
    h.el.dataset.blocked = b;
  }
  const n = (fleet.robots || []).length;
  $("fleet-summary").textContent = `${n} robot${n === 1 ? "" : "s"}`
    + (closed.size ? ` · closed ${[...closed].join(", ")}` : "")
    + (blocked.size ? ` · blocked ${[...blocked].join(", ")}` : "");
}

// --- panels ---------------------------------------------------------------------

function select(name) {
  const old = S.selected;
  S.selected = name;
  for (const r of [old, name]) if (r) { S.dirty.add(`${r}/pose`); S.dirty.add(`${r}/mission`); }
  schedule();
}

function drawPanel() {
  const name = S.selected;
  $("sel-name").textContent = name || "-";
  if (!name) return;
  const pose = S.values[`${name}/pose`] || {}, m = S.values[`${name}/mission`] || {};
  const safety = S.values[`${name}/safety`] || {}, h = S.values[`${name}/health`] || {};
  const alive = $("sel-alive");
  alive.textContent = h.edge_alive === false ? "offline" : `link ${h.link || "?"}`;
  alive.className = `badge ${h.link === "up" && h.edge_alive !== false ? "up" : "down"}`;
  const steps = m.steps || [];
  const rows = [
    ["mission", `${m.state || "-"}${m.dest ? ` → ${m.dest}` : ""}${m.id ? ` (${m.id})` : ""}`],
    ["step", m.step === null || m.step === undefined ? "-" : `${m.step + 1} of ${steps.length}: ${steps.map((s) => s.hallway).join(" → ")}`],
    ["reason", m.reason || "-"],
    ["mode", safety.mode || "-"],
    ["safety", `${safety.state || "-"}${safety.reason ? `: ${safety.reason}` : ""}`],
    ["health", `${fmt(h.frame_hz, 1)} Hz · infer ${fmt(h.infer_ms)} ms · e2e ${fmt(h.e2e_ms)} ms`],
    ["link", `${h.link || "-"}, ${h.link_changes || 0} changes · p50 ${fmt(h.latency_p50_ms)} ms · gaps ${h.seq_gaps || 0}`],
    ["bad payloads", `${h.decode_errors || 0}${h.decode_errors ? ` (${Object.entries(h.decode_errors_by_key || {}).map(([k, v]) => `${k} ${v}`).join(", ")})` : ""}`],
    ["position", typeof pose.x === "number" ? `${fmt(pose.x, 1)}, ${fmt(pose.y, 1)} m (${pose.source || "?"})`
                                            : pose.hallway ? `hallway ${pose.hallway} (no metric position)` : "unknown"],
  ];
  $("sel-info").innerHTML = rows.map(([k, v]) => `<dt>${k}</dt><dd data-field="${k}">${esc(v)}</dd>`).join("");
  const drive = pose.driveable;
  $("pred-drive").setAttribute("points", Array.isArray(drive) && drive.length === 64
    ? "0,360 " + drive.map((v, i) => `${i * 10 + 5},${(360 - v / 255 * 360).toFixed(1)}`).join(" ") + " 640,360" : "");
  const goal = pose.goal;
  $("pred-goal").setAttribute("cx", goal ? goal[0] * 640 : -20);
  $("pred-goal").setAttribute("cy", goal ? goal[1] * 360 : -20);
  $("pred-text").textContent = `hallway ${pose.hallway ?? "-"} (raw ${pose.hallway_raw ?? "-"}, confidence ${fmt(pose.hallway_conf, 2)})`
    + ` · intersection ${fmt(pose.intersection, 2)} · goal ${goal ? goal.map((v) => v.toFixed(2)).join(", ") : "-"}`
    + (Array.isArray(drive) ? "" : " · no driveable boundary in the telemetry");
}

function drawTable(changed) {
  const body = document.querySelector("#robots tbody");
  const names = robotNames();
  if (!S.rows) S.rows = new Map();
  for (const name of names) {
    if (S.rows.has(name) && !changed.has(name)) continue;
    let tr = S.rows.get(name);
    if (!tr) {
      tr = document.createElement("tr");
      tr.dataset.robot = name;
      tr.addEventListener("click", () => select(name));
      S.rows.set(name, tr);
      const after = [...S.rows.keys()].sort().find((n) => n > name && S.rows.get(n).parentNode);
      body.insertBefore(tr, after ? S.rows.get(after) : null);
    }
    const m = S.values[`${name}/mission`] || {}, sf = S.values[`${name}/safety`] || {};
    const h = S.values[`${name}/health`] || {}, p = S.values[`${name}/pose`] || {};
    tr.className = name === S.selected ? "sel" : "";
    tr.innerHTML = `<td>${esc(name)}</td><td class="${h.link === "up" ? "" : "bad"}">${esc(h.link || "-")}</td>`
      + `<td>${esc(sf.mode || "-")}</td><td class="${["stop", "estop"].includes(sf.state) ? "bad" : ""}">${esc(sf.state || "-")}</td>`
      + `<td>${esc(m.state || "-")}${m.dest ? " → " + esc(m.dest) : ""}</td><td>${p.hallway ?? "-"}</td><td>${fmt(h.frame_hz, 1)}</td>`;
  }
}

function collectEvents(name) {
  const sf = S.values[`${name}/safety`];
  for (const e of (sf && sf.last_events) || []) {
    const k = `${name}|${e.t}|${e.kind}`;
    if (!S.events.has(k)) S.events.set(k, {...e, robot: name});
  }
  if (S.events.size > 400) {
    const keep = [...S.events.entries()].sort((a, b) => b[1].t - a[1].t).slice(0, 200);
    S.events = new Map(keep);
  }
}

function drawEvents() {
  const list = [...S.events.values()].sort((a, b) => b.t - a.t).slice(0, 30);
  $("events").innerHTML = list.map((e) => `<li class="${esc(e.kind)}">${new Date(e.t * 1000).toLocaleTimeString()} `
    + `<b>${esc(e.robot)}</b> ${esc(e.kind)}${e.hallway ? ` (hallway ${e.hallway})` : ""}${e.detail ? `: ${esc(e.detail)}` : ""}</li>`).join("");
}

// --- rendering: at most once per animation frame --------------------------------

function schedule() {
  if (S.scheduled) return;
  S.scheduled = true;
  requestAnimationFrame(render);
}

function render() {
  S.scheduled = false;
  const dirty = S.dirty;
  S.dirty = new Set();
  if (dirty.has("map") && S.values.map) {
    try { S.geo = buildGeo(S.values.map); drawMap(); } catch (err) { $("map-msg").textContent = `bad map: ${err}`; }
    for (const r of robotNames()) { dirty.add(`${r}/pose`); dirty.add(`${r}/mission`); }
    dirty.add("fleet");
  }
  const changed = new Set();
  let events = false;
  for (const topic of dirty) {
    if (topic === "fleet") { drawFleetMarks(); for (const r of robotNames()) changed.add(r); continue; }
    if (!topic.includes("/")) continue;
    const [name, kind] = topic.split("/");
    changed.add(name);
    if (kind === "pose" || kind === "safety" || kind === "health") drawRobot(name);
    if (kind === "mission" || kind === "pose") drawRoute(name);
    if (kind === "safety") { collectEvents(name); events = true; }
  }
  if (!S.selected) { const names = robotNames(); if (names.length) select(names[0]); }
  if (changed.size) drawTable(changed);
  if (S.selected && changed.has(S.selected)) drawPanel();
  if (events) drawEvents();
}

// --- the stream -----------------------------------------------------------------

let backoff = 500;
function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onopen = () => { backoff = 500; $("conn").textContent = "live"; $("conn").className = "badge up"; };
  ws.onmessage = (msg) => {
    let frame;
    try { frame = JSON.parse(msg.data); } catch (err) { return; }
    if (frame.type === "snapshot") { S.values = {}; S.routeEls && S.routeEls.clear(); }
    if (frame.type !== "snapshot" && frame.type !== "delta") return;
    for (const [topic, value] of Object.entries(frame.values || {})) { S.values[topic] = value; S.dirty.add(topic); }
    S.frames += 1;
    S.lastFrameT = frame.t;
    schedule();
  };
  ws.onclose = () => {
    $("conn").textContent = "reconnecting"; $("conn").className = "badge down";
    setTimeout(connect, backoff);
    backoff = Math.min(backoff * 2, 8000);
  };
}

// --- operator -------------------------------------------------------------------

async function post(path, body) {
  const r = await fetch(path, {method: "POST", headers: {"Content-Type": "application/json"},
                               body: JSON.stringify(body || {}), credentials: "same-origin"});
  let value;
  try { value = await r.json(); } catch (err) { value = {ok: false, reason: `HTTP ${r.status}`}; }
  return {status: r.status, value};
}

function setOperator(name) {
  S.operator = name;
  document.body.classList.toggle("ro", !name);
  $("login").hidden = !!name;
  $("whoami").hidden = !name;
  $("whoami-name").textContent = name ? `operator ${name}` : "";
}

async function act(action, extra, fleetWide) {
  const robot = S.selected;
  const reply = $("reply");
  if (!fleetWide && !robot) { reply.dataset.ok = "false"; reply.textContent = "select a robot first"; return; }
  const body = fleetWide ? {action, ...extra} : {action, robot, ...extra};
  const what = `${action.replace("_", " ")} ${fleetWide ? extra.hallway : robot}${extra && extra.dest ? ` → ${extra.dest}` : ""}`;
  reply.dataset.ok = ""; reply.dataset.action = action; reply.textContent = `${what}: sent ...`;
  const {status, value} = await post("/api/action", body);
  reply.dataset.ok = String(!!value.ok);
  reply.dataset.code = value.code || "";
  reply.dataset.status = status;
  let text = `${what}: ${value.ok ? "accepted" : `refused (${value.code || status})`}`;
  if (value.reason) text += `: ${value.reason}`;
  if (value.mission) text += ` · mission ${value.mission} ${value.state || ""}`;
  if (value.steps && value.steps.length) text += ` · route ${value.steps.map((s) => s.hallway).join(" → ")}`;
  if (value.service && value.service.reason) text += ` · service: ${value.service.reason}`;
  reply.textContent = text;
}

function init() {
  setOperator(null);
  $("map").addEventListener("click", (ev) => { if (ev.target === $("map")) $("hall-menu").hidden = true; });
  fetch("/api/whoami", {credentials: "same-origin"}).then((r) => r.json()).then((v) => setOperator(v.operator)).catch(() => {});
  $("login").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    $("login-msg").textContent = "logging in ...";
    const {value} = await post("/api/login", {user: $("login-user").value, password: $("login-password").value});
    $("login-password").value = "";
    $("login-msg").textContent = value.ok ? "" : (value.reason || "login failed");
    if (value.ok) setOperator(value.operator);
  });
  $("logout").addEventListener("click", async () => { await post("/api/logout"); setOperator(null); });
  for (const b of document.querySelectorAll("#actions button")) b.addEventListener("click", () => act(b.dataset.action, {}));
  connect();
}

init();
