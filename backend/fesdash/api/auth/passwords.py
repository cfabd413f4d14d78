"""Password hashing with Argon2id (argon2-cffi's defaults, RFC 9106 low-memory profile), the bound on how
many hashes run at once, and the password rules.

Each Argon2 computation takes tens of milliseconds of CPU and 64 MiB of memory. Without a bound, a burst
of log-ins would occupy every thread of the server's pool (and gigabytes of memory), and every other
request that needs a thread would wait behind them. So at most ``HASH_SLOTS`` run at once; a log-in waits
for a slot on the event loop, holding no thread, for at most ``HASH_WAIT_S``, then is answered 503.
"""

from __future__ import annotations

import asyncio
import contextlib
import threading
import weakref
from collections.abc import AsyncIterator, Iterator

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError

from .common_passwords import COMMON_PASSWORDS, COMMON_WORDS

_hasher = PasswordHasher()
#: Verified against when the user does not exist, so that a missing name takes as long as a wrong password.
_DUMMY_HASH = _hasher.hash("not-a-password-of-anyone")

#: Argon2 computations at once (the station has 2 cores; each hash uses argon2's 4 lanes).
HASH_SLOTS = 2
#: How long a request waits for a slot before it is answered 503.
HASH_WAIT_S = 5.0
#: How often a request that has its event loop's turn looks for the process-wide slot, should a worker
#: thread (an administrator's account change) hold it.
_POLL_S = 0.01
_slots = threading.BoundedSemaphore(HASH_SLOTS)
#: Per event loop, the queue of log-ins waiting for their turn (asyncio's semaphore is fair and wakes a
#: waiter only when a slot is free: no polling). Per loop, because an asyncio semaphore belongs to one loop;
#: the server has one, tests have several.
_loop_slots: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, asyncio.Semaphore] = \
    weakref.WeakKeyDictionary()

MIN_PASSWORD_LENGTH = 12
MAX_PASSWORD_LENGTH = 1024
BUSY = "the server is busy checking other passwords; try again in a few seconds"


class HashingBusy(Exception):  # noqa: N818  (a refusal, not an error of the program)
    """No hashing slot became free in time."""


def set_hash_slots(slots: int) -> None:
    """Change the number of slots (tests; takes effect for the next acquisitions)."""
    global _slots, HASH_SLOTS
    HASH_SLOTS = slots
    _slots = threading.BoundedSemaphore(slots)
    _loop_slots.clear()


@contextlib.asynccontextmanager
async def hashing_slot(wait_s: float | None = None) -> AsyncIterator[None]:
    """Hold one hashing slot, waited for on the event loop (no thread is taken while waiting); raises
    :class:`HashingBusy` after ``wait_s`` (default ``HASH_WAIT_S``)."""
    loop = asyncio.get_running_loop()
    turn = _loop_slots.get(loop)
    if turn is None:
        turn = _loop_slots.setdefault(loop, asyncio.Semaphore(HASH_SLOTS))
    deadline = loop.time() + (HASH_WAIT_S if wait_s is None else wait_s)
    try:
        await asyncio.wait_for(turn.acquire(), max(0.0, deadline - loop.time()))
    except TimeoutError:
        raise HashingBusy(BUSY) from None
    try:
        slots = _slots
        while not slots.acquire(blocking=False):
            if loop.time() >= deadline:
                raise HashingBusy(BUSY)
            await asyncio.sleep(_POLL_S)
        try:
            yield
        finally:
            slots.release()
    finally:
        turn.release()


@contextlib.contextmanager
def hashing_slot_blocking(wait_s: float | None = None) -> Iterator[None]:
    """The same slot for code already on a worker thread (administrators' account changes, the CLI)."""
    slots = _slots
    if not slots.acquire(timeout=HASH_WAIT_S if wait_s is None else wait_s):
        raise HashingBusy(BUSY)
    try:
        yield
    finally:
        slots.release()


def hash_password(password: str) -> str:
    return _hasher.hash(password)


def verify_password(password_hash: str | None, password: str) -> bool:
    try:
        return _hasher.verify(password_hash or _DUMMY_HASH, password) and password_hash is not None
    except (VerificationError, InvalidHashError):
        return False


def needs_rehash(password_hash: str) -> bool:
    return _hasher.check_needs_rehash(password_hash)


# -- the rules for new passwords --------------------------------------------------------------------------

def _letters_and_digits(text: str) -> str:
    return "".join(ch for ch in text.lower() if ch.isalnum())


#: Digits and symbols written for letters (``p@ssw0rd``).
_LEET = str.maketrans({"@": "a", "4": "a", "8": "b", "3": "e", "1": "i", "!": "i", "0": "o", "$": "s",
                       "5": "s", "7": "t", "+": "t"})
#: What common passwords put around a word (``Summer2024!``).
_DECORATION = "0123456789!@#$%^&*()_+-=.,;:?~'\" \t"


def _candidates(password: str) -> set[str]:
    """The forms compared with the lists: as typed, letters and digits only, and the middle without its
    digits and symbols around it, also with digits and symbols read as letters."""
    lowered = password.lower()
    middle = lowered.strip(_DECORATION)
    return {lowered, _letters_and_digits(lowered), _letters_and_digits(middle),
            _letters_and_digits(middle.translate(_LEET))}


def password_problem(password: str, username: str | None = None) -> str | None:
    """Why ``password`` may not be used for a new or changed password, or None if it may.

    At least 12 characters (NIST SP 800-63B's advice is length, not composition rules), not one of the
    most common passwords (also in other case, with separators, or with digits and symbols around a common
    word), not one or two characters or a short run repeated, and not built on the user name."""
    if len(password) < MIN_PASSWORD_LENGTH:
        return f"must be at least {MIN_PASSWORD_LENGTH} characters"
    if len(password) > MAX_PASSWORD_LENGTH:
        return f"must be at most {MAX_PASSWORD_LENGTH} characters"
    core = _letters_and_digits(password)
    if len(set(password)) <= 2 or (core and len(set(core)) <= 2):
        return "is one or two characters repeated; choose a passphrase of several words"
    forms = _candidates(password)
    if ("" in forms or forms & COMMON_PASSWORDS or forms & COMMON_WORDS
            or any(_is_repeated_common(form) for form in forms)):
        return "is one of the most common passwords; choose a passphrase of several words"
    if username:
        name = _letters_and_digits(username)
        if name and any(name == form or (len(name) >= 4 and name in form and len(form) - len(name) < 6)
                        for form in forms):
            return "must not be (or be built on) the user name"
    return None


def _is_repeated_common(core: str) -> bool:
    """``qwertyqwerty``, ``abc123abc123``: a short common run repeated."""
    for size in range(2, len(core) // 2 + 1):
        if len(core) % size == 0 and core[:size] * (len(core) // size) == core:
            unit = core[:size]
            return unit in COMMON_PASSWORDS or unit in COMMON_WORDS or unit.isdigit() or size <= 4
    return False
