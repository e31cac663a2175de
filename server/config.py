"""The service's one configuration object, read from `SSTS_*` environment variables.

The embedded defaults need nothing set: a SQLite file and a storage folder under
`SSTS_DATA_DIR`. A deployment points `SSTS_DATABASE_URL` at PostgreSQL and
`SSTS_STORAGE_DIR` at shared storage.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal
from urllib.parse import urlsplit

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

MiB = 1024 * 1024
GiB = 1024 * MiB
DAY_S = 24 * 3600
# The Host values of a server on the loopback interface (IPv6 literals keep their brackets),
# and of Starlette's test client.
LOCAL_HOSTS = ("localhost", "127.0.0.1", "[::1]", "testserver")


def _default_database_url(data: dict[str, Any]) -> str:
    return f"sqlite:///{Path(data['data_dir']) / 'ssts.sqlite3'}"


def _default_storage_dir(data: dict[str, Any]) -> Path:
    return Path(data["data_dir"]) / "storage"


class Settings(BaseSettings):
    """Every setting of the server and the `ssts token|db|serve` commands.

    `database_url` and `storage_dir` default to places inside `data_dir`, so setting
    `SSTS_DATA_DIR` alone moves everything.
    """

    model_config = SettingsConfigDict(env_prefix="SSTS_", extra="ignore", frozen=True)

    data_dir: Path = Field(
        default=Path("./ssts-data"),
        description="Folder of the embedded database and the default storage folder.",
    )
    database_url: str = Field(
        default_factory=_default_database_url,
        description="SQLAlchemy URL: sqlite:///PATH (embedded) or postgresql+psycopg://USER@HOST:PORT/DB.",
    )
    storage_dir: Path = Field(
        default_factory=_default_storage_dir,
        description="Folder of the stored files (videos, joint logs, masks, checkpoints), by content hash.",
    )
    queue_url: str | None = Field(
        default=None,
        description=(
            "Job queue: unset for the embedded Huey SQLite queue in data_dir (huey.sqlite3), or "
            "redis://HOST:PORT/DB for workers on several machines."
        ),
    )
    queue_name: str = Field(
        default="ssts", min_length=1, max_length=100, description="Name of the Huey queue (a Redis key prefix)."
    )
    worker_in_process: bool = Field(
        default=True, description="`ssts serve` runs a job worker inside the API process (off: run `ssts worker`)."
    )
    workers: int = Field(default=1, ge=1, le=64, description="Jobs a worker runs at once (`ssts worker --workers`).")
    job_lease_s: float = Field(
        default=60.0, gt=0, description="A running job whose worker sent no heartbeat for this long is run again."
    )
    job_heartbeat_s: float = Field(default=5.0, gt=0, description="How often a worker heartbeats its running job.")
    job_progress_interval_s: float = Field(
        default=1.0, ge=0, description="Progress of a running job is written at most this often."
    )
    job_max_attempts: int = Field(
        default=3, ge=1, le=100, description="Runs of a job (its worker died, or an unexpected error) before it fails."
    )
    device: str = Field(default="auto", description="Torch device of training and segmentation: auto, cpu, cuda, mps.")
    calibration_workers: int = Field(
        default=2, ge=1, le=64, description="Processes a calibration job spreads its search over (one core each)."
    )
    max_upload_bytes: int = Field(default=4 * GiB, gt=0, description="Largest video upload accepted, in bytes.")
    max_joint_log_bytes: int = Field(
        default=256 * MiB, gt=0, description="Largest joint log upload accepted, in bytes (it is parsed in memory)."
    )
    max_corrections_bytes: int = Field(
        default=64 * MiB, gt=0,
        description=(
            "Largest corrections file accepted (PUT .../corrections): a labelling tool's export of a "
            "project's annotations (Label Studio's brush masks take tens of kB a frame)."
        ),
    )
    video_check: Literal["keyframes", "decode"] = Field(
        default="keyframes",
        description=(
            "How a video upload is checked: keyframes (every packet read, key frames decoded: fast) or "
            "decode (every frame decoded: also finds damage inside a group of pictures, at decoding speed)."
        ),
    )
    upload_chunk_bytes: int = Field(
        default=1 * MiB, gt=0, description="Uploads are written to storage in pieces of this size."
    )
    db_pool_size: int = Field(
        default=10, ge=1, le=1024,
        description=(
            "Database connections one process keeps open, and as many more again under load. A request holds "
            "one only while a thread runs its work (server/routing.py); beyond them a request waits for one."
        ),
    )
    db_pool_timeout_s: float = Field(
        default=30, gt=0, le=600,
        description="How long a request waits for a database connection before it is answered 503, database-busy.",
    )
    max_body_bytes: int = Field(
        default=4 * MiB, gt=0,
        description=(
            "Largest body of a route without a limit of its own (the JSON bodies: job params, whose frame "
            "selection may hold 100,000 parts, up to 2.5 MB as text); more is refused with 413 as it is read."
        ),
    )
    max_labelstudio_body_bytes: int = Field(
        default=128 * MiB, gt=0,
        description=(
            "Largest body of the Label Studio ML backend's routes: a /predict call holds every selected task with "
            "its annotations and predictions (tens of kB each for brush masks)."
        ),
    )
    body_idle_timeout_s: float = Field(
        default=60.0, gt=0, description="A request body that sends nothing for this long is refused with 408."
    )
    body_min_rate_bytes_s: int = Field(
        default=8 * 1024, ge=0,
        description="A request body slower than this on average over SSTS_BODY_RATE_WINDOW_S is refused with 408.",
    )
    body_rate_window_s: float = Field(
        default=60.0, gt=0, description="The window over which a request body's rate is measured, in seconds."
    )
    max_uploads_per_token: int = Field(
        default=2, ge=1, le=1024, description="Uploads one API token may stream at once; more is refused with 429."
    )
    auth_failures_max: int = Field(
        default=30, ge=1,
        description="Failed token checks (401) one client address may have in SSTS_AUTH_FAILURES_WINDOW_S; more: 429.",
    )
    auth_failures_window_s: float = Field(
        default=60.0, gt=0, description="The window of SSTS_AUTH_FAILURES_MAX, in seconds."
    )
    migrate_on_startup: bool = Field(
        default=True, description="Apply the database migrations (alembic upgrade head) when the server starts."
    )
    url_signing_key: SecretStr | None = Field(
        default=None,
        min_length=32,
        description=(
            "Secret of the signed frame and mask links (HMAC-SHA256), at least 32 characters. Unset: a random "
            "key made once in data_dir/url-signing.key. Every API process of a deployment must share one key."
        ),
    )
    signed_url_ttl_s: int = Field(
        default=7 * DAY_S,
        gt=0,
        le=366 * DAY_S,
        description="How long a signed link (in the labelstudio export, or POST .../link) stays valid, in seconds.",
    )

    labelstudio_max_tasks: int = Field(
        default=5000, ge=1, le=100_000,
        description=(
            "Tasks one Label Studio ML backend /predict call may hold (its answer streams, tens of kB a task); "
            "more is refused with 413."
        ),
    )
    public_url: str | None = Field(
        default=None,
        description=(
            "The address labellers' browsers and labelling tools use for this server (behind a proxy, with TLS, "
            "another host name), e.g. https://ssts.example.org/api. Every link written into an export or returned "
            "by .../link starts with it. Unset: links start with the address the request came to."
        ),
    )
    cors_origins: Annotated[list[str], NoDecode] = Field(
        default=["*"],
        description=(
            "Origins whose browser pages may read this server's answers (CORS), comma-separated: the labelling "
            "tools' addresses, e.g. https://label.example.org. `*` (the default) lets any page read them: no "
            "route uses cookies, so a page still needs a token or a signed link. Empty: no CORS headers."
        ),
    )
    forwarded_allow_ips: str = Field(
        default="127.0.0.1",
        description=(
            "Addresses of the reverse proxies whose X-Forwarded-Proto and X-Forwarded-For `ssts serve` trusts "
            "(uvicorn's --forwarded-allow-ips), comma-separated; `*` trusts any."
        ),
    )
    allowed_hosts: Annotated[list[str] | None, NoDecode] = Field(
        default=None,
        description=(
            "Host names requests may be addressed to (the Host header), comma-separated; `*.example.org` matches "
            "subdomains, `*` any host. Unset: any host when public_url is set (links never use the Host then), "
            "else the local names localhost, 127.0.0.1, [::1] and testserver (Starlette's test client)."
        ),
    )

    @field_validator("public_url")
    @classmethod
    def _absolute_url(cls, url: str | None) -> str | None:
        if not url:
            return None
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https") or not parts.netloc or parts.query or parts.fragment:
            raise ValueError(
                f"public_url must be an absolute http(s) URL without query or fragment, such as "
                f"https://ssts.example.org or http://10.0.0.5:8000/ssts; got {url!r}"
            )
        return url.rstrip("/")

    @property
    def trusted_hosts(self) -> list[str]:
        """The Host header values this server answers (`allowed_hosts`, or its default)."""
        if self.allowed_hosts is not None:
            return self.allowed_hosts
        return ["*"] if self.public_url else list(LOCAL_HOSTS)

    @field_validator("allowed_hosts", mode="before")
    @classmethod
    def _host_list(cls, value: Any) -> Any:
        if isinstance(value, str):
            return [item.strip() for item in value.split(",") if item.strip()] or None
        return value

    @field_validator("allowed_hosts")
    @classmethod
    def _host_patterns(cls, hosts: list[str] | None) -> list[str] | None:
        for host in hosts or ():
            if "*" in host[1:] or (host.startswith("*") and host != "*" and not host.startswith("*.")):
                raise ValueError(
                    f"allowed_hosts: {host!r} is not a host pattern; give host names or addresses such as "
                    "ssts.example.org or 10.0.0.5, *.example.org for its subdomains, or *"
                )
        return [host.lower() for host in hosts] if hosts else None

    @field_validator("cors_origins", mode="before")
    @classmethod
    def _origin_list(cls, value: Any) -> Any:
        if isinstance(value, str):
            return [item.strip() for item in value.split(",") if item.strip()]
        return value

    @field_validator("cors_origins")
    @classmethod
    def _origins(cls, origins: list[str]) -> list[str]:
        for origin in origins:
            parts = urlsplit(origin)
            if origin != "*" and (parts.scheme not in ("http", "https") or not parts.netloc or parts.path.strip("/")):
                raise ValueError(
                    f"cors_origins: {origin!r} is not an origin; give scheme://host[:port] such as "
                    "https://label.example.org (no path), or *"
                )
        return [origin.rstrip("/") for origin in origins]

    @model_validator(mode="after")
    def _heartbeat_within_lease(self) -> Settings:
        if self.job_heartbeat_s >= self.job_lease_s:
            raise ValueError(
                f"SSTS_JOB_HEARTBEAT_S ({self.job_heartbeat_s}) must be shorter than "
                f"SSTS_JOB_LEASE_S ({self.job_lease_s})"
            )
        return self

    @field_validator("queue_url")
    @classmethod
    def _known_queue(cls, url: str | None) -> str | None:
        if url is not None and not url.startswith(("redis://", "rediss://", "unix://")):
            raise ValueError(f"queue_url must be redis://HOST:PORT/DB (or unset for the embedded queue), got {url!r}")
        return url or None

    @field_validator("database_url")
    @classmethod
    def _known_driver(cls, url: str) -> str:
        if url.startswith("postgresql://") or url.startswith("postgres://"):
            # SQLAlchemy would pick psycopg2, which is not installed: name the driver we ship.
            return "postgresql+psycopg://" + url.split("://", 1)[1]
        return url
