// demcal's web page: plain JavaScript, no build step; charts by uPlot (vendored, service/static/vendor/).
"use strict";

const COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"];
// The job statuses that are final, as the API names them (GET /parameters), read before the first view.
let FINISHED = [];
// Each microparameter's unit (GET /parameters), for the axes.
let PARAMETER_UNITS = {};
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

// ---------------------------------------------------------------- charts
// uPlot (service/static/vendor/, docs/usage.md says why this library): canvas charts, no eval, so the page's
// Content-Security-Policy needs no exception.
const CHART_WIDTH = 440, CHART_HEIGHT = 280;
// Tick steps of 1, 2 or 5 × 10^k only: uPlot's own list also has 2.5, whose ticks read 0.25, 0.75.
const ROUND_STEPS = Array.from({ length: 31 }, (_, i) => i - 15).flatMap(e => [1, 2, 5].map(m => Number(`${m}e${e}`)));
const WHOLE_STEPS = ROUND_STEPS.filter(step => step >= 1);

function placeholder(container, text) {
  container.chart?.destroy();
  container.chart = null;
  const p = document.createElement("p");
  p.className = "placeholder";
  p.textContent = text;
  container.replaceChildren(p);
}
function translucent(hex, alpha) {
  const [r, g, b] = [1, 3, 5].map(i => parseInt(hex.slice(i, i + 2), 16));
  return `rgba(${r},${g},${b},${alpha})`;
}
// A tick's label with as many decimals as its step has: 0.1, 0.2, 0.3, never 0.30000000000000004 or "-0".
function linearTickLabels(u, splits, axisIndex, space, step) {
  const decimals = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
  return splits.map(v => (Math.abs(v) < step / 2 ? "0" : v.toFixed(decimals)));
}
// On a log axis uPlot places a tick at every 1…9 × 10^k; only 1, 2 and 5 are labelled, or only 1 where a
// decade is too short for three labels.
function logTickLabels(u, splits, axisIndex) {
  const decade = Math.abs(u.valToPos(10, u.axes[axisIndex].scale) - u.valToPos(1, u.axes[axisIndex].scale));
  const labelled = decade >= 60 ? [1, 2, 5] : [1];
  return splits.map(v => {
    const mantissa = Math.round(v / 10 ** Math.floor(Math.log10(v) + 1e-9));
    return labelled.includes(mantissa) ? String(Number(v.toPrecision(1))) : "";
  });
}
// The labels uPlot draws on its canvas, kept on the chart's element (data-ticks, by axis) for the page's tests.
function recordingTicks(format) {
  return (u, splits, axisIndex, space, step) => {
    const labels = format(u, splits, axisIndex, space, step);
    (u.tickLabels ||= {})[axisIndex] = labels.filter(label => label !== "");
    return labels;
  };
}
function lineSeries(line) {
  const series = { label: line.label, stroke: line.colour, width: line.width ?? 1.6, spanGaps: true,
                   points: { show: false } };
  if (line.dashed) series.dash = [6, 4];
  if (line.markers) Object.assign(series, { paths: () => null, points: { show: true, size: 4, fill: line.colour, stroke: line.colour } });
  if (line.bars) Object.assign(series, { paths: uPlot.paths.bars({ size: [0.9, Infinity] }), fill: translucent(line.colour, 0.5) });
  if (line.hidden) Object.assign(series, { class: "legend-hidden", paths: () => null });
  return series;
}
/**
 * A chart of lines on shared axes. Each line: {label, colour, x, y, dashed?, markers?, hidden?} or a band
 * {band: true, label, colour, x, lo, hi}. uPlot wants one x array for all series: each line keeps its own
 * x values, joined into one (uPlot.join), and the gaps are spanned. `draw(u)` adds marks of its own on the canvas.
 */
function lineChart(container, lines, { xLabel, yLabel, logY = false, xSteps = ROUND_STEPS, ySteps = ROUND_STEPS,
                                       width = CHART_WIDTH, height = CHART_HEIGHT, legend = true, xSpace = 50,
                                       draw = null, empty = "No data.", xRange = null, yRange = null }) {
  if (!lines.length) return placeholder(container, empty);
  const tables = lines.map(line => (line.band ? [line.x, line.hi, line.lo] : [line.x, line.y]));
  const data = uPlot.join(tables);
  if (logY) for (const ys of data.slice(1)) ys.forEach((y, i) => { if (!(y > 0)) ys[i] = undefined; });
  const series = [{ label: xLabel }], bands = [];
  for (const line of lines) {
    if (line.band) {
      series.push(lineSeries({ label: line.label, colour: translucent(line.colour, 0.5), width: 0.8 }));
      series.push({ ...lineSeries({ label: `${line.label} (lower edge)`, colour: translucent(line.colour, 0.5), width: 0.8 }), class: "legend-hidden" });
      bands.push({ series: [series.length - 2, series.length - 1], fill: translucent(line.colour, 0.18) });
    } else series.push(lineSeries(line));
  }
  const options = {
    width, height, series, bands,
    // A fixed range (xRange, yRange: [min, max]) puts charts side by side on the same axes.
    scales: { x: { time: false, ...(xRange ? { range: xRange } : {}) },
              y: logY ? { distr: 3 } : yRange ? { range: yRange } : {} },
    axes: [{ label: xLabel, incrs: xSteps, space: xSpace, values: recordingTicks(linearTickLabels) },
           // A log axis: every split reaches logTickLabels, which chooses the labels (uPlot's filter would drop them).
           { label: yLabel, size: 62, ...(logY ? { filter: (u, splits) => splits, values: recordingTicks(logTickLabels) }
                                               : { incrs: ySteps, values: recordingTicks(linearTickLabels) }) }],
    // Drag a box to zoom (both axes), double-click to zoom back out. The legend is a key under the plot.
    cursor: { drag: { x: true, y: true, uni: 20 } },
    legend: { show: legend, live: false },
    hooks: { draw: [u => { if (draw) draw(u); u.root.dataset.ticks = JSON.stringify(u.tickLabels || {}); }],
             setSelect: [u => { if (u.select.width > 0) container.zoomed = true; }] },
  };
  // New data on the same series (a new evaluation) keeps a zoom the user chose.
  const same = container.chart && container.chart.series.length === series.length &&
               container.chart.series.every((s, i) => s.label === series[i].label);
  if (same) return container.chart.setData(data, !container.zoomed);
  container.chart?.destroy();
  container.replaceChildren();
  container.zoomed = false;
  container.chart = new uPlot(options, data, container);
  container.chart.over.addEventListener("dblclick", () => (container.zoomed = false));
  return container.chart;
}
function chartNote(container, text) {
  const note = container.appendChild(document.createElement("p"));
  note.className = "chart-note";
  note.textContent = text;
}

// ---------------------------------------------------------------- the lab and DEM curves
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
const testName = sigma3 => (sigma3 === 0 ? "UCS" : typeof sigma3 === "number" ? `σ3 ${sigma3} MPa` : String(sigma3));
const testColour = n => COLOURS[n % COLOURS.length];
function curveLines(test, n, pick, scale) {
  // One colour per test; the lab solid, DEM dashed, the replicate packings' range a band behind it.
  return test.curves.filter(c => c.data[pick]).flatMap(c => [
    ...(c.replicates && c.replicates.length
      ? [{ band: true, label: `${testName(test.sigma3)} range of ${c.replicates.length} packings`, colour: testColour(n),
           ...replicateBand(c.data, c.replicates, pick, scale) }] : []),
    { label: `${testName(test.sigma3)} ${c.kind}`, colour: testColour(n), dashed: c.kind !== "lab",
      x: c.data.axial_strain.map(v => 100 * v), y: c.data[pick].map(v => scale * v) }]);
}
/** Per test, the posterior's 95 % predictive box of its peak: {n, x: band of εa at peak, y: band of `feature`}. */
function peakBoxes(tests, bands, feature) {
  const byTest = new Map();
  for (const band of bands || []) {
    const match = band.name.match(/^σ3 = (.+) MPa: (\w+)$/);
    if (match) byTest.set(`${Number(match[1])} ${match[2]}`, band);
  }
  return tests.flatMap((t, n) => {
    const x = byTest.get(`${t.sigma3} axial_strain_at_peak_percent`), y = byTest.get(`${t.sigma3} ${feature}`);
    return x && y ? [{ n, sigma3: t.sigma3, x, y }] : [];
  });
}
function drawBoxes(boxes) {
  return u => {
    const ctx = u.ctx;
    ctx.save();
    ctx.lineWidth = 1.5 * devicePixelRatio;
    for (const box of boxes) {
      const [x0, x1, xm] = [box.x.lower, box.x.upper, box.x.median].map(v => u.valToPos(v, "x", true));
      const [y0, y1, ym] = [box.y.lower, box.y.upper, box.y.median].map(v => u.valToPos(v, "y", true));
      ctx.strokeStyle = testColour(box.n);
      ctx.strokeRect(Math.min(x0, x1), Math.min(y0, y1), Math.abs(x1 - x0), Math.abs(y1 - y0));
      ctx.beginPath();
      ctx.moveTo(xm - 5, ym); ctx.lineTo(xm + 5, ym); ctx.moveTo(xm, ym - 5); ctx.lineTo(xm, ym + 5);
      ctx.stroke();
    }
    ctx.restore();
  };
}
// The boxes' corners as an invisible series, so that the axes' ranges take them in.
const boxCorners = boxes => (boxes.length ? [{ hidden: true, label: "predictive boxes", colour: "#000000",
  x: boxes.flatMap(b => [b.x.lower, b.x.upper]), y: boxes.flatMap(b => [b.y.lower, b.y.upper]) }] : []);

function curveChart(container, tests, pick, scale, yLabel, feature, bands, ranges = {}) {
  const lines = tests.flatMap((t, n) => curveLines(t, n, pick, scale));
  if (!lines.length) return placeholder(container, pick === "volumetric_strain" ? "No volumetric strain in these tests." : "No curves.");
  const boxes = peakBoxes(tests, bands, feature);
  container.chart?.destroy();
  container.chart = null;  // another set of series: drawn afresh
  lineChart(container, [...lines, ...boxCorners(boxes)], { xLabel: "axial strain εa (%)", yLabel, draw: drawBoxes(boxes), ...ranges });
  if (boxes.length) chartNote(container, "Boxes: the posterior's 95 % predictive range of each test's peak (strain at peak × value at peak), a cross at its median.");
}
const CURVE_PICKS = { stress: ["deviatoric_stress_mpa", 1], volume: ["volumetric_strain", 100] };
function curveCharts(stressEl, volumeEl, tests, bands = [], ranges = {}) {
  curveChart(stressEl, tests, "deviatoric_stress_mpa", 1, "σ1 − σ3 (MPa)", "peak_deviatoric_stress_mpa", bands, ranges.stress);
  curveChart(volumeEl, tests, "volumetric_strain", 100, "εv (%, compaction +)", "volumetric_strain_at_peak_percent", bands, ranges.volume);
}
/** The tests of GET /calibrations/{id}/best as curveCharts draws them: the lab's curves and the best fit's. */
function bestCurveTests(best) {
  return best.tests.map(t => ({
    sigma3: t.confining_pressure_mpa, curves: [{ kind: "lab", data: t.experimental },
      { kind: t.replicates.length ? `DEM mean of ${t.replicates.length}` : "DEM", data: t.simulated, replicates: t.replicates }] }));
}
/** One x and one y range over the curves of several sets of tests, so that their charts share axes. */
function sharedRanges(testSets) {
  const ranges = {};
  for (const [name, [pick, scale]] of Object.entries(CURVE_PICKS)) {
    const xs = [0], ys = [0];
    for (const tests of testSets) for (const t of tests) for (const c of t.curves) {
      if (!c.data[pick]) continue;
      for (const curve of [c.data, ...(c.replicates || [])]) {
        curve.axial_strain.forEach(v => xs.push(100 * v));
        (curve[pick] || []).forEach(v => ys.push(scale * v));
      }
    }
    // A loop, not Math.min(...values): a lab curve may have 20,000 points, too many for a call's arguments.
    const span = (values, pad) => {
      let lo = Infinity, hi = -Infinity;
      for (const v of values) if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
      return [lo < 0 ? lo - pad * (hi - lo) : lo, hi + pad * (hi - lo) || 1];
    };
    ranges[name] = { xRange: span(xs, 0.02), yRange: span(ys, 0.05) };
  }
  return ranges;
}

// ---------------------------------------------------------------- R2 against evaluation
function r2Chart(container, evaluations) {
  // A two-fidelity search's cheap evaluations score the cheap sample, not the calibration's: not on this chart.
  const ordered = evaluations.filter(e => !e.optimizer_fields?.low_fidelity).sort((a, b) => a.index - b.index);
  let best = Infinity;
  const bestSoFar = ordered.map(e => (best = Math.min(best, e.r2 ?? Infinity), isFinite(best) ? best : null));
  const x = ordered.map(e => e.index + 1);
  lineChart(container, [
    { label: "R2 of each evaluation", colour: "#7f7f7f", markers: true, x, y: ordered.map(e => e.r2) },
    { label: "best R2 so far", colour: COLOURS[0], x, y: bestSoFar }],
  { xLabel: "evaluation", yLabel: "R2 (log scale)", logY: true, xSteps: WHOLE_STEPS, empty: "Waiting for the first evaluation…" });
}

// ---------------------------------------------------------------- the posterior's corner plot
const CORNER_CELL = 230;
function histogram(values, bins = 20) {
  const low = Math.min(...values), high = Math.max(...values), width = (high - low) / bins || 1;
  const counts = new Array(bins).fill(0);
  for (const v of values) counts[Math.min(bins - 1, Math.floor((v - low) / width))]++;
  return { x: counts.map((_, i) => low + (i + 0.5) * width), counts };
}
function histogramCell(cell, values, interval, label) {
  const { x, counts } = histogram(values);
  lineChart(cell, [{ label: "draws", colour: COLOURS[0], bars: true, x, y: counts }],
    { xLabel: label, yLabel: "draws", ySteps: WHOLE_STEPS, width: CORNER_CELL, height: CORNER_CELL, legend: false, xSpace: 35, draw: u => {
      // The 95 % credible interval's ends.
      if (!interval) return;
      u.ctx.save();
      u.ctx.strokeStyle = "#d62728"; u.ctx.setLineDash([4, 3]);
      for (const v of [interval.lower, interval.upper]) {
        const px = u.valToPos(v, "x", true);
        u.ctx.beginPath(); u.ctx.moveTo(px, u.bbox.top); u.ctx.lineTo(px, u.bbox.top + u.bbox.height); u.ctx.stroke();
      }
      u.ctx.restore();
    } });
}
function scatterCell(cell, xs, ys, xLabel, yLabel, maximum) {
  // uPlot's x values must ascend: the draws are sorted by their x.
  const order = xs.map((_, i) => i).sort((a, b) => xs[a] - xs[b]);
  lineChart(cell, [{ label: "posterior draws", colour: translucent(COLOURS[0], 0.45), markers: true, x: order.map(i => xs[i]), y: order.map(i => ys[i]) },
                   { label: "maximum", colour: "#d62728", markers: true, x: [maximum[0]], y: [maximum[1]] }],
    { xLabel, yLabel, width: CORNER_CELL, height: CORNER_CELL, xSpace: 35 });
}
function cornerPlot(container, posterior, units) {
  const names = posterior.parameters, samples = posterior.samples || [];
  if (!samples.length) return placeholder(container, "The posterior has no draws to plot.");
  const column = k => samples.map(s => s[k]);
  const label = name => (units[name] ? `${name} (${units[name]})` : name);
  container.replaceChildren();
  container.style.gridTemplateColumns = `repeat(${names.length}, auto)`;
  names.forEach((rowName, i) => names.forEach((colName, j) => {
    const cell = container.appendChild(document.createElement("div"));
    cell.className = i === j ? "histogram" : i > j ? "scatter" : "correlation";
    if (i === j) histogramCell(cell, column(i), posterior.intervals[rowName]?.["95"], label(rowName));
    else if (i > j) scatterCell(cell, column(j), column(i), label(colName), label(rowName),
                                [posterior.maximum[colName], posterior.maximum[rowName]]);
    // Above the diagonal, the pair's posterior correlation (the same pairs as below it).
    else cell.textContent = `${rowName} · ${colName}: ρ = ${posterior.correlation[i][j].toFixed(2)}`;
  }));
}

// ---------------------------------------------------------------- warnings
// A warning that starts with what it is about ("tests[0] (σ3 = 1 MPa): …", "em_gpa: …", "sample: …") joins
// that subject's group; the others form their source's general group.
function warningSubject(warning) {
  const match = warning.match(/^(tests\[\d+\][^:]*|(?:brazilian|strength|modulus)_tests\[\d+\]|[A-Za-z]\w*): (.+)$/s);
  return match ? [match[1], match[2]] : ["general", warning];
}
function showWarnings(container, sources) {
  const groups = [];
  for (const [source, warnings] of sources) {
    const bySubject = new Map();
    for (const warning of warnings || []) {
      const [subject, text] = warningSubject(warning);
      if (!bySubject.has(subject)) bySubject.set(subject, []);
      bySubject.get(subject).push(text);
    }
    for (const [subject, texts] of bySubject) groups.push({ source, subject, texts });
  }
  if (!groups.length) return placeholder(container, "No warnings.");
  const heading = document.createElement("h3");
  heading.textContent = `Warnings (${groups.reduce((n, g) => n + g.texts.length, 0)})`;
  container.replaceChildren(heading, ...groups.map(({ source, subject, texts }) => {
    const details = document.createElement("details");
    details.dataset.source = source;
    const summary = details.appendChild(document.createElement("summary"));
    summary.textContent = `${source}: ${subject} (${texts.length})`;
    const list = details.appendChild(document.createElement("ul"));
    for (const text of texts) list.appendChild(document.createElement("li")).textContent = text;
    return details;
  }));
}

// ---------------------------------------------------------------- views
function show(templateId) {
  const view = document.getElementById("view");
  view.replaceChildren(document.getElementById(templateId).content.cloneNode(true));
  return view;
}
function cell(row, text) { const td = row.insertCell(); td.textContent = text; return td; }
const fmt = v => (v === null || v === undefined ? "—" : typeof v === "number" ? v.toPrecision(4) : String(v));
const VALUE_NAMES = { peak_deviatoric_stress_mpa: "peak σd (MPa)", youngs_modulus_gpa: "E (GPa)", poissons_ratio: "ν" };
// A pasted table: one row per line, numbers apart by tabs, commas, semicolons or spaces (a decimal comma only
// where the values are apart by tabs or semicolons).
const pastedRows = text => (text || "").split(/\r?\n/).map(line => line.trim()).filter(line => line !== "").map(line => {
  const cells = /[\t;]/.test(line) ? line.split(/[\t;]+/).map(c => c.trim().replace(",", ".")) : line.split(/[,\s]+/);
  return cells.filter(c => c !== "").map(Number);
});

async function listView() {
  const view = show("tpl-list");
  const body = view.querySelector("#calibrations tbody");
  const compare = view.querySelector("#compare-button");
  const chosen = () => [...body.querySelectorAll("input.compare:checked")].map(box => box.value);
  body.addEventListener("change", () => { compare.disabled = chosen().length < 2; });
  compare.addEventListener("click", () => { location.hash = `#/compare/${chosen().join(",")}`; });
  try {
    const page = await api("/calibrations?page_size=100");
    for (const c of page.items) {
      const row = body.insertRow();
      const box = Object.assign(document.createElement("input"), { type: "checkbox", className: "compare", value: c.id,
                                                                   title: `compare calibration ${c.id}` });
      row.insertCell().appendChild(box);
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
                               test_weights: { triaxial: number("weight_triaxial") ?? 1, ucs: number("weight_ucs") ?? 1, brazilian: number("weight_brazilian") ?? 0.5,
                                               strength: number("weight_strength") ?? 0.5, moduli: number("weight_moduli") ?? 0.5 } },
                  brazilian_tests: brazilian.map(strength => ({ tensile_strength_mpa: strength })),
                  strength_tests: pastedRows(form.get("strengths")).map(([sigma3, sigma1]) => ({ confining_pressure_mpa: sigma3, peak_axial_stress_mpa: sigma1 })),
                  modulus_tests: pastedRows(form.get("moduli")).map(([sigma3, modulus, ratio, from, to]) => ({
                    confining_pressure_mpa: sigma3, youngs_modulus_gpa: modulus, poissons_ratio: ratio ?? null,
                    stress_range_mpa: from !== undefined && to !== undefined ? [from, to] : null })),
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
      // Without curve files the job is the whole submission: JSON, not a form.
      const created = await api("/calibrations", uploaded.length ? { method: "POST", body }
        : { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(job) });
      // What it should cost (core-hours, hours of waiting), shown on its page until it has finished.
      if (created.cost_estimate) sessionStorage.setItem(`demcal_cost_${created.id}`, JSON.stringify(created.cost_estimate));
      location.hash = `#/calibrations/${created.id}`;
    } catch (error) { view.querySelector("#submit-errors").textContent = error.message; }
  });
}

// ---------------------------------------------------------------- a lab test the fit did not see
/** The prediction form of a finished calibration's page: one lab file, read as a submission's (POST
 * /lab-files/preview), simulated at draws of the posterior (POST /calibrations/{id}/predictions), followed until
 * its sensitivity job has finished, then the lab's peak against the draws'. */
function predictionForm(view, id) {
  const form = view.querySelector("#prediction-form"), submit = view.querySelector("#prediction-submit");
  const sigma3 = view.querySelector("#prediction-sigma3"), read = view.querySelector("#prediction-file-read");
  const statusLine = view.querySelector("#prediction-status");
  let tests = [];
  view.querySelector("#prediction-file").addEventListener("change", async event => {
    const file = event.target.files[0];
    tests = [];
    submit.disabled = true;
    read.textContent = "";
    if (!file) return;
    const body = new FormData();
    body.append("tests", file, file.name);
    try {
      const [lab] = await api("/lab-files/preview", { method: "POST", body });
      // The fields of a lab test in a request (LabTestIn), no others: the API refuses an unknown field.
      tests = lab.tests.map(t => ({ confining_pressure_mpa: t.confining_pressure_mpa, axial_strain: t.axial_strain,
                                    deviatoric_stress_mpa: t.deviatoric_stress_mpa,
                                    ...(t.volumetric_strain ? { volumetric_strain: t.volumetric_strain } : {}) }));
      // One test: its σ3 as read, to correct; a series file's tests have theirs from its σ3 column.
      sigma3.disabled = tests.length !== 1;
      sigma3.value = tests.length === 1 ? tests[0].confining_pressure_mpa ?? "" : "";
      sigma3.placeholder = tests.length === 1 ? "" : "from the file";
      const peak = Math.max(...tests.map(t => t.deviatoric_stress_mpa.reduce((a, b) => Math.max(a, b), -Infinity)));
      read.textContent = `${lab.file}: ${tests.length} test(s), ${tests.reduce((n, t) => n + t.axial_strain.length, 0)} points, ` +
        `peak σd ${fmt(peak)} MPa; ${lab.conversions.join("; ") || "read as it is"}` +
        (lab.warnings.length ? `; ${lab.warnings.map(w => `warning: ${w}`).join("; ")}` : "");
      submit.disabled = false;
    } catch (error) { read.textContent = error.message; }
  });
  form.addEventListener("submit", async event => {
    event.preventDefault();
    if (tests.length === 1) {
      if (sigma3.value === "") { statusLine.textContent = "Give the test's σ3 (0 for a UCS test)."; return; }
      tests[0] = { ...tests[0], confining_pressure_mpa: Number(sigma3.value) };
    }
    submit.disabled = true;
    delete statusLine.dataset.finished;
    view.querySelector("#prediction-result").hidden = true;
    try {
      const created = await api(`/calibrations/${id}/predictions`, {
        method: "POST", headers: { "content-type": "application/json" },
        body: JSON.stringify({ tests, draws: Number(view.querySelector("#prediction-draws").value) }) });
      for (;;) {
        const analysis = await api(created.url);
        const prediction = analysis.prediction, job = analysis.job;
        statusLine.textContent = `prediction ${created.id} ${job.status}${job.status_reason ? ` (${job.status_reason})` : ""}` +
          (prediction ? `: ${prediction.done} of ${prediction.draws} draws simulated${prediction.failed ? `, ${prediction.failed} failed` : ""}` : "");
        if (FINISHED.includes(job.status)) { if (prediction) showPrediction(view.querySelector("#prediction-result"), prediction); break; }
        if (!statusLine.isConnected) return;  // the user has left the page
        await new Promise(resolve => setTimeout(resolve, 2000));
      }
      statusLine.dataset.finished = "true";
    } catch (error) { statusLine.textContent = error.message; }
    submit.disabled = false;
  });
}
function showPrediction(table, prediction) {
  const body = table.querySelector("tbody");
  body.replaceChildren();
  for (const t of prediction.tests) {
    const row = body.insertRow();
    const peaks = t.simulated_peaks_mpa, r2 = t.r2.filter(v => v !== null).sort((a, b) => a - b);
    cell(row, testName(t.confining_pressure_mpa));
    cell(row, fmt(t.lab_peak_deviatoric_stress_mpa));
    cell(row, t.mean_mpa === null ? "—" : `${fmt(t.mean_mpa)} ± ${fmt(t.sd_mpa)}`);
    cell(row, peaks.length ? `${fmt(Math.min(...peaks))} – ${fmt(Math.max(...peaks))} (${peaks.length} draws)` : "no draw succeeded");
    // The band (the draws' spread plus a specimen's measured scatter) where the calibration measured the scatter;
    // else only the draws' range, which is narrower than what a new specimen may show.
    const banded = t.band_mpa !== null && t.band_mpa !== undefined;
    const within = banded ? t.lab_within_band : t.lab_within_range;
    const verdict = within === null ? "undecided: fewer than two draws succeeded"
      : banded ? `${within ? "inside" : "outside"} the 95 % band ${fmt(t.band_mpa[0])} – ${fmt(t.band_mpa[1])}`
      : within ? "inside the draws' range" : "outside the draws' range";
    const judged = cell(row, verdict);
    judged.className = within === null ? "" : within ? "status-succeeded" : "status-failed";
    judged.dataset.within = String(within);
    cell(row, r2.length ? `median ${fmt(r2[Math.floor(r2.length / 2)])}, best ${fmt(r2[0])}` : "—");
  }
  table.hidden = false;
}

// ---------------------------------------------------------------- calibrations side by side
const sampleText = s => `${s.preset ?? "custom"} (${fmt(s.width_mm)} × ${fmt(s.height_mm)} mm, r ${fmt(s.mean_radius_mm)} mm)`;
const range = i => (i ? `${fmt(i.lower)} – ${fmt(i.upper)}` : "—");
const percent = v => (v === null || v === undefined ? "" : ` (${v > 0 ? "+" : ""}${(100 * v).toFixed(1)} %)`);
// The macro properties the page compares, as GET /calibrations/{id}/best's macro_properties names them:
// [label, the value from a MacroProperties dict, the key of relative_difference].
const MACRO_ROWS = [
  ["E (GPa)", m => m.youngs_modulus_gpa, "youngs_modulus"],
  ["ν", m => m.poissons_ratio, "poissons_ratio"],
  ["φ, Mohr–Coulomb (°)", m => m.mohr_coulomb?.friction_angle_deg, "friction_angle"],
  ["C0, Mohr–Coulomb (MPa)", m => m.mohr_coulomb?.ucs_mpa, "ucs"],
  ["UCS of the unconfined tests (MPa)", m => m.ucs_mpa, "ucs_test"],
  ["σt, Brazilian (MPa)", m => m.tensile_strength_mpa, "tensile_strength"],
  ["UCS/σt", m => m.ucs_to_tensile_ratio, "ucs_to_tensile_ratio"]];

function headerRow(table, labels) {
  const row = table.createTHead().insertRow();
  for (const label of labels) row.appendChild(document.createElement("th")).textContent = label;
}
function compareSettings(table, items) {
  headerRow(table, ["", ...items.map(c => `#${c.summary.id}`)]);
  const firstLab = JSON.stringify(items[0].best?.tests.map(t => t.experimental) ?? null);
  const rows = [
    ["name", c => c.summary.name || ""],
    ["status", c => c.summary.status],
    ["sample", c => sampleText(c.summary.sample)],
    ["replicate packings", c => String(c.summary.sample.replicates ?? 1)],
    ["intervals by", c => c.summary.uncertainty?.method ?? "— (not finished)"],
    ["free parameters", c => c.summary.free_parameters.join(", ")],
    ["σ3 of the tests (MPa)", c => c.summary.confining_pressures_mpa.join(", ")],
    ["evaluations", c => `${c.summary.evaluations_done} / ${c.summary.max_evaluations}`],
    ["best R2", c => fmt(c.summary.best_r2)],
    ["lab curves", (c, k) => (!c.best ? "—" : k === 0 ? "as given" :
      JSON.stringify(c.best.tests.map(t => t.experimental)) === firstLab ? `the same as #${items[0].summary.id}'s` :
      `other than #${items[0].summary.id}'s`)]];
  const body = table.createTBody();
  for (const [label, value] of rows) {
    const row = body.insertRow();
    cell(row, label);
    items.forEach((c, k) => cell(row, value(c, k)));
  }
}
function compareParameters(table, items) {
  const names = [...new Set(items.flatMap(c => c.summary.free_parameters))];
  headerRow(table, ["parameter", ...items.flatMap(c => [`#${c.summary.id} best`, `#${c.summary.id} 95 % interval`,
                                                       `#${c.summary.id} 50 % / 90 % credible`]), "95 % intervals overlap"]);
  const body = table.createTBody();
  for (const name of names) {
    const row = body.insertRow();
    row.dataset.parameter = name;
    cell(row, PARAMETER_UNITS[name] ? `${name} (${PARAMETER_UNITS[name]})` : name);
    const intervals = [];
    for (const c of items) {
      const free = c.summary.free_parameters.includes(name);
      const best = c.best ? (free ? c.best.parameters[name] : c.best.microparameters[name]) : c.summary.best_parameters?.[name];
      const interval = free ? c.summary.uncertainty?.intervals?.[name] : null;
      const credible = free ? c.summary.uncertainty?.posterior?.intervals?.[name] : null;
      if (interval) intervals.push(interval);
      cell(row, free ? fmt(best) : `${fmt(best)} (fixed)`).dataset.calibration = c.summary.id;
      cell(row, range(interval)).dataset.calibration = c.summary.id;
      cell(row, credible ? `${range(credible["50"])} / ${range(credible["90"])}` : "—").dataset.calibration = c.summary.id;
    }
    const overlap = Math.max(...intervals.map(i => i.lower)) <= Math.min(...intervals.map(i => i.upper));
    cell(row, intervals.length < 2 ? "—" : overlap ? "yes" : "no").className = "overlap";
  }
}
function compareMacro(table, items) {
  headerRow(table, ["property", ...items.map(c => `#${c.summary.id} lab / DEM (DEM − lab)`)]);
  const body = table.createTBody();
  const addRow = (label, values) => {
    if (values.every(v => v === null)) return;
    const row = body.insertRow();
    cell(row, label);
    for (const v of values) cell(row, v ?? "—");
  };
  const macro = items.map(c => c.best?.macro_properties);
  for (const [label, value, key] of MACRO_ROWS)
    addRow(label, macro.map(m => (m && (value(m.experimental) ?? value(m.simulated)) != null
      ? `${fmt(value(m.experimental))} / ${fmt(value(m.simulated))}${percent(m.relative_difference[key])}` : null)));
  // A peak per test, by σ3 (the n-th test at a σ3 against the n-th of the others).
  const keys = [...new Set(macro.flatMap(m => (m ? testKeys(m.experimental.tests) : [])))];
  for (const key of keys) {
    const [sigma3, n] = key.split("#").map(Number);
    addRow(`peak σd ${sigma3 === 0 ? "in UCS" : `at σ3 ${sigma3} MPa`}${n ? ` (specimen ${n + 1})` : ""} (MPa)`, macro.map(m => {
      const i = m ? testKeys(m.experimental.tests).indexOf(key) : -1;
      if (i < 0) return null;
      const lab = m.experimental.tests[i].peak_deviatoric_stress_mpa, dem = m.simulated.tests[i].peak_deviatoric_stress_mpa;
      return `${fmt(lab)} / ${fmt(dem)}${lab && dem !== null ? percent((dem - lab) / Math.abs(lab)) : ""}`;
    }));
  }
}
function testKeys(tests) {
  const seen = {};
  return tests.map(t => `${t.confining_pressure_mpa}#${(seen[t.confining_pressure_mpa] = (seen[t.confining_pressure_mpa] ?? -1) + 1)}`);
}
async function compareView(ids) {
  const view = show("tpl-compare");
  view.querySelector("#compare-title").textContent = `Calibrations ${ids.join(", ")} side by side`;
  const status = view.querySelector("#compare-status");
  if (ids.length < 2) { status.textContent = "Choose two or more calibrations to compare (#/compare/3,5)."; return; }
  let items;
  try {
    items = await Promise.all(ids.map(async id => {
      const summary = await api(`/calibrations/${id}`);
      // Without an evaluation yet there is no best: the calibration is compared by its settings alone.
      const best = summary.best_evaluation_index === null ? null : await api(`/calibrations/${id}/best`);
      return { summary, best };
    }));
  } catch (error) { status.textContent = error.message; return; }
  status.textContent = items.some(c => !FINISHED.includes(c.summary.status))
    ? "Some of these calibrations have not finished: their intervals come when they do." : "";
  compareSettings(view.querySelector("#compare-settings"), items);
  compareParameters(view.querySelector("#compare-parameters"), items);
  compareMacro(view.querySelector("#compare-macro"), items);
  const curves = view.querySelector("#compare-curves");
  const tests = items.map(c => (c.best ? bestCurveTests(c.best) : []));
  const ranges = sharedRanges(tests);
  items.forEach((c, k) => {
    const column = curves.appendChild(document.createElement("div"));
    column.dataset.calibration = c.summary.id;
    const heading = column.appendChild(document.createElement("h4"));
    heading.textContent = `#${c.summary.id}${c.summary.name ? ` ${c.summary.name}` : ""}: ${sampleText(c.summary.sample)}, best R2 ${fmt(c.summary.best_r2)}`;
    const [stress, volume] = ["stress", "volume"].map(name => {
      const chart = column.appendChild(document.createElement("div"));
      chart.className = `chart ${name}`;
      return chart;
    });
    if (!c.best) { placeholder(stress, "No evaluation yet."); return; }
    curveCharts(stress, volume, tests[k], [], ranges);
  });
  curves.dataset.drawn = "true";
}

async function calibrationView(id) {
  const view = show("tpl-calibration");
  view.querySelector("#title").textContent = `Calibration ${id}`;
  view.querySelectorAll("a[data-href]").forEach(a => (a.href = `/calibrations/${id}/${a.dataset.href}`));
  view.querySelector("#cancel").addEventListener("click", () => api(`/calibrations/${id}/cancel`, { method: "POST" }).catch(e => alert(e.message)));
  const costKey = `demcal_cost_${id}`, cost = JSON.parse(sessionStorage.getItem(costKey) || "null");
  const costLine = view.querySelector("#cost-estimate");
  if (cost) { costLine.hidden = false; costLine.textContent = `Estimated cost: ${cost.summary}`; }
  const history = [];
  const evaluationsBody = view.querySelector("#evaluations tbody");
  let bestShownFor = null;

  let bestTests = null, posteriorBands = [];
  const drawHistory = () => r2Chart(view.querySelector("#r2-chart"), history);
  const drawCurves = () => curveCharts(view.querySelector("#stress-chart"), view.querySelector("#volume-chart"), bestTests, posteriorBands);
  const addEvaluation = e => {
    history.push(e);
    const row = evaluationsBody.insertRow(0);
    cell(row, e.index); cell(row, e.run);
    cell(row, Object.entries(e.parameters).map(([k, v]) => `${k} ${v.toPrecision(4)}`).join(", "));
    // An evaluation stopped early has no R2, only what it certainly is at least.
    cell(row, e.r2_lower_bound !== null && e.r2 === null ? `≥ ${fmt(e.r2_lower_bound)}` : fmt(e.r2));
    cell(row, e.optimizer_fields?.low_fidelity ? `${e.status} (cheap sample)` : e.status).className = `status-${e.status}`;
    cell(row, e.tests.map(t => t.diagnostics.bonds_created ? `${(100 * t.diagnostics.bonds_at_loading_start / t.diagnostics.bonds_created).toFixed(0)} %` : "—").join(" / "));
    cell(row, e.duration_s.toFixed(1));
  };
  const showProgress = async summary => {
    const line = view.querySelector("#status-line");
    line.className = `status-${summary.status}`;
    const left = summary.estimated_time_left_s ? `, ≤ ${(summary.estimated_time_left_s / 60).toFixed(0)} min left` : "";
    line.textContent = `${summary.status}${summary.status_reason ? ` (${summary.status_reason})` : ""}: ${summary.evaluations_done} / ${summary.max_evaluations} evaluations` +
      (summary.stopped_early_evaluations ? ` (${summary.stopped_early_evaluations} stopped early)` : "") +
      `, best R2 ${fmt(summary.best_r2)}, simulations ${(summary.simulation_cpu_seconds / 60).toFixed(1)} CPU min${left}`;
    updateWarnings(summary);
    view.querySelector("#cancel").disabled = FINISHED.includes(summary.status);
    if (FINISHED.includes(summary.status)) { costLine.hidden = true; sessionStorage.removeItem(costKey); }
    if (FINISHED.includes(summary.status) && summary.best_r2 !== null && !view.querySelector("#noise-floor-result").textContent)
      view.querySelector("#noise-floor").disabled = false;
    if (summary.best_evaluation_index !== null && summary.best_evaluation_index !== bestShownFor) {
      bestShownFor = summary.best_evaluation_index;
      const best = await api(`/calibrations/${id}/best`);
      bestTests = bestCurveTests(best);
      drawCurves();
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
        ...(best.value_tests || []).flatMap(t => Object.entries(t.lab_values).map(([name, value]) => [
          `${t.test_type} at σ3 ${t.confining_pressure_mpa} MPa, ${VALUE_NAMES[name] || name}: lab / DEM`,
          `${fmt(value)} / ${fmt(t.simulated_values ? t.simulated_values[name] : null)}`, `term ${fmt(t.r2)}`])),
        ...(macro.simulated.ucs_to_tensile_ratio !== null ? [["UCS/σt: lab / DEM", `${fmt(macro.experimental.ucs_to_tensile_ratio)} / ${fmt(macro.simulated.ucs_to_tensile_ratio)}`, ""]] : [])];
      for (const [name, value, note] of rows) { const r = body.insertRow(); cell(r, name); cell(r, value); cell(r, note && !/^(interval|R2|term)/.test(String(note)) ? `rel. diff ${note}` : note); }
      // The resolution beside the answer: the microparameters hold for this sample (docs/scale.md).
      view.querySelector("#resolution").textContent = best.resolution ? best.resolution.statement : "";
    }
    if (summary.uncertainty && !view.querySelector("#uncertainty").dataset.shown) showUncertainty(summary.uncertainty);
  };
  const updateWarnings = summary => {
    // Rebuilt only when they change, so that a group the user opened stays open.
    // The intervals' warnings include the posterior's trade-offs (demcal/observations.py).
    const sources = [["lab data and request", summary.warnings], ["intervals", summary.uncertainty?.warnings]];
    const container = view.querySelector("#warnings"), key = JSON.stringify(sources);
    if (container.dataset.key !== key) { container.dataset.key = key; showWarnings(container, sources); }
  };
  const showPairPlot = () => {
    // The server draws it (service/plots.py): the placeholder stays until the image has loaded.
    const box = view.querySelector("#pairs-box"), text = box.querySelector("#pairs-placeholder");
    text.textContent = "Drawing the pair plot…";
    const image = new Image();
    image.id = "pairs";
    image.alt = "evaluated points pair by pair, coloured by R2, the set indistinguishable from the best ringed";
    image.addEventListener("load", () => box.replaceChildren(image));
    image.addEventListener("error", () => (text.textContent = "No pair plot could be drawn for this calibration."));
    image.src = `/calibrations/${id}/plots/pairs.svg`;
  };
  const showPosterior = posterior => {
    const section = view.querySelector("#posterior");
    section.hidden = false;
    cornerPlot(section.querySelector("#corner"), posterior, PARAMETER_UNITS);
    const body = section.querySelector("#predictive tbody");
    body.replaceChildren();
    for (const band of posterior.bands) {
      const r = body.insertRow();
      cell(r, band.name); cell(r, fmt(band.lab_value)); cell(r, fmt(band.median));
      cell(r, `${fmt(band.lower)} – ${fmt(band.upper)}`); cell(r, band.covers_lab ? "yes" : "no");
    }
    posteriorBands = posterior.bands;
    if (bestTests) drawCurves();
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
        `${fmt(posterior.effective_sample_size)} effective draws.` :
      `${uncertainty.method}: the expected floor, what the truth itself scores against a specimen, is R2 ${fmt(uncertainty.expected_floor)}; ` +
      `${how}; ${uncertainty.indistinguishable.length} evaluation(s) lie within ${uncertainty.floor_multiple} floors of the best ${fmt(uncertainty.best_r2)}.`;
    if (posterior) showPosterior(posterior);
    // A prediction simulates draws of the posterior (POST /calibrations/{id}/predictions: 409 without one).
    const draws = posterior?.samples?.length || 0;
    if (draws >= 2) {
      view.querySelector("#prediction").hidden = false;
      const input = view.querySelector("#prediction-draws");
      input.max = Math.min(32, draws);
      input.value = Math.min(Number(input.value), Number(input.max));
    }
    showPairPlot();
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

  predictionForm(view, id);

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
  const compared = location.hash.match(/^#\/compare\/([\d,]*)$/);
  if (compared) return compareView([...new Set(compared[1].split(",").filter(Boolean))]);
  if (location.hash === "#/new") return newView();
  return listView();
}

const keyInput = document.getElementById("api-key");
keyInput.value = apiKey();
keyInput.addEventListener("change", () => { setApiKey(keyInput.value.trim()); route(); });
if (apiKey()) setApiKey(apiKey());
window.addEventListener("hashchange", route);
fetch("/parameters").then(r => r.json()).then(meta => {
  FINISHED = meta.job_statuses.finished;
  PARAMETER_UNITS = Object.fromEntries(meta.parameters.map(p => [p.name, p.unit]));
}).finally(route);
