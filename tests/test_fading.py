"""Monte-Carlo checks of the fading generators against the closed forms of notes/channel.md §6.

Every statistical bound comes from the sample size: 4 sigma of the estimator (binomial for
probabilities, 4/sqrt(N) for unit-variance means) or the notes' fixed tolerances, where the test
first checks that its own standard error leaves room under that tolerance. Seeds are fixed.

The CDF tests run the SoS at M = 128. The M-term marginal is a sum of M arcsine terms per
quadrature, not Gaussian (E|g|^4 = 2 - 3/(4M), checked below at the default M = 16), and its CDF
error shrinks like 1/M. On the scale of an N = 1e5 test (measured with N = 3e6 to 4e6), the
worst of the 0.01/0.1/0.5 quantiles of the Rayleigh power is -3.4 sigma at M = 16, -1.2 at
M = 64 and -0.3 at M = 128, with sqrt(N) KS D = 1.83, 0.67 and 0.18 (p = 1e-3 needs < 1.95).
The Rician power is nearly affine in one quadrature of g, so a large K does not hide the error:
at M = 16, sqrt(N) D has median 1.1 over 40 seeds at K = 0, 6 and 15 dB (0.83 for an exact
generator), and 3 seeds in 51 failed KS at K = 0 dB. Power, capacity, BPSK, ACF and
level-crossing tests run at the default M = 16, where the finite-M error stays well inside their
bounds (capacity +0.4 % against 1 %, BPSK about -1 sigma).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from numba import njit
from scipy import special, stats

from wmcdt_cli.channel.fading import (
    SOS_TERMS,
    advance_psi,
    ar1_gain,
    bessel_j0,
    db_to_linear,
    doppler_hz,
    draw_k_uma_av_db,
    draw_sos,
    iid_gain,
    jakes_acf,
    k_elevation,
    k_uma_av_db,
    rician_gain,
    rician_gain_batch,
    sos_gain,
    sos_gain_batch,
    sos_series,
)

N_CDF = 100_000
CDF_TERMS = 128  # M for the CDF tests (module docstring)
K_DB = [0.0, 6.0, 10.0, 15.0]


def fading_power(rng, n, k_linear, m=SOS_TERMS, times=1):
    """|h|^2 of n independent SoS realisations, each at ``times`` random instants."""
    state = draw_sos(rng, m, size=n)
    psi = rng.uniform(0.0, 2 * np.pi * 1e4, size=(n, times))  # f_D = 1 Hz, t up to 1e4 s
    h = rician_gain_batch(k_linear, psi, state, sos_gain_batch(psi, state))
    return np.abs(h) ** 2


def power_cdf(x, k_linear):
    """P(|h|^2 < x) for E|h|^2 = 1: ncx2.cdf(2(K+1)x, 2, 2K), 1 - e^-x at K = 0 (notes §6)."""
    if k_linear == 0:
        return -np.expm1(-np.asarray(x))
    return stats.ncx2.cdf(2 * (k_linear + 1) * np.asarray(x), 2, 2 * k_linear)


def assert_binomial(p_hat, p, n):
    """|p_hat - p| <= 4 sqrt(p(1-p)/n)."""
    bound = 4 * np.sqrt(p * (1 - p) / n)
    assert abs(p_hat - p) <= bound, f"p_hat={p_hat:.6f} p={p:.6f} bound={bound:.2e}"


# ---------------------------------------------------------------- helpers and closed forms


def test_helpers_match_reference_values():
    assert doppler_hz(10.0, 3.5e9) == pytest.approx(116.7, abs=0.1)  # notes §3
    assert k_uma_av_db(60.0, 0.0) == pytest.approx(13.3, abs=0.05)
    assert k_uma_av_db(60.0, 1.0) - k_uma_av_db(60.0, 0.0) == pytest.approx(10.8, abs=0.05)
    assert db_to_linear(10.0) == pytest.approx(10.0)
    assert k_elevation(0.0, 1.0, 15.0) == pytest.approx(1.0)
    assert k_elevation(np.pi / 2, 1.0, 15.0) == pytest.approx(15.0)
    a2 = np.log(k_elevation(1.0, 1.0, 15.0))  # K0 = 1, so ln K(1 rad) = a2
    assert a2 == pytest.approx(1.724, abs=5e-4)
    assert advance_psi(1.0, 10.0, 3.5e9, 0.5) == pytest.approx(1.0 + np.pi * doppler_hz(10, 3.5e9))


def test_alt2_draw_has_the_spec_spread():
    rng = np.random.default_rng(11)
    draws = np.array([draw_k_uma_av_db(rng, 60.0) for _ in range(20_000)])
    sigma = k_uma_av_db(60.0, 1.0) - k_uma_av_db(60.0, 0.0)
    assert abs(draws.mean() - k_uma_av_db(60.0, 0.0)) <= 4 * sigma / np.sqrt(draws.size)
    assert abs(draws.std() / sigma - 1) <= 4 / np.sqrt(2 * draws.size)


def test_bessel_j0_matches_scipy():
    x = np.linspace(-50.0, 400.0, 90_001)
    ours = np.array([bessel_j0(v) for v in x])
    assert np.max(np.abs(ours - special.j0(x))) < 1e-7
    assert jakes_acf(100.0, 2e-3) == pytest.approx(0.64251, abs=1e-5)  # notes §3 (f_D = 100 Hz)


def test_closed_form_reference_values():
    assert power_cdf(db_to_linear(-3.0), db_to_linear(10.0)) == pytest.approx(0.099850, abs=1e-6)
    assert power_cdf(db_to_linear(-10.0), db_to_linear(6.0)) == pytest.approx(0.016465, abs=1e-6)
    assert power_cdf(1.0 / db_to_linear(10.0), 0.0) == pytest.approx(0.095163, abs=1e-6)
    rician_small_k = stats.rice.cdf(0.5, np.sqrt(2 * 4.0), scale=(2 * 5.0) ** -0.5)
    assert power_cdf(0.25, 4.0) == pytest.approx(rician_small_k, abs=1e-12)


def zheng_xiao_numpy(psi, state):
    """The SoS equation written once more in NumPy: psi (N, T), state arrays (N, M)."""
    arg_i = psi[..., None] * state.cos_a[:, None, :] + state.phi_i[:, None, :]
    arg_q = psi[..., None] * state.sin_a[:, None, :] + state.phi_q[:, None, :]
    return (np.cos(arg_i).sum(-1) + 1j * np.cos(arg_q).sum(-1)) / np.sqrt(state.cos_a.shape[-1])


def test_batch_equals_scalar_kernels():
    rng = np.random.default_rng(2)
    state = draw_sos(rng, SOS_TERMS, size=3)
    psi = rng.uniform(0.0, 1e5, size=(3, 50))
    g = sos_gain_batch(psi, state)
    h = rician_gain_batch(4.0, psi, state, g)
    np.testing.assert_allclose(g, zheng_xiao_numpy(psi, state), rtol=0, atol=1e-9)
    for i in range(3):
        args = state.cos_a[i], state.sin_a[i], state.phi_i[i], state.phi_q[i]
        single = np.array([sos_gain(p, *args) for p in psi[i]])
        assert np.array_equal(g[i], single)  # compiled loop and Python calls: bit for bit
        lo = state.los_cos_theta0[i], state.los_phi0[i]
        ric = [rician_gain(4.0, p, *lo, gg) for p, gg in zip(psi[i], g[i], strict=True)]
        np.testing.assert_allclose(ric, h[i], rtol=0, atol=1e-12)


# ---------------------------------------------------------------- 1. power, 2. CDF


@pytest.mark.parametrize("k_db", [None, *K_DB])
def test_mean_power_is_one(k_db):
    k = 0.0 if k_db is None else db_to_linear(k_db)
    power = fading_power(np.random.default_rng(101), 20_000, k, times=5)
    assert abs(power.mean() - 1) <= 4 / np.sqrt(power.size)  # Var|h|^2 <= 1 for every K


def test_sos_fourth_moment_is_the_finite_m_value():
    """E|g|^4 = 2 - 3/(4M): the M-term marginal's departure from Rayleigh's 2."""
    rng = np.random.default_rng(5)
    power = np.concatenate([fading_power(rng, 250_000, 0.0)[:, 0] for _ in range(4)])
    expected = 2 - 3 / (4 * SOS_TERMS)
    sigma = np.sqrt(np.var(power**2) / power.size)
    assert abs(np.mean(power**2) - expected) <= 4 * sigma
    assert 2 - expected > 8 * sigma  # the sample tells M = 16 from Rayleigh


def assert_power_cdf(power, k):
    """The power CDF at the 0.01, 0.1 and 0.5 quantiles within 4 sigma, and KS p > 1e-3."""
    quantiles = np.array([0.01, 0.1, 0.5])
    if k == 0:
        thresholds = -np.log1p(-quantiles)
    else:
        thresholds = stats.ncx2.ppf(quantiles, 2, 2 * k) / (2 * (k + 1))
    for x in thresholds:
        assert_binomial(np.mean(power < x), power_cdf(x, k), power.size)
    assert stats.kstest(power, lambda x: power_cdf(x, k)).pvalue > 1e-3


@pytest.mark.parametrize("k_db", [None, *K_DB])
def test_power_cdf_matches_closed_form(k_db):
    k = 0.0 if k_db is None else db_to_linear(k_db)
    assert_power_cdf(fading_power(np.random.default_rng(202), N_CDF, k, m=CDF_TERMS)[:, 0], k)


def test_iid_mode_is_rayleigh():
    z = np.random.default_rng(212).standard_normal((N_CDF, 2))
    assert_power_cdf(np.abs([iid_gain(a, b) for a, b in z]) ** 2, 0.0)


@pytest.mark.parametrize(("k_db", "x_db"), [(10.0, -3.0), (6.0, -10.0), (None, -10.0)])
def test_notes_reference_probabilities(k_db, x_db):
    """K = 10 dB at -3 dB, K = 6 dB at -10 dB, Rayleigh outage at gamma = 10 dB, x = 0 dB."""
    k = 0.0 if k_db is None else db_to_linear(k_db)
    expected = {10.0: 0.099850, 6.0: 0.016465, None: 0.095163}[k_db]
    power = fading_power(np.random.default_rng(303), N_CDF, k, m=CDF_TERMS)[:, 0]
    assert_binomial(np.mean(power < db_to_linear(x_db)), expected, N_CDF)


# ---------------------------------------------------------------- 3. capacity, 4. BPSK


@pytest.mark.parametrize(("snr_db", "expected"), [(0, 0.86035), (10, 2.90651), (20, 5.88405)])
def test_rayleigh_ergodic_capacity(snr_db, expected):
    snr = db_to_linear(snr_db)
    closed = np.exp(1 / snr) * special.exp1(1 / snr) / np.log(2)
    assert closed == pytest.approx(expected, abs=1e-5)
    power = fading_power(np.random.default_rng(404), N_CDF, 0.0, times=4)
    assert np.mean(np.log2(1 + snr * power)) == pytest.approx(closed, rel=0.01)


@pytest.mark.parametrize(("snr_db", "expected"), [(0, 0.146447), (10, 0.023269)])
def test_bpsk_bit_errors_through_rayleigh_gains(snr_db, expected):
    snr = db_to_linear(snr_db)
    assert 0.5 * (1 - np.sqrt(snr / (1 + snr))) == pytest.approx(expected, abs=1e-6)
    rng = np.random.default_rng(505)
    state = draw_sos(rng, SOS_TERMS, size=N_CDF)
    psi = rng.uniform(0.0, 2 * np.pi * 1e4, size=(N_CDF, 1))
    h = sos_gain_batch(psi, state)[:, 0]
    bits = rng.integers(0, 2, N_CDF)
    noise = (rng.standard_normal(N_CDF) + 1j * rng.standard_normal(N_CDF)) / np.sqrt(2 * snr)
    received = h * (1 - 2 * bits) + noise  # unit-energy BPSK, N0 = 1/snr
    decided = (np.real(np.conj(h) * received) < 0).astype(int)  # coherent detection
    assert_binomial(np.mean(decided != bits), expected, N_CDF)


# ---------------------------------------------------------------- 5. autocorrelation


def ensemble_mean(x):
    """Mean of x over rows (realisations) and columns (time origins), and its standard error
    from the spread of the row means (the rows are independent, the columns are not)."""
    rows = np.mean(x, axis=1)
    return rows.mean(), np.std(rows) / np.sqrt(rows.size)


def test_sos_acf_is_jakes_at_constant_speed():
    rng = np.random.default_rng(606)
    f_d = doppler_hz(10.0, 3.5e9)
    state = draw_sos(rng, SOS_TERMS, size=6000)
    t0 = rng.uniform(0.0, 100.0, size=(6000, 16))
    g0 = sos_gain_batch(2 * np.pi * f_d * t0, state)
    for tau in [0.5e-3, 1e-3, 2e-3, 4e-3, 8e-3]:
        g1 = sos_gain_batch(2 * np.pi * f_d * (t0 + tau), state)
        acf, se = ensemble_mean(g1 * np.conj(g0))  # E[g(t + tau) g*(t)]
        assert 4 * se < 0.02  # the sample is large enough for the notes' tolerance
        assert abs(acf - special.j0(2 * np.pi * f_d * tau)) <= 0.02, tau


def test_speed_changes_warp_time():
    """Piecewise-constant speed with psi accumulated is the constant-speed process run on the
    clock t' = psi / (2 pi f_D'), so its ACF between slots j < k is J0(psi_k - psi_j)."""
    rng = np.random.default_rng(707)
    fc, dt = 2.4e9, 1e-3
    speeds = rng.uniform(2.0, 20.0, size=48)
    psi = np.zeros(speeds.size + 1)
    for k, v in enumerate(speeds):
        psi[k + 1] = advance_psi(psi[k], v, fc, dt)
    state = draw_sos(rng, SOS_TERMS, size=8000)
    g = sos_gain_batch(np.broadcast_to(psi, (8000, psi.size)), state)
    for lag in [1, 2, 4, 8, 16]:
        warped = special.j0(psi[lag:] - psi[:-lag])
        err, se = ensemble_mean(g[:, lag:] * np.conj(g[:, :-lag]) - warped)
        assert 4 * se < 0.02
        assert abs(err) <= 0.02, lag
        # the same lag at a constant mean speed is a different (wrong) prediction
        naive = special.j0(2 * np.pi * doppler_hz(speeds.mean(), fc) * lag * dt)
        assert np.max(np.abs(warped - naive)) > 0.04


# ---------------------------------------------------------------- 6. level crossings


def crossings_and_time_below(envelope, level):
    """Downward crossings of ``level`` and the fraction of samples below it, per row."""
    below = envelope < level
    return np.sum(~below[:, :-1] & below[:, 1:], axis=1), below.mean(axis=1)


LCR_SECONDS, LCR_DT = 50.0, 0.004  # at f_D = 1 Hz: 250 samples per Doppler period


@pytest.fixture(scope="module")
def sos_envelopes():
    """|g| of 400 realisations over 50 Doppler periods each: 20,000 periods in all."""
    rng = np.random.default_rng(808)
    psi = 2 * np.pi * np.arange(0.0, LCR_SECONDS, LCR_DT)
    envelope = np.empty((400, psi.size))
    for i in range(envelope.shape[0]):
        s = draw_sos(rng, SOS_TERMS)
        envelope[i] = np.abs(sos_series(psi, s.cos_a, s.sin_a, s.phi_i, s.phi_q))
    return envelope


@pytest.mark.parametrize(
    ("rho_db", "lcr_ref", "afd_ref"), [(-10.0, 0.71723, 0.13268), (-3.0, 1.07505, 0.36667)]
)
def test_level_crossing_rate_and_fade_duration(sos_envelopes, rho_db, lcr_ref, afd_ref):
    rho = 10 ** (rho_db / 20)  # envelope level relative to r_rms = 1
    assert np.sqrt(2 * np.pi) * rho * np.exp(-(rho**2)) == pytest.approx(lcr_ref, abs=1e-5)
    assert (np.exp(rho**2) - 1) / (rho * np.sqrt(2 * np.pi)) == pytest.approx(afd_ref, abs=1e-5)
    counts, frac_below = crossings_and_time_below(sos_envelopes, rho)
    lcr = counts.sum() / (counts.size * LCR_SECONDS)
    afd = frac_below.sum() * LCR_SECONDS / counts.sum()  # time below per fade
    lcr_se = np.std(counts / LCR_SECONDS) / np.sqrt(counts.size)
    assert 4 * lcr_se / lcr < 0.05
    assert lcr == pytest.approx(lcr_ref, rel=0.05)
    assert afd == pytest.approx(afd_ref, rel=0.05)


# ---------------------------------------------------------------- 7. AR(1), 8. determinism


@njit(cache=True)
def ar1_chains(rho, normals):
    """Chains (rows) of ar1_gain started at the stationary law; normals (R, T, 2)."""
    out = np.empty(normals.shape[:2], dtype=np.complex128)
    for r in range(normals.shape[0]):
        g = iid_gain(normals[r, 0, 0], normals[r, 0, 1])
        out[r, 0] = g
        for k in range(1, normals.shape[1]):
            g = ar1_gain(g, rho, normals[r, k, 0], normals[r, k, 1])
            out[r, k] = g
    return out


@pytest.mark.parametrize("rho", [0.5, 0.9, jakes_acf(doppler_hz(10.0, 2.4e9), 1.5e-3)])
def test_ar1_acf_is_geometric(rho):
    assert rho <= 0.9
    g = ar1_chains(rho, np.random.default_rng(909).standard_normal((500, 2000, 2)))
    assert abs(np.mean(np.abs(g) ** 2) - 1) <= 4 * np.sqrt((1 + rho**2) / (1 - rho**2) / g.size)
    for lag in [1, 2, 3, 5, 10]:
        acf, se = ensemble_mean(g[:, lag:] * np.conj(g[:, :-lag]))
        assert 4 * se < 0.02
        assert abs(acf - rho**lag) <= 0.02, lag


def run_slots(state, psi, g_ar, rng, slots, fc=3.5e9, dt=0.5):
    """A caller's per-slot loop: speed from ``rng``, SoS and AR(1) gains, Rician at 15 dB."""
    out = []
    for _ in range(slots):
        speed, z_re, z_im = rng.uniform(0.0, 20.0), rng.standard_normal(), rng.standard_normal()
        psi = advance_psi(psi, speed, fc, dt)
        g = sos_gain(psi, state.cos_a, state.sin_a, state.phi_i, state.phi_q)
        g_ar = ar1_gain(g_ar, jakes_acf(doppler_hz(speed, fc), dt), z_re, z_im)
        k = db_to_linear(15.0)
        out += [rician_gain(k, psi, state.los_cos_theta0, state.los_phi0, g), g_ar]
    return np.array(out), psi, g_ar


def start(seed):
    rng = np.random.default_rng(seed)
    state = draw_sos(rng, SOS_TERMS)
    return state, 0.0, iid_gain(rng.standard_normal(), rng.standard_normal()), rng


def test_same_seed_same_gains_and_snapshots_resume_bit_for_bit():
    first, _, _ = run_slots(*start(42), slots=200)
    again, _, _ = run_slots(*start(42), slots=200)
    other, _, _ = run_slots(*start(43), slots=200)
    assert np.array_equal(first, again)
    assert not np.any(first == other)
    state, psi, g_ar, rng = start(42)
    head, psi, g_ar = run_slots(state, psi, g_ar, rng, slots=120)
    snapshot = copy.deepcopy((state, psi, g_ar, rng.bit_generator.state))
    tail, _, _ = run_slots(state, psi, g_ar, rng, slots=80)
    state2, psi2, g_ar2, rng_state = snapshot
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = rng_state
    resumed, _, _ = run_slots(state2, psi2, g_ar2, rng2, slots=80)
    assert np.array_equal(np.concatenate([head, tail]), first)
    assert np.array_equal(resumed, tail)
