"""Linear DC generator, rectifier and battery circuit, and the ideal Re controller.

Thesis section 2.4, Figure 2.6, equations (2.4.5)-(2.4.7) and (2.4.17)-(2.4.23).

Generator: ``E_in = k Zdot`` (2.4.6) and ``F = k i`` (2.4.5), with the motor
constant ``k = B L Lm/Lc``. Equations (2.4.17)-(2.4.19) drop the factor Lm/Lc
("for equal length of magnet and coil") although Table 2.4 has Lm/Lc = 0.5;
the factor is kept everywhere here (erratum E5), as (2.4.20) does.

Circuit modes:

* shunt, switch A-C: ``i = E_in / (Rc + Re)``;
* charging, switch A-B, full-bridge rectifier and battery: conducts when
  ``|E_in| > E_ch = E_b + E_d``, then ``|i| = (|E_in| - E_ch)/(Rc + Re + r_b)``.

Ideal Re controller for a target law F*(Zdot). The printed (2.4.22) and
(2.4.23) are dimensionally garbled (erratum E6); the intended forms are

* shunt: ``Re = k^2 |Zdot| / |F*| - Rc``;
* charging: ``Re = k (|E_in| - E_ch) / |F*| - Rc - r_b``.

Re can never be negative. In charging the largest force is
``k (|E_in| - E_ch)/(Rc + r_b)``, which is small just above the threshold.
The *feasible* policy charges only when that reaches the target; the
*voltage-switched* policy charges whenever ``|E_in| > E_ch`` and clamps Re
at 0 (the workbook's earlier "thesis" policy).

The *as-printed* policy implements the printed (2.4.22)/(2.4.23) literally,
as a hypothesis about what the thesis computed: while ``|E_in| > E_ch``

* ``F = k (k - E_ch) Zdot / (Rc + Re + r_b)`` (2.4.22), i.e. the coil current
  ``i = (k - E_ch) Zdot / (Rc + Re + r_b)``: a volt is subtracted from V s/m;
* ``Re = [k (k - E_ch) - (Rc + r_b)] / (F*/Zdot)`` (2.4.23): an ohm is
  subtracted from N ohm s/m.

In SI units k (k - E_ch) = 1.4e5 N ohm s/m is far above Rc + r_b = 13 ohm, so
Re stays positive, there is no infeasible band, and the force is
``F* / (1 + (Rc + r_b)(F*/Zdot - 1) / (k (k - E_ch)))`` (secant in N s/m): 9 % below
the target at a secant of 1000 N s/m, 23 % at 3269 N s/m. The power balance does not close: E_in i - i^2 (Rc + Re + r_b) =
E_ch |i| |Zdot| (Zdot in m/s) is not the E_ch |i| that the diodes and battery
take (:func:`as_printed_imbalance_w`).

The scalar functions are plain Python and are compiled unchanged by
:mod:`regen_suspension.simulation`.
"""
from __future__ import annotations

import math

import numpy as np

from . import _layout as L
from .dampers import target_force, target_secant

RE_OPEN_OHM = 1e9  # Re used when the target force is exactly zero (open circuit)


def _sign(x):
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


def fixed_setting(zd, p, held=0):
    """:func:`controller_setting` of the fixed-Re damper: Re constant, charging where ``|E_in| > E_ch``."""
    if held == L.FORCE_NONE:
        charging = p[L.CHARGING] > 0.5 and abs(p[L.K_MOTOR] * zd) > p[L.E_SWITCH]
    else:
        charging = held == L.FORCE_CHARGING
    if charging:
        return L.MODE_CHARGING, p[L.RE_FIXED], math.nan
    return L.MODE_SHUNT, p[L.RE_FIXED], math.nan


def controller_setting(zd, p, held=0):
    """Switch mode and Re chosen by the circuit at relative velocity zd.

    Returns ``(mode, re_ohm, target_n)``: ``mode`` is :data:`MODE_SHUNT` or
    :data:`MODE_CHARGING`; ``target_n`` is F*(zd) (NaN for the fixed-Re
    damper, whose Re is constant and whose mode follows the thesis rule
    ``|E_in| > E_ch``).

    Both circuits run these equations. The converter is the charging branch with no EMF in the loop
    (E_b = E_d = r_b = 0 in ``p``): Re there is its emulated R_em = k^2 |Zdot| / |F*| - Rc, the
    shunt's own formula, so its force follows the target across its switch at ``p[E_SWITCH]`` = V_min.

    With ``held`` set (:data:`~regen_suspension._layout.FORCE_SHUNT` or ``FORCE_CHARGING``; the default
    :data:`~regen_suspension._layout.FORCE_NONE` = 0 lets the controller choose) the mode is held
    whatever zd is, and Re follows that mode's formula: the smooth continuation of the mode past its
    switch, with which the integrator reaches a located switch (the physics never sets it).
    """
    if p[L.KIND] == L.KIND_FIXED_RE:
        return fixed_setting(zd, p, held)
    k = p[L.K_MOTOR]
    rc = p[L.RC]
    rb = p[L.R_B]
    ech = p[L.E_B] + p[L.E_D]
    ein_abs = abs(k * zd)
    above = p[L.CHARGING] > 0.5 and ein_abs > p[L.E_SWITCH]  # E_ch for the bridge, V_min for the converter
    target = target_force(zd, p)
    f_abs = abs(target)
    drive = k * (ein_abs - ech)  # k (|E_in| - E_ch), N ohm
    if held == L.FORCE_NONE:
        charging = above and (p[L.POLICY] != L.POLICY_FEASIBLE or drive >= f_abs * (rc + rb))
    else:
        charging = held == L.FORCE_CHARGING
    if charging:
        if p[L.POLICY] == L.POLICY_AS_PRINTED:
            # (2.4.23) as printed, every line: [k (k - E_ch) - (Rc + r_b)] / secant (dimensionally inconsistent)
            re = (k * (k - ech) - (rc + rb)) / target_secant(zd, p)
        elif f_abs > 0.0:
            re = drive / f_abs - rc - rb  # charging form of (2.4.23), erratum E6
        else:
            re = RE_OPEN_OHM
        if re < 0.0:
            re = 0.0  # target out of reach: the voltage-switched policy clamps Re at 0
        return L.MODE_CHARGING, re, target
    if abs(zd) > 1e-6:
        re = k * k * abs(zd) / f_abs - rc  # shunt form of (2.4.21): Re = k^2 |Zdot| / |F*| - Rc
    else:
        re = k * k / target_secant(zd, p) - rc  # its exact limit at Zdot -> 0
    if re < 0.0:
        re = 0.0  # target above the short-circuit damping k^2/Rc (possible at low B)
    return L.MODE_SHUNT, re, target


def loop_resistance(mode, re, p):
    """Total loop resistance in ohm: Rc + Re (shunt) or Rc + Re + r_b (charging)."""
    if mode == L.MODE_CHARGING:
        return p[L.RC] + re + p[L.R_B]
    return p[L.RC] + re


def quasi_static_current(zd, mode, re, p):
    """Coil current in A without inductance, for the given mode and Re (and the clamp, if one is fitted)."""
    ein = p[L.K_MOTOR] * zd
    if mode == L.MODE_CHARGING and p[L.POLICY] == L.POLICY_AS_PRINTED and p[L.KIND] == L.KIND_CONTROLLED:
        return (p[L.K_MOTOR] - p[L.E_B] - p[L.E_D]) * zd / loop_resistance(mode, re, p)  # (2.4.22) as printed
    if mode == L.MODE_CHARGING:
        ech = p[L.E_B] + p[L.E_D]
        return _sign(ein) * (abs(ein) - ech) / loop_resistance(mode, re, p)
    return ein / loop_resistance(mode, re, p)


def passive_force(zd, p):
    """:func:`damper_force` of a passive damper (``KIND_LAW``): its law's force, no circuit."""
    f = target_force(zd, p)
    return f, f, 0.0, 0.0, L.MODE_PASSIVE, 0.0


def fixed_damper_force(zd, p, held=0):
    """:func:`damper_force` of the fixed-Re damper without inductance, small enough to be inlined where it is
    called (:func:`~regen_suspension.model.wheel_terms` calls it first).

    The current of :func:`quasi_static_current` with its loop's constant conductance (``p[G_SHUNT]``,
    ``p[G_CHARGING]``) in place of the division by :func:`loop_resistance`: within 2 ulp of the quotient. The
    force k i from Zdot in one multiplication, ``C_SHUNT Zdot`` or ``C_CHARGING Zdot - F_CHARGING sign(Zdot)``
    (pack_params): within 5 ulp of k i at the scale of C |Zdot| (``test_circuit``). Both took a division and two
    multiplications off each evaluation's path from Zdot to the force; the second alone, 8 % of a fixed-Re step
    (76.3-77.3 ns against 83.3-83.6, one pinned thread, alternating runs).
    """
    mode, re, target = fixed_setting(zd, p, held)
    ein = p[L.K_MOTOR] * zd
    if mode == L.MODE_CHARGING:
        s = _sign(zd)  # k > 0: the sign of E_in
        i = s * (abs(ein) - (p[L.E_B] + p[L.E_D])) * p[L.G_CHARGING]
        return p[L.C_CHARGING] * zd - s * p[L.F_CHARGING], target, i, re, mode, 0.0
    i = ein * p[L.G_SHUNT]
    return p[L.C_SHUNT] * zd, target, i, re, mode, 0.0


def current_rate(zd, i, mode, re, p):
    """di/dt in A/s of the coil with inductance L_e (0 when L_e = 0).

    ``L_e di/dt = E_in - R_total i - E_ch sign(i)`` in charging (the bridge
    opposes the current in either direction; sign taken from E_in at i = 0),
    ``L_e di/dt = E_in - (Rc + Re) i`` in shunt (and the converter). With a clamp the terminal
    voltage ``E_in - Rc i - L_e di/dt`` is held at the clamp voltage where the circuit would ask more.
    """
    le = p[L.L_E]
    if le <= 0.0:
        return 0.0
    ein = p[L.K_MOTOR] * zd
    v = ein - loop_resistance(mode, re, p) * i
    if mode == L.MODE_CHARGING and p[L.POLICY] == L.POLICY_AS_PRINTED and p[L.KIND] == L.KIND_CONTROLLED:
        return (v - (p[L.E_B] + p[L.E_D]) * zd) / le  # the driving voltage of (2.4.22): (k - E_ch) Zdot
    if mode == L.MODE_CHARGING:
        s = _sign(i)
        if s == 0.0:
            s = _sign(ein)
        v -= (p[L.E_B] + p[L.E_D]) * s
    if p[L.KINKS] >= L.KINK_CLAMP:
        vt = ein - p[L.RC] * i - v  # the terminal voltage the circuit asks for
        if abs(vt) > p[L.CLAMP_V]:  # the clamp holds the terminals at vc: L di/dt = E_in - Rc i - vc sign
            v = ein - p[L.RC] * i - p[L.CLAMP_V] * _sign(vt)
    return v / le


def damper_force(zd, i_state, p, held=0):
    """Damper force and circuit state at relative velocity zd (m/s).

    Parameters
    ----------
    zd : float
        Relative velocity Zdot, m/s (compression positive).
    i_state : float
        Coil current state, A; used only when the inductance L_e > 0.
    p : ndarray
        Flat parameter vector.
    held : int
        A circuit mode held by the integrator at a located switch (:func:`controller_setting`).

    Returns
    -------
    (force_n, target_n, current_a, re_ohm, mode, di_dt)
    """
    if p[L.KIND] == L.KIND_LAW:
        return passive_force(zd, p)
    if p[L.KIND] == L.KIND_FIXED_RE:
        if p[L.L_E] <= 0.0:
            return fixed_damper_force(zd, p, held)
        # its own small function, not controller_setting's first branch: the compiler inlines this one, while
        # the call of the whole controller (not inlined) cost the fixed-Re library grid about a quarter of its
        # step (alternating runs: 164-198 against 239-349 ns a step; the same results to the bit)
        mode, re, target = fixed_setting(zd, p, held)
    else:
        mode, re, target = controller_setting(zd, p, held)
    if p[L.L_E] > 0.0:
        i = i_state
        di = current_rate(zd, i, mode, re, p)
    else:
        i = quasi_static_current(zd, mode, re, p)
        di = 0.0
        if re > 0.0 and p[L.KIND] == L.KIND_CONTROLLED and p[L.POLICY] != L.POLICY_AS_PRINTED:
            # Re of (2.4.21)/(2.4.23) (erratum E6), not clamped, makes k i = F* exactly, in either mode and
            # circuit: the force is the target itself, not k i after two divisions, which only added
            # round-off and the divisions' latency to every stage (a cold thesis study: 11 % less time, measured)
            return target, target, i, re, mode, di
    return p[L.K_MOTOR] * i, target, i, re, mode, di


# ------------------------------------------------------------ power split


def power_split(ein_v, current_a, re_ohm, mode, circuit, generator):
    """Instantaneous power terms in W, as arrays (NumPy, vectorised), of either circuit.

    Returns a dict with

    * ``pog_w``  generator power E_in i (equals damper power F Zdot);
    * ``por_w``  the resistive heat: i^2 Rc in the coil and, in Re, the current the external branch
      takes (the bridge's and the shunt's Re; the converter's R_em is not a resistor);
    * ``pdiode_w`` E_d |i| while the bridge charges;
    * ``prb_w``  r_b i^2 while the bridge charges;
    * ``pob_w``  the power into the battery while charging: E_b |i| for the bridge (the thesis's POB),
      ``efficiency`` i^2 R_em for the converter;
    * ``pob_rated_w`` of that, the share at the battery's rated voltage (12 V of its 18 V charging
      voltage): the power stored. For the bridge the same current at 12 V; E_b = 18 V already holds
      the overvoltage that r_b stands for;
    * ``pconv_w`` the converter's loss (1 - efficiency) i^2 R_em while it runs (0 for the bridge);
    * ``pclamp_w`` the clamp's dissipation, its voltage times the current it carries.

    ``pog = por + pdiode + prb + pob + pconv + pclamp`` exactly, in every mode, without inductance
    (with it, E_in i also holds the coil's stored energy's rate L i di/dt). The thesis defines POB
    both as "POG - POR" (section 4.2, Figure 4.1) and as "charging voltage x charging current"
    (section 4.2); the first is reported as ``pog_minus_por_w``.
    """
    ein = np.asarray(ein_v, float)
    i = np.asarray(current_a, float)
    re = np.asarray(re_ohm, float)
    charging = np.asarray(mode) == L.MODE_CHARGING
    rc = generator.coil_resistance_ohm
    converter = circuit.name == "converter"
    i2 = i * i
    pog = ein * i
    vc = circuit.clamp_voltage_v
    # the current through the external branch: all of i, or where the clamp conducts what the branch takes at vc
    ech = 0.0 if converter else circuit.threshold_v
    rb = circuit.battery_resistance_ohm
    clamped = np.abs(_terminal_need(i, re, charging, circuit)) > vc if vc < np.inf else None
    if clamped is not None and clamped.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            r_branch = re + np.where(charging, rb, 0.0)
            i_b = np.sign(i) * np.where(charging & (not converter), np.maximum(vc - ech, 0.0), vc) / r_branch
        ib = np.where(clamped, np.where(np.isfinite(i_b), i_b, 0.0), i)
        pclamp = np.where(clamped, vc * np.abs(i - ib), 0.0)
        por = i2 * rc + ib * ib * re
    else:
        ib = i
        pclamp = np.zeros_like(i)
        por = i2 * (rc + re)
    ib2 = ib * ib
    if converter:
        taken = np.where(charging, ib2 * re, 0.0)
        por = np.where(charging, i2 * rc, por)
        pob = circuit.efficiency * taken
        pconv = taken - pob
        pdiode = prb = np.zeros_like(i)
        pob_rated = pob * (circuit.rated_voltage_v / circuit.battery_voltage_v)
    else:
        pdiode = np.where(charging, circuit.diode_drop_v * np.abs(ib), 0.0)
        prb = np.where(charging, rb * ib2, 0.0)
        pob = np.where(charging, circuit.battery_voltage_v * np.abs(ib), 0.0)
        pob_rated = np.where(charging, circuit.rated_voltage_v * np.abs(ib), 0.0)
        pconv = np.zeros_like(i)
    return {"pog_w": pog, "por_w": por, "pdiode_w": pdiode, "prb_w": prb, "pob_w": pob, "pob_rated_w": pob_rated,
            "pconv_w": pconv, "pclamp_w": pclamp, "pog_minus_por_w": pog - por}


def _terminal_need(i, re, charging, circuit):
    """The terminal voltage the external circuit needs to pass coil current i, V (no clamp; arrays)."""
    if circuit.name == "converter":
        return re * i
    return re * i + np.where(charging, circuit.battery_resistance_ohm * i + circuit.threshold_v * np.sign(i), 0.0)


def coil_voltages(run) -> dict:
    """The coil's terminal voltage and its self-induction voltage L_e di/dt over a run, V (arrays).

    ``terminal_v``: what the external circuit puts across the coil, the clamp voltage where the clamp
    conducts; ``inductor_v`` = E_in - Rc i - terminal_v, which is L_e di/dt (0 without inductance,
    to round-off). A mode switch that changes the external circuit's resistance at a current the
    inductance holds shows as a jump of ``terminal_v``.
    """
    df = run.df
    i = df["current_a"].to_numpy()
    charging = df["mode"].to_numpy() == L.MODE_CHARGING
    vc = run.circuit.clamp_voltage_v
    vt = np.clip(_terminal_need(i, df["re_ohm"].to_numpy(), charging, run.circuit), -vc, vc)
    return {"terminal_v": vt, "inductor_v": df["ein_v"].to_numpy() - run.generator.coil_resistance_ohm * i - vt}


def as_printed_imbalance_w(zdot_mps, current_a, mode, circuit):
    """Power the as-printed (2.4.22) circuit fails to account for, W (0 in shunt).

    POG - POR - P_diode - P_rb - POB = E_ch |i| (|Zdot| - 1), with Zdot in m/s: the printed equation
    puts E_ch Zdot, not E_ch, across the bridge and the battery.
    """
    z = np.asarray(zdot_mps, float)
    i = np.asarray(current_a, float)
    return np.where(np.asarray(mode) == L.MODE_CHARGING, circuit.threshold_v * np.abs(i) * (np.abs(z) - 1.0), 0.0)


def required_re(zdot_mps, law, generator, circuit):
    """Re (ohm) that realises ``law`` in shunt and in charging mode, as arrays.

    For the notebook figure "Re(Zdot) needed in each mode". Where a mode
    cannot deliver the target, NaN is returned for that mode (charging below
    threshold or above the reachable force; shunt above k^2/Rc).
    """
    z = np.asarray(zdot_mps, float)
    k = generator.motor_constant
    rc = generator.coil_resistance_ohm
    rb = circuit.battery_resistance_ohm
    ech = circuit.threshold_v
    f = np.abs(law.force(z))
    sec = law.secant(z)
    re_shunt = k * k / sec - rc
    re_shunt = np.where(re_shunt >= 0.0, re_shunt, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        re_ch = k * (np.abs(k * z) - ech) / f - rc - rb
    re_ch = np.where((np.abs(k * z) > ech) & (re_ch >= 0.0), re_ch, np.nan)
    return re_shunt, re_ch


def fixed_re_force(zdot_mps, re_ohm: float, generator, circuit):
    """Quasi-static force (N) of the fixed-Re damper against Zdot (m/s), as an array.

    The thesis's switch rule: shunt ``k^2 Zdot / (Rc + Re)`` while ``|E_in| <= E_ch``, charging
    ``sign(Zdot) k (|E_in| - E_ch) / (Rc + Re + r_b)`` above it ((2.4.17)-(2.4.19) with Lm/Lc kept).
    """
    z = np.asarray(zdot_mps, float)
    k, rc, rb = generator.motor_constant, generator.coil_resistance_ohm, circuit.battery_resistance_ohm
    ein = np.abs(k * z)
    return np.where(ein > circuit.threshold_v, np.sign(z) * k * (ein - circuit.threshold_v) / (rc + re_ohm + rb),
                    k * k * z / (rc + re_ohm))


def charging_threshold_mps(generator, circuit) -> float:
    """Relative speed |Zdot| above which charging can conduct: E_ch / k, m/s."""
    return circuit.threshold_v / generator.motor_constant
