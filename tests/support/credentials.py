"""Credentials and access-control rules for a router of a test's own (the README's rules file)."""

from __future__ import annotations

import secrets
from pathlib import Path

from paths import REPO

ACL = REPO / "docker" / "zenoh" / "access-control.json5"


def credential(tmp: Path, user: str, passwords: dict[str, str]) -> Path:
    path = tmp / f"{user}.password"
    path.write_text(passwords[user] + "\n")
    path.chmod(0o600)
    return path


def router_credentials(tmp: Path, users: tuple[str, ...]) -> tuple[Path, dict[str, str]]:
    """A fresh password for each user, and the router's credentials file of them (0600)."""
    passwords = {user: secrets.token_hex(16) for user in users}
    credentials = tmp / "credentials.txt"
    credentials.write_text("".join(f"{u}:{p}\n" for u, p in passwords.items()))
    credentials.chmod(0o600)
    return credentials, passwords
