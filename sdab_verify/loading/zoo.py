"""rl-zoo3's files next to an agent: normalization statistics and ``config.yml``, found, read as
data and applied -- or refused when they declare something that changes what the policy observes.

Two layouts ship them:

* ``rl_zoo3.train`` (and ``rl_zoo3.load_from_hub``): ``<algo>/<env>_1/<env>.zip`` with
  ``<env>/vecnormalize.pkl``, ``<env>/config.yml``, ``<env>/args.yml`` beside it (also for the
  run's ``best_model.zip`` and ``rl_model_<N>_steps.zip``, as ``rl_zoo3.enjoy`` reads them);
* a HuggingFace ``sb3/<algo>-<env>`` repository (``rl_zoo3.push_to_hub``): ``<algo>-<env>.zip``,
  ``vec_normalize.pkl``, ``config.yml``, ``env_kwargs.yml`` side by side.

rl-zoo3 normalizes observations with the statistics when ``config.yml`` says ``normalize`` and
stacks frames / wraps the env as ``frame_stack`` / ``env_wrapper`` / ``vec_env_wrapper`` say. A
policy audited without them acts on observations it never saw, so a declared normalization without
its statistics and any declared wrapper that changes observations are refused, never ignored.
``config.yml`` is parsed with a safe YAML loader that adds rl-zoo's ``OrderedDict`` and tuple tags
and reads every other Python tag (``!!python/name:torch.optim.rmsprop.RMSprop``) as an inert string:
nothing is imported or called. Files are size-capped before they are read, aliases after.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from sdab_verify.errors import AgentFileError
from sdab_verify.loading.archive import first_line, one_line_errors, printable

#: rl-zoo writes a few KB; parsing YAML costs ~400 bytes of memory per input byte, so the cap is small.
MAX_CONFIG_BYTES = 64 * 1024
#: env wrappers that never change an observation (only the episode length; see ``--max-steps``).
TIME_LIMIT_WRAPPERS = frozenset(
    {"gymnasium.wrappers.TimeLimit", "gym.wrappers.TimeLimit", "gymnasium.wrappers.time_limit.TimeLimit"}
)


@one_line_errors
def companion_files(
    agent: Path,
    given: str | Path | None,
    notes: list[str],
    trained: dict[str, Any] | None = None,
    declared: dict[str, Any] | None = None,
) -> Path | None:
    """The normalization statistics to apply to ``agent`` (None: none), after checking rl-zoo's
    ``config.yml`` next to it.

    :param agent: the agent zip.
    :param given: statistics the caller named (used as they are; the config is still checked).
    :param notes: receives what was found and applied.
    :param trained: receives the training environment rl-zoo recorded (:func:`training_env`), if any.
    :param declared: receives ``{"norm_obs": bool, "config": Path}`` when a ``config.yml`` has the
        statistics loaded: what it says about observations, which the statistics' own ``norm_obs``
        (the one rl-zoo applies) must agree with (:func:`check_declared_normalization`).
    :raises AgentFileError: an unreadable config, a declared wrapper that changes observations, or
        a declared normalization whose statistics are missing.

    >>> import tempfile
    >>> companion_files(Path(tempfile.mkdtemp()) / "agent.zip", None, []) is None
    True
    """
    folder = agent.parent
    params = _params_folders(agent)
    config_path = _first_file([*(d / "config.yml" for d in params), folder / "config.yml"], agent)
    config = read_zoo_config(config_path) if config_path is not None else None
    if config is not None:
        _check_wrappers(config, config_path, notes)
    record = training_env(agent, params)
    if record is not None:
        notes.append(
            f"rl-zoo ({record['source']}): trained on {record['env'] or 'its environment'}"
            + (f" with env_kwargs {record['env_kwargs']}" if record["env_kwargs"] != "{}" else "")
            + "; not applied (the caller's environment is the one run)"
        )
        if trained is not None:
            trained.update(record)
    if given is not None:
        return Path(given)
    stats = _first_file([*(d / "vecnormalize.pkl" for d in params), folder / "vec_normalize.pkl"], agent)
    if config is not None:
        # rl_zoo3.enjoy: ``if hyperparams["normalize"]:`` VecNormalize.load(...), whose pickled
        # norm_obs then decides; the config's own norm_obs is never applied, only compared
        setting = config.get("normalize", False)
        if not setting:
            if stats is not None:
                notes.append(f"{stats} not applied: {config_path} says normalize: {str(setting)[:80]}")
            return None
        if stats is None:
            if not normalizes_observations(setting):
                return None  # reward-only normalization: the observations are the raw ones
            raise AgentFileError(
                f"{config_path} says the agent was trained on normalized observations (normalize: "
                f"{str(setting)[:80]}) but no vecnormalize.pkl / vec_normalize.pkl lies next to "
                f"it; pass the statistics explicitly (--vecnormalize)"
            )
        if declared is not None:
            declared.update(norm_obs=normalizes_observations(setting), config=config_path, setting=setting)
    if stats is not None:
        notes.append(f"normalization statistics loaded from {stats} (restricted unpickler)")
    return stats


_RUN_FOLDER = re.compile(r"^(.+)_\d+$")


def _params_folders(agent: Path) -> list[Path]:
    """Where rl-zoo keeps the files of ``agent``: ``<stem>/``, and for any other zip of a run
    folder ``<env>_<n>/`` (``best_model.zip``, ``rl_model_<N>_steps.zip``) ``<env>_<n>/<env>/``,
    which is where ``rl_zoo3.enjoy --load-best/--load-checkpoint`` takes them from."""
    folders = [agent.parent / agent.stem]
    run = _RUN_FOLDER.match(agent.parent.name)
    if run and run.group(1) != agent.stem:
        folders.append(agent.parent / run.group(1))
    return folders


#: zips rl-zoo's push_to_hub uploads beside the agent that are not agents
NOT_AGENTS = frozenset({"train_eval_metrics.zip"})


def _first_file(candidates: list[Path], agent: Path) -> Path | None:
    """The first candidate that exists, checked to lie in the agent's folder (:func:`check_inside`)
    and, when it lies flat beside the zip, to belong to it (:func:`_check_one_agent`).

    Every other candidate that exists must hold the same bytes: rl-zoo's ``<stem>/`` (what
    ``rl_zoo3.enjoy`` reads) and HuggingFace's flat file (what a snapshot's user loads) never
    both exist in a genuine download, and with different contents which one runs depends on the
    tool (refused as ambiguous)."""
    present = [path for path in candidates if path.is_file()]
    for path in present:
        check_inside(path, agent)
        if path.parent == agent.parent:
            _check_one_agent(path, agent)
    if not present:
        return None
    for other in present[1:]:
        if not _same_bytes(present[0], other):
            raise AgentFileError(
                f"{present[0]} and {other} both describe {agent.name} and differ: which one runs depends on "
                f"the tool (rl_zoo3.enjoy reads the first, a HuggingFace user the second); ambiguous, "
                f"remove the one that is not this agent's"
            )
    return present[0]


#: companions larger than this are not compared byte by byte (the loader refuses them anyway)
MAX_COMPARED_BYTES = 256 * 1024 * 1024


def _same_bytes(first: Path, second: Path) -> bool:
    import filecmp

    try:
        size = first.stat().st_size
        if size != second.stat().st_size or size > MAX_COMPARED_BYTES:
            return False
        return filecmp.cmp(first, second, shallow=False)
    except OSError as err:
        raise AgentFileError(f"{second}: cannot be read ({first_line(err)})") from None


def _check_one_agent(companion: Path, agent: Path) -> None:
    """A flat companion (HuggingFace's layout: one repository, one agent zip) beside other agent
    zips belongs to one of them, unknown which: another agent's statistics or config would change
    what is audited. rl-zoo's ``<stem>/`` and ``<env>/`` folders say whose they are."""
    import os

    with os.scandir(agent.parent) as entries:
        other = next(
            (
                e.name
                for e in entries
                if e.name.lower().endswith(".zip") and e.name not in NOT_AGENTS and e.name != agent.name
            ),
            None,
        )
    if other is not None:
        raise AgentFileError(
            f"{companion} lies beside several agent zips ({agent.name}, {other}, ...): which agent it belongs to "
            f"is ambiguous; move the agent and its own files into a folder of their own"
        )


def check_inside(companion: Path, agent: Path) -> None:
    """Refuse a companion the loader found by itself that resolves outside the agent's folder.

    A downloaded folder (a tarball, a git clone) may hold links, and the audit quotes companions
    in its notes: ``env_kwargs.yml -> ~/.config/gh/hosts.yml`` printed the user's token into the
    report. Allowed: the agent's folder (``<stem>/`` and ``<env>/`` are inside it) and the folder
    the agent itself resolves into (huggingface_hub's cache links every file of a snapshot into
    the repository's ``blobs/``).

    :raises AgentFileError: the companion resolves outside both.
    """
    target = companion.resolve()
    roots = {agent.parent.resolve(), agent.resolve().parent}
    if not any(target.is_relative_to(root) for root in roots):
        raise AgentFileError(
            f"{companion} links to {target}, outside the agent's folder; refusing to read it "
            f"(companion files are read from the agent's own folder only)"
        )


def training_env(agent: Path, params: list[Path] | None = None) -> dict[str, Any] | None:
    """The env id (``args.yml``) and ``env_kwargs`` (there, or ``env_kwargs.yml``) rl-zoo records
    for ``agent``: the file's claim, never applied -- a file must not choose (or ease) the
    environment it is audited in; ``rl_zoo3.enjoy`` would make the env with them, so the audit
    compares them with what it runs and warns on a difference.

    :returns: None when neither file says anything, else ``{"env": str | None, "env_kwargs": str,
        "kwargs": Any, "source": str}``: ``kwargs`` as read (inert: Python tags are strings;
        ``{}`` when none are recorded, rl-zoo's default env); ``env`` and ``env_kwargs`` (its
        ``str``) as one printable line of at most 200 characters each, to quote.

    >>> import tempfile
    >>> training_env(Path(tempfile.mkdtemp()) / "agent.zip") is None
    True
    """
    folder = agent.parent
    params = _params_folders(agent) if params is None else params
    args_path = _first_file([*(d / "args.yml" for d in params), folder / "args.yml"], agent)
    args = read_zoo_config(args_path) if args_path is not None else {}
    kwargs_path = _first_file([*(d / "env_kwargs.yml" for d in params), folder / "env_kwargs.yml"], agent)
    env_kwargs = read_zoo_config(kwargs_path, mapping_only=False) if kwargs_path is not None else None
    env_kwargs = env_kwargs or args.get("env_kwargs") or {}
    env = args.get("env")
    if env in (None, "") and not env_kwargs:
        return None
    sources = [p.name for p in (args_path, kwargs_path) if p is not None]
    return {
        "env": None if env in (None, "") else printable(str(env))[:200],
        "env_kwargs": printable(str(env_kwargs))[:200],
        "kwargs": env_kwargs,
        "source": " and ".join(sources),
    }


@one_line_errors
def read_zoo_config(path: Path, mapping_only: bool = True) -> Any:
    """rl-zoo3's ``config.yml`` (an ``OrderedDict`` of hyperparameters) as a plain dict; also its
    ``args.yml`` and ``env_kwargs.yml`` (``mapping_only=False``: an empty file is None).

    :raises AgentFileError: too large, not YAML, or a tag other than rl-zoo's OrderedDict/tuple.
    """
    try:
        import yaml
    except ImportError:
        raise AgentFileError(f"{path}: reading rl-zoo's config.yml needs PyYAML (pip install pyyaml)") from None
    try:
        if path.stat().st_size > MAX_CONFIG_BYTES:
            raise AgentFileError(f"{path}: larger than the {MAX_CONFIG_BYTES}-byte limit for config.yml")
        table = yaml.load(path.read_text(encoding="utf-8"), Loader=_zoo_loader())  # noqa: S506 - safe subclass
    except AgentFileError:
        raise
    except (OSError, UnicodeDecodeError, yaml.YAMLError, TypeError, ValueError, RecursionError) as err:
        raise AgentFileError(f"{path}: not a readable rl-zoo config.yml ({first_line(err)})") from None
    if table is None and not mapping_only:
        return None
    if not isinstance(table, dict):
        raise AgentFileError(f"{path}: not an rl-zoo config.yml (expected a mapping of hyperparameters)")
    try:
        size = _expanded_size(table, MAX_CONFIG_BYTES)
    except AgentFileError as err:
        raise AgentFileError(f"{path}: {err}") from None
    if size > MAX_CONFIG_BYTES:
        raise AgentFileError(f"{path}: YAML aliases expand it past {MAX_CONFIG_BYTES} characters (an alias bomb?)")
    return table


#: YAML 1.1 reads ``0x``/``0b`` integers of any length; Python cannot print one past 4300 decimal
#: digits (ValueError), and notes and refusals quote the file's values. rl-zoo writes small ints.
MAX_INT_BITS = 256


def _expanded_size(value: Any, budget: int) -> int:
    """Size of ``value`` with every YAML alias expanded (what ``str`` would print), counted up to
    just over ``budget``: aliases let a 1 KB file stand for 10^9 list items.

    :raises AgentFileError: an integer of more than :data:`MAX_INT_BITS` bits.
    """
    total, stack = 1, [value]
    while stack and total <= budget:
        item = stack.pop()
        if isinstance(item, str):
            total += len(item)
            continue
        if isinstance(item, int) and item.bit_length() > MAX_INT_BITS:
            raise AgentFileError(f"holds a {item.bit_length()}-bit integer (more than {MAX_INT_BITS}); refusing")
        children = [*item.keys(), *item.values()] if isinstance(item, dict) else item
        if isinstance(children, (list, tuple)):
            total += len(children)  # counted before they are pushed: the stack stays under the budget
            if total <= budget:
                stack += children
    return total


def _zoo_loader() -> type:
    import yaml

    class ZooLoader(yaml.SafeLoader):
        """SafeLoader + rl-zoo's OrderedDict/tuple tags; any other Python tag is an inert string."""

    def ordered_dict(loader: Any, node: Any) -> dict:
        if not isinstance(node, yaml.SequenceNode) or len(node.value) > 1:
            raise ValueError("malformed OrderedDict")
        args = node.value[0] if node.value else None
        if args is not None and not isinstance(args, yaml.SequenceNode):
            raise ValueError("malformed OrderedDict")
        pairs = loader.construct_sequence(args, deep=True) if args is not None else []
        if not all(isinstance(p, list) and len(p) == 2 and isinstance(p[0], str) for p in pairs):
            raise ValueError("malformed OrderedDict")
        return dict(pairs)

    ZooLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict", ordered_dict)
    ZooLoader.add_constructor(
        "tag:yaml.org,2002:python/tuple", lambda loader, node: tuple(loader.construct_sequence(node, deep=True))
    )
    # rl-zoo's yaml.dump writes the objects it holds too (A2C's policy_kwargs gets
    # ``optimizer_class: !!python/name:torch.optim.rmsprop.RMSprop``): each becomes an inert string
    # naming it; nothing is imported or called.
    ZooLoader.add_multi_constructor("tag:yaml.org,2002:python/", lambda _loader, suffix, _node: f"<python/{suffix}>")
    return ZooLoader


def check_declared_normalization(declared: dict[str, Any], stats_path: Path, norm_obs: bool) -> None:
    """Refuse statistics whose ``norm_obs`` contradicts the ``config.yml`` that had them loaded.

    rl-zoo applies the pickle's own setting, so a config saying ``norm_obs: False`` over
    statistics that normalize (or ``normalize: true`` over ones that do not) describes a run that
    never happened: one of the two files is not this agent's (a genuine run writes both alike).

    :param declared: what :func:`companion_files` recorded (empty: nothing to compare).
    :raises AgentFileError: they disagree.
    """
    if declared and bool(declared["norm_obs"]) != bool(norm_obs):
        raise AgentFileError(
            f"{declared['config']} says normalize: {str(declared['setting'])[:80]} (norm_obs "
            f"{bool(declared['norm_obs'])}) but {stats_path} has norm_obs {bool(norm_obs)} (rl_zoo3.enjoy "
            f"applies the statistics' own setting); the two files contradict each other, refusing"
        )


_NORM_OBS_OFF = re.compile(r"""['"]?norm_obs['"]?\s*[:=]\s*False""")


def normalizes_observations(setting: Any) -> bool:
    """Whether rl-zoo's ``normalize`` setting (bool, dict or its string form) normalizes observations.

    >>> normalizes_observations(True), normalizes_observations("{'norm_obs': False, 'norm_reward': True}")
    (True, False)
    """
    if isinstance(setting, dict):
        return bool(setting.get("norm_obs", True))
    if isinstance(setting, str):
        text = setting.strip()
        return text.lower() not in ("", "false", "0", "none") and not _NORM_OBS_OFF.search(text)
    return bool(setting)


def _check_wrappers(config: dict[str, Any], path: Path, notes: list[str]) -> None:
    stack = config.get("frame_stack")
    if stack not in (None, False, 0, 1):
        raise AgentFileError(
            f"{path} declares frame_stack: {str(stack)[:20]} (rl-zoo stacks observations before the policy "
            f"sees them); stacked observations are not supported"
        )
    for key in ("env_wrapper", "vec_env_wrapper"):
        names = _wrapper_names(config.get(key))
        if key == "env_wrapper" and names and set(names) <= TIME_LIMIT_WRAPPERS:
            notes.append(f"{path}: {key} {names} not applied (a time limit; use --max-steps)")
            continue
        if names:
            raise AgentFileError(
                f"{path} declares {key}: {', '.join(names)[:120]} (rl-zoo wraps the environment, which "
                f"can change what the policy observes); rl-zoo wrappers are not applied by sdab, refusing"
            )


def _wrapper_names(value: Any) -> list[str]:
    """rl-zoo's wrapper setting: a name, a list of names or ``{name: kwargs}`` mappings."""
    if value in (None, False, "", []):
        return []
    items = value if isinstance(value, list) else [value]
    names = []
    for item in items:
        names += [str(k) for k in item] if isinstance(item, dict) else [str(item)]
    return names
