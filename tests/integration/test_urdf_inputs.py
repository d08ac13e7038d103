"""What the URDF reader accepts (what URDF and Pinocchio accept) and refuses (what breaks physics),
each refusal one ConfigError line naming the file, the joint/link/attribute and the value; the
chain store's entries checked like any input; the MuJoCo model of a chain; and a property test:
random mutations of a good URDF give a chain or one ConfigError line, nothing else, quickly."""

from __future__ import annotations

import json
import os
import re
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_spatial_urdf import INERTIAL, _arm, _joint, _write

from nullimpact.description import chain_store
from nullimpact.description.builtin import chain_from_mapping
from nullimpact.description.planar import MAX_LINKS
from nullimpact.description.robot import load_robot
from nullimpact.description.urdf_chain import MAX_URDF_BYTES, MIN_VELOCITY, SpatialChain, build_chain
from nullimpact.errors import ConfigError

MASSLESS = '<inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>'


def _limit_joint(name, parent, child, limit, kind="revolute", axis="0 0 1"):
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 0.2" rpy="0 0 0"/><axis xyz="{axis}"/>{limit}</joint>')


def _refused(path: Path, *fragments: str, **table) -> str:
    with pytest.raises(ConfigError) as info:
        chain_from_mapping({"urdf": str(path), "tool_link": "tip", "task_joints": [1, 2, 3], **table}, source="s.toml")
    message = str(info.value)
    assert "\n" not in message and message.startswith("s.toml"), message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    return message


def _accepted(path: Path, **table) -> SpatialChain:
    return chain_from_mapping({"urdf": str(path), "tool_link": "tip", "task_joints": [1, 2, 3], **table}, source="s.toml")


# ---------------------------------------------------------------- over-strict refusals removed


def test_fixed_joint_axis_is_ignored_on_the_chain_and_on_dropped_branches(tmp_path):
    """A zero or NaN <axis> on a fixed joint: URDF (and urdfdom) never read it."""
    fixed = '<joint name="tip_joint" type="fixed"><parent link="l5"/><child link="tip"/><origin xyz="0 0 0.2"/>' \
            '<axis xyz="0 0 0"/></joint>'
    branch = ('<link name="cam"/><joint name="cam_joint" type="fixed"><parent link="l2"/><child link="cam"/>'
              '<axis xyz="0 0 0"/></joint><link name="world"/><joint name="mount" type="fixed"><parent link="world"/>'
              '<child link="base"/><axis xyz="nan 0 0"/></joint>')  # mount: above base_link, dropped
    chain = _accepted(_write(tmp_path, _arm(joints={"tip_joint": fixed}, extra=branch)), base_link="base")
    assert chain.n == 5 and chain.tool_point == (0.0, 0.0, 0.2)


def test_massless_frame_links_and_point_masses_merge_into_valid_bodies(tmp_path):
    """UR5's ee_link (mass 0), a link without <inertial>, a point mass without inertia: all fine once
    merged into a body that has mass and a valid inertia."""
    extra = (f'<link name="frame">{MASSLESS}</link>' + _joint("frame_joint", "l3", "frame", kind="fixed")
             + '<link name="point"><inertial><origin xyz="0.1 0 0"/><mass value="0.5"/>'
               '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>'
             + _joint("point_joint", "l4", "point", kind="fixed"))
    chain = _accepted(_write(tmp_path, _arm(links={"tip": f'<link name="tip">{MASSLESS}</link>'}, extra=extra)))
    assert [j.body.mass for j in chain.joints] == [1.0, 1.0, 1.0, 1.5, 1.0]


def test_real_arms_from_example_robot_data_are_read():
    """UR5 (massless ee_link), TIAGo (a zero axis on a fixed joint), xArm (transmissions) as Pinocchio reads them."""
    pin = pytest.importorskip("pinocchio")
    share = Path(pin.__file__).parents[4] / "share" / "example-robot-data" / "robots"
    if not share.is_dir():
        pytest.skip("example-robot-data is not installed")
    for rel, base, tool, n in (("ur_description/urdf/ur5_robot.urdf", "base_link", "ee_link", 6),
                               ("tiago_description/robots/tiago.urdf", "torso_lift_link", "arm_7_link", 7),
                               ("xarm_description/urdf/xarm7.urdf", None, None, 7)):
        chain = build_chain(share / rel, tool_link=tool, base_link=base)
        assert chain.n == n, rel
        if base is None:  # the whole arm: compare the total moving mass with Pinocchio's reading
            model = pin.buildModelFromUrdf(str(share / rel))
            assert sum(j.body.mass for j in chain.joints) == pytest.approx(sum(i.mass for i in model.inertias[1:]), rel=1e-9)


def test_extension_blocks_are_ignored(tmp_path):
    """<transmission>/<ros2_control> hold <joint> elements of their own (with nonsense in them), <gazebo> anything."""
    extra = ('<transmission name="t1"><type>x</type><joint name="j2"><hardwareInterface>E</hardwareInterface></joint>'
             '<actuator name="m"><mechanicalReduction>abc</mechanicalReduction></actuator></transmission>'
             '<ros2_control name="rc" type="system"><joint name="ghost"><command_interface name="position"/></joint></ros2_control>'
             '<gazebo reference="l1"><material>Gazebo/Grey</material><origin xyz="nan nan"/></gazebo>')
    assert _accepted(_write(tmp_path, _arm(extra=extra))).n == 5


def test_a_link_triangle_violation_is_fine_when_the_merged_body_is_valid(tmp_path):
    """Validity is checked on the merged body: a thin-rod part (moments 0, 1, 1 would be a lamina
    violating nothing; 0, 0, 1 violates) merged with a large sphere gives a valid body."""
    rod = '<link name="rod"><inertial><mass value="0.01"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="1e-6"/></inertial></link>'
    _accepted(_write(tmp_path, _arm(extra=rod + _joint("rod_joint", "l2", "rod", kind="fixed"))))


def test_invalid_merged_bodies_and_loops_are_still_refused(tmp_path):
    neg = '<link name="l4">' + INERTIAL.replace('value="1"', 'value="-2"') + "</link>"
    _refused(_write(tmp_path, _arm(links={"l4": neg})), "'l4'", "'j4'", "mass = -2.0")
    tri = '<link name="l2"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.01"/></inertial></link>'
    _refused(_write(tmp_path, _arm(links={"l2": tri})), "'l2'", "triangle inequality")
    _refused(_write(tmp_path, _arm(extra=_joint("loop", "l4", "l2", kind="fixed"))), "'l2'", "closed loop")


# ---------------------------------------------------------------- refusals added


@pytest.mark.parametrize("limit, fragments", [
    ('<limit lower="-inf" upper="2" effort="10" velocity="1"/>', ["'j3'", "<limit lower> = -inf", "continuous"]),
    ('<limit lower="1" upper="-1" effort="10" velocity="1"/>', ["'j3'", "lower 1.0 > upper -1.0"]),
    ('<limit lower="-1" upper="1" effort="-5" velocity="1"/>', ["'j3'", "<limit effort> = -5.0", "at least"]),
    ('<limit lower="-1" upper="1" effort="10" velocity="nan"/>', ["'j3'", "<limit velocity> = nan", "finite"]),
    ('<limit lower="-1" upper="1" effort="10" velocity="1e-12"/>', ["'j3'", f"at least {MIN_VELOCITY:g} rad/s"]),
    ('<limit lower="-1" upper="1" effort="0" velocity="1"/>', ["'j3'", "<limit effort> = 0.0"]),
], ids=["lower -inf", "inverted", "negative effort", "NaN velocity", "tiny velocity", "zero effort"])
def test_bad_limits_on_the_chain_are_refused(tmp_path, limit, fragments):
    _refused(_write(tmp_path, _arm(joints={"j3": _limit_joint("j3", "l2", "l3", limit)})), *fragments)


def test_limits_off_the_chain_do_not_matter_except_the_lock_range(tmp_path):
    """A locked branch joint's effort/velocity are not used; its bounds clip the lock value."""
    finger = f'<link name="finger">{INERTIAL}</link>'
    ok = _limit_joint("fj", "l5", "finger", '<limit lower="0" upper="0" effort="-1" velocity="0"/>', kind="prismatic")
    assert _accepted(_write(tmp_path, _arm(extra=finger + ok))).n == 5
    bad = _limit_joint("fj", "l5", "finger", '<limit lower="0" upper="inf" effort="1" velocity="1"/>', kind="prismatic")
    _refused(_write(tmp_path, _arm(extra=finger + bad)), "'fj'", "<limit upper> = inf")


@pytest.mark.parametrize("where, fragments", [
    ("joint_rpy", ["joint 'j2'", "<origin rpy> = 'inf 0 0'"]),
    ("inertial_xyz", ["link 'l4'", "<origin xyz> = '0 -inf 0'"]),
    ("mass", ["link 'l1'", "<mass value> = 'NaN'"]),
    ("inertia", ["link 'l5'", "<inertia iyz> = '-inf'"]),
    ("axis_nan", ["joint 'j4'", "<axis xyz> = '0 nan 1'"]),
    ("axis_huge", ["joint 'j4'", "has length 1.41e+300", "unit direction"]),
])
def test_non_finite_numbers_are_refused_by_attribute(tmp_path, where, fragments):
    joints, links = {}, {}
    if where == "joint_rpy":
        joints["j2"] = _joint("j2", "l1", "l2").replace('rpy="0 0 0"', 'rpy="inf 0 0"')
    elif where == "inertial_xyz":
        links["l4"] = '<link name="l4">' + INERTIAL.replace("<mass", '<origin xyz="0 -inf 0"/><mass') + "</link>"
    elif where == "mass":
        links["l1"] = '<link name="l1">' + INERTIAL.replace('value="1"', 'value="NaN"') + "</link>"
    elif where == "inertia":
        links["l5"] = '<link name="l5">' + INERTIAL.replace('iyz="0"', 'iyz="-inf"') + "</link>"
    else:
        axis = "0 nan 1" if where == "axis_nan" else "1e300 1e300 0"
        joints["j4"] = _joint("j4", "l3", "l4", axis=axis)
    _refused(_write(tmp_path, _arm(joints=joints, links=links)), *fragments)


def test_mimic_on_the_chain_is_refused_but_not_on_a_dropped_branch(tmp_path):
    mimic = _joint("j4", "l3", "l4").replace("</joint>", '<mimic joint="j3" multiplier="-1"/></joint>')
    _refused(_write(tmp_path, _arm(joints={"j4": mimic})), "'j4'", "mimics joint 'j3'", "not modelled")
    finger = f'<link name="finger">{INERTIAL}</link>' + _joint("fj", "l5", "finger").replace(
        "</joint>", '<mimic joint="j5"/></joint>')
    assert _accepted(_write(tmp_path, _arm(extra=finger))).n == 5


def test_more_moving_joints_than_the_limit_are_refused_before_any_measurement(tmp_path, monkeypatch):
    n = MAX_LINKS + 3
    links = "".join(f'<link name="l{i}">{INERTIAL}</link>' for i in range(1, n + 1))
    joints = "".join(_joint(f"j{i}", "base" if i == 1 else f"l{i - 1}", f"l{i}", axis="0 1 0" if i % 2 else "0 0 1")
                     for i in range(1, n + 1))
    path = _write(tmp_path, f'<robot name="long"><link name="base"/>{links}{joints}</robot>')
    import nullimpact.symbolic.models.task_split as task_split

    monkeypatch.setattr(task_split, "choose_task_joints", lambda chain: pytest.fail("split measured"))
    with pytest.raises(ConfigError, match=rf"has {n} moving joints: at most {MAX_LINKS}") as info:
        chain_from_mapping({"urdf": str(path)}, source="s.toml")
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("kind", ["fifo", "device", "directory"])
def test_a_path_that_is_not_a_regular_file_is_refused_unread(tmp_path, monkeypatch, kind):
    """A FIFO with no writer would block any reader forever; the load must return at once."""
    monkeypatch.setenv("NULLIMPACT_CACHE", str(tmp_path / "cache"))
    if kind == "fifo":
        path = tmp_path / "arm.urdf"
        os.mkfifo(path)
    elif kind == "device":
        path = Path("/dev/null")  # /dev/zero is the example; /dev/null is another device
    else:
        path = tmp_path / "dir.urdf"
        path.mkdir()
    expected = {"fifo": "a FIFO", "device": "a device", "directory": "a directory"}[kind]
    old = signal.signal(signal.SIGALRM, lambda *a: pytest.fail("blocked on the file"))
    signal.alarm(5)
    try:
        with pytest.raises(ConfigError, match=f"{path.name} is {expected}, not a file") as info:
            load_robot(str(path) if kind != "device" else {"urdf": str(path)})
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    assert "\n" not in str(info.value)


def test_a_huge_file_is_refused_before_parsing(tmp_path):
    path = tmp_path / "arm.urdf"
    with path.open("wb") as fh:
        fh.truncate(MAX_URDF_BYTES + 1)  # sparse: no 20 MB written
    start = time.monotonic()
    with pytest.raises(ConfigError, match=rf"has {MAX_URDF_BYTES + 1} bytes: a URDF has at most {MAX_URDF_BYTES}"):
        build_chain(path)
    assert time.monotonic() - start < 1


def test_entities_duplicates_and_bad_names_are_refused(tmp_path):
    lol = '<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY a "aaaaaaaaaa"><!ENTITY b "&a;&a;&a;&a;">]>'
    with pytest.raises(ConfigError, match="declares XML entities"):
        build_chain(_write(tmp_path, lol + _arm().split("?>", 1)[1]), tool_link="tip")
    _refused(_write(tmp_path, _arm(extra='<link name="l3"/>')), "link 'l3' is defined twice")
    _refused(_write(tmp_path, _arm().replace('name="t"', 'name="a */ b"')), "robot name 'a */ b'")


# ---------------------------------------------------------------- the chain store


def _store_entry(tmp_path: Path) -> tuple[Path, dict, SpatialChain]:
    urdf = _write(tmp_path, _arm())
    table = {"urdf": str(urdf), "tool_link": "tip", "task_joints": [1, 2, 4]}
    chain = chain_store.load_chain(table, root=tmp_path / "cache")
    (entry,) = (tmp_path / "cache" / chain_store.STORE_DIR).glob("*.json")
    return entry, table, chain


def _damage(entry: Path, edit, rehash: bool) -> None:
    record = json.loads(entry.read_text())
    edit(record["chain"])
    if rehash:  # a damage that keeps the checksum: only check_chain can catch it
        record["sha256"] = chain_store._chain_digest(record["chain"])
    entry.write_text(json.dumps(record))


@pytest.mark.parametrize("edit", [
    lambda c: c["joints"][2]["body"].update(mass=-1.0),
    lambda c: c.update(joints=[]),
    lambda c: c.update(task_joints=[0, 1, 9]),
    lambda c: c["joints"][0].update(axis=[0.0, 0.0, 0.0]),
    lambda c: c["joints"][1]["body"].update(inertia=[[1, 0, 0], [0, 1, 0], [0, 0, 5]]),
    lambda c: c["joints"][3].update(velocity="nan"),
    lambda c: c.update(joints="abc"),
], ids=["negative mass", "no joints", "task_joints out of range", "zero axis", "triangle", "NaN velocity", "wrong type"])
@pytest.mark.parametrize("rehash", [False, True], ids=["checksum broken", "checksum kept"])
def test_a_damaged_store_entry_is_re_derived_and_never_changes_results(tmp_path, edit, rehash):
    entry, table, chain = _store_entry(tmp_path)
    _damage(entry, edit, rehash)
    again = chain_store.load_chain(table, root=tmp_path / "cache")
    assert again.to_dict() == chain.to_dict()
    assert chain_store._read(entry, None) is not None  # and the entry is repaired


# ---------------------------------------------------------------- the MuJoCo model


def test_mujoco_model_keeps_only_the_robots_joints_and_folds_bad_static_links(tmp_path, caplog):
    mujoco = pytest.importorskip("mujoco")
    from nullimpact.plants.mjcf import chain_spec

    antenna = ('<link name="antenna"><inertial><mass value="1e-6"/><inertia ixx="1e-12" ixy="0" ixz="0" iyy="1e-12" '
               'iyz="0" izz="5e-12"/></inertial></link>' + _joint("antenna_joint", "l2", "antenna", kind="fixed"))
    trans = '<transmission name="t"><joint name="j1"><hardwareInterface>E</hardwareInterface></joint></transmission>'
    chain = build_chain(_write(tmp_path, _arm(extra=antenna + trans)), tool_link="tip")
    with caplog.at_level("INFO"):
        robot = chain_spec(mujoco, chain)
    model = robot.spec.compile()
    assert model.nv == 5 and "antenna" in caplog.text
    assert any(r.levelname == "WARNING" and "antenna" in r.getMessage() for r in caplog.records)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert float(np.sum(model.body_mass)) == pytest.approx(sum(j.body.mass for j in chain.joints), rel=1e-12)


# ---------------------------------------------------------------- property test

GOOD = _arm(extra='<transmission name="t"><joint name="j1"/></transmission>')
NUMBER = re.compile(r'(?<=")-?[0-9.]+(?:e-?[0-9]+)?(?=[ "])|(?<= )-?[0-9.]+(?=[ "])')
TAGS = ("link", "joint", "inertial", "mass", "inertia", "origin", "axis", "limit", "parent", "child", "robot")
BAD_NUMBERS = ("nan", "NaN", "inf", "-inf", "1e300", "-1e300", "1e-300", "0", "-1", "-0", "", "1 2", "x")
BAD_STRINGS = ('"', "'", "*/", "\n", "\0", "&", "<", "a\"b", "l1", "", "é", "]]>")


@st.composite
def mutated_urdf(draw) -> str:
    text = GOOD
    for _ in range(draw(st.integers(1, 4))):
        choice = draw(st.sampled_from(["number", "string", "duplicate", "remove"]))
        if choice == "number":
            spans = [m.span() for m in NUMBER.finditer(text)]
            if not spans:
                continue
            a, b = draw(st.sampled_from(spans))
            text = text[:a] + draw(st.sampled_from(BAD_NUMBERS)) + text[b:]
        elif choice == "string":
            spans = [m.span(1) for m in re.finditer(r'(?:name|link|type|joint)="([^"]*)"', text)]
            if not spans:
                continue
            a, b = draw(st.sampled_from(spans))
            text = text[:a] + draw(st.sampled_from(BAD_STRINGS)) + text[b:]
        else:
            tag = draw(st.sampled_from(TAGS))
            elements = list(re.finditer(rf"<{tag}\b[^>]*?/>|<{tag}\b[^>]*>.*?</{tag}>", text))
            if elements:
                m = draw(st.sampled_from(elements))
                text = text[:m.end()] + m.group(0) + text[m.end():] if choice == "duplicate" else text[:m.start()] + text[m.end():]
    return text


@settings(max_examples=int(os.environ.get("URDF_FUZZ", "60")), deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(text=mutated_urdf())
def test_mutated_urdfs_give_a_chain_or_one_config_error_line(tmp_path, monkeypatch, text):
    monkeypatch.setenv("NULLIMPACT_CACHE", str(tmp_path / "cache"))
    path = tmp_path / "arm.urdf"
    path.write_bytes(text.encode("utf-8", "surrogatepass"))
    start = time.monotonic()
    try:
        robot = load_robot(str(path))
    except ConfigError as exc:
        assert "\n" not in str(exc) and str(exc), repr(str(exc))
    else:
        assert isinstance(robot, SpatialChain) and TASK_DIM_OK(robot)
    assert time.monotonic() - start < 5


def TASK_DIM_OK(chain: SpatialChain) -> bool:  # noqa: N802 - reads as a predicate in the assertion
    return 3 < chain.n <= MAX_LINKS and all(np.isfinite(j.body.mass) and j.body.mass > 0 for j in chain.joints)
