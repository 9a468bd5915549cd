// Picking and dragging candidate holograms with the mouse, as a headset user grabs them.
//
// - A press and release on a hologram without moving (under CLICK_PX) is a click: onClick(id),
//   which the console answers with SelectPath (a menu choice).
// - A drag moves that candidate's holograms in the plane through the grabbed point facing the
//   camera, and every pointer move becomes a HologramFrame with every candidate's hologram
//   positions (BASE), at most FRAME_RATE_HZ: the service's motion rule decides what the drag
//   selects, exactly as it does for a headset. On release the holograms return to their path and
//   that is sent as a last frame.
// - Frames are batched: at most one ReportHologramMotion in flight, the frames that arrive
//   meanwhile go in the next one (at most MAX_BATCH; older ones are dropped, never newer).
import * as THREE from 'three';

const CLICK_PX = 4;
const FRAME_RATE_HZ = 60;
const MAX_BATCH = 120;

export class HologramDrag {
  constructor(view, { onClick, sendFrames, onError }) {
    this.view = view;
    this.onClick = onClick;
    this.sendFrames = sendFrames;
    this.onError = onError;
    this.drag = null;
    this.queue = [];
    this.sending = false;
    this.lastFrameMs = -Infinity;
    this.epochMs = performance.now();
    const canvas = view.canvas;
    // Capture phase: runs before OrbitControls' own listener, which then sees itself disabled.
    canvas.addEventListener('pointerdown', (e) => this.down(e), { capture: true });
    canvas.addEventListener('pointermove', (e) => this.move(e));
    canvas.addEventListener('pointerup', (e) => this.up(e));
    canvas.addEventListener('pointercancel', (e) => this.up(e));
  }

  down(event) {
    if (event.button !== 0) return;
    const hit = this.view.pick(event.clientX, event.clientY)[0];
    if (!hit) return;
    event.preventDefault();
    event.stopImmediatePropagation();
    this.view.controls.enabled = false;
    this.view.canvas.setPointerCapture(event.pointerId);
    const normal = this.view.camera.getWorldDirection(new THREE.Vector3());
    this.drag = {
      id: hit.object.userData.candidateId,
      from: { x: event.clientX, y: event.clientY },
      plane: new THREE.Plane().setFromNormalAndCoplanarPoint(normal, hit.point),
      grabbed: hit.point.clone(),
      moved: false,
    };
    this.pushFrame(true); // the frame the drag is measured from
  }

  move(event) {
    const drag = this.drag;
    if (!drag) return;
    if (Math.hypot(event.clientX - drag.from.x, event.clientY - drag.from.y) >= CLICK_PX) drag.moved = true;
    if (!drag.moved) return;
    const point = this.view.ray(event.clientX, event.clientY).ray.intersectPlane(drag.plane, new THREE.Vector3());
    if (!point) return;
    this.view.offsetPath(drag.id, point.sub(drag.grabbed));
    this.pushFrame(false);
  }

  up(event) {
    const drag = this.drag;
    if (!drag) return;
    this.drag = null;
    this.view.controls.enabled = true;
    if (this.view.canvas.hasPointerCapture(event.pointerId)) this.view.canvas.releasePointerCapture(event.pointerId);
    if (!drag.moved) {
      this.onClick(drag.id);
      return;
    }
    this.view.offsetPath(drag.id, new THREE.Vector3());
    this.pushFrame(true);
  }

  // Queues the holograms' positions now; `force` ignores the frame-rate cap (the first and last
  // frame of a drag must not be lost), though frames keep the service's minimum spacing.
  pushFrame(force) {
    let nowMs = performance.now();
    const spacingMs = 1000 / FRAME_RATE_HZ;
    if (!force && nowMs - this.lastFrameMs < spacingMs) return;
    if (force && nowMs - this.lastFrameMs < spacingMs) nowMs = this.lastFrameMs + spacingMs;
    this.lastFrameMs = nowMs;
    this.queue.push({ time_s: (nowMs - this.epochMs) / 1000, frame: 'BASE', paths: this.view.hologramPaths() });
    if (this.queue.length > MAX_BATCH) this.queue.splice(0, this.queue.length - MAX_BATCH);
    this.flush();
  }

  async flush() {
    if (this.sending || this.queue.length === 0) return;
    this.sending = true;
    const frames = this.queue.splice(0, this.queue.length);
    try {
      await this.sendFrames(frames);
    } catch (error) {
      this.onError(error);
    } finally {
      this.sending = false;
      if (this.queue.length > 0) this.flush();
    }
  }
}
