"""Plots like the paper's Figs. 7-9: one function per panel, each drawing on a given `ax`.

A long log is drawn as its min/max envelope (`_envelope`): per bucket of samples, the
smallest and the largest value, in time order. With ENVELOPE_BUCKETS buckets (more than
the panels' width in pixels) the drawn line covers the same pixels as all samples would,
including short peaks that a plain stride would skip, at a fraction of the drawing time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from slipcli.data import Aligned
from slipcli.errors import printable
from slipcli.estimation.run import Estimate

DPI = 90  # every PNG is written at this resolution
SMALL_PT = 8  # the smallest text (legends, notes): 10 px at DPI, readable at the written size
ENVELOPE_BUCKETS = 1500  # per line; a panel is about 700 px wide at the saved size
MAX_PATH_POINTS = 20_000


def _envelope(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced to each bucket's minimum and maximum, in time order (drawing only)."""
    n = y.size
    size = n // ENVELOPE_BUCKETS
    if size < 3:
        return t, y
    whole = ENVELOPE_BUCKETS * size
    blocks = y[:whole].reshape(ENVELOPE_BUCKETS, size)
    base = np.arange(ENVELOPE_BUCKETS) * size
    low, high = base + np.argmin(blocks, axis=1), base + np.argmax(blocks, axis=1)
    index = np.concatenate([np.sort(np.stack([low, high], axis=1), axis=1).ravel(),
                            np.arange(whole, n)])  # fmt: skip
    return t[index], y[index]


def _line(ax, t: np.ndarray, y: np.ndarray, *args, **kwargs) -> None:
    ax.plot(*_envelope(t, y), *args, **kwargs)


def _subplots(*grid: int, figsize: tuple[float, float], **kwargs):
    """A figure drawn by Agg (the PNG files) and its axes, like `pyplot.subplots`.

    No pyplot: importing slipcli selects no backend and registers no figure, so a user's own
    matplotlib session is untouched and a machine without a display needs no setting."""
    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(*grid, **kwargs)


def _tight_layout(fig: Figure) -> None:
    """`fig.tight_layout()`, then no layout engine: the placeholder engine it leaves makes
    `savefig` draw the whole figure once more (without rendering) before drawing it."""
    fig.tight_layout()
    fig.set_layout_engine(None)


def _release(fig: Figure) -> None:
    """Drop the drawn data of a saved figure now: its lines and collections (each holds a
    copy of what it draws: megabytes for a long log's tune curves and paths) taken off
    their axes and freed; the rest of the figure waits for the garbage collector.
    `fig.clear()` did the same in 40 ms for overview.png, resetting every axis it then
    threw away; this takes under 1 ms."""
    for ax in fig.axes:
        for artist in [*ax.lines, *ax.collections]:
            artist.remove()


def _stride(n: int) -> int:
    """Every k-th point of a top-down path (2-D: no envelope), at most MAX_PATH_POINTS."""
    return max(1, n // MAX_PATH_POINTS)


def plot_velocity(ax, est: Estimate, truth: dict[str, np.ndarray]) -> None:
    """Velocity panel on `ax`: the estimate `est`, wheel odometry and the `truth` (if any,
    on est's time base).
    """
    t = est.time_s
    _line(ax, t, est.v_wo_mps, color="tab:red", lw=0.8, label="wheel odometry V_w")
    _line(ax, t, est.v_mps, color="tab:blue", lw=1.0, label=f"estimate ({est.method.value})")
    if "v_mps" in truth:
        _line(ax, t, truth["v_mps"], color="k", lw=0.8, ls="--", label="truth")
    ax.set_ylabel("velocity [m/s]")


def plot_slip(ax, est: Estimate, truth: dict[str, np.ndarray]) -> None:
    """Slip ratio panel on `ax`: both wheels of the estimate `est`, and the `truth` (if any,
    on est's time base).
    """
    t = est.time_s
    _line(ax, t, est.slip_l, color="tab:blue", lw=0.8, label="estimate left")
    _line(ax, t, est.slip_r, color="tab:cyan", lw=0.8, label="estimate right")
    if "slip_l" in truth:
        _line(ax, t, truth["slip_l"], color="k", lw=0.8, ls="--", label="truth left")
    ax.set_ylim(-1.05, 1.05)
    ax.set_ylabel("slip ratio [-]")


def plot_position(ax, est: Estimate, truth: dict[str, np.ndarray], aligned: Aligned) -> None:
    """Position panel on `ax`: the estimate `est`, wheel odometry, the VO poses of `aligned`
    and the `truth` (if any, on est's time base).
    """
    t = est.time_s
    _line(ax, t, est.x_wo_m, color="tab:red", lw=0.8, label="wheel odometry")
    _line(ax, t, est.x_m, color="tab:blue", lw=1.0, label="estimate")
    if "x_m" in truth:
        _line(ax, t, truth["x_m"], color="k", lw=0.8, ls="--", label="truth")
    vo = aligned.vo
    if vo is not None and vo.time_s.size:
        k0 = est.start_index
        anchor = (
            np.interp(vo.time_s[0], est.time_s, est.x_m) if vo.time_s[0] >= est.time_s[k0] else 0
        )
        # small hollow markers under the lines, so VO does not hide the estimate
        ax.plot(
            vo.time_s,
            est.vo_along_m(vo) + anchor,
            "o",
            ms=3,
            mfc="none",
            mec="tab:green",
            mew=0.6,
            zorder=1,
            label="VO",
        )
    ax.set_ylabel("position [m]")


def _scale_to(ax, main: np.ndarray, other: np.ndarray, other_name: str, unit: str) -> None:
    """y-limits that show `main`; if `other` is far larger it is clipped, with a note."""
    top = float(np.nanmax(np.abs(main))) if main.size else 0.0
    rest = float(np.nanmax(np.abs(other))) if other.size else 0.0
    if top > 0 and rest > 3 * top:
        ax.set_ylim(-1.3 * top, 1.3 * top)
        ax.text(
            0.01,
            0.97,
            f"{other_name} off scale (max |error| {rest:.3g} {unit})",
            transform=ax.transAxes,
            va="top",
            fontsize=SMALL_PT,
            color="tab:red",
            bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1.5},
            zorder=5,  # over the clipped line it describes
        )


def plot_error(ax, est: Estimate, truth: dict[str, np.ndarray], intervals: dict) -> None:
    """Position error vs truth (else drift per VO interval), scaled to the estimate's, on `ax`.

    est: the estimate; truth: truth signals on its time base (x [m]); intervals: the drift
    per VO interval (metrics.vo_interval_errors).
    """
    if "x_m" in truth:
        t = est.time_s
        wo, mine = est.x_wo_m - truth["x_m"], est.x_m - truth["x_m"]
        _line(ax, t, wo, color="tab:red", lw=0.8, label="wheel odometry")
        _line(ax, t, mine, color="tab:blue", lw=1.0, label="estimate")
        _scale_to(ax, mine, wo, "wheel odometry", "m")
        ax.set_ylabel("position error [m]")
    elif intervals:
        wo, mine = intervals["wheel_odometry"], intervals["estimate"]
        ax.plot(intervals["time_s"], wo, "o", ms=4, color="tab:red", label="wheel odometry")
        ax.plot(intervals["time_s"], mine, "o", ms=4, color="tab:blue", label="estimate")
        _scale_to(ax, mine, wo, "wheel odometry", "m")
        ax.set_ylabel("drift per VO interval [m]")
    else:
        ax.text(0.5, 0.5, "no truth or VO to compare with", ha="center", transform=ax.transAxes)
    ax.axhline(0.0, color="0.6", lw=0.5)


def plot_fdr(ax, est: Estimate, truth: dict[str, np.ndarray]) -> None:
    """F_dr panel on `ax`: the estimate `est`'s F_dr_hat, its VO updates and the `truth`
    (if any, on est's time base).
    """
    _line(ax, est.time_s, est.fdr_n, color="tab:blue", lw=1.0, label="F_dr_hat")
    if "fdr_n" in truth:
        _line(ax, est.time_s, truth["fdr_n"], color="k", lw=0.6, ls="--", label="truth")
    ax.set_ylabel("F_dr [N]")
    ax.set_xlabel("time [s]")


def overview_figure(
    est: Estimate,
    aligned: Aligned,
    truth: dict[str, np.ndarray],
    intervals: dict,
    path: Path,
    health_note: str | None = None,
) -> None:
    """Five stacked panels (velocity, slip, position, error, F_dr) of the estimate `est` of
    the log `aligned`, with `truth` (on est's time base) and `intervals`
    (metrics.vo_interval_errors), saved as the PNG `path`.

    `health_note` (a failed health check) is printed in red over the figure.
    """
    fig, axes = _subplots(5, 1, figsize=(9, 12), sharex=True)
    try:
        plot_velocity(axes[0], est, truth)
        plot_slip(axes[1], est, truth)
        plot_position(axes[2], est, truth, aligned)
        plot_error(axes[3], est, truth, intervals)
        plot_fdr(axes[4], est, truth)
        for ax in axes:
            ax.grid(True, lw=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc="best", fontsize=SMALL_PT)
        axes[0].set_title(f"{Path(aligned.source).name}: Estimation {est.method.value}")
        _tight_layout(fig)
        if health_note:
            fig.subplots_adjust(top=0.94)
            fig.text(0.5, 0.985, health_note, color="red", ha="center", va="top", fontsize=9)
        fig.savefig(path, dpi=DPI)
    finally:
        _release(fig)


def tune_figure(surface, fitted, errors, path: Path) -> None:
    """The error surface around the optimum (a curve over F_dr, or a map over F_dr and the
    second fitted parameter), and each run's position error with the fitted values.

    surface: `tune.error_surface`; fitted: the fitted values; errors: each run's position
    error; path: the PNG written.
    """
    names, axes, rmse = surface
    fig, (top, bottom) = _subplots(2, 1, figsize=(9, 8))
    try:
        label = {
            "fdr_n": "a of F_dr = a + b|V| [N]"
            if "speed_coeff_ns_per_m" in fitted.names
            else "F_dr [N]",
            "speed_coeff_ns_per_m": "b of F_dr = a + b|V| [N s/m]",
            "torque_scale": "torque_scale [-]",
            "turning_resistance_ns_per_rad": "c of F_dr + c |yaw rate| [N s/rad]",
        }
        if len(axes) == 1:
            top.plot(axes[0], rmse, "b.-", lw=1)
            top.axvline(fitted.params[0], color="k", lw=0.8)
            top.axvspan(fitted.low[0], fitted.high[0], color="0.85", label="95 % interval")
            top.set_ylabel("position RMSE, all runs [m]")
            top.legend(fontsize=SMALL_PT)
        else:
            j = fitted.names.index(names[1])
            levels = np.quantile(rmse, np.linspace(0, 1, 15))
            mesh = top.contourf(axes[0], axes[1], rmse, levels=np.unique(levels), cmap="viridis")
            fig.colorbar(mesh, ax=top, label="position RMSE, all runs [m]")
            top.plot(fitted.params[0], fitted.params[j], "r+", ms=12, label="fit")
            top.plot(
                [fitted.low[0], fitted.high[0], fitted.high[0], fitted.low[0], fitted.low[0]],
                [fitted.low[j], fitted.low[j], fitted.high[j], fitted.high[j], fitted.low[j]],
                "r-",
                lw=0.8,
                label="95 % intervals",
            )
            top.set_ylabel(label[names[1]])
            top.legend(fontsize=SMALL_PT)
        top.set_xlabel(label["fdr_n"])
        for t, err, name in errors:
            bottom.plot(t, err, lw=0.8, label=Path(name).name)
        bottom.axhline(0.0, color="0.6", lw=0.5)
        bottom.set_xlabel("time [s]")
        bottom.set_ylabel("position error with fit [m]")
        bottom.legend(fontsize=SMALL_PT)
        for ax in (top, bottom):
            ax.grid(True, lw=0.3)
        _tight_layout(fig)
        fig.savefig(path, dpi=DPI)
    finally:
        _release(fig)


def plot_path(
    ax,
    est: Estimate,
    aligned: Aligned,
    truth: dict[str, np.ndarray] | None,
    wheels: tuple[np.ndarray, np.ndarray],
) -> None:
    """Top-down path (y over x, equal axes) on `ax`: the estimate `est`, wheel odometry
    (`wheels`: x, y [m]), the VO poses of `aligned`, the truth (x, y [m], or None).
    """
    pl = est.planar
    s = slice(None, None, _stride(est.time_s.size))
    ax.plot(wheels[0][s], wheels[1][s], color="tab:red", lw=0.8, label="wheel odometry")
    ax.plot(pl.x_m[s], pl.y_m[s], color="tab:blue", lw=1.0, label=f"estimate ({est.method.value})")
    if truth is not None:
        ax.plot(truth["x_m"][s], truth["y_m"][s], color="k", lw=0.8, ls="--", label="truth")
    vo = aligned.vo
    if vo is not None and vo.time_s.size:
        ax.plot(vo.x_m, vo.y_m, "o", ms=3, mfc="none", mec="tab:green", mew=0.6, zorder=1)
        ax.lines[-1].set_label("VO")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def path_figure(
    est: Estimate,
    aligned: Aligned,
    truth: dict[str, np.ndarray] | None,
    wheels: tuple[np.ndarray, np.ndarray],
    path: Path,
) -> None:
    """The top-down path alone (`plot_path` of `est`, `aligned`, `truth`, and
    `wheels`: x, y [m]), saved as the PNG `path` (path.png).
    """
    fig, ax = _subplots(figsize=(7, 7))
    try:
        plot_path(ax, est, aligned, truth, wheels)
        ax.grid(True, lw=0.3)
        ax.legend(loc="best", fontsize=SMALL_PT)
        ax.set_title(f"{Path(aligned.source).name}: path, Estimation {est.method.value}")
        _tight_layout(fig)
        fig.savefig(path, dpi=DPI)
    finally:
        _release(fig)


METHOD_COLORS = {"A": "tab:orange", "B": "tab:blue", "kalman": "tab:purple", "smoothed": "tab:cyan"}


def summary_figure(rows: list[dict], path: Path) -> None:
    """`batch`'s summary.png, like evo_res: per run, each method's position rmse (bars) beside
    its best fair baseline's (black diamond) and plain wheel odometry's (grey cross), on a
    log axis so that wheel odometry does not flatten the rest. Reference: the truth, or the
    withheld VO poses (`--holdout-vo`); runs without either are listed as not scored.
    rows: the summary's rows; path: the PNG written.
    """
    scored = [r for r in rows if r.get("rmse_m") is not None and np.isfinite(r["rmse_m"])]
    runs = list(dict.fromkeys(r["run"] for r in rows))
    methods = list(dict.fromkeys(r["method"] for r in scored)) or ["-"]
    height = 0.8 / len(methods)  # one bar per method, the group 0.8 of a run's row
    fig, ax = _subplots(figsize=(9, 1.8 + max(1, len(runs)) * (0.3 + 0.25 * len(methods))))
    try:
        for j, method in enumerate(methods):
            mine = {r["run"]: r for r in scored if r["method"] == method}
            y = np.array([i for i, run in enumerate(runs) if run in mine], dtype=float)
            y += (j - (len(methods) - 1) / 2) * height
            picked = [mine[run] for run in runs if run in mine]
            if not picked:
                continue
            color = METHOD_COLORS.get(method, "tab:gray")
            ax.barh(y, [r["rmse_m"] for r in picked], height=height * 0.9, color=color,
                    label=f"{method}")  # fmt: skip
            base = [(yy, r["baseline_rmse_m"]) for yy, r in zip(y, picked, strict=True)
                    if r.get("baseline_rmse_m") is not None]  # fmt: skip
            if base:
                ax.plot(*zip(*[(b, yy) for yy, b in base], strict=True), "D", color="k", ms=4,
                        label="best fair baseline" if j == 0 else None)  # fmt: skip
            wo = [(r["wo_rmse_m"], yy) for yy, r in zip(y, picked, strict=True)
                  if r.get("wo_rmse_m") is not None]  # fmt: skip
            if wo:
                ax.plot(*zip(*wo, strict=True), "x", color="0.45", ms=5,
                        label="wheel odometry" if j == 0 else None)  # fmt: skip
        labels = [printable(run) if any(r["run"] == run for r in scored)
                  else f"{printable(run)} (not scored)" for run in runs]  # fmt: skip
        ax.set_yticks(range(len(runs)), labels, fontsize=8)
        ax.invert_yaxis()
        if scored:
            ax.set_xscale("log")
            keys = ("rmse_m", "baseline_rmse_m", "wo_rmse_m")
            values = [r[k] for r in scored for k in keys if r.get(k) is not None and r[k] > 0]
            ax.set_xlim(min(values) / 2, max(values) * 1.5)  # bars from 0 start at the edge
            ax.legend(fontsize=SMALL_PT, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        else:
            ax.text(0.5, 0.5, "no run has truth or withheld VO poses", ha="center",
                    transform=ax.transAxes)  # fmt: skip
        ax.set_xlabel("position rmse [m] (log scale): vs truth, else at withheld VO poses")
        ax.grid(True, axis="x", which="both", lw=0.3)
        ax.set_title("slipcli batch: position rmse per run, by method")
        _tight_layout(fig)
        fig.savefig(path, dpi=DPI)
    finally:
        _release(fig)
