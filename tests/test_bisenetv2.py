"""The paper's segmentation network: every Table 2 config builds and runs at the input size,
its switches add the modules they name, ISSA reaches every position, checkpoints round-trip
strictly, and the ``bisenetv2`` segmenter meets the Segmenter contract."""

from pathlib import Path

import numpy as np
import pytest
import torch
from torchvision.ops import DeformConv2d

from rlocs_core.errors import InputError
from rlocs_core.registry.discovery import default_registry
from rlocs_core.segmentation.bisenetv2.checkpoint import load_network, save_checkpoint
from rlocs_core.segmentation.bisenetv2.config import BiSeNetV2Config
from rlocs_core.segmentation.bisenetv2.context import (
    ASPP,
    InterlacedSparseSelfAttention,
)
from rlocs_core.segmentation.bisenetv2.heads import ESPCNHead
from rlocs_core.segmentation.bisenetv2.network import BiSeNetV2
from rlocs_core.segmentation.training import CONFIGS_DIR, load_training_config
from rlocs_core.testing import check_plugin
from rlocs_plugins.bisenetv2 import BiSeNetV2Params, BiSeNetV2Segmenter

TABLE2 = sorted(CONFIGS_DIR.glob("bisenetv2-*.yaml"))
#: (aspp, dcn, espcn, issa) of each shipped config: the rows of the paper's Table 2
# Small networks on CPU: see tests/conftest.py, library_threads.
pytestmark = pytest.mark.usefixtures("single_threaded")

ROWS = {"bisenetv2-baseline": (False, False, False, False),
        "bisenetv2-aspp": (True, False, False, False),
        "bisenetv2-aspp-dcn": (True, True, False, False),
        "bisenetv2-aspp-dcn-espcn": (True, True, True, False),
        "bisenetv2-full": (True, True, True, True)}


def _has(network: torch.nn.Module, kind: type) -> bool:
    return any(isinstance(module, kind) for module in network.modules())


def test_the_shipped_configs_are_the_rows_of_table2():
    assert {path.stem for path in TABLE2} == set(ROWS)
    for path in TABLE2:
        network = load_training_config(path).network
        assert (network.aspp, network.dcn, network.espcn, network.issa) == ROWS[path.stem]


@pytest.mark.parametrize("path", TABLE2, ids=lambda path: path.stem)
def test_every_table2_config_runs_at_the_input_size(path):
    config = load_training_config(path).network
    torch.manual_seed(0)
    network = BiSeNetV2(config).eval()
    assert _has(network, ASPP) == config.aspp
    assert _has(network, DeformConv2d) == config.dcn
    assert _has(network, ESPCNHead) == config.espcn
    assert _has(network, InterlacedSparseSelfAttention) == config.issa
    with torch.no_grad():
        logits = network(torch.randn(2, 3, 64, 128))
        odd, aux = network(torch.randn(1, 3, 50, 70), with_aux=True)  # not multiples of 32
    assert logits.shape == (2, 19, 64, 128) and torch.isfinite(logits).all()
    assert odd.shape == (1, 19, 50, 70)
    assert [a.shape for a in aux] == [(1, 19, 50, 70)] * 4


def test_issa_connects_every_position_with_every_other():
    # Long-range then short-range attention: an output position depends on all inputs,
    # also across the zero padding of a map that is no multiple of the block size.
    torch.manual_seed(0)
    issa = InterlacedSparseSelfAttention(8, 4, (2, 3)).eval()
    x = torch.randn(1, 8, 5, 7, requires_grad=True)
    issa(x)[0, :, 4, 6].sum().backward()
    assert (x.grad.abs().sum(dim=1) > 0).all()


def test_sum_aggregation_replaces_bga():
    network = BiSeNetV2(BiSeNetV2Config(aggregation="sum", head_channels=32)).eval()
    assert not any("detail_down" in key for key in network.state_dict())
    with torch.no_grad():
        assert network(torch.randn(1, 3, 64, 64)).shape == (1, 19, 64, 64)


def test_checkpoint_round_trip_is_exact_and_strict(tmp_path):
    torch.manual_seed(1)
    config = load_training_config(CONFIGS_DIR / "bisenetv2-full.yaml").network
    network = BiSeNetV2(config).eval()
    path = save_checkpoint(tmp_path / "model.pt", network)
    loaded, data = load_network(path)
    assert loaded.config == config
    assert set(data["versions"]) == {"rlocs", "torch", "torchvision"}
    for key, value in network.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key
    x = torch.randn(1, 3, 64, 96)
    with torch.no_grad():
        assert torch.equal(loaded(x), network(x))

    data["state_dict"].pop("head.classify.bias")
    torch.save(data, tmp_path / "missing_key.pt")
    with pytest.raises(InputError, match=r"missing_key\.pt does not fit.*head\.classify\.bias"):
        load_network(tmp_path / "missing_key.pt")
    data = torch.load(path, weights_only=True)
    data["config"]["issa"] = False  # the weights hold ISSA's tensors: unexpected keys
    torch.save(data, tmp_path / "other_config.pt")
    with pytest.raises(InputError, match=r"other_config\.pt does not fit.*semantic\.context"):
        load_network(tmp_path / "other_config.pt")


def test_bad_checkpoint_files_are_named_with_the_fix(tmp_path):
    with pytest.raises(InputError, match=r"absent\.pt does not exist.*rlocs train segmenter"):
        load_network(tmp_path / "absent.pt")
    (tmp_path / "garbage.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(InputError, match=r"garbage\.pt cannot be read"):
        load_network(tmp_path / "garbage.pt")
    torch.save({"weights": torch.zeros(1)}, tmp_path / "foreign.pt")
    with pytest.raises(InputError, match=r"foreign\.pt is not a rlocs-bisenetv2 checkpoint"):
        load_network(tmp_path / "foreign.pt")


def test_segmenter_plugin_meets_the_contract(tmp_path):
    # No published weights exist: a freshly initialised network, saved by rlocs' own
    # checkpoint writer, stands in for a trained one.
    torch.manual_seed(2)
    network = BiSeNetV2(BiSeNetV2Config(espcn=True, head_channels=64)).eval()
    path = save_checkpoint(tmp_path / "model.pt", network)
    info = default_registry().get("segmenter", "bisenetv2")
    assert info.cls is BiSeNetV2Segmenter
    for weights in (path, tmp_path):  # the file, or a training output directory
        plugin = BiSeNetV2Segmenter(BiSeNetV2Params(weights=str(weights), device="cpu",
                                                    max_size=96))
        check_plugin(plugin)
    image = np.random.default_rng(0).integers(0, 256, (120, 200, 3), dtype=np.uint8)
    labels = plugin.segment(image)
    assert labels.shape == (120, 200) and labels.max() < 19
    assert plugin.weights_identity() is not None


def test_segmenter_plugin_without_a_checkpoint_says_how_to_get_one(tmp_path):
    with pytest.raises(InputError, match=r"nothing\.pt does not exist.*rlocs train segmenter"):
        BiSeNetV2Segmenter(BiSeNetV2Params(weights=str(tmp_path / "nothing.pt")))
    with pytest.raises(InputError, match=r"holds no BiSeNetV2 checkpoint.*rlocs train segmenter"):
        BiSeNetV2Segmenter(BiSeNetV2Params(weights=str(tmp_path)))
    with pytest.raises(InputError, match=r"needs `weights`.*rlocs train segmenter"):
        BiSeNetV2Segmenter()
    assert isinstance(BiSeNetV2Segmenter.contract_params(), str)


def test_configs_reject_unknown_switches():
    with pytest.raises(ValueError, match="extra"):
        BiSeNetV2Config(aspp=True, dcnn=True)
    assert Path(CONFIGS_DIR).is_dir()
