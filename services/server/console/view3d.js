// The 3-D view: the arm at its measured joints, the scene, the candidates and the preview ghost,
// drawn with three.js in the robot's BASE frame (metres, z up).
//
// Candidates are drawn as a line through their waypoints and a few hologram spheres along it;
// the spheres are what the operator picks or drags (drag.js), and they are drawn unlit
// (MeshBasicMaterial) so that a pixel of one has exactly its candidate's colour.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/OrbitControls.js';
import { Chain, poseMatrix } from './kinematics.js';

// How many hologram spheres a candidate shows (the service takes at most 64 per path).
export const HOLOGRAMS_PER_PATH = 12;
const HOLOGRAM_RADIUS_M = 0.012;

// Colours by status: OK candidates get green-to-teal shades (told apart by shade), a candidate
// the arm cannot follow is orange, one with no path at all red, anything else grey.
const BLOCKED = new Set(['ARM_BLOCKED', 'START_UNREACHABLE', 'GOAL_UNREACHABLE', 'VIA_UNREACHABLE']);
const OK_SHADES = ['#22c55e', '#06b6d4', '#a3e635', '#0d9488', '#4ade80', '#38bdf8', '#65a30d', '#2dd4bf'];
export function statusColour(status, okRank) {
  if (status === 'OK') return OK_SHADES[okRank % OK_SHADES.length];
  if (BLOCKED.has(status)) return '#f97316';
  if (status === 'CANDIDATE_STATUS_UNSPECIFIED') return '#9ca3af';
  return '#ef4444';
}

function shapeGeometry(shape) {
  // Capsules and cylinders lie along their local z axis (scene.proto); three.js builds them
  // along y, hence the quarter turn about x.
  if (shape.box) {
    const h = shape.box.half_extents;
    return new THREE.BoxGeometry(2 * h.x, 2 * h.y, 2 * h.z);
  }
  if (shape.sphere) return new THREE.SphereGeometry(shape.sphere.radius_m, 24, 16);
  if (shape.cylinder) {
    const g = new THREE.CylinderGeometry(shape.cylinder.radius_m, shape.cylinder.radius_m, 2 * shape.cylinder.half_height_m, 24);
    return g.rotateX(Math.PI / 2);
  }
  if (shape.capsule) {
    const g = new THREE.CapsuleGeometry(shape.capsule.radius_m, 2 * shape.capsule.half_height_m, 6, 16);
    return g.rotateX(Math.PI / 2);
  }
  return null;
}

function placed(mesh, pose) {
  mesh.matrixAutoUpdate = false;
  mesh.matrix.copy(poseMatrix(pose));
  return mesh;
}

export class View {
  constructor(canvas) {
    this.canvas = canvas;
    this.renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color('#111827');
    this.camera = new THREE.PerspectiveCamera(45, 1, 0.01, 50);
    this.camera.up.set(0, 0, 1);
    this.camera.position.set(1.6, -1.3, 1.1);
    this.controls = new OrbitControls(this.camera, canvas);
    this.controls.target.set(0.35, 0, 0.3);
    this.controls.update();
    // Frames are drawn when something changed (or a preview plays), not 60 times a second:
    // a still console costs the operator's machine nothing.
    this.dirty = true;
    this.controls.addEventListener('change', () => { this.dirty = true; });

    this.scene.add(new THREE.HemisphereLight('#ffffff', '#334155', 1.6));
    const sun = new THREE.DirectionalLight('#ffffff', 1.4);
    sun.position.set(2, -1, 3);
    this.scene.add(sun);
    const grid = new THREE.GridHelper(2, 20, '#475569', '#1f2937');
    grid.rotateX(Math.PI / 2);
    this.scene.add(grid);
    this.scene.add(new THREE.AxesHelper(0.25));

    this.robot = new THREE.Group();
    this.ghost = new THREE.Group();
    this.ghost.visible = false;
    this.obstacles = new THREE.Group();
    this.candidates = new THREE.Group();
    this.scene.add(this.robot, this.ghost, this.obstacles, this.candidates);
    this.chain = null;
    this.linkMatrices = [];
    this.paths = new Map(); // candidate id -> { group, holograms: [Mesh], base: [Vector3], colour }
    this.selectedId = null;
    this.preview = null; // { frames, names, start }

    this.resize();
    new ResizeObserver(() => this.resize()).observe(canvas.parentElement);
    this.renderer.setAnimationLoop((t) => this.frame(t));
  }

  resize() {
    const box = this.canvas.parentElement.getBoundingClientRect();
    const width = Math.max(1, Math.floor(box.width));
    const height = Math.max(1, Math.floor(box.height));
    this.renderer.setSize(width, height, false);
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
    this.dirty = true;
  }

  // The arm's links and their collision shapes, from GetRobotModel.
  setModel(model) {
    this.dirty = true;
    this.chain = new Chain(model);
    for (const [group, material] of [
      [this.robot, new THREE.MeshStandardMaterial({ color: '#cbd5e1', metalness: 0.2, roughness: 0.6 })],
      [this.ghost, new THREE.MeshBasicMaterial({ color: '#a78bfa', transparent: true, opacity: 0.35, depthWrite: false })],
    ]) {
      group.clear();
      for (const link of model.links) {
        const linkGroup = new THREE.Group();
        linkGroup.matrixAutoUpdate = false;
        linkGroup.name = link.name;
        for (const shape of link.shapes) {
          const geometry = shapeGeometry(shape);
          if (geometry) linkGroup.add(placed(new THREE.Mesh(geometry, material), shape.link_from_shape));
        }
        group.add(linkGroup);
      }
    }
  }

  setJoints(jointsRad) {
    if (!this.chain) return;
    const key = jointsRad.join(',');
    if (key === this.jointsKey) return;
    this.jointsKey = key;
    this.dirty = true;
    this.chain.linkPoses(jointsRad, this.linkMatrices);
    this.robot.children.forEach((link, i) => link.matrix.copy(this.linkMatrices[i]));
  }

  setScene(scene) {
    this.dirty = true;
    this.obstacles.clear();
    const solid = new THREE.MeshStandardMaterial({ color: '#b45309', transparent: true, opacity: 0.75 });
    const zone = new THREE.MeshBasicMaterial({ color: '#dc2626', transparent: true, opacity: 0.18, depthWrite: false });
    for (const obstacle of scene.obstacles ?? []) {
      const geometry = shapeGeometry(obstacle);
      if (geometry) this.obstacles.add(placed(new THREE.Mesh(geometry, solid), obstacle.pose));
    }
    for (const protectionZone of scene.protection_zones ?? []) {
      const geometry = shapeGeometry(protectionZone);
      if (!geometry) continue;
      const mesh = placed(new THREE.Mesh(geometry, zone), protectionZone.pose);
      mesh.add(new THREE.LineSegments(new THREE.EdgesGeometry(geometry), new THREE.LineBasicMaterial({ color: '#f87171' })));
      this.obstacles.add(mesh);
    }
    const bounds = scene.bounds;
    if (bounds?.low_m && bounds?.high_m) {
      const low = new THREE.Vector3(bounds.low_m.x, bounds.low_m.y, bounds.low_m.z);
      const high = new THREE.Vector3(bounds.high_m.x, bounds.high_m.y, bounds.high_m.z);
      this.obstacles.add(new THREE.Box3Helper(new THREE.Box3(low, high), '#64748b'));
    }
  }

  // Draws a plan's candidates; `colours` maps candidate id to its colour.
  setCandidates(candidates, colours) {
    this.candidates.clear();
    this.paths.clear();
    for (const candidate of candidates) this.addCandidate(candidate, colours.get(candidate.candidate_id));
    this.highlight();
  }

  addCandidate(candidate, colour) {
    const points = candidate.waypoints.map((w) => new THREE.Vector3(w.pose.position_m.x, w.pose.position_m.y, w.pose.position_m.z));
    if (points.length === 0) return;
    const group = new THREE.Group();
    group.userData.candidateId = candidate.candidate_id;
    const ok = candidate.status === 'OK';
    const material = ok
      ? new THREE.LineBasicMaterial({ color: colour, transparent: true, opacity: 0.9 })
      : new THREE.LineDashedMaterial({ color: colour, dashSize: 0.02, gapSize: 0.015, transparent: true, opacity: 0.9 });
    const line = new THREE.Line(new THREE.BufferGeometry().setFromPoints(points), material);
    if (!ok) line.computeLineDistances();
    group.add(line);
    const holograms = [];
    const base = [];
    const count = Math.min(HOLOGRAMS_PER_PATH, points.length);
    const sphere = new THREE.SphereGeometry(HOLOGRAM_RADIUS_M, 20, 14);
    const fill = new THREE.MeshBasicMaterial({ color: colour });
    for (let k = 0; k < count; k += 1) {
      const index = count === 1 ? 0 : Math.round((k * (points.length - 1)) / (count - 1));
      const mesh = new THREE.Mesh(sphere, fill);
      mesh.position.copy(points[index]);
      mesh.userData = { candidateId: candidate.candidate_id, hologram: k };
      holograms.push(mesh);
      base.push(points[index].clone());
      group.add(mesh);
    }
    this.candidates.add(group);
    this.paths.set(candidate.candidate_id, { group, holograms, base, line, colour });
  }

  // Turns the camera to the middle of the drawn candidates (keeping its distance).
  frameCandidates() {
    const box = new THREE.Box3().setFromObject(this.candidates);
    if (box.isEmpty()) return;
    const centre = box.getCenter(new THREE.Vector3());
    this.camera.position.add(centre.clone().sub(this.controls.target));
    this.controls.target.copy(centre);
    this.controls.update();
    this.dirty = true;
  }

  select(candidateId) {
    this.selectedId = candidateId;
    this.highlight();
  }

  highlight() {
    this.dirty = true;
    for (const [id, path] of this.paths) {
      const selected = id === this.selectedId;
      path.line.material.opacity = this.selectedId === null || selected ? 0.95 : 0.35;
      path.line.material.linewidth = selected ? 3 : 1;
    }
  }

  // Hologram spheres under the pointer, nearest first.
  pick(clientX, clientY) {
    const ray = this.ray(clientX, clientY);
    const spheres = [...this.paths.values()].flatMap((p) => p.holograms);
    return ray.intersectObjects(spheres, false);
  }

  ray(clientX, clientY) {
    const box = this.canvas.getBoundingClientRect();
    const ndc = new THREE.Vector2(((clientX - box.left) / box.width) * 2 - 1, -((clientY - box.top) / box.height) * 2 + 1);
    const raycaster = new THREE.Raycaster();
    raycaster.setFromCamera(ndc, this.camera);
    return raycaster;
  }

  // Where (client pixels) hologram `k` of a candidate is drawn now, or null.
  project(candidateId, k) {
    const path = this.paths.get(candidateId);
    const mesh = path?.holograms[k];
    if (!mesh) return null;
    const world = mesh.getWorldPosition(new THREE.Vector3()).project(this.camera);
    const box = this.canvas.getBoundingClientRect();
    return { x: box.left + ((world.x + 1) / 2) * box.width, y: box.top + ((1 - world.y) / 2) * box.height };
  }

  // Current BASE positions of every candidate's holograms, as HologramFrame paths.
  hologramPaths() {
    const paths = [];
    for (const [id, path] of this.paths) {
      const offset = path.group.position;
      paths.push({
        candidate_id: id,
        positions_m: path.base.map((p) => ({ x: p.x + offset.x, y: p.y + offset.y, z: p.z + offset.z })),
      });
    }
    return paths;
  }

  // Moves a candidate's holograms (and its line) by `offset` (BASE, metres) from the plan.
  offsetPath(candidateId, offset) {
    this.dirty = true;
    this.paths.get(candidateId)?.group.position.copy(offset);
  }

  // Animates the ghost robot through a Preview's frames (link poses, BASE), looping.
  setPreview(preview) {
    this.dirty = true;
    if (!preview || preview.frames.length === 0) {
      this.preview = null;
      this.ghost.visible = false;
      return;
    }
    const order = new Map(preview.link_names.map((name, i) => [name, i]));
    this.preview = {
      frames: preview.frames.map((f) => f.link_poses.map((p) => poseMatrix(p))),
      times: preview.frames.map((f) => f.time_s),
      slot: this.ghost.children.map((link) => order.get(link.name) ?? -1),
      start: null,
    };
    this.ghost.visible = true;
  }

  frame(timeMs) {
    if (this.preview) {
      const p = this.preview;
      if (p.start === null) p.start = timeMs;
      const span = p.times[p.times.length - 1] || 1;
      const t = (((timeMs - p.start) / 1000) % (span + 1)); // a second's pause at the goal
      let i = 0;
      while (i + 1 < p.times.length && p.times[i + 1] <= t) i += 1;
      const poses = p.frames[i];
      this.ghost.children.forEach((link, k) => {
        const slot = p.slot[k];
        if (slot >= 0 && poses[slot]) link.matrix.copy(poses[slot]);
      });
    }
    if (!this.preview && !this.dirty) return;
    this.dirty = false;
    this.renderer.render(this.scene, this.camera);
  }
}
