"""The watch after a gain change: what flies compared with what the guard predicted (pure).

For ``watch_s`` s after an accepted change (``[live] gain_watch_s``) each tick compares the measured swing
energy (J), position error (m) and force departure from the hover weight (N) with the prediction's
(``core.gain_guard.WatchReference``, flown on the plant the station believes in). The change is reverted
(``watch_step`` gives the reason) when a measurement departs from the prediction beyond ``WatchBounds``:

* the swing energy above ``energy_factor`` times the largest predicted so far plus ``energy_floor_j``;
* the swing energy growing: above ``growth_factor`` times its value when the change applied (plus the
  floor) while the prediction's does not grow;
* the position error above ``error_factor`` times the largest predicted so far plus ``error_margin_m``;
* the force departure above ``force_factor`` times the largest predicted so far plus ``force_margin_n``.

"So far" is up to ``lead_s`` ahead of the tick's time in the prediction, so a measurement a little ahead of
or behind the prediction is not a departure. The measurements are low-passed (time constant ``filter_s``)
and a departure must last ``persist_s``: the estimate's noise (a noisy swing rate makes a noisy energy and
force) is not a departure, a divergence is. The watch ends (the change confirmed) after ``watch_s``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from core.gain_guard import WatchReference
from core.params import Gains, PlantParams

Vec3 = tuple[float, float, float]
Vec5 = tuple[float, float, float, float, float]


@dataclass(frozen=True, slots=True)
class WatchBounds:
    """How far what flies may depart from the prediction (the module docstring); energies in J, lengths in
    m, forces in N, times in s."""

    energy_factor: float = 2.0
    energy_floor_j: float = 0.0
    growth_factor: float = 3.0
    error_factor: float = 1.5
    error_margin_m: float = 0.25
    force_factor: float = 1.5
    force_margin_n: float = 0.0
    lead_s: float = 0.25
    filter_s: float = 0.05
    persist_s: float = 0.1


def default_bounds(p: PlantParams, swing_floor_deg: float = 5.0) -> WatchBounds:
    """Bounds for plant ``p``: the energy floor of a ``swing_floor_deg`` swing of its payload, the force
    margin a quarter of its hover weight."""
    floor = p.m_p * p.g * p.l * (1.0 - math.cos(math.radians(swing_floor_deg)))
    return WatchBounds(energy_floor_j=floor, force_margin_n=0.25 * (p.m_q + p.m_p) * p.g)


@dataclass(frozen=True, slots=True)
class GainWatch:
    """A change being watched: the prediction's ``t = 0`` is flight time ``t_ref`` (s), the watch ends at
    ``t_end``; ``previous`` the gains to revert to, ``applied`` those watched; ``energy0`` (J) the measured
    swing energy when they applied; ``peaks``: the prediction's running maxima (energy, error, force) at
    each of its ticks; ``seq`` the decision watched (``core.gain_sets.GainDecision.seq``); ``filtered``
    the low-passed measurements (energy J, error m, force N) at flight time ``t_last`` (s); ``departed_at``
    when the present departure began (s; None: none)."""

    t_ref: float
    t_applied: float
    t_end: float
    previous: Gains
    applied: Gains
    reference: WatchReference
    peaks: NDArray[np.float64] = field(repr=False)
    energy0: float
    bounds: WatchBounds
    seq: int = 0
    filtered: tuple[float, float, float] | None = None
    t_last: float = -math.inf
    departed_at: float | None = None


def start_watch(
    t_ref: float,
    t_now: float,
    watch_s: float,
    previous: Gains,
    applied: Gains,
    reference: WatchReference,
    energy_now: float,
    bounds: WatchBounds,
    seq: int = 0,
) -> GainWatch:
    """A watch of ``applied`` from flight time ``t_now`` (s) for ``watch_s`` s; the prediction started at
    ``t_ref`` (s, the state it was flown from)."""
    columns = (reference.energy, reference.error, reference.force)
    peaks = np.stack([np.maximum.accumulate(a) if a.size else a for a in columns], axis=1)
    peaks.flags.writeable = False
    return GainWatch(
        t_ref, t_now, t_now + watch_s, previous, applied, reference, peaks, energy_now, bounds, seq
    )


def measured(q: Vec5, dq: Vec5, target: Vec3, force: Vec3, p: PlantParams) -> tuple[float, float, float]:
    """The watched quantities of one tick: swing energy (J), position error norm (m), the force's departure
    from the hover weight (N); ``q``, ``dq`` the estimate (m, rad; m/s, rad/s), ``force`` (N, world)."""
    gx, gy, dgx, dgy = q[3], q[4], dq[3], dq[4]
    energy = 0.5 * p.m_p * p.l**2 * (dgx**2 * math.cos(gy) ** 2 + dgy**2)
    energy += p.m_p * p.g * p.l * (1.0 - math.cos(gx) * math.cos(gy))
    error = math.dist(q[0:3], target)
    weight = (p.m_q + p.m_p) * p.g
    departure = math.sqrt(force[0] ** 2 + force[1] ** 2 + (force[2] - weight) ** 2)
    return energy, error, departure


def watch_step(
    w: GainWatch, t: float, values: tuple[float, float, float]
) -> tuple[GainWatch | None, str | None]:
    """One tick at flight time ``t`` (s) with the ``measured`` values: ``(w, None)`` while watching,
    ``(None, None)`` when the watch is over (confirmed), ``(None, reason)`` to revert."""
    if t >= w.t_end:
        return None, None
    ref, b = w.reference, w.bounds
    if ref.t.size == 0:
        return w, None
    if not all(math.isfinite(v) for v in values):
        return None, "the measured state is not finite"
    if w.filtered is None:
        filtered = values
    else:
        a = 1.0 - math.exp(-max(t - w.t_last, 0.0) / b.filter_s) if b.filter_s > 0.0 else 1.0
        filtered = (
            w.filtered[0] + a * (values[0] - w.filtered[0]),
            w.filtered[1] + a * (values[1] - w.filtered[1]),
            w.filtered[2] + a * (values[2] - w.filtered[2]),
        )
    why = _departure(w, t, filtered)
    if why is None:
        return dataclasses.replace(w, filtered=filtered, t_last=t, departed_at=None), None
    since = w.departed_at if w.departed_at is not None else t
    if t - since >= b.persist_s:
        return None, f"{why} ({t - w.t_applied:.1f} s after the change)"
    return dataclasses.replace(w, filtered=filtered, t_last=t, departed_at=since), None


def _departure(w: GainWatch, t: float, values: tuple[float, float, float]) -> str | None:
    """Why the (low-passed) measurements depart from the prediction at flight time ``t`` (None: they do not)."""
    ref, b = w.reference, w.bounds
    energy, error, force = values
    i = min(max(int(np.searchsorted(ref.t, t - w.t_ref + b.lead_s, side="right")) - 1, 0), ref.t.size - 1)
    e_peak, r_peak, f_peak = (float(v) for v in w.peaks[i])
    if energy > b.energy_factor * e_peak + b.energy_floor_j:
        return f"the swing energy is {energy:.3g} J, above the {e_peak:.3g} J predicted"
    decays = float(ref.energy[i]) <= float(ref.energy[0]) * 1.05
    if decays and energy > b.growth_factor * w.energy0 + b.energy_floor_j:
        return f"the swing energy grows ({w.energy0:.3g} J -> {energy:.3g} J) where the prediction decays"
    if error > b.error_factor * r_peak + b.error_margin_m:
        return f"the position error is {error:.2f} m, above the {r_peak:.2f} m predicted"
    if force > b.force_factor * f_peak + b.force_margin_n:
        return f"the force departs {force:.2f} N from hover, above the {f_peak:.2f} N predicted"
    return None
