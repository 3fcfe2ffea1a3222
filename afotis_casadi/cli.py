"""Command-line interface: ``afotis <command> …`` (see ``afotis --help``)."""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

from . import designs
from .errors import AfotisError, ParameterError


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (no usage dump), exit code 2."""

    def error(self, message):
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _positive_float(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return v


def _nonneg_int(text):
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return v


def _add_simulate(sub):
    p = sub.add_parser("simulate", help="fly a controller through a scenario and write metrics, series, figures",
                       description="Fly a controller through a scenario (SPEC §7); writes metrics.json, "
                                   "timeseries.npz and PNG figures into --out.")
    p.add_argument("--scenario", default="S1", help="S1, S2, S3, S5 or L80 (default S1)")
    p.add_argument("--controller", default="smc", help="controller name (default smc; see `afotis list`) or your design FILE.py:FACTORY")
    _vehicle_options(p)
    p.add_argument("--reference", help="TOML waypoint file replacing the scenario's path")
    p.add_argument("--duration", type=_positive_float, help="seconds to fly (default: the path's length)")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="seed of every random draw (default 0)")
    p.add_argument("--ground-effect", action="store_true", help="include Cheeseman–Bennett ground effect")
    p.add_argument("--wind", choices=["scenario", "none", "wind-like", "dryden"], default="scenario",
                   help="wind model (default: the scenario's); dryden = MIL-F-8785C turbulence")
    p.add_argument("--wind-speed", type=float, default=7.72,
                   help="Dryden W20, wind speed at 20 ft in m/s (default 7.72 = 15 kt, light turbulence)")
    _gain_options(p)
    p.add_argument("--h", type=float, default=1e-3, help="step size in s (default 0.001)")
    p.add_argument("--integrator", choices=["euler", "rk4"], default="euler")
    p.add_argument("--control-period", type=float, metavar="T_C",
                   help="controller period, a whole multiple of --h, with zero-order hold (default: the "
                        "scenario's; S5 0.002)")
    p.add_argument("--delay", type=int, metavar="N_D", help="delay in control periods (default: the scenario's)")
    p.add_argument("--noise", choices=["scenario", "none", "typical"], default="scenario",
                   help="sensor noise: the scenario's (S5: typical), none, or typical mocap + IMU levels")
    p.add_argument("--jit", action="store_true", help="compile the step function with the C compiler")
    p.add_argument("--out", help="output folder (created; omitted = print only)")
    p.add_argument("--csv", action="store_true", help="also write timeseries.csv")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=cmd_simulate)


def _vehicle_options(p):
    from .vehicles import names
    p.add_argument("--vehicle", default="paper",
                   help=f"vehicle preset: {', '.join(names())} (default paper; SPEC §1, §11)")
    p.add_argument("--params", help="TOML file of plant parameters applied on top of the vehicle preset "
                                    "(SPEC §1 symbols, rotor fields, [limits] table)")


def _vehicle_params(args):
    from . import vehicles
    if args.params is not None and not str(args.params).strip():
        raise ParameterError("--params must name a file, got ''")
    return vehicles.params(args.vehicle, args.params)


def _gain_options(p):
    p.add_argument("--gain-set", choices=["ga", "nlp", "hand"], default="ga",
                   help="base gains: the shipped GA-tuned set (default), the NLP-tuned set, or the hand-set "
                        "defaults; --gains/--gain override individual values")
    p.add_argument("--gains", help="JSON file of gains ({name: value} or {\"gains\": {...}})")
    p.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE", help="override a gain")


def _controller(args):
    from . import controllers, vehicles
    vehicles.params(args.vehicle)  # an unknown vehicle is named before anything else
    return controllers.get(args.controller, tuned=args.gain_set, vehicle=args.vehicle)


def _parse_gains(items):
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise ParameterError(f"--gain expects NAME=VALUE, got {item!r}")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise ParameterError(f"--gain {name}: expected a number, got {value!r}") from None
    return out


def simulate_from_args(args):
    """Build and run the simulation an ``afotis simulate`` command line describes."""
    from . import references, scenarios, simulate
    from .loop import TYPICAL

    scen = scenarios.get(args.scenario)
    ctrl = _controller(args)
    params = _vehicle_params(args)
    ref = references.from_toml(args.reference) if args.reference else references.builtin(scen.reference)
    loop = scen.loop
    if args.control_period is not None:
        loop = dataclasses.replace(loop, control_period=args.control_period)
    if args.delay is not None:
        loop = dataclasses.replace(loop, delay=args.delay)
    if args.noise != "scenario":
        loop = dataclasses.replace(loop, noise=TYPICAL if args.noise == "typical" else None)
    dist = scen.with_seed(args.seed)
    if args.wind == "none":
        dist = dataclasses.replace(dist, wind_like=False, dryden_w20=None)
    elif args.wind == "wind-like":
        dist = dataclasses.replace(dist, wind_like=True, dryden_w20=None)
    elif args.wind == "dryden":
        if not (math.isfinite(args.wind_speed) and args.wind_speed >= 0):
            raise ParameterError(f"--wind-speed must be a finite number >= 0, got {args.wind_speed!r}")
        dist = dataclasses.replace(dist, wind_like=False, dryden_w20=args.wind_speed)
    gains = {**(load_gains_file(args.gains, ctrl) if args.gains else {}), **_parse_gains(args.gain)}
    ctrl.gains(gains)  # validate before building anything
    sim = simulate.Simulator(ctrl, ref, h=args.h, params=params, ground=args.ground_effect or scen.ground_effect,
                             integrator=args.integrator, jit=args.jit, loop=loop)
    progress = None if args.quiet else simulate.progress_printer(f"{ctrl.name} {scen.name}")
    return sim.run(duration=args.duration, disturbances=dist, gains=gains, progress=progress,
                   info={"scenario": scen.name, "seed": args.seed, "wind": args.wind, "gain_set": args.gain_set,
                         "gains_source": ctrl.provenance.get("source"), "vehicle": args.vehicle,
                         **({"design": designs.record(ctrl)} if designs.record(ctrl) else {})})


def _table(metrics):
    lines = ["channel   IAE", "-------  --------"]
    lines += [f"{c:<7}  {v:8.4f}" for c, v in metrics["IAE"].items()]
    ch = metrics["chattering"]
    lines += ["", "input     ISI          TV   chatter/s  at limit  >10 Hz",
              "-----  ----------  ----------  ---------  --------  ------"]
    lines += [f"{n:<5}  {metrics['ISI'][n]:10.4f}  {metrics['TV'][n]:10.4f}  {ch['index'][n]:9.3f}  "
              f"{ch['saturation'][n] * 100:7.2f}%  {ch['hf_power'][n] * 100:5.1f}%" for n in metrics["ISI"]]
    return "\n".join(lines)


def cmd_simulate(args):
    from . import metrics, plots

    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        raise ParameterError(f"--out {args.out!r} exists and is not a folder")
    result = simulate_from_args(args)
    summary = metrics.summary(result)
    summary["info"] = result.info
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "metrics.json").write_text(json.dumps(summary, indent=2, default=str))
        result.save(out / "timeseries.npz")
        if args.csv:
            import numpy as np
            cols = ["t"] + [f"state_{n}" for n in _state_names()] + result.names
            data = np.column_stack([result.t, result.x, result.record])
            np.savetxt(out / "timeseries.csv", data, delimiter=",", header=",".join(cols), comments="")
        if not args.no_plots:
            plots.save_figures(result, out)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        print(f"{result.info['controller']} on {result.info['scenario']} ({result.info['reference']}), "
              f"{summary['duration']:.1f} s, seed {result.info['seed']}, vehicle {result.info['vehicle']}")
        print(_table(summary))
        if args.out:
            print(f"wrote {args.out}/metrics.json, timeseries.npz" + ("" if args.no_plots else ", figures"))
    return 0


def _state_names():
    from .plant import STATE_NAMES
    return STATE_NAMES


def cmd_list(args):
    from . import controllers, scenarios
    print("controllers:")
    for name in controllers.REGISTRY:
        c = controllers.get(name)
        print(f"  {name:<10} {c.description}; gains: {', '.join(c.gain_names)} [{c.provenance.get('source')}]")
    print("scenarios:")
    for s in scenarios.SCENARIOS.values():
        print(f"  {s.name:<10} {s.description}")
    from . import vehicles
    print("vehicles:")
    for v in vehicles.names():
        print(f"  {v:<12} {vehicles.about(v).get('description', '')}")
    return 0


def _add_fracop(sub):
    p = sub.add_parser("fracop", help="frequency-response error of a fractional operator against (jω)^r",
                       description="Error table (max and RMS, full band and inner decade) of a realisation "
                                   "of D^r against the ideal (jω)^r (SPEC §3).")
    p.add_argument("--order", type=float, required=True, help="order r (negative = integral)")
    p.add_argument("--method", default="refined", help="gl, oustaloup or refined (default refined)")
    p.add_argument("--N", type=int, default=2, help="Oustaloup order N (2N+1 pairs; default 2)")
    p.add_argument("--band", type=float, nargs=2, default=[0.02, 50.0], metavar=("WB", "WH"),
                   help="design band in rad/s (default 0.02 50)")
    p.add_argument("--judge", type=float, nargs=2, metavar=("WB", "WH"), help="band to judge on (default: design)")
    p.add_argument("--memory", type=int, default=1000, help="GL memory L in samples (default 1000)")
    p.add_argument("--h", type=float, help="analyse the discrete realisation at step H (GL: default 0.001)")
    p.add_argument("--discretisation", choices=["tustin", "zoh"], default="tustin")
    p.add_argument("--correction", action="store_true", help="refined: remove the (d/b)^r mid-band bias")
    p.add_argument("--plot", help="write a Bode plot against the ideal to this PNG file")
    p.add_argument("--json", action="store_true", help="print the table as JSON")
    p.set_defaults(func=cmd_fracop)


def cmd_fracop(args):
    from . import fractional, frequency

    h = args.h if args.h is not None else 1e-3
    op = fractional.operator(args.order, args.method, h=h, N=args.N, band=tuple(args.band), memory=args.memory,
                             discretisation=args.discretisation, correction=args.correction)
    discrete = args.h is not None or args.method == "gl"
    judge = tuple(args.judge) if args.judge else tuple(args.band)
    table = frequency.error_table(op, judge, discrete=discrete)
    if args.plot:
        import matplotlib.pyplot as plt
        fig = frequency.bode_plot(op, judge, discrete=discrete)
        fig.savefig(args.plot, dpi=110)
        plt.close(fig)
    if args.json:
        print(json.dumps({"operator": op.describe(), "discrete": discrete, "errors": table}, indent=2))
    else:
        print(frequency.format_table(op, table))
        print("(discrete realisation)" if discrete else "(continuous realisation; --h H for the discrete one)")
    return 0


def _add_derive(sub):
    p = sub.add_parser("derive", help="show the derived sliding surface, ṡ, equivalent control and law",
                       description="Print s, ṡ, u_eq and u of one channel as the derivation engine derives "
                                   "them (SPEC §4), the operators involved and operation counts.")
    p.add_argument("--controller", required=True, help="controller name (see `afotis list`) or your design FILE.py:FACTORY / module:FACTORY")
    p.add_argument("--channel", required=True, help="x, y, z, phi, theta or psi")
    p.add_argument("--latex", action="store_true", help="LaTeX instead of plain text")
    p.add_argument("--json", action="store_true", help="everything as JSON (text and LaTeX)")
    p.set_defaults(func=cmd_derive)


def cmd_derive(args):
    from . import controllers, inspection
    ctrl = controllers.get(args.controller)
    rep = inspection.law_report(ctrl, args.channel)
    if designs.record(ctrl):
        rep["design"] = designs.record(ctrl)
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        print(inspection.format_report(rep, latex=args.latex))
    return 0


def _add_codegen(sub):
    p = sub.add_parser("codegen", help="generate a self-contained, stateful C99 controller",
                       description="Write a C99 folder: the CasADi-generated step, afotis_ctrl.h/.c (static "
                                   "struct, no heap), main.c demo, fuzz driver and Makefile.")
    p.add_argument("--controller", required=True, help="controller name (see `afotis list`) or your design FILE.py:FACTORY / module:FACTORY")
    _gain_options(p)
    p.add_argument("--real", default="double", help="double or float (float32 literals and math)")
    p.add_argument("--h", type=float, help="control period baked in (default 0.001 s for the paper's vehicle, "
                                           "0.002 s — S5's 500 Hz, where its gains were tuned — for the others)")
    _vehicle_options(p)
    p.add_argument("--moments", choices=["euler", "body"],
                   help="what U2..U4 are: SPEC §1's Euler-axis torques (default for the paper's vehicle) or the "
                        "body moments a rigid airframe needs (default for the real vehicles; SPEC §11)")
    p.add_argument("--out", required=True, help="output folder (created; must not hold other files)")
    p.add_argument("--build", action="store_true", help="also run make (demo, static library)")
    p.set_defaults(func=cmd_codegen)


def load_gains_file(path, controller=None):
    """Gains from JSON: a mapping name → value, or a mapping with a "gains" entry of that form (as written
    by ``afotis tune``, whose "controller" entry must then match ``controller``: a CascadeController — its
    name or, for a user's design, its FILE.py:FACTORY — or a name)."""
    from .files import read_json
    data = read_json(path, "gains")
    if isinstance(data, dict) and isinstance(data.get("gains"), dict):
        owner = data.get("controller")
        accepted = {controller} if isinstance(controller, str) else \
            {controller.name, controller.provenance.get("design")} if controller is not None else set()
        if controller is not None and owner is not None and owner not in accepted:
            label = controller if isinstance(controller, str) else controller.name
            raise ParameterError(f"gains file {str(path)!r} holds gains of {owner!r}, not of {label!r}")
        data = data["gains"]
    if not isinstance(data, dict):
        raise ParameterError(f"gains file {str(path)!r} must hold a JSON object of gains")
    return data


def cmd_codegen(args):
    from . import codegen, scenarios, vehicles
    ctrl = _controller(args)
    gains = {**(load_gains_file(args.gains, ctrl) if args.gains else {}), **_parse_gains(args.gain)}
    ctrl.gains(gains)
    params = _vehicle_params(args)
    h = args.h if args.h is not None else (1e-3 if args.vehicle == "paper"
                                           else scenarios.get("S5").loop.control_period)
    moments = args.moments or vehicles.default_moments(args.vehicle)
    out = codegen.generate(ctrl, args.out, gains=gains, real=args.real, h=h, params=params, moments=moments)
    if args.build:
        codegen.build(out, "all")
    meta = json.loads((out / "controller.json").read_text())
    print(f"wrote {out}/: {ctrl.name} ({args.real}, {args.vehicle}, h = {h:g} s, {moments} moments), "
          f"{len(meta['initial_memory'])} memory reals, "
          f"{meta['instructions']} operations per step" + ("; built afotis_demo, libafotis_ctrl.a" if args.build else ""))
    print(f"build by hand: make -C {out}   (demo: {out}/afotis_demo input.csv output.csv)")
    return 0


def _add_lyapunov(sub):
    p = sub.add_parser("lyapunov", help="check the reaching condition along a flight and as a worst case",
                       description="Along a simulated flight: fraction of time s ṡ ≤ −η|s| holds outside the "
                                   "boundary layer, worst violation, reaching times, adaptive gain vs ρ + η. "
                                   "Worst case: IPOPT maximises s ṡ + η|s| over a box with |Δ| ≤ ρ, and "
                                   "bisects the smallest violation-free switching gain.")
    p.add_argument("--controller", required=True, help="controller name (see `afotis list`) or your design FILE.py:FACTORY / module:FACTORY")
    p.add_argument("--scenario", default="S2", help="S1, S2, S3, S5 or L80 (default S2)")
    p.add_argument("--channel", help="one channel (default: all six)")
    p.add_argument("--vehicle", default="paper", help="vehicle preset (default paper)")
    p.add_argument("--gain-set", choices=["ga", "nlp", "hand"], default="ga", help="base gains (default ga)")
    p.add_argument("--box", help="TOML box: e, edot, mem, f, qdd_d, khat = [lo, hi]; optional rho, eta")
    p.add_argument("--eta", type=float, help="η of the reaching condition (default 0.1)")
    p.add_argument("--rho", type=float, help="disturbance bound for the worst case (default: measured, p99)")
    p.add_argument("--seed", type=_nonneg_int, default=0)
    p.add_argument("--starts", type=int, default=8, help="multi-start count of the worst-case NLP")
    p.add_argument("--duration", type=_positive_float, help="seconds to fly (default: the path's length)")
    p.add_argument("--out", help="output folder for lyapunov.json and the plots")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_lyapunov)


def cmd_lyapunov(args):
    from . import controllers, lyapunov, references, scenarios, simulate, vehicles
    params = vehicles.params(args.vehicle)
    ctrl = controllers.get(args.controller, tuned=args.gain_set, vehicle=args.vehicle)
    channels = [args.channel] if args.channel else list(controllers.CHANNELS)
    for ch in channels:
        lyapunov._check_channel(ch)
    box, rho_file, eta_file = lyapunov.load_box(args.box) if args.box else ({}, None, None)
    eta = args.eta if args.eta is not None else (eta_file if eta_file is not None else 0.1)
    rho_given = args.rho if args.rho is not None else rho_file
    lyapunov.check_box(box, rho_given if rho_given is not None else 0.0)
    if args.starts < 1:
        raise ParameterError(f"--starts must be >= 1, got {args.starts}")
    scen = scenarios.get(args.scenario)
    sim = simulate.Simulator(ctrl, references.builtin(scen.reference), ground=scen.ground_effect, params=params,
                             loop=scen.loop)
    progress = None if args.quiet else simulate.progress_printer(f"{ctrl.name} {scen.name}")
    result = sim.run(duration=args.duration, disturbances=scen.with_seed(args.seed), progress=progress)
    along = lyapunov.along_trajectory(result, ctrl, eta, channels)
    report = {"controller": ctrl.name, "scenario": scen.name, "seed": args.seed, "eta": eta, "channels": {},
              **({"design": designs.record(ctrl)} if designs.record(ctrl) else {})}
    for ch in channels:
        entry = {k: v for k, v in along[ch].items() if k not in ("V", "Vdot")}
        rho = rho_given if rho_given is not None else entry["rho_measured_p99"]
        cond = lyapunov.channel_conditions(ctrl, ch, eta, h=sim.h * scen.loop.ratio(sim.h), params=params)
        loop = "pos" if ch in controllers.POSITION else "att"
        g = ctrl.gains()
        k_now = g.get(f"k_{loop}", entry.get("khat_final", 0.0))
        wc = lyapunov.worst_case(cond, k_now, rho, box, starts=args.starts, seed=args.seed)
        k_min = lyapunov.smallest_gain(cond, rho, box, starts=max(2, args.starts // 2), seed=args.seed)
        entry["worst_case"] = {"rho": rho, "k": k_now, "max_R": wc.value, "violation": wc.value > 0,
                               "maximiser": {n: (float(v) if np.ndim(v) == 0 else np.asarray(v).tolist())
                                             for n, v in wc.maximiser.items()},
                               "k_min_numeric": k_min, "k_analytic_rho_plus_eta": rho + eta}
        report["channels"][ch] = entry
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "lyapunov.json").write_text(json.dumps(report, indent=2, default=float))
        import matplotlib.pyplot as plt
        for ch in channels:
            fig = lyapunov.lyapunov_plot(result, along, ch)
            fig.savefig(out / f"lyapunov_{ch}.png", dpi=100)
            plt.close(fig)
    if args.json:
        print(json.dumps(report, indent=2, default=float))
    else:
        print(f"{ctrl.name} on {scen.name} (seed {args.seed}), η = {eta:g}")
        print(f"{'ch':<6} {'holds':>7} {'worst R':>9} {'at t':>8} {'t_reach':>8} {'bound':>8} {'ρ p99':>7} "
              f"{'k':>7} {'max R box':>10} {'k_min':>7} {'ρ+η':>7}")
        for ch, e in report["channels"].items():
            w = e["worst_case"]
            print(f"{ch:<6} {e['holds_fraction'] * 100:6.1f}% {e['worst_violation']:9.3g} "
                  f"{(e['worst_time'] if e['worst_time'] is not None else float('nan')):8.3f} "
                  f"{e['reaching_time']:8.3f} {e['reaching_bound']:8.3g} {e['rho_measured_p99']:7.3f} {w['k']:7.3f} "
                  f"{w['max_R']:10.3g} {w['k_min_numeric']:7.3f} {w['k_analytic_rho_plus_eta']:7.3f}")
        if args.out:
            print(f"wrote {args.out}/lyapunov.json and lyapunov_<channel>.png")
    return 0


def _batch_options(p, workers):
    """``--workers``, ``--dask`` and ``--quiet``, shared by the commands that run many simulations."""
    p.add_argument("--workers", type=int, default=workers, help=f"local worker processes (default {workers})")
    p.add_argument("--dask", metavar="ADDR", help="Dask scheduler address tcp://HOST:PORT (replaces --workers)")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def _say(args):
    """A progress printer to stderr, or ``None`` with ``--quiet``."""
    if args.quiet:
        return None
    return lambda text: (sys.stderr.write(text + "\n"), sys.stderr.flush())


def _add_tune(sub):
    p = sub.add_parser("tune", help="tune a controller's gains: IPOPT through the rolled-out loop, or a GA",
                       description="Tune a controller's tunable gains for Σ IAE + w·effort over a scenario "
                                   "(SPEC §9). nlp: IPOPT (limited-memory Hessian) on the smoothed cost with "
                                   "exact gradients; ga: pymoo genetic algorithm on the true cost (paper "
                                   "budget: population 50, 25 generations). Writes gains.json (accepted by "
                                   "`afotis simulate --gains`), result.json, history.csv and history.png.")
    p.add_argument("--controller", required=True, help="controller name (see `afotis list`) or your design FILE.py:FACTORY / module:FACTORY")
    p.add_argument("--scenario", default="S1", help="scenario, or a comma-separated list (default S1)")
    p.add_argument("--method", choices=["nlp", "ga"], default="nlp")
    p.add_argument("--horizon", type=_positive_float, help="seconds of each run (default: the full path)")
    p.add_argument("--budget", type=float,
                   help="closed-loop evaluations (gradients at their measured cost); default nlp 125, ga 1250")
    p.add_argument("--seed", type=_nonneg_int, default=0,
                   help="seed of the tuner (GA operators, random starts) and of the disturbances (default 0)")
    p.add_argument("--seeds", help="comma-separated disturbance seeds to sum the cost over (default: --seed)")
    p.add_argument("--aggregate", default="sum", choices=["sum", "mean", "max"],
                   help="how the ensemble of runs (every scenario × seed) combines: sum (default), mean, or "
                        "max = the worst case")
    p.add_argument("--starts", type=int, default=1, help="nlp: number of starts (first = the defaults)")
    p.add_argument("--pop-size", type=int, default=50, help="ga: population size (default 50)")
    p.add_argument("--effort", type=float, default=0.01, help="weight of ∫(U1−mg)²+U2²+U3²+U4² dt (default 0.01)")
    p.add_argument("--chatter", type=float, default=0.0,
                   help="weight of the summed chattering index Σ_j TV_j/(T U_j,max) (default 0)")
    p.add_argument("--saturation", type=float, default=0.0,
                   help="weight of the summed fraction of time at the input limits (default 0; ga only)")
    p.add_argument("--vehicle", default="paper", help="vehicle preset flown while tuning (default paper)")
    p.add_argument("--gains", help="JSON file of starting gains ({name: value} or {\"gains\": {...}})")
    p.add_argument("--tune", help="comma-separated gains to tune (default: every tunable gain)")
    p.add_argument("--bound", action="append", default=[], metavar="NAME=LO:HI", help="search bounds of a gain")
    _batch_options(p, workers=1)
    p.add_argument("--no-jit", action="store_true", help="evaluate with CasADi's VM instead of compiled C")
    p.add_argument("--out", required=True, help="output folder (written only when tuning succeeded)")
    p.add_argument("--json", action="store_true", help="print the result as JSON on stdout")
    p.set_defaults(func=cmd_tune)


def _parse_bounds(items):
    out = {}
    for item in items:
        name, sep, rng = item.partition("=")
        lo, sep2, hi = rng.partition(":")
        if not sep or not sep2:
            raise ParameterError(f"--bound expects NAME=LO:HI, got {item!r}")
        try:
            out[name.strip()] = (float(lo), float(hi))
        except ValueError:
            raise ParameterError(f"--bound {name}: expected two numbers LO:HI, got {rng!r}") from None
    return out


def _csv_list(text, what, convert=str):
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ParameterError(f"{what} must not be empty")
    try:
        return [convert(t) for t in items]
    except ValueError:
        raise ParameterError(f"{what}: cannot read {text!r}") from None


def cmd_tune(args):
    from . import batch, controllers, tuning

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {args.out!r} exists and is not a folder")
    seeds = _csv_list(args.seeds, "--seeds", int) if args.seeds else [args.seed]
    if any(s < 0 for s in seeds):
        raise ParameterError(f"--seeds must be non-negative integers, got {args.seeds!r}")
    budget = args.budget if args.budget is not None else (125 if args.method == "nlp" else 1250)
    tuning._check_budget(budget)
    ctrl = controllers.get(args.controller, tuned=False)
    start = load_gains_file(args.gains, ctrl) if args.gains else {}
    key = ctrl.provenance.get("design", ctrl.name)  # a user's design is rebuilt from its file in every worker
    problem = tuning.TuningProblem(key, start=start, scenarios=tuple(_csv_list(args.scenario, "--scenario")),
                                   seeds=tuple(seeds), horizon=args.horizon, effort=args.effort,
                                   names=tuple(_csv_list(args.tune, "--tune")) if args.tune else None,
                                   bounds=_parse_bounds(args.bound), jit=not args.no_jit, vehicle=args.vehicle,
                                   chatter=args.chatter, saturation=args.saturation, aggregate=args.aggregate)
    if args.method == "ga" and (args.pop_size < 2 or budget < args.pop_size):
        raise ParameterError(f"--budget {budget:g} must be at least one population (--pop-size {args.pop_size})")
    if args.method == "nlp" and args.starts < 1:
        raise ParameterError(f"--starts must be >= 1, got {args.starts}")
    progress = _say(args)
    with batch.Evaluator(workers=args.workers, dask=args.dask) as ev:
        if args.method == "nlp":
            result = tuning.tune_nlp(problem, budget=budget, starts=args.starts, seed=args.seed, evaluator=ev,
                                     progress=progress)
        else:
            result = tuning.tune_ga(problem, budget=int(budget), pop_size=args.pop_size, seed=args.seed,
                                    evaluator=ev, progress=progress)
    result.details["provenance"] = {"command": "afotis " + " ".join(args.argv),
                                    **({"design": designs.record(ctrl)} if designs.record(ctrl) else {})}
    result.write(out)
    if args.json:
        print(result.to_json())
    else:
        print(f"{args.method} tuning of {ctrl.name} on {', '.join(problem.scenarios)} (seeds {seeds}), "
              f"horizon {args.horizon or 'full'}: cost {result.cost_default:.6g} (start) -> {result.cost:.6g}, "
              f"{result.evaluations:.1f} evaluations, {result.wall:.1f} s")
        defaults = ctrl.gains(start)
        for n in problem.box.names:
            lo, hi = problem.box.as_dict()[n]
            print(f"  {n:<12} {defaults[n]:10.5g} -> {result.gains[n]:10.5g}   [{lo:g}, {hi:g}]")
        print(f"wrote {out}/gains.json, result.json, history.csv, history.png "
              f"(use: afotis simulate --controller {key} --gains {out}/gains.json)")
    return 0


def _add_reproduce(sub):
    p = sub.add_parser("reproduce", help="rerun the paper's evaluation (S1–S4) and write report.md",
                       description="Fly SMC, FOGSMC, FOTISMC and AFOTISMC with their shipped tuned gains "
                                   "through S1, S2 (Monte Carlo), S3 (ground effect off/on) and S4 (α sweep); "
                                   "write DIR/report.md with tables, the paper's claims and verdicts, "
                                   "figures, results.json and the exact settings.")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--quick", action="store_true", help="shortened campaign (20 s paths, 4 seeds) for CI")
    p.add_argument("--seeds", type=int, default=100, help="S2 Monte Carlo seeds (default 100)")
    p.add_argument("--gain-set", choices=["ga", "nlp", "hand"], default="ga",
                   help="gains: GA-tuned (default), NLP-tuned, or hand-set defaults")
    p.add_argument("--vehicle", help="comma-separated vehicles of the S5 section (default: every preset); "
                                     "S1–S4 are the paper's vehicle")
    p.add_argument("--controllers", help="comma-separated controllers flown beside the paper's four in the S1, S2, "
                                         "S3 and S5 tables: your designs FILE.py:FACTORY or other registered names "
                                         "(the claims compare the paper's four, which are always flown)")
    _batch_options(p, workers=2)
    p.set_defaults(func=cmd_reproduce)


def cmd_reproduce(args):
    import time
    from . import batch, reproduce

    t0 = time.perf_counter()
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {args.out!r} exists and is not a folder")
    if args.seeds < 1:
        raise ParameterError(f"--seeds must be >= 1, got {args.seeds}")
    from . import vehicles
    plan = reproduce.Plan.quick() if args.quick else reproduce.Plan(s2_seeds=tuple(range(args.seeds)))
    if args.controllers is not None:
        from . import controllers
        extra = []
        for c in _csv_list(args.controllers, "--controllers"):
            controllers.get(c, tuned=False)  # an unknown name or a broken design is named before any run
            extra.append(designs.normalise(c) if designs.is_spec(c) else c)
        plan = dataclasses.replace(plan, extra=tuple(extra))
    if args.vehicle is not None:
        chosen = tuple(_csv_list(args.vehicle, "--vehicle"))
        for v in chosen:
            vehicles.params(v)
        plan = dataclasses.replace(plan, s5_vehicles=chosen)
    say = _say(args) or (lambda text: None)
    with batch.Evaluator(workers=args.workers, dask=args.dask) as ev:
        say(f"reproduce: {'quick' if args.quick else 'full'} campaign on {ev.backend} ({ev.workers} workers)")
        results = reproduce.campaign(plan, ev, args.gain_set,
                                     progress=None if args.quiet else batch.progress_counter("runs"))
        extra = reproduce.gain_set_comparison(plan, ev, args.gain_set)
        say("reproduce: S5, real vehicles")
        results["S5"] = reproduce.s5_campaign(plan, ev, args.gain_set,
                                              progress=None if args.quiet else batch.progress_counter("S5 runs"))
        extra += reproduce.s5_section(results["S5"], plan)
    say("reproduce: time series for the figures")
    ser = reproduce.series(plan, args.gain_set)
    report, figs = reproduce.write_report(results, ser, out, plan, args.gain_set, wall=time.perf_counter() - t0,
                                          extra=extra)
    print(f"wrote {report} ({len(figs)} figures, results.json) in {time.perf_counter() - t0:.1f} s")
    return 0


def _add_retune(sub):
    p = sub.add_parser("retune", help="regenerate the shipped tuned gains (GA and NLP, every compared controller)",
                       description="Tune SMC, FOGSMC, FOTISMC and AFOTISMC on S1 (full path) with the GA at the "
                                   "paper's budget and with the NLP route; write <name>.json / <name>.nlp.json.")
    p.add_argument("--out", help="folder (default: the package's shipped gains)")
    p.add_argument("--methods", help="comma-separated: ga, nlp (default both; ga for vehicles other than paper)")
    p.add_argument("--seed", type=_nonneg_int, default=0)
    p.add_argument("--vehicle", default="paper", help="vehicle preset (default paper); others tune on S5")
    p.add_argument("--controllers", help="comma-separated subset of smc, fogsmc, fotismc, afotismc")
    _batch_options(p, workers=2)
    p.set_defaults(func=cmd_retune)


def cmd_retune(args):
    from . import batch, reproduce, vehicles
    vehicles.params(args.vehicle)
    methods = _csv_list(args.methods or ("ga,nlp" if args.vehicle == "paper" else "ga"), "--methods")
    for m in methods:
        if m not in ("ga", "nlp"):
            raise ParameterError(f"--methods: unknown method {m!r} (known: ga, nlp)")
    ctrls = _csv_list(args.controllers, "--controllers") if args.controllers else None
    for c in ctrls or ():
        if c not in reproduce.COMPARED:
            raise ParameterError(f"--controllers: {c!r} is not a compared controller ({', '.join(reproduce.COMPARED)})")
    say = _say(args)
    with batch.Evaluator(workers=args.workers, dask=args.dask) as ev:
        paths = reproduce.retune(args.out, methods, ev, args.seed, progress=say, vehicle=args.vehicle,
                                 controllers_=ctrls)
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def build_parser():
    parser = _Parser(prog="afotis", description="Fractional-order sliding-mode control of quadrotors on CasADi.")
    parser.add_argument("--traceback", action="store_true",
                        help="on an error, also print the traceback (of your design's code, for a design error)")
    sub = parser.add_subparsers(dest="command", parser_class=_Parser, metavar="COMMAND")
    _add_simulate(sub)
    _add_fracop(sub)
    _add_derive(sub)
    _add_codegen(sub)
    _add_lyapunov(sub)
    _add_tune(sub)
    _add_reproduce(sub)
    _add_retune(sub)
    p = sub.add_parser("list", help="list controllers and scenarios")
    p.set_defaults(func=cmd_list)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = [str(a) for a in (sys.argv[1:] if argv is None else argv)]
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except AfotisError as exc:
        if args.traceback:
            import traceback
            cause = exc.__cause__ if exc.__cause__ is not None else exc
            traceback.print_exception(type(cause), cause, cause.__traceback__, file=sys.stderr)
        sys.stderr.write(f"afotis: error: {exc}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("afotis: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
