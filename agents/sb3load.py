"""Load a stable-baselines3 / sb3-contrib model (PPO, SAC, TQC, ARS: :data:`agents.algos.ALGOS`)
for evaluation without unpickling anything.

An SB3 ``model.zip`` holds JSON (``data``), PyTorch tensors (read by SB3 with
``torch.load(weights_only=True)``) and, inside ``data``, some fields serialized with
cloudpickle: the policy class, the observation and action spaces, the schedules,
buffer classes, TQC's automatic entropy target (a numpy float) and, when they name a
class, the policy keywords. ``PPO.load`` unpickles those, so a crafted file runs code.
SB3 does not deserialize a field given in ``custom_objects``; :func:`load_model`
therefore rebuilds every pickled field from the file's readable JSON (the spaces'
shape, bounds and dtype; the policy class's name, checked against the algorithm's own
MLP policy) or from the training config (policy keywords), and refuses a model with
any other pickled field unless ``allow_pickle=True`` (a file from a trusted source), in
which case SB3 loads it as usual. The replacements only serve prediction: schedules are
constants, buffers empty (a model loaded this way is for evaluation, not for further
training). TQC's quantile critics (``n_quantiles``, ``n_critics``) are plain JSON
policy keywords and tensors: nothing to rebuild.
"""

from __future__ import annotations

import json
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from .algos import ALGOS, algo_class, policy_class

__all__ = ["SAFE_POLICIES", "load_model", "safe_objects"]

#: the policy classes a model may use to load without unpickling, per algorithm
SAFE_POLICIES = {name: tuple(a.policy.split(":")) for name, a in ALGOS.items()}
_EMPTY = ("_last_obs", "_last_episode_starts", "_last_original_obs")
_BUFFERS = ("ep_info_buffer", "ep_success_buffer")
HINT = "pass --allow-pickle (allow_pickle=True) only for a model from a trusted source"


def _box(d: Any, key: str, path: Path) -> Any:
    """A gymnasium Box from the readable fields SB3 stores beside a pickled space."""
    from gymnasium import spaces

    def bad(why: str) -> ValueError:
        return ValueError(f"model {path}: cannot rebuild {key} without unpickling ({why}); {HINT}")

    if not isinstance(d, dict) or "gymnasium.spaces.box.Box" not in str(d.get(":type:")):
        raise bad(f"not a Box space: {d.get(':type:') if isinstance(d, dict) else d!r}")
    try:
        dtype = np.dtype(str(d["dtype"]))
        shape = tuple(int(n) for n in d["_shape"])
        bounds = []
        for side in ("low", "high"):
            text = str(d[side])
            if "..." in text:
                raise bad(f"{side} is abbreviated")
            vals = re.sub(r"[\[\]\n]", " ", text).split()
            bounds.append(np.array([float(v) for v in vals], dtype=dtype).reshape(shape))
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, ValueError) and str(exc).startswith("model "):
            raise
        raise bad(f"{type(exc).__name__}: {exc}") from None
    return spaces.Box(low=bounds[0], high=bounds[1], shape=shape, dtype=dtype)


def _policy_class(d: Any, algo: str, path: Path) -> type:
    module, name = SAFE_POLICIES[algo]
    init = str(d.get("__init__", "")) if isinstance(d, dict) else ""
    got_module = d.get("__module__") if isinstance(d, dict) else None
    if got_module != module or not init.startswith(f"<function {name}.__init__ "):
        found = re.match(r"<function (\w+)\.__init__", init)
        raise ValueError(
            f"model {path} uses policy {got_module}.{found.group(1) if found else '?'}, not "
            f"{ALGOS[algo].package}'s {module}.{name}: loading it would unpickle code; {HINT}"
        )
    return policy_class(algo)


def safe_objects(
    data: dict[str, Any], algo: str, path: Path, policy_kwargs: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The ``custom_objects`` that replace every pickled field of ``data`` (``ValueError``
    naming the field if one cannot be replaced)."""
    from stable_baselines3.common.buffers import ReplayBuffer, RolloutBuffer
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit

    off_policy = ALGOS[algo].off_policy
    out: dict[str, Any] = {}
    for key, item in data.items():
        if not (isinstance(item, dict) and ":serialized:" in item):
            continue
        if key == "policy_class":
            out[key] = _policy_class(item, algo, path)
        elif key in ("observation_space", "action_space"):
            out[key] = _box(item, key, path)
        elif key in _EMPTY:
            out[key] = None
        elif key in _BUFFERS:
            from collections import deque

            out[key] = deque(maxlen=100)
        elif key == "rollout_buffer_class" and not off_policy:
            out[key] = RolloutBuffer
        elif key == "replay_buffer_class" and off_policy:
            out[key] = ReplayBuffer
        elif key in ("learning_rate", "lr_schedule", "clip_range", "clip_range_vf"):
            out[key] = 0.0  # schedules (e.g. lin_<x>): constants, not used for prediction
        elif key == "delta_std_schedule":
            out[key] = 0.0  # ARS's exploration schedule: only training reads it
        elif key == "weights" and algo == "ars":
            out[key] = None  # ARS's search centre: PairedARS.set_parameters rebuilds it
        elif key == "action_noise":
            out[key] = None  # exploration noise: not used for deterministic prediction
        elif key == "train_freq" and off_policy:
            out[key] = TrainFreq(1, TrainFrequencyUnit.STEP)
        elif key == "target_entropy" and "numpy.float32" in str(item.get(":type:")):
            # TQC's "auto" target, -dim(A) as np.float32 (SAC stores a float: plain JSON);
            # only training reads it
            shape = _box(data.get("action_space"), "action_space", path).shape
            out[key] = np.float32(-np.prod(shape))
        elif key == "policy_kwargs" and policy_kwargs is not None:
            out[key] = dict(policy_kwargs)
        else:
            raise ValueError(
                f"model {path}: its field {key!r} is pickled and cannot be rebuilt from "
                f"readable data; loading it would run code; {HINT}"
            )
    return out


def load_model(
    path: str | Path,
    algo: str,
    *,
    allow_pickle: bool = False,
    policy_kwargs: dict[str, Any] | None = None,
) -> Any:
    """The ``algo`` model in ``path`` on the CPU, loaded without unpickling (see the
    module doc) unless ``allow_pickle``. policy_kwargs: the training keywords (from the
    run's config), needed when the file pickled them (e.g. an activation class)."""
    path = Path(path)
    cls = algo_class(algo)
    if allow_pickle:
        return cls.load(path, device="cpu")
    try:
        with zipfile.ZipFile(path) as z:
            data = json.loads(z.read("data").decode())
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as exc:
        raise ValueError(f"cannot read model file {path}: {exc}") from exc
    custom = safe_objects(data, algo, path, policy_kwargs)
    return cls.load(path, device="cpu", custom_objects=custom)
