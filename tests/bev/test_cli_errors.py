"""Bad input to ``sdprep train`` / ``sdprep evaluate``: one line naming the file, exit status 2.

Checkpoints are read as data only: a pickle that would run code is refused before it runs (the
marker file its payload writes must never appear), through every option that reads one.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from click.testing import CliRunner  # noqa: E402
from sdprep_cli.main import cli  # noqa: E402

from sdprep.bev.checkpoint import save_checkpoint  # noqa: E402
from sdprep.bev.config import TrainConfig  # noqa: E402
from sdprep.bev.dataset import StoreDataset  # noqa: E402
from sdprep.bev.model import BlosBev  # noqa: E402
from sdprep.bev.train import model_config_for  # noqa: E402
from sdprep.store import open_store  # noqa: E402


def one_line_error(result, *names: object) -> str:
    """The one ``sdprep: error:`` line on stderr of a failed command (exit 2, no traceback), naming ``names``.

    stdout may hold what the command printed before the error (train's start line).
    """
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sdprep: error: "), result.output
    for name in names:
        assert str(name) in lines[0], (name, lines[0])
    return lines[0]


def invoke(*args: object):
    return CliRunner().invoke(cli, [str(a) for a in args])


def write_checkpoint(store: Path, variant: str, path: Path) -> Path:
    """A checkpoint of an untrained ``variant`` model at width 8, written as ``sdprep train`` writes one."""
    model = BlosBev(model_config_for(StoreDataset(store), variant, 8))
    opt = torch.optim.AdamW(model.parameters())
    save_checkpoint(path, model, opt, 0, TrainConfig(store=store, out=path.parent, variant=variant, width=8))
    return path


@pytest.fixture(scope="module")
def sd_checkpoint(bev_stores, tmp_path_factory) -> Path:
    return write_checkpoint(bev_stores["mini_train"], "sd_only", tmp_path_factory.mktemp("ck") / "sd.pt")


def train_args(
    store: Path, out: Path, *extra: object, model: str = "sd_only", workers: int = 0
) -> list[object]:
    return ["train", "--store", store, "--model", model, "--width", 8, "--epochs", 1, "--workers", workers,
            "--out", out, *extra]  # fmt: skip


# --- checkpoints that would run code ------------------------------------------------------------


class RunsCode:
    """Unpickling this calls exec(), which writes the marker file: what a hostile checkpoint does."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (exec, (f"open({str(self.marker)!r}, 'w').write('ran')",))


@pytest.fixture
def hostile(tmp_path) -> tuple[Path, Path]:
    """(a checkpoint whose unpickling runs code, the marker file that code writes)."""
    marker = tmp_path / "MARKER"
    path = tmp_path / "hostile.pt"
    torch.save({"model": RunsCode(marker), "model_config": {}, "optimizer": {}, "epoch": 0}, path)
    torch.load(path, weights_only=False)  # the payload works: a plain pickle load runs it
    assert marker.read_text() == "ran"
    marker.unlink()
    return path, marker


def _init_weights(store, ckpt, tmp):
    return train_args(store, tmp / "run", "--init-weights", ckpt)


def _resume(store, ckpt, tmp):
    (tmp / "run").mkdir()
    shutil.copy(ckpt, tmp / "run" / "checkpoint.pt")
    return train_args(store, tmp / "run", "--resume")


def _evaluate(store, ckpt, tmp):
    return ["evaluate", "--store", store, "--checkpoint", ckpt]


READERS = {"--init-weights": _init_weights, "--resume": _resume, "evaluate --checkpoint": _evaluate}


def _read_path(option: str, ckpt: Path, tmp: Path) -> Path:
    return tmp / "run" / "checkpoint.pt" if option == "--resume" else ckpt


@pytest.mark.parametrize("option", READERS)
def test_a_checkpoint_that_would_run_code_is_refused_unread(option, hostile, bev_stores, tmp_path):
    ckpt, marker = hostile
    result = invoke(*READERS[option](bev_stores["mini_train"], ckpt, tmp_path))
    line = one_line_error(result, option, _read_path(option, ckpt, tmp_path))
    assert "code" in line and "refused" in line
    assert not marker.exists()
    assert not (tmp_path / "run" / "log.jsonl").exists()


# --- damaged checkpoints ------------------------------------------------------------------------


def _damage(kind: str, good: Path, path: Path) -> Path:
    data = good.read_bytes()
    if kind == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif kind == "garbage":
        path.write_bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    else:
        path.write_bytes(b"")
    return path


@pytest.mark.parametrize("kind", ["truncated", "garbage", "empty"])
@pytest.mark.parametrize("option", READERS)
def test_a_damaged_checkpoint_is_one_line_naming_it(option, kind, sd_checkpoint, bev_stores, tmp_path):
    ckpt = _damage(kind, sd_checkpoint, tmp_path / f"{kind}.pt")
    result = invoke(*READERS[option](bev_stores["mini_train"], ckpt, tmp_path))
    line = one_line_error(result, option, _read_path(option, ckpt, tmp_path))
    assert "damaged or not a torch checkpoint" in line


def test_a_torch_file_that_is_no_checkpoint_is_named(bev_stores, tmp_path):
    path = tmp_path / "weights.pt"
    torch.save({"weights": torch.zeros(3)}, path)
    line = one_line_error(invoke("evaluate", "--store", bev_stores["mini_val"], "--checkpoint", path), path)
    assert "no model, model_config" in line


def test_evaluate_reads_a_good_checkpoint(sd_checkpoint, bev_stores):
    result = invoke("evaluate", "--store", bev_stores["mini_val"], "--checkpoint", sd_checkpoint)
    assert result.exit_code == 0, result.output
    loaded, table = result.output.split("\n", 1)
    assert loaded.endswith("copied 62 of the model's 62 tensors")  # every loader says what it copied
    assert table.startswith("sd_only on ")


# --- stores -------------------------------------------------------------------------------------


def _not_a_store(tmp: Path) -> Path:
    folder = tmp / "folder.zarr"
    folder.mkdir()
    (folder / "notes.txt").write_text("not a store\n")
    return folder


@pytest.mark.parametrize("bad", ["missing", "not a store"])
@pytest.mark.parametrize("command", ["train", "train --val-store", "evaluate"])
def test_a_missing_or_foreign_store_is_one_line_naming_it(command, bad, sd_checkpoint, bev_stores, tmp_path):
    store = tmp_path / "nowhere.zarr" if bad == "missing" else _not_a_store(tmp_path)
    good = bev_stores["mini_train"]
    args = {
        "train": train_args(store, tmp_path / "run"),
        "train --val-store": train_args(good, tmp_path / "run", "--val-store", store),
        "evaluate": ["evaluate", "--store", store, "--checkpoint", sd_checkpoint],
    }[command]
    line = one_line_error(invoke(*args), store)
    assert ("not found" if bad == "missing" else "is not an sdprep store") in line


# --- camera images ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def store_missing_images(bev_stores, tmp_path_factory) -> tuple[Path, Path]:
    """(a copy of mini_train whose camera paths all name one absent file, that file)."""
    copy = tmp_path_factory.mktemp("cams") / "mini_train.zarr"
    shutil.copytree(bev_stores["mini_train"], copy)
    for cache in ("cam_image", "cam_jpeg"):  # without its camera cache the Dataset decodes the JPEGs
        if (copy / cache).exists():
            shutil.rmtree(copy / cache)
    root, manifest = open_store(copy, mode="r+")
    root["cam_path"][:] = np.full(root["cam_path"].shape, "samples/CAM_FRONT/gone.jpg")
    missing = Path(manifest.dataroot) / "samples" / "CAM_FRONT" / "gone.jpg"
    assert not missing.exists()
    return copy, missing


@pytest.mark.parametrize("workers", [0, 2])  # 2: the error is raised in a loader worker process
def test_a_missing_camera_image_while_training_is_one_line_naming_it(workers, store_missing_images, tmp_path):
    store, missing = store_missing_images
    args = train_args(store, tmp_path / "run", model="lss", workers=workers)
    line = one_line_error(invoke(*args), missing)
    assert "not found" in line and "DataLoader" not in line


def test_a_missing_camera_image_while_evaluating_is_one_line_naming_it(store_missing_images, tmp_path):
    store, missing = store_missing_images
    ckpt = write_checkpoint(store, "lss", tmp_path / "lss.pt")
    line = one_line_error(invoke("evaluate", "--store", store, "--checkpoint", ckpt), missing)
    assert "not found" in line
