"""rl-zoo3 integration: its hyperparameter files for ``sdab train``, and its ``train`` with bsac/btd3.

* :func:`load_zoo_hyperparams` reads an rl-zoo3 ``hyperparams/<algo>.yml``-style file for
  ``sdab train --hyperparams FILE.yml`` (parsed as data; nothing in it is evaluated).
* :func:`register_with_rl_zoo` adds ``bsac``/``btd3`` to rl-zoo3's algorithm table;
  ``python -m sdab_verify.zoo train --algo bsac --env Pendulum-v1 -conf FILE.yml`` runs rl-zoo3's own
  ``train`` with them (rl-zoo3 is the optional extra ``sdab-verify[zoo]``). The environment side is
  :mod:`sdab_verify.envs.bounded` (``env_wrapper`` and ``sdab/Bounded-v0``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from sdab_verify.errors import SdabError
from sdab_verify.inputs import read_small_text

MAX_HYPERPARAMS_BYTES = 1024 * 1024
#: rl-zoo3 keys ``sdab train`` cannot honour (they configure rl-zoo3's own env pipeline).
_ZOO_UNSUPPORTED = ("env_wrapper", "vec_env_wrapper", "frame_stack", "callback", "normalize_kwargs")


def load_zoo_hyperparams(path: str | Path, env_id: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """Hyperparameters for ``env_id`` from an rl-zoo3 YAML file (``hyperparams/<algo>.yml`` format).

    The file maps env ids to settings. rl-zoo3's ``policy_kwargs`` strings (``"dict(net_arch=[64,
    64])"``) are parsed as literals, never evaluated; ``noise_type: normal`` + ``noise_std`` becomes
    ``exploration_std``; ``normalize: "{'norm_obs': False, 'norm_reward': True}"`` becomes the
    ``norm_reward`` training option (observation normalization is refused: the spec bounds raw
    observations, and an audit would need the statistics).

    :param path: the YAML file (at most 1 MiB).
    :param env_id: the entry to use.
    :returns: ``(hyperparameters, training options)``.
    :raises SdabError: unreadable file, no entry for ``env_id``, or a setting that cannot be honoured.
    """
    import yaml

    path = Path(path)
    try:
        table = yaml.safe_load(read_small_text(path, "a hyperparameter file", MAX_HYPERPARAMS_BYTES))
    except yaml.YAMLError as err:
        raise SdabError(f"cannot read hyperparameters {path}: {str(err).splitlines()[0]}") from None
    except RecursionError:  # "[[[[..." nested beyond the parser's stack
        raise SdabError(f"cannot read hyperparameters {path}: nested too deeply") from None
    if not isinstance(table, dict) or not isinstance(table.get(env_id), dict):
        keys = sorted(map(str, table)) if isinstance(table, dict) else []
        raise SdabError(f"{path} has no hyperparameters for {env_id} (entries: {', '.join(keys) or 'none'})")
    return _from_zoo(dict(table[env_id]), path)


def _from_zoo(entry: dict[str, Any], path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    options: dict[str, Any] = {}
    for key in _ZOO_UNSUPPORTED:
        if entry.get(key) not in (None, False):
            raise SdabError(f"{path}: {key!r} is not supported by sdab train (use rl-zoo3 with the sdab wrapper)")
        entry.pop(key, None)
    if entry.pop("policy", "MlpPolicy") != "MlpPolicy":
        raise SdabError(f"{path}: only policy 'MlpPolicy' is supported")
    if _integral(entry.pop("n_envs", 1), f"{path}: n_envs") != 1:
        raise SdabError(f"{path}: n_envs other than 1 is not supported by sdab train")
    if "n_timesteps" in entry:
        entry["n_timesteps"] = _integral(entry["n_timesteps"], f"{path}: n_timesteps")
    if isinstance(entry.get("policy_kwargs"), str):
        entry["policy_kwargs"] = _literal_kwargs(entry["policy_kwargs"], path)
    noise = entry.pop("noise_type", None)
    std = entry.pop("noise_std", None)
    if noise not in (None, "normal"):
        raise SdabError(f"{path}: noise_type {_quote(noise)} is not supported (only 'normal')")
    if noise == "normal":
        entry["exploration_std"] = _positive(0.1 if std is None else std, f"{path}: noise_std")
    normalize = entry.pop("normalize", False)
    if isinstance(normalize, str):  # rl-zoo writes "{'norm_obs': ...}" and "dict(norm_obs=...)"
        normalize = _literal_kwargs(normalize, path, "normalize") if "(" in normalize else _literal(normalize, path)
    if normalize is True or (isinstance(normalize, dict) and normalize.get("norm_obs", True)):
        raise SdabError(
            f"{path}: observation normalization is not supported (the spec bounds raw observations); "
            "use normalize: \"{'norm_obs': False, 'norm_reward': True}\""
        )
    if isinstance(normalize, dict) and normalize.get("norm_reward", True):
        options["norm_reward"] = True
    return entry, options


def _quote(value: Any) -> str:
    """A file's value, quoted in one short line (Python cannot print an int past 4300 digits)."""
    if isinstance(value, int) and value.bit_length() > 256:
        return f"<a {value.bit_length()}-bit integer>"
    return repr(value)[:80]


def _as_float(value: Any, what: str) -> float | None:
    """``value`` (a number, or a string YAML 1.1 left unparsed such as ``1e6``) as a float; None
    past float's range. Booleans, other types and other strings are refused."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise SdabError(f"{what} must be a number, got {_quote(value)}")
    try:
        return float(value)
    except ValueError:
        raise SdabError(f"{what} must be a number, got {_quote(value)}") from None
    except OverflowError:
        return None


def _integral(value: Any, what: str) -> int:
    """A positive whole number (``1e6``, which YAML 1.1 reads as a string, included); other strings,
    booleans, inf, NaN and integers past float's range are refused."""
    number = _as_float(value, what)
    if number is None:
        raise SdabError(f"{what} must be a positive whole number below 2**1024, got {_quote(value)}")
    if not (math.isfinite(number) and number.is_integer() and number > 0):
        raise SdabError(f"{what} must be a positive whole number, got {_quote(value)}")
    return int(number)


def _positive(value: Any, what: str) -> float:
    number = _as_float(value, what)
    if number is None or not (math.isfinite(number) and number > 0):
        raise SdabError(f"{what} must be a positive finite number, got {_quote(value)}")
    return number


def _literal(text: str, path: Path) -> Any:
    import ast

    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError, TypeError, MemoryError, RecursionError):
        raise SdabError(f"{path}: {text[:80]!r} is not a literal") from None


#: activation names rl-zoo3 files use for SB3's default (ReLU); other activations are refused
#: because :func:`policy_metadata` (and the safe loader) assume ReLU.
_RELU_NAMES = ("nn.ReLU", "th.nn.ReLU", "torch.nn.ReLU")


def _literal_kwargs(text: str, path: Path, what: str = "policy_kwargs") -> dict[str, Any]:
    """``"dict(a=1, b=[2])"`` or ``"{'a': 1}"`` -> dict, through the AST (nothing is evaluated)."""
    import ast

    try:
        node = ast.parse(text.strip(), mode="eval").body
    except (SyntaxError, ValueError, MemoryError, RecursionError):
        raise SdabError(f"{path}: {what} {text[:80]!r} does not parse") from None
    if isinstance(node, ast.Dict):
        return _literal(text, path)
    if not (
        isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args
    ):
        raise SdabError(f"{path}: {what} must be dict(...) of literals, got {text[:80]!r}")
    out: dict[str, Any] = {}
    for kw in node.keywords:
        if kw.arg is None:  # dict(**x): the keys are not literals
            raise SdabError(f"{path}: {what} {text[:80]!r} unpacks a mapping (**); write its keys out")
        source = ast.get_source_segment(text.strip(), kw.value) or ""
        if kw.arg == "activation_fn":
            if source not in _RELU_NAMES:
                raise SdabError(f"{path}: activation_fn {source!r} is not supported (only ReLU)")
            continue
        if isinstance(kw.value, ast.Call) and isinstance(kw.value.func, ast.Name) and kw.value.func.id == "dict":
            out[kw.arg] = _literal_kwargs(source, path, what)
        else:
            out[kw.arg] = _literal(source, path)
    return out


def register_with_rl_zoo() -> None:
    """Add ``bsac`` and ``btd3`` to rl-zoo3's algorithm table, so ``rl_zoo3.train`` accepts ``--algo bsac``.

    ``python -m sdab_verify.zoo train --algo bsac --env ...`` does this and then runs rl-zoo3's
    own ``train`` (pass ``--gym-packages sdab_verify.envs`` for ``sdab/Bounded-v0``).
    """
    import rl_zoo3
    import rl_zoo3.utils

    from sdab_verify.algos import BSAC, BTD3

    for table in (rl_zoo3.ALGOS, rl_zoo3.utils.ALGOS):
        table.update({"bsac": BSAC, "btd3": BTD3})


def main() -> None:
    """``python -m sdab_verify.zoo train ARGS``: rl-zoo3's ``train`` with bsac/btd3 registered."""
    import sys

    from rl_zoo3.train import train

    register_with_rl_zoo()
    if sys.argv[1:2] == ["train"]:
        del sys.argv[1]
    train()


if __name__ == "__main__":
    main()
