"""Server settings, read once at start."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Settings:
    """Where data lives and how much the server may run at once.

    upload_limit: largest accepted mesh upload, bytes. max_workers: concurrent worker processes.
    """

    data_dir: Path = field(default_factory=lambda: Path(os.environ.get("ACTEXPLORE_DATA", "data")))
    objects_dir: Path | None = None
    max_workers: int = field(default_factory=lambda: os.cpu_count() or 1)
    host: str = "127.0.0.1"
    port: int = 8000
    viewer_host: str = "127.0.0.1"
    viewer_port: int = 8080
    viewer: bool = True
    upload_limit: int = 20 * 1024 * 1024
    max_queue: int = 64
    demo: bool = False  # start one session at start-up: best policy on banana (sphere without YCB)

    def __post_init__(self) -> None:
        self.data_dir = Path(self.data_dir).resolve()
        if self.objects_dir is not None:
            self.objects_dir = Path(self.objects_dir).resolve()

    @property
    def uploads_dir(self) -> Path:
        """User meshes uploaded through POST /api/objects."""
        return self.data_dir / "objects"
