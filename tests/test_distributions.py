"""Tests of the truncated normal (sdab_verify.distributions): the hard support guarantee for extreme
parameters, accuracy against scipy and mpmath, implicit-reparameterization gradients against finite
differences, and a planted broken sampler that the sampling check must catch.

References and stated tolerances
--------------------------------
* scipy.stats.truncnorm (1.17) is used where it is accurate: quantiles and log-density in the
  moderate regime, mean/variance for |μ| <= 3, σ in [0.2, 30] (there scipy agrees with mpmath to
  2e-13 absolute / 3e-11 relative), entropy for |μ| <= 1 only -- scipy's entropy is wrong in the
  left tail (0.76 nats at μ = -2.75, σ = 0.217, checked against mpmath), and its moments overflow
  deep in either tail (mean -3.9e49 at μ = 1e3, σ = 1e-6).
* mpmath at 80 digits is the reference everywhere else (closed forms, exact in that precision).
* Sample moments: |mean_n - mean| <= 5 sd/√n and |var_n - var| <= 5 sqrt((μ4 - var²)/n) (5 standard
  errors, fixed seeds, so a failure is a real discrepancy, not bad luck).
"""

from __future__ import annotations

import math

import mpmath as mp
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy import stats

from sdab_verify import distributions as D
from sdab_verify.distributions import TruncatedNormal

FAST = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None, max_examples=150)
MODEST = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None, max_examples=20)
DTYPES = (torch.float32, torch.float64)

# Deep-tail, narrow, wide and boundary cases that every regime of the implementation must handle.
EXTREME = [
    (1e3, 1e-6),
    (-1e3, 1e-6),
    (1e3, 1e3),
    (-1e3, 1e3),
    (1e3, 10.0),
    (-1e3, 1e-3),
    (3.0, 0.1),
    (-3.0, 0.1),
    (1.0, 1e-6),
    (-1.0, 1e-6),
    (1.0 + 1e-7, 1e-6),
    (0.0, 1e-6),
    (0.0, 1e3),
    (40.0, 1.0),
    (2.0, 0.01),
    (0.999, 1e-3),
    (1e3, 40.0),
    (5.0, 1.0),
]


# ---------------------------------------------------------------------------------------------
# strategies and references
# ---------------------------------------------------------------------------------------------
def _locs() -> st.SearchStrategy[float]:
    return st.one_of(
        st.sampled_from([0.0, 1.0, -1.0, 1e3, -1e3, 3.0, -3.0, 1.0 + 1e-7, -1.0 - 1e-7]),
        st.floats(-1e3, 1e3, allow_nan=False),
        st.floats(-2.0, 2.0, allow_nan=False),
    )


def _scales() -> st.SearchStrategy[float]:
    return st.one_of(st.sampled_from([1e-6, 1e3, 1.0, 1e-3]), st.floats(-6.0, 3.0).map(lambda e: 10.0**e))


def _tensor(v: float, dtype: torch.dtype) -> torch.Tensor:
    return torch.tensor(v, dtype=dtype)


def _dist(mu: float, sigma: float, dtype: torch.dtype = torch.float64, **kw) -> TruncatedNormal:
    return TruncatedNormal(_tensor(mu, dtype), _tensor(sigma, dtype), **kw)


def _mp_ref(mu: float, sigma: float, low: float = -1.0, high: float = 1.0) -> dict[str, mp.mpf]:
    """Mean, variance, entropy, Z of the truncated normal by closed forms in 80-digit arithmetic."""
    with mp.workdps(80):
        m, s = mp.mpf(mu), mp.mpf(sigma)
        a, b = (low - m) / s, (high - m) / s
        z = mp.ncdf(-a) - mp.ncdf(-b) if a > 0 else mp.ncdf(b) - mp.ncdf(a)
        pa, pb = mp.npdf(a), mp.npdf(b)
        m1, m2 = (pa - pb) / z, 1 + (a * pa - b * pb) / z
        return {
            "mean": m + s * m1,
            "var": s * s * (m2 - m1 * m1),
            "entropy": mp.log(mp.sqrt(2 * mp.pi * mp.e) * s * z) + (a * pa - b * pb) / (2 * z),
            "z": z,
        }


def _mp_cdf(x, mu, sigma, low: float = -1.0, high: float = 1.0) -> mp.mpf:  # noqa: ANN001
    """CDF in the *current* mpmath precision (callers set it: 80 digits or more)."""
    m, s = mp.mpf(mu), mp.mpf(sigma)
    a, b, xi = (low - m) / s, (high - m) / s, (mp.mpf(x) - m) / s
    if a > 0:
        return (mp.ncdf(-a) - mp.ncdf(-xi)) / (mp.ncdf(-a) - mp.ncdf(-b))
    return (mp.ncdf(xi) - mp.ncdf(a)) / (mp.ncdf(b) - mp.ncdf(a))


def _mp_pdf(x, mu, sigma) -> mp.mpf:  # noqa: ANN001
    m, s = mp.mpf(mu), mp.mpf(sigma)
    a, b, xi = (-1 - m) / s, (1 - m) / s, (mp.mpf(x) - m) / s
    z = mp.ncdf(-a) - mp.ncdf(-b) if a > 0 else mp.ncdf(b) - mp.ncdf(a)
    return mp.npdf(xi) / (s * z)


def _scipy(mu: float, sigma: float):  # noqa: ANN202
    return stats.truncnorm((-1.0 - mu) / sigma, (1.0 - mu) / sigma, loc=mu, scale=sigma)


# ---------------------------------------------------------------------------------------------
# The sampling check (used on the real sampler and on a planted broken one)
# ---------------------------------------------------------------------------------------------
def sampler_problems(sample_fn, mu: float, sigma: float, dtype: torch.dtype, n: int = 4000, seed: int = 0) -> list[str]:
    """What is wrong with ``sample_fn(mu_tensor, sigma_tensor, n) -> samples``; [] if nothing.

    Checks finiteness, the support [-1, 1] in the dtype, and the distribution: the Kolmogorov-Smirnov
    distance to scipy's CDF must be below 1.95/√n (α = 0.001), allowing for the dtype's rounding of
    the samples. (scipy's *CDF* is accurate for these cases -- ``test_scipy_cdf_is_a_valid_reference``.)
    """
    torch.manual_seed(seed)
    x = sample_fn(_tensor(mu, dtype), _tensor(sigma, dtype), n)
    problems = []
    if x.dtype != dtype:
        problems.append(f"dtype {x.dtype} != {dtype}")
    if not bool(torch.isfinite(x).all()):
        problems.append(f"{int((~torch.isfinite(x)).sum())} non-finite samples")
    finite = x[torch.isfinite(x)]
    if bool(((finite < -1) | (finite > 1)).any()):
        problems.append("samples outside [-1, 1]")
    if problems:
        return problems
    xs = np.sort(x.double().numpy())
    # Rounding to the dtype moves a sample by <= ulp/2; take the reference CDF at the rounding edges.
    ulp = float(torch.finfo(dtype).eps) * np.maximum(np.abs(xs), 1e-30)
    ref = _scipy(mu, sigma)
    cdf_hi, cdf_lo = ref.cdf(np.minimum(xs + ulp, 1.0)), ref.cdf(np.maximum(xs - ulp, -1.0))
    ranks = np.arange(1, n + 1) / n
    ks = max(float(np.max(ranks - cdf_hi)), float(np.max(cdf_lo - (ranks - 1.0 / n))), 0.0)
    if ks > 1.95 / math.sqrt(n):
        problems.append(f"KS distance {ks:.3g} > {1.95 / math.sqrt(n):.3g}: wrong distribution")
    return problems


def _real_sampler(mu: torch.Tensor, sigma: torch.Tensor, n: int) -> torch.Tensor:
    return TruncatedNormal(mu, sigma).sample((n,))


def _naive_sampler(mu: torch.Tensor, sigma: torch.Tensor, n: int) -> torch.Tensor:
    """Textbook inverse CDF in the parameters' dtype: no log space, no tail symmetry, no clamp."""
    a, b = (-1.0 - mu) / sigma, (1.0 - mu) / sigma
    u = torch.rand(n, dtype=mu.dtype)
    pa, pb = torch.special.ndtr(a), torch.special.ndtr(b)
    return mu + sigma * torch.special.ndtri(pa + u * (pb - pa))


def _naive_clamped_sampler(mu: torch.Tensor, sigma: torch.Tensor, n: int) -> torch.Tensor:
    """The same, clamped into [-1, 1] (finite and in bounds, but the distribution is wrong)."""
    return torch.nan_to_num(_naive_sampler(mu, sigma, n), nan=0.0).clamp(-1.0, 1.0)


TAIL_CASES = [(3.0, 0.1), (-3.0, 0.1), (1e3, 10.0), (40.0, 1.0), (1.0 + 1e-7, 1e-6), (1e3, 1e3)]


@pytest.mark.parametrize("dtype", DTYPES)
@pytest.mark.parametrize("mu,sigma", TAIL_CASES + [(0.0, 1.0), (0.3, 0.05), (0.0, 1e3)])
def test_real_sampler_passes_the_sampling_check(mu: float, sigma: float, dtype: torch.dtype) -> None:
    assert sampler_problems(_real_sampler, mu, sigma, dtype, n=2000) == []


@pytest.mark.parametrize("mu,sigma", [(3.0, 0.1), (1e3, 10.0), (40.0, 1.0)])
def test_planted_naive_sampler_is_caught(mu: float, sigma: float) -> None:
    """Without tail handling, float32 Φ underflows: inf/NaN samples, or (clamped) all at -1."""
    problems = sampler_problems(_naive_sampler, mu, sigma, torch.float32, n=1500)
    assert problems and any("non-finite" in p or "outside" in p for p in problems)
    clamped = sampler_problems(_naive_clamped_sampler, mu, sigma, torch.float32, n=1500)
    assert clamped and "wrong distribution" in clamped[0]


def test_scipy_cdf_is_a_valid_reference() -> None:
    for mu, sigma in TAIL_CASES + [(0.0, 1.0), (0.3, 0.05), (0.0, 1e3)]:
        ref = _scipy(mu, sigma)
        xs = ref.ppf([0.01, 0.5, 0.99])
        with mp.workdps(80):
            assert max(abs(ref.cdf(x) - float(_mp_cdf(x, mu, sigma))) for x in xs) < 1e-10


def test_the_tail_regimes_are_exercised() -> None:
    """The cases above really are one-sided (interval entirely on one side of μ), several deep."""
    regimes = []
    for mu, sigma in TAIL_CASES:
        alpha, beta = (-1 - mu) / sigma, (1 - mu) / sigma
        assert beta < 0 or alpha > 0
        regimes.append(max(-beta, alpha))
    assert max(regimes) > D._SERIES_FROM and min(regimes) < 1.0  # deep and shallow tails both


# ---------------------------------------------------------------------------------------------
# The hard guarantee
# ---------------------------------------------------------------------------------------------
@FAST
@given(mu=_locs(), sigma=_scales(), dtype=st.sampled_from(DTYPES), seed=st.integers(0, 2**31 - 1))
def test_samples_are_finite_and_inside_for_extreme_parameters(mu: float, sigma: float, dtype, seed: int) -> None:
    torch.manual_seed(seed)
    loc = _tensor(mu, dtype).requires_grad_()
    scale = _tensor(sigma, dtype).requires_grad_()
    d = TruncatedNormal(loc, scale)
    x = d.rsample((64,))
    assert x.dtype == dtype and x.shape == (64,)
    assert bool(torch.isfinite(x).all())
    assert bool(((x >= -1) & (x <= 1)).all())
    x.sum().backward()  # implicit gradients are finite too
    assert math.isfinite(float(loc.grad)) and math.isfinite(float(scale.grad))
    assert bool(((d.sample((16,)) >= -1) & (d.sample((16,)) <= 1)).all())


@FAST
@given(mu=_locs(), sigma=_scales(), dtype=st.sampled_from(DTYPES), u=st.floats(0.0, 1.0))
def test_icdf_is_inside_and_log_prob_finite_on_the_support(mu: float, sigma: float, dtype, u: float) -> None:
    d = _dist(mu, sigma, dtype)
    x = d.icdf(torch.tensor([0.0, u, 1.0], dtype=torch.float64))
    assert bool(((x >= -1) & (x <= 1)).all()) and x.dtype == dtype
    points = torch.cat([x, torch.tensor([-1.0, 0.0, 1.0, -0.5, 0.999], dtype=dtype)])
    lp = d.log_prob(points)
    assert bool(torch.isfinite(lp).all()), (mu, sigma, points, lp)
    assert float(d.mode) == min(max(mu, -1.0), 1.0) or dtype == torch.float32


def test_outside_the_support_is_minus_inf_or_refused() -> None:
    d = TruncatedNormal(torch.tensor(0.2), torch.tensor(0.5), validate_args=False)
    assert torch.equal(d.log_prob(torch.tensor([-1.5, 1.0001])), torch.tensor([-math.inf, -math.inf]))
    with pytest.raises(ValueError):
        TruncatedNormal(torch.tensor(0.2), torch.tensor(0.5), validate_args=True).log_prob(torch.tensor(2.0))


@pytest.mark.parametrize("low,high", [(1.0, -1.0), (0.5, 0.5), (-math.inf, 1.0), (math.nan, 1.0)])
def test_bad_bounds_are_refused(low: float, high: float) -> None:
    with pytest.raises(ValueError, match="finite low < high"):
        TruncatedNormal(torch.tensor(0.0), torch.tensor(1.0), low, high)


@pytest.mark.parametrize("loc,scale", [(math.nan, 1.0), (0.0, 0.0), (0.0, -1.0), (math.inf, 1.0)])
def test_bad_parameters_are_refused_with_validation(loc: float, scale: float) -> None:
    with pytest.raises(ValueError):
        TruncatedNormal(torch.tensor(loc), torch.tensor(scale), validate_args=True)


def test_bounds_are_rounded_inward_in_the_dtype() -> None:
    """float32(0.7) < 0.7 and float32(1.1) > 1.1: rounding to nearest would move both bounds outward.
    Samples piled at the bounds (loc far outside) must still lie in [0.7, 1.1] exactly."""
    assert float(np.float32(0.7)) < 0.7 and float(np.float32(1.1)) > 1.1
    for loc in (-50.0, 50.0):
        d = TruncatedNormal(torch.full((2000,), loc), torch.full((2000,), 0.01), 0.7, 1.1)
        x = d.sample().double()
        assert float(x.min()) >= 0.7 and float(x.max()) <= 1.1
    assert d.low >= 0.7 and d.high <= 1.1
    t = TruncatedNormal(torch.zeros(3), torch.ones(3), torch.full((3,), 0.7, dtype=torch.float64), 1.1)
    assert bool((t.low >= 0.7).all()) and bool((t.high.double() <= 1.1).all())


def test_tensor_bounds_match_scalar_bounds() -> None:
    loc = torch.tensor([0.3, -2.0, 5.0], dtype=torch.float64)
    scale = torch.tensor([0.5, 0.3, 2.0], dtype=torch.float64)
    low = torch.tensor([-1.0, -1.5, 0.0], dtype=torch.float64)
    high = torch.tensor([1.0, -1.0, 4.0], dtype=torch.float64)
    d = TruncatedNormal(loc, scale, low, high)
    x = d.sample((500,))
    assert bool(((x >= low) & (x <= high)).all())
    lp = d.log_prob(x)
    for i in range(3):
        one = TruncatedNormal(loc[i], scale[i], float(low[i]), float(high[i]))
        torch.testing.assert_close(lp[:, i], one.log_prob(x[:, i]))
        torch.testing.assert_close(d.mean[i], one.mean)


# ---------------------------------------------------------------------------------------------
# Accuracy: quantiles, density, moments
# ---------------------------------------------------------------------------------------------
@FAST
@given(mu=st.floats(-4.0, 4.0), sigma=st.floats(-1.0, 1.5).map(lambda e: 10.0**e), u=st.floats(1e-6, 1 - 1e-6))
def test_icdf_cdf_log_prob_match_scipy(mu: float, sigma: float, u: float) -> None:
    d, ref = _dist(mu, sigma), _scipy(mu, sigma)
    x = float(d.icdf(torch.tensor(u, dtype=torch.float64)))
    assert abs(x - ref.ppf(u)) <= 1e-9 * (1.0 + float(ref.std()) * 10)
    assert abs(float(d.cdf(torch.tensor(x, dtype=torch.float64))) - u) <= 1e-9
    assert float(d.log_prob(torch.tensor(x, dtype=torch.float64))) == pytest.approx(ref.logpdf(x), rel=1e-9, abs=1e-9)


@pytest.mark.parametrize("mu,sigma", EXTREME)
def test_icdf_matches_mpmath_in_every_regime(mu: float, sigma: float) -> None:
    """x = F⁻¹(u) to within 1e-9 standard deviations plus 4 ulp of 1: |F(x) - u| <= f(x)·tol."""
    d = _dist(mu, sigma)
    tol_x = 1e-9 * float(mp.sqrt(_mp_ref(mu, sigma)["var"])) + 4 * np.finfo(np.float64).eps
    for u in (1e-9, 0.3, 1 - 1e-9):
        x = float(d.icdf(torch.tensor(u, dtype=torch.float64)))
        with mp.workdps(80):
            # F is monotone: u must lie between F(x - tol) and F(x + tol).
            lo, hi = _mp_cdf(max(x - tol_x, -1.0), mu, sigma), _mp_cdf(min(x + tol_x, 1.0), mu, sigma)
            assert lo <= u <= hi, (u, x, float(lo), float(hi))


@pytest.mark.parametrize("mu,sigma", EXTREME)
def test_log_prob_and_cdf_match_mpmath_in_every_regime(mu: float, sigma: float) -> None:
    d = _dist(mu, sigma)
    xs = d.icdf(torch.tensor([1e-6, 0.5, 1 - 1e-6], dtype=torch.float64))
    xs = torch.cat([xs, torch.tensor([-1.0, 1.0, 0.0], dtype=torch.float64)])
    lp, cdf = d.log_prob(xs), d.cdf(xs)
    z = _mp_ref(mu, sigma)["z"]
    for x, got_lp, got_cdf in zip(xs.tolist(), lp.tolist(), cdf.tolist()):
        with mp.workdps(80):
            want = -(((mp.mpf(x) - mu) / sigma) ** 2) / 2 - mp.log(mp.sqrt(2 * mp.pi) * sigma) - mp.log(z)
            want_cdf = _mp_cdf(x, mu, sigma)
        assert got_lp == pytest.approx(float(want), rel=1e-12, abs=1e-9), x
        assert abs(got_cdf - float(want_cdf)) <= 1e-12


@pytest.mark.parametrize("mu,sigma", EXTREME)
def test_moments_match_mpmath_in_every_regime(mu: float, sigma: float) -> None:
    """mean to 1e-13 (absolute; |mean| <= 1), variance to 1e-9 relative, entropy to 1e-12 absolute."""
    d, ref = _dist(mu, sigma), _mp_ref(mu, sigma)
    assert abs(float(d.mean) - float(ref["mean"])) <= 1e-13
    assert float(d.variance) == pytest.approx(float(ref["var"]), rel=1e-9)
    assert abs(float(d.entropy()) - float(ref["entropy"])) <= 1e-12


@FAST
@given(mu=st.floats(-3.0, 3.0), sigma=st.floats(math.log10(0.2), math.log10(30.0)).map(lambda e: 10.0**e))
def test_mean_and_variance_match_scipy(mu: float, sigma: float) -> None:
    d, ref = _dist(mu, sigma), _scipy(mu, sigma)
    assert abs(float(d.mean) - ref.mean()) <= 1e-11
    assert float(d.variance) == pytest.approx(ref.var(), rel=1e-9)


@FAST
@given(mu=st.floats(-1.0, 1.0), sigma=st.floats(-2.0, 3.0).map(lambda e: 10.0**e))
def test_entropy_matches_scipy_in_the_centre(mu: float, sigma: float) -> None:
    assert float(_dist(mu, sigma).entropy()) == pytest.approx(_scipy(mu, sigma).entropy(), abs=1e-10)


@settings(MODEST, derandomize=True)  # statistical test: the same draws every run
@given(
    mu=st.floats(-3.0, 3.0),
    sigma=st.floats(math.log10(0.05), math.log10(30.0)).map(lambda e: 10.0**e),
    dtype=st.sampled_from(DTYPES),
    seed=st.integers(0, 1000),
)
def test_sample_mean_and_variance_match_scipy(mu: float, sigma: float, dtype, seed: int) -> None:
    n = 20_000
    torch.manual_seed(seed)
    x = _dist(mu, sigma, dtype).sample((n,)).double().numpy()
    mean, var, kurt = (float(v) for v in _scipy(mu, sigma).stats(moments="mvk"))
    mu4 = (kurt + 3.0) * var * var
    assert abs(x.mean() - mean) <= 5 * math.sqrt(var / n) + 1e-7
    assert abs(x.var() - var) <= 5 * math.sqrt(max(mu4 - var * var, 0.0) / n) + 1e-7


@pytest.mark.parametrize("mu,sigma", EXTREME)
def test_sample_moments_and_entropy_match_the_analytic_ones_in_every_regime(mu: float, sigma: float) -> None:
    """Samples vs the (mpmath-checked) analytic moments; entropy vs -mean log p (5 std errors)."""
    n = 20_000
    torch.manual_seed(1)
    d = _dist(mu, sigma)
    x = d.sample((n,))
    mean, var = float(d.mean), float(d.variance)
    assert abs(float(x.mean()) - mean) <= 5 * math.sqrt(var / n) + 4e-16
    assert float(x.var()) == pytest.approx(var, rel=0.1, abs=1e-30)
    neg_lp = -d.log_prob(x)
    assert abs(float(neg_lp.mean()) - float(d.entropy())) <= 5 * float(neg_lp.std()) / math.sqrt(n) + 1e-9


def test_mills_excess_matches_mpmath() -> None:
    z = torch.tensor([0.0, 1e-3, 0.5, 1.0, 3.0, 5.999, 6.0, 8.0, 30.0, 1e3, 1e6, 1e9], dtype=torch.float64)
    got = D._mills_excess(z)
    with mp.workdps(50):
        for zi, gi in zip(z.tolist(), got.tolist()):
            zi = mp.mpf(zi)
            want = mp.npdf(zi) / mp.ncdf(-zi) - zi
            assert gi == pytest.approx(float(want), rel=2e-14)


# ---------------------------------------------------------------------------------------------
# Gradients
# ---------------------------------------------------------------------------------------------
def _sample_at_seed(mu: float, sigma: float, seed: int, n: int) -> torch.Tensor:
    torch.manual_seed(seed)
    return _dist(mu, sigma).rsample((n,))


@MODEST
@given(
    mu=st.floats(-6.0, 6.0),
    sigma=st.floats(math.log10(0.05), math.log10(20.0)).map(lambda e: 10.0**e),
    seed=st.integers(0, 1000),
)
def test_rsample_gradients_match_finite_differences(mu: float, sigma: float, seed: int) -> None:
    """Same seed = same uniforms, so central differences of x(μ, σ) at fixed u (float64)."""
    n = 16
    loc = torch.tensor(mu, dtype=torch.float64, requires_grad=True)
    scale = torch.tensor(sigma, dtype=torch.float64, requires_grad=True)
    torch.manual_seed(seed)
    x = TruncatedNormal(loc, scale).rsample((n,))
    h_mu, h_sigma = 1e-6 * max(sigma, 1.0), 1e-6 * sigma
    fd_mu = (_sample_at_seed(mu + h_mu, sigma, seed, n) - _sample_at_seed(mu - h_mu, sigma, seed, n)) / (2 * h_mu)
    fd_sigma = _sample_at_seed(mu, sigma + h_sigma, seed, n) - _sample_at_seed(mu, sigma - h_sigma, seed, n)
    fd_sigma = fd_sigma / (2 * h_sigma)
    for i in range(n):
        g_mu, g_sigma = torch.autograd.grad(x[i], (loc, scale), retain_graph=True)
        assert float(g_mu) == pytest.approx(float(fd_mu[i]), abs=1e-6 * (1 + abs(float(fd_mu[i]))))
        assert float(g_sigma) == pytest.approx(float(fd_sigma[i]), abs=1e-6 * (1 + abs(float(fd_sigma[i]))))


@MODEST
@given(
    mu=st.floats(-6.0, 6.0),
    sigma=st.floats(math.log10(0.05), math.log10(20.0)).map(lambda e: 10.0**e),
    u=st.floats(0.01, 0.99),
)
def test_log_prob_gradients_match_finite_differences(mu: float, sigma: float, u: float) -> None:
    x = _dist(mu, sigma).icdf(torch.tensor(u, dtype=torch.float64))
    loc = torch.tensor(mu, dtype=torch.float64, requires_grad=True)
    scale = torch.tensor(sigma, dtype=torch.float64, requires_grad=True)
    g_mu, g_sigma = torch.autograd.grad(TruncatedNormal(loc, scale).log_prob(x), (loc, scale))
    lp = lambda m, s: float(_dist(m, s).log_prob(x))  # noqa: E731
    h_mu, h_sigma = 1e-6 * max(sigma, 1.0), 1e-6 * sigma
    fd_mu = (lp(mu + h_mu, sigma) - lp(mu - h_mu, sigma)) / (2 * h_mu)
    fd_sigma = (lp(mu, sigma + h_sigma) - lp(mu, sigma - h_sigma)) / (2 * h_sigma)
    assert float(g_mu) == pytest.approx(fd_mu, abs=1e-5 * (1 + abs(fd_mu)))
    assert float(g_sigma) == pytest.approx(fd_sigma, abs=1e-5 * (1 + abs(fd_sigma)))


@pytest.mark.parametrize("mu,sigma", [(1e3, 10.0), (40.0, 1.0), (1e3, 1e-3), (-1e3, 1e-6), (3.0, 0.1)])
def test_deep_tail_rsample_gradients_match_mpmath(mu: float, sigma: float) -> None:
    """Where finite differences of float64 samples are useless: dx/dθ = -(∂F/∂θ)/f at 80 digits."""
    loc = torch.tensor(mu, dtype=torch.float64, requires_grad=True)
    scale = torch.tensor(sigma, dtype=torch.float64, requires_grad=True)
    torch.manual_seed(3)
    x = TruncatedNormal(loc, scale).rsample((3,))
    for i in range(3):
        g_mu, g_sigma = torch.autograd.grad(x[i], (loc, scale), retain_graph=True)
        xv = float(x[i].detach())
        with mp.workdps(80):
            dens = _mp_pdf(xv, mu, sigma)
            want_mu = -mp.diff(lambda m, xv=xv: _mp_cdf(xv, m, sigma), mp.mpf(mu)) / dens
            want_sigma = -mp.diff(lambda s, xv=xv: _mp_cdf(xv, mu, s), mp.mpf(sigma)) / dens
        # x itself is rounded to float64 (relative to the nearest bound: ~1e-16 of the spread).
        assert float(g_mu) == pytest.approx(float(want_mu), rel=1e-6, abs=1e-12)
        assert float(g_sigma) == pytest.approx(float(want_sigma), rel=1e-6, abs=1e-12)


def test_gradients_reach_parameters_through_float32_and_sample_shape() -> None:
    """SAC's use: float32 parameters, log_prob of rsample'd actions, gradients summed over samples."""
    loc = torch.tensor([0.2, -0.9], requires_grad=True)
    scale = torch.tensor([0.3, 0.01], requires_grad=True)
    d = TruncatedNormal(loc, scale)
    x, lp = d.rsample_and_log_prob((5,))
    assert x.dtype == torch.float32 and lp.dtype == torch.float32 and x.shape == (5, 2)
    torch.testing.assert_close(lp, d.log_prob(x))
    (lp.sum() + x.sum()).backward()
    assert bool(torch.isfinite(loc.grad).all()) and bool(torch.isfinite(scale.grad).all())
    assert bool((loc.grad != 0).all())
