"""The inputs the fuzzing found that broke a reader (each raised a non-modaldef exception before)."""
from __future__ import annotations

import numpy as np
import pytest

from modaldef.errors import MeshError, OptionError
from modaldef.fem.fixed import read_node_ids
from modaldef.fem.materials import read_materials_toml, tet_materials
from modaldef.mesh.io import read_mesh
from modaldef.runtime.scenefile import check_scene, read_scene

_NODES = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
_TETS = np.array([[0, 1, 2, 3]])


def test_obj_vertex_with_one_coordinate(tmp_path):
    p = tmp_path / "m.obj"
    p.write_text("v -0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 3 4\nf 1 4 2\nf 2 4 3\n")
    with pytest.raises(MeshError, match="3 \\(x, y, z\\)"):  # was a SurfaceMesh with (n, 1) vertices
        read_mesh(p)


@pytest.mark.parametrize("text", [b"\x80dt = 1\n", "dt = 0.001\nground = 3\n[[body]]\nshape = 'box'\n",
                                  "ground = [1, 2]\n[[body]]\nshape = 'box'\n", "camera = [1]\n[[body]]\nshape = 'box'\n",
                                  "body = 5\n", "[[body]]\nshape = 'box'\n[[pin]]\nbody = 0\npoint = [0, 0, 0]\n"
                                  "[[drag]]\nbody = 0\npoint = [0, 0, 0]\npath = 3\n", "video = 'big'\n[[body]]\nshape = 'b'\n"])
def test_scene_tables_of_the_wrong_type(tmp_path, text):
    p = tmp_path / "s.toml"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(OptionError):  # was UnicodeDecodeError / TypeError / AttributeError
        read_scene(p)


def test_scene_dict_that_is_not_a_dict():
    with pytest.raises(OptionError):
        check_scene([1, 2])


@pytest.mark.parametrize("text", [b"\xff", "[default]\nyoung = 'soft'\n", "[default]\npoisson = 1e400\n",
                                  "[default]\ndensity = -1\n", "region = 5\n",
                                  "[[region]]\ntag = 1.5\n", "[[region]]\nbox = 5\n", "[[region]]\nbox = [0, 0, 0, 1, 1, nan]\n",
                                  "[[region]]\ntag = 1\nyoung = true\n", "default = [1]\n", "[default]\nE = 1\n"])
def test_materials_values_of_the_wrong_type(tmp_path, text):
    p = tmp_path / "m.toml"
    p.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(OptionError):  # was UnicodeDecodeError / TypeError / ValueError
        spec = read_materials_toml(p)
        tet_materials(_NODES, _TETS, young=1e6, poisson=0.4, density=1000.0, regions=np.array([1]), spec=spec)


def test_materials_dict_spec_is_checked():
    with pytest.raises(OptionError):
        tet_materials(_NODES, _TETS, young=1e6, poisson=0.4, density=1000.0, spec={"default": {"young": "x"}})


@pytest.mark.parametrize("text", [b"1 2 99999999999999999999999\n", b"\xff\xfe0 1\n"])
def test_fix_nodes_unreadable_ids(tmp_path, text):
    p = tmp_path / "ids.txt"
    p.write_bytes(text)
    with pytest.raises(OptionError):  # was OverflowError / UnicodeDecodeError
        read_node_ids(p, 10)


def test_a_key_with_a_newline_is_named_on_one_line(tmp_path):
    """Found by the scene fuzzer: a TOML key holding a newline made a two-line error message."""
    from modaldef.errors import OptionError
    from modaldef.runtime.scenefile import read_scene

    p = tmp_path / "s.toml"
    p.write_text('[[ground]]\n"\\n" = 0\n[[body]]\nshape = "box:1,1,1:1,1,1"\n')
    with pytest.raises(OptionError) as e:
        read_scene(p)
    assert "\n" not in str(e.value) and "\\n" in str(e.value) and "not a known key" in str(e.value)
