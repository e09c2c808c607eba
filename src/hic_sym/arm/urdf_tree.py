"""A URDF's kinematic tree, as the reader (``arm.urdf.read_urdf``) walks it: the file parsed by
yourdfpy (``load_urdf``), each element's origin as a homogeneous matrix, a link's inertial, and the
tree of links and joints with the chain between two links (``UrdfTree``)."""

from __future__ import annotations

import contextlib
import io
import logging
from pathlib import Path

import numpy as np

__all__ = ["load_urdf", "origin_matrix", "link_inertial", "UrdfTree", "joint_axis"]


def load_urdf(source):
    """(robot, name): the URDF parsed by yourdfpy, or ValueError naming the file."""
    try:
        import yourdfpy
        from lxml import etree
    except ImportError:
        raise ImportError('reading a URDF needs yourdfpy: pip install -e ".[urdf]"') from None
    if isinstance(source, Path) or (isinstance(source, str) and "<" not in source):
        name = str(source)
        try:
            data = Path(source).read_bytes()
        except OSError as exc:
            raise ValueError(f"cannot read the URDF {name!r}: {exc.strerror}") from None
    elif isinstance(source, (str, bytes)):
        data, name = (source.encode() if isinstance(source, str) else source), "the URDF string"
    else:
        raise ValueError(f"a URDF is a file path or the XML text, got {type(source).__name__}")
    # xacro's expressions and macros (an expanded file keeps only xmlns:xacro)
    if b"${" in data or b"<xacro:" in data:
        shown = name if name != "the URDF string" else "file.xacro"
        out = Path(shown).stem + ".urdf" if shown.endswith(".xacro") else "file.urdf"
        raise ValueError(f"{name} is xacro: expand it first (`xacro {shown} > {out}`)")
    try:
        root = etree.fromstring(data, etree.XMLParser(remove_blank_text=True,
                                                      resolve_entities=False))
    except etree.XMLSyntaxError as exc:
        # lxml's message may say it already
        where = "" if "line" in str(exc.msg) else f" (line {exc.lineno})"
        raise ValueError(f"{name} is not well-formed XML: {exc.msg}{where}") from None
    if root.tag != "robot":
        raise ValueError(f"{name} is not a URDF: its root element is <{root.tag}>, not <robot>")
    log = logging.getLogger("yourdfpy")
    level, log.level = log.level, logging.CRITICAL
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            robot = yourdfpy.URDF.load(io.BytesIO(data), build_scene_graph=False, load_meshes=False,
                                       build_collision_scene_graph=False,
                                       load_collision_meshes=False)
    # yourdfpy raises several types; all mean "not a URDF it can read"
    except Exception as exc:  # noqa: BLE001
        raise ValueError(f"{name} does not parse as URDF: {str(exc).splitlines()[0]}") from None
    finally:
        log.level = level
    return robot, name


def origin_matrix(element) -> np.ndarray:
    return np.eye(4) if element is None or element.origin is None else np.asarray(element.origin,
            dtype=float)


def link_inertial(link):
    """(mass, com, inertia about the com in the link's frame) of a link, zeros without an
    inertial."""
    inertial = link.inertial
    if inertial is None or inertial.mass is None:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    T = origin_matrix(inertial)
    I = np.zeros((3, 3)) if inertial.inertia is None else np.asarray(inertial.inertia, dtype=float)
    return float(inertial.mass), T[:3, 3], T[:3, :3] @ I @ T[:3, :3].T


class UrdfTree:
    """The URDF's links and joints with their parents and children."""

    def __init__(self, robot, name):
        self.name = name
        self.joints = {j.name: j for j in robot.robot.joints}
        self.links = {link.name: link for link in robot.robot.links}
        self.children: dict[str, list] = {}
        self.parent_joint = {}
        for j in self.joints.values():
            self.children.setdefault(j.parent, []).append(j)
            self.parent_joint[j.child] = j
        roots = [n for n in self.links if n not in self.parent_joint]
        if len(roots) != 1:
            raise ValueError(
                f"{name}: the URDF has {len(roots)} root links ({', '.join(roots)}); "
                f"it must have one")
        self.root = roots[0]

    def link(self, what: str, link: str | None) -> str | None:
        if link is not None and link not in self.links:
            raise ValueError(
                f"{self.name}: no link named {link!r} for {what} (links: {', '.join(self.links)})")
        return link

    def leads_to(self, link: str, tip: str) -> bool:
        return link == tip or any(self.leads_to(j.child, tip) for j in self.children.get(link, []))

    def moving_below(self, link: str) -> bool:
        return any(j.type != "fixed" or self.moving_below(j.child)
                   for j in self.children.get(link, []))

    def relative(self, top: str, link: str) -> np.ndarray:
        """The frame of ``link`` in that of ``top`` (a link above it) at q = 0: the origins
        between."""
        T = np.eye(4)
        while link != top:
            j = self.parent_joint[link]
            T = origin_matrix(j) @ T
            link = j.parent
        return T

    def world(self, link: str) -> np.ndarray:
        """The link's frame in the root's at q = 0."""
        T = np.eye(4)
        while link in self.parent_joint:
            j = self.parent_joint[link]
            T = origin_matrix(j) @ T
            link = j.parent
        return T

    def chain(self, base: str, tip: str | None) -> tuple[list, str, str | None]:
        """The joints from base to the tip (tip_link, or else the end of the moving joints, then
        down a single line of fixed joints, a hand frame, if there is one), the tip, and why the
        walk stopped short (None if it did not): the caller checks the joints found so far (a
        non-planar arm is said first) before it refuses."""
        chain, link = [], base
        while link != tip:
            below = self.children.get(link, [])
            if tip is not None:
                below = [j for j in below if self.leads_to(j.child, tip)]
                if not below:
                    return chain, link, f"link {tip!r} is not below {base!r}"
            else:
                moving = [j for j in below if j.type != "fixed" or self.moving_below(j.child)]
                if len(moving) > 1:
                    return chain, link, (f"the chain branches at link {link!r} (joints "
                                         f"{', '.join(j.name for j in moving)}); name tip_link to "
                                         f"choose a branch")
                if not moving and len(below) > 1:
                    return chain, link, (f"after link {link!r} the hand could be any of "
                                         f"{', '.join(j.child for j in below)}; name tip_link")
                below = moving or below
                if not below:
                    return chain, link, None
            chain.append(below[0])
            link = below[0].child
        return chain, link, None


def joint_axis(j) -> np.ndarray:
    a = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), dtype=float)
    norm = np.linalg.norm(a)
    return a / norm if norm > 0 else a
