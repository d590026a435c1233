// granflow-view's page: the job list (polled every 2 s), and for the job
// picked its server-sent events (granflow/view.py): state, progress (the
// health series), whole snapshots drawn as heat maps with the channel's
// geometry over them. Nothing is fetched from anywhere but this view.
"use strict";

const $ = (id) => document.getElementById(id);
const view = {
  selected: null,     // job id
  source: null,       // its EventSource
  geometry: null,     // walls, plate, slot, inserts (or null)
  snapshot: null,     // the latest whole snapshot, fields decoded
  health: { overlap: [], kinetic: [] },
  serverOk: true,
  drawn: 0,           // snapshots drawn (the test reads it)
};

// Viridis, 11 stops.
const VIRIDIS = [[68, 1, 84], [72, 35, 116], [64, 67, 135], [52, 94, 141], [41, 120, 142],
  [32, 144, 140], [34, 167, 132], [68, 190, 112], [121, 209, 81], [189, 222, 38], [253, 231, 37]];
function colour(u) {
  u = Math.min(1, Math.max(0, u));
  const x = u * (VIRIDIS.length - 1);
  const i = Math.min(VIRIDIS.length - 2, Math.floor(x));
  const f = x - i, a = VIRIDIS[i], b = VIRIDIS[i + 1];
  return [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])];
}

function banner(text, ok) {
  const b = $("banner");
  b.textContent = text;
  b.classList.toggle("ok", !!ok);
  b.classList.remove("hidden");
  if (ok) setTimeout(() => { if (view.serverOk) b.classList.add("hidden"); }, 4000);
}

function message(text) {
  const m = $("job-message");
  m.textContent = text;
  m.classList.toggle("hidden", !text);
}

function fmt(x, digits = 3) {
  return Number.isFinite(x) ? Number(x).toPrecision(digits) : "-";
}

function fmtSeconds(s) {
  if (!(s >= 0)) return "-";
  if (s < 90) return `${Math.round(s)} s`;
  if (s < 5400) return `${Math.round(s / 60)} min`;
  return `${(s / 3600).toFixed(1)} h`;
}

function fraction(p) {
  return p && p.end_time > 0 ? Math.min(1, Math.max(0, p.time / p.end_time)) : 0;
}

async function refreshJobs() {
  let body;
  try {
    const r = await fetch("/api/jobs");
    body = await r.json();
    if (!r.ok) {
      view.serverOk = false;
      banner(body.code === "UNAVAILABLE"
        ? `granflow server unreachable: ${body.error} (retrying every 2 s)`
        : `granflow server refused: ${body.code}: ${body.error}`, false);
      return;
    }
  } catch (e) {
    view.serverOk = false;
    banner(`granflow-view is not answering (${e.message}); retrying`, false);
    return;
  }
  if (!view.serverOk) banner("granflow server is back", true);
  view.serverOk = true;
  $("server").textContent = body.server;
  renderJobs(body.jobs);
}

function renderJobs(jobs) {
  const tbody = document.querySelector("#jobs tbody");
  tbody.replaceChildren();
  $("jobs-empty").classList.toggle("hidden", jobs.length > 0);
  for (const j of jobs) {
    const tr = document.createElement("tr");
    tr.dataset.id = j.id;
    if (j.id === view.selected) tr.classList.add("selected");
    const p = j.progress;
    const done = j.state === "SUCCEEDED" ? 1 : fraction(p);
    const cells = [j.id, j.label || j.scene_name, j.state, null,
      j.state === "RUNNING" && p ? fmtSeconds(p.eta_seconds) : "",
      j.state === "RUNNING" && p ? `${fmt(p.speed)} p-s/s` : ""];
    cells.forEach((text, k) => {
      const td = document.createElement("td");
      if (k === 3) {
        const bar = document.createElement("span");
        bar.className = "bar";
        bar.title = p ? `${p.phase} t = ${fmt(p.time, 4)} / ${fmt(p.end_time, 4)}` : "";
        const fill = document.createElement("div");
        fill.style.width = `${(100 * done).toFixed(1)}%`;
        bar.appendChild(fill);
        td.appendChild(bar);
        td.dataset.fraction = done.toFixed(4);
        if (p && p.phase === "settling") td.append(" settling");
      } else {
        td.textContent = text;
      }
      if (k === 2) td.className = `state-${j.state}`;
      tr.appendChild(td);
    });
    tr.addEventListener("click", () => select(j.id));
    tbody.appendChild(tr);
  }
}

async function select(id) {
  if (view.source) view.source.close();
  view.selected = id;
  view.snapshot = null;
  view.health = { overlap: [], kinetic: [] };
  document.querySelectorAll("#jobs tbody tr").forEach(
    (tr) => tr.classList.toggle("selected", tr.dataset.id === id));
  $("job-panel").classList.remove("hidden");
  $("job-title").textContent = id;
  message("");
  $("no-snapshots").classList.add("hidden");
  try {
    const r = await fetch(`/api/jobs/${encodeURIComponent(id)}`);
    const body = await r.json();
    if (view.selected !== id) return;  // another job was picked meanwhile
    if (!r.ok) { message(body.error); return; }
    view.geometry = body.geometry;
    updateJob(body.job);
  } catch (e) {
    message(`granflow-view is not answering: ${e.message}`);
    return;
  }
  openEvents(id);
}

function openEvents(id) {
  const es = new EventSource(`/api/jobs/${encodeURIComponent(id)}/events`);
  view.source = es;
  es.addEventListener("job", (e) => updateJob(JSON.parse(e.data)));
  es.addEventListener("progress", (e) => {
    const p = JSON.parse(e.data);
    showProgress(p);
    addHealth(p);
  });
  es.addEventListener("snapshot", (e) => {
    view.snapshot = decode(JSON.parse(e.data));
    updateFieldPicker();
    draw();
  });
  es.addEventListener("connection", (e) => {
    const c = JSON.parse(e.data);
    view.serverOk = c.connected;
    banner(c.message, c.connected);
  });
  es.addEventListener("problem", (e) => message(JSON.parse(e.data).message));
  es.addEventListener("end", () => {
    es.close();
    if (view.source === es) view.source = null;
    if (!view.snapshot) $("no-snapshots").classList.remove("hidden");
  });
}

function updateJob(j) {
  $("job-title").textContent = `${j.id}  ${j.label || j.scene_name}  (${j.grains} grains)`;
  const status = $("job-status");
  status.textContent = j.state + (j.error ? `: ${j.error}` : "");
  status.className = `state-${j.state}`;
  const link = $("download");
  link.classList.toggle("hidden", j.state !== "SUCCEEDED");
  link.href = `/api/jobs/${encodeURIComponent(j.id)}/result`;
  link.textContent = `download ${j.id}.h5 (${(j.result_bytes / 1048576).toFixed(1)} MB)`;
  if (j.progress) showProgress(j.progress);
}

function showProgress(p) {
  $("job-status").dataset.time = p.time;
  const eta = p.eta_seconds >= 0 ? `, ${fmtSeconds(p.eta_seconds)} left` : "";
  $("progress-info").textContent =
    `${p.phase} t = ${fmt(p.time, 4)} / ${fmt(p.end_time, 4)}${eta}, ${fmt(p.speed)} p-s/s, ` +
    `${p.discharged} discharged`;
}

function decode(s) {
  for (const name of Object.keys(s.fields)) {
    const bytes = Uint8Array.from(atob(s.fields[name].data), (c) => c.charCodeAt(0));
    s.fields[name].values = new Float32Array(bytes.buffer);
  }
  return s;
}

function updateFieldPicker() {
  const select = $("field");
  const names = Object.keys(view.snapshot.fields);
  const have = Array.from(select.options).map((o) => o.value);
  if (names.join() === have.join()) return;
  const keep = select.value;
  select.replaceChildren(...names.map((n) => new Option(n, n)));
  if (names.includes(keep)) select.value = keep;
}

function draw() {
  const s = view.snapshot;
  if (!s) return;
  const name = $("field").value;
  const f = s.fields[name];
  if (!f) return;
  const x0 = s.x_edges[0], x1 = s.x_edges[s.nx], y0 = s.y_edges[0], y1 = s.y_edges[s.ny];
  const canvas = $("map");
  const W = 320, H = Math.max(60, Math.min(640, Math.round(W * (y1 - y0) / (x1 - x0))));
  canvas.width = W;
  canvas.height = H;
  let lo = 0, hi = 1;
  if ($("scale").value === "auto") {
    lo = Infinity; hi = -Infinity;
    for (const v of f.values) if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    if (!Number.isFinite(lo)) { lo = 0; hi = 1; }
    if (hi === lo) hi = lo + 1e-12;
  }
  const img = new ImageData(s.nx, s.ny);
  for (let j = 0; j < s.ny; ++j) {
    for (let i = 0; i < s.nx; ++i) {
      const v = f.values[j * s.nx + i];
      const k = 4 * ((s.ny - 1 - j) * s.nx + i);  // y up
      const c = Number.isFinite(v) ? colour((v - lo) / (hi - lo)) : [235, 235, 235];
      img.data[k] = c[0]; img.data[k + 1] = c[1]; img.data[k + 2] = c[2]; img.data[k + 3] = 255;
    }
  }
  const off = document.createElement("canvas");
  off.width = s.nx; off.height = s.ny;
  off.getContext("2d").putImageData(img, 0, 0);
  const ctx = canvas.getContext("2d");
  ctx.imageSmoothingEnabled = false;
  ctx.drawImage(off, 0, 0, W, H);
  overlay(ctx, x0, x1, y0, y1, W, H);
  legend(lo, hi, f.unit);
  $("frame-info").textContent = `${name} at t = ${fmt(s.time, 4)} (frame ${s.frame})`;
  view.drawn += 1;
}

function overlay(ctx, x0, x1, y0, y1, W, H) {
  const g = view.geometry;
  if (!g) return;
  const X = (x) => (x - x0) / (x1 - x0) * W;
  const Y = (y) => H - (y - y0) / (y1 - y0) * H;
  ctx.strokeStyle = "#222";
  ctx.lineWidth = 4;
  ctx.beginPath();  // the side walls
  ctx.moveTo(X(0), Y(y0)); ctx.lineTo(X(0), Y(y1));
  ctx.moveTo(X(g.width), Y(y0)); ctx.lineTo(X(g.width), Y(y1));
  ctx.stroke();
  ctx.strokeStyle = "#c62828";  // the plate, with the slot open
  ctx.beginPath();
  ctx.moveTo(X(0), Y(0)); ctx.lineTo(X(g.slot_centre - g.slot_width / 2), Y(0));
  ctx.moveTo(X(g.slot_centre + g.slot_width / 2), Y(0)); ctx.lineTo(X(g.width), Y(0));
  ctx.stroke();
  ctx.fillStyle = "rgba(90, 90, 90, 0.85)";
  ctx.strokeStyle = "#222";
  ctx.lineWidth = 1.5;
  for (const ins of g.inserts) {
    ctx.beginPath();
    ctx.ellipse(X(ins.x), Y(ins.height), ins.diameter / 2 / (x1 - x0) * W,
      ins.diameter / 2 / (y1 - y0) * H, 0, 0, 2 * Math.PI);
    ctx.fill();
    ctx.stroke();
  }
}

function legend(lo, hi, unit) {
  const c = $("legend"), ctx = c.getContext("2d");
  for (let y = 0; y < c.height; ++y) {
    const rgb = colour(1 - y / (c.height - 1));
    ctx.fillStyle = `rgb(${rgb[0]},${rgb[1]},${rgb[2]})`;
    ctx.fillRect(0, y, c.width, 1);
  }
  $("legend-max").textContent = fmt(hi);
  $("legend-min").textContent = fmt(lo);
  $("legend-unit").textContent = unit && unit !== "1" ? unit : "";
}

function addHealth(p) {
  const h = view.health;
  for (const [key, v] of [["overlap", p.max_overlap_ratio], ["kinetic", p.kinetic_per_grain]]) {
    h[key].push([p.step, v]);
    if (h[key].length > 600) h[key].shift();
    sparkline($(key), h[key]);
  }
}

function sparkline(canvas, points) {
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  const finite = points.filter((q) => Number.isFinite(q[1]));
  if (finite.length < 2) return;
  const t0 = finite[0][0], t1 = finite[finite.length - 1][0] || t0 + 1;
  let lo = Math.min(...finite.map((q) => q[1])), hi = Math.max(...finite.map((q) => q[1]));
  if (hi === lo) hi = lo + 1e-12;
  ctx.strokeStyle = "#1976d2";
  ctx.lineWidth = 1.5;
  ctx.beginPath();
  finite.forEach((q, k) => {
    const x = 4 + (q[0] - t0) / Math.max(1e-12, t1 - t0) * (canvas.width - 8);
    const y = canvas.height - 12 - (q[1] - lo) / (hi - lo) * (canvas.height - 20);
    if (k === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
  });
  ctx.stroke();
  ctx.fillStyle = "#444";
  ctx.font = "10px sans-serif";
  ctx.fillText(`${fmt(lo)} .. ${fmt(hi)}`, 4, canvas.height - 2);
}

$("field").addEventListener("change", draw);
$("scale").addEventListener("change", draw);
refreshJobs();
setInterval(refreshJobs, 2000);
