import numpy as np
import pytest

from beyond.perception.seg_metrics import confusion_matrix, iou_per_class, labels_from_probabilities, mean_iou


def _probs(*pixels):
    """(C, 1, N) probabilities from per-pixel probability vectors."""
    return np.array(pixels, dtype=np.float32).T[:, None, :]


def test_threshold_keeps_confident_pixels_and_unlabels_the_rest():
    probs = _probs([0.1, 0.9, 0.0],      # class 1 (task 0) at 0.9: kept
                   [0.2, 0.56, 0.24],    # class 1 at 0.56 >= 0.55: kept
                   [0.1, 0.54, 0.36],    # class 1 at 0.54 < 0.55: unlabelled
                   [0.7, 0.2, 0.1],      # background: unlabelled
                   [0.3, 0.3, 0.4])      # class 2 best but unsure: unlabelled
    assert labels_from_probabilities(probs, 0.55).tolist() == [[0, 0, -1, -1, -1]]
    # A lower threshold keeps the unsure ones; the background stays unlabelled.
    assert labels_from_probabilities(probs, 0.35).tolist() == [[0, 0, 0, -1, 1]]
    # Exactly at the threshold counts as confident.
    assert labels_from_probabilities(_probs([0.45, 0.55, 0.0]), 0.55).tolist() == [[0]]
    assert labels_from_probabilities(probs, 0.55).dtype == np.int16


def test_threshold_rejects_bad_input():
    with pytest.raises(ValueError, match="threshold"):
        labels_from_probabilities(_probs([0.5, 0.5]), 1.5)
    with pytest.raises(ValueError, match="shape"):
        labels_from_probabilities(np.zeros((4, 4)), 0.5)


def test_confusion_and_iou_on_a_hand_computed_case():
    target = np.array([0, 0, 1, 1, 1, 2])
    pred = np.array([0, 1, 1, 1, 0, 2])
    conf = confusion_matrix(pred, target, 4)
    assert conf[0, 0] == 1 and conf[0, 1] == 1 and conf[1, 1] == 2 and conf[1, 0] == 1 and conf[2, 2] == 1
    iou = iou_per_class(conf)
    assert iou[0] == pytest.approx(1 / 3)  # tp 1, fp 1 (pixel 4), fn 1 (pixel 1)
    assert iou[1] == pytest.approx(2 / 4)  # tp 2, fp 1, fn 1
    assert iou[2] == pytest.approx(1.0)
    assert np.isnan(iou[3])
    # mIoU over the non-background classes present in the ground truth (class 3 is absent).
    assert mean_iou(conf) == pytest.approx((0.5 + 1.0) / 2)


def test_confusion_rejects_out_of_range_classes():
    with pytest.raises(ValueError, match="outside"):
        confusion_matrix(np.array([0, 5]), np.array([0, 1]), 4)
    with pytest.raises(ValueError, match="differ"):
        confusion_matrix(np.array([0]), np.array([0, 1]), 4)


def test_by_distance_counts_recall_and_precision_per_band():
    from beyond.perception.seg_metrics import by_distance

    #              truth          prediction     metres
    truth = np.array([2, 2, 2, 2, -1, 1])
    pred = np.array([2, -1, 2, 1, 2, 1])
    metres = np.array([1.0, 1.2, 4.0, 5.0, 4.5, 0.5])  # bands [0.5,1.5) [1.5,2.5) [2.5,3.5) [3.5,5.0]
    truth_n, found, labelled, right = by_distance(pred, truth, metres, 3)
    assert truth_n.tolist() == [[0, 0, 0, 0], [1, 0, 0, 0], [2, 0, 0, 2]]
    assert found.tolist() == [[0, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 1]]  # category 2: 1 of 2 near, 1 of 2 far
    assert labelled.tolist() == [[0, 0, 0, 0], [1, 0, 0, 1], [1, 0, 0, 2]]  # a far 2 on nothing, a far 1 on a 2
    assert right.tolist() == [[0, 0, 0, 0], [1, 0, 0, 0], [1, 0, 0, 1]]
