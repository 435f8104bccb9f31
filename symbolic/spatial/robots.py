"""Your own robot's URDF: find an example-robot-data robot by name, resolve `package://` URIs.

`find_robot("ur3")` is the URDF that `example_robot_data.load("ur3")` loads, without building a Pinocchio model:
its file, the folders its `package://` URIs resolve against, and its text with those URIs made absolute paths.
example-robot-data is optional (the `robots` extra); without it `find_robot` says how to install it, and any URDF
file or text of your own works with `urdf_arm` directly (the parser reads no mesh, so unresolved mesh URIs do not
stop a model; `resolve_package_uris` is for tools that do read them, MuJoCo's compiler or a viewer).
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass
from pathlib import Path

from ..models.base import ModelDefinitionError

PACKAGE_URI = re.compile(r"package://([^/\s\"'<>]+)/([^\s\"'<>]*)")


@dataclass(frozen=True)
class RobotDescription:
    """A robot's URDF: `name` as looked up, `urdf` the file, `package_dirs` the folders that hold its packages."""

    name: str
    urdf: Path
    package_dirs: tuple[Path, ...]

    def text(self) -> str:
        """The URDF's XML with every `package://PKG/...` URI replaced by the absolute path of that file."""
        return resolve_package_uris(self.urdf.read_text(), self.package_dirs, robot=self.name)


def resolve_package_uris(text: str, package_dirs, robot: str = "URDF") -> str:
    """`text` with each `package://PKG/rest` replaced by `DIR/PKG/rest` for the first `DIR` of `package_dirs` that
    has a folder PKG (the ROS convention: a package dir holds packages). A package that none holds is a
    ModelDefinitionError naming it, the folders searched and the fix."""
    dirs = [Path(d).expanduser().resolve() for d in ([package_dirs] if isinstance(package_dirs, (str, Path))
                                                     else package_dirs)]

    def resolved(m: re.Match) -> str:
        pkg, rest = m.group(1), m.group(2)
        for d in dirs:
            if (d / pkg).is_dir():
                return str(d / pkg / rest)
        raise ModelDefinitionError(
            f"{robot}: package://{pkg}/{rest} names the package {pkg!r}, which none of the package folders "
            f"({', '.join(map(str, dirs)) or 'none given'}) holds; pass the folder that contains {pkg}/ in "
            f"package_dirs")

    return PACKAGE_URI.sub(resolved, text)


def _loaders():
    try:
        import example_robot_data
    except ImportError as exc:
        raise ModelDefinitionError(
            f"find_robot needs example-robot-data, which is not installed ({exc}); pip install "
            f"'compliant-codegen[robots]' (or pip install example-robot-data), or give urdf_arm the path of a .urdf "
            f"file of your own") from exc
    return example_robot_data


def robot_names() -> list[str]:
    """The names find_robot knows: example-robot-data's robots that have a URDF, sorted."""
    erd = _loaders()
    return sorted(n for n, cls in erd.ROBOTS.items() if getattr(cls, "urdf_filename", ""))


def find_robot(name: str) -> RobotDescription:
    """example-robot-data's robot `name` (as `example_robot_data.load(name)`, e.g. "ur3", "panda"): its URDF file
    and the folders its `package://` URIs resolve against. An unknown name is a ModelDefinitionError with the
    closest names; a robot described by SDF only is refused (urdf_arm reads URDF)."""
    erd = _loaders()
    cls = erd.ROBOTS.get(name)
    if cls is None:
        close = difflib.get_close_matches(name, list(erd.ROBOTS), n=3)
        hint = f"did you mean {', '.join(map(repr, close))}? " if close else ""
        raise ModelDefinitionError(f"robot {name!r} is not in example-robot-data; {hint}find_robot knows "
                                   f"{', '.join(robot_names())}")
    if not getattr(cls, "urdf_filename", ""):
        raise ModelDefinitionError(f"robot {name!r}: example-robot-data describes it by SDF only "
                                   f"({getattr(cls, 'sdf_filename', '?')}); urdf_arm needs a URDF")
    sub = "/".join(p.strip("/") for p in (cls.path, cls.urdf_subpath, cls.urdf_filename) if p)
    model_dir = Path(cls.model_path or erd.getModelPath(sub))  # .../share/example-robot-data/robots
    urdf = model_dir / sub
    if not urdf.is_file():
        raise ModelDefinitionError(f"robot {name!r}: example-robot-data names {urdf}, which does not exist; "
                                   f"reinstall example-robot-data")
    # its URIs are package://example-robot-data/robots/...: share/ holds the package; older ones name the
    # description folders directly (package://ur_description/...), which the robots folder holds
    return RobotDescription(name, urdf, (model_dir.parent.parent, model_dir))
