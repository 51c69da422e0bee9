"""The SLAM benchmark's target table: both ATE bounds and the precision bound, per world."""

from __future__ import annotations

from backend.bench.slam_accuracy import TARGET_VARIANT, target_lines


def test_each_world_is_judged_by_both_ate_bounds_and_its_precision() -> None:
    ate = {
        "meets": {"dead reckoning": [0.20, 0.16], TARGET_VARIANT: [0.02, 0.03]},
        "ratio": {"dead reckoning": [0.08, 0.08], TARGET_VARIANT: [0.025, 0.025]},
        "absolute": {"dead reckoning": [0.40, 0.40], TARGET_VARIANT: [0.035, 0.035]},
        "precision": {"dead reckoning": [0.20, 0.20], TARGET_VARIANT: [0.01, 0.01]},
    }
    precision = {
        "meets": {TARGET_VARIANT: [0.96, 0.98]},
        "ratio": {TARGET_VARIANT: [0.99, 0.99]},
        "absolute": {TARGET_VARIANT: [0.99, 0.99]},
        "precision": {TARGET_VARIANT: [0.99, 0.89]},
    }
    rows = {line.split(" | ")[0].strip("| "): line for line in target_lines(ate, precision)}
    assert rows["meets"] == "| meets | 2.5 | 3.0 | yes | 0.970 | yes |"
    assert rows["ratio"] == "| ratio | 2.5 | 2.0 | no | 0.990 | yes |"  # a quarter of 8 cm
    assert rows["absolute"] == "| absolute | 3.5 | 3.0 | no | 0.990 | yes |"
    assert rows["precision"] == "| precision | 1.0 | 3.0 | yes | 0.940 | no |"
