"""The search of tune-fdr's fit (tune.py): a cached objective over the runs, the F_dr
profile (scan over 0 .. the largest drive force, then Brent), the outer scans of the other
parameters with every local minimum refined, and the notes on bounds, flat surfaces and
valleys; `error_surface` for tune.png."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from scipy import optimize

if TYPE_CHECKING:
    from slipcli.evaluation.tune import Fit, RunProblem

SCALE_RANGE = 10.0  # torque scale searched over start / 10 .. start * 10
# |correlation| above this: the logs cannot tell the parameters apart (measured: constant
# speed 0.99997+, the stop-and-go run 0.9986, 30-60 s random runs 0.79-0.985)
MAX_CORRELATION = 0.9995
FLAT_CHANGE = 0.01  # RMSE changing < 1 % for a 10 % parameter change: the surface is flat
# Joint fits: the best RMSE (F_dr refitted) rising < 10x for a 10 % change of the other
# parameter leaves F_dr and it along a valley; on simulated 30 s runs such fits were off by
# 2-15 % in torque_scale and 10-50 % in F_dr, while those rising more were within 1.3 % / 4 %.
WEAK_RISE = 10.0
GRID_F, GRID_SCALE, GRID_SPEED = 16, 9, 7
SEED_SPAN = 0.1  # the affine seed's bracket: log gain +- 0.1 (about +- 10 %; _refine_1d)
SEARCH_XATOL = 1e-4  # Brent's final tolerance, relative: F_dr to 1e-4 max(1, F_dr) N
FDR, SPEED, SCALE = "fdr_n", "speed_coeff_ns_per_m", "torque_scale"
TURN = "turning_resistance_ns_per_rad"  # c in F_dr + c |yaw rate| (tune_turning.py)
UNITS = {FDR: "N", SPEED: "N s/m", SCALE: "", TURN: "N s/rad"}


class _Search:
    """Cached objective, the F_dr profile, and the outer scans."""

    def __init__(self, runs: list[RunProblem], names: tuple[str, ...], start: np.ndarray):
        self.runs, self.names, self.start = runs, names, start
        self.seen: dict[tuple[float, ...], float] = {}
        self.base_scale = runs[0].run.robot.plant.torque_scale

    def params(self, p: np.ndarray) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, p, strict=True)}

    def objective(self, p: np.ndarray) -> float:
        """Mean over runs of the mean squared error (each run weighs the same)."""
        key = tuple(float(v) for v in p)
        if key not in self.seen:
            q = self.params(p)
            self.seen[key] = float(np.mean([np.mean(r.residual(q) ** 2) for r in self.runs]))
        return self.seen[key]

    def scale_of(self, p: np.ndarray) -> float:
        return float(p[self.names.index(SCALE)]) if SCALE in self.names else self.base_scale

    def fdr_high(self, scale: float) -> float:
        """Above the largest drive force in the logs the estimator never moves: a plateau."""
        return max(max(r.run.drive_force_n(scale) for r in self.runs), 1e-3)

    def profile(self, rest: np.ndarray) -> tuple[float, np.ndarray]:
        """min over F_dr with the other parameters at `rest`: a scan over 0 .. the largest
        drive force, then Brent inside the best scan point's bracket."""

        def full(f: float) -> np.ndarray:
            return np.concatenate([[f], rest])

        grid = np.linspace(0.0, self.fdr_high(self.scale_of(full(0.0))), GRID_F)
        values = [self.objective(full(f)) for f in grid]
        i = int(np.argmin(values))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, GRID_F - 1)]
        res = optimize.minimize_scalar(
            lambda f: self.objective(full(f)),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": SEARCH_XATOL * max(1.0, grid[i])},
        )
        best = full(float(res.x)) if res.fun < values[i] else full(float(grid[i]))
        return self.objective(best), best

    def axis(self, name: str) -> tuple[np.ndarray, Callable[[float], float]]:
        """Scan grid of an outer parameter in search coordinates, and the map back."""
        i = self.names.index(name)
        if name == SCALE:  # a gain: a log grid around the start
            c, span = float(np.log(self.start[i])), float(np.log(SCALE_RANGE))
            return np.linspace(c - span, c + span, GRID_SCALE), lambda u: float(np.exp(u))
        # b of F_dr = a + b|V| (c of + c |Omega|): 0 .. what alone would balance the largest
        # drive force at the top speed of the references (the wheels' top yaw rate).
        if name == TURN:
            top = max(max(r.run.top_yaw_rate_rad_s() for r in self.runs), 0.05)
        else:
            top = max(max(r.top_speed_mps for r in self.runs), 0.05)
        high = self.fdr_high(self.scale_of(self.start)) / top
        return np.linspace(0.0, high, GRID_SPEED), lambda u: max(float(u), 0.0)

    def run(self) -> np.ndarray:
        """The global optimum: profile in F_dr, scanned and refined over the rest."""
        outer = self.names[1:]
        if not outer:
            return self.profile(np.zeros(0))[1]
        axes = [self.axis(n) for n in outer]

        def decode(u: np.ndarray) -> np.ndarray:
            return np.array([to(v) for v, (_, to) in zip(u, axes, strict=True)])

        def prof(u: np.ndarray) -> float:
            return self.profile(decode(u))[0]

        mesh = np.meshgrid(*[a[0] for a in axes], indexing="ij")
        cells = np.stack([m.ravel() for m in mesh], axis=1)
        scores = [prof(c) for c in cells]
        cell = cells[int(np.argmin(scores))]
        step = np.array([a[0][1] - a[0][0] for a in axes])
        if len(outer) == 1:
            seed = gain_seed(self.runs, self.base_scale) if outer[0] == SCALE else None
            return self._refine_1d(axes[0], np.asarray(scores), prof, decode, seed)
        else:
            simplex = np.vstack([cell, cell + np.diag(step / 2)])
            res = optimize.minimize(
                prof,
                cell,
                method="Nelder-Mead",
                options={"initial_simplex": simplex, "xatol": 1e-4, "maxfev": 80},
            )
            u = res.x
        candidates = [self.profile(decode(u)), self.profile(decode(cell))]
        return min(candidates, key=lambda c: c[0])[1]

    def _refine_1d(self, axis, scores: np.ndarray, prof, decode, seed=None) -> np.ndarray:
        """Brent inside the best scan point's bracket and around the affine seed
        (`gain_seed`); the lowest of them and the scan point wins. The truth's basin in the
        gain is narrow against the scan's 1.78x steps (the profile's RMSE V-shaped, +-3-9 %
        wide, plateaus beside it), so it can fall between two grid points (seed 818: the
        profile 1.50 and 0.45 m rms at 1.0 and 1.78, 0.17 m between, the scan's minimum
        0.41 m at 5.6), and Brent over the 3.2x bracket that holds it can end on a plateau's
        local minimum (seeds 809, 827, 831 of bench_tune --coverage: 96-365 mm rms where the
        truth's basin is 4-29 mm). The seed was 1-4 % off the truth there, inside the basin,
        while its own profile can be above the scan point's (827: 172 against 96 mm). Its
        bracket (+-SEED_SPAN) costs as much as the wide Brent, so it is searched when the
        profile at the seed and +-SEED_SPAN / 2, or the parabola's minimum through them (the
        MSE of a basin is quadratic: `_vertex_mse`), is below the best found; not when F_dr's
        profile at the seed sits on a bound (on the 10-minute bench log the seed is 31 % off,
        where the best F_dr is 0 N: the drive there never matches the reference)."""
        grid = axis[0]
        n, step = grid.size, grid[1] - grid[0]
        i = int(np.argmin(scores))
        wide = (grid[max(i - 1, 0)], grid[min(i + 1, n - 1)])

        def brent(bounds: tuple[float, float]) -> tuple[float, float]:
            res = optimize.minimize_scalar(
                lambda u: prof(np.array([u])),
                bounds=bounds,
                method="bounded",
                options={"xatol": 1e-4 * step},
            )
            return float(res.fun), float(res.x)

        found = [(float(scores[i]), float(grid[i])), brent(wide)]  # (mse, u)
        if seed is not None and grid[0] < np.log(seed) < grid[-1]:
            u = float(np.log(seed))
            at_seed, p = self.profile(decode(np.array([u])))
            if 0.0 < p[0] < self.fdr_high(self.scale_of(p)):  # F_dr on a bound: no basin
                m = [
                    prof(np.array([u - SEED_SPAN / 2])),
                    at_seed,
                    prof(np.array([u + SEED_SPAN / 2])),
                ]
                if min(*m, _vertex_mse(m)) < min(found)[0]:  # a deeper basin around the seed
                    near = (max(grid[0], u - SEED_SPAN), min(grid[-1], u + SEED_SPAN))
                    found.append(brent(near))
        _, u = min(found)
        return self.profile(decode(np.array([u])))[1]


def _vertex_mse(m: list[float]) -> float:
    """The minimum of the parabola through MSEs m at u - h, u, u + h when it is a basin's
    (MSE = a + k (u - u*)^2, a >= 0, k > 0, u* within u +- 2h), else inf."""
    curve = m[0] - 2 * m[1] + m[2]
    if curve <= 0:
        return np.inf
    t = (m[0] - m[2]) / (2 * curve)  # the vertex, in steps h from u
    low = m[1] - curve * t**2 / 2
    return low if low >= 0 and abs(t) <= 2 else np.inf


def _integrate_moving(f: np.ndarray, moving: np.ndarray, dt: float) -> np.ndarray:
    """x of x'' = f while `moving`, x' = 0 (reset) at rest; x carries across rests."""
    c = np.cumsum(np.where(moving, f, 0.0)) * dt
    last_rest = np.maximum.accumulate(np.where(moving, 0, np.arange(f.size)))
    v = np.where(moving, c - c[last_rest], 0.0)
    return np.cumsum(v) * dt


def gain_seed(runs: list[RunProblem], scale0: float) -> float | None:
    """The affine model's gain (`affine_fit` of `runs` from the gain scale0 [-]), or None."""
    coef = affine_fit(runs, scale0)
    return None if coef is None else float(coef[0])


def affine_fit(runs: list[RunProblem], scale0: float) -> np.ndarray | None:
    """A first guess of the torque gain from the affine model: while the wheels turn,
    M V' = s A + B - F_dr (A the force per unit gain, B the rest of sum F_x_hat, both from
    the observer at two gains), V = 0 at rest; positions are then linear in (s, F_dr), and
    least squares on the references gives s (no rest rules, no parking: a seed for the
    search, not a fit). None for VO-fused drifts or a singular design. runs: the runs;
    scale0: the starting gain [-].
    """
    rows, rhs = [], []
    for r in runs:
        if r.kind == "drift":
            return None
        run = r.run
        lo, hi = run.problem(scale0), run.problem(2.0 * scale0)
        per_gain = (hi.force_sum_n - lo.force_sum_n) / scale0
        rest = lo.force_sum_n - scale0 * per_gain
        moving = np.abs(lo.wheel_speed_mps) > max(lo.still_mps, 1e-3)
        m, dt = lo.mass_kg, lo.dt_s
        xa = _integrate_moving(per_gain / m, moving, dt)[r.index]
        xb = _integrate_moving(rest / m, moving, dt)[r.index]
        x1 = _integrate_moving(np.ones(moving.size) / m, moving, dt)[r.index]
        y = r.ref_x_m - r.ref_x_m[0] - (xb - xb[0])
        rows.append(np.column_stack([xa - xa[0], -(x1 - x1[0])]) / np.sqrt(y.size))
        rhs.append(y / np.sqrt(y.size))
    design, target = np.concatenate(rows), np.concatenate(rhs)
    coef, *_ = np.linalg.lstsq(design, target, rcond=None)
    return coef if np.all(np.isfinite(coef)) and coef[0] > 0 else None


def _label(name: str, value: float) -> str:
    return f"{name} = {value:.4g}{(' ' + UNITS[name]) if UNITS[name] else ''}"


def _bound_notes(search: _Search, best: np.ndarray) -> list[str]:
    notes = []
    names = search.names
    high = search.fdr_high(search.scale_of(best))
    if best[0] <= 1e-3 * high:
        notes.append(f"{_label(FDR, best[0])} sits on its lower bound 0 N")
    elif best[0] >= (1 - 1e-3) * high:
        notes.append(
            f"{_label(FDR, best[0])} sits on the largest drive force in the logs: the estimator"
            " never moves there (a plateau of the error)"
        )
    for n in names[1:]:
        grid, to = search.axis(n)
        i = names.index(n)
        lo, hi = to(grid[0]), to(grid[-1])
        if best[i] <= lo * (1 + 1e-3) + 1e-9 or best[i] >= hi * (1 - 1e-3):
            notes.append(
                f"{_label(n, best[i])} sits on a bound of its search range {lo:.4g} .. {hi:.4g}"
            )
    return notes


def _flat_notes(search: _Search, best: np.ndarray) -> list[str]:
    """Say so when a 10 % change of a parameter changes the RMSE by less than 1 %."""
    notes = []
    floor = {FDR: 0.5, SPEED: 1.0, SCALE: 0.01, TURN: 1.0}
    rmse = np.sqrt(search.objective(best))
    for i, n in enumerate(search.names):
        h = max(0.1 * abs(best[i]), floor[n])
        rises = []
        for sign in (1, -1):
            q = best.copy()
            q[i] = max(q[i] + sign * h, 0.0)
            rises.append(np.sqrt(search.objective(q)) - rmse)
        if max(rises) < FLAT_CHANGE * max(rmse, 1e-9):
            notes.append(
                f"the error is flat in {n}: changing it by {h:.3g} changes the RMSE by less than"
                f" {100 * FLAT_CHANGE:g} %; the logs do not determine it"
            )
    return notes


def _valley_notes(search: _Search, best: np.ndarray) -> list[str]:
    """Joint fits: how much the best RMSE (F_dr refitted) rises when the other parameter
    moves by 10 %; say so when the valley along which they trade is nearly flat."""
    notes = []
    rmse = np.sqrt(search.objective(best))
    for i, n in enumerate(search.names[1:], start=1):
        h = 0.1 * best[i] if n == SCALE else max(0.1 * best[i], 1.0)
        rises = []
        for sign in (1, -1):
            rest = best[1:].copy()
            rest[i - 1] = max(best[i] + sign * h, 1e-9 if n == SCALE else 0.0)
            rises.append(np.sqrt(search.profile(rest)[0]) / max(rmse, 1e-12) - 1.0)
        if min(rises) < WEAK_RISE:
            notes.append(
                f"{n} is weakly determined: changing it by {h:.3g} (F_dr refitted) raises the"
                f" RMSE only {100 * min(rises):.0f} %; expect errors of several % in {n} and"
                " more in F_dr; use longer logs with more starts, stops and speed changes"
            )
    return notes


def error_surface(runs: list[RunProblem], result: Fit, points: int = 11):
    """RMSE (all runs) around the optimum `result`, for the plot: over F_dr (a) alone, or over
    F_dr and the second fitted parameter (torque_scale if fitted), the others at the fit;
    `points` per axis.

    Returns (names, axes, rmse): one axis and a curve, or two axes and a grid [y, x].
    """
    search = _Search(runs, result.names, result.params)
    p = result.params

    def span(i: int) -> np.ndarray:
        width = result.high[i] - result.low[i]
        floor = {FDR: 0.3, SPEED: 1.0, SCALE: 0.02, TURN: 1.0}[result.names[i]]
        s = max(2 * width, floor, 0.05 * abs(p[i])) if np.isfinite(width) else 0.2 * abs(p[i])
        s = max(s, floor)
        return np.linspace(max(p[i] - s, 0.0), p[i] + s, points)

    xs = span(0)
    if p.size == 1:
        curve = np.array([np.sqrt(search.objective(np.array([x]))) for x in xs])
        return (FDR,), (xs,), curve
    j = result.names.index(SCALE) if SCALE in result.names else 1
    ys = span(j)
    grid = np.empty((ys.size, xs.size))
    for a, y in enumerate(ys):
        for b, x in enumerate(xs):
            q = p.copy()
            q[0], q[j] = x, y
            grid[a, b] = np.sqrt(search.objective(q))
    return (FDR, result.names[j]), (xs, ys), grid
