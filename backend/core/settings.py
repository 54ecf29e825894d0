"""The one settings object, read from ``HULLSCAN_*`` environment variables and ``.env``."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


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
    auth_tokens: list[str] = Field(
        default_factory=list,
        description="Bearer tokens accepted for writes; empty list = writes are open.",
    )
    require_services: bool = Field(
        False, description="Tests: fail instead of skip when PostgreSQL/Redis/Chromium are missing."
    )

    @model_validator(mode="after")
    def _derive_paths(self) -> Settings:
        if self.database_url is None:
            self.database_url = f"sqlite:///{(self.data_dir / 'hullscan.db').as_posix()}"
        if self.artifact_dir is None:
            self.artifact_dir = self.data_dir / "artifacts"
        return self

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
