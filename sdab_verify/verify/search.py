"""Branch and bound over the spec's domain: every cell ends proved, counterexample, excluded or unknown.

Per batch of cells (largest first, so the decided share grows fastest):

1. **excluded** -- a relation (e.g. cos²θ + sin²θ - 1) is, by ``mpmath.iv``, farther than the
   tolerance from 0 on the whole cell: no state of the domain lies in it;
2. **proved** -- the sound action bounds (:mod:`.propagate`) lie inside the sound bound enclosures
   (:mod:`.spec_bounds`) with a margin for the spec's float64 evaluator, in every action dim;
3. otherwise candidate states (centre, corners of the linear bounds' extremes, random points),
   projected onto the relations, rounded to float32 and re-executed through the real policy and
   the spec's evaluator: a confirmed violation makes the cell a **counterexample** (split further
   while coarser than the resolution, so the violation region gets its shape);
4. otherwise split along the dimension with the largest normalised width times sensitivity; a cell
   at the minimum width is a leaf and goes to Marabou (:mod:`.marabou`); a Marabou witness that is
   not a confirmed violation (spurious: relations, the spec varying over the cell) refines the cell
   down to a hard floor; whatever is left when the budget is spent is **unknown**.

Every split is recorded in a tree (:class:`CellTree`) so that points can be located in the final
partition (the pictures). (Somewhat over 600 lines: the search, its candidates and its leaf queries
share one cell tree and its bookkeeping.)
"""

from __future__ import annotations

import dataclasses
import heapq
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from sdab_verify.errors import SdabError
from sdab_verify.spec import Spec
from sdab_verify.verify.measure import Measure
from sdab_verify.verify.network import ActorNet, policy_actions, policy_actions_one_by_one
from sdab_verify.verify.propagate import (
    action_bounds,
    execution_error_at,
    float32_box,
    network_input_box,
    pre_activation_bounds,
    squash_error,
    squash_interval,
)
from sdab_verify.verify.spec_bounds import SPEC_REL, SpecEnclosure
from sdab_verify.vocab import COUNTEREXAMPLE, PROVED, UNKNOWN

EXCLUDED = "excluded"
#: verdict code per leaf in :class:`CellTree` (``OPEN`` while still queued)
CODES = {"open": 0, PROVED: 1, COUNTEREXAMPLE: 2, UNKNOWN: 3, EXCLUDED: 4}


@dataclasses.dataclass
class Options:
    """Knobs of the search (defaults documented in docs/verify.md).

    :param budget_s: wall-clock budget for the whole search.
    :param batch: cells bounded together (vectorized).
    :param relation_tol: a state satisfies a relation r when |r(s)| <= this.
    :param min_width: leaf size, as a fraction of the domain's width in every dim.
    :param resolution: counterexample cells are split until this fraction of the domain width.
    :param samples: random candidate states per undecided cell (besides centre and extremes).
    :param marabou: send leaves to Marabou (when it is installed and reads the network).
    :param leaf_timeout_s: Marabou timeout per query.
    :param crown: tighten IBP with CROWN.
    :param property: ``"bounds"`` (a_L <= a <= a_U) or ``"finite"`` (the action is a finite number).
    :param seed: seed of the random candidates.
    """

    budget_s: float = 600.0
    batch: int = 128
    relation_tol: float = 1e-6
    min_width: float = 2.0**-9
    resolution: float = 2.0**-6
    samples: int = 4
    marabou: bool = True
    leaf_timeout_s: float = 5.0
    crown: bool = True
    property: str = "bounds"
    seed: int = 0

    def __post_init__(self) -> None:
        # checked here, not only by the CLI: a negative relation_tol excludes cells that hold states
        # of the domain (a proof of the rest is no proof of the domain), NaN widths never split
        for name in ("budget_s", "relation_tol", "min_width", "resolution", "leaf_timeout_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise SdabError(f"verify: option {name} must be a positive finite number, got {value!r}")
        for name in ("batch", "samples"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= (1 if name == "batch" else 0)):
                raise SdabError(
                    f"verify: option {name} must be a {'positive' if name == 'batch' else 'non-negative'} "
                    f"integer, got {value!r}"
                )
        if self.property not in ("bounds", "finite"):
            raise SdabError(f"verify: option property must be 'bounds' or 'finite', got {self.property!r}")


class CellTree:
    """The partition: node i has a box, and either two children (split dim, value) or a verdict."""

    def __init__(self, lo: np.ndarray, hi: np.ndarray) -> None:
        self.lo, self.hi = [lo], [hi]
        self.split_dim, self.split_val = [-1], [0.0]
        self.left, self.right = [-1], [-1]
        self.verdict = [CODES["open"]]

    def add(self, lo: np.ndarray, hi: np.ndarray) -> int:
        self.lo.append(lo)
        self.hi.append(hi)
        self.split_dim.append(-1)
        self.split_val.append(0.0)
        self.left.append(-1)
        self.right.append(-1)
        self.verdict.append(CODES["open"])
        return len(self.lo) - 1

    def split(self, node: int, dim: int) -> tuple[int, int]:
        """Bisect at the midpoint (both children hold it)."""
        mid = 0.5 * (self.lo[node][dim] + self.hi[node][dim])
        return self.split_at(node, dim, mid, mid)

    def split_at(self, node: int, dim: int, left_hi: float, right_lo: float) -> tuple[int, int]:
        """Children [lo, left_hi] and [right_lo, hi] in ``dim``; a point goes right when >= right_lo."""
        lo, hi = self.lo[node], self.hi[node]
        lh, rl = hi.copy(), lo.copy()
        lh[dim], rl[dim] = left_hi, right_lo
        a, b = self.add(lo, lh), self.add(rl, hi)
        self.split_dim[node], self.split_val[node] = dim, right_lo
        self.left[node], self.right[node] = a, b
        return a, b

    def locate(self, points: np.ndarray) -> np.ndarray:
        """Leaf verdict code of every point (batch, dim); points outside the root get ``open``."""
        return np.array(self.verdict)[self.leaf_ids(points)]

    def leaf_ids(self, points: np.ndarray) -> np.ndarray:
        """The leaf cell index of every point (batch, dim)."""
        sd, sv = np.array(self.split_dim), np.array(self.split_val)
        left, right = np.array(self.left), np.array(self.right)
        node = np.zeros(len(points), dtype=np.int64)
        for _ in range(200):
            inner = sd[node] >= 0
            if not inner.any():
                break
            idx = np.where(inner)[0]
            go_right = points[idx, sd[node[idx]]] >= sv[node[idx]]
            node[idx] = np.where(go_right, right[node[idx]], left[node[idx]])
        return node

    def leaves(self) -> list[int]:
        return [i for i, d in enumerate(self.split_dim) if d < 0]


@dataclasses.dataclass
class Counterexample:
    """A confirmed violation: the float32 state, the policy's action and the spec's bounds there."""

    state: list[float]
    action: list[float]
    low: list[float]
    high: list[float]
    violation: float
    dim: int
    side: str
    found_by: str

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class Search:
    """One verification run (see the module docstring).

    :param agent: the loaded agent (re-executes candidates).
    :param net: its actor.
    :param spec: the spec (domain, bounds, relations).
    :param options: :class:`Options`.
    :param marabou: a :class:`~sdab_verify.verify.marabou.MarabouBackend` or None.
    :param on_progress: called with (elapsed_s, decided_share) after every batch.
    """

    def __init__(
        self,
        agent: Any,
        net: ActorNet,
        spec: Spec,
        options: Options,
        marabou: Any = None,
        on_progress: Callable[[float, float], None] | None = None,
    ) -> None:
        self.agent, self.net, self.spec, self.opt = agent, net, spec, options
        self.marabou = marabou
        self.enclosure = SpecEnclosure(spec)
        self.domain_lo = np.asarray(spec.obs_low, dtype=np.float64)
        self.domain_hi = np.asarray(spec.obs_high, dtype=np.float64)
        self.width = np.where(self.domain_hi > self.domain_lo, self.domain_hi - self.domain_lo, 1.0)
        self.tree = CellTree(self.domain_lo.copy(), self.domain_hi.copy())
        self.measure = Measure(spec)
        self.volume = {PROVED: 0.0, COUNTEREXAMPLE: 0.0, UNKNOWN: 0.0, EXCLUDED: 0.0}
        self.cells = {PROVED: 0, COUNTEREXAMPLE: 0, UNKNOWN: 0, EXCLUDED: 0}
        self.counterexamples: list[Counterexample] = []
        self.known_cex: dict[int, np.ndarray] = {}  # cell -> a confirmed violating state in it
        self._seen_states: set[tuple[float, ...]] = set()
        self.n_counterexamples = 0
        self.stats = {
            "batches": 0,
            "marabou_queries": 0,
            "marabou_proved": 0,
            "marabou_sat": 0,
            "marabou_spurious": 0,
            "spurious_refinements": 0,
        }
        self.history: list[tuple[float, float]] = []
        self.rng = np.random.default_rng(options.seed)
        self.on_progress = on_progress
        self._sensitivity = self._input_sensitivity()
        self._depends = np.array(self.enclosure.depends_on(), dtype=float)
        self._relations = _compile_relations(spec)
        self._thresholds = _axis_thresholds(spec, self.domain_lo, self.domain_hi)
        self.batch, crown = _batch_for_memory(net, options.batch, options.crown)
        if crown != options.crown:
            self.opt = dataclasses.replace(options, crown=False)
            self.stats["crown_off_for_memory"] = 1

    # -- shares --------------------------------------------------------------------------------
    def total_volume(self) -> float:
        """Measures are fractions of the domain (:mod:`.measure`): the whole domain is 1."""
        return 1.0

    def decided_share(self) -> float:
        live = self.total_volume() - self.volume[EXCLUDED]
        return 1.0 if live <= 0 else (self.volume[PROVED] + self.volume[COUNTEREXAMPLE]) / live

    def _cell_volume(self, node: int) -> float:
        return self.measure(self.tree.lo[node], self.tree.hi[node])

    def _finish(self, node: int, verdict: str) -> None:
        self.tree.verdict[node] = CODES[verdict]
        self.volume[verdict] += self._cell_volume(node)
        self.cells[verdict] += 1

    # -- main loop ---------------------------------------------------------------------------------
    def run(self) -> None:
        start = time.monotonic()
        deadline = start + self.opt.budget_s
        heap: list[tuple[float, int]] = [(-self._cell_volume(0), 0)]
        per_cell = 0.0  # seconds per cell in the last batch: a wide actor costs ~1 s of CROWN per cell
        while heap and time.monotonic() < deadline:
            size = min(self.batch, len(heap))
            if per_cell > 0:  # start no batch that would run past the deadline
                size = min(size, int((deadline - time.monotonic()) / per_cell))
                if size < 1:
                    break
            nodes = [heapq.heappop(heap)[1] for _ in range(size)]
            began = time.monotonic()
            for child in self._process(nodes, deadline):
                heapq.heappush(heap, (-self._cell_volume(child), child))
            per_cell = (time.monotonic() - began) / len(nodes)
            self.stats["batches"] += 1
            elapsed = time.monotonic() - start
            self.history.append((elapsed, self.decided_share()))
            if self.on_progress is not None:
                self.on_progress(elapsed, self.decided_share())
        for _, node in heap:  # budget spent: a queued cell known to hold a confirmed violation says so
            self._finish(node, COUNTEREXAMPLE if node in self.known_cex else UNKNOWN)
        self.history.append((time.monotonic() - start, self.decided_share()))

    def _process(self, nodes: list[int], deadline: float) -> list[int]:
        """Decide or split a batch of cells; returns the new (child) cells."""
        live = [n for n in nodes if not self._excluded(n)]
        if not live:
            return []
        lo = np.stack([self.tree.lo[n] for n in live])
        hi = np.stack([self.tree.hi[n] for n in live])
        a_lo, a_hi = action_bounds(self.net, lo, hi, crown=self.opt.crown)
        undecided = []
        for i, node in enumerate(live):
            if self._proved(node, a_lo[i], a_hi[i]):
                self._finish(node, PROVED)
            else:
                undecided.append(node)
        self._search_candidates([n for n in undecided if n not in self.known_cex])
        children: list[int] = []
        for node in undecided:
            if node in self.known_cex:
                if self._split_dim(node, self.opt.resolution) is not None:
                    parts = self._split(node, self.opt.resolution)
                    self._inherit(node, parts)
                    children += parts
                else:
                    self._finish(node, COUNTEREXAMPLE)
            elif (peeled := self._split_at_threshold(node)) is not None:  # at any width: bisection never isolates it
                children += peeled
            elif self._split_dim(node, self.opt.min_width) is not None:
                children += self._split(node, self.opt.min_width)
            else:
                children += self._leaf(node, deadline)
        return children

    # -- decisions ---------------------------------------------------------------------------------
    def _excluded(self, node: int) -> bool:
        if not self.spec.relations:
            return False
        if self.enclosure.relations_exclude(self.tree.lo[node], self.tree.hi[node], self.opt.relation_tol):
            self._finish(node, EXCLUDED)
            return True
        return False

    def _proved(self, node: int, a_lo: np.ndarray, a_hi: np.ndarray) -> bool:
        if not (np.all(np.isfinite(a_lo)) and np.all(np.isfinite(a_hi))):
            return False
        if self.opt.property == "finite":
            return True
        encl = self._guarded_bounds(self.tree.lo[node], self.tree.hi[node])
        for j, e in enumerate(encl):
            if e is None:
                return False
            (L_lo, L_hi), (U_lo, U_hi) = e
            if not (a_lo[j] >= L_hi + _spec_margin(L_lo, L_hi) and a_hi[j] <= U_lo - _spec_margin(U_lo, U_hi)):
                return False
        return True

    def _guarded_bounds(self, lo: np.ndarray, hi: np.ndarray) -> list[Any]:
        """The enclosures of a_L, a_U over the box as the monitors see them: ``Spec.bounds``'s guard
        moves a bound that leaves the action space by a rounding tolerance onto the limit."""
        out: list[Any] = []
        for j, e in enumerate(self.enclosure.bounds(lo, hi)):
            if e is None:
                out.append(None)
                continue
            (L_lo, L_hi), (U_lo, U_hi) = e
            a, b = float(self.spec.act_low[j]), float(self.spec.act_high[j])
            out.append(((max(L_lo, a), max(L_hi, a)), (min(U_lo, b), min(U_hi, b))))
        return out

    def _split_dim(self, node: int, fraction: float) -> int | None:
        """The dim to split: largest normalised width x (network sensitivity + spec dependence), among
        the dims wider than ``fraction`` of the domain that the network or the spec depends on."""
        rel = (self.tree.hi[node] - self.tree.lo[node]) / self.width
        weight = self._sensitivity + self._depends
        score = np.where((rel > fraction) & (weight > 0), rel * weight, -1.0)
        best = int(np.argmax(score))
        return best if score[best] > 0 else None

    def _split(self, node: int, fraction: float) -> list[int]:
        """Peel a switching plane of the spec off the cell if one crosses it, else bisect."""
        peeled = self._split_at_threshold(node)
        if peeled is not None:
            return peeled
        dim = self._split_dim(node, fraction)
        assert dim is not None
        return list(self.tree.split(node, dim))

    def _split_at_threshold(self, node: int) -> list[int] | None:
        """Where x_d = t switches the spec (t a float64), split into [lo, t⁻], [t, t], [t⁺, hi].

        A closed cell touching the plane holds states on both sides of the switch, so bisection
        never decides it; the three pieces cover every float64 state and each decides its
        comparisons. The middle piece has measure 0 (a state exactly on the plane, e.g.
        sin θ = 0, is still checked by its candidates)."""
        lo, hi = self.tree.lo[node], self.tree.hi[node]
        for dim, t in self._thresholds:
            if not (lo[dim] <= t <= hi[dim]) or lo[dim] == hi[dim]:
                continue
            pieces, rest = [], node
            if lo[dim] < t:
                left, rest = self.tree.split_at(rest, dim, float(np.nextafter(t, -np.inf)), t)
                pieces.append(left)
            if t < hi[dim]:
                point, right = self.tree.split_at(rest, dim, t, float(np.nextafter(t, np.inf)))
                pieces += [point, right]
            else:
                pieces.append(rest)
            return pieces
        return None

    def _input_sensitivity(self) -> np.ndarray:
        """Per input dim: |W_K|...|W_1| column sums times the domain width, normalised to max 1."""
        M = np.abs(self.net.weights[0])
        for W in self.net.weights[1:]:
            M = np.abs(W) @ M
        s = M.sum(axis=0) * self.width / self.net.input_std()  # per raw observation unit
        return s / max(float(s.max()), 1e-300)

    # -- counterexamples ------------------------------------------------------------------------------
    def _inherit(self, node: int, parts: list[int]) -> None:
        """The piece holding the parent's confirmed violation is known to hold one too."""
        state = self.known_cex[node]
        for part in parts:
            if np.all(self.tree.lo[part] <= state) and np.all(state <= self.tree.hi[part]):
                self.known_cex[part] = state
                return

    def _search_candidates(self, nodes: list[int]) -> None:
        """Concrete candidate states for each cell; cells with a confirmed violation go to ``known_cex``."""
        if not nodes:
            return
        points, owners = [], []
        for node in nodes:
            lo, hi = self.tree.lo[node], self.tree.hi[node]
            # centre, the two extreme corners (split planes such as sin θ = 0 are on them), random points
            cands = [0.5 * (lo + hi), lo, hi] + list(self.rng.uniform(lo, hi, size=(self.opt.samples, lo.size)))
            for c in cands:
                points.append(c)
                owners.append(node)
        states, ok = self._concretize(
            np.array(points), np.array([self.tree.lo[n] for n in owners]), np.array([self.tree.hi[n] for n in owners])
        )
        if ok.any():
            kept = np.where(ok)[0]
            for idx in self._confirm(states[ok], "bound propagation + sampling"):
                self.known_cex.setdefault(owners[int(kept[idx])], states[kept[idx]])

    def _concretize(self, points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project onto the relations, round to float32 inside the cell; ok = relations hold within tol."""
        x = points.copy()
        if self._relations is not None:
            x = self._relations.project(x)
        x = np.clip(x, lo, hi)
        lo32, hi32 = float32_box(lo, hi)
        x32 = np.clip(x.astype(np.float32).astype(np.float64), lo32, hi32)
        x32 = np.clip(x32, float32_box(self.domain_lo, self.domain_hi)[0], self.domain_hi)
        inside = np.all((x32 >= self.domain_lo) & (x32 <= self.domain_hi), axis=1)
        ok = inside & np.all(np.isfinite(x32), axis=1)
        if self._relations is not None:
            ok &= self._relations.satisfied(x32, self.opt.relation_tol)
        return x32, ok

    def _confirm(self, states: np.ndarray, how: str) -> list[int]:
        """Re-execute states through the real policy and the spec's evaluator; indices of violations.

        A batch is rounded differently from one observation (torch's kernels; 1 ulp on a wide actor):
        a state that violates in the batch by less than twice the float32 execution error bound
        there is re-executed alone, as the audit and an environment ask the policy, and is a
        counterexample only if it violates there too (with that action)."""
        actions = policy_actions(self.agent, states)
        worst, *_ = self._violation(states, actions)
        suspects = np.flatnonzero(worst > 0)
        if suspects.size == 0:
            return []
        close = suspects[~(worst[suspects] > 2 * execution_error_at(self.net, states[suspects]))]
        if close.size:
            actions = actions.copy()
            actions[close] = policy_actions_one_by_one(self.agent, states[close])
        worst, gap, below, above, low, high = self._violation(states[suspects], actions[suspects])
        for k in np.flatnonzero(worst > 0):
            i = int(suspects[k])
            if self.opt.property == "finite":
                cex = Counterexample(states[i].tolist(), actions[i].tolist(), [], [], math.inf, 0, "non-finite", how)
            else:
                j = int(np.argmax(gap[k]))
                side = "lower" if below[k, j] >= above[k, j] else "upper"
                cex = Counterexample(
                    states[i].tolist(), actions[i].tolist(), low[k].tolist(), high[k].tolist(), float(worst[k]), j,
                    side, how,
                )  # fmt: skip
            self._record(cex)
        return suspects[worst > 0].tolist()

    def _violation(self, states: np.ndarray, actions: np.ndarray) -> tuple[Any, ...]:
        """Per state the largest violation (> 0: violated; inf: a NaN action or bound, an empty
        interval), and per dim the gap, its two sides and the bounds. Property ``finite``: inf where
        an action is not a finite number."""
        if self.opt.property == "finite":
            worst = np.where(np.all(np.isfinite(actions), axis=1), 0.0, np.inf)
            return worst, None, None, None, None, None
        low, high = self.spec.evaluate_unguarded(states)
        with np.errstate(invalid="ignore"):
            below, above = low - actions, actions - high
            gap = np.fmax(below, above)
            gap = np.where(np.isnan(actions) | np.isnan(low) | np.isnan(high) | (low > high), np.inf, gap)
        return np.max(gap, axis=1), gap, below, above, low, high

    def _record(self, cex: Counterexample) -> None:
        key = tuple(cex.state)
        if key in self._seen_states:
            return
        self._seen_states.add(key)
        self.n_counterexamples += 1
        self.counterexamples.append(cex)
        if len(self.counterexamples) > 4000:
            self.counterexamples.sort(key=lambda c: -c.violation)
            del self.counterexamples[1000:]

    # -- leaves: Marabou -------------------------------------------------------------------------------
    def _leaf(self, node: int, deadline: float) -> list[int]:
        """A minimum-size cell: Marabou per failing side; a spurious witness refines (to a floor)."""
        if self.marabou is None or not getattr(self.marabou, "available", False) or self.opt.property != "bounds":
            self._finish(node, UNKNOWN)
            return []
        lo, hi = self.tree.lo[node], self.tree.hi[node]
        encl = self._guarded_bounds(lo, hi)
        lo32, hi32 = network_input_box(self.net, lo[None], hi[None])  # the network's inputs (normalized)
        m_lo, m_hi, err = pre_activation_bounds(self.net, lo32, hi32, crown=self.opt.crown, with_error=True)
        if not np.all(np.isfinite(err)):  # float32 overflow possible: Marabou's real network says nothing
            self._finish(node, UNKNOWN)
            return []
        sq = squash_error(self.net)
        a_lo, a_hi = squash_interval(self.net, m_lo, m_hi)  # what _proved checks, per side
        from sdab_verify.verify.marabou import pre_threshold

        for j, e in enumerate(encl):
            if e is None:
                self._finish(node, UNKNOWN)
                return []
            (L_lo, L_hi), (U_lo, U_hi) = e
            for side, bound in (("lower", L_hi + _spec_margin(L_lo, L_hi)), ("upper", U_lo - _spec_margin(U_lo, U_hi))):
                if a_lo[0, j] >= bound if side == "lower" else a_hi[0, j] <= bound:
                    continue  # the executed action keeps this side by the bounds (e.g. a box [2, 2]: no threshold)
                target = bound + sq[j] if side == "lower" else bound - sq[j]
                thr = pre_threshold(self.net, j, target, side)
                if thr is None:
                    self._finish(node, UNKNOWN)
                    return []
                thr = thr + err[0, j] if side == "lower" else thr - err[0, j]
                if (side == "lower" and m_lo[0, j] > thr) or (side == "upper" and m_hi[0, j] < thr):
                    continue  # this side already holds by the propagated bounds
                remaining = deadline - time.monotonic()
                if remaining < 1:
                    self._finish(node, UNKNOWN)
                    return []
                self.stats["marabou_queries"] += 1
                answer, witness = self.marabou.query(
                    lo32[0], hi32[0], j, thr, side, min(self.opt.leaf_timeout_s, remaining)
                )
                if answer == "unsat":
                    continue
                if answer == "sat":
                    self.stats["marabou_sat"] += 1
                    deepest = m_hi[0, j] if side == "upper" else m_lo[0, j]
                    witnesses = [witness] + self._deeper(lo32[0], hi32[0], j, thr, deepest, side, deadline)
                    return self._witness(node, self.net.observation_of(np.array(witnesses)))
                self._finish(node, UNKNOWN)
                return []
        self.stats["marabou_proved"] += 1
        self._finish(node, PROVED)
        return []

    def _deeper(
        self, lo: np.ndarray, hi: np.ndarray, dim: int, thr: float, deepest: float, side: str, deadline: float
    ) -> list[np.ndarray]:
        """Witnesses farther past the threshold (halfway to the propagated extreme, twice): a witness on
        the threshold itself rarely survives float32 rounding and the margins."""
        found = []
        for _ in range(2):
            thr = 0.5 * (thr + deepest)
            remaining = deadline - time.monotonic()
            if remaining < 1:
                break
            self.stats["marabou_queries"] += 1
            answer, witness = self.marabou.query(lo, hi, dim, thr, side, min(self.opt.leaf_timeout_s, remaining))
            if answer != "sat":
                break
            found.append(witness)
        return found

    def _witness(self, node: int, witnesses: np.ndarray) -> list[int]:
        """Re-execute Marabou's witnesses and tiny perturbations of them (float32 rounding moves them)."""
        lo, hi = self.tree.lo[node], self.tree.hi[node]
        scale = (hi - lo) * np.logspace(-7, -2, 6)[:, None]
        noise = self.rng.uniform(-1, 1, size=(len(witnesses), 6, 8, lo.size)) * scale[None, :, None, :]
        points = np.concatenate([witnesses, (witnesses[:, None, None, :] + noise).reshape(-1, lo.size)])
        states, ok = self._concretize(points, np.broadcast_to(lo, points.shape), np.broadcast_to(hi, points.shape))
        if ok.any() and self._confirm(states[ok], "Marabou"):
            self._finish(node, COUNTEREXAMPLE)
            return []
        self.stats["marabou_spurious"] += 1
        if self._split_dim(node, self.opt.min_width / 16) is not None:
            self.stats["spurious_refinements"] += 1
            return self._split(node, self.opt.min_width / 16)
        self._finish(node, UNKNOWN)
        return []


#: memory for the CROWN matrices of one batch (a hostile agent file may have huge layers)
BATCH_BYTES = 256 * 2**20


def _batch_for_memory(net: ActorNet, batch: int, crown: bool) -> tuple[int, bool]:
    """Cells per batch so that CROWN's (batch, width, width) float64 matrices stay in BATCH_BYTES;
    CROWN off (IBP only) when even one cell would not fit."""
    widest = max(max(W.shape) for W in net.weights)
    per_cell = 8 * 6 * widest * widest if crown else 8 * 6 * widest
    if per_cell > BATCH_BYTES:
        return max(1, min(batch, BATCH_BYTES // (8 * 6 * widest))), False
    return max(1, min(batch, BATCH_BYTES // per_cell)), crown


def _axis_thresholds(spec: Spec, lo: np.ndarray, hi: np.ndarray) -> list[tuple[int, float]]:
    """(dim, t) for every switching expression of the spec that is affine in one observation."""
    import sympy as sp

    from sdab_verify.spec import switching_expressions

    found: list[tuple[int, float]] = []
    for g in switching_expressions(spec):
        if len(g.free_symbols) != 1:
            continue
        (x,) = g.free_symbols
        try:
            poly = sp.Poly(g, x)
        except sp.PolynomialError:
            continue
        if poly.degree() != 1 or x not in spec.symbols:
            continue
        a, b = poly.all_coeffs()
        t = float(-b / a)
        dim = spec.symbols.index(x)
        if lo[dim] <= t <= hi[dim] and (dim, t) not in found:
            found.append((dim, t))
    return found


def _spec_margin(lo: float, hi: float) -> float:
    """Room for the spec's float64 evaluator: none where the enclosure is one number (iv computed it
    without a single rounding, so the float64 evaluator's operations are exact too)."""
    return 0.0 if lo == hi else SPEC_REL * (1.0 + max(abs(lo), abs(hi)))


class _Relations:
    """The spec's relations compiled to numpy with their gradients (for projecting candidates)."""

    def __init__(self, spec: Spec) -> None:
        import sympy as sp

        self.fns = [sp.lambdify(spec.symbols, r, "numpy") for r in spec.relations]
        self.grads = [[sp.lambdify(spec.symbols, sp.diff(r, s), "numpy") for s in spec.symbols] for r in spec.relations]

    def values(self, x: np.ndarray) -> np.ndarray:
        cols = x.T
        return np.stack([np.broadcast_to(np.asarray(f(*cols), dtype=np.float64), (len(x),)) for f in self.fns], axis=1)

    def project(self, x: np.ndarray, steps: int = 6) -> np.ndarray:
        """Gauss-Newton steps towards the zero set of the relations."""
        with np.errstate(all="ignore"):
            for _ in range(steps):
                r = self.values(x)
                J = np.stack(
                    [
                        np.stack(
                            [np.broadcast_to(np.asarray(g(*x.T), dtype=np.float64), (len(x),)) for g in row], axis=1
                        )
                        for row in self.grads
                    ],
                    axis=1,
                )  # (n, m, d)
                JJt = J @ np.transpose(J, (0, 2, 1)) + 1e-12 * np.eye(J.shape[1])
                step = np.transpose(J, (0, 2, 1)) @ np.linalg.solve(JJt, r[:, :, None])
                x_new = x - step[:, :, 0]
                x = np.where(np.isfinite(x_new), x_new, x)
        return x

    def satisfied(self, x: np.ndarray, tol: float) -> np.ndarray:
        with np.errstate(all="ignore"):
            return np.all(np.abs(self.values(x)) <= tol, axis=1)


def _compile_relations(spec: Spec) -> _Relations | None:
    return _Relations(spec) if spec.relations else None
