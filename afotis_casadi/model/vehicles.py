"""Vehicle presets (derivations/01): the paper's vehicle, the Crazyflie 2.x and the AscTec Hummingbird.

Each preset is a TOML file in ``afotis_casadi/data/vehicles/`` with the plant symbols, the rotor fields
(``config``, ``tau_m``, ``omega_min``, ``omega_max``) and an ``[about]`` table citing its sources. Actuator
limits are not typed in a preset: they follow from the rotor-speed range and the mixing
(:attr:`afotis_casadi.model.params.QuadParams.lim`). The exception is the tilt cap of the real vehicles, a
``[limits] tilt_max`` of 0.8 rad (derivations/08, "Robust tuning"). A user's ``--params`` file is applied on
top of a preset.
"""
from __future__ import annotations

from pathlib import Path

from ..errors import ParameterError
from .params import QuadParams

VEHICLE_DIR = Path(__file__).parent.parent / "data" / "vehicles"
DEFAULT = "paper"


def names() -> list:
    """The preset names (``paper`` first)."""
    found = sorted(p.stem for p in VEHICLE_DIR.glob("*.toml"))
    return [DEFAULT] + [n for n in found if n != DEFAULT]


def _path(name):
    if not isinstance(name, str) or name not in names():
        raise ParameterError(f"unknown vehicle {name!r} (known: {', '.join(names())})")
    return VEHICLE_DIR / f"{name}.toml"


def default_moments(name: str) -> str:
    """What generated C outputs by default for the preset: ``"euler"`` torques for the paper's vehicle (its
    plant is derivations/01's Euler model), rigid-body ``"body"`` moments for the real airframes (derivations/01)."""
    _path(name)
    return "euler" if name == DEFAULT else "body"


def gain_source(name: str) -> str:
    """The preset whose tuned gains ``name`` flies: its ``[about] gains`` (a variant of another airframe, such as
    ``crazyflie-loaded``), else itself. A name that is not a preset is returned as it is."""
    if not isinstance(name, str) or name not in names():
        return name
    source = about(name).get("gains", name)
    return source if source in names() else name


def about(name: str) -> dict:
    """The preset's ``[about]`` table (description, sources, notes)."""
    from ..files import read_toml
    return dict(read_toml(_path(name), "vehicle").get("about", {}))


def params(name: str = DEFAULT, overrides=None) -> QuadParams:
    """The preset's :class:`QuadParams`, with ``overrides`` (a TOML path or a mapping) applied on top."""
    preset = QuadParams.from_toml(_path(name))
    if overrides is None:
        return preset
    if isinstance(overrides, dict):
        return QuadParams.from_dict(overrides, base=preset)
    return QuadParams.from_toml(overrides, base=preset)
