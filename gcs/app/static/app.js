// The page: state from /api/state, live messages over /ws, commands as POSTs.
import { SiteMap } from "./map.js";

const $ = (id) => document.getElementById(id);
const token = new URLSearchParams(location.search).get("token");
const state = { fields: [], selected: null, plans: [] };
// Arrival times (ms) of telemetry messages at the page, for the operator's link display and the
// tests' measurement of gaps while a plan runs.
window.gcsStats = { telemetry: [] };

async function api(path, body) {
  const opts = { headers: { "Content-Type": "application/json" } };
  if (token) opts.headers["X-GCS-Token"] = token;
  if (body !== undefined) { opts.method = "POST"; opts.body = JSON.stringify(body); }
  const r = await fetch(path, opts);
  const data = await r.json().catch(() => ({ error: `HTTP ${r.status}` }));
  if (!r.ok && !data.error) data.error = `HTTP ${r.status}`;
  return data;
}

function logLine(text, cls) {
  const li = document.createElement("li");
  li.textContent = `${new Date().toLocaleTimeString()} ${text}`;
  if (cls) li.className = cls;
  $("log").prepend(li);
}

const map = new SiteMap($("map"), $("hover"));
window.gcsMap = map;      // the tests click the map in world coordinates

// ------------------------------------------------------------------ form
function buildForm(fields, form) {
  const f = $("form");
  f.innerHTML = "";
  for (const fd of fields) {
    const lab = document.createElement("label");
    lab.htmlFor = `f-${fd.key}`;
    lab.textContent = fd.label;
    const wrap = document.createElement("span");
    const inp = document.createElement("input");
    inp.id = `f-${fd.key}`; inp.dataset.key = fd.key; inp.value = form[fd.key] ?? "";
    inp.title = fd.key;
    wrap.append(inp);
    if (fd.unit) { const u = document.createElement("span"); u.className = "unit"; u.textContent = ` ${fd.unit}`; wrap.append(u); }
    const err = document.createElement("div");
    err.className = "err"; err.id = `err-${fd.key}`;
    f.append(lab, wrap, err);
  }
  f.addEventListener("input", () => { readHome(); map.draw(); });
}

function formValues() {
  const out = {};
  for (const inp of $("form").querySelectorAll("input")) out[inp.dataset.key] = inp.value;
  return out;
}

function setField(key, text) { const el = $(`f-${key}`); if (el) el.value = text; }

function readHome() {
  const v = ($("f-vehicle.home_enu_m") || {}).value || "";
  const p = v.split(",").map(Number);
  map.home = p.length === 3 && p.every(Number.isFinite) ? p : null;
}

function clearErrors() {
  for (const e of document.querySelectorAll(".err")) e.textContent = "";
  for (const e of document.querySelectorAll(".invalid")) e.classList.remove("invalid");
  $("form-msg").textContent = "";
}

function showFormError(res) {
  const el = res.field && $(`err-${res.field}`);
  if (el) el.textContent = res.error;
  $("form-msg").textContent = res.error;
  $("form-msg").className = "bad";
}

// An error answer ({error, field}) beside the control that sent the request: under the form
// field it names (the mission loader's key) or else in `msgId` beside the button; the input it
// names (a form field, or one marked data-field="options.altitude_m" etc.) outlined; the log.
function showError(res, msgId) {
  if (res.field && $(`err-${res.field}`)) showFormError(res);
  else if (msgId) { $(msgId).className = "bad"; $(msgId).textContent = res.error; }
  const input = res.field && ($(`f-${res.field}`) || document.querySelector(`[data-field="${CSS.escape(res.field)}"]`));
  if (input) input.classList.add("invalid");
  logLine(res.error, "bad");
}

function unmark(...ids) { for (const id of ids) $(id).classList.remove("invalid"); }

// A number field's text as the API takes it: blank is left out (the default), a number is sent
// as one, anything else as typed (the app answers with what is allowed).
function numberOrText(text) {
  const t = text.trim();
  if (t === "") return undefined;
  return Number.isFinite(Number(t)) ? Number(t) : t;
}

// ------------------------------------------------------------------ target
function showTarget(t) {
  map.target = t;
  const el = $("target-info");
  if (!t) { el.textContent = ""; return; }
  if (t.error) {
    el.innerHTML = "";
    const s = document.createElement("span");
    s.className = "bad"; s.id = "target-error"; s.textContent = t.error;
    el.append(s);
  } else {
    el.className = "good";
    el.textContent = `target: ${t.proxy_points} proxy points, ${t.surface_points} surface points ` +
      `(${t.completed} completed), roof ${t.top_z} m; seed [${t.seed.join(", ")}]`;
    el.dataset.ok = "1";
    setField("target.seed_enu_m", t.seed.join(", "));
  }
  map.draw();
}

$("map").addEventListener("click", async (e) => {
  if (!map.raster) return;
  const [x, y] = map.eventWorld(e);
  if (map.raster.blank && !e.shiftKey) {
    // No proxy yet: nothing to extract; the click places the survey's centre (the seed).
    setField("target.seed_enu_m", `${x.toFixed(1)}, ${y.toFixed(1)}, 0.0`);
    map.target = { seed: [x, y, 0] }; map.draw();
    logLine(`survey centre set to ${x.toFixed(1)}, ${y.toFixed(1)} (Plan exploration applies it)`);
    return;
  }
  if (e.shiftKey) {
    setField("vehicle.home_enu_m", `${x.toFixed(1)}, ${y.toFixed(1)}, 0.0`);
    readHome(); map.draw();
    logLine(`home set to ${x.toFixed(1)}, ${y.toFixed(1)} (save or plan to apply)`);
    return;
  }
  await pickTarget({ x, y });
});

async function pickTarget(where) {
  const el = $("target-info");
  el.textContent = "extracting the target…";
  delete el.dataset.ok;
  el.dataset.pending = "1";           // until the answer: the click reached the app
  let t;
  try { t = await api("/api/target", where); }
  catch (err) { t = { error: `target request failed: ${err}` }; }   // the app is unreachable
  finally { delete el.dataset.pending; }
  showTarget(t);
  logLine(t.error ? `target: ${t.error}` : `target at [${t.seed.join(", ")}]`, t.error ? "bad" : "");
}

// A double-click in the 3D view (static/view3d.js) sends the ENU point it hit.
window.addEventListener("message", async (e) => {
  const m = e.data;
  if (e.source !== $("view").contentWindow || !m || m.type !== "gcs-pick") return;
  if (!m.enu) { logLine("3D view: no proxy point there; double-click on a building", "bad"); return; }
  if (!m.enu.every(Number.isFinite) || !map.raster || map.raster.blank) return;
  await pickTarget({ x: m.enu[0], y: m.enu[1], z: m.enu[2] });
});

// ------------------------------------------------------------------ plans
function renderPlans() {
  const tb = $("plans").querySelector("tbody");
  tb.innerHTML = "";
  for (const p of state.plans) {
    const tr = document.createElement("tr");
    tr.dataset.name = p.name;
    if (p.name === state.selected) tr.className = "selected";
    const cells = [p.name === state.selected ? "▶" : "", p.name, p.path_length_m.toFixed(0), p.images,
      p.certainty == null ? "-" : p.certainty.toFixed(3), p.flight_time_s ? (p.flight_time_s / 60).toFixed(1) : "-"];
    for (const c of cells) { const td = document.createElement("td"); td.textContent = c; tr.append(td); }
    const td = document.createElement("td");
    const b = document.createElement("button");
    b.textContent = "select"; b.type = "button"; b.className = "select-btn";
    b.onclick = async () => {
      $("plan-msg").textContent = "";
      const r = await api("/api/select", { name: p.name });
      if (r.error) showError(r, "plan-msg"); else { state.selected = p.name; await showPlan(p.name); renderPlans(); }
    };
    td.append(b);
    if (p.report) { const a = document.createElement("a"); a.href = `/site/plans/${p.name}/report.html`; a.target = "_blank"; a.textContent = " report"; td.append(a); }
    tr.append(td);
    tb.append(tr);
  }
}

async function showPlan(name) {
  if (!name) return;
  const g = await api(`/api/plans/${encodeURIComponent(name)}`);
  if (g.error) { logLine(g.error, "bad"); return; }
  state.plan = g;
  map.plan = g; map.track = [];
  map.draw();
  const m = g.metrics, p = m.predicted || {};
  const rows = [["plan", `${name} (${g.planner}, λ ${g.lambda ?? "mission"})`],
    ["path length", `${m.path_length_m.toFixed(0)} m`], ["images", m.images],
    ["certainty", p.certainty?.toFixed(3)], ["seen", p.fraction_seen != null ? `${(100 * p.fraction_seen).toFixed(0)} %` : "-"],
    ["flight time", `${(m.flight_time_s / 60).toFixed(1)} min`]];
  for (const [b, v] of Object.entries(m.baselines || {})) {
    rows.push([`baseline ${b}`, `${v.path_length_m.toFixed(0)} m, ${v.images} images, certainty ${v.certainty.toFixed(3)}${v.safe === false ? " [unsafe]" : ""}`]);
  }
  const el = $("metrics");
  el.innerHTML = "";
  const t = document.createElement("table");
  t.id = "metrics-table";
  for (const [k, v] of rows) { const tr = t.insertRow(); tr.insertCell().textContent = k; tr.insertCell().textContent = v; }
  el.append(t);
  const plan = state.plans.find((q) => q.name === name);
  if (plan && plan.report) { const img = document.createElement("img"); img.src = `/site/plans/${name}/report.png`; img.style.maxWidth = "440px"; img.alt = "plan report"; el.append(img); }
}

$("plan-btn").onclick = async () => {
  clearErrors();
  const r = await api("/api/plan", { form: formValues(), planner: $("planner").value });
  $("plan-msg").textContent = "";
  if (r.error) { showError(r, "plan-msg"); return; }
  $("plan-progress").className = ""; $("plan-progress").textContent = `planning ${r.name}…`;
};
const cancelJob = (msgId) => async () => { const r = await api("/api/plan/cancel", {}); if (r.error) showError(r, msgId); };
$("cancel-btn").onclick = cancelJob("plan-msg");

// ------------------------------------------------------------------ exploration
$("explore-btn").onclick = async () => {
  clearErrors();
  const options = {};
  for (const k of ["altitude_m", "half_size_m", "front_overlap", "side_overlap"]) options[k] = numberOrText($(`x-${k}`).value);
  $("explore-msg").className = ""; $("explore-msg").textContent = "planning the survey…";
  delete $("explore-msg").dataset.name;
  const r = await api("/api/explore/plan", { form: formValues(), options });
  if (r.error) {
    showError(r, "explore-msg");
    $("explore-msg").className = "bad"; $("explore-msg").textContent = r.error;
  }
};
$("proxy-btn").onclick = async () => {
  unmark("proxy-cell", "proxy-labels");
  $("proxy-progress").className = "";
  for (const k of ["done", "stage", "cancelled", "error"]) delete $("proxy-progress").dataset[k];
  const r = await api("/api/explore/proxy", { name: state.selected, labels_from_render: $("proxy-labels").value === "render", cell_m: numberOrText($("proxy-cell").value) });
  if (r.error) { showError(r, "proxy-progress"); $("proxy-progress").dataset.error = "1"; }
};
$("proxy-cancel-btn").onclick = cancelJob("proxy-progress");
$("save-btn").onclick = async () => {
  clearErrors();
  const r = await api("/api/mission", { form: formValues() });
  if (r.error) { showError(r, "form-msg"); return; }
  $("form-msg").className = "good"; $("form-msg").textContent = `saved ${r.path}`;
};

// ------------------------------------------------------------------ vehicle
function renderGates(gates) {
  const ul = $("gates"); ul.innerHTML = "";
  for (const [g, v] of Object.entries(gates || {})) {
    const li = document.createElement("li");
    li.dataset.gate = g;
    li.className = v.startsWith("ok") ? "ok" : v.startsWith("failed") ? "failed" : "";
    li.textContent = `${g}: ${v}`;
    ul.append(li);
  }
}

function confirmed(what) { return window.confirm(what); }

$("connect-btn").onclick = async () => {
  unmark("url"); $("vehicle-msg").textContent = "";
  const r = await api("/api/vehicle/connect", { url: $("url").value });
  if (r.error) showError(r, "vehicle-msg"); else logLine(`connecting to ${$("url").value}`);
};
$("disconnect-btn").onclick = async () => {
  $("vehicle-msg").textContent = "";
  const r = await api("/api/vehicle/disconnect", {});
  if (r.error) showError(r, "vehicle-msg");
};
// An exploration survey planned before the site has a proxy is "not checked": the app flies it
// only when the operator confirms that the airspace over the survey is clear at its altitude.
function uncheckedExploration() {
  const g = state.plan;
  if (!g || g.planner !== "exploration" || !g.safety || g.safety.safe) return null;
  const r = g.safety.reasons || [];
  return r.length && r.every((x) => x.startsWith("not checked")) ? r.join("; ") : null;
}
// Button: [operation, confirmation asked first, where its refusal is shown].
const ops = { "upload-btn": ["upload", null, "upload-msg"],
  "fly-btn": ["fly", "Arm and fly the selected plan?", "flight-msg"],
  "hold-btn": ["hold", "Pause (hold position)?", "flight-msg"],
  "resume-btn": ["resume", "Resume the mission?", "flight-msg"],
  "rtl-btn": ["rtl", "Return to launch?", "flight-msg"], "land-btn": ["land", "Land here, now?", "flight-msg"],
  "download-btn": ["download", null, "download-msg"] };
for (const [id, [op, ask, msgId]] of Object.entries(ops)) {
  $(id).onclick = async () => {
    if (ask && !confirmed(ask)) return;
    const body = {};
    const why = (op === "upload" || op === "fly") && uncheckedExploration();
    if (why) {
      const alt = state.plan.exploration ? `${state.plan.exploration.altitude_m.toFixed(0)} m` : "its altitude";
      if (!confirmed(`This exploration survey is ${why}.\n${op === "fly" ? "Fly" : "Upload"} it only if the airspace over the survey is clear at ${alt}. Continue?`)) return;
      body.accept_unchecked = true;
    }
    // A new upload or flight: nothing on the page may still show the last one's end.
    if (op === "upload") { delete $("upload-msg").dataset.verified; $("upload-msg").textContent = ""; $("upload-progress").value = 0; }
    if (op === "fly") { for (const k of ["complete", "current", "total"]) delete $("tel-item").dataset[k]; }
    $(msgId).className = "";
    if (msgId === "flight-msg") $("flight-msg").textContent = "";
    const r = await api(`/api/vehicle/${op}`, body);
    if (r.error) showError({ ...r, error: `${op}: ${r.error}` }, msgId); else logLine(`${op} sent${r.ok === false ? " (refused)" : ""}`);
  };
}

function onTelemetry(m) {
  const st = window.gcsStats;
  st.telemetry.push(performance.now());
  (st.sent = st.sent || []).push(m.t * 1000);          // the server's send time, ms
  if (st.telemetry.length > 5000) { st.telemetry.splice(0, 1000); st.sent.splice(0, 1000); }
  const gaps = m.flight && m.flight.gaps ? ` (${m.flight.gaps} gap${m.flight.gaps > 1 ? "s" : ""})` : "";
  $("tel-link").textContent = (m.link_up ? "up" : `LOST ${m.heard_s_ago.toFixed(0)} s`) + gaps;
  $("tel-link").className = m.link_up ? "good" : "bad";
  $("tel-mode").textContent = `${m.mode}${m.armed ? " armed" : ""}${m.in_air ? " in air" : ""}`;
  $("tel-battery").textContent = Number.isFinite(m.battery_pct) ? `${m.battery_pct.toFixed(0)} %` : "-";
  $("tel-alt").textContent = m.rel_alt_m != null ? `${m.rel_alt_m.toFixed(1)} m rel` : "-";
  $("tel-pos").textContent = m.lat_deg != null ? `${m.lat_deg.toFixed(7)}, ${m.lon_deg.toFixed(7)} heading ${(m.heading_deg ?? 0).toFixed(0)}°` : "-";
  const f = m.flight;
  if (f) {
    $("tel-item").textContent = `${f.current}/${f.total}`;
    $("tel-item").dataset.current = f.current; $("tel-item").dataset.total = f.total;
    $("tel-photos").textContent = `${f.captures}/${f.captures_total}`;
    $("tel-photos").dataset.captures = f.captures;
    $("flight-progress").value = f.total ? f.reached / f.total : 0;
  }
  if (m.enu) {
    map.vehicle = { enu: m.enu, heading: m.heading_deg };
    if (m.in_air) {
      const last = map.track[map.track.length - 1];
      if (!last || Math.hypot(last[0] - m.enu[0], last[1] - m.enu[1]) > 0.3) map.track.push(m.enu);
    }
    map.draw();
  }
  $("busy").textContent = m.op ? `vehicle: ${m.op}` : "";
}

const handlers = {
  telemetry: onTelemetry,
  gate: (m) => { state.gates = { ...(state.gates || {}), [m.gate]: m.value }; renderGates(state.gates); },
  vehicle: (m) => { state.gates = m.gates; renderGates(m.gates); $("busy").textContent = m.op ? `vehicle: ${m.op}` : ""; },
  error: (m) => logLine(`${m.where}: ${m.message}`, "bad"),
  status_text: (m) => logLine(`vehicle: ${m.text}`),
  // PX4's failsafe, named by the GCS (cause, PX4's words, its reaction): beside the flight
  // buttons and in the log.
  failsafe: (m) => { $("flight-msg").className = "bad"; $("flight-msg").textContent = m.line; $("flight-msg").dataset.failsafe = m.cause; logLine(m.line, "bad"); },
  upload: (m) => {
    $("upload-progress").value = m.progress;
    if (m.verified) { $("upload-msg").textContent = `uploaded and verified: ${m.mission_items} items + ${m.fence_items} fence`; $("upload-msg").dataset.verified = "1"; logLine($("upload-msg").textContent); }
  },
  sorties: (m) => { $("sorties").textContent = m.sorties.map((s) => `sortie ${s.sortie}: ${s.items} items, ${s.captures} photos, ~${(s.estimated_s / 60).toFixed(1)} min`).join("; "); },
  action: (m) => logLine(`${m.name}: ${m.ok ? "done" : "refused"}`, m.ok ? "" : "bad"),
  flown: (m) => { const s = m.summary; logLine(`flight complete: ${s.items_reached}/${s.items_total} items, ${s.captures_taken} photos`); $("tel-item").dataset.complete = s.complete ? "1" : "0"; },
  download: (m) => { $("download-msg").textContent = `${m.photos} photos…`; },
  downloaded: (m) => {
    $("download-msg").textContent = `${m.photos.length} photos in plans/${state.selected}/photos`;
    $("download-msg").dataset.count = m.photos.length;
    const el = $("photos"); el.innerHTML = "";
    for (const p of m.photos.slice(0, 60)) { const img = document.createElement("img"); img.loading = "lazy"; img.src = `/site/plans/${state.selected}/photos/${p}`; el.append(img); }
  },
  plan_started: (m) => { $("cancel-btn").disabled = false; $("plan-progress").className = ""; for (const k of ["done", "stage", "cancelled"]) delete $("plan-progress").dataset[k]; $("plan-progress").textContent = `${m.name}: starting`; logLine(`planning ${m.name}`); },
  plan_stage: (m) => { $("plan-progress").textContent = `${m.name}: ${m.stage} (${m.elapsed_s} s)`; $("plan-progress").dataset.stage = m.stage; },
  plan_done: async (m) => {
    $("cancel-btn").disabled = true; state.plans = m.plans; state.selected = m.name;
    $("plan-progress").textContent = `${m.name}: done in ${m.wall_s} s`; $("plan-progress").dataset.done = m.name;
    logLine(`plan ${m.name} done in ${m.wall_s} s`); renderPlans(); await showPlan(m.name);
  },
  plan_error: (m) => { $("cancel-btn").disabled = true; $("plan-progress").textContent = m.message; $("plan-progress").className = "bad"; logLine(m.message, "bad"); },
  plan_cancelled: (m) => { $("cancel-btn").disabled = true; $("plan-progress").textContent = `${m.name}: cancelled`; $("plan-progress").dataset.cancelled = m.name; logLine(`plan ${m.name} cancelled`); },
  site_ready: (m) => { if (m.message) logLine(m.message); loadMap(); },
  explore_planned: async (m) => {
    state.plans = m.plans; state.selected = m.name;
    const el = $("explore-msg");
    el.className = m.safe ? "good" : "";
    el.textContent = `plans/${m.name}: ${m.images} nadir photos at ${m.altitude_m.toFixed(0)} m (GSD ${m.gsd_cm.toFixed(1)} cm, overlap ${(100 * m.front_overlap).toFixed(0)} / ${(100 * m.side_overlap).toFixed(0)} %), ${m.path_length_m.toFixed(0)} m, ~${(m.flight_time_s / 60).toFixed(1)} min; ${m.safe ? "safe against the proxy" : m.safety.join("; ")}. ${m.coverage}`;
    el.dataset.name = m.name; el.dataset.images = m.images;
    logLine(`exploration ${m.name} planned: ${m.images} photos`); renderPlans(); await showPlan(m.name);
  },
  proxy_started: (m) => { $("proxy-cancel-btn").disabled = false; $("cancel-btn").disabled = false; $("proxy-progress").textContent = `proxy from plans/${m.name}/photos (labels: ${m.labels}): starting`; logLine(`building the proxy from plans/${m.name}/photos`); },
  proxy_stage: (m) => { $("proxy-progress").textContent = `proxy: ${m.stage} (${m.elapsed_s} s)`; $("proxy-progress").dataset.stage = m.stage; },
  proxy_done: (m) => {
    $("proxy-cancel-btn").disabled = true; $("cancel-btn").disabled = true;
    const f = m.figures;
    $("proxy-progress").className = "good";
    $("proxy-progress").textContent = `wrote ${m.path}: ${f.proxy_points} points, ${f.registered}/${f.images} photos registered, GPS RMS ${f.registration_rms_m.toFixed(3)} m, ${f.mean_views.toFixed(1)} views per point (${m.wall_s} s); mission.toml now uses it — click the target`;
    $("proxy-progress").dataset.done = m.name; $("proxy-progress").dataset.points = f.proxy_points;
    logLine($("proxy-progress").textContent);
  },
  proxy_error: (m) => { $("proxy-cancel-btn").disabled = true; $("cancel-btn").disabled = true; $("proxy-progress").className = "bad"; $("proxy-progress").textContent = m.message; $("proxy-progress").dataset.error = "1"; logLine(m.message, "bad"); },
  proxy_cancelled: (m) => { $("proxy-cancel-btn").disabled = true; $("cancel-btn").disabled = true; $("proxy-progress").textContent = "proxy: cancelled"; $("proxy-progress").dataset.cancelled = m.name; logLine("proxy build cancelled"); },
};

async function loadMap() {
  const r = await api("/api/map");
  if (r.error) return;
  map.setRaster(r);
  $("map").dataset.blank = r.blank ? "1" : "0";
  const lg = $("legend"); lg.innerHTML = "";
  for (const [id, name] of Object.entries(r.names)) {
    const s = document.createElement("span"); const i = document.createElement("i");
    i.style.background = `rgb(${r.colors[id].join(",")})`; s.append(i, name); lg.append(s);
  }
  $("map").dataset.ready = "1";
  const st = await api("/api/state");
  showTarget(st.target);
  if (!st.proxy.exists) $("target-info").textContent = `no proxy yet (${st.proxy.path}): click the survey centre, Plan exploration, fly it, Download, Build proxy`;
}

function connectWs() {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws${token ? `?token=${token}` : ""}`);
  ws.onmessage = (e) => { const m = JSON.parse(e.data); const h = handlers[m.type]; if (h) h(m); };
  ws.onclose = () => { logLine("connection to the app lost; retrying", "bad"); setTimeout(connectWs, 1000); };
}

// The 3D view under another host name for the same loopback address: a cross-site iframe gets
// its own renderer process, so meshcat's WebGL (software-rendered on a laptop without GPU
// acceleration) never delays the telemetry on this page (measured: arrival gaps of 4.6 s in one
// process, 0.19 s with the view out of it).
function viewUrl(url) {
  const u = new URL(url);
  const loop = ["127.0.0.1", "localhost"];
  if (loop.includes(u.hostname) && loop.includes(location.hostname)) {
    u.hostname = location.hostname === "localhost" ? "127.0.0.1" : "localhost";
  }
  return u.toString();
}

async function init() {
  const st = await api("/api/state");
  if (st.error) { document.body.textContent = st.error; return; }
  Object.assign(state, st);
  $("site-name").textContent = st.site;
  buildForm(st.fields, st.form);
  readHome();
  $("url").value = st.vehicle_url;
  $("view").src = viewUrl(`${location.origin}/static/view3d.html${token ? `?token=${encodeURIComponent(token)}` : ""}`);
  renderPlans(); renderGates(st.vehicle.gates);
  connectWs();
  if (st.site_ready) await loadMap();
  if (st.selected) await showPlan(st.selected);
  if (st.job) { $("cancel-btn").disabled = false; $("plan-progress").textContent = `${st.job.name}: ${st.job.stage}`; }
}
init();
