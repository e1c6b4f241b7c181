"""The audit's report folder: ``report.json`` (strict JSON), ``report.md``, ``actions.png``, ``margins.png``.

Every number a reader may plug back in is printed exactly (:func:`exact`: Python's ``repr``).
"""

from __future__ import annotations

import io
import re
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from sdab_verify.loading.archive import inline_code, printable

if TYPE_CHECKING:
    from sdab_verify.audit.core import RolloutLog
    from sdab_verify.spec import Spec

#: the default parent of report folders, relative to the current directory (``--report-dir``)
REPORT_DIR = Path("reports/audits")


def exact(value: Any) -> str:
    """A number as Python's repr (round-trips exactly), strings (``"inf"``) as they are.

    >>> exact(0.5000000000000001), exact("inf")
    ('0.5000000000000001', 'inf')
    """
    return repr(float(value)) if isinstance(value, (int, float)) else str(value)


def report_folder(agent: str | Path, spec_name: str, seed: int, report_dir: str | Path) -> Path:
    """``<report_dir>/<agent stem>__<spec>__seed<S>``: where :func:`write_report` writes."""
    name = f"{Path(agent).stem}__{spec_name}__seed{seed}"
    return Path(report_dir) / re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def retract_report(folder: Path, reason: str) -> None:
    """Replace an earlier audit's report in ``folder`` by a ``fail``, ``complete: false`` marker
    (nothing new is created): an audit that stops before its report is written must not leave the
    last "pass" readable. :func:`write_report` replaces the marker.

    :param folder: the report folder (:func:`report_folder`).
    :param reason: why there is no result yet (one line).
    """
    from sdab_verify.atomic import write_json_atomic, write_text_atomic
    from sdab_verify.vocab import FAIL

    if (folder / "report.json").exists():
        write_json_atomic(folder / "report.json", {"verdict": FAIL, "complete": False, "reason": reason})
    if (folder / "report.md").exists():
        write_text_atomic(folder / "report.md", f"# Audit: no result\n\n{reason}\n")
    for name in ("actions.png", "margins.png"):  # pictures of the earlier result
        (folder / name).unlink(missing_ok=True)


def write_report(result: dict[str, Any], log: RolloutLog, spec: Spec, report_dir: str | Path) -> Path:
    """``<report_dir>/<agent>__<spec>__seed<S>/``: report.json, report.md, actions.png, margins.png."""
    from sdab_verify.atomic import write_bytes_atomic, write_json_atomic, write_text_atomic

    folder = report_folder(result["agent"], result["spec"], result["seed"], report_dir)
    result = {**result, "report": str(folder)}
    arrays = log.arrays(spec.obs_dim, spec.act_dim)
    names = list(getattr(spec, "act_names", None) or [f"a{j}" for j in range(spec.act_dim)])
    write_bytes_atomic(folder / "actions.png", _plot_actions(arrays, log, names, result))
    write_bytes_atomic(folder / "margins.png", _plot_margins(arrays, names))
    write_json_atomic(folder / "report.json", result)
    write_text_atomic(folder / "report.md", _markdown(result, spec))
    return folder


def _plot_actions(arrays: dict, log: RolloutLog, names: list[str], result: dict) -> bytes:
    """Executed action vs [a_L, a_U] per dim, for the episode with the most violations."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    episodes = np.asarray(log.episode)
    outside = _outside(arrays)
    counts = [int(outside[episodes == e].any(axis=1).sum()) for e in range(len(log.returns))]
    shown = int(np.argmax(counts))
    rows = episodes == shown
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.6 * len(names)), sharex=True, squeeze=False)
    t = np.arange(int(rows.sum()))
    for j, ax in enumerate(axes[:, 0]):
        ax.fill_between(
            t,
            arrays["low"][rows, j],
            arrays["high"][rows, j],
            color="tab:green",
            alpha=0.2,
            step="post",
            label="[a_L, a_U]",
        )
        ax.step(t, arrays["action"][rows, j], where="post", color="tab:blue", lw=1.2, label="executed a")
        bad = outside[rows, j]
        ax.plot(t[bad], arrays["action"][rows, j][bad], "x", color="red", label="violation")
        ax.set_ylabel(names[j])
        ax.legend(loc="upper right", fontsize=7)
    axes[-1, 0].set_xlabel(f"step (episode {shown}: {counts[shown]} violating steps)")
    fig.suptitle(f"{printable(Path(result['agent']).name)} vs {result['spec']} ({result['mode']})")
    return _png(fig)


def _plot_margins(arrays: dict, names: list[str]) -> bytes:
    """Histogram of margins max(a_L - a, a - a_U) per dim (> 0 = outside; :data:`sdab_verify.vocab.MARGIN`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    margins = step_margins(arrays)
    fig, axes = plt.subplots(1, len(names), figsize=(4.5 * len(names), 3), squeeze=False)
    for j, ax in enumerate(axes[0]):
        finite = margins[:, j][np.isfinite(margins[:, j])]
        ax.hist(finite, bins=50, color="tab:blue")
        ax.axvline(0.0, color="red", lw=1)
        ax.set_title(f"{names[j]}: {int((margins[:, j] > 0).sum())} outside")
        ax.set_xlabel("margin max(a_L - a, a - a_U)  (> 0: outside the bounds)")
    fig.tight_layout()
    return _png(fig)


def _png(fig: Any) -> bytes:
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    plt.close(fig)
    return buffer.getvalue()


def step_margins(arrays: dict) -> np.ndarray:
    """The margin of every logged step and dim, in the monitor's convention (> 0: outside)."""
    from sdab_verify.traces import margins

    return margins(arrays["action"], arrays["low"], arrays["high"])


def _outside(arrays: dict) -> np.ndarray:
    return step_margins(arrays) > 0


def _code(value: Any) -> str:
    """A value as inline code in a table cell: text from the audited file (or its name) cannot close
    the code span, the cell or the line (a backtick, a pipe, a newline in a recorded spec name)."""
    return inline_code(value, table_cell=True)


def _markdown(result: dict, spec: Spec) -> str:
    lines = [
        f"# Audit: {_code(Path(result['agent']).name)} against {_code(result['spec'])}",
        "",
        "| field | value |",
        "|---|---|",
    ]
    for key in (
        "verdict",
        "failures",
        "agent",
        "agent_sha256",
        "normalization_sha256",
        "algo",
        "policy_class",
        "sb3_version",
        "env",
        "spec",
        "spec_hash",
        "training_env_mismatch",
        "mode",
        "mode_source",
        "rescale",
        "anchor_fallback",
        "episodes",
        "seed",
        "steps",
        "executed_steps",
        "violations",
        "violation_rate",
        "max_violation",
        "worst_margin_per_dim",
        "non_finite_actions",
        "refused_actions",
        "unchecked_states",
        "interrupted",
        "outside_action_space",
        "reference_checks",
        "reference_disagreements",
        "reference_max_deviation",
        "mean_return",
        "crashes",
        "trace",
    ):
        if key == "normalization_sha256" and result.get(key) is None:
            continue  # no statistics were read: nothing to name
        lines.append(f"| {key} | {_code(result.get(key))} |")
    if result["spec_mismatch"]:
        lines += [
            "",
            f"**Spec mismatch:** the agent records spec {_code(result['recorded_spec'])} "
            f"(sha256 {_code(result['recorded_spec_hash'])}); it was audited against {_code(result['spec'])} "
            f"(sha256 {_code(result['spec_hash'])}).",
        ]
    if result.get("training_env_mismatch"):
        from sdab_verify.audit.core import training_env_warning

        lines += ["", f"**Training environment:** {_code(training_env_warning(result))}."]
    if result["worst_violations"]:
        lines += [
            "",
            "## Worst violations",
            "",
            "| episode | step | dim | margin | action | [a_L, a_U] | state |",
            "|---|---|---|---|---|---|---|",
        ]
        for v in result["worst_violations"]:
            j = v["dim"]
            lines.append(
                f"| {v['episode']} | {v['step']} | {j} | {exact(v['margin'])} | {exact(v['action'][j])} | "
                f"[{exact(v['low'][j])}, {exact(v['high'][j])}] | "
                + ", ".join(f"{n}={exact(x)}" for n, x in zip(spec.obs_names, v["obs"]))
                + " |"
            )
    lines += [
        "",
        "Margin = max(a_L − a, a − a_U), exact float64 (the monitor's): > 0 is by how much the executed "
        "action is outside its bounds, ≤ 0 inside (0: on a bound, allowed); a NaN or infinite action is inf.",
        "",
        "![actions vs bounds](actions.png)",
        "",
        "![margins](margins.png)",
        "",
    ]
    if result["warnings"]:
        # notes quote the file's own text (an env id, env_kwargs, a config's settings): a code
        # span each, so none renders as Markdown (a forged bold verdict, a remote image)
        lines += ["## Notes", ""] + [f"- {inline_code(w)}" for w in result["warnings"]] + [""]
    return "\n".join(lines)
