// technomap dashboard: the trade-studies section (list, submit, progress over grid points,
// requirements, plots). Self-contained; uses only app.js's api(), text(), bar(), when(), headers().
"use strict";
(() => {
  const S = (id) => document.getElementById(id);
  const DONE = ["done", "failed", "cancelled"];
  let studyTimer = null;
  let openStudy = null;

  async function listStudies() {
    if (new URLSearchParams(location.search).get("job")) { S("studies-view").hidden = true; return; }
    S("studies-view").hidden = false;
    try {
      const studies = await api("/studies?limit=50");
      S("studies").querySelector("tbody").replaceChildren(...studies.map((s) => {
        const tr = document.createElement("tr"); tr.dataset.study = s.id; tr.dataset.state = s.state;
        const a = text("a", s.id.slice(0, 8)); a.href = "#study-" + s.id;
        a.addEventListener("click", (ev) => { ev.preventDefault(); showStudy(s.id); });
        const td = document.createElement("td"); td.appendChild(a); tr.appendChild(td);
        tr.appendChild(text("td", s.name));
        const st = document.createElement("td"); st.appendChild(text("span", s.state, "state " + s.state)); tr.appendChild(st);
        const pr = document.createElement("td"); pr.appendChild(bar(s.progress)); tr.appendChild(pr);
        tr.appendChild(text("td", s.done_points + "/" + s.total_points));
        tr.appendChild(text("td", when(s.submitted_at)));
        return tr;
      }));
    } catch (e) { S("study-errors").replaceChildren(text("li", "studies: " + e.message)); }
  }

  function requirementsTable(req) {
    const box = document.createElement("div");
    for (const g of req.groups) {
      const head = Object.entries(g.labels).map(([k, v]) => k + "=" + v).join(", ") || "all points";
      box.appendChild(text("h4", head + (g.ceiling != null ? ": ceiling " + g.ceiling.toFixed(3) + " (noise-free)" : "")));
      for (const l of g.lift) box.appendChild(text("p", "above the ceiling; to lift it: " + l, "error"));
      const t = document.createElement("table");
      const hr = document.createElement("tr");
      for (const h of ["EIRP [" + req.eirp_unit + "]", "minimum nights [" + req.nights_unit + "]", "bound"]) hr.appendChild(text("th", h));
      t.appendChild(hr);
      for (const r of g.min_nights) {
        const tr = document.createElement("tr"); tr.dataset.bound = r.requirement.bound;
        tr.appendChild(text("td", r.eirp != null ? String(r.eirp) : ""));
        tr.appendChild(text("td", r.requirement.text));
        tr.appendChild(text("td", r.requirement.bound));
        t.appendChild(tr);
      }
      box.appendChild(t);
    }
    return box;
  }

  async function showStudy(id) {
    clearInterval(studyTimer); studyTimer = null; openStudy = id;
    S("study-detail").hidden = false; S("study-id").textContent = id;
    let s;
    try { s = await api("/studies/" + id); } catch (e) { S("study-summary").textContent = e.message; return; }
    S("study-state").textContent = s.state; S("study-state").className = "state " + s.state;
    S("study-bar").style.width = (100 * s.progress).toFixed(1) + "%";
    S("study-summary").textContent = s.name + ": " + s.done_points + "/" + s.total_points + " grid points" +
      (s.resumed_points ? " (" + s.resumed_points + " resumed from the store)" : "") +
      "; " + s.forward_products + " shared forward products" + (s.error ? "; error: " + s.error : "");
    S("study-cancel").hidden = DONE.includes(s.state);
    S("study-detail").dataset.state = s.state;
    if (s.done_points > 0) {
      try {
        const rep = await api("/studies/" + id + "/report?threshold=" + encodeURIComponent(S("study-threshold").value || "0.9"));
        S("study-requirements").replaceChildren(requirementsTable(rep.requirements));
      } catch (e) { S("study-requirements").replaceChildren(text("p", e.message, "error")); }
    }
    if (DONE.includes(s.state)) {
      const figs = [];
      for (const p of await api("/studies/" + id + "/products")) {
        const r = await fetch(p.url, { headers: headers() });
        if (!r.ok) continue;
        const fig = document.createElement("figure"); const img = document.createElement("img");
        img.alt = p.name; img.dataset.product = p.name;
        img.addEventListener("load", () => { img.dataset.loaded = "1"; });
        img.src = URL.createObjectURL(await r.blob());
        fig.appendChild(img); fig.appendChild(text("figcaption", p.name)); figs.push(fig);
      }
      S("study-images").replaceChildren(...figs);
    } else if (openStudy === id) {
      studyTimer = setTimeout(() => showStudy(id), 1500);
    }
  }

  S("study-cancel").addEventListener("click", async () => {
    try { await api("/studies/" + openStudy + "/cancel", { method: "POST" }); } catch (e) { S("study-summary").textContent = e.message; }
    showStudy(openStudy);
  });
  S("study-threshold").addEventListener("change", () => { if (openStudy) showStudy(openStudy); });

  S("study-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    S("study-errors").replaceChildren();
    try {  // YAML or JSON: the service reads both (mission/service/body.py)
      const s = await api("/studies", { method: "POST", headers: { "Content-Type": "application/yaml" }, body: S("study-spec").value });
      await listStudies(); showStudy(s.id);
    } catch (e) { S("study-errors").replaceChildren(...(e.lines || [e.message]).map((l) => text("li", l))); }
  });

  S("study-example").addEventListener("click", async () => {
    const observer = S("study-observer").value;
    try {
      S("study-spec").value = JSON.stringify(await api("/studies/example?observer=" + observer), null, 2);
      S("study-example-command").textContent = "technomap study example --observer " + observer + " --format json";
    } catch (e) { S("study-errors").replaceChildren(text("li", "example: " + e.message)); }
  });

  listStudies();
  setInterval(listStudies, 3000);
  if (location.hash.startsWith("#study-")) showStudy(location.hash.slice(7));  // a link to one study
})();
