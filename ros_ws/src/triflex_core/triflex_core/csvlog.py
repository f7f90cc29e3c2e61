"""Files that are whole or absent: the monitor's CSV, its summary, and room kept for it.

A run folder can fill up (or reach a size limit, or turn read-only) while a
run writes into it.  These helpers make sure what is on disk then is still
usable:

* :class:`LineFile` appends one whole line at a time, each at the size the
  file had after the previous whole line; a write that fails part way is
  undone (``ftruncate`` back), so the file never ends in half a line, and the
  file takes no more lines after a failure;
* :func:`write_whole` writes a file next to its final name and renames it,
  so the file is either whole or not there;
* :class:`Reserve` keeps a few KiB allocated beside the CSV while it grows,
  freed when the summary is written, so that a full device still has room for
  the summary and the log line saying what happened.

No ROS here: the monitor node is the adapter.
"""

from __future__ import annotations

import errno
import os
from typing import Dict, List, Optional

__all__ = ['OUTPUT_FAILED', 'START_LIMIT', 'LINK_LOST', 'RESERVE_BYTES', 'LineFile', 'Reserve',
           'write_whole', 'numbered_name', 'numbered_index', 'numbered_files', 'read_rows']

#: Exit status of a process that stopped because it could not write its output.
OUTPUT_FAILED = 3
#: Exit status of a node whose start limit (``start_timeout``, wall s) passed before its run
#: could start: it has said who it still waited for.
START_LIMIT = 4
#: Exit status of an agent that has had no measurement for ``rejoin_after`` (wall s) after it
#: had some: its link is gone, and it ends so that a new process can join
#: (``scripts/node.sh`` starts one).
LINK_LOST = 5
#: Bytes the monitor keeps allocated for its summary and last log lines (16 KiB).
RESERVE_BYTES = 16 * 1024


def numbered_name(stem: str, n: int, suffix: str = '.csv') -> str:
    """Return the name of the ``n``-th file: ``<stem><suffix>``, then ``<stem>-<n><suffix>``."""
    return f'{stem}{suffix}' if n == 0 else f'{stem}-{n}{suffix}'


def numbered_index(name: str, stem: str, suffix: str = '.csv') -> Optional[int]:
    """Return ``n`` if ``name`` is ``<stem><suffix>`` (0) or ``<stem>-<n><suffix>``, else None."""
    if name == numbered_name(stem, 0, suffix):
        return 0
    digits = name[len(stem) + 1:-len(suffix)] if name.endswith(suffix) else ''
    if name.startswith(f'{stem}-') and digits.isascii() and digits.isdigit():
        return int(digits)
    return None


def numbered_files(folder: str, stem: str, suffix: str = '.csv') -> List[str]:
    """Return the numbered files of ``folder`` (:func:`numbered_name`), in the order made.

    A folder that cannot be listed has none.
    """
    try:
        names = os.listdir(folder)
    except OSError:
        return []
    found = sorted((numbered_index(name, stem, suffix), name) for name in names
                   if numbered_index(name, stem, suffix) is not None)
    return [os.path.join(folder, name) for _, name in found]


def read_rows(path: str) -> List[Dict[str, float]]:
    """Return the whole rows of a CSV written by :class:`LineFile` with a header.

    Each row is ``{column: value}`` (floats), by the header's names: readers do not depend
    on column positions.  A last line without all its fields (a cut write) is left out.
    """
    import csv
    with open(path, newline='', encoding='utf-8') as fh:
        reader = csv.reader(fh)
        header = next(reader, None) or []
        return [dict(zip(header, map(float, row))) for row in reader if len(row) == len(header)]


class LineFile:
    """A new text file written one whole line at a time.

    Parameters
    ----------
    path : str
        The file; created here, it must not exist yet.
    header : str, optional
        A first line (without its newline).

    Attributes
    ----------
    path : str
        The file.
    size : int
        Bytes in the file after its last whole line (what a failed write goes back to).
    lines : int
        Whole lines written (the header too).
    error : OSError or None
        The error that stopped the file, once a write failed.
    intact : bool
        False only if a failed write could not be undone: the file may then end
        in part of a line.

    Raises
    ------
    FileExistsError
        If ``path`` exists.
    OSError
        If the file cannot be created or its header written (nothing is left
        behind then).
    """

    def __init__(self, path: str, header: Optional[str] = None):
        self.path = str(path)
        self.size = 0
        self.lines = 0
        self.error: Optional[OSError] = None
        self.intact = True
        self._fd: Optional[int] = os.open(
            self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
        if header is not None:
            try:
                self.write_line(header)
            except OSError:
                self._remove()
                raise

    @classmethod
    def create_numbered(cls, folder: str, stem: str, suffix: str = '.csv',
                        header: Optional[str] = None) -> 'LineFile':
        """Create ``folder/<stem><suffix>``, or ``<stem>-1<suffix>``... if it exists.

        The folder is created if needed; an earlier file is never overwritten.

        Parameters
        ----------
        folder : str
            The folder.
        stem : str
            The file name before the number and the suffix.
        suffix : str
            The file name's end.
        header : str, optional
            The first line.

        Returns
        -------
        LineFile
            The new file.

        Raises
        ------
        OSError
            If the folder cannot be created or the file not created or written.
        """
        os.makedirs(folder, exist_ok=True)
        n = 0
        while True:
            try:
                return cls(os.path.join(folder, numbered_name(stem, n, suffix)), header)
            except FileExistsError:
                n += 1

    @property
    def closed(self) -> bool:
        """Whether the file takes no more lines (closed, or stopped by an error)."""
        return self._fd is None

    def write_line(self, text: str) -> None:
        """Append ``text`` and a newline, all of it or nothing.

        Parameters
        ----------
        text : str
            One line, without a newline.

        Raises
        ------
        OSError
            If the write fails (no space left, file too large, read-only, I/O
            error): the file is cut back to its last whole line and closed, and
            :attr:`error` is set.
        ValueError
            If the file is closed or ``text`` holds a newline.
        """
        if self._fd is None:
            raise ValueError(f'{self.path} is closed'
                             + (f' after a failed write ({self.error})' if self.error else ''))
        if '\n' in text or '\r' in text:
            raise ValueError('a line must not hold a line break')
        data = memoryview((text + '\n').encode('utf-8'))
        done = 0
        try:
            while done < len(data):
                # At an explicit offset: after a short write the rest goes right behind it,
                # and an undo knows exactly where the last whole line ends.
                n = os.pwrite(self._fd, data[done:], self.size + done)
                if n <= 0:
                    raise OSError(errno.EIO, 'write wrote nothing')
                done += n
        except OSError as exc:
            self._fail(exc)
            raise
        self.size += done
        self.lines += 1

    def _fail(self, exc: OSError) -> None:
        self.error = exc
        try:
            os.ftruncate(self._fd, self.size)
        except OSError:
            self.intact = False
        self.close()

    def _remove(self) -> None:
        self.close()
        try:
            os.unlink(self.path)
        except OSError:
            pass

    def close(self) -> None:
        """Close the file (again: nothing happens)."""
        fd, self._fd = self._fd, None
        if fd is not None:
            os.close(fd)


def write_whole(path: str, text: str) -> None:
    """Write ``text`` to ``path`` so that the file is either whole or unchanged.

    It is written to ``<path>.tmp`` beside it and renamed over ``path``.

    Parameters
    ----------
    path : str
        The file.
    text : str
        Its content.

    Raises
    ------
    OSError
        If it cannot be written; the temporary file is removed then, and
        ``path`` is as it was.
    """
    tmp = f'{path}.tmp'
    try:
        with open(tmp, 'w', encoding='utf-8') as fh:
            fh.write(text)
        os.replace(tmp, path)
    except OSError:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


class Reserve:
    """Space kept allocated in a file of its own until it is needed.

    Parameters
    ----------
    path : str
        The file (created, or replaced).
    nbytes : int
        Bytes to allocate.

    Attributes
    ----------
    path : str
        The file.
    held : bool
        Whether the space is still held.

    Raises
    ------
    OSError
        If the space cannot be allocated (no file is left behind then).

    Notes
    -----
    The space is allocated with ``posix_fallocate`` (glibc writes it where the
    file system cannot allocate); a file system that compresses zeros may not
    really hold it.
    """

    def __init__(self, path: str, nbytes: int = RESERVE_BYTES):
        self.path = str(path)
        self.held = False
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o666)
        try:
            try:
                os.posix_fallocate(fd, 0, nbytes)
            except OSError as exc:
                if exc.errno not in (errno.EOPNOTSUPP, errno.EINVAL):
                    raise
                zeros = memoryview(bytes(nbytes))    # no fallocate here: write the bytes
                while zeros:
                    zeros = zeros[os.write(fd, zeros):]
        except OSError:
            os.close(fd)
            os.unlink(self.path)
            raise
        os.close(fd)
        self.held = True

    def release(self) -> bool:
        """Free the space (remove the file); whether it was held and is free now."""
        held, self.held = self.held, False
        if not held:
            return False
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass
        except OSError:
            return False
        return True
