"""The MAVLink signing key from its file: 32 raw bytes, or 64 hex digits (and a newline).

Errors name the file and what is wrong, never the key's bytes. MAVProxy's `signing setup
<passphrase>` uses SHA-256(passphrase): `printf %s PASS | sha256sum | cut -c1-64 > key`
makes the same key for crawlerd.
"""

from __future__ import annotations

import string
from pathlib import Path

from daemon.config.yamlconf import ConfigError
from drivers.mavlink.codec import KEY_BYTES


class KeyFileError(ConfigError):
    """A key file crawlerd cannot use: exit 78 like any refused configuration."""


def load_key(path: Path) -> bytes:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise KeyFileError(f"{path}: cannot read the signing key: {exc.strerror}") from None
    if len(data) == KEY_BYTES:
        return data
    text = data.strip()
    if len(text) == 2 * KEY_BYTES and all(chr(c) in string.hexdigits for c in text):
        return bytes.fromhex(text.decode())
    raise KeyFileError(f"{path}: a signing key is {KEY_BYTES} raw bytes or "
                       f"{2 * KEY_BYTES} hex digits, this file has {len(data)} bytes")
