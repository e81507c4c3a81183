// A 3D view of the tabletop with three.js: the parts the simulator reports (objects, lid,
// container, gripper, drops) posed every frame, and the arm drawn as capsules between its
// joint frames. No physics here: poses come from the wasm simulator.
import * as THREE from './node_modules/three/build/three.module.js';
import { SOFTWARE } from './runtime.js';

const rgb = ([r, g, b]) => new THREE.Color(r / 255, g / 255, b / 255);

let glInfo = null;

/** The browser's WebGL renderer, asked once per page: `{ name, software }`. */
export function webglRenderer() {
  if (glInfo) return glInfo;
  let name = '';
  try {
    const gl = document.createElement('canvas').getContext('webgl2') ?? document.createElement('canvas').getContext('webgl');
    if (gl) {
      const ext = gl.getExtension('WEBGL_debug_renderer_info');
      name = String(gl.getParameter(ext ? ext.UNMASKED_RENDERER_WEBGL : gl.RENDERER) ?? '');
      gl.getExtension('WEBGL_lose_context')?.loseContext();
    }
  } catch { name = ''; }
  glInfo = { name, software: SOFTWARE.test(name) };
  return glInfo;
}

/**
 * How a view draws: "full" (antialiasing, shadows, the screen's pixel ratio) or "light" (none
 * of them, for software renderers, where they cost most of each frame). "auto" (the default,
 * or `?quality=` in the page's address) is light on a software renderer and full elsewhere.
 */
export function drawingQuality(asked = new URLSearchParams(location.search).get('quality') ?? 'auto') {
  if (asked === 'full' || asked === 'light') return asked;
  return webglRenderer().software ? 'light' : 'full';
}

export class TableView {
  constructor(container, { width = 640, height = 420, quality } = {}) {
    this.container = container;
    this.quality = drawingQuality(quality);
    const full = this.quality === 'full';
    this.renderer = new THREE.WebGLRenderer({ antialias: full, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(full ? Math.min(window.devicePixelRatio || 1, 2) : 1);
    this.renderer.setSize(width, height);
    this.renderer.shadowMap.enabled = full;
    container.appendChild(this.renderer.domElement);
    this.scene = new THREE.Scene();
    this.scene.background = new THREE.Color(0xeef1f5);
    this.camera = new THREE.PerspectiveCamera(40, width / height, 0.01, 10);
    this.camera.up.set(0, 0, 1);
    this.orbit = { yaw: -0.75, pitch: 0.72, dist: 1.4, target: new THREE.Vector3(0.2, 0.04, 0.1) };
    this.placeCamera();
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x667788, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.6);
    sun.position.set(0.4, -0.6, 1.5);
    sun.castShadow = true;
    sun.shadow.mapSize.set(1024, 1024);
    Object.assign(sun.shadow.camera, { left: -0.8, right: 0.8, top: 0.8, bottom: -0.8, near: 0.1, far: 4 });
    this.scene.add(sun);
    this.table = new THREE.Mesh(new THREE.BoxGeometry(1.4, 1.2, 0.04), new THREE.MeshStandardMaterial({ color: 0xb08a5a, roughness: 0.9 }));
    this.table.position.set(0.25, 0, -0.02);
    this.table.receiveShadow = true;
    this.scene.add(this.table);
    this.parts = [];
    this.armMeshes = [];
    this.armMaterial = new THREE.MeshStandardMaterial({ color: 0xaab4c3, metalness: 0.3, roughness: 0.5 });
    this.dragging = null;
    // Drawn only when something changed (a frame, the scene, the camera, the size).
    this.dirty = true;
    this.draws = 0;
    const el = this.renderer.domElement;
    el.addEventListener('pointerdown', (e) => { this.dragging = [e.clientX, e.clientY]; el.setPointerCapture(e.pointerId); });
    el.addEventListener('pointerup', () => { this.dragging = null; });
    el.addEventListener('pointermove', (e) => {
      if (!this.dragging) return;
      const [x, y] = this.dragging;
      this.orbit.yaw -= (e.clientX - x) * 0.008;
      this.orbit.pitch = Math.min(1.45, Math.max(0.05, this.orbit.pitch + (e.clientY - y) * 0.008));
      this.dragging = [e.clientX, e.clientY];
      this.placeCamera();
      this.render();
    });
    el.addEventListener('wheel', (e) => {
      e.preventDefault();
      this.orbit.dist = Math.min(3, Math.max(0.4, this.orbit.dist * (1 + Math.sign(e.deltaY) * 0.08)));
      this.placeCamera();
      this.render();
    }, { passive: false });
  }

  placeCamera() {
    const { yaw, pitch, dist, target } = this.orbit;
    this.camera.position.set(
      target.x + dist * Math.cos(pitch) * Math.cos(yaw),
      target.y + dist * Math.cos(pitch) * Math.sin(yaw),
      target.z + dist * Math.sin(pitch),
    );
    this.camera.lookAt(target);
  }

  resize(width, height) {
    this.dirty = true;
    this.renderer.setSize(width, height);
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
  }

  /** Builds the meshes of a scene (from `episode.scene()`). */
  setScene(info) {
    this.dirty = true;
    for (const m of [...this.parts, ...this.armMeshes]) {
      this.scene.remove(m);
      m.geometry.dispose();
      m.material.dispose?.();
    }
    this.parts = [];
    this.armMeshes = [];
    this.table.material.color = rgb(info.table_rgb);
    for (const p of info.parts) {
      let geo;
      const s = p.shape;
      if (s.kind === 'cuboid') geo = new THREE.BoxGeometry(2 * s.half[0], 2 * s.half[1], 2 * s.half[2]);
      else if (s.kind === 'ball') geo = new THREE.SphereGeometry(s.radius, 10, 8);
      else geo = new THREE.CylinderGeometry(s.radius, s.radius, 2 * s.half_height, 28);
      const mat = new THREE.MeshStandardMaterial({
        color: rgb(p.rgb),
        roughness: p.role === 'drop' ? 0.2 : 0.6,
        transparent: p.role === 'drop',
        opacity: p.role === 'drop' ? 0.8 : 1,
      });
      const mesh = new THREE.Mesh(geo, mat);
      mesh.castShadow = p.role !== 'drop';
      mesh.receiveShadow = true;
      mesh.userData.name = p.name;
      if (s.kind === 'cuboid') {
        // Outlines: the grey container and lid stand out from a grey table.
        const edges = new THREE.LineSegments(new THREE.EdgesGeometry(geo), new THREE.LineBasicMaterial({ color: 0x202630, transparent: true, opacity: 0.45 }));
        mesh.add(edges);
      }
      this.scene.add(mesh);
      this.parts.push(mesh);
    }
    this.armMaterial.color = rgb(info.arm_rgb);
    this.armRadius = info.arm_radius;
  }

  /** Poses every part and the arm (from `episode.tick()` / `episode.frame()`). */
  setFrame(f) {
    this.dirty = true;
    const P = f.poses;
    for (let i = 0; i < this.parts.length; i++) {
      const m = this.parts[i];
      m.position.set(P[7 * i], P[7 * i + 1], P[7 * i + 2]);
      m.quaternion.set(P[7 * i + 3], P[7 * i + 4], P[7 * i + 5], P[7 * i + 6]);
    }
    const pts = [];
    for (let i = 0; i + 2 < f.arm.length; i += 3) pts.push(new THREE.Vector3(f.arm[i], f.arm[i + 1], f.arm[i + 2]));
    const segments = [];
    for (let i = 0; i + 1 < pts.length; i++) if (pts[i].distanceTo(pts[i + 1]) > 1e-4) segments.push([pts[i], pts[i + 1]]);
    while (this.armMeshes.length < 2 * segments.length + 1) {
      const idx = this.armMeshes.length;
      const geo = idx % 2 === 0
        ? new THREE.SphereGeometry(this.armRadius * 1.15, 16, 12)
        : new THREE.CylinderGeometry(this.armRadius, this.armRadius, 1, 18);
      const mesh = new THREE.Mesh(geo, this.armMaterial);
      mesh.castShadow = true;
      this.scene.add(mesh);
      this.armMeshes.push(mesh);
    }
    const up = new THREE.Vector3(0, 1, 0);
    segments.forEach(([a, b], k) => {
      const joint = this.armMeshes[2 * k];
      joint.position.copy(a);
      const link = this.armMeshes[2 * k + 1];
      const d = new THREE.Vector3().subVectors(b, a);
      link.position.copy(a).addScaledVector(d, 0.5);
      link.scale.set(1, d.length(), 1);
      link.quaternion.setFromUnitVectors(up, d.clone().normalize());
    });
    if (segments.length) this.armMeshes[2 * segments.length].position.copy(segments[segments.length - 1][1]);
    for (let i = 2 * segments.length + 1; i < this.armMeshes.length; i++) this.armMeshes[i].visible = false;
  }

  render() {
    this.renderer.render(this.scene, this.camera);
    this.dirty = false;
    this.draws += 1;
  }

  /** Draws if anything changed since the last draw; whether it drew. */
  renderIfDirty() {
    if (!this.dirty) return false;
    this.render();
    return true;
  }
}
