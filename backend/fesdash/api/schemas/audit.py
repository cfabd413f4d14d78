from __future__ import annotations

from datetime import datetime
from typing import Any

from .common import Out


class AuditOut(Out):
    id: int
    at: datetime
    user_id: int | None
    username: str | None
    action: str
    target: str | None
    details: dict[str, Any]
    ip: str | None
