// aamcm view: draws the updates of /api/stream (Server-Sent Events) on one 2-D canvas.
// Plain JavaScript, no library, nothing fetched from the internet. The map is the display plane of
// sim_server/view/scene.py (metres east/north of the scenario centre). Static layers (population, corridors,
// vertiports) are drawn once per view change into an offscreen canvas; every update draws the hazards, the
// trails and the aircraft in one path per colour, so 1,000 aircraft cost a few dozen canvas calls.
"use strict";
(function () {
  const M_PER_DEG = 111320.0;
  const TRAIL = 16;            // points kept per aircraft (one per display update) ...
  const TRAIL_S = 300;         // ... of the last 5 minutes of sim time at most (a fast sim leaves fewer)
  const END_KEEP_S = 900;      // ended flights stay on the map this long [sim s]
  const END_MAX = 3000;
  const HAZARD_END = { loss_of_control: 1, no_fly: 1, out_of_energy: 1 };

  const S = {
    mode: null, sim: null, scene: null, frame: null, clock: null, hosts: [], counts: {}, player: null,
    status: null, log: [],
    ends: [],                       // {x, y, state, t, acid}
    trails: new Map(),              // acid -> {xs, ys, n, head}
    hostColour: new Map(),
    colourBy: "host",
    view: null,                     // {cx, cy, scale} world metres -> css px
    selected: null,
    drawn: 0,
    xy: { x: new Float64Array(0), y: new Float64Array(0) },
    stats: { updates: 0, frames: 0, draws: 0, parseMs: 0, applyMs: 0, drawMs: 0, lastDrawMs: 0, bytes: 0, t0: performance.now() },
    bg: null, bgKey: "", popImg: null, drawPending: false, syncTiming: false,
  };
  window.aamcmView = S;

  const $ = (id) => document.getElementById(id);
  const canvas = $("map");
  const ctx = canvas.getContext("2d");

  // ---------------------------------------------------------------------------------------- geometry
  function toWorld(lat, lon) {
    const c = S.scene ? S.scene.center : [40.7, -74.0];
    return [(lon - c[1]) * M_PER_DEG * Math.cos(c[0] * Math.PI / 180), (lat - c[0]) * M_PER_DEG];
  }
  function cssSize() { return [canvas.clientWidth || 800, canvas.clientHeight || 600]; }
  function sx(x) { return cssSize()[0] / 2 + (x - S.view.cx) * S.view.scale; }
  function sy(y) { return cssSize()[1] / 2 - (y - S.view.cy) * S.view.scale; }
  function fitView() {
    if (!S.scene) return;
    const b = S.scene.bounds;
    const [x0, y0] = toWorld(b[0], b[1]);
    const [x1, y1] = toWorld(b[2], b[3]);
    const [w, h] = cssSize();
    S.view = { cx: (x0 + x1) / 2, cy: (y0 + y1) / 2, scale: Math.min(w / (x1 - x0), h / (y1 - y0)) };
  }
  function resize() {
    const dpr = window.devicePixelRatio || 1;
    const [w, h] = cssSize();
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
    S.bgKey = "";
    requestDraw();
  }
  window.addEventListener("resize", resize);

  // ---------------------------------------------------------------------------------------- colours
  function hostColour(name) {
    if (!name) return S.scene ? S.scene.colours.unowned : "#555";
    let c = S.hostColour.get(name);
    if (!c) {
      const pal = S.scene ? S.scene.colours.hosts : ["#1f77b4"];
      c = pal[S.hostColour.size % pal.length];
      S.hostColour.set(name, c);
    }
    return c;
  }
  function lerp(a, b, u) { return Math.round(a + (b - a) * u); }
  function mix(c0, c1, u) {
    return `rgb(${lerp(c0[0], c1[0], u)},${lerp(c0[1], c1[1], u)},${lerp(c0[2], c1[2], u)})`;
  }
  const RED = [214, 39, 40], YELLOW = [230, 190, 20], GREEN = [44, 160, 44], BLUE = [70, 110, 200];
  // energy and P_c are binned (8 classes) so that aircraft of a class share one path
  function energyColour(e) {
    const lo = S.scene ? S.scene.low_energy_kwh : 90, hi = S.scene ? S.scene.energy_full_kwh : 250;
    let u;
    if (e <= lo) { u = Math.max(0, e) / lo; u = Math.floor(u * 4) / 4; return mix(RED, YELLOW, u); }
    u = Math.min(1, (e - lo) / (hi - lo)); u = Math.ceil(u * 4) / 4; return mix(YELLOW, GREEN, u);
  }
  function pcColour(p) {
    const floor = S.scene ? S.scene.p_c_floor : 1e-6;
    if (!(p > floor)) return mix(BLUE, BLUE, 0);
    const u = Math.min(1, Math.log10(p / floor) / 4);   // 1e-6 .. 1e-2
    return mix(BLUE, RED, Math.round(u * 8) / 8);
  }
  function colourOf(f, i) {
    if (S.colourBy === "energy") return energyColour(f.e10[i] / 10);
    if (S.colourBy === "pc") return pcColour(f.pc9[i] * 1e-9);
    const o = f.own[i];
    return hostColour(o >= 0 ? f.owners[o] : "");
  }

  // ---------------------------------------------------------------------------------------- updates
  function apply(u) {
    if (u.hello) {
      S.mode = u.hello.mode; S.sim = u.hello.sim;
      document.body.dataset.mode = S.mode;
      $("title").textContent = S.mode === "live" ? `sim ${S.sim}` : "recording";
      $("live-controls").hidden = S.mode !== "live";
      $("player-controls").hidden = S.mode !== "recording";
    }
    if ("scene" in u) {
      const first = !S.scene;
      S.scene = u.scene;
      S.popImg = null;
      if (S.scene && S.scene.population) {
        const img = new Image();
        img.onload = () => { S.bgKey = ""; requestDraw(); };
        img.src = "data:image/png;base64," + S.scene.population.png;
        S.popImg = img;
      }
      if (first || !S.view) fitView();
      S.bgKey = "";
      renderSubtitle();
    }
    if (u.ended) {
      for (const e of u.ended) {
        if (e.reset) { S.ends = []; S.trails.clear(); S.counts = {}; continue; }
        if (e.lat == null || e.lon == null) continue;
        const [x, y] = toWorld(e.lat, e.lon);
        S.ends.push({ x, y, state: e.state, t: e.t, acid: e.acid });
      }
      if (S.ends.length > END_MAX) S.ends.splice(0, S.ends.length - END_MAX);
    }
    if (u.counts) { S.counts = u.counts; renderCounts(); }
    if (u.frame) { takeFrame(u.frame); }
    if (u.hosts) { S.hosts = u.hosts; renderHosts(); }
    if (u.clock) { S.clock = u.clock; renderClock(); }
    if (u.player) { S.player = u.player; renderPlayer(); }
    if (u.status) { S.status = u.status; }
    if (u.log) {
      if (u.log_reset) S.log = [];
      S.log.push(...u.log);
      if (S.log.length > 200) S.log.splice(0, S.log.length - 200);
      const el = $("log");
      el.textContent = S.log.join("\n");
      el.scrollTop = el.scrollHeight;
    }
    renderOverlay();
  }

  function takeFrame(f) {
    const n = f.acid.length;
    const xs = new Float64Array(n), ys = new Float64Array(n);
    const c = S.scene ? S.scene.center : [(f.lat5[0] || 0) * 1e-5, (f.lon5[0] || 0) * 1e-5];
    const kx = M_PER_DEG * Math.cos(c[0] * Math.PI / 180);
    const seen = new Set();
    const newEpisode = S.frame && f.episode != null && S.frame.episode != null && f.episode !== S.frame.episode;
    if (newEpisode || (S.frame && f.step < S.frame.step)) S.trails.clear();
    for (let i = 0; i < n; i++) {
      const x = (f.lon5[i] * 1e-5 - c[1]) * kx, y = (f.lat5[i] * 1e-5 - c[0]) * M_PER_DEG;
      xs[i] = x; ys[i] = y;
      const id = f.acid[i];
      seen.add(id);
      let tr = S.trails.get(id);
      if (!tr) { tr = { xs: new Float64Array(TRAIL), ys: new Float64Array(TRAIL), ts: new Float64Array(TRAIL), n: 0, head: 0 }; S.trails.set(id, tr); }
      const last = (tr.head + TRAIL - 1) % TRAIL;
      if (tr.n === 0 || tr.xs[last] !== x || tr.ys[last] !== y) {
        tr.xs[tr.head] = x; tr.ys[tr.head] = y; tr.ts[tr.head] = f.t;
        tr.head = (tr.head + 1) % TRAIL;
        if (tr.n < TRAIL) tr.n++;
      }
      while (tr.n > 1 && f.t - tr.ts[(tr.head - tr.n + TRAIL) % TRAIL] > TRAIL_S) tr.n--;
    }
    for (const id of S.trails.keys()) if (!seen.has(id)) S.trails.delete(id);
    S.frame = f;
    S.xy = { x: xs, y: ys };
    S.stats.frames++;
    if (S.selected && seen.has(S.selected)) scheduleDetails();
  }

  // ---------------------------------------------------------------------------------------- drawing
  function requestDraw() {
    if (S.drawPending) return;
    S.drawPending = true;
    requestAnimationFrame(draw);
  }

  function drawBackground(w, h, dpr) {
    const key = `${w}x${h}@${dpr}:${S.view.cx},${S.view.cy},${S.view.scale}:${S.popImg && S.popImg.complete}`;
    if (S.bg && S.bgKey === key) return;
    if (!S.bg) S.bg = document.createElement("canvas");
    const bg = S.bg;
    bg.width = canvas.width; bg.height = canvas.height;
    const g = bg.getContext("2d");
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    g.fillStyle = "#eef2f5"; g.fillRect(0, 0, w, h);
    const sc = S.scene;
    if (sc) {
      if (sc.population && S.popImg && S.popImg.complete && S.popImg.naturalWidth) {
        const b = sc.population.bounds;
        const [x0, y0] = toWorld(b[0], b[1]), [x1, y1] = toWorld(b[2], b[3]);
        g.imageSmoothingEnabled = false;
        g.drawImage(S.popImg, sx(x0), sy(y1), sx(x1) - sx(x0), sy(y0) - sy(y1));
      }
      g.strokeStyle = "#9aa4ad"; g.lineWidth = 1.2; g.beginPath();
      const e = sc.corridors;
      for (let i = 0; i + 3 < e.length; i += 4) {
        const [ax, ay] = toWorld(e[i], e[i + 1]), [bx, by] = toWorld(e[i + 2], e[i + 3]);
        g.moveTo(sx(ax), sy(ay)); g.lineTo(sx(bx), sy(by));
      }
      g.stroke();
      for (const p of sc.polygons) {
        g.beginPath();
        p.forEach(([la, lo], k) => { const [x, y] = toWorld(la, lo); k ? g.lineTo(sx(x), sy(y)) : g.moveTo(sx(x), sy(y)); });
        g.closePath(); g.fillStyle = "rgba(148,103,189,0.25)"; g.fill(); g.strokeStyle = "#9467bd"; g.stroke();
      }
      // vertiports: a triangle each; labels "ID name" where they fit, else "ID", else none (greedy, no overlap)
      g.font = "10.5px system-ui, sans-serif"; g.textBaseline = "middle"; g.lineJoin = "round";
      const boxes = [];
      const free = (x0, y0, x1, y1) => boxes.every((b) => x1 < b[0] || x0 > b[2] || y1 < b[1] || y0 > b[3]);
      const pts = sc.vertiports.map((v) => { const [x, y] = toWorld(v.lat, v.lon); return [v, sx(x), sy(y)]; });
      for (const [, px, py] of pts) {
        g.beginPath(); g.moveTo(px, py - 6); g.lineTo(px + 5, py + 4); g.lineTo(px - 5, py + 4); g.closePath();
        g.fillStyle = "#222"; g.fill(); g.lineWidth = 1; g.strokeStyle = "#fff"; g.stroke();
        boxes.push([px - 5, py - 6, px + 5, py + 4]);
      }
      for (const [v, px, py] of pts) {
        for (const label of (v.name && v.name !== v.id ? [`${v.id} ${v.name}`, v.id] : [v.id])) {
          const wl = g.measureText(label).width, x0 = px + 7, y0 = py - 6, x1 = x0 + wl, y1 = py + 6;
          if (!free(x0, y0, x1, y1)) continue;
          boxes.push([x0, y0, x1, y1]);
          g.lineWidth = 3; g.strokeStyle = "rgba(255,255,255,.85)"; g.strokeText(label, x0, py);
          g.fillStyle = "#222"; g.fillText(label, x0, py);
          break;
        }
      }
    }
    S.bgKey = key;
  }

  function circle(g, x, y, r) { g.moveTo(x + r, y); g.arc(x, y, r, 0, 2 * Math.PI); }

  function drawHazards(g, t) {
    const sc = S.scene;
    if (!sc) return;
    const dt = t - (sc.t_ref || 0);
    for (const hz of sc.hazards) {
      let lat = hz.lat, lon = hz.lon;
      if (dt && (hz.vx || hz.vy)) {
        lat += hz.vy * dt / M_PER_DEG;
        lon += hz.vx * dt / (M_PER_DEG * Math.cos(lat * Math.PI / 180));
      }
      const [x, y] = toWorld(lat, lon), px = sx(x), py = sy(y), k = S.view.scale;
      const col = sc.colours.hazards[hz.kind] || "#d62728";
      // the field: sigma and 2 sigma discs
      g.globalAlpha = 0.22; g.fillStyle = col;
      g.beginPath(); circle(g, px, py, 2 * hz.sigma_m * k); g.fill();
      g.globalAlpha = 0.35; g.beginPath(); circle(g, px, py, hz.sigma_m * k); g.fill();
      g.globalAlpha = 1; g.strokeStyle = col; g.lineWidth = 1.6;
      g.setLineDash([]); g.beginPath(); circle(g, px, py, hz.reach_m * k); g.stroke();   // where it ends flights
      if (hz.radius_m && Math.abs(hz.radius_m - hz.reach_m) > 1) {
        g.setLineDash([5, 4]); g.lineWidth = 1; g.beginPath(); circle(g, px, py, hz.radius_m * k); g.stroke();
        g.setLineDash([]);
      }
      const label = hz.kind === "nofly" ? "no-fly zone" : "loss-of-control field";
      const lx = px + hz.reach_m * k * 0.72 + 3, ly = py - hz.reach_m * k * 0.72 - 2;
      g.font = "600 11px system-ui, sans-serif"; g.lineJoin = "round"; g.lineWidth = 3;
      g.strokeStyle = "rgba(255,255,255,.9)"; g.strokeText(label, lx, ly);
      g.fillStyle = col; g.fillText(label, lx, ly);
    }
  }

  function drawEnds(g, t) {
    const tc = S.scene ? S.scene.colours.terminal : {};
    const groups = new Map();
    for (const e of S.ends) {
      if (t - e.t > END_KEEP_S || e.t > t + 1) continue;
      const c = tc[e.state] || "#000";
      let a = groups.get(c);
      if (!a) { a = []; groups.set(c, a); }
      a.push(e);
    }
    g.lineWidth = 1.6;
    for (const [c, list] of groups) {
      g.strokeStyle = c; g.beginPath();
      for (const e of list) {
        const px = sx(e.x), py = sy(e.y);
        if (HAZARD_END[e.state]) { g.moveTo(px - 4, py - 4); g.lineTo(px + 4, py + 4); g.moveTo(px + 4, py - 4); g.lineTo(px - 4, py + 4); }
        else circle(g, px, py, 4);
      }
      g.stroke();
    }
  }

  function draw() {
    S.drawPending = false;
    const t0 = performance.now();
    const dpr = window.devicePixelRatio || 1;
    const [w, h] = cssSize();
    if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) { resize(); }
    if (!S.view) fitView();
    if (!S.view) { S.view = { cx: 0, cy: 0, scale: 0.02 }; }
    drawBackground(w, h, dpr);
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.drawImage(S.bg, 0, 0);
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    const f = S.frame;
    const t = f ? f.t : (S.clock ? S.clock.t : 0);
    drawHazards(ctx, t);
    drawEnds(ctx, t);
    let drawn = 0;
    if (f) {
      const n = f.acid.length, xs = S.xy.x, ys = S.xy.y;
      const groups = new Map();
      for (let i = 0; i < n; i++) {
        if (!Number.isFinite(xs[i]) || !Number.isFinite(ys[i])) continue;
        const c = colourOf(f, i);
        let a = groups.get(c);
        if (!a) { a = []; groups.set(c, a); }
        a.push(i);
      }
      const k = S.view.scale, cx = S.view.cx, cy = S.view.cy, hw = w / 2, hh = h / 2;
      ctx.lineWidth = 1; ctx.globalAlpha = 0.55;  // 1 px: the rasteriser's hairline path, 3x cheaper than 1.2 px
      for (const [c, idx] of groups) {      // trails
        ctx.strokeStyle = c; ctx.beginPath();
        for (const i of idx) {
          const tr = S.trails.get(f.acid[i]);
          if (!tr || tr.n < 2) continue;
          for (let j = 0; j < tr.n; j++) {
            const q = (tr.head - tr.n + j + TRAIL) % TRAIL;
            const px = hw + (tr.xs[q] - cx) * k, py = hh - (tr.ys[q] - cy) * k;
            j ? ctx.lineTo(px, py) : ctx.moveTo(px, py);
          }
        }
        ctx.stroke();
      }
      ctx.globalAlpha = 1; ctx.lineWidth = 0.8; ctx.strokeStyle = "rgba(0,0,0,.6)";
      for (const [c, idx] of groups) {      // aircraft: a triangle along the heading
        ctx.fillStyle = c; ctx.beginPath();
        for (const i of idx) {
          const px = hw + (xs[i] - cx) * k, py = hh - (ys[i] - cy) * k;
          const a = f.hdg[i] * Math.PI / 180, sa = Math.sin(a), ca = Math.cos(a);
          ctx.moveTo(px + 7 * sa, py - 7 * ca);
          ctx.lineTo(px - 4 * sa + 3.5 * ca, py + 4 * ca + 3.5 * sa);
          ctx.lineTo(px - 4 * sa - 3.5 * ca, py + 4 * ca - 3.5 * sa);
          ctx.closePath();
          drawn++;
        }
        ctx.fill(); ctx.stroke();
      }
      if (S.selected) {
        const i = f.acid.indexOf(S.selected);
        if (i >= 0) {
          const px = hw + (xs[i] - cx) * k, py = hh - (ys[i] - cy) * k;
          if (S.route && S.route.acid === S.selected) {   // its remaining route, dashed
            ctx.strokeStyle = "#000"; ctx.lineWidth = 1.2; ctx.setLineDash([4, 4]); ctx.beginPath(); ctx.moveTo(px, py);
            for (const [la, lo] of S.route.points) { const [x, y] = toWorld(la, lo); ctx.lineTo(sx(x), sy(y)); }
            ctx.stroke(); ctx.setLineDash([]);
          }
          ctx.strokeStyle = "#000"; ctx.lineWidth = 2; ctx.beginPath();
          circle(ctx, px, py, 11); ctx.stroke();
        }
      }
    }
    S.drawn = drawn;
    const ds = document.body.dataset;
    ds.drawn = String(drawn);
    ds.step = f ? String(f.step) : "-1";
    ds.t = f ? String(f.t) : "";
    ds.episode = f && f.episode != null ? String(f.episode) : "";
    renderScaleBar();
    if (S.syncTiming) ctx.getImageData(0, 0, 1, 1);  // benchmarks: wait for the canvas raster, so it is timed too
    const dtDraw = performance.now() - t0;
    S.stats.draws++; S.stats.drawMs += dtDraw; S.stats.lastDrawMs = dtDraw;
  }

  function renderScaleBar() {
    if (!S.view) return;
    const target = 120 / S.view.scale;  // metres in about 120 px
    const p = Math.pow(10, Math.floor(Math.log10(target)));
    const m = [1, 2, 5, 10].map((v) => v * p).filter((v) => v <= target).pop() || p;
    $("scale-line").style.width = `${m * S.view.scale}px`;
    $("scale-text").textContent = m >= 1000 ? `${m / 1000} km` : `${m} m`;
  }

  // ---------------------------------------------------------------------------------------- panels
  function hms(s) {
    s = Math.max(0, Math.floor(s));
    const h = Math.floor(s / 3600) % 24, m = Math.floor(s % 3600 / 60), x = s % 60;
    return `${String(h).padStart(2, "0")}:${String(m).padStart(2, "0")}:${String(x).padStart(2, "0")}`;
  }
  function renderClock() {
    const c = S.clock;
    if (!c) return;
    const start = S.scene ? S.scene.window_start_h * 3600 : 0;
    $("clock").textContent = hms(start + c.t);
    $("clock-sub").textContent = `t = ${c.t.toFixed(0)} s, step ${c.step}, ${c.airborne} airborne` +
      ` · ${c.mode}${c.paused ? " · PAUSED" : ""}`;
    let rate = c.rate != null ? `${c.rate.toFixed(1)}x (sim s per wall s)` : "";
    if (c.mode === "realtime" && c.speed != null) rate = `realtime x${c.speed} · ` + rate;
    if (S.mode === "recording" && S.player) rate = `playing at x${S.player.speed}`;
    $("clock-rate").textContent = "speed " + (rate || "-");
    document.body.dataset.paused = String(!!c.paused);
    $("btn-hold").classList.toggle("on", !!c.paused);
    $("btn-op").classList.toggle("on", !c.paused);
  }
  function renderSubtitle() {
    const sc = S.scene;
    $("subtitle").textContent = sc ? `${sc.scenario} · task ${sc.task} · seed ${sc.seed} · day ${sc.day}` +
      (sc.population ? ` · population at ${hms(sc.population.hour * 3600).slice(0, 5)}` : "") : "no scene yet";
  }
  function esc(s) { return String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" }[c])); }
  function renderHosts() {
    const rows = S.hosts.map((h) => {
      const c = hostColour(h.host);
      const name = h.host ? esc(h.host) : "<i>none (fallback)</i>";
      const alive = h.alive === false ? " <span class=muted>(not alive)</span>" : "";
      return `<tr><td><span class=sw style="background:${c}"></span> ${name}${alive}</td><td class=num>${h.aircraft}</td></tr>`;
    });
    $("hosts").innerHTML = rows.join("") || "<tr><td class=muted>no aircraft</td></tr>";
    renderLegend();
  }
  function renderCounts() {
    const tc = S.scene ? S.scene.colours.terminal : {};
    let total = 0;
    const rows = Object.keys(tc).map((k) => {
      const n = S.counts[k] || 0; total += n;
      return `<tr><td><span class=sw style="background:${tc[k]}"></span> ${k.replace(/_/g, " ")}</td><td class=num>${n}</td></tr>`;
    });
    $("counts").innerHTML = rows.join("");
    $("ended-total").textContent = `(${total})`;
  }
  function renderLegend() {
    const el = $("legend");
    if (S.colourBy === "energy") {
      const lo = S.scene ? S.scene.low_energy_kwh : 90, hi = S.scene ? S.scene.energy_full_kwh : 250;
      el.innerHTML = `<div class=ramp style="background:linear-gradient(90deg,rgb(214,39,40),rgb(230,190,20) ${100 * lo / hi}%,rgb(44,160,44))"></div>` +
        `<div class=ramp-labels><span>0</span><span>${lo} kWh</span><span>${hi} kWh</span></div>`;
    } else if (S.colourBy === "pc") {
      el.innerHTML = `<div class=ramp style="background:linear-gradient(90deg,rgb(70,110,200),rgb(214,39,40))"></div>` +
        `<div class=ramp-labels><span>&le;1e-6</span><span>1e-4</span><span>&ge;1e-2</span></div>`;
    } else {
      el.innerHTML = "<span class=muted>trail and aircraft in the colour of the host that controls it</span>";
    }
  }
  function renderPlayer() {
    const p = S.player;
    if (!p) return;
    const sl = $("slider");
    sl.max = String(Math.max(0, p.count - 1));
    if (!sl.matches(":active")) sl.value = String(p.index);
    $("frame-label").textContent = `frame ${p.index + 1} of ${p.count}${p.at_end ? " (end)" : ""} · ${esc(p.file)}` +
      (p.complete ? "" : " (truncated)");
    $("btn-play").textContent = p.playing ? "pause" : "play";
    const sp = $("speed");
    if (sp.options.length !== p.speeds.length) {
      sp.innerHTML = p.speeds.map((v) => `<option value="${v}">x${v}</option>`).join("");
    }
    sp.value = String(p.speed);
    const ds = document.body.dataset;
    ds.frameIndex = String(p.index); ds.frameCount = String(p.count); ds.atEnd = String(!!p.at_end);
    ds.playing = String(!!p.playing);
  }
  function renderOverlay() {
    const el = $("overlay");
    let text = "";
    if (S.mode === "live" && S.status && !S.status.server) text = `waiting for sim ${S.sim} ...`;
    else if (!S.frame) text = "no frame yet";
    el.textContent = text;
    el.style.display = text ? "block" : "none";
  }

  // ---------------------------------------------------------------------------------------- details
  let detailsTimer = null, detailsBusy = false;
  function scheduleDetails() {
    if (detailsTimer) return;
    detailsTimer = setTimeout(() => { detailsTimer = null; fetchDetails(); }, 500);
  }
  function fetchDetails() {
    if (!S.selected || detailsBusy) return;
    detailsBusy = true;
    fetch(`/api/aircraft?acid=${encodeURIComponent(S.selected)}`).then((r) => r.json()).then((j) => {
      detailsBusy = false;
      if (!j.ok) { $("details").innerHTML = `<span class=muted>${esc(S.selected)}: ${esc(j.error)}</span>`; return; }
      const a = j.aircraft;
      S.route = a.route ? { acid: a.acid, points: a.route } : null;
      requestDraw();
      const f = (v, d) => (v == null ? "-" : Number(v).toFixed(d));
      const rows = [
        ["aircraft", `<b>${esc(a.acid)}</b> flight ${esc(a.flight)} (${esc(a.type)})`],
        ["host", a.owner ? `<span class=sw style="background:${hostColour(a.owner)}"></span> ${esc(a.owner)}` : "none (fallback)"],
        ["from / to", `${esc(a.origin)} &rarr; ${esc(a.destination)}` + (a.target !== a.destination ? ` (now to ${esc(a.target)})` : "")],
        ["mode", esc(a.mode)],
        ["position", `${f(a.lat, 5)}, ${f(a.lon, 5)} · ${f(a.alt_m, 0)} m`],
        ["heading / TAS / GS", `${f(a.heading_deg, 1)}° · ${f(a.tas_mps, 1)} · ${f(a.gs_mps, 1)} m/s`],
        ["energy", `${f(a.energy_kwh, 1)} kWh · ${f(a.energy_rate_kw, 0)} kW · ${a.endurance_s == null ? "-" : hms(a.endurance_s)} left`],
        ["P_c", a.p_casualty.toExponential(2)],
        ["route", a.route ? `${a.route.length} waypoints left` : "-"],
        ["last actions", a.actions.length ? a.actions.map((x) => `${x.step}: ${esc(x.action)}${x.reroute ? " reroute " + esc(x.reroute) : ""}`).join("<br>") : "-"],
      ];
      $("details").innerHTML = `<table>${rows.map(([k, v]) => `<tr><td>${k}</td><td>${v}</td></tr>`).join("")}</table>`;
      document.body.dataset.selected = a.acid;
    }).catch(() => { detailsBusy = false; });
  }
  function pick(px, py) {
    const f = S.frame;
    if (!f || !S.view) return null;
    let best = null, bd = 12 * 12;
    for (let i = 0; i < f.acid.length; i++) {
      const dx = sx(S.xy.x[i]) - px, dy = sy(S.xy.y[i]) - py, d = dx * dx + dy * dy;
      if (d < bd) { bd = d; best = f.acid[i]; }
    }
    return best;
  }

  // ---------------------------------------------------------------------------------------- input
  let drag = null;
  canvas.addEventListener("mousedown", (e) => { drag = { x: e.offsetX, y: e.offsetY, moved: false }; canvas.classList.add("dragging"); });
  window.addEventListener("mouseup", (e) => {
    if (!drag) return;
    canvas.classList.remove("dragging");
    if (!drag.moved && e.target === canvas) {
      S.selected = pick(e.offsetX, e.offsetY);
      if (S.selected) fetchDetails();
      else { $("details").innerHTML = "<span class=muted>click an aircraft on the map</span>"; delete document.body.dataset.selected; }
      requestDraw();
    }
    drag = null;
  });
  canvas.addEventListener("mousemove", (e) => {
    if (!drag || !S.view) return;
    const dx = e.offsetX - drag.x, dy = e.offsetY - drag.y;
    if (Math.abs(dx) + Math.abs(dy) > 2) drag.moved = true;
    if (drag.moved) {
      S.view.cx -= dx / S.view.scale; S.view.cy += dy / S.view.scale;
      drag.x = e.offsetX; drag.y = e.offsetY; requestDraw();
    }
  });
  canvas.addEventListener("wheel", (e) => {
    if (!S.view) return;
    e.preventDefault();
    const [w, h] = cssSize();
    const z = Math.exp(-e.deltaY * 0.0015);
    const wx = S.view.cx + (e.offsetX - w / 2) / S.view.scale, wy = S.view.cy - (e.offsetY - h / 2) / S.view.scale;
    S.view.scale *= z;
    S.view.cx = wx - (e.offsetX - w / 2) / S.view.scale; S.view.cy = wy + (e.offsetY - h / 2) / S.view.scale;
    requestDraw();
  }, { passive: false });
  canvas.addEventListener("dblclick", () => { fitView(); requestDraw(); });

  function post(body) {
    $("ctl-reply").textContent = "...";
    return fetch("/api/control", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) })
      .then((r) => r.json()).then((j) => {
        $("ctl-reply").textContent = j.ok ? `ok${j.step != null ? " (step " + j.step + ")" : ""}` : `refused: ${j.error}`;
        if (j.player) { S.player = j.player; renderPlayer(); }
        return j;
      }).catch((err) => { $("ctl-reply").textContent = `error: ${err}`; });
  }
  $("btn-hold").onclick = () => post({ verb: "pause" });
  $("btn-op").onclick = () => post({ verb: "resume" });
  $("btn-ff").onclick = () => post({ verb: "stack", command: "FF" });
  $("btn-step").onclick = () => post({ verb: "step", n: Math.max(1, parseInt($("step-n").value, 10) || 1) });
  $("btn-play").onclick = () => post({ play: !(S.player && S.player.playing) });
  $("btn-back").onclick = () => post({ step: -1 });
  $("btn-fwd").onclick = () => post({ step: 1 });
  $("speed").onchange = (e) => post({ speed: parseFloat(e.target.value) });
  $("slider").onchange = (e) => post({ seek: parseInt(e.target.value, 10) });
  $("colour-by").onchange = (e) => { S.colourBy = e.target.value; renderLegend(); requestDraw(); };

  // ---------------------------------------------------------------------------------------- stream
  function connect() {
    const es = new EventSource("/api/stream");
    es.onmessage = (ev) => {
      const t0 = performance.now();
      let u;
      try { u = JSON.parse(ev.data); } catch (err) { return; }
      const t1 = performance.now();
      apply(u);
      const t2 = performance.now();
      S.stats.updates++; S.stats.parseMs += t1 - t0; S.stats.applyMs += t2 - t1; S.stats.bytes += ev.data.length;
      requestDraw();
    };
    es.onerror = () => { $("overlay").textContent = "connection to the viewer lost; retrying ..."; $("overlay").style.display = "block"; };
  }
  renderLegend();
  resize();
  connect();
})();
