"""Fine-tune the FCN on a few labelled frames (paper section II.B, eq. 4).

The loss is the paper's weighted binary cross-entropy, delta = 3 on tool pixels, averaged
over the pixels of the batch. Its L2 term (lambda / 2) ||w||^2 on all weights is Adam's
(coupled, not AdamW's decoupled) `weight_decay = lambda`: that adds lambda * w to each
gradient, the gradient of the paper's term, so the two are the same optimisation.

Two profiles: `paper` (480 px, Adam at lr 0.01, 1000 epochs, one update per epoch with all
frames in the batch, no held-out frames, the projections as labels) and `fast` (the CPU
default: 240 px, batches of 4, lr 1e-3 with a cosine decay over 60 epochs, early stopping
on 3 held-out frames only where a labeller corrected enough frames, labels refined by
GrabCut, tool from probability 0.75).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as nnf
from numpy.typing import NDArray
from torch import Tensor

from .._checks import check_binary_mask
from ..errors import SstsError, TrainingDataError
from ._augment import AugmentConfig, augment
from ._device import resolve_device
from ._preprocess import check_frame, images_to_tensor, masks_to_tensor
from .baselines import grabcut_labels
from .network import SstsFcn, load_resnet18_weights

ProfileName = Literal["paper", "fast"]
PROFILES: tuple[ProfileName, ...] = ("paper", "fast")


@dataclass(frozen=True)
class TrainingConfig:
    """How to train. Defaults are the paper's (`profile("paper")`).

    Attributes:
        input_size: side of the square network input, a multiple of 4; frames are resized to it.
        epochs: the most epochs to run.
        learning_rate: Adam's initial rate.
        schedule: "constant", or "cosine" decay to 0 over `epochs`.
        batch_size: frames per update; None puts all training frames in one batch, as the
            paper does ("weights updated after each epoch").
        pos_weight: delta of eq. 4, the weight of the tool pixels' term.
        weight_decay: lambda of eq. 4 (see the module docstring).
        holdout_frames: frames kept out of training to choose the best epoch and stop early
            (at most a quarter of the frames, at least one when non-zero; 0: none, keep the last epoch).
        patience: stop after this many epochs without a lower held-out loss (None: never stop early).
        augment: the augmentation ranges.
        seed: seeds the initial weights, the held-out choice, the shuffling and the augmentation.
        device: "auto" (CUDA, then MPS, then CPU), "cpu", "cuda", "cuda:N" or "mps".
        mixed_precision: float16 autocast with gradient scaling, used on CUDA only.
        threshold: probability from which a pixel is tool: the held-out IoU's, and the
            checkpoint's, which segmentation uses.
        grabcut_labels: replace each mask by GrabCut's segmentation seeded from it
            (`grabcut_labels`, the paper's trimap and settings) before training. Beyond the
            paper, which trains on the projections themselves; on in its `fast` profile,
            where the benchmark measured it (docs/benchmarks.md). Meant for kinematic
            labels: leave it off for hand-drawn masks. Frames marked corrected are never refined.
        corrected_weight: how many times a corrected frame's pixels count in the loss against a
            projected frame's (`train`'s `corrected`): a labeller's mask is the better label.
        corrected_validation_min: from this many corrected frames on, the held-out frames are
            corrected ones (early stopping then judges the network on the labeller's masks);
            with fewer, every corrected frame trains and projected frames are held out, or
            none (`holdout_projected`).
        holdout_projected: with fewer than `corrected_validation_min` corrected frames, hold
            out projected frames; False: hold out none, so every frame trains and the last
            epoch is kept. Early stopping on a few projected labels judges the network on the
            very labels whose errors it should not learn; on the generated surgeries it cost
            accuracy over training seeds (docs/benchmarks.md).
    """

    input_size: int = 480
    epochs: int = 1000
    learning_rate: float = 0.01
    schedule: Literal["constant", "cosine"] = "constant"
    batch_size: int | None = None
    pos_weight: float = 3.0
    weight_decay: float = 1e-4
    holdout_frames: int = 0
    patience: int | None = None
    augment: AugmentConfig = field(default_factory=AugmentConfig)
    seed: int = 0
    device: str = "auto"
    mixed_precision: bool = True
    threshold: float = 0.5
    grabcut_labels: bool = False
    corrected_weight: float = 3.0
    corrected_validation_min: int = 6
    holdout_projected: bool = True

    def __post_init__(self) -> None:
        if self.input_size < 16 or self.input_size % 4:
            raise SstsError(f"input_size must be a multiple of 4 and at least 16, got {self.input_size}")
        if self.epochs < 1:
            raise SstsError(f"epochs must be at least 1, got {self.epochs}")
        if not (math.isfinite(self.learning_rate) and self.learning_rate > 0):
            raise SstsError(f"learning_rate must be positive, got {self.learning_rate}")
        if self.schedule not in ("constant", "cosine"):
            raise SstsError(f"schedule must be 'constant' or 'cosine', got {self.schedule!r}")
        if self.batch_size is not None and self.batch_size < 1:
            raise SstsError(f"batch_size must be at least 1 or None (all frames), got {self.batch_size}")
        if not self.pos_weight > 0 or self.weight_decay < 0:
            raise SstsError(
                f"pos_weight must be positive and weight_decay non-negative, got {self.pos_weight}, {self.weight_decay}"
            )
        if self.holdout_frames < 0:
            raise SstsError(f"holdout_frames must be 0 or more, got {self.holdout_frames}")
        if self.patience is not None and self.patience < 1:
            raise SstsError(f"patience must be at least 1 epoch or None, got {self.patience}")
        if not 0 < self.threshold < 1:
            raise SstsError(f"threshold must be in (0, 1), got {self.threshold}")
        if not (math.isfinite(self.corrected_weight) and self.corrected_weight > 0):
            raise SstsError(f"corrected_weight must be positive, got {self.corrected_weight}")
        if self.corrected_validation_min < 1:
            raise SstsError(f"corrected_validation_min must be at least 1, got {self.corrected_validation_min}")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict; `from_dict` reads it back."""
        data = {f: getattr(self, f) for f in self.__dataclass_fields__}
        data["augment"] = {f: getattr(self.augment, f) for f in self.augment.__dataclass_fields__}
        return data

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainingConfig:
        """The config of `to_dict`; keys this version does not know are ignored."""
        known = {k: v for k, v in data.items() if k in cls.__dataclass_fields__ and k != "augment"}
        augment = data.get("augment", {})
        aug = {k: v for k, v in augment.items() if k in AugmentConfig.__dataclass_fields__}
        return cls(**known, augment=AugmentConfig(**aug))


def profile(name: str) -> TrainingConfig:
    """The named training profile: "paper" or "fast".

    fast (the CPU default) trains 19 frames in under 5 minutes on 2 CPU cores (measured
    4.4 s an epoch on 2 busy cores, ~3 s idle, so at most ~4.5 min for 60 epochs): 240 px
    input (a quarter of the paper's pixels), batches of 4 (four updates an epoch instead
    of one), Adam at 1e-3 decayed by a cosine over 60 epochs, the last epoch kept; from
    `corrected_validation_min` corrected frames on, early stopping after 15 epochs without
    progress on 3 held-out corrected frames (never on projected ones: `holdout_projected`),
    the labels refined by GrabCut
    (`grabcut_labels`: about 5 s for 19 frames), and tool from probability 0.75, delta /
    (delta + 1), the weighted loss's equivalent of an even posterior.

    Raises:
        SstsError: an unknown name.
    """
    if name == "paper":
        return TrainingConfig()
    if name == "fast":
        return TrainingConfig(
            input_size=240,
            epochs=60,
            learning_rate=1e-3,
            schedule="cosine",
            batch_size=4,
            holdout_frames=3,
            patience=15,
            holdout_projected=False,
            # The loss weighs tool pixels delta = 3 times, so the network's 0.5 is a tool posterior
            # of about 1/4; delta / (delta + 1) is the posterior's 1/2 (docs/segmentation.md).
            threshold=0.75,
            grabcut_labels=True,
        )
    raise SstsError(f"unknown training profile {name!r}; expected one of {list(PROFILES)}")


@dataclass(frozen=True)
class TrainingProgress:
    """Sent after each epoch (1-based). Held-out values are None without held-out frames."""

    epoch: int
    total_epochs: int
    train_loss: float
    heldout_loss: float | None
    heldout_iou: float | None


ProgressCallback = Callable[[TrainingProgress], None]


@dataclass(frozen=True)
class TrainingHistory:
    """Per-epoch losses (and held-out IoU), the epoch whose weights were kept (1-based),
    whether training stopped before `epochs`, the wall time, and how many of the trained
    and of the held-out frames a labeller corrected."""

    train_loss: tuple[float, ...]
    heldout_loss: tuple[float, ...]
    heldout_iou: tuple[float, ...]
    best_epoch: int
    stopped_early: bool
    elapsed_s: float
    corrected_trained: int = 0
    corrected_heldout: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {
            "train_loss": list(self.train_loss),
            "heldout_loss": list(self.heldout_loss),
            "heldout_iou": list(self.heldout_iou),
            "best_epoch": self.best_epoch,
            "stopped_early": self.stopped_early,
            "elapsed_s": self.elapsed_s,
            "corrected_trained": self.corrected_trained,
            "corrected_heldout": self.corrected_heldout,
        }


@dataclass(frozen=True, eq=False)
class TrainedModel:
    """A trained network (CPU, eval mode) and how it was made.

    Attributes:
        model: the network.
        config: the training config.
        history: losses per epoch and the kept epoch.
        train_frames, heldout_frames: positions in the given sequences.
        pretrained: whether the encoder started from pretrained weights.
        device: the device it trained on.
        notices: one-line remarks for the user (e.g. training from random weights).
    """

    model: SstsFcn
    config: TrainingConfig
    history: TrainingHistory
    train_frames: tuple[int, ...]
    heldout_frames: tuple[int, ...]
    pretrained: bool
    device: str
    notices: tuple[str, ...] = ()


def weighted_bce(
    logits: Tensor, target: Tensor, pos_weight: float, seen: Tensor | None = None, frame_weight: Tensor | None = None
) -> Tensor:
    """Eq. 4 without its L2 term: -mean(delta y log(p) + (1 - y) log(1 - p)), p = sigmoid(logits);
    with `seen` (0..1 per pixel), the mean over the pixels in view only; with `frame_weight`
    (N,), the mean in which each pixel of frame i counts frame_weight[i] times."""
    weight = torch.tensor(pos_weight, dtype=logits.dtype, device=logits.device)
    if seen is None and frame_weight is None:
        return nnf.binary_cross_entropy_with_logits(logits, target.to(logits.dtype), pos_weight=weight)
    per_pixel = nnf.binary_cross_entropy_with_logits(
        logits, target.to(logits.dtype), pos_weight=weight, reduction="none"
    )
    counted = torch.ones_like(per_pixel) if seen is None else seen
    if frame_weight is not None:
        counted = counted * frame_weight.to(per_pixel.dtype).view(-1, 1, 1, 1)
    return (per_pixel * counted).sum() / counted.sum().clamp_min(1.0)


def train(
    images: Sequence[NDArray[np.uint8]],
    masks: Sequence[NDArray[Any]],
    config: TrainingConfig | None = None,
    progress: ProgressCallback | None = None,
    pretrained: Mapping[str, Tensor] | None = None,
    view: NDArray[np.bool_] | None = None,
    corrected: Sequence[bool] | None = None,
) -> TrainedModel:
    """Train the FCN on frames and their tool masks.

    Args:
        images: RGB uint8 (H, W, 3) frames, of any size (each is resized to the input).
        masks: 0/1 (H, W) masks on the frames' grids (uint8 or bool).
        config: None takes the paper's (`profile("paper")`).
        progress: called after each epoch.
        pretrained: a torchvision resnet18 state dict for the encoder; None starts from
            random weights (and says so in `notices`).
        view: (H, W) True where the frames show the scene (the camera's field of view); the
            pixels outside take no part in the loss. None: every pixel does.
        corrected: per frame, True where a labeller corrected the mask (`merge_training_labels`).
            Such a frame weighs `config.corrected_weight` times in the loss, is never refined by
            GrabCut, and is held out for early stopping only from `config.corrected_validation_min`
            corrected frames on (with fewer, projected frames are held out, or none where
            `config.holdout_projected` is False). None: no frame is corrected.

    Raises:
        TrainingDataError: fewer than 2 frames, counts or shapes that disagree, non-binary masks,
            a `corrected` of another length than the frames'.
        PretrainedWeightsError: `pretrained` lacks a resnet18 key or has a wrong shape.
    """
    config = config if config is not None else TrainingConfig()
    _check_data(images, masks)
    if view is not None and view.shape != images[0].shape[:2]:
        raise TrainingDataError(
            f"the view is {view.shape[1]}x{view.shape[0]} but the frames are "
            f"{images[0].shape[1]}x{images[0].shape[0]}: give the field of view of the frames' own grid"
        )
    if corrected is not None and len(corrected) != len(images):
        raise TrainingDataError(
            f"got {len(images)} frames but {len(corrected)} corrected flags; give one flag per frame"
        )
    is_corrected = [bool(c) for c in corrected] if corrected is not None else [False] * len(images)
    device = resolve_device(config.device)
    start = time.perf_counter()
    if config.grabcut_labels:
        masks = _refine_projected(images, masks, is_corrected, config.seed)

    with torch.random.fork_rng(devices=[]):
        # Seeds only the initial weights; the caller's global RNG state is restored.
        torch.manual_seed(config.seed)
        model = SstsFcn()
    notices: list[str] = []
    if pretrained is not None:
        load_resnet18_weights(model, pretrained)
    else:
        notices.append(
            "no pretrained weights given: the encoder starts from random weights "
            "(pass a torchvision resnet18 state dict for better masks)"
        )

    generator = torch.Generator().manual_seed(config.seed)
    n = len(images)
    holdout_count = min(config.holdout_frames, max(1, n // 4)) if config.holdout_frames else 0
    order = torch.randperm(n, generator=generator).tolist()
    # Held out first from the preferred frames, in the seeded order (a stable sort: without
    # corrections the order, and so the held-out frames, are as they always were).
    validate_on_corrected = sum(is_corrected) >= config.corrected_validation_min
    if not (validate_on_corrected or config.holdout_projected):
        holdout_count = 0
    order.sort(key=lambda i: is_corrected[i] != validate_on_corrected)
    heldout = tuple(sorted(order[:holdout_count]))
    kept = tuple(sorted(order[holdout_count:]))
    weights: Tensor | None = None
    if any(is_corrected):
        weights = torch.tensor([config.corrected_weight if c else 1.0 for c in is_corrected], dtype=torch.float32)

    x_all = images_to_tensor(images, config.input_size)
    y_all = masks_to_tensor(masks, config.input_size)
    if view is not None:
        # The view travels as a second mask channel, through the same crops and flips.
        view_plane = masks_to_tensor([view.astype(np.uint8)], config.input_size).expand(n, -1, -1, -1)
        y_all = torch.cat([y_all, view_plane], dim=1)
    x_train, y_train = x_all[list(kept)].to(device), y_all[list(kept)].to(device)
    x_held, y_held = x_all[list(heldout)].to(device), y_all[list(heldout)].to(device)
    w_train = weights[list(kept)].to(device) if weights is not None else None
    w_held = weights[list(heldout)].to(device) if weights is not None else None

    model.to(device)
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate, weight_decay=config.weight_decay)
    use_amp = config.mixed_precision and device.type == "cuda"
    scaler = torch.amp.GradScaler("cuda", enabled=use_amp)
    batch = config.batch_size or len(kept)

    train_losses: list[float] = []
    held_losses: list[float] = []
    held_ious: list[float] = []
    best_loss, best_epoch, best_state = math.inf, 0, _copy_state(model)
    stopped_early = False
    for epoch in range(1, config.epochs + 1):
        if config.schedule == "cosine":
            for group in optimiser.param_groups:
                group["lr"] = config.learning_rate * 0.5 * (1.0 + math.cos(math.pi * (epoch - 1) / config.epochs))
        model.train()
        _restart_batch_norm_statistics(model)
        perm = torch.randperm(len(kept), generator=generator)
        total = 0.0
        for first in range(0, len(kept), batch):
            idx = perm[first : first + batch].to(device)
            xb, yb = augment(x_train[idx], y_train[idx], config.augment, generator)
            optimiser.zero_grad(set_to_none=True)
            with torch.autocast(device_type=device.type, dtype=torch.float16, enabled=use_amp):
                logits = model(xb)
            wb = w_train[idx] if w_train is not None else None
            loss = weighted_bce(logits.float(), yb[:, :1], config.pos_weight, _wholly_seen(yb), wb)
            # Tensor.backward is untyped in torch's stubs; autograd.backward is the same call, typed.
            torch.autograd.backward(scaler.scale(loss))
            scaler.step(optimiser)
            scaler.update()
            total += float(loss.detach()) * idx.numel()
        train_losses.append(total / len(kept))

        held_loss: float | None = None
        held_iou: float | None = None
        if heldout:
            held_loss, held_iou = _evaluate(model, x_held, y_held, config, use_amp, w_held)
            held_losses.append(held_loss)
            held_ious.append(held_iou)
            if held_loss < best_loss:
                best_loss, best_epoch, best_state = held_loss, epoch, _copy_state(model)
        else:
            best_epoch = epoch
        if progress is not None:
            progress(TrainingProgress(epoch, config.epochs, train_losses[-1], held_loss, held_iou))
        if heldout and config.patience is not None and epoch - best_epoch >= config.patience:
            stopped_early = epoch < config.epochs
            break

    if heldout:
        model.load_state_dict(best_state)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.momentum = 0.1  # PyTorch's default again, for whoever trains it further
    model.to("cpu").eval()
    history = TrainingHistory(
        train_loss=tuple(train_losses),
        heldout_loss=tuple(held_losses),
        heldout_iou=tuple(held_ious),
        best_epoch=best_epoch,
        stopped_early=stopped_early,
        elapsed_s=time.perf_counter() - start,
        corrected_trained=sum(is_corrected[i] for i in kept),
        corrected_heldout=sum(is_corrected[i] for i in heldout),
    )
    return TrainedModel(
        model=model,
        config=config,
        history=history,
        train_frames=kept,
        heldout_frames=heldout,
        pretrained=pretrained is not None,
        device=str(device),
        notices=tuple(notices),
    )


def _evaluate(
    model: SstsFcn, x: Tensor, y: Tensor, config: TrainingConfig, use_amp: bool, frame_weight: Tensor | None = None
) -> tuple[float, float]:
    """Held-out loss (weighted as in training) and mean per-frame IoU (an empty prediction of
    an empty mask counts 1); `y` may carry the view as its second channel (see `train`)."""
    model.eval()
    with torch.inference_mode(), torch.autocast(device_type=x.device.type, dtype=torch.float16, enabled=use_amp):
        logits = torch.cat([model(x[i : i + 4]) for i in range(0, x.shape[0], 4)]).float()
        seen = _wholly_seen(y)
        target = y[:, :1]
        loss = float(weighted_bce(logits, target, config.pos_weight, seen, frame_weight))
        predicted = torch.sigmoid(logits) >= config.threshold
        truth = target >= 0.5
        if seen is not None:  # the IoU in view: a network that draws beyond it is not rewarded there
            predicted &= seen >= 0.5
            truth &= seen >= 0.5
        inter = (predicted & truth).sum(dim=(1, 2, 3)).double()
        union = (predicted | truth).sum(dim=(1, 2, 3)).double()
        iou = torch.where(union > 0, inter / union.clamp(min=1), torch.ones_like(union))
    return loss, float(iou.mean())


def _refine_projected(
    images: Sequence[NDArray[np.uint8]], masks: Sequence[NDArray[Any]], is_corrected: Sequence[bool], seed: int
) -> list[NDArray[Any]]:
    """The masks with GrabCut's refinement of the projected ones; a labeller's mask stays as drawn."""
    projected = [i for i, c in enumerate(is_corrected) if not c]
    refined = grabcut_labels(
        [images[i] for i in projected], [np.asarray(masks[i], dtype=np.uint8) for i in projected], seed
    ) if projected else []
    out = list(masks)
    for i, mask in zip(projected, refined, strict=True):
        out[i] = mask
    return out


def _wholly_seen(y: Tensor) -> Tensor | None:
    """1 at the pixels whose resampled view is whole (none of their target comes from beyond
    the view), 0 elsewhere; None when `y` carries no view."""
    if y.shape[1] < 2:
        return None
    return (y[:, 1:] >= 1.0 - 1e-4).to(y.dtype)


def _restart_batch_norm_statistics(model: SstsFcn) -> None:
    """Make each epoch's running statistics the plain mean of that epoch's batches.

    With the default momentum (0.1) the running statistics trail the weights by tens of
    updates, and a few frames give only a few updates an epoch: the network then does well
    in training mode and badly in eval mode (held-out IoU 0.05 against 0.90 with batch
    statistics, 8 frames at 96 px after 15 epochs).
    """
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.reset_running_stats()
            m.momentum = None


def _copy_state(model: SstsFcn) -> dict[str, Tensor]:
    return {k: v.detach().clone() for k, v in model.state_dict().items()}


def _check_data(images: Sequence[NDArray[np.uint8]], masks: Sequence[NDArray[Any]]) -> None:
    if len(images) != len(masks):
        raise TrainingDataError(f"got {len(images)} images but {len(masks)} masks; give one mask per image")
    if len(images) < 2:
        raise TrainingDataError(
            f"training needs at least 2 labelled frames, got {len(images)}; the paper uses 19 in different poses"
        )
    for i, (image, mask) in enumerate(zip(images, masks, strict=True)):
        image, mask = np.asarray(image), np.asarray(mask)
        try:
            check_frame(image, f"images[{i}]")
        except SstsError as exc:
            raise TrainingDataError(str(exc)) from exc
        if mask.shape != image.shape[:2]:
            raise TrainingDataError(
                f"masks[{i}] has shape {mask.shape} but images[{i}] is {image.shape[:2]}; "
                "a mask must be on its frame's pixel grid"
            )
        try:
            check_binary_mask(mask, f"masks[{i}]")
        except SstsError as exc:
            raise TrainingDataError(str(exc)) from exc
