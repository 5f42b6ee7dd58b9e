"""The Gymnasium ids of the hover environments (registered on ``import mjhover``).

Ids: ``mjhover/DroneflyHover-v0`` and ``mjhover/HawkmothHover-v0`` (6 DoF), and
``mjhover/DroneflyHoverPlanar-v0`` and ``mjhover/HawkmothHoverPlanar-v0`` (sagittal plane).
``gymnasium.make("mjhover:mjhover/HawkmothHover-v0")`` works without importing mjhover first.
See :class:`mjhover.rl.hover_env.HoverEnv` for the documentation. Each id also has a native vector
environment, :class:`mjhover.rl.vector_env.HoverVectorEnv`: ``gymnasium.make_vec(id, num_envs=N,
vectorization_mode="vector_entry_point")``. Registering builds no model.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from mjhover.core.errors import ParameterError

IDS = {
    "mjhover/DroneflyHover-v0": {"insect": "dronefly", "body": "free"},
    "mjhover/HawkmothHover-v0": {"insect": "hawkmoth", "body": "free"},
    "mjhover/DroneflyHoverPlanar-v0": {"insect": "dronefly", "body": "planar"},
    "mjhover/HawkmothHoverPlanar-v0": {"insect": "hawkmoth", "body": "planar"},
}
MAX_EPISODE_WINGBEATS = 500

for env_id, kwargs in IDS.items():
    if env_id not in registry:
        register(id=env_id, entry_point="mjhover.rl.hover_env:HoverEnv",
                 vector_entry_point="mjhover.rl.vector_env:HoverVectorEnv", kwargs=kwargs,
                 max_episode_steps=MAX_EPISODE_WINGBEATS)


def env_id(insect: str, body: str = "free") -> str:
    """The registered id of a built-in insect and body; ParameterError naming ``insect`` (or
    ``body``) with the choices if there is none."""
    # imported here: importing mjhover (which registers the ids) loads no dm_control
    from mjhover.insect.model import check_body

    body = check_body(body)
    ids = {(kw["insect"], kw["body"]): i for i, kw in IDS.items()}
    if (insect, body) not in ids:
        names = sorted({insect for insect, _ in ids})
        raise ParameterError(f"insect: {insect!r} has no environment; one of {', '.join(names)}")
    return ids[(insect, body)]
