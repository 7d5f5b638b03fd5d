// The page: state from /api/state, live messages over /ws, commands as POSTs. The parts:
// common.js (state, API, errors, disabled reasons), confirm.js (in-page hold to confirm),
// map.js (the site map), plans.js (plans, verdicts, compare), vehicle.js (strip, flight
// controls, keys, vehicle panel); this file: the form, the target, exploration, the websocket.
import { $, S, api, logLine, showError, unmark, numberOrText } from "./common.js";
import { SiteMap } from "./map.js";
import { initPlans, renderPlans, showPlan } from "./plans.js";
import { applySnapshot, initVehicle, renderPhotos, set3d, updateControls, vehicleHandlers } from "./vehicle.js";

const map = new SiteMap($("map"), $("hover"));
window.gcsMap = map;      // the tests click the map in world coordinates
initVehicle(map);
initPlans(map, {
  onPlanShown: (g) => {
    if (g) renderPhotos(g.photo_files, g.name);
    map.draw(); updateControls();
  },
  fillForm: (form, why) => {
    if ($("form-set").disabled) return;
    for (const [k, v] of Object.entries(form)) setField(k, v);
    readHome(); map.draw();
    $("form-msg").className = ""; $("form-msg").textContent = `form: ${why}`;
  },
});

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
    inp.title = `${fd.key}${fd.hint ? `: ${fd.hint}` : ""}`;
    wrap.append(inp);
    if (fd.unit) { const u = document.createElement("span"); u.className = "unit"; u.textContent = ` ${fd.unit}`; wrap.append(u); }
    const hint = document.createElement("div");
    hint.className = "hint"; hint.id = `hint-${fd.key}`; hint.textContent = fd.hint || "";
    const err = document.createElement("div");
    err.className = "err"; err.id = `err-${fd.key}`;
    f.append(lab, wrap, hint, err);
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
  const p = v.split(/,\s|;|,/).map((t) => Number(t.trim().replace(",", ".")));
  map.home = p.length === 3 && p.every(Number.isFinite) ? p : null;
}

function clearErrors() {
  for (const e of document.querySelectorAll(".err")) { e.textContent = ""; e.removeAttribute("title"); }
  for (const e of document.querySelectorAll(".invalid")) e.classList.remove("invalid");
  $("form-msg").textContent = "";
}

// ------------------------------------------------------------------ target
// A click that gives a target makes it the target; a refused one leaves the target as it was
// (still highlighted, still in the form) and marks the refused click with the reason.
function showTarget(t) {
  const el = $("target-info");
  if (!t) { el.textContent = ""; map.target = null; map.draw(); return; }
  if (t.error) {
    map.refused = t;
    el.innerHTML = "";
    const s = document.createElement("span");
    s.className = "bad"; s.id = "target-error"; s.textContent = t.error;
    el.append(s);
    if (map.target && map.target.footprint) {
      el.append(` — the target is still the one at [${map.target.seed.join(", ")}]`);
    }
  } else {
    map.target = t; map.refused = null;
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
  if ($("form-set").disabled) { logLine("the form is locked while the vehicle flies; unlock it to set a target or home", "bad"); return; }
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

// ------------------------------------------------------------------ plan, exploration, save
$("plan-btn").onclick = async () => {
  clearErrors();
  const r = await api("/api/plan", { form: formValues(), planner: $("planner").value });
  $("plan-msg").textContent = "";
  if (r.error) { showError(r, "plan-msg"); return; }
  $("plan-progress").className = ""; $("plan-progress").textContent = `planning ${r.name}…`;
};
const cancelJob = (msgId) => async () => { const r = await api("/api/plan/cancel", {}); if (r.error) showError(r, msgId); };
$("cancel-btn").onclick = cancelJob("plan-msg");

$("explore-btn").onclick = async () => {
  clearErrors();
  const options = {};
  for (const k of ["altitude_m", "half_size_m", "front_overlap", "side_overlap"]) options[k] = numberOrText($(`x-${k}`).value);
  $("explore-msg").className = ""; $("explore-msg").textContent = "planning the survey…";
  delete $("explore-msg").dataset.name;
  const r = await api("/api/explore/plan", { form: formValues(), options });
  if (r.error) showError(r, "explore-msg");
};
$("proxy-btn").onclick = async () => {
  unmark("proxy-cell", "proxy-labels");
  $("proxy-progress").className = "";
  for (const k of ["done", "stage", "cancelled", "error"]) delete $("proxy-progress").dataset[k];
  const r = await api("/api/explore/proxy", { name: S.selected, labels_from_render: $("proxy-labels").value === "render", cell_m: numberOrText($("proxy-cell").value) });
  if (r.error) { showError(r, "proxy-progress"); $("proxy-progress").dataset.error = "1"; }
};
$("proxy-cancel-btn").onclick = cancelJob("proxy-progress");
$("save-btn").onclick = async () => {
  clearErrors();
  const r = await api("/api/mission", { form: formValues() });
  if (r.error) { showError(r, "form-msg"); return; }
  for (const [k, v] of Object.entries(r.form)) setField(k, v);     // "2,5" comes back as 2.5
  $("form-msg").className = "good"; $("form-msg").textContent = `saved ${r.path}`;
};

// ------------------------------------------------------------------ messages
const setJob = (job) => { S.job = job; $("cancel-btn").disabled = !job; updateControls(); };
const handlers = {
  ...vehicleHandlers,
  error: (m) => logLine(`${m.where}: ${m.message}`, "bad"),
  plan_started: (m) => { setJob({ kind: "plan", name: m.name }); $("plan-progress").className = ""; for (const k of ["done", "stage", "cancelled"]) delete $("plan-progress").dataset[k]; $("plan-progress").textContent = `${m.name}: starting`; logLine(`planning ${m.name}`); },
  plan_stage: (m) => { $("plan-progress").textContent = `${m.name}: ${m.stage} (${m.elapsed_s} s)`; $("plan-progress").dataset.stage = m.stage; },
  plan_warning: (m) => logLine(`planner (${m.name}): ${m.message}`),
  plan_done: async (m) => {
    setJob(null); S.plans = m.plans;
    const selected = m.selected ?? m.name;
    S.selected = selected;
    $("plan-progress").textContent = `${m.name}: done in ${m.wall_s} s` + (selected !== m.name ? " (select it after the flight)" : "");
    $("plan-progress").dataset.done = m.name;
    logLine(`plan ${m.name} done in ${m.wall_s} s`); renderPlans(); await showPlan(selected);
  },
  plan_error: (m) => { setJob(null); $("plan-progress").textContent = m.message; $("plan-progress").className = "bad"; logLine(m.message, "bad"); },
  plan_cancelled: (m) => { setJob(null); $("plan-progress").textContent = `${m.name}: cancelled`; $("plan-progress").dataset.cancelled = m.name; logLine(`plan ${m.name} cancelled`); },
  site_ready: (m) => { if (m.message) logLine(m.message); loadMap(); },
  explore_planned: async (m) => {
    S.plans = m.plans; S.selected = m.name;
    const el = $("explore-msg");
    el.className = m.safe ? "good" : "";
    el.textContent = `plans/${m.name}: ${m.images} nadir photos at ${m.altitude_m.toFixed(0)} m (GSD ${m.gsd_cm.toFixed(1)} cm, overlap ${(100 * m.front_overlap).toFixed(0)} / ${(100 * m.side_overlap).toFixed(0)} %), ${m.path_length_m.toFixed(0)} m, ~${(m.flight_time_s / 60).toFixed(1)} min; ${m.safe ? "safe against the proxy" : m.safety.join("; ")}. ${m.coverage}`;
    el.dataset.name = m.name; el.dataset.images = m.images;
    for (const w of m.warnings || []) logLine(`planner (${m.name}): ${w}`);
    logLine(`exploration ${m.name} planned: ${m.images} photos`); renderPlans(); await showPlan(m.name);
  },
  proxy_started: (m) => { setJob({ kind: "proxy", name: m.name }); $("proxy-cancel-btn").disabled = false; $("proxy-progress").textContent = `proxy from plans/${m.name}/photos (labels: ${m.labels}): starting`; logLine(`building the proxy from plans/${m.name}/photos`); },
  proxy_stage: (m) => { $("proxy-progress").textContent = `proxy: ${m.stage} (${m.elapsed_s} s)`; $("proxy-progress").dataset.stage = m.stage; },
  proxy_warning: (m) => logLine(`proxy: ${m.message}`),
  proxy_done: (m) => {
    setJob(null); $("proxy-cancel-btn").disabled = true;
    const f = m.figures;
    $("proxy-progress").className = "good";
    $("proxy-progress").textContent = `wrote ${m.path}: ${f.proxy_points} points, ${f.registered}/${f.images} photos registered, GPS RMS ${f.registration_rms_m.toFixed(3)} m, ${f.mean_views.toFixed(1)} views per point (${m.wall_s} s); mission.toml now uses it — click the target`;
    $("proxy-progress").dataset.done = m.name; $("proxy-progress").dataset.points = f.proxy_points;
    logLine($("proxy-progress").textContent);
  },
  proxy_error: (m) => { setJob(null); $("proxy-cancel-btn").disabled = true; $("proxy-progress").className = "bad"; $("proxy-progress").textContent = m.message; $("proxy-progress").dataset.error = "1"; logLine(m.message, "bad"); },
  proxy_cancelled: (m) => { setJob(null); $("proxy-cancel-btn").disabled = true; $("proxy-progress").textContent = "proxy: cancelled"; $("proxy-progress").dataset.cancelled = m.name; logLine("proxy build cancelled"); },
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
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws${S.token ? `?token=${S.token}` : ""}`);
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

function showHints(hints) {
  const h = hints || {};
  for (const el of document.querySelectorAll("[data-field]")) {
    const words = h[el.dataset.field];
    if (words) el.title = `${el.dataset.field}: ${words}`;
  }
  const o = (k) => h[`options.${k}`];
  $("explore-hint").textContent = `altitude ${o("altitude_m") || ""} m (blank: 70 or the ceiling); `
    + `half size ${o("half_size_m") || ""} m (blank: the planner's area); overlaps ${o("front_overlap") || ""}`;
}

async function init() {
  const st = await api("/api/state");
  if (st.error) { document.body.textContent = st.error; return; }
  S.plans = st.plans; S.selected = st.selected; S.fields = st.fields;
  S.token = new URLSearchParams(location.search).get("token");
  $("site-name").textContent = st.site;
  buildForm(st.fields, st.form);
  showHints(st.hints);
  readHome();
  $("url").value = st.vehicle_url;
  $("view").src = viewUrl(`${location.origin}/static/view3d.html${S.token ? `?token=${encodeURIComponent(S.token)}` : ""}`);
  set3d(true);
  renderPlans();
  if (st.job) { S.job = st.job; $("cancel-btn").disabled = false; $("plan-progress").textContent = `${st.job.name}: ${st.job.stage}`; }
  applySnapshot(st.vehicle);
  connectWs();
  if (st.site_ready) await loadMap();
  if (st.selected) await showPlan(st.selected);
}
init();
