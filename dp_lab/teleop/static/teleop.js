// dp_lab teleop: the front end of dp_lab.teleop, as an anywidget module.
// The same file runs in a notebook (anywidget gives `model`) and on the standalone page (page.html
// gives a `model` over a WebSocket). It only reports what is held; dp_lab/teleop/controls.py turns
// that into actions, and dp_lab/teleop/session.py steps the robot.
//
// model.send(msg)                         -> {type: "hello" | "input" | "toggle" | "reset" | "discard" | "save"
//                                             | "pointer" (Push-T: the mouse over the view, x and y in [0, 1])}
// model.on("msg:custom", (msg, buffers))  <- {type: "config", help, size, pointer} | {type: "frame", status} + [jpeg]
//                                            | {type: "error", message}

const MOVE_KEYS = new Set(["w", "a", "s", "d", "r", "f", "z", "x", "t", "g", "c", "v", "shift",
  "arrowup", "arrowdown", "arrowleft", "arrowright"]);
const PAD_TOGGLE = 0;            // A, in the standard mapping
const PAD_QUANTUM = 0.02;        // stick changes smaller than this are not sent

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") node.className = v; else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else node.setAttribute(k, v);
  }
  node.append(...children);
  return node;
}

function render({ model, el: root }) {
  const state = { held: new Set(), pad: null, seq: 0, status: null, frames: 0, latencies: [],
    pending: null, url: null, zoom: 2, size: 128, device: "keyboard", padToggle: false, pointer: false,
    pointerDown: false };
  const img = el("img", { class: "dp-teleop-view", alt: "robot camera view" });
  const focusHint = el("div", { class: "dp-teleop-hint" }, "click start (or the view), then hold the keys");
  const stage = el("div", { class: "dp-teleop-stage", tabindex: "0" }, img, focusHint);
  const statusLine = el("div", { class: "dp-teleop-status" }, "starting the simulator ...");
  const message = el("div", { class: "dp-teleop-message" });
  const force = el("input", { type: "checkbox", class: "dp-teleop-force" });
  const save = el("button", { class: "dp-teleop-save", onclick: () => model.send({ type: "save", force: force.checked }) }, "save");
  const buttons = el("div", { class: "dp-teleop-buttons" },
    el("button", { class: "dp-teleop-start", onclick: () => stage.focus() }, "start"),
    el("button", { class: "dp-teleop-reset", onclick: () => model.send({ type: "reset" }) }, "reset (new seed)"),
    el("button", { class: "dp-teleop-discard", onclick: () => model.send({ type: "discard" }) }, "discard (try again)"),
    save, el("label", {}, force, " allow saving a failure"));
  const zoom = el("select", { class: "dp-teleop-zoom" },
    ...[1, 2, 3, 4].map((z) => el("option", { value: String(z) }, `${z}×`)));
  zoom.value = "2";
  zoom.addEventListener("change", () => { state.zoom = Number(zoom.value); sizeView(); });
  const help = el("table", { class: "dp-teleop-help" });
  root.append(el("div", { class: "dp-teleop" }, stage, statusLine, buttons, message,
    el("details", { open: "" }, el("summary", {}, "keys and gamepad"), help, el("label", {}, "view size ", zoom))));
  root.dpTeleop = state;                      // read by the browser tests and the latency benchmark
  window.dpTeleop = state;

  function sizeView() { img.style.width = img.style.height = `${state.size * state.zoom}px`; }
  sizeView();

  function sendInput() {
    state.seq += 1;
    const moving = [...state.held].some((k) => k !== "shift") || padMoving();
    if (moving && !state.pending) {            // a press from rest: time it to the frame that shows it
      state.pending = { seq: state.seq, t: performance.now(), steps: state.status ? state.status.steps : 0 };
    }
    model.send({ type: "input", seq: state.seq, keys: [...state.held], pad: state.pad, device: state.device });
  }

  function padMoving() {
    if (!state.pad) return false;
    return state.pad.axes.slice(0, 4).some((v) => Math.abs(v) > 0.15);
  }

  function keyName(e) { return e.key === " " ? " " : e.key.toLowerCase(); }

  stage.addEventListener("keydown", (e) => {
    const k = keyName(e);
    if (k === " ") {
      e.preventDefault();
      if (!e.repeat) { state.seq += 1; model.send({ type: "toggle", seq: state.seq }); }
      return;
    }
    if (!MOVE_KEYS.has(k)) return;
    e.preventDefault();
    e.stopPropagation();                      // not a notebook shortcut
    if (state.held.has(k)) return;            // the browser's auto-repeat: already held
    state.held.add(k);
    state.device = "keyboard";
    sendInput();
  });
  stage.addEventListener("keyup", (e) => {
    const k = keyName(e);
    if (state.held.delete(k)) { e.preventDefault(); sendInput(); }
  });
  stage.addEventListener("blur", () => {      // focus lost: no key stays held down
    focusHint.style.display = "";
    if (state.held.size) { state.held.clear(); sendInput(); }
  });
  stage.addEventListener("focus", () => { focusHint.style.display = "none"; });

  function pollPad() {
    const pads = navigator.getGamepads ? [...navigator.getGamepads()].filter((p) => p) : [];
    const pad = pads[0];
    if (pad) {
      const q = (v) => Math.round(v / PAD_QUANTUM) * PAD_QUANTUM;
      const now = { axes: [...pad.axes].map(q), buttons: [...pad.buttons].map((b) => q(b.value)) };
      const pressed = pad.buttons[PAD_TOGGLE] && pad.buttons[PAD_TOGGLE].pressed;
      if (pressed && !state.padToggle) { state.seq += 1; model.send({ type: "toggle", seq: state.seq }); }
      state.padToggle = !!pressed;
      if (JSON.stringify(now) !== JSON.stringify(state.pad)) {
        state.pad = now;
        state.device = "gamepad";
        sendInput();
      }
    } else if (state.pad) {
      state.pad = null;
      sendInput();
    }
  }
  const padTimer = setInterval(pollPad, 20);

  // Push-T: the agent follows the pointer while the button is held over the view
  function sendPointer(e, down) {
    if (!state.pointer) return;
    const r = img.getBoundingClientRect();
    const clamp = (v) => Math.min(1, Math.max(0, v));
    state.seq += 1;
    state.pointerDown = down;
    model.send({ type: "pointer", seq: state.seq, x: clamp((e.clientX - r.left) / r.width),
      y: clamp((e.clientY - r.top) / r.height), down });
  }
  img.addEventListener("pointerdown", (e) => { if (!state.pointer) return; e.preventDefault();
    img.setPointerCapture(e.pointerId); focusHint.style.display = "none"; sendPointer(e, true); });
  img.addEventListener("pointermove", (e) => { if (state.pointerDown) sendPointer(e, true); });
  img.addEventListener("pointerup", (e) => { if (state.pointerDown) sendPointer(e, false); });
  img.addEventListener("pointercancel", (e) => { if (state.pointerDown) sendPointer(e, false); });
  img.addEventListener("dragstart", (e) => e.preventDefault());

  function showStatus(s) {
    const saved = Object.entries(s.saved).map(([k, n]) => `${n} ${k}`).join(", ");
    const what = s.coverage !== undefined ? `coverage ${(100 * s.coverage).toFixed(0)}%` : `gripper ${s.gripper}`;
    statusLine.textContent = `${s.task}${s.robot ? " on " + s.robot : ""} · seed ${s.seed} · ${s.steps} steps · ` +
      `${s.elapsed_s.toFixed(1)} s · ${what} · ${s.success ? "SUCCESS" : "not solved yet"} · saved: ${saved} → ${s.out}`;
    statusLine.classList.toggle("dp-teleop-success", s.success);
    save.disabled = !(s.success || force.checked) || s.steps === 0;
    message.textContent = s.message;
  }
  force.addEventListener("change", () => state.status && showStatus(state.status));

  model.on("msg:custom", (msg, buffers) => {
    if (msg.type === "config") {
      state.size = msg.size;
      state.pointer = !!msg.pointer;
      if (state.pointer) focusHint.textContent = "press on the view and drag: the blue disc follows";
      sizeView();
      help.replaceChildren(...msg.help.map(([keys, what]) => el("tr", {}, el("td", {}, keys), el("td", {}, what))));
      return;
    }
    if (msg.type === "error") { message.textContent = msg.message; return; }   // a message the server refused
    if (msg.type !== "frame") return;
    const s = msg.status;
    const blob = new Blob([buffers[0]], { type: "image/jpeg" });
    const url = URL.createObjectURL(blob);
    const pending = state.pending;
    img.src = url;
    img.decode().then(() => {
      if (state.url) URL.revokeObjectURL(state.url);
      state.url = url;
      state.frames += 1;
      if (pending && state.pending === pending && s.seq >= pending.seq && s.steps > pending.steps) {
        state.latencies.push(performance.now() - pending.t);
        state.pending = null;
      }
    }).catch(() => {});
    state.status = s;
    showStatus(s);
  });
  model.send({ type: "hello" });
  return () => clearInterval(padTimer);
}

export default { render };
