"""Where a URDF's meshes are: `package://NAME/...`, `file://...` and plain paths made absolute,
and only inside the folders they may be read from (a URDF is untrusted: its mesh paths must not
reach any file on disk, which the simulator would read and the viewer embed in its .rrd).

A `package://NAME/REST` mesh is looked for, in this order, at
  1. DIR/NAME/REST for each DIR of the package path given (`DIR[:DIR...]`, os.pathsep-separated),
  2. DIR/NAME/REST for each DIR of the ROS_PACKAGE_PATH environment variable,
  3. the URDF's own package: URDF_DIR/NAME/REST (pybullet_data's `xarm/xarm_description/...`),
     then A/REST for each folder A above the URDF that is named NAME (a ROS package's
     `NAME/urdf/robot.urdf` beside its `NAME/meshes/...`).
A plain relative path (or `file://` one) is relative to the URDF's folder; an absolute one is
taken as it is. The first file that exists wins; none raises MeshNotFound naming the mesh and the
places tried.

Each mesh must stay inside its folder: NAME's package folder, or the URDF's folder for relative and
absolute paths, before and after symbolic links are followed, unless it is inside a folder the
user allows (`--allow-mesh-path DIR`). A path out of them (`..`, an absolute path, a link) raises
MeshRefused, and so does a mesh larger than MAX_MESH_BYTES (or all of them over MAX_MESHES_BYTES).
<texture filename=...> (which pybullet reads too) follows the same rules.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from xml.sax.saxutils import escape, unescape

from velkin.robot.urdf_checks import read_xml, shown

PACKAGE = "package://"
FILE = "file://"
#: The largest mesh read (bytes; pybullet_data's largest is 10 MB), and all of a URDF's together.
MAX_MESH_BYTES = 64 << 20
MAX_MESHES_BYTES = 256 << 20
#: The elements whose files pybullet and Rerun read.
FILE_TAGS = ("mesh", "texture")
#: A <mesh> (or <texture>) element's filename attribute: group 1 up to the value, 2 the quote, 3
#: the value.
_MESH_FILENAME = re.compile(
    r"""(<(?:mesh|texture)\b[^>]*?\bfilename\s*=\s*)(["'])(.*?)\2""", re.DOTALL
)


class MeshNotFound(FileNotFoundError):
    """A mesh of the URDF is at none of the places its filename can mean."""


class MeshRefused(ValueError):
    """A mesh path leaves the folders it may be read from, or the mesh is too large."""


PackagePath = str | Sequence[str | Path] | None


def package_dirs(
    package_path: PackagePath = None, *, environ: Mapping[str, str] | None = None
) -> tuple[Path, ...]:
    """The package folders: those given (`DIR[:DIR...]` or a list), then ROS_PACKAGE_PATH's."""
    given = package_path.split(os.pathsep) if isinstance(package_path, str) else package_path or []
    ros = (os.environ if environ is None else environ).get("ROS_PACKAGE_PATH", "")
    dirs = [*(str(d) for d in given), *ros.split(os.pathsep)]
    return tuple(Path(d).expanduser() for d in dirs if d)


def mesh_candidates(filename: str, urdf_dir: Path, dirs: Sequence[Path]) -> list[tuple[Path, Path]]:
    """Every path a mesh filename can mean, in the order they are tried, each with the folder it
    must stay inside (its package's, or the URDF's); made absolute and normalized (no `..`)."""
    if filename.startswith(PACKAGE):
        name, _, rest = filename.removeprefix(PACKAGE).partition("/")
        if not name or not rest:
            raise MeshNotFound(f"mesh {shown(filename)}: a package URI is package://NAME/PATH")
        if name in (".", "..") or "\\" in name:
            raise MeshRefused(f"mesh {shown(filename)}: {shown(name)} is not a package name")
        above = [folder for folder in (urdf_dir, *urdf_dir.parents) if folder.name == name]
        roots = [*(folder / name for folder in dirs), urdf_dir / name, *above]
        return [(_normal(root / rest), _normal(root)) for root in roots]
    path = Path(filename.removeprefix(FILE))
    return [(_normal(path if path.is_absolute() else urdf_dir / path), urdf_dir)]


def _normal(path: Path) -> Path:
    return Path(os.path.normpath(path.absolute()))


def _within(path: Path, folders: Sequence[Path]) -> bool:
    return any(path.is_relative_to(folder) for folder in folders)


def resolve_mesh(
    filename: str, urdf_dir: Path, dirs: Sequence[Path] = (), allowed: Sequence[Path] = ()
) -> Path:
    """The real path of one mesh filename of a URDF in `urdf_dir`: MeshNotFound when it is at
    none of its places, MeshRefused when it leaves its folder (and `allowed`) or is too large."""
    urdf_dir = urdf_dir.resolve()
    allowed = [_normal(folder.resolve()) for folder in allowed]
    candidates = mesh_candidates(filename, urdf_dir, dirs)
    for candidate, root in candidates:
        if not _within(candidate, [root, *allowed]):
            raise MeshRefused(
                f"mesh {shown(filename)} of the URDF in {urdf_dir} is outside "
                f"{'the URDF' if root == urdf_dir else 'its package'}'s folder {root}: refused "
                "(--allow-mesh-path DIR allows a folder)"
            )
        if candidate.is_file():
            real = candidate.resolve()
            if not _within(real, [root.resolve(), *allowed]):
                raise MeshRefused(
                    f"mesh {shown(filename)} of the URDF in {urdf_dir} is a link to {real}, "
                    f"outside {root}: refused (--allow-mesh-path DIR allows a folder)"
                )
            if (size := real.stat().st_size) > MAX_MESH_BYTES:
                raise MeshRefused(
                    f"mesh {shown(filename)} is {size >> 20} MiB: larger than "
                    f"{MAX_MESH_BYTES >> 20} MiB"
                )
            return real
    paths = [str(c) for c, _ in candidates]
    tried = ", ".join(paths[:8]) + (", ..." if len(paths) > 8 else "")
    raise MeshNotFound(f"mesh {shown(filename)} of the URDF in {urdf_dir} not found; tried {tried}")


def mesh_filenames(text: str) -> list[str]:
    """The filename of every <mesh> of the URDF text, in order (repeats included)."""
    return [unescape(match.group(3)) for match in _MESH_FILENAME.finditer(text)]


def absolute_mesh_urdf(
    text: str,
    urdf_dir: Path,
    package_path: PackagePath = None,
    *,
    allowed: Sequence[Path] = (),
    environ: Mapping[str, str] | None = None,
) -> str:
    """The URDF text with every <mesh> (and <texture>) filename rewritten to its real absolute
    path (the rest of the text untouched), for pybullet and Rerun; MeshNotFound or MeshRefused
    names the first that does not resolve, or not inside its folder (resolve_mesh)."""
    dirs = package_dirs(package_path, environ=environ)
    resolved: dict[str, Path] = {}

    def rewrite(match: re.Match[str]) -> str:
        filename = unescape(match.group(3))
        if filename not in resolved:
            resolved[filename] = resolve_mesh(filename, urdf_dir, dirs, allowed)
        quote = match.group(2)
        value = escape(str(resolved[filename]), {quote: "&quot;" if quote == '"' else "&apos;"})
        return f"{match.group(1)}{quote}{value}{quote}"

    rewritten = _MESH_FILENAME.sub(rewrite, text)
    total = sum(path.stat().st_size for path in set(resolved.values()))
    if total > MAX_MESHES_BYTES:
        raise MeshRefused(
            f"the URDF's meshes are {total >> 20} MiB together: more than {MAX_MESHES_BYTES >> 20}"
        )
    check_rewritten(rewritten, {str(path) for path in resolved.values()})
    return rewritten


def check_rewritten(text: str, resolved: set[str]) -> None:
    """MeshRefused unless every file element the XML parser sees names a path resolve_mesh
    checked (an element written in a way the rewrite did not see, through an entity or a
    character reference, never reaches pybullet or Rerun)."""
    for element in read_xml(text).iter():
        filename = element.get("filename")
        if element.tag in FILE_TAGS and filename is not None and filename not in resolved:
            raise MeshRefused(
                f"<{element.tag} filename={shown(filename)}> is written in a way "
                "velkin cannot check: refused"
            )
