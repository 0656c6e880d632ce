"""The EfficientNet-B0 trunk and every weight loader: ImageNet files, --init-weights, checkpoints.

The trunk must be efficientnet-pytorch's own B0 feature layers (the ImageNet file loads by name);
every loader counts what it copied and refuses, in one line with exit status 2, a file of which
nothing fits, one that lacks a tensor the model needs, and a checkpoint of the old model layout.
"""

from __future__ import annotations

from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
efficientnet_pytorch = pytest.importorskip("efficientnet_pytorch")

from test_cli_errors import invoke, one_line_error, train_args, write_checkpoint  # noqa: E402

from sdprep.bev.checkpoint import load_image_weights  # noqa: E402
from sdprep.bev.model import B0_UNUSED, BlosBev, ModelConfig  # noqa: E402

# B0 at a tiny image size (the trunk is fully convolutional; strides 16 and 32 give 2 x 4 and 1 x 2)
TINY_B0 = {"variant": "lss", "width": 4, "image_hw": (32, 64), "bev_hw": (16, 48)}


def reference_b0():
    return efficientnet_pytorch.EfficientNet.from_name("efficientnet-b0")


def test_the_trunk_is_efficientnet_pytorchs_b0_feature_layers():
    ours = BlosBev(ModelConfig(**TINY_B0)).lift.trunk
    ref = reference_b0()
    kept = {k: v.shape for k, v in ref.state_dict().items() if k.split(".")[0] not in B0_UNUSED}
    assert {k: v.shape for k, v in ours.state_dict().items()} == kept
    n_ref = sum(p.numel() for n, p in ref.named_parameters() if n.split(".")[0] not in B0_UNUSED)
    assert sum(p.numel() for p in ours.parameters()) == n_ref == 3_595_388
    # efficientnet-pytorch's whole B0 (classifier included) is the published 5.29 M
    assert sum(p.numel() for p in ref.parameters()) == 5_288_548
    # with the same weights it computes extract_endpoints' reductions 4 and 5 exactly
    ours.load_state_dict({k: v for k, v in ref.state_dict().items() if k in kept})
    ours.eval(), ref.eval()
    x = torch.randn(2, 3, 64, 96, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        r4, r5 = ours(x)
        ends = ref.extract_endpoints(x)
    assert r4.shape == (2, 112, 4, 6) and r5.shape == (2, 320, 2, 3)
    assert torch.equal(r4, ends["reduction_4"]) and torch.equal(r5, ends["reduction_5"])


def test_an_efficientnet_pytorch_state_dict_loads_every_trunk_tensor(tmp_path):
    ref = reference_b0()
    path = tmp_path / "efficientnet-b0.pth"
    torch.save(ref.state_dict(), path)  # the published file is this state dict with ImageNet values
    model = BlosBev(ModelConfig(**TINY_B0))
    lines: list[str] = []
    copied, total = load_image_weights(model, path, lines.append)
    need = [k for k, v in model.lift.trunk.state_dict().items() if v.dim() > 0]
    assert copied == total == len(need)
    state = ref.state_dict()
    assert all(torch.equal(v, state[k]) for k, v in model.lift.trunk.state_dict().items())
    (line,) = lines
    assert f"copied {copied} of the trunk's {total} tensors" in line and "sha256" in line
    assert "_fc" in line  # the classifier the trunk leaves out is named, not silently dropped


def test_image_weights_through_the_cli(bev_stores, tmp_path):
    store = bev_stores["mini_train"]
    path = tmp_path / "b0.pth"
    torch.save(reference_b0().state_dict(), path)
    args = ["--image-trunk", "efficientnet-b0", "--steps", 1, "--batch-size", 1]
    ok = invoke(*train_args(store, tmp_path / "ok", *args, "--image-weights", path, model="lss"))
    assert ok.exit_code == 0, ok.output
    assert "--image-weights" in ok.output and "tensors" in ok.output and "copied" in ok.output

    nothing = tmp_path / "nothing.pth"
    torch.save({"conv.weight": torch.zeros(8, 3, 3, 3), "fc.bias": torch.zeros(10)}, nothing)
    line = one_line_error(
        invoke(*train_args(store, tmp_path / "a", *args, "--image-weights", nothing, model="lss")), nothing
    )
    assert "none of the 2 tensors" in line

    partial = tmp_path / "partial.pth"
    state = reference_b0().state_dict()
    del state["_blocks.3._depthwise_conv.weight"]
    torch.save(state, partial)
    line = one_line_error(
        invoke(*train_args(store, tmp_path / "b", *args, "--image-weights", partial, model="lss")), partial
    )
    assert "_blocks.3._depthwise_conv.weight" in line


def test_image_weights_need_a_b0_camera_model(bev_stores, tmp_path):
    store = bev_stores["mini_train"]
    path = tmp_path / "b0.pth"
    torch.save(reference_b0().state_dict(), path)
    for model, trunk in (("lss", "small"), ("sd_only", "efficientnet-b0")):
        line = one_line_error(
            invoke(
                *train_args(
                    store, tmp_path / model, "--image-trunk", trunk, "--image-weights", path, model=model
                )
            )
        )
        assert "efficientnet-b0" in line


def test_init_weights_of_which_nothing_fits_is_one_line(bev_stores, tmp_path):
    store = bev_stores["mini_train"]
    foreign = tmp_path / "foreign.pt"
    torch.save({"encoder.weight": torch.zeros(5, 5)}, foreign)
    line = one_line_error(invoke(*train_args(store, tmp_path / "run", "--init-weights", foreign)), foreign)
    assert "only 0 of the 1 tensors" in line
    # and a file that fits says how much it copied
    ckpt = write_checkpoint(store, "sd_only", tmp_path / "sd.pt")
    ok = invoke(*train_args(store, tmp_path / "ok", "--init-weights", ckpt, "--steps", 1))
    assert ok.exit_code == 0, ok.output
    assert "--init-weights" in ok.output and "copied" in ok.output


def _old_layout(store: Path, tmp_path: Path) -> Path:
    """A checkpoint as the layout before the paper's channel plan wrote it (no ``layout`` key)."""
    path = write_checkpoint(store, "sd_only", tmp_path / "new.pt")
    doc = torch.load(path, weights_only=True)
    del doc["layout"]
    old = tmp_path / "old.pt"
    torch.save(doc, old)
    return old


@pytest.mark.parametrize("option", ["--init-weights", "--resume", "evaluate --checkpoint"])
def test_a_checkpoint_of_the_old_layout_is_refused_naming_the_mismatch(option, bev_stores, tmp_path):
    from test_cli_errors import READERS

    store = bev_stores["mini_train"]
    old = _old_layout(store, tmp_path)
    line = one_line_error(invoke(*READERS[option](store, old, tmp_path)), option)
    assert "layout 1" in line and "layout 2" in line


def test_evaluate_prints_what_it_loaded(bev_stores, tmp_path):
    ckpt = write_checkpoint(bev_stores["mini_train"], "sd_only", tmp_path / "sd.pt")
    out = invoke("evaluate", "--store", bev_stores["mini_val"], "--checkpoint", ckpt)
    assert out.exit_code == 0, out.output
    n = sum(1 for v in torch.load(ckpt, weights_only=True)["model"].values() if v.dim() > 0)
    assert f"copied {n} of the model's {n} tensors" in out.output
