"""Registers the env ids with Gymnasium (imported by ``owmr_gym/__init__.py``).

Lightweight on purpose: entry points are strings, so no env module (and no
matplotlib, Pillow or baselines) is imported until an env is made.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

MAX_EPISODE_STEPS = 1000  #: 20 s at the default control period dt = 0.02 s

#: v1 = v2 (the env defaults) with wrench mode's null-space command on the SVD basis of
#: Ker(Jbar^T) (2n - 3 coefficients, discontinuous in the state) instead of the projector
#: (2n entries, continuous). Nothing else differs.
V1_KWARGS = {"null_space": "svd"}
#: v0 = v1 integrated with 4 fixed RK4 steps per period (h = 5 ms) instead of the adaptive
#: DOP853 of owmr_gym.integrate (rtol 1e-7).
V0_KWARGS = {**V1_KWARGS, "integrator": "rk4", "substeps": 4}

_IDS = {
    "owmr_gym/Regulation-v2": ("RegulationEnv", "make_regulation_vec", {}),
    "owmr_gym/Tracking-v2": ("TrackingEnv", "make_tracking_vec", {}),
    "owmr_gym/Regulation-v1": ("RegulationEnv", "make_regulation_vec", V1_KWARGS),
    "owmr_gym/Tracking-v1": ("TrackingEnv", "make_tracking_vec", V1_KWARGS),
    "owmr_gym/Regulation-v0": ("RegulationEnv", "make_regulation_vec", V0_KWARGS),
    "owmr_gym/Tracking-v0": ("TrackingEnv", "make_tracking_vec", V0_KWARGS),
}
LATEST = {"regulation": "owmr_gym/Regulation-v2", "tracking": "owmr_gym/Tracking-v2"}

#: the field tasks (issue 14): the same tasks with the defaults of owmr_gym.envs.field
FIELD_IDS = {
    "regulation": "owmr_gym/RegulationField-v0",
    "tracking": "owmr_gym/TrackingField-v0",
}
_FIELD = {
    FIELD_IDS["regulation"]: ("RegulationFieldEnv", "make_regulation_field_vec"),
    FIELD_IDS["tracking"]: ("TrackingFieldEnv", "make_tracking_field_vec"),
}


def register_envs() -> None:
    """Register ``owmr_gym/Regulation-v2``, ``owmr_gym/Tracking-v2``, their v1 and v0, and
    the field tasks ``owmr_gym/RegulationField-v0``, ``owmr_gym/TrackingField-v0``
    (idempotent)."""
    for env_id, (cls, vec, kwargs) in _IDS.items():
        if env_id in registry:
            continue
        module = "regulation" if "Regulation" in env_id else "tracking"
        register(
            id=env_id,
            entry_point=f"owmr_gym.envs.{module}:{cls}",
            vector_entry_point=f"owmr_gym.envs.vector:{vec}",
            max_episode_steps=MAX_EPISODE_STEPS,
            kwargs=dict(kwargs),
        )
    for env_id, (cls, vec) in _FIELD.items():
        if env_id not in registry:
            register(
                id=env_id,
                entry_point=f"owmr_gym.envs.field:{cls}",
                vector_entry_point=f"owmr_gym.envs.field:{vec}",
                max_episode_steps=MAX_EPISODE_STEPS,
            )


register_envs()
