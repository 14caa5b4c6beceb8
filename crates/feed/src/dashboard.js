// The dashboard's script, served as /dashboard.js: the feed's Content-Security-Policy runs only scripts
// from the feed itself, none inline (docs/FEED.md, "Who may ask"). Nothing is fetched from elsewhere:
// the page works on a site without internet.
"use strict";
// A token (if the server needs one) comes once in the page URL; the server answers that load with an
// HttpOnly cookie, which every later request carries by itself. The token leaves the address bar at once.
if (new URLSearchParams(location.search).has("token")) { history.replaceState(null, "", location.pathname); }
const $ = (id) => document.getElementById(id);
const crew = $("crew");
crew.value = localStorage.getItem("haulmon-crew") || "";
crew.onchange = () => localStorage.setItem("haulmon-crew", crew.value.trim());
// A refusal shows with the server's reason (a time before the order opened, a name it cannot take).
const api = (url, opts) => fetch(url, Object.assign({ credentials: "same-origin" }, opts)).then((r) => {
  if (!r.ok) {
    return r.json().catch(() => ({})).then((e) => {
      throw new Error(`${url}: HTTP ${r.status}${e.error ? ": " + e.error : ""}`);
    });
  }
  return r.json();
});
const colour = (cls) => !cls ? "#9e9e9e" : "ABC".includes(cls) ? "#2e7d32" : cls === "D" ? "#f9a825"
  : cls === "E" ? "#ef6c00" : "#c62828";
const text = (v) => (v === null || v === undefined) ? "" : String(v);
// How units and times are shown (GET /api/view: `feed.units` and the site's `time_zone`).
let view = { units: "si", time_zone: "UTC", torsion_kpa: 8500 };
const US = () => view.units === "us";
const pressure = (kpa) => US() ? kpa * 0.1450377377 : kpa;
const pressureUnit = () => US() ? "psi" : "kPa";
const mass = (t) => US() ? t * 1.1023113109 : t;
const massUnit = () => US() ? "short tons" : "t";
// A value with its unit as the log or the API gives it, in the view's units.
function quantity(v, unit) {
  if (typeof v !== "number") { return text(v); }
  if (unit === "kPa") { return `${pressure(v).toFixed(US() ? 0 : 1)} ${pressureUnit()}`; }
  if (unit === "t") { return `${mass(v).toFixed(1)} ${massUnit()}`; }
  return `${v} ${text(unit)}`;
}
// An RFC 3339 time in the site's time zone: `2019-07-02 06:37:02 MDT`.
let timeFormat = null;
function localTime(iso) {
  if (!iso) { return ""; }
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) { return text(iso); }
  try {
    timeFormat = timeFormat || new Intl.DateTimeFormat("en-US", { timeZone: view.time_zone, hourCycle: "h23",
      year: "numeric", month: "2-digit", day: "2-digit", hour: "2-digit", minute: "2-digit", second: "2-digit",
      timeZoneName: "short" });
  } catch (_) { return text(iso); }
  const p = Object.fromEntries(timeFormat.formatToParts(d).map((x) => [x.type, x.value]));
  return `${p.year}-${p.month}-${p.day} ${p.hour}:${p.minute}:${p.second} ${p.timeZoneName}`;
}
const ns = "http://www.w3.org/2000/svg";
const svgEl = (name, attrs) => {
  const e = document.createElementNS(ns, name);
  for (const [k, v] of Object.entries(attrs)) { e.setAttribute(k, v); }
  return e;
};
const titled = (e, t) => { const s = document.createElementNS(ns, "title"); s.textContent = t; e.appendChild(s); return e; };

// What the page shows, as last fetched.
let segmentsGeo = { features: [] };
let roadsGeo = { features: [] };
let orders = [];
let roadIncidents = [];
let selected = null;

// The map is drawn in metres: mine-grid metres as they are; longitude and latitude (a lat/lon site, or a
// mine grid with a `[projection]`: the files' `coordinate_units` is `deg`) in metres east and north on
// the plane tangent at the map's middle, within 0.5 % over a mine's few kilometres. `toMap` takes a
// file's coordinates there, `fromMap` back (a tap on the map, the grader's position).
let toMap = (c) => [c[0], c[1]];
let fromMap = (p) => [p[0], p[1]];
let inDegrees = false;
function setFrame() {
  inDegrees = (segmentsGeo.coordinate_units || roadsGeo.coordinate_units) === "deg";
  if (!inDegrees) { toMap = (c) => [c[0], c[1]]; fromMap = (p) => [p[0], p[1]]; return; }
  const all = segmentsGeo.features.concat(roadsGeo.features).flatMap((f) =>
    f.geometry.type === "Point" ? [f.geometry.coordinates] : f.geometry.coordinates);
  if (!all.length) { return; }
  const mid = (k) => (Math.min(...all.map((c) => c[k])) + Math.max(...all.map((c) => c[k]))) / 2;
  const [lon0, lat0] = [mid(0), mid(1)];
  const phi = lat0 * Math.PI / 180;
  // Metres per degree of longitude and of latitude on WGS84 at lat0.
  const mx = 111412.84 * Math.cos(phi) - 93.5 * Math.cos(3 * phi);
  const my = 111132.92 - 559.82 * Math.cos(2 * phi);
  toMap = (c) => [(c[0] - lon0) * mx, (c[1] - lat0) * my];
  fromMap = (p) => [p[0] / mx + lon0, p[1] / my + lat0];
}
// A segment's middle on the map.
const midpoint = (f) => {
  const [a, b] = f.geometry.coordinates.map(toMap);
  return [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2];
};
const segmentFeature = (n) => segmentsGeo.features.find((f) => f.properties.segment === n);

// The grader's position in map units (typed, or tapped on the map), kept on this device.
let grader = null;
function setGrader(p, from) {
  grader = p;
  if (p) { localStorage.setItem("haulmon-grader", JSON.stringify(p)); } else { localStorage.removeItem("haulmon-grader"); }
  // A tenth of a metre on the mine grid, a millionth of a degree (0.1 m) on a lat/lon site.
  const digits = inDegrees ? 6 : 1;
  if (from !== "input") { $("grader").value = p ? `${+p[0].toFixed(digits)}, ${+p[1].toFixed(digits)}` : ""; }
  draw();
}
function parseGrader(s) {
  const m = s.trim().match(/^(-?\d+(?:\.\d+)?)\s*[, ]\s*(-?\d+(?:\.\d+)?)$/);
  // Digits beyond a double's range read as Infinity (found from outside: 400 nines): no position.
  const p = m ? [Number(m[1]), Number(m[2])] : null;
  return p && p.every(Number.isFinite) ? p : null;
}
try {
  const kept = JSON.parse(localStorage.getItem("haulmon-grader") || "null");
  if (Array.isArray(kept) && kept.length === 2 && kept.every(Number.isFinite)) { grader = kept; $("grader").value = `${kept[0]}, ${kept[1]}`; }
} catch (_) { localStorage.removeItem("haulmon-grader"); }
$("grader").onchange = () => {
  const v = $("grader").value;
  const p = parseGrader(v);
  // Said beside the field (the status line is the stream's, rewritten with each event).
  if (v.trim() && !p) {
    $("grader-note").textContent = "give two numbers: east and north (longitude and latitude on a lat/lon map)";
    return;
  }
  $("grader-note").textContent = "";
  setGrader(p, "input");
};
let placing = false;
$("place-grader").onclick = () => { placing = !placing; $("map").classList.toggle("placing", placing); };

// The active orders (open or acknowledged), most urgent first; then the rest, newest first.
const active = (o) => o.state === "open" || o.state === "acknowledged";
function queue() {
  const a = orders.filter(active).sort((x, y) => y.priority - x.priority || x.id - y.id);
  const rest = orders.filter((o) => !active(o)).sort((x, y) => y.id - x.id);
  return [a, rest];
}
// The stops from the grader: the nearest active order next, then the nearest to it, and so on (straight
// lines between segment middles, not along the roads). Without a position, the priority order.
// Returns id -> [stop number, metres from the grader].
function travel(activeOrders) {
  const plan = new Map();
  const far = (p, q) => Math.hypot(p[0] - q[0], p[1] - q[1]);
  const left = activeOrders.map((o) => ({ o, at: segmentFeature(o.segment) ? midpoint(segmentFeature(o.segment)) : null }));
  if (!grader) { left.forEach((l, i) => plan.set(l.o.id, [i + 1, null])); return plan; }
  const g = toMap(grader);
  let here = g, stop = 1;
  const placed = left.filter((l) => l.at), unplaced = left.filter((l) => !l.at);
  while (placed.length) {
    let best = 0;
    for (let i = 1; i < placed.length; i++) { if (far(here, placed[i].at) < far(here, placed[best].at)) { best = i; } }
    const [l] = placed.splice(best, 1);
    plan.set(l.o.id, [stop++, far(g, l.at)]);
    here = l.at;
  }
  for (const l of unplaced) { plan.set(l.o.id, [stop++, null]); }
  return plan;
}
// Stops drawn with their number on the map; the rest as dots.
const NUMBERED_STOPS = 15;
const metres = (m) => m === null ? "—" : m < 1000 ? `${m.toFixed(0)} m` : `${(m / 1000).toFixed(2)} km`;

// The map: the learned roads under the segments (pale bands, retired roads dashed), the segments in their
// class colours, a ring on each road incident's segment, each active order's stop number, the grader.
// Scale bar and north arrow beside it. Redrawn whole on any change (a mine has hundreds of segments).
function drawMap(plan) {
  const svg = $("map");
  const feats = segmentsGeo.features;
  const roads = roadsGeo.features.filter((f) => f.geometry.type === "LineString");
  svg.replaceChildren();
  if (!feats.length && !roads.length) { $("scale").hidden = true; return; }
  $("north").title = inDegrees ? "true north" : "grid north";
  $("grader").placeholder = inDegrees ? "longitude, latitude" : "east, north";
  let xs = [], ys = [];
  for (const f of feats.concat(roads)) { for (const p of f.geometry.coordinates.map(toMap)) { xs.push(p[0]); ys.push(p[1]); } }
  const g = grader ? toMap(grader) : null;
  if (g) { xs.push(g[0]); ys.push(g[1]); }
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  // A margin of 4 % of the extent (in the map's own units).
  const pad = 0.04 * Math.max(x1 - x0, y1 - y0, 1e-9);
  const [vw, vh] = [x1 - x0 + 2 * pad, y1 - y0 + 2 * pad];
  // Mine grid: y north, so the SVG's y axis is flipped.
  svg.setAttribute("viewBox", `${x0 - pad} ${-y1 - pad} ${vw} ${vh}`);
  // Screen pixels per map unit (the viewBox is fitted whole, centred).
  const px = Math.min(svg.clientWidth / vw, svg.clientHeight / vh) || 1;
  for (const f of roads) {
    const p = f.properties;
    const r = svgEl("polyline", { class: "road", fill: "none", stroke: "#cfd8dc", "data-road": p.id,
      points: f.geometry.coordinates.map(toMap).map((c) => `${c[0]},${-c[1]}`).join(" ") });
    if (p.retired) { r.setAttribute("stroke-dasharray", "4 4"); }
    svg.appendChild(titled(r, `road ${p.id} (${p.name}, ${p.kind}): ${p.length_m} m${p.retired ? ", retired" : ""}`));
  }
  const selectedFeature = selected === null ? null : segmentFeature(selected);
  if (selectedFeature) {
    const [a, b] = selectedFeature.geometry.coordinates.map(toMap);
    svg.appendChild(svgEl("path", { class: "halo", d: `M${a[0]},${-a[1]} L${b[0]},${-b[1]}`, stroke: "#111",
      "stroke-width": "15", "vector-effect": "non-scaling-stroke", "stroke-linecap": "round" }));
  }
  for (const f of feats) {
    const [a, b] = f.geometry.coordinates.map(toMap), p = f.properties;
    const l = svgEl("line", { x1: a[0], y1: -a[1], x2: b[0], y2: -b[1], stroke: colour(p.iso_class), "data-segment": p.segment });
    if (p.segment === selected) { l.classList.add("selected"); }
    l.onclick = () => { if (!placing) { select(p.segment); } };
    l.onpointerenter = () => showCard(p.segment);
    l.onpointerleave = () => showCard(selected);
    svg.appendChild(titled(l, `segment ${p.segment} (${p.route} #${p.index}): class ${text(p.iso_class)}, ` +
      `grading priority ${p.grading_priority.toFixed(2)}, damage/day ${text(p.damage_per_day)}`));
  }
  for (const inc of roadIncidents) {
    const f = inc.segment === null ? null : segmentFeature(inc.segment);
    if (!f) { continue; }
    const [cx, cy] = midpoint(f);
    svg.appendChild(titled(svgEl("circle", { class: "incident", cx, cy: -cy, r: 17 / px, "data-incident": inc.id }), inc.reason));
  }
  for (const o of orders.filter(active)) {
    const f = segmentFeature(o.segment);
    if (!f) { continue; }
    const [cx, cy] = midpoint(f);
    const stop = plan.get(o.id)[0];
    // The next stops numbered; beyond them a dot, so that a long queue does not bury the map.
    if (stop > NUMBERED_STOPS) {
      svg.appendChild(titled(svgEl("circle", { class: "order-dot", cx, cy: -cy, r: 3.5 / px, "data-order": o.id }),
        `order ${o.id}: stop ${stop}`));
      continue;
    }
    svg.appendChild(svgEl("circle", { class: "order-mark", cx, cy: -cy, r: 11 / px, "data-order": o.id }));
    const t = svgEl("text", { x: cx, y: -cy, "font-size": 13 / px, "data-order": o.id });
    t.textContent = stop;
    svg.appendChild(t);
  }
  if (grader) {
    svg.appendChild(titled(svgEl("circle", { class: "grader", cx: g[0], cy: -g[1], r: 8 / px }), "grader"));
  }
  // A scale bar of a round length (1, 2 or 5 × 10^k m) about 120 px long, east-west.
  const mPerPx = 1 / px;
  const raw = 120 * mPerPx;
  const k = Math.pow(10, Math.floor(Math.log10(raw)));
  const len = [5, 2, 1].map((m) => m * k).find((m) => m <= raw) || k;
  $("scale").hidden = false;
  $("scale-bar").style.width = `${len / mPerPx}px`;
  $("scale-label").textContent = len < 1000 ? `${len} m` : `${len / 1000} km`;
}

// A segment's card: its estimate and structure as the last report has them, its order, its incidents.
function showCard(n) {
  const card = $("card");
  const f = n === null ? null : segmentFeature(n);
  if (!f) { card.hidden = true; return; }
  const p = f.properties;
  const e6 = (v) => v === null || v === undefined ? "—" : (v * 1e6).toFixed(0);
  const rows = [
    ["route", `${p.route} #${p.index}`], ["ISO class", text(p.iso_class) || "no estimate"],
    ["G(n0) 1e-6 m³", e6(p.g_n0_est_m3)], ["passes", p.passes], ["rough-road events", p.rough_road_events],
    ["grading priority", p.grading_priority.toFixed(2)],
    ["damage per day", p.damage_per_day === null ? "—" : p.damage_per_day.toExponential(2)],
    ["remaining life", p.remaining_life_days === null ? "—" : `${Math.round(p.remaining_life_days)} days`],
    ["strain ratio", p.strain_ratio === null ? "—" : p.strain_ratio.toFixed(2)],
  ];
  const o = orders.find((o) => o.segment === n && active(o));
  if (o) {
    rows.push(["work order", `#${o.id}, ${o.state}${o.reopen_count ? `, reopened ${o.reopen_count}×` : ""}`]);
    if (o.evidence) { rows.push(["evidence", text(o.evidence)]); }
  }
  for (const inc of roadIncidents.filter((i) => i.segment === n)) { rows.push([`${inc.severity} incident`, inc.reason]); }
  // Frame damage per pass (GET /api/fatigue: the segments the frames use up fastest, ranked).
  const ff = fatigue && fatigue.available ? (fatigue.segments || []).find((s) => s.segment === n) : null;
  if (ff) { rows.push(["frame damage per pass", `${ff.damage_per_pass.toExponential(2)} (${ff.vs_network.toFixed(2)} × the network's)`]); }
  const h = document.createElement("strong");
  h.textContent = `segment ${p.segment}`;
  const t = document.createElement("table");
  for (const [k, v] of rows) {
    const tr = t.insertRow();
    const th = document.createElement("th"); th.textContent = k; tr.appendChild(th);
    tr.insertCell().textContent = v;
  }
  const chart = document.createElement("div");
  chart.id = "chart-segment";
  chart.className = "chart";
  const note = document.createElement("div");
  note.id = "chart-segment-note";
  note.className = "chart-note";
  $("card-body").replaceChildren(h, t, chart, note);
  card.dataset.segment = n;
  card.hidden = false;
  segmentChart(n);
}

$("card-close").onclick = () => { if (selected !== null) { select(selected); } else { $("card").hidden = true; } };

function select(n) {
  selected = selected === n ? null : n;
  draw();
  showCard(selected);
}

function drawOrders(plan) {
  const body = document.querySelector("#orders tbody");
  body.replaceChildren();
  const [a, rest] = queue();
  for (const o of a.concat(rest)) {
    const tr = document.createElement("tr");
    tr.dataset.id = o.id;
    tr.dataset.state = o.state;
    tr.dataset.segment = o.segment;
    if (o.segment === selected) { tr.classList.add("selected"); }
    const g = o.g_n0_at_open_m3 === null ? "" : (o.g_n0_at_open_m3 * 1e6).toFixed(0);
    const [stop, dist] = plan.get(o.id) || ["", null];
    const cells = [["stop", stop], ["id", o.id], ["segment", `${o.segment} (${o.route} #${o.index})`],
      ["priority", o.priority.toFixed(2)], ["g", g], ["distance", active(o) ? metres(dist) : ""], ["state", o.state]];
    for (const [cls, v] of cells) {
      const td = document.createElement("td"); td.textContent = v; td.className = cls; tr.appendChild(td);
    }
    tr.onclick = (e) => { if (e.target.tagName !== "BUTTON") { select(o.segment); } };
    const td = document.createElement("td");
    const button = (label, cls, action) => {
      const b = document.createElement("button");
      b.textContent = label; b.className = cls;
      b.onclick = () => {
        // JSON only: the server refuses state changes of any other type (a forged form cannot send it).
        const body = { at_ms: Date.now() };
        if (crew.value.trim()) { body.by = crew.value.trim(); }
        api(`/api/orders/${o.id}/${action}`, {
          method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) })
          .then(refreshOrders).catch((e) => status(e.message));
      };
      td.appendChild(b);
    };
    if (o.state === "open") { button("acknowledge", "ack", "ack"); }
    if (active(o)) { button("graded", "done", "done"); }
    tr.appendChild(td);
    body.appendChild(tr);
  }
}

let segmentsChanged = false;
// Everything drawn from what was fetched; only when that changed, so that rows (and a button being
// clicked) are not replaced under the user by the stream's repeats.
let drawn = null;
function draw() {
  const key = JSON.stringify([orders, roadIncidents, grader, selected, segmentsGeo.features.length,
    roadsGeo.features.length, $("map").clientWidth]);
  if (key === drawn && !segmentsChanged) { return; }
  drawn = key;
  segmentsChanged = false;
  const plan = travel(queue()[0]);
  drawMap(plan);
  drawOrders(plan);
  if (!$("card").hidden) { showCard(Number($("card").dataset.segment)); }
}
$("map").addEventListener("click", (e) => {
  if (!placing) { return; }
  const svg = $("map");
  const pt = svg.createSVGPoint();
  pt.x = e.clientX; pt.y = e.clientY;
  const at = pt.matrixTransform(svg.getScreenCTM().inverse());
  placing = false;
  svg.classList.remove("placing");
  setGrader(fromMap([at.x, -at.y]));
});
window.addEventListener("resize", () => draw());

const incidentRow = (body, cells) => {
  const tr = document.createElement("tr");
  for (const v of cells) { const td = document.createElement("td"); td.textContent = text(v); tr.appendChild(td); }
  body.appendChild(tr);
  return tr;
};
function drawIncidents(road, maintenance, load) {
  roadIncidents = road;
  loadIncidents = load;
  const lb = document.querySelector("#load-incidents tbody");
  lb.replaceChildren();
  for (const i of load) {
    incidentRow(lb, [i.severity, i.truck, i.kind, localTime(i.opened), localTime(i.last), i.reason]).dataset.id = i.id;
  }
  const rb = document.querySelector("#road-incidents tbody");
  rb.replaceChildren();
  for (const i of road) {
    incidentRow(rb, [i.severity, i.segment === null ? "" : `${i.segment} (${i.route} #${i.index})`, localTime(i.opened),
      localTime(i.last), i.reason]).dataset.id = i.id;
  }
  maintenanceIncidents = maintenance;
  drawTrucks();
  drawHealthIncidents();
  const mb = document.querySelector("#maintenance tbody");
  mb.replaceChildren();
  for (const i of maintenance) {
    incidentRow(mb, [i.severity, i.cause, i.truck, i.kind, localTime(i.opened), localTime(i.last), i.reason]).dataset.id = i.id;
  }
  draw();
}

// The fleet table (GET /api/fleet: summary.json's trucks): one row a truck, sortable by any column.
// Each column: heading, the value from the summary's truck (a number sorts as one), its text, and
// whether the value is out of bounds (marked).
const fixed = (d) => (v) => v === null || v === undefined ? "—" : v.toFixed(d);
// A truck's open incidents of every cause but the road's (truck, sensor and load).
const openIncidents = (t) => maintenanceIncidents.concat(loadIncidents).filter((i) => i.truck === t.truck).length;
const TRUCK_COLUMNS = [
  ["truck", (t) => t.truck, text],
  ["model", (t) => t.model, text],
  ["samples", (t) => t.samples, text],
  ["loaded %", (t) => t.loaded_share === null ? null : 100 * t.loaded_share, fixed(0)],
  ["rack events", (t) => t.torsion.rack.events, text],
  ["pitch events", (t) => t.torsion.pitch.events, text],
  ["roll events", (t) => t.torsion.roll.events, text],
  [() => `time beyond ±${Math.round(pressure(view.torsion_kpa)).toLocaleString("en-US")} ${pressureUnit()} s`, (t) => t.torsion.rack.time_above_s + t.torsion.pitch.time_above_s + t.torsion.roll.time_above_s, fixed(0)],
  ["DFC loaded p95", (t) => t.dfc.loaded.p95, fixed(2)],
  ["DFC max", (t) => Math.max(t.dfc.loaded.max ?? 0, t.dfc.empty.max ?? 0), fixed(2)],
  ["cycles", (t) => t.payload.cycles, text],
  [() => `mean payload ${massUnit()}`, (t) => t.payload.mean_payload_t === null ? null : mass(t.payload.mean_payload_t), fixed(1)],
  ["over 110 %", (t) => t.payload.over_110, text, (t) => t.payload.over_110_share > 0.1],
  ["over 120 %", (t) => t.payload.over_120, text, (t) => t.payload.over_120 > 0],
  ["off-centre cycles", (t) => t.payload.imbalanced_cycles, text, (t) => t.payload.imbalanced_cycles > 0],
  [() => `static rack ${pressureUnit()}`, (t) => t.condition && t.condition.loaded ? pressure(t.condition.loaded.rack.last_kpa) : null, fixed(0)],
  ["frame damage", (t) => t.frame_fatigue ? t.frame_fatigue.damage_to_date : null, (v) => v === null ? "—" : v.toExponential(2)],
  ["open incidents", openIncidents, text, (t) => openIncidents(t) > 0],
];
let fleet = { trucks: [] };
let maintenanceIncidents = [];
let loadIncidents = [];
let truckSort = [0, 1];
function drawTrucks() {
  const head = document.querySelector("#trucks thead tr");
  if (!head.children.length) {
    TRUCK_COLUMNS.forEach(([label], i) => {
      const th = document.createElement("th");
      th.textContent = typeof label === "function" ? label() : label;
      th.onclick = () => { truckSort = [i, truckSort[0] === i ? -truckSort[1] : 1]; drawTrucks(); };
      head.appendChild(th);
    });
  }
  const [col, dir] = truckSort;
  [...head.children].forEach((th, i) => {
    if (i === col) { th.setAttribute("aria-sort", dir > 0 ? "ascending" : "descending"); } else { th.removeAttribute("aria-sort"); }
  });
  const value = TRUCK_COLUMNS[col][1];
  const cmp = (a, b) => {
    const [x, y] = [value(a), value(b)];
    if (x === null || x === undefined) { return 1; }
    if (y === null || y === undefined) { return -1; }
    return (typeof x === "number" ? x - y : String(x).localeCompare(String(y))) * dir;
  };
  const body = document.querySelector("#trucks tbody");
  body.replaceChildren();
  for (const t of [...fleet.trucks].sort(cmp)) {
    const tr = document.createElement("tr");
    tr.dataset.truck = t.truck;
    tr.onclick = () => pickTruck(t.truck);
    if (t.truck === healthTruck) { tr.classList.add("selected"); }
    for (const [, get, show, bad] of TRUCK_COLUMNS) {
      const td = document.createElement("td");
      const v = get(t);
      td.textContent = show(v);
      if (typeof v === "number") { td.className = "num"; }
      if (bad && bad(t)) { td.classList.add("bad"); }
      tr.appendChild(td);
    }
    body.appendChild(tr);
  }
  $("fleet-note").textContent = fleet.available ? (fleet.fleet_payload ?
    `— fleet: ${fleet.fleet_payload.cycles} cycles, ${(100 * fleet.fleet_payload.over_110_share).toFixed(1)} % over 110 %, policy ${fleet.fleet_payload.policy_ok ? "kept" : "not kept"}` : "")
    : `— ${fleet.reason}`;
}
const refreshFleet = () => Promise.all([api("/api/fleet"), api("/api/fatigue")]).then(([f, ff]) => {
  fleet = f;
  fatigue = ff;
  drawTrucks();
  fillTruckPick();
});
// GET /api/fatigue, with the summary the fleet table comes from.
let fatigue = null;

// Charts (uPlot, vendored and served by the feed as /uplot.js). Each is drawn from a series route
// (GET /api/series/truck, /api/series/segment: minutes.jsonl merged by the server into about one bucket
// per 2 px of the chart), in the view's units and the site's time zone.
const charts = new Map();
const RACK = "#0d47a1", PITCH = "#e65100", ROLL = "#6a1b9a";
const chartWidth = (el) => Math.max(260, Math.floor(el.getBoundingClientRect().width || 600));
// The buckets as uPlot's columns (seconds on x), with a break (null) where buckets are missing: a
// line must not join two shifts across the night between them.
function columns(a, cols) {
  const out = [[]].concat(cols.map(() => []));
  for (let i = 0; i < a.t.length; i++) {
    if (i > 0 && a.t[i] - a.t[i - 1] > 1.5 * a.bucket_ms) {
      out[0].push((a.t[i - 1] + a.bucket_ms) / 1000);
      cols.forEach((_, k) => out[k + 1].push(null));
    }
    out[0].push(a.t[i] / 1000);
    cols.forEach((c, k) => out[k + 1].push(c(i)));
  }
  return out;
}
// A chart over the answer `a`'s range (the range asked: "last 24 h" spans 24 h whatever the data
// covers), its cursor's time in the site's zone with the zone's abbreviation (the hour a fall-back
// repeats reads MDT, then MST).
function plot(id, opts, data, a) {
  const el = $(id);
  if (!el) { return; }
  if (charts.has(id)) { charts.get(id).destroy(); charts.delete(id); }
  el.replaceChildren();
  el.dataset.points = data[0].length;
  if (!data[0].length) { el.textContent = "no minutes in minutes.jsonl yet"; return; }
  const tz = view.time_zone;
  const base = { width: chartWidth(el), height: 220, tzDate: (ts) => uPlot.tzDate(new Date(ts * 1e3), tz),
    legend: { live: true }, cursor: { drag: { x: true, y: false } } };
  const o = Object.assign(base, opts);
  o.scales = Object.assign({ x: { time: true, range: () => [a.from_ms / 1000, a.to_ms / 1000] } }, o.scales || {});
  o.series = [{ value: (u, v) => v === null ? "--" : localTime(new Date(v * 1000).toISOString()) }].concat(o.series.slice(1));
  charts.set(id, new uPlot(o, data, el));
}
// Reference levels (the torsion limit, 110 % and 120 % of rated, the grading level) as lines across
// the whole plot, drawn after the series: as series of their own they would break with the data.
const levels = (list) => ({ hooks: { draw: [(u) => {
  const c = u.ctx;
  for (const { value, scale, stroke } of list()) {
    if (value === null || !Number.isFinite(value)) { continue; }
    const y = u.valToPos(value, scale || "y", true);
    if (y < u.bbox.top || y > u.bbox.top + u.bbox.height) { continue; }
    c.save();
    c.strokeStyle = stroke;
    c.lineWidth = 2;
    c.setLineDash([8, 4]);
    c.beginPath(); c.moveTo(u.bbox.left, y); c.lineTo(u.bbox.left + u.bbox.width, y); c.stroke();
    c.restore();
  }
}] } });
// Empties a chart (a truck or segment whose series could not be had): no other truck's lines stay.
function unplot(id, why) {
  if (charts.has(id)) { charts.get(id).destroy(); charts.delete(id); }
  const el = $(id);
  if (el) { el.replaceChildren(); el.textContent = why; el.dataset.points = 0; }
}
const line = (label, stroke, extra) => Object.assign({ label, stroke, width: 2, spanGaps: false }, extra || {});
const dashed = (label, stroke) => line(label, stroke, { dash: [6, 4], width: 1.5 });
const bucketWords = (ms) => ms < 3600000 ? `${ms / 60000} min` : `${(ms / 3600000).toFixed(ms % 3600000 ? 1 : 0)} h`;
const buckets = (el) => Math.max(50, Math.min(2000, Math.floor(chartWidth(el) / 2)));

// A segment's card chart: G(n0) per bucket with ± one standard error, the grading level, and each
// grading (a green line); the last grading's before and after below it.
let segmentChartAt = null;
function segmentChart(n) {
  const el = $("chart-segment");
  // Fetched again at most every 10 s while the same segment's card stays open (draw() runs on each event).
  if (segmentChartAt && segmentChartAt.n === n && Date.now() - segmentChartAt.ms < 10000 && segmentChartAt.data) {
    drawSegmentChart(segmentChartAt.data);
    return;
  }
  segmentChartAt = { n, ms: Date.now(), data: null };
  api(`/api/series/segment?segment=${n}&buckets=${buckets(el)}`).then((a) => {
    segmentChartAt.data = a;
    if ($("card").dataset.segment === String(n)) { drawSegmentChart(a); }
  }).catch((e) => unplot("chart-segment", e.message));
}
function drawSegmentChart(a) {
  const g = (i) => a.g_n0_e6_m3[i];
  const se = (k) => (i) => a.g_n0_e6_m3[i] === null ? null : a.g_n0_e6_m3[i] + k * a.g_n0_se_e6_m3[i];
  const gradings = a.gradings.map((ms) => ms / 1000);
  const grading = levels(() => [{ value: view.grading_g_n0_e6_m3, stroke: "#c62828" }]).hooks.draw[0];
  plot("chart-segment", {
    height: 200,
    series: [{}, line("G(n0) 1e-6 m³", "#111"), dashed("+1 s.e.", "#555"), dashed("−1 s.e.", "#555")],
    axes: [{}, { label: "G(n0), 1e-6 m³", size: 60 }],
    hooks: { draw: [grading, (u) => {
      const c = u.ctx;
      c.save();
      c.strokeStyle = "#2e7d32";
      c.lineWidth = 3;
      for (const x of gradings) {
        const px = u.valToPos(x, "x", true);
        if (px < u.bbox.left || px > u.bbox.left + u.bbox.width) { continue; }
        c.beginPath(); c.moveTo(px, u.bbox.top); c.lineTo(px, u.bbox.top + u.bbox.height); c.stroke();
      }
      c.restore();
    }] },
  }, columns(a, [g, se(1), se(-1)]), a);
  const last = a.last_grading;
  const stat = (s) => s.g_n0_e6_m3 === null ? `no estimate (${s.passes} passes)` :
    `${s.g_n0_e6_m3.toFixed(0)} ± ${s.g_n0_se_e6_m3.toFixed(0)} (${s.passes} passes)`;
  const tonnage = a.tonnage_t.reduce((x, y) => x + (y || 0), 0);
  $("chart-segment-note").textContent = `${bucketWords(a.bucket_ms)} buckets; ${a.passes.reduce((x, y) => x + y, 0)} passes, `
    + `${Math.round(mass(tonnage)).toLocaleString("en-US")} ${massUnit()} hauled over it; ` + (last ?
    `graded ${localTime(new Date(last.graded_ms).toISOString())}: G(n0) before ${stat(last.before)}, after ${stat(last.after)} (1e-6 m³, ${last.passes_compared} passes each side at most)`
    : "not graded (no done work order on it)");
}

// Truck health: the picked truck's charts.
let healthTruck = null;
function fillTruckPick() {
  const pick = $("truck-pick");
  const names = fleet.trucks.map((t) => t.truck);
  if (pick.options.length !== names.length || names.some((n, i) => pick.options[i].value !== n)) {
    pick.replaceChildren(...names.map((n) => { const o = document.createElement("option"); o.value = n; o.textContent = n; return o; }));
  }
  if (!healthTruck || !names.includes(healthTruck)) { healthTruck = names[0] || null; }
  if (healthTruck) { pick.value = healthTruck; truckCharts(); }
}
$("truck-pick").onchange = () => pickTruck($("truck-pick").value);
// The range of the truck charts: the whole log, or its last days or hours (to its last minute).
$("health-span").onchange = () => truckCharts();
function pickTruck(name) {
  healthTruck = name;
  $("truck-pick").value = name;
  drawTrucks();
  truckCharts();
}
// The picked truck's open incidents of every cause but the road's (truck, sensor, load).
function drawHealthIncidents() {
  const list = $("health-incidents");
  list.replaceChildren();
  const mine = maintenanceIncidents.concat(loadIncidents).filter((i) => i.truck === healthTruck);
  for (const i of mine) {
    const li = document.createElement("li");
    li.textContent = `${i.severity}, ${i.cause} ${i.kind} since ${localTime(i.opened)}: ${i.reason}`;
    list.appendChild(li);
  }
  if (!mine.length && healthTruck) { const li = document.createElement("li"); li.textContent = "no open incident"; list.appendChild(li); }
}
function truckCharts() {
  const name = healthTruck;
  drawHealthIncidents();
  if (!name) { return; }
  const el = $("chart-torsion");
  const span = $("health-span").value;
  api(`/api/series/truck?truck=${encodeURIComponent(name)}&buckets=${buckets(el)}${span ? `&span_ms=${span}` : ""}`).then((a) => {
    if (name !== healthTruck) { return; }
    const p = (col) => (i) => a[col][i] === null ? null : pressure(a[col][i]);
    const limit = pressure(view.torsion_kpa);
    const axis = { label: pressureUnit(), size: 60 };
    plot("chart-torsion", Object.assign({
      series: [{}, line("rack max", RACK), dashed("rack min", RACK), line("pitch max", PITCH), dashed("pitch min", PITCH),
        line("roll max", ROLL), dashed("roll min", ROLL)],
      axes: [{}, axis],
    }, levels(() => [{ value: limit, stroke: "#424242" }, { value: -limit, stroke: "#424242" }])),
    columns(a, [p("rack_max_kpa"), p("rack_min_kpa"), p("pitch_max_kpa"), p("pitch_min_kpa"), p("roll_max_kpa"),
      p("roll_min_kpa")]), a);
    plot("chart-bias", {
      series: [{}, line("rack loaded", RACK), line("pitch loaded", PITCH), line("roll loaded", ROLL),
        dashed("rack empty", RACK), dashed("pitch empty", PITCH), dashed("roll empty", ROLL)],
      axes: [{}, axis],
    }, columns(a, [p("moving_loaded_rack_kpa"), p("moving_loaded_pitch_kpa"), p("moving_loaded_roll_kpa"),
      p("moving_empty_rack_kpa"), p("moving_empty_pitch_kpa"), p("moving_empty_roll_kpa")]), a);
    const t = fleet.trucks.find((x) => x.truck === name);
    const rated = t && t.payload ? t.payload.rated_payload_t : null;
    const share = (k) => rated === null ? null : mass(k * rated);
    plot("chart-payload", Object.assign({
      series: [{}, line(`payload ${massUnit()}`, "#111", { scale: "t" }), line("DFC max", "#1565c0", { scale: "dfc", width: 1 })],
      axes: [{}, { scale: "t", label: massUnit(), size: 60 }, { scale: "dfc", side: 1, label: "DFC", grid: { show: false } }],
      // The policy's lines inside the chart: the payload scale reaches 125 % of rated at least.
      scales: { t: { range: (u, lo, hi) => [Math.min(lo ?? 0, share(0.8) ?? lo), Math.max(hi ?? 1, share(1.25) ?? hi)] } },
    }, levels(() => [{ value: share(1.1), scale: "t", stroke: "#f9a825" }, { value: share(1.2), scale: "t", stroke: "#c62828" }])),
    columns(a, [(i) => a.payload_t[i] === null ? null : mass(a.payload_t[i]), (i) => a.dfc_max[i]]), a);
    $("health-note").textContent = `— ${a.minutes} minutes, ${bucketWords(a.bucket_ms)} buckets`;
  }).catch((e) => {
    $("health-note").textContent = `— ${e.message}`;
    for (const id of ["chart-torsion", "chart-bias", "chart-payload"]) { unplot(id, "no series"); }
  });
}

function addAlert(a, top) {
  const body = document.querySelector("#alerts tbody");
  const tr = document.createElement("tr");
  for (const v of [localTime(a.start), a.truck, a.kind, a.severity, quantity(a.peak, a.unit)]) {
    const td = document.createElement("td"); td.textContent = v; tr.appendChild(td);
  }
  if (top) { body.prepend(tr); } else { body.appendChild(tr); }
  while (body.children.length > 50) { body.removeChild(body.lastChild); }
}

const status = (s) => { $("status").textContent = s; };
const refreshOrders = () => api("/api/orders").then((o) => { orders = o; draw(); });
const refreshIncidents = () => Promise.all([api("/api/incidents?view=grader"), api("/api/incidents?view=maintenance"),
  api("/api/incidents?cause=load")])
  .then(([road, maintenance, load]) => drawIncidents(road.incidents, maintenance.incidents, load.incidents));
// Incident events come in bursts (a replay's fold, a daemon's batch): one refresh a second at most.
let incidentsDue = null;
const incidentsChanged = () => {
  if (incidentsDue) { return; }
  incidentsDue = setTimeout(() => { incidentsDue = null; refreshIncidents().catch((e) => status(e.message)); }, 1000);
};

// A daemon reports every few minutes, mostly the same segments: redraw only what changed, so that the
// map and the queue are not replaced under a finger.
let shownGeo = null;
const takeGeo = (geo, roads) => {
  const key = JSON.stringify([geo, roads]);
  if (key === shownGeo) { return; }
  shownGeo = key;
  segmentsGeo = geo;
  roadsGeo = roads;
  setFrame();
  segmentsChanged = true;
  draw();
};
const refreshSegments = () => Promise.all([api("/api/segments.geojson"), api("/api/roads.geojson")])
  .then(([geo, roads]) => takeGeo(geo, roads));
const refreshRoads = () => api("/api/roads.geojson").then((roads) => takeGeo(segmentsGeo, roads));
const live = () => status(`${segmentsGeo.features.length} segments, ${orders.length} work orders — live`);
// Each full load counted on the page (body data-loads): a `resync` after a restart is one more.
let loads = 0;
const load = () => Promise.all([refreshSegments(), api("/api/orders"), api("/api/alerts?limit=50"), refreshIncidents(),
  refreshFleet()])
  .then(([, o, page]) => {
    orders = o;
    draw();
    document.querySelector("#alerts tbody").replaceChildren();
    for (const a of page.alerts.reverse()) { addAlert(a, false); }
    document.body.dataset.loads = ++loads;
    live();
  });

api("/api/view").then((v) => { view = v; }).catch((e) => status(e.message)).then(load).then(() => {
  // The browser reconnects by itself and sends Last-Event-ID; the server sends what was missed, or
  // `resync` when that is no longer held, and then everything is fetched again.
  const es = new EventSource("/api/events");
  // A grading changes the card's chart: fetched again.
  // An event that is not JSON (never, but a folder's file can be anything) is skipped with a word in
  // the status line, not thrown: the page goes on with the next.
  const parsed = (e) => { try { return JSON.parse(e.data); } catch (_) { status(`an ${e.type} event that is not JSON was skipped`); return null; } };
  es.addEventListener("orders", (e) => { const o = parsed(e); if (o) { orders = o; segmentChartAt = null; draw(); live(); } });
  es.addEventListener("alert", (e) => { const a = parsed(e); if (a) { addAlert(a, true); } });
  es.addEventListener("incident", incidentsChanged);
  es.addEventListener("incident_action", incidentsChanged);
  // A new report: its segments, and the summary written with it.
  // (refreshFleet draws the truck charts again: the minutes since.)
  es.addEventListener("segments", () => { segmentChartAt = null; return Promise.all([refreshSegments(), refreshFleet()]).then(live); });
  es.addEventListener("roads", () => refreshRoads().catch((e) => status(e.message)));
  es.addEventListener("resync", () => load().catch((e) => status(e.message)));
  es.onopen = live;
  es.onerror = () => status("connection lost; retrying…");
}).catch((e) => status(e.message));
