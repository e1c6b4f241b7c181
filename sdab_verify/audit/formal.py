"""``sdab audit --formal``: after the rollouts, the formal verifier (:mod:`sdab_verify.verify`) over
the spec's whole domain, in the same mode the user chose for the audit.

Rollouts sample states; the verifier decides every state of the domain (or says where it could
not). An audit run with ``--formal`` passes only when both pass: a counterexample or unknown cells
left by the verifier fail the audit, with the reason in ``failures``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from sdab_verify.vocab import FAIL, PROVED, UNKNOWN

if TYPE_CHECKING:
    from sdab_verify.spec import Spec

#: counterexamples copied into the audit result (the verifier's own JSON keeps them all)
KEEP_COUNTEREXAMPLES = 5


def formal_section(
    agent_path: Path,
    spec: Spec,
    enforce: str | None,
    budget_s: float,
    out_dir: Path | None,
    vecnormalize: Path | None = None,
    sha256: str | None = None,
    normalization: Any = None,
    anchor_fallback: str | None = None,
) -> dict[str, Any]:
    """Run :func:`~sdab_verify.verify.verify_agent` and summarise it for the audit result.

    :param agent_path: the audited agent zip.
    :param spec: the loaded spec of the audit.
    :param enforce: the audit's user-chosen rescaler (None: monitor mode, the network is verified).
    :param budget_s: wall-clock budget of the verifier (> 0).
    :param out_dir: where the verifier's files go (verify.json/md/png/rrd); None writes none.
    :param vecnormalize: the normalization statistics the audit ran the agent with (the verifier
        verifies the policy behind them, as it is deployed).
    :param sha256: the hash of the file the rollouts ran; the verifier reads the path again, and a
        file replaced in between (a training run re-saving it) is another agent: "unknown".
    :param normalization: the :class:`~sdab_verify.loading.NormalizationStats` the rollouts applied
        (None: none); the verifier reads the statistics file again, and rl-zoo re-saves it while
        training: other statistics are another deployed policy, "unknown".
    :param anchor_fallback: the audit's user-chosen anchor fallback (``"clip"`` or None): the
        deployment the rollouts ran is verified, fallback included.
    """
    from sdab_verify import verify
    from sdab_verify.errors import SdabError
    from sdab_verify.loading import printable
    from sdab_verify.verify.output import retract, write_all

    if out_dir is not None:  # until this run's files replace it, an earlier result is no result
        retract(out_dir, "a formal verification started here and has not finished (or was killed): not a result")
    try:
        result = verify.verify_agent(
            agent_path,
            spec,
            budget_s=budget_s,
            enforce=enforce,
            vecnormalize=vecnormalize,
            anchor_fallback=anchor_fallback,
        )
        verified = result.agent.get("sha256")
        if sha256 is not None and verified != sha256:
            raise SdabError(
                f"the agent file changed between the rollouts (sha256 {sha256[:16]}...) and the formal "
                f"verification (sha256 {str(verified)[:16]}...): the proof is about another agent"
            )
        if not _same_normalization(normalization, result.agent.get("normalization")):
            raise SdabError(
                "the normalization statistics changed between the rollouts and the formal verification: "
                "the proof is about another deployed policy"
            )
    except Exception as err:  # noqa: BLE001 -- the rollout evidence is kept: the formal part is "unknown"
        reason = str(err) if isinstance(err, SdabError) else f"internal error: {type(err).__name__}: {err}"
        reason = printable(reason.strip().splitlines()[0] if reason.strip() else type(err).__name__)  # one line
        if out_dir is not None:  # an earlier run's files there must not say more than this run found
            retract(out_dir, (reason.splitlines() or [""])[0][:500])
        return {
            "verdict": UNKNOWN,
            "reason": (reason.splitlines() or [""])[0][:500],
            "shares": {UNKNOWN: 1.0},
            "decided_share": 0.0,
            "n_counterexamples": 0,
            "counterexamples": [],
            "budget_s": budget_s,
            "files": {},
        }
    files = write_all(result, spec, out_dir) if out_dir is not None else {}
    return {
        "verdict": result.verdict,
        "mode": result.mode,
        "shares": result.shares,
        "decided_share": result.decided_share,
        "n_counterexamples": result.n_counterexamples,
        "counterexamples": result.counterexamples[:KEEP_COUNTEREXAMPLES],
        "budget_s": budget_s,
        "elapsed_s": result.elapsed_s,
        "files": {k: str(v) for k, v in files.items()},
    }


def _same_normalization(ran: Any, verified: dict[str, Any] | None) -> bool:
    """Are the statistics the verifier put in front of the network the ones the rollouts applied?"""
    if ran is None or not ran.norm_obs or ran.obs_mean is None:
        return verified is None
    return verified is not None and (verified["mean"], verified["var"], verified["epsilon"], verified["clip_obs"]) == (
        ran.obs_mean.tolist(),
        ran.obs_var.tolist(),
        float(ran.epsilon),
        float(ran.clip_obs),
    )


def apply_formal(result: dict[str, Any], formal: dict[str, Any]) -> dict[str, Any]:
    """``result`` with the formal section added; anything short of ``proved`` fails the audit."""
    result = {**result, "formal": formal, "failures": list(result["failures"])}
    if formal["verdict"] != PROVED:
        shares = ", ".join(f"{k} {100 * v:.4f}%" for k, v in formal["shares"].items())
        reason = formal.get("reason") or f"{shares} of the domain"
        result["failures"].append(f"formal verification: {formal['verdict']} ({reason})")
        result["verdict"] = FAIL
    return result
