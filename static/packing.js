// Packing view: owns the snapshots of realization 0 of a finished run
// (/api/runs/{id}/snapshots, fetched one at a time and cached), the test
// selector and strain slider, and drawing one snapshot with plotly: disks to
// scale with their periodic images, rattlers in orange, force chains in five
// width classes of the total contact force |f_n n + f_t t| (the normal force
// in runs stored before friction), sliding contacts (at the Coulomb limit)
// marked in green, and the rose of contact normals with the fabric anisotropy.
//
// One snapshot at a time.  Disks are polygons of one scatter trace each for
// the backbone and the rattlers (outlines separated by null, filled "toself"),
// with the periodic images of disks that cross the box edge.  A contact's
// segment runs from x_i to x_i - branch (the image of x_j in contact); shifted
// by every box translation and clipped by the box, it also gives the piece from
// x_j to x_j + branch on the other side when it crosses the boundary (and the
// third piece of one that crosses near a corner).  Force classes are traces of
// increasing width.

import { api } from "./api.js";
import { COLORS, PLOT_CONFIG, TEST_LABEL, markStrain } from "./plots.js";
import { bracket, fmt, snapshotUnit } from "./units.js";

// runId: the run shown; wanted: the run whose listing is loading
const packing = { runId: null, wanted: null, list: [], tests: [], cache: new Map(), shown: null, token: 0,
  timer: null };
const $ = (sel) => document.querySelector(sel);
const DISK_SIDES = 20;
// edges of f/<f>: classes [0, 0.5), [0.5, 1), [1, 1.5), [1.5, 2.5), >= 2.5
const FORCE_EDGES = [0.5, 1.0, 1.5, 2.5];
const FORCE_WIDTHS = [0.6, 1.3, 2.2, 3.4, 5.0];
const FORCE_COLORS = ["#c9a9a6", "#b5736b", "#9e3d33", "#7f1d14", "#4d0a05"];
const SLIDING_COLOR = "#1a9e3f";
const ROSE_BINS = 36;
const SNAPSHOT_CACHE = 24;

function clipSegment(x0, y0, x1, y1, Lx, Ly) {
  // Liang-Barsky: the part of the segment inside [0, Lx] x [0, Ly], or null
  let t0 = 0, t1 = 1;
  const dx = x1 - x0, dy = y1 - y0;
  for (const [p, q] of [[-dx, x0], [dx, Lx - x0], [-dy, y0], [dy, Ly - y0]]) {
    if (p === 0) {
      if (q < 0) return null;
    } else {
      const t = q / p;
      if (p < 0) { if (t > t0) t0 = t; } else if (t < t1) t1 = t;
    }
  }
  if (!(t0 < t1)) return null;
  return [x0 + t0 * dx, y0 + t0 * dy, x0 + t1 * dx, y0 + t1 * dy];
}

function totalForce(snap) {
  // |f_n n + f_t t| per contact; the normal force where the run has no force_t
  if (snap.force_total) return snap.force_total;
  if (snap.force_t) return snap.force.map((fn, c) => Math.hypot(fn, snap.force_t[c]));
  return snap.force;
}

function contactPieces(snap) {
  // per force class: x, y arrays of clipped pieces separated by null; the
  // sliding contacts' pieces once more in `sliding`
  const { pos, branch, contact_i: ci, Lx, Ly } = snap;
  const force = totalForce(snap);
  const slides = snap.sliding || [];
  const m = force.length;
  const mean = m ? force.reduce((a, b) => a + b, 0) / m : 1;
  const classes = FORCE_WIDTHS.map(() => ({ x: [], y: [], n: 0 }));
  const sliding = { x: [], y: [], n: 0 };
  let pieces = 0, crossing = 0;
  for (let c = 0; c < m; c++) {
    const [xi, yi] = pos[ci[c]];
    const [lx, ly] = branch[c];
    const ratio = force[c] / mean;
    let k = 0;
    while (k < FORCE_EDGES.length && ratio >= FORCE_EDGES[k]) k++;
    const cls = classes[k];
    let here = 0;
    for (const sx of [0, -Lx, Lx]) {
      for (const sy of [0, -Ly, Ly]) {
        const piece = clipSegment(xi + sx, yi + sy, xi - lx + sx, yi - ly + sy, Lx, Ly);
        if (!piece) continue;
        cls.x.push(piece[0], piece[2], null);
        cls.y.push(piece[1], piece[3], null);
        if (slides[c]) {
          sliding.x.push(piece[0], piece[2], null);
          sliding.y.push(piece[1], piece[3], null);
        }
        here++;
      }
    }
    cls.n++;
    if (slides[c]) sliding.n++;
    pieces += here;
    if (here > 1) crossing++;
  }
  return { classes, sliding, pieces, crossing, mean };
}

function diskOutlines(snap) {
  const { pos, radius, rattler, Lx, Ly } = snap;
  const backbone = { x: [], y: [] }, rattlers = { x: [], y: [] };
  const cos = [], sin = [];
  for (let s = 0; s <= DISK_SIDES; s++) {
    cos.push(Math.cos((2 * Math.PI * s) / DISK_SIDES));
    sin.push(Math.sin((2 * Math.PI * s) / DISK_SIDES));
  }
  let images = 0;
  for (let p = 0; p < radius.length; p++) {
    const [x, y] = pos[p];
    const r = radius[p];
    const target = rattler[p] ? rattlers : backbone;
    const xs = [0], ys = [0];
    if (x - r < 0) xs.push(Lx); else if (x + r > Lx) xs.push(-Lx);
    if (y - r < 0) ys.push(Ly); else if (y + r > Ly) ys.push(-Ly);
    for (const sx of xs) {
      for (const sy of ys) {
        if (sx || sy) images++;
        for (let s = 0; s <= DISK_SIDES; s++) {
          target.x.push(x + sx + r * cos[s]);
          target.y.push(y + sy + r * sin[s]);
        }
        target.x.push(null);
        target.y.push(null);
      }
    }
  }
  return { backbone, rattlers, images };
}

function fabricOf(snap) {
  // F = (1/m) sum_c n n over the contacts (unweighted, trace 1), n = branch/|branch|
  let fxx = 0, fyy = 0, fxy = 0;
  const angles = [];
  for (const [lx, ly] of snap.branch) {
    const len = Math.hypot(lx, ly);
    const nx = lx / len, ny = ly / len;
    fxx += nx * nx; fyy += ny * ny; fxy += nx * ny;
    const deg = (Math.atan2(ny, nx) * 180) / Math.PI;
    angles.push((deg + 360) % 360, (deg + 540) % 360);
  }
  const m = snap.branch.length || 1;
  fxx /= m; fyy /= m; fxy /= m;
  return {
    fxx, fyy, fxy, angles,
    ratio: (fxx - fyy) / (fxx + fyy),
    // P(theta) = (1/2pi)(1 + a cos 2(theta - theta_a)) has this second moment
    a: 2 * Math.hypot(fxx - fyy, 2 * fxy),
    thetaA: ((0.5 * Math.atan2(2 * fxy, fxx - fyy) * 180) / Math.PI + 180) % 180,
  };
}

function rattlerRule(snap) {
  // the rule follows the contact law (solver/measure.py rattler_min_contacts)
  if (snap.rattler_min_contacts == null) return "";
  return snap.rattler_min_contacts === 2 ? ": a frictional disk needs 2 contacts to carry load"
    : ": a frictionless disk needs d + 1 = 3";
}

function strainText(info) {
  const name = info.strain_name === "gamma" ? "γ" : "ε_v";
  return `${name} = ${info.strain == null ? "–" : info.strain.toFixed(5)}`;
}

function drawPackingFigure(snap, info) {
  const el = $("#fig-packing");
  const disks = diskOutlines(snap);
  const contacts = contactPieces(snap);
  const labels = ["f/⟨f⟩ < 0.5", "f/⟨f⟩ 0.5–1", "f/⟨f⟩ 1–1.5", "f/⟨f⟩ 1.5–2.5", "f/⟨f⟩ ≥ 2.5"];
  const traces = [
    { x: disks.backbone.x, y: disks.backbone.y, mode: "lines", fill: "toself", name: "disks",
      fillcolor: "rgba(31, 95, 168, 0.10)", line: { color: "#8c99a6", width: 0.6 }, hoverinfo: "skip",
      meta: "disks" },
    { x: disks.rattlers.x, y: disks.rattlers.y, mode: "lines", fill: "toself", name: "rattlers",
      fillcolor: "rgba(242, 166, 35, 0.55)", line: { color: "#b87400", width: 0.8 }, hoverinfo: "skip",
      meta: "rattlers" },
  ];
  contacts.classes.forEach((cls, k) => {
    if (!cls.n) return;
    traces.push({ x: cls.x, y: cls.y, mode: "lines", name: labels[k], hoverinfo: "skip", meta: `force-${k}`,
      line: { color: FORCE_COLORS[k], width: FORCE_WIDTHS[k] } });
  });
  if (contacts.sliding.n) {
    traces.push({ x: contacts.sliding.x, y: contacts.sliding.y, mode: "lines", name: "sliding (|f_t| = μ f_n)",
      hoverinfo: "skip", meta: "sliding", line: { color: SLIDING_COLOR, width: 1.6, dash: "dot" } });
  }
  const layout = {
    title: { text: `${TEST_LABEL[info.test]} at ${strainText(info)}<br>record ${info.record}, t = ${fmt(info.time)} `
      + `${snapshotUnit("time")}`, font: { size: 14 } },
    xaxis: { range: [0, snap.Lx], title: { text: `x${bracket(snapshotUnit("pos"))}` }, showgrid: false, zeroline: false, constrain: "domain" },
    yaxis: { range: [0, snap.Ly], title: { text: `y${bracket(snapshotUnit("pos"))}` }, showgrid: false, zeroline: false,
      scaleanchor: "x", scaleratio: 1, constrain: "domain" },
    shapes: [{ type: "rect", xref: "x", yref: "y", x0: 0, y0: 0, x1: snap.Lx, y1: snap.Ly,
      line: { color: "#1d232a", width: 1 } }],
    // legend below: beside the box it takes half of a narrow cell
    legend: { font: { size: 11 }, orientation: "h", y: -0.12 },
    margin: { t: 65, r: 10, b: 50, l: 60 },
    plot_bgcolor: "white",
  };
  const nRattlers = snap.rattler.filter(Boolean).length;
  Object.assign(el.dataset, {
    disks: String(snap.radius.length), diskImages: String(disks.images), rattlers: String(nRattlers),
    contacts: String(snap.force.length), segments: String(contacts.pieces), crossing: String(contacts.crossing),
    sliding: String(contacts.sliding.n),
  });
  return Plotly.react(el, traces, layout, PLOT_CONFIG).then(() => ({ contacts, nRattlers }));
}

function drawRose(snap, info) {
  const el = $("#fig-rose");
  const fabric = fabricOf(snap);
  const width = 360 / ROSE_BINS;
  const counts = new Array(ROSE_BINS).fill(0);
  for (const deg of fabric.angles) counts[Math.min(ROSE_BINS - 1, Math.floor(deg / width))]++;
  const centers = counts.map((_, k) => (k + 0.5) * width);
  const mean = fabric.angles.length / ROSE_BINS;
  const curve = [];
  for (let deg = 0; deg <= 360; deg += 2) {
    curve.push(mean * (1 + fabric.a * Math.cos((2 * (deg - fabric.thetaA) * Math.PI) / 180)));
  }
  const traces = [
    { type: "barpolar", theta: centers, r: counts, width: counts.map(() => width), name: "contact normals",
      marker: { color: "rgba(31, 95, 168, 0.55)", line: { color: "#1f5fa8", width: 0.5 } }, meta: "rose",
      hovertemplate: "%{theta:.0f}°: %{r} normals<extra></extra>" },
    { type: "scatterpolar", mode: "lines", theta: curve.map((_, k) => 2 * k), r: curve,
      name: "(2m/36)(1 + a cos 2(θ − θ_a))", line: { color: COLORS.model, width: 2 }, meta: "fabric",
      hoverinfo: "skip" },
  ];
  const layout = {
    // two lines: one would be clipped in the half-width figure of a 900 px window
    title: { text: `Contact normals n and −n per ${width}° bin<br>(F_xx − F_yy)/(F_xx + F_yy) = `
      + `${fabric.ratio.toFixed(4)}`, font: { size: 14 } },
    polar: { angularaxis: { direction: "counterclockwise", rotation: 0, dtick: 45 },
      radialaxis: { angle: 90, tickangle: 90 } },
    legend: { orientation: "h", y: -0.1, font: { size: 11 } },
    margin: { t: 75, r: 30, b: 60, l: 30 },
    showlegend: true,
  };
  Object.assign(el.dataset, { normals: String(fabric.angles.length), anisotropy: String(fabric.ratio),
    deviatoric: String(fabric.a), direction: String(fabric.thetaA) });
  return Plotly.react(el, traces, layout, PLOT_CONFIG).then(() => fabric);
}

async function fetchSnapshot(runId, k) {
  const key = `${runId}/${k}`;
  if (packing.cache.has(key)) return packing.cache.get(key);
  const snap = await api.snapshot(runId, k);
  packing.cache.set(key, snap);
  while (packing.cache.size > SNAPSHOT_CACHE) packing.cache.delete(packing.cache.keys().next().value);
  return snap;
}

function currentSnapshots() {
  const test = $("#snap-test").value;
  return packing.list.filter((s) => s.test === test);
}

function sliderLabel() {
  const info = currentSnapshots()[Number($("#snap-slider").value)];
  if (info) $("#snap-label").textContent = `${strainText(info)} · ${Number($("#snap-slider").value) + 1} of `
    + `${currentSnapshots().length}`;
  return info;
}

async function showSnapshot() {
  const runId = packing.runId;
  const info = sliderLabel();
  if (!info || !runId) return;
  const token = ++packing.token;
  const snap = await fetchSnapshot(runId, info.index);
  if (token !== packing.token || runId !== packing.runId) return;
  const [drawn, fabric] = await Promise.all([drawPackingFigure(snap, info), drawRose(snap, info)]);
  if (token !== packing.token) return;
  markStrain(info);
  $("#snap-realization").textContent = String(info.realization);
  const n = snap.radius.length;
  $("#packing-note").textContent = [
    `${n} disks (${drawn.nRattlers} rattlers, in orange: fewer than ${snap.rattler_min_contacts ?? 3} contacts, `
      + `removed iteratively${rattlerRule(snap)}), `
      + `${snap.force.length} contacts, ${drawn.contacts.crossing} of them across the periodic boundary `
      + "(drawn at both sides of the box); line width by the total contact force f/⟨f⟩, "
      + `⟨f⟩ = ${fmt(drawn.contacts.mean)} ${snapshotUnit("force")}`
      + (snap.force_t && snap.force_t.some((f) => f !== 0)
        ? `; ${drawn.contacts.sliding.n} sliding contacts (at the Coulomb limit) dotted in green. ` : ". ")
      + `Stress sigma_v = ${fmt(info.sigma_v)} ${snapshotUnit("sigma_v")}, `
      + `sigma_dev = ${fmt(info.sigma_dev)} ${snapshotUnit("sigma_dev")}.`,
    `Fabric of the contact normals, F = (1/m) Σ_c n⊗n (unweighted, trace 1; the curves' F is weighted by `
      + `particle area): (F_xx − F_yy)/(F_xx + F_yy) = ${fabric.ratio.toFixed(4)}; deviatoric `
      + `a = 2 √((F_xx − F_yy)² + 4 F_xy²) = ${fabric.a.toFixed(4)} along θ_a = ${fabric.thetaA.toFixed(1)}°.`,
  ].join("\n");
  packing.shown = info.index;
  document.body.dataset.packing = String(info.index);
}

function selectTest() {
  const slider = $("#snap-slider");
  const list = currentSnapshots();
  slider.max = String(Math.max(0, list.length - 1));
  slider.value = String(Math.max(0, list.length - 1));
  slider.disabled = list.length < 2;
  return showSnapshot();
}

/** Load a finished run's snapshot list and show its last pure-shear (else first test's) snapshot. */
export async function openPacking(runId) {
  packing.wanted = runId;
  const listing = await api.snapshots(runId);
  if (runId !== packing.wanted) return;
  packing.runId = runId;
  packing.list = listing.snapshots;
  packing.tests = [...new Set(packing.list.map((s) => s.test))];
  const panel = $("#packing-panel");
  if (!packing.list.length) {
    panel.hidden = true;
    return;
  }
  const select = $("#snap-test");
  select.replaceChildren(...packing.tests.map((test) => {
    const option = document.createElement("option");
    option.value = test;
    option.textContent = TEST_LABEL[test];
    return option;
  }));
  select.value = packing.tests.includes("pure_shear") ? "pure_shear" : packing.tests[0];
  panel.hidden = false;
  await selectTest();
}

function onSlider() {
  sliderLabel();
  if (packing.timer) clearTimeout(packing.timer);
  packing.timer = setTimeout(() => showSnapshot().catch(noteError), 60);
}

function noteError(err) {
  $("#packing-note").textContent = `could not load the snapshot: ${err.message}`;
}

/** Remove the drawn snapshot and hide the view (another run is opened). */
export function clearPacking() {
  for (const id of ["fig-packing", "fig-rose"]) {
    const el = document.getElementById(id);
    if (el.data) Plotly.purge(el);
  }
  $("#packing-panel").hidden = true;
  delete document.body.dataset.packing;
  packing.runId = null;
  packing.wanted = null;
}

/** Wire the strain slider and the test selector. */
export function initPacking() {
  // plotly lays a figure out at the width its cell had when it was drawn (at 900 px the two figures were
  // drawn 775 px wide in 430 px cells, clipping titles and the rose): follow the cell's size
  const fit = new ResizeObserver((entries) => {
    for (const entry of entries) if (entry.target.data) Plotly.Plots.resize(entry.target);
  });
  for (const id of ["fig-packing", "fig-rose"]) fit.observe(document.getElementById(id));
  $("#snap-slider").addEventListener("input", onSlider);
  $("#snap-test").addEventListener("change", () => selectTest().catch(noteError));
}
