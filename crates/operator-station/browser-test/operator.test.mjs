// End-to-end test of the operator station in a real headless browser (Debian's chromium driven
// by playwright-core; Playwright's own browser is never downloaded). Run by
// `cargo xtask test --stage browser`, which passes the release xtask binary as OPERATOR_XTASK.
//
// Each test starts `xtask operator --port 0`, reads the printed URL (with its session token)
// and opens it. The desktop test (1240 x 860) drives the tool right and up through the page's
// one input function (window.operatorInput) and checks each move against the integral of the
// command the server reports it held; checks that releasing holds the arm; drives with the
// keyboard, the on-screen stick and a faked gamepad (navigator.getGamepads replaced before the
// page loads: a pad that connects deflected starts nothing, one that disconnects while
// deflected is neutral); presses a fault button; switches to the unified MPC and back; places
// a virtual wall at the tool while driving into it (the wall drawn, the tool stopped at it),
// another with the P key, and clears them; freezes the tab with the stick held (the link-loss stop, measured); presses the emergency stop with
// the button, Space and Escape (latched until a reset, which is refused with an input held and
// starts nothing); opens a second page that takes over; and stops the server. The phone test
// (390 x 844, touch) checks that nothing scrolls sideways, drives both sticks by touch at once,
// zooms the arm view with a tap and presses the stop by touch. Both save screenshots, and both
// fail on any console error.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { mkdtempSync, mkdirSync, rmSync } from 'node:fs';
import { loadavg, tmpdir } from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

const xtask = process.env.OPERATOR_XTASK;
const root = process.env.OPERATOR_ROOT || path.resolve(import.meta.dirname, '..', '..', '..');
const shots = process.env.OPERATOR_SCREENSHOTS || path.join(root, 'target', 'browser-test');
const MOVE_S = 3.0;
// Stated error of a move: 10 mm plus 10 % of the commanded displacement (the tool lags its
// reference by the valve time constant and the controller's tracking error, a few mm).
const tolerance = (commanded) => 0.010 + 0.10 * Math.abs(commanded);
const CHROMIUM_ARGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
  '--disable-background-networking', '--disable-component-update', '--disable-sync'];

function startServer(recordDir) {
  assert.ok(xtask, 'OPERATOR_XTASK must name the xtask binary');
  const child = spawn(xtask, ['operator', '--port', '0', '--record-dir', recordDir], {
    cwd: root, stdio: ['ignore', 'pipe', 'pipe'],
  });
  let log = '';
  child.stderr.on('data', (d) => { log += d; });
  const url = new Promise((resolve, reject) => {
    let out = '';
    const timer = setTimeout(() => reject(new Error(`no URL printed in 60 s; log: ${log}`)), 60000);
    child.stdout.on('data', (d) => {
      out += d;
      const m = out.match(/operator station: (http:\/\/127\.0\.0\.1:\d+\/\?token=[0-9a-f]{32})\n/);
      if (m) { clearTimeout(timer); resolve(m[1]); }
    });
    child.on('exit', (code) => { clearTimeout(timer); reject(new Error(`server exited with ${code}: ${log}`)); });
  });
  return { child, url, log: () => log };
}

// Every console error and uncaught exception of a page.
function watchErrors(page) {
  const errors = [];
  page.on('console', (m) => { if (m.type() === 'error') errors.push(`console: ${m.text()}`); });
  page.on('pageerror', (e) => errors.push(`exception: ${e}`));
  return errors;
}

// Replaces the Gamepad API before any script of the page runs: window.__pads is what
// navigator.getGamepads() returns.
const FAKE_GAMEPADS = () => {
  window.__pads = [null, null, null, null];
  Object.defineProperty(Navigator.prototype, 'getGamepads', {
    configurable: true, value: function getGamepads() { return window.__pads; },
  });
};

const status = (page) => page.evaluate(() => window.operatorStatus());
const neutral = (command) => command.every((v) => v === 0);
const frameNow = async (page) => (await status(page)).frame;
const simTime = async (page) => (await frameNow(page)).t;
async function waitSim(page, seconds) {
  const t0 = await simTime(page);
  await page.waitForFunction((t) => window.operatorStatus().frame.t >= t, t0 + seconds, { timeout: 60000 + seconds * 4000 });
}
async function commandIs(page, expected, timeout = 10000) {
  try {
    await page.waitForFunction(
      (e) => { const c = window.operatorStatus().frame.command; return e.every((v, i) => Math.abs(c[i] - v) < 1e-9); },
      expected, { timeout });
  } catch (e) {
    const s = await status(page);
    throw new Error(`the station held ${JSON.stringify(s.frame.command)}, not ${JSON.stringify(expected)} (the page's command ${JSON.stringify(s.command)}, status ${s.status}, ${s.message})`);
  }
}
async function openStation(context, url) {
  const page = await context.newPage();
  const errors = watchErrors(page);
  await page.goto(url);
  await page.waitForFunction(() => window.operatorStatus && window.operatorStatus().connected && window.operatorStatus().frame, null, { timeout: 60000 });
  return { page, errors };
}

// The tool's displacement since simulated time t0 and the commanded one (the integral of the
// command the frames report).
function displacement(page, t0) {
  return page.evaluate((t0) => {
    const s = window.operatorStatus();
    const h = s.hello.control_interval_s;
    const frames = window.operatorHistory().filter((f) => f.t >= t0);
    const commanded = [0, 1, 2].map((j) => frames.reduce((a, f) => a + f.command[j] * h, 0));
    const last = s.frame;
    return {
      moved: [last.pose[0] - frames[0].pose[0], last.pose[1] - frames[0].pose[1]], commanded,
      error_m: last.error_m, linkLost: frames.some((f) => f.link_lost), maxSendGapMs: s.maxSendGapMs,
    };
  }, t0);
}

// Drives one input for `seconds` of simulated time, releases, lets the arm settle.
async function moveOnce(page, input, seconds) {
  const before = await frameNow(page);
  await page.evaluate((v) => window.operatorInput('test', v), input);
  await waitSim(page, seconds);
  await page.evaluate(() => window.operatorInput('test', null));
  await waitSim(page, 1.0);
  return displacement(page, before.t);
}

// moveOnce, again if the station stopped the arm on a lost link: a page whose thread stalls for
// longer than the link timeout (a machine loaded by other work does it to a healthy page) is
// stopped by design. Such a move is said in the log with the page's longest gap between stick
// messages, and tried again, three times at most.
async function move(page, input, seconds = MOVE_S) {
  for (let attempt = 1; ; attempt++) {
    const result = await moveOnce(page, input, seconds);
    if (!result.linkLost) return result;
    console.log(`move ${JSON.stringify(input)}: the station went neutral on a lost link (the page's longest gap between stick messages ${result.maxSendGapMs.toFixed(0)} ms; the machine's load average ${loadavg()[0].toFixed(1)}); again`);
    assert.ok(attempt < 3, `the link was lost in ${attempt} tries of the move ${JSON.stringify(input)}`);
    await waitSim(page, 0.5);
  }
}
const mm = (v) => (v * 1000).toFixed(1);

async function launch() {
  return chromium.launch({ executablePath: '/usr/bin/chromium', headless: true, args: CHROMIUM_ARGS });
}

test('desktop: drives, holds, gamepad, faults, link loss, emergency stop, takeover', { timeout: 420000 }, async () => {
  const recordDir = mkdtempSync(path.join(tmpdir(), 'operator-records-'));
  const server = startServer(recordDir);
  let browser;
  try {
    const url = await server.url;
    browser = await launch();
    const context = await browser.newContext({ viewport: { width: 1240, height: 860 } });
    await context.addInitScript(FAKE_GAMEPADS);
    const { page, errors } = await openStation(context, url);
    await waitSim(page, 2.0);

    const right = await move(page, { x: 1, z: 0, pitch: 0 });
    console.log(`right: moved (${mm(right.moved[0])}, ${mm(right.moved[1])}) mm, commanded (${mm(right.commanded[0])}, ${mm(right.commanded[1])}) mm; the page's longest gap between stick messages ${right.maxSendGapMs.toFixed(0)} ms`);
    assert.ok(right.commanded[0] > 0.2, `the right move commanded only ${right.commanded[0]} m`);
    assert.ok(Math.abs(right.moved[0] - right.commanded[0]) < tolerance(right.commanded[0]), `x moved ${right.moved[0]} m for ${right.commanded[0]} m commanded`);
    assert.ok(Math.abs(right.moved[1]) < tolerance(0), `z moved ${right.moved[1]} m on a move right`);

    const up = await move(page, { x: 0, z: 1, pitch: 0 });
    console.log(`up: moved (${mm(up.moved[0])}, ${mm(up.moved[1])}) mm, commanded (${mm(up.commanded[0])}, ${mm(up.commanded[1])}) mm; longest gap ${up.maxSendGapMs.toFixed(0)} ms`);
    assert.ok(up.commanded[1] > 0.2, `the up move commanded only ${up.commanded[1]} m`);
    assert.ok(Math.abs(up.moved[1] - up.commanded[1]) < tolerance(up.commanded[1]), `z moved ${up.moved[1]} m for ${up.commanded[1]} m commanded`);
    assert.ok(Math.abs(up.moved[0]) < tolerance(0), `x moved ${up.moved[0]} m on a move up`);

    // Released: neutral, the controller holds the arm. After 2 s more to settle (the valves lag
    // the command by their time constant), over 2 s the reference stays put (within 0.1 mm) and
    // the tool stays within 6 mm of it in every interval: under the scenario's sensor noise
    // (0.2 mm, 0.5 bar) a held tool wanders a few mm about its reference, it does not run away.
    await waitSim(page, 2.0);
    const held0 = await frameNow(page);
    assert.ok(neutral(held0.command), `held at ${held0.command}`);
    await waitSim(page, 2.0);
    const hold = await page.evaluate((t0) => {
      const frames = window.operatorHistory().filter((f) => f.t >= t0);
      const first = frames[0], last = frames[frames.length - 1];
      return {
        span: last.t - first.t,
        refMoved: Math.max(...frames.map((f) => Math.hypot(f.reference[0] - first.reference[0], f.reference[1] - first.reference[1]))),
        maxError: Math.max(...frames.map((f) => f.error_m)),
        drift: Math.hypot(last.pose[0] - first.pose[0], last.pose[1] - first.pose[1]),
        commands: frames.every((f) => f.command.every((v) => v === 0)),
      };
    }, held0.t);
    console.log(`held: over ${hold.span.toFixed(2)} s the tool stayed within ${mm(hold.maxError)} mm of the reference (moved ${mm(hold.drift)} mm end to end), the reference moved ${(hold.refMoved * 1000).toFixed(3)} mm`);
    assert.ok(hold.commands, 'a command other than neutral reached the server while released');
    assert.ok(hold.refMoved < 0.0001, `the reference moved ${hold.refMoved} m while released`);
    assert.ok(hold.maxError < 0.006, `the released tool got ${hold.maxError} m from its reference`);

    // The keyboard reaches the server through the same function: D held is full right, let go
    // is neutral again.
    await page.keyboard.down('KeyD');
    await commandIs(page, [0.1, 0, 0]);
    await page.keyboard.up('KeyD');
    await commandIs(page, [0, 0, 0]);
    await waitSim(page, 1.0);

    // The left on-screen stick with the mouse: pushed fully up is full speed up, let go is
    // neutral.
    const box = await page.locator('#stick-left').boundingBox();
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
    await page.mouse.down();
    await page.mouse.move(box.x + box.width / 2, box.y - 20, { steps: 4 });
    await commandIs(page, [0, 0.1, 0]);
    await page.mouse.up();
    await commandIs(page, [0, 0, 0]);
    await waitSim(page, 1.0);

    // The gamepad (faked before the page loaded). A pad that connects with its stick deflected
    // starts nothing; centred, then pushed, it drives; disconnected while deflected, neutral.
    const pad = (axes) => page.evaluate((axes) => {
      window.__pads[0] = { id: 'test pad', index: 0, connected: true, mapping: 'standard', axes, buttons: [], timestamp: performance.now() };
    }, axes);
    await pad([0, -1, 0, 0]);
    await waitSim(page, 0.5);
    assert.ok(neutral((await frameNow(page)).command), 'a pad that connected deflected drove');
    await pad([0, 0, 0, 0]);
    await waitSim(page, 0.2);
    const padStart = await frameNow(page);
    await pad([0, -1, 0, 0]);
    await commandIs(page, [0, 0.1, 0]);
    await waitSim(page, 2.0);
    await pad([0, 0, 0, 0]);
    await commandIs(page, [0, 0, 0]);
    await waitSim(page, 1.0);
    const padMove = await displacement(page, padStart.t);
    console.log(`gamepad up: moved (${mm(padMove.moved[0])}, ${mm(padMove.moved[1])}) mm, commanded (${mm(padMove.commanded[0])}, ${mm(padMove.commanded[1])}) mm`);
    assert.ok(padMove.commanded[1] > 0.15, `the pad commanded only ${padMove.commanded[1]} m`);
    assert.ok(Math.abs(padMove.moved[1] - padMove.commanded[1]) < tolerance(padMove.commanded[1]), `z moved ${padMove.moved[1]} m for ${padMove.commanded[1]} m commanded by the pad`);
    // Right stick: pitch.
    await pad([0, 0, 1, 0]);
    await commandIs(page, [0, 0, -0.1]);
    await pad([0, 0, 0, 0]);
    await commandIs(page, [0, 0, 0]);
    // Deflected, then unplugged: the browser's gamepaddisconnected, and the pad gone.
    await pad([-1, 0, 0, 0]);
    await commandIs(page, [-0.1, 0, 0]);
    await page.evaluate(() => {
      const gone = window.__pads[0];
      gone.connected = false;
      window.__pads[0] = null;
      const event = new Event('gamepaddisconnected');
      Object.defineProperty(event, 'gamepad', { value: gone });
      window.dispatchEvent(event);
    });
    await commandIs(page, [0, 0, 0], 2000);
    await waitSim(page, 0.5);
    assert.ok(neutral((await frameNow(page)).command), 'the unplugged pad drove on');
    // Gone without an event (the poll sees no pad): neutral too.
    await pad([0, 0, 0, 0]);
    await waitSim(page, 0.1);
    await pad([1, 0, 0, 0]);
    await commandIs(page, [0.1, 0, 0]);
    await page.evaluate(() => { window.__pads[0] = null; });
    await commandIs(page, [0, 0, 0], 2000);
    await waitSim(page, 1.0);

    // A fault button, clicked as a person would: the supervisor's event appears on the page.
    const eventsBefore = (await status(page)).events.length;
    await page.click('#fault-sensor_noise');
    await page.waitForFunction((n) => Array.from(document.querySelectorAll('#events li')).length > n
      && /SensorNoisy/.test(document.getElementById('events').textContent), eventsBefore, { timeout: 20000 });
    const events = (await status(page)).events;
    console.log(`supervisor events on the page: ${events.slice(eventsBefore).join(' | ')}`);
    await waitSim(page, 0.5);
    mkdirSync(shots, { recursive: true });
    await page.screenshot({ path: path.join(shots, 'operator-desktop.png') });
    console.log(`screenshot: ${path.join(shots, 'operator-desktop.png')}`);
    await waitSim(page, 2.0);

    // The controller the scenario selects (noise.ron: the cascade) is shown on the page; the
    // select switches to the unified MPC live, which then drives a move as the cascade did; the
    // CLIK switch is off limits under it (disabled, and refused by the server with one line);
    // the select switches back.
    assert.equal((await status(page)).hello.settings.controller, 'cascade');
    assert.match(await page.textContent('#controller-name'), /cascade/);
    await page.selectOption('#controller', 'unified');
    await page.waitForFunction(() => window.operatorStatus().frame.settings.controller === 'unified', null, { timeout: 20000 });
    assert.match(await page.textContent('#controller-name'), /unified MPC/);
    assert.ok(await page.isDisabled('#clik'), 'the CLIK switch is enabled under the unified MPC');
    await waitSim(page, 1.0);
    const left = await move(page, { x: -1, z: 0, pitch: 0 });
    console.log(`unified, left: moved (${mm(left.moved[0])}, ${mm(left.moved[1])}) mm, commanded (${mm(left.commanded[0])}, ${mm(left.commanded[1])}) mm`);
    assert.ok(left.commanded[0] < -0.2, `the left move commanded only ${left.commanded[0]} m`);
    assert.ok(Math.abs(left.moved[0] - left.commanded[0]) < tolerance(left.commanded[0]), `x moved ${left.moved[0]} m for ${left.commanded[0]} m commanded`);
    assert.ok(Math.abs(left.moved[1]) < tolerance(0), `z moved ${left.moved[1]} m on a move left`);
    await page.evaluate(() => window.operatorSend({ type: 'clik', enabled: false }));
    await page.waitForFunction(() => /switch to the cascade first/.test(window.operatorStatus().message), null, { timeout: 10000 });
    await page.selectOption('#controller', 'cascade');
    await page.waitForFunction(() => window.operatorStatus().frame.settings.controller === 'cascade', null, { timeout: 20000 });
    assert.ok(!(await page.isDisabled('#clik')), 'the CLIK switch stays disabled under the cascade');
    assert.match(await page.textContent('#controller-name'), /cascade/);

    // The virtual walls: "wall at tool" clicked while driving right at full stick places a
    // half-plane across the travel just ahead of the tool; the page draws it (the arm view's
    // data-placed) and shows the clearance; the tool stops at it, at most 10 mm past it (the
    // worksite figure; here on its free side), with no safe stop. P places another at rest
    // (across the last travel); "clear placed walls" removes both.
    assert.equal((await status(page)).wallsDrawn, 0);
    assert.match(await page.textContent('#wall-clearance'), /no walls/);
    await page.evaluate(() => window.operatorInput('test', { x: 1, z: 0, pitch: 0 }));
    await commandIs(page, [0.1, 0, 0]);
    await waitSim(page, 1.0);
    await page.click('#wall-at-tool');
    await page.waitForFunction(() => window.operatorStatus().frame.walls.some((w) => w.placed) && window.operatorStatus().placedDrawn === 1, null, { timeout: 10000 });
    const placedAt = await frameNow(page);
    await waitSim(page, 3.0);
    const walled = await page.evaluate((t0) => {
      const frames = window.operatorHistory().filter((f) => f.t >= t0);
      const last = frames[frames.length - 1];
      const w = last.walls.find((v) => v.placed);
      // The arm's clearance by hand: its base, joints and tool point (the ends of its links).
      const d = (f) => Math.min(...[f.drawing.ground, ...f.drawing.joints, f.drawing.tool]
        .map((q) => w.normal[0] * (q[0] - w.point[0]) + w.normal[1] * (q[1] - w.point[1])));
      const tail = frames.filter((f) => f.t >= last.t - 0.5);
      return {
        nearest: Math.min(...frames.map(d)), atRest: d(last), reported: last.wall_clearance_m, normal: w.normal,
        tailMove: Math.max(...tail.map((f) => Math.hypot(f.pose[0] - last.pose[0], f.pose[1] - last.pose[1]))),
        safeStop: frames.some((f) => f.safe_stop), held: frames.every((f) => f.command[0] === 0.1),
        linkLost: frames.some((f) => f.link_lost), text: document.getElementById('wall-clearance').textContent,
      };
    }, placedAt.t);
    console.log(`wall at tool while driving: ${(await status(page)).message}; closest ${mm(walled.nearest)} mm, at rest ${mm(walled.atRest)} mm off it (moved ${mm(walled.tailMove)} mm in the last 0.5 s), page: ${walled.text}`);
    await page.evaluate(() => window.operatorInput('test', null));
    await commandIs(page, [0, 0, 0]);
    // The screenshot stalls the page's thread: taken in neutral, not with the stick held.
    mkdirSync(shots, { recursive: true });
    await page.screenshot({ path: path.join(shots, 'operator-wall.png') });
    if (walled.linkLost) console.log('the link was lost during the drive into the wall: the stop may be the link\'s too');
    else assert.ok(walled.held, 'the stick was not held at full right through the drive into the wall');
    assert.ok(walled.normal[0] < -0.99, `the wall is not across the travel: normal ${walled.normal}`);
    assert.ok(walled.nearest > -0.010, `the arm went ${mm(-walled.nearest)} mm past the wall`);
    assert.ok(walled.atRest > 0 && walled.atRest < 0.035, `the tool came to rest ${mm(walled.atRest)} mm off the wall`);
    assert.ok(Math.abs(walled.reported - walled.atRest) < 1e-9, `clearance ${walled.reported} reported, ${walled.atRest} by hand`);
    // Stopped, not driving (full stick would be 50 mm in 0.5 s): pressed against the wall the
    // tool wanders by a few mm under the scenario's sensor noise, as a held tool does.
    assert.ok(walled.tailMove < 0.010, `the tool still moved ${mm(walled.tailMove)} mm in the last 0.5 s`);
    assert.ok(!walled.safeStop, 'a safe stop at the wall');
    assert.match(walled.text, /^1 wall \(1 placed\), clearance \d+ mm$/);
    await waitSim(page, 0.5);
    await page.keyboard.press('KeyP');
    await page.waitForFunction(() => window.operatorStatus().placedDrawn === 2, null, { timeout: 10000 });
    assert.ok(neutral((await frameNow(page)).command), 'P drove the arm');
    await page.click('#clear-walls');
    await page.waitForFunction(() => window.operatorStatus().frame.walls.length === 0 && window.operatorStatus().wallsDrawn === 0, null, { timeout: 10000 });
    assert.match((await status(page)).message, /2 placed wall\(s\) cleared/);
    await waitSim(page, 0.5);

    // A bad message gets a clear line on the page, and the server goes on.
    await page.evaluate(() => window.operatorSend({ type: 'input', x: NaN, z: 0, pitch: 0 }));
    await page.waitForFunction(() => /bad message: field `x`/.test(window.operatorStatus().message), null, { timeout: 10000 });
    const t1 = await simTime(page);
    await waitSim(page, 0.2);
    assert.ok((await simTime(page)) > t1, 'the simulation stopped after a bad message');
    await waitSim(page, 1.0);

    // The link-loss stop: the tab freezes for 1.5 s with the stick held at full right (a busy
    // script: nothing of the page runs, its stick messages stop). The server goes neutral
    // within its 200 ms; the page then shows it and will not drive until every input is let go.
    await page.evaluate(() => window.operatorInput('test', { x: 1, z: 0, pitch: 0 }));
    await commandIs(page, [0.1, 0, 0]);
    await waitSim(page, 1.0);
    // The last frame the page had when it froze: its last stick message went about then.
    const frozenAt = await page.evaluate(() => {
      const f = window.operatorStatus().frame;
      const end = performance.now() + 1500;
      while (performance.now() < end) { /* frozen */ }
      return f;
    });
    await page.waitForFunction(() => /link lost: neutral/.test(window.operatorStatus().linkBanner), null, { timeout: 10000 });
    await waitSim(page, 0.5);
    const lost = await page.evaluate((f0) => {
      const frames = window.operatorHistory().filter((f) => f.t > f0.t);
      const k = frames.findIndex((f) => f.link_lost);
      // The tool has stopped from the first interval after which it never gets more than 3 mm
      // farther from where it was (the scenario's 0.2 mm sensor noise makes a held tool wander
      // by a few mm, as the hold check above allows).
      const travel = frames.map((f) => Math.hypot(f.pose[0] - f0.pose[0], f.pose[1] - f0.pose[1]));
      const later = travel.map((_, i) => Math.max(...travel.slice(i)));
      const stop = travel.findIndex((d, i) => later[i] <= d + 0.003);
      const profile = frames.map((f, i) => `${(f.t - f0.t).toFixed(2)}: ${(travel[i] * 1000).toFixed(1)} mm ${f.command[0]}${f.safe_stop ? ' S' : ''}`).join(', ');
      return { neutralAfter: frames[k].t - f0.t, travel: Math.max(...travel), stopAfter: frames[stop].t - f0.t, status: window.operatorStatus(), profile };
    }, frozenAt);
    console.log(`frozen tab at full stick: neutral ${(lost.neutralAfter * 1000).toFixed(0)} ms after the page froze, the tool stopped ${(lost.stopAfter * 1000).toFixed(0)} ms after it, at most ${mm(lost.travel)} mm from where it was; banner: ${lost.status.linkBanner}`);
    if (process.env.OPERATOR_PROFILE) console.log(lost.profile);
    assert.ok(lost.neutralAfter < 0.5, `neutral only ${lost.neutralAfter} s after the page froze`);
    assert.ok(lost.stopAfter < 0.5, `the tool stopped only ${lost.stopAfter} s after the page froze: ${lost.profile}`);
    assert.ok(lost.travel < 0.040, `the tool travelled ${lost.travel} m after the link was lost`);
    assert.match(lost.status.linkBanner, /let go of every input to drive again/);
    assert.equal(lost.status.status, 'link lost: neutral');
    // Still held: nothing moves.
    await waitSim(page, 0.5);
    assert.ok(neutral((await frameNow(page)).command), 'the held stick drove again after the link came back');
    // Let go: the banner goes, and the stick drives again.
    await page.evaluate(() => window.operatorInput('test', null));
    await page.waitForFunction(() => window.operatorStatus().linkBanner === '' && !window.operatorStatus().frame.link_lost, null, { timeout: 10000 });
    await page.evaluate(() => window.operatorInput('test', { x: 0, z: -1, pitch: 0 }));
    await commandIs(page, [0, -0.1, 0]);
    await page.evaluate(() => window.operatorInput('test', null));
    await commandIs(page, [0, 0, 0]);
    await waitSim(page, 1.0);

    // The emergency stop with the button, while driving: a safe stop with zero flow and its own
    // event, latched (the banner stays), a reset refused with an input held, accepted in
    // neutral, and the arm does not move after it.
    await page.evaluate(() => window.operatorInput('test', { x: 1, z: 0, pitch: 0 }));
    await commandIs(page, [0.1, 0, 0]);
    await waitSim(page, 0.5);
    await page.click('#estop');
    await page.waitForFunction(() => { const f = window.operatorStatus().frame; return f.emergency_stop && f.safe_stop && f.flow_references.every((q) => q === 0); }, null, { timeout: 10000 });
    assert.ok((await status(page)).stopBanner, 'no emergency-stop banner');
    assert.match(await page.textContent('#status'), /EMERGENCY STOP/);
    await page.waitForFunction(() => window.operatorStatus().events.some((e) => /EmergencyStop/.test(e)), null, { timeout: 10000 });
    await waitSim(page, 1.0);
    let f = await frameNow(page);
    assert.ok(f.emergency_stop && f.flow_references.every((q) => q === 0), 'the stop did not stay latched');
    assert.ok((await status(page)).stopBanner, 'the banner went without a reset');
    await page.click('#estop-reset');
    await page.waitForFunction(() => /let go of every input first/.test(window.operatorStatus().message), null, { timeout: 10000 });
    await waitSim(page, 0.3);
    assert.ok((await frameNow(page)).emergency_stop, 'reset with an input held');
    await page.evaluate(() => window.operatorInput('test', null));
    await commandIs(page, [0, 0, 0]);
    const beforeReset = await frameNow(page);
    await page.click('#estop-reset');
    await page.waitForFunction(() => !window.operatorStatus().frame.emergency_stop, null, { timeout: 10000 });
    await waitSim(page, 2.0);
    const afterReset = await page.evaluate((t0) => {
      const frames = window.operatorHistory().filter((f) => f.t >= t0);
      // The arm restarts (the supervisor's safe stop ends) once the sensors were plausible for
      // its recovery time; from there it is held where it stands.
      const k = Math.max(0, frames.findIndex((f) => !f.safe_stop));
      const held = frames.slice(k);
      return {
        restartAfter: frames[k].t - t0,
        drift: Math.max(...held.map((f) => Math.hypot(f.pose[0] - held[0].pose[0], f.pose[1] - held[0].pose[1]))),
        commands: frames.every((f) => f.command.every((v) => v === 0)),
        banner: window.operatorStatus().stopBanner, safeStop: frames[frames.length - 1].safe_stop,
      };
    }, beforeReset.t);
    // A reset starts nothing: no command reaches the station, and after the restart the tool
    // only settles, within 15 mm (a start of motion would be 0.1 m/s, 140 mm in this window):
    // the controller restarts at the measured lengths, which carry the scenario's 0.2 mm
    // sensor noise, and its restart transient moved the tool 5.5 to 8.5 mm in our runs (in the
    // noise-free nominal scenario, tests/session.rs, under 2 mm).
    console.log(`emergency stop reset: the arm restarted ${(afterReset.restartAfter * 1000).toFixed(0)} ms after, then stayed within ${mm(afterReset.drift)} mm (a reset starts nothing)`);
    assert.ok(afterReset.commands, 'a command reached the server around the reset');
    assert.ok(afterReset.drift < 0.015, `the arm moved ${afterReset.drift} m after the reset`);
    assert.ok(!afterReset.banner, 'the banner stayed after the reset');
    assert.ok(!afterReset.safeStop, 'the arm was not restarted 2 s after the reset');
    // Space latches it too, and it survives a switch of the controller (a rebuild).
    await page.keyboard.press('Space');
    await page.waitForFunction(() => window.operatorStatus().frame.emergency_stop, null, { timeout: 10000 });
    await page.selectOption('#estimator', 'kalman');
    await page.waitForFunction(() => window.operatorStatus().frame.settings.estimator === 'kalman', null, { timeout: 20000 });
    await waitSim(page, 0.5);
    f = await frameNow(page);
    assert.ok(f.emergency_stop && f.safe_stop && f.flow_references.every((q) => q === 0), 'a switch dropped the stop');
    await page.click('#estop-reset');
    await page.waitForFunction(() => !window.operatorStatus().frame.emergency_stop, null, { timeout: 10000 });
    // Escape latches it too.
    await page.keyboard.press('Escape');
    await page.waitForFunction(() => window.operatorStatus().frame.emergency_stop, null, { timeout: 10000 });
    await page.click('#estop-reset');
    await page.waitForFunction(() => !window.operatorStatus().frame.emergency_stop && !window.operatorStatus().stopBanner, null, { timeout: 10000 });
    await waitSim(page, 1.0);

    // A page without the token is refused with one line (on a page whose console is not
    // watched: the browser logs a refused load as an error).
    const outsider = await context.newPage();
    const refused = await outsider.goto(url.replace(/\?token=.*/, ''));
    assert.equal(refused.status(), 403);
    assert.match(await outsider.textContent('body'), /^refused: no token/);
    await outsider.close();

    // A second page with the token takes over (a frozen tablet must not lock the operator
    // out): the first is told and does not reconnect; the second drives.
    const second = await openStation(context, url);
    await page.waitForFunction(() => window.operatorStatus().takenOver, null, { timeout: 10000 });
    assert.match((await status(page)).message, /took over/);
    assert.equal(await page.textContent('#status'), 'taken over');
    await second.page.evaluate(() => window.operatorInput('test', { x: 0, z: 1, pitch: 0 }));
    await commandIs(second.page, [0, 0.1, 0]);
    await second.page.evaluate(() => window.operatorInput('test', null));
    await commandIs(second.page, [0, 0, 0]);
    await page.waitForTimeout(1500);
    assert.ok(!(await status(page)).connected, 'the page that was taken over reconnected');

    // The connection drops (the server goes): the page says it is neutral (checked before its
    // first reconnection, 1 s later, whose refusal the browser would log).
    server.child.kill('SIGTERM');
    await second.page.waitForFunction(() => /disconnected: neutral/.test(window.operatorStatus().status), null, { timeout: 900 });
    assert.match((await status(second.page)).message, /connection lost: the machine is neutral/);
    assert.deepEqual(errors, [], 'console errors on the first page');
    assert.deepEqual(second.errors, [], 'console errors on the second page');
    await second.page.close();
    await page.close();
  } catch (e) {
    console.log(`the station's log:\n${server.log()}`);
    throw e;
  } finally {
    if (browser) await browser.close();
    server.child.kill('SIGKILL');
    rmSync(recordDir, { recursive: true, force: true });
  }
});

test('phone: 390 px wide, no sideways scroll, sticks, arm view and stop by touch', { timeout: 240000 }, async () => {
  const recordDir = mkdtempSync(path.join(tmpdir(), 'operator-records-'));
  const server = startServer(recordDir);
  let browser;
  try {
    const url = await server.url;
    browser = await launch();
    const context = await browser.newContext({
      viewport: { width: 390, height: 844 }, deviceScaleFactor: 2, isMobile: true, hasTouch: true,
    });
    const { page, errors } = await openStation(context, url);
    await waitSim(page, 0.5);

    // Nothing wider than the screen: no sideways scroll, no element past the right edge, and
    // the header's title on one line.
    const layout = await page.evaluate(() => {
      const width = window.innerWidth;
      const wide = Array.from(document.querySelectorAll('body *'))
        .filter((e) => e.getClientRects().length && e.getBoundingClientRect().right > width + 0.5)
        .map((e) => `${e.tagName.toLowerCase()}#${e.id} right ${e.getBoundingClientRect().right.toFixed(0)}`);
      window.scrollTo(500, 0);
      const scrolledX = window.scrollX;
      window.scrollTo(0, 0);
      return {
        width, scrollWidth: document.documentElement.scrollWidth, scrolledX, wide,
        title: document.querySelector('header h1').getBoundingClientRect().height,
        arm: document.getElementById('arm').getBoundingClientRect().width,
        stop: document.getElementById('estop').getBoundingClientRect(),
      };
    });
    console.log(`phone: viewport ${layout.width} px, document ${layout.scrollWidth} px wide, sideways scroll ${layout.scrolledX} px, arm view ${layout.arm.toFixed(0)} px, stop button ${layout.stop.width.toFixed(0)} x ${layout.stop.height.toFixed(0)} px`);
    assert.equal(layout.width, 390);
    assert.ok(layout.scrollWidth <= layout.width, `the document is ${layout.scrollWidth} px wide`);
    assert.equal(layout.scrolledX, 0, 'the page scrolls sideways');
    assert.deepEqual(layout.wide, [], 'elements past the right edge');
    assert.ok(layout.title < 30, `the title wraps (${layout.title} px high)`);
    assert.ok(layout.arm > 340, `the arm view is only ${layout.arm} px wide`);
    assert.ok(layout.stop.width >= 100 && layout.stop.height >= 48, 'the stop button is small');

    // Both sticks by touch at once, through the browser's own touch events (CDP): the left
    // finger pushes right, the right finger pushes left (pitch up); both let go: neutral.
    const cdp = await context.newCDPSession(page);
    await page.locator('.sticks').scrollIntoViewIfNeeded();
    const centre = async (id) => {
      const b = await page.locator(id).boundingBox();
      return { x: b.x + b.width / 2, y: b.y + b.height / 2 };
    };
    const l = await centre('#stick-left');
    const r = await centre('#stick-right');
    const touch = (type, points) => cdp.send('Input.dispatchTouchEvent', { type, touchPoints: points });
    await touch('touchStart', [{ x: l.x, y: l.y, id: 1 }]);
    await touch('touchStart', [{ x: l.x, y: l.y, id: 1 }, { x: r.x, y: r.y, id: 2 }]);
    for (let k = 1; k <= 4; k++) {
      await touch('touchMove', [{ x: l.x + 15 * k, y: l.y, id: 1 }, { x: r.x - 15 * k, y: r.y, id: 2 }]);
    }
    await commandIs(page, [0.1, 0, 0.1]);
    const touchStart = await frameNow(page);
    await waitSim(page, 1.5);
    await touch('touchEnd', []);
    await commandIs(page, [0, 0, 0]);
    await waitSim(page, 1.0);
    const touched = await displacement(page, touchStart.t);
    console.log(`touch, right + pitch: moved (${mm(touched.moved[0])}, ${mm(touched.moved[1])}) mm, commanded (${mm(touched.commanded[0])}, ${mm(touched.commanded[1])}) mm, pitch ${touched.commanded[2].toFixed(3)} rad`);
    assert.ok(touched.commanded[0] > 0.12, `touch commanded only ${touched.commanded[0]} m`);
    assert.ok(Math.abs(touched.moved[0] - touched.commanded[0]) < tolerance(touched.commanded[0]), `x moved ${touched.moved[0]} m for ${touched.commanded[0]} m`);
    assert.ok(touched.commanded[2] > 0.1, 'the right stick gave no pitch');

    // The arm view by touch: a tap zooms on the tool, another shows the whole workspace.
    await page.locator('#arm').scrollIntoViewIfNeeded();
    const arm = await page.locator('#arm').boundingBox();
    const tap = () => page.touchscreen.tap(arm.x + arm.width / 2, arm.y + arm.height / 2);
    await tap();
    await page.waitForFunction(() => window.operatorStatus().zoom, null, { timeout: 5000 });
    await waitSim(page, 0.2);
    mkdirSync(shots, { recursive: true });
    await page.screenshot({ path: path.join(shots, 'operator-phone-zoomed.png') });
    await tap();
    await page.waitForFunction(() => !window.operatorStatus().zoom, null, { timeout: 5000 });

    // The stop by touch, and its reset.
    await page.locator('#estop').tap();
    await page.waitForFunction(() => window.operatorStatus().frame.emergency_stop, null, { timeout: 10000 });
    assert.ok((await status(page)).stopBanner);
    await page.waitForFunction(() => window.operatorStatus().frame.safe_stop, null, { timeout: 10000 });
    await page.screenshot({ path: path.join(shots, 'operator-phone-stop.png') });
    await page.locator('#estop-reset').tap();
    await page.waitForFunction(() => !window.operatorStatus().frame.emergency_stop, null, { timeout: 10000 });
    await waitSim(page, 1.0);

    await page.evaluate(() => window.scrollTo(0, 0));
    await page.screenshot({ path: path.join(shots, 'operator-phone.png'), fullPage: true });
    console.log(`screenshots: ${path.join(shots, 'operator-phone.png')} (whole page), operator-phone-zoomed.png, operator-phone-stop.png`);
    assert.deepEqual(errors, [], 'console errors on the phone');
    await page.close();
  } catch (e) {
    console.log(`the station's log:\n${server.log()}`);
    throw e;
  } finally {
    if (browser) await browser.close();
    server.child.kill('SIGKILL');
    rmSync(recordDir, { recursive: true, force: true });
  }
});
