"""File helpers: atomic writes and versioned ``.npz`` archives.

Every file gpgrasp writes goes through :func:`atomic_write`: the content lands in a temporary file
in the same folder and is renamed into place, so an interrupted run or a failed validation never
leaves a half-written result behind.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import zipfile
import zlib
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np

__all__ = [
    "atomic_write",
    "check_writable",
    "load_versioned_npz",
    "read_json",
    "save_versioned_npz",
    "to_json",
    "write_json",
]


def _probe(folder: Path) -> str | None:
    """Why no file can be created in ``folder``, or None if one can (created and removed again).

    A real probe, since ``os.access`` answers yes to root everywhere, /proc included.
    """
    try:
        fd, tmp = tempfile.mkstemp(prefix=".gpgrasp-probe-", dir=folder)
    except OSError as exc:
        return exc.strerror or type(exc).__name__
    os.close(fd)
    os.unlink(tmp)
    return None


def check_writable(
    path: str | os.PathLike, *, what: str = "output", folder: bool = False, parents: bool = False
) -> Path:
    """Fail early, before any work, when ``path`` cannot be written; return it as a ``Path``.

    Parameters
    ----------
    path : path
        A file to write or, with ``folder``, a result folder to create or fill.
    what : str
        What ``path`` is, for the message (``"cannot write {what} {path}: ..."``).
    folder : bool
        ``path`` is a folder: an existing one must take a new file; a new one needs its parent to.
    parents : bool
        With ``folder``: missing parents are created later too, so the nearest existing ancestor
        must take a new folder.

    Raises ``ValueError`` naming the path and why: a missing or unwritable folder, a folder where a
    file goes or a file where a folder goes. Nothing is left behind.
    """
    p = Path(path)
    if folder and p.exists():
        if not p.is_dir():
            raise ValueError(f"cannot write {what} {p}: a file of that name exists")
        parent = p
    else:
        if not folder and p.is_dir():
            raise ValueError(f"cannot write {what} {p}: it is a folder")
        parent = p.parent if str(p.parent) else Path(".")
        if folder and parents:
            while not parent.exists() and parent != parent.parent:
                parent = parent.parent
    if not parent.is_dir():
        why = "is not a folder" if parent.exists() else "does not exist"
        raise ValueError(f"cannot write {what} {p}: folder {parent} {why}")
    why = _probe(parent)
    if why is not None:
        raise ValueError(f"cannot write {what} {p}: folder {parent} is not writable ({why})")
    return p


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb", suffix: str = "") -> Iterator:
    """Open a temporary file beside ``path``; rename it onto ``path`` only if the block succeeds.

    ``suffix`` is the temporary file's ending (some writers, such as ``np.savez``, insist on one).
    """
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ValueError(f"cannot write {path}: folder {folder} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix + ".tmp", dir=folder)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes owner-only files; give the usual permissions
    try:
        with os.fdopen(fd, mode) as fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot write {type(obj).__name__} as JSON")


def to_json(data, *, indent: int | None = 2) -> str:
    """JSON text of ``data``; NumPy arrays and scalars become lists and numbers."""
    return json.dumps(data, indent=indent, default=_json_default, allow_nan=False)


def write_json(path: str | os.PathLike, data) -> None:
    """Write ``data`` as JSON, atomically."""
    text = to_json(data)
    with atomic_write(path, "w") as fh:
        fh.write(text + "\n")


def read_json(path: str | os.PathLike, *, what: str = "JSON file"):
    """Read a JSON file, turning a missing or corrupt file into a clear ``ValueError``."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what} {path} does not exist")
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{what} {path} cannot be read: {exc}") from None


def read_tagged_json(path: str | os.PathLike, kind: str, schema: int, *, name: str) -> dict:
    """A gpgrasp JSON document (:func:`read_json`) whose ``kind`` and ``schema`` fields are
    ``kind`` and ``schema``; ``name`` says what it is in the ``ValueError`` (e.g. "gains")."""
    doc = read_json(path, what=f"{name} file")
    if not isinstance(doc, dict) or doc.get("kind") != kind:
        raise ValueError(f"{path} is not a gpgrasp {name} file (kind {kind!r})")
    if doc.get("schema") != schema:
        got = doc.get("schema")
        raise ValueError(f"{path} has {name} schema {got!r}; this gpgrasp reads schema {schema}")
    return doc


def save_versioned_npz(
    path: str | os.PathLike, kind: str, schema: int, arrays: Mapping[str, np.ndarray], meta=None
) -> None:
    """Save ``arrays`` with a ``kind`` tag, a ``schema`` number and JSON ``meta``, atomically.

    Only plain arrays are stored (never pickles), so files load with ``allow_pickle=False``.
    """
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    for reserved in ("__kind__", "__schema__", "__meta__"):
        if reserved in payload:
            raise ValueError(f"array name {reserved} is reserved")
    payload["__kind__"] = np.array(kind)
    payload["__schema__"] = np.array(int(schema))
    payload["__meta__"] = np.array(to_json(meta or {}, indent=None))
    with atomic_write(path, "wb", suffix=".npz") as fh:
        np.savez_compressed(fh, **payload)


def load_versioned_npz(
    path: str | os.PathLike, kind: str, schema: int | tuple[int, ...]
) -> tuple[dict, dict]:
    """Load a file written by :func:`save_versioned_npz`, checking its kind and schema (one, or
    a tuple of those the reader knows; ``meta["__schema__"]`` then says which it was).

    Returns ``(arrays, meta)``. A missing file, a file that is not an archive, an archive of
    another kind or schema: a ``ValueError`` that says which.
    """
    schemas = schema if isinstance(schema, tuple) else (schema,)
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{kind} file {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as z:
            if not isinstance(z, np.lib.npyio.NpzFile):
                raise ValueError("it holds one array, not an archive")
            arrays = {k: z[k] for k in z.files}
    except (
        OSError,
        ValueError,
        EOFError,
        KeyError,
        zipfile.BadZipFile,
        zlib.error,
        NotImplementedError,
    ) as exc:
        raise ValueError(f"{path} is not a readable gpgrasp {kind} file: {exc}") from None
    if "__kind__" not in arrays or "__schema__" not in arrays:
        raise ValueError(f"{path} is not a gpgrasp {kind} file (no kind/schema tag)")
    got_kind = _tag(arrays.pop("__kind__"), str)
    got_schema = _tag(arrays.pop("__schema__"), int)
    if got_kind is None or got_schema is None:
        raise ValueError(
            f"{path} is not a gpgrasp {kind} file (its kind/schema tag is not a name and a number)"
        )
    if got_kind != kind:
        raise ValueError(f"{path} holds a gpgrasp {got_kind!r}, not a {kind!r}")
    if got_schema not in schemas:
        known = " or ".join(str(v) for v in schemas)
        raise ValueError(
            f"{path} has {kind} schema {got_schema}, this gpgrasp reads schema {known}; "
            "re-create the file with this version"
        )
    text = _tag(arrays.pop("__meta__", np.array("{}")), str)
    try:
        meta = json.loads(text) if text is not None else None
    except json.JSONDecodeError:
        meta = None
    if not isinstance(meta, dict):
        raise ValueError(f"{path} is not a valid gpgrasp {kind} file: its metadata is not a JSON object")
    if len(schemas) > 1:
        meta["__schema__"] = got_schema
    return arrays, meta


def _tag(a: np.ndarray, kind: type):
    """The scalar of a 0-d tag array as ``kind`` (str or int), or None where it is not one."""
    if a.shape != ():
        return None
    if kind is str:
        return str(a) if a.dtype.kind == "U" else None
    return int(a) if a.dtype.kind in "iu" else None
