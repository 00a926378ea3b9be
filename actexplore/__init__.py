"""actexplore: active tactile exploration of unknown objects (AcTExplore, ICRA 2024)."""

__version__ = "0.1.0"
