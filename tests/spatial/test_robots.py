"""symbolic.spatial.robots: find_robot (example-robot-data by name) and package:// resolution, tested on the zoo's
URDF texts with a stand-in for example-robot-data (the tests do not need the package)."""

from __future__ import annotations

import shutil
import sys
import types
from pathlib import Path

import pytest

from symbolic.models import ModelDefinitionError
from symbolic.spatial.robots import find_robot, resolve_package_uris, robot_names
from symbolic.spatial.urdf import load_chain

ZOO = Path(__file__).parent / "data" / "zoo"


@pytest.fixture
def fake_erd(tmp_path, monkeypatch):
    """An installed example-robot-data as its wheel lays it out: share/example-robot-data/robots/<pkg>/urdf/."""
    robots = tmp_path / "share" / "example-robot-data" / "robots"
    (robots / "ur_description" / "urdf").mkdir(parents=True)
    shutil.copy(ZOO / "ur3_robot.urdf", robots / "ur_description" / "urdf" / "ur3_robot.urdf")

    class RobotLoader:
        path, urdf_filename, urdf_subpath, model_path, sdf_filename = "", "", "robots", None, ""

    class UR3Loader(RobotLoader):
        path, urdf_filename, urdf_subpath = "ur_description", "ur3_robot.urdf", "urdf"

    class SdfOnly(RobotLoader):
        path, sdf_filename = "x_description", "x.sdf"

    def getModelPath(subpath, verbose=False):  # noqa: N802 (example-robot-data's name)
        assert (robots / subpath).exists(), subpath
        return str(robots)

    mod = types.SimpleNamespace(ROBOTS={"ur3": UR3Loader, "sdf_only": SdfOnly}, getModelPath=getModelPath)
    monkeypatch.setitem(sys.modules, "example_robot_data", mod)
    return tmp_path / "share"


def test_find_robot_gives_the_urdf_and_resolves_its_package_uris(fake_erd):
    r = find_robot("ur3")
    assert r.urdf == fake_erd / "example-robot-data" / "robots" / "ur_description" / "urdf" / "ur3_robot.urdf"
    assert fake_erd in r.package_dirs
    text = r.text()
    assert "package://" in r.urdf.read_text() and "package://" not in text
    mesh = str(fake_erd / "example-robot-data" / "robots" / "ur_description" / "meshes" / "ur3" / "visual" / "base.dae")
    assert mesh in text
    assert len(load_chain(text, "base_link", "tool0", robot="ur3").bodies) == 6
    assert robot_names() == ["ur3"]


def test_find_robot_unknown_name_suggests_the_closest(fake_erd):
    with pytest.raises(ModelDefinitionError, match=r"robot 'ur33' is not in example-robot-data; did you mean 'ur3'"):
        find_robot("ur33")
    with pytest.raises(ModelDefinitionError, match=r"robot 'sdf_only': .*SDF only \(x.sdf\); urdf_arm needs a URDF"):
        find_robot("sdf_only")


def test_find_robot_without_example_robot_data_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "example_robot_data", None)  # import raises ImportError
    with pytest.raises(ModelDefinitionError, match=r"needs example-robot-data, which is not installed .*"
                                                   r"pip install 'compliant-codegen\[robots\]'"):
        find_robot("ur3")


def test_resolve_package_uris_first_folder_holding_the_package(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    (b / "example-robot-data").mkdir(parents=True)
    a.mkdir()
    text = (ZOO / "ur5_robot.urdf").read_text()
    out = resolve_package_uris(text, [a, b], robot="ur5")
    assert "package://" not in out and out.count(str(b / "example-robot-data" / "robots")) == text.count("package://")
    (a / "example-robot-data").mkdir()
    assert str(b) not in resolve_package_uris(text, [a, b])  # the first folder that holds it wins
    assert resolve_package_uris("<robot name='x'/>", []) == "<robot name='x'/>"  # nothing to resolve


def test_resolve_package_uris_unknown_package_is_a_clear_error(tmp_path):
    with pytest.raises(ModelDefinitionError, match=r"ur5: package://example-robot-data/robots/ur_description/meshes"
                                                   r".* names the package 'example-robot-data', which none of the "
                                                   r"package folders .* holds; pass the folder"):
        resolve_package_uris((ZOO / "ur5_robot.urdf").read_text(), [tmp_path], robot="ur5")
