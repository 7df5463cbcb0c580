"""Credentials and access-control rules for a router of a test's own (the README's rules file)."""

from __future__ import annotations

import secrets
from pathlib import Path

from paths import REPO

from velkin.stack.launch import free_loopback_port
from velkin.stack.up import UpConfig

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


def secured_stack(tmp: Path, users: tuple[str, ...]) -> tuple[UpConfig, dict[str, str]]:
    """A lockstep stack behind a router of `users`' credentials (velkin among them) and the
    shipped rules, its processes the `velkin` user, as the README starts one; the passwords."""
    credentials, passwords = router_credentials(tmp, users)
    config = UpConfig(
        listen=f"tcp/127.0.0.1:{free_loopback_port()}",
        clock="lockstep",
        log_dir=tmp / "logs",
        user="velkin",
        password_file=credential(tmp, "velkin", passwords),
        credentials=credentials,
        access_control=ACL,
    )
    return config, passwords
