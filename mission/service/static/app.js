// technomap dashboard: jobs list, submit form, job page. Talks only to the JSON API.
"use strict";
const $ = (id) => document.getElementById(id);
const TERMINAL = ["done", "failed", "cancelled"];
// the job record's phases in order, and the share of the bar each one fills
const PHASES = ["queued", "starting", "blocks", "stack", "products", "done"];
const WEIGHT = { blocks: 0.7, stack: 0.1, products: 0.2 };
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
    $("no-jobs").hidden = jobs.length > 0; $("jobs").hidden = jobs.length === 0;
    document.body.dataset.jobs = String(jobs.length);
    const tbody = $("jobs").querySelector("tbody");
    tbody.replaceChildren(...jobs.map((j) => {
      const tr = document.createElement("tr"); tr.dataset.job = j.id; tr.dataset.state = j.state;
      const a = text("a", j.id.slice(0, 8)); a.href = "?job=" + j.id;
      const td = document.createElement("td"); td.appendChild(a); tr.appendChild(td);
      tr.appendChild(text("td", j.name));
      const st = document.createElement("td"); st.appendChild(text("span", j.state, "state " + j.state)); tr.appendChild(st);
      const pr = document.createElement("td"); pr.appendChild(bar(overall(j))); tr.appendChild(pr);
      tr.appendChild(text("td", j.done_blocks + "/" + j.total_blocks));
      tr.appendChild(text("td", when(j.submitted_at)));
      tr.appendChild(text("td", j.seconds != null ? j.seconds.toFixed(1) + " s" : ""));
      return tr;
    }));
  } catch (e) { $("submit-errors").replaceChildren(text("li", "jobs: " + e.message)); }
}

async function loadExample(force) {
  if (!force && $("spec").value.trim()) return;
  const observer = $("example").value, yaml = $("syntax").value === "yaml";
  try {
    if (yaml) {
      const r = await fetch("/campaigns/example.yaml?observer=" + observer, { headers: headers() });
      if (!r.ok) throw new Error(r.status + " " + r.statusText);
      $("spec").value = await r.text();
    } else {
      $("spec").value = JSON.stringify(await api("/campaigns/example?observer=" + observer), null, 2);
    }
    $("spec").textContent = $("spec").value;  // the default text too, so a saved page shows it
    $("spec").dataset.example = observer;
    $("example-command").textContent = "technomap campaign example --observer " + observer + (yaml ? "" : " --format json");
  } catch (e) { $("submit-errors").replaceChildren(text("li", "example: " + e.message)); }
}
$("load-example").addEventListener("click", () => loadExample(true));
$("example").addEventListener("change", () => loadExample(true));
$("syntax").addEventListener("change", () => loadExample(true));

function showErrors(e) { $("submit-errors").replaceChildren(...(e.lines || [e.message]).map((l) => text("li", l))); }

// YAML or JSON text -> the server's check (the same as a submission, nothing queued)
async function validateText() {
  return api("/campaigns/validate", { method: "POST", headers: { "Content-Type": "application/yaml" }, body: $("spec").value });
}

$("validate").addEventListener("click", async () => {
  $("submit-errors").replaceChildren(); $("validate-result").hidden = true;
  try {
    const v = await validateText();
    $("validate-result").textContent = "valid: " + v.name + ", " + v.blocks + " blocks, " + v.pixels.toLocaleString() +
      " pixels (spec hash " + v.spec_hash.slice(0, 12) + "); nothing was queued";
    $("validate-result").hidden = false; document.body.dataset.validated = "valid";
  } catch (e) { showErrors(e); document.body.dataset.validated = "invalid"; }
});

$("submit-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  $("submit-errors").replaceChildren(); $("validate-result").hidden = true;
  let spec;
  try { spec = JSON.parse($("spec").value); }
  catch (_) {  // not JSON: YAML, converted (and checked) by the server
    try { spec = (await validateText()).spec; } catch (e) { showErrors(e); return; }
  }
  try {
    const job = await api("/campaigns?priority=" + encodeURIComponent($("priority").value || "0"), {
      method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(spec) });
    history.pushState({}, "", "?job=" + job.id);
    route();
  } catch (e) { showErrors(e); }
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

// where a job is (or stopped): a finished job's record has no phase; a cancelled or failed one says where
function stoppedAt(job) {
  if (job.state === "done") return "done";
  const m = /during its (\w+) phase/.exec(job.error || "");
  if (m && PHASES.includes(m[1])) return m[1];
  if (job.state === "queued" || (job.state === "cancelled" && !job.started_at)) return "queued";
  return PHASES.includes(job.phase) ? job.phase : (job.phase === "cancelling" ? "products" : "blocks");
}

function overall(job) {  // phase-weighted: blocks by count, then stack, then products
  const at = stoppedAt(job);
  if (at === "done") return 1;
  let f = 0;
  for (const p of ["blocks", "stack", "products"]) {
    if (p === at) return f + (p === "blocks" ? WEIGHT.blocks * job.progress : 0);
    f += WEIGHT[p];
  }
  return 0;
}

function showPhases(job) {
  const at = stoppedAt(job), k = PHASES.indexOf(at), ended = TERMINAL.includes(job.state);
  $("job-phases").replaceChildren(...PHASES.map((p, i) => {
    let label = p === "products" ? "products (map, plots)" : p;
    if (p === "blocks") label += " " + job.done_blocks + "/" + job.total_blocks;
    const li = text("li", label);
    li.dataset.phase = p;
    li.className = i < k || at === "done" ? "done" : i === k ? (ended ? "stopped" : "active") : "pending";
    return li;
  }));
  const frac = overall(job);
  $("job-bar").style.width = (100 * frac).toFixed(1) + "%";
  $("job-bar").className = job.state;
  document.body.dataset.progress = frac.toFixed(3);
  document.body.dataset.phase = at;
}

function mapText(m) {
  if (!m) return "no map yet";
  let s = m.method + " inversion, lmax " + m.lmax + ": " + m.n_constrained + " of " + m.n_modes + " modes constrained";
  if (m.null_space) s += "; null space: " + m.null_space;
  if (m.truth_mode_correlation != null)
    s += "; correlation with the catalogue truth " + m.truth_mode_correlation.toFixed(3) + " (modes), " +
      m.truth_map_correlation.toFixed(3) + " (map)";
  if (m.truth_full_map_correlation != null)
    s += ", " + m.truth_full_map_correlation.toFixed(3) + " (full map, every mode)";
  if (m.unseen_longitude_fraction != null)
    s += "; sub-observer longitudes never seen: " + (100 * m.unseen_longitude_fraction).toFixed(0) + "%" +
      (m.unseen_longitudes_deg && m.unseen_longitudes_deg !== "none" ? " (" + m.unseen_longitudes_deg + " deg)" : "");
  return s;
}

async function showDetails(id) {
  try {
    const d = await api("/jobs/" + id + "/details");
    $("job-store").textContent = d.store;
    $("map-summary").textContent = mapText(d.map);
    $("map-summary").dataset.ready = d.map ? "1" : "0";
    const spec = JSON.stringify(d.spec, null, 2);
    if ($("job-spec").textContent !== spec) $("job-spec").textContent = spec;
  } catch (e) { $("job-error").hidden = false; $("job-error").textContent = "details: " + e.message; }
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
  showPhases(job);
  const running = job.state === "running" && job.started_at ? "; running " + (Date.now() / 1000 - job.started_at).toFixed(0) + " s" : "";
  $("job-summary").textContent = job.name + ": " + job.done_blocks + "/" + job.total_blocks + " blocks" +
    (job.resumed_blocks ? " (" + job.resumed_blocks + " resumed from the store)" : "") +
    "; submitted " + when(job.submitted_at) + running + (job.seconds != null ? "; ran " + job.seconds.toFixed(1) + " s" : "");
  $("job-error").hidden = !job.error; $("job-error").textContent = job.error || "";
  $("cancel").hidden = TERMINAL.includes(job.state);
  const cut = job.state !== "done" && TERMINAL.includes(job.state);
  $("products-note").hidden = !cut;
  $("products-note").textContent = cut ? "This job was " + job.state + " (" + (job.error || "no reason recorded") +
    "): the products below were written before it stopped and may be incomplete." : "";
  await showDetails(id);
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

async function showDaskLink() {  // /health names the dashboard only to holders of the token
  try {
    const h = await api("/health");
    const link = h.dask && h.dask.dashboard;
    $("dask-link").hidden = !link;
    if (link) $("dask-link").href = link;
  } catch (_) { $("dask-link").hidden = true; }
}

async function route() {
  clearInterval(timer); timer = null;
  showDaskLink();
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
// ?example=ground|moon|distant&syntax=yaml|json preselect the example; ?autovalidate=1 and
// ?autosubmit=1 press "Validate only" / "Submit" once (used by the headless-browser test)
if (["distant", "ground", "network", "moon"].includes(params.get("example"))) $("example").value = params.get("example");
if (["json", "yaml"].includes(params.get("syntax"))) $("syntax").value = params.get("syntax");
route().then(() => {
  if (params.get("job")) return;
  if (params.get("autovalidate") === "1") $("validate").click();
  else if (params.get("autosubmit") === "1") $("submit-form").requestSubmit($("submit"));
});
