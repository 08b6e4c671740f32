"""Loading a saved agent: :func:`load_agent` (re-exported by :mod:`agents.policies`).

Its companion data is read without unpickling anything: the JSON ``data`` of a
stable-baselines3 model file, the algorithm it holds, the training metadata of an
rl_zoo3 run, the training's policy keywords and whether it normalised observations.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

from .algos import ALGOS, NAMES, algo_class, identify
from .manifest import is_shipped, verify_shipped
from .runs import CONFIG_FILE, model_files
from .vecnorm import load_stats

__all__ = ["ALGORITHMS", "zoo_config", "zip_data", "policy_kwargs", "zip_algo", "algo_of",
           "normalization", "check_frame_stack", "frame_stack_of", "load_agent"]  # fmt: skip

#: the algorithms an agent file may hold (the table :data:`agents.algos.ALGOS`)
ALGORITHMS = NAMES


def check_frame_stack(v: Any, key: str = "frame_stack") -> int:
    """``v`` as rl_zoo3's ``frame_stack``: an int >= 1 (the last K observations side by side;
    1: none); ``ValueError`` naming ``key`` and what is allowed otherwise."""
    import numpy as np

    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
        raise ValueError(
            f"{key} must be an integer >= 1 (the number of observations stacked; 1: no "
            f"stacking), got {type(v).__name__} {v!r}"
        )
    return int(v)


def frame_stack_of(config: dict) -> int:
    """The observation stacking a model was trained with, from its config: the run's
    ``frame_stack`` (every config this version writes), else its hyperparameter entry's
    (the zoo key), else 1 (runs of earlier versions, bare models: no stacking)."""
    if config.get("frame_stack") is not None:
        return check_frame_stack(config["frame_stack"], "frame_stack (config)")
    hp = config.get("hyperparams")
    if isinstance(hp, dict) and hp.get("frame_stack") is not None:
        return check_frame_stack(hp["frame_stack"], "frame_stack (hyperparams)")
    return 1


def zoo_config(model: Path) -> dict | None:
    """Training metadata of an rl_zoo3 run (``<run>/<env>/config.yml`` and ``args.yml``)."""
    import yaml

    d = model.parent
    cands = sorted(d.glob("*/config.yml"))
    if not cands:
        return None

    class _Loader(yaml.SafeLoader):
        pass

    def _odict(loader: yaml.SafeLoader, node: yaml.Node) -> dict:
        seq = loader.construct_sequence(node.value[0] if node.value else node, deep=True)
        return {k: v for k, v in seq}

    _Loader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", _odict)
    try:
        hp = yaml.load(cands[0].read_text(), Loader=_Loader) or {}
        args_file = cands[0].parent / "args.yml"
        args = yaml.load(args_file.read_text(), Loader=_Loader) if args_file.is_file() else {}
    except (yaml.YAMLError, OSError, ValueError, TypeError) as exc:
        raise ValueError(f"corrupt rl_zoo3 config {cands[0]}: {exc}") from exc
    args = args or {}
    n_stack = hp.get("frame_stack") or 1  # the zoo: absent (or 0) stacks nothing
    return {
        "source": "rl_zoo3",
        "frame_stack": check_frame_stack(n_stack, f"frame_stack of {cands[0]}"),
        "env_id": args.get("env"),
        "algo": args.get("algo"),
        "seed": args.get("seed"),
        "env_kwargs": args.get("env_kwargs") or hp.get("env_kwargs") or {},
        "hyperparams": {"normalize": hp.get("normalize", False)},
    }


def zip_data(model_path: Path) -> dict:
    """The JSON ``data`` of an SB3 model file (read as text: nothing unpickled)."""
    try:
        with zipfile.ZipFile(model_path) as z:
            data = json.loads(z.read("data").decode())
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:
        raise ValueError(
            f"cannot read model file {model_path}: not a stable-baselines3 model ({exc})"
        ) from exc
    if not isinstance(data, dict):
        raise ValueError(f"cannot read model file {model_path}: not a stable-baselines3 model")
    return data


def policy_kwargs(config: dict) -> dict | None:
    """The training's policy keywords from a config (the zoo string parsed), or None."""
    pk = (config.get("hyperparams") or {}).get("policy_kwargs")
    if isinstance(pk, str):
        from .kwargs import parse_kwargs

        pk = parse_kwargs(pk, "policy_kwargs")
    return pk if isinstance(pk, dict) else None


def zip_algo(model_path: Path) -> str:
    """The algorithm of an SB3 model file, read from its JSON ``data`` (nothing unpickled)."""
    data = zip_data(model_path)
    pc = data.get("policy_class", {})
    module = str(pc.get("__module__", "")) if isinstance(pc, dict) else ""
    algo = identify(data, module)
    if algo is not None:
        return algo
    labels = [a.label for a in ALGOS.values()]
    raise ValueError(
        f"{model_path} is not a {', '.join(labels[:-1])} or {labels[-1]} model (policy from "
        f"{module or 'unknown module'}); supported algorithms: {', '.join(ALGORITHMS)}"
    )


def algo_of(model_path: Path, config: dict, cfg_path: Path | None = None) -> str:
    """The model file's algorithm; ``ValueError`` if its config names another one."""
    algo = zip_algo(model_path)
    said = str(config.get("algo") or "").lower()
    if said and said != algo:
        raise ValueError(
            f"{cfg_path or 'the config'} is for {said.upper()} but {model_path} is a "
            f"{algo.upper()} model: they belong to different runs"
        )
    return algo


def normalization(config: dict) -> bool | None:
    """Whether the run behind ``config`` normalised observations (None if it does not say)."""
    norm = config.get("normalize")
    if norm is None:  # runs of earlier versions and rl_zoo3: the hyperparameter entry
        hp = config.get("hyperparams")
        if not isinstance(hp, dict) or "normalize" not in hp:
            return None
        norm = hp["normalize"]
        if isinstance(norm, str):
            from .kwargs import parse_kwargs

            norm = parse_kwargs(norm, "normalize")
    if isinstance(norm, dict):
        return bool(norm.get("norm_obs", True))
    return bool(norm)


def load_agent(
    path: str | Path,
    name: str | None = None,
    vecnormalize: str | Path | None = None,
    config_file: str | Path | None = None,
    *,
    allow_pickle: bool = False,
) -> Any:
    """Load a saved agent (directory or .zip) with its own VecNormalize stats and config.

    The statistics and config are the ones saved with the model
    (:func:`agents.runs.model_files`: a checkpoint's own, never the run's final ones)
    unless given explicitly. A model whose config says it was trained with
    normalised observations but whose statistics are missing is refused.
    A ``model.zip`` is a pickle-bearing format (stable-baselines3 unpickles some of
    its fields): without ``allow_pickle`` those fields are rebuilt from the file's
    readable data instead (:mod:`agents.sb3load`; models with custom policy classes
    or spaces are refused), and legacy ``vecnormalize*.pkl`` statistics are refused.
    ``allow_pickle`` lets SB3 unpickle both: trusted files only. Shipped agents
    (inside ``agents/pretrained``) are checked against the SHA-256 sums of its
    ``MANIFEST.json`` first.

    Raises ``FileNotFoundError`` for a missing path and ``ValueError`` for a file
    that is not a loadable stable-baselines3 model, a corrupt or missing companion
    file, or a checksum mismatch.
    """
    path = Path(path)
    model_path, vn_path, cfg_path = model_files(path)
    if vecnormalize is not None:
        vn_path = Path(vecnormalize)
        if not vn_path.is_file():
            raise FileNotFoundError(f"no such VecNormalize file: {vn_path}")
    if config_file is not None:
        cfg_path = Path(config_file)
        if not cfg_path.is_file():
            raise FileNotFoundError(f"no such config file: {cfg_path}")
    if is_shipped(model_path):
        verify_shipped([f for f in (model_path, vn_path, cfg_path) if f is not None])
    if model_path.parent.name == "checkpoints" and cfg_path is None:
        raise ValueError(
            f"checkpoint {model_path} has no config (neither its own nor the run's "
            f"{CONFIG_FILE}): cannot tell which env interface it was trained with; pass "
            "config_file= explicitly"
        )
    config: dict = {}
    if cfg_path is not None:
        try:
            config = json.loads(cfg_path.read_text())
        except (ValueError, OSError) as exc:
            raise ValueError(f"corrupt agent config {cfg_path}: {exc}") from exc
        if not isinstance(config, dict):
            raise ValueError(f"corrupt agent config {cfg_path}: not a JSON object")
    if cfg_path is None:
        config = zoo_config(model_path) or {}
    algo = algo_of(model_path, config, cfg_path)
    n_stack = frame_stack_of(config)  # a corrupt value: ValueError before loading anything
    if vn_path is None and normalization(config):
        raise ValueError(
            f"{model_path} was trained with normalised observations ({cfg_path or 'config'}) "
            "but its own VecNormalize statistics are missing: refusing to score it without "
            "them"
        )
    vecnorm = load_stats(vn_path, allow_pickle=allow_pickle) if vn_path is not None else None
    from ._torch import setup_torch

    setup_torch()
    cls = algo_class(algo)  # MissingAlgorithm (naming the rl extra) if its package is absent
    custom = None
    if not allow_pickle:  # rebuild every pickled field from readable data (agents.sb3load)
        from .sb3load import safe_objects

        custom = safe_objects(zip_data(model_path), algo, model_path, policy_kwargs(config))
    try:
        model = cls.load(model_path, device="cpu", custom_objects=custom)
    except Exception as exc:  # SB3 raises many types for a bad file; report it in one line
        raise ValueError(
            f"cannot load {ALGOS[algo].label} model {model_path}: {type(exc).__name__}: {exc}"
        ) from exc
    config.setdefault("algo", algo)
    config["frame_stack"] = n_stack  # the stacking it was trained with: evaluated with it
    from .policies import AgentPolicy  # here: agents.policies imports this module

    return AgentPolicy(model, vecnorm, config, name=name or str(path))
