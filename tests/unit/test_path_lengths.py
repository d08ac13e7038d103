"""Cache roots and output directories too long for the files nullimpact writes under them are
refused in one line naming the option or variable and the limit, before ENAMETOOLONG can surface."""

from __future__ import annotations

from pathlib import Path

import pytest

from nullimpact.build.cache import cache_roots, writable_root
from nullimpact.errors import BuildError, NullimpactError
from nullimpact.paths import NAME_MAX, PATH_MAX, ROOM_BELOW
from nullimpact.reports.outputs import prepare_out_dir


def _one_line(exc: BaseException) -> str:
    text = str(exc)
    assert "\n" not in text
    return text


def test_env_cache_root_over_path_max(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    deep = str(tmp_path / "/".join(["d" * 200] * 25))  # every component fits, the whole does not
    monkeypatch.setenv("NULLIMPACT_CACHE", deep)
    with pytest.raises(BuildError) as info:
        cache_roots()
    text = _one_line(info.value)
    assert text.startswith("cannot use the build cache NULLIMPACT_CACHE = ")
    assert f"more than the {PATH_MAX - ROOM_BELOW:,} allowed" in text and f"{PATH_MAX:,}" in text


def test_root_option_component_over_name_max(tmp_path: Path) -> None:
    with pytest.raises(BuildError, match=rf"^cannot use the build cache --root = .*: a path component has 300 bytes, "
                                         rf"more than the {NAME_MAX} a file name may have"):
        cache_roots(tmp_path / ("r" * 300))


def test_fallback_root_too_long_is_skipped(tmp_path: Path) -> None:
    from nullimpact.build.cache import CacheRoot

    roots = [CacheRoot(tmp_path / ("g" * 256), "generated/", False, "make generated/ writable"),
             CacheRoot(tmp_path / "user", "user cache", False, "fix")]
    assert writable_root(roots) == tmp_path / "user"


def test_out_dir_component_too_long(tmp_path: Path) -> None:
    with pytest.raises(NullimpactError) as info:
        prepare_out_dir(tmp_path / "ok" / ("o" * 256), {"summary.json"}, force=False)
    text = _one_line(info.value)
    assert text.startswith("output directory (--out) ") and "256 bytes" in text and f"the {NAME_MAX}" in text
    assert not (tmp_path / "ok").exists()  # refused before anything was created
