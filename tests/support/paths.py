"""Where the tests find the repository and their own files."""

from __future__ import annotations

from pathlib import Path

#: The repository's root (README.md, docker/, schemas/, services/).
REPO = Path(__file__).resolve().parents[2]
#: This folder: helpers that tests start as scripts, and the ROS 2 message definitions.
SUPPORT = Path(__file__).resolve().parent
