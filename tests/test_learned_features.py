"""Learned local features: R2D2, SuperPoint, ALIKED, DISK; weights search and errors; resizing
and the pixel convention. Real weights come from ../shared/weights (skipped where absent)."""

from __future__ import annotations

import collections
import hashlib
import os
import pickle
from pathlib import Path

import numpy as np
import pytest
import torch
from pydantic import ValidationError
from torch import nn

from rlocs_core.errors import InputError, PluginError
from rlocs_core.io.images import resize_to_max_size
from rlocs_core.registry import weights
from rlocs_core.registry.components import Components
from rlocs_core.registry.devices import choose_device
from rlocs_core.registry.recipes import load_recipe
from rlocs_core.registry.weights import WeightsFile, resolve_weights
from rlocs_core.testing import ContractError, check_local_feature, textured_image
from rlocs_plugins.kornia_features import Aliked, Disk
from rlocs_plugins.learned import (
    Detections,
    LearnedFeatureParams,
    TorchLocalFeature,
    network_to_colmap,
)
from rlocs_plugins.networks.r2d2 import network_from_constructor
from rlocs_plugins.networks.superpoint import SuperPointNet
from rlocs_plugins.r2d2 import R2D2, R2D2Params, load_r2d2
from rlocs_plugins.superpoint import SuperPoint, SuperPointParams
from tests.conftest import REPO, SHARED

WEIGHTS = SHARED / "weights"
NO_WEIGHTS = f"{WEIGHTS} is absent: the pretrained weights come with ../shared (see README)"


@pytest.fixture
def no_weights_anywhere(tmp_path, monkeypatch) -> Path:
    """An empty $RLOCS_WEIGHTS and torch hub cache, so nothing is found by search."""
    monkeypatch.setenv("RLOCS_WEIGHTS", str(tmp_path / "weights"))
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    return tmp_path


@pytest.fixture
def shared_weights(monkeypatch) -> Path:
    """$RLOCS_WEIGHTS set to ../shared/weights, whose <family>/<file> layout the search takes."""
    if not WEIGHTS.is_dir():
        pytest.skip(NO_WEIGHTS)
    monkeypatch.setenv("RLOCS_WEIGHTS", str(WEIGHTS))
    return WEIGHTS


def _check_contract(plugin: TorchLocalFeature) -> None:
    try:
        check_local_feature(plugin)
    except ContractError as error:
        # Everything before the flip check (shapes, bounds, repeatability) has passed. The
        # flip check assumes a mirror-equivariant detector, which trained networks are not;
        # the pixel convention is tested below with a blob of known centre instead.
        if "flipped" in str(error) or "flipping" in str(error):
            pytest.xfail(f"contract's flip check assumes mirror equivariance: {error}")
        raise


# --- each plugin with its real weights -------------------------------------------------------

# The full R2D2 network keeps full resolution through every layer: one level of the contract's
# 320 x 240 image costs it 3.8 s on one thread, the default's two levels 8 s (four extractions
# per contract). It runs one level (min_size 320); the faster network runs the pyramid.
@pytest.mark.parametrize("cls, params", [
    (R2D2, {"min_size": 320}), (R2D2, {"weights": "faster2d2_WASF_N16.pt"}), (Aliked, {}),
    (Disk, {}),
], ids=["r2d2", "faster2d2", "aliked", "disk"])
def test_plugin_meets_the_local_feature_contract(shared_weights, cls, params):
    plugin = cls(cls.Params(**params))
    assert plugin.weights_path.is_relative_to(shared_weights)
    _check_contract(plugin)


@pytest.mark.parametrize("name", ["r2d2_WASF_N16.pt", "faster2d2_WASF_N16.pt"])
def test_r2d2_checkpoints_load_strictly(name):
    path = WEIGHTS / "r2d2" / name
    if not path.is_file():
        pytest.skip(NO_WEIGHTS)
    network = load_r2d2(path)
    assert len(network.ops) == (25 if name.startswith("faster") else 23)  # + pool, upsample
    checkpoint = torch.load(path, map_location="cpu", weights_only=False)
    stripped = {k.removeprefix("module."): v for k, v in checkpoint["state_dict"].items()}
    assert network.state_dict().keys() == stripped.keys()
    if name.startswith("r2d2"):
        assert sum(p.numel() for p in network.parameters()) == pytest.approx(486_000, rel=0.01)


def test_r2d2_constructor_string_is_parsed_not_evaluated(tmp_path):
    assert len(network_from_constructor("Quad_L2Net_ConfCFS()", tmp_path).ops) == 23
    for text in ("__import__('os').system('true')", "Quad_L2Net_ConfCFS(1)", "PatchNet()",
                 "Quad_L2Net_ConfCFS(weights=open('x'))", "Quad_L2Net_ConfCFS(colour=3)"):
        with pytest.raises(InputError, match="network"):
            network_from_constructor(text, tmp_path / "x.pt")


def test_recipes_name_weights_by_bare_file_name(shared_weights):
    for recipe_name, plugin in [("r2d2", "r2d2"), ("aliked", "aliked"), ("disk", "disk")]:
        recipe = load_recipe(REPO / "recipes" / f"{recipe_name}.yaml")
        component = recipe.components()["local_feature"]
        weights = component.params["weights"]
        assert component.plugin == plugin and "/" not in weights
        built = Components.from_recipe(recipe).local_feature
        assert built.weights_path.is_file() and built.weights_path.is_relative_to(shared_weights)


def test_batched_extraction_equals_one_by_one(shared_weights):
    plugin = Aliked()
    images = [textured_image(0), textured_image(1), textured_image(2, 200, 256)]
    for together, alone in zip(plugin.extract_batch(images), map(plugin.extract, images),
                               strict=True):
        np.testing.assert_allclose(together.keypoints, alone.keypoints, atol=1e-3)
        np.testing.assert_allclose(together.descriptors, alone.descriptors, atol=1e-3)


# --- SuperPoint: layout, random weights, missing file ----------------------------------------

# Keys and shapes of MagicLeap's superpoint_v1.pth (SuperPointNet in demo_superpoint.py).
SUPERPOINT_V1_LAYOUT = {
    "conv1a.weight": (64, 1, 3, 3), "conv1a.bias": (64,),
    "conv1b.weight": (64, 64, 3, 3), "conv1b.bias": (64,),
    "conv2a.weight": (64, 64, 3, 3), "conv2a.bias": (64,),
    "conv2b.weight": (64, 64, 3, 3), "conv2b.bias": (64,),
    "conv3a.weight": (128, 64, 3, 3), "conv3a.bias": (128,),
    "conv3b.weight": (128, 128, 3, 3), "conv3b.bias": (128,),
    "conv4a.weight": (128, 128, 3, 3), "conv4a.bias": (128,),
    "conv4b.weight": (128, 128, 3, 3), "conv4b.bias": (128,),
    "convPa.weight": (256, 128, 3, 3), "convPa.bias": (256,),
    "convPb.weight": (65, 256, 1, 1), "convPb.bias": (65,),
    "convDa.weight": (256, 128, 3, 3), "convDa.bias": (256,),
    "convDb.weight": (256, 256, 1, 1), "convDb.bias": (256,),
}


def test_superpoint_has_the_official_state_dict_layout():
    layout = {k: tuple(v.shape) for k, v in SuperPointNet().state_dict().items()}
    assert list(layout.items()) == list(SUPERPOINT_V1_LAYOUT.items())


def _random_superpoint(path: Path) -> Path:
    torch.manual_seed(0)
    torch.save(SuperPointNet().state_dict(), path)
    return path


def test_superpoint_runs_on_random_weights(tmp_path):
    with torch.inference_mode():
        heatmap, coarse = SuperPointNet()(torch.rand(2, 1, 240, 320))
    assert heatmap.shape == (2, 240, 320) and coarse.shape == (2, 256, 30, 40)
    assert float(heatmap.min()) >= 0.0 and float(heatmap.max()) <= 1.0
    params = SuperPointParams(weights=str(_random_superpoint(tmp_path / "random.pth")),
                              max_keypoints=300)
    features = SuperPoint(params).extract(textured_image())
    assert 0 < len(features) <= 300 and features.dimension == 256
    np.testing.assert_allclose(np.linalg.norm(features.descriptors, axis=1), 1.0, atol=1e-5)
    x, y = features.keypoints.T
    assert x.min() >= 4.5 and x.max() <= 320 - 4.5 and y.min() >= 4.5 and y.max() <= 240 - 4.5
    assert (np.diff(features.scores) <= 0).all()


def test_superpoint_without_weights_names_the_file_and_where_it_is_published(
        no_weights_anywhere, tmp_path):
    with pytest.raises(InputError, match=r"superpoint_v1\.pth.*SuperPointPretrainedNetwork"):
        SuperPoint()
    assert isinstance(SuperPoint.contract_params(), str)
    recipe = tmp_path / "sp.yaml"
    recipe.write_text(f"extends: {REPO / 'recipes' / 'default.yaml'}\nname: sp\n"
                      "local_feature: {plugin: superpoint}\n")
    with pytest.raises(InputError, match="magicleap/SuperPointPretrainedNetwork"):
        Components.from_recipe(load_recipe(recipe))


# --- weights search and errors ---------------------------------------------------------------

FAKE = WeightsFile("fake.pth", "fakes", "https://example.invalid/fake.pth", "0" * 64,
                   "nobody", "none", aliases=("other-fake.pth",))


def test_search_order_explicit_then_rlocs_weights_then_torch_hub(no_weights_anywhere):
    root = no_weights_anywhere
    hub = root / "torch" / "hub" / "checkpoints"
    listed = root / "weights" / "fakes"  # the <family>/<file> layout of ../shared/weights
    for directory in (hub, listed, root / "mine"):
        directory.mkdir(parents=True)
    (hub / "mine.pth").write_bytes(b"hub")
    assert resolve_weights("mine.pth", [FAKE], FAKE) == hub / "mine.pth"
    (listed / "mine.pth").write_bytes(b"listed")
    assert resolve_weights("mine.pth", [FAKE], FAKE) == listed / "mine.pth"
    (root / "mine" / "mine.pth").write_bytes(b"explicit")
    assert resolve_weights(str(root / "mine" / "mine.pth"), [FAKE], FAKE).read_bytes() == (
        b"explicit")


def test_a_directory_is_searched_for_the_default_file_and_its_aliases(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match=r"holds no fake\.pth"):
        resolve_weights(str(tmp_path / "empty"), [FAKE], FAKE)
    (tmp_path / "fakes").mkdir()
    (tmp_path / "fakes" / "other-fake.pth").write_bytes(b"x")
    with pytest.raises(InputError, match="sha256"):  # found; its bytes are not the official
        resolve_weights(str(tmp_path), [FAKE], FAKE)


def test_missing_weights_name_the_file_and_the_fix(no_weights_anywhere):
    with pytest.raises(InputError, match=r"fake\.pth not found.*example\.invalid.*download"):
        resolve_weights("fake.pth", [FAKE], FAKE)
    with pytest.raises(InputError, match="does not exist"):
        resolve_weights(str(no_weights_anywhere / "no" / "such.pth"), [FAKE], FAKE)


def test_wrong_checksum_names_the_file_and_the_url(tmp_path):
    bad = tmp_path / "r2d2_WASF_N16.pt"
    bad.write_bytes(b"not naver's file")
    with pytest.raises(InputError, match=r"r2d2_WASF_N16\.pt has sha256.*github\.com/naver"):
        R2D2(R2D2Params(weights=str(bad)))


def test_downloads_only_when_asked(no_weights_anywhere, monkeypatch):
    """Without ``download`` nothing is fetched; with it the file is fetched and checked
    (the fetch itself, over HTTP, is tests/test_weights_fetch.py's)."""
    fetched = []

    def fake_fetch(url, path, label):
        fetched.append(url)
        Path(path).write_bytes(b"x")
        return hashlib.sha256(b"x").hexdigest()

    monkeypatch.setattr(weights, "_fetch", fake_fetch)
    monkeypatch.delenv(weights.OFFLINE_ENV, raising=False)  # the suite's guard; no network
    with pytest.raises(InputError):
        resolve_weights("fake.pth", [FAKE], FAKE)
    assert fetched == []
    with pytest.raises(InputError, match="sha256"):  # the fake bytes fail the check
        resolve_weights("fake.pth", [FAKE], FAKE, download=True)
    assert fetched == [FAKE.url]


def test_a_mismatched_state_dict_is_an_input_error(tmp_path):
    state = SuperPointNet().state_dict()
    state.pop("convDb.bias")
    state["convPb.weight"] = torch.zeros(64, 256, 1, 1)
    torch.save(state, tmp_path / "mine.pth")
    with pytest.raises(InputError, match=r"mine\.pth does not fit.*missing.*convDb\.bias.*"
                                         r"wrong shape.*convPb\.weight"):
        SuperPoint(SuperPointParams(weights=str(tmp_path / "mine.pth")))


def test_unreadable_and_unsafe_checkpoints_are_input_errors(tmp_path):
    (tmp_path / "junk.pth").write_bytes(b"\x00not a checkpoint")
    with pytest.raises(InputError, match="cannot be read"):
        SuperPoint(SuperPointParams(weights=str(tmp_path / "junk.pth")))
    # A pickle beyond tensors is unpickled only for naver's own files (checked by sha256).
    torch.save({"net": "Quad_L2Net_ConfCFS()", "state_dict": {},
                "log": collections.defaultdict(list)}, tmp_path / "custom.pt")
    with pytest.raises(InputError, match="official files verified by their sha256"):
        R2D2(R2D2Params(weights=str(tmp_path / "custom.pt")))


def test_a_renamed_official_file_loads(shared_weights, tmp_path):
    copy = tmp_path / "my-r2d2.pt"
    copy.write_bytes((shared_weights / "r2d2" / "faster2d2_WASF_N16.pt").read_bytes())
    assert R2D2(R2D2Params(weights=str(copy))).weights_identity() == (
        "217daa3a166bfe9bf2b68c05c1607a09dd4d552ae1bbeda885479d504eefc14b")


class _Opens:
    """Unpickled, it opens ``path`` for writing: proof that a pickle's code ran."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self):
        return open, (str(self.path), "w")


def test_trust_is_decided_on_the_bytes_unpickled(shared_weights, tmp_path):
    """naver's file, loaded (and hashed) once, then replaced by a pickle that runs code, of
    the same size and modification time: the same path's new bytes are not trusted."""
    official = (shared_weights / "r2d2" / "faster2d2_WASF_N16.pt").read_bytes()
    path, ran = tmp_path / "my-r2d2.pt", tmp_path / "ran"
    path.write_bytes(official)
    load_r2d2(path)
    before = path.stat()
    payload = pickle.dumps(_Opens(ran))
    path.write_bytes(payload + b"\0" * (len(official) - len(payload)))
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))
    with pytest.raises(InputError, match="official files verified by their sha256"):
        load_r2d2(path)
    assert not ran.exists()


# --- device, threads, resizing and the pixel convention --------------------------------------

def test_device_choice():
    assert choose_device("cpu").type == "cpu"
    assert choose_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(PluginError, match="no CUDA"):
            choose_device("cuda")


class _Centroid(TorchLocalFeature):
    """A test detector: one keypoint at the intensity centroid, in network pixels (centre of
    the first pixel at 0), as every network's output is."""

    name = "centroid"
    weights_files = (FAKE,)

    def build_network(self, weights: Path) -> nn.Module:
        return nn.Identity()

    def detect(self, images: torch.Tensor) -> list[Detections]:
        found = []
        for grey in images.mean(1):
            rows, columns = torch.meshgrid(torch.arange(grey.shape[0]),
                                           torch.arange(grey.shape[1]), indexing="ij")
            weight = grey / grey.sum()
            point = torch.stack([(weight * columns).sum(), (weight * rows).sum()])[None]
            found.append(Detections(point, torch.ones(1), torch.ones(1, 1)))
        return found


def _blob(width: int, height: int, centre: tuple[float, float], sigma: float) -> np.ndarray:
    """A Gaussian blob whose centre is ``centre`` in COLMAP pixels (pixel i spans [i, i+1])."""
    x = np.arange(width) + 0.5 - centre[0]
    y = np.arange(height) + 0.5 - centre[1]
    blob = np.exp(-(y[:, None] ** 2 + x[None] ** 2) / (2 * sigma**2))
    return np.repeat((255 * blob).round().astype(np.uint8)[..., None], 3, axis=2)


@pytest.mark.parametrize("max_size", [None, 997, 250, 97])
def test_resized_keypoints_map_back_to_full_resolution_colmap_pixels(tmp_path, max_size):
    (tmp_path / "w.pth").write_bytes(b"")
    detector = _Centroid(LearnedFeatureParams(weights=str(tmp_path / "w.pth"),
                                              max_size=max_size))
    centre = (612.3, 281.7)
    found = detector.extract(_blob(1201, 601, centre, sigma=40.0)).keypoints[0]
    # A mapping off by half a network pixel is off by 0.5 / scale: ten times the tolerance.
    inverse_scale = 1201 / min(max_size or 1201, 1201)
    np.testing.assert_allclose(found, centre, atol=0.05 * inverse_scale)


def test_resize_scale_and_mapping():
    image = np.zeros((601, 1201, 3), np.uint8)
    resized, scale = resize_to_max_size(image, 250)
    assert resized.shape == (125, 250, 3)
    np.testing.assert_allclose(scale, [250 / 1201, 125 / 601])
    # The centre of the resized image's first pixel is the centre of the full image's first
    # 1/scale x 1/scale block.
    np.testing.assert_allclose(network_to_colmap(np.zeros((1, 2)), scale)[0],
                               0.5 / scale, rtol=1e-6)
    assert resize_to_max_size(image, 2000)[0] is image


def test_plugins_leave_torch_threads_alone(tmp_path):
    """torch's thread count is process-wide: no plugin param sets it (the last built won)."""
    (tmp_path / "w.pth").write_bytes(b"")
    with pytest.raises(ValidationError, match="threads"):
        LearnedFeatureParams(weights=str(tmp_path / "w.pth"), threads=1)
    before = torch.get_num_threads()
    _Centroid(LearnedFeatureParams(weights=str(tmp_path / "w.pth")))
    assert torch.get_num_threads() == before
