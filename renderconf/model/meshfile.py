"""Triangle meshes read from model files: OBJ, PLY and glTF (``.gltf``, ``.glb``).

A case's ``generator = {type = "file", path = "..."}`` (docs/cases.md) names such a file;
it is read once, when the case is loaded, into a :class:`MeshData`: object-space positions,
per-vertex normals and triangle indices, exactly as the file gives them (trimesh reads the
formats with ``process=False`` and ``maintain_order=True``, so no vertex is merged,
reordered or dropped and every triangle keeps the file's winding; a front face is CCW as
in GL 2.1 §2.13.1; a polygon of more vertices is split by trimesh, keeping its winding; a
glTF scene's meshes are joined, each placed by its node's world transform). Normals are
the file's (OBJ ``vn``, PLY ``nx ny nz``, glTF ``NORMAL``); for a file without them,
trimesh's vertex normals: per vertex, the normalised sum of the unit normals of the faces
around it, each weighted by the face's angle at the vertex. The SHA-256 of
every byte read (the file, and a ``.gltf`` file's external buffers) goes into the case's
content key, so a cached expectation never outlives a change of the model.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: The model formats, by file suffix, as trimesh names them.
FORMATS: dict[str, str] = {".obj": "obj", ".ply": "ply", ".gltf": "gltf", ".glb": "glb"}
#: The largest model file read (bytes) and the most triangles a model may have.
MAX_BYTES = 64 * 1024 * 1024
MAX_TRIANGLES = 2_000_000


class MeshFileError(ValueError):
    """A model file that cannot be used; the message reads ``path: expected ...``."""

    def __init__(self, what: str) -> None:
        super().__init__(f"path: {what}")


@dataclass(frozen=True, eq=False)
class MeshData:
    """A model file resolved: N×3 positions and normals (float64, object space), K×3
    triangle indices (int64, CCW front faces as in the file) and the SHA-256 of its bytes.
    The arrays are read-only."""

    positions: np.ndarray
    normals: np.ndarray
    indices: np.ndarray
    sha256: str
    #: whether the normals are the file's (else trimesh's angle-weighted vertex normals)
    normals_from_file: bool


def model_path(path: str, folder: Path | None) -> Path:
    """The file ``path`` names: as given when absolute, else relative to ``folder`` (the
    case file's folder); a relative path without a case file is refused."""
    given = Path(path)
    if given.is_absolute():
        return given
    if folder is None:
        raise MeshFileError(f"expected an absolute path, or a case read from a file (a "
                            f"relative path is relative to the case file's folder), got "
                            f"{path!r}")
    return folder / given


def read_bytes(file: Path) -> bytes:
    """The file's bytes, refused clearly when missing, unreadable or over :data:`MAX_BYTES`."""
    try:
        size = file.stat().st_size
        if size > MAX_BYTES:
            raise MeshFileError(f"expected a model file of at most {MAX_BYTES} bytes, got "
                                f"{size} ({file})")
        return file.read_bytes()
    except FileNotFoundError:
        raise MeshFileError(f"expected an existing model file, got {str(file)!r} (no such "
                            "file)") from None
    except (OSError, ValueError) as exc:
        if isinstance(exc, MeshFileError):
            raise
        what = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise MeshFileError(f"expected a readable model file, got {str(file)!r} "
                            f"({what})") from None


def _hashing_resolver(folder: Path, digest: Any) -> Any:
    """A trimesh resolver for a ``.gltf`` file's external buffers that hashes what it reads."""
    from trimesh.resolvers import FilePathResolver

    class HashingResolver(FilePathResolver):  # type: ignore[misc]
        def get(self, name: str) -> bytes:
            data: bytes = super().get(name)
            digest.update(data)
            return data

    return HashingResolver(str(folder / "_"))


Part = tuple[np.ndarray, np.ndarray, np.ndarray, bool]


def _arrays(mesh: Any, transform: np.ndarray) -> Part:
    """(positions, normals, indices, normals from the file) of one trimesh mesh placed by
    the 4×4 ``transform``: ``p' = T·p``, ``n' = normalize((T₃⁻¹)ᵀ·n)`` (the normal matrix,
    GL 2.1 §2.11.3). The file's normals are what the loader put in trimesh's cache;
    ``vertex_normals`` computes them (angle-weighted) when it holds none."""
    from_file = "vertex_normals" in mesh._cache
    positions = np.asarray(mesh.vertices, dtype=np.float64).reshape(-1, 3)
    normals = np.asarray(mesh.vertex_normals, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3)
    if np.array_equal(transform, np.identity(4)):
        return positions, normals, faces, from_file
    positions = positions @ transform[:3, :3].T + transform[:3, 3]
    normals = normals @ np.linalg.inv(transform[:3, :3])
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return positions, normals / np.where(length > 0, length, 1.0), faces, from_file


def _parts(loaded: Any, file: Path) -> list[Part]:
    """The triangle meshes trimesh made of a file: a scene's meshes, each placed by its
    node's world transform, or the one mesh."""
    import trimesh

    placed: list[tuple[Any, np.ndarray]] = [(loaded, np.identity(4))]
    if isinstance(loaded, trimesh.Scene):
        placed = []
        for node in loaded.graph.nodes_geometry:
            transform, name = loaded.graph[node]
            placed.append((loaded.geometry[name], np.asarray(transform, dtype=np.float64)))
    kinds = sorted({type(m).__name__ for m, _ in placed if not isinstance(m, trimesh.Trimesh)})
    if not placed or kinds:
        raise MeshFileError(f"expected triangles in {str(file)!r}, got "
                            f"{', '.join(kinds) or 'nothing'}")
    return [_arrays(m, t) for m, t in placed]


def _joined(parts: list[Part], file: Path, digest: str) -> MeshData:
    """The parts as one vertex list: part k's indices offset by the vertices before it."""
    offsets = np.cumsum([0] + [len(p[0]) for p in parts[:-1]])
    positions = np.concatenate([p[0] for p in parts]).reshape(-1, 3)
    normals = np.concatenate([p[1] for p in parts]).reshape(-1, 3)
    indices = np.concatenate([p[2] + o for p, o in zip(parts, offsets, strict=True)])
    if len(indices) == 0:
        raise MeshFileError(f"expected at least one triangle in {str(file)!r}, got none")
    if len(indices) > MAX_TRIANGLES:
        raise MeshFileError(f"expected at most {MAX_TRIANGLES} triangles, got {len(indices)} "
                            f"({file})")
    if not (np.isfinite(positions).all() and np.isfinite(normals).all()):
        raise MeshFileError(f"expected finite positions and normals in {str(file)!r}")
    for a in (positions, normals, indices):
        a.setflags(write=False)
    return MeshData(positions, normals, indices, digest, all(p[3] for p in parts))


def read_mesh(path: str, folder: Path | None) -> MeshData:
    """Read the model file ``path`` (relative to ``folder``) into a :class:`MeshData`;
    raises :class:`MeshFileError` (``path: expected ...``) for a path or file that cannot
    be used: no case file for a relative path, an unknown suffix, a missing, unreadable or
    too large file, a file trimesh cannot parse, no triangles, too many, non-finite
    numbers."""
    file = model_path(path, folder)
    kind = FORMATS.get(file.suffix.lower())
    if kind is None:
        raise MeshFileError(f"expected a file ending in {', '.join(FORMATS)}, got {path!r}")
    data = read_bytes(file)
    digest = hashlib.sha256(data)
    import trimesh

    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=kind, process=False,
                              maintain_order=True,
                              resolver=_hashing_resolver(file.parent, digest))
    except Exception as exc:  # any parser error of trimesh's: the file is malformed
        raise MeshFileError(f"expected a valid {kind.upper()} file, got {str(file)!r} "
                            f"({type(exc).__name__}: {exc})") from None
    return _joined(_parts(loaded, file), file, digest.hexdigest())
