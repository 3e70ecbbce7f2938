"""Suite-wide settings."""

import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

# The repository root holds eval/, planners/ and baselines/, which install as hybridnav.eval,
# hybridnav.planners and hybridnav.baselines. `python -m pytest` puts the root on sys.path, where
# `import eval` would quietly work and `import hybridnav` would bypass the install; the tests import
# what was installed, nothing else.
ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != ROOT]

from hybridnav.gl import choose_gl_backend  # noqa: E402 - after the path is fixed, before any test imports mujoco

choose_gl_backend()


@pytest.fixture(autouse=True, scope="session")
def one_torch_thread() -> Iterator[None]:
    """The test nets are tiny: on a small shared CI machine extra OpenMP threads only stall at barriers, which
    made the suite several times slower under load."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def bf16_units(monkeypatch: pytest.MonkeyPatch) -> None:
    """Let bf16 settings run on a CPU without bf16 arithmetic (emulated, slow), so that their numerics are
    tested on every machine; without this, hybridnav.precision refuses them there."""
    monkeypatch.setattr("hybridnav.precision.native_bf16", lambda device: True)


@pytest.fixture
def no_bf16_units(monkeypatch: pytest.MonkeyPatch) -> None:
    """A machine without bf16 arithmetic, wherever the suite runs."""
    monkeypatch.setattr("hybridnav.precision.native_bf16", lambda device: False)
