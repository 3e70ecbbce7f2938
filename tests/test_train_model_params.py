"""`hybridnav train --model-param`: a model variant (a plugin's too) trains without editing profiles.py,
and a wrong key fails in one line before any training starts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hybridnav.cli.main import main
from hybridnav.data.recon import write_recon
from hybridnav.data.synthetic import drive, synthetic_record


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("recon")
    for i in range(4):
        pos, yaw = drive(44, 1.0, 0.1 * (i - 1.5), start=(5.0 * i, 0.0, 0.3 * i))
        write_recon(
            out / f"jackal_2019-08-02-16-23-{i:02d}_0_r00.hdf5",
            synthetic_record(pos, yaw, width=128, height=96, with_depth=False, seed=i),
        )
    return out


def trained_config(data_dir: Path, out: Path, *params: str) -> dict:
    """The constructor config a one-epoch quick GNM run with these --model-param values saved."""
    args = [a for param in params for a in ("--model-param", param)]
    assert (
        main(["train", "gnm", "--profile", "tiny", "--epochs", "1", "--data", str(data_dir), "--out", str(out), *args])
        == 0
    )
    epoch = json.loads((out / "latest.json").read_text())["checkpoint"]
    return json.loads((out / epoch / "config.json").read_text())["config"]


def test_model_param_reaches_the_constructor_and_the_checkpoint(data_dir, tmp_path):
    config = trained_config(data_dir, tmp_path / "gnm", "horizon=7", "alpha=0.25")
    assert config["horizon"] == 7 and config["alpha"] == 0.25
    assert config["width_mult"] == 0.25  # the quick profile's other kwargs are kept


def test_image_size_model_params_set_the_size_frames_are_read_at(data_dir, tmp_path):
    config = trained_config(data_dir, tmp_path / "gnm", "image_width=48", "image_height=36")
    assert (config["image_width"], config["image_height"]) == (48, 36)  # not the profile's, silently


def test_unknown_model_param_is_a_one_line_error_before_training(data_dir, tmp_path, capsys):
    out = tmp_path / "gnm"
    assert (
        main(
            [
                "train",
                "gnm",
                "--profile",
                "tiny",
                "--data",
                str(data_dir),
                "--out",
                str(out),
                "--model-param",
                "horizonn=7",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "horizonn" in err and "horizon" in err
    assert not out.exists() or not any(out.iterdir())  # nothing was trained or written


def test_model_param_needs_key_equals_value(data_dir, tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(
            [
                "train",
                "gnm",
                "--profile",
                "tiny",
                "--data",
                str(data_dir),
                "--out",
                str(tmp_path),
                "--model-param",
                "horizon",
            ]
        )
    assert "KEY=VALUE" in capsys.readouterr().err
