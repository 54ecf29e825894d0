// The parts page: search by name or QR payload, open a part's history.
// A file, not an inline script: the pages' Content-Security-Policy runs only /static scripts.
"use strict";
const tbody = document.querySelector("#parts tbody"), msg = document.getElementById("msg"), q = document.getElementById("q");
async function load() {
  msg.textContent = "Loading…"; msg.className = "muted";
  try {
    const res = await api("/parts", { q: q.value.trim() });
    tbody.replaceChildren(...res.data.map(p => el("tr", { "data-part": p.id },
      el("td", {}, el("a", { href: `/part?id=${encodeURIComponent(p.id)}` }, p.name)),
      el("td", {}, p.markers.map(m => el("span", { class: "chip" }, m.payload))),
      el("td", {}, fmtTime(p.created_at)),
      el("td", {}, el("a", { href: `/part?id=${encodeURIComponent(p.id)}` }, "history →")))));
    msg.textContent = `${res.count} part${res.count === 1 ? "" : "s"}`;
  } catch (e) { msg.textContent = e.message; msg.className = "error"; }
}
document.getElementById("search").addEventListener("submit", ev => { ev.preventDefault(); load(); });
document.getElementById("byqr").addEventListener("click", async () => {
  try {
    const p = await api("/parts/by-qr", { payload: q.value.trim() });
    location.href = `/part?id=${encodeURIComponent(p.id)}`;
  } catch (e) { msg.textContent = e.message; msg.className = "error"; }
});
const initial = new URLSearchParams(location.search).get("q"); if (initial) q.value = initial;
setupHeader("parts"); load();
