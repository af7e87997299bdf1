"""A URDF is read safely, and bad content is one line naming the element (issue 34).

``derive.urdf`` reads the kinematic tree; ``derive.urdf_chain`` folds it into the chain
from a base to a tip. Each hostile or broken file below is refused with a
:class:`~derive.urdf.URDFError` whose message is one line, names the file and the element
(and its line where it has one), and says what is wrong; nothing in a file is expanded,
fetched or run. The good files (apfc's three-joint arm, and the variants the tests build
from it) read into the chain the dynamics is built on. The agreement of that chain's
dynamics with Pinocchio is tests/test_robots_pinocchio.py.
"""

from pathlib import Path

import numpy as np
import pytest

from derive import urdf, urdf_chain
from derive.urdf import URDFError

ARM_PATH = Path(__file__).resolve().parents[1] / "derive" / "mechanisms" / "three_link_arm.urdf"
ARM = ARM_PATH.read_text()
LOCKED = {"finger_left": 0.012}
MINI = """<robot name="mini">
  <link name="a"/>
  <link name="b"><inertial><mass value="1"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>
  <joint name="j" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""
LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;&lol;">
<!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">]>
<robot name="x"><link name="&lol3;"/></robot>"""
XXE = """<?xml version="1.0"?>
<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]><robot name="&x;"><link name="a"/></robot>"""


def sub(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, old  # the case edits what it says it edits
    return text.replace(old, new)


def chain_of(data: str | bytes, tip: str = "tool", locked=None, base=None):
    robot = urdf.parse(data.encode() if isinstance(data, str) else data, "arm.urdf")
    return urdf_chain.chain(robot, tip, base=base, locked=LOCKED if locked is None else locked)


CASES = {  # name: (file, tip, locked, base, what the one line says)
    "billion laughs": (LAUGHS, "b", {}, None, "a DOCTYPE declaration (line 2) is refused"),
    "external entity": (XXE, "a", {}, None, "DOCTYPE declaration"),
    "external DTD": ('<!DOCTYPE robot SYSTEM "http://example.com/robot.dtd"><robot name="x"/>', "a", {}, None,
                     "DOCTYPE declaration"),
    "UTF-16": (LAUGHS.replace('version="1.0"', 'version="1.0" encoding="UTF-16"').encode("utf-16"), "b", {}, None,
               "not UTF-8"),
    "not XML": ("<robot><link name='a'></robot>", "a", {}, None, "not well-formed XML: mismatched tag"),
    "deep nesting": ("<robot>" + "<a>" * 100 + "</a>" * 100 + "</robot>", "a", {}, None, "nested deeper than 64"),
    "root not robot": ("<model/>", "a", {}, None, "the root element is <model> (line 1), not <robot>"),
    "no link": ('<robot name="x"/>', "a", {}, None, "<robot> has no <link>"),
    "a link without a name": (sub(MINI, '<link name="a"/>', "<link/>"), "b", {}, None, "<link> (line 2) has no name"),
    "missing link": (sub(ARM, '<child link="fore"/>', '<child link="for"/>'), "tool", None, None,
                     "joint 'shoulder_pitch' (line 28): <child link='for'> names no link"),
    "closed chain": (sub(MINI, "</robot>", '<joint name="k" type="fixed"><parent link="a"/><child link="b"/>'
                                           "</joint></robot>"), "b", {}, None, "link 'b' is already the child of"),
    "loop": (sub(MINI, "</robot>", '<link name="c"/><link name="d"/><joint name="k1" type="fixed"><parent '
                                   'link="c"/><child link="d"/></joint><joint name="k2" type="fixed"><parent '
                                   'link="d"/><child link="c"/></joint></robot>'), "b", {}, None, "form a loop"),
    "self loop": (sub(MINI, '<child link="b"/>', '<child link="a"/>'), "b", {}, None, "the same link 'a' (a loop)"),
    "floating joint": (sub(ARM, 'name="slide" type="prismatic"', 'name="slide" type="floating"'), "tool", None, None,
                       "joint 'slide' (line 54): type 'floating' is not supported"),
    "planar joint": (sub(ARM, 'name="slide" type="prismatic"', 'name="slide" type="planar"'), "tool", None, None,
                     "type 'planar' is not supported"),
    "tip not reached": (ARM, "tool", None, "camera", "does not reach the tip 'tool'"),
    "unknown tip": (ARM, "gripper", None, None, "the tip link 'gripper' is not a link"),
    "no movable joint": (ARM, "camera", {**LOCKED, "slide": 0.1}, "fore", "has no movable joint"),
    "NaN mass": (sub(ARM, '<mass value="3.0"/>', '<mass value="nan"/>'), "tool", None, None,
                 "link 'upper': <mass value='nan'> (line 24) is not finite"),
    "NaN inertia": (sub(ARM, 'ixx="0.004"', 'ixx="NaN"'), "tool", None, None, "<inertia ixx='NaN'> (line 39) is not"),
    "inertia not positive definite": (sub(ARM, 'izz="0.012"', 'izz="-0.012"'), "tool", None, None,
                                      "link 'upper': <inertia> (line 25) is not positive definite"),
    "negative mass": (sub(ARM, '<mass value="2.0"/>', '<mass value="-2.0"/>'), "tool", None, None,
                      "link 'fore': <mass value=-2> (line 38) is negative"),
    "inertia on a zero mass": (sub(ARM, '<mass value="1.0"/>', '<mass value="0"/>'), "tool", None, None,
                               "link 'carriage': <inertia> (line 65) is not zero on a zero mass"),
    "zero axis": (sub(ARM, '<axis xyz="0 0.6 0.8"/>', '<axis xyz="0 0 0"/>'), "tool", None, None,
                  "<axis xyz='0 0 0'> (line 32) is not a unit vector (norm 0)"),
    "non-unit axis": (sub(ARM, '<axis xyz="0 0.6 0.8"/>', '<axis xyz="0 0.6 0.9"/>'), "tool", None, None,
                      "is not a unit vector (norm 1.08166538)"),
    "axis of two numbers": (sub(ARM, '<axis xyz="0 0.6 0.8"/>', '<axis xyz="0.6 0.8"/>'), "tool", None, None,
                            "<axis xyz='0.6 0.8'> (line 32): expected 3 numbers"),
    "an expression for a number": (sub(ARM, 'rpy="1.5707963267948966 0 0"', 'rpy="pi/2 0 0"'), "tool", None, None,
                                   "<origin rpy='pi/2 0 0'> (line 31): expected 3 numbers"),
    "revolute without limit": (sub(MINI, '<limit lower="-1" upper="1" effort="1" velocity="1"/>', ""), "b", {},
                               None, "joint 'j' (line 4): a revolute joint needs <limit"),
    "empty limits": (sub(MINI, 'lower="-1" upper="1"', 'lower="1" upper="-1"'), "b", {}, None,
                     "<limit lower=1 upper=-1> (line 5) is empty"),
    "link twice": (sub(MINI, '<link name="a"/>', '<link name="a"/><link name="a"/>'), "b", {}, None,
                   "link 'a' (line 2) is declared twice"),
    "mimic of no joint": (sub(ARM, '<mimic joint="finger_left"', '<mimic joint="finger_lft"'), "tool", None, None,
                          "<mimic joint='finger_lft'> names no joint"),
    "a finger not locked": (ARM, "tool", {}, None,
                            "joint 'finger_left' (line 74, prismatic) hangs off the chain 'base' -> 'tool'"),
    "locked outside its limits": (ARM, "tool", {"finger_left": 0.5}, None, "0.5 is outside its limits [0, 0.03]"),
    "locked, not a joint": (ARM, "tool", {"finger_lft": 0.0}, None, "the locked joint 'finger_lft' is not a joint"),
    "locked, fixed": (ARM, "tool", {**LOCKED, "camera_mount": 0.0}, None, "'camera_mount' (line 42) is fixed already"),
    "locked at NaN": (ARM, "tool", {"finger_left": float("nan")}, None, "expected a finite number, got nan"),
    "a mimic on the chain": (ARM, "right_finger", {}, None,
                             "joint 'finger_right' (line 88) on the chain mimics 'finger_left'"),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_a_bad_urdf_is_one_line_naming_the_element(name):
    """Catches: an entity expanded (a billion laughs, a file fetched), a C-level or Python
    traceback, a message without the element, a bad inertia or axis let through into the
    dynamics (a NaN or an unphysical body), a movable joint silently dropped."""
    data, tip, locked, base, says = CASES[name]
    with pytest.raises(URDFError) as err:
        chain_of(data, tip, locked, base)
    message = str(err.value)
    assert "\n" not in message and message.startswith("arm.urdf: "), message
    assert says in message, message


def test_the_arm_reads_into_its_chain():
    """Catches: a fixed joint taken for a movable one, a locked or mimic joint kept, a
    side branch's mass lost: three movable joints, every link's mass in one body."""
    c = chain_of(ARM)
    assert c.joints == ("shoulder_yaw", "shoulder_pitch", "slide")
    assert [b.type for b in c.bodies] == ["revolute", "revolute", "prismatic"]
    masses = [b.mass for b in c.bodies]
    assert masses == pytest.approx([3.0, 2.0 + 0.3, 1.0 + 0.05 + 0.05], rel=1e-15)  # camera; fingers
    assert np.allclose(c.bodies[1].axis, [0.0, 0.6, 0.8], rtol=0, atol=1e-15)
    for b in c.bodies:  # each folded inertia is a rigid body's: symmetric, positive definite about its origin
        assert np.allclose(b.inertia, b.inertia.T, rtol=0, atol=1e-16) and np.linalg.eigvalsh(b.inertia)[0] > 0


def test_a_file_is_read_bounded(tmp_path):
    """Catches: a read that follows /dev/zero or a FIFO forever, or loads a huge file whole."""
    big = tmp_path / "big.urdf"
    big.write_bytes(b"<robot>" + b" " * urdf.MAX_FILE + b"</robot>")
    for path, says in ((big, f"file is over {urdf.MAX_FILE} bytes"), (Path("/dev/zero"), "not a regular file"),
                       (tmp_path / "none.urdf", "cannot read: No such file or directory")):
        with pytest.raises(URDFError, match=says):
            urdf.read(path)
    assert urdf.read(ARM_PATH).name == "three_link_arm"
