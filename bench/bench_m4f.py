"""Generated controllers on an emulated Cortex-M4F (issue 14): instructions per step, image size, RAM.

Run: ``python bench/bench_m4f.py [--controllers smc,fogsmc,fotismc,afotismc] [--steps 200] [--vehicle V]
[--opt=-O2] [--gain NAME=VALUE ...]`` (needs
``arm-none-eabi-gcc`` with newlib — Debian: ``gcc-arm-none-eabi libnewlib-arm-none-eabi`` — and the PyPI
``unicorn`` engine, in the ``bench`` extra). Each controller is generated in float, cross-compiled with
``-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -Os -fno-math-errno`` (the Crazyflie firmware's
optimisation level; ``--opt -O2`` for another), linked with the bare-metal
harness of ``codegen/m4f/`` (startup with FPU enable, linker script, bench loop over recorded S1 states),
and run in Unicorn's Cortex-M4. The table gives the instructions per step (mean and max over the steps,
counted while the bench's ``bench_in_step`` flag is set), the image's ``.text`` (controller plus the libm and
libc it pulls in), ``.data``/``.bss``, ``sizeof(afotis_ctrl_t)`` and the deepest stack the run reached
(the RAM below the stack top is painted and checked), and the largest difference between the emulated
commands and the host's float build of the same code, relative to each command's limit.
Targets: AFOTISMC ≤ 2,000 instructions/step (2,349 with ``--vehicle crazyflie`` at ``-Os`` since the yaw shaper,
anti-windup and the rotor allocation joined the step: over it; docs/codegen.md has the table), SMC ≤ 1,000, ``.text`` ≤ 16 KiB, struct + stack ≤ 2 KiB. Instructions are not cycles: at 168 MHz an M4F runs roughly 1–1.5 cycles per instruction here.
"""
from __future__ import annotations

import argparse
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from afotis_casadi import codegen
from afotis_casadi.cli.common import parse_gains
from afotis_casadi.control import controllers
from afotis_casadi.errors import ParameterError
from afotis_casadi.model import references, scenarios, vehicles
from afotis_casadi.sim import simulate, toolchain

HARNESS = Path(__file__).resolve().parent.parent / "codegen" / "m4f"
M4F = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-Os", "-fno-math-errno"]
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-Wdouble-promotion"]
FLASH, RAM, RAM_SIZE = 0x08000000, 0x20000000, 128 * 1024
PAINT = 0xA5


def setup(name, vehicle="paper"):
    """``(controller, params, h, moments)`` as ``afotis codegen --vehicle`` uses them."""
    params = vehicles.params(vehicle)
    h = 1e-3 if vehicle == "paper" else 2e-3
    return controllers.get(name, vehicle=vehicle), params, h, vehicles.default_moments(vehicle)


def recorded_flight(name, n, vehicle="paper"):
    """n (state, reference) rows of the controller's own S1 flight, spread over the whole run."""
    ctrl, params, h, _ = setup(name, vehicle)
    sim = simulate.Simulator(ctrl, references.r155(), params=params, h=h)
    r = sim.run(disturbances=scenarios.get("S1").with_seed(0))
    refs = sim.reference_samples(r.t.size)
    idx = np.r_[np.arange(n // 2), np.linspace(n // 2, r.t.size - 1, n - n // 2).astype(int)]
    return r.x[idx].astype(np.float32), refs[idx].astype(np.float32)


def write_data(folder, states, refs):
    rows = lambda a: ",\n".join("{" + ", ".join(f"{float(v)!r}f" for v in row) + "}" for row in a)
    (folder / "bench_data.h").write_text(f"#define BENCH_N {len(states)}\n#include \"afotis_ctrl.h\"\n"
                                         "extern const afotis_real bench_states[BENCH_N][12];\n"
                                         "extern const afotis_real bench_refs[BENCH_N][12];\n"
                                         "/* recorded inputs live apart from .text, so .text is what firmware gets */\n"
                                         "#define BENCH_DATA __attribute__((section(\".bench_data\")))\n")
    (folder / "bench_data.c").write_text("#include \"bench_data.h\"\n"
                                         f"BENCH_DATA const afotis_real bench_states[BENCH_N][12] = {{{rows(states)}}};\n"
                                         f"BENCH_DATA const afotis_real bench_refs[BENCH_N][12] = {{{rows(refs)}}};\n")


def cross_compile(folder):
    """The linked ELF and a dict of section sizes and symbols."""
    for f in ("startup.c", "bench.c", "link.ld"):
        shutil.copy(HARNESS / f, folder / f)
    srcs = ["startup.c", "bench.c", "bench_data.c", "afotis_ctrl.c", "afotis_ctrl_casadi.c"]
    elf = folder / "bench.elf"
    cmd = ["arm-none-eabi-gcc", *M4F, *STRICT, "-ffunction-sections", "-fdata-sections", "-nostartfiles",
           "--specs=nano.specs", "-Wl,--gc-sections", "-T", "link.ld", "-o", elf.name, *srcs, "-lm"]
    p = subprocess.run(cmd, cwd=folder, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"cross-compile failed: {p.stderr[-2000:]}")
    subprocess.run(["arm-none-eabi-objcopy", "-O", "binary", elf.name, "bench.bin"], cwd=folder, check=True)
    syms = {}
    for line in subprocess.run(["arm-none-eabi-nm", "-S", elf.name], cwd=folder, capture_output=True,
                               text=True).stdout.splitlines():
        parts = line.split()
        if len(parts) == 4:
            syms[parts[3]] = (int(parts[0], 16), int(parts[1], 16))
        elif len(parts) == 3:
            syms[parts[2]] = (int(parts[0], 16), 0)
    sizes = {}
    for line in subprocess.run(["arm-none-eabi-size", "-A", elf.name], cwd=folder, capture_output=True,
                               text=True).stdout.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith("."):
            sizes[parts[0]] = int(parts[1])
    # the controller's own code, without the harness and the libraries
    objs = []
    for src in ("afotis_ctrl.c", "afotis_ctrl_casadi.c"):
        obj = src[:-2] + ".m4.o"
        subprocess.run(["arm-none-eabi-gcc", *M4F, *STRICT, "-ffunction-sections", "-c", src, "-o", obj],
                       cwd=folder, check=True)
        objs.append(obj)
    own = subprocess.run(["arm-none-eabi-size", *objs], cwd=folder, capture_output=True, text=True).stdout
    sizes["controller_text"] = sum(int(ln.split()[0]) for ln in own.splitlines()[1:])
    dis = subprocess.run(["arm-none-eabi-objdump", "-d", *objs], cwd=folder, capture_output=True, text=True).stdout
    # vfma/vfms in the controller's code: the source's explicit fmaf (range reductions) plus what GCC fused
    sizes["fused"] = len(toolchain.fused_instructions(dis, "arm-none-eabi"))
    undefined = subprocess.run(["arm-none-eabi-nm", "-u", *objs], cwd=folder, capture_output=True, text=True).stdout
    sizes["undefined"] = sorted({ln.split()[-1] for ln in undefined.splitlines() if ln.strip().startswith("U")})
    return elf, sizes, syms


def emulate(folder, syms, n):
    """Run the image in Unicorn's Cortex-M4: (instructions per step array, commands (n, 4), statuses,
    deepest stack in bytes)."""
    from unicorn import UC_ARCH_ARM, UC_HOOK_CODE, UC_HOOK_INTR, UC_HOOK_MEM_WRITE, UC_MODE_MCLASS, UC_MODE_THUMB, Uc
    from unicorn import arm_const as arm
    image = (folder / "bench.bin").read_bytes()
    uc = Uc(UC_ARCH_ARM, UC_MODE_THUMB | UC_MODE_MCLASS)
    uc.ctl_set_cpu_model(arm.UC_CPU_ARM_CORTEX_M4)
    uc.mem_map(FLASH, 1024 * 1024)
    uc.mem_map(RAM, RAM_SIZE)
    uc.mem_map(0xE000E000, 0x1000)  # system control space (CPACR)
    uc.mem_write(FLASH, image)
    uc.mem_write(RAM, bytes([PAINT]) * RAM_SIZE)
    flag = syms["bench_in_step"][0]
    state = {"on": False, "count": 0, "per_step": []}

    def on_write(uc_, access, address, size, value, user):
        if value and not state["on"]:
            state["on"], state["count"] = True, 0
        elif not value and state["on"]:
            state["on"] = False
            state["per_step"].append(state["count"] - 1)  # minus the store that cleared the flag

    def on_code(uc_, address, size, user):
        if state["on"]:
            state["count"] += 1

    uc.hook_add(UC_HOOK_MEM_WRITE, on_write, begin=flag, end=flag + 3)
    uc.hook_add(UC_HOOK_CODE, on_code)
    uc.hook_add(UC_HOOK_INTR, lambda uc_, intno, user: uc_.emu_stop())
    vectors = np.frombuffer(image[:8], dtype="<u4")
    uc.reg_write(arm.UC_ARM_REG_SP, int(vectors[0]))
    uc.emu_start(int(vectors[1]) | 1, FLASH + len(image), count=200_000_000)
    size = syms["bench_U"][1] // (4 * n)  # 4 or 8 bytes a real
    U = np.frombuffer(uc.mem_read(syms["bench_U"][0], n * 4 * size), dtype="<f4" if size == 4 else "<f8")
    U = U.reshape(n, 4).astype(float)
    status = np.frombuffer(uc.mem_read(syms["bench_status"][0], n * 4), dtype="<i4")
    ram = np.frombuffer(uc.mem_read(RAM, RAM_SIZE), dtype=np.uint8)
    bss_end = syms["_ebss"][0] - RAM
    touched = np.nonzero(ram[bss_end:] != PAINT)[0]
    depth = RAM_SIZE - (bss_end + int(touched[0])) if touched.size else 0
    return np.array(state["per_step"]), U, status, depth


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", default="smc,fogsmc,fotismc,afotismc")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--real", choices=["float", "double"], default="float",
                    help="double shows what soft-float costs on an M4F (its FPU is single precision)")
    ap.add_argument("--opt", default="-Os", choices=["-Os", "-O2", "-O3", "-O1"],
                    help="optimisation level (default -Os, the Crazyflie firmware's; write --opt=-O2)")
    ap.add_argument("--vehicle", default="paper", choices=vehicles.names(),
                    help="the vehicle's shipped gains, period and moment convention, as afotis codegen --vehicle")
    ap.add_argument("--contract", choices=["off", "fast"], default="off",
                    help="fast lets GCC fuse multiply-adds into the M4F's vfma (the app's Kbuild keeps off): the "
                         "last column then shows what that changes against the host's float build")
    ap.add_argument("--gain", action="append", default=[], metavar="NAME=VALUE",
                    help="a gain override of the generated set (repeatable)")
    ap.add_argument("--tunable", default="none",
                    help="runtime gains, as afotis codegen --tunable (default none: every gain a literal; the "
                         "Crazyflie app's default is 'default')")
    ap.add_argument("--log", action="store_true", help="also output the law's internals (the Crazyflie app's log)")
    a = ap.parse_args()
    try:
        gains = parse_gains(a.gain)
    except ParameterError as exc:
        ap.error(str(exc))
    M4F[:] = [f for f in M4F if not f.startswith("-O")] + [a.opt] + [f"-ffp-contract={a.contract}"]
    if shutil.which("arm-none-eabi-gcc") is None:
        raise SystemExit("needs arm-none-eabi-gcc (Debian: apt install gcc-arm-none-eabi libnewlib-arm-none-eabi)")
    gcc = subprocess.run(["arm-none-eabi-gcc", "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    print(f"compiler: {gcc}; flags: {' '.join(M4F)}; emulator: unicorn Cortex-M4; {a.steps} S1 steps each; {a.real}; "
          f"vehicle {a.vehicle}; runtime gains {a.tunable}, log {'on' if a.log else 'off'}")
    print(f"{'controller':<10} {'instr/step':>10} {'max':>6} {'image .text':>11} {'ctrl .text':>10} {'.data':>6} "
          f"{'.bss':>6} {'struct B':>8} {'stack B':>7} {'struct+stack':>12} {'vfma':>5} {'max |ΔU|/U_max':>14}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.controllers.split(","):
            ctrl, params, h, moments = setup(name, a.vehicle)
            folder = codegen.generate(ctrl, Path(tmp) / name, gains=gains or None, real=a.real, h=h, params=params,
                                      moments=moments, tunable=a.tunable, log=a.log)
            states, refs = recorded_flight(name, a.steps, a.vehicle)
            write_data(folder, states, refs)
            elf, sizes, syms = cross_compile(folder)
            per_step, U, status, depth = emulate(folder, syms, a.steps)
            codegen.build(folder, "shared")
            host = codegen.CompiledController(folder)
            Uh, st_h = zip(*(host.step(x, r) for x, r in zip(states, refs)))
            dU = np.max(np.abs(U - np.array(Uh)) / params.u_max())
            assert list(status) == list(st_h), "statuses differ between the emulated and the host build"
            struct = syms["ctrl"][1]
            print(f"{name:<10} {per_step.mean():10.0f} {per_step.max():6d} {sizes['.text']:11d} "
                  f"{sizes['controller_text']:10d} {sizes.get('.data', 0):6d} {sizes.get('.bss', 0):6d} "
                  f"{struct:8d} {depth:7d} {struct + depth:12d} {sizes['fused']:5d} {dU:14.2e}")
            bad = [s for s in sizes["undefined"] if s.startswith(("__aeabi_d", "__aeabi_f2d")) or
                   s in ("sin", "cos", "pow", "sqrt", "exp", "atan2", "asin", "tanh", "fabs", "fmax", "fmin")]
            if bad:
                print(f"  double-precision references: {bad}")


if __name__ == "__main__":
    main()
