"""Bearer tokens, session cookies and CSRF tokens: 256 random bits each; only their SHA-256
is stored (the value is unguessable, so a fast hash is the right one: a leaked database
gives no usable credential)."""

from __future__ import annotations

import hashlib
import hmac
import secrets

TOKEN_PREFIX = "vr_"
SESSION_PREFIX = "vrs_"
# characters of a token kept in the clear so a person can tell tokens apart in a listing
SHOWN_CHARS = 10


def new_secret(prefix: str = TOKEN_PREFIX) -> str:
    return prefix + secrets.token_urlsafe(32)


def digest(value: str) -> str:
    return hashlib.sha256(value.encode("utf-8")).hexdigest()


def matches(value: str, expected_digest: str) -> bool:
    """Constant-time comparison of ``value``'s digest with a stored one."""
    return hmac.compare_digest(digest(value), expected_digest)


def shown_prefix(token: str) -> str:
    return token[:SHOWN_CHARS]


def new_password() -> str:
    """A generated password for the first admin (about 96 bits)."""
    return secrets.token_urlsafe(12)
