// Shared helpers of the static pages: REST calls, formatting, the viewer link.
"use strict";
const API = "/api/v1";

async function api(path, params) {
  const url = new URL(API + path, location.origin);
  for (const [k, v] of Object.entries(params || {})) if (v !== undefined && v !== "") url.searchParams.set(k, v);
  const r = await fetch(url);
  if (r.status === 401) { toLogin(); throw new Error("log in to see this page"); }
  const body = await r.json().catch(() => ({}));
  if (!r.ok) throw new Error(body.detail || `${r.status} ${r.statusText}`);
  return body;
}

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (k === "class") e.className = v; else if (k.startsWith("on")) e.addEventListener(k.slice(2), v); else e.setAttribute(k, v);
  }
  for (const c of children.flat()) if (c !== null && c !== undefined) e.append(c instanceof Node ? c : String(c));
  return e;
}

function fmtTime(iso) {
  if (!iso) return "";
  const d = new Date(iso.endsWith("Z") || iso.includes("+") ? iso : iso + "Z");
  return d.toLocaleString(undefined, { dateStyle: "medium", timeStyle: "medium" });
}

// The login page, coming back here afterwards.
function toLogin() {
  location.assign(`/login?next=${encodeURIComponent(location.pathname + location.search)}`);
}

async function viewerUrl() {
  try {
    const cfg = await (await fetch("/ui/config.json")).json();
    return new URL(cfg.viewer, location.origin).href;
  } catch (e) { return null; }
}

async function setupHeader(active) {
  const url = await viewerUrl();
  const nav = document.querySelector("header");
  nav.querySelectorAll("a[data-page]").forEach(a => a.classList.toggle("active", a.dataset.page === active));
  const v = nav.querySelector("a[data-viewer]");
  if (v && url) v.href = url;
}
