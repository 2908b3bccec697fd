"""The 2-DOF quarter car, thesis section 2.3, in equilibrium coordinates.

State ``y = [xs, vs, xu, vu, i]``: displacements (m) and velocities (m/s) of
the sprung and unsprung masses, positive *downward*, measured from static
equilibrium; ``i`` is the coil current (A), a state only when the coil
inductance is modelled.

Equations (2.3.1)-(2.3.8) rewritten about static equilibrium (erratum E1:
with the printed signs of Delta_s (2.3.4) and Delta_t (2.3.8) the static
spring and tyre forces point the wrong way, so (2.3.1)/(2.3.2) have no static
equilibrium at rest; in equilibrium coordinates gravity enters only through
the static tyre load W = (Ms + Mu) g)::

    Ms xs'' = -Fd(Zdot) - Ks (xs - xu)
    Mu xu'' = +Fd(Zdot) + Ks (xs - xu) - (Ft - W)
    Ft      = max(0, W + Kt (xu - xo) + Ct (vu - vo))       (2.3.6)/(2.3.7)

``xo`` is the road displacement, positive downward (minus the elevation).
The tyre leaves the road when the total tyre force would be negative; the
force is then zero, never pulling (erratum E2: (2.3.6)/(2.3.7) test the
deflection only, which lets the tyre damper pull on the road).
"""
from __future__ import annotations

import numpy as np

from . import _layout as L
from .circuit import damper_force, fixed_damper_force, loop_resistance, passive_force
from .dampers import regenerative, target_branch
from .parameters import (CircuitParams, GeneratorParams, ParameterError, VehicleParams, as_circuit, thesis_circuit,
                         thesis_generator, thesis_vehicle)

N_STATE = 5
#: the state vector of :func:`make_rhs` and the compiled core, with units
STATE_LAYOUT = ("xs_m", "vs_mps", "xu_m", "vu_mps", "i_a")

# ------------------------------------------------------------- scalar core


def circuit_branch(mode, re, p):
    """Piece of the circuit's force law: changes where the damper force has a kink or a jump.

    With the feasible controller and no inductance the force equals the target in both modes,
    so a mode switch is smooth; only Re clamped at 0 (target out of reach) is a kink. With the
    voltage-switched or as-printed policies, a fixed Re or the coil inductance, a mode switch
    changes the force law. The converter presents the same resistance in both modes, so its switch
    changes nothing in the force.

    A clamp that starts or stops conducting kinks di/dt; that kink is not in the regime, so a step
    across it is not refined: testing for it in every evaluation cost the unclamped cases 5 %
    (measured), and halving the step moved no clamped metric by more than 1.6e-5 (city road,
    40 km/h, an 80 V clamp; ``test_converter`` holds it to the 0.1 % of every metric).
    """
    if p[L.KIND] == L.KIND_LAW:
        return 0
    b = 1 if (p[L.KIND] == L.KIND_CONTROLLED and re <= 0.0) else 0
    kinks = p[L.KINKS]  # set by pack_params from the damper, the circuit and the coil
    if kinks > 0.0:
        if kinks != L.KINK_CLAMP:
            b += 2 * (mode + 1)
    return b


# ------------------------------------------------------ any model: body + wheels

#: channels of each wheel in the generic kernel's aux output, in order
AUX = ("force_n", "target_n", "current_a", "re_ohm", "mode", "tyre_n")
N_AUX = len(AUX)
NB_MAX = 3  # body degrees of freedom: bounce, pitch, roll
REGIME_BASE = 64  # > every per-wheel regime code (contact + 2 branch + 8 circuit branch < 64)


def wheel_terms(zb, vb, xu, vu, i, u, w, p, held=0):
    """One wheel of any model: the forces and rates where the body point above it is at (zb, vb).

    Thesis (2.3.2) with the tyre of (2.3.6)/(2.3.7) and lift-off (erratum E2), for the wheel with
    parameter row ``p`` (``held``: a circuit mode the integrator holds,
    :func:`~regen_suspension.circuit.controller_setting`). Returns
    ``(f, acc_u, di, force, target, current, re, mode, tyre, regime)``: the suspension force on the
    body (N, up), the wheel's acceleration (m/s^2), the coil current's rate, the damper outputs, the
    total tyre force (N) and the wheel's regime code (< 64).
    """
    zd = vb - vu
    # the fixed-Re damper without a coil state and the passive law called here, not through damper_force: the
    # first is small and the compiler inlines it, the second skips a call level. On the library's cases (one
    # pinned thread, the best of 5-7 passes, alternating with the previous code) a fixed-Re step took 74.6-76.5
    # ns against 113.9-116.3 (the conductance in place of the division alone: 100-104; with evaluate_body's
    # bounce row taken as 1 too: 95-97), a conventional one 67.5-75.8 against 85.5-94.4, a controlled one unchanged
    # (173-194 against 176-200); the same numbers as damper_force's to the bit (test_circuit)
    if p[L.KIND] == L.KIND_FIXED_RE and p[L.L_E] <= 0.0:
        fd, target, cur, re, mode, di = fixed_damper_force(zd, p, held)
    elif p[L.KIND] == L.KIND_LAW:
        fd, target, cur, re, mode, di = passive_force(zd, p)
    else:
        fd, target, cur, re, mode, di = damper_force(zd, i, p, held)
    fs = p[L.KS] * (zb - xu)
    f_contact = p[L.W] + p[L.KT] * (xu - u) + p[L.CT] * (vu - w)
    ft = f_contact if f_contact > 0.0 else 0.0  # (2.3.6)/(2.3.7), erratum E2
    f = fd + fs
    acc_u = (f - (ft - p[L.W])) * p[L.INV_MU]
    r = (1 if f_contact > 0.0 else 0) + 2 * target_branch(zd, p) + 8 * circuit_branch(mode, re, p)
    return f, acc_u, di, fd, target, cur, re, mode, ft, r


def evaluate_body(y, u, w, P, geo, inv_m, nb, dy, aux, hold):
    """Derivatives of a rigid body on ``nw`` wheels, each with its own damper; returns the regime.

    The quarter car (``nb = 1``, one wheel, ``geo = [[1]]``), the half car (bounce and pitch, two
    wheels) and the full car (bounce, pitch and roll, four wheels) are all this one function; the
    quarter car is this function with one body coordinate over one wheel. Generalised coordinates (down +,
    about static equilibrium): ``q = [z, theta, phi]`` with theta nose-down and phi left-side-down
    positive (rad). The body point above wheel j moves ``zb_j = sum_k geo[j, k] q_k``
    (``geo[j] = [1, x_j, y_j]``: x forward, y left of the centre of mass, m). Per wheel j (row
    ``P[j]`` of :func:`pack_params`, with ``W`` the wheel's static load)::

        f_j   = Fd_j(zb_j' - xu_j') + Ks_j (zb_j - xu_j)         suspension force on the body, up
        M_k q_k'' = -sum_j geo[j, k] f_j                          (2.3.1) per body coordinate
        Mu_j xu_j'' = f_j - (Ft_j - W_j)                          (2.3.2) per wheel

    with the tyre force of (2.3.6)/(2.3.7) and lift-off (erratum E2). State ``y`` =
    ``[q_0, q_0', .., q_{nb-1}, q_{nb-1}', xu_0, vu_0, i_0, xu_1, ...]``; ``u``, ``w`` are the
    road displacement (m, down +) and rate (m/s) under each wheel; ``inv_m`` is 1/M_k (1/kg, or
    1/(kg m^2) for the rotations); ``hold[j]`` is wheel j's held circuit mode (0: none). Writes the derivatives into ``dy`` and, per wheel,
    :data:`AUX` into ``aux[j]``. The regime (an integer) changes exactly where any wheel's
    right-hand side has a kink or a jump.
    """
    nw = P.shape[0]
    g0 = 0.0
    g1 = 0.0
    g2 = 0.0
    regime = 0
    scale = 1
    base = 2 * nb
    for j in range(nw):
        p = P[j]
        zb = y[0]  # geo[j, 0] = 1: the bounce moves every wheel's point one for one (Case holds it)
        vb = y[1]
        for k in range(1, nb):
            zb += geo[j, k] * y[2 * k]
            vb += geo[j, k] * y[2 * k + 1]
        o = base + 3 * j
        f, acc_u, di, fd, target, cur, re, mode, ft, r = wheel_terms(zb, vb, y[o], y[o + 1], y[o + 2], u[j], w[j], p, hold[j])
        g0 -= f
        if nb > 1:
            g1 -= geo[j, 1] * f
        if nb > 2:
            g2 -= geo[j, 2] * f
        dy[o] = y[o + 1]
        dy[o + 1] = acc_u
        dy[o + 2] = di
        aux[j, 0] = fd
        aux[j, 1] = target
        aux[j, 2] = cur
        aux[j, 3] = re
        aux[j, 4] = mode
        aux[j, 5] = ft
        regime += r * scale
        scale *= REGIME_BASE
    dy[0] = y[1]
    dy[1] = g0 * inv_m[0]
    if nb > 1:
        dy[2] = y[3]
        dy[3] = g1 * inv_m[1]
    if nb > 2:
        dy[4] = y[5]
        dy[5] = g2 * inv_m[2]
    return regime


def wheel_rate(y, j, geo, nb):
    """Relative velocity Zdot (m/s, compression +) of wheel j's damper in state y."""
    vb = y[1]  # geo[j, 0] = 1 (evaluate_body)
    for k in range(1, nb):
        vb += geo[j, k] * y[2 * k + 1]
    return vb - y[2 * nb + 3 * j + 1]

# ------------------------------------------------------------ parameters


def pack_params(vehicle: VehicleParams | None = None, damper=None, generator: GeneratorParams | None = None,
                circuit: CircuitParams | None = None) -> np.ndarray:
    """Flat parameter vector of one case (see :mod:`regen_suspension._layout`)."""
    v = vehicle or thesis_vehicle()
    d = damper or regenerative()
    g = generator or thesis_generator()
    c = circuit or thesis_circuit()
    p = np.zeros(L.N_PARAMS)
    p[L.MS], p[L.MU], p[L.KS], p[L.KT], p[L.CT] = v.ms_kg, v.mu_kg, v.ks_n_per_m, v.kt_n_per_m, v.ct_ns_per_m
    p[L.W] = v.static_tyre_load_n
    p[L.INV_MS], p[L.INV_MU] = 1.0 / v.ms_kg, 1.0 / v.mu_kg
    d.fill(p)
    p[L.K_MOTOR] = g.motor_constant
    p[L.RC] = g.coil_resistance_ohm
    p[L.L_E] = g.inductance_h if d.is_electrical else 0.0
    c = as_circuit(c)
    if c.name == "converter" and d.is_electrical and d.kind == L.KIND_CONTROLLED and d.policy == "as_printed":
        raise ParameterError("policy = 'as_printed' with circuit = 'converter': the as-printed policy reads the "
                             "bridge's printed (2.4.22)/(2.4.23); the converter has no such equations "
                             "(use policy 'feasible')")
    p[L.CHARGING] = 1.0 if c.charging else 0.0
    p[L.E_SWITCH] = c.threshold_v
    if c.name == "bridge":
        p[L.E_B], p[L.E_D], p[L.R_B] = c.battery_voltage_v, c.diode_drop_v, c.battery_resistance_ohm
    else:  # the converter: no EMF and no resistance of the battery's in the coil's loop (see _layout);
        p[L.E_B], p[L.E_D], p[L.R_B] = 0.0, 0.0, 0.0  # its efficiency acts on the stored power alone (power_split)
    p[L.CLAMP_V] = c.clamp_voltage_v
    if d.kind == L.KIND_FIXED_RE:  # Rc > 0 (GeneratorParams), so both are finite
        p[L.G_SHUNT] = 1.0 / loop_resistance(L.MODE_SHUNT, p[L.RE_FIXED], p)
        p[L.G_CHARGING] = 1.0 / loop_resistance(L.MODE_CHARGING, p[L.RE_FIXED], p)
        k = p[L.K_MOTOR]
        p[L.C_SHUNT], p[L.C_CHARGING] = k * k * p[L.G_SHUNT], k * k * p[L.G_CHARGING]
        p[L.F_CHARGING] = k * (p[L.E_B] + p[L.E_D]) * p[L.G_CHARGING]
    clamp = d.is_electrical and c.clamp_voltage_v < np.inf
    if clamp and p[L.L_E] <= 0.0:
        raise ParameterError(f"clamp_voltage_v = {c.clamp_voltage_v:g} V with the coil's inductance off: the clamp "
                             "bounds the coil's self-induction, so it is modelled with the inductance as a state "
                             "(thesis_generator(inductance=True))")
    mode_kink = d.is_electrical and c.name == "bridge" and c.charging and (
        d.kind == L.KIND_FIXED_RE or d.policy != "feasible" or p[L.L_E] > 0.0)
    p[L.KINKS] = (L.KINK_MODE if mode_kink else 0.0) + (L.KINK_CLAMP if clamp else 0.0)
    return p


def make_rhs(case, road_xo=None, road_vo=None):
    """Right-hand side ``f(t, y)`` of any model for :func:`scipy.integrate.solve_ivp`.

    Plain Python: it calls :func:`evaluate_body`, the function the compiled integrator is built
    from, so both always solve the same equations.

    ``make_rhs(case)``: a prepared case of any model (quarter, half or full car:
    :func:`~regen_suspension.simulation.prepare_case`, :func:`~regen_suspension.vehicles.prepare`);
    ``y`` is the kernel's state (``case.state_layout``) and the road is the case's own (its sine,
    each wheel delayed as in the kernel, or its samples under each wheel, interpolated linearly).

    ``make_rhs(p, road_xo, road_vo)``: the quarter car of the parameter vector ``p``
    (:func:`pack_params`) on the road displacement (m, down +) and rate (m/s) given as functions of
    t. The state is ``y = [xs, vs, xu, vu, i]`` (:data:`STATE_LAYOUT`): sprung and unsprung
    displacements (m, down +, from static equilibrium) and velocities (m/s), and the coil current
    (A; constant unless the generator's inductance is on).

    ``f`` returns dy/dt in the order of ``y``.

    Raises
    ------
    ParameterError
        For a ``p`` that is not a parameter vector, and from ``f`` when ``y`` has the wrong length.
    """
    if road_xo is None and road_vo is None and hasattr(case, "wheel_params"):
        return _case_rhs(case)
    p = np.asarray(case, float)
    if p.shape != (L.N_PARAMS,):
        raise ParameterError(f"p has shape {p.shape}: must be the ({L.N_PARAMS},) vector of pack_params(), "
                             "or give a prepared case alone")
    if road_xo is None or road_vo is None:
        raise ParameterError("make_rhs(p, road_xo, road_vo): the road displacement and rate, as functions of t, "
                             "are needed with a parameter vector")

    inv_ms = p[L.INV_MS]

    def f(t, y):
        # evaluate_body with one body coordinate over one wheel, written out with scalars (solve_ivp calls
        # this ~10^5 times a run): the body's force is -f, its acceleration -f/Ms
        if len(y) != N_STATE:
            raise ParameterError(f"y has {len(y)} entries: the state is {N_STATE} entries, [{', '.join(STATE_LAYOUT)}]")
        fs, acc_u, di, *_ = wheel_terms(y[0], y[1], y[2], y[3], y[4], road_xo(t), road_vo(t), p)
        return [y[1], -fs * inv_ms, y[3], acc_u, di]

    return f


def _case_rhs(case):
    """:func:`make_rhs` of a prepared case (any model)."""
    P = case.wheel_params.copy()
    geo = np.ascontiguousarray(case.geometry[:, :3])
    shifts = case.geometry[:, 3].copy()
    nw = P.shape[0]
    amp, om = case.sine
    if om > 0.0:
        def road(t):
            ang = om * (t - shifts)
            return -amp * np.sin(ang), -amp * om * np.cos(ang)
    else:
        xo, vo = case.inputs()
        ns = 2 * case.n_steps + 1
        xo, vo = xo.reshape(nw, ns), vo.reshape(nw, ns)
        tt = np.arange(ns) * (0.5 * case.dt_s)

        def road(t):
            return (np.array([np.interp(t, tt, xo[j]) for j in range(nw)]),
                    np.array([np.interp(t, tt, vo[j]) for j in range(nw)]))

    return _body_rhs(P, geo, case.inv_mass, case.n_body, road, case.state_layout)


def _body_rhs(P, geo, inv_m, nb, road, layout):
    nw = P.shape[0]
    n = len(layout)
    free = np.zeros(nw, np.int64)  # no circuit mode held: the controller chooses

    def f(t, y):
        if len(y) != n:
            raise ParameterError(f"y has {len(y)} entries: the state is {n} entries, [{', '.join(layout)}]")
        u, w = road(t)
        dy = np.empty(n)
        evaluate_body(np.asarray(y, float), u, w, P, geo, inv_m, nb, dy, np.empty((nw, N_AUX)), free)
        return dy

    return f
