// The flip-book viewer, inlined into every page by flipbook.py; its data is #flipbook-data.
"use strict";

const pageErrors = [];  // the self-test fails on any
window.addEventListener("error", (event) => pageErrors.push(String(event.message)));
window.addEventListener("unhandledrejection",
  (event) => pageErrors.push(`unhandled rejection: ${event.reason}`));

const data = JSON.parse(document.getElementById("flipbook-data").textContent);
const W = data.width, H = data.height;
const CSS_SCALE = Math.max(1, Math.floor(384 / Math.max(W, H)));  // small films: integer upscale
const CROP_SIZE = 160;  // CSS pixels of a magnified crop's longer side (at least)
const CROP_COLORS = ["#ff0", "#0ff", "#f0f", "#0f0", "#f80", "#08f"];
const EXPOSURE_STEP = 0.5;  // stops per + / − key
const ZOOM_STEP = 1.25;
const state = {entry: 0, mode: 0, exposure: data.exposure, zoom: 1, panX: 0, panY: 0};
let entries;  // data.entries with `linear` (Float32Array, RGB) and `maps` (ImageData by mode)
const tonemapped = new Map();  // entry index → ImageData at state.exposure

function el(tag, properties = {}, ...children) {
  const element = Object.assign(document.createElement(tag), properties);
  element.append(...children);
  return element;
}

// Images that start loading before the window's load event delay it: at load all are ready
// (drawImage decodes them), and Chromium's --dump-dom (check_html.py) cannot come earlier.
function startLoading(uri) {
  const image = new Image();
  image.src = uri;
  return image;
}
const loading = data.entries.map((entry) => ({rgbe: startLoading(entry.rgbe),
  maps: Object.entries(entry.maps).map(([key, uri]) => [key, startLoading(uri)])}));

function imageData(image) {  // of a loaded image (drawImage decodes it)
  if (!image.complete || !image.naturalWidth) throw new Error("an embedded image did not load");
  const canvas = el("canvas", {width: image.naturalWidth, height: image.naturalHeight});
  const context = canvas.getContext("2d", {willReadFrequently: true});
  context.drawImage(image, 0, 0);
  return context.getImageData(0, 0, canvas.width, canvas.height);
}

// RGBE (flipbook.encode_rgbe): mantissas in the top half, exponents + 128 below (0: black).
function decodeRgbe({data: bytes}) {
  const linear = new Float32Array(W * H * 3);
  for (let p = 0; p < W * H; p++) {
    const stored = bytes[4 * (p + W * H)];
    if (stored === 0) continue;
    const scale = 2 ** (stored - 136);
    for (let c = 0; c < 3; c++) linear[3 * p + c] = (bytes[4 * p + c] + 0.5) * scale;
  }
  return linear;
}

function srgb8(value) {  // jaxmis.render.output.tonemap_srgb
  const v = Math.min(Math.max(value, 0), 1);
  return Math.round(255 * (v <= 0.0031308 ? 12.92 * v : 1.055 * v ** (1 / 2.4) - 0.055));
}

function tonemap(linear) {
  const image = new ImageData(W, H), gain = 2 ** state.exposure;
  for (let p = 0; p < W * H; p++) {
    for (let c = 0; c < 3; c++) image.data[4 * p + c] = srgb8(linear[3 * p + c] * gain);
    image.data[4 * p + 3] = 255;
  }
  return image;
}

// What an entry shows in a mode; null where it lacks that layer.
function pixels(entry, mode) {
  if (mode.key !== "image") return entries[entry].maps[mode.key] ?? null;
  if (!tonemapped.has(entry)) tonemapped.set(entry, tonemap(entries[entry].linear));
  return tonemapped.get(entry);
}

function show(canvas, image, [x, y] = [0, 0]) {  // the canvas-sized part of image at (x, y)
  const context = canvas.getContext("2d", {willReadFrequently: true});
  if (image) context.putImageData(image, -x, -y, x, y, canvas.width, canvas.height);
  else context.clearRect(0, 0, canvas.width, canvas.height);
}

// ----------------------------------------------------------------------------- the page

const root = document.getElementById("flipbook");
const tabs = data.entries.map((entry, i) => {
  const relmse = entry.relmse === null ? "not finite" : entry.relmse.toPrecision(3);
  const caption = [entry.caption, i ? `relMSE ${relmse}` : ""];
  return el("button", {className: "tab", onclick: () => select(i)},
    el("b", {textContent: i < 9 ? `${i + 1} ` : ""}), entry.name,
    el("small", {textContent: caption.filter(Boolean).join(" · ") || "\u00a0"}));
});
const modeButtons = data.modes.map((mode, i) =>
  el("button", {className: "mode", textContent: mode.label, onclick: () => setMode(i)}));
const exposureLabel = el("span");
const readout = el("span", {id: "readout"});

function makeView() {
  const canvas = el("canvas", {width: W, height: H});
  Object.assign(canvas.style, {width: `${W * CSS_SCALE}px`, height: `${H * CSS_SCALE}px`});
  const outlines = data.crops.map((_, i) => {
    const outline = el("div", {className: "outline"});
    outline.style.borderColor = CROP_COLORS[i % CROP_COLORS.length];
    return outline;
  });
  const stage = el("div", {className: "stage"}, canvas);
  const missing = el("div", {className: "missing", hidden: true});
  const viewport = el("div", {className: "viewport"}, stage, ...outlines, missing);
  Object.assign(viewport.style, {width: canvas.style.width, height: canvas.style.height});
  const caption = el("figcaption");
  const figure = el("figure", {}, viewport, caption);
  return {canvas, stage, outlines, missing, viewport, caption, figure};
}
const current = makeView(), reference = makeView();
reference.caption.textContent = `${data.entries[0].name} — image`;

const legendBar = el("img", {alt: ""});
const legendLo = el("span"), legendHi = el("span"), legendText = el("span");
const legend = el("div", {id: "legend"}, legendLo, legendBar, legendHi, " ", legendText);

const cropCells = [];  // {canvas, td, entry, crop}
const cropTable = el("table", {className: "crops"},
  el("tr", {}, el("th"), ...data.entries.map((entry) => el("th", {textContent: entry.name}))),
  ...data.crops.map((crop, c) => {
    const magnification = Math.max(1, Math.floor(CROP_SIZE / Math.max(crop[2], crop[3])));
    const label = el("th", {textContent: `crop ${c + 1}: (${crop.join(", ")})`});
    label.style.color = CROP_COLORS[c % CROP_COLORS.length];
    return el("tr", {}, label, ...data.entries.map((_, entry) => {
      const canvas = el("canvas", {width: crop[2], height: crop[3], onclick: () => select(entry)});
      Object.assign(canvas.style, {width: `${crop[2] * magnification}px`,
        height: `${crop[3] * magnification}px`});
      const td = el("td", {}, canvas);
      cropCells.push({canvas, td, entry, crop});
      return td;
    }));
  }));

root.append(el("div", {}, ...tabs),
  el("div", {}, ...modeButtons, " exposure ", exposureLabel, readout),
  el("div", {id: "views"}, current.figure, reference.figure), legend, cropTable,
  el("p", {className: "help", textContent: "1–9, ← →: flip · e / E: image, error maps, layers · "
    + "+ − 0: exposure (0 resets) · wheel: zoom · drag: pan · r or double-click: reset view"}));

function render() {
  const mode = data.modes[state.mode], name = entries[state.entry].name;
  tabs.forEach((tab, i) => tab.classList.toggle("active", i === state.entry));
  modeButtons.forEach((button, i) => button.classList.toggle("active", i === state.mode));
  const sign = state.exposure >= 0 ? "+" : "−";
  exposureLabel.textContent = `${sign}${Math.abs(state.exposure).toFixed(1)} EV`;
  const image = pixels(state.entry, mode);
  show(current.canvas, image);
  current.missing.hidden = image !== null;
  current.missing.textContent = `${name} has no ${mode.label}`;
  current.caption.textContent = `${name} — ${mode.label}`;
  show(reference.canvas, pixels(0, data.modes[0]));
  legend.hidden = mode.key === "image";
  if (!legend.hidden) {
    legendBar.src = mode.legend;
    [legendLo.textContent, legendHi.textContent] = [mode.lo, mode.hi].map((v) => v.toPrecision(3));
    legendText.textContent = mode.description;
  }
  for (const {canvas, td, entry, crop} of cropCells) {
    const cell = pixels(entry, mode);
    show(canvas, cell, crop);
    td.classList.toggle("absent", cell === null);
    td.classList.toggle("current", entry === state.entry);
  }
}

function applyView() {
  const scale = state.zoom * CSS_SCALE;
  for (const view of [current, reference]) {
    view.stage.style.transform = `translate(${state.panX}px, ${state.panY}px) scale(${state.zoom})`;
    data.crops.forEach(([x, y, w, h], i) => Object.assign(view.outlines[i].style, {
      left: `${state.panX + x * scale - 1}px`, top: `${state.panY + y * scale - 1}px`,
      width: `${w * scale}px`, height: `${h * scale}px`}));
  }
}

function select(entry) { state.entry = entry; render(); }
function setMode(mode) { state.mode = mode; render(); }
function setExposure(exposure) { state.exposure = exposure; tonemapped.clear(); render(); }
function resetView() { Object.assign(state, {zoom: 1, panX: 0, panY: 0}); applyView(); }

function zoomAt(viewport, clientX, clientY, factor) {  // keeps the point under the cursor
  const box = viewport.getBoundingClientRect(), x = clientX - box.left, y = clientY - box.top;
  const zoom = Math.min(Math.max(state.zoom * factor, 0.25), 64);
  state.panX = x - (x - state.panX) * zoom / state.zoom;
  state.panY = y - (y - state.panY) * zoom / state.zoom;
  state.zoom = zoom;
  applyView();
}

function showReadout(viewport, clientX, clientY) {
  const box = viewport.getBoundingClientRect(), scale = state.zoom * CSS_SCALE;
  const x = Math.floor((clientX - box.left - state.panX) / scale);
  const y = Math.floor((clientY - box.top - state.panY) / scale);
  const p = 3 * (y * W + x);
  const rgb = (entry) => `${entries[entry].name}: `
    + Array.from(entries[entry].linear.subarray(p, p + 3), (v) => v.toPrecision(4)).join(" ");
  readout.textContent = x >= 0 && y >= 0 && x < W && y < H
    ? `(${x}, ${y}) ${rgb(state.entry)} · ${rgb(0)}` : "";
}

function listen() {
  let drag = null;  // the pointer's offset from the pan while dragging
  for (const {viewport} of [current, reference]) {
    viewport.addEventListener("wheel", (event) => {
      event.preventDefault();
      zoomAt(viewport, event.clientX, event.clientY, event.deltaY < 0 ? ZOOM_STEP : 1 / ZOOM_STEP);
    }, {passive: false});
    viewport.addEventListener("mousedown", (event) => {
      event.preventDefault();
      drag = {x: event.clientX - state.panX, y: event.clientY - state.panY};
    });
    viewport.addEventListener("mousemove",
      (event) => showReadout(viewport, event.clientX, event.clientY));
    viewport.addEventListener("dblclick", resetView);
  }
  window.addEventListener("mousemove", (event) => {
    if (!drag) return;
    Object.assign(state, {panX: event.clientX - drag.x, panY: event.clientY - drag.y});
    applyView();
  });
  window.addEventListener("mouseup", () => { drag = null; });
  document.addEventListener("keydown", (event) => {
    if (event.ctrlKey || event.metaKey || event.altKey) return;
    const n = entries.length, number = Number(event.key);
    if (number >= 1 && number <= Math.min(n, 9)) select(number - 1);
    else if (event.key === "ArrowRight") select((state.entry + 1) % n);
    else if (event.key === "ArrowLeft") select((state.entry + n - 1) % n);
    else if (event.key === "e") setMode((state.mode + 1) % data.modes.length);
    else if (event.key === "E") setMode((state.mode + data.modes.length - 1) % data.modes.length);
    else if (event.key === "+" || event.key === "=") setExposure(state.exposure + EXPOSURE_STEP);
    else if (event.key === "-") setExposure(state.exposure - EXPOSURE_STEP);
    else if (event.key === "0") setExposure(data.exposure);
    else if (event.key === "r") resetView();
    else return;
    event.preventDefault();
  });
}

function start() {
  entries = data.entries.map((entry, i) => ({...entry,
    linear: decodeRgbe(imageData(loading[i].rgbe)),
    maps: Object.fromEntries(loading[i].maps.map(([key, image]) => [key, imageData(image)]))}));
  listen();
  render();
  applyView();
}

// ----------------------------------------------------------------------------- self-test

// Drives the page like a user (keys, clicks, wheel, drag) and checks what the DOM and the
// canvases show; the verdict goes into <pre id="selftest"> (read by check_html.py).
async function selfTest() {
  const results = [];
  const check = (name, ok, detail = "") => results.push({name, ok: Boolean(ok), detail});
  const key = (k) => document.dispatchEvent(new KeyboardEvent("keydown", {key: k, bubbles: true}));
  const read = (canvas, x = 0, y = 0, w = canvas.width, h = canvas.height) =>
    canvas.getContext("2d", {willReadFrequently: true}).getImageData(x, y, w, h).data;
  const equal = (a, b) => a.length === b.length && a.every((v, i) => v === b[i]);
  const near = (a, b) => Math.abs(a - b) < 0.01;
  const nearAll = (a, b) => a.length === b.length && a.every((v, i) => near(v, b[i]));
  const modeKey = () => data.modes[state.mode].key;
  const summary = (wrong) =>
    wrong.slice(0, 3).join("; ") + (wrong.length > 3 ? `; … ${wrong.length} in all` : "");
  const probeMismatches = (field) => data.probes.flatMap((probe) => {
    select(probe.entry);
    const got = Array.from(read(current.canvas, probe.x, probe.y, 1, 1).slice(0, 3));
    return probe[field].every((v, c) => Math.abs(got[c] - v) <= 1) ? []
      : [`${entries[probe.entry].name} (${probe.x}, ${probe.y}): ${got}, not ${probe[field]}`];
  });
  const cropMismatches = () => cropCells.filter(({canvas, entry, crop}) => {
    select(entry);
    return !equal(read(canvas), read(current.canvas, ...crop));
  }).map(({entry, crop}) => `${entries[entry].name} crop (${crop})`);

  // Flipping between the images.
  key("2");
  check("key 2 shows the first method", state.entry === 1 && tabs[1].classList.contains("active")
    && current.caption.textContent.startsWith(entries[1].name), current.caption.textContent);
  check("its image differs from the reference",
    !equal(read(current.canvas), read(reference.canvas)));
  key("ArrowRight");
  check("→ flips to the next image", state.entry === 2 % entries.length);
  key("ArrowLeft");
  check("← flips back", state.entry === 1);
  tabs[0].click();
  check("clicking tab 1 shows the reference", state.entry === 0
    && equal(read(current.canvas), read(reference.canvas)));

  // The linear image, its decoding and the exposure.
  let wrong = probeMismatches("srgb");
  check("canvas pixels match tonemap_srgb of the image", !wrong.length, summary(wrong));
  key("+");
  key("+");
  wrong = probeMismatches("srgb_plus1");
  check("+ + raises the exposure by one stop", near(state.exposure, data.exposure + 1)
    && exposureLabel.textContent.endsWith(" EV") && !wrong.length, summary(wrong));
  key("-");
  check("− lowers it by half a stop", near(state.exposure, data.exposure + 0.5));
  key("0");
  wrong = probeMismatches("srgb");
  check("0 resets the exposure", state.exposure === data.exposure && !wrong.length, summary(wrong));

  // Image → error maps → layers → image.
  key("2");
  const image = read(current.canvas);
  key("e");
  check("e shows the relative squared error map", modeKey() === "relse"
    && equal(read(current.canvas), entries[1].maps.relse.data)
    && !equal(read(current.canvas), image)
    && !legend.hidden && legendBar.src.startsWith("data:image/png"));
  wrong = cropMismatches();
  check("crops show the error map of every image", !wrong.length, summary(wrong));
  for (let m = 2; m < data.modes.length; m++) {
    key("e");
    const mode = data.modes[m];
    const shows = (entry) => {
      select(entry);
      const map = entries[entry].maps[mode.key];
      return map ? equal(read(current.canvas), map.data) && current.missing.hidden
        : !current.missing.hidden && cropCells.every((cell) => cell.entry !== entry
          || cell.td.classList.contains("absent"));
    };
    check(`e shows ${mode.key} (or says it is missing) for every image`,
      modeKey() === mode.key && entries.every((_, entry) => shows(entry)));
  }
  key("e");
  check("e after the last layer is back at the image", modeKey() === "image" && legend.hidden);
  wrong = cropMismatches();
  check(`${cropCells.length} crops (${data.crops.length} × ${entries.length}) show the images`,
    cropCells.length === data.crops.length * entries.length && !wrong.length, summary(wrong));
  check("crops are magnified, nearest neighbour", cropCells.every(({canvas}) =>
    canvas.getBoundingClientRect().width > canvas.width
    && getComputedStyle(canvas).imageRendering === "pixelated"));

  // Zoom and pan, the same in both views.
  const box = current.viewport.getBoundingClientRect();
  const [x, y] = [box.left + box.width / 3, box.top + box.height / 3];
  const before = current.canvas.getBoundingClientRect();
  current.viewport.dispatchEvent(new WheelEvent("wheel", {deltaY: -100, clientX: x, clientY: y,
    bubbles: true, cancelable: true}));
  const zoomed = current.canvas.getBoundingClientRect();
  check("the wheel zooms in about the cursor", state.zoom === ZOOM_STEP
    && near(zoomed.width, before.width * ZOOM_STEP)
    && near((x - zoomed.left) / zoomed.width, (x - before.left) / before.width));
  const offset = (view) => {
    const canvas = view.canvas.getBoundingClientRect();
    const port = view.viewport.getBoundingClientRect();
    return [canvas.left - port.left, canvas.top - port.top, canvas.width];
  };
  check("zoom is synchronized", nearAll(offset(current), offset(reference)));
  current.viewport.dispatchEvent(new MouseEvent("mousedown",
    {clientX: x, clientY: y, bubbles: true}));
  window.dispatchEvent(new MouseEvent("mousemove", {clientX: x + 30, clientY: y + 20}));
  window.dispatchEvent(new MouseEvent("mouseup", {clientX: x + 30, clientY: y + 20}));
  const panned = current.canvas.getBoundingClientRect();
  check("dragging pans", near(panned.left - zoomed.left, 30) && near(panned.top - zoomed.top, 20));
  check("pan is synchronized", nearAll(offset(current), offset(reference)));
  if (data.crops.length) {
    const outline = current.outlines[0].getBoundingClientRect(), [cx, cy] = data.crops[0];
    const scale = state.zoom * CSS_SCALE;
    check("crop outlines follow zoom and pan",
      Math.abs(outline.left + 1 - (panned.left + cx * scale)) < 1
      && Math.abs(outline.top + 1 - (panned.top + cy * scale)) < 1);
  }
  key("r");
  const reset = current.canvas.getBoundingClientRect();
  check("r resets the view", near(reset.left, before.left) && near(reset.width, before.width));

  await new Promise((resolve) => setTimeout(resolve, 100));  // errors raised asynchronously
  const external = performance.getEntriesByType("resource").map((r) => r.name)
    .filter((name) => !name.startsWith("data:"));
  check("no resource came from outside the page", !external.length, external.join(" "));
  check("no JavaScript errors", !pageErrors.length, pageErrors.join("; "));
  tabs[0].click();
  return results;
}

function writeVerdict(results) {
  const failed = results.filter((r) => !r.ok);
  const lines = [failed.length ? `FAIL ${failed.length} of ${results.length} checks`
    : `ok ${results.length} checks`];
  for (const r of results) {
    lines.push(`${r.ok ? "pass" : "FAIL"} ${r.name}${r.ok || !r.detail ? "" : `: ${r.detail}`}`);
  }
  document.body.prepend(el("pre", {id: "selftest", textContent: lines.join("\n")}));
}

window.addEventListener("load", async () => {
  if (location.hash !== "#selftest") return start();
  try {
    start();
    writeVerdict(await selfTest());
  } catch (error) {
    writeVerdict([{name: "the page starts and the self-test runs", ok: false,
      detail: String(error.stack ?? error)}]);
  }
});
