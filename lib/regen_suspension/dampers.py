"""Damper laws: force as a function of the relative velocity Zdot.

Force is positive in compression (Zdot > 0) and resists the motion.

* :class:`PiecewiseLinearLaw` - the conventional asymmetric damper, eq. (2.2.1),
  in its continuous form (erratum E3: the printed high-speed rebound branch
  ``C3 a2 + C4 [Zdot - a2 sign(Zdot)]`` jumps at the knee; the continuous
  ``C3 a2 + C4 (Zdot - a2)`` is implemented).
* :class:`ContinuousAsymmetricLaw` - eq. (2.4.24).
* :class:`ContinuousSymmetricLaw` - eq. (2.4.25).
* :class:`LinearLaw` - ``F = c Zdot`` (tests, fixed-coefficient studies).

The identity ``(1 - exp(-k Zdot)) / (1 + exp(-k Zdot)) = tanh(k Zdot / 2)`` is
used for (2.4.24) and (2.4.25); it is exact and does not overflow.

The scalar functions at the top take the flat parameter vector of
:mod:`regen_suspension._layout`; they are plain Python and are compiled
unchanged by :mod:`regen_suspension.simulation`.
"""
from __future__ import annotations

import functools
import math
import warnings
from dataclasses import dataclass

import numpy as np

from . import _layout as L
from .parameters import ParameterError, _Validated, check_finite, check_positive


# ---------------------------------------------------------------- scalar core


def piecewise_force(zd, c1, c2, c3, c4, a1, a2):
    """Conventional asymmetric damper, thesis (2.2.1), continuous form, N."""
    if zd >= 0.0:
        if zd < a1:
            return c1 * zd
        return c1 * a1 + c2 * (zd - a1)
    if zd > a2:
        return c3 * zd
    # thesis (2.2.1) prints C3 a2 + C4 [Zdot - a2 sign(Zdot)]; that jumps by
    # 2 C4 a2 at the knee. Continuous form (erratum E3):
    return c3 * a2 + c4 * (zd - a2)


def _tanh(x):
    """tanh(x) within 2.3 ulp of the C library's, in about 9 ns compiled instead of 22.

    The Taylor series to x^15 below |x| = 1/8 (truncation below 1e-17 of tanh there),
    ``(1 - e^-2|x|) / (1 + e^-2|x|)`` above with the sign of x, and +-1 beyond |x| = 19.1, where
    tanh rounds to 1. The laws (2.4.24)/(2.4.25) call it at every stage of every step: with the C
    library's tanh (which goes through expm1) it took about 28 % of their kernel (perf).
    """
    a = abs(x)
    if a < 0.125:
        x2 = x * x
        return x * (1.0 + x2 * (-1.0 / 3.0 + x2 * (2.0 / 15.0 + x2 * (-17.0 / 315.0 + x2 * (62.0 / 2835.0 + x2 * (
            -1382.0 / 155925.0 + x2 * (21844.0 / 6081075.0 + x2 * (-929569.0 / 638512875.0))))))))
    if a > 19.1:
        return math.copysign(1.0, x)
    e = math.exp(-2.0 * a)
    return math.copysign((1.0 - e) / (1.0 + e), x)


def _tanh_over_x(x):
    """tanh(x) / x, exact limit 1 at x = 0."""
    if abs(x) < 1e-4:
        return 1.0 - x * x / 3.0
    return math.tanh(x) / x


def saturating_force(zd, f_n, rate, slope):
    """``F = f_n tanh(rate Zdot / 2) (1 + slope |Zdot|)``, the shape of (2.4.24)/(2.4.25)."""
    return f_n * _tanh(0.5 * rate * zd) * (1.0 + slope * abs(zd))


def saturating_secant(zd, f_n, rate, slope):
    """``F / Zdot`` of :func:`saturating_force`, finite at Zdot = 0, N s/m."""
    h = 0.5 * rate
    return f_n * h * _tanh_over_x(h * zd) * (1.0 + slope * abs(zd))


def target_force(zd, p):
    """Force of the law selected by ``p[LAW]`` at relative velocity zd (m/s), N."""
    law = p[L.LAW]
    if law == L.LAW_PIECEWISE:
        return piecewise_force(zd, p[L.C1], p[L.C2], p[L.C3], p[L.C4], p[L.A1], p[L.A2])
    if law == L.LAW_CONT_ASYM:
        if zd >= 0.0:  # thesis (2.4.24), compression branch
            return saturating_force(zd, p[L.AS_FC], p[L.AS_KC], p[L.AS_BC])
        return saturating_force(zd, p[L.AS_FR], p[L.AS_KR], p[L.AS_BR])  # rebound branch
    if law == L.LAW_CONT_SYM:  # thesis (2.4.25)
        return saturating_force(zd, p[L.SY_F], p[L.SY_K], p[L.SY_B])
    return p[L.C_LIN] * zd


def target_secant(zd, p):
    """Secant slope F*/Zdot of the selected law, N s/m; finite and > 0 at Zdot = 0.

    This is the damping coefficient the Re controller must realise in shunt
    mode (thesis 2.4.21).
    """
    law = p[L.LAW]
    if law == L.LAW_PIECEWISE:
        if zd >= 0.0:
            if zd < p[L.A1]:
                return p[L.C1]
            return p[L.C2] + (p[L.C1] - p[L.C2]) * p[L.A1] / zd  # (2.4.21), third line
        if zd > p[L.A2]:
            return p[L.C3]
        return p[L.C4] + (p[L.C3] - p[L.C4]) * p[L.A2] / zd  # (2.4.21), fourth line, continuous form
    if law == L.LAW_CONT_ASYM:
        if zd >= 0.0:
            return saturating_secant(zd, p[L.AS_FC], p[L.AS_KC], p[L.AS_BC])
        return saturating_secant(zd, p[L.AS_FR], p[L.AS_KR], p[L.AS_BR])
    if law == L.LAW_CONT_SYM:
        return saturating_secant(zd, p[L.SY_F], p[L.SY_K], p[L.SY_B])
    return p[L.C_LIN]


def target_branch(zd, p):
    """Which smooth piece of the law zd falls on: it changes exactly where the law has a kink.

    The asymmetric laws change slope at Zdot = 0 ((2.2.1): C1 vs C3; (2.4.24): 470 vs 3269 N s/m)
    and (2.2.1) again at its knees; the symmetric and linear laws are C1 everywhere.
    """
    law = p[L.LAW]
    if law == L.LAW_PIECEWISE:
        b = 1 if zd >= 0.0 else 0
        if zd >= p[L.A1] or zd <= p[L.A2]:
            b += 2
        return b
    if law == L.LAW_CONT_ASYM:
        return 1 if zd >= 0.0 else 0
    return 0


# ------------------------------------------------------------- law objects


class _Law(_Validated):
    code = L.LAW_LINEAR
    name = "law"

    def fill(self, p: np.ndarray) -> None:
        """Write this law's coefficients into a flat parameter vector."""
        raise NotImplementedError

    def _vector(self) -> np.ndarray:
        p = np.zeros(L.N_PARAMS)
        p[L.LAW] = self.code
        self.fill(p)
        return p

    def force(self, zdot_mps):
        """Force in N at relative velocity ``zdot_mps`` (m/s, array or scalar)."""
        p = self._vector()
        z = np.asarray(zdot_mps, dtype=float)
        out = np.array([target_force(float(v), p) for v in z.ravel()]).reshape(z.shape)
        return out if out.ndim else float(out)

    def secant(self, zdot_mps):
        """Secant damping coefficient F/Zdot in N s/m (array or scalar)."""
        p = self._vector()
        z = np.asarray(zdot_mps, dtype=float)
        out = np.array([target_secant(float(v), p) for v in z.ravel()]).reshape(z.shape)
        return out if out.ndim else float(out)

    def max_slope(self) -> float:
        """Largest tangent slope dF/dZdot over |Zdot| <= 5 m/s, N s/m (sets the step)."""
        return _slopes(self)[0]

    def min_secant(self) -> float:
        """Smallest secant F/Zdot over 1e-4 <= |Zdot| <= 5 m/s, N s/m."""
        return _slopes(self)[1]


@functools.lru_cache(maxsize=256)
def _slopes(law) -> tuple[float, float]:
    z = np.linspace(-5.0, 5.0, 20001)
    f = law.force(z)
    zs = np.concatenate([-np.geomspace(5.0, 1e-4, 400), np.geomspace(1e-4, 5.0, 400)])
    return float(np.max(np.abs(np.diff(f) / np.diff(z)))), float(np.min(law.secant(zs)))


@dataclass(frozen=True)
class LinearLaw(_Law):
    """``F = c Zdot``."""

    c_ns_per_m: float = 1000.0  #: damping coefficient, N s/m
    code = L.LAW_LINEAR
    name = "linear"
    _POSITIVE = {"c_ns_per_m": "damping coefficient, N s/m"}

    def fill(self, p):
        p[L.C_LIN] = self.c_ns_per_m


@dataclass(frozen=True)
class PiecewiseLinearLaw(_Law):
    """Conventional asymmetric damper, thesis (2.2.1) and Table 2.2."""

    c1_ns_per_m: float = 514.5  #: compression, low speed
    c2_ns_per_m: float = 176.75  #: compression, high speed
    c3_ns_per_m: float = 2747.5  #: rebound, low speed
    c4_ns_per_m: float = 462.0  #: rebound, high speed
    a1_mps: float = 0.1524  #: compression knee, m/s (> 0)
    a2_mps: float = -0.2163  #: rebound knee, m/s (< 0)
    code = L.LAW_PIECEWISE
    name = "piecewise"
    _POSITIVE = {
        "c1_ns_per_m": "C1, N s/m",
        "c2_ns_per_m": "C2, N s/m",
        "c3_ns_per_m": "C3, N s/m",
        "c4_ns_per_m": "C4, N s/m",
        "a1_mps": "compression knee a1, m/s",
    }

    def __post_init__(self):
        super().__post_init__()
        a2 = check_finite("a2_mps", self.a2_mps, "rebound knee a2, m/s")
        if a2 >= 0.0:
            raise ParameterError(f"a2_mps (rebound knee a2, m/s) = {a2:g}: must be < 0")
        object.__setattr__(self, "a2_mps", a2)

    def fill(self, p):
        p[L.C1], p[L.C2], p[L.C3], p[L.C4] = self.c1_ns_per_m, self.c2_ns_per_m, self.c3_ns_per_m, self.c4_ns_per_m
        p[L.A1], p[L.A2] = self.a1_mps, self.a2_mps

    @property
    def knee_forces_n(self) -> tuple[float, float]:
        """(C1 a1, C3 a2): the forces at the two knees, N."""
        return self.c1_ns_per_m * self.a1_mps, self.c3_ns_per_m * self.a2_mps


@dataclass(frozen=True)
class ContinuousAsymmetricLaw(_Law):
    """Thesis (2.4.24): ``F = Fc tanh(kc Z/2)(1 + bc Z)`` for Z >= 0, ``Fr tanh(kr Z/2)(1 + br |Z|)`` below."""

    fc_n: float = 78.41
    kc_s_per_m: float = 12.0
    bc_s_per_m: float = 2.15
    fr_n: float = 594.3
    kr_s_per_m: float = 11.0
    br_s_per_m: float = 0.7
    code = L.LAW_CONT_ASYM
    name = "continuous_asymmetric"
    _POSITIVE = {"fc_n": "compression force scale, N", "kc_s_per_m": "compression rate, s/m",
                 "fr_n": "rebound force scale, N", "kr_s_per_m": "rebound rate, s/m"}
    _NONNEG = {"bc_s_per_m": "compression slope factor, s/m", "br_s_per_m": "rebound slope factor, s/m"}

    def fill(self, p):
        p[L.AS_FC], p[L.AS_KC], p[L.AS_BC] = self.fc_n, self.kc_s_per_m, self.bc_s_per_m
        p[L.AS_FR], p[L.AS_KR], p[L.AS_BR] = self.fr_n, self.kr_s_per_m, self.br_s_per_m


@dataclass(frozen=True)
class ContinuousSymmetricLaw(_Law):
    """Thesis (2.4.25): ``F = F0 tanh(k Z/2)(1 + b |Z|)``.

    F0 is the mean of the two saturation forces of (2.4.24). The thesis prints
    (78.41 + 594.2)/2; 594.2 is a typo for the 594.3 of (2.4.24) (erratum E9),
    so F0 = (78.41 + 594.3)/2 = 336.355 N.
    """

    f_n: float = (78.41 + 594.3) / 2.0
    k_s_per_m: float = 10.0
    b_s_per_m: float = 0.34
    code = L.LAW_CONT_SYM
    name = "continuous_symmetric"
    _POSITIVE = {"f_n": "force scale, N", "k_s_per_m": "rate, s/m"}
    _NONNEG = {"b_s_per_m": "slope factor, s/m"}

    def fill(self, p):
        p[L.SY_F], p[L.SY_K], p[L.SY_B] = self.f_n, self.k_s_per_m, self.b_s_per_m


# ---------------------------------------------------------------- dampers

DAMPER_NAMES = (
    "conventional",
    "discontinuous_asymmetric",
    "continuous_asymmetric",
    "continuous_symmetric",
    "fixed_re",
    "linear",
)
POLICIES = ("feasible", "voltage_switched", "as_printed")
#: old policy names still accepted, with a DeprecationWarning, for one release
POLICY_ALIASES = {"thesis": "voltage_switched"}
_POLICY_CODES = {"feasible": L.POLICY_FEASIBLE, "voltage_switched": L.POLICY_VOLTAGE_SWITCHED,
                 "as_printed": L.POLICY_AS_PRINTED}


@dataclass(frozen=True)
class Damper:
    """What sits between the sprung and unsprung masses.

    Build it with :func:`conventional`, :func:`regenerative`, :func:`fixed_re`
    or :func:`linear` rather than directly.
    """

    name: str
    kind: int
    law: _Law
    policy: str = "feasible"
    re_ohm: float = 0.0

    def __post_init__(self):
        if self.policy in POLICY_ALIASES:
            new = POLICY_ALIASES[self.policy]
            warnings.warn(f"policy = {self.policy!r} is deprecated and will be removed in the next release; "
                          f"it is {new!r} (charge whenever |E_in| > E_ch, Re clamped at 0)", DeprecationWarning,
                          stacklevel=4)
            object.__setattr__(self, "policy", new)
        if self.policy not in POLICIES:
            raise ParameterError(f"policy = {self.policy!r}: must be one of {POLICIES}")
        if self.kind == L.KIND_FIXED_RE:
            object.__setattr__(self, "re_ohm", check_positive("re_ohm", self.re_ohm, "external resistance, ohm", allow_zero=True))

    @property
    def is_electrical(self) -> bool:
        """True for the generator-based dampers."""
        return self.kind != L.KIND_LAW

    def fill(self, p: np.ndarray) -> None:
        """Write the damper selection and law into a flat parameter vector."""
        p[L.KIND] = self.kind
        p[L.LAW] = self.law.code
        p[L.POLICY] = _POLICY_CODES[self.policy]
        p[L.RE_FIXED] = self.re_ohm
        self.law.fill(p)

    def describe(self) -> dict:
        """Flat dict of the damper's settings (carried with every result)."""
        d = {"damper": self.name, "policy": self.policy if self.is_electrical else "", "law": self.law.name}
        if self.kind == L.KIND_FIXED_RE:
            d["re_ohm"] = self.re_ohm
        d.update({f"law_{k}": v for k, v in self.law.as_dict().items()})
        return d


def conventional(law: PiecewiseLinearLaw | None = None) -> Damper:
    """The hydraulic conventional damper following (2.2.1) directly."""
    return Damper("conventional", L.KIND_LAW, law or PiecewiseLinearLaw())


def linear(c_ns_per_m: float = 1000.0) -> Damper:
    """A linear viscous damper ``F = c Zdot``."""
    return Damper("linear", L.KIND_LAW, LinearLaw(c_ns_per_m))


_REGEN_LAWS = {
    "discontinuous_asymmetric": PiecewiseLinearLaw,
    "continuous_asymmetric": ContinuousAsymmetricLaw,
    "continuous_symmetric": ContinuousSymmetricLaw,
}


def regenerative(name: str = "continuous_asymmetric", policy: str = "feasible", law: _Law | None = None) -> Damper:
    """The generator with the ideal Re controller.

    Parameters
    ----------
    name : {"discontinuous_asymmetric", "continuous_asymmetric", "continuous_symmetric"}
        Which target law: (2.2.1), (2.4.24) or (2.4.25).
    policy : {"feasible", "voltage_switched", "as_printed"}
        ``"feasible"`` (default) charges only when the target force can be
        reached while charging, and otherwise stays in shunt;
        ``"voltage_switched"`` charges whenever ``|E_in| > E_ch`` and clamps Re
        at 0 when the target is out of reach (``"thesis"`` is its deprecated
        old name); ``"as_printed"`` charges whenever ``|E_in| > E_ch`` with the
        circuit and Re of the printed (2.4.22)/(2.4.23), which are
        dimensionally inconsistent (erratum E6): a hypothesis about what the
        thesis computed, not a physical circuit (its power balance does not
        close; see :func:`regen_suspension.circuit.as_printed_imbalance_w`).
    law : optional
        Override the law's coefficients.
    """
    if name not in _REGEN_LAWS:
        raise ParameterError(f"name = {name!r}: must be one of {tuple(_REGEN_LAWS)}")
    return Damper(name, L.KIND_CONTROLLED, law or _REGEN_LAWS[name](), policy)


def fixed_re(re_ohm: float) -> Damper:
    """Generator with a constant external resistance ``re_ohm`` (ohm).

    Below the charging threshold it is the linear damper ``c = k^2/(Rc + Re)``;
    above it the switch goes to A-B, as the thesis's rule says.
    """
    return Damper("fixed_re", L.KIND_FIXED_RE, LinearLaw(1.0), "voltage_switched", re_ohm)


def damper(name: str, policy: str = "feasible", re_ohm: float | None = None) -> Damper:
    """Any damper by its name (one of :data:`DAMPER_NAMES`)."""
    if name == "conventional":
        return conventional()
    if name in _REGEN_LAWS:
        return regenerative(name, policy)
    if name == "fixed_re":
        if re_ohm is None:
            raise ParameterError("re_ohm = None: the fixed_re damper needs an external resistance in ohm (>= 0)")
        return fixed_re(re_ohm)
    if name == "linear":
        return linear()
    raise ParameterError(f"damper = {name!r}: must be one of {DAMPER_NAMES}")


def as_damper(value, what: str = "damper") -> Damper:
    """``value`` if it is a :class:`Damper`, the damper of that name (:func:`damper`) if it is a string.

    Raises :class:`ParameterError` naming ``what``, the value and the allowed names otherwise.
    """
    if isinstance(value, Damper):
        return value
    if isinstance(value, str):
        return damper(value)
    raise ParameterError(f"{what} = {value!r}: must be a Damper or one of the names {DAMPER_NAMES} "
                         "(rs.damper(name, policy, re_ohm) for the options)")
