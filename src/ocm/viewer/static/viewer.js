// ocm view: draws what the Python side computed (ocm/viewer/scene.py). No kinematics here.
// Modes: "pose" (one pose), "interactive" (served: sliders -> FK, draggable IK target, workspace),
// "replay" (a run log with timeline and linked plots), "live" (a running loop streamed by the server).
// Units on screen: mm, kPa, g (labelled); data in SI.
(function () {
  "use strict";
  const DATA = JSON.parse(document.getElementById("ocm-data").textContent);
  const ROBOT = DATA.robot;
  const TOOL_COLOR = 0xff00ff; // the tool: pure magenta, unlit, drawn on top (the pixel probe looks for it)
  document.body.classList.add(DATA.mode);
  const state = { pose: null, requests: 0, errors: [], frame: 0, playing: false };

  // ------------------------------------------------------------------ renderer, camera, lights
  const canvas = document.getElementById("scene");
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xf4f4f0);
  const camera = new THREE.PerspectiveCamera(40, 1, 0.001, 20);
  camera.up.set(0, 0, 1);
  const controls = new THREE.OrbitControls(camera, canvas);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x666666, 2.0));
  const sun = new THREE.DirectionalLight(0xffffff, 1.5);
  sun.position.set(1, -1, 2);
  scene.add(sun);
  const robotGroup = new THREE.Group();
  const pathGroup = new THREE.Group();
  scene.add(robotGroup, pathGroup);

  function resize() {
    const w = canvas.clientWidth, h = canvas.clientHeight;
    renderer.setSize(w, h, false);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    render();
  }
  function render() {
    controls.update();
    renderer.render(scene, camera);
  }
  controls.addEventListener("change", () => renderer.render(scene, camera));

  // ------------------------------------------------------------------ the robot
  function strainColor(e, range) {
    const t = Math.min(1, Math.max(0, (e - range[0]) / (range[1] - range[0])));
    return new THREE.Color().setRGB(0.15 + 0.85 * t, 0.45 + 0.1 * t, 1.0 - 0.9 * t); // blue (short) -> orange (long)
  }
  function v3(p) { return new THREE.Vector3(p[0], p[1], p[2]); }
  function tube(points, radius, material) {
    const curve = new THREE.CatmullRomCurve3(points.map(v3));
    return new THREE.Mesh(new THREE.TubeGeometry(curve, 4 * points.length, radius, 12, false), material);
  }
  function matrix(rows) {
    const m = new THREE.Matrix4();
    m.set(...rows[0], ...rows[1], ...rows[2], ...rows[3]);
    return m;
  }
  // Geometries are freed, materials are not: disposing the last material of a kind releases its shader
  // program, and the next frame would compile it again (hundreds of ms in software WebGL, per frame).
  // The robot's materials are made once and reused; any other one is left to the garbage collector.
  function clearGroup(g) {
    for (const c of [...g.children]) {
      g.remove(c);
      if (c.geometry) c.geometry.dispose();
    }
  }
  // transparent (opacity 1) so that it is drawn after the translucent plates, on top of everything
  const toolMaterial = new THREE.MeshBasicMaterial({ color: TOOL_COLOR, depthTest: false, depthWrite: false, transparent: true });
  const robotMaterials = {
    columns: [], // one per OCM piece, recoloured each frame
    backbone: new THREE.MeshStandardMaterial({ color: 0x777777 }),
    plate: new THREE.MeshStandardMaterial({ color: 0xb8b8b8, transparent: true, opacity: 0.85 }),
    payload: new THREE.MeshStandardMaterial({ color: 0x333a40 }),
  };
  function columnMaterial(n, color) {
    const mats = robotMaterials.columns;
    if (!mats[n]) mats[n] = new THREE.MeshStandardMaterial({ roughness: 0.6 });
    mats[n].color.copy(color);
    return mats[n];
  }
  function drawRobot(p) {
    clearGroup(robotGroup);
    p.columns.forEach((pts, n) => { // one OCM per piece, coloured by its strain
      const mat = columnMaterial(n, strainColor(p.strains[n], p.strain_range));
      robotGroup.add(tube(pts, 0.4 * ROBOT.ocm_radius_m[segmentOfPiece(n)], mat));
    });
    p.backbone.forEach((pts) => robotGroup.add(tube(pts, 3e-3, robotMaterials.backbone)));
    p.plates.forEach((T) => {
      const g = new THREE.CylinderGeometry(ROBOT.plate_radius_m, ROBOT.plate_radius_m, 3e-3, 48);
      g.rotateX(Math.PI / 2); // axis along the plate frame's z
      const m = new THREE.Mesh(g, robotMaterials.plate);
      m.applyMatrix4(matrix(T));
      robotGroup.add(m);
    });
    const tool = new THREE.Mesh(new THREE.SphereGeometry(6e-3, 24, 16), toolMaterial);
    tool.position.copy(v3(p.tool));
    tool.renderOrder = 999;
    tool.name = "tool";
    robotGroup.add(tool);
    if (p.payload_kg > 0) {
      const s = 0.012 + 0.02 * Math.cbrt(p.payload_kg / 0.25); // a box whose size grows with the mass
      const box = new THREE.Mesh(new THREE.BoxGeometry(s, s, s), robotMaterials.payload);
      const down = new THREE.Vector3(0, 0, -1);
      box.position.copy(v3(p.tool).addScaledVector(down, 0.01 + s / 2));
      box.name = "payload";
      robotGroup.add(box);
    }
    state.pose = p;
    readout(p);
    render();
  }
  function segmentOfPiece(n) {
    let start = 0;
    for (let k = 0; k < ROBOT.segments.length; k++) {
      start += 3 * ROBOT.segments[k].floors;
      if (n < start) return k;
    }
    return ROBOT.segments.length - 1;
  }
  function mm(v) { return (1000 * v).toFixed(1); }
  function readout(p) {
    const el = document.getElementById("readout");
    const lines = [`robot ${ROBOT.name}`, `tool (mm): x ${mm(p.tool[0])}  y ${mm(p.tool[1])}  z ${mm(p.tool[2])}`,
      `pressures (kPa): ${p.pressures_Pa.map((v) => (v / 1000).toFixed(1)).join(", ")}`,
      `payload (g): ${(1000 * p.payload_kg).toFixed(0)}`];
    if (p.saturated) lines.push("an OCM is at a strain stop");
    lines.push("OCM colour: strain, blue (short) to orange (long)");
    el.textContent = lines.join("\n");
  }

  function frameCamera(points, front) {
    const box = new THREE.Box3();
    points.forEach((p) => box.expandByPoint(v3(p)));
    const c = box.getCenter(new THREE.Vector3());
    const r = Math.max(0.05, box.getSize(new THREE.Vector3()).length());
    controls.target.copy(c);
    if (front) camera.position.set(c.x, c.y - 1.6 * r, c.z + 0.4 * r); // side by side along x, seen from -y
    else camera.position.set(c.x + 1.1 * r, c.y - 1.6 * r, c.z + 0.5 * r);
    camera.near = r / 100;
    camera.far = r * 20;
    camera.updateProjectionMatrix();
  }
  function posePoints(p) { return [].concat(...p.columns, [p.tool], p.plates.map((T) => [T[0][3], T[1][3], T[2][3]])); }

  // ------------------------------------------------------------------ server calls (served modes only)
  async function call(path) {
    state.requests += 1;
    try {
      const r = await fetch(path);
      const body = await r.json();
      if (!r.ok) throw new Error(body.error || r.statusText);
      return body;
    } finally {
      state.requests -= 1;
    }
  }
  function showError(msg) {
    const el = document.getElementById("message");
    el.textContent = msg;
    el.className = msg ? "error" : "";
  }

  // ------------------------------------------------------------------ interactive: sliders, IK target, workspace
  function slider(parent, id, label, min, max, step, value, oninput) {
    const row = document.createElement("label");
    row.className = "row";
    row.innerHTML = `<span>${label}</span><input type="range" id="${id}" min="${min}" max="${max}" step="${step}" value="${value}"><output></output>`;
    const input = row.querySelector("input"), out = row.querySelector("output");
    out.textContent = value;
    input.addEventListener("input", () => { out.textContent = input.value; oninput(); });
    parent.appendChild(row);
    return input;
  }
  let pending = null, busy = false;
  let onResult = (res) => { drawRobot(res); if (res.target) showIK(res); };
  function request(path) { // the newest request wins; at most one in flight
    pending = path;
    if (busy) return;
    busy = true;
    (async () => {
      while (pending) {
        const p = pending;
        pending = null;
        try {
          const res = await call(p);
          showError("");
          onResult(res);
        } catch (e) {
          showError(String(e.message || e));
        }
      }
      busy = false;
    })();
  }
  function setupInteractive() {
    const panel = document.getElementById("controls");
    const sliders = [];
    const kPa = (v) => (v / 1000).toFixed(1);
    for (let i = 0; i < ROBOT.n_channels; i++) {
      sliders.push(slider(panel, `p${i + 1}`, `p${i + 1} (kPa)`, kPa(ROBOT.pressure_min_Pa), kPa(ROBOT.pressure_max_Pa), 0.5,
        kPa(state.pose.pressures_Pa[i]), fkNow));
    }
    const payload = slider(panel, "payload", "payload (g)", 0, 500, 10, (1000 * state.pose.payload_kg).toFixed(0), fkNow);
    function fkNow() {
      const p = sliders.map((s) => s.value).join(",");
      request(`api/fk?p_kPa=${p}&payload_g=${payload.value}`);
    }
    const ik = document.createElement("div");
    ik.innerHTML = `<div class="heading">IK target (mm, world): drag the green sphere or type</div>
      <div class="row">x<input id="tx" type="number" step="1">y<input id="ty" type="number" step="1">z<input id="tz" type="number" step="1">
      <button id="solve">solve</button></div>`;
    panel.appendChild(ik);
    const t0 = state.pose.tool;
    ["tx", "ty", "tz"].forEach((id, j) => { document.getElementById(id).value = mm(t0[j]); });
    document.getElementById("solve").addEventListener("click", () => ikAt(["tx", "ty", "tz"].map((id) => Number(document.getElementById(id).value) / 1000)));
    target = new THREE.Mesh(new THREE.SphereGeometry(8e-3, 24, 16), new THREE.MeshStandardMaterial({ color: 0x22aa44, transparent: true, opacity: 0.7 }));
    target.position.copy(v3(t0));
    target.name = "ik-target";
    scene.add(target);
    ikHandlers();
    const ws = document.createElement("label");
    ws.className = "row";
    ws.innerHTML = `<span>workspace cloud</span><input id="workspace" type="checkbox">`;
    panel.appendChild(ws);
    ws.querySelector("input").checked = Boolean(DATA.workspace);
    ws.querySelector("input").addEventListener("change", (ev) => toggleWorkspace(ev.target.checked));
    function ikAt(x) {
      target.position.set(x[0], x[1], x[2]);
      request(`api/ik?x_mm=${mm(x[0])}&y_mm=${mm(x[1])}&z_mm=${mm(x[2])}&payload_g=${payload.value}`);
    }
    state.ikAt = ikAt;
  }
  let target = null, cloud = null;
  function showIK(res) {
    const el = document.getElementById("refusal");
    target.material.color.set(res.reachable ? 0x22aa44 : 0xdd2222);
    el.textContent = res.reachable ? "" :
      `target refused: ${res.reason}; showing the nearest reachable point, ${mm(res.distance_m)} mm away`;
    el.className = res.reachable ? "" : "refused";
    res.pressures_Pa.forEach((v, i) => {
      const s = document.getElementById(`p${i + 1}`);
      s.value = (v / 1000).toFixed(1);
      s.nextElementSibling.textContent = s.value;
    });
    render();
  }
  function ikHandlers() {
    const ray = new THREE.Raycaster(), plane = new THREE.Plane(), hit = new THREE.Vector3();
    let dragging = false;
    function ndc(ev) {
      const r = canvas.getBoundingClientRect();
      return new THREE.Vector2(((ev.clientX - r.left) / r.width) * 2 - 1, -((ev.clientY - r.top) / r.height) * 2 + 1);
    }
    canvas.addEventListener("pointerdown", (ev) => {
      ray.setFromCamera(ndc(ev), camera);
      if (ray.intersectObject(target).length) {
        dragging = true;
        controls.enabled = false;
        plane.setFromNormalAndCoplanarPoint(camera.getWorldDirection(new THREE.Vector3()), target.position);
      }
    });
    canvas.addEventListener("pointermove", (ev) => {
      if (!dragging) return;
      ray.setFromCamera(ndc(ev), camera);
      if (ray.ray.intersectPlane(plane, hit)) {
        target.position.copy(hit);
        render();
      }
    });
    window.addEventListener("pointerup", () => {
      if (!dragging) return;
      dragging = false;
      controls.enabled = true;
      const x = target.position.toArray();
      ["tx", "ty", "tz"].forEach((id, j) => { document.getElementById(id).value = mm(x[j]); });
      state.ikAt(x);
    });
  }
  async function toggleWorkspace(on) {
    if (on && !cloud) {
      const ws = DATA.workspace || await call("api/workspace");
      const g = new THREE.BufferGeometry();
      g.setAttribute("position", new THREE.Float32BufferAttribute(ws.points.flat(), 3));
      cloud = new THREE.Points(g, new THREE.PointsMaterial({ color: 0x3f6fa0, size: 3, sizeAttenuation: false, transparent: true, opacity: 0.5 }));
      cloud.name = "workspace";
    }
    if (cloud) { if (on) scene.add(cloud); else scene.remove(cloud); }
    render();
  }

  // ------------------------------------------------------------------ replay: timeline, paths, linked plots
  const PATH_COLORS = { ref: 0x1f5fbf, est: 0xe08a00, true: 0x1a9a3a };
  function line(points, color) {
    const g = new THREE.BufferGeometry().setFromPoints(points.filter((p) => p[0] !== null).map(v3));
    return new THREE.Line(g, new THREE.LineBasicMaterial({ color }));
  }
  function setupReplay(runs) {
    const panel = document.getElementById("controls");
    const sel = document.createElement("select");
    sel.id = "run";
    runs.forEach((r, i) => { const o = document.createElement("option"); o.value = i; o.textContent = r.name; sel.appendChild(o); });
    panel.appendChild(sel);
    const bar = document.createElement("div");
    bar.className = "row";
    bar.innerHTML = `<button id="play">play</button><input id="timeline" type="range" min="0" step="1" value="0"><output id="time"></output>`;
    panel.appendChild(bar);
    const legend = document.createElement("div");
    legend.id = "legend";
    legend.innerHTML = `<span style="color:#1f5fbf">reference</span> <span style="color:#e08a00">measured (estimate)</span> <span style="color:#1a9a3a">true (twin)</span>`;
    panel.appendChild(legend);
    const timeline = document.getElementById("timeline"), play = document.getElementById("play");
    let run = runs[0], last = null;
    function choose(i) {
      run = runs[i];
      clearGroup(pathGroup);
      for (const key of ["ref", "est", "true"]) if (run.paths[key]) pathGroup.add(line(run.paths[key], PATH_COLORS[key]));
      timeline.max = run.frames.length - 1;
      frameCamera([].concat(...run.frames.map(posePoints)));
      seek(0);
    }
    function seek(i) {
      state.frame = Math.max(0, Math.min(run.frames.length - 1, i | 0));
      timeline.value = state.frame;
      const t = run.frame_t[state.frame];
      document.getElementById("time").textContent = `t = ${t.toFixed(2)} s`;
      drawRobot(run.frames[state.frame]);
      plots.forEach((pl) => pl.draw(run, t));
    }
    sel.addEventListener("change", () => choose(Number(sel.value)));
    timeline.addEventListener("input", () => seek(Number(timeline.value)));
    play.addEventListener("click", () => {
      state.playing = !state.playing;
      play.textContent = state.playing ? "pause" : "play";
      last = null;
      if (state.playing) requestAnimationFrame(tick);
    });
    let playT = 0; // replay clock (s of log time), advanced by the wall time between animation frames
    function tick(now) {
      if (!state.playing) return;
      if (last === null) { last = now; playT = run.frame_t[state.frame]; }
      playT += (now - last) / 1000;
      last = now;
      let i = state.frame;
      while (i < run.frames.length - 1 && run.frame_t[i + 1] <= playT) i++;
      if (i >= run.frames.length - 1) { state.playing = false; play.textContent = "play"; }
      if (i !== state.frame || !state.playing) seek(i);
      requestAnimationFrame(tick);
    }
    const plots = [plot2d("plot-pressure", "pressure (kPa), meas dashed:", (r) => r.series.pressure), plot2d("plot-error", "error (mm):", (r) => r.series.error)];
    const seekTime = (t) => { let i = 0; while (i < run.frame_t.length - 1 && run.frame_t[i] < t) i++; seek(i); };
    plots.forEach((pl) => pl.onseek(seekTime));
    choose(0);
    // "#t=12.5" in the page's address: open at that log time (s; a still or a link to a moment)
    const at = /(?:^#|&)t=([0-9.]+)/.exec(location.hash);
    if (at) seekTime(Number(at[1]));
  }
  // A small 2-D plot on a canvas: lines of {name, t, y, dash}, a cursor at the replay time, click to seek.
  function plot2d(id, ylabel, pick) {
    const cv = document.getElementById(id);
    const ctx = cv.getContext("2d");
    let seekCb = null, box = null;
    cv.addEventListener("click", (ev) => {
      if (!box || !seekCb) return;
      const r = cv.getBoundingClientRect();
      seekCb(box.t0 + ((ev.clientX - r.left) * (cv.width / r.width) - box.x0) / box.sx);
    });
    const colors = ["#1f5fbf", "#e08a00", "#1a9a3a", "#8e44ad", "#c0392b", "#16a085"];
    return {
      onseek(cb) { seekCb = cb; },
      draw(run, tNow) {
        const lines = pick(run);
        cv.width = cv.clientWidth; cv.height = cv.clientHeight;
        const W = cv.width, H = cv.height, x0 = 46, x1 = W - 8, y0 = H - 18, y1 = 16;
        ctx.clearRect(0, 0, W, H);
        let t0 = Infinity, t1 = -Infinity, lo = Infinity, hi = -Infinity;
        lines.forEach((l) => { l.t.forEach((t, i) => { if (l.y[i] === null) return; t0 = Math.min(t0, t); t1 = Math.max(t1, t); lo = Math.min(lo, l.y[i]); hi = Math.max(hi, l.y[i]); }); });
        if (!(t1 > t0)) return;
        if (!(hi > lo)) { hi = lo + 1; }
        const sx = (x1 - x0) / (t1 - t0), sy = (y0 - y1) / (hi - lo);
        box = { t0, x0, sx };
        ctx.strokeStyle = "#999"; ctx.strokeRect(x0, y1, x1 - x0, y0 - y1);
        ctx.fillStyle = "#333"; ctx.font = "11px sans-serif";
        ctx.fillText(ylabel, x0 + 4, y1 - 4);
        ctx.fillText(hi.toFixed(1), 2, y1 + 10); ctx.fillText(lo.toFixed(1), 2, y0);
        ctx.fillText(`${t0.toFixed(1)} s`, x0, H - 4); ctx.fillText(`${t1.toFixed(1)} s`, x1 - 40, H - 4);
        let lx = x0 + 4 + ctx.measureText(ylabel).width + 8;
        lines.forEach((l, n) => {
          ctx.strokeStyle = l.color || colors[n % colors.length]; ctx.setLineDash(l.dash ? [4, 3] : []);
          ctx.beginPath();
          let pen = false;
          l.t.forEach((t, i) => {
            if (l.y[i] === null) { pen = false; return; }
            const X = x0 + (t - t0) * sx, Y = y0 - (l.y[i] - lo) * sy;
            if (pen) ctx.lineTo(X, Y); else ctx.moveTo(X, Y);
            pen = true;
          });
          ctx.stroke();
          ctx.setLineDash([]);
          ctx.fillStyle = l.color || colors[n % colors.length];
          if (l.name && lx + ctx.measureText(l.name).width < x1) ctx.fillText(l.name, lx, y1 - 4);
          if (l.name) lx += ctx.measureText(l.name).width + 12;
        });
        ctx.strokeStyle = "#000"; ctx.beginPath();
        const X = x0 + (tNow - t0) * sx;
        ctx.moveTo(X, y1); ctx.lineTo(X, y0); ctx.stroke();
      },
    };
  }

  // ------------------------------------------------------------------ the OCM: full N-layer model beside the per-layer model
  function facetMesh(points, facets, colors, offset) {
    const pos = new Float32Array(facets.length * 9), col = new Float32Array(facets.length * 9);
    facets.forEach((f, i) => {
      for (let v = 0; v < 3; v++) {
        const p = points[f[v]];
        pos.set([p[0] + offset, p[1], p[2]], 9 * i + 3 * v);
        col.set(colors(i), 9 * i + 3 * v);
      }
    });
    const g = new THREE.BufferGeometry();
    g.setAttribute("position", new THREE.BufferAttribute(pos, 3));
    g.setAttribute("color", new THREE.BufferAttribute(col, 3));
    g.computeVertexNormals();
    return new THREE.Mesh(g, new THREE.MeshStandardMaterial({ vertexColors: true, side: THREE.DoubleSide, flatShading: true, roughness: 0.7 }));
  }
  function drawOCM(s) {
    clearGroup(robotGroup);
    // colour: a layer's strain minus the applied strain, on a scale of the largest such difference
    const dev = Math.max(1e-3, ...s.full.layer_strain.map((e) => Math.abs(e - s.strain)));
    const range = [s.strain - dev, s.strain + dev];
    const full = facetMesh(s.full.points, s.full.facets, (i) => strainColor(s.full.facet_strain[i], range).toArray(), 0);
    full.name = "full";
    const layer = facetMesh(s.layer.points, s.layer.facets, () => strainColor(s.strain, range).toArray(), 3 * OCM.radius_m);
    layer.name = "per-layer";
    robotGroup.add(full, layer);
    const f = s.full, l = s.layer, ls = f.layer_strain;
    const el = document.getElementById("readout");
    el.innerHTML = "";
    const text = [`OCM ${OCM.name}: N = ${OCM.N} layers, l0 = ${mm(OCM.l0_m)} mm`,
      `strain ${s.strain.toFixed(3)}, pressure ${(s.pressure_Pa / 1000).toFixed(1)} kPa, bend ${(s.bend_rad * 180 / Math.PI).toFixed(1)} deg`,
      `left, full N-layer model: F = ${f.force_N.toFixed(3)} N, M = ${(1000 * f.moment_Nm).toFixed(2)} N mm`,
      `  layer strain ${Math.min(...ls).toFixed(3)} .. ${Math.max(...ls).toFixed(3)} (end layers held by the plates)`,
      `right, per-layer model: F = ${l.force_N.toFixed(3)} N, M = ${(1000 * l.moment_Nm).toFixed(2)} N mm`,
      `colour: layer strain - applied strain, blue ${(-dev).toFixed(3)} to orange +${dev.toFixed(3)}`];
    el.textContent = text.join("\n");
    const margin = document.createElement("div");
    margin.id = "fold-margin";
    margin.textContent = `fold margin ${f.fold_margin_rad.toFixed(3)} rad`;
    margin.className = f.fold_margin_rad < 0.1 ? "refused" : "";
    el.appendChild(margin);
    state.ocm = s;
    render();
  }
  function setupOCM() {
    const panel = document.getElementById("controls");
    const s0 = DATA.ocm_state;
    const strain = slider(panel, "strain", "strain", OCM.strain_min, OCM.strain_max, 0.01, s0.strain.toFixed(2), now);
    const pressure = slider(panel, "pressure", "pressure (kPa)", 0, 40, 1, (s0.pressure_Pa / 1000).toFixed(0), now);
    const bend = slider(panel, "bend", "bend (deg)", 0, 30, 1, (s0.bend_rad * 180 / Math.PI).toFixed(0), now);
    function now() { request(`api/ocm?strain=${strain.value}&p_kPa=${pressure.value}&bend_deg=${bend.value}`); }
    onResult = drawOCM;
  }

  // ------------------------------------------------------------------ live: frames pushed by the server
  // Frames are drawn at most once per animation frame: a slow browser draws the newest frame and skips
  // the ones in between, it never falls behind the loop. state.liveFrames: frames received;
  // state.liveDrawn: frames drawn; state.liveDrawMs: page time spent drawing them (ms).
  function setupLive() {
    const trail = { ref: [], est: [] };
    const src = new EventSource("stream");
    let latest = null;
    Object.assign(state, { liveFrames: 0, liveDrawn: 0, liveDrawMs: 0, livePending: false });
    function draw() {
      const start = performance.now();
      const f = latest;
      state.livePending = false;
      clearGroup(pathGroup);
      for (const key of ["ref", "est"]) if (trail[key].length > 1) pathGroup.add(line(trail[key], PATH_COLORS[key]));
      document.getElementById("time").textContent = `t = ${f.t.toFixed(2)} s, ${state.liveFrames} frames`;
      drawRobot(f.pose); // renders
      state.liveDrawn += 1;
      state.liveDrawMs += performance.now() - start;
    }
    src.onmessage = (ev) => {
      latest = JSON.parse(ev.data);
      state.liveFrames += 1;
      for (const key of ["ref", "est"]) {
        if (!latest[key]) continue;
        trail[key].push(latest[key]);
        if (trail[key].length > 2000) trail[key].shift();
      }
      if (!state.livePending) {
        state.livePending = true;
        requestAnimationFrame(draw);
      }
    };
    src.onerror = () => showError("live stream closed");
  }

  // ------------------------------------------------------------------ start
  window.addEventListener("resize", resize);
  const OCM = DATA.ocm;
  if (OCM) {
    const s0 = DATA.ocm_state;
    frameCamera(s0.full.points.concat(s0.layer.points.map((p) => [p[0] + 3 * OCM.radius_m, p[1], p[2]])), true);
    resize();
    drawOCM(s0);
    if (DATA.mode === "ocm") setupOCM(); // served: sliders; an exported OCM is one state
  } else {
    const first = DATA.pose || (DATA.replay && DATA.replay.runs[0].frames[0]) || DATA.live_pose;
    frameCamera(posePoints(first));
    resize();
    drawRobot(first);
  }
  if (DATA.mode === "interactive") setupInteractive();
  if (DATA.mode === "replay") setupReplay(DATA.replay.runs);
  if (DATA.mode === "live") setupLive();
  if (DATA.workspace) toggleWorkspace(true);
  resize();

  // for tests and scripts: the scene's contents and the camera the view uses
  window.ocmViewer = {
    state,
    meshCount() { let n = 0; scene.traverse((o) => { if (o.isMesh) n += 1; }); return n; },
    cloudPoints() { return cloud && cloud.parent ? cloud.geometry.attributes.position.count : 0; },
    target() { return target ? target.position.toArray() : null; },
    camera() {
      camera.updateMatrixWorld();
      return { projection: camera.projectionMatrix.elements.slice(), view: camera.matrixWorldInverse.elements.slice(),
        width: canvas.width, height: canvas.height, rect: canvas.getBoundingClientRect().toJSON() };
    },
    busy() { return busy || state.requests > 0 || Boolean(state.livePending); },
    render,
  };
  document.body.dataset.ready = "1";
})();
