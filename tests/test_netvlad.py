"""NetVLAD: the layer's arithmetic, the checkpoint layout of pytorch-NetVlad / Patch-NetVLAD
key by key, a forward pass and the global-descriptor contract on random weights, and a clear
message without the file."""

import io
import zipfile

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from rlocs_core.errors import InputError
from rlocs_core.registry.discovery import default_registry
from rlocs_core.testing import check_global_descriptor
from rlocs_core.testing.contracts import textured_image
from rlocs_plugins.netvlad import NetVLAD, NetVladParams, load_netvlad
from rlocs_plugins.networks.netvlad import NetVLADLayer, NetVLADNet

# Small networks on CPU: see tests/conftest.py, library_threads.
pytestmark = pytest.mark.usefixtures("single_threaded")

# (index in VGG16 `features`, in channels, out channels): the 13 convolutions to conv5_3
VGG16_CONVS = [(0, 3, 64), (2, 64, 64), (5, 64, 128), (7, 128, 128), (10, 128, 256),
               (12, 256, 256), (14, 256, 256), (17, 256, 512), (19, 512, 512), (21, 512, 512),
               (24, 512, 512), (26, 512, 512), (28, 512, 512)]


def expected_layout(clusters: int, vladv2: bool, pca: int | None) -> dict[str, tuple]:
    """Every key of the checkpoints' state_dict with its shape."""
    layout = {}
    for index, c_in, c_out in VGG16_CONVS:
        layout[f"encoder.{index}.weight"] = (c_out, c_in, 3, 3)
        layout[f"encoder.{index}.bias"] = (c_out,)
    layout["pool.conv.weight"] = (clusters, 512, 1, 1)
    if vladv2:
        layout["pool.conv.bias"] = (clusters,)
    layout["pool.centroids"] = (clusters, 512)
    if pca is not None:
        layout["WPCA.0.weight"] = (pca, clusters * 512, 1, 1)
        layout["WPCA.0.bias"] = (pca,)
    return layout


@pytest.mark.parametrize("clusters, vladv2, pca", [(64, False, None), (64, False, 4096),
                                                   (64, True, None), (16, False, 128)])
def test_state_dict_keys_and_shapes_are_the_checkpoints(clusters, vladv2, pca):
    with torch.device("meta"):  # shapes only: the 4096-d WPCA alone has 134M weights
        network = NetVLADNet(clusters, vladv2, pca)
    found = {key: tuple(value.shape) for key, value in network.state_dict().items()}
    assert found == expected_layout(clusters, vladv2, pca)


def test_layer_is_soft_assignment_vlad_with_intra_and_l2_normalisation():
    torch.manual_seed(0)
    layer = NetVLADLayer(clusters=5, dim=8)
    features = torch.randn(2, 8, 3, 4)
    out = layer(features)
    assert out.shape == (2, 40)
    # the definition, written out per cluster and location
    x = F.normalize(features, dim=1).flatten(2)  # (B, D, P)
    logits = torch.einsum("kd,bdp->bkp", layer.conv.weight[:, :, 0, 0], x)
    a = logits.softmax(dim=1)
    residuals = x[:, None] - layer.centroids[None, :, :, None]  # (B, K, D, P)
    vlad = (a[:, :, None] * residuals).sum(-1)
    vlad = F.normalize(F.normalize(vlad, dim=2).flatten(1), dim=1)
    torch.testing.assert_close(out, vlad, atol=1e-6, rtol=1e-5)
    torch.testing.assert_close(out.norm(dim=1), torch.ones(2))


def test_forward_pass_on_random_weights():
    torch.manual_seed(0)
    network = NetVLADNet(clusters=8, pca_dim=32).eval()
    with torch.inference_mode():
        raw = network(torch.randn(2, 3, 32, 48), whiten=False)
        whitened = network(torch.randn(2, 3, 32, 48))
    assert raw.shape == (2, 8 * 512) and whitened.shape == (2, 32)
    torch.testing.assert_close(whitened.norm(dim=1), torch.ones(2))


def nanne_checkpoint(network: NetVLADNet, parallel: bool = False) -> dict:
    """A checkpoint as pytorch-NetVlad's save_checkpoint writes it (numpy recalls too)."""
    state = network.state_dict()
    if parallel:  # nn.DataParallel wraps encoder and pool: encoder.module.0.weight
        state = {key.replace(".", ".module.", 1): value for key, value in state.items()}
    return {"epoch": 3, "state_dict": state, "best_score": np.float64(0.9),
            "recalls": {1: np.float64(0.85), 5: np.float64(0.94)}, "parallel": parallel}


@pytest.fixture(scope="module")
def checkpoint_file(tmp_path_factory):
    torch.manual_seed(1)
    path = tmp_path_factory.mktemp("netvlad") / "vgg16_netvlad.pth.tar"
    torch.save(nanne_checkpoint(NetVLADNet(clusters=16, pca_dim=64)), path)
    return path


def test_contract_on_a_checkpoint_with_random_weights(checkpoint_file):
    # 48 px: VGG16 on CPU costs about 1 s per 100x70 image on this busy machine
    plugin = default_registry().create("global_descriptor", "netvlad", {
        "weights": str(checkpoint_file), "max_size": 48, "device": "cpu"})
    check_global_descriptor(plugin)
    assert plugin.describe(textured_image(0)).shape == (64,)
    plugin.params = plugin.params.model_copy(update={"whitening": False})
    assert plugin.describe(textured_image(0)).shape == (16 * 512,)
    assert len(plugin.weights_identity()) == 64


def test_data_parallel_and_numpy1_checkpoints_load(tmp_path):
    torch.manual_seed(2)
    network = NetVLADNet(clusters=4, vladv2=True)
    path = tmp_path / "parallel.pth.tar"
    torch.save(nanne_checkpoint(network, parallel=True), path)
    # numpy 1 pickled scalars as numpy.core.multiarray.scalar: rewrite the pickle so
    with zipfile.ZipFile(path) as archive:
        members = {name: archive.read(name) for name in archive.namelist()}
    pickled = next(name for name in members if name.endswith("data.pkl"))
    assert b"numpy._core.multiarray" in members[pickled]
    members[pickled] = members[pickled].replace(b"numpy._core.multiarray",
                                                b"numpy.core.multiarray")
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    path.write_bytes(buffer.getvalue())
    loaded = load_netvlad(path)
    for key, value in network.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[key], value)


def test_missing_or_wrong_weights_say_which_file(tmp_path, monkeypatch):
    monkeypatch.setenv("RLOCS_WEIGHTS", str(tmp_path))
    with pytest.raises(InputError, match=r"pittsburgh_WPCA4096\.pth\.tar not found.*"
                                         r"github\.com/Nanne/pytorch-NetVlad.*Patch-NetVLAD"):
        NetVLAD()
    assert "needs a checkpoint" in NetVLAD.contract_params()
    other = tmp_path / "other.pt"
    torch.save({"state_dict": {"conv.weight": torch.zeros(1)}}, other)
    with pytest.raises(InputError, match=r"not a NetVLAD checkpoint: it has no pool\.centroids"):
        NetVLAD(NetVladParams(weights=str(other)))
    state = NetVLADNet(clusters=4).state_dict()
    state["pool.conv.weight"] = torch.zeros(4, 256, 1, 1)
    torch.save({"state_dict": state}, tmp_path / "bad_shape.pt")
    with pytest.raises(InputError, match=r"wrong shape \(pool\.conv\.weight \(4, 256, 1, 1\)"):
        NetVLAD(NetVladParams(weights=str(tmp_path / "bad_shape.pt")))
