"""Files: atomic writes and the checks every writer makes before it writes.

Every output armtwin writes goes through :func:`atomic_write` (a temporary file in the same
folder, fsync, rename: a reader never sees a half-written file and a failure leaves any
existing file untouched), after :func:`check_output_path` has said the path may be written.

A path :func:`check_output_path` found free (no file, no ``force``) is created exclusively: the
finished temporary file is hard-linked to its name, which fails if the name appeared meanwhile
(another run writing the same output), so two runs never both "succeed" with one losing its
file. Outputs are compared with the command's inputs and with each other by the file they
resolve to (:func:`same_file`: symlinked folders and hard links included), existing or not.
"""

from __future__ import annotations

import errno
import hashlib
import os
import stat
import tempfile
from importlib import resources
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from .errors import ArmtwinError

PathLike = str | os.PathLike


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: outputs :func:`check_output_path` found free (resolved paths): :func:`atomic_write` creates them
#: exclusively. A command line run starts with none (:func:`forget_outputs`).
_NEW_OUTPUTS: set[str] = set()


def forget_outputs() -> None:
    """Forget which outputs were found free (the command line calls it before each command)."""
    _NEW_OUTPUTS.clear()


def _resolved(path: PathLike) -> str:
    return os.path.realpath(os.fspath(path))


def _name_key(path: PathLike) -> str:
    """The name ``path`` gives, with its folder resolved (not the name itself: a symlink that
    appears there later is a new file at that name)."""
    head, tail = os.path.split(os.path.abspath(os.fspath(path)))
    return os.path.join(os.path.realpath(head), tail)


def same_file(a: PathLike, b: PathLike) -> bool:
    """True when ``a`` and ``b`` name one file: the same inode when both exist (hard links,
    symlinks), else the same path once every symlink (a symlinked folder too) is resolved."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return _resolved(a) == _resolved(b)


def check_distinct_outputs(outputs: Iterable[tuple[str, PathLike | None]]) -> None:
    """One line unless every output ``(option, path)`` (None: not given) names its own file."""
    given = [(name, p) for name, p in outputs if p is not None and str(p)]
    for i, (name_a, a) in enumerate(given):
        for name_b, b in given[i + 1:]:
            if same_file(a, b):
                raise ArmtwinError(f"{name_a} {a} and {name_b} {b} name the same file ({_resolved(a)}); expected "
                                   "a file of its own for each output")


def _publish_new(tmp: str, path: Path) -> None:
    """Give the finished temporary file ``tmp`` the name ``path``, which must not exist: a hard
    link (fails if the name appeared since it was checked), or where the file system has none,
    the name reserved with O_EXCL and then replaced."""
    try:
        os.link(tmp, path)
    except FileExistsError:
        raise _appeared(path) from None
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK, errno.ENOSYS):
            raise
        try:
            os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
        except FileExistsError:
            raise _appeared(path) from None
        os.replace(tmp, path)
        return
    os.unlink(tmp)


def _appeared(path: Path) -> ArmtwinError:
    return ArmtwinError(f"{path} appeared while this command ran (another run writing the same output?); "
                        "refusing to overwrite it (expected a new path, or --force)")


def atomic_write(path: PathLike, data: str | bytes, *, exclusive: bool | None = None) -> Path:
    """Write ``data`` to ``path`` atomically: a temporary file in the same folder, fsync, rename.

    A reader never sees a half-written file, and a failure leaves any existing file untouched
    (the temporary file is removed on every error path). ``exclusive`` (default: when
    :func:`check_output_path` found ``path`` free without ``force``): the name must still be free,
    else one error and nothing is written (two runs racing for one new output).
    """
    path = Path(path)
    key = _name_key(path)
    if exclusive is None:
        exclusive = key in _NEW_OUTPUTS
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise ArmtwinError(f"cannot write {path}: folder {folder} does not exist")
    raw = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=folder)
    except OSError as exc:
        raise ArmtwinError(f"cannot write {path}: {exc.strerror or exc}") from None
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # mkstemp makes 0600; a written file gets the usual mode
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        if exclusive:
            _publish_new(tmp, path)
        else:
            os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise ArmtwinError(f"cannot write {path}: {exc.strerror or exc}") from None
        raise
    _NEW_OUTPUTS.discard(key)
    return path


def _looks_like_path(src) -> bool:
    if src is None or not isinstance(src, (str, os.PathLike)):
        return False
    s = os.fspath(src)
    return bool(s) and not s.lstrip().startswith("<") and "\n" not in s    # URDF/TOML text is not a path


def check_output_path(path: PathLike, *, force: bool = False, inputs: Iterable[PathLike | None] = (),
                      what: str = "output", stream: bool = False, reserved: Iterable[PathLike] = ()) -> Path:
    """Check that ``path`` may be written, before any work is done; returns it as a Path.

    Refused, with one line naming the path: a path that is one of the command's ``inputs``
    (even with ``force``; compared by the file it resolves to, see :func:`same_file`), a path
    inside one of the ``reserved`` folders (armtwin's own, such as the table cache), an existing
    directory, a device or pipe (unless ``stream``: a log written in place may go to one), a
    folder that does not exist or cannot be written, and an existing file (or a symlink to a
    missing one) unless ``force``. ``inputs`` may hold None and URDF/TOML text (ignored). A path
    found free without ``force`` is then created exclusively by :func:`atomic_write`.
    """
    out = Path(path)
    if not str(path):
        raise ArmtwinError(f"the {what} path is empty; expected a file path")
    for src in inputs:
        if not _looks_like_path(src):
            continue
        s = os.fspath(src)        # type: ignore[arg-type]
        if os.path.exists(s) and same_file(s, out):
            raise ArmtwinError(f"{out} is one of this command's inputs; refusing to overwrite it "
                               f"(expected another {what} path)")
    for folder in reserved:
        top = _resolved(folder)
        if os.path.commonpath([top, _resolved(out)]) == top:
            raise ArmtwinError(f"{out} is inside {top}, armtwin's own folder (the table cache), whose files armtwin "
                               f"replaces; expected a {what} path outside it")
    try:
        st = out.stat()
    except (FileNotFoundError, NotADirectoryError):
        st = None
    except OSError as exc:
        raise ArmtwinError(f"cannot write {what} {out}: {exc.strerror or exc}") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise ArmtwinError(f"{out} is a directory; expected a file path for the {what}")
    if st is not None and not stat.S_ISREG(st.st_mode):
        if stream:
            return out            # a device or pipe a log streams into: nothing is replaced
        raise ArmtwinError(f"{out} is not a regular file (a device or pipe); expected a file path for the {what}")
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        why = "is not a folder" if folder.exists() else "does not exist"
        raise ArmtwinError(f"cannot write {out}: folder {folder} {why}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ArmtwinError(f"cannot write {out}: folder {folder} is not writable (read-only or permission "
                           "denied); expected a folder you may write to")
    if st is None and os.path.islink(out) and not force:
        raise ArmtwinError(f"{out} is a symbolic link to {os.readlink(out)}, which does not exist; refusing to "
                           "replace it (expected a new path, or --force)")
    if st is not None and not force:
        raise ArmtwinError(f"{out} exists; refusing to overwrite it (expected a new path, or --force)")
    key = _name_key(out)
    if force or st is not None:
        _NEW_OUTPUTS.discard(key)
    else:
        _NEW_OUTPUTS.add(key)
    return out


def save_png(rgb, path: PathLike) -> Path:
    """Write an RGB array (H, W, 3) uint8 as PNG, atomically."""
    from PIL import Image

    import io

    buf = io.BytesIO()
    Image.fromarray(rgb).save(buf, format="PNG")
    return atomic_write(path, buf.getvalue())


def save_gif(frames, path: PathLike, fps: float = 12.0) -> Path:
    """Write RGB frames as an animated GIF, atomically."""
    from PIL import Image

    import io

    if not frames:
        raise ArmtwinError("no frames to write")
    buf = io.BytesIO()
    imgs = [Image.fromarray(f) for f in frames]
    imgs[0].save(buf, format="GIF", save_all=True, append_images=imgs[1:], duration=int(1000 / fps), loop=0)
    return atomic_write(path, buf.getvalue())


#: the largest TOML description armtwin reads (a parameter set or scene is a few hundred bytes)
MAX_TOML_BYTES = 1 << 20
#: the largest CSV armtwin reads (measurements, poses, TCP lines: 10^6 rows are about 100 MB)
MAX_CSV_BYTES = 1 << 30


def parse_toml(text: str, source: str) -> dict:
    """TOML text as a dict, or one line naming ``source``: not TOML, an integer too long to read
    (Python reads at most 4300 digits), or nesting too deep for the parser (it recurses)."""
    import tomllib

    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ArmtwinError(f"{source}: not valid TOML ({exc})") from None
    except RecursionError:
        raise ArmtwinError(f"{source}: not valid TOML (arrays or tables nested too deeply); expected a flat "
                           "description of a few levels") from None
    except ValueError as exc:        # "Exceeds the limit (4300 digits) for integer string conversion"
        raise ArmtwinError(f"{source}: not valid TOML ({str(exc).split(';')[0]}); expected numbers of a few "
                           "digits") from None


def parse_json(text: str, source: str):
    """JSON text as Python data, or one line naming ``source``: not JSON, nested too deeply, an
    integer too long to read."""
    import json

    try:
        return json.loads(text)
    except RecursionError:
        raise ArmtwinError(f"{source}: not valid JSON (nested too deeply)") from None
    except ValueError as exc:          # json.JSONDecodeError is a ValueError; so is a 5000-digit int
        raise ArmtwinError(f"{source}: not valid JSON ({str(exc).split(';')[0]})") from None


# --------------------------------------------------------------------------- npz archives
#: the entry of an armtwin npz file that holds the sha256 over all its other arrays
CHECKSUM_ENTRY = "checksum"
#: entries an npz file armtwin reads may hold, and the bytes they may inflate to (a file's reader
#: sets a tighter budget from what the file claims, e.g. a policy's grid)
MAX_NPZ_ENTRIES = 64
MAX_NPZ_BYTES = 1 << 30
_NPZ_KINDS = "biufUS"          # plain numbers and text: never objects (pickles) or records


def arrays_checksum(arrays) -> str:
    """``sha256:<hex>`` over every array of ``arrays`` (a mapping name -> array) except the
    checksum entry: each one's name, dtype, shape and bytes, in name order. It catches accidental
    damage (a flipped bit, a truncated or re-saved entry), not a deliberate edit: anyone can
    compute it again (it is not a signature)."""
    h = hashlib.sha256(b"armtwin-arrays-1\0")
    for name in sorted(arrays):
        if name == CHECKSUM_ENTRY:
            continue
        a = np.ascontiguousarray(np.asarray(arrays[name]))
        if a.dtype.hasobject:
            raise TypeError(f"array {name!r} holds Python objects; expected numbers or text")
        head = f"{name}\0{a.dtype.str}\0{a.shape}\0".encode()
        data = a.tobytes()
        h.update(len(head).to_bytes(8, "little") + head + len(data).to_bytes(8, "little"))
        h.update(data)
    return "sha256:" + h.hexdigest()


def npz_bytes(arrays, *, compress: bool = True) -> bytes:
    """An npz archive of ``arrays`` (name -> array) with their checksum (:func:`arrays_checksum`)
    as one more entry, ready for :func:`atomic_write`."""
    import io as _io

    out: dict[str, Any] = {k: np.asarray(v) for k, v in arrays.items() if k != CHECKSUM_ENTRY}
    out[CHECKSUM_ENTRY] = np.array(arrays_checksum(out))
    buf = _io.BytesIO()
    (np.savez_compressed if compress else np.savez)(buf, **out)
    return buf.getvalue()


class NpzArchive:
    """An npz file opened for reading what it claims before it is inflated: its directory is
    read first (how many entries, their names, the bytes each inflates to), every entry's array
    header before its data (numbers or text only, a shape its bytes can hold), and any damage —
    not a zip, a bad CRC, a truncated entry — is one :class:`ArmtwinError` naming the file, what it
    should be (``what``) and who makes it (``made_by``). Use as a context manager."""

    def __init__(self, path: PathLike, what: str, made_by: str, *, limit: int = MAX_NPZ_BYTES):
        import zipfile

        self.path, self.what, self.made_by = Path(path), what, made_by
        check_regular_file(self.path, what, limit)
        try:
            self.zip = zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, ValueError, EOFError, NotImplementedError) as exc:
            raise self._damaged(exc) from None
        infos = self.zip.infolist()
        if len(infos) > MAX_NPZ_ENTRIES:
            self.close()
            raise ArmtwinError(f"{self.path}: {len(infos)} entries; a {what} holds at most {MAX_NPZ_ENTRIES} "
                               f"(expected {made_by})")
        self.infos: dict[str, object] = {}
        for info in infos:
            name = info.filename[:-4] if info.filename.endswith(".npy") else None
            if name is None or name in self.infos:
                self.close()
                raise ArmtwinError(f"{self.path}: entry {info.filename[:80]!r} is not one array of an npz file "
                                   f"(expected {made_by})")
            self.infos[name] = info
        self.check_size(limit, f"at most {limit} bytes")

    def _damaged(self, exc: BaseException, entry: str | None = None) -> ArmtwinError:
        where = f" (entry {entry!r})" if entry else ""
        why = (str(exc).splitlines() or [""])[0][:160]
        return ArmtwinError(f"{self.path} is not a readable {self.what}{where}: {type(exc).__name__}"
                            f"{': ' + why if why else ''}; expected {self.made_by}")

    @property
    def names(self) -> list[str]:
        return list(self.infos)

    def inflated(self, names=None) -> int:
        """The bytes the entries (default: all) inflate to, as the zip directory says."""
        return sum(int(getattr(self.infos[n], "file_size")) for n in (self.infos if names is None else names))

    def check_entries(self, allowed) -> None:
        """One line naming the first entry not in ``allowed`` (before anything is inflated)."""
        extra = sorted(set(self.infos) - set(allowed))
        if extra:
            raise ArmtwinError(f"{self.path}: damaged {self.what} (unknown entries {', '.join(e[:40] for e in extra[:5])}); "
                               f"expected {self.made_by}")

    def check_size(self, budget: int, why: str) -> None:
        total = self.inflated()
        if total > budget:
            raise ArmtwinError(f"{self.path}: its entries inflate to {total:,} bytes; a {self.what} holds {why} "
                               f"({budget:,} bytes): refusing to inflate it (expected {self.made_by})")

    def read(self, name: str, *, limit: int | None = None) -> np.ndarray:
        """One entry's array, its header checked before its data is read (``limit``: bytes)."""
        import struct
        import zipfile
        import zlib

        info = self.infos[name]
        size = int(getattr(info, "file_size"))
        if limit is not None and size > limit:
            raise ArmtwinError(f"{self.path}: entry {name!r} inflates to {size:,} bytes; expected at most {limit:,} "
                               f"in a {self.what} ({self.made_by})")
        fmt = np.lib.format
        try:
            with self.zip.open(info) as fh:      # type: ignore[arg-type]
                version = fmt.read_magic(fh)
                header = fmt.read_array_header_1_0(fh) if version == (1, 0) else fmt.read_array_header_2_0(fh)
                shape, _, dtype = header
                count = 1
                for n in shape:
                    count *= int(n)
                if dtype.hasobject or dtype.kind not in _NPZ_KINDS or dtype.fields is not None:
                    raise ArmtwinError(f"{self.path}: entry {name!r} holds {dtype}; expected numbers or text "
                                       f"(a {self.what} never holds Python objects)")
                if count * dtype.itemsize > size:
                    raise ArmtwinError(f"{self.path}: entry {name!r} claims {count * dtype.itemsize:,} bytes of data "
                                       f"but inflates to {size:,}; damaged {self.what} (expected {self.made_by})")
            with self.zip.open(info) as fh:      # type: ignore[arg-type]
                return fmt.read_array(fh, allow_pickle=False)
        except ArmtwinError:
            raise
        except (zipfile.BadZipFile, zlib.error, struct.error, OSError, ValueError, EOFError, NotImplementedError,
                KeyError, TypeError, RuntimeError, SyntaxError) as exc:
            raise self._damaged(exc, name) from None

    def read_all(self) -> dict[str, np.ndarray]:
        return {name: self.read(name) for name in self.infos}

    def verify(self, arrays, *, required: bool) -> None:
        """Check the stored checksum over ``arrays`` (the entries read); ``required``: a file
        without one is refused too."""
        if CHECKSUM_ENTRY not in arrays:
            if required:
                raise ArmtwinError(f"{self.path}: damaged {self.what} (no checksum entry); expected {self.made_by}")
            return
        stored = arrays[CHECKSUM_ENTRY]
        if stored.dtype.kind != "U" or stored.shape != () or arrays_checksum(arrays) != str(stored):
            raise ArmtwinError(f"{self.path}: damaged {self.what}: its checksum does not match its arrays (a byte "
                               f"changed after it was written); expected the file as {self.made_by} wrote it")

    def close(self) -> None:
        zf = getattr(self, "zip", None)
        if zf is not None:
            zf.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def builtin_names(package: str, folder: str, suffix: str = ".toml") -> list[str]:
    """Names of the files shipped in ``<package>/<folder>/`` (without ``suffix``)."""
    root = resources.files(package) / folder
    return sorted(p.name[: -len(suffix)] for p in root.iterdir() if p.name.endswith(suffix))


def read_text_file(path: PathLike, what: str, *, limit: int = MAX_TOML_BYTES) -> str:
    """The UTF-8 text of a regular file, or one clear error: missing, a directory, a device or
    pipe, larger than ``limit`` bytes, unreadable, or not UTF-8 (a byte-order mark is dropped)."""
    p = Path(path)
    check_regular_file(p, what, limit)
    try:
        return p.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ArmtwinError(f"{what} {p} is not UTF-8 text ({exc.reason} at byte {exc.start})") from None
    except OSError as exc:
        raise ArmtwinError(f"cannot read {what} {p}: {exc.strerror or exc}") from None


def check_regular_file(p: Path, what: str, limit: int) -> os.stat_result:
    """``p``'s stat, or one line: missing, a directory, a device or pipe, or larger than ``limit``."""
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ArmtwinError(f"{what} {p} not found") from None
    except OSError as exc:
        raise ArmtwinError(f"cannot read {what} {p}: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise ArmtwinError(f"{what} {p} is a directory; expected a file")
    if not stat.S_ISREG(st.st_mode):
        raise ArmtwinError(f"{what} {p} is not a regular file (a device or pipe); expected a file")
    if st.st_size > limit:
        raise ArmtwinError(f"{what} {p} is {st.st_size} bytes; expected at most {limit} bytes")
    return st


def file_sha256(path: PathLike, what: str, *, limit: int) -> str:
    """sha256 of a regular file of at most ``limit`` bytes, read in 1 MiB chunks (a file named by
    a scene is hashed without being read whole; a larger one is refused before it is read)."""
    p = Path(path)
    check_regular_file(p, what, limit)
    h = hashlib.sha256()
    try:
        with open(p, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
    except OSError as exc:
        raise ArmtwinError(f"cannot read {what} {p}: {exc.strerror or exc}") from None
    return h.hexdigest()


def read_builtin_or_file(spec: str, *, package: str, folder: str, kind: str) -> tuple[str, str, Path]:
    """``(text, source, base_dir)`` of a built-in TOML (``<package>/<folder>/<spec>.toml``) or of
    the TOML file ``spec`` (anything that looks like a path: ``*.toml``, a ``/``, or an existing
    name). ``base_dir`` is the folder relative paths inside the file resolve against."""
    path = Path(spec)
    if spec.endswith(".toml") or "/" in spec or os.sep in spec or path.exists():
        return read_text_file(path, f"{kind} file"), str(path), path.resolve().parent
    names = builtin_names(package, folder)
    if spec not in names:
        raise ArmtwinError(f"unknown {kind} {spec!r}; expected a built-in name ({', '.join(names)}) or a path "
                           "to a TOML file")
    folder_res = resources.files(package) / folder
    return (folder_res / f"{spec}.toml").read_text(encoding="utf-8"), f"built-in {kind} {spec}", Path(str(folder_res))
