// The jobs page: recent jobs, followed live over SSE.
// A file, not an inline script: the pages' Content-Security-Policy runs only /static scripts.
"use strict";
const tbody = document.querySelector("#jobs tbody"), msg = document.getElementById("msg"), streams = new Map();
const FINAL = new Set(["succeeded", "failed", "cancelled"]);
let viewer = null;
function row(j) {
  const tr = el("tr", { id: `job-${j.id}`, "data-state": j.state },
    el("td", {}, j.kind, el("div", { class: "muted" }, j.id)),
    el("td", { class: `state state-${j.state}` }, j.state),
    el("td", {}, el("progress", { max: "1", value: String(j.progress || 0) }), " ", el("span", { class: "pct" }, `${Math.round(100 * (j.progress || 0))} %`)),
    el("td", { class: "stage" }, [j.stage, j.message].filter(Boolean).join(": ") || (j.error ? j.error.split("\n")[0] : "")),
    el("td", {}, fmtTime(j.created_at)),
    el("td", {}, j.part_id ? el("a", { href: `/part?id=${encodeURIComponent(j.part_id)}` }, "part") : ""),
    el("td", {}, viewer ? el("a", { href: viewer, target: "_blank" }, "3D") : ""));
  return tr;
}
function apply(id, ev) {
  const tr = document.getElementById(`job-${id}`); if (!tr) return;
  if (ev.progress !== undefined && ev.progress !== null) {
    tr.querySelector("progress").value = ev.progress; tr.querySelector(".pct").textContent = `${Math.round(100 * ev.progress)} %`;
  }
  if (ev.stage || ev.message) tr.querySelector(".stage").textContent = [ev.stage, ev.message].filter(Boolean).join(": ");
  if (ev.state) { const s = tr.querySelector(".state"); s.textContent = ev.state; s.className = `state state-${ev.state}`; tr.dataset.state = ev.state; }
}
function follow(id) {
  if (streams.has(id)) return;
  const es = new EventSource(`${API}/jobs/${id}/events`);
  streams.set(id, es);
  for (const t of ["state", "progress"]) es.addEventListener(t, m => {
    const ev = JSON.parse(m.data); apply(id, ev);
    if (ev.type === "state" && FINAL.has(ev.state)) { es.close(); streams.delete(id); }
  });
  es.onerror = () => { es.close(); streams.delete(id); };
}
async function load() {
  try {
    const res = await api("/jobs", { limit: 50 });
    const known = new Set([...tbody.children].map(tr => tr.id));
    for (const j of res.data.slice().reverse()) {
      if (!known.has(`job-${j.id}`)) tbody.prepend(row(j));
      if (!FINAL.has(j.state)) follow(j.id);
    }
    msg.textContent = `${res.count} job${res.count === 1 ? "" : "s"}; live updates over SSE`;
  } catch (e) { msg.textContent = e.message; msg.className = "error"; }
}
(async () => { viewer = await viewerUrl(); setupHeader("jobs"); await load(); setInterval(load, 3000); })();
