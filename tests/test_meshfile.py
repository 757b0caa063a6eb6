"""Meshes from model files (``generator = {type = "file"}``, renderconf/model/meshfile.py):
a tiny OBJ, PLY and glTF written here by hand resolve to exactly the vertices, normals and
winding written, for the reference's scene and for the job file; bad files are refused at
load time with file, key and what was expected; the content key follows the file's bytes;
the library's model cases find their files."""

from __future__ import annotations

import base64
import json
import pickle
import struct
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from renderconf.cli import cli
from renderconf.model import meshfile
from renderconf.model.case import CaseError, MeshFile, load_case, parse_case, parse_toml
from renderconf.model.library import find_entries, library_root
from renderconf.model.scene import resolve, scene_to_job

CASE = """\
[case]
id = "test.meshfile.case"
title = "A model file"
stage = "shading"
why = "Loads a model file."
checks = ["color"]

[output]
width = 8
height = 8

[camera]
type = "orthographic"
left = -2.0
right = 2.0
bottom = -2.0
top = 2.0
near = 0.5
far = 10.0
eye = [0.0, 0.0, 5.0]

[shading]
model = "lambert"

[[mesh]]
generator = {{type = "file", path = "{path}", color = [0.25, 0.5, 0.75]}}
"""

#: The model every format writes: four vertices, two triangles, the second written CW
#: (its indices in the order given must survive: no re-orientation).
POSITIONS = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.5]]
NORMALS = [[0.0, 0.0, 1.0], [0.0, 0.6, 0.8], [0.6, 0.0, 0.8], [0.0, 0.0, 1.0]]
TRIANGLES = [[0, 1, 2], [1, 2, 3]]

OBJ = """\
# two triangles, the second clockwise
v 0 0 0
v 1 0 0
v 0 1 0
v 1 1 0.5
vn 0 0 1
vn 0 0.6 0.8
vn 0.6 0 0.8
vn 0 0 1
f 1//1 2//2 3//3
f 2//2 3//3 4//4
"""

PLY = """\
ply
format ascii 1.0
element vertex 4
property double x
property double y
property double z
property double nx
property double ny
property double nz
element face 2
property list uchar int vertex_indices
end_header
0 0 0 0 0 1
1 0 0 0 0.6 0.8
0 1 0 0.6 0 0.8
1 1 0.5 0 0 1
3 0 1 2
3 1 2 3
"""


def gltf(translation: list[float] | None = None, scale: list[float] | None = None) -> str:
    """A minimal glTF 2.0 file: one buffer (base64 data URI) holding float32 POSITION and
    NORMAL and uint16 indices, one mesh, one node (optionally translated and scaled)."""
    pos = struct.pack("<12f", *np.ravel(POSITIONS))
    nrm = struct.pack("<12f", *np.ravel(NORMALS))
    idx = struct.pack("<6H", *np.ravel(TRIANGLES))
    data = pos + nrm + idx
    node: dict[str, object] = {"mesh": 0}
    if translation is not None:
        node["translation"] = translation
    if scale is not None:
        node["scale"] = scale
    doc = {
        "asset": {"version": "2.0"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [node],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1},
                                    "indices": 2, "mode": 4}]}],
        "buffers": [{"byteLength": len(data), "uri": "data:application/octet-stream;base64,"
                     + base64.b64encode(data).decode()}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": 48},
                        {"buffer": 0, "byteOffset": 48, "byteLength": 48},
                        {"buffer": 0, "byteOffset": 96, "byteLength": 12}],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3",
             "min": [0, 0, 0], "max": [1, 1, 0.5]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC3"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"},
        ],
    }
    return json.dumps(doc)


def write_case(folder: Path, model_name: str, model_text: str | bytes) -> Path:
    """A case file in ``folder`` whose mesh reads ``model_name`` (written beside it)."""
    model = folder / model_name
    if isinstance(model_text, bytes):
        model.write_bytes(model_text)
    else:
        model.write_text(model_text)
    case = folder / "case.toml"
    case.write_text(CASE.format(path=model_name))
    return case


def assert_resolves_to(case_file: Path, positions: np.ndarray, normals: np.ndarray) -> None:
    """The reference's draw and the job's draw hold exactly ``positions``, ``normals`` and
    :data:`TRIANGLES` (in the order written), every vertex of the generator's colour."""
    scene = resolve(load_case(case_file))
    draw = scene.draws[0]
    np.testing.assert_array_equal(draw.positions, np.c_[positions, np.ones(len(positions))])
    np.testing.assert_array_equal(draw.normals, normals)
    np.testing.assert_array_equal(draw.indices, TRIANGLES)
    np.testing.assert_array_equal(draw.colors, np.tile([0.25, 0.5, 0.75, 1.0], (4, 1)))
    job = scene_to_job(scene)["draws"][0]
    assert job["positions"] == draw.positions.tolist()
    assert job["normals"] == draw.normals.tolist()
    assert job["indices"] == TRIANGLES


def test_obj_resolves_to_the_triangles_and_normals_written(tmp_path: Path) -> None:
    assert_resolves_to(write_case(tmp_path, "quad.obj", OBJ), np.array(POSITIONS),
                       np.array(NORMALS))


def test_ply_resolves_to_the_triangles_and_normals_written(tmp_path: Path) -> None:
    assert_resolves_to(write_case(tmp_path, "quad.ply", PLY), np.array(POSITIONS),
                       np.array(NORMALS))


def test_gltf_resolves_to_the_float32_values_written(tmp_path: Path) -> None:
    f32 = np.float32
    assert_resolves_to(write_case(tmp_path, "quad.gltf", gltf()),
                       np.array(POSITIONS, dtype=f32).astype(float),
                       np.array(NORMALS, dtype=f32).astype(float))


def test_gltf_node_transform_places_positions_and_normals(tmp_path: Path) -> None:
    """A node's scale s and translation t: p' = s∘p + t, n' = normalize(n / s) (the normal
    matrix of diag(s) is diag(1/s)); (0.6, 0, 0.8) under s = (2, 1, 1) is (0.3, 0, 0.8)/|·|."""
    case = write_case(tmp_path, "quad.gltf", gltf([1.0, 2.0, 3.0], [2.0, 1.0, 1.0]))
    draw = resolve(load_case(case)).draws[0]
    p = np.array(POSITIONS, dtype=np.float32).astype(float)
    np.testing.assert_allclose(draw.positions[:, :3], p * [2, 1, 1] + [1, 2, 3], atol=1e-12)
    expected = np.array([0.3, 0.0, 0.8]) / np.hypot(0.3, 0.8)
    np.testing.assert_allclose(draw.normals[2], expected, atol=1e-7)
    np.testing.assert_array_equal(draw.indices, TRIANGLES)


def test_a_file_without_normals_gets_angle_weighted_vertex_normals(tmp_path: Path) -> None:
    """Without ``vn``: the normalised angle-weighted mean of the faces' normals. A vertex of
    one face gets that face's normal; vertex 1, shared by a face of normal +z (angle 45°)
    and by the CCW face (1, 3, 2) of normal (-1, -1, 2)/√6 (angle acos(√0.4) ≈ 50.77°
    between its edges (0, 1, 0.5) and (-1, 1, 0)), gets normalize(π/4·z + acos(√0.4)·(-1, -1,
    2)/√6)."""
    obj = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0.5\nf 1 2 3\nf 2 4 3\n"
    case = write_case(tmp_path, "bare.obj", obj)
    gen = load_case(case).mesh[0].generator
    assert isinstance(gen, MeshFile) and not gen.data.normals_from_file
    normals = resolve(load_case(case)).draws[0].normals
    np.testing.assert_allclose(normals[0], [0, 0, 1], atol=1e-12)
    tilted = np.array([-1.0, -1.0, 2.0]) / np.sqrt(6)
    mean = np.pi / 4 * np.array([0, 0, 1.0]) + np.arccos(np.sqrt(0.4)) * tilted
    np.testing.assert_allclose(normals[1], mean / np.linalg.norm(mean), atol=1e-12)
    np.testing.assert_allclose(normals[3], tilted, atol=1e-12)


@pytest.mark.parametrize("normals", [((-0.6, 0.0, 0.8), (0.6, 0.0, 0.8)),
                                     ((0.0, 0.0, 1.0), (0.0, 0.0, 1.0))])
def test_duplicated_vertices_are_kept(tmp_path: Path,
                                      normals: tuple[tuple[float, ...], ...]) -> None:
    """Two faces meeting along the edge x = 0, each with its own copies of the edge's
    vertices: six vertices, as written, not four, whether the copies' normals differ (a
    sharp edge: merging would average them) or are equal (merging would still change the
    vertex list the file gives)."""
    a, b = normals
    obj = ("v 0 0 0\nv 0 1 0\nv -1 0 1\nv 0 0 0\nv 1 0 1\nv 0 1 0\n"
           f"vn {a[0]} {a[1]} {a[2]}\nvn {b[0]} {b[1]} {b[2]}\n"
           "f 1//1 3//1 2//1\nf 4//2 6//2 5//2\n")
    draw = resolve(load_case(write_case(tmp_path, "fold.obj", obj))).draws[0]
    assert len(draw.positions) == 6
    np.testing.assert_array_equal(draw.indices, [[0, 2, 1], [3, 5, 4]])
    np.testing.assert_array_equal(draw.normals, [a] * 3 + [b] * 3)


def test_the_arrays_are_read_only_and_survive_pickling(tmp_path: Path) -> None:
    case = load_case(write_case(tmp_path, "quad.obj", OBJ))
    gen = case.mesh[0].generator
    assert isinstance(gen, MeshFile)
    with pytest.raises(ValueError):
        gen.data.positions[0, 0] = 5.0
    again = pickle.loads(pickle.dumps(case))
    assert again.content_key == case.content_key
    np.testing.assert_array_equal(resolve(again).draws[0].positions,
                                  resolve(case).draws[0].positions)


def test_the_content_key_follows_the_model_files_bytes(tmp_path: Path) -> None:
    case = write_case(tmp_path, "quad.obj", OBJ)
    first = load_case(case).content_key
    assert load_case(case).content_key == first
    (tmp_path / "quad.obj").write_text(OBJ.replace("v 1 1 0.5", "v 1 1 0.25"))
    assert load_case(case).content_key != first


def bad(tmp_path: Path, name: str) -> tuple[Path, str]:
    """A case reading ``name`` in ``tmp_path``, and the key its errors name."""
    case = tmp_path / "case.toml"
    case.write_text(CASE.format(path=name))
    return case, "mesh[0].generator.path"


PLY_POINTS = """\
ply
format ascii 1.0
element vertex 3
property float x
property float y
property float z
end_header
0 0 0
1 0 0
0 1 0
"""


@pytest.mark.parametrize(("name", "content", "expected"), [
    ("missing.obj", None, "expected an existing model file"),
    ("model.stl", "solid x\nendsolid x\n", "expected a file ending in .obj, .ply, .gltf, .glb"),
    ("noise.ply", b"\x00\x01not a ply at all\xff" * 8, "expected a valid PLY file"),
    ("points.ply", PLY_POINTS, "expected triangles"),
    ("broken.gltf", "{\"asset\": ", "expected a valid GLTF file"),
])
def test_bad_model_files_are_refused_at_load_time(tmp_path: Path, name: str,
                                                   content: str | bytes | None,
                                                   expected: str) -> None:
    case, key = bad(tmp_path, name)
    if isinstance(content, bytes):
        (tmp_path / name).write_bytes(content)
    elif content is not None:
        (tmp_path / name).write_text(content)
    with pytest.raises(CaseError) as info:
        load_case(case)
    message = info.value.describe()
    assert message.startswith(f"{case}: {key}: "), message
    assert expected in message
    assert "Traceback" not in message


def test_an_empty_obj_says_it_has_no_triangles(tmp_path: Path) -> None:
    case, _ = bad(tmp_path, "empty.obj")
    (tmp_path / "empty.obj").write_text("# nothing\n")
    with pytest.raises(CaseError, match=r"generator\.path: expected (triangles|at least one)"):
        load_case(case)


def test_a_too_large_model_file_is_refused(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    case = write_case(tmp_path, "quad.obj", OBJ)
    monkeypatch.setattr(meshfile, "MAX_BYTES", 16)
    with pytest.raises(CaseError, match=r"generator\.path: expected a model file of at most "
                                        r"16 bytes, got \d+"):
        load_case(case)


def test_too_many_triangles_are_refused(tmp_path: Path,
                                        monkeypatch: pytest.MonkeyPatch) -> None:
    case = write_case(tmp_path, "quad.obj", OBJ)
    monkeypatch.setattr(meshfile, "MAX_TRIANGLES", 1)
    with pytest.raises(CaseError, match=r"expected at most 1 triangles, got 2"):
        load_case(case)


def test_a_relative_path_needs_a_case_file(tmp_path: Path) -> None:
    write_case(tmp_path, "quad.obj", OBJ)
    data = parse_toml(CASE.format(path="quad.obj"))
    with pytest.raises(CaseError, match=r"^<case>: mesh\[0\]\.generator\.path: expected an "
                                        r"absolute path, or a case read from a file"):
        parse_case(data)
    absolute = parse_toml(CASE.format(path=(tmp_path / "quad.obj").as_posix()))
    assert len(resolve(parse_case(absolute)).draws[0].positions) == 4


def test_a_file_generator_makes_its_own_normals_and_indices(tmp_path: Path) -> None:
    text = CASE.format(path="quad.obj").replace(
        "generator =", "normals = [[0.0, 0.0, 1.0]]\ngenerator =")
    write_case(tmp_path, "quad.obj", OBJ)
    (tmp_path / "case.toml").write_text(text)
    with pytest.raises(CaseError, match=r"mesh\[0\]: expected no 'normals' with a generator"):
        load_case(tmp_path / "case.toml")


def test_cli_refuses_a_missing_model_with_exit_2(tmp_path: Path) -> None:
    case, _ = bad(tmp_path, "missing.obj")
    result = CliRunner().invoke(cli, ["show", str(case)])
    assert result.exit_code == 2, result.output
    assert "mesh[0].generator.path: expected an existing model file" in result.output
    assert "Traceback" not in result.output


def test_library_model_cases_read_packaged_models() -> None:
    """Every library case that reads a model file finds it inside the installed
    ``renderconf.cases`` package, and one model of each format is used."""
    suffixes = set()
    for entry in find_entries(["*.mesh_file.*"]):
        for mesh in entry.case.mesh:
            gen = mesh.generator
            assert isinstance(gen, MeshFile)
            model = (Path(entry.source).parent / gen.path).resolve()
            assert model.is_relative_to(Path(str(library_root())).resolve())
            suffixes.add(model.suffix)
            assert len(gen.data.indices) > 0
    assert suffixes == {".obj", ".ply", ".glb"}
