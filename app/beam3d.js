// The 3D beam view: an orthographic projection drawn on a 2D canvas.
// Why not WebGL (plotly): on machines without a GPU (VMs, headless browsers) software WebGL cost
// ~1.3 s of the page's main thread per redraw and ~7 s at page open; a few hundred segments on a
// 2D canvas cost about a millisecond anywhere. Drag rotates, the wheel zooms, double-click resets.
//
// The render script of a ReactiveHTML component (beam3d.py): `canvas`, `data` and `state` are
// Panel's; the other scripts call state.draw and state.resize.
// data.scene: {w, z_lo, z_hi, box_side, box_top, axis_len, b3_len, k}  (metres; lateral × k)
// data.frame: {x: [...], y: [...], z: [...]}  particles P1..P(n+2), lateral already × k
// Lateral and axial extents are scaled separately (as plotly's manual aspect ratio did) so a
// 150 m boom with a 1 m deflection still shows its shape: lateral box ±0.6, axial ±1.6 units.

const ASPECT_LATERAL = 0.6, ASPECT_AXIAL = 1.6;
const HOME = {az: 0.88, el: 0.3, zoom: 1.0};
const COLOURS = {boom: "#1b3a5c", tip: "#d62728", box: "rgba(176,183,195,0.55)", boxEdge: "#8a93a3",
                 frame: "#c9ced6", b1: "#c0392b", b2: "#27ae60", b3: "#2c6fbb", text: "#333333"};

function niceTicks(lo, hi, count) {
  const span = hi - lo;
  if (!(span > 0)) return [lo];
  const raw = span / count, mag = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map(m => m * mag).find(s => s >= raw) || 10 * mag;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + 1e-9 * span; v += step) out.push(Math.abs(v) < 1e-12 ? 0 : v);
  return out;
}

function fmt(v) {
  const a = Math.abs(v);
  return a >= 100 || a === 0 ? v.toFixed(0) : a >= 1 ? v.toFixed(1).replace(/\.0$/, "") : v.toPrecision(2);
}

function setup(canvas, data, state) {
  const view = {...HOME};
  let size = {w: 0, h: 0};

  const sceneOf = () => data.scene || {};
  // data (metres) -> normalised scene units
  function normalise(x, y, z, s) {
    const zc = 0.5 * (s.z_lo + s.z_hi), zh = Math.max(0.5 * (s.z_hi - s.z_lo), 1e-9), w = Math.max(s.w, 1e-9);
    return [x / w * ASPECT_LATERAL, y / w * ASPECT_LATERAL, (z - zc) / zh * ASPECT_AXIAL];
  }
  // rotate about b3 by the azimuth, then tilt by the elevation: [screen x, screen up, depth]
  function rotate(p) {
    const ca = Math.cos(view.az), sa = Math.sin(view.az), ce = Math.cos(view.el), se = Math.sin(view.el);
    const x1 = p[0] * ca - p[1] * sa, y1 = p[0] * sa + p[1] * ca;
    return [x1, y1 * se + p[2] * ce, y1 * ce - p[2] * se];
  }

  function draw() {
    const s = sceneOf(), f = data.frame || {};
    const ctx = canvas.getContext("2d");
    const dpr = window.devicePixelRatio || 1;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.clearRect(0, 0, size.w, size.h);
    if (s.w === undefined || !size.w || !size.h) return;
    const L = ASPECT_LATERAL, A = ASPECT_AXIAL;
    const corners = [];
    for (const cx of [-L, L]) for (const cy of [-L, L]) for (const cz of [-A, A]) corners.push([cx, cy, cz]);
    const rc = corners.map(rotate);
    const xs = rc.map(c => c[0]), ys = rc.map(c => c[1]);
    const pad = {x: 34, top: 74, bottom: 30};  // room for the legend above and the hint below
    const scale = view.zoom * Math.min((size.w - 2 * pad.x) / (Math.max(...xs) - Math.min(...xs)),
                                       (size.h - pad.top - pad.bottom) / (Math.max(...ys) - Math.min(...ys)));
    const mx = 0.5 * (Math.max(...xs) + Math.min(...xs)), my = 0.5 * (Math.max(...ys) + Math.min(...ys));
    const cy = pad.top + 0.5 * (size.h - pad.top - pad.bottom);
    const toScreen = (q) => [size.w / 2 + scale * (q[0] - mx), cy - scale * (q[1] - my), q[2]];
    const project = (x, y, z) => toScreen(rotate(normalise(x, y, z, s)));
    const line = (pts, colour, width, dash) => {
      ctx.beginPath(); ctx.strokeStyle = colour; ctx.lineWidth = width; ctx.setLineDash(dash || []);
      pts.forEach((p, i) => i ? ctx.lineTo(p[0], p[1]) : ctx.moveTo(p[0], p[1])); ctx.stroke(); ctx.setLineDash([]);
    };
    const label = (p, text, colour, align) => {
      ctx.fillStyle = colour; ctx.textAlign = align || "center"; ctx.textBaseline = "middle"; ctx.fillText(text, p[0], p[1]);
    };
    ctx.font = "11px system-ui, sans-serif";

    // scene frame (the fixed ranges of the run) with tick labels on three edges
    const w = s.w, zl = s.z_lo, zh = s.z_hi;
    const edges = [];
    for (const a of [-w, w]) for (const b of [-w, w]) edges.push([[a, b, zl], [a, b, zh]]);
    for (const a of [-w, w]) for (const z of [zl, zh]) edges.push([[a, -w, z], [a, w, z]], [[-w, a, z], [w, a, z]]);
    for (const [p, q] of edges) line([project(...p), project(...q)], COLOURS.frame, 1);
    for (const z of niceTicks(zl, zh, 5)) label(project(-w, w, z), fmt(z) + "  ", "#666", "right");
    // lateral ticks at ±w/2 and 0 (not the corners, where the two edges' labels would meet), true metres
    for (const v of [-w / 2, 0, w / 2]) {
      label(project(v, -w * 1.2, zl), fmt(v / s.k), COLOURS.b1);
      label(project(w * 1.2, v, zl), fmt(v / s.k), COLOURS.b2);
    }

    // base body B: a cube whose top face is at the exit (faces drawn far to near)
    const h = s.box_side / 2, top = s.box_top, bot = top - s.box_side;
    const V = [[-h, -h, bot], [h, -h, bot], [h, h, bot], [-h, h, bot], [-h, -h, top], [h, -h, top], [h, h, top], [-h, h, top]];
    const faces = [[0, 1, 2, 3], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]];
    const PV = V.map(v => project(...v));
    faces.map(fc => ({fc, depth: fc.reduce((d, i) => d + PV[i][2], 0) / 4}))
      .sort((a, b) => b.depth - a.depth)
      .forEach(({fc}) => {
        ctx.beginPath(); fc.forEach((i, j) => j ? ctx.lineTo(PV[i][0], PV[i][1]) : ctx.moveTo(PV[i][0], PV[i][1]));
        ctx.closePath(); ctx.fillStyle = COLOURS.box; ctx.fill(); ctx.strokeStyle = COLOURS.boxEdge; ctx.lineWidth = 1; ctx.stroke();
      });

    // axes b1 b2 b3 from the origin
    const a = s.axis_len;
    const o = project(0, 0, 0);
    for (const [end, name, colour] of [[[a, 0, 0], "b₁", COLOURS.b1], [[0, a, 0], "b₂", COLOURS.b2],
                                        [[0, 0, s.b3_len], "b₃", COLOURS.b3]]) {
      const e = project(...end);
      line([o, e], colour, 2);
      ctx.font = "bold 13px system-ui, sans-serif"; label([e[0] + 8, e[1] - 8], name, colour); ctx.font = "11px system-ui, sans-serif";
    }

    // the boom: all particles, tip P1 in red
    const x = f.x || [], y = f.y || [], z = f.z || [];
    const pts = x.map((_, i) => project(x[i], y[i], z[i]));
    if (pts.length) {
      line(pts, COLOURS.boom, 2.5);
      ctx.fillStyle = COLOURS.boom;
      if (pts.length <= 400) for (const p of pts) { ctx.beginPath(); ctx.arc(p[0], p[1], 2.2, 0, 2 * Math.PI); ctx.fill(); }
      ctx.fillStyle = COLOURS.tip; ctx.beginPath(); ctx.arc(pts[0][0], pts[0][1], 5, 0, 2 * Math.PI); ctx.fill();
    }

    // legend and hint
    ctx.textAlign = "left";
    const legend = [["boom (particles)", COLOURS.boom], ["tip P₁", COLOURS.tip], ["base body B", COLOURS.boxEdge]];
    legend.forEach(([text, colour], i) => {
      ctx.fillStyle = colour; ctx.fillRect(8, 10 + 16 * i, 10, 10);
      ctx.fillStyle = COLOURS.text; ctx.fillText(text, 24, 15 + 16 * i);
    });
    ctx.fillText(`lateral ×${fmt(s.k)}; ticks in m, true scale (b₁ red, b₂ green)`, 8, 15 + 16 * legend.length);
    ctx.fillStyle = "#888"; ctx.textAlign = "right";
    ctx.fillText("drag: rotate · wheel: zoom · double-click: reset", size.w - 8, size.h - 10);
    canvas.__boom = {x: Array.from(x), y: Array.from(y), z: Array.from(z)};
    canvas.dataset.draws = String(Number(canvas.dataset.draws || 0) + 1);
  }

  function resize() {
    const r = canvas.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
    if (!r.width || !r.height) return;
    size = {w: r.width, h: r.height};
    canvas.width = Math.round(r.width * dpr); canvas.height = Math.round(r.height * dpr);
    draw();
  }

  let drag = null;
  canvas.addEventListener("pointerdown", (e) => {
    drag = {x: e.clientX, y: e.clientY, az: view.az, el: view.el};
    canvas.setPointerCapture(e.pointerId); canvas.style.cursor = "grabbing";
  });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    view.az = drag.az - (e.clientX - drag.x) * 0.01;
    view.el = Math.max(-1.5, Math.min(1.5, drag.el + (e.clientY - drag.y) * 0.01));
    draw();
  });
  const release = () => { drag = null; canvas.style.cursor = "grab"; };
  canvas.addEventListener("pointerup", release);
  canvas.addEventListener("pointercancel", release);
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    view.zoom = Math.max(0.3, Math.min(20, view.zoom * Math.exp(-e.deltaY * 0.001)));
    draw();
  }, {passive: false});
  canvas.addEventListener("dblclick", () => { Object.assign(view, HOME); draw(); });

  if (state.observer) state.observer.disconnect();  // a re-render: the new canvas replaces the old
  state.observer = new ResizeObserver(resize);
  state.observer.observe(canvas);
  state.draw = draw;
  state.resize = resize;
}

setup(canvas, data, state);
