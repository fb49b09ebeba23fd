"""The server's settings, read once from the environment (``JUMBO_*``) or a ``.env`` file.

Tests and ``jumbo up`` build a :class:`Settings` and hand it to ``create_app``; nothing reads the
environment at import time.
"""

from __future__ import annotations

import secrets
from pathlib import Path

from pydantic import Field, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from controller.sequencing import SequenceMethod


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="JUMBO_", env_file=".env", extra="ignore")

    data_dir: Path = Path("var/data")
    database_url: str = ""
    """SQLAlchemy URL; default ``sqlite:///<data_dir>/jumbo.db``. PostgreSQL:
    ``postgresql+psycopg://user:pass@host/db``."""
    host: str = "127.0.0.1"
    port: int = 8000
    zenoh_mode: str = "peer"
    zenoh_connect: tuple[str, ...] = ()
    zenoh_listen: tuple[str, ...] = ()
    zenoh_user: str | None = None
    zenoh_password: str | None = None
    """The server's Zenoh credentials, when the rigs (or the router) require them."""
    zenoh_credentials_file: Path | None = None
    """Or a file with one ``user:password`` line (``jumbo secrets``); it wins over the two above."""
    zenoh_tls_ca: Path | None = None
    """For ``tls/`` endpoints: the authority the router's certificate is signed by."""
    rig_ids: tuple[str, ...] = ("r1",)
    dev_mode: bool = False
    """Development: a random secret per start and cookies without ``Secure``. Never on a site."""
    secret_key: str = ""
    session_ttl_s: int = Field(default=8 * 3600, gt=60)
    """A shift; a session idle for longer is logged out."""
    secure_cookies: bool = True
    viewer: bool = True
    """Serve the live 3D view (viser on 127.0.0.1, proxied behind the login)."""
    sim_as_drilled: dict[str, Path] = Field(default_factory=dict)
    """rig id → the simulated scanner's as-drilled survey (``jumbo up`` sets it); when a round
    on that rig finishes, the server imports the file as the round's as-drilled survey."""
    sim_face_scan: dict[str, Path] = Field(default_factory=dict)
    """rig id → the simulated scanner's face scan (``jumbo up`` sets it): a round started on
    that rig gives each hole the scanned rock on its axis (``controller/facescan.py``)."""
    face_plan: Path | None = None
    """The plan whose collars the simulator built its rock from (``jumbo up``), for the 3D view."""
    supervision_period_s: float = 0.1
    trusted_proxies: tuple[str, ...] = ()
    """Addresses of the reverse proxies in front of this server whose ``X-Forwarded-For`` is
    believed (login throttling counts per client address). None by default: the header is
    ignored, from loopback too."""
    command_key_file: Path | None = None
    """The key start, resume and reset are signed with for the rigs' controllers
    (:mod:`controller.approval`; ``jumbo up`` makes ``<data>/command.key``). Without one the
    commands go unsigned, and only a controller without a key takes them."""
    api_docs: bool = False
    """Serve ``/docs`` and ``/redoc`` (their pages load scripts from a CDN, which a rig's
    network rarely reaches); the OpenAPI document ``/openapi.json`` is always served."""

    sequence: SequenceMethod = "optimal"
    """The drilling order a start sends the rig: the least boom move time under
    ``precedence`` (``controller/sequencing.py``), or the plan's own (``plan``: a site that keeps
    its drawn order, or a rig run ``jumbo controller --paper-faithful`` for a baseline)."""
    precedence: str = ""
    """Hole types by rank, as ``jumbo round --precedence`` takes them; empty: the default
    ``cut,relief;stoping,undefined;contour,lifter``."""

    @field_validator("precedence")
    @classmethod
    def _ranks(cls, v: str) -> str:
        from controller.sequencing import parse_ranks

        if v:
            parse_ranks(v)  # a bad one stops the start, naming the type (ValueError)
        return v

    def ranks(self) -> dict[str, int]:
        """The ``precedence`` ranks (the default when empty)."""
        from controller.sequencing import DEFAULT_RANKS, parse_ranks

        return parse_ranks(self.precedence) if self.precedence else dict(DEFAULT_RANKS)

    @model_validator(mode="after")
    def _secret(self) -> Settings:
        if not self.secret_key:
            if not self.dev_mode:
                raise ValueError(
                    "JUMBO_SECRET_KEY is not set: give a long random secret, or JUMBO_DEV_MODE=1 for development"
                )
            self.secret_key = secrets.token_urlsafe(32)
        if self.dev_mode:
            self.secure_cookies = False
        if not self.database_url:
            self.database_url = f"sqlite:///{(self.data_dir / 'jumbo.db').resolve()}"
        return self
