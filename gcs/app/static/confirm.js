// In-page confirmation for what cannot be undone (Fly, RTL, Land, an unchecked survey): a bar
// over the flight controls with a button held for HOLD_MS (mouse, touch, or Enter / Space on
// the keyboard). It blocks nothing: telemetry, the map and the other buttons go on while it is
// open (the browser's confirm() stopped the page's JavaScript, telemetry included). Escape or
// Cancel closes it; a second request replaces the first (which resolves false).
import { $ } from "./common.js";

export const HOLD_MS = 1000;
let pending = null;          // {resolve, timer, t0}

function close(result) {
  const p = pending;
  if (!p) return;
  pending = null;
  clearTimeout(p.timer);
  cancelAnimationFrame(p.raf);
  $("confirm").hidden = true;
  $("confirm-fill").style.width = "0";
  p.resolve(result);
}

export function askConfirm(text) {
  close(false);
  $("confirm-text").textContent = text;
  $("confirm").hidden = false;
  $("confirm-hold").focus({ preventScroll: true });
  return new Promise((resolve) => { pending = { resolve, timer: null, raf: 0, t0: 0 }; });
}

export function confirmOpen() { return pending !== null; }
export function cancelConfirm() { close(false); }

function start(e) {
  if (!pending || pending.timer) return;
  if (e) e.preventDefault();
  pending.t0 = performance.now();
  pending.timer = setTimeout(() => close(true), HOLD_MS);
  const tick = () => {
    if (!pending || !pending.timer) return;
    const f = Math.min(1, (performance.now() - pending.t0) / HOLD_MS);
    $("confirm-fill").style.width = `${100 * f}%`;
    pending.raf = requestAnimationFrame(tick);
  };
  tick();
}

function stop() {
  if (!pending || !pending.timer) return;
  clearTimeout(pending.timer); cancelAnimationFrame(pending.raf);
  pending.timer = null;
  $("confirm-fill").style.width = "0";
}

const hold = $("confirm-hold");
hold.addEventListener("pointerdown", (e) => { hold.setPointerCapture?.(e.pointerId); start(e); });
hold.addEventListener("pointerup", stop);
hold.addEventListener("pointercancel", stop);
hold.addEventListener("lostpointercapture", stop);
hold.addEventListener("keydown", (e) => {
  if (e.key === "Enter" || e.key === " ") { e.preventDefault(); if (!e.repeat) start(); }
});
hold.addEventListener("keyup", (e) => { if (e.key === "Enter" || e.key === " ") stop(); });
hold.addEventListener("click", (e) => e.preventDefault());     // a click is not a hold
$("confirm-cancel").addEventListener("click", () => close(false));
