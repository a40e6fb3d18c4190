// Stopy viewer: asks the service for a walk and draws it with WebGL (forward kinematics done here).
"use strict";

(() => {
  // ---------------------------------------------------------------- small math
  // Vectors are plain [x, y, z]; matrices are column-major Float32Array(16); quaternions [x, y, z, w].
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const length = (a) => Math.hypot(a[0], a[1], a[2]);
  const normalize = (a) => scale(a, 1 / (length(a) || 1));
  const DEG = Math.PI / 180;

  /** out[o..o+4] = a * b (apply b first), reading a at ia and b at ib. */
  function quatMulInto(out, o, a, ia, b, ib) {
    const ax = a[ia], ay = a[ia + 1], az = a[ia + 2], aw = a[ia + 3];
    const bx = b[ib], by = b[ib + 1], bz = b[ib + 2], bw = b[ib + 3];
    out[o] = aw * bx + ax * bw + ay * bz - az * by;
    out[o + 1] = aw * by - ax * bz + ay * bw + az * bx;
    out[o + 2] = aw * bz + ax * by - ay * bx + az * bw;
    out[o + 3] = aw * bw - ax * bx - ay * by - az * bz;
  }

  /** The vector v rotated by the unit quaternion q stored at q[i..i+4]. */
  function quatRotate(q, i, v) {
    const x = q[i], y = q[i + 1], z = q[i + 2], w = q[i + 3];
    // v + 2w (u × v) + 2 u × (u × v), u = (x, y, z)
    const tx = 2 * (y * v[2] - z * v[1]), ty = 2 * (z * v[0] - x * v[2]), tz = 2 * (x * v[1] - y * v[0]);
    return [
      v[0] + w * tx + (y * tz - z * ty),
      v[1] + w * ty + (z * tx - x * tz),
      v[2] + w * tz + (x * ty - y * tx),
    ];
  }

  function perspective(fovy, aspect, near, far) {
    const f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0]);
  }

  function lookAt(eye, target, up) {
    const z = normalize(sub(eye, target)), x = normalize(cross(up, z)), y = cross(z, x);
    return new Float32Array([
      x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
      -dot(x, eye), -dot(y, eye), -dot(z, eye), 1,
    ]);
  }

  function matMul(a, b) {
    const out = new Float32Array(16);
    for (let c = 0; c < 4; c++) {
      for (let r = 0; r < 4; r++) {
        let s = 0;
        for (let k = 0; k < 4; k++) s += a[k * 4 + r] * b[c * 4 + k];
        out[c * 4 + r] = s;
      }
    }
    return out;
  }

  /** A matrix whose columns are the basis vectors bx, by, bz and whose origin is `origin`. */
  function basisMatrix(bx, by, bz, origin) {
    return new Float32Array([...bx, 0, ...by, 0, ...bz, 0, ...origin, 1]);
  }

  /** Maps the unit cylinder (radius 1, y from 0 to 1) onto a bone from a to b of radius r. */
  function boneMatrix(a, b, r) {
    const axis = sub(b, a);
    const dir = normalize(axis);
    const helper = Math.abs(dir[1]) < 0.9 ? [0, 1, 0] : [1, 0, 0];
    const u = normalize(cross(helper, dir)), w = cross(dir, u);
    return basisMatrix(scale(u, r), axis, scale(w, r), a);
  }

  /** Uniform scale s about the origin, turned by yaw about +Y, then moved to p. */
  function placeMatrix(p, yaw, s) {
    const c = Math.cos(yaw), n = Math.sin(yaw);
    // yaw 0 keeps +Z; positive yaw turns +Z toward +X (counter-clockwise seen from above)
    return basisMatrix([c * s, 0, -n * s], [0, s, 0], [n * s, 0, c * s], p);
  }

  // ---------------------------------------------------------------- kinematics
  /** Global joint positions (F*J*3) and rotations (F*J*4) from a walk answer (local rotations). */
  function forwardKinematics(skeleton, rootPositions, rotations) {
    const joints = skeleton.joints, J = joints.length, F = rootPositions.length;
    const parents = joints.map((j) => j.parent);
    const gpos = new Float32Array(F * J * 3), grot = new Float64Array(F * J * 4);
    const local = new Float64Array(4);
    for (let f = 0; f < F; f++) {
      const frame = rotations[f];
      for (let j = 0; j < J; j++) {
        const q = frame[j], o = (f * J + j) * 4, p = parents[j];
        const n = Math.hypot(q[0], q[1], q[2], q[3]) || 1;
        local[0] = q[0] / n; local[1] = q[1] / n; local[2] = q[2] / n; local[3] = q[3] / n;
        if (p < 0) {
          grot.set(local, o);
          gpos.set(rootPositions[f], (f * J + j) * 3);
        } else {
          const po = (f * J + p) * 4;
          quatMulInto(grot, o, grot, po, local, 0);
          const v = quatRotate(grot, po, joints[j].offset);
          const pp = (f * J + p) * 3, jp = (f * J + j) * 3;
          gpos[jp] = gpos[pp] + v[0]; gpos[jp + 1] = gpos[pp + 1] + v[1]; gpos[jp + 2] = gpos[pp + 2] + v[2];
        }
      }
    }
    return { gpos, grot, F, J, parents };
  }

  // ---------------------------------------------------------------- terrain
  /** Height of a DESIGN heightfield at (x, z): bilinear between samples, clamped to the edge outside. */
  function terrainHeight(field, x, z) {
    if (!field) return 0;
    const h = field.heights, c = field.cell_m;
    const rows = h.length, cols = h[0].length;
    const fi = Math.min(Math.max((x - field.origin[0]) / c, 0), cols - 1);
    const fk = Math.min(Math.max((z - field.origin[1]) / c, 0), rows - 1);
    const i0 = Math.min(Math.floor(fi), Math.max(cols - 2, 0)), k0 = Math.min(Math.floor(fk), Math.max(rows - 2, 0));
    const i1 = Math.min(i0 + 1, cols - 1), k1 = Math.min(k0 + 1, rows - 1);
    const a = fi - i0, b = fk - k0;
    const top = h[k0][i0] * (1 - a) + h[k0][i1] * a, bottom = h[k1][i0] * (1 - a) + h[k1][i1] * a;
    return top * (1 - b) + bottom * b;
  }

  function heightfieldOf(terrain) {
    const field = terrain && terrain.heightfield;
    if (!field || !Array.isArray(field.heights) || !field.heights.length || !field.heights[0].length) return null;
    return field;
  }

  // ---------------------------------------------------------------- WebGL
  const VERTEX_SHADER = `
    attribute vec3 aPos; attribute vec3 aNormal; attribute vec4 aColor;
    uniform mat4 uViewProj; uniform mat4 uModel;
    varying vec3 vNormal; varying vec3 vWorld; varying vec4 vColor;
    void main() {
      vec4 world = uModel * vec4(aPos, 1.0);
      vWorld = world.xyz;
      vNormal = mat3(uModel) * aNormal;
      vColor = aColor;
      gl_Position = uViewProj * world;
    }`;
  const FRAGMENT_SHADER = `
    precision mediump float;
    varying vec3 vNormal; varying vec3 vWorld; varying vec4 vColor;
    uniform vec4 uColor; uniform float uLit; uniform vec3 uEye; uniform vec3 uFog; uniform float uFogFar;
    void main() {
      vec4 base = uColor * vColor;
      vec3 n = normalize(vNormal);
      if (!gl_FrontFacing) n = -n;
      float sun = max(dot(n, normalize(vec3(0.35, 1.0, 0.25))), 0.0);
      float sky = 0.5 + 0.5 * n.y;
      vec3 shaded = base.rgb * (0.28 + 0.22 * sky + 0.6 * sun);
      vec3 color = mix(base.rgb, shaded, uLit);
      float fog = clamp((length(vWorld - uEye) - 0.45 * uFogFar) / (0.55 * uFogFar), 0.0, 1.0);
      gl_FragColor = vec4(mix(color, uFog, fog), base.a);
    }`;

  class Renderer {
    constructor(canvas) {
      const options = { antialias: true, preserveDrawingBuffer: true };
      const gl = canvas.getContext("webgl", options) || canvas.getContext("experimental-webgl", options);
      if (!gl) throw new Error("this browser has no WebGL; the viewer needs it");
      this.gl = gl;
      this.canvas = canvas;
      this.program = this.link(VERTEX_SHADER, FRAGMENT_SHADER);
      gl.useProgram(this.program);
      const p = this.program;
      this.attr = { pos: gl.getAttribLocation(p, "aPos"), normal: gl.getAttribLocation(p, "aNormal"), color: gl.getAttribLocation(p, "aColor") };
      this.uni = {};
      for (const name of ["uViewProj", "uModel", "uColor", "uLit", "uEye", "uFog", "uFogFar"]) this.uni[name] = gl.getUniformLocation(p, name);
      gl.enable(gl.DEPTH_TEST);
      gl.enable(gl.BLEND);
      gl.blendFunc(gl.SRC_ALPHA, gl.ONE_MINUS_SRC_ALPHA);
      this.identity = basisMatrix([1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0]);
      this.sphere = this.mesh(sphereGeometry(14, 10));
      this.cylinder = this.mesh(cylinderGeometry(12));
      this.disk = this.mesh(diskGeometry(24, 0, 1, 1));
      // a sole: an ellipse ahead of the ankle's ground point (heel 6 cm behind, toe 19 cm ahead)
      this.sole = this.mesh(diskGeometry(20, 0.065, 0.05, 0.125));
      this.fog = [0.114, 0.129, 0.153];
    }

    link(vsSource, fsSource) {
      const gl = this.gl;
      const compile = (type, source) => {
        const shader = gl.createShader(type);
        gl.shaderSource(shader, source);
        gl.compileShader(shader);
        if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(shader));
        return shader;
      };
      const program = gl.createProgram();
      gl.attachShader(program, compile(gl.VERTEX_SHADER, vsSource));
      gl.attachShader(program, compile(gl.FRAGMENT_SHADER, fsSource));
      gl.linkProgram(program);
      if (!gl.getProgramParameter(program, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(program));
      return program;
    }

    /** Upload {positions, normals?, colors?, mode?} (non-indexed) as a drawable mesh. */
    mesh(geometry) {
      const gl = this.gl;
      const buffer = (data) => {
        if (!data) return null;
        const b = gl.createBuffer();
        gl.bindBuffer(gl.ARRAY_BUFFER, b);
        gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(data), gl.STATIC_DRAW);
        return b;
      };
      return {
        positions: buffer(geometry.positions),
        normals: buffer(geometry.normals),
        colors: buffer(geometry.colors),
        count: geometry.positions.length / 3,
        mode: geometry.mode === "lines" ? gl.LINES : gl.TRIANGLES,
      };
    }

    dispose(mesh) {
      if (!mesh) return;
      for (const b of [mesh.positions, mesh.normals, mesh.colors]) if (b) this.gl.deleteBuffer(b);
    }

    begin(viewProj, eye, fogFar) {
      const gl = this.gl, canvas = this.canvas;
      gl.viewport(0, 0, canvas.width, canvas.height);
      gl.clearColor(this.fog[0], this.fog[1], this.fog[2], 1);
      gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      gl.uniformMatrix4fv(this.uni.uViewProj, false, viewProj);
      gl.uniform3fv(this.uni.uEye, eye);
      gl.uniform3fv(this.uni.uFog, this.fog);
      gl.uniform1f(this.uni.uFogFar, fogFar);
    }

    draw(mesh, model, color, lit = true) {
      const gl = this.gl, a = this.attr;
      const bind = (loc, buf, size, fallback) => {
        if (loc < 0) return;
        if (buf) {
          gl.bindBuffer(gl.ARRAY_BUFFER, buf);
          gl.enableVertexAttribArray(loc);
          gl.vertexAttribPointer(loc, size, gl.FLOAT, false, 0, 0);
        } else {
          gl.disableVertexAttribArray(loc);
          gl.vertexAttrib4f(loc, ...fallback);
        }
      };
      bind(a.pos, mesh.positions, 3, [0, 0, 0, 1]);
      bind(a.normal, mesh.normals, 3, [0, 1, 0, 0]);
      bind(a.color, mesh.colors, 4, [1, 1, 1, 1]);
      gl.uniformMatrix4fv(this.uni.uModel, false, model || this.identity);
      gl.uniform4fv(this.uni.uColor, color);
      gl.uniform1f(this.uni.uLit, lit ? 1 : 0);
      gl.drawArrays(mesh.mode, 0, mesh.count);
    }
  }

  function sphereGeometry(segments, rings) {
    const positions = [], normals = [];
    const point = (i, k) => {
      const theta = (k / rings) * Math.PI, phi = (i / segments) * 2 * Math.PI;
      return [Math.sin(theta) * Math.cos(phi), Math.cos(theta), Math.sin(theta) * Math.sin(phi)];
    };
    for (let k = 0; k < rings; k++) {
      for (let i = 0; i < segments; i++) {
        const quad = [point(i, k), point(i, k + 1), point(i + 1, k + 1), point(i, k), point(i + 1, k + 1), point(i + 1, k)];
        for (const p of quad) { positions.push(...p); normals.push(...p); }
      }
    }
    return { positions, normals };
  }

  function cylinderGeometry(segments) {
    const positions = [], normals = [];
    for (let i = 0; i < segments; i++) {
      const a0 = (i / segments) * 2 * Math.PI, a1 = ((i + 1) / segments) * 2 * Math.PI;
      const n0 = [Math.cos(a0), 0, Math.sin(a0)], n1 = [Math.cos(a1), 0, Math.sin(a1)];
      const quad = [[n0, 0], [n0, 1], [n1, 1], [n0, 0], [n1, 1], [n1, 0]];
      for (const [n, y] of quad) { positions.push(n[0], y, n[2]); normals.push(...n); }
    }
    return { positions, normals };
  }

  /** A flat ellipse in the XZ plane centred at (0, 0, cz) with half-axes rx, rz, facing +Y. */
  function diskGeometry(segments, cz, rx, rz) {
    const positions = [], normals = [];
    for (let i = 0; i < segments; i++) {
      const a0 = (i / segments) * 2 * Math.PI, a1 = ((i + 1) / segments) * 2 * Math.PI;
      positions.push(0, 0, cz, rx * Math.cos(a1), 0, cz + rz * Math.sin(a1), rx * Math.cos(a0), 0, cz + rz * Math.sin(a0));
      normals.push(0, 1, 0, 0, 1, 0, 0, 1, 0);
    }
    return { positions, normals };
  }

  /** The heightfield as lit triangles tinted by height, and its cell lines. Beyond its samples the
   *  ground keeps the edge heights (DESIGN: clamped outside), so the mesh reaches past the footprints. */
  function terrainGeometry(field, bounds) {
    const h = field.heights, c = field.cell_m, [x0, z0] = field.origin;
    const rows = h.length, cols = h[0].length;
    // a coarser stride for huge fields keeps the mesh near 250k cells
    const stride = Math.max(1, Math.ceil(Math.sqrt((rows * cols) / 250000)));
    const axis = (origin, count, lo, hi) => {
      const index = [], coord = [];
      const pad = 3;
      if (lo - pad < origin) { index.push(0); coord.push(lo - pad); }
      for (let i = 0; i < count; i += stride) { index.push(i); coord.push(origin + i * c); }
      if ((count - 1) % stride) { index.push(count - 1); coord.push(origin + (count - 1) * c); }
      if (hi + pad > origin + (count - 1) * c) { index.push(count - 1); coord.push(hi + pad); }
      return { index, coord };
    };
    const X = axis(x0, cols, bounds.min[0], bounds.max[0]), Z = axis(z0, rows, bounds.min[2], bounds.max[2]);
    const height = (i, k) => h[Z.index[k]][X.index[i]];
    let lo = Infinity, hi = -Infinity;
    for (const row of h) for (const v of row) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    const span = Math.max(hi - lo, 1e-6);
    const nx = X.coord.length, nz = Z.coord.length;
    const vertex = (i, k) => [X.coord[i], height(i, k), Z.coord[k]];
    const normal = (i, k) => {
      const i0 = Math.max(i - 1, 0), i1 = Math.min(i + 1, nx - 1), k0 = Math.max(k - 1, 0), k1 = Math.min(k + 1, nz - 1);
      const dx = (height(i1, k) - height(i0, k)) / (X.coord[i1] - X.coord[i0] || 1);
      const dz = (height(i, k1) - height(i, k0)) / (Z.coord[k1] - Z.coord[k0] || 1);
      return normalize([-dx, 1, -dz]);
    };
    const tint = (i, k) => {
      const t = (height(i, k) - lo) / span;
      return [0.30 + 0.22 * t, 0.36 + 0.16 * t, 0.30 + 0.08 * t, 1];
    };
    const positions = [], normals = [], colors = [];
    for (let k = 0; k + 1 < nz; k++) {
      for (let i = 0; i + 1 < nx; i++) {
        for (const [a, b] of [[i, k], [i, k + 1], [i + 1, k + 1], [i, k], [i + 1, k + 1], [i + 1, k]]) {
          positions.push(...vertex(a, b)); normals.push(...normal(a, b)); colors.push(...tint(a, b));
        }
      }
    }
    // sample lines about every half metre, so a fine field does not turn into a solid mesh of lines
    const every = Math.max(1, Math.round(0.5 / (c * stride)));
    const lines = [];
    for (let k = 0; k < nz; k += every) for (let i = 0; i + 1 < nx; i++) lines.push(...vertex(i, k), ...vertex(i + 1, k));
    for (let i = 0; i < nx; i += every) for (let k = 0; k + 1 < nz; k++) lines.push(...vertex(i, k), ...vertex(i, k + 1));
    return {
      surface: { positions, normals, colors },
      lines: { positions: lines, mode: "lines" },
    };
  }

  /** A flat ground: a plane and grid lines every 0.5 m (every 2 m brighter) around the given bounds. */
  function groundGeometry(bounds) {
    const pad = 6;
    const x0 = Math.floor(bounds.min[0] - pad), x1 = Math.ceil(bounds.max[0] + pad);
    const z0 = Math.floor(bounds.min[2] - pad), z1 = Math.ceil(bounds.max[2] + pad);
    const plane = {
      positions: [x0, 0, z0, x0, 0, z1, x1, 0, z1, x0, 0, z0, x1, 0, z1, x1, 0, z0],
      normals: new Array(18).fill(0).map((_, i) => (i % 3 === 1 ? 1 : 0)),
    };
    const positions = [], colors = [];
    const minor = [0.32, 0.36, 0.41, 1], major = [0.48, 0.53, 0.6, 1];
    for (let x = x0; x <= x1 + 1e-9; x += 0.5) {
      const col = Math.abs(x % 2) < 1e-9 ? major : minor;
      positions.push(x, 0, z0, x, 0, z1); colors.push(...col, ...col);
    }
    for (let z = z0; z <= z1 + 1e-9; z += 0.5) {
      const col = Math.abs(z % 2) < 1e-9 ? major : minor;
      positions.push(x0, 0, z, x1, 0, z); colors.push(...col, ...col);
    }
    return { plane, lines: { positions, colors, mode: "lines" } };
  }

  // ---------------------------------------------------------------- page state
  const $ = (id) => document.getElementById(id);
  const ui = {
    canvas: $("view"), library: $("library"), libraryInfo: $("library-info"), course: $("course"),
    loadCourse: $("load-course"), footsteps: $("footsteps"), walk: $("walk"), clear: $("clear"),
    footLocking: $("foot-locking"), autoWalk: $("auto-walk"), follow: $("follow"), play: $("play"),
    scrub: $("scrub"), time: $("time"), timeline: $("timeline"), metrics: $("metrics").tBodies[0], stepsInfo: $("steps-info"),
    status: $("status"),
  };
  const COLORS = {
    left: [0.24, 0.55, 0.99, 1], right: [0.94, 0.55, 0.23, 1], body: [0.86, 0.87, 0.89, 1],
    joint: [0.98, 0.98, 0.98, 1], path: [0.75, 0.78, 0.82, 0.55], shadow: [0, 0, 0, 0.28],
    ground: [0.17, 0.19, 0.22, 1], terrainLines: [0.1, 0.12, 0.13, 0.35],
  };

  const state = {
    course: null, // the parsed course the footprints are drawn from
    walk: null, // the last walk answer
    fk: null,
    walkCourse: null, // the course that walk answered
    time: 0,
    playing: true,
    lastTick: null,
    walkToken: 0,
    courseToken: 0, // bumped by every course pick, path clear, footstep laid on the ground and walk of the text box:
    // a course load older than the last of them is dropped
    camera: { yaw: 0.9, pitch: 0.38, distance: 6, target: [0, 0.9, 0] },
    scene: { ground: null, terrain: null, path: null, boundsKey: "" },
    libraries: [],
    sceneVersion: 0, // bumped whenever the footprints, the ground or the walk change
    drawnView: "",
  };
  let renderer;

  function setStatus(message, kind = "info") {
    ui.status.textContent = message;
    ui.status.className = kind;
  }

  async function getJSON(url, options) {
    const response = await fetch(url, options);
    let body = null;
    try { body = await response.json(); } catch (_) { body = null; }
    if (!response.ok) {
      const error = new Error(describeError(body) || `${response.status} ${response.statusText}`);
      error.status = response.status;
      throw error;
    }
    return body;
  }

  /** A readable line per problem from a FastAPI / Stopy error body. */
  function describeError(body) {
    if (!body) return "";
    const detail = body.detail !== undefined ? body.detail : body.errors || body;
    if (typeof detail === "string") return detail;
    const items = Array.isArray(detail) ? detail : Array.isArray(detail.errors) ? detail.errors : [detail];
    return items.map((e) => {
      if (typeof e === "string") return e;
      const where = [];
      if (e.footstep !== undefined && e.footstep !== null) where.push(`footstep ${e.footstep}`);
      if (e.field) where.push(e.field);
      else if (Array.isArray(e.loc)) where.push(e.loc.filter((part) => part !== "body").join("."));
      return (where.length ? where.join(" ") + ": " : "") + (e.message || e.msg || JSON.stringify(e));
    }).join("\n");
  }

  // ---------------------------------------------------------------- the course editor
  /** The course in the text box: `{footsteps, fps?, terrain?}` or a bare list of footsteps. */
  function parseCourse() {
    const text = ui.footsteps.value.trim();
    if (!text) return { footsteps: [] };
    let value;
    try { value = JSON.parse(text); } catch (e) { throw new Error(`footsteps JSON does not parse: ${e.message}`); }
    const course = Array.isArray(value) ? { footsteps: value } : value;
    if (!course || !Array.isArray(course.footsteps)) throw new Error("footsteps JSON needs a 'footsteps' list");
    course.footsteps.forEach((s, i) => {
      const p = s && s.position;
      if (!Array.isArray(p) || p.length !== 3 || !p.every((v, k) => Number.isFinite(v) || (k === 1 && v === null))) {
        throw new Error(`footstep ${i}: position must be [x, y, z] numbers (y may be null: on the ground)`);
      }
    });
    return course;
  }

  /** Where a footstep stands: its position, with a null height taken from the terrain (0 without one). */
  function groundPoint(step, field) {
    const [x, y, z] = step.position;
    return [x, y === null ? terrainHeight(field, x, z) : y, z];
  }

  /** Writes a course back, one footstep a line so a long path stays readable. */
  function showCourse(course) {
    const { footsteps, ...rest } = course;
    const lines = footsteps.map((s) => "    " + JSON.stringify(s));
    let text = '{\n  "footsteps": [\n' + lines.join(",\n") + "\n  ]";
    for (const [key, value] of Object.entries(rest)) text += `,\n  ${JSON.stringify(key)}: ${JSON.stringify(value)}`;
    ui.footsteps.value = text + "\n}\n";
    setCourse(course);
  }

  function setCourse(course) {
    state.course = course;
    rebuildScene();
  }

  function footprintsBounds(course) {
    const min = [Infinity, Infinity, Infinity], max = [-Infinity, -Infinity, -Infinity];
    const field = heightfieldOf(course.terrain);
    for (const s of course.footsteps) {
      const p = groundPoint(s, field);
      for (let a = 0; a < 3; a++) { min[a] = Math.min(min[a], p[a]); max[a] = Math.max(max[a], p[a]); }
    }
    if (!course.footsteps.length) return { min: [-2, 0, -2], max: [2, 0, 2] };
    return { min, max };
  }

  function rebuildScene() {
    state.sceneVersion++;
    const course = state.course || { footsteps: [] };
    const field = heightfieldOf(course.terrain);
    const scene = state.scene;
    const bounds = footprintsBounds(course);
    // rebuild the ground only when it has to grow or the terrain changed
    const key = [bounds.min, bounds.max].map((v) => v.map((x) => Math.round(x / 2)).join(",")).join(";") +
      (field ? JSON.stringify(field) : "");
    if (key !== scene.boundsKey) {
      for (const part of [scene.ground, scene.terrain]) if (part) { renderer.dispose(part.surface); renderer.dispose(part.lines); }
      scene.ground = scene.terrain = null;
      if (field) {
        const g = terrainGeometry(field, bounds);
        scene.terrain = { surface: renderer.mesh(g.surface), lines: renderer.mesh(g.lines) };
      } else {
        const g = groundGeometry(bounds);
        scene.ground = { surface: renderer.mesh(g.plane), lines: renderer.mesh(g.lines) };
      }
      scene.boundsKey = key;
    }
    renderer.dispose(scene.path);
    const line = [];
    course.footsteps.forEach((s, i) => { if (i) line.push(...groundPoint(course.footsteps[i - 1], field), ...groundPoint(s, field)); });
    scene.path = line.length ? renderer.mesh({ positions: line.map((v, i) => (i % 3 === 1 ? v + 0.01 : v)), mode: "lines" }) : null;
  }

  function frameCourse(course) {
    const b = footprintsBounds(course);
    const centre = scale(add(b.min, b.max), 0.5);
    const extent = Math.max(b.max[0] - b.min[0], b.max[2] - b.min[2], 2);
    state.camera.target = [centre[0], centre[1] + 0.9, centre[2]];
    state.camera.distance = Math.min(Math.max(extent * 0.9, 4.5), 60);
  }

  async function loadCourse(name) {
    if (!name) return;
    const token = ++state.courseToken;
    try {
      const course = await getJSON(`/v1/courses/${encodeURIComponent(name)}`);
      if (token !== state.courseToken) return; // another course was picked, or the path cleared, meanwhile
      state.freshPath = false;
      showCourse(course);
      frameCourse(course);
      await requestWalk();
    } catch (e) {
      if (token === state.courseToken) setStatus(`course ${name}: ${e.message}`, "error");
    }
  }

  /** A straight eight-step path, for a server without example courses. */
  function straightCourse() {
    const footsteps = [];
    for (let i = 0; i < 8; i++) {
      const foot = i % 2 ? "right" : "left";
      footsteps.push({ foot, position: [foot === "left" ? 0.1 : -0.1, 0, 0.35 * i], yaw_deg: 0 });
    }
    return { footsteps, fps: 60 };
  }

  // ---------------------------------------------------------------- walking
  async function requestWalk(options = {}) {
    const token = ++state.walkToken; // first: a walk still in flight is dropped, whatever this request comes to
    const refuse = (message, kind = "error") => { // no walk: none is shown over these footprints
      setStatus(message, kind);
      dropWalk();
      $("metrics").classList.add("stale"); // what is still listed belongs to the previous walk
      document.body.dataset.walkState = kind === "error" ? "error" : "idle";
      document.body.dataset.walkId = String(token);
    };
    let course;
    try { course = parseCourse(); } catch (e) { refuse(e.message); return; }
    if (typeof course.foot_locking === "boolean") {
      // the checkbox is the one switch: a pasted course's own goes into it (the checkbox overrode it unsaid);
      // one that is no true or false goes to the service, which says what is wrong with it
      const { foot_locking: given, ...rest } = course;
      ui.footLocking.checked = given;
      course = rest;
      showCourse(course);
    }
    if ("format" in course && course.format !== "json") {
      refuse(`format ${JSON.stringify(course.format)}: the viewer shows walks asked for as "json"; remove it`);
      return;
    }
    setCourse(course);
    const library = ui.library.value;
    if (!library) { refuse("no library to walk with"); return; }
    if (course.footsteps.length < 3) {
      refuse(`${course.footsteps.length} footstep(s): a walk needs at least 3 — click on the ground to add more`, "info");
      return;
    }
    document.body.dataset.walkState = "loading";
    setStatus("walking…");
    const request = {
      ...course, // any other key goes too, for the server to refuse by name (it walked as if it were not there)
      fps: course.fps ?? 60, // (a given 0 is the server's to refuse, not 60 in its place)
      format: "json",
      foot_locking: "foot_locking" in course ? course.foot_locking : ui.footLocking.checked,
    };
    const started = performance.now();
    try {
      const walk = await getJSON(`/v1/libraries/${encodeURIComponent(library)}/walk`, {
        method: "POST",
        headers: { "Content-Type": "application/json" },
        body: JSON.stringify(request),
      });
      if (token !== state.walkToken) return; // a newer request has been sent meanwhile
      showWalk(walk, course, options);
      $("metrics").classList.remove("stale");
      setStatus(`${walk.frame_count} frames at ${walk.fps} fps in ${Math.round(performance.now() - started)} ms`);
      document.body.dataset.walkState = "ready";
    } catch (e) {
      if (token !== state.walkToken) return;
      setStatus(`walk refused: ${e.message}`, "error");
      dropWalk(); // (the last walk went on over the refused course's footprints)
      document.body.dataset.walkState = "error";
      $("metrics").classList.add("stale"); // what is still listed belongs to the previous walk
    }
    document.body.dataset.walkId = String(token);
  }

  /** The footsteps are now `course`: a walk shown, or on its way, of other footsteps is dropped (it went on, or
   *  came, over footprints it did not walk). Returns whether one was. */
  function dropWalkOf(course) {
    const loading = document.body.dataset.walkState === "loading";  // (its course is the one shown now)
    if (!(state.walk || loading) || JSON.stringify(course) === JSON.stringify(loading ? state.course : state.walkCourse)) {
      return false;
    }
    state.walkToken++;
    document.body.dataset.walkId = String(state.walkToken);
    dropWalk();
    $("metrics").classList.add("stale");
    setStatus("footsteps edited: Walk to walk them", "info");
    document.body.dataset.walkState = "idle";
    return true;
  }

  /** No walk on show: its figure goes (the footprints stay), and playback with it. */
  function dropWalk() {
    state.walk = state.fk = null;
    state.sceneVersion++;
    ui.scrub.disabled = ui.play.disabled = true;
    ui.timeline.replaceChildren(); // (its steps were the dropped walk's)
    ui.time.textContent = "no walk";
  }

  function showWalk(walk, course, options) {
    state.sceneVersion++;
    state.walk = walk;
    state.walkCourse = course;
    state.fk = forwardKinematics(walk.skeleton, walk.root_positions, walk.rotations);
    state.radius = boneRadius(walk.skeleton);
    ui.scrub.max = String(Math.max(walk.frame_count - 1, 0));
    ui.scrub.disabled = ui.play.disabled = false;
    let start = 0;
    if (options.fromFootstep !== undefined) {
      const step = walk.steps.find((s) => s.footstep === options.fromFootstep);
      if (step) start = step.start_frame / walk.fps;
    }
    state.time = start;
    setPlaying(true);
    showMetrics(walk.metrics || {});
    showTimeline(walk);
    const clamped = walk.steps.filter((s) => s.clamped).length;
    ui.stepsInfo.textContent = `${walk.steps.length} steps` + (clamped ? `, ${clamped} clamped to the library's range` : "");
  }

  /** One bar per step along the clip, coloured by the swing foot. */
  function showTimeline(walk) {
    const last = Math.max(walk.frame_count - 1, 1);
    ui.timeline.replaceChildren(...walk.steps.map((step) => {
      const bar = document.createElement("span");
      bar.className = `${step.foot}${step.clamped ? " clamped" : ""}`;
      bar.style.left = `${(100 * step.start_frame) / last}%`;
      bar.style.width = `${(100 * Math.max(step.end_frame - step.start_frame, 1)) / last}%`;
      const params = Object.entries(step.params || {}).map(([k, v]) => `${k} ${typeof v === "number" ? v.toFixed(3) : v}`);
      bar.title = `footstep ${step.footstep} (${step.foot}), frames ${step.start_frame}–${step.end_frame}` +
        (params.length ? `\n${params.join(", ")}` : "") + (step.clamped ? "\nclamped to the library's range" : "");
      return bar;
    }));
  }

  /** Capsule radius scaled to the character's rest height (1.75 m gets 2.2 cm). */
  function boneRadius(skeleton) {
    const ys = [];
    skeleton.joints.forEach((j, i) => { ys.push((j.parent < 0 ? 0 : ys[j.parent]) + (i ? j.offset[1] : 0)); });
    const height = Math.max(...ys) - Math.min(...ys);
    return 0.022 * Math.min(Math.max(height / 1.6, 0.3), 3);
  }

  function flattenMetrics(metrics, prefix = "", out = []) {
    for (const [key, value] of Object.entries(metrics)) {
      const name = prefix ? `${prefix}.${key}` : key;
      if (value === null || ["number", "boolean", "string"].includes(typeof value)) out.push([name, value]);
      else if (value && typeof value === "object" && !Array.isArray(value)) flattenMetrics(value, name, out);
    }
    return out;
  }

  function formatMetric(name, value) {
    if (value === null) return "—";
    if (typeof value !== "number") return String(value);
    const leaf = name.split(".").pop();
    if (/_deg_s$/.test(leaf)) return `${value.toFixed(1)} °/s`; // before _s: degrees per second, not seconds
    if (/_m$/.test(leaf)) return `${(value * 100).toFixed(2)} cm`;
    if (/_deg$/.test(leaf)) return `${value.toFixed(2)}°`;
    if (/_s$/.test(leaf)) return `${value.toFixed(3)} s`;
    if (Number.isInteger(value)) return String(value);
    return value.toPrecision(4);
  }

  function showMetrics(metrics) {
    const rows = flattenMetrics(metrics);
    const isKey = (name) => /footprint|skate/i.test(name);
    rows.sort((a, b) => Number(isKey(b[0])) - Number(isKey(a[0])));
    ui.metrics.replaceChildren(...rows.map(([name, value]) => {
      const tr = document.createElement("tr");
      tr.dataset.metric = name;
      if (isKey(name)) tr.className = "key-metric";
      const label = document.createElement("td");
      label.textContent = name.replace(/_(deg_s|m|deg|s|cm|mm)$/, "").replace(/(_(deg_s|m|deg|s|cm|mm))?\./g, " · ").replace(/_/g, " ");
      const cell = document.createElement("td");
      cell.className = "value";
      cell.id = "metric-" + name.replace(/[^A-Za-z0-9_-]/g, "-");
      cell.dataset.metric = name;
      cell.dataset.value = JSON.stringify(value); // the exact number the API sent
      cell.textContent = formatMetric(name, value);
      tr.append(label, cell);
      return tr;
    }));
  }

  function setPlaying(playing) {
    state.playing = playing;
    state.lastTick = null;
    ui.play.textContent = playing ? "Pause" : "Play";
  }

  // ---------------------------------------------------------------- clicking on the ground
  /** Camera position and the view basis for the current orbit. */
  function cameraPose() {
    const c = state.camera;
    const dir = [Math.cos(c.pitch) * Math.sin(c.yaw), Math.sin(c.pitch), Math.cos(c.pitch) * Math.cos(c.yaw)];
    return { eye: add(c.target, scale(dir, c.distance)), target: c.target };
  }

  const FOV = 45 * DEG;

  /** Heading (degrees, 0 = +Z, counter-clockwise) the camera looks along. */
  function cameraHeading() {
    const c = state.camera;
    return Math.atan2(-Math.sin(c.yaw), -Math.cos(c.yaw)) / DEG;
  }

  /** Page coordinates where a world point shows in the view (the inverse of pickGround). */
  function screenPoint(p) {
    const rect = ui.canvas.getBoundingClientRect();
    const { eye, target } = cameraPose();
    const m = matMul(perspective(FOV, rect.width / rect.height, 0.05, 500), lookAt(eye, target, [0, 1, 0]));
    const x = m[0] * p[0] + m[4] * p[1] + m[8] * p[2] + m[12], y = m[1] * p[0] + m[5] * p[1] + m[9] * p[2] + m[13];
    const w = m[3] * p[0] + m[7] * p[1] + m[11] * p[2] + m[15];
    return [rect.left + ((x / w + 1) / 2) * rect.width, rect.top + ((1 - y / w) / 2) * rect.height];
  }

  function pickGround(clientX, clientY) {
    const rect = ui.canvas.getBoundingClientRect();
    const nx = ((clientX - rect.left) / rect.width) * 2 - 1, ny = 1 - ((clientY - rect.top) / rect.height) * 2;
    const { eye, target } = cameraPose();
    const forward = normalize(sub(target, eye)), right = normalize(cross(forward, [0, 1, 0])), up = cross(right, forward);
    const t = Math.tan(FOV / 2), aspect = rect.width / rect.height;
    const ray = normalize(add(forward, add(scale(right, nx * t * aspect), scale(up, ny * t))));
    const field = heightfieldOf(state.course && state.course.terrain);
    const above = (s) => eye[1] + ray[1] * s - terrainHeight(field, eye[0] + ray[0] * s, eye[2] + ray[2] * s);
    // march along the ray until it passes under the ground, then bisect
    let s0 = 0, s1 = null;
    const stepLength = Math.max(state.camera.distance / 200, 0.02);
    for (let s = stepLength; s < 400; s += stepLength) { if (above(s) <= 0) { s1 = s; break; } s0 = s; }
    if (s1 === null) return null;
    for (let i = 0; i < 30; i++) { const m = (s0 + s1) / 2; if (above(m) > 0) s0 = m; else s1 = m; }
    const p = add(eye, scale(ray, s1));
    return [p[0], terrainHeight(field, p[0], p[2]), p[2]];
  }

  function appendFootstep(point) {
    let course;
    try { course = parseCourse(); } catch (e) { setStatus(e.message, "error"); return; }
    const steps = course.footsteps, n = steps.length;
    const foot = n ? (steps[n - 1].foot === "left" ? "right" : "left") : "left";
    const round = (v, k) => Math.round(v * k) / k;
    if (n === 0) state.freshPath = true;
    // heading along the path: from the same foot's last print toward the new one; until there is
    // such a print, the direction the camera looks in
    let yaw = cameraHeading();
    if (n >= 2) {
      const from = steps[n - 2].position;
      yaw = Math.hypot(point[0] - from[0], point[2] - from[2]) > 0.01
        ? Math.atan2(point[0] - from[0], point[2] - from[2]) / DEG : steps[n - 1].yaw_deg || 0;
    } else if (n === 1) yaw = steps[0].yaw_deg || 0;
    yaw = round(yaw, 10);
    // on a path laid out from nothing, the third print tells the way: the first two face it too
    if (n === 2 && state.freshPath) steps[0].yaw_deg = steps[1].yaw_deg = yaw;
    steps.push({ foot, position: point.map((v) => round(v, 1000)), yaw_deg: yaw });
    state.courseToken++; // (a course still loading would replace this path)
    if (ui.autoWalk.checked && steps.length >= 3) {
      showCourse(course);
      requestWalk({ fromFootstep: Math.max(steps.length - 3, 2) });
    } else {
      const dropped = dropWalkOf(course);
      showCourse(course);
      if (!dropped) setStatus(`footstep ${n} (${foot}) added`);
    }
  }

  function installControls() {
    const canvas = ui.canvas, cam = state.camera;
    let drag = null;
    canvas.addEventListener("contextmenu", (e) => e.preventDefault());
    canvas.addEventListener("pointerdown", (e) => {
      drag = { x: e.clientX, y: e.clientY, moved: false, pan: e.button === 2 || e.shiftKey, button: e.button };
      canvas.setPointerCapture(e.pointerId);
    });
    canvas.addEventListener("pointermove", (e) => {
      if (!drag) return;
      const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      if (!drag.moved && Math.hypot(dx, dy) < 4) return;
      drag.moved = true;
      canvas.classList.add("dragging");
      drag.x = e.clientX; drag.y = e.clientY;
      if (drag.pan) {
        const k = cam.distance * 0.0016;
        const right = [Math.cos(cam.yaw), 0, -Math.sin(cam.yaw)], back = [Math.sin(cam.yaw), 0, Math.cos(cam.yaw)];
        cam.target = add(cam.target, add(scale(right, -dx * k), scale(back, -dy * k)));
        ui.follow.checked = false;
      } else {
        cam.yaw -= dx * 0.008;
        cam.pitch = Math.min(Math.max(cam.pitch + dy * 0.006, 0.03), 1.5);
      }
    });
    canvas.addEventListener("pointerup", (e) => {
      if (drag && !drag.moved && drag.button === 0 && !drag.pan) {
        const point = pickGround(e.clientX, e.clientY);
        if (point) appendFootstep(point);
      }
      drag = null;
      canvas.classList.remove("dragging");
    });
    canvas.addEventListener("wheel", (e) => {
      e.preventDefault();
      cam.distance = Math.min(Math.max(cam.distance * Math.exp(e.deltaY * 0.0012), 0.6), 150);
    }, { passive: false });

    ui.play.addEventListener("click", () => setPlaying(!state.playing));
    ui.scrub.addEventListener("input", () => {
      if (state.walk) state.time = Number(ui.scrub.value) / state.walk.fps;
    });
    ui.walk.addEventListener("click", () => { state.courseToken++; requestWalk(); });
    // Space plays and pauses wherever the focus is but in a text box or a list (a focused button or checkbox took
    // it: Walk walked again); its key-up too, as that is when a button or checkbox acts on it
    const spaceToggles = (e) => e.code === "Space" && !e.target.closest("textarea, select, input[type=text]");
    document.addEventListener("keydown", (e) => {
      if (!spaceToggles(e)) return;
      e.preventDefault();
      if (state.walk && !e.repeat) setPlaying(!state.playing);
    });
    document.addEventListener("keyup", (e) => { if (spaceToggles(e)) e.preventDefault(); });
    ui.loadCourse.addEventListener("click", () => loadCourse(ui.course.value));
    ui.course.addEventListener("change", () => loadCourse(ui.course.value));
    ui.library.addEventListener("change", () => { describeLibrary(); requestWalk(); });
    ui.footLocking.addEventListener("change", () => requestWalk());
    ui.footsteps.addEventListener("change", () => {
      let course;
      try { course = parseCourse(); } catch (e) { setStatus(e.message, "error"); return; }
      state.courseToken++; // (a course still loading would replace the edit)
      dropWalkOf(course);
      setCourse(course);
    });
    ui.clear.addEventListener("click", () => {
      let course = {};
      try { course = parseCourse(); } catch (_) { /* start over from nothing */ }
      dropWalk();
      state.walkToken++;
      state.courseToken++; // a course still loading would fill the path again
      document.body.dataset.walkState = "idle";
      ui.metrics.replaceChildren();
      ui.stepsInfo.textContent = "";
      const fresh = { footsteps: [], fps: course.fps || 60 };
      if (course.terrain) fresh.terrain = course.terrain;
      showCourse(fresh);
      setStatus("path cleared: click on the ground to lay out footsteps");
    });
  }

  // ---------------------------------------------------------------- drawing
  /** Joint positions at time t, linearly between the two nearest frames. */
  function poseAt(t) {
    const { gpos, grot, F, J } = state.fk;
    const f = Math.min(Math.max(t * state.walk.fps, 0), F - 1);
    const f0 = Math.min(Math.floor(f), Math.max(F - 2, 0)), f1 = Math.min(f0 + 1, F - 1), a = f - f0;
    const positions = [];
    for (let j = 0; j < J; j++) {
      const i0 = (f0 * J + j) * 3, i1 = (f1 * J + j) * 3;
      positions.push([0, 1, 2].map((k) => gpos[i0 + k] * (1 - a) + gpos[i1 + k] * a));
    }
    return { positions, rotations: grot, rotationBase: Math.round(f) * J * 4, frame: Math.round(f) };
  }

  function sideOf(name) {
    if (/left/i.test(name) || /^L[A-Z_]/.test(name)) return "left";
    if (/right/i.test(name) || /^R[A-Z_]/.test(name)) return "right";
    return "";
  }

  function drawCharacter(pose) {
    const joints = state.walk.skeleton.joints, r = state.radius;
    const hasChild = new Array(joints.length).fill(false);
    joints.forEach((j) => { if (j.parent >= 0) hasChild[j.parent] = true; });
    const tint = (name) => {
      const side = sideOf(name);
      if (!side) return COLORS.body;
      const c = COLORS[side];
      return [0.55 * c[0] + 0.45 * COLORS.body[0], 0.55 * c[1] + 0.45 * COLORS.body[1], 0.55 * c[2] + 0.45 * COLORS.body[2], 1];
    };
    joints.forEach((joint, j) => {
      const p = pose.positions[j];
      if (joint.parent >= 0) {
        const q = pose.positions[joint.parent];
        if (length(sub(p, q)) > 1e-4) renderer.draw(renderer.cylinder, boneMatrix(q, p, r), tint(joint.name));
      }
      renderer.draw(renderer.sphere, placeMatrix(p, 0, r * 1.35), COLORS.joint);
      if (!hasChild[j] && /head/i.test(joint.name)) {
        const up = quatRotate(pose.rotations, pose.rotationBase + j * 4, [0, r * 4, 0]);
        renderer.draw(renderer.sphere, placeMatrix(add(p, up), 0, r * 4.6), COLORS.body);
      }
    });
    // a soft shadow on the ground under the hips
    const root = pose.positions[0];
    const field = heightfieldOf(state.walkCourse && state.walkCourse.terrain);
    renderer.draw(renderer.disk, placeMatrix([root[0], terrainHeight(field, root[0], root[2]) + 0.004, root[2]], 0, r * 12), COLORS.shadow, false);
  }

  /** Frame at which each footstep is planted in the current walk (the first two stand from the start). */
  function landingFrames() {
    const frames = {};
    if (!state.walk || state.walkCourse !== state.course) return frames;
    frames[0] = frames[1] = 0;
    for (const s of state.walk.steps) frames[s.footstep] = s.end_frame;
    return frames;
  }

  function drawFootprints(frame) {
    const course = state.course;
    if (!course) return;
    const landed = landingFrames();
    const field = heightfieldOf(course.terrain);
    const gl = renderer.gl;
    gl.depthMask(false);
    course.footsteps.forEach((s, i) => {
      const base = COLORS[s.foot] || COLORS.body;
      const planted = landed[i] !== undefined && frame >= landed[i];
      const alpha = landed[i] === undefined ? 0.45 : planted ? 0.95 : 0.6;
      renderer.draw(renderer.sole, placeMatrix(add(groundPoint(s, field), [0, 0.006, 0]), (s.yaw_deg || 0) * DEG, 1), [base[0], base[1], base[2], alpha]);
    });
    gl.depthMask(true);
    if (state.scene.path) renderer.draw(state.scene.path, null, COLORS.path, false);
  }

  function drawGround() {
    const gl = renderer.gl, scene = state.scene;
    const part = scene.terrain || scene.ground;
    if (!part) return;
    // push the surface back so its own grid lines and the footprints win the depth test
    gl.enable(gl.POLYGON_OFFSET_FILL);
    gl.polygonOffset(1.5, 2);
    renderer.draw(part.surface, null, scene.terrain ? [1, 1, 1, 1] : COLORS.ground, true);
    gl.disable(gl.POLYGON_OFFSET_FILL);
    renderer.draw(part.lines, null, scene.terrain ? COLORS.terrainLines : [1, 1, 1, 1], false);
  }

  function resizeCanvas() {
    const canvas = ui.canvas, dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(canvas.clientWidth * dpr)), h = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  }

  function tick(now) {
    requestAnimationFrame(tick);
    resizeCanvas();
    const walk = state.walk;
    let pose = null;
    if (walk && state.fk) {
      const duration = Math.max(walk.frame_count - 1, 0) / walk.fps;
      if (state.playing && state.lastTick !== null) {
        state.time += Math.min((now - state.lastTick) / 1000, 0.1);
        if (state.time > duration + 0.6) state.time = 0; // loop, with a short rest on the last pose
      }
      state.lastTick = now;
      pose = poseAt(Math.min(state.time, duration));
      if (!state.playing || document.activeElement !== ui.scrub) ui.scrub.value = String(pose.frame);
      ui.time.textContent = `${Math.min(state.time, duration).toFixed(2)} s / ${duration.toFixed(2)} s · frame ${pose.frame} / ${walk.frame_count - 1}`;
      if (ui.follow.checked) {
        const root = pose.positions[0], cam = state.camera, k = 0.06;
        cam.target = [cam.target[0] + (root[0] - cam.target[0]) * k, cam.target[1] + (root[1] - cam.target[1]) * k, cam.target[2] + (root[2] - cam.target[2]) * k];
      }
    }
    const canvas = ui.canvas, cam = state.camera;
    // draw only when something visible changed: an idle page costs nothing
    const view = [canvas.width, canvas.height, state.sceneVersion, pose ? state.time : -1, cam.yaw, cam.pitch, cam.distance,
      ...cam.target.map((v) => Math.round(v * 1e4))].join(" ");
    if (view === state.drawnView) return;
    state.drawnView = view;
    const { eye, target } = cameraPose();
    const viewProj = matMul(perspective(FOV, canvas.width / canvas.height, 0.05, 500), lookAt(eye, target, [0, 1, 0]));
    renderer.begin(viewProj, eye, Math.max(30, state.camera.distance * 6));
    drawGround();
    drawFootprints(pose ? pose.frame : -1);
    if (pose) drawCharacter(pose);
  }

  // ---------------------------------------------------------------- start-up
  function describeLibrary() {
    const lib = state.libraries.find((l) => l.id === ui.library.value);
    if (!lib) { ui.libraryInfo.textContent = ""; return; }
    const params = (lib.parameters || []).map((p) => `${p.name} ${+p.min.toFixed(2)}…${+p.max.toFixed(2)} ${p.unit}`);
    ui.libraryInfo.textContent = `${lib.example_count} examples, ${lib.pseudo_example_count} pseudo-examples, ${lib.fps} fps` +
      (params.length ? ` · ${params.join(", ")}` : "");
  }

  async function start() {
    try {
      renderer = new Renderer(ui.canvas);
    } catch (e) {
      setStatus(e.message, "error");
      return;
    }
    installControls();
    setCourse({ footsteps: [] });
    requestAnimationFrame(tick);
    try {
      const [libraries, courses] = await Promise.all([getJSON("/v1/libraries"), getJSON("/v1/courses").catch(() => ({ courses: [] }))]);
      state.libraries = libraries.libraries || [];
      ui.library.replaceChildren(...state.libraries.map((l) => new Option(`${l.title || l.id} (${l.id})`, l.id)));
      // ?library=ID picks the library, ?course=NAME the course to walk first (?course= starts an empty path)
      const query = new URLSearchParams(window.location.search);
      const asked = query.get("library");
      const preferred = state.libraries.find((l) => l.id === (asked || "default")) || state.libraries.find((l) => l.id === "default");
      if (preferred) ui.library.value = preferred.id;
      describeLibrary();
      const unknownLibrary = asked && asked !== ui.library.value ? `no library named ${asked}; walking with ${ui.library.value}` : null;
      const list = courses.courses || [];
      ui.course.replaceChildren(new Option("— pick a course —", ""),
        ...list.map((c) => new Option(`${c.title} — ${c.footstep_count} steps${c.has_terrain ? ", terrain" : ""}`, c.name)));
      const wanted = query.has("course") ? query.get("course") : list.length ? list[0].name : null;
      if (wanted === "") {
        showCourse({ footsteps: [], fps: 60 });
        setStatus("click on the ground to lay out footsteps, or pick a course");
      } else if (wanted !== null && list.some((c) => c.name === wanted)) {
        ui.course.value = wanted;
        await loadCourse(wanted);
      } else if (wanted !== null) {
        setStatus(`no course named ${wanted}`, "error");
      } else {
        const course = straightCourse();
        showCourse(course);
        frameCourse(course);
        await requestWalk();
      }
      if (unknownLibrary) setStatus(unknownLibrary, "error");
    } catch (e) {
      setStatus(`cannot reach the service: ${e.message}`, "error");
    }
  }

  // a small handle for scripts and tests: the last answer and the playback clock
  window.stopyViewer = {
    get walk() { return state.walk; },
    get time() { return state.time; },
    get playing() { return state.playing; },
    setTime(t) { state.time = t; },
    play() { setPlaying(true); },
    pause() { setPlaying(false); },
    walkCourse: (course) => { showCourse(course); frameCourse(course); return requestWalk(); },
    camera: state.camera,
    screenPoint,
    /** Global joint positions (J x 3) of a frame of the current walk, from the page's own kinematics. */
    jointPositions(frame) {
      if (!state.fk) return null;
      const { gpos, J } = state.fk;
      return Array.from({ length: J }, (_, j) => Array.from(gpos.subarray((frame * J + j) * 3, (frame * J + j) * 3 + 3)));
    },
  };

  start();
})();
