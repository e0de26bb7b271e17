// helilab dashboard page: draws the frames the server sends (min/max/last per interval and vehicle)
// with uPlot, shows status, safety, link health, progress and rigs; STOP posts one small request to the
// dashboard's stop endpoint (its own port: no chart traffic in front of it). The page's data needs the token
// too: header X-Helilab-Token on /api, a "helilab.token.<base64url>" subprotocol on /ws.
// window.helilab holds the page's state (read by the browser tests).
"use strict";

const WINDOW_S = 20;            // live: seconds of history on the charts
const COLORS = ["#1971c2", "#e8590c", "#2f9e44", "#9c36b5", "#c2255c", "#0c8599"];
const DISPLAY = {               // SI -> display units (README: figures use degrees)
  "rad": [180 / Math.PI, "deg"], "rad/s": [180 / Math.PI, "deg/s"],
};

const state = window.helilab = {
  mode: null, ws: "connecting", messages: 0, frames: 0, vehicles: {}, stop: null, lastState: null, stopPort: null,
};
const cards = {};               // key -> {el, data, charts, info}
let drawPending = false;

function key(color, text) {
  const s = el("span", {class: "key"}, text);
  s.style.borderColor = color;
  return s;
}
function display(unit) { return DISPLAY[unit] || [1, unit]; }
function fmt(v, digits = 0) { return v === null || v === undefined ? "lost" : Number(v).toFixed(digits); }
function el(tag, attrs = {}, text = "") {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text) e.textContent = text;
  return e;
}

// ------------------------------------------------------------------ vehicles
function card(key) {
  if (cards[key]) return cards[key];
  const root = el("div", {class: "vehicle", id: "v-" + key.replace(/[^A-Za-z0-9_-]/g, "_")});
  const head = el("h3");
  head.append(el("span", {class: "name"}, key), el("span", {class: "badge rig"}, "rig ?"),
              el("span", {class: "badge agent"}, "agent ?"));
  const facts = el("div", {class: "facts"});
  const safe = el("div", {class: "safe"});
  const outT = el("div", {class: "chart-title"}, "performance outputs (band: min-max per interval) vs command tracked");
  const outEl = el("div", {class: "chart out"});
  const inT = el("div", {class: "chart-title"}, "inputs (band: min-max) vs limits (dashed)");
  const inEl = el("div", {class: "chart in"});
  root.append(head, facts, safe, outT, outEl, inT, inEl);
  document.getElementById("vehicles").append(root);
  const c = {root, head, facts, safe, outEl, inEl, outTitle: outT, inTitle: inT, info: null, charts: null,
             data: {t: [], z: [], c: [], u: []}};   // z, c, u: per frame {min, max, last}
  state.vehicles[key] = {points: 0, samples: 0, lastT: null, tick: -1};
  return cards[key] = c;
}

function buildCharts(c) {
  const info = c.info, width = Math.max(480, c.root.clientWidth - 24);
  const xs = {x: {time: false}};
  const outSeries = [{label: "t [s]"}], outBands = [];
  info.outputs.forEach((name, j) => {
    const [, unit] = display(info.output_units[j]);
    const col = COLORS[j % COLORS.length];
    const hi = outSeries.push({label: `${name} max [${unit}]`, stroke: col, width: 1}) - 1;
    const lo = outSeries.push({label: `${name} min`, stroke: col, width: 1}) - 1;
    outSeries.push({label: `command ${name}`, stroke: "#212529", width: 1.5, dash: [6, 4]});
    outBands.push({series: [hi, lo], fill: col + "33"});
  });
  const inSeries = [{label: "t [s]"}], inBands = [];
  info.inputs.forEach((name, j) => {
    const col = COLORS[(j + 3) % COLORS.length];
    const unit = info.input_units[j];
    const hi = inSeries.push({label: `${name} max [${unit}]`, stroke: col, width: 1}) - 1;
    const lo = inSeries.push({label: `${name} min`, stroke: col, width: 1}) - 1;
    inBands.push({series: [hi, lo], fill: col + "33"});
    inSeries.push({label: `${name} limits`, stroke: col, width: 1, dash: [3, 3]});
    inSeries.push({label: "", stroke: col, width: 1, dash: [3, 3]});
  });
  const opts = (series, bands) => ({width, height: 170, scales: xs, series, bands, legend: {show: false},
                                    cursor: {drag: {x: true, y: false}}});
  c.outEl.textContent = ""; c.inEl.textContent = "";
  c.outTitle.textContent = "performance outputs (band: min-max per interval; dashed: command tracked): ";
  info.outputs.forEach((name, j) => c.outTitle.append(key(COLORS[j % COLORS.length],
                                                          `${name} [${display(info.output_units[j])[1]}]`)));
  c.inTitle.textContent = "inputs (band: min-max per interval; dotted: limits): ";
  info.inputs.forEach((name, j) => c.inTitle.append(key(COLORS[(j + 3) % COLORS.length],
                                                        `${name} [${info.input_units[j]}]`)));
  c.charts = {out: new uPlot(opts(outSeries, outBands), outData(c), c.outEl),
              in: new uPlot(opts(inSeries, inBands), inData(c), c.inEl)};
}

function column(frames, j, which, scale) { return frames.map(f => f ? f[which][j] * scale : null); }

function outData(c) {
  const d = c.data, info = c.info, cols = [d.t];
  info.outputs.forEach((_, j) => {
    const [s] = display(info.output_units[j]);
    cols.push(column(d.z, j, "max", s), column(d.z, j, "min", s), column(d.c, j, "last", s));
  });
  return cols;
}

function inData(c) {
  const d = c.data, info = c.info, cols = [d.t];
  info.inputs.forEach((_, j) => {
    cols.push(column(d.u, j, "max", 1), column(d.u, j, "min", 1));
    const lo = info.lower ? info.lower[j] : null, hi = info.upper ? info.upper[j] : null;
    cols.push(d.t.map(() => hi), d.t.map(() => lo));
  });
  return cols;
}

function addFrame(key, f) {
  const c = card(key), d = c.data;
  d.t.push(f.t); d.z.push(f.z); d.c.push(f.c); d.u.push(f.u);
  if (state.mode === "live") {               // keep the last WINDOW_S seconds
    let cut = 0;
    while (cut < d.t.length && d.t[cut] < f.t - WINDOW_S) cut++;
    if (cut) for (const k of ["t", "z", "c", "u"]) d[k].splice(0, cut);
  }
  const v = state.vehicles[key];
  v.points++; v.samples += f.n; v.lastT = f.t; v.tick = f.tick;
}

function draw() {
  drawPending = false;
  for (const c of Object.values(cards)) {
    if (!c.info || !c.data.t.length) continue;
    if (!c.charts) buildCharts(c);
    c.charts.out.setData(outData(c));
    c.charts.in.setData(inData(c));
  }
}

function scheduleDraw() {
  if (!drawPending) { drawPending = true; requestAnimationFrame(draw); }
}

// --------------------------------------------------------------------- state
const STATUS_CLASS = {RUNNING: "ok", DONE: "ok", ARMED: "warn", IDLE: "idle", ABORTED: "bad", ERROR: "bad",
                      REFUSED: "bad", completed: "ok"};

function badge(node, label, status) {
  const code = status ? status.code : null;
  node.textContent = `${label} ${code || "?"}${status && status.inferred ? " (data flowing)" : ""}`;
  node.className = `badge ${label} ${STATUS_CLASS[code] || (String(code).startsWith("aborted") ? "bad" : "idle")}`;
}

function showState(s) {
  state.lastState = s;
  for (const [key, v] of Object.entries(s.vehicles)) {
    const c = card(key);
    if (v.info && !c.info) { c.info = v.info; scheduleDraw(); }
    const st = v.status || {};
    badge(c.head.querySelector(".rig"), st.run ? "run" : "rig", st.run || st.rig);
    const agent = c.head.querySelector(".agent");
    if (st.run) agent.style.display = "none"; else badge(agent, "agent", st.agent);
    const link = v.link, win = link && link.window_s ? `last ${link.window_s} s` : "whole run";
    const facts = [
      ["type", v.info ? v.info.type : "?"],
      ["tick", v.tick],
      ["progress", v.progress === null || v.progress === undefined ? "?" : `${(100 * v.progress).toFixed(1)} %`],
      ["latency p50", link ? `${fmt(link.p50_us)} us` : "-"],
      ["p99", link ? `${fmt(link.p99_us)} us` : "-"],
      ["misses", link ? `${link.misses} / ${link.ticks}` : "-"],
      ["lost", link ? `${link.lost} (${win})` : "-"],
    ];
    c.facts.textContent = "";
    for (const [k, val] of facts) { const s = el("span"); s.append(`${k} `, el("b", {}, String(val))); c.facts.append(s); }
    c.safe.textContent = v.safe ? `SAFE STATE: ${v.safe.reason} (landed ${v.safe.landed}, ` +
      `${v.safe.t_safe && v.safe.t_trigger ? (v.safe.t_safe - v.safe.t_trigger).toFixed(1) + " s" : "?"})`
      : (v.reason || "");
    state.vehicles[key].status = st;
    state.vehicles[key].safe = v.safe;
  }
  const fleets = document.getElementById("fleets");
  fleets.textContent = "";
  for (const [name, f] of Object.entries(s.fleets || {})) {
    const row = el("div", {class: "fleet"});
    const ticks = Math.max(0, ...Object.values(s.vehicles).filter(v => v.fleet === name).map(v => v.tick + 1));
    const p = f.ticks ? Math.min(1, ticks / f.ticks) : 0;
    const bar = el("div", {class: "progress"}); const fill = el("div"); fill.style.width = `${100 * p}%`; bar.append(fill);
    const flown = f.flown ? `${f.flown.ticks} ticks, ${Number(f.flown.t).toFixed(1)} s flown` : "nothing flown yet";
    row.append(el("b", {}, name), el("span", {}, `run ${f.run || "?"} · ${f.control || "no control message since the page's server started"}` +
      ` · ${f.mode || "?"}`), bar, el("span", {class: "length"}, f.ticks ? `${ticks} / ${f.ticks} ticks (${f.duration} s)`
      : `${flown} (run length not readable: monitors may not read the run configuration)`));
    fleets.append(row);
    document.getElementById("log").textContent = (f.log || []).join("\n");
  }
  const body = document.querySelector("#rigs tbody");
  body.textContent = "";
  for (const r of s.rigs || []) {
    const tr = el("tr"), sw = r.software || {};
    for (const v of [r.fleet, r.id, r.type, r.driver, r.rate_hz, sw.helilab, sw.zenoh, sw.wire]) tr.append(el("td", {}, String(v ?? "?")));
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

async function start() {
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
  document.getElementById("stop").disabled = true;
  const linkEl = document.getElementById("link");
  linkEl.textContent = "log"; linkEl.className = "badge idle";
  const log = await (await fetch("/api/log", {headers: {"X-Helilab-Token": token()}})).json();
  showState(log.state);
  for (const frame of log.frames) { state.frames++; for (const [key, f] of Object.entries(frame)) addFrame(key, f); }
  state.loaded = true;
  draw();
}

start();
