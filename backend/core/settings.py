"""The one settings object, read from ``HULLSCAN_*`` environment variables and ``.env``."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, Field, SecretStr, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

Role = Literal["operator", "reviewer"]
"""What a user may do: operators run the cell and write; reviewers read."""

RESERVED_VIEWER_NAME = "hullscan-viewer"
"""The 3D page's own read-only identity; no configured user may take it."""

LOOPBACK_HOSTS = frozenset({"127.0.0.1", "::1", "localhost"})
"""Bind addresses only this host can reach."""


class UserEntry(BaseModel):
    """A configured user: a name recorded on what they do, a role and their token's digest.

    ``hullscan users add NAME --role ROLE`` prints a new token and this entry.
    """

    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_.@-]+$")
    role: Role
    token_sha256: str = Field(
        pattern=r"^[0-9a-f]{64}$", description="SHA-256 (hex) of the user's bearer token."
    )


class Settings(BaseSettings):
    """Runtime configuration of the service, worker and CLI.

    Every field can be set as ``HULLSCAN_<FIELD>`` (e.g. ``HULLSCAN_DATABASE_URL``).
    Paths left unset are derived from ``data_dir``.
    """

    model_config = SettingsConfigDict(env_prefix="HULLSCAN_", env_file=".env", extra="ignore")

    data_dir: Path = Field(Path("./data"), description="Root for the SQLite file and artifacts.")
    database_url: str | None = Field(
        None, description="SQLAlchemy URL; default sqlite:///<data_dir>/hullscan.db."
    )
    artifact_dir: Path | None = Field(
        None, description="Artifact store; default <data_dir>/artifacts."
    )
    max_upload_bytes: int = Field(512 * 1024 * 1024, gt=0, description="Largest artifact accepted.")
    max_json_body_bytes: int = Field(
        1024 * 1024,
        gt=0,
        description="Largest request body that is not a multipart upload (JSON) [bytes]; "
        "larger ones are a 413 before they are parsed.",
    )

    cell: Literal["sim", "ur"] = Field(
        "sim",
        description="The cell the jobs drive: sim, the MuJoCo-simulated UR10e cell; ur, a real "
        "UR10e cell (its provider is not in this build yet: the service refuses to start).",
    )
    job_backend: Literal["inline", "dramatiq"] = Field(
        "inline",
        description="inline: worker processes inside `hullscan run`; dramatiq: Redis queue.",
    )
    broker_url: str = Field(
        "redis://127.0.0.1:6379/0", description="Redis URL for queue and events."
    )
    job_queue: str = Field(
        "hullscan",
        min_length=1,
        max_length=64,
        description="Dramatiq queue name; separate names let deployments share one Redis.",
    )
    job_workers: int = Field(2, ge=1, le=64, description="Inline worker processes.")
    api_threads: int = Field(
        4,
        ge=1,
        le=256,
        description="Threads that run the API's blocking routes at once (the others queue); "
        "few keep the event loop, and /healthz with it, responsive under load (bench/api.py).",
    )
    job_timeout_s: float = Field(3600.0, gt=0, description="Default wall-clock limit of a job.")
    job_max_attempts: int = Field(
        2, ge=1, description="Attempts before a job whose worker died fails."
    )
    heartbeat_interval_s: float = Field(2.0, gt=0, description="How often a running job beats.")
    heartbeat_timeout_s: float = Field(15.0, gt=0, description="Silence after which a job is dead.")

    api_host: str = "127.0.0.1"
    api_port: int = Field(8000, ge=1, le=65535)
    viewer_host: str = "127.0.0.1"
    viewer_port: int = Field(8080, ge=1, le=65535)
    users: list[UserEntry] = Field(
        default_factory=list,
        description="Users with their role and token digest; with none (and no auth_tokens) "
        "every request is allowed, which `hullscan run` accepts only on a loopback address.",
    )
    auth_tokens: list[SecretStr] = Field(
        default_factory=list,
        description="Shorthand: plain bearer tokens of operators named token-1, token-2, ...",
    )
    session_secret: SecretStr | None = Field(
        None,
        description="Key that signs login sessions; a random one per process when unset "
        "(sessions then end when the service restarts).",
    )
    session_max_age_s: int = Field(
        12 * 3600, gt=0, description="How long a login session lasts [s]."
    )
    cookie_secure: bool = Field(
        False, description="Send the session cookie only over HTTPS (set behind TLS)."
    )
    allowed_origins: list[str] = Field(
        default_factory=list,
        description="Browser origins, besides the service's own, whose cookie-carrying "
        "writes and viewer connections are accepted (e.g. https://hullscan.example).",
    )
    require_services: bool = Field(
        False, description="Tests: fail instead of skip when PostgreSQL/Redis/Chromium are missing."
    )

    @model_validator(mode="after")
    def _check_users(self) -> Settings:
        names = [u.name for u in self.users]
        if len(set(names)) != len(names):
            raise ValueError("users: every name must be unique")
        for name in names:
            if name == RESERVED_VIEWER_NAME or name.startswith("token-"):
                raise ValueError(f"users: the name {name!r} is reserved")
        return self

    @model_validator(mode="after")
    def _derive_paths(self) -> Settings:
        if self.database_url is None:
            self.database_url = f"sqlite:///{(self.data_dir / 'hullscan.db').as_posix()}"
        if self.artifact_dir is None:
            self.artifact_dir = self.data_dir / "artifacts"
        return self

    @property
    def auth_enabled(self) -> bool:
        """Whether requests need a credential (some user or token is configured)."""
        return bool(self.users or self.auth_tokens)

    @property
    def resolved_database_url(self) -> str:
        assert self.database_url is not None
        return self.database_url

    @property
    def resolved_artifact_dir(self) -> Path:
        assert self.artifact_dir is not None
        return self.artifact_dir


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """Settings from the environment, read once per process."""
    return Settings()
