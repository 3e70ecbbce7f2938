"""bf16 settings are refused in one line where the hardware has no bf16 arithmetic (hybridnav.precision), before
any data is read or any episode runs; where it has, they run (their numerics: test_gbpm, test_nav_stack)."""

from __future__ import annotations

from pathlib import Path

import fake_components as fakes
import pytest
import torch
from test_eval_harness import AGENT, write_config
from test_nav_stack import PeriodTracker

from hybridnav.baselines.gnm import GNM
from hybridnav.cli.main import main
from hybridnav.errors import HybridnavError
from hybridnav.eval.closed_loop.experiment import load_experiment
from hybridnav.models.gbpm import GBPM, GBPMGlobalModel
from hybridnav.models.lbpm import LBPM
from hybridnav.nav.config import StackConfig
from hybridnav.nav.stack import NavigationStack
from hybridnav.precision import native_bf16
from hybridnav.train.trainer import fit


def test_native_bf16_agrees_with_onednn() -> None:
    assert native_bf16(torch.device("cpu")) == torch.ops.mkldnn._is_mkldnn_bf16_supported()


def test_train_bf16_is_refused_before_any_data_is_read(no_bf16_units, tmp_path: Path, capsys) -> None:
    out = tmp_path / "gnm"
    code = main(
        ["train", "gnm", "--profile", "tiny", "--bf16", "--data", str(tmp_path / "not-read"), "--out", str(out)]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "--bf16" in err and "bf16 instructions" in err
    assert not out.exists()
    with pytest.raises(HybridnavError, match="bf16 training"):
        fit(GNM(width_mult=0.25), None, out, model_name="gnm", device="cpu", bf16=True)  # type: ignore[arg-type]
    assert not out.exists()


def test_bf16_inference_settings_are_refused(no_bf16_units, tmp_path: Path) -> None:
    with pytest.raises(HybridnavError, match="gbpm.*'bf16'.*fp32"):
        GBPMGlobalModel.from_module(GBPM(base_width=4, depth=2), tile=32, overlap=8, device="cpu", bf16=True)
    model = LBPM(
        context_size=2, width_mult=0.25, depth_mult=0.25, bev_channels=8, embed_dim=16, lift_channels=8, fuse_channels=8
    )
    with pytest.raises(HybridnavError, match="local_precision"):
        NavigationStack(model, fakes.TowardGoal(), PeriodTracker(), config=StackConfig(local_precision="bf16"))
    agent = AGENT.format(name="fan", extra="") + 'local_precision = "bf16"\n'
    with pytest.raises(HybridnavError, match=r"agents\[0\].*local_precision.*bf16 instructions"):
        load_experiment(write_config(tmp_path, agent))


def test_bf16_runs_where_the_hardware_has_it(bf16_units, tmp_path: Path) -> None:
    agent = AGENT.format(name="fan", extra="") + 'local_precision = "bf16"\n'
    assert load_experiment(write_config(tmp_path, agent)).agents[0].stack.local_precision == "bf16"
