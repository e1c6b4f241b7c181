"""Leaf cells to Marabou: is there an input in the box whose pre-squash output crosses a threshold?

The pre-squash network (float64 copy of the float32 weights) is exported once with
``torch.onnx.export(dynamo=False)`` (the TorchScript exporter: works offline, no onnxscript) and
read with ``Marabou.read_onnx``. One query per (cell, side): input bounds = the float32 box, one
output inequality. The bound condition on the action becomes a threshold on the pre-activation by
monotonicity of tanh and the affine map (:func:`pre_threshold`, outward-rounded with ``mpmath.iv``,
plus the float32 execution error and :data:`MARGIN` for Marabou's own floating-point tolerances).
``unsat`` proves the side; ``sat`` gives a witness for the caller to re-execute; anything else
(timeout, error, Marabou missing) is ``unknown`` -- never a proof.
"""

from __future__ import annotations

import contextlib
import io
import tempfile
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from sdab_verify.quiet import silenced_stdout
from sdab_verify.verify.network import ActorNet

#: added to every threshold in the direction that makes ``unsat`` harder (Marabou's LP tolerances)
MARGIN = 1e-5


def pre_threshold(net: ActorNet, dim: int, action: float, side: str) -> float | None:
    """The pre-activation value m with: real action(m') >= ``action`` for all m' >= m (side "lower"),
    or <= ``action`` for all m' <= m (side "upper"); None when no finite m works.

    :param action: the action threshold (already including the squash error margin).
    """
    from mpmath import iv

    if net.identity_scaling:
        t = iv.mpf(action)
    else:
        low, high = iv.mpf(float(net.action_low[dim])), iv.mpf(float(net.action_high[dim]))
        t = 2 * (iv.mpf(action) - low) / (high - low) - 1
    if side == "lower":
        if float(t.b) <= -1:
            return -np.inf  # every output is above
        if float(t.b) >= 1:
            return None
        m = iv.log((1 + t) / (1 - t)) / 2
        return float(m.b)
    if float(t.a) >= 1:
        return np.inf
    if float(t.a) <= -1:
        return None
    m = iv.log((1 + t) / (1 - t)) / 2
    return float(m.a)


class MarabouBackend:
    """One exported network, many box queries.

    :param net: the actor.
    :param workdir: where the ONNX file goes (a temporary folder by default).
    """

    def __init__(self, net: ActorNet, workdir: str | Path | None = None) -> None:
        self.net = net
        self.available = False
        self.reason = ""
        self.version: str | None = None
        self.queries = 0
        self._tmp = None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "Tensorflow parser is unavailable": we read ONNX
                from maraboupy import Marabou

            self._marabou = Marabou
            self.version = _version()
            if workdir is None:
                self._tmp = tempfile.TemporaryDirectory(prefix="sdab-verify-")
                workdir = self._tmp.name
            self.path = Path(workdir) / "actor_pre_squash.onnx"
            self._export()
            self._read()  # fail early (unsupported layer, parser error)
            self.available = True
        except Exception as err:  # noqa: BLE001 -- any failure means "no complete verifier", never a proof
            self.reason = f"{type(err).__name__}: {err}".splitlines()[0][:300]

    def _export(self) -> None:
        import torch

        model = self.net.to_torch().eval()
        dummy = torch.zeros(1, self.net.in_dim, dtype=torch.float64)
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            torch.onnx.export(
                model, (dummy,), str(self.path), dynamo=False, input_names=["obs"], output_names=["pre_squash"]
            )

    def _read(self) -> Any:
        with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
            warnings.simplefilter("ignore")
            return self._marabou.read_onnx(str(self.path))

    def query(
        self, lo: np.ndarray, hi: np.ndarray, dim: int, threshold: float, side: str, timeout_s: float
    ) -> tuple[str, np.ndarray | None]:
        """Is there x in [lo, hi] with m_dim(x) <= threshold (side "lower") / >= threshold ("upper")?

        :returns: ``("unsat", None)`` (no such x: the side is proved), ``("sat", x)`` or ``("unknown", None)``.
        """
        if not self.available:
            return "unknown", None
        self.queries += 1
        try:
            network = self._read()
            inputs = np.asarray(network.inputVars[0]).reshape(-1)
            outputs = np.asarray(network.outputVars[0]).reshape(-1)
            for var, a, b in zip(inputs, lo, hi):
                network.setLowerBound(int(var), float(a))
                network.setUpperBound(int(var), float(b))
            y = int(outputs[dim])
            if side == "lower":
                network.addInequality([y], [1.0], float(threshold + MARGIN))
            else:
                network.addInequality([y], [-1.0], float(-(threshold - MARGIN)))
            options = self._marabou.createOptions(timeoutInSeconds=max(1, int(np.ceil(timeout_s))), verbosity=0)
            with silenced_stdout():
                exit_code, values, _stats = network.solve(options=options, verbose=False)
        except Exception:  # noqa: BLE001 -- a failing query is unknown, never a proof
            return "unknown", None
        if exit_code == "unsat":
            return "unsat", None
        if exit_code == "sat":
            return "sat", np.array([values[int(v)] for v in inputs], dtype=np.float64)
        return "unknown", None


def _version() -> str | None:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("maraboupy")
    except PackageNotFoundError:
        return None
