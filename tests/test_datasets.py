"""Derived datasets: night-like query sessions and scenes combined into one map with offsets."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from rlocs_core.datasets import (
    NightSettings,
    SceneParts,
    combine_scenes,
    degrade,
    image_rng,
    make_night_session,
)
from rlocs_core.datasets.night import (
    LED_GAINS,
    NIGHT_FAMILY,
    NIGHT_PRESETS,
    SODIUM_GAINS,
    encoded_gamma,
)
from rlocs_core.errors import InputError
from rlocs_core.io.images import read_image
from rlocs_core.io.sessions import read_session, read_trajectories
from rlocs_core.synthetic import SyntheticSceneConfig, generate_scene
from rlocs_core.synthetic.colour import srgb_to_linear


@pytest.fixture(scope="module")
def scene(tmp_path_factory: pytest.TempPathFactory) -> Path:
    config = SyntheticSceneConfig(
        seed=3, width=160, height=120, num_mapping=4, num_query_day=2, num_query_night=2
    )
    return generate_scene(tmp_path_factory.mktemp("synthetic") / "s", config)


def scene_parts(scene: Path, label: str) -> SceneParts:
    queries = [(q, scene / q, scene / "ground_truth" / q / "trajectories.txt")
               for q in ("query_day", "query_night")]
    return SceneParts(label, scene / "mapping", queries)


@pytest.fixture(scope="module")
def day_image(scene: Path) -> np.ndarray:
    return read_image(read_session(scene / "query_day", require_poses=False).images[0].path)


def test_degrade_is_deterministic_per_seed_and_darkens(day_image: np.ndarray) -> None:
    settings = NightSettings()
    first = degrade(day_image, settings, np.random.default_rng(7))
    again = degrade(day_image, settings, np.random.default_rng(7))
    other = degrade(day_image, settings, np.random.default_rng(8))
    assert first.shape == day_image.shape and first.dtype == np.uint8
    np.testing.assert_array_equal(first, again)
    assert np.any(first != other)
    assert first.mean() < 0.6 * day_image.mean()
    # The sodium cast: blue is cut far more than red.
    red, blue = first[..., 0].mean(), first[..., 2].mean()
    assert blue < 0.7 * red


def noise_std(image: np.ndarray, settings: NightSettings) -> float:
    """Std of the difference of two noise draws: the noise alone, the scene cancels."""
    first = degrade(image, settings, np.random.default_rng(1)).astype(np.float32)
    second = degrade(image, settings, np.random.default_rng(2)).astype(np.float32)
    return float(np.std(first - second))


def test_existing_presets_keep_auto_exposure_off() -> None:
    assert NightSettings().auto_exposure_target is None
    assert NIGHT_PRESETS["moderate"] == NightSettings()
    assert NIGHT_PRESETS["dark"].auto_exposure_target is None


def test_issue7_preset_is_deterministic_and_darker_before_auto_exposure(
    day_image: np.ndarray,
) -> None:
    settings = NIGHT_PRESETS["issue7"]
    first = degrade(day_image, settings, np.random.default_rng(3))
    np.testing.assert_array_equal(first, degrade(day_image, settings, np.random.default_rng(3)))
    unexposed = settings.model_copy(update={"auto_exposure_target": None})
    dark = degrade(day_image, unexposed, np.random.default_rng(3))
    assert dark.mean() < 0.3 * day_image.mean()


def test_auto_exposure_brightens_back_and_amplifies_the_noise(day_image: np.ndarray) -> None:
    settings = NIGHT_PRESETS["issue7"]
    unexposed = settings.model_copy(update={"auto_exposure_target": None})
    bright = degrade(day_image, settings, np.random.default_rng(3))
    dark = degrade(day_image, unexposed, np.random.default_rng(3))
    assert bright.mean() > 2.0 * dark.mean()
    # Mean linear intensity near the target (clipping and JPEG move it a little).
    linear = (bright.astype(np.float32) / 255.0) ** 2.2
    assert abs(linear.mean() - settings.auto_exposure_target) < 0.3 * settings.auto_exposure_target
    assert noise_std(day_image, settings) > 2.0 * noise_std(day_image, unexposed)


def test_image_rng_depends_on_seed_and_name_only() -> None:
    draw = [image_rng(s, n).integers(1 << 30) for s, n in [(0, "a"), (0, "a"), (1, "a"), (0, "b")]]
    assert draw[0] == draw[1] and len({draw[0], draw[2], draw[3]}) == 3


def test_degrade_rejects_non_rgb_uint8(day_image: np.ndarray) -> None:
    with pytest.raises(InputError, match="RGB uint8"):
        degrade(day_image.astype(np.float32), NightSettings(), np.random.default_rng(0))


def test_night_session_keeps_records_and_is_deterministic(scene: Path, tmp_path: Path) -> None:
    day = read_session(scene / "query_day", require_poses=False)
    out = make_night_session(scene / "query_day", tmp_path / "night", NightSettings(seed=5))
    night = read_session(out, require_poses=False)
    assert [(i.name, i.key, i.camera) for i in night.images] == [
        (i.name, i.key, i.camera) for i in day.images
    ]
    truth = read_trajectories(scene / "ground_truth" / "query_day" / "trajectories.txt")
    assert set(truth) == {i.key for i in night.images}
    for before, after in zip(day.images, night.images, strict=True):
        assert read_image(after.path).mean() < 0.6 * read_image(before.path).mean()
    # Same seed, same bytes (the output is replaced whole); another seed, other noise.
    first = night.images[0]
    written = first.path.read_bytes()
    again = make_night_session(scene / "query_day", tmp_path / "night", NightSettings(seed=5))
    assert again == out and first.path.read_bytes() == written
    reseeded = make_night_session(scene / "query_day", tmp_path / "n6", NightSettings(seed=6))
    assert (reseeded / "sensors" / "records_data" / first.name).read_bytes() != written


def test_night_session_names_missing_input(tmp_path: Path) -> None:
    missing = tmp_path / "no_such_query"
    with pytest.raises(InputError, match=str(missing)):
        make_night_session(missing, tmp_path / "out", NightSettings())
    assert not (tmp_path / "out").exists()


# sha256 of degrade(day_image, preset, default_rng(3)) as computed before the encoded gamma,
# the peak auto exposure and the night-N family were added: the old presets stay byte-identical.
OLD_PRESET_DIGESTS = {
    "moderate": "e7c50c878b248c36606caa06ea7cfce1aefde43b34c4c140f542f137243fc62a",
    "dark": "2c9d0923ed1e73eb9e419212ffc7a7139062e9ce914775134274aae82fb418aa",
    "issue7": "429bd37406ac346b2dd184946f4a76cd4e99dcacdf6b77c64f3025948582903e",
}


@pytest.mark.parametrize("preset", sorted(OLD_PRESET_DIGESTS))
def test_old_presets_are_byte_identical(day_image: np.ndarray, preset: str) -> None:
    night = degrade(day_image, NIGHT_PRESETS[preset], np.random.default_rng(3))
    assert hashlib.sha256(night.tobytes()).hexdigest() == OLD_PRESET_DIGESTS[preset]


# Noise-free, sharp, near-lossless: what is left of degrade is the gamma and the exposure.
CLEAN = NightSettings(exposure=1.0, gamma=1.0, colour_gains=(1.0, 1.0, 1.0),
                      photons_at_white=1e7, read_noise=0.0, blur_sigma_px=0.0, jpeg_quality=100)


@pytest.fixture(scope="module")
def ramp() -> np.ndarray:
    """A grey ramp over every 8-bit value, smooth enough for JPEG at quality 100."""
    return np.repeat(np.repeat(np.arange(256, dtype=np.uint8)[None, :, None], 32, 0), 3, 2)


def test_encoded_gamma_acts_on_encoded_values_not_linear_light(ramp: np.ndarray) -> None:
    values = np.arange(256)
    assert np.array_equal(encoded_gamma(values.astype(np.uint8), 2.0),
                          np.round(255 * (values / 255) ** 2).astype(np.uint8))
    encoded = degrade(ramp, CLEAN.model_copy(update={"gamma": 2.0, "gamma_domain": "encoded"}),
                      np.random.default_rng(0)).astype(int)
    linear = degrade(ramp, CLEAN.model_copy(update={"gamma": 2.0}),
                     np.random.default_rng(0)).astype(int)
    assert np.abs(encoded - np.round(255 * (ramp / 255) ** 2)).max() <= 2
    # In linear light the sRGB curve's linear toe maps the darks far lower: 20 -> 0, not 2.
    assert np.abs(linear - encoded).max() >= 3
    assert (linear[:, :24] <= encoded[:, :24]).all()


def test_peak_auto_exposure_brings_the_percentile_to_its_target(ramp: np.ndarray) -> None:
    peak = CLEAN.model_copy(update={"exposure": 0.1, "auto_exposure_target": 1.0,
                                    "auto_exposure_mode": "peak"})

    def level(settings: NightSettings) -> float:
        night = degrade(ramp, settings, np.random.default_rng(0))
        return float(np.percentile(night.max(axis=2), settings.auto_exposure_percentile))

    assert level(peak) >= 253  # the 99.9th percentile at white
    # A target of 0.214 linear is 128 encoded; the mean mode puts the frame's mean there.
    assert abs(level(peak.model_copy(update={"auto_exposure_target": 0.214})) - 128) <= 2
    mean = peak.model_copy(update={"auto_exposure_mode": "mean", "auto_exposure_target": 0.214})
    night = degrade(ramp, mean, np.random.default_rng(0))
    assert abs(srgb_to_linear(night / 255.0).mean() - 0.214) < 0.01 and level(mean) > 200


def test_peak_auto_exposure_keeps_shadows_darker_than_mean(day_image: np.ndarray) -> None:
    family = NIGHT_FAMILY["night-3"]
    peak = degrade(day_image, family, np.random.default_rng(1))
    mean = degrade(day_image, family.model_copy(update={"auto_exposure_mode": "mean",
                                                          "auto_exposure_target": 0.18}),
                   np.random.default_rng(1))
    assert np.median(peak) < np.median(mean)


def test_night_family_is_seeded_and_grows_harsher(day_image: np.ndarray) -> None:
    steps = [NIGHT_PRESETS[f"night-{level}"] for level in range(1, 6)]
    assert steps == list(NIGHT_FAMILY.values())
    for settings in steps:
        first = degrade(day_image, settings, image_rng(settings.seed, "a.png"))
        np.testing.assert_array_equal(
            first, degrade(day_image, settings, image_rng(settings.seed, "a.png")))
        assert np.any(first != degrade(day_image, settings, image_rng(settings.seed, "b.png")))
        assert settings.gamma_domain == "encoded" and settings.auto_exposure_mode == "peak"
    photons = [s.exposure * s.photons_at_white for s in steps]
    assert photons == sorted(photons, reverse=True) and len(set(photons)) == 5
    assert [s.gamma for s in steps] == sorted({s.gamma for s in steps})
    assert [s.colour_gains for s in steps] == [SODIUM_GAINS, LED_GAINS] * 2 + [SODIUM_GAINS]


def test_led_cast_is_blue_where_sodium_is_orange(ramp: np.ndarray) -> None:
    led, sodium = (degrade(ramp, CLEAN.model_copy(update={"colour_gains": gains}),
                           np.random.default_rng(0)).mean(axis=(0, 1))
                   for gains in (LED_GAINS, SODIUM_GAINS))
    assert led[2] > led[1] > led[0] and sodium[0] > sodium[1] > sodium[2]


@pytest.fixture(scope="module")
def combined(scene: Path, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("combined") / "c"
    # The same scene twice under two labels: the second copy is the first one's distractor.
    return combine_scenes([scene_parts(scene, "a"), scene_parts(scene, "b")], out, spacing_m=500.0)


def test_combined_mapping_reads_back_with_unique_names_and_keys(scene: Path, combined) -> None:
    mapping = read_session(combined.mapping_dir, require_poses=True)
    names = [i.name for i in mapping.images]
    assert len(names) == 8 and len(set(names)) == 8
    assert {n.split("/")[0] for n in names} == {"a", "b"}
    keys = [i.key for i in mapping.images]
    for query in combined.queries.values():
        keys += [i.key for i in read_session(query.query_dir, require_poses=False).images]
    assert len(keys) == len(set(keys)) == 8 + 2 * 4
    original = scene / "mapping" / "sensors" / "records_data" / "map_0000.png"
    linked = combined.mapping_dir / "sensors" / "records_data" / "b" / "map_0000.png"
    assert linked.read_bytes() == original.read_bytes()
    assert combined.offsets == {"a": (0.0, 0.0, 0.0), "b": (500.0, 0.0, 0.0)}
    layout = json.loads((combined.root / "combined.json").read_text())
    assert [s["offset_m"] for s in layout["scenes"]] == [[0.0, 0.0, 0.0], [500.0, 0.0, 0.0]]
    assert layout["scenes"][1]["queries"][1]["ground_truth"] == (
        "ground_truth/b/query_night/trajectories.txt"
    )


def test_offset_poses_project_moved_points_to_the_same_pixels(scene: Path, combined) -> None:
    source = read_session(scene / "mapping", require_poses=True)
    moved = read_session(combined.mapping_dir, require_poses=True)
    offset = np.array(combined.offsets["b"])
    points_cam = np.array([[0.3, -0.2, 5.0], [-1.0, 0.5, 12.0]])
    for image in source.images:
        pose, new_pose = source.poses[image.name], moved.poses[f"b/{image.name}"]
        world = pose.inverse().transform(points_cam)
        pixels = image.camera.project(pose.transform(world))
        np.testing.assert_allclose(image.camera.project(new_pose.transform(world + offset)),
                                   pixels, atol=1e-6)
        np.testing.assert_allclose(new_pose.center, pose.center + offset, atol=1e-6)


def test_combined_ground_truth_is_keyed_like_its_query_session(scene: Path, combined) -> None:
    query = combined.queries["b", "query_night"]
    session = read_session(query.query_dir, require_poses=False)
    truth = read_trajectories(query.ground_truth)
    assert set(truth) == {i.key for i in session.images}
    original = read_trajectories(scene / "ground_truth" / "query_night" / "trajectories.txt")
    source = read_session(scene / "query_night", require_poses=False)
    offset = np.array(combined.offsets["b"])
    for before, after in zip(source.images, session.images, strict=True):
        assert after.name == f"b/{before.name}"
        np.testing.assert_allclose(truth[after.key].center,
                                   original[before.key].center + offset, atol=1e-6)


def test_combine_names_missing_session_and_writes_nothing(scene: Path, tmp_path: Path) -> None:
    missing = tmp_path / "nowhere" / "mapping"
    parts = [scene_parts(scene, "a"), SceneParts("b", missing, [])]
    with pytest.raises(InputError, match=str(missing)):
        combine_scenes(parts, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_combine_rejects_duplicate_labels(scene: Path, tmp_path: Path) -> None:
    with pytest.raises(InputError, match="unique"):
        combine_scenes([scene_parts(scene, "a"), scene_parts(scene, "a")], tmp_path / "out")
