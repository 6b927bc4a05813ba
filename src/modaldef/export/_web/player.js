// modaldef web player: the exported glTF's modes as exact oscillators, poked and dragged with the mouse.
//
// The oscillators are modaldef.runtime.oscillators ported line for line: each mode obeys
// z'' + gamma z' + lambda z = g, stepped exactly over dt with the modal force g held (zero-order
// hold).  Morph target k of the mesh holds mode k's render-vertex displacement per unit modal
// coordinate, so the weights are the modal coordinates z and a vertex's modal rows are the targets
// at that vertex.  A click is an impulse at the picked vertex (Simulation.apply_impulse); a drag is
// a position constraint of that vertex, met exactly at the end of each step by a force at the same
// vertex (Simulation.drag, one point).  Globals in: THREE, GLTFLoader, OrbitControls (the bundle),
// MODALDEF_GLB (the .glb, base64).  Out: window.modaldefPlayer (used by the tests).
"use strict";

(function () {
  const SERIES_TERMS = 36;
  const SPLIT = 134217729.0; // 2^27 + 1 (Dekker splitting)

  function qExact(lam, gamma) {
    // lambda - gamma^2/4 with gamma^2 split into hi + lo: accurate near critical damping
    const hi = gamma * gamma;
    const c = SPLIT * gamma;
    const gh = c - (c - gamma);
    const gl = gamma - gh;
    let lo = ((gh * gh - hi) + 2.0 * gh * gl) + gl * gl;
    if (!isFinite(lo)) lo = 0.0;
    return (lam - 0.25 * hi) - 0.25 * lo;
  }

  function phi1(x) {
    return x === 0.0 ? 1.0 : Math.expm1(x) / x;
  }

  function holdSeries(u, v) {
    // G / t^2 as the power series of G'' + gamma G' + lambda G = 1 in u = gamma t, v = lambda t^2
    let aPrev = 0.0, aCur = 0.5, total = 0.5;
    for (let k = 1; k < SERIES_TERMS; k++) {
      const aNext = -(u * (k + 1) * aCur + v * aPrev) / ((k + 2) * (k + 1));
      total += aNext;
      aPrev = aCur;
      aCur = aNext;
    }
    return total;
  }

  // [Ec, Es, G] for one mode over time t (oscillators.exact_parts)
  function exactParts(lam, gamma, t) {
    const sigma = -0.5 * gamma;
    const q = qExact(lam, gamma);
    const w = Math.sqrt(Math.abs(q));
    const under = q > 0.0;
    let Ec, Es, r1 = 0.0, r2 = 0.0;
    if (under) {
      const eSig = Math.exp(sigma * t);
      Ec = eSig * Math.cos(w * t);
      Es = eSig * Math.sin(w * t) / w;
    } else {
      const den = 0.5 * gamma + w;
      r1 = den > 0.0 ? -lam / den : 0.0;
      r2 = sigma - w;
      const e1 = Math.exp(r1 * t), e2 = Math.exp(r2 * t);
      const x = 2.0 * w * t;
      const shape = x > 0.0 ? -Math.expm1(-x) / x : 1.0;
      Ec = 0.5 * (e1 + e2);
      Es = t * e1 * shape;
    }
    const P = Ec + 0.5 * gamma * Es;
    const u = gamma * t, v = lam * t * t;
    let G;
    if (v >= 0.5 && lam * t >= 0.25 * gamma) {
      G = (1.0 - P) / (lam > 0.0 ? lam : 1.0);
    } else if (u <= 2.0) {
      G = t * t * holdSeries(Math.min(u, 2.0), Math.min(v, 0.5));
    } else {
      if (under) { // (never: an under-damped mode with gamma t > 2 has lambda t^2 > 1)
        const den = 0.5 * gamma + w;
        r1 = den > 0.0 ? -lam / den : 0.0;
        r2 = sigma - w;
      }
      const a = r1 * t, b = r2 * t;
      G = t * t * (phi1(a) - phi1(b)) / (a > b ? a - b : 1.0);
    }
    return [Ec, Es, G];
  }

  // The exact one-step map of a bank of oscillators: x_new = colZ * z + colV * z' + hold * g.
  class Oscillators {
    constructor(eigenvalues, damping, dt) {
      const n = eigenvalues.length;
      this.n = n;
      this.dt = dt;
      this.lam = Float64Array.from(eigenvalues, (l) => Math.max(l, 0.0));
      this.gamma = Float64Array.from(this.lam, (l) => damping[0] * l + damping[1]);
      this.P = new Float64Array(n); this.Q = new Float64Array(n);
      this.R = new Float64Array(n); this.S = new Float64Array(n);
      this.G = new Float64Array(n); this.H = new Float64Array(n);
      for (let i = 0; i < n; i++) {
        const [Ec, Es, G] = exactParts(this.lam[i], this.gamma[i], dt);
        const half = 0.5 * this.gamma[i] * Es;
        this.P[i] = Ec + half; this.R[i] = -this.lam[i] * Es;
        this.Q[i] = Es; this.S[i] = Ec - half;
        this.G[i] = G; this.H[i] = Es;
      }
      this.z = new Float64Array(n);
      this.v = new Float64Array(n);
    }

    // one step with modal force g (n) held over it (null: none)
    step(g) {
      const { P, Q, R, S, G, H, z, v } = this;
      for (let i = 0; i < this.n; i++) {
        const gi = g ? g[i] : 0.0;
        const zi = z[i], vi = v[i];
        z[i] = P[i] * zi + Q[i] * vi + G[i] * gi;
        v[i] = R[i] * zi + S[i] * vi + H[i] * gi;
      }
    }

    reset() { this.z.fill(0); this.v.fill(0); }
  }

  // The modal rows of one vertex, (3, n) row-major: rows[c * n + k] = target_k[vertex][c].
  function vertexRows(targets, vertex, n) {
    const rows = new Float64Array(3 * n);
    for (let k = 0; k < n; k++) {
      const a = targets[k].array;
      for (let c = 0; c < 3; c++) rows[c * n + k] = a[3 * vertex + c];
    }
    return rows;
  }

  function solve3(A, b) {
    // Gaussian elimination with partial pivoting on a 3x3 system (A row-major, copied)
    const M = [[A[0], A[1], A[2], b[0]], [A[3], A[4], A[5], b[1]], [A[6], A[7], A[8], b[2]]];
    for (let c = 0; c < 3; c++) {
      let p = c;
      for (let r = c + 1; r < 3; r++) if (Math.abs(M[r][c]) > Math.abs(M[p][c])) p = r;
      [M[c], M[p]] = [M[p], M[c]];
      if (M[c][c] === 0.0) return null;
      for (let r = c + 1; r < 3; r++) {
        const f = M[r][c] / M[c][c];
        for (let j = c; j < 4; j++) M[r][j] -= f * M[c][j];
      }
    }
    const x = [0, 0, 0];
    for (let r = 2; r >= 0; r--) {
      let s = M[r][3];
      for (let j = r + 1; j < 3; j++) s -= M[r][j] * x[j];
      x[r] = s / M[r][r];
    }
    return x;
  }

  // The modal simulation of one body: oscillators + one-step impulses + one drag constraint.
  class ModalSim {
    constructor(info, targets, rest, dt) {
      this.info = info;
      this.targets = targets;          // morph attributes (float32 BufferAttributes), one per mode
      this.rest = rest;                // Float32Array (3 nv), rest positions (mesh frame)
      this.n = targets.length;
      this.osc = new Oscillators(info.eigenvalues.slice(0, this.n), info.damping, dt);
      this.jOnce = new Float64Array(this.n);
      this.once = false;
      this.drag = null;                // {vertex, rows, target (3,), rest (3,)}
    }

    get dt() { return this.osc.dt; }

    // impulse J (3,) [N s] at a render vertex, at the start of the next step
    impulse(vertex, J) {
      const rows = vertexRows(this.targets, vertex, this.n);
      for (let k = 0; k < this.n; k++) {
        this.jOnce[k] += rows[k] * J[0] + rows[this.n + k] * J[1] + rows[2 * this.n + k] * J[2];
      }
      this.once = true;
    }

    // move a render vertex to target (3,) (rest + displacement, mesh frame) at the end of each step
    startDrag(vertex, target) {
      const r = this.rest;
      this.drag = { vertex, rows: vertexRows(this.targets, vertex, this.n), target: Float64Array.from(target),
                    rest: [r[3 * vertex], r[3 * vertex + 1], r[3 * vertex + 2]] };
    }

    moveDrag(target) { if (this.drag) this.drag.target = Float64Array.from(target); }

    endDrag() { this.drag = null; }

    step(count = 1) {
      const { osc, n } = this;
      for (let s = 0; s < count; s++) {
        if (this.once) {
          for (let k = 0; k < n; k++) osc.v[k] += this.jOnce[k];
          this.jOnce.fill(0);
          this.once = false;
        }
        let g = null;
        if (this.drag) g = this.dragForce();
        osc.step(g);
      }
    }

    // the modal force (held over the step) that puts the dragged vertex on its target at the end:
    // rows z_end = target - rest with z_end = P z + Q z' + G g, g = rows^T f (a force f at the vertex)
    dragForce() {
      const { osc, n } = this;
      const d = this.drag, rows = d.rows;
      const rhs = [0, 0, 0], A = new Float64Array(9);
      for (let c = 0; c < 3; c++) {
        let pred = 0.0;
        for (let k = 0; k < n; k++) pred += rows[c * n + k] * (osc.P[k] * osc.z[k] + osc.Q[k] * osc.v[k]);
        rhs[c] = d.target[c] - d.rest[c] - pred;
        for (let e = 0; e < 3; e++) {
          let s = 0.0;
          for (let k = 0; k < n; k++) s += rows[c * n + k] * osc.G[k] * rows[e * n + k];
          A[3 * c + e] = s;
        }
      }
      const f = solve3(A, rhs);
      if (f === null) return null;
      const g = new Float64Array(n);
      for (let k = 0; k < n; k++) g[k] = rows[k] * f[0] + rows[n + k] * f[1] + rows[2 * n + k] * f[2];
      return g;
    }

    // world (mesh-frame) position of a render vertex with the current modal coordinates
    vertexPosition(vertex) {
      const p = [this.rest[3 * vertex], this.rest[3 * vertex + 1], this.rest[3 * vertex + 2]];
      for (let k = 0; k < this.n; k++) {
        const a = this.targets[k].array, z = this.osc.z[k];
        for (let c = 0; c < 3; c++) p[c] += z * a[3 * vertex + c];
      }
      return p;
    }
  }

  // Vertex normals of the deformed surface (the morph targets move positions only, on the GPU):
  // the positions on the CPU, then area-weighted face normals, whenever the weights changed.
  class Shading {
    constructor(geom, targets) {
      this.geom = geom;
      this.rest = geom.attributes.position.array;
      this.targets = targets.map((t) => t.array);
      this.index = geom.index.array;
      this.pos = new Float32Array(this.rest.length);
      this.last = new Float64Array(targets.length).fill(NaN);
    }

    update(z) {
      let moved = false;
      for (let k = 0; k < z.length; k++) if (z[k] !== this.last[k]) { moved = true; break; }
      if (!moved) return;
      this.last.set(z);
      const { pos, rest, targets, index } = this;
      pos.set(rest);
      for (let k = 0; k < targets.length; k++) {
        const zk = z[k], t = targets[k];
        if (zk === 0) continue;
        for (let i = 0; i < pos.length; i++) pos[i] += zk * t[i];
      }
      const nrm = this.geom.attributes.normal.array;
      nrm.fill(0);
      for (let f = 0; f < index.length; f += 3) {
        const a = 3 * index[f], b = 3 * index[f + 1], c = 3 * index[f + 2];
        const ux = pos[b] - pos[a], uy = pos[b + 1] - pos[a + 1], uz = pos[b + 2] - pos[a + 2];
        const vx = pos[c] - pos[a], vy = pos[c + 1] - pos[a + 1], vz = pos[c + 2] - pos[a + 2];
        const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
        for (const i of [a, b, c]) { nrm[i] += nx; nrm[i + 1] += ny; nrm[i + 2] += nz; }
      }
      for (let i = 0; i < nrm.length; i += 3) {
        const l = Math.hypot(nrm[i], nrm[i + 1], nrm[i + 2]);
        if (l > 0) { nrm[i] /= l; nrm[i + 1] /= l; nrm[i + 2] /= l; } else { nrm[i + 2] = 1; }
      }
      this.geom.attributes.normal.needsUpdate = true;
    }
  }

  function base64Bytes(text) {
    const bin = atob(text);
    const out = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }

  const player = { ready: false, error: null, frames: 0, Oscillators, ModalSim, exactParts };
  window.modaldefPlayer = player;

  function start(gltf) {
    let mesh = null;
    gltf.scene.traverse((o) => { if (!mesh && o.isMesh && o.morphTargetInfluences) mesh = o; });
    if (!mesh) throw new Error("the glTF has no mesh with morph targets");
    const info = mesh.userData.modaldef;
    const geom = mesh.geometry;
    const targets = geom.morphAttributes.position;
    const rest = geom.attributes.position.array;
    // the rest shape's bounds (three's own bounding sphere adds every morph target at weight 1)
    const box = new THREE.Box3().setFromBufferAttribute(geom.attributes.position);
    const radius = 0.5 * box.getSize(new THREE.Vector3()).length();
    // step: a tenth of the fastest mode's period, within [1/2000, 1/240] s, whole steps per 1/60 s
    const wMax = Math.sqrt(Math.max(...info.eigenvalues.slice(0, targets.length), 1e-12));
    let dt = Math.min(1 / 240, Math.max(1 / 2000, (2 * Math.PI / wMax) / 10));
    dt = 1 / 60 / Math.ceil(1 / 60 / dt);
    const sim = new ModalSim(info, targets, rest, dt);

    const scene = new THREE.Scene();
    scene.background = new THREE.Color(0.80, 0.86, 0.93);
    scene.add(new THREE.HemisphereLight(0xffffff, 0x667788, 1.6));
    const sun = new THREE.DirectionalLight(0xffffff, 1.8);
    sun.position.set(1, 2, 1.5);
    scene.add(sun);
    scene.add(gltf.scene);
    gltf.scene.updateMatrixWorld(true);
    const centre = box.getCenter(new THREE.Vector3()).applyMatrix4(mesh.matrixWorld);
    const camera = new THREE.PerspectiveCamera(40, innerWidth / innerHeight, radius / 100, radius * 100);
    camera.position.copy(centre).add(new THREE.Vector3(0.35, 0.45, 1.0).normalize().multiplyScalar(2.6 * radius));
    camera.lookAt(centre);
    const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    renderer.setPixelRatio(devicePixelRatio);
    renderer.setSize(innerWidth, innerHeight);
    document.body.appendChild(renderer.domElement);
    const canvas = renderer.domElement;

    // mouse: left button on the body pokes (click) or drags; elsewhere it orbits; wheel zooms
    const ray = new THREE.Raycaster();
    const ndc = new THREE.Vector2();
    let press = null;
    function pick(ev) {
      const r = canvas.getBoundingClientRect();
      ndc.set(((ev.clientX - r.left) / r.width) * 2 - 1, -((ev.clientY - r.top) / r.height) * 2 + 1);
      ray.setFromCamera(ndc, camera);
      return ray.intersectObject(mesh, false)[0] || null;
    }
    function toLocal(pWorld) { return mesh.worldToLocal(pWorld.clone()); }
    function mousePoint(ev) {
      // the mouse ray on the camera-facing plane through the grabbed point (world frame)
      pick(ev);
      const pt = new THREE.Vector3();
      return ray.ray.intersectPlane(press.plane, pt) ? pt : null;
    }
    canvas.addEventListener("pointerdown", (ev) => {
      if (ev.button !== 0) return;
      const hit = pick(ev);
      if (!hit) return;
      controls.enabled = false;      // this press is ours, not the orbit's
      const f = hit.face;
      const p = toLocal(hit.point);
      let best = f.a, bestD = Infinity;
      for (const vtx of [f.a, f.b, f.c]) {
        const q = sim.vertexPosition(vtx);
        const dd = (q[0] - p.x) ** 2 + (q[1] - p.y) ** 2 + (q[2] - p.z) ** 2;
        if (dd < bestD) { bestD = dd; best = vtx; }
      }
      const normal = camera.getWorldDirection(new THREE.Vector3());
      const vWorld = mesh.localToWorld(new THREE.Vector3(...sim.vertexPosition(best)));
      press = { vertex: best, x: ev.clientX, y: ev.clientY, dragging: false,
                plane: new THREE.Plane().setFromNormalAndCoplanarPoint(normal, vWorld), dir: normal };
      canvas.setPointerCapture(ev.pointerId);
    });
    canvas.addEventListener("pointermove", (ev) => {
      if (!press) return;
      if (!press.dragging && Math.hypot(ev.clientX - press.x, ev.clientY - press.y) > 3) {
        press.dragging = true;
        sim.startDrag(press.vertex, sim.vertexPosition(press.vertex));
      }
      if (press.dragging) {
        const pt = mousePoint(ev);
        if (pt) { const l = toLocal(pt); sim.moveDrag([l.x, l.y, l.z]); }
      }
    });
    function release(ev) {
      if (!press) return;
      if (press.dragging) {
        sim.endDrag();
      } else {
        // a poke: an impulse into the surface along the view direction, sized to move the vertex
        // about one body size per second
        const toMesh = new THREE.Matrix4().copy(mesh.matrixWorld).invert();
        const d = press.dir.clone().transformDirection(toMesh);   // the view direction in the mesh frame
        const rows = vertexRows(targets, press.vertex, sim.n);
        let gain = 0.0;
        for (let k = 0; k < sim.n; k++) {
          const rk = rows[k] * d.x + rows[sim.n + k] * d.y + rows[2 * sim.n + k] * d.z;
          gain += rk * rk;
        }
        const size = 2 * radius / Math.max(gain, 1e-300);
        sim.impulse(press.vertex, [size * d.x, size * d.y, size * d.z]);
      }
      press = null;
      controls.enabled = true;
      if (ev && canvas.hasPointerCapture(ev.pointerId)) canvas.releasePointerCapture(ev.pointerId);
    }
    canvas.addEventListener("pointerup", release);
    canvas.addEventListener("pointercancel", release);
    const controls = new OrbitControls(camera, canvas);
    controls.target.copy(centre);
    controls.update();

    addEventListener("resize", () => {
      camera.aspect = innerWidth / innerHeight;
      camera.updateProjectionMatrix();
      renderer.setSize(innerWidth, innerHeight);
    });

    const shade = new Shading(geom, targets);
    const clock = { last: performance.now(), debt: 0.0, paused: false };
    function frame(now) {
      requestAnimationFrame(frame);
      // real time, in whole steps, at most 1/15 s per frame (a slow machine plays slower, not unstably)
      clock.debt += Math.min((now - clock.last) / 1000, 1 / 15);
      clock.last = now;
      if (!clock.paused) {
        const steps = Math.floor(clock.debt / sim.dt + 1e-9);
        clock.debt -= steps * sim.dt;
        sim.step(steps);
      } else {
        clock.debt = 0;
      }
      for (let k = 0; k < sim.n; k++) mesh.morphTargetInfluences[k] = sim.osc.z[k];
      shade.update(sim.osc.z);
      renderer.render(scene, camera);
      player.frames += 1;
    }
    requestAnimationFrame(frame);

    Object.assign(player, {
      sim, mesh, camera, renderer, clock,
      // screen position (CSS pixels) and world position of a render vertex, as drawn now
      vertexScreen(v) {
        const p = mesh.localToWorld(new THREE.Vector3(...sim.vertexPosition(v))).project(camera);
        const r = canvas.getBoundingClientRect();
        return [r.left + (p.x + 1) / 2 * r.width, r.top + (1 - p.y) / 2 * r.height];
      },
      vertexWorld(v) { return mesh.localToWorld(new THREE.Vector3(...sim.vertexPosition(v))).toArray(); },
      cameraAxes() {
        const e = camera.matrixWorld.elements;
        return { right: [e[0], e[1], e[2]], up: [e[4], e[5], e[6]] };
      },
      ready: true,
    });
    const label = document.getElementById("info");
    if (label) {
      const hz = info.frequencies_hz.slice(0, sim.n).slice(0, 6).map((f) => f.toPrecision(3)).join(", ");
      label.textContent = `${sim.n} modes (${hz}${sim.n > 6 ? ", ..." : ""} Hz), step ${(1000 * dt).toPrecision(3)} ms` +
        (info.free ? " - free body: its elastic modes only" : "") +
        " | click: poke | drag: pull | drag the background: orbit | wheel: zoom";
    }
  }

  try {
    const bytes = base64Bytes(window.MODALDEF_GLB);
    const fail = (e) => { player.error = String(e); console.error("modaldef player:", e); };
    new GLTFLoader().parse(bytes.buffer, "", (gltf) => { try { start(gltf); } catch (e) { fail(e); } }, fail);
  } catch (e) {
    player.error = String(e);
    console.error("modaldef player:", e);
  }
})();
