"""On-disk cache of signed distance grids, so a second fill of the same mesh skips the build,
and of parsed mesh files, so a second read of the same file skips the parser.

A grid is stored in one file named by its key: the SHA-256 of everything the values depend
on (the mesh's vertices after any transform, its faces or normals, the method, the
resolution, the padding and the build's version). The file holds a small JSON header
with the SHA-256 of the payload; a file that is short, garbled or fails that check is
deleted and rebuilt, never trusted.

The folder is ``platformdirs.user_cache_dir("fiberfill")/sdf`` (``~/.cache/fiberfill/sdf``
on Linux), or ``$FIBERFILL_CACHE_DIR`` when that is set.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import re
import stat
import struct
import threading
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ._util import FiberfillError, atomic_path, read_regular, temp_owner

__all__ = [
    "cache_dir",
    "grid_key",
    "load_grid",
    "store_grid",
    "mesh_key",
    "load_mesh",
    "store_mesh",
    "clear",
    "entries",
    "recall",
    "remember",
    "sweep",
]

log = logging.getLogger(__name__)

#: Environment variable that overrides the cache folder (tests point it at a tmp dir).
ENV = "FIBERFILL_CACHE_DIR"
_MAGIC = b"FFSDF1\n"
_SUFFIX = ".sdfgrid"
#: Parsed mesh files (``store_mesh``): a mesh read again skips trimesh, its import and its
#: parser (a second of a command's start-up for the bunny).
MESH_SUFFIX = ".mesh"
#: A temporary grid whose writer is still alive is left alone unless it is this old (s).
_STALE_SECONDS = 24 * 3600
#: The largest cache file read (bytes): a grid of ``sdf.MAX_GRID_NODES`` float32 values
#: is 1 GiB; anything larger is not one of ours.
MAX_ENTRY_BYTES = 4 << 30
_refused: set[Path] = set()
#: The names of the cache's own files: a key (64 hex digits) and a suffix, and the
#: temporary files ``atomic_path`` writes them through.
_ENTRY_NAME = re.compile(r"[0-9a-f]{64}(\.sdfgrid|\.mesh)")
_TEMP_NAME = re.compile(r"\.[0-9a-f]{40,64}\.tmp-.*(\.sdfgrid|\.mesh)")


def cache_dir() -> Path:
    """The folder grids are cached in (not created here)."""
    env = os.environ.get(ENV)
    if env:
        return Path(env).expanduser()
    import platformdirs

    return Path(platformdirs.user_cache_dir("fiberfill")) / "sdf"


_unusable: set[str] = set()


def folder_problem() -> str | None:
    """What keeps the cache folder from being used, in words: it is a file, or lies under
    one; None where it is a folder or can be made one."""
    folder = cache_dir()
    if folder.is_dir():
        return None
    parent = next((p for p in (folder, *folder.parents) if os.path.lexists(p)), None)
    if parent is None or parent.is_dir():
        return None  # made on the first write
    return f"the cache folder {folder} is not a folder ({parent} is a file)"


def _usable_folder() -> bool:
    """Whether the cache can be used; its folder's problem is said once, in one line, and
    grids are then built and not kept."""
    problem = folder_problem()
    if problem is None:
        return True
    if problem not in _unusable:
        _unusable.add(problem)
        log.warning("%s; grids are built and not kept: set %s to a folder", problem, ENV)
    return False


def grid_key(*parts: object) -> str:
    """SHA-256 hex digest of ``parts``: arrays by dtype, shape and bytes, the rest by repr."""
    digest = hashlib.sha256()
    for part in parts:
        if isinstance(part, np.ndarray):
            a = np.ascontiguousarray(part)
            digest.update(f"array:{a.dtype.str}:{a.shape}:".encode())
            digest.update(a.data)
        else:
            digest.update(f"{type(part).__name__}:{part!r}:".encode())
    return digest.hexdigest()


def _path(key: str, suffix: str = _SUFFIX) -> Path:
    return cache_dir() / f"{key}{suffix}"


def _write(path: Path, header: dict, payloads) -> Path | None:
    """One cache file: magic, the JSON header (with the payload's size and SHA-256), then
    the ``payloads`` (buffers) end to end, written atomically; None where the folder is
    not writable."""
    if path in _refused or not _usable_folder():  # said once already, left alone
        return None
    digest = hashlib.sha256()
    for part in payloads:
        digest.update(part)
    header = header | {
        "payload_bytes": sum(memoryview(part).nbytes for part in payloads),
        "payload_sha256": digest.hexdigest(),
    }
    head = json.dumps(header).encode()
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        sweep()
        with atomic_path(path, alone=True) as tmp, open(tmp, "wb") as f:
            f.write(_MAGIC)
            f.write(struct.pack("<Q", len(head)))
            f.write(head)
            for part in payloads:
                f.write(part)
    except (OSError, FiberfillError) as exc:
        log.warning("cannot write the cache in %s: %s", folder, exc)
        return None
    return path


def _read(path: Path, key: str, what: str) -> tuple[dict, memoryview] | None:
    """``(header, payload)`` of a cache file written by ``_write`` under ``key``, or None.

    A missing file is a miss. A file that does not check out (wrong magic, short, header
    unreadable, key or size mismatch, payload hash mismatch) is logged, deleted and
    reported as a miss, so the caller rebuilds it.
    """
    if not _usable_folder():
        return None
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return None
    except OSError as exc:
        log.warning("cannot read cached %s %s: %s", what, path, exc)
        return None
    if not stat.S_ISREG(st.st_mode) or st.st_size > MAX_ENTRY_BYTES:
        # A link to /dev/zero, a FIFO, a file of any size: never read, a miss, said once.
        if path not in _refused:
            _refused.add(path)
            log.warning("cached %s %s is not a regular file of at most %d bytes; not read",
                        what, path, MAX_ENTRY_BYTES)  # fmt: skip
        return None
    try:
        blob = read_regular(path, f"cached {what}", MAX_ENTRY_BYTES)
    except FiberfillError as exc:
        log.warning("%s", exc)
        return None
    try:
        if not blob.startswith(_MAGIC):
            raise ValueError("not a fiberfill cache file")
        p = len(_MAGIC)
        (n,) = struct.unpack_from("<Q", blob, p)
        p += 8
        header = json.loads(blob[p : p + n].decode())
        p += n
        if not isinstance(header, dict) or not isinstance(header.get("meta", {}), dict):
            raise ValueError("header is not a JSON object with a meta object")
        if header["key"] != key:
            raise ValueError("header does not match the key")
        if not isinstance(header["payload_sha256"], str):
            raise ValueError("header has no payload checksum")
        if header["payload_bytes"] != len(blob) - p:
            raise ValueError(
                f"payload is {len(blob) - p} bytes, expected {header['payload_bytes']} (truncated?)"
            )
        payload = memoryview(blob)[p:]
        if hashlib.sha256(payload).hexdigest() != header["payload_sha256"]:
            raise ValueError("payload checksum mismatch")
    except (ValueError, KeyError, TypeError, struct.error, UnicodeDecodeError) as exc:
        _corrupt(path, what, exc)
        return None
    return header, payload


def _corrupt(path: Path, what: str, exc: Exception) -> None:
    log.warning("cached %s %s is corrupt (%s); rebuilding it", what, path, exc)
    with contextlib.suppress(OSError):
        path.unlink()


def store_grid(
    key: str, values: np.ndarray, origin: np.ndarray, h: float, meta: dict
) -> Path | None:
    """Write a grid under ``key``; returns the file, or None if the folder is not writable.

    Parameters
    ----------
    key : str
        From :func:`grid_key`.
    values : (nx, ny, nz) float32
    origin : (3,) float64
    h : float
    meta : dict
        JSON-serialisable details stored beside the values (method, build info).
    """
    values = np.ascontiguousarray(values, dtype=np.float32)
    header = {
        "key": key,
        "shape": list(values.shape),
        "dtype": values.dtype.str,
        "origin": [float(x) for x in origin],
        "h": float(h),
        "meta": meta,
    }
    path = _write(_path(key), header, [values.data])
    if path is not None:
        log.info("cached grid %s in %s", values.shape, path)
    return path


def load_grid(key: str) -> tuple[np.ndarray, np.ndarray, float, dict] | None:
    """The grid stored under ``key`` as ``(values, origin, h, meta)``, or None (a miss,
    or a file that does not check out: deleted, see ``_read``)."""
    path = _path(key)
    read = _read(path, key, "grid")
    if read is None:
        return None
    header, payload = read
    try:
        shape = tuple(int(x) for x in header["shape"])
        dtype = np.dtype(header["dtype"])
        if dtype != np.float32 or len(shape) != 3 or int(np.prod(shape)) * 4 != len(payload):
            raise ValueError("header does not describe the payload")
        values = np.frombuffer(payload, dtype=dtype).reshape(shape).copy()
        origin = np.asarray(header["origin"], dtype=np.float64)
        h = float(header["h"])
        if origin.shape != (3,) or not np.isfinite(values).all() or not h > 0:
            raise ValueError("grid values, origin or spacing are invalid")
    except (ValueError, KeyError, TypeError) as exc:
        _corrupt(path, "grid", exc)
        return None
    return values, origin, h, dict(header.get("meta") or {})


def mesh_key(path: Path, data: bytes, reader: str) -> str:
    """The key of a mesh file's parsed arrays: its bytes, its suffix and the ``reader``
    that parsed them (trimesh's version and options)."""
    return grid_key("mesh", path.suffix.lower(), reader, np.frombuffer(data, np.uint8))


def store_mesh(key: str, vertices: np.ndarray, faces: np.ndarray) -> Path | None:
    """Keep a parsed mesh's ``vertices (V, 3) float64`` and ``faces (F, 3) int64`` under
    ``key`` (from :func:`mesh_key`), so the next read of the same file skips the parser."""
    vertices = np.ascontiguousarray(vertices, np.float64)
    faces = np.ascontiguousarray(faces, np.int64)
    header = {"key": key, "vertices": len(vertices), "faces": len(faces), "meta": {}}
    return _write(_path(key, MESH_SUFFIX), header, [vertices.data, faces.data])


def load_mesh(key: str) -> tuple[np.ndarray, np.ndarray] | None:
    """``(vertices, faces)`` stored under ``key``, or None (a miss, or a file that does not
    check out: deleted)."""
    path = _path(key, MESH_SUFFIX)
    read = _read(path, key, "mesh")
    if read is None:
        return None
    header, payload = read
    try:
        nv, nf = int(header["vertices"]), int(header["faces"])
        if nv < 0 or nf < 0 or 24 * (nv + nf) != len(payload):
            raise ValueError("header does not describe the payload")
        vertices = np.frombuffer(payload[: 24 * nv], np.float64).reshape(nv, 3).copy()
        faces = np.frombuffer(payload[24 * nv :], np.int64).reshape(nf, 3).copy()
        if not np.isfinite(vertices).all() or (nf and (faces.min() < 0 or faces.max() >= nv)):
            raise ValueError("vertices or faces are invalid")
    except (ValueError, KeyError, TypeError) as exc:
        _corrupt(path, "mesh", exc)
        return None
    return vertices, faces


def entries(kind: str | None = None) -> list[Path]:
    """The cached files, ``kind`` ``"grid"`` or ``"mesh"`` for one kind, None for both
    (temporary files being written, or left by a killed run, are not cached files)."""
    folder = cache_dir()
    if not folder.is_dir():
        return []
    suffixes = {"grid": (_SUFFIX,), "mesh": (MESH_SUFFIX,), None: (_SUFFIX, MESH_SUFFIX)}[kind]
    return sorted(p for suffix in suffixes for p in folder.glob(f"*{suffix}")
                  if _ENTRY_NAME.fullmatch(p.name))  # fmt: skip


def _is_entry(path: Path) -> bool:
    """Whether ``path`` is one of the cache's files: its name, a regular file (not
    followed through a link) and the cache's header."""
    if not _ENTRY_NAME.fullmatch(path.name):
        return False
    try:
        if not path.is_file() or path.is_symlink():
            return False
        with open(path, "rb") as f:
            return f.read(len(_MAGIC)) == _MAGIC
    except OSError:
        return False


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # exists, owned by someone else
        return True
    return True


def sweep() -> tuple[int, int]:
    """Delete stale temporary grids: their writer has exited (killed mid-write) or they are
    over a day old. Returns ``(files, bytes)`` removed."""
    import time

    folder = cache_dir()
    files = nbytes = 0
    if not folder.is_dir():
        return files, nbytes
    now = time.time()
    for path in folder.iterdir():
        if not _TEMP_NAME.fullmatch(path.name):  # a user's dotfile is never swept
            continue
        pid = temp_owner(path.name)
        if pid == os.getpid():
            continue
        try:
            st = path.stat()
            fresh = now - st.st_mtime < _STALE_SECONDS
            # No pid (an older fiberfill's name) or a live writer: only once it is a day old.
            if fresh and (pid is None or _alive(pid)):
                continue
            path.unlink()
        except OSError:
            continue
        files += 1
        nbytes += st.st_size
    if files:
        log.info("removed %d stale temporary grids (%d bytes) from %s", files, nbytes, folder)
    return files, nbytes


def clear() -> tuple[int, int]:
    """Delete every cached grid and mesh; returns ``(files, bytes)`` removed.

    Only files that carry the cache's header are deleted. A folder that holds anything
    else (``$FIBERFILL_CACHE_DIR`` pointed at a folder of one's own) is refused whole,
    before anything is removed.
    """
    folder = cache_dir()
    if folder.is_dir():
        foreign = sorted(p.name for p in folder.iterdir()
                         if not _TEMP_NAME.fullmatch(p.name) and not _is_entry(p))  # fmt: skip
        if foreign:
            raise FiberfillError(
                f"{str(folder)!r} does not look like fiberfill's cache: it holds "
                f"{len(foreign)} other files or folders ({foreign[0]!r}, ...); nothing removed. "
                f"Point {ENV} at the cache folder, or remove its files by hand"
            )
    files, nbytes = sweep()
    for path in entries():
        try:
            size = path.stat().st_size
            path.unlink()
        except OSError as exc:
            log.warning("cannot remove %s: %s", path, exc)
            continue
        files += 1
        nbytes += size
    return files, nbytes


#: Analytic shapes' grids are kept in memory (not on disk: they are exact and cheap to
#: store, but some, like the blob's union of spheres, take seconds to sample), so the
#: fills of one process (a batch worker, a notebook) build each grid once.
MEMORY_BYTES = 256 * 2**20
_memory: OrderedDict[str, np.ndarray] = OrderedDict()
_memory_lock = threading.Lock()


def recall(key: str) -> np.ndarray | None:
    """The grid values remembered under ``key`` in this process, or None."""
    with _memory_lock:
        values = _memory.get(key)
        if values is not None:
            _memory.move_to_end(key)
        return values


def remember(key: str, values: np.ndarray) -> None:
    """Keep ``values`` under ``key``, dropping the least recently used beyond
    :data:`MEMORY_BYTES` (a grid larger than that is not kept)."""
    if values.nbytes > MEMORY_BYTES:
        return
    with _memory_lock:
        _memory[key] = values
        _memory.move_to_end(key)
        while sum(v.nbytes for v in _memory.values()) > MEMORY_BYTES:
            _memory.popitem(last=False)
