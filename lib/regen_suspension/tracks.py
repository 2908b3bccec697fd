"""Road inputs of a vehicle: left and right tracks and the delay to the rear axle.

The rear wheels drive the front wheels' track ``L / v`` seconds later (L the wheelbase). The left
and right tracks of a random road are two profiles with the same PSD and a coherence between them:

* ``"isotropic"``: the road surface is a homogeneous isotropic random field (Dodds and Robson,
  "The description of road surface roughness", J. Sound Vib. 31 (1973) 175-183). For a track PSD
  ``Gd(n) ~ n^-w`` the cross-spectrum of two parallel tracks a distance B apart is

      G_LR(n) / Gd(n) = 2^(1-nu) a^nu K_nu(a) / Gamma(nu),   nu = w / 2,  a = 2 pi n B,

  (from ``Gd(n) = int S(sqrt(n^2 + m^2)) dm`` with the 2D spectrum ``S(k) ~ k^-(w+1)``; for w = 2
  it is ``a K_1(a)``). For a road with a break in its PSD the 2D spectrum mixes both slopes below
  the break; :func:`isotropic_ratio_two_slope` computes that case exactly.
* ``"ammon"``: the measured parallel-track coherence in the form of Ammon and Bormann, with the
  parameters of Löhe and Zehelein for ISO 8608 classes A to E (see :func:`ammon_coherence`);
  ``"ammon:<surface>"`` takes the parameters fitted to one measured surface of
  :data:`AMMON_SURFACES` instead;
* ``"identical"``: left = right (coherence 1: no roll input);
* ``"independent"``: two unrelated profiles (coherence 0).

The ordinary coherence ``|G_LR|^2 / (G_LL G_RR)`` is the square of that ratio. A pair of measured
tracks is read by :func:`read_track_pair_csv`.
"""
from __future__ import annotations

import csv
import functools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy import special

from .parameters import ParameterError, check_positive
from .roads import (MeasuredRoad, ProfileError, RandomRoad, Road, SineRoad, _column_unit, _shared_amplitudes,
                    iso8608_class_of, libm, power)

#: (Omega_p in rad/m, p, a) of :func:`ammon_coherence` for the ISO 8608 classes, w = 2 (Löhe and
#: Zehelein 2005). Classes F to H have none: no measured coherence of such roads was published.
AMMON_CLASS_PARAMS = {"A": (8.5, 3.5, 1.0), "B": (5.3, 2.2, 1.0), "C": (3.0, 1.3, 1.0), "D": (1.6, 0.8, 1.0),
                      "E": (0.8, 0.5, 1.0)}

#: Measured surfaces with their own fit: (Omega_p rad/m, p, a, w), and the surface's Phi(Omega_0 = 1
#: rad/m) in m^3 for reference (the road's own PSD is not changed by the choice of coherence).
AMMON_SURFACES = {
    "major_road_concrete": (0.96, 0.47, 0.96, 2.0, 3.7e-6),
    "major_road_asphaltic_concrete": (0.73, 0.45, 0.6, 2.1, 2.6e-6),
    "main_road_asphaltic_concrete_on_pavement": (1.53, 0.45, 0.56, 2.3, 2.6e-6),
    "main_road_asphaltic_concrete": (3.3, 0.88, 0.97, 2.2, 5e-6),
    "track_tiled_concrete_pavement": (0.99, 0.5, 0.94, 2.0, 10e-6),
}

COHERENCE_MODELS = ("isotropic", "ammon", "identical", "independent") + tuple(f"ammon:{s}" for s in AMMON_SURFACES)


def check_coherence(model: str) -> str:
    if model not in COHERENCE_MODELS:
        raise ParameterError(f"coherence = {model!r}: not a known coherence model; must be one of {COHERENCE_MODELS}")
    return model


def ammon_coherence(n_cpm, track_m: float, omega_p_radpm: float, p: float, a: float = 1.0,
                    waviness: float = 2.0) -> np.ndarray:
    """Squared coherence of two tracks ``track_m`` apart, Ammon-Bormann form (-, 0 to 1).

        gamma^2(Omega) = [1 + (Omega B^a / Omega_p)^w]^(-p),   Omega = 2 pi n (rad/m), B in m.

    The literature names this form after Ammon and Bormann. The parameters per ISO 8608 class
    (:data:`AMMON_CLASS_PARAMS`) and per measured surface (:data:`AMMON_SURFACES`) are those of
    K. Löhe and Th. Zehelein, "Modellierung und Parametrierung stochastischer
    Fahrbahnunebenheiten mit Hub-, Wank-, Nick- und Verspannanteil" (conference paper, 2005), as
    tabulated in the documentation of Project Chrono's ``RandomSurfaceTerrain`` (R. Gericke),
    which cites that paper, V. Quarz's dissertation (2004) and Mitschke and Wallentowitz,
    *Dynamik der Kraftfahrzeuge* (Springer 2014). "Model of coherence function of road
    unevenness in parallel tracks for vehicle simulation" (3,492 road records) found the Ammon
    and Bormann model among the two best of 11 fitted to the squared coherence.

    The sources give the function as "the measured coherence" without saying whether it is the
    coherence or its square; it is taken here as the squared (ordinary) coherence
    ``|G_LR|^2 / (G_LL G_RR)``, the quantity a Welch estimate returns and the one that study fitted.
    Taking it as the unsquared ratio instead would make the tracks less alike.
    """
    b = check_positive("track_m", track_m, "distance between the left and right tracks, m")
    omega = 2.0 * math.pi * np.asarray(n_cpm, float)
    return power(1.0 + power(omega * b**a / omega_p_radpm, waviness), -p)


def ammon_params(road: RandomRoad, model: str = "ammon") -> tuple[float, float, float, float]:
    """(Omega_p, p, a, w) of :func:`ammon_coherence` for ``road`` under ``model``.

    ``"ammon"``: the set of the ISO 8608 class of the road's level ``road_factor x Gd(n0)``, with
    w = 2, the ISO slope the class sets belong to (whatever the road's own slope).
    ``"ammon:<surface>"``: that surface's set.
    """
    check_coherence(model)
    if model.startswith("ammon:"):
        op, p, a, w, _ = AMMON_SURFACES[model.split(":", 1)[1]]
        return op, p, a, w
    level = road.road_factor * road.gd_n0_m3
    c = iso8608_class_of(level)
    if c not in AMMON_CLASS_PARAMS:
        raise ParameterError(
            f"coherence = {model!r}: the road's Gd(n0) = {level:.3g} m^3 is ISO 8608 class {c}; measured "
            f"coherence parameters exist for classes {tuple(AMMON_CLASS_PARAMS)} only. Use 'isotropic' or "
            "'independent' for this road")
    return (*AMMON_CLASS_PARAMS[c], 2.0)


def isotropic_ratio(n_cpm, track_m: float, waviness) -> np.ndarray:
    """G_LR / Gd of two tracks ``track_m`` apart on an isotropic road with PSD slope ``waviness``.

    Real and between 0 and 1; 1 at n = 0 and falling with n B (see the module docstring).
    """
    b = check_positive("track_m", track_m, "distance between the left and right tracks, m")
    n = np.asarray(n_cpm, float)
    nu = 0.5 * np.broadcast_to(np.asarray(waviness, float), n.shape)
    a = 2.0 * math.pi * n * b
    out = np.ones(n.shape)
    pos = a > 0
    ap, nup = a[pos], nu[pos]
    scale = libm(lambda v: 2.0**v, 1.0 - nup) * libm(lambda u, v: u**v, ap, nup)  # 2^(1 - nu) a^nu
    out[pos] = scale * special.kv(nup, ap) / special.gamma(nup)
    return np.nan_to_num(out, nan=0.0)  # kv underflows to 0 far out: no coherence left


def _sech_power_integral(p, x):
    """int_0^u sech(t)^p dt with x = tanh(u), 0 <= x < 1: x 2F1(1/2, 1 - p/2; 3/2; x^2)."""
    return x * special.hyp2f1(0.5, 1.0 - 0.5 * p, 1.5, x * x)


def isotropic_ratio_two_slope(road: RandomRoad, n_cpm, track_m: float, nodes: int = 128) -> np.ndarray:
    """G_LR / Gd of an isotropic road whose track PSD has a break (``road.two_slope``), exact.

    With the track PSD ``g(n)`` (slope w1 below the break n_b, w2 above, continuous), the 2D
    spectrum is the inverse Abel transform ``S(k) = (1/pi) int_0^inf -g'(k cosh u) du``. Above the
    break it is the pure w2 spectrum S2 (every n >= k >= n_b); below it

        S(k) - S2(k) = (1/pi) [w1 A1 k^-(w1+1) F_(w1+1)(u_b) - w2 A2 k^-(w2+1) F_(w2+1)(u_b)],

    ``g_i = A_i n^-w_i``, ``u_b = arccosh(n_b / k)``, ``F_p(u) = int_0^u sech^p``. The
    cross-spectrum of tracks B apart is ``G_LR(n) = int S(sqrt(n^2 + m^2)) cos(2 pi m B) dm``: the
    w2 part has the closed form ``g2(n) rho_w2(n)`` (:func:`isotropic_ratio`), and the rest is a
    finite integral over ``|m| < sqrt(n_b^2 - n^2)``, taken by Gauss-Legendre in ``m = n sinh t``.
    Above the break the ratio is exactly the w2 one. Both slopes' laws are taken as unbounded (as
    :func:`isotropic_ratio` does): the band limits of the profile do not enter its coherence.
    """
    b = check_positive("track_m", track_m, "distance between the left and right tracks, m")
    if not road.two_slope:
        raise ParameterError(f"road = {road!r}: isotropic_ratio_two_slope needs a PSD with a break")
    (_, nb, l1, r1, w1), (_, _, l2, r2, w2) = road._pieces()
    a1, a2 = l1 * r1**w1, l2 * r2**w2  # g_i = A_i n^-w_i
    n = np.asarray(n_cpm, float)
    out = isotropic_ratio(n, b, w2)
    below = (n > 0) & (n < nb)
    if not below.any():
        return out
    nn = n[below][:, None]
    x, wts = np.polynomial.legendre.leggauss(nodes)
    tb = libm(math.acosh, nb / nn)
    t = 0.5 * tb * (x + 1.0)  # nodes on [0, t_b] for every n
    k = nn * libm(math.cosh, t)
    xb = np.sqrt(np.clip(1.0 - (k / nb) ** 2, 0.0, 1.0))  # tanh(u_b)
    ds = (w1 * a1 * power(k, -w1 - 1) * _sech_power_integral(w1 + 1, xb)
          - w2 * a2 * power(k, -w2 - 1) * _sech_power_integral(w2 + 1, xb)) / math.pi
    m = nn * libm(math.sinh, t)
    corr = 2.0 * np.sum(0.5 * tb * wts * ds * np.cos(2.0 * math.pi * m * b) * k, axis=1)  # dm = k dt
    g1 = a1 * power(n[below], -w1)
    g2 = a2 * power(n[below], -w2)
    out[below] = (g2 * out[below] + corr) / g1
    return out


def coherence_ratio(road: RandomRoad, n_cpm, track_m: float, model: str) -> np.ndarray:
    """G_LR / Gd under coherence ``model`` for the PSD of ``road`` (a two-slope road: its exact 2D spectrum)."""
    check_coherence(model)
    n = np.asarray(n_cpm, float)
    if model == "identical":
        return np.ones(n.shape)
    if model == "independent":
        return np.zeros(n.shape)
    if model.startswith("ammon"):
        op, p, a, w = ammon_params(road, model)
        return np.sqrt(ammon_coherence(n, track_m, op, p, a, w))  # the co-spectrum ratio: sqrt of gamma^2
    if road.two_slope:
        return isotropic_ratio_two_slope(road, n, track_m)
    return isotropic_ratio(n, track_m, road.waviness)


@dataclass(frozen=True)
class RightTrack(RandomRoad):
    """The right-hand track beside ``RandomRoad`` with the same fields (the left track).

    Component k of the right track is ``c_k e^{i s_k arccos(rho_k)}``: the left track's component
    turned by ``arccos(rho_k)`` with a random sign ``s_k``, ``rho_k`` the :func:`coherence_ratio`
    at n_k. So every bin has exactly the left track's PSD and the co-spectrum ``rho_k Gd(n_k)``;
    the quadrature spectrum ``s_k sqrt(1 - rho_k^2) Gd(n_k)`` averages to zero over neighbouring
    bins, which gives the coherence ``rho^2`` that an estimate over a band sees.
    """

    track_m: float = 1.5
    coherence: str = "isotropic"

    def __post_init__(self):
        super().__post_init__()
        check_positive("track_m", self.track_m, "distance between the left and right tracks, m")
        check_coherence(self.coherence)

    def _unshifted_coefficients(self):
        left = RandomRoad._unshifted_coefficients(self)
        turn = _shared_turns(self._seedless())
        rng = np.random.default_rng([int(self.seed), 1])  # a stream independent of the left track's
        sign = np.where(rng.random(left.size) < 0.5, -1.0, 1.0)
        return left * np.exp(1j * sign * turn)

    def _turns(self):
        """``arccos(rho_k)`` of every component (the same for every seed and shift)."""
        n = np.arange(_shared_amplitudes(self._seedless()).size) / self.length_m
        rho = coherence_ratio(self, n, self.track_m, self.coherence)
        turn = libm(math.acos, np.clip(rho, -1.0, 1.0))
        turn.flags.writeable = False
        return turn

    @classmethod
    def beside(cls, left: RandomRoad, track_m: float, coherence: str = "isotropic") -> "RightTrack":
        fields = {k: getattr(left, k) for k in RandomRoad.__dataclass_fields__}
        fields["label"] = left.label
        return cls(**fields, track_m=track_m, coherence=coherence)


@functools.lru_cache(maxsize=64)
def _shared_turns(psd_right: RightTrack):
    # shared by every seed and shift of a right track: its coherence ratio, for a two-slope road an integral per
    # component (0.3 s), was found again for each right wheel of each case (10 full-car cases: 1.9 of their 2.2 s)
    return psd_right._turns()


@dataclass(frozen=True)
class TrackPair:
    """Left and right tracks of a road, with how the vehicle's wheels are placed on them.

    ``left``/``right`` are roads of one kind: random (``right`` built by :meth:`random`), measured
    (:func:`read_track_pair_csv`) or a sine (``right_phase_rad`` behind the left).
    """

    left: Road
    right: Road
    coherence: str = "measured"
    right_phase_rad: float = 0.0
    label: str = field(default="")

    @classmethod
    def random(cls, road: RandomRoad, track_m: float, coherence: str = "isotropic") -> "TrackPair":
        """The tracks of a random road ``track_m`` apart under a coherence model (:data:`COHERENCE_MODELS`)."""
        if not isinstance(road, RandomRoad):
            raise ParameterError(f"road = {road!r}: a coherence model needs a random road (RandomRoad)")
        check_coherence(coherence)
        if coherence != "identical" and not road.POWER_LAW:
            raise ParameterError(f"road = {road.label!r} ({type(road).__name__}): a right track is built for a power-law "
                                 "PSD (RandomRoad, one or two slopes); this road takes coherence = 'identical'")
        right = road if coherence == "identical" else RightTrack.beside(road, track_m, coherence)
        return cls(road, right, coherence, label=road.label)

    @classmethod
    def sine(cls, road: SineRoad, right_phase_rad: float = 0.0) -> "TrackPair":
        """The same sine on both tracks, the right one ``right_phase_rad`` behind (pi: anti-phase)."""
        return cls(road, road, "sine", float(right_phase_rad), label=road.name)

    @property
    def name(self) -> str:
        return self.label or self.left.name

    def describe(self) -> dict:
        d = dict(self.left.describe())
        d["coherence"] = self.coherence
        if isinstance(self.left, SineRoad):
            d["right_phase_rad"] = self.right_phase_rad
        return d


def wheel_roads(pair: TrackPair, sides, delays_m):
    """The road each wheel drives: its side's track read ``delay_m`` behind (measured, random) .

    ``sides``: +1 left, -1 right (0: the half car's one side, the left track). For a sine the
    delay is applied by the kernel (a time shift); this returns the tracks unchanged.
    """
    out = []
    for side, d in zip(sides, delays_m):
        track = pair.right if side < 0 else pair.left
        if isinstance(track, RandomRoad) and d > 0.0:
            track = replace(track, shift_m=float(d))
        elif isinstance(track, MeasuredRoad):
            track = _measured_from(track, max(delays_m) - d)
        out.append(track)
    return out


def _measured_from(road: MeasuredRoad, start_m: float) -> MeasuredRoad:
    """The profile read from ``start_m`` past its start (the wheels ahead start further along it)."""
    if start_m == 0.0:
        return road
    x = road.distance_m
    grid = x[x <= x[-1] - start_m + 1e-12]
    return MeasuredRoad(grid, np.interp(grid + start_m, x, road.elevation_m), road.label)


def read_track_pair_csv(path, label: str | None = None, detrend: bool = True) -> TrackPair:
    """Read a measured pair of tracks: CSV with distance, left and right elevation (units in the header).

    E.g. ``distance_m,left_mm,right_mm``. Both tracks share the distance column; a file whose two
    tracks have different lengths (a blank cell in one column) is refused.

    Raises
    ------
    ProfileError
        With the file, the row and what is wrong.
    """
    p = Path(path)
    if not p.is_file():
        raise ProfileError(f"{p}: no such file")
    with open(p, newline="") as fh:
        rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    if len(rows) < 9:
        raise ProfileError(f"{p}: needs a header row and at least 8 data rows, found {len(rows)} rows")
    header = rows[0]
    if len(header) != 3:
        raise ProfileError(f"{p}: header must have 3 columns (distance, left, right), found {len(header)}: {header}")
    sx = _column_unit(header[0], "distance", p)
    sl = _column_unit(header[1], "left", p)
    sr = _column_unit(header[2], "right", p)
    cols = [[], [], []]
    for lineno, r in enumerate(rows[1:], start=2):
        vals = [c.strip() for c in r] + [""] * (3 - len(r))
        for q in range(3):
            if vals[q] == "":
                continue
            try:
                cols[q].append(float(vals[q]))
            except ValueError:
                raise ProfileError(f"{p}, row {lineno}: not a number: {r}") from None
    if not (len(cols[0]) == len(cols[1]) == len(cols[2])):
        raise ProfileError(f"{p}: the tracks have different lengths: {len(cols[0])} distances, {len(cols[1])} left "
                           f"and {len(cols[2])} right elevations; both tracks need a value at every distance")
    x = np.array(cols[0]) * sx
    if np.any(np.diff(x) <= 0):
        raise ProfileError(f"{p}: distance must increase strictly")
    tracks = []
    for q, s in ((1, sl), (2, sr)):
        h = np.array(cols[q]) * s
        if detrend:
            h = h - np.polyval(np.polyfit(x - x[0], h, 1), x - x[0])
        tracks.append(MeasuredRoad(x, h, f"{label or p.stem} ({'left' if q == 1 else 'right'})"))
    return TrackPair(tracks[0], tracks[1], "measured", label=label or p.stem)
