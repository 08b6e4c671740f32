"""In-process A/B of the compiled kernels against an older commit of the package.

    python benchmarks/ab_kernels.py --base 86498ea      # session 10's figures
    python benchmarks/ab_kernels.py --base HEAD~3 --repeats 9

The package of ``--base`` (``git archive``) is imported beside the working tree's under
another name (``owmr_gym_base``: the kernel modules import each other relatively), both
compile in this process, and each measurement alternates the two, 7 repeats by default:

- one DOP853 control period of the full plant (``_jit_integrate.step_dispatch``, with
  the end-of-period forces) on (state, torque) pairs from episodes of
  ``owmr_gym/Regulation-v2`` under random torques, per robot; plus the accepted and
  rejected steps per period, and whether both give the same bits;
- the compiled control law (``_ctrl_jit.law_batch``) of the residual mode's reference
  controllers on 64 robots, per robot (the packed law of this tree's env, which both
  versions read; same bits checked);
- the single env's step and the native vector env's at N = 64 (torque and wrench
  modes), per step,
  and whether their first steps' observations and rewards are the same bits.

It prints the medians of the per-repeat times and the median of the paired ratios
new / base. Timings on a shared machine drift; the paired ratio is what to compare.
Never run in the tests.
"""

from __future__ import annotations

import argparse
import io
import os
import subprocess
import sys
import tarfile
import tempfile
import time
import warnings

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def _base_package(rev: str, where: str) -> None:
    """owmr_gym of commit ``rev`` extracted as ``where/owmr_gym_base``."""
    data = subprocess.run(
        ["git", "-C", ROOT, "archive", rev, "owmr_gym"], capture_output=True, check=True
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(data)) as tar:
        tar.extractall(where, filter="data")
    os.rename(os.path.join(where, "owmr_gym"), os.path.join(where, "owmr_gym_base"))


def _pairs(n_eps: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(state, applied torque) pairs (P, 2n+6), (P, 2n) from Regulation-v2 episodes."""
    import gymnasium as gym

    env = gym.make("owmr_gym/Regulation-v2")
    rng = np.random.default_rng(0)
    S, U = [], []
    for ep in range(n_eps):
        env.reset(seed=ep)
        prev = None
        for _ in range(steps):
            a = np.clip(rng.normal(size=env.action_space.shape), -1, 1).astype(np.float32)
            _o, _r, term, trunc, info = env.step(a)
            if prev is not None:
                S.append(prev)
                U.append(np.array(info["tau"]))
            prev = np.concatenate([info["xi"], info["zeta"], info["xi_dot"]])
            if term or trunc:
                break
    return np.array(S), np.array(U)


#: the vector env rows: (task, env options); no residual mode (the reference controllers
#: register with this tree's package only, so the base's env could not build them)
VECTOR_CASES = (
    ("regulation", {}),
    ("regulation", {"action_mode": "wrench"}),
    ("tracking", {"action_mode": "wrench"}),
)


def _period_runner(mod):
    from numba import njit

    step, scratch = mod.step_dispatch, mod.scratch

    @njit
    def run(S, U, prm, reps, cnts, out):
        row, sc, wk, cw, cnt = scratch(S.shape[1], (S.shape[1] - 6) // 2)
        for _ in range(reps):
            for b in range(S.shape[0]):
                step(S[b], U[b], prm, 0.02, 1, 1, True, 1, 0.02, 1e-7, 1e-10, 10000, row, sc,
                     wk, cw, cnt)  # fmt: skip
                cnts[0] += cnt[0]
                cnts[1] += cnt[1]
                for k in range(row.shape[0]):
                    out[b, k] = row[k]

    return run


def _paired(name: str, fns: dict, repeats: int, unit: str, per: float) -> None:
    t = {k: [] for k in fns}
    for r in range(repeats):
        for k in fns if r % 2 == 0 else reversed(list(fns)):
            t0 = time.perf_counter()
            fns[k]()
            t[k].append((time.perf_counter() - t0) / per)
    new, base = np.array(t["new"]), np.array(t["base"])
    print(f"{name}: base {np.median(base) * 1e6:.3f} {unit}, new {np.median(new) * 1e6:.3f} "
          f"{unit}, new/base {np.median(new / base):.3f} (paired, {repeats} repeats)")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", required=True, help="the commit to compare with (git rev)")
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    warnings.filterwarnings("ignore")
    with tempfile.TemporaryDirectory(prefix="owmr-ab-") as tmp:
        try:
            _base_package(args.base, tmp)
        except subprocess.CalledProcessError as e:
            ap.error(f"--base {args.base!r}: git archive failed: {e.stderr.decode().strip()}")
        sys.path.insert(0, tmp)
        _compare(args.repeats)
    return 0


def _compare(repeats: int) -> None:
    """The three A/B measurements (module docstring), base package importable."""
    import owmr_gym_base._ctrl_jit as base_ctrl
    import owmr_gym_base._jit_integrate as base_int
    import owmr_gym_base.envs.vector as base_vec

    import baselines  # noqa: F401  (registers the reference controllers)
    import owmr_gym._ctrl_jit as new_ctrl
    import owmr_gym._jit_integrate as new_int
    import owmr_gym.envs.vector as new_vec
    from owmr_gym import RobotParams
    from owmr_gym._jit_plant import pack_params
    from owmr_gym._spec import step_row_offsets

    S, U = _pairs(16, 200)
    p = RobotParams()
    prm, width = pack_params(p), step_row_offsets(p.n)[-1]
    outs, runs = {}, {}
    for k, mod in (("base", base_int), ("new", new_int)):
        run, cnt, out = _period_runner(mod), np.zeros(2, np.int64), np.empty((len(S), width))
        run(S, U, prm, 1, cnt, out)
        outs[k] = out.copy()
        runs[k] = lambda run=run, out=out: run(S, U, prm, 3, np.zeros(2, np.int64), out)
        print(f"{k}: {cnt[0] / len(S):.3f} accepted + {cnt[1] / len(S):.3f} rejected steps "
              f"per period over {len(S)} periods")  # fmt: skip
    print("DOP853 period outputs bit-equal:", np.array_equal(outs["base"], outs["new"]))
    _paired("DOP853 period, per robot", runs, repeats, "us", 3 * len(S))

    N = 64
    for task, ctrl in (("tracking", "invdyn+ifc"), ("regulation", "pdplus+ifc")):
        env = new_vec.OWMRVectorEnv(task, N, action_mode="residual", controller=ctrl)
        env.reset(seed=0)
        a = np.random.default_rng(0).uniform(-0.3, 0.3, env.action_space.shape)
        for _ in range(30):
            env.step(a, infos=False)
        core = env._core
        lpar, lipar = core._law.kernel_args(core.cfg.dt)
        fo, ints, st = core._true_full_obs(), core._ints.copy(), np.zeros(N, bool)
        res, fns = {}, {}
        for k, mod in (("base", base_ctrl), ("new", new_ctrl)):
            tau, new = np.empty((N, 2 * core.n)), np.empty_like(ints)
            mod.law_batch(fo, ints, st, tau, new, lpar, lipar)
            res[k] = (tau.copy(), new.copy())

            def fn(mod=mod, args=(fo, ints, st, tau, new, lpar, lipar)):
                for _ in range(200):
                    mod.law_batch(*args)

            fns[k] = fn
        same = all(np.array_equal(x, y) for x, y in zip(res["base"], res["new"], strict=True))
        print(f"law {ctrl} bit-equal: {same}")
        _paired(f"law {ctrl}, per robot", fns, repeats, "us", 200 * N)

    import owmr_gym_base.envs.regulation as base_reg
    import owmr_gym_base.envs.tracking as base_trk

    import owmr_gym.envs.regulation as new_reg
    import owmr_gym.envs.tracking as new_trk

    classes = {"base": (base_reg.RegulationEnv, base_trk.TrackingEnv),
               "new": (new_reg.RegulationEnv, new_trk.TrackingEnv)}  # fmt: skip
    vectors = {"base": base_vec.OWMRVectorEnv, "new": new_vec.OWMRVectorEnv}
    for task, kw in VECTOR_CASES:  # the single env (one robot: the row-by-row kernels)
        what = f"single env, {task} {' '.join(map(str, kw.values())) or 'torque'}"
        make = lambda k, t=task, kw=kw: classes[k][t == "tracking"](**kw)  # noqa: E731
        _env_ab(what, make, 2000, 50, repeats, reset=True)
    for task, kw in VECTOR_CASES:
        what = f"vector env N={N}, {task} {' '.join(map(str, kw.values())) or 'torque'}"
        make = lambda k, t=task, kw=kw: vectors[k](t, N, **kw)  # noqa: E731
        _env_ab(what, make, 200, 20, repeats, reset=False)  # (it resets rows itself)


def _env_ab(what: str, make, steps: int, check: int, repeats: int, reset: bool) -> None:
    """The paired A/B of ``steps`` env steps per repeat (after a reset if ``reset``),
    base vs new (``make(k)`` builds either env, single or vector), after comparing their
    first ``check`` steps' observations and rewards bit for bit."""
    fns, seen = {}, {}
    for k in ("base", "new"):
        env = make(k)
        env.reset(seed=0)
        rng = np.random.default_rng(0)
        acts = [rng.uniform(-0.3, 0.3, env.action_space.shape) for _ in range(steps)]
        seen[k] = [np.append(o, r) for o, r, *_ in map(env.step, acts[:check])]

        def fn(env=env, acts=acts):
            if reset:
                env.reset(seed=1)
            for x in acts:
                env.step(x)

        fns[k] = fn
    same = all(np.array_equal(x, y) for x, y in zip(seen["base"], seen["new"], strict=True))
    print(f"{what}: {check} steps' observations and rewards bit-equal: {same}")
    _paired(f"{what}, per step", fns, repeats, "us", steps)


if __name__ == "__main__":
    sys.exit(main())
