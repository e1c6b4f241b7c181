"""Review: a certify config whose sections have the wrong TOML type is one line, exit 2 (``audit =
5``, ``check = 5``, ``budget = 5``, ``[audit] agents = 5`` / ``glob = 5`` were tracebacks, exit 1), and
``[audit] optional``, which nothing reads, cannot ask for mandatory audits that then silently pass."""

from __future__ import annotations

import pytest

from sdab_verify.certify.config import load_config
from sdab_verify.errors import SdabError


@pytest.mark.parametrize(
    "text, message",
    [
        ("audit = 5", "audit must be a table"),
        ("check = 5", "check must be an array of tables"),
        ("fuzz = 5", "fuzz must be an array of tables"),
        ("budget = 5", "budget must be a table"),
        ("[audit]\nagents = 5", "audit.agents must be an array of tables"),
        ("[audit]\nglob = 5", "audit.glob must be a string"),
        ("[audit]\noptional = false", "audit.optional"),
        ('[audit]\noptional = "no"', "audit.optional"),
    ],
)
def test_a_section_of_the_wrong_type_is_one_line(tmp_path, text, message):
    path = tmp_path / "c.toml"
    path.write_text(text + "\n")
    with pytest.raises(SdabError, match=message) as err:
        load_config(path)
    assert err.value.exit_code == 2 and "\n" not in str(err.value)


def test_the_documented_audit_section_still_loads(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text('[audit]\nglob = "{agents}/*/*/*.zip"\nagents = [{agent = "a.zip"}]\nepisodes = 2\nseed = 0\n')
    assert load_config(path).audit["episodes"] == 2
    path.write_text("[audit]\noptional = true\n")  # the built-in default, said out loud
    assert load_config(path).audit["optional"] is True
