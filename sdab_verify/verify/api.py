"""``verify_agent``: load, extract the actor, run the branch and bound, summarise (:class:`VerifyResult`).

Two modes:

* **network** -- an unconstrained actor (SAC/TD3/DDPG): the property is a_L(s) <= π(s) <= a_U(s)
  on the whole domain (box ∧ relations).
* **by construction** -- the user says the agent runs behind a rescaler (``enforce="lin"`` etc.;
  the flag decides, never the file's own metadata, which can only refuse a contradicting flag):
  the bound holds by the rescaler's proofs (``sdab prove``'s group R) and the spec's check
  (``sdab check SPEC --rescale R``), both run here and cited; what remains to verify is that the
  actor's output is a finite number everywhere on the domain.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sdab_verify.errors import SdabError
from sdab_verify.spec import Spec
from sdab_verify.verify.search import EXCLUDED, Options, Search
from sdab_verify.vocab import COUNTEREXAMPLE, PROVED, RESCALERS, SIGMAS, UNKNOWN, versions

SCHEMA = "sdab-verify/verify/1"


@dataclasses.dataclass
class VerifyResult:
    """What a verification run found (its JSON form is documented in docs/verify.md).

    :param verdict: ``proved`` (every cell proved or excluded), ``counterexample`` (a confirmed
        violation) or ``unknown`` (budget spent / no complete verifier on some cells).
    :param shares: proved / counterexample / unknown share of the live domain volume (cells not
        excluded by the relations); they sum to 1.
    """

    verdict: str
    mode: str
    property: str
    shares: dict[str, float]
    cells: dict[str, int]
    excluded_share: float
    measure: str
    counterexamples: list[dict[str, Any]]
    n_counterexamples: int
    history: list[tuple[float, float]]
    elapsed_s: float
    agent: dict[str, Any]
    spec: dict[str, Any]
    options: dict[str, Any]
    backend: dict[str, Any]
    stats: dict[str, Any]
    by_construction: dict[str, Any] | None = None
    search: Search | None = dataclasses.field(default=None, repr=False)

    @property
    def exit_code(self) -> int:
        """0 all proved, 1 a counterexample or unknown cells left."""
        return 0 if self.verdict == PROVED else 1

    @property
    def decided_share(self) -> float:
        return self.shares[PROVED] + self.shares[COUNTEREXAMPLE]

    def to_json(self) -> dict[str, Any]:
        """The documented JSON document (strict JSON through :func:`sdab_verify.vocab.dumps`)."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "search"}
        out["schema"] = SCHEMA
        out["decided_share"] = self.decided_share
        out["history"] = [list(h) for h in self.history]
        out["versions"] = versions()
        return out


def verify_agent(
    agent_path: str | Path,
    spec: Spec,
    *,
    budget_s: float = 600.0,
    enforce: str | None = None,
    options: Options | None = None,
    marabou: bool = True,
    on_progress: Callable[[float, float], None] | None = None,
    vecnormalize: str | Path | None = None,
    observation_space: Any = None,
    action_space: Any = None,
    anchor_fallback: str | None = None,
) -> VerifyResult:
    """Verify an agent's deterministic policy against ``spec`` over the spec's whole domain.

    :param agent_path: an SB3 / sdab-verify agent zip (loaded by the safe loader).
    :param spec: the loaded spec (its domain: obs_low/obs_high and relations).
    :param budget_s: wall-clock budget of the search (overrides ``options.budget_s``).
    :param enforce: the rescaler the agent runs behind (``lin``/``pwl``/``hyp``/``clip``): verify by
        construction (see the module docstring); None verifies the network's actions themselves.
    :param options: search knobs (:class:`~sdab_verify.verify.search.Options`).
    :param marabou: send leaf cells to Marabou when it is installed.
    :param on_progress: called with (elapsed_s, decided_share) after each batch of cells.
    :param vecnormalize: the agent's rl-zoo ``vecnormalize.pkl`` (default: what the loader finds beside
        the agent, rl-zoo's and HuggingFace's layouts, where their config.yml applies it). Observation
        statistics are verified as the deployed agent runs them: the loader's ``normalize_obs`` in
        front of the network (the JSON's ``agent.normalization``).
    :param observation_space: the observation space the agent runs with (``load_agent``'s; default:
        the file's).
    :param action_space: the action Box the agent runs with -- pass the environment's where it is
        run with ``load_agent(path, env)``: the loader then uses the environment's Box (one that
        differs from the file's in dtype only), and SB3's affine map rounds in its dtype. Default:
        the file's Box (what SB3's load and ``sdab audit``'s monitor mode run).
    :param anchor_fallback: ``"clip"`` when the agent runs behind pwl/hyp with the wrapper's anchor
        fallback (an infeasible anchor moved into [a_L, a_U]): the anchor obligations are then not
        needed, and σ_lin's proof is cited too for hyp (its end-anchored rows use σ_lin).
    :raises SdabError: bad agent file, unsupported actor, bad arguments (exit code 2).

    >>> from sdab_verify import spec as specs
    >>> r = verify_agent("reports/agents/pendulum/pendulum-stabilize/bsac_lin_seed0.zip",
    ...                  specs.load("pendulum-stabilize"), budget_s=30, enforce="lin")  # doctest: +SKIP
    >>> r.verdict  # doctest: +SKIP
    'proved'
    """
    from sdab_verify.loading import load_agent
    from sdab_verify.verify.network import extract_actor

    if enforce is not None and enforce not in RESCALERS:
        raise SdabError(f"verify: unknown rescaler {enforce!r} for --enforce; choose one of {', '.join(RESCALERS)}")
    if anchor_fallback not in (None, "clip") or (anchor_fallback is not None and enforce not in ("pwl", "hyp")):
        raise SdabError('verify: anchor_fallback = "clip" applies to --enforce pwl or hyp only')
    if not (budget_s > 0):
        raise SdabError(f"verify: the budget must be a positive number of seconds, got {budget_s!r}")
    opt = dataclasses.replace(options or Options(), budget_s=float(budget_s))
    agent = load_agent(  # companions found by the loader; the spaces the agent runs with
        agent_path, vecnormalize=vecnormalize, observation_space=observation_space, action_space=action_space
    )
    net = extract_actor(agent)
    _check_agent_fits(agent, net, spec, enforce)
    _check_recorded_rescaler(agent, enforce, anchor_fallback)
    by_construction = None
    if enforce is not None:
        opt = dataclasses.replace(opt, property="finite")
        by_construction = _by_construction(spec, enforce, anchor_fallback)
    backend = None
    if marabou and opt.property == "bounds":
        from sdab_verify.verify.marabou import MarabouBackend

        backend = MarabouBackend(net)
    start = time.monotonic()
    search = Search(agent, net, spec, opt, backend, on_progress=on_progress)
    search.run()
    if search.cells[EXCLUDED] and not any(search.cells[v] for v in (PROVED, COUNTEREXAMPLE, UNKNOWN)):
        # iv excluded every cell: provably no state of the box satisfies the relations -- a "proved"
        # would be vacuous (as `sdab check`, an empty domain is bad input)
        raise SdabError(
            f"verify: the domain of spec '{spec.name}' is empty: no state in its box satisfies the relations "
            f"within --relation-tol {opt.relation_tol:g}"
        )
    return _result(search, agent, net, spec, opt, backend, by_construction, time.monotonic() - start)


def _check_agent_fits(agent: Any, net: Any, spec: Spec, enforce: str | None) -> None:
    if net.in_dim != spec.obs_dim:
        raise SdabError(f"verify: the agent observes {net.in_dim} dims, spec '{spec.name}' has {spec.obs_dim}")
    if net.out_dim != spec.act_dim:
        raise SdabError(f"verify: the agent acts in {net.out_dim} dims, spec '{spec.name}' has {spec.act_dim}")
    normalized = bool(net.identity_scaling or (all(net.action_low == -1) and all(net.action_high == 1)))
    if enforce is None and agent.algo.startswith("sdab:"):
        raise SdabError(
            f"verify: {agent.algo} acts in normalized actions in [-1, 1] behind a rescaler; "
            f"pass --enforce RESCALER (the one it runs behind) to verify it by construction"
        )
    if enforce is not None and not normalized:
        raise SdabError(
            "verify: --enforce needs an actor with normalized actions in [-1, 1] "
            f"(this one acts in [{net.action_low.tolist()}, {net.action_high.tolist()}])"
        )


def _check_recorded_rescaler(agent: Any, enforce: str | None, anchor_fallback: str | None = None) -> None:
    """``--enforce R`` (and the anchor fallback) must not contradict the rescaler the agent's metadata
    records (the zip's ``sdab`` dict or its ``sdab train`` sidecar): the by-construction proof is of a
    deployment behind R, and the file says it runs behind another; without ``--enforce`` its
    normalized actions would be compared with the physical bounds. The metadata can refuse the
    flag, never grant a proof (nothing recorded: the flag alone decides); ``sdab audit`` refuses the
    same contradiction."""
    from sdab_verify.audit import recorded_metadata

    recorded, _notes = recorded_metadata(Path(agent.source), agent.data)
    rescale, fallback = recorded.get("rescale"), recorded.get("anchor_fallback")
    if rescale in (None, "none"):
        return
    if enforce is None:  # its actions are normalized ã behind a rescaler: comparing them with a_L, a_U means nothing
        raise SdabError(
            f"verify: the agent's metadata records that it runs behind a rescaler (rescale {_shown(rescale)}): "
            f"its actions are normalized; pass --enforce {_shown(rescale)[1:-1]} to verify that deployment"
        )
    if rescale != enforce:
        raise SdabError(
            f"verify: --enforce {enforce} contradicts the agent's metadata (rescale {_shown(rescale)}): verify it "
            f"with the rescaler it is deployed behind"
        )
    if fallback not in (None, anchor_fallback):
        given = "no anchor fallback" if anchor_fallback is None else f"anchor fallback {anchor_fallback}"
        hint = "pass --anchor-fallback clip, the fallback" if fallback == "clip" else "verify it with the fallback"
        raise SdabError(
            f"verify: {given} contradicts the agent's metadata (anchor_fallback {_shown(fallback)}): {hint} "
            "it is deployed with"
        )


def _shown(value: Any) -> str:
    """A value read from the agent's metadata as one short printable quote."""
    return repr(str(value).encode("ascii", "backslashreplace").decode()[:40])


def _normalization_json(net: Any) -> dict[str, Any] | None:
    """The observation statistics verified in front of the network (None: the network reads raw
    observations)."""
    norm = net.normalization
    if norm is None:
        return None
    return {
        "applied": "float32(clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)), the loader's normalize_obs",
        "mean": norm.obs_mean.tolist(),
        "var": norm.obs_var.tolist(),
        "epsilon": float(norm.epsilon),
        "clip_obs": float(norm.clip_obs),
    }


def _by_construction(spec: Spec, rescaler: str, anchor_fallback: str | None = None) -> dict[str, Any]:
    """The claim, its citations and the spec check's verdicts (run here: it takes about a second).
    With the anchor fallback the anchor obligations are not needed: the wrapper moves the anchor."""
    from sdab_verify.check import check

    # the spec's env where it is registered, as `sdab check` (and certify's check stage) compare it: the
    # env's action dtype decides non-empty (a float16 Box has no value in [0.1, 0.1 + 1e-5], float32 does)
    checked = check(spec, rescale=rescaler, env=None)
    obligations = [
        {
            "name": o.name,
            "verdict": o.verdict,
            "method": o.method,
            "needed": not (anchor_fallback == "clip" and o.name.startswith("anchor-feasible")),
        }
        for o in checked.obligations
    ]
    needed = [o for o in obligations if o["needed"]]
    groups = (rescaler, "lin") if anchor_fallback == "clip" and rescaler == "hyp" else (rescaler,)
    return {
        "rescaler_proof": _rescaler_proof(groups),
        "anchor_fallback": anchor_fallback,
        "spec_check": {
            "proved": bool(needed) and all(o["verdict"] == PROVED for o in needed),
            "obligations": obligations,
            "environment": checked.environment,
        },
        "rescaler": rescaler,
        "claim": f"a = sigma_{rescaler}(a_tilde, a_L(s), a_U(s)) lies in [a_L(s), a_U(s)] for every finite "
        f"a_tilde in [-1, 1] and every state where the spec's interval is non-empty",
        "proofs": [
            f"sdab prove  (the rescaler proofs, {', '.join('sigma_' + g for g in groups)}; run here: rescaler_proof)"
            if rescaler in SIGMAS
            else "the clip baseline has no sdab prove group: its bound rests on the rescaler's final clamp onto "
            "[a_L, a_U] rounded inward to the action dtype (sdab_verify.rescale, property-tested; its rounding "
            "sampled here on every entry path: rescaler_proof), as every rescaler's does",
            f"sdab check {spec.name} --rescale {rescaler}  (the spec's bounds: defined, non-empty"
            f"{', anchor feasible' if rescaler in ('pwl', 'hyp') and not anchor_fallback else ''})",
        ],
        "verified_here": "the actor's output is a finite number on the whole domain (sound bound propagation "
        "of the float32 network)",
        "decided_by": "the user's --enforce flag (the agent file's own metadata is not trusted)"
        + (" and anchor fallback: the wrapper moves an infeasible anchor into [a_L, a_U]" if anchor_fallback else ""),
    }


def _rescaler_proof(groups: tuple[str, ...]) -> dict[str, Any]:
    """``sdab prove``'s groups for the rescaler, run here (cited, they were never run: a planted bug in
    σ_lin still verified as proved). The clip baseline has no proof group: its bound rests on the
    final clamp alone, so the clamp's rounding sample (C2's, every entry path, float32 and float64)
    runs for it (a clamp bug planted in clip's path was "proved": nothing ran).

    >>> _rescaler_proof(("pwl",))["ok"]  # doctest: +SKIP
    True
    """
    if groups[0] not in SIGMAS:
        from sdab_verify.proofs.numeric import rounded_inside

        outcome = rounded_inside(groups[0])
        return {
            "ran": f"the final clamp's rounding sample for {groups[0]} (sdab prove C2's; no proof group exists)",
            "ok": outcome.verdict == PROVED,
            "failed": [] if outcome.verdict == PROVED else [f"C2 rounding (numeric): {outcome.detail}"],
        }
    from sdab_verify.prove import prove

    result = prove(report=None, groups=groups, audit=False)
    return {
        "ran": f"sdab prove, group {', '.join(groups)} (without the paper audit)",
        "ok": bool(result.ok),
        "failed": [f"{ident} ({method})" for ident, _, method in result.failed()],
    }


def _result(
    search: Search,
    agent: Any,
    net: Any,
    spec: Spec,
    opt: Options,
    backend: Any,
    by_construction: dict[str, Any] | None,
    elapsed: float,
) -> VerifyResult:
    live = search.total_volume() - search.volume[EXCLUDED]
    shares = {v: (search.volume[v] / live if live > 0 else 0.0) for v in (PROVED, COUNTEREXAMPLE, UNKNOWN)}
    if live <= 0:
        shares[PROVED] = 1.0
    if by_construction is not None and not by_construction["spec_check"]["proved"]:
        # the rescaler's guarantee needs the spec's obligations: refuted -> counterexample, open -> unknown
        needed = [o for o in by_construction["spec_check"]["obligations"] if o["needed"]]
        refuted = any(o["verdict"] == COUNTEREXAMPLE for o in needed)
        verdict = COUNTEREXAMPLE if refuted else UNKNOWN
    elif search.n_counterexamples:
        verdict = COUNTEREXAMPLE
    elif by_construction is not None and not by_construction["rescaler_proof"]["ok"]:
        verdict = UNKNOWN  # the rescaler's own proof does not go through on this code: no guarantee to cite
    elif search.cells[UNKNOWN] or shares[UNKNOWN] > 0:
        verdict = UNKNOWN
    else:
        verdict = PROVED
    cexs = sorted(search.counterexamples, key=lambda c: -c.violation)[:100]
    return VerifyResult(
        verdict=verdict,
        mode="by-construction" if by_construction else "network",
        property=opt.property,
        shares=shares,
        cells=dict(search.cells),
        excluded_share=search.volume[EXCLUDED] / search.total_volume(),
        measure=search.measure.kind,
        counterexamples=[c.to_json() for c in cexs],
        n_counterexamples=search.n_counterexamples,
        history=search.history,
        elapsed_s=elapsed,
        agent={
            "path": str(agent.source),
            "sha256": agent.sha256,
            "normalization_sha256": getattr(agent.normalization, "sha256", None),  # the statistics verified
            "algo": agent.algo,
            "policy_class": agent.policy_class,
            "network": net.description,
            "normalization": _normalization_json(net),
        },
        spec={
            "name": spec.name,
            "hash": spec.content_hash,
            "source": str(spec.source),
            "obs": list(spec.obs_names),
            "obs_low": spec.obs_low.tolist(),
            "obs_high": spec.obs_high.tolist(),
            "relations": [str(r) for r in spec.relations],
        },
        options=dataclasses.asdict(opt),
        backend={
            "bound_propagation": "IBP + CROWN" if opt.crown else "IBP",
            "marabou": None if backend is None else backend.version,
            "marabou_available": bool(backend is not None and backend.available),
            "marabou_reason": "" if backend is None else backend.reason,
        },
        stats={
            **search.stats,
            "marabou_refused": 0 if backend is None else backend.refused,
            "marabou_contradicted": 0 if backend is None else backend.contradicted,
        },
        by_construction=by_construction,
        search=search,
    )
