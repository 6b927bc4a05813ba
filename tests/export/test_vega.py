"""Vega FEM modal matrices: the .U byte layout, a model's modes round-tripping through .U/.eig to
1e-12, Vega-style files with rigid modes and text eigenvalues, and clear errors for files that do
not fit the model."""
from __future__ import annotations

import struct

import numpy as np
import pytest

import modaldef
from modaldef.cli.main import main
from modaldef.errors import ModelFileError
from modaldef.export.vega import matrix_bytes, read_vega_modes, write_vega_modes



def test_u_layout_is_vega_matrix_io(tmp_path, beam):
    path = write_vega_modes(tmp_path / "beam.U", beam)
    data = path.read_bytes()
    m, r = struct.unpack_from("<ii", data, 0)
    assert (m, r) == (3 * beam.n_nodes, beam.n_modes) and len(data) == 8 + 8 * m * r
    # column-major: entry (i, j) at 8 + 8 (j m + i)
    for i, j in ((0, 0), (1, 0), (m - 1, 0), (5, 3), (m - 1, r - 1)):
        assert struct.unpack_from("<d", data, 8 + 8 * (j * m + i))[0] == beam.modes[i, j]
    eig = (tmp_path / "beam.eig").read_bytes()
    assert struct.unpack_from("<ii", eig, 0) == (r, 1)
    assert np.array_equal(np.frombuffer(eig, "<f8", offset=8), beam.eigenvalues)


@pytest.mark.parametrize("name", ["beam", "box"])
def test_round_trip(request, tmp_path, name):
    model = request.getfixturevalue(name)
    back = read_vega_modes(model, write_vega_modes(tmp_path / f"{name}.U", model))
    assert np.abs(back.modes - model.modes).max() <= 1e-12 * np.abs(model.modes).max()
    assert np.abs(back.eigenvalues - model.eigenvalues).max() <= 1e-12 * model.eigenvalues.max()
    np.testing.assert_allclose(back.residuals, model.residuals, rtol=1e-3, atol=1e-12)
    # the result is a model like any other: it saves, and loads through every file check
    again = modaldef.load(back.save(tmp_path / f"{name}_back.npz"))
    assert np.array_equal(again.modes, back.modes) and again.meta["modes_from"]["format"] == "vega"


def test_vega_users_bring_their_own_modes(tmp_path, box):
    """A Vega-style free-body file: 6 rigid modes first (eigenvalue ~0), 14 elastic modes, eigenvalues as
    text, columns out of order: the model gets the 14 elastic modes, ascending."""
    more = modaldef.precompute("box:0.4,0.2,0.2:4,2,2", modes=14, young=2e5)
    assert more.n_nodes == box.n_nodes
    perm = np.r_[np.arange(7, 14), np.arange(7)][::-1]
    U = np.hstack([more.rigid_modes, more.modes[:, perm]])
    lam = np.r_[np.full(6, 1e-11), more.eigenvalues[perm]]
    (tmp_path / "own.U").write_bytes(matrix_bytes(U))
    (tmp_path / "own.txt").write_text("\n".join(repr(float(v)) for v in lam) + "\n")
    got = read_vega_modes(box, tmp_path / "own.U", tmp_path / "own.txt")
    # the same modes with their frequencies [Hz] instead
    (tmp_path / "own.freq").write_text(" ".join(repr(float(v)) for v in np.sqrt(lam) / (2 * np.pi)))
    by_freq = read_vega_modes(box, tmp_path / "own.U", frequencies_path=tmp_path / "own.freq")
    np.testing.assert_allclose(by_freq.eigenvalues, more.eigenvalues, rtol=1e-13)
    assert np.array_equal(by_freq.modes, more.modes)
    assert got.n_modes == 14 and box.n_modes == 8
    assert np.array_equal(got.eigenvalues, more.eigenvalues)
    assert np.array_equal(got.modes, more.modes)
    assert got.meta["modes_from"]["dropped_rigid"] == 6
    assert got.residuals.max() < 1e-6


def test_files_that_do_not_fit(tmp_path, beam, box):
    u = write_vega_modes(tmp_path / "box.U", box)
    with pytest.raises(ModelFileError, match=rf"has {3 * box.n_nodes} rows; this model's mesh has {beam.n_nodes} nodes"):
        read_vega_modes(beam, u)
    (tmp_path / "cut.U").write_bytes(u.read_bytes()[:-8])
    with pytest.raises(ModelFileError, match="not a Vega binary matrix file, or truncated"):
        read_vega_modes(box, tmp_path / "cut.U", tmp_path / "box.eig")
    (tmp_path / "x2.U").write_bytes(matrix_bytes(2 * box.modes))
    with pytest.raises(ModelFileError, match="not mass-normalized"):
        read_vega_modes(box, tmp_path / "x2.U", tmp_path / "box.eig")
    (tmp_path / "few.eig").write_text("1.0 2.0\n")
    with pytest.raises(ModelFileError, match="holds 2 eigenvalues for the 8 modes"):
        read_vega_modes(box, u, tmp_path / "few.eig")
    with pytest.raises(ModelFileError, match="cannot read the eigenvalue file"):
        read_vega_modes(box, u, tmp_path / "missing.eig")
    # modes of a free body do not vanish where the clamped beam is fixed
    free_beam = modaldef.precompute("beam:1,0.1,0.1:12", modes=12, young=2e5, poisson=0.4)
    (tmp_path / "free.U").write_bytes(matrix_bytes(free_beam.modes))
    (tmp_path / "free.eig").write_bytes(matrix_bytes(free_beam.eigenvalues))
    with pytest.raises(ModelFileError, match="move this model's fixed nodes"):
        read_vega_modes(beam, tmp_path / "free.U")


def test_cli_round_trip_and_errors(tmp_path, beam, capsys):
    model = beam.save(tmp_path / "beam.npz")
    assert main(["export", str(model), "-o", str(tmp_path / "beam.U"), "--modes", "7"]) == 0
    assert (tmp_path / "beam.eig").exists()
    assert main(["export", str(model), "--vega-modes", str(tmp_path / "beam.U"), "-o", str(tmp_path / "back.npz")]) == 0
    back = modaldef.load(tmp_path / "back.npz")
    assert back.n_modes == 7 and np.abs(back.modes - beam.modes[:, :7]).max() <= 1e-12 * np.abs(beam.modes).max()
    capsys.readouterr()
    for argv, msg in [(["-o", str(tmp_path / "x.npz")], "-o OUT.npz goes with --vega-modes"),
                      (["-o", str(tmp_path / "x.glb"), "--vega-modes", str(tmp_path / "beam.U")], "goes with --vega-modes"),
                      (["-o", str(tmp_path / "x.npz"), "--vega-modes", str(tmp_path / "nope.U")], "cannot read Vega modal matrix")]:
        assert main(["export", str(model), *argv]) == 2
        err = capsys.readouterr().err
        assert err.startswith("modaldef: error: ") and msg in err
    assert not (tmp_path / "x.npz").exists() and not (tmp_path / "x.glb").exists()


def test_rows_follow_the_veg_vertices(tmp_path):
    """A model precomputed from a .veg keeps its vertices in order, so row 3 i + c of the .U is
    coordinate c of the .veg's vertex i + 1 (Vega's 1-based numbering)."""
    from modaldef.mesh.shapes import box

    mesh = box(0.4, 0.2, 0.2, 4, 2, 2)
    perm = np.random.default_rng(7).permutation(mesh.n_nodes)        # not the shape's own order
    nodes, tets = mesh.nodes[perm], np.argsort(perm)[mesh.tets]
    lines = ["*VERTICES", f"{len(nodes)} 3 0 0"]
    lines += [f"{i + 1} " + " ".join(repr(float(v)) for v in p) for i, p in enumerate(nodes)]
    lines += ["*ELEMENTS", "TET", f"{len(tets)} 4 0"]
    lines += [f"{i + 1} " + " ".join(str(v + 1) for v in t) for i, t in enumerate(tets)]
    lines += ["*MATERIAL rubber", "ENU, 1000, 2e5, 0.4", "*REGION", "allElements, rubber"]
    (tmp_path / "box.veg").write_text("\n".join(lines) + "\n")
    model = modaldef.precompute(str(tmp_path / "box.veg"), modes=6)
    np.testing.assert_array_equal(model.rest_positions, nodes)
    U = read_vega_modes(model, write_vega_modes(tmp_path / "box.U", model)).modes
    # a unit modal coordinate moves vertex i by the .U's rows 3i..3i+2, as the model's modes do
    np.testing.assert_array_equal(U.reshape(len(nodes), 3, -1), model.modes.reshape(len(nodes), 3, -1))
    assert model.tet_young[0] == 2e5
