"""A URDF with more links or joints than any robot has is refused in one line before it is parsed as a
tree (MuJoCo would fail on its depth instead, and the reader would spend seconds on it)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from nullimpact.description.chain_store import MAX_URDF_ELEMENTS, check_urdf_size
from nullimpact.description.robot import load_robot
from nullimpact.errors import ConfigError

INERTIAL = '<inertial><mass value="0.1"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="1e-3" iyz="0" izz="1e-3"/></inertial>'


def chain_urdf(n: int) -> str:
    """A chain of `n` fixed joints (n + 1 links), one above another."""
    links = [f'<link name="l{i}">{INERTIAL}</link>' for i in range(n + 1)]
    joints = [f'<joint name="j{i}" type="fixed"><parent link="l{i}"/><child link="l{i + 1}"/>'
              f'<origin xyz="0 0 0.001"/></joint>' for i in range(n)]
    return "\n".join(['<robot name="long">', *links, *joints, "</robot>"])


def test_two_thousand_fixed_links_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "long.urdf"
    path.write_text(chain_urdf(2000), encoding="utf-8")
    start = time.monotonic()
    with pytest.raises(ConfigError) as info:
        load_robot(str(path))
    assert time.monotonic() - start < 10
    text = str(info.value)
    assert "\n" not in text and str(path) in text and f"more than {MAX_URDF_ELEMENTS:,} <link> elements" in text


def test_the_bound_itself_is_accepted(tmp_path: Path) -> None:
    check_urdf_size(chain_urdf(MAX_URDF_ELEMENTS - 1).encode(), "ok.urdf")  # 1,000 links, 999 joints
    with pytest.raises(ConfigError, match="<link> elements"):
        check_urdf_size(chain_urdf(MAX_URDF_ELEMENTS).encode(), "long.urdf")
    check_urdf_size(b"<robot", "broken.urdf")  # not XML: left to the reader's own message
