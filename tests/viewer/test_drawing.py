"""Drawing helpers: tet edges, colours, normals and the coloured GLB (read back with trimesh)."""
from __future__ import annotations

import io

import numpy as np
import trimesh

from modaldef.viewer.drawing import colormap, coloured_mesh_glb, tet_edges, vertex_normals


def test_tet_edges_of_one_and_two_tets():
    assert len(tet_edges(np.array([[0, 1, 2, 3]]))) == 6
    assert len(tet_edges(np.array([[0, 1, 2, 3], [1, 2, 3, 4]]))) == 9   # they share a face (3 edges)


def test_colormap_ends_and_clipping():
    c = colormap(np.array([0.0, 1.0, 5.0, -1.0]), vmax=1.0)
    assert c.dtype == np.uint8 and c.shape == (4, 3)
    assert c[0, 2] > c[0, 0] and c[1, 0] > c[1, 2]   # blue at 0, red at vmax
    np.testing.assert_array_equal(c[2], c[1])
    np.testing.assert_array_equal(c[3], c[0])


def test_vertex_normals_of_a_flat_square_point_up():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    n = vertex_normals(v, np.array([[0, 1, 2], [0, 2, 3]]))
    np.testing.assert_allclose(n, np.tile([0, 0, 1.0], (4, 1)), atol=1e-6)


def test_glb_round_trips_through_trimesh(blob_model):
    v, f = blob_model.render_vertices, blob_model.render_faces
    col = colormap(np.linalg.norm(v, axis=1), 0.3)
    glb = coloured_mesh_glb(v, f, col)
    assert glb[:4] == b"glTF" and len(glb) % 4 == 0
    scene = trimesh.load(io.BytesIO(glb), file_type="glb", process=False)
    mesh = next(iter(scene.geometry.values()))
    np.testing.assert_allclose(mesh.vertices, v, atol=1e-6)
    np.testing.assert_array_equal(mesh.faces, f)
    colours = np.asarray(mesh.visual.vertex_attributes["color"])   # with a material, trimesh keeps them here
    np.testing.assert_array_equal(colours[:, :3], col)
    np.testing.assert_allclose(np.linalg.norm(mesh.vertex_normals, axis=1), 1.0, atol=1e-5)
