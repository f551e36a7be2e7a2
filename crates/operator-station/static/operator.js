// The operator station's page: draws what the server sends, sends what the operator does.
// SI units on the wire; mm, bar and L/min on the screen. No build step: plain browser JavaScript.
'use strict';

const state = {
  socket: null,
  connected: false,
  refused: false,    // refused or taken over: do not reconnect by itself
  takenOver: false,
  closeReason: '',
  hello: null,
  frame: null,
  lastMessageAt: 0,  // performance.now() of the last message from the station
  linkLost: false,   // the station went neutral on a silent link, or the page saw no state
  needNeutral: false, // after a loss: inputs are not sent until every input is released
  path: [],        // tool (x, z) history
  refPath: [],     // reference (x, z) history
  history: [],     // frames for the strip charts
  sources: {},     // input source -> {x, z, pitch}
  command: null,   // the command of the sources (null: neutral)
  sent: null,      // last command sent, as JSON
  sentAt: -1e9,    // performance.now() of the last stick message
  flushTimer: null,
  events: [],
  zoom: false,     // the arm view zoomed on the tool
  padArmed: {},    // gamepad index -> seen neutral since it connected
  holdingSince: null, // performance.now() since the held command was first sent
  maxSendGapMs: 0, // the longest gap between two stick messages of the last hold (the test reads it)
};
const HISTORY_S = 20;
const PATH_POINTS = 6000;
const SEND_INTERVAL_MS = 40;  // 25 Hz while any input is held (the station's link watch)
const MIN_GAP_MS = 20;        // changes are sent at most every 20 ms
const token = new URLSearchParams(location.search).get('token') || '';

// ---------------------------------------------------------------- input, through one function
// Every input source (on-screen sticks, keyboard, gamepad, a test) reports its deflection here:
// operatorInput(source, {x, z, pitch}) with values in [-1, 1], or operatorInput(source, null)
// when it is released. The command is the sum over the sources, clipped to [-1, 1]; when every
// source is released the page sends `release` (neutral: the controller holds the arm). While any
// input is held the command is sent again every 40 ms, so the station can tell a held stick
// from a silent link.
function operatorInput(source, value) {
  if (value === null || value === undefined) {
    delete state.sources[source];
  } else {
    state.sources[source] = {
      x: Number(value.x || 0), z: Number(value.z || 0), pitch: Number(value.pitch || 0),
    };
  }
  const sum = { x: 0, z: 0, pitch: 0 };
  for (const v of Object.values(state.sources)) {
    sum.x += v.x; sum.z += v.z; sum.pitch += v.pitch;
  }
  const clip = (v) => Math.max(-1, Math.min(1, v));
  state.command = allNeutral() ? null : { x: clip(sum.x), z: clip(sum.z), pitch: clip(sum.pitch) };
  if (state.command === null && state.needNeutral) {
    state.needNeutral = false;
    showLink();
  }
  pushCommand(false);
  return state.command;
}
window.operatorInput = operatorInput;

function allNeutral() {
  return Object.values(state.sources).every((v) => v.x === 0 && v.z === 0 && v.pitch === 0);
}

// Sends the command when it changed (at most every MIN_GAP_MS; neutral at once) or, with
// `heartbeat`, when it is held and nothing was sent for SEND_INTERVAL_MS.
function pushCommand(heartbeat) {
  const command = state.needNeutral ? null : state.command;
  const key = JSON.stringify(command);
  const now = performance.now();
  if (command === null) {
    state.holdingSince = null;
    if (key !== state.sent && send({ type: 'release' })) { state.sent = key; state.sentAt = now; }
    return;
  }
  const changed = key !== state.sent;
  if (!changed && !(heartbeat && now - state.sentAt >= SEND_INTERVAL_MS - 5)) return;
  if (changed && now - state.sentAt < MIN_GAP_MS) {
    if (!state.flushTimer) {
      state.flushTimer = setTimeout(() => { state.flushTimer = null; pushCommand(false); }, MIN_GAP_MS - (now - state.sentAt));
    }
    return;
  }
  if (send({ type: 'input', x: command.x, z: command.z, pitch: command.pitch })) {
    if (state.holdingSince !== null) state.maxSendGapMs = Math.max(state.maxSendGapMs, now - state.sentAt);
    else { state.holdingSince = now; state.maxSendGapMs = 0; }
    state.sent = key; state.sentAt = now;
  }
}

function send(message) {
  if (state.socket && state.socket.readyState === WebSocket.OPEN) {
    state.socket.send(JSON.stringify(message));
    return true;
  }
  return false;
}
window.operatorSend = send;

// The emergency stop: sent at once, whatever the inputs; the banner stays until the station
// says the stop is reset. The reset is sent only with every input neutral.
function emergencyStop() {
  const sent = send({ type: 'stop' });
  const button = document.getElementById('estop');
  button.classList.add('pressed');
  setTimeout(() => button.classList.remove('pressed'), 300);
  document.getElementById('estop-banner').hidden = false;
  if (!sent) show('not connected: the station went neutral on its own when the page was lost; the stop is sent when it reconnects', true);
  state.stopPending = !sent;
}
function resetStop() {
  if (!allNeutral()) {
    show('emergency stop not reset: let go of every input first', true);
    return;
  }
  send({ type: 'reset_stop' });
}
document.getElementById('estop').addEventListener('click', emergencyStop);
document.getElementById('estop-reset').addEventListener('click', resetStop);
window.operatorStop = emergencyStop;

// The virtual walls: "wall at tool" (the button and P) places a half-plane across the tool's
// direction of travel just ahead of it; the station refuses one that would not leave the whole
// arm clear, with one line. "clear placed walls" removes those (the scenario's stay).
function wallAtTool() {
  if (!send({ type: 'wall_at_tool' })) show('not connected: no wall placed', true);
}
document.getElementById('wall-at-tool').addEventListener('click', wallAtTool);
document.getElementById('clear-walls').addEventListener('click', () => send({ type: 'clear_walls' }));
window.operatorWallAtTool = wallAtTool;

// Keyboard: WASD and arrows for x/z, Q/E for pitch; P wall at tool; Space and Escape the
// emergency stop.
const keys = new Set();
const KEYMAP = {
  KeyD: ['x', 1], ArrowRight: ['x', 1], KeyA: ['x', -1], ArrowLeft: ['x', -1],
  KeyW: ['z', 1], ArrowUp: ['z', 1], KeyS: ['z', -1], ArrowDown: ['z', -1],
  KeyE: ['pitch', -1], KeyQ: ['pitch', 1],
};
function keyboardInput() {
  const v = { x: 0, z: 0, pitch: 0 };
  for (const code of keys) { const [axis, sign] = KEYMAP[code]; v[axis] += sign; }
  operatorInput('keyboard', keys.size ? v : null);
}
window.addEventListener('keydown', (e) => {
  const typing = e.target.tagName === 'INPUT' && e.target.type !== 'checkbox';
  if (e.code === 'Escape' || (e.code === 'Space' && !typing)) {
    e.preventDefault();
    if (!e.repeat) emergencyStop();
    return;
  }
  if (e.code === 'KeyP' && !typing) {
    e.preventDefault();
    if (!e.repeat) wallAtTool();
    return;
  }
  if (!(e.code in KEYMAP) || typing) return;
  e.preventDefault(); keys.add(e.code); keyboardInput();
});
window.addEventListener('keyup', (e) => {
  if (e.code === 'Space' || e.code === 'Escape') { e.preventDefault(); return; }
  if (!(e.code in KEYMAP)) return;
  keys.delete(e.code); keyboardInput();
});
// A page that loses the focus or is hidden lets go of everything it held.
function releaseAll() {
  keys.clear();
  for (const source of Object.keys(state.sources)) delete state.sources[source];
  resetSticks();
  operatorInput('_release', null);
}
window.addEventListener('blur', releaseAll);
document.addEventListener('visibilitychange', () => { if (document.hidden) releaseAll(); });

// On-screen sticks (pointer events cover mouse, pen and touch; each stick follows its own
// pointer, so two fingers drive both at once).
const stickResets = [];
function resetSticks() { for (const r of stickResets) r(); }
function stick(id, toValue) {
  const el = document.getElementById(id);
  const knob = el.querySelector('.knob');
  const travel = 43; // knob travel from the centre [px]
  let pointer = null;
  const place = (dx, dy) => {
    const c = (el.clientWidth - knob.offsetWidth) / 2;
    knob.style.left = (c + dx * travel) + 'px';
    knob.style.top = (c + dy * travel) + 'px';
  };
  const move = (e) => {
    const r = el.getBoundingClientRect();
    let dx = (e.clientX - (r.left + r.width / 2)) / travel;
    let dy = (e.clientY - (r.top + r.height / 2)) / travel;
    const n = Math.hypot(dx, dy);
    if (n > 1) { dx /= n; dy /= n; }
    place(dx, dy);
    operatorInput(id, toValue(dx, -dy));
  };
  const release = () => { pointer = null; place(0, 0); delete state.sources[id]; };
  stickResets.push(release);
  const up = (e) => {
    if (e.pointerId !== pointer) return;
    release();
    operatorInput(id, null);
  };
  el.addEventListener('pointerdown', (e) => {
    if (pointer !== null) return;
    e.preventDefault();
    pointer = e.pointerId;
    el.setPointerCapture(e.pointerId);
    move(e);
  });
  el.addEventListener('pointermove', (e) => { if (e.pointerId === pointer) move(e); });
  el.addEventListener('pointerup', up);
  el.addEventListener('pointercancel', up);
  el.addEventListener('lostpointercapture', up);
}
stick('stick-left', (x, y) => ({ x, z: y, pitch: 0 }));
stick('stick-right', (x) => ({ x: 0, z: 0, pitch: -x }));

// Gamepad (the browser's Gamepad API): left stick x/z, right stick pitch, 0.15 dead band. A pad
// drives only once it has been seen neutral (one that connects deflected starts nothing); one
// that disconnects is neutral at once.
const DEAD_BAND = 0.15;
function pollGamepad() {
  const pads = Array.from((navigator.getGamepads ? navigator.getGamepads() : []) || []);
  const pad = pads.find((p) => p && p.connected);
  if (pad) {
    const dead = (v) => (Math.abs(v) < DEAD_BAND ? 0 : v);
    const v = { x: dead(pad.axes[0] || 0), z: -dead(pad.axes[1] || 0), pitch: -dead(pad.axes[2] || 0) };
    const deflected = v.x || v.z || v.pitch;
    if (!deflected) state.padArmed[pad.index] = true;
    if (deflected && !state.padArmed[pad.index]) {
      if ('gamepad' in state.sources) operatorInput('gamepad', null);
      return;
    }
    operatorInput('gamepad', deflected ? v : null);
  } else {
    state.padArmed = {};
    if ('gamepad' in state.sources) operatorInput('gamepad', null);
  }
}
window.addEventListener('gamepaddisconnected', (e) => {
  delete state.padArmed[e.gamepad ? e.gamepad.index : 0];
  operatorInput('gamepad', null);
});

// The arm view: a tap (or click) zooms on the tool, another shows the whole workspace.
(() => {
  const c = document.getElementById('arm');
  let down = null;
  c.addEventListener('pointerdown', (e) => { down = [e.clientX, e.clientY]; });
  c.addEventListener('pointerup', (e) => {
    if (down && Math.hypot(e.clientX - down[0], e.clientY - down[1]) < 12) {
      state.zoom = !state.zoom;
      c.style.cursor = state.zoom ? 'zoom-out' : 'zoom-in';
    }
    down = null;
  });
})();

// Every 40 ms: the gamepad, the held command again, and the station's link as the page sees it.
setInterval(() => {
  pollGamepad();
  pushCommand(true);
  if (state.connected && state.hello && !state.runStopped) {
    const silentMs = performance.now() - state.lastMessageAt;
    const limitMs = Math.max(1000, 5000 * state.hello.link_timeout_s);
    if (silentMs > limitMs && !state.pageLost) {
      // No state from the station: drive no further blind; neutral until every input is let go.
      state.pageLost = true;
      state.needNeutral = true;
      state.sent = null;
      pushCommand(false);
      showLink(`link lost: neutral (no state from the station for ${Math.round(silentMs)} ms)`);
    }
  }
}, SEND_INTERVAL_MS);

function showLink(text) {
  const banner = document.getElementById('link-banner');
  const lost = state.linkLost || state.pageLost || state.needNeutral;
  if (text) banner.textContent = text + (state.command ? '; let go of every input to drive again' : '');
  else if (lost && state.command) banner.textContent = 'link lost: neutral; let go of every input to drive again';
  else if (lost) banner.textContent = 'link lost: neutral';
  banner.hidden = !lost;
}

// ---------------------------------------------------------------- switches and buttons
document.getElementById('mode').addEventListener('change', (e) => send({ type: 'mode', mode: e.target.value }));
document.getElementById('controller').addEventListener('change', (e) => send({ type: 'controller', controller: e.target.value }));
document.getElementById('clik').addEventListener('change', (e) => send({ type: 'clik', enabled: e.target.checked }));
document.getElementById('null_space').addEventListener('change', (e) => send({ type: 'null_space', enabled: e.target.checked }));
document.getElementById('estimator').addEventListener('change', (e) => send({ type: 'estimator', estimator: e.target.value }));
for (const b of document.querySelectorAll('[data-fault]')) {
  b.addEventListener('click', () => send({ type: 'fault', fault: b.dataset.fault }));
}
document.getElementById('save').addEventListener('click', () => send({ type: 'save', name: document.getElementById('save-name').value }));
document.getElementById('restart').addEventListener('click', () => send({ type: 'restart' }));

// ---------------------------------------------------------------- connection
function setStatus(text, kind) {
  const el = document.getElementById('status');
  el.textContent = text;
  el.className = kind || '';
}
function show(message, error) {
  const el = document.getElementById('message');
  el.textContent = message;
  el.className = error ? 'error' : '';
}
window.operatorHistory = () => state.history.slice();
window.operatorStatus = () => ({
  connected: state.connected, refused: state.refused, takenOver: state.takenOver,
  closeReason: state.closeReason,
  status: document.getElementById('status').textContent,
  message: document.getElementById('message').textContent,
  linkBanner: document.getElementById('link-banner').hidden ? '' : document.getElementById('link-banner').textContent,
  stopBanner: !document.getElementById('estop-banner').hidden,
  linkLost: state.linkLost || !!state.pageLost, needNeutral: state.needNeutral,
  command: state.command, zoom: state.zoom, maxSendGapMs: state.maxSendGapMs,
  frame: state.frame, events: state.events.slice(), hello: state.hello,
  wallsDrawn: Number(document.getElementById('arm').dataset.walls || 0),
  placedDrawn: Number(document.getElementById('arm').dataset.placed || 0),
  wallText: document.getElementById('wall-clearance').textContent,
});

function connect() {
  if (!token) {
    setStatus('no token', 'bad');
    show('open the address the station printed at its start (it ends in ?token=...)', true);
    return;
  }
  const socket = new WebSocket(`ws://${location.host}/ws?token=${encodeURIComponent(token)}`);
  state.socket = socket;
  socket.onopen = () => {
    state.connected = true; state.sent = null; state.closeReason = '';
    state.lastMessageAt = performance.now();
    setStatus('connected, neutral', 'ok');
    // A new connection starts neutral at the station: release first. An input still held from
    // before starts nothing: it must be let go first (no motion by itself when a link returns).
    send({ type: 'release' });
    state.sent = JSON.stringify(null);
    if (state.stopPending) { state.stopPending = false; send({ type: 'stop' }); }
    if (state.command) { state.needNeutral = true; showLink('reconnected: neutral'); }
  };
  socket.onmessage = (e) => {
    state.lastMessageAt = performance.now();
    if (state.pageLost) { state.pageLost = false; showLink(); }
    let m;
    try { m = JSON.parse(e.data); } catch (err) { show('the server sent something that is not JSON', true); return; }
    receive(m);
  };
  socket.onclose = (e) => {
    const was = state.connected;
    state.connected = false;
    state.sent = null;
    state.closeReason = e.reason || '';
    // 4001: another page took over (its message may not have arrived): do not take it back.
    if (e.code === 4001 && !state.refused) {
      state.refused = true; state.takenOver = true;
      setStatus('taken over', 'bad');
      show('another page with this station\'s token took over: this page no longer drives; reload to take it back', true);
    }
    if (state.refused) return;
    setStatus('disconnected: neutral, the arm is held', 'bad');
    if (e.reason) show(`closed by the station: ${e.reason}; the machine is neutral; reconnecting`, true);
    else if (was) show('connection lost: the machine is neutral (the controller holds the arm); reconnecting', true);
    setTimeout(connect, 1000);
  };
}

function receive(m) {
  switch (m.type) {
    case 'hello':
      state.hello = m;
      syncSwitches(m.settings);
      break;
    case 'state': {
      state.frame = m;
      state.path.push([m.pose[0], m.pose[1]]);
      state.refPath.push([m.reference[0], m.reference[1]]);
      if (state.path.length > PATH_POINTS) { state.path.shift(); state.refPath.shift(); }
      state.history.push(m);
      while (state.history.length && state.history[0].t < m.t - HISTORY_S) state.history.shift();
      for (const ev of m.events) addEvent(ev, m.fault_active);
      // Every frame (50 a second) is also a chance to send the held command again, should the
      // 40 ms timer be late.
      pushCommand(true);
      showController(m.settings);
      document.getElementById('estop-banner').hidden = !m.emergency_stop && !state.stopPending;
      if (state.linkLost !== m.link_lost) {
        state.linkLost = m.link_lost;
        if (m.link_lost) state.needNeutral = state.command !== null;
        showLink();
      }
      if (state.connected) {
        const moving = m.command.some((v) => v !== 0);
        let text = m.safe_stop ? (m.wall_stop ? 'SAFE STOP: wall crossed' : 'SAFE STOP') : (moving ? 'driving' : 'connected, neutral');
        const lost = m.link_lost || state.needNeutral || state.pageLost;
        if (m.emergency_stop) text = 'EMERGENCY STOP';
        else if (lost) text = 'link lost: neutral';
        setStatus(text, m.safe_stop || m.emergency_stop || lost ? 'bad' : 'ok');
      }
      break;
    }
    case 'error': show(m.message, true); break;
    case 'notice':
      if (m.message) show(m.message, false);
      if (m.message.startsWith('restarted')) { state.path = []; state.refPath = []; state.history = []; state.runStopped = false; }
      break;
    case 'saved': show(`saved ${m.steps} intervals to ${m.path}`, false); break;
    case 'stopped': state.runStopped = true; show(`the run stopped: ${m.reason}; press restart`, true); break;
    case 'link_lost':
      state.linkLost = true;
      state.needNeutral = state.command !== null;
      show(m.message, true);
      showLink();
      setStatus('link lost: neutral', 'bad');
      break;
    case 'refused':
      state.refused = true;
      setStatus('refused', 'bad');
      show(m.message, true);
      break;
    case 'taken_over':
      state.refused = true;
      state.takenOver = true;
      setStatus('taken over', 'bad');
      show(m.message, true);
      break;
    default: show(`unknown message from the server: ${m.type}`, true);
  }
}

function syncSwitches(s) {
  if (!s) return;
  document.getElementById('mode').value = s.mode;
  document.getElementById('clik').checked = s.clik;
  document.getElementById('null_space').checked = s.null_space;
  document.getElementById('estimator').value = s.estimator;
  document.getElementById('controller').value = s.controller;
  showController(s);
}

// Which controller runs, from every frame (a refused switch leaves the select as it was): its
// name in the header, and the CLIK switch off limits while the unified MPC runs (it has no CLIK).
const CONTROLLER_NAMES = { cascade: 'controller: CLIK-QP + MPC cascade', unified: 'controller: unified MPC' };
function showController(s) {
  if (!s || !s.controller) return;
  const name = document.getElementById('controller-name');
  const text = CONTROLLER_NAMES[s.controller] || `controller: ${s.controller}`;
  if (name.textContent !== text) name.textContent = text;
  const select = document.getElementById('controller');
  if (document.activeElement !== select && select.value !== s.controller) select.value = s.controller;
  document.getElementById('clik').disabled = s.controller === 'unified';
}

function addEvent(text, fault) {
  state.events.push(text);
  const li = document.createElement('li');
  li.textContent = text;
  if (fault) li.className = 'fault';
  const list = document.getElementById('events');
  list.prepend(li);
  while (list.children.length > 200) list.lastChild.remove();
}

// ---------------------------------------------------------------- drawing
// The reference path (orange, dashed) and the tool's path (blue) through the view's transform
// from metres to pixels (X, Z): the arm's view and its enlarged inset draw the same two lines.
function drawPaths(g, X, Z) {
  const line = (pts, color, dash) => {
    if (pts.length < 2) return;
    g.strokeStyle = color; g.setLineDash(dash); g.lineWidth = 1.5; g.beginPath();
    g.moveTo(X(pts[0][0]), Z(pts[0][1]));
    for (const p of pts) g.lineTo(X(p[0]), Z(p[1]));
    g.stroke(); g.setLineDash([]);
  };
  line(state.refPath, '#ef6c00', [5, 3]);
  line(state.path, '#1565c0', []);
}

// The part of polygon `poly` on the far side of the line through p with normal n (where
// n . (q - p) <= 0), Sutherland-Hodgman for one edge.
function clipHalfPlane(poly, p, n) {
  const out = [];
  const side = (q) => n[0] * (q[0] - p[0]) + n[1] * (q[1] - p[1]);
  for (let i = 0; i < poly.length; i++) {
    const a = poly[i], b = poly[(i + 1) % poly.length];
    const sa = side(a), sb = side(b);
    if (sa <= 0) out.push(a);
    if ((sa <= 0) !== (sb <= 0)) {
      const t = sa / (sa - sb);
      out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
    }
  }
  return out;
}

// A wall's no-go region inside the view x0..x1, z0..z1 [m]: a half-plane is the view cut by its
// line, a convex polygon is cut by the view's four edges.
function wallRegion(w, x0, x1, z0, z1) {
  const view = [[x0, z0], [x1, z0], [x1, z1], [x0, z1]];
  if (w.kind === 'half_plane') return clipHalfPlane(view, w.point, w.normal);
  let poly = w.corners;
  for (const [p, n] of [[[x0, 0], [-1, 0]], [[x1, 0], [1, 0]], [[0, z0], [0, -1]], [[0, z1], [0, 1]]]) {
    if (poly.length) poly = clipHalfPlane(poly, p, n);
  }
  return poly;
}

// The virtual walls shaded (the scenario's red, the placed ones orange) with their edges, clipped
// to the view; returns how many, and how many placed, are in view.
function drawWalls(g, X, Z, x0, x1, z0, z1, walls) {
  const drawn = { walls: 0, placed: 0 };
  g.save();
  g.beginPath(); g.rect(X(x0), Z(z1), X(x1) - X(x0), Z(z0) - Z(z1)); g.clip();
  for (const w of walls || []) {
    const region = wallRegion(w, x0, x1, z0, z1);
    if (region.length < 3) continue;
    drawn.walls++;
    if (w.placed) drawn.placed++;
    g.fillStyle = w.placed ? 'rgba(239, 108, 0, 0.28)' : 'rgba(198, 40, 40, 0.18)';
    g.strokeStyle = w.placed ? '#ef6c00' : '#c62828';
    g.lineWidth = 2;
    g.beginPath(); g.moveTo(X(region[0][0]), Z(region[0][1]));
    for (const q of region) g.lineTo(X(q[0]), Z(q[1]));
    g.closePath(); g.fill();
    g.beginPath();
    if (w.kind === 'half_plane') {
      // The wall's line, across the whole view.
      const L = Math.hypot(x1 - x0, z1 - z0), t = [-w.normal[1], w.normal[0]];
      g.moveTo(X(w.point[0] - L * t[0]), Z(w.point[1] - L * t[1]));
      g.lineTo(X(w.point[0] + L * t[0]), Z(w.point[1] + L * t[1]));
    } else {
      g.moveTo(X(w.corners[0][0]), Z(w.corners[0][1]));
      for (const q of w.corners) g.lineTo(X(q[0]), Z(q[1]));
      g.closePath();
    }
    g.stroke();
  }
  g.restore();
  return drawn;
}

const background = { hello: null, canvas: document.createElement('canvas') };
function drawBackground(g, c, hello, X, Z, s, x0, x1, z0, z1) {
  g.font = '11px system-ui';
  // Workspace.
  g.fillStyle = 'rgba(90, 130, 200, 0.10)';
  for (const [x, z] of hello.workspace) g.fillRect(X(x) - 3, Z(z) - 3, 6, 6);
  // The IK's cartesian box.
  g.strokeStyle = '#8e24aa'; g.setLineDash([6, 4]); g.lineWidth = 1;
  const bx0 = Math.max(hello.cartesian_min[0], x0), bx1 = Math.min(hello.cartesian_max[0], x1);
  const bz0 = Math.max(hello.cartesian_min[1], z0), bz1 = Math.min(hello.cartesian_max[1], z1);
  g.strokeRect(X(bx0), Z(bz1), (bx1 - bx0) * s, (bz1 - bz0) * s);
  g.setLineDash([]);
  // Ground line and scale bar.
  g.strokeStyle = '#999'; g.beginPath(); g.moveTo(0, Z(0)); g.lineTo(c.width, Z(0)); g.stroke();
  g.fillStyle = '#333'; g.fillRect(10, c.height - 14, s, 3); g.fillText('1 m', 14, c.height - 18);
}

function drawArm() {
  const c = document.getElementById('arm');
  const g = c.getContext('2d');
  g.clearRect(0, 0, c.width, c.height);
  const hello = state.hello; const f = state.frame;
  if (!hello) return;
  // World bounds from the workspace, the same scale on both axes (drawn to scale).
  let x0 = 0, x1 = 0, z0 = 0, z1 = 0;
  for (const [x, z] of hello.workspace) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); z0 = Math.min(z0, z); z1 = Math.max(z1, z); }
  const pad = 0.3;
  x0 -= pad; x1 += pad; z0 -= pad; z1 += pad;
  if (state.zoom && f) {
    // Zoomed: 1.6 m across, centred on the tool, the same aspect as the canvas.
    const half = 0.8, aspect = c.height / c.width;
    x0 = f.drawing.tool[0] - half; x1 = f.drawing.tool[0] + half;
    z0 = f.drawing.tool[1] - half * aspect; z1 = f.drawing.tool[1] + half * aspect;
  }
  const s = Math.min(c.width / (x1 - x0), c.height / (z1 - z0));
  const X = (x) => (x - x0) * s;
  const Z = (z) => c.height - (z - z0) * s;
  // The workspace, the IK's box, the ground and the scale bar: drawn once per greeting into an
  // offscreen canvas when not zoomed (the page's thread must stay free to send the sticks).
  if (state.zoom) {
    drawBackground(g, c, hello, X, Z, s, x0, x1, z0, z1);
  } else {
    if (background.hello !== hello || background.canvas.width !== c.width || background.canvas.height !== c.height) {
      background.canvas.width = c.width; background.canvas.height = c.height;
      const b = background.canvas.getContext('2d');
      b.clearRect(0, 0, c.width, c.height);
      drawBackground(b, c, hello, X, Z, s, x0, x1, z0, z1);
      background.hello = hello;
    }
    g.drawImage(background.canvas, 0, 0);
  }
  // The virtual walls over the whole canvas (the page's test reads how many are in view off it).
  const drawn = drawWalls(g, X, Z, x0, x0 + c.width / s, z0, z0 + c.height / s, f ? f.walls : []);
  c.dataset.walls = drawn.walls; c.dataset.placed = drawn.placed;
  // Reference and tool path.
  drawPaths(g, X, Z);
  if (!f) return;
  const d = f.drawing;
  // Links.
  g.strokeStyle = '#37474f'; g.lineWidth = 7; g.lineCap = 'round'; g.beginPath();
  g.moveTo(X(d.ground[0]), Z(d.ground[1]));
  for (const j of d.joints) g.lineTo(X(j[0]), Z(j[1]));
  g.lineTo(X(d.tool[0]), Z(d.tool[1]));
  g.stroke();
  // Tool four-bar.
  g.strokeStyle = '#78909c'; g.lineWidth = 3; g.beginPath();
  g.moveTo(X(d.four_bar[0][0]), Z(d.four_bar[0][1]));
  for (const p of d.four_bar) g.lineTo(X(p[0]), Z(p[1]));
  g.stroke();
  // Cylinders: barrel (L_min long, from the base-side pin) and rod.
  d.cylinders.forEach(([a, b], i) => {
    const len = Math.hypot(b[0] - a[0], b[1] - a[1]);
    const frac = Math.min(1, (hello.l_min[i] * 0.55) / len);
    const m = [a[0] + (b[0] - a[0]) * frac, a[1] + (b[1] - a[1]) * frac];
    g.lineCap = 'butt';
    g.strokeStyle = '#c62828'; g.lineWidth = 9; g.beginPath(); g.moveTo(X(a[0]), Z(a[1])); g.lineTo(X(m[0]), Z(m[1])); g.stroke();
    g.strokeStyle = '#bdbdbd'; g.lineWidth = 4; g.beginPath(); g.moveTo(X(m[0]), Z(m[1])); g.lineTo(X(b[0]), Z(b[1])); g.stroke();
  });
  // Joints and tool point.
  g.fillStyle = '#000';
  for (const j of [d.ground, ...d.joints]) { g.beginPath(); g.arc(X(j[0]), Z(j[1]), 3.5, 0, 7); g.fill(); }
  g.fillStyle = '#1565c0'; g.beginPath(); g.arc(X(d.tool[0]), Z(d.tool[1]), 5, 0, 7); g.fill();
  if (!state.zoom) drawInset(g, c, d.tool);
  // Legend.
  g.font = '11px system-ui'; g.fillStyle = '#1565c0'; g.fillText('tool path', c.width - 150, 16);
  g.fillStyle = '#ef6c00'; g.fillText('reference', c.width - 150, 30);
  g.fillStyle = '#8e24aa'; g.fillText('cartesian box (IK)', c.width - 150, 44);
  g.fillStyle = 'rgba(90,130,200,0.8)'; g.fillText('reachable workspace', c.width - 150, 58);
  if (f.walls.length) {
    g.fillStyle = '#c62828'; g.fillText('virtual wall', c.width - 150, 72);
    g.fillStyle = '#ef6c00'; g.fillText('placed wall', c.width - 80, 72);
  }
}

// The tool path and its reference enlarged around where the tool has been (0.1 m grid).
function drawInset(g, c, tool) {
  const size = 200, left = c.width - size - 10, top = 100;
  let x0 = tool[0], x1 = tool[0], z0 = tool[1], z1 = tool[1];
  for (const p of state.path.concat(state.refPath)) {
    x0 = Math.min(x0, p[0]); x1 = Math.max(x1, p[0]); z0 = Math.min(z0, p[1]); z1 = Math.max(z1, p[1]);
  }
  const span = Math.max(0.4, x1 - x0 + 0.1, z1 - z0 + 0.1);
  const cx = (x0 + x1) / 2, cz = (z0 + z1) / 2;
  const s = size / span;
  const X = (x) => left + size / 2 + (x - cx) * s;
  const Z = (z) => top + size / 2 - (z - cz) * s;
  g.save();
  g.fillStyle = '#fff'; g.fillRect(left, top, size, size);
  g.beginPath(); g.rect(left, top, size, size); g.clip();
  g.strokeStyle = '#eee'; g.lineWidth = 1;
  for (let x = Math.ceil((cx - span / 2) * 10) / 10; x < cx + span / 2; x += 0.1) { g.beginPath(); g.moveTo(X(x), top); g.lineTo(X(x), top + size); g.stroke(); }
  for (let z = Math.ceil((cz - span / 2) * 10) / 10; z < cz + span / 2; z += 0.1) { g.beginPath(); g.moveTo(left, Z(z)); g.lineTo(left + size, Z(z)); g.stroke(); }
  if (state.frame) drawWalls(g, X, Z, cx - span / 2, cx + span / 2, cz - span / 2, cz + span / 2, state.frame.walls);
  drawPaths(g, X, Z);
  g.fillStyle = '#1565c0'; g.beginPath(); g.arc(X(tool[0]), Z(tool[1]), 4, 0, 7); g.fill();
  g.restore();
  g.strokeStyle = '#999'; g.strokeRect(left, top, size, size);
  g.fillStyle = '#333'; g.font = '11px system-ui'; g.fillText('tool path, enlarged (0.1 m grid)', left, top - 4);
}

function drawStrokes() {
  const c = document.getElementById('strokes'); const g = c.getContext('2d');
  g.clearRect(0, 0, c.width, c.height);
  const f = state.frame, h = state.hello;
  if (!f || !h) return;
  g.font = '11px system-ui';
  for (let i = 0; i < 4; i++) {
    const y = 4 + i * 16;
    const frac = (f.lengths[i] - h.l_min[i]) / (h.l_max[i] - h.l_min[i]);
    g.fillStyle = '#333'; g.fillText(`cyl ${i + 1}`, 0, y + 10);
    g.strokeStyle = '#999'; g.strokeRect(40, y, 400, 12);
    g.fillStyle = frac < 0.03 || frac > 0.97 ? '#c62828' : '#43a047';
    g.fillRect(40, y, 400 * Math.max(0, Math.min(1, frac)), 12);
    g.fillStyle = '#333';
    g.fillText(`${((f.lengths[i] - h.l_min[i]) * 1000).toFixed(0)} / ${((h.l_max[i] - h.l_min[i]) * 1000).toFixed(0)} mm`, 448, y + 10);
  }
}

const COLORS = ['#1565c0', '#2e7d32', '#ef6c00', '#6a1b9a'];
function chart(id, title, unit, series, limits) {
  const c = document.getElementById(id); const g = c.getContext('2d');
  g.clearRect(0, 0, c.width, c.height);
  const hist = state.history;
  const left = 50, right = c.width - 90, top = 14, bottom = c.height - 14;
  g.font = '11px system-ui'; g.fillStyle = '#333'; g.fillText(`${title} [${unit}]`, left, 10);
  if (hist.length < 2) return;
  let lo = Infinity, hi = -Infinity;
  for (const s of series) for (const fr of hist) { const v = s.value(fr); if (Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); } }
  for (const l of limits || []) { lo = Math.min(lo, l.value); hi = Math.max(hi, l.value); }
  if (!(hi > lo)) { hi = lo + 1; }
  const span = hi - lo; lo -= 0.05 * span; hi += 0.05 * span;
  const t1 = hist[hist.length - 1].t, t0 = t1 - HISTORY_S;
  const X = (t) => left + (t - t0) / HISTORY_S * (right - left);
  const Y = (v) => bottom - (v - lo) / (hi - lo) * (bottom - top);
  g.strokeStyle = '#ccc'; g.strokeRect(left, top, right - left, bottom - top);
  g.fillStyle = '#555'; g.fillText(hi.toPrecision(3), 2, top + 8); g.fillText(lo.toPrecision(3), 2, bottom);
  for (const l of limits || []) {
    g.strokeStyle = '#c62828'; g.setLineDash([4, 3]); g.beginPath(); g.moveTo(left, Y(l.value)); g.lineTo(right, Y(l.value)); g.stroke(); g.setLineDash([]);
    g.fillStyle = '#c62828'; g.fillText(l.label, left + 4, Y(l.value) - 3);
  }
  series.forEach((s, k) => {
    g.strokeStyle = s.color || COLORS[k % 4]; g.lineWidth = 1.2; g.setLineDash(s.dash || []); g.beginPath();
    hist.forEach((fr, i) => { const v = s.value(fr); if (i === 0) g.moveTo(X(fr.t), Y(v)); else g.lineTo(X(fr.t), Y(v)); });
    g.stroke(); g.setLineDash([]);
    g.fillStyle = s.color || COLORS[k % 4]; g.fillText(s.label, right + 4, top + 10 + 11 * k);
  });
}

function drawCharts() {
  const h = state.hello;
  if (!h) return;
  const lpm = 60000; // m^3/s -> L/min
  chart('chart-error', 'position error', 'mm', [{ label: '|e| x/z', value: (f) => f.error_m * 1000 }]);
  const flows = [0, 1, 2, 3].map((i) => ({ label: `Q${i + 1}`, value: (f) => f.valve_flows[i] * lpm }));
  flows.push({ label: 'sum |Q|', color: '#000', value: (f) => f.valve_flows.reduce((a, q) => a + Math.abs(q), 0) * lpm });
  chart('chart-flow', 'valve flows', 'L/min', flows, [{ label: 'pump limit', value: h.pump_flow_limit * lpm }]);
  const pressures = [];
  for (let i = 0; i < 4; i++) {
    pressures.push({ label: `cap ${i + 1}`, color: COLORS[i], value: (f) => f.cap_pressures[i] / 1e5 });
    pressures.push({ label: `rod ${i + 1}`, color: COLORS[i], dash: [3, 2], value: (f) => f.rod_pressures[i] / 1e5 });
  }
  chart('chart-pressure', 'chamber pressures', 'bar', pressures);
}

function readout() {
  const f = state.frame;
  if (!f) return;
  document.getElementById('readout').textContent =
    `t ${f.t.toFixed(2)} s  x ${(f.pose[0] * 1000).toFixed(0)} mm  z ${(f.pose[1] * 1000).toFixed(0)} mm  ` +
    `pitch ${(f.pose[2] * 180 / Math.PI).toFixed(1)} deg  error ${(f.error_m * 1000).toFixed(1)} mm` +
    (f.lag_s > 0.05 ? `  (behind real time by ${f.lag_s.toFixed(2)} s)` : '');
  showWalls(f);
}

// The walls' line beside their buttons: how many, the arm's clearance, a wall stop.
function showWalls(f) {
  const el = document.getElementById('wall-clearance');
  const placed = f.walls.filter((w) => w.placed).length;
  let text = 'no walls';
  if (f.walls.length) {
    const d = f.wall_clearance_m === null ? '-' : (f.wall_clearance_m * 1000).toFixed(0);
    text = `${f.walls.length} wall${f.walls.length > 1 ? 's' : ''} (${placed} placed), clearance ${d} mm`;
  }
  if (f.wall_stop) text += `; ${f.wall_stop}`;
  if (el.textContent !== text) el.textContent = text;
  el.className = f.wall_stop || (f.wall_clearance_m !== null && f.wall_clearance_m < 0.03) ? 'near' : '';
}

// The view is drawn at most 30 times a second, and only when something changed: the page's
// thread must stay free to send the sticks (a page that stalls for the link timeout stops the
// arm).
// The strip charts at most 10 times a second.
const view = { at: -1e9, chartsAt: -1e9, frame: null, hello: null, zoom: false };
function frame(now) {
  if (now - view.at >= 33 && (view.frame !== state.frame || view.hello !== state.hello || view.zoom !== state.zoom)) {
    view.at = now; view.frame = state.frame; view.hello = state.hello; view.zoom = state.zoom;
    drawArm(); drawStrokes(); readout();
    if (now - view.chartsAt >= 100) { view.chartsAt = now; drawCharts(); }
  }
  requestAnimationFrame(frame);
}

connect();
requestAnimationFrame(frame);
