"""The upload page at / in headless Chromium: pick a synthetic query photo, enter its camera,
submit, and see the pose, the retrieved images and the inliers drawn on the canvas."""

from __future__ import annotations

import numpy as np

from rlocs_core.geometry import Pose, position_error
from rlocs_core.testing.query_variants import focal_px

from .test_service_api import camera_fields, day_queries, phone_jpeg, start_service

INLIER_RGB = (0, 255, 102)  # page.js: INLIER_COLOUR = "#00ff66"


def test_the_page_localizes_an_uploaded_photo(browser_page, small_map, small_scene):
    page = browser_page
    images, truth = day_queries(small_scene)
    image = images[1]
    fields = camera_fields(image)
    with start_service(small_map) as url:
        page.goto(url)
        page.wait_for_function("document.getElementById('model').options.length > 0")
        assert "8 images" in page.text_content("#map-info")
        page.set_input_files("#image", str(image.path))
        # The page reads the size from the photo itself.
        page.wait_for_function("document.getElementById('width').value === '320'")
        assert page.input_value("#height") == fields["height"]
        page.select_option("#model", fields["model"])
        page.fill("#params", fields["params"])
        page.click("#submit")
        page.wait_for_selector("#result[data-localized='true']", timeout=120_000)

        assert page.text_content("#status").startswith("Localized with")
        rows = page.eval_on_selector_all("#pose tbody tr", "rows => rows.map(r => "
                                         "[...r.cells].map(c => c.textContent))")
        cells = dict(rows)
        center = np.array([float(v) for v in cells["camera centre (m)"].split(",")])
        pose_truth = truth[image.key]
        assert np.linalg.norm(center - pose_truth.center) < 0.05
        qvec = [float(v) for v in cells["quaternion w, x, y, z (world to camera)"].split(",")]
        tvec = [float(v) for v in cells["translation (m)"].split(",")]
        assert position_error(Pose.from_quaternion(np.array(qvec), np.array(tvec)),
                              pose_truth) < 0.05
        inliers = int(cells["inliers"])
        assert page.eval_on_selector_all("#retrieved tbody tr", "rows => rows.length") == 3

        canvas = page.locator("#view")
        assert canvas.get_attribute("data-inliers-drawn") == str(inliers)
        assert (canvas.get_attribute("width"), canvas.get_attribute("height")) == ("320", "240")
        # The marker colour at every inlier, read back from the canvas's pixels.
        marked = page.evaluate("""() => {
            const context = document.getElementById('view').getContext('2d');
            const pixels = context.getImageData(0, 0, 320, 240).data;
            let count = 0;
            for (let i = 0; i < pixels.length; i += 4) {
                if (pixels[i] === 0 && pixels[i + 1] === 255 && pixels[i + 2] === 102) count++;
            }
            return count;
        }""")
        assert marked >= inliers * 9  # a disc of radius 3 px covers more than 9 pixels
        assert page.console_errors == []


def test_the_page_shows_an_error_naming_the_field(browser_page, small_map, small_scene):
    page = browser_page
    image = day_queries(small_scene)[0][0]
    with start_service(small_map) as url:
        page.goto(url)
        page.wait_for_function("document.getElementById('model').options.length > 0")
        page.set_input_files("#image", str(image.path))
        page.wait_for_function("document.getElementById('width').value === '320'")
        page.fill("#params", "256, nan, 160, 120")
        page.click("#submit")
        page.wait_for_selector("#error:not([hidden])")
        assert "422 invalid_field (params)" in page.text_content("#error")
        assert page.is_hidden("#result")


def test_the_page_localizes_a_phone_photo_without_its_camera(browser_page, small_map,
                                                             small_scene, tmp_path):
    """A portrait phone photo (stored landscape, EXIF orientation 6, a 35 mm focal length)
    with "I don't know the camera": the page shows the stored size, sends no camera fields,
    and shows the pose and the estimated camera."""
    page = browser_page
    images, truth = day_queries(small_scene)
    image = images[1]
    phone = tmp_path / "phone.jpg"
    phone.write_bytes(phone_jpeg(image, orientation=6))
    with start_service(small_map) as url:
        page.goto(url)
        page.wait_for_function("document.getElementById('model').options.length > 0")
        page.set_input_files("#image", str(phone))
        # The stored pixels' size, not the turned one the browser would show.
        page.wait_for_function("document.getElementById('width').value === '320'")
        assert page.input_value("#height") == "240"
        page.check("#unknown-camera")
        assert page.is_disabled("#params") and page.is_disabled("#model")
        page.click("#submit")
        page.wait_for_selector("#result[data-localized='true']", timeout=120_000)
        cells = dict(page.eval_on_selector_all("#pose tbody tr", "rows => rows.map(r => "
                                               "[...r.cells].map(c => c.textContent))"))
        center = np.array([float(v) for v in cells["camera centre (m)"].split(",")])
        assert np.linalg.norm(center - truth[image.key].center) < 0.25
        camera = dict(page.eval_on_selector_all("#camera tbody tr", "rows => rows.map(r => "
                                                "[...r.cells].map(c => c.textContent))"))
        assert (camera["source"], camera["estimated"]) == ("exif_35mm", "yes")
        focal = float(camera["parameters"].split(",")[0])
        assert abs(focal / focal_px(image.camera) - 1) < 0.03
        canvas = page.locator("#view")
        assert (canvas.get_attribute("width"), canvas.get_attribute("height")) == ("320", "240")
        assert page.console_errors == []
