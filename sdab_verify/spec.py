"""Bound specs: one symbolic source, compiled to fast numpy / torch / scalar evaluators.

A spec is a plain Python module that defines ``SPEC = Spec(...)`` (see the README for a complete
example). The bounds a_L(s), a_U(s) (and optionally the anchor a_0(s)) are sympy expressions in the
observation symbols, built from ``+ - * /``, powers, ``sqrt``, ``Abs``, ``Min``, ``Max``,
``Piecewise`` and a few elementary functions. From that one source this module compiles (with the
printers of :mod:`sdab_verify.spec_compile`)

* a vectorized numpy evaluator (``bounds(obs)`` for a batch),
* a scalar pure-Python evaluator (the same code printed for ``math``; used for a single
  observation because numpy's per-call overhead dominates at batch 1),
* a torch evaluator (``bounds_torch``),

and keeps the symbolic expressions (``lower``, ``upper``, ``anchor_exprs``, ``predicates``,
``relations``) for :mod:`sdab_verify.check`, which proves or refutes the spec for all states.

Parameters (ε, θ_T, ...) are substituted as the *exact* rational value of the number given (a
Python float 0.3 becomes the rational 5404319552844595/2**54, the very number the compiled
evaluator uses), so predicate thresholds in the proof and in floating point are the same numbers.

Runtime guard (:meth:`Spec.bounds`, :meth:`Spec.bounds_torch`) -- it enforces at run time every
bound obligation ``sdab check`` proves, so a float effect never yields an action outside the
action space: a non-finite observation or bound raises :class:`~sdab_verify.errors.SpecError`; a
bound outside the action space or an inverted interval (a_L > a_U) raises too, unless it is off by
at most :data:`ROUNDING_TOLERANCE` (relative), the size of a rounding effect of a proved
obligation: then the bound is moved onto the action limit / the interval becomes the one between
its two ends. Every returned interval is finite and satisfies act_low <= a_L <= a_U <= act_high.
Anchor feasibility is enforced by the rescalers (:func:`sdab_verify.rescale.anchor_feasible`).

The module stays one (~830 lines) because validation, the evaluators and the guard are one
:class:`Spec` object's invariants, and loading builds exactly that object; the expression printers,
which stand alone, live in :mod:`sdab_verify.spec_compile`.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import math
import pkgutil
import re
import sys
import warnings
from collections.abc import Callable, Iterable
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.errors import SpecError
from sdab_verify.spec_compile import ELEMENTARY as _ELEMENTARY
from sdab_verify.spec_compile import compile_exprs as _compile

__all__ = ["Spec", "load", "names", "SpecError"]

#: the structural heads the printers understand (besides the elementary functions)
_STRUCTURAL = {"Add", "Mul", "Pow", "Abs", "Min", "Max", "Piecewise"}
_BOOLEAN_HEADS = {
    "And",
    "Or",
    "Not",
    "StrictLessThan",
    "LessThan",
    "StrictGreaterThan",
    "GreaterThan",
    "Equality",
    "Unequality",
    "BooleanTrue",
    "BooleanFalse",
}

_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
#: the largest numerator / denominator of a constant, in bits: a double needs at most 1,075
#: (2**-1074); 10**5000 made ``built_hash`` raise a traceback (Python's 4,300-digit str limit)
_MAX_CONSTANT_BITS = 4096
_ANCHORED = ("pwl", "hyp")


# ---------------------------------------------------------------------------------------------
# Validation helpers: every failure names the field
# ---------------------------------------------------------------------------------------------
class _FieldError(Exception):
    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"field '{field}': {reason}")
        self.field, self.reason = field, reason


def _as_vector(field: str, values: Any, length: int | None = None) -> np.ndarray:
    # numpy parses strings ("1_0" is 10, the Arabic-Indic "١" is 1) and booleans (True is 1): not numbers
    entries = [values] if isinstance(values, (str, bytes)) else np.ravel(np.asarray(values, dtype=object)).tolist()
    odd = next((v for v in entries if isinstance(v, (str, bytes, bool, np.bool_))), None)
    if odd is not None:
        raise _FieldError(field, f"expected a list of numbers, got the {type(odd).__name__} {odd!r}")
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise _FieldError(field, f"expected a list of numbers ({err})") from None
    if arr.ndim != 1 or arr.size == 0:
        raise _FieldError(field, f"expected a non-empty 1-D list of numbers, got shape {arr.shape}")
    if length is not None and arr.size != length:
        raise _FieldError(field, f"expected {length} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise _FieldError(field, "entries must be finite numbers (the verifier needs a bounded box)")
    return arr


def _exact(field: str, value: Any) -> Any:
    """The exact rational value of a parameter (floats: their exact binary value)."""
    import sympy as sp

    if isinstance(value, bool) or not isinstance(value, (int, float, Fraction, sp.Rational, np.number)):
        if isinstance(value, sp.Float):  # the double that runs (see _float_to_rational)
            return _double(field, value)
        if isinstance(value, sp.Basic) and value.is_Number and value.is_finite:
            return sp.Rational(value)
        raise _FieldError(field, f"expected a finite number, got {type(value).__name__} {value!r}")
    if isinstance(value, Fraction):
        value = sp.Rational(value.numerator, value.denominator)
    if isinstance(value, sp.Rational):
        _check_size(field, value)
        return value
    value = float(value) if isinstance(value, (float, np.floating)) else int(value)
    if isinstance(value, float) and not math.isfinite(value):
        raise _FieldError(field, f"expected a finite number, got {value!r}")
    _check_size(field, sp.Rational(value))
    return sp.Rational(value)


def _float_to_rational(field: str, expr: Any) -> Any:
    """Replace every sympy Float by the exact value of the double the evaluator runs (proof ==
    evaluator). A Float of more than 53 bits (``sp.Float("0.5000...01", 50)``) is that double, not
    its own value: the compiled code computes in float64, so its extra digits never run."""
    import sympy as sp

    floats = expr.atoms(sp.Float)
    return expr.xreplace({f: _double(field, f) for f in floats}) if floats else expr


def _double(field: str, number: Any) -> Any:
    import sympy as sp

    value = float(number)
    if not math.isfinite(value):
        raise _FieldError(
            field, f"the constant {number} is outside the float64 range (the evaluator would run {value})"
        )
    return sp.Rational(value)


def _check_heads(field: str, expr: Any, boolean: bool) -> None:
    """Reject functions the compilers and the verifier do not know (e.g. an undefined f(x))."""
    import sympy as sp

    for node in sp.preorder_traversal(expr):
        if node is sp.I or node in (sp.nan, sp.zoo):
            raise _FieldError(field, f"{node} is not a real number (in {expr})")
        _check_size(field, node)
        if node.is_Relational and not all(isinstance(side, sp.Expr) for side in node.args):  # Eq(x > 0, y > 0)
            raise _FieldError(field, f"{node} compares truth values, not numbers (write it with And / Or / Not)")
        if node.is_Atom:
            if not (node.is_Symbol or node.is_Number or node.is_NumberSymbol or node in (sp.S.true, sp.S.false)):
                raise _FieldError(field, f"unsupported atom {node!r}")
            continue
        head = type(node).__name__
        if head in _STRUCTURAL or head in _ELEMENTARY or head in _BOOLEAN_HEADS or head == "ExprCondPair":
            continue
        raise _FieldError(field, f"unsupported function or construct {head} in {expr}")


def _check_size(field: str, number: Any) -> None:
    """Refuse a rational constant beyond :data:`_MAX_CONSTANT_BITS` (one line, not a traceback)."""
    bits = max(abs(int(number.p)), int(number.q)).bit_length() if getattr(number, "is_Rational", False) else 0
    if bits > _MAX_CONSTANT_BITS:
        raise _FieldError(field, f"a constant of {bits} bits (at most {_MAX_CONSTANT_BITS}; a double needs 1,075)")


def _sympify(field: str, value: Any, boolean: bool = False) -> Any:
    import sympy as sp

    if isinstance(value, str) or callable(value) and not isinstance(value, sp.Basic):
        kind = "a string" if isinstance(value, str) else f"Python code ({type(value).__name__})"
        raise _FieldError(field, f"expected a sympy expression, got {kind}; write the bound with sympy")
    try:
        expr = sp.sympify(value, strict=True)
    except (sp.SympifyError, TypeError, ValueError) as err:
        raise _FieldError(field, f"not a symbolic expression: {type(value).__name__} ({err})") from None
    if boolean:
        if not isinstance(expr, sp.logic.boolalg.Boolean) or not (
            expr.is_Relational or isinstance(expr, sp.logic.boolalg.BooleanFunction) or expr in (sp.S.true, sp.S.false)
        ):
            raise _FieldError(field, f"expected a boolean condition (e.g. x > 0), got {expr}")
    elif not isinstance(expr, sp.Expr):
        raise _FieldError(field, f"expected a number-valued expression, got {type(expr).__name__} {expr}")
    if not boolean and expr.has(sp.I):
        raise _FieldError(field, f"{expr} is complex, not a real number")
    _check_heads(field, expr, boolean)
    return _float_to_rational(field, expr)


def _runtime_constants(expr: Any) -> Any:
    """``expr`` with every constant that is not a rational (``sqrt(2)``, ``pi``, ``log(3)``) replaced
    by the exact value of the double the evaluator computes for it, as a float parameter is.

    ``sqrt(2)`` runs as 1.4142135623730951, above sqrt(2): at that float state ``x > sqrt(2)`` holds
    exactly but not in the evaluator, which takes the other case -- a proof about the exact
    constant said nothing about that state. A constant that is not a finite double (``exp(1000)``,
    ``log(-1)``) is left for the checker to report."""
    import sympy as sp

    mapping: dict[Any, Any] = {}

    def visit(e: Any) -> None:
        if e.is_Rational or e in mapping or (e.is_Atom and not e.is_NumberSymbol):
            return
        if isinstance(e, sp.Expr) and e.is_number:
            with np.errstate(all="ignore"):
                value = float(np.asarray(_compile([e], (), "numpy")()[0]))
            if math.isfinite(value):
                mapping[e] = sp.Rational(value)
                return
        for a in e.args:
            visit(a)

    visit(expr)
    return expr.xreplace(mapping) if mapping else expr


def _evaluated_relations(expr: Any) -> Any:
    """``expr`` with every relational evaluated as sympy evaluates it by default.

    A condition built with ``evaluate=False`` (``Gt(exp(u), 0, evaluate=False)`` inside a
    ``Piecewise(..., evaluate=False)``) stays in the expression, and the evaluator computes it in
    floats -- ``exp(u)`` underflows to 0.0 for u < -745 and the other case runs -- while the checker,
    whose case splits rebuild conditions with sympy, decides it exactly (always true). Evaluated
    here, before the evaluators are compiled, the condition is decided once, the same way for both."""
    import sympy as sp

    for _ in range(8):  # nested conditions (a relational inside a Piecewise side) settle in a few rounds
        changed = {r: r.func(*r.args) for r in expr.atoms(sp.core.relational.Relational)}
        changed = {r: e for r, e in changed.items() if e != r}
        if not changed:
            break
        expr = expr.xreplace(changed)
    return expr


def _caller_file(depth: int = 2) -> str:
    frame = sys._getframe(depth)
    return frame.f_code.co_filename


# ---------------------------------------------------------------------------------------------
# The spec
# ---------------------------------------------------------------------------------------------
class _ReadOnlyList(list):
    """A list (so it still equals one) that refuses every change: a built Spec's expressions."""

    def _refuse(self, *args: Any, **kwargs: Any) -> None:
        raise SpecError("a Spec's fields are read-only after construction; build it with its final values")

    __setitem__ = __delitem__ = __iadd__ = __imul__ = _refuse
    append = extend = insert = pop = remove = clear = sort = reverse = _refuse

    def __reduce__(self) -> tuple:
        return (_ReadOnlyList, (list(self),))


class Spec:
    """A state-dependent action-bound spec (see the module docstring and the README).

    :param name: the spec's name, e.g. ``"pendulum-stabilize"``.
    :param env_id: the gymnasium id the spec is for (``"Pendulum-v1"``).
    :param obs: the observation symbols (sympy Symbols or names), one per observation dim.
    :param obs_low: declared domain, lower corner of the observation box (finite).
    :param obs_high: declared domain, upper corner of the observation box (finite).
    :param act_low: the environment's static action space, lower end per action dim.
    :param act_high: the environment's static action space, upper end per action dim.
    :param lower: a_L(s) per action dim (sympy expressions in the obs and parameter symbols).
    :param upper: a_U(s) per action dim.
    :param env_kwargs: keyword arguments for ``gymnasium.make``.
    :param description: one paragraph for reports.
    :param parameters: name (or Symbol) -> number, substituted exactly.
    :param predicates: name -> sympy boolean, for reports and the falsifier's threshold points.
    :param anchor: a_0(s) per action dim for σ_pwl / σ_hyp (constants or expressions), or None.
    :param relations: expressions known to be 0 on every real state (e.g. cos²+sin²-1).
    """

    def __init__(
        self,
        *,
        name: Any = None,
        env_id: Any = None,
        obs: Any = None,
        obs_low: Any = None,
        obs_high: Any = None,
        act_low: Any = None,
        act_high: Any = None,
        lower: Any = None,
        upper: Any = None,
        env_kwargs: Any = None,
        description: str = "",
        parameters: Any = None,
        predicates: Any = None,
        anchor: Any = None,
        relations: Any = None,
    ) -> None:
        self.source = self._built_in = _caller_file()
        #: how to reload this spec in another process (set by :func:`load`: a shipped name or "path.py:NAME")
        self.reference: str | None = None
        try:
            self._build(
                name,
                env_id,
                obs,
                obs_low,
                obs_high,
                act_low,
                act_high,
                lower,
                upper,
                env_kwargs,
                description,
                parameters,
                predicates,
                anchor,
                relations,
            )
        except _FieldError as err:
            label = f"spec '{name}'" if isinstance(name, str) else "spec"
            raise SpecError(f"{self.source}: {label}: {err}") from None
        self._freeze()

    # -- immutability: what is checked is what runs ---------------------------------------------
    #: fields fixed at construction; the compiled evaluators were built from them, so a later
    #: ``SPEC.lower = ...`` would make the checker prove expressions that never run
    _FROZEN = frozenset(
        {
            "name", "env_id", "description", "obs_names", "symbols", "obs_dim", "obs_low", "obs_high",
            "act_low", "act_dim", "act_high", "lower", "upper", "anchor_exprs", "relations",
            "_act_low_list", "_act_high_list", "_np_fn", "_scalar_fn", "_np_anchor", "_substitution",
        }
    )  # fmt: skip

    def _freeze(self) -> None:
        for field in ("lower", "upper", "anchor_exprs", "relations"):
            value = getattr(self, field, None)
            if isinstance(value, list):
                object.__setattr__(self, field, _ReadOnlyList(value))
        for field in ("obs_low", "obs_high", "act_low", "act_high"):
            getattr(self, field).flags.writeable = False
        object.__setattr__(self, "_as_built", self._fingerprint())
        object.__setattr__(self, "_frozen", True)

    def _fingerprint(self) -> tuple:
        """Identity of every built field (objects, list items, array bytes): changes if anything
        rewrites them behind ``__setattr__`` (``object.__setattr__``, ``__dict__``, ``list.__setitem__``)."""
        parts: list[Any] = []
        for field in sorted(Spec._FROZEN):
            value = self.__dict__.get(field)
            parts.append(id(value))
            if isinstance(value, list):
                parts.append(tuple(map(id, value)))
            elif isinstance(value, np.ndarray):
                parts.append((value.flags.writeable, value.tobytes()))
        return tuple(parts)

    def ensure_as_built(self) -> None:
        """Raise :class:`SpecError` if a built field was changed after construction (by any means):
        the compiled evaluators run what was built, so only that may be checked."""
        if self.__dict__.get("_as_built") != self._fingerprint():
            raise SpecError(
                f"{self.source}: spec '{self.name}': changed after construction; build the Spec with its "
                "final values (the checker and the evaluators must see the same spec)"
            )

    def __deepcopy__(self, memo: dict) -> Spec:
        """A built Spec is read-only, so a copy is the spec itself: a field-by-field copy would fail
        :meth:`ensure_as_built` (its fingerprint names the built objects) and took ~4 s for highway's
        spec (gymnasium deep-copies ``env.spec``'s kwargs)."""
        return self

    def __setattr__(self, field: str, value: Any) -> None:
        if field in Spec._FROZEN and self.__dict__.get("_frozen", False):
            raise SpecError(
                f"{self.source}: spec '{self.name}': {field} is read-only after construction; build the "
                "Spec with its final values (the checker and the evaluators must see the same spec)"
            )
        object.__setattr__(self, field, value)

    # -- construction ---------------------------------------------------------------------------
    def _build(
        self,
        name,
        env_id,
        obs,
        obs_low,
        obs_high,
        act_low,
        act_high,
        lower,
        upper,
        env_kwargs,
        description,
        parameters,
        predicates,
        anchor,
        relations,
    ) -> None:
        import sympy as sp

        for field, value in (
            ("name", name),
            ("env_id", env_id),
            ("obs", obs),
            ("obs_low", obs_low),
            ("obs_high", obs_high),
            ("act_low", act_low),
            ("act_high", act_high),
            ("lower", lower),
            ("upper", upper),
        ):
            if value is None:
                raise _FieldError(field, "missing (required)")
        if not isinstance(name, str) or not re.match(r"^[a-z0-9][a-z0-9._-]*$", name):
            raise _FieldError("name", f"expected a lower-case name like 'pendulum-stabilize', got {name!r}")
        if not isinstance(env_id, str) or not env_id:
            raise _FieldError("env_id", f"expected a gymnasium id string, got {env_id!r}")
        if env_kwargs is not None and not isinstance(env_kwargs, dict):
            raise _FieldError("env_kwargs", f"expected a dict, got {type(env_kwargs).__name__}")
        if not isinstance(description, str):
            raise _FieldError("description", "expected a string")
        self.name, self.env_id = name, env_id
        self.env_kwargs = dict(env_kwargs or {})
        self.description = description

        self.obs_names = self._obs_names(obs)
        self.symbols = tuple(sp.Symbol(n, real=True) for n in self.obs_names)
        self.obs_dim = len(self.symbols)
        self.obs_low = _as_vector("obs_low", obs_low, self.obs_dim)
        self.obs_high = _as_vector("obs_high", obs_high, self.obs_dim)
        if np.any(self.obs_low > self.obs_high):
            i = int(np.argmax(self.obs_low > self.obs_high))
            raise _FieldError(
                "obs_low", f"domain is empty: obs_low[{i}]={self.obs_low[i]} > obs_high[{i}]={self.obs_high[i]}"
            )
        self.act_low = _as_vector("act_low", act_low)
        self.act_dim = self.act_low.size
        self.act_high = _as_vector("act_high", act_high, self.act_dim)
        if np.any(self.act_low > self.act_high):
            raise _FieldError("act_low", "action space is empty: act_low > act_high")
        self._act_low_list, self._act_high_list = self.act_low.tolist(), self.act_high.tolist()

        self.parameters, substitution = self._parameters(parameters)
        self._substitution = substitution
        self.lower = self._bound_list("lower", lower)
        self.upper = self._bound_list("upper", upper)
        self.anchor_exprs = None if anchor is None else self._bound_list("anchor", anchor)
        self.predicates = self._predicates(predicates)
        self.relations = self._relations(relations)
        self._compile_evaluators()
        self._smoke_test()

    def _obs_names(self, obs: Any) -> tuple[str, ...]:
        import sympy as sp

        if isinstance(obs, (str, sp.Basic)) or not isinstance(obs, Iterable):
            raise _FieldError("obs", "expected a list of sympy Symbols or names, one per observation dim")
        names_: list[str] = []
        for item in obs:
            label = item.name if isinstance(item, sp.Symbol) else item
            if not isinstance(label, str) or not _NAME_RE.match(label):
                raise _FieldError("obs", f"{item!r} is not a Symbol or a valid identifier")
            names_.append(label)
        if not names_:
            raise _FieldError("obs", "no observation symbols")
        if len(set(names_)) != len(names_):
            dup = next(n for n in names_ if names_.count(n) > 1)
            raise _FieldError("obs", f"duplicate observation name {dup!r}")
        return tuple(names_)

    def _parameters(self, parameters: Any) -> tuple[dict[str, float], dict[str, Any]]:
        import sympy as sp

        if parameters is None:
            return {}, {}
        if not isinstance(parameters, dict):
            raise _FieldError("parameters", f"expected a dict name -> number, got {type(parameters).__name__}")
        values: dict[str, float] = {}
        exact: dict[str, Any] = {}
        for key, value in parameters.items():
            label = key.name if isinstance(key, sp.Symbol) else key
            if not isinstance(label, str) or not _NAME_RE.match(label):
                raise _FieldError("parameters", f"{key!r} is not a Symbol or a valid name")
            if label in self.obs_names:
                raise _FieldError("parameters", f"{label!r} is also an observation name")
            exact[label] = _exact(f"parameters[{label}]", value)
            values[label] = float(exact[label])
        return values, exact

    def _resolve(self, field: str, expr: Any) -> Any:
        """Map free symbols by *name* to the canonical obs symbols / parameter values."""
        import sympy as sp

        mapping = {}
        by_name = dict(zip(self.obs_names, self.symbols))
        for sym in expr.free_symbols:
            if sym.name in self._substitution:
                mapping[sym] = self._substitution[sym.name]
            elif sym.name in by_name:
                if sym != by_name[sym.name]:  # same name, other assumptions: unify
                    mapping[sym] = by_name[sym.name]
            else:
                known = ", ".join(list(self.obs_names) + list(self._substitution))
                raise _FieldError(field, f"unknown name {sym.name!r} (known: {known})")
        if not mapping:
            return expr
        resolved = expr.xreplace(mapping)
        for number in resolved.atoms(sp.Rational):  # p**100 of a large parameter p
            _check_size(field, number)
        return resolved

    def _bound_list(self, field: str, values: Any) -> list[Any]:
        import sympy as sp

        if isinstance(values, (str, sp.Basic)) or not isinstance(values, (list, tuple)):
            raise _FieldError(field, f"expected a list with one expression per action dim ({self.act_dim})")
        if len(values) != self.act_dim:
            raise _FieldError(field, f"expected {self.act_dim} expression(s) (one per action dim), got {len(values)}")
        out = []
        for j, value in enumerate(values):
            label = f"{field}[{j}]"
            expr = _evaluated_relations(_runtime_constants(self._resolve(label, _sympify(label, value))))
            if expr.has(sp.nan, sp.zoo):
                raise _FieldError(label, f"evaluates to a non-number ({expr})")
            out.append(expr)
        return out

    def _predicates(self, predicates: Any) -> dict[str, Any]:
        if predicates is None:
            return {}
        if not isinstance(predicates, dict):
            raise _FieldError("predicates", "expected a dict name -> boolean expression")
        out = {}
        for key, value in predicates.items():
            if not isinstance(key, str):
                raise _FieldError("predicates", f"predicate names must be strings, got {key!r}")
            out[key] = self._resolve(f"predicates[{key}]", _sympify(f"predicates[{key}]", value, boolean=True))
        return out

    def _relations(self, relations: Any) -> list[Any]:
        import sympy as sp

        if relations is None:
            return []
        if not isinstance(relations, (list, tuple)):
            raise _FieldError("relations", "expected a list of expressions that equal 0 on every state")
        out = []
        for j, value in enumerate(relations):
            label = f"relations[{j}]"
            if isinstance(value, sp.Equality):
                value = value.lhs - value.rhs
            out.append(self._resolve(label, _sympify(label, value)))
        return out

    def _compile_evaluators(self) -> None:
        exprs = list(self.lower) + list(self.upper)
        try:
            self._np_fn = _compile(exprs, self.symbols, "numpy")
            self._scalar_fn = _compile(exprs, self.symbols, "math")
            self._torch_fn = None  # compiled on first use: importing torch is slow
            if self.anchor_exprs is not None:
                self._np_anchor = _compile(self.anchor_exprs, self.symbols, "numpy")
        except (ValueError, SyntaxError, TypeError) as err:
            raise _FieldError("lower/upper", f"cannot compile: {err}") from None

    def _smoke_test(self) -> None:
        """Evaluate once at the domain centre: a bound that is not a number fails here, early."""
        centre = (self.obs_low + self.obs_high) / 2
        with np.errstate(all="ignore"):
            try:
                values = self._np_fn(*centre[:, None])
            except Exception as err:  # noqa: BLE001  (user code: report, never a traceback)
                raise _FieldError(
                    "lower/upper", f"evaluating at the domain centre failed: {type(err).__name__}: {err}"
                ) from None
        for j, v in enumerate(values):
            arr = np.asarray(v)
            if arr.dtype.kind not in "fiub":
                field = ("lower" if j < self.act_dim else "upper") + f"[{j % self.act_dim}]"
                raise _FieldError(field, f"evaluates to a non-number ({arr.dtype})")

    # -- identity ----------------------------------------------------------------------------------
    @property
    def content_hash(self) -> str:
        """sha256 hex of the spec's source file -- and of the file that called ``Spec(...)`` when
        that is another one (a shared builder) -- falling back to the symbolic content."""
        digest = hashlib.sha256()
        try:
            for path in dict.fromkeys([self.source, self._built_in]):
                digest.update(Path(path).read_bytes())
        except OSError:
            return hashlib.sha256(repr(self).encode()).hexdigest()
        return digest.hexdigest()

    @property
    def built_hash(self) -> str:
        """sha256 hex of the spec *as built*: name, env, domain, action box, parameters and the exact
        expressions (sympy ``srepr``). :attr:`content_hash` names the source; this names what it
        built, so two loads of one source that built different specs (a module reading ``random``,
        the time or a file) differ here. Compare it where a spec crosses processes.

        >>> load("pendulum-stabilize").built_hash == load("pendulum-stabilize").built_hash
        True
        """
        self.ensure_as_built()  # so the cached digest is still the spec's
        if "_built_hash" not in self.__dict__:
            object.__setattr__(self, "_built_hash", hashlib.sha256(self._canonical().encode()).hexdigest())
        return self.__dict__["_built_hash"]

    def _canonical(self) -> str:
        import sympy as sp

        def arrays(*values: np.ndarray) -> list[str]:
            return [f"{v.dtype.str}:{v.shape}:{v.tobytes().hex()}" for v in values]

        def exprs(values: Any) -> list[str] | None:
            return None if values is None else [sp.srepr(v) for v in values]

        parts = {
            "name": self.name,
            "env_id": self.env_id,
            "env_kwargs": repr(sorted(self.env_kwargs.items(), key=repr)),
            "obs": list(self.obs_names),
            "boxes": arrays(self.obs_low, self.obs_high, self.act_low, self.act_high),
            "parameters": sorted((k, sp.srepr(v)) for k, v in self._substitution.items()),
            "lower": exprs(self.lower),
            "upper": exprs(self.upper),
            "anchor": exprs(self.anchor_exprs),
            "relations": exprs(self.relations),
            "predicates": sorted((k, sp.srepr(v)) for k, v in self.predicates.items()),
        }
        return repr(sorted(parts.items()))

    @property
    def has_anchor(self) -> bool:
        return self.anchor_exprs is not None

    def __repr__(self) -> str:
        return (
            f"Spec(name={self.name!r}, env_id={self.env_id!r}, obs={self.obs_names}, "
            f"lower={self.lower}, upper={self.upper}, anchor={self.anchor_exprs})"
        )

    # -- evaluation ----------------------------------------------------------------------------------
    def _as_batch(self, obs: Any) -> tuple[np.ndarray, bool]:
        try:
            arr = np.asarray(obs, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise SpecError(f"spec '{self.name}': observation is not numeric ({err})") from None
        single = arr.ndim == 1
        if single:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != self.obs_dim:
            raise SpecError(
                f"spec '{self.name}': expected obs of shape (batch, {self.obs_dim}) or "
                f"({self.obs_dim},), got {np.shape(obs)}"
            )
        if not np.all(np.isfinite(arr)):
            row = int(np.argmax(~np.all(np.isfinite(arr), axis=1)))
            raise SpecError(f"spec '{self.name}': non-finite observation at row {row}: {arr[row].tolist()}")
        return arr, single

    def _evaluate_batch(self, arr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = arr.shape[0]
        with np.errstate(all="ignore"):
            values = self._np_fn(*arr.T)
        out = np.empty((2 * self.act_dim, n), dtype=np.float64)
        for j, v in enumerate(values):
            out[j] = v
        return out[: self.act_dim].T, out[self.act_dim :].T

    def evaluate_unguarded(self, obs: Any) -> tuple[np.ndarray, np.ndarray]:
        """(low, high), each (batch, act_dim), **without** the runtime guard (NaN / empty allowed).

        For the verifier and the fuzzer, which must see violations instead of an exception.
        """
        arr, _ = self._as_batch(obs)
        return self._evaluate_batch(arr)

    def bounds(self, obs: Any) -> tuple[np.ndarray, np.ndarray]:
        """Evaluate a_L(s), a_U(s) behind the runtime guard (see the module docstring).

        :param obs: shape (batch, obs_dim) or (obs_dim,).
        :returns: ``(low, high)`` float64, shape (batch, act_dim) or (act_dim,), finite, with
            ``act_low <= low <= high <= act_high`` in every row.
        :raises SpecError: non-finite obs, a bound that is not a finite number, low > high or a
            bound outside the action space by more than the rounding tolerance.
        """
        if isinstance(obs, np.ndarray) and obs.ndim == 1 and obs.shape[0] == self.obs_dim:
            result = self._bounds_single(obs.tolist())
            if result is not None:
                return result
        arr, single = self._as_batch(obs)
        low, high = self._evaluate_batch(arr)
        low, high = self._guard(arr, low, high)
        return (low[0], high[0]) if single else (low, high)

    def _bounds_single(self, values: list) -> tuple[np.ndarray, np.ndarray] | None:
        """The batch-1 fast path; None -> let the vectorized path repair or diagnose."""
        for v in values:
            if not (-math.inf < v < math.inf):
                return None
        try:
            out = self._scalar_fn(*values)
        except (ValueError, ZeroDivisionError, OverflowError, TypeError):
            return None  # sqrt of a negative etc.: the vectorized path reports it
        d = self.act_dim
        act_low, act_high = self._act_low_list, self._act_high_list
        for j in range(d):
            lo, hi = out[j], out[j + d]
            if not (act_low[j] <= lo <= hi <= act_high[j]):  # also False for NaN
                return None
        both = np.array(out, dtype=np.float64)
        return both[:d], both[d:]

    def _guard(self, arr: np.ndarray, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Enforce at run time what ``sdab check`` proves: finite, inside the action space, a_L <= a_U.

        A deviation within :data:`ROUNDING_TOLERANCE` (relative, at least absolute) is a float
        effect of an obligation that holds exactly: the bound is moved onto the action limit, and an
        interval inverted by rounding becomes the interval between its two ends. Anything larger raises.
        """
        finite = np.isfinite(low) & np.isfinite(high)
        if not finite.all():
            i, j = (int(k) for k in np.argwhere(~finite)[0])
            raise SpecError(
                f"spec '{self.name}': bound is not a finite number in action dim {j} at obs "
                f"{arr[i].tolist()} (a_L={float(low[i, j])}, a_U={float(high[i, j])}): no Piecewise case matches, "
                f"or sqrt/log/division is out of its domain; run `sdab check {self.name}`"
            )
        act_low, act_high = self.act_low[None, :], self.act_high[None, :]
        for bound, limit, outside in ((low, act_low, low < act_low), (high, act_high, high > act_high)):
            far = outside & (np.abs(bound - limit) > _tolerance(limit))
            if far.any():
                i, j = (int(k) for k in np.argwhere(far)[0])
                raise SpecError(
                    f"spec '{self.name}': bounds outside the action space in dim {j} at obs {arr[i].tolist()}: "
                    f"[a_L, a_U] = [{float(low[i, j])!r}, {float(high[i, j])!r}] not inside "
                    f"[{float(self.act_low[j])!r}, {float(self.act_high[j])!r}]; run `sdab check {self.name}`"
                )
        if (low < act_low).any() or (high > act_high).any():
            low, high = np.maximum(low, act_low), np.minimum(high, act_high)
        inverted = low > high
        if inverted.any():
            far = inverted & (low - high > _tolerance(np.maximum(np.abs(low), np.abs(high))))
            if far.any():
                i, j = (int(k) for k in np.argwhere(far)[0])
                raise SpecError(
                    f"spec '{self.name}': empty action interval in dim {j} at obs {arr[i].tolist()}: "
                    f"a_L={float(low[i, j])!r} > a_U={float(high[i, j])!r}; refusing to hand an inverted interval to "
                    f"a rescaler; run `sdab check {self.name}`"
                )
            # the interval between the two float values, not their midpoint: where one bound is a
            # number of the env's dtype (a float32 observation, as check's non-empty proof takes it),
            # the midpoint of two floats a few ulps apart is none and the rescaler refused
            swapped_low, swapped_high = np.clip(high, act_low, act_high), np.clip(low, act_low, act_high)
            low, high = np.where(inverted, swapped_low, low), np.where(inverted, swapped_high, high)
        return low, high

    def anchor_unguarded(self, obs: Any) -> np.ndarray | None:
        """a_0(s) (batch, act_dim) without the finiteness guard (for the verifier); None if none."""
        if self.anchor_exprs is None:
            return None
        arr, _ = self._as_batch(obs)
        with np.errstate(all="ignore"):
            values = self._np_anchor(*arr.T)
        out = np.empty((self.act_dim, arr.shape[0]), dtype=np.float64)
        for j, v in enumerate(values):
            out[j] = v
        return out.T

    def anchor(self, obs: Any) -> np.ndarray | None:
        """a_0(s), float64 of shape (batch, act_dim) or (act_dim,); None if the spec has no anchor."""
        if self.anchor_exprs is None:
            return None
        arr, single = self._as_batch(obs)
        with np.errstate(all="ignore"):
            values = self._np_anchor(*arr.T)
        out = np.empty((self.act_dim, arr.shape[0]), dtype=np.float64)
        for j, v in enumerate(values):
            out[j] = v
        if not np.all(np.isfinite(out)):
            raise SpecError(f"spec '{self.name}': anchor is not a finite number at some observation")
        return out.T[0] if single else out.T

    def bounds_torch(self, obs: Any) -> tuple[Any, Any]:
        """Torch evaluator: same contract as :meth:`bounds`, tensors of the input's dtype.

        Computed in float64, then rounded *inward* to the input dtype (low up, high down), so the
        returned interval lies inside the exact one; an interval with no number of that dtype
        inside raises :class:`SpecError`.
        """
        import torch

        if not isinstance(obs, torch.Tensor):
            raise SpecError(f"spec '{self.name}': bounds_torch expects a torch.Tensor, got {type(obs).__name__}")
        if not obs.is_floating_point():
            obs = obs.to(torch.get_default_dtype())
        single = obs.dim() == 1
        x = obs.unsqueeze(0) if single else obs
        if x.dim() != 2 or x.shape[1] != self.obs_dim:
            raise SpecError(
                f"spec '{self.name}': expected obs of shape (batch, {self.obs_dim}) or "
                f"({self.obs_dim},), got {tuple(obs.shape)}"
            )
        if not bool(torch.isfinite(x).all()):
            raise SpecError(f"spec '{self.name}': non-finite observation")
        x64 = x.to(torch.float64)
        if self._torch_fn is None:
            self._torch_fn = _compile(list(self.lower) + list(self.upper), self.symbols, "torch")
        values = self._torch_fn(*x64.unbind(1))
        cols = [torch.as_tensor(v, dtype=torch.float64, device=x.device).expand(x.shape[0]) for v in values]
        low64 = torch.stack(cols[: self.act_dim], dim=1)
        high64 = torch.stack(cols[self.act_dim :], dim=1)
        low, high = _inward(low64, high64, obs.dtype)
        act_low = torch.tensor(self._act_low_list, dtype=torch.float64, device=x.device)
        act_high = torch.tensor(self._act_high_list, dtype=torch.float64, device=x.device)
        low_back, high_back = low.to(torch.float64), high.to(torch.float64)
        if (
            not bool((torch.isfinite(low) & torch.isfinite(high)).all())
            or bool((low > high).any())
            or bool((low_back < act_low).any())
            or bool((high_back > act_high).any())
        ):
            low_np, high_np = self._guard(
                x64.detach().cpu().numpy(), low64.detach().cpu().numpy(), high64.detach().cpu().numpy()
            )
            low, high = _inward(
                torch.as_tensor(low_np, device=x.device), torch.as_tensor(high_np, device=x.device), obs.dtype
            )
            if bool((low > high).any()):
                i, j = (int(k) for k in torch.nonzero(low > high)[0])
                raise SpecError(
                    f"spec '{self.name}': no {obs.dtype} number inside the interval [{low_np[i, j]!r}, "
                    f"{high_np[i, j]!r}] in dim {j}"
                )
        return (low[0], high[0]) if single else (low, high)


#: a bound outside the action space, or an inverted interval, by at most this much (relative to
#: max(1, |value|)) is a rounding effect of the compiled float evaluator; the guard repairs it.
ROUNDING_TOLERANCE = 1e-12


def _tolerance(value: Any) -> Any:
    return ROUNDING_TOLERANCE * np.maximum(1.0, np.abs(value))


def switching_expressions(spec: Spec, domain_zeros: bool = True) -> list[Any]:
    """Expressions g whose zero set is a switching point of the spec's bounds, sorted and unique.

    Predicates and Piecewise conditions (lhs - rhs), Min/Max ties, Abs arguments and, with
    ``domain_zeros``, the bases of sqrt / negative powers (where a bound stops being defined). The
    falsifier of :mod:`sdab_verify.check` and :mod:`sdab_verify.strategies` probe on and next to them.
    Sorted by their text: sympy's traversal order follows hash order, and draws must replay in any process.
    """
    import itertools

    import sympy as sp

    exprs = list(spec.lower) + list(spec.upper) + list(spec.anchor_exprs or []) + list(spec.predicates.values())
    found: list[Any] = []
    for e in exprs:
        for node in sp.preorder_traversal(e):
            if isinstance(node, sp.core.relational.Relational):
                found.append(node.lhs - node.rhs)
            elif isinstance(node, (sp.Min, sp.Max)):
                found += [a - b for a, b in itertools.combinations(node.args, 2)]
            elif isinstance(node, sp.Abs):
                found.append(node.args[0])
            elif domain_zeros and isinstance(node, sp.Pow) and not (node.exp.is_Integer and node.exp > 0):
                found.append(node.base)
    unique: dict[str, Any] = {}
    # each printed once (printing dominated: highway's ~2,000 candidates were printed twice, and each
    # compared with every kept one); equal expressions print alike, so the text alone deduplicates
    for text, g in sorted(((str(g), g) for g in found if g.free_symbols), key=lambda pair: pair[0]):
        unique.setdefault(text, g)
    return list(unique.values())


def _inward(low64: Any, high64: Any, dtype: Any) -> tuple[Any, Any]:
    """Cast to ``dtype`` rounding low up and high down (never outward)."""
    import torch

    if dtype == torch.float64:
        return low64, high64
    low, high = low64.to(dtype), high64.to(dtype)
    inf = torch.tensor(float("inf"), dtype=dtype, device=low.device)
    low = torch.where(low.to(torch.float64) < low64, torch.nextafter(low, inf), low)
    high = torch.where(high.to(torch.float64) > high64, torch.nextafter(high, -inf), high)
    return low, high


# ---------------------------------------------------------------------------------------------
# Loading
# ---------------------------------------------------------------------------------------------
_AS_PRINTED_SUFFIX = "-as-printed"
_BOUNDS_PACKAGE = "sdab_verify.bounds"
_CACHE: dict[tuple[str, str], Spec] = {}


def _bounds_dir(sub: str = "") -> Path:
    package = importlib.import_module(_BOUNDS_PACKAGE + (f".{sub}" if sub else ""))
    return Path(package.__file__).parent


def names(include_as_printed: bool = False) -> list[str]:
    """Names of the shipped specs (``bounds/*.py``); optionally the paper's verbatim versions.

    :param include_as_printed: also list ``<name>-as-printed`` (``bounds/paper_as_printed/*.py``).
    """
    found = [
        m.name.replace("_", "-")
        for m in pkgutil.iter_modules([str(_bounds_dir())])
        if not m.ispkg and not m.name.startswith("_")
    ]
    if include_as_printed:
        found += [
            m.name.replace("_", "-") + _AS_PRINTED_SUFFIX
            for m in pkgutil.iter_modules([str(_bounds_dir("paper_as_printed"))])
            if not m.ispkg and not m.name.startswith("_")
        ]
    return sorted(found)


def load(name_or_path: str | Spec) -> Spec:
    """Load a spec by shipped name (``pendulum-stabilize``) or path (``path/to/spec.py[:NAME]``).

    :param name_or_path: a shipped name, ``<name>-as-printed``, or a file path with an optional
        ``:NAME`` of the module attribute (default ``SPEC``). A :class:`Spec` is returned as is.
    :raises SpecError: unknown name, missing file, or a malformed spec (file and field named).
    """
    if isinstance(name_or_path, Spec):
        return name_or_path
    if not isinstance(name_or_path, str) or not name_or_path:
        raise SpecError(f"expected a spec name or path, got {name_or_path!r}")
    path, attr = _split_path(name_or_path)
    if path is not None:
        return _load_file(path, attr)
    return _load_shipped(name_or_path)


def _split_path(text: str) -> tuple[Path | None, str]:
    head, sep, tail = text.rpartition(":")
    if sep and head.endswith(".py") and _NAME_RE.match(tail):
        return Path(head), tail
    if text.endswith(".py") or "/" in text or "\\" in text:
        return Path(text), "SPEC"
    return None, "SPEC"


def _load_shipped(name: str) -> Spec:
    sub = ""
    base = name
    if name.endswith(_AS_PRINTED_SUFFIX):
        sub, base = "paper_as_printed", name[: -len(_AS_PRINTED_SUFFIX)]
    if name not in names(include_as_printed=True):
        raise SpecError(
            f"unknown spec {name!r}; shipped: {', '.join(names(True))} (or give a path like my_spec.py:SPEC)"
        )
    module_name = f"{_BOUNDS_PACKAGE}.{sub + '.' if sub else ''}{base.replace('-', '_')}"
    path = _bounds_dir(sub) / f"{base.replace('-', '_')}.py"
    key = (str(path), "SPEC")
    if key not in _CACHE:
        module = _execute(path, lambda: importlib.import_module(module_name))
        _CACHE[key] = _spec_attribute(module, "SPEC", path)
        _CACHE[key].source = str(path)
        _CACHE[key].reference = name
    return _CACHE[key]


def _load_file(path: Path, attr: str) -> Spec:
    if not path.is_file():
        raise SpecError(f"{path}: spec file not found")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    module_name = f"_sdab_user_spec_{digest}"

    def run() -> Any:
        spec_obj = importlib.util.spec_from_file_location(module_name, path)
        if spec_obj is None or spec_obj.loader is None:
            raise SpecError(f"{path}: cannot be imported as a Python module")
        module = importlib.util.module_from_spec(spec_obj)
        spec_obj.loader.exec_module(module)
        return module

    # run twice: a module that builds a different spec on each run (random, the time, a counter
    # file) has no identity -- what is checked would not be what runs
    spec = _spec_attribute(_execute(path, run), attr, path)
    with warnings.catch_warnings():  # the first run said it all (gym.register's "Overriding environment")
        warnings.simplefilter("ignore")
        again = _spec_attribute(_execute(path, run), attr, path)
    if spec.built_hash != again.built_hash:
        raise SpecError(
            f"{path}: spec '{spec.name}': builds a different spec each time the module runs ({_first_difference(spec, again)}); "
            "a spec file must be a pure module (no random, time or changing files): the same source must build the same Spec"
        )
    spec.source = str(path)
    spec.reference = f"{path.resolve()}:{attr}"  # reloads this very spec from any directory
    return spec


def _first_difference(first: Spec, second: Spec) -> str:
    for field in ("name", "env_id", "obs_low", "obs_high", "act_low", "act_high", "lower", "upper", "anchor_exprs"):
        a, b = getattr(first, field), getattr(second, field)
        if (a.tobytes() != b.tobytes()) if isinstance(a, np.ndarray) else (str(a) != str(b)):
            return f"{field}: {_short(a)} then {_short(b)}"
    return "parameters, predicates, relations or env_kwargs differ"


def _short(value: Any) -> str:
    text = str(value.tolist() if isinstance(value, np.ndarray) else value)
    return text if len(text) <= 60 else text[:57] + "..."


def _execute(path: Path, run: Callable[[], Any]) -> Any:
    """Run a spec module; any failure becomes one SpecError line naming the file."""
    try:
        return run()
    except SpecError:
        raise
    except SyntaxError as err:
        raise SpecError(f"{path}: syntax error at line {err.lineno}: {err.msg}") from None
    except KeyboardInterrupt:
        raise
    except SystemExit as err:  # sys.exit(0) in a spec would end `sdab check` "successfully", unchecked
        line = _user_line(err, path)
        raise SpecError(f"{path}{line}: the spec module called sys.exit({err.code!r}) while loading") from None
    except BaseException as err:  # noqa: BLE001  (user code: report, never a traceback)
        line = _user_line(err, path)
        raise SpecError(f"{path}{line}: error while executing the spec: {type(err).__name__}: {err}") from None


def _user_line(err: BaseException, path: Path) -> str:
    tb = err.__traceback__
    line = ""
    while tb is not None:
        if Path(tb.tb_frame.f_code.co_filename).resolve() == path.resolve():
            line = f":{tb.tb_lineno}"
        tb = tb.tb_next
    return line


def _spec_attribute(module: Any, attr: str, path: Path) -> Spec:
    if not hasattr(module, attr):
        raise SpecError(f"{path}: field '{attr}': missing (the module must define {attr} = Spec(...))")
    spec = getattr(module, attr)
    if type(spec) is not Spec:  # a subclass could override bounds() / the guard: what is checked must be what runs
        kind = "a subclass of Spec" if isinstance(spec, Spec) else "got"
        raise SpecError(f"{path}: field '{attr}': expected a sdab_verify.spec.Spec, {kind} {type(spec).__name__}")
    spec.ensure_as_built()
    return spec
