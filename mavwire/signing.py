"""The MAVLink 2 signing key (mavlink.io/en/guide/message_signing.html): 32 bytes, derived as
MAVProxy's ``signing setup`` does, the SHA-256 of a passphrase."""
from __future__ import annotations

import hashlib
from pathlib import Path

KEY_BYTES = 32


def key_from_passphrase(passphrase: str) -> bytes:
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def key_from_file(path: str | Path) -> bytes:
    """The key from the passphrase on the first line of ``path`` (stripped); ValueError with one
    line naming the file when it cannot be read, is not text or holds no passphrase."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as error:
        raise ValueError(f"signing key file {path}: {error.strerror or error}") from None
    except UnicodeDecodeError:
        raise ValueError(f"signing key file {path}: not a text file (it must hold a passphrase)") from None
    except ValueError:  # a NUL byte in the name
        raise ValueError(f"signing key file {path!r}: not a file name") from None
    lines = text.strip().splitlines()
    passphrase = lines[0].strip() if lines else ""
    if not passphrase:
        raise ValueError(f"signing key file {path}: empty (it must hold a passphrase)")
    return key_from_passphrase(passphrase)
