// The dashboard's script, served as /dashboard.js: the feed's Content-Security-Policy runs only scripts
// from the feed itself, none inline (docs/FEED.md, "Who may ask").
"use strict";
// A token (if the server needs one) comes once in the page URL; the server answers that load with an
// HttpOnly cookie, which every later request carries by itself. The token leaves the address bar at once.
if (new URLSearchParams(location.search).has("token")) { history.replaceState(null, "", location.pathname); }
const crew = document.getElementById("crew");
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

// The learned road network (GET /api/roads.geojson; empty on a hand-drawn site), drawn under the
// segments: its open roads as wide pale lines, retired ones dashed.
let roadsGeo = { features: [] };
function drawSegments(geo) {
  const svg = document.getElementById("map");
  const feats = geo.features;
  const roads = roadsGeo.features.filter((f) => f.geometry.type === "LineString");
  if (!feats.length && !roads.length) { svg.replaceChildren(); return; }
  let xs = [], ys = [];
  for (const f of feats.concat(roads)) { for (const p of f.geometry.coordinates) { xs.push(p[0]); ys.push(p[1]); } }
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  // A margin of 4 % of the extent (in the map's own units).
  const pad = 0.04 * Math.max(x1 - x0, y1 - y0, 1e-9);
  // Mine grid: y north, so the SVG's y axis is flipped.
  svg.setAttribute("viewBox", `${x0 - pad} ${-y1 - pad} ${x1 - x0 + 2 * pad} ${y1 - y0 + 2 * pad}`);
  svg.replaceChildren();
  const ns = "http://www.w3.org/2000/svg";
  for (const f of roads) {
    const r = document.createElementNS(ns, "polyline"), p = f.properties;
    r.setAttribute("class", "road");
    r.setAttribute("points", f.geometry.coordinates.map((c) => `${c[0]},${-c[1]}`).join(" "));
    r.setAttribute("fill", "none");
    r.setAttribute("stroke", "#cfd8dc");
    if (p.retired) { r.setAttribute("stroke-dasharray", "4 4"); }
    r.setAttribute("data-road", p.id);
    const t = document.createElementNS(ns, "title");
    t.textContent = `road ${p.id} (${p.name}, ${p.kind}): ${p.length_m} m${p.retired ? ", retired" : ""}`;
    r.appendChild(t);
    svg.appendChild(r);
  }
  for (const f of feats) {
    const [a, b] = f.geometry.coordinates, p = f.properties;
    const l = document.createElementNS(ns, "line");
    l.setAttribute("x1", a[0]); l.setAttribute("y1", -a[1]); l.setAttribute("x2", b[0]); l.setAttribute("y2", -b[1]);
    l.setAttribute("stroke", colour(p.iso_class));
    l.setAttribute("data-segment", p.segment);
    const t = document.createElementNS(ns, "title");
    t.textContent = `segment ${p.segment} (${p.route} #${p.index}): class ${text(p.iso_class)}, ` +
      `grading priority ${p.grading_priority.toFixed(2)}, damage/day ${text(p.damage_per_day)}`;
    l.appendChild(t);
    svg.appendChild(l);
  }
}

let shownOrders = null;
function drawOrders(orders) {
  // The event stream repeats the list on connect and after our own actions: redraw only on a change,
  // so that rows (and a button being clicked) are not replaced under the user.
  const key = JSON.stringify(orders);
  if (key === shownOrders) { return; }
  shownOrders = key;
  const body = document.querySelector("#orders tbody");
  body.replaceChildren();
  for (const o of orders.filter((o) => o.state !== "closed").concat(orders.filter((o) => o.state === "closed"))) {
    const tr = document.createElement("tr");
    tr.dataset.id = o.id;
    tr.dataset.state = o.state;
    const g = o.g_n0_at_open_m3 === null ? "" : (o.g_n0_at_open_m3 * 1e6).toFixed(0);
    for (const v of [o.id, o.state, o.segment, `${o.route} #${o.index}`, o.priority.toFixed(2), g, o.reopen_count, text(o.evidence)]) {
      const td = document.createElement("td"); td.textContent = v; tr.appendChild(td);
    }
    tr.children[1].className = "state";
    const td = document.createElement("td");
    const button = (label, cls, action) => {
      const b = document.createElement("button");
      b.textContent = label; b.className = cls;
      // JSON only: the server refuses state changes of any other type (a forged form cannot send it).
      const body = { at_ms: Date.now() };
      if (crew.value.trim()) { body.by = crew.value.trim(); }
      b.onclick = () => api(`/api/orders/${o.id}/${action}`, {
        method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) })
        .then(refreshOrders).catch((e) => status(e.message));
      td.appendChild(b);
    };
    if (o.state === "open") { button("acknowledge", "ack", "ack"); }
    if (o.state === "open" || o.state === "acknowledged") { button("graded", "done", "done"); }
    tr.appendChild(td);
    body.appendChild(tr);
  }
}

function addAlert(a, top) {
  const body = document.querySelector("#alerts tbody");
  const tr = document.createElement("tr");
  for (const v of [a.start, a.truck, a.kind, a.severity, `${a.peak} ${a.unit}`]) {
    const td = document.createElement("td"); td.textContent = v; tr.appendChild(td);
  }
  if (top) { body.prepend(tr); } else { body.appendChild(tr); }
  while (body.children.length > 50) { body.removeChild(body.lastChild); }
}

const status = (s) => { document.getElementById("status").textContent = s; };
const refreshOrders = () => api("/api/orders").then(drawOrders);

let segmentCount = 0;
let segmentsGeo = { features: [] };
const refreshSegments = () => Promise.all([api("/api/segments.geojson"), api("/api/roads.geojson")])
  .then(([geo, roads]) => {
    segmentCount = geo.features.length;
    segmentsGeo = geo;
    roadsGeo = roads;
    drawSegments(geo);
  });
const refreshRoads = () => api("/api/roads.geojson").then((roads) => {
  roadsGeo = roads;
  drawSegments(segmentsGeo);
});
const live = () => status(`${segmentCount} segments, ${JSON.parse(shownOrders || "[]").length} work orders — live`);
const load = () => Promise.all([refreshSegments(), api("/api/orders"), api("/api/alerts?limit=50")])
  .then(([, orders, page]) => {
    drawOrders(orders);
    document.querySelector("#alerts tbody").replaceChildren();
    for (const a of page.alerts.reverse()) { addAlert(a, false); }
    live();
  });

load().then(() => {
  // The browser reconnects by itself and sends Last-Event-ID; the server sends what was missed, or
  // `resync` when that is no longer held, and then everything is fetched again.
  const es = new EventSource("/api/events");
  es.addEventListener("orders", (e) => { drawOrders(JSON.parse(e.data)); live(); });
  es.addEventListener("alert", (e) => addAlert(JSON.parse(e.data), true));
  es.addEventListener("segments", () => refreshSegments().then(live));
  es.addEventListener("roads", () => refreshRoads().catch((e) => status(e.message)));
  es.addEventListener("resync", () => load().catch((e) => status(e.message)));
  es.onopen = live;
  es.onerror = () => status("connection lost; retrying…");
}).catch((e) => status(e.message));
