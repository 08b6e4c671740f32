"""Ray for the commands that use it (``owmr sweep``, ``owmr compare --ray``): start or join.

Ray is the optional extra ``distributed`` (``pip install owmr-gym[distributed]``); only
these commands import it.
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["import_ray", "ray_session", "check_address"]

#: seconds to wait for a TCP connection to --address before calling it unreachable
CONNECT_TIMEOUT_S = 5.0


def import_ray() -> Any:
    """``import ray``, or a clear error naming the extra to install."""
    try:
        import ray
    except ImportError as exc:  # pragma: no cover - the test install has ray
        raise ValueError(
            "this command needs Ray: pip install 'owmr-gym[distributed]' (or -c constraints.txt "
            f"ray) ({exc})"
        ) from None
    return ray


def check_address(address: str) -> None:
    """ValueError unless ``address`` (``HOST:PORT``, ``ray://HOST:PORT`` or ``auto``) answers.

    ``auto`` is left to Ray (it finds a cluster started on this machine by ``ray start``)."""
    if address == "auto":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise ValueError(f"--address must be HOST:PORT, ray://HOST:PORT or auto, got {address!r}")
    try:
        with socket.create_connection((host, int(port)), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise ValueError(
            f"cannot reach a Ray cluster at {address!r} ({exc}); start one with "
            "`ray start --head` there, or drop --address for a local Ray"
        ) from None


@contextlib.contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """A local Ray started in-process (``num_cpus`` caps it), or the cluster at ``address``.

    Yields the ``ray`` module and shuts Ray down afterwards (a joined cluster keeps running).
    Inside a session already running in this process (``ray.init`` called before, e.g. by
    an outer ``ray_session``), that session is used as it is and left running.
    The local Ray's workers import this checkout's packages (PYTHONPATH); on a cluster
    every node needs owmr-gym installed (docs/distributed.md)."""
    if num_cpus is not None and (isinstance(num_cpus, bool) or int(num_cpus) < 1):
        raise ValueError(f"--num-cpus must be >= 1, got {num_cpus!r}")
    if address is not None:
        check_address(address)
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    os.environ.setdefault("RAY_DEDUP_LOGS", "0")
    kw: dict[str, Any] = {"log_to_driver": False, "configure_logging": False}
    if address is None:
        root = str(Path(__file__).resolve().parents[1])
        path = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH", "")) if p)
        kw.update(
            num_cpus=num_cpus,
            include_dashboard=False,
            runtime_env={"env_vars": {"PYTHONPATH": path}},
        )
    else:
        if num_cpus is not None:
            raise ValueError("--num-cpus caps a local Ray; with --address the cluster decides")
        kw["address"] = address
    try:
        ray.init(**kw)
    except (ConnectionError, RuntimeError) as exc:
        raise ValueError(f"cannot start or join Ray ({address or 'local'}): {exc}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _evaluate_one(
    src: Any,
    lam: float | None,
    task: str,
    seeds: int,
    scenario: str,
    env_kwargs: Any,
    env_id: str,
) -> tuple[Any, float]:
    """One :func:`agents.evaluate.evaluate` as ``compare`` runs it, the policy loaded here:
    ``src`` is a policy name or an agent's (model path, label name, allow_pickle)."""
    import time

    from .evaluate import evaluate
    from .policies import load_agent

    t0 = time.time()
    policy = src if isinstance(src, str) else load_agent(src[0], name=src[1], allow_pickle=src[2])
    res = evaluate(
        policy, task, seeds, 0, scenario, env_kwargs, lam=lam, record=True, env_id=env_id
    )
    return res, time.time() - t0


def evaluate_parallel(
    jobs: list[tuple[Any, float | None]],
    task: str,
    seeds: int,
    scenario: str,
    env_kwargs: dict[str, Any] | None,
    env_id: str,
    *,
    address: str | None = None,
    num_cpus: int | None = None,
) -> list[tuple[Any, float]]:
    """``compare``'s evaluations as Ray tasks, one per (policy source, lambda) on ``env_id``;
    returns (EvalResult, seconds) in the order of ``jobs``. Each task runs the same seeded
    episodes as the serial run, so the results are the same."""
    with ray_session(address, num_cpus) as ray:
        fn = ray.remote(num_cpus=1)(_evaluate_one)
        refs = [fn.remote(src, lam, task, seeds, scenario, env_kwargs, env_id) for src, lam in jobs]
        return ray.get(refs)
