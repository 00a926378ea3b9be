"""The actexplore dashboard: FastAPI REST, worker pool, live viser view, SQLite store."""
