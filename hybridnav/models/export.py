"""Frozen parts of a network exported to ONNX and run by ONNX Runtime, for the decision step.

Why: at batch 1 on a CPU, PyTorch's eager mode spends most of a small network's time outside the
arithmetic. It dispatches every operator from Python, keeps BatchNorm as its own pass, and sends the
1×1 and 3×3 convolutions of a one-image batch to its generic im2col path. ONNX Runtime folds
BatchNorm into the convolutions, fuses the activations, and runs the convolutions through
pre-packed MLAS kernels, so the same parts run several times faster than in eager mode (measured per part
in docs/speed.md, "The LBPM decision step").

The exported graph is a copy of the weights at export time. Whoever holds it drops it when the
weights change, just as the LBPM feature cache does. Export uses PyTorch's TorchScript-based ONNX
exporter, the one that needs no onnxscript. It is deprecated from PyTorch 2.9 on but present in the
pinned 2.13, and the warnings it prints on each export are silenced here.
"""

from __future__ import annotations

import io
import warnings
from abc import abstractmethod
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
import torch
from torch import nn

from hybridnav.device import onnxruntime_available
from hybridnav.errors import HybridnavError
from hybridnav.interfaces import ExportablePlanner

RUNTIMES = ("torch", "onnxruntime")


class ExportedGraph:
    """`module`'s forward as an ONNX Runtime session: torch tensors in, torch tensors out, CPU only.

    Dimension 0 of every input and output is left free, so one graph serves any batch of frames. The
    session runs in the calling thread by default (`threads = 1`). At batch 1 a second thread buys little,
    and beside torch's OpenMP threads, which spin after each parallel region unless OMP_WAIT_POLICY=PASSIVE,
    ONNX Runtime's own pool fights them for the cores, and a step with both pools at 2 threads took several
    times as long as with one (docs/speed.md, "The LBPM decision step").
    """

    def __init__(self, module: nn.Module, example: Sequence[torch.Tensor], name: str, threads: int = 1) -> None:
        if not onnxruntime_available():
            raise HybridnavError(
                f"{name}: the onnxruntime runtime needs the packages onnx and onnxruntime; "
                'pip install onnx onnxruntime, or set local_runtime = "torch"'
            )
        import onnxruntime as ort

        inputs = [f"input{i}" for i in range(len(example))]
        modes = [(m, m.training) for m in module.modules()]  # wrappers and the modules they hold may differ
        module.eval()
        buffer = io.BytesIO()
        try:
            with warnings.catch_warnings(), torch.no_grad():
                warnings.simplefilter("ignore")
                torch.onnx.export(
                    module,
                    tuple(example),
                    buffer,
                    dynamo=False,
                    input_names=inputs,
                    dynamic_axes={k: {0: "batch"} for k in inputs},
                )
        except Exception as exc:  # the exporter raises assorted types, with the whole graph in the message
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise HybridnavError(
                f"{name}: cannot export to ONNX ({type(exc).__name__}: {first[:200]}); set "
                'local_runtime = "torch", or move the operator into the part\'s tail'
            ) from exc
        finally:
            for m, training in modes:
                m.training = training
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.inter_op_num_threads = 1
        options.log_severity_level = 3  # warnings about unused initialisers are noise here
        self.session = ort.InferenceSession(buffer.getvalue(), options, providers=["CPUExecutionProvider"])
        self.inputs, self.name = inputs, name

    def __call__(self, *tensors: torch.Tensor) -> torch.Tensor | tuple[torch.Tensor, ...]:
        """The module's outputs: one tensor when it returns one, else a tuple in its order."""
        if any(t.device.type != "cpu" for t in tensors):
            raise HybridnavError(
                f"{self.name}: the onnxruntime runtime runs on the CPU, got a tensor on "
                f'{tensors[0].device}; set local_runtime = "torch" for a model on a GPU'
            )
        feed = {k: np.ascontiguousarray(t.detach().float().numpy()) for k, t in zip(self.inputs, tensors)}
        outputs = tuple(torch.from_numpy(o) for o in self.session.run(None, feed))
        return outputs[0] if len(outputs) == 1 else outputs


class ExportableModule(ExportablePlanner):
    """`set_runtime` for a torch local planner whose decision step is a few frozen parts (`deploy_parts`).

    Mixed in before nn.Module, so that its hooks see every weight change: entering train mode,
    load_state_dict() and .to() drop the exported graphs, and the next step exports them again from the new
    weights. After editing weights in place in any other way, call weights_changed().
    """

    runtime = "torch"
    _deployed: dict[str, Callable[..., Any]] | None = None

    @abstractmethod
    def deploy_parts(self) -> dict[str, tuple[nn.Module, nn.Module | None]]:
        """The decision step's networks as {name: (front, tail)}: the runtime runs the front, torch the tail
        (None: nothing after it). Fronts hold the convolutions; tails hold what ONNX cannot express."""

    @abstractmethod
    def deploy_examples(self) -> dict[str, tuple[torch.Tensor, ...]]:
        """One input tuple per front, with the shapes the decision step feeds it (dimension 0 stays free)."""

    def set_runtime(self, runtime: str) -> None:
        if runtime not in RUNTIMES:
            raise HybridnavError(
                f"{type(self).__name__}: runtime must be one of {', '.join(RUNTIMES)}, got {runtime!r}"
            )
        self.runtime = runtime
        self._deployed = self._deploy()

    def weights_changed(self) -> None:
        self._deployed = None

    @contextmanager
    def evaluating(self) -> Iterator[None]:
        """Eval mode for one decision step, restored after it. A model already in eval mode skips the
        train()/eval() round trip, which visits every submodule (a few ms per step)."""
        was_training = self.training  # type: ignore[attr-defined]
        if was_training:
            self.eval()  # type: ignore[attr-defined]
        try:
            yield
        finally:
            if was_training:
                self.train()

    def run_part(self, part: str, *inputs: torch.Tensor) -> Any:
        """Part `part` of the decision step on `inputs`, in the chosen runtime."""
        if self._deployed is None:
            self._deployed = self._deploy()
        return self._deployed[part](*inputs)

    def _deploy(self) -> dict[str, Callable[..., Any]]:
        deployed: dict[str, Callable[..., Any]] = {}
        examples = self.deploy_examples() if self.runtime == "onnxruntime" else {}
        name = type(self).__name__
        for part, (front, tail) in self.deploy_parts().items():
            run: Callable[..., Any] = (
                ExportedGraph(front, examples[part], f"{name} {part}") if self.runtime == "onnxruntime" else front
            )
            deployed[part] = run if tail is None else (lambda *x, run=run, tail=tail: tail(run(*x)))
        return deployed

    # The hooks through which weights change (nn.Module's methods follow in the MRO).
    def train(self, mode: bool = True) -> Any:
        if mode:
            self.weights_changed()
        return super().train(mode)  # type: ignore[misc]

    def load_state_dict(self, state_dict: Any, strict: bool = True, assign: bool = False) -> Any:
        self.weights_changed()
        return super().load_state_dict(state_dict, strict=strict, assign=assign)  # type: ignore[misc]

    def _apply(self, fn: Any, recurse: bool = True) -> Any:  # .to(), .cuda(), .half()
        self.weights_changed()
        return super()._apply(fn, recurse)  # type: ignore[misc]
