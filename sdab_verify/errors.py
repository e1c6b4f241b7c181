"""One exception type for every user-facing failure.

The CLI turns an :class:`SdabError` into a single ``sdab: error: ...`` line and its
``exit_code``; nothing a user can cause (a malformed spec, a corrupt agent file, NaN input)
should surface as a traceback.
"""

from __future__ import annotations


class SdabError(Exception):
    """A failure caused by user input, reported as one line.

    :param message: what went wrong and, where possible, what to do about it.
    :param exit_code: the process exit code the CLI uses (2 = bad input by convention).
    """

    def __init__(self, message: str, exit_code: int = 2) -> None:
        super().__init__(message)
        self.exit_code = exit_code


class SpecError(SdabError):
    """A bound spec is malformed (file, field and reason are in the message)."""


class AgentFileError(SdabError):
    """An agent file is corrupt, truncated, unsupported or refused as unsafe."""


class SpaceMismatchError(AgentFileError):
    """A sound agent file trained on other observation/action spaces than the environment's."""
