// The 3D view: the scene's bake layout (layout.glb: world-space triangles
// with the lightmap UVs as TEXCOORD_1) drawn unlit, textured with the latest
// radiosity atlas. The atlas holds what every surface emits and reflects,
// already tone-mapped to sRGB, so showing it through a MeshBasicMaterial with
// no lights and no tone mapping is exactly "the lit scene".
//
// Rendering is on demand (a new atlas, a camera move, a resize), never a
// continuous loop: on the CPU-only machines this runs on (SwiftShader next to
// a lavapipe bake) an idle render loop would steal time from the bake.

import * as THREE from 'three';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

/** Sides a camera may look in from: the direction from the scene's centre to the camera. */
const CANDIDATE_SIDES = [
  { name: '+z', dir: new THREE.Vector3(0, 0, 1) }, // glTF's "front" of an asset: preferred on ties
  { name: '-z', dir: new THREE.Vector3(0, 0, -1) },
  { name: '+x', dir: new THREE.Vector3(1, 0, 0) },
  { name: '-x', dir: new THREE.Vector3(-1, 0, 0) },
];

export class Viewer {
  constructor(container) {
    this.container = container;
    this.renderer = new THREE.WebGLRenderer({
      antialias: false, // MSAA is costly on software GL and the atlas is blocky anyway
      preserveDrawingBuffer: true, // so the page (and its test) can read pixels back
    });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.renderer.outputColorSpace = THREE.SRGBColorSpace;
    this.renderer.toneMapping = THREE.NoToneMapping; // the atlas is tone-mapped already
    this.renderer.setClearColor(0x15171a, 1);
    this.canvas = this.renderer.domElement;
    this.canvas.id = 'viewer-canvas';
    container.appendChild(this.canvas);

    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(45, 1, 0.01, 100);
    this.camera.position.set(0, 0, 3);
    this.controls = new OrbitControls(this.camera, this.canvas);
    this.controls.addEventListener('change', () => this.requestRender());

    this.root = null; // the loaded layout
    this.materials = []; // our MeshBasicMaterials, one per mesh
    this.texture = null; // the lightmap, shared by every material
    this.lightmapSource = null; // 'frame' | 'final'
    this.meshes = 0;
    this.meshesWithoutUv1 = 0;
    this.openSide = null;
    this.renderCount = 0;
    this.renderPending = false;

    this.resizeObserver = new ResizeObserver(() => this.resize());
    this.resizeObserver.observe(container);
    this.resize();
  }

  resize() {
    const w = Math.max(1, this.container.clientWidth);
    const h = Math.max(1, this.container.clientHeight);
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.requestRender();
  }

  requestRender() {
    if (this.renderPending) return;
    this.renderPending = true;
    requestAnimationFrame(() => {
      this.renderPending = false;
      this.renderer.render(this.scene, this.camera);
      this.renderCount++;
    });
  }

  /** Removes the scene and the lightmap (another job was selected). */
  clear() {
    this.clearGeometry();
    this.texture?.dispose();
    this.texture = null;
    this.lightmapSource = null;
    this.requestRender();
  }

  /** Removes the meshes only: a lightmap that came first stays for the next ones. */
  clearGeometry() {
    if (this.root) {
      this.scene.remove(this.root);
      this.root.traverse((o) => o.geometry?.dispose());
    }
    for (const m of this.materials) m.dispose();
    this.root = null;
    this.materials = [];
    this.meshes = 0;
    this.meshesWithoutUv1 = 0;
    this.openSide = null;
  }

  /**
   * Shows a GLB (layout.glb, or result/scene.glb as a fallback): every mesh
   * gets an unlit material that will carry the lightmap. Until the first
   * atlas arrives the material shows a dimmed base colour, so the geometry is
   * visible without pretending to be lit.
   */
  async loadGlb(arrayBuffer) {
    const gltf = await new GLTFLoader().parseAsync(arrayBuffer, '');
    this.clearGeometry();
    const root = gltf.scene;
    root.traverse((obj) => {
      if (!obj.isMesh) return;
      const src = Array.isArray(obj.material) ? obj.material[0] : obj.material;
      const base = src?.color ? src.color.clone() : new THREE.Color(0.8, 0.8, 0.8);
      const mat = new THREE.MeshBasicMaterial({
        color: this.texture ? 0xffffff : base.multiplyScalar(0.35),
        map: this.texture,
        // Keep the asset's own culling: walls of an open box are single-sided
        // so one can look in from outside.
        side: src?.side ?? THREE.FrontSide,
      });
      mat.userData.baseColor = base;
      if (src && src !== mat) src.dispose?.();
      obj.material = mat;
      this.materials.push(mat);
      this.meshes++;
      if (!obj.geometry.getAttribute('uv1')) this.meshesWithoutUv1++;
    });
    if (this.meshesWithoutUv1) {
      console.warn(`radbake viewer: ${this.meshesWithoutUv1} mesh(es) have no TEXCOORD_1; they cannot show the lightmap`);
    }
    this.root = root;
    this.scene.add(root);
    root.updateMatrixWorld(true);
    this.frame();
    this.requestRender();
  }

  /**
   * Puts a new atlas on every mesh. Same-sized atlases reuse the texture (one
   * upload, no shader rebuild); a size change needs a new texture because
   * WebGL2 texture storage is immutable.
   */
  setLightmap(image, source) {
    const t = this.texture;
    if (t && t.image && t.image.width === image.width && t.image.height === image.height) {
      t.image = image;
      t.needsUpdate = true;
    } else {
      const nt = new THREE.Texture(image);
      nt.channel = 1; // TEXCOORD_1, which GLTFLoader names `uv1`
      nt.flipY = false; // glTF UVs: v = 0 is the image's first row
      nt.colorSpace = THREE.SRGBColorSpace;
      nt.magFilter = THREE.LinearFilter;
      nt.minFilter = THREE.LinearFilter;
      nt.generateMipmaps = false; // mip levels would bleed between atlas charts
      nt.needsUpdate = true;
      for (const m of this.materials) {
        m.map = nt;
        m.color.set(0xffffff);
        m.needsUpdate = true; // the shader changes from "no map" to "map"
      }
      t?.dispose();
      this.texture = nt;
    }
    this.lightmapSource = source;
    this.requestRender();
  }

  /**
   * Frames the camera on the scene's bounds, looking in from the most open
   * side. An enclosure such as the Cornell box has one side without a wall;
   * rays cast inwards from that side travel deep before hitting anything,
   * while from a walled side they stop at once. For a scene with no
   * enclosure every side scores alike and the glTF front (+z) wins, seen
   * from a little above.
   */
  frame() {
    const box = new THREE.Box3().setFromObject(this.root);
    if (box.isEmpty()) return;
    const center = box.getCenter(new THREE.Vector3());
    const size = box.getSize(new THREE.Vector3());

    const scores = CANDIDATE_SIDES.map((side) => ({ side, score: this.openness(box, side.dir) }));
    let best = scores[0];
    for (const s of scores) if (s.score > best.score + 1e-3) best = s;
    const enclosed = Math.min(...scores.map((s) => s.score)) < 0.1 && best.score > 0.3;
    this.openSide = best.side.name;

    const dir = best.side.dir.clone();
    const vfov = THREE.MathUtils.degToRad(this.camera.fov);
    const tanHalf = Math.tan(vfov / 2);
    let dist;
    if (enclosed) {
      // Straight in through the opening: fit the opening's rectangle, then
      // step back by half the depth so the whole box is in view.
      const halfW = (Math.abs(dir.x) > 0 ? size.z : size.x) / 2;
      const halfH = size.y / 2;
      const halfD = (Math.abs(dir.x) > 0 ? size.x : size.z) / 2;
      dist = Math.max(halfH / tanHalf, halfW / (tanHalf * this.camera.aspect)) * 1.1 + halfD;
    } else {
      dir.y = 0.45;
      dir.normalize();
      const radius = size.length() / 2;
      dist = (radius / Math.sin(Math.min(vfov, vfov * this.camera.aspect) / 2)) * 1.05;
    }
    this.camera.position.copy(center).addScaledVector(dir, dist);
    this.camera.near = Math.max(dist / 100, 1e-4);
    this.camera.far = dist * 10 + size.length() * 2;
    this.camera.updateProjectionMatrix();
    this.controls.target.copy(center);
    this.controls.update();
  }

  /** Mean depth (0..1 of the box) that rays cast in from one side travel. */
  openness(box, dir) {
    const n = 7;
    const size = box.getSize(new THREE.Vector3());
    const center = box.getCenter(new THREE.Vector3());
    const axis = Math.abs(dir.x) > 0 ? 'x' : 'z';
    const across = axis === 'x' ? 'z' : 'x';
    const depth = size[axis] || 1e-6;
    const ray = new THREE.Raycaster();
    // Both faces count as walls here, whatever the materials' culling.
    const saved = this.materials.map((m) => m.side);
    for (const m of this.materials) m.side = THREE.DoubleSide;
    let total = 0;
    for (let i = 0; i < n; i++) {
      for (let j = 0; j < n; j++) {
        const o = new THREE.Vector3();
        o[axis] = center[axis] + dir[axis] * (depth / 2 + depth * 0.01);
        o[across] = box.min[across] + size[across] * (i + 0.5) / n;
        o.y = box.min.y + size.y * (j + 0.5) / n;
        ray.set(o, dir.clone().negate());
        ray.far = depth * 1.02;
        const hit = ray.intersectObject(this.root, true)[0];
        total += hit ? Math.min(1, Math.max(0, (hit.distance - depth * 0.01) / depth)) : 1;
      }
    }
    this.materials.forEach((m, k) => { m.side = saved[k]; });
    return total / (n * n);
  }

  /** Drawing-buffer pixel coordinates of a world point (for the test hook). */
  project(x, y, z) {
    const v = new THREE.Vector3(x, y, z).project(this.camera);
    return {
      x: ((v.x + 1) / 2) * this.canvas.width,
      y: ((1 - v.y) / 2) * this.canvas.height,
      inView: v.z > -1 && v.z < 1 && Math.abs(v.x) <= 1 && Math.abs(v.y) <= 1,
    };
  }
}
