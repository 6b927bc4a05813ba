"""validate_surface / surface_problems / require_closed_manifold on closed, open and broken surfaces."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from modaldef.errors import MeshError
from modaldef.mesh.shapes import make_shape
from modaldef.mesh.surface import require_closed_manifold, surface_problems, validate_surface
from modaldef.mesh.types import SurfaceMesh


@pytest.fixture(scope="module")
def blob() -> SurfaceMesh:
    return make_shape("blob:0.6:2")  # 162 vertices, 320 faces


def _surf(vertices, faces, source="x.obj") -> SurfaceMesh:
    return SurfaceMesh(np.asarray(vertices, float), np.asarray(faces), source=source)


def test_closed_blob_has_no_problems(blob):
    assert surface_problems(blob) == []
    require_closed_manifold(blob)
    s = validate_surface(blob)
    assert s.extra["n_degenerate_faces"] == 0
    assert s.vertices.dtype == np.float64 and s.faces.dtype == np.int64
    assert trimesh.Trimesh(blob.vertices, blob.faces, process=False).is_watertight  # agrees with trimesh


def test_two_closed_components_are_fine(blob):
    far = blob.vertices + [5.0, 0, 0]
    two = _surf(np.vstack([blob.vertices, far]), np.vstack([blob.faces, blob.faces + len(blob.vertices)]))
    assert surface_problems(two) == []


def test_open_surface_counts_boundary_edges_and_suggests_embed(blob):
    opened = _surf(blob.vertices, blob.faces[1:])  # one triangle missing: 3 boundary edges
    assert surface_problems(opened) == ["open (3 boundary edges)"]
    with pytest.raises(MeshError) as exc:
        require_closed_manifold(opened)
    msg = str(exc.value)
    assert msg == ("surface 'x.obj' is open (3 boundary edges): it cannot be tetrahedralized as a solid; "
                   "use --embed to put it in a lattice instead")


def test_open_component_beside_a_closed_one(blob):
    n = len(blob.vertices)
    two = _surf(np.vstack([blob.vertices, blob.vertices + 5.0]),
                np.vstack([blob.faces, blob.faces[2:] + n]))  # the copy misses 2 faces
    problems = surface_problems(two)
    assert len(problems) == 1 and problems[0].startswith("open (") and "in 1 of 2 components" in problems[0]


def test_non_manifold_edge(blob):
    # a fin: one extra triangle on an existing edge -> that edge has 3 faces, the fin's other 2 are open
    a, b = blob.faces[0, 0], blob.faces[0, 1]
    verts = np.vstack([blob.vertices, [[2.0, 2.0, 2.0]]])
    fin = _surf(verts, np.vstack([blob.faces, [[a, b, len(blob.vertices)]]]))
    problems = surface_problems(fin)
    assert "open (2 boundary edges)" in problems
    assert "non-manifold (1 edge shared by more than two faces)" in problems
    with pytest.raises(MeshError, match=r"is open \(2 boundary edges\) and non-manifold \(1 edge .*--embed"):
        require_closed_manifold(fin)


def test_inconsistent_winding(blob):
    faces = blob.faces.copy()
    faces[0] = faces[0, [0, 2, 1]]  # flip one face: its 3 edges disagree with the neighbours
    problems = surface_problems(_surf(blob.vertices, faces))
    assert problems == ["inconsistently wound (3 edges where neighbouring faces disagree on orientation)"]


def test_polygon_soup_is_open():
    t = trimesh.creation.icosahedron()
    soup = _surf(t.vertices[t.faces].reshape(-1, 3), np.arange(60).reshape(20, 3))
    assert surface_problems(soup) == ["open (60 boundary edges in all 20 components)"]


def test_degenerate_faces_allowed_and_counted(blob):
    verts = np.vstack([blob.vertices, blob.vertices[:1]])  # a duplicate of vertex 0
    faces = np.vstack([blob.faces, [[0, 1, 0], [0, len(blob.vertices), 1]]])  # zero area, two ways
    s = validate_surface(_surf(verts, faces))
    assert s.extra["n_degenerate_faces"] == 2


def test_validate_surface_errors():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    f = np.array([[0, 1, 2], [0, 1, 3]])
    with pytest.raises(MeshError, match="empty"):
        validate_surface(_surf(np.zeros((0, 3)), np.zeros((0, 3), int)))
    with pytest.raises(MeshError, match=r"faces have shape \(1, 4\) \(4 corners each\).*triangulate"):
        validate_surface(_surf(v, [[0, 1, 2, 3]]))
    bad = v.copy()
    bad[2, 0] = np.nan
    with pytest.raises(MeshError, match=r"x\.obj': vertices 2 have NaN"):
        validate_surface(_surf(bad, f))
    with pytest.raises(MeshError, match=r"faces 1 use vertex indices outside 0\.\.3"):
        validate_surface(_surf(v, [[0, 1, 2], [0, 1, 4]]))
    with pytest.raises(MeshError, match=r"vertices have shape \(4, 2\)"):
        validate_surface(_surf(v[:, :2], f))
