"""Sound bounds of an :class:`ActorNet`'s action over boxes of observations, many boxes at once.

Three layers of soundness, each an outward margin:

1. **Input rounding and normalization.** The policy sees ``float32(obs)``; the box is widened to
   the float32 numbers that round-to-nearest can produce from it (rounding is monotone). An agent
   with observation statistics sees ``normalize_obs(obs)`` instead, which is monotone in each
   coordinate too: the box between the normalized images of the widened box's corners
   (:func:`network_input_box`).
2. **The real network.** Interval bound propagation (IBP) and CROWN-style backward linear bounds
   (ReLU: the triangle upper line and an adaptive 0/1 lower slope; tanh: the chord slope with
   exact offsets at the tangency points), intermediate layers bounded by CROWN as well; the
   tighter of IBP and CROWN is kept per neuron.
3. **The float32 execution.** A forward error bound for the computed (float32) network against
   the real one on the same input: ``|fl(Wx+b) - (Wx+b)| <= γ_{n+1}(|W||x| + |b|)`` for any
   summation order (γ_k = k·u/(1-k·u), u = 2⁻²⁴), ReLU exact, tanh within 8 ulp, propagated
   through ``|W|``; the final tanh and SB3's affine map within 16 u of the action scale.
   The γ model holds only between underflow and overflow: each layer adds an absolute 2⁻¹²⁶ term
   per product and sum (subnormals, gradual or flushed to zero), and a box on which any product
   or partial sum of any layer may exceed half the float32 range gets NaN bounds (an overflowing
   network computes inf - inf = NaN, and tanh of an infinite bound would look like a finite action).

The float64 arithmetic of this module itself rounds too; every bound is widened by a relative
2⁻⁴⁰ (many orders above float64's accumulated error for these sizes, many below the float32 margin).

>>> import numpy as np
>>> from sdab_verify.verify.network import ActorNet
>>> net = ActorNet([np.eye(1)], [np.zeros(1)], ["identity"], "tanh", np.array([-2.0]), np.array([2.0]), False)
>>> lo, hi = action_bounds(net, np.array([[0.0]]), np.array([[0.5]]))
>>> bool(lo[0, 0] <= 0.0 and hi[0, 0] >= 2 * np.tanh(0.5))
True
"""

from __future__ import annotations

import numpy as np

from sdab_verify.verify.network import ActorNet

U32 = 2.0**-24
TINY32 = 2.0**-126  # the smallest normal float32
F32_MAX = float(np.finfo(np.float32).max)
F64_REL = 2.0**-40
TANH_ULPS = 8


def _underflow(W: np.ndarray, abs_in: np.ndarray) -> np.ndarray:
    """Absolute error of one float32 layer from underflow, gradual or flushed to zero (FTZ/DAZ): each
    product errs by at most 2⁻¹²⁶·(|w| + |x| + 1) (a subnormal result, weight or input replaced by
    0 or rounded to the subnormal grid), each addition by 2⁻¹²⁶ -- the relative γ model misses it."""
    fan_in = W.shape[1]
    return TINY32 * (np.abs(W).sum(axis=1) + abs_in.sum(axis=1, keepdims=True) + 2 * fan_in + 2)


def _gamma(n: int) -> float:
    k = (n + 1) * U32
    return k / (1 - k) * (1 + 1e-6)


def float32_box(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The smallest float32-valued box holding ``float32(x)`` for every x in [lo, hi] (float64 out)."""
    lo32, hi32 = lo.astype(np.float32), hi.astype(np.float32)
    lo32 = np.where(lo32.astype(np.float64) > lo, np.nextafter(lo32, np.float32(-np.inf)), lo32)
    hi32 = np.where(hi32.astype(np.float64) < hi, np.nextafter(hi32, np.float32(np.inf)), hi32)
    return lo32.astype(np.float64), hi32.astype(np.float64)


def network_input_box(net: ActorNet, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box of float32 network inputs for every observation in [lo, hi] (batch, in_dim), float64 out.

    Without normalization: :func:`float32_box`. With it, the deployed input of an observation x is
    ``normalize_obs(x)`` -- the loader's code, elementwise ``float32(clip((x - mean) / sqrt(var + eps)))``
    with float64 arithmetic -- for x the env's float32 observation (or a float64 one). Every step is
    monotone under round-to-nearest (a subtraction of and a division by constants, a clip, a cast),
    so for x in the float32-widened box [lo32, hi32] (which holds both) the input lies in
    [normalize_obs(lo32), normalize_obs(hi32)], the loader's own output at the corners: no model of
    the arithmetic, no margin. A non-finite end (an input beyond float32's range) gives NaN: no bound.

    >>> net = ActorNet([np.eye(1)], [np.zeros(1)], ["identity"], "tanh", -np.ones(1), np.ones(1), False)
    >>> [v.tolist() for v in network_input_box(net, np.array([[0.1]]), np.array([[0.1]]))]
    [[[0.09999999403953552]], [[0.10000000149011612]]]
    """
    lo32, hi32 = float32_box(np.atleast_2d(lo), np.atleast_2d(hi))
    if net.normalization is None:
        return lo32, hi32
    n_lo, n_hi = net.normalize(lo32), net.normalize(hi32)
    bad = ~(np.isfinite(n_lo) & np.isfinite(n_hi))
    return np.where(bad, np.nan, n_lo), np.where(bad, np.nan, n_hi)


def _widen(lo: np.ndarray, hi: np.ndarray, extra: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    scale = F64_REL * (np.abs(lo) + np.abs(hi) + 1e-300)
    return lo - scale - extra, hi + scale + extra


# ------------------------------------------------------------------------------------------
# Activation relaxations: slopes and offsets of lower/upper lines on [l, u]
# ------------------------------------------------------------------------------------------
def _relu_relax(l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
    active, dead = l >= 0, u <= 0
    unstable = ~(active | dead)
    denom = np.where(unstable, u - l, 1.0)
    up_slope = np.where(active, 1.0, np.where(unstable, u / denom, 0.0))
    up_off = np.where(unstable, -u * l / denom, 0.0)
    lo_slope = np.where(active, 1.0, np.where(unstable, (u > -l).astype(float), 0.0))
    return lo_slope, np.zeros_like(l), up_slope, up_off


def _tanh_relax(l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
    """Chord slope k; offsets min/max of tanh(x) - kx over [l, u] (endpoints and tangency points)."""
    width = u - l
    tiny = width < 1e-9
    k = np.where(tiny, 0.0, (np.tanh(u) - np.tanh(l)) / np.where(tiny, 1.0, width))
    k = np.clip(k, 0.0, 1.0)
    t = np.arctanh(np.sqrt(np.clip(1.0 - k, 0.0, 1.0 - 1e-16)))
    cands = [l, u, np.clip(t, l, u), np.clip(-t, l, u)]
    g = np.stack([np.tanh(c) - k * c for c in cands])
    slack = 1e-12 * (1 + np.abs(l) + np.abs(u))  # float64 tanh and the products above
    lo_off, up_off = g.min(axis=0) - slack, g.max(axis=0) + slack
    return k, lo_off, k, up_off


def _relax(act: str, l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
    if act == "relu":
        return _relu_relax(l, u)
    if act == "tanh":
        return _tanh_relax(l, u)
    ones = np.ones_like(l)
    return ones, np.zeros_like(l), ones, np.zeros_like(l)


def _activate(act: str, x: np.ndarray) -> np.ndarray:
    if act == "relu":
        return np.maximum(x, 0.0)
    return np.tanh(x) if act == "tanh" else x


# ------------------------------------------------------------------------------------------
# CROWN backward pass
# ------------------------------------------------------------------------------------------
def _bmv(A: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Batched matrix-vector product (batch, i, j) x (batch, j) -> (batch, i)."""
    return np.matmul(A, v[:, :, None])[:, :, 0]


def _backward(
    net: ActorNet, k: int, relax: list[tuple[np.ndarray, ...]], lo: np.ndarray, hi: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of layer k's pre-activation z_k (batch, n_k) from linear bounds back to the input box."""
    batch = lo.shape[0]
    A_lo = np.broadcast_to(net.weights[k], (batch, *net.weights[k].shape)).copy()
    A_up = A_lo.copy()
    c_lo = np.broadcast_to(net.biases[k], (batch, net.biases[k].size)).copy()
    c_up = c_lo.copy()
    for j in range(k - 1, -1, -1):
        ls, lo_off, us, up_off = relax[j]  # relaxation of h_j = act(z_j), each (batch, n_j)
        pos_lo, neg_lo = np.clip(A_lo, 0, None), np.clip(A_lo, None, 0)
        pos_up, neg_up = np.clip(A_up, 0, None), np.clip(A_up, None, 0)
        c_lo = c_lo + _bmv(pos_lo, lo_off) + _bmv(neg_lo, up_off)
        c_up = c_up + _bmv(pos_up, up_off) + _bmv(neg_up, lo_off)
        A_lo = pos_lo * ls[:, None, :] + neg_lo * us[:, None, :]
        A_up = pos_up * us[:, None, :] + neg_up * ls[:, None, :]
        c_lo = c_lo + A_lo @ net.biases[j]
        c_up = c_up + A_up @ net.biases[j]
        A_lo = A_lo @ net.weights[j]
        A_up = A_up @ net.weights[j]
    centre, radius = (lo + hi) / 2, (hi - lo) / 2
    low = _bmv(A_lo, centre) - _bmv(np.abs(A_lo), radius) + c_lo
    high = _bmv(A_up, centre) + _bmv(np.abs(A_up), radius) + c_up
    return low, high


def pre_activation_bounds(
    net: ActorNet,
    lo: np.ndarray,
    hi: np.ndarray,
    crown: bool = True,
    with_error: bool = False,
    layers: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[np.ndarray, ...]:
    """Bounds of the *computed* (float32) pre-squash output for every float32 input in [lo, hi].

    :param lo: lower corners of the boxes, (batch, in_dim) float64 (already float32 values).
    :param hi: upper corners.
    :param crown: tighten by CROWN (else IBP only; kept for tests and the benchmark).
    :param with_error: also return the float32 execution error bound (batch, out_dim) that is
        already included in ``low``/``high`` (the Marabou queries bound the real network).
    :param layers: when given, every layer's real pre-activation bounds ``(z_lo, z_hi)`` are
        appended to it (the Marabou backend sizes its queries by them).
    :returns: ``(low, high)`` of shape (batch, out_dim) (and the error bound).
    """
    relax: list[tuple[np.ndarray, ...]] = []
    h_lo, h_hi = lo, hi
    err = np.zeros_like(lo)  # |computed - real| bound of the current layer's input
    overflow = np.zeros(lo.shape[0], dtype=bool)  # a float32 value may overflow: no bound at all
    for k, (W, b, act) in enumerate(zip(net.weights, net.biases, net.activations)):
        centre, radius = (h_lo + h_hi) / 2, (h_hi - h_lo) / 2
        z_lo = centre @ W.T - radius @ np.abs(W).T + b
        z_hi = centre @ W.T + radius @ np.abs(W).T + b
        if crown and k > 0:
            c_lo, c_hi = _backward(net, k, relax, lo, hi)
            z_lo, z_hi = np.maximum(z_lo, c_lo), np.minimum(z_hi, c_hi)
        z_lo, z_hi = _widen(z_lo, z_hi)
        if layers is not None:
            layers.append((z_lo, z_hi))
        # float32 execution error of this layer, on the computed input (real bounds widened by err)
        abs_in = np.maximum(np.abs(h_lo - err), np.abs(h_hi + err))
        heads = [(W, b)] + (net.aux_heads if k == len(net.weights) - 1 else [])  # heads reading the same input
        for i, (Wh, bh) in enumerate(heads):
            magnitude = abs_in @ np.abs(Wh).T + np.abs(bh)  # bounds every product and partial sum of the layer
            err_h = (err @ np.abs(Wh).T + _gamma(Wh.shape[1]) * magnitude + _underflow(Wh, abs_in)) * (1 + 1e-9)
            overflow |= ~np.all(magnitude + err_h < F32_MAX / 2, axis=1)
            if i == 0:
                new_err = err_h
        err = new_err
        if act == "tanh":
            err = err + TANH_ULPS * U32
        relax.append(_relax(act, z_lo, z_hi))
        h_lo, h_hi = _activate(act, z_lo), _activate(act, z_hi)
        if act == "tanh":
            h_lo, h_hi = _widen(h_lo, h_hi, 1e-15)
    # NaN, not ±inf: tanh(±inf) is a finite action, but an overflowing float32 network may compute
    # inf - inf = NaN (or raise); every caller treats a NaN bound as "cannot prove"
    z_lo, z_hi, err = (np.where(overflow[:, None], np.nan, v) for v in (z_lo, z_hi, err))
    if with_error:
        return z_lo - err, z_hi + err, err
    return z_lo - err, z_hi + err


def action_bounds(net: ActorNet, lo: np.ndarray, hi: np.ndarray, crown: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Bounds of the executed float32 action for every observation in the boxes [lo, hi] (float64 in).

    :returns: ``(low, high)`` (batch, act_dim); NaN/inf never appear for finite weights.
    """
    lo32, hi32 = network_input_box(net, lo, hi)
    m_lo, m_hi = pre_activation_bounds(net, lo32, hi32, crown=crown)
    return squash_interval(net, m_lo, m_hi)


def execution_error_at(net: ActorNet, states: np.ndarray) -> np.ndarray:
    """Per state, a bound on |executed action - real action| over the action dims (any summation
    order of the float32 network, tanh and the affine map); inf where it may overflow.

    Two executions of the same state (a batch and one observation alone, rounded differently by
    torch) differ by at most twice this."""
    lo, hi = network_input_box(net, states, states)
    _, _, err = pre_activation_bounds(net, lo, hi, crown=False, with_error=True)
    half = np.ones(net.out_dim) if net.identity_scaling else 0.5 * np.abs(net.action_high - net.action_low)
    total = err * half + squash_error(net)  # tanh is 1-Lipschitz
    return np.where(np.all(np.isfinite(total), axis=1), np.max(total, axis=1), np.inf)


def squash_error(net: ActorNet) -> np.ndarray:
    """Bound of |computed - real| of tanh and the affine map to the action box, per action dim."""
    scale = np.abs(net.action_low) + np.abs(net.action_high) + np.abs(net.action_high - net.action_low)
    return (TANH_ULPS + 8) * U32 * np.maximum(scale, 1.0)


def squash_interval(net: ActorNet, m_lo: np.ndarray, m_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Executed-action bounds from pre-squash bounds (tanh and the affine map are monotone)."""
    t_lo, t_hi = np.tanh(m_lo), np.tanh(m_hi)
    if net.identity_scaling:
        a_lo, a_hi = t_lo, t_hi
    else:
        half = 0.5 * (net.action_high - net.action_low)
        a_lo, a_hi = net.action_low + (t_lo + 1) * half, net.action_low + (t_hi + 1) * half
    a_lo, a_hi = _widen(a_lo, a_hi, 1e-15)
    err = squash_error(net)
    ext_lo, ext_hi = executed_extremes(net)
    return np.maximum(a_lo - err, ext_lo), np.minimum(a_hi + err, ext_hi)


def executed_extremes(net: ActorNet) -> tuple[np.ndarray, np.ndarray]:
    """The executed action at tanh = -1 and +1, computed exactly as SB3 does (numpy, the float32
    network output against the action space's dtype).

    Every operation of ``low + (0.5 * (t + 1.0) * (high - low))`` is monotone in t under
    round-to-nearest and float32 tanh lies in [-1, 1], so no executed action lies outside these:
    a saturated actor is provably inside its action box, without the rounding margin."""
    if net.identity_scaling:
        return -np.ones(net.out_dim), np.ones(net.out_dim)
    dtype = np.dtype(net.action_dtype)
    low, high = net.action_low.astype(dtype), net.action_high.astype(dtype)
    with np.errstate(all="ignore"):  # a box too wide for its dtype gives inf/NaN: never a proof
        ends = [low + (0.5 * (np.full(low.shape, t, dtype=np.float32) + 1.0) * (high - low)) for t in (-1.0, 1.0)]
    return ends[0].astype(np.float64), ends[1].astype(np.float64)
