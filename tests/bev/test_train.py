"""sdprep train / evaluate: checkpoints, resume, the paper's table, reproducible noisy evaluation."""

from __future__ import annotations

import json

import pytest

torch = pytest.importorskip("torch")

from click.testing import CliRunner  # noqa: E402
from sdprep_cli.main import cli  # noqa: E402

from sdprep.bev.config import TrainConfig  # noqa: E402
from sdprep.bev.train import evaluate, train  # noqa: E402


@pytest.fixture(scope="module")
def stores(bev_stores):
    return bev_stores  # mini_train and mini_val (tests/bev/conftest.py)


def test_train_checkpoints_resumes_and_logs(stores, tmp_path):
    cfg = TrainConfig(
        store=stores["mini_train"],
        out=tmp_path / "run",
        variant="sd_only",
        epochs=2,
        batch_size=4,
        width=8,  # the paper's 64 trains ~20x slower on CPU and tests nothing more here
        workers=0,
        val_store=stores["mini_val"],
        noise=True,
    )
    first = train(TrainConfig(**{**cfg.__dict__, "epochs": 1}), log=lambda s: None)
    assert first["epoch"] == 0 and first["loss"] > 0 and "val" in first
    resumed = train(TrainConfig(**{**cfg.__dict__, "resume": True}), log=lambda s: None)
    assert resumed["epoch"] == 1
    log = [json.loads(ln) for ln in (tmp_path / "run" / "log.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in log] == [0, 1]
    table = resumed["val"]
    assert set(table) == {"lane", "road_segment", "lane_divider", "road_divider", "mean"}
    assert set(table["mean"]) == {"0-50m", "50-100m", "100-150m", "150-200m", "all"}


def test_checkpoints_are_plain_data_and_resume_continues_bit_for_bit(stores, tmp_path):
    """Two epochs in one run equal one epoch, then --resume for the second (constant learning rate)."""
    cfg = TrainConfig(
        store=stores["mini_train"],
        out=tmp_path / "straight",
        variant="sd_only",
        epochs=2,
        width=8,
        workers=0,
        noise=True,
        schedule="constant",
    )
    train(cfg, log=lambda s: None)
    split = TrainConfig(**{**cfg.__dict__, "out": tmp_path / "split", "epochs": 1})
    train(split, log=lambda s: None)
    train(TrainConfig(**{**split.__dict__, "epochs": 2, "resume": True}), log=lambda s: None)
    a = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=True)
    b = torch.load(tmp_path / "split" / "checkpoint.pt", weights_only=True)
    assert a["epoch"] == b["epoch"] == 1
    assert a["model"].keys() == b["model"].keys()
    assert all(torch.equal(a["model"][k], b["model"][k]) for k in a["model"])
    for p, state in a["optimizer"]["state"].items():
        assert all(torch.equal(v, b["optimizer"]["state"][p][k]) for k, v in state.items())
    # the configs are JSON values, not pickled objects
    assert json.loads(json.dumps(a["train_config"]))["store"] == str(stores["mini_train"])
    assert json.loads(json.dumps(a["model_config"]))["bev_hw"] == [96, 400]


def test_evaluate_with_noise_is_reproducible_and_differs_from_clean(stores, tmp_path):
    train(
        TrainConfig(
            store=stores["mini_train"],
            out=tmp_path / "r",
            variant="sd_only",
            epochs=3,
            batch_size=4,
            workers=0,
            lr=3e-3,
            width=8,
        ),
        log=lambda s: None,
    )
    ckpt = tmp_path / "r" / "checkpoint.pt"
    a = evaluate(stores["mini_val"], ckpt, noise=True, seed=5)
    b = evaluate(stores["mini_val"], ckpt, noise=True, seed=5)
    clean = evaluate(stores["mini_val"], ckpt)
    assert a["iou"] == b["iou"]
    assert a["iou"] != clean["iou"]


def test_cli_train_and_evaluate(stores, tmp_path):
    run = CliRunner().invoke(
        cli,
        [
            "train",
            "--store",
            str(stores["mini_train"]),
            "--model",
            "concat",
            "--width",
            "8",
            "--out",
            str(tmp_path / "c"),
            "--epochs",
            "1",
            "--batch-size",
            "2",
            "--workers",
            "0",
            "--max-minutes",
            "0.2",
        ],
    )
    assert run.exit_code == 0, run.output
    assert "epoch 0: loss" in run.output
    ev = CliRunner().invoke(
        cli,
        [
            "evaluate",
            "--store",
            str(stores["mini_val"]),
            "--checkpoint",
            str(tmp_path / "c" / "checkpoint.pt"),
            "--out",
            str(tmp_path / "e.json"),
        ],
    )
    assert ev.exit_code == 0, ev.output
    assert "road_segment" in ev.output and "150-200m" in ev.output and "mean" in ev.output
    assert json.loads((tmp_path / "e.json").read_text())["variant"] == "concat"
    missing = CliRunner().invoke(
        cli, ["evaluate", "--store", str(stores["mini_val"]), "--checkpoint", str(tmp_path / "nope.pt")]
    )
    assert missing.exit_code == 2 and "not found" in missing.output


def test_width_and_local_initial_weights(stores, tmp_path):
    from sdprep.bev.train import load_checkpoint
    from sdprep.errors import ConfigError

    def run(out, variant, **kw):
        cfg = TrainConfig(
            store=stores["mini_train"],
            out=tmp_path / out,
            variant=variant,
            epochs=1,
            steps=2,  # two batches: the checkpoints are what is compared
            batch_size=4,
            workers=0,
            width=8,
            image_trunk="small",
            **kw,
        )
        train(cfg, log=lambda s: None)
        return tmp_path / out / "checkpoint.pt"

    lss, sd = run("lss", "lss"), run("sd", "sd_only")
    assert load_checkpoint(lss).cfg.width == 8 and load_checkpoint(lss).lift.trunk.out_channels == 32
    # a fused model starts from the lss run's camera branch and the sd_only run's SD branch
    fused = run("fused", "concat", init_weights=(lss, sd), lr=1e-12)
    got = torch.load(fused, weights_only=True)["model"]  # checkpoints are plain data
    cam, sd_w = "lift.trunk.net.0.0.weight", "sd.b1.0.0.weight"
    assert torch.allclose(got[cam], load_checkpoint(lss).state_dict()[cam], atol=1e-6)
    assert torch.allclose(got[sd_w], load_checkpoint(sd).state_dict()[sd_w], atol=1e-6)
    with pytest.raises(ConfigError, match="width 16"):
        train(
            TrainConfig(
                store=stores["mini_train"],
                out=tmp_path / "x",
                variant="lss",
                workers=0,
                width=16,
                image_trunk="small",
                init_weights=(lss,),
            ),
            log=lambda s: None,
        )


def test_cli_options_are_the_librarys_choices_and_defaults():
    from dataclasses import fields

    from sdprep_cli.train import train as command

    from sdprep.bev.config import RECIPE_FIELDS, RECIPES
    from sdprep.bev.model import VARIANTS

    params = {p.name: p for p in command.params}
    assert (
        tuple(params["variant"].type.choices) == VARIANTS == ("lss", "sd_only", "add", "concat", "cross_attn")
    )
    shared = [f for f in fields(TrainConfig) if f.name in params and f.name not in ("store", "val_store")]
    assert {f.name for f in shared} >= {"variant", "epochs", "batch_size", "lr", "width", "schedule", "seed"}
    for f in shared:
        if f.name in RECIPE_FIELDS:  # the recipe's value unless given; --help lists every recipe's
            assert params[f.name].default is None, f.name
            assert all(str(r) in params[f.name].help for r in RECIPES), f.name
        elif f.name != "init_weights":  # click's multiple option: () either way
            assert params[f.name].default == f.default, f.name
    # the paper recipe is the fields' own defaults; cpu-miniature is today's CPU settings
    assert RECIPES["paper"]["optimizer"] == "adam" and RECIPES["paper"]["weight_decay"] == 1e-7
    assert RECIPES["paper"]["steps"] == 200_000 and RECIPES["paper"]["image_trunk"] == "efficientnet-b0"


def test_a_recipe_sets_the_run_and_explicit_flags_override_it(stores, tmp_path):
    run = CliRunner().invoke(
        cli,
        ["train", "--store", str(stores["mini_train"]), "--model", "sd_only", "--recipe", "cpu-miniature",
         "--width", "4", "--steps", "3", "--batch-size", "2", "--workers", "0", "--out", str(tmp_path / "r")],
    )  # fmt: skip
    assert run.exit_code == 0, run.output
    assert "settings (recipe cpu-miniature" in run.output
    log = [json.loads(ln) for ln in (tmp_path / "r" / "log.jsonl").read_text().splitlines()]
    assert len(log) == 1 and log[0]["step"] == 3  # --steps 3 ended the first epoch (9 batches) early
    resolved = log[0]["settings"]["train"]
    assert resolved["recipe"] == "cpu-miniature" and resolved["optimizer"] == "adamw"  # the recipe's
    assert resolved["lr"] == 2e-3 and resolved["epochs"] == 10
    assert resolved["width"] == 4 and resolved["steps"] == 3 and resolved["batch_size"] == 2  # explicit
    assert log[0]["settings"]["model"]["width"] == 4
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    assert ckpt["step"] == 3 and ckpt["layout"] == 2


def test_the_cli_imports_without_torch():
    """torch is an optional extra: `sdprep --help` and the data-prep commands must not import it."""
    import subprocess
    import sys

    code = "import sys, sdprep_cli.main; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
