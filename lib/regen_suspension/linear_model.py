"""The linear model of every vehicle: a linear damper rate at each wheel, the tyre always on the road.

One state space for the quarter car (:class:`~regen_suspension.parameters.VehicleParams`: one body
coordinate over one wheel) and the half and full cars
(:class:`~regen_suspension.vehicles.VehicleModel`): the state is the kernel's without the coil
currents, ``[q_0, q_0', .., q_{nb-1}, q_{nb-1}', xu_0, vu_0, ...]`` (for the quarter car
``[xs, vs, xu, vu]``), and the inputs are the road displacement and rate under each wheel (down +).
Per wheel j, with ``f_j = ks_j (g_j q - xu_j) + c_j (g_j q' - vu_j)`` the suspension force on the
body (thesis (2.3.1)/(2.3.2) linearised, no lift-off)::

    M_k q_k''   = -sum_j g_jk f_j
    Mu_j xu_j'' = f_j - kt_j (xu_j - xo_j) - ct_j (vu_j - vo_j)

It gives the step rule its fastest rate (:func:`fastest_rate`), the analytic references of the
tests (:func:`frequency_response`, :func:`transmissibility`) and the modes of
:func:`regen_suspension.vehicles.modes`.
"""
from __future__ import annotations

import functools
import math

import numpy as np
import pandas as pd

from .parameters import ParameterError, VehicleParams, check_positive


def parts(model):
    """``(geometry (n_wheels, n_body), body masses and inertias (n_body,), corners)`` of any model."""
    if isinstance(model, VehicleParams):  # the quarter car: one body coordinate over one wheel
        return np.ones((1, 1)), np.array([model.ms_kg]), (model,)
    return model.geometry()[:, : model.n_body], model.inertias(), model.corners()


def state_matrices(model, c_ns_per_m):
    """State-space ``(A, Bd, Bv)`` with damper rate ``c`` (N s/m; one for all wheels, or one per wheel).

    ``Bd`` and ``Bv`` take the road displacement and rate under each wheel (see the module docstring).
    """
    geo, m_body, corners = parts(model)
    nw, nb = geo.shape
    c = np.broadcast_to(np.asarray(c_ns_per_m, float), (nw,))
    ks = np.array([v.ks_n_per_m for v in corners])
    kt = np.array([v.kt_n_per_m for v in corners])
    ct = np.array([v.ct_ns_per_m for v in corners])
    mu = np.array([v.mu_kg for v in corners])
    n = 2 * nb + 2 * nw
    a = np.zeros((n, n))
    bd = np.zeros((n, nw))
    bv = np.zeros((n, nw))
    for k in range(nb):
        a[2 * k, 2 * k + 1] = 1.0
    for j in range(nw):
        o = 2 * nb + 2 * j
        a[o, o + 1] = 1.0
        for k in range(nb):
            for l in range(nb):
                a[2 * k + 1, 2 * l] -= geo[j, k] * ks[j] * geo[j, l] / m_body[k]
                a[2 * k + 1, 2 * l + 1] -= geo[j, k] * c[j] * geo[j, l] / m_body[k]
            a[2 * k + 1, o] += geo[j, k] * ks[j] / m_body[k]
            a[2 * k + 1, o + 1] += geo[j, k] * c[j] / m_body[k]
            a[o + 1, 2 * k] += ks[j] * geo[j, k] / mu[j]
            a[o + 1, 2 * k + 1] += c[j] * geo[j, k] / mu[j]
        a[o + 1, o] -= (ks[j] + kt[j]) / mu[j]
        a[o + 1, o + 1] -= (c[j] + ct[j]) / mu[j]
        bd[o + 1, j] = kt[j] / mu[j]
        bv[o + 1, j] = ct[j] / mu[j]
    return a, bd, bv


def fastest_rate(model, c_max_ns_per_m: float, electrical_rate: float = 0.0) -> float:
    """Largest |eigenvalue| (1/s) of the model linearised with damper slope ``c_max`` at every wheel."""
    try:
        lam = _fastest_mechanical(model, float(c_max_ns_per_m))
    except TypeError:  # a model that cannot be a key (not one of the package's frozen dataclasses)
        lam = _fastest_mechanical.__wrapped__(model, float(c_max_ns_per_m))
    return max(lam, electrical_rate)


@functools.lru_cache(maxsize=256)
def _fastest_mechanical(model, c_max_ns_per_m: float) -> float:
    """:func:`fastest_rate` of the mechanics alone, kept per (model, slope): the models are frozen dataclasses, equal
    exactly where every field is, and a sweep's points share a few (a 64-point grid built this 64 times, 0.1 ms each)."""
    a, _, _ = state_matrices(model, c_max_ns_per_m)
    return float(np.max(np.abs(np.linalg.eigvals(a))))


def wheel_delays_s(model, speed_mps: float) -> np.ndarray:
    """Input delay of each wheel behind the front axle, s: 0 at the front, wheelbase / speed at the rear."""
    v = check_positive("speed_kmh", speed_mps * 3.6, "vehicle speed, km/h") / 3.6
    if isinstance(model, VehicleParams):
        return np.zeros(1)
    return np.where(model.positions()[:, 0] < 0.0, model.wheelbase_m / v, 0.0)


def frequency_response(model, c_ns_per_m, freq_hz, speed_kmh: float | None = None, left_right: str = "in_phase"):
    """Steady-state complex response to a unit sine under the front wheels, delayed to the rear.

    ``left_right``: ``"in_phase"`` (both tracks equal) or ``"anti_phase"`` (right = -left, full
    car). ``speed_kmh`` sets the rear wheels' delay (the wheelbase filter ``exp(-i omega L / v)`` on
    their inputs); the quarter car has none and needs no speed. Returns ``(freq_hz, X)`` with
    ``X[f, state]`` the complex amplitude of every state of :func:`state_matrices` per metre of road
    displacement (down +).
    """
    if left_right not in ("in_phase", "anti_phase"):
        raise ParameterError(f"left_right = {left_right!r}: must be 'in_phase' or 'anti_phase'")
    a, bd, bv = state_matrices(model, c_ns_per_m)
    nw = bd.shape[1]
    if nw > 1 and speed_kmh is None:
        raise ParameterError("speed_kmh = None: a half or full car needs a speed in km/h (> 0): it sets the rear "
                             "wheels' delay")
    tau = np.zeros(nw) if speed_kmh is None else wheel_delays_s(model, speed_kmh / 3.6)
    side = np.ones(nw)
    if left_right == "anti_phase" and getattr(model, "kind", "quarter") == "full":
        side = np.where(model.positions()[:, 1] > 0.0, 1.0, -1.0)
    f = np.atleast_1d(np.asarray(freq_hz, float))
    out = np.empty((f.size, a.shape[0]), complex)
    eye = np.eye(a.shape[0])
    for q, fk in enumerate(f):
        s = 2j * math.pi * fk
        u = side * np.exp(-s * tau)
        out[q] = np.linalg.solve(s * eye - a, bd @ u + bv @ (s * u))
    return f, out


def transmissibility(vehicle: VehicleParams, c_ns_per_m: float, freq_hz) -> pd.DataFrame:
    """Analytic transmissibilities of the linear quarter car (:func:`frequency_response` of its one wheel).

    Returns a DataFrame indexed by ``freq_hz`` with columns ``acc`` (|xs''|/|xo''| = |Xs/Xo|),
    ``disp`` (|Xs/Xo|), ``rel`` (|Z/Xo|) and ``tyre`` (|Ft_dyn| / (Kt |Xo|)).
    """
    f, x = frequency_response(vehicle, c_ns_per_m, freq_hz)
    s = 2j * math.pi * f
    ft = vehicle.kt_n_per_m * (x[:, 2] - 1.0) + vehicle.ct_ns_per_m * (x[:, 3] - s)
    return pd.DataFrame({"acc": np.abs(x[:, 0]), "disp": np.abs(x[:, 0]), "rel": np.abs(x[:, 0] - x[:, 2]),
                         "tyre": np.abs(ft) / vehicle.kt_n_per_m}, index=pd.Index(f, name="freq_hz"))
