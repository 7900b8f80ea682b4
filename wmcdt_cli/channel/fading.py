"""Small-scale fading of the UAV uplink: sum-of-sinusoids Rayleigh, Rician LoS, AR(1), i.i.d.

Block fading: one complex gain h per packet, E|h|^2 = 1 (notes/channel.md sections 3 and 7).
Time enters only through the Doppler phase integral

    psi(t) = int_0^t 2 pi f_D(s) ds,    f_D = v fc / c,

which the caller accumulates slot by slot (``advance_psi``), so a speed that changes between
slots stretches the fading's time axis instead of jumping to an unrelated waveform. Keep psi
unwrapped: the sinusoids' frequencies are not integer multiples of 2 pi, so psi mod 2 pi gives
a different gain.

Per-episode state is drawn once with ``draw_sos``; the per-slot functions are numba scalar
kernels that take every random number as an argument, so the episode's ``np.random.Generator``
stays with the caller and a snapshot is (SosState, psi, previous AR(1) gain, RNG state).
The kernels have no default arguments: numba's dispatcher takes ~17 us, not ~0.2 us, to
call one from Python with an argument left out. Each ``*_batch`` function is the NumPy form
of the kernels for many realisations at once, for tests and offline analysis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

SPEED_OF_LIGHT_MPS = 299_792_458.0
# Zheng & Xiao's M. The marginal is a sum of M arcsine terms per quadrature, not Gaussian:
# E|g|^4 = 2 - 3/(4M), and at M = 16 the power CDF is up to ~0.006 off Rayleigh's (~1/M).
SOS_TERMS = 16
K_CONST_DB = 15.0  # TR 36.777 Alt 3, LoS UAV links
K_ELEV_K0 = 1.0  # linear K at 0 rad elevation (Azari et al. 2018 form; see k_elevation)
K_ELEV_K90 = 15.0  # linear K at 90 deg elevation


@dataclass(frozen=True, eq=False)
class SosState:
    """One episode's sum-of-sinusoids draw (``draw_sos``); constant for the whole episode.

    ``cos_a``, ``sin_a``: cos and sin of the arrival angles alpha_n; ``phi_i``, ``phi_q``: the
    in-phase and quadrature phases phi_n, phi'_n; all shape (M,), or (N, M) for N realisations.
    ``los_cos_theta0``: cos of the LoS arrival angle relative to the direction of motion;
    ``los_phi0``: the LoS phase; both scalars, or shape (N,).
    """

    cos_a: np.ndarray
    sin_a: np.ndarray
    phi_i: np.ndarray
    phi_q: np.ndarray
    los_cos_theta0: float | np.ndarray
    los_phi0: float | np.ndarray


def draw_sos(rng: np.random.Generator, m: int = SOS_TERMS, size: int | None = None) -> SosState:
    """Draw theta, phi_n, phi'_n, theta0, phi0 ~ U[-pi, pi) (Zheng & Xiao 2002).

    alpha_n = (2 pi n - pi + theta) / (4M), n = 1..M. ``size=None`` gives one realisation
    (arrays of shape (M,), scalar LoS fields); ``size=N`` gives N independent ones. The draw
    order (theta, phi, phi', theta0, phi0) is part of the seeding contract.
    """
    shape = () if size is None else (size,)
    theta = rng.uniform(-np.pi, np.pi, size=shape + (1,))
    phi_i = rng.uniform(-np.pi, np.pi, size=shape + (m,))
    phi_q = rng.uniform(-np.pi, np.pi, size=shape + (m,))
    theta0 = rng.uniform(-np.pi, np.pi, size=shape)
    phi0 = rng.uniform(-np.pi, np.pi, size=shape)
    alpha = (2.0 * np.pi * np.arange(1, m + 1) - np.pi + theta) / (4.0 * m)
    if size is None:
        theta0, phi0 = float(theta0), float(phi0)
    return SosState(np.cos(alpha), np.sin(alpha), phi_i, phi_q, np.cos(theta0), phi0)


# ---------------------------------------------------------------- Doppler and correlation


@njit(cache=True)
def doppler_hz(speed_mps: float, fc_hz: float) -> float:
    """Maximum Doppler shift f_D = v fc / c (notes section 3)."""
    return speed_mps * fc_hz / SPEED_OF_LIGHT_MPS


@njit(cache=True)
def advance_psi(psi: float, speed_mps: float, fc_hz: float, dt_s: float) -> float:
    """psi + 2 pi f_D dt: the Doppler phase integral over a slot at constant speed."""
    return psi + 2.0 * math.pi * doppler_hz(speed_mps, fc_hz) * dt_s


# Abramowitz & Stegun 9.4.1 and 9.4.3, highest power first (for Horner's rule).
_J0_SMALL = (0.0002100, -0.0039444, 0.0444479, -0.3163866, 1.2656208, -2.2499997, 1.0)
_J0_F0 = (0.00014476, -0.00072805, 0.00137237, -0.00009512, -0.00552740, -0.00000077, 0.79788456)
_J0_T0 = (0.00013558, -0.00029333, -0.00054125, 0.00262573, -0.00003954, -0.04166397, -0.78539816)


@njit(cache=True)
def _horner(y, coefficients):
    acc = 0.0
    for c in coefficients:
        acc = acc * y + c
    return acc


@njit(cache=True)
def bessel_j0(x: float) -> float:
    """J0(x) by Abramowitz & Stegun 9.4.1 (|x| <= 3, polynomial in (x/3)^2) and 9.4.3
    (|x| > 3, x^-1/2 f0 cos(x + t0), f0 and t0 polynomials in 3/x); |error| < 1e-7.

    Written out because scipy.special.j0 cannot be called from a cached numba kernel.
    """
    x = abs(x)
    if x <= 3.0:
        return _horner((x / 3.0) ** 2, _J0_SMALL)
    y = 3.0 / x
    return _horner(y, _J0_F0) * math.cos(x + _horner(y, _J0_T0)) / math.sqrt(x)


@njit(cache=True)
def jakes_acf(f_d: float, tau: float) -> float:
    """Clarke/Jakes autocorrelation E[g(t + tau) g*(t)] = J0(2 pi f_D tau) (notes section 3)."""
    return bessel_j0(2.0 * math.pi * f_d * tau)


# ---------------------------------------------------------------- per-slot gain kernels


@njit(cache=True)
def sos_gain(psi, cos_a, sin_a, phi_i, phi_q) -> complex:
    """Zheng & Xiao (2002) Rayleigh gain at Doppler phase psi:

        g = M^-1/2 [sum_n cos(psi cos a_n + phi_n) + j sum_n cos(psi sin a_n + phi'_n)].

    E|g|^2 = 1 over the draw; at constant speed psi = 2 pi f_D t.
    """
    re = 0.0
    im = 0.0
    for n in range(cos_a.shape[0]):
        re += math.cos(psi * cos_a[n] + phi_i[n])
        im += math.cos(psi * sin_a[n] + phi_q[n])
    scale = 1.0 / math.sqrt(cos_a.shape[0])
    return complex(re * scale, im * scale)


@njit(cache=True)
def rician_gain(k_linear, psi, los_cos_theta0, los_phi0, g) -> complex:
    """h = sqrt(K/(K+1)) e^{j(psi cos theta0 + phi0)} + sqrt(1/(K+1)) g (notes section 3).

    E|h|^2 = 1 when E|g|^2 = 1; K = 0 returns g (Rayleigh). If the LoS angle theta0 changes
    along the track, accumulate the LoS phase separately and pass it as psi with cos theta0 = 1.
    """
    a = math.sqrt(k_linear / (k_linear + 1.0))
    b = math.sqrt(1.0 / (k_linear + 1.0))
    los = psi * los_cos_theta0 + los_phi0
    return complex(a * math.cos(los) + b * g.real, a * math.sin(los) + b * g.imag)


@njit(cache=True)
def iid_gain(z_re, z_im) -> complex:
    """g ~ CN(0, 1) from two standard normal draws: g = (z_re + j z_im) / sqrt 2."""
    return complex(z_re, z_im) * math.sqrt(0.5)


@njit(cache=True)
def ar1_gain(g_prev, rho, z_re, z_im) -> complex:
    """g_k = rho g_{k-1} + sqrt(1 - rho^2) w_k, w_k = (z_re + j z_im) / sqrt 2 ~ CN(0, 1).

    Stationary at CN(0, 1) if g_0 = iid_gain(...); its ACF is rho^m, not J0 at lag m
    (notes section 3). rho = jakes_acf(f_D, dt) may be negative.
    """
    return rho * g_prev + math.sqrt(1.0 - rho * rho) * iid_gain(z_re, z_im)


@njit(cache=True)
def sos_series(psi, cos_a, sin_a, phi_i, phi_q) -> np.ndarray:
    """sos_gain of one realisation at every phase of the 1-D array psi."""
    out = np.empty(psi.shape[0], dtype=np.complex128)
    for k in range(psi.shape[0]):
        out[k] = sos_gain(psi[k], cos_a, sin_a, phi_i, phi_q)
    return out


def sos_gain_batch(psi: np.ndarray, state: SosState) -> np.ndarray:
    """sos_gain for N realisations at once: state arrays (N, M), psi (N, T) -> g (N, T)."""
    psi = np.ascontiguousarray(psi, dtype=np.float64)
    return _sos_rows(psi, state.cos_a, state.sin_a, state.phi_i, state.phi_q)


@njit(cache=True)
def _sos_rows(psi, cos_a, sin_a, phi_i, phi_q):
    # a compiled loop: NumPy's (N, T, M) temporaries cost ~10x more at N = 1e5
    out = np.empty(psi.shape, dtype=np.complex128)
    for i in range(psi.shape[0]):
        out[i] = sos_series(psi[i], cos_a[i], sin_a[i], phi_i[i], phi_q[i])
    return out


def rician_gain_batch(k_linear, psi: np.ndarray, state: SosState, g: np.ndarray) -> np.ndarray:
    """rician_gain in NumPy for N realisations: psi and g (N, T), LoS fields of ``state`` (N,)."""
    los = psi * state.los_cos_theta0[:, None] + state.los_phi0[:, None]
    a = np.sqrt(k_linear / (k_linear + 1.0))
    return a * np.exp(1j * los) + np.sqrt(1.0 / (k_linear + 1.0)) * g


# ---------------------------------------------------------------- Rician K-factor models


@njit(cache=True)
def db_to_linear(x_db: float) -> float:
    """10^(x/10)."""
    return 10.0 ** (x_db / 10.0)


@njit(cache=True)
def k_uma_av_db(height_m: float, z: float) -> float:
    """TR 36.777 Alt 2 UMa-AV K-factor in dB: mu + z sigma, with

        mu = 4.217 log10 h + 5.787,   sigma = 8.158 e^{0.0046 h}   (h in m; notes section 3).

    z = 0 is the mean-only model (13.3 dB at 60 m); for the random model draw z ~ N(0, 1) once
    per episode and keep it while the height changes, so K moves with h instead of jumping.
    """
    mu = 4.217 * math.log10(height_m) + 5.787
    sigma = 8.158 * math.exp(0.0046 * height_m)
    return mu + z * sigma


def draw_k_uma_av_db(rng: np.random.Generator, height_m: float) -> float:
    """One TR 36.777 Alt 2 K-factor draw (dB) at ``height_m``: k_uma_av_db(h, z), z ~ N(0, 1)."""
    return k_uma_av_db(height_m, rng.standard_normal())


@njit(cache=True)
def k_elevation(theta_rad: float, k0: float, k90: float) -> float:
    """Elevation-dependent linear K(theta) = K0 e^{a2 theta}, a2 = (2/pi) ln(K90/K0).

    Attributed to Azari et al. (IEEE TCOM 2018, arXiv:1705.02877) in the notes, which say this
    form was not checked against the paper. theta in rad, 0 (horizon) to pi/2 (overhead);
    K0 and K90 are linear (defaults K_ELEV_K0 = 1, K_ELEV_K90 = 15; 15 is 11.8 dB, not
    TR 36.777's 15 dB).
    """
    return k0 * math.exp(2.0 / math.pi * math.log(k90 / k0) * theta_rad)
