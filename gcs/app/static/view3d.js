// The 3D view: meshcat's own viewer, fed by the app's bridge to the meshcat server
// (/view3d/ws), plus picking: a double-click casts a ray from the camera through the pixel and
// sends the first proxy point it passes within 0.5 m of (that point, in local ENU, the frame the app draws in)
// to the page, which treats it as a click on the target. The page and this view are on
// different origins (their own renderer processes), so they talk by postMessage only.
"use strict";
const viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
window.viewer = viewer;            // for the tests (and a console)
const token = new URLSearchParams(location.search).get("token");
viewer.connect(`ws://${location.host}/view3d/ws${token ? `?token=${encodeURIComponent(token)}` : ""}`);
const THREE = MeshCat.THREE;
const POINT_PICK_M = 0.5;

// Everything the app draws is under meshcat's "/meshcat" node, in ENU metres; three.js' world
// frame differs by meshcat's z-up rotation, so points go through that node's matrices.
function root() { return viewer.scene_tree.find(["meshcat"]).object; }

function ndc(clientX, clientY) {
  const b = viewer.renderer.domElement.getBoundingClientRect();
  return new THREE.Vector2(((clientX - b.left) / b.width) * 2 - 1,
                           -((clientY - b.top) / b.height) * 2 + 1);
}

// What can be picked: the clouds of the site itself (the proxy, the target, the plan's target
// surface), not the plan's overlay (photo positions, path, frusta, vehicle) in the air.
const PICKABLE = ["proxy", "target", "surface"];

// The ENU point under a pixel: the nearest point of a pickable cloud the ray passes within
// POINT_PICK_M of, else null.
function pick(clientX, clientY) {
  const rc = new THREE.Raycaster();
  rc.params.Points.threshold = POINT_PICK_M;
  rc.setFromCamera(ndc(clientX, clientY), viewer.camera);
  const nodes = PICKABLE.map((n) => viewer.scene_tree.find(["meshcat", n]).object)
    .filter((o) => o.visible);
  const hits = rc.intersectObjects(nodes, true).filter((h) => h.object.isPoints && h.object.visible);
  if (!hits.length) return null;
  // The proxy point itself, not where the ray passes it (up to 0.5 m off).
  const h = hits[0];
  const p = new THREE.Vector3().fromBufferAttribute(h.object.geometry.attributes.position, h.index);
  return root().worldToLocal(h.object.localToWorld(p)).toArray();
}

// For the tests: the client pixel (in this frame) where an ENU point is drawn.
window.gcsProject = (enu) => {
  const b = viewer.renderer.domElement.getBoundingClientRect();
  const v = root().localToWorld(new THREE.Vector3(...enu)).project(viewer.camera);
  return [b.left + (v.x + 1) / 2 * b.width, b.top + (1 - v.y) / 2 * b.height];
};

// On the pane, not the canvas: the orbit controls capture the pointer, so the click events
// land on the canvas' parent.
document.getElementById("meshcat-pane").addEventListener("dblclick", (e) => {
  const enu = pick(e.clientX, e.clientY);
  window.parent.postMessage({ type: "gcs-pick", enu }, "*");
});
