"""A URDF's structure, checked in Python before pinocchio parses it.

Pinocchio (through urdfdom) crashes the process on some files that it cannot model (a chain of a few thousand joints
overflows its recursion; a robot with no movable joint, or one whose joints are all locked, fails later in C++), and
reports others as XML errors on stderr. This check refuses, with one message naming the file and the element, every
URDF that is not a fixed-base tree of revolute, continuous, prismatic and fixed joints with finite numbers and at least
one joint left to plan.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from xml.parsers import expat

from casadi_hri.exceptions import ConfigError, DataFileError, UnsupportedJoint
from casadi_hri.limits import check_at_most

MOVABLE_TYPES = ("revolute", "continuous", "prismatic")
_LIMITED_TYPES = ("revolute", "prismatic")  # URDF: <limit lower upper velocity effort> required
_FREE_TYPES = ("floating", "planar")  # more than one degree of freedom: not a fixed-base chain


def _parse(urdf: bytes) -> ET.Element:
    """The XML tree of ``urdf``, with prefixed names (``drake:acceleration``, ``xacro:...``) kept as they are, as
    urdfdom reads them, undeclared namespaces included."""
    builder = ET.TreeBuilder()
    parser = expat.ParserCreate()  # no namespace processing (ElementTree's parser refuses unbound prefixes)
    parser.StartElementHandler = builder.start
    parser.EndElementHandler = builder.end
    parser.Parse(urdf, True)
    return builder.close()


def _vector(element: ET.Element | None, attribute: str, default: str, what: str, where: str) -> list[float]:
    """The three finite numbers of ``element``'s ``attribute`` (``default`` when the element or attribute is absent)."""
    text = default if element is None else element.get(attribute, default)
    try:
        values = [float(item) for item in text.split()]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{what} {attribute}={text!r} in URDF {where}; expected 3 finite numbers")
    return values


def _number(element: ET.Element, attribute: str, what: str, where: str) -> float | None:
    """``element``'s finite numeric ``attribute``, or None when absent."""
    text = element.get(attribute)
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ConfigError(f"{what} {attribute}={text!r} in URDF {where}; expected a finite number")
    return value


def _named(elements: list[ET.Element], kind: str, where: str) -> list[str]:
    """The ``name`` attributes of ``elements``, all present and unique."""
    names = [element.get("name") for element in elements]
    if None in names or "" in names:
        raise ConfigError(f"a <{kind}> without a name in URDF {where}")
    seen: set[str] = set()
    for name in names:
        if name in seen:
            raise ConfigError(f"two <{kind}> elements named {name!r} in URDF {where}; expected unique {kind} names")
        seen.add(name)
    return names


def _check_joint(joint: ET.Element, links: set[str], where: str) -> tuple[str, str, str]:
    """A joint's (type, parent link, child link), its type, links and numbers checked."""
    name, kind = joint.get("name"), joint.get("type", "")
    what = f"joint {name!r}"
    if kind in _FREE_TYPES:
        raise UnsupportedJoint(
            f"{what} of URDF {where} has type {kind!r}; expected a fixed-base robot with revolute, continuous, "
            "prismatic or fixed joints"
        )
    if kind not in (*MOVABLE_TYPES, "fixed"):
        expected = ", ".join((*MOVABLE_TYPES, "fixed"))
        raise ConfigError(f"{what} of URDF {where} has type {kind!r}; expected one of {expected}")
    ends = []
    for tag in ("parent", "child"):
        element = joint.find(tag)
        link = None if element is None else element.get("link")
        if link not in links:
            raise ConfigError(f"{what} of URDF {where} has {tag} link {link!r}, which is not a <link> of the file")
        ends.append(link)
    origin = joint.find("origin")
    _vector(origin, "xyz", "0 0 0", f"{what} origin", where)
    _vector(origin, "rpy", "0 0 0", f"{what} origin", where)
    if kind in MOVABLE_TYPES:
        axis = _vector(joint.find("axis"), "xyz", "1 0 0", f"{what} axis", where)
        if math.hypot(*axis) < 1e-9:
            raise ConfigError(f"{what} axis xyz={axis} in URDF {where}; expected a nonzero axis")
        _check_limit(joint, kind, what, where)
    return kind, ends[0], ends[1]


def _check_limit(joint: ET.Element, kind: str, what: str, where: str) -> None:
    """A movable joint's <limit>: finite numbers, velocity and effort given, lower <= upper, velocity >= 0; the
    element required where the URDF says so."""
    limit = joint.find("limit")
    if limit is None:
        if kind in _LIMITED_TYPES:
            raise ConfigError(f"{what} of URDF {where} has no <limit>; a {kind} joint needs lower, upper and velocity")
        return
    values = {key: _number(limit, key, f"{what} limit", where) for key in ("lower", "upper", "velocity", "effort")}
    for key in ("velocity", "effort"):  # urdfdom's required attributes
        if values[key] is None:
            raise ConfigError(f'{what} <limit> of URDF {where} has no {key}; expected {key}="<number>"')
    lower, upper, velocity = (values[key] or 0.0 for key in ("lower", "upper", "velocity"))
    if kind in _LIMITED_TYPES and lower > upper:
        raise ConfigError(f"{what} limit lower={lower:g} > upper={upper:g} in URDF {where}")
    if velocity < 0:
        raise ConfigError(f"{what} limit velocity={velocity:g} in URDF {where}; expected a number >= 0")


def _check_tree(edges: list[tuple[str, str, str]], links: list[str], where: str) -> None:
    """ConfigError unless the joints make the links one tree: one root, every other link the child of one joint."""
    parent_of: dict[str, str] = {}
    for _, parent, child in edges:
        if child in parent_of:
            raise ConfigError(f"link {child!r} is the child of two joints in URDF {where}; expected a tree")
        parent_of[child] = parent
    roots = [link for link in links if link not in parent_of]
    if len(roots) != 1:
        raise ConfigError(
            f"URDF {where} has {len(roots)} root links {roots[:5]}; expected one (the fixed base), the joints joining "
            "every other link to it"
        )
    children: dict[str, list[str]] = {}
    for _, parent, child in edges:
        children.setdefault(parent, []).append(child)
    reached, stack = {roots[0]}, [roots[0]]
    while stack:
        for child in children.get(stack.pop(), []):
            reached.add(child)
            stack.append(child)
    if len(reached) != len(links):
        loop = sorted(set(links) - reached)[:5]
        raise ConfigError(f"links {loop} of URDF {where} are joined in a loop, not to the base; expected a tree")


def check_urdf(urdf: bytes, where: str, locked: Sequence[str] = (), locked_where: str = "") -> tuple[str, ...]:
    """Check a URDF before pinocchio parses it and return the joints left to plan.

    Args:
        urdf: the URDF text.
        where: the file, for messages.
        locked: joints locked at their neutral position (``robot.locked_joints``).
        locked_where: the robot TOML that locks them, for messages.

    Returns:
        The movable joints that are not locked, in file order.

    Raises:
        DataFileError: not XML, or not a ``<robot>``.
        UnsupportedJoint: a floating or planar joint.
        ConfigError: too many joints, missing or duplicate names, a joint's link missing, not a tree, a number that is
            not finite, a zero axis, a lower limit above the upper, a locked name that is no movable joint, or no
            joint left to plan.
    """
    try:
        root = _parse(urdf)
    except expat.ExpatError as error:
        raise DataFileError(f"cannot parse URDF {where}: {error}") from None
    if root.tag != "robot":
        raise DataFileError(f"URDF {where} has the root element <{root.tag}>; expected <robot>")
    joints = root.findall("joint")
    check_at_most(len(joints), "MAX_URDF_JOINTS", f"the joints of URDF {where}")
    links = _named(root.findall("link"), "link", where)
    if not links:
        raise ConfigError(f"URDF {where} has no <link>; expected a robot")
    names = _named(joints, "joint", where)
    edges = [_check_joint(joint, set(links), where) for joint in joints]
    _check_tree(edges, links, where)
    movable = [name for name, (kind, _, _) in zip(names, edges, strict=True) if kind in MOVABLE_TYPES]
    if not movable:
        raise ConfigError(
            f"URDF {where} has no movable joint ({len(joints)} joints, all fixed); expected at least one revolute, "
            "continuous or prismatic joint to plan"
        )
    for name in locked:
        if name not in movable:
            raise ConfigError(
                f"robot.locked_joints entry {name!r} in {locked_where} is not a joint; "
                f"valid joints: {', '.join(movable)}"
            )
    planned = tuple(name for name in movable if name not in set(locked))
    if not planned:
        raise ConfigError(
            f"robot.locked_joints in {locked_where} locks every movable joint of URDF {where} ({', '.join(movable)}); "
            "expected at least one joint left to plan"
        )
    check_at_most(len(planned), "MAX_PLANNED_JOINTS", f"the planned (movable, not locked) joints of URDF {where}")
    return planned
