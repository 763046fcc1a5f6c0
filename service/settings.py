"""Service settings: where the store lives, what the service may run, who may write.

One frozen model; every field can be set from the environment as
``BIAXDEM_<FIELD>`` (``BIAXDEM_DATA_DIR``, ``BIAXDEM_TOKEN``,
``BIAXDEM_MAX_PARTICLES``, ...), explicit arguments winning over the
environment.  The caps bound what one request can make the machine do; the
solver's own models bound what is physically valid.
"""
from __future__ import annotations

import ipaddress
import os
from pathlib import Path
from typing import Optional

from pydantic import BaseModel, ConfigDict, Field, SecretStr, field_validator, model_validator

__all__ = ["Settings", "ENV_PREFIX", "MIN_TOKEN_LENGTH", "MIN_TOKEN_DISTINCT", "is_loopback", "is_ip_literal",
           "default_data_dir", "token_problem"]

ENV_PREFIX = "BIAXDEM_"
#: shortest accepted token: 16 characters are about 95 bits of a random base64 string
MIN_TOKEN_LENGTH = 16
#: fewest different characters in an accepted token (16 random base64 characters have ~14)
MIN_TOKEN_DISTINCT = 10
#: how to make a good token (said by every refusal)
TOKEN_RECIPE = "generate one with: python -c \"import secrets; print(secrets.token_urlsafe(32))\""


def token_problem(value: str) -> Optional[str]:
    """Why ``value`` cannot be this service's token, or None when it can.

    A token travels in an HTTP header, which is Latin-1 text with no
    surrounding whitespace: whitespace or control characters could never be
    sent back intact, non-ASCII characters arrive re-encoded (a UTF-8 client
    never matches).  Short tokens and tokens of few different characters
    (sixteen 'x', 'abab...') are trivially guessed.
    """
    bad = sorted({c for c in value if not (0x21 <= ord(c) <= 0x7E)})
    if bad:
        shown = ", ".join(repr(c) for c in bad[:5])
        return (f"{ENV_PREFIX}TOKEN may hold only printable ASCII characters without spaces (it has {shown}): "
                "such a token can never be sent intact in an Authorization header")
    if len(value) < MIN_TOKEN_LENGTH:
        return f"{ENV_PREFIX}TOKEN must be at least {MIN_TOKEN_LENGTH} characters (it has {len(value)})"
    distinct = len(set(value))
    if distinct < MIN_TOKEN_DISTINCT:
        return (f"{ENV_PREFIX}TOKEN is trivially guessable: it has {distinct} different characters, "
                f"fewer than {MIN_TOKEN_DISTINCT}")
    return None


def default_data_dir() -> Path:
    """``$XDG_DATA_HOME/biaxdem``, else ``~/.local/share/biaxdem``."""
    base = os.environ.get("XDG_DATA_HOME") or os.path.join(os.path.expanduser("~"), ".local", "share")
    return Path(base) / "biaxdem"


def is_ip_literal(host: str) -> bool:
    """True for an IPv4 or IPv6 address (no name): a Host header that no DNS
    rebinding can produce, since rebinding needs a name the attacker resolves."""
    try:
        ipaddress.ip_address(host.strip().strip("[]"))
        return True
    except ValueError:
        return False


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class Settings(BaseModel):
    """Everything the service needs to know about its deployment."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    data_dir: Path = Field(default_factory=default_data_dir,
                           description="directory of the SQLite store (runs.sqlite3) and the run results")
    host: str = Field("127.0.0.1", description="bind address; any non-loopback address requires a token")
    port: int = Field(8000, ge=0, le=65535, description="bind port")
    token: Optional[SecretStr] = Field(
        None, description=f"bearer token for writes (POST, DELETE), at least {MIN_TOKEN_LENGTH} characters; "
                          "required when host is not a loopback address.  Without a token, writes are accepted "
                          "from loopback clients only")
    token_for_reads: bool = Field(
        False, description="require the token for the API's reads too (GET /api/...; the page's files and "
                           "/livez, /readyz stay open)")
    trusted_hosts: Optional[list[str]] = Field(
        None, description="Host header names the service answers, against DNS rebinding (comma-separated in "
                          "the environment; '*.example.org' for subdomains, '*' for any).  Default: on a loopback "
                          "bind, loopback names and addresses only; otherwise 'localhost' and IP addresses "
                          "(which no rebinding produces), so a service reached by name needs its name here")
    auth_max_failures: int = Field(
        10, ge=1, description="failed authentications from one client address within auth_window_seconds "
                              "after which its requests are answered 429 until the window has passed")
    auth_window_seconds: float = Field(60.0, gt=0, description="window of auth_max_failures [s]")

    max_particles: int = Field(20_000, ge=2, description="cap on n_particles of a submitted run")
    max_realizations: int = Field(200, ge=1, description="cap on iso_realizations and shear_realizations")
    max_stage_steps: int = Field(
        20_000_000, ge=1,
        description="cap on the time steps of one stage of a realization: each strain test (duration / dt) "
                    "and the preparation (up to its max_time / dt), so a long duration or a tiny time step "
                    "cannot ask for years of computing")
    max_particle_steps: float = Field(
        1e12, gt=0,
        description="cap on the whole run: n_particles x sum over its tests and validation paths of "
                    "realizations x test steps")
    max_records: int = Field(10_000, ge=1, description="cap on n_records of each test and validation path")
    max_snapshot_particles: int = Field(
        400_000, ge=0,
        description="cap on the stored snapshots of a run: n_particles x the snapshots of its tests (about 360 "
                    "bytes each as JSON at 2.2 contacts per disk, about 640 bytes at the peak of the result write; "
                    "the default, 20 000 disks x 20 snapshots, is about 146 MB of snapshots, 260 MB at that peak: "
                    "free disk space is checked against each run's own estimate)")
    max_bootstrap: int = Field(
        2_000, ge=2, description="cap on fit.n_bootstrap (each resample refits the model on resampled curves)")
    max_run_seconds: Optional[float] = Field(
        None, gt=0, description="wall-clock limit of one run [s]; a run still going then fails with "
                                "TimeLimitExceeded (default: none)")
    max_queued_runs: int = Field(100, ge=1, description="queued runs beyond which POST /api/runs answers 429")
    keep_runs: Optional[int] = Field(
        None, ge=0, description="finished jobs kept (runs of their own, and studies, each with its point runs); "
                                "beyond, the oldest finished are deleted (default: all)")
    keep_bytes: Optional[int] = Field(
        None, ge=0, description="bytes of finished jobs' files kept on disk (a study with its point runs); "
                                "beyond, the oldest finished are deleted (default: no limit)")
    min_free_bytes: int = Field(
        100_000_000, ge=0, description="free disk space under the data directory that must remain after a new "
                                       "run's (or study's) estimated output; below, it is refused (507)")
    max_body_bytes: int = Field(65_536, ge=1024, description="largest accepted request body; beyond: 413")
    request_timeout_seconds: float = Field(
        10.0, gt=0, le=600, description="time a client has to send a request's head (from the connection or the "
                                        "previous response) and, apart, its body (from the head); a slower one "
                                        "is disconnected (head) or answered 408 (body) [s]")
    keep_alive_seconds: int = Field(5, ge=1, le=600, description="idle keep-alive connections are closed after "
                                                                 "this time [s]")
    max_connections: int = Field(
        200, ge=1, le=100_000, description="open connections (and requests in flight) beyond which the service "
                                           "answers 503 at once; keep it well below the open-file limit")

    max_parallel_runs: int = Field(1, ge=1, description="runs executing at the same time (one child process each)")
    workers_per_run: Optional[int] = Field(
        None, ge=0,
        description="local worker processes per run for its realizations (0: in the run's own process); "
                    "default: one per core")
    dask_address: Optional[str] = Field(
        None, description="address of an existing Dask scheduler that runs the realizations (tcp://host:8786)")

    lease_seconds: float = Field(
        30.0, gt=0, description="a running run whose lease is not renewed within this time is retried")
    tick_seconds: float = Field(0.2, gt=0, le=10, description="dispatcher poll interval (progress, leases, queue)")
    max_attempts: int = Field(3, ge=1, description="interrupted runs are retried up to this many attempts")
    cancel_grace_seconds: float = Field(
        5.0, ge=0, description="time a cancelled run has to stop by itself before its processes are killed")
    dispatch: bool = Field(True, description="start the dispatcher with the app (off: queue only, nothing runs)")

    @field_validator("trusted_hosts", mode="before")
    @classmethod
    def _split_hosts(cls, value):
        if isinstance(value, str):
            return [part.strip() for part in value.split(",") if part.strip()]
        return value

    @model_validator(mode="after")
    def _token_off_loopback(self):
        if self.token is not None:
            value = self.token.get_secret_value()
            problem = token_problem(value) if value else None
            if problem is not None:
                raise ValueError(f"{problem}; {TOKEN_RECIPE}")
        if not is_loopback(self.host) and not self.token_value:
            raise ValueError(
                f"host {self.host!r} is not a loopback address: set a write token "
                f"({ENV_PREFIX}TOKEN) or bind 127.0.0.1")
        if self.token_for_reads and not self.token_value:
            raise ValueError(f"{ENV_PREFIX}TOKEN_FOR_READS needs a token ({ENV_PREFIX}TOKEN)")
        return self

    @property
    def token_value(self) -> Optional[str]:
        """The token in clear, or None when unset or empty."""
        value = self.token.get_secret_value() if self.token is not None else ""
        return value or None

    @property
    def writes_need_token(self) -> bool:
        """Writes are authenticated whenever a token is configured (always, off loopback)."""
        return self.token_value is not None

    def host_trusted(self, host: str) -> bool:
        """Whether a request's Host header (without port) names this service."""
        host = host.strip().lower().rstrip(".")
        if self.trusted_hosts is None:
            if is_loopback(self.host):
                return is_loopback(host)
            return host == "localhost" or is_ip_literal(host)
        return any(h == "*" or h.lower() == host or (h.startswith("*.") and host.endswith(h[1:].lower()))
                   for h in self.trusted_hosts)

    @property
    def db_path(self) -> Path:
        return self.data_dir / "runs.sqlite3"

    @property
    def runs_dir(self) -> Path:
        return self.data_dir / "runs"

    @property
    def studies_dir(self) -> Path:
        return self.data_dir / "studies"

    @classmethod
    def from_env(cls, environ=None, **overrides) -> "Settings":
        """Settings from ``BIAXDEM_*`` variables, then ``overrides`` (None values ignored)."""
        environ = os.environ if environ is None else environ
        fields = {}
        for name in cls.model_fields:
            value = environ.get(ENV_PREFIX + name.upper())
            if value is not None and value != "":
                fields[name] = value
        fields.update({k: v for k, v in overrides.items() if v is not None})
        return cls.model_validate(fields)
