"""The Gymnasium ids of the hover environments (registered on ``import mjhover``).

Ids: ``mjhover/DroneflyHover-v0`` and ``mjhover/HawkmothHover-v0`` (6 DoF), and
``mjhover/DroneflyHoverPlanar-v0`` and ``mjhover/HawkmothHoverPlanar-v0`` (sagittal plane).
``gymnasium.make("mjhover:mjhover/HawkmothHover-v0")`` works without importing mjhover first.
See :class:`mjhover.hover_env.HoverEnv` for the documentation. Each id also has a native vector
environment, :class:`mjhover.vector_env.HoverVectorEnv`: ``gymnasium.make_vec(id, num_envs=N,
vectorization_mode="vector_entry_point")``. Registering builds no model.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

IDS = {
    "mjhover/DroneflyHover-v0": {"insect": "dronefly", "body": "free"},
    "mjhover/HawkmothHover-v0": {"insect": "hawkmoth", "body": "free"},
    "mjhover/DroneflyHoverPlanar-v0": {"insect": "dronefly", "body": "planar"},
    "mjhover/HawkmothHoverPlanar-v0": {"insect": "hawkmoth", "body": "planar"},
}
MAX_EPISODE_WINGBEATS = 500

for env_id, kwargs in IDS.items():
    if env_id not in registry:
        register(id=env_id, entry_point="mjhover.hover_env:HoverEnv",
                 vector_entry_point="mjhover.vector_env:HoverVectorEnv", kwargs=kwargs,
                 max_episode_steps=MAX_EPISODE_WINGBEATS)
