// Drives the operator console in headless Chromium with real mouse and keyboard events, for
// tests/console.rs. Usage: node drive.mjs <console url>; HOLOPLAN_CONSOLE_TOOLS names the folder
// playwright-core is installed in, HOLOPLAN_CHROMIUM the browser.
//
// It talks to the Rust test over stdio, one JSON object a line: it prints {"step": ...} as it
// goes (with what the test checks on the server), and waits for a line on stdin where the test
// must act first ("ready" waits until the test watches the session's selection events).
// Any failure prints {"step": "failed", "error": ...} and exits 1.
import { createRequire } from 'node:module';
import { inflateSync } from 'node:zlib';
import { createInterface } from 'node:readline';

const require = createRequire(`${process.env.HOLOPLAN_CONSOLE_TOOLS}/`);
const { chromium } = require('playwright-core');

const url = process.argv[2];
const lines = createInterface({ input: process.stdin })[Symbol.asyncIterator]();
const say = (step, fields = {}) => console.log(JSON.stringify({ step, ...fields }));
const waitForTest = async () => (await lines.next()).value;

// ---- a PNG decoder, enough for Chromium's screenshots (8-bit RGB or RGBA, not interlaced) ----
function decodePng(buffer) {
  let offset = 8;
  let width = 0;
  let height = 0;
  let channels = 0;
  const idat = [];
  while (offset < buffer.length) {
    const length = buffer.readUInt32BE(offset);
    const type = buffer.toString('ascii', offset + 4, offset + 8);
    const data = buffer.subarray(offset + 8, offset + 8 + length);
    if (type === 'IHDR') {
      width = data.readUInt32BE(0);
      height = data.readUInt32BE(4);
      if (data[8] !== 8 || data[12] !== 0) throw new Error('only 8-bit, non-interlaced PNGs');
      channels = { 2: 3, 6: 4 }[data[9]];
      if (!channels) throw new Error(`PNG colour type ${data[9]}`);
    } else if (type === 'IDAT') {
      idat.push(data);
    }
    offset += 12 + length;
  }
  const raw = inflateSync(Buffer.concat(idat));
  const stride = width * channels;
  const pixels = Buffer.alloc(height * stride);
  for (let y = 0; y < height; y += 1) {
    const filter = raw[y * (stride + 1)];
    for (let x = 0; x < stride; x += 1) {
      const value = raw[y * (stride + 1) + 1 + x];
      const a = x >= channels ? pixels[y * stride + x - channels] : 0;
      const b = y > 0 ? pixels[(y - 1) * stride + x] : 0;
      const c = x >= channels && y > 0 ? pixels[(y - 1) * stride + x - channels] : 0;
      let predicted = 0;
      if (filter === 1) predicted = a;
      else if (filter === 2) predicted = b;
      else if (filter === 3) predicted = (a + b) >> 1;
      else if (filter === 4) {
        const p = a + b - c;
        const pa = Math.abs(p - a);
        const pb = Math.abs(p - b);
        const pc = Math.abs(p - c);
        predicted = pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
      }
      pixels[y * stride + x] = (value + predicted) & 0xff;
    }
  }
  return {
    width,
    height,
    at: (x, y) => {
      const i = Math.round(y) * stride + Math.round(x) * channels;
      return [pixels[i], pixels[i + 1], pixels[i + 2]];
    },
  };
}

const hex = (colour) => [1, 3, 5].map((i) => parseInt(colour.slice(i, i + 2), 16));
const near = (a, b, tolerance) => a.every((v, i) => Math.abs(v - b[i]) <= tolerance);

// With an operator token on the server: the page asks for it, a robot call without it is
// refused UNAUTHENTICATED (and the page asks again), and with it the call goes through.
async function tokenFlow(page, token) {
  await page.goto(url);
  await page.waitForSelector('body[data-ready="true"]', { timeout: 60000 });
  await page.waitForSelector('#token-dialog[open]', { timeout: 5000 });
  const asked = await page.textContent('#token-why');
  await page.click('#token-save'); // dismissed empty
  await page.click('#clear-faults');
  await page.waitForSelector('#error:not([hidden])', { timeout: 10000 });
  const refused = await page.textContent('#error-code');
  await page.waitForSelector('#token-dialog[open]', { timeout: 5000 });
  await page.fill('#token-input', token);
  await page.click('#token-save');
  await page.click('#clear-faults');
  await page.waitForFunction(() => [...document.querySelectorAll('#log li')].some((li) => li.textContent.endsWith('faults cleared')), null, { timeout: 10000 });
  say('token', { asked, refused });
}

async function main() {
  const browser = await chromium.launch({
    executablePath: process.env.HOLOPLAN_CHROMIUM || '/usr/bin/chromium',
    headless: true,
    args: [
      '--no-sandbox', '--disable-gpu', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
      '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync',
    ],
  });
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 }, deviceScaleFactor: 1 });
  const problems = [];
  page.on('pageerror', (error) => problems.push(`page error: ${error.message}`));
  page.on('console', (message) => { if (message.type() === 'error') problems.push(`console error: ${message.text()}`); });
  try {
    if (process.argv[3] === 'token') {
      await tokenFlow(page, process.argv[4]);
      if (problems.length) throw new Error(problems.join('\n'));
      say('done');
      return;
    }
    await page.goto(url);
    await page.waitForSelector('body[data-ready="true"]', { timeout: 60000 });
    const sessionId = (await page.textContent('#session-id')).trim();
    say('ready', { session_id: sessionId });
    await waitForTest();

    // A bad input: the service's error names the field, and the page shows it and marks it.
    const goalX = await page.inputValue('#goal-position_m-x');
    await page.fill('#goal-position_m-x', '');
    await page.click('#plan');
    await page.waitForSelector('#error:not([hidden])', { timeout: 30000 });
    const error = {
      code: await page.textContent('#error-code'),
      field: await page.textContent('#error-field'),
      rule: await page.textContent('#error-rule'),
      marked: await page.$eval('#goal-position_m-x', (input) => input.classList.contains('invalid')),
    };
    say('invalid', error);
    await page.fill('#goal-position_m-x', goalX);

    // Plan with the form's defaults: start at the arm's tool pose, the example scene.
    const origin = Object.fromEntries(await page.$$eval('#start-pose input', (inputs) => inputs.map((i) => [i.id.replace(/^start-/, ''), i.value])));
    await page.click('#plan');
    await page.waitForFunction(() => !document.querySelector('#plan').disabled
      && document.querySelectorAll('#candidate-rows tr').length > 0, null, { timeout: 120000 });
    const rows = await page.$$eval('#candidate-rows tr', (trs) => trs.map((tr) => ({
      id: tr.dataset.candidateId,
      status: tr.children[2].textContent,
      colour: tr.querySelector('.swatch').dataset.colour,
    })));
    const ok = rows.filter((r) => r.status === 'OK');
    if (ok.length < 2) throw new Error(`the plan needs two OK candidates to tell a drag apart: ${JSON.stringify(rows)}`);
    // The last OK candidate: a selection of it cannot be a default.
    const target = ok[ok.length - 1];
    say('planned', { candidates: rows, target: target.id });
    await page.waitForTimeout(300); // a few rendered frames

    // The screenshot shows the target's colour where its holograms are projected.
    const holograms = [];
    for (let k = 0; k < 12; k += 1) {
      const at = await page.evaluate(([id, i]) => window.holoplanConsole.project(id, i), [target.id, k]);
      if (at) holograms.push(at);
    }
    const shot = decodePng(await page.screenshot());
    const want = hex(target.colour);
    const seen = holograms.map((p) => ({ ...p, rgb: shot.at(p.x, p.y) }));
    const hit = seen.find((p) => near(p.rgb, want, 10));
    if (!hit) throw new Error(`no hologram of ${target.id} shows its colour ${target.colour}: ${JSON.stringify(seen)}`);
    // Not a blank or uniform image: the background is another colour.
    const background = shot.at(shot.width - 5, shot.height - 5);
    if (near(background, want, 40)) throw new Error(`the background ${background} looks like ${target.colour}`);
    say('pixel', { candidate_id: target.id, x: hit.x, y: hit.y, rgb: hit.rgb, colour: target.colour });

    // Drag that hologram with the mouse; the service's motion rule selects it.
    await page.mouse.move(hit.x, hit.y);
    await page.mouse.down();
    for (let k = 1; k <= 20; k += 1) {
      await page.mouse.move(hit.x + 6 * k, hit.y - 3 * k);
      await page.waitForTimeout(20);
    }
    await page.mouse.up();
    await page.waitForFunction((id) => document.querySelector('#selection').dataset.candidateId === id, target.id, { timeout: 10000 });
    say('dragged', { candidate_id: target.id });
    await waitForTest();

    // Solve, preview, confirm, execute to DONE.
    await page.click('#solve');
    await page.waitForFunction(() => /^(valid|NOT valid)/.test(document.querySelector('#solve-result').textContent), null, { timeout: 30000 });
    const solved = await page.textContent('#solve-result');
    if (!solved.startsWith('valid')) throw new Error(`the selected candidate did not solve: ${solved}`);
    await page.click('#execute');
    await page.click('#confirm');
    await page.waitForFunction(() => ['DONE', 'ABORTED'].includes(document.querySelector('#execution-status').dataset.status)
      || /^[A-Z_]+: /.test(document.querySelector('#execution-status').textContent), null, { timeout: 120000 });
    const done = await page.textContent('#execution-status');
    if (!done.startsWith('DONE')) throw new Error(`the execution ended ${done}`);
    say('executed', { status: done });

    // Back to where it started, and Space stops it on the way: the start from the arm, the
    // goal typed in (the first plan's start), a candidate clicked in the list.
    await page.click('#start-from-arm');
    for (const [field, value] of Object.entries(origin)) await page.fill(`#goal-${field}`, value);
    await page.click('#plan');
    await page.waitForFunction(() => !document.querySelector('#plan').disabled
      && document.querySelectorAll('#candidate-rows tr.ok').length > 0, null, { timeout: 120000 });
    await page.click('#candidate-rows tr.ok');
    await page.waitForFunction(() => document.querySelector('#selection').dataset.candidateId
      === document.querySelector('#candidate-rows tr.ok').dataset.candidateId, null, { timeout: 10000 });
    await page.click('#solve');
    await page.waitForFunction(() => document.querySelector('#solve-result').textContent.startsWith('valid'), null, { timeout: 30000 });
    await page.click('#execute');
    await page.click('#confirm');
    await page.waitForFunction(() => Number(document.querySelector('#progress').value) >= 0.15, null, { timeout: 30000 });
    const streams = await page.textContent('#streams');
    await page.keyboard.press('Space');
    await page.waitForFunction(() => {
      const status = document.querySelector('#execution-status');
      return status.dataset.status && !['STARTED', 'MOVING', 'STEP_DONE'].includes(status.dataset.status);
    }, null, { timeout: 10000 });
    const stopped = await page.textContent('#execution-status');
    const fraction = Number(await page.$eval('#progress', (p) => p.value));
    if (stopped.startsWith('DONE') || fraction >= 0.99) throw new Error(`Space did not interrupt the run: ${stopped}`);
    const stopLog = await page.$$eval('#log li.stop', (items) => items.map((i) => i.textContent));
    say('stopped', { status: stopped, fraction, streams, stop_log: stopLog });

    if (problems.length) throw new Error(problems.join('\n'));
    say('done');
  } catch (error) {
    const shot = await page.screenshot({ path: `${process.env.HOLOPLAN_CONSOLE_TOOLS}/failure.png` }).catch(() => null);
    say('failed', { error: String(error?.stack ?? error), problems, screenshot: shot ? `${process.env.HOLOPLAN_CONSOLE_TOOLS}/failure.png` : null });
    process.exitCode = 1;
  } finally {
    await browser.close();
    // stdin's reader would keep the process alive.
    process.exit(process.exitCode ?? 0);
  }
}

main();
