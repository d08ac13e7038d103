"""NULLIMPACT_CC / --cc may carry arguments: split into words as a shell would, never run by one."""

from __future__ import annotations

import pytest

from nullimpact.build.key import compiler_command, compiler_identity
from nullimpact.errors import BuildError


@pytest.mark.parametrize(("value", "words"), [
    ("gcc", ["gcc"]),
    ("ccache gcc -O0", ["ccache", "gcc", "-O0"]),
    ("'/opt/my cc/bin/gcc' -march=x86-64", ["/opt/my cc/bin/gcc", "-march=x86-64"]),
    ("gcc; rm -rf /", ["gcc;", "rm", "-rf", "/"]),  # words, not a shell: the ';' is an argument
])
def test_the_compiler_is_split_into_words(value, words):
    assert compiler_command(value) == words


@pytest.mark.parametrize(("value", "reason"), [("gcc '-O0", "cannot be split"), ("   ", "is empty")])
def test_a_value_that_names_no_command_is_one_clear_error(value, reason):
    with pytest.raises(BuildError, match=reason) as info:
        compiler_command(value)
    assert "\n" not in str(info.value) and "NULLIMPACT_CC" in str(info.value)


def test_a_missing_program_is_named_with_the_value_it_came_from():
    with pytest.raises(BuildError, match=r"'no-such-cc-xyz' not found \(from 'no-such-cc-xyz -O0'; command"):
        compiler_identity("no-such-cc-xyz -O0")
