"""What a render draws: a spacecraft's record with its render mesh, and how a dataset
records it (``spacecraft.json`` and, for a mesh file, a copy of the file)."""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from satpose.errors import SatposeError
from satpose.spacecraft import Spacecraft, builtin, read_spacecraft, write_spacecraft
from satpose.spacecraft.builtin import builtin_mesh

if TYPE_CHECKING:
    from satpose.geometry import Camera
    from satpose.render.mesh import Mesh
    from satpose.render.renderer import Renderer

#: Where a dataset keeps the copy of its mesh file: ``OUT/spacecraft/<file name>``.
MESH_DIR = "spacecraft"


@dataclass(frozen=True)
class RenderTarget:
    """A spacecraft to render: its record, its mesh and, for a mesh file, the file."""

    spacecraft: Spacecraft
    mesh: Mesh
    source: Path | None = None

    @property
    def is_tango(self) -> bool:
        """The built-in Tango, rendered exactly as before spacecraft records existed."""
        return self.source is None and self.spacecraft.mesh == "builtin:tango"


def builtin_target(name: str = "tango") -> RenderTarget:
    """A built-in spacecraft (SatposeError naming the choices for an unknown name)."""
    return RenderTarget(builtin(name), builtin_mesh(name))


def file_target(mesh: Path, keypoints: Path | None = None, name: str | None = None) -> RenderTarget:
    """A spacecraft from a mesh file (:func:`satpose.spacecraft.mesh_file.load_mesh_spacecraft`)."""
    from satpose.spacecraft.mesh_file import load_mesh_spacecraft

    sc, m = load_mesh_spacecraft(mesh, keypoints, name)
    return RenderTarget(sc, m, Path(mesh))


def dataset_target(folder: Path) -> RenderTarget:
    """The spacecraft a dataset or crop folder records (``spacecraft.json``; a mesh
    file's copy in ``spacecraft/``), to render more of the same object: the same
    record, so that the new data's identity is the folder's. SatposeError when the
    copy is missing or no longer the recorded file, or a built-in has changed."""
    from satpose.fileio import file_sha256
    from satpose.spacecraft.mesh_file import read_render_mesh

    folder = Path(folder)
    sc = read_spacecraft(folder)
    if sc.mesh.startswith("builtin:"):
        target = builtin_target(sc.mesh.split(":", 1)[1])
        if target.spacecraft.identity != sc.identity:
            raise SatposeError(
                f"{folder / 'spacecraft.json'}: records {sc.name!r} as it was in another "
                "satpose (its keypoints or size differ from today's built-in)"
            )
        return target
    path = folder / MESH_DIR / sc.mesh
    if not path.is_file():
        raise SatposeError(f"{path}: missing (the mesh {folder / 'spacecraft.json'} names)")
    if sc.mesh_sha256 and file_sha256(path) != sc.mesh_sha256:
        raise SatposeError(f"{path}: not the file {folder / 'spacecraft.json'} records (hash)")
    return RenderTarget(sc, read_render_mesh(path), path)


def load_target(
    spacecraft: str = "tango", mesh: Path | None = None, keypoints: Path | None = None
) -> RenderTarget:
    """The target that ``--spacecraft NAME`` (a built-in, or a folder whose
    ``spacecraft.json`` records the object: :func:`dataset_target`) or ``--mesh FILE
    [--keypoints FILE]`` name."""
    if mesh is not None:
        return file_target(mesh, keypoints)
    if keypoints is not None:
        raise SatposeError(f"{keypoints}: --keypoints goes with --mesh FILE")
    if (Path(spacecraft) / "spacecraft.json").is_file():
        return dataset_target(Path(spacecraft))
    return builtin_target(spacecraft)


def make_renderer(target: RenderTarget | None, camera: Camera) -> Renderer:
    """A renderer of ``target`` (None: Tango) through ``camera``."""
    from satpose.render.renderer import Renderer

    if target is None or target.is_tango:
        return Renderer(camera)  # Tango's own shadow volume and culling
    return Renderer(camera, mesh=target.mesh)


def _sidecars(path: Path) -> list[Path]:
    """Files a mesh file names beside itself: an OBJ's ``mtllib``, a glTF's buffers."""
    names: list[str] = []
    try:
        if path.suffix.lower() == ".obj":
            for line in path.read_text(errors="replace").splitlines():
                if line.startswith("mtllib "):
                    names.append(line.split(maxsplit=1)[1].strip())
        elif path.suffix.lower() == ".gltf":
            data = json.loads(path.read_text())
            for item in data.get("buffers", []) + data.get("images", []):
                uri = item.get("uri", "")
                if uri and not uri.startswith("data:"):
                    names.append(uri)
    except (OSError, ValueError, AttributeError):
        return []
    return [path.parent / n for n in names if (path.parent / n).is_file()]


def record_target(folder: Path, target: RenderTarget) -> None:
    """Write ``folder/spacecraft.json`` and, for a mesh file, copy it (and the files it
    names beside itself) to ``folder/spacecraft/``, so the data is self-contained."""
    folder = Path(folder)
    if target.source is not None:
        dest = folder / MESH_DIR
        dest.mkdir(parents=True, exist_ok=True)
        for f in [target.source, *_sidecars(target.source)]:
            if not (dest / f.name).is_file() or (dest / f.name).read_bytes() != f.read_bytes():
                shutil.copyfile(f, dest / f.name)
    write_spacecraft(folder, target.spacecraft)


def check_folder_target(folder: Path, target: RenderTarget) -> None:
    """SatposeError when ``folder`` already records another spacecraft than ``target``."""
    if not (Path(folder) / "spacecraft.json").is_file():
        return
    have = read_spacecraft(folder)
    if have.identity != target.spacecraft.identity:
        raise SatposeError(
            f"{Path(folder) / 'spacecraft.json'}: holds {have.name!r} ({have.identity}), "
            f"not {target.spacecraft.name!r} ({target.spacecraft.identity}); "
            "use another folder"
        )


__all__ = [
    "MESH_DIR",
    "RenderTarget",
    "builtin_target",
    "check_folder_target",
    "dataset_target",
    "file_target",
    "load_target",
    "make_renderer",
    "record_target",
]
