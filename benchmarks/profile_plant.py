"""Where the time of one control step goes: cProfile of ``plant_step`` per backend.

    python benchmarks/profile_plant.py            # one robot and B = 1024
    python benchmarks/profile_plant.py --top 8

The numpy backend is the code path as it was before the fast path (it is kept
unchanged as the reference); the numba backend is the fast path. Per-call
times are wall-clock means over the profiled loop (without the profiler for
the "us/call" figure).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from agents.bench.plant import bench_inputs
from owmr_gym import RobotParams, plant_step


def profile(backend: str, batch: int | None, calls: int, top: int, dt: float, substeps: int) -> str:
    p = RobotParams()
    s, tau = bench_inputs(p, batch)

    def loop(k):
        for _ in range(k):
            plant_step(s, tau, p, dt, substeps, "full", "deadzone", backend=backend)

    loop(2)  # warm-up / JIT
    t0 = time.perf_counter()
    loop(calls)
    per = (time.perf_counter() - t0) / calls
    pr = cProfile.Profile()
    pr.enable()
    loop(calls)
    pr.disable()
    buf = io.StringIO()
    st = pstats.Stats(pr, stream=buf).sort_stats("tottime")
    st.print_stats(top)
    b = 1 if batch is None else batch
    head = (
        f"## backend={backend}, B={b}, dt={dt:g}, substeps={substeps}: "
        f"{per * 1e6:.1f} us per plant_step call, {per / b * 1e6:.2f} us per robot-step"
    )
    lines = [ln for ln in buf.getvalue().splitlines() if ln.strip()]
    keep = [ln for ln in lines if "ncalls" in ln or ("(" in ln and ":" in ln) or "{" in ln]
    return head + "\n" + "\n".join(keep)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=6)
    ap.add_argument("--dt", type=float, default=0.02)
    ap.add_argument("--substeps", type=int, default=10)
    a = ap.parse_args()
    for backend, batch, calls in [
        ("numpy", None, 200), ("numba", None, 20000), ("numpy", 1024, 10), ("numba", 1024, 200),
    ]:  # fmt: skip
        print(profile(backend, batch, calls, a.top, a.dt, a.substeps))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
