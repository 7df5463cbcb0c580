"""Where a URDF's meshes are: `package://NAME/...`, `file://...` and plain paths made absolute.

A `package://NAME/REST` mesh is looked for, in this order, at
  1. DIR/NAME/REST for each DIR of the package path given (`DIR[:DIR...]`, os.pathsep-separated),
  2. DIR/NAME/REST for each DIR of the ROS_PACKAGE_PATH environment variable,
  3. DIR/NAME/REST for the URDF's folder and then each folder above it (so pybullet_data's
     `xarm/xarm_description/meshes/...` and a ROS package's `NAME/urdf/robot.urdf` beside its
     `NAME/meshes/...` both resolve).
A plain relative path (or `file://` one) is relative to the URDF's folder; an absolute one is kept.
The first file that exists wins; none raises MeshNotFound naming the mesh and the places tried.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from xml.sax.saxutils import escape, unescape

PACKAGE = "package://"
FILE = "file://"
#: A <mesh> element's filename attribute: group 1 up to the value, 2 the quote, 3 the value.
_MESH_FILENAME = re.compile(r"""(<mesh\b[^>]*?\bfilename\s*=\s*)(["'])(.*?)\2""", re.DOTALL)


class MeshNotFound(FileNotFoundError):
    """A mesh of the URDF is at none of the places its filename can mean."""


PackagePath = str | Sequence[str | Path] | None


def package_dirs(
    package_path: PackagePath = None, *, environ: Mapping[str, str] | None = None
) -> tuple[Path, ...]:
    """The package folders: those given (`DIR[:DIR...]` or a list), then ROS_PACKAGE_PATH's."""
    given = package_path.split(os.pathsep) if isinstance(package_path, str) else package_path or []
    ros = (os.environ if environ is None else environ).get("ROS_PACKAGE_PATH", "")
    dirs = [*(str(d) for d in given), *ros.split(os.pathsep)]
    return tuple(Path(d).expanduser() for d in dirs if d)


def mesh_candidates(filename: str, urdf_dir: Path, dirs: Sequence[Path]) -> list[Path]:
    """Every path a mesh filename can mean, in the order they are tried."""
    if filename.startswith(PACKAGE):
        name, _, rest = filename.removeprefix(PACKAGE).partition("/")
        if not name or not rest:
            raise MeshNotFound(f"mesh {filename!r}: a package URI is package://NAME/PATH")
        folders = [*dirs, urdf_dir, *urdf_dir.parents]
        return [folder / name / rest for folder in folders]
    path = Path(filename.removeprefix(FILE)).expanduser()
    return [path if path.is_absolute() else urdf_dir / path]


def resolve_mesh(filename: str, urdf_dir: Path, dirs: Sequence[Path] = ()) -> Path:
    """The absolute path of one mesh filename of a URDF in `urdf_dir`, or MeshNotFound."""
    candidates = mesh_candidates(filename, urdf_dir.resolve(), dirs)
    for candidate in candidates:
        if candidate.is_file():
            return candidate.resolve()
    tried = ", ".join(str(c) for c in candidates[:8]) + (", ..." if len(candidates) > 8 else "")
    raise MeshNotFound(f"mesh {filename!r} of the URDF in {urdf_dir} not found; tried {tried}")


def mesh_filenames(text: str) -> list[str]:
    """The filename of every <mesh> of the URDF text, in order (repeats included)."""
    return [unescape(match.group(3)) for match in _MESH_FILENAME.finditer(text)]


def absolute_mesh_urdf(
    text: str,
    urdf_dir: Path,
    package_path: PackagePath = None,
    *,
    environ: Mapping[str, str] | None = None,
) -> str:
    """The URDF text with every <mesh> filename rewritten to its absolute path (the rest of the
    text untouched), for pybullet and Rerun; MeshNotFound names the first that does not resolve."""
    dirs = package_dirs(package_path, environ=environ)

    def rewrite(match: re.Match[str]) -> str:
        path = resolve_mesh(unescape(match.group(3)), urdf_dir, dirs)
        quote = match.group(2)
        value = escape(str(path), {quote: "&quot;" if quote == '"' else "&apos;"})
        return f"{match.group(1)}{quote}{value}{quote}"

    return _MESH_FILENAME.sub(rewrite, text)
