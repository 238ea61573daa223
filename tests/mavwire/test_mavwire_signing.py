"""The MAVLink 2 signing key both sides derive (mavwire/signing.py), as MAVProxy's signing setup."""
from __future__ import annotations

import hashlib

import pytest

from mavwire.signing import KEY_BYTES, key_from_file, key_from_passphrase


def test_the_key_is_the_sha256_of_the_first_line(tmp_path):
    path = tmp_path / "key"
    path.write_text("  secret phrase \nsecond line ignored\n")
    assert key_from_file(path) == hashlib.sha256(b"secret phrase").digest() == key_from_passphrase("secret phrase")
    assert len(key_from_file(path)) == KEY_BYTES


@pytest.mark.parametrize("content, problem", [(b"", "empty"), (b"\n\n", "empty"),
                                              (b"\xff\xfe\x00", "not a text file")])
def test_unusable_files_are_one_line_value_errors(tmp_path, content, problem):
    path = tmp_path / "key"
    path.write_bytes(content)
    with pytest.raises(ValueError, match=problem) as info:
        key_from_file(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("name, problem", [("missing", "No such file"), ("nul\x00byte", "not a file name")])
def test_unreadable_names(tmp_path, name, problem):
    with pytest.raises(ValueError, match=problem):
        key_from_file(tmp_path / name)
