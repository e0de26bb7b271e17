// helilab dashboard page: a scope of the bus. Draws the frames the server sends (min/max/last per interval
// and vehicle) with uPlot: outputs against the command tracked, inputs against their limits, states; shows
// status, safety, link health, live tracking metrics, progress and rigs, live fleets first and finished ones
// collapsed below. Scope controls: pause (P), time window, drag on a chart to zoom a time window (all charts
// follow; double-click or "follow live" to return), the signal groups shown, a click on a legend key hides
// or shows that signal. STOP posts one small request to the dashboard's stop endpoint (its own port: no chart
// traffic in front of it). The page's data needs the token too: header X-Helilab-Token on /api, a
// "helilab.token.<base64url>" subprotocol on /ws. window.helilab holds the page's state (read by the
// browser tests).
"use strict";

const KEEP_S = 120;             // live: seconds of history kept for the charts (the window shows a part)
// matplotlib's tab10, in order, as fleet/style.py (one visual language with the figures): signal j of a
// chart takes colour j; the second input (V_b) is also dashed; limits red dotted, commands black dashed
const PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                 "#bcbd22", "#17becf"];
const LIMIT = "#d62728", COMMAND = "#212529";
const INPUT_DASH = [null, [8, 4], [2, 3], [8, 3, 2, 3]];
const DISPLAY = {               // SI -> display units (README: figures use degrees)
  "rad": [180 / Math.PI, "deg"], "rad/s": [180 / Math.PI, "deg/s"],
};
const GROUPS = ["outputs", "inputs", "states"];

const state = window.helilab = {
  mode: null, ws: "connecting", messages: 0, frames: 0, vehicles: {}, stop: null, lastState: null, stopPort: null,
  paused: false, windowS: 20, zoom: null, show: {outputs: true, inputs: true, states: false}, hidden: {},
  fleets: {}, strategies: {},
};
const cards = {};               // key -> {root, data, charts, info, fleet}
const blocks = {};              // fleet label -> {root, row, cards}
let drawPending = false;

function legendKey(color, text, dash) {
  const s = el("span", {class: "key" + (dash ? " dashed" : "")}, text);
  s.style.borderColor = color;
  return s;
}
function display(unit) { return DISPLAY[unit] || [1, unit]; }
function num(v, digits = 2) {   // fixed digits, no "-0.00"
  if (v === null || v === undefined || !isFinite(v)) return "not known";
  return (Math.abs(v) < 0.5 * 10 ** -digits ? 0 : Number(v)).toFixed(digits);
}
function el(tag, attrs = {}, text = "") {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text) e.textContent = text;
  return e;
}
function fleetOf(key) { return key.slice(0, key.lastIndexOf("/")); }
function safeId(text) { return text.replace(/[^A-Za-z0-9_-]/g, "_"); }
function units(list) { return [...new Set(list)].join(", "); }

// -------------------------------------------------------------------- fleets
function block(label) {
  if (blocks[label]) return blocks[label];
  const root = el("section", {class: "fleet-block", id: "f-" + safeId(label), "data-fleet": label});
  const row = el("div", {class: "fleet"});
  const grid = el("div", {class: "cards"});
  root.append(row, grid);
  document.getElementById("live").append(root);
  return blocks[label] = {root, row, grid, phase: "waiting"};
}

function place(label, phase) {   // live (flying, waiting) fleets on top, finished ones collapsed below
  const b = block(label);
  const where = document.getElementById(phase === "finished" ? "finished-fleets" : "live");
  if (b.root.parentElement !== where) where.append(b.root);
  b.phase = phase;
  const n = document.getElementById("finished-fleets").children.length;
  const details = document.getElementById("finished");
  details.style.display = n ? "" : "none";
  if (!state.finishedToggled) details.open = document.getElementById("live").children.length === 0;
  document.getElementById("finished-count").textContent = `${n} finished fleet${n === 1 ? "" : "s"}`;
}

// ------------------------------------------------------------------ vehicles
function card(key) {
  if (cards[key]) return cards[key];
  const root = el("div", {class: "vehicle", id: "v-" + safeId(key)});
  const head = el("h3");
  head.append(el("span", {class: "name"}, key.slice(key.lastIndexOf("/") + 1)), el("span", {class: "badge rig"}, "rig: not heard yet"),
              el("span", {class: "badge agent"}, "agent: not heard yet"));
  const facts = el("div", {class: "facts"}), safe = el("div", {class: "safe"}), metrics = el("div", {class: "metrics"});
  const parts = {};
  for (const g of GROUPS) {
    parts[g] = {box: el("div", {class: "chart-box " + g}), title: el("div", {class: "chart-title"}), plot: el("div", {class: "chart " + g})};
    parts[g].box.append(parts[g].title, parts[g].plot);
  }
  root.append(head, facts, safe, metrics, ...GROUPS.map(g => parts[g].box));
  const fleet = fleetOf(key);
  block(fleet).grid.append(root);
  const c = {root, head, facts, safe, metrics, parts, fleet, info: null, charts: {},
             data: {t: [], z: [], c: [], u: [], x: []}};   // per frame {min, max, last}
  state.vehicles[key] = {points: 0, samples: 0, lastT: null, tick: -1, fleet};
  return cards[key] = c;
}

function seriesOf(c, group) {     // uPlot series, bands and title keys of one group of one vehicle
  const info = c.info, series = [{label: "t [s]"}], bands = [], keys = [];
  if (group === "outputs") {
    info.outputs.forEach((name, j) => {
      const unit = display(info.output_units[j])[1], col = PALETTE[j % PALETTE.length];
      const hi = series.push({label: `${name} max [${unit}]`, stroke: col, width: 1, scale: "y"}) - 1;
      series.push({label: `${name} min [${unit}]`, stroke: col, width: 1});
      series.push({label: `command ${name} [${unit}]`, stroke: COMMAND, width: 1.5, dash: [6, 4]});
      bands.push({series: [hi, hi + 1], fill: col + "33"});
      keys.push({text: `${name} [${unit}]`, color: col, series: [hi, hi + 1, hi + 2]});
    });
  } else if (group === "inputs") {
    info.inputs.forEach((name, j) => {
      const col = PALETTE[j % PALETTE.length], unit = info.input_units[j], dash = INPUT_DASH[j % INPUT_DASH.length];
      const hi = series.push({label: `${name} max [${unit}]`, stroke: col, width: 1.2, dash}) - 1;
      series.push({label: `${name} min [${unit}]`, stroke: col, width: 1.2, dash});
      bands.push({series: [hi, hi + 1], fill: col + "33"});
      series.push({label: `${name} upper limit`, stroke: LIMIT, width: 1, dash: [2, 3]});
      series.push({label: `${name} lower limit`, stroke: LIMIT, width: 1, dash: [2, 3]});
      keys.push({text: `${name} [${unit}]`, color: col, dash: !!dash, series: [hi, hi + 1]});
    });
  } else {
    (info.states || []).forEach((name, j) => {
      const unit = display(info.state_units[j])[1], col = PALETTE[j % PALETTE.length];
      const s = series.push({label: `${name} [${unit}]`, stroke: col, width: 1}) - 1;
      keys.push({text: `${name} [${unit}]`, color: col, series: [s]});
    });
  }
  return {series, bands, keys};
}

const TITLES = {outputs: "performance outputs (band: min to max per update; dashed: command tracked)",
                inputs: "inputs (band: min to max per update; red dotted: limits)",
                states: "states (last value per update)"};

function yLabel(c, group) {
  const info = c.info;
  if (group === "outputs") return units(info.output_units.map(u => display(u)[1]));
  if (group === "inputs") return units(info.input_units);
  return units((info.state_units || []).map(u => display(u)[1]));
}

function buildChart(c, group) {
  const part = c.parts[group], width = Math.max(480, c.root.clientWidth - 24);
  const {series, bands, keys} = seriesOf(c, group);
  const opts = {
    width, height: 170, series, bands, legend: {show: false},
    scales: {x: {time: false}},
    axes: [{label: "time t [s] (run clock)", labelSize: 18, size: 36}, {label: yLabel(c, group), labelSize: 18}],
    cursor: {drag: {x: true, y: false, setScale: false}},
    hooks: {setSelect: [u => { if (u.select.width > 4) zoomTo(u.posToVal(u.select.left, "x"),
                                                             u.posToVal(u.select.left + u.select.width, "x"));
                               u.setSelect({left: 0, width: 0, top: 0, height: 0}, false); }]},
  };
  part.title.textContent = TITLES[group] + ": ";
  for (const k of keys) {
    const node = legendKey(k.color, k.text, k.dash);
    const id = `${c.fleet}|${group}|${k.text}`;
    node.title = "click: hide or show this signal";
    node.addEventListener("click", () => { state.hidden[id] = !state.hidden[id]; applyHidden(c, group, keys); });
    k.node = node; k.id = id;
    part.title.append(node);
  }
  part.plot.textContent = "";
  const chart = new uPlot(opts, dataOf(c, group), part.plot);
  chart.over.addEventListener("dblclick", () => followLive());
  c.charts[group] = {chart, keys};
  applyHidden(c, group, keys);
}

function applyHidden(c, group, keys) {
  const chart = c.charts[group] && c.charts[group].chart;
  for (const k of keys) {
    const hide = !!state.hidden[k.id];
    if (k.node) k.node.classList.toggle("off", hide);
    if (chart) for (const s of k.series) chart.setSeries(s, {show: !hide});
  }
}

function column(frames, j, which, scale) { return frames.map(f => f ? f[which][j] * scale : null); }

function dataOf(c, group) {
  const d = c.data, info = c.info, cols = [d.t.slice()];   // a copy: a paused chart keeps what it shows
  if (group === "outputs") {
    info.outputs.forEach((_, j) => {
      const [s] = display(info.output_units[j]);
      cols.push(column(d.z, j, "max", s), column(d.z, j, "min", s), column(d.c, j, "last", s));
    });
  } else if (group === "inputs") {
    info.inputs.forEach((_, j) => {
      cols.push(column(d.u, j, "max", 1), column(d.u, j, "min", 1));
      const lo = info.lower ? info.lower[j] : null, hi = info.upper ? info.upper[j] : null;
      cols.push(d.t.map(() => hi), d.t.map(() => lo));
    });
  } else {
    (info.states || []).forEach((_, j) => cols.push(column(d.x, j, "last", display(info.state_units[j])[0])));
  }
  return cols;
}

function addFrame(key, f) {
  const c = card(key), d = c.data;
  if (d.t.length && f.t < d.t[d.t.length - 1] - 1e-9) for (const k of ["t", "z", "c", "u", "x"]) d[k].length = 0;  // a new run
  d.t.push(f.t); d.z.push(f.z); d.c.push(f.c); d.u.push(f.u); d.x.push(f.x || null);
  if (state.mode === "live") {               // keep the last KEEP_S seconds
    let cut = 0;
    while (cut < d.t.length && d.t[cut] < f.t - KEEP_S) cut++;
    if (cut) for (const k of ["t", "z", "c", "u", "x"]) d[k].splice(0, cut);
  }
  const v = state.vehicles[key];
  v.points++; v.samples += f.n; v.lastT = f.t; v.tick = f.tick;
}

function xRange(c) {             // the time window shown: the zoom, else the last windowS seconds
  if (state.zoom) return state.zoom;
  const t = c.data.t;
  if (!t.length) return null;
  const last = t[t.length - 1], first = t[0];
  if (state.windowS === "all" || state.mode !== "live" && state.windowS === "all") return [first, last];
  return [Math.max(first, last - state.windowS), last];
}

function draw(force = false) {
  drawPending = false;
  if (state.paused && !force) return;
  for (const c of Object.values(cards)) {
    if (!c.info || !c.data.t.length) continue;
    for (const g of GROUPS) {
      c.parts[g].box.style.display = state.show[g] ? "" : "none";
      if (!state.show[g]) continue;
      if (!c.charts[g]) buildChart(c, g);
      const chart = c.charts[g].chart;
      if (!state.paused) chart.setData(dataOf(c, g));
      const r = xRange(c);
      if (r && r[1] > r[0]) chart.setScale("x", {min: r[0], max: r[1]});
    }
  }
  state.drawn = (state.drawn || 0) + 1;
}

state.inspect = (key, group) => {   // what one chart shows (for the browser tests): series, data, x window
  const c = cards[key], ch = c && c.charts[group];
  if (!ch) return null;
  const u = ch.chart;
  return {labels: u.series.map(s => s.label), shown: u.series.map(s => s.show), n: u.data[0].length,
          last: u.data[0][u.data[0].length - 1], x: [u.scales.x.min, u.scales.x.max],
          nonNull: u.data.map(col => col.filter(v => v !== null && v !== undefined).length),
          axes: u.axes.map(a => a.label),
          visible: c.parts[group].box.style.display !== "none"};
};

function scheduleDraw() {
  if (!drawPending) { drawPending = true; requestAnimationFrame(() => draw()); }
}

// --------------------------------------------------------------- scope controls
function setPaused(paused) {
  state.paused = paused;
  const b = document.getElementById("pause");
  b.textContent = paused ? "▶ resume (P)" : "❚❚ pause (P)";
  b.classList.toggle("on", paused);
  document.getElementById("scope-state").textContent = paused ? (state.zoom ? "paused, zoomed" : "paused")
                                                               : (state.zoom ? "zoomed" : "following live");
  if (!paused) draw(true);
}

function zoomTo(t0, t1) {
  if (!(t1 > t0)) return;
  state.zoom = [t0, t1];
  if (state.mode === "live") setPaused(true); else setPaused(false);
  draw(true);
}

function followLive() {
  state.zoom = null;
  setPaused(false);
  draw(true);
}

function wireScope() {
  document.getElementById("finished-count").addEventListener("click", () => { state.finishedToggled = true; });
  document.getElementById("pause").addEventListener("click", () => setPaused(!state.paused));
  document.getElementById("unzoom").addEventListener("click", followLive);
  const win = document.getElementById("window");
  win.addEventListener("change", () => { state.windowS = win.value === "all" ? "all" : Number(win.value); state.zoom = null; draw(true); });
  for (const g of GROUPS) {
    const box = document.getElementById("show-" + g);
    box.checked = state.show[g];
    box.addEventListener("change", () => { state.show[g] = box.checked; draw(true); });
  }
  document.addEventListener("keydown", e => {
    if (e.code === "KeyP" && e.target.tagName !== "INPUT") { e.preventDefault(); setPaused(!state.paused); }
  });
}

// --------------------------------------------------------------------- state
const STATUS_CLASS = {RUNNING: "ok", AIRBORNE: "ok", DONE: "ok", ARMED: "warn", IDLE: "idle", ABORTED: "bad",
                      ERROR: "bad", REFUSED: "bad", completed: "ok"};
const STATUS_WORDS = {RUNNING: "flying", AIRBORNE: "airborne", DONE: "done", ARMED: "armed", IDLE: "idle",
                      ABORTED: "aborted", ERROR: "error", REFUSED: "refused", completed: "completed"};

function badge(node, label, status) {
  const code = status ? status.code : null;
  const words = code ? (STATUS_WORDS[code] || code) : "not heard yet";
  node.textContent = `${label}: ${words}${status && status.inferred ? " (data flowing)" : ""}`;
  node.className = `badge ${label} ${STATUS_CLASS[code] || (String(code).startsWith("aborted") ? "bad" : "idle")}`;
}

function linkFacts(link) {
  if (!link) return [["link", "no timing (simulated in one process)"]];
  if (link.p50_us === 0 && link.p99_us === 0 && !link.misses && !link.lost)
    return [["link", "no timing recorded (a replay of a simulation)"]];
  const win = link.window_s ? `last ${link.window_s} s` : "whole run";
  const ms = v => v === null || v === undefined ? "a command lost" : `${(v / 1000).toFixed(2)} ms`;
  return [["latency (state to command) median", ms(link.p50_us)], ["99th percentile", ms(link.p99_us)],
          ["deadline misses", `${link.misses} of ${link.ticks} ticks (${win})`],
          ["commands lost", `${link.lost} (${win})`]];
}

function metricsText(m) {
  if (!m || !m.outputs) return "";
  const lines = [];
  for (const [name, o] of Object.entries(m.outputs)) {
    const sr = o.step_response, unit = o.unit;
    let step;
    if (!sr) step = "no step in the command yet";
    else if (sr.basis !== "step") step = `not a step reference; settled to 2 % of its range ${sr.settling_time === null ? "not yet" : "after " + num(sr.settling_time) + " s"}`;
    else step = [`rise ${sr.rise_time === null ? "not yet" : num(sr.rise_time) + " s"}`,
                 `overshoot ${num(sr.overshoot_percent, 1)} %`,
                 `2 % settling ${sr.settling_time === null ? "not yet" : num(sr.settling_time) + " s"}`].join(" · ");
    lines.push(`${name}: L2 error ${num(o.l2, 3)} ${unit}·s^0.5 · final error ${num(o.final_error, 3)} ${unit} · ${step}`);
  }
  const span = `t = ${num(m.since, 1)} to ${num(m.until, 1)} s`;
  return `tracking (${span}, as report.json): ` + lines.join("  |  ");
}

function safeText(v) {
  const s = v.safe;
  if (!s) return [v.reason || "", v.reason ? "note" : ""];
  const descent = s.descent_s !== undefined && s.descent_s !== null ? `, descent ${Number(s.descent_s).toFixed(2)} s` : "";
  if (s.status === "DONE" && s.landed !== false)
    return [`landed: ${s.reason || "run completed"}${descent}, motors off`, "calm"];
  return [`SAFE STATE after ${s.status === "DONE" ? "the run" : "an abort"}: ${s.reason}` +
          ` (${s.landed ? "landed" : "NOT landed"}${descent})`, "alarm"];
}

function showState(s) {
  state.lastState = s;
  const linkEl = document.getElementById("link");
  if (s.bus && !s.bus.connected) {
    linkEl.textContent = `no bus at ${s.bus.endpoints.join(", ")}${s.bus.error ? ": " + s.bus.error : ": trying"}`;
    linkEl.className = "badge bad"; linkEl.title = linkEl.textContent;
  } else if (state.ws === "open") { linkEl.textContent = "live"; linkEl.className = "badge ok"; }
  for (const [key, v] of Object.entries(s.vehicles || {})) {
    const c = card(key);
    if (v.info && !c.info) { c.info = v.info; scheduleDraw(); }
    if (v.info && c.info && (c.info.lower === null) !== (v.info.lower === null)) { c.info = v.info; c.charts = {}; scheduleDraw(); }
    const st = v.status || {};
    badge(c.head.querySelector(".rig"), st.run ? "run" : "rig", st.run || st.rig);
    const agent = c.head.querySelector(".agent");
    if (st.run || v.replay) agent.style.display = "none"; else badge(agent, "agent", st.agent);  // a replay has no agent
    const facts = [
      ["type", v.info ? v.info.type : "not announced yet"],
      ["rate", v.rate_hz ? `${num(v.rate_hz, 0)} Hz` : "set by the run"],
      ["tick", v.tick >= 0 ? String(v.tick) : "none yet"],
    ];
    if (v.progress !== null && v.progress !== undefined) facts.push(["progress", `${(100 * v.progress).toFixed(1)} %`]);
    facts.push(...linkFacts(v.link));
    c.facts.textContent = "";
    for (const [k, val] of facts) { const sp = el("span"); sp.append(`${k} `, el("b", {}, String(val))); c.facts.append(sp); }
    const [text, kind] = safeText(v);
    c.safe.textContent = text; c.safe.className = "safe " + kind;
    c.metrics.textContent = metricsText(v.metrics);
    Object.assign(state.vehicles[key], {status: st, safe: v.safe, metrics: v.metrics, replay: v.replay});
  }
  const lines = [];
  for (const [label, f] of Object.entries(s.fleets || {})) {
    state.fleets[label] = f;
    const b = block(label);
    place(label, f.phase || "waiting");
    const row = b.row;
    row.textContent = "";
    const name = el("b", {class: "fleet-name"}, label);
    row.append(name);
    if (f.replay) row.append(el("span", {class: "badge replay"}, "replay"));
    row.append(el("span", {class: "badge phase " + (f.phase || "")}, {flying: "flying", finished: "finished", waiting: "waiting"}[f.phase] || "?"));
    if (f.strategy) {
      const st = state.strategies[f.strategy];
      const tag = el("span", {class: "strategy"}, f.strategy);
      if (st) tag.style.borderColor = st.color;
      row.append(tag);
    }
    const facts = [];
    if (f.run) facts.push(`run ${f.run}`);
    facts.push(f.control ? `last control: ${f.control}` : "no control message seen");
    if (f.mode) facts.push(f.mode);
    row.append(el("span", {class: "fleet-facts"}, facts.join(" · ")));
    const ticks = Math.max(0, ...Object.values(s.vehicles || {}).filter(v => v.fleet === label).map(v => v.tick + 1));
    const p = f.ticks ? Math.min(1, ticks / f.ticks) : 0;
    const bar = el("div", {class: "progress"}); const fill = el("div"); fill.style.width = `${100 * p}%`; bar.append(fill);
    const dur = f.duration ? ` · ${Number(f.duration).toFixed(1)} s run` : "";
    const flown = f.flown ? `${f.flown.ticks} ticks (${Number(f.flown.t).toFixed(1)} s) flown` : "nothing flown yet";
    row.append(bar, el("span", {class: "length"}, f.ticks ? `${ticks} of ${f.ticks} ticks${dur}`
      : `${flown}; run length not readable (monitors may not read the run configuration)`));
    for (const line of f.log || []) lines.push(`${line.time || "        "}  ${label}: ${line.text}`);
  }
  document.getElementById("log").textContent = lines.join("\n") || "nothing said on the bus yet";
  const body = document.querySelector("#rigs tbody");
  body.textContent = "";
  for (const r of s.rigs || []) {
    const tr = el("tr"), sw = r.software || {};
    const rate = r.rate_hz ? `${r.rate_hz} Hz` : "set by the run";
    for (const v of [r.fleet, r.id, r.type, r.replay ? "replay (no rig)" : r.driver, rate, sw.helilab, sw.zenoh, sw.wire])
      tr.append(el("td", {}, String(v ?? "not said")));
    body.append(tr);
  }
}

// ---------------------------------------------------------------------- stop
function token() { return document.getElementById("password").value; }

function stopText(r, body) {
  const sent = (body.sent || []).map(s => s.fleet).join(", ");
  const failed = (body.failed || []).map(f => `${f.fleet} (${f.error})`).join(", ");
  if (failed) return `STOP FAILED for ${failed}` + (sent ? `; sent to ${sent}` : "");
  return r.ok ? `STOP sent to ${sent}` : `refused: ${body.error}`;
}

async function emergencyStop() {
  const out = document.getElementById("stopresult");
  sessionStorage.setItem("helilab-token", token());
  out.textContent = "sending STOP...";
  state.stop = {status: "pending"};
  try {  // a CORS "simple" request (text/plain body): no preflight round trip before the stop
    const url = `${location.protocol}//${location.hostname}:${state.stopPort}/stop`;
    const r = await fetch(url, {method: "POST", body: token(), keepalive: true, cache: "no-store"});
    const body = await r.json();
    state.stop = {status: r.status, body};
    out.textContent = stopText(r, body);
    out.className = r.ok ? "" : "bad";
  } catch (e) {
    state.stop = {status: "error", error: String(e)};
    out.textContent = `STOP failed: ${e}`;
  }
}

document.getElementById("stop").addEventListener("click", emergencyStop);
document.addEventListener("keydown", e => {
  if (e.code === "Space" && e.target.tagName !== "INPUT" && e.target.tagName !== "TEXTAREA") {
    e.preventDefault();
    emergencyStop();
  }
});

// -------------------------------------------------------------------- wiring
function tokenProtocol(text) {   // base64url of the UTF-8 token, no padding (fleet/dashboard/guard.py)
  const bytes = new TextEncoder().encode(text);
  return "helilab.token." + btoa(String.fromCharCode(...bytes)).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, "");
}

function connect() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`,
                           ["helilab", tokenProtocol(token())]);
  const linkEl = document.getElementById("link");
  let opened = false;
  ws.onopen = () => { opened = true; state.ws = "open"; linkEl.textContent = "live"; linkEl.className = "badge ok"; };
  ws.onclose = () => {
    state.ws = "closed";
    linkEl.textContent = opened ? "disconnected, retrying" : "refused (token? too many pages?), retrying";
    linkEl.className = "badge bad";
    setTimeout(connect, 1000);
  };
  ws.onmessage = ev => {
    const msg = JSON.parse(ev.data);
    state.messages++;
    for (const frame of msg.frames) {
      state.frames++;
      for (const [key, f] of Object.entries(frame)) addFrame(key, f);
    }
    if (msg.state) showState(msg.state);
    if (!document.hidden) scheduleDraw();
  };
}

async function loadStyles() {     // fleet/style.py's strategy colours, if the figures' table is shipped
  try {
    const r = await fetch("/static/style.json", {cache: "no-store"});
    if (r.ok) state.strategies = (await r.json()).strategies || {};
  } catch (e) { /* no table: strategies shown without colour */ }
}

async function start() {
  wireScope();
  setPaused(false);
  loadStyles();
  const hash = new URLSearchParams(location.hash.slice(1));
  document.getElementById("password").value = hash.get("token") || sessionStorage.getItem("helilab-token") || "";
  const r = await fetch("/api/info", {headers: {"X-Helilab-Token": token()}, cache: "no-store"});
  if (!r.ok) {               // no data without the token: ask for it, try again when it is typed
    const linkEl = document.getElementById("link");
    linkEl.textContent = "enter the token"; linkEl.className = "badge bad";
    document.getElementById("password").addEventListener("change", () => {
      sessionStorage.setItem("helilab-token", token()); location.reload(); }, {once: true});
    return;
  }
  sessionStorage.setItem("helilab-token", token());
  const info = await r.json();
  state.mode = info.mode;
  state.stopPort = info.stop_port;
  document.getElementById("title").textContent = info.title;
  if (info.mode === "live") { connect(); return; }
  state.windowS = "all";
  document.getElementById("window").value = "all";
  document.getElementById("pause").disabled = true;
  document.getElementById("stop").disabled = true;
  const linkEl = document.getElementById("link");
  linkEl.textContent = "log"; linkEl.className = "badge idle";
  const log = await (await fetch("/api/log", {headers: {"X-Helilab-Token": token()}})).json();
  for (const frame of log.frames) { state.frames++; for (const [key, f] of Object.entries(frame)) addFrame(key, f); }
  showState(log.state);
  state.loaded = true;
  draw(true);
}

start();
