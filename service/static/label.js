// Labelling on the operator's page: the frame on a canvas, the model's grasps to mark good or bad,
// rectangles drawn by mouse, saved to the service's dataset (POST /dataset/scenes).
//
// Drawing a rectangle: press at one end of the gripper's opening, drag to the other end, release;
// move to set the jaw's size; click to finish. Corners go 0 -> 1 along the opening, 1 -> 2 along
// the jaw, the way Cornell's cpos files (and the service) read them. All geometry is kept in frame
// pixels; the canvas shows the frame at its own size (CSS may scale it, mouse positions are mapped).
"use strict";

const Label = (() => {
  const MARKS = { good: "#2e7d32", bad: "#c62828", none: "#ffb300" };
  const canvas = document.querySelector("#label-canvas");
  const context = canvas.getContext("2d");
  const state = { frame: null, image: null, rects: [], selected: -1, drag: null, draw: null };

  function framePoint(event) { // client pixels -> frame pixels, inside the canvas's border
    const box = canvas.getBoundingClientRect();
    const x = event.clientX - box.left - canvas.clientLeft;
    const y = event.clientY - box.top - canvas.clientTop;
    return [x * (canvas.width / canvas.clientWidth), y * (canvas.height / canvas.clientHeight)];
  }

  function cornersOf(p0, p1, jaw) {
    const dx = p1[0] - p0[0];
    const dy = p1[1] - p0[1];
    const length = Math.hypot(dx, dy) || 1;
    const ax = (-dy / length) * (jaw / 2);
    const ay = (dx / length) * (jaw / 2);
    return [[p0[0] - ax, p0[1] - ay], [p1[0] - ax, p1[1] - ay], [p1[0] + ax, p1[1] + ay], [p0[0] + ax, p0[1] + ay]];
  }

  function inside(corners, [x, y]) {
    let hit = false;
    for (let i = 0, j = 3; i < 4; j = i++) {
      const [xi, yi] = corners[i];
      const [xj, yj] = corners[j];
      if ((yi > y) !== (yj > y) && x < ((xj - xi) * (y - yi)) / (yj - yi) + xi) hit = !hit;
    }
    return hit;
  }

  function drawRect(corners, colour, width) {
    context.strokeStyle = colour;
    context.lineWidth = width;
    context.beginPath();
    corners.forEach(([x, y], i) => (i ? context.lineTo(x, y) : context.moveTo(x, y)));
    context.closePath();
    context.stroke();
    context.lineWidth = width + 1;
    context.beginPath(); // the jaws (edges 1-2 and 3-0), where the fingers close, brighter
    context.moveTo(...corners[1]);
    context.lineTo(...corners[2]);
    context.moveTo(...corners[3]);
    context.lineTo(...corners[0]);
    context.stroke();
  }

  function render() {
    if (!state.image) return;
    context.drawImage(state.image, 0, 0);
    state.rects.forEach((r, i) => drawRect(r.corners, MARKS[r.mark], i === state.selected ? 4 : 2));
    const d = state.draw;
    if (d && d.p1) drawRect(cornersOf(d.p0, d.p1, d.jaw), "#1565c0", 2);
    showTable();
  }

  function showTable() {
    const body = document.querySelector("#labels tbody");
    body.replaceChildren();
    state.rects.forEach((r, i) => {
      const row = body.insertRow();
      row.className = i === state.selected ? "selected" : "";
      const [c0, c1] = r.corners;
      const centre = r.corners.reduce((s, [x, y]) => [s[0] + x / 4, s[1] + y / 4], [0, 0]);
      const angle = (Math.atan2(c1[1] - c0[1], c1[0] - c0[0]) * 180) / Math.PI;
      for (const text of [String(i + 1), r.source, r.mark, `${centre[0].toFixed(1)}, ${centre[1].toFixed(1)}`,
        angle.toFixed(1), Math.hypot(c1[0] - c0[0], c1[1] - c0[1]).toFixed(1)]) {
        row.insertCell().textContent = text;
      }
    });
    const good = state.rects.filter((r) => r.mark === "good").length;
    const bad = state.rects.filter((r) => r.mark === "bad").length;
    document.querySelector("#label-counts").textContent = `${good} good (positives), ${bad} bad (negatives)`;
    document.querySelector("#label-save").disabled = !state.frame || good === 0;
  }

  function hitTest(point) {
    for (let i = state.rects.length - 1; i >= 0; i--) if (inside(state.rects[i].corners, point)) return i;
    return -1;
  }

  canvas.addEventListener("mousedown", (event) => {
    if (!state.image) return;
    const p = framePoint(event);
    const d = state.draw;
    if (d && d.phase === "jaw") { // the click that ends a rectangle
      state.rects.push({ corners: cornersOf(d.p0, d.p1, d.jaw), mark: "good", source: "drawn" });
      state.selected = state.rects.length - 1;
      state.draw = null;
      render();
      return;
    }
    const hit = hitTest(p);
    if (hit >= 0) {
      state.selected = hit;
      state.drag = { index: hit, from: p, start: state.rects[hit].corners.map((c) => [...c]), moved: false };
    } else {
      state.selected = -1;
      state.draw = { phase: "opening", p0: p, p1: null, jaw: 20 };
    }
    render();
  });

  canvas.addEventListener("mousemove", (event) => {
    const p = framePoint(event);
    const g = state.drag;
    if (g) {
      const dx = p[0] - g.from[0];
      const dy = p[1] - g.from[1];
      g.moved = g.moved || Math.hypot(dx, dy) > 3;
      if (g.moved) state.rects[g.index].corners = g.start.map(([x, y]) => [x + dx, y + dy]);
      render();
      return;
    }
    const d = state.draw;
    if (!d) return;
    if (d.phase === "opening") {
      d.p1 = p;
    } else {
      const [dx, dy] = [d.p1[0] - d.p0[0], d.p1[1] - d.p0[1]];
      const length = Math.hypot(dx, dy) || 1;
      const off = Math.abs(((p[0] - d.p0[0]) * -dy + (p[1] - d.p0[1]) * dx) / length);
      d.jaw = Math.max(2 * off, 4);
    }
    render();
  });

  canvas.addEventListener("mouseup", (event) => {
    const g = state.drag;
    if (g) {
      if (!g.moved) { // a click on a rectangle: cycle its mark
        const r = state.rects[g.index];
        const order = r.source === "model" ? ["none", "good", "bad"] : ["good", "bad"];
        r.mark = order[(order.indexOf(r.mark) + 1) % order.length];
      }
      state.drag = null;
      render();
      return;
    }
    const d = state.draw;
    if (d && d.phase === "opening") {
      d.p1 = framePoint(event);
      const long = Math.hypot(d.p1[0] - d.p0[0], d.p1[1] - d.p0[1]) > 4;
      state.draw = long ? { ...d, phase: "jaw" } : null;
      render();
    }
  });

  function removeSelected() {
    if (state.selected < 0) return;
    state.rects.splice(state.selected, 1);
    state.selected = -1;
    render();
  }

  document.addEventListener("keydown", (event) => {
    if ((event.key === "Delete" || event.key === "Backspace") && document.activeElement === canvas) removeSelected();
    if (event.key === "Escape") { state.draw = null; render(); }
  });
  document.querySelector("#label-delete").addEventListener("click", removeSelected);

  // A frame to label: its colour and depth files (Blobs, sent to the dataset as they are) and the
  // model's grasps (the answer's corners), which start unmarked.
  async function open(frame, grasps, source) {
    const url = URL.createObjectURL(frame.rgb);
    const image = new Image();
    image.src = url;
    await image.decode();
    canvas.width = image.naturalWidth;
    canvas.height = image.naturalHeight;
    state.frame = frame;
    state.image = image;
    state.rects = grasps.map((g) => ({ corners: g.corners.map((c) => [...c]), mark: "none", source: "model" }));
    state.selected = -1;
    state.draw = null;
    document.querySelector("#label-source").textContent = source;
    render();
  }

  function rectangleText(mark) {
    return state.rects.filter((r) => r.mark === mark)
      .map((r) => r.corners.map(([x, y]) => `${x.toFixed(2)} ${y.toFixed(2)}\n`).join("")).join("");
  }

  async function save(call) {
    const form = new FormData();
    form.append("rgb", state.frame.rgb, state.frame.rgbName);
    form.append("depth", state.frame.depth, state.frame.depthName);
    form.append("positives", rectangleText("good"));
    form.append("negatives", rectangleText("bad"));
    return (await call("/dataset/scenes", { method: "POST", body: form })).json();
  }

  return { open, save };
})();
