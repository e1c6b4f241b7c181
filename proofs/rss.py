"""Responsibility-Sensitive Safety (RSS) safe distance, and its reduction to the braking criterion (4).

RSS (Shalev-Shwartz, Shammah, Shashua 2017, Definition 1) keeps a rear car at speed v_r behind a
front car at speed v_f safe if the gap exceeds

    d_min = [ v_r ρ + a_max ρ²/2 + (v_r + ρ a_max)² / (2 b_min) - v_f² / (2 b_max) ]_+ ,

ρ the rear car's response time, a_max its largest acceleration during ρ, b_min its guaranteed
braking and b_max the front car's largest braking. The paper's criterion (4) (Appendix C.5) with
follower F = rear and leader L = front is

    min(Δx, Δx + v_L²/(2b) - v_F²/(2b)) > Δx_SAFE.

Obligations (rescaler column "rss" of ``sdab prove``):

* R1  d_min's bracket at ρ = 0, b_min = b_max = b is v_F²/(2b) - v_L²/(2b).
* R2  Δx - Δx_SAFE > [d_min]_+ at ρ = 0, b_min = b_max = b  ⟺  (4). The *first* argument of (4)'s
      min, Δx > Δx_SAFE, is the positive part [·]_+ (the case of a faster leader, d_min < 0); the
      second is the bracket. So the generalized criterion is Δx - Δx_SAFE > [d_min]_+.
* R3  the second argument of (4) ⟺ v_F < v_U = sqrt(v_L² + 2b(Δx - Δx_SAFE)) for v_F ≥ 0 when
      the radicand is ≥ 0; when it is < 0 no v_F ≥ 0 satisfies (4) (the spec must decide v_U there).
* R4  with ρ ≥ 0, a_max ≥ 0, v ≥ 0 and b_min ≤ b ≤ b_max, d_min(ρ, a_max, b_min, b_max) ≥ d_min(0, ·, b, b):
      the RSS criterion implies (4) -- it is never less conservative.
* R5  the RSS speed bound: for v_r ≥ 0, bracket < M ⟺ v_r < sqrt(R) - c with (R, c) from
      :func:`rss_speed_bound_terms` (M = Δx - Δx_SAFE), when R ≥ 0; no v_r ≥ 0 is safe when R < 0.

:func:`rss_safe_distance` and :func:`rss_speed_bound_terms` are the one source of the formulas;
the highway spec should import them.
"""

from __future__ import annotations

from typing import Any

from sdab_verify.proofs.engine import Obligation, Outcome, all_of


def rss_safe_distance(v_rear: Any, v_front: Any, rho: Any, a_max: Any, b_min: Any, b_max: Any) -> Any:
    """The RSS safe longitudinal distance *before* the positive part [·]_+ (may be negative).

    Pure arithmetic (+ - * /): works on floats, numpy arrays, torch tensors, sympy and z3 terms.
    The pair is safe iff ``gap - margin > max(rss_safe_distance(...), 0)``.

    :param v_rear: speed of the rear (following) vehicle, m/s, >= 0.
    :param v_front: speed of the front (leading) vehicle, m/s, >= 0.
    :param rho: response time of the rear vehicle, s, >= 0.
    :param a_max: largest acceleration of the rear vehicle during the response time, m/s², >= 0.
    :param b_min: braking the rear vehicle is guaranteed to achieve, m/s², > 0.
    :param b_max: largest braking of the front vehicle, m/s², > 0.
    :return: the distance in m.
    """
    v_end = v_rear + rho * a_max  # rear speed when it starts braking
    return v_rear * rho + a_max * rho * rho / 2 + v_end * v_end / (2 * b_min) - v_front * v_front / (2 * b_max)


def rss_speed_bound_terms(v_front: Any, margin: Any, rho: Any, a_max: Any, b_min: Any, b_max: Any) -> tuple[Any, Any]:
    """(R, c) of the largest safe rear speed v_U = sqrt(R) - c (obligation R5), pure arithmetic.

    For v_rear >= 0: ``rss_safe_distance(v_rear, ...) < margin`` ⟺ ``v_rear < sqrt(R) - c`` when
    R >= 0; when R < 0 no v_rear >= 0 is safe. (sqrt, the case R < 0 and clamping v_U at 0 are left
    to the caller, so that this works on sympy, z3 and floats alike.)

    :param v_front: speed of the front vehicle, m/s, >= 0.
    :param margin: Δx - Δx_SAFE, the gap minus the standstill margin, m.
    :param rho: response time, s, >= 0.
    :param a_max: largest acceleration during the response, m/s², >= 0.
    :param b_min: the rear vehicle's guaranteed braking, m/s², > 0.
    :param b_max: the front vehicle's largest braking, m/s², > 0.
    :return: (radicand R, offset c).
    """
    budget = margin + v_front * v_front / (2 * b_max)
    radicand = b_min * b_min * rho * rho + b_min * a_max * rho * rho + 2 * b_min * budget
    return radicand, rho * (b_min + a_max)


def _symbols() -> dict:
    import sympy as sp

    pos = dict(positive=True)
    names = ("dx", "dx_safe", "v_L", "v_F", "a_max", "rho", "b", "b_min", "s")
    out = {n: sp.Symbol(n, real=True) for n in ("dx", "dx_safe")}
    out.update({n: sp.Symbol(n, **pos) for n in names if n not in out})
    out.update({"g_1": sp.Symbol("g_1", **pos), "g_2": sp.Symbol("g_2", **pos)})
    return out


def _r1() -> Obligation:
    def by_sympy() -> Outcome:
        from sdab_verify.proofs import sym

        s = _symbols()
        lhs = rss_safe_distance(s["v_F"], s["v_L"], 0, s["a_max"], s["b"], s["b"])
        rhs = s["v_F"] ** 2 / (2 * s["b"]) - s["v_L"] ** 2 / (2 * s["b"])
        return sym.identity(lhs, rhs, sym.Domain(), "d_min(ρ=0, b, b)")

    def by_z3() -> Outcome:
        import z3

        from sdab_verify.proofs import zsolve

        v_f, v_l, a, b = z3.Reals("v_F v_L a_max b")
        lhs = rss_safe_distance(v_f, v_l, 0, a, b, b)
        return zsolve.prove([b > 0], lhs == v_f * v_f / (2 * b) - v_l * v_l / (2 * b))

    return Obligation(
        "R1",
        "rss",
        "RSS bracket at ρ = 0, b_min = b_max = b: d_min = v_F²/(2b) - v_L²/(2b) (rear = follower F, front = leader L)",
        {"sympy": by_sympy, "z3": by_z3},
    )


def _r2() -> Obligation:
    def by_sympy() -> Outcome:
        from sdab_verify.proofs import sym

        s = _symbols()
        d = rss_safe_distance(s["v_F"], s["v_L"], 0, s["a_max"], s["b"], s["b"])
        e = s["dx"] - s["dx_safe"]  # RSS side: e > max(d, 0)  ⟺  e > 0 ∧ e - d > 0
        first = s["dx"] - s["dx_safe"]  # (4): min(A, B) > c  ⟺  A - c > 0 ∧ B - c > 0
        second = s["dx"] + s["v_L"] ** 2 / (2 * s["b"]) - s["v_F"] ** 2 / (2 * s["b"]) - s["dx_safe"]
        return all_of(
            [
                sym.identity(e, first, sym.Domain(), "e > 0 ⟺ Δx > Δx_SAFE (min's 1st argument)"),
                sym.identity(e - d, second, sym.Domain(), "e > d ⟺ (min's 2nd argument)"),
            ],
            "min(A,B) > c ⟺ A > c ∧ B > c and e > max(d,0) ⟺ e > 0 ∧ e > d; the conjuncts pair up by expansion",
        )

    def by_z3() -> Outcome:
        import z3

        from sdab_verify.proofs import zsolve

        dx, dxs, v_l, v_f, a, b = z3.Reals("dx dx_safe v_L v_F a_max b")
        d = rss_safe_distance(v_f, v_l, 0, a, b, b)
        rss = dx - dxs > z3.If(d > 0, d, 0)
        second = dx + v_l * v_l / (2 * b) - v_f * v_f / (2 * b)
        braking = z3.If(dx < second, dx, second) > dxs
        return zsolve.prove([b > 0, v_l >= 0, v_f >= 0, a >= 0], rss == braking)

    return Obligation(
        "R2",
        "rss",
        "Δx - Δx_SAFE > [d_min]_+ at ρ = 0, b_min = b_max = b ⟺ (4) "
        "min(Δx, Δx + v_L²/2b - v_F²/2b) > Δx_SAFE; the min's 1st argument is the "
        "positive part, its 2nd the RSS bracket",
        {"sympy": by_sympy, "z3": by_z3},
    )


def _r3() -> Obligation:
    def by_sympy() -> Outcome:
        from sdab_verify.proofs import sym

        s = _symbols()
        radicand = s["v_L"] ** 2 + 2 * s["b"] * (s["dx"] - s["dx_safe"])
        second = s["dx"] + s["v_L"] ** 2 / (2 * s["b"]) - s["v_F"] ** 2 / (2 * s["b"]) - s["dx_safe"]
        # 2b (B - c) = R - v_F², and with s = sqrt(R) >= 0: R - v_F² = (s - v_F)(s + v_F)
        on_root = {s["dx"]: _margin_for_square(s["dx"], s["s"], radicand)}
        return all_of(
            [
                sym.identity(2 * s["b"] * second, radicand - s["v_F"] ** 2, sym.Domain(), "2b(B - c) = R - v_F²"),
                sym.identity(
                    (radicand - s["v_F"] ** 2).xreplace(on_root),
                    (s["s"] - s["v_F"]) * (s["s"] + s["v_F"]),
                    sym.Domain(),
                    "R - v_F² = (s - v_F)(s + v_F)",
                ),
            ],
            "B > c ⟺ (s - v_F)(s + v_F) > 0 ⟺ v_F < s (s + v_F ≥ 0; both sides false when s = v_F = 0)",
        )

    def by_z3() -> Outcome:
        import z3

        from sdab_verify.proofs import zsolve

        dx, dxs, v_l, v_f, b, s = z3.Reals("dx dx_safe v_L v_F b s")
        radicand = v_l * v_l + 2 * b * (dx - dxs)
        second = dx + v_l * v_l / (2 * b) - v_f * v_f / (2 * b) > dxs
        base = [b > 0, v_f >= 0, v_l >= 0]
        return all_of(
            [
                zsolve.prove(base + [s >= 0, s * s == radicand], second == (v_f < s)),
                zsolve.prove(base + [radicand < 0], z3.Not(second)),
            ]
        )

    return Obligation(
        "R3",
        "rss",
        "v_U: for v_F ≥ 0, (4)'s 2nd argument ⟺ "
        "v_F < sqrt(v_L² + 2b(Δx - Δx_SAFE)) "
        "when the radicand is ≥ 0; no v_F ≥ 0 satisfies it when the radicand is < 0",
        {"sympy": by_sympy, "z3": by_z3},
    )


def _r4() -> Obligation:
    def by_sympy() -> Outcome:
        from sdab_verify.proofs import sym

        s = _symbols()
        b_min, g1, g2 = s["b_min"], s["g_1"], s["g_2"]  # b = b_min + g1, b_max = b + g2
        general = rss_safe_distance(s["v_F"], s["v_L"], s["rho"], s["a_max"], b_min, b_min + g1 + g2)
        reduced = rss_safe_distance(s["v_F"], s["v_L"], 0, s["a_max"], b_min + g1, b_min + g1)
        # positive symbols: ≥ on the open orthant; the closed one follows by continuity (b_min > 0)
        return sym.sign(
            general - reduced,
            ">=0",
            sym.Domain(description="ρ, a, v, g > 0"),
            "d_min(ρ, a, b_min, b_max) - d_min(0, ·, b, b)",
        )

    def by_z3() -> Outcome:
        import z3

        from sdab_verify.proofs import zsolve

        v_r, v_f, rho, a, b_min, b, b_max = z3.Reals("v_r v_f rho a_max b_min b b_max")
        hyps = [v_r >= 0, v_f >= 0, rho >= 0, a >= 0, b_min > 0, b_min <= b, b <= b_max]
        return zsolve.prove(
            hyps, rss_safe_distance(v_r, v_f, rho, a, b_min, b_max) >= rss_safe_distance(v_r, v_f, 0, a, b, b)
        )

    return Obligation(
        "R4",
        "rss",
        "for ρ, a_max, v ≥ 0 and b_min ≤ b ≤ b_max: d_min(ρ, a_max, b_min, b_max) "
        "≥ d_min(0, ·, b, b), so the RSS criterion implies (4)",
        {"sympy": by_sympy, "z3": by_z3},
    )


def _r5() -> Obligation:
    def by_sympy() -> Outcome:
        from sdab_verify.proofs import sym

        s = _symbols()
        v_r, m = s["v_F"], s["dx"]  # the rear speed and the margin M = Δx - Δx_SAFE
        args = (s["rho"], s["a_max"], s["b_min"], s["b"])  # b in the role of b_max
        radicand, c = rss_speed_bound_terms(s["v_L"], m, *args)
        gap = rss_safe_distance(v_r, s["v_L"], *args) - m
        on_root = {m: _margin_for_square(m, s["s"], radicand)}
        return all_of(
            [
                sym.identity(
                    2 * s["b_min"] * gap,
                    (v_r + c) ** 2 - radicand,
                    sym.Domain(),
                    "2 b_min (d_min - M) = (v_r + c)² - R",
                ),
                sym.identity(
                    ((v_r + c) ** 2 - radicand).xreplace(on_root),
                    (v_r + c - s["s"]) * (v_r + c + s["s"]),
                    sym.Domain(),
                    "R = s²",
                ),
            ],
            "d_min < M ⟺ (v_r + c - s)(v_r + c + s) < 0 ⟺ v_r < s - c (v_r + c + s ≥ 0; both "
            "sides false when v_r = c = s = 0); R < 0 ⟹ (v_r + c)² - R > 0",
        )

    def by_z3() -> Outcome:
        import z3

        from sdab_verify.proofs import zsolve

        v_r, v_f, m, rho, a, b_min, b_max, s = z3.Reals("v_r v_f M rho a_max b_min b_max s")
        hyps = [v_r >= 0, v_f >= 0, rho >= 0, a >= 0, b_min > 0, b_max > 0]
        radicand, c = rss_speed_bound_terms(v_f, m, rho, a, b_min, b_max)
        safe = rss_safe_distance(v_r, v_f, rho, a, b_min, b_max) < m
        return all_of(
            [
                zsolve.prove(hyps + [s >= 0, s * s == radicand], safe == (v_r < s - c)),
                zsolve.prove(hyps + [radicand < 0], z3.Not(safe)),
            ]
        )

    return Obligation(
        "R5",
        "rss",
        "RSS speed bound: for v_r ≥ 0, d_min < Δx - Δx_SAFE ⟺ v_r < sqrt(R) - c "
        "with (R, c) = rss_speed_bound_terms (R ≥ 0); no v_r ≥ 0 is safe when R < 0",
        {"sympy": by_sympy, "z3": by_z3},
    )


def _margin_for_square(m: Any, root: Any, radicand: Any) -> Any:
    """The margin M at which R = root² (R is affine in M, so this parametrizes every R = s² ≥ 0)."""
    import sympy as sp

    return m + (root**2 - radicand) / sp.diff(radicand, m)


def obligations() -> list[Obligation]:
    """R1-R5 (the "rss" group of ``sdab prove``)."""
    return [_r1(), _r2(), _r3(), _r4(), _r5()]
