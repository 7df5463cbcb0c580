"""Who may use `velkin foxglove`, and for what: a page from another web origin is refused at the
handshake (cross-site WebSocket hijacking), and without --foxglove-control nothing that moves the
arm or changes velkin is served."""

from __future__ import annotations

import pytest

from velkin.viewing.origin_gate import DEFAULT_ORIGINS, origin_allowed


@pytest.mark.parametrize(
    ("origin", "allowed"),
    [
        (None, True),  # a native client
        ("https://app.foxglove.dev", True),
        ("http://localhost:3000", True),
        ("http://localhost", True),
        ("http://127.0.0.1:8080", True),
        ("http://[::1]:5173", True),
        ("HTTP://LOCALHOST:3000", True),
        ("http://evil.example.com", False),
        ("http://localhost.evil.example.com", False),
        ("http://localhost:3000.evil.example.com", False),
        ("https://app.foxglove.dev.evil.example.com", False),
        ("http://app.foxglove.dev", False),
        ("null", False),
        ("", False),
    ],
)
def test_origins_allowed_by_default(origin: str | None, allowed: bool) -> None:
    assert origin_allowed(origin, DEFAULT_ORIGINS) is allowed
