// The holoplan operator console: one session per page, driven over gRPC-Web.
//
// Flow: the page opens a session, draws the arm from GetRobotModel at the joints WatchRobot
// streams, sends the scene, plans (StreamCandidates), lets the operator select a candidate by
// clicking or dragging its holograms, solves and previews it, and executes it after a second,
// explicit confirmation, with the heartbeat the service requires of gRPC-Web clients.
// Stop (the button, Escape, or Space) is sent on the client's stop lane whatever else runs.
import { loadSchema } from './schema.js';
import { Client, GrpcError } from './grpc_web.js';
import { View, statusColour } from './view3d.js';
import { HologramDrag } from './drag.js';

const $ = (id) => document.getElementById(id);

const EXAMPLE_SCENE = {
  obstacles: [
    {
      id: 'camera_post',
      pose: { position_m: { x: 0.6, y: -0.17, z: 0.25 }, orientation: { w: 1, x: 0, y: 0, z: 0 } },
      cylinder: { radius_m: 0.03, half_height_m: 0.25 },
    },
  ],
  protection_zones: [
    {
      id: 'operator_side',
      pose: { position_m: { x: -0.45, y: 0.0, z: 0.5 }, orientation: { w: 1, x: 0, y: 0, z: 0 } },
      box: { half_extents: { x: 0.05, y: 0.6, z: 0.5 } },
    },
  ],
  margin_m: 0.01,
};
// The Gen3's home tool orientation (w, x, y, z): tool horizontal, pointing along base x.
const HOME_ORIENTATION = { w: 0.5, x: 0.5, y: 0.5, z: 0.5 };
const POSE_FIELDS = [
  ['position_m', 'x'], ['position_m', 'y'], ['position_m', 'z'],
  ['orientation', 'w'], ['orientation', 'x'], ['orientation', 'y'], ['orientation', 'z'],
];

const state = {
  info: null,
  token: sessionStorage.getItem('holoplan-operator-token'),
  session: null,
  robot: null,
  plan: null, // { plan_id, total, candidates: Map id -> candidate, colours: Map id -> colour }
  selectedId: null,
  trajectory: null,
  executing: false,
  planning: false,
};
let client = null;
let view = null;

// ---- messages to the operator -------------------------------------------------------------

function log(text, kind = 'info') {
  const item = document.createElement('li');
  item.className = kind;
  item.textContent = `${new Date().toLocaleTimeString()}  ${text}`;
  const list = $('log');
  list.prepend(item);
  while (list.children.length > 80) list.lastChild.remove();
}

function clearError() {
  $('error').hidden = true;
  for (const input of document.querySelectorAll('.invalid')) input.classList.remove('invalid');
}

function showError(error, doing) {
  const box = $('error');
  box.hidden = false;
  if (error instanceof GrpcError) {
    $('error-code').textContent = `${error.method}: ${error.codeName}`;
    $('error-field').textContent = error.field ?? '';
    $('error-field').hidden = !error.field;
    $('error-rule').textContent = error.rule;
    if (error.field) markField(error.field);
    if (error.codeName === 'UNAUTHENTICATED') askToken(error.rule);
  } else {
    $('error-code').textContent = doing ?? 'error';
    $('error-field').hidden = true;
    $('error-rule').textContent = String(error?.message ?? error);
  }
  log(`${doing ? `${doing}: ` : ''}${error?.message ?? error}`, 'error');
}

// Marks the input a field path names, or the nearest one above it (`goal.position_m.x`,
// `scene.obstacles[0]...` -> the scene editor).
function markField(field) {
  const inputs = [...document.querySelectorAll('[data-field]')];
  const match = inputs
    .filter((i) => field === i.dataset.field || field.startsWith(`${i.dataset.field}.`) || field.startsWith(`${i.dataset.field}[`))
    .sort((a, b) => b.dataset.field.length - a.dataset.field.length)[0];
  if (match) match.classList.add('invalid');
}

function askToken(why) {
  $('token-why').textContent = why ?? 'This server moves the arm only for the operator.';
  $('token-input').value = state.token ?? '';
  // Not modal: a modal dialog would make the Stop button inert.
  if (!$('token-dialog').open) $('token-dialog').show();
}

// ---- calls --------------------------------------------------------------------------------

function sessionId() {
  return state.session?.session_id ?? '';
}

async function call(name, request, options) {
  clearError();
  try {
    return await client.unary(name, request, options);
  } catch (error) {
    showError(error);
    throw error;
  }
}

// A stream that is reopened (after `retryMs`) whenever it ends, as long as the page lives.
function keepStreaming(name, request, onMessage, retryMs = 1000) {
  const run = async () => {
    for (;;) {
      try {
        await client.stream(name, request(), onMessage);
      } catch (error) {
        log(`${name} ended: ${error.message}`, 'warn');
        // The session is gone (closed, or idle too long): retrying cannot help.
        if (error.codeName === 'NOT_FOUND') {
          showError(error, `${name}: the session is gone; reload the page for a new one`);
          return;
        }
      }
      await new Promise((resolve) => setTimeout(resolve, retryMs));
    }
  };
  run();
}

async function stop(source) {
  const started = performance.now();
  try {
    const answer = await client.unary('Stop', { session_id: sessionId() }, { lane: 'stop', timeoutMs: 2000 });
    const ms = (performance.now() - started).toFixed(0);
    // The browser's own timing of the request (from its start to the answer's last byte), apart
    // from the time the page took to see the answer.
    const entry = performance.getEntriesByType('resource').filter((e) => e.name.endsWith('/Stop')).pop();
    const wire = entry ? ` (on the wire ${(entry.responseEnd - entry.startTime).toFixed(0)} ms)` : '';
    log(`Stop (${source}) answered in ${ms} ms${wire}: ${answer.was_moving ? 'the arm was moving and is stopping' : 'the arm was not moving'}`, 'stop');
  } catch (error) {
    showError(error, 'Stop');
  }
}

// ---- robot --------------------------------------------------------------------------------

function onRobotState(robot) {
  state.robot = robot;
  view.setJoints(robot.joints?.positions_rad ?? []);
  const parts = [robot.connection.replace('CONNECTION_STATE_', '').toLowerCase()];
  if (robot.executing) parts.push('executing');
  if (robot.faulted) parts.push(`FAULT: ${robot.fault}`);
  parts.push(`gripper ${robot.gripper_position.toFixed(2)}`);
  $('robot-status').textContent = `${robot.robot || 'robot'}: ${parts.join(' · ')}`;
  $('robot-status').classList.toggle('fault', robot.faulted);
  $('robot-status').classList.toggle('moving', robot.executing);
}

// ---- pose inputs --------------------------------------------------------------------------

function buildPoseInputs(prefix) {
  const row = $(`${prefix}-pose`);
  for (const [part, axis] of POSE_FIELDS) {
    const label = document.createElement('label');
    label.textContent = part === 'orientation' ? `q${axis}` : axis;
    const input = document.createElement('input');
    input.type = 'number';
    input.step = part === 'orientation' ? '0.01' : '0.005';
    input.id = `${prefix}-${part}-${axis}`;
    input.dataset.field = `${prefix}.${part}.${axis}`;
    label.append(input);
    row.append(label);
  }
}

function setPose(prefix, pose) {
  for (const [part, axis] of POSE_FIELDS) $(`${prefix}-${part}-${axis}`).value = Number(pose[part][axis]).toFixed(4);
}

function readPose(prefix) {
  const pose = { position_m: {}, orientation: {}, frame: 'BASE' };
  for (const [part, axis] of POSE_FIELDS) {
    const text = $(`${prefix}-${part}-${axis}`).value;
    // An empty box is sent as NaN, so the service names the field rather than taking 0.
    pose[part][axis] = text === '' ? Number.NaN : Number(text);
  }
  return pose;
}

function toolPose() {
  const pose = state.robot?.tool_pose;
  if (!pose?.position_m) return null;
  return pose;
}

// ---- scene --------------------------------------------------------------------------------

async function applyScene() {
  let scene;
  try {
    scene = JSON.parse($('scene-json').value);
  } catch (error) {
    $('scene-json').classList.add('invalid');
    showError(new Error(`the scene is not JSON: ${error.message}`), 'scene');
    return;
  }
  const answer = await call('UpdateScene', { session_id: sessionId(), scene });
  view.setScene(scene);
  log(`scene v${answer.scene_version}: ${answer.obstacle_count} obstacles, ${answer.protection_zone_count} protection zones`);
}

// ---- planning -----------------------------------------------------------------------------

function resetPlan() {
  state.plan = null;
  state.selectedId = null;
  state.trajectory = null;
  $('candidate-rows').replaceChildren();
  $('selection').textContent = 'nothing selected';
  view.setCandidates([], new Map());
  view.setPreview(null);
  updateButtons();
}

async function plan() {
  if (state.planning) return;
  resetPlan();
  const request = {
    session_id: sessionId(),
    start: readPose('start'),
    goal: readPose('goal'),
    candidates: Number($('candidate-count').value) || 0,
    output_frame: 'BASE',
  };
  const iterations = $('iterations').value;
  if (iterations !== '') request.iterations = Number(iterations);
  state.planning = true;
  updateButtons();
  clearError();
  $('plan-status').textContent = 'planning…';
  const started = performance.now();
  let okCount = 0;
  try {
    await client.stream('StreamCandidates', request, (message) => {
      if (!state.plan) state.plan = { plan_id: message.plan_id, total: message.total, candidates: new Map(), colours: new Map() };
      const candidate = message.candidate;
      const colour = statusColour(candidate.status, okCount);
      if (candidate.status === 'OK') okCount += 1;
      state.plan.candidates.set(candidate.candidate_id, candidate);
      state.plan.colours.set(candidate.candidate_id, colour);
      view.addCandidate(candidate, colour);
      view.highlight();
      addCandidateRow(candidate, colour);
      $('plan-status').textContent = `${state.plan.candidates.size} of ${message.total} candidates`;
    });
    view.frameCandidates();
    const ms = (performance.now() - started).toFixed(0);
    const found = [...(state.plan?.candidates.values() ?? [])].filter((c) => c.status === 'OK').length;
    $('plan-status').textContent = `${found} of ${state.plan?.total ?? 0} candidates OK (${ms} ms)`;
    log(`plan ${state.plan?.plan_id}: ${found} OK of ${state.plan?.total ?? 0}`);
  } catch (error) {
    $('plan-status').textContent = 'planning failed';
    showError(error);
  } finally {
    state.planning = false;
    updateButtons();
  }
}

function addCandidateRow(candidate, colour) {
  const row = document.createElement('tr');
  row.dataset.candidateId = candidate.candidate_id;
  const swatch = document.createElement('span');
  swatch.className = 'swatch';
  swatch.style.background = colour;
  swatch.dataset.colour = colour;
  const cells = [
    swatch,
    String(candidate.index),
    candidate.status,
    `${candidate.length_m.toFixed(3)} m`,
    `${candidate.min_clearance_m.toFixed(3)} m`,
    `${candidate.duration_s.toFixed(2)} s`,
    candidate.blocked_by || (candidate.similar_to !== undefined && candidate.similar_to !== null ? `like #${candidate.similar_to}` : ''),
  ];
  for (const content of cells) {
    const cell = document.createElement('td');
    if (content instanceof Node) cell.append(content);
    else cell.textContent = content;
    row.append(cell);
  }
  row.classList.add(candidate.status === 'OK' ? 'ok' : 'not-ok');
  // Why the arm cannot follow it, on hover (empty for an OK candidate).
  if (candidate.reachability?.failure) row.title = candidate.reachability.failure;
  row.addEventListener('click', () => selectPath(candidate.candidate_id));
  $('candidate-rows').append(row);
}

// ---- selection ----------------------------------------------------------------------------

async function selectPath(candidateId) {
  const answer = await call('SelectPath', { session_id: sessionId(), candidate_id: candidateId });
  showSelection(answer.selection);
}

function showSelection(selection) {
  const id = selection?.candidate_id || null;
  if (id !== state.selectedId) {
    state.trajectory = null;
    view.setPreview(null);
  }
  state.selectedId = id;
  view.select(id);
  for (const row of $('candidate-rows').children) row.classList.toggle('selected', row.dataset.candidateId === id);
  if (!id) {
    $('selection').textContent = 'nothing selected';
  } else {
    const how = selection.source === 'HOLOGRAM_MOTION' ? `by hologram motion (frame ${selection.frame_index})` : 'from the list';
    const candidate = state.plan?.candidates.get(id);
    $('selection').textContent = `selected #${candidate?.index ?? '?'} (${id}) ${how}`;
    $('selection').dataset.candidateId = id;
  }
  updateButtons();
}

function onSelectionEvent(event) {
  if (event.kind === 'SELECTED' || event.kind === 'CLEARED') showSelection(event.selection);
  if (event.kind === 'AMBIGUOUS') log(`hologram motion: ambiguous (${event.moved_candidate_ids.join(', ')}): ${event.message}`, 'warn');
  else log(`selection ${event.kind.toLowerCase()}: ${event.selection?.candidate_id ?? ''} ${event.message}`);
}

async function sendHologramFrames(frames) {
  const answer = await client.unary('ReportHologramMotion', { session_id: sessionId(), frames }, { timeoutMs: 3000 });
  // WatchSelection reports the same events; the answer is applied too, in case the stream lags.
  if (answer.selection?.candidate_id && answer.selection.candidate_id !== state.selectedId) showSelection(answer.selection);
}

// ---- solve, preview, execute --------------------------------------------------------------

async function solveAndPreview() {
  const solved = await call('SolveIK', { session_id: sessionId() });
  state.trajectory = solved;
  const errors = solved.validation_errors.length ? `: ${solved.validation_errors.join('; ')}` : '';
  $('solve-result').textContent = solved.valid
    ? `valid, ${solved.duration_s.toFixed(2)} s, worst error ${(solved.worst_position_error_m * 1000).toFixed(1)} mm`
    : `NOT valid${errors}`;
  $('solve-result').className = solved.valid ? 'ok' : 'bad';
  const preview = await call('Preview', { session_id: sessionId(), trajectory_id: solved.trajectory_id, samples: 60, output_frame: 'BASE' });
  view.setPreview(preview);
  const colliding = preview.frames.filter((f) => f.colliding).length;
  log(`preview of ${solved.trajectory_id}: ${preview.frames.length} frames${colliding ? `, ${colliding} colliding` : ''}`);
  updateButtons();
}

function armExecute() {
  $('confirm-row').hidden = false;
  $('confirm').focus();
}

async function execute() {
  $('confirm-row').hidden = true;
  if (!state.trajectory?.valid || state.executing) return;
  state.executing = true;
  updateButtons();
  clearError();
  $('progress').value = 0;
  $('execution-status').textContent = 'starting…';
  const heartbeatMs = Math.max(50, Math.min(250, (state.info.heartbeat_timeout_ms ?? 1000) / 4));
  // One Heartbeat in flight at most: a slow server must not fill the call queue with them.
  let beating = false;
  const heartbeat = setInterval(() => {
    if (beating) return;
    beating = true;
    client.unary('Heartbeat', { session_id: sessionId() }, { priority: 10, timeoutMs: 1000 })
      .catch((error) => log(`heartbeat: ${error.message}`, 'warn'))
      .finally(() => { beating = false; });
  }, heartbeatMs);
  let last = null;
  try {
    await client.stream('Execute', {
      session_id: sessionId(), trajectory_id: state.trajectory.trajectory_id, confirm: true, heartbeat: true,
    }, (progress) => {
      last = progress;
      $('progress').value = progress.fraction;
      const status = progress.status.replace('EXECUTION_', '');
      $('execution-status').textContent = `${status} ${(progress.fraction * 100).toFixed(0)}%${progress.message ? `: ${progress.message}` : ''}`;
      $('execution-status').dataset.status = status;
    });
    log(`execution ended: ${last?.status ?? 'no progress'}${last?.message ? ` (${last.message})` : ''}`);
  } catch (error) {
    $('execution-status').textContent = `${error.codeName ?? 'error'}: ${error.message}`;
    $('execution-status').dataset.status = error.codeName ?? 'ERROR';
    showError(error);
  } finally {
    clearInterval(heartbeat);
    state.executing = false;
    updateButtons();
  }
}

// ---- wiring -------------------------------------------------------------------------------

function updateButtons() {
  const planned = Boolean(state.plan);
  $('plan').disabled = state.planning || state.executing;
  $('solve').disabled = !state.selectedId || state.executing || state.planning;
  $('execute').disabled = !state.trajectory?.valid || state.executing || state.planning;
  $('candidates-box').classList.toggle('empty', !planned);
}

// Escape always stops. Space stops too, except while the operator types in a text field and the
// arm is not moving (then it is a space); a moving arm makes every Space a Stop.
function isTyping(target) {
  return target instanceof HTMLTextAreaElement || (target instanceof HTMLInputElement && target.type !== 'button');
}

function installStopKeys() {
  const moving = () => state.executing || state.robot?.executing;
  window.addEventListener('keydown', (event) => {
    const space = event.code === 'Space' || event.key === ' ';
    if (event.key === 'Escape' || (space && (!isTyping(event.target) || moving()))) {
      event.preventDefault();
      event.stopPropagation();
      if (!event.repeat) stop(event.key === 'Escape' ? 'Escape' : 'Space');
    }
  }, { capture: true });
  // A focused button is pressed by Space on key-up: that must not start what it names.
  window.addEventListener('keyup', (event) => {
    if ((event.code === 'Space' || event.key === ' ') && (!isTyping(event.target) || moving())) event.preventDefault();
  }, { capture: true });
}

async function openSession() {
  const answer = await call('CreateSession', { label: 'console' });
  state.session = answer.session;
  $('session-id').textContent = state.session.session_id;
  const model = (await call('GetRobotModel', { session_id: sessionId() })).model;
  view.setModel(model);
  $('model-name').textContent = model.name;
  // Closing the page finishes the session's recording (a beacon, which outlives the page).
  window.addEventListener('pagehide', () => {
    const body = client.schema.method('CloseSession').encode({ session_id: sessionId() });
    const framed = new Uint8Array(5 + body.length);
    new DataView(framed.buffer).setUint32(1, body.length);
    framed.set(body, 5);
    navigator.sendBeacon(`/${client.schema.serviceName}/CloseSession`, new Blob([framed], { type: 'application/grpc-web+proto' }));
  });
}

async function main() {
  installStopKeys();
  $('stop').addEventListener('click', () => stop('button'));
  state.info = await (await fetch('/console/info.json', { cache: 'no-store' })).json();
  const schema = await loadSchema(state.info.service);
  client = new Client(schema, {
    token: () => state.token,
    maxStreams: state.info.max_streams,
    onCall: () => { $('streams').textContent = `${client.openStreams}/${client.maxStreams} streams`; },
  });
  view = new View($('view'));
  new HologramDrag(view, {
    onClick: (id) => selectPath(id).catch(() => {}),
    sendFrames: sendHologramFrames,
    onError: (error) => showError(error),
  });
  $('token-save').addEventListener('click', (event) => {
    event.preventDefault();
    state.token = $('token-input').value.trim() || null;
    if (state.token) sessionStorage.setItem('holoplan-operator-token', state.token);
    else sessionStorage.removeItem('holoplan-operator-token');
    $('token-dialog').close();
    log(state.token ? 'operator token set' : 'operator token cleared');
  });
  $('token-open').addEventListener('click', () => askToken());
  $('token-open').hidden = !state.info.operator_token_required;
  if (state.info.operator_token_required && !state.token) askToken('This server moves the arm only for the operator: enter the operator token.');

  buildPoseInputs('start');
  buildPoseInputs('goal');
  $('scene-json').value = JSON.stringify(EXAMPLE_SCENE, null, 2);
  $('scene-example').addEventListener('click', () => { $('scene-json').value = JSON.stringify(EXAMPLE_SCENE, null, 2); });
  $('scene-apply').addEventListener('click', () => applyScene().catch(() => {}));
  $('start-from-arm').addEventListener('click', () => { const p = toolPose(); if (p) setPose('start', p); });
  $('goal-from-arm').addEventListener('click', () => { const p = toolPose(); if (p) setPose('goal', p); });
  $('plan').addEventListener('click', () => plan());
  $('solve').addEventListener('click', () => solveAndPreview().catch(() => {}));
  $('execute').addEventListener('click', () => armExecute());
  $('confirm').addEventListener('click', () => execute());
  $('cancel-confirm').addEventListener('click', () => { $('confirm-row').hidden = true; });
  $('clear-faults').addEventListener('click', () => call('ClearFaults', { session_id: sessionId() }).then(() => log('faults cleared')).catch(() => {}));
  setInterval(() => { $('streams').textContent = `${client.openStreams}/${client.maxStreams} streams`; }, 500);

  await openSession();
  let first = true;
  keepStreaming('WatchRobot', () => ({ session_id: sessionId(), max_rate_hz: 30, output_frame: 'BASE' }), (robot) => {
    onRobotState(robot);
    if (first && robot.tool_pose?.position_m) {
      first = false;
      // Start where the arm is; the goal a reach away to its side, the tool as at home.
      setPose('start', robot.tool_pose);
      const p = robot.tool_pose.position_m;
      setPose('goal', { position_m: { x: p.x, y: p.y - 0.35, z: Math.max(0.15, p.z - 0.15) }, orientation: HOME_ORIENTATION });
    }
  });
  keepStreaming('WatchSelection', () => ({ session_id: sessionId() }), onSelectionEvent);
  await applyScene().catch(() => {});
  updateButtons();
  document.body.dataset.ready = 'true';
  log(`console ready: session ${sessionId()}`);
}

main().catch((error) => {
  showError(error, 'starting the console');
  document.body.dataset.ready = 'failed';
});

// Read-only hooks for the browser tests: where a candidate's hologram is drawn, so a test can
// aim real mouse events at it. Nothing here changes the page.
window.holoplanConsole = {
  project: (candidateId, k) => view?.project(candidateId, k) ?? null,
  candidateIds: () => [...(state.plan?.candidates.keys() ?? [])],
  sessionId: () => sessionId(),
};
