"""Absurd gains for rrbot's PID profiles, each with the start of the refusal it must get (the
same refusal in process and over the wire)."""

from __future__ import annotations

from typing import Any

REPRODUCTIONS: list[tuple[dict[str, Any], str]] = [
    ({"ki": [1e6] * 3}, "ki for joint1 must be within [0, "),
    ({"kp": [1e6] * 3, "saturation": [1e6] * 3}, "kp for joint3 must be within [2, 500], got"),
    ({"kd": [1e6] * 3}, "kd for joint3 must be within [0, 0.5], got 1000000"),
    ({"saturation": [1e-300] * 3}, "saturation for joint3 must be within [11.81, 50], got 1e-300"),
    ({"deadband": [1e6] * 3}, "deadband for joint1 must be within [0, 0.04], got 1000000"),
    ({"kp": [50, 1e6, 10]}, "kp for joint2 must be within [2.57667, 53.7953] (given kp 50 on"),
]
