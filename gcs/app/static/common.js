// What every part of the page shares: the app's state as the page knows it, the API call, the
// log, error display, and the "why is this button disabled" convention.

export const $ = (id) => document.getElementById(id);
export const token = new URLSearchParams(location.search).get("token");

// The page's picture of the app: /api/state at start, then the websocket's messages.
//   vehicle: VehicleSession.snapshot(); tel: the last telemetry message; plans, selected,
//   plan (the selected plan's /api/plans/NAME), job, compare (names ticked), formUnlocked.
export const S = { fields: [], selected: null, plans: [], vehicle: { state: "disconnected", gates: {} },
                   tel: {}, job: null, compare: [], formUnlocked: false };

export async function api(path, body) {
  const opts = { headers: { "Content-Type": "application/json" } };
  if (token) opts.headers["X-GCS-Token"] = token;
  if (body !== undefined) { opts.method = "POST"; opts.body = JSON.stringify(body); }
  const r = await fetch(path, opts);
  const data = await r.json().catch(() => ({ error: `HTTP ${r.status}` }));
  if (!r.ok && !data.error) data.error = `HTTP ${r.status}`;
  return data;
}

export function logLine(text, cls) {
  const li = document.createElement("li");
  li.textContent = `${new Date().toLocaleTimeString()} ${text}`;
  if (cls) li.className = cls;
  $("log").prepend(li);
}

// An error answer ({error, message, field}) beside the control that sent the request: the
// plain-words message (the key named second; the developer's line as its tooltip) under the
// form field it names, or else in `msgId` beside the button; the input it names outlined; the log.
export function showError(res, msgId, prefix = "") {
  const text = prefix + (res.message || res.error);
  const fieldErr = res.field && $(`err-${res.field}`);
  if (fieldErr) {
    fieldErr.textContent = text; fieldErr.title = res.error;
    $("form-msg").textContent = text; $("form-msg").className = "bad"; $("form-msg").title = res.error;
  } else if (msgId) { $(msgId).className = "bad"; $(msgId).textContent = text; $(msgId).title = res.error; }
  const input = res.field && ($(`f-${res.field}`) || document.querySelector(`[data-field="${CSS.escape(res.field)}"]`));
  if (input) input.classList.add("invalid");
  logLine(prefix + res.error, "bad");
}

export function unmark(...ids) { for (const id of ids) $(id).classList.remove("invalid"); }

// A number typed by the operator as the API takes it: blank is left out (the default), a
// number is sent as one ("2,5" is 2.5: a decimal comma), anything else as typed (the app
// answers with what is allowed).
export function numberOrText(text) {
  let t = text.trim();
  if (t === "") return undefined;
  const m = t.match(/^([+-]?)(\d+),(\d+)$/);
  if (m && !(m[3].length === 3 && m[2].replace(/^0+/, ""))) t = `${m[1]}${m[2]}.${m[3]}`;
  return Number.isFinite(Number(t)) ? Number(t) : t;
}

// A control enabled, or disabled with the reason: as its tooltip, and on the line of class
// "why" that names it (data-for="id ..."), which shows the first reason of its buttons.
export function gate(id, why) {
  const b = $(id);
  if (!b) return;
  b.disabled = !!why;
  if (why) { b.title = why; b.dataset.why = why; } else { b.removeAttribute("title"); delete b.dataset.why; }
}

export function showReasons() {
  for (const el of document.querySelectorAll(".why[data-for]")) {
    const ids = el.dataset.for.split(" ");
    const off = ids.map((id) => $(id)).filter((b) => b && b.disabled && b.dataset.why);
    const why = off.length ? off[0].dataset.why : "";
    const names = off.filter((b) => b.dataset.why === why).map((b) => b.firstChild.textContent.trim());
    el.textContent = why ? `${names.join(", ")}: ${why}` : "";
  }
}

export function minutes(s) {
  if (s == null || !Number.isFinite(s)) return "-";
  const m = Math.floor(s / 60), r = Math.round(s - 60 * m);
  return `${m}:${String(r).padStart(2, "0")} min`;
}
