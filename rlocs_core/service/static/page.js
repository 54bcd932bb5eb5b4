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

function pickPhoto() {
  const file = $("image").files[0];
  photo = null;
  if (!file) return;
  const image = new Image();
  image.onload = () => {
    photo = image;
    $("width").value = image.naturalWidth;
    $("height").value = image.naturalHeight;
    draw([]);
  };
  image.onerror = () => showError("The browser cannot show this file; the server may still " +
                                  "read it.");
  image.src = URL.createObjectURL(file);
}

// Keypoints are in COLMAP's convention (centre of the top-left pixel at 0.5, 0.5), which is
// also the canvas's: pixel (0, 0) covers [0, 1] x [0, 1].
function draw(keypoints) {
  const canvas = $("view");
  if (!photo) return;
  canvas.width = photo.naturalWidth;
  canvas.height = photo.naturalHeight;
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
  $("token").addEventListener("change", loadMapInfo);
  $("localize-form").addEventListener("submit", localize);
  loadMapInfo().catch((error) => { $("map-info").textContent = `No map: ${error}`; });
});
