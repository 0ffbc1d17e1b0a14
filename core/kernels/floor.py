"""The floor under the simulated plant: contacts of the quadrotor and the payload with it, as kernels.

The floor (plant record ``P_FLOOR`` 1.0, at ``z = P_GROUND_Z``; the scenario's ``ground_z``), with nothing
else changed when there is none (the same operations, bit for bit). Both bodies are points that may not go
below it. It needs the hybrid cable, and its contacts are in the slack layout only: the state holds no contact
flags, a body lies on the floor when its ``z`` equals ``P_GROUND_Z`` (the contact sets it exactly).

- A taut step that leaves the payload or the quadrotor below the floor is rewritten as the two free masses
  (``core.kernels.slack.taut_to_free``) and resolved as below.
- A free step (``core.kernels.slack._free_rk4``: gravity, thrust and drag, the floor ignored) is followed by ``floor_contacts``: a
  body below the floor is put back on it, then one velocity-level impulse problem (time stepping in the
  manner of Moreau and Stewart-Trinkle) finds the cable's impulse ``J >= 0`` (only when the distance is at
  least ``l``; the radial relative velocity becomes ``-e v_r`` when parting, at most 0 otherwise) and the
  floor's impulse ``P >= 0`` on a payload on it (its vertical velocity becomes 0, or the payload is leaving),
  each complementary to its own condition: the 2x2 linear complementarity problem solved by trying its four
  cases. The quadrotor on the floor is a fixed body (its legs: the floor's vertical impulse and the legs'
  friction stop it, velocity zero; it stays where it stood) as long as the impulse the floor must give it is
  not negative, i.e. while thrust, weight and the cable's pull do not lift it; otherwise it is free.
  Touchdowns are inelastic: the payload keeps its horizontal velocity, the quadrotor does not.
- Coulomb friction on the payload on the floor: its horizontal velocity drops by at most ``FLOOR_FRICTION
  min(P, m_p g h) / m_p`` per step (to zero, not past it: static friction), its position by half that
  change times ``h``, so a payload sliding with a slack cable decelerates at ``mu g`` (constant
  ``FLOOR_FRICTION``, 0.5, a dry contact of the order of rubber or wood on concrete). The ``m_p g h`` cap
  keeps the impact's normal impulse out of it: a touchdown keeps the horizontal momentum.
- Lift-off of the payload: gravity gives it ``-g h`` per step, the floor takes it away while the cable's
  impulse along ``-u`` is short of it; so the payload stays while the tension's vertical part is below
  ``m_p g`` (a quadrotor hovering over it on a taut cable needs ``(m_q + m_p) g`` to lift it) and leaves
  the floor the first step it is not. The cable's position overshoot is removed as in the jerk (the free body
  moves; both free: about the centre of mass). When the cable's impulse leaves both bodies off the floor and
  free (and the rebound is below ``g h``), the state is the taut 5-DOF model again (``hybrid_step`` rewrites
  it). While the cable holds a payload on the floor, its impulse of every step counts as a jerk
  (``CableState.impulse / duration`` is then the mean tension); the layout stays slack.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from core.kernels.jit import kernel
from core.kernels.layout import P_G, P_GROUND_Z, P_L, P_M_P, P_M_Q, Record
from core.kernels.trig import fast_sincos

Array = NDArray[np.float64]

#: Coulomb friction coefficient of the payload on the floor (1; the module docstring).
FLOOR_FRICTION = 0.5


@kernel
def below_floor(x: Array, p: Record) -> bool:
    """Whether the taut state ``x`` has the quadrotor or the payload below the floor ``P_GROUND_Z``."""
    cx = fast_sincos(x[3])[1]
    cy = fast_sincos(x[4])[1]
    ground = p[P_GROUND_Z]
    return x[2] < ground or x[2] - p[P_L] * cx * cy < ground


@kernel
def _kinetic(x: Array, m_q: float, m_p: float) -> float:
    """Kinetic energy (J) of the two free masses ``x``."""
    vq = x[3] * x[3] + x[4] * x[4] + x[5] * x[5]
    vp = x[9] * x[9] + x[10] * x[10] + x[11] * x[11]
    return 0.5 * (m_q * vq + m_p * vp)


@kernel
def _cable_and_floor(
    v_r: float, vpz: float, uz: float, cable: bool, on_floor: bool, m_p: float, w_q: float, e: float
) -> tuple[float, float]:
    """The cable's impulse ``J`` and the floor's ``P`` (N s, both >= 0) of the module docstring: the radial
    relative velocity ``v_r`` (m/s, > 0 parting) and the payload's vertical one ``vpz`` before them, ``uz``
    the vertical part of the quad-to-payload unit vector, ``cable``: at full length, ``on_floor``: the payload
    on the floor, ``w_q``: the quadrotor's inverse mass (0 when it stands on the floor)."""
    target = -e * v_r if v_r > 0.0 else 0.0  # the radial relative velocity the cable allows at most
    need_cable = cable and v_r > target
    need_floor = on_floor and vpz < 0.0
    if not need_cable and not need_floor:
        return 0.0, 0.0
    inv = 1.0 / m_p + w_q
    if need_cable:  # the cable alone
        j = (v_r - target) / inv
        if not on_floor or vpz - j * uz / m_p >= 0.0:
            return j, 0.0
    if need_floor:  # the floor alone
        f = -m_p * vpz
        if not cable or v_r + f * uz / m_p <= target:
            return 0.0, f
    # Both: v_r - J inv + P uz / m_p = target and vpz - J uz / m_p + P / m_p = 0.
    den = inv - uz * uz / m_p
    if den <= 1e-12 * inv:  # the cable along the floor's normal and the quadrotor fixed: the floor holds it
        return 0.0, max(0.0, -m_p * vpz)
    j = max(0.0, (v_r - target - vpz * uz) / den)
    return j, max(0.0, j * uz - m_p * vpz)


@kernel
def floor_contacts(
    x: Array, rested: bool, qx0: float, qy0: float, p: Record, e: float, h: float
) -> tuple[float, float, bool]:
    """The floor's and the cable's impulses on the free masses ``x`` (slack layout of ``core.kernels.slack``)
    after a step of ``h`` s, in place (the module docstring). ``rested``: the quadrotor stood on the floor at
    the step's start, at ``qx0, qy0`` m. Returns the cable's impulse (N s), when there is one the kinetic
    energy (J) this resolution took, and whether the state is to be the taut 5-DOF model again (the cable
    holds both bodies, off the floor, with a rebound below ``g h``)."""
    m_q, m_p, l, g = p[P_M_Q], p[P_M_P], p[P_L], p[P_G]
    ground = p[P_GROUND_Z]
    quad_down = x[2] <= ground
    if quad_down:
        x[2] = ground
    on_floor = x[8] <= ground
    if on_floor:
        x[8] = ground
    before = _kinetic(x, m_q, m_p)
    rx, ry, rz = x[6] - x[0], x[7] - x[1], x[8] - x[2]
    d = math.sqrt(rx * rx + ry * ry + rz * rz)
    ux, uy, uz = rx / d, ry / d, rz / d
    cable = d >= l
    vpz = x[11]
    fixed = False
    j = f = 0.0
    if quad_down:  # standing (fixed) unless the floor would have to pull it down
        v_r = x[9] * ux + x[10] * uy + x[11] * uz
        j, f = _cable_and_floor(v_r, vpz, uz, cable, on_floor, m_p, 0.0, e)
        fixed = m_q * x[5] + j * uz <= 0.0
    if fixed:
        x[3] = x[4] = x[5] = 0.0
        if rested:
            x[0], x[1] = qx0, qy0
    else:
        v_r = (x[9] - x[3]) * ux + (x[10] - x[4]) * uy + (x[11] - x[5]) * uz
        j, f = _cable_and_floor(v_r, vpz, uz, cable, on_floor, m_p, 1.0 / m_q, e)
        x[3] += j / m_q * ux
        x[4] += j / m_q * uy
        x[5] += j / m_q * uz
    x[9] -= j / m_p * ux
    x[10] -= j / m_p * uy
    if f > 0.0:  # the floor holds it: at rest vertically, exactly
        x[11] = 0.0
    else:
        x[11] -= j / m_p * uz
    resting = on_floor and x[11] <= 0.0
    if resting:
        x[11] = 0.0
        # Coulomb friction, at most mu min(P, m_p g h) (no impact impulse in it), to a stop, never past it.
        vx, vy = x[9], x[10]
        speed = math.sqrt(vx * vx + vy * vy)
        dv = FLOOR_FRICTION * min(f, m_p * g * h) / m_p
        if speed > 0.0 and dv > 0.0:
            k = min(1.0, dv / speed)
            x[9] -= k * vx
            x[10] -= k * vy
            x[6] -= 0.5 * h * k * vx
            x[7] -= 0.5 * h * k * vy
    if j <= 0.0:
        return 0.0, 0.0, False
    loss = before - _kinetic(x, m_q, m_p)
    if d > l:  # back to distance l: the free body moves (both free: about the centre of mass)
        over = d - l
        if fixed and resting:  # both on the floor: the payload slides toward the quadrotor
            hz = x[8] - x[2]
            hx, hy = x[6] - x[0], x[7] - x[1]
            r = math.sqrt(hx * hx + hy * hy)
            if r > 0.0 and l > abs(hz):
                s = math.sqrt(l * l - hz * hz) / r
                x[6], x[7] = x[0] + s * hx, x[1] + s * hy
        elif fixed:
            x[6] -= over * ux
            x[7] -= over * uy
            x[8] = max(ground, x[8] - over * uz)
        elif resting:
            x[0] += over * ux
            x[1] += over * uy
            x[2] = max(ground, x[2] + over * uz)
        else:
            mt = m_q + m_p
            x[0] += over * m_p / mt * ux
            x[1] += over * m_p / mt * uy
            x[2] = max(ground, x[2] + over * m_p / mt * uz)
            x[6] -= over * m_q / mt * ux
            x[7] -= over * m_q / mt * uy
            x[8] = max(ground, x[8] - over * m_q / mt * uz)
    rebound = 0.0
    if cable:
        rebound = -((x[9] - x[3]) * ux + (x[10] - x[4]) * uy + (x[11] - x[5]) * uz)
    return j, loss, not fixed and not resting and rebound < g * h
