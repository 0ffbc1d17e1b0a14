"""Plant parameters and controller gains as frozen dataclasses.

Every field carries its unit, its group and its admissible range in the dataclass field metadata, so the
CLI, the dashboard sliders and the zenoh ``gains/set`` handler all validate against one table.
Units are SI; frames are the world frame of docs/interfaces.md (z up).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, TypeVar


class ParameterError(ValueError):
    """A parameter or gain value that is unknown, not a finite number, or outside its admissible range."""


def _spec(
    default: float, unit: str, lo: float, hi: float, group: str, doc: str, lo_open: bool = False
) -> Any:
    return field(
        default=default,
        metadata={"unit": unit, "min": lo, "max": hi, "group": group, "doc": doc, "min_open": lo_open},
    )


@dataclass(frozen=True, slots=True)
class PlantParams:
    """Physical parameters of the quadrotor-payload system (paper eqs 1-6, docs/paper-notes.md section 4 drag).

    Masses in kg, cable length in m, gravity in m/s^2, translational drag in N s/m (world frame),
    swing drag in N m s/rad.
    """

    m_q: float = _spec(1.0082, "kg", 0.0, 50.0, "mass", "quadrotor mass", lo_open=True)
    m_p: float = _spec(0.0761, "kg", 0.0, 10.0, "mass", "payload mass", lo_open=True)
    l: float = _spec(1.085, "m", 0.05, 10.0, "geometry", "cable length")
    g: float = _spec(9.81, "m/s^2", 0.0, 30.0, "geometry", "gravitational acceleration", lo_open=True)
    c_x: float = _spec(0.2, "N s/m", 0.0, 20.0, "drag", "translational drag along world x")
    c_y: float = _spec(0.2, "N s/m", 0.0, 20.0, "drag", "translational drag along world y")
    c_z: float = _spec(0.3, "N s/m", 0.0, 20.0, "drag", "translational drag along world z")
    c_gx: float = _spec(0.005, "N m s/rad", 0.0, 5.0, "drag", "swing drag on gamma_x")
    c_gy: float = _spec(0.005, "N m s/rad", 0.0, 5.0, "drag", "swing drag on gamma_y")
    # Quadratic payload drag 1/2 rho C_d A on its air-relative velocity (core.kernels.slack); the default is a
    # 0.0761 kg sphere of water (5.26 cm) with C_d = 0.47 in air of 1.225 kg/m^3 (core.cable).
    c_p: float = _spec(6.25e-4, "kg/m", 0.0, 1.0, "drag", "payload quadratic drag (wind, slack cable)")
    cable_e: float = _spec(
        0.0, "1", 0.0, 1.0, "geometry", "restitution of the cable's jerk when it goes taut"
    )


@dataclass(frozen=True, slots=True)
class Gains:
    """Gains of the adaptive controller (paper eqs 16-22), names of docs/interfaces.md section 2.

    ``Gamma_x = mu_x``, ``Gamma_y = mu_y``, ``Gamma_z = diag(mu_mp, mu_z)``; ``mu_mp`` acts on the estimate of
    the weight ``(m_q + m_p_hat) g`` in N, ``mu_z`` on ``c_z_hat`` in N s/m. Defaults: the paper's experimental
    gains with the barrier defaults of docs/paper-notes.md section 4.
    """

    alpha: float = _spec(0.5, "1/s", 0.0, 20.0, "adaptation", "Lyapunov weight in the update law", True)
    k_px: float = _spec(4.9, "N/m", 0.0, 100.0, "position", "x position gain", True)
    k_py: float = _spec(4.9, "N/m", 0.0, 100.0, "position", "y position gain", True)
    k_pz: float = _spec(16.0, "N/m", 0.0, 200.0, "position", "z position gain", True)
    k_dx: float = _spec(8.0, "N s/m", 0.0, 100.0, "position", "x damping gain", True)
    k_dy: float = _spec(8.0, "N s/m", 0.0, 100.0, "position", "y damping gain", True)
    k_dz: float = _spec(9.0, "N s/m", 0.0, 100.0, "position", "z damping gain", True)
    k_dgx: float = _spec(0.7, "N s/rad", 0.0, 20.0, "swing", "gamma_x rate feedback gain")
    k_dgy: float = _spec(0.7, "N s/rad", 0.0, 20.0, "swing", "gamma_y rate feedback gain")
    kappa_x: float = _spec(0.55125, "N m", 0.0, 100.0, "barrier", "x barrier weight")
    kappa_y: float = _spec(3.4453125, "N m", 0.0, 100.0, "barrier", "y barrier weight")
    kappa_z: float = _spec(0.018, "N m", 0.0, 100.0, "barrier", "z barrier weight")
    eps_x: float = _spec(1.5, "m", 0.01, 20.0, "barrier", "x overshoot bound", True)
    eps_y: float = _spec(3.75, "m", 0.01, 20.0, "barrier", "y overshoot bound", True)
    eps_z: float = _spec(0.15, "m", 0.01, 20.0, "barrier", "z overshoot bound", True)
    mu_x: float = _spec(2.0, "1", 0.0, 100.0, "adaptation", "Gamma_x, adaptation rate of c_x_hat")
    mu_y: float = _spec(2.0, "1", 0.0, 100.0, "adaptation", "Gamma_y, adaptation rate of c_y_hat")
    mu_mp: float = _spec(1.2, "1", 0.0, 100.0, "adaptation", "Gamma_z[0], rate of the weight estimate")
    mu_z: float = _spec(10.0, "1", 0.0, 100.0, "adaptation", "Gamma_z[1], adaptation rate of c_z_hat")


#: The reading of ``Gamma_z`` with its two entries swapped (docs/paper-notes.md section 2): 10 on the mass entry.
SWAPPED_GAMMA_Z = {"mu_mp": 10.0, "mu_z": 1.2}

GAIN_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Gains))
PLANT_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(PlantParams))

_T = TypeVar("_T", PlantParams, Gains)


def field_meta(cls: type, name: str) -> dict[str, Any]:
    """Unit, group, range and description of one field of ``PlantParams`` or ``Gains``."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            return dict(f.metadata)
    raise ParameterError(f"unknown parameter {name!r}")


def check_value(cls: type, name: str, value: object) -> float:
    """Return ``value`` as a float if it is a finite number inside the admissible range of ``cls.name``.

    Raises ``ParameterError`` with a one-line message otherwise.
    """
    kind = "gain" if cls is Gains else "plant parameter"
    names = GAIN_NAMES if cls is Gains else PLANT_NAMES
    if name not in names:
        raise ParameterError(f"unknown {kind} {name!r} (known: {', '.join(names)})")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(f"{kind} {name} must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"{kind} {name} must be finite, got {value!r}")
    meta = field_meta(cls, name)
    lo, hi = meta["min"], meta["max"]
    below = v <= lo if meta["min_open"] else v < lo
    if below or v > hi:
        bracket = "(" if meta["min_open"] else "["
        raise ParameterError(
            f"{kind} {name}={v:g} is outside its safe range {bracket}{lo:g}, {hi:g}] {meta['unit']}"
        )
    return v


def with_values(obj: _T, changes: dict[str, object]) -> _T:
    """A copy of ``obj`` with ``changes`` applied, every value checked by ``check_value``."""
    checked = {name: check_value(type(obj), name, value) for name, value in changes.items()}
    return dataclasses.replace(obj, **checked)


def as_dict(obj: PlantParams | Gains) -> dict[str, float]:
    """The fields of ``obj`` as a plain ``{name: value}`` dict (for logs and JSON)."""
    return {f.name: float(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
