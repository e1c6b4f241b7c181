"""Load Stable-Baselines3 agent files without running any code they contain (owns: agent files).

An agent file is untrusted input. SB3's ``load`` cloudpickles the zip's ``data`` entries back into
objects, and unpickling runs code. Here no general unpickler ever sees the file:

* ``data`` is read as plain JSON (:mod:`~sdab_verify.loading.archive`), with the *readable*
  fields SB3 stores beside its ``":serialized:"`` blobs (the spaces'
  ``low``/``high``/``shape``/``dtype``, ``policy_kwargs``), each validated
  (:mod:`~sdab_verify.loading.spaces`). The blobs SB3 builds the policy from are read too and
  must agree with them: a pickled Box (its exact bounds are used) and ``policy_kwargs`` (the
  policy is built from them) through restricted unpicklers that only build inert data,
  ``policy_class`` *statically* (``pickletools.genops`` parses opcodes, it
  executes nothing): it must be a bare class reference, resolved through an allowlist
  (:mod:`~sdab_verify.loading.policy`).
* ``policy.pth`` is read with ``torch.load(weights_only=True)``; every tensor must be a plain,
  dense, contiguous, real floating-point CPU tensor, and finite; it is loaded into the rebuilt
  policy with ``strict=True``. Nothing else in the zip may change the policy SB3's ``load``
  deploys: ``pytorch_variables.pth`` (which SB3 writes into the model by name after the weights)
  may hold only the entropy coefficient, and no other ``.pth`` member than the optimizer states.
* Resources are bounded before they are used (:class:`ZipLimits`): decompressed member sizes and
  expansion ratios, tensor counts and sizes, space sizes, and the network's parameter count,
  computed from ``net_arch``/``n_critics``/the spaces before any module is built.
* The spaces come from the environment the caller gives, checked against the readable fields, so
  files saved with the old ``gym`` package load without ``gym`` installed; without an environment
  they are rebuilt from the readable fields. Early SB3 (0.x) files load as SB3's own ``load``
  reads them (``device`` in ``policy_kwargs`` dropped, gSDE, no version member); sb3-contrib TQC
  agents load as their actor and ARS agents as a rebuilt ARS policy
  (:mod:`~sdab_verify.loading.ars`), without sb3-contrib.
* rl-zoo3's files next to the zip (:mod:`~sdab_verify.loading.zoo`): normalization statistics are
  applied, and a ``config.yml`` declaring what the policy's observations went through (frame
  stacking, wrappers, normalization without statistics) is refused, never ignored.
* Any corrupt, truncated or crafted file ends in one :class:`AgentFileError` line (exit code 2).

Normalization statistics (rl-zoo's ``vecnormalize.pkl``) go through :class:`RestrictedUnpickler`
(:mod:`~sdab_verify.loading.vecnormalize`). What is guaranteed, and the limits: docs/security.md.
"""

from __future__ import annotations

from sdab_verify.loading.agent import LoadedAgent, load_agent, read_agent_metadata
from sdab_verify.loading.archive import DEFAULT_LIMITS, MiB, ZipLimits, inline_code, printable, read_agent_zip
from sdab_verify.loading.policy import (
    ACTIVATIONS,
    CONTRIB_POLICY_CLASSES,
    SB3_POLICY_CLASSES,
    SDAB_POLICY_MODULE,
    TRAINING_ONLY_KWARGS,
    parameter_count,
    pickled_global,
)
from sdab_verify.loading.vecnormalize import (
    NormalizationStats,
    RestrictedUnpickler,
    load_vecnormalize,
    restricted_loads,
)

__all__ = [
    "ACTIVATIONS",
    "CONTRIB_POLICY_CLASSES",
    "DEFAULT_LIMITS",
    "LoadedAgent",
    "MiB",
    "NormalizationStats",
    "RestrictedUnpickler",
    "SB3_POLICY_CLASSES",
    "SDAB_POLICY_MODULE",
    "TRAINING_ONLY_KWARGS",
    "ZipLimits",
    "load_agent",
    "load_vecnormalize",
    "parameter_count",
    "pickled_global",
    "inline_code",
    "printable",
    "read_agent_metadata",
    "read_agent_zip",
    "restricted_loads",
]
