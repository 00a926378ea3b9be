"""actexplore: active tactile exploration of unknown objects (AcTExplore, ICRA 2024)."""

__version__ = "0.1.0"

from actexplore.env import ENV_ID, ExplorationEnv  # noqa: E402  registers ActExplore-v0

__all__ = ["ENV_ID", "ExplorationEnv", "__version__"]
