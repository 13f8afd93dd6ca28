// demcal's web page: plain JavaScript, no build step, charts drawn as SVG.
"use strict";

const COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"];
// The job statuses that are final, as the API names them (GET /parameters), read before the first view.
let FINISHED = [];
let currentEvents = null;

// ---------------------------------------------------------------- API access
function apiKey() { return localStorage.getItem("demcal_api_key") || ""; }
function setApiKey(key) {
  localStorage.setItem("demcal_api_key", key);
  // EventSource and plain links cannot send headers: the API also reads this cookie.
  document.cookie = `demcal_api_key=${encodeURIComponent(key)}; path=/; SameSite=Strict`;
}
async function api(path, options = {}) {
  const response = await fetch(path, { ...options, headers: { "X-API-Key": apiKey(), ...(options.headers || {}) } });
  const body = response.headers.get("content-type")?.includes("json") ? await response.json() : await response.text();
  if (!response.ok) throw Object.assign(new Error(describeError(body)), { status: response.status });
  return body;
}
function describeError(body) {
  const detail = body && body.detail;
  if (Array.isArray(detail)) return detail.map(d => `${d.loc.join(".")}: ${d.msg}`).join("\n");
  return typeof detail === "string" ? detail : JSON.stringify(body);
}

// ---------------------------------------------------------------- SVG charts
function escapeXml(text) {
  return String(text).replace(/[&<>"']/g, c => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}
function lineChart(container, series, { xlabel, ylabel, logY = false, width = 420, height = 300 }) {
  const margin = { left: 62, right: 12, top: 12, bottom: 44 };
  // A band series ({band: true, x, lo, hi}) is drawn as a filled range under the lines.
  const points = series.flatMap(s => (s.band ? s.x.flatMap((x, i) => [[x, s.lo[i]], [x, s.hi[i]]]) : s.x.map((x, i) => [x, s.y[i]]))).filter(([x, y]) => isFinite(x) && isFinite(y) && (!logY || y > 0));
  const svg = [`<svg xmlns="http://www.w3.org/2000/svg" width="${width}" height="${height}" role="img" aria-label="${ylabel} against ${xlabel}">`];
  if (points.length) {
    const ty = v => (logY ? Math.log10(v) : v);
    let [x0, x1] = [Math.min(...points.map(p => p[0])), Math.max(...points.map(p => p[0]))];
    let [y0, y1] = [Math.min(...points.map(p => ty(p[1]))), Math.max(...points.map(p => ty(p[1])))];
    if (x1 === x0) x1 = x0 + 1;
    if (y1 === y0) { y0 -= 0.5; y1 += 0.5; }
    const sx = x => margin.left + (x - x0) / (x1 - x0) * (width - margin.left - margin.right);
    const sy = y => height - margin.bottom - (ty(y) - y0) / (y1 - y0) * (height - margin.top - margin.bottom);
    for (let k = 0; k <= 4; k++) {
      const xv = x0 + k * (x1 - x0) / 4, yv = y0 + k * (y1 - y0) / 4;
      const ylab = logY ? (10 ** yv).toExponential(1) : yv.toPrecision(3);
      svg.push(`<text x="${sx(xv)}" y="${height - margin.bottom + 14}" font-size="10" text-anchor="middle">${xv.toPrecision(3)}</text>`);
      svg.push(`<text x="${margin.left - 4}" y="${sy(logY ? 10 ** yv : yv) + 3}" font-size="10" text-anchor="end">${ylab}</text>`);
    }
    series.filter(s => s.band).forEach(s => {
      const upper = s.x.map((x, i) => `${i ? "L" : "M"}${sx(x).toFixed(1)},${sy(s.hi[i]).toFixed(1)}`).join("");
      const lower = s.x.map((x, i) => `L${sx(x).toFixed(1)},${sy(s.lo[i]).toFixed(1)}`).reverse().join("");
      svg.push(`<path class="band" d="${upper}${lower}Z" fill="${s.colour}" fill-opacity="0.18" stroke="none"/>`);
    });
    series.filter(s => !s.band).forEach((s, n) => {
      const path = s.x.map((x, i) => [x, s.y[i]]).filter(([x, y]) => isFinite(x) && isFinite(y) && (!logY || y > 0))
        .map(([x, y], i) => `${i ? "L" : "M"}${sx(x).toFixed(1)},${sy(y).toFixed(1)}`).join("");
      const colour = s.colour || COLOURS[n % COLOURS.length];
      svg.push(`<path d="${path}" fill="none" stroke="${colour}" stroke-width="1.6"${s.dashed ? ' stroke-dasharray="5,3"' : ""}/>`);
      svg.push(`<text x="${width - margin.right - 4}" y="${margin.top + 12 + 12 * n}" font-size="10" text-anchor="end" fill="${colour}">${escapeXml(s.label)}</text>`);
    });
  }
  svg.push(`<text x="${(width + margin.left) / 2}" y="${height - 8}" font-size="11" text-anchor="middle">${xlabel}</text>`);
  svg.push(`<text transform="translate(14,${(height - margin.bottom) / 2}) rotate(-90)" font-size="11" text-anchor="middle">${ylabel}</text>`);
  container.innerHTML = svg.join("") + "</svg>";
}
function replicateBand(mean, replicates, pick, scale) {
  // The range of the replicate packings' curves, on the mean curve's strains.
  const at = (curve, x) => {
    const xs = curve.axial_strain, ys = curve[pick];
    if (x <= xs[0]) return ys[0];
    for (let i = 1; i < xs.length; i++) if (x <= xs[i]) return ys[i - 1] + (ys[i] - ys[i - 1]) * (x - xs[i - 1]) / (xs[i] - xs[i - 1]);
    return ys[ys.length - 1];
  };
  const values = mean.axial_strain.map(x => replicates.map(r => scale * at(r, x)));
  return { x: mean.axial_strain.map(v => 100 * v), lo: values.map(v => Math.min(...v)), hi: values.map(v => Math.max(...v)) };
}
function curveCharts(stressEl, volumeEl, tests) {
  // A test without εv (σd–εa only) has no volumetric curve to draw.
  const series = (pick, scale) => tests.flatMap((t, n) => t.curves.filter(c => c.data[pick]).flatMap(c => [
    ...(c.replicates && c.replicates.length ? [{ band: true, colour: COLOURS[n % COLOURS.length], ...replicateBand(c.data, c.replicates, pick, scale) }] : []),
    { x: c.data.axial_strain.map(v => 100 * v), y: c.data[pick].map(v => scale * v),
      label: `${t.sigma3 === 0 ? "UCS" : `σ3 ${t.sigma3} MPa`} ${c.kind}`, colour: COLOURS[n % COLOURS.length], dashed: c.kind === "DEM" }]));
  lineChart(stressEl, series("deviatoric_stress_mpa", 1), { xlabel: "axial strain εa (%)", ylabel: "σ1 − σ3 (MPa)" });
  lineChart(volumeEl, series("volumetric_strain", 100), { xlabel: "axial strain εa (%)", ylabel: "εv (%, compaction +)" });
}

// ---------------------------------------------------------------- views
function show(templateId) {
  const view = document.getElementById("view");
  view.replaceChildren(document.getElementById(templateId).content.cloneNode(true));
  return view;
}
function cell(row, text) { const td = row.insertCell(); td.textContent = text; return td; }
const fmt = v => (v === null || v === undefined ? "—" : typeof v === "number" ? v.toPrecision(4) : String(v));

async function listView() {
  const view = show("tpl-list");
  const body = view.querySelector("#calibrations tbody");
  try {
    const page = await api("/calibrations?page_size=100");
    for (const c of page.items) {
      const row = body.insertRow();
      row.insertCell().innerHTML = `<a href="#/calibrations/${c.id}">${c.id}</a>`;
      cell(row, c.name || ""); cell(row, c.status).className = `status-${c.status}`;
      cell(row, `${c.evaluations_done} / ${c.max_evaluations}`); cell(row, fmt(c.best_r2)); cell(row, c.created_at);
    }
  } catch (error) { body.insertRow().insertCell().textContent = error.message; }
}

async function newView() {
  const view = show("tpl-new");
  const meta = await fetch("/parameters").then(r => r.json());
  // The methods the API knows (its registry), the default first as the page lists it.
  const methods = view.querySelector("select[name=method]");
  for (const [name, method] of Object.entries(meta.optimizer_methods))
    if (![...methods.options].some(o => o.value === name)) methods.add(new Option(name.toUpperCase(), name));
  for (const option of methods.options) option.title = meta.optimizer_methods[option.value]?.summary || "";
  const table = view.querySelector("#parameters tbody");
  for (const p of meta.parameters) {
    const row = table.insertRow();
    const free = ["em_gpa", "phi_b_deg", "t_mpa"].includes(p.name);
    row.insertCell().innerHTML = `<input type="checkbox" name="free-${p.name}" ${free ? "checked" : ""}>`;
    cell(row, `${p.symbol} (${p.name})`).title = p.description; cell(row, p.unit);
    for (const [field, value] of [["lower", p.thesis_bounds[0]], ["upper", p.thesis_bounds[1]], ["start", ""], ["fixed", ""]])
      row.insertCell().innerHTML = `<input type="number" step="any" name="${field}-${p.name}" value="${value}" placeholder="${field === "fixed" ? p.default : ""}">`;
  }
  const uploaded = [];
  // Column roles (for files without a row of column names) and σ3 per file, when the files do not say.
  const readingFields = form => {
    for (const [field, id] of [["columns", "#columns"], ["confining_pressures_mpa", "#file-pressures"]]) {
      const value = view.querySelector(id).value.trim();
      if (value) form.append(field, value);
    }
  };
  const preview = async () => {
    // The server reads the files as the submission will, and says what it converted.
    const files = [...view.querySelector("#csv-files").files];
    uploaded.length = 0;
    const body = view.querySelector("#uploaded tbody");
    body.replaceChildren();
    const errors = view.querySelector("#submit-errors");
    errors.textContent = "";
    if (!files.length) return;
    const form = new FormData();
    for (const file of files) { form.append("tests", file, file.name); uploaded.push({ file }); }
    readingFields(form);
    let read = [];
    try { read = await api("/lab-files/preview", { method: "POST", body: form }); }
    catch (error) { errors.textContent = error.message; return; }
    const previews = [];
    for (const lab of read) {
      const row = body.insertRow();
      cell(row, lab.file);
      if (lab.tests.length > 1) cell(row, "from its confining_pressure_mpa column");
      else row.insertCell().innerHTML = `<input type="number" step="any" class="sigma3" value="${lab.tests[0].confining_pressure_mpa ?? ""}">`;
      cell(row, lab.tests.reduce((n, t) => n + t.axial_strain.length, 0));
      cell(row, Math.max(...lab.tests.flatMap(t => t.deviatoric_stress_mpa)).toFixed(1));
      cell(row, lab.conversions.join("; ") || "read as it is").className = "conversions";
      // What the reader dropped (a snap-back after the peak, an artefact at the start) is said, never silent.
      if (lab.warnings && lab.warnings.length) {
        const warned = row.cells[row.cells.length - 1].appendChild(document.createElement("div"));
        warned.className = "lab-file-warnings";
        warned.textContent = lab.warnings.map(w => `warning: ${w}`).join("; ");
      }
      for (const t of lab.tests) previews.push({ sigma3: t.confining_pressure_mpa ?? lab.file, curves: [{ kind: "lab", data: t }] });
    }
    curveCharts(view.querySelector("#preview-stress"), view.querySelector("#preview-volume"), previews);
  };
  for (const id of ["#csv-files", "#columns", "#file-pressures"]) view.querySelector(id).addEventListener("change", preview);
  view.querySelector("#submit-form").addEventListener("submit", async event => {
    event.preventDefault();
    const form = new FormData(event.target);
    const number = name => (form.get(name) === "" || form.get(name) === null ? undefined : Number(form.get(name)));
    // Values apart by spaces or semicolons, so that a decimal comma (4,4) reads as one value.
    const brazilian = (form.get("brazilian") || "").split(/[;\s]+/).filter(v => v !== "").map(v => Number(v.replace(",", ".")));
    const job = { parameters: {}, fixed: {}, optimizer: { method: form.get("method") || "gsa" },
                  objective: { pre_peak_fraction: number("pre_peak_fraction") ?? null,
                               test_weights: { triaxial: number("weight_triaxial") ?? 1, ucs: number("weight_ucs") ?? 1, brazilian: number("weight_brazilian") ?? 0.5 } },
                  brazilian_tests: brazilian.map(strength => ({ tensile_strength_mpa: strength })),
                  sample: { ...(form.get("preset") === "custom"
                                 ? { width_mm: number("width_mm"), height_mm: number("height_mm"), mean_radius_mm: number("mean_radius_mm") }
                                 : { preset: form.get("preset") }),
                            replicates: number("replicates") ?? 1 },
                  uncertainty: { method: form.get("uncertainty_method") || "surrogate posterior", local_evaluations: number("local_evaluations") ?? 0 } };
    for (const p of meta.parameters) {
      if (form.get(`free-${p.name}`)) job.parameters[p.name] = { lower: number(`lower-${p.name}`), upper: number(`upper-${p.name}`), start: number(`start-${p.name}`) };
      else if (number(`fixed-${p.name}`) !== undefined) job.fixed[p.name] = number(`fixed-${p.name}`);
    }
    // The common settings, and those of the chosen method only (GET /parameters lists each method's): the API
    // refuses another method's settings.
    const own = Object.keys(meta.optimizer_methods[job.optimizer.method]?.settings || {});
    for (const name of ["target_r2", "max_evaluations", "seed", "independent_runs", "stop_within_noise_chains", ...own])
      if (number(name) !== undefined) job.optimizer[name] = number(name);
    if (form.get("name")) job.name = form.get("name");
    const body = new FormData();
    body.append("job", JSON.stringify(job));
    body.append("confining_pressures_mpa", [...view.querySelectorAll(".sigma3")].map(i => i.value).join(","));
    const columns = view.querySelector("#columns").value.trim();
    if (columns) body.append("columns", columns);
    for (const u of uploaded) body.append("tests", u.file, u.file.name);
    try {
      const created = await api("/calibrations", { method: "POST", body });
      location.hash = `#/calibrations/${created.id}`;
    } catch (error) { view.querySelector("#submit-errors").textContent = error.message; }
  });
}

async function calibrationView(id) {
  const view = show("tpl-calibration");
  view.querySelector("#title").textContent = `Calibration ${id}`;
  view.querySelectorAll("a[data-href]").forEach(a => (a.href = `/calibrations/${id}/${a.dataset.href}`));
  view.querySelector("#cancel").addEventListener("click", () => api(`/calibrations/${id}/cancel`, { method: "POST" }).catch(e => alert(e.message)));
  const history = [];
  const evaluationsBody = view.querySelector("#evaluations tbody");
  let bestShownFor = null;

  const drawHistory = () => {
    let best = Infinity;
    const bestSoFar = history.map(e => (best = Math.min(best, e.r2 ?? Infinity)));
    lineChart(view.querySelector("#r2-chart"), [{ x: history.map(e => e.index + 1), y: bestSoFar, label: "best R2" }],
      { xlabel: "evaluation number", ylabel: "best R2 so far", logY: true });
  };
  const addEvaluation = e => {
    history.push(e);
    const row = evaluationsBody.insertRow(0);
    cell(row, e.index); cell(row, e.run);
    cell(row, Object.entries(e.parameters).map(([k, v]) => `${k} ${v.toPrecision(4)}`).join(", "));
    // An evaluation stopped early has no R2, only what it certainly is at least.
    cell(row, e.r2_lower_bound !== null && e.r2 === null ? `≥ ${fmt(e.r2_lower_bound)}` : fmt(e.r2));
    cell(row, e.status).className = `status-${e.status}`;
    cell(row, e.tests.map(t => t.diagnostics.bonds_created ? `${(100 * t.diagnostics.bonds_at_loading_start / t.diagnostics.bonds_created).toFixed(0)} %` : "—").join(" / "));
    cell(row, e.duration_s.toFixed(1));
  };
  const showProgress = async summary => {
    const line = view.querySelector("#status-line");
    line.className = `status-${summary.status}`;
    const left = summary.estimated_time_left_s ? `, ≤ ${(summary.estimated_time_left_s / 60).toFixed(0)} min left` : "";
    line.textContent = `${summary.status}${summary.status_reason ? ` (${summary.status_reason})` : ""}: ${summary.evaluations_done} / ${summary.max_evaluations} evaluations` +
      (summary.stopped_early_evaluations ? ` (${summary.stopped_early_evaluations} stopped early)` : "") +
      `, best R2 ${fmt(summary.best_r2)}, simulations ${(summary.simulation_cpu_seconds / 60).toFixed(1)} CPU min${left}` +
      (summary.warnings.length ? ` — ${summary.warnings.join("; ")}` : "");
    view.querySelector("#cancel").disabled = FINISHED.includes(summary.status);
    if (FINISHED.includes(summary.status) && summary.best_r2 !== null && !view.querySelector("#noise-floor-result").textContent)
      view.querySelector("#noise-floor").disabled = false;
    if (summary.best_evaluation_index !== null && summary.best_evaluation_index !== bestShownFor) {
      bestShownFor = summary.best_evaluation_index;
      const best = await api(`/calibrations/${id}/best`);
      curveCharts(view.querySelector("#stress-chart"), view.querySelector("#volume-chart"), best.tests.map(t => ({
        sigma3: t.confining_pressure_mpa, curves: [{ kind: "lab", data: t.experimental },
          { kind: t.replicates.length ? `DEM mean of ${t.replicates.length}` : "DEM", data: t.simulated, replicates: t.replicates }] })));
      const body = view.querySelector("#best tbody");
      body.replaceChildren();
      const macro = best.macro_properties;
      const intervals = (best.uncertainty && best.uncertainty.intervals) || {};
      const rows = [["best R2", fmt(best.r2), ""], ...Object.entries(best.parameters).map(([k, v]) => [k, fmt(v),
          intervals[k] ? `interval ${fmt(intervals[k].lower)} – ${fmt(intervals[k].upper)}` : ""]),
        ["E (GPa): lab / DEM", `${fmt(macro.experimental.youngs_modulus_gpa)} / ${fmt(macro.simulated.youngs_modulus_gpa)}`, fmt(macro.relative_difference.youngs_modulus)],
        ["ν: lab / DEM", `${fmt(macro.experimental.poissons_ratio)} / ${fmt(macro.simulated.poissons_ratio)}`, fmt(macro.relative_difference.poissons_ratio)],
        ...macro.experimental.tests.map((t, i) => [`peak σd ${t.confining_pressure_mpa === 0 ? "in UCS" : `at σ3 ${t.confining_pressure_mpa} MPa`}: lab / DEM`,
          `${fmt(t.peak_deviatoric_stress_mpa)} / ${fmt(macro.simulated.tests[i].peak_deviatoric_stress_mpa)}`, `R2 ${fmt(best.tests[i].r2)}`]),
        ...best.brazilian_tests.map((t, i) => [`Brazilian ${i + 1}: σt lab / DEM (MPa)`, `${fmt(t.lab_tensile_strength_mpa)} / ${fmt(t.simulated_tensile_strength_mpa)}`, `term ${fmt(t.r2)}`]),
        ...(macro.simulated.ucs_to_tensile_ratio !== null ? [["UCS/σt: lab / DEM", `${fmt(macro.experimental.ucs_to_tensile_ratio)} / ${fmt(macro.simulated.ucs_to_tensile_ratio)}`, ""]] : [])];
      for (const [name, value, note] of rows) { const r = body.insertRow(); cell(r, name); cell(r, value); cell(r, note && !/^(interval|R2|term)/.test(String(note)) ? `rel. diff ${note}` : note); }
    }
    if (summary.uncertainty && !view.querySelector("#uncertainty").dataset.shown) showUncertainty(summary.uncertainty);
  };
  const showUncertainty = uncertainty => {
    const section = view.querySelector("#uncertainty");
    section.dataset.shown = "true";
    const body = section.querySelector("tbody");
    body.replaceChildren();
    for (const [name, i] of Object.entries(uncertainty.intervals)) {
      const r = body.insertRow();
      cell(r, name); cell(r, fmt(i.best)); cell(r, `${fmt(i.lower)} – ${fmt(i.upper)}`); cell(r, `${(100 * i.share_of_bounds).toFixed(0)} %`);
    }
    const how = uncertainty.method === "noise likelihood"
      ? `every evaluated point weighs exp(−ΔR2 / (${uncertainty.floor_multiple} × ${fmt(uncertainty.expected_floor)})), the interval is the weighted mean ± 2 sd`
      : `the interval spans the evaluated points with R2 ≤ ${fmt(uncertainty.threshold)}`;
    const posterior = uncertainty.posterior;
    section.querySelector("#uncertainty-method").textContent = uncertainty.reason ? `No interval: ${uncertainty.reason}.` :
      posterior ? `surrogate posterior: 95 % credible intervals of a Gaussian-process surrogate's posterior; ` +
        `${posterior.bands.filter(b => b.covers_lab).length} of ${posterior.bands.length} lab values inside their 95 % predictive band; ` +
        `${fmt(posterior.effective_sample_size)} effective draws.` +
        (uncertainty.warnings.length ? ` Warnings: ${uncertainty.warnings.join("; ")}.` : "") :
      `${uncertainty.method}: the expected floor, what the truth itself scores against a specimen, is R2 ${fmt(uncertainty.expected_floor)}; ` +
      `${how}; ${uncertainty.indistinguishable.length} evaluation(s) lie within ${uncertainty.floor_multiple} floors of the best ${fmt(uncertainty.best_r2)}.` +
      (uncertainty.warnings.length ? ` Warnings: ${uncertainty.warnings.join("; ")}.` : "");
    section.querySelector("#pairs").src = `/calibrations/${id}/plots/pairs.svg`;
  };

  const noiseFloorButton = view.querySelector("#noise-floor");
  noiseFloorButton.addEventListener("click", async () => {
    noiseFloorButton.disabled = true;
    const result = view.querySelector("#noise-floor-result");
    try {
      const created = await api(`/calibrations/${id}/noise-floor`, { method: "POST" });
      for (;;) {
        const analysis = await api(created.url);
        const floor = analysis.determinism;
        result.textContent = `sensitivity ${created.id} ${analysis.job.status}: R2 at the best point ${fmt(analysis.base_r2)}, ` +
          `nudged repeats ${floor.r2_values.slice(1).map(fmt).join(", ") || "…"}` +
          (FINISHED.includes(analysis.job.status) ? `; spread ${fmt(floor.spread)}` : "");
        if (FINISHED.includes(analysis.job.status)) break;
        await new Promise(resolve => setTimeout(resolve, 2000));
      }
      result.dataset.finished = "true";
    } catch (error) { result.textContent = error.message; noiseFloorButton.disabled = false; }
  });

  currentEvents = new EventSource(`/calibrations/${id}/events`);
  currentEvents.addEventListener("evaluation", message => { addEvaluation(JSON.parse(message.data)); drawHistory(); });
  currentEvents.addEventListener("progress", message => showProgress(JSON.parse(message.data)));
  currentEvents.addEventListener("end", () => { currentEvents.close(); document.body.dataset.finished = "true"; });
}

function route() {
  if (currentEvents) { currentEvents.close(); currentEvents = null; }
  delete document.body.dataset.finished;
  const match = location.hash.match(/^#\/calibrations\/(\d+)/);
  if (match) return calibrationView(match[1]);
  if (location.hash === "#/new") return newView();
  return listView();
}

const keyInput = document.getElementById("api-key");
keyInput.value = apiKey();
keyInput.addEventListener("change", () => { setApiKey(keyInput.value.trim()); route(); });
if (apiKey()) setApiKey(apiKey());
window.addEventListener("hashchange", route);
fetch("/parameters").then(r => r.json()).then(meta => { FINISHED = meta.job_statuses.finished; }).finally(route);
