// technomap dashboard: jobs list, submit form, job page. Talks only to the JSON API.
"use strict";
const $ = (id) => document.getElementById(id);
const TERMINAL = ["done", "failed", "cancelled"];
const params = new URLSearchParams(location.search);
let timer = null;

$("token").value = localStorage.getItem("technomap-token") || "";
$("token").addEventListener("change", () => { localStorage.setItem("technomap-token", $("token").value); route(); });

function headers(extra) {
  const h = Object.assign({}, extra || {});
  const t = $("token").value.trim();
  if (t) h["Authorization"] = "Bearer " + t;
  return h;
}

async function api(path, options) {
  const opts = Object.assign({}, options || {});
  opts.headers = headers(opts.headers);
  const r = await fetch(path, opts);
  const body = (r.headers.get("content-type") || "").includes("json") ? await r.json() : null;
  if (!r.ok) {
    const d = body && body.detail;
    const lines = Array.isArray(d) ? d.map((x) => (typeof x === "string" ? x : (x.loc || []).join(".") + ": " + x.msg)) : [String(d || r.statusText)];
    const err = new Error(lines.join("\n")); err.lines = lines; err.status = r.status; throw err;
  }
  return body;
}

function text(tag, value, cls) { const e = document.createElement(tag); e.textContent = value; if (cls) e.className = cls; return e; }
function when(t) { return t ? new Date(t * 1000).toLocaleString() : ""; }
function bar(frac) { const o = text("div", "", "progress"); const i = document.createElement("div"); i.style.width = (100 * frac).toFixed(1) + "%"; o.appendChild(i); return o; }

async function showList() {
  $("list-view").hidden = false; $("job-view").hidden = true;
  try {
    const jobs = await api("/jobs?limit=50");
    const tbody = $("jobs").querySelector("tbody");
    tbody.replaceChildren(...jobs.map((j) => {
      const tr = document.createElement("tr"); tr.dataset.job = j.id; tr.dataset.state = j.state;
      const a = text("a", j.id.slice(0, 8)); a.href = "?job=" + j.id;
      const td = document.createElement("td"); td.appendChild(a); tr.appendChild(td);
      tr.appendChild(text("td", j.name));
      const st = document.createElement("td"); st.appendChild(text("span", j.state, "state " + j.state)); tr.appendChild(st);
      const pr = document.createElement("td"); pr.appendChild(bar(j.progress)); tr.appendChild(pr);
      tr.appendChild(text("td", j.done_blocks + "/" + j.total_blocks));
      tr.appendChild(text("td", when(j.submitted_at)));
      tr.appendChild(text("td", j.seconds != null ? j.seconds.toFixed(1) + " s" : ""));
      return tr;
    }));
  } catch (e) { $("submit-errors").replaceChildren(text("li", "jobs: " + e.message)); }
}

async function loadExample() {
  if ($("spec").value.trim()) return;
  try { $("spec").value = JSON.stringify(await api("/campaigns/example?observer=distant"), null, 2); }
  catch (e) { $("submit-errors").replaceChildren(text("li", "example: " + e.message)); }
}

$("submit-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  $("submit-errors").replaceChildren();
  let spec;
  try { spec = JSON.parse($("spec").value); }
  catch (e) { $("submit-errors").replaceChildren(text("li", "<root>: not valid JSON: " + e.message)); return; }
  try {
    const job = await api("/campaigns?priority=" + encodeURIComponent($("priority").value || "0"), {
      method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(spec) });
    history.pushState({}, "", "?job=" + job.id);
    route();
  } catch (e) { $("submit-errors").replaceChildren(...(e.lines || [e.message]).map((l) => text("li", l))); }
});

async function showImage(p, fig) {
  const r = await fetch(p.url, { headers: headers() });
  if (!r.ok) return;
  const img = document.createElement("img");
  img.alt = p.name; img.dataset.product = p.name;
  img.addEventListener("load", () => { img.dataset.loaded = "1"; });
  img.src = URL.createObjectURL(await r.blob());
  fig.prepend(img);
}

async function showProducts(id) {
  const products = await api("/jobs/" + id + "/products");
  $("products").replaceChildren(...products.map((p) => {
    const li = document.createElement("li");
    const a = text("a", p.name); a.href = p.url; a.dataset.product = p.name;
    a.addEventListener("click", async (ev) => {  // downloads carry the token header
      ev.preventDefault();
      const r = await fetch(p.url, { headers: headers() });
      const link = document.createElement("a"); link.href = URL.createObjectURL(await r.blob()); link.download = p.name; link.click();
    });
    li.appendChild(a); li.appendChild(text("span", " (" + p.kind + ")"));
    return li;
  }));
  const figs = [];
  for (const p of products.filter((q) => q.kind === "png")) {
    const fig = document.createElement("figure"); fig.appendChild(text("figcaption", p.name)); figs.push([p, fig]);
  }
  $("images").replaceChildren(...figs.map((x) => x[1]));
  await Promise.all(figs.map(([p, fig]) => showImage(p, fig)));
  document.body.dataset.products = String(products.length);
}

async function showJob(id) {
  $("list-view").hidden = true; $("job-view").hidden = false;
  $("job-id").textContent = id;
  let job;
  try { job = await api("/jobs/" + id); }
  catch (e) { $("job-error").hidden = false; $("job-error").textContent = e.message; return; }
  $("job-state").textContent = job.state + (job.phase ? " (" + job.phase + ")" : "");
  $("job-state").className = "state " + job.state;
  document.body.dataset.jobState = job.state;
  $("job-bar").style.width = (100 * job.progress).toFixed(1) + "%";
  $("job-summary").textContent = job.name + ": " + job.done_blocks + "/" + job.total_blocks + " blocks" +
    (job.resumed_blocks ? " (" + job.resumed_blocks + " resumed from the store)" : "") +
    "; submitted " + when(job.submitted_at) + (job.seconds != null ? "; ran " + job.seconds.toFixed(1) + " s" : "");
  $("job-error").hidden = !job.error; $("job-error").textContent = job.error || "";
  $("cancel").hidden = TERMINAL.includes(job.state);
  if (TERMINAL.includes(job.state)) {
    clearInterval(timer); timer = null;
    await showProducts(id);
  }
}

$("cancel").addEventListener("click", async () => {
  const id = new URLSearchParams(location.search).get("job");
  try { await api("/jobs/" + id + "/cancel", { method: "POST" }); } catch (e) { $("job-error").hidden = false; $("job-error").textContent = e.message; }
  showJob(id);
});

async function route() {
  clearInterval(timer); timer = null;
  const id = new URLSearchParams(location.search).get("job");
  if (id) {
    await showJob(id);
    if (document.body.dataset.jobState && !TERMINAL.includes(document.body.dataset.jobState)) timer = setInterval(() => showJob(id), 1000);
  } else {
    await loadExample();
    await showList();
    timer = setInterval(showList, 2000);
  }
}

window.addEventListener("popstate", route);
route().then(() => {
  // ?autosubmit=1 submits the prefilled form once (used by the headless-browser test)
  if (params.get("autosubmit") === "1" && !params.get("job")) $("submit-form").requestSubmit($("submit"));
});
