// The plans: a list with each plan's verdict (green / amber / red against the requirements),
// the selected plan's verdict rows, the planner's warnings, its figures and baselines under
// "details"; tick two plans to see both paths on the map and what changed between them.
import { $, S, api, logLine, showError } from "./common.js";

let map = null, onPlanShown = () => {}, fillForm = () => {};
export function initPlans(siteMap, hooks) { map = siteMap; onPlanShown = hooks.onPlanShown; fillForm = hooks.fillForm; }

const geometry = new Map();          // name -> /api/plans/NAME (for comparing)
const fmt = (v, d = 0) => (v == null || !Number.isFinite(v) ? "-" : v.toFixed(d));

function cell(tr, content, cls) {
  const td = tr.insertCell();
  if (content instanceof Node) td.append(content); else td.textContent = content;
  if (cls) td.className = cls;
  return td;
}

export function renderPlans() {
  const tb = $("plans").querySelector("tbody");
  tb.innerHTML = "";
  for (const p of S.plans) {
    const tr = tb.insertRow();
    tr.dataset.name = p.name;
    if (p.name === S.selected) tr.className = "selected";
    const box = document.createElement("input");
    box.type = "checkbox"; box.className = "compare-box"; box.checked = S.compare.includes(p.name);
    box.title = "compare: tick two plans";
    box.onchange = () => toggleCompare(p.name, box.checked);
    cell(tr, box);
    const dot = document.createElement("span");
    dot.className = `dot ${p.level || ""}`; dot.title = p.headline || "no verdict";
    cell(tr, dot);
    const t = cell(tr, `${p.name === S.selected ? "▶ " : ""}${p.title || p.name}`, "title");
    const sm = document.createElement("small");
    sm.textContent = p.name + (p.warnings ? ` · ${p.warnings} warning${p.warnings > 1 ? "s" : ""}` : "")
      + (p.photos ? ` · ${p.photos} photos downloaded` : "");
    t.append(sm);
    cell(tr, fmt(p.path_length_m)); cell(tr, fmt(p.images));
    cell(tr, p.flight_time_s ? (p.flight_time_s / 60).toFixed(1) : "-");
    const td = tr.insertCell();
    const b = document.createElement("button");
    b.textContent = "select"; b.type = "button"; b.className = "select-btn";
    b.onclick = async () => {
      $("plan-msg").textContent = "";
      const r = await api("/api/select", { name: p.name });
      if (r.error) { showError(r, "plan-msg"); return; }
      S.selected = p.name; renderPlans();
      await showPlan(p.name, { form: true });
    };
    td.append(b);
    if (p.report) {
      const a = document.createElement("a");
      a.href = `/site/plans/${p.name}/report.html`; a.target = "_blank"; a.textContent = " report";
      td.append(a);
    }
  }
  onPlanShown();
}

async function fetchPlan(name) {
  const g = await api(`/api/plans/${encodeURIComponent(name)}`);
  if (!g.error) geometry.set(name, g);
  return g;
}

// The selected plan: on the map, its verdict, warnings and details. `form`: the requirements
// form takes the values this plan was planned with (selecting an older plan).
let shown = 0;                       // the latest showPlan: an older answer is dropped
export async function showPlan(name, { form = false } = {}) {
  if (!name) return;
  const seq = ++shown;
  const g = await fetchPlan(name);
  if (seq !== shown) return;
  if (g.error) { logLine(g.error, "bad"); return; }
  S.plan = g;
  map.plan = g;
  map.track = g.track_enu || [];
  drawCompare();
  renderVerdict(g);
  renderDetails(g);
  if (form && g.form) fillForm(g.form, `the values plans/${name} was planned with`);
  onPlanShown(g);
}

function renderVerdict(g) {
  const el = $("verdict");
  el.innerHTML = "";
  const v = g.verdict;
  if (!v) { el.textContent = g.error || ""; return; }
  el.dataset.level = v.level;
  const head = document.createElement("div");
  head.className = "head";
  const dot = document.createElement("span"); dot.className = `dot ${v.level}`;
  head.append(dot, ` ${g.title}: ${v.headline}`);
  const t = document.createElement("table");
  for (const r of v.rows) {
    const tr = t.insertRow();
    tr.dataset.key = r.key; tr.dataset.level = r.level;
    const d = document.createElement("span"); d.className = `dot ${r.level}`;
    cell(tr, d); cell(tr, r.label); cell(tr, r.value);
    tr.title = r.why;
  }
  el.append(head, t);
  const ul = $("plan-warnings"); ul.innerHTML = "";
  for (const w of g.warnings || []) {
    const li = document.createElement("li");
    li.textContent = `planner: ${w}`;
    ul.append(li);
  }
}

function renderDetails(g) {
  const m = g.metrics, p = m.predicted || {};
  const rows = [["plan", `${g.name} (${g.planner}, λ ${g.lambda ?? "mission"})`],
    ["path length", `${fmt(m.path_length_m)} m`], ["images", m.images],
    ["certainty R/R_max", fmt(p.certainty, 3)],
    ["seen at all", p.fraction_seen != null ? `${(100 * p.fraction_seen).toFixed(0)} %` : "-"],
    ["flight time", `${(m.flight_time_s / 60).toFixed(1)} min`],
    ["sorties (batteries)", g.sorties ?? "-"]];
  const el = $("metrics");
  el.innerHTML = "";
  const t = document.createElement("table");
  t.id = "metrics-table";
  for (const [k, v] of rows) { const tr = t.insertRow(); cell(tr, k); cell(tr, String(v)); }
  el.append(t);
  if ((g.baselines || []).length) {
    const h = document.createElement("div"); h.textContent = "baselines (the same site, other planners):";
    const bt = document.createElement("table"); bt.id = "baselines";
    for (const b of g.baselines) {
      const tr = bt.insertRow(); tr.dataset.name = b.name;
      cell(tr, b.label); cell(tr, `${fmt(b.path_length_m)} m`);
      cell(tr, `certainty ${fmt(b.certainty, 3)}`);
      cell(tr, b.safe === false ? "not flyable" : "");
      if (b.unsafe_reason) tr.title = b.unsafe_reason;
    }
    el.append(h, bt);
  }
  const plan = S.plans.find((q) => q.name === g.name);
  if (plan && plan.report) {
    const img = document.createElement("img");
    img.src = `/site/plans/${g.name}/report.png`; img.style.maxWidth = "100%"; img.alt = "plan report";
    el.append(img);
  }
}

// ------------------------------------------------------------------ compare
async function toggleCompare(name, on) {
  S.compare = S.compare.filter((n) => n !== name);
  if (on) S.compare.push(name);
  if (S.compare.length > 2) S.compare = S.compare.slice(-2);
  for (const b of document.querySelectorAll("#plans .compare-box")) {
    b.checked = S.compare.includes(b.closest("tr").dataset.name);
  }
  for (const n of S.compare) if (!geometry.has(n)) await fetchPlan(n);
  drawCompare();
}

async function drawCompare() {
  const el = $("compare");
  if (S.compare.length !== 2) {
    map.compared = null; el.textContent = S.compare.length === 1 ? "tick a second plan to compare" : "";
    delete el.dataset.a; map.draw(); return;
  }
  const [a, b] = S.compare.map((n) => geometry.get(n));
  if (!a || !b) return;
  map.compared = [a, b];
  map.draw();
  const r = await api(`/api/compare?a=${encodeURIComponent(a.name)}&b=${encodeURIComponent(b.name)}`);
  if (r.error) { el.textContent = r.error; return; }
  el.textContent = `${r.text}  (solid: ${a.title}, dashed: ${b.title})`;
  el.dataset.a = a.name; el.dataset.b = b.name;
  el.dataset.deltas = JSON.stringify(r.deltas);
}
