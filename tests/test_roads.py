"""Roads: PSD round trip, variance, seeds, same road at every speed, measured profiles."""
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy import signal

import regen_suspension as rs
from regen_suspension.roads import iso8608_class_of


@pytest.fixture(scope="module")
def road():
    return rs.RandomRoad(gd_n0_m3=256e-6, waviness=2.0, length_m=4000.0, seed=11)


def test_variance_equals_integral_of_psd(road):
    h, dh = road.profile(2**20)
    # each Fourier component carries the exact bin integral of Gd: equality to round-off
    assert np.mean(h**2) == pytest.approx(road.variance_m2(), rel=1e-12)
    assert abs(h.mean()) < 1e-12


def test_welch_psd_recovers_target(road):
    m = 2**20
    h, _ = road.profile(m)
    dx = road.length_m / m
    n, g = signal.welch(h, fs=1.0 / dx, nperseg=2**16, detrend="constant")  # 0.016 cycles/m bins, 31 segments
    target = road.psd(n)
    # compare in 1/3-octave bands well inside the band edges (leakage at the edges of a steep spectrum)
    edges = 0.05 * 2 ** (np.arange(0, 25) / 3)
    edges = edges[edges <= 5.0]
    ratios = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (n >= lo) & (n < hi)
        ratios.append(g[sel].mean() / target[sel].mean())
    ratios = np.array(ratios)
    # random phases, deterministic amplitudes: the estimate scatters only by Welch's windowing and
    # averaging (31 segments -> ~1/sqrt(31 x bins per band)); 10 % bounds that scatter
    assert np.all(np.abs(ratios - 1) < 0.10), ratios


def test_same_seed_same_road_other_seed_other_road(road):
    h1, _ = road.profile(2**18)
    h2, _ = rs.RandomRoad(gd_n0_m3=256e-6, waviness=2.0, length_m=4000.0, seed=11).profile(2**18)
    h3, _ = rs.RandomRoad(gd_n0_m3=256e-6, waviness=2.0, length_m=4000.0, seed=12).profile(2**18)
    assert np.array_equal(h1, h2)
    assert np.corrcoef(h1, h3)[0, 1] < 0.2


def test_every_speed_drives_the_same_road(road):
    rng = np.random.default_rng(1)
    for kmh in (10.0, 37.0, 80.0):
        v = kmh / 3.6
        dt = road.adjust_dt(v, 1e-3)
        n = int(300.0 / (v * dt))  # 300 m of road
        xo, vo = road.sample(v, dt, n)
        j = rng.integers(0, 2 * n + 1, 40)
        x = j * 0.5 * dt * v  # x = v t
        # exact synthesis (direct Fourier sum) at those positions; xo is minus the elevation
        assert np.allclose(-xo[j], road.elevation(x), rtol=0, atol=1e-12)
        # and the rate is v dh/dx: compare with a centred difference of the direct sum
        e = 1e-5
        slope = (road.elevation(x + e) - road.elevation(x - e)) / (2 * e)
        assert np.allclose(-vo[j], v * slope, rtol=0, atol=1e-6 * v)


def test_road_factor_multiplies_psd(road):
    r15 = road.with_(road_factor=1.5)
    n = np.array([0.05, 0.5, 5.0])
    assert np.allclose(r15.psd(n), 1.5 * road.psd(n), rtol=1e-14)
    assert r15.variance_m2() == pytest.approx(1.5 * road.variance_m2(), rel=1e-14)


def test_iso8608_classes():
    assert rs.iso8608_road("c").gd_n0_m3 == 256e-6
    assert iso8608_class_of(256e-6) == "C" and iso8608_class_of(300e-6) == "C" and iso8608_class_of(600e-6) == "D"
    with pytest.raises(rs.ParameterError, match="road_class = 'Z'"):
        rs.iso8608_road("Z")


def test_city_standin_is_labelled_as_such():
    city = rs.city_road()
    assert city.stand_in and "stand-in" in city.name
    assert "stand-in" in rs.offroad_road().name
    assert rs.offroad_road().road_factor == 1.5


def test_measured_profile_round_trip(tmp_path):
    x = np.linspace(0, 50, 501)
    h_mm = 5.0 * np.sin(2 * np.pi * x / 5.0) + 2.0 * x  # 5 mm waves on a 2 mm/m grade
    f = tmp_path / "profile.csv"
    f.write_text("distance_m,elevation_mm\n" + "\n".join(f"{a:.6f},{b:.6f}" for a, b in zip(x, h_mm)))
    road = rs.read_profile_csv(f, spacing_m=0.05)
    assert road.distance_m[1] - road.distance_m[0] == pytest.approx(0.05)
    # detrending removed the grade (least-squares line); the waves remain, in metres
    assert abs(np.polyfit(road.distance_m, road.elevation_m, 1)[0]) < 1e-6
    assert np.std(road.elevation_m) == pytest.approx(5e-3 / math.sqrt(2), rel=0.02)
    run = rs.simulate(road, rs.conventional(), 36.0, 4.0)
    assert np.isfinite(run.df["as_mps2"]).all()


BAD_FILES = [
    ("distance_m,elevation_m\n0,0\n1,x\n", "row 3: not a number"),
    ("distance_m,elevation_m\n" + "\n".join(f"{i},{0}" for i in (0, 1, 2, 2, 3, 4, 5, 6, 7)), "distance must increase"),
    ("distance,elevation\n" + "\n".join(f"{i},0" for i in range(10)), "no known unit"),
    ("distance_m,elevation_m,extra\n0,0,0\n", "header must have 2 columns"),
    ("distance_m,elevation_m\n0,0\n1,1\n", "at least 8 points"),
    # a short file in the wrong order: the order is what is wrong, not the length
    ("distance_m,elevation_m\n2,0\n1,0\n0,0\n", r"row 3: distance must increase strictly \(2 then 1 m\)"),
    ("distance_m,elevation_m\n" + "\n".join(f"{i},{'nan' if i == 4 else 0}" for i in range(10)), "must be finite"),
    ("distance_m,elevation_m\n0,0,1\n", "expected 2 values"),
]


@pytest.mark.parametrize("text, message", BAD_FILES, ids=[m for _, m in BAD_FILES])
def test_malformed_profile_files_are_rejected(tmp_path, text, message):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(rs.ProfileError, match=message) as exc:
        rs.read_profile_csv(f)
    assert str(f) in str(exc.value)  # the message names the file


def test_missing_profile_file(tmp_path):
    with pytest.raises(rs.ProfileError, match="no such file"):
        rs.read_profile_csv(tmp_path / "nope.csv")


def test_two_slope_psd_is_continuous_and_integrates_exactly():
    r = rs.RandomRoad(gd_n0_m3=3e-4, waviness=2.4, waviness_high=1.6, break_cpm=0.5, length_m=200.0)
    nb = 0.5
    below, above = r.psd(np.array([nb * (1 - 1e-9)])), r.psd(np.array([nb * (1 + 1e-9)]))
    assert below[0] == pytest.approx(above[0], rel=1e-7)  # continuous at the break (1e-9 steps, slope ~2)
    # slopes on each side
    assert np.log(r.psd(0.2) / r.psd(0.1)) / np.log(2) == pytest.approx(-2.4, rel=1e-12)
    assert np.log(r.psd(4.0) / r.psd(2.0)) / np.log(2) == pytest.approx(-1.6, rel=1e-12)
    n = np.geomspace(r.n_min_cpm, r.n_max_cpm, 400001)
    # trapezoid on 4e5 log-spaced points: ~1e-9 relative for this smooth integrand
    assert r.variance_m2() == pytest.approx(np.trapezoid(r.psd(n), n), rel=1e-6)
    h, _ = r.profile(4096)
    assert np.var(h) == pytest.approx(r.variance_m2(), rel=1e-12)  # the Fourier series carries the band's variance
    for bad, msg in (({"break_cpm": 0.5}, "give both"), ({"break_cpm": 20.0, "waviness_high": 1.5}, "inside the band")):
        with pytest.raises(rs.ParameterError, match=msg):
            rs.RandomRoad(**bad)


def test_band_level_road_with_unit_levels_is_its_power_law():
    from regen_suspension.roads import BandLevelRoad

    base = rs.RandomRoad(gd_n0_m3=3e-4, waviness=2.4, length_m=200.0, seed=3)
    same = BandLevelRoad(gd_n0_m3=3e-4, waviness=2.4, length_m=200.0, seed=3)
    assert np.allclose(same._coefficients, base._coefficients, rtol=1e-12, atol=0)
    twice = BandLevelRoad(gd_n0_m3=3e-4, waviness=2.4, length_m=200.0, seed=3, levels=(2.0,) * 9)
    assert twice.variance_m2() == pytest.approx(2 * base.variance_m2(), rel=1e-12)


def test_the_band_level_road_is_a_stand_in_and_refuses_a_right_track_it_cannot_build():
    from regen_suspension import tracks

    band = rs.city_road(stand_in="band_level")
    assert "band-level road" in band.name and band.stand_in
    assert rs.offroad_road(stand_in="band_level").psd(0.3) == pytest.approx(1.5 * band.psd(0.3), rel=1e-12)
    # RightTrack copies a RandomRoad's fields, so a band-level right track would lose its levels: refused by name
    with pytest.raises(rs.ParameterError, match="band-level road.*coherence = 'identical'"):
        tracks.TrackPair.random(band, 1.5, "isotropic")
    assert tracks.TrackPair.random(band, 1.5, "identical").right is band


# ------------------------------------------------------------------ the bumpy road (transients, same PSD)


def _bumpy(**kw):
    from regen_suspension.roads import BumpyRoad

    base = dict(gd_n0_m3=2.3e-4, waviness=1.6, break_cpm=0.8, waviness_high=6.0, length_m=1000.0, seed=5,
                bumps_per_km=5.0, bump_share=0.8)
    return BumpyRoad(**{**base, **kw})


def test_one_raised_cosine_bump_has_the_transform_the_bump_spectrum_uses():
    from regen_suspension.roads import bump_spectrum

    # a single bump, L = 1.7 m, h = 1 m, on a fine grid: |F(n)|^2 by direct quadrature against the closed form
    L, dx = 1.7, 1e-4
    x = np.arange(0.0, L, dx) + 0.5 * dx
    f = 0.5 * (1.0 - np.cos(2 * math.pi * x / L))
    n = np.array([0.05, 0.3, 1 / L, 1.0, 2.5, 7.0])
    F = np.abs(np.exp(-2j * math.pi * np.multiply.outer(n, x)) @ f) * dx
    closed = np.sqrt(bump_spectrum(n, (L, L)) / 2.0)  # one length: 2 |F|^2 per bump per m
    # midpoint quadrature of a smooth bump at 17,000 points: error ~ (n dx)^2, below 1e-6 relative
    assert np.allclose(closed, F, rtol=1e-6, atol=1e-12)


def test_the_bumpy_road_keeps_the_psd_the_bumps_take_their_share_and_the_gaussian_part_the_rest():
    r = _bumpy()
    n = np.geomspace(r.n_min_cpm, r.n_max_cpm, 40001)
    ratio = r.bump_psd(n) / r.psd(n)
    # the height is set where the ratio peaks on an 8001-point log grid (steps of 0.09 % in n); between its points
    # a smooth peak rises by (step/2)^2 times its curvature in log n, under 1e-4 for any curvature below 500
    assert ratio.max() == pytest.approx(r.bump_share, rel=1e-4)
    # the Gaussian part's Fourier series carries Gd - bumps, bin by bin: its variance is that integral
    m = 2**18
    hg, _ = rs.RandomRoad._profile(r, m)
    expect = r.variance_m2() - r.bump_psd_integral(r.n_min_cpm, r.n_max_cpm)
    # the bumps' integral is a trapezoid on the 8001-point grid, the bins' on the 1/L grid: 1e-4 between them
    assert np.var(hg) == pytest.approx(expect, rel=1e-4)


def test_the_bumps_alone_have_the_shot_noise_psd():
    # 8 roads of 20 km: about 800 bumps; the bumps' variance in three bands against their expected PSD
    bands = ((0.05, 0.3), (0.3, 1.0), (1.0, 3.0))
    m = 2**19  # 0.04 m spacing: 13 points on the shortest bump, the band's 10 cycles/m below Nyquist
    per = []
    for seed in range(8):
        r = _bumpy(length_m=20000.0, seed=seed)
        h, _ = r.profile(m)
        hb = h - rs.RandomRoad._profile(r, m)[0]
        spec = np.abs(np.fft.rfft(hb)) ** 2 * 2.0 / m**2  # one-sided: the variance of each Fourier line
        nk = np.arange(spec.size) / r.length_m
        per.append([spec[(nk >= a) & (nk < b)].sum() for a, b in bands])
    per = np.array(per)
    mean, se = per.mean(axis=0), per.std(axis=0, ddof=1) / math.sqrt(len(per))
    expect = np.array([r.bump_psd_integral(a, b) for a, b in bands])
    # the seeds' spread sets the tolerance: 4 standard errors of the mean (a failure is then not chance)
    assert np.all(np.abs(mean - expect) <= 4 * se), (mean, expect, se)
    assert np.all(se < 0.2 * expect)  # and the test is sharp enough to matter: each band to 20 % or better


def test_the_bumpy_road_is_transient_rich_and_consistent_with_itself():
    from scipy import stats

    r = _bumpy()
    h, dh = r.profile(2**18)
    g = rs.RandomRoad._profile(r, 2**18)[1]
    # the point of the road: the slope (the wheel's input rate) is heavy-tailed where the Gaussian part is not
    assert stats.kurtosis(dh) > 3.0 > abs(stats.kurtosis(g)) * 10
    x = np.arange(0, 2**18, 997) * r.length_m / 2**18
    assert np.allclose(r.elevation(x), h[::997], rtol=0, atol=1e-12)  # the series and the bumps, evaluated anywhere
    # a shift of a whole number of grid points is the same profile, rolled
    s = 37 * r.length_m / 2**18
    hs, _ = r.with_(shift_m=s).profile(2**18)
    assert np.allclose(hs, np.roll(h, 37), rtol=0, atol=1e-12)
    # the off-road factor scales the PSD and so the heights by sqrt(1.5); the bumps' places stay
    o = r.with_(road_factor=1.5)
    assert o.bump_height_m == pytest.approx(math.sqrt(1.5) * r.bump_height_m, rel=1e-12)
    assert np.array_equal(o.bumps[:, :2], r.bumps[:, :2])


def test_the_bumpy_road_refuses_bad_bumps_and_a_right_track_it_cannot_build():
    from regen_suspension import tracks

    for bad, msg in (({"bump_share": 1.0}, "bump_share = 1.0: must lie in \\(0, 1\\)"),
                     ({"bumps_per_km": -2.0}, "bumps_per_km"),
                     ({"bump_length_m": (3.0, 0.5)}, "bump_length_m = \\(3.0, 0.5\\)"),
                     ({"bump_length_m": (0.5, 200.0)}, "longest bump")):
        with pytest.raises(rs.ParameterError, match=msg):
            _bumpy(**bad)
    with pytest.raises(rs.ParameterError, match="coherence = 'identical'"):
        tracks.TrackPair.random(_bumpy(), 1.5, "isotropic")


def test_a_road_is_the_same_to_the_bit_whichever_simd_code_numpy_chose():
    """numpy's float64 power, log and exp differ in the last bit between its AVX-512 code and the C library
    (which its code for other CPUs is), and a bit of the road moves the metrics that hang on mode switches
    by up to 1e-4 (tests/test_step_rule.py). Every road and a full car's four tracks, built here and in a
    process where numpy may not use AVX-512, must be the same arrays."""
    from numpy._core._multiarray_umath import __cpu_features__

    if not __cpu_features__.get("AVX512_SKX"):
        pytest.skip("numpy uses no AVX-512 code on this CPU: both processes would run the same code")
    code = ("import hashlib, regen_suspension as rs\n"
            "from regen_suspension.simulation import prepare_case\n"
            "for road in (rs.city_road(), rs.offroad_road(), rs.city_road(stand_in='band_level'),"
            " rs.city_road(stand_in='bumpy'), rs.iso8608_road('C')):\n"
            "    xo, vo = prepare_case(road, rs.conventional(), 50.0, 5.0).inputs()\n"
            "    print(hashlib.sha1(xo.tobytes() + vo.tobytes()).hexdigest())\n"
            "xo, vo = prepare_case(rs.city_road(), rs.conventional(), 50.0, 5.0, vehicle=rs.vehicles.thesis_car()).inputs()\n"
            "print(hashlib.sha1(xo.tobytes() + vo.tobytes()).hexdigest())  # the right tracks too\n")
    env = {k: v for k, v in os.environ.items() if k != "NPY_DISABLE_CPU_FEATURES"}
    here = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    avx2 = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          env=env | {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}).stdout
    assert len(here.split()) == 6 and here == avx2


@pytest.mark.parametrize("stand_in", ["two_slope", "band_level", "bumpy"])
def test_the_seeds_of_a_road_share_its_amplitudes_and_only_the_phases_differ(stand_in):
    # the amplitudes are kept per PSD (roads._shared_amplitudes), not per road: each seed's coefficients must be
    # its own amplitudes (computed afresh here) times its own phases, to the bit, and another PSD has others
    from regen_suspension import roads

    a, b = rs.city_road(seed=2008, stand_in=stand_in), rs.city_road(seed=7, stand_in=stand_in).with_(shift_m=2.5)
    for road in (a, b):
        amp = road._amplitudes()  # the bins' integrals computed now, not taken from the cache
        phase = np.random.default_rng(road.seed).uniform(0.0, 2 * math.pi, size=amp.size)
        assert np.array_equal(road._unshifted_coefficients(), amp * np.exp(1j * phase))
    assert not np.array_equal(a._coefficients, b._coefficients)
    assert roads._shared_amplitudes(a._seedless()) is roads._shared_amplitudes(b._seedless()), "one PSD, one set"
    rough = a.scaled(2.0)  # twice the PSD: amplitudes of its own, sqrt(2) times these (a few ulp: sqrt of the products)
    amp, amp2 = a._amplitudes(), rough._amplitudes()
    assert np.array_equal(amp > 0.0, amp2 > 0.0) and (amp > 0.0).sum() > 1000  # the band: the same bins
    assert np.allclose(amp2[amp > 0.0] / amp[amp > 0.0], math.sqrt(2.0), rtol=1e-14, atol=0.0)
    assert np.array_equal(np.abs(rough._coefficients) > 0.0, amp > 0.0)
