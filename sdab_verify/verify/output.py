"""What ``sdab verify`` writes into its ``--out`` folder (all files atomic):

* ``verify.json`` -- :meth:`VerifyResult.to_json` (schema in docs/verify.md), strict JSON;
* ``verify.md`` -- a one-page summary;
* ``regions.png`` -- the partition on a 2-D slice, coloured by verdict, counterexamples on top;
* ``verify.rrd`` -- the same picture, the counterexample cells as 3-D boxes (for 3-D
  observations), the counterexamples and the decided share over time, for the Rerun viewer.

The slice: when two observations are tied by a relation c² + s² - 1 = 0 (an angle observed as
cos/sin, e.g. Pendulum-v1), the picture is the angle θ = atan2(s, c) against the next observation
(θ vs θ̇ for pendulum) -- every state of the domain, nothing sliced away; otherwise the first two
observations with the others at the domain's centre.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.atomic import save_atomic, write_bytes_atomic, write_text_atomic
from sdab_verify.spec import Spec
from sdab_verify.verify.measure import angle_pair
from sdab_verify.verify.search import CODES
from sdab_verify.vocab import COUNTEREXAMPLE, PROVED, UNKNOWN, dumps

#: RGB per verdict code (open/excluded are light grey: not a state of the domain / not reached)
COLOURS = {
    CODES["open"]: (0.85, 0.85, 0.85),
    CODES[PROVED]: (0.30, 0.69, 0.31),
    CODES[COUNTEREXAMPLE]: (0.86, 0.15, 0.15),
    CODES[UNKNOWN]: (1.0, 0.65, 0.0),
    CODES["excluded"]: (0.95, 0.95, 0.95),
}


def slice_grid(spec: Spec, nx: int = 360, ny: int = 240) -> dict[str, Any]:
    """States on the picture's grid: ``{"states", "x", "y", "xlabel", "ylabel", "to_xy"}``."""
    lo, hi = np.asarray(spec.obs_low, float), np.asarray(spec.obs_high, float)
    pair = angle_pair(spec)
    centre = 0.5 * (lo + hi)
    if pair is not None:
        ci, si = pair
        other = next((k for k in range(spec.obs_dim) if k not in pair), None)
        xs = np.linspace(-np.pi, np.pi, nx)
        ys = np.linspace(lo[other], hi[other], ny) if other is not None else np.zeros(1)
        X, Y = np.meshgrid(xs, ys)
        states = np.tile(centre, (X.size, 1))
        states[:, ci], states[:, si] = np.cos(X.ravel()), np.sin(X.ravel())
        if other is not None:
            states[:, other] = Y.ravel()
        name = spec.obs_names[si].replace("sin_", "") if spec.obs_names[si].startswith("sin_") else "angle"

        def to_xy(s: np.ndarray) -> np.ndarray:
            return np.stack([np.arctan2(s[:, si], s[:, ci]), s[:, other] if other is not None else 0 * s[:, 0]], 1)

        return {
            "states": states,
            "x": xs,
            "y": ys,
            "xlabel": f"{name} = atan2({spec.obs_names[si]}, {spec.obs_names[ci]})",
            "ylabel": spec.obs_names[other] if other is not None else "",
            "to_xy": to_xy,
        }
    i, j = 0, 1 if spec.obs_dim > 1 else 0
    xs, ys = np.linspace(lo[i], hi[i], nx), np.linspace(lo[j], hi[j], ny)
    X, Y = np.meshgrid(xs, ys)
    states = np.tile(centre, (X.size, 1))
    states[:, i], states[:, j] = X.ravel(), Y.ravel()
    return {
        "states": states,
        "x": xs,
        "y": ys,
        "xlabel": spec.obs_names[i],
        "ylabel": spec.obs_names[j],
        "to_xy": lambda s: s[:, [i, j]],
    }


def raster(result: Any, grid: dict[str, Any]) -> np.ndarray:
    """RGB image (ny, nx, 3) float of the verdicts at the grid's states."""
    codes = result.search.tree.locate(grid["states"]).reshape(len(grid["y"]), len(grid["x"]))
    image = np.zeros((*codes.shape, 3))
    for code, colour in COLOURS.items():
        image[codes == code] = colour
    return image


def write_png(result: Any, spec: Spec, path: Path) -> Path:
    """The verdict picture on the slice, as a PNG (matplotlib, Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    grid = slice_grid(spec)
    image = raster(result, grid)
    fig, ax = plt.subplots(figsize=(8, 5), dpi=110)
    ax.imshow(
        image,
        origin="lower",
        aspect="auto",
        interpolation="nearest",
        extent=(grid["x"][0], grid["x"][-1], grid["y"][0], grid["y"][-1]),
    )
    if result.counterexamples:
        xy = grid["to_xy"](np.array([c["state"] for c in result.counterexamples]))
        ax.scatter(xy[:, 0], xy[:, 1], s=6, c="black", marker="x", linewidths=0.6, label="counterexamples (worst 100)")
    s = result.shares
    ax.set_title(
        f"{spec.name}: proved {s[PROVED]:.4%}, violating {s[COUNTEREXAMPLE]:.4%}, unknown {s[UNKNOWN]:.4%}", fontsize=9
    )
    ax.set_xlabel(grid["xlabel"])
    ax.set_ylabel(grid["ylabel"])
    handles = [Patch(color=COLOURS[CODES[v]], label=v) for v in (PROVED, COUNTEREXAMPLE, UNKNOWN)]
    ax.legend(handles=handles + ax.get_legend_handles_labels()[0], loc="upper right", fontsize=7)
    fd, tmp = tempfile.mkstemp(suffix=".png")
    os.close(fd)
    try:
        fig.savefig(tmp)
        plt.close(fig)
        return write_bytes_atomic(path, Path(tmp).read_bytes())
    finally:
        Path(tmp).unlink(missing_ok=True)


def write_rrd(result: Any, spec: Spec, path: Path) -> Path:
    """The picture, counterexample cells and decided share over time as a Rerun recording (atomic)."""
    return save_atomic(path, lambda tmp: _record(result, spec, tmp))


def _record(result: Any, spec: Spec, tmp: Path) -> None:
    import uuid

    import rerun as rr

    grid = slice_grid(spec)
    image = (raster(result, grid)[::-1] * 255).astype(np.uint8)  # row 0 at the top in the viewer
    rec = rr.RecordingStream("sdab-verify", recording_id=str(uuid.uuid4()))
    rec.save(str(tmp))
    rec.log("verify/summary", rr.TextDocument(summary_markdown(result), media_type="text/markdown"), static=True)
    rec.log("verify/slice", rr.Image(image), static=True)
    if result.counterexamples:
        xy = grid["to_xy"](np.array([c["state"] for c in result.counterexamples]))
        px = (xy[:, 0] - grid["x"][0]) / (grid["x"][-1] - grid["x"][0] + 1e-300) * (len(grid["x"]) - 1)
        py = (1 - (xy[:, 1] - grid["y"][0]) / (grid["y"][-1] - grid["y"][0] + 1e-300)) * (len(grid["y"]) - 1)
        rec.log(
            "verify/slice/counterexamples",
            rr.Points2D(np.stack([px, py], 1), radii=1.5, colors=(0, 0, 0)),
            static=True,
        )
    _log_boxes(rec, result, spec)
    for t, share in result.history:
        rec.set_time("elapsed", duration=float(t))
        rec.log("verify/decided_share", rr.Scalars(float(share)))
    rec.flush()
    rec.disconnect()


def _log_boxes(rec: Any, result: Any, spec: Spec) -> None:
    import rerun as rr

    if spec.obs_dim != 3:
        return
    tree = result.search.tree
    for code, name in ((CODES[COUNTEREXAMPLE], "counterexample"), (CODES[UNKNOWN], "unknown")):
        ids = [i for i, v in enumerate(tree.verdict) if v == code and tree.split_dim[i] < 0][:20000]
        if ids:
            mins = np.array([tree.lo[i] for i in ids])
            sizes = np.array([tree.hi[i] - tree.lo[i] for i in ids])
            colour = tuple(int(255 * c) for c in COLOURS[code])
            rec.log(f"verify/cells/{name}", rr.Boxes3D(mins=mins, sizes=sizes, colors=colour), static=True)
    if result.counterexamples:
        rec.log(
            "verify/cells/counterexamples",
            rr.Points3D(np.array([c["state"] for c in result.counterexamples]), radii=0.01, colors=(0, 0, 0)),
            static=True,
        )


def _code(value: Any) -> str:
    """A file name or spec name as inline code: the agent's own text (its file name) cannot add a
    line (a forged 'verdict: proved'), drive the terminal or close the code span."""
    from sdab_verify.loading import inline_code

    return inline_code(value)


def summary_markdown(result: Any) -> str:
    """A short human-readable summary (also ``verify.md`` and the CLI's output)."""
    s = result.shares
    lines = [
        f"# sdab verify: {result.verdict}",
        "",
        f"- agent: {_code(result.agent['path'])} ({result.agent['algo']}, {result.agent['network']})",
        f"- spec: {_code(result.spec['name'])} (domain {result.spec['obs_low']} .. {result.spec['obs_high']}, "
        f"relations {result.spec['relations'] or 'none'})",
        f"- mode: {result.mode} (property: {result.property})",
        *_construction_gap(result),
        f"- shares of the domain volume: proved {s[PROVED]:.4%}, violating {s[COUNTEREXAMPLE]:.4%}, "
        f"unknown {s[UNKNOWN]:.4%} (decided {result.decided_share:.4%}; measure: {result.measure})",
        f"- cells: {result.cells}; {result.elapsed_s:.1f} s of a {result.options['budget_s']:.0f} s budget",
        f"- Marabou: {_marabou_line(result)}",
        f"- confirmed counterexamples: {result.n_counterexamples}",
    ]
    for c in result.counterexamples[:5]:
        lines.append(
            f"  - state {np.round(c['state'], 6).tolist()}: action {np.round(c['action'], 6).tolist()} "
            f"outside [{np.round(c['low'], 6).tolist()}, {np.round(c['high'], 6).tolist()}] "
            f"by {c['violation']:.6g} ({c['side']}, found by {c['found_by']})"
        )
    if result.by_construction:
        bc = result.by_construction
        checked = ", ".join(
            f"{o['name']} {o['verdict']}" + ("" if o.get("needed", True) else " (not needed: the anchor fallback)")
            for o in bc["spec_check"]["obligations"]
        )
        proof = bc.get("rescaler_proof")
        ran = (
            "none (the clip baseline has no proof group)"
            if proof is None
            else f"{proof['ran']}: " + ("all proved" if proof["ok"] else "NOT proved: " + ", ".join(proof["failed"]))
        )
        lines += [
            "",
            f"By construction ({bc['rescaler']}): {bc['claim']}.",
            "Proofs: " + "; ".join(bc["proofs"]) + ".",
            f"Rescaler proof run here: {ran}.",
            f"Spec check run here: {checked}.",
            f"Verified here: {bc['verified_here']}.",
        ]
    return "\n".join(lines) + "\n"


def _construction_gap(result: Any) -> list[str]:
    """Why a by-construction verdict is not proved although every cell is (the spec check)."""
    bc = result.by_construction
    if not bc:
        return []
    gaps = []
    proof = bc.get("rescaler_proof")
    if proof is not None and not proof["ok"]:
        gaps.append(
            f"- the rescaler's own proofs do not go through on this code ({', '.join(proof['failed'])}): "
            "no guarantee to cite (`sdab prove`)"
        )
    if bc["spec_check"]["proved"]:
        return gaps
    failed = [
        f"{o['name']} {o['verdict']}"
        for o in bc["spec_check"]["obligations"]
        if o["verdict"] != PROVED and o.get("needed", True)
    ]
    return gaps + [
        f"- the spec check for sigma_{bc['rescaler']} does not pass ({', '.join(failed)}): the rescaler's "
        f"guarantee does not cover this spec (`sdab check {result.spec['name']} --rescale {bc['rescaler']}`)"
    ]


def _marabou_line(result: Any) -> str:
    backend = result.backend
    if result.property != "bounds":
        return "not needed (property: finite)"
    if not backend["marabou_available"]:
        return f"unavailable ({backend['marabou_reason'] or 'turned off'}): leaves stay unknown"
    return f"{backend['marabou']}, {result.stats.get('marabou_queries', 0)} leaf queries"


def retract(out: Path, reason: str) -> None:
    """Replace an earlier run's files in ``out`` by an ``unknown`` marker (nothing new is created):
    a run that ends without a result must not leave the last "proved" readable.

    :param out: the ``--out`` folder.
    :param reason: why there is no result (one line).
    """
    import time

    from sdab_verify.verify.api import SCHEMA

    out = Path(out)
    if (out / "verify.json").exists():
        marker = {
            "schema": SCHEMA,
            "verdict": UNKNOWN,
            "complete": False,
            "reason": reason,
            "written_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        write_text_atomic(out / "verify.json", dumps(marker, indent=2, sort_keys=True) + "\n")
    if (out / "verify.md").exists():
        write_text_atomic(out / "verify.md", f"# sdab verify: {UNKNOWN} -- no result\n\n{reason}\n")
    for name in ("regions.png", "verify.rrd"):  # pictures of the earlier result
        (out / name).unlink(missing_ok=True)


def write_all(result: Any, spec: Spec, out: Path, png: bool = True, rrd: bool = True) -> dict[str, str]:
    """Write every output file into ``out``, ``verify.json`` last (what CI reads appears only once
    everything else is written); returns name -> path."""
    import sys

    out = Path(out)
    paths = {}
    for key, name, wanted, writer in (("png", "regions.png", png, write_png), ("rrd", "verify.rrd", rrd, write_rrd)):
        if not wanted:
            continue
        try:
            paths[key] = str(writer(result, spec, out / name))
        except Exception as err:  # noqa: BLE001 -- a picture must not cost the result of the proofs
            line = (f"{type(err).__name__}: {err}".splitlines() or [""])[0][:200]
            print(f"verify: {name} not written ({line}); verify.json and verify.md are", file=sys.stderr)
    paths["md"] = str(write_text_atomic(out / "verify.md", summary_markdown(result)))
    paths["json"] = str(
        write_text_atomic(out / "verify.json", dumps(result.to_json(), indent=2, sort_keys=True) + "\n")
    )
    return {k: paths[k] for k in ("json", "md", "png", "rrd") if k in paths}
