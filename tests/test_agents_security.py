"""Files that run code: zoo kwargs parsed without eval, JSON statistics, pickles only on
request, shipped agents checked against their SHA-256 sums."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import subprocess
import sys

import numpy as np
import pytest

from agents import manifest
from agents.cli import main
from agents.kwargs import ACTIVATIONS, parse_kwargs
from agents.policies import PRETRAINED_DIR, load_agent
from agents.vecnorm import NormStats, load_stats, save_stats

ESCAPE = "nn.__builtins__['__import__']('os')"


class _RunsCode:
    """Unpickling this creates a file: the proof that a pickle was loaded."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


# ----------------------------------------------------------------------------- zoo kwargs
def test_zoo_strings_parse_to_their_values():
    import torch.nn as nn

    got = parse_kwargs(
        "dict(log_std_init=-1.5, ortho_init=False, activation_fn=nn.Tanh, "
        "net_arch=dict(pi=[64, 64], vf=[64, 64]), squash=None, lr=+3e-4, t=(1, 'a'))"
    )
    assert got == {
        "log_std_init": -1.5,
        "ortho_init": False,
        "activation_fn": nn.Tanh,
        "net_arch": {"pi": [64, 64], "vf": [64, 64]},
        "squash": None,
        "lr": 3e-4,
        "t": (1, "a"),
    }
    assert parse_kwargs("{'norm_obs': True, 'norm_reward': False}", "normalize") == {
        "norm_obs": True,
        "norm_reward": False,
    }
    for name in ACTIVATIONS:
        assert parse_kwargs(f"dict(a=torch.nn.{name})")["a"] is getattr(nn, name)


@pytest.mark.parametrize(
    "text, token",
    [
        (ESCAPE, "nn.__builtins__['__import__']"),
        (f"dict(net_arch={ESCAPE})", "nn.__builtins__['__import__']"),
        ("dict(a=nn.Module)", "nn.Module"),
        ("dict(a=nn.ReLU.__init__)", "nn.ReLU.__init__"),
        ("__import__('os').system('true')", "__import__('os').system"),
        ("dict(a=open)", "open"),
        ("dict(a=1 + 2)", "1 + 2"),
        ("dict(**extra)", "**extra"),
        ("dict([('a', 1)])", "[('a', 1)]"),
        ("[x for x in (1, 2)]", "[x for x in (1, 2)]"),
        ("(lambda: 0)()", "lambda: 0"),
    ],
)
def test_anything_else_is_rejected_naming_the_token(text, token):
    with pytest.raises(ValueError) as exc:
        parse_kwargs(text, "policy_kwargs")
    msg = str(exc.value)
    assert f"`{token}`" in msg and "not allowed" in msg and "policy_kwargs" in msg
    assert "dict(key=value" in msg  # says what is allowed


def test_a_hyperparameter_file_cannot_run_code(tmp_path):
    """The escape from eval(s, {"__builtins__": {}}) of the earlier version, in a YAML file."""
    from agents.train import train

    marker = tmp_path / "ran"
    hp = tmp_path / "evil.yml"
    hp.write_text(
        "owmr_gym/Regulation-v2:\n  policy: 'MlpPolicy'\n  policy_kwargs: \"dict(net_arch="
        f"nn.__builtins__['__import__']('os').system('touch {marker}'))\"\n"
    )
    with pytest.raises(ValueError, match=r"policy_kwargs .*`nn\.__builtins__\['__import__'\]"):
        train("regulation", hyperparams=hp, out=tmp_path / "run", progress_bar=False)
    assert not marker.exists() and not (tmp_path / "run").exists()
    hp.write_text("owmr_gym/Regulation-v2:\n  normalize: \"__import__('os')\"\n")
    with pytest.raises(ValueError, match=r"normalize .*`__import__`"):
        train("regulation", hyperparams=hp, out=tmp_path / "run", progress_bar=False)


# ----------------------------------------------------------------------------- statistics
def _vecnormalize(seed: int = 0, task: str = "tracking", env_kwargs: dict | None = None):
    """A VecNormalize with non-trivial statistics (some random steps of the task's env,
    with ``env_kwargs``, e.g. an agent's observation keywords)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from agents.evaluate import make_env

    kw = {"max_episode_steps": 30, **(env_kwargs or {})}
    vn = VecNormalize(
        DummyVecEnv([lambda: make_env(task, kw)] * 2),
        clip_obs=3.0,
        gamma=0.97,
    )
    vn.seed(seed)
    vn.reset()
    rng = np.random.default_rng(seed)
    for _ in range(40):
        vn.step(rng.uniform(-1, 1, (2, 6)))
    return vn


def test_json_statistics_normalise_exactly_as_sb3_and_round_trip(tmp_path):
    pytest.importorskip("stable_baselines3")
    vn = _vecnormalize()
    f = save_stats(vn, tmp_path / "vecnormalize.json")
    back = load_stats(f)
    assert back.to_json() == NormStats.from_vecnormalize(vn).to_json()  # exact, every field
    np.testing.assert_array_equal(back.obs_rms.var, vn.obs_rms.var)
    assert back.obs_rms.count == vn.obs_rms.count and back.ret_rms.var == vn.ret_rms.var
    assert (back.clip_obs, back.gamma, back.epsilon) == (3.0, 0.97, vn.epsilon)
    obs = np.random.default_rng(1).normal(0, 5, (7, 25)).astype(np.float32)
    ours, sb3 = back.normalize_obs(obs), vn.normalize_obs(obs)
    assert ours.dtype == sb3.dtype == np.float32
    np.testing.assert_array_equal(ours, sb3)  # bit for bit, clipping included
    assert np.abs(ours).max() == 3.0
    # and back into a fresh VecNormalize (resume): the same normalisation
    fresh = _vecnormalize(seed=5)
    back.apply_to(fresh)
    np.testing.assert_array_equal(fresh.normalize_obs(obs), sb3)
    assert fresh.ret_rms.count == vn.ret_rms.count and fresh.gamma == 0.97
    data = json.loads(f.read_text())
    assert set(data) >= {"obs_rms", "ret_rms", "clip_obs", "clip_reward", "epsilon", "gamma"}
    assert set(data) >= {"norm_obs", "norm_reward"}


@pytest.mark.parametrize(
    "edit, needle",
    [
        (lambda d: d.pop("format"), "not a"),
        (lambda d: d["obs_rms"].update(var=[-1.0] * 25), "var >= 0"),
        (lambda d: d["obs_rms"].update(mean=[0.0] * 3), "obs_rms.mean"),
        (lambda d: d.update(clip_obs=0), "clip_obs must be > 0"),
        (lambda d: d.update(norm_obs="yes"), "norm_obs must be true or false"),
        (lambda d: d["ret_rms"].update(count=0), "ret_rms.count"),
    ],
)
def test_corrupt_statistics_are_named(tmp_path, edit, needle):
    pytest.importorskip("stable_baselines3")
    f = save_stats(_vecnormalize(), tmp_path / "s.json")
    d = json.loads(f.read_text())
    edit(d)
    f.write_text(json.dumps(d))
    with pytest.raises(ValueError, match=needle) as exc:
        load_stats(f)
    assert str(f) in str(exc.value)


def test_pickled_statistics_are_refused_unless_allowed(tmp_path, capsys):
    """A legacy vecnormalize.pkl beside a model is never unpickled without --allow-pickle."""
    pytest.importorskip("stable_baselines3")
    marker = tmp_path / "ran"
    run = tmp_path / "agent"
    shutil.copytree(PRETRAINED_DIR / "regulation" / "ppo", run)
    (run / "vecnormalize.json").unlink()
    with open(run / "vecnormalize.pkl", "wb") as fh:
        pickle.dump(_RunsCode(str(marker)), fh)
    with pytest.raises(ValueError, match="allow-pickle") as exc:
        load_agent(run)
    assert "can run code" in str(exc.value)
    assert main(["evaluate", "--task", "regulation", "--policy", str(run)]) == 2
    err = capsys.readouterr().err
    assert "--allow-pickle" in err and "\n" not in err.strip()
    assert not marker.exists()  # nothing was unpickled
    # with the flag, a real SB3 pickle loads and scores exactly as its JSON twin
    obs_kw = {  # the shipped agent's observation (e.g. observe_force)
        k: v
        for k, v in json.loads((run / "config.json").read_text())["env_kwargs"].items()
        if k in ("observation_mode", "observe_force", "force_obs_limit")
    }
    _vecnormalize(task="regulation", env_kwargs=obs_kw).save(str(run / "vecnormalize.pkl"))
    with pytest.raises(ValueError, match="allow-pickle"):
        load_agent(run)
    kw = {"max_episode_steps": 30}
    from agents.evaluate import evaluate

    legacy = evaluate(run, "regulation", 1, env_kwargs=kw, allow_pickle=True)
    from agents.vecnorm import convert

    (converted,) = convert([run], allow_pickle=True, remove=True)
    assert converted.name == "vecnormalize.json" and not (run / "vecnormalize.pkl").exists()
    assert evaluate(run, "regulation", 1, env_kwargs=kw).episodes == legacy.episodes


# ----------------------------------------------------------------------------- shipped files
def test_every_shipped_file_has_its_checksum_and_no_pickle_is_shipped():
    entries = json.loads(manifest.MANIFEST_FILE.read_text())
    shipped = {
        p.relative_to(PRETRAINED_DIR).as_posix()
        for p in PRETRAINED_DIR.glob("*/*/*")
        if p.is_file()
    }
    listed = {f"{e['path']}/{name}" for e in entries for name in e["files"]}
    assert listed == shipped
    for e in entries:
        for name, digest in e["files"].items():
            assert manifest.sha256(PRETRAINED_DIR / e["path"] / name) == digest
    assert not [s for s in shipped if s.endswith(".pkl")]


@pytest.fixture
def shipped_copy(tmp_path, monkeypatch):
    """agents/pretrained/regulation/ppo copied to a scratch 'pretrained' dir with its manifest."""
    root = tmp_path / "pretrained"
    shutil.copytree(PRETRAINED_DIR / "regulation" / "ppo", root / "regulation" / "ppo")
    entries = json.loads(manifest.MANIFEST_FILE.read_text())
    mf = root / "MANIFEST.json"
    mf.write_text(json.dumps([e for e in entries if e["path"] == "regulation/ppo"]))
    monkeypatch.setattr(manifest, "PRETRAINED_DIR", root)
    monkeypatch.setattr(manifest, "MANIFEST_FILE", mf)
    return root / "regulation" / "ppo"


@pytest.mark.parametrize("name", ["model.zip", "vecnormalize.json", "config.json"])
def test_a_modified_shipped_file_is_refused(shipped_copy, name):
    pytest.importorskip("stable_baselines3")
    recorded = json.loads((shipped_copy / "config.json").read_text())["env_id"]
    assert load_agent(shipped_copy).env_id == recorded  # intact: loads
    f = shipped_copy / name
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 1  # one flipped bit
    f.write_bytes(bytes(data))
    with pytest.raises(
        ValueError, match=f"checksum mismatch for shipped file regulation/ppo/{name}"
    ):
        load_agent(shipped_copy)


def test_a_file_added_to_a_shipped_agent_is_refused(shipped_copy):
    (shipped_copy / "vecnormalize.json").rename(shipped_copy / "other.json")
    (shipped_copy / "vecnormalize.pkl").write_bytes(b"x")
    with pytest.raises(ValueError, match=r"has no checksum in MANIFEST\.json"):
        load_agent(shipped_copy, allow_pickle=True)


def test_help_says_a_model_zip_is_pickle_bearing():
    for cmd in ("evaluate", "compare", "train"):
        out = subprocess.run(
            [sys.executable, "-m", "agents.cli", cmd, "--help"],
            capture_output=True,
            text=True,
            check=True,
            env={**os.environ, "COLUMNS": "200"},
        ).stdout
        flat = " ".join(out.split()).replace("- ", "-")  # undo argparse's line wrapping
        assert "pickle-bearing" in flat and "trust" in flat and "docs/security.md" in flat, cmd
        if cmd != "train":
            assert "--allow-pickle" in flat


# ----------------------------------------------------------------------------- model.zip
def _crafted_model(tmp_path, field: str, marker) -> object:
    """A copy of the shipped regulation PPO whose pickled ``field`` creates ``marker``."""
    import base64
    import zipfile

    d = tmp_path / f"crafted_{field}"
    shutil.copytree(PRETRAINED_DIR / "regulation" / "ppo", d)
    src = PRETRAINED_DIR / "regulation" / "ppo" / "model.zip"
    with zipfile.ZipFile(src) as z:
        members = {n: z.read(n) for n in z.namelist()}
    data = json.loads(members["data"])
    payload = base64.b64encode(pickle.dumps(_RunsCode(str(marker)))).decode()
    data[field] = {":type:": "<class 'builtins.object'>", ":serialized:": payload}
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(d / "model.zip", "w") as z:
        for n, b in members.items():
            z.writestr(n, b)
    return d


def test_a_crafted_model_zip_runs_no_code_without_allow_pickle(tmp_path):
    """Earlier versions unpickled the model's fields: the crafted file ran code, rc 0."""
    pytest.importorskip("stable_baselines3")
    from agents.evaluate import evaluate

    marker = tmp_path / "ran"
    d = _crafted_model(tmp_path, "clip_range", marker)
    ev = evaluate(d, "regulation", 1, env_kwargs={"max_episode_steps": 20})
    assert not marker.exists()  # the pickled field was never deserialized
    shipped = evaluate("ppo", "regulation", 1, env_kwargs={"max_episode_steps": 20})
    assert ev.episodes == shipped.episodes  # and the model acts exactly as the original
    with pytest.raises(ValueError, match="cannot load PPO model"):
        load_agent(d, allow_pickle=True)  # what SB3 does by itself: the payload runs
    assert marker.exists()
    marker.unlink()
    unknown = _crafted_model(tmp_path, "my_field", marker)
    with pytest.raises(ValueError, match=r"field 'my_field' is pickled .*--allow-pickle"):
        load_agent(unknown)
    assert not marker.exists()


def test_only_sb3s_own_mlp_policies_load_without_pickle(tmp_path):
    pytest.importorskip("stable_baselines3")
    import zipfile

    d = tmp_path / "custom"
    shutil.copytree(PRETRAINED_DIR / "regulation" / "ppo", d)
    with zipfile.ZipFile(PRETRAINED_DIR / "regulation" / "ppo" / "model.zip") as z:
        members = {n: z.read(n) for n in z.namelist()}
    data = json.loads(members["data"])
    data["policy_class"]["__init__"] = "<function MyPolicy.__init__ at 0x0>"
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(d / "model.zip", "w") as z:
        for n, b in members.items():
            z.writestr(n, b)
    with pytest.raises(ValueError, match=r"uses policy .*MyPolicy, not .*ActorCriticPolicy"):
        load_agent(d)
