"""Log-in attempts are limited per (user name, address) and per account, in sliding windows.

An attempt is counted as a failure **before** its password is checked, under one lock with the check of
the limit (``begin``): so N parallel wrong guesses let exactly ``max_failures`` reach the password check,
never more (a check-then-count would let every request that checks before the first one counts through).
A right password takes its own attempt back (``succeeded``), as does an attempt that never reached the
password check (``cancel``).

- Per (name, address): ``max_failures`` in ``window_s``, then that pair waits until its oldest failure
  leaves the window.
- Per account (the name, from any address): ``account_max_failures`` in ``account_window_s``, then the
  account is locked, also for the right password, until the window has passed; an administrator can unlock
  it sooner (``unlock``, ``POST /api/users/{id}/unlock``). This bounds guesses spread over many addresses.

A right password forgives that pair's own failures (the user's typos), not other addresses' failures on the
account. Names are compared lower-cased, as the store does. In memory: one web process per station
(README, "Settings"); both maps are bounded (least recently active keys are dropped first).
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

#: Keys kept per map; past it the least recently active ones are forgotten (a flood of names must not
#: grow memory without bound).
MAX_KEYS = 10_000


@dataclass(frozen=True)
class LoginAttempt:
    """One counted attempt, to be taken back with ``succeeded`` or ``cancel``."""

    name: str
    ip: str
    at: float


class LoginRefused(Exception):  # noqa: N818  (a refusal, not an error of the program)
    """Too many failures: ``scope`` says which limit (``address`` or ``account``)."""

    def __init__(self, retry_after_s: float, scope: Literal["address", "account"]) -> None:
        super().__init__(f"refused for {retry_after_s:.0f} s ({scope})")
        self.retry_after_s = retry_after_s
        self.scope = scope


class LoginRateLimiter:
    def __init__(self, max_failures: int, window_s: float, account_max_failures: int | None = None,
                 account_window_s: float | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.max_failures = max_failures
        self.window_s = window_s
        self.account_max_failures = account_max_failures if account_max_failures is not None else \
            max_failures * 4
        self.account_window_s = account_window_s if account_window_s is not None else window_s * 3
        self.clock = clock
        # (name, ip) -> failure times; name -> (time, ip) of failures from any address.
        self._pairs: OrderedDict[tuple[str, str], deque[float]] = OrderedDict()
        self._accounts: OrderedDict[str, deque[tuple[float, str]]] = OrderedDict()
        self._lock = threading.Lock()

    # -- internals (called with the lock held) -----------------------------------------------------------
    def _pair(self, key: tuple[str, str], now: float) -> deque[float]:
        q = self._pairs.setdefault(key, deque())
        self._pairs.move_to_end(key)
        while q and now - q[0] >= self.window_s:
            q.popleft()
        return q

    def _account(self, name: str, now: float) -> deque[tuple[float, str]]:
        q = self._accounts.setdefault(name, deque())
        self._accounts.move_to_end(name)
        while q and now - q[0][0] >= self.account_window_s:
            q.popleft()
        return q

    def _bound(self) -> None:
        for table in (self._pairs, self._accounts):
            while len(table) > MAX_KEYS:
                table.popitem(last=False)

    # -- the interface -----------------------------------------------------------------------------------
    def begin(self, username: str, ip: str) -> LoginAttempt:
        """Count an attempt as a failure now, or raise :class:`LoginRefused` if a limit is reached."""
        name = username.lower()
        with self._lock:
            now = self.clock()
            account = self._account(name, now)
            if len(account) >= self.account_max_failures:
                raise LoginRefused(max(1.0, self.account_window_s - (now - account[0][0])), "account")
            pair = self._pair((name, ip), now)
            if len(pair) >= self.max_failures:
                raise LoginRefused(max(1.0, self.window_s - (now - pair[0])), "address")
            pair.append(now)
            account.append((now, ip))
            self._bound()
            return LoginAttempt(name, ip, now)

    def cancel(self, attempt: LoginAttempt) -> None:
        """Take back an attempt whose password was never checked (e.g. the server was too busy)."""
        with self._lock:
            pair = self._pairs.get((attempt.name, attempt.ip))
            if pair is not None and attempt.at in pair:
                pair.remove(attempt.at)
            account = self._accounts.get(attempt.name)
            if account is not None and (attempt.at, attempt.ip) in account:
                account.remove((attempt.at, attempt.ip))

    def succeeded(self, attempt: LoginAttempt) -> None:
        """The password was right: that pair's failures are forgiven, others' on the account are not."""
        with self._lock:
            self._pairs.pop((attempt.name, attempt.ip), None)
            account = self._accounts.get(attempt.name)
            if account is not None:
                kept = deque(entry for entry in account if entry[1] != attempt.ip)
                self._accounts[attempt.name] = kept

    def locked_for_s(self, username: str) -> float:
        """Seconds until the account's limit lets a log-in through again (0: not locked)."""
        name = username.lower()
        with self._lock:
            now = self.clock()
            account = self._accounts.get(name)
            if account is None:
                return 0.0
            while account and now - account[0][0] >= self.account_window_s:
                account.popleft()
            if len(account) < self.account_max_failures:
                return 0.0
            return max(0.0, self.account_window_s - (now - account[0][0]))

    def unlock(self, username: str) -> bool:
        """Forget every failure of the account (all addresses); True if it was locked."""
        name = username.lower()
        was_locked = self.locked_for_s(name) > 0
        with self._lock:
            self._accounts.pop(name, None)
            for key in [k for k in self._pairs if k[0] == name]:
                del self._pairs[key]
        return was_locked
