"""GBPM: a U-Net that turns an overhead map into a per-pixel traversability-hint probability.

The paper learns from where robots drove (foreground) versus everywhere else (background) and uses
the sigmoid output directly as a soft hint map, never thresholded, so that costs rise smoothly
towards obstacles. Foreground pixels are rare, hence the binary focal loss.

Maps are far larger than a training tile, so inference runs tile by tile and blends the overlaps
with a raised-cosine window that is zero at every tile border: tile borders (where zero padding
corrupts the convolution) never contribute, and the weights of neighbouring tiles sum to one, so
no seam can show.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from hybridnav.checkpoint import load_model
from hybridnav.device import resolve_device
from hybridnav.errors import HybridnavError
from hybridnav.interfaces import GlobalModel
from hybridnav.precision import check_bf16
from hybridnav.progress import bar
from hybridnav.schema import NonNegativeInt, Range, checked
from hybridnav.types import RasterMap


def focal_loss(logits: torch.Tensor, targets: torch.Tensor, alpha: float = 0.25, gamma: float = 2.0) -> torch.Tensor:
    """Mean binary focal loss −α_t (1 − p_t)^γ log p_t (Lin et al.; the paper's Eq. for GBPM).

    α weights the foreground and 1 − α the background, as in RetinaNet where the defaults come from.
    Everything is computed from log-sigmoids of the logits, so saturated logits stay finite in value
    and gradient (no log(0), no 0·inf). Targets may be soft in [0, 1].
    """
    log_p = F.logsigmoid(logits)  # log σ(x)
    log_q = F.logsigmoid(-logits)  # log (1 − σ(x))
    pos = alpha * targets * torch.exp(gamma * log_q) * log_p
    neg = (1.0 - alpha) * (1.0 - targets) * torch.exp(gamma * log_p) * log_q
    return -(pos + neg).mean()


class _DoubleConv(nn.Sequential):
    """Two 3×3 conv + BN + ReLU; BN becomes a fixed per-channel affine in eval, keeping the net
    translation-equivariant, which tiled inference relies on (GroupNorm would not be)."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__(
            nn.Conv2d(c_in, c_out, 3, padding=1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
            nn.Conv2d(c_out, c_out, 3, padding=1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
        )


class GBPM(nn.Module):
    """U-Net (Ronneberger et al.) over overhead RGB, one logit per pixel.

    `depth` halvings with widths base_width·2^level; inputs must be multiples of 2^depth (the
    tiler guarantees it). Images are (B, 3, H, W) float in [0, 1].
    """

    def __init__(self, base_width: int = 32, depth: int = 4, alpha: float = 0.25, gamma: float = 2.0) -> None:
        super().__init__()
        if base_width < 1 or depth < 1:
            raise HybridnavError(f"GBPM: base_width ({base_width}) and depth ({depth}) must be ≥ 1")
        if not 0.0 <= alpha <= 1.0 or gamma < 0.0:
            raise HybridnavError(f"GBPM: focal alpha must be in [0, 1] and gamma ≥ 0, got alpha={alpha}, gamma={gamma}")
        self.base_width, self.depth, self.alpha, self.gamma = base_width, depth, alpha, gamma
        widths = [base_width * 2**i for i in range(depth + 1)]
        self.down = nn.ModuleList([_DoubleConv(3, widths[0])])
        self.down.extend(_DoubleConv(widths[i], widths[i + 1]) for i in range(depth))
        self.up = nn.ModuleList(
            nn.ConvTranspose2d(widths[i + 1], widths[i], 2, stride=2) for i in reversed(range(depth))
        )
        self.merge = nn.ModuleList(_DoubleConv(2 * widths[i], widths[i]) for i in reversed(range(depth)))
        self.head = nn.Conv2d(widths[0], 1, 1)

    @property
    def multiple(self) -> int:
        """Input sides must be divisible by this (one factor 2 per pooling)."""
        return 2**self.depth

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        h, w = image.shape[-2:]
        if h % self.multiple or w % self.multiple:
            raise ValueError(f"GBPM input {h}x{w} is not a multiple of {self.multiple}; tile it with tiled_predict")
        x = (image - 0.5) / 0.25
        skips = []
        for i, block in enumerate(self.down):
            x = block(x if i == 0 else F.max_pool2d(x, 2))
            skips.append(x)
        for up, merge, skip in zip(self.up, self.merge, reversed(skips[:-1])):
            x = merge(torch.cat([up(x), skip], dim=1))
        return self.head(x)

    def loss(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
        """Focal loss on the coverage mask; also logs the mean probability on driven/undriven pixels,
        whose gap is what the fusion selector exploits."""
        logits = self(batch["image"]).float()  # focal terms in fp32 even under bf16 autocast
        mask = batch["mask"].float()
        loss = focal_loss(logits, mask, self.alpha, self.gamma)
        with torch.no_grad():
            prob = torch.sigmoid(logits)
            fg = mask.sum().clamp_min(1.0)
            bg = (1.0 - mask).sum().clamp_min(1.0)
            parts = {
                "focal": float(loss.detach()),
                "fg_prob": float((prob * mask).sum() / fg),
                "bg_prob": float((prob * (1.0 - mask)).sum() / bg),
            }
        return loss, parts

    def config(self) -> dict[str, Any]:
        return {"base_width": self.base_width, "depth": self.depth, "alpha": self.alpha, "gamma": self.gamma}


def coverage_auroc(prob: np.ndarray, mask: np.ndarray, bins: int = 4096) -> float:
    """Chance that a driven pixel scores above an undriven one (ties count half).

    Threshold-free, like the way the map is used; histogram-based so whole test sets fit in memory.
    NaN when either class is absent.
    """
    idx = np.clip((np.asarray(prob, dtype=np.float64).ravel() * bins).astype(np.int64), 0, bins - 1)
    fg = np.asarray(mask, dtype=bool).ravel()
    pos = np.bincount(idx[fg], minlength=bins).astype(np.float64)
    neg = np.bincount(idx[~fg], minlength=bins).astype(np.float64)
    if pos.sum() == 0 or neg.sum() == 0:
        return float("nan")
    below = np.cumsum(neg) - neg
    return float((pos * (below + 0.5 * neg)).sum() / (pos.sum() * neg.sum()))


def evaluate(model: GBPM, data: Any, device: torch.device) -> dict[str, float]:
    """Trainer hook: pixel AUROC of driven vs undriven cells over the validation tiles, and the spread of p.

    With dense map routes on the validation worlds the coverage is wide enough for this AUROC to tell a map
    from a constant (0.50); the spread is logged every epoch so a collapse shows in the curve, not only in
    the closed loop.
    """
    probs, masks = [], []
    with torch.no_grad():
        for batch in data.val_batches(8):
            probs.append(torch.sigmoid(model(batch["image"].to(device))).float().cpu().numpy())
            masks.append(batch["mask"].numpy() > 0.5)
    if not probs:
        return {}
    prob = np.concatenate(probs)
    return {"val_auroc": coverage_auroc(prob, np.concatenate(masks)), "val_spread": float(prob.std())}


def _ramp(tile: int, overlap: int) -> np.ndarray:
    """1-D window: 0 over the outer quarter of the overlap, raised cosine over its middle half, 1 inside.

    r(j) + r(overlap − 1 − j) = 1, so with stride tile − overlap neighbouring windows sum to one.
    """
    w = np.ones(tile, dtype=np.float64)
    if overlap == 0:
        return w
    t = np.clip((np.arange(overlap) + 0.5 - overlap / 4) / (overlap / 2), 0.0, 1.0)
    rise = 0.5 - 0.5 * np.cos(np.pi * t)
    w[:overlap] = rise
    w[tile - overlap :] = np.minimum(w[tile - overlap :], rise[::-1])
    return w


def check_tiling(tile: int, overlap: int, multiple: int, where: str) -> None:
    """Tiles start on multiples of the stride; keeping the stride a multiple of the pooling factor
    keeps every tile's pooling grid aligned with the map's, so tiles agree where they overlap."""
    if tile < multiple or tile % multiple:
        raise HybridnavError(f"{where}: key 'tile' ({tile}) must be a positive multiple of {multiple} (2^depth)")
    if overlap < 0 or overlap % multiple or 2 * overlap > tile:
        raise HybridnavError(
            f"{where}: key 'overlap' ({overlap}) must be a multiple of {multiple} between 0 and tile/2 ({tile // 2})"
        )


def tiled_predict(
    fn: Callable[[torch.Tensor], torch.Tensor],
    image: np.ndarray,
    tile: int,
    overlap: int,
    batch_size: int = 4,
    device: torch.device | str = "cpu",
    progress_desc: str | None = None,
) -> np.ndarray:
    """Blend `fn` (B, C, t, t) → (B, 1, t, t) over a whole (H, W, C) float image of any size.

    The image is mirror-padded so that its own edges sit at least overlap/2 inside the first and
    last tiles (where the window is already > 0.5) and the tiles form a regular grid; the
    weighted sum is normalised by the summed weights, then cropped back to (H, W). A progress bar
    is shown when `progress_desc` is given (large maps take a while on a CPU).
    """
    h, w = image.shape[:2]
    stride = tile - overlap
    margin = overlap // 2

    def padded_len(n: int) -> int:
        need = n + 2 * margin
        return tile + max(0, math.ceil((need - tile) / stride)) * stride

    ph, pw = padded_len(h), padded_len(w)
    padded = np.pad(image, ((margin, ph - h - margin), (margin, pw - w - margin), (0, 0)), mode="symmetric")
    win1d = _ramp(tile, overlap)
    window = np.outer(win1d, win1d).astype(np.float32)
    acc = np.zeros((ph, pw), dtype=np.float32)
    wsum = np.zeros((ph, pw), dtype=np.float32)
    origins = [(r, c) for r in range(0, ph - tile + 1, stride) for c in range(0, pw - tile + 1, stride)]
    progress = bar(progress_desc, total=len(origins), unit="tile") if progress_desc else None
    for start in range(0, len(origins), batch_size):
        chunk = origins[start : start + batch_size]
        x = torch.from_numpy(np.stack([padded[r : r + tile, c : c + tile] for r, c in chunk])).permute(0, 3, 1, 2)
        out = fn(x.to(device)).detach().float().cpu().numpy()[:, 0]
        for (r, c), o in zip(chunk, out):
            acc[r : r + tile, c : c + tile] += o * window
            wsum[r : r + tile, c : c + tile] += window
        if progress is not None:
            progress.update(len(chunk))
    if progress is not None:
        progress.close()
    return acc[margin : margin + h, margin : margin + w] / wsum[margin : margin + h, margin : margin + w]


def overhead_to_float(overhead: RasterMap, where: str) -> np.ndarray:
    """RGB uint8 (or float in [0, 1]) → contiguous (H, W, 3) float32 in [0, 1], validated."""
    data = overhead.data
    if data.ndim != 3 or data.shape[2] != 3:
        raise HybridnavError(f"{where}: overhead map must be RGB (H, W, 3), got shape {data.shape}; convert it to RGB")
    if data.dtype == np.uint8:
        return np.ascontiguousarray(data, dtype=np.float32) / 255.0
    img = np.ascontiguousarray(data, dtype=np.float32)
    if not np.isfinite(img).all() or img.min() < 0.0 or img.max() > 1.0:
        raise HybridnavError(f"{where}: float overhead map must be finite and in [0, 1]; pass uint8 RGB or rescale it")
    return img


@checked
class GBPMGlobalModel(GlobalModel):
    """The `gbpm` global model: a trained GBPM checkpoint run tile by tile over the overhead map.

    Episodes in one world share the overhead map, so the last prediction is cached by content.
    bf16 runs the U-Net under bf16 autocast in channels_last (faster on a CPU with AMX, probabilities within
    ~1e-3 of fp32: docs/speed.md, benchmarks/bench_gbpm.py); it is refused on a device without bf16
    arithmetic (hybridnav.precision).
    """

    network = GBPM  # what a "network" checkpoint named gbpm holds (hybridnav.checkpoint.NETWORKS)

    def __init__(
        self,
        checkpoint: str | Path = "",
        tile: Annotated[int, Range(ge=8, le=4096, why="pixels a tile side; memory grows with its square")] = 256,
        overlap: NonNegativeInt = 64,
        device: str = "auto",
        batch_size: Annotated[int, Range(ge=1, le=256, why="tiles in memory at once")] = 4,
        bf16: bool = False,
    ) -> None:
        if not checkpoint:
            raise HybridnavError(
                "global_model 'gbpm': key 'checkpoint' is empty; set it to the directory written by "
                "`hybridnav train gbpm --data DIR --out DIR`"
            )
        model = load_model(checkpoint)
        if not isinstance(model, GBPM):
            raise HybridnavError(
                f"{checkpoint}: holds a {type(model).__name__}, not a GBPM; "
                "point key 'checkpoint' at a `hybridnav train gbpm` output directory"
            )
        self._setup(model, tile, overlap, device, batch_size, bf16)

    @classmethod
    def from_module(
        cls,
        model: GBPM,
        tile: int = 256,
        overlap: int = 64,
        device: str = "auto",
        batch_size: int = 4,
        bf16: bool = False,
    ) -> GBPMGlobalModel:
        """Wrap an in-memory GBPM (just trained, or in tests) without a checkpoint round trip."""
        self = cls.__new__(cls)
        self._setup(model, tile, overlap, device, batch_size, bf16)
        return self

    def _setup(self, model: GBPM, tile: int, overlap: int, device: str, batch_size: int, bf16: bool) -> None:
        check_tiling(tile, overlap, model.multiple, "global_model 'gbpm'")
        self.device = resolve_device(device)
        if bf16:
            check_bf16(self.device, "global_model 'gbpm': key 'bf16' (gbpm predict --bf16)")
        self.model = model.to(self.device).eval()
        if bf16:
            self.model.to(memory_format=torch.channels_last)
        self.tile, self.overlap, self.batch_size, self.bf16 = tile, overlap, batch_size, bf16
        self._cache: tuple[str, RasterMap] | None = None

    def _key(self, overhead: RasterMap) -> str:
        digest = hashlib.blake2b(np.ascontiguousarray(overhead.data).tobytes(), digest_size=16)
        digest.update(
            repr(
                (
                    overhead.data.shape,
                    overhead.data.dtype.str,
                    overhead.resolution,
                    overhead.x_min,
                    overhead.y_max,
                    overhead.georef,
                )
            ).encode()
        )
        return digest.hexdigest()

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.bf16:
            return torch.sigmoid(self.model(x))
        with torch.autocast(self.device.type, dtype=torch.bfloat16):
            logits = self.model(x.contiguous(memory_format=torch.channels_last))
        return torch.sigmoid(logits.float())

    def predict(self, overhead: RasterMap, progress_desc: str | None = None) -> RasterMap:
        key = self._key(overhead)
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        image = overhead_to_float(overhead, "global_model 'gbpm'")
        with torch.inference_mode():
            prob = tiled_predict(
                self._forward, image, self.tile, self.overlap, self.batch_size, self.device, progress_desc
            )
        data = np.clip(prob, 0.0, 1.0).astype(np.float32)
        data.flags.writeable = False  # shared with the cache: a caller editing it would poison later episodes
        result = overhead.with_data(data)
        self._cache = (key, result)
        return result
