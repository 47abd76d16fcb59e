"""Atomic output files: write to a temporary file beside the target, then rename.

A failed run never leaves a half-written output and never clobbers an existing one. Every writer
(take JSON, USD, .blend, images, video) goes through :func:`atomic_output`.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import Iterator

from .errors import OutputError

__all__ = ["check_output_path", "atomic_output"]


def check_output_path(path: str | os.PathLike, force: bool = False) -> Path:
    """Check, before any work is done, that ``path`` can be written.

    Parameters
    ----------
    path : path-like
        The output file.
    force : bool
        Allow replacing an existing file.

    Returns
    -------
    Path
        The absolute output path.

    Raises
    ------
    OutputError
        The file exists and ``force`` is false, the path is a folder, or its folder does not exist
        or is not writable.
    """
    out = Path(path).expanduser().absolute()
    if out.is_dir():
        raise OutputError(f"output {str(path)!r} is a folder, expected a file path")
    if out.exists() and not force:
        raise OutputError(f"output {str(path)!r} already exists (use --force to replace it)")
    folder = out.parent
    if not folder.is_dir():
        raise OutputError(f"output folder {str(folder)!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"output folder {str(folder)!r} is not writable")
    return out


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, force: bool = False) -> Iterator[Path]:
    """Yield a temporary path to write; on success rename it to ``path``.

    The temporary file lives in the target's folder (so the rename is atomic on one file system) and
    keeps the target's suffix (so writers that pick a format from the suffix, such as USD, still do).
    If the body raises, the temporary file is removed and the target is left as it was.

    Parameters
    ----------
    path : path-like
        Final output file.
    force : bool
        Allow replacing an existing file.

    Yields
    ------
    Path
        The temporary file to write (it exists, empty, when the body starts).
    """
    out = check_output_path(path, force)
    try:
        fd, tmp_name = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=f".part{out.suffix}", dir=out.parent)
    except OSError as exc:
        raise OutputError(f"cannot create a file in {str(out.parent)!r}: {exc.strerror}") from exc
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        # Re-check: another process may have created the target meanwhile.
        if out.exists() and not force:
            raise OutputError(f"output {str(path)!r} appeared while writing (use --force to replace it)")
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, out)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
