"""Figures of the reproduction report (paper-like): draw from campaign results and time series, never simulate.

Time-series overlays reuse :mod:`afotis_casadi.analysis.plots` (its ``*_plot`` functions take ``{label: result}``);
this module adds the campaign-level figures (2-D path, k̂, landing, α sweep, Monte Carlo spread)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..analysis import plots  # noqa: E402
from ..model.names import CHANNELS, INPUT_NAMES, POSITION  # noqa: E402
from ..model.params import NOMINAL  # noqa: E402
from ..sim import metrics


def _save(fig, path):
    if fig.get_layout_engine() is None:  # figures from analysis.plots bring their own (constrained) layout
        fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def path2d_figure(runs, path):
    """The x–y path of each run against the reference, saved to ``path``."""
    fig, ax = plt.subplots(figsize=(5, 5))
    r0 = next(iter(runs.values()))
    ax.plot(r0["x_d"], r0["y_d"], "k--", lw=1, label="reference")
    for name, r in runs.items():
        ax.plot(r["x"], r["y"], lw=1, label=name)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.axis("equal")
    ax.grid(alpha=0.3)
    plots.legend_above(ax, ncol=3)
    return _save(fig, path)


def adaptation_figure(run, path, caps=None):
    """k̂ per channel, position and attitude apart (k̂ acts on ṡ: m/s² and rad/s²), with the projection caps."""
    fig, axes = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for ax, chans, unit in ((axes[0], POSITION, "m/s²"), (axes[1], CHANNELS[3:], "rad/s²")):
        for ch in chans:
            line, = ax.plot(run.t, run[f"khat_{ch}"], lw=1, label=f"k̂_{ch}", rasterized=True)
            if caps and ch in caps:
                ax.axhline(caps[ch], color=line.get_color(), ls=":", lw=1, label=f"cap {ch} {caps[ch]:.3g}")
        ax.set_ylabel(f"k̂ [{unit}]")
        ax.set_yscale("symlog", linthresh=0.1)  # the caps differ by 20× (ψ against φ, θ)
        ax.set_ylim(bottom=0.0)  # k̂ ≥ 0: the axis starts at 0, so a small gain does not look large
        ax.grid(alpha=0.3)
        plots.legend_above(ax, ncol=6, fontsize=7)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("S1: AFOTISMC's adaptive switching gains (dotted: projection caps)")
    return _save(fig, path)


def landing_figure(s3, path):
    """z; the altitude error near the ground (where z_d < 0.5 m: ground effect acts there); U1 (min/max
    envelopes); ρ(z); ground effect off / on."""
    fig, axes = plt.subplots(4, 2, figsize=(11, 9), sharex=True)
    R = NOMINAL.R
    for j, mode in enumerate(("off", "on")):
        for name, runs in s3.items():
            r = runs[mode]
            axes[0, j].plot(r.t, r["z"], lw=1, label=name)
            low = np.asarray(r["z_d"]) < 0.5
            if not low.any():  # a shortened run: its last fifth
                low = r.t >= 0.8 * r.t[-1]
            axes[1, j].plot(r.t[low], (np.asarray(r["z"]) - np.asarray(r["z_d"]))[low], lw=1, label=name)
            _envelope(axes[2, j], r.t, np.asarray(r["U1"]), label=name)
            z = np.maximum(r["z"], R / 2)
            axes[3, j].plot(r.t, 1 / (1 - (R / (4 * z)) ** 2) if mode == "on" else np.ones_like(z), lw=1, label=name)
        r = next(iter(s3.values()))[mode]
        axes[0, j].plot(r.t, r["z_d"], "k--", lw=1, label="reference")
        axes[0, j].set_title(f"ground effect {mode}")
        axes[0, j].set_ylabel("z [m]")
        axes[1, j].axhline(0.0, color="k", lw=0.8)
        axes[1, j].set_ylabel("z − z_d near the ground [m]")
        axes[2, j].set_ylabel("U1 [N]")
        axes[3, j].set_ylabel("thrust factor ρ(z)")
        axes[3, j].set_xlabel("t [s]")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    plots.legend_above(axes[0, 0], ncol=4)
    return _save(fig, path)


def alpha_figure(s4, path):
    """S4: z IAE, U1's ISI and effort against the fractional order α, saved to ``path``."""
    a = sorted(s4, key=float)
    x = [float(v) for v in a]
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.3))
    axes[0].plot(x, [s4[k]["IAE"]["z"] for k in a], "o-")
    axes[0].set_ylabel("IAE z [m·s]")
    axes[1].plot(x, [s4[k]["ISI"]["U1"] for k in a], "o-")
    axes[1].set_ylabel("ISI U1 = ∫U1² dt [N²·s]")
    axes[2].plot(x, [s4[k]["effort"] for k in a], "o-")
    axes[2].set_ylabel("effort ∫(U1−mg)² + ΣU² dt [SI]")
    for ax in axes:
        ax.set_xlabel("α (both loops)")
        ax.grid(alpha=0.3)
    fig.suptitle("S4: AFOTISMC landing with ground effect, α sensitivity")
    return _save(fig, path)


def _envelope(ax, t, y, bins=1500, **kw):
    """A dense series as its min/max per bin (no aliasing artefacts), with the bin means as the line."""
    n = len(t) // bins
    if n < 2:
        return ax.plot(t, y, lw=0.7, **kw)[0]
    m = n * bins
    tt = t[:m].reshape(bins, n).mean(axis=1)
    yy = y[:m].reshape(bins, n)
    line, = ax.plot(tt, yy.mean(axis=1), lw=0.7, **kw)
    ax.fill_between(tt, yy.min(axis=1), yy.max(axis=1), color=line.get_color(), alpha=0.3, lw=0)
    return line


def inputs_figure(s1, path, window=1.0):
    """Each input over the whole flight (min/max envelopes) and over a ``window``-second zoom where the
    chattering shows, with every run's chattering index in the legend."""
    first = next(iter(s1.values()))
    T = first.t[-1]
    t0 = min(40.0, round(0.5 * T) / 2)  # 40 s into R155, a quarter into a shortened run
    fig, axes = plt.subplots(len(INPUT_NAMES), 2, figsize=(12, 9), gridspec_kw={"width_ratios": (3, 1)})
    units = {"U1": "N", "U2": "N·m", "U3": "N·m", "U4": "N·m"}
    ci = {name: metrics.chattering(r)["index"] for name, r in s1.items()}  # derivations/09's index, once per run
    for i, u in enumerate(INPUT_NAMES):
        for name, r in s1.items():
            line = _envelope(axes[i, 0], r.t, np.asarray(r[u]), label=f"{name} (CI {ci[name][u]:.3g} /s)")
            sel = (r.t >= t0) & (r.t <= t0 + window)
            axes[i, 1].plot(r.t[sel], np.asarray(r[u])[sel], lw=0.7, color=line.get_color())
        for ax in axes[i]:
            ax.set_ylabel(f"{u} [{units[u]}]")
            ax.grid(alpha=0.3)
        axes[i, 0].legend(fontsize=7, ncol=2, loc="upper right")
    axes[0, 0].set_title("whole flight (bands: min–max per bin)")
    axes[0, 1].set_title(f"zoom {t0:g}–{t0 + window:g} s")
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.suptitle("S1 inputs; CI = chattering index (full-range swings per second)")
    return _save(fig, path)


def errors_figure(s1, path, channels, title):
    """|tracking error| per channel on a log axis: curves that overlap in the states separate here."""
    units = {"x": "m", "y": "m", "z": "m", "phi": "rad", "theta": "rad", "psi": "rad"}
    fig, axes = plt.subplots(len(channels), 1, sharex=True, figsize=(9, 2.1 * len(channels)))
    iae = {name: metrics.iae(r) for name, r in s1.items()}
    for ax, ch in zip(np.atleast_1d(axes), channels):
        for name, r in s1.items():
            e = np.abs(np.asarray(r[f"e_{ch}"]))
            _envelope(ax, r.t, np.maximum(e, 1e-7), label=f"{name} (IAE {iae[name][ch]:.3g})")
        ax.set_yscale("log")
        ax.set_ylabel(f"|e_{ch}| [{units[ch]}]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, ncol=4, loc="upper right")
    np.atleast_1d(axes)[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    return _save(fig, path)


def _finite(xs):
    xs = np.asarray(xs, dtype=float)
    return xs[np.isfinite(xs)]


def distribution_figure(s2, path, failed=None):
    """S2: box plots over the seeds of position IAE, ψ IAE and torque chattering, saved to ``path``; the title
    names the diverged runs left out and, with ``failed`` (``{controller: count}``), the runs the failure rule
    counts (a grounded run is not a diverged one, and the title never hides it)."""
    names = list(s2)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    pos = [_finite(np.sum([s2[c]["samples"]["IAE"][ch] for ch in POSITION], axis=0)) for c in names]
    axes[0].boxplot(pos, whis=(5, 95))
    axes[0].set_ylabel("IAE x + y + z [m·s]")
    axes[1].boxplot([_finite(s2[c]["samples"]["IAE"]["psi"]) for c in names], whis=(5, 95))
    axes[1].set_ylabel("IAE ψ [rad·s]")
    axes[2].boxplot([_finite(np.sum([s2[c]["samples"]["ISI"][u] for u in INPUT_NAMES[1:]], axis=0)) for c in names],
                    whis=(5, 95))
    axes[2].set_ylabel("ISI U2 + U3 + U4 [N²·m²·s]")
    for ax in axes:
        ax.set_xticks(range(1, len(names) + 1), names)
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    n = len(s2[names[0]]["samples"]["IAE"]["x"])
    div = {c: len(s2[c].get("diverged") or []) for c in names}
    left = ", ".join(f"{c} {k}" for c, k in div.items() if k)
    bad = ", ".join(f"{c} {k}" for c, k in (failed or {}).items() if k)
    fig.suptitle(f"S2 Monte Carlo ({n} seeds; whiskers 5–95 %; "
                 + (f"diverged runs left out: {left}" if left else "no run diverged")
                 + (f"; failed runs (mean |e| > 0.5 m, drawn): {bad})" if bad else ")"))
    return _save(fig, path)


def sliding_figure(s1, path):
    """S1: |s| of every channel for each controller (log axis; each law's own surface, so the levels compare
    how close each law keeps its own s to 0, not one quantity)."""
    chans = CHANNELS
    units = {"x": "m/s", "y": "m/s", "z": "m/s", "phi": "rad/s", "theta": "rad/s", "psi": "rad/s"}
    fig, axes = plt.subplots(3, 2, figsize=(12, 8), sharex=True)
    for ax, ch in zip(axes.T.ravel(), chans):
        for name, r in s1.items():
            if f"s_{ch}" in r.names:
                _envelope(ax, r.t, np.maximum(np.abs(np.asarray(r[f"s_{ch}"])), 1e-9), label=name)
        ax.set_yscale("log")
        ax.set_ylabel(f"|s_{ch}| [{units[ch]}]")
        ax.grid(alpha=0.3, which="both")
    return _finish(fig, axes, "S1 sliding variables (bands: min–max per bin; each law's own surface)", path)


def _finish(fig, axes, title, path):
    """A grid figure's time axes, its legend above the top-left axes, its title, saved."""
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    plots.legend_above(axes[0, 0], ncol=4)
    fig.suptitle(title)
    return _save(fig, path)


def s2_altitude_figure(traces, failed, path):
    """S2: z − z_d of a few seeds per controller (seeds a controller failed drawn in red), so a grounded or
    fly-away baseline shows as it flew. ``failed``: ``{controller: {seed: reason}}``."""
    names = list(traces)
    fig, axes = plt.subplots(len(names), 1, figsize=(10, 2.2 * len(names)), sharex=True)
    for ax, c in zip(np.atleast_1d(axes), names):
        bad = failed.get(c, {})
        calm = iter(["tab:blue", "tab:green", "tab:purple", "tab:olive", "tab:cyan", "tab:gray", "tab:brown"] * 4)
        for seed, r in traces[c].items():
            err = np.asarray(r["z"]) - np.asarray(r["z_d"])
            kw = dict(color="tab:red", lw=1.0) if seed in bad else dict(color=next(calm), lw=0.8, alpha=0.8)
            ax.plot(r.t, err, label=f"seed {seed}" + (" (failed)" if seed in bad else ""), rasterized=True, **kw)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_yscale("symlog", linthresh=0.05)
        ax.set_ylabel(f"{c}\nz − z_d [m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=6, loc="upper right")
    np.atleast_1d(axes)[-1].set_xlabel("t [s]")
    fig.suptitle("S2 altitude error over a few seeds (±30 % mass and inertia; red: runs the failure rule counts)")
    return _save(fig, path)


def s5_figure(traces, path):
    """S5, one row a vehicle: the position error |e| and the roll torque U2 (min/max envelopes) of each
    controller, seed 0."""
    vehicles = [v for v in traces if traces[v]]
    fig, axes = plt.subplots(len(vehicles), 2, figsize=(12, 2.6 * len(vehicles)), squeeze=False)
    for row, v in zip(axes, vehicles):
        for name, r in traces[v].items():
            e = np.sqrt(sum(np.asarray(r[f"e_{ch}"]) ** 2 for ch in POSITION))
            _envelope(row[0], r.t, np.maximum(e, 1e-6), label=name)
            _envelope(row[1], r.t, np.asarray(r["U2"]), label=name)
        row[0].set_yscale("log")
        row[0].set_ylabel(f"{v}\n|e_pos| [m]")
        row[1].set_ylabel("U2 [N·m]")
        for ax in row:
            ax.grid(alpha=0.3, which="both")
    return _finish(fig, axes, "S5 (motors, 500 Hz, delay, noise), seed 0: position error and roll torque per vehicle",
                   path)


def ablation_figure(ablation, path):
    """The ablation's changes against the whole AFOTISMC (S2 position and yaw, S5 position per vehicle) with
    their 95 % intervals; ``ablation``: the report's ``conclusions["ablation"]``."""
    labels = list(ablation)[1:]
    keys = [k for k in ablation[labels[0]]["changes_vs_full"]] if labels else []
    fig, ax = plt.subplots(figsize=(10, 0.5 + 0.45 * len(labels) * max(1, len(keys)) / 2))
    width = 0.8 / max(1, len(keys))
    for j, k in enumerate(keys):
        y = np.arange(len(labels)) + j * width
        est, lo, hi = [], [], []
        for lab in labels:
            iv = ablation[lab]["changes_vs_full"][k]
            e = np.nan if iv is None else -iv["estimate"]
            est.append(e)
            lo.append(0 if iv is None else e - (-iv["high"]))
            hi.append(0 if iv is None else (-iv["low"]) - e)
        ax.barh(y, est, height=width, xerr=[lo, hi], label=k, capsize=2)
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_yticks(np.arange(len(labels)) + 0.4 - width / 2, labels)
    ax.set_xscale("symlog", linthresh=10)
    ax.set_xlabel("change against the whole AFOTISMC [%] (positive: worse without the part; 95 % intervals)")
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("Ablation: what each part of AFOTISMC earns")
    return _save(fig, path)


def all_figures(results, ser, figdir, plan, khat_caps=None, s2_failed=None):
    """Every figure of the report into ``figdir``; ``khat_caps``: AFOTISMC's projection caps, drawn on its
    k̂ figure (the caller reads them from the controller, so this module needs no symbolic layer);
    ``s2_failed``: ``{controller: failed S2 runs}``, named in the S2 distribution's title."""
    figdir = Path(figdir)
    s1 = ser["S1"]
    caps = khat_caps
    figs = [errors_figure(s1, figdir / "s1_positions.png", POSITION + ("psi",),
                          "S1 tracking errors: position and yaw (log scale; bands: min–max per bin)"),
            errors_figure(s1, figdir / "s1_angles.png", ("phi", "theta"),
                          "S1 attitude errors against the commanded angles (log scale)"),
            path2d_figure(s1, figdir / "s1_path2d.png"), _save(plots.path3d_plot(s1), figdir / "s1_path3d.png"),
            inputs_figure(s1, figdir / "s1_inputs.png")]
    if "afotismc" in s1:
        figs.append(adaptation_figure(s1["afotismc"], figdir / "s1_adaptation.png", caps))
    figs += [landing_figure(ser["S3"], figdir / "s3_landing.png"), alpha_figure(results["S4"], figdir / "s4_alpha.png"),
             distribution_figure(results["S2"], figdir / "s2_distribution.png", s2_failed),
             sliding_figure(s1, figdir / "s1_sliding.png")]
    if ser.get("traces"):
        tr = ser["traces"]
        figs.append(s2_altitude_figure(tr["S2"], ser.get("failed", {}), figdir / "s2_altitude.png"))
        if any(tr["S5"].values()):
            figs.append(s5_figure(tr["S5"], figdir / "s5_vehicles.png"))
    return figs
