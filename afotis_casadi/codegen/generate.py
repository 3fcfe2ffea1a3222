"""The generated folder: the step's C through the passes, the templates filled, controller.json; the
Crazyflie app."""
from __future__ import annotations

import json
from pathlib import Path

import casadi as ca

from .. import __version__
from ..control.cascade import CascadeController
from ..control.designs import record
from ..errors import CodegenError, ParameterError
from ..files import atomic_folder, check_writable, refuse_current_folder
from ..model.params import NOMINAL, QuadParams
from ..resources import templates
from ..sim.csource import drop_null_checks, fused_selects, inline_min_max, scheduled, static_helpers
from .function import _MOMENTS_DOC, PREFIX, ControllerFunctions, controller_functions
from .passes import (
    _bits,
    _literal,
    _work_sizes,
    accumulate_check,
    fast_powf,
    fast_trig,
    shortest_literals,
    silence_unused_parameters,
    to_float,
)

TEMPLATES = templates()
REALS = ("double", "float")
INPUT_MAX = 1e6


TARGETS = ("host", "crazyflie")


#: the Crazyflie's stabilizer loop rate (RATE_MAIN_LOOP), Hz
CRAZYFLIE_LOOP_HZ = 1000


def check_target(target, real=None, h=None):
    """A known target, with what it needs (when ``real`` and ``h`` are given): the Crazyflie app is float32
    (its M4F has no double FPU) and runs every N ticks of the 1 kHz stabilizer loop, so h must be a whole
    number of milliseconds."""
    if target not in TARGETS:
        raise ParameterError(f"unknown --target {target!r} (known: {', '.join(TARGETS)})")
    if target == "crazyflie" and real is not None:
        if real != "float":
            raise ParameterError(f"--target crazyflie needs --real float (the Cortex-M4F has no double FPU), "
                                 f"got {real!r}")
        ticks = h * CRAZYFLIE_LOOP_HZ
        if abs(ticks - round(ticks)) > 1e-9 or round(ticks) < 1:
            raise ParameterError(f"--target crazyflie runs on the 1 kHz stabilizer loop: --h must be a whole "
                                 f"number of milliseconds, got {h!r}")
    return target


def check_output_folder(out_dir) -> Path:
    """The output folder of :func:`generate`, refused if it is (or holds) the current folder or is not empty."""
    out = refuse_current_folder(out_dir, "output folder")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise ParameterError(f"output folder {str(out)!r} exists and is not empty")
    check_writable(out, "output folder")
    return out


#: the units of :func:`vehicle_limits`' entries (the header's comments and ``controller.json``)
LIMIT_UNITS = {"u1_max": "N, collective thrust", "u2_max": "N m, roll moment", "u3_max": "N m, pitch moment",
               "u4_max": "N m, yaw moment", "tilt_max": "rad, commanded tilt",
               "rotor_thrust_min": "N, one rotor", "rotor_thrust_max": "N, one rotor",
               "thrust_to_torque": "m, yaw moment per N of rotor thrust", "arm": "m, centre to rotor"}


def vehicle_limits(params: QuadParams) -> dict:
    """The limits a generated law holds its commands to, by the names of :data:`LIMIT_UNITS` (``None`` where the
    vehicle has no rotor range): what the header's ``#define``s and ``controller.json`` state."""
    lim, rng = params.lim, params.rotor_thrust_range
    return {"u1_max": lim.U1_max, "u2_max": lim.U2_max, "u3_max": lim.U3_max, "u4_max": lim.U4_max,
            "tilt_max": lim.tilt_max, "rotor_thrust_min": rng[0] if rng else None,
            "rotor_thrust_max": rng[1] if rng else None,
            "thrust_to_torque": params.thrust_to_torque if rng else None, "arm": params.l if rng else None}


def generate(controller: CascadeController, out_dir, gains=None, real="double", h=1e-3,
             params: QuadParams = NOMINAL, moments="euler", prefix=PREFIX, target="host", preflight=None,
             tunable=None, log=None) -> Path:
    """Write the C controller folder to ``out_dir`` (created; refused if it holds other files).

    Parameters
    ----------
    controller : CascadeController
        The controller generated.
    out_dir : path
        The folder written (atomically: a private sibling renamed into place).
    gains : dict, optional
        Gains baked in (default: the controller's).
    real : {"double", "float"}
        The C floating type; ``float`` rewrites the literals and the math to float (``sinf``, the project's
        float power, ...).
    h : float
        The control period baked in (s).
    params : QuadParams
        The vehicle (nominal parameters and limits) the law is generated for.
    moments : {"euler", "body"}
        What ``U2..U4`` are: derivations/01's Euler-axis torques (the simulator's plant) or the rigid-body moments of
        :func:`afotis_casadi.model.plant.body_moments` (what a real airframe needs).
    prefix : str
        Starts every external C symbol, type and file name (``afotis_ctrl_step`` → ``quad1_ctrl_step``) and,
        upper-cased, every macro, so several controllers link into one image.
    target : {"host", "crazyflie"}
        ``crazyflie`` writes a Crazyflie out-of-tree controller app instead (``Makefile``, ``Kbuild``,
        ``app-config``, ``README.md``, ``src/`` with the controller and its adapter ``PREFIXcf_controller.c``).
    preflight : dict, optional
        The record of :mod:`afotis_casadi.codegen.preflight` (``PreflightResult.to_dict()``, or
        ``{"flown": False}``), stated in ``controller.json``, the header and the Crazyflie README.
    tunable : str or sequence of str, optional
        The gains that stay data at run time (``PREFIXctrl_set_gains``; the Crazyflie app's parameter group):
        names, ``"default"`` (those tuning adjusts), ``"all"`` (every gain but the switches) or ``"none"``.
        Default: ``"default"`` for the Crazyflie target, ``"none"`` (every gain a literal) for the host.
    log : bool, optional
        Keep the law's internals of each step (``PREFIXctrl_log``: s per channel, k̂, rotor thrusts, saturation
        counts; the Crazyflie app's log group). Default: on for the Crazyflie target, off for the host.

    Returns
    -------
    Path
        The folder written.
    """
    if real not in REALS:
        raise ParameterError(f"--real must be double or float, got {real!r}")
    if not TEMPLATES.is_dir():
        raise CodegenError(f"C templates not found at {TEMPLATES} (a broken installation: reinstall afotis-casadi)")
    out = check_output_folder(out_dir)
    check_target(target, real, h)
    if tunable is None:
        tunable = "default" if target == "crazyflie" else "none"
    if log is None:
        log = target == "crazyflie"
    fns = controller_functions(controller, gains, params, h, moments, prefix, tunable, log)
    with atomic_folder(out, "output folder") as tmp:
        if target == "host":
            _write(tmp, controller, fns, gains, real, h, params, moments, prefix, preflight=preflight)
        else:
            _write_crazyflie(tmp, controller, fns, gains, real, h, params, moments, prefix, preflight)
    return out


def _write_crazyflie(out, controller, fns: ControllerFunctions, gains, real, h, params, moments, prefix,
                     preflight=None):
    """The Crazyflie app folder: the controller's C in ``src/`` with the adapter, the OOT build files."""
    src = out / "src"
    src.mkdir()
    _write(src, controller, fns, gains, real, h, params, moments, prefix, host_tools=False, preflight=preflight)
    mem0 = fns.initial_memory
    (src / "controller.json").replace(out / "controller.json")
    meta = json.loads((out / "controller.json").read_text())
    divider = int(round(h * CRAZYFLIE_LOOP_HZ))
    meta["target"] = {"name": "crazyflie", "divider": divider, "loop_hz": CRAZYFLIE_LOOP_HZ}
    (out / "controller.json").write_text(json.dumps(meta, indent=2))
    n_alloc = max(1, len(mem0))
    fields = dict(version=__version__, controller=controller.name, p=prefix, P=prefix.upper(), h=repr(h),
                  divider=divider, rate_hz=f"{CRAZYFLIE_LOOP_HZ / divider:g}", moments=_MOMENTS_DOC[moments],
                  struct_bytes=_struct_bytes(fns, n_alloc), preflight=preflight_text(preflight, markdown=True),
                  **_crazyflie_groups(fns, prefix))
    tpl = TEMPLATES / "crazyflie"
    for name, target in (("Makefile.in", out / "Makefile"), ("Kbuild.in", out / "Kbuild"),
                         ("app-config.in", out / "app-config"), ("README.md.in", out / "README.md"),
                         ("src_Kbuild.in", src / "Kbuild"), ("cf_app.c.in", src / f"{prefix}cf_app.c"),
                         ("cf_controller.c.in", src / f"{prefix}cf_controller.c")):
        target.write_text((tpl / name).read_text().format(**fields))


def _parts(fns: ControllerFunctions, real, prefix, source) -> dict:
    """The template fields of the runtime gains and the log (``parts/``): empty where the law has neither."""
    P, lit, tpl = prefix.upper(), (lambda v: _literal(v, real)), TEMPLATES / "parts"
    fields = dict(gains_defines="", gains_api="", gains_impl="", log_defines="", log_api="", log_impl="",
                  extra_fields="", init_gains="", theta_arg="", log_res="", n_arg=4, n_res=3,
                  gains_note="every gain a literal", baked="gains")
    if fns.tunable:
        sz_w, sz_iw = _work_sizes(source, f"{prefix}ctrl_gains_casadi")
        if sz_w or sz_iw:
            raise CodegenError(f"the runtime gains' function needs a work vector ({sz_w}, {sz_iw}): not supported")
        big = 3.4028234663852886e38 if real == "float" else 1.7976931348623157e308
        hi = [(d.upper, d.closed_upper) if d.upper != float("inf") else (big, True) for d in fns.domains]
        g = dict(p=prefix, P=P, n_gains=len(fns.tunable), n_theta=fns.theta.nnz_out(0),
                 gain_index_defines="\n".join(f"#define {P}GAIN_{n.upper()} {i}" for i, n in enumerate(fns.tunable)),
                 gain_names=", ".join(f'"{n}"' for n in fns.tunable), gains0=", ".join(lit(v) for v in fns.gains0),
                 gain_lo=", ".join(lit(d.lower) for d in fns.domains), gain_hi=", ".join(lit(v) for v, _ in hi),
                 gain_closed=", ".join(str(int(d.closed_lower) + 2 * int(c)) for d, (_, c) in zip(fns.domains, hi)),
                 domain_text="; ".join(f"{d.name} {'[' if d.closed_lower else '('}{d.lower:g}, {d.upper:g}"
                                       f"{']' if d.closed_upper else ')'}" for d in fns.domains))
        for key, name in (("gains_defines", "gains_defines.h.in"), ("gains_api", "gains_api.h.in"),
                          ("gains_impl", "gains.c.in")):
            fields[key] = (tpl / name).read_text().format(**g)
        fields.update(extra_fields=f"    {prefix}real gains[{P}N_GAINS];       /* the runtime gains in force */\n"
                                   f"    {prefix}real theta[2][{P}N_THETA];   /* their derived values: theta[tcur] in "
                                   f"force, the other a candidate */\n    uint32_t tcur;\n",
                      init_gains=f"\n    (void){prefix}gains_apply(c, {prefix}ctrl_gains0, 0);  /* theta of the "
                                 f"generated gains */",
                      theta_arg="\n    arg[4] = c->theta[c->tcur & 1u];", n_arg=5,
                      gains_note=f"the runtime ones: {prefix}ctrl_gains0", baked="the other gains")
    if fns.log_names:
        g = dict(p=prefix, P=P, n_log=len(fns.log_names), log_list=", ".join(fns.log_names),
                 log_index_defines="\n".join(f"#define {P}LOG_{n.upper()} {i}" for i, n in enumerate(fns.log_names)),
                 log_names=", ".join(f'"{n}"' for n in fns.log_names))
        for key, name in (("log_defines", "log_defines.h.in"), ("log_api", "log_api.h.in"), ("log_impl", "log.c.in")):
            fields[key] = (tpl / name).read_text().format(**g)
        fields["extra_fields"] += f"    {prefix}real log[{P}N_LOG];          /* the law's internals, last step */\n"
        fields.update(log_res="\n    res[3] = c->log;", n_res=4)
    return fields


def _struct_bytes(fns: ControllerFunctions, n_alloc) -> int:
    """sizeof the float controller struct (no work vector): memory ×2, counters, and the gains' and log's arrays."""
    n_theta = fns.theta.nnz_out(0) if fns.theta is not None else 0
    return 4 * (2 * n_alloc + 4 + (len(fns.tunable) + 2 * n_theta + 1 if fns.tunable else 0) + len(fns.log_names))


def crazyflie_group(prefix) -> str:
    """The firmware parameter group of a generated app (its log group adds ``log``): the prefix without its
    trailing underscores (``afotis_`` → ``afotis``)."""
    return prefix.rstrip("_") or "afotis"


def _crazyflie_groups(fns: ControllerFunctions, prefix) -> dict:
    """The adapter's template fields for its parameter and log groups (``parts/cf_*.c.in``)."""
    P, group, tpl = prefix.upper(), crazyflie_group(prefix), TEMPLATES / "parts"
    fields = dict(params_block="", log_block="", init_params="", step_params="", group=group,
                  param_text="none (every gain a literal)", log_text="none", gains_text="every gain baked in")
    if fns.tunable:
        entries = "\n".join(f"PARAM_ADD_WITH_CALLBACK(PARAM_FLOAT, {n}, &{prefix}cf_param[{P}GAIN_{n.upper()}], "
                            f"&{prefix}cf_gains_changed)" for n in fns.tunable)
        fields["params_block"] = (tpl / "cf_params.c.in").read_text().format(
            p=prefix, P=P, group=group, first=fns.tunable[0], param_entries=entries,
            gains0=", ".join(_literal(v, "float") for v in fns.gains0))
        fields.update(init_params=f"\n    {prefix}cf_apply_params();  /* the parameters' gains: they persist across "
                                  f"take-offs */",
                      step_params=f"\n        if ({prefix}cf_param_dirty) {prefix}cf_apply_params();  /* written "
                                  f"since the last step */",
                      param_text=", ".join(f"`{group}.{n}`" for n in fns.tunable),
                      gains_text=f"{len(fns.tunable)} gains as firmware parameters, the others baked in")
    if fns.log_names:
        rows = [f"LOG_ADD(LOG_FLOAT, {n}, &{prefix}cf_ctrl.log[{P}LOG_{n.upper()}])" for n in fns.log_names]
        rows += [f"LOG_ADD(LOG_FLOAT, U{i + 1}, &{prefix}cf_U[{i}])" for i in range(4)]
        rows.append(f"LOG_ADD(LOG_UINT32, rejected, &{prefix}cf_ctrl.rejected)")
        if fns.tunable:
            rows.append(f"LOG_ADD(LOG_UINT32, gain_rej, &{prefix}cf_gain_rejects)")
        fields["log_block"] = (tpl / "cf_log.c.in").read_text().format(p=prefix, P=P, group=group,
                                                                         log_entries="\n".join(rows))
        names = [*fns.log_names, "U1", "U2", "U3", "U4", "rejected"] + (["gain_rej"] if fns.tunable else [])
        fields["log_text"] = ", ".join(f"`{group}log.{n}`" for n in names)
    return fields


#: the host tools among the templates (left out of a firmware app's sources)
HOST_TOOLS = ("main.c.in", "fuzz.c.in", "Makefile.in")


def preflight_text(record, markdown=False) -> str:
    """What the generated files say of the preflight (``record``: :mod:`afotis_casadi.codegen.preflight`'s)."""
    if record is None:
        return "not flown (generated through the Python API, without afotis codegen's preflight)"
    if not record.get("flown"):
        return "NOT FLOWN: generated with --no-preflight; nothing checked that this controller flies"
    runs = [r for r in record["runs"] if r.get("chattering") is not None]
    ci = max(r["chattering"] for r in runs)
    sat = max(r["saturation"] for r in runs)
    cases = ", ".join(dict.fromkeys(r["case"] for r in record["runs"]))
    text = (f"passed — this code flown on its vehicle ({cases}; {len(record['runs'])} flights, control period "
            f"{record['period']:g} s): no divergence, largest torque chattering index {ci:.3g} /s, torques at a "
            f"limit at most {100 * sat:.3g} % of the time, k̂ never at its cap (numbers in controller.json)")
    return ("**" + text.replace(" — ", "** — ", 1)) if markdown else text


def _write(out, controller, fns: ControllerFunctions, gains, real, h, params, moments, prefix=PREFIX,
           host_tools=True, preflight=None):
    f, mem0, layout = fns.step, fns.initial_memory, fns.layout
    name = f"{prefix}ctrl_casadi"
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": True, "casadi_real": "double", "casadi_int": "int"})
    cg.add(f)  # first: casadi_f0, the step the passes rewrite
    if fns.theta is not None:
        cg.add(fns.theta)
    cg.generate(str(out) + "/")
    for fname in (f"{name}.c", f"{name}.h"):
        p = out / fname
        text = p.read_text()
        is_c = fname.endswith(".c")
        if fname.endswith("ctrl_casadi.c"):
            text = scheduled(fused_selects(text), last_output=2)
        if is_c:
            text = static_helpers(drop_null_checks(inline_min_max(silence_unused_parameters(text), exact=False)))
            if fname.endswith("ctrl_casadi.c"):
                text = accumulate_check(text, prefix)
        if real == "float":
            text = to_float(text)
            if is_c:
                text = fast_trig(fast_powf(text, prefix), prefix)
        else:
            text = shortest_literals(text)
        p.write_text(text)
    lit = lambda v: _literal(v, real)
    lim = params.lim
    P = prefix.upper()
    sz_w, sz_iw = _work_sizes((out / f"{name}.c").read_text(), name)
    work = (f"    {prefix}real w[{sz_w}];           /* work vector of the generated step */\n" if sz_w else "") + \
           (f"    int iw[{sz_iw}];                  /* its integer work vector */\n" if sz_iw else "")
    u = "u" if real == "float" else "ull"
    limits = vehicle_limits(params)
    defines = "\n".join(f"#define {P}{n.upper()} {lit(v)}  /* {LIMIT_UNITS[n]} */" for n, v in limits.items()
                         if v is not None)
    source = (out / f"{name}.c").read_text()
    parts = _parts(fns, real, prefix, source)
    fields = dict(version=__version__, controller=controller.name, real=real, h=repr(h), h_lit=lit(h),
                  p=prefix, P=P, n_mem=len(mem0), n_mem_alloc=max(1, len(mem0)), work_fields=work, **parts,
                  w_arg="c->w" if sz_w else "0", iw_arg="c->iw" if sz_iw else "0",
                  input_max_lit=lit(INPUT_MAX),
                  abs_mask=("0x7fffffff" if real == "float" else "0x7fffffffffffffff") + u,
                  input_max_bits=f"{_bits(INPUT_MAX, real):#x}{u}", sign_shift=31 if real == "float" else 63,
                  memory_layout=", ".join(f"{n}[{s}]" for n, s in layout) or "none",
                  mem0=", ".join(lit(v) for v in mem0) or lit(0),
                  safe_command=", ".join(lit(v) for v in (params.m * params.g, 0, 0, 0)),
                  U1_max=repr(params.U1_max), U2_max=repr(lim.U2_max), U3_max=repr(lim.U3_max),
                  U4_max=repr(lim.U4_max), moments=_MOMENTS_DOC[moments], limit_defines=defines,
                  allocation_text=(f"per axis, then allocated to the rotors with priority\n *   roll/pitch, "
                                   f"collective thrust, yaw (each rotor's thrust in [{P}ROTOR_THRUST_MIN, "
                                   f"{P}ROTOR_THRUST_MAX])"
                                   if params.rotor_thrust_range else "per axis (an ideal actuator)"),
                  limits_text="thrust N, moments N m, tilt rad" + (
                      "" if params.rotor_thrust_range else "; an ideal actuator (no rotor range): per axis only"),
                  uint_type="uint32_t" if real == "float" else "uint64_t",
                  exponent_mask="0x7f800000u" if real == "float" else "0x7ff0000000000000ull",
                  subnormal="1e-39" if real == "float" else "1e-309",
                  extra_warnings="-Wdouble-promotion -Wfloat-conversion" if real == "float" else "",
                  preflight=preflight_text(preflight).replace("*/", "* /"),
                  # a law that does not read t (all but FOGSMC) skips the counter's conversion each step
                  time_line=f"t = {prefix}ctrl_time(c);" if f.which_depends("t", ["U", "mem_next"])[0]
                  else "t = 0; /* this law does not read t */")
    for tpl in TEMPLATES.glob("*.in"):
        if not host_tools and tpl.name in HOST_TOOLS:
            continue
        target = tpl.name[:-3]
        if target.startswith(PREFIX):
            target = prefix + target[len(PREFIX):]
        (out / target).write_text(tpl.read_text().format(**fields))
    meta = {"controller": controller.name, "description": controller.description, "real": real, "h": h,
            "moments": moments, "prefix": prefix, "time": "t = k h, k = k_hi 2^32 + k_lo (uint32 words)",
            "gains": controller.gains(gains), "memory_layout": layout,
            "runtime_gains": [{"name": d.name, "value": float(v), "lower": d.lower, "upper": d.upper,
                               "closed_lower": d.closed_lower, "closed_upper": d.closed_upper}
                              for d, v in zip(fns.domains, fns.gains0)],
            "theta_size": fns.theta.nnz_out(0) if fns.theta is not None else 0, "log": list(fns.log_names),
            "initial_memory": mem0.tolist(),
            "limits": {n: {"value": v, "unit": LIMIT_UNITS[n]} for n, v in limits.items() if v is not None},
            "safe_command": [params.m * params.g, 0, 0, 0], "input_max": INPUT_MAX, "instructions": f.n_instructions(),
            "generator": f"afotis-casadi {__version__}, CasADi {ca.__version__}"}
    if preflight is not None:
        meta["preflight"] = preflight
    if record(controller):
        meta["design"] = record(controller)
    (out / "controller.json").write_text(json.dumps(meta, indent=2))
