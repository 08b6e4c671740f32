"""``owmr bench``: throughput of the plant and the environments against Pendulum-v1.

Every rate is the median of ``--repeats`` timed runs, measured in the same
process and run as gymnasium's ``Pendulum-v1`` (the anchor: a plant with
nearly no arithmetic), and reported as a ratio to Pendulum-v1 single-env
steps per second, next to the goal of issue 6. Measurements whose module is
not built yet print ``n/a (not built)`` instead of failing.

Rows (units: calls or robot-steps per second):

- plant evaluation: ``forward_dynamics`` (full plant, xi'', zeta'', f, f_cs) per
  robot, one robot and batches, numpy reference and numba fast path
- control step: ``plant_step`` (zero-order hold, end-of-period forces) with the
  env's integration (control period, method, substeps), one robot and batches,
  and for one robot also v0's fixed RK4 x 4
- single env / native vector env / peak memory / PPO fps / ``owmr reproduce``
- accuracy: the default integration against ``solve_ivp`` (DOP853, rtol 1e-10)
  over the paper's closed loops, and the zero-torque energy drift

``python benchmarks/bench_plant.py`` is the same command.
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["add_parser", "run", "main", "Row"]

NA = "n/a (not built)"
ENV_ID = "owmr_gym/Regulation-v1"
# used when the env is not built: dt, substeps, method
DEFAULT_DT, DEFAULT_SUBSTEPS, DEFAULT_METHOD = 0.01, 10, "rk4"  # h = 1e-3 s
V0_INTEGRATION = ("rk4", 4)  # method and substeps of the v0 envs


@dataclass
class Row:
    """One line of the table: ``value`` in ``unit``; ``ratio`` to Pendulum-v1 steps/s."""

    name: str
    config: str
    value: float | None = None
    unit: str = ""
    ratio: float | None = None
    goal: str = ""
    note: str = ""

    def cells(self) -> list[str]:
        if self.value is None:
            return [self.name, self.config, self.note or NA, "", self.goal]
        v = _fmt(self.value) + (f" {self.unit}" if self.unit else "")
        r = "" if self.ratio is None else f"{self.ratio:.3g}x"
        if self.note:
            v = f"{v} ({self.note})"
        return [self.name, self.config, v, r, self.goal]


def _fmt(x: float) -> str:
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    if abs(x) >= 1e4:
        return f"{x:,.0f}"
    return f"{x:.3g}"


# --------------------------------------------------------------------------- #
# Timing
# --------------------------------------------------------------------------- #
def median_rate(chunk: Callable[[], object], units: float, repeats: int, min_time: float) -> float:
    """Median of ``repeats`` rates (units per second) of ``chunk`` (which does ``units``
    of work per call), each repeat calling it enough times to last ``min_time`` s."""
    chunk()  # warm-up (JIT, caches)
    calls, t = 1, 0.0
    while True:
        t0 = time.perf_counter()
        for _ in range(calls):
            chunk()
        t = time.perf_counter() - t0
        if t >= min_time or calls >= 1 << 20:
            break
        calls = max(calls * 2, int(calls * min_time / max(t, 1e-9)))
    rates = [calls * units / t]
    for _ in range(repeats - 1):
        t0 = time.perf_counter()
        for _ in range(calls):
            chunk()
        rates.append(calls * units / (time.perf_counter() - t0))
    return statistics.median(rates)


def pendulum_rate(repeats: int, min_time: float, steps: int = 1000) -> float:
    """Pendulum-v1 steps/s through gym.make, actions drawn beforehand."""
    import gymnasium as gym

    env = gym.make("Pendulum-v1")
    env.reset(seed=0)
    acts = np.random.default_rng(0).uniform(-2.0, 2.0, size=(steps, 1)).astype(np.float32)
    return median_rate(lambda: _run_env(env, acts), steps, repeats, min_time)


def _run_env(env, acts) -> None:
    for a in acts:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()


# --------------------------------------------------------------------------- #
# Plant rows
# --------------------------------------------------------------------------- #
def _inputs(p, batch: int | None, seed: int = 0):
    from .scenarios import regulation_start

    rng = np.random.default_rng(seed)
    s = regulation_start(p)
    s[-3:] = (0.5, -0.2, 0.3)
    tau = rng.normal(0.0, 0.5, size=2 * p.n)
    if batch is None:
        return s, tau
    ss = np.tile(s, (batch, 1))
    ss[:, -3:] += rng.normal(0.0, 0.1, size=(batch, 3))
    return ss, rng.normal(0.0, 0.5, size=(batch, 2 * p.n))


def plant_rows(
    pend: float, sizes, repeats, min_time, dt, substeps, backends, method="rk4"
) -> list[Row]:  # fmt: skip
    from . import backend as bk
    from .dynamics import forward_dynamics
    from .integrate import PlantStepper, plant_step
    from .params import RobotParams

    p = RobotParams()
    rows: list[Row] = []
    for be in backends:
        if be == "numba" and not bk.numba_available():
            rows.append(Row("plant evaluation", "numba", note="n/a (numba not installed)"))
            continue
        for b in sizes:
            s, tau = _inputs(p, None if b == 1 else b)
            r = median_rate(
                lambda s=s, tau=tau, be=be: forward_dynamics(
                    s, tau, p, "full", "deadzone", backend=be
                ),
                b,
                repeats,
                min_time,
            )
            rows.append(
                Row("plant evaluation", f"{be}, B={b}", r, "robot-evals/s", r / pend, "design")
            )
    for be in backends:
        if be == "numba" and not bk.numba_available():
            continue
        for b in sizes:
            s, tau = _inputs(p, None if b == 1 else b)
            r = median_rate(
                lambda s=s, tau=tau, be=be: plant_step(
                    s, tau, p, dt, substeps, "full", "deadzone", backend=be, method=method
                ),
                b,
                repeats,
                min_time,
            )
            cfg = f"{be}, B={b}, dt={dt:g}, {method}, substeps={substeps}"
            rows.append(
                Row("control step (plant_step)", cfg, r, "robot-steps/s", r / pend, "design")
            )
        if be == "numba":
            big = [b for b in sizes if b >= bk.PARALLEL_MIN_BATCH]
            old = bk.get_parallel()
            try:
                bk.set_parallel(True)
                for b in big:
                    s, tau = _inputs(p, b)
                    r = median_rate(
                        lambda s=s, tau=tau: plant_step(
                            s, tau, p, dt, substeps, "full", "deadzone", backend="numba",
                            method=method,
                        ),
                        b,
                        repeats,
                        min_time,
                    )  # fmt: skip
                    cfg = f"numba parallel (OWMR_PARALLEL=1), B={b}, {method}"
                    rows.append(
                        Row("control step (plant_step)", cfg, r, "robot-steps/s", r / pend,
                            "design")
                    )  # fmt: skip
            finally:
                bk.set_parallel(old)
        s, tau = _inputs(p, None)
        integrations = [(method, substeps)]
        if V0_INTEGRATION != (method, substeps):
            integrations.append(V0_INTEGRATION)
        for meth, sub in integrations:
            st = PlantStepper(p, dt, sub, "full", "deadzone", backend=be, method=meth)
            r = median_rate(lambda st=st, s=s, tau=tau: st(s, tau), 1, repeats, min_time)
            cfg = f"{be}, B=1, dt={dt:g}, {meth}, substeps={sub}"
            rows.append(Row("control step (PlantStepper)", cfg, r, "steps/s", r / pend, "design"))
    return rows


# --------------------------------------------------------------------------- #
# Env rows
# --------------------------------------------------------------------------- #
def _env_available(env_id: str = ENV_ID) -> bool:
    import gymnasium as gym

    try:
        import owmr_gym.envs  # noqa: F401  (registers the ids)
    except ImportError:
        return False
    return env_id in gym.registry


def _env_dt(env) -> float | None:
    u = env.unwrapped
    for name in ("dt", "control_period", "tau"):
        v = getattr(u, name, None)
        if isinstance(v, int | float) and v > 0:
            return float(v)
    return None


def env_defaults() -> tuple[float, int, str]:
    """(dt, substeps, integration method) of the default env, or the fallback when it
    is not built."""
    if not _env_available():
        return DEFAULT_DT, DEFAULT_SUBSTEPS, DEFAULT_METHOD
    import gymnasium as gym

    env = gym.make(ENV_ID)
    u = env.unwrapped
    dt = _env_dt(env) or DEFAULT_DT
    sub = getattr(u, "substeps", None) or DEFAULT_SUBSTEPS
    method = getattr(u, "integrator", None) or DEFAULT_METHOD
    env.close()
    return dt, int(sub), str(method)


def single_env_rows(pend: float, repeats: int, min_time: float, steps: int = 1000) -> list[Row]:
    if not _env_available():
        return [
            Row("single env (gym.make)", ENV_ID, goal=">= 0.3x (aim 1x)"),
            Row("real-time factor", ENV_ID, goal="report"),
        ]
    import gymnasium as gym

    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.action_space.seed(0)
    acts = np.stack([env.action_space.sample() for _ in range(steps)])
    r = median_rate(lambda: _run_env(env, acts), steps, repeats, min_time)
    dt = _env_dt(env)
    env.close()
    rows = [Row("single env (gym.make)", ENV_ID, r, "steps/s", r / pend, ">= 0.3x (aim 1x)")]
    if dt is None:
        rows.append(Row("real-time factor", ENV_ID, note="n/a (env has no dt attribute)"))
    else:
        rows.append(
            Row("real-time factor", f"dt={dt:g} s", r * dt, "sim s / wall s", None, "report")
        )
    return rows


def make_vector_env(num_envs: int):
    """The native vector env of ENV_ID (gym.make_vec, vector entry point)."""
    import gymnasium as gym

    return gym.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point")


def vector_env_rows(pend: float, n_envs: int, repeats: int, min_time: float) -> list[Row]:
    goal = ">= 2x (aim 10x)"
    if not _env_available():
        return [Row("native vector env", f"N={n_envs}", goal=goal)]
    try:
        venv = make_vector_env(n_envs)
    except Exception as exc:  # no vector entry point registered yet
        return [Row("native vector env", f"N={n_envs}", goal=goal, note=f"n/a ({exc})")]
    venv.reset(seed=0)
    venv.action_space.seed(0)
    acts = [venv.action_space.sample() for _ in range(20)]

    def chunk():
        for a in acts:
            venv.step(a)

    r = median_rate(chunk, 20 * n_envs, repeats, min_time)
    rows = [Row("native vector env", f"N={n_envs}", r, "robot-steps/s", r / pend, goal)]
    from . import backend as bk

    if bk.numba_available() and n_envs >= bk.PARALLEL_MIN_BATCH:
        old = bk.get_parallel()
        try:
            bk.set_parallel(True)
            chunk()  # compile / load the threaded kernel outside the timing
            r = median_rate(chunk, 20 * n_envs, repeats, min_time)
        finally:
            bk.set_parallel(old)
        rows.append(
            Row(
                "native vector env", f"N={n_envs}, OWMR_PARALLEL=1 ({os.cpu_count()} CPUs)", r,
                "robot-steps/s", r / pend, goal, note="opt-in",
            )
        )  # fmt: skip
    venv.close()
    return rows


_MEMPROBE = """
import sys, tracemalloc
import numpy as np
from owmr_gym import bench
import gymnasium as gym
import owmr_gym.envs  # noqa


def status(key):  # [MB] from /proc/self/status (Linux)
    for line in open("/proc/self/status"):
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024.0
    raise KeyError(key)


base = status("VmRSS")  # the interpreter with numpy, gymnasium and owmr_gym imported
warm = bench.make_vector_env(1)  # imports numba, loads (or compiles) the kernels
warm.reset(seed=0)
warm.step(warm.action_space.sample())
loaded = status("VmRSS")
with open("/proc/self/clear_refs", "w") as fh:
    fh.write("5")  # reset the peak RSS (VmHWM) to the current RSS
tracemalloc.start()
venv = bench.make_vector_env({n})
venv.reset(seed=0)
venv.action_space.seed(0)
a = venv.action_space.sample()
for _ in range({steps}):
    venv.step(a)
_, peak = tracemalloc.get_traced_memory()
print(status("VmHWM") - loaded, loaded - base, peak / 2**20)
"""


def memory_rows(n_envs: int, steps: int = 50) -> list[Row]:
    goal = "< 300 MB"
    cfg = f"N={n_envs}, {steps} steps"
    if not _env_available():
        return [Row("vector env peak memory", cfg, goal=goal)]
    code = _MEMPROBE.format(n=n_envs, steps=steps)
    try:
        out = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, timeout=600,
            env=_subprocess_env(), check=True,
        ).stdout.split()  # fmt: skip
        rss, runtime, traced = float(out[-3]), float(out[-2]), float(out[-1])
    except (subprocess.SubprocessError, ValueError, IndexError) as exc:
        return [Row("vector env peak memory", cfg, goal=goal, note=f"n/a ({type(exc).__name__})")]
    return [
        Row(
            "vector env peak memory",
            cfg,
            rss,
            "MB",
            None,
            goal,
            note=f"peak RSS of the vector env beyond the interpreter with its kernels loaded; "
            f"loading numba and the kernels adds {runtime:.0f} MB once; tracemalloc peak "
            f"{traced:.1f} MB",
        )
    ]


def _subprocess_env() -> dict:
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(x for x in (root, env.get("PYTHONPATH")) if x)
    return env


class _TimedStep:
    """gym.Wrapper factory that accumulates wall time spent in env.step."""

    total = 0.0

    @classmethod
    def wrap(cls, env):
        import gymnasium as gym

        class Timed(gym.Wrapper):
            def step(self, action):
                t0 = time.perf_counter()
                out = self.env.step(action)
                cls.total += time.perf_counter() - t0
                return out

        return Timed(env)


_NULL_ENV_ID = "owmr_bench/NullEnv-v0"


def _register_null_env() -> str:
    """A do-nothing env with our env's spaces (19-d float32 observation, 6-d action,
    empty info): the PPO fps an env with these spaces could reach at best."""
    import gymnasium as gym

    if _NULL_ENV_ID not in gym.registry:
        gym.register(_NULL_ENV_ID, entry_point=_NullEnv, max_episode_steps=1000)
    return _NULL_ENV_ID


@functools.cache
def _null_env_class():
    import gymnasium as gym
    from gymnasium import spaces

    class NullEnv(gym.Env):
        def __init__(self, obs_dim: int = 19, act_dim: int = 6) -> None:
            self.observation_space = spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
            self.action_space = spaces.Box(-1.0, 1.0, (act_dim,), np.float32)
            self._obs = np.zeros(obs_dim, np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return self._obs.copy(), {}

        def step(self, action):
            return self._obs.copy(), 0.0, False, False, {}

    return NullEnv


def _NullEnv(**kw):  # entry point: builds the class lazily (gymnasium imported)
    return _null_env_class()(**kw)


def ppo_fps(env_id: str, n_envs: int, n_steps: int, total: int) -> tuple[float, float]:
    """(frames per second of PPO.learn, fraction of learn() spent in env.step).

    The project's PPO configuration (agents/hyperparams/ppo.yml: batch 256,
    10 epochs, 64x64 MLP; torch on one thread as agents/_torch.py) with
    ``n_steps`` per env, the env's default kwargs, DummyVecEnv of ``n_envs``."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        _TimedStep.total = 0.0
        venv = make_vec_env(lambda: _TimedStep.wrap(gym.make(env_id)), n_envs=n_envs, seed=0)
        model = PPO(
            "MlpPolicy", venv, n_steps=n_steps, batch_size=min(256, n_steps * n_envs),
            n_epochs=10, seed=0, device="cpu", verbose=0,
            policy_kwargs={"net_arch": {"pi": [64, 64], "vf": [64, 64]}},
        )  # fmt: skip
        t0 = time.perf_counter()
        model.learn(total_timesteps=total)
        wall = time.perf_counter() - t0
        venv.close()
    finally:
        torch.set_num_threads(threads)
    return model.num_timesteps / wall, _TimedStep.total / wall


def ppo_rows(n_envs_list, n_steps: int, total: int, repeats: int = 2) -> list[Row]:
    """PPO fps on our env, on Pendulum-v1 and on a null env with our spaces, runs
    interleaved, medians of ``repeats``, after one short warm-up run of each (so that
    one-time costs, such as loading the numba kernels, count for none of them)."""
    rows = []
    goal = ">= 0.9x Pendulum PPO fps; env.step < 10%"
    for ne in n_envs_list:
        cfg = f"n_envs={ne}, n_steps={n_steps}, {total} frames, median of {repeats}"
        if not _env_available():
            rows.append(Row("PPO fps", cfg, goal=goal))
            continue
        try:
            import stable_baselines3  # noqa: F401
        except ImportError:
            rows.append(Row("PPO fps", cfg, goal=goal, note="n/a (stable-baselines3 missing)"))
            continue
        pend, ours, shares, null = [], [], [], []
        null_id = _register_null_env()
        for env_id in ("Pendulum-v1", ENV_ID, null_id):  # warm-up: imports, torch, kernels
            ppo_fps(env_id, ne, 64, 64 * ne)
        for _ in range(repeats):  # interleaved, so load changes hit all alike
            pend.append(ppo_fps("Pendulum-v1", ne, n_steps, total)[0])
            fo, share = ppo_fps(ENV_ID, ne, n_steps, total)
            ours.append(fo)
            shares.append(share)
            null.append(ppo_fps(null_id, ne, n_steps, total)[0])
        fp, fo = statistics.median(pend), statistics.median(ours)
        fn = statistics.median(null)
        share = statistics.median(shares)
        rows.append(
            Row(
                "PPO fps", cfg, fo, "frames/s", fo / fp, goal,
                note=f"Pendulum-v1 {fp:.0f} frames/s; env.step {100 * share:.1f}% of learn()",
            )
        )  # fmt: skip
        rows.append(
            Row(
                "PPO fps, null env (same spaces)", cfg, fn, "frames/s", fn / fp, "reference",
                note="a do-nothing env with a 19-d observation, 6-d action, empty info",
            )
        )  # fmt: skip
    return rows


def reproduce_rows(timeout: float = 900.0) -> list[Row]:
    """Wall time of one ``owmr reproduce`` (output to a temporary directory), with the
    default backend and with ``OWMR_BACKEND=numba`` (the compact plant's kernel too)."""
    import importlib.util
    import tempfile

    goal = "< 30 s"
    if importlib.util.find_spec("baselines.reproduce") is None:
        return [Row("owmr reproduce", "wall time", goal=goal)]
    rows = []
    for label, extra in [
        ("default backend", {}),
        ("OWMR_BACKEND=numba", {"OWMR_BACKEND": "numba"}),
    ]:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            proc = subprocess.run(
                [sys.executable, "-m", "owmr_gym.cli", "reproduce", "--out", tmp],
                capture_output=True, text=True, timeout=timeout,
                env={**_subprocess_env(), **extra},
            )  # fmt: skip
            wall = time.perf_counter() - t0
        note = "" if proc.returncode == 0 else f"exit code {proc.returncode}"
        rows.append(Row("owmr reproduce", f"wall time, {label}", wall, "s", None, goal, note=note))
    return rows


# --------------------------------------------------------------------------- #
# Accuracy rows
# --------------------------------------------------------------------------- #
def closed_loop_error(law, s0, duration, p, dt, substeps, disturbance, method="rk4") -> float:
    """max_t |s - s_ref| / max_t |s_ref| for ``law`` in closed loop (simulate with
    ``method`` and ``substeps``), where s_ref
    integrates each control period with solve_ivp (DOP853, rtol 1e-10, atol 1e-12),
    torque held, and the law sees the same measurements as in simulate()."""
    from scipy.integrate import solve_ivp

    from .dynamics import forward_dynamics, split_state, state_derivative
    from .simulate import Measurement, simulate

    tr = simulate(
        law, s0, duration, p, dt=dt, substeps=substeps, disturbance=disturbance, method=method
    )
    s = np.array(s0, dtype=float)
    tau_prev = np.zeros(2 * p.n)
    out = forward_dynamics(s, tau_prev, p, "full", disturbance)
    err, scale = 0.0, float(np.max(np.abs(s)))
    for k in range(round(duration / dt)):
        xi, zeta, xi_dot = split_state(s, p)
        m = Measurement(
            t=k * dt, dt=dt, state=s, xi=xi, zeta=zeta, xi_dot=xi_dot, zeta_dot=out.zeta_dot,
            f=out.f, f_cs=out.f_cs, tau_prev=tau_prev,
        )  # fmt: skip
        tau = np.asarray(law(m), dtype=float)
        sol = solve_ivp(
            lambda _t, y, tau=tau: state_derivative(y, tau, p, "full", disturbance),
            (0.0, dt), s, method="DOP853", rtol=1e-10, atol=1e-12,
        )  # fmt: skip
        s = sol.y[:, -1]
        out = forward_dynamics(s, tau, p, "full", disturbance)
        tau_prev = tau
        err = max(err, float(np.max(np.abs(tr.state[k + 1] - s))))
        scale = max(scale, float(np.max(np.abs(s))))
    return err / scale


def energy_drift(p, dt, substeps, duration, method="rk4") -> float:
    """max over the control periods of |K(t) - K(0)| / K(0), zero torque from the
    notes' start (section 6), as the plant tests measure it."""
    from .dynamics import kinetic_energy
    from .integrate import control_step
    from .scenarios import coasting_start

    s = coasting_start(p)
    k0 = kinetic_energy(s, p)
    tau = np.zeros(2 * p.n)
    worst = 0.0
    for _ in range(round(duration / dt)):
        s = control_step(s, tau, p, dt, substeps, method=method)
        worst = max(worst, float(abs(kinetic_energy(s, p) - k0) / k0))
    return worst


def accuracy_rows(env_dt, env_substeps, duration, env_method="rk4") -> list[Row]:
    """The paper's closed loops at their control period (0.01 s, Section V) with
    simulate()'s default integration, one RK4 step per period (owmr reproduce) and
    RK4 at h = 2.5 ms; the zero-torque energy drift with the env's integration, v0's
    and RK4 at h = 1e-3 s."""
    from .params import RobotParams
    from .scenarios import regulation_start, tracking_start

    p = RobotParams()
    rows = []
    try:
        from baselines import InverseDynamics, PDPlus
    except ImportError:
        return [Row("closed-loop accuracy vs solve_ivp", "", goal="<= 1e-6 rel.")]
    dt = 0.01
    configs = [
        ("dop853", 1, "simulate default"),
        ("rk4", 1, "one RK4 step per period, owmr reproduce"),
        ("rk4", 4, "RK4 h=2.5 ms"),
    ]
    for method, sub, label in configs:
        cfg = f"dt={dt:g}, {method}, substeps={sub} ({label}), {duration:g} s, dead zone"
        for name, ctrl, s0 in [
            ("regulation, PD+ (eq. 13)", PDPlus(params=p, dt=dt), regulation_start(p)),
            ("tracking, inverse dynamics (eq. 17)", InverseDynamics(params=p, dt=dt),
             tracking_start(p)),
        ]:  # fmt: skip
            e = closed_loop_error(ctrl.as_law(), s0, duration, p, dt, sub, "deadzone", method)
            rows.append(Row(f"accuracy: {name}", cfg, e, "rel. error", None, "<= 1e-6"))
    drifts = [(env_dt, env_substeps, env_method, "env default")]
    if (env_method, env_substeps) != V0_INTEGRATION:
        drifts.append((env_dt, V0_INTEGRATION[1], V0_INTEGRATION[0], "v0 envs"))
    drifts.append((0.01, 10, "rk4", "h=1e-3 s"))
    for d_, s_, m_, label in drifts:
        drift = energy_drift(p, d_, s_, duration, m_)
        cfg = f"dt={d_:g}, {m_}, substeps={s_} ({label}), {duration:g} s"
        rows.append(
            Row(
                "accuracy: zero-torque energy drift", cfg, drift, "rel.", None, "1e-6 (plant tests)"
            )
        )
    return rows


# --------------------------------------------------------------------------- #
# Driver
# --------------------------------------------------------------------------- #
def run(args: argparse.Namespace) -> tuple[float, list[Row]]:
    """Run the benchmark; returns (Pendulum-v1 steps/s, rows). A part that fails
    is reported in its row (``failed: ...``), the others still run."""
    sizes = [int(x) for x in args.sizes.split(",")]
    backends = [b.strip() for b in args.backends.split(",")]
    skip = {x.strip() for x in args.skip.split(",") if x.strip()}
    dt, substeps, method = env_defaults()
    pend = pendulum_rate(args.repeats, args.min_time)
    rows = [Row("Pendulum-v1 (anchor)", "gym.make, actions drawn beforehand", pend, "steps/s", 1.0)]
    parts = [
        ("plant", lambda: plant_rows(pend, sizes, args.repeats, args.min_time, dt, substeps,
                                     backends, method)),
        ("env", lambda: single_env_rows(pend, args.repeats, args.min_time)
         + vector_env_rows(pend, args.vec_envs, args.repeats, args.min_time)),
        ("memory", lambda: memory_rows(args.mem_envs)),
        ("ppo", lambda: ppo_rows([1, 4], args.ppo_steps, args.ppo_frames, args.ppo_repeats)),
        ("reproduce", lambda: reproduce_rows()),
        ("accuracy", lambda: accuracy_rows(dt, substeps, args.accuracy_seconds, method)),
    ]  # fmt: skip
    for name, fn in parts:
        if name in skip:
            continue
        t0 = time.perf_counter()
        try:
            rows += fn()
        except Exception as exc:  # report, do not hide the other measurements
            rows.append(Row(name, "", note=f"failed: {type(exc).__name__}: {exc}"))
        print(f"[owmr bench] {name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return pend, rows


def table(rows: list[Row]) -> str:
    head = ["measurement", "configuration", "value", "ratio to Pendulum-v1", "goal (issue 6)"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    lines += ["| " + " | ".join(c.replace("|", "/") for c in r.cells()) + " |" for r in rows]
    return "\n".join(lines)


def main(args: argparse.Namespace) -> int:
    if args.quick:
        args.repeats, args.min_time = min(args.repeats, 3), min(args.min_time, 0.02)
        args.ppo_steps, args.ppo_frames, args.ppo_repeats = 64, 128, 1
        args.accuracy_seconds = min(args.accuracy_seconds, 0.1)
    import platform

    import numpy

    t0 = time.perf_counter()
    _, rows = run(args)
    print(
        f"owmr bench: median of {args.repeats} repeats (>= {args.min_time:g} s each); "
        f"python {platform.python_version()}, numpy {numpy.__version__}, "
        f"{os.cpu_count()} CPUs; backend setting {_backend_setting()}"
    )
    print()
    print(table(rows))
    print()
    print(f"(benchmark wall time {time.perf_counter() - t0:.1f} s)")
    return 0


def _backend_setting() -> str:
    from . import backend

    return backend.get_backend()


def _build(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="tiny sizes and budgets (smoke test)")
    p.add_argument("--repeats", type=_pos_int, default=5, help="timed repeats (median)")
    p.add_argument("--min-time", type=_pos_float, default=0.2, help="seconds per repeat")
    p.add_argument("--sizes", default="1,64,1024,4096", help="robot batch sizes, comma-separated")
    p.add_argument("--backends", default="numpy,numba", help="plant backends to time")
    p.add_argument("--vec-envs", type=_pos_int, default=1024, help="N of the vector env")
    p.add_argument("--mem-envs", type=_pos_int, default=4096, help="N of the memory probe")
    p.add_argument("--ppo-steps", type=_pos_int, default=512, help="PPO n_steps (ppo.yml)")
    p.add_argument("--ppo-frames", type=_pos_int, default=4096, help="PPO total timesteps")
    p.add_argument("--ppo-repeats", type=_pos_int, default=3, help="interleaved PPO repeats")
    p.add_argument("--accuracy-seconds", type=_pos_float, default=10.0, help="closed-loop horizon")
    p.add_argument(
        "--skip", default="", help="comma-separated: plant,env,memory,ppo,reproduce,accuracy"
    )
    p.set_defaults(func=_checked_main)


def _checked_main(args: argparse.Namespace) -> int:
    for b in args.backends.split(","):
        if b.strip() not in ("numpy", "numba"):
            raise ValueError(f"--backends: unknown backend {b!r}; allowed: 'numpy', 'numba'")
    for x in args.sizes.split(","):
        if not x.strip().isdigit() or int(x) < 1:
            raise ValueError(f"--sizes must be positive integers, got {x!r}")
    allowed = {"plant", "env", "memory", "ppo", "reproduce", "accuracy"}
    for x in args.skip.split(","):
        if x.strip() and x.strip() not in allowed:
            raise ValueError(f"--skip: unknown part {x!r}; allowed: {', '.join(sorted(allowed))}")
    return main(args)


def _pos_int(x: str) -> int:
    v = int(x)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {x}")
    return v


def _pos_float(x: str) -> float:
    v = float(x)
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {x}")
    return v


def add_parser(subparsers) -> None:
    """Register ``owmr bench``."""
    p = subparsers.add_parser(
        "bench", help="benchmark the plant and envs against Pendulum-v1", description=__doc__
    )
    p.formatter_class = argparse.RawDescriptionHelpFormatter
    _build(p)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(prog="python -m owmr_gym.bench")
    _build(ap)
    a = ap.parse_args()
    sys.exit(a.func(a))
