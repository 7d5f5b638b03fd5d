// The vehicle: the status strip (mode, item n/N, photos confirmed n/N, battery with time left,
// link, altitude, distance to home, time to finish), the flight's phase, Pause / Resume / RTL /
// Land (always on screen; RTL and Land confirmed in-page, Pause not), the keyboard shortcuts
// of the terminal view (p pause, r resume, h RTL, l land), the vehicle panel (connect, gates,
// upload, fly, download, thumbnails), and every button's state from the vehicle's, with the
// reason when it is disabled.
import { $, S, api, gate, logLine, minutes, showError, showReasons, unmark } from "./common.js";
import { askConfirm, cancelConfirm, confirmOpen } from "./confirm.js";

const PHOTOS_SHOWN = 48;
// Flight modes in the operator's words; MAVSDK says UNKNOWN (or nothing yet) before the
// vehicle reports one, typically disarmed on the ground.
const MODE_WORDS = { HOLD: "HOLD (paused)", RETURN_TO_LAUNCH: "RTL (returning)", MISSION: "MISSION",
                     LAND: "LAND", TAKEOFF: "TAKEOFF" };
let map = null, wasFlying = false;

// Arrival times (ms) of telemetry messages at the page, for the tests' measurement of gaps.
window.gcsStats = { telemetry: [] };

export function initVehicle(siteMap) { map = siteMap; }

function flying() {
  const t = S.tel, v = S.vehicle;
  return !!(t.armed || t.in_air || v.op === "fly");
}

// ------------------------------------------------------------------ controls and their reasons
export function updateControls() {
  const v = S.vehicle, t = S.tel;
  const connected = v.state === "connected", fl = flying(), air = !!t.in_air;
  const mode = t.mode || "";
  const op = v.op && v.op !== "fly" ? `${v.op} in progress` : null;
  const noLink = !connected ? (v.state === "connecting" ? "connecting to the vehicle…" : "connect the vehicle first") : null;
  const gates = v.gates || {};
  const failed = Object.entries(gates).find(([, s]) => s.startsWith("failed"));
  const waiting = ["gps", "home", "armable"].filter((g) => !(gates[g] || "").startsWith("ok"));
  const plan = S.selected ? null : "select a plan first";
  gate("connect-btn", v.state === "connected" ? `connected to ${v.url}; Disconnect first`
    : v.state === "connecting" ? "connecting…; Disconnect stops it" : null);
  gate("disconnect-btn", v.state === "disconnected" ? "not connected"
    : fl ? "the vehicle flies: land it first" : op);
  gate("upload-btn", noLink || plan || (fl ? "the vehicle flies" : op));
  gate("fly-btn", noLink || plan || (fl ? "the vehicle flies" : op)
    || (failed ? `the ${failed[0]} gate failed` : null)
    || (waiting.length ? `waiting for the readiness gates: ${waiting.join(", ")}` : null));
  const missed = (v.summary && v.summary.captures_missed) || [];
  gate("refly-btn", noLink || plan || (fl ? "the vehicle flies" : op)
    || (!missed.length ? "no photo of the last flight is missing" : null));
  gate("hold-btn", noLink || (!air ? "the vehicle is not flying" : mode === "HOLD" ? "paused already" : null));
  gate("resume-btn", noLink || (!air ? "the vehicle is not flying" : mode === "MISSION" ? "the mission runs" : null));
  gate("rtl-btn", noLink || (!air ? "the vehicle is not flying" : mode === "RETURN_TO_LAUNCH" ? "returning already" : null));
  gate("land-btn", noLink || (!air ? "the vehicle is not flying" : mode === "LAND" ? "landing already" : null));
  gate("download-btn", noLink || plan || (fl ? "after landing" : op));
  const job = S.job ? `${S.job.kind} ${S.job.name} is running; wait for it or cancel it` : null;
  const locked = fl && !S.formUnlocked ? "the form is locked while the vehicle flies; unlock it first" : null;
  gate("plan-btn", job || locked);
  gate("save-btn", locked);
  gate("explore-btn", job || (v.op ? `${v.op} in progress; plan the exploration after it` : null) || locked);
  const sel = S.plans.find((p) => p.name === S.selected);
  gate("proxy-btn", job || (!sel || !sel.photos ? "download the selected plan's photos first" : null));
  for (const b of document.querySelectorAll(".select-btn")) {
    const why = v.op ? `${v.op} in progress; select after it` : null;
    b.disabled = !!why; b.title = why || "select this plan for flight";
  }
  $("form-set").disabled = !!locked;
  $("form-lock").hidden = !locked;
  showReasons();
  if (fl !== wasFlying) enterFlight(fl);
}

// Entering a flight folds the form away and gives the map the room (3D on demand); leaving it
// unlocks the form and unfolds what was open before.
const FOLDED = ["req-panel", "explore-panel", "plan-panel"];
let before = null;            // {open: [panel ids], view3d} when the flight began
function enterFlight(on) {
  wasFlying = on;
  document.body.classList.toggle("flying", on);
  if (on) {
    before = { open: FOLDED.filter((id) => $(id).open), view3d: !$("views").classList.contains("no3d") };
    for (const id of FOLDED) $(id).open = false;
    set3d(false);
  } else {
    S.formUnlocked = false;
    if (before) {
      for (const id of before.open) $(id).open = true;
      set3d(before.view3d);
      before = null;
    }
  }
  updateControls();
}

export function set3d(on) {
  $("views").classList.toggle("no3d", !on);
  $("view3d-btn").setAttribute("aria-pressed", on ? "true" : "false");
}
$("view3d-btn").onclick = () => set3d($("views").classList.contains("no3d"));
$("unlock-btn").onclick = () => { S.formUnlocked = true; updateControls(); };

// ------------------------------------------------------------------ the strip
function setCell(id, text, cls) { const el = $(id); el.textContent = text; el.className = cls || ""; }

function showMode(t) {
  const m = t.mode;
  const known = m && m !== "UNKNOWN" && m !== "?";
  const word = known ? (MODE_WORDS[m] || m) : (t.armed ? "armed" : "disarmed");
  setCell("tel-mode", `${word}${t.in_air ? " · in air" : ""}`,
          m === "RETURN_TO_LAUNCH" || m === "LAND" ? "warn" : m === "HOLD" ? "warn" : "");
  $("tel-mode").dataset.mode = known ? m : "";
}

function showFlight(f) {
  if (!f) return;
  setCell("tel-item", `${f.current}/${f.total}`);
  $("tel-item").dataset.current = f.current; $("tel-item").dataset.total = f.total;
  const missed = f.missed ? ` · ${f.missed} missed` : "";
  setCell("tel-photos", `${f.captures}/${f.captures_total}${missed}`, f.missed ? "bad" : "");
  $("tel-photos").dataset.captures = f.captures;
  $("tel-photos").dataset.total = f.captures_total;
  if (f.missed != null) $("tel-photos").dataset.missed = f.missed;
  $("flight-progress").value = f.total ? f.reached / f.total : 0;
  setCell("tel-finish", f.finish_s != null ? minutes(f.finish_s) : "-");
}

function onTelemetry(m) {
  const st = window.gcsStats;
  st.telemetry.push(performance.now());
  (st.sent = st.sent || []).push(m.t * 1000);          // the server's send time, ms
  if (st.telemetry.length > 5000) { st.telemetry.splice(0, 1000); st.sent.splice(0, 1000); }
  S.tel = m;
  const gaps = m.flight && m.flight.gaps ? ` (${m.flight.gaps} gap${m.flight.gaps > 1 ? "s" : ""})` : "";
  setCell("tel-link", (m.link_up ? "up" : `LOST ${m.heard_s_ago.toFixed(0)} s`) + gaps, m.link_up ? "good" : "bad");
  showMode(m);
  const pct = m.battery_pct;
  setCell("tel-battery", Number.isFinite(pct) ? `${pct.toFixed(0)} %` + (m.battery_left_s != null ? ` · ~${Math.round(m.battery_left_s / 60)} min` : "") : "-",
          Number.isFinite(pct) && pct < 25 ? "bad" : "");
  if (Number.isFinite(pct)) $("tel-battery").dataset.pct = pct.toFixed(0);
  setCell("tel-alt", m.rel_alt_m != null ? `${m.rel_alt_m.toFixed(1)} m` : "-");
  setCell("tel-home", m.home_dist_m != null ? `${m.home_dist_m.toFixed(0)} m` : "-");
  showFlight(m.flight);
  if (m.enu) {
    map.vehicle = { enu: m.enu, heading: m.heading_deg };
    if (m.in_air) {
      const last = map.track[map.track.length - 1];
      if (!last || Math.hypot(last[0] - m.enu[0], last[1] - m.enu[1]) > 0.3) map.track.push(m.enu);
    }
    map.draw();
  }
  $("busy").textContent = m.op ? `vehicle: ${m.op}` : "";
  if (m.op !== S.vehicle.op) S.vehicle.op = m.op;
  updateControls();
}

function showPhase(p) {
  const el = $("phase");
  if (!p) { el.textContent = "\u00a0"; el.className = ""; delete el.dataset.phase; return; }
  el.textContent = p.text; el.className = p.level; el.dataset.phase = p.text;
  el.dataset.level = p.level;
}

// The app's vehicle snapshot (GET /api/state, the "vehicle" message): everything a reloaded
// page shows again.
export function applySnapshot(v) {
  S.vehicle = { ...S.vehicle, ...v };
  renderGates(v.gates);
  if (v.telemetry) S.tel = { ...S.tel, ...v.telemetry };
  showMode(S.tel);
  showFlight(v.flight);
  if (v.phase !== undefined) showPhase(v.phase);
  if (v.summary) $("tel-item").dataset.complete = v.summary.complete ? "1" : "0";
  if (v.uploaded) showUploaded(v.uploaded);
  if (v.download && !v.download.done) showDownload(v.download.photos, v.download.expected);
  $("busy").textContent = v.op ? `vehicle: ${v.op}` : "";
  updateControls();
}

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

function showUploaded(u) {
  $("upload-msg").textContent = `uploaded and verified: ${u.mission_items} items + ${u.fence_items} fence (plans/${u.plan})`;
  $("upload-msg").className = "good";
  $("upload-msg").dataset.verified = "1";
  $("upload-progress").value = 1;
}

function showDownload(n, expected) {
  $("download-msg").className = "";
  $("download-msg").textContent = `${n}${expected != null ? ` / ${expected}` : ""} photos…`;
  $("download-msg").dataset.progress = n;
}

// Thumbnails of a plan's downloaded photos: the first PHOTOS_SHOWN, then "show all N".
export function renderPhotos(files, planName) {
  const el = $("photos"); el.innerHTML = "";
  const add = (list) => {
    for (const p of list) {
      const img = document.createElement("img"); img.loading = "lazy"; img.title = p;
      img.src = `/site/plans/${planName}/photos/${p}`; el.insertBefore(img, $("photos-more"));
    }
  };
  if (!files || !files.length) return;
  if (files.length > PHOTOS_SHOWN) {
    const more = document.createElement("button");
    more.type = "button"; more.id = "photos-more";
    more.textContent = `show all ${files.length} (${files.length - PHOTOS_SHOWN} more)`;
    more.onclick = () => { more.remove(); add(files.slice(PHOTOS_SHOWN)); };
    el.append(more);
  }
  add(files.slice(0, PHOTOS_SHOWN));
  el.dataset.count = files.length;
}

// ------------------------------------------------------------------ buttons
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
  const g = S.plan;
  if (!g || g.planner !== "exploration" || !g.safety || g.safety.safe) return null;
  const r = g.safety.reasons || [];
  return r.length && r.every((x) => x.startsWith("not checked")) ? r.join("; ") : null;
}

async function send(op, msgId, body = {}) {
  $(msgId).className = "";
  if (msgId === "flight-msg") { $("flight-msg").textContent = ""; delete $("flight-msg").dataset.failsafe; }
  const r = await api(`/api/vehicle/${op}`, body);
  if (r.error) showError(r, msgId, `${op}: `); else logLine(`${op} sent${r.ok === false ? " (refused)" : ""}`);
  return r;
}

async function uploadOrFly(op) {
  const body = {};
  const why = uncheckedExploration();
  const g = S.plan || {}, m = g.metrics || {};
  let text = op === "fly"
    ? `Arm and fly plans/${S.selected}: ${m.images ?? "?"} photos, ~${m.flight_time_s ? (m.flight_time_s / 60).toFixed(1) : "?"} min?`
    : null;
  if (why) {
    const alt = g.exploration ? `${g.exploration.altitude_m.toFixed(0)} m` : "its altitude";
    text = `This exploration survey is ${why}. ${op === "fly" ? "Fly" : "Upload"} it only if the airspace over the survey is clear at ${alt}.`;
    body.accept_unchecked = true;
  }
  if (text && !(await askConfirm(text))) { logLine(`${op}: not confirmed`); return; }
  // A new upload or flight: nothing on the page may still show the last one's end.
  if (op === "upload") { delete $("upload-msg").dataset.verified; $("upload-msg").textContent = ""; $("upload-progress").value = 0; }
  if (op === "fly") {
    for (const k of ["complete", "current", "total"]) delete $("tel-item").dataset[k];
    map.track = []; map.draw();                 // the last flight's track is not this one's
    showPhase({ text: "fly: sent to the app…", level: "busy" });
  }
  await send(op, op === "upload" ? "upload-msg" : "flight-msg", body);
}
$("upload-btn").onclick = () => uploadOrFly("upload");
$("fly-btn").onclick = () => uploadOrFly("fly");
$("refly-btn").onclick = async () => {
  const missed = ((S.vehicle.summary || {}).captures_missed || []).length;
  if (!(await askConfirm(`Arm and fly the ${missed} missed photos of plans/${S.selected} again?`))) { logLine("refly: not confirmed"); return; }
  showPhase({ text: "fly the missed photos: sent to the app…", level: "busy" });
  await send("fly", "flight-msg", { refly_missed: true });
};
$("download-btn").onclick = () => { showDownload(0, null); send("download", "download-msg"); };

const ACTION_CONFIRM = {
  rtl: "Return to launch now? The vehicle flies home and lands there.",
  land: "Land here, now? The vehicle descends where it is.",
};
async function action(op) {
  if ($(`${op}-btn`).disabled) return;
  if (ACTION_CONFIRM[op] && !(await askConfirm(ACTION_CONFIRM[op]))) { logLine(`${op}: not confirmed`); return; }
  await send(op, "flight-msg");
}
for (const op of ["hold", "resume", "rtl", "land"]) $(`${op}-btn`).onclick = () => action(op);

// The terminal view's keys (gcs fly --live): p pause (hold), r resume, h RTL, l land; RTL and
// land still confirmed in-page. Not while typing in a field.
const KEYS = { p: "hold", r: "resume", h: "rtl", l: "land" };
document.addEventListener("keydown", (e) => {
  if (e.key === "Escape" && confirmOpen()) { cancelConfirm(); return; }
  if (e.ctrlKey || e.metaKey || e.altKey || e.repeat) return;
  const tag = (e.target && e.target.tagName) || "";
  if (["INPUT", "TEXTAREA", "SELECT"].includes(tag) || (e.target && e.target.isContentEditable)) return;
  const op = KEYS[e.key.toLowerCase()];
  if (!op || confirmOpen()) return;
  e.preventDefault();
  action(op);
});

// ------------------------------------------------------------------ messages
export const vehicleHandlers = {
  telemetry: onTelemetry,
  gate: (m) => { S.vehicle.gates = { ...(S.vehicle.gates || {}), [m.gate]: m.value }; renderGates(S.vehicle.gates); updateControls(); },
  vehicle: applySnapshot,
  phase: (m) => showPhase(m),
  status_text: (m) => logLine(`vehicle: ${m.text}`),
  // PX4's failsafe, named by the GCS (cause, PX4's words, its reaction): beside the flight
  // buttons, in the phase line and in the log.
  failsafe: (m) => {
    $("flight-msg").className = "bad"; $("flight-msg").textContent = m.line; $("flight-msg").dataset.failsafe = m.cause;
    showPhase({ text: m.line, level: "bad" }); logLine(m.line, "bad");
  },
  upload: (m) => {
    $("upload-progress").value = m.progress;
    if (m.verified) { showUploaded({ ...m, plan: m.plan || S.selected }); logLine($("upload-msg").textContent); }
  },
  sorties: (m) => { $("sorties").textContent = m.sorties.map((s) => `sortie ${s.sortie}: ${s.items} items, ${s.captures} photos, ~${(s.estimated_s / 60).toFixed(1)} min`).join("; "); },
  action: (m) => logLine(`${m.name}: ${m.ok ? "done" : "refused"}`, m.ok ? "" : "bad"),
  flown: (m) => {
    const s = m.summary;
    showFlight(m.flight);
    S.vehicle.summary = s;
    $("tel-photos").dataset.captures = s.captures_confirmed;
    const missed = (s.captures_missed || []).length;
    logLine(`flight ${s.complete ? "complete" : "ended"}: ${s.items_reached}/${s.items_total} items, ${s.captures_confirmed}/${s.captures_planned} photos confirmed${missed ? `, ${missed} missed` : ""}`, s.complete ? "" : "bad");
    $("tel-item").dataset.complete = s.complete ? "1" : "0";
  },
  download: (m) => showDownload(m.photos, m.expected),
  downloaded: (m) => {
    const plan = m.plan || S.selected;
    $("download-msg").className = "good";
    $("download-msg").textContent = `${m.photos.length}${m.expected != null ? ` of ${m.expected}` : ""} photos in plans/${plan}/photos`;
    $("download-msg").dataset.count = m.photos.length;
    const p = S.plans.find((q) => q.name === plan); if (p) p.photos = m.photos.length;
    renderPhotos(m.photos, plan);
    updateControls();
  },
};
