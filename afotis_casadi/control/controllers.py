"""The controller registry: the paper's controllers by name, the tuned gain sets shipped with the package, and
users' designs (``FILE.py:FACTORY``, :mod:`afotis_casadi.control.designs`) through one :func:`get`."""
from __future__ import annotations

from pathlib import Path

from ..errors import ParameterError
from ..model import vehicles
from ..operators.fractional import OperatorSettings
from . import designs
from .cascade import CascadeController
from .library import afotismc, fogsmc, fotismc, smc

REGISTRY = {"smc": lambda: smc("sign"), "smc-sat": lambda: smc("sat"), "fogsmc": fogsmc, "fotismc": fotismc,
            "afotismc": afotismc}


#: Tuned gains shipped with the package: ``<name>.json``, the default set (``--gain-set ga``, the name kept for
#: compatibility: the GA's set, or the NLP's where it won the robust tuning — its provenance names the method
#: and the command), ``<name>.nlp.json`` (the paper vehicle's IPOPT route on S1) and ``<name>.iae.json`` (the
#: paper vehicle's sets for the paper's own objective, S1 Σ IAE + 0.01 effort without a chattering term, GA
#: at the paper's budget: the paper's protocol) and ``<name>.deployed.json`` (the deployed protocol: every
#: add-on tuned for every law by one tuner and budget on the robust ensemble), each with provenance.
#: Regenerate: ``afotis retune`` / ``afotis tune``.
#: Other vehicles' sets live in ``<vehicle>/`` beside them (derivations/01).
TUNED_DIR = Path(__file__).parent.parent / "data" / "tuned"
TUNED_VARIANTS = ("ga", "nlp", "iae", "deployed")


def tuned_path(name: str, variant: str = "ga", vehicle: str = "paper") -> Path:
    """Where the shipped ``variant`` gain set of ``name`` for ``vehicle`` lives: the vehicle's own, else that of the
    preset its ``[about] gains`` names."""
    if variant not in TUNED_VARIANTS:
        raise ParameterError(f"unknown tuned-gains variant {variant!r} (known: {', '.join(TUNED_VARIANTS)})")
    file = f"{name}.json" if variant == "ga" else f"{name}.{variant}.json"
    if vehicle != "paper" and (TUNED_DIR / vehicle / file).exists():  # the airframe's own set
        return TUNED_DIR / vehicle / file
    vehicle = vehicles.gain_source(vehicle)  # else its [about] gains' (crazyflie-loaded: crazyflie's)
    folder = TUNED_DIR if vehicle == "paper" else TUNED_DIR / vehicle
    return folder / file


def tuned_gains(name: str, variant: str = "ga", vehicle: str = "paper") -> dict | None:
    """The shipped tuned-gains record ``{"controller", "gains", "provenance"}`` of ``name``, or ``None``."""
    path = tuned_path(name, variant, vehicle)
    if not path.exists():
        return None
    import json
    return json.loads(path.read_text())


def get(name: str, settings: OperatorSettings | None = None, tuned: bool | str = True,
        vehicle: str = "paper") -> CascadeController:
    """The controller registered under ``name``, with its shipped gains.

    Parameters
    ----------
    name : str
        A registered name (``smc``, ``smc-sat``, ``fogsmc``, ``fotismc``, ``afotismc``) or a user's design,
        ``FILE.py:FACTORY`` or ``package.module:FACTORY`` (:mod:`afotis_casadi.control.designs`), whose own
        defaults are its gains whatever ``tuned`` says (no set is shipped for it).
    settings : OperatorSettings, optional
        How the fractional operators are realised (the fractional controllers only).
    tuned : bool or str
        The gains to start from: ``True``/``"ga"`` the shipped default set, ``"nlp"`` or ``"iae"`` the other
        shipped sets, ``False``/``"hand"`` the hand-set defaults (the CLI's ``--gain-set``). A set not shipped
        falls back to the hand-set defaults.
    vehicle : str
        The vehicle preset (:mod:`afotis_casadi.model.vehicles`) whose tuned set is taken.

    Returns
    -------
    CascadeController
        With ``defaults`` set and ``provenance`` saying where they come from.
    """
    if designs.is_spec(name):
        return designs.load(name)
    if name not in REGISTRY:
        raise ParameterError(f"unknown controller {name!r} (known: {', '.join(REGISTRY)}, or a design "
                             f"FILE.py:FACTORY)")
    if settings is not None and name.startswith(("smc",)):
        c = REGISTRY[name]()
    else:
        c = REGISTRY[name](settings) if settings is not None else REGISTRY[name]()
    c.provenance = {"source": "hand-set defaults (see the controller's docstring)"}
    variant = "ga" if tuned is True else tuned
    rec = tuned_gains(name, variant, vehicle) if tuned and tuned != "hand" else None
    if rec is not None:
        c.defaults.update(rec["gains"])
        method = rec.get("provenance", {}).get("method", variant)
        own = tuned_path(name, variant, vehicle).parent.name == vehicle
        source = vehicle if own else vehicles.gain_source(vehicle)
        where = "" if source == "paper" else f" for {source}"
        if source != vehicle:  # a variant flying another preset's set says so
            where += f", flown on {vehicle}"
        c.provenance = {"source": f"tuned ({method}){where}", **rec.get("provenance", {})}
    elif tuned and tuned != "hand" and vehicle != "paper":
        c.provenance = {"source": f"hand-set defaults (no {variant} set shipped for {vehicle})"}
    return c
