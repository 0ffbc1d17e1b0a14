"""MAVLink 2 signing keys: the 32-byte secret from a key file (docs/interfaces.md section 5)."""

from __future__ import annotations

import hashlib
from pathlib import Path

from transports.mavlink_protocol import MavlinkLinkError


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 secret key in ``path``.

    Accepted: 64 hexadecimal digits; exactly 32 bytes of binary; or any other text, taken as a passphrase and
    hashed with SHA-256 (the key MAVProxy's ``signing setup PASSPHRASE`` installs on the vehicle).
    """
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise MavlinkLinkError(f"cannot read signing key file {path}: {exc.strerror or exc}") from None
    text = data.strip()
    try:
        if len(text) == 64:
            return bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        pass
    if len(data) == 32:
        return data
    if not text:
        raise MavlinkLinkError(f"signing key file {path} is empty")
    return hashlib.sha256(text).digest()
