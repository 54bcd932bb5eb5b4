// The upload page: send a photo and its camera to POST /v1/localize, show the pose, the
// retrieved images and the per-stage seconds, and draw the pose's inliers on the photo.
"use strict";

const INLIER_COLOUR = "#00ff66";
const INLIER_RADIUS_PX = 3;
const $ = (id) => document.getElementById(id);
let photo = null;  // the picked photo, decoded, to draw on the canvas

function authHeaders() {
  const token = $("token").value.trim();
  return token ? { Authorization: `Bearer ${token}` } : {};
}

function showError(text) {
  $("error").textContent = text;
  $("error").hidden = !text;
}

function errorText(body, status) {
  if (body && body.message) {
    return `${status} ${body.error}${body.field ? ` (${body.field})` : ""}: ${body.message}`;
  }
  return `HTTP ${status}`;
}

async function loadMapInfo() {
  const response = await fetch("/v1/map", { headers: authHeaders() });
  const body = await response.json();
  if (!response.ok) {
    $("map-info").textContent = response.status === 401
      ? "This server needs a bearer token: enter it below, then pick the photo."
      : errorText(body, response.status);
    return;
  }
  $("map-info").textContent = `Map ${body.map}: ${body.num_images} images, ` +
    `${body.num_points} points; recipe ${body.recipe.name}.`;
  const select = $("model");
  const chosen = select.value || "PINHOLE";
  select.replaceChildren(...Object.keys(body.camera_models).map((model) => {
    const option = document.createElement("option");
    option.textContent = model;
    option.selected = model === chosen;
    return option;
  }));
}

// The camera fields are sent only for a known camera: without them the server estimates the
// focal length (disabled inputs are left out of the form data).
const CAMERA_FIELDS = ["model", "width", "height", "params"];

function toggleCamera() {
  const unknown = $("unknown-camera").checked;
  for (const field of CAMERA_FIELDS) $(field).disabled = unknown;
}

// The EXIF orientation (1-8) in a JPEG's first bytes; 1 where there is none.
function exifOrientation(bytes) {
  const view = new DataView(bytes);
  if (view.byteLength < 4 || view.getUint16(0) !== 0xffd8) return 1;
  for (let at = 2; at + 4 <= view.byteLength; at += 2 + view.getUint16(at + 2)) {
    const marker = view.getUint16(at);
    if (marker === 0xffda || (marker & 0xff00) !== 0xff00) return 1;  // scan data, or damaged
    if (marker === 0xffe1 && at + 10 <= view.byteLength &&
        view.getUint32(at + 4) === 0x45786966) return tiffOrientation(view, at + 10);  // "Exif"
  }
  return 1;
}

function tiffOrientation(view, tiff) {
  try {
    const little = view.getUint16(tiff) === 0x4949;  // "II"
    const ifd = tiff + view.getUint32(tiff + 4, little);
    for (let i = 0, count = view.getUint16(ifd, little); i < count; i++) {
      const entry = ifd + 2 + 12 * i;
      if (view.getUint16(entry, little) === 0x0112) {
        const value = view.getUint16(entry + 8, little);
        return value >= 1 && value <= 8 ? value : 1;
      }
    }
  } catch (error) { /* a truncated EXIF block: no orientation */ }
  return 1;
}

// The canvas transform that takes the photo as the browser shows it (EXIF orientation
// applied) back to its stored pixels (w x h): the inverse of each orientation's turn or flip.
function storedFromShown(orientation, w, h) {
  return {
    2: [-1, 0, 0, 1, w, 0], 3: [-1, 0, 0, -1, w, h], 4: [1, 0, 0, -1, 0, h],
    5: [0, 1, 1, 0, 0, 0], 6: [0, -1, 1, 0, 0, h], 7: [0, -1, -1, 0, w, h],
    8: [0, 1, -1, 0, w, 0],
  }[orientation] || [1, 0, 0, 1, 0, 0];
}

// The photo's stored pixels, as the server localizes them: EXIF orientation is not applied
// (docs/intrinsics.md), so the size shown and the inliers drawn are the stored pixels'.
// Browsers apply it whatever they are asked, so the page turns the photo back.
async function storedPixels(file) {
  const orientation = exifOrientation(await file.slice(0, 1 << 17).arrayBuffer());
  const shown = await createImageBitmap(file);
  const turned = orientation >= 5;
  const canvas = document.createElement("canvas");
  canvas.width = turned ? shown.height : shown.width;
  canvas.height = turned ? shown.width : shown.height;
  const context = canvas.getContext("2d");
  context.setTransform(...storedFromShown(orientation, canvas.width, canvas.height));
  context.drawImage(shown, 0, 0);
  return canvas;
}

async function pickPhoto() {
  const file = $("image").files[0];
  photo = null;
  if (!file) return;
  try {
    photo = await storedPixels(file);
  } catch (error) {
    showError("The browser cannot show this file; the server may still read it.");
    return;
  }
  $("width").value = photo.width;
  $("height").value = photo.height;
  draw([]);
}

// Keypoints are in COLMAP's convention (centre of the top-left pixel at 0.5, 0.5), which is
// also the canvas's: pixel (0, 0) covers [0, 1] x [0, 1].
function draw(keypoints) {
  const canvas = $("view");
  if (!photo) return;
  canvas.width = photo.width;
  canvas.height = photo.height;
  const context = canvas.getContext("2d");
  context.drawImage(photo, 0, 0);
  context.fillStyle = INLIER_COLOUR;
  for (const [x, y] of keypoints) {
    context.beginPath();
    context.arc(x, y, INLIER_RADIUS_PX, 0, 2 * Math.PI);
    context.fill();
  }
  canvas.dataset.inliersDrawn = String(keypoints.length);
}

function fillRows(tbody, rows) {
  tbody.replaceChildren(...rows.map((cells) => {
    const row = document.createElement("tr");
    for (const cell of cells) {
      const td = document.createElement("td");
      td.textContent = cell;
      row.append(td);
    }
    return row;
  }));
}

const vector = (values, digits) => (values ? values.map((v) => v.toFixed(digits)).join(", ") : "–");

function showResult(record) {
  $("result").hidden = false;
  $("result").dataset.localized = String(record.localized);
  fillRows($("pose").tBodies[0], [
    ["localized", record.localized ? "yes" : `no (${record.failure})`],
    ["quaternion w, x, y, z (world to camera)", vector(record.qvec_wxyz, 6)],
    ["translation (m)", vector(record.tvec, 4)],
    ["camera centre (m)", vector(record.center, 4)],
    ["inliers", String(record.num_inliers)],
  ]);
  const intrinsics = record.intrinsics;
  const camera = intrinsics ? intrinsics.camera : null;
  fillRows($("camera").tBodies[0], [
    ["source", intrinsics ? intrinsics.source : "given"],
    ["estimated", intrinsics && intrinsics.estimated ? "yes" : "no"],
    ["model", camera ? camera.model : "as given"],
    ["parameters", camera ? vector(camera.params, 4) : "as given"],
  ]);
  fillRows($("retrieved").tBodies[0], record.candidates.map((c) => [
    String(c.rank + 1), c.name, c.similarity.toFixed(3), String(c.num_matches),
    String(c.num_inliers), c.verified ? "yes" : "no",
  ]));
  fillRows($("seconds").tBodies[0],
           Object.entries(record.seconds).map(([stage, s]) => [stage, s.toFixed(3)]));
  draw(record.inliers ? record.inliers.pixels : []);
}

async function localize(event) {
  event.preventDefault();
  showError("");
  $("status").textContent = "Localizing…";
  $("submit").disabled = true;
  try {
    const response = await fetch("/v1/localize", {
      method: "POST", body: new FormData($("localize-form")), headers: authHeaders(),
    });
    const body = await response.json();
    if (!response.ok) {
      $("status").textContent = "";
      showError(errorText(body, response.status));
      return;
    }
    $("status").textContent = body.localized
      ? `Localized with ${body.num_inliers} inliers in ${body.seconds.total.toFixed(2)} s.`
      : `Not localized: ${body.failure}.`;
    showResult(body);
  } catch (error) {
    $("status").textContent = "";
    showError(`The request failed: ${error}`);
  } finally {
    $("submit").disabled = false;
  }
}

document.addEventListener("DOMContentLoaded", () => {
  $("image").addEventListener("change", pickPhoto);
  $("unknown-camera").addEventListener("change", toggleCamera);
  $("token").addEventListener("change", loadMapInfo);
  $("localize-form").addEventListener("submit", localize);
  loadMapInfo().catch((error) => { $("map-info").textContent = `No map: ${error}`; });
});
