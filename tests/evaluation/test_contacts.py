import numpy as np
import pytest

from modi.evaluation.contacts import label_coverage, stance_frames


def stepping_feet(n: int = 60):
    """Ankles and toes (1, n, 2, 3) metres: the left foot planted for frames [0, 30) then swinging
    forward 1 m/s well above the floor; the right foot's heel lifted (ankle 12 cm up and moving) while
    its toe stays planted throughout."""
    t = np.arange(n) / 30.0
    feet = np.zeros((1, n, 2, 3))
    toes = np.zeros((1, n, 2, 3))
    toes[0, :, 0, 0] = 0.15
    feet[0, 30:, 0, 0] = t[30:] - t[30]
    feet[0, 30:, 0, 1] = 0.2
    toes[0, 30:, 0] = feet[0, 30:, 0] + [0.15, 0.0, 0.0]
    feet[0, :, 1, 1] = 0.12
    feet[0, :, 1, 0] = 0.3 * t
    return feet, toes


def test_stance_counts_toe_only_frames():
    feet, toes = stepping_feet()
    stance = stance_frames(feet, toes, speed_m_s=0.2)
    assert stance[0, :29, 0].all() and not stance[0, 31:, 0].any()
    assert stance[0, :, 1].all()  # the heel is up and moving, the toe holds the foot


def test_label_coverage_shares():
    feet, toes = stepping_feet()
    labels = np.zeros((1, 60, 2))
    labels[0, :30, 0] = 1.0                      # the ankle-planted frames only
    cover = label_coverage(feet, toes, labels, speed_m_s=0.2)
    stance = stance_frames(feet, toes, 0.2)
    assert cover["stance_share"] == pytest.approx(stance.mean())
    assert cover["stance_labelled"] == pytest.approx(labels[0, :, 0][stance[0, :, 0]].sum() / stance.sum())
    assert cover["outside_labelled"] == pytest.approx(labels[stance == 0].mean())
    assert cover["stance_labelled"] < 0.6         # the toe-only foot is missed
