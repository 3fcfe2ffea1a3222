"""`afotis codegen`, `lyapunov`: C for the vehicle, and its reaching condition checked."""
from __future__ import annotations

import json
import sys

import numpy as np

from ..control import designs
from ..errors import ParameterError
from ..model import names
from .common import (
    _controller,
    _nonneg_int,
    _positive_float,
    _vehicle_params,
    add_command,
    gain_overrides,
)
from .options import (
    controller_option,
    gain_options,
    moments_option,
    quiet_option,
    scenario_option,
    vehicle_option,
)


def _add_codegen(sub):
    p = add_command(sub, "codegen", cmd_codegen)
    controller_option(p)
    gain_options(p)
    p.add_argument("--real", help="double or float (float32 literals and math); default double, float for "
                                  "--target crazyflie")
    p.add_argument("--h", type=float, help="control period baked in (default 0.001 s for the paper's vehicle, "
                                           "0.002 s — S5's 500 Hz, where its gains were tuned — for the others)")
    vehicle_option(p)
    moments_option(p, default=None, help_default="the model's Euler-axis torques (default for the paper's "
                                                 "vehicle; body moments for the real vehicles)")
    p.add_argument("--prefix", default="afotis_", metavar="NAME_",
                   help="prefix of every external C symbol, type and file (macros: upper case), so several "
                        "controllers link into one image (default afotis_)")
    p.add_argument("--target", default="host", metavar="{host,crazyflie}",
                   help="host: the C folder with demo, fuzz driver and Makefile (default); crazyflie: a Crazyflie "
                        "out-of-tree controller app (float, --vehicle crazyflie unless given)")
    p.add_argument("--tunable", metavar="NAMES",
                   help="gains kept as runtime data (PREFIXctrl_set_gains; the Crazyflie app's firmware parameters): "
                        "comma-separated names, 'default' (the gains tuning adjusts), 'all' (every gain but the "
                        "switches) or 'none' (default: 'default' for --target crazyflie, 'none' for host)")
    p.set_defaults(vehicle=None)
    p.add_argument("--out", required=True, help="output folder (created; must not hold other files)")
    p.add_argument("--build", action="store_true", help="also run make (demo, static library; host target)")
    p.add_argument("--no-preflight", action="store_true",
                   help="skip the preflight: by default the generated C is first compiled and flown on its vehicle "
                        "(S5 on seeds 0-2 for a vehicle with rotors, S1 for the paper's; hover, stop, velocity and "
                        "yaw-through-180° cases) and nothing is written if it diverges, chatters (> 2 /s), sits at "
                        "a limit (> 2 %%), has k̂ at its cap or wobbles in hover; skipping it is stated in the "
                        "generated header, README and controller.json")
    quiet_option(p)


def cmd_codegen(args):
    """generate a self-contained, stateful C99 controller

    Write a C99 folder: the CasADi-generated step, PREFIXctrl.h/.c (static struct, no heap), main.c demo, fuzz
    driver and Makefile.
    """
    from .. import codegen
    from ..model import scenarios, vehicles
    codegen.check_target(args.target)
    if args.target == "crazyflie":
        if args.build:
            raise ParameterError("--build builds the host target; build a Crazyflie app with make "
                                 "CRAZYFLIE_BASE=... in its folder (see its README.md)")
    if args.vehicle is None:  # the target's own vehicle unless one is named
        args.vehicle = "crazyflie" if args.target == "crazyflie" else "paper"
    args.real = args.real or ("float" if args.target == "crazyflie" else "double")
    ctrl = _controller(args)
    gains = gain_overrides(args, ctrl)
    ctrl.gains(gains)
    params = _vehicle_params(args)
    h = args.h if args.h is not None else (1e-3 if args.vehicle == "paper"
                                           else scenarios.get("S5").loop.control_period)
    moments = args.moments or vehicles.default_moments(args.vehicle)
    pre = codegen.check_prefix(args.prefix)
    tunable = codegen.check_tunable(ctrl, args.tunable or ("default" if args.target == "crazyflie" else "none"))
    log = args.target == "crazyflie"
    codegen.check_target(args.target, args.real, h)  # the target's own needs, and the output folder, before
    codegen.check_output_folder(args.out)  # the preflight's seconds of work
    if args.no_preflight:
        record = {"flown": False, "why": "--no-preflight"}
    else:
        from ..codegen import preflight
        # progress only on a terminal: piped stderr keeps to the one-line contract
        say = (lambda msg: print(f"preflight: {msg}", file=sys.stderr, flush=True)) \
            if not args.quiet and sys.stderr.isatty() else None
        res = preflight.preflight(ctrl, gains, real=args.real, h=h, params=params, moments=moments, prefix=pre,
                                  progress=say, tunable=tunable, log=log)
        if not res.passed:
            # the shipped sets are tuned in the model's Euler torques: body moments fly another loop
            retune = (f"afotis tune --controller {args.controller} --vehicle {args.vehicle} --moments body"
                      if moments == "body" else None)
            raise preflight.PreflightError(preflight.refusal(res, retune))
        record = res.to_dict()
    out = codegen.generate(ctrl, args.out, gains=gains, real=args.real, h=h, params=params, moments=moments,
                           prefix=pre, target=args.target, preflight=record, tunable=tunable, log=log)
    if args.build:
        codegen.build(out, "all")
    meta = json.loads((out / "controller.json").read_text())
    print(f"wrote {out}/: {ctrl.name} ({args.real}, {args.vehicle}, h = {h:g} s, {moments} moments), "
          f"{len(meta['initial_memory'])} memory reals, "
          f"{meta['instructions']} operations per step" + (f"; built {pre}demo, lib{pre}ctrl.a" if args.build else ""))
    if tunable:
        group = f"; parameter group {codegen.crazyflie_group(pre)}" if args.target == "crazyflie" else ""
        print(f"runtime gains ({pre}ctrl_set_gains{group}): {', '.join(tunable)}")
    print(f"preflight: {codegen.preflight_text(record)}")
    if args.target == "crazyflie":
        print(f"Crazyflie app: make -C {out} CRAZYFLIE_BASE=/path/to/crazyflie-firmware && make -C {out} cload "
              f"(see {out}/README.md)")
    else:
        print(f"build by hand: make -C {out}   (demo: {out}/{pre}demo input.csv output.csv)")
    return 0


def _add_lyapunov(sub):
    p = add_command(sub, "lyapunov", cmd_lyapunov)
    controller_option(p)
    scenario_option(p, default="S2")
    p.add_argument("--channel", help="one channel (default: all six)")
    vehicle_option(p, params=False)
    gain_options(p)
    p.add_argument("--box", help="TOML box: e, edot, mem, f, qdd_d, khat = [lo, hi]; optional rho, eta")
    p.add_argument("--eta", type=float, help="η of the reaching condition (default 0.1)")
    p.add_argument("--rho", type=float, help="disturbance bound for the worst case (default: measured, p99)")
    p.add_argument("--seed", type=_nonneg_int, default=0)
    p.add_argument("--starts", type=int, default=8, help="multi-start count of the worst-case NLP")
    p.add_argument("--duration", type=_positive_float, help="seconds to fly (default: the path's length)")
    p.add_argument("--out", help="output folder for lyapunov.json and the plots")
    p.add_argument("--json", action="store_true")
    quiet_option(p)


def cmd_lyapunov(args):
    """check the reaching condition along a flight and as a worst case

    Along a simulated flight: fraction of time s ṡ ≤ −η|s| holds outside the boundary layer, worst violation,
    reaching times, adaptive gain vs ρ + η. Worst case: IPOPT maximises s ṡ + η|s| over a box with |Δ| ≤ ρ, and
    bisects the smallest violation-free switching gain.
    """
    from ..analysis import lyapunov
    from ..control import controllers
    from ..model import scenarios, vehicles
    from ..sim import simulate
    params = vehicles.params(args.vehicle)
    ctrl = controllers.get(args.controller, tuned=args.gain_set, vehicle=args.vehicle)
    overrides = gain_overrides(args, ctrl)
    ctrl.defaults.update(ctrl.gains(overrides))  # the set checked is the set flown (and the one tune wrote)
    channels = [args.channel] if args.channel else list(names.CHANNELS)
    for ch in channels:
        lyapunov.check_channel(ch)
    box, rho_file, eta_file = lyapunov.load_box(args.box) if args.box else ({}, None, None)
    eta = args.eta if args.eta is not None else (eta_file if eta_file is not None else 0.1)
    rho_given = args.rho if args.rho is not None else rho_file
    lyapunov.check_box(box, rho_given if rho_given is not None else 0.0)
    lyapunov.check_eta(eta)  # before the flight, not after it
    if not 1 <= args.starts <= lyapunov.MAX_STARTS:
        raise ParameterError(f"--starts must lie in [1, {lyapunov.MAX_STARTS}], got {args.starts}")
    scen = scenarios.get(args.scenario)
    sim = simulate.Simulator.for_scenario(ctrl, scen, params=params, off=ctrl.switches_off())
    progress = None if args.quiet else simulate.progress_printer(f"{ctrl.name} {scen.name}")
    result = sim.run(duration=args.duration, disturbances=scen.with_seed(args.seed), progress=progress)
    along = lyapunov.along_trajectory(result, ctrl, eta, channels)
    report = {"controller": ctrl.name, "scenario": scen.name, "seed": args.seed, "eta": eta, "channels": {},
              **({"design": designs.record(ctrl)} if designs.record(ctrl) else {})}
    for ch in channels:
        entry = {k: v for k, v in along[ch].items() if k not in ("V", "Vdot")}
        rho = rho_given if rho_given is not None else entry["rho_measured_p99"]
        cond = lyapunov.channel_conditions(ctrl, ch, eta, h=sim.h * scen.loop.ratio(sim.h), params=params)
        loop = "pos" if ch in names.POSITION else "att"
        g = ctrl.gains()
        k_now = g.get(f"k_{loop}", entry.get("khat_final", 0.0)) * (g.get("k_yaw", 1.0) if ch == "psi" else 1.0)
        wc = lyapunov.worst_case(cond, k_now, rho, box, starts=args.starts, seed=args.seed)
        k_min = lyapunov.smallest_gain(cond, rho, box, starts=max(2, args.starts // 2), seed=args.seed)
        entry["worst_case"] = {"rho": rho, "k": k_now, "max_R": wc.value, "violation": wc.value > 0,
                               "maximiser": {n: (float(v) if np.ndim(v) == 0 else np.asarray(v).tolist())
                                             for n, v in wc.maximiser.items()},
                               "k_min_numeric": k_min, "k_analytic_rho_plus_eta": rho + eta}
        entry["verdict"] = lyapunov.channel_verdict(entry, wc.value)
        report["channels"][ch] = entry
    if args.out is not None:
        import matplotlib.pyplot as plt

        from ..files import atomic_folder
        with atomic_folder(args.out) as out:
            (out / "lyapunov.json").write_text(json.dumps(report, indent=2, default=float))
            for ch in channels:
                fig = lyapunov.lyapunov_plot(result, along, ch)
                fig.savefig(out / f"lyapunov_{ch}.png", dpi=100)
                plt.close(fig)
    if args.json:
        print(json.dumps(report, indent=2, default=float))
    else:
        print(f"{ctrl.name} on {scen.name} (seed {args.seed}), η = {eta:g}: reaching condition s·ṡ ≤ −η|s|")
        for ch, e in report["channels"].items():
            print(f"  {ch:<6} {e['verdict']}")
        print()
        print(f"{'channel':<8} {'holds':>7} {'worst':>9} {'at t':>8} {'reach':>8} {'|s0|/η':>8} {'ρ':>7} "
              f"{'k':>7} {'box max':>10} {'k_min':>7} {'ρ+η':>7}")
        for ch, e in report["channels"].items():
            w = e["worst_case"]
            print(f"{ch:<8} {e['holds_fraction'] * 100:6.1f}% {e['worst_violation']:9.3g} "
                  f"{(e['worst_time'] if e['worst_time'] is not None else float('nan')):8.3f} "
                  f"{e['reaching_time']:8.3f} {e['reaching_bound']:8.3g} {e['rho_measured_p99']:7.3f} {w['k']:7.3f} "
                  f"{w['max_R']:10.3g} {w['k_min_numeric']:7.3f} {w['k_analytic_rho_plus_eta']:7.3f}")
        print("holds: share of the time outside the boundary layer where the condition holds; worst, at t: its "
              "largest violation s·ṡ + η|s| and when; reach: time until |s| first enters the layer [s], "
              "|s0|/η its bound; ρ: the lumped disturbance the surface saw (99th percentile); k: the switching "
              "gain; box max: the largest s·ṡ + η|s| over the --box with |Δ| ≤ ρ (> 0 = violated); k_min: the "
              "smallest gain without violation over the box; ρ+η: the analytic bound.")
        if args.out:
            print(f"wrote {args.out}/lyapunov.json and lyapunov_<channel>.png")
    return 0
