"""The RMS regeneration efficiency of a Gaussian relative velocity, in closed form and by quadrature.

The thesis's efficiency is RMS(POB) / RMS(POG) (section 4.2), with POG = E_in i the generator's
power and POB = E_b |i| the battery's while the circuit charges (0 in shunt). While charging with
the force on target, F = k i and E_in = k Zdot, so instant by instant

    POB / POG = E_b |i| / (k Zdot i) = E_b / (k |Zdot|).

For a memoryless circuit (no coil inductance: the workbook's default, and the thesis's) both powers
are functions of Zdot alone. If Zdot is Gaussian with RMS sigma, both RMS values are
one-dimensional integrals, and the efficiency is a function of sigma (and of the damper, k and the
circuit) alone:

    eta(sigma) = sqrt(E[POB(Z)^2] / E[POG(Z)^2]),   Z ~ N(0, sigma^2).

With v the relative speed above which the circuit charges and s = v / sigma (phi the standard
normal density, Q its upper tail):

* a linear target law F = c Zdot: E[POG^2] = 3 c^2 sigma^4 and
  E[POB^2] = (E_b c / k)^2 sigma^2 (2 s phi(s) + 2 Q(s)), so
  ``eta = (E_b / (k v)) s sqrt((2 s phi(s) + 2 Q(s)) / 3)``;
* a saturated law F = F_max sign(Zdot): E[POG^2] = F_max^2 sigma^2 and
  E[POB^2] = (E_b F_max / k)^2 2 Q(s), so ``eta = (E_b / (k v)) s sqrt(2 Q(s))``.

Both shapes rise from 0 at s = 0 (a rough road: the charging share is all of the time but
POB/POG = E_b/(k|Zdot|) is small), peak once, and fall to 0 as s grows (a smooth road: the circuit
rarely charges). The threshold v is E_ch/k for the voltage rule; the feasible policy charges only
where the target force can be reached, k (k|Zdot| - E_ch) >= |F| (Rc + r_b), which for the linear
law gives v = k E_ch / (k^2 - c (Rc + r_b)).

:func:`gaussian_rms_efficiency` computes eta(sigma) for any damper with the implemented
controller (the thesis's laws, any policy), by quadrature over its power map
(:func:`power_map`).
"""
from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np
from scipy import special

from . import _layout as L
from ._twins import JIT
from .circuit import power_split
from .dampers import as_damper
from .model import pack_params
from .parameters import CircuitParams, GeneratorParams, ParameterError, as_circuit, thesis_circuit, thesis_generator

_damper_force = JIT["damper_force"]


def _phi(s):
    return np.exp(-0.5 * np.square(s)) / math.sqrt(2.0 * math.pi)


def _q(s):
    return 0.5 * special.erfc(np.asarray(s, float) / math.sqrt(2.0))


def linear_shape(s):
    """s sqrt((2 s phi(s) + 2 Q(s)) / 3): the linear law's eta (E_b / (k v))^-1 at s = v / sigma."""
    s = np.asarray(s, float)
    return s * np.sqrt((2.0 * s * _phi(s) + 2.0 * _q(s)) / 3.0)


def saturated_shape(s):
    """s sqrt(2 Q(s)): the saturated law's eta (E_b / (k v))^-1 at s = v / sigma."""
    s = np.asarray(s, float)
    return s * np.sqrt(2.0 * _q(s))


def shape_peak(shape) -> tuple[float, float]:
    """``(s*, shape(s*))``: where a shape of this module peaks (bounded search on 0.05 <= s <= 6)."""
    from scipy import optimize  # imported here: at the top it was 0.26 s of every kernel's import of the package

    res = optimize.minimize_scalar(lambda s: -float(shape(s)), bounds=(0.05, 6.0), method="bounded",
                                   options={"xatol": 1e-10})
    if not res.success:
        raise RuntimeError(f"shape_peak: {res.message}")
    return float(res.x), float(shape(res.x))


def linear_threshold_mps(c_ns_per_m: float, generator: GeneratorParams | None = None,
                         circuit: CircuitParams | None = None, policy: str = "feasible") -> float:
    """The relative speed (m/s) above which the circuit charges with a linear target law F = c Zdot."""
    g, ci = generator or thesis_generator(), circuit or thesis_circuit()
    k, ech = g.motor_constant, ci.battery_voltage_v + ci.diode_drop_v
    if policy != "feasible":
        return ech / k
    room = k * k - c_ns_per_m * (g.coil_resistance_ohm + ci.battery_resistance_ohm)
    if room <= 0.0:
        return math.inf  # the target is out of reach at every speed: the circuit never charges
    return k * ech / room


def linear_rms_efficiency(sigma_mps, c_ns_per_m: float, generator: GeneratorParams | None = None,
                          circuit: CircuitParams | None = None, policy: str = "feasible"):
    """Closed-form eta(sigma) of a linear target law (module docstring), ideal tracking."""
    g, ci = generator or thesis_generator(), circuit or thesis_circuit()
    v = linear_threshold_mps(c_ns_per_m, g, ci, policy)
    sigma = np.asarray(sigma_mps, float)
    return ci.battery_voltage_v / (g.motor_constant * v) * linear_shape(v / sigma)


@numba.njit(cache=True, error_model="numpy")
def _forces(z, p):
    """``(force, target, current, Re, mode, di/dt)`` of the memoryless circuit at each velocity of z."""
    out = np.empty((6, z.size))
    for q in range(z.size):
        f, target, i, re, mode, di = _damper_force(z[q], 0.0, p, 0)
        out[0, q], out[1, q], out[2, q], out[3, q], out[4, q], out[5, q] = f, target, i, re, mode, di
    return out[0], out[1], out[2], out[3], out[4], out[5]


def powers_at(zdot_mps, damper, generator: GeneratorParams | None = None, circuit: CircuitParams | None = None):
    """``(pog, pob)`` in W of the memoryless circuit at each relative velocity of ``zdot_mps`` (m/s).

    The implemented controller (policy, Re clamp, threshold) without inductance: the circuit's
    quasi-static answer (with inductance the current lags its target by about T_d).
    """
    d = as_damper(damper)
    if not d.is_electrical:
        raise ParameterError(f"damper = {d.name!r}: the efficiency needs a generator damper")
    g = generator or thesis_generator()
    if g.inductance:
        g = dataclasses.replace(g, inductance=False)
    z = np.ascontiguousarray(zdot_mps, float).ravel()
    c = as_circuit(circuit)
    _f, _t, i, re, mode, _di = _forces(z, pack_params(None, d, g, c))
    return z * _f, power_split(g.motor_constant * z, i, re, mode, c, g)["pob_w"]


def power_map(damper, generator: GeneratorParams | None = None, circuit: CircuitParams | None = None,
              z_max_mps: float = 5.0, n: int = 400001):
    """``(zdot, pog, pob)`` on a uniform grid of n relative velocities in [-z_max, z_max] (:func:`powers_at`)."""
    z = np.linspace(-z_max_mps, z_max_mps, int(n))
    pog, pob = powers_at(z, damper, generator, circuit)
    return z, pog, pob


def sample_rms_efficiency(zdot_mps, damper, generator: GeneratorParams | None = None,
                          circuit: CircuitParams | None = None) -> float:
    """RMS POB / RMS POG of :func:`powers_at` over samples of Zdot (a run's own distribution)."""
    pog, pob = powers_at(zdot_mps, damper, generator, circuit)
    return math.sqrt(float(np.mean(pob**2)) / float(np.mean(pog**2)))


def gaussian_rms_efficiency(sigma_mps, damper, generator: GeneratorParams | None = None,
                            circuit: CircuitParams | None = None, cache: bool = False):
    """eta(sigma) = RMS POB / RMS POG for Zdot ~ N(0, sigma^2), by quadrature over :func:`power_map`.

    ``sigma_mps``: RMS relative velocities (m/s, array). Each sigma gets its own grid, to 10 sigma
    with 4000 points per sigma; the trapezoid's error at the power map's jumps (the switch speeds)
    is then below 1e-4 relative (tested against the closed form). ``cache=True`` keeps the result in
    ``runs/.cache``, keyed by the package's source and every input (a curve of 400 sigmas takes
    about 4 s).
    """
    sig = np.atleast_1d(np.asarray(sigma_mps, float))
    if not np.all(np.isfinite(sig)) or np.any(sig <= 0):
        raise ParameterError(f"sigma_mps = {sigma_mps!r}: must be finite and > 0 (an RMS relative velocity, m/s)")
    if cache:
        from .sweeps import kept  # sweeps does not import this module: no cycle

        out = kept("gaussian-efficiency", (sig, as_damper(damper), generator or thesis_generator(), as_circuit(circuit)),
                   lambda: gaussian_rms_efficiency(sig, damper, generator, circuit))
        return out if np.ndim(sigma_mps) else float(out[0])
    out = np.empty(sig.size)
    for q, s in enumerate(sig):
        z, pog, pob = power_map(damper, generator, circuit, 10.0 * float(s), GRID_PER_SIGMA * 20 + 1)
        w = _phi(z / s)
        out[q] = math.sqrt(np.trapezoid(w * pob**2, z) / np.trapezoid(w * pog**2, z))
    return out if np.ndim(sigma_mps) else float(out[0])


GRID_PER_SIGMA = 4000  #: quadrature points per sigma of :func:`gaussian_rms_efficiency`'s grid
