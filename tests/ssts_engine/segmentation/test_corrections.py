"""Training with a labeller's corrected frames: their weight in the loss, no GrabCut refinement
of them, validation on them when there are enough, and the counts the history keeps."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
import torch

from ssts_engine.errors import SstsError, TrainingDataError
from ssts_engine.segmentation import TrainingConfig, checkpoint_from_bytes, checkpoint_to_bytes, grabcut_labels, train
from ssts_engine.segmentation.training import weighted_bce

TINY = TrainingConfig(input_size=32, epochs=2, batch_size=2, learning_rate=1e-3, device="cpu")
ONE_EPOCH = dataclasses.replace(TINY, epochs=1)  # where only the choice of frames is checked


def frames(n: int, h: int = 40, w: int = 52, seed: int = 0) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Frames with a bright bar (the tool) on noise, and its mask."""
    rng = np.random.default_rng(seed)
    images, masks = [], []
    for i in range(n):
        image = rng.integers(0, 120, (h, w, 3), dtype=np.uint8)
        mask = np.zeros((h, w), np.uint8)
        x = 4 + (3 * i) % (w - 12)
        mask[:, x : x + 8] = 1
        image[mask == 1] = (220, 210, 200)
        images.append(image)
        masks.append(mask)
    return images, masks


def weights(trained_model: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().clone() for k, v in trained_model.state_dict().items()}


def same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


# ----------------------------------------------------------------------------- the loss


def test_a_corrected_frame_counts_its_weight_times_in_the_loss() -> None:
    # Per-pixel eq. 4 by hand; frame 0 (corrected) weighs 4, frame 1 weighs 1.
    logits = torch.tensor([[0.0, 2.0], [-1.0, 3.0]]).view(2, 1, 1, 2)
    target = torch.tensor([[1.0, 0.0], [1.0, 1.0]]).view(2, 1, 1, 2)
    p = 1.0 / (1.0 + np.exp(-np.array([0.0, 2.0, -1.0, 3.0])))
    y = np.array([1.0, 0.0, 1.0, 1.0])
    per_pixel = -(3.0 * y * np.log(p) + (1.0 - y) * np.log(1.0 - p))
    expected = (4.0 * per_pixel[:2].sum() + per_pixel[2:].sum()) / (4.0 * 2 + 2)
    got = weighted_bce(logits, target, 3.0, frame_weight=torch.tensor([4.0, 1.0]))
    assert float(got) == pytest.approx(expected, rel=1e-6)
    # With a view, only the seen pixels count, each with its frame's weight.
    seen = torch.tensor([[1.0, 0.0], [1.0, 1.0]]).view(2, 1, 1, 2)
    expected_seen = (4.0 * per_pixel[0] + per_pixel[2:].sum()) / (4.0 + 2)
    got_seen = weighted_bce(logits, target, 3.0, seen, torch.tensor([4.0, 1.0]))
    assert float(got_seen) == pytest.approx(expected_seen, rel=1e-6)
    # Equal weights give the plain mean of eq. 4.
    plain = weighted_bce(logits, target, 3.0)
    assert float(weighted_bce(logits, target, 3.0, frame_weight=torch.tensor([2.0, 2.0]))) == pytest.approx(
        float(plain), rel=1e-6
    )


def test_the_corrected_weight_is_checked_and_round_trips() -> None:
    config = dataclasses.replace(TINY, corrected_weight=5.0, corrected_validation_min=2)
    assert TrainingConfig.from_dict(config.to_dict()) == config
    # A config written before the field existed reads back with the default.
    old = {k: v for k, v in config.to_dict().items() if not k.startswith("corrected_")}
    assert TrainingConfig.from_dict(old).corrected_weight == TrainingConfig().corrected_weight
    with pytest.raises(SstsError, match="corrected_weight must be positive"):
        TrainingConfig(corrected_weight=0.0)
    with pytest.raises(SstsError, match="corrected_validation_min"):
        TrainingConfig(corrected_validation_min=0)


# ----------------------------------------------------------------------------- training


def test_marking_frames_corrected_trains_other_weights() -> None:
    images, masks = frames(4)
    unmarked = weights(train(images, masks, TINY).model)
    marked = train(images, masks, TINY, corrected=[True, False, False, False])
    assert not same(unmarked, weights(marked.model))
    # A weight of 1 treats a corrected frame as any other in the loss: the same network to rounding.
    even = train(images, masks, dataclasses.replace(TINY, corrected_weight=1.0), corrected=[True, False, False, False])
    for k, v in weights(even.model).items():
        torch.testing.assert_close(v, unmarked[k], rtol=1e-4, atol=1e-5)
    assert marked.history.corrected_trained == 1 and marked.history.corrected_heldout == 0


def test_no_frame_corrected_is_training_without_corrections() -> None:
    images, masks = frames(4)
    config = dataclasses.replace(TINY, holdout_frames=1)
    plain = train(images, masks, config)
    flagged = train(images, masks, config, corrected=[False] * 4)
    assert same(weights(plain.model), weights(flagged.model))
    assert flagged.heldout_frames == plain.heldout_frames
    assert (plain.history.corrected_trained, plain.history.corrected_heldout) == (0, 0)


def test_a_corrected_flag_per_frame_is_required() -> None:
    images, masks = frames(3)
    with pytest.raises(TrainingDataError, match="3 frames but 2 corrected flags"):
        train(images, masks, TINY, corrected=[True, False])


@pytest.mark.slow
def test_grabcut_refines_the_projected_frames_only() -> None:
    images, truths = frames(4)
    # Labels three pixels too wide on each side, as a projection beside the tool's edge is.
    wide = [cv2.dilate(t, np.ones((1, 7), np.uint8)) for t in truths]
    corrected = [True, False, True, False]
    refined_config = dataclasses.replace(TINY, grabcut_labels=True)
    refined = weights(train(images, wide, refined_config, corrected=corrected).model)
    # The same training on the masks refined by hand where they are projected, as drawn elsewhere.
    by_hand = grabcut_labels(images, wide)
    expected_masks = [wide[i] if corrected[i] else by_hand[i] for i in range(4)]
    assert not all(np.array_equal(by_hand[i], wide[i]) for i in (0, 2))  # GrabCut would have moved them
    assert same(refined, weights(train(images, expected_masks, TINY, corrected=corrected).model))


def test_held_out_frames_are_corrected_ones_when_there_are_enough() -> None:
    images, masks = frames(8)
    corrected = [True, False, True, False, True, False, True, False]
    config = dataclasses.replace(ONE_EPOCH, holdout_frames=2, corrected_validation_min=4)
    enough = train(images, masks, config, corrected=corrected)
    assert len(enough.heldout_frames) == 2 and all(corrected[i] for i in enough.heldout_frames)
    assert (enough.history.corrected_trained, enough.history.corrected_heldout) == (2, 2)
    # One corrected frame short of the rule: all of them train, projected frames are held out.
    few = train(images, masks, dataclasses.replace(config, corrected_validation_min=5), corrected=corrected)
    assert len(few.heldout_frames) == 2 and not any(corrected[i] for i in few.heldout_frames)
    assert (few.history.corrected_trained, few.history.corrected_heldout) == (4, 0)


def test_without_projected_hold_out_too_few_corrections_train_every_frame_to_the_last_epoch() -> None:
    images, masks = frames(8)
    corrected = [True, False, True, False, True, False, False, False]
    config = dataclasses.replace(TINY, epochs=3, holdout_frames=2, patience=1, corrected_validation_min=4,
                                 holdout_projected=False)
    few = train(images, masks, config, corrected=corrected)
    assert few.heldout_frames == () and few.train_frames == tuple(range(8))
    assert (few.history.best_epoch, len(few.history.train_loss), few.history.heldout_loss) == (3, 3, ())
    # The same weights as a training that holds nothing out at all.
    assert same(weights(few.model), weights(train(images, masks, dataclasses.replace(config, holdout_frames=0),
                                                  corrected=corrected).model))
    # With enough corrected frames it validates on them, as when projected frames may be held out.
    corrected[6] = True
    enough = train(images, masks, dataclasses.replace(config, epochs=1), corrected=corrected)
    assert len(enough.heldout_frames) == 2 and all(corrected[i] for i in enough.heldout_frames)


def test_all_frames_corrected_and_too_few_to_validate_on_still_holds_frames_out() -> None:
    images, masks = frames(4)
    config = dataclasses.replace(ONE_EPOCH, holdout_frames=1, corrected_validation_min=6)
    trained = train(images, masks, config, corrected=[True] * 4)
    assert len(trained.heldout_frames) == 1
    assert (trained.history.corrected_trained, trained.history.corrected_heldout) == (3, 1)


def test_the_checkpoint_says_how_many_corrected_frames_trained_and_validated() -> None:
    images, masks = frames(8)
    config = dataclasses.replace(ONE_EPOCH, holdout_frames=2, corrected_validation_min=3)
    trained = train(images, masks, config, corrected=[True, True, True, False, False, False, False, True])
    history = checkpoint_from_bytes(checkpoint_to_bytes(trained)).metadata["history"]
    assert (history["corrected_trained"], history["corrected_heldout"]) == (2, 2)
    assert json.loads(json.dumps(trained.history.to_dict())) == history
