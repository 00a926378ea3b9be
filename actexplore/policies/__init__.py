"""Policies by name: `random`, and the ones later added to POLICY_FACTORIES."""

from __future__ import annotations

from typing import Callable

from actexplore.policies.base import Policy, RandomPolicy

POLICY_FACTORIES: dict[str, Callable[[int | None], Policy]] = {"random": RandomPolicy}


class PolicyError(ValueError):
    """A policy name or model file that cannot be used."""


def load_policy(spec: str, seed: int | None = None) -> Policy:
    """A policy from its name (`random`, ...), seeded where it draws random numbers."""
    if spec in POLICY_FACTORIES:
        return POLICY_FACTORIES[spec](seed)
    raise PolicyError(f"unknown policy {spec!r}; policies are {', '.join(POLICY_FACTORIES)}")


__all__ = ["Policy", "PolicyError", "RandomPolicy", "load_policy"]
