// End-to-end test of the operator station in a real headless browser (Debian's chromium driven
// by playwright-core; Playwright's own browser is never downloaded). Run by
// `cargo xtask test --stage browser`, which passes the release xtask binary as OPERATOR_XTASK.
//
// It starts `xtask operator --port 0`, reads the printed address, opens the page, drives the tool
// right and then up through the page's one input function (window.operatorInput), and checks
// each move against the integral of the command the server reports it held; checks that
// releasing holds the arm, that a fault button produces a supervisor event on the page, that a
// second page is refused, that the keyboard and the on-screen stick drive through the same
// function, that the controller in use is shown and a live switch to the unified MPC drives (and
// refuses the CLIK switch), and that a dropped connection is shown as neutral; saves a screenshot.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { mkdtempSync, mkdirSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import path from 'node:path';
import { chromium } from 'playwright-core';

const xtask = process.env.OPERATOR_XTASK;
const root = process.env.OPERATOR_ROOT || path.resolve(import.meta.dirname, '..', '..', '..');
const screenshot = process.env.OPERATOR_SCREENSHOT || path.join(root, 'target', 'browser-test', 'operator.png');
const MOVE_S = 3.0;
// Stated error of a move: 10 mm plus 10 % of the commanded displacement (the tool lags its
// reference by the valve time constant and the controller's tracking error, a few mm).
const tolerance = (commanded) => 0.010 + 0.10 * Math.abs(commanded);

function startServer(recordDir) {
  assert.ok(xtask, 'OPERATOR_XTASK must name the xtask binary');
  const child = spawn(xtask, ['operator', '--port', '0', '--record-dir', recordDir], {
    cwd: root, stdio: ['ignore', 'pipe', 'pipe'],
  });
  let log = '';
  child.stderr.on('data', (d) => { log += d; });
  const address = new Promise((resolve, reject) => {
    let out = '';
    const timer = setTimeout(() => reject(new Error(`no address printed in 60 s; log: ${log}`)), 60000);
    child.stdout.on('data', (d) => {
      out += d;
      const m = out.match(/operator station: (http:\/\/127\.0\.0\.1:\d+\/)/);
      if (m) { clearTimeout(timer); resolve(m[1]); }
    });
    child.on('exit', (code) => { clearTimeout(timer); reject(new Error(`server exited with ${code}: ${log}`)); });
  });
  return { child, address, log: () => log };
}

const status = (page) => page.evaluate(() => window.operatorStatus());
const simTime = async (page) => (await status(page)).frame.t;
async function waitSim(page, seconds) {
  const t0 = await simTime(page);
  await page.waitForFunction((t) => window.operatorStatus().frame.t >= t, t0 + seconds, { timeout: 60000 + seconds * 4000 });
}

// Drives one input for MOVE_S of simulated time, releases, lets the arm settle; returns the
// tool's displacement and the commanded one (the integral of the command the frames report).
async function move(page, input) {
  const before = (await status(page)).frame;
  await page.evaluate((v) => window.operatorInput('test', v), input);
  await waitSim(page, MOVE_S);
  await page.evaluate(() => window.operatorInput('test', null));
  await waitSim(page, 1.0);
  return page.evaluate((t0) => {
    const s = window.operatorStatus();
    const h = s.hello.control_interval_s;
    const frames = window.operatorHistory().filter((f) => f.t >= t0);
    const commanded = [0, 1].map((j) => frames.reduce((a, f) => a + f.command[j] * h, 0));
    const last = s.frame;
    return { moved: [last.pose[0] - frames[0].pose[0], last.pose[1] - frames[0].pose[1]], commanded, error_m: last.error_m };
  }, before.t);
}

test('the operator station drives, holds, shows faults, refuses a second page', { timeout: 240000 }, async () => {
  const recordDir = mkdtempSync(path.join(tmpdir(), 'operator-records-'));
  const profile = mkdtempSync(path.join(tmpdir(), 'operator-chromium-'));
  const server = startServer(recordDir);
  let context;
  try {
    const url = await server.address;
    context = await chromium.launchPersistentContext(profile, {
      executablePath: '/usr/bin/chromium',
      headless: true,
      viewport: { width: 1240, height: 860 },
      args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
        '--disable-background-networking', '--disable-component-update', '--disable-sync'],
    });
    const page = context.pages()[0] || await context.newPage();
    const pageErrors = [];
    page.on('pageerror', (e) => pageErrors.push(String(e)));
    await page.goto(url);
    await page.waitForFunction(() => window.operatorStatus && window.operatorStatus().connected && window.operatorStatus().frame, null, { timeout: 60000 });
    await waitSim(page, 0.5);

    const right = await move(page, { x: 1, z: 0, pitch: 0 });
    console.log(`right: moved (${(right.moved[0] * 1000).toFixed(1)}, ${(right.moved[1] * 1000).toFixed(1)}) mm, commanded (${(right.commanded[0] * 1000).toFixed(1)}, ${(right.commanded[1] * 1000).toFixed(1)}) mm`);
    assert.ok(right.commanded[0] > 0.2, `the right move commanded only ${right.commanded[0]} m`);
    assert.ok(Math.abs(right.moved[0] - right.commanded[0]) < tolerance(right.commanded[0]), `x moved ${right.moved[0]} m for ${right.commanded[0]} m commanded`);
    assert.ok(Math.abs(right.moved[1]) < tolerance(0), `z moved ${right.moved[1]} m on a move right`);

    const up = await move(page, { x: 0, z: 1, pitch: 0 });
    console.log(`up: moved (${(up.moved[0] * 1000).toFixed(1)}, ${(up.moved[1] * 1000).toFixed(1)}) mm, commanded (${(up.commanded[0] * 1000).toFixed(1)}, ${(up.commanded[1] * 1000).toFixed(1)}) mm`);
    assert.ok(up.commanded[1] > 0.2, `the up move commanded only ${up.commanded[1]} m`);
    assert.ok(Math.abs(up.moved[1] - up.commanded[1]) < tolerance(up.commanded[1]), `z moved ${up.moved[1]} m for ${up.commanded[1]} m commanded`);
    assert.ok(Math.abs(up.moved[0]) < tolerance(0), `x moved ${up.moved[0]} m on a move up`);

    // Released: neutral, the controller holds the arm. After 2 s more to settle (the valves lag
    // the command by their time constant), over 2 s the reference stays put (within 0.1 mm) and
    // the tool stays within 6 mm of it in every interval: under the scenario's sensor noise
    // (0.2 mm, 0.5 bar) a held tool wanders a few mm about its reference (up to 3.6 mm in
    // operator-station's own run of the same moves), it does not run away.
    await waitSim(page, 2.0);
    const held0 = (await status(page)).frame;
    assert.deepEqual(held0.command, [0, 0, 0]);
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
    console.log(`held: over ${hold.span.toFixed(2)} s the tool stayed within ${(hold.maxError * 1000).toFixed(2)} mm of the reference (moved ${(hold.drift * 1000).toFixed(2)} mm end to end), the reference moved ${(hold.refMoved * 1000).toFixed(3)} mm`);
    assert.ok(hold.commands, 'a command other than neutral reached the server while released');
    assert.ok(hold.refMoved < 0.0001, `the reference moved ${hold.refMoved} m while released`);
    assert.ok(hold.maxError < 0.006, `the released tool got ${hold.maxError} m from its reference`);

    // The keyboard reaches the server through the same function: D held is full right, let go
    // is neutral again.
    await page.keyboard.down('KeyD');
    await page.waitForFunction(() => window.operatorStatus().frame.command[0] > 0, null, { timeout: 10000 });
    assert.deepEqual((await status(page)).frame.command, [0.1, 0, 0]);
    await page.keyboard.up('KeyD');
    await page.waitForFunction(() => window.operatorStatus().frame.command[0] === 0, null, { timeout: 10000 });
    await waitSim(page, 1.0);

    // The left on-screen stick with the pointer: pushed fully up is full speed up, let go is
    // neutral.
    const box = await page.locator('#stick-left').boundingBox();
    await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
    await page.mouse.down();
    await page.mouse.move(box.x + box.width / 2, box.y - 20, { steps: 4 });
    await page.waitForFunction(() => window.operatorStatus().frame.command[1] > 0, null, { timeout: 10000 });
    const stickCommand = (await status(page)).frame.command;
    assert.ok(Math.abs(stickCommand[0]) < 1e-9 && Math.abs(stickCommand[1] - 0.1) < 1e-9, `stick up gave ${stickCommand}`);
    await page.mouse.up();
    await page.waitForFunction(() => window.operatorStatus().frame.command.every((v) => v === 0), null, { timeout: 10000 });
    await waitSim(page, 1.0);

    // A fault button, clicked as a person would: the supervisor's event appears on the page.
    const eventsBefore = (await status(page)).events.length;
    await page.click('#fault-sensor_noise');
    await page.waitForFunction((n) => Array.from(document.querySelectorAll('#events li')).length > n
      && /SensorNoisy/.test(document.getElementById('events').textContent), eventsBefore, { timeout: 20000 });
    const events = (await status(page)).events;
    console.log(`supervisor events on the page: ${events.slice(eventsBefore).join(' | ')}`);
    await waitSim(page, 0.5);
    mkdirSync(path.dirname(screenshot), { recursive: true });
    await page.screenshot({ path: screenshot });
    console.log(`screenshot: ${screenshot}`);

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
    console.log(`unified, left: moved (${(left.moved[0] * 1000).toFixed(1)}, ${(left.moved[1] * 1000).toFixed(1)}) mm, commanded (${(left.commanded[0] * 1000).toFixed(1)}, ${(left.commanded[1] * 1000).toFixed(1)}) mm`);
    assert.ok(left.commanded[0] < -0.2, `the left move commanded only ${left.commanded[0]} m`);
    assert.ok(Math.abs(left.moved[0] - left.commanded[0]) < tolerance(left.commanded[0]), `x moved ${left.moved[0]} m for ${left.commanded[0]} m commanded`);
    assert.ok(Math.abs(left.moved[1]) < tolerance(0), `z moved ${left.moved[1]} m on a move left`);
    await page.evaluate(() => window.operatorSend({ type: 'clik', enabled: false }));
    await page.waitForFunction(() => /switch to the cascade first/.test(window.operatorStatus().message), null, { timeout: 10000 });
    await page.selectOption('#controller', 'cascade');
    await page.waitForFunction(() => window.operatorStatus().frame.settings.controller === 'cascade', null, { timeout: 20000 });
    assert.ok(!(await page.isDisabled('#clik')), 'the CLIK switch stays disabled under the cascade');
    assert.match(await page.textContent('#controller-name'), /cascade/);

    // A bad message gets a clear line on the page, and the server goes on.
    await page.evaluate(() => window.operatorSend({ type: 'input', x: NaN, z: 0, pitch: 0 }));
    await page.waitForFunction(() => /bad message: field `x`/.test(window.operatorStatus().message), null, { timeout: 10000 });
    const t1 = await simTime(page);
    await waitSim(page, 0.2);
    assert.ok((await simTime(page)) > t1, 'the simulation stopped after a bad message');

    // A second page is refused with a clear message.
    const second = await context.newPage();
    await second.goto(url);
    await second.waitForFunction(() => window.operatorStatus && window.operatorStatus().refused, null, { timeout: 20000 });
    assert.match((await status(second)).message, /one session at a time/);
    await second.close();

    // The connection drops (the server goes): the page says it is neutral.
    server.child.kill('SIGTERM');
    await page.waitForFunction(() => /disconnected: neutral/.test(window.operatorStatus().status), null, { timeout: 20000 });
    assert.match((await status(page)).message, /connection lost: the machine is neutral/);
    assert.deepEqual(pageErrors, []);
  } finally {
    if (context) await context.close();
    server.child.kill('SIGKILL');
    rmSync(profile, { recursive: true, force: true });
    rmSync(recordDir, { recursive: true, force: true });
  }
});
