"""The resnet_gem global descriptor: network layout, checkpoint loading, PCA whitening,
multi-scale, the contract, and the message without a checkpoint.

Checkpoints here are random initialisations written by the training's own save function;
trained ones come from tests/test_retrieval_training.py.
"""

import numpy as np
import pytest
import torch
import torchvision

from rlocs_core.cli.main import main
from rlocs_core.errors import InputError
from rlocs_core.retrieval.training.network import (
    GeM,
    NetworkConfig,
    ResNetGeM,
    save_network,
)
from rlocs_core.testing import check_plugin, textured_image
from rlocs_plugins.resnet_gem import ResNetGem, ResNetGemParams, learn_pca_whitening

from .conftest import strecha_scene


def random_checkpoint(path, depth=18, dim=32, learn_p=False, seed=0):
    torch.manual_seed(seed)
    save_network(ResNetGeM(NetworkConfig(depth=depth, dim=dim, learn_p=learn_p)), path)
    return path


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return random_checkpoint(tmp_path_factory.mktemp("weights") / "resnet_gem.pt")


def plugin(checkpoint, **params):
    return ResNetGem(ResNetGemParams(weights=str(checkpoint), depth=18, dim=32, max_size=128,
                                     device="cpu", **params))


def test_layout_is_torchvision_resnet_then_gem_fc_bn():
    network = ResNetGeM(NetworkConfig(depth=50, dim=512))
    keys = network.state_dict()
    trunk = torchvision.models.resnet50(weights=None).state_dict()
    # the trunk keeps torchvision's names, so its ImageNet state dict (without fc) fits
    assert {k.removeprefix("backbone.") for k in keys if k.startswith("backbone.")} == {
        k for k in trunk if not k.startswith("fc.")}
    assert keys["fc.weight"].shape == (512, 2048) and keys["bn.running_mean"].shape == (512,)
    assert keys["pool.p"].tolist() == [3.0]
    output = network.eval()(torch.rand(2, 3, 64, 96))
    assert output.shape == (2, 512)
    np.testing.assert_allclose(output.norm(dim=1).detach(), [1.0, 1.0], atol=1e-5)


def test_gem_is_the_mean_at_p_1_and_tends_to_the_max():
    features = torch.rand(2, 4, 5, 6)
    np.testing.assert_allclose(GeM(1.0)(features), features.mean((-2, -1)), rtol=1e-5)
    np.testing.assert_allclose(GeM(200.0)(features), features.amax((-2, -1)), rtol=0.05)
    assert isinstance(GeM(3.0, learnable=True).p, torch.nn.Parameter)
    assert "p" in dict(GeM(3.0).named_buffers())


def test_contract_with_whitening(checkpoint):
    check_plugin(plugin(checkpoint, whitening=True))


def test_multiscale_gives_one_unit_vector_of_dim(checkpoint):
    image = textured_image(0, 96, 128)
    single, multi = (plugin(checkpoint, multiscale=m) for m in (False, True))
    vector = multi.describe(image)
    assert vector.shape == (32,) and vector.dtype == np.float32
    assert abs(np.linalg.norm(vector) - 1) < 1e-5
    assert not np.allclose(vector, single.describe(image), atol=1e-4)


def test_mapping_batches_equal_single_images(checkpoint):
    descriptor = plugin(checkpoint, batch_size=3)
    images = [textured_image(seed) for seed in range(4)] + [textured_image(9, 200, 300)]
    named = descriptor.fit_describe((f"{i}.png", image) for i, image in enumerate(images))
    assert list(named) == [f"{i}.png" for i in range(5)] and descriptor.state() == {}
    for i, image in enumerate(images):
        np.testing.assert_allclose(named[f"{i}.png"], descriptor.describe(image), atol=1e-5)


def test_pca_whitening_decorrelates_the_map_descriptors():
    rng = np.random.default_rng(0)
    descriptors = rng.normal(size=(50, 8)) @ rng.normal(size=(8, 8)) + 3.0
    mean, projection = learn_pca_whitening(descriptors)
    assert projection.shape == (8, 8)
    whitened = (descriptors - mean) @ projection.T
    np.testing.assert_allclose(np.cov(whitened.T, bias=True), np.eye(8), atol=1e-4)
    # fewer descriptors than dimensions span only N - 1 directions after centring
    assert learn_pca_whitening(descriptors[:5])[1].shape == (4, 8)
    assert learn_pca_whitening(descriptors, max_dim=3)[1].shape == (3, 8)


def test_whitening_state_must_match_the_params(checkpoint):
    whitened = plugin(checkpoint, whitening=True)
    whitened.fit(textured_image(seed) for seed in range(4))
    with pytest.raises(InputError, match=r"built with whitening, but params\.whitening is false"):
        plugin(checkpoint).load_state(whitened.state())
    with pytest.raises(InputError, match="holds no whitening"):
        plugin(checkpoint, whitening=True).load_state({})


def test_a_checkpoint_of_another_depth_names_the_param(checkpoint):
    with pytest.raises(InputError, match=r"depth 18, but params\.depth is 50"):
        ResNetGem(ResNetGemParams(weights=str(checkpoint), depth=50, dim=32))


def test_checkpoints_load_strictly(tmp_path, checkpoint):
    payload = torch.load(checkpoint, weights_only=True)
    del payload["state_dict"]["fc.bias"]
    torch.save(payload, tmp_path / "cut.pt")
    with pytest.raises(InputError, match=r"1 missing \(fc\.bias\)"):
        plugin(tmp_path / "cut.pt")
    torch.save({"model": {}}, tmp_path / "other.pt")
    with pytest.raises(InputError, match="not a ResNet-GeM checkpoint"):
        plugin(tmp_path / "other.pt")
    # learned and fixed GeM p share one layout
    plugin(random_checkpoint(tmp_path / "learned.pt", learn_p=True))


def test_without_a_checkpoint_the_recipe_fails_at_start(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("RLOCS_WEIGHTS", raising=False)
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    scene = strecha_scene("fountain-P11")
    code = main(["--quiet", "map", "retrieval-resnet-gem", "--mapping", str(scene / "mapping"),
                 "--out", str(tmp_path / "map"), "--no-cache"])
    assert code == 2
    error = capsys.readouterr().err
    assert "params.weights 'resnet_gem.pt'" in error and "rlocs train retrieval" in error
    assert "Traceback" not in error and not (tmp_path / "map").exists()
    with pytest.raises(InputError, match=r"directory .* holds no resnet_gem\.pt"):
        ResNetGem(ResNetGemParams(weights=str(tmp_path)))
