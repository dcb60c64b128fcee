// mlmg viewer: draws the pose the server streams for this tab and sends the tab's requests back.
// The server owns all motion state (one controller per tab); the page only draws and asks.

import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { Timeline } from "./timeline.js";

const STEERS = ["goal", "stick"]; // the messages that steer the root, asking it something else
const LAYER_COLORS = ["#c3cede", "#f5a524", "#34d399", "#a78bfa", "#f472b6", "#38bdf8", "#facc15"];
const MODE_HELP = {
  play: "playing its own motion",
  follow: "showing its parent's motion",
  return: "going back to the parent's clip before handing control back (rule 2)",
  sync: "time-warping to the parent's frame",
  fade: "blending back into the parent's motion",
  "fade-in": "blending in from the parent's motion (its graph has no quick way to the target)",
};
const MAX_EVENTS = 80;
const FOLLOW_SECONDS = 0.35; // the camera's lag behind the character while it follows
const STICK_DEADZONE = 0.2; // a gamepad stick pushed less than this stands
const STICK_RESEND_DEGREES = 4; // a held stick is sent again when its world direction turns this much...
const STICK_RESEND_MS = 100; // ...at most this often
const CLICK_PIXELS = 5; // a press that moves less than this is a click on the ground, not an orbit
const STICK_KEYS = {
  w: [1, 0], arrowup: [1, 0], s: [-1, 0], arrowdown: [-1, 0], d: [0, 1], arrowright: [0, 1], a: [0, -1], arrowleft: [0, -1],
};
const UP = new THREE.Vector3(0, 1, 0);

function h(tag, props = {}, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(props)) {
    if (key === "class") node.className = value;
    else if (key === "dataset") Object.assign(node.dataset, value);
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else node.setAttribute(key, value);
  }
  node.append(...children);
  return node;
}

function layerDepth(layers, i) {
  let depth = 0;
  for (let p = layers[i].parent; p >= 0; p = layers[p].parent) depth += 1;
  return depth;
}

// --- the figure ----------------------------------------------------------------------------------

class Figure {
  constructor(scene, info) {
    const sk = info.skeleton;
    this.parents = sk.parents;
    this.n = sk.parents.length;
    this.header = info.limits.header_floats;
    this.pelvis = sk.pelvis;
    // Joints outside the pelvis' subtree (a root that stands still while the hips carry the path,
    // a game rig's IK helpers) are not drawn, nor framed.
    this.hidden = new Set(sk.hidden);
    this.rot = Array.from({ length: this.n }, () => new THREE.Quaternion());
    this.pos = Array.from({ length: this.n }, () => new THREE.Vector3());
    this.tips = [];
    sk.end_sites.forEach((sites, j) => {
      if (this.hidden.has(j)) return;
      for (const o of sites) {
        if (Math.hypot(...o) > 1e-6) this.tips.push({ joint: j, offset: new THREE.Vector3(...o), pos: new THREE.Vector3() });
      }
    });

    // Each joint is drawn in the colour of the deepest active layer that owns it.
    const byDepth = info.layers.map((_, i) => i).sort((a, b) => layerDepth(info.layers, a) - layerDepth(info.layers, b));
    this.owners = Array.from({ length: this.n }, () => []);
    for (const li of byDepth) for (const j of info.layers[li].joints) this.owners[j].push(li);
    this.materials = info.layers.map((_, i) => new THREE.MeshStandardMaterial({
      color: LAYER_COLORS[i % LAYER_COLORS.length], roughness: 0.5, metalness: 0.05,
    }));
    this.rootLayer = info.layers.findIndex((l) => l.parent < 0);

    this.group = new THREE.Group();
    scene.add(this.group);
    const boneGeometry = new THREE.CylinderGeometry(1, 0.7, 1, 12);
    boneGeometry.translate(0, 0.5, 0);
    const jointGeometry = new THREE.SphereGeometry(1, 18, 12);
    const mesh = (geometry, joint) => {
      const m = new THREE.Mesh(geometry, this.materials[this.rootLayer]);
      m.castShadow = true;
      m.userData.joint = joint;
      this.group.add(m);
      return m;
    };
    this.bones = [];
    for (let j = 0; j < this.n; j++) {
      const p = this.parents[j];
      if (p >= 0 && !this.hidden.has(p)) this.bones.push({ from: this.pos[p], to: this.pos[j], mesh: mesh(boneGeometry, j) });
    }
    for (const tip of this.tips) this.bones.push({ from: this.pos[tip.joint], to: tip.pos, mesh: mesh(boneGeometry, tip.joint) });
    this.joints = [];
    for (let j = 0; j < this.n; j++) {
      if (!this.hidden.has(j)) this.joints.push({ at: this.pos[j], mesh: mesh(jointGeometry, j), head: /head/i.test(sk.names[j]) });
    }
    this.size = 1;
    this.activeKey = "";
  }

  /** Forward kinematics of one streamed frame: header, J quaternions (x, y, z, w), J translations. */
  setPose(data) {
    const q = new THREE.Quaternion();
    const t = new THREE.Vector3();
    const r0 = this.header;
    const t0 = this.header + 4 * this.n;
    for (let j = 0; j < this.n; j++) {
      q.set(data[r0 + 4 * j], data[r0 + 4 * j + 1], data[r0 + 4 * j + 2], data[r0 + 4 * j + 3]);
      t.set(data[t0 + 3 * j], data[t0 + 3 * j + 1], data[t0 + 3 * j + 2]);
      const p = this.parents[j];
      if (p < 0) {
        this.rot[j].copy(q);
        this.pos[j].copy(t);
      } else {
        this.pos[j].copy(t).applyQuaternion(this.rot[p]).add(this.pos[p]);
        this.rot[j].multiplyQuaternions(this.rot[p], q);
      }
    }
    for (const tip of this.tips) tip.pos.copy(tip.offset).applyQuaternion(this.rot[tip.joint]).add(this.pos[tip.joint]);
    this.layout();
  }

  layout() {
    const r = this.size * 0.02;
    const dir = new THREE.Vector3();
    for (const bone of this.bones) {
      dir.subVectors(bone.to, bone.from);
      const length = dir.length();
      bone.mesh.visible = length > 1e-6;
      if (!bone.mesh.visible) continue;
      bone.mesh.position.copy(bone.from);
      bone.mesh.quaternion.setFromUnitVectors(UP, dir.divideScalar(length));
      bone.mesh.scale.set(r, length, r);
    }
    for (const joint of this.joints) {
      joint.mesh.position.copy(joint.at);
      joint.mesh.scale.setScalar(joint.head ? r * 3.6 : r * 1.5);
    }
  }

  /** The points drawn, for framing the figure. */
  points() {
    return this.pos.filter((_, j) => !this.hidden.has(j)).concat(this.tips.map((t) => t.pos));
  }

  /** Recolour by which layers drive which joints right now; says whether anything changed. */
  setActive(active) {
    const key = [...active].sort().join(",");
    if (key === this.activeKey) return false;
    this.activeKey = key;
    const owner = (j) => {
      const layers = this.owners[j].filter((li) => active.has(li));
      return layers.length ? layers[layers.length - 1] : this.rootLayer;
    };
    for (const part of [...this.bones, ...this.joints]) part.mesh.material = this.materials[owner(part.mesh.userData.joint)];
    return true;
  }
}

// --- the 3D view ---------------------------------------------------------------------------------

/** A ground grid of (2 half + 1) lines each way, ``cell`` apart, every line cut into one segment per
 * cell: software WebGL (SwiftShader) drops a whole line that crosses the camera plane. */
function makeGrid(cell, half) {
  const positions = [];
  const colors = [];
  const major = new THREE.Color("#7d8aa3");
  const minor = new THREE.Color("#3a4458");
  const extent = cell * half;
  for (let i = -half; i <= half; i++) {
    const color = i === 0 ? major : minor;
    for (let k = -half; k < half; k++) {
      positions.push(i * cell, 0, k * cell, i * cell, 0, (k + 1) * cell);
      positions.push(k * cell, 0, i * cell, (k + 1) * cell, 0, i * cell);
      for (let n = 0; n < 4; n++) colors.push(color.r, color.g, color.b);
    }
  }
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.Float32BufferAttribute(positions, 3));
  geometry.setAttribute("color", new THREE.Float32BufferAttribute(colors, 3));
  geometry.boundingSphere = new THREE.Sphere(new THREE.Vector3(), extent * Math.SQRT2);
  return new THREE.LineSegments(geometry, new THREE.LineBasicMaterial({ vertexColors: true, fog: true }));
}

class Stage {
  constructor(container) {
    this.container = container;
    this.renderer = new THREE.WebGLRenderer({ antialias: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
    this.renderer.shadowMap.enabled = true;
    this.renderer.shadowMap.type = THREE.PCFShadowMap;
    container.prepend(this.renderer.domElement);
    const background = new THREE.Color("#141922");
    this.scene = new THREE.Scene();
    this.scene.background = background;
    this.camera = new THREE.PerspectiveCamera(40, 1, 1, 10000);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.enableDamping = true;
    this.scene.add(new THREE.HemisphereLight("#dfe8ff", "#2a2f3a", 1.6));
    this.sun = new THREE.DirectionalLight("#ffffff", 2.2);
    this.sun.castShadow = true;
    this.sun.shadow.mapSize.set(1024, 1024);
    this.scene.add(this.sun, this.sun.target);
    this.framed = false;
    this.following = true;
    this.stale = true;
    this.last = new THREE.Vector3();
    new ResizeObserver(() => this.resize()).observe(container);
    this.resize();
  }

  resize() {
    const { clientWidth: w, clientHeight: hgt } = this.container;
    if (!w || !hgt) return;
    this.renderer.setSize(w, hgt);
    this.camera.aspect = w / hgt;
    this.camera.updateProjectionMatrix();
    this.stale = true;
  }

  /** Camera, floor and light from the first pose: their size is the figure's. */
  frame(figure) {
    const points = figure.points();
    const box = new THREE.Box3().setFromPoints(points);
    const height = Math.max(box.max.y - box.min.y, 1e-3);
    const floor = box.min.y;
    figure.size = height;
    figure.layout();
    const center = box.getCenter(new THREE.Vector3());
    this.height = height;
    this.cell = height / 2;
    this.grid = makeGrid(this.cell, 30);
    this.grid.position.y = floor;
    this.shadowFloor = new THREE.Mesh(new THREE.PlaneGeometry(height * 60, height * 60), new THREE.ShadowMaterial({ opacity: 0.35 }));
    this.shadowFloor.rotation.x = -Math.PI / 2;
    this.shadowFloor.position.y = floor + height * 0.001;
    this.shadowFloor.receiveShadow = true;
    this.scene.add(this.grid, this.shadowFloor);
    this.scene.fog = new THREE.Fog(this.scene.background, height * 6, height * 16);
    const cam = this.sun.shadow.camera;
    Object.assign(cam, { left: -height, right: height, top: height, bottom: -height, near: height * 0.1, far: height * 6 });
    cam.updateProjectionMatrix();
    this.camera.near = height * 0.02;
    this.camera.far = height * 40;
    this.camera.updateProjectionMatrix();
    const target = new THREE.Vector3(center.x, floor + height * 0.5, center.z);
    this.camera.position.set(target.x + height * 1.1, floor + height * 1.35, target.z + height * 2.6);
    this.controls.target.copy(target);
    this.controls.maxDistance = height * 15;
    this.controls.minDistance = height * 0.3;
    this.last.copy(figure.pos[figure.pelvis]);
    this.framed = true;
  }

  /** Keep the ground, its shadow and the light under the character, and, with ``following``, the
   * camera after it: the orbit's target chases the pelvis over the ground (a time constant of
   * FOLLOW_SECONDS, so a blend's jolt is smoothed), the orbit kept. Says whether the camera moved. */
  follow(figure, seconds) {
    if (!this.framed) this.frame(figure);
    const now = figure.pos[figure.pelvis];
    this.grid.position.x = Math.round(now.x / this.cell) * this.cell;
    this.grid.position.z = Math.round(now.z / this.cell) * this.cell;
    this.shadowFloor.position.x = now.x;
    this.shadowFloor.position.z = now.z;
    this.sun.target.position.set(now.x, this.grid.position.y, now.z);
    this.sun.position.set(now.x + this.height * 1.5, this.grid.position.y + this.height * 3, now.z + this.height);
    if (!this.following) {
      this.last.copy(now);
      return false;
    }
    const share = 1 - Math.exp(-Math.min(seconds, 0.5) / FOLLOW_SECONDS);
    const delta = new THREE.Vector3(now.x - this.last.x, 0, now.z - this.last.z).multiplyScalar(share);
    if (delta.lengthSq() < (this.height * 1e-4) ** 2) return false;
    this.last.add(delta);
    this.camera.position.add(delta);
    this.controls.target.add(delta);
    return true;
  }

  /** The ground point (x, z) under a pointer at client coordinates, or null off the ground. */
  groundAt(clientX, clientY) {
    if (!this.framed) return null;
    const box = this.renderer.domElement.getBoundingClientRect();
    const ndc = new THREE.Vector2(((clientX - box.left) / box.width) * 2 - 1, -((clientY - box.top) / box.height) * 2 + 1);
    const ray = new THREE.Raycaster();
    ray.setFromCamera(ndc, this.camera);
    const hit = ray.ray.intersectPlane(new THREE.Plane(UP, -this.grid.position.y), new THREE.Vector3());
    return hit && hit.distanceTo(this.camera.position) < this.camera.far ? [hit.x, hit.z] : null;
  }

  /** The camera's view direction on the ground (unit x, z): a stick's "forward". */
  forward() {
    const v = new THREE.Vector3().subVectors(this.controls.target, this.camera.position);
    const n = Math.hypot(v.x, v.z);
    return n > 1e-9 ? [v.x / n, v.z / n] : [0, -1];
  }

  /** Draw only when something changed: software WebGL spends most of a frame's time here. */
  render(changed) {
    const moved = this.controls.update();
    if (!(changed || moved || this.stale)) return;
    this.renderer.render(this.scene, this.camera);
    this.stale = false;
  }
}

// --- steering: click to go, the keys and a gamepad, the paths drawn ------------------------------

/** A ground polyline (drawn a hair above the floor) whose points are replaced as the status says. */
function groundLine(scene, color) {
  const line = new THREE.Line(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color, fog: false }));
  line.frustumCulled = false;
  line.visible = false;
  scene.add(line);
  return line;
}

class Steering {
  constructor(stage, send) {
    this.stage = stage;
    this.send = send;
    this.keys = new Set();
    this.sent = null; // the stick last sent: {dir: [x, z], speed, at}, or null when standing
    this.waypoints = []; // the points of a path being laid (shift-click)
    this.asked = groundLine(stage.scene, "#38bdf8");
    this.planned = groundLine(stage.scene, "#f5a524");
    this.marker = new THREE.Mesh(new THREE.RingGeometry(0.8, 1, 32), new THREE.MeshBasicMaterial({ color: "#38bdf8", side: THREE.DoubleSide }));
    this.marker.rotation.x = -Math.PI / 2;
    this.marker.visible = false;
    stage.scene.add(this.marker);
    const canvas = stage.renderer.domElement;
    let down = null;
    canvas.addEventListener("pointerdown", (ev) => { down = ev.button === 0 ? [ev.clientX, ev.clientY] : null; });
    canvas.addEventListener("pointerup", (ev) => {
      if (!down || Math.hypot(ev.clientX - down[0], ev.clientY - down[1]) > CLICK_PIXELS) return;
      down = null;
      const at = stage.groundAt(ev.clientX, ev.clientY);
      if (at) this.goTo(at, ev.shiftKey);
    });
    window.addEventListener("blur", () => { this.keys.clear(); this.update(); });
  }

  /** Go to a ground point; with ``along``, add it to the path being laid and go along that. */
  goTo(at, along) {
    this.waypoints = along ? [...this.waypoints, at] : [at];
    this.send(along ? { type: "goal", points: this.waypoints } : { type: "goal", x: at[0], z: at[1] });
  }

  /** A key of the stick went down or up (true if it is one: the page does not scroll for it). */
  key(ev, down) {
    const name = ev.key.toLowerCase();
    if (!(name in STICK_KEYS)) return false;
    if (down) this.keys.add(name);
    else this.keys.delete(name);
    this.update();
    return true;
  }

  /** The stick now, as [forward, right] from the camera's view, each in [-1, 1]: the keys held,
   * else the first gamepad's left stick beyond its dead zone. */
  axes() {
    let [f, r] = [0, 0];
    for (const k of this.keys) { f += STICK_KEYS[k][0]; r += STICK_KEYS[k][1]; }
    const n = Math.hypot(f, r);
    if (n > 0) return [f / n, r / n];
    for (const pad of navigator.getGamepads?.() ?? []) {
      if (!pad || pad.axes.length < 2) continue;
      const [x, y] = pad.axes;
      const m = Math.hypot(x, y);
      if (m > STICK_DEADZONE) return [(-y / m) * Math.min(1, m), (x / m) * Math.min(1, m)];
    }
    return [0, 0];
  }

  /** Send the stick when it changed: pushed, turned (in the world: the camera may have turned)
   * by STICK_RESEND_DEGREES at most every STICK_RESEND_MS, or let go (then the character stands). */
  update() {
    const [f, r] = this.axes();
    const speed = Math.min(1, Math.hypot(f, r));
    if (speed === 0) {
      if (this.sent) this.send({ type: "stick", x: 0, z: 0, speed: 0 });
      this.sent = null;
      return;
    }
    const [fx, fz] = this.stage.forward();
    const dir = [(f * fx - r * fz) / speed, (f * fz + r * fx) / speed]; // unit; right of the view is (-fz, fx)
    const now = performance.now();
    if (this.sent) {
      const turn = Math.abs(Math.atan2(dir[0] * this.sent.dir[1] - dir[1] * this.sent.dir[0], dir[0] * this.sent.dir[0] + dir[1] * this.sent.dir[1]));
      const changed = turn > (STICK_RESEND_DEGREES * Math.PI) / 180 || Math.abs(speed - this.sent.speed) > 0.1;
      if (!changed || now - this.sent.at < STICK_RESEND_MS) return;
    }
    this.waypoints = [];
    this.sent = { dir, speed, at: now };
    this.send({ type: "stick", x: dir[0], z: dir[1], speed });
  }

  /** The ground points of the asked and the planned path drawn now ([] for one not drawn). */
  drawn() {
    const points = (line) => {
      const at = line.geometry.getAttribute("position");
      return line.visible && at ? Array.from({ length: at.count }, (_, i) => [at.getX(i), at.getZ(i)]) : [];
    };
    return { asked: points(this.asked), planned: points(this.planned) };
  }

  /** Draw what the root layer's status says of its steering (null: not steered). */
  show(steering, root) {
    const y = this.stage.framed ? this.stage.grid.position.y + this.stage.height * 0.003 : 0;
    const asked = [];
    if (steering?.path) asked.push(...steering.path);
    else if (steering?.target) asked.push(root, steering.target);
    else if (steering?.direction) asked.push(root, [root[0] + steering.direction[0] * this.stage.height, root[1] + steering.direction[1] * this.stage.height]);
    const planned = steering && !steering.reached ? steering.planned : [];
    for (const [line, points] of [[this.asked, asked], [this.planned, planned]]) {
      line.visible = points.length > 1;
      if (!line.visible) continue;
      line.geometry.dispose(); // a geometry keeps the number of points it was made with: a new one
      line.geometry = new THREE.BufferGeometry().setFromPoints(points.map(([x, z]) => new THREE.Vector3(x, y, z)));
    }
    this.marker.visible = Boolean(steering?.target);
    if (this.marker.visible) {
      this.marker.position.set(steering.target[0], y, steering.target[1]);
      this.marker.scale.setScalar(this.stage.height * 0.08);
    }
  }
}

// --- the panel -----------------------------------------------------------------------------------

class Panel {
  constructor(info, send) {
    this.info = info;
    this.send = send;
    this.rows = new Map();
    const layers = document.getElementById("layers");
    const legend = document.getElementById("legend");
    info.layers.forEach((layer, i) => {
      const color = LAYER_COLORS[i % LAYER_COLORS.length];
      const row = this.layerRow(layer);
      row.element.style.setProperty("--layer", color);
      layers.append(row.element);
      this.rows.set(layer.name, row);
      const item = h("span", { class: "legend-item" }, h("i", {}), layer.name);
      item.style.setProperty("--layer", color);
      legend.append(item);
    });
  }

  layerRow(layer) {
    const parent = layer.parent >= 0 ? this.info.layers[layer.parent].name : null;
    const request = (clips) => this.send({ type: "request", layer: layer.name, clips });
    const byTag = new Map();
    for (const clip of layer.clips) for (const tag of clip.tags) byTag.set(tag, [...(byTag.get(tag) ?? []), clip.name]);
    const buttons = new Map();
    for (const clip of layer.clips) {
      const tagged = clip.tags.length ? ` (${clip.tags.join(", ")})` : "";
      buttons.set(clip.name, h("button", {
        class: "clip", type: "button", dataset: { clip: clip.name }, title: `play ${clip.name} on ${layer.name}${tagged}`,
        onclick: () => request([clip.name]),
      }, clip.name));
    }
    // A tag chip asks for every clip with that tag (the controller picks the best fit) and,
    // while hovered, marks those clips.
    const mark = (clips, on) => { for (const name of clips) buttons.get(name).classList.toggle("tagged", on); };
    const tags = [...byTag.entries()].map(([tag, clips]) => h("button", {
      class: "tag", type: "button", dataset: { tag }, title: `the ${layer.name} motion tagged ${tag} that fits best: ${clips.join(", ")}`,
      onclick: () => request(clips),
      onmouseenter: () => mark(clips, true),
      onmouseleave: () => mark(clips, false),
    }, tag));
    const status = h("div", { class: "status" });
    const note = h("div", { class: "note" });
    const head = h("div", { class: "layer-head" },
      h("i", { class: "swatch" }),
      h("h2", {}, layer.name),
      h("span", { class: "parent" }, parent ? `under ${parent}` : "root"));
    if (parent) {
      head.append(h("button", { class: "release", type: "button", title: `hand ${layer.name} back to ${parent}`,
        onclick: () => this.send({ type: "release", layer: layer.name }) }, "return"));
    }
    const element = h("div", { class: "layer card", dataset: { layer: layer.name } },
      head, status,
      ...(tags.length ? [h("div", { class: "tags" }, ...tags)] : []),
      h("div", { class: "clips" }, ...buttons.values()),
      note);
    return { element, status, note, buttons, parent, current: null };
  }

  showStatus(layers) {
    for (const [name, st] of Object.entries(layers)) {
      const row = this.rows.get(name);
      if (!row) continue;
      const own = st.mode !== "follow";
      const parts = [h("span", { class: `mode mode-${st.mode}`, title: MODE_HELP[st.mode] ?? "" }, own ? st.mode : `follows ${row.parent}`),
        h("b", {}, st.clip), `frame ${st.frame}`];
      if (st.blending) parts.push(h("span", { class: "flag" }, "blending"));
      if (st.pending?.length) parts.push(h("span", { class: "pending" }, `→ ${st.pending.join(" | ")} pending`));
      if (st.planned_transitions) parts.push(`${st.planned_transitions} transition${st.planned_transitions > 1 ? "s" : ""} planned`);
      if (st.steering) parts.push(h("span", { class: "steer" }, steeringText(st.steering)));
      row.status.replaceChildren(...parts.flatMap((p, i) => (i ? [" · ", p] : [p])));
      if (row.current && !row.current(st)) this.clearNote(row);
      row.element.classList.toggle("active", own);
      for (const [clip, button] of row.buttons) {
        button.classList.toggle("current", clip === st.clip);
        button.classList.toggle("own", own && clip === st.clip);
        button.classList.toggle("wanted", Boolean(st.pending?.includes(clip)));
      }
    }
  }

  /** A request's or a release's answer in its layer's card, kept while it is current: a request's
   * (taken or refused) until the layer is asked something else (another request, a script, for the
   * root a click or a key that steers it), a release's until the layer follows its parent. */
  showReply(layer, ok, message, re) {
    const row = this.rows.get(layer);
    if (!row) return;
    row.note.textContent = message;
    row.note.classList.toggle("refused", !ok);
    row.current = ok && re === "release" ? (st) => st.mode !== "follow" : null;
  }

  clearNote(row) {
    row.note.textContent = "";
    row.note.classList.remove("refused");
    row.current = null;
  }

  /** A script asks every layer afresh (steering, the root): the cards' answers to what was asked before go. */
  clearNotes(layers = this.rows.keys()) {
    for (const name of layers) this.clearNote(this.rows.get(name));
  }
}

/** "steered to (300, 100) · 342 away", "steered by the stick", "arrived at (300, 100)": how the
 * root is steered, in the graph's units. */
function steeringText(st) {
  const at = st.target ? `(${st.target.map((v) => v.toFixed(0)).join(", ")})` : "";
  if (st.reached) return st.kind === "stick" ? "steered: standing" : `steered: arrived${at ? ` at ${at}` : ""}`;
  const what = { point: `to ${at}`, path: `along ${st.path?.length ?? 0} points to ${at}`, stick: "by the stick", heading: "to a heading" };
  const away = st.distance !== undefined ? ` · ${st.distance.toFixed(0)} away` : "";
  return `steered ${what[st.kind] ?? st.kind}${away}`;
}

function showEvents(events) {
  const list = document.getElementById("events");
  for (const e of events) {
    const text = `${e.time.toFixed(2)} s  ${e.layer}  ${e.event}  ${e.clip}:${e.frame}${e.detail ? `  ${e.detail}` : ""}`;
    list.prepend(h("li", { class: `ev-${e.event}` }, text));
  }
  while (list.children.length > MAX_EVENTS) list.lastChild.remove();
}

// --- wiring --------------------------------------------------------------------------------------

/** A link made live: its address, and no longer greyed. */
function enable(link, href) {
  if (!href) return;
  link.href = href;
  link.classList.remove("disabled");
  link.removeAttribute("aria-disabled");
}

function setConnection(state, text) {
  const conn = document.getElementById("conn");
  conn.className = `conn ${state}`;
  conn.textContent = text;
}

function showBanner(text) {
  const banner = document.getElementById("banner");
  banner.textContent = text;
  banner.hidden = false;
  banner.onclick = () => { banner.hidden = true; };
}

function connect(onText, onFrame) {
  const scheme = location.protocol === "https:" ? "wss:" : "ws:";
  const ws = new WebSocket(`${scheme}//${location.host}/ws`);
  ws.binaryType = "arraybuffer";
  let ended = false;
  ws.addEventListener("message", (ev) => (typeof ev.data === "string" ? onText(JSON.parse(ev.data)) : onFrame(new Float32Array(ev.data))));
  ws.addEventListener("close", (ev) => {
    if (ended) return;
    setConnection("closed", "disconnected");
    showBanner(ev.code === 1013 ? "The viewer is busy." : "The connection to the server ended. Reload the page to start again.");
  });
  return {
    send(message) {
      if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(message));
    },
    end() {
      ended = true;
    },
  };
}

async function main() {
  const info = await (await fetch("/api/info")).json();
  document.title = `mlmg · ${info.name}`;
  document.getElementById("model-name").textContent = info.mode === "bvh" ? `BVH file ${info.name}` : `graph ${info.name}`;
  document.getElementById("script").hidden = !info.script;
  const speed = document.getElementById("speed");
  speed.min = info.limits.min_speed;
  speed.max = info.limits.max_speed;

  const stage = new Stage(document.getElementById("view"));
  const figure = new Figure(stage.scene, info);
  const rootIndex = info.layers.findIndex((l) => l.parent < 0);
  const pauseButton = document.getElementById("pause");
  const download = document.getElementById("download");
  const scriptError = document.getElementById("script-error");
  const scriptResult = document.getElementById("script-result");
  const clock = document.getElementById("clock");
  download.title = `A BVH file of the poses this tab has played (the last ${Math.round(info.limits.record_seconds / 60)} minutes)`;
  let latest = null; // the newest pose not drawn yet
  let shown = 0; // the frame count (header) of the pose on screen
  let motionTime = 0;
  let paused = false;
  let conn = null;
  const panel = new Panel(info, (message) => conn.send(message));
  const timeline = new Timeline(document.getElementById("timeline"), info, {
    hold: (data) => { latest = data; }, // drawn by the next tick, as a frame just received is
    pause: (on) => conn.send({ type: "pause", paused: on }),
    isPaused: () => paused,
  });
  const steering = info.mode === "graph" ? new Steering(stage, (message) => conn.send(message)) : null;
  const rootName = info.layers[rootIndex].name;
  const followButton = document.getElementById("follow");
  const setFollow = (on) => {
    stage.following = on;
    followButton.classList.toggle("on", on);
    followButton.setAttribute("aria-pressed", String(on));
  };
  setFollow(true);
  followButton.addEventListener("click", () => setFollow(!stage.following));
  document.getElementById("steer-help").hidden = !steering;
  const showClock = () => { clock.textContent = `${motionTime.toFixed(2)} s${paused ? " · paused" : ""}`; };

  const onText = (msg) => {
    switch (msg.type) {
      case "hello":
        download.href = msg.download;
        enable(document.getElementById("timeline-events"), msg.events);
        setConnection("live", "live");
        break;
      case "status": {
        panel.showStatus(msg.layers);
        if (steering) {
          const p = figure.pos[figure.pelvis];
          steering.show(msg.layers[rootName]?.steering ?? null, [p.x, p.z]);
          stage.stale = true;
        }
        const active = new Set([rootIndex]);
        info.layers.forEach((l, i) => { if (msg.layers[l.name]?.mode !== "follow") active.add(i); });
        if (figure.setActive(active)) stage.stale = true;
        paused = msg.paused;
        showClock();
        pauseButton.textContent = paused ? "Play" : "Pause";
        pauseButton.classList.toggle("on", paused);
        break;
      }
      case "events":
        showEvents(msg.events);
        timeline.addEvents(msg.events);
        break;
      case "reply":
      case "error":
        if (msg.re === "script") {
          const ok = msg.type === "reply" && msg.ok;
          scriptError.hidden = ok;
          scriptResult.hidden = !ok;
          (ok ? scriptResult : scriptError).textContent = msg.message;
          if (ok) panel.clearNotes();
        } else if (msg.layer) {
          panel.showReply(msg.layer, msg.type === "reply" && msg.ok, msg.message, msg.re);
        } else if (STEERS.includes(msg.re) && msg.type === "reply" && msg.ok) {
          panel.clearNotes([rootName]);
        } else if (msg.type === "error") {
          showBanner(msg.message);
        }
        break;
      case "refused":
      case "crashed":
        conn.end();
        setConnection("closed", msg.type === "refused" ? "refused" : "stopped");
        showBanner(msg.message);
        break;
      default:
        break;
    }
  };
  let trace = null; // {left, poses}: the poses of the next frames received, kept for mlmgViewer.traced()
  const onFrame = (data) => {
    timeline.addFrame(data);
    if (!timeline.scrubbing) latest = data; // a scrubbed page holds the pose it was scrubbed to
    if (trace?.left > 0) {
      figure.setPose(data);
      trace.poses.push({ frame: data[0], time: data[1], joints: figure.pos.map((p) => p.toArray()) });
      trace.left -= 1;
    }
    download.classList.remove("disabled");
    download.removeAttribute("aria-disabled");
  };
  conn = connect(onText, onFrame);

  const togglePause = () => {
    if (timeline.scrubbing) timeline.live(true); // scrubbed: back to now, playing
    else conn.send({ type: "pause", paused: !paused });
  };
  const step = () => conn.send({ type: "step" });
  pauseButton.addEventListener("click", togglePause);
  document.getElementById("step").addEventListener("click", step);
  const speedValue = document.getElementById("speed-value");
  speed.addEventListener("input", () => { speedValue.textContent = `×${Number(speed.value).toFixed(2)}`; });
  speed.addEventListener("change", () => conn.send({ type: "speed", value: Number(speed.value) }));
  document.getElementById("script-form").addEventListener("submit", (ev) => {
    ev.preventDefault();
    conn.send({ type: "script", text: document.getElementById("script-input").value });
  });
  document.addEventListener("keydown", (ev) => {
    if (ev.target.closest("input, textarea")) return;
    if (!ev.repeat && !ev.ctrlKey && !ev.metaKey && !ev.altKey && steering?.key(ev, true)) {
      ev.preventDefault();
      return;
    }
    if (ev.target.closest("button") || ev.repeat) return;
    if (ev.key === " ") {
      ev.preventDefault();
      togglePause();
    } else if (ev.key === ".") {
      step();
    } else if (ev.key === "f") {
      setFollow(!stage.following);
    }
  });
  document.addEventListener("keyup", (ev) => { if (steering?.key(ev, false)) ev.preventDefault(); });

  let before = performance.now();
  const tick = (now) => {
    let changed = latest !== null;
    if (changed) {
      figure.setPose(latest);
      shown = latest[0];
      motionTime = latest[1];
      showClock();
      latest = null;
    }
    if (changed || stage.framed) changed = stage.follow(figure, (now - before) / 1000) || changed;
    before = now;
    steering?.update();
    timeline.draw(now);
    stage.render(changed);
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);

  // Read-only views of what is on screen, for tests and the browser console: the frame count of
  // the pose drawn and its joints' world positions (the page's own forward kinematics), and the
  // joints drawn as a sphere or as the end of a bone; the poses of every frame received (not only
  // those drawn) from trace(n) on, n at most; the stick last sent, the ground point under a
  // pointer, the camera's position and view direction on the ground, and the paths drawn on it.
  window.mlmgViewer = Object.freeze({
    trace: (n) => { trace = { left: Math.min(n, 3000), poses: [] }; },
    traced: () => trace?.poses ?? [],
    shown: () => ({ frame: shown, time: motionTime, joints: figure.pos.map((p) => p.toArray()) }),
    stick: () => (steering?.sent ? [...steering.sent.dir] : null),
    ground: (clientX, clientY) => stage.groundAt(clientX, clientY),
    forward: () => stage.forward(),
    camera: () => stage.camera.position.toArray(),
    paths: () => steering?.drawn() ?? null,
    drawn: () => [...new Set([...figure.joints, ...figure.bones].map((part) => part.mesh.userData.joint))],
    timeline: () => timeline.shown(),
  });
}

main().catch((err) => {
  setConnection("closed", "error");
  showBanner(`The viewer could not start: ${err.message}`);
  throw err;
});
