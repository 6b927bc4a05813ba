"""Texture coordinates: read per face corner from a textured OBJ (Spot), kept in the model file,
and exported as glTF TEXCOORD_0 with the vertices split at the texture's seams only."""
from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

import modaldef
from modaldef.export.gltf import write_model_gltf
from modaldef.mesh.io import read_mesh

from .conftest import assert_valid, validate
from .gltf_read import Gltf

F32 = 2.0 ** -24


@pytest.fixture(scope="module")
def spot_path():
    with resources.as_file(resources.files("modaldef.gallery") / "data" / "spot.obj") as p:
        yield p


def _obj_corners(path):
    """(n_faces, 3, 2) the OBJ's own vt per face corner, parsed here independently (triangles)."""
    vt, out = [], []
    for line in open(path):
        if line.startswith("vt "):
            vt.append([float(x) for x in line.split()[1:3]])
        elif line.startswith("f "):
            out.append([vt[int(t.split("/")[1]) - 1] for t in line.split()[1:]])
    return np.array(out)


def test_obj_texture_coordinates_per_corner(spot_path):
    m = read_mesh(spot_path)
    uv = m.extra["face_uv"]
    want = _obj_corners(spot_path)
    assert uv.shape == (len(m.faces), 3, 2) == want.shape
    np.testing.assert_array_equal(uv[..., 0], want[..., 0])
    np.testing.assert_array_equal(uv[..., 1], 1.0 - want[..., 1])     # glTF: v from the image's top


def test_a_textured_model_keeps_and_exports_its_uvs(tmp_path, spot_path):
    model = modaldef.precompute(str(spot_path), embed=True, lattice=5, modes=6, output=tmp_path / "spot.npz")
    loaded = modaldef.load(tmp_path / "spot.npz")
    np.testing.assert_array_equal(loaded.render_face_uv, model.render_face_uv)
    out = write_model_gltf(tmp_path / "spot.glb", loaded)
    # no errors or warnings; one info: the coordinates are there for the user's own texture (the
    # model carries no image, so no material uses them) -- the README says so
    (rep,) = validate(out)
    assert (rep["errors"], rep["warnings"], rep["hints"]) == (0, 0, 0), rep["messages"]
    assert [(m["code"], m["pointer"]) for m in rep["messages"]] == [
        ("UNUSED_OBJECT", "/meshes/0/primitives/0/attributes/TEXCOORD_0")]
    g = Gltf(out)
    prim = g.doc["meshes"][0]["primitives"][0]
    P, F, T = g.mesh_arrays()
    uv = g.accessor(prim["attributes"]["TEXCOORD_0"])
    src = np.array(g.doc["meshes"][0]["extras"]["modaldef"]["render_vertex"])
    # every glTF vertex is a render vertex, at its place, with its mode rows ...
    np.testing.assert_array_equal(P, loaded.render_vertices[src].astype(np.float32))
    B = loaded.render_basis(np.float64).reshape(loaded.n_render_vertices, 3, -1)[src]   # (n', 3, k)
    got = np.moveaxis(T, 0, 2).astype(np.float64)
    assert np.all(np.abs(got - B) <= F32 * np.abs(B) + 1e-300)
    # ... the faces are the render faces, and each corner carries its own texture coordinates
    np.testing.assert_array_equal(src[F], loaded.render_faces)
    np.testing.assert_array_equal(uv[F], loaded.render_face_uv.astype(np.float32))
    # split only at seams: Spot's 2,930 positions and 3,225 texture coordinates make 3,225 corners' kinds
    assert loaded.n_render_vertices < len(P) <= len(np.unique(_obj_corners(spot_path).reshape(-1, 2), axis=0)) + \
        loaded.n_render_vertices


def test_untextured_models_have_no_uvs(tmp_path, beam):
    assert beam.render_face_uv is None
    path = write_model_gltf(tmp_path / "b.glb", beam)
    assert_valid(path)
    g = Gltf(path)
    assert "TEXCOORD_0" not in g.doc["meshes"][0]["primitives"][0]["attributes"]
