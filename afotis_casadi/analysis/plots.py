"""Figures of a closed-loop run: ``*_plot(result)`` draws, it never simulates (python-control style)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..model.names import ATTITUDE, CHANNELS, INPUT_NAMES, POSITION  # noqa: E402

_LABEL = {"x": "x [m]", "y": "y [m]", "z": "z [m]", "phi": "φ [rad]", "theta": "θ [rad]", "psi": "ψ [rad]"}


def _reference_of(ch):
    return {"x": "x_d", "y": "y_d", "z": "z_d", "psi": "psi_d", "phi": "phi_ref", "theta": "theta_ref"}[ch]


def _runs(result):
    """``{label: result}`` from one result (labelled by its controller) or a mapping of them (overlaid)."""
    if isinstance(result, dict):
        return result
    return {result.info.get("controller", ""): result}


def _title(runs, what):
    first = next(iter(runs.values()))
    names = ", ".join(runs) if len(runs) > 1 else first.info.get("controller")
    return f"{what} — {names}" if what else f"{names} — {first.info.get('reference')}"


def legend_above(ax, ncol, fontsize=8):
    """The legend in a row above ``ax``, outside the data: it hides no curve, and matplotlib's ``"best"``
    placement, which tests every point of every line (seconds over 155,000-step runs), is not needed."""
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=ncol, fontsize=fontsize, frameon=False,
              borderaxespad=0.2)


def states_plot(result, channels=POSITION + ("psi",), title=None):
    """Each state of ``channels`` against its reference.

    Parameters
    ----------
    result : SimulationResult or dict
        A run, or ``{label: run}`` to overlay several (the dashed reference is the first run's: for φ, θ its
        command-filter output).
    channels : sequence of str
        The states drawn, one axis each.
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    runs = _runs(result)
    first = next(iter(runs.values()))
    fig, axes = plt.subplots(len(channels), 1, sharex=True, figsize=(9, 2.0 * len(channels)), layout="constrained")
    for ax, ch in zip(np.atleast_1d(axes), channels):
        ref = _reference_of(ch)
        ax.plot(first.t, first[ref], "k--", lw=1, label="reference" if ref.endswith("_d") else
                f"command ({next(iter(runs))})")
        for label, r in runs.items():
            ax.plot(r.t, r[ch], lw=1.0, label=label)
        ax.set_ylabel(_LABEL[ch])
        ax.grid(alpha=0.3)
    legend_above(np.atleast_1d(axes)[0], ncol=5)
    np.atleast_1d(axes)[-1].set_xlabel("t [s]")
    fig.suptitle(title or _title(runs, ""))
    return fig


def attitude_plot(result):
    """Roll, pitch and yaw against the attitude loop's commanded references."""
    return states_plot(result, ATTITUDE, title=_title(_runs(result), "attitude"))


def path3d_plot(result):
    """3-D path against the reference path (one run or ``{label: result}``)."""
    runs = _runs(result)
    first = next(iter(runs.values()))
    fig = plt.figure(figsize=(6.5, 5.5), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    ax.plot(first["x_d"], first["y_d"], first["z_d"], "k--", lw=1, label="reference")
    for label, r in runs.items():
        ax.plot(r["x"], r["y"], r["z"], lw=1.0, label=label)
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
    ax.legend(loc="upper left", fontsize=8)  # a fixed corner: "best" would test every point
    return fig


def inputs_plot(result):
    """The four control inputs U1..U4 (one run or ``{label: result}``)."""
    runs = _runs(result)
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(9, 7.5), layout="constrained")
    units = ["U1 [N]", "U2 [N·m]", "U3 [N·m]", "U4 [N·m]"]
    for j, ax in enumerate(axes):
        for label, r in runs.items():
            ax.plot(r.t, r[INPUT_NAMES[j]], lw=0.6, label=label)  # the record's rate (decimated runs too)
        ax.set_ylabel(units[j])
        ax.grid(alpha=0.3)
    if len(runs) > 1:
        legend_above(axes[0], ncol=4)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(_title(runs, "control inputs"))
    return fig


def sliding_plot(result):
    """Sliding variables ``s`` of every channel (and adaptive gains where the controller has them)."""
    names = [n for n in result.names if n.startswith("s_")]
    khat = [n for n in result.names if n.startswith("khat_")]
    rows = 2 if khat else 1
    fig, axes = plt.subplots(rows, 1, sharex=True, figsize=(8, 3 * rows), squeeze=False, layout="constrained")
    for n in names:
        axes[0, 0].plot(result.t, result[n], lw=0.7, label=n)
    axes[0, 0].set_ylabel("s")
    legend_above(axes[0, 0], ncol=6, fontsize=7)
    for n in khat:
        axes[1, 0].plot(result.t, result[n], lw=1, label=n)
    if khat:
        axes[1, 0].set_ylabel("k̂")
        legend_above(axes[1, 0], ncol=6, fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    return fig


FIGURES = {"position": states_plot, "attitude": attitude_plot, "path3d": path3d_plot,
           "inputs": inputs_plot, "sliding": sliding_plot}


def save_figures(result, out_dir, dpi=110):
    """Write every figure of :data:`FIGURES` as ``<name>.png`` into ``out_dir``.

    Parameters
    ----------
    result : SimulationResult
    out_dir : path
    dpi : int

    Returns
    -------
    list of Path
    """
    out_dir = Path(out_dir)
    paths = []
    for name, fn in FIGURES.items():
        fig = fn(result)
        path = out_dir / f"{name}.png"
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        paths.append(path)
    return paths


def tuning_history_plot(results, path=None, dpi=110):
    """Cost against closed-loop evaluations and wall time for one or more tuning results (NLP, CMA-ES, GA).

    The NLP curve is its cost per iteration (the true cost of the law that flies), the GA and CMA-ES curves
    the best cost per generation; the marker at the end of each is the tuned gains' cost as flown.
    """
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for r in results:
        ev = [h["evaluations"] for h in r.history]
        wall = [h["wall"] for h in r.history]
        cost = [h["cost"] for h in r.history]
        for ax, xs in zip(axes, (ev, wall)):
            line, = ax.semilogy(xs, cost, label=r.method)
            ax.plot([r.evaluations if xs is ev else r.wall], [r.cost], "o", color=line.get_color())
    axes[0].set_xlabel("closed-loop evaluations (forward-run equivalents)")
    axes[1].set_xlabel("wall time [s]")
    axes[0].set_ylabel("cost Σ IAE + w_U·effort")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle(f"tuning {results[0].problem['controller']}")
    fig.tight_layout()
    if path is not None:
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
    return fig


def montecarlo_plot(rows, title=""):
    """Figures of a Monte Carlo campaign (rows of :func:`afotis_casadi.sim.montecarlo.montecarlo_response`):
    ``{"histograms": position-IAE and largest-torque-chattering histograms, "boxplots": IAE per channel and
    chattering index per input}``, over the runs that did not diverge."""
    ok = [r for r in rows if not r["diverged"]]
    n_div = len(rows) - len(ok)
    label = f"{title} — {len(ok)} runs" + (f", {n_div} diverged" if n_div else "")
    col = lambda c: np.array([r[c] for r in ok], dtype=float)
    fig_h, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].hist(col("IAE_position"), bins=max(5, min(50, len(ok) // 5 or 1)))
    ax[0].set_xlabel("Σ IAE x, y, z [m·s]")
    chat = np.max(np.column_stack([col(f"chattering_{u}") for u in INPUT_NAMES[1:]]), axis=1) if ok else []
    ax[1].hist(chat, bins=max(5, min(50, len(ok) // 5 or 1)))
    ax[1].set_xlabel("largest torque chattering index [1/s]")
    for a in ax:
        a.set_ylabel("runs")
        a.grid(True, alpha=0.3)
    fig_h.suptitle(label)
    fig_h.tight_layout()
    fig_b, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].boxplot([col(f"IAE_{c}") for c in CHANNELS])
    ax[0].set_xticks(range(1, len(CHANNELS) + 1), list(CHANNELS))
    ax[0].set_ylabel("IAE")
    ax[1].boxplot([col(f"chattering_{u}") for u in INPUT_NAMES])
    ax[1].set_xticks(range(1, len(INPUT_NAMES) + 1), list(INPUT_NAMES))
    ax[1].set_ylabel("chattering index [1/s]")
    for a in ax:
        a.grid(True, alpha=0.3)
    fig_b.suptitle(label)
    fig_b.tight_layout()
    return {"histograms": fig_h, "boxplots": fig_b}
