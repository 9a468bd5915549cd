// Forward kinematics of a GetRobotModel chain, in the BASE frame (metres), as the model
// message defines it: the base link is the identity, and link i > 0 is at
// pose(i - 1) * parent_from_link * R(axis, q[joint_index]) (the identity for a fixed link).
import * as THREE from 'three';

// A wire Pose as a Matrix4.
export function poseMatrix(pose) {
  const p = pose?.position_m ?? { x: 0, y: 0, z: 0 };
  const q = pose?.orientation ?? { w: 1, x: 0, y: 0, z: 0 };
  const quaternion = new THREE.Quaternion(q.x, q.y, q.z, q.w);
  if (quaternion.lengthSq() === 0) quaternion.identity();
  quaternion.normalize();
  return new THREE.Matrix4().compose(new THREE.Vector3(p.x, p.y, p.z), quaternion, new THREE.Vector3(1, 1, 1));
}

// A Matrix4 as a wire Pose (BASE).
export function matrixPose(matrix) {
  const position = new THREE.Vector3();
  const quaternion = new THREE.Quaternion();
  matrix.decompose(position, quaternion, new THREE.Vector3());
  return {
    position_m: { x: position.x, y: position.y, z: position.z },
    orientation: { w: quaternion.w, x: quaternion.x, y: quaternion.y, z: quaternion.z },
    frame: 'BASE',
  };
}

export class Chain {
  constructor(model) {
    this.links = model.links.map((link) => ({
      name: link.name,
      parentFromLink: poseMatrix(link.parent_from_link),
      jointIndex: link.joint_index ?? null,
      axis: new THREE.Vector3(link.axis?.x ?? 0, link.axis?.y ?? 0, link.axis?.z ?? 1).normalize(),
      hasJoint: link.joint_index !== undefined && link.joint_index !== null && link.joint_name !== '',
    }));
    this.rotation = new THREE.Matrix4();
  }

  // The BASE-frame matrix of every link at `jointsRad`, written into `out` (an array of Matrix4).
  linkPoses(jointsRad, out) {
    for (let i = 0; i < this.links.length; i += 1) {
      const link = this.links[i];
      if (!out[i]) out[i] = new THREE.Matrix4();
      if (i === 0) {
        out[i].identity();
        continue;
      }
      out[i].multiplyMatrices(out[i - 1], link.parentFromLink);
      if (link.hasJoint) {
        const q = jointsRad[link.jointIndex] ?? 0;
        this.rotation.makeRotationAxis(link.axis, q);
        out[i].multiply(this.rotation);
      }
    }
    return out;
  }
}
