"""Road inputs: sine, random roads from a spatial PSD, measured profiles.

Roads are described as *elevation* h, positive upward, the way profiles are
measured. The model's road displacement is positive downward, so the
conversion ``xo = -h`` is made once, here, in :meth:`Road.sample`.

Random roads follow thesis section 2.5 and ISO 8608: a one-sided spatial
displacement PSD ``Gd(n) = Gd(n0) (n/n0)^-w`` with n0 = 0.1 cycles/m, over a
band of spatial frequencies; optionally with a second slope ``w2`` above a
break frequency ``n_b`` (the two-slope form of the ISO 8608 draft and of
Dodds and Robson, "The description of road surface roughness", J. Sound Vib.
31 (1973) 175-183, who fitted w1 about 2 and w2 about 1.5 to measured roads). A profile is a finite Fourier series over the
road length (random phases, amplitudes sqrt(2 Gd(n_k) dn)), so

* its variance equals the integral of Gd over the band, to round-off;
* the same seed gives the same road, and the road can be sampled exactly on
  any uniform grid, so every speed drives the *same* road (x = v t).

The thesis's city road (Cote-des-Neiges, Figure 2.10) is measured data that is
not available. :func:`city_road` is a **calibrated stand-in** from the same PSD
family, fitted in :mod:`regen_suspension.calibration`; :func:`offroad_road` is
that stand-in with the PSD multiplied by 1.5, as the thesis builds its off-road.
Two stand-ins are kept, by name (:data:`STAND_INS`): ``"two_slope"`` (the
default, fitted to four circuit-independent numbers of the thesis) and
``"single_slope"`` (the earlier fit to two).
"""
from __future__ import annotations

import csv
import functools
import hashlib
import json
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numba
import numpy as np
from scipy import fft as sfft

from .parameters import ParameterError, check_positive
from .paths import data_dir


N0_CYCLES_PER_M = 0.1  # ISO 8608 reference spatial frequency

#: ISO 8608 road classes: geometric mean Gd(n0) of each class, m^3 (w = 2)
ISO8608_GD_N0_M3 = {
    "A": 16e-6,
    "B": 64e-6,
    "C": 256e-6,
    "D": 1024e-6,
    "E": 4096e-6,
    "F": 16384e-6,
    "G": 65536e-6,
    "H": 262144e-6,
}


def kmh_to_mps(speed_kmh: float) -> float:
    """Convert km/h to m/s, rejecting speeds <= 0."""
    return check_positive("speed_kmh", speed_kmh, "vehicle speed, km/h") / 3.6


class Road:
    """A road input. Subclasses implement :meth:`sample`."""

    name = "road"

    def sample(self, speed_mps: float, dt_s: float, n_steps: int):
        """Road displacement ``xo`` (m, down) and rate ``vo`` (m/s) on the half-step grid.

        Returns two arrays of length ``2 n_steps + 1`` at ``t = j dt/2``.
        """
        raise NotImplementedError

    def max_input_frequency_hz(self, speed_mps: float) -> float:
        """Highest temporal frequency in the input at this speed, Hz."""
        raise NotImplementedError

    def adjust_dt(self, speed_mps: float, dt_s: float) -> float:
        """Largest step <= dt_s that the road can be sampled on exactly."""
        return dt_s

    def describe(self) -> dict:
        """Flat dict of the road's settings."""
        return {"road": self.name}


@numba.njit(cache=True)
def _sin_cos_grid(h, n):
    """sin(j h) and cos(j h), j < n, by rotation, re-anchored every 256 samples (error ~1e-15)."""
    s = np.empty(n)
    c = np.empty(n)
    ch, sh = math.cos(h), math.sin(h)
    for j in range(n):
        if j % 256 == 0:
            s[j] = math.sin(j * h)
            c[j] = math.cos(j * h)
        else:
            s[j] = s[j - 1] * ch + c[j - 1] * sh
            c[j] = c[j - 1] * ch - s[j - 1] * sh
    return s, c


@dataclass(frozen=True)
class SineRoad(Road):
    """``h(t) = amplitude sin(2 pi f t)`` (a time-domain input, speed unused)."""

    amplitude_m: float = 0.01
    frequency_hz: float = 1.0
    name = "sine"

    def __post_init__(self):
        object.__setattr__(self, "amplitude_m", check_positive("amplitude_m", self.amplitude_m, "sine amplitude, m"))
        object.__setattr__(self, "frequency_hz", check_positive("frequency_hz", self.frequency_hz, "sine frequency, Hz"))

    def elevation(self, t):
        return self.amplitude_m * np.sin(2 * math.pi * self.frequency_hz * np.asarray(t, float))

    def sample(self, speed_mps, dt_s, n_steps):
        w = 2 * math.pi * self.frequency_hz
        s, c = _sin_cos_grid(w * 0.5 * dt_s, 2 * n_steps + 1)
        return -self.amplitude_m * s, -self.amplitude_m * w * c

    def functions(self):
        """``(xo(t), vo(t))`` as scalar callables, for solve_ivp."""
        a, w = self.amplitude_m, 2 * math.pi * self.frequency_hz
        return (lambda t: -a * math.sin(w * t)), (lambda t: -a * w * math.cos(w * t))

    def max_input_frequency_hz(self, speed_mps):
        return self.frequency_hz

    def describe(self):
        return {"road": self.name, "amplitude_m": self.amplitude_m, "frequency_hz": self.frequency_hz}


def libm(fn, *xs) -> np.ndarray:
    """``fn``, a function of Python floats (``math.log``, ``lambda v: v**e``), of every element of ``xs``.

    With several arrays, ``fn`` takes one element of each, broadcast as numpy broadcasts them.

    That is the C library's result. numpy's float64 ``power``, ``log`` and ``exp`` are SIMD code that
    numpy chooses by the CPU: on a machine with AVX-512 they differ from the C library in the last
    bit, on one without it they are the C library's (measured on this project's machines). A road
    built from them would differ by a bit between the two, and a bit of the road moves the metrics
    that hang on where a mode switch falls by up to 1e-4 of themselves (the step-rule study's rows,
    ``tests/test_step_rule.py``). The roads' band powers go through here instead; for the 10^4 bins of
    a road it costs milliseconds.
    """
    arrays = np.broadcast_arrays(*(np.asarray(x, float) for x in xs))
    shape = arrays[0].shape
    return np.fromiter(map(fn, *(a.ravel().tolist() for a in arrays)), float, math.prod(shape)).reshape(shape)


def power(x, e: float) -> np.ndarray:
    """``x ** e`` for an array ``x`` and a number ``e``, the same on every machine.

    numpy computes ``x ** e`` exactly for e = 2, 1, 0.5 and -1 (a square, a copy, a square root, a
    reciprocal: IEEE operations, the same everywhere) and with its SIMD ``power`` otherwise; here the
    others are the C library's (:func:`libm`).
    """
    e = float(e)
    a = np.asarray(x, float)
    exact = {2.0: lambda: a * a, 1.0: lambda: a.copy(), 0.5: lambda: np.sqrt(a), -1.0: lambda: 1.0 / a}
    return exact[e]() if e in exact else libm(lambda v: v**e, a)


def geomspace(start: float, stop: float, num: int) -> np.ndarray:
    """``np.geomspace(start, stop, num)`` for positive ends, its steps the C library's (:func:`libm`)."""
    y = np.linspace(math.log10(start), math.log10(stop), num)
    out = libm(lambda v: 10.0**v, y)  # numpy's: 10 ** linspace of the log10s
    out[0], out[-1] = start, stop
    return out


@dataclass(frozen=True)
class RandomRoad(Road):
    """Random road from the PSD ``Gd(n) = road_factor Gd(n0) (n/n0)^-w``, optionally with a break.

    With ``break_cpm`` and ``waviness_high`` set, the PSD above the break is
    ``Gd(n_b) (n/n_b)^-w2``: continuous at n_b, slope w below and w2 above.

    Parameters
    ----------
    gd_n0_m3 : float
        Gd(n0) at n0 = 0.1 cycles/m, m^3.
    waviness : float
        Exponent w (ISO 8608: 2).
    road_factor : float
        Multiplies the PSD (the thesis's off-road is the city road x 1.5).
    length_m : float
        Length of the profile (and its Fourier period), m.
    seed : int
        Seed of the random phases.
    n_min_cpm, n_max_cpm : float
        Band of spatial frequencies, cycles/m.
    label : str
        Name shown in results.
    break_cpm : float, optional
        Break frequency n_b, cycles/m (inside the band); None: one slope.
    waviness_high : float, optional
        Exponent w2 above the break (required with ``break_cpm``).
    """

    gd_n0_m3: float = 64e-6
    waviness: float = 2.0
    road_factor: float = 1.0
    length_m: float = 1000.0
    seed: int = 1
    n_min_cpm: float = 0.01
    n_max_cpm: float = 10.0
    label: str = "random"
    stand_in: bool = field(default=False, compare=True)
    break_cpm: float | None = None
    waviness_high: float | None = None
    #: the profile read ``shift_m`` behind: h(x - shift_m) (a rear wheel's track); m
    shift_m: float = 0.0
    #: the profile is a Gaussian series of this power-law PSD and nothing else (a right track can be built)
    POWER_LAW = True

    def __post_init__(self):
        check_positive("gd_n0_m3", self.gd_n0_m3, "PSD level Gd(n0), m^3")
        check_positive("waviness", self.waviness, "PSD exponent w, -")
        check_positive("road_factor", self.road_factor, "PSD multiplier, -")
        check_positive("length_m", self.length_m, "road length, m")
        check_positive("n_min_cpm", self.n_min_cpm, "lowest spatial frequency, cycles/m")
        check_positive("n_max_cpm", self.n_max_cpm, "highest spatial frequency, cycles/m")
        if self.n_max_cpm <= self.n_min_cpm:
            raise ParameterError(f"n_max_cpm = {self.n_max_cpm:g}: must exceed n_min_cpm = {self.n_min_cpm:g}")
        if self.n_min_cpm * self.length_m < 1.0:
            raise ParameterError(
                f"length_m = {self.length_m:g}: must be >= 1/n_min_cpm = {1 / self.n_min_cpm:g} m "
                "so the longest wavelength fits on the road")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ParameterError(f"seed = {self.seed!r}: must be an integer >= 0")
        if (self.break_cpm is None) != (self.waviness_high is None):
            raise ParameterError(f"break_cpm = {self.break_cpm!r}, waviness_high = {self.waviness_high!r}: "
                                 "give both (a two-slope PSD) or neither (one slope)")
        if self.break_cpm is not None:
            check_positive("waviness_high", self.waviness_high, "PSD exponent above the break w2, -")
            nb = check_positive("break_cpm", self.break_cpm, "break frequency n_b, cycles/m")
            if not self.n_min_cpm < nb < self.n_max_cpm:
                raise ParameterError(f"break_cpm = {nb:g}: must lie inside the band "
                                     f"({self.n_min_cpm:g}, {self.n_max_cpm:g}) cycles/m")

    @property
    def name(self):
        return self.label

    @property
    def two_slope(self) -> bool:
        """True when the PSD has a break (``break_cpm`` and ``waviness_high`` set)."""
        return self.break_cpm is not None

    def _pieces(self):
        """``(lo, hi, level, n_ref, w)`` of each power-law piece: Gd = level (n/n_ref)^-w on [lo, hi]."""
        a, w, n0 = self.road_factor * self.gd_n0_m3, self.waviness, N0_CYCLES_PER_M
        if not self.two_slope:
            return ((self.n_min_cpm, self.n_max_cpm, a, n0, w),)
        nb = self.break_cpm
        return ((self.n_min_cpm, nb, a, n0, w), (nb, self.n_max_cpm, a * (nb / n0) ** (-w), nb, self.waviness_high))

    def psd(self, n_cpm):
        """One-sided displacement PSD Gd(n), m^3, zero outside the band."""
        n = np.asarray(n_cpm, float)
        safe = np.where(n > 0, n, np.nan)
        g = np.zeros(np.shape(n))
        for lo, hi, level, nr, w in self._pieces():
            g = np.where((n >= lo) & (n <= hi), level * power(safe / nr, -w), g)
        return g

    def variance_m2(self) -> float:
        """Integral of Gd over the band (analytic), m^2."""
        return float(self.band_integral(self.n_min_cpm, self.n_max_cpm))

    def band_integral(self, lo_cpm, hi_cpm):
        """Integral of Gd from lo to hi (arrays, cycles/m), clipped to the band, m^2.

        The logarithms and powers are the C library's (:func:`libm`): the road's coefficients are these
        integrals, so a road is the same to the last bit on every machine.
        """
        total = 0.0
        for a_lo, a_hi, level, nr, w in self._pieces():
            lo = np.clip(np.asarray(lo_cpm, float), a_lo, a_hi)
            hi = np.clip(np.asarray(hi_cpm, float), a_lo, a_hi)
            if abs(w - 1.0) < 1e-12:
                total = total + level * nr * libm(math.log, hi / lo)
            else:
                total = total + level * nr**w * (power(hi, 1 - w) - power(lo, 1 - w)) / (1 - w)
        return total

    @functools.cached_property
    def _coefficients(self):
        """One-sided complex Fourier coefficients c_k of h(x) = sum Re(c_k e^{2 pi i n_k x}).

        Component k carries the PSD integrated over its own bin
        [n_k - dn/2, n_k + dn/2] (clipped to the band), so the variance
        sum |c_k|^2 / 2 equals the integral of Gd over the band exactly. With ``shift_m`` the
        series is delayed exactly: c_k e^{-2 pi i n_k shift_m}.
        """
        c = self._unshifted_coefficients()
        if self.shift_m == 0.0:
            return c
        n = np.arange(c.size) / self.length_m
        return c * np.exp(-2j * math.pi * n * self.shift_m)

    def _series_band_integral(self, lo_cpm, hi_cpm):
        """The PSD the Fourier series carries, integrated: all of it here (a bumpy road keeps part for its bumps)."""
        return self.band_integral(lo_cpm, hi_cpm)

    def _seedless(self) -> "RandomRoad":
        """This road's PSD alone: seed, shift, label and stand-in mark cleared (a cache key shared by an ensemble)."""
        return self.with_(seed=0, label="", shift_m=0.0, stand_in=False)

    def _unshifted_coefficients(self):
        amp = _shared_amplitudes(self._seedless())
        rng = np.random.default_rng(self.seed)
        phase = rng.uniform(0.0, 2 * math.pi, size=amp.size)
        return amp * np.exp(1j * phase)

    def _amplitudes(self):
        """|c_k|: the square root of twice the PSD in each component's bin (the same for every seed and shift)."""
        dn = 1.0 / self.length_m
        k_max = int(math.floor(self.n_max_cpm * self.length_m + 0.5))
        k = np.arange(k_max + 1)
        n = k * dn
        power = np.where(k > 0, self._series_band_integral(n - 0.5 * dn, n + 0.5 * dn), 0.0)
        amp = np.sqrt(2.0 * power)
        amp.flags.writeable = False
        return amp

    def profile(self, n_points: int):
        """Elevation h (m, up) and slope dh/dx at x = j L / n_points, j < n_points.

        The arrays are shared by later calls with the same arguments: do not modify them.
        """
        return _profile(self, int(n_points))

    def _profile(self, n_points: int):
        c = self._coefficients
        m = int(n_points)
        if m < 2 * (c.size - 1) + 1:
            raise ParameterError(f"n_points = {m}: must be > {2 * (c.size - 1)} to resolve n_max_cpm")
        spec = np.zeros(m // 2 + 1, complex)
        spec[: c.size] = c
        n = np.arange(spec.size) / self.length_m
        h = sfft.irfft(spec, n=m) * (m / 2.0)
        dh = sfft.irfft(spec * (2j * math.pi * n), n=m) * (m / 2.0)
        h.flags.writeable = False
        dh.flags.writeable = False
        return h, dh

    def elevation(self, x_m):
        """Elevation at arbitrary positions, m (direct sum; for checks, not speed)."""
        x = np.asarray(x_m, float)
        c = self._coefficients
        n = np.arange(c.size) / self.length_m
        return np.real(np.exp(2j * math.pi * np.multiply.outer(x, n)) @ c)

    def _points_for(self, speed_mps, dt_s):
        # a length the FFT handles fast; the step is rounded down to match
        return sfft.next_fast_len(max(int(math.ceil(2.0 * self.length_m / (speed_mps * dt_s) - 1e-9)), 1), real=True)

    def adjust_dt(self, speed_mps, dt_s):
        m = self._points_for(speed_mps, dt_s)
        return 2.0 * self.length_m / (m * speed_mps)

    def sample(self, speed_mps, dt_s, n_steps):
        return _sample(self, float(speed_mps), float(dt_s), int(n_steps))

    def _sample(self, speed_mps, dt_s, n_steps):
        m = self._points_for(speed_mps, dt_s)
        if abs(2.0 * self.length_m / (m * speed_mps) - dt_s) > 1e-12 * dt_s:
            raise ParameterError(f"dt_s = {dt_s:g}: not on the road grid; use road.adjust_dt()")
        if 2 * n_steps + 1 > m + 1:
            raise ParameterError(
                f"duration {n_steps * dt_s:g} s at {speed_mps * 3.6:g} km/h covers {n_steps * dt_s * speed_mps:g} m: "
                f"more than the road length_m = {self.length_m:g}")
        h, dh = self.profile(m)
        h = np.append(h, h[0])  # the series is periodic in L
        dh = np.append(dh, dh[0])
        j = slice(0, 2 * n_steps + 1)
        xo, vo = -h[j], -speed_mps * dh[j]
        xo.flags.writeable = False
        vo.flags.writeable = False
        return xo, vo

    def functions(self, speed_mps, dt_s):
        """``(xo(t), vo(t))`` callables by linear interpolation of a fine sampling (for solve_ivp)."""
        m = self._points_for(speed_mps, dt_s)
        h, dh = self.profile(m)
        t = np.arange(m) * self.length_m / m / speed_mps
        return (lambda tt: -float(np.interp(tt, t, h))), (lambda tt: -speed_mps * float(np.interp(tt, t, dh)))

    def max_input_frequency_hz(self, speed_mps):
        return self.n_max_cpm * speed_mps

    def band_hz(self, speed_kmh: float) -> tuple[float, float]:
        """Temporal band (Hz) of the road input at ``speed_kmh``: n_min v to n_max v."""
        v = kmh_to_mps(speed_kmh)
        return self.n_min_cpm * v, self.n_max_cpm * v

    def describe(self):
        return {"road": self.label, "gd_n0_m3": self.gd_n0_m3, "waviness": self.waviness,
                "break_cpm": math.nan if self.break_cpm is None else self.break_cpm,
                "waviness_high": math.nan if self.waviness_high is None else self.waviness_high,
                "road_factor": self.road_factor, "length_m": self.length_m, "seed": self.seed,
                "n_min_cpm": self.n_min_cpm, "n_max_cpm": self.n_max_cpm, "stand_in": self.stand_in}

    def scaled(self, factor: float) -> "RandomRoad":
        """Copy with the PSD multiplied by ``factor`` (> 0); the name says so when factor != 1.

        ``city_road().scaled(2)`` is named ``"city (two-slope stand-in) x2"``, so every table and
        figure label carries the roughness actually in use.
        """
        f = check_positive("road_factor", factor, "PSD multiplier, -")
        if f == 1.0:
            return self
        return self.with_(road_factor=self.road_factor * f, label=f"{self.label} x{f:g}")

    def with_(self, **changes) -> "RandomRoad":
        """Copy with changed fields (e.g. ``road.with_(road_factor=2)``)."""
        return replace(self, **changes)


@functools.lru_cache(maxsize=64)
def _shared_amplitudes(psd_road: RandomRoad):
    # shared by the seeds of an ensemble: the bins' PSD integrals are the C library's powers element by element
    # (:func:`power`), about 0.1 s a road that every new seed paid again (5.3 million calls in a cold chapter 4)
    return psd_road._amplitudes()


@functools.lru_cache(maxsize=4)
def _profile(road: RandomRoad, n_points: int):
    return road._profile(n_points)


@functools.lru_cache(maxsize=4)
def _sample(road: RandomRoad, speed_mps: float, dt_s: float, n_steps: int):
    # shared by the dampers of a sweep that drive the same road at the same speed
    return road._sample(speed_mps, dt_s, n_steps)


def iso8608_road(road_class: str, **kw) -> RandomRoad:
    """Random road at the mid-class Gd(n0) of ISO 8608 class A..H (w = 2)."""
    c = str(road_class).upper()
    if c not in ISO8608_GD_N0_M3:
        raise ParameterError(f"road_class = {road_class!r}: must be one of {tuple(ISO8608_GD_N0_M3)}")
    kw.setdefault("label", f"ISO 8608 class {c}")
    return RandomRoad(gd_n0_m3=ISO8608_GD_N0_M3[c], waviness=2.0, **kw)


def iso8608_class_of(gd_n0_m3: float) -> str:
    """ISO 8608 class whose band (factor 2 either side of the mid value) holds Gd(n0)."""
    g = check_positive("gd_n0_m3", gd_n0_m3, "PSD level Gd(n0), m^3")
    for c, mid in ISO8608_GD_N0_M3.items():
        if g < 2.0 * mid:
            return c
    return "H"


# -------------------------------------------------------------- city stand-in

#: octave-like bands of the band-level road, cycles/m
BAND_EDGES_CPM = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0)


@dataclass(frozen=True)
class BandLevelRoad(RandomRoad):
    """A road whose PSD is the single-power-law PSD multiplied by ``levels[b]`` in band b of ``edges``.

    With one free level per band it can take almost any shape: the calibration's feasibility check
    (can *any* PSD meet the four numbers? :func:`regen_suspension.calibration.band_feasibility`)
    fits one, and ``city_road(stand_in="band_level")`` is that fit, a second road that meets the
    calibration with a shape unlike the two-slope stand-in's.
    """

    POWER_LAW = False
    edges: tuple = BAND_EDGES_CPM
    levels: tuple = (1.0,) * (len(BAND_EDGES_CPM) - 1)

    def psd(self, n_cpm):
        n = np.asarray(n_cpm, float)
        m = np.zeros(np.shape(n))
        for b, lv in enumerate(self.levels):
            m = np.where((n >= self.edges[b]) & (n < self.edges[b + 1]), lv, m)
        return super().psd(n) * m

    def band_integral(self, lo_cpm, hi_cpm):
        lo, hi = np.asarray(lo_cpm, float), np.asarray(hi_cpm, float)
        total = 0.0
        for b, lv in enumerate(self.levels):
            a, c = self.edges[b], self.edges[b + 1]
            total = total + lv * super().band_integral(np.clip(lo, a, c), np.clip(hi, a, c))
        return total


#: the bumps of :class:`BumpyRoad` by default: density (per km), share of the PSD where the bumps come
#: closest to it, and the range of bump lengths (m). Speed humps and cushions are 2-4 m long, patches and
#: potholes 0.3-1.5 m; 0.5-3 m spans both. 5 per km, one every 200 m on average, is the geometric middle of
#: the 2-10 per km notebook 04 sweeps (a city street's manhole covers, patches and potholes).
BUMPS = {"per_km": 5.0, "share": 0.8, "length_m": (0.5, 3.0)}
_BUMP_LENGTH_NODES = 256  # Gauss-Legendre nodes of the mean over bump lengths (|F|^2 oscillates ~30 times at 10 cpm)


def bump_spectrum(n_cpm, length_m=BUMPS["length_m"]):
    """One-sided PSD of raised-cosine bumps at density 1/m and height 1 m, m^3: ``2 E_L |F(n)|^2``.

    A bump of length L and height h, ``h (1 - cos(2 pi x / L)) / 2`` on [0, L], has the Fourier transform
    ``|F(n)| = (h L / 2) |sinc(nL) / (1 - (nL)^2)|`` (sinc(u) = sin(pi u) / (pi u); 1/2 at nL = 1). Bumps
    at Poisson positions of density lambda with independent heights of mean 0 (bumps and potholes
    alike) are shot noise, whose one-sided PSD is ``2 lambda E[h^2] E_L |F(n)/h|^2``. The mean over L,
    uniform on ``length_m``, is taken by Gauss-Legendre quadrature.
    """
    lo, hi = (float(v) for v in length_m)
    x, wq = np.polynomial.legendre.leggauss(_BUMP_LENGTH_NODES)
    L = 0.5 * (hi - lo) * x + 0.5 * (hi + lo)
    u = np.multiply.outer(np.asarray(n_cpm, float), L)
    den = 1.0 - u * u
    near = np.abs(den) < 1e-9
    shape = np.where(near, 0.5, np.sinc(u) / np.where(near, 1.0, den))
    return 2.0 * ((0.5 * L * shape) ** 2 @ (0.5 * wq))


@functools.lru_cache(maxsize=16)
def _bump_grid(psd_road: RandomRoad, per_km: float, share: float, lengths: tuple):
    n = geomspace(psd_road.n_min_cpm, psd_road.n_max_cpm, 8001)
    unit = bump_spectrum(n, lengths)  # per (bump per m) and per m^2 of height^2
    lam = per_km / 1000.0
    h2 = share / (lam * float(np.max(unit / psd_road.psd(n))))
    g = lam * h2 * unit
    cum = np.concatenate(([0.0], np.cumsum(0.5 * (g[1:] + g[:-1]) * np.diff(n))))
    for a in (n, g, cum):
        a.flags.writeable = False
    return n, g, cum, math.sqrt(h2)


@dataclass(frozen=True)
class BumpyRoad(RandomRoad):
    """The random road with discrete bumps and potholes added, its PSD unchanged (the transient-rich road).

    The profile is a Gaussian part plus raised-cosine bumps of length uniform on ``bump_length_m`` at
    Poisson positions, ``bumps_per_km`` of them per km on average, each up or down with probability
    1/2 and of one height ``bump_height_m``. The height is set so that the bumps' expected PSD
    (:func:`bump_spectrum`) reaches ``bump_share`` of the road's PSD where it comes closest, and the
    Gaussian part carries the rest, ``Gd(n) - bumps(n)``: the expected PSD of the whole profile is
    the power-law PSD :meth:`psd` of the fields inherited from :class:`RandomRoad`, exactly. Only the
    distribution changes: fewer, taller bumps at the same share make the profile and its rate more
    transient (a larger kurtosis), with the same PSD.

    ``psd`` and ``band_integral`` are the whole profile's expected PSD. The Gaussian part uses
    :meth:`gaussian_band_integral`.
    """

    POWER_LAW = False
    bumps_per_km: float = BUMPS["per_km"]
    bump_share: float = BUMPS["share"]
    bump_length_m: tuple = BUMPS["length_m"]

    def __post_init__(self):
        super().__post_init__()
        check_positive("bumps_per_km", self.bumps_per_km, "mean number of bumps per km, 1/km")
        s = float(self.bump_share)
        if not 0.0 < s < 1.0:
            raise ParameterError(f"bump_share = {self.bump_share!r}: must lie in (0, 1), the share of the PSD the "
                                 "bumps take where they come closest to it (the Gaussian part carries the rest)")
        lengths = tuple(self.bump_length_m)
        if len(lengths) != 2 or not 0.0 < lengths[0] <= lengths[1] or not math.isfinite(lengths[1]):
            raise ParameterError(f"bump_length_m = {self.bump_length_m!r}: must be (shortest, longest) bump length "
                                 "in m, 0 < shortest <= longest")
        if lengths[1] * self.n_min_cpm > 1.0:
            raise ParameterError(f"bump_length_m = {self.bump_length_m!r}: the longest bump must be shorter than the "
                                 f"longest wavelength of the band, 1/n_min_cpm = {1 / self.n_min_cpm:g} m")

    @classmethod
    def of(cls, road: RandomRoad, **bumps) -> "BumpyRoad":
        """``road`` (a power-law :class:`RandomRoad`) with bumps: the fields of ``road`` and the ``bumps`` given.

        ``BumpyRoad.of(rs.city_road(), bumps_per_km=2)`` is the two-slope stand-in with a bump or pothole
        every 500 m on average, its PSD unchanged.
        """
        if not isinstance(road, RandomRoad) or not road.POWER_LAW:
            raise ParameterError(f"road = {road!r}: bumps are added to a power-law RandomRoad")
        base = {f.name: getattr(road, f.name) for f in fields(RandomRoad)}
        per_km = bumps.get("bumps_per_km", BUMPS["per_km"])
        base["label"] = f"{road.label} + {per_km:g} bumps/km"
        return cls(**{**base, **bumps})

    @functools.cached_property
    def _bump_grid(self):
        """(n, the bumps' PSD, its cumulative integral from n_min) on a fine log grid of the band, and the height.

        The same for every seed and shift: shared by the roads of an ensemble (:func:`_bump_grid`).
        """
        return _bump_grid(RandomRoad(**{f.name: getattr(self, f.name) for f in fields(RandomRoad)})._seedless(),
                          self.bumps_per_km, self.bump_share, tuple(self.bump_length_m))

    @property
    def bump_height_m(self) -> float:
        """Height of every bump (and depth of every pothole), m."""
        return self._bump_grid[3]

    def bump_psd(self, n_cpm):
        """Expected one-sided PSD of the bumps alone, m^3 (zero outside the band)."""
        n = np.asarray(n_cpm, float)
        lam = self.bumps_per_km / 1000.0
        inside = (n >= self.n_min_cpm) & (n <= self.n_max_cpm)
        return np.where(inside, lam * self.bump_height_m**2 * bump_spectrum(n, self.bump_length_m), 0.0)

    def bump_psd_integral(self, lo_cpm, hi_cpm):
        """Integral of the bumps' expected PSD from lo to hi (clipped to the band), m^2."""
        n, _g, cum, _h = self._bump_grid
        lo = np.clip(np.asarray(lo_cpm, float), self.n_min_cpm, self.n_max_cpm)
        hi = np.clip(np.asarray(hi_cpm, float), self.n_min_cpm, self.n_max_cpm)
        return np.interp(hi, n, cum) - np.interp(lo, n, cum)

    def gaussian_band_integral(self, lo_cpm, hi_cpm):
        """Integral of the Gaussian part's PSD ``Gd - bumps`` from lo to hi, m^2 (>= (1 - share) of Gd's)."""
        total = self.band_integral(lo_cpm, hi_cpm)
        return np.maximum(total - self.bump_psd_integral(lo_cpm, hi_cpm), (1.0 - self.bump_share) * total)

    def _series_band_integral(self, lo_cpm, hi_cpm):
        return self.gaussian_band_integral(lo_cpm, hi_cpm)

    @functools.cached_property
    def bumps(self) -> np.ndarray:
        """The bumps, array (count, 3) of start x (m), length (m) and signed height (m, up; < 0: a pothole)."""
        rng = np.random.default_rng([self.seed, 8608])
        count = rng.poisson(self.bumps_per_km * self.length_m / 1000.0)
        x = rng.uniform(0.0, self.length_m, count)
        lo, hi = self.bump_length_m
        out = np.column_stack([x, rng.uniform(lo, hi, count), self.bump_height_m * rng.choice((-1.0, 1.0), count)])
        out.flags.writeable = False
        return out

    def _profile(self, n_points: int):
        h, dh = (a.copy() for a in super()._profile(n_points))
        dx = self.length_m / n_points
        for x0, ln, ht in self.bumps + np.array([self.shift_m, 0.0, 0.0]):
            j = np.arange(math.ceil(x0 / dx), math.floor((x0 + ln) / dx) + 1)  # the grid points on the bump
            u = j * dx - x0
            on = (u >= 0.0) & (u < ln)
            j, ph = j[on] % n_points, 2 * math.pi * u[on] / ln  # the series is periodic in L; so are the bumps
            h[j] += 0.5 * ht * (1.0 - np.cos(ph))
            dh[j] += 0.5 * ht * (2 * math.pi / ln) * np.sin(ph)
        h.flags.writeable = False
        dh.flags.writeable = False
        return h, dh

    def elevation(self, x_m):
        x = np.asarray(x_m, float)
        out = super().elevation(x)
        for x0, ln, ht in self.bumps + np.array([self.shift_m, 0.0, 0.0]):
            u = (x - x0) % self.length_m
            out = out + np.where(u < ln, 0.5 * ht * (1.0 - np.cos(2 * math.pi * u / ln)), 0.0)
        return out

    def describe(self):
        return {**super().describe(), "bumps_per_km": self.bumps_per_km, "bump_share": self.bump_share,
                "bump_length_lo_m": self.bump_length_m[0], "bump_length_hi_m": self.bump_length_m[1],
                "bump_height_m": self.bump_height_m}




#: the city-road stand-ins by name: data file and the label of their roads
STAND_INS = {
    "two_slope": ("city_road_standin.json", "two-slope stand-in"),
    "single_slope": ("city_road_standin_single_slope.json", "single-slope stand-in"),
    "band_level": ("city_road_standin.json", "band-level road"),  # its band_feasibility record
    "bumpy": ("city_road_bumpy.json", "bumpy road"),  # the two-slope family with bumps, refitted with them
}
DEFAULT_STAND_IN = "two_slope"
CITY_FILE = STAND_INS[DEFAULT_STAND_IN][0]


def check_stand_in(stand_in: str) -> str:
    """``stand_in`` if it names a stand-in of :data:`STAND_INS`, else a ParameterError naming them."""
    if stand_in not in STAND_INS:
        raise ParameterError(f"stand_in = {stand_in!r}: must be one of {tuple(STAND_INS)}")
    return stand_in


def city_road_fit(stand_in: str = DEFAULT_STAND_IN) -> dict:
    """The stored fit of a city-road stand-in (``data/city_road_standin*.json``)."""
    return _fit_record(check_stand_in(stand_in))


@functools.lru_cache(maxsize=None)
def _fit_record(stand_in: str) -> dict:
    with open(data_dir() / STAND_INS[stand_in][0]) as fh:
        return json.load(fh)


def ensemble_seeds(stand_in: str = DEFAULT_STAND_IN) -> tuple[int, ...]:
    """Road seeds of the ensemble the stand-in was fitted to (every road number is a mean over them)."""
    fit = city_road_fit(stand_in)
    return tuple(int(s) for s in fit.get("ensemble_seeds", [fit["seed"]]))


def city_road(road_factor: float = 1.0, length_m: float | None = None, seed: int | None = None,
              stand_in: str = DEFAULT_STAND_IN) -> RandomRoad:
    """Calibrated stand-in for the thesis's city road (not measured data).

    ``stand_in="two_slope"`` (default): a two-slope PSD whose Gd(n0), w, w2 and
    break were fitted so that, as a mean over the road seeds of
    :func:`ensemble_seeds`, the conventional damper gives the RMS sprung
    acceleration of section 3.2.3 at 10 and 80 km/h, and the (2.4.24) damper
    the RMS generator power of section 4.3 (off-road 40 km/h, city 70 km/h).
    ``stand_in="single_slope"``: the earlier fit, one slope, to the two
    accelerations on seed 2008 alone. ``stand_in="band_level"``: the single-slope PSD with a free level
    in each of nine bands, fitted to the same four ensemble means (the calibration's feasibility
    check): a road of another shape that meets them too. ``stand_in="bumpy"``: the two-slope family
    with discrete bumps and potholes (:class:`BumpyRoad`, 5 per km), refitted to the four numbers with
    them: a road of another distribution. See :mod:`regen_suspension.calibration`.
    """
    fit = city_road_fit(stand_in)
    if stand_in == "band_level":
        ss, bands = city_road_fit("single_slope"), fit["band_feasibility"]
        base = BandLevelRoad(gd_n0_m3=ss["gd_n0_m3"], waviness=ss["waviness"], length_m=length_m or fit["length_m"],
                             seed=fit["seed"] if seed is None else seed, label=f"city ({STAND_INS[stand_in][1]})",
                             stand_in=True, edges=tuple(bands["band_edges_cpm"]), levels=tuple(bands["levels"]))
        return base.scaled(road_factor)
    base = RandomRoad(gd_n0_m3=fit["gd_n0_m3"], waviness=fit["waviness"], length_m=length_m or fit["length_m"],
                      seed=fit["seed"] if seed is None else seed, n_min_cpm=fit["n_min_cpm"],
                      n_max_cpm=fit["n_max_cpm"], label=f"city ({STAND_INS[stand_in][1]})", stand_in=True,
                      break_cpm=fit.get("break_cpm"), waviness_high=fit.get("waviness_high"))
    if stand_in == "bumpy":
        base = BumpyRoad.of(base, bump_share=fit["bump_share"], bumps_per_km=fit["bumps_per_km"],
                            bump_length_m=tuple(fit["bump_length_m"]), label=base.label)
    return base.scaled(road_factor)


def offroad_road(length_m: float | None = None, seed: int | None = None,
                 stand_in: str = DEFAULT_STAND_IN) -> RandomRoad:
    """The thesis's off-road: the city road with its PSD multiplied by 1.5 (section 2.5)."""
    return city_road(1.0, length_m, seed, stand_in).with_(
        road_factor=1.5, label=f"off-road ({STAND_INS[stand_in][1]} x1.5)")


# ----------------------------------------------------------- measured roads


class ProfileError(ParameterError):
    """A measured profile file cannot be used."""


@dataclass(frozen=True)
class MeasuredRoad(Road):
    """A measured profile: elevation against distance, resampled on a uniform grid.

    Built by :func:`read_profile_csv`.
    """

    distance_m: np.ndarray = field(repr=False)
    elevation_m: np.ndarray = field(repr=False)
    label: str = "measured"

    #: largest RMS slope (rise per metre) a profile may have. ISO 8608's roughest class, H, has about
    #: 0.25 at 10 cycles/m; a profile in millimetres read as metres has a thousand times its slope.
    MAX_RMS_SLOPE = 1.0

    def __post_init__(self):
        x, h = np.asarray(self.distance_m, float), np.asarray(self.elevation_m, float)
        if x.shape != h.shape or x.ndim != 1 or x.size < 2:
            raise ProfileError(f"{self.label}: distance_m and elevation_m must be 1-D arrays of one length (>= 2), "
                               f"found shapes {x.shape} and {h.shape}")
        rms_slope = float(np.sqrt(np.mean((np.diff(h) / np.diff(x)) ** 2)))
        if not rms_slope <= self.MAX_RMS_SLOPE:
            raise ProfileError(f"{self.label}: elevation_m has an RMS slope of {rms_slope:.3g} m/m, above the "
                               f"{self.MAX_RMS_SLOPE:g} no road has (ISO 8608 class H: about 0.25): "
                               "is the elevation in millimetres? Name the column elevation_mm")

    def __repr__(self):
        # the profile's values, not only its label: sweep caches are keyed by repr (sweeps.input_key), and two
        # profiles read under one label must not share a key
        x, h = np.ascontiguousarray(self.distance_m, float), np.ascontiguousarray(self.elevation_m, float)
        digest = hashlib.sha256(x.tobytes() + b"|" + h.tobytes()).hexdigest()[:16]
        return f"MeasuredRoad(label={self.label!r}, points={x.size}, sha256={digest})"

    @property
    def name(self):
        return self.label

    @property
    def length_m(self):
        return float(self.distance_m[-1] - self.distance_m[0])

    def sample(self, speed_mps, dt_s, n_steps):
        x = self.distance_m[0] + np.arange(2 * n_steps + 1) * (0.5 * dt_s * speed_mps)
        if x[-1] > self.distance_m[-1] + 1e-9:
            raise ParameterError(
                f"duration {n_steps * dt_s:g} s at {speed_mps * 3.6:g} km/h covers {x[-1] - x[0]:g} m: "
                f"more than the profile's {self.length_m:g} m")
        slope = np.gradient(self.elevation_m, self.distance_m)
        h = np.interp(x, self.distance_m, self.elevation_m)
        dh = np.interp(x, self.distance_m, slope)
        return -h, -speed_mps * dh

    def max_input_frequency_hz(self, speed_mps):
        dx = float(self.distance_m[1] - self.distance_m[0])
        return speed_mps / (2.0 * dx)

    def describe(self):
        return {"road": self.label, "length_m": self.length_m, "points": int(self.distance_m.size)}


_UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "km": 1e3, "ft": 0.3048, "in": 0.0254}


def _column_unit(header: str, kind: str, path) -> float:
    h = header.strip().lower()
    if "[" in h and h.endswith("]"):
        unit = h[h.index("[") + 1 : -1].strip()
    elif "_" in h:
        unit = h.rsplit("_", 1)[1]
    else:
        unit = ""
    if unit not in _UNITS:
        raise ProfileError(
            f"{path}: {kind} column {header!r} has no known unit; name it like '{kind}_m' or '{kind} [mm]' "
            f"(units allowed: {', '.join(_UNITS)})")
    return _UNITS[unit]


def read_profile_csv(path, spacing_m: float | None = None, detrend: bool = True, label: str | None = None) -> MeasuredRoad:
    """Read a measured profile from CSV.

    The file has a header row with two columns, distance then elevation, each
    naming its unit, e.g. ``distance_m,elevation_mm`` or
    ``distance [m],elevation [mm]``. Distances must increase strictly.

    Parameters
    ----------
    path : str or Path
    spacing_m : float, optional
        Resample on this uniform spacing (m); default: the median spacing.
    detrend : bool
        Remove the least-squares straight line (grade) from the elevation.
    label : str, optional

    Raises
    ------
    ProfileError
        With the file, the row and what is wrong.
    """
    p = Path(path)
    if not p.is_file():
        raise ProfileError(f"{p}: no such file")
    with open(p, newline="") as fh:
        rows = list(csv.reader(fh))
    rows = [r for r in rows if r and any(c.strip() for c in r)]
    if len(rows) < 2:
        raise ProfileError(f"{p}: needs a header row and at least 2 data rows, found {len(rows)} rows")
    header = rows[0]
    if len(header) != 2:
        raise ProfileError(f"{p}: header must have 2 columns (distance, elevation), found {len(header)}: {header}")
    sx = _column_unit(header[0], "distance", p)
    sh = _column_unit(header[1], "elevation", p)
    x, h = [], []
    for lineno, r in enumerate(rows[1:], start=2):
        if len(r) != 2:
            raise ProfileError(f"{p}, row {lineno}: expected 2 values, found {len(r)}: {r}")
        try:
            xv, hv = float(r[0]), float(r[1])
        except ValueError:
            raise ProfileError(f"{p}, row {lineno}: not a number: {r}") from None
        if not (math.isfinite(xv) and math.isfinite(hv)):
            raise ProfileError(f"{p}, row {lineno}: values must be finite, found {r}")
        x.append(xv * sx)
        h.append(hv * sh)
    x, h = np.array(x), np.array(h)
    bad = np.nonzero(np.diff(x) <= 0)[0]  # order first: a short file in the wrong order is foremost misordered
    if bad.size:
        raise ProfileError(f"{p}, row {bad[0] + 3}: distance must increase strictly ({x[bad[0]]:g} then {x[bad[0] + 1]:g} m)")
    if x.size < 8:
        raise ProfileError(f"{p}: needs at least 8 points, found {x.size}")
    dx = float(np.median(np.diff(x))) if spacing_m is None else check_positive("spacing_m", spacing_m, "resampling step, m")
    grid = np.arange(x[0], x[-1] + 1e-12, dx)
    hg = np.interp(grid, x, h)
    if detrend:
        coef = np.polyfit(grid - grid[0], hg, 1)
        hg = hg - np.polyval(coef, grid - grid[0])
    return MeasuredRoad(grid, hg, label or p.stem)


__all__ = [
    "Road", "SineRoad", "RandomRoad", "MeasuredRoad", "iso8608_road", "iso8608_class_of", "city_road",
    "offroad_road", "read_profile_csv", "ProfileError", "ISO8608_GD_N0_M3", "kmh_to_mps", "STAND_INS",
    "DEFAULT_STAND_IN", "ensemble_seeds", "city_road_fit",
]
