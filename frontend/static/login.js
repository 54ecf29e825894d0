// The login page: exchanges a token for the session cookie, then goes back.
// A file, not an inline script: the pages' Content-Security-Policy runs only /static scripts.
"use strict";
const msg = document.getElementById("msg");
// Only a path on this site: never an address elsewhere.
function nextPath() {
  const n = new URLSearchParams(location.search).get("next") || "/";
  return n.startsWith("/") && !n.startsWith("//") && !n.startsWith("/\\") ? n : "/";
}
document.getElementById("login").addEventListener("submit", async ev => {
  ev.preventDefault();
  const r = await fetch("/api/v1/auth/login", {
    method: "POST", headers: { "Content-Type": "application/json" },
    body: JSON.stringify({ token: document.getElementById("token").value }),
  });
  const body = await r.json().catch(() => ({}));
  if (r.ok) { location.assign(nextPath()); return; }
  msg.textContent = body.detail || `${r.status} ${r.statusText}`; msg.className = "error";
});
