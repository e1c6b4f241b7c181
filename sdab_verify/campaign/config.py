"""A campaign file (TOML) -> the list of training runs it describes (:class:`RunPlan`).

Format (every key documented in ``docs/campaign.md``; an unknown key is an error, not ignored)::

    [campaign]
    name = "paper"                  # default: the file's stem

    [defaults]                      # any [[grid]] key, for every grid
    profile = "paper"
    eval_every = 5000

    [audit]                         # audits of the finished agents
    episodes = 10

    [report]                        # sdab report over the campaign's agents
    enabled = true

    [[grid]]                        # one grid: env x specs x algos x rescales x seeds x profiles
    env = "Pendulum-v1"
    specs = ["pendulum-stabilize", "pendulum-avoid"]
    algos = ["bsac", "sac"]
    rescales = ["lin", "hyp", "none"] # pairs an algorithm cannot take are left out (bsac+none, sac+lin)
    seeds = [0, 1, 2]               # or a count: 3
    steps = 50000
    anchor_fallback = "clip"        # applies to pwl/hyp only

>>> import tomllib
>>> text = '''
... [[grid]]
... env = "Pendulum-v1"
... specs = ["pendulum-stabilize"]
... algos = ["bsac", "sac"]
... rescales = ["lin", "none"]
... seeds = 2
... steps = 300
... '''
>>> [r.key.rsplit("/", 1)[1] for r in campaign_from_dict(tomllib.loads(text)).runs]
['bsac_lin_seed0', 'sac_none_seed0', 'bsac_lin_seed1', 'sac_none_seed1']
"""

from __future__ import annotations

import dataclasses
import itertools
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sdab_verify.cli import is_seed
from sdab_verify.errors import SdabError
from sdab_verify.inputs import read_small_text
from sdab_verify.train import BASELINE_ALGOS, BOUNDED_ALGOS, RESCALERS, TrainOptions, env_short
from sdab_verify.vocab import SIGMAS

if TYPE_CHECKING:
    from sdab_verify.spec import Spec

MAX_CONFIG_BYTES = 1024 * 1024
MAX_RUNS = 10_000  # a typo like seeds = 1000000 must not build a million-run plan

GRID_KEYS = {
    "env",
    "specs",
    "algos",
    "rescales",
    "seeds",
    "steps",
    "profile",
    "profiles",
    "anchor_fallback",
    "hyperparams",
    "set",
    "options",
    "variant",
    "eval_every",
    "eval_episodes",
    "checkpoint_every",
}
SECTIONS = {
    "campaign": {"name"},
    "defaults": GRID_KEYS - {"variant"},
    "audit": {"enabled", "episodes", "seed"},
    "report": {"enabled", "episodes"},
}


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """One training run of a campaign (what :class:`sdab_verify.train.TrainRun` gets).

    ``key`` is the run's stem relative to the campaign folder: ``[variants/<variant>/]agents/<env>/
    <spec>/<algo>_<rescale>_seed<S>`` -- the layout ``sdab train`` and ``sdab report`` use.
    """

    env_id: str
    spec: str  # as given (name or absolute path[:NAME]): workers load it themselves
    spec_name: str
    spec_hash: str
    algo: str
    rescale: str
    seed: int
    steps: int
    profile: str = "paper"
    anchor_fallback: str | None = None
    hyperparams: str | None = None
    overrides: tuple[tuple[str, Any], ...] = ()
    options: TrainOptions = TrainOptions()
    variant: str | None = None
    eval_every: int = 0
    eval_episodes: int = 5
    checkpoint_every: int = 0

    @property
    def key(self) -> str:
        prefix = f"variants/{self.variant}/" if self.variant else ""
        return f"{prefix}agents/{env_short(self.env_id)}/{self.spec_name}/{self.algo}_{self.rescale}_seed{self.seed}"

    @property
    def enforced(self) -> str | None:
        """The rescaler a deployment (and the audit) runs the agent through; None for a baseline."""
        return self.rescale if self.rescale in SIGMAS else None

    def train_kwargs(self, out: Path) -> dict[str, Any]:
        """Keyword arguments of :func:`sdab_verify.train.train` for this run under campaign folder ``out``."""
        return dict(
            env_id=self.env_id,
            spec=self.spec,
            algo=self.algo,
            rescale=self.rescale,
            steps=self.steps,
            seed=self.seed,
            out=out / self.key,
            runs_dir=out / "runs",
            profile=self.profile,
            eval_every=self.eval_every,
            eval_episodes=self.eval_episodes,
            checkpoint_every=self.checkpoint_every,
            anchor_fallback=self.anchor_fallback,
            overrides=dict(self.overrides),
            hyperparams_file=self.hyperparams,
            options=self.options,
        )


@dataclasses.dataclass(frozen=True)
class Campaign:
    """A parsed campaign file."""

    name: str
    runs: tuple[RunPlan, ...]
    audit: dict[str, Any]
    report: dict[str, Any]
    source: str = ""


def load_campaign(path: str | Path) -> Campaign:
    """Read and check a campaign file (specs are loaded once here, for their names and hashes).

    :param path: the TOML file (at most 1 MiB); relative spec paths and ``hyperparams`` files are
        relative to its folder.
    :raises SdabError: unreadable file, unknown key, empty grid, colliding runs.
    """
    path = Path(path)
    text = read_small_text(path, "a campaign file", MAX_CONFIG_BYTES)  # /dev/zero reports size 0
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise SdabError(f"{path}: not valid TOML: {err}") from None
    except RecursionError:  # tomllib recurses per level: 5,000 brackets are 10 kB
        raise SdabError(f"{path}: not valid TOML: nested too deeply") from None
    campaign = campaign_from_dict(data, base=path.parent, default_name=path.stem)
    return dataclasses.replace(campaign, source=str(path))


def campaign_from_dict(data: dict[str, Any], base: Path = Path("."), default_name: str = "campaign") -> Campaign:
    """The :class:`Campaign` of a parsed TOML document (see the module docstring)."""
    unknown = set(data) - set(SECTIONS) - {"grid"}
    if unknown:
        raise SdabError(
            f"campaign: unknown section(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(SECTIONS))}, [[grid]]"
        )
    for section, keys in SECTIONS.items():
        _known(data.get(section, {}), keys, f"[{section}]")
    grids = data.get("grid")
    if not isinstance(grids, list) or not grids:
        raise SdabError("campaign: no [[grid]] table: nothing to run")
    defaults = data.get("defaults", {})
    runs: list[RunPlan] = []
    for number, grid in enumerate(grids, 1):
        _known(grid, GRID_KEYS, f"[[grid]] #{number}")
        runs += _grid_runs({**defaults, **grid}, number, base)
        if len(runs) > MAX_RUNS:
            raise SdabError(f"campaign: more than {MAX_RUNS} runs")
    _no_collisions(runs)
    audit = {"enabled": True, "episodes": 10, "seed": 0, **data.get("audit", {})}
    report = {"enabled": True, "episodes": 10, **data.get("report", {})}
    for what, section in (("audit", audit), ("report", report)):
        if not isinstance(section["episodes"], int) or section["episodes"] < 1:
            raise SdabError(f"campaign: [{what}] episodes must be a positive integer")
    return Campaign(str(data.get("campaign", {}).get("name", default_name)), tuple(runs), audit, report)


def _known(table: Any, keys: set[str], where: str) -> None:
    if not isinstance(table, dict):
        raise SdabError(f"campaign: {where} must be a table")
    unknown = set(table) - keys
    if unknown:
        raise SdabError(
            f"campaign: {where}: unknown key(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(keys))}"
        )


def _list(grid: dict, key: str, where: str, default: Any = None) -> list:
    value = grid.get(key, default)
    if value is None:
        raise SdabError(f"campaign: {where}: '{key}' is required")
    values = value if isinstance(value, list) else [value]
    if not values:
        raise SdabError(f"campaign: {where}: '{key}' is empty")
    return values


def compatible(algo: str, rescale: str, options: TrainOptions) -> bool:
    """Whether ``sdab train`` accepts this algorithm with this rescaler (bsac+lin yes, sac+lin no)."""
    if algo in BOUNDED_ALGOS:
        return rescale in SIGMAS or (rescale == "clip" and options.allow_bounded_clip)
    return algo in BASELINE_ALGOS and rescale in ("none", "clip")


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _grid_runs(grid: dict, number: int, base: Path) -> list[RunPlan]:
    from sdab_verify.spec import load

    where = f"[[grid]] #{number}"
    env_id = grid.get("env")
    if not isinstance(env_id, str):
        raise SdabError(f"campaign: {where}: 'env' (a gymnasium id) is required")
    seeds = grid.get("seeds", [0])
    if _is_int(seeds) and seeds > MAX_RUNS:  # before range() builds it
        raise SdabError(f"campaign: {where}: more than {MAX_RUNS} runs (seeds = {seeds})")
    if _is_int(seeds) and seeds >= 1:
        seeds = list(range(seeds))
    if not isinstance(seeds, list) or not seeds or not all(is_seed(s) for s in seeds):
        raise SdabError(f"campaign: {where}: 'seeds' must be a count or a list of seeds (integers in [0, 2**32 - 1])")
    steps = grid.get("steps")
    if not isinstance(steps, int) or steps <= 0:
        raise SdabError(f"campaign: {where}: 'steps' must be a positive integer")
    algos, rescales = _list(grid, "algos", where), _list(grid, "rescales", where)
    for algo in algos:
        if algo not in BOUNDED_ALGOS + BASELINE_ALGOS:
            raise SdabError(f"campaign: {where}: unknown algorithm {algo!r}")
    for rescale in rescales:
        if rescale not in RESCALERS:
            raise SdabError(f"campaign: {where}: unknown rescaler {rescale!r}; choose from {', '.join(RESCALERS)}")
    options = _options(grid.get("options", {}), where)
    pairs = [(a, r) for a, r in itertools.product(algos, rescales) if compatible(a, r, options)]
    if not pairs:
        raise SdabError(
            f"campaign: {where}: no algorithm takes one of these rescalers "
            "(bsac/btd3: lin, pwl, hyp; sac/td3: none, clip)"
        )
    profiles = _list(grid, "profiles", where, grid.get("profile", "paper"))
    spec_names = _list(grid, "specs", where)
    if len(profiles) * len(seeds) * len(spec_names) * len(pairs) > MAX_RUNS:  # before anything is built
        raise SdabError(f"campaign: {where}: more than {MAX_RUNS} runs")
    specs = [_spec(s, base, where, load) for s in spec_names]
    common = _common(grid, base, where)
    runs = []
    for profile, seed, (spec, spec_obj), (algo, rescale) in itertools.product(profiles, seeds, specs, pairs):
        if spec_obj.env_id != env_id:
            raise SdabError(f"campaign: {where}: spec {spec_obj.name!r} is for {spec_obj.env_id}, not {env_id}")
        variant = grid.get("variant")
        if len(profiles) > 1:  # one folder per profile, so the runs do not collide
            variant = f"{variant}-{profile}" if variant else profile
        runs.append(
            RunPlan(
                env_id,
                spec,
                spec_obj.name,
                spec_obj.content_hash,
                algo,
                rescale,
                seed,
                steps,
                profile=profile,
                anchor_fallback=grid.get("anchor_fallback") if rescale in ("pwl", "hyp") else None,
                options=options,
                variant=variant,
                **common,
            )
        )
    return runs


def _spec(spec: object, base: Path, where: str, load: Callable[[str], Spec]) -> tuple[str, Spec]:
    """(the spec's reference, relative paths made absolute; the spec loaded once) from a TOML value."""
    if not isinstance(spec, str):
        raise SdabError(f"campaign: {where}: specs must be names or paths")
    file, sep, attr = spec.partition(":")
    if file.endswith(".py") and not Path(file).is_absolute():
        spec = str((base / file).resolve()) + sep + attr
    return spec, load(spec)


def _options(table: Any, where: str) -> TrainOptions:
    if not isinstance(table, dict):
        raise SdabError(f"campaign: {where}: 'options' must be a table")
    known = {f.name for f in dataclasses.fields(TrainOptions)}
    _known(table, known, f"{where} options")
    return TrainOptions(**table)


def _common(grid: dict, base: Path, where: str) -> dict[str, Any]:
    overrides = grid.get("set", {})
    if not isinstance(overrides, dict):
        raise SdabError(f"campaign: {where}: 'set' must be a table of hyperparameters")
    hyperparams = grid.get("hyperparams")
    if hyperparams is not None:
        hyperparams = str((base / hyperparams).resolve())
    variant = grid.get("variant")
    if variant is not None and (
        not isinstance(variant, str) or not variant.replace("-", "").replace("_", "").isalnum()
    ):
        raise SdabError(f"campaign: {where}: 'variant' must be a simple name (letters, digits, - and _)")
    numbers = {}
    for key, default in (("eval_every", 0), ("eval_episodes", 5), ("checkpoint_every", 0)):
        value = grid.get(key, default)
        if not isinstance(value, int) or value < (1 if key == "eval_episodes" else 0):
            raise SdabError(
                f"campaign: {where}: '{key}' must be a {'positive' if key == 'eval_episodes' else 'non-negative'} integer"
            )
        numbers[key] = value
    return dict(hyperparams=hyperparams, overrides=tuple(sorted(overrides.items())), **numbers)


def _no_collisions(runs: list[RunPlan]) -> None:
    seen: dict[str, int] = {}
    for run in runs:
        if run.key in seen:
            raise SdabError(f"campaign: two runs write {run.key}: give the grids different 'variant' names")
        seen[run.key] = 1
