"""``owmr bench`` rows of the plant: ``forward_dynamics``, ``plant_step`` and
``PlantStepper``, numpy reference and numba fast path, one robot and batches."""

from __future__ import annotations

import numpy as np

from owmr_gym import backend as bk
from owmr_gym.dynamics import forward_dynamics
from owmr_gym.envs._registration import V0_KWARGS
from owmr_gym.integrate import PlantStepper, plant_step
from owmr_gym.params import RobotParams
from owmr_gym.scenarios import regulation_start

from .timing import Row, median_rate

__all__ = ["V0_INTEGRATION", "bench_inputs", "plant_rows"]

#: (method, substeps) of the v0 envs
V0_INTEGRATION = (V0_KWARGS["integrator"], V0_KWARGS["substeps"])


def bench_inputs(p: RobotParams, batch: int | None, seed: int = 0):
    """A state near the regulation start and a random torque: (2n+6,), (2n,) for
    ``batch=None``, else (batch, 2n+6), (batch, 2n)."""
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
    p = RobotParams()
    rows: list[Row] = []
    for be in backends:
        if be == "numba" and not bk.numba_available():
            rows.append(Row("plant evaluation", "numba", note="n/a (numba not installed)"))
            continue
        for b in sizes:
            s, tau = bench_inputs(p, None if b == 1 else b)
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
            s, tau = bench_inputs(p, None if b == 1 else b)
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
            big = [b for b in sizes if b >= bk.get_parallel_min_batch()]
            old = bk.get_parallel()
            try:
                bk.set_parallel(True)
                for b in big:
                    s, tau = bench_inputs(p, b)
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
        s, tau = bench_inputs(p, None)
        integrations = [(method, substeps)]
        if V0_INTEGRATION != (method, substeps):
            integrations.append(V0_INTEGRATION)
        for meth, sub in integrations:
            st = PlantStepper(p, dt, sub, "full", "deadzone", backend=be, method=meth)
            r = median_rate(lambda st=st, s=s, tau=tau: st(s, tau), 1, repeats, min_time)
            cfg = f"{be}, B=1, dt={dt:g}, {meth}, substeps={sub}"
            rows.append(Row("control step (PlantStepper)", cfg, r, "steps/s", r / pend, "design"))
    return rows
