"""Paper Figs 3 and 5: the rescalers and the change of variables of a normalized policy (no agents needed)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.reproduction.runs import (
    COLORS,
    DENSITY_TOL,
    FIGURE_FILES,
    Section,
    image_markdown,
    new_figure,
    save_figure,
)
from sdab_verify.vocab import SIGMAS

# --------------------------------------------------------------------------------------------
# Fig 3 and Fig 5: the rescalers and the change of variables (no agents needed)
# --------------------------------------------------------------------------------------------
FIG3_BOUNDS = (-2.0, 0.0, 5.0)  # a_L, a_0, a_U of paper Fig 3 / Fig 5 (ã_L, ã_0, ã_U = -1, 0, 1)
FIG5_POLICY = (0.2, 0.4)  # μ, σ of the normalized truncated normal on [-1, 1] (our choice; the paper gives none)


def _anchor_for(method: str) -> float | None:
    return None if method == "lin" else FIG3_BOUNDS[1]


def fig3_rescalers(figures_dir: Path, report_dir: Path) -> Section:
    """Paper Fig 3: σ_lin, σ_pwl, σ_hyp on [-1, 1] for a_L = -2, a_0 = 0, a_U = 5."""
    from sdab_verify.rescale import rescale

    low, anchor, high = FIG3_BOUNDS
    x = np.linspace(-1.0, 1.0, 801)
    fig = new_figure(5.5, 4.0)
    ax = fig.subplots()
    for method in SIGMAS:
        ax.plot(x, rescale(x, low, high, method, anchor=_anchor_for(method)), color=COLORS[method], label=f"σ_{method}")
    ax.plot([0], [anchor], "k.", label="anchor (ã_0, a_0) = (0, 0)")
    ax.axhline(low, color="grey", lw=0.6, ls=":")
    ax.axhline(high, color="grey", lw=0.6, ls=":")
    ax.set(
        xlabel="normalized action ã",
        ylabel="rescaled action a = σ(ã; s)",
        xlim=(-1, 1),
        title="Rescaling functions, a_L = -2, a_0 = 0, a_U = 5",
    )
    ax.grid(alpha=0.3)
    ax.legend()
    path = save_figure(fig, figures_dir / FIGURE_FILES["fig3"])
    text = (
        image_markdown("## Fig 3 — the rescaling functions", path, report_dir)
        + "\nDrawn with `sdab_verify.rescale.rescale` (the one implementation the agents use), "
        "ã ∈ [-1, 1], a_L = -2, a_0 = 0, a_U = 5 as in the paper. **Paper:** σ_lin has no fixed "
        "anchor; σ_pwl maps ã_0 = 0 onto a_0 = 0 with a kink there; σ_hyp does so smoothly. **Ours** "
        "(values of the plotted functions):\n\n" + _fig3_table(x) + "\n"
    )
    return Section("fig3", text, path)


def _fig3_table(x: np.ndarray) -> str:
    from sdab_verify.rescale import rescale

    low, _, high = FIG3_BOUNDS
    lines = ["| rescaler | σ(-1) | σ(0) | σ(1) | strictly increasing on the plotted grid |", "|---|---|---|---|---|"]
    for method in SIGMAS:
        y = rescale(x, low, high, method, anchor=_anchor_for(method))
        ends = rescale(np.array([-1.0, 0.0, 1.0]), low, high, method, anchor=_anchor_for(method))
        lines.append(
            f"| σ_{method} | {ends[0]:g} | {ends[1]:g} | {ends[2]:g} | {'yes' if np.all(np.diff(y) > 0) else 'NO'} |"
        )
    return "\n".join(lines) + "\n"


def normalized_policy() -> Any:
    """The Fig 5 normalized policy π̃: a truncated normal on [-1, 1] (ours, scipy as fallback)."""
    mu, sigma = FIG5_POLICY
    try:
        import torch

        from sdab_verify.distributions import TruncatedNormal

        dist = TruncatedNormal(
            torch.tensor(mu, dtype=torch.float64), torch.tensor(sigma, dtype=torch.float64), -1.0, 1.0
        )
        return lambda x: dist.log_prob(torch.as_tensor(np.asarray(x, float), dtype=torch.float64)).numpy()
    except ImportError:  # the package's own distribution is the source of truth when present
        from scipy.stats import truncnorm

        frozen = truncnorm((-1 - mu) / sigma, (1 - mu) / sigma, loc=mu, scale=sigma)
        return lambda x: frozen.logpdf(np.asarray(x, float))


def rescaled_density(a: Any, method: str, log_pdf: Callable[[Any], np.ndarray] | None = None) -> np.ndarray:
    """π(a) = π̃(σ⁻¹(a)) |∂_a σ⁻¹(a)| = π̃(x) / |σ'(x)| at x = σ⁻¹(a) (paper §3.3).

    :param a: rescaled actions in [a_L, a_U] of Fig 5.
    :param method: ``lin``, ``pwl`` or ``hyp``.
    :param log_pdf: log π̃ (default :func:`normalized_policy`).
    """
    from sdab_verify import rescale as rescaling  # module attribute lookup: a planted bug in a test shows up

    low, _, high = FIG3_BOUNDS
    log_pdf = log_pdf or normalized_policy()
    a = np.atleast_1d(np.asarray(a, dtype=float))
    x = rescaling.inverse(a, low, high, method, anchor=_anchor_for(method))
    return np.exp(log_pdf(x) - rescaling.log_abs_derivative(x, low, high, method, anchor=_anchor_for(method)))


def density_integrals() -> dict[str, tuple[float, float]]:
    """∫ π(a) da over [a_L, a_U] per rescaler (and ∫ π̃ over [-1, 1]): (value, quad's error estimate)."""
    from scipy import integrate

    low, anchor, high = FIG3_BOUNDS
    log_pdf = normalized_policy()
    out = {
        "normalized": integrate.quad(
            lambda x: float(np.exp(log_pdf(np.atleast_1d(x)))[0]), -1, 1, epsabs=1e-12, epsrel=1e-12, limit=200
        )
    }
    for method in SIGMAS:
        density = lambda a, m=method: float(rescaled_density(a, m, log_pdf)[0])  # noqa: E731
        out[method] = integrate.quad(density, low, high, points=[anchor], epsabs=1e-12, epsrel=1e-12, limit=200)
    return out


def fig5_densities(figures_dir: Path, report_dir: Path) -> Section:
    """Paper Fig 5: the normalized policy (left) and its rescaled densities (right)."""
    low, anchor, high = FIG3_BOUNDS
    mu, sigma = FIG5_POLICY
    log_pdf = normalized_policy()
    fig = new_figure(9.0, 3.6)
    left, right = fig.subplots(1, 2)
    x = np.linspace(-1, 1, 801)
    left.plot(x, np.exp(log_pdf(x)), color="black")
    left.set(
        xlabel="normalized action ã",
        ylabel="π̃(ã | s)",
        xlim=(-1, 1),
        title=f"normalized: truncated N(μ={mu}, σ={sigma}) on [-1, 1]",
    )
    a = np.linspace(low, high, 2001)
    for method in SIGMAS:
        right.plot(a, rescaled_density(a, method, log_pdf), color=COLORS[method], label=f"σ_{method}")
    right.axvline(anchor, color="grey", lw=0.6, ls=":")
    right.set(xlabel="action a", ylabel="π(a | s)", xlim=(low, high), title="rescaled, a_L = -2, a_0 = 0, a_U = 5")
    for ax in (left, right):
        ax.grid(alpha=0.3)
    right.legend()
    path = save_figure(fig, figures_dir / FIGURE_FILES["fig5"])
    return Section(
        "fig5",
        image_markdown("## Fig 5 — normalized vs rescaled densities", path, report_dir)
        + _fig5_text(density_integrals()),
        path,
    )


def _fig5_text(integrals: dict[str, tuple[float, float]]) -> str:
    rows = "\n".join(
        f"| {name} | {value:.12f} | {abs(value - 1):.1e} | {err:.1e} |" for name, (value, err) in integrals.items()
    )
    ok = all(abs(v - 1) <= DENSITY_TOL for v, _ in integrals.values())
    mu, sigma = FIG5_POLICY
    return (
        f"\nπ̃ is `sdab_verify.distributions.TruncatedNormal(μ={mu}, σ={sigma})` on [-1, 1] (μ, σ are our "
        "choice; the paper does not state its values). The rescaled densities are computed by change of "
        "variables, π(a) = π̃(σ⁻¹(a)) / |σ'(σ⁻¹(a))|, with `rescale.inverse` and `rescale.log_abs_derivative`. "
        "**Paper:** σ_lin rescales the density uniformly, σ_pwl squeezes the left half onto [-2, 0] and "
        "stretches the right half onto [0, 5] (a jump at a_0), σ_hyp deforms it smoothly. **Ours:** the "
        "same; numerical check (scipy `quad`, breakpoint at a_0) that each density integrates to 1:\n\n"
        "| density | ∫ | abs(∫ − 1) | quad error estimate |\n|---|---|---|---|\n"
        + rows
        + f"\n\nAll within the stated tolerance {DENSITY_TOL:g}: **{'yes' if ok else 'NO'}**.\n"
    )
