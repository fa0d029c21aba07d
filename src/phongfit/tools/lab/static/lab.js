// The lab's page: it builds widgets from the server's description of the controls and shows the
// frames the server renders. No lighting is computed here.
"use strict";

const lab = { frames: 0, busy: false, pending: new Map(), turn: null, socket: null, session: null };
window.lab = lab;
const $ = (id) => document.getElementById(id);
const token = new URLSearchParams(location.search).get("token");
const withToken = (url) => (token ? url + (url.includes("?") ? "&" : "?") + "token=" + encodeURIComponent(token) : url);

function showError(message) { $("error").textContent = message || ""; }

function send(message) {
  lab.busy = true;
  lab.socket.send(JSON.stringify(message));
}

// one request in flight: edits and turns made meanwhile are sent, coalesced, when it is answered
function next() {
  lab.busy = false;
  if (lab.turn) { const t = lab.turn; lab.turn = null; send({ op: "turn", dx: t.dx, dy: t.dy }); return; }
  const first = lab.pending.keys().next();
  if (!first.done) { const path = first.value; const value = lab.pending.get(path); lab.pending.delete(path); send({ op: "set", path, value }); }
}

function request(message) { if (lab.busy) lab.pending.set(message.path, message.value); else send(message); }

function setValue(path, value) { request({ op: "set", path, value }); }

function part(name, control, value, onInput) {
  const box = document.createElement("span");
  box.className = "part";
  const range = document.createElement("input");
  range.type = "range";
  range.min = control.min; range.max = control.max;
  range.step = control.kind === "integer" ? 1 : control.step;
  const number = document.createElement("input");
  number.type = "number";
  number.step = control.kind === "integer" ? 1 : control.step;
  range.value = number.value = value;
  if (control.special !== undefined) number.title = `[${control.min}, ${control.max}] or exactly ${control.special}`;
  range.addEventListener("input", () => { number.value = range.value; onInput(); });
  number.addEventListener("change", () => { range.value = number.value; onInput(); });
  if (name) box.append(name);
  box.append(range, number);
  box.read = () => (control.kind === "integer" ? parseInt(number.value, 10) : parseFloat(number.value));
  return box;
}

function widget(control) {
  const row = document.createElement("div");
  row.className = "control";
  row.dataset.path = control.path;
  const free = document.createElement("input");
  free.type = "checkbox";
  free.title = "free in the fit";
  free.className = "free";
  if (control.free) free.dataset.free = control.free; else free.style.visibility = "hidden";
  const label = document.createElement("span");
  label.className = "gl";
  label.textContent = control.gl;
  const parts = document.createElement("span");
  parts.className = "parts";
  row.append(free, label, parts);
  if (control.kind === "bool") {
    const box = document.createElement("input");
    box.type = "checkbox";
    box.checked = control.value;
    box.addEventListener("change", () => setValue(control.path, box.checked));
    parts.append(box);
  } else if (control.kind === "choice") {
    const select = document.createElement("select");
    control.options.forEach((option, k) => {
      const item = new Option(control.labels ? control.labels[k] : option, option);
      select.add(item);
    });
    select.value = control.value;
    select.addEventListener("change", () => setValue(control.path, select.value));
    parts.append(select);
  } else {
    const values = Array.isArray(control.value) ? control.value : [control.value];
    const names = control.kind === "colour" ? "rgba" : control.names || "";
    const boxes = values.map((v, k) => part(names[k] || "", control, v, () => {
      const read = boxes.map((b) => b.read());
      setValue(control.path, Array.isArray(control.value) ? read : read[0]);
      for (const path of control.sets || []) {  // GL_AMBIENT_AND_DIFFUSE: show what it set
        document.querySelectorAll(`[data-path="${path}"] input[type=number]`).forEach((box, j) => {
          box.value = read[j];
          box.previousSibling.value = read[j];
        });
      }
    }));
    parts.append(...boxes);
  }
  return row;
}

function build(groups) {
  const root = $("controls");
  root.replaceChildren();
  const sensitivity = $("sens-value");
  sensitivity.replaceChildren();
  for (const group of groups) {
    const set = document.createElement("fieldset");
    const legend = document.createElement("legend");
    legend.textContent = group.title;
    if (group.remove) {
      const remove = document.createElement("button");
      remove.type = "button";
      remove.className = "remove";
      remove.textContent = "remove";
      remove.addEventListener("click", () => ask(group.remove.op, group.remove));
      legend.append(" ", remove);
    }
    set.append(legend, ...group.controls.map(widget));
    root.append(set);
    group.controls.filter((c) => c.free).forEach((c) => sensitivity.add(new Option(`${c.free} (${c.gl})`, c.free)));
  }
}

function showImage(id, png) { const img = $(id); img.src = "data:image/png;base64," + png; img.hidden = false; }

const VIEW = 512; // the frame's longer side on the page, in CSS pixels

function fitFrame() { // the scene's aspect, as its camera renders it, not stretched to a square
  const img = $("frame"), scale = VIEW / Math.max(img.naturalWidth, img.naturalHeight);
  img.style.width = `${img.naturalWidth * scale}px`;
  img.style.height = `${img.naturalHeight * scale}px`;
}

function receive(event) {
  if (typeof event.data !== "string") {
    const old = $("frame").src;
    $("frame").src = URL.createObjectURL(new Blob([event.data], { type: "image/png" }));
    if (old.startsWith("blob:")) URL.revokeObjectURL(old);
    lab.frames += 1;
    showError("");
    next();
    return;
  }
  const m = JSON.parse(event.data);
  if (m.type === "markers") { showMarkers(m.markers); return; }
  if (m.type === "controls") { build(m.controls); return; }
  if (m.type === "fit_step") { $("fit-log").textContent += `step ${m.step}  cost ${m.cost.toPrecision(6)}\n`; return; }
  if (m.type === "fit_done") { fitDone(m); return; }
  if (m.type === "fit_error") { showError(m.message); return; }
  next();
  if (m.type === "error") showError(m.message);
  else if (m.type === "code") { $("code").textContent = m.text; $("code").hidden = false; }
  else if (m.type === "sensitivity") {
    showImage("sens", m.png);
    $("sens-note").textContent = `σ·∂(R+G+B)/∂${m.free}: red up, blue down, white no change; ±${m.limit.toPrecision(3)} at full colour`;
  } else if (m.type === "target") showImage("target", m.png);
  else if (m.type === "quiz") showQuiz(m.answers);
  else if (m.type === "lights") showMarkers(m.markers);
  else if (m.type === "fit_started") $("fit-log").textContent = `fitting ${m.free.join(", ")}\n`;
  else if (m.type === "explain") {
    $("explain-out").textContent = m.text;
    if (m.good) {  // tick what the answer names, ready to fit
      document.querySelectorAll("input.free").forEach((b) => { b.checked = m.best.free.includes(b.dataset.free); });
    }
  }
}

// each answer's text, and beside it the renders it compares, with their captions
function showQuiz(answers) {
  $("quiz-out").replaceChildren(...answers.map((a) => {
    const block = document.createElement("div");
    block.className = "answer";
    const text = document.createElement("pre");
    text.textContent = a.text;
    const images = document.createElement("div");
    images.className = "quiz-images";
    images.append(...a.images.map((image) => {
      const figure = document.createElement("figure");
      const img = document.createElement("img");
      img.src = "data:image/png;base64," + image.png;
      img.alt = image.caption;
      const caption = document.createElement("figcaption");
      caption.textContent = image.caption;
      figure.append(img, caption);
      return figure;
    }));
    block.append(text, images);
    return block;
  }));
}

function fitDone(m) {
  const table = $("fit-result");
  table.replaceChildren();
  table.insertRow().innerHTML = "<th>value</th><th>fitted</th><th>± σ</th><th></th>";
  for (const row of m.rows) {
    const fmt = (v) => (Array.isArray(v) ? v.map((x) => x.toPrecision(4)).join(", ") : v.toPrecision(4));
    const sigma = Array.isArray(row.stderr) ? row.stderr.map((s) => (s < 0 ? "–" : s.toPrecision(2))).join(", ") : row.stderr < 0 ? "–" : row.stderr.toPrecision(2);
    const note = [row.at_bound ? "at the bound" : "", row.determined ? "" : "not determined"].filter(Boolean).join("; ");
    const tr = table.insertRow();
    for (const text of [row.path, fmt(row.value), sigma, note]) tr.insertCell().textContent = text;
  }
  showImage("residual", m.png);
  $("fit-log").textContent += `${m.converged ? "converged" : "NOT converged"}: PSNR ${m.psnr.toFixed(2)} dB` +
    (m.entangled.length ? `\nnot determined: ${m.entangled.join("; ")}` : "") +
    (m.hidden ? `\nthe hidden change was ${JSON.stringify(m.hidden.values)}` : "") + "\n";
  lab.fitted = m;
}

function showMarkers(markers) { // each positional light where it projects; drag one to move the light
  const view = $("markers");
  view.replaceChildren(...markers.map((m) => {
    const dot = document.createElement("div");
    dot.className = "marker";
    dot.dataset.light = m.light;
    dot.title = `GL_LIGHT${m.light}: drag to move it (at its depth in eye space)`;
    dot.style.left = `${100 * Math.min(Math.max(m.x, 0), 1)}%`;
    dot.style.top = `${100 * Math.min(Math.max(m.y, 0), 1)}%`;
    dot.addEventListener("pointerdown", (e) => { e.stopPropagation(); dot.setPointerCapture(e.pointerId); dot.dragging = true; });
    dot.addEventListener("pointermove", (e) => {
      if (!dot.dragging) return;
      const box = $("frame").getBoundingClientRect();
      dot.style.left = `${e.clientX - box.left}px`;
      dot.style.top = `${e.clientY - box.top}px`;
    });
    dot.addEventListener("pointerup", (e) => {
      dot.dragging = false;
      const box = $("frame").getBoundingClientRect();
      ask("drag_light", { light: m.light, x: (e.clientX - box.left) / box.width, y: (e.clientY - box.top) / box.height });
    });
    return dot;
  }));
}

function trackball() {
  const img = $("frame");
  let last = null;
  img.addEventListener("pointerdown", (e) => { last = [e.clientX, e.clientY]; img.setPointerCapture(e.pointerId); });
  img.addEventListener("pointerup", () => { last = null; });
  img.addEventListener("pointermove", (e) => {
    if (!last) return;
    const dx = e.clientX - last[0], dy = e.clientY - last[1];
    last = [e.clientX, e.clientY];
    lab.turn = lab.turn ? { dx: lab.turn.dx + dx, dy: lab.turn.dy + dy } : { dx, dy };
    if (!lab.busy) next();
  });
}

function ask(op, extra) { if (lab.busy) setTimeout(() => ask(op, extra), 50); else send({ op, ...extra }); }

async function start() {
  const response = await fetch(withToken("api/session"), { method: "POST" });
  const info = await response.json();
  lab.session = info.session;
  $("title").textContent = info.title;
  build(info.controls);
  $("download").href = withToken(`api/session/${info.session}/scene.toml`);
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  lab.socket = new WebSocket(withToken(`${scheme}://${location.host}/ws?session=${info.session}`));
  lab.socket.binaryType = "arraybuffer";
  lab.busy = true; // the first frame is on its way
  lab.socket.addEventListener("message", receive);
  lab.socket.addEventListener("close", () => showError("the lab's server has gone; restart phongfit lab and reload"));
  trackball();
  $("frame").addEventListener("load", fitFrame);
  ask("watch_lights");
  $("reset-view").addEventListener("click", () => ask("reset_view"));
  $("add-light").addEventListener("click", () => ask("add_light"));
  $("add-object").addEventListener("click", () => ask("add_object"));
  $("show-code").addEventListener("click", () => ask("code"));
  $("sens-run").addEventListener("click", () => ask("sensitivity", { free: $("sens-value").value }));
  $("hidden").addEventListener("click", () => ask("hidden"));
  $("quiz").addEventListener("click", () => { $("quiz-out").textContent = "answering (two minutes or so)..."; ask("quiz"); });
  $("explain").addEventListener("click", () => { $("explain-out").textContent = "explaining..."; ask("explain"); });
  $("fit").addEventListener("click", () => {
    const free = [...document.querySelectorAll("input.free:checked")].map((b) => b.dataset.free);
    ask("fit", { free });
  });
  $("upload").addEventListener("change", async () => {
    const file = $("upload").files[0];
    if (!file) return;
    const answer = await fetch(withToken(`api/session/${lab.session}/target?name=${encodeURIComponent(file.name)}`), { method: "POST", body: file });
    if (answer.ok) {
      const img = $("target");
      img.src = URL.createObjectURL(await answer.blob());
      img.hidden = false;
      showError("");
    } else showError((await answer.json()).error);
  });
}

start();
