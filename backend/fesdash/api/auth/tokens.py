"""Secrets for cookies, CSRF and bearer tokens. Only SHA-256 digests of session and API secrets are stored:
they are 256-bit random values, so a fast hash is enough (no password-style stretching needed)."""

from __future__ import annotations

import hashlib
import hmac
import secrets

API_TOKEN_PREFIX = "fes_"


def new_secret() -> str:
    return secrets.token_urlsafe(32)


def digest(secret: str) -> str:
    return hashlib.sha256(secret.encode()).hexdigest()


def new_api_token() -> tuple[str, str, str]:
    """``(token, digest, display_prefix)``; the token itself is shown once and never stored."""
    token = API_TOKEN_PREFIX + secrets.token_urlsafe(32)
    return token, digest(token), token[: len(API_TOKEN_PREFIX) + 6]


def same(a: str | None, b: str | None) -> bool:
    return a is not None and b is not None and hmac.compare_digest(a.encode(), b.encode())
