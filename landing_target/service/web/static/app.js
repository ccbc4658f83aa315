// The field page: polls the daemon's read-only JSON endpoints and shows its annotated MJPEG stream.
"use strict";

const $ = (id) => document.getElementById(id);
const num = (v) => (v === null || v === undefined ? "missing" : String(Number(v.toPrecision(6))));
const fmt = (v, digits, unit) => (v === null || v === undefined ? "–" : v.toFixed(digits) + (unit || ""));

function setText(id, text, cls) {
  const el = $(id);
  el.textContent = text;
  el.className = cls || "";
}

async function getJSON(path) {
  const resp = await fetch(path, { cache: "no-store", credentials: "same-origin" });
  if (!resp.ok) throw new Error(path + ": HTTP " + resp.status);
  return resp.json();
}

function fillRows(table, rows) {
  const body = table.tBodies[0];
  body.replaceChildren(...rows.map((cells) => {
    const tr = document.createElement("tr");
    for (const cell of cells) {
      const td = document.createElement("td");
      if (cell instanceof Node) td.appendChild(cell); else td.textContent = cell;
      tr.appendChild(td);
    }
    return tr;
  }));
}

function showStatus(s) {
  const verdict = $("verdict");
  if (!s.ready && !s.camera) { verdict.textContent = "starting"; verdict.className = "badge warn"; return; }
  const t = s.target;
  const found = t && t.found;
  const linkUp = s.link.state === "up";
  verdict.textContent = (found ? "pad seen" : "no pad") + " · " + (linkUp ? "autopilot hears" : "link " + s.link.state);
  verdict.className = "badge " + (found && linkUp ? "ok" : found || linkUp ? "warn" : "bad");
  if (s.status_age_s > 3) { verdict.textContent = "status " + s.status_age_s.toFixed(0) + " s old"; verdict.className = "badge bad"; }
  if (t && t.frame_age_s > 2) $("live-note").textContent = "last frame " + t.frame_age_s.toFixed(0) + " s old (camera " + s.camera.state + ")";
  setText("s-target", t ? (found ? "found" : "lost" + (t.rejected ? " (" + t.rejected + ")" : "")) : "no frame yet",
    found ? "ok" : "bad");
  setText("s-distance", t && found ? fmt(t.distance_m, 2, " m") + "  (x " + fmt(t.angle_x_deg, 1, "°") +
    ", y " + fmt(t.angle_y_deg, 1, "°") + ")" : "–");
  setText("s-markers", t ? (t.marker_ids.join(", ") || "none") + (t.foreign_ids.length ? "; foreign " + t.foreign_ids.join(", ") : "") : "–");
  setText("s-link", s.link.state + (s.link.detail ? " · " + s.link.detail : ""), linkUp ? "ok" : "bad");
  setText("s-autopilot", s.autopilot.name ? s.autopilot.name + (s.autopilot.verified ? " (verified)" : " (not verified)") :
    (s.autopilot.choice || "none heard"), s.autopilot.name ? "ok" : "bad");
  setText("s-mode", (s.autopilot.flight_mode || "unknown") + (s.active ? " · active" : " · idle"), s.active ? "ok" : "warn");
  setText("s-camera", s.camera.state + " · " + fmt(s.camera.fps, 1, " fps") + " · " + s.camera.frames + " frames",
    s.camera.state === "streaming" ? "ok" : "bad");
  const m = s.messages;
  setText("s-rate", fmt(m.rate_hz, 1, " Hz") + " · " + m.sent + " sent");
  const l = m.latency_ms;
  setText("s-latency", l.samples ? fmt(l.p50, 1) + " / " + fmt(l.p90, 1) + " / " + fmt(l.p99, 1) + " ms (" + l.samples + ")" : "–");
  const c = s.counters;
  setText("s-counters", c.processed + " processed, " + c.with_pose + " with pose, " + c.stale_dropped + " stale, " +
    c.late_not_sent + " late, " + c.errors + " errors", c.errors ? "warn" : "");
  document.body.dataset.statusLoaded = "1";
  // What the page laid out, for the browser test: wider than the window = sideways scrolling on a phone.
  document.body.dataset.pageWidth = String(document.documentElement.scrollWidth);
  document.body.dataset.windowWidth = String(window.innerWidth);
  document.body.dataset.liveWidth = String($("live").clientWidth);
}

let statusFailed = false;

async function pollStatus() {
  try {
    showStatus(await getJSON("/api/status"));
    if (statusFailed && !document.hidden) { closeView(); openView(); }  // the daemon is back
    statusFailed = false;
  } catch (e) {
    statusFailed = true;
    $("verdict").textContent = "daemon not answering"; $("verdict").className = "badge bad";
  }
  setTimeout(pollStatus, 1000);
}

async function pollParams() {
  try {
    const p = await getJSON("/api/params");
    $("lag-advice").textContent = p.lag_advice;
    fillRows($("params"), p.rows.map((r) => [r.name, num(r.current), r.wanted === null ? "" : num(r.wanted), r.reason]));
    for (const tr of $("params").tBodies[0].rows) if (tr.cells[2].textContent) tr.className = "warn";
    document.body.dataset.paramsLoaded = String(p.rows.length);
  } catch (e) { $("lag-advice").textContent = String(e); }
  setTimeout(pollParams, 5000);
}

async function runDoctor() {
  const button = $("doctor-run");
  button.disabled = true;
  try {
    const d = await getJSON("/api/doctor");
    fillRows($("doctor"), d.checks.map((c) => [c.name, c.verdict, c.detail]));
    for (const tr of $("doctor").tBodies[0].rows) {
      const v = tr.cells[1].textContent;
      tr.cells[1].className = v === "PASS" ? "ok" : v === "FAIL" ? "bad" : "warn";
    }
    document.body.dataset.doctorLoaded = String(d.checks.length);
  } catch (e) { fillRows($("doctor"), [["doctor", "FAIL", String(e)]]); }
  button.disabled = false;
}

async function pollLog() {
  try {
    const d = await getJSON("/api/log?n=40");
    const pre = $("log");
    const atEnd = pre.scrollTop + pre.clientHeight >= pre.scrollHeight - 4;
    pre.textContent = d.lines.join("\n");
    if (atEnd) pre.scrollTop = pre.scrollHeight;
  } catch (e) { /* the status badge says so */ }
  setTimeout(pollLog, 3000);
}

function size(bytes) {
  return bytes >= 1e9 ? (bytes / 1e9).toFixed(2) + " GB" : bytes >= 1e6 ? (bytes / 1e6).toFixed(1) + " MB" : (bytes / 1e3).toFixed(0) + " kB";
}

async function pollRecordings() {
  try {
    const d = await getJSON("/api/recordings");
    $("rec-dir").textContent = d.directory + (d.recordings.length ? "" : " (none yet)");
    fillRows($("recordings"), d.recordings.map((r) => {
      const a = document.createElement("a");
      a.href = r.download;
      a.textContent = r.name;
      a.setAttribute("download", r.name + ".tar");
      return [a, size(r.size_bytes), String(r.files), r.modified_utc];
    }));
  } catch (e) { $("rec-dir").textContent = String(e); }
  setTimeout(pollRecordings, 10000);
}

// The live view: the daemon's MJPEG stream, one connection down which the daemon pushes each
// encoded frame (polling stills cost the daemon an HTTP request per frame: most of the page's
// CPU). A slow link gets the newest frame whenever it can take one, never a queue. Closed while
// the page is hidden (nothing is encoded for nobody); reopened when it shows again, or when the
// daemon answers again after a gap (a stream does not survive a restart).
let viewOpen = false;

function openView() {
  const img = $("live");
  img.onload = () => {  // a stream's first frame
    img.dataset.loaded = String(Number(img.dataset.loaded || 0) + 1);
    img.dataset.width = String(img.naturalWidth);
    img.dataset.height = String(img.naturalHeight);
    $("live-note").textContent = "live · " + img.naturalWidth + "x" + img.naturalHeight;
  };
  img.onerror = () => {
    viewOpen = false;
    $("live-note").textContent = "no frame (retrying)";
    setTimeout(() => { if (!viewOpen && !document.hidden) openView(); }, 1000);
  };
  img.src = "/stream.mjpg?t=" + Date.now();
  viewOpen = true;
}

function closeView() {
  const img = $("live");
  img.onerror = null;
  img.removeAttribute("src");  // ends the connection
  viewOpen = false;
  $("live-note").textContent = "paused while the page is hidden";
}

document.addEventListener("visibilitychange", () => {
  if (document.hidden) closeView(); else if (!viewOpen) openView();
});

$("doctor-run").addEventListener("click", runDoctor);
if (location.hash === "#doctor") runDoctor();  // a bookmark that runs the checks on opening
pollStatus();
pollParams();
pollLog();
pollRecordings();
if (!document.hidden) openView();
