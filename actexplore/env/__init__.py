"""The exploration environment, registered with gymnasium as `ActExplore-v0`."""

from gymnasium.envs.registration import register, registry

from actexplore.env.env import ExplorationEnv

ENV_ID = "ActExplore-v0"
if ENV_ID not in registry:
    register(id=ENV_ID, entry_point="actexplore.env.env:ExplorationEnv", max_episode_steps=None)

__all__ = ["ENV_ID", "ExplorationEnv"]
