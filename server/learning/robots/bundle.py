"""A robot model as bytes: its MJCF and every file it references, content-hashed.

One source of truth for a registered robot: the database stores :meth:`ModelBundle.to_zip`,
and any process (a ``cmpdb worker`` on another machine included) rebuilds the same
:class:`mujoco.MjSpec` from it with :meth:`ModelBundle.spec`, without a copy on its disk.

What a bundle holds. ``root`` is the MJCF file; ``files`` maps every path, relative to the
root's folder, POSIX separators, to its bytes: the root, the files it includes, and the mesh,
height-field, skin and texture files it names (MuJoCo's rules: ``meshdir`` for meshes,
height fields and skins, ``texturedir`` for textures, ``assetdir`` for both when they are
unset; includes relative to the root's folder). Nothing else: a zip's other files are left
out, so the hash is the model's and not the archive's.

``sha256`` hashes the root's name and each file's path and bytes in path order, never zip
metadata (dates, compression): the same files give the same hash from a folder or any zip.
"""

from __future__ import annotations

import hashlib
import io
import posixpath
import stat
import zipfile
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from xml.etree import ElementTree

import mujoco

from server.learning.errors import InvalidInputError

#: A model's zip as uploaded [bytes]: the Panda's 59 meshes zip to 4.7 MB.
MAX_ZIP_BYTES = 64 * 1024 * 1024
#: Its files once unpacked [bytes] (the Panda's: 32 MB): bounds a zip bomb.
MAX_UNPACKED_BYTES = 512 * 1024 * 1024
MAX_FILES = 4096
_HASH_VERSION = b"cmpdb-model-bundle-1\0"
#: Fixed zip entry date: a bundle always zips to the same bytes.
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
FIELD = "model"
#: Reads one file of the model's folder by relative path (None: not there).
_Reader = Callable[[str], bytes | None]


def _relative(path: str, what: str) -> str:
    """``path`` as a clean relative POSIX path inside the model's folder, or refused."""
    if "\\" in path or path.startswith("/") or (len(path) > 1 and path[1] == ":"):
        raise InvalidInputError(FIELD, f"{what} {path!r}: absolute paths are not allowed")
    clean = posixpath.normpath(path)
    if clean == ".." or clean.startswith("../"):
        raise InvalidInputError(
            FIELD, f"{what} {path!r} lies outside the model's folder (path traversal)"
        )
    return clean


@dataclass(frozen=True)
class ModelBundle:
    """``root``: the MJCF's path; ``files``: every file by path (both relative, POSIX)."""

    root: str
    files: Mapping[str, bytes]

    def __post_init__(self) -> None:
        for path in self.files:
            if _relative(path, "file") != path:
                raise InvalidInputError(FIELD, f"file path {path!r} is not normalized")
        if self.root not in self.files:
            raise InvalidInputError(FIELD, f"the MJCF file {self.root!r} is not in the bundle")

    @cached_property
    def sha256(self) -> str:
        """Hex sha256 of the root's name and every file's path and bytes, in path order."""
        digest = hashlib.sha256(_HASH_VERSION)
        digest.update(self.root.encode() + b"\0")
        for path in sorted(self.files):
            data = self.files[path]
            digest.update(f"{path}\0{len(data)}\0".encode())
            digest.update(data)
        return digest.hexdigest()

    @property
    def size_bytes(self) -> int:
        return sum(len(data) for data in self.files.values())

    def to_zip(self) -> bytes:
        """The files as a deflated zip, entries in path order with a fixed date."""
        out = io.BytesIO()
        with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
            for path in sorted(self.files):
                info = zipfile.ZipInfo(path, date_time=_ZIP_DATE)
                info.compress_type = zipfile.ZIP_DEFLATED
                info.external_attr = 0o644 << 16
                archive.writestr(info, self.files[path])
        return out.getvalue()

    def xml(self) -> str:
        """The root MJCF with every ``<include>`` replaced by the included file's content."""
        text = self.files[self.root].decode("utf-8", errors="replace")
        if "<include" not in text:
            return text
        tree = _parse(text, self.root)
        _inline_includes(tree, self.files, depth=0)
        return ElementTree.tostring(tree, encoding="unicode")

    def spec(self) -> mujoco.MjSpec:
        """A fresh :class:`mujoco.MjSpec` parsed from the bytes alone (no file is opened)."""
        try:
            return mujoco.MjSpec.from_string(self.xml(), assets=dict(self.files))
        except ValueError as exc:
            raise InvalidInputError(FIELD, f"{self.root}: {_first_line(exc)}") from None

    # -- construction -------------------------------------------------------------------
    @classmethod
    def from_file(cls, mjcf_path: str | Path) -> ModelBundle:
        """The MJCF at ``mjcf_path`` and the files it references, read from its folder."""
        path = Path(mjcf_path)
        if not path.is_file():
            raise InvalidInputError("mjcf", f"no such file: {path}")
        folder = path.parent
        files = {path.name: path.read_bytes()}

        def read(relative: str) -> bytes | None:
            target = folder / relative
            return target.read_bytes() if target.is_file() else None

        return cls._closure(path.name, files, read, where=str(folder))

    @classmethod
    def from_zip(cls, data: bytes, root: str | None = None) -> ModelBundle:
        """The MJCF ``root`` of the zip ``data`` (default: its one shallowest ``.xml``) and
        the files it references; the zip's other files are left out."""
        if len(data) > MAX_ZIP_BYTES:
            raise InvalidInputError(FIELD, f"the zip is over {MAX_ZIP_BYTES // 2**20} MiB")
        entries = _unzip(data)
        if root is None:
            root = _default_root(entries)
        root = _relative(root, "mjcf")
        if root not in entries:
            xmls = sorted(p for p in entries if p.endswith(".xml"))
            raise InvalidInputError("mjcf", f"{root!r} is not in the zip; it holds {xmls}")
        folder = posixpath.dirname(root)
        prefix = f"{folder}/" if folder else ""
        inside = {p[len(prefix) :]: b for p, b in entries.items() if p.startswith(prefix)}
        name = root[len(prefix) :]
        return cls._closure(name, {name: inside[name]}, inside.get, where="the zip")

    @classmethod
    def _closure(
        cls,
        root: str,
        files: dict[str, bytes],
        read: _Reader,
        *,
        where: str,
    ) -> ModelBundle:
        """``files`` (the root) plus the includes and assets it references, by ``read``."""
        pending = [root]
        while pending:  # includes first: the assets are named in the flattened model
            text = files[pending.pop()].decode("utf-8", errors="replace")
            for include in _includes(_parse(text, root)):
                path = _relative(include, "include")
                if path not in files:
                    files[path] = _required(read, path, f"included file {include!r}", where)
                    pending.append(path)
        try:
            spec = mujoco.MjSpec.from_string(cls(root, files).xml())
        except ValueError as exc:
            raise InvalidInputError(FIELD, f"{root}: {_first_line(exc)}") from None
        for what, path in _asset_paths(spec):
            clean = _relative(path, what)
            if clean not in files:
                files[clean] = _required(read, clean, what, where)
        return cls(root, files)


def _required(read: _Reader, path: str, what: str, where: str) -> bytes:
    data = read(path)
    if data is None:
        raise InvalidInputError(FIELD, f"{what}: {path!r} is missing from {where}")
    return data


def _first_line(exc: Exception) -> str:
    return str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__


def _parse(text: str, name: str) -> ElementTree.Element:
    try:
        return ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise InvalidInputError(FIELD, f"{name} is not valid XML: {exc}") from None


def _includes(tree: ElementTree.Element) -> Iterator[str]:
    for element in tree.iter("include"):
        file = element.get("file")
        if file:
            yield file


def _inline_includes(parent: ElementTree.Element, files: Mapping[str, bytes], depth: int) -> None:
    if depth > 16:
        raise InvalidInputError(FIELD, "includes nest more than 16 deep (a cycle?)")
    for index, child in enumerate(list(parent)):
        if child.tag == "include":
            path = _relative(child.get("file", ""), "include")
            included = _parse(files[path].decode("utf-8", errors="replace"), path)
            _inline_includes(included, files, depth + 1)
            parent.remove(child)
            for offset, element in enumerate(list(included)):
                parent.insert(index + offset, element)
        else:
            _inline_includes(child, files, depth)


def _asset_paths(spec: mujoco.MjSpec) -> Iterator[tuple[str, str]]:
    """(what, path relative to the model's folder) of every file the spec names."""
    meshdir = spec.meshdir or ""
    texturedir = spec.texturedir or ""
    for kind, items, folder in (
        ("mesh", spec.meshes, meshdir),
        ("hfield", spec.hfields, meshdir),
        ("skin", spec.skins, meshdir),
        ("texture", spec.textures, texturedir),
    ):
        for item in items:
            names = [item.file] + (list(item.cubefiles) if kind == "texture" else [])
            for file in names:
                if file:
                    yield f"{kind} {item.name or file!r}", posixpath.join(folder, file)


def _unzip(data: bytes) -> dict[str, bytes]:
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile as exc:
        raise InvalidInputError(FIELD, f"not a zip file ({exc})") from None
    with archive:
        infos = [info for info in archive.infolist() if not info.is_dir()]
        if len(infos) > MAX_FILES:
            raise InvalidInputError(FIELD, f"the zip holds over {MAX_FILES} files")
        if sum(info.file_size for info in infos) > MAX_UNPACKED_BYTES:
            raise InvalidInputError(FIELD, f"unpacked, the zip is over {MAX_UNPACKED_BYTES} bytes")
        entries: dict[str, bytes] = {}
        for info in infos:
            if stat.S_ISLNK(info.external_attr >> 16):
                raise InvalidInputError(FIELD, f"zip entry {info.filename!r} is a symbolic link")
            path = _relative(info.filename, "zip entry")
            if path in entries:
                raise InvalidInputError(FIELD, f"zip entry {path!r} appears twice")
            try:
                entries[path] = archive.read(info)
            except (zipfile.BadZipFile, OSError, EOFError) as exc:
                raise InvalidInputError(FIELD, f"zip entry {path!r} is corrupt ({exc})") from None
    return entries


def _default_root(entries: Mapping[str, bytes]) -> str:
    xmls = [path for path in entries if path.endswith(".xml")]
    if not xmls:
        raise InvalidInputError(FIELD, "the zip holds no .xml (MJCF) file")
    depth = min(path.count("/") for path in xmls)
    shallowest = sorted(path for path in xmls if path.count("/") == depth)
    if len(shallowest) > 1:
        raise InvalidInputError(
            "mjcf", f"the zip holds several MJCF files {shallowest}: name the robot's one"
        )
    return shallowest[0]
