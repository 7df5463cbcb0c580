"""What every arm's Task 3 run must show, over Zenoh or in one process."""

from __future__ import annotations

from typing import Any


def assert_meets_the_figures(figures: dict[str, Any]) -> None:
    """The arm scenario's figures (ArmFigures as a dict: the demo's summary holds them so)."""
    assert figures["profile"] == "computed_torque"
    assert len(figures["segments"]) == 3
    assert figures["linear_rms_mm_s"] <= 1.0
    assert figures["angular_rms_mrad_s"] <= 1.0
    assert figures["orientation_drift_mrad"] <= 1.0
    assert figures["final_position_drift_mm"] <= 0.01  # a turn's deviation is taken back
    assert figures["min_limit_margin"] > 0.0
    assert figures["min_scale"] > 0.99  # nothing limited the run: it went as commanded
    assert figures["came_to_rest"]
