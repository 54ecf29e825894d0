// A part's history page: sessions, captures, plans, scans, C-scans, twins.
// A file, not an inline script: the pages' Content-Security-Policy runs only /static scripts.
"use strict";
const qs = new URLSearchParams(location.search), list = document.getElementById("history"), msg = document.getElementById("msg");
const art = d => `${API}/artifacts/${d}`;
let viewer = null;
function entry(e) {
  const d = e.detail || {}, extra = [];
  if (e.kind === "cscan" && d.image_digest) extra.push(el("a", { href: art(d.image_digest), target: "_blank" }, el("img", { src: art(d.image_digest), alt: "C-scan thumbnail", class: "thumb" })));
  if (e.kind === "capture" && d.rgb_digest) extra.push(el("a", { href: art(d.rgb_digest), target: "_blank" }, el("img", { src: art(d.rgb_digest), alt: "capture image", class: "thumb" })));
  if (e.kind === "twin") for (const [k, label] of [["ply_digest", "PLY"], ["glb_digest", "GLB"]]) if (d[k]) extra.push(el("a", { class: "chip", href: art(d[k]) }, label));
  if (e.kind === "twin" && viewer) extra.push(el("a", { class: "chip", href: viewer, target: "_blank", "data-open3d": e.id,
    title: "On the 3D page: 5 · Twin → Earlier twins → Part's twins, then Open twin" }, "Open in 3D ↗"));
  if (e.kind === "plan" && d.path_length_m) extra.push(el("span", { class: "chip" }, `${(d.path_length_m).toFixed(2)} m path`));
  if (e.kind === "scan" && d.state) extra.push(el("span", { class: `chip state-${d.state}` }, d.state));
  if (e.kind === "scan" || e.kind === "session") extra.push(el("a", { class: "chip", href: `${API}/${e.kind}s/${e.id}/report.html`, target: "_blank", "data-report": e.id }, "Report ↗"));
  return el("li", { class: `k-${e.kind}`, "data-kind": e.kind },
    el("time", { datetime: e.at }, fmtTime(e.at)),
    el("div", {}, el("strong", {}, e.kind), " · ", e.title, el("div", { class: "muted" }, `id ${e.id}`), el("div", {}, extra)));
}
async function load() {
  try {
    const res = qs.get("id") ? await api(`/parts/${encodeURIComponent(qs.get("id"))}/history`)
                             : await api("/parts/by-qr/history", { payload: qs.get("qr") || "" });
    document.getElementById("title").textContent = res.part.name;
    document.title = `hullscan · ${res.part.name}`;
    document.getElementById("markers").replaceChildren("QR: ", ...res.part.markers.map(m => el("span", { class: "chip" }, m.payload)));
    document.getElementById("count").textContent = `(${res.count} entries, oldest first)`;
    list.replaceChildren(...res.data.map(entry));
    if (!res.count) msg.textContent = "Nothing recorded for this part yet.";
  } catch (e) { msg.textContent = e.message; msg.className = "error"; }
}
setupHeader("parts"); viewerUrl().then(u => { viewer = u; load(); });
