"""Writing output files safely: never over an input, and never a file that looks complete but is not.

Every file the library and the command line write goes through this module:

* :func:`check_outputs` refuses, with :class:`OutputError`, an output path that is a directory (or inside a
  file), that is one of the run's inputs (the same path, or the same file through a symbolic or hard link:
  ``os.path.samefile``), or that two outputs of the run share.
* :class:`AtomicFile` writes a file under a temporary name in its own directory, ``NAME.<pid>-<hex>.partial``,
  and renames it to ``NAME`` (``os.replace``, atomic on POSIX) only when it is complete. A reader thus sees
  the old file or the whole new one, never half of one; a failure removes the partial file, and a process
  killed outright leaves only a file whose name ends in ``.partial``.

:func:`write_text` and :func:`atomic_open` are the short forms for small files (configs, reports, figures).
"""

from __future__ import annotations

import io
import os
import secrets
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

__all__ = ["PARTIAL_SUFFIX", "AtomicFile", "OutputError", "atomic_open", "check_outputs", "same_file", "write_text"]

PARTIAL_SUFFIX = ".partial"
"""The name of a file being written ends in this until it is complete."""


class OutputError(ValueError):
    """An output path that must not be written: a directory, an input of the run, or another output."""


PathLike = str | os.PathLike


def same_file(a: PathLike, b: PathLike) -> bool:
    """Whether ``a`` and ``b`` name one file: the same inode when both exist (symbolic and hard links
    included), else the same absolute path once symbolic links are resolved."""
    a, b = Path(a), Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()
    except OSError:  # e.g. a symlink loop: fall back on the spelling, which cannot raise
        return os.path.abspath(a) == os.path.abspath(b)


def check_outputs(outputs: Iterable[PathLike | None], inputs: Iterable[PathLike | None] = ()) -> None:
    """Refuse outputs that are directories, inputs, or each other (None entries are skipped).

    Raises:
        OutputError: naming the output and what it collides with.
    """
    inputs = [Path(p) for p in inputs if p is not None]
    seen: list[Path] = []
    for output in (Path(p) for p in outputs if p is not None):
        if output.is_dir():
            raise OutputError(f"output {output} is a directory; give a file name")
        home = next((p for p in Path(os.path.abspath(output)).parents if p.exists()), None)
        if home is not None and not home.is_dir():
            raise OutputError(f"cannot write output {output}: {home} is a file, not a directory")
        for source in inputs:
            if same_file(output, source):
                how = "" if os.path.abspath(output) == os.path.abspath(source) else " (through a link)"
                raise OutputError(f"output {output} is the input {source}{how}; refusing to overwrite an input")
        for other in seen:
            if same_file(output, other):
                raise OutputError(f"outputs {other} and {output} are the same file; give them different names")
        seen.append(output)


class AtomicFile:
    """A binary file written under a temporary name and renamed into place by :meth:`commit`.

    ``path`` is resolved first, so a symbolic link to an output file is replaced by its target's new
    content. The partial file is created exclusively (never over an existing file) with the usual
    permissions (the process umask applies, as for ``open``). After :meth:`commit` or :meth:`abort` the
    object is spent; :meth:`abort` after :meth:`commit` does nothing, so ``try: ... commit() finally:
    abort()`` is the whole protocol.
    """

    def __init__(self, path: PathLike, inputs: Iterable[PathLike | None] = ()):
        self.path = Path(path)
        check_outputs([self.path], inputs)
        target = self.path.resolve()
        target.parent.mkdir(parents=True, exist_ok=True)
        self.target = target
        self.partial = target.with_name(f"{target.name}.{os.getpid()}-{secrets.token_hex(4)}{PARTIAL_SUFFIX}")
        self.stream: IO[bytes] = self.partial.open("xb")
        self.done = False

    def commit(self) -> Path:
        """Flush the file to disk and rename it to its final name; returns the name given."""
        if self.done:
            raise ValueError(f"{self.path}: already committed or aborted")
        try:
            self.stream.flush()
            os.fsync(self.stream.fileno())  # the rename must not land on disk before the content
            self.stream.close()
            os.replace(self.partial, self.target)
        except BaseException:
            self.abort()
            raise
        self.done = True
        return self.path

    def abort(self) -> None:
        """Remove the partial file (the final name is left as it was)."""
        if self.done:
            return
        self.done = True
        self.stream.close()
        self.partial.unlink(missing_ok=True)


@contextmanager
def atomic_open(
    path: PathLike, mode: str = "w", *, inputs: Iterable[PathLike | None] = (), encoding: str = "utf-8"
) -> Iterator[IO]:
    """``with atomic_open(path) as stream: ...`` writes ``path`` whole or not at all (``mode`` "w" for
    text, "wb" for bytes)."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    file = AtomicFile(path, inputs)
    try:
        if mode == "wb":
            yield file.stream
        else:
            text = io.TextIOWrapper(file.stream, encoding=encoding)
            yield text
            text.flush()
            text.detach()  # the AtomicFile closes the binary stream
        file.commit()
    finally:
        file.abort()


def write_text(path: PathLike, text: str, *, inputs: Iterable[PathLike | None] = ()) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns ``path``."""
    with atomic_open(path, "w", inputs=inputs) as stream:
        stream.write(text)
    return Path(path)
