"""`afotis simulate`, `list`, `fracop`, `derive`: flying and inspecting one controller."""
from __future__ import annotations

import dataclasses
import json
import math
import sys

from ..control import designs
from ..errors import ParameterError
from .common import (
    _controller,
    _nonneg_int,
    _positive_float,
    _positive_int,
    _vehicle_params,
    add_command,
    gain_overrides,
)
from .options import (
    compile_option,
    controller_option,
    gain_options,
    moments_option,
    quiet_option,
    scenario_option,
    vehicle_option,
)


def _add_simulate(sub):
    p = add_command(sub, "simulate", cmd_simulate)
    scenario_option(p, default="S1")
    controller_option(p, default="smc")
    vehicle_option(p)
    p.add_argument("--reference", help="TOML waypoint file replacing the scenario's path")
    p.add_argument("--duration", type=_positive_float, help="seconds to fly (default: the path's length)")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="seed of every random draw (default 0)")
    p.add_argument("--ground-effect", action="store_true", help="include Cheeseman–Bennett ground effect")
    p.add_argument("--wind", choices=["scenario", "none", "wind-like", "dryden"], default="scenario",
                   help="wind model (default: the scenario's); dryden = MIL-F-8785C turbulence")
    p.add_argument("--wind-speed", type=float, default=7.72,
                   help="Dryden W20, wind speed at 20 ft in m/s (default 7.72 = 15 kt, light turbulence)")
    gain_options(p)
    p.add_argument("--h", type=float, default=1e-3, help="step size in s (default 0.001)")
    p.add_argument("--integrator", choices=["euler", "rk4"], default="euler")
    moments_option(p)
    p.add_argument("--control-period", type=float, metavar="T_C",
                   help="controller period, a whole multiple of --h, with zero-order hold (default: the "
                        "scenario's; S5 0.002)")
    p.add_argument("--delay", type=int, metavar="N_D", help="delay in control periods (default: the scenario's)")
    p.add_argument("--noise", choices=["scenario", "none", "typical"], default="scenario",
                   help="sensor noise: the scenario's (S5: typical), none, or typical mocap + IMU levels")
    compile_option(p)
    p.add_argument("--decimate", type=_positive_int, default=1, metavar="N",
                   help="keep states and records every N-th step in timeseries.npz/.csv and the figures (the "
                        "metrics still use every step)")
    p.add_argument("--out", help="output folder (created; omitted = print only)")
    p.add_argument("--csv", action="store_true", help="also write timeseries.csv")
    p.add_argument("--record", choices=["light", "full"], default="light",
                   help="what timeseries.npz/.csv keep — light (default): 100 samples/s in float32; full: every "
                        "step in float64. Metrics and figures always use every step")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON on stdout")
    quiet_option(p)


def simulate_from_args(args):
    """Build and run the simulation an ``afotis simulate`` command line describes."""
    from ..model import references, scenarios
    from ..model.loop import TYPICAL
    from ..sim import simulate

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
        if not (math.isfinite(args.wind_speed) and 0 <= args.wind_speed <= 60):
            raise ParameterError(f"--wind-speed must be a number in [0, 60] m/s (W20; 60 m/s is beyond any "
                                 f"flyable gust), got {args.wind_speed!r}")
        dist = dataclasses.replace(dist, wind_like=False, dryden_w20=args.wind_speed)
    gains = gain_overrides(args, ctrl)
    ctrl.gains(gains)  # validate before building anything
    sim = simulate.Simulator.for_scenario(ctrl, scen, params=params, h=args.h, reference=ref,
                                          ground=args.ground_effect or scen.ground_effect,
                                          integrator=args.integrator, jit=not args.no_compile, loop=loop,
                                          moments=args.moments, off=ctrl.switches_off(gains))
    progress = None if args.quiet else simulate.progress_printer(f"{ctrl.name} {scen.name}")
    result = sim.run(duration=args.duration, disturbances=dist, gains=gains, progress=progress,
                     record=run_record(args, sim.h),
                     info={"scenario": scen.name, "seed": args.seed, "wind": args.wind, "gain_set": args.gain_set,
                           "gains_source": ctrl.provenance.get("source"), "vehicle": args.vehicle,
                           **({"design": designs.record(ctrl)} if designs.record(ctrl) else {})})
    result.info["timing"] = {**sim.timing, "compiled": sim.jit}
    return result


def _table(metrics):
    lines = ["channel   IAE", "-------  --------"]
    lines += [f"{c:<7}  {v:8.4g}" for c, v in metrics["IAE"].items()]
    ch = metrics["chattering"]
    lines += ["", "input     ISI          TV   chatter/s  at limit  >10 Hz",
              "-----  ----------  ----------  ---------  --------  ------"]
    lines += [f"{n:<5}  {metrics['ISI'][n]:10.4g}  {metrics['TV'][n]:10.4g}  {ch['index'][n]:9.4g}  "
              f"{ch['saturation'][n] * 100:7.2f}%  {ch['hf_power'][n] * 100:5.1f}%" for n in metrics["ISI"]]
    return "\n".join(lines)


#: more than this share of the time at a limit is an actuator held there
LIMIT_WARNING = 0.10


def flight_warnings(metrics) -> list:
    """One line per input whose chattering index passes 1 /s or that spends more than 10 % of the flight at
    its limit (an unflyable command, however good the IAE)."""
    from ..sim.metrics import CHATTER_THRESHOLD
    ch = metrics["chattering"]
    out = []
    for u, v in ch["index"].items():
        sat = ch["saturation"][u]
        if v > CHATTER_THRESHOLD or sat > LIMIT_WARNING:
            out.append(f"warning: {u} " + " and ".join(
                w for w in ((f"swings through its range {v:.3g} times a second (chattering index > "
                             f"{CHATTER_THRESHOLD:g} /s)" if v > CHATTER_THRESHOLD else ""),
                            (f"is at its limit {sat:.0%} of the time" if sat > LIMIT_WARNING else "")) if w))
    return out


#: the light record's rate (samples/s): every figure's detail at 155 s, a tenth of S1's rows at 1 kHz
LIGHT_RATE = 100.0


def light_every(h):
    """The stride of the light record at step ``h``: 100 samples/s (every 10th step at 1 kHz)."""
    return max(1, round(1.0 / (LIGHT_RATE * h)))


def run_record(args, h):
    """What the run keeps (:meth:`Simulator.run`'s ``record``): ``--decimate N`` N; a light record without
    figures only the rows it saves (and the metric columns at every step), so no full-rate rows are ever
    written; else every step (the figures are drawn from every step)."""
    if args.decimate != 1:
        return args.decimate
    if args.record == "light" and args.no_plots:
        return light_every(h)
    return "full"


def saved_rows(result, args):
    """``(every, dtype)`` of what the run's files keep, of the rows the result holds: ``--record light``
    100 samples/s in float32 (rows already kept that way, or decimated with ``--decimate``, as they are),
    ``full`` every step in float64."""
    import numpy as np
    if args.record == "full" or args.decimate != 1:
        return 1, None
    return (1 if result.stride > 1 else light_every(result.h)), np.float32


def _write_run(out, summary, result, args, plots):
    (out / "metrics.json").write_text(json.dumps(summary, indent=2, default=str))
    every, dtype = saved_rows(result, args)
    result.save(out / "timeseries.npz", every=every, dtype=dtype)
    if args.csv:
        import numpy as np
        cols = ["t"] + [f"state_{n}" for n in _state_names()] + result.names
        data = np.column_stack([result.t, result.x, result.record])[::every]
        np.savetxt(out / "timeseries.csv", data, delimiter=",", header=",".join(cols), comments="",
                   fmt="%.9g" if dtype is not None else "%.18e")
    if not args.no_plots:
        plots.save_figures(result, out)


def cmd_simulate(args):
    """fly a controller through a scenario and write metrics, series, figures

    Fly a controller through a scenario (docs/simulate.md); writes metrics.json, timeseries.npz and PNG figures
    into --out.
    """
    from ..files import atomic_folder, check_output_folder
    from ..sim import metrics
    if args.out is not None:
        check_output_folder(args.out)  # before the flight, not after it
    result = simulate_from_args(args)
    summary = metrics.summary(result)
    summary["timing"] = result.info.pop("timing", None)
    summary["info"] = result.info
    if args.out is not None:
        with atomic_folder(args.out) as out:
            _write_run(out, summary, result, args, None if args.no_plots else _plots())
    for w in flight_warnings(summary):
        print(w, file=sys.stderr)
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
    else:
        print(f"{result.info['controller']} on {result.info['scenario']} ({result.info['reference']}), "
              f"{summary['duration']:.1f} s, seed {result.info['seed']}, vehicle {result.info['vehicle']}")
        print(_table(summary))
        if args.out:
            print(f"wrote {args.out}/metrics.json, timeseries.npz" + ("" if args.no_plots else ", figures"))
    return 0


def _plots():
    from ..analysis import plots  # matplotlib: not imported for --no-plots
    return plots


def _state_names():
    from ..model.plant import STATE_NAMES
    return STATE_NAMES


def cmd_list(args):
    from ..control import controllers
    from ..model import scenarios
    print("controllers (gains of the paper's vehicle's default set; widths, cutoffs, crossovers and dead zones "
          "0 = off; yaw ratios: ψ uses <name>_att · <name>_yaw, vertical ratios: z uses <name>_pos · <name>_z, "
          "1 = the loop's value):")
    for name in controllers.REGISTRY:
        c = controllers.get(name)
        print(f"  {name:<10} {c.description} [{c.provenance.get('source')}]")
        values = c.gains()
        yaw, vert = set(c.ratio_names("yaw")), set(c.ratio_names("z"))
        fixed = {n for n, gs in c.gain_specs() if not gs.tunable} - yaw - vert
        for label, names in (("gains", [n for n in c.gain_names if n not in fixed | yaw | vert]),
                             ("regularisation", [n for n in c.gain_names if n in fixed]),
                             ("yaw ratios", [n for n in c.gain_names if n in yaw]),
                             ("vertical ratios", [n for n in c.gain_names if n in vert])):
            print(f"  {'':<10} {label}: " + ", ".join(f"{n}={values[n]:.4g}" for n in names))
    print("scenarios:")
    for s in scenarios.SCENARIOS.values():
        print(f"  {s.name:<10} {s.description}")
    from ..model import vehicles
    print("vehicles:")
    for v in vehicles.names():
        print(f"  {v:<12} {vehicles.about(v).get('description', '')}")
    return 0


def _add_fracop(sub):
    p = add_command(sub, "fracop", cmd_fracop)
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


def cmd_fracop(args):
    """frequency-response error of a fractional operator against (jω)^r

    Error table (max and RMS, full band and inner decade) of a realisation of D^r against the ideal (jω)^r
    (derivations/02).
    """
    from ..files import check_output_file, write_file_atomically
    from ..operators import fractional, frequency

    if args.plot is not None:  # refused before any work, not after it
        from matplotlib.figure import Figure
        check_output_file(args.plot, "--plot", set(Figure().canvas.get_supported_filetypes()))
    h = args.h if args.h is not None else 1e-3
    op = fractional.operator(args.order, args.method, h=h, N=args.N, band=tuple(args.band), memory=args.memory,
                             discretisation=args.discretisation, correction=args.correction)
    discrete = args.h is not None or args.method == "gl"
    judge = tuple(args.judge) if args.judge else tuple(args.band)
    table = frequency.error_table(op, judge, discrete=discrete)
    if args.plot:
        import matplotlib.pyplot as plt
        fig = frequency.bode_plot(op, judge, discrete=discrete)
        try:
            write_file_atomically(args.plot, lambda tmp: fig.savefig(tmp, dpi=110), "--plot")
        finally:
            plt.close(fig)
    if args.json:
        print(json.dumps({"operator": op.describe(), "discrete": discrete, "errors": table}, indent=2))
    else:
        print(frequency.format_table(op, table))
        print("(discrete realisation)" if discrete else "(continuous realisation; --h H for the discrete one)")
    return 0


def _add_derive(sub):
    p = add_command(sub, "derive", cmd_derive)
    controller_option(p)
    p.add_argument("--channel", required=True, help="x, y, z, phi, theta or psi")
    p.add_argument("--latex", action="store_true", help="LaTeX instead of plain text")
    p.add_argument("--json", action="store_true", help="everything as JSON (text and LaTeX)")


def cmd_derive(args):
    """show the derived sliding surface, ṡ, equivalent control and law

    Print s, ṡ, u_eq and u of one channel as the derivation engine derives them (derivations/03–06), the
    operators involved and operation counts.
    """
    from ..analysis import inspection
    from ..control import controllers
    ctrl = controllers.get(args.controller)
    rep = inspection.law_report(ctrl, args.channel)
    if designs.record(ctrl):
        rep["design"] = designs.record(ctrl)
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        print(inspection.format_report(rep, latex=args.latex))
    return 0
