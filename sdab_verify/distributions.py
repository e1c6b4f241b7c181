"""The truncated normal distribution on [low, high] in torch (paper §3.1), stable deep in the tails.

``TruncatedNormal(loc, scale, low=-1.0, high=1.0)`` is N(loc, scale²) conditioned on [low, high]:
sampling by inverse CDF, ``rsample`` with gradients by *implicit reparameterization* (Figurnov et
al. 2018, the paper's [11]), ``log_prob``, ``cdf``, ``icdf``, ``entropy``, ``mode``, ``mean`` and
``variance``.

Guarantee: every sample is finite and lies in [low, high] *in the dtype it is returned in* -- the
inverse CDF is clamped after the cast, to the bounds rounded inward to the dtype's grid; ``mean``
and ``mode`` are clamped the same way, and an interval holding no number of the dtype is refused.
(The paper's §3.1 says that the truncated Gaussian "ensures satisfaction of the bounds for all
sampled actions". That holds in exact arithmetic. In floating point it needs this clamp: a float32
cast rounds to nearest, and 0.7 becomes 0.69999999, below a lower bound of 0.7.)

Numerics. Everything is computed in float64, whatever the parameters' dtype, and the standardized
interval [α, β] = [(low - μ)/σ, (high - μ)/σ] falls in one of three regimes:

* **centre** (α <= 0 <= β): the mean lies in the interval; Z = Φ(β) - Φ(α) is a *sum* of two
  non-negative erf terms (no cancellation, even for σ = 1e3 where Z ~ 1e-3), and the inverse CDF is
  ``ndtri`` on whichever tail (lower or upper, via the symmetry Φ(-x) = 1 - Φ(x)) is the smaller.
* **left / right tail** (β < 0 or α > 0): the whole interval lies on one side of the mean, possibly
  1e9 standard deviations away (μ = 1e3, σ = 1e-6), where Φ underflows and every textbook formula
  cancels catastrophically. Mirrored by the upper-tail symmetry into one case, the sample is written
  as an *offset from the bound nearest to the mean*, x = bound ∓ σ s, and s is solved for from the
  exact equation log Φ(-(w+s)) - log Φ(-w) = c with w the bound's distance from the mean in
  standard deviations. Written with the Mills ratio R(z) = Φ(-z)/φ(z) (``erfcx``) the Gaussian
  factors cancel analytically, so s keeps full relative precision for every w; Newton's method
  converges monotonically because the left side is concave in s.

Moments deep in a tail (w > 10) use the expansion of exp(-s²/2) around the exponential distribution
that the truncated normal tends to; intervals narrower than one σ use
Gauss-Legendre quadrature; elsewhere the closed forms are accurate to ~w⁴·eps (< 1e-12).
Gradients of ``rsample`` are the implicit derivatives dx/dθ = -(∂F/∂θ)/(∂F/∂x) at the sample's
CDF level, in closed form and in the same stable parameterization (tails: through the Mills-ratio
excess e(z) = 1/R(z) - z, by continued fraction for large z), attached by a custom autograd Function
(first order only: no second derivatives). Tested against finite differences and, deep in the
tails, against 80-digit mpmath. (torch's own ``log_ndtr`` backward is wrong far in the left tail --
0.399 instead of ~1e9 at x = -1e9 -- so no differentiated path here goes through it.)

Module length (~640 lines): one distribution; its regimes (centre, tails, narrow, deep tail) share
the standardized parameters and are chosen per element in one place, so they stay together.
"""

from __future__ import annotations

import functools
import math
import numbers
from typing import Any, NamedTuple

import torch
from torch.distributions import Distribution, constraints
from torch.distributions.utils import broadcast_all

_LN2 = math.log(2.0)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_LOG_SQRT_PI_2 = 0.5 * math.log(math.pi / 2.0)
_SQRT_PI_2 = math.sqrt(math.pi / 2.0)
_SQRT1_2 = math.sqrt(0.5)
_HALF_LOG_2PIE = 0.5 * math.log(2.0 * math.pi * math.e)
_EPS64 = torch.finfo(torch.float64).eps

_CF_FROM = 6.0  # e(z) by continued fraction from here on (direct formula loses ~z² eps)
_CF_TERMS = 40  # relative error < 3e-16 for z >= 6 (checked against mpmath in the tests)
_SERIES_FROM = 10.0  # tail moments by the series from here on (closed forms lose ~w⁴ eps)
_SERIES_TERMS = 30  # truncation error < (2/w²)^n n! ~ 1e-18 for w >= 10
_NARROW = 1.0  # intervals at most this many σ wide: moments by Gauss-Legendre quadrature
_QUAD_NODES = 32
_NEWTON_MAX_ITER = 60
_FLAT = 1e-12  # span·max(|α|, |β|) below this: the density varies by < 1e-12 over the interval, uniform


# --------------------------------------------------------------------------------------------
# Special functions in float64
# --------------------------------------------------------------------------------------------
def _log1mexp(x: torch.Tensor) -> torch.Tensor:
    """log(1 - exp(x)) for x <= 0, accurate at both ends (Mächler 2012)."""
    near = x > -_LN2
    # Each branch gets only the inputs it is accurate for, so neither produces NaN/inf gradients.
    x_near = torch.where(near, x, torch.full_like(x, -_LN2))
    x_far = torch.where(near, torch.full_like(x, -_LN2), x)
    return torch.where(near, torch.log(-torch.expm1(x_near)), torch.log1p(-torch.exp(x_far)))


def _mills_excess(z: torch.Tensor) -> torch.Tensor:
    """e(z) = φ(z)/Φ(-z) - z for z >= 0: the inverse Mills ratio minus z (~1/z for large z).

    Direct below ``_CF_FROM``; above, Laplace's continued fraction e(z) = 1/(z + 2/(z + 3/(z + ...))),
    which keeps full relative precision where the direct difference would cancel.
    """
    small = z < _CF_FROM
    z_small = torch.where(small, z, torch.full_like(z, _CF_FROM))
    direct = 1.0 / (_SQRT_PI_2 * torch.special.erfcx(z_small * _SQRT1_2)) - z_small
    z_large = torch.where(small, torch.full_like(z, _CF_FROM), z)
    tail = torch.zeros_like(z)
    for k in range(_CF_TERMS, 1, -1):
        tail = k / (z_large + tail)
    return torch.where(small, direct, 1.0 / (z_large + tail))


class _LogMills(torch.autograd.Function):
    """log R(z) = log(Φ(-z)/φ(z)) for z >= 0, with the stable derivative d/dz log R = -e(z).

    (Autograd through ``erfcx`` computes 2x·erfcx(x) - 2/√π, which cancels to 0 for large x.)
    """

    @staticmethod
    def forward(ctx: Any, z: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(z)
        return torch.log(torch.special.erfcx(z * _SQRT1_2)) + _LOG_SQRT_PI_2

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> torch.Tensor:
        (z,) = ctx.saved_tensors
        return -grad * _mills_excess(z)


class _ImplicitSample(torch.autograd.Function):
    """Attach implicit-reparameterization gradients to inverse-CDF samples x (Figurnov et al. 2018).

    Forward returns x unchanged; backward maps the upstream gradient g to g·dx/dμ and g·dx/dσ,
    summed over the sample dimensions.
    """

    @staticmethod
    def forward(
        ctx: Any, mu: torch.Tensor, sigma: torch.Tensor, x: torch.Tensor, d_mu: torch.Tensor, d_sigma: torch.Tensor
    ) -> torch.Tensor:
        ctx.save_for_backward(d_mu, d_sigma)
        ctx.shapes = (mu.shape, sigma.shape)
        return x.clone()

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor) -> tuple[torch.Tensor | None, ...]:
        d_mu, d_sigma = ctx.saved_tensors
        mu_shape, sigma_shape = ctx.shapes
        return (grad * d_mu).sum_to_size(mu_shape), (grad * d_sigma).sum_to_size(sigma_shape), None, None, None


def _log_mills(z: torch.Tensor) -> torch.Tensor:
    return _LogMills.apply(z)


def _log_gauss_mass(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """log(Φ(b) - Φ(a)) for a <= b (any signs), never subtracting two numbers close to 1."""
    left, right = b <= 0, a >= 0
    centre = ~(left | right)
    la, lb = torch.special.log_ndtr(a), torch.special.log_ndtr(b)
    lma, lmb = torch.special.log_ndtr(-a), torch.special.log_ndtr(-b)
    in_left = lb + _log1mexp(torch.clamp(la - lb, max=0.0))
    in_right = lma + _log1mexp(torch.clamp(lmb - lma, max=0.0))
    a_c = torch.where(centre, a, -torch.ones_like(a))
    b_c = torch.where(centre, b, torch.ones_like(b))
    in_centre = torch.log(0.5 * (torch.erf(b_c * _SQRT1_2) - torch.erf(a_c * _SQRT1_2)))
    return torch.where(left, in_left, torch.where(right, in_right, in_centre))


def _inward_bound(value: torch.Tensor, dtype: torch.dtype, up: bool) -> torch.Tensor:
    """``value`` (float64) rounded to ``dtype`` towards the inside of the interval."""
    cast = value.to(dtype)
    if up:  # a lower bound: the result must be >= value
        return torch.where(cast.double() < value, torch.nextafter(cast, torch.full_like(cast, math.inf)), cast)
    return torch.where(cast.double() > value, torch.nextafter(cast, torch.full_like(cast, -math.inf)), cast)


def _check_bounds(low: Any, high: Any, finite: bool, ordered: bool) -> None:
    if not (finite and ordered):
        raise ValueError(f"TruncatedNormal needs finite low < high, got low={low!r}, high={high!r}")


@functools.lru_cache(maxsize=256)
def _inward_scalar(value: float, dtype: torch.dtype, up: bool) -> float:
    """``value`` rounded to ``dtype`` towards the inside of the interval, as a Python float."""
    return float(_inward_bound(torch.tensor(value, dtype=torch.float64), dtype, up))


def _bound_at(bound: torch.Tensor | float, shape: torch.Size, mask: torch.Tensor) -> torch.Tensor | float:
    return bound if isinstance(bound, float) else bound.expand(shape)[mask]


class _Std(NamedTuple):
    """The standardized interval and its regime, all float64 (see the module docstring)."""

    mu: torch.Tensor
    sigma: torch.Tensor
    low: torch.Tensor | float
    high: torch.Tensor | float
    alpha: torch.Tensor
    beta: torch.Tensor
    centre: torch.Tensor  # bool: α <= 0 <= β
    left: torch.Tensor  # bool: β < 0, interval below the mean; its near bound is ``high``
    w: torch.Tensor  # tails: distance of the near bound from the mean (in σ); 0 or 1 elsewhere
    span: torch.Tensor  # (high - low)/σ
    log_z: torch.Tensor  # log(Φ(β) - Φ(α))
    log_c: torch.Tensor  # tails: log(Z/φ(w)); 0 elsewhere
    log_r: torch.Tensor  # tails: log(Φ(-(w+span))/Φ(-w)) (mass ratio far/near end); 0 elsewhere
    all_centre: bool
    any_centre: bool


# --------------------------------------------------------------------------------------------
# The distribution
# --------------------------------------------------------------------------------------------
class _FiniteReal(constraints.Constraint):
    """Finite reals (torch's ``real`` lets ±inf through)."""

    def check(self, value: torch.Tensor) -> torch.Tensor:
        return torch.isfinite(value)


class _FinitePositive(constraints.Constraint):
    """Finite positive reals (torch's ``positive`` lets +inf through: every sample was 0.0)."""

    def check(self, value: torch.Tensor) -> torch.Tensor:
        return torch.isfinite(value) & (value > 0)


_FINITE = _FiniteReal()
_FINITE_POSITIVE = _FinitePositive()


class TruncatedNormal(Distribution):
    """N(loc, scale²) truncated to [low, high].

    :param loc: mean μ of the untruncated normal (any real; need not lie in [low, high]).
    :param scale: its standard deviation σ > 0 (tested from 1e-6 to 1e3).
    :param low: lower end of the support (float, or a tensor broadcastable with ``loc``). ``self.low``
        and ``self.high`` are the bounds rounded inward to the dtype: every sample lies in them.
    :param high: upper end of the support, > low.
    :param validate_args: as for every torch distribution (checks loc finite, scale > 0, and that
        ``log_prob`` values lie in the support).
    """

    arg_constraints = {"loc": _FINITE, "scale": _FINITE_POSITIVE}
    has_rsample = True

    def __init__(
        self,
        loc: torch.Tensor | float,
        scale: torch.Tensor | float,
        low: torch.Tensor | float = -1.0,
        high: torch.Tensor | float = 1.0,
        validate_args: bool | None = None,
    ) -> None:
        self.loc, self.scale = broadcast_all(loc, scale)
        dtype = self.loc.dtype
        if isinstance(low, numbers.Real) and isinstance(high, numbers.Real):
            # Scalar bounds (the common case) stay Python floats: no tensor work per construction.
            _check_bounds(float(low), float(high), math.isfinite(low) and math.isfinite(high), low < high)
            self._low64, self._high64 = float(low), float(high)
            self.low = _inward_scalar(self._low64, dtype, up=True)
            self.high = _inward_scalar(self._high64, dtype, up=False)
            batch_shape = self.loc.shape
        else:
            low64 = torch.as_tensor(low, dtype=torch.float64, device=self.loc.device)
            high64 = torch.as_tensor(high, dtype=torch.float64, device=self.loc.device)
            finite = bool(torch.isfinite(low64).all() and torch.isfinite(high64).all())
            _check_bounds(low, high, finite, bool((low64 < high64).all()))
            batch_shape = torch.broadcast_shapes(self.loc.shape, low64.shape, high64.shape)
            self._low64, self._high64 = low64.expand(batch_shape), high64.expand(batch_shape)
            self.low = _inward_bound(self._low64, dtype, up=True)
            self.high = _inward_bound(self._high64, dtype, up=False)
        # an interval with no number of the dtype (narrower than its spacing, or beyond its range:
        # [1e39, 2e39] in float32) has ends that cross once rounded inward; every sample was outside
        empty = not self.low <= self.high if isinstance(self.low, float) else not bool((self.low <= self.high).all())
        if empty:
            raise ValueError(
                f"TruncatedNormal: [{low!r}, {high!r}] contains no {str(dtype).replace('torch.', '')} value"
            )
        super().__init__(batch_shape, validate_args=validate_args)

    @constraints.dependent_property(is_discrete=False, event_dim=0)
    def support(self) -> constraints.Constraint:
        return constraints.interval(self.low, self.high)

    def expand(self, batch_shape: torch.Size, _instance: Any = None) -> TruncatedNormal:
        shape = torch.Size(batch_shape)
        bound = lambda b: b if isinstance(b, float) else b.expand(shape)  # noqa: E731
        return TruncatedNormal(
            self.loc.expand(shape),
            self.scale.expand(shape),
            bound(self._low64),
            bound(self._high64),
            validate_args=False,
        )

    # ---- standardization ---------------------------------------------------------------------
    def _standardize(self) -> _Std:
        mu, sigma = self.loc.double(), self.scale.double()
        if mu.shape != self.batch_shape:  # tensor bounds of a larger shape
            mu, sigma = mu.expand(self.batch_shape), sigma.expand(self.batch_shape)
        low, high = self._low64, self._high64
        alpha, beta = (low - mu) / sigma, (high - mu) / sigma
        left, right = beta < 0, alpha > 0
        centre = ~(left | right)
        all_centre = bool(centre.all())
        any_centre = all_centre or bool(centre.any())
        span = (high - low) / sigma
        if all_centre:  # the case in BSAC (tanh mean): skip the tail machinery entirely
            w = log_c = log_r = torch.zeros_like(mu)
            log_z = self._centre_log_z(alpha, beta, sanitize=False)
        else:
            one, zero = torch.ones_like(mu), torch.zeros_like(mu)
            w = torch.where(left, -beta, torch.where(right, alpha, one))
            log_w = _log_mills(w)
            log_r = -span * (w + 0.5 * span) + _log_mills(w + span) - log_w
            log_c = log_w + _log1mexp(log_r)
            log_z_tail = log_c - 0.5 * w * w - _LOG_SQRT_2PI
            if any_centre:
                log_z = torch.where(centre, self._centre_log_z(alpha, beta), log_z_tail)
                log_c, log_r = torch.where(centre, zero, log_c), torch.where(centre, zero, log_r)
            else:
                log_z = log_z_tail
        return _Std(
            mu, sigma, low, high, alpha, beta, centre, left, w, span, log_z, log_c, log_r, all_centre, any_centre
        )

    @staticmethod
    def _centre_log_z(alpha: torch.Tensor, beta: torch.Tensor, sanitize: bool = True) -> torch.Tensor:
        # α <= 0 <= β: erf(β/√2) >= 0 >= erf(α/√2), so this difference is a sum (no cancellation).
        a, b = alpha, beta
        if sanitize:  # elsewhere, keep log(0) and its infinite gradient out of torch.where
            centre = (alpha <= 0) & (beta >= 0)
            a = torch.where(centre, alpha, -torch.ones_like(alpha))
            b = torch.where(centre, beta, torch.ones_like(beta))
        return torch.log(0.5 * (torch.erf(b * _SQRT1_2) - torch.erf(a * _SQRT1_2)))

    @staticmethod
    def _tail_offset(p: _Std, x: torch.Tensor) -> torch.Tensor:
        """s = distance of x from the near bound, in σ (>= 0 on the support)."""
        return torch.where(p.left, p.high - x, x - p.low) / p.sigma

    # ---- density -----------------------------------------------------------------------------
    def log_prob(self, value: torch.Tensor) -> torch.Tensor:
        """log density; -inf outside [low, high] (with validation off)."""
        if self._validate_args:
            self._validate_sample(value)
        return self._log_prob(self._standardize(), value)

    def _log_prob(self, p: _Std, value: torch.Tensor, in_support: bool = False) -> torch.Tensor:
        x = torch.as_tensor(value, device=p.mu.device).double()
        xi = (x - p.mu) / p.sigma
        centre_lp = -0.5 * xi * xi - _LOG_SQRT_2PI - torch.log(p.sigma) - p.log_z
        if p.all_centre:
            lp = centre_lp
        else:
            s = self._tail_offset(p, x)
            tail_lp = -s * (p.w + 0.5 * s) - p.log_c - torch.log(p.sigma)
            lp = torch.where(p.centre, centre_lp, tail_lp) if p.any_centre else tail_lp
        if not in_support:
            inside = (x >= p.low) & (x <= p.high)
            lp = torch.where(inside, lp, torch.full_like(lp, -math.inf))
        return lp.to(self.loc.dtype)

    def cdf(self, value: torch.Tensor) -> torch.Tensor:
        """P(X <= value)."""
        if self._validate_args:
            self._validate_sample(value)
        p = self._standardize()
        x = torch.as_tensor(value, device=p.mu.device).double()
        x = torch.clamp(x, p.low, p.high)
        xi = (x - p.mu) / p.sigma
        centre_f = torch.exp(_log_gauss_mass(torch.minimum(p.alpha, xi), xi) - p.log_z)
        if p.all_centre:
            f = centre_f
        else:
            s = self._tail_offset(p, x)
            log_g = _log_mills(p.w + s) - _log_mills(p.w) - s * (p.w + 0.5 * s)  # log Φ(-(w+s))/Φ(-w)
            from_near = torch.expm1(log_g) / torch.expm1(p.log_r)  # mass between the near bound and x
            tail_f = torch.where(p.left, 1.0 - from_near, from_near)
            f = torch.where(p.centre, centre_f, tail_f) if p.any_centre else tail_f
        return f.clamp(0.0, 1.0).to(self.loc.dtype)

    # ---- sampling ----------------------------------------------------------------------------
    def icdf(self, value: torch.Tensor) -> torch.Tensor:
        """Quantile function on [0, 1] (not differentiable; use ``rsample`` for gradients)."""
        with torch.no_grad():
            p = self._standardize()
            u = torch.as_tensor(value, device=p.mu.device).double().clamp(0.0, 1.0)
            return self._to_dtype(self._icdf64(p, u))

    def sample(self, sample_shape: torch.Size = torch.Size()) -> torch.Tensor:
        with torch.no_grad():
            return self.rsample(sample_shape)

    def rsample(self, sample_shape: torch.Size = torch.Size()) -> torch.Tensor:
        """Inverse-CDF sample with implicit-reparameterization gradients w.r.t. loc and scale."""
        return self._rsample(self._standardize(), sample_shape)

    def rsample_and_log_prob(self, sample_shape: torch.Size = torch.Size()) -> tuple[torch.Tensor, torch.Tensor]:
        """``x = rsample()`` and ``log_prob(x)``, sharing one standardization (what SAC needs)."""
        p = self._standardize()
        x = self._rsample(p, sample_shape)
        return x, self._log_prob(p, x, in_support=True)

    def _rsample(self, p: _Std, sample_shape: torch.Size) -> torch.Tensor:
        shape = self._extended_shape(sample_shape)
        needs_grad = torch.is_grad_enabled() and (p.mu.requires_grad or p.sigma.requires_grad)
        with torch.no_grad():
            q = _Std(*(f.detach() if isinstance(f, torch.Tensor) else f for f in p))
            u = torch.rand(shape, dtype=torch.float64, device=q.mu.device)
            log_u, log_1mu = torch.log(u), torch.log1p(-u)
            x = self._icdf64(q, u, (log_u, log_1mu))
            if needs_grad:
                d_mu, d_sigma = self._implicit_grads(q, x, log_u, log_1mu)
        if needs_grad:
            x = _ImplicitSample.apply(p.mu, p.sigma, x, d_mu, d_sigma)
        return self._to_dtype(x)

    def _to_dtype(self, x64: torch.Tensor) -> torch.Tensor:
        """Cast, then clamp to the bounds rounded inward in the dtype: the hard guarantee."""
        x = torch.nan_to_num(x64.to(self.loc.dtype), nan=0.0)  # NaN cannot arise from valid parameters
        return torch.clamp(x, self.low, self.high)

    def _icdf64(self, p: _Std, u: torch.Tensor, logs: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        shape = u.shape
        bs = lambda t: t.expand(shape)  # noqa: E731
        log_u, log_1mu = logs if logs is not None else (torch.log(u), torch.log1p(-u))
        if p.any_centre:
            # Φ(ξ) = Φ(α) + u Z and Φ(-ξ) = Φ(-β) + (1 - u) Z; invert the smaller one.
            log_lower = torch.logaddexp(torch.special.log_ndtr(p.alpha), log_u + p.log_z)
            log_upper = torch.logaddexp(torch.special.log_ndtr(-p.beta), log_1mu + p.log_z)
            xi = torch.where(
                log_lower < log_upper,
                torch.special.ndtri(torch.exp(log_lower)),
                -torch.special.ndtri(torch.exp(log_upper)),
            )
            x = p.mu + p.sigma * xi
        else:
            x = torch.empty(shape, dtype=torch.float64, device=u.device)
        if not p.all_centre:
            tail = ~bs(p.centre)
            left = bs(p.left)[tail]
            log_r = bs(p.log_r)[tail]
            # The fraction of the tail mass between the near bound and x is u' (u' = 1 - u on the
            # left, where the near bound is ``high``). c = log(1 - u'(1 - r)).
            lu, l1mu = log_u[tail], log_1mu[tail]
            c = torch.where(left, torch.logaddexp(lu, l1mu + log_r), torch.logaddexp(l1mu, lu + log_r))
            s = _solve_tail_offset(bs(p.w)[tail], bs(p.span)[tail], c)
            sigma = bs(p.sigma)[tail]
            x = x.expand(shape).clone()
            low, high = _bound_at(p.low, shape, tail), _bound_at(p.high, shape, tail)
            x[tail] = torch.where(left, high - sigma * s, low + sigma * s)
        # Where the density is flat to 1e-12 over the interval (σ >> high - low), it is uniform: the
        # formulas above lose the sample there (with σ = 1e30, Φ(α) + uZ rounds to Φ(α): x = μ).
        flat = p.span * torch.maximum(p.alpha.abs(), p.beta.abs()) <= _FLAT
        if bool(flat.any()):
            x = torch.where(bs(flat), p.low + u * (p.high - p.low), x)
        return torch.clamp(x, p.low, p.high)

    def _implicit_grads(
        self, p: _Std, x: torch.Tensor, log_u: torch.Tensor, log_1mu: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """dx/dμ and dx/dσ at the fixed CDF level u of each sample x: -(∂F/∂θ)/(∂F/∂x)."""
        shape = x.shape
        bs = lambda t: t.expand(shape)  # noqa: E731
        if p.any_centre:
            d_mu, d_sigma = _centre_grads(p.mu, p.sigma, p.alpha, p.beta, x, log_u, log_1mu)
        else:
            d_mu, d_sigma = torch.zeros_like(x), torch.zeros_like(x)
        if not p.all_centre:
            tail = ~bs(p.centre)
            s = self._tail_offset(p, x)[tail]
            dm, ds = _tail_grads(bs(p.w)[tail], bs(p.span)[tail], bs(p.log_r)[tail], s)
            d_mu, d_sigma = d_mu.expand(shape).clone(), d_sigma.expand(shape).clone()
            d_mu[tail] = dm
            d_sigma[tail] = torch.where(bs(p.left)[tail], -ds, ds)
        finite = lambda t: torch.nan_to_num(t, nan=0.0, posinf=0.0, neginf=0.0)  # noqa: E731
        return finite(d_mu), finite(d_sigma)

    # ---- summaries ---------------------------------------------------------------------------
    @property
    def mode(self) -> torch.Tensor:
        return torch.clamp(self.loc, self.low, self.high)

    @property
    def mean(self) -> torch.Tensor:
        """E[X], in the support in ``loc``'s dtype: clamped like the samples (``sdab train
        --eval-action mean`` executes it; rounded to nearest, float32 means left [-1, -0.9999])."""
        return torch.clamp(self._moments()[0].to(self.loc.dtype), self.low, self.high)

    @property
    def variance(self) -> torch.Tensor:
        return self._moments()[1].to(self.loc.dtype)

    @property
    def stddev(self) -> torch.Tensor:
        return self.variance.sqrt()

    def entropy(self) -> torch.Tensor:
        return self._moments()[2].to(self.loc.dtype)

    def _moments(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(mean, variance, entropy) in float64."""
        p = self._standardize()
        mean, var, ent = _centre_moments(p) if p.any_centre else (None, None, None)
        if not p.all_centre:
            t_mean, t_var, t_ent = _tail_moments(p)
            if mean is None:
                mean, var, ent = t_mean, t_var, t_ent
            else:
                mean, var, ent = (torch.where(p.centre, c, t) for c, t in ((mean, t_mean), (var, t_var), (ent, t_ent)))
        deep = (~p.centre) & (p.w > _SERIES_FROM)
        narrow = (p.span <= _NARROW) & ~deep
        for regime, moments in ((deep, _deep_tail_moments), (narrow, _narrow_moments)):
            if bool(regime.any()):
                new = moments(p, regime)
                mean, var, ent = (torch.where(regime, n, o) for n, o in zip(new, (mean, var, ent)))
        return mean, var, ent


def _centre_moments(p: _Std) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Closed forms with a = φ(α)/Z, b = φ(β)/Z (valid where α <= 0 <= β, Z from the erf sum)."""
    a = torch.exp(-0.5 * p.alpha * p.alpha - _LOG_SQRT_2PI - p.log_z)
    b = torch.exp(-0.5 * p.beta * p.beta - _LOG_SQRT_2PI - p.log_z)
    # α a and β b where a or b underflowed to 0 next to a huge |α|, |β|: keep 0·inf out.
    aa = torch.where(a > 0, p.alpha * a, torch.zeros_like(a))
    bb = torch.where(b > 0, p.beta * b, torch.zeros_like(b))
    m1, m2 = a - b, 1.0 + aa - bb
    mean = p.mu + p.sigma * m1
    var = p.sigma * p.sigma * torch.clamp(m2 - m1 * m1, min=0.0)
    ent = _HALF_LOG_2PIE + torch.log(p.sigma) + p.log_z + 0.5 * (aa - bb)
    return mean, var, ent


def _tail_moments(p: _Std) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Closed forms in the offset s = |x - near bound|/σ, density ∝ exp(-w s - s²/2) on [0, S].

    Integrating by parts: w + E[s] = (1 - q)/C and w E[s] + E[s²] = 1 - S q/C, q = exp(-S(w + S/2)),
    C = Z/φ(w). Working about the near bound keeps the mean and variance accurate for narrow
    intervals far from μ (σ = 1e3, μ = 1e3), where the centred closed forms cancel; the remaining
    loss, ~w² eps, is why w > 10 goes to the series.
    """
    exponent = -p.span * (p.w + 0.5 * p.span)  # log q
    inv_c = torch.exp(-p.log_c)
    e_s = -inv_c * torch.expm1(exponent) - p.w
    e_s2 = 1.0 - p.span * torch.exp(exponent) * inv_c - p.w * e_s
    mean = torch.where(p.left, p.high - p.sigma * e_s, p.low + p.sigma * e_s)
    var = p.sigma * p.sigma * torch.clamp(e_s2 - e_s * e_s, min=0.0)
    ent = torch.log(p.sigma) + p.log_c + p.w * e_s + 0.5 * e_s2
    return mean, var, ent


# --------------------------------------------------------------------------------------------
# Tail machinery (float64, no autograd)
# --------------------------------------------------------------------------------------------
def _solve_tail_offset(w: torch.Tensor, span: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """s in [0, span] with k(s) = log R(w+s) - log R(w) - s (w + s/2) = c, c <= 0.

    k(s) = log Φ(-(w+s)) - log Φ(-w) is concave and decreasing with k'(s) = -1/R(w+s), so Newton's
    method started to the right of the root converges monotonically. Two upper bounds of the root
    start it: the tangent at 0 (s <= -c R(w)) and k(s) <= -s(w + s/2).
    """
    log_r_w = _log_mills(w)
    s_tangent = -c * torch.exp(log_r_w)
    s_quad = -2.0 * c / (w + torch.sqrt(w * w - 2.0 * c))
    s = torch.minimum(torch.minimum(s_tangent, s_quad), span)
    s = torch.nan_to_num(s, nan=0.0).clamp(min=0.0)
    for _ in range(_NEWTON_MAX_ITER):
        log_r_ws = _log_mills(w + s)
        k = log_r_ws - log_r_w - s * (w + 0.5 * s)
        r_ws = torch.exp(log_r_ws)
        s_new = torch.minimum((s + (k - c) * r_ws).clamp(min=0.0), span)
        # Stop at the noise floor: k and c carry absolute errors ~eps (1 + |c|), i.e. ~eps R(w+s) in s.
        floor = 8.0 * _EPS64 * (s_new + r_ws * (1.0 + c.abs() - log_r_w))
        done = bool(((s_new - s).abs() <= floor).all())
        s = s_new
        if done:
            break
    return s


def _centre_grads(mu, sigma, alpha, beta, x, log_u, log_1mu) -> tuple[torch.Tensor, torch.Tensor]:  # noqa: ANN001
    """Implicit derivatives when α <= 0 <= β, at CDF level F = u.

    With T_A = (1 - F) φ(α)/φ(ξ) and T_B = F φ(β)/φ(ξ) (log space: no overflow for |α|, |β| ~ 1e9):
    dx/dμ = 1 - T_A - T_B and dx/dσ = ξ - α T_A - β T_B (→ 1 and ξ without truncation).
    α and β are finite and T_A, T_B <= ~1 there, so the products cannot be 0·inf.
    """
    xi = (x - mu) / sigma
    t_a = torch.exp(log_1mu + 0.5 * (xi - alpha) * (xi + alpha))
    t_b = torch.exp(log_u + 0.5 * (xi - beta) * (xi + beta))
    return 1.0 - t_a - t_b, xi - alpha * t_a - beta * t_b


def _tail_grads(w, span, log_r, s) -> tuple[torch.Tensor, torch.Tensor]:  # noqa: ANN001
    """Implicit derivatives in the tails, in the offset parameterization x = bound ∓ σ s.

    G(s) = (1 - g(s))/(1 - r), g(s) = Φ(-(w+s))/Φ(-w), is held fixed; with λ = 1/R = z + e(z):
    ds/dw = [(λ(w) - λ(w+s)) - ρ (λ(w) - λ(w+S))] R(w+s), ds/dS = ρ λ(w+S) R(w+s), ρ = G r / g(s).
    Then dx/dμ = -ds/dw and dx/dσ = ∓(s - w ds/dw - S ds/dS) (- when the near bound is high).
    Returns (dx/dμ, s - w ds/dw - S ds/dS).
    """
    log_r_ws = _log_mills(w + s)
    log_g = log_r_ws - _log_mills(w) - s * (w + 0.5 * s)
    big_g = torch.expm1(log_g) / torch.expm1(log_r)
    rho = big_g * torch.exp(log_r - log_g)
    e_w, e_ws, e_wspan = _mills_excess(w), _mills_excess(w + s), _mills_excess(w + span)
    r_ws = torch.exp(log_r_ws)
    ds_dw = ((-s + e_w - e_ws) - rho * (-span + e_w - e_wspan)) * r_ws
    ds_dspan = rho * (w + span + e_wspan) * r_ws
    return -ds_dw, s - w * ds_dw - span * ds_dspan


def _narrow_moments(p: _Std, narrow: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Mean, variance, entropy of intervals at most one σ wide (not deep in a tail), by quadrature.

    Closed forms lose ~eps/S² there (the variance ~S²/12 is a difference of O(1) terms). In the offset
    s from the end nearer to μ (from ``low`` in the centre) the density is ∝ exp(-(w s + s²/2)) on
    [0, S] with |w| S <= 10, a smooth integrand that 32 Gauss-Legendre nodes integrate to ~1e-16;
    the variance is summed about the mean, so nothing cancels.
    """
    nodes, weights = _gauss_legendre(p.mu.device)
    shape = (-1,) + (1,) * p.mu.dim()
    span = torch.where(narrow, p.span, torch.ones_like(p.span))
    w = torch.where(p.left, -p.beta, p.alpha)
    w = torch.where(narrow, w, torch.zeros_like(w))
    s = 0.5 * span * (1.0 + nodes.reshape(shape))
    quad_w = 0.5 * span * weights.reshape(shape)
    energy = s * (w + 0.5 * s)
    g = quad_w * torch.exp(-energy)
    c = g.sum(0)
    e_s = (g * s).sum(0) / c
    var_s = (g * (s - e_s) ** 2).sum(0) / c
    ent_s = torch.log(c) + (g * energy).sum(0) / c
    mean = torch.where(p.left, p.high - p.sigma * e_s, p.low + p.sigma * e_s)
    return mean, p.sigma * p.sigma * var_s, torch.log(p.sigma) + ent_s


_GL_CACHE: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}


def _gauss_legendre(device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    key = str(device)
    if key not in _GL_CACHE:
        import numpy as np

        x, wts = np.polynomial.legendre.leggauss(_QUAD_NODES)
        _GL_CACHE[key] = (torch.as_tensor(x, device=device), torch.as_tensor(wts, device=device))
    return _GL_CACHE[key]


def _deep_tail_moments(p: _Std, deep: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Mean, variance, entropy where the near bound is w > 10 σ from the mean.

    With v = w s the density is ∝ exp(-v) exp(-ε v²/2) on [0, V], ε = 1/w², V = w S. Expanding the
    second factor, I_m = ∫ v^m e^{-v} e^{-εv²/2} = Σ_n (-ε/2)^n/n! Γ(m+2n+1) P(m+2n+1, V), with P the
    regularized incomplete gamma function; the terms shrink by ~2εn, so 30 terms reach ~1e-18.
    """
    w = torch.where(deep, p.w, torch.full_like(p.w, 2 * _SERIES_FROM))
    big_v = torch.where(deep, p.span, torch.ones_like(p.span)) * w
    eps = 1.0 / (w * w)
    n = torch.arange(_SERIES_TERMS, dtype=torch.float64, device=w.device).reshape((-1,) + (1,) * w.dim())
    sign = torch.where(n % 2 == 0, 1.0, -1.0)

    def integral(m: int) -> torch.Tensor:
        k = m + 2.0 * n + 1.0
        log_coef = n * torch.log(0.5 * eps) - torch.lgamma(n + 1.0) + torch.lgamma(k)
        return (sign * torch.exp(log_coef) * torch.special.gammainc(k, big_v)).sum(0)

    i0, i1, i2 = integral(0), integral(1), integral(2)
    ev, ev2 = i1 / i0, i2 / i0
    unit = p.sigma / w  # one unit of v, in x
    mean = torch.where(p.left, p.high - unit * ev, p.low + unit * ev)
    var = unit * unit * torch.clamp(ev2 - ev * ev, min=0.0)
    ent = torch.log(unit) + torch.log(i0) + ev + 0.5 * eps * ev2
    return mean, var, ent
