"""A spacecraft from a mesh file (``satpose render --mesh FILE [--keypoints FILE.json]``).

Any file trimesh reads (OBJ, GLB / glTF, STL, PLY, ...; a scene's parts are joined
with their transforms), in metres, in the body frame as the file gives it.

Materials, per part of the file (an OBJ ``usemtl`` group, a glTF primitive): a part
whose material has a name takes the first rule its lower-cased name matches in
:data:`NAME_RULES` (solar / panel / cell -> cells, antenna / rod / boom / wire ->
rods, metal / alumin / struct / frame -> structure, foil / mli / kapton / gold /
blanket -> foil), or foil when none matches. A part without a material name (STL,
PLY, an OBJ without its ``.mtl``) is split into connected pieces: a thin flat one
(its oriented box's thinnest side under :data:`THIN` of its longest, its middle side
over :data:`FLAT` of it) is cells, every other piece foil.

Keypoints: a JSON list of ``[x, y, z]`` or ``{"keypoints": [...], "edges": [[i, j],
...]}``; without a file, :data:`AUTO_KEYPOINTS` points of the convex hull spread by
farthest-point sampling. The record's ``centre`` is the bounding box's centre and its
``span`` the radius about it holding :data:`SPAN_SHARE` of the surface area (Tango's
mesh gives 0.57 m by this rule; its hand-set span is 0.6 m), so an object fills the
image as Tango does; ``bounding_radius`` is about the body origin.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from satpose.errors import SatposeError, SatposeWarning
from satpose.fileio import file_sha256
from satpose.spacecraft.target import MIN_KEYPOINTS, Spacecraft

if TYPE_CHECKING:
    import trimesh

    from satpose.render.mesh import Mesh

#: Material ids of satpose.render.mesh (not imported: reading a record needs no renderer).
MLI, SOLAR, ROD, STRUCTURE = 0, 1, 2, 3
NAME_RULES: tuple[tuple[tuple[str, ...], int], ...] = (
    (("solar", "panel", "cell", "photovolt"), SOLAR),
    (("antenna", "rod", "boom", "wire", "whip", "mast"), ROD),
    (("metal", "alumin", "struct", "frame", "truss", "titan", "steel"), STRUCTURE),
    (("foil", "mli", "kapton", "gold", "blanket", "insul"), MLI),
)
THIN, FLAT = 0.05, 0.2
AUTO_KEYPOINTS = 12
SPAN_SHARE = 0.99
#: A side longer than this (m) suggests a file in millimetres.
MAX_SIDE = 100.0
#: A keypoint farther than this share of the span from the surface is suspicious.
FAR_FROM_SURFACE = 0.05


def material_of(name: str | None) -> int | None:
    """The material id a material ``name`` gives by :data:`NAME_RULES` (foil when no
    rule matches); None without a name."""
    if not name:
        return None
    low = name.lower()
    for words, mat in NAME_RULES:
        if any(w in low for w in words):
            return mat
    return MLI


def geometric_materials(part: trimesh.Trimesh) -> np.ndarray:
    """Per-face material ids of a part without material names: thin flat connected
    pieces are cells, the rest foil."""
    from trimesh.graph import connected_component_labels

    labels = connected_component_labels(part.face_adjacency, node_count=len(part.faces))
    out = np.full(len(part.faces), MLI, dtype=np.int32)
    for lab in np.unique(labels):
        faces = np.flatnonzero(labels == lab)
        piece = part.submesh([faces], append=True, repair=False)
        try:
            ext = np.sort(piece.bounding_box_oriented.primitive.extents)
        except Exception:  # noqa: BLE001 - degenerate pieces (qhull) stay foil
            continue
        if ext[0] < THIN * ext[2] and ext[1] > FLAT * ext[2]:
            out[faces] = SOLAR
    return out


def _read(path: Path) -> list[tuple[trimesh.Trimesh, np.ndarray]]:
    """The file's parts with their per-face material ids; SatposeError when unreadable
    or without triangles."""
    import trimesh

    try:
        loaded = trimesh.load(str(path), force="scene")
    except Exception as e:  # noqa: BLE001 - trimesh raises many kinds on bad files
        raise SatposeError(f"{path}: cannot read the mesh ({type(e).__name__}: {e})") from e
    parts = []
    for geom in loaded.dump() if isinstance(loaded, trimesh.Scene) else [loaded]:
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue
        geom = geom.copy()
        geom.update_faces(geom.area_faces > 0)  # degenerate faces have no normal
        if len(geom.faces) == 0:
            continue
        name = getattr(getattr(geom.visual, "material", None), "name", None)
        mat = material_of(name)
        mats = geometric_materials(geom) if mat is None else np.full(len(geom.faces), mat)
        parts.append((geom, mats.astype(np.int32)))
    if not parts:
        raise SatposeError(f"{path}: holds no triangles (an empty mesh or a point cloud)")
    return parts


def _to_mesh(parts: list[tuple[trimesh.Trimesh, np.ndarray]]) -> Mesh:
    from satpose.render.mesh import Mesh

    verts = np.concatenate([g.vertices[g.faces].reshape(-1, 3) for g, _ in parts])
    normals = np.concatenate([np.repeat(g.face_normals, 3, axis=0) for g, _ in parts])
    mats = np.concatenate([np.repeat(m, 3) for _, m in parts]).astype(np.int32)
    return Mesh(verts.astype(np.float64), normals.astype(np.float64), mats, None, closed=False)


def read_render_mesh(path: str | Path) -> Mesh:
    """The render mesh of a mesh file alone (its materials as
    :func:`load_mesh_spacecraft` assigns them), for a file whose record exists."""
    return _to_mesh(_read(Path(path)))


def outline_span(surface: trimesh.Trimesh, centre: np.ndarray) -> float:
    """The radius about ``centre`` that holds :data:`SPAN_SHARE` of ``surface``'s area
    (20,000 area-uniform samples, seed 0)."""
    import trimesh

    pts, _ = trimesh.sample.sample_surface(surface, 20000, seed=0)
    return float(np.quantile(np.linalg.norm(pts - centre, axis=1), SPAN_SHARE))


def read_keypoints(path: Path) -> tuple[np.ndarray, tuple[tuple[int, int], ...]]:
    """Keypoints (K, 3) and edges from a keypoint JSON file (see the module doc)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as e:
        raise SatposeError(f"{path}: not a readable JSON file ({e})") from e
    raw, edges = (
        (data.get("keypoints"), data.get("edges", []))
        if isinstance(data, dict)
        else (
            data,
            [],
        )
    )
    try:
        kp = np.asarray(raw, dtype=np.float64)
        pairs = tuple((int(a), int(b)) for a, b in edges)
    except (TypeError, ValueError) as e:
        raise SatposeError(f"{path}: keypoints must be a list of [x, y, z] ({e})") from e
    if kp.ndim != 2 or kp.shape[1] != 3 or not np.isfinite(kp).all():
        raise SatposeError(f"{path}: keypoints must be a list of finite [x, y, z]")
    if len(kp) < MIN_KEYPOINTS:
        raise SatposeError(f"{path}: {len(kp)} keypoints; PnP needs at least {MIN_KEYPOINTS}")
    for a, b in pairs:
        if not (0 <= a < len(kp) and 0 <= b < len(kp)):
            raise SatposeError(f"{path}: edge [{a}, {b}] names a missing keypoint")
    return kp, pairs


def spread_points(candidates: np.ndarray, n: int, centre: np.ndarray) -> np.ndarray:
    """``n`` of ``candidates`` (fewer if there are fewer) by farthest-point sampling,
    starting from the one farthest from ``centre``."""
    pts = np.unique(np.asarray(candidates, dtype=np.float64), axis=0)
    chosen = [int(np.argmax(np.linalg.norm(pts - centre, axis=1)))]
    dist = np.linalg.norm(pts - pts[chosen[0]], axis=1)
    while len(chosen) < min(n, len(pts)):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(pts - pts[chosen[-1]], axis=1))
    return pts[chosen]


def _auto_keypoints(surface: trimesh.Trimesh, centre: np.ndarray) -> np.ndarray:
    try:
        hull = surface.convex_hull.vertices
    except Exception:  # noqa: BLE001 - a flat mesh has no 3-D hull
        hull = surface.vertices
    cand = hull if len(hull) >= AUTO_KEYPOINTS else surface.vertices
    return spread_points(cand, AUTO_KEYPOINTS, centre)


def load_mesh_spacecraft(
    mesh_path: str | Path, keypoints_path: str | Path | None = None, name: str | None = None
) -> tuple[Spacecraft, Mesh]:
    """The record and render mesh of a mesh file (see the module doc). SatposeError
    naming the file for an unreadable or empty mesh or too few keypoints;
    SatposeWarning for a mesh that looks like millimetres and for keypoints far from
    the surface."""
    import trimesh

    path = Path(mesh_path)
    if not path.is_file():
        raise SatposeError(f"{path}: no such mesh file")
    parts = _read(path)
    surface = trimesh.util.concatenate([g for g, _ in parts])
    lo, hi = surface.bounds
    extent = hi - lo
    if extent.max() > MAX_SIDE:
        warnings.warn(
            f"{path}: the mesh is {extent.max():.1f} m across; satpose reads metres "
            "(a file in millimetres needs scaling by 0.001)",
            SatposeWarning,
            stacklevel=2,
        )
    centre = (lo + hi) / 2
    span = outline_span(surface, centre)
    extra: dict = {}
    if keypoints_path is not None:
        kp, edges = read_keypoints(Path(keypoints_path))
        _check_on_surface(surface, kp, span, Path(keypoints_path))
    else:
        kp, edges = _auto_keypoints(surface, centre), ()
        extra["keypoints_from"] = "convex hull, farthest-point sampling"
        if len(kp) < MIN_KEYPOINTS:
            raise SatposeError(f"{path}: too few distinct vertices for {MIN_KEYPOINTS} keypoints")
    mesh = _to_mesh(parts)
    radius = float(max(np.linalg.norm(mesh.vertices, axis=1).max(), *np.linalg.norm(kp, axis=1)))
    sc = Spacecraft(
        name=name or path.stem,
        keypoints=kp,
        centre=centre,
        span=span,
        bounding_radius=radius,
        edges=edges,
        mesh=path.name,
        mesh_sha256=file_sha256(path),
        extent=tuple(float(v) for v in extent),
        extra=extra,
    )
    return sc, mesh


def surface_distance(surface: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """(K,) distance of each point to the nearest triangle (trimesh's exact point-triangle
    query; its proximity module would need rtree)."""
    from trimesh.triangles import closest_point

    tris = surface.triangles
    out = np.empty(len(points))
    for k, p in enumerate(np.asarray(points, dtype=np.float64)):
        near = closest_point(tris, np.broadcast_to(p, (len(tris), 3)))
        out[k] = np.linalg.norm(near - p, axis=1).min()
    return out


def _check_on_surface(surface: trimesh.Trimesh, kp: np.ndarray, span: float, path: Path) -> None:
    """SatposeWarning for each keypoint farther than FAR_FROM_SURFACE * span from it."""
    for k, d in enumerate(surface_distance(surface, kp)):
        if d > FAR_FROM_SURFACE * span:
            warnings.warn(
                f"{path}: keypoint {k} lies {d:.3f} m from the mesh surface "
                f"(more than {FAR_FROM_SURFACE:.0%} of its span, {span:.3f} m)",
                SatposeWarning,
                stacklevel=3,
            )


__all__ = [
    "NAME_RULES",
    "geometric_materials",
    "load_mesh_spacecraft",
    "material_of",
    "outline_span",
    "read_keypoints",
    "read_render_mesh",
    "spread_points",
    "surface_distance",
]
