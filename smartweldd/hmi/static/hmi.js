// The smartweldd operator page. Hand-written, no libraries, no build step: it must work offline on the cell PC.
// Everything it shows comes from the HMI server's WebSocket (smartweldd/hmi/bridge.py); every button sends a
// command there and shows the daemon's answer beside itself. The daemon is the judge of what applies: the
// enabled/disabled buttons follow its state machine (sent with each status), and a refusal is displayed, never
// guessed.
"use strict";

const COLORS = { MoveL: "#0040ff", MoveC: "#00a000", MoveJ: "#e00000" };
const $ = (id) => document.getElementById(id);

const hmi = {
  ws: null, wsState: "connecting", daemon: "connecting", hello: null, status: null, buttons: {},
  program: null, programError: null, path: [], pathDemo: null, progress: null, executionDone: false,
  nextId: 1, pending: new Map(), pattern: [],
  // what the tests and docs/hmi.md read: when each new state reached the screen, on the page's clock
  stats: { transitions: [], messages: 0, connects: 0, daemon_states: [] },
};
window.hmi = hmi;

// ------------------------------------------------------------------------------------------ connection
let backoffMs = 100;
function connect() {
  const url = (location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws";
  const ws = new WebSocket(url);
  hmi.ws = ws;
  ws.onopen = () => { backoffMs = 100; hmi.stats.connects += 1; setWs("up"); };
  ws.onmessage = (ev) => { hmi.stats.messages += 1; onMessage(JSON.parse(ev.data)); };
  ws.onclose = () => {
    if (hmi.ws !== ws) return;
    setWs("down");
    for (const [, p] of hmi.pending) p.resolve({ ok: false, error: { code: "link", reason: "the HMI server went away" } });
    hmi.pending.clear();
    setTimeout(connect, backoffMs);
    backoffMs = Math.min(backoffMs * 2, 2000);
  };
}
function setWs(s) { hmi.wsState = s; renderHeader(); renderButtons(); }

function send(command, payload) {
  return new Promise((resolve) => {
    if (!hmi.ws || hmi.ws.readyState !== WebSocket.OPEN) {
      resolve({ ok: false, error: { code: "link", reason: "not connected to the HMI server" } });
      return;
    }
    const id = hmi.nextId++;
    hmi.pending.set(id, { resolve });
    hmi.ws.send(JSON.stringify({ id, command, payload }));
  });
}

function onMessage(m) {
  switch (m.type) {
    case "hello": hmi.hello = m; onHello(); break;
    case "daemon": hmi.daemon = m.state; hmi.stats.daemon_states.push(m.state); hmi.daemonDetail = m.detail; renderHeader(); renderButtons(); break;
    case "status": onStatus(m.status, m.buttons, m.hmi_rx_ms); break;
    case "program": hmi.program = m.program; hmi.programError = m.error; renderProgram(); draw(); break;
    case "path":
      if (m.reset) { hmi.path = []; hmi.pathDemo = m.demo_id; }
      for (const p of m.points) hmi.path.push(p);
      draw(); break;
    case "progress": hmi.progress = m.progress; renderProgress(); draw(); break;
    case "reply": { const p = hmi.pending.get(m.id); if (p) { hmi.pending.delete(m.id); p.resolve(m.reply); } break; }
  }
}

function onStatus(st, buttons, hmiRx) {
  const prev = hmi.status;
  hmi.status = st; hmi.buttons = buttons || {};
  if (prev && prev.state === "executing" && st.state !== "executing") {
    hmi.executionDone = st.state === "homing";   // executing -> homing is ExecutionDone; abort/fault are not
  }
  if (st.state === "executing" && (!prev || prev.state !== "executing")) { hmi.executionDone = false; hmi.progress = st.progress; }
  if (st.progress) hmi.progress = st.progress;
  renderHeader(); renderButtons(); renderProgress(); draw();
  if (!prev || prev.state !== st.state) {
    const rec = { state: st.state, stamp_ms: Date.parse(st.stamp), hmi_rx_ms: hmiRx, shown_ms: performance.timeOrigin + performance.now() };
    hmi.stats.transitions.push(rec);
    requestAnimationFrame(() => { rec.painted_ms = performance.timeOrigin + performance.now(); });
    if (hmi.stats.transitions.length > 200) hmi.stats.transitions.shift();
  }
}

// -------------------------------------------------------------------------------------------- header
function renderHeader() {
  const st = hmi.status;
  $("cell-id").textContent = hmi.hello ? hmi.hello.cell_id : "-";
  const box = $("state");
  let name, cls, age = "";
  if (hmi.wsState !== "up") { name = "HMI offline"; cls = "unknown"; age = "reconnecting…"; }
  else if (hmi.daemon !== "up" || !st) {
    name = { lost: "daemon lost", stale: "daemon stale", connecting: "connecting" }[hmi.daemon] || hmi.daemon;
    cls = hmi.daemon === "connecting" ? "unknown" : hmi.daemon;
    age = st ? "last known: " + st.state.replace("_", " ") : "";
  } else {
    name = st.state.replace("_", " "); cls = st.state;
    age = "for " + fmtAge(st.age_s);
  }
  box.className = "state state-" + cls; box.dataset.state = cls;
  $("state-name").textContent = name; $("state-age").textContent = age;
  const d = $("daemon");
  d.dataset.daemon = hmi.daemon;
  d.textContent = "daemon: " + hmi.daemon + (hmi.daemonDetail && hmi.daemon !== "up" ? "" : "");
  d.title = hmi.daemonDetail || "";
  $("link").textContent = "controller: " + (st ? st.controller_link : "-");
  const h = $("hmi-link"); h.dataset.ws = hmi.wsState; h.textContent = "HMI: " + hmi.wsState;
  // which weld process runs: a dry run moves the torch with the arc off, and says so while it runs
  const wm = $("weld-mode"), proc = st ? st.weld_process : null;
  wm.hidden = !proc || proc === "none";
  wm.dataset.process = proc || "none";
  wm.textContent = proc === "dry_run" ? "DRY RUN: the arc stays off" : proc === "arc" ? "WELDING: arc on at every weld" : "";
  const where = $("fault-where"), sa = st ? st.stopped_at : null;
  where.hidden = !sa;
  if (sa) {
    where.textContent = (sa.event === "arc_lost" ? "Arc lost" : "No ignition") + " at move " + sa.move_index +
      " (workpiece " + sa.workpiece + "), " + sa.along_mm.toFixed(1) + " mm along it, TCP at (" +
      sa.pos_mm.map((v) => v.toFixed(1)).join(", ") + ") mm: resume from move " + sa.move_index;
  }
  const fault = $("fault");
  const err = st && st.last_error && (st.state === "fault" || st.last_error.code === "infeasible") ? st.last_error : null;
  fault.hidden = !err;
  if (err) {
    // "program is infeasible (17 problem(s)): - move 5 ...: ... - move 6 ...": the first problem large, the rest folded
    const parts = err.reason.split(/ - (?=move \d)/);
    $("fault-head").textContent = (st.state === "fault" ? "Fault: " : "Processing failed: ") + parts[0].replace(/:\s*$/, "") + (parts.length > 1 ? ": " + parts[1] : "");
    $("fault-more").hidden = parts.length <= 2;
    $("fault-more-n").textContent = parts.length - 2;
    const ul = $("fault-list"); ul.innerHTML = "";
    for (const p of parts.slice(2)) { const li = document.createElement("li"); li.textContent = p; ul.appendChild(li); }
  }
}
function fmtAge(s) { return s < 60 ? s.toFixed(0) + " s" : Math.floor(s / 60) + " min " + Math.floor(s % 60) + " s"; }

function renderButtons() {
  const live = hmi.wsState === "up" && hmi.daemon === "up" && hmi.status;
  for (const btn of document.querySelectorAll("button[data-cmd]")) {
    const cmd = btn.dataset.cmd;
    if (cmd === "abort") { btn.disabled = false; continue; }   // the stop works in every state, always offered
    const why = hmi.buttons[cmd];
    btn.disabled = !live || (why !== null && why !== undefined);
    btn.title = !live ? "no connection to the daemon" : (why || "");
  }
  if (hmi.buttons.execute === null && !hmi.program) { $("btn-execute").disabled = true; }
}

// ----------------------------------------------------------------------------------------- commands
function clearErrors(scope) {
  for (const el of (scope || document).querySelectorAll(".err, .ok")) el.textContent = "";
  for (const el of (scope || document).querySelectorAll("input.bad")) el.classList.remove("bad");
}
function fieldKey(f) { return f ? f.replace(/\[(\d+)\]/g, ".$1").replace(/^pipeline\./, "") : null; }

async function command(cmd, payload, opts = {}) {
  const err = $("err-" + cmd), ok = $("ok-" + cmd);
  clearErrors(opts.scope || err.parentElement);
  if (ok) ok.textContent = "";
  const reply = await send(cmd, payload);
  if (reply.ok) { if (ok) ok.textContent = reply.message || "done"; return reply; }
  const e = reply.error || { reason: "failed" };
  const field = fieldKey(e.field);
  const target = field && opts.fields ? opts.fields(field) : null;
  if (target) {
    // beside the field, the field's name and the command are already plain: keep the sentence
    target.input.classList.add("bad");
    target.err.textContent = e.reason.replace(/ \(key '[^']*'\)$/, "").replace(/^(set_pattern|reprocess): /, "");
  }
  else err.textContent = e.reason;
  err.dataset.code = e.code || "";
  return reply;
}

function onHello() {
  const h = hmi.hello;
  hmi.pattern = h.pattern.map((w) => ({ ...w }));
  renderPattern(); renderParams(); renderHeader();
}

// ------------------------------------------------------------------------------------------- program
function renderProgram() {
  const p = hmi.program;
  $("program").hidden = !p; $("program-none").hidden = !!p;
  if (hmi.programError) { $("program-none").textContent = hmi.programError; }
  else $("program-none").textContent = "No program yet: lead the robot along the seam and record it.";
  if (!p) return;
  $("p-workpieces").textContent = p.workpieces;
  $("p-speed").textContent = p.speed_mm_s.toFixed(1) + " mm/s";
  const m = p.j6.margin_deg;
  $("p-j6").textContent = m === null ? "-" : m.toFixed(1) + "° (J6 " + p.j6.range_deg[0].toFixed(0) + "…" + p.j6.range_deg[1].toFixed(0) + "°)";
  $("p-moves").textContent = p.moves.length + " (" + Object.entries(p.kinds).filter(([, n]) => n).map(([k, n]) => n + " " + k).join(", ") + ")";
  $("p-direction").textContent = p.direction || "-";
  $("p-demo").textContent = p.demo_id || "-";
  const w = p.weld;
  $("p-weld").textContent = { arc: "arc", dry_run: "dry run (arc off)", none: "none (torch mock-up)" }[p.weld_process || "none"] +
    (w ? ", pre-flow " + w.preflow_s + " s, crater " + w.crater_fill_s + " s" +
      (w.stitch_segments.length ? ", stitch on segment " + w.stitch_segments.join(", ") : "") +
      (w.weave_segments.length ? ", weave on segment " + w.weave_segments.join(", ") : "") : "");
  const probs = $("p-problems");
  probs.hidden = p.feasible; probs.textContent = p.feasible ? "" : "Infeasible: " + p.problems.join("; ");
  $("p-review").hidden = !p.review.length;
  const ul = $("p-review-list"); ul.innerHTML = "";
  for (const r of p.review) {
    const li = document.createElement("li");
    li.textContent = (r.move !== null && r.move !== undefined ? "move " + r.move + ": " : "") + r.text;
    ul.appendChild(li);
  }
  renderProgress();
}

function progressByWorkpiece() {
  const p = hmi.program, pr = hmi.progress;
  if (!p) return [];
  const out = [];
  const current = pr ? pr.move - 1 : -1;    // 0-based index of the move now running
  for (let wp = 1; wp <= p.workpieces; wp++) {
    const mine = p.moves.filter((mv) => mv.workpiece === wp);
    const done = hmi.executionDone ? mine.length : mine.filter((mv) => mv.index < current).length;
    out.push({ wp, done, total: mine.length });
  }
  return out;
}

function renderProgress() {
  const st = hmi.status;
  const show = hmi.program && st && (st.state === "executing" || hmi.executionDone || (hmi.progress && st.state !== "recording"));
  $("progress").hidden = !show;
  if (!show) return;
  const bars = $("bars"); bars.innerHTML = "";
  let all = 0, total = 0;
  for (const b of progressByWorkpiece()) {
    all += b.done; total += b.total;
    const pct = b.total ? Math.round((100 * b.done) / b.total) : 0;
    const row = document.createElement("div");
    row.className = "bar" + (pct === 100 ? " done" : ""); row.dataset.workpiece = b.wp; row.dataset.pct = pct;
    row.innerHTML = `<span>W${b.wp}</span><div class="track"><div class="fill" style="width:${pct}%"></div></div><span class="pct">${pct} %</span>`;
    bars.appendChild(row);
  }
  const pr = hmi.progress;
  $("progress-text").textContent = hmi.executionDone ? "complete" : pr ? `move ${pr.move} of ${pr.moves} (${pr.kind})` : "";
  $("progress").dataset.pct = total ? Math.round((100 * all) / total) : 0;
}

// ------------------------------------------------------------------------------------------- drawing
function bounds() {
  const xs = [], ys = [];
  const add = (p) => { xs.push(p[0]); ys.push(p[1]); };
  if (hmi.program) for (const mv of hmi.program.moves) if (mv.role !== "approach" || true) mv.points_mm.forEach(add);
  hmi.path.forEach(add);
  if (!xs.length && hmi.hello) {
    const t = hmi.hello.table; add([t.x_mm[0], t.y_mm[0]]); add([t.x_mm[1], t.y_mm[1]]);
  }
  if (!xs.length) return null;
  let x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...ys), y1 = Math.max(...ys);
  const pad = 40, min = 200;
  const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  const ex = Math.max(x1 - x0 + 2 * pad, min), ey = Math.max(y1 - y0 + 2 * pad, min);
  return { cx, cy, ex, ey };
}

// at most one redraw per frame: the live path arrives at up to 150 messages/s (sim speed x15), and a full
// redraw per message falls behind on a slow panel PC (software rendering), delaying everything after it
let drawPending = false;
function draw() {
  if (drawPending) return;
  drawPending = true;
  requestAnimationFrame(() => { drawPending = false; drawNow(); });
}

function drawNow() {
  const cv = $("canvas");
  const dpr = window.devicePixelRatio || 1;
  const W = cv.clientWidth, H = cv.clientHeight;
  if (cv.width !== Math.round(W * dpr) || cv.height !== Math.round(H * dpr)) { cv.width = Math.round(W * dpr); cv.height = Math.round(H * dpr); }
  const g = cv.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  g.fillStyle = "#3a3f46"; g.fillRect(0, 0, W, H);
  const b = bounds();
  if (!b) return;
  // top view: base x points up the screen, base y to the left (the robot stands behind the table)
  const s = Math.min(W / b.ey, H / b.ex);
  const P = (p) => [W / 2 - (p[1] - b.cy) * s, H / 2 - (p[0] - b.cx) * s];
  if (hmi.hello) {
    const t = hmi.hello.table;
    const a = P([t.x_mm[1], t.y_mm[1]]), c = P([t.x_mm[0], t.y_mm[0]]);
    g.fillStyle = "#f4f1ea"; g.fillRect(a[0], a[1], c[0] - a[0], c[1] - a[1]);
    // a 50 mm grid on the table, so distances can be read off by eye
    g.strokeStyle = "#ddd6c8"; g.lineWidth = 1; g.beginPath();
    for (let x = Math.ceil(t.x_mm[0] / 50) * 50; x <= t.x_mm[1]; x += 50) { const u = P([x, t.y_mm[0]]), v = P([x, t.y_mm[1]]); g.moveTo(u[0], u[1]); g.lineTo(v[0], v[1]); }
    for (let y = Math.ceil(t.y_mm[0] / 50) * 50; y <= t.y_mm[1]; y += 50) { const u = P([t.x_mm[0], y]), v = P([t.x_mm[1], y]); g.moveTo(u[0], u[1]); g.lineTo(v[0], v[1]); }
    g.stroke();
    g.strokeStyle = "#8a7f6a"; g.lineWidth = 2; g.strokeRect(a[0], a[1], c[0] - a[0], c[1] - a[1]);
  }
  // the recorded TCP path (live while recording)
  if (hmi.path.length > 1) {
    g.strokeStyle = hmi.program ? "rgba(120,120,120,0.6)" : "#555"; g.lineWidth = hmi.program ? 2 : 3; g.setLineDash([]);
    g.beginPath(); hmi.path.forEach((p, i) => { const q = P(p); i ? g.lineTo(q[0], q[1]) : g.moveTo(q[0], q[1]); }); g.stroke();
    const last = P(hmi.path[hmi.path.length - 1]);
    if (hmi.status && hmi.status.state === "recording") { g.fillStyle = "#2ecc40"; g.beginPath(); g.arc(last[0], last[1], 8, 0, 7); g.fill(); }
  }
  const p = hmi.program;
  if (p) {
    const cur = hmi.status && hmi.status.state === "executing" && hmi.progress ? hmi.progress.move - 1 : -1;
    let prevArc = false;
    for (const mv of p.moves) {
      const isCur = mv.index === cur;
      // with a weld process: a weld move with the arc off is a stitch gap (dotted), weave points thinner
      const gap = mv.arc === false && mv.role === "weld" && mv.kind !== "MoveJ";
      g.strokeStyle = COLORS[mv.kind];
      g.lineWidth = isCur ? 9 : mv.role === "weld" && !gap ? (mv.weave ? 2.5 : 4) : 2;
      g.setLineDash(mv.kind === "MoveJ" ? [8, 6] : gap ? [2, 5] : []);
      if (isCur) { g.shadowColor = "#ffd21f"; g.shadowBlur = 16; }
      g.beginPath(); mv.points_mm.forEach((pt, i) => { const q = P(pt); i ? g.lineTo(q[0], q[1]) : g.moveTo(q[0], q[1]); }); g.stroke();
      g.shadowBlur = 0;
      if (mv.arc === true && !prevArc && mv.points_mm.length) drawArcStart(g, P(mv.points_mm[0]));
      prevArc = mv.arc === true;
    }
    g.setLineDash([]);
    const sa = hmi.status && hmi.status.stopped_at;
    if (sa) drawStop(g, P([sa.pos_mm[0], sa.pos_mm[1]]));
    for (const mk of p.marks) drawMark(g, P, mk, s);
  }
  drawScale(g, s, W, H);
}

function drawArcStart(g, q) {   // a triangle where the arc strikes
  g.fillStyle = "#d9480f"; g.beginPath();
  g.moveTo(q[0], q[1] - 9); g.lineTo(q[0] - 8, q[1] + 6); g.lineTo(q[0] + 8, q[1] + 6); g.closePath(); g.fill();
}
function drawStop(g, q) {       // a red cross where an arc fault stopped the robot
  g.strokeStyle = "#e00"; g.lineWidth = 5; g.setLineDash([]); g.beginPath();
  g.moveTo(q[0] - 12, q[1] - 12); g.lineTo(q[0] + 12, q[1] + 12); g.moveTo(q[0] + 12, q[1] - 12); g.lineTo(q[0] - 12, q[1] + 12); g.stroke();
}
function drawMark(g, P, mk, s) {
  // the workpiece number in a disc at the seam start, and an arrow the way the torch welds
  const a = P(mk.at_mm);
  const len = Math.max(30 / s, 20);                  // at least 30 px long
  const tip = P([mk.at_mm[0] + mk.dir[0] * len, mk.at_mm[1] + mk.dir[1] * len]);
  g.strokeStyle = "#222"; g.fillStyle = "#222"; g.lineWidth = 3;
  g.beginPath(); g.moveTo(a[0], a[1]); g.lineTo(tip[0], tip[1]); g.stroke();
  const ang = Math.atan2(tip[1] - a[1], tip[0] - a[0]);
  g.beginPath(); g.moveTo(tip[0], tip[1]);
  g.lineTo(tip[0] - 14 * Math.cos(ang - 0.45), tip[1] - 14 * Math.sin(ang - 0.45));
  g.lineTo(tip[0] - 14 * Math.cos(ang + 0.45), tip[1] - 14 * Math.sin(ang + 0.45)); g.closePath(); g.fill();
  const off = [a[0] - 22 * Math.cos(ang), a[1] - 22 * Math.sin(ang)];
  g.fillStyle = "#111"; g.beginPath(); g.arc(off[0], off[1], 16, 0, 7); g.fill();
  g.fillStyle = "#fff"; g.font = "bold 20px sans-serif"; g.textAlign = "center"; g.textBaseline = "middle";
  g.fillText(String(mk.workpiece), off[0], off[1] + 1);
}

function drawScale(g, s, W, H) {
  let mm = 10; for (const c of [10, 20, 50, 100, 200, 500]) if (c * s <= W / 4) mm = c;
  const x = 16, y = H - 18;
  g.strokeStyle = "#111"; g.fillStyle = "#111"; g.lineWidth = 4;
  g.beginPath(); g.moveTo(x, y); g.lineTo(x + mm * s, y); g.stroke();
  g.font = "17px sans-serif"; g.textAlign = "left"; g.textBaseline = "bottom"; g.fillText(mm + " mm", x, y - 6);
  $("scale").textContent = "grid 50 mm";
}

// -------------------------------------------------------------------------------------------- pattern
function renderPattern() {
  const tb = document.querySelector("#pattern tbody"); tb.innerHTML = "";
  hmi.pattern.forEach((w, i) => {
    const tr = document.createElement("tr");
    tr.innerHTML = `<td>${i + 1}</td>` + ["x_mm", "y_mm", "rz_deg"].map((k) =>
      `<td><input inputmode="decimal" data-wp="${i}" data-key="${k}" id="wp-${i}-${k}" value="${w[k]}"><div class="err" id="err-wp-${i}-${k}"></div></td>`).join("") +
      `<td>${i ? `<button class="rm" data-wp="${i}" title="remove">✕</button>` : ""}</td>`;
    tb.appendChild(tr);
  });
  for (const inp of tb.querySelectorAll("input")) inp.addEventListener("input", () => { hmi.pattern[+inp.dataset.wp][inp.dataset.key] = inp.value; });
  for (const b of tb.querySelectorAll("button.rm")) b.addEventListener("click", () => { hmi.pattern.splice(+b.dataset.wp, 1); renderPattern(); });
}

function patternField(field) {   // "workpieces.1.x_mm" -> that cell of the table
  const m = /^workpieces\.(\d+)\.(x_mm|y_mm|rz_deg)$/.exec(field);
  if (!m) return null;
  const input = $(`wp-${m[1]}-${m[2]}`), err = $(`err-wp-${m[1]}-${m[2]}`);
  return input ? { input, err } : null;
}

async function applyPattern() {
  const scope = $("panel-pattern"); clearErrors(scope);
  const workpieces = []; let bad = false;
  hmi.pattern.forEach((w, i) => {
    const row = {};
    for (const k of ["x_mm", "y_mm", "rz_deg"]) {
      const raw = String(w[k]).trim(), v = Number(raw);
      if (raw === "" || !Number.isFinite(v)) {
        bad = true; const f = patternField(`workpieces.${i}.${k}`);
        f.input.classList.add("bad"); f.err.textContent = raw === "" ? "a number is needed" : `"${raw}" is not a number`;
      }
      row[k] = v;
    }
    workpieces.push(row);
  });
  if (bad) return;
  const reply = await command("set_pattern", { workpieces }, { scope, fields: patternField });
  if (reply.ok) $("ok-set_pattern").textContent = reply.message;
}

// ---------------------------------------------------------------------------------------- reprocess
function renderParams() {
  const box = $("params"); box.innerHTML = "";
  for (const [name, spec] of Object.entries(hmi.hello.params)) {
    const d = document.createElement("div"); d.className = "param";
    const b = spec.bounds, range = [b.gt !== undefined ? "> " + b.gt : b.ge !== undefined ? "≥ " + b.ge : "", b.le !== undefined ? "≤ " + b.le : b.lt !== undefined ? "< " + b.lt : ""].filter(Boolean).join(", ");
    d.innerHTML = `<label for="param-${name}">${name.replace(/_/g, " ")}${range ? ` <small>(${range})</small>` : ""}</label>` +
      `<input inputmode="decimal" id="param-${name}" data-param="${name}" value="${spec.value}"><div class="err" id="err-param-${name}"></div>`;
    box.appendChild(d);
  }
}
function paramField(field) { const input = $("param-" + field); return input ? { input, err: $("err-param-" + field) } : null; }

async function reprocess() {
  const scope = $("panel-reprocess"); clearErrors(scope);
  const params = {}; let bad = false;
  for (const inp of document.querySelectorAll("#params input")) {
    const name = inp.dataset.param, raw = inp.value.trim(), v = Number(raw);
    if (raw === "" || !Number.isFinite(v)) { bad = true; inp.classList.add("bad"); $("err-param-" + name).textContent = `"${raw}" is not a number`; continue; }
    if (v !== hmi.hello.params[name].value) params[name] = v;   // only what the operator changed
  }
  if (bad) return;
  await command("reprocess", { params }, { scope, fields: paramField });
}

// ------------------------------------------------------------------------------------------ history
async function loadHistory() {
  const ul = $("history"); ul.innerHTML = "";
  let data;
  try { data = await (await fetch("/api/history")).json(); } catch (e) { ul.textContent = "history unavailable"; return; }
  if (!data.demos.length) { ul.textContent = "no demonstrations yet"; return; }
  for (const d of data.demos) {
    const li = document.createElement("li");
    const when = new Date(d.mtime_s * 1000).toLocaleString();
    li.innerHTML = `<span class="name"><b>${d.demo_id}</b><br><small>${when}, ${(d.size_bytes / 1024).toFixed(0)} kB</small></span>` +
      `<button class="show">Summary</button><a class="dl" href="/files/${encodeURIComponent(d.name)}" download>MCAP</a>`;
    li.querySelector(".show").addEventListener("click", () => showDemo(d));
    ul.appendChild(li);
  }
}
async function showDemo(d) {
  $("history-detail").hidden = false;
  $("history-summary").textContent = "reading " + d.name + "…";
  $("history-summary").textContent = await (await fetch("/api/history/" + encodeURIComponent(d.name))).text();
  const box = $("history-plots"); box.innerHTML = "";
  for (const png of d.plots) { const img = document.createElement("img"); img.src = "/files/" + encodeURIComponent(png); img.alt = png; box.appendChild(img); }
}

// --------------------------------------------------------------------------------------------- wiring
function showTab(name) {
  for (const t of document.querySelectorAll("nav .tab")) t.classList.toggle("active", t.dataset.tab === name);
  for (const p of document.querySelectorAll(".panel")) p.hidden = p.id !== "panel-" + name;
  if (name === "history") loadHistory();
  draw();
}

function openConfirm() {
  const p = hmi.program;
  if (!p) return;
  $("confirm-text").textContent = `Weld ${p.workpieces} workpiece${p.workpieces === 1 ? "" : "s"} at ${p.speed_mm_s.toFixed(1)} mm/s (${p.moves.length} moves)?`;
  $("confirm").hidden = false;
}

window.addEventListener("DOMContentLoaded", () => {
  for (const t of document.querySelectorAll("nav .tab")) t.addEventListener("click", () => showTab(t.dataset.tab));
  $("btn-abort").addEventListener("click", () => command("abort", {}));
  $("btn-home").addEventListener("click", () => command("home", {}));
  $("btn-discard").addEventListener("click", () => command("discard", {}));
  $("btn-execute").addEventListener("click", openConfirm);
  $("btn-confirm-no").addEventListener("click", () => { $("confirm").hidden = true; });
  $("btn-confirm-yes").addEventListener("click", () => { $("confirm").hidden = true; command("execute", { confirm: true }); });
  $("btn-set_pattern").addEventListener("click", applyPattern);
  $("btn-add-wp").addEventListener("click", () => { hmi.pattern.push({ x_mm: 0, y_mm: 0, rz_deg: 0 }); renderPattern(); });
  $("btn-reprocess").addEventListener("click", reprocess);
  $("btn-history").addEventListener("click", loadHistory);
  window.addEventListener("resize", draw);
  setInterval(() => { if (hmi.status && hmi.daemon === "up") renderHeader(); }, 1000);
  renderHeader(); renderButtons(); connect();
});
