"""Top-view rendering of the OWMR: works headless (Pillow), a window only for ``"human"``.

Drawn in the world frame (x right, y up): the body (circle of radius D + 0.05 m,
a line from C towards wheel 1 shows theta), each castor's bracket F_i -> O_i and
wheel (a bar of length 2r along the wheel heading beta_i), the reference (goal
posture, or the reference path with the current reference posture), the path
so far, and an arrow at each F_i for the planar part of that wheel's internal
force f_cs (length 0.6 m * tanh(|f| / 20 N), so small forces stay visible and
large ones stay on screen). The view is fixed per episode and grows to keep the
robot in sight.
"""

from __future__ import annotations

import math

import numpy as np

from ..params import RobotParams
from ..references import SinusoidalReference

__all__ = ["Renderer"]

_BG = (250, 250, 250)
_GRID = (225, 225, 225)
_BODY = (70, 110, 180)
_WHEEL = (30, 30, 30)
_REF = (220, 120, 30)
_PATH = (60, 160, 90)
_FORCE = (200, 30, 30)


class Renderer:
    """Draws frames of shape (size, size, 3) uint8."""

    def __init__(self, p: RobotParams, dt: float, mode: str, size: int = 480) -> None:
        self.p, self.dt, self.mode, self.size = p, dt, mode, size
        self._view: tuple[float, float, float] | None = None  # centre x, y, half-width [m]
        self._ref_id: int | None = None
        self._ref_path: np.ndarray | None = None
        self._fig = None
        self._im = None

    def _setup(self, ref: SinusoidalReference, s: np.ndarray) -> None:
        T = 120.0
        ts = np.linspace(0.0, T, 400)
        pts = np.array([ref(t)[0][:2] for t in ts])
        self._ref_path = pts
        allp = np.vstack([pts, s[None, :2]])
        lo, hi = allp.min(0), allp.max(0)
        c = (lo + hi) / 2
        half = max(1.5, 0.6 * float(np.max(hi - lo)) + 0.5)
        self._view = (float(c[0]), float(c[1]), half)
        self._ref_id = id(ref)

    def _px(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cx, cy, h = self._view
        k = self.size / (2 * h)
        return (x - cx) * k + self.size / 2, self.size / 2 - (y - cy) * k

    def draw(
        self,
        s: np.ndarray,
        f_cs: np.ndarray,
        ref: SinusoidalReference,
        t: float,
        path: list[tuple[float, float]],
    ) -> np.ndarray:
        from PIL import Image, ImageDraw

        p = self.p
        if self._view is None or self._ref_id != id(ref):
            self._setup(ref, s)
        cx, cy, h = self._view
        if abs(s[0] - cx) > 0.9 * h or abs(s[1] - cy) > 0.9 * h:  # keep the robot in view
            self._view = (cx, cy, max(abs(s[0] - cx), abs(s[1] - cy)) / 0.8)
        cx, cy, h = self._view
        k = self.size / (2 * h)
        img = Image.new("RGB", (self.size, self.size), _BG)
        dr = ImageDraw.Draw(img)
        # 1 m grid
        for g in range(math.floor(cx - h), math.ceil(cx + h) + 1):
            X, _ = self._px(np.array(g, float), np.array(0.0))
            dr.line([(float(X), 0), (float(X), self.size)], fill=_GRID)
        for g in range(math.floor(cy - h), math.ceil(cy + h) + 1):
            _, Y = self._px(np.array(0.0), np.array(g, float))
            dr.line([(0, float(Y)), (self.size, float(Y))], fill=_GRID)
        # reference path and current reference posture
        X, Y = self._px(self._ref_path[:, 0], self._ref_path[:, 1])
        if np.ptp(self._ref_path, axis=0).max() > 1e-9:
            dr.line(list(zip(X.tolist(), Y.tolist(), strict=True)), fill=_REF, width=2)
        xr = ref(t)[0]
        rx, ry = self._px(np.array(xr[0]), np.array(xr[1]))
        rr = 6
        dr.ellipse([rx - rr, ry - rr, rx + rr, ry + rr], outline=_REF, width=2)
        hx, hy = self._px(
            np.array(xr[0] + 0.3 * math.cos(xr[2])), np.array(xr[1] + 0.3 * math.sin(xr[2]))
        )
        dr.line([(float(rx), float(ry)), (float(hx), float(hy))], fill=_REF, width=2)
        # path so far
        if len(path) > 1:
            P = np.asarray(path)
            X, Y = self._px(P[:, 0], P[:, 1])
            dr.line(list(zip(X.tolist(), Y.tolist(), strict=True)), fill=_PATH, width=2)
        # body
        x, y, th = float(s[0]), float(s[1]), float(s[2])
        R = (p.D + 0.05) * k
        bx, by = self._px(np.array(x), np.array(y))
        bx, by = float(bx), float(by)
        dr.ellipse([bx - R, by - R, bx + R, by + R], outline=_BODY, width=3)
        ang = p.alpha_arr + th
        Fx, Fy = x + p.D * np.cos(ang), y + p.D * np.sin(ang)
        fx1, fy1 = self._px(np.array(Fx[0]), np.array(Fy[0]))
        dr.line([(bx, by), (float(fx1), float(fy1))], fill=_BODY, width=3)
        # castors: bracket F_i -> O_i = F_i + d (cos beta, sin beta), wheel along beta
        eta = s[4 : 3 + 2 * p.n : 2]
        beta = ang + eta
        d_draw = max(p.d, 0.04)  # exaggerated so the steering offset is visible
        Ox, Oy = Fx + d_draw * np.cos(beta), Fy + d_draw * np.sin(beta)
        fw = f_cs.reshape(p.n, 3)
        for i in range(p.n):
            Fpx, Fpy = self._px(np.array(Fx[i]), np.array(Fy[i]))
            Opx, Opy = self._px(np.array(Ox[i]), np.array(Oy[i]))
            dr.line([(float(Fpx), float(Fpy)), (float(Opx), float(Opy))], fill=_WHEEL, width=2)
            ux, uy = math.cos(beta[i]) * p.r, math.sin(beta[i]) * p.r
            a1 = self._px(np.array(Ox[i] - ux), np.array(Oy[i] - uy))
            a2 = self._px(np.array(Ox[i] + ux), np.array(Oy[i] + uy))
            dr.line([(float(a1[0]), float(a1[1])), (float(a2[0]), float(a2[1]))],
                    fill=_WHEEL, width=6)  # fmt: skip
            fm = math.hypot(fw[i, 0], fw[i, 1])
            if fm > 1e-9:
                L = 0.6 * math.tanh(fm / 20.0)
                tx, ty = Fx[i] + L * fw[i, 0] / fm, Fy[i] + L * fw[i, 1] / fm
                self._arrow(dr, (Fx[i], Fy[i]), (tx, ty))
        return np.asarray(img, dtype=np.uint8)

    def _arrow(self, dr, a: tuple[float, float], b: tuple[float, float]) -> None:
        ax, ay = self._px(np.array(a[0]), np.array(a[1]))
        bx, by = self._px(np.array(b[0]), np.array(b[1]))
        ax, ay, bx, by = float(ax), float(ay), float(bx), float(by)
        dr.line([(ax, ay), (bx, by)], fill=_FORCE, width=2)
        L = math.hypot(bx - ax, by - ay)
        if L < 2:
            return
        ux, uy = (bx - ax) / L, (by - ay) / L
        hl = min(10.0, 0.4 * L)
        left = (bx - hl * ux + 0.5 * hl * uy, by - hl * uy - 0.5 * hl * ux)
        right = (bx - hl * ux - 0.5 * hl * uy, by - hl * uy + 0.5 * hl * ux)
        dr.polygon([(bx, by), left, right], fill=_FORCE)

    def show(self, frame: np.ndarray) -> None:
        """Show a frame in a matplotlib window (``render_mode="human"``).

        On a non-interactive backend (no display) the frame is drawn into the
        figure but no window opens.
        """
        import matplotlib
        import matplotlib.pyplot as plt

        if self._fig is None:
            self._fig, ax = plt.subplots(figsize=(5, 5))
            ax.set_axis_off()
            self._im = ax.imshow(frame)
        else:
            self._im.set_data(frame)
        interactive = matplotlib.get_backend().lower() not in ("agg", "pdf", "svg", "ps", "cairo")
        if interactive:
            plt.pause(self.dt)
        else:
            self._fig.canvas.draw()

    def close(self) -> None:
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None
