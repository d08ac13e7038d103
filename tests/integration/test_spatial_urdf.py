"""Reading URDFs into a chain: what is accepted, what is refused (one line naming the culprit),
the built-in robots, the `[robot]` table, and the measured KD-JSD split."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from _common import builtin_chain
from nullimpact.description.builtin import BUILTIN_ROBOTS, builtin_urdf, chain_from_mapping
from nullimpact.description.urdf_chain import build_chain
from nullimpact.errors import ConfigError
from nullimpact.symbolic.models.task_split import score_splits

INERTIAL = '<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>'


def _joint(name, parent, child, kind="revolute", axis="0 0 1", xyz="0 0 0.2", limit=True):
    lim = '<limit lower="-2" upper="2" effort="10" velocity="1"/>' if limit else ""
    ax = f'<axis xyz="{axis}"/>' if kind != "fixed" else ""
    return (
        f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{xyz}" rpy="0 0 0"/>{ax}{lim}</joint>'
    )


def _arm(joints=None, links=None, extra="") -> str:
    """A 5-joint arm base -> l1 ... l5 -> tip (fixed); override joints/links by name."""
    axes = ["0 0 1", "0 1 0", "0 0 1", "0 1 0", "1 0 0"]
    js = {f"j{i}": _joint(f"j{i}", "base" if i == 1 else f"l{i - 1}", f"l{i}", axis=axes[i - 1]) for i in range(1, 6)}
    js["tip_joint"] = _joint("tip_joint", "l5", "tip", kind="fixed")
    ls = {"base": '<link name="base"/>', "tip": '<link name="tip"/>'}
    ls.update({f"l{i}": f'<link name="l{i}">{INERTIAL}</link>' for i in range(1, 6)})
    js.update(joints or {})
    ls.update(links or {})
    return f'<?xml version="1.0"?><robot name="t">{"".join(ls.values())}{"".join(js.values())}{extra}</robot>'


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "arm.urdf"
    path.write_text(text)
    return path


def _bad_inertia(ixx, iyy, izz):
    inertia = f'<inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/>'
    return f'<link name="l3"><inertial><mass value="1"/>{inertia}</inertial></link>'


REFUSALS: dict[str, tuple[dict[str, Any], dict[str, Any], list[str]]] = {
    "closed loop": (
        dict(extra=_joint("loop", "l1", "l3")),
        {},
        ["l3", "two parent joints", "closed loop"],
    ),
    "tool not below base": (dict(), {"base_link": "l3", "tool_link": "l2"}, ["'l2'", "not below base link 'l3'"]),
    "unknown tool link": (dict(), {"tool_link": "gripper"}, ["unknown tool link 'gripper'"]),
    "unknown base link": (dict(), {"base_link": "floor"}, ["unknown base link 'floor'"]),
    "missing inertial": (dict(links={"l4": '<link name="l4"/>'}), {}, ["'l4'", "j4", "no <inertial>"]),
    "non-PD inertia": (dict(links={"l3": _bad_inertia(0.01, -0.02, 0.01)}), {}, ["'l3'", "not positive semi-definite"]),
    "triangle inequality": (dict(links={"l3": _bad_inertia(0.01, 0.01, 0.05)}), {}, ["'l3'", "triangle inequality"]),
    "zero mass": (
        dict(links={"l2": '<link name="l2"><inertial><mass value="0"/>'
                          '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>'}),
        {},
        ["'l2'", "'j2'", "a moving body needs mass"],
    ),
    "prismatic on the chain": (
        dict(joints={"j3": _joint("j3", "l2", "l3", kind="prismatic")}),
        {},
        ["'j3' (prismatic)", "on the chain", "locked_joints"],
    ),
    "floating on the chain": (
        dict(joints={"j2": _joint("j2", "l1", "l2", kind="floating", limit=False)}),
        {},
        ["'j2' (floating)", "on the chain"],
    ),
    "planar on the chain": (
        dict(joints={"j2": _joint("j2", "l1", "l2", kind="planar", limit=False)}),
        {},
        ["'j2' (planar)", "on the chain"],
    ),
    "floating off the chain": (
        dict(links={"cam": f'<link name="cam">{INERTIAL}</link>'}, extra=_joint("cam_joint", "l2", "cam", kind="floating", limit=False)),
        {},
        ["'cam_joint' (floating)", "cannot be locked"],
    ),
    "too few moving joints": (dict(), {"locked_joints": {"j4": 0.0, "j5": 0.0}}, ["3 moving joints", "at least 4"]),
    "unknown locked joint": (dict(), {"locked_joints": {"j9": 0.0}}, ["locked_joints.j9", "no joint"]),
    "locked value outside limits": (dict(), {"locked_joints": {"j5": 3.0}}, ["locked_joints.j5 = 3.0", "outside its limits"]),
    "revolute without limits": (dict(joints={"j2": _joint("j2", "l1", "l2", limit=False)}), {}, ["'j2'", "no <limit"]),
    "undefined link": (dict(extra=_joint("ghost", "l5", "nowhere", kind="fixed")), {}, ["'ghost'", "'nowhere' is not defined"]),
    "task_joints repeated": (dict(), {"task_joints": [1, 1, 2]}, ["task_joints", "3 distinct joints between 1 and 5"]),
    "task_joints unknown name": (dict(), {"task_joints": ["j1", "j2", "elbow"]}, ["task_joints", "moving joints of the chain"]),
}


@pytest.mark.parametrize("case", REFUSALS, ids=list(REFUSALS))
def test_bad_urdf_is_refused_in_one_line(tmp_path, case):
    urdf_parts, table, fragments = REFUSALS[case]
    path = _write(tmp_path, _arm(**urdf_parts))
    with pytest.raises(ConfigError) as info:
        chain_from_mapping({"urdf": str(path), "tool_link": "tip", **table}, source="s.toml")
    message = str(info.value)
    assert "\n" not in message and message.startswith("s.toml")
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"


def test_malformed_and_missing_files_are_refused(tmp_path):
    path = _write(tmp_path, "<robot name='x'><link name='a'></robot>")
    with pytest.raises(ConfigError, match="arm.urdf is not a readable URDF"):
        build_chain(path)
    with pytest.raises(ConfigError, match="no such file"):
        build_chain(tmp_path / "absent.urdf")
    with pytest.raises(ConfigError, match="tool_link is required"):
        build_chain(_write(tmp_path, _arm(extra='<link name="x"/>' + _joint("xj", "l2", "x", kind="fixed"))))


def test_fixed_joints_merge_and_branches_are_carried(tmp_path):
    """A fixed child's mass and a locked branch's mass end up in the body they hang from."""
    extra = f'<link name="plate">{INERTIAL}</link>' + _joint("plate_joint", "l3", "plate", kind="fixed", xyz="0.1 0 0")
    extra += f'<link name="finger">{INERTIAL}</link>' + _joint("finger_joint", "l5", "finger", kind="prismatic", xyz="0 0.1 0")
    chain = build_chain(_write(tmp_path, _arm(extra=extra)), tool_link="tip")
    masses = [j.body.mass for j in chain.joints]
    assert masses == [1.0, 1.0, 2.0, 1.0, 2.0]
    # composite COM of l3 (at its origin) and the plate (0.1 m along x): x = 0.05
    np.testing.assert_allclose(chain.joints[2].body.com, (0.05, 0, 0), atol=1e-15)
    assert chain.tool_point == (0.0, 0.0, 0.2)


@pytest.mark.parametrize("name", BUILTIN_ROBOTS)
def test_builtin_robots_resolve_by_name(name):
    chain = builtin_chain(name)
    assert chain.n == 7 and chain.task_joints == BUILTIN_ROBOTS[name].task_joints
    assert Path(chain.urdf) == builtin_urdf(name) and builtin_urdf(name).is_file()
    assert all(np.isfinite(chain.lower)) and all(j.effort > 0 for j in chain.joints)


def test_panda_carries_the_hand_and_fingers():
    """Link 7's body is link 7 + hand + two fingers (0.735522 + 0.73 + 2·0.015 kg, Gaz et al. / Franka)."""
    chain = builtin_chain("panda")
    assert chain.joints[-1].body.mass == pytest.approx(0.735522 + 0.73 + 0.03, rel=1e-12)
    assert chain.tool_point == pytest.approx((0.0, 0.0, 0.107 + 0.1034), abs=1e-15)


def test_table_overrides_and_relative_paths(tmp_path):
    path = _write(tmp_path, _arm())
    chain = chain_from_mapping(
        {"urdf": "arm.urdf", "tool_link": "tip", "task_joints": ["j2", "j3", "j5"], "gravity": [0, 0, 0]},
        base_dir=tmp_path,
    )
    assert chain.task_joints == (1, 2, 4) and chain.gravity == (0.0, 0.0, 0.0)
    assert chain_from_mapping({"urdf": str(path), "task_joints": [1, 2, 4]}).task_joints == (0, 1, 3)
    with pytest.raises(ConfigError, match="unknown key 'robot.tool_ofset'"):
        chain_from_mapping({"urdf": str(path), "tool_ofset": [0, 0, 0]})


@pytest.mark.parametrize("name", BUILTIN_ROBOTS)
def test_builtin_split_is_the_measured_best(name):
    """The stored default split is what the measurement picks (seed 0), and another seed picks
    it too (the ranking is not a sampling accident at 20000 samples)."""
    chain = builtin_chain(name)
    scores = score_splits(chain)
    assert scores[0].task_joints == chain.task_joints
    # joints 1-3 (spherical shoulder) are singular at every q: rank 2
    assert next(s for s in scores if s.task_joints == (0, 1, 2)).median_inverse_cond < 1e-12
    assert score_splits(chain, seed=1)[0].task_joints == chain.task_joints
    print(name, [(s.label(), round(s.median_inverse_cond, 3)) for s in scores[:3]])


def test_codegen_command_refuses_a_bad_urdf_in_one_line(tmp_path, capsys):
    """`nullimpact codegen --robot X.urdf` takes the URDF route; a refusal is exit 2, one line."""
    from nullimpact.commands.cli import main

    path = _write(tmp_path, _arm(links={"l4": '<link name="l4"/>'}))
    assert main(["codegen", "--robot", str(path), "--root", str(tmp_path / "cache")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("nullimpact codegen: error: ") and "'l4'" in err
    assert not (tmp_path / "cache").exists()  # refused before any build work


@pytest.mark.parametrize("name", BUILTIN_ROBOTS)
def test_chain_round_trips_through_its_manifest_form(name):
    """to_dict is strict JSON and from_dict restores the same chain (what a manifest stores)."""
    import json

    from nullimpact.description.urdf_chain import SpatialChain

    chain = builtin_chain(name)
    text = json.dumps(chain.to_dict(), allow_nan=False)
    back = SpatialChain.from_dict(json.loads(text))
    assert back.to_dict() == chain.to_dict() and back.digest() == chain.digest()


def test_continuous_joint_limits_survive_strict_json(tmp_path):
    import json

    from nullimpact.description.urdf_chain import SpatialChain

    text = _arm(joints={"j5": _joint("j5", "l4", "l5", kind="continuous", axis="1 0 0", limit=False)})
    chain = build_chain(_write(tmp_path, text), tool_link="tip")
    back = SpatialChain.from_dict(json.loads(json.dumps(chain.to_dict(), allow_nan=False)))
    assert back.joints[4].lower == -np.inf and back.joints[4].continuous
