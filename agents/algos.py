"""The reinforcement-learning algorithms of the agent tooling: one table, :data:`ALGOS`.

Every place that lists algorithms derives from it: ``owmr train --algo`` and ``owmr
sweep --algo`` choices, the sweep grid's check, the training loop (the class to build,
whether a checkpoint carries a replay buffer), the default evaluation period (one PPO
rollout), the model-file reader (which algorithm a ``model.zip`` holds), the safe loader
(the policy class a model may use to load without unpickling) and the pretrained-agent
names of ``owmr evaluate --policy`` (:data:`agents.policies.AGENT_NAMES`).

Nothing here imports stable-baselines3 or sb3-contrib: :func:`algo_class` imports an
algorithm's package when that algorithm is used, and names the ``rl`` extra if the
package is missing (:class:`MissingAlgorithm`).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

__all__ = [
    "Algo",
    "ALGOS",
    "NAMES",
    "MissingAlgorithm",
    "algo",
    "algo_class",
    "policy_class",
    "identify",
]


@dataclass(frozen=True)
class Algo:
    """One algorithm.

    cls / policy: ``"module:Name"`` of the algorithm class and of the MLP policy class a
    model of it may load with without unpickling (:mod:`agents.sb3load`); off_policy: a
    replay buffer (checkpointed as ``.npz``), one env step per learning step, no
    rollouts; package: the pip distribution that provides it (in the ``rl`` extra);
    policy_module / marks: how a model file's readable data tells this algorithm
    (the policy class's module starts with ``policy_module``, if given, and the data
    has every key of ``marks``); search: a population search (ARS), no rollouts of
    ``n_steps``: an update per iteration of one episode on each of the ``n_envs``.
    """

    name: str
    label: str
    cls: str
    policy: str
    off_policy: bool
    package: str
    policy_module: str | None = None
    marks: tuple[str, ...] = ()
    search: bool = False


#: name -> algorithm; the order is the CLI's
ALGOS: dict[str, Algo] = {
    a.name: a
    for a in (
        Algo(
            "ppo",
            "PPO",
            "stable_baselines3:PPO",
            "stable_baselines3.common.policies:ActorCriticPolicy",
            off_policy=False,
            package="stable-baselines3",
            marks=("clip_range", "n_epochs"),  # PPO's own (A2C shares its policy module)
        ),
        Algo(
            "sac",
            "SAC",
            "stable_baselines3:SAC",
            "stable_baselines3.sac.policies:SACPolicy",
            off_policy=True,
            package="stable-baselines3",
            policy_module="stable_baselines3.sac",
        ),
        Algo(
            "tqc",
            "TQC",
            "sb3_contrib:TQC",
            "sb3_contrib.tqc.policies:TQCPolicy",
            off_policy=True,
            package="sb3-contrib",
            marks=("top_quantiles_to_drop_per_net",),  # TQC's own
        ),
        Algo(
            "ars",
            "ARS",
            "agents.ars:PairedARS",  # sb3-contrib's ARS on paired episodes
            "sb3_contrib.ars.policies:ARSLinearPolicy",
            off_policy=False,
            package="sb3-contrib",
            policy_module="sb3_contrib.ars",
            marks=("n_delta",),
            search=True,
        ),
    )
}
NAMES: tuple[str, ...] = tuple(ALGOS)


class MissingAlgorithm(ImportError, ValueError):
    """The package of an algorithm is not installed. An ``ImportError`` and a
    ``ValueError`` (the ``owmr`` CLI prints the latter as a one-line error)."""


def algo(name: object) -> Algo:
    """The table entry of ``name``; ``ValueError`` listing the allowed names otherwise."""
    if not isinstance(name, str) or name not in ALGOS:
        raise ValueError(f"unknown algo {name!r}; allowed: {', '.join(NAMES)}")
    return ALGOS[name]


def _import(path: str, a: Algo) -> type:
    module, _, attr = path.partition(":")
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as exc:
        tops = {module.split(".", 1)[0], a.package.replace("-", "_")}
        if exc.name is None or exc.name.split(".", 1)[0] not in tops:
            raise  # something the package itself imports is missing: keep SB3's own error
        raise MissingAlgorithm(
            f"{a.label} needs the {a.package} package, which is not installed; install the "
            f'rl extra: pip install -c constraints.txt "owmr-gym[rl]" (or pip install {a.package})',
            name=exc.name,
        ) from exc
    return getattr(mod, attr)


def algo_class(name: str) -> type:
    """The algorithm class of ``name`` (e.g. ``sb3_contrib.TQC``), imported now;
    :class:`MissingAlgorithm` naming the ``rl`` extra if its package is missing."""
    a = algo(name)
    return _import(a.cls, a)


def policy_class(name: str) -> type:
    """The MLP policy class of ``name`` that the safe loader accepts."""
    a = algo(name)
    return _import(a.policy, a)


def identify(data: dict, policy_module: str) -> str | None:
    """The algorithm of a model file from its readable ``data`` and its policy class's
    module, or None if it is none of :data:`ALGOS`."""
    for a in ALGOS.values():
        if a.policy_module is not None and not policy_module.startswith(a.policy_module):
            continue
        if a.policy_module is None and not a.marks:
            continue
        if all(k in data for k in a.marks):
            return a.name
    return None
