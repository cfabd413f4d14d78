"""The one settings class. Every setting is read from the environment with the prefix ``FESDASH_``;
other programs rely on these names (DESIGN.md section 5). Unsafe or impossible values are refused at
start-up with a message that names the setting.
"""

from __future__ import annotations

import ipaddress
import math
import re
from pathlib import Path

from pydantic import Field, ValidationError, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

ENV_PREFIX = "FESDASH_"

#: Device kinds accepted in ``FESDASH_STIMULATOR`` and ``FESDASH_FORCE_SENSOR`` (``KIND:PORT``).
STIMULATOR_KINDS = ("sciencemode2", "line")
FORCE_SENSOR_KINDS = ("line",)

# The loop must tick at least at the paper's 100 Hz and may go to 2 kHz; slower loops would stretch the
# fault-detection times of DESIGN.md section 3 past what is safe.
MIN_CONTROL_PERIOD_S = 0.0005
MAX_CONTROL_PERIOD_S = 0.01

_DEVICE_SPEC = re.compile(r"^(?P<kind>[a-z0-9_]+):(?P<port>.+)$")


class SettingsError(ValueError):
    """A setting has an unsafe or impossible value; the message names the environment variable."""


def parse_device_spec(value: str, kinds: tuple[str, ...], setting: str) -> tuple[str, str | None]:
    """Split ``virtual`` or ``KIND:PORT`` into ``(kind, port)``; ``port`` is None for ``virtual``."""
    value = value.strip()
    if value == "virtual":
        return "virtual", None
    match = _DEVICE_SPEC.match(value)
    if match is None or match["kind"] not in kinds:
        allowed = ", ".join(f"{k}:PORT" for k in kinds)
        raise ValueError(f"{setting} must be 'virtual' or one of {allowed} (PORT is a pyserial URL), "
                         f"not {value!r}")
    return match["kind"], match["port"]


IPNetwork = ipaddress.IPv4Network | ipaddress.IPv6Network


def parse_networks(value: str) -> tuple[IPNetwork, ...]:
    """``"127.0.0.1, 10.0.0.0/8"`` -> networks (a bare address is a /32 or /128); a bad entry is refused."""
    networks = []
    for part in (p.strip() for p in value.split(",")):
        if not part:
            continue
        try:
            networks.append(ipaddress.ip_network(part, strict=False))
        except ValueError:
            raise ValueError(f"{part!r} is not an IP address or a CIDR network (e.g. 10.0.0.0/8)") from None
    return tuple(networks)


class Settings(BaseSettings):
    """fesdash's settings (environment variables ``FESDASH_<NAME>``)."""

    model_config = SettingsConfigDict(env_prefix=ENV_PREFIX, extra="ignore", validate_default=True)

    data_dir: Path = Field(Path("./data"), description="Where the database, backups and logs live.")
    database_url: str = Field("", description="SQLAlchemy URL; default: SQLite file in the data directory.")
    host: str = Field("127.0.0.1", description="Address to listen on; 127.0.0.1 unless told otherwise.")
    port: int = Field(8000, description="TCP port of the dashboard.")
    control_period_s: float = Field(0.01, description="Control loop period h in seconds (paper: 0.01).")
    stimulator: str = Field("virtual", description="'virtual' or KIND:PORT, e.g. sciencemode2:/dev/ttyUSB0.")
    force_sensor: str = Field("virtual", description="'virtual' or line:PORT.")
    virtual_participant: str = Field("paper", description="A preset name or a JSON file (DESIGN.md s. 5).")
    virtual_speed: float = Field(1.0, description="Virtual clock speed: 1 real time, 0 as fast as possible.")
    # Server (engineer D): accounts, sessions, static files.
    session_idle_timeout_s: float = Field(1800.0, gt=0, description="Log-in ends after this idle time.")
    session_absolute_timeout_s: float = Field(43200.0, gt=0, description="Log-in ends this long after it "
                                              "began, whatever the activity.")
    cookie_secure: bool = Field(False, description="Mark the session cookie Secure (set behind a TLS proxy).")
    login_max_failures: int = Field(5, ge=1, description="Failed log-ins per name and address, then a pause.")
    login_window_s: float = Field(300.0, gt=0, description="Window over which failed log-ins are counted.")
    login_account_max_failures: int = Field(20, ge=1, description="Failed log-ins per account from any "
                                            "address within login_account_window_s, then the account is "
                                            "locked until the window has passed (or an admin unlocks it).")
    login_account_window_s: float = Field(900.0, gt=0, description="Window of the per-account limit.")
    trusted_proxies: str = Field("", description="Comma-separated IPs/CIDRs of reverse proxies whose "
                                 "X-Forwarded-For is believed; empty: none (the peer's address is used).")
    max_body_bytes: int = Field(1048576, gt=0, description="Largest request body accepted, in bytes.")
    allowed_origins: str = Field("", description="Extra Origins accepted on the WebSocket, comma separated "
                                 "(the server's own host is always accepted).")
    frontend_dir: Path | None = Field(None, description="Static files of the dashboard; default: frontend/ "
                                      "next to backend/.")
    fit_workers: int = Field(1, ge=1, le=8, description="Worker processes for fits, tuning and previews.")

    @field_validator("port")
    @classmethod
    def _port_in_range(cls, value: int) -> int:
        if not 1 <= value <= 65535:
            raise ValueError("must be a TCP port between 1 and 65535")
        return value

    @field_validator("host")
    @classmethod
    def _host_not_empty(cls, value: str) -> str:
        if not value.strip():
            raise ValueError("must be an address to listen on, e.g. 127.0.0.1")
        return value.strip()

    @field_validator("control_period_s")
    @classmethod
    def _period_safe(cls, value: float) -> float:
        if not math.isfinite(value) or not MIN_CONTROL_PERIOD_S <= value <= MAX_CONTROL_PERIOD_S:
            raise ValueError(f"must be between {MIN_CONTROL_PERIOD_S} s (2 kHz) and "
                             f"{MAX_CONTROL_PERIOD_S} s (100 Hz)")
        return value

    @field_validator("virtual_speed")
    @classmethod
    def _speed_valid(cls, value: float) -> float:
        if not math.isfinite(value) or value < 0:
            raise ValueError("must be a finite factor >= 0 (1 = real time, 0 = as fast as the CPU allows)")
        return value

    @field_validator("trusted_proxies")
    @classmethod
    def _proxies_are_networks(cls, value: str) -> str:
        parse_networks(value)
        return ",".join(p.strip() for p in value.split(",") if p.strip())

    @field_validator("stimulator")
    @classmethod
    def _stimulator_spec(cls, value: str) -> str:
        parse_device_spec(value, STIMULATOR_KINDS, "FESDASH_STIMULATOR")
        return value.strip()

    @field_validator("force_sensor")
    @classmethod
    def _sensor_spec(cls, value: str) -> str:
        parse_device_spec(value, FORCE_SENSOR_KINDS, "FESDASH_FORCE_SENSOR")
        return value.strip()

    @field_validator("virtual_participant")
    @classmethod
    def _participant_given(cls, value: str) -> str:
        value = value.strip()
        if not value:
            raise ValueError("must be a preset name (e.g. 'paper') or a JSON file")
        if value.endswith(".json") and not Path(value).is_file():
            raise ValueError(f"file {value!r} does not exist")
        return value

    @model_validator(mode="after")
    def _default_database(self) -> Settings:
        if not self.database_url:
            self.database_url = f"sqlite:///{(self.data_dir / 'fesdash.sqlite3').as_posix()}"
        return self

    @property
    def stimulator_spec(self) -> tuple[str, str | None]:
        return parse_device_spec(self.stimulator, STIMULATOR_KINDS, "FESDASH_STIMULATOR")

    @property
    def force_sensor_spec(self) -> tuple[str, str | None]:
        return parse_device_spec(self.force_sensor, FORCE_SENSOR_KINDS, "FESDASH_FORCE_SENSOR")

    @property
    def trusted_proxy_networks(self) -> tuple[IPNetwork, ...]:
        return parse_networks(self.trusted_proxies)

    @property
    def devices_are_virtual(self) -> bool:
        return self.stimulator == "virtual" and self.force_sensor == "virtual"


def load_settings(**overrides: object) -> Settings:
    """Read the settings from the environment, with ``overrides`` (e.g. from CLI flags) taking precedence.

    Raises :class:`SettingsError` whose message names the environment variable and the reason.
    """
    try:
        return Settings(**{k: v for k, v in overrides.items() if v is not None})
    except ValidationError as exc:
        problems = []
        for error in exc.errors():
            field = str(error["loc"][0]) if error["loc"] else "settings"
            reason = error["msg"].removeprefix("Value error, ")
            problems.append(f"{ENV_PREFIX}{field.upper()}: {reason}")
        raise SettingsError("; ".join(problems)) from None
