"""Diagnostics of a fit: when outliers are clear enough to suggest a robust loss."""

from __future__ import annotations

from urdfcal.identify.diagnostics import robust_loss_helps


def test_one_row_just_above_the_threshold_suggests_nothing():
    assert not robust_loss_helps([3.003], 3.0, 60)
    assert not robust_loss_helps([], 3.0, 60)


def test_a_clear_margin_or_a_count_suggests_a_robust_loss():
    assert robust_loss_helps([4.6], 3.0, 60)  # 1.5x the threshold
    assert not robust_loss_helps([4.4], 3.0, 60)
    assert robust_loss_helps([3.1, 3.2, 3.3], 3.0, 60)  # 3 rows, 5 %
    assert not robust_loss_helps([3.1, 3.2, 3.3], 3.0, 1000)  # 0.3 %
