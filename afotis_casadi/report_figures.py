"""Figures of the reproduction report (paper-like): draw from campaign results and time series, never simulate.

Time-series overlays reuse :mod:`afotis_casadi.plots` (its ``*_plot`` functions take ``{label: result}``);
this module adds the campaign-level figures (2-D path, k̂, landing, α sweep, Monte Carlo spread)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import plots  # noqa: E402
from .controllers import CHANNELS, POSITION  # noqa: E402
from .params import NOMINAL  # noqa: E402
from .plant import INPUT_NAMES  # noqa: E402



def _save(fig, path):
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def path2d_figure(runs, path):
    fig, ax = plt.subplots(figsize=(5, 5))
    r0 = next(iter(runs.values()))
    ax.plot(r0["x_d"], r0["y_d"], "k--", lw=1, label="reference")
    for name, r in runs.items():
        ax.plot(r["x"], r["y"], lw=1, label=name)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.axis("equal")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def adaptation_figure(run, path):
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for ch in CHANNELS:
        ax.plot(run.t, run[f"khat_{ch}"], lw=1, label=f"k̂_{ch}")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("adaptive switching gain k̂")
    ax.grid(alpha=0.3)
    ax.legend(ncol=6, fontsize=8)
    return _save(fig, path)


def landing_figure(s3, path):
    fig, axes = plt.subplots(3, 2, figsize=(11, 7), sharex=True)
    R = NOMINAL.R
    for j, mode in enumerate(("off", "on")):
        for name, runs in s3.items():
            r = runs[mode]
            axes[0, j].plot(r.t, r["z"], lw=1, label=name)
            axes[1, j].plot(r.t, r["U1"], lw=0.8, label=name)
            z = np.maximum(r["z"], R / 2)
            axes[2, j].plot(r.t, 1 / (1 - (R / (4 * z)) ** 2) if mode == "on" else np.ones_like(z), lw=1, label=name)
        r = next(iter(s3.values()))[mode]
        axes[0, j].plot(r.t, r["z_d"], "k--", lw=1, label="reference")
        axes[0, j].set_title(f"ground effect {mode}")
        axes[0, j].set_ylabel("z [m]")
        axes[1, j].set_ylabel("U1 [N]")
        axes[2, j].set_ylabel("thrust factor ρ(z)")
        axes[2, j].set_xlabel("t [s]")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    return _save(fig, path)


def alpha_figure(s4, path):
    a = sorted(s4, key=float)
    x = [float(v) for v in a]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.3))
    axes[0].plot(x, [s4[k]["IAE"]["z"] for k in a], "o-")
    axes[0].set_ylabel("IAE z")
    axes[1].plot(x, [s4[k]["ISI"]["U1"] for k in a], "o-")
    axes[1].set_ylabel("ISI U1")
    axes[2].plot(x, [s4[k]["effort"] for k in a], "o-")
    axes[2].set_ylabel("effort ∫(U1−mg)² + ΣU²")
    for ax in axes:
        ax.set_xlabel("α (both loops)")
        ax.grid(alpha=0.3)
    fig.suptitle("S4: AFOTISMC landing with ground effect, α sensitivity")
    return _save(fig, path)


def _finite(xs):
    xs = np.asarray(xs, dtype=float)
    return xs[np.isfinite(xs)]


def distribution_figure(s2, path):
    names = list(s2)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    pos = [_finite(np.sum([s2[c]["samples"]["IAE"][ch] for ch in POSITION], axis=0)) for c in names]
    axes[0].boxplot(pos, whis=(5, 95))
    axes[0].set_ylabel("IAE x + y + z")
    axes[1].boxplot([_finite(s2[c]["samples"]["IAE"]["psi"]) for c in names], whis=(5, 95))
    axes[1].set_ylabel("IAE ψ")
    axes[2].boxplot([_finite(np.sum([s2[c]["samples"]["ISI"][u] for u in INPUT_NAMES[1:]], axis=0)) for c in names],
                    whis=(5, 95))
    axes[2].set_ylabel("ISI U2 + U3 + U4")
    for ax in axes:
        ax.set_xticks(range(1, len(names) + 1), names)
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    n = len(s2[names[0]]["samples"]["IAE"]["x"])
    fig.suptitle(f"S2 Monte Carlo ({n} seeds; whiskers 5–95 %; diverged runs left out)")
    return _save(fig, path)


def all_figures(results, ser, figdir, plan):
    figdir = Path(figdir)
    s1 = ser["S1"]
    return [_save(plots.states_plot(s1, title="S1 positions and yaw"), figdir / "s1_positions.png"),
            _save(plots.attitude_plot(s1), figdir / "s1_angles.png"),
            path2d_figure(s1, figdir / "s1_path2d.png"), _save(plots.path3d_plot(s1), figdir / "s1_path3d.png"),
            _save(plots.inputs_plot(s1), figdir / "s1_inputs.png"),
            adaptation_figure(s1["afotismc"], figdir / "s1_adaptation.png"),
            landing_figure(ser["S3"], figdir / "s3_landing.png"), alpha_figure(results["S4"], figdir / "s4_alpha.png"),
            distribution_figure(results["S2"], figdir / "s2_distribution.png")]
