"""The sign-in users file: one ``name:hash`` line per user, passwords stored only as salted scrypt hashes.

Format of a hash: ``scrypt$N$r$p$SALT$KEY`` (salt and key in URL-safe base64). scrypt (RFC 7914,
``hashlib.scrypt``) is memory-hard, so a stolen users file costs an attacker ~16 MiB and tens of ms
per guess. Lines starting with ``#`` and blank lines are ignored. Written only by ``wispsim
add-user``, atomically (a temporary file renamed over the old one). Standard library only.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import os
import re
import secrets
import tempfile

SCRYPT_N, SCRYPT_R, SCRYPT_P = 2**14, 8, 1
NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._@-]{0,63}")
MIN_PASSWORD = 8
MAX_PASSWORD = 1024


class UsersFileError(ValueError):
    """A users file or an entry for it that was refused; the message names the line or the field."""


def _b64(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).decode("ascii").rstrip("=")


def _unb64(text: str) -> bytes:
    return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))


def _scrypt(password: str, salt: bytes, n: int, r: int, p: int) -> bytes:
    return hashlib.scrypt(password.encode("utf-8"), salt=salt, n=n, r=r, p=p, dklen=32, maxmem=64 * 1024 * 1024)


def hash_password(password: str) -> str:
    """A new salted scrypt hash of ``password``."""
    if not MIN_PASSWORD <= len(password) <= MAX_PASSWORD:
        raise UsersFileError(f"password: {len(password)} characters; use {MIN_PASSWORD} to {MAX_PASSWORD}")
    salt = secrets.token_bytes(16)
    key = _scrypt(password, salt, SCRYPT_N, SCRYPT_R, SCRYPT_P)
    return f"scrypt${SCRYPT_N}${SCRYPT_R}${SCRYPT_P}${_b64(salt)}${_b64(key)}"


def _parse_hash(text: str) -> tuple[int, int, int, bytes, bytes]:
    parts = text.split("$")
    if len(parts) != 6 or parts[0] != "scrypt":
        raise UsersFileError("not a scrypt$N$r$p$salt$key hash")
    n, r, p = (int(x) for x in parts[1:4])
    if not (2 <= n <= 2**20 and n & (n - 1) == 0 and 1 <= r <= 32 and 1 <= p <= 16):
        raise UsersFileError(f"scrypt parameters N={n}, r={r}, p={p} out of range")
    return n, r, p, _unb64(parts[4]), _unb64(parts[5])


def verify_password(password: str, stored: str) -> bool:
    """True when ``password`` matches the stored hash (constant-time comparison)."""
    n, r, p, salt, key = _parse_hash(stored)
    if len(password) > MAX_PASSWORD:
        return False
    return hmac.compare_digest(_scrypt(password, salt, n, r, p), key)


_DUMMY = hash_password("not-a-password-of-anyone")


def check_login(users: dict[str, str], name: str, password: str) -> bool:
    """True only for a listed user with the right password. An unknown name costs one scrypt too, so
    the time taken does not tell which part was wrong."""
    stored = users.get(name)
    ok = verify_password(password, stored or _DUMMY)
    return ok and stored is not None


def read_users(path: str | os.PathLike) -> dict[str, str]:
    """``{name: hash}`` from a users file; a malformed line is an error naming its line number."""
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except OSError as exc:
        raise UsersFileError(f"cannot read the users file {os.fspath(path)!r}: {exc.strerror}") from None
    users: dict[str, str] = {}
    for i, line in enumerate(lines, 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        name, sep, stored = line.partition(":")
        if not sep or not NAME_RE.fullmatch(name):
            raise UsersFileError(f"{os.fspath(path)} line {i}: expected NAME:HASH with NAME like {NAME_RE.pattern}")
        try:
            _parse_hash(stored)
        except (UsersFileError, ValueError) as exc:
            raise UsersFileError(f"{os.fspath(path)} line {i} (user {name!r}): {exc}") from None
        users[name] = stored
    return users


def add_user(path: str | os.PathLike, name: str, password: str) -> bool:
    """Add ``name`` or replace its password; returns True if the user is new. Other lines are kept."""
    if not NAME_RE.fullmatch(name or ""):
        raise UsersFileError(f"user name {name!r}: use 1 to 64 of A-Z a-z 0-9 . _ @ - (starting with a letter or digit)")
    path = os.fspath(path)
    lines: list[str] = []
    mode = 0o644  # hashes only; the container's user (uid 10001) must be able to read a new file
    if os.path.exists(path):
        mode = os.stat(path).st_mode & 0o777
        read_users(path)  # refuse to rewrite a file that is already malformed
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    entry = f"{name}:{hash_password(password)}"
    new = True
    for i, line in enumerate(lines):
        if line.strip().partition(":")[0] == name:
            lines[i], new = entry, False
    if new:
        lines.append(entry)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".users-")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
    return new
