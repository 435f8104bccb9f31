"""A serial chain from a URDF file, cut from a base link to a tip link, with every body the chain carries.

Every body hanging below a moving body of the chain counts: links on fixed joints (on the base-tip path or off
it, below the tip too), and the subtrees of movable joints off the path, held at a configuration (their zero, or
`locked={joint: value}`; a mimic joint follows its mimicked joint: multiplier * value + offset), are lumped into
the moving body that carries them (mass, centre of mass and inertia combined), as Pinocchio's buildReducedModel
does with the whole URDF. Every link carried by the chain (or by the base) is a named frame.
A link without <inertial> is a massless body (as in Pinocchio): a moving body may be massless where M(q) as a
whole stays positive definite, which urdf_arm checks (check_mass_matrix), naming a joint that moves no mass.

Exact preprocessing, the same bytes on every CPU: the URDF's decimal strings are read as rationals and every
transform, lumping and parallel axis is computed in 256-bit binary floating point (mpmath, pure Python: no BLAS,
no SIMD, no libm), with one rounding to double at the end. An rpy angle within EXACT_TOL of a multiple of pi/2
is that multiple (cos and sin exact), and an entry of a composed origin rotation within EXACT_TOL of 0 or +-1 is
taken exact (1.5707963267948966 is pi/2 to 6e-17). Parsing is xml.etree (no recovery of a truncated file); every
refusal names the link or joint and the fix.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from fractions import Fraction
from numbers import Real
from pathlib import Path

import mpmath
import numpy as np

from ..models.base import ModelDefinitionError

MOVING = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}
JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")
EXACT_TOL = 1e-15  # rpy angles this close to k pi/2, rotation entries this close to 0 or +-1, are taken exact
MP = mpmath.MPContext()  # a private context: the global mpmath precision is left alone
MP.prec = 256
ZERO, ONE = MP.mpf(0), MP.mpf(1)


@dataclass(frozen=True)
class Body:
    """One moving body: the joint that moves it and its lumped inertia, all in the body (child link) frame."""

    joint: str  # URDF joint name
    link: str  # URDF child link name
    kind: str  # "revolute" | "prismatic"
    origin: np.ndarray  # 4x4, parent body frame -> joint frame (fixed joints before it folded in)
    axis: np.ndarray  # unit axis in the joint frame
    mass: float
    com: np.ndarray  # centre of mass in the body frame
    inertia: np.ndarray  # 3x3 about the centre of mass, body axes
    limits: tuple[float, float] | None = None  # URDF position limits (revolute, prismatic)
    carried: tuple[str, ...] = ()  # the links lumped into this body (its own link first)


@dataclass(frozen=True)
class Chain:
    name: str  # the robot name in the URDF
    base: str
    tip: str
    bodies: tuple[Body, ...]
    # frame name (a link carried by the chain or the base) -> (index of the moving body carrying it, 0 = base;
    # 4x4 offset in it)
    frames: dict[str, tuple[int, np.ndarray]] = field(default_factory=dict)
    locked: dict[str, float] = field(default_factory=dict)  # off-chain movable joints carried -> value held


# --- exact numbers ------------------------------------------------------------------------------------------

def _rational(text, robot: str, what: str) -> Fraction:
    """A URDF decimal string as an exact rational; unparsable or non-finite is refused, naming it."""
    try:
        x = float(text)
        value = Fraction(text.strip())
    except (TypeError, ValueError, ZeroDivisionError):
        x, value = math.nan, None
    if value is None or not math.isfinite(x):
        raise ModelDefinitionError(f"arm {robot!r}: {what} is {text!r}, not a finite number; write a decimal "
                                   f"number in the URDF")
    return value


def _vector(el, attr: str, default: str, robot: str, what: str) -> list[Fraction]:
    text = default if el is None or el.get(attr) is None else el.get(attr)
    parts = text.split()
    if len(parts) != 3:
        raise ModelDefinitionError(f"arm {robot!r}: {what} {attr}={text!r} must be three numbers, e.g. "
                                   f"{attr}=\"0 0 0\"")
    return [_rational(p, robot, f"{what} {attr} entry {k + 1}") for k, p in enumerate(parts)]


def _mp(x: Fraction):
    return MP.mpf(x.numerator) / x.denominator


def _double(x) -> float:
    """The one rounding to double: an mpf (exactly (-1)^sign man 2^exp) to the nearest double (Python's
    correctly rounded int / int)."""
    sign, man, exp, _ = MP.mpf(x)._mpf_
    if man == 0:
        return 0.0
    man = -man if sign else man
    return float(Fraction(man * 2**exp) if exp >= 0 else Fraction(man, 2**-exp))


def _cos_sin(angle: Fraction):
    """cos, sin of an angle; exact 0 / +-1 within EXACT_TOL of a multiple of pi/2."""
    a = _mp(angle)
    k = int(MP.nint(a / (MP.pi / 2)))
    if abs(a - k * MP.pi / 2) < EXACT_TOL:
        return [(ONE, ZERO), (ZERO, ONE), (-ONE, ZERO), (ZERO, -ONE)][k % 4]
    return MP.cos(a), MP.sin(a)


def _matmul(A, B):
    return [[MP.fsum(A[i][k] * B[k][j] for k in range(3)) for j in range(3)] for i in range(3)]


def _matvec(A, v):
    return [MP.fsum(A[i][k] * v[k] for k in range(3)) for i in range(3)]


def _rotated(R, inertia):
    """R I R^T: an inertia tensor in the axes R maps into."""
    return _matmul(_matmul(R, inertia), [[R[j][i] for j in range(3)] for i in range(3)])


def _snap(R):
    """Today's rule, kept: rotation entries within EXACT_TOL of 0 or +-1 are those exactly."""
    out = []
    for row in R:
        new = []
        for v in row:
            for target in (ZERO, ONE, -ONE):
                if abs(v - target) < EXACT_TOL:
                    v = target
                    break
            new.append(v)
        out.append(new)
    return out


def _rpy(rpy) -> list:
    """R = Rz(yaw) Ry(pitch) Rx(roll) (URDF fixed-axis roll, pitch, yaw)."""
    (cr, sr), (cp, spi), (cy, sy) = (_cos_sin(a) for a in rpy)
    Rx = [[ONE, ZERO, ZERO], [ZERO, cr, -sr], [ZERO, sr, cr]]
    Ry = [[cp, ZERO, spi], [ZERO, ONE, ZERO], [-spi, ZERO, cp]]
    Rz = [[cy, -sy, ZERO], [sy, cy, ZERO], [ZERO, ZERO, ONE]]
    return _snap(_matmul(Rz, _matmul(Ry, Rx)))


IDENTITY = ([[ONE, ZERO, ZERO], [ZERO, ONE, ZERO], [ZERO, ZERO, ONE]], [ZERO, ZERO, ZERO])


def _compose(A, B):
    """(R, p) of A then B: R = R_A R_B, p = p_A + R_A p_B."""
    (Ra, pa), (Rb, pb) = A, B
    return _snap(_matmul(Ra, Rb)), [pa[i] + v for i, v in enumerate(_matvec(Ra, pb))]


def _origin(el, robot: str, what: str):
    """(R, p) of an <origin> element (identity where absent)."""
    xyz = _vector(el, "xyz", "0 0 0", robot, f"{what} <origin>")
    rpy = _vector(el, "rpy", "0 0 0", robot, f"{what} <origin>")
    return _rpy(rpy), [_mp(v) for v in xyz]


def _matrix(T) -> np.ndarray:
    R, p = T
    out = np.eye(4)
    for i in range(3):
        for j in range(3):
            out[i, j] = _double(R[i][j])
        out[i, 3] = _double(p[i])
    return out


# --- the file -------------------------------------------------------------------------------------------------

@dataclass
class _Joint:
    name: str
    type: str
    parent: str
    child: str
    el: ET.Element


def _one(el, tag: str, robot: str, owner: str):
    found = el.findall(tag)
    if len(found) > 1:
        raise ModelDefinitionError(f"arm {robot!r}: {owner} has {len(found)} <{tag}> elements; give it one")
    return found[0] if found else None


def _joint_origin(robot: str, j: _Joint):
    return _origin(_one(j.el, "origin", robot, f"joint {j.name!r}"), robot, f"joint {j.name!r}")


def _parse(source, robot: str) -> ET.Element:
    if isinstance(source, Path) or (isinstance(source, str) and "<" not in source):
        path = Path(source)
        if not path.is_file():
            raise ModelDefinitionError(f"arm {robot!r}: URDF file {str(path)!r} does not exist; give the path of "
                                       f"a .urdf file or its XML text")
        text = path.read_bytes()
    else:
        text = str(source).encode()
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ModelDefinitionError(f"arm {robot!r}: the URDF is not well-formed XML ({exc}); a truncated or "
                                   f"hand-edited file? fix it at that line") from exc
    if root.tag != "robot":
        raise ModelDefinitionError(f"arm {robot!r}: the URDF's root element is <{root.tag}>, not <robot>")
    return root


def _named(root: ET.Element, tag: str, robot: str) -> dict[str, ET.Element]:
    """The <link> or <joint> elements by name, refusing a missing or repeated name."""
    out: dict[str, ET.Element] = {}
    for el in root.findall(tag):
        name = el.get("name")
        if not name:
            raise ModelDefinitionError(f"arm {robot!r}: a <{tag}> has no name; give every {tag} a unique name")
        if name in out:
            raise ModelDefinitionError(f"arm {robot!r}: the {tag} name {name!r} is defined twice; {tag} names must "
                                       f"be unique (rename or remove one)")
        out[name] = el
    return out


def _structure(root: ET.Element, robot: str):
    """Links and joints by name, refusing duplicates, dangling references and cycles."""
    links = _named(root, "link", robot)
    joints: dict[str, _Joint] = {}
    parent_joint: dict[str, _Joint] = {}
    for name, el in _named(root, "joint", robot).items():
        kind = el.get("type")
        if kind not in JOINT_TYPES:
            raise ModelDefinitionError(f"arm {robot!r}: joint {name!r} has type {kind!r}; URDF joint types are "
                                       f"{', '.join(JOINT_TYPES)}")
        ends = []
        for tag in ("parent", "child"):
            e = _one(el, tag, robot, f"joint {name!r}")
            link = None if e is None else e.get("link")
            if link is None:
                raise ModelDefinitionError(f"arm {robot!r}: joint {name!r} has no <{tag} link=...>; give it one")
            if link not in links:
                raise ModelDefinitionError(f"arm {robot!r}: joint {name!r} names the {tag} link {link!r}, which is "
                                           f"not defined; add the <link> or fix the name")
            ends.append(link)
        j = _Joint(name, kind, ends[0], ends[1], el)
        if j.parent == j.child:
            raise ModelDefinitionError(f"arm {robot!r}: joint {name!r} has the link {j.child!r} as its own parent "
                                       f"and child (a cycle); a URDF is a tree")
        if j.child in parent_joint:
            raise ModelDefinitionError(f"arm {robot!r}: the link {j.child!r} is the child of two joints, "
                                       f"{parent_joint[j.child].name!r} and {name!r}; a URDF is a tree (each link "
                                       f"has at most one parent joint): remove one")
        joints[name] = j
        parent_joint[j.child] = j
    done: set[str] = set()  # links known to reach a root
    for start in links:
        seen, at = [], start
        while at not in done and at in parent_joint:
            if at in seen:
                loop = seen[seen.index(at):]
                raise ModelDefinitionError(f"arm {robot!r}: the joints form a cycle through the links "
                                           f"{' -> '.join(map(repr, loop + [at]))}; a URDF is a tree: break the loop")
            seen.append(at)
            at = parent_joint[at].parent
        done.update(seen)
    children: dict[str, list[_Joint]] = {name: [] for name in links}
    for j in joints.values():
        children[j.parent].append(j)
    return links, joints, parent_joint, children


def _inertial(robot: str, name: str, el: ET.Element, physical: bool = True):
    """(m, c, I about c in link axes) of a link in 256-bit arithmetic; None for a link without <inertial>: a
    massless body, as in Pinocchio (a frame, a virtual link between two joints). Whether the bodies together
    have inertia about every joint is M(q)'s to say (check_mass_matrix, run by urdf_arm). An <inertial> without
    <mass value=...> is refused (as urdfdom does). physical: refuse a negative mass and an inertia that is not
    positive semi-definite (checked for the links the chain carries; every number is checked to be finite for
    every link)."""
    inl = _one(el, "inertial", robot, f"link {name!r}")
    if inl is None:
        return None
    mass = _one(inl, "mass", robot, f"link {name!r} <inertial>")
    if mass is None or mass.get("value") is None:
        raise ModelDefinitionError(f"arm {robot!r}: link {name!r} has an <inertial> without <mass value=...>; give "
                                   f"its mass (<mass value=\"0\"/> for a massless body), or remove the <inertial>")
    m = _rational(mass.get("value"), robot, f"link {name!r} mass")
    if m < 0 and physical:
        raise ModelDefinitionError(f"arm {robot!r}: link {name!r} has a negative mass {float(m)} kg")
    R, c = _origin(_one(inl, "origin", robot, f"link {name!r} <inertial>"), robot, f"link {name!r} <inertial>")
    ie = _one(inl, "inertia", robot, f"link {name!r} <inertial>")
    S = {}
    for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
        text = "0" if ie is None or ie.get(key) is None else ie.get(key)
        S[key] = _mp(_rational(text, robot, f"link {name!r} inertia {key}"))
    Ic = [[S["ixx"], S["ixy"], S["ixz"]], [S["ixy"], S["iyy"], S["iyz"]], [S["ixz"], S["iyz"], S["izz"]]]
    if not physical:
        return None
    eig = MP.eigsy(MP.matrix(Ic), eigvals_only=True)
    eig = sorted(eig[i] for i in range(3))
    if eig[0] < -1e-12 * max(1, abs(eig[-1])):
        raise ModelDefinitionError(f"arm {robot!r}: link {name!r} has an inertia tensor that is not symmetric "
                                   f"positive semi-definite (eigenvalues {[_double(e) for e in eig]}); check "
                                   f"ixx..izz in its URDF")
    return _mp(m), c, _rotated(R, Ic)  # inertia about the centre of mass, link axes


def _lump(parts):
    """Mass, centre of mass and inertia about it of rigidly joined parts (m, c, I_c), all in one frame (none
    or only massless parts: zero mass, the centre at the origin, the parts' inertias summed)."""
    m = MP.fsum(p[0] for p in parts)
    # massless parts (a virtual link) still add their rotational inertia; no mass: the centre is the origin
    c = [MP.fsum(p[0] * p[1][k] for p in parts) / m if m > 0 else ZERO for k in range(3)]
    inertia = [[ZERO] * 3 for _ in range(3)]
    for mi, ci, Ii in parts:
        r = [ci[k] - c[k] for k in range(3)]
        rr = MP.fsum(x * x for x in r)
        for a in range(3):
            for b in range(3):  # parallel axis theorem
                inertia[a][b] += Ii[a][b] + mi * ((rr if a == b else ZERO) - r[a] * r[b])
    return m, c, inertia


def _axis(robot: str, j: _Joint):
    axis = [_mp(v) for v in _vector(_one(j.el, "axis", robot, f"joint {j.name!r}"), "xyz", "1 0 0", robot,
                                    f"joint {j.name!r} <axis>")]
    norm = MP.sqrt(MP.fsum(v * v for v in axis))
    if not norm > 0:
        raise ModelDefinitionError(f"arm {robot!r}: joint {j.name!r} has the axis {[float(v) for v in axis]}: "
                                   f"give a non-zero <axis xyz=...>")
    return [v / norm for v in axis]


def _motion(robot: str, j: _Joint, value: Fraction):
    """(R, p) of a movable joint at a held value: a rotation about its axis, or a translation along it."""
    a = _axis(robot, j)
    if j.type == "prismatic":
        v = _mp(value)
        return IDENTITY[0], [v * x for x in a]
    c, s = _cos_sin(value)
    K = [[ZERO, -a[2], a[1]], [a[2], ZERO, -a[0]], [-a[1], a[0], ZERO]]
    R = [[(c if i == k else ZERO) + s * K[i][k] + (1 - c) * a[i] * a[k] for k in range(3)] for i in range(3)]
    return R, [ZERO] * 3


def _limits(robot: str, j: _Joint):
    el = _one(j.el, "limit", robot, f"joint {j.name!r}")
    if el is None:
        return None
    values = {k: _rational(el.get(k), robot, f"joint {j.name!r} <limit> {k}")
              for k in ("lower", "upper", "effort", "velocity") if el.get(k) is not None}
    if j.type == "continuous" or "lower" not in values or "upper" not in values:
        return None
    return float(values["lower"]), float(values["upper"])


def _locked(robot: str, locked, joints: dict[str, _Joint], on_path: set[str]) -> dict[str, Fraction]:
    """The user's held values, checked: off-chain movable joints of the URDF, finite numbers."""
    if locked is None:
        return {}
    if not hasattr(locked, "items"):
        raise ModelDefinitionError(f"arm {robot!r}: locked must be a mapping joint name -> value (rad or m), "
                                   f"got {locked!r}")
    off = sorted(n for n, j in joints.items() if j.type in MOVING and n not in on_path)
    out = {}
    for name, value in locked.items():
        j = joints.get(name)
        if j is None:
            raise ModelDefinitionError(f"arm {robot!r}: locked names the joint {name!r}, which is not in the URDF; "
                                       f"the movable joints off the chain are {', '.join(off) or 'none'}")
        if name in on_path:
            raise ModelDefinitionError(f"arm {robot!r}: locked names the joint {name!r}, which is on the chain: it "
                                       f"moves (or is fixed) with the arm; lock only joints off the chain "
                                       f"({', '.join(off) or 'none'}), or choose another base or tip")
        if j.type not in MOVING:
            raise ModelDefinitionError(f"arm {robot!r}: locked names the joint {name!r} of type {j.type!r}; only "
                                       f"revolute, continuous and prismatic joints are held at a value")
        if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(float(value)):
            raise ModelDefinitionError(f"arm {robot!r}: locked value of joint {name!r} is {value!r}; give a finite "
                                       f"number (rad or m)")
        out[name] = Fraction(value) if isinstance(value, (int, Fraction)) else Fraction(float(value))
    return out


def _held(robot: str, j: _Joint, joints, on_path, locked, stack=()) -> Fraction:
    """The value an off-chain movable joint is held at: locked, its mimicked joint's, or zero."""
    mimic = _one(j.el, "mimic", robot, f"joint {j.name!r}")
    if mimic is None:
        return locked.get(j.name, Fraction(0))
    src = mimic.get("joint")
    what = f"joint {j.name!r} mimics"
    if src not in joints or joints[src].type not in MOVING:
        raise ModelDefinitionError(f"arm {robot!r}: {what} {src!r}, which is not a movable joint of the URDF; fix "
                                   f"its <mimic joint=...>")
    if src in on_path:
        raise ModelDefinitionError(f"arm {robot!r}: {what} the chain joint {src!r}: its bodies would move with "
                                   f"q of {src!r}, which a reduced model cannot hold; not supported (choose a tip "
                                   f"that carries no such joint, or drop the <mimic>)")
    if j.name in stack:
        raise ModelDefinitionError(f"arm {robot!r}: the <mimic> joints {' -> '.join(stack + (j.name,))} form a "
                                   f"cycle; break it")
    mult = _rational(mimic.get("multiplier", "1"), robot, f"joint {j.name!r} <mimic> multiplier")
    offset = _rational(mimic.get("offset", "0"), robot, f"joint {j.name!r} <mimic> offset")
    value = mult * _held(robot, joints[src], joints, on_path, locked, stack + (j.name,)) + offset
    if j.name in locked and abs(float(locked[j.name] - value)) > 1e-12 * (1 + abs(float(value))):
        raise ModelDefinitionError(f"arm {robot!r}: locked holds the mimic joint {j.name!r} at "
                                   f"{float(locked[j.name])}, but it follows {src!r} (multiplier {float(mult)}, "
                                   f"offset {float(offset)}) at {float(value)}; lock {src!r} instead")
    return value


def _numbers(robot: str, links: dict, joints: dict) -> None:
    """Every number of the file, used or not, is a finite decimal: origins, axes, limits, mimic, inertials."""
    for j in joints.values():
        _joint_origin(robot, j)
        if j.type in MOVING:
            _axis(robot, j)
            _limits(robot, j)
            mimic = _one(j.el, "mimic", robot, f"joint {j.name!r}")
            for key, default in (("multiplier", "1"), ("offset", "0")):
                if mimic is not None:
                    _rational(mimic.get(key, default), robot, f"joint {j.name!r} <mimic> {key}")
    for name, el in links.items():
        _inertial(robot, name, el, physical=False)


def load_chain(source, base: str, tip: str, robot: str | None = None, locked=None) -> Chain:
    """The serial chain base -> tip of a URDF (a file path or the XML text) with every body it carries;
    `locked` holds movable joints off the chain at a value (rad or m; default 0); `robot` names it in
    messages."""
    name = robot or str(source)[:40]
    root = _parse(source, name)
    robot = robot or root.get("name") or name
    links, joints, parent_joint, children = _structure(root, robot)
    _numbers(robot, links, joints)
    for what, ln in (("base", base), ("tip", tip)):
        if ln not in links:
            raise ModelDefinitionError(f"arm {robot!r}: the {what} link {ln!r} is not in the URDF; its links are "
                                       f"{', '.join(sorted(links))}")
    path: list[_Joint] = []  # joints from tip back to base (the walk ends: cycles are refused above)
    at = tip
    while at != base:
        j = parent_joint.get(at)
        if j is None:
            raise ModelDefinitionError(f"arm {robot!r}: the tip link {tip!r} cannot be reached from the base link "
                                       f"{base!r} (the chain from {tip!r} ends at {at!r}); choose a base that is an "
                                       f"ancestor of the tip")
        path.append(j)
        at = j.parent
    path.reverse()
    if not path:
        raise ModelDefinitionError(f"arm {robot!r}: base and tip are the same link {base!r}: the chain has no joint")
    on_path = {j.name for j in path}
    for j in path:
        if j.type not in MOVING and j.type != "fixed":
            raise ModelDefinitionError(f"arm {robot!r}: joint {j.name!r} has type {j.type!r}; supported: revolute, "
                                       f"continuous, prismatic, fixed (a floating or planar base is not a serial arm)")
        if j.type in MOVING and _one(j.el, "mimic", robot, f"joint {j.name!r}") is not None:
            raise ModelDefinitionError(f"arm {robot!r}: joint {j.name!r} on the chain is a <mimic> joint: it is not "
                                       f"an independent actuated joint; choose a chain without it (a tip above "
                                       f"it) or drop the <mimic> to actuate it")
    held = _locked(robot, locked, joints, on_path)

    frames = {}  # link -> (body index, (R, p) body frame -> link frame)
    parts: dict[int, list] = {}
    carried: dict[int, list[str]] = {}
    held_values: dict[str, float] = {}

    def hang(link: str, k: int, T) -> None:
        """The links below `link` off the path, carried by body k (0: the base) at T (body frame -> link)."""
        stack = [(j, T) for j in reversed(children[link])]  # depth first, in file order
        while stack:
            j, Tat = stack.pop()
            if j.name in on_path:
                continue
            if j.type in ("floating", "planar"):
                if k > 0:
                    raise ModelDefinitionError(
                        f"arm {robot!r}: joint {j.name!r} ({j.type}) hangs below the chain; a floating or "
                        f"planar joint cannot be held: make it fixed or remove its subtree")
                continue
            Tj = _compose(Tat, _joint_origin(robot, j))
            if j.type in MOVING:
                value = _held(robot, j, joints, on_path, held)
                held_values[j.name] = float(value)
                Tj = _compose(Tj, _motion(robot, j, value))
            add(j.child, k, Tj)
            stack += [(c, Tj) for c in reversed(children[j.child])]

    def add(link: str, k: int, T) -> None:
        frames[link] = (k, T)
        if k == 0:
            return
        carried[k].append(link)
        inl = _inertial(robot, link, links[link])
        if inl is not None:
            m, c, Ic = inl
            R, p = T
            parts[k].append((m, [p[i] + v for i, v in enumerate(_matvec(R, c))], _rotated(R, Ic)))

    frames[base] = (0, IDENTITY)
    hang(base, 0, IDENTITY)
    pending = IDENTITY  # body frame -> current path link, across fixed joints
    k = 0
    moving = []  # (joint, origin (R, p) in the parent body frame)
    for j in path:
        T = _compose(pending, _joint_origin(robot, j))
        if j.type == "fixed":
            pending = T
            add(j.child, k, T)
        else:
            k += 1
            parts[k], carried[k] = [], []
            moving.append((j, T, _axis(robot, j), _limits(robot, j)))
            pending = IDENTITY
            add(j.child, k, IDENTITY)
        hang(j.child, k, pending)
    if not moving:
        raise ModelDefinitionError(f"arm {robot!r}: the chain {base!r} -> {tip!r} has only fixed joints: nothing moves")

    bodies = []
    for k, (j, T, axis, limits) in enumerate(moving, 1):
        m, c, inertia = _lump(parts[k])  # may be massless: M(q) as a whole is checked (check_mass_matrix)
        bodies.append(Body(j.name, j.child, MOVING[j.type], _matrix(T), np.array([_double(v) for v in axis]),
                           _double(m), np.array([_double(v) for v in c]),
                           np.array([[_double(v) for v in row] for row in inertia]), limits, tuple(carried[k])))
    return Chain(robot, base, tip, tuple(bodies), {ln: (i, _matrix(T)) for ln, (i, T) in frames.items()},
                 held_values)
