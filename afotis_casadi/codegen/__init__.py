"""Embeddable C controllers generated from the same graphs (templates in the repository's ``codegen/``).

:func:`controller_function` builds the controller alone as a CasADi Function
``(state[12], ref[12], mem, t) → (U[4], mem⁺)`` with the gains, nominal parameters and step period baked in
as constants (CasADi folds every gain-dependent coefficient, e.g. the Oustaloup sections of a tunable α).
:func:`controller_functions` can keep chosen gains as runtime data instead: the step then takes ``theta``, every
sub-graph that depends on those gains alone (CasADi's ``extract_parametric``), computed by a second Function when
the gains change; and it can also output the law's internals (``log``: s, k̂, rotor thrusts, saturation).
The memory is the controller memory of :meth:`CascadeController.memory_layout`; the time ``t = k h`` comes
from an integer step counter ``k`` kept in two 32-bit words by the C wrapper (it never freezes: 2⁶⁴ steps
is 5.8e8 years at 1 kHz, and a float clock summing ``h`` would drift).

:func:`generate` writes a self-contained C99 folder (names shown for the default prefix ``afotis_``; every
external symbol, type, macro and file carries the prefix): ``afotis_ctrl_casadi.c/.h`` (CasADi
``CodeGenerator``), ``afotis_ctrl.h`` (the ``afotis_ctrl_t`` struct, statically allocatable),
``afotis_ctrl.c`` (validation, safe command, memory commit), ``main.c`` (CSV demo), ``fuzz.c`` (seeded fuzz
driver), a ``Makefile`` and ``controller.json`` (what was generated). ``real="float"`` rewrites the
generated code to float literals and float math (``sinf``, ``sqrtf``, …) — checked by compiling with
``-Wdouble-promotion -Wfloat-conversion``.

The package follows the pipeline: :mod:`.function` (the Function), :mod:`.passes` (rewrites of its C),
:mod:`.generate` (the folder, the templates, the Crazyflie app), :mod:`.build` (``make``), :mod:`.bindings`
(ctypes) and :mod:`.verify` (the Python twin the C is checked against).
"""
from __future__ import annotations

from ..errors import CodegenError
from ..model.plant import MOMENTS, check_moments
from .bindings import CompiledController, step_time
from .build import build
from .function import (
           LOG_SIGNALS,
           PREFIX,
           ControllerFunctions,
           check_prefix,
           check_tunable,
           controller_function,
           controller_functions,
           default_tunable,
)
from .generate import (
           CRAZYFLIE_LOOP_HZ,
           HOST_TOOLS,
           INPUT_MAX,
           REALS,
           TARGETS,
           TEMPLATES,
           check_output_folder,
           check_target,
           crazyflie_group,
           generate,
           preflight_text,
)
from .passes import (
           FAST_ATAN,
           FAST_POWF,
           FAST_TRIG,
           accumulate_check,
           fast_powf,
           fast_trig,
           pair_sincos,
           shortest_literals,
           silence_unused_parameters,
           to_float,
)
from .verify import CasadiController

__all__ = ["CRAZYFLIE_LOOP_HZ", "FAST_ATAN", "FAST_POWF", "FAST_TRIG", "HOST_TOOLS", "INPUT_MAX", "LOG_SIGNALS",
           "MOMENTS", "PREFIX", "REALS", "TARGETS", "TEMPLATES", "CasadiController", "CodegenError",
           "CompiledController", "ControllerFunctions", "accumulate_check", "build", "check_moments",
           "check_output_folder", "check_prefix",
           "check_target", "check_tunable", "controller_function", "controller_functions", "crazyflie_group",
           "default_tunable", "fast_powf", "fast_trig", "generate", "pair_sincos", "preflight_text",
           "shortest_literals", "silence_unused_parameters", "step_time", "to_float"]
